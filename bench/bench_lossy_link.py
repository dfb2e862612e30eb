"""The lossy link's own cost to the gait, on simulated time (no host in the loop).

The graph's default closed loop (tuna_sim.stack: the cpg's gait corrector, one controller
core per joint) drives FishSimulator at the board's 100 Hz, and each control period loses
frames at random as the serial link at a byte-corruption rate r does (one flipped bit per
byte with probability r, so a frame of n bytes survives with probability (1 - r)^n):

- a TELEMETRY frame (45 B: 36 % lost at r = 0.01): no joint state, so no controller runs
  and no coil command goes out; the board holds its voltages for another period (the
  estimators miss that sample);
- a COIL_COMMAND frame (19 B: 17 % lost): the bridge sends one frame per joint command, each
  with every joint's latest voltage, in the order the commands come (random here); a joint's
  new voltage reaches the board if its own frame or any later one of the period arrives.

Everything else is the lockstep graph's step (the command applied 2 ms after the sample).
It prints per seed the amplitude errors (% of the command) and the phase-lag errors (pi rad)
over the second half, as bench_board_closed_loop.py does on wall time, and the worst:

    scripts/with-env python bench/bench_lossy_link.py [--rate 0.01] [--seeds 3]
        [--duration 16] [--loss both|telemetry|commands] [--min-update-rad R]

``--min-update-rad`` sets the gait corrector's smallest step for a Broyden update of its
Jacobian (tuna_cpg.swing_corrector; default 0.01 rad; a large value, e.g. 10, turns the
secant updates off): over the lossy link those updates are what loses the gait
(docs/control.md, *Lossy link*).
"""

import argparse
from dataclasses import replace
import math
import os
import sys
from typing import Optional

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_motion as bm  # noqa: E402
from tuna_common import constants  # noqa: E402
from tuna_cpg.swing_corrector import SwingCorrector  # noqa: E402
from tuna_joint_control import protocol as p  # noqa: E402
from tuna_sim.params import COMMAND_DELAY_S  # noqa: E402
from tuna_sim.simulator import FishSimulator  # noqa: E402
from tuna_sim.stack import ControlStack  # noqa: E402

GAIT = bm.GaitCommand(3.0, 0.3 * math.pi, (0.26, 0.26, 0.12), (0.0, 0.0, 0.0))


def frame_loss(rate: float, msg_id: int) -> float:
    """Probability that a frame of msg_id is lost at a byte-corruption rate (1 - (1-r)^n)."""
    return 1.0 - (1.0 - rate) ** (p.PAYLOAD_LEN[msg_id] + p.HEADER_LEN + p.CHECK_LEN)


