"""Swing fit and speed analysis used by the run summary."""

import math

import numpy as np
from tuna_bringup.analysis import fit_swing, mean_speed, phase_lag, second_half


def test_fit_recovers_amplitude_offset_phase():
    t = np.arange(0, 5, 0.01)
    th = 0.05 + 0.26 * np.sin(2 * math.pi * 3 * t - 0.3 * math.pi)
    fit = fit_swing(t, th, 3.0)
    assert abs(fit.amplitude - 0.26) < 1e-9
    assert abs(fit.offset - 0.05) < 1e-9
    assert abs(phase_lag(0.0, fit.phase) - 0.3 * math.pi) < 1e-9


def test_speed_and_half():
    t = np.linspace(0, 10, 101)
    assert abs(mean_speed(t, 0.16 * t, 0 * t) - 0.16) < 1e-12
    m = second_half(t)
    assert m.sum() == 51 and t[m][0] == 5.0
