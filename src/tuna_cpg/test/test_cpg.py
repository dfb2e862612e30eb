"""Tests of the CPG: travelling wave, convergence, smoothness, validation, determinism."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from tuna_cpg.cpg import Cpg, CpgConfig, GaitCommand, GaitLimits, validate_command

DT = 1e-3


def _run(cpg, duration, dt=DT):
    return cpg.run(duration, dt)


def _upward_crossings(t, y):
    """Times of upward zero crossings of y(t), linearly interpolated."""
    idx = np.nonzero((y[:-1] < 0.0) & (y[1:] >= 0.0))[0]
    frac = -y[idx] / (y[idx + 1] - y[idx])
    return t[idx] + frac * (t[idx + 1] - t[idx])


def _measured_lags(data, offsets, f):
    """Lag of joint i+1 behind joint i (rad), from the last upward zero crossings."""
    t = data['t']
    lags = []
    for i in range(data['angle'].shape[1] - 1):
        c0 = _upward_crossings(t, data['angle'][:, i] - offsets[i])
        c1 = _upward_crossings(t, data['angle'][:, i + 1] - offsets[i + 1])
        # Compare the last crossing of joint i+1 with the last earlier crossing of joint i.
        t1 = c1[-1]
        t0 = c0[c0 <= t1][-1]
        lags.append((2.0 * math.pi * f * (t1 - t0)) % (2.0 * math.pi))
    return np.array(lags)


@pytest.mark.parametrize('lag', [0.1 * math.pi, 0.3 * math.pi, 0.5 * math.pi, 0.9 * math.pi])
def test_travelling_wave_lag_from_rest(lag):
    cpg = Cpg()
    cpg.set_command(GaitCommand(3.0, lag, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0)))
    data = _run(cpg, 2.0)
    lags = _measured_lags(data, (0, 0, 0), 3.0)
    assert np.all(np.abs(lags - lag) < 0.005), lags


def test_lag_change_while_running_relocks():
    # From a running state the phases must lock through the coupling, not the rest snap.
    cpg = Cpg()
    cpg.set_command(GaitCommand(2.0, 0.2 * math.pi, (0.2, 0.2, 0.1), (0.0, 0.0, 0.0)))
    _run(cpg, 1.0)
    cpg.set_command(GaitCommand(2.0, 0.6 * math.pi, (0.2, 0.2, 0.1), (0.0, 0.0, 0.0)))
    data = _run(cpg, 3 * cpg.config.convergence_time_s + 1.0)
    lags = _measured_lags(data, (0, 0, 0), 2.0)
    assert np.all(np.abs(lags - 0.6 * math.pi) < 0.005), lags


def test_phase_lock_with_zero_amplitude_joint():
    # A joint with zero amplitude still relays the phase along the chain (coupling floor r0).
    cpg = Cpg()
    cpg.set_command(GaitCommand(2.0, 0.3 * math.pi, (0.2, 0.0, 0.2), (0.0, 0.0, 0.0)))
    _run(cpg, 0.5)
    cpg.set_command(GaitCommand(2.0, 0.5 * math.pi, (0.2, 0.0, 0.2), (0.0, 0.0, 0.0)))
    _run(cpg, 2.0)
    phases = cpg.state.phases
    dphi = (phases[0] - phases[2]) % (2 * math.pi)
    assert abs(dphi - math.pi) < 0.005


def test_waveform_matches_travelling_wave():
    cmd = GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.05, -0.02, 0.0))
    cpg = Cpg()
    cpg.set_command(cmd)
    _run(cpg, 2.0)
    data = _run(cpg, 1.0)
    t = data['t']
    w = 2 * math.pi * 3.0
    basis = np.column_stack([np.ones_like(t), np.sin(w * t), np.cos(w * t)])
    phases = []
    for i in range(3):
        coef, *_ = np.linalg.lstsq(basis, data['angle'][:, i], rcond=None)
        # Measured: offsets 2.6e-11, amplitudes 4.5e-11 rad from the command at worst.
        assert coef[0] == pytest.approx(cmd.offsets[i], abs=2e-10)
        assert math.hypot(coef[1], coef[2]) == pytest.approx(cmd.amplitudes[i], abs=2e-10)
        phases.append(math.atan2(coef[2], coef[1]))
    for i in range(2):
        lag = (phases[i] - phases[i + 1]) % (2 * math.pi)
        assert lag == pytest.approx(0.3 * math.pi, abs=5e-10)   # measured 9.6e-11 rad


def test_amplitude_and_offset_converge_without_overshoot():
    cpg = Cpg()
    T = cpg.config.convergence_time_s
    cmd = GaitCommand(2.0, 0.3 * math.pi, (0.3, 0.2, 0.1), (0.1, -0.1, 0.05))
    cpg.set_command(cmd)
    amps, offs = [], []
    for _ in range(int(round(3 * T / DT))):
        cpg.step(DT)
        amps.append(cpg.state.amplitudes)
        offs.append(cpg.state.offsets)
    amps, offs = np.array(amps), np.array(offs)
    target_a, target_o = np.array(cmd.amplitudes), np.array(cmd.offsets)
    # 2 % settling at T by construction (measured 1.99987 %), essentially exact at 3 T
    # (measured 1.4e-7 / 4.6e-8 rad), and never above the target (measured 0.9999995 of it).
    k_T = int(round(T / DT)) - 1
    assert np.all(np.abs(amps[k_T] - target_a) <= 0.0201 * target_a)
    assert np.all(np.abs(amps[-1] - target_a) < 7e-7)
    assert np.all(np.abs(offs[-1] - target_o) < 3e-7)
    assert np.all(amps.max(axis=0) <= target_a * (1.0 + 1e-12))
    assert np.all(np.abs(offs).max(axis=0) <= 1.10 * np.abs(target_o))


def _step_sequence(dt):
    """Run a sequence of step commands; return velocity and angle arrays at step dt."""
    cpg = Cpg()
    base = GaitCommand(2.0, 0.3 * math.pi, (0.2, 0.2, 0.1), (0.0, 0.0, 0.0))
    cpg.set_command(base)
    parts = [_run(cpg, 1.0, dt)]
    # Frequency 2 -> 4 Hz.
    cpg.set_command(GaitCommand(4.0, 0.3 * math.pi, (0.2, 0.2, 0.1), (0.0, 0.0, 0.0)))
    parts.append(_run(cpg, 0.7, dt))
    # Amplitude step, interrupted by an offset and lag step mid-transient.
    cpg.set_command(GaitCommand(4.0, 0.3 * math.pi, (0.3, 0.3, 0.2), (0.0, 0.0, 0.0)))
    parts.append(_run(cpg, 0.1, dt))
    cpg.set_command(GaitCommand(4.0, 0.5 * math.pi, (0.3, 0.3, 0.2), (0.1, 0.1, -0.1)))
    parts.append(_run(cpg, 1.0, dt))
    amps = cpg.state.amplitudes
    return (np.concatenate([p['angle'] for p in parts]),
            np.concatenate([p['velocity'] for p in parts]), amps)


def test_step_changes_are_smooth():
    ang1, vel1, amps = _step_sequence(1e-3)
    ang4, vel4, _ = _step_sequence(2.5e-4)
    dv1 = np.abs(np.diff(vel1, axis=0)).max()
    dv4 = np.abs(np.diff(vel4, axis=0)).max()
    da1 = np.abs(np.diff(ang1, axis=0)).max()
    da4 = np.abs(np.diff(ang4, axis=0)).max()
    # Continuous signals: the largest sample-to-sample change shrinks with dt (a jump would not).
    assert dv1 / dv4 > 3.5
    assert da1 / da4 > 3.5
    # Bound from the dynamics: |theta''| <= r w^2 + 2|r'| w + r |phi''| + |r''| + |x''|, with
    # w <= 2 pi 4 (plus coupling transient), |phi''| <= 2 pi a^2/4 * 2 Hz + lag transient.
    a = CpgConfig().gain
    k = a * a / 4
    w = 2 * math.pi * 4.0 * 1.3
    r = 0.3
    bound = r * w * w + 2 * (0.1 * a / 2) * w + r * (2 * math.pi * k * 2.0 + 5 * k * 0.2 * math.pi)
    bound += k * 0.1 + k * 0.1
    assert dv1 / 1e-3 < bound
    assert np.all(amps <= 0.3 * 1.1)


def test_first_outputs_continuous_from_rest():
    cpg = Cpg()
    cpg.set_command(GaitCommand(4.0, 0.5 * math.pi, (0.4, 0.3, 0.2), (0.1, 0.0, -0.1)))
    out = cpg.step(DT)
    assert all(abs(o.angle) < 1e-3 and abs(o.velocity) < 1.0 for o in out)
    data = _run(cpg, 0.2)
    assert np.abs(np.diff(data['velocity'], axis=0)).max() < 0.5


def test_velocity_is_derivative_of_angle():
    cpg = Cpg()
    cpg.set_command(GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.1, 0.0)))
    _run(cpg, 0.2)
    cpg.set_command(GaitCommand(5.0, 0.4 * math.pi, (0.2, 0.3, 0.12), (0.1, 0.0, 0.0)))
    data = _run(cpg, 1.0, 2e-4)
    num = np.gradient(data['angle'], data['t'], axis=0)
    assert np.abs(num[2:-2] - data['velocity'][2:-2]).max() < 2e-3


def test_sample_fields():
    cpg = Cpg()
    cmd = GaitCommand(2.0, 0.25 * math.pi, (0.2, 0.2, 0.1), (0.0, 0.0, 0.0), 'burst')
    cpg.set_command(cmd)
    out = _run(cpg, 1.3) and cpg.sample()
    assert [o.joint for o in out] == [1, 2, 3]
    assert [o.phase_lag_rad for o in out] == [0.0, 0.25 * math.pi, 0.25 * math.pi]
    for o in out:
        assert o.drive_mode == 'burst'
        assert -math.pi <= o.phase < math.pi
        assert o.frequency_hz == pytest.approx(2.0)
        assert o.angle == pytest.approx(o.offset + o.amplitude * math.sin(o.phase))


def test_determinism():
    def once():
        cpg = Cpg()
        cpg.set_command(GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0)))
        a = _run(cpg, 0.5)
        cpg.set_command(GaitCommand(4.0, 0.5 * math.pi, (0.2, 0.2, 0.12), (0.1, 0.0, 0.0)))
        b = _run(cpg, 0.5, 3e-3)
        return (np.concatenate([a['angle'], b['angle']]),
                np.concatenate([a['velocity'], b['velocity']]))
    a1, v1 = once()
    a2, v2 = once()
    assert np.array_equal(a1, a2) and np.array_equal(v1, v2)


def test_reset_returns_to_rest():
    cpg = Cpg()
    cpg.set_command(GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0)))
    _run(cpg, 0.3)
    cpg.reset(5.0)
    assert cpg.t == 5.0
    assert all(o.angle == 0.0 and o.velocity == 0.0 for o in cpg.sample())
    assert cpg.command.amplitudes == (0.0, 0.0, 0.0)


@pytest.mark.parametrize('cmd, fragment', [
    (GaitCommand(float('nan'), 0.3, (0.1,) * 3, (0.0,) * 3), 'frequency_hz'),
    (GaitCommand(9.0, 0.3, (0.1,) * 3, (0.0,) * 3), 'frequency_hz'),
    (GaitCommand(-1.0, 0.3, (0.1,) * 3, (0.0,) * 3), 'frequency_hz'),
    (GaitCommand(2.0, float('inf'), (0.1,) * 3, (0.0,) * 3), 'phase_lag_rad'),
    (GaitCommand(2.0, 3.5, (0.1,) * 3, (0.0,) * 3), 'phase_lag_rad'),
    (GaitCommand(2.0, 0.3, (0.1, 0.1), (0.0,) * 3), 'amplitudes'),
    (GaitCommand(2.0, 0.3, (0.1, -0.1, 0.1), (0.0,) * 3), 'joint 2: amplitude'),
    (GaitCommand(2.0, 0.3, (0.1, float('nan'), 0.1), (0.0,) * 3), 'joint 2: amplitude'),
    (GaitCommand(2.0, 0.3, (0.7, 0.1, 0.1), (0.0,) * 3), 'joint 1: amplitude'),
    (GaitCommand(2.0, 0.3, (0.4,) * 3, (0.0, 0.0, -0.3)), 'joint 3'),
    (GaitCommand(2.0, 0.3, (0.1,) * 3, (0.0, float('inf'), 0.0)), 'joint 2: offset'),
    (GaitCommand(2.0, 0.3, (0.1,) * 3, (0.0,) * 3, 'turbo'), 'drive_mode'),
])
def test_invalid_commands_refused(cmd, fragment):
    reasons = validate_command(cmd, GaitLimits())
    assert reasons and any(fragment in r for r in reasons), reasons
    cpg = Cpg()
    good = GaitCommand(2.0, 0.3, (0.1,) * 3, (0.0,) * 3)
    cpg.set_command(good)
    with pytest.raises(ValueError, match='refused'):
        cpg.set_command(cmd)
    assert cpg.command == good


def test_valid_command_and_limits():
    assert validate_command(GaitCommand(8.0, math.pi, (0.3,) * 3, (0.3, -0.3, 0.0))) == []
    assert validate_command(GaitCommand(0.0, 0.0, (0.0,) * 3, (0.0,) * 3)) == []
    assert validate_command(GaitCommand.uniform(4, 2.0, 0.3, 0.1), CpgConfig(n_joints=4)) == []
    with pytest.raises(ValueError):
        Cpg(CpgConfig(convergence_time_s=-1.0))


@pytest.mark.parametrize('n', [1, 2, 5])
def test_other_chain_lengths(n):
    cpg = Cpg(CpgConfig(n_joints=n))
    cpg.set_command(GaitCommand.uniform(n, 2.0, 0.4, 0.2))
    _run(cpg, 0.5)
    cpg.set_command(GaitCommand.uniform(n, 3.0, 0.7, 0.2))
    data = _run(cpg, 2.0)
    assert len(cpg.sample()) == n
    if n > 1:
        lags = _measured_lags(data, (0.0,) * n, 3.0)
        assert np.all(np.abs(lags - 0.7) < 0.005), lags


@settings(max_examples=25, deadline=None)
@given(f=st.floats(0.0, 8.0), lag=st.floats(0.0, math.pi),
       amps=st.lists(st.floats(0.0, 0.6), min_size=3, max_size=3),
       fracs=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       bias=st.floats(-1.0, 1.0))
def test_outputs_stay_inside_joint_limits(f, lag, amps, fracs, bias):
    offs = tuple(fr * (0.6 - a) for fr, a in zip(fracs, amps))
    cpg = Cpg()
    cpg.set_command(GaitCommand(2.0, 0.3, (0.3, 0.2, 0.1), (0.2, 0.0, -0.2)))
    _run(cpg, 0.1, 5e-3)
    cpg.set_command(GaitCommand(f, lag, tuple(amps), offs))
    applied = cpg.set_offset_bias(bias)
    lo, hi = cpg.bias_limits()
    assert lo - 1e-12 <= applied <= hi + 1e-12
    data = _run(cpg, 1.0, 5e-3)
    assert np.abs(data['angle']).max() <= 0.6 + 1e-9


def test_compiled_substeps_match_the_plain_python_path():
    """cpg_kernel's RK4 compiled (numba) against the same functions run as plain Python over
    frequency, lag, amplitude and offset steps: the same references, bit for bit (measured:
    0 difference; they run the same arithmetic in the same order)."""
    from tuna_cpg import cpg_kernel
    assert cpg_kernel.AVAILABLE, 'numba is pinned in requirements.txt: the kernel must load'
    runs = []
    for compiled in (False, True):
        c = Cpg(CpgConfig(n_joints=4, compiled=compiled))
        c.set_command(GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12, 0.1), (0.0,) * 4))
        out = []
        for k in range(600):
            if k == 150:
                c.set_command(GaitCommand(8.0, 0.5 * math.pi, (0.3, 0.3, 0.2, 0.1),
                                          (0.1, 0.1, 0.05, 0.0)))
            if k == 400:
                c.set_command(GaitCommand(1.0, 0.0, (0.1, 0.1, 0.05, 0.0), (0.0,) * 4))
            out.append([(s.angle, s.velocity, s.phase) for s in c.step(0.01)])
        runs.append(np.array(out))
    assert c._substeps is cpg_kernel.rk4_substeps
    assert np.array_equal(runs[0], runs[1])