def run(p_telemetry: float, p_command: float, duration: float, seed: int,
        min_update_rad: Optional[float] = None, min_det_ratio: Optional[float] = None) -> tuple:
    """One run; returns (amplitude errors %, lag errors pi, telemetry lost, frames lost).
    min_update_rad: the corrector's Broyden threshold (None: its default)."""
    cfg, corr = bm.gait_corrected()
    if min_update_rad is not None:
        corr = SwingCorrector(replace(corr.config, min_update_rad=min_update_rad))
    if min_det_ratio is not None:
        corr = SwingCorrector(replace(corr.config, min_det_ratio=min_det_ratio))
    sim = FishSimulator(bm._sim_params(constants.BUS_VOLTAGE_V, None, None), joints='em',
                        env='water', seed=seed, dt=0.001)
    stack = ControlStack.build(GAIT, 'closed_loop', 'fast', constants.BUS_VOLTAGE_V, sim.n,
                               0.5, config=cfg, corrector=corr, env='water')
    rng = np.random.default_rng(1000 + seed)
    h = 1.0 / constants.CONTROL_RATE_HZ
    period_ns = int(round(1e9 * h))
    steps = int(round(duration / h))
    n = sim.n
    board = np.zeros(n)   # the voltages the board holds
    angle = np.zeros((steps, n))
    phase = np.zeros((steps, n))
    t_arr = np.zeros(steps)
    estimate_t = [None] * n
    lost_tel = lost_cmd = 0
    for k in range(steps):
        t_ns, t = k * period_ns, k * h
        hall = sim.read_sensors().joint_angles
        step = stack.pipeline.step(t_ns)   # the cpg runs on its own timer
        if step is not None and step.refs is not None:
            stack.refs = step.refs
        refs = stack.refs
        if rng.random() < p_telemetry:
            lost_tel += 1
        else:
            volts = board.copy()
            for j, ctrl in enumerate(stack.controllers):
                out = ctrl.update(t, float(hall[j]), refs[j], measured_stamp=t)
                volts[j] = out.voltage
                est = out.estimate
                if est is not None and est.t != estimate_t[j]:
                    estimate_t[j] = est.t
                    stack.pipeline.add_estimate(j + 1, t_ns, est.amplitude, est.phase,
                                                bool(est.valid))
            order = rng.permutation(n)
            arrived = rng.random(n) >= p_command
            lost_cmd += int(n - arrived.sum())
            for pos, j in enumerate(order):
                if arrived[pos:].any():
                    board[j] = volts[j]
        t_arr[k] = t
        angle[k] = sim.joint_angles()
        phase[k] = [r.phase for r in refs]
        sim.step_command(h, board.copy(), refs[0].drive_mode, COMMAND_DELAY_S)
    zeros = np.zeros((steps, n))
    tr = bm.Trace(t_arr, angle, angle, phase, zeros, zeros, zeros, zeros,
                  np.zeros((steps, n, 3)))
    amps = [100.0 * (a / c - 1.0)
            for a, c in zip(bm.amplitudes(tr, duration / 2), GAIT.amplitudes)]
    lags = [(x - GAIT.phase_lag_rad) / math.pi for x in bm.phase_lags(tr, duration / 2)]
    return amps, lags, lost_tel / steps, lost_cmd


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rate', type=float, default=0.01, help='byte-corruption rate')
    ap.add_argument('--seeds', type=int, default=3)
    ap.add_argument('--duration', type=float, default=16.0, help='s of each run')
    ap.add_argument('--loss', choices=('both', 'telemetry', 'commands'), default='both')
    ap.add_argument('--min-update-rad', type=float, default=None,
                    help="the gait corrector's Broyden threshold (default: its own, 0.01)")
    ap.add_argument('--min-det-ratio', type=float, default=None,
                    help="the gait corrector's Broyden safeguard (default: its own)")
    a = ap.parse_args()
    p_tel = frame_loss(a.rate, p.MSG_TELEMETRY) if a.loss != 'commands' else 0.0
    p_cmd = frame_loss(a.rate, p.MSG_COIL_COMMAND) if a.loss != 'telemetry' else 0.0
    print('byte-corruption rate %g: telemetry frames lost %.1f %%, command frames %.1f %%'
          % (a.rate, 100 * p_tel, 100 * p_cmd))
    worst_a = worst_l = 0.0
    held = 0
    for seed in range(a.seeds):
        amps, lags, tel, cmd = run(p_tel, p_cmd, a.duration, seed, a.min_update_rad,
                                   a.min_det_ratio)
        worst_a = max(worst_a, max(abs(x) for x in amps))
        worst_l = max(worst_l, max(abs(x) for x in lags))
        held += max(abs(x) for x in amps) <= 5.0 and max(abs(x) for x in lags) <= 0.02
        print('seed %d: amplitude errors %s %%, lag errors %s pi (telemetry lost %.1f %%, '
              '%d command frames lost)' % (seed, ' '.join('%+.1f' % x for x in amps),
                                           ' '.join('%+.3f' % x for x in lags), 100 * tel,
                                           cmd), flush=True)
    print('worst over %d seeds: amplitude %.1f %%, lag %.3f pi; %d of %d within 5 %% and '
          '0.02 pi' % (a.seeds, worst_a, worst_l, held, a.seeds))
    return 0


if __name__ == '__main__':
    sys.exit(main())
