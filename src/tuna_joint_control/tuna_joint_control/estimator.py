"""Swing estimators: frequency, amplitude, zero offset and phase of a swinging joint.

The measured angle is modelled as y(t) = x + A sin(phi_ref(t) + delta) + noise, where
phi_ref is the joint's CPG oscillator phase (rad). Both estimators report

  frequency_hz (Hz), amplitude A (rad), offset x (rad), phase delta (rad, wrapped to
  [-pi, pi), positive = the joint leads its reference; NaN without a reference).

FftSwingEstimator ('paper' mode, section 3 of the paper): groups of N samples at Fs
(defaults N = 1024, Fs = 100 Hz, so the bin spacing is Fr = Fs / N = 0.098 Hz).
  * offset: window-weighted mean sum(w y) / sum(w). The plain mean of a group that holds a
    non-integer number of cycles is off by up to A / (pi * cycles) (1.5 % of A at 2 Hz);
    the Hann-weighted mean leaks only ~1e-4 A.
  * Hann window (periodic), FFT of y - offset, peak bin k in [f_min, Fs/2).
  * frequency: f = (k + d) Fr with the two-bin Hann interpolation
        alpha = |Y[k+-1]| / |Y[k]| (larger neighbour),  d = +-(2 alpha - 1) / (alpha + 1),
    which is exact for a single tone under the Hann kernel |W(d)| ~ sinc(d) / (1 - d^2)
    (a parabola through the magnitudes is biased by up to ~0.05 bin for Hann).
  * amplitude: A = 2 |Y[k]| / sum(w) * (1 - d^2) / sinc(d)   (scalloping correction).
  * phase: delta = arg(Y[k] conj(R[k])), R the FFT of sin(phi_ref) over the same samples and
    window; both tones share frequency and window, so the window's phase factors cancel.
  Hann rather than rectangular: the group does not hold a whole number of cycles, and the
  rectangular window's -13 dB sidelobes (and its negative-frequency image at k ~ 20) bias
  both interpolation and amplitude by several per cent.

FastSwingEstimator ('fast' mode): phase-locked least squares over the last whole reference
period(s):  y_n = c0 + cs sin(phi_n) + cc cos(phi_n)  ->  x = c0, A = hypot(cs, cc),
delta = atan2(cc, cs). The normal equations are accumulated per reference cycle (a cycle ends
when the unwrapped reference phase has advanced 2 pi since the cycle began), so every update
costs O(1) per sample and the estimate arrives once per period with a latency of one period.
Frequency: cycles / elapsed time of the reference plus the drift of delta between updates,
f = f_ref + wrap(delta_k - delta_{k-1}) / (2 pi (t_k - t_{k-1})).

Both estimators set ``converged`` once the last ``stable_updates`` estimates are valid and
agree within tolerance. Samples carry explicit times; no clock reads.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Deque, Optional

import numpy as np
from tuna_common.constants import CONTROL_RATE_HZ


@dataclass(frozen=True)
class SwingEstimate:
    """One swing estimate (Hz, rad); t (s) is the time of the window's last sample."""

    frequency_hz: float
    amplitude: float
    offset: float
    phase: float
    valid: bool
    t: float
    converged: bool = False


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class _Convergence:
    """Tracks whether the last ``n`` estimates are valid and mutually consistent."""

    def __init__(self, n: int, amp_rel: float, amp_abs: float, offset_abs: float,
                 phase_abs: float, freq_abs: float) -> None:
        if n < 1:
            raise ValueError('stable_updates must be >= 1')
        self._n = n
        self._tol = (amp_rel, amp_abs, offset_abs, phase_abs, freq_abs)
        self._hist: Deque[SwingEstimate] = deque(maxlen=n)

    def reset(self) -> None:
        self._hist.clear()

    def push(self, est: SwingEstimate) -> bool:
        self._hist.append(est)
        if len(self._hist) < self._n or not all(e.valid for e in self._hist):
            return False
        amp_rel, amp_abs, off_abs, ph_abs, f_abs = self._tol
        amps = [e.amplitude for e in self._hist]
        if max(amps) - min(amps) > max(amp_rel * max(amps), amp_abs):
            return False
        offs = [e.offset for e in self._hist]
        if max(offs) - min(offs) > off_abs:
            return False
        freqs = [e.frequency_hz for e in self._hist]
        if max(freqs) - min(freqs) > f_abs:
            return False
        phases = [e.phase for e in self._hist]
        if all(math.isfinite(p) for p in phases):
            ref = phases[-1]
            if max(abs(_wrap(p - ref)) for p in phases) > ph_abs:
                return False
        return True


