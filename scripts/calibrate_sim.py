"""Calibrate the simulator's free parameters against the paper's figures and tables.

    scripts/with-env python scripts/calibrate_sim.py [--quick] [--table3] [--table3-fit]
        [--table3-held]
    scripts/with-env python scripts/calibrate_sim.py [--quick] --crossval [--crossval-free]
    scripts/with-env python scripts/calibrate_sim.py [--quick] --identify
    scripts/with-env python scripts/calibrate_sim.py [--coil] [--coil-sensitivity]
    scripts/with-env python scripts/calibrate_sim.py [--quick] --uncertainty [--write]
        [--bootstrap N] [--bootstrap-seed S]

Stages (each a bounded least-squares fit with scipy.optimize.least_squares, trust-region
reflective, finite-difference Jacobian):

(a) Air-pivot rig, Table II of Wang et al. (Robotica 2021): swing factor
    ht = A_head / A_tail (head-tip over fin-tip half peak-to-peak, lateral = world y) of the
    fish on a base turning about the vertical axis through its straight-body centre of
    gravity, at 1 and 3 Hz, phase lags 0 .. 0.5 pi. Joints: ideal, the Fig. 17 amplitudes
    (0.26, 0.26, 0.12) rad (the paper gives no amplitudes for Table II). Free: the turntable
    yaw inertia I_t in [0, 0.05] kg m^2 (a 1 kg disc of 0.3 m diameter has
    m r^2 / 2 = 0.011 kg m^2); the bearing viscous damping c is held at DAMPING_HELD
    (0.0215 N m s/rad, the stored value of an earlier fit of both): the 12 cells do not
    determine it (``--identify``). Residuals r_ij = ht_model - ht_paper (12 cells); runs of
    ``--pivot-duration`` s, figures over the second half.

(b) Fluid, Fig. 17: ideal joints, 3 Hz, 0.3 pi, (0.26, 0.26, 0.12) rad, 0.5 s ramp, 10 s.
    Targets: steady speed V (CoM, 5-10 s) = 0.16 m/s and the 90 % rise time (first time the
    one-period moving-window speed reaches 0.9 V, :func:`tuna_sim.sweep.speed_rise`) = 2.0 s.
    Free: the axial drag coefficient C_D on Table I's S_x in [0.1, 1.5] and the fin lift
    factor k_lift (C_L = k_lift sin 2 alpha) in [0.5, pi] (pi: 2-D thin-airfoil slope
    2 pi / rad, the upper bound of any planform). Residuals: (V - 0.16) / 0.005 and
    (t90 - 2.0) / 0.25 (the paper's "about 2 s" is read off a plot). The axial added-mass
    fraction is not fitted: it is set from potential theory (see FluidParams.k_axial) and
    moves t90 by only ~0.3 s over 0 .. 0.1.

(c) Optional (``--table3``), report only, no fit: Table III speeds with the EM joints at
    13.5 V driven by the graph's closed loop (CPG, gait corrector, controllers: it holds the
    commanded gait), as second-half means and as tank trials (see (d)).

(d) Optional (``--table3-fit``); its result is stored as the joint defaults of
    EMJointParams: Table III as the prototype was driven and measured. The prototype's
    FFT + PID loops update once per 10.24 s group, so inside a 10 s trial its joints run on
    the inner servo alone (the sweep's 'open_loop'; the graph's closed loop holds the
    commanded gait and so swims like the ideal joints, 0.16 m/s at the Fig. 17 point, not
    the prototype's 0.12). The speeds are tank trials (the sweep's tank_speed_mps): the
    paper's 1.5 m tank leaves the 0.44 m fish about 1.06 m of travel, which the Fig. 17 gait
    covers in about 7 s from rest, so its 3 Hz speeds cannot be second-half means of 10 s
    runs. Free: the coil torque constant scale (k0 x s of EARLIER_JOINT's 0.15 N m/A) in
    [0.3, 2] and the joint viscous friction b in [0, 0.2] N m s/rad (seals, skin and
    bearings: unknown for the prototype); the Coulomb friction is held at COULOMB_HELD
    (0.0034 N m, the stored value of an earlier fit of all three): the 12 cells do not
    determine it (``--identify``). The coil's R, L and current limit stay at their design
    estimate. Residuals: the 12 speeds minus the paper's.
    The graph's swing priors (bench/identify_swing.py) and the motion figures of
    docs/control.md were redone on the result.

(e) Optional (``--table3-held``), fitted but not stored: can a fluid calibration meet
    Table III and Fig. 17 at once when the joints hold the commanded gait (what the graph's
    closed loop does; the ideal joints stand in for it)? Free: cd_axial [0.05, 1.5],
    cf_lateral [0.8, 2.0] (2.0: a 2-D flat plate broadside), k_lateral [0.5, 1.2], k_lift
    [0.5, pi], fin c_d0 [0.01, 0.1], k_drag [0.3, 1.0] (C_D(90 deg) up to 2.1) and
    force_point [0.1, 0.5]; the fin area (Table I) and k_axial (potential theory) stay.
    Residuals: the 12 Table III speeds / 0.01 m/s (soft-L1 loss, so about an MAE) plus the
    Fig. 17 speed and rise against a target, for three targets from the paper's figures
    (0.16 m/s, 2 s) to the edge of the tolerance (0.14 m/s, 3 s): the trade-off between the
    two figures. Each prints the parameters (and which sit on a bound), the 12 cells and the
    Fig. 18 shape check.

Out-of-sample checks (``--crossval``, only these): stages (a) and (d) refitted on each
split of :func:`tuna_sim.crossval.table_splits` (train on the 1 Hz row and score the 3 Hz
row, the reverse, leave one phase-lag column out; in-sample for reference), from the
stored defaults (the fluid of (b) stays), beside a one-parameter rule on the same split:
for Table III the scaling law v = s f, for Table II a constant swing factor (the scaling
law of a ratio of amplitudes; :mod:`tuna_sim.crossval`). ``--crossval-free`` also refits
the held parameters (damping, Coulomb) on each split.

The 'coil' joint model (``--coil``, only this; :mod:`tuna_sim.coil`, issue 16 item 2): R, L
and k0 from one coil design scaled together by the turns factor n (k0 ~ n, R, L ~ n^2), the
friction held at plausible values (viscous 0.002 N m s/rad, Coulomb 0.005 N m), the joints
on the prototype's 1 kHz servo (:data:`tuna_sim.coil.PROTOTYPE_SERVO`). Free: n, fitted to
Table III (tank trials) on the grid :data:`COIL_GRID` (the voltage-saturated drive makes the
cells jagged in n, so a grid, not a gradient step): the whole grid's table is simulated once
and every split of the out-of-sample checks picks its own grid value from it
(:func:`tuna_sim.crossval.grid_fit`), beside the scaling law on the same split.

Identifiability (``--identify``, only this): the in-sample MAE / RMS with the bearing damping
(Table II) or the Coulomb term (Table III) held at a range of values and the others
refitted, and the three-parameter joint fit from four starts.

Uncertainty (``--uncertainty``, only this; issue 16 item 5, :mod:`tuna_sim.uncertainty`):
each stage's central-difference Jacobian at the stored values, its covariance s^2 (J^T J)^-1
(residual variance from the 12 cells; Fig. 17's residuals are divided by their tolerances,
known sigma), the condition number and least determined combination with every parameter
free, then with the held ones held (:data:`UNCERTAINTY_STAGES`); ``--write`` stores the
last as tuna_sim/param_covariance.py, which ``tuna sweep --uncertainty`` draws from.
``--bootstrap N`` also refits the stored parametrisation on N resamples of the cells.

Prints the start values, the fitted values, the residuals and the figures before/after.
The fitted values are stored by hand as the defaults in tuna_sim/params.py.
"""

