"""The board emulator core (ROS-free): protocol answers, watchdog, limits, telemetry."""

import math

import numpy as np
import pytest
from tuna_joint_control import protocol as p
from tuna_sim.board import Board, LinkFaults
from tuna_sim.simulator import FishSimulator


def make_board(**kw):
    return Board(FishSimulator(seed=1), bus_voltage=13.5, **kw)


def frames_of(board, parser=None):
    parser = parser or p.FrameParser()
    return [f.message() for f in parser.feed(board.take_output())]


def test_telemetry_at_100_hz_on_the_board_clock_with_ground_truth():
    b = make_board()
    b.advance_to(0.1)
    msgs = frames_of(b)
    tel = [m for m in msgs if isinstance(m, p.Telemetry)]
    truth = [m for m in msgs if isinstance(m, p.GroundTruth)]
    assert [t.t_us for t in tel] == [k * 10_000 for k in range(11)]
    assert [t.t_us for t in truth] == [t.t_us for t in tel]
    assert all(t.hall == (2048, 2048, 2048) or max(abs(h - 2048) for h in t.hall) < 10
               for t in tel)
    assert tel[-1].accel[2] == 16384 and tel[-1].bus_mv == 13500


def test_command_moves_the_joint_and_is_limited_to_max_voltage():
    b = make_board(config=p.Config(max_voltage=6.0))
    seq = p.Sequencer()
    b.receive(seq.frame(p.CoilCommand((20.0, 0.0, 0.0), (True, True, True))))
    b.advance_to(0.05)
    assert b.counters.voltage_limited == 1
    tel = [m for m in frames_of(b) if isinstance(m, p.Telemetry)]
    assert tel[-1].status & p.STATUS_COILS_ENABLED
    # Same motion as the simulator driven at the 6 V limit directly.
    ref = FishSimulator(seed=1)
    ref.step(0.05, voltages=[6.0, 0.0, 0.0])
    assert b.sim.joint_angles()[0] == pytest.approx(ref.joint_angles()[0], abs=1e-12)
    assert b.sim.joint_angles()[0] > 0.01


def test_watchdog_cuts_the_coils_within_its_timeout():
    b = make_board()
    seq = p.Sequencer()
    b.advance_to(0.2)
    b.receive(seq.frame(p.CoilCommand((5.0, 5.0, 5.0), (True,) * 3)))
    t_cmd = b.t
    b.advance_to(0.25)
    assert b.coils_enabled()
    b.advance_to(0.5)
    assert not b.coils_enabled()
    [trip] = b.counters.trips
    assert trip.last_command_t == pytest.approx(t_cmd)
    assert 0.099 <= trip.trip_t - trip.last_command_t <= 0.1 + b.sim.dt + 1e-9
    msgs = frames_of(b)
    assert any(isinstance(m, p.ErrorReport) and m.code == p.ERR_WATCHDOG for m in msgs)
    tel = [m for m in msgs if isinstance(m, p.Telemetry)]
    assert tel[-1].status & p.STATUS_WATCHDOG and not tel[-1].status & p.STATUS_COILS_ENABLED
    assert np.all(b.applied == 0.0)
    # A new command re-arms.
    b.receive(seq.frame(p.CoilCommand((5.0, 5.0, 5.0), (True,) * 3)))
    b.advance_to(0.52)
    assert b.coils_enabled()


def test_disabled_joint_gets_no_voltage():
    b = make_board()
    b.receive(p.Sequencer().frame(p.CoilCommand((8.0, 8.0, 8.0), (True, False, True))))
    b.advance_to(0.05)
    ref = FishSimulator(seed=1)
    ref.step(0.05, voltages=[8.0, 0.0, 8.0])
    assert np.allclose(b.sim.currents(), ref.currents(), atol=1e-12)


def test_config_is_acknowledged_or_rejected_and_sets_the_rate():
    b = make_board()
    seq = p.Sequencer()
    b.receive(seq.frame(p.Config(telemetry_hz=1000, watchdog_ms=50)))
    b.receive(p.encode_frame(p.MSG_CONFIG, 5, bytes.fromhex('f401') + bytes(6) + b'\x01'))
    b.advance_to(0.02)
    msgs = frames_of(b)
    acks = [m for m in msgs if isinstance(m, p.Config)]
    assert acks == [p.Config(1000, 50, 13.5, 12.0, True)]
    assert any(isinstance(m, p.ErrorReport) and m.code == p.ERR_CONFIG_REJECTED for m in msgs)
    tel = [m.t_us for m in msgs if isinstance(m, p.Telemetry)]
    assert tel[-5:] == [16_000, 17_000, 18_000, 19_000, 20_000]


