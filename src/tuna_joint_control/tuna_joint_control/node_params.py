"""Parameters of the joint controller node (tuna_joint_control.controller_node) as data,
ROS-free.

The node declares them from here (tuna_common.params.declare_spec); the launcher's check
(tuna_bringup.config.validate) refuses, from the same specs, every value the node would
refuse. The outer gains' defaults depend on the estimator (:func:`default_outer_gains`):
the specs hold those of the default one.
"""

import math

from tuna_common import constants as c
from tuna_common.spec import ParamSpec, table

from .controller import default_outer_gains, ServoGains

_OUTER = default_outer_gains('fast', math.inf)

CONTROLLER = table((
    ParamSpec('joint_index', 1, 'joint this controller drives (1 = head)', 1, 32),
    ParamSpec('mode', 'open_loop',
              'open_loop: servo on the CPG reference; closed_loop: FFT + PID on top',
              choices=('open_loop', 'closed_loop')),
    ParamSpec('estimator', 'fast', 'swing estimator', choices=('fast', 'paper')),
    ParamSpec('bus_voltage', c.BUS_VOLTAGE_V, 'limit of the commanded coil voltage',
              *c.BUS_VOLTAGE_RANGE_V, unit='V'),
    ParamSpec('stale_timeout', 0.1,
              'joint-state age (ROS time) after which the coil is switched off', 0.001, 10.0,
              unit='s'),
    ParamSpec('swing_loop', 'gait',
              'closed_loop swing correction: gait (all joints together in the cpg, '
              'swing_correction) or joint (per-joint PI here)', choices=('gait', 'joint')),
    ParamSpec('pairing', 'exact',
              'exact: same-stamp pairs (lockstep); latest: every joint state with the newest '
              'reference (wall time)', choices=('exact', 'latest')),
    ParamSpec('servo_kp', ServoGains.kp, 'inner servo: volts per rad of angle error',
              0.0, 500.0, unit='V/rad'),
    ParamSpec('servo_kd', ServoGains.kd, 'inner servo: volts per rad/s of velocity error',
              0.0, 20.0, unit='V s/rad'),
    ParamSpec('ff_velocity', ServoGains.ff_velocity,
              'feed-forward on the reference velocity (back-EMF)', 0.0, 5.0, unit='V s/rad'),
    ParamSpec('ff_accel', ServoGains.ff_accel,
              'feed-forward on the reference acceleration (inertia)', 0.0, 1.0,
              unit='V s^2/rad'),
    ParamSpec('outer_kp', _OUTER.kp,
              'amplitude/offset/quadrature PID: proportional gain (rad of correction per rad '
              'of error)', 0.0, 5.0),
    ParamSpec('outer_ti', _OUTER.ti, 'amplitude/offset/quadrature PID: integral time',
              0.001, 1000.0, unit='s'),
    ParamSpec('coils_enabled', True,
              'false: every coil command is 0 V with the coil disabled (the launcher sets it '
              'first when the run ends: coils off before the graph stops)', read_only=False),
))