import argparse
import math
import os
import sys
import time
from dataclasses import replace
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import least_squares

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', 'src', 'tuna_sim'))

from tuna_sim import coil, crossval, sweep  # noqa: E402
from tuna_sim.params import FishParams, PivotParams  # noqa: E402

LAGS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
TABLE2 = {1.0: (0.38, 0.40, 0.35, 0.40, 0.37, 0.31),
          3.0: (0.37, 0.39, 0.35, 0.29, 0.39, 0.36)}
TABLE3 = {1.0: (0.02, 0.02, 0.02, 0.0377, 0.03, 0.02),
          3.0: (0.11, 0.12, 0.12, 0.12, 0.13, 0.13)}
FIG17_SPEED = 0.16
FIG17_RISE = 2.0
SPEED_SCALE = 0.005
RISE_SCALE = 0.25
PIVOT_BOUNDS = ((0.0, 0.0), (0.05, 0.1))           # (inertia kg m^2, damping N m s/rad)
# Held, not fitted: Table II's 12 cells give MAE 0.0335-0.0340 (RMS 0.0421-0.0424) for any
# bearing damping in 0 .. 0.0215 N m s/rad with the inertia refitted (--identify, 3 s runs);
# the value is the stored PivotParams.damping.
DAMPING_HELD = 0.0215
FLUID_BOUNDS = ((0.1, 0.5), (1.5, math.pi))        # (cd_axial, k_lift)


def uncalibrated(params: FishParams) -> FishParams:
    """The project's values before this calibration (the fit's starting point): C_D = 0.3
    (streamlined hull), k_lift = 0.95, k_axial = 0.1, free frictionless pivot."""
    p = with_fluid(with_pivot(params, 0.0, 0.0), 0.3, 0.95)
    return replace(p, fluid=replace(p.fluid, k_axial=0.1))


def swing_cells(params: FishParams, cells: Sequence[Tuple[float, float]],
                duration: float = 4.0) -> np.ndarray:
    """Swing factors of the (frequency Hz, lag pi) cells, ideal joints, air pivot (in this
    process: a 3 s cell takes ~0.05 s, less than a worker pool's start)."""
    cfg = sweep.SweepConfig(duration=duration, env='air-pivot', params=params)
    return np.array([sweep.run_cell(f, lag, cfg)['swing_factor'] for f, lag in cells])


def swing_table(params: FishParams, duration: float = 4.0) -> np.ndarray:
    """Swing factors (2, 6): rows 1 and 3 Hz, columns :data:`LAGS`, ideal joints, air pivot."""
    cells = [(f, lag) for f in sorted(TABLE2) for lag in LAGS]
    return swing_cells(params, cells, duration).reshape(len(TABLE2), len(LAGS))


def table2_array() -> np.ndarray:
    """Table II of the paper as a (2, 6) array (rows 1, 3 Hz)."""
    return np.array([TABLE2[f] for f in sorted(TABLE2)])


def with_pivot(params: FishParams, inertia: float, damping: float) -> FishParams:
    """Copy with the air-pivot rig's turntable inertia (kg m^2) and bearing damping."""
    return replace(params, pivot=PivotParams(damping=damping, inertia=inertia))


def with_fluid(params: FishParams, cd_axial: float, k_lift: float) -> FishParams:
    """Copy with the axial drag coefficient and the fin lift factor changed."""
    return replace(params, fluid=replace(params.fluid, cd_axial=cd_axial),
                   fin=replace(params.fin, k_lift=k_lift))


def fig17(params: FishParams, duration: float = 10.0) -> Tuple[float, float]:
    """(steady speed m/s over the second half, 90 % rise time s) of the Fig. 17 gait."""
    run = sweep.simulate(3.0, 0.3, sweep.SweepConfig(duration=duration, params=params))
    return sweep.speed_rise(3.0, run, 0.9)


def all_cells() -> np.ndarray:
    """The mask of every cell of Table II / III (2, 6)."""
    return np.ones((len(TABLE3), len(LAGS)), bool)


def cells_of(mask: np.ndarray) -> List[Tuple[float, float]]:
    """The (frequency Hz, lag pi) cells of a (2, 6) mask in ``table[mask]`` order."""
    return crossval.cells_of(mask, sorted(TABLE3), LAGS)


def fit_pivot(params: FishParams, duration: float, train: Optional[np.ndarray] = None,
              damping: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray, int]:
    """Least-squares fit of (inertia, damping) to the Table II cells of the mask ``train``
    (None: all 12); with ``damping`` given it is held there and only the inertia is fitted.
    Returns (inertia, damping), the residuals on the training cells in ``table[train]``
    order, and nfev."""
    train = all_cells() if train is None else train
    cells = cells_of(train)
    target = table2_array()[train]
    free = slice(0, 2) if damping is None else slice(0, 1)

    def full(x: Sequence[float]) -> List[float]:
        return list(x) if damping is None else list(x) + [damping]

    def res(x: Sequence[float]) -> np.ndarray:
        return swing_cells(with_pivot(params, *full(x)), cells, duration) - target

    lo, hi = np.array(PIVOT_BOUNDS[0])[free], np.array(PIVOT_BOUNDS[1])[free]
    x0 = np.clip(np.array([0.01, 0.01])[free], lo, hi)
    sol = least_squares(res, x0, bounds=(lo, hi), x_scale=[0.01, 0.01][free],
                        diff_step=[5e-4, 2e-3][free], xtol=1e-4, ftol=1e-5, max_nfev=40)
    return np.array(full(sol.x)), sol.fun, sol.nfev


def fit_fluid(params: FishParams, duration: float) -> Tuple[np.ndarray, np.ndarray, int]:
    """Least-squares fit of (cd_axial, k_lift) to the Fig. 17 speed and rise time."""

    def res(x: Sequence[float]) -> np.ndarray:
        v, rise = fig17(with_fluid(params, x[0], x[1]), duration)
        if not math.isfinite(rise):
            rise = duration
        return np.array([(v - FIG17_SPEED) / SPEED_SCALE, (rise - FIG17_RISE) / RISE_SCALE])

    x0 = np.array([params.fluid.cd_axial, params.fin.k_lift])
    x0 = np.clip(x0, FLUID_BOUNDS[0], FLUID_BOUNDS[1])
    sol = least_squares(res, x0, bounds=FLUID_BOUNDS, x_scale=[0.3, 0.5], diff_step=0.02,
                        xtol=1e-4, ftol=1e-6, max_nfev=40)
    return sol.x, sol.fun, sol.nfev


PROTO_BOUNDS = ((0.3, 0.0, 0.0), (2.0, 0.2, 0.1))  # (k0 scale, viscous, Coulomb)
# The joint before stage (d): the coil design estimate (k0 N m/A, viscous N m s/rad,
# Coulomb N m). Stage (d) scales k0 from it.
EARLIER_JOINT = (0.15, 0.002, 0.005)
# Stage (d)'s start and result (December 2026, from (0.8, 0.06, 0.005); starts (1.46, 0.092,
# 0.05) and (1.0, 0.03, 0.01) end within 0.0003 m/s of it): Table III tank MAE 0.0136 m/s,
# no parameter on a bound. Stored as the defaults (k0 = 0.15 x 1.6768 = 0.25152 N m/A).
PROTO_START = (0.8, 0.06, 0.005)
PROTOTYPE_JOINT = (1.6768, 0.0734, 0.0034)
# Held, not fitted: Table III's 12 cells give RMS 0.0185-0.0187 m/s (MAE 0.0137-0.0144) for
# any Coulomb term in 0 .. 0.1 N m (the whole range) with (k0, b) refitted, and four starts
# of the three-parameter fit end at 0.015-0.060 N m (--identify); the value is the stored
# EMJointParams.coulomb (of the order of the coil estimate's 0.005 N m).
COULOMB_HELD = PROTOTYPE_JOINT[2]