class _EstimatorBase:
    """What both estimators report: the latest estimate and whether it has converged."""

    _latest: Optional[SwingEstimate] = None

    @property
    def latest(self) -> Optional[SwingEstimate]:
        """Most recent estimate, or None."""
        return self._latest

    @property
    def converged(self) -> bool:
        """True if the latest estimate passed the convergence test."""
        return self._latest is not None and self._latest.converged


class FftSwingEstimator(_EstimatorBase):
    """Group-wise FFT swing estimator ('paper' mode); see the module docstring."""

    def __init__(self, sample_rate_hz: float = CONTROL_RATE_HZ, n_samples: int = 1024,
                 hop: Optional[int] = None, min_frequency_hz: float = 0.3,
                 min_amplitude: float = 1e-3, stable_updates: int = 3,
                 amplitude_tolerance: float = 0.02, offset_tolerance: float = 2e-3,
                 phase_tolerance: float = 0.05) -> None:
        """Fs (Hz), N samples per group, hop (samples between groups, default N: disjoint
        groups as in the paper), lowest searched frequency (Hz), smallest valid amplitude
        (rad), and the convergence test (relative amplitude, rad, rad)."""
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ValueError('sample_rate_hz must be finite and > 0')
        if int(n_samples) != n_samples or n_samples < 16:
            raise ValueError('n_samples must be an integer >= 16')
        hop = n_samples if hop is None else hop
        if int(hop) != hop or not 1 <= hop <= n_samples:
            raise ValueError('hop must be an integer in [1, n_samples]')
        self.sample_rate_hz = float(sample_rate_hz)
        self.n_samples = int(n_samples)
        self.hop = int(hop)
        self.min_amplitude = float(min_amplitude)
        self._k_min = max(2, int(math.ceil(min_frequency_hz / self.resolution_hz)))
        n = np.arange(self.n_samples)
        self._window = 0.5 - 0.5 * np.cos(2.0 * math.pi * n / self.n_samples)
        self._wsum = float(self._window.sum())
        self._y: Deque[float] = deque(maxlen=self.n_samples)
        self._ref: Deque[float] = deque(maxlen=self.n_samples)
        self._t_last: Optional[float] = None
        self._since = 0
        self._latest: Optional[SwingEstimate] = None
        self._conv = _Convergence(stable_updates, amplitude_tolerance, min_amplitude,
                                  offset_tolerance, phase_tolerance, self.resolution_hz / 4.0)

    @property
    def resolution_hz(self) -> float:
        """Bin spacing Fr = Fs / N (Hz)."""
        return self.sample_rate_hz / self.n_samples

    def reset(self) -> None:
        """Drop the partial group and the convergence history (keep nothing from before)."""
        self._y.clear()
        self._ref.clear()
        self._t_last = None
        self._since = 0
        self._latest = None
        self._conv.reset()

    def add_sample(self, t: float, angle: float,
                   ref_phase: Optional[float] = None) -> Optional[SwingEstimate]:
        """Add the sample taken at t (s); returns a new estimate when a group completes.

        Samples must arrive at Fs; a gap longer than 1.5 / Fs (or a non-finite value)
        restarts the group, because the FFT assumes uniform spacing.
        """
        if not (math.isfinite(t) and math.isfinite(angle)):
            self._restart()
            return None
        if self._t_last is not None:
            gap = t - self._t_last
            if gap <= 0.0:
                raise ValueError('sample times must increase (got %r after %r)'
                                 % (t, self._t_last))
            if gap > 1.5 / self.sample_rate_hz:
                self._restart()
        self._t_last = t
        has_ref = ref_phase is not None and math.isfinite(ref_phase)
        self._y.append(float(angle))
        self._ref.append(math.sin(ref_phase) if has_ref else math.nan)
        self._since += 1
        if len(self._y) < self.n_samples or self._since < self.hop:
            return None
        self._since = 0
        est = self._estimate(t)
        self._latest = est
        return est

    def _restart(self) -> None:
        self._y.clear()
        self._ref.clear()
        self._t_last = None
        self._since = 0

    def _estimate(self, t: float) -> SwingEstimate:
        y = np.fromiter(self._y, float, self.n_samples)
        w = self._window
        offset = float(np.dot(w, y) / self._wsum)
        spec = np.fft.rfft(w * (y - offset))
        mag = np.abs(spec)
        k_hi = len(mag) - 2
        if self._k_min > k_hi:
            return self._finish(SwingEstimate(math.nan, 0.0, offset, math.nan, False, t))
        k = self._k_min + int(np.argmax(mag[self._k_min:k_hi + 1]))
        m0 = mag[k]
        if m0 <= 0.0:
            return self._finish(SwingEstimate(math.nan, 0.0, offset, math.nan, False, t))
        if mag[k + 1] >= mag[k - 1]:
            alpha = mag[k + 1] / m0
            d = (2.0 * alpha - 1.0) / (alpha + 1.0)
        else:
            alpha = mag[k - 1] / m0
            d = -(2.0 * alpha - 1.0) / (alpha + 1.0)
        d = min(max(d, -0.5), 0.5)
        freq = (k + d) * self.resolution_hz
        amplitude = 2.0 * m0 / self._wsum * (1.0 - d * d) / float(np.sinc(d))
        ref = np.fromiter(self._ref, float, self.n_samples)
        if np.all(np.isfinite(ref)):
            r_k = np.fft.rfft(w * ref)[k]
            phase = _wrap(float(np.angle(spec[k] * np.conj(r_k))))
        else:
            phase = math.nan
        # A peak that does not stand out of the (median) floor is noise, not a swing.
        floor = float(np.median(mag[1:]))
        valid = bool(amplitude >= self.min_amplitude and m0 > 10.0 * floor)
        return self._finish(SwingEstimate(freq, float(amplitude), offset, phase, valid, t))

    def _finish(self, est: SwingEstimate) -> SwingEstimate:
        conv = self._conv.push(est)
        return SwingEstimate(est.frequency_hz, est.amplitude, est.offset, est.phase, est.valid,
                             est.t, conv)


