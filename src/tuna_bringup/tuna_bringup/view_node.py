"""View node: the live graph in Foxglove, over the Foxglove SDK's WebSocket server.

Like the recorder, it discovers every topic while the graph runs and subscribes raw; each topic
is a Foxglove channel with the recorder's full ``ros2msg`` schema and ``cdr`` encoding, so the
CDR bytes go to the clients untouched and Foxglove decodes everything natively. Streams are
taken best effort (a viewer must not hold back the lockstep graph), latched topics reliable and
transient local, and a client subscribing to a latched channel first gets its last messages
(view_core.ChannelBook).

The subscriptions belong to a second node that no executor spins: a wall timer takes what
they hold, ``poll_rate`` times a second, all topics in one callback. That costs a fraction of
one executor callback per message, which on a loaded machine is what the lockstep graph would
otherwise lose (bench/bench_view.py). For the same reason the view keeps ROS time itself
(parameter ``sim_time``) rather than through use_sim_time, whose own /clock subscription
would be one executor callback per step: simulated time is the newest /clock sample taken
(0 before the first), as a use_sim_time clock reads. Log time is the ROS time at the take,
so within one poll period of the receipt.

A stream is received only while a client is subscribed to its channel (subscribed at the
next poll, released likewise); latched topics and /clock always are, for late joiners and
for the time. So a view nobody watches costs the graph next to nothing.

Read-only by default; the parameters ``client_publish`` and ``parameters`` grant the
capabilities of view_core.CAPABILITIES (docs/view.md).
"""

from collections import deque
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Dict, List, Optional, Tuple

from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from tuna_common import qos
from tuna_common.names import is_stream
from tuna_common.node_main import run
from tuna_common.params import declare

from .bagfile import stamp_from_cdr
from .msgdefs import DefinitionNotFound, full_definition, message_class
from .view_core import (CAPABILITIES, ChannelBook, MESSAGE_ENCODING, ParameterHooks,
                        publisher_latched, PublishHooks, start_server, subscription_policy)

CLOCK = '/clock'
DATA_NODE = 'view_data'    # the unspun node that holds the subscriptions
STREAM_DEPTH = 100         # best-effort streams: what a late poll still finds, at most
LATCHED_DEPTH_MAX = 100    # at most this many latched messages kept per topic
PARAMETER_TIMEOUT_S = 2.0  # a node that does not answer within this is left out


def _is_latched(topic: str, profile) -> bool:
    # The graph's streams are transient local too (qos.STREAM), but not latched.
    return (profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            and not is_stream(topic))