def with_joint(params: FishParams, k0_scale: float, viscous: float, coulomb: float
               ) -> FishParams:
    """Copy with the coil torque constant k0 = EARLIER_JOINT's x k0_scale and the joint
    friction changed."""
    return replace(params, joint=replace(params.joint, k0=EARLIER_JOINT[0] * k0_scale,
                                         viscous=viscous, coulomb=coulomb))


def table3_prototype_cells(params: FishParams, cells: Sequence[Tuple[float, float]],
                           duration: float = 10.0, column: str = 'tank_speed_mps'
                           ) -> np.ndarray:
    """Table III speeds (m/s) of the (frequency Hz, lag pi) cells as the prototype was driven
    and measured: its controllers (FFT groups of 10.24 s) make no correction inside a 10 s
    trial, so the joints run on the inner servo alone (the sweep's 'open_loop'); speeds as
    tank trials (tank_speed_mps; ``column`` 'speed_mps' gives the second-half means)."""
    cfg = sweep.SweepConfig(duration=duration, joints='em', params=params,
                            controller_mode='open_loop')
    return np.array([r[column] for r in sweep.run_cells(cells, cfg)])


def table3_prototype(params: FishParams, duration: float = 10.0, column: str = 'tank_speed_mps'
                     ) -> np.ndarray:
    """Table III cells (2, 6) of :func:`table3_prototype_cells` (rows 1, 3 Hz)."""
    return table3_prototype_cells(params, cells_of(all_cells()), duration, column).reshape(
        len(TABLE3), len(LAGS))


def table3_array() -> np.ndarray:
    """Table III of the paper as a (2, 6) array (rows 1, 3 Hz), m/s."""
    return np.array([TABLE3[f] for f in sorted(TABLE3)])


def fit_prototype(params: FishParams, x0: Sequence[float] = PROTO_START,
                  train: Optional[np.ndarray] = None, coulomb: Optional[float] = None,
                  k0_scale: Optional[float] = None) -> Tuple[np.ndarray, np.ndarray, int]:
    """Stage (d): least-squares fit of (k0 scale, viscous N m s/rad, Coulomb N m) to the
    Table III cells of the mask ``train`` (None: all 12) with the prototype's drive
    (:func:`table3_prototype_cells`); a ``coulomb`` or ``k0_scale`` given is held there and
    the others are fitted. Returns (all three values, residuals on the training cells in
    ``table[train]`` order, nfev)."""
    train = all_cells() if train is None else train
    cells = cells_of(train)
    target = table3_array()[train]
    held = (k0_scale, None, coulomb)
    free = np.array([h is None for h in held])

    def full(x: Sequence[float]) -> List[float]:
        it = iter(x)
        return [next(it) if h is None else h for h in held]

    def res(x: Sequence[float]) -> np.ndarray:
        return table3_prototype_cells(with_joint(params, *full(x)), cells) - target

    lo, hi = np.array(PROTO_BOUNDS[0])[free], np.array(PROTO_BOUNDS[1])[free]
    x0 = np.clip(np.asarray(x0, float)[free], lo, hi)
    sol = least_squares(res, x0, bounds=(lo, hi), x_scale=np.array([0.2, 0.02, 0.01])[free],
                        diff_step=np.array([0.05, 0.05, 0.2])[free], xtol=1e-3, ftol=1e-4,
                        max_nfev=30)
    return np.array(full(sol.x)), sol.fun, sol.nfev


HELD_BOUNDS = {'cd_axial': (0.05, 1.5), 'cf_lateral': (0.8, 2.0), 'k_lateral': (0.5, 1.2),
               'k_lift': (0.5, math.pi), 'c_d0': (0.01, 0.1), 'k_drag': (0.3, 1.0),
               'force_point': (0.1, 0.5)}
# Fig. 17 targets of stage (e): (speed m/s, 90 % rise s).
HELD_TARGETS = {"the paper's figures": (0.16, 2.0),
                'the speed tolerance, a slower rise': (0.15, 2.5),
                'the edge of the tolerance': (0.14, 3.0)}
FLUID_FIELDS = ('cd_axial', 'cf_lateral', 'k_lateral')


def with_held_fluid(params: FishParams, values: dict) -> FishParams:
    """Copy with stage (e)'s fluid and fin parameters (a dict name -> value) changed."""
    fl = {k: v for k, v in values.items() if k in FLUID_FIELDS}
    fin = {k: v for k, v in values.items() if k not in FLUID_FIELDS}
    return replace(params, fluid=replace(params.fluid, **fl), fin=replace(params.fin, **fin))


def table3_held(params: FishParams, duration: float = 10.0) -> np.ndarray:
    """Table III cells (2, 6) with the commanded gait held exactly (ideal joints)."""
    cfg = sweep.SweepConfig(duration=duration, params=params)
    rows = sweep.run_grid(sorted(TABLE3), LAGS, cfg)
    return np.array([r['speed_mps'] for r in rows]).reshape(len(TABLE3), len(LAGS))


# Starts of stage (e): the stored fluid, and a drag-dominated fin (weaker lift, broadside
# plate drag, broad body) near where an earlier multi-start search ended.
HELD_STARTS = ({}, {'cd_axial': 0.6, 'cf_lateral': 1.9, 'k_lateral': 1.0, 'k_lift': 1.7,
                    'c_d0': 0.09, 'k_drag': 0.95, 'force_point': 0.45})


def fit_held(params: FishParams, fig17_target: Tuple[float, float]
             ) -> Tuple[dict, int, float]:
    """Stage (e): least squares of :data:`HELD_BOUNDS` on Table III with the Fig. 17 speed
    and rise pulled onto ``fig17_target`` (weights raised in a second pass; from each of
    :data:`HELD_STARTS`); returns (values, evaluations, Table III MAE) of the start that
    ends nearest the target, ties broken by the MAE."""
    names = list(HELD_BOUNDS)
    lo = np.array([HELD_BOUNDS[k][0] for k in names])
    hi = np.array([HELD_BOUNDS[k][1] for k in names])
    target = np.array([TABLE3[f] for f in sorted(TABLE3)]).ravel()
    v_t, r_t = fig17_target
    seen = {}

    def evaluate(x: Sequence[float]) -> Tuple[np.ndarray, float, float]:
        key = tuple(np.round(x, 12))
        if key not in seen:
            p = with_held_fluid(params, dict(zip(names, map(float, x))))
            v, rise = fig17(p)
            seen[key] = (table3_held(p).ravel() - target, v,
                         rise if math.isfinite(rise) else 10.0)
        return seen[key]

    def res(x: Sequence[float], sv: float, sr: float) -> np.ndarray:
        z, v, rise = evaluate(x)
        return np.concatenate([z / 0.01, [(v - v_t) / sv, (rise - r_t) / sr]])

    best, nfev = None, 0
    stored = {k: getattr(params.fluid if k in FLUID_FIELDS else params.fin, k) for k in names}
    for start in HELD_STARTS:
        x = np.clip([{**stored, **start}[k] for k in names], lo + 1e-6, hi - 1e-6)
        for sv, sr in ((4e-3, 0.2), (1e-3, 0.05)):
            sol = least_squares(res, x, args=(sv, sr), bounds=(lo, hi), x_scale=hi - lo,
                                diff_step=2e-3, loss='soft_l1', xtol=1e-4, ftol=1e-5,
                                max_nfev=40)
            x, nfev = sol.x, nfev + sol.nfev
        z, v, rise = evaluate(x)
        miss = round(max(abs(v - v_t) / 0.002, abs(rise - r_t) / 0.1))  # 0: on target
        mae = float(np.mean(np.abs(z)))
        if best is None or (miss, mae) < (best[0], best[2]):
            best = (miss, dict(zip(names, map(float, x))), mae)
    return best[1], nfev, best[2]


