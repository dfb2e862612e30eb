"""tuna_sim.uncertainty: the Jacobian covariance against linear least squares with a known
covariance, the draws, the bands, and a tiny sweep with bands."""

from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from tuna_sim import sweep
from tuna_sim import uncertainty as unc
from tuna_sim.params import FishParams


def _line(seed: int, m: int = 12, sigma: float = 0.3):
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 5.0, m)
    y = 1.5 + 0.8 * x + sigma * rng.standard_normal(m)
    return x, y


def test_line_fit_matches_linregress_standard_errors():
    # An independent implementation of the same intervals: scipy's linregress.
    x, y = _line(1)
    fit = stats.linregress(x, y)
    beta = np.array([fit.intercept, fit.slope])

    def res(b):
        return b[0] + b[1] * x - y

    jac, r = unc.fd_jacobian(res, beta, [0.1, 0.1])
    np.testing.assert_allclose(jac, np.column_stack([np.ones_like(x), x]), atol=1e-12)
    fc = unc.covariance(jac, r)
    assert fc.dof == x.size - 2
    np.testing.assert_allclose(fc.std(), [fit.intercept_stderr, fit.stderr], rtol=1e-9)
    lo, hi = fc.intervals(beta, 0.95)
    q = stats.t.ppf(0.975, x.size - 2)
    np.testing.assert_allclose(hi - beta, q * fc.std(), rtol=1e-12)
    np.testing.assert_allclose(beta - lo, q * fc.std(), rtol=1e-12)


def test_intervals_cover_the_true_parameters_at_their_level():
    # 600 noisy data sets of a 3-parameter linear model with 8 points: the 90 % intervals
    # hold each true parameter in 90 % of them (binomial 3 sd: +-3.7 %). With s^2 over m
    # instead of m - p, or the normal quantile instead of Student's t, coverage falls to
    # 81-85 % (measured on these draws).
    rng = np.random.default_rng(7)
    t = np.linspace(-1.0, 1.0, 8)
    X = np.column_stack([np.ones_like(t), t, t * t])
    truth = np.array([0.5, -1.0, 2.0])
    hits = np.zeros(3)
    n = 600
    for _ in range(n):
        y = X @ truth + 0.2 * rng.standard_normal(t.size)
        b = np.linalg.lstsq(X, y, rcond=None)[0]
        fc = unc.covariance(X, X @ b - y)
        lo, hi = fc.intervals(b, 0.90)
        hits += (lo <= truth) & (truth <= hi)
    assert np.all(np.abs(hits / n - 0.90) < 0.037), hits / n


def test_known_sigma_gives_the_inverse_normal_matrix():
    X = np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 2.0]]) / 0.05
    fc = unc.covariance(X, np.array([0.3, -0.1, 0.2]), sigma=0.05)
    np.testing.assert_allclose(fc.cov, np.linalg.inv(X.T @ X), rtol=1e-12)
    assert fc.s2 == 1.0 and fc.known_sigma


def test_condition_and_least_determined_direction():
    a = np.linspace(0.0, 1.0, 10)
    ortho = unc.covariance(np.column_stack([np.ones(10), a - a.mean()]), np.ones(10) * 0.1)
    assert ortho.condition == pytest.approx(1.0)
    near = unc.covariance(np.column_stack([a, a * 1.001 + 1e-4 * np.sin(9 * a)]),
                          np.ones(10) * 0.1)
    assert near.condition > 1e5
    assert abs(abs(near.weak[0]) - 2 ** -0.5) < 1e-3 and near.weak[0] * near.weak[1] < 0.0


def test_undetermined_and_bad_input_refused():
    a = np.linspace(0.0, 1.0, 6)
    with pytest.raises(ValueError, match='singular'):
        unc.covariance(np.column_stack([a, 2.0 * a]), np.ones(6))
    with pytest.raises(ValueError, match='zero column'):
        unc.covariance(np.column_stack([a, np.zeros(6)]), np.ones(6))
    with pytest.raises(ValueError, match='no residual variance'):
        unc.covariance(np.eye(2), np.ones(2))
    with pytest.raises(ValueError, match='positive semi-definite'):
        unc.sqrt_psd(np.array([[1.0, 0.0], [0.0, -1.0]]))


