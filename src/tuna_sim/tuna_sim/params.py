"""Physical parameters of the simulated robot tuna (SI units, radians).

Sources
-------
* Segment masses, lengths and drag reference areas: Table I of Wang et al., "Design and dynamic
  simulation of a bionic tuna fish driven by electromagnetic joints", Robotica 2021 (the paper).
* Lateral drag coefficient C_F = 1.5: project choice (the paper gives no values). Axial drag
  C_D, fin lift factor k_lift and the air-pivot rig (turntable inertia, bearing damping):
  fitted by scripts/calibrate_sim.py (see :class:`FluidParams`, :class:`FinParams`,
  :class:`PivotParams` for the figures).
* Heights and widths of the segments: project estimates from the paper's body envelope
  (450 x 120 x 60 mm, elliptic section with width:height = 2, narrowing to a caudal peduncle).
* Passive caudal-fin joint (an option; the paper's fin is rigid): project estimates from the
  fin's natural frequency in water and robot-fish literature (see :class:`BodyParams`).
* Electromagnetic joints: coil resistance, inductance and current limit are project estimates
  from a coil design; the torque constant and the joint friction are fitted by
  scripts/calibrate_sim.py stage (d) to Table III as the prototype was driven
  (docs/calibration.md).

All lengths in m, masses in kg, areas in m^2, angles in rad, voltages in V, currents in A.
"""

from dataclasses import dataclass, field, replace
import math
from typing import Tuple, Union

from tuna_common.constants import BUS_VOLTAGE_V, JOINT_STOP_RAD

# Latency between the joint sample a coil command is computed from and the command taking
# effect at the H-bridge (s). Measured on the hbridge path (bench/bench_bridge.py: command in
# to frame out 1.6 ms median, plus the board's 1 ms tick); the lockstep simulator applies the
# same delay so both backends close the loop alike.
COMMAND_DELAY_S = 0.002


@dataclass(frozen=True)
class Segment:
    """One rigid segment of the planar chain.

    mass m (kg), length l along the spine (m), reference areas s_lateral = Sy and
    s_axial = Sx (m^2) used by the quadratic drag law, height h (m, vertical extent, sets the
    lateral added mass) and width w (m, horizontal extent, sets the in-plane inertia).
    Mass is uniform, so the centre of mass is at l/2 and the yaw inertia of the rectangular
    lamina is I = m (l^2 + w^2) / 12.
    """

    name: str
    mass: float
    length: float
    s_lateral: float
    s_axial: float
    height: float
    width: float

    @property
    def inertia(self) -> float:
        """Yaw moment of inertia about the segment centre, I = m (l^2 + w^2) / 12 (kg m^2)."""
        return self.mass * (self.length ** 2 + self.width ** 2) / 12.0


def _table_one() -> Tuple[Segment, ...]:
    # Table I of the paper; height/width are project estimates (see module docstring).
    # The fin "height" is its span (area / chord = 0.00346 / 0.046 ~ 0.075 m).
    return (
        Segment('head', 0.44, 0.214, 0.018148, 0.009129, 0.050, 0.120),
        Segment('link1', 0.20, 0.050, 0.005932, 0.003288, 0.055, 0.110),
        Segment('link2', 0.20, 0.047, 0.003038, 0.002515, 0.045, 0.090),
        Segment('link3', 0.20, 0.085, 0.003050, 0.001935, 0.030, 0.060),
        Segment('caudal_fin', 0.05, 0.046, 0.003460, 0.000186, 0.075, 0.005),
    )


def split_links(links: Tuple[Segment, ...], n: int) -> Tuple[Segment, ...]:
    """Resample the tail links into ``n`` equal-length links.

    Mass, Sy and Sx are treated as piecewise-constant densities per unit length and
    integrated over each new link, so totals are preserved. The new height is the
    length-weighted RMS height (lateral added mass scales with h^2) and the new width the
    length-weighted mean width.
    """
    if n < 1:
        raise ValueError('need at least one joint')
    if n == len(links):
        return tuple(links)
    edges = [0.0]
    for seg in links:
        edges.append(edges[-1] + seg.length)
    total = edges[-1]
    out = []
    for k in range(n):
        a, b = total * k / n, total * (k + 1) / n
        acc = [0.0, 0.0, 0.0, 0.0, 0.0]
        for j, seg in enumerate(links):
            lo, hi = max(a, edges[j]), min(b, edges[j + 1])
            if hi <= lo:
                continue
            frac = (hi - lo) / seg.length
            acc[0] += seg.mass * frac
            acc[1] += seg.s_lateral * frac
            acc[2] += seg.s_axial * frac
            acc[3] += seg.height ** 2 * (hi - lo)
            acc[4] += seg.width * (hi - lo)
        length = b - a
        out.append(Segment('link%d' % (k + 1), acc[0], length, acc[1], acc[2],
                           math.sqrt(acc[3] / length), acc[4] / length))
    return tuple(out)


