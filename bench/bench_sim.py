"""Simulator benchmarks: wall time, real-time factor, step-size convergence, joint-count
scaling, grid time, the numpy-vs-kernel ratio, the batched kernel (tuna_sim.batch: cost per
cell against cells per call and against joint count), the 30-cell grid side by side with
MuJoCo's batched rollout of an equivalent fish, and the simulator node's real-time factor in
the running graph (a `tuna run`; needs the built workspace, skip with --no-graph), all
measured in this one run.

    scripts/with-env python bench/bench_sim.py [--quick] [--no-graph] [--rounds R]
                                               [--mujoco-python PY] [--only SECTION ...]

MuJoCo is optional and never a dependency of the project: the grid is compared with it only
when a Python with the ``mujoco`` wheel is found, --mujoco-python or $TUNA_BENCH_MUJOCO_PYTHON
or else the git-ignored bench-only venv ``.venv-bench`` at the repository's root
(``python3 -m venv .venv-bench && .venv-bench/bin/pip install mujoco numpy``). It runs the
anchor ``shared/anchors/mujoco_swimmer.py`` beside the repository ($TUNA_BENCH_MUJOCO_ANCHOR
overrides) as it is (implicitfast, 1 ms, 2 threads), alternating with our grid ``--rounds``
times, and prints each round's ratio and their spread.

Every figure is printed with what it was measured on; nothing is asserted. The machine may be
shared: run it twice and compare before trusting a ratio.
"""

import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import yaml

sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', 'src', 'tuna_sim'))

from tuna_common import constants  # noqa: E402
from tuna_sim.joints import travelling_wave  # noqa: E402
from tuna_sim.params import FishParams  # noqa: E402
from tuna_sim.simulator import FishSimulator  # noqa: E402
from tuna_sim import batch, compiled_loop, sweep  # noqa: E402

FIG17 = (constants.FIG17_FREQUENCY_HZ, constants.FIG17_PHASE_LAG_PI * math.pi,
         constants.FIG17_AMPLITUDES_RAD)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRID_F = [1.0, 2.0, 3.0, 4.0, 5.0]
GRID_LAG = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
GRID = [(f, lag) for f in GRID_F for lag in GRID_LAG]
SECTIONS = ('kernel', 'grid', 'batch', 'mujoco', 'graph')


def em_run(duration: float, dt: float, n: int = 3, kernel=None) -> tuple:
    """EM joints, PD voltage servo on the Fig. 17 wave, inputs changing every 10 ms.
    Returns (wall s, mean CoM speed over the second half m/s)."""
    p = FishParams().with_n_joints(n)
    sim = FishSimulator(p, joints='em', dt=dt, kernel=kernel)
    f, lag, amps = FIG17
    a = np.interp(np.linspace(0, 1, n), np.linspace(0, 1, 3), amps)
    gait = travelling_wave(f, a, lag * 3 / n, ramp=0.5)
    steps = int(round(duration / 0.01))
    x_half = None
    t0 = time.perf_counter()
    for k in range(steps):
        ref, refd, _ = gait(sim.t)
        v = 20.0 * (ref - sim.joint_angles()) + 0.2 * (refd - sim.joint_velocities()) \
            + 0.3 * refd
        sim.step(0.01, voltages=v)
        if k == steps // 2 - 1:
            x_half = sim.observe()[0]
    wall = time.perf_counter() - t0
    return wall, (sim.observe()[0] - x_half) / (0.5 * duration)


def ideal_speed(dt: float, duration: float = 10.0) -> float:
    cfg = sweep.SweepConfig(duration=duration, dt=dt)
    return sweep.run_cell(3.0, 0.3, cfg)['speed_mps']


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('--quick', action='store_true', help='shorter runs')
    ap.add_argument('--no-graph', action='store_true', help='skip the run of the graph')
    ap.add_argument('--rounds', type=int, default=3,
                    help='rounds of the grid side by side with MuJoCo (default 3)')
    ap.add_argument('--mujoco-python', default=None,
                    help='a Python with the mujoco wheel (default: $TUNA_BENCH_MUJOCO_PYTHON, '
                         'else .venv-bench/bin/python)')
    ap.add_argument('--only', nargs='+', choices=SECTIONS, default=None,
                    help='run only these sections')
    a = ap.parse_args()
    if a.rounds < 1:
        ap.error('--rounds must be >= 1, got %d' % a.rounds)
    dur = 2.0 if a.quick else 10.0
    only = set(a.only or SECTIONS)
    if a.no_graph:
        only.discard('graph')
    print('load average at start: %.2f %.2f %.2f (%d cores)'
          % (os.getloadavg() + (os.cpu_count(),)))
    if 'kernel' in only or 'grid' in only:
        kernel_and_grid(dur, only)
    if 'batch' in only:
        batch_scaling(dur)
    if 'mujoco' in only:
        versus_mujoco(a.rounds, a.mujoco_python)
    if 'graph' in only:
        graph_run(dur)
    print('load average at end: %.2f %.2f %.2f' % os.getloadavg())
    return 0