def test_draws_have_the_covariance_and_are_seeded():
    cov = np.array([[4.0, 1.2], [1.2, 1.0]])
    d = unc.draw([1.0, -2.0], cov, 40000, seed=3)
    np.testing.assert_allclose(np.cov(d.T), cov, rtol=0.04, atol=0.02)
    np.testing.assert_allclose(d.mean(axis=0), [1.0, -2.0], atol=1e-12)   # antithetic
    assert unc.draw([1.0, -2.0], cov, 5, seed=3).tobytes() == \
        unc.draw([1.0, -2.0], cov, 5, seed=3).tobytes()
    assert not np.array_equal(unc.draw([1.0, -2.0], cov, 5, 3), unc.draw([1.0, -2.0], cov, 5, 4))
    assert np.array_equal(unc.draw([1.0, 2.0], np.zeros((2, 2)), 3), np.full((3, 2), [1., 2.]))


def test_band():
    b = unc.band([1.0, 2.0, 3.0, 4.0, 5.0])
    assert b == {'mean': 3.0, 'std': pytest.approx(np.std([1, 2, 3, 4, 5], ddof=1)),
                 'p5': pytest.approx(1.2), 'p95': pytest.approx(4.8)}
    assert np.isnan(unc.band([1.0, float('nan')])['p5'])


def test_stored_table_is_at_the_stored_defaults():
    # One source: the covariance was computed at params.py's values; a recalibration that
    # changes them without rewriting the table is caught here (and refused by the sweep).
    table = unc.stored()
    assert table.cov.shape == (len(table.names),) * 2
    assert table.stale(FishParams()) == {}
    assert np.all(np.diag(table.cov) > 0.0)
    name = table.names[-1]
    now = unc.get_value(FishParams(), name)
    moved = unc.with_values(FishParams(), {name: now * 0.9})
    assert table.stale(moved) == {name: (now, pytest.approx(now * 0.9))}


def test_with_values_sets_named_fields():
    p = unc.with_values(FishParams(), {'joint.k0': 0.3, 'fluid.cd_axial': 1.0})
    assert (p.joint.k0, p.fluid.cd_axial) == (0.3, 1.0)
    assert p.joint.viscous == FishParams().joint.viscous


CFG = sweep.SweepConfig(duration=2.0)


def _tiny(table, n, seed=0):
    return unc.sweep_with_bands([3.0], [0.3], CFG, table, n, seed, workers=1)


def test_sweep_bands_contain_the_nominal_and_are_reproducible(tmp_path):
    table = unc.stored()
    rows = _tiny(table, 3)
    r = rows[0]
    for m in unc.BANDED:
        assert r[f'{m}_p5'] <= r[m] <= r[f'{m}_p95'], (m, r)
        assert r[f'{m}_std'] > 0.0
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    unc.write_csv(rows, str(a))
    unc.write_csv(_tiny(table, 3), str(b))
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().splitlines()[0].endswith(','.join(unc.BAND_COLUMNS))
    # A wider covariance, a wider band: std about x 2 for x 4 the covariance (near-linear).
    wide = replace(table, cov=table.cov * 4.0)
    ratio = _tiny(wide, 3)[0]['speed_mps_std'] / r['speed_mps_std']
    assert 1.8 < ratio < 2.2, ratio


def test_zero_covariance_gives_zero_width():
    table = unc.stored()
    zero = replace(table, cov=np.zeros_like(table.cov))
    r = _tiny(zero, 3)[0]
    for m in unc.BANDED:
        assert r[f'{m}_p5'] == r[f'{m}_p95'] == r[f'{m}_mean'] == r[m]
        assert r[f'{m}_std'] == 0.0


def test_stale_table_refused():
    table = unc.stored()
    cfg = replace(CFG, params=unc.with_values(FishParams(), {table.names[0]: 0.5}))
    with pytest.raises(ValueError, match='other values'):
        unc.sweep_with_bands([3.0], [0.3], cfg, table, 3, workers=1)


def test_bootstrap_indices_seeded_with_replacement():
    a = unc.bootstrap_indices(12, 50, seed=2)
    assert a.shape == (50, 12) and a.min() >= 0 and a.max() <= 11
    assert np.array_equal(a, unc.bootstrap_indices(12, 50, seed=2))
    assert any(np.unique(row).size < 12 for row in a)         # with replacement
    assert all(np.unique(row).size >= 2 for row in unc.bootstrap_indices(2, 50, seed=0))
