"""The whole graph through the launcher: real rclpy processes, Fast DDS, real MCAP files."""

import os
import signal
import subprocess
import time

from conftest import (by_topic, next_domain, RECORDER, replay_recorded, ROOT, same_messages,
                      tuna)
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores
import yaml


def read_ros2_messages(path):
    """Decoded messages with mcap-ros2-support, an independent reader."""
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, ros_msg in reader.iter_decoded_messages():
            yield channel, message, ros_msg


GRAPH_TOPICS = ['/clock', '/tuna/joint_states', '/tuna/imu', '/tuna/odom',
                '/tuna/gait_command'] + [
    f'/tuna/joint{i}/{kind}' for i in (1, 2, 3)
    for kind in ('reference', 'coil_command', 'swing_estimate')]
TALKER = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'talker.py')
RATE_100 = ['/clock', '/tuna/joint_states', '/tuna/imu', '/tuna/odom'] + [
    f'/tuna/joint{i}/{kind}' for i in (1, 2, 3) for kind in ('reference', 'coil_command')]


def test_run_leaves_a_complete_run_folder(default_run):
    p, run_dir = default_run
    assert 'tuna run summary' in p.stdout
    assert 'mean speed' in p.stdout
    for f in ('base.mcap', 'metadata.yaml', 'config.yaml', 'params.yaml', 'summary.txt',
              'summary.yaml'):
        assert os.path.isfile(os.path.join(run_dir, f)), f
    logs = os.listdir(os.path.join(run_dir, 'logs'))
    for node in ('sim', 'cpg', 'joint1_controller', 'joint2_controller', 'joint3_controller',
                 'recorder'):
        assert f'{node}.log' in logs
    cfg = yaml.safe_load(open(os.path.join(run_dir, 'config.yaml')))
    assert cfg['duration'] == 3.0 and cfg['name'] == 'base'
    # The simulator's speed in the graph, from its final status in the recording: lockstep is
    # bound by the messaging, so the physics alone runs faster than the graph.
    s = yaml.safe_load(open(os.path.join(run_dir, 'summary.yaml')))
    assert 0.0 < s['sim_real_time_factor'] < s['sim_physics_real_time_factor']
    assert 'simulator speed' in p.stdout


