"""The `tuna` command: run, info, replay (``./tuna --help``)."""

import argparse
import sys
from typing import Any, Dict, List, Optional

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
                      ('timing', 'timing')):
        v = getattr(a, attr)
        if v is not None:
            o['sim'][key] = v
    if a.controller_mode is not None:
        o['controller']['mode'] = a.controller_mode
    if a.estimator is not None:
        o['controller']['estimator'] = a.estimator
    if a.amplitudes is not None and a.offsets is None:
        g['offsets'] = [0.0] * len(g['amplitudes'])
    return o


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
    return replay(a.file, rate=a.rate, loop=a.loop, topics=topics, start=a.start,
                  end=a.end or 0.0, wait=a.wait_for_subscribers)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='tuna', description='The tuna robot-fish workspace.')
    sub = p.add_subparsers(dest='command', required=True)

    r = sub.add_parser('run', help='run the graph (simulator or fish), record it, summarise')
    r.add_argument('--config', help='YAML file overriding the defaults')
    r.add_argument('--duration', type=float, help='simulated seconds (default 10)')
    r.add_argument('--frequency', type=float, help='swing frequency, Hz')
    r.add_argument('--phase-lag-pi', type=float, help='phase lag between joints, units of pi')
    r.add_argument('--amplitudes', help='joint amplitudes A1,A2,A3 (rad)')
    r.add_argument('--offsets', help='joint zero offsets O1,O2,O3 (rad)')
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
    r.add_argument('--bus-voltage', type=float, help='H-bridge supply, V')
    r.add_argument('--timing', choices=config_mod.TIMINGS)
    r.add_argument('--controller-mode', choices=config_mod.CONTROL_MODES)
    r.add_argument('--estimator', choices=config_mod.ESTIMATORS)
    r.add_argument('--no-status', action='store_true', help='no live status line')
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
    rp.set_defaults(func=cmd_replay)
    return p


def main(argv: Optional[List[str]] = None) -> int:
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
