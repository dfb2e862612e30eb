"""Lockstep start: do N runs with the same seed record the same bytes, and does any wait?

Runs `tuna run` (the default gait, lockstep) N times with one seed, each on its own DDS
domain, and compares the messages of every topic of each recording with the first run's, byte
for byte and in order (not /diagnostics and /rosout, which carry wall times, nor the log
times: the recorder's clock is the newest /clock it has received, which depends on delivery
order across topics). Also reports, per run, whether the simulator reported an unanswered step and the wall
time from the start of `tuna run` to its end.

    TUNA_DEV=1 scripts/with-env python bench/bench_lockstep_start.py [--runs 20] [--duration 2]
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from mcap.reader import make_reader

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNA = os.path.join(ROOT, 'tuna')
DOMAIN_BASE = 170   # domains 170.. are this bench's
WALL_TOPICS = ('/diagnostics', '/rosout')


def recorded(path: str) -> dict:
    """topic -> [data] in file order."""
    out: dict = {}
    with open(path, 'rb') as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append(bytes(message.data))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=20)
    ap.add_argument('--duration', type=float, default=2.0, help='simulated s per run')
    ap.add_argument('--seed', type=int, default=1)
    a = ap.parse_args()
    runs_dir = tempfile.mkdtemp(prefix='tuna-lockstep-')
    first = None
    same, waited, walls = 0, 0, []
    for k in range(a.runs):
        name = f'run{k:02d}'
        t0 = time.monotonic()
        p = subprocess.run([TUNA, 'run', '--duration', str(a.duration), '--seed', str(a.seed),
                            '--name', name, '--runs-dir', runs_dir, '--no-status',
                            '--domain-id', str(DOMAIN_BASE + k % 60)],
                           capture_output=True, text=True)
        walls.append(time.monotonic() - t0)
        if p.returncode != 0:
            print(f'{name}: tuna run failed ({p.returncode}): {p.stderr[-500:]}')
            return 1
        rec = recorded(os.path.join(runs_dir, name, f'{name}.mcap'))
        log = open(os.path.join(runs_dir, name, 'logs', 'sim.log')).read()
        stalled = 'unanswered' in log
        waited += stalled
        if first is None:
            first = rec
            verdict = 'reference'
        else:
            diff = sorted(t for t in set(first) | set(rec)
                          if t not in WALL_TOPICS and first.get(t) != rec.get(t))
            same += not diff
            verdict = 'identical' if not diff else 'differs on ' + ', '.join(diff[:4])
        print(f'{name}: {walls[-1]:5.1f} s wall, {"stalled" if stalled else "no stall"}, '
              f'{verdict}', flush=True)
    print(f'\n{same} of {a.runs - 1} runs identical to the first (every topic but '
          f'{" and ".join(WALL_TOPICS)}); {waited} of {a.runs} reported an unanswered '
          f'step; wall time per run median {statistics.median(walls):.1f} s, '
          f'max {max(walls):.1f} s')
    print(f'recordings in {runs_dir}')
    return 0 if same == a.runs - 1 and waited == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