def test_corrupt_input_is_counted_and_reported_never_applied():
    b = make_board()
    frame = bytearray(p.Sequencer().frame(p.CoilCommand((9.0, 9.0, 9.0), (True,) * 3)))
    frame[9] ^= 0x01
    b.receive(bytes(frame))
    b.advance_to(0.03)
    assert b.counters.commands == 0 and not b.coils_enabled()
    msgs = frames_of(b)
    assert any(isinstance(m, p.ErrorReport) and m.code == p.ERR_BAD_CRC for m in msgs)
    tel = [m for m in msgs if isinstance(m, p.Telemetry)]
    assert any(t.status & p.STATUS_RX_ERRORS for t in tel)


def test_link_faults_corrupt_at_the_requested_rate():
    f = LinkFaults(corrupt_rate=0.01, seed=3)
    data = bytes(200_000)
    out = f.apply(data)
    flipped = sum(1 for a in out if a)
    assert 1700 < flipped < 2300 and f.corrupted == flipped
    with pytest.raises(ValueError):
        f.set(math.nan, 0.0)


def test_board_says_hello_at_boot_and_to_each_hello_of_the_host():
    b = make_board(session=0xC0FFEE)
    b.advance_to(0.0)
    parser = p.FrameParser()
    assert [m for m in frames_of(b, parser) if isinstance(m, p.Hello)] == [
        p.Hello(0xC0FFEE, p.ROLE_BOARD, p.VERSION)]
    seq = p.Sequencer()
    for _ in range(2):   # the host retries until it hears the answer: each one is answered
        b.receive(seq.frame(p.Hello(77, p.ROLE_HOST)))
    b.receive(p.encode(p.Hello(77, p.ROLE_HOST), 1))   # a duplicate: dropped, not answered
    hellos = [m for m in frames_of(b, parser) if isinstance(m, p.Hello)]
    assert hellos == [p.Hello(0xC0FFEE, p.ROLE_BOARD)] * 2 and b.hellos == 2
    assert b.parser.stats.seq_duplicates == 1 and b.parser.sequence.session == 77


def test_duplicate_and_stale_commands_are_never_applied():
    b = make_board()
    cmd = [p.CoilCommand((v, v, v), (True,) * 3) for v in (1.0, 2.0, 3.0)]
    b.receive(p.encode(p.Hello(1, p.ROLE_HOST), 0))
    b.receive(p.encode(cmd[1], 10))
    b.receive(p.encode(cmd[1], 10))   # duplicate
    b.receive(p.encode(cmd[0], 9))    # stale: sent before the one in force
    b.advance_to(0.005)
    assert b.counters.commands == 1 and b.applied.tolist() == [2.0, 2.0, 2.0]
    b.receive(p.encode(cmd[2], 12))   # one lost in between: a gap, applied
    b.advance_to(0.01)
    s = b.parser.stats
    assert b.applied.tolist() == [3.0, 3.0, 3.0] and b._last_cmd_seq == 12
    assert (s.seq_duplicates, s.seq_stale, s.seq_gaps, s.lost_frames) == (1, 1, 1, 1)
    # The host restarts (a new session in its HELLO) and counts from 0: applied at once.
    b.receive(p.encode(p.Hello(2, p.ROLE_HOST), 0) + p.encode(cmd[0], 0))
    b.advance_to(0.015)
    assert b.applied.tolist() == [1.0, 1.0, 1.0] and b.counters.commands == 3


def test_a_v1_host_gets_bad_version_and_moves_nothing():
    b = make_board()
    _, payload = p.encode_payload(p.CoilCommand((9.0, 9.0, 9.0), (True,) * 3))
    b.receive(p.encode_v1_frame(p.MSG_COIL_COMMAND, 0, payload))
    b.advance_to(0.02)
    assert b.counters.commands == 0 and not b.coils_enabled()
    assert b.parser.stats.v1_frames == 1
    errors = [m for m in frames_of(b) if isinstance(m, p.ErrorReport)]
    assert [(e.code, e.count) for e in errors] == [(p.ERR_BAD_VERSION, 1)]
