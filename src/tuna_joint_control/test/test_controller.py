"""Tests of the joint controller core: stale handling, servo, closed loop on a toy plant."""

from dataclasses import dataclass, replace
import math

import numpy as np
import pytest

from tuna_joint_control.controller import (advance_reference, ControlOutput,
                                           JointControllerConfig, JointControllerCore,
                                           ServoGains)
from tuna_joint_control.pid import PidGains

AMP = math.radians(6.0)
SERVO = ServoGains(kp=20.0, kd=0.3)


@dataclass(frozen=True)
class Ref:
    """Stand-in for the CPG's JointReferenceSample (same field names)."""

    angle: float
    velocity: float
    frequency_hz: float
    amplitude: float
    offset: float
    phase: float
    phase_lag_rad: float = 0.0
    drive_mode: str = 'cruise'


def ref_at(t, f=2.0, amp=AMP, offset=0.0, mode='cruise'):
    ph = 2 * math.pi * f * t
    return Ref(offset + amp * math.sin(ph), 2 * math.pi * f * amp * math.cos(ph), f, amp,
               offset, (ph + math.pi) % (2 * math.pi) - math.pi, 0.0, mode)


class ToyJoint:
    """J theta'' = att * kv * V - b theta' - k theta + tau_d (SI), RK4 substeps.

    att = 0.8 models the electromagnetic force attenuation, tau_d a constant offset torque.
    """

    def __init__(self, J=1e-3, b=0.01, k=0.05, kv=0.0667, att=0.8, tau_d=0.03):
        self.p = (J, b, k, kv, att, tau_d)
        self.th = 0.0
        self.om = 0.0

    def step(self, volts, dt, n=4):
        J, b, k, kv, att, tau_d = self.p
        h = dt / n

        def acc(th, om):
            return (att * kv * volts - b * om - k * th + tau_d) / J
        for _ in range(n):
            k1t, k1o = self.om, acc(self.th, self.om)
            k2t = self.om + 0.5 * h * k1o
            k2o = acc(self.th + 0.5 * h * k1t, self.om + 0.5 * h * k1o)
            k3t = self.om + 0.5 * h * k2o
            k3o = acc(self.th + 0.5 * h * k2t, self.om + 0.5 * h * k2o)
            k4t, k4o = self.om + h * k3o, acc(self.th + h * k3t, self.om + h * k3o)
            self.th += h / 6 * (k1t + 2 * k2t + 2 * k3t + k4t)
            self.om += h / 6 * (k1o + 2 * k2o + 2 * k3o + k4o)


def simulate(cfg, duration, dt, f=2.0, noise=0.002, seed=0):
    rng = np.random.default_rng(seed)
    ctl = JointControllerCore(cfg)
    plant = ToyJoint()
    ts, ths, outs = [], [], []
    for k in range(int(round(duration / dt))):
        t = k * dt
        out = ctl.update(t, plant.th + rng.normal(0.0, noise), ref_at(t, f))
        plant.step(out.voltage, dt)
        ts.append(t + dt)
        ths.append(plant.th)
        outs.append(out)
    return np.array(ts), np.array(ths), outs, ctl


def swing_errors(ts, ths, f, t_from):
    """True (noise-free) amplitude, offset (rad) and phase errors over t >= t_from."""
    m = ts >= t_from
    t, y = ts[m], ths[m]
    basis = np.column_stack([np.ones_like(t), np.sin(2 * math.pi * f * t),
                             np.cos(2 * math.pi * f * t)])
    c, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return AMP - math.hypot(c[1], c[2]), 0.0 - c[0], math.atan2(c[2], c[1])


@pytest.mark.parametrize('estimator, duration, dt', [('fast', 12.0, 1e-3),
                                                     ('paper', 62.0, 2e-3)])
