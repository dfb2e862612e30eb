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

After each run's figures a second line says where the time went (what decides a wall-time
run): the share of the board's telemetry frames the bridge took (``telemetry``), the share
of the second half's coil commands sent with the coil off (``coils off``: the controller
found its feedback stale, or the bridge was disarmed), the emulator's worst lag behind the
wall clock and how often it gave lost time up (``lag``, ``lag resets``), the board's watchdog
trips and the bridge's disarms; and the machine's load average before and after the run.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from rclpy.serialization import deserialize_message
from tuna_bringup.bagfile import RecordingReader
from tuna_bringup.msgdefs import message_class
from tuna_sim.emulator import control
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


def link_figures(folder: str, emulator: dict, rate_hz: float = 100.0) -> str:
    """Where a run's time went: telemetry taken, coils off in the second half, the
    emulator's lag and trips, the bridge's disarms (see the module docstring)."""
    reader = RecordingReader(folder)
    cmd_cls = message_class('tuna_msgs/msg/CoilCommand')
    js_cls = message_class('sensor_msgs/msg/JointState')
    diag_cls = message_class('diagnostic_msgs/msg/DiagnosticArray')
    cmds = []
    bridge = {}
    states = []
    for m in reader.messages():
        if m.topic.endswith('/joint_states'):
            h = deserialize_message(m.data, js_cls).header.stamp
            states.append(h.sec + h.nanosec * 1e-9)
        elif m.topic.endswith('/coil_command'):
            c = deserialize_message(m.data, cmd_cls)
            cmds.append((c.header.stamp.sec + c.header.stamp.nanosec * 1e-9, bool(c.enable)))
        elif m.topic == '/diagnostics':
            for st in deserialize_message(m.data, diag_cls).status:
                if st.name.endswith('/hbridge'):
                    bridge = {kv.key: kv.value for kv in st.values}
    t = np.array([c[0] for c in cmds])
    on = np.array([c[1] for c in cmds])
    half = t >= 0.5 * (t.min() + t.max()) if t.size else t.astype(bool)
    off = 100.0 * (1.0 - on[half].mean()) if half.any() else float('nan')
    # Joint states published against the board's telemetry grid over their span.
    taken = len(states)
    sent = int(round((max(states) - min(states)) * rate_hz)) + 1 if states else 0
    return ('telemetry %d/%d (%.0f %%), coils off %.1f %% (second half), lag %.2f s, '
            'lag resets %d, watchdog trips %d, disarms %s' % (
                taken, sent, 100.0 * taken / sent if sent else float('nan'), off,
                emulator.get('max_lag_s', float('nan')), emulator.get('lag_resets', 0),
                len(emulator.get('trips', [])), bridge.get('disarms', '?')))


def load() -> str:
    return '%.2f %.2f %.2f' % os.getloadavg()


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
    failed = 0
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
                load_before = load()
                run = subprocess.run([TUNA, 'run', '--backend', 'hbridge', '--port', link,
                                      '--timing', a.timing, *common, '--name', name,
                                      '--runs-dir', tmp, '--domain-id',
                                      str(150 + (os.getpid() + k + 1) % 50)],
                                     env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
                status = control(link + '.ctl', 'status')
            finally:
                emu.terminate()
                emu.wait(timeout=10)
            if run.returncode != 0:   # a datum too: counted, its reason shown
                failed += 1
                tail = [x for x in run.stdout.splitlines() if x.strip()][-3:]
                print('run %d: failed (exit %d; load %s -> %s): %s'
                      % (k, run.returncode, load_before, load(), ' | '.join(tail)))
                continue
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
            print('       %s; load %s -> %s' % (link_figures(os.path.join(tmp, name), status),
                                                load_before, load()))
            sys.stdout.flush()
    if failed:
        print('%d of %d runs failed' % (failed, a.runs))
    if not rows:
        return 1
    n_amp = len(rows[0]) // 2   # n amplitudes, n - 1 lags, the speed
    cols = list(zip(*rows))
    spread = [max(c) - min(c) for c in cols]
    print('spread over %d %s runs (max - min): amplitude errors %s %%, lag errors %s pi, '
          'speed %.4f m/s' % (len(rows), a.timing,
                              ' '.join('%.2f' % x for x in spread[:n_amp]),
                              ' '.join('%.3f' % x for x in spread[n_amp:-1]), spread[-1]))
    print('worst over %d runs: amplitude %.1f %%, lag %.3f pi'
          % (len(rows), max(abs(x) for r in rows for x in r[:n_amp]),
             max(abs(x) for r in rows for x in r[n_amp:-1])))
    return 0


if __name__ == '__main__':
    sys.exit(main())