FIN_JOINTS = ('rigid', 'passive')


@dataclass(frozen=True)
class BodyParams:
    """Segment table: head, tail links (one per joint) and the caudal fin.

    ``n_joints`` other than the three links of Table I splits the tail section (links 1-3,
    0.182 m, 0.6 kg) into ``n_joints`` equal-length links with :func:`split_links`.

    Caudal fin joint ``fin_joint``:
      'rigid'   the fin is fixed to the last link (default; the paper's model).
      'passive' the fin (Table I: 0.05 kg, 0.046 m, its Sx/Sy) hangs from the end of the last
                link on an unactuated revolute joint, angle theta_f (rad) relative to that
                link, with a torsional spring-damper and a hard stop:
                  tau_f = -k_f theta_f - c_f thetadot_f + tau_stop,f
                  tau_stop,f = -k_s,f (|theta_f| - theta_s,f) sign(theta_f) - c_s,f thetadot_f
                               (only while |theta_f| > theta_s,f; theta_s,f = inf: no stop)
                k_f = ``fin_stiffness`` (N m/rad), c_f = ``fin_damping`` (N m s/rad),
                theta_s,f = ``fin_stop`` (rad), k_s,f = ``fin_k_stop`` (N m/rad),
                c_s,f = ``fin_c_stop`` (N m s/rad).

    Values (project estimates: the paper's fin is rigid, it gives no compliance data):
    * k_f = 0.2 N m/rad puts the fin's natural frequency about its joint in water at
      f_n = sqrt(k_f / I_h) / (2 pi) = 5.3 Hz, where I_h = 1.79e-4 kg m^2 is the fin's
      inertia about the joint including its lateral added mass (strip theory of
      :class:`FluidParams`: 0.20 kg for the 0.075 m span, four times the fin's own 0.05 kg;
      in air I_h = 3.5e-5 kg m^2 and f_n = 12 Hz). That is just above the 1-5 Hz gaits of
      the paper's sweeps, so the fin is driven below resonance and lags the tail with a
      bounded deflection: +-0.33 rad (19 deg) relative to link 3 at the Fig. 17 gait. Near
      resonance (4-5 Hz) it reaches the stop; scaling k_f with f^2 keeps the deflection.
      Robots with a torsional spring at the caudal peduncle tune it to the gait in the same
      way: Zhong et al., "Tunable stiffness enables fast and efficient swimming in fish-like
      robots", Sci. Robot. 2021 (the most efficient stiffness grows with the swimming speed
      squared).
    * c_f = 0.001 N m s/rad: material damping of an elastomer or spring hinge, a damping
      ratio c_f / (2 sqrt(k_f I_h)) = 0.08 in water. The water's damping of the fin comes from
      its lift and drag (:class:`FinParams`), not from c_f.
    * theta_s,f = 0.6 rad (34 deg): the EM joints' stop angle, the top of the paper's 25-35
      deg caudal-fin stroke. k_s,f = 5 N m/rad (25 k_f) and c_s,f = 0.01 N m s/rad are sized
      for RK4 at dt = 1 ms: on the fin's smallest effective inertia (1.9e-5 kg m^2, in air
      with link 3 free) omega dt = 0.5 at damping ratio 0.5, well inside the stability
      region. A stop that stiff still lets a fin driven hard (near resonance, or a soft k_f)
      overshoot theta_s,f by up to ~0.1 rad.
    """

    head: Segment = field(default_factory=lambda: _table_one()[0])
    links: Tuple[Segment, ...] = field(default_factory=lambda: _table_one()[1:4])
    fin: Segment = field(default_factory=lambda: _table_one()[4])
    n_joints: int = 3
    fin_joint: str = 'rigid'
    fin_stiffness: float = 0.2
    fin_damping: float = 0.001
    fin_stop: float = JOINT_STOP_RAD
    fin_k_stop: float = 5.0
    fin_c_stop: float = 0.01

    def __post_init__(self) -> None:
        if self.fin_joint not in FIN_JOINTS:
            raise ValueError("fin_joint must be 'rigid' or 'passive', got %r" % (self.fin_joint,))

    @property
    def passive_fin(self) -> bool:
        """True if the caudal fin is on its own passive joint (an extra coordinate)."""
        return self.fin_joint == 'passive'

    def tail_links(self) -> Tuple[Segment, ...]:
        """Links after resampling to ``n_joints``."""
        return split_links(self.links, self.n_joints)

    def segments(self) -> Tuple[Segment, ...]:
        """All bodies in chain order: head, links 1..n, fin."""
        return (self.head,) + self.tail_links() + (self.fin,)

    @property
    def length(self) -> float:
        """Body length (m): the straight chain from the head's tip to the fin's tip."""
        return sum(seg.length for seg in self.segments())


