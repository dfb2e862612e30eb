"""The live view: a real lockstep run with --view, watched by real WebSocket clients.

The clients speak the Foxglove WebSocket protocol (tuna_bringup.view_client, the `websockets`
library) and decode what they receive from CDR with rclpy and with mcap_ros2's decoder built
from the advertised schema alone, as Foxglove does.
"""

import asyncio
import math
import os
import socket
import subprocess

from conftest import next_domain, TUNA
from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic
import pytest
from rclpy.serialization import deserialize_message, serialize_message
import websockets

from sensor_msgs.msg import JointState
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from tuna_bringup.msgdefs import full_definition
from tuna_bringup.view_client import ViewClient
from tuna_msgs.msg import GaitCommand, JointReference

WATCHED = ['/tuna/joint_states', '/tuna/gait_command', '/tuna/robot_description', '/tf',
           '/tf_static', '/tuna/joint1/reference']


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def start_run(tmp_path, name, duration, port, *extra):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return subprocess.Popen(
        [TUNA, 'run', '--duration', str(duration), '--name', name, '--runs-dir', str(tmp_path),
         '--domain-id', str(next_domain()), '--no-status', '--view-port', str(port), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)


async def pump(client, got, topics):
    """Collect (log time, payload) per topic until the server goes; keep subscribing to
    ``topics`` as they are advertised."""
    try:
        while True:
            try:
                m = await client.recv(timeout=0.5)
            except asyncio.TimeoutError:
                m = None
            await client.subscribe_topics(topics)
            if m is not None:
                got.setdefault(m[0], []).append((m[1], m[2]))
    except websockets.ConnectionClosed:
        return


async def until(predicate, timeout, proc):
    for _ in range(int(timeout / 0.05)):
        if predicate():
            return True
        if proc.poll() is not None:
            return predicate()
        await asyncio.sleep(0.05)
    return False


def recorded(run_dir, name, topic):
    with open(os.path.join(run_dir, f'{name}.mcap'), 'rb') as f:
        return [bytes(m.data) for _, ch, m in make_reader(f).iter_messages() if ch.topic == topic]


def watching(proc, watch):
    """Run the client side, then let the run end (summary and all)."""
    try:
        result = asyncio.run(watch())
    except BaseException:
        proc.kill()
        raise
    finally:
        out = proc.communicate(timeout=300)[0]
    assert proc.returncode == 0, out
    return result


@pytest.fixture(scope='module')
def watched_run(tmp_path_factory):
    """A 4 s run at 2.5 Hz with --view; an early client sees it all, a late one joins."""
    tmp_path = tmp_path_factory.mktemp('view')
    port = free_port()
    proc = start_run(tmp_path, 'view', 4, port, '--view', '--frequency', '2.5')

    async def watch():
        url = f'ws://127.0.0.1:{port}'
        early = await ViewClient.connect(url, timeout=120)
        got = {}
        task = asyncio.create_task(pump(early, got, WATCHED))
        # Mid-run, after the gait command went out: a second client joins.
        assert await until(lambda: len(got.get('/tuna/joint_states', [])) > 100
                           and '/tuna/gait_command' in got, 120, proc), got.keys()
        late = await ViewClient.connect(url)
        late_got = {}
        late_task = asyncio.create_task(pump(late, late_got, ['/tuna/gait_command']))
        assert await until(lambda: '/tuna/gait_command' in late_got, 5, proc)
        # Read-only: the protocol refuses a client's publication.
        cid = await late.advertise('/tuna/gait_command', 'tuna_msgs/msg/GaitCommand')
        await late.publish(cid, serialize_message(GaitCommand(frequency=1.0)))
        await asyncio.gather(task, late_task)
        return early, got, late, late_got

    return watching(proc, watch) + (tmp_path / 'view',)


def test_a_foxglove_client_sees_the_run_and_a_late_one_gets_the_latched_topics(watched_run):
    early, got, late, late_got, run_dir = watched_run
    info = early.server_info
    assert not {'clientPublish', 'parameters', 'services'} & set(info['capabilities'])
    assert 'Server does not support clientPublish capability' in [
        m['message'] for m in late.control if m.get('op') == 'status']

    channels = {ch['topic']: ch for ch in early.channels.values()}
    js = channels['/tuna/joint_states']
    assert (js['encoding'], js['schemaEncoding'], js['schemaName']) == (
        'cdr', 'ros2msg', 'sensor_msgs/msg/JointState')
    assert js['schema'] == full_definition('sensor_msgs/msg/JointState')

    # Every step of the 4 s run (best effort: allow a few losses), decoded two ways.
    states = got['/tuna/joint_states']
    assert len(states) > 300, len(states)
    decode = generate_dynamic(js['schemaName'], js['schema'])[js['schemaName']]
    for log_time, payload in states[::50]:
        msg = deserialize_message(payload, JointState)
        assert list(msg.name) == ['joint1', 'joint2', 'joint3']
        assert all(abs(p) < 0.6 for p in msg.position)
        assert list(decode(payload).position) == list(msg.position)
        # Log time is ROS (simulated) time, the stamps' clock, when the view sent it on:
        # within a poll period or a few steps of the stamp.
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert abs(log_time - stamp) < 0.5e9
    times = [t for t, _ in states]
    assert times == sorted(times) and 3.9e9 <= times[-1] <= 4.01e9

    # The gait command as commanded, once to each client: the late one got it at once
    # (latched), the early one no duplicate.
    (gait_time, gait), = got['/tuna/gait_command']
    cmd = deserialize_message(gait, GaitCommand)
    assert cmd.frequency == 2.5 and list(cmd.amplitude) == [0.26, 0.26, 0.12]
    assert late_got['/tuna/gait_command'] == [(gait_time, gait)]
    # The refused publication never reached the graph.
    assert recorded(run_dir, 'view', '/tuna/gait_command') == [gait]

    if '/tuna/robot_description' in channels:
        (_, urdf), = got['/tuna/robot_description']
        assert '<robot' in deserialize_message(urdf, String).data
    if '/tf' in channels:
        tf = deserialize_message(got['/tf'][-1][1], TFMessage)
        assert tf.transforms and all(t.header.frame_id for t in tf.transforms)
    if '/tf_static' in channels:
        assert len(got['/tf_static']) >= 1


def test_a_replay_with_view_shows_the_recording(watched_run):
    """`tuna replay --view`: the recorded bytes, with the recorded (simulated) time."""
    run_dir = watched_run[-1]
    port = free_port()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=str(next_domain()))
    proc = subprocess.Popen([TUNA, 'replay', str(run_dir), '--view-port', str(port), '--rate',
                             '2', '--wait-for-subscribers', '20'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)

    async def watch():
        client = await ViewClient.connect(f'ws://127.0.0.1:{port}', timeout=120)
        got = {}
        await pump(client, got, ['/tuna/joint_states', '/tuna/gait_command'])
        return got

    got = watching(proc, watch)
    recorded_states = recorded(run_dir, 'view', '/tuna/joint_states')
    states = [p for _, p in got['/tuna/joint_states']]
    assert len(states) > 0.5 * len(recorded_states)
    assert set(states) <= set(recorded_states)
    assert [p for _, p in got['/tuna/gait_command']] == recorded(
        run_dir, 'view', '/tuna/gait_command')
    assert 3.5e9 < got['/tuna/joint_states'][-1][0] <= 4.01e9


def test_granted_capabilities_let_a_client_steer_the_gait(tmp_path):
    """allow: [client_publish, parameters]: a client publishes a gait command and sets a
    parameter of the cpg; an out-of-range set is refused by the node."""
    port = free_port()
    cfg = tmp_path / 'view.yaml'
    cfg.write_text('view:\n  allow: [client_publish, parameters]\n')
    proc = start_run(tmp_path, 'steer', 6, port, '--config', str(cfg))

    def sim_time(got):
        refs = got.get('/tuna/joint1/reference', [])
        return refs[-1][0] * 1e-9 if refs else 0.0

    async def watch():
        client = await ViewClient.connect(f'ws://127.0.0.1:{port}', timeout=120)
        got = {}
        task = asyncio.create_task(pump(client, got, ['/tuna/joint1/reference']))
        assert await until(lambda: sim_time(got) > 1.0, 120, proc)
        cid = await client.advertise('/tuna/gait_command', 'tuna_msgs/msg/GaitCommand')
        await client.publish(cid, serialize_message(GaitCommand(
            frequency=2.0, phase_lag=0.3 * math.pi, amplitude=[0.26, 0.26, 0.12],
            offset=[0.0, 0.0, 0.0])))
        assert await until(lambda: sim_time(got) > 3.0, 60, proc)
        await client.request({'op': 'setParameters', 'id': 'int', 'parameters': [
            {'name': '/tuna/cpg.frequency', 'value': 1}]})
        await client.request({'op': 'setParameters', 'id': 'high', 'parameters': [
            {'name': '/tuna/cpg.frequency', 'value': 9.5, 'type': 'float64'}]})
        await client.request({'op': 'getParameters', 'id': 'get',
                              'parameterNames': ['/tuna/cpg.frequency']})
        await task
        return client, got

    client, got = watching(proc, watch)
    assert {'clientPublish', 'parameters'} <= set(client.server_info['capabilities'])
    answers = {m['id']: m['parameters'] for m in client.control
               if m.get('op') == 'parameterValues'}
    # A whole number for a double parameter is taken as the double; 9.5 Hz is refused.
    assert answers['int'] == [{'name': '/tuna/cpg.frequency', 'value': 1.0, 'type': 'float64'}]
    assert answers['high'][0]['value'] == 1.0 and answers['get'][0]['value'] == 1.0

    gaits = [deserialize_message(m, GaitCommand)
             for m in recorded(tmp_path / 'steer', 'steer', '/tuna/gait_command')]
    assert [g.frequency for g in gaits] == [3.0, 2.0]   # the launcher's, then the client's
    freq = [(t * 1e-9, deserialize_message(p, JointReference).frequency)
            for t, p in got['/tuna/joint1/reference']]
    # The cpg follows each within its convergence time (0.5 s to 2 %).
    assert all(f == pytest.approx(3.0) for t, f in freq if t < 1.0)
    assert any(abs(f - 2.0) < 0.01 for t, f in freq if 2.5 < t < 3.0)
    assert abs(freq[-1][1] - 1.0) < 0.01
