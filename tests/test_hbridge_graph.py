"""The whole graph with --backend hbridge against the board emulator through a pty.

Lockstep (`tuna emulator --timing lockstep`, `tuna run --backend hbridge --timing lockstep`):
the board advances one control period per answer of the bridge, through the real protocol,
framing and bridge, so

- two runs record the same bytes on every topic but /diagnostics and /rosout;
- a run with link faults (1 % corrupted bytes, dropped chunks, an unplug) records the same
  bytes as a clean one, in the default closed loop: in lockstep a fault costs wall time only
  (on wall time that loop over that link is a benchmark: a CI run once gave 20 %);
- against --backend sim (lockstep, the same seed, the same 2 ms command delay) the run
  differs only by what the frames quantise: coil voltages to whole millivolts (the Hall
  counts are the simulator's own quantised angles, the gyro and accelerometer counts feed
  nothing in this gait, the odometry is float32). Each run's own commands replayed through
  the simulator core give its joint states bit for bit, the board's rounded to millivolts.
  The tolerances are pinned to the measured difference, no retry.

Wall time (the default, as with the fish): 1 % corrupted bytes plus an unplug keep the graph
swimming and publish no corrupt frame. How much a wall-time run differs from run to run is
a benchmark (bench/bench_board_closed_loop.py prints the spread), not a test.

The comparisons with the simulator run the joint controllers in open loop: they compare the
plant path (bridge, board, link), which a closed loop would correct, and so hide.
"""

import csv
import glob
import math
import os
import subprocess
import threading
import time

from conftest import by_topic, next_domain, ROOT, same_messages, TUNA, tuna
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from tuna_sim.emulator import control

DURATION = 6.0
FREQ = 3.0
RES = 2.0 * math.pi / 4096
EXCLUDED = {'/diagnostics', '/rosout'}   # they carry wall times
RATE_100 = ['/clock', '/tuna/joint_states', '/tuna/imu', '/tuna/odom'] + [
    f'/tuna/joint{i}/{kind}' for i in (1, 2, 3) for kind in ('reference', 'coil_command')]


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


def swim(js, od, t0, window=2.0):
    """Amplitudes (rad, least-squares fit at the gait frequency) and mean speed (m/s) over
    [t0, t0 + window) of the joint states' and odometry's stamps."""
    t = js[:, 0]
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


# The emulator with the board it ran before the firmware core took over: the Python board,
# kept as the test oracle src/tuna_sim/test/board_oracle.py.
ORACLE_EMULATOR = [
    os.path.join(ROOT, 'scripts', 'with-env'), 'python', '-c',
    'import sys; sys.path.insert(0, sys.argv.pop(1)); import board_oracle; '
    'import tuna_sim.emulator as e; e.Board = board_oracle.PythonBoardOracle; '
    'sys.exit(e.main(sys.argv[1:]))', os.path.join(ROOT, 'src', 'tuna_sim', 'test')]