@dataclass(frozen=True)
class FluidParams:
    """Still-water forces.

    * Quadratic drag at each segment centre, in the segment frame:
      f_x = -1/2 rho C_D S_x v_x |v_x|,  f_y = -1/2 rho C_F S_y v_y |v_y|  (N).
      Applied to the head and links; the fin uses :class:`FinParams` instead unless
      ``fin_segment_drag``.
    * Added mass (strip theory, elliptic section of height h moving sideways):
      m_ay = k_lateral * rho * pi * (h/2)^2 * l (kg), yaw added inertia I_a = m_ay l^2 / 12,
      axial added mass m_ax = k_axial * m (a slender body accelerating end-on moves little
      water). k_axial = 0.089 is the potential-flow axial added-mass coefficient of a
      prolate spheroid of the body's fineness 450 / 120 = 3.75 (Lamb, Hydrodynamics, 6th ed.,
      sec. 373: k = a0 / (2 - a0), a0 = 2 (1 - e^2) / e^3 (artanh e - e), e the
      eccentricity); the neutrally buoyant body's displaced mass is taken as m. For the fin,
      h is the span and there is no axial added mass (thin plate edge-on).
    ``enabled = False`` removes every fluid force (used by the conservation tests).

    ``cd_axial`` = 1.38 on Table I's S_x: fitted by scripts/calibrate_sim.py (with k_lift of
    :class:`FinParams`) to the paper's Fig. 17 speed and rise; read as a streamlined hull's
    C_D ~ 0.3 times an undulating body's drag augmentation (docs/calibration.md).
    """

    enabled: bool = True
    rho: float = 1000.0
    cd_axial: float = 1.3816
    cf_lateral: float = 1.5
    added_mass: bool = True
    k_lateral: float = 1.0
    k_axial: float = 0.089
    fin_segment_drag: bool = False


@dataclass(frozen=True)
class FinParams:
    """Lunate caudal fin as a lifting surface.

    With fin-point velocity v (speed U) and angle of attack alpha = atan2(v_y, v_x) in the fin
    frame:
      lift  L = 1/2 rho A U^2 C_L(alpha), perpendicular to v,  C_L = k_lift sin(2 alpha)
      drag  D = 1/2 rho A U^2 C_D(alpha), opposite to v,
            C_D = c_d0 + k_drag (1 - cos 2 alpha)
    acting at ``force_point`` (fraction of the chord behind the fin's leading edge, the end of
    the last link). The area default is the fin's Sy of Table I (0.00346 m^2).

    ``k_lift`` = pi, the 2-D thin-airfoil slope (dC_L/dalpha = 2 pi), where the Fig. 17 fit
    with FluidParams.cd_axial ends (its upper bound; docs/calibration.md: above steady
    lifting-line theory's ~1.1, for a flapping fin's unsteady lift). c_d0 = 0.05 (skin friction),
    k_drag = 0.6 gives C_D(90 deg) = 1.25, a low-aspect-ratio flat plate broadside.
    """

    area: float = 0.00346
    k_lift: float = math.pi
    c_d0: float = 0.05
    k_drag: float = 0.6
    force_point: float = 0.25


