"""Motion on the simulator: CPG core -> controller cores -> FishSimulator (bench/bench_motion.py).

Short runs of the single-joint experiment; the full figures are printed by the benchmark.
"""

import math
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(
    __file__)))))
sys.path.insert(0, os.path.join(ROOT, 'bench'))
import bench_motion as bm  # noqa: E402

DEG = math.pi / 180.0


@pytest.fixture(scope='module')
def single_joint():
    runs = {mode: bm.run_motion([(0.0, bm.SINGLE_JOINT)], 30.0, mode, 'fast',
                                disturbance=bm.DISTURBANCE)
            for mode in ('open_loop', 'closed_loop')}
    return runs


def test_disturbances_make_the_open_loop_miss(single_joint):
    a, o = bm.window_error(single_joint['open_loop'], 0, 15.0)
    assert abs(a) > 0.3 * DEG and abs(o) > 0.5 * DEG


def test_closed_loop_fast_reaches_amplitude_and_offset(single_joint):
    tr = single_joint['closed_loop']
    a, o = bm.window_error(tr, 0, 15.0)
    assert abs(a) <= 0.02 * DEG
    assert abs(o) <= 0.25 * DEG
    e = bm.steady_errors(tr, 0, 15.0)
    assert e['off_rms'] <= 0.25 * DEG
    assert e['amp_rms'] <= 0.05 * DEG  # per-cycle jitter floor ~0.03 deg (docs/control.md)


def test_closed_loop_paper_estimator_reaches_and_settles_later_than_fast(single_joint):
    """Item 1 in 'paper' mode (FFT groups of 1024 samples): the errors as the paper measured
    them (one fit per 10.24 s group, over the last 20 s) within 0.02 deg / 0.25 deg, and the
    fast mode settles at least five times sooner."""
    tr = bm.run_motion([(0.0, bm.SINGLE_JOINT)], 100.0, 'closed_loop', 'paper',
                       disturbance=bm.DISTURBANCE)
    g = bm.group_errors(tr, 0, 80.0)
    assert g['groups'] >= 10
    assert g['amp_rms'] <= 0.02 * DEG and g['off_rms'] <= 0.25 * DEG
    fast_g = bm.group_errors(single_joint['closed_loop'], 0, 10.0)
    assert fast_g['amp_rms'] <= 0.02 * DEG and fast_g['off_rms'] <= 0.25 * DEG
    t_paper = bm.settling_time(tr, 0, 0.1 * DEG, 0.25 * DEG)
    t_fast = bm.settling_time(single_joint['closed_loop'], 0, 0.1 * DEG, 0.25 * DEG)
    assert math.isfinite(t_paper) and t_fast * 5.0 <= t_paper


def test_closed_loop_holds_the_other_joints_and_the_bus(single_joint):
    tr = single_joint['closed_loop']
    for j in (1, 2):
        assert abs(bm.window_error(tr, j, 15.0)[1]) <= 0.25 * DEG
    assert np.max(np.abs(tr.voltage)) <= 13.5


def test_gait_corrector_makes_the_coupled_chain_follow_at_3_hz():
    from tuna_cpg.swing_corrector import SwingCorrector, SwingCorrectorConfig
    from tuna_cpg.swing_prior import CORRECTION_PRIOR, PRIOR
    from tuna_joint_control.controller import JointControllerConfig
    cmd = bm.GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0))
    corr = SwingCorrector(SwingCorrectorConfig(prior=PRIOR, correction_prior=CORRECTION_PRIOR))

    def config(i):
        return bm.JointControllerConfig(mode='closed_loop', swing_loop='gait')

    assert bm.JointControllerConfig is JointControllerConfig
    tr = bm.run_motion([(0.0, cmd)], 10.0, config=config, corrector=corr)
    for a, c in zip(bm.amplitudes(tr, 5.0), cmd.amplitudes):
        assert abs(a - c) <= 0.02 * c
    for lag in bm.phase_lags(tr, 5.0):
        assert abs(lag - 0.3 * math.pi) <= 0.02 * math.pi
    assert np.max(np.abs(tr.voltage)) <= 13.5
    open_loop = bm.run_motion([(0.0, cmd)], 4.0, 'open_loop')
    # What it corrects: the servo alone misses by 20 % or more (joint 1 short, joint 3 over).
    miss = [a / c - 1.0 for a, c in zip(bm.amplitudes(open_loop, 2.0), cmd.amplitudes)]
    assert min(miss) < -0.2 and max(miss) > 0.2