def kernel_and_grid(dur: float, only: set) -> None:
    """The single-fish kernel's figures and today's per-cell grid (worker processes)."""
    em_run(0.1, 0.001)                               # load the kernels
    if 'kernel' in only:
        kernel_figures(dur)
    if 'grid' in only:
        grid_per_cell(dur)


def kernel_figures(dur: float) -> None:
    """Real-time factor, step-size convergence, joint count, numpy vs kernel."""
    print('\n== EM joints, PD on the Fig. 17 wave, inputs every 10 ms, %g s simulated ==' % dur)
    walls = {}
    for dt in (0.0005, 0.001, 0.002):
        wall, v = em_run(dur, dt)
        walls[dt] = wall
        print('dt %.4f s: wall %.4f s, real-time factor %.0f, mean speed 2nd half %.4f m/s'
              % (dt, wall, dur / wall, v))
    print('\n== step-size convergence (speed at dt vs dt/2) ==')
    for dt in (0.001, 0.002, 0.005):
        s1, s2 = ideal_speed(dt, dur), ideal_speed(dt / 2, dur)
        print('ideal Fig.17, dt %.4f: %.7f vs %.7f m/s -> %.2e %%'
              % (dt, s1, s2, 100 * abs(s1 - s2) / abs(s2)))
        e1 = em_run(dur, dt)[1]
        e2 = em_run(dur, dt / 2)[1]
        print('EM + PD Fig.17, dt %.4f: %.7f vs %.7f m/s -> %.2e %%'
              % (dt, e1, e2, 100 * abs(e1 - e2) / abs(e2)))
    print('\n== joint-count scaling (EM, dt 1 ms, %g s) ==' % dur)
    base = None
    for n in (3, 6, 12):
        em_run(0.05, 0.001, n)
        wall = em_run(dur, 0.001, n)[0]
        base = base or wall
        print('n = %2d: wall %.4f s, RTF %.0f, cost x%.2f of n = 3'
              % (n, wall, dur / wall, wall / base))
    print('\n== numpy vs kernel (EM, dt 1 ms, 1 s) ==')
    wn = em_run(1.0, 0.001, kernel=False)[0]
    wk = em_run(1.0, 0.001, kernel=True)[0]
    print('numpy %.3f s (RTF %.1f), kernel %.4f s (RTF %.0f): ratio %.0fx'
          % (wn, 1.0 / wn, wk, 1.0 / wk, wn / wk))


def grid_per_cell(dur: float) -> None:
    print('\n== 30-cell grid (1-5 Hz x 0-0.5 pi), %g s runs, 2 workers, dt %g s ==' % (
        dur, sweep.SweepConfig().dt))
    for joints, mode in (('ideal', 'open_loop'), ('em', 'open_loop'), ('em', 'closed_loop')):
        cfg = sweep.SweepConfig(duration=dur, joints=joints, controller_mode=mode)
        t0 = time.perf_counter()
        sweep.run_grid(GRID_F, GRID_LAG, cfg, workers=2)
        print('%s joints%s: %.2f s wall' % (
            joints, '' if joints == 'ideal' else ', CPG + 3 controllers (%s%s)' % (
                mode, ', gait corrector' if mode == 'closed_loop' else ''),
            time.perf_counter() - t0))


def _grid_cfg(joints: str, duration: float = 10.0, n: int = 3) -> sweep.SweepConfig:
    """The grid's cell: EM joints in the graph's closed loop, or ideal joints; n joints
    (amplitudes interpolated along the body from the Fig. 17 gait)."""
    amps = constants.FIG17_AMPLITUDES_RAD
    if n != 3:
        amps = tuple(float(x) for x in np.interp(np.linspace(0, 1, n), np.linspace(0, 1, 3),
                                                 amps)) if n > 1 else amps[:1]
    return sweep.SweepConfig(duration=duration, joints=joints, amplitudes=amps,
                             controller_mode='closed_loop' if joints == 'em' else 'open_loop',
                             params=FishParams().with_n_joints(n))