def test_recording_opens_with_rosbags_at_expected_rates(default_run):
    _, run_dir = default_run
    store = get_typestore(Stores.ROS2_JAZZY)
    counts = {}
    stamps = {}
    with RosbagsReader(run_dir) as bag:
        topics = {c.topic: c for c in bag.connections}
        for t in GRAPH_TOPICS:
            assert t in topics, f'{t} missing from the recording'
        for conn, log_time, raw in bag.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == '/tuna/odom':
                msg = store.deserialize_cdr(raw, conn.msgtype)
                stamps.setdefault(conn.topic, []).append(
                    msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    # 3 s at 100 Hz of simulated time: steps 0..300, each once, each answered once; lockstep
    # loses nothing and repeats nothing. /tf: one message per step (the state publisher).
    for t in RATE_100 + ['/tf']:
        assert counts[t] == 301, (t, counts[t])
    odom_ns = [round(t * 1e9) for t in stamps['/tuna/odom']]
    assert odom_ns == [k * 10_000_000 for k in range(301)]


def test_recording_opens_with_mcap_ros2_support(default_run):
    _, run_dir = default_run
    seen = {}
    for m in read_ros2_messages(os.path.join(run_dir, 'base.mcap')):
        seen.setdefault(m[0].topic, m)
    assert set(GRAPH_TOPICS) <= set(seen)
    js = seen['/tuna/joint_states'][2]
    assert list(js.name) == ['joint1', 'joint2', 'joint3']
    assert seen['/tuna/odom'][2].child_frame_id == 'base_link'
    gait = seen['/tuna/gait_command'][2]
    assert abs(gait.frequency - 3.0) < 1e-12 and list(gait.amplitude) == [0.26, 0.26, 0.12]
    ch = seen['/clock'][0]
    assert ch.message_encoding == 'cdr' and 'offered_qos_profiles' in ch.metadata


def test_info_describes_the_recording(default_run):
    _, run_dir = default_run
    p = tuna('info', run_dir)
    assert 'Closed:           yes' in p.stdout
    assert '/tuna/joint_states' in p.stdout and 'sensor_msgs/msg/JointState' in p.stdout


def _mcap_by_topic(path):
    out = {}
    for channel, message, _ in read_ros2_messages(path):
        out.setdefault(channel.topic, []).append(bytes(message.data))
    return out


def test_record_replay_record_round_trip(default_run, tmp_path):
    _, run_dir = default_run
    domain = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = tmp_path / 'again' / 'again.mcap'
    p = replay_recorded(os.path.join(run_dir, 'base.mcap'), out, '--rate', 2, env=env)
    assert 'replayed' in p.stdout
    first = _mcap_by_topic(os.path.join(run_dir, 'base.mcap'))
    second = _mcap_by_topic(str(out))
    for topic in GRAPH_TOPICS:
        assert second.get(topic) == first[topic], f'{topic} differs after replay'


def test_launcher_names_a_crashed_node(runs_dir):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    proc = subprocess.Popen(
        [os.path.join(ROOT, 'tuna'), 'run', '--duration', '60', '--timing', 'realtime',
         '--name', 'crash', '--runs-dir', str(runs_dir), '--no-status'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    run_dir = os.path.join(runs_dir, 'crash')
    deadline = time.time() + 90
    pid = None
    while time.time() < deadline and pid is None:
        time.sleep(0.5)
        pgrep = subprocess.run(['pgrep', '-f', f'__node:=cpg.*{run_dir}'],
                               capture_output=True, text=True)
        # Wait until the run is going (simulated time advances) before the crash.
        if pgrep.stdout.strip() and os.path.exists(os.path.join(run_dir, 'crash.mcap')):
            time.sleep(3.0)
            pid = int(pgrep.stdout.split()[0])
    assert pid, 'the cpg process never appeared'
    os.kill(pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert 'node cpg exited' in err
    assert os.path.join(run_dir, 'logs', 'cpg.log') in err
    # The recorder still closed its file cleanly: the run is readable.
    assert tuna('info', run_dir).stdout.count('Closed:           yes') == 1


@pytest.mark.parametrize('content', [None, b'', b'not an mcap file at all', 'truncated'])
@pytest.mark.parametrize('command', ['info', 'replay'])
def test_bad_recordings_get_one_line_errors(tmp_path, default_run, content, command):
    path = tmp_path / 'bad.mcap'
    if content == 'truncated':
        data = open(os.path.join(default_run[1], 'base.mcap'), 'rb').read()
        path.write_bytes(data[:20])
    elif content is not None:
        path.write_bytes(content)
    p = tuna(command, path, check=False, timeout=60)
    assert p.returncode != 0
    assert p.stderr.startswith('error: ') and p.stderr.count('\n') == 1, p.stderr
    assert 'Traceback' not in p.stderr


def test_recording_survives_a_killed_recorder(tmp_path):
    """SIGKILL the recorder: all but at most the last second is readable; info says so."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    out = tmp_path / 'killed' / 'killed.mcap'
    talker = subprocess.Popen([os.path.join(ROOT, 'scripts', 'with-env'), 'python', TALKER],
                              env=env, stdout=subprocess.PIPE, text=True)
    rec = subprocess.Popen([os.path.join(ROOT, 'scripts', 'with-env'), RECORDER, '--ros-args',
                            '-p', f'output:={out}'], env=env)
    try:
        deadline = time.time() + 30
        while time.time() < deadline and not (out.exists() and out.stat().st_size > 20000):
            time.sleep(0.1)
        time.sleep(2.0)
        kill_ns = time.time_ns()
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        talker.send_signal(signal.SIGINT)
        talker.wait(timeout=10)
    msgs = [m for m in read_all_tolerant(out) if m.topic == '/tuna/test/counter']
    assert len(msgs) > 100
    assert kill_ns - msgs[-1].log_time_ns < 1_000_000_000
    p = tuna('info', out)
    assert 'NO: the file was not closed' in p.stdout


def read_all_tolerant(path):
    from tuna_bringup.bagfile import RecordingReader
    return list(RecordingReader(str(path)).messages())


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['ctrlc', 'sigterm'])
def test_ctrl_c_and_sigterm_stop_cleanly_and_keep_the_recording(runs_dir, signum):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    name = signal.Signals(signum).name.lower()
    run_dir = os.path.join(runs_dir, name)
    proc = subprocess.Popen(
        [os.path.join(ROOT, 'tuna'), 'run', '--duration', '60', '--timing', 'realtime',
         '--name', name, '--runs-dir', str(runs_dir), '--no-status'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 90
    while time.time() < deadline and not os.path.exists(os.path.join(run_dir, f'{name}.mcap')):
        time.sleep(0.2)
    time.sleep(4.0)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)
    # The shell's convention: 128 + the signal (130 after Ctrl-C, 143 after SIGTERM).
    assert proc.returncode == 128 + signum, err
    assert f'interrupted ({signal.Signals(signum).name})' in err and 'tuna run summary' in out
    assert 'Traceback' not in err, err
    info = tuna('info', run_dir).stdout
    assert 'Closed:           yes' in info
    left = subprocess.run(['pgrep', '-f', f'params-file {run_dir}'], capture_output=True)
    assert left.stdout == b'', 'nodes left running after Ctrl-C'


# Runs compared with the default one: a lost first sample showed in about one run in five
# before the streams were transient local (issue 13 item 7); bench/bench_lockstep_start.py
# runs twenty.
REPEATS = 3


def test_lockstep_runs_with_the_same_seed_record_the_same_bytes(default_run, runs_dir):
    first = _mcap_by_topic(os.path.join(default_run[1], 'base.mcap'))
    for k in range(REPEATS):
        name = f'again{k}'
        tuna('run', '--duration', 3, '--name', name, '--runs-dir', runs_dir,
             '--domain-id', next_domain(), '--no-status')
        second = _mcap_by_topic(os.path.join(runs_dir, name, f'{name}.mcap'))
        assert set(first) == set(second)
        # Every topic, /tf and markers too; only the two that carry wall times are not.
        for topic in set(first) - {'/diagnostics', '/rosout'}:
            assert first[topic] == second[topic], f'{topic} differs in run {k + 2}'
        assert set(GRAPH_TOPICS) <= set(first)
        # No step waited for an answer: nothing was lost on the way.
        sim_log = open(os.path.join(runs_dir, name, 'logs', 'sim.log')).read()
        assert 'unanswered' not in sim_log, sim_log[-2000:]


def test_a_composed_graph_records_what_separate_processes_do(default_run, runs_dir, tmp_path):
    """compose: true runs every node but the recorder (and the view) in one process on one
    executor: the same graph, so the same bytes on every topic."""
    first = by_topic(default_run[1])
    cfg = tmp_path / 'compose.yaml'
    cfg.write_text('compose: true\n')
    tuna('run', '--config', cfg, '--duration', 3, '--name', 'composed', '--runs-dir', runs_dir,
         '--domain-id', next_domain(), '--no-status')
    run_dir = os.path.join(runs_dir, 'composed')
    assert sorted(os.listdir(os.path.join(run_dir, 'logs'))) == ['graph.log', 'recorder.log']
    second = by_topic(run_dir)
    assert set(first) == set(second)
    # Byte for byte but the markers' CDR padding (memory the middleware does not clear, laid
    # out otherwise in one process): those field for field.
    padding = {}
    for topic in set(first) - {'/diagnostics', '/rosout'}:
        assert same_messages(first[topic], second[topic], topic, padding), \
            f'{topic} differs when composed'
    assert set(padding) <= {'/tuna/markers'}, padding


def test_replay_selects_topics_and_a_time_window(default_run, tmp_path):
    _, run_dir = default_run
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    out = tmp_path / 'part' / 'part.mcap'
    replay_recorded(run_dir, out, '--topics', '/tuna/odom', '--start', 1.0, '--end', 2.0,
                    '--rate', 2, env=env)
    got = _mcap_by_topic(str(out))
    assert set(got) >= {'/tuna/odom', '/clock'}
    assert not any(t.startswith('/tuna/joint') for t in got)
    # Exactly the recorded odometry whose log time lies in [first + 1 s, first + 2 s], in order,
    # selected here with mcap's own reader (not the replay's), and /clock generated from the
    # recorded time.
    with open(os.path.join(run_dir, 'base.mcap'), 'rb') as f:
        reader = make_reader(f)
        first = reader.get_summary().statistics.message_start_time
        window = [bytes(m.data) for _, ch, m in reader.iter_messages(topics=['/tuna/odom'])
                  if first + 1_000_000_000 <= m.log_time <= first + 2_000_000_000]
    # About 1 s of 100 Hz: log time is the recorder's receive time on its ROS clock, which
    # several samples can share when /clock reaches it late (measured 65-101 in one window,
    # 65 on a loaded CI machine); the selection itself is checked exactly below.
    assert 30 <= len(window) <= 130
    assert got['/tuna/odom'] == window
    assert len(got['/clock']) >= 90


def test_invalid_run_flags_are_refused_before_anything_starts(runs_dir):
    p = tuna('run', '--amplitudes', '0.5,0.5,0.1', '--offsets', '0.2,0,0', '--frequency',
             'nan', '--name', 'refused', '--runs-dir', runs_dir, check=False, timeout=60)
    assert p.returncode == 2
    assert 'joint 1' in p.stderr and 'gait.frequency' in p.stderr
    assert not os.path.exists(os.path.join(runs_dir, 'refused'))
    # Values only a node checks (its parameter ranges): refused from the nodes' own tables,
    # every reason, before a process starts (they used to start the graph, then a node died).
    p = tuna('run', '--bus-voltage', '0.5', '--amplitudes', '0.1,0.1,0.1,0.1', '--name',
             'refused2', '--runs-dir', runs_dir, check=False, timeout=60)
    assert p.returncode == 2, p.stderr
    assert "sim.bus_voltage: the sim node's bus_voltage = 0.5 is outside [1, 48] V" in p.stderr
    assert "the joint_controller node's bus_voltage = 0.5" in p.stderr
    assert "the sim node's n_joints = 4 is outside [3, 3]" in p.stderr
    assert not os.path.exists(os.path.join(runs_dir, 'refused2'))


def test_passive_fin_option_reaches_the_simulator(runs_dir):
    """`tuna run --fin passive`: the sim node builds the fin joint and reports its angle on
    /diagnostics; joint_states keeps the three actuated joints."""
    tuna('run', '--duration', 2, '--fin', 'passive', '--name', 'fin', '--runs-dir', runs_dir,
         '--domain-id', next_domain(), '--no-status')
    run_dir = os.path.join(runs_dir, 'fin')
    with open(os.path.join(run_dir, 'params.yaml')) as f:
        assert 'passive' in f.read()
    fin_angles = []
    names = set()
    for channel, _, msg in read_ros2_messages(os.path.join(run_dir, 'fin.mcap')):
        if channel.topic == '/tuna/joint_states':
            names.add(tuple(msg.name))
        elif channel.topic == '/diagnostics':
            for status in msg.status:
                for kv in status.values:
                    if kv.key == 'fin_angle_rad':
                        fin_angles.append(float(kv.value))
    assert names and all(len(n) == 3 for n in names)
    assert fin_angles and max(abs(a) for a in fin_angles) > 0.01


def test_ideal_joints_follow_the_cpg_through_the_graph(runs_dir):
    """`tuna run --joints ideal`: the simulator takes the CPG references (no coil commands)
    and the joints follow the commanded gait exactly; the fish swims."""
    tuna('run', '--duration', 4, '--joints', 'ideal', '--name', 'ideal', '--runs-dir',
         runs_dir, '--domain-id', next_domain(), '--no-status')
    s = yaml.safe_load(open(os.path.join(runs_dir, 'ideal', 'summary.yaml')))
    assert s['sim_duration_s'] == 4.0
    for j in s['joints']:
        assert abs(j['amplitude'] - j['amplitude_cmd']) < 0.005 * j['amplitude_cmd']
        if 'phase_lag_pi' in j:
            assert abs(j['phase_lag_pi'] - j['phase_lag_cmd_pi']) < 0.005
    assert s['mean_speed_mps'] > 0.1


def test_air_pivot_and_bus_voltage_reach_the_simulator(runs_dir):
    """`tuna run --env air-pivot --bus-voltage 35`: the fish turns on its pivot but does not
    swim away (in water it covers ~0.3 m in 2 s); the sim node got both options and the cpg
    node the corrector prior for air."""
    tuna('run', '--duration', 2, '--env', 'air-pivot', '--bus-voltage', 35, '--name', 'pivot',
         '--runs-dir', runs_dir, '--domain-id', next_domain(), '--no-status')
    run_dir = os.path.join(runs_dir, 'pivot')
    params = yaml.safe_load(open(os.path.join(run_dir, 'params.yaml')))
    sim = params['/tuna/sim']['ros__parameters']
    assert sim['env'] == 'air-pivot' and sim['bus_voltage'] == 35.0
    # The gait corrector starts from the prior identified in air.
    assert params['/tuna/cpg']['ros__parameters']['correction_prior_env'] == 'air-pivot'
    s = yaml.safe_load(open(os.path.join(run_dir, 'summary.yaml')))
    assert s['distance_m'] < 0.03
    assert all(j['amplitude'] > 0.05 for j in s['joints'])
