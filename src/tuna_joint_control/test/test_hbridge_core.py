"""ROS-free core of the bridge: calibration, the command guard, the version handshake
(explicit times) and lockstep (board times)."""

import math

import pytest
from tuna_joint_control import hbridge as hb
from tuna_joint_control import protocol as p
from tuna_joint_control.hbridge import (Calibration, CommandGuard, Handshake, Lockstep,
                                        telemetry_problem)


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
    g = CommandGuard(max_voltage=6.0, timeout_s=0.1, armed=True)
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


def test_a_disarmed_guard_sends_every_coil_off_and_forgets_on_disarm():
    g = CommandGuard(max_voltage=6.0, timeout_s=0.1)
    assert not g.armed   # a new guard is disarmed
    assert g.update(1, 3.0, True, 0, now=0.0) is None
    out = g.output(0.01)
    assert out.volts == (0.0,) * 3 and out.enable == (False,) * 3
    assert not g.any_enabled(0.01) and g.counters.disarmed == 1
    g.arm()
    assert g.output(0.01).enable == (True, False, False)   # the fresh command, once armed
    g.disarm()
    assert g.output(0.01).enable == (False,) * 3 and not g.any_enabled(0.01)
    g.arm()   # armed again: the command taken before the disarm is not replayed
    assert g.output(0.01).enable == (False,) * 3
    g.update(2, -2.0, True, 1, now=0.02)
    assert g.output(0.02).volts == (0.0, -2.0, 0.0) and g.counters.disarmed == 1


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


def test_handshake_refuses_a_board_of_the_other_timing():
    for host_lockstep in (False, True):
        cfg = p.Config(lockstep=host_lockstep)
        hs = Handshake(cfg)
        hs.start(session=1)
        hs.on_message(*_board_hello())
        ack = p.Config(lockstep=not host_lockstep)
        assert hs.on_message(p.MSG_CONFIG_ACK, ack) == 'refused' and not hs.established
        assert '\n' not in hs.refusal and hs.check_peer(p.LinkStats()) == hs.refusal
        assert ('this bridge on real time' if not host_lockstep else
                'this bridge in lockstep') in hs.refusal
        hs.start(session=2)
        hs.on_message(*_board_hello())
        assert hs.on_message(p.MSG_CONFIG_ACK, cfg) == 'configured'


def _tel(t_us, hall=(2048, 2048, 2048)):
    return p.Telemetry(t_us, hall, (0,) * 3, (0,) * 3, (0,) * 3, 13500, 0, 0)


