"""ROS-free core of the bridge: calibration and the command guard (explicit times)."""

import math

import pytest
from tuna_joint_control import protocol as p
from tuna_joint_control.hbridge import Calibration, CommandGuard, telemetry_problem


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