def _chunk(args):
    cells, cfg, parallel, compiled = args
    return batch.run_cells_batch(cells, cfg, parallel, compiled)


def grid_batched(cfg: sweep.SweepConfig, how: str) -> float:
    """Wall time (s) of the 30-cell grid: 'pool' today's per-cell sweep on 2 workers;
    'python' all 30 cells per kernel call with the Python cores per cell (serial kernel);
    'compiled' the whole loop compiled, 30 cells in one call (serial); '-par' the same over
    numba's threads; '-2w' two forked workers of 15 cells each."""
    t0 = time.perf_counter()
    compiled = how.startswith('compiled')
    if how == 'pool':
        sweep.run_grid(GRID_F, GRID_LAG, cfg, workers=2)
    elif how.endswith('-2w'):
        with sweep.pool_context().Pool(2) as pool:
            pool.map(_chunk, [(GRID[0::2], cfg, False, compiled),
                              (GRID[1::2], cfg, False, compiled)])
    else:
        batch.run_cells_batch(GRID, cfg, how.endswith('-par'), compiled)
    return time.perf_counter() - t0


def _warm_batch(cfg: sweep.SweepConfig) -> None:
    short = sweep.SweepConfig(**{**cfg.__dict__, 'duration': 0.05})
    for compiled in (False, True):
        batch.run_cells_batch(GRID[:2], short, compiled=compiled)
        batch.run_cells_batch(GRID[:2], short, parallel=True, compiled=compiled)
    sweep.warm_up(cfg)


def _per_cell(cells: int, cfg: sweep.SweepConfig, compiled: bool, repeats: int = 3) -> float:
    """Median over ``repeats`` of this process's CPU time per cell (s) of one call of
    ``cells`` cells (serial kernel: CPU time, unlike wall time, does not grow with the other
    jobs on a shared machine)."""
    cpu = []
    for _ in range(repeats):
        c0 = time.process_time()
        batch.run_cells_batch(GRID[:cells], cfg, compiled=compiled)
        cpu.append((time.process_time() - c0) / cells)
    return statistics.median(cpu)


def batch_scaling(dur: float) -> None:
    """Cost per cell against cells per call and against joint count (tuna_sim.batch)."""
    print('\n== batched kernel: cost per cell against cells per call (%g s runs, dt %g s, '
          'serial kernel, one process, CPU time, median of 3) ==' % (dur, sweep.SweepConfig().dt))
    print('ideal: the whole run compiled (prescription tabulated); em-python: the closed '
          'loop\'s Python cores per cell, the physics batched; em-compiled: the closed loop '
          'compiled (tuna_sim.compiled_loop)')
    kinds = (('ideal', 'ideal', True), ('em-python', 'em', False), ('em-compiled', 'em', True))
    for name, joints, compiled in kinds:
        cfg = _grid_cfg(joints, dur)
        _warm_batch(cfg)
        base = None
        parts = []
        for cells in (1, 2, 5, 10, 30):
            per = _per_cell(cells, cfg, compiled, 1 if name == 'em-python' else 3)
            base = base or per
            parts.append('%d: %.1f ms (x%.2f)' % (cells, 1e3 * per, per / base))
        print('%-11s per cell at cells per call %s' % (name, ', '.join(parts)))
    physics_share(dur)
    print('\n== batched kernel: cost per cell against joint count (10 cells per call, %g s, '
          'serial kernel, CPU time, median of 3; n != 3: no corrector prior, amplitudes '
          'interpolated) =='
          % dur)
    for name, joints, compiled in (kinds[0], kinds[2]):
        base = None
        parts = []
        for n in range(1, 7):
            cfg = _grid_cfg(joints, dur, n)
            if joints == 'em':
                try:   # the compiled loop refuses a cell that diverges (NaN readings)
                    compiled_loop.simulate_batch(GRID[:10], cfg)
                except ValueError as e:
                    parts.append('%d: not compiled (%s)' % (n, str(e).split(': ', 1)[-1]))
                    continue
            _warm_batch(cfg)
            per = _per_cell(10, cfg, compiled)
            base = base or per
            parts.append('%d: %.1f ms (x%.2f)' % (n, 1e3 * per, per / base))
        print('%-11s per cell at joints %s' % (name, ', '.join(parts)))


