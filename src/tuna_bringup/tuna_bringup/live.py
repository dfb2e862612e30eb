"""`tuna stop | gait | heading`: commands to a running graph, from another terminal.

- ``stop`` calls the launcher's ``launcher/stop`` service: the run ends as after Ctrl-C (coils
  off, the graph stopped in order, the recording closed, the summary written); it then waits
  until the launcher has left the graph (``--no-wait``: not).
- ``gait`` sets the given gait keys, and only those, on the cpg through its parameter service
  (one atomic set): the cpg merges them into the gait it runs and checks the whole as for any
  command; its answer is printed, with the reason of a refusal.
- ``heading RAD`` / ``heading --off``: the cpg's heading loop, the same way.

Each finds the graph within ``--timeout`` (discovery without a daemon takes seconds) or says
so in one line; exit 0 when done or accepted, 1 on a refusal or when nothing answers, 2 for
arguments refused before anything is asked. The ROS side is introspect.Session; what is
asked and what is printed is built ROS-free here (gait_changes, describe_gait).
"""

import argparse
import math
import sys
import time
from typing import Any, Dict, Optional

from .config import parse_list
from .introspect import DEFAULT_TIMEOUT_S
STOP_WAIT_S = 300.0       # a long run's summary takes a while


# ---------------------------------------------------------------------- ROS-free
def gait_changes(frequency: Optional[float] = None, phase_lag_pi: Optional[float] = None,
                 amplitudes: Optional[str] = None, offsets: Optional[str] = None,
                 drive_mode: Optional[str] = None) -> Dict[str, Any]:
    """The cpg parameters to set for the options given (only those; phase lag in rad)."""
    out: Dict[str, Any] = {}
    if frequency is not None:
        out['frequency'] = float(frequency)
    if phase_lag_pi is not None:
        out['phase_lag'] = float(phase_lag_pi) * math.pi
    if amplitudes is not None:
        out['amplitudes'] = parse_list(amplitudes, '--amplitudes')
    if offsets is not None:
        out['offsets'] = parse_list(offsets, '--offsets')
    if drive_mode is not None:
        out['drive_mode'] = drive_mode
    return out


def heading_changes(target: Optional[float], off: bool) -> Dict[str, Any]:
    if off:
        return {'heading_mode': 'off'}
    return {'heading_mode': 'heading', 'heading_target': float(target)}


def describe_gait(v: Dict[str, Any]) -> str:
    """One line of the cpg's gait and heading parameters."""
    def listed(xs) -> str:
        return ','.join(f'{x:g}' for x in xs)
    text = (f'{v["frequency"]:g} Hz, phase lag {v["phase_lag"] / math.pi:.3g} pi, amplitudes '
            f'{listed(v["amplitudes"])} rad, offsets {listed(v["offsets"])} rad, '
            f'{v["drive_mode"]}')
    mode = v.get('heading_mode', 'off')
    if mode == 'heading':
        text += f'; heading {v["heading_target"]:+.3f} rad held'
    elif mode == 'yaw_rate':
        text += f'; yaw rate {v.get("yaw_rate_target", 0.0):+.3f} rad/s held'
    else:
        text += '; no heading control'
    return text


# ---------------------------------------------------------------------- the ROS side
def _client(s, srv_type, name: str, what: str):
    from .introspect import resolve
    full = resolve(name, s.namespace)
    client = s.node.create_client(srv_type, full)
    s.wait_for(what, client.service_is_ready)
    return full, client


def _call(s, client, request, what: str):
    fut = client.call_async(request)
    s.wait_for(what, fut.done)
    return fut.result()


def _cpg_values(s) -> Dict[str, Any]:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    names = ['frequency', 'phase_lag', 'amplitudes', 'offsets', 'drive_mode', 'heading_mode',
             'heading_target', 'yaw_rate_target']
    _, client = _client(s, GetParameters, 'cpg/get_parameters', 'no cpg answers')
    got = _call(s, client, GetParameters.Request(names=names), 'the cpg did not answer').values
    return {n: parameter_value_to_python(v) for n, v in zip(names, got)}


def set_cpg(s, changes: Dict[str, Any]) -> int:
    """Set ``changes`` on the cpg in one atomic set; print its answer."""
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter
    full, client = _client(s, SetParametersAtomically, 'cpg/set_parameters_atomically',
                           f'no graph: no cpg in namespace {s.namespace} answers')
    request = SetParametersAtomically.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in changes.items()])
    result = _call(s, client, request, f'{full} did not answer').result
    if not result.successful:
        print(f'refused by the cpg: {result.reason}')
        return 1
    print(f'accepted by the cpg: {describe_gait(_cpg_values(s))}')
    return 0


