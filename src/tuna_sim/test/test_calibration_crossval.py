"""Out-of-sample checks of the calibration (issue 16 item 1): the fits of Table II (air pivot)
and Table III (joint, tank trials) of scripts/calibrate_sim.py refitted on training splits and
scored on the held-out cells, beside the one-parameter rules on the same split.

Every fit here is run (nothing stored but the expected levels). The figures, measured with
``scripts/calibrate_sim.py --quick --crossval`` (docs/status.md):

  Table II, MAE      in-sample  1 -> 3 Hz  3 -> 1 Hz  leave one lag out
    model (inertia)    0.0340     0.0314     0.0413     0.0390
    constant rule      0.0261     0.0250     0.0289     0.0295
  Table III, m/s
    model (k0, b)      0.0137     0.1129     0.0079     0.0160
    scaling law        0.0107     0.0478     0.0159     0.0111

Each level is asserted within about a factor 1.5 (an order-of-magnitude regression fails),
and which of model and rule wins is asserted as measured: the model loses to the one-
parameter rule everywhere but Table III's 3 Hz -> 1 Hz. Of Table III's leave-one-lag-out
this runs one fold, 0.5 pi (the model's worst; the script runs all six, 0.0160 against the
scaling law's 0.0111): a fold refits two parameters on ten 10 s cells, about 25
evaluations.
"""

import os
import sys

import numpy as np
import pytest

from tuna_sim import crossval
from tuna_sim.params import FishParams


@pytest.fixture(scope='module')
def cal():
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', '..', 'scripts'))
    import calibrate_sim
    return calibrate_sim


def _figures(cal, target, splits, model, rule):
    return (crossval.cross_validate(target, splits, model),
            crossval.cross_validate(target, splits, rule))


def test_held_parameters_are_the_stored_ones(cal) -> None:
    stored = FishParams()
    assert cal.DAMPING_HELD == stored.pivot.damping
    assert cal.COULOMB_HELD == stored.joint.coulomb


def test_table2_out_of_sample_against_the_constant_rule(cal) -> None:
    """Stage (a) (turntable inertia, bearing damping held) on every split, 3 s runs."""
    target = cal.table2_array()
    splits = crossval.table_splits(sorted(cal.TABLE2), cal.LAGS)
    pivot = cal.pivot_model(FishParams(), 3.0, cal.DAMPING_HELD)
    model, rule = _figures(cal, target, splits, pivot, crossval.constant_rule(target))
    got = {g: (round(model[g].mae, 4), round(rule[g].mae, 4)) for g in model}
    print('\nTable II MAE (model, constant): %s' % got)
    measured = {'in-sample': (0.0340, 0.0261), '1 Hz -> 3 Hz': (0.0314, 0.0250),
                '3 Hz -> 1 Hz': (0.0413, 0.0289), 'leave one lag out': (0.0390, 0.0295)}
    assert set(got) == set(measured)
    for g, (m, c) in measured.items():
        assert m / 1.5 < model[g].mae < 1.5 * m, g
        assert rule[g].mae == pytest.approx(c, abs=1e-4), g
        # The constant swing factor beats the rig model on every split, in-sample too.
        assert model[g].mae > rule[g].mae, g
    inertia = [fd.params[0] for fig in model.values() for fd in fig.folds]
    assert 0.007 < min(inertia) and max(inertia) < 0.011


def test_table2_rows_do_not_separate_inertia_from_damping(cal) -> None:
    """With the damping free, one frequency row cannot tell the turntable's inertia from the
    bearing's damping: the 1 Hz row's fit puts the inertia on its lower bound and misses the
    3 Hz row by 0.27 (measured), ten times the constant rule."""
    target = cal.table2_array()
    splits = crossval.table_splits(sorted(cal.TABLE2), cal.LAGS, in_sample=False,
                                   columns=False)
    figs = crossval.cross_validate(target, splits[:1], cal.pivot_model(FishParams(), 3.0))
    fold = figs['1 Hz -> 3 Hz'].folds[0]
    print('\nTable II 1 Hz -> 3 Hz, damping free: params %s, MAE %.4f'
          % (fold.params, figs['1 Hz -> 3 Hz'].mae))
    assert fold.params[0] < 1e-3
    assert figs['1 Hz -> 3 Hz'].mae > 0.15