class View(Node):

    def __init__(self) -> None:
        super().__init__('view')
        host = declare(self, 'host', '127.0.0.1',
                       'address the WebSocket server binds to; 0.0.0.0 opens the graph to '
                       'the network', read_only=True)
        port = declare(self, 'port', 8765, 'WebSocket port; 0: any free port (logged)',
                       0, 65535, read_only=True)
        allow_publish = declare(self, 'client_publish', False,
                                'capability: let clients ' + CAPABILITIES['client_publish'],
                                read_only=True)
        allow_params = declare(self, 'parameters', False,
                               'capability: let clients ' + CAPABILITIES['parameters'],
                               read_only=True)
        self._sim_time = declare(
            self, 'sim_time', False,
            'ROS time is simulated: the newest /clock sample (0 before the first), read from '
            'the data (as use_sim_time, without its executor callback per step); false: the '
            'system time', read_only=True)
        send_time = declare(self, 'broadcast_time', True,
                            'tell clients the ROS time at each poll (Time capability)',
                            read_only=True)
        exclude = declare(self, 'exclude', r'^/parameter_events$',
                          'regular expression of topics not shown', read_only=True)
        period = declare(self, 'discovery_period', 0.5,
                         'how often the graph is scanned for new topics and nodes',
                         0.01, 10.0, unit='s', read_only=True)
        poll_rate = declare(self, 'poll_rate', 30.0,
                            'how often the received messages are sent on to the clients',
                            1.0, 1000.0, unit='Hz', read_only=True)
        self._exclude = re.compile(exclude)
        self._subs: Dict[str, object] = {}     # topic -> subscription now held
        self._specs: Dict[str, Tuple] = {}     # topic -> (type, QoS, always held)
        self._pub_counts: Dict[str, int] = {}  # topic -> publishers seen at the last scan
        self._clock_ns: Optional[int] = None   # the newest /clock sample
        self._cpu_at_clock: Optional[float] = None
        self._send_time = send_time
        # Not spun: its subscriptions are emptied by _poll (no global remaps: its own name).
        self._data = Node(DATA_NODE, namespace=self.get_namespace(), context=self.context,
                          use_global_arguments=False, enable_rosout=False,
                          start_parameter_services=False)
        self._failed = set()
        self.book = ChannelBook()
        self._publish = _ClientPublishing(self) if allow_publish else None
        self._params = _GraphParameters(self) if allow_params else None
        self.server = start_server(self.book, host, port, f'tuna {self.get_namespace()}',
                                   publish=self._publish, parameters=self._params,
                                   time=send_time)
        self.get_logger().info(f'Foxglove WebSocket server on ws://{host}:{self.server.port}')
        # Wall-time timers: discovery and forwarding are bookkeeping, not control.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(period, self._discover, clock=wall)
        self.create_timer(1.0 / poll_rate, self._poll, clock=wall)
        self._discover()

    def _discover(self) -> None:
        # Cheap once the graph is up: a known stream costs nothing, a latched topic a count.
        for topic, types in self.get_topic_names_and_types():
            if topic in self._failed or self._exclude.search(topic):
                continue
            entry = self.book.get(topic)
            if entry is not None and not entry.latched:
                continue
            if entry is not None:
                count = self.count_publishers(topic)
                if count == self._pub_counts.get(topic):
                    continue
                self._pub_counts[topic] = count
            pubs = self.get_publishers_info_by_topic(topic)
            if not pubs:
                continue  # QoS is known once a publisher is
            offered = [p.qos_profile for p in pubs]
            if entry is not None:
                self.book.set_depth(topic, self._latched_depth(topic, offered))
            else:
                self._pub_counts[topic] = len(pubs)
                self._add_topic(topic, types[0], offered)
        if self._params is not None:
            self._params.discover()

    @staticmethod
    def _latched_depth(topic: str, offered) -> int:
        # What a transient-local subscriber gets on joining: each publisher's history.
        return min(LATCHED_DEPTH_MAX,
                   sum(max(1, p.depth) for p in offered if _is_latched(topic, p)))

    def _add_topic(self, topic: str, type_name: str, offered) -> None:
        try:
            msg_type = message_class(type_name)
            definition = full_definition(type_name)
        except (DefinitionNotFound, AttributeError, ModuleNotFoundError, ValueError) as exc:
            self.get_logger().error(f'cannot show {topic} ({type_name}): {exc}')
            self._failed.add(topic)
            return
        reliable, latched = subscription_policy(
            [p.reliability == ReliabilityPolicy.RELIABLE for p in offered],
            [_is_latched(topic, p) for p in offered])
        depth = self._latched_depth(topic, offered) if latched else STREAM_DEPTH
        profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                             durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                         else DurabilityPolicy.VOLATILE),
                             reliability=(ReliabilityPolicy.RELIABLE if reliable
                                          else ReliabilityPolicy.BEST_EFFORT))
        self.book.add(topic, type_name, definition, latched, depth)
        self._specs[topic] = (msg_type, profile, latched or topic == CLOCK)
        self._hold(topic, self._specs[topic][2])
        self.get_logger().debug(f'showing {topic} [{type_name}]')

    def _hold(self, topic: str, wanted: bool) -> None:
        """Subscribe to ``topic`` or release it."""
        held = self._subs.get(topic)
        if wanted and held is None:
            msg_type, profile, _ = self._specs[topic]
            sub = self._data.create_subscription(msg_type, topic, lambda data: None, profile,
                                                 raw=True)
            # /clock first: each poll's messages get the newest ROS time.
            self._subs = ({topic: sub, **self._subs} if topic == CLOCK
                          else {**self._subs, topic: sub})
        elif not wanted and held is not None:
            del self._subs[topic]
            self._data.destroy_subscription(held)

    def ros_time_ns(self) -> int:
        if self._sim_time:
            return self._clock_ns or 0
        return self.get_clock().now().nanoseconds

    def _poll(self) -> None:
        watched = self.book.wanted()
        for topic, (_, _, always) in self._specs.items():
            self._hold(topic, always or topic in watched)
        now = None
        for topic, sub in self._subs.items():
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    if topic == CLOCK:
                        self._clock_ns = stamp_from_cdr(taken[0])
                        if self._cpu_at_clock is None:
                            self._cpu_at_clock = time.process_time()
                    if now is None or topic == CLOCK:
                        now = self.ros_time_ns()
                    self.book.forward(topic, taken[0], now)
        if self._send_time:
            now = self.ros_time_ns()
            if now > 0:
                self.server.broadcast_time(now)

    def close(self) -> None:
        self.server.stop()
        self.book.close()
        self._data.destroy_node()
        total = sum(self.book.get(t).count for t in self.book.topics())
        # stderr, not the logger: rosout is gone with the context by now.
        cpu = time.process_time()
        since = f' ({cpu - self._cpu_at_clock:.2f} s since the first /clock)' \
            if self._cpu_at_clock is not None else ''
        print(f'view: {total} messages on {len(self._subs)} topics, {cpu:.2f} s CPU{since}',
              file=sys.stderr)