class _CycleSums:
    """Normal-equation sums of one reference cycle."""

    __slots__ = ('_m', '_b', 'count', 't_first', 't_last', 'u_first', 'u_last', 'progress')

    def __init__(self) -> None:
        # Normal-equation sums of the basis (1, sin, cos) as plain floats: a numpy call per
        # sample costs more than the arithmetic. m() / b() give them as arrays.
        self._m = [0.0] * 9
        self._b = [0.0] * 3
        self.count = 0
        self.t_first = math.nan
        self.t_last = math.nan
        self.u_first = math.nan
        self.u_last = math.nan
        self.progress = 0.0

    def add(self, t: float, y: float, s: float, c: float, unwrapped: float) -> None:
        # Sums of v v^T and y v, v = (1, s, c), unrolled (m is symmetric; products with the
        # constant 1 left out, they are exact).
        m, b = self._m, self._b
        b[0] += y
        b[1] += y * s
        b[2] += y * c
        ss, sc, cc = s * s, s * c, c * c
        m[0] += 1.0
        m[1] += s
        m[2] += c
        m[3] += s
        m[4] += ss
        m[5] += sc
        m[6] += c
        m[7] += sc
        m[8] += cc
        if self.count == 0:
            self.t_first = t
            self.u_first = unwrapped
        self.t_last = t
        self.u_last = unwrapped
        self.count += 1

    def m(self) -> np.ndarray:
        """Sum of v v^T (3 x 3), v = (1, sin, cos)."""
        return np.array(self._m).reshape(3, 3)

    def b(self) -> np.ndarray:
        """Sum of y v (3,)."""
        return np.array(self._b)


