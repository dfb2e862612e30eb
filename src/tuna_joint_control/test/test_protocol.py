"""The serial codec (ROS-free): round trips, CRC, resynchronisation, v1 frames, sequence
rules, the documentation against the code, clock map."""

import math
import os
import random
import re
import struct

import pytest
from tuna_joint_control import protocol as p


def _telemetry(t_us=123456, hall=(2048, 2100, 1990)):
    return p.Telemetry(t_us, hall, (-5, 3, 100), (120, -40, 16384), (1500, -250, 0), 13500,
                       p.STATUS_COILS_ENABLED, 77)


def test_crc16_of_v1_matches_the_ccitt_false_check_value():
    assert p.crc16(b'123456789') == 0x29B1


def _crc32c_bitwise(data: bytes) -> int:
    """CRC-32C one bit at a time from the generator's normal form, no table."""
    crc = 0xFFFFFFFF
    for b in data:
        for k in range(8):   # reflected: least significant bit first
            top = (crc >> 31) ^ (b >> k & 1)
            crc = (crc << 1) & 0xFFFFFFFF
            if top:
                crc ^= 0x1EDC6F41
    return int(f'{crc:032b}'[::-1], 2) ^ 0xFFFFFFFF


def test_crc32c_matches_the_catalogue_and_rfc_3720_vectors():
    assert p.crc32c(b'123456789') == 0xE3069283   # the catalogue's check value
    # iSCSI (RFC 3720, B.4): 32 bytes of zeros, of ones, ascending, descending.
    assert p.crc32c(bytes(32)) == 0x8A9136AA
    assert p.crc32c(b'\xff' * 32) == 0x62A8AB43
    assert p.crc32c(bytes(range(32))) == 0x46DD794E
    assert p.crc32c(bytes(range(31, -1, -1))) == 0x113FDB5C
    for n in (0, 1, 5, 39, 250):
        data = bytes((7 * k + 3) % 256 for k in range(n))
        assert p.crc32c(data) == _crc32c_bitwise(data)
    assert p.CHECK.size == 4 and p.CHECK.func is p.crc32c


