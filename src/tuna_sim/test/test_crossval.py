"""The split logic and the one-parameter rules of tuna_sim.crossval, on the paper's tables."""

import numpy as np
import pytest

from tuna_sim import crossval

FREQS = (1.0, 3.0)
LAGS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
# Tables II (swing factor) and III (tank speed, m/s) of Wang et al. (Robotica 2021).
TABLE2 = np.array([[0.38, 0.40, 0.35, 0.40, 0.37, 0.31],
                   [0.37, 0.39, 0.35, 0.29, 0.39, 0.36]])
TABLE3 = np.array([[0.02, 0.02, 0.02, 0.0377, 0.03, 0.02],
                   [0.11, 0.12, 0.12, 0.12, 0.13, 0.13]])


def test_splits_partition_the_table() -> None:
    splits = crossval.table_splits(FREQS, LAGS)
    assert [s.name for s in splits] == (['in-sample', '1 Hz -> 3 Hz', '3 Hz -> 1 Hz']
                                        + ['leave %g pi out' % a for a in LAGS])
    assert np.all(splits[0].train) and np.all(splits[0].test)
    for s in splits[1:]:
        assert not np.any(s.train & s.test)
    for s in splits[1:3]:
        assert np.all(s.train | s.test) and s.train.sum() == 6
    folds = [s for s in splits if s.group == crossval.LEAVE_LAG_OUT]
    assert len(folds) == 6
    assert np.array_equal(sum(s.test.astype(int) for s in folds), np.ones((2, 6), int))
    assert all(s.train.sum() == 10 for s in folds)
    assert crossval.cells_of(folds[2].test, FREQS, LAGS) == [(1.0, 0.2), (3.0, 0.2)]
    kinds = crossval.table_splits(FREQS, LAGS, in_sample=False, columns=False)
    assert [s.name for s in kinds] == ['1 Hz -> 3 Hz', '3 Hz -> 1 Hz']


def test_scaling_slope_is_least_squares_through_the_origin() -> None:
    f = np.array([1.0, 2.0, 3.0])
    assert crossval.scaling_slope(f, 0.04 * f) == pytest.approx(0.04)
    rng = np.random.default_rng(1)
    v = rng.normal(size=3)
    s = crossval.scaling_slope(f, v)
    # The residual is orthogonal to f (normal equation of min_s |v - s f|^2).
    assert np.dot(v - s * f, f) == pytest.approx(0.0, abs=1e-12)


def test_scaling_law_on_table3() -> None:
    """Table III's scaling-law baseline, v = s f: on the 1 Hz row s is the row mean, so it
    predicts 3 x 0.0246 = 0.074 m/s at 3 Hz, far under the measured 0.11-0.13."""
    figs = crossval.cross_validate(TABLE3, crossval.table_splits(FREQS, LAGS),
                                   crossval.scaling_law(TABLE3, FREQS))
    one_to_three = figs['1 Hz -> 3 Hz'].folds[0]
    assert one_to_three.params[0] == pytest.approx(TABLE3[0].mean())
    assert np.allclose(one_to_three.predicted, 3.0 * TABLE3[0].mean())
    assert figs['3 Hz -> 1 Hz'].folds[0].params[0] == pytest.approx(TABLE3[1].mean() / 3.0)
    got = {g: round(fig.mae, 4) for g, fig in figs.items()}
    assert got == {'in-sample': 0.0107, '1 Hz -> 3 Hz': 0.0478, '3 Hz -> 1 Hz': 0.0159,
                   'leave one lag out': 0.0111}
    assert figs['leave one lag out'].cells == 12 and len(figs['leave one lag out'].folds) == 6


def test_constant_rule_on_table2() -> None:
    figs = crossval.cross_validate(TABLE2, crossval.table_splits(FREQS, LAGS),
                                   crossval.constant_rule(TABLE2))
    assert figs['in-sample'].folds[0].params[0] == pytest.approx(TABLE2.mean())
    got = {g: round(fig.mae, 4) for g, fig in figs.items()}
    assert got == {'in-sample': 0.0261, '1 Hz -> 3 Hz': 0.025, '3 Hz -> 1 Hz': 0.0289,
                   'leave one lag out': 0.0295}


def test_pooled_figure_and_parameter_spread() -> None:
    """A group's MAE pools the held-out errors of its folds (not a mean of fold MAEs)."""
    target = np.arange(12.0).reshape(2, 6)

    def off_by_fold(train: np.ndarray, test: np.ndarray):
        k = float(np.nonzero(test[0])[0][0]) if test[0].any() else 0.0
        return target[test] + k, (k,)
    figs = crossval.cross_validate(target, crossval.table_splits(FREQS, LAGS), off_by_fold)
    assert figs['in-sample'].mae == 0.0
    lolo = figs['leave one lag out']
    assert lolo.mae == pytest.approx(np.mean(np.arange(6.0))) and lolo.max_error == 5.0
    lo, hi = crossval.parameter_spread(figs)
    assert lo[0] == 0.0 and hi[0] == 5.0