def physics_share(dur: float) -> None:
    """CPU of the EM closed-loop grid in one batched call with the Python cores (this
    process, serial kernel) and the part spent in the batched physics kernel (timed around
    each of its calls); and the CPU of the same grid compiled."""
    cfg = _grid_cfg('em', dur)
    _warm_batch(cfg)
    kernel = batch.fastmodel.command_batch
    spent = [0.0]

    def timed(*args):
        c0 = time.process_time()
        out = kernel(*args)
        spent[0] += time.process_time() - c0
        return out

    batch.fastmodel.command_batch = timed
    try:
        c0 = time.process_time()
        batch.run_cells_batch(GRID, cfg, compiled=False)
        total = time.process_time() - c0
    finally:
        batch.fastmodel.command_batch = kernel
    print('EM closed loop, 30 cells in one call, %g s runs: %.2f s CPU, of which the physics '
          'kernel %.2f s (%.0f %%); the rest is the Python control stacks (CPG pipeline, gait '
          'corrector, 3 controllers, Hall model) and the figures'
          % (dur, total, spent[0], 100.0 * spent[0] / total))
    c0 = time.process_time()
    batch.run_cells_batch(GRID, cfg)
    comp = time.process_time() - c0
    print('the same grid compiled (tuna_sim.compiled_loop, serial): %.2f s CPU (x%.2f of the '
          'Python cores\' run)' % (comp, comp / total))


def _mujoco_python(arg) -> str:
    for py in (arg, os.environ.get('TUNA_BENCH_MUJOCO_PYTHON'),
               os.path.join(ROOT, '.venv-bench', 'bin', 'python')):
        if py and os.path.isfile(py) and subprocess.run(
                [py, '-c', 'import mujoco'], capture_output=True).returncode == 0:
            return py
    return ''


def _mujoco_rollout(py: str, anchor: str) -> tuple:
    """One run of the anchor: (median of its 3 rollouts s, [the 3]) at nthread=2."""
    p = subprocess.run([py, anchor, '--integrator', 'implicitfast', '--repeats', '1',
                        '--nthread', '2'], capture_output=True, text=True)
    m = re.search(r'rollout nthread=2: median of 3 ([0-9.]+) s \[([0-9., ]+)\]', p.stdout)
    if p.returncode != 0 or not m:
        raise RuntimeError('the MuJoCo anchor failed (exit %d): %s'
                           % (p.returncode, (p.stderr or p.stdout).strip()[-300:]))
    return float(m.group(1)), [float(x) for x in m.group(2).split(',')]


# Times the anchor's own rollout (its model, wave and grid, imported and run, not copied)
# by CPU time as well as wall time: CPU time does not grow with the other jobs on the machine.
_MJ_CPU = """
import sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
import mujoco
import mujoco_swimmer as a
from mujoco import rollout
m = a.build_model('implicitfast', 50.0, 0.05)
d = mujoco.MjData(m)
grid = [(f, p * np.pi) for f in (1.0, 2.0, 3.0, 4.0, 5.0) for p in (0, .1, .2, .3, .4, .5)]
tt = np.arange(a.NSTEP) * a.DT
ctrl = np.stack([a.wave(tt, f, p) for f, p in grid])
spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
x0 = np.zeros(mujoco.mj_stateSize(m, spec))
mujoco.mj_getState(m, d, x0, spec)
datas = [mujoco.MjData(m) for _ in range(2)]
with rollout.Rollout(nthread=2) as ro:
    for _ in range(3):
        c0, t0 = time.process_time(), time.perf_counter()
        ro.rollout(m, datas, x0, ctrl)
        print('cpu %.6f wall %.6f' % (time.process_time() - c0, time.perf_counter() - t0))
"""


def _mujoco_cpu(py: str, anchor: str) -> float:
    """Median CPU time (s, both threads) of 3 rollouts of the anchor's 30 fish."""
    p = subprocess.run([py, '-c', _MJ_CPU, os.path.dirname(os.path.abspath(anchor))],
                       capture_output=True, text=True)
    cpu = [float(x) for x in re.findall(r'cpu ([0-9.]+)', p.stdout)]
    if p.returncode != 0 or len(cpu) != 3:
        raise RuntimeError('the MuJoCo CPU timing failed: %s' % p.stderr.strip()[-300:])
    return statistics.median(cpu)


def _spread(xs) -> str:
    return 'median %.2f, min %.2f, max %.2f' % (statistics.median(xs), min(xs), max(xs))


