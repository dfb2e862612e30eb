"""Physical constants and the fish's default operating point, each defined once (ROS-free).

Every package reads these; none restates them as a literal (argparse help texts, node
parameter defaults, the cores' dataclass defaults and config/default.yaml included: a test
checks the YAML against them). SI units and radians. The geometry of the body (segment
lengths, the body length) belongs to the simulator's model, ``tuna_sim.params.BodyParams``.
"""

GRAVITY = 9.80665  # m/s^2, standard gravity: what a level accelerometer reads on z

# The prototype's H-bridge supply, and what the simulator and the joint controllers accept.
BUS_VOLTAGE_V = 13.5
BUS_VOLTAGE_RANGE_V = (1.0, 48.0)

# Rate of the control loop: joint states, CPG references and coil commands (Hz), and the
# range the simulator accepts.
CONTROL_RATE_HZ = 100.0
CONTROL_RATE_RANGE_HZ = (10.0, 1000.0)

# The electromagnetic joints' mechanical stop (rad): |offset| + amplitude must stay within it.
JOINT_STOP_RAD = 0.6

# The paper's Fig. 17 gait, the default of `tuna run`.
FIG17_FREQUENCY_HZ = 3.0
FIG17_PHASE_LAG_PI = 0.3  # phase lag between neighbouring joints, in units of pi rad
FIG17_AMPLITUDES_RAD = (0.26, 0.26, 0.12)