def table3_graph(params: FishParams, duration: float = 10.0,
                 column: str = 'tank_speed_mps') -> np.ndarray:
    """Table III cells (2, 6) as tank trials (m/s, the sweep's tank_speed_mps; ``column``
    'speed_mps' gives the second-half means instead) with the graph's drive: EM joints at
    13.5 V, CPG, gait corrector and controllers."""
    cfg = sweep.SweepConfig(duration=duration, joints='em', params=params,
                            controller_mode='closed_loop')
    rows = sweep.run_grid(sorted(TABLE3), LAGS, cfg)
    return np.array([r[column] for r in rows]).reshape(len(TABLE3), len(LAGS))


def _on_bound(values: dict, tol: float = 1e-3) -> list:
    """Names of :data:`HELD_BOUNDS` parameters within ``tol`` of their range from a bound."""
    return [k for k, x in values.items()
            if min(x - HELD_BOUNDS[k][0], HELD_BOUNDS[k][1] - x)
            < tol * (HELD_BOUNDS[k][1] - HELD_BOUNDS[k][0])]


def fig18_shape_ok(params: FishParams, duration: float = 6.0) -> bool:
    """Fig. 18's trends on the 5 x 6 grid: speed rises with frequency at every lag and peaks
    at an interior lag at every frequency."""
    rows = sweep.run_grid([1, 2, 3, 4, 5], LAGS, sweep.SweepConfig(duration=duration,
                                                                   params=params))
    z = np.array([r['speed_mps'] for r in rows]).reshape(5, len(LAGS))
    best = np.argmax(z, axis=1)
    return bool(np.all(np.diff(z, axis=0) > 0.0) and np.all((best > 0) & (best < len(LAGS) - 1)))


FigurePair = Tuple[crossval.Figure, crossval.Figure]  # (model, baseline) on one group


def pivot_model(params: FishParams, duration: float = 4.0, damping: Optional[float] = None
                ) -> crossval.FitPredict:
    """Stage (a) as a :data:`tuna_sim.crossval.FitPredict`: (turntable inertia, bearing
    damping; damping held at ``damping`` if given) refitted on the training cells of
    Table II, swing factors at the held-out cells."""
    def fit_predict(train: np.ndarray, test: np.ndarray
                    ) -> Tuple[np.ndarray, Tuple[float, ...]]:
        x, res, _ = fit_pivot(params, duration, train, damping)
        if np.array_equal(train, test):
            return res + table2_array()[train], tuple(x)
        return swing_cells(with_pivot(params, *x), cells_of(test), duration), tuple(x)
    return fit_predict


def prototype_model(params: FishParams, x0: Sequence[float] = PROTO_START,
                    coulomb: Optional[float] = None) -> crossval.FitPredict:
    """Stage (d) as a :data:`tuna_sim.crossval.FitPredict`: the joint (k0 scale, viscous,
    Coulomb; Coulomb held at ``coulomb`` if given) refitted from ``x0`` on the training cells
    of Table III, tank-trial speeds at the held-out cells."""
    def fit_predict(train: np.ndarray, test: np.ndarray
                    ) -> Tuple[np.ndarray, Tuple[float, ...]]:
        x, res, _ = fit_prototype(params, x0, train, coulomb)
        if np.array_equal(train, test):
            return res + table3_array()[train], tuple(x)
        return table3_prototype_cells(with_joint(params, *x), cells_of(test)), tuple(x)
    return fit_predict


def _show_fold(fold: crossval.Fold) -> None:
    print('    %-18s params %-30s held-out errors %s' % (
        fold.split.name, ' '.join('%.4g' % p for p in fold.params),
        ' '.join('%+.3f' % e for e in fold.errors)))


def crossvalidate(name: str, target: np.ndarray, model: crossval.FitPredict,
                  baseline: crossval.FitPredict, baseline_name: str,
                  splits: Sequence[crossval.Split]) -> Dict[str, FigurePair]:
    """Cross-validate ``model`` and ``baseline`` on ``target`` over ``splits``; prints each
    fold and returns {group: (model figure, baseline figure)}."""
    print('%s, model (refitted per split):' % name)
    t0 = time.perf_counter()
    fm = crossval.cross_validate(target, splits, model, _show_fold)
    print('  (%.0f s)\n%s, %s:' % (time.perf_counter() - t0, name, baseline_name))
    fb = crossval.cross_validate(target, splits, baseline, _show_fold)
    return {g: (fm[g], fb[g]) for g in fm}


def _show_figures(name: str, figs: Dict[str, FigurePair], baseline_name: str) -> None:
    print('%s: MAE (max |error|) on the held-out cells, model vs %s:' % (name, baseline_name))
    for g, (m, b) in figs.items():
        label = 'in-sample (fitted cells)' if g == crossval.IN_SAMPLE else g
        print('  %-24s %2d cells  model %.4f (%.3f)  %s %.4f (%.3f)  %s'
              % (label, m.cells, m.mae, m.max_error, baseline_name, b.mae, b.max_error,
                 'model better' if m.mae < b.mae else 'baseline better'))
    lo, hi = crossval.parameter_spread({g: m for g, (m, _) in figs.items()})
    print('  model parameters over the out-of-sample fits: %s'
          % ', '.join('%.4g .. %.4g' % (a, b) for a, b in zip(lo, hi)))


def run_crossval(params: FishParams, pivot_duration: float, free: bool = False) -> None:
    """``--crossval``: Table II (stage a) and Table III (stage d) refitted on each split of
    :func:`tuna_sim.crossval.table_splits`, beside the one-parameter rules; ``free``: also
    with the held parameters (damping, Coulomb) refitted."""
    splits = crossval.table_splits(sorted(TABLE3), LAGS)
    out = []
    for held in (True, False) if free else (True,):
        tag = ('damping held at %g N m s/rad' % DAMPING_HELD if held
               else 'inertia and damping fitted')
        print('== out-of-sample checks: Table II (pivot fit, %s, %.1f s runs) vs the constant '
              'swing factor ==' % (tag, pivot_duration))
        model = pivot_model(params, pivot_duration, DAMPING_HELD if held else None)
        out.append(('Table II (swing factor; %s)' % tag, 'constant', crossvalidate(
            'Table II', table2_array(), model, crossval.constant_rule(table2_array()),
            'constant', splits)))
    for held in (True, False) if free else (True,):
        tag = ('Coulomb held at %g N m' % COULOMB_HELD if held
               else 'k0, viscous and Coulomb fitted')
        print('\n== out-of-sample checks: Table III (joint fit, %s, tank trials) vs the '
              'scaling law v = s f ==' % tag)
        model = prototype_model(params, coulomb=COULOMB_HELD if held else None)
        out.append(('Table III (m/s; %s)' % tag, 'scaling law', crossvalidate(
            'Table III', table3_array(), model,
            crossval.scaling_law(table3_array(), sorted(TABLE3)), 'scaling law', splits)))
    print()
    for name, baseline_name, figs in out:
        _show_figures(name, figs, baseline_name)


