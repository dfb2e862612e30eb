"""Simulator benchmarks: wall time, real-time factor, step-size convergence, joint-count
scaling, grid time, the numpy-vs-kernel ratio and the simulator node's real-time factor in
the running graph (a `tuna run`; needs the built workspace, skip with --no-graph), all
measured in this one run.

    scripts/with-env python bench/bench_sim.py [--quick] [--no-graph]

Every figure is printed with what it was measured on; nothing is asserted. The machine may be
shared: run it twice and compare before trusting a ratio.
"""

import argparse
import math
import os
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
from tuna_sim import sweep  # noqa: E402

FIG17 = (constants.FIG17_FREQUENCY_HZ, constants.FIG17_PHASE_LAG_PI * math.pi,
         constants.FIG17_AMPLITUDES_RAD)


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
    a = ap.parse_args()
    dur = 2.0 if a.quick else 10.0
    print('load average at start: %.2f %.2f %.2f (2 cores)' % os.getloadavg())
    em_run(0.1, 0.001)                               # load the kernels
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
    print('\n== 30-cell grid (1-5 Hz x 0-0.5 pi), %g s runs, 2 workers, dt %g s ==' % (
        dur, sweep.SweepConfig().dt))
    for joints, mode in (('ideal', 'open_loop'), ('em', 'open_loop'), ('em', 'closed_loop')):
        cfg = sweep.SweepConfig(duration=dur, joints=joints, controller_mode=mode)
        t0 = time.perf_counter()
        sweep.run_grid([1, 2, 3, 4, 5], [0, 0.1, 0.2, 0.3, 0.4, 0.5], cfg, workers=2)
        print('%s joints%s: %.2f s wall' % (
            joints, '' if joints == 'ideal' else ', CPG + 3 controllers (%s%s)' % (
                mode, ', gait corrector' if mode == 'closed_loop' else ''),
            time.perf_counter() - t0))
    if not a.no_graph:
        graph_run(dur)
    print('load average at end: %.2f %.2f %.2f' % os.getloadavg())
    return 0


def graph_run(duration: float) -> None:
    """`tuna run` (lockstep, EM joints, the default closed loop) and the simulator node's
    speed from the run summary (its final diagnostics in the recording)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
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