def test_table3_out_of_sample_against_the_scaling_law(cal) -> None:
    """Stage (d) ((k0 scale, viscous), Coulomb held) refitted on each frequency row and on the
    0.5 pi fold of leave-one-lag-out, scored on the held-out tank trials."""
    target = cal.table3_array()
    splits = [s for s in crossval.table_splits(sorted(cal.TABLE3), cal.LAGS, in_sample=False)
              if s.group != crossval.LEAVE_LAG_OUT or s.name == 'leave 0.5 pi out']
    model, rule = _figures(cal, target, splits,
                           cal.prototype_model(FishParams(), coulomb=cal.COULOMB_HELD),
                           crossval.scaling_law(target, sorted(cal.TABLE3)))
    got = {g: (round(model[g].mae, 4), round(rule[g].mae, 4)) for g in model}
    print('\nTable III MAE (model, scaling law): %s\nparams %s'
          % (got, [fd.params for fig in model.values() for fd in fig.folds]))
    # Measured: model 0.1129 / 0.0079 / 0.0264 (the fold), scaling law 0.0478 / 0.0159 /
    # 0.0164.
    up, down, edge = model['1 Hz -> 3 Hz'], model['3 Hz -> 1 Hz'], model[crossval.LEAVE_LAG_OUT]
    assert 0.07 < up.mae < 0.17
    assert 0.004 < down.mae < 0.012
    assert 0.017 < edge.mae < 0.04 and edge.cells == 2
    assert rule['1 Hz -> 3 Hz'].mae == pytest.approx(0.0478, abs=1e-4)
    assert rule['3 Hz -> 1 Hz'].mae == pytest.approx(0.0159, abs=1e-4)
    assert rule[crossval.LEAVE_LAG_OUT].mae == pytest.approx(0.01645, abs=1e-4)
    # Extrapolating up in frequency the model loses to the scaling law by more than 2x: the
    # 1 Hz row asks for a coil far weaker than the 12-cell fit's (k0 x 1.63).
    assert up.mae > 2.0 * rule['1 Hz -> 3 Hz'].mae
    assert up.folds[0].params[0] < 1.0
    # Down in frequency it wins by about 2x. Without the 0.5 pi column it loses there: the
    # fit runs the coil constant onto its upper bound and misses 3 Hz / 0.5 pi by 0.05.
    assert down.mae < 0.7 * rule['3 Hz -> 1 Hz'].mae
    assert edge.mae > rule[crossval.LEAVE_LAG_OUT].mae
    assert edge.folds[0].params[0] > 1.9


def test_table3_does_not_determine_the_coulomb_term_nor_k0(cal) -> None:
    """Joints of the --identify profiles, refitted there on the 12 cells: Coulomb 0 and
    0.07 N m ((k0, b) refitted), and k0 x 1.45 and 1.9 (Coulomb held, b refitted), fit
    Table III equally well (RMS 0.0185 m/s each, measured)."""
    target = cal.table3_array()
    rms = []
    for joint in ((1.6931, 0.0740, 0.0), (1.5419, 0.0496, 0.07),
                  (1.45, 0.0692, cal.COULOMB_HELD), (1.9, 0.0733, cal.COULOMB_HELD)):
        z = cal.table3_prototype(cal.with_joint(FishParams(), *joint)) - target
        rms.append(float(np.sqrt(np.mean(z * z))))
    print('\nTable III RMS along the profiles: %s' % np.round(rms, 5))
    assert max(rms) - min(rms) < 5e-4 and max(rms) < 0.02
