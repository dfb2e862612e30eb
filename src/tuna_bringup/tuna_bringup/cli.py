"""The `tuna` command: run, info, replay, report, sweep, topic, node, param, stop, gait,
heading, teleop, emulator (``./tuna --help``)."""

import argparse
import math
import os
import sys
from typing import Any, Dict, List, Optional

from tuna_common import constants

from . import config as config_mod


def _run_overrides(a: argparse.Namespace) -> Dict[str, Any]:
    o: Dict[str, Any] = {'gait': {}, 'sim': {}, 'controller': {}}
    for key, attr in (('duration', 'duration'), ('seed', 'seed'), ('backend', 'backend'),
                      ('port', 'port'), ('name', 'name'), ('domain_id', 'domain_id'),
                      ('runs_dir', 'runs_dir'), ('namespace', 'namespace')):
        v = getattr(a, attr)
        if v is not None:
            o[key] = v
    g = o['gait']
    if a.frequency is not None:
        g['frequency'] = a.frequency
    if a.phase_lag_pi is not None:
        g['phase_lag_pi'] = a.phase_lag_pi
    if a.amplitudes is not None:
        g['amplitudes'] = config_mod.parse_list(a.amplitudes, '--amplitudes')
    if a.offsets is not None:
        g['offsets'] = config_mod.parse_list(a.offsets, '--offsets')
    if a.drive_mode is not None:
        g['drive_mode'] = a.drive_mode
    for key, attr in (('joints', 'joints'), ('env', 'env'), ('bus_voltage', 'bus_voltage'),
                      ('timing', 'timing'), ('fin_joint', 'fin')):
        v = getattr(a, attr)
        if v is not None:
            o['sim'][key] = v
    if a.timing is not None:
        o['board_timing'] = a.timing   # --timing is the timing of whichever backend runs
    if a.controller_mode is not None:
        o['controller']['mode'] = a.controller_mode
    if a.estimator is not None:
        o['controller']['estimator'] = a.estimator
    if a.heading is not None:
        o['cpg'] = {'heading_mode': 'heading', 'heading_target': a.heading}
    view = _view_overrides(a)
    if view:
        o['view'] = view
    rec = {key: getattr(a, key) for key in ('max_bag_size', 'max_bag_duration')
           if getattr(a, key) is not None}
    if rec:
        o['recording'] = rec
    if a.amplitudes is not None and a.offsets is None:
        g['offsets'] = [0.0] * len(g['amplitudes'])
    return o


def _view_overrides(a: argparse.Namespace) -> Dict[str, Any]:
    """--view, and --view-port / --view-host, which imply it."""
    v: Dict[str, Any] = {}
    if a.view_port is not None:
        v['port'] = a.view_port
    if a.view_host is not None:
        v['host'] = a.view_host
    if a.view or v:
        v['enabled'] = True
    return v


def cmd_run(a: argparse.Namespace) -> int:
    from .launcher import launch
    try:
        cfg = config_mod.load_config(a.config, _run_overrides(a))
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    return launch(cfg, status=not a.no_status)


def cmd_info(a: argparse.Namespace) -> int:
    from .bagfile import format_info, RecordingError, RecordingReader
    try:
        info = RecordingReader(a.file).scan()
    except RecordingError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    print(format_info(info))
    return 0


def cmd_replay(a: argparse.Namespace) -> int:
    from .bagfile import RecordingError, RecordingReader
    try:
        RecordingReader(a.file)  # a bad file gets its one-line error before ROS starts
    except RecordingError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    from .replay_node import replay
    topics = [t for t in (a.topics or []) if t]
    view, proc = _view_overrides(a), None
    if view:
        from .view_node import start_process, stop_process
        try:
            v = config_mod.load_config(None, {'view': view})['view']
        except ValueError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2
        proc = start_process(v['host'], v['port'])
    try:
        return replay(a.file, rate=a.rate, loop=a.loop, topics=topics, start=a.start,
                      end=a.end or 0.0, wait=a.wait_for_subscribers)
    finally:
        if proc is not None:
            stop_process(proc)


