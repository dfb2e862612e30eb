"""`tuna topic | node | param`: a running graph looked into without the ros2 CLI.

The commands and their output take the shapes of ``ros2 topic list | echo | hz``, ``ros2 node
list`` and ``ros2 param list | get | set``, through rclpy's graph API and the nodes' parameter
services. Names without a leading '/' are taken in the namespace (default /tuna). Each waits
up to ``--timeout`` for the graph to be discovered; a graph, topic or node that is not there
gets one line on stderr and exit 1, never a hang. ``echo`` and ``hz`` print as they go and stop
on Ctrl-C, or by themselves ``--duration`` after their subscription matched (and ``echo
--once``).

The formatting below is ROS-free (plain values in, text out) so it is tested on its own.
"""

import argparse
import array
import math
import os
import statistics
import sys
import time
from typing import Any, List, Optional, Sequence

import yaml

DEFAULT_TIMEOUT_S = 5.0
HZ_PRINT_PERIOD_S = 1.0
SPIN_TIME_S = 4.0        # discovery of a whole graph (Session.settle)
HZ_WINDOW = 10000        # as ros2 topic hz: the last this many intervals


# ---------------------------------------------------------------------- formatting (ROS-free)
def to_plain(value: Any) -> Any:
    """A message (or field) as plain Python: dicts in field order, lists, numbers, strings."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {f: to_plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple, array.array)) or type(value).__name__ == 'ndarray':
        return [to_plain(v) for v in value]
    if type(value) not in (bool, int, float, str) and hasattr(value, 'item'):
        return value.item()    # numpy scalars (np.float64 is a float, but not for YAML)
    return value


def message_yaml(msg: Any) -> str:
    """A message as ``ros2 topic echo`` prints it: block YAML in field order, then '---'."""
    text = yaml.safe_dump(to_plain(msg), default_flow_style=False, sort_keys=False,
                          allow_unicode=True, width=1_000_000)
    return text + '---'


def hz_report(stamps: Sequence[float], window: int = HZ_WINDOW) -> Optional[str]:
    """``ros2 topic hz``'s two lines from receive times (s), or None before two messages."""
    if len(stamps) < 2:
        return None
    deltas = [b - a for a, b in zip(stamps[:-1], stamps[1:])][-window:]
    mean = sum(deltas) / len(deltas)
    rate = 1.0 / mean if mean > 0 else math.inf
    std = statistics.pstdev(deltas)
    return (f'average rate: {rate:.3f}\n'
            f'\tmin: {min(deltas):.3f}s max: {max(deltas):.3f}s std dev: {std:.5f}s '
            f'window: {len(deltas) + 1}')


def param_value_line(type_id: int, value: Any) -> str:
    """``ros2 param get``'s line for a value of rcl_interfaces ParameterType ``type_id``."""
    single = {1: 'Boolean value is: {}', 2: 'Integer value is: {}', 3: 'Double value is: {}',
              4: 'String value is: {}'}
    arrays = {5: ('Byte values are: {}', None), 6: ('Boolean values are: {}', None),
              7: ('Integer values are: {}', 'q'), 8: ('Double values are: {}', 'd'),
              9: ('String values are: {}', None)}
    if type_id in single:
        return single[type_id].format(value)
    if type_id in arrays:
        fmt, code = arrays[type_id]
        items = list(value)
        return fmt.format(array.array(code, items) if code else items)
    return 'Parameter not set.'


def resolve(name: str, namespace: str) -> str:
    """A topic or node name as given, or in ``namespace`` if it has no leading '/'."""
    if name.startswith('/'):
        return name
    return namespace.rstrip('/') + '/' + name


# ---------------------------------------------------------------------- the ROS side
class NotThere(Exception):
    """The graph, topic or node asked about did not show up within the timeout."""


class Session:
    """rclpy on one domain and a hidden node (as ros2cli's '_ros2cli_<pid>') for a command."""

    def __init__(self, a: argparse.Namespace) -> None:
        import rclpy
        from rclpy.node import Node
        # The launcher's discovery range, so a graph it started is found (launcher.run_env).
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.rclpy = rclpy
        self.namespace = a.namespace
        self.timeout = a.timeout
        self.spin_time = getattr(a, 'spin_time', SPIN_TIME_S)
        self.domain = a.domain_id if a.domain_id is not None else int(
            os.environ.get('ROS_DOMAIN_ID', '0') or 0)
        rclpy.init(domain_id=self.domain)
        self.node = Node(f'_tuna_cli_{os.getpid()}', start_parameter_services=False)

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()

    def spin(self, seconds: float, done=lambda: False) -> None:
        end = time.monotonic() + seconds
        while not done():
            left = end - time.monotonic()
            if left <= 0:
                return
            self.rclpy.spin_once(self.node, timeout_sec=min(left, 0.05))

    def settle(self) -> None:
        """Spin ``spin_time`` more: without a daemon (ros2's caches the graph), discovery
        fills the graph in over seconds; a graph of nine nodes here took 0.9-2.8 s (up to
        2.3 s between two nodes showing up)."""
        self.spin(self.spin_time)

    def wait_for(self, what: str, found) -> Any:
        """Spin until ``found()`` is truthy (returned), or raise NotThere after the timeout."""
        end = time.monotonic() + self.timeout
        while True:
            got = found()
            if got:
                return got
            if time.monotonic() > end:
                raise NotThere(f'{what} within {self.timeout:g} s (ROS domain {self.domain})')
            self.spin(0.05)

    def nodes(self) -> List[str]:
        out = []
        for name, ns in self.node.get_node_names_and_namespaces():
            if name.startswith('_'):
                continue   # hidden, as ros2 node list hides them
            out.append(ns.rstrip('/') + '/' + name)
        return sorted(set(out))

    def wait_for_graph(self) -> List[str]:
        ns = self.namespace.rstrip('/') + '/'
        return self.wait_for(f'no graph: no node in namespace {self.namespace}',
                             lambda: [n for n in self.nodes() if n.startswith(ns)])

    def topic_type(self, topic: str) -> str:
        def typed():
            types = dict(self.node.get_topic_names_and_types()).get(topic)
            return types[0] if types else None
        return self.wait_for(f'topic {topic} is not published', typed)


