"""The CPG's two ways to run its one implementation (tuna_cpg.cpg_kernel), measured in one run.

Prints, for the Fig. 17 gait (3 Hz, 0.3 pi, 0.26/0.26/0.12 rad) stepped at 100 Hz:

* the references of the compiled path (numba) against the plain-Python path over gait steps
  (frequency, lag, amplitude, offset, bias): the largest difference (0 means bit for bit);
* the cost of one Cpg.step(0.01) on each path (median of repeats) and their ratio;
* the start-up of each path in a fresh process: ``import tuna_cpg.cpg`` plus the first
  ``Cpg`` (the compiled one warms its kernel up in the constructor), with numba's cache warm
  and, for the compiled path, with an empty cache (NUMBA_CACHE_DIR in a fresh temporary
  directory: a full compilation).

* what does change the open-loop swim on wall time: the latency from the angle sample to the
  bridge. The sweep's EM open-loop cell at the Fig. 17 gait (``--duration`` s, speed over the
  second half) with the command delay 2 ms (the simulator's, COMMAND_DELAY_S) and more, up to
  the 10 ms control period, and each speed over the 2 ms one.

The references are equal on both paths, so a path cannot change what the fish swims; what
differs is the cost per step and what a process spends before its first step. (CpgConfig
once noted a wall-time board-emulator comparison in open loop that swam 18-26 % slower with
the kernel in the cpg node, in four runs of five, against three runs within 4 % with the
numpy path; the references of the two paths were bit-identical then too, tested.)

    scripts/with-env python bench/bench_cpg_paths.py [--steps N] [--repeats R] [--duration S]
"""

import argparse
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from tuna_cpg.cpg import Cpg, CpgConfig, GaitCommand

FIG17 = GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0))

START = '''
import time
t0 = time.perf_counter()
from tuna_cpg.cpg import Cpg, CpgConfig
t1 = time.perf_counter()
Cpg(CpgConfig(compiled=%s))
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
'''


def references(compiled: bool) -> np.ndarray:
    """(steps, n, 3) angle, velocity, phase over a sequence of gait changes."""
    c = Cpg(CpgConfig(compiled=compiled))
    c.set_command(FIG17)
    out = []
    for k in range(600):
        if k == 150:
            c.set_command(GaitCommand(8.0, 0.5 * math.pi, (0.3, 0.3, 0.2), (0.1, 0.1, 0.05)))
        if k == 300:
            c.set_offset_bias(0.05)
        if k == 400:
            c.set_command(GaitCommand(1.0, 0.0, (0.1, 0.1, 0.05), (0.0,) * 3))
        out.append([(s.angle, s.velocity, s.phase) for s in c.step(0.01)])
    return np.array(out)


def step_cost(compiled: bool, steps: int, repeats: int) -> float:
    """Median wall time of one Cpg.step(0.01) at the Fig. 17 gait (s)."""
    c = Cpg(CpgConfig(compiled=compiled))
    c.set_command(FIG17)
    for _ in range(200):
        c.step(0.01)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            c.step(0.01)
        times.append((time.perf_counter() - t0) / steps)
    return statistics.median(times)


def start_up(compiled: bool, cache_dir: str = '') -> tuple:
    """(import s, first Cpg s) in a fresh interpreter."""
    env = dict(os.environ)
    if cache_dir:
        env['NUMBA_CACHE_DIR'] = cache_dir
    out = subprocess.run([sys.executable, '-c', START % compiled], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--steps', type=int, default=2000)
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--duration', type=float, default=8.0)
    args = ap.parse_args()
    diff = float(np.max(np.abs(references(True) - references(False))))
    print('references, compiled vs plain Python: max |difference| %.3g (600 steps, four '
          'gait changes)' % diff)
    plain = step_cost(False, args.steps, args.repeats)
    comp = step_cost(True, args.steps, args.repeats)
    print('Cpg.step(0.01), Fig. 17: plain Python %.1f us, compiled %.1f us: plain / compiled '
          '= %.1f' % (1e6 * plain, 1e6 * comp, plain / comp))
    start_up(True)              # fill numba's cache for the warm figure
    imp_p, first_p = start_up(False)
    imp_c, first_c = start_up(True)
    with tempfile.TemporaryDirectory() as cold:
        imp_k, first_k = start_up(True, cold)
    print('fresh process, import + first Cpg: plain %.2f + %.2f s, compiled (cache warm) '
          '%.2f + %.2f s, compiled (cache empty) %.2f + %.2f s' % (
              imp_p, first_p, imp_c, first_c, imp_k, first_k))
    print('first Cpg, compiled with an empty cache / plain: %.0f' % (first_k / first_p))
    from tuna_sim.params import COMMAND_DELAY_S
    from tuna_sim.sweep import run_cell, SweepConfig
    speeds = []
    delays = [COMMAND_DELAY_S + 0.002 * k for k in range(5)]
    for delay in delays:
        cfg = SweepConfig(duration=args.duration, joints='em', controller_mode='open_loop',
                          command_delay=delay)
        speeds.append(run_cell(3.0, 0.3, cfg)['speed_mps'])
    print('open loop, EM joints, Fig. 17, %.0f s: command delay ' % args.duration
          + ', '.join('%.0f ms %.4f m/s (x %.3f)' % (1e3 * d, v, v / speeds[0])
                      for d, v in zip(delays, speeds)))
    print('load average %.1f' % os.getloadavg()[0])


if __name__ == '__main__':
    main()
