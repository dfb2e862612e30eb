"""Central pattern generator (CPG) for the tuna's chain of n swinging joints.

Joints are numbered 1..n from the head. In steady state the CPG produces the travelling wave

  theta_i(t) = offset_i + A_i sin(2 pi f t - (i - 1) phi)            (rad)

where joint i+1 lags joint i by the phase difference phi (rad). The generator is a chain of
amplitude-controlled phase oscillators with an offset state per joint, in the style of
Ijspeert / Crespi. With the filtered commands f (Hz) and psi (rad, lag), for joint i:

  phase      phi_i'  = 2 pi f + sum_{j = i +- 1} w (r_j + r0) sin(phi_j - phi_i - lag_ij),
             lag_ij  = (i - j) psi          (so phi_{i+1} = phi_i - psi at the lock)
  amplitude  r_i''   = a (a/4 (R_i - r_i) - r_i')
  offset     x_i''   = a (a/4 (X_i + b - x_i) - x_i')
  frequency  f''     = a (a/4 (F - f) - f')
  lag        psi''   = a (a/4 (Phi - psi) - psi')
  output     theta_i  = x_i + r_i sin(phi_i)
             theta_i' = x_i' + r_i' sin(phi_i) + r_i cos(phi_i) phi_i'   (rad/s, analytic)

R_i, X_i, F, Phi are the commanded amplitude (rad), offset (rad), frequency (Hz) and lag (rad);
b is the common heading bias (rad). Each second-order filter is critically damped (double pole
at -a/2, no overshoot from rest); a = 2 * 5.834 / T makes a step settle to 2 % in the
convergence time T (s). Filtering f and psi as well as R and X keeps theta' continuous for any
command step: every term of theta' is a state or a continuous function of the states.

The coupling strength uses r_j + r0 instead of r_j (r0 = coupling_amplitude_floor_rad) so the
chain still phase-locks while the amplitudes are zero or small. The weight w (1/(rad s))
defaults to the value that locks the slowest mode of the chain at rate 8/T for r_j = 0.

Integration is fixed-step RK4 with substeps of at most max_substep_s and no more than 0.5/rate
for the fastest linear rate of the system, so the result depends only on the sequence of dt
values (deterministic, no clock reads).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional, Union

import numpy as np

from tuna_common.constants import JOINT_STOP_RAD
from tuna_cpg.heading import bias_limits, HeadingController, HeadingControllerConfig, wrap_angle

__all__ = [
    'DRIVE_MODES', 'GaitLimits', 'GaitCommand', 'validate_command', 'CpgConfig',
    'JointReferenceSample', 'CpgState', 'Cpg', 'HeadingController', 'HeadingControllerConfig',
    'bias_limits', 'wrap_angle',
]

DRIVE_MODES = ('cruise', 'burst')

# y solving (1 + y) exp(-y) = 0.02: a critically damped step reaches 98 % at a t / 2 = y.
_SETTLE_2PCT = 5.834
# Rest detection tolerance (rad, rad/s) for seamless phase/frequency initialisation.
_REST_EPS = 1e-12


@dataclass(frozen=True)
class GaitLimits:
    """Admissible ranges for a :class:`GaitCommand` (Hz, rad)."""

    n_joints: int = 3
    max_frequency_hz: float = 8.0
    max_phase_lag_rad: float = math.pi
    amplitude_limit_rad: float = JOINT_STOP_RAD
    joint_limit_rad: float = JOINT_STOP_RAD


@dataclass(frozen=True)
class GaitCommand:
    """Gait set-point for the whole chain.

    frequency_hz: swing frequency f (Hz), 0..max_frequency_hz.
    phase_lag_rad: lag phi of joint i+1 behind joint i (rad), 0..pi.
    amplitudes: A_i per joint (rad), each 0..amplitude_limit_rad.
    offsets: zero offset (mean angle) per joint (rad), |offset_i| + A_i <= joint_limit_rad.
    drive_mode: 'cruise' (one coil per joint) or 'burst' (both coils).
    The heading/yaw-rate bias is not part of the command; see :meth:`Cpg.set_offset_bias`.
    """

    frequency_hz: float
    phase_lag_rad: float
    amplitudes: tuple
    offsets: tuple
    drive_mode: str = 'cruise'

    @classmethod
    def uniform(cls, n_joints: int, frequency_hz: float, phase_lag_rad: float,
                amplitude: float, offset: float = 0.0,
                drive_mode: str = 'cruise') -> 'GaitCommand':
        """Command with the same amplitude and offset on every joint."""
        return cls(frequency_hz, phase_lag_rad, (amplitude,) * n_joints, (offset,) * n_joints,
                   drive_mode)


def _as_limits(limits: Union[GaitLimits, 'CpgConfig', None]) -> GaitLimits:
    if limits is None:
        return GaitLimits()
    if isinstance(limits, CpgConfig):
        return limits.limits()
    return limits


def _finite_number(value: object) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def validate_command(cmd: GaitCommand,
                     limits: Union[GaitLimits, 'CpgConfig', None] = None) -> list[str]:
    """Human-readable reasons why ``cmd`` must be refused (empty list: valid).

    Checks: finite numbers (NaN/inf refused), 0 <= f <= max_frequency_hz,
    0 <= phi <= max_phase_lag_rad, one amplitude and one offset per joint,
    0 <= A_i <= amplitude_limit_rad, |offset_i| + A_i <= joint_limit_rad, known drive mode.
    """
    lim = _as_limits(limits)
    reasons: list[str] = []
    if not _finite_number(cmd.frequency_hz):
        reasons.append('frequency_hz must be a finite number, got %r' % (cmd.frequency_hz,))
    elif not 0.0 <= float(cmd.frequency_hz) <= lim.max_frequency_hz:
        reasons.append('frequency_hz %.4g outside [0, %.4g] Hz'
                       % (cmd.frequency_hz, lim.max_frequency_hz))
    if not _finite_number(cmd.phase_lag_rad):
        reasons.append('phase_lag_rad must be a finite number, got %r' % (cmd.phase_lag_rad,))
    elif not 0.0 <= float(cmd.phase_lag_rad) <= lim.max_phase_lag_rad:
        reasons.append('phase_lag_rad %.4g outside [0, %.4g] rad'
                       % (cmd.phase_lag_rad, lim.max_phase_lag_rad))
    if cmd.drive_mode not in DRIVE_MODES:
        reasons.append('drive_mode must be one of %s, got %r' % (DRIVE_MODES, cmd.drive_mode))
    try:
        amps = list(cmd.amplitudes)
        offs = list(cmd.offsets)
    except TypeError:
        reasons.append('amplitudes and offsets must be sequences')
        return reasons
    n = lim.n_joints
    if len(amps) != n:
        reasons.append('expected %d amplitudes, got %d' % (n, len(amps)))
    if len(offs) != n:
        reasons.append('expected %d offsets, got %d' % (n, len(offs)))
    for i, amp in enumerate(amps, start=1):
        if not _finite_number(amp):
            reasons.append('joint %d: amplitude must be a finite number, got %r' % (i, amp))
        elif not 0.0 <= float(amp) <= lim.amplitude_limit_rad:
            reasons.append('joint %d: amplitude %.4g outside [0, %.4g] rad'
                           % (i, amp, lim.amplitude_limit_rad))
    for i, off in enumerate(offs, start=1):
        if not _finite_number(off):
            reasons.append('joint %d: offset must be a finite number, got %r' % (i, off))
            continue
        amp = amps[i - 1] if i <= len(amps) and _finite_number(amps[i - 1]) else 0.0
        if abs(float(off)) + max(float(amp), 0.0) > lim.joint_limit_rad + 1e-12:
            reasons.append('joint %d: |offset| + amplitude = %.4g exceeds joint limit %.4g rad'
                           % (i, abs(float(off)) + float(amp), lim.joint_limit_rad))
    return reasons


@dataclass(frozen=True)
class CpgConfig:
    """CPG parameters.

    n_joints: number of joints n.
    convergence_time_s: 2 % settling time T (s) of amplitude, offset, frequency and lag
      filters; sets a = 2 * 5.834 / T (1/s).
    joint_limit_rad, amplitude_limit_rad, max_frequency_hz, max_phase_lag_rad: command limits.
    coupling_weight: w (1/(rad s)); None derives it from T (see module docstring).
    coupling_amplitude_floor_rad: r0 (rad) added to r_j in the coupling strength.
    max_substep_s: largest RK4 substep (s). The 0.5/rate bound already resolves the
      filters and the phase locking (3-6 substeps per 10 ms); the constant 2 pi f term is
      integrated exactly at any step. 5 ms against 1 ms: angles within 7e-9 rad, velocities
      within 1e-6 rad/s over frequency, lag and amplitude steps up to 8 Hz, at half the cost.
    compiled: run the equations of :mod:`tuna_cpg.cpg_kernel` (their one implementation)
      compiled by numba; False (or no numba): the same functions as plain Python, with the
      same numbers bit for bit (tested) at about 28x the cost per step
      (bench/bench_cpg_paths.py). Off by default here; the cpg node and the sweep both turn
      it on, through the one configuration they share (tuna_cpg.node_params.gait). An
      earlier note here (a wall-time board-emulator comparison in open loop swam 18-26 %
      slower with the kernel in the node, four runs of five, against three runs within 4 %
      with the numpy path) cannot come from the path's numbers, which were and are the
      same; the bench measures what else differs (the cost per step, the start-up) and that
      more command latency makes the open-loop swim faster, not slower. docs/status.md's
      later wall-time figures (compiled node): speed x 0.93-1.12 of the simulator.
    """

    n_joints: int = 3
    convergence_time_s: float = 0.5
    joint_limit_rad: float = JOINT_STOP_RAD
    amplitude_limit_rad: float = JOINT_STOP_RAD
    max_frequency_hz: float = GaitLimits.max_frequency_hz
    max_phase_lag_rad: float = GaitLimits.max_phase_lag_rad
    coupling_weight: Optional[float] = None
    coupling_amplitude_floor_rad: float = 0.1
    max_substep_s: float = 5e-3
    compiled: bool = False

    def limits(self) -> GaitLimits:
        """Command limits implied by this configuration."""
        return GaitLimits(self.n_joints, self.max_frequency_hz, self.max_phase_lag_rad,
                          self.amplitude_limit_rad, self.joint_limit_rad)

    @property
    def gain(self) -> float:
        """Filter gain a = 2 * 5.834 / T (1/s)."""
        return 2.0 * _SETTLE_2PCT / self.convergence_time_s

    @property
    def effective_coupling_weight(self) -> float:
        """w (1/(rad s)): given, or 8 / (T r0) / lambda_min of the chain Laplacian."""
        if self.coupling_weight is not None:
            return float(self.coupling_weight)
        return 8.0 / (self.convergence_time_s * self.coupling_amplitude_floor_rad
                      * _slowest_chain_mode(self.n_joints))

    def validate(self) -> list[str]:
        """Reasons why the configuration is unusable (empty list: usable)."""
        reasons = []
        if not isinstance(self.n_joints, int) or self.n_joints < 1:
            reasons.append('n_joints must be an int >= 1, got %r' % (self.n_joints,))
        for name in ('convergence_time_s', 'joint_limit_rad', 'amplitude_limit_rad',
                     'max_frequency_hz', 'max_phase_lag_rad', 'max_substep_s'):
            value = getattr(self, name)
            if not _finite_number(value) or value <= 0.0:
                reasons.append('%s must be finite and > 0, got %r' % (name, value))
        if not _finite_number(self.coupling_amplitude_floor_rad) \
                or self.coupling_amplitude_floor_rad < 0.0:
            reasons.append('coupling_amplitude_floor_rad must be finite and >= 0')
        if self.coupling_weight is None:
            if not self.coupling_amplitude_floor_rad > 0.0:
                reasons.append('coupling_amplitude_floor_rad must be > 0 when coupling_weight'
                               ' is derived')
        elif not _finite_number(self.coupling_weight) or self.coupling_weight < 0.0:
            reasons.append('coupling_weight must be finite and >= 0, got %r'
                           % (self.coupling_weight,))
        return reasons


def _slowest_chain_mode(n: int) -> float:
    # Smallest non-zero eigenvalue of the path-graph Laplacian: 2 - 2 cos(pi / n).
    if n < 2:
        return 1.0
    return 2.0 - 2.0 * math.cos(math.pi / n)


@dataclass(slots=True)
class JointReferenceSample:
    """Reference for one joint at one instant (SI units, rad). A plain record, not frozen:
    several are built per control step, and a frozen one costs about 4x as much to build.

    angle theta_i (rad), velocity theta_i' (rad/s), frequency_hz (filtered f, Hz),
    amplitude r_i and offset x_i (current oscillator states, rad), phase phi_i (oscillator
    phase wrapped to [-pi, pi), so angle = offset + amplitude sin(phase)), phase_lag_rad
    (commanded lag behind the previous joint; 0 for joint 1), drive_mode, joint (1..n).
    """

    angle: float
    velocity: float
    frequency_hz: float
    amplitude: float
    offset: float
    phase: float
    phase_lag_rad: float
    drive_mode: str
    joint: int = 1


@dataclass(frozen=True)
class CpgState:
    """Snapshot of the CPG states (copies; rad, rad/s, Hz, Hz/s)."""

    t: float
    phases: np.ndarray
    amplitudes: np.ndarray
    amplitude_rates: np.ndarray
    offsets: np.ndarray
    offset_rates: np.ndarray
    frequency_hz: float
    frequency_rate: float
    phase_lag_rad: float
    phase_lag_rate: float
    offset_bias: float


class Cpg:
    """Coupled amplitude-controlled phase oscillators with offset states (see module doc)."""

    def __init__(self, config: Optional[CpgConfig] = None, t0: float = 0.0) -> None:
        self._config = config or CpgConfig()
        reasons = self._config.validate()
        if reasons:
            raise ValueError('invalid CPG config: ' + '; '.join(reasons))
        n = self._config.n_joints
        self._n = n
        self._a = self._config.gain
        self._w = self._config.effective_coupling_weight
        self._r0 = self._config.coupling_amplitude_floor_rad
        # Fastest linear rate: filters (a) or coupling (lambda_max * w * (r + r0)).
        self._lam_max = 4.0 if n > 1 else 0.0
        self._idle = GaitCommand(0.0, 0.0, (0.0,) * n, (0.0,) * n, 'cruise')
        # One implementation of the equations (cpg_kernel): compiled, or the same function
        # as plain Python. Imported here: tools that only check commands need no numba.
        from tuna_cpg import cpg_kernel
        self._coupling = cpg_kernel.coupling
        self._substeps = cpg_kernel.substeps
        if self._config.compiled and cpg_kernel.AVAILABLE:
            cpg_kernel.warm_up()
            self._substeps = cpg_kernel.rk4_substeps
        self.reset(t0)

    # ----------------------------------------------------------------- accessors
    @property
    def config(self) -> CpgConfig:
        """The configuration in use."""
        return self._config

    @property
    def command(self) -> GaitCommand:
        """Current gait command (an idle command before the first :meth:`set_command`)."""
        return self._cmd

    @property
    def t(self) -> float:
        """Internal time (s), advanced by :meth:`step`."""
        return self._t

    @property
    def offset_bias(self) -> float:
        """Applied common offset bias b (rad)."""
        return self._bias

    @property
    def state(self) -> CpgState:
        """Copy of all oscillator states."""
        n, s = self._n, self._s
        return CpgState(self._t, s[0:n].copy(), s[n:2 * n].copy(), s[2 * n:3 * n].copy(),
                        s[3 * n:4 * n].copy(), s[4 * n:5 * n].copy(), float(s[5 * n]),
                        float(s[5 * n + 1]), float(s[5 * n + 2]), float(s[5 * n + 3]),
                        self._bias)

    # ----------------------------------------------------------------- commands
    def reset(self, t: float = 0.0) -> None:
        """Return to rest (all states zero, idle command, no bias) at time t (s)."""
        if not _finite_number(t):
            raise ValueError('t must be finite, got %r' % (t,))
        self._t = float(t)
        self._s = np.zeros(5 * self._n + 4)
        self._cmd = self._idle
        self._bias = 0.0
        self._update_targets()

    def set_command(self, cmd: GaitCommand) -> None:
        """Adopt a new gait command; raises ValueError listing the reasons if it is invalid.

        The bias is re-clamped to the new command's feasible range. At rest (all amplitudes
        and their rates zero) the frequency, lag and phases are set directly to the command:
        the output does not depend on them then, so this is seamless and avoids a
        phase-locking transient at start-up.
        """
        reasons = validate_command(cmd, self._config)
        if reasons:
            raise ValueError('gait command refused: ' + '; '.join(reasons))
        self._cmd = GaitCommand(float(cmd.frequency_hz), float(cmd.phase_lag_rad),
                                tuple(float(a) for a in cmd.amplitudes),
                                tuple(float(o) for o in cmd.offsets), cmd.drive_mode)
        n, s = self._n, self._s
        if np.all(np.abs(s[n:3 * n]) <= _REST_EPS):
            s[5 * n] = self._cmd.frequency_hz
            s[5 * n + 1] = 0.0
            s[5 * n + 2] = self._cmd.phase_lag_rad
            s[5 * n + 3] = 0.0
            s[0:n] = np.array([wrap_angle(s[0] - i * self._cmd.phase_lag_rad)
                               for i in range(n)])
        self._bias = self._clamp_bias(self._bias)
        self._update_targets()

    def bias_limits(self) -> tuple[float, float]:
        """Feasible range of the common offset bias for the current command (rad)."""
        return bias_limits(self._cmd.amplitudes, self._cmd.offsets,
                           self._config.joint_limit_rad)

    def set_offset_bias(self, bias: float) -> float:
        """Set the common offset bias b (rad), clamped so the joint limits hold; returns b."""
        if not _finite_number(bias):
            raise ValueError('bias must be finite, got %r' % (bias,))
        self._bias = self._clamp_bias(float(bias))
        self._update_targets()
        return self._bias

    def _clamp_bias(self, bias: float) -> float:
        lo, hi = self.bias_limits()
        return min(max(bias, lo), hi)

    def _update_targets(self) -> None:
        c = self._cmd
        self._target_r = np.array(c.amplitudes, dtype=float)
        self._target_r_max = max(self._target_r.tolist())
        self._target_x = np.array(c.offsets, dtype=float) + self._bias
        self._target_f = c.frequency_hz
        self._target_lag = c.phase_lag_rad

    # ----------------------------------------------------------------- dynamics
    def _n_substeps(self, dt: float) -> int:
        n = self._n
        r_max = max(max(map(abs, self._s[n:2 * n].tolist())), self._target_r_max)
        rate = max(self._a, self._lam_max * self._w * (r_max + self._r0))
        h = min(self._config.max_substep_s, 0.5 / rate)
        return max(1, int(math.ceil(dt / h - 1e-9)))

    def step(self, dt: float) -> list[JointReferenceSample]:
        """Advance by dt (s) with RK4 substeps and return the references at the new time."""
        fast_ok = type(dt) is float and 0.0 < dt < math.inf  # the common case, checked first
        if not fast_ok and not (_finite_number(dt) and dt > 0.0):
            raise ValueError('dt must be finite and > 0, got %r' % (dt,))
        n_sub = self._n_substeps(dt)
        # RK4 substeps, the phases wrapped to [-pi, pi) (cpg_kernel.substeps).
        self._s = self._substeps(self._s, n_sub, dt / n_sub, self._n, self._a, self._w,
                                 self._r0, self._target_r, self._target_x,
                                 float(self._target_f), float(self._target_lag))
        self._t += dt
        return self.sample()

    def sample(self) -> list[JointReferenceSample]:
        """References at the current time without advancing.

        theta_i = x_i + r_i sin(phi_i),
        theta_i' = x_i' + r_i' sin(phi_i) + r_i cos(phi_i) phi_i'   (phi_i' from the coupling).
        """
        n = self._n
        # Plain floats: on a state this small numpy's per-call cost dominates.
        s = self._s.tolist()
        f, lag = s[5 * n], s[5 * n + 2]
        w, r0 = self._w, self._r0
        cmd = self._cmd
        coupling = self._coupling
        out = []
        for i in range(n):
            phi, r, rd, x, xd = s[i], s[n + i], s[2 * n + i], s[3 * n + i], s[4 * n + i]
            phid = 2.0 * math.pi * f + coupling(s, i, n, w, r0, lag)
            sin_p, cos_p = math.sin(phi), math.cos(phi)
            out.append(JointReferenceSample(x + r * sin_p, xd + rd * sin_p + r * cos_p * phid,
                                            f, r, x, phi, cmd.phase_lag_rad if i > 0 else 0.0,
                                            cmd.drive_mode, i + 1))
        return out

    def run(self, duration: float, dt: float) -> dict:
        """Convenience: step ``round(duration / dt)`` times; arrays t, angle, velocity (n cols).

        Intended for tests and offline tools.
        """
        steps = int(round(duration / dt))
        t = np.empty(steps)
        ang = np.empty((steps, self._n))
        vel = np.empty((steps, self._n))
        for k in range(steps):
            out = self.step(dt)
            t[k] = self._t
            ang[k] = [o.angle for o in out]
            vel[k] = [o.velocity for o in out]
        return {'t': t, 'angle': ang, 'velocity': vel}
