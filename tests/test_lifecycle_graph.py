"""The H-bridge bridge's lifecycle as a person drives it: the board emulator on a pty, the
bridge as its own process (unconfigured, as the launcher starts it), a graph node that
commands every coil on at 100 Hz from the start, and the commands `tuna lifecycle get|set`,
`tuna arm`, `tuna disarm` from another process.

Coil safety is read from the board itself: the status flags of every telemetry frame (the
bridge's coil_state) and the emulator's own state. No coil is ever enabled before the
activation, and none after the deactivation returns.
"""

import os
import subprocess
import sys
import time

from conftest import next_domain, TUNA
import pytest
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import BatteryState
from tuna_common import qos
from tuna_msgs.msg import CoilCommand, CoilState
from tuna_sim.emulator import control

VOLTS = 2.0


class Rig:
    """The commanding node, the coil states it received (wall time of arrival, message)."""

    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node('lifecycle_rig', namespace='/tuna', context=self.ctx)
        self.exec = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.exec.add_node(self.node)
        self.coil = []
        self.battery = []
        self.node.create_subscription(CoilState, 'coil_state',
                                      lambda m: self.coil.append((time.monotonic(), m)),
                                      qos.SENSOR)
        self.node.create_subscription(BatteryState, 'battery', self.battery.append, qos.SENSOR)
        self.pubs = [self.node.create_publisher(CoilCommand, f'joint{i}/coil_command',
                                                qos.STREAM) for i in (1, 2, 3)]
        self.node.create_timer(0.01, self._command)

    def _command(self) -> None:
        for i, pub in enumerate(self.pubs, 1):
            m = CoilCommand(joint_index=i, voltage=VOLTS, enable=True)
            m.header.stamp = self.node.get_clock().now().to_msg()
            pub.publish(m)

    def spin(self, seconds: float, until=lambda: False) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            self.exec.spin_once(timeout_sec=0.01)

    def cli(self, *args, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """A tuna command, while this node keeps commanding."""
        proc = subprocess.Popen([TUNA, *args, '--domain-id', str(self.domain)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        end = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < end:
            self.spin(0.05)
        if proc.poll() is None:
            proc.kill()
        out, err = proc.communicate()
        return subprocess.CompletedProcess(args, proc.returncode, out, err)

    def close(self) -> None:
        self.exec.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def rig(tmp_path):
    domain = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    link = str(tmp_path / 'tty')
    emu = subprocess.Popen([TUNA, 'emulator', '--link', link], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    end = time.monotonic() + 60
    while not os.path.exists(link + '.ctl'):
        if emu.poll() is not None or time.monotonic() > end:
            emu.kill()   # not left running after a failed start
            emu.wait()
            raise AssertionError('the emulator did not come up')
        time.sleep(0.05)
    bridge = subprocess.Popen(
        [sys.executable, '-m', 'tuna_joint_control.hbridge_node', '--ros-args',
         '-r', '__ns:=/tuna', '-p', f'port:={link}',
         # Not what this test is about: a test process stalled for 0.1 s on a loaded machine
         # would trip the board's watchdog, a fault that disarms the bridge.
         '-p', 'board_watchdog:=1.0', '-p', 'command_timeout:=0.5'],
        env=env, stdout=open(tmp_path / 'bridge.log', 'w'), stderr=subprocess.STDOUT)
    r = Rig(domain)
    r.domain, r.ctl, r.bridge, r.log = domain, link + '.ctl', bridge, tmp_path / 'bridge.log'
    try:
        yield r
    finally:
        r.close()
        for proc in (bridge, emu):
            if proc.poll() is None:
                proc.terminate()
                proc.wait(timeout=10)


def _enabled_after(coil, t0):
    return [m for t, m in coil if t >= t0 and m.coils_enabled]


def test_coils_reach_the_board_only_while_active(rig):
    got = rig.cli('lifecycle', 'get', 'hbridge')
    assert got.returncode == 0 and got.stdout.strip() == 'unconfigured [1]', got
    rig.spin(1.0)
    st = control(rig.ctl, 'status')
    # Unconfigured: the port is closed, the board has heard nothing.
    assert not rig.coil and st['commands'] == 0 and st['hellos'] == 0, st

    got = rig.cli('lifecycle', 'set', 'hbridge', 'configure')
    assert got.returncode == 0 and got.stdout.strip() == 'Transitioning successful', got
    t_configured = time.monotonic()
    rig.spin(1.5)
    inactive = [m for t, m in rig.coil if t >= t_configured]
    st = control(rig.ctl, 'status')
    print(f'\ninactive for 1.5 s: {len(inactive)} telemetry frames, {st["commands"]} command '
          f'frames at the board, coils enabled in none; bus '
          f'{rig.battery[-1].voltage if rig.battery else None} V in {len(rig.battery)} '
          'battery messages')
    assert len(inactive) > 50 and not any(m.coils_enabled for _, m in rig.coil), \
        'a coil was enabled before the activation'
    assert st['commands'] > 0 and not st['coils_enabled'] and st['applied_voltages'] == [0.0] * 3
    assert 5 <= len(rig.battery) <= 25 and rig.battery[-1].voltage == pytest.approx(13.5)
    assert rig.cli('lifecycle', 'get', 'hbridge').stdout.strip() == 'inactive [2]'

    t_arm = time.monotonic()
    got = rig.cli('arm')
    assert got.returncode == 0 and 'active (armed)' in got.stdout, got
    rig.spin(3.0, until=lambda: len(_enabled_after(rig.coil, t_arm)) > 20)
    st = control(rig.ctl, 'status')
    on = _enabled_after(rig.coil, t_arm)
    print(f'armed: {len(on)} frames with the coils on; applied {st["applied_voltages"]} V; '
          f'currents {[round(c, 3) for c in on[-1].current]} A')
    assert st['coils_enabled'] and st['applied_voltages'] == pytest.approx([VOLTS] * 3, abs=1e-3)
    assert all(c > 0.01 for c in on[-1].current), on[-1].current   # the coils carry current
    assert rig.cli('lifecycle', 'get', 'hbridge').stdout.strip() == 'active [3]'

    got = rig.cli('disarm')
    assert got.returncode == 0 and 'inactive (disarmed, coils off)' in got.stdout, got
    t_off = time.monotonic()
    st = control(rig.ctl, 'status')
    assert not st['coils_enabled'] and st['applied_voltages'] == [0.0] * 3, st
    rig.spin(1.0)
    late = _enabled_after(rig.coil, t_off + 0.05)   # a frame already on its way may say on
    assert not late and not control(rig.ctl, 'status')['coils_enabled']
    # Disarmed by hand it stays so (no re-arm), and arming again works.
    assert rig.cli('lifecycle', 'get', 'hbridge').stdout.strip() == 'inactive [2]'
    assert rig.cli('arm').returncode == 0
    rig.spin(2.0, until=lambda: control(rig.ctl, 'status')['coils_enabled'])
    assert control(rig.ctl, 'status')['coils_enabled']
    got = rig.cli('lifecycle', 'set', 'hbridge', 'shutdown')
    assert got.returncode == 0, got
    rig.spin(0.3)
    before = control(rig.ctl, 'status')
    rig.spin(0.5)
    st = control(rig.ctl, 'status')
    # Coils off, the port closed: the board hears nothing more, whatever the graph commands.
    assert not st['coils_enabled'] and st['commands'] == before['commands'], (before, st)
    assert rig.cli('lifecycle', 'get', 'hbridge').stdout.strip() == 'finalized [4]'


def test_arming_without_a_board_fails_with_the_reason(rig):
    """The emulator gone: configure cannot complete the handshake; tuna arm says so, exit 1,
    and the bridge's /diagnostics carry the reason."""
    control(rig.ctl, 'quit')
    got = rig.cli('arm', timeout=90)
    print(got.stdout + got.stderr)
    assert got.returncode == 1 and 'configure refused' in got.stderr, got
    assert rig.cli('lifecycle', 'get', 'hbridge').stdout.strip() == 'unconfigured [1]'
    assert not rig.coil


def test_lifecycle_commands_refuse_what_is_not_there(rig):
    got = rig.cli('lifecycle', 'get', 'nobody', '--timeout', '1')
    assert got.returncode == 1 and 'offers no lifecycle services' in got.stderr, got
    got = rig.cli('lifecycle', 'set', 'hbridge', 'explode')
    assert got.returncode == 2 and 'invalid choice' in got.stderr, got