class FastSwingEstimator(_EstimatorBase):
    """Phase-locked least-squares swing estimator ('fast' mode); see the module docstring."""

    def __init__(self, periods: int = 1, min_amplitude: float = 1e-3,
                 min_samples_per_period: int = 8, stable_updates: int = 2,
                 amplitude_tolerance: float = 0.02, offset_tolerance: float = 2e-3,
                 phase_tolerance: float = 0.05, frequency_tolerance_hz: float = 0.05,
                 max_gap_s: float = 0.1) -> None:
        """Window of ``periods`` whole reference periods (1 or 2 typical), smallest valid
        amplitude (rad), minimum samples per period, convergence test, and the largest gap
        between samples (s) before the window restarts."""
        if int(periods) != periods or periods < 1:
            raise ValueError('periods must be an integer >= 1')
        self.periods = int(periods)
        self.min_amplitude = float(min_amplitude)
        self.min_samples_per_period = int(min_samples_per_period)
        self.max_gap_s = float(max_gap_s)
        self._conv = _Convergence(stable_updates, amplitude_tolerance, min_amplitude,
                                  offset_tolerance, phase_tolerance, frequency_tolerance_hz)
        self.reset()

    def reset(self) -> None:
        """Drop all cycles and the convergence history."""
        self._cycles: Deque[_CycleSums] = deque(maxlen=self.periods)
        self._current = _CycleSums()
        self._t_last: Optional[float] = None
        self._phase_last: Optional[float] = None
        self._unwrapped = 0.0
        self._latest: Optional[SwingEstimate] = None
        self._prev_valid: Optional[SwingEstimate] = None
        self._conv.reset()

    def add_sample(self, t: float, angle: float, ref_phase: float) -> Optional[SwingEstimate]:
        """Add a sample (s, rad, rad); returns a new estimate when a reference period ends.

        Samples may be irregular in time; they must advance the reference phase by less than
        pi between calls. A gap over max_gap_s, a backwards phase jump or a non-finite value
        restarts the window.
        """
        if not (math.isfinite(t) and math.isfinite(angle) and math.isfinite(ref_phase)):
            self._restart()
            return None
        if self._t_last is not None:
            if t <= self._t_last:
                raise ValueError('sample times must increase (got %r after %r)'
                                 % (t, self._t_last))
            step = _wrap(ref_phase - self._phase_last)
            if t - self._t_last > self.max_gap_s or step < -0.5:
                self._restart()
            else:
                self._current.progress += step
                self._unwrapped += step
        self._t_last = t
        self._phase_last = ref_phase
        self._current.add(t, angle, math.sin(ref_phase), math.cos(ref_phase), self._unwrapped)
        if self._current.progress < 2.0 * math.pi:
            return None
        # Close the cycle; the excess phase carries over so boundaries do not drift.
        excess = self._current.progress - 2.0 * math.pi
        self._cycles.append(self._current)
        self._current = _CycleSums()
        self._current.progress = excess
        if len(self._cycles) < self.periods:
            return None
        est = self._estimate(t)
        self._latest = est
        return est

    def _restart(self) -> None:
        self._cycles.clear()
        self._current = _CycleSums()
        self._t_last = None
        self._phase_last = None
        self._prev_valid = None

    def _estimate(self, t: float) -> SwingEstimate:
        m = sum((c.m() for c in self._cycles), np.zeros((3, 3)))
        b = sum((c.b() for c in self._cycles), np.zeros(3))
        count = sum(c.count for c in self._cycles)
        t0 = self._cycles[0].t_first
        t1 = self._cycles[-1].t_last
        u0 = self._cycles[0].u_first
        u1 = self._cycles[-1].u_last
        enough = count >= self.min_samples_per_period * self.periods and t1 > t0
        try:
            coef = np.linalg.solve(m, b) if enough and np.linalg.cond(m) < 1e8 else None
        except np.linalg.LinAlgError:
            coef = None
        if coef is None:
            return self._finish(SwingEstimate(math.nan, 0.0, math.nan, math.nan, False, t))
        offset = float(coef[0])
        amplitude = math.hypot(coef[1], coef[2])
        phase = math.atan2(coef[2], coef[1])
        freq = (u1 - u0) / (2.0 * math.pi * (t1 - t0))
        prev = self._prev_valid
        if prev is not None and t > prev.t:
            freq += _wrap(phase - prev.phase) / (2.0 * math.pi * (t - prev.t))
        valid = amplitude >= self.min_amplitude
        est = SwingEstimate(freq, amplitude, offset, phase, valid, t)
        if valid:
            self._prev_valid = est
        return self._finish(est)

    def _finish(self, est: SwingEstimate) -> SwingEstimate:
        conv = self._conv.push(est)
        return SwingEstimate(est.frequency_hz, est.amplitude, est.offset, est.phase, est.valid,
                             est.t, conv)
