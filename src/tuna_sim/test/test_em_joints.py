"""Electromagnetic joints under a PD voltage servo."""

import numpy as np

from tuna_sim.joints import EMJoints
from tuna_sim.params import EMJointParams
from tuna_sim.simulator import FishSimulator


def test_pd_servo_tracks_2hz_sine_in_water() -> None:
    sim = FishSimulator(joints='em', env='water', dt=0.001)
    v_bus = sim.params.joint.v_bus
    kp, kd = 150.0, 1.5
    amp, w = 0.1, 2.0 * np.pi * 2.0
    lag = 0.3 * np.pi * np.arange(3)
    worst = 0.0
    vmax = 0.0
    for _ in range(3000):
        t = sim.t
        ref = amp * np.sin(w * t - lag)
        refd = amp * w * np.cos(w * t - lag)
        volts = kp * (ref - sim.joint_angles()) + kd * (refd - sim.joint_velocities())
        sim.step(0.001, voltages=volts)
        vmax = max(vmax, float(np.max(np.abs(volts))))
        if sim.t > 1.0:
            err = amp * np.sin(w * sim.t - lag) - sim.joint_angles()
            worst = max(worst, float(np.max(np.abs(err))))
    print('\nPD servo 2 Hz 0.1 rad: max tracking error %.4f rad' % worst)
    assert worst < 0.02
    assert np.all(np.abs(sim.currents()) < v_bus / sim.params.joint.resistance + 1.0)


def test_bridge_clamps_voltage_and_power() -> None:
    sim = FishSimulator(joints='em', env='water')
    sim.step(0.2, voltages=[100.0, -100.0, 50.0])
    p = sim.params.joint
    assert np.allclose(sim._volts, [p.v_bus, -p.v_bus, p.v_bus])
    assert np.all(np.abs(sim.currents()) <= p.i_max + 0.2)
    assert sim.electrical_power() <= 3 * p.v_bus * (p.i_max + 0.2)


def test_burst_mode_gives_more_stall_torque_at_lower_efficiency() -> None:
    p = EMJointParams()
    em = EMJoints(p, 1)
    zero = np.zeros(1)

    def stall(mode: str):
        em.set_mode(mode)
        i = np.array([p.v_bus / em.r_eq])
        i = np.minimum(i, em.i_lim)
        tau, _ = em.evaluate(zero, zero, i, np.array([p.v_bus]))
        return float(tau[0]), float(i[0])

    tc, ic = stall('cruise')
    tb, ib = stall('burst')
    # Below both current limits the bridge drives twice the current into coils of mean
    # constant (1 + burst_coil2) / 2: (1 + 0.6) = 1.6 x the cruise stall torque.
    assert ib < em.i_lim and ic < p.i_max
    assert abs(tb / tc - (1.0 + p.burst_coil2)) < 1e-12
    assert tb / ib < tc / ic


def test_torque_constant_rises_with_deflection() -> None:
    em = EMJoints(EMJointParams(), 3)
    kt = em.torque_constant(np.array([0.0, np.radians(10.0), -np.radians(10.0)]))
    assert kt[1] > kt[0] and np.isclose(kt[1], kt[2])
    assert np.isclose(kt[1] / kt[0], 1.0 + EMJointParams().k1)


def test_hard_stop_holds_joint() -> None:
    sim = FishSimulator(joints='em', env='water')
    sim.step(1.0, voltages=[13.5, 13.5, 13.5], drive_mode='burst')
    assert np.all(sim.joint_angles() < sim.params.joint.theta_stop + 0.15)


def test_swing_prescription_is_each_joints_sinusoid_with_its_derivatives():
    from tuna_sim.joints import swing_prescription
    f = swing_prescription(2.0, [0.1, 0.0], [0.3, 0.0], [0.5, 0.0], [2 * np.pi * 3, 0.0])
    th, thd, thdd = f(2.05)
    a = 0.5 + 2 * np.pi * 3 * 0.05
    assert np.allclose(th, [0.1 + 0.3 * np.sin(a), 0.0], atol=1e-15)
    h = 1e-6   # the derivatives against central differences of the angle
    assert np.allclose(thd, (f(2.05 + h)[0] - f(2.05 - h)[0]) / (2 * h), atol=1e-7)
    assert np.allclose(thdd, (f(2.05 + h)[1] - f(2.05 - h)[1]) / (2 * h), atol=1e-5)
    assert thd[1] == thdd[1] == 0.0   # no reference: held straight