def versus_mujoco(rounds: int, arg) -> None:
    """The 30-cell grid of 10 s runs side by side with MuJoCo's rollout, alternating."""
    print('\n== 30-cell grid of 10 s runs vs MuJoCo rollout (30 fish x 10 s, implicitfast, '
          '1 ms, 2 threads), %d rounds alternating ==' % rounds)
    py = _mujoco_python(arg)
    anchor = os.environ.get('TUNA_BENCH_MUJOCO_ANCHOR',
                            os.path.join(ROOT, '..', 'shared', 'anchors', 'mujoco_swimmer.py'))
    if not py or not os.path.isfile(anchor):
        print('skipped: %s' % ('no Python with the mujoco wheel (see the docstring)' if not py
                               else 'no anchor at %s' % anchor))
        return
    ver = subprocess.run([py, '-c', 'import mujoco; print(mujoco.__version__)'],
                         capture_output=True, text=True).stdout.strip()
    print('MuJoCo %s from %s; anchor %s' % (ver, py, os.path.normpath(anchor)))
    ours = [('em', 'pool'), ('em', 'python'), ('em', 'compiled'), ('em', 'compiled-par'),
            ('em', 'compiled-2w'), ('ideal', 'pool'), ('ideal', 'compiled-par')]
    cfgs = {j: _grid_cfg(j) for j in ('em', 'ideal')}
    for cfg in cfgs.values():
        _warm_batch(cfg)
    times = {k: [] for k in ours}
    mj = []
    mj_cpu = []
    our_cpu = []
    for r in range(rounds):
        line = []
        for key in ours:
            times[key].append(grid_batched(cfgs[key[0]], key[1]))
        c0 = time.process_time()
        grid_batched(cfgs['em'], 'compiled')
        our_cpu.append(time.process_time() - c0)
        mj_cpu.append(_mujoco_cpu(py, anchor))
        mj.append(_mujoco_rollout(py, anchor)[0])
        for key in ours:
            line.append('%s %s %.2f s (%.2f)' % (key[0], key[1], times[key][-1],
                                                 times[key][-1] / mj[-1]))
        print('round %d (load %.1f): MuJoCo %.2f s; ours (ratio to MuJoCo): %s'
              % (r + 1, os.getloadavg()[0], mj[-1], '; '.join(line)))
    print('MuJoCo rollout: %s s' % _spread(mj))
    print('CPU time (does not grow with the machine\'s other jobs): MuJoCo rollout (2 threads) '
          '%s s; the EM closed-loop grid compiled (serial) %s s; ratio %s'
          % (_spread(mj_cpu), _spread(our_cpu),
             _spread([a / b for a, b in zip(our_cpu, mj_cpu)])))
    for key in ours:
        what = ('EM joints, the graph\'s closed loop (CPG, gait corrector, 3 controllers)'
                if key[0] == 'em' else 'ideal joints (prescribed wave)')
        print('%s, %s: ratio to MuJoCo %s (wall %s s)' % (
            what, key[1], _spread([a / b for a, b in zip(times[key], mj)]),
            _spread(times[key])))
    print('goal: the EM closed-loop grid at most 0.5x MuJoCo\'s time (pool: today\'s sweep, '
          'per cell on 2 workers; python: cells batched, Python cores; compiled: the loop '
          'compiled, -par on numba\'s threads, -2w on 2 forked workers)')


def graph_run(duration: float) -> None:
    """`tuna run` (lockstep, EM joints, the default closed loop) and the simulator node's
    speed from the run summary (its final diagnostics in the recording)."""
    root = ROOT
    print('\n== the simulator node in the running graph (tuna run, lockstep, %g s) ==' % duration)
    env = {k: v for k, v in os.environ.items() if k != 'TUNA_DEV'}
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run([os.path.join(root, 'tuna'), 'run', '--duration', str(duration),
                            '--name', 'bench', '--runs-dir', tmp, '--no-status',
                            '--domain-id', str(100 + os.getpid() % 50)],
                           env=env, capture_output=True, text=True)
        path = os.path.join(tmp, 'bench', 'summary.yaml')
        if p.returncode != 0 or not os.path.isfile(path):
            print('the run failed (exit %d): %s' % (p.returncode, p.stderr.strip()[-300:]))
            return
        with open(path, encoding='utf-8') as f:
            s = yaml.safe_load(f)
        with open(os.path.join(tmp, 'bench', 'config.yaml'), encoding='utf-8') as f:
            dt = yaml.safe_load(f)['sim']['dt']
    print('real-time factor in the graph %.2f (simulated over wall time since the start); '
          'physics alone %.0f (simulated over the time spent integrating, dt %g s); whole '
          'command incl. start-up %.1f s' % (s.get('sim_real_time_factor', math.nan),
                                             s.get('sim_physics_real_time_factor', math.nan),
                                             dt, s.get('wall_time_s', math.nan)))


if __name__ == '__main__':
    sys.exit(main())
