"""The default closed loop over the board emulator, run after run (wall time, board stamps).

Starts `tuna emulator` on a pty, then `tuna run --backend hbridge` ``--runs`` times, and
prints per run what the run summary gives for the second half: each joint's amplitude error
(% of the command), each phase lag (pi rad) and the speed. Through the simulator in lockstep
the same loop is deterministic (tests/test_motion_graph.py); over the board every run differs,
so this is a measurement of the spread, not a test.

    scripts/with-env python bench/bench_board_closed_loop.py [--runs N] [--duration S]
        [--fault-rate R]

``--fault-rate`` makes the emulated link corrupt that fraction of the bytes (both ways); at
0.01 the bridge loses about half the telemetry frames and the board about 3 % of the
commands (their counters are in each run's /diagnostics).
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--runs', type=int, default=3)
    ap.add_argument('--duration', type=float, default=16.0, help='s of each run')
    ap.add_argument('--fault-rate', type=float, default=0.0,
                    help='fraction of the link bytes the emulator corrupts')
    a = ap.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    with tempfile.TemporaryDirectory() as tmp:
        link = os.path.join(tmp, 'tty-fish')
        emu = subprocess.Popen([TUNA, 'emulator', '--link', link,
                                '--fault-rate', str(a.fault_rate)], stdout=subprocess.DEVNULL,
                               stderr=subprocess.STDOUT, env=env)
        try:
            end = time.monotonic() + 60
            while not os.path.exists(link + '.ctl'):
                if emu.poll() is not None or time.monotonic() > end:
                    print('error: the emulator did not come up', file=sys.stderr)
                    return 1
                time.sleep(0.05)
            worst_amp, worst_lag = 0.0, 0.0
            for k in range(a.runs):
                name = f'run{k}'
                subprocess.run([TUNA, 'run', '--backend', 'hbridge', '--port', link,
                                '--duration', str(a.duration), '--name', name, '--runs-dir',
                                tmp, '--domain-id', str(150 + (os.getpid() + k) % 50),
                                '--no-status'], env=env, check=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                with open(os.path.join(tmp, name, 'summary.yaml'), encoding='utf-8') as f:
                    s = yaml.safe_load(f)
                amps = [100.0 * (j['amplitude'] / j['amplitude_cmd'] - 1.0) for j in s['joints']]
                lags = [j['phase_lag_pi'] - j['phase_lag_cmd_pi'] for j in s['joints']
                        if 'phase_lag_pi' in j]
                worst_amp = max(worst_amp, max(abs(x) for x in amps))
                worst_lag = max(worst_lag, max(abs(x) for x in lags))
                print('run %d: amplitude errors %s %%, lag errors %s pi, %.4f m/s'
                      % (k, ' '.join('%+.1f' % x for x in amps),
                         ' '.join('%+.3f' % x for x in lags), s['mean_speed_mps']))
                sys.stdout.flush()
            print('worst over %d runs: amplitude %.1f %%, lag %.3f pi'
                  % (a.runs, worst_amp, worst_lag))
        finally:
            emu.terminate()
            emu.wait(timeout=10)
    return 0


if __name__ == '__main__':
    sys.exit(main())