@dataclass(frozen=True)
class EMJointParams:
    """Electromagnetic joint (coil swinging between NdFeB tiles) driven by an H-bridge.

    Electrics per joint, with bridge current i (A):
      L_eq di/dt = V - R_eq i - k_e(theta) thetadot,   |V| <= v_bus
      tau = k_t(theta) i,   k_e = k_t   (power-conserving transducer)
      k_t(theta) = mode_k * k0 * (1 + k1 * min(|theta|, theta_sat) / theta_ref)
    The torque constant rises with deflection as in the paper's Maxwell study (the coil
    nearer a magnet sees a stronger field; 240-340 mT over the gap gives ~+40 % at
    theta_ref = 10 deg, so k1 = 0.4); it is held constant beyond theta_sat (no data there).

    Drive modes (lumped to one equivalent coil seen by the bridge):
      cruise: one coil, R_eq = R, L_eq = L, mode_k = 1, current limit i_max.
      burst: both coils wired in parallel on the bridge; the second coil sits farther from
        the magnets and has 0.6 of the first coil's constant (burst_coil2 = 0.6). Each coil
        carries i/2, so R_eq = R/2, L_eq = L/2, mode_k = (1 + 0.6)/2 = 0.8 per bridge amp
        and the bridge current limit is 2 i_max: at equal voltage (or at the limit) the
        torque is 1.6x cruise, at 0.8x the torque per amp (less efficient).

    Values: a coil of ~300 turns of 0.5 mm wire in a 0.3 T gap with two 26 mm active sides
    at ~30 mm lever arm gives R ~ 2.4 ohm, (air core) L ~ 3 mH (tau_e = 1.25 ms, fast
    enough for a 1 kHz PD loop on the light tail modes) and k0 ~ 0.15 N m/A. i_max = 6 A
    per coil (inside the Maxwell study's 0-10 A). k0 = 0.25152 N m/A, b = 0.0734 N m s/rad
    and tau_c = 0.0034 N m are stage (d) of scripts/calibrate_sim.py, a fit to the paper's
    Table III as the prototype drove its joints (on the servo alone); tau_c is not determined
    by the data and held; with this joint the amplitude falls with frequency through the
    damping, not the voltage limit (docs/calibration.md). The 'coil' option
    (:func:`tuna_sim.coil.coil_joint`) is the alternative that puts the loss on the voltage
    limit (docs/status.md).

    Mechanics: viscous friction b (N m s/rad), Coulomb friction tau_c smoothed with
    tanh(thetadot / w_coulomb), hard stops at +-theta_stop as a one-sided spring-damper
    (k_stop N m/rad, c_stop N m s/rad, active only while penetrating).
    """

    resistance: float = 2.4
    inductance: float = 0.003
    k0: float = 0.25152
    k1: float = 0.4
    theta_ref: float = math.radians(10.0)
    theta_sat: float = math.radians(20.0)
    burst_coil2: float = 0.6
    i_max: float = 6.0
    v_bus: float = BUS_VOLTAGE_V
    viscous: float = 0.0734
    coulomb: float = 0.0034
    w_coulomb: float = 0.05
    theta_stop: float = JOINT_STOP_RAD
    k_stop: float = 100.0
    c_stop: float = 0.2
    current_limit_tau: float = 0.001

    def mode_constants(self, mode: str) -> Tuple[float, float, float, float]:
        """(R_eq, L_eq, mode_k, bridge current limit) for drive mode 'cruise' or 'burst'."""
        if mode == 'cruise':
            return self.resistance, self.inductance, 1.0, self.i_max
        if mode == 'burst':
            return (0.5 * self.resistance, 0.5 * self.inductance,
                    0.5 * (1.0 + self.burst_coil2), 2.0 * self.i_max)
        raise ValueError("drive_mode must be 'cruise' or 'burst', got %r" % (mode,))


@dataclass(frozen=True)
class SensorParams:
    """Sensor models.

    Hall angle sensor: ``hall_bits`` over 2 pi (12 bit -> 1.53 mrad steps) after additive
    Gaussian noise of std ``hall_noise`` (rad).
    MPU6050-like IMU at ``imu_offset`` (m, head frame from the head centre of mass):
    gyro z (rad/s) and accelerometer x/y specific force (m/s^2, base_link), each reading =
    truth + constant bias + N(0, std^2). Defaults are of the order of the MPU6050 data sheet
    at 100 Hz bandwidth (gyro 0.005 dps/sqrt(Hz) -> ~1e-3 rad/s; accel 400 ug/sqrt(Hz)
    -> ~0.04 m/s^2); biases are typical post-calibration residuals.
    """

    hall_bits: int = 12
    hall_noise: float = 0.002
    gyro_noise: float = 0.001
    gyro_bias: float = 0.002
    accel_noise: float = 0.04
    accel_bias: Tuple[float, float] = (0.05, -0.03)
    imu_offset: Tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class PivotParams:
    """Air test stand: the fish turns on a vertical pivot at its straight-body centre of gravity.

    ``damping`` is the pivot bearing's viscous friction (N m s/rad) on the head heading and
    ``inertia`` the yaw inertia of the turntable that turns with the head (kg m^2).

    Defaults fitted by scripts/calibrate_sim.py to the swing factors of the paper's Table II
    (MAE 0.034); the damping is not determined by the 12 cells and held, the inertia is
    (docs/calibration.md).
    """

    damping: float = 0.0215
    inertia: float = 0.009


PerJoint = Union[float, Tuple[float, ...]]