class _ClientPublishing(PublishHooks):
    """Capability client_publish. The server's threads only queue; the executor's thread
    creates the publishers and publishes, in the order the client sent."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self._queue: deque = deque()
        self._pubs: Dict[Tuple[int, int], object] = {}
        self._wake = node.create_guard_condition(self._drain)

    def advertise(self, client_id, channel_id, topic, encoding, schema_name) -> None:
        self._put(('advertise', (client_id, channel_id), topic, encoding, schema_name))

    def unadvertise(self, client_id, channel_id) -> None:
        self._put(('unadvertise', (client_id, channel_id)))

    def message(self, client_id, channel_id, data) -> None:
        self._put(('message', (client_id, channel_id), data))

    def _put(self, item) -> None:
        self._queue.append(item)
        self._wake.trigger()

    def _drain(self) -> None:
        while self._queue:
            item = self._queue.popleft()
            kind, key = item[0], item[1]
            if kind == 'advertise':
                self._advertise(key, *item[2:])
            elif kind == 'unadvertise':
                pub = self._pubs.pop(key, None)
                if pub is not None:
                    self.node.destroy_publisher(pub)
            elif key in self._pubs:
                self._pubs[key].publish(item[2])

    def _advertise(self, key, topic: str, encoding: str, schema_name: str) -> None:
        log = self.node.get_logger()
        if encoding != MESSAGE_ENCODING:
            log.warning(f'client {key[0]}: {topic} in {encoding!r} refused (only cdr)')
            return
        try:
            msg_type = message_class(schema_name)
        except (AttributeError, ModuleNotFoundError, ValueError) as exc:
            log.warning(f'client {key[0]}: {topic} [{schema_name}] refused: {exc}')
            return
        subs = self.node.get_subscriptions_info_by_topic(topic)
        latched = publisher_latched([_is_latched(topic, s.qos_profile) for s in subs])
        self._pubs[key] = self.node.create_publisher(
            msg_type, topic, qos.LATCHED if latched else qos.STREAM)
        log.info(f'client {key[0]} publishes {topic} [{schema_name}]')


class _GraphParameters(ParameterHooks):
    """Capability parameters: '<node>.<name>' over each node's parameter services. Called in
    the server's threads, which wait for the answers the executor's thread receives."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self._clients: Dict[str, Tuple[object, object, object]] = {}
        self._lock = threading.Lock()

    def discover(self) -> None:
        # Executor thread: the service clients are created here, used from the server's.
        for name, ns in self.node.get_node_names_and_namespaces():
            fqn = ns.rstrip('/') + '/' + name
            if fqn not in self._clients and name != DATA_NODE:  # it has no parameters
                with self._lock:
                    self._clients[fqn] = tuple(self.node.create_client(srv, f'{fqn}/{op}')
                                               for srv, op in (
                        (ListParameters, 'list_parameters'),
                        (GetParameters, 'get_parameters'),
                        (SetParameters, 'set_parameters')))

    def _call(self, client, request) -> Optional[object]:
        if not client.service_is_ready():
            return None
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(PARAMETER_TIMEOUT_S):
            client.remove_pending_request(future)
            return None
        return future.result()

    @staticmethod
    def _split(full: str) -> Tuple[str, str]:
        node, _, name = full.partition('.')   # node names never hold a '.'
        return node, name

    def _get(self, fqn: str, names: List[str]) -> List[Tuple[str, object, int]]:
        with self._lock:
            clients = self._clients.get(fqn)
        if clients is None:
            return []
        if not names:
            listed = self._call(clients[0], ListParameters.Request())
            names = list(listed.result.names) if listed is not None else []
        got = self._call(clients[1], GetParameters.Request(names=names)) if names else None
        if got is None:
            return []
        return [(f'{fqn}.{n}', _python(v), v.type) for n, v in zip(names, got.values)
                if v.type != ParameterType.PARAMETER_NOT_SET]

    def get(self, names: List[str]) -> List[Tuple[str, object]]:
        wanted: Dict[str, List[str]] = {}
        if names:
            for full in names:
                node, name = self._split(full)
                wanted.setdefault(node, []).append(name)
        else:
            with self._lock:
                wanted = {fqn: [] for fqn in self._clients}
        out = []
        for fqn, node_names in wanted.items():
            out += [(n, v) for n, v, _ in self._get(fqn, node_names)]
        return out

    def set(self, values: List[Tuple[str, object]]) -> List[Tuple[str, object]]:
        by_node: Dict[str, List[Tuple[str, object]]] = {}
        for full, value in values:
            node, name = self._split(full)
            by_node.setdefault(node, []).append((name, value))
        out = []
        for fqn, items in by_node.items():
            current = {n: t for n, _, t in self._get(fqn, [n for n, _ in items])}
            params = [Parameter(n, value=_as_type(v, current.get(f'{fqn}.{n}')))
                      for n, v in items]
            with self._lock:
                clients = self._clients.get(fqn)
            reply = self._call(clients[2], SetParameters.Request(
                parameters=[p.to_parameter_msg() for p in params])) if clients else None
            for (n, _), result in zip(items, reply.results if reply else []):
                if not result.successful:
                    self.node.get_logger().warning(
                        f'client set {fqn}.{n} refused: {result.reason}')
            # The values the node holds now, accepted or not.
            out += [(n, v) for n, v, _ in self._get(fqn, [n for n, _ in items])]
        return out


