"""Swing fit and speed analysis used by the run summary."""

import math

import numpy as np
import pytest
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


def test_segment_bounds_between_changes():
    from tuna_bringup.analysis import segment_bounds
    # Initial gait at 0, changes at 6 and 12, data 0..20 s.
    assert segment_bounds([0.0, 6.0, 12.0], 0.0, 20.0) == [
        (0.0, 6.0, 0), (6.0, 12.0, 1), (12.0, 20.0, 2)]
    # Two changes at one instant: the last counts; a stamp before the data starts with it;
    # a change after the data starts nothing.
    assert segment_bounds([0.0, 0.0, 5.0], 0.0, 10.0) == [(0.0, 5.0, 1), (5.0, 10.0, 2)]
    assert segment_bounds([-3.0, 4.0, 11.0], 1.0, 10.0) == [(1.0, 4.0, 0), (4.0, 10.0, 1)]
    assert segment_bounds([], 0.0, 1.0) == []


def test_estimate_frequency_finds_the_swing_near_the_guess():
    from tuna_bringup.analysis import estimate_frequency
    t = np.arange(0.0, 4.0, 0.01)
    theta = 0.1 + 0.26 * np.sin(2 * np.pi * 2.07 * t + 0.4)
    assert estimate_frequency(t, theta, 2.0) == pytest.approx(2.07, abs=1e-3)
    # One and a half swings are enough; less does not tell the frequency.
    assert estimate_frequency(t[:80], theta[:80], 2.0) == pytest.approx(2.07, abs=1e-3)
    assert math.isnan(estimate_frequency(t[:60], theta[:60], 2.0))
    assert math.isnan(estimate_frequency(t, theta, 0.0))
