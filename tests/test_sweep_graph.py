"""One gait pipeline: a sweep cell and a lockstep graph run with the same gait, seed and dt
compute the same joint angles and the same swim (issue 12 item 2)."""

from dataclasses import replace
import os

from conftest import next_domain, tuna
import numpy as np
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores

DURATION = 3.0


def _recorded(run_dir):
    store = get_typestore(Stores.ROS2_JAZZY)
    js, odom = {}, {}
    with RosbagsReader(run_dir) as bag:
        for conn, _, raw in bag.messages():
            if conn.topic not in ('/tuna/joint_states', '/tuna/odom'):
                continue
            m = store.deserialize_cdr(raw, conn.msgtype)
            t = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            if conn.topic == '/tuna/joint_states':
                js[t] = np.array(m.position, dtype=float)
            else:
                p = m.pose.pose.position
                odom[t] = np.array([p.x, p.y, m.twist.twist.linear.x])
    return js, odom


def test_a_sweep_cell_and_the_lockstep_graph_swim_the_same(runs_dir):
    from tuna_bringup.config import load_config
    from tuna_sim import sweep
    from tuna_sim.simulator import FishSimulator
    seed, dt = 3, load_config()['sim']['dt']   # the run's integrator step
    tuna('run', '--duration', DURATION, '--seed', seed, '--name', 'same', '--runs-dir',
         runs_dir, '--domain-id', next_domain(), '--no-status')
    js, odom = _recorded(os.path.join(runs_dir, 'same'))
    # The sweep's cell, stepped here to read the same quantities: its control stack on the
    # simulator, as sweep.simulate does for --joints em.
    cfg = sweep.SweepConfig(joints='em', controller_mode='closed_loop', duration=DURATION,
                            seed=seed, dt=dt)
    params = replace(cfg.params, joint=replace(cfg.params.joint, v_bus=cfg.bus_voltage))
    sim = FishSimulator(params, joints='em', env=cfg.env, seed=seed, dt=dt)
    stack = sweep._em_stack(cfg, 3.0, 0.3 * np.pi, sim.n)
    hall_sweep, pose_sweep = {}, {}
    steps = int(round(DURATION * cfg.control_rate))
    for k in range(steps + 1):
        t_ns = k * 10_000_000
        hall = sim.sensors.hall(sim.joint_angles())
        hall_sweep[t_ns] = hall
        pose_sweep[t_ns] = np.array(sim.state()[0][:2])   # the head's x, y: odom's pose
        if k == steps:
            break
        step = stack.control(t_ns, hall)
        sim.step_command(1.0 / cfg.control_rate, step.volts, step.drive_mode,
                         sweep.COMMAND_DELAY_S)
    assert sorted(js) == sorted(hall_sweep), 'the graph and the sweep step different times'
    worst_angle = max(float(np.max(np.abs(js[t] - hall_sweep[t]))) for t in js)
    worst_pose = max(float(np.max(np.abs(odom[t][:2] - pose_sweep[t]))) for t in odom)
    print(f'\nworst joint angle difference {worst_angle:.3g} rad, head position '
          f'{worst_pose:.3g} m')
    # Bit for bit: the same pipeline, controllers and simulator, the same numbers.
    assert worst_angle == 0.0 and worst_pose == 0.0
    # The loop above is sweep.simulate's, to the last bit.
    run = sweep.simulate(3.0, 0.3, cfg)
    assert np.array_equal(run['theta'][-1], sim.joint_angles())
