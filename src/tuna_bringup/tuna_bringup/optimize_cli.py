"""`tuna optimize`: the gait search of tuna_sim.optimize from the command line (the flags,
their refusals, the outputs); the search itself is in the core."""

import argparse
import math
import os
import secrets
import sys
import time
from typing import List, Optional, Tuple

from tuna_common import constants

from . import config as config_mod


def _range(text: Optional[str], what: str, reasons: List[str]
           ) -> Optional[Tuple[float, float]]:
    if text is None:
        return None
    try:
        vals = config_mod.parse_list(text, what)
    except ValueError as exc:
        reasons.append(str(exc))
        return None
    if len(vals) != 2:
        reasons.append(f'{what} must be two numbers LO,HI (got {text!r})')
        return None
    return (vals[0], vals[1])


def cmd_optimize(a: argparse.Namespace) -> int:
    from tuna_sim import optimize as opt
    from tuna_sim import sweep
    reasons: List[str] = []
    if a.objective not in opt.OBJECTIVES:
        reasons.append(f'--objective must be one of {", ".join(opt.OBJECTIVES)} (got '
                       f'{a.objective!r})')
    if a.trials < 1:
        reasons.append('--trials must be at least 1')
    from . import executor_cli
    reasons += executor_cli.problems(a)
    if a.batch < 1:
        reasons.append('--batch must be at least 1')
    if not (math.isfinite(a.duration) and a.duration > 0.0):
        reasons.append('--duration must be positive')
    period = 1.0 / sweep.SweepConfig.control_rate
    steps = period / a.dt if math.isfinite(a.dt) and a.dt > 0.0 else 0.0
    if not (1e-4 <= a.dt <= 0.0025 and abs(steps - round(steps)) < 1e-6):
        reasons.append(f'--dt must divide the {period * 1e3:g} ms control period and lie in '
                       '[0.0001, 0.0025] s (the EM joints are unstable at 5 ms)')
    space = opt.SearchSpace()
    changes = {}
    for flag, key in (('frequency_range', 'frequency_hz'), ('phase_lag_range', 'phase_lag_pi'),
                      ('amplitude_range', 'amplitude_rad'),
                      ('bus_voltage_range', 'bus_voltage_v')):
        r = _range(getattr(a, flag), '--' + flag.replace('_', '-'), reasons)
        if r is not None:
            changes[key] = r
    if a.bus_voltage is not None:
        if 'bus_voltage_v' in changes:
            reasons.append('--bus-voltage and --bus-voltage-range exclude each other')
        changes['fixed_bus_voltage_v'] = a.bus_voltage
    if a.drive_mode != 'search':
        changes['drive_modes'] = (a.drive_mode,)
    space = opt.SearchSpace(**dict(vars(space), **changes))
    cfg = opt.make_config(a.objective if a.objective in opt.OBJECTIVES else 'speed',
                          duration=a.duration, dt=a.dt, fin=a.fin,
                          controller_mode=a.controller_mode, seed=a.seed, space=space,
                          min_speed_mps=a.min_speed, sampler=a.sampler, batch=a.batch)
    reasons += [why for why in cfg.problems()
                if not why.startswith('objective') and not why.startswith('batch')]
    if reasons:
        print('error: ' + '; '.join(reasons), file=sys.stderr)
        return 2
    from tuna_sim.executors import ExecutorError
    workers = a.workers or os.cpu_count() or 1
    t0 = time.monotonic()
    try:
        executor = executor_cli.open_executor(a, workers,
                                              warm=lambda: sweep.warm_up(cfg.cell, 3.0, 0.3))
    except ExecutorError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    os.makedirs(a.out, exist_ok=True)
    storage = opt.storage_url(a.out, a.storage)
    try:
        study = opt.open_study(cfg, storage, a.study_name)
    except ValueError as exc:
        executor.close()
        print(f'error: {exc}', file=sys.stderr)
        return 2
    before = len(study.trials)
    if a.storage is None:
        stale = opt.fail_stale(study)   # an RDB's running trials may be another process's
        if stale:
            print(f'{stale} trials left running by an interrupted run marked failed',
                  file=sys.stderr)
    interrupted = False
    try:
        # A --storage study may be shared with other processes: a salt of this one's own.
        opt.run_trials(study, cfg, a.trials, executor,
                       progress=opt.progress_line(sys.stderr, cfg.objective),
                       salt=secrets.randbits(32) if a.storage else None)
    except KeyboardInterrupt:
        interrupted = True   # the trials under way are told failed; the rest is kept
    finally:
        executor.close(cancel=interrupted)
    if interrupted and a.storage is None:
        opt.fail_stale(study)   # one cut between ask and tell, in DIR's own study
    t1 = time.monotonic()
    best, paths = opt.write_outputs(study, cfg, a.out)
    total = len(study.trials)
    if interrupted:
        print(f'\ninterrupted: {total - before} trials added ({total} in the study), the ones '
              f'under way failed; the outputs are written -> {a.out}', file=sys.stderr)
        return 130
    print(f'{a.trials} trials of {a.duration:g} s ({before} before, {total} in the study) on '
          f'{executor.describe()} in {t1 - t0:.1f} s -> {a.out}')
    if best is None:
        print('no feasible trial: no best.yaml (every gait broke a limit or failed; see '
              'trials.csv)')
        return 1
    name, _, unit = opt.OBJECTIVES[cfg.objective]
    print(f'best: trial {best.number}, {name} {best.value:.5g}{" " + unit if unit else ""} '
          f'-> {os.path.join(a.out, "best.yaml")} (tuna run --config it)')
    return 0


