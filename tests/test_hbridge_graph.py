"""The whole graph with --backend hbridge against the board emulator through a pty.

Same swimming as with --backend sim (joint amplitudes and speed within 5 %), and link faults:
1 % corrupted bytes plus an unplug/replug during the run.

The backend comparisons run the joint controllers in open loop: they compare the plant path
(bridge, board, link), and a closed loop would correct, and so hide, a difference between
backends. The default closed loop over the board is measured by
bench/bench_board_closed_loop.py: over the board it differs run to run (docs/control.md).
"""

import csv
import glob
import math
import os
import subprocess
import threading
import time

from conftest import next_domain, TUNA, tuna
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from tuna_sim.emulator import control

DURATION = 6.0
FREQ = 3.0
RES = 2.0 * math.pi / 4096


def load(run_dir):
    """joint_states (t, q1..q3), odom (t, x, y), topics seen, last hbridge diagnostics."""
    js, od, topics, diag = [], [], set(), {}
    path = glob.glob(os.path.join(run_dir, '*.mcap'))[0]
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, m in reader.iter_decoded_messages():
            topics.add(ch.topic)
            if ch.topic == '/tuna/joint_states':
                js.append([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, *m.position])
            elif ch.topic == '/tuna/odom':
                od.append([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                           m.pose.pose.position.x, m.pose.pose.position.y])
            elif ch.topic == '/diagnostics':
                for st in m.status:
                    if st.name == '/tuna/hbridge':
                        diag = {kv.key: kv.value for kv in st.values}
    return np.array(js), np.array(od), topics, diag


def swim(js, od, window=2.0, after=DURATION - 2.5):
    """Amplitudes (rad, least-squares fit at the gait frequency) and mean speed (m/s) over
    ``window`` s starting ``after`` s after the joints start to move.

    The fish still accelerates at the end of a short run, so both backends are compared at
    the same time since the swim started, not at the end of their recordings (with the
    board the graph runs on wall time and the CPG starts before the launcher's window).
    """
    t = js[:, 0]
    moving = np.any(np.abs(js[:, 1:]) > 0.02, axis=1)
    t0 = t[np.argmax(moving)] + after
    m = (t >= t0) & (t < t0 + window)
    assert t[-1] >= t0 + window - 0.05, 'the recording ends before the comparison window'
    w = 2.0 * math.pi * FREQ
    basis = np.column_stack([np.ones(m.sum()), np.cos(w * t[m]), np.sin(w * t[m])])
    amps = []
    for j in range(3):
        c = np.linalg.lstsq(basis, js[m, 1 + j], rcond=None)[0]
        amps.append(float(math.hypot(c[1], c[2])))
    to = od[:, 0]
    mo = (to >= t0) & (to < t0 + window)
    x, y = od[mo, 1], od[mo, 2]
    speed = math.hypot(x[-1] - x[0], y[-1] - y[0]) / (to[mo][-1] - to[mo][0])
    return np.array(amps), speed


