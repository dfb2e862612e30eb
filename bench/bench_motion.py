"""Motion benchmark: CPG core -> one controller core per joint -> FishSimulator, in one process.

The same cores the nodes run, stepped the way the lockstep graph steps them: at t_k the
simulator's Hall readings and the CPG references of t_k go to the controllers, whose voltages
are held over [t_k, t_k + 1 / control_rate].

  scripts/with-env python bench/bench_motion.py [--quick]

prints the table of docs/control.md (items 1-3 of the motion issue). The functions are also
used by src/tuna_joint_control/test/test_motion.py.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace
import math
import sys
import time
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from tuna_common import constants
from tuna_cpg.cpg import GaitCommand
from tuna_cpg.swing_corrector import SwingCorrector
from tuna_joint_control.controller import JointControllerConfig
from tuna_sim.params import COMMAND_DELAY_S, DisturbanceParams, FishParams
from tuna_sim.simulator import FishSimulator
from tuna_sim.stack import ControlStack

CONTROL_RATE = constants.CONTROL_RATE_HZ
DEG = math.pi / 180.0


@dataclass
class Trace:
    """Recorded run: t (s), true angles (rad), Hall angles (rad), reference phase (rad),
    reference amplitude/offset/frequency, voltages (V), per-joint controller outputs."""

    t: np.ndarray
    angle: np.ndarray
    hall: np.ndarray
    phase: np.ndarray
    amplitude: np.ndarray
    offset: np.ndarray
    frequency: np.ndarray
    voltage: np.ndarray
    corrections: np.ndarray
    wall_s: float = 0.0
    extra: dict = field(default_factory=dict)


def _sim_params(bus: float, dist: Optional[DisturbanceParams],
                hall_noise: Optional[float]) -> FishParams:
    base = FishParams()
    p = replace(base, joint=replace(base.joint, v_bus=bus))
    if hall_noise is not None:
        p = replace(p, sensors=replace(p.sensors, hall_noise=hall_noise))
    if dist is not None:
        p = replace(p, disturbance=dist)
    return p


def run_motion(commands: Sequence[Tuple[float, GaitCommand]], duration: float,
               mode: str = 'closed_loop', estimator: str = 'fast',
               bus: float = constants.BUS_VOLTAGE_V,
               disturbance: Optional[DisturbanceParams] = None,
               hall_noise: Optional[float] = None, seed: int = 0, dt: float = 0.001,
               config: Optional[Callable[[int], JointControllerConfig]] = None,
               convergence_time: float = 0.5,
               corrector: Optional[SwingCorrector] = None,
               outages: Sequence[Tuple[float, float, Sequence[int]]] = (),
               env: str = 'water') -> Trace:
    """Run the chain; ``commands`` = [(t_start, GaitCommand), ...] (first at t = 0).

    ``outages`` = [(t_start s, duration s, joints 0-based), ...]: those joints' feedback is
    lost (their controllers see no reading) and their coils are off, as when the board's
    link drops and the bridge times out. ``env`` 'water' or 'air-pivot'.

    With a ``corrector`` (tuna_cpg.swing_corrector) the servo references are corrected the
    way the CPG node corrects them: each joint's swing estimate is fed to it, it steps at
    each control step, and its smoothed correction is added to the CPG output."""
    sim = FishSimulator(_sim_params(bus, disturbance, hall_noise), joints='em', env=env,
                        seed=seed, dt=dt)
    n = sim.n
    pending = sorted(commands, key=lambda c: c[0])
    stack = ControlStack.build(pending.pop(0)[1], mode, estimator, bus, n, convergence_time,
                               config=config, corrector=corrector, env=env)
    h = 1.0 / CONTROL_RATE
    period_ns = int(round(1e9 / CONTROL_RATE))
    steps = int(round(duration * CONTROL_RATE))
    rec = {k: np.zeros((steps, n)) for k in ('angle', 'hall', 'phase', 'amplitude', 'offset',
                                             'frequency', 'voltage')}
    corr = np.zeros((steps, n, 3))
    t_arr = np.zeros(steps)
    wall = time.perf_counter()
    for k in range(steps):
        t = k * h
        if pending and t + 1e-9 >= pending[0][0]:
            stack.set_command(pending.pop(0)[1])
        hall = sim.read_sensors().joint_angles
        lost = {j for t0, d, js in outages if t0 <= t < t0 + d for j in js}
        step = stack.control(k * period_ns, [None if j in lost else hall[j] for j in range(n)])
        step.volts[list(lost)] = 0.0
        refs = step.refs
        for i, out in enumerate(step.outputs):
            corr[k, i] = (out.amplitude_correction, out.offset_correction, out.phase_advance)
        t_arr[k] = t
        rec['angle'][k] = sim.joint_angles()
        rec['hall'][k] = hall
        rec['phase'][k] = [r.phase for r in refs]
        rec['amplitude'][k] = [r.amplitude for r in refs]
        rec['offset'][k] = [r.offset for r in refs]
        rec['frequency'][k] = [r.frequency_hz for r in refs]
        rec['voltage'][k] = step.volts
        sim.step_command(h, step.volts, refs[0].drive_mode, COMMAND_DELAY_S)
    return Trace(t_arr, rec['angle'], rec['hall'], rec['phase'], rec['amplitude'],
                 rec['offset'], rec['frequency'], rec['voltage'], corr,
                 time.perf_counter() - wall)


# ---------------------------------------------------------------------- analysis
def cycle_fits(tr: Trace, joint: int, t_from: float = 0.0, t_to: float = math.inf,
               signal: str = 'angle') -> np.ndarray:
    """Per reference cycle least-squares fit of the joint angle against the joint's CPG phase.

    Rows (t_end, amplitude, offset, phase (rad, + = leads the reference), amplitude_cmd,
    offset_cmd, absolute phase p with theta = c + A sin(phi_1 + p) against joint 1's phase).
    """
    y = getattr(tr, signal)[:, joint]
    ph = tr.phase[:, joint]
    ph1 = tr.phase[:, 0]
    unwrapped = np.unwrap(ph)
    mask = (tr.t >= t_from) & (tr.t <= t_to)
    idx = np.nonzero(mask)[0]
    if idx.size < 4:
        return np.zeros((0, 7))
    cyc = np.floor((unwrapped - unwrapped[idx[0]]) / (2 * math.pi)).astype(int)
    rows = []
    for c in np.unique(cyc[idx]):
        sel = idx[cyc[idx] == c]
        if sel.size < 8 or (unwrapped[sel[-1]] - unwrapped[sel[0]]) < 2 * math.pi * 0.9:
            continue
        rows.append((tr.t[sel[-1]],) + _fit(y[sel], ph[sel])
                    + (float(np.mean(tr.amplitude[sel, joint])),
                       float(np.mean(tr.offset[sel, joint])),
                       _fit(y[sel], ph1[sel])[2]))
    return np.array(rows)


def step_overshoot(tr: Trace, steps: Sequence[Tuple[float, GaitCommand]], joint: int,
                   t_from: float = 5.0) -> float:
    """Worst overshoot of the joint's swing amplitude over the gait steps, as a fraction of
    the commanded amplitude (the classic step-response overshoot).

    Per reference cycle the angle is fitted with c0 + c1 (t - tm) + A sin(phi + p) (the drift
    term keeps an offset ramp out of A). After a step from A_old to A_new, with d the sign of
    A_new - A_old, overshoot = max over the cycles until the next step of d (A - A_new) / A_new;
    where the amplitude command does not change (frequency and offset steps) d = +1: any excess
    above the command counts.
    """
    y = tr.angle[:, joint]
    un = np.unwrap(tr.phase[:, joint])
    idx = np.nonzero(tr.t >= t_from)[0]
    cyc = np.floor((un - un[idx[0]]) / (2 * math.pi)).astype(int)
    fits = []
    for c in np.unique(cyc[idx]):
        sel = idx[cyc[idx] == c]
        if sel.size < 8 or (un[sel[-1]] - un[sel[0]]) < 2 * math.pi * 0.9:
            continue
        t = tr.t[sel]
        basis = np.column_stack([np.ones(sel.size), t - t.mean(), np.sin(tr.phase[sel, joint]),
                                 np.cos(tr.phase[sel, joint])])
        coef, *_ = np.linalg.lstsq(basis, y[sel], rcond=None)
        fits.append((t[-1], math.hypot(coef[2], coef[3])))
    worst = 0.0
    for k in range(1, len(steps)):
        t0 = steps[k][0]
        t1 = steps[k + 1][0] if k + 1 < len(steps) else math.inf
        a_old, a_new = steps[k - 1][1].amplitudes[joint], steps[k][1].amplitudes[joint]
        d = 1.0 if a_new >= a_old else -1.0
        for t_end, amp in fits:
            if t0 < t_end <= t1:
                worst = max(worst, d * (amp - a_new) / a_new)
    return worst


def _fit(y: np.ndarray, ph: np.ndarray) -> Tuple[float, float, float]:
    basis = np.column_stack([np.ones_like(ph), np.sin(ph), np.cos(ph)])
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return (float(math.hypot(coef[1], coef[2])), float(coef[0]),
            float(math.atan2(coef[2], coef[1])))


def steady_errors(tr: Trace, joint: int, t_from: float, t_to: float = math.inf) -> dict:
    """RMS amplitude and offset error (rad) over the cycles in [t_from, t_to]."""
    f = cycle_fits(tr, joint, t_from, t_to)
    return {'amp_rms': float(np.sqrt(np.mean((f[:, 1] - f[:, 4]) ** 2))),
            'off_rms': float(np.sqrt(np.mean((f[:, 2] - f[:, 5]) ** 2))),
            'amp_mean': float(np.mean(f[:, 1] - f[:, 4])),
            'off_mean': float(np.mean(f[:, 2] - f[:, 5])),
            'cycles': int(f.shape[0])}


def settling_time(tr: Trace, joint: int, amp_tol: float, off_tol: float,
                  t_end: Optional[float] = None, smooth: int = 4) -> float:
    """First cycle end after which every cycle's amplitude and offset errors stay within the
    tolerances (rad) until t_end; inf if never."""
    f = cycle_fits(tr, joint, 0.0, math.inf if t_end is None else t_end)
    # Errors averaged over ``smooth`` cycles, so single-cycle sensor jitter is not "unsettled".
    kern = np.ones(smooth) / smooth
    amp_e = np.convolve(f[:, 1] - f[:, 4], kern, mode='same')
    off_e = np.convolve(f[:, 2] - f[:, 5], kern, mode='same')
    ok = (np.abs(amp_e) <= amp_tol) & (np.abs(off_e) <= off_tol)
    if not ok[-1]:
        return math.inf
    bad = np.nonzero(~ok)[0]
    return float(f[0, 0] if bad.size == 0 else f[bad[-1] + 1, 0])


def window_error(tr: Trace, joint: int, t_from: float) -> Tuple[float, float]:
    """Amplitude and offset error (rad) of one fit over every sample after t_from."""
    mask = tr.t >= t_from
    a, o, _ = _fit(tr.angle[mask, joint], tr.phase[mask, joint])
    return (a - float(np.mean(tr.amplitude[mask, joint])),
            o - float(np.mean(tr.offset[mask, joint])))


def group_errors(tr: Trace, joint: int, t_from: float, t_to: float = math.inf,
                 window: float = 10.24, hop: float = 1.0) -> dict:
    """Amplitude and offset errors (rad) as the paper measured them: one fit per group of
    ``window`` s (1024 samples at 100 Hz) of the true joint angle against its CPG phase,
    groups starting every ``hop`` s inside [t_from, t_to]; RMS and worst over the groups."""
    t_end = min(t_to, float(tr.t[-1]))
    amp, off = [], []
    start = t_from
    while start + window <= t_end + 1e-9:
        m = (tr.t >= start) & (tr.t < start + window)
        a, o, _ = _fit(tr.angle[m, joint], tr.phase[m, joint])
        amp.append(a - float(np.mean(tr.amplitude[m, joint])))
        off.append(o - float(np.mean(tr.offset[m, joint])))
        start += hop
    amp_a, off_a = np.array(amp), np.array(off)
    return {'amp_rms': float(np.sqrt(np.mean(amp_a ** 2))),
            'off_rms': float(np.sqrt(np.mean(off_a ** 2))),
            'amp_max': float(np.max(np.abs(amp_a))), 'off_max': float(np.max(np.abs(off_a))),
            'groups': int(amp_a.size)}


def phase_lags(tr: Trace, t_from: float) -> List[float]:
    """Measured lag (rad) of joint i+1 behind joint i from whole-window fits at the CPG phase."""
    n = tr.angle.shape[1]
    mask = tr.t >= t_from
    p = [_fit(tr.angle[mask, i], tr.phase[mask, 0])[2] for i in range(n)]
    return [float((p[i] - p[i + 1] + math.pi) % (2 * math.pi) - math.pi) for i in range(n - 1)]


def amplitudes(tr: Trace, t_from: float) -> List[float]:
    mask = tr.t >= t_from
    return [_fit(tr.angle[mask, i], tr.phase[mask, 0])[0] for i in range(tr.angle.shape[1])]


# ---------------------------------------------------------------------- experiments
SINGLE_JOINT = GaitCommand(2.0, 0.0, (6.0 * DEG, 0.0, 0.0), (0.0, 0.0, 0.0))
DISTURBANCE = DisturbanceParams(offset_torque=(0.04, 0.0, 0.0), extra_viscous=(0.01, 0.0, 0.0),
                                extra_coulomb=(0.01, 0.0, 0.0), heating=True,
                                thermal_resistance=40.0, speedup=20.0)


def gait_corrected() -> Tuple[Callable[[int], JointControllerConfig], SwingCorrector]:
    """The graph's default closed loop: the cpg node's gait-level corrector and controllers
    with only their offset loops (swing_loop 'gait')."""
    from tuna_cpg.swing_corrector import SwingCorrectorConfig
    from tuna_cpg.swing_prior import CORRECTION_PRIOR, PRIOR

    def config(i: int, bus: float = constants.BUS_VOLTAGE_V) -> JointControllerConfig:
        return JointControllerConfig(mode='closed_loop', swing_loop='gait', bus_voltage=bus)

    return config, SwingCorrector(SwingCorrectorConfig(prior=PRIOR,
                                                       correction_prior=CORRECTION_PRIOR))


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='shorter runs')
    ap.add_argument('--only', default='', help='comma list of items 1,2,3')
    args = ap.parse_args(argv)
    only = set(args.only.split(',')) if args.only else {'1', '2', '3'}
    if '1' in only:
        for mode, est, dur in (('open_loop', 'fast', 60.0), ('closed_loop', 'fast', 60.0),
                               ('closed_loop', 'paper', 120.0)):
            tr = run_motion([(0.0, SINGLE_JOINT)], dur, mode, est, disturbance=DISTURBANCE)
            e = steady_errors(tr, 0, dur - 20.0)
            g = group_errors(tr, 0, dur - 20.0)
            ts = settling_time(tr, 0, 0.1 * DEG, 0.25 * DEG)
            # The same run without Hall noise: the per-cycle floor that noise sets.
            quiet = run_motion([(0.0, SINGLE_JOINT)], dur, mode, est, disturbance=DISTURBANCE,
                               hall_noise=0.0)
            q = steady_errors(quiet, 0, dur - 20.0)
            print('item1 %-11s %-5s last 20 s: per-group (10.24 s) rms amp %.4f deg, off %.4f '
                  'deg; per-cycle rms amp %.4f deg, off %.4f deg (without Hall noise %.4f / '
                  '%.4f); settle %.1f s; max |V| %.1f'
                  % (mode, est, g['amp_rms'] / DEG, g['off_rms'] / DEG, e['amp_rms'] / DEG,
                     e['off_rms'] / DEG, q['amp_rms'] / DEG, q['off_rms'] / DEG, ts,
                     float(np.max(np.abs(tr.voltage)))))
            sys.stdout.flush()
    if '2' in only:
        for mode in ('open_loop', 'closed_loop', 'corrected'):
            if mode == 'corrected':
                cfg, corr = gait_corrected()
                tr = run_motion([(0.0, PHASE_GAIT)], 20.0, bus=35.0,
                                config=lambda i: cfg(i, 35.0), corrector=corr)
            else:
                tr = run_motion([(0.0, PHASE_GAIT)], 20.0, mode, 'fast', bus=35.0)
            lags = phase_lags(tr, 15.0)
            amps = amplitudes(tr, 15.0)
            print('item2 %-11s 5 Hz 35 V: lags %s pi (cmd 0.300), amplitudes %s rad, max |V| %.1f'
                  % (mode, ' '.join('%.3f' % (x / math.pi) for x in lags),
                     ' '.join('%.3f' % x for x in amps), float(np.max(np.abs(tr.voltage)))))
            sys.stdout.flush()
    if '3' in only:
        for mode in ('closed_loop', 'corrected'):
            if mode == 'corrected':
                cfg, corr = gait_corrected()
                tr = run_motion(STEPS, 40.0, config=cfg, corrector=corr)
            else:
                tr = run_motion(STEPS, 40.0, 'closed_loop', 'fast')
            worst = 0.0
            lag = 0.0
            for i in range(3):
                f = cycle_fits(tr, i, 5.0)
                lag = max(lag, float(np.max((f[:, 1] - f[:, 4]) / f[:, 4])))
                worst = max(worst, step_overshoot(tr, STEPS, i))
            print('item3 %-11s steps 2->4 Hz, amplitude, offset: worst overshoot %.1f %% of the '
                  'command; largest excess over the CPG\'s instantaneous amplitude %.1f %%; '
                  'max |V| %.2f (bus %g)'
                  % (mode, 100 * worst, 100 * lag, float(np.max(np.abs(tr.voltage))),
                     constants.BUS_VOLTAGE_V))
            sys.stdout.flush()
    return 0


PHASE_GAIT = GaitCommand(5.0, constants.FIG17_PHASE_LAG_PI * math.pi,
                         constants.FIG17_AMPLITUDES_RAD, (0.0, 0.0, 0.0))
STEPS = [(0.0, GaitCommand(2.0, 0.3 * math.pi, (0.2, 0.2, 0.1), (0.0, 0.0, 0.0))),
         (10.0, GaitCommand(4.0, 0.3 * math.pi, (0.2, 0.2, 0.1), (0.0, 0.0, 0.0))),
         (20.0, GaitCommand(4.0, 0.3 * math.pi, (0.15, 0.15, 0.08), (0.0, 0.0, 0.0))),
         (30.0, GaitCommand(4.0, 0.3 * math.pi, (0.15, 0.15, 0.08), (0.1, 0.1, 0.05)))]


if __name__ == '__main__':
    raise SystemExit(main())