# --coil: the turns factors the 'coil' model's Table III fit chooses from (x the design's 300).
COIL_GRID = tuple(round(2.0 + 0.1 * k, 2) for k in range(21))


def coil_cells(params: FishParams, turns: Sequence[float],
               cells: Sequence[Tuple[float, float]], duration: float = 10.0,
               drive: coil.ServoDrive = coil.PROTOTYPE_SERVO, **joint: float
               ) -> List[List[Dict[str, float]]]:
    """The sweep figures of the 'coil' joint at each turns factor (one list of rows per
    factor, the cells in order), on the servo ``drive`` (:func:`tuna_sim.coil.
    prototype_drive`; ``joint``: viscous / coulomb for :func:`tuna_sim.coil.coil_joint`);
    all runs in one pool."""
    cfgs = [coil.prototype_drive(sweep.SweepConfig(
        duration=duration, joints='em', params=coil.coil_params(params, n, **joint),
        controller_mode='open_loop'), drive) for n in turns]
    rows = run_tasks([(i, f, lag, c) for i, c in enumerate(cfgs) for f, lag in cells])
    return [rows[i * len(cells):(i + 1) * len(cells)] for i in range(len(turns))]


def run_tasks(tasks: Sequence[Tuple[int, float, float, sweep.SweepConfig]]
              ) -> List[Dict[str, float]]:
    """The sweep figures of (tag, frequency, lag, config) tasks in their order, over the
    machine's cores (the configurations may differ from task to task)."""
    import multiprocessing as mp
    sweep.warm_up(tasks[0][3])
    with sweep.pool_context().Pool(min(len(tasks), mp.cpu_count() or 1)) as pool:
        return [r for _, r in pool.map(sweep._cell_task, [(k, f, lag, c) for k, (_, f, lag, c)
                                                          in enumerate(tasks)])]


# A turns factor whose 1 Hz swing exceeds the commanded amplitude by more than this on any
# joint and lag is a limit cycle of the servo on the coil (its loop stiffness kp k0 / R ~ 1 / n
# grows as n falls; at n <= 2.6 joints 2-3 sit at the bus 19-69 % of a 1 Hz run and swing
# 25-40 % wide), not the prototype's stable swing: the fit leaves it out.
COIL_OVERSWING = 1.15


def coil_table(params: FishParams, turns: Sequence[float] = COIL_GRID,
               drive: coil.ServoDrive = coil.PROTOTYPE_SERVO, **joint: float
               ) -> Tuple[np.ndarray, np.ndarray]:
    """Table III (len(turns), 2, 6) of the 'coil' model at each turns factor, as tank trials,
    and each factor's largest 1 Hz swing over the commanded amplitude (any joint and lag);
    ``drive`` and ``joint`` as in :func:`coil_cells`."""
    rows = coil_cells(params, turns, cells_of(all_cells()), drive=drive, **joint)
    values = np.array([[r['tank_speed_mps'] for r in rs] for rs in rows]).reshape(
        len(turns), len(TABLE3), len(LAGS))
    amps = sweep.FIG17_AMPLITUDES
    over = np.array([max(r['amplitude%d_rad' % (j + 1)] / amps[j] for r in rs
                         if r['frequency_hz'] == 1.0 for j in range(3)) for rs in rows])
    return values, over


def run_coil(params: FishParams) -> Dict[str, FigurePair]:
    """``--coil``: the 'coil' model's Table III grid, its in-sample fit and its
    out-of-sample checks beside the scaling law; returns the figures."""
    d = coil.CoilDesign()
    print('== the coil model: design R %.3f ohm, L %.3f mH (tau_e %.2f ms), k0 %.4f N m/A, '
          'K_m %.4f N m/sqrt(W); friction held: viscous %g N m s/rad, Coulomb %g N m; '
          'servo kp %g V/rad, kd %g V s/rad at %g Hz, delay %g ms =='
          % (d.resistance, d.inductance * 1e3, d.time_constant * 1e3, d.torque_constant,
             d.motor_constant, coil.VISCOUS_HELD, coil.COULOMB_HELD, coil.PROTOTYPE_SERVO.kp,
             coil.PROTOTYPE_SERVO.kd, coil.PROTOTYPE_SERVO.rate_hz,
             coil.PROTOTYPE_SERVO.delay_s * 1e3))
    t0 = time.perf_counter()
    values, over = coil_table(params)
    ref = table3_array()
    print('Table III grid over the turns factor n (%d x 12 tank trials, %.0f s):'
          % (len(COIL_GRID), time.perf_counter() - t0))
    for n, z, o in zip(COIL_GRID, values, over):
        print('  n %.2f (R %.1f ohm, k0 %.3f N m/A): %s; 1 Hz swing / commanded %.2f%s' % (
            n, d.resistance * n * n, d.torque_constant * n, _scores(z - ref), o,
            '' if o <= COIL_OVERSWING else ' (limit cycle: left out)'))
    stable = over <= COIL_OVERSWING
    grid = [n for n, ok in zip(COIL_GRID, stable) if ok]
    print('stable grid: n %g .. %g' % (min(grid), max(grid)))
    g = int(np.argmin([np.sum((v - ref) ** 2) for v in values[stable]]))
    _show('fitted n = %.2f (in-sample)' % grid[g], values[stable][g], ref)
    figs = coil_crossval(values, over, COIL_GRID, _show_fold)
    _show_figures('Table III (m/s; coil model, n fitted)', figs, 'scaling law')
    return figs


def coil_crossval(values: np.ndarray, over: np.ndarray, turns: Sequence[float],
                  progress: Optional[Callable[[crossval.Fold], None]] = None
                  ) -> Dict[str, FigurePair]:
    """The 'coil' model's out-of-sample figures from its Table III grid (``values``, ``over``
    of :func:`coil_table` at ``turns``; limit cycles left out) beside the scaling law's, on
    every split of :func:`tuna_sim.crossval.table_splits`."""
    ref = table3_array()
    stable = np.asarray(over) <= COIL_OVERSWING
    grid = [n for n, ok in zip(turns, stable) if ok]
    splits = crossval.table_splits(sorted(TABLE3), LAGS)
    if progress:
        print('Table III, coil model (n refitted per split):')
    fm = crossval.cross_validate(ref, splits, crossval.grid_fit(values[stable], ref, grid),
                                 progress)
    if progress:
        print('Table III, scaling law:')
    fb = crossval.cross_validate(ref, splits, crossval.scaling_law(ref, sorted(TABLE3)),
                                 progress)
    return {k: (fm[k], fb[k]) for k in fm}


# --coil-sensitivity: the held values of the 'coil' model moved across their plausible range
# (friction) or the servo reading changed, each refitted on this part of the grid.
SENSITIVITY_TURNS = (2.8, 3.0, 3.2, 3.4, 3.6)
SENSITIVITY = (
    ('as held', {}, coil.PROTOTYPE_SERVO),
    ('viscous 0', {'viscous': 0.0}, coil.PROTOTYPE_SERVO),
    ('viscous 0.01 (bound)', {'viscous': 0.01}, coil.PROTOTYPE_SERVO),
    ('Coulomb 0', {'coulomb': 0.0}, coil.PROTOTYPE_SERVO),
    ('Coulomb 0.009 (bound)', {'coulomb': 0.009}, coil.PROTOTYPE_SERVO),
    ('servo kp 100, kd 1.0', {}, replace(coil.PROTOTYPE_SERVO, kp=100.0, kd=1.0)),
    ('servo kp 200, kd 2.0', {}, replace(coil.PROTOTYPE_SERVO, kp=200.0, kd=2.0)),
)


