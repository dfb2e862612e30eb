"""Gait-level (multivariable) swing corrector: makes the coupled chain follow the CPG.

No ROS; explicit times. At a fixed gait frequency each joint i swings as

  theta_i(t) = x_i + Im(y_i e^{i phi_i(t)}) = x_i + |y_i| sin(phi_i + arg y_i)      (rad)

with phi_i the joint's CPG phase and y_i its complex swing amplitude (rad; the estimate
SwingEstimate gives y_i = A_i e^{i delta_i}). The servo of joint i is given the complex
reference r_i = z_i + c_i, where z_i = A_i (real: the commanded amplitude, no phase error)
and c_i is this corrector's output, i.e. the servo reference angle is

  theta_r,i = x_i + Re(r_i) sin(phi_i) + Im(r_i) cos(phi_i).

The correction is a prior part that follows the CPG's filtered frequency f and amplitude
a_i plus a learned part d_i:

  c_i = P_i(f) a_i / a_nom,i + d_i,

P a per-frequency table of corrections found at the nominal amplitudes a_nom (linear
interpolation in f; zero if none), so a frequency or amplitude step moves the correction
with the CPG's own smooth transition instead of after a few Newton steps.

The chain couples the joints: y = F(r) with a strongly non-diagonal Jacobian (and F is not
complex-linear: quadratic drag, coil saturation), so the corrector works on the real vector
v(r) = (Re r_1, Im r_1, ..., Re r_n, Im r_n) in R^{2n} and a real 2n x 2n Jacobian
J ~ dv(y) / dv(r). Once every joint has an estimate whose window began at least
``settle_periods`` periods after the last change, it takes a damped Newton step

  dr = K J^{-1} (v(z) - v(y)),       d <- d + dr,     |c_i| <= max_correction_rad,

and refines J online by Broyden's rank-one secant update from the last two steps,

  J <- J + theta (Dy - J Dr) Dr^T / (Dr^T Dr)  (only if |Dr| >= min_update_rad),

with theta = 1 unless the update would shrink det J below min_det_ratio of itself or turn
its sign (a safeguard after Powell's for Broyden's method): det J+ / det J = 1 + theta (tau -
1) with tau = Dr^T J^-1 Dy / (Dr^T Dr), so for tau < min_det_ratio theta = (1 -
min_det_ratio) / (1 - tau) holds the ratio at min_det_ratio. Noisy estimates (a lossy link
thins their windows) otherwise can push J towards singular, and the Newton step then
throws the correction to its bound. The defaults (min_update_rad 0.03, min_det_ratio 0.2)
come from bench/bench_lossy_link.py: at 1 % corrupted bytes, 10 seeds of 16 s on simulated
time, 9 within 5 % and 0.02 pi, worst 5.9 % and 0.008 pi (the plain update from 0.01 rad: 7,
worst 52.9 % and 0.152 pi; min_det_ratio 0.2 alone: 8, 11.4 % and 0.050 pi).

J starts from a prior (a per-frequency table, linear interpolation in f; identity if none)
and, with d = 0, when the commanded frequency moves by more than frequency_tolerance_hz.
The learned part reaches the servo reference through a first-order smoother (smoothing_s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from tuna_common.constants import FIG17_AMPLITUDES_RAD
from tuna_cpg.cpg import JointReferenceSample

__all__ = ['SwingCorrectorConfig', 'SwingCorrector', 'complex_to_real', 'real_to_complex']


def complex_to_real(z: Sequence[complex]) -> np.ndarray:
    """(z_1..z_n) -> (Re z_1, Im z_1, ..., Re z_n, Im z_n)."""
    z = np.asarray(z, dtype=complex)
    out = np.empty(2 * z.size)
    out[0::2], out[1::2] = z.real, z.imag
    return out


def real_to_complex(v: np.ndarray) -> np.ndarray:
    """Inverse of :func:`complex_to_real`."""
    return np.asarray(v[0::2], dtype=float) + 1j * np.asarray(v[1::2], dtype=float)


@dataclass(frozen=True)
class SwingCorrectorConfig:
    """Parameters of :class:`SwingCorrector`.

    n_joints: n. gain: Newton step fraction K (0..1; 0 = hold the correction).
    settle_periods: swing periods (1/f) after a step before an estimate window may begin.
    max_correction_rad: bound on |c_i| (rad). smoothing_s: time constant (s) of the smoother
    between the correction and the servo reference. min_update_rad: smallest |Dr| (rad) used
    for a Broyden update. min_det_ratio: the least det J+ / det J an update may leave (0: no
    safeguard, the plain update). frequency_tolerance_hz: a larger change of the commanded
    frequency resets J to the prior. min_amplitude_rad: commanded amplitudes below it count as zero
    (the joint is still corrected towards y_i = 0). prior: {frequency Hz: 2n x 2n nested
    list} Jacobian table (empty: identity). correction_prior: {frequency Hz: n complex}
    corrections P at the amplitudes nominal_amplitudes (rad) (empty: none).
    gap_periods: an estimate arriving more than max(gap_periods / f, gap_periods x the
    joint's previous interval) after the previous one of its joint (or an invalid one after
    the first update) marks a disturbance, e.g. lost feedback: the windows so far and the
    secant pair are dropped and the settle time restarts, so neither the Newton step nor the
    Jacobian update ever mixes samples from both sides of an outage. The interval rule
    adapts to the estimator's cadence (one period, or 1024 samples).
    """

    n_joints: int = 3
    gain: float = 0.7
    settle_periods: float = 1.0
    max_correction_rad: float = 0.8
    smoothing_s: float = 0.05
    min_update_rad: float = 0.03
    min_det_ratio: float = 0.2
    frequency_tolerance_hz: float = 0.05
    min_amplitude_rad: float = 0.005
    prior: Dict[float, list] = field(default_factory=dict)
    correction_prior: Dict[float, list] = field(default_factory=dict)
    nominal_amplitudes: tuple = FIG17_AMPLITUDES_RAD
    gap_periods: float = 2.5

    def validate(self) -> List[str]:
        """Reasons why the configuration is unusable (empty list: usable)."""
        reasons = []
        if not isinstance(self.n_joints, int) or self.n_joints < 1:
            reasons.append('n_joints must be an int >= 1')
        if not (math.isfinite(self.gain) and 0.0 <= self.gain <= 1.0):
            reasons.append('gain must be in [0, 1], got %r' % (self.gain,))
        for name in ('settle_periods', 'max_correction_rad', 'smoothing_s', 'min_update_rad',
                     'frequency_tolerance_hz', 'min_amplitude_rad', 'gap_periods'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                reasons.append('%s must be finite and >= 0, got %r' % (name, value))
        m = 2 * self.n_joints if isinstance(self.n_joints, int) else 0
        for f, jac in self.prior.items():
            if np.shape(jac) != (m, m) or not np.all(np.isfinite(jac)):
                reasons.append('prior at %r Hz must be a finite %d x %d matrix' % (f, m, m))
        for f, c in self.correction_prior.items():
            if np.shape(c) != (self.n_joints,) or not np.all(np.isfinite(c)):
                reasons.append('correction_prior at %r Hz must be %r finite values'
                               % (f, self.n_joints))
        if not (isinstance(self.min_det_ratio, (int, float))
                and 0.0 <= self.min_det_ratio < 1.0):
            reasons.append('min_det_ratio must be in [0, 1), got %r' % (self.min_det_ratio,))
        if self.correction_prior and (len(self.nominal_amplitudes) != self.n_joints
                                      or min(self.nominal_amplitudes) <= 0.0):
            reasons.append('nominal_amplitudes must be n values > 0')
        return reasons


def _secant_weight(jac: np.ndarray, dr: np.ndarray, dy: np.ndarray, norm2: float,
                   min_ratio: float) -> float:
    """theta of the safeguarded Broyden update (module doc): 1, or the fraction that leaves
    det J+ / det J = min_ratio where the full update would leave less."""
    if min_ratio <= 0.0:
        return 1.0
    try:
        tau = float(dr @ np.linalg.solve(jac, dy)) / norm2
    except np.linalg.LinAlgError:
        return 1.0
    return 1.0 if tau >= min_ratio else (1.0 - min_ratio) / (1.0 - tau)


@dataclass
class _Estimate:
    t: float
    value: complex


class SwingCorrector:
    """Damped Newton / Broyden corrector of the servo references (see module doc)."""

    def __init__(self, config: Optional[SwingCorrectorConfig] = None) -> None:
        self._config = config or SwingCorrectorConfig()
        reasons = self._config.validate()
        if reasons:
            raise ValueError('invalid swing corrector config: ' + '; '.join(reasons))
        self._n = self._config.n_joints
        self._prior_f = np.array(sorted(self._config.prior), dtype=float)
        self._prior_j = np.array([self._config.prior[f] for f in sorted(self._config.prior)],
                                 dtype=float).reshape(-1, 2 * self._n, 2 * self._n)
        cp = self._config.correction_prior
        self._cprior_f = np.array(sorted(cp), dtype=float)
        self._cprior = np.array([cp[f] for f in sorted(cp)], dtype=complex).reshape(-1, self._n)
        self._nominal = (np.array(self._config.nominal_amplitudes, dtype=float)
                         if cp else np.ones(self._n))
        self._nominal_f = tuple(float(a) for a in self._nominal)
        self._cprior_memo: tuple = (math.nan, None)
        self.reset()

    # ----------------------------------------------------------------- accessors
    @property
    def config(self) -> SwingCorrectorConfig:
        """The configuration in use."""
        return self._config

    @property
    def correction(self) -> np.ndarray:
        """Correction c = P(f) z / a_nom + d at the commanded f and z (complex, rad)."""
        return self._prior_part(self._f or 0.0, self._z.real) + self._c

    @property
    def learned_correction(self) -> np.ndarray:
        """Learned part d (complex, rad), a copy."""
        return self._c.copy()

    def correction_prior(self, frequency_hz: float) -> np.ndarray:
        """P(f) (complex, rad): table interpolated linearly, clamped; zero if none."""
        if self._cprior_f.size == 0:
            return np.zeros(self._n, dtype=complex)
        if frequency_hz != self._cprior_memo[0]:
            # The servo path asks for every joint at every step, mostly at one frequency.
            p = np.array([np.interp(frequency_hz, self._cprior_f, self._cprior[:, i].real)
                          + 1j * np.interp(frequency_hz, self._cprior_f,
                                           self._cprior[:, i].imag)
                          for i in range(self._n)])
            self._cprior_memo = (frequency_hz, p)
        return self._cprior_memo[1].copy()

    def _prior_part(self, frequency_hz: float, amplitudes: np.ndarray) -> np.ndarray:
        return self.correction_prior(frequency_hz) * (np.asarray(amplitudes) / self._nominal)

    @property
    def jacobian(self) -> np.ndarray:
        """Current Jacobian estimate J (2n x 2n), a copy."""
        return self._jac.copy()

    @property
    def updates(self) -> int:
        """Number of Newton steps taken since the last reset."""
        return self._updates

    def prior_jacobian(self, frequency_hz: float) -> np.ndarray:
        """Prior J at a frequency (Hz): table interpolated linearly, clamped at its ends."""
        m = 2 * self._n
        if self._prior_f.size == 0:
            return np.eye(m)
        if self._prior_f.size == 1:
            return self._prior_j[0].copy()
        out = np.empty((m, m))
        for a in range(m):
            for b in range(m):
                out[a, b] = np.interp(frequency_hz, self._prior_f, self._prior_j[:, a, b])
        return out

    # ----------------------------------------------------------------- inputs
    def reset(self) -> None:
        """Forget corrections, estimates and the learned Jacobian."""
        n = self._n
        self._c = np.zeros(n, dtype=complex)
        self._cs = np.zeros(n, dtype=complex)
        self._z = np.zeros(n, dtype=complex)
        self._f: Optional[float] = None
        self._jac = np.eye(2 * n)
        self._est: List[Optional[_Estimate]] = [None] * n
        self._prev_t: List[Optional[float]] = [None] * n
        self._interval: List[Optional[float]] = [None] * n
        self._t_change: Optional[float] = None
        self._last_r: Optional[np.ndarray] = None
        self._last_y: Optional[np.ndarray] = None
        self._updates = 0

    def set_command(self, t: float, frequency_hz: float, amplitudes: Sequence[float]) -> None:
        """A new commanded frequency (Hz) and amplitudes A_i (rad) at time t (s)."""
        z = np.array([a if a >= self._config.min_amplitude_rad else 0.0 for a in amplitudes],
                     dtype=complex)
        if z.size != self._n:
            raise ValueError('expected %d amplitudes, got %d' % (self._n, z.size))
        freq_moved = (self._f is None
                      or abs(frequency_hz - self._f) > self._config.frequency_tolerance_hz)
        if freq_moved:
            self._jac = self.prior_jacobian(frequency_hz)
            self._f = float(frequency_hz)
            self._c = np.zeros(self._n, dtype=complex)
        if freq_moved or np.any(z != self._z):
            self._last_r = self._last_y = None  # the secant pair spans a change of plant
            self._t_change = float(t)
        self._z = z

    def set_correction(self, c: Sequence[complex]) -> None:
        """Impose the learned part d (complex, rad), e.g. for identification with gain 0."""
        self._c = self._clip(np.asarray(c, dtype=complex))
        self._cs = self._c.copy()

    def add_estimate(self, joint: int, t: float, amplitude: float, phase: float,
                     valid: bool = True) -> None:
        """Swing estimate of joint (1..n) whose window ended at t (s): A (rad), delta (rad,
        relative to the joint's CPG phase, + = leads). Invalid or non-finite ones are
        ignored."""
        if not 1 <= joint <= self._n:
            raise ValueError('joint %r outside 1..%d' % (joint, self._n))
        if not math.isfinite(t):
            return
        prev_t = self._prev_t[joint - 1]
        if prev_t is not None and t == prev_t:
            return  # the same window again (a controller repeats its latest estimate)
        interval = None if prev_t is None else t - prev_t
        k = self._config.gap_periods
        gap = (interval is not None and self._f is not None and self._f > 0.0
               and self._interval[joint - 1] is not None
               and interval > max(k / self._f, k * self._interval[joint - 1]))
        self._prev_t[joint - 1] = t
        if interval is not None and not gap:
            self._interval[joint - 1] = interval
        usable = valid and math.isfinite(amplitude) and math.isfinite(phase)
        if gap or (not usable and self._updates > 0):
            self._disturbed(t)
        if not usable:
            return
        self._est[joint - 1] = _Estimate(float(t), amplitude * complex(math.cos(phase),
                                                                       math.sin(phase)))

    def _disturbed(self, t: float) -> None:
        """Forget the estimate windows and the secant pair; settle again from t (s)."""
        self._est = [None] * self._n
        self._last_r = self._last_y = None
        self._t_change = float(t)

    def add_swing_estimate(self, joint: int, estimate) -> None:
        """:meth:`add_estimate` from a joint controller's SwingEstimate (None: nothing)."""
        if estimate is not None:
            self.add_estimate(joint, estimate.t, estimate.amplitude, estimate.phase,
                              estimate.valid)

    # ----------------------------------------------------------------- stepping
    def update(self, t: float) -> bool:
        """Take a Newton step if every joint has a settled estimate; True if one was taken."""
        cfg = self._config
        if self._f is None or self._t_change is None or self._f <= 0.0 or cfg.gain <= 0.0:
            return False
        period = 1.0 / self._f
        start = self._t_change + cfg.settle_periods * period + 3.0 * cfg.smoothing_s
        if any(e is None or e.t - period < start - 1e-9 for e in self._est):
            return False
        y = complex_to_real([e.value for e in self._est if e is not None])
        r = complex_to_real(self._z + self.correction)
        if self._last_r is not None and self._last_y is not None:
            dr, dy = r - self._last_r, y - self._last_y
            norm2 = float(dr @ dr)
            if norm2 >= cfg.min_update_rad ** 2:
                self._jac = self._jac + _secant_weight(self._jac, dr, dy, norm2,
                                                       cfg.min_det_ratio) * np.outer(
                    dy - self._jac @ dr, dr) / norm2
        self._last_r, self._last_y = r, y
        err = complex_to_real(self._z) - y
        try:
            step = np.linalg.solve(self._jac, err)
        except np.linalg.LinAlgError:
            self._jac = self.prior_jacobian(self._f)
            step = np.linalg.solve(self._jac, err)
        prior = self._prior_part(self._f, self._z.real)
        self._c = self._clip(prior + self._c + cfg.gain * real_to_complex(step)) - prior
        self._t_change = float(t)
        self._updates += 1
        return True

    def _clip(self, c: np.ndarray) -> np.ndarray:
        lim = self._config.max_correction_rad
        mag = np.abs(c)
        scale = np.where(mag > lim, lim / np.maximum(mag, 1e-300), 1.0)
        return c * scale

    def smooth(self, dt: float) -> None:
        """Advance the smoother by dt (s): cs <- cs + dt / (tau + dt) (c - cs)."""
        tau = self._config.smoothing_s
        k = 1.0 if tau <= 0.0 else dt / (tau + dt)
        self._cs = self._cs + k * (self._c - self._cs)

    def corrected_samples(self, refs: Sequence) -> list:
        """The servo references of all joints: CPG samples (tuna_cpg.cpg.JointReferenceSample)
        with angle and velocity corrected by :meth:`corrected`, the rest unchanged."""
        out = []
        for r in refs:
            a, v = self.corrected(r.joint, r.angle, r.velocity, r.phase, r.frequency_hz,
                                  r.amplitude)
            # Built directly: dataclasses.replace costs more than the correction.
            out.append(JointReferenceSample(a, v, r.frequency_hz, r.amplitude, r.offset,
                                            r.phase, r.phase_lag_rad, r.drive_mode, r.joint))
        return out

    def corrected(self, joint: int, angle: float, velocity: float, phase: float,
                  frequency_hz: float, amplitude: float) -> tuple[float, float]:
        """Servo reference (angle rad, velocity rad/s) of joint (1..n) from its CPG output
        (angle, velocity), phase phi, filtered frequency f (Hz) and amplitude a (rad), with
        cs = P(f) a / a_nom + smoothed d:

        theta_r = theta + Re(cs) sin(phi) + Im(cs) cos(phi),
        theta_r' = theta' + 2 pi f (Re(cs) cos(phi) - Im(cs) sin(phi))   (P' neglected).
        """
        i = joint - 1
        cs = complex(self._cs[i])
        if self._cprior_f.size:
            if frequency_hz != self._cprior_memo[0]:
                self.correction_prior(frequency_hz)  # refreshes the memo
            prior = complex(self._cprior_memo[1][i])
            cs = cs + prior * amplitude / self._nominal_f[i]
        s, co = math.sin(phase), math.cos(phase)
        w = 2.0 * math.pi * frequency_hz
        return (angle + cs.real * s + cs.imag * co,
                velocity + w * (cs.real * co - cs.imag * s))
