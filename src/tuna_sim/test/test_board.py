"""The board emulator core (ROS-free): protocol answers, watchdog, limits, telemetry."""

import math

import numpy as np
import pytest
from tuna_joint_control import protocol as p
from tuna_sim.board import Board, LinkFaults
from tuna_sim.params import SensorParams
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
    # The joints rest at zero: the Hall counts scatter about 2048 with the sensor's noise
    # (0.002 rad and the quantisation: 1.34 counts). Measured with seed 1: mean -0.12 counts
    # (0.5 of its standard error), spread 0.92 of the expected.
    dev = np.array([t.hall for t in tel], dtype=float) - 2048.0
    res = 2.0 * math.pi / 4096
    sigma = math.hypot(SensorParams().hall_noise, res / math.sqrt(12.0)) / res
    assert abs(dev.mean()) < 2.0 * sigma / math.sqrt(dev.size)
    assert 0.7 < dev.std() / sigma < 1.3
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
    assert b.applied.tolist() == [3.0, 3.0, 3.0] and b.last_cmd_seq == 12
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


# ---------------------------------------------------------------- lockstep
def lockstep_board(**kw):
    return Board(FishSimulator(seed=3), bus_voltage=13.5, timing='lockstep',
                 command_delay=0.002, **kw)


def _telemetry(msgs):
    return [m for m in msgs if isinstance(m, p.Telemetry)]


def test_lockstep_board_waits_for_the_answer_and_resends_the_same_sample():
    b = lockstep_board()
    host = p.FrameParser()
    b.boot()
    first = frames_of(b, host)
    assert isinstance(first[0], p.Hello) and _telemetry(first)[0].t_us == 0
    # Nothing but answers moves board time: heartbeats, commands and resends do not.
    seq = p.Sequencer()
    b.receive(seq.frame(p.Heartbeat(5, 1)))
    b.receive(seq.frame(p.CoilCommand((0.0,) * 3, (False,) * 3)))   # applied at once
    for _ in range(3):
        b.resend()
    again = frames_of(b, host)
    assert b.t == 0.0 and b.waiting and b.counters.resends == 3
    tel = _telemetry(again)
    # New frames (the host's parser takes every one), the sample of board time 0 each time.
    assert [t.hall for t in tel] == [_telemetry(first)[0].hall] * 3
    assert [m.t_us for m in again if isinstance(m, p.GroundTruth)] == [0, 0, 0]
    with pytest.raises(RuntimeError):
        b.advance_to(0.1)
    # The answer to another time is not applied; the answer to t = 0 runs one period.
    b.receive(seq.frame(p.StepCommand(10_000, p.CoilCommand((5.0,) * 3, (True,) * 3))))
    assert b.t == 0.0 and b.counters.stale_steps == 1
    b.receive(seq.frame(p.StepCommand(0, p.CoilCommand((5.0,) * 3, (True,) * 3))))
    tel = _telemetry(frames_of(b, host))
    assert b.t == pytest.approx(0.01) and [t.t_us for t in tel] == [10_000]
    assert b.counters.steps == 1 and b.coils_enabled()
    # A watchdog on board time: waiting a long (wall) time trips nothing.
    for _ in range(50):
        b.resend()
    assert b.coils_enabled() and b.counters.trips == []


def test_lockstep_board_is_the_simulators_step_command_bit_for_bit():
    """Each answer: the previous command for command_delay, then the answer's for the rest of
    the period, as the simulator node steps (FishSimulator.step_command); the telemetry is
    the simulator's own sensor reading (the Hall counts are its quantised angles), resends or
    not. The commands are whole millivolts, as the frame carries them."""
    b = lockstep_board()
    ref = FishSimulator(seed=3)
    host, seq = p.FrameParser(), p.Sequencer()
    b.boot()
    reading = ref.read_sensors()
    res = 2.0 * math.pi / p.HALL_COUNTS
    for k in range(150):
        tel = _telemetry(frames_of(b, host))[-1]
        assert tel.t_us == 10_000 * k
        angles = [(h - p.HALL_ZERO) * res for h in tel.hall]
        assert angles == [float(a) for a in reading.joint_angles]
        mv = [int(round(1000 * (-20.0 * a + 4.0 * math.sin(0.19 * k)))) for a in angles]
        if k % 5 == 0:
            b.resend()
        b.receive(seq.frame(p.StepCommand(tel.t_us, p.CoilCommand(
            tuple(m * p.VOLT_LSB for m in mv), (True,) * 3))))
        ref.step_command(0.01, [m * p.VOLT_LSB for m in mv], 'cruise', 0.002)
        reading = ref.read_sensors()
    assert b.t == ref.t and np.array_equal(b.sim._y, ref._y)
    assert b.counters.steps == 150 and b.counters.resends == 30


def test_lockstep_config_resends_the_waiting_step_and_acknowledges_the_timing():
    b = lockstep_board()
    host, seq = p.FrameParser(), p.Sequencer()
    b.boot()
    frames_of(b, host)   # what the host did not hear (it connects later)
    b.receive(seq.frame(p.Hello(9, p.ROLE_HOST)))
    b.receive(seq.frame(p.Config(telemetry_hz=100, lockstep=False)))
    msgs = frames_of(b, host)
    [ack] = [m for m in msgs if isinstance(m, p.Config)]
    assert ack.lockstep and ack.ground_truth   # what is in force: lockstep
    assert [t.t_us for t in _telemetry(msgs)] == [0]
    assert _telemetry(msgs)[0].status & p.STATUS_CONFIGURED
    # A period that is no whole number of ticks, or shorter than the delay: rejected.
    for hz in (300, 1000):
        b.receive(seq.frame(p.Config(telemetry_hz=hz)))
    errors = [m for m in frames_of(b, host) if isinstance(m, p.ErrorReport)]
    assert [e.code for e in errors] == [p.ERR_CONFIG_REJECTED]   # one per 0.1 s of board time
    assert b.counters.configs_rejected == 2 and b.config.telemetry_hz == 100
    with pytest.raises(ValueError, match='command_delay'):
        Board(FishSimulator(), 13.5, timing='lockstep', command_delay=0.0015)


def test_a_real_time_board_takes_a_step_as_a_command_and_acknowledges_real_time():
    b = make_board()
    seq = p.Sequencer()
    b.receive(seq.frame(p.Config(lockstep=True)))
    b.receive(seq.frame(p.StepCommand(123, p.CoilCommand((4.0,) * 3, (True,) * 3))))
    b.advance_to(0.01)
    [ack] = [m for m in frames_of(b) if isinstance(m, p.Config)]
    assert not ack.lockstep and b.counters.commands == 1 and b.coils_enabled()