def run_coil_sensitivity(params: FishParams) -> None:
    """``--coil-sensitivity``: the 'coil' model's in-sample Table III fit over
    :data:`SENSITIVITY_TURNS` with each held value of :data:`SENSITIVITY` changed."""
    ref = table3_array()
    print('== coil model: sensitivity of the Table III fit to the held values (n over %s) =='
          % (SENSITIVITY_TURNS,))
    for name, joint, drive in SENSITIVITY:
        values, over = coil_table(params, SENSITIVITY_TURNS, drive, **joint)
        mae = [float(np.mean(np.abs(v - ref))) for v in values]
        ok = over <= COIL_OVERSWING
        sse = [float(np.sum((v - ref) ** 2)) if k else math.inf for v, k in zip(values, ok)]
        g = int(np.argmin(sse))
        print('  %-22s MAE by n: %s; best n %.1f (MAE %.4f); 1 Hz swing / commanded %.2f-%.2f'
              % (name, ' '.join('%.4f' % m for m in mae), SENSITIVITY_TURNS[g], mae[g],
                 float(np.min(over)), float(np.max(over))))


# --identify: the values each poorly determined parameter is held at (all 12 cells refitted
# for the others), and the starts of the three-parameter joint fit.
DAMPING_PROFILE = (0.0, 0.005, 0.01, 0.0215, 0.04, 0.07, 0.1)       # N m s/rad
COULOMB_PROFILE = (0.0, 0.0034, 0.01, 0.02, 0.04, 0.07, 0.1)        # N m
K0_PROFILE = (1.3, 1.45, 1.6, 1.6768, 1.75, 1.9)                    # x 0.15 N m/A
PROTO_STARTS = (PROTO_START, (1.46, 0.092, 0.05), (1.0, 0.03, 0.01), (1.2, 0.05, 0.08))


def _scores(z: np.ndarray) -> str:
    return 'MAE %.4f, RMS %.4f' % (float(np.mean(np.abs(z))), float(np.sqrt(np.mean(z * z))))


def run_identify(params: FishParams, pivot_duration: float) -> None:
    """``--identify``: how well the 12 cells of Table II / III determine each parameter of
    stages (a) and (d): the in-sample MAE with one parameter held at a range of values and
    the others refitted (a profile), and the three-parameter joint fit from several starts."""
    print('== identifiability: Table II, bearing damping held, turntable inertia refitted '
          '(%.1f s runs) ==' % pivot_duration)
    for c in DAMPING_PROFILE:
        x, r, n = fit_pivot(params, pivot_duration, damping=c)
        print('  damping %.4f N m s/rad: inertia %.5f kg m^2, %s (%d evaluations)'
              % (c, x[0], _scores(r), n))
    print('\n== identifiability: Table III, Coulomb held, (k0 scale, viscous) refitted ==')
    for c in COULOMB_PROFILE:
        x, r, n = fit_prototype(params, coulomb=c)
        print('  Coulomb %.4f N m: k0 x %.4f, viscous %.4f N m s/rad, %s (%d evaluations)'
              % (c, x[0], x[1], _scores(r), n))
    print('\n== identifiability: Table III, Coulomb held at %g N m and k0 held, viscous '
          'refitted ==' % COULOMB_HELD)
    for k in K0_PROFILE:
        x, r, n = fit_prototype(params, coulomb=COULOMB_HELD, k0_scale=k)
        print('  k0 x %.4f: viscous %.4f N m s/rad, %s (%d evaluations)'
              % (k, x[1], _scores(r), n))
    print('\n== identifiability: Table III, all three joint parameters from several starts ==')
    for x0 in PROTO_STARTS:
        x, r, n = fit_prototype(params, x0)
        print('  from %s: k0 x %.4f, viscous %.4f, Coulomb %.4f, %s (%d evaluations)'
              % (x0, x[0], x[1], x[2], _scores(r), n))


# --uncertainty: the Jacobian of each stage at the stored values (central differences with
# these absolute steps, units of the parameter), the covariance s^2 (J^T J)^-1
# (tuna_sim.uncertainty) and, with --write, the table tuna_sim/param_covariance.py.
UNCERTAINTY_STEPS = {'pivot.inertia': 5e-4, 'pivot.damping': 2e-3, 'fluid.cd_axial': 0.02,
                     'fin.k_lift': 0.05, 'joint.k0': 0.0075, 'joint.viscous': 0.0037,
                     'joint.coulomb': 0.002}
# (stage, every parameter of its fit, the subsets of them left free (the last: what is
# stored), the known sigma of its residuals or None). Held: the bearing damping (1 sd 0.042
# N m s/rad on 0.0215 with both free), k_lift (on its bound pi), the Coulomb term (1 sd 0.20 N m
# on 0.0034 with all three free) and k0 (1 sd 0.37 N m/A on 0.25 with the Coulomb term held;
# its profile is flat from x 1.45 to x 2.0 of 0.15 N m/A: --identify).
UNCERTAINTY_STAGES = (
    ('pivot', ('pivot.inertia', 'pivot.damping'), (('pivot.inertia',),), None),
    ('fluid', ('fluid.cd_axial', 'fin.k_lift'), (('fluid.cd_axial',),), 1.0),
    ('joint', ('joint.k0', 'joint.viscous', 'joint.coulomb'),
     (('joint.k0', 'joint.viscous'), ('joint.viscous',)), None))
COVARIANCE_PATH = os.path.join(os.path.dirname(__file__), '..', 'src', 'tuna_sim', 'tuna_sim',
                               'param_covariance.py')


def stage_residuals(params: FishParams, stage: str, pivot_duration: float
                    ) -> Callable[[Dict[str, float]], np.ndarray]:
    """The residual vector of stage 'pivot' (Table II, 12 swing factors), 'fluid' (Fig. 17,
    speed / 0.005 m/s and rise / 0.25 s) or 'joint' (Table III, 12 tank speeds m/s) as a
    function of named parameter values ('group.field') set on ``params``."""
    from tuna_sim.uncertainty import with_values
    cells = cells_of(all_cells())
    if stage == 'pivot':
        return lambda v: swing_cells(with_values(params, v), cells, pivot_duration) - \
            table2_array().ravel()
    if stage == 'fluid':
        def fluid(v: Dict[str, float]) -> np.ndarray:
            speed, rise = fig17(with_values(params, v))
            return np.array([(speed - FIG17_SPEED) / SPEED_SCALE,
                             ((rise if math.isfinite(rise) else 10.0) - FIG17_RISE)
                             / RISE_SCALE])
        return fluid
    return lambda v: table3_prototype_cells(with_values(params, v), cells) - \
        table3_array().ravel()


def stage_covariance(params: FishParams, stage: str, names: Sequence[str],
                     pivot_duration: float, sigma: Optional[float] = None):
    """(FitCovariance, Jacobian, residuals) of ``stage`` in the parameters ``names`` at
    their values in ``params`` (tuna_sim.uncertainty.covariance; ``sigma`` as there)."""
    from tuna_sim import uncertainty as unc
    res = stage_residuals(params, stage, pivot_duration)
    x0 = [unc.get_value(params, k) for k in names]
    jac, r0 = unc.fd_jacobian(lambda x: res(dict(zip(names, x))), x0,
                              [UNCERTAINTY_STEPS[k] for k in names])
    return unc.covariance(jac, r0, sigma), jac, r0


