"""Tests of the standard-form PID."""

import math

import pytest

from tuna_joint_control.pid import Pid, PidGains, validate_gains


def _first_order(pid, setpoint, duration, dt=0.01, gain=1.0, tau=1.0, y0=0.0, dist=0.0):
    """Plant tau y' = -y + gain (u + dist); returns (y history, u history)."""
    y = y0
    ys, us = [], []
    for _ in range(int(round(duration / dt))):
        u = pid.update(setpoint, y, dt)
        y += dt * (-y + gain * (u + dist)) / tau
        ys.append(y)
        us.append(u)
    return ys, us


def test_proportional_only():
    pid = Pid(PidGains(kp=2.0, ti=math.inf, td=0.0))
    assert pid.update(1.0, 0.25, 0.1) == pytest.approx(1.5)


def test_integral_matches_standard_form():
    pid = Pid(PidGains(kp=0.5, ti=2.0, td=0.0))
    for _ in range(10):
        u = pid.update_error(1.0, 0.1)
    # u = Kp (e + t e / Ti) at t = 1 s.
    assert u == pytest.approx(0.5 * (1.0 + 1.0 / 2.0))


def test_derivative_filtered_ramp():
    pid = Pid(PidGains(kp=1.0, ti=math.inf, td=0.5, derivative_filter_tau=0.0,
                       derivative_on_measurement=False))
    for k in range(5):
        u = pid.update_error(0.1 * k, 0.1)  # de/dt = 1
    assert u == pytest.approx(0.4 + 0.5)


def test_derivative_on_measurement_has_no_setpoint_kick():
    pid = Pid(PidGains(kp=1.0, ti=math.inf, td=1.0, derivative_filter_tau=0.0))
    pid.update(0.0, 0.0, 0.01)
    assert pid.update(1.0, 0.0, 0.01) == pytest.approx(1.0)
    pid_e = Pid(PidGains(kp=1.0, ti=math.inf, td=1.0, derivative_filter_tau=0.0,
                         derivative_on_measurement=False))
    pid_e.update(0.0, 0.0, 0.01)
    assert pid_e.update(1.0, 0.0, 0.01) == pytest.approx(101.0)


def test_step_response_paper_gains_reaches_setpoint():
    pid = Pid(PidGains())
    ys, _ = _first_order(pid, 1.0, 120.0, dist=-0.3)
    assert ys[-1] == pytest.approx(1.0, abs=1e-3)
    assert max(ys) < 1.2


@pytest.mark.parametrize('mode', ['back_calculation', 'conditional'])
def test_anti_windup(mode):
    gains = PidGains(kp=1.0, ti=1.0, td=0.0, output_min=-0.5, output_max=0.5, anti_windup=mode)
    pid = Pid(gains)
    # Unreachable set-point: the output stays saturated for 20 s.
    _first_order(pid, 2.0, 20.0)
    assert pid.saturated
    assert pid.integral <= 0.5 + 1e-9
    # Now a reachable set-point below the current output: the integrator must not have
    # wound up, so the output leaves saturation within a short time.
    ys, us = _first_order(pid, 0.1, 10.0, y0=0.5)
    first_unsat = next(k for k, u in enumerate(us) if u < 0.5 - 1e-9)
    assert first_unsat * 0.01 < 0.2
    assert ys[-1] == pytest.approx(0.1, abs=0.02)


def test_without_anti_windup_it_winds_up():
    gains = PidGains(kp=1.0, ti=1.0, td=0.0, output_min=-0.5, output_max=0.5,
                     anti_windup='none')
    pid = Pid(gains)
    _first_order(pid, 2.0, 20.0)
    assert pid.integral > 10.0


@pytest.mark.parametrize('kwargs, fragment', [
    ({'kp': -1.0}, 'kp'),
    ({'kp': float('nan')}, 'kp'),
    ({'ti': 0.0}, 'ti'),
    ({'ti': float('nan')}, 'ti'),
    ({'td': -0.1}, 'td'),
    ({'td': float('inf')}, 'td'),
    ({'derivative_filter_tau': -1.0}, 'derivative_filter_tau'),
    ({'tracking_time': 0.0}, 'tracking_time'),
    ({'output_min': 1.0, 'output_max': 0.0}, 'output_min'),
    ({'output_max': float('nan')}, 'NaN'),
    ({'anti_windup': 'magic'}, 'anti_windup'),
])
def test_invalid_gains_refused(kwargs, fragment):
    gains = PidGains(**kwargs)
    reasons = validate_gains(gains)
    assert any(fragment in r for r in reasons), reasons
    with pytest.raises(ValueError, match=fragment):
        Pid(gains)
    pid = Pid()
    with pytest.raises(ValueError):
        pid.set_gains(gains)
    assert pid.gains == PidGains()


def test_invalid_inputs_refused():
    pid = Pid()
    with pytest.raises(ValueError):
        pid.update(1.0, float('nan'), 0.1)
    with pytest.raises(ValueError):
        pid.update(1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        pid.update_error(1.0, -0.1)
