"""The emulator's board is the firmware's C core (tuna_sim.board.Board, through ctypes), held
against a test oracle: the board's logic written once more in Python from docs/protocol.md
(board_oracle.PythonBoardOracle, the emulator's board before the core took over). The same
scripted sessions over the same fish give the same output bytes and coil voltages at every
tick, in real time and in lockstep. test_board.py, test_board_faults.py and test_emulator.py
test the core's behaviour itself."""

import math

import numpy as np
import pytest
from tuna_joint_control import protocol as p
from tuna_sim.board import Board
from tuna_sim.emulator import main
from tuna_sim.simulator import FishSimulator

from board_oracle import PythonBoardOracle


def test_the_board_is_the_firmware_core():
    b = Board(FishSimulator(seed=1), bus_voltage=13.5)
    assert b.core == 'firmware' and PythonBoardOracle.core == 'python oracle'
    b.advance_to(0.05)
    frames = p.FrameParser().feed(b.take_output())
    assert [f.msg_id for f in frames][:3] == [p.MSG_HELLO, p.MSG_TELEMETRY,
                                              p.MSG_GROUND_TRUTH]


def test_the_emulator_has_no_other_board_logic(capsys):
    with pytest.raises(SystemExit):
        main(['--link', '/tmp/x', '--core', 'python'])
    assert 'unrecognized arguments: --core' in capsys.readouterr().err


def _scenario(board_class):
    """One scripted real-time session of a host against a board: the board's output bytes
    and the voltages its bridges applied, tick by tick."""
    b = board_class(FishSimulator(seed=3), bus_voltage=13.5, session=0x5EED)
    seq = p.Sequencer()
    out, applied = bytearray(), []
    script = {
        5: [p.Hello(9, p.ROLE_HOST)],
        12: [p.Config(telemetry_hz=200, watchdog_ms=50, max_voltage=9.0)],
        20: [p.CoilCommand((4.0, -12.0, 2.0), (True, True, False), 1)],
        60: [p.CoilCommand((6.0, 6.0, 6.0), (True,) * 3)],
        200: [p.CoilCommand((3.0, 3.0, 3.0), (True,) * 3)],
        300: [p.CoilCommand((8.0, -8.0, 8.0), (True,) * 3)],
    }
    b.boot()
    for k in range(600):
        for msg in script.get(k, []):
            b.receive(seq.frame(msg))
        if k == 150:
            b.receive(b'\xa5\x5a\x02\x01\x08' + bytes(13))   # a corrupt command
        if k == 310:
            b.brownout(5.0, 0.05)
        if k == 400:   # a CONFIG out of range (5 Hz): rejected
            b.receive(p.encode_frame(p.MSG_CONFIG, 40, p._CONFIG.pack(5, 100, 9000, 12000, 0)))
        b.frozen = 450 <= k < 470
        b.tick()
        applied.append(tuple(float(v) for v in b.applied))
        out += b.take_output()
    return bytes(out), applied, b


def test_the_core_and_the_oracle_give_the_same_bytes_in_real_time():
    """The same session (handshake, configuration, commands saturated and enabled per joint,
    a corrupt frame, a brown-out, a frozen firmware, the watchdog, a rejected CONFIG) on the
    oracle and on the core over the same fish: the same frames, byte for byte, and the same
    voltages on the coils at every tick."""
    py_out, py_volts, py = _scenario(PythonBoardOracle)
    fw_out, fw_volts, fw = _scenario(Board)
    assert fw_volts == py_volts
    assert fw_out == py_out
    kinds = {f.msg_id for f in p.FrameParser().feed(fw_out)}
    assert {p.MSG_HELLO, p.MSG_CONFIG_ACK, p.MSG_TELEMETRY, p.MSG_GROUND_TRUTH,
            p.MSG_HEARTBEAT, p.MSG_ERROR} <= kinds
    assert len(fw.counters.trips) == len(py.counters.trips) >= 1
    assert max(abs(v) for v in py_volts[312]) <= 5.0   # the brown-out, felt by the bridges


def _lockstep_scenario(board_class):
    """A lockstep session: a late host (HELLO, CONFIG at 50 Hz, rejected ones), 120 answers
    of a servo on the telemetry (saturated, a joint disabled, burst for a while), resends,
    stale and repeated answers, a coil command riding behind a STEP in one write, a corrupt
    frame, a brown-out. The board's output bytes, per answer, and its final state."""
    b = board_class(FishSimulator(seed=5), bus_voltage=13.5, session=0xB0A7,
                    timing='lockstep', command_delay=0.002)
    host, seq = p.FrameParser(), p.Sequencer()
    out = []
    b.boot()
    out.append(b.take_output())
    b.receive(seq.frame(p.Hello(4, p.ROLE_HOST)))
    for hz in (300, 1000, 50):
        b.receive(seq.frame(p.Config(telemetry_hz=hz, lockstep=True)))
    out.append(b.take_output())
    waiting = [m for m in (f.message() for f in host.feed(b''.join(out)))
               if isinstance(m, p.Telemetry)][-1]
    res = 2.0 * math.pi / p.HALL_COUNTS
    for k in range(120):
        angles = [(h - p.HALL_ZERO) * res for h in waiting.hall]
        mv = [int(round(1000 * (-40.0 * a + 15.0 * math.sin(0.23 * k + j))))
              for j, a in enumerate(angles)]
        enable = (True, k % 7 != 3, True)
        if k % 9 == 4:
            b.resend()
        if k % 11 == 5:   # a STEP naming another time: not applied
            b.receive(seq.frame(p.StepCommand(waiting.t_us + 1, p.CoilCommand(
                (1.0,) * 3, (True,) * 3))))
        step = seq.frame(p.StepCommand(waiting.t_us, p.CoilCommand(
            tuple(m * p.VOLT_LSB for m in mv), enable, 1 if 40 <= k < 60 else 0)))
        if k == 30:
            b.receive(b'\xa5\x5a\x02\x09\x0c' + bytes(16))   # a corrupt STEP
        if k == 50:
            b.brownout(6.0, 0.1)
        if k == 70:   # a coil command behind the STEP in the same write
            step += seq.frame(p.CoilCommand((0.0,) * 3, (False,) * 3))
        b.receive(step)
        if k % 13 == 6:
            b.receive(step)   # the same frame again: a duplicate, dropped
        chunk = b.take_output()
        out.append(chunk)
        tel = [m for m in (f.message() for f in host.feed(chunk)) if isinstance(m, p.Telemetry)]
        waiting = tel[-1]
    return out, b


def test_the_core_and_the_oracle_give_the_same_bytes_in_lockstep():
    py_out, py = _lockstep_scenario(PythonBoardOracle)
    fw_out, fw = _lockstep_scenario(Board)
    for k, (a, c) in enumerate(zip(py_out, fw_out)):
        assert c == a, f'chunk {k} differs'
    assert len(fw_out) == len(py_out)
    assert np.array_equal(fw.sim._y, py.sim._y) and fw.t == py.t == pytest.approx(2.4)
    for name in ('steps', 'resends', 'stale_steps', 'commands', 'voltage_limited',
                 'configs', 'configs_rejected', 'telemetry_sent'):
        assert getattr(fw.counters, name) == getattr(py.counters, name), name
    assert np.allclose(fw.counters.command_latency, py.counters.command_latency, atol=1e-12)
    assert fw.counters.steps == 120 and fw.counters.stale_steps >= 11
    assert fw.counters.voltage_limited > 0 and fw.counters.configs_rejected == 2