def _python(value) -> object:
    v = parameter_value_to_python(value)
    if value.type == ParameterType.PARAMETER_BYTE_ARRAY:
        return b''.join(v)
    return v


def _as_type(value: object, ros_type: Optional[int]) -> object:
    """A client's whole number for a double parameter is the double (ROS refuses a change of
    type); anything else as given."""
    if ros_type == ParameterType.PARAMETER_DOUBLE and isinstance(value, int) \
            and not isinstance(value, bool):
        return float(value)
    if ros_type == ParameterType.PARAMETER_DOUBLE_ARRAY and isinstance(value, list):
        return [float(v) for v in value]
    return value


def start_process(host: str, port: int, sim_time: bool = True) -> subprocess.Popen:
    """The view as a process beside this one (``tuna replay --view``); it logs to this
    terminal. Its own session, so that a Ctrl-C reaches this process, which then stops it."""
    from .supervisor import executable_path
    return subprocess.Popen(
        [executable_path('tuna_bringup', 'view'), '--ros-args', '-p', f'host:={host}',
         '-p', f'port:={int(port)}', '-p', f'sim_time:={str(sim_time).lower()}'],
        start_new_session=True)


def stop_process(proc: subprocess.Popen, grace: float = 10.0) -> Optional[int]:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.wait()


def main(args=None) -> int:
    return run(View, args)


if __name__ == '__main__':
    raise SystemExit(main())
