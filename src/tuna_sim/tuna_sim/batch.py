"""Many sweep cells per kernel call: the cells of a chunk advance in lockstep, and each control
period integrates all of them in one call of :mod:`fastmodel`'s batched kernels.

State arrays are shaped (cells, size) (the simulator's reduced state per row). The batched
kernels call the same per-fish compiled functions as the single-cell path
(:func:`fastmodel.integrate`, :func:`fastmodel.integrate_command`, :func:`fastmodel.observe`),
so each cell's run, and its CSV row, is the same bit for bit as :func:`sweep.simulate`'s:

* ideal joints: the whole run of every cell in one call (the prescription of each cell
  tabulated at every RK4 stage time t0 + j h / 2 beforehand, as the single-cell loop does);
* EM joints in the sweep's closed loop: the whole run compiled, controllers, corrector and CPG
  included (:mod:`tuna_sim.compiled_loop`, tested bit for bit against the Python cores);
* other EM loops: per control period k (t_k = k / control_rate s), each cell's control stack
  (:class:`tuna_sim.stack.ControlStack`: the CPG pipeline, the gait corrector, the joint
  controllers: the graph's own Python cores, unchanged) answers its Hall readings with coil
  voltages; then one kernel call integrates all cells over [t_k, t_k+1] (the command latency
  as in :meth:`FishSimulator.step_command`) and observes them.

``parallel`` spreads the cells of a call over numba's threads (prange); the Python cores, where
they run, stay in this process's Python thread. Without numba (or with a simulator on its
numpy path) the cells run one by one through :func:`sweep.simulate`.
"""

import math
from typing import Dict, List, Sequence, Tuple

import numpy as np

from . import fastmodel
from .joints import travelling_wave
from .sweep import SweepConfig, _em_stack, cell_figures, cell_simulator, simulate

Cell = Tuple[float, float]


def simulate_batch(cells: Sequence[Cell], cfg: SweepConfig, parallel: bool = False,
                   compiled: bool = True) -> List[Dict[str, np.ndarray]]:
    """:func:`sweep.simulate` of every (frequency Hz, phase lag pi) cell, in their order, with
    all cells in each kernel call (see the module docstring). ``compiled``: the sweep's EM
    closed loop runs wholly compiled (:mod:`tuna_sim.compiled_loop`) where it covers cfg;
    False keeps the Python cores per cell."""
    cells = [(float(f), float(lag)) for f, lag in cells]
    if not cells:
        return []
    sims = [cell_simulator(cfg) for _ in cells]
    if not (fastmodel.AVAILABLE and sims[0].uses_kernel):
        return [simulate(f, lag, cfg) for f, lag in cells]
    if cfg.joints == 'ideal':
        return _ideal(cells, cfg, sims, parallel)
    if compiled and cfg.controller_mode == 'closed_loop':
        from . import compiled_loop
        if compiled_loop.supported(cfg):
            try:
                return compiled_loop.simulate_batch(cells, cfg, parallel)
            except ValueError:
                pass   # a loop the compiled one does not cover: the Python cores below
    return _em(cells, cfg, sims, parallel)


def run_cells_batch(cells: Sequence[Cell], cfg: SweepConfig, parallel: bool = False,
                    compiled: bool = True) -> List[Dict[str, float]]:
    """The CSV figures (:func:`sweep.cell_figures`) of the cells, as :func:`sweep.run_cell`
    gives them one by one."""
    runs = simulate_batch(cells, cfg, parallel, compiled)
    return [cell_figures(f, lag, run, cfg.env, cfg.tank_length)
            for (f, lag), run in zip(cells, runs)]


def _result(t, obs, theta, fin, energy, current, volts, sim) -> Dict[str, np.ndarray]:
    return {'t': t, 'obs': obs, 'theta': theta, 'fin': fin, 'energy': energy,
            'current': current, 'volts': volts, 'mass': np.array(sim.model.total_mass),
            'body_length': np.array(float(np.sum(sim.model.length)))}


def _steps(cfg: SweepConfig) -> Tuple[float, int]:
    return 1.0 / cfg.control_rate, int(round(cfg.duration * cfg.control_rate))


