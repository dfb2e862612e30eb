"""Calibrated defaults against the paper: Table II swing factors in air, Fig. 17 rise.

The defaults of PivotParams / FluidParams / FinParams come from scripts/calibrate_sim.py;
these tests re-measure the figures with short runs (no stored results).
"""

import math
import os
import sys

import numpy as np

from tuna_sim import sweep
from tuna_sim.params import FishParams, PivotParams

LAGS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
# Table II of Wang et al. (Robotica 2021): swing factor A_head / A_tail in air on the pivot.
TABLE2 = np.array([[0.38, 0.40, 0.35, 0.40, 0.37, 0.31],     # 1 Hz
                   [0.37, 0.39, 0.35, 0.29, 0.39, 0.36]])    # 3 Hz


def _swing_table(params: FishParams, duration: float = 3.0) -> np.ndarray:
    cfg = sweep.SweepConfig(duration=duration, env='air-pivot', params=params)
    return np.array([[sweep.run_cell(f, lag, cfg)['swing_factor'] for lag in LAGS]
                     for f in (1.0, 3.0)])


def test_swing_factor_in_air_matches_table2() -> None:
    z = _swing_table(FishParams())
    mae = float(np.mean(np.abs(z - TABLE2)))
    free = _swing_table(FishParams(pivot=PivotParams(damping=0.0, inertia=0.0)))
    mae_free = float(np.mean(np.abs(free - TABLE2)))
    print('\nTable II swing factors (rows 1, 3 Hz):\n%s\nMAE %.4f (free pivot %.4f)'
          % (np.round(z, 3), mae, mae_free))
    assert mae <= 0.05
    assert np.all((z > 0.25) & (z < 0.45))
    # The rig's inertia matters: a massless frictionless pivot is far off the paper.
    assert mae_free > 0.2


def test_speed_rise_helper_on_a_known_curve() -> None:
    # x(t) of v(t) = V tanh(t / tau): x = V tau ln cosh(t / tau); the one-period window mean
    # of v is within a few per mill of v at the window centre for P << tau.
    big_v, tau, f = 0.2, 1.0, 10.0
    t = np.arange(1, 1001) * 0.01
    x = big_v * tau * np.log(np.cosh(t / tau))
    run = {'t': t, 'obs': np.stack([x] + [np.zeros_like(t)] * 9, axis=1)}
    mean, rise = sweep.speed_rise(f, run, 0.9)
    assert abs(mean - big_v) < 1e-3
    assert abs(rise - tau * math.atanh(0.9 * mean / big_v)) < 0.02
    assert math.isnan(sweep.speed_rise(f, run, 1.5)[1])


def test_table3_with_the_prototype_drive_and_fitted_joint_friction() -> None:
    """Stage (d) of scripts/calibrate_sim.py: with the prototype's drive (servo only inside a
    10 s run) and its fitted joint (PROTOTYPE_JOINT) Table III is within 0.02 m/s MAE; the
    stored joint is not (the gap the status notes report)."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', '..', 'scripts'))
    import calibrate_sim as cal
    ref = np.array([cal.TABLE3[f] for f in sorted(cal.TABLE3)])
    fitted = cal.table3_prototype(cal.with_joint(FishParams(), *cal.PROTOTYPE_JOINT))
    stored = cal.table3_prototype(FishParams())
    mae, mae_stored = (float(np.mean(np.abs(z - ref))) for z in (fitted, stored))
    print('\nTable III, prototype drive: fitted joint MAE %.4f, stored joint %.4f\n%s'
          % (mae, mae_stored, np.round(fitted, 3)))
    assert mae <= 0.02
    assert mae_stored > 0.05


def test_table3_as_tank_trials_with_the_graph_drive() -> None:
    """Stage (f) of scripts/calibrate_sim.py (report only): Table III as tank trials from
    rest with the graph's drive. Each cell is the sweep's tank_speed_mps of the closed-loop
    EM run; from rest the 3 Hz trials are slower than the second-half means. The stored
    model misses 0.02 m/s MAE this way too (0.022, the gap the status notes report)."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', '..', 'scripts'))
    import calibrate_sim as cal
    ref = np.array([cal.TABLE3[f] for f in sorted(cal.TABLE3)])
    tank = cal.table3_tank(FishParams())
    half = cal.table3_tank(FishParams(), column='speed_mps')
    cfg = sweep.SweepConfig(joints='em', controller_mode='closed_loop')
    assert tank[1, 3] == sweep.run_cell(3.0, 0.3, cfg)['tank_speed_mps']
    mae, mae_half = (float(np.mean(np.abs(z - ref))) for z in (tank, half))
    print('\nTable III, graph drive: tank trials MAE %.4f, second half %.4f\n%s'
          % (mae, mae_half, np.round(tank, 3)))
    assert np.all(tank[1] < half[1])
    assert mae < mae_half


def test_table3_held_stage_sets_fluid_and_fin_and_runs_the_held_gait() -> None:
    """Stage (e) of scripts/calibrate_sim.py (report only): its parameters land in the right
    dataclasses and its Table III cells are the ideal-joint sweep's speeds."""
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..', '..', 'scripts'))
    import calibrate_sim as cal
    values = {'cd_axial': 0.7, 'cf_lateral': 1.9, 'k_lateral': 0.8, 'k_lift': 1.7,
              'c_d0': 0.09, 'k_drag': 0.9, 'force_point': 0.3}
    assert set(values) == set(cal.HELD_BOUNDS)
    p = cal.with_held_fluid(FishParams(), values)
    got = {k: getattr(p.fluid if k in cal.FLUID_FIELDS else p.fin, k) for k in values}
    assert got == values
    assert p.fin.area == FishParams().fin.area and p.fluid.k_axial == FishParams().fluid.k_axial
    z = cal.table3_held(p, duration=2.0)
    one = sweep.run_cell(3.0, 0.3, sweep.SweepConfig(duration=2.0, params=p))['speed_mps']
    assert z.shape == (2, 6) and z[1, 3] == one