def add_parser(sub) -> None:
    from tuna_sim import optimize as opt
    from tuna_sim.node_params import SIM
    o = sub.add_parser('optimize', help='search the gait for speed or cost of transport '
                       'within the limits (optuna; best.yaml, trials.csv, plots)')
    o.add_argument('--objective', required=True,
                   help=f'{" | ".join(opt.OBJECTIVES)} (maximise speed, minimise cost)')
    o.add_argument('--trials', type=int, default=50, help='trials to add (default 50)')
    o.add_argument('--workers', type=int, default=None,
                   help='local processes (default: cores); with --executor ray, at most this '
                   'many trials at once; the trials do not depend on it')
    from .executor_cli import add_arguments as add_executor_arguments
    add_executor_arguments(o, 'trials')
    o.add_argument('--storage', help='optuna storage URL, e.g. an RDB that many processes '
                   'share (their trials then depend on the timing); default the SQLite file '
                   'DIR/optuna.db (reproducible)')
    o.add_argument('--study-name', default=opt.STUDY_NAME)
    o.add_argument('--seed', type=int, default=0, help='sampler and sensor noise seed')
    o.add_argument('--out', required=True, help='folder: best.yaml, trials.csv, plots, study')
    o.add_argument('--sampler', choices=opt.SAMPLERS, default='tpe')
    o.add_argument('--batch', type=int, default=8,
                   help='trials asked at once (default 8): at most this many run in '
                   'parallel; the trials depend on it, not on --workers')
    o.add_argument('--duration', type=float, default=10.0, help='simulated s per trial')
    o.add_argument('--dt', type=float, default=SIM['dt'].default,
                   help=f'integrator step, s (default {SIM["dt"].default:g}, the run\'s)')
    o.add_argument('--fin', choices=config_mod.FIN_JOINTS, default='rigid')
    o.add_argument('--controller-mode', choices=config_mod.CONTROL_MODES,
                   default='closed_loop')
    o.add_argument('--frequency-range', metavar='LO,HI',
                   help='Hz (default {:g},{:g})'.format(*opt.SearchSpace.frequency_hz))
    o.add_argument('--phase-lag-range', metavar='LO,HI',
                   help='units of pi (default {:g},{:g})'.format(*opt.SearchSpace.phase_lag_pi))
    o.add_argument('--amplitude-range', metavar='LO,HI',
                   help='rad, each joint (default {:g},{:g})'.format(
                       *opt.SearchSpace.amplitude_rad))
    o.add_argument('--drive-mode', choices=config_mod.DRIVE_MODES + ('search',),
                   default='search', help='fixed, or searched (default)')
    o.add_argument('--bus-voltage', type=float,
                   help=f'fixed supply, V (default {constants.BUS_VOLTAGE_V:g})')
    o.add_argument('--bus-voltage-range', metavar='LO,HI',
                   help='search the supply, V (within {:g},{:g})'.format(
                       *constants.BUS_VOLTAGE_RANGE_V))
    o.add_argument('--min-speed', type=float, default=0.05,
                   help='cost_of_transport: slowest feasible swim, m/s (default 0.05)')
    o.set_defaults(func=cmd_optimize)
