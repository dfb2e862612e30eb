"""The emulator process through a real pseudo-terminal: handshake, frames, watchdog, faults,
unplug; in lockstep: stepping on answers, a corrupted answer, faults that only delay."""

import dataclasses
import math
import os
import subprocess
import sys
import time

import pytest
import serial
from tuna_joint_control import protocol as p
from tuna_sim.emulator import control

SRC = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


def _start(folder, *args):
    link = str(folder / 'tty-board')
    log = str(folder / 'telemetry.csv')
    env = dict(os.environ, PYTHONPATH=SRC + os.pathsep + os.environ.get('PYTHONPATH', ''))
    proc = subprocess.Popen([sys.executable, '-m', 'tuna_sim.emulator', '--link', link,
                             '--telemetry-log', log, *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while not os.path.exists(link + '.ctl'):
        assert proc.poll() is None, proc.stdout.read()
        if time.monotonic() > deadline:
            proc.kill()   # not left running after a failed start
            proc.wait()
            raise AssertionError('emulator did not come up')
        time.sleep(0.05)
    return link, proc, log


def _stop(link, proc):
    proc.terminate()
    proc.wait(timeout=10)
    assert not os.path.exists(link), 'the link was not removed on exit'


@pytest.fixture
def emulator(tmp_path):
    link, proc, log = _start(tmp_path)
    yield link, proc, log
    _stop(link, proc)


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


# ---------------------------------------------------------------- lockstep
class LockstepHost:
    """A minimal lockstep host on the pty: handshake, then one STEP per telemetry."""

    def __init__(self, link):
        self.port = serial.Serial(link, p.DEFAULT_BAUD, timeout=0.01)
        self.port.reset_input_buffer()
        self.seq = p.Sequencer()
        self.parser = p.FrameParser()
        self.port.write(self.seq.frame(p.Hello(0x5EED, p.ROLE_HOST)))
        self.port.write(self.seq.frame(p.Config(lockstep=True)))
        self.acks = []
        end = time.monotonic() + 5.0
        while not self.acks:   # what comes before the acknowledgement is not taken
            assert time.monotonic() < end, 'no CONFIG_ACK'
            self.acks += [f.message() for f in self.parser.feed(self.port.read(4096))
                          if f.msg_id == p.MSG_CONFIG_ACK]

    def telemetry(self, after_us=-1, timeout=5.0):
        """The next telemetry frames (board times > after_us, or a repeat of after_us)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for f in self.parser.feed(self.port.read(4096)):
                m = f.message()
                if isinstance(m, p.Config):
                    self.acks.append(m)
                elif isinstance(m, p.Telemetry) and m.t_us >= after_us:
                    return m
        raise AssertionError(f'no telemetry after {after_us} us')

    def answer(self, tel, volts=None):
        angles = [(h - p.HALL_ZERO) * 2 * math.pi / p.HALL_COUNTS for h in tel.hall]
        if volts is None:   # a servo on a sine: a closed loop through the board
            ref = 0.2 * math.sin(2 * math.pi * 3.0 * tel.t_us * 1e-6)
            volts = tuple(max(-13.5, min(13.5, 40.0 * (ref - a))) for a in angles)
        frame = self.seq.frame(p.StepCommand(tel.t_us, p.CoilCommand(volts, (True,) * 3)))
        self.port.write(frame)
        return frame


def _lockstep_run(folder, steps, faults=()):
    link, proc, log = _start(folder, '--timing', 'lockstep', '--seed', '4')
    try:
        host = LockstepHost(link)
        for fault in faults:
            assert control(link + '.ctl', fault)['ok']
        tel, seen = host.telemetry(0), []
        while len(seen) < steps:
            if seen and tel.t_us == seen[-1].t_us:   # the board repeats a step: answer again
                host.answer(tel)
            else:
                seen.append(tel)
                host.answer(tel)
            tel = host.telemetry(seen[-1].t_us)
        return seen, control(link + '.ctl', 'status'), host.acks
    finally:
        _stop(link, proc)


def test_lockstep_board_steps_on_answers_and_a_corrupted_answer_or_a_stall_only_delay(
        tmp_path):
    link, proc, log = _start(tmp_path, '--timing', 'lockstep', '--resend-timeout', '0.1')
    ctl = link + '.ctl'
    try:
        host = LockstepHost(link)
        t0 = host.telemetry(0)
        assert t0.t_us == 0 and host.acks and host.acks[-1].lockstep
        host.answer(t0, (6.0, 6.0, 6.0))
        t1 = host.telemetry(1)
        assert t1.t_us == 10_000
        # No answer: board time stands still (no watchdog trip with the coils on), and the
        # board repeats its telemetry every resend timeout.
        time.sleep(0.5)
        st = control(ctl, 'status')
        assert st['t'] == pytest.approx(0.01) and st['waiting'] and st['coils_enabled']
        assert st['trips'] == [] and st['resends'] >= 3 and st['timing'] == 'lockstep'
        # A corrupted answer is dropped by the board's frame check: nothing moves, no
        # deadlock: the next repeat gets the answer again.
        bad = bytearray(host.seq.frame(p.StepCommand(t1.t_us, p.CoilCommand(
            (6.0,) * 3, (True,) * 3))))
        bad[10] ^= 0x04
        host.port.write(bytes(bad))
        rep = host.telemetry(t1.t_us)
        assert rep.t_us == t1.t_us and rep.hall == t1.hall   # the same sample, resent
        host.answer(rep, (6.0, 6.0, 6.0))
        t2 = host.telemetry(t1.t_us + 1)
        assert t2.t_us == 20_000
        # A stall: the answer is lost in it, board time does not move, and once the stall is
        # over the resend brings the step again.
        assert control(ctl, 'stall 0.3')['ok']
        host.answer(t2, (6.0, 6.0, 6.0))
        time.sleep(0.1)
        assert control(ctl, 'status')['t'] == pytest.approx(0.02)
        rep = host.telemetry(t2.t_us)
        assert rep.t_us == t2.t_us
        host.answer(rep, (6.0, 6.0, 6.0))
        assert host.telemetry(t2.t_us + 1).t_us == 30_000
        st = control(ctl, 'status')
        assert st['steps'] == 3 and st['rx']['bad_crc'] == 1 and st['stale_steps'] == 0
        assert st['trips'] == [] and st['stalls'] == 1
    finally:
        _stop(link, proc)
    # The telemetry log holds each board time once, resends not again.
    with open(log) as f:
        assert [int(r.split(',')[0]) for r in f.read().splitlines()[1:]] == [
            0, 10_000, 20_000, 30_000]


def test_lockstep_runs_are_the_same_with_or_without_link_faults(tmp_path):
    """Two runs of one closed loop through the board, one with 0.5 % of the bytes corrupted
    and 5 % of the chunks dropped, both ways: the same telemetry, bit for bit (but the status
    flags, which say that frames were dropped)."""
    (tmp_path / 'a').mkdir()
    (tmp_path / 'b').mkdir()
    clean, st_clean, _ = _lockstep_run(tmp_path / 'a', 60)
    lossy, st_lossy, _ = _lockstep_run(tmp_path / 'b', 60, ('corrupt 0.005', 'drop 0.05'))
    assert lossy == [dataclasses.replace(t, status=u.status, last_cmd_seq=u.last_cmd_seq)
                     for t, u in zip(clean, lossy)]
    assert max(abs(h - p.HALL_ZERO) for t in clean for h in t.hall) > 50   # it moved
    assert st_clean['steps'] == st_lossy['steps'] == 60
    assert st_lossy['bytes_corrupted'] > 0 and st_lossy['chunks_dropped'] > 0
    assert st_lossy['resends'] > 0 and st_lossy['rx']['bad_crc'] + st_lossy['rx'][
        'seq_gaps'] > 0