def _ideal(cells: List[Cell], cfg: SweepConfig, sims: list, parallel: bool) -> list:
    period, steps = _steps(cfg)
    sim0 = sims[0]
    n, dt = sim0.n, sim0.dt
    m = int(round(period / dt))
    total = steps * m
    tables = []
    for (f, lag), sim in zip(cells, sims):
        gait = travelling_wave(f, cfg.amplitudes, lag * math.pi, cfg.offsets, ramp=cfg.ramp)
        sim.step(0.0, prescribed=gait)
        tables.append(sim.prescription_table(
            (2 * sim._k + np.arange(2 * total + 1)) * (0.5 * dt)))
    presc = np.ascontiguousarray(np.stack(tables))
    em, jt = sim0._kernel_joint_tables()
    cn = len(cells)
    ys = np.stack([s._y for s in sims])
    energy = np.stack([s._energy for s in sims])
    obs = np.empty((cn, steps, 10))
    fin = np.zeros((cn, steps))
    kernel = fastmodel.ideal_batch_parallel if parallel else fastmodel.ideal_batch
    ys = kernel(ys, steps, m, dt, n, sim0._nb == 3, sim0._k_bt, sim0._k_sc, em, jt, presc,
                energy, obs, fin, sim0._nr, bool(sim0.passive_fin))
    t = (sim0._k + m * (1 + np.arange(steps))) * dt
    out = []
    for c, sim in enumerate(sims):
        sim._y = ys[c].copy()
        sim._k += total
        theta = presc[c, 2 * m::2 * m, 0][:steps].copy()
        out.append(_result(t.copy(), obs[c], theta, fin[c], np.zeros(steps), np.zeros((steps, n)),
                           np.zeros((steps, n)), sim))
    return out


def _em(cells: List[Cell], cfg: SweepConfig, sims: list, parallel: bool) -> list:
    period, steps = _steps(cfg)
    sim0 = sims[0]
    n = sim0.n
    nb, nr = sim0._nb, sim0._nr
    stacks = [_em_stack(cfg, f, lag * math.pi, n) for f, lag in cells]
    period_ns = int(round(1e9 / cfg.control_rate))
    cn = len(cells)
    ys = np.stack([s._y for s in sims])
    energy = np.stack([s._energy for s in sims])
    em1 = np.empty((cn, 20))
    em2 = np.empty((cn, 20))
    jt1 = np.empty((cn, 3, n))
    jt2 = np.empty((cn, 3, n))
    v1 = np.empty((cn, n))
    v2 = np.empty((cn, n))
    obs = np.empty((cn, steps, 10))
    theta = np.empty((cn, steps, n))
    fin = np.zeros((cn, steps))
    en = np.empty((cn, steps))
    current = np.empty((cn, steps, n))
    volts = np.empty((cn, steps, n))
    t = np.empty(steps)
    obs_k = np.empty((cn, 10))
    kernel = fastmodel.command_batch_parallel if parallel else fastmodel.command_batch
    water = nb == 3
    k_steps = sim0._k
    for k in range(steps):
        segs = None
        for c in range(cn):
            sim = sims[c]
            step = stacks[c].control(k * period_ns, sim.sensors.hall(sim.joint_angles()))
            seg = sim._command_segments(period, step.volts, step.drive_mode,
                                        cfg.command_delay)
            if segs is None:
                segs = seg[:2]
            elif seg[:2] != segs:
                raise ValueError('the cells of a batch must share their step counts')
            em1[c], jt1[c], v1[c], em2[c], jt2[c] = seg[2:]
            v2[c] = sim._volts
            volts[c, k] = step.volts
        n1, n2 = segs
        ys = kernel(ys, n1, n2, sim0.dt, n, water, sim0._k_bt, sim0._k_sc, em1, jt1, v1, em2,
                    jt2, v2, sim0._k_dummy, energy, obs_k)
        k_steps += n1 + n2
        for c in range(cn):
            sim = sims[c]
            sim._y = ys[c]
            sim._k = k_steps
        t[k] = sim0.t
        obs[:, k] = obs_k
        theta[:, k] = ys[:, nb:nb + n]
        if sim0.passive_fin:
            fin[:, k] = ys[:, nr - 1]
        en[:, k] = energy[:, 0]
        current[:, k] = ys[:, 2 * nr:2 * nr + n]
    out = []
    for c, sim in enumerate(sims):
        sim._energy[:] = energy[c]
        out.append(_result(t.copy(), obs[c], theta[c], fin[c], en[c], current[c], volts[c],
                           sim))
    return out
