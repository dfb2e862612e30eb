"""Swing corrector core on a synthetic coupled plant: y = F(r), no ROS."""

import math

import numpy as np
import pytest

from tuna_cpg.swing_corrector import (complex_to_real, real_to_complex, SwingCorrector,
                                      SwingCorrectorConfig)

# A strongly coupled real-linear (not complex-linear) plant with a disturbance, in v-space:
# a 3 Hz Jacobian the chain had with an earlier fluid calibration (bench/identify_swing.py,
# December 2026; fixed here so the plant does not move with the stored priors) with a 20 %
# perturbation. ROUGH_PRIOR is the unperturbed table, the corrector's rough prior.
J3 = [[0.7334, 0.5427, -0.5461, 0.4172, -0.3910, -0.1535],
      [-0.6392, 0.5441, -0.0609, -0.6808, 0.3406, -0.3479],
      [0.4266, 0.4243, 0.5560, 0.8735, -0.4976, 0.1898],
      [-0.3519, 0.3108, -0.6751, 0.6525, -0.0921, -0.3933],
      [0.3862, 0.0081, 0.1912, 0.4136, 0.5837, 0.4241],
      [0.1653, 0.3712, -0.3297, 0.4538, -0.4573, 0.7817]]
ROUGH_PRIOR = {3.0: J3}
RNG = np.random.default_rng(3)
PLANT = np.array(J3) * (1.0 + 0.2 * RNG.standard_normal((6, 6)))
DIST = complex_to_real([0.05 - 0.02j, 0.1j, -0.03])
TARGET = (0.26, 0.26, 0.12)


def _plant(r: np.ndarray) -> np.ndarray:
    return real_to_complex(PLANT @ complex_to_real(r) + DIST)


def _iterate(corr: SwingCorrector, steps: int, f: float = 3.0) -> np.ndarray:
    t = 0.0
    y = None
    for _ in range(steps):
        t += 3.0 / f
        r = np.array(TARGET, dtype=complex) + corr.correction
        y = _plant(r)
        for i, yi in enumerate(y, start=1):
            corr.add_estimate(i, t, abs(yi), math.atan2(yi.imag, yi.real))
        t += 0.01
        corr.update(t)
    return y


def test_complex_real_round_trip():
    z = np.array([1 + 2j, -3j, 0.5])
    assert np.allclose(real_to_complex(complex_to_real(z)), z)


def test_broyden_from_a_rough_prior_reaches_the_target():
    corr = SwingCorrector(SwingCorrectorConfig(prior=ROUGH_PRIOR))  # the unperturbed table
    corr.set_command(0.0, 3.0, TARGET)
    y = _iterate(corr, 25)
    err = np.max(np.abs(y - np.array(TARGET)))
    # Measured: 7.6e-13 rad from the target after the 25 steps.
    assert err < 4e-12
    assert corr.updates >= 20
    # The secant updates are what gets it there faster: the same 25 steps on the rough prior
    # without them (min_update_rad out of reach) end 5x farther (measured 3.8e-12).
    fixed = SwingCorrector(SwingCorrectorConfig(prior=ROUGH_PRIOR, min_update_rad=1e9))
    fixed.set_command(0.0, 3.0, TARGET)
    assert err < 0.4 * np.max(np.abs(_iterate(fixed, 25) - np.array(TARGET)))


def test_exact_jacobian_converges_in_one_step():
    exact = SwingCorrector(SwingCorrectorConfig(prior={3.0: PLANT.tolist()}, gain=1.0))
    exact.set_command(0.0, 3.0, TARGET)
    y = _iterate(exact, 2)
    assert np.max(np.abs(y - np.array(TARGET))) < 2e-16   # measured 3.1e-17: round-off


def test_identity_prior_without_broyden_drifts_away():
    # The decentralised view (J = I, no learning) on this coupled plant does not reach the
    # target in 25 steps: the coupling must be inverted.
    corr = SwingCorrector(SwingCorrectorConfig(min_update_rad=1e9))
    corr.set_command(0.0, 3.0, TARGET)
    y = _iterate(corr, 25)
    assert np.max(np.abs(y - np.array(TARGET))) > 0.01


def test_no_update_until_every_joint_has_a_settled_window():
    corr = SwingCorrector(SwingCorrectorConfig(settle_periods=1.0))
    corr.set_command(0.0, 2.0, TARGET)
    corr.add_estimate(1, 0.9, 0.2, 0.0)
    corr.add_estimate(2, 0.9, 0.2, 0.0)
    corr.add_estimate(3, 0.9, 0.2, 0.0)
    assert not corr.update(1.0)  # windows began at 0.4 s < 0.5 s + smoothing
    for i in (1, 2):
        corr.add_estimate(i, 1.4, 0.2, 0.0)
    assert not corr.update(1.4)  # joint 3 still old
    corr.add_estimate(3, 1.4, 0.2, 0.0)
    corr.add_estimate(3, 1.5, math.nan, 0.0)  # ignored
    assert corr.update(1.5)


