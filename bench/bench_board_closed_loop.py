"""The loop over the board emulator, run after run, and its spread.

Starts `tuna emulator` on a pty (a fresh one per run: each run starts at board time 0), then
`tuna run --backend hbridge`, ``--runs`` times, and prints per run what the run summary gives
for the second half: each joint's amplitude error (% of the command), each phase lag error
(pi rad) and the speed; then the spread over the runs (max - min of each figure) and the worst
errors. With ``--compare-sim`` it first runs ``--backend sim`` (lockstep) with the same gait
and prints each board run's amplitudes and speed against it.

- ``--timing realtime`` (default; wall time, as with the fish): every run differs (the host's
  latency, the machine's load); this is a measurement of the spread, not a test.
- ``--timing lockstep``: the board on simulated time; the runs are the same, spread 0
  (tests/test_hbridge_graph.py checks it byte for byte).

    scripts/with-env python bench/bench_board_closed_loop.py [--runs N] [--duration S]
        [--fault-rate R] [--timing realtime|lockstep] [--controller-mode M] [--compare-sim]

``--fault-rate`` makes the emulated link corrupt that fraction of the bytes (both ways); at
0.01 on wall time the bridge loses about half the telemetry frames and the board about 3 % of
the commands (their counters are in each run's /diagnostics); in lockstep it costs wall time
only.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNA = os.path.join(ROOT, 'tuna')


def figures(path):
    with open(path, encoding='utf-8') as f:
        s = yaml.safe_load(f)
    amps = [100.0 * (j['amplitude'] / j['amplitude_cmd'] - 1.0) for j in s['joints']]
    lags = [j['phase_lag_pi'] - j['phase_lag_cmd_pi'] for j in s['joints']
            if 'phase_lag_pi' in j]
    return amps, lags, s['mean_speed_mps'], [j['amplitude'] for j in s['joints']]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--duration', type=float, default=16.0, help='s of each run')
    ap.add_argument('--fault-rate', type=float, default=0.0,
                    help='fraction of the link bytes the emulator corrupts')
    ap.add_argument('--timing', choices=('realtime', 'lockstep'), default='realtime')
    ap.add_argument('--controller-mode', choices=('open_loop', 'closed_loop'),
                    default='closed_loop')
    ap.add_argument('--compare-sim', action='store_true',
                    help='run --backend sim (lockstep) once and compare each run with it')
    a = ap.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    common = ['--duration', str(a.duration), '--controller-mode', a.controller_mode,
              '--no-status']
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sim = None
        if a.compare_sim:
            subprocess.run([TUNA, 'run', *common, '--name', 'sim', '--runs-dir', tmp,
                            '--domain-id', str(150 + os.getpid() % 50)], env=env, check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            sim = figures(os.path.join(tmp, 'sim', 'summary.yaml'))
            print('sim (lockstep): amplitudes %s rad, %.4f m/s'
                  % (' '.join('%.4f' % x for x in sim[3]), sim[2]))
        for k in range(a.runs):
            link = os.path.join(tmp, f'tty-fish{k}')
            emu = subprocess.Popen([TUNA, 'emulator', '--link', link, '--timing', a.timing,
                                    '--fault-rate', str(a.fault_rate)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
                                   env=env)
            try:
                end = time.monotonic() + 60
                while not os.path.exists(link + '.ctl'):
                    if emu.poll() is not None or time.monotonic() > end:
                        print('error: the emulator did not come up', file=sys.stderr)
                        return 1
                    time.sleep(0.05)
                name = f'run{k}'
                subprocess.run([TUNA, 'run', '--backend', 'hbridge', '--port', link,
                                '--timing', a.timing, *common, '--name', name, '--runs-dir',
                                tmp, '--domain-id', str(150 + (os.getpid() + k + 1) % 50)],
                               env=env, check=True, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
            finally:
                emu.terminate()
                emu.wait(timeout=10)
            amps, lags, speed, amp_rad = figures(os.path.join(tmp, name, 'summary.yaml'))
            rows.append(amps + lags + [speed])
            line = 'run %d: amplitude errors %s %%, lag errors %s pi, %.4f m/s' % (
                k, ' '.join('%+.1f' % x for x in amps), ' '.join('%+.3f' % x for x in lags),
                speed)
            if sim is not None:
                line += '; against sim: amplitudes x %s, speed x %.4f' % (
                    ' '.join('%.4f' % (x / y) for x, y in zip(amp_rad, sim[3])),
                    speed / sim[2])
            print(line)
            sys.stdout.flush()
    n_amp = len(amps)
    cols = list(zip(*rows))
    spread = [max(c) - min(c) for c in cols]
    print('spread over %d %s runs (max - min): amplitude errors %s %%, lag errors %s pi, '
          'speed %.4f m/s' % (a.runs, a.timing,
                              ' '.join('%.2f' % x for x in spread[:n_amp]),
                              ' '.join('%.3f' % x for x in spread[n_amp:-1]), spread[-1]))
    print('worst over %d runs: amplitude %.1f %%, lag %.3f pi'
          % (a.runs, max(abs(x) for r in rows for x in r[:n_amp]),
             max(abs(x) for r in rows for x in r[n_amp:-1])))
    return 0


if __name__ == '__main__':
    sys.exit(main())