class Emulator:
    def __init__(self, folder, *args, command=(TUNA, 'emulator')):
        self.link = os.path.join(folder, 'tty-fish')
        self.ctl = self.link + '.ctl'
        self.log = os.path.join(folder, 'telemetry.csv')
        self.proc = subprocess.Popen([*command, '--link', self.link, '--telemetry-log',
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


def run_hbridge(runs_dir, name, emu, *extra, during=None, duration=DURATION,
                mode='open_loop'):
    args = ('run', '--backend', 'hbridge', '--port', emu.link, '--duration', duration,
            '--controller-mode', mode, *extra,
            '--name', name, '--runs-dir', runs_dir, '--domain-id', next_domain(), '--no-status')
    th = threading.Thread(target=during) if during else None
    if th:
        th.start()
    try:
        p = tuna(*args, timeout=180)
    finally:
        if th:
            th.join()
    return p, os.path.join(runs_dir, name)


def run_lockstep_board(runs_dir, folder, name, *emulator_args, during=None,
                       duration=DURATION, mode='open_loop', command=(TUNA, 'emulator')):
    """One lockstep run against a fresh emulator (board time starts at 0 at its boot)."""
    os.makedirs(folder, exist_ok=True)
    emu = Emulator(folder, '--timing', 'lockstep', '--seed', 0, *emulator_args,
                   command=command)
    try:
        _, run_dir = run_hbridge(runs_dir, name, emu, '--timing', 'lockstep',
                                 during=(lambda: during(emu)) if during else None,
                                 duration=duration, mode=mode)
        status = control(emu.ctl, 'status')
    finally:
        emu.stop()
    return run_dir, status


@pytest.fixture(scope='module')
def sim_run(runs_dir):
    tuna('run', '--duration', DURATION, '--controller-mode', 'open_loop', '--name', 'cmp-sim',
         '--runs-dir', runs_dir, '--domain-id', next_domain(), '--no-status', timeout=180)
    return os.path.join(runs_dir, 'cmp-sim')


@pytest.fixture(scope='module')
def lockstep_runs(runs_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp('emu')
    return [run_lockstep_board(runs_dir, str(folder / f'e{k}'), f'cmp-hbridge{k}')
            for k in range(2)]


def test_lockstep_hbridge_runs_record_the_same_bytes(lockstep_runs):
    (first_dir, st0), (second_dir, st1) = lockstep_runs
    first, second = by_topic(first_dir), by_topic(second_dir)
    assert set(first) == set(second)
    padding = {}
    for topic in set(first) - EXCLUDED:
        assert same_messages(first[topic], second[topic], topic, padding), f'{topic} differs'
    # 6 s at 100 Hz of board time: steps 0..600, each once; the board took 600 answers.
    for topic in RATE_100 + ['/tf']:
        assert len(first[topic]) == 601, (topic, len(first[topic]))
    assert st0['steps'] == st1['steps'] == 600 and st0['t'] == DURATION
    js, od, _, diag = load(first_dir)
    assert [round(t * 1e9) for t in od[:, 0]] == [k * 10_000_000 for k in range(601)]
    assert np.array_equal(js[:, 0], od[:, 0])
    # A clean link: nothing lost, no answer that the board could not use.
    assert diag['timing'] == 'lockstep' and int(diag['late_commands']) == 0
    assert int(diag['bad_crc']) == int(diag['lost_frames']) == int(diag['stale_steps']) == 0
    assert st0['stale_steps'] == 0 and st0['rx']['bad_crc'] == 0
    print(f'\nlockstep hbridge: 2 runs, every topic but {sorted(EXCLUDED)} the same (equal '
          f'only field for field, padding aside: {padding or "none"}); the board resent '
          f'{st0["resends"]} / {st1["resends"]} telemetry frames (waiting for the start and '
          f'after the end), the bridge answered {diag["answer_resends"]} repeats')


def test_the_firmware_core_records_what_the_python_board_recorded(
        runs_dir, tmp_path, lockstep_runs):
    """The emulator's board is the firmware core (docs/firmware.md); the same lockstep run
    against the Python board it replaced (the test oracle) records the same bytes on every
    topic but /diagnostics and /rosout: moving the board logic into the core moved nothing."""
    core_dir, st_core = lockstep_runs[0]
    oracle_dir, st = run_lockstep_board(runs_dir, str(tmp_path / 'oracle'), 'cmp-oracle',
                                        command=ORACLE_EMULATOR)
    core, oracle = by_topic(core_dir), by_topic(oracle_dir)
    assert set(core) == set(oracle)
    padding = {}
    for topic in set(core) - EXCLUDED:
        assert same_messages(core[topic], oracle[topic], topic, padding), f'{topic} differs'
    assert st['steps'] == st_core['steps'] == 600
    assert (st['board'], st_core['board']) == ('python oracle', 'firmware')
    print(f'\nfirmware core vs Python board (oracle), lockstep: every topic but '
          f'{sorted(EXCLUDED)} the same (field for field only: {padding or "none"})')


def test_lockstep_hbridge_swims_like_the_lockstep_simulator(sim_run, lockstep_runs):
    """Sample by sample against the simulator: the same joint angles until a millivolt of
    command quantisation first tips a Hall count, and then within a few counts."""
    hb_dir, _ = lockstep_runs[0]
    js_s, od_s, topics_s, _ = load(sim_run)
    js_h, od_h, topics_h, _ = load(hb_dir)
    # /clock too: the board's time; and the bridge's lifecycle transitions.
    assert topics_h - topics_s == {'/tuna/hbridge/transition_event'} and topics_s < topics_h
    assert np.array_equal(js_s[:, 0], js_h[:, 0]) and len(js_s) == 601
    counts = np.rint(np.abs(js_h[:, 1:] - js_s[:, 1:]) / RES).astype(int)
    first = int(np.argmax(counts.max(axis=1) > 0))
    same_rows = float(np.mean(counts.max(axis=1) == 0))
    a_s, v_s = swim(js_s, od_s, 3.5)
    a_h, v_h = swim(js_h, od_h, 3.5)
    pos = float(np.max(np.hypot(*(od_h[:, 1:] - od_s[:, 1:]).T)))
    print(f'\nhbridge vs sim, lockstep, open loop: first Hall count apart at t = '
          f'{js_s[first, 0]:.2f} s; {100 * same_rows:.1f} % of the samples identical; at most '
          f'{counts.max()} counts ({counts.max() * RES * 1e3:.2f} mrad) apart, mean '
          f'{counts.mean():.3f}; amplitudes over 3.5-5.5 s sim {np.round(a_s, 5)} hbridge '
          f'{np.round(a_h, 5)} (ratio - 1: {np.round(a_h / a_s - 1, 6)}); speed sim '
          f'{v_s:.6f} hbridge {v_h:.6f} m/s (ratio - 1: {v_h / v_s - 1:+.2e}); head position '
          f'at most {pos * 1e6:.1f} um apart')
    # Both runs are deterministic, so the difference is one figure (docs/status.md): from
    # t = 0.37 s on 80 % of the samples identical, the others one count (1.5 mrad) apart
    # (0.070 counts on average), amplitudes within 1.2e-4, speed 3e-5, the head 75 um. The
    # bounds leave about four times that: a change of the plant path shows (1 ms more command
    # delay moves the amplitudes by 1-3 %), a change elsewhere in the graph's numbers too.
    assert counts.max() <= 2 and counts.mean() < 0.3
    assert np.all(np.abs(a_h / a_s - 1.0) < 5e-4), (a_s, a_h)
    assert abs(v_h / v_s - 1.0) < 2e-4, (v_s, v_h)
    assert pos < 5e-4


def _replay(run_dir, millivolts):
    """The run's recorded coil commands stepped through a fresh simulator as the simulator
    node steps (step_command, the 2 ms delay, sensors read once per step), the voltages as
    recorded or as a frame carries them (whole millivolts): the number of steps whose joint
    state differs from the recorded one, and the first."""
    from tuna_sim.params import FishParams
    from tuna_sim.simulator import FishSimulator
    js, cmds = {}, {}
    with open(glob.glob(os.path.join(run_dir, '*.mcap'))[0], 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, ch, _, m in reader.iter_decoded_messages():
            t = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec \
                if hasattr(m, 'header') else None
            if ch.topic == '/tuna/joint_states':
                js[t] = list(m.position)
            elif ch.topic.endswith('/coil_command'):
                cmds.setdefault(t, {})[m.joint_index] = m
    sim = FishSimulator(FishParams(), joints='em', env='water', seed=0, dt=0.001)
    reading, differ = sim.read_sensors(), []
    for k in range(int(DURATION * 100)):
        t = k * 10_000_000
        if [float(a) for a in reading.joint_angles] != js[t]:
            differ.append(k)
        v = [c.voltage if c.enable else 0.0 for c in (cmds[t][j] for j in (1, 2, 3))]
        if millivolts:
            v = [int(round(x * 1000.0)) * 1e-3 for x in v]
        sim.step_command(0.01, v, 'cruise', 0.002)
        reading = sim.read_sensors()
    return len(differ), (differ[0] if differ else None)


def test_the_difference_from_the_simulator_is_the_millivolts(sim_run, lockstep_runs):
    """What explains the difference: each run's own coil commands, stepped through the
    simulator core, give its joint states bit for bit, the board's as whole millivolts (the
    COIL/STEP frame), the simulator's as they are; the rounding alone first moves a Hall
    count at step 37, where the runs part."""
    hb_dir, _ = lockstep_runs[0]
    assert _replay(hb_dir, millivolts=True) == (0, None)
    assert _replay(sim_run, millivolts=False) == (0, None)
    n, first = _replay(hb_dir, millivolts=False)
    print(f'\nthe commands of the board run unrounded: {n} of 600 steps differ, the first '
          f'{first}')
    assert n > 0 and first == 37


def test_lockstep_link_faults_cost_wall_time_only(runs_dir, tmp_path):
    """The default closed loop, 1 % corrupted bytes and 2 % dropped chunks (both ways) and an
    unplug of 0.5 s: the run records what a clean run records, byte for byte. The resend
    timeout is 20 ms, so the two thirds of the steps that lose a frame cost little."""
    clean_dir, _ = run_lockstep_board(runs_dir, str(tmp_path / 'clean'), 'clean-closed',
                                      duration=3.0, mode='closed_loop')
    events = {}

    def unplug_later(emu):
        end = time.monotonic() + 60
        while time.monotonic() < end and control(emu.ctl, 'status')['t'] < 1.0:
            time.sleep(0.05)
        events['unplugged_at'] = control(emu.ctl, 'status')['t']
        control(emu.ctl, 'unplug 0.5')

    run_dir, st = run_lockstep_board(runs_dir, str(tmp_path / 'lossy'), 'lossy-closed',
                                     '--fault-rate', 0.01, '--drop-rate', 0.02,
                                     '--resend-timeout', 0.02, during=unplug_later,
                                     duration=3.0, mode='closed_loop')
    clean, lossy = by_topic(clean_dir), by_topic(run_dir)
    padding = {}
    _, _, _, diag = load(run_dir)
    print(f'\nlockstep with faults: {st["bytes_corrupted"]} bytes corrupted, '
          f'{st["chunks_dropped"]} chunks dropped, unplugged at board time '
          f'{events.get("unplugged_at")} s; the board resent {st["resends"]} telemetry '
          f'frames, dropped {st["rx"]["bad_crc"]} bad answers and {st["stale_steps"]} stale '
          f'ones; the bridge saw {diag["step_repeats"]} repeats, sent '
          f'{diag["answer_resends"]} answers again, reconnected {diag["reconnects"]} times')
    assert st['bytes_corrupted'] > 0 and st['chunks_dropped'] > 0 and st['unplugs'] == 1
    assert st['resends'] > 0 and int(diag['reconnects']) >= 1
    assert set(lossy) == set(clean)
    for topic in set(lossy) - EXCLUDED:
        assert same_messages(lossy[topic], clean[topic], topic, padding), f'{topic} differs'
    for topic in RATE_100:
        assert len(lossy[topic]) == 301, (topic, len(lossy[topic]))
    print(f'the same as the clean run (equal only field for field: {padding or "none"})')


def test_corrupt_bytes_and_unplug_keep_the_graph_swimming(sim_run, runs_dir, tmp_path):
    """Wall time, as with the fish."""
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
          f'{len(js)} of {status["telemetry_sent"]} telemetry frames; emulator lag at most '
          f'{status["max_lag_s"]:.3f} s')
    # Wall time: no /clock, board stamps that increase.
    assert '/clock' not in topics and diag['timing'] == 'realtime'
    assert np.all(np.diff(js[:, 0]) > 0), 'board stamps must increase'
    assert status['bytes_corrupted'] > 100 and status['unplugs'] == 1
    assert int(diag['bad_crc']) + int(diag['bad_length']) + int(diag['bad_version']) > 50
    assert int(diag['seq_gaps']) > 0 and int(diag['reconnects']) >= 1
    # The unplug was a fault: the bridge disarmed, and armed again once the board was back.
    print(f'disarms {diag["disarms"]}, rearms {diag["rearms"]}, last fault: '
          f'{diag["last_fault"]}')
    assert int(diag['disarms']) >= 1 and int(diag['rearms']) == int(diag['disarms'])
    # No corrupt frame published: every joint state is one the board sent, bit for bit.
    with open(emu.log) as f:
        sent = {(int(r['hall1']), int(r['hall2']), int(r['hall3'])) for r in csv.DictReader(f)}
    counts = {tuple(int(round(q / RES)) + 2048 for q in row[1:]) for row in js}
    assert counts <= sent, counts - sent
    # Still swimming after the replug: 3.5-5.5 s after the joints started to move, against
    # the simulator's 3.5-5.5 s (on wall time the cpg starts before the launcher's window).
    a_s, v_s = swim(*load(sim_run)[:2], 3.5)
    moving = np.any(np.abs(js[:, 1:]) > 0.02, axis=1)
    a_f, v_f = swim(js, od, js[np.argmax(moving), 0] + 3.5)
    print(f'after replug, with 1 % corruption: amplitudes {np.round(a_f, 4)} '
          f'(sim {np.round(a_s, 4)}), speed {v_f:.4f} (sim {v_s:.4f}) m/s')
    # Swimming, not how well: on wall time the figure depends on the machine's load (two
    # thirds of the telemetry lost, the emulator up to 0.7 s behind the wall clock at a load
    # average of 10 gave 0.62-0.90 of the amplitudes and 0.41 of the speed);
    # bench/bench_board_closed_loop.py --fault-rate 0.01 measures it.
    assert np.all(a_f > 0.5 * a_s) and v_f > 0.25 * v_s
