"""Controller core for one electromagnetic joint (no ROS; explicit times).

Inner servo (every update), on the H-bridge voltage V (V):

  V = Kp_s (theta_r - theta) + Kd_s (thetadot_r - thetadot_f)
      + K_ff,v thetadot_r + K_ff,x x_r,             |V| <= bus_voltage

theta (rad) is the measured angle, thetadot_f (rad/s) its filtered derivative
(backward-Euler of s / (tau_v s + 1) on the measurement times). theta_r, thetadot_r are the
servo reference:

  open_loop:   theta_r = ref.angle, thetadot_r = ref.velocity (the CPG output as given).
  closed_loop: theta_r = ref.angle + sX + sA sin(phi) + sQ cos(phi),
               thetadot_r = ref.velocity + w (sA cos(phi) - sQ sin(phi)),
               w = 2 pi ref.frequency_hz, phi the joint's CPG phase; sA, sX, sQ (rad) are
               the smoothed corrections; at |theta_r| > joint_limit the reference holds at
               the limit with thetadot_r = 0.

Outer loops (closed_loop; once per new valid swing estimate, dt = time since the previous
estimate): with the estimate (A_hat, x_hat, delta_hat) of the measured swing relative to the
joint's own CPG phase, as complex amplitudes Z = A e^{i delta} on (sin phi, cos phi),

  cX     = PID_X(ref.offset - x_hat)                   (rad, +-max_offset_correction_rad)
  theta += plant_phase_gain wrap(arg Z_hat - arg Z_r)  (the servo's phase lag, the plant's
           phase, limited to +-max_plant_phase_rad; Z_r = ref.amplitude + sA + i sQ)
  E      = (ref.amplitude - Z_hat) e^{-i theta}        (the error rotated back through it)
  cA     = PID_A(Re E),  cQ = PID_Q(Im E)              (rad, +-max_amplitude_correction_rad)

With swing_loop 'gait' only cX runs here (the swing is corrected upstream for all joints).
Each joint is locked to its own oscillator phase, so the inter-joint phase differences follow
the commanded lag when every joint's delta_hat -> 0. The corrections reach the servo through a
first-order smoother (correction_smoothing_s: c -> s) so an update never steps the reference.

The outer plant (correction -> estimate) is nearly static with a one-update delay, so the
default gains are mostly integral (Ki = Kp dt / Ti ~ 0.5 per update) and Td = 0. The paper's
Kp = 0.44, Ti = 4 s, Td = 2.5 s run once per 10.24 s group put the largest closed-loop root
of a unit static plant at |z| = 1.26 (unstable; 0.97 at plant gain 0.8), so they are kept as
the :class:`PidGains` defaults only.

Stale feedback (measured_angle None / NaN / inf, or measured_stamp older than
stale_timeout_s), or a non-finite reference: V = 0 and stale = True; the velocity filter and
the estimator window are cleared and the outer integrators are frozen. When feedback returns
the drive ramps back over resume_ramp_s, and the first estimate after the outage (its window
holds the recovery transient) is reported but not fed to the outer loops.

The estimators are fed the CPG phase of the reference passed with the sample; if the angle
sample is older than the reference (measured_stamp < t), that skew shows up as phase error.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import Optional, Protocol, Union

from tuna_common.constants import BUS_VOLTAGE_V, CONTROL_RATE_HZ, JOINT_STOP_RAD
from tuna_joint_control.estimator import FastSwingEstimator, FftSwingEstimator, SwingEstimate
from tuna_joint_control.pid import Pid, PidGains, validate_gains

MODES = ('open_loop', 'closed_loop')
SWING_LOOPS = ('joint', 'gait')
ESTIMATORS = ('paper', 'fast')
DRIVE_MODES = ('cruise', 'burst')


class ReferenceSample(Protocol):
    """What :meth:`JointControllerCore.update` reads from a CPG reference sample
    (tuna_cpg's JointReferenceSample satisfies it): rad, rad/s, Hz."""

    @property
    def angle(self) -> float: ...

    @property
    def velocity(self) -> float: ...

    @property
    def frequency_hz(self) -> float: ...

    @property
    def amplitude(self) -> float: ...

    @property
    def offset(self) -> float: ...

    @property
    def phase(self) -> float: ...

    @property
    def phase_lag_rad(self) -> float: ...

    @property
    def drive_mode(self) -> str: ...


@dataclass(frozen=True)
class ServoGains:
    """Inner PD voltage servo: kp (V/rad), kd (V s/rad), feed-forward ff_velocity (V s/rad)
    on thetadot_r and ff_offset (V/rad) on the offset reference x_r.

    Defaults: tuned on the simulator's joint (tuna_sim EMJointParams, 2.4 ohm coil on
    13.5 V; docs/control.md)."""

    kp: float = 20.0
    kd: float = 0.3
    ff_velocity: float = 0.0
    ff_offset: float = 0.0
    ff_accel: float = 0.0


def default_outer_gains(estimator: str, limit: float) -> PidGains:
    """Outer-loop PID gains for an estimator kind, with output limits +-limit (rad).

    paper: one update per 1024-sample group (10.24 s): Kp 0.03, Ti 0.6 s -> Ki T ~ 0.5 per
    update, ~0.54 in all: close to deadbeat on the ~1.8 gain from a reference correction to
    the measured amplitude of the 2 Hz single-joint test (Kp 0.2, Ti 4 s rang with
    alternating sign for 100 s there).
    fast: one update per period (0.2..1 s at 1..5 Hz): Kp 0.05, Ti 0.15 s -> Ki 0.07..0.33
    per update (0.2 / 0.25 s rang on the coupled three-joint chain, whose amplitude gains
    reach ~3 on the light tail joint).
    """
    if estimator == 'paper':
        return PidGains(kp=0.03, ti=0.6, td=0.0, output_min=-limit, output_max=limit)
    return PidGains(kp=0.05, ti=0.15, td=0.0, output_min=-limit, output_max=limit)


@dataclass(frozen=True)
class JointControllerConfig:
    """Configuration of :class:`JointControllerCore` (SI units, rad).

    mode 'open_loop' | 'closed_loop'; swing_loop 'joint' (closed_loop corrects amplitude and
    phase here, per joint) | 'gait' (only the offset loop runs here: the swing is corrected
    for all joints together upstream, tuna_cpg.swing_corrector); estimator 'paper' (FFT
    groups) | 'fast' (per-period
    least squares); servo gains; bus_voltage (V); stale_timeout_s (s); velocity_filter_tau_s
    (s); amplitude_pid / offset_pid (None: :func:`default_outer_gains`; their output limits
    are intersected with the correction limits; quadrature_pid None: the amplitude's);
    plant_phase_gain (per update) and max_plant_phase_rad (rad) of the servo phase estimate;
    max_amplitude_correction_rad, max_offset_correction_rad;
    joint_limit_rad (servo reference clip); correction_smoothing_s (s); resume_ramp_s (s);
    paper estimator: sample_rate_hz, fft_samples, fft_hop (None: = fft_samples);
    fast estimator: fast_periods; min_amplitude_rad below which amplitude/phase loops hold.
    """

    mode: str = 'open_loop'
    estimator: str = 'fast'
    swing_loop: str = 'joint'
    servo: ServoGains = field(default_factory=ServoGains)
    bus_voltage: float = BUS_VOLTAGE_V
    stale_timeout_s: float = 0.1
    velocity_filter_tau_s: float = 0.005
    amplitude_pid: Optional[PidGains] = None
    offset_pid: Optional[PidGains] = None
    quadrature_pid: Optional[PidGains] = None
    plant_phase_gain: float = 0.3
    max_plant_phase_rad: float = math.pi / 3
    max_amplitude_correction_rad: float = 0.3
    max_offset_correction_rad: float = 0.2
    joint_limit_rad: float = JOINT_STOP_RAD
    correction_smoothing_s: float = 0.05
    resume_ramp_s: float = 0.02
    sample_rate_hz: float = CONTROL_RATE_HZ
    fft_samples: int = 1024
    fft_hop: Optional[int] = None
    fast_periods: int = 1
    min_amplitude_rad: float = 0.005

    def validate(self) -> list[str]:
        """Reasons why the configuration is unusable (empty list: usable)."""
        reasons = []
        if self.mode not in MODES:
            reasons.append('mode must be one of %s, got %r' % (MODES, self.mode))
        if self.swing_loop not in SWING_LOOPS:
            reasons.append('swing_loop must be one of %s, got %r'
                           % (SWING_LOOPS, self.swing_loop))
        if self.estimator not in ESTIMATORS:
            reasons.append('estimator must be one of %s, got %r'
                           % (ESTIMATORS, self.estimator))
        for name in ('kp', 'kd', 'ff_velocity', 'ff_offset', 'ff_accel'):
            value = getattr(self.servo, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                reasons.append('servo.%s must be finite, got %r' % (name, value))
            elif name in ('kp', 'kd') and value < 0.0:
                reasons.append('servo.%s must be >= 0, got %r' % (name, value))
        positive = ('bus_voltage', 'stale_timeout_s', 'joint_limit_rad', 'sample_rate_hz')
        non_negative = ('velocity_filter_tau_s', 'plant_phase_gain', 'max_plant_phase_rad',
                        'max_amplitude_correction_rad', 'max_offset_correction_rad',
                        'correction_smoothing_s', 'resume_ramp_s', 'min_amplitude_rad')
        for name in positive + non_negative:
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and math.isfinite(value)
            ok = ok and (value > 0.0 if name in positive else value >= 0.0)
            if not ok:
                reasons.append('%s must be finite and %s, got %r'
                               % (name, '> 0' if name in positive else '>= 0', value))
        for name in ('amplitude_pid', 'offset_pid', 'quadrature_pid'):
            gains = getattr(self, name)
            if gains is not None:
                reasons += ['%s: %s' % (name, r) for r in validate_gains(gains)]
        if not isinstance(self.fast_periods, int) or self.fast_periods < 1:
            reasons.append('fast_periods must be an integer >= 1, got %r' % (self.fast_periods,))
        if not isinstance(self.fft_samples, int) or self.fft_samples < 16:
            reasons.append('fft_samples must be an integer >= 16, got %r' % (self.fft_samples,))
        if self.fft_hop is not None and (not isinstance(self.fft_hop, int)
                                         or not 1 <= self.fft_hop <= self.fft_samples):
            reasons.append('fft_hop must be None or an integer in [1, fft_samples]')
        return reasons


@dataclass(slots=True)
class ControlOutput:
    """Result of one update (a plain record, not frozen: one is built per joint and control
    step, and a frozen one costs about 4x as much to build).

    voltage (V, bridge command), drive_mode, estimate (latest SwingEstimate or None),
    amplitude_error / offset_error (rad, commanded minus estimated at the last estimate;
    NaN before one), phase_error (rad, wrap(0 - delta_hat)), stale (feedback missing).
    Diagnostics: servo_reference (rad), servo_velocity_reference (rad/s),
    measured_velocity (rad/s), amplitude_correction, offset_correction, phase_advance (rad).
    """

    voltage: float
    drive_mode: str
    estimate: Optional[SwingEstimate]
    amplitude_error: float
    offset_error: float
    phase_error: float
    stale: bool
    servo_reference: float = math.nan
    servo_velocity_reference: float = math.nan
    measured_velocity: float = math.nan
    amplitude_correction: float = 0.0
    offset_correction: float = 0.0
    phase_advance: float = 0.0


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def advance_reference(angle: float, velocity: float, offset: float, frequency_hz: float,
                      phase: float, dt: float) -> tuple[float, float, float]:
    """A reference sample moved dt (s) along its sinusoid: (angle rad, velocity rad/s,
    phase rad wrapped to [-pi, pi)).

    The swing phasor (theta - x, theta' / w), w = 2 pi f, is rotated by w dt:

      theta(t + dt)  = x + (theta - x) cos(w dt) + (theta' / w) sin(w dt)
      theta'(t + dt) = -w (theta - x) sin(w dt) + theta' cos(w dt)

    so a swing correction folded into angle and velocity (the gait corrector's) moves with
    the sample; for an uncorrected steady swing theta = x + A sin(phi) this is
    x + A sin(phi + w dt). Near w = 0: theta + theta' dt.
    """
    w = 2.0 * math.pi * frequency_hz
    if not w > 1e-9:
        return angle + velocity * dt, velocity, phase
    d = w * dt
    c, s = math.cos(d), math.sin(d)
    y = angle - offset
    return (offset + y * c + velocity / w * s, -w * y * s + velocity * c, _wrap(phase + d))


def _finite(x: Optional[float]) -> bool:
    if type(x) is float:  # the common case, checked first (called several times per update)
        return math.isfinite(x)
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _limited(gains: PidGains, limit: float) -> PidGains:
    return gains.with_limits(max(gains.output_min, -limit), min(gains.output_max, limit))


class JointControllerCore:
    """Inner PD voltage servo plus outer amplitude / offset / phase loops (see module doc)."""

    def __init__(self, config: Optional[JointControllerConfig] = None) -> None:
        self._config = config or JointControllerConfig()
        reasons = self._config.validate()
        if reasons:
            raise ValueError('invalid joint controller config: ' + '; '.join(reasons))
        cfg = self._config
        amp_gains = cfg.amplitude_pid or default_outer_gains(cfg.estimator, math.inf)
        off_gains = cfg.offset_pid or default_outer_gains(cfg.estimator, math.inf)
        self._pid_a = Pid(_limited(amp_gains, cfg.max_amplitude_correction_rad))
        self._pid_x = Pid(_limited(off_gains, cfg.max_offset_correction_rad))
        q_gains = cfg.quadrature_pid or amp_gains
        self._pid_q = Pid(_limited(q_gains, cfg.max_amplitude_correction_rad))
        self._estimator: Union[FftSwingEstimator, FastSwingEstimator]
        if cfg.estimator == 'paper':
            self._estimator = FftSwingEstimator(cfg.sample_rate_hz, cfg.fft_samples,
                                                cfg.fft_hop, min_amplitude=cfg.min_amplitude_rad)
        else:
            self._estimator = FastSwingEstimator(cfg.fast_periods,
                                                 min_amplitude=cfg.min_amplitude_rad)
        self.reset()

    # ----------------------------------------------------------------- accessors
    @property
    def config(self) -> JointControllerConfig:
        """The configuration in use."""
        return self._config

    @property
    def estimator(self) -> Union[FftSwingEstimator, FastSwingEstimator]:
        """The swing estimator (for inspection)."""
        return self._estimator

    @property
    def corrections(self) -> tuple[float, float, float]:
        """Target (unsmoothed) corrections (c_s, c_x, c_c) in rad: in-phase, offset,
        quadrature."""
        return self._c_a, self._c_x, self._c_q

    @property
    def plant_phase(self) -> float:
        """Estimated phase of the servo's response to its reference (rad, + = leads)."""
        return self._plant_phase

    def reset(self) -> None:
        """Forget all history: estimator, integrators, filters, corrections."""
        self._estimator.reset()
        self._pid_a.reset()
        self._pid_x.reset()
        self._pid_q.reset()
        self._c_a = self._c_x = self._c_q = 0.0
        self._s_a = self._s_x = self._s_q = 0.0
        self._plant_phase = 0.0
        self._t_prev: Optional[float] = None
        self._meas_t: Optional[float] = None
        self._meas_angle: Optional[float] = None
        self._velocity = 0.0
        self._next_sample_t: Optional[float] = None
        self._last_est_t: Optional[float] = None
        self._estimate: Optional[SwingEstimate] = None
        self._errors = (math.nan, math.nan, math.nan)
        self._stale = True
        self._resume_t: Optional[float] = None
        self._t_first_valid: Optional[float] = None
        self._skip_estimates = 0

    # ----------------------------------------------------------------- update
    def update(self, t: float, measured_angle: Optional[float], ref: ReferenceSample,
               measured_stamp: Optional[float] = None) -> ControlOutput:
        """One control step at time t (s).

        measured_angle (rad) is the latest joint angle; None or non-finite means no feedback.
        measured_stamp (s) is its acquisition time if known: a repeated stamp is not a new
        sample (no new derivative), and a stamp older than stale_timeout_s is stale.
        ref is the CPG reference sample for this joint (see :class:`ReferenceSample`).
        """
        if not _finite(t):
            raise ValueError('t must be finite, got %r' % (t,))
        if self._t_prev is not None and t < self._t_prev:
            raise ValueError('time went backwards (%r after %r); call reset()'
                             % (t, self._t_prev))
        cfg = self._config
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t
        drive_mode = ref.drive_mode if ref.drive_mode in DRIVE_MODES else 'cruise'
        stamp = t if measured_stamp is None else measured_stamp
        stale = (not _finite(measured_angle) or not _finite(stamp)
                 or t - stamp > cfg.stale_timeout_s)
        if stale or not self._ref_ok(ref):
            return self._go_stale(drive_mode)
        assert measured_angle is not None
        if self._stale:
            if self._resume_t is None and self._t_first_valid is not None:
                # The first window after an outage holds the recovery transient.
                self._skip_estimates = 1
            self._stale = False
            self._resume_t = t
            if self._t_first_valid is None:
                self._t_first_valid = t
        fresh = self._measure(stamp, float(measured_angle))
        self._feed_estimator(t, stamp, float(measured_angle), ref, fresh)
        self._smooth(dt)

        if cfg.mode == 'closed_loop':
            theta_r, vel_r = self._closed_loop_reference(ref)
        else:
            theta_r, vel_r = ref.angle, ref.velocity
        servo = cfg.servo
        omega = 2.0 * math.pi * ref.frequency_hz
        centre = ref.offset + (self._s_x if cfg.mode == 'closed_loop' else 0.0)
        acc_r = -omega * omega * (theta_r - centre)  # steady-state swing acceleration
        volts = (servo.kp * (theta_r - float(measured_angle))
                 + servo.kd * (vel_r - self._velocity)
                 + servo.ff_velocity * vel_r + servo.ff_accel * acc_r
                 + servo.ff_offset * (ref.offset + (self._s_x if cfg.mode == 'closed_loop'
                                                    else 0.0)))
        if cfg.resume_ramp_s > 0.0 and self._resume_t is not None:
            volts *= min(1.0, (t - self._resume_t) / cfg.resume_ramp_s)
        volts = min(max(volts, -cfg.bus_voltage), cfg.bus_voltage)
        amp_e, off_e, ph_e = self._errors
        return ControlOutput(volts, drive_mode, self._estimate, amp_e, off_e, ph_e, False,
                             theta_r, vel_r, self._velocity, self._s_a, self._s_x,
                             self._advance(ref.amplitude))

    @staticmethod
    def _ref_ok(ref: ReferenceSample) -> bool:
        # A broken reference must not drive the coil either.
        try:
            return (math.isfinite(ref.angle) and math.isfinite(ref.velocity)
                    and math.isfinite(ref.frequency_hz) and math.isfinite(ref.amplitude)
                    and math.isfinite(ref.offset) and math.isfinite(ref.phase))
        except TypeError:  # None or not a number
            return False

    def _go_stale(self, drive_mode: str) -> ControlOutput:
        self._stale = True
        self._resume_t = None
        # Drop derivative history and the estimator window: the gap breaks both.
        self._meas_t = None
        self._meas_angle = None
        self._velocity = 0.0
        self._next_sample_t = None
        self._estimator.reset()
        self._last_est_t = None
        amp_e, off_e, ph_e = self._errors
        return ControlOutput(0.0, drive_mode, self._estimate, amp_e, off_e, ph_e, True,
                             amplitude_correction=self._s_a, offset_correction=self._s_x,
                             phase_advance=self._s_q)

    def _advance(self, amplitude: float) -> float:
        """Phase of the servo reference's fundamental relative to the CPG phase (rad)."""
        if not _finite(amplitude):
            return 0.0
        return math.atan2(self._s_q, amplitude + self._s_a)

    def _measure(self, stamp: float, angle: float) -> bool:
        """Update the velocity filter; False if this is not a new sample."""
        if self._meas_t is not None and stamp <= self._meas_t:
            return False  # same sample again: keep the derivative
        if self._meas_t is not None:
            h = stamp - self._meas_t
            raw = (angle - self._meas_angle) / h
            tau = self._config.velocity_filter_tau_s
            self._velocity += h / (tau + h) * (raw - self._velocity)
        self._meas_t = stamp
        self._meas_angle = angle
        return True

    def _feed_estimator(self, t: float, stamp: float, angle: float, ref: ReferenceSample,
                        fresh: bool) -> None:
        cfg = self._config
        est: Optional[SwingEstimate] = None
        if isinstance(self._estimator, FftSwingEstimator):
            # Decimate to the estimator's fixed rate Fs on the controller's time base.
            period = 1.0 / cfg.sample_rate_hz
            if self._next_sample_t is None:
                self._next_sample_t = t
            if t + 1e-9 >= self._next_sample_t:
                if t - self._next_sample_t > 0.5 * period:
                    self._next_sample_t = t  # fell behind: resynchronise
                self._next_sample_t += period
                est = self._estimator.add_sample(t, angle, ref.phase)
        elif fresh:
            est = self._estimator.add_sample(stamp, angle, ref.phase)
        if est is not None:
            self._on_estimate(est, ref)

    def _on_estimate(self, est: SwingEstimate, ref: ReferenceSample) -> None:
        cfg = self._config
        self._estimate = est
        swinging = ref.amplitude >= cfg.min_amplitude_rad
        # A held joint (commanded amplitude ~0) has no valid swing, but its offset counts.
        usable = est.valid or (not swinging and math.isfinite(est.offset))
        if not usable:
            return
        if self._skip_estimates > 0:
            self._skip_estimates -= 1
            self._last_est_t = est.t
            # Published as invalid: the gait corrector must not take this window either
            # (it then drops its windows and settles again, as after any outage).
            self._estimate = replace(est, valid=False, converged=False)
            return
        has_phase = est.valid and math.isfinite(est.phase)
        amp_e = ref.amplitude - est.amplitude
        off_e = ref.offset - est.offset
        ph_e = _wrap(-est.phase) if has_phase else math.nan
        self._errors = (amp_e, off_e, ph_e)
        dt_est = (est.t - self._last_est_t) if self._last_est_t is not None else None
        self._last_est_t = est.t
        if cfg.mode != 'closed_loop':
            return
        if dt_est is None or dt_est <= 0.0:
            dt_est = self._window_length(ref)
        self._c_x = self._pid_x.update(ref.offset, est.offset, dt_est)
        if not has_phase or cfg.swing_loop == 'gait':
            return
        # Complex amplitudes against the CPG phase: y ~ Re(Z e^{i phi}) with Z = A e^{i delta}
        # written as in-phase (sin phi) + i quadrature (cos phi).
        z = complex(est.amplitude * math.cos(est.phase), est.amplitude * math.sin(est.phase))
        zr = complex(ref.amplitude + self._s_a, self._s_q)
        if abs(zr) >= cfg.min_amplitude_rad and abs(z) >= cfg.min_amplitude_rad:
            meas = _wrap(math.atan2(z.imag, z.real) - math.atan2(zr.imag, zr.real))
            lim = cfg.max_plant_phase_rad
            self._plant_phase += cfg.plant_phase_gain * _wrap(meas - self._plant_phase)
            self._plant_phase = min(max(self._plant_phase, -lim), lim)
        # Error rotated back through the estimated servo phase: dZr = e^{-i theta} dZ.
        err = (complex(ref.amplitude, 0.0) - z) * complex(math.cos(self._plant_phase),
                                                          -math.sin(self._plant_phase))
        self._c_a = self._pid_a.update_error(err.real, dt_est)
        self._c_q = self._pid_q.update_error(err.imag, dt_est)

    def _window_length(self, ref: ReferenceSample) -> float:
        cfg = self._config
        if cfg.estimator == 'paper':
            return cfg.fft_samples / cfg.sample_rate_hz
        f = max(ref.frequency_hz, 1e-3)
        return cfg.fast_periods / f

    def _smooth(self, dt: float) -> None:
        tau = self._config.correction_smoothing_s
        k = 1.0 if tau <= 0.0 else dt / (tau + dt)
        self._s_a += k * (self._c_a - self._s_a)
        self._s_x += k * (self._c_x - self._s_x)
        self._s_q += k * (self._c_q - self._s_q)

    def _closed_loop_reference(self, ref: ReferenceSample) -> tuple[float, float]:
        cfg = self._config
        lim = cfg.joint_limit_rad
        omega = 2.0 * math.pi * ref.frequency_hz
        sin_p, cos_p = math.sin(ref.phase), math.cos(ref.phase)
        theta_r = ref.angle + self._s_x + self._s_a * sin_p + self._s_q * cos_p
        vel_r = ref.velocity + omega * (self._s_a * cos_p - self._s_q * sin_p)
        if abs(theta_r) > lim:
            # Soft stop: hold at the limit rather than drive into the hard stop.
            theta_r = math.copysign(lim, theta_r)
            vel_r = 0.0
        return theta_r, vel_r