def test_closed_loop_beats_open_loop(estimator, duration, dt):
    base = JointControllerConfig(estimator=estimator, servo=SERVO)
    res = {}
    last = {}
    for mode in ('open_loop', 'closed_loop'):
        ts, ths, outs, ctl = simulate(replace(base, mode=mode), duration, dt)
        res[mode] = swing_errors(ts, ths, 2.0, duration - 2.0)
        last[mode] = outs[-1]
        assert max(abs(o.voltage) for o in outs) <= base.bus_voltage
    (a_ol, x_ol, p_ol), (a_cl, x_cl, p_cl) = res['open_loop'], res['closed_loop']
    # The toy plant gives a real open-loop problem (~0.35 deg amplitude, ~1.5 deg offset).
    assert abs(a_ol) > math.radians(0.2) and abs(x_ol) > math.radians(1.0)
    shrink = 0.1 if estimator == 'fast' else 0.25
    assert abs(a_cl) < shrink * abs(a_ol)
    assert abs(x_cl) < shrink * abs(x_ol)
    assert abs(p_cl) < shrink * abs(p_ol)
    # The errors the controller reports (commanded - measured, from its own estimate of the
    # noisy angle) agree with the noise-free truth: in open loop, where they are large, in
    # sign and within 10 % (measured 0.5-3.5 %); in closed loop, where both are near zero,
    # within 0.5 mrad (measured 0.1-0.23 mrad).
    for mode, (a_true, x_true, _) in res.items():
        out = last[mode]
        assert out.estimate is not None and out.estimate.valid
        if mode == 'open_loop':
            for est, true in ((out.amplitude_error, a_true), (out.offset_error, x_true)):
                assert est * true > 0 and abs(est - true) < 0.1 * abs(true)
        else:
            assert abs(out.amplitude_error - a_true) < 5e-4
            assert abs(out.offset_error - x_true) < 5e-4


def test_open_loop_tracks_reference_as_given():
    cfg = JointControllerConfig(servo=ServoGains(kp=10.0, kd=0.5, ff_velocity=0.1))
    ctl = JointControllerCore(cfg)
    r = ref_at(0.1)
    out = ctl.update(0.0, 0.01, r)
    assert isinstance(out, ControlOutput) and not out.stale
    expected = 10.0 * (r.angle - 0.01) + 0.5 * (r.velocity - 0.0) + 0.1 * r.velocity
    assert out.voltage == pytest.approx(expected * 0.0)  # resume ramp starts at zero
    out = ctl.update(0.05, 0.01, r)  # ramp done (0.02 s), velocity estimate 0
    assert out.voltage == pytest.approx(expected)
    assert out.servo_reference == r.angle


def test_voltage_clamped_to_bus():
    ctl = JointControllerCore(JointControllerConfig(bus_voltage=13.5, resume_ramp_s=0.0,
                                                    servo=ServoGains(kp=60.0, kd=1.0)))
    assert ctl.update(0.0, -0.5, ref_at(0.0, amp=0.3)).voltage == 13.5
    assert ctl.update(0.001, 0.5, ref_at(0.0, amp=0.0)).voltage == -13.5


@pytest.mark.parametrize('bad', [None, float('nan'), float('inf')])
def test_missing_or_nan_measurement_gives_zero_and_stale(bad):
    ctl = JointControllerCore(JointControllerConfig(resume_ramp_s=0.0))
    assert ctl.update(0.0, -0.1, ref_at(0.0, amp=0.2)).voltage != 0.0
    out = ctl.update(0.001, bad, ref_at(0.001, amp=0.2))
    assert out.stale and out.voltage == 0.0
    # Stays zero while feedback is missing: the last drive is never held.
    for k in range(2, 50):
        assert ctl.update(k * 1e-3, bad, ref_at(k * 1e-3, amp=0.2)).voltage == 0.0
    out = ctl.update(0.05, -0.1, ref_at(0.05, amp=0.2))
    assert not out.stale and out.voltage != 0.0


def test_stale_timeout_on_old_stamp_and_recovery_ramp():
    cfg = JointControllerConfig(stale_timeout_s=0.1, resume_ramp_s=0.02)
    ctl = JointControllerCore(cfg)
    r = ref_at(0.0, amp=0.0, offset=0.1)
    outs = [ctl.update(k * 1e-3, 0.0, r, measured_stamp=0.0) for k in range(150)]
    assert not outs[100].stale and outs[100].voltage > 0.0
    assert all(o.stale and o.voltage == 0.0 for o in outs[101:])
    # Fresh sample: drive resumes, ramped over 20 ms.
    v = [ctl.update(0.15 + k * 1e-3, 0.0, r, measured_stamp=0.15 + k * 1e-3).voltage
         for k in range(40)]
    assert v[0] == 0.0 and 0.0 < v[10] < v[25] and v[25] == pytest.approx(v[39])


