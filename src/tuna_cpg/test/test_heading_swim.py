"""Heading control on the simulated fish: CPG core + gyro heading + PI bias, ideal joints."""

import math

import numpy as np
from tuna_cpg.cpg import Cpg, CpgConfig, GaitCommand
from tuna_cpg.heading import GyroHeading, HeadingController, HeadingControllerConfig
from tuna_sim.simulator import FishSimulator


def _swim(target: float, turn_sign: float, duration: float = 20.0):
    sim = FishSimulator(joints='ideal', env='water', seed=2)
    cpg = Cpg(CpgConfig())
    cpg.set_command(GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0)))
    ctl = HeadingController(HeadingControllerConfig(turn_sign=turn_sign))
    gyro = GyroHeading(1.0 / 3.0)
    h = 0.01
    refs = cpg.sample()
    psi = []
    for k in range(int(duration / h)):
        t = k * h
        gyro.add(t, sim.read_sensors().gyro_z)
        if gyro.ready and t > 1.0:
            cpg.set_offset_bias(ctl.update_heading(h, gyro.mean_heading(), target,
                                                   cpg.bias_limits()))
        w = [2 * math.pi * r.frequency_hz for r in refs]

        def f(tt, refs=refs, t0=sim.t, w=w):
            a = np.array([r.phase + wi * (tt - t0) for r, wi in zip(refs, w)])
            amp = np.array([r.amplitude for r in refs])
            off = np.array([r.offset for r in refs])
            wv = np.array(w)
            return off + amp * np.sin(a), amp * wv * np.cos(a), -amp * wv * wv * np.sin(a)

        sim.step(h, prescribed=f)
        refs = cpg.step(h)
        psi.append(sim.head_pose()[2])
    return np.array(psi)


def test_commanded_heading_is_reached_and_held():
    psi = _swim(0.5, -1.0)
    last = psi[-300:]  # the last 3 s
    assert abs(np.mean(last) - 0.5) < 0.1, np.mean(last)


def test_the_wrong_turn_sign_runs_away():
    psi = _swim(0.5, +1.0)
    assert abs(np.mean(psi[-300:]) - 0.5) > 0.3