def _subscription_qos(session: Session, topic: str):
    """As ros2 topic echo adapts to the publishers: reliable and transient local when all
    offer it, but a stream is taken volatile (its transient-local backlog is not wanted)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from tuna_common.names import is_stream
    offered = [p.qos_profile for p in session.node.get_publishers_info_by_topic(topic)]
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE
                                     for p in offered)
    latched = (bool(offered) and not is_stream(topic)
               and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered))
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


def _stream(session: Session, topic: str, on_message, duration: Optional[float],
            done=lambda: False) -> None:
    """Subscribe and spin; ``duration`` counts from when the subscription has matched a
    publisher (discovery alone can take seconds)."""
    from .msgdefs import message_class
    type_name = session.topic_type(topic)
    sub = session.node.create_subscription(message_class(type_name), topic, on_message,
                                           _subscription_qos(session, topic))
    session.wait_for(f'no publisher of {topic} matched',
                     lambda: sub.get_publisher_count() > 0)
    end = time.monotonic() + duration if duration else math.inf
    while time.monotonic() < end and not done():
        session.spin(min(0.1, max(0.0, end - time.monotonic())), done)


def cmd_topic_list(s: Session, a: argparse.Namespace) -> int:
    s.wait_for_graph()
    s.settle()
    for topic, types in sorted(s.node.get_topic_names_and_types()):
        print(f'{topic} [{", ".join(types)}]' if a.show_types else topic)
    return 0


def cmd_topic_echo(s: Session, a: argparse.Namespace) -> int:
    topic = resolve(a.topic, a.namespace)
    count = [0]

    def on_message(msg) -> None:
        if a.once and count[0]:
            return   # more than one can come in one take
        count[0] += 1
        print(message_yaml(msg), flush=True)

    _stream(s, topic, on_message, a.duration, done=lambda: a.once and count[0] > 0)
    return 0


def cmd_topic_hz(s: Session, a: argparse.Namespace) -> int:
    topic = resolve(a.topic, a.namespace)
    stamps: List[float] = []
    last = [time.monotonic()]

    def on_message(_msg) -> None:
        now = time.monotonic()
        stamps.append(now)
        del stamps[:-(a.window + 1)]
        if now - last[0] >= HZ_PRINT_PERIOD_S:
            last[0] = now
            report = hz_report(stamps, a.window)
            if report:
                print(report, flush=True)

    _stream(s, topic, on_message, a.duration)
    if not stamps:
        print(f'no message on {topic}', file=sys.stderr)
        return 1
    return 0


def cmd_node_list(s: Session, a: argparse.Namespace) -> int:
    s.wait_for_graph()
    s.settle()
    for name in s.nodes():
        print(name)
    return 0


def _param_client(s: Session, node_name: str, srv_type, suffix: str):
    full = resolve(node_name, s.namespace)
    client = s.node.create_client(srv_type, f'{full}/{suffix}')
    s.wait_for(f'node {full} does not answer ({suffix})',
               lambda: client.service_is_ready())
    return full, client


def _call(s: Session, client, request):
    fut = client.call_async(request)
    s.wait_for('no answer', fut.done)
    return fut.result()


def _parameter_nodes(s: Session, node: Optional[str]) -> List[str]:
    if node:
        return [node]
    s.wait_for_graph()
    s.settle()
    return s.nodes()


def cmd_param_list(s: Session, a: argparse.Namespace) -> int:
    from rcl_interfaces.srv import ListParameters
    nodes = _parameter_nodes(s, a.node)
    for name in nodes:
        try:
            full, client = _param_client(s, name, ListParameters, 'list_parameters')
        except NotThere:
            if a.node:
                raise
            continue
        names = sorted(_call(s, client, ListParameters.Request()).result.names)
        if not a.node:
            print(f'{full}:')
        for n in names:
            print(f'  {n}')
    return 0


def cmd_param_get(s: Session, a: argparse.Namespace) -> int:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    full, client = _param_client(s, a.node, GetParameters, 'get_parameters')
    values = _call(s, client, GetParameters.Request(names=[a.name])).values
    if not values or values[0].type == 0:
        print('Parameter not set.')
        return 1
    v = values[0]
    print(param_value_line(v.type, parameter_value_to_python(v)))
    return 0


def parse_value(text: str) -> Any:
    """A value as ``ros2 param set`` reads it: YAML (3 -> int, 0.5 -> float, [1, 2] -> list,
    true -> bool, anything else a string)."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def cmd_param_set(s: Session, a: argparse.Namespace) -> int:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    full, client = _param_client(s, a.node, SetParameters, 'set_parameters')
    value = parse_value(a.value)
    try:
        param = Parameter(a.name, value=value).to_parameter_msg()
    except TypeError as exc:
        print(f'Setting parameter failed: {exc}')
        return 1
    result = _call(s, client, SetParameters.Request(parameters=[param])).results[0]
    if result.successful:
        print('Set parameter successful')
        return 0
    print(f'Setting parameter failed: {result.reason}')
    return 1