def _show_covariance(title: str, names: Sequence[str], params: FishParams, fc) -> None:
    from tuna_sim.uncertainty import get_value
    x = [get_value(params, k) for k in names]
    lo, hi = fc.intervals(x)
    print('%s: dof %d, s %s, cond(J^T J, columns scaled) %.3g, least determined %s'
          % (title, fc.dof, 'known (1)' if fc.known_sigma else '%.4g' % math.sqrt(fc.s2),
             fc.condition, ' '.join('%+.3f %s' % (w, k) for w, k in zip(fc.weak, names))))
    corr = fc.cov / np.outer(fc.std(), fc.std())
    for i, k in enumerate(names):
        print('  %-15s %.5g +- %.3g (1 sd), 95 %% [%.5g, %.5g]; corr %s'
              % (k, x[i], fc.std()[i], lo[i], hi[i],
                 ' '.join('%+.3f' % c for c in corr[i])))


def run_uncertainty(params: FishParams, pivot_duration: float, write: bool) -> None:
    """``--uncertainty``: each stage's Jacobian covariance at the stored values, with every
    parameter free (identifiability: condition number, least determined combination) and
    with the held ones held (what is stored); ``write``: the stored table."""
    print('== uncertainty: Jacobian covariance at the stored values (pivot runs %.1f s) =='
          % pivot_duration)
    blocks = []
    for stage, free, subsets, sigma in UNCERTAINTY_STAGES:
        t0 = time.perf_counter()
        fc, jac, r0 = stage_covariance(params, stage, free, pivot_duration, sigma)
        print('%s: residuals at the stored values %s (%.0f s)' % (
            stage, _scores(r0) if sigma is None else np.array2string(r0, precision=3),
            time.perf_counter() - t0))
        _show_covariance('  all free', free, params, fc)
        from tuna_sim.uncertainty import covariance
        for held in subsets:
            fh = covariance(jac[:, [free.index(k) for k in held]], r0, sigma)
            _show_covariance('  %s held' % ', '.join(sorted(set(free) - set(held))),
                             held, params, fh)
        blocks.append((held, fh.cov))
    names = [k for h, _ in blocks for k in h]
    cov = np.zeros((len(names), len(names)))
    i = 0
    for h, c in blocks:
        cov[i:i + len(h), i:i + len(h)] = c
        i += len(h)
    if write:
        from tuna_sim.uncertainty import get_value
        with open(COVARIANCE_PATH, 'w') as fh_out:
            fh_out.write(_covariance_source(names, [get_value(params, k) for k in names], cov,
                                            pivot_duration))
        print('written: %s' % os.path.normpath(COVARIANCE_PATH))


def run_bootstrap(params: FishParams, pivot_duration: float, n: int, seed: int) -> None:
    """``--bootstrap N``: the stored parametrisation of stages (a) and (d) (turntable inertia;
    joint viscous friction with k0 and the Coulomb term held) refitted on N resamples of the
    12 cells with replacement (tuna_sim.uncertainty.bootstrap_indices), from the stored
    values; the spread of the refits beside the Jacobian's standard deviation."""
    from tuna_sim import uncertainty as unc
    idx = unc.bootstrap_indices(12, n, seed)
    for stage, name, bounds, step in (('pivot', 'pivot.inertia', PIVOT_BOUNDS, 5e-4),
                                      ('joint', 'joint.viscous', PROTO_BOUNDS, 0.0037)):
        lo, hi = bounds[0][1 if stage == 'joint' else 0], bounds[1][1 if stage == 'joint' else 0]
        res = stage_residuals(params, stage, pivot_duration)
        x0 = unc.get_value(params, name)
        t0 = time.perf_counter()
        fits = []
        for k, sel in enumerate(idx):
            sol = least_squares(lambda x: res({name: x[0]})[sel], [x0], bounds=([lo], [hi]),
                                x_scale=[abs(x0)], diff_step=[step / abs(x0)], xtol=1e-3,
                                ftol=1e-4, max_nfev=20)
            fits.append(float(sol.x[0]))
            print('  %s resample %d (%d distinct cells): %.5g (%d evaluations)'
                  % (name, k, np.unique(sel).size, fits[-1], sol.nfev), flush=True)
        print('%s bootstrap over cells (%d resamples, seed %d, %.0f s): mean %.5g, sd %.3g, '
              'range %.5g .. %.5g' % (name, n, seed, time.perf_counter() - t0,
                                      float(np.mean(fits)), float(np.std(fits, ddof=1)),
                                      min(fits), max(fits)), flush=True)


def _covariance_source(names: Sequence[str], at: Sequence[float], cov: np.ndarray,
                       pivot_duration: float) -> str:
    rows = ',\n'.join('    (%s)' % ', '.join('%.6e' % v for v in row) for row in cov)
    return (
        '"""The covariance of the calibrated parameters (issue 16 item 5): written by\n'
        '``scripts/calibrate_sim.py --uncertainty --write`` (pivot runs of %g s); do not edit.\n'
        '\n'
        'Each stage\'s block is s^2 (J^T J)^-1 of its Jacobian at the stored values of\n'
        'tuna_sim/params.py (AT; tuna_sim.uncertainty), the held parameters held: Table II\n'
        '(pivot.inertia; damping held), Fig. 17 (fluid.cd_axial; residuals divided by their\n'
        'tolerances 0.005 m/s and 0.25 s, k_lift on its bound pi held), Table III\n'
        '(joint.viscous N m s/rad; k0 and coulomb held: not determined). The stages are\n'
        'fitted apart: no covariance between blocks. Units: the parameters\' own, squared.\n'
        '"""\n\n'
        'NAMES = (%s)\n'
        'AT = (%s)\n'
        'COVARIANCE = (\n%s,\n)\n'
        % (pivot_duration, ', '.join(repr(k) for k in names),
           ', '.join(repr(float(v)) for v in at), rows))


