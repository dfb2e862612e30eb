"""What the Ray executor costs, measured in this one run: the extra's installed size (from the
installed distributions' file lists), `import ray`, a Ray head's start (tests/rayhead.py: 2
CPUs, loopback, no dashboard) and stop, a driver's connection to it (tuna_sim.executors
.RayExecutor, with its first task), and the sweep's cells on the head against the same cells on
two local worker processes, round by round in turns: tiny cells (a few control periods: the
per-task overhead) and ordinary ones (EM joints, closed loop), each as the ratio Ray / local
and the difference per cell. Every round's CSV bytes are compared too (exit 1 if they differ).

    scripts/with-env python bench/bench_ray.py [--cells 16] [--duration 2] [--rounds 3]

The machine is shared: the load average is printed at the start and the end; each timing is
the median of --rounds rounds (range printed), each ratio the median of the rounds' own. The
bench runs in a session of its own, as the head does (with autogroup scheduling the kernel
shares the CPU among sessions: local workers in the shell's busy session got ~0.6 of the
head's workers' speed here).
"""

import argparse
import csv
import glob
import io
import importlib.metadata
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                'tests'))
from rayhead import RayHead, session_pids  # noqa: E402
from tuna_sim import executors, sweep  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def extra_size_mb() -> float:
    """Bytes on disk of the files of the distributions requirements-ray.txt pins, MB."""
    total = 0
    with open(os.path.join(ROOT, 'requirements-ray.txt')) as f:
        names = [m.group(1) for line in f
                 if (m := re.match(r'([A-Za-z0-9_.\-]+)==', line.split('#')[0].strip()))]
    for name in names:
        dist = importlib.metadata.distribution(name)
        for p in dist.files or []:
            path = dist.locate_file(p)
            if os.path.isfile(path):
                total += os.path.getsize(path)
    return total / 1e6


def rss_mb(sid: int) -> str:
    """How many processes session ``sid`` has and their summed VmRSS."""
    pids, kb = session_pids(sid), 0
    for pid in pids:
        try:
            with open(f'/proc/{pid}/status') as f:
                kb += next((int(x.split()[1]) for x in f if x.startswith('VmRSS:')), 0)
        except OSError:
            pass
    return f'{len(pids)} processes, {kb / 1024:.0f} MB RSS'


def python_s(code: str, rounds: int) -> list:
    out = []
    for _ in range(rounds):
        t = time.monotonic()
        subprocess.run([sys.executable, '-c', code], check=True)
        out.append(time.monotonic() - t)
    return out


def spread(xs: list) -> str:
    return f'{statistics.median(xs):.3g} s ({min(xs):.3g}-{max(xs):.3g})'


def csv_bytes(rows: list) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(sweep.COLUMNS)
    for r in rows:
        w.writerow(['%.6g' % r[c] for c in sweep.COLUMNS])
    return buf.getvalue().encode()


def timed_cells(cells: list, cfg: sweep.SweepConfig, executor, rounds: int):
    times, rows = [], None
    for _ in range(rounds):
        t = time.monotonic()
        rows = sweep.run_cells(cells, cfg, executor=executor)
        times.append(time.monotonic() - t)
    return times, csv_bytes(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--cells', type=int, default=16, help='cells per round')
    ap.add_argument('--duration', type=float, default=2.0, help='simulated s of an ordinary cell')
    ap.add_argument('--rounds', type=int, default=3)
    a = ap.parse_args()
    if os.getsid(0) != os.getpid():
        # A session of its own, as the head has: the kernel shares the CPU among sessions
        # (autogroups), so local workers in a busy shared session would get less than Ray's.
        return subprocess.run([sys.executable, *sys.argv], start_new_session=True).returncode
    print('load average at the start: %.1f %.1f %.1f' % os.getloadavg())
    print(f'Ray {importlib.metadata.version("ray")}; the extra (requirements-ray.txt) '
          f'installed: {extra_size_mb():.0f} MB')
    bare = python_s('pass', a.rounds)
    imp = python_s('import ray', a.rounds)
    print(f'import ray: {statistics.median(imp) - statistics.median(bare):.2f} s over a bare '
          f'interpreter ({spread(imp)} against {spread(bare)})')

    freqs = [1.0 + 4.0 * k / max(a.cells - 1, 1) for k in range(a.cells)]
    cells = [(round(f, 3), 0.3) for f in freqs]
    tiny = sweep.SweepConfig(duration=4.0 / sweep.SweepConfig.control_rate, joints='em',
                             controller_mode='closed_loop')
    real = sweep.SweepConfig(duration=a.duration, joints='em', controller_mode='closed_loop')

    # Both executors stay up and take turns round by round (local first in each), so that a
    # change of the machine's load falls on both; the local workers fork before Ray starts.
    local = executors.LocalExecutor(2, warm=lambda: sweep.warm_up(real))
    times = {(k, e): [] for k in ('tiny', 'real') for e in ('local', 'ray')}
    same = True
    try:
        with tempfile.TemporaryDirectory(prefix='tuna-ray-') as temp:
            head = RayHead(temp)
            with head:
                print(f'head start (ray start --head, 2 CPUs, until it takes drivers): '
                      f'{head.start_s:.2f} s; its processes idle: {rss_mb(head.proc.pid)}')
                os.environ.update(head.env)   # loopback only, the head's token
                t = time.monotonic()
                ray_ex = executors.make_executor('ray', address=head.address)
                connect = time.monotonic() - t
                try:
                    print(f'driver connect with its first task (RayExecutor): {connect:.2f} s')
                    timed_cells(cells[:4], tiny, ray_ex, 1)   # the workers started once
                    for _ in range(a.rounds):
                        for kind, cfg in (('tiny', tiny), ('real', real)):
                            out = {}
                            for name, ex in (('local', local), ('ray', ray_ex)):
                                dt, out[name] = timed_cells(cells, cfg, ex, 1)
                                times[kind, name] += dt
                            same = same and out['local'] == out['ray']
                    print('the head\'s processes after the runs (its workers with them): '
                          + rss_mb(head.proc.pid))
                finally:
                    ray_ex.close()
                workers = len(glob.glob(os.path.join(temp, 'session_*', 'logs',
                                                     'worker-*.out')))
                print(f'worker processes the head started: {workers} (each loads the '
                      'compiled kernels with its first cell)')
                sid = head.proc.pid
                t = time.monotonic()
                killed = head.stop()
                stop = time.monotonic() - t
            left = session_pids(sid)
    finally:
        local.close()
    print(f'head stop: {stop:.2f} s ({len(killed)} processes needed SIGKILL, '
          f'{len(left)} left)')

    n = len(cells)
    for kind, name in (('tiny', f'tiny cells ({tiny.duration * 1e3:g} ms simulated)'),
                       ('real', f'ordinary cells ({a.duration:g} s simulated, EM closed loop)')):
        lt, rt = times[kind, 'local'], times[kind, 'ray']
        ratios = [r / lo for r, lo in zip(rt, lt)]
        lm, rm = statistics.median(lt), statistics.median(rt)
        print(f'{n} {name}: local 2 workers {spread(lt)}, Ray 2 CPUs {spread(rt)}; '
              f'Ray / local = {statistics.median(ratios):.2f} (per round {min(ratios):.2f}-'
              f'{max(ratios):.2f}), {1e3 * (rm - lm) / n:+.1f} ms per cell')
    print(f'CSV bytes of every round: {"identical" if same else "DIFFER"} local and Ray')
    print('load average at the end: %.1f %.1f %.1f' % os.getloadavg())
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())
