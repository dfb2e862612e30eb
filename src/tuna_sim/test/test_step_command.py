"""The delayed coil command: the previous voltages are held for the delay, then the new."""

import numpy as np
import pytest
from tuna_sim.simulator import FishSimulator


def test_step_command_holds_the_previous_voltage_for_the_delay():
    a = FishSimulator(joints='em', seed=1)
    b = FishSimulator(joints='em', seed=1)
    v1, v2 = np.array([3.0, -2.0, 1.0]), np.array([-4.0, 5.0, 0.5])
    a.step_command(0.01, v1, delay=0.0)
    b.step(0.01, v1)
    a.step_command(0.01, v2, delay=0.003)
    b.step(0.003, v1)
    b.step(0.007, v2)
    # A change of drive mode takes effect with the new voltages, after the delay.
    a.step_command(0.01, v1, 'burst', delay=0.004)
    b.step(0.004, v2, 'cruise')
    b.step(0.006, v1, 'burst')
    assert a.t == b.t
    np.testing.assert_array_equal(a.joint_angles(), b.joint_angles())
    np.testing.assert_array_equal(a.currents(), b.currents())


def test_step_command_refuses_a_delay_outside_the_period():
    sim = FishSimulator(joints='em')
    with pytest.raises(ValueError):
        sim.step_command(0.01, np.zeros(3), delay=0.02)
