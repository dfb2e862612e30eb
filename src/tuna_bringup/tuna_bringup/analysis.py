"""Swing and speed analysis of a run (ROS-free, numpy only).

Swing fit at a known frequency f over samples (t_k, theta_k), least squares:
    theta(t) = c + a cos(2 pi f t) + b sin(2 pi f t)
    amplitude A = sqrt(a^2 + b^2) (rad), zero offset c (rad),
    phase p = atan2(a, b) so that theta = c + A sin(2 pi f t + p).
Phase lag of joint j behind joint i: (p_i - p_j) wrapped to [0, 2 pi) in rad.
"""

from dataclasses import dataclass
import math
from typing import Optional, Sequence

import numpy as np


@dataclass
class SwingFit:
    amplitude: float   # rad
    offset: float      # rad
    phase: float       # rad
    rms_residual: float  # rad


def fit_swing(t: np.ndarray, theta: np.ndarray, frequency: float) -> Optional[SwingFit]:
    """Least-squares sinusoid at ``frequency`` (Hz); None with fewer than 4 samples."""
    t = np.asarray(t, dtype=float)
    theta = np.asarray(theta, dtype=float)
    if t.size < 4 or frequency <= 0:
        return None
    w = 2.0 * math.pi * frequency
    basis = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
    coef, *_ = np.linalg.lstsq(basis, theta, rcond=None)
    c, a, b = coef
    resid = theta - basis @ coef
    return SwingFit(float(math.hypot(a, b)), float(c), float(math.atan2(a, b)),
                    float(np.sqrt(np.mean(resid ** 2))))


def phase_lag(p_lead: float, p_lag: float) -> float:
    """Lag (rad) of a swing of phase ``p_lag`` behind one of phase ``p_lead``, in (-pi, pi]."""
    d = (p_lead - p_lag) % (2.0 * math.pi)
    return d - 2.0 * math.pi if d > math.pi else d


def mean_speed(t: np.ndarray, x: np.ndarray, y: np.ndarray) -> float:
    """Mean speed (m/s): straight-line displacement over the time span."""
    if len(t) < 2 or t[-1] <= t[0]:
        return float('nan')
    return float(math.hypot(x[-1] - x[0], y[-1] - y[0]) / (t[-1] - t[0]))


def second_half(t: Sequence[float]) -> np.ndarray:
    """Mask of the samples in the second half of the time span."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    mid = 0.5 * (t[0] + t[-1])
    return t >= mid


def estimate_frequency(t: np.ndarray, theta: np.ndarray, guess: float,
                       span: float = 0.3, steps: int = 121,
                       min_periods: float = 1.5) -> float:
    """The swing frequency (Hz) near ``guess``: the sinusoid fit of least residual over
    guess x (1 +- span), refined by a parabola through the best three. NaN with fewer than
    ``min_periods`` swings of samples (a shorter window does not tell the frequency) or when
    the best fit lies on the edge of the range."""
    t = np.asarray(t, dtype=float)
    if t.size < 8 or not guess > 0 or (t[-1] - t[0]) * guess < min_periods:
        return float('nan')
    grid = np.linspace(guess * (1.0 - span), guess * (1.0 + span), steps)
    resid = np.array([fit_swing(t, theta, f).rms_residual for f in grid])
    k = int(np.argmin(resid))
    if not 0 < k < steps - 1:
        return float('nan')
    a, b, c = resid[k - 1:k + 2]
    den = a - 2.0 * b + c
    step = grid[1] - grid[0]
    return float(grid[k] + (0.5 * (a - c) / den * step if den > 0 else 0.0))


def segment_bounds(stamps: Sequence[float], t_first: float, t_last: float) -> list:
    """[(start, end, i)]: the stretches of a run between changes at ``stamps`` (s, ascending;
    i the index of the change that began each), within [t_first, t_last]. Of changes at one
    instant the last counts; a change after t_last starts nothing."""
    out = []
    for i, s in enumerate(stamps):
        start = max(float(s), t_first)
        if start > t_last:
            break
        if out and out[-1][0] >= start:
            out.pop()   # a change at the same instant (or before the data) replaces it
        if out:
            out[-1] = (out[-1][0], start, out[-1][2])
        out.append((start, t_last, i))
    return out
