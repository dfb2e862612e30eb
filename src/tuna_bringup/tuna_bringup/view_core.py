"""The live view's ROS-free part: ROS topics as Foxglove channels, and latched replay.

Every ROS topic becomes one Foxglove channel with the topic's name, schema encoding ``ros2msg``
(the full definition the recorder writes) and message encoding ``cdr``, so the CDR bytes a
subscription receives go to the clients untouched. A client that subscribes to the channel of
a transient-local topic first gets what a transient-local subscriber would get on joining: the
last message of each publisher (here: the last ``depth`` messages, depth = number of latched
publishers), sent to that client alone. The book also counts each channel's subscribed
clients, so that a stream nobody watches need not be received at all (``wanted``).
"""

from collections import deque
from dataclasses import dataclass, field
import threading
from typing import Callable, Deque, Dict, List, Optional, Tuple

import foxglove
from foxglove import Parameter, ParameterType
from foxglove.websocket import Capability, ServerListener

SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'

# The capability flags of the view and what each lets a client do (docs/view.md). Without
# them the view is read-only: clients subscribe, nothing flows back into the graph.
CAPABILITIES = {
    'client_publish': 'advertise a topic and publish CDR messages on it into the ROS graph '
                      '(e.g. a tuna_msgs/msg/GaitCommand on gait_command from the Publish panel)',
    'parameters': 'list, read and set the parameters of every node of the graph (Parameters '
                  'panel); a set goes through the node\'s own range checks',
}


def subscription_policy(reliable: List[bool], transient_local: List[bool]) -> Tuple[bool, bool]:
    """(reliable, transient_local) of a subscription that matches every offered publisher.

    A live view must never hold back the lockstep graph, so streams are taken best effort
    (compatible with any publisher, no acknowledgements). Latched topics are taken reliable
    and transient local when every publisher offers both: that is what delivers their history.
    """
    latched = bool(transient_local) and all(transient_local)
    return latched and all(reliable), latched


def publisher_latched(transient_local: List[bool]) -> bool:
    """Whether a client's publisher must offer transient local (it always offers reliable):
    a subscription that requests it matches only a publisher that offers it."""
    return any(transient_local)


@dataclass
class ViewTopic:
    topic: str
    type_name: str
    latched: bool
    channel: object
    cache: Deque[Tuple[bytes, int]] = field(default_factory=lambda: deque(maxlen=1))
    count: int = 0


def ros2_channel(topic: str, type_name: str, definition: str):
    """A Foxglove channel carrying CDR messages of ``type_name`` ('pkg/msg/Type')."""
    schema = foxglove.Schema(name=type_name, encoding=SCHEMA_ENCODING,
                             data=definition.encode('utf-8'))
    return foxglove.Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING)