def with_session(a: argparse.Namespace, command, interrupted: int = 0) -> int:
    """``command(session, a)`` in a Session; what is not there gets one line and exit 1, Ctrl-C
    exit ``interrupted`` (0 for the streaming commands, as ros2's end by Ctrl-C)."""
    try:
        s = Session(a)
    except Exception as exc:   # noqa: B902 - rclpy refuses a domain id it cannot use
        print(f'error: {exc}', file=sys.stderr)
        return 1
    try:
        return command(s, a)
    except NotThere as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return interrupted
    finally:
        s.close()


def run_command(a: argparse.Namespace) -> int:
    return with_session(a, a.introspect)


def _common(p: argparse.ArgumentParser, listing: bool = False) -> None:
    from tuna_common.names import DEFAULT_NAMESPACE
    p.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                   help=f'namespace of relative names (default {DEFAULT_NAMESPACE})')
    p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID (default: the environment\'s)')
    p.add_argument('--timeout', type=float, default=DEFAULT_TIMEOUT_S, metavar='S',
                   help=f'wait this long for the graph (default {DEFAULT_TIMEOUT_S:g} s)')
    if listing:
        p.add_argument('--spin-time', type=float, default=SPIN_TIME_S, metavar='S',
                       help='discover for this long after the first node, to list the '
                       f'whole graph (default {SPIN_TIME_S:g} s)')
    p.set_defaults(func=run_command)


def _positive(text: str) -> float:
    v = float(text)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f'must be a positive number of seconds, got {text}')
    return v


def add_parsers(sub) -> None:
    """`tuna topic`, `tuna node`, `tuna param` (the commands of the ros2 CLI they mirror)."""
    t = sub.add_parser('topic', help='topics of a running graph: list, echo, hz')
    ts = t.add_subparsers(dest='verb', required=True)
    p = ts.add_parser('list', help='every topic (as ros2 topic list)')
    p.add_argument('-t', '--show-types', action='store_true', help='also the types')
    _common(p, listing=True)
    p.set_defaults(introspect=cmd_topic_list)
    for verb, handler, what in (('echo', cmd_topic_echo, 'print each message as YAML'),
                                ('hz', cmd_topic_hz, 'the receive rate, every second')):
        p = ts.add_parser(verb, help=what)
        p.add_argument('topic', help='topic name (relative: in the namespace)')
        p.add_argument('--duration', type=_positive, metavar='S',
                       help='stop S s of wall time after the subscription matched '
                       '(default: Ctrl-C)')
        if verb == 'echo':
            p.add_argument('--once', action='store_true', help='stop after one message')
        else:
            p.add_argument('--window', type=int, default=HZ_WINDOW,
                           help=f'intervals averaged (default {HZ_WINDOW})')
        _common(p)
        p.set_defaults(introspect=handler)

    n = sub.add_parser('node', help='nodes of a running graph: list')
    ns = n.add_subparsers(dest='verb', required=True)
    p = ns.add_parser('list', help='every node (as ros2 node list)')
    _common(p, listing=True)
    p.set_defaults(introspect=cmd_node_list)

    pr = sub.add_parser('param', help='parameters of a running node: list, get, set')
    ps = pr.add_subparsers(dest='verb', required=True)
    p = ps.add_parser('list', help='parameter names (of one node, or of every node)')
    p.add_argument('node', nargs='?', help='node name (relative: in the namespace)')
    _common(p, listing=True)
    p.set_defaults(introspect=cmd_param_list)
    p = ps.add_parser('get', help='one parameter\'s value')
    p.add_argument('node')
    p.add_argument('name')
    _common(p)
    p.set_defaults(introspect=cmd_param_get)
    p = ps.add_parser('set', help='set a parameter (the node checks it; refusals say why)')
    p.add_argument('node')
    p.add_argument('name')
    p.add_argument('value', help='YAML: 3, 0.5, true, [0.2, 0.2, 0.1], text')
    _common(p)
    p.set_defaults(introspect=cmd_param_set)