def _show(name: str, z: np.ndarray, ref: np.ndarray) -> None:
    print('%s (rows 1, 3 Hz; columns %s pi):' % (name, ', '.join('%g' % a for a in LAGS)))
    for row in z:
        print('  ' + ' '.join('%.3f' % v for v in row))
    print('  MAE vs paper %.4f, max |error| %.4f' % (float(np.mean(np.abs(z - ref))),
                                                     float(np.max(np.abs(z - ref)))))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--quick', action='store_true', help='shorter air-pivot runs (3 s)')
    ap.add_argument('--pivot-duration', type=float, default=4.0)
    ap.add_argument('--table3', action='store_true', help='also report Table III (EM joints)')
    ap.add_argument('--table3-fit', action='store_true',
                    help='also fit the joint friction and coil constant to Table III with the '
                    "prototype's drive (stage d)")
    ap.add_argument('--crossval', action='store_true',
                    help='only the out-of-sample checks: Table II and III refitted on each '
                    'split (1 Hz -> 3 Hz, 3 Hz -> 1 Hz, leave one lag out) beside the '
                    'one-parameter rules, from the stored defaults')
    ap.add_argument('--crossval-free', action='store_true',
                    help='with --crossval: also refit the held parameters on each split')
    ap.add_argument('--identify', action='store_true',
                    help='only the identifiability checks: profiles of the bearing damping '
                    '(Table II) and the Coulomb term (Table III), and the joint fit from '
                    'several starts')
    ap.add_argument('--coil', action='store_true',
                    help="only the 'coil' joint model: its Table III fit over the turns factor "
                    'and its out-of-sample checks beside the scaling law')
    ap.add_argument('--coil-sensitivity', action='store_true',
                    help="only the 'coil' model's fit with its held friction and servo "
                    'reading changed')
    ap.add_argument('--uncertainty', action='store_true',
                    help='only the parameter covariance of stages a, b, d from their Jacobians '
                    'at the stored values (and with every parameter free: identifiability)')
    ap.add_argument('--bootstrap', type=int, default=0, metavar='N',
                    help='with --uncertainty: also refit stages a and d on N resamples of the '
                    'cells (about 1-2 min per Table III resample)')
    ap.add_argument('--bootstrap-seed', type=int, default=0)
    ap.add_argument('--write', action='store_true',
                    help='with --uncertainty: write tuna_sim/param_covariance.py')
    ap.add_argument('--table3-held', action='store_true',
                    help='also fit the fluid to Table III with the gait held, at three Fig. 17 '
                    'targets (report only)')
    a = ap.parse_args()
    pdur = 3.0 if a.quick else a.pivot_duration
    t_start = time.perf_counter()
    defaults = FishParams()
    if a.coil or a.coil_sensitivity:
        if a.coil:
            run_coil(defaults)
        if a.coil_sensitivity:
            run_coil_sensitivity(defaults)
        print('\nruntime %.1f s' % (time.perf_counter() - t_start))
        return 0
    if a.uncertainty:
        run_uncertainty(defaults, pdur, a.write)
        if a.bootstrap:
            run_bootstrap(defaults, pdur, a.bootstrap, a.bootstrap_seed)
        print('\nruntime %.1f s' % (time.perf_counter() - t_start))
        return 0
    if a.crossval or a.identify:
        if a.identify:
            run_identify(defaults, pdur)
        if a.crossval:
            run_crossval(defaults, pdur, a.crossval_free)
        print('\nruntime %.1f s' % (time.perf_counter() - t_start))
        return 0
    base = uncalibrated(defaults)
    ref2 = table2_array()

    print('== (a) air-pivot rig vs Table II (ideal joints, %.1f s runs) ==' % pdur)
    _show('before, free pivot (I_t = 0, c = 0)', swing_table(base, pdur), ref2)
    _show('stored defaults (I_t = %g, c = %g)' % (defaults.pivot.inertia,
                                                  defaults.pivot.damping),
          swing_table(defaults, pdur), ref2)
    xp, rp, nfp = fit_pivot(base, pdur, damping=DAMPING_HELD)
    print('fitted: turntable inertia I_t = %.5f kg m^2 (bearing damping held at c = %.5f '
          'N m s/rad; %d evaluations)' % (xp[0], xp[1], nfp))
    print('residuals (model - paper): %s' % np.array2string(rp.reshape(2, 6), precision=3))
    fitted = with_pivot(base, xp[0], xp[1])
    _show('after', swing_table(fitted, pdur), ref2)

    print('\n== (b) fluid vs Fig. 17 (3 Hz, 0.3 pi, ideal joints, 10 s) ==')
    for label, p in (('before', base), ('stored defaults', defaults)):
        v0, r0 = fig17(p)
        vals = (label, p.fluid.cd_axial, p.fin.k_lift, p.fluid.k_axial, v0, r0)
        print('%s (cd_axial %.3f, k_lift %.3f, k_axial %.3f): speed 5-10 s %.4f m/s, '
              '90 %% rise %.2f s' % vals)
    # Fit with the axial added mass of the stored defaults (potential theory, not fitted).
    fitted = replace(fitted, fluid=replace(fitted.fluid, k_axial=defaults.fluid.k_axial))
    xf, rf, nff = fit_fluid(fitted, 10.0)
    fitted = with_fluid(fitted, xf[0], xf[1])
    v1, r1 = fig17(fitted)
    print('fitted (k_axial %.3f): cd_axial = %.4f, k_lift = %.4f (%d evaluations; bounds '
          'cd %s, k_lift %s)' % (fitted.fluid.k_axial, xf[0], xf[1], nff,
                                 (FLUID_BOUNDS[0][0], FLUID_BOUNDS[1][0]),
                                 (FLUID_BOUNDS[0][1], round(FLUID_BOUNDS[1][1], 4))))
    print('residuals: speed %+.4f m/s, rise %+.3f s' % (rf[0] * SPEED_SCALE, rf[1] * RISE_SCALE))
    print('after: speed 5-10 s %.4f m/s (target %.2f), 90 %% rise %.2f s (target ~%.1f)'
          % (v1, FIG17_SPEED, r1, FIG17_RISE))
    at_bound = [name for name, x, lo, hi in zip(('cd_axial', 'k_lift'), xf, FLUID_BOUNDS[0],
                                                FLUID_BOUNDS[1])
                if min(x - lo, hi - x) < 1e-3 * (hi - lo)]
    if at_bound:
        print('note: %s at its bound' % ', '.join(at_bound))

    if a.table3:
        print('\n== (c) Table III, EM joints + CPG + controllers at 13.5 V (report only) ==')
        ref3 = np.array([TABLE3[f] for f in sorted(TABLE3)])
        _show('Table III speed (m/s, second half of 10 s)',
              table3_graph(fitted, column='speed_mps'), ref3)
        _show("Table III as tank trials (the graph's closed loop, m/s)", table3_graph(fitted),
              ref3)
    if a.table3_fit:
        print("\n== (d) Table III with the prototype's drive (servo only) as tank trials, "
              'joint fit ==')
        ref3 = np.array([TABLE3[f] for f in sorted(TABLE3)])
        _show('before: the coil estimate (k0 %.3f, b %.4f, Coulomb %.4f)' % EARLIER_JOINT,
              table3_prototype(with_joint(fitted, 1.0, *EARLIER_JOINT[1:])), ref3)
        _show('stored joint (k0 %.4f, b %.4f, Coulomb %.4f)'
              % (defaults.joint.k0, defaults.joint.viscous, defaults.joint.coulomb),
              table3_prototype(fitted), ref3)
        xj, rj, nfj = fit_prototype(fitted, coulomb=COULOMB_HELD)
        print('fitted: k0 x %.4f (%.4f N m/A), viscous %.4f N m s/rad (Coulomb held at %.4f '
              'N m; %d evaluations; bounds %s .. %s)'
              % (xj[0], xj[0] * EARLIER_JOINT[0], xj[1], xj[2], nfj, PROTO_BOUNDS[0][:2],
                 PROTO_BOUNDS[1][:2]))
        _show('after (tank trials)', rj.reshape(ref3.shape) + ref3, ref3)
        _show('after (second half of 10 s)',
              table3_prototype(with_joint(fitted, *xj), column='speed_mps'), ref3)
    if a.table3_held:
        print('\n== (e) Table III with the gait held (ideal joints), fluid fit at Fig. 17 '
              'targets (report only) ==')
        ref3 = np.array([TABLE3[f] for f in sorted(TABLE3)])
        _show('stored fluid', table3_held(fitted), ref3)
        for label, target in HELD_TARGETS.items():
            xh, nfh, _ = fit_held(fitted, target)
            p = with_held_fluid(fitted, xh)
            v, rise = fig17(p)
            on = _on_bound(xh)
            print('Fig. 17 held near %s, %.2f m/s and %.1f s (%d evaluations):'
                  % (label, target[0], target[1], nfh))
            print('  ' + ', '.join('%s %.4g' % kv for kv in xh.items()))
            print('  on a bound: %s' % (', '.join(on) or 'none'))
            print('  Fig. 17: speed %.4f m/s, rise %.2f s; Fig. 18 shape %s'
                  % (v, rise, 'holds' if fig18_shape_ok(p) else 'fails'))
            _show('  Table III', table3_held(p), ref3)
    print('\nruntime %.1f s' % (time.perf_counter() - t_start))
    return 0


if __name__ == '__main__':
    sys.exit(main())