def test_correction_is_bounded_and_smoothed():
    corr = SwingCorrector(SwingCorrectorConfig(max_correction_rad=0.1, smoothing_s=0.1,
                                               prior={3.0: (0.01 * np.eye(6)).tolist()}))
    corr.set_command(0.0, 3.0, TARGET)
    for i in (1, 2, 3):
        corr.add_estimate(i, 2.0, 0.0, 0.0)
    assert corr.update(2.0)
    assert np.all(np.abs(corr.correction) <= 0.1 + 1e-12)
    ang, _ = corr.corrected(1, 0.0, 0.0, math.pi / 2, 3.0, 0.26)
    assert ang == 0.0  # nothing applied before the smoother moves
    corr.smooth(0.1)
    ang, _ = corr.corrected(1, 0.0, 0.0, math.pi / 2, 3.0, 0.26)
    assert 0.04 < ang < 0.06  # half-way: dt / (tau + dt) = 0.5 of 0.1 rad


def test_frequency_change_resets_the_learned_part_and_the_jacobian():
    corr = SwingCorrector(SwingCorrectorConfig(prior={2.0: np.eye(6).tolist(),
                                                      4.0: (2 * np.eye(6)).tolist()}))
    corr.set_command(0.0, 3.0, TARGET)
    assert np.allclose(corr.jacobian, 1.5 * np.eye(6))
    corr.set_correction([0.1, 0.0, 0.0])
    corr.set_command(1.0, 4.0, TARGET)
    assert np.allclose(corr.learned_correction, 0.0)
    assert np.allclose(corr.jacobian, 2 * np.eye(6))


def test_invalid_config_is_refused():
    with pytest.raises(ValueError):
        SwingCorrector(SwingCorrectorConfig(gain=2.0))
    with pytest.raises(ValueError):
        SwingCorrector(SwingCorrectorConfig(prior={3.0: [[1.0]]}))


def test_an_outage_restarts_the_settle_time_and_skips_the_secant_update():
    corr = SwingCorrector(SwingCorrectorConfig(prior=ROUGH_PRIOR))
    corr.set_command(0.0, 3.0, TARGET)
    _iterate(corr, 5)
    n0, jac0 = corr.updates, corr.jacobian.copy()
    t_last = corr._prev_t[0]
    # Feedback lost for 5 s, then estimates resume, one per period, from a disturbed plant.
    t = t_last + 5.0
    for i in range(1, 4):
        corr.add_estimate(i, t, 0.05, 0.0)
    assert not corr.update(t + 0.01)   # the windows before the outage were dropped
    assert corr.updates == n0
    t_next = t + 1.01                  # one window after the settle time: a step again
    for i in range(1, 4):
        corr.add_estimate(i, t_next, 0.05, 0.0)
    assert corr.update(t_next + 0.01)
    np.testing.assert_array_equal(corr.jacobian, jac0)  # no secant pair across the outage


def test_priors_per_environment():
    from tuna_cpg.swing_prior import CORRECTION_PRIOR, PRIOR, PRIOR_AIR, priors
    assert priors('water') == (PRIOR, CORRECTION_PRIOR)
    jac, corr = priors('air-pivot')
    assert jac is PRIOR_AIR and sorted(jac) == sorted(PRIOR) and sorted(corr) == sorted(PRIOR)
    assert jac[3.0] != PRIOR[3.0]
    with pytest.raises(ValueError, match='env must be one of'):
        priors('space')


def test_the_safeguard_keeps_det_j_from_collapsing_and_leaves_good_updates_whole():
    from tuna_cpg.swing_corrector import _secant_weight
    rng = np.random.default_rng(7)
    jac = np.array(J3)
    dr = 0.05 * rng.standard_normal(6)
    norm2 = float(dr @ dr)

    def det_ratio(dy, ratio):
        theta = _secant_weight(jac, dr, dy, norm2, ratio)
        new = jac + theta * np.outer(dy - jac @ dr, dr) / norm2
        return theta, np.linalg.det(new) / np.linalg.det(jac)

    # A secant pair the plant could give (Dy = J' Dr, J' near J): the full update.
    good = (jac * (1.0 + 0.1 * rng.standard_normal((6, 6)))) @ dr
    assert det_ratio(good, 0.2)[0] == 1.0
    # A noisy pair that reverses the response along Dr: the plain update turns det J's sign.
    bad = -0.5 * (jac @ dr) + 0.01 * rng.standard_normal(6)
    theta, ratio = det_ratio(bad, 0.0)
    assert theta == 1.0 and ratio < 0.0
    theta, ratio = det_ratio(bad, 0.2)
    assert 0.0 < theta < 1.0 and ratio == pytest.approx(0.2, rel=1e-9)
    with pytest.raises(ValueError, match='min_det_ratio'):
        SwingCorrector(SwingCorrectorConfig(min_det_ratio=1.0))