class ChannelBook:
    """Topic -> channel bookkeeping, the forwarding of messages and the latched cache.

    ``forward`` runs in the ROS executor's thread, ``on_subscribe`` in the server's; the cache
    is shared under a lock.
    """

    def __init__(self, make_channel: Callable[[str, str, str], object] = ros2_channel) -> None:
        self._make_channel = make_channel
        self._topics: Dict[str, ViewTopic] = {}
        self._by_channel: Dict[int, ViewTopic] = {}
        self._watchers: Dict[int, set] = {}   # channel id -> subscribed client ids
        self._lock = threading.Lock()

    def __contains__(self, topic: str) -> bool:
        return topic in self._topics

    def topics(self) -> List[str]:
        return list(self._topics)

    def get(self, topic: str) -> Optional[ViewTopic]:
        return self._topics.get(topic)

    def add(self, topic: str, type_name: str, definition: str, latched: bool,
            depth: int = 1) -> ViewTopic:
        """Advertise ``topic``; ``depth``: how many latched messages a late client gets."""
        channel = self._make_channel(topic, type_name, definition)
        entry = ViewTopic(topic, type_name, latched, channel)
        entry.cache = deque(maxlen=max(1, depth))
        with self._lock:
            self._topics[topic] = entry
            self._by_channel[channel.id()] = entry
        return entry

    def set_depth(self, topic: str, depth: int) -> None:
        """More latched publishers appeared: keep one message per publisher."""
        entry = self._topics[topic]
        with self._lock:
            if entry.cache.maxlen != max(1, depth):
                entry.cache = deque(entry.cache, maxlen=max(1, depth))

    def forward(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """One message received on ``topic``: to every subscribed client, and into the cache
        when the topic is latched."""
        entry = self._topics[topic]
        entry.count += 1
        if entry.latched:
            with self._lock:
                entry.cache.append((data, log_time_ns))
        entry.channel.log(data, log_time=log_time_ns)

    def latched_messages(self, channel_id: int) -> List[Tuple[bytes, int]]:
        entry = self._by_channel.get(channel_id)
        if entry is None or not entry.latched:
            return []
        with self._lock:
            return list(entry.cache)

    def wanted(self) -> set:
        """The topics at least one client is subscribed to."""
        with self._lock:
            return {self._by_channel[c].topic for c, w in self._watchers.items() if w}

    def on_unsubscribe(self, client_id: int, channel_id: int) -> None:
        """A client unsubscribed, or went (the server then unsubscribes it from all)."""
        with self._lock:
            self._watchers.get(channel_id, set()).discard(client_id)

    def on_subscribe(self, client_id: int, channel_id: int) -> int:
        """A client subscribed to a channel: send it the latched messages, to it alone.

        The Python SDK (0.30) names the client but not its sink; each connecting client gets
        the next client id and the next sink id together, so in a process whose only sinks are
        this server's clients the two are equal (tests/test_view.py and
        test/test_view_core.py check it with the pinned SDK). Returns how many were sent.
        """
        entry = self._by_channel.get(channel_id)
        if entry is None:
            return 0
        with self._lock:
            self._watchers.setdefault(channel_id, set()).add(client_id)
        messages = self.latched_messages(channel_id)
        for data, log_time in messages:
            entry.channel.log(data, log_time=log_time, sink_id=client_id)
        return len(messages)

    def close(self) -> None:
        for entry in self._topics.values():
            entry.channel.close()


class PublishHooks:
    """What the view does with a client's publications (capability client_publish)."""

    def advertise(self, client_id: int, channel_id: int, topic: str, encoding: str,
                  schema_name: str) -> None:
        raise NotImplementedError

    def unadvertise(self, client_id: int, channel_id: int) -> None:
        raise NotImplementedError

    def message(self, client_id: int, channel_id: int, data: bytes) -> None:
        raise NotImplementedError


class ParameterHooks:
    """How the view reads and sets the graph's parameters (capability parameters). Names are
    '<node>.<parameter>' ('/tuna/cpg.frequency'); values are plain Python values."""

    def get(self, names: List[str]) -> List[Tuple[str, object]]:
        raise NotImplementedError

    def set(self, values: List[Tuple[str, object]]) -> List[Tuple[str, object]]:
        raise NotImplementedError


def to_parameter(name: str, value: object) -> Parameter:
    """A Foxglove parameter; floats keep their type (1.0 would otherwise arrive as 1)."""
    if isinstance(value, float):
        return Parameter(name, value=value, type=ParameterType.Float64)
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, float) for v in value):
        return Parameter(name, value=list(value), type=ParameterType.Float64Array)
    if isinstance(value, (list, tuple)):
        return Parameter(name, value=list(value))
    if isinstance(value, (bytes, bytearray)):
        return Parameter(name, value=bytes(value), type=ParameterType.ByteArray)
    return Parameter(name, value=value)


def from_parameter(param: Parameter) -> object:
    value = param.get_value()
    if param.type == ParameterType.Float64 and isinstance(value, int):
        return float(value)
    if param.type == ParameterType.Float64Array and isinstance(value, list):
        return [float(v) for v in value]
    return value


class ViewListener(ServerListener):
    """The server's callbacks (called in the server's threads)."""

    def __init__(self, book: ChannelBook, publish: Optional[PublishHooks] = None,
                 parameters: Optional[ParameterHooks] = None) -> None:
        self.book = book
        self.publish = publish
        self.parameters = parameters

    def on_subscribe(self, client, channel) -> None:
        self.book.on_subscribe(client.id, channel.id)

    def on_unsubscribe(self, client, channel) -> None:
        self.book.on_unsubscribe(client.id, channel.id)

    def on_client_advertise(self, client, channel) -> None:
        if self.publish is not None:
            self.publish.advertise(client.id, channel.id, channel.topic, channel.encoding,
                                   channel.schema_name)

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        if self.publish is not None:
            self.publish.unadvertise(client.id, client_channel_id)

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        if self.publish is not None:
            self.publish.message(client.id, client_channel_id, data)

    def on_get_parameters(self, client, param_names, request_id=None):
        if self.parameters is None:
            return []
        return [to_parameter(n, v) for n, v in self.parameters.get(list(param_names))]

    def on_set_parameters(self, client, parameters, request_id=None):
        if self.parameters is None:
            return []
        wanted = [(p.name, from_parameter(p)) for p in parameters]
        return [to_parameter(n, v) for n, v in self.parameters.set(wanted)]


def start_server(book: ChannelBook, host: str, port: int, name: str,
                 publish: Optional[PublishHooks] = None,
                 parameters: Optional[ParameterHooks] = None, time: bool = False):
    """The Foxglove WebSocket server; only the capabilities whose hooks are given (and Time,
    which only informs) are advertised, so a read-only server refuses client publishing,
    parameters and services at the protocol level."""
    caps = []
    if publish is not None:
        caps.append(Capability.ClientPublish)
    if parameters is not None:
        caps.append(Capability.Parameters)
    if time:
        caps.append(Capability.Time)
    return foxglove.start_server(
        name=name, host=host, port=port, capabilities=caps,
        server_listener=ViewListener(book, publish, parameters),
        supported_encodings=[MESSAGE_ENCODING] if publish is not None else None)
