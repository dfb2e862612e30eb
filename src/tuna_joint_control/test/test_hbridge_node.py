"""The bridge node as a real process against the emulator through a pty, driven by rclpy.

Safety: NaN and oversized commands never reach the coils, the bridge switches the coils off
when commands stop, and a stalled (SIGSTOPped) bridge gets the coils cut by the board itself.
Handshake: a board that speaks protocol v1 is refused in one line; the diagnostics carry the
handshake state and the sequence counters.
"""

import math
import os
import signal
import subprocess
import sys
import time
import tty

import pytest

import rclpy  # noqa: E402 (a missing rclpy is a failure, not a skip)
from rclpy.node import Node  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from tuna_common import qos  # noqa: E402
from tuna_joint_control import protocol as p  # noqa: E402
from tuna_msgs.msg import CoilCommand  # noqa: E402
from tuna_sim.emulator import control  # noqa: E402

DOMAIN = 150 + os.getpid() % 40


def _wait(pred, timeout, node=None, what=''):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if node is not None:
            rclpy.spin_once(node, timeout_sec=0.01)
        else:
            time.sleep(0.01)
        if pred():
            return
    raise AssertionError(f'timed out waiting for {what}')


@pytest.fixture
def rig(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    link = str(tmp_path / 'tty')
    emu = subprocess.Popen([sys.executable, '-m', 'tuna_sim.emulator', '--link', link],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        _wait(lambda: os.path.exists(link + '.ctl'), 30, what='the emulator')
    except AssertionError:
        emu.kill()   # not left running after a failed start
        emu.wait()
        raise
    bridge = subprocess.Popen(
        [sys.executable, '-m', 'tuna_joint_control.hbridge_node', '--ros-args',
         '-r', '__ns:=/tuna', '-p', f'port:={link}', '-p', 'max_voltage:=6.0',
         '-p', 'initial_state:=active', '-p', 'command_timeout:=0.05'],
        env=env, stdout=open(tmp_path / 'bridge.log', 'w'), stderr=subprocess.STDOUT)
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rclpy.init()
    node = Node('test_rig', namespace='/tuna')
    states = []
    node.create_subscription(JointState, 'joint_states', states.append, qos.SENSOR)
    diags = []
    node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: diags.extend({kv.key: kv.value for kv in s.values}
                               for s in m.status if s.name == '/tuna/hbridge'), qos.STATUS)
    node.diags = diags
    pubs = {i: node.create_publisher(CoilCommand, f'joint{i}/coil_command', qos.STREAM)
            for i in (1, 2, 3)}
    try:
        _wait(lambda: len(states) > 5, 30, node, 'joint states from the bridge')
        # Configured, the bridge publishes; armed (initial_state active) a moment later.
        _wait(lambda: diags and diags[-1]['armed'] == 'True', 30, node, 'the bridge to arm')
        yield node, pubs, states, link + '.ctl', bridge
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for proc in (bridge, emu):
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.terminate()
                proc.wait(timeout=10)


def _command(pubs, volts, enable=True):
    for i, v in zip((1, 2, 3), volts):
        pubs[i].publish(CoilCommand(joint_index=i, voltage=float(v), enable=enable))


def _drive(node, pubs, volts, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        _command(pubs, volts)
        rclpy.spin_once(node, timeout_sec=0.01)


def test_limits_nan_and_timeouts(rig):
    node, pubs, states, ctl, bridge = rig
    assert list(states[-1].name) == ['joint1', 'joint2', 'joint3']
    _drive(node, pubs, (3.0, math.nan, 100.0), 0.3)
    st = control(ctl, 'status')
    assert st['coils_enabled']
    assert st['applied_voltages'][0] == pytest.approx(3.0, abs=1e-3)
    assert st['applied_voltages'][1] == 0.0              # NaN: that coil off
    assert st['applied_voltages'][2] == pytest.approx(6.0, abs=1e-3)  # limited to 6 V
    assert st['voltage_limited'] == 0   # the bridge limited it; the board never saw > 6 V
    # Commands stop: the bridge switches the coils off after its 50 ms, before the board's
    # watchdog (100 ms, whose report would disarm it), and says so on /diagnostics.
    # Spin, not sleep: a status the bridge published in the first 0.1 s (no timeout yet) must
    # arrive now, not after n is taken (it made this test fail about once in seven runs).
    end = time.monotonic() + 0.4
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    st = control(ctl, 'status')
    assert not st['coils_enabled'] and st['applied_voltages'] == [0.0, 0.0, 0.0]
    n = len(node.diags)
    _wait(lambda: len(node.diags) > n, 3, node, 'diagnostics')
    d = node.diags[-1]
    assert int(d['command_timeouts']) >= 1 and int(d['commands_rejected']) >= 1
    assert int(d['commands_limited']) >= 1 and d['connected'] == 'True'
    assert d['handshake'] == 'ready' and d['protocol'] == str(p.VERSION)
    for key in ('seq_gaps', 'lost_frames', 'seq_duplicates', 'seq_stale', 'seq_resyncs'):
        assert d[key] == '0', (key, d[key])   # a clean link
    assert int(d['sessions']) == 1 and d['v1_frames'] == '0'


def test_stalled_bridge_gets_the_coils_cut_by_the_board(rig):
    node, pubs, states, ctl, bridge = rig
    _drive(node, pubs, (2.0, 2.0, 2.0), 0.3)
    assert control(ctl, 'status')['coils_enabled']
    bridge.send_signal(signal.SIGSTOP)
    try:
        _drive(node, pubs, (2.0, 2.0, 2.0), 0.3)   # the graph still commands
        st = control(ctl, 'status')
    finally:
        bridge.send_signal(signal.SIGCONT)
    assert not st['coils_enabled']
    t_cmd, t_trip = st['trips'][-1]
    print(f'board watchdog: coils cut {1e3 * (t_trip - t_cmd):.1f} ms after the last command')
    assert t_trip - t_cmd <= 0.100 + 0.0011
    # The bridge wakes up to the board's watchdog report: a fault, so it disarms itself and
    # says why; commanding again changes nothing until it is armed again.
    _wait(lambda: node.diags and node.diags[-1]['lifecycle'] == 'inactive', 10, node,
          'the bridge to disarm')
    assert 'watchdog' in node.diags[-1]['last_fault'] and node.diags[-1]['armed'] == 'False'
    n = len(states)
    _drive(node, pubs, (2.0, 2.0, 2.0), 0.5)
    assert not control(ctl, 'status')['coils_enabled'] and len(states) > n
    assert _transition(node, 'activate')
    _drive(node, pubs, (2.0, 2.0, 2.0), 0.5)
    assert control(ctl, 'status')['coils_enabled']


def _transition(node, label, timeout=15.0):
    """The bridge's lifecycle transition ``label`` through its change_state service."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    client = node.create_client(ChangeState, 'hbridge/change_state')
    assert client.wait_for_service(timeout_sec=timeout)
    fut = client.call_async(ChangeState.Request(transition=Transition(label=label)))
    rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout)
    node.destroy_client(client)
    return fut.done() and fut.result().success


def test_a_v1_board_is_refused_in_one_line(tmp_path):
    """A board that speaks protocol v1 (here: v1 telemetry at 100 Hz on a pty): the bridge
    prints one line naming both versions, exits with code 2 and never sends a coil command
    (nothing but its HELLO)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    os.set_blocking(master, False)
    link = str(tmp_path / 'tty')
    os.symlink(os.ttyname(slave), link)
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    bridge = subprocess.Popen(
        [sys.executable, '-m', 'tuna_joint_control.hbridge_node', '--ros-args',
         '-r', '__ns:=/tuna', '-p', f'port:={link}', '-p', 'initial_state:=inactive'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _, payload = p.encode_payload(p.Telemetry(0, (2048,) * 3, (0,) * 3, (0, 0, 16384),
                                              (0,) * 3, 13500, 0, 0))
    from_bridge = p.FrameParser()
    frames = []
    k = 0
    try:
        end = time.monotonic() + 30
        while bridge.poll() is None and time.monotonic() < end:
            try:
                os.write(master, p.encode_v1_frame(p.MSG_TELEMETRY, k, payload))
                k += 1
                frames += from_bridge.feed(os.read(master, 4096))
            except BlockingIOError:
                pass
            time.sleep(0.01)
        out = bridge.communicate(timeout=10)[0]
    finally:
        if bridge.poll() is None:
            bridge.kill()
            bridge.wait()
        os.close(master)
        os.close(slave)
    print(out)
    assert bridge.returncode == 2, out
    lines = [line for line in out.splitlines() if 'protocol v1' in line]
    assert lines == [f'error: {link}: the board speaks serial protocol v1, this bridge '
                     f'v{p.VERSION}: refused, no coil command sent (the board needs protocol '
                     f'v{p.VERSION} firmware; docs/protocol.md)'], out
    assert frames and {f.msg_id for f in frames} == {p.MSG_HELLO}


@pytest.mark.parametrize('board, bridge_timing', [('lockstep', 'realtime'),
                                                  ('realtime', 'lockstep')])
def test_a_board_of_the_other_timing_is_refused_in_one_line(tmp_path, board, bridge_timing):
    """The emulator in lockstep and a bridge on real time, or the other way round: the
    CONFIG_ACK's timing flag is not the bridge's, so it prints one line and exits with 2."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    link = str(tmp_path / 'tty')
    emu = subprocess.Popen([sys.executable, '-m', 'tuna_sim.emulator', '--link', link,
                            '--timing', board], env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.STDOUT)
    try:
        _wait(lambda: os.path.exists(link + '.ctl'), 30, what='the emulator')
        bridge = subprocess.run(
            [sys.executable, '-m', 'tuna_joint_control.hbridge_node', '--ros-args',
             '-r', '__ns:=/tuna', '-p', f'port:={link}', '-p', f'timing:={bridge_timing}',
             '-p', 'initial_state:=inactive'],
            env=env, capture_output=True, text=True, timeout=60)
        st = control(link + '.ctl', 'status')
    finally:
        emu.terminate()
        emu.wait(timeout=10)
    out = bridge.stdout + bridge.stderr
    assert bridge.returncode == 2, out
    lines = [line for line in out.splitlines() if line.startswith('error: ')]
    mine = 'in lockstep' if bridge_timing == 'lockstep' else 'on real time'
    assert len(lines) == 1 and f'this bridge {mine}: refused' in lines[0], out
    assert st['steps'] == 0 and st['timing'] == board   # board time never moved by a STEP
