"""The emulator process through a real pseudo-terminal: handshake, frames, watchdog, faults,
unplug."""

import os
import subprocess
import sys
import time

import pytest
import serial
from tuna_joint_control import protocol as p
from tuna_sim.emulator import control

SRC = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


@pytest.fixture
def emulator(tmp_path):
    link = str(tmp_path / 'tty-board')
    log = str(tmp_path / 'telemetry.csv')
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen([sys.executable, '-m', 'tuna_sim.emulator', '--link', link,
                             '--telemetry-log', log], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 20
    while not os.path.exists(link + '.ctl'):
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() < deadline, 'emulator did not come up'
        time.sleep(0.05)
    yield link, proc, log
    proc.terminate()
    proc.wait(timeout=10)
    assert not os.path.exists(link), 'the link was not removed on exit'


def read_frames(port, seconds, parser):
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out += parser.feed(port.read(4096))
    return out


def test_pty_link_speaks_the_protocol_and_trips_the_watchdog(emulator):
    link, proc, log = emulator
    port = serial.Serial(link, p.DEFAULT_BAUD, timeout=0.02)
    port.reset_input_buffer()
    seq = p.Sequencer()
    parser = p.FrameParser()
    port.write(seq.frame(p.Hello(0xABCD, p.ROLE_HOST)))
    port.write(seq.frame(p.Config(telemetry_hz=200, watchdog_ms=100)))
    frames = read_frames(port, 0.5, parser)
    kinds = {f.msg_id for f in frames}
    assert {p.MSG_TELEMETRY, p.MSG_GROUND_TRUTH, p.MSG_HEARTBEAT, p.MSG_CONFIG_ACK,
            p.MSG_HELLO} <= kinds
    st = control(link + '.ctl', 'status')
    hellos = [f.message() for f in frames if f.msg_id == p.MSG_HELLO]
    assert hellos == [p.Hello(st['session'], p.ROLE_BOARD, p.VERSION)]
    assert st['hellos'] == 1 and st['protocol'] == p.VERSION
    tel = [f.message() for f in frames if f.msg_id == p.MSG_TELEMETRY]
    steps = {b.t_us - a.t_us for a, b in zip(tel, tel[1:])}
    assert steps <= {5000, 10000}, steps  # 200 Hz on the board clock (one may be lost)
    # Drive, then go silent: the board cuts the coils on its own.
    for _ in range(10):
        port.write(seq.frame(p.CoilCommand((6.0, 6.0, 6.0), (True,) * 3)))
        time.sleep(0.01)
    st = control(link + '.ctl', 'status')
    assert st['coils_enabled'] and st['commands'] >= 10
    time.sleep(0.3)
    st = control(link + '.ctl', 'status')
    assert not st['coils_enabled']
    [(t_cmd, t_trip)] = st['trips']
    assert t_trip - t_cmd <= 0.1 + 0.0015
    assert st['applied_voltages'] == [0.0, 0.0, 0.0]
    s = parser.stats
    assert s.bad_crc == 0 and s.lost_frames == 0 and s.seq_duplicates == s.seq_stale == 0
    port.close()


def test_corruption_unplug_and_replug(emulator):
    link, proc, log = emulator
    ctl = link + '.ctl'
    assert control(ctl, 'corrupt 0.01')['ok']
    port = serial.Serial(link, p.DEFAULT_BAUD, timeout=0.02)
    port.reset_input_buffer()
    parser = p.FrameParser()
    frames = read_frames(port, 1.0, parser)
    assert parser.stats.bad_crc + parser.stats.bad_length + parser.stats.bad_version > 0
    assert len(frames) > 50
    assert control(ctl, 'corrupt 0')['ok']
    device = control(ctl, 'status')['device']
    assert control(ctl, 'unplug 0.5')['ok']
    assert not os.path.exists(link)
    with pytest.raises(serial.SerialException):
        for _ in range(50):
            port.read(4096)
    port.close()
    time.sleep(0.7)
    st = control(ctl, 'status')
    assert st['connected'] and st['unplugs'] == 1 and os.path.exists(link)
    assert os.path.realpath(link) == st['device'] != '' and device != ''
    port = serial.Serial(link, p.DEFAULT_BAUD, timeout=0.02)
    port.reset_input_buffer()
    parser = p.FrameParser()
    assert any(f.msg_id == p.MSG_TELEMETRY for f in read_frames(port, 0.3, parser))
    port.close()
    assert 'unknown command' in control(ctl, 'frobnicate')['error']
    assert not control(ctl, 'corrupt 2')['ok']


def test_bad_arguments_are_refused_with_reasons(tmp_path):
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get('PYTHONPATH', ''))
    r = subprocess.run([sys.executable, '-m', 'tuna_sim.emulator', '--link',
                        str(tmp_path / 'x'), '--fault-rate', '1.5'], env=env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and '--fault-rate must be in [0, 1]' in r.stderr