def per_joint(value: PerJoint, n: int) -> Tuple[float, ...]:
    """Broadcast a scalar, or check a per-joint tuple of length ``n`` (joint 1 first)."""
    if isinstance(value, (int, float)):
        return (float(value),) * n
    out = tuple(float(v) for v in value)
    if len(out) != n:
        raise ValueError('expected %d per-joint values, got %d' % (n, len(out)))
    return out


@dataclass(frozen=True)
class DisturbanceParams:
    """Disturbances of the EM joints for controller experiments (all off by default).

    Joint torque additions on theta_k (N m), on top of :class:`EMJointParams`:
      tau_k += offset_torque_k - extra_viscous_k thetadot - extra_coulomb_k tanh(thetadot / w_c)
    (w_c = EMJointParams.w_coulomb). ``offset_torque`` models a constant bias such as a
    magnetised housing part, a twisted cable or a buoyancy imbalance; the friction terms a
    stiffer seal or fouled bearing. Each is a scalar (every joint) or an n-tuple.

    Coil heating (``heating`` True), one lumped thermal state T_k (deg C) per joint:
      C_th dT/dt = speedup * (i^2 R_eq(T) - (T - T_amb) / R_th)
      R_eq(T) = R_eq (1 + alpha_r (T - T_amb))                        (copper)
      k_t(T)  = k_t(theta) (1 - alpha_kt (T - T_amb)),  k_e = k_t     (NdFeB remanence)
    i^2 R_eq is the total coil loss in either drive mode (burst: two coils of R with i/2).
    Values: the coil of :class:`EMJointParams` (~300 turns of 0.5 mm wire, ~25 m, 2.4 ohm)
    holds ~44 g of copper: C_th = 0.044 kg * 385 J/(kg K) ~ 17 J/K. R_th = 5 K/W is a
    project estimate for a potted coil in a thin shell in water (tau_th = R_th C_th ~ 85 s).
    alpha_r = 0.00393 /K (copper at 20 deg C); alpha_kt = 0.0012 /K (reversible remanence
    coefficient of sintered NdFeB, -0.11 to -0.12 %/K in N-grade data sheets).
    ``speedup`` > 1 compresses the thermal time scale (multiplies dT/dt) so that minutes of
    heating show up in seconds of simulation; 1 is physical. Heating is a state of the 'em'
    joints only (ideal joints have no coils). T starts at T_amb on reset.

    ``max_coil_temp`` (deg C) is the hottest a coil may run: 80 deg C, the maximum working
    temperature of N-grade sintered NdFeB (the tiles the coil swings between; the coil's
    enamel, class 130 or above, stands more). `tuna optimize` holds the coils' steady
    temperature T_amb + R_th i^2 R_eq below it (tuna_sim.optimize).
    """

    offset_torque: PerJoint = 0.0
    extra_viscous: PerJoint = 0.0
    extra_coulomb: PerJoint = 0.0
    heating: bool = False
    ambient_temp: float = 20.0
    thermal_capacitance: float = 17.0
    thermal_resistance: float = 5.0
    alpha_resistance: float = 0.00393
    alpha_kt: float = 0.0012
    speedup: float = 1.0
    max_coil_temp: float = 80.0


@dataclass(frozen=True)
class FishParams:
    """All parameters of the simulated robot."""

    body: BodyParams = field(default_factory=BodyParams)
    fluid: FluidParams = field(default_factory=FluidParams)
    fin: FinParams = field(default_factory=FinParams)
    joint: EMJointParams = field(default_factory=EMJointParams)
    sensors: SensorParams = field(default_factory=SensorParams)
    pivot: PivotParams = field(default_factory=PivotParams)
    disturbance: DisturbanceParams = field(default_factory=DisturbanceParams)

    @property
    def n_joints(self) -> int:
        """Number of actuated joints."""
        return self.body.n_joints

    def with_n_joints(self, n: int) -> 'FishParams':
        """Copy with the tail split into ``n`` links."""
        return replace(self, body=replace(self.body, n_joints=n))

    def with_fin_joint(self, fin_joint: str = 'passive', **changes: float) -> 'FishParams':
        """Copy with the caudal fin joint ``fin_joint`` ('rigid' | 'passive') and fin-joint
        fields of :class:`BodyParams` changed (``fin_stiffness=...``, ``fin_damping=...``)."""
        return replace(self, body=replace(self.body, fin_joint=fin_joint, **changes))

    def without_fluid(self) -> 'FishParams':
        """Copy with every fluid force switched off."""
        return replace(self, fluid=replace(self.fluid, enabled=False))

    def with_disturbance(self, **changes: object) -> 'FishParams':
        """Copy with fields of :class:`DisturbanceParams` changed."""
        return replace(self, disturbance=replace(self.disturbance, **changes))
