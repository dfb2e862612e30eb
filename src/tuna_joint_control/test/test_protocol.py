"""The serial codec (ROS-free): round trips, CRC, resynchronisation, sequence gaps, clock map."""

import math
import struct

import pytest
from tuna_joint_control import protocol as p


def _telemetry(t_us=123456, hall=(2048, 2100, 1990)):
    return p.Telemetry(t_us, hall, (-5, 3, 100), (120, -40, 16384), (1500, -250, 0), 13500,
                       p.STATUS_COILS_ENABLED, 77)


def test_crc_matches_the_ccitt_false_check_value():
    assert p.crc16(b'123456789') == 0x29B1


@pytest.mark.parametrize('msg', [
    p.CoilCommand((1.5, -13.5, 0.0), (True, False, True), 1),
    _telemetry(),
    p.GroundTruth(99, (0.5, -0.25, 0.125), (0.15625, -0.0078125, 0.5)),  # float32-exact
    p.Heartbeat(2 ** 32 - 1, 2),
    p.Config(500, 50, 12.0, 6.0, False),
    p.ErrorReport(p.ERR_BAD_CRC, 17, 3),
])
def test_every_message_round_trips(msg):
    frame = p.encode(msg, seq=65535)
    got = p.FrameParser().feed(frame)
    assert len(got) == 1 and got[0].seq == 65535 and got[0].raw == frame
    assert got[0].message() == msg


def test_config_ack_uses_the_config_layout():
    c = p.Config(1000, 100, 13.5, 12.0, True)
    f = p.FrameParser().feed(p.encode(c, 0, msg_id=p.MSG_CONFIG_ACK))[0]
    assert f.msg_id == p.MSG_CONFIG_ACK and f.message() == c


def test_frame_layout_is_the_documented_one():
    frame = p.encode(p.Heartbeat(0x01020304, 1), seq=0x0A0B)
    assert frame[:2] == b'\xa5\x5a'
    assert frame[2:7] == bytes([1, p.MSG_HEARTBEAT, 5, 0x0B, 0x0A])
    assert frame[7:12] == bytes([4, 3, 2, 1, 1])
    assert struct.unpack('<H', frame[12:])[0] == p.crc16(frame[2:12])
    assert len(frame) == p.OVERHEAD + 5


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf, 40.0])
def test_unsendable_voltages_are_refused(bad):
    with pytest.raises(p.ProtocolError):
        p.encode(p.CoilCommand((0.0, bad, 0.0), (True,) * 3), 0)


def test_invalid_config_is_refused_with_reasons():
    with pytest.raises(p.ProtocolError, match='telemetry_hz 5000'):
        p.encode(p.Config(telemetry_hz=5000), 0)


def test_bad_crc_is_counted_and_the_next_frame_still_found():
    a = bytearray(p.encode(_telemetry(1), 0))
    a[12] ^= 0x40
    b = p.encode(_telemetry(2), 1)
    parser = p.FrameParser()
    got = parser.feed(bytes(a) + b)
    assert [f.message().t_us for f in got] == [2]
    assert parser.stats.bad_crc == 1


def test_bad_length_and_version_are_counted():
    good = p.encode(p.Heartbeat(5), 0)
    wrong_len = bytearray(good)
    wrong_len[4] = 9
    wrong_ver = bytearray(good)
    wrong_ver[2] = 2
    parser = p.FrameParser()
    got = parser.feed(bytes(wrong_len) + bytes(wrong_ver) + good)
    assert len(got) == 1
    assert parser.stats.bad_length == 1 and parser.stats.bad_version == 1


def test_frames_split_at_every_byte_are_reassembled():
    stream = b''.join(p.encode(_telemetry(k), k) for k in range(5))
    parser = p.FrameParser()
    got = []
    for i in range(len(stream)):
        got += parser.feed(stream[i:i + 1])
    assert [f.seq for f in got] == [0, 1, 2, 3, 4]
    assert parser.stats.skipped_bytes == 0


def test_sequence_gaps_are_counted_per_id_and_across_the_wrap():
    parser = p.FrameParser()
    seqs = [65534, 65535, 0, 3, 4]
    for s in seqs:
        parser.feed(p.encode(p.Heartbeat(0), s))
    parser.feed(p.encode(_telemetry(), 9))  # another id: no gap with the heartbeats
    assert parser.stats.seq_gaps == 1 and parser.stats.lost_frames == 2


def test_clock_map_ignores_delayed_frames_and_unwraps():
    cm = p.ClockMap(window=50)
    host0 = 1000.0
    # Board at 100 Hz; the host receives with 1 ms latency, every 7th frame 20 ms late.
    out = []
    for k in range(40):
        t_us = (2 ** 32 - 200_000 + k * 10_000) % 2 ** 32
        late = 0.020 if k % 7 == 3 else 0.0
        out.append(cm.update(t_us, host0 + k * 0.01 + 0.001 + late))
    d = [b - a for a, b in zip(out, out[1:])]
    assert all(abs(x - 0.01) < 1e-6 for x in d[1:]), d
    assert abs(out[-1] - (host0 + 39 * 0.01 + 0.001)) < 1e-6