def _truth(t_us):
    return p.GroundTruth(t_us, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def _answer(ls, t_ns, volts=(1.0, 2.0, 3.0)):
    out = None
    for j, v in enumerate(volts, 1):
        out, _ = ls.command(j, t_ns, v, True, 0)
    return out


def test_lockstep_publishes_each_board_time_once_complete_and_after_the_start():
    ls = Lockstep(CommandGuard(13.5, armed=True), truth=True, autostart=False)
    assert ls.take(_tel(0)) == (None, None)              # its ground truth still to come
    kind, step = ls.take(_truth(0))
    assert kind == 'held' and ls.held is step and ls.current is None
    assert ls.take(_tel(0)) == (None, None)              # a resend before the start: held
    kind, step = ls.take(_truth(0))
    assert kind == 'held' and ls.held is step
    assert _answer(ls, 0) is None                        # nothing to answer before the start
    assert ls.start() is step and ls.current is step and step.t_ns == 0
    assert ls.missing() == [1, 2, 3]
    # The answer: one STEP once all three joints are in, through the guard, naming t_us.
    assert ls.command(1, 0, 1.0, True, 0) == (None, None)
    assert ls.command(2, 0, 99.0, True, 0) == (None, 'limited')
    got, _ = ls.command(3, 0, -3.0, False, 0)
    assert got == p.StepCommand(0, p.CoilCommand((1.0, 13.5, 0.0), (True, True, False), 0))
    ls.sent(b'frame0')
    # The board sends step 0 again (its STEP was lost): the same frame again; its ground truth
    # and late commands change nothing.
    assert ls.take(_tel(0)) == ('resend', b'frame0')
    assert ls.take(_truth(0)) == (None, None)
    assert ls.command(1, 0, 5.0, True, 0) == (None, None)
    # The next board time; a telemetry lost on the way (only its ground truth came) is
    # completed by the resend.
    assert ls.take(_truth(10_000)) == (None, None)
    kind, step1 = ls.take(_tel(10_000, (2050, 2048, 2048)))
    assert kind == 'step' and step1.t_ns == 10_000_000 and step1.telemetry.hall[0] == 2050
    assert ls.command(1, 0, 1.0, True, 0) == (None, None)   # an answer to a step gone
    c = ls.counters
    # Late: the three before the start, the one after the answer, the one for step 0.
    assert (c.steps, c.repeats, c.answers, c.answer_resends, c.late_commands) == (2, 1, 1, 1, 5)
    assert ls.take(_tel(0)) == (None, None) and ls.counters.stale_steps == 1


def test_lockstep_without_ground_truth_and_its_end():
    ls = Lockstep(CommandGuard(13.5, armed=True), truth=False, duration_ns=20_000_000)
    for k in range(3):
        kind, step = ls.take(_tel(10_000 * k))
        assert kind == 'step' and step.truth is None
        got = _answer(ls, step.t_ns)
        if k < 2:
            assert got.t_us == 10_000 * k
            ls.sent(b'f%d' % k)
    # Board time 0.02 s is the end: published, not answered.
    assert got is None and ls.finished and ls.missing() == []
    assert ls.take(_tel(20_000)) == (None, None)
    # Board time past 2^32 us is unwrapped: still increasing.
    ls2 = Lockstep(CommandGuard(13.5, armed=True), truth=False)
    ls2.take(_tel(2 ** 32 - 10_000))
    assert ls2.take(_tel(0))[1].t_ns == 2 ** 32 * 1000


def test_arming_disarms_on_a_fault_and_rearms_after_the_delay_when_ready():
    a = hb.Arming('unconfigured', rearm=True, rearm_delay=0.5, backoff=1.0)
    assert a.next('inactive', 0.0, True) is None   # no goal, no fault: a manager decides
    assert not a.fault('inactive', 1.0)            # nothing armed to disarm
    assert a.fault('active', 1.0)
    assert a.next('inactive', 1.4, True) is None   # before the delay
    assert a.next('inactive', 1.6, False) is None  # the board not ready
    assert a.next('inactive', 1.6, True) == ('activate', 'rearm')
    a.cleared()                                     # armed again
    assert a.next('inactive', 9.0, True) is None


def test_arming_without_rearm_and_a_disarm_by_hand_stay_disarmed():
    a = hb.Arming('unconfigured', rearm=False, rearm_delay=0.5, backoff=1.0)
    assert a.fault('active', 1.0)
    assert a.next('inactive', 5.0, True) is None
    b = hb.Arming('unconfigured', rearm=True, rearm_delay=0.5, backoff=1.0)
    assert b.fault('active', 1.0)
    b.cleared()                                     # tuna disarm while the re-arm waited
    assert b.next('inactive', 5.0, True) is None


def test_arming_reaches_its_initial_state_then_leaves_it_to_a_manager():
    a = hb.Arming('active', rearm=False, rearm_delay=0.5, backoff=1.0)
    assert a.next('unconfigured', 0.0, False) == ('configure', 'initial')
    a.failed('configure', 0.0)
    assert a.next('unconfigured', 0.9, False) is None   # waits the backoff
    assert a.next('unconfigured', 1.0, False) == ('configure', 'initial')
    assert a.next('inactive', 1.1, False) is None       # configured, no telemetry yet
    assert a.next('inactive', 1.2, True) == ('activate', 'initial')
    assert a.next('active', 1.3, True) is None          # reached
    assert a.next('inactive', 2.0, True) is None        # a manager disarmed it: it stays
    i = hb.Arming('inactive', rearm=False, rearm_delay=0.5, backoff=1.0)
    assert i.next('inactive', 0.0, True) is None
    with pytest.raises(ValueError, match='initial state'):
        hb.Arming('armed', rearm=False, rearm_delay=0.5, backoff=1.0)
