"""The lockstep graph's real-time factor with its nodes in separate processes and composed in
one (``compose: true``), alternating, in one run of this bench.

Each run is `tuna run` (the default gait, lockstep, closed loop) for ``--duration`` s of
simulated time; the factor is the simulator's (simulated over wall time since its start, from
the run summary). The recorded topics are compared too: the same set, the same message counts.
Where the time goes: each node process's CPU time (from /proc, sampled until it ends) per
control step, and the graph's CPU against the run's wall time (a graph well under its cores is
bound by the hand-overs between processes, not by computing).

    TUNA_DEV=1 scripts/with-env python bench/bench_graph_speed.py [--runs 3] [--duration 10]
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Dict, List

from tuna_common.constants import CONTROL_RATE_HZ
import yaml

HERE = os.path.dirname(os.path.abspath(__file__))
TUNA = os.path.join(HERE, '..', 'tuna')
sys.path.insert(0, os.path.join(HERE, '..', 'tests'))
from procs import finish, node_pids, proc_sample  # noqa: E402


def one(folder: str, name: str, composed: bool, duration: float, domain: int) -> dict:
    cfg = os.path.join(folder, f'{name}.yaml')
    with open(cfg, 'w') as f:
        f.write(f'compose: {str(composed).lower()}\n')
    run_dir = os.path.join(folder, name)
    p = subprocess.Popen([TUNA, 'run', '--config', cfg, '--duration', str(duration), '--name',
                          name, '--runs-dir', folder, '--domain-id', str(domain), '--no-status'],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    cpu: Dict[str, float] = {}   # CPU s of each node process, its last sample before it ended
    try:
        while p.poll() is None:
            for node, pid in node_pids(run_dir).items():
                sample = proc_sample(pid)
                if sample is not None:
                    cpu[node] = sample[2]
            time.sleep(0.2)
        _, err = p.communicate(timeout=600)
    finally:
        finish(p, run_dir)
    if p.returncode != 0:
        sys.stderr.write(err[-3000:])
        raise SystemExit(f'{name}: tuna run exited with {p.returncode}')
    with open(os.path.join(run_dir, 'summary.yaml')) as f:
        s = yaml.safe_load(f)
    # /diagnostics and /rosout carry wall time: their counts vary with the run's speed.
    counts = {t: n for t, n in s['counts'].items() if t not in ('/diagnostics', '/rosout')}
    return dict(rtf=float(s['sim_real_time_factor']), load=os.getloadavg()[0], topics=counts,
                cpu=cpu, wall=float(s['wall_time_s']))


def cpu_table(short: List[dict], long: dict, duration: float) -> List[str]:
    """Per node process: CPU ms per control step (100 Hz of simulated time), from the CPU of
    a run of twice the duration less the median of the others (start-up and shut-down cancel),
    and the whole graph's CPU over that difference against its wall time."""
    steps = duration * CONTROL_RATE_HZ
    out = [f'  {"process":20s} CPU ms per control step']
    for n in sorted(long['cpu']):
        extra = long['cpu'][n] - statistics.median(r['cpu'].get(n, 0.0) for r in short)
        out.append(f'  {n:20s} {extra / steps * 1e3:6.3f}')
    cpu = sum(long['cpu'].values()) - statistics.median(sum(r['cpu'].values()) for r in short)
    wall = long['wall'] - statistics.median(r['wall'] for r in short)
    out.append(f'  {"all":20s} {cpu / steps * 1e3:6.3f}  ({cpu:.1f} CPU s in {wall:.1f} s of '
               f'wall time: {cpu / wall / (os.cpu_count() or 1):.0%} of the cores)')
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--runs', type=int, default=3, help='runs of each kind')
    ap.add_argument('--duration', type=float, default=10.0, help='s of simulated time')
    a = ap.parse_args()
    folder = tempfile.mkdtemp(prefix='bench-graph-speed-')
    got = {False: [], True: []}
    domain = 150 + os.getpid() % 40
    for k in range(a.runs):
        for composed in (False, True):
            name = f'{"composed" if composed else "separate"}{k}'
            got[composed].append(one(folder, name, composed, a.duration, domain))
            domain += 1
            r = got[composed][-1]
            print(f'{name:10s} real-time factor {r["rtf"]:.2f}  (load average {r["load"]:.1f})')
    sep, comp = ([r['rtf'] for r in got[c]] for c in (False, True))
    same = all(r['topics'] == got[False][0]['topics'] for r in got[False] + got[True])
    print(f'\nlockstep graph, {a.duration:g} s, {a.runs} runs each, {os.cpu_count()} cores '
          '(shared machine)')
    print(f'  separate processes: real-time factor median {statistics.median(sep):.2f} '
          f'(min {min(sep):.2f}, max {max(sep):.2f})')
    print(f'  composed:           real-time factor median {statistics.median(comp):.2f} '
          f'(min {min(comp):.2f}, max {max(comp):.2f})')
    print(f'  composed / separate: {statistics.median(comp) / statistics.median(sep):.2f}; '
          f'the same topics and counts in every run: {same}')
    for composed in (False, True):
        kind = 'composed' if composed else 'separate'
        long = one(folder, f'{kind}-long', composed, 2 * a.duration, domain)
        domain += 1
        print(f'\nwhere the CPU goes ({kind}; a {2 * a.duration:g} s run less the '
              f'{a.duration:g} s ones, load average {long["load"]:.1f}):')
        print('\n'.join(cpu_table(got[composed], long, a.duration)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