class Emulator:
    def __init__(self, folder, *args):
        self.link = os.path.join(folder, 'tty-fish')
        self.ctl = self.link + '.ctl'
        self.log = os.path.join(folder, 'telemetry.csv')
        self.proc = subprocess.Popen([TUNA, 'emulator', '--link', self.link, '--telemetry-log',
                                      self.log, *map(str, args)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        end = time.monotonic() + 60
        while not os.path.exists(self.ctl):
            assert self.proc.poll() is None, 'the emulator died'
            assert time.monotonic() < end, 'the emulator did not come up'
            time.sleep(0.05)

    def stop(self):
        self.proc.terminate()
        self.proc.wait(timeout=10)


def run_hbridge(runs_dir, name, emu, during=None):
    args = ('run', '--backend', 'hbridge', '--port', emu.link, '--duration', DURATION,
            '--controller-mode', 'open_loop',
            '--name', name, '--runs-dir', runs_dir, '--domain-id', next_domain(), '--no-status')
    th = threading.Thread(target=during) if during else None
    if th:
        th.start()
    try:
        p = tuna(*args, timeout=120)
    finally:
        if th:
            th.join()
    return p, os.path.join(runs_dir, name)


def _board_then_sim(runs_dir, folder, k):
    """One board run, then the simulator at the command latency the board measured (its
    median, to the simulator's 1 ms step)."""
    emu = Emulator(str(folder))
    try:
        p, hb_dir = run_hbridge(runs_dir, f'cmp-hbridge{k}', emu)
        status = control(emu.ctl, 'status')
    finally:
        emu.stop()
    delay = min(0.009, max(0.0, round(status['command_latency_median_s'] * 1000.0) / 1000.0))
    cfg = folder / f'delay{k}.yaml'
    cfg.write_text(f'sim:\n  command_delay: {delay}\n')
    tuna('run', '--duration', DURATION, '--controller-mode', 'open_loop', '--config', cfg,
         '--name', f'cmp-sim{k}', '--runs-dir', runs_dir,
         '--domain-id', next_domain(), '--no-status', timeout=120)
    status['sim_command_delay_s'] = delay
    sim_dir = os.path.join(runs_dir, f'cmp-sim{k}')
    a_s, v_s = swim(*load(sim_dir)[:2])
    a_h, v_h = swim(*load(hb_dir)[:2])
    same = bool(np.all(np.abs(a_h / a_s - 1.0) < 0.05) and abs(v_h / v_s - 1.0) < 0.05)
    return sim_dir, hb_dir, status, (a_s, v_s, a_h, v_h), same


@pytest.fixture(scope='module')
def sim_and_hbridge(runs_dir, tmp_path_factory):
    """The board run first, then the simulator at the latency the board measured: in open
    loop the chain is that sensitive (2 ms more latency moves the amplitudes by 3-6 % near
    3 Hz), and the comparison is of the plant path at equal latency.

    Up to two more attempts if the first misses: on this shared 2-core machine the board
    path in open loop varies by up to ~10 % from run to run under load (the host's latency
    tail, which a fixed simulator delay does not reproduce); about one clean-clone CI run in
    four or five missed 5 % once, and one at load average 3 missed it twice (board command
    latency median 4-5 ms, p90 8 ms, emulator lag up to 0.1 s). All attempts are printed;
    three misses fail the test."""
    folder = tmp_path_factory.mktemp('emu')
    attempts = []
    for k in range(3):
        attempts.append(_board_then_sim(runs_dir, folder, k))
        if attempts[-1][-1]:
            break
    return attempts


def test_hbridge_swims_like_the_simulator(sim_and_hbridge):
    for k, (_, _, status, (a_s, v_s, a_h, v_h), same) in enumerate(sim_and_hbridge):
        print(f'\nattempt {k}: amplitudes sim {np.round(a_s, 4)} hbridge {np.round(a_h, 4)} '
              f'ratio {np.round(a_h / a_s, 3)}; speed sim {v_s:.4f} hbridge {v_h:.4f} m/s '
              f'ratio {v_h / v_s:.3f}; emulator max lag {status["max_lag_s"]:.3f} s; board '
              f'command latency median {status["command_latency_median_s"]:.4f} s, mean '
              f'{status["command_latency_mean_s"]:.4f} s, p90 '
              f'{status["command_latency_p90_s"]:.4f} s (simulator '
              f'{status["sim_command_delay_s"]:.3f} s)')
    sim_dir, hb_dir, status, (a_s, v_s, a_h, v_h), _ = sim_and_hbridge[-1]
    js_s, od_s, topics_s, _ = load(sim_dir)
    js_h, od_h, topics_h, diag = load(hb_dir)
    # The same topics but /clock, which the board replaces (wall time, board stamps).
    assert '/clock' in topics_s and '/clock' not in topics_h
    assert topics_s - {'/clock'} <= topics_h
    assert np.all(np.abs(a_h / a_s - 1.0) < 0.05), (a_s, a_h)
    assert abs(v_h / v_s - 1.0) < 0.05, (v_s, v_h)
    # A clean link: nothing dropped, nothing lost.
    assert int(diag['bad_crc']) == 0 and int(diag['lost_frames']) == 0
    assert int(diag['seq_duplicates']) == int(diag['seq_stale']) == 0
    assert int(diag['reconnects']) == 0 and diag['handshake'] == 'ready'
    assert int(diag['protocol']) == status['protocol']   # both ends speak one version
    dt = np.diff(js_h[:, 0])
    assert np.all(dt > 0), 'board stamps must increase'


def test_corrupt_bytes_and_unplug_keep_the_graph_swimming(sim_and_hbridge, runs_dir, tmp_path):
    emu = Emulator(str(tmp_path), '--fault-rate', 0.01)
    events = {}

    def unplug_later():
        end = time.monotonic() + 60
        while time.monotonic() < end:   # wait until the graph drives the coils
            if control(emu.ctl, 'status')['coils_enabled']:
                break
            time.sleep(0.1)
        time.sleep(1.0)
        events['unplugged_at'] = control(emu.ctl, 'status')['t']
        control(emu.ctl, 'unplug 0.5')

    try:
        p, run_dir = run_hbridge(runs_dir, 'faults', emu, during=unplug_later)
        status = control(emu.ctl, 'status')
    finally:
        emu.stop()
    js, od, topics, diag = load(run_dir)
    print(f'\nfaults: {status["bytes_corrupted"]} bytes corrupted; bridge counted '
          f'bad_crc {diag["bad_crc"]}, bad_length {diag["bad_length"]}, '
          f'bad_version {diag["bad_version"]}, seq_gaps {diag["seq_gaps"]}, '
          f'lost {diag["lost_frames"]}, seq_duplicates {diag["seq_duplicates"]}, '
          f'seq_stale {diag["seq_stale"]}, seq_resyncs {diag["seq_resyncs"]}, '
          f'reconnects {diag["reconnects"]}; published '
          f'{len(js)} of {status["telemetry_sent"]} telemetry frames')
    assert status['bytes_corrupted'] > 100 and status['unplugs'] == 1
    assert int(diag['bad_crc']) + int(diag['bad_length']) + int(diag['bad_version']) > 50
    assert int(diag['seq_gaps']) > 0 and int(diag['reconnects']) >= 1
    # No corrupt frame published: every joint state is one the board sent, bit for bit.
    with open(emu.log) as f:
        sent = {(int(r['hall1']), int(r['hall2']), int(r['hall3'])) for r in csv.DictReader(f)}
    counts = {tuple(int(round(q / RES)) + 2048 for q in row[1:]) for row in js}
    assert counts <= sent, counts - sent
    # Still swimming after the replug: the last 2 s against the clean simulator run.
    sim_dir = sim_and_hbridge[-1][0]
    a_s, v_s = swim(*load(sim_dir)[:2])
    a_f, v_f = swim(js, od)
    print(f'after replug, with 1 % corruption: amplitudes {np.round(a_f, 4)} '
          f'(sim {np.round(a_s, 4)}), speed {v_f:.4f} (sim {v_s:.4f}) m/s')
    assert np.all(a_f > 0.8 * a_s) and v_f > 0.5 * v_s