@pytest.mark.parametrize('msg', [
    p.CoilCommand((1.5, -13.5, 0.0), (True, False, True), 1),
    _telemetry(),
    p.GroundTruth(99, (0.5, -0.25, 0.125), (0.15625, -0.0078125, 0.5)),  # float32-exact
    p.Heartbeat(2 ** 32 - 1, 2),
    p.Config(500, 50, 12.0, 6.0, False),
    p.ErrorReport(p.ERR_BAD_CRC, 17, 3),
    p.Hello(0xDEADBEEF, p.ROLE_BOARD),
    p.StepCommand(2 ** 32 - 10_000, p.CoilCommand((-2.5, 0.001, 32.767), (False, True, True))),
    p.Config(100, 100, 13.5, 12.0, True, lockstep=True),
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


def test_config_flags_keep_the_ground_truth_byte_of_earlier_v2_peers():
    # Bit 0 is the ground-truth byte as it was (0 or 1); bit 1 asks for (acknowledges)
    # lockstep, so an earlier v2 board acknowledges a lockstep request as real time.
    flags = [p.encode_payload(p.Config(ground_truth=gt, lockstep=ls))[1][-1]
             for ls in (False, True) for gt in (False, True)]
    assert flags == [0, 1, 2, 3]
    _, payload = p.encode_payload(p.Config(lockstep=True))
    assert p.decode_payload(p.MSG_CONFIG_ACK, payload[:-1] + b'\x01').lockstep is False


def test_a_step_names_the_telemetry_it_answers_after_the_coil_command_layout():
    cmd = p.CoilCommand((1.5, -13.5, 0.0), (True, False, True), 1)
    _, step = p.encode_payload(p.StepCommand(0x01020304, cmd))
    _, coil = p.encode_payload(cmd)
    assert step == bytes([4, 3, 2, 1]) + coil and len(step) == p.PAYLOAD_LEN[p.MSG_STEP]


def test_frame_layout_is_the_documented_one():
    frame = p.encode(p.Heartbeat(0x01020304, 1), seq=0x0A0B)
    assert frame[:2] == b'\xa5\x5a'
    assert frame[2:7] == bytes([2, p.MSG_HEARTBEAT, 5, 0x0B, 0x0A])
    assert frame[7:12] == bytes([4, 3, 2, 1, 1])
    assert struct.unpack('<I', frame[12:])[0] == _crc32c_bitwise(frame[2:12])
    assert len(frame) == 16 == p.OVERHEAD + 5
    hello = p.encode(p.Hello(0x11223344, p.ROLE_BOARD), seq=0)
    assert hello[3:5] == bytes([p.MSG_HELLO, 6]) and hello[7:13] == bytes(
        [2, 1, 0x44, 0x33, 0x22, 0x11])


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
    for k in (1, 2, 3, 4):   # any damage to the check field itself, too
        c = bytearray(p.encode(_telemetry(1), 0))
        c[-k] ^= 0x01
        assert p.FrameParser().feed(bytes(c)) == []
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
    wrong_ver[2] = 3
    parser = p.FrameParser()
    got = parser.feed(bytes(wrong_len) + bytes(wrong_ver) + good)
    assert len(got) == 1
    assert parser.stats.bad_length == 1 and parser.stats.bad_version == 1


def test_a_v1_frame_is_recognised_counted_and_never_delivered():
    _, payload = p.encode_payload(_telemetry())
    v1 = p.encode_v1_frame(p.MSG_TELEMETRY, 5, payload)
    assert v1[2] == 1 and len(v1) == 7 + 34 + 2
    assert struct.unpack('<H', v1[-2:])[0] == p.crc16(v1[2:-2])
    damaged = bytearray(v1)
    damaged[10] ^= 0x04
    good = p.encode(_telemetry(7), 0)
    parser = p.FrameParser()
    got = []
    for i in range(0, 200, 7):   # in pieces: a v1 candidate waits for its CRC like a v2 one
        got += parser.feed((v1 + bytes(damaged) + v1 + good)[i:i + 7])
    assert [f.raw for f in got] == [good]
    assert parser.stats.v1_frames == 2 and parser.stats.bad_version == 1


def test_frames_split_at_every_byte_are_reassembled():
    stream = b''.join(p.encode(_telemetry(k), k) for k in range(5))
    parser = p.FrameParser()
    got = []
    for i in range(len(stream)):
        got += parser.feed(stream[i:i + 1])
    assert [f.seq for f in got] == [0, 1, 2, 3, 4]
    assert parser.stats.skipped_bytes == 0


def _seqs(parser, frames):
    return [f.seq for fr in frames for f in parser.feed(fr)]


def test_sequence_gaps_are_counted_per_id_and_across_the_wrap():
    parser = p.FrameParser()
    seqs = [65534, 65535, 0, 3, 4]
    assert _seqs(parser, [p.encode(p.Heartbeat(0), s) for s in seqs]) == seqs
    parser.feed(p.encode(_telemetry(), 9))  # another id: no gap with the heartbeats
    assert parser.stats.seq_gaps == 1 and parser.stats.lost_frames == 2


def test_duplicates_and_stale_frames_are_dropped_and_counted():
    parser = p.FrameParser()
    hb = [p.encode(p.Heartbeat(s), s) for s in range(8)]
    tel = p.encode(_telemetry(), 2)   # another id: its own numbering
    got = _seqs(parser, [hb[5], hb[5], hb[6], hb[4], hb[7], hb[7], tel, hb[2]])
    assert got == [5, 6, 7, 2]
    s = parser.stats
    assert (s.seq_duplicates, s.seq_stale, s.seq_gaps, s.frames) == (2, 2, 0, 4)
    # Across the wrap: 65535 is older than 1, 2 newer; half the circle ahead is new.
    parser = p.FrameParser()
    seqs = (1, 65535, 2, 2 + 0x7FFF, 3 + 0x7FFF + 0x8000)
    got = _seqs(parser, [p.encode(p.Heartbeat(0), s) for s in seqs])
    assert got == [1, 2, 2 + 0x7FFF]
    assert parser.stats.seq_stale == 2 and parser.stats.lost_frames == 0x7FFE


def test_a_restarted_sender_is_followed_after_a_run_of_stale_frames():
    parser = p.FrameParser()
    _seqs(parser, [p.encode(p.Heartbeat(0), s) for s in (1000, 1001)])
    # The sender restarts and counts from 0 (its HELLO lost): 0 and 1 are stale, a run of
    # RESYNC_RUN consecutive ones re-anchors; an isolated old frame does not.
    old = [p.encode(p.Heartbeat(0), s) for s in (0, 1, 5, 6, 7, 8, 9)]
    got = _seqs(parser, old)
    assert p.RESYNC_RUN == 3
    assert got == [7, 8, 9] and parser.stats.seq_resyncs == 1
    assert parser.stats.seq_stale == 4 and parser.stats.seq_gaps == 0


def test_a_hello_of_a_new_session_restarts_the_numbering():
    parser = p.FrameParser()
    hello = [p.encode(p.Hello(sess, p.ROLE_BOARD), seq) for sess, seq in
             ((7, 0), (7, 0), (7, 1), (9, 0))]
    frames = [hello[0], p.encode(_telemetry(), 500), hello[1], hello[2],
              p.encode(_telemetry(), 501), hello[3], p.encode(_telemetry(), 0)]
    got = [(f.msg_id, f.seq) for fr in frames for f in parser.feed(fr)]
    assert got == [(p.MSG_HELLO, 0), (p.MSG_TELEMETRY, 500), (p.MSG_HELLO, 1),
                   (p.MSG_TELEMETRY, 501), (p.MSG_HELLO, 0), (p.MSG_TELEMETRY, 0)]
    s = parser.stats
    assert s.sessions == 2 and s.seq_duplicates == 1 and s.seq_stale == 0
    assert parser.sequence.session == 9
    parser.reset()
    assert parser.feed(hello[3]) and parser.stats.sessions == 3


def test_a_truncated_check_is_a_weaker_variant_of_the_same_crc():
    c8 = p.CHECK.truncated(1)
    assert c8.size == 1 and c8.func(b'123456789') == 0x83
    frame = p.encode_frame(p.MSG_HEARTBEAT, 0, bytes(5), check=c8)
    assert len(frame) == p.HEADER_LEN + 5 + 1
    assert len(p.FrameParser(check=c8).feed(frame)) == 1
    assert p.FrameParser().feed(frame + bytes(8)) == []
    with pytest.raises(ValueError):
        p.CHECK.truncated(5)


def test_the_protocol_document_states_what_the_code_does():
    """docs/protocol.md against protocol.py: version, CRC parameters, message lengths."""
    path = os.path.join(os.path.dirname(__file__), '..', '..', '..', 'docs', 'protocol.md')
    with open(path, encoding='utf-8') as f:
        doc = f.read()
    assert doc.splitlines()[0] == f'# Serial protocol of the tuna H-bridge board, version ' \
        f'{p.VERSION}'
    for value in (p.CRC32C_POLY, p.CRC32C_INIT, p.CRC32C_XOROUT, p.CRC32C_CHECK):
        assert f'0x{value:08X}' in doc, hex(value)
    assert f'| 2 | 1 | protocol version, `{p.VERSION}` |' in doc
    assert f'| 7+N | {p.CHECK_LEN} | CRC-32C' in doc
    rows = dict(re.findall(r'^\| 0x([0-9A-F]{2}) \| \w+ \| [^|]+ \| (\d+) \|', doc, re.M))
    assert {int(k, 16): int(v) for k, v in rows.items()} == p.PAYLOAD_LEN


def test_clock_map_ignores_delayed_frames_and_unwraps():
    cm = p.ClockMap(window_s=0.5)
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


def _slip_recovery(loss: float, seed: int) -> float:
    """Board at 100 Hz, received 1-6 ms late, ``loss`` of the frames lost at random; at board
    time 2 s its clock loses 1.2 s against the host. Returns how long (board s) after the slip
    the map's host times were last more than 10 ms off the true ones."""
    rng = random.Random(seed)
    cm = p.ClockMap(window_s=1.0)
    host0, slip, last_bad = 500.0, 1.2, 0.0
    for k in range(500):
        tb = k * 0.01
        true_host = host0 + tb + (slip if tb >= 2.0 else 0.0)
        if rng.random() < loss:
            continue
        out = cm.update(k * 10_000, true_host + 0.001 + 0.005 * rng.random())
        if tb >= 2.0 and abs(out - true_host) > 0.010:
            last_bad = tb - 2.0
    return last_bad


def test_clock_map_follows_a_board_clock_that_lost_time_within_its_window():
    """A board clock that loses time against the host (the emulator fell behind the wall clock
    and gave the time up) is followed one window (1 s of board time) later, with or without
    lost frames; a window of 500 samples held the old offset, and stamped every joint state
    1.2 s in the past, for 500 frames: 7.8 s at the 64 % of the telemetry a link with 1 %
    corrupted bytes lets through."""
    clean = _slip_recovery(0.0, 1)
    lossy = [_slip_recovery(0.36, seed) for seed in range(5)]
    assert 0.98 <= clean <= 1.0, clean
    assert all(0.95 <= x <= 1.0 for x in lossy), lossy
    with pytest.raises(ValueError):
        p.ClockMap(window_s=0.0)
