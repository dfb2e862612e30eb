"""Tests of the swing estimators on synthetic noisy sines."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from tuna_joint_control.estimator import FastSwingEstimator, FftSwingEstimator

AMP = math.radians(6.0)  # the paper's test amplitude
NOISE = 0.002            # rad, the Hall sensor noise of the simulator


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _feed(est, times, f_meas, delta, offset, f_ref=None, seed=0, amp=AMP, noise=NOISE):
    rng = np.random.default_rng(seed)
    f_ref = f_meas if f_ref is None else f_ref
    out = []
    for t in times:
        ref = 2 * math.pi * f_ref * t + 0.7
        meas_phase = 2 * math.pi * f_meas * t + 0.7 + delta
        y = offset + amp * math.sin(meas_phase) + rng.normal(0.0, noise)
        r = est.add_sample(float(t), y, _wrap(ref))
        if r is not None:
            out.append(r)
    return out


def test_paper_resolution():
    est = FftSwingEstimator()
    assert est.resolution_hz == pytest.approx(0.098, abs=5e-4)
    assert est.resolution_hz == 100.0 / 1024


@pytest.mark.parametrize('f', [1.0, 2.0, 2.03, 3.33, 5.0])
def test_paper_mode_accuracy(f):
    est = FftSwingEstimator()
    times = np.arange(3 * 1024) / 100.0
    res = _feed(est, times, f, 0.4, 0.02, seed=int(f * 100))
    assert len(res) == 3  # exactly one estimate per group
    for r in res:
        assert r.valid
        # Measured at worst (these seeds): frequency 0.0016 Fr, amplitude 0.25 %, offset
        # 0.15 mrad, phase 1.4 mrad: the noise's; bounds 3-6x those.
        assert abs(r.frequency_hz - f) < 0.01 * est.resolution_hz  # interpolation << Fr
        assert abs(r.amplitude / AMP - 1.0) < 0.01
        assert abs(r.offset - 0.02) < 5e-4
        assert abs(_wrap(r.phase - 0.4)) < 0.01
    assert res[-1].t == times[-1]
    assert [r.converged for r in res] == [False, False, True]


def test_paper_mode_noiseless_offset_exact():
    est = FftSwingEstimator()
    res = _feed(est, np.arange(1024) / 100.0, 2.0, -1.0, -0.035, noise=0.0)
    # Window-weighted mean: leakage of the tone into DC is ~1e-4 of A.
    assert res[0].offset == pytest.approx(-0.035, abs=2e-5)
    # Measured: offset 3.6e-6 rad, amplitude 2.7e-7 of it, phase 9.0e-6 rad.
    assert res[0].amplitude == pytest.approx(AMP, rel=2e-6)
    assert res[0].phase == pytest.approx(-1.0, abs=5e-5)


def test_paper_mode_hop_and_gap():
    est = FftSwingEstimator(hop=256)
    res = _feed(est, np.arange(2048) / 100.0, 2.0, 0.0, 0.0)
    assert len(res) == 1 + (2048 - 1024) // 256
    est.reset()
    times = np.concatenate([np.arange(600) / 100.0, 7.0 + np.arange(1024) / 100.0])
    res = _feed(est, times, 2.0, 0.0, 0.0)
    assert len(res) == 1 and res[0].t == times[-1]  # the gap restarted the group


def test_paper_mode_noise_only_is_invalid():
    est = FftSwingEstimator()
    rng = np.random.default_rng(3)
    res = [est.add_sample(k / 100.0, rng.normal(0.0, NOISE)) for k in range(1024)]
    assert not res[-1].valid
    assert math.isnan(res[-1].phase)  # no reference given


def test_fast_mode_converges_within_two_periods():
    f = 2.0
    est = FastSwingEstimator()
    times = np.arange(0.0, 2.0 / f + 0.011, 0.001)
    res = _feed(est, times, f, 0.3, -0.01)
    assert len(res) == 2
    assert res[0].t == pytest.approx(1.0 / f, abs=2e-3)
    last = res[-1]
    assert last.converged
    # Measured: amplitude 0.044 %, offset 0.14 mrad, phase 1.3 mrad, frequency 0.64 mHz.
    assert abs(last.amplitude / AMP - 1.0) < 0.003
    assert abs(last.offset + 0.01) < 5e-4
    assert abs(_wrap(last.phase - 0.3)) < 0.007
    assert last.frequency_hz == pytest.approx(f, abs=0.003)


@pytest.mark.parametrize('f, fs', [(1.0, 100.0), (3.0, 100.0), (5.0, 100.0), (4.0, 1000.0)])
def test_fast_mode_accuracy_and_rate(f, fs):
    est = FastSwingEstimator(periods=2)
    times = np.arange(0.0, 6.0 / f, 1.0 / fs)
    res = _feed(est, times, f, -0.5, 0.05, seed=7)
    # Updated once per period after the first two-period window: periods 2, 3, 4, 5 end.
    assert len(res) == 4
    for r in res:
        assert abs(r.amplitude / AMP - 1.0) < 0.02
        assert abs(r.offset - 0.05) < 1e-3
        assert abs(_wrap(r.phase + 0.5)) < 0.02


def test_fast_mode_tracks_frequency_mismatch():
    # The joint swings at 2.05 Hz against a 2 Hz reference: the phase drifts, and the
    # frequency estimate must include that drift.
    est = FastSwingEstimator()
    res = _feed(est, np.arange(0.0, 5.0, 0.002), 2.05, 0.0, 0.0, f_ref=2.0, noise=0.0)
    assert res[-1].frequency_hz == pytest.approx(2.05, abs=2e-3)


def test_fast_mode_irregular_samples_and_restart():
    rng = np.random.default_rng(11)
    times = np.cumsum(rng.uniform(0.002, 0.012, 800))
    est = FastSwingEstimator()
    res = _feed(est, times, 2.5, 1.0, 0.0)
    assert abs(res[-1].amplitude / AMP - 1.0) < 0.02
    assert abs(_wrap(res[-1].phase - 1.0)) < 0.03
    assert est.add_sample(times[-1] + 0.01, float('nan'), 0.0) is None
    with pytest.raises(ValueError):
        est.add_sample(times[-1] + 0.02, 0.0, 0.0)
        est.add_sample(times[-1] + 0.02, 0.0, 0.1)


def test_fast_mode_phase_sign_convention():
    est = FastSwingEstimator()
    # Measurement leads the reference by 0.5 rad -> positive phase.
    res = _feed(est, np.arange(0.0, 1.2, 0.001), 2.0, 0.5, 0.0, noise=0.0)
    assert res[-1].phase == pytest.approx(0.5, abs=1e-6)


@settings(max_examples=30, deadline=None)
@given(amp=st.floats(0.01, 0.6), offset=st.floats(-0.3, 0.3), delta=st.floats(-3.1, 3.1),
       f=st.floats(0.5, 8.0), periods=st.integers(1, 2))
def test_fast_mode_exact_without_noise(amp, offset, delta, f, periods):
    est = FastSwingEstimator(periods=periods)
    times = np.arange(0.0, (periods + 0.5) / f, 0.002)
    res = _feed(est, times, f, delta, offset, amp=amp, noise=0.0)
    assert len(res) == 1
    assert res[0].amplitude == pytest.approx(amp, rel=1e-9)
    assert res[0].offset == pytest.approx(offset, abs=1e-9)
    assert abs(_wrap(res[0].phase - delta)) < 1e-9


def test_fast_mode_half_the_samples_missing_at_random():
    """The lossy link's case (issue 13 item 6): the gait's joint 1 at 3 Hz on the 100 Hz
    telemetry grid, half of the samples lost at random (a link with 1 % corrupted bytes loses
    36 %), 2 mrad of Hall noise. The fit is at the samples' own stamps and CPG phases, so the
    per-period estimates stay at the noise floor of the samples left. Measured over 20 seeds
    (1738 estimates): amplitude error at most 1.14 %, RMS 0.28 % (no loss: 0.73 %, 0.19 %),
    phase at most 0.0119 rad, RMS 0.0028 rad (0.0075, 0.0019)."""
    amp, f, delta, offset = 0.26, 3.0, 0.4, 0.02
    amp_err, phase_err = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        est = FastSwingEstimator()
        for k in range(3000):
            if rng.random() < 0.5:
                continue
            t = k * 0.01
            y = offset + amp * math.sin(2 * math.pi * f * t + delta) + rng.normal(0.0, NOISE)
            r = est.add_sample(t, y, _wrap(2 * math.pi * f * t))
            if r is not None:
                assert r.valid
                amp_err.append(r.amplitude / amp - 1.0)
                phase_err.append(_wrap(r.phase - delta))
    assert len(amp_err) > 1700   # a period without samples enough would restart the window
    assert max(np.abs(amp_err)) < 0.015
    assert math.sqrt(np.mean(np.square(amp_err))) < 0.0035
    assert max(np.abs(phase_err)) < 0.015
    assert math.sqrt(np.mean(np.square(phase_err))) < 0.0035