def cmd_report(a: argparse.Namespace) -> int:
    from .bagfile import RecordingError
    from .report import make_report
    try:
        path = make_report(a.run, a.out or '')
    except (RecordingError, ValueError, OSError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    print(f'report written to {path} (and report.html beside it)')
    return 0


def cmd_sweep(a: argparse.Namespace) -> int:
    """Gait grid on the simulator core (tuna_sim.sweep), one CSV row per cell."""
    import time
    from tuna_sim import sweep
    try:
        freqs = config_mod.parse_list(a.frequencies, '--frequencies')
        lags = config_mod.parse_list(a.phase_lags_pi, '--phase-lags-pi')
        amps = (tuple(config_mod.parse_list(a.amplitudes, '--amplitudes'))
                if a.amplitudes else sweep.FIG17_AMPLITUDES)
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    from tuna_cpg.cpg import GaitLimits
    reasons = []
    f_max, lag_max = GaitLimits.max_frequency_hz, GaitLimits.max_phase_lag_rad / math.pi
    if not freqs or any(not 0.0 < f <= f_max for f in freqs):
        reasons.append(f'--frequencies must be in (0, {f_max:g}] Hz')
    if not lags or any(not 0.0 <= x <= lag_max for x in lags):
        reasons.append(f'--phase-lags-pi must be in [0, {lag_max:g}]')
    if a.duration <= 0.0:
        reasons.append('--duration must be positive')
    period = 1.0 / sweep.SweepConfig.control_rate
    steps = period / a.dt if math.isfinite(a.dt) and a.dt > 0.0 else 0.0
    if not (1e-4 <= a.dt <= 0.0025 and abs(steps - round(steps)) < 1e-6):
        reasons.append(f'--dt must divide the {period * 1e3:g} ms control period and lie in '
                       '[0.0001, 0.0025] s (the EM joints are unstable at 5 ms)')
    v_lo, v_hi = constants.BUS_VOLTAGE_RANGE_V
    if a.bus_voltage is not None and not v_lo <= a.bus_voltage <= v_hi:
        reasons.append(f'--bus-voltage must be in [{v_lo:g}, {v_hi:g}] V')
    if any(abs(x) > constants.JOINT_STOP_RAD for x in amps):
        reasons.append(f'--amplitudes beyond the {constants.JOINT_STOP_RAD:g} rad joint stop')
    from . import executor_cli
    reasons += executor_cli.problems(a)
    from tuna_sim.params import FishParams
    params = FishParams().with_fin_joint(a.fin)
    body = params.body.length
    if not (math.isfinite(a.tank_length) and a.tank_length > body):
        reasons.append(f'--tank-length must be longer than the fish ({body:.3f} m)')
    table = None
    if a.uncertainty is not None:
        from tuna_sim import uncertainty
        if not 2 <= a.uncertainty <= 1000:
            reasons.append('--uncertainty must be 2 .. 1000 parameter draws')
        table = uncertainty.stored()
        stale = table.stale(params)
        if stale:
            reasons.append('the stored parameter covariance (tuna_sim/param_covariance.py) was '
                           'computed at other values of ' + ', '.join(stale) + ': rerun '
                           'scripts/calibrate_sim.py --uncertainty --write')
    if reasons:
        print('error: ' + '; '.join(reasons), file=sys.stderr)
        return 2
    cfg = sweep.SweepConfig(duration=a.duration, dt=a.dt, joints=a.joints, env=a.env,
                            bus_voltage=(a.bus_voltage if a.bus_voltage is not None
                                         else sweep.SweepConfig.bus_voltage),
                            amplitudes=amps, controller_mode=a.controller_mode,
                            tank_length=a.tank_length, params=params)
    from tuna_sim.executors import ExecutorError
    t0 = time.monotonic()
    workers = min(a.workers or os.cpu_count() or 1, len(freqs) * len(lags))
    try:   # local: numba's cache loaded once here, before the workers fork
        executor = executor_cli.open_executor(a, workers,
                                              warm=lambda: sweep.warm_up(cfg, freqs[0], lags[0]))
    except ExecutorError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    t1 = time.monotonic()
    done = False
    try:
        if table is None:
            rows = sweep.run_grid(freqs, lags, cfg, progress=sweep.progress_bar(sys.stderr),
                                  executor=executor)
        else:
            rows = uncertainty.sweep_with_bands(freqs, lags, cfg, table, a.uncertainty,
                                                a.uncertainty_seed, executor=executor,
                                                progress=sweep.progress_bar(sys.stderr))
        done = True
    finally:
        executor.close(cancel=not done)
    if table is None:
        sweep.write_csv(rows, a.out)
    else:
        uncertainty.write_csv(rows, a.out)
    start = 'loading the compiled kernels' if a.executor == 'local' else 'connecting to Ray'
    print(f'{len(rows)} cells ({a.joints} joints, {a.env}, {a.fin} fin) in '
          f'{time.monotonic() - t1:.2f} s wall on {executor.describe()} (after '
          f'{t1 - t0:.2f} s {start}) -> {a.out}')
    if a.plot:
        png = a.out.rsplit('.', 1)[0] + '.png'
        sweep.plot(rows, png, f'{a.joints} joints, {a.env}, {a.fin} fin, {cfg.duration:g} s runs')
        print(f'plot -> {png}')
    return 0


def _add_view_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('--view', action='store_true',
                   help='serve the graph live to Foxglove (ws://127.0.0.1:8765, docs/view.md)')
    p.add_argument('--view-port', type=int, metavar='PORT',
                   help='port of the view (default 8765; implies --view)')
    p.add_argument('--view-host', metavar='HOST',
                   help='address the view binds to (default 127.0.0.1; implies --view)')


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='tuna', description='The tuna robot-fish workspace.')
    sub = p.add_subparsers(dest='command', required=True)

    d = config_mod.load_yaml(config_mod.default_config_path())  # the defaults, for the help
    dg, ds = d['gait'], d['sim']

    def listed(xs) -> str:
        return ','.join(f'{x:g}' for x in xs)

    r = sub.add_parser('run', help='run the graph (simulator or fish), record it, summarise')
    r.add_argument('--config', help='YAML file overriding the defaults')
    r.add_argument('--duration', type=float,
                   help=f'simulated seconds (default {d["duration"]:g}; 0: until Ctrl-C or '
                   'tuna stop)')
    r.add_argument('--frequency', type=float,
                   help=f'swing frequency, Hz (default {dg["frequency"]:g})')
    r.add_argument('--phase-lag-pi', type=float, help='phase lag between joints, units of pi '
                   f'(default {dg["phase_lag_pi"]:g})')
    r.add_argument('--amplitudes', help='joint amplitudes A1,A2,A3 (rad; default '
                   f'{listed(dg["amplitudes"])}; |offset| + amplitude <= '
                   f'{config_mod.JOINT_LIMIT:g})')
    r.add_argument('--offsets', help='joint zero offsets O1,O2,O3 (rad; default '
                   f'{listed(dg["offsets"])})')
    r.add_argument('--drive-mode', choices=config_mod.DRIVE_MODES)
    r.add_argument('--backend', choices=config_mod.BACKENDS)
    r.add_argument('--port', help='serial device of the hbridge backend')
    r.add_argument('--name', help='run folder name under runs/')
    r.add_argument('--seed', type=int)
    r.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID of this run')
    r.add_argument('--runs-dir', help='folder of run folders (default runs)')
    r.add_argument('--namespace', help='namespace of the fish (default /tuna)')
    r.add_argument('--joints', choices=config_mod.JOINT_MODES)
    r.add_argument('--env', choices=config_mod.ENVS)
    r.add_argument('--fin', choices=config_mod.FIN_JOINTS,
                   help='caudal fin: rigid, or passive on a spring-damper joint')
    r.add_argument('--bus-voltage', type=float,
                   help='H-bridge supply, V (default {:g}; {:g} to {:g})'.format(
                       ds['bus_voltage'], *constants.BUS_VOLTAGE_RANGE_V))
    r.add_argument('--timing', choices=config_mod.TIMINGS,
                   help="the simulator's (sim.timing, default lockstep), or with --backend "
                        "hbridge the board's (board_timing, default realtime; lockstep needs "
                        'tuna emulator --timing lockstep)')
    r.add_argument('--controller-mode', choices=config_mod.CONTROL_MODES)
    r.add_argument('--estimator', choices=config_mod.ESTIMATORS)
    r.add_argument('--heading', type=float, metavar='RAD',
                   help='hold this heading (rad, relative to the start) with the head gyro')
    r.add_argument('--max-bag-size', type=int, metavar='BYTES',
                   help='split the recording into <name>_<i>.mcap files of this size '
                   '(ros2 bag record -b; at least 1024; 0: one file, the default)')
    r.add_argument('--max-bag-duration', type=float, metavar='S',
                   help='split the recording into files of this span of receive time '
                   '(ros2 bag record -d; 0: no limit, the default)')
    r.add_argument('--no-status', action='store_true', help='no live status line')
    _add_view_arguments(r)
    r.set_defaults(func=cmd_run)

    i = sub.add_parser('info', help='what a recording holds (like ros2 bag info)')
    i.add_argument('file', help='.mcap file or run folder')
    i.set_defaults(func=cmd_info)

    rp = sub.add_parser('replay', help='republish a recording with its timing and /clock')
    rp.add_argument('file', help='.mcap file or run folder')
    rp.add_argument('--rate', type=float, default=1.0, help='speed factor (default 1)')
    rp.add_argument('--loop', action='store_true')
    rp.add_argument('--topics', nargs='*', help='only these topics')
    rp.add_argument('--start', type=float, default=0.0, help='start offset, s')
    rp.add_argument('--end', type=float, default=None, help='end offset, s')
    rp.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='S',
                    help='wait up to S s until every topic has a subscriber')
    _add_view_arguments(rp)
    rp.set_defaults(func=cmd_replay)

    rep = sub.add_parser('report', help='report.md and report.html (plots, the swim) of a run')
    rep.add_argument('run', help='run folder (runs/<name>)')
    rep.add_argument('--out', help='folder for the reports and figures (default: the run folder)')
    rep.set_defaults(func=cmd_report)

    sw = sub.add_parser('sweep', help='gait grid on the simulator core, CSV (and PNG)')
    sw.add_argument('--frequencies', default='1,2,3,4,5', help='Hz, comma separated')
    sw.add_argument('--phase-lags-pi', default='0,0.1,0.2,0.3,0.4,0.5',
                    help='phase lags in units of pi, comma separated')
    sw.add_argument('--duration', type=float, default=10.0, help='simulated s per cell')
    sw.add_argument('--dt', type=float, default=0.002, help='integrator step, s (default 0.002)')
    sw.add_argument('--joints', choices=config_mod.JOINT_MODES, default='ideal')
    sw.add_argument('--env', choices=config_mod.ENVS, default='water')
    sw.add_argument('--fin', choices=config_mod.FIN_JOINTS, default='rigid',
                    help='caudal fin: rigid, or passive on a spring-damper joint')
    sw.add_argument('--bus-voltage', type=float, help='H-bridge supply, V (default '
                    f'{constants.BUS_VOLTAGE_V:g})')
    sw.add_argument('--amplitudes', help='joint amplitudes A1,A2,A3 (rad; default Fig. 17: '
                    f'{listed(constants.FIG17_AMPLITUDES_RAD)})')
    sw.add_argument('--controller-mode', choices=config_mod.CONTROL_MODES,
                    default='open_loop', help='em joints: joint controller mode')
    sw.add_argument('--tank-length', type=float, default=1.5,
                    help='tank of the tank_speed_mps trial, m (default 1.5, the paper\'s)')
    sw.add_argument('--workers', type=int, default=None,
                    help='local processes (default: cores); with --executor ray, at most this '
                    'many cells at once')
    from .executor_cli import add_arguments as add_executor_arguments
    add_executor_arguments(sw, 'cells')
    sw.add_argument('--uncertainty', type=int, nargs='?', const=16, default=None, metavar='N',
                    help='also run every cell at N draws (default 16) of the calibrated '
                    'parameters\' stored covariance; CSV gains speed_mps_{mean,std,p5,p95} '
                    'and tank_speed_mps_{...} over the draws (docs/calibration.md)')
    sw.add_argument('--uncertainty-seed', type=int, default=0,
                    help='seed of the parameter draws (default 0)')
    sw.add_argument('--out', required=True, help='CSV file')
    sw.add_argument('--plot', action='store_true', help='also write FILE.png (matplotlib)')
    sw.set_defaults(func=cmd_sweep)

    from .introspect import add_parsers as add_introspection
    add_introspection(sub)   # topic, node, param
    from .lifecycle import add_parsers as add_lifecycle
    add_lifecycle(sub)       # lifecycle, arm, disarm
    from .live import add_parsers as add_live
    add_live(sub)            # stop, gait, heading
    from .teleop import add_parser as add_teleop
    add_teleop(sub)
    from .optimize_cli import add_parser as add_optimize
    add_optimize(sub)        # optimize (tuna_sim.optimize)

    # The board emulator keeps its own options (tuna_sim.emulator); main() hands them over.
    sub.add_parser('emulator', add_help=False,
                   help='emulate the H-bridge board on a pty: emulator --link PATH '
                        '[--fault-rate R] ... (./tuna emulator --help)')
    return p


def cmd_emulator(argv: List[str]) -> int:
    from tuna_sim.emulator import main as emulator_main
    return emulator_main(argv)


def main(argv: Optional[List[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == 'emulator':
        return cmd_emulator(argv[1:])
    args = build_parser().parse_args(argv)
    if getattr(args, 'rate', 1.0) is not None and getattr(args, 'rate', 1.0) <= 0:
        print('error: --rate must be positive', file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
