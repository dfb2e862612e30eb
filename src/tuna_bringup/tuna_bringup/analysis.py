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