def test_repeated_stamp_is_not_a_new_sample():
    ctl = JointControllerCore(JointControllerConfig(resume_ramp_s=0.0))
    r = ref_at(0.0, amp=0.0)
    ctl.update(0.0, 0.0, r, measured_stamp=0.0)
    out1 = ctl.update(0.01, 0.01, r, measured_stamp=0.01)
    out2 = ctl.update(0.011, 0.01, r, measured_stamp=0.01)
    assert out1.measured_velocity == out2.measured_velocity > 0.0


def test_nan_reference_gives_zero():
    ctl = JointControllerCore()
    bad = replace(ref_at(0.0), angle=float('nan'))
    out = ctl.update(0.0, 0.0, bad)
    assert out.stale and out.voltage == 0.0


def test_stale_in_closed_loop_keeps_corrections_and_recovers():
    cfg = JointControllerConfig(mode='closed_loop', servo=SERVO)
    ctl = JointControllerCore(cfg)
    plant = ToyJoint()
    dt = 1e-3
    for k in range(12000):  # the outer loop settles in about 7 s
        t = k * dt
        meas = None if 2000 <= k < 2300 else plant.th
        out = ctl.update(t, meas, ref_at(t))
        if 2000 <= k < 2300:
            assert out.stale and out.voltage == 0.0
            held = ctl.corrections
        plant.step(out.voltage, dt)
    assert not out.stale
    assert abs(held[1]) > 0.01  # the offset correction survived the outage
    assert abs(out.offset_error) < math.radians(0.2)


def test_drive_mode_passthrough_and_time_checks():
    ctl = JointControllerCore()
    assert ctl.update(0.0, 0.0, ref_at(0.0, mode='burst')).drive_mode == 'burst'
    with pytest.raises(ValueError):
        ctl.update(-1.0, 0.0, ref_at(0.0))
    with pytest.raises(ValueError):
        ctl.update(float('nan'), 0.0, ref_at(0.0))


@pytest.mark.parametrize('kwargs, fragment', [
    ({'mode': 'auto'}, 'mode'),
    ({'estimator': 'magic'}, 'estimator'),
    ({'bus_voltage': 0.0}, 'bus_voltage'),
    ({'stale_timeout_s': float('nan')}, 'stale_timeout_s'),
    ({'servo': ServoGains(kp=-1.0)}, 'servo.kp'),
    ({'fft_hop': 2000}, 'fft_hop'),
    ({'fast_periods': 0}, 'fast_periods'),
    ({'amplitude_pid': PidGains(ti=-1.0)}, 'amplitude_pid: ti'),
])
def test_invalid_config_refused(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        JointControllerCore(JointControllerConfig(**kwargs))


def test_advance_reference_moves_the_corrected_swing_along_its_sinusoid() -> None:
    # A servo reference with the gait corrector's part folded in:
    # theta = x + (A + a) sin(phi) + b cos(phi); moved by dt it must be the same sinusoid
    # at phi + w dt (the nominal-amplitude-only advance missed |a + ib| w dt).
    x, amp, a, b, f = 0.02, 0.12, -0.09, -0.13, 3.0
    w = 2.0 * math.pi * f

    def sample(phi):
        return (x + (amp + a) * math.sin(phi) + b * math.cos(phi),
                w * ((amp + a) * math.cos(phi) - b * math.sin(phi)))

    for phi, dt in ((0.3, 0.004), (-2.9, 0.009), (3.1, -0.006), (1.0, 0.0)):
        ang, vel = sample(phi)
        got = advance_reference(ang, vel, x, f, phi, dt)
        want = sample(phi + w * dt)
        assert abs(got[0] - want[0]) < 1e-12 and abs(got[1] - want[1]) < 1e-10
        assert abs(math.remainder(got[2] - (phi + w * dt), 2.0 * math.pi)) < 1e-12
        assert -math.pi <= got[2] < math.pi
    # An uncorrected swing: x + A sin(phi + w dt), as before; no frequency: a straight line.
    got = advance_reference(x + amp * math.sin(0.5), amp * w * math.cos(0.5), x, f, 0.5, 0.01)
    assert abs(got[0] - (x + amp * math.sin(0.5 + w * 0.01))) < 1e-12
    assert advance_reference(0.1, 0.2, 0.0, 0.0, 0.4, 0.5) == (0.1 + 0.2 * 0.5, 0.2, 0.4)