def test_gait_corrector_recovers_from_a_feedback_outage():
    """A 0.15 s loss of all joint feedback at 3 Hz (coils off meanwhile): the controllers
    publish the window after it as invalid, the corrector settles again, and the gait is
    back within 2 % / 0.02 pi (the window after the outage once drove it to 0.21 pi)."""
    cfg, corr = bm.gait_corrected()
    cmd = bm.GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0))
    tr = bm.run_motion([(0.0, cmd)], 14.0, config=cfg, corrector=corr,
                       outages=[(3.13, 0.15, (0, 1, 2))])
    assert np.all(tr.voltage[314:328] == 0.0)
    for a, c in zip(bm.amplitudes(tr, 8.0), cmd.amplitudes):
        assert abs(a - c) <= 0.02 * c
    for lag in bm.phase_lags(tr, 8.0):
        assert abs(lag - 0.3 * math.pi) <= 0.02 * math.pi


def test_gait_steps_without_overshoot_or_bus_excess():
    """Item 3: 2 -> 4 Hz, an amplitude step and an offset step, with the graph's default
    closed loop (gait corrector): overshoot within 10 % of the amplitude, |V| within the bus."""
    cfg, corr = bm.gait_corrected()
    tr = bm.run_motion(bm.STEPS, 40.0, config=cfg, corrector=corr)
    for joint in range(3):
        assert bm.step_overshoot(tr, bm.STEPS, joint) < 0.10, joint
    assert float(np.max(np.abs(tr.voltage))) <= 13.5
    # The metric sees a real overshoot: the per-joint loops alone overshoot far more.
    tr_joint = bm.run_motion(bm.STEPS, 40.0, 'closed_loop', 'fast')
    assert max(bm.step_overshoot(tr_joint, bm.STEPS, j) for j in range(3)) > 0.3


def test_phase_lags_hold_at_5_hz_35_v():
    """Item 2: three joints at 5 Hz, 0.3 pi, 35 V: each inter-joint phase difference within
    0.02 pi of the command with the gait corrector (the per-joint loops alone miss it)."""
    cfg, corr = bm.gait_corrected()
    tr = bm.run_motion([(0.0, bm.PHASE_GAIT)], 20.0, bus=35.0,
                       config=lambda i: cfg(i, 35.0), corrector=corr)
    lags = bm.phase_lags(tr, 15.0)
    assert all(abs(x - 0.3 * math.pi) <= 0.02 * math.pi for x in lags), lags
    assert float(np.max(np.abs(tr.voltage))) <= 35.0
    tr_joint = bm.run_motion([(0.0, bm.PHASE_GAIT)], 20.0, 'closed_loop', 'fast', bus=35.0)
    assert max(abs(x - 0.3 * math.pi) for x in bm.phase_lags(tr_joint, 15.0)) > 0.05 * math.pi


def test_swing_identification_reproduces_the_stored_prior_at_1_hz() -> None:
    # bench/identify_swing.py must hold the correction it perturbs: a stack that cleared it
    # on the first command gave a Jacobian of ~0 (found when re-identifying for another
    # joint). At 1 Hz the chain is nearly decoupled, so J is close to the identity.
    import identify_swing
    from tuna_cpg.swing_prior import PRIOR
    jac = identify_swing.jacobian(1.0)
    print('\nidentified J at 1 Hz:\n%s' % np.round(jac, 3))
    assert np.max(np.abs(jac - np.array(PRIOR[1.0]))) < 0.02
    assert np.all(np.diag(jac) > 0.9)


def test_the_stack_picks_the_air_pivot_prior_which_holds_the_gait():
    """In air on the pivot the joints carry no fluid load: the stack picks the corrector prior
    identified there (tuna_cpg.swing_prior.priors; the launcher sets the cpg node's
    correction_prior_env from sim.env), which holds the 3 Hz gait at 8-12 s. It does not beat
    the water prior any more: with the joint calibrated to Table III both hold amplitudes to
    0.4 % and lags to 0.0007-0.0008 pi (measured), so this checks the choice and the level,
    not an ordering."""
    from tuna_cpg.swing_prior import priors
    from tuna_sim.stack import ControlStack
    cmd = bm.GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0))

    def worst(corrector):
        tr = bm.run_motion([(0.0, cmd)], 12.0, env='air-pivot', corrector=corrector)
        amp = max(abs(a / c - 1.0) for a, c in zip(bm.amplitudes(tr, 8.0), cmd.amplitudes))
        lag = max(abs(x / math.pi - 0.3) for x in bm.phase_lags(tr, 8.0))
        return amp, lag

    air = worst(ControlStack.default_corrector(3, 'air-pivot'))
    water = worst(ControlStack.default_corrector(3, 'water'))
    print('\nair pivot, 8-12 s: air prior amplitude %.3f lag %.4f pi; water prior %.3f %.4f pi'
          % (air + water))
    assert air[0] < 0.015 and air[1] < 0.005       # measured 0.004 and 0.0007 pi
    assert ControlStack.default_corrector(3, 'air-pivot').config.prior is priors('air-pivot')[0]
