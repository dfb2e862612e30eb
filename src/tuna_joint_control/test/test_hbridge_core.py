"""ROS-free core of the bridge: calibration, the command guard and the version handshake
(explicit times)."""

import math

import pytest
from tuna_joint_control import protocol as p
from tuna_joint_control.hbridge import Calibration, CommandGuard, Handshake, telemetry_problem


def test_calibration_inverts_the_board_encoding_and_wraps():
    cal = Calibration()
    res = 2 * math.pi / 4096
    assert cal.joint_angles((2048, 2048 + 170, 2048 - 78)) == pytest.approx(
        [0.0, 170 * res, -78 * res])
    flipped = Calibration(hall_zero=(4090, 2048, 2048), direction=(1.0, -1.0, 1.0))
    assert flipped.joint_angles((5, 2058, 2048)) == pytest.approx([11 * res, -10 * res, 0.0])
    assert cal.accel((0, 0, 16384))[2] == pytest.approx(9.80665)
    assert cal.gyro((0, 0, 655))[2] == pytest.approx(math.radians(10.0))
    assert Calibration(direction=(1.0, 0.5, 1.0)).problems()
    assert telemetry_problem(p.Telemetry(0, (4096, 0, 0), (0,) * 3, (0,) * 3, (0,) * 3,
                                         0, 0, 0))


def test_guard_refuses_nan_limits_and_times_out():
    g = CommandGuard(max_voltage=6.0, timeout_s=0.1)
    assert g.update(1, 3.0, True, 0, now=0.0) is None
    assert g.update(2, math.nan, True, 0, now=0.0) == 'rejected'
    assert g.update(3, -50.0, True, 1, now=0.0) == 'limited'
    out = g.output(0.05)
    assert out.volts == (3.0, 0.0, -6.0) and out.enable == (True, False, True)
    assert out.drive_mode == 1
    assert not g.check_timeouts(0.09)
    assert g.check_timeouts(0.1)
    out = g.output(0.1)
    assert out.volts == (0.0, 0.0, 0.0) and out.enable == (False, False, False)
    assert g.counters.timeouts == 2 and not g.any_enabled(0.1)
    # Whatever arrives, the frame is within the limit and encodable.
    for v in (math.inf, -math.inf, 1e308, -7.0, 6.0):
        g.update(1, v, True, 0, now=1.0)
        assert all(abs(x) <= 6.0 for x in g.output(1.0).volts)
        p.encode(g.output(1.0), 0)


def _board_hello(session=0xB0A4D, version=p.VERSION):
    return p.MSG_HELLO, p.Hello(session, p.ROLE_BOARD, version)


def test_handshake_hello_then_config_then_ready():
    cfg = p.Config(telemetry_hz=200)
    hs = Handshake(cfg, retry_s=0.5)
    hs.start(session=0x1234)
    assert not hs.established and hs.due(0.0) == p.Hello(0x1234, p.ROLE_HOST)
    assert hs.due(0.4) is None and hs.due(0.5) == p.Hello(0x1234, p.ROLE_HOST)  # retried
    # A host's HELLO (an echo) or a CONFIG_ACK before the board answered change nothing.
    assert hs.on_message(p.MSG_HELLO, p.Hello(0x1234, p.ROLE_HOST)) is None
    assert hs.on_message(p.MSG_CONFIG_ACK, cfg) is None and hs.state == 'hello'
    assert hs.on_message(*_board_hello()) == 'answered'
    assert hs.established and hs.board_session == 0xB0A4D
    assert hs.due(0.6) == cfg and hs.due(0.7) is None and hs.due(1.1) == cfg
    assert hs.on_message(*_board_hello()) is None   # an answer to a retried HELLO
    assert hs.on_message(p.MSG_CONFIG_ACK, cfg) == 'configured' and hs.state == 'ready'
    assert hs.due(5.0) is None
    hs.start(session=0x5678)   # a reconnection starts over
    assert hs.state == 'hello' and hs.due(5.0) == p.Hello(0x5678, p.ROLE_HOST)


def test_handshake_refuses_a_v1_board_in_one_line():
    hs = Handshake(p.Config())
    parser = p.FrameParser()
    hs.start(session=1, v1_frames=parser.stats.v1_frames)
    _, payload = p.encode_payload(p.Heartbeat(0))
    for k in range(2):
        parser.feed(p.encode_v1_frame(p.MSG_HEARTBEAT, k, payload))
        assert hs.check_peer(parser.stats) is None   # not yet: two could be noise
    parser.feed(p.encode_v1_frame(p.MSG_HEARTBEAT, 2, payload))
    why = hs.check_peer(parser.stats)
    assert why and '\n' not in why and hs.state == 'refused' and not hs.established
    assert 'the board speaks serial protocol v1, this bridge v2: refused' in why
    assert hs.due(10.0) is None and hs.on_message(*_board_hello()) is None
    # Only v1 frames of this connection count.
    hs.start(session=2, v1_frames=parser.stats.v1_frames)
    assert hs.check_peer(parser.stats) is None and hs.state == 'hello'


def test_handshake_refuses_a_board_announcing_another_version():
    hs = Handshake(p.Config())
    hs.start(session=1)
    assert hs.on_message(*_board_hello(version=3)) == 'refused'
    assert 'announces serial protocol v3, this bridge v2' in hs.refusal