def cmd_gait(s, a: argparse.Namespace) -> int:
    return set_cpg(s, a.changes)


def cmd_heading(s, a: argparse.Namespace) -> int:
    return set_cpg(s, a.changes)


def cmd_stop(s, a: argparse.Namespace) -> int:
    from std_srvs.srv import Trigger
    full, client = _client(s, Trigger, 'launcher/stop',
                           f'no run: no launcher in namespace {s.namespace} answers')
    res = _call(s, client, Trigger.Request(), f'{full} did not answer')
    print(res.message, flush=True)
    if not res.success:
        return 1
    if a.no_wait:
        return 0
    # The launcher leaves the graph once the recording is closed and the summary written.
    end = time.monotonic() + a.wait
    while client.service_is_ready():
        if time.monotonic() > end:
            print(f'error: the run has not stopped within {a.wait:g} s', file=sys.stderr)
            return 1
        s.spin(0.1)
    print('the run has stopped')
    return 0


def run_live(a: argparse.Namespace) -> int:
    from .introspect import with_session
    return with_session(a, a.live, interrupted=130)


def _common(p: argparse.ArgumentParser, handler) -> None:
    from tuna_common.names import DEFAULT_NAMESPACE
    p.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                   help=f'namespace of the fish (default {DEFAULT_NAMESPACE})')
    p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID of the run (default: the '
                   "environment's)")
    p.add_argument('--timeout', type=float, default=DEFAULT_TIMEOUT_S, metavar='S',
                   help=f'wait this long for the graph to answer (default {DEFAULT_TIMEOUT_S:g} '
                   's)')
    p.set_defaults(func=run_live, live=handler)


def _prepare(a: argparse.Namespace) -> Optional[str]:
    """The changes to ask for from the arguments (a.changes), or why they are refused."""
    try:
        if a.live is cmd_gait:
            a.changes = gait_changes(a.frequency, a.phase_lag_pi, a.amplitudes, a.offsets,
                                     a.drive_mode)
            if not a.changes:
                return ('nothing to change: give any of --frequency, --phase-lag-pi, '
                        '--amplitudes, --offsets, --drive-mode')
        elif a.live is cmd_heading:
            if (a.target is None) == (not a.off):
                return 'give a heading in rad, or --off'
            a.changes = heading_changes(a.target, a.off)
    except ValueError as exc:
        return str(exc)
    return None


def main_live(a: argparse.Namespace) -> int:
    why = _prepare(a)
    if why:
        print(f'error: {why}', file=sys.stderr)
        return 2
    return run_live(a)


def add_parsers(sub) -> None:
    """`tuna stop`, `tuna gait`, `tuna heading`."""
    from .config import DRIVE_MODES
    p = sub.add_parser('stop', help='stop a running graph as Ctrl-C does (coils off, the '
                       'recording closed, the summary written)')
    p.add_argument('--no-wait', action='store_true',
                   help='return once the stop is accepted, not when the run has stopped')
    p.add_argument('--wait', type=float, default=STOP_WAIT_S, metavar='S',
                   help=f'wait at most S s for the run to stop (default {STOP_WAIT_S:g})')
    _common(p, cmd_stop)

    g = sub.add_parser('gait', help='change the gait of the running fish (only the keys '
                       'given); prints whether the cpg accepts, or why it refuses')
    g.add_argument('--frequency', type=float, metavar='HZ')
    g.add_argument('--phase-lag-pi', type=float, metavar='X',
                   help='phase lag between neighbouring joints, units of pi')
    g.add_argument('--amplitudes', metavar='A1,A2,A3', help='rad, one per joint')
    g.add_argument('--offsets', metavar='O1,O2,O3', help='rad, one per joint')
    g.add_argument('--drive-mode', choices=DRIVE_MODES)
    _common(g, cmd_gait)
    g.set_defaults(func=main_live)

    h = sub.add_parser('heading', help='hold a heading (rad, relative to the start) with the '
                       'head gyro, or --off')
    h.add_argument('target', type=float, nargs='?', metavar='RAD')
    h.add_argument('--off', action='store_true', help='no heading control')
    _common(h, cmd_heading)
    h.set_defaults(func=main_live)
