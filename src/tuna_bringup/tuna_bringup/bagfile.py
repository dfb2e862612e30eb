"""MCAP recordings of the tuna graph, written and read the way rosbag2's MCAP storage does.

ROS-free: this module knows MCAP and the rosbag2 conventions, not rclpy. A run folder
``runs/<name>/`` holds ``<name>.mcap`` and a rosbag2 ``metadata.yaml``, so it is a rosbag2 bag.

Writing: profile ``ros2``, one ``ros2msg`` schema per type (full definition text), message
encoding ``cdr``, channel metadata ``offered_qos_profiles`` (rosbag2 YAML), zstd chunks.
``log_time`` is the receive time and ``publish_time`` the message's own stamp (ns). The writer
closes the current chunk and flushes the file at least every ``flush_period_ns`` of wall time, so
a killed recorder loses at most that much.

Reading: a sequential reader that survives a file whose end is missing (recorder killed): it
yields every message of the complete chunks and reports that the file was not closed.
"""

from dataclasses import dataclass, field
import os
import struct
import time
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
import yaml

PROFILE = 'ros2'
LIBRARY = 'tuna_bringup recorder'
MCAP_MAGIC = b'\x89MCAP0\r\n'


class RecordingError(Exception):
    """A recording that cannot be read: missing, empty, not MCAP, corrupt."""


def stamp_from_cdr(data: bytes) -> Optional[int]:
    """The builtin_interfaces/Time at the start of a CDR message, in ns (None if too short).

    CDR starts with a 4-byte encapsulation header whose second byte is 1 for little endian;
    the first field then lies at offset 4 (int32 sec, uint32 nanosec).
    """
    if len(data) < 12:
        return None
    fmt = '<iI' if data[1] & 1 else '>iI'
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec


@dataclass
class QosDescription:
    """The QoS a publisher offered, as rosbag2 stores it."""

    history: str = 'keep_last'        # keep_last | keep_all
    depth: int = 10
    reliability: str = 'reliable'     # reliable | best_effort
    durability: str = 'volatile'      # volatile | transient_local
    liveliness: str = 'automatic'

    def as_dict(self) -> dict:
        infinite = {'sec': 9223372036, 'nsec': 854775807}
        return {
            'history': self.history, 'depth': self.depth, 'reliability': self.reliability,
            'durability': self.durability, 'deadline': dict(infinite),
            'lifespan': dict(infinite), 'liveliness': self.liveliness,
            'liveliness_lease_duration': dict(infinite),
            'avoid_ros_namespace_conventions': False,
        }


def qos_yaml(profiles: Sequence[QosDescription]) -> str:
    return yaml.safe_dump([p.as_dict() for p in profiles], sort_keys=False)


def parse_qos_yaml(text: str) -> List[QosDescription]:
    """Inverse of qos_yaml; tolerant of rosbag2's older integer enums."""
    if not text:
        return []
    ints = {'history': {1: 'keep_last', 2: 'keep_all'},
            'reliability': {1: 'reliable', 2: 'best_effort'},
            'durability': {1: 'transient_local', 2: 'volatile'}}
    out = []
    for item in yaml.safe_load(text) or []:
        vals = {}
        for key in ('history', 'reliability', 'durability'):
            v = item.get(key, getattr(QosDescription, key))
            vals[key] = ints[key].get(v, 'keep_last') if isinstance(v, int) else str(v)
        out.append(QosDescription(depth=int(item.get('depth', 10)), **vals))
    return out


@dataclass
class TopicStats:
    topic: str
    type: str
    count: int = 0
    first_ns: Optional[int] = None
    last_ns: Optional[int] = None
    qos: str = ''
    type_hash: str = ''


class RecordingWriter:
    """Writes one MCAP file (and the bag's metadata.yaml) for a run.

    ``add_topic`` registers a topic with its full definition and offered QoS; ``write`` adds one
    serialized message. Call ``finish`` to write the summary and metadata.yaml.
    """

    def __init__(self, path: str, chunk_size: int = 256 * 1024,
                 flush_period_ns: int = 500_000_000, compression: str = 'zstd') -> None:
        self.path = path
        self._file = open(path, 'wb')
        comp = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}[compression]
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: Dict[str, int] = {}
        self._channels: Dict[str, int] = {}
        self._seq: Dict[str, int] = {}
        self.stats: Dict[str, TopicStats] = {}
        self._flush_period_ns = flush_period_ns
        self._last_flush = time.monotonic_ns()
        self._dirty = False
        self.closed = False

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def add_topic(self, topic: str, type_name: str, definition: str,
                  qos: Sequence[QosDescription], type_hash: str = '') -> None:
        if topic in self._channels:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg', data=definition.encode())
        meta = {'offered_qos_profiles': qos_yaml(qos)}
        if type_hash:
            meta['topic_type_hash'] = type_hash
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding='cdr', schema_id=self._schemas[type_name],
            metadata=meta)
        self._seq[topic] = 0
        self.stats[topic] = TopicStats(topic, type_name, qos=meta['offered_qos_profiles'],
                                       type_hash=type_hash)

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None) -> None:
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        self._writer.add_message(channel_id=self._channels[topic], log_time=log_time_ns,
                                 data=data, publish_time=pub, sequence=self._seq[topic])
        self._seq[topic] += 1
        st = self.stats[topic]
        st.count += 1
        if st.first_ns is None:
            st.first_ns = log_time_ns
        st.last_ns = log_time_ns
        self._dirty = True
        self.maybe_flush()

    def maybe_flush(self) -> None:
        """Close the open chunk and flush if the last flush is older than the flush period."""
        now = time.monotonic_ns()
        if self._dirty and now - self._last_flush >= self._flush_period_ns:
            self._writer.flush()
            self._last_flush = now
            self._dirty = False

    def finish(self) -> None:
        if self.closed:
            return
        self._writer.finish()
        self._file.close()
        self.closed = True
        write_metadata_yaml(os.path.dirname(self.path) or '.', [os.path.basename(self.path)],
                            list(self.stats.values()))


def write_metadata_yaml(folder: str, files: List[str], stats: List[TopicStats]) -> None:
    """rosbag2 (version 9) metadata.yaml so the run folder is a bag for rosbag2 and rosbags."""
    starts = [s.first_ns for s in stats if s.first_ns is not None]
    ends = [s.last_ns for s in stats if s.last_ns is not None]
    start = min(starts) if starts else 0
    duration = (max(ends) - start) if ends else 0
    total = sum(s.count for s in stats)
    info = {
        'version': 9,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': s.topic, 'type': s.type, 'serialization_format': 'cdr',
                                'offered_qos_profiles': s.qos,
                                'type_description_hash': s.type_hash},
             'message_count': s.count} for s in stats],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': files,
        'files': [{'path': f, 'starting_time': {'nanoseconds_since_epoch': start},
                   'duration': {'nanoseconds': duration}, 'message_count': total}
                  for f in files],
        'custom_data': {},
        'ros_distro': 'jazzy',
    }
    with open(os.path.join(folder, 'metadata.yaml'), 'w', encoding='utf-8') as f:
        yaml.safe_dump({'rosbag2_bagfile_information': info}, f, sort_keys=False)


@dataclass
class RecordedMessage:
    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int


@dataclass
class RecordingInfo:
    path: str
    size_bytes: int
    closed: bool
    problem: str = ''
    profile: str = ''
    topics: Dict[str, TopicStats] = field(default_factory=dict)
    schemas: Dict[str, str] = field(default_factory=dict)  # type -> definition text
    qos: Dict[str, str] = field(default_factory=dict)      # topic -> offered_qos_profiles

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    @property
    def start_ns(self) -> Optional[int]:
        v = [t.first_ns for t in self.topics.values() if t.first_ns is not None]
        return min(v) if v else None

    @property
    def end_ns(self) -> Optional[int]:
        v = [t.last_ns for t in self.topics.values() if t.last_ns is not None]
        return max(v) if v else None


def resolve_path(path: str) -> str:
    """A run folder names its single .mcap file; a file names itself."""
    if os.path.isdir(path):
        files = sorted(f for f in os.listdir(path) if f.endswith('.mcap'))
        if not files:
            raise RecordingError(f'{path}: folder holds no .mcap file')
        return os.path.join(path, files[0])
    return path


class RecordingReader:
    """Sequential reader of a (possibly unclosed) recording.

    ``messages()`` yields RecordedMessage in file order; after iterating, ``info`` tells whether
    the file was closed and what was found. Raises RecordingError for files that are missing,
    empty or not MCAP.
    """

    def __init__(self, path: str) -> None:
        self.path = resolve_path(path)
        if not os.path.exists(self.path):
            raise RecordingError(f'{self.path}: no such file')
        if not os.path.isfile(self.path):
            raise RecordingError(f'{self.path}: not a file')
        size = os.path.getsize(self.path)
        if size == 0:
            raise RecordingError(f'{self.path}: empty file')
        with open(self.path, 'rb') as f:
            magic = f.read(len(MCAP_MAGIC))
        if magic != MCAP_MAGIC:
            raise RecordingError(f'{self.path}: not an MCAP file (bad magic bytes)')
        self.info = RecordingInfo(self.path, size, closed=False)

    def messages(self, topics: Optional[Sequence[str]] = None,
                 start_ns: Optional[int] = None,
                 end_ns: Optional[int] = None) -> Iterator[RecordedMessage]:
        schemas: Dict[int, Schema] = {}
        channels: Dict[int, Channel] = {}
        info = self.info
        wanted = set(topics) if topics else None
        with open(self.path, 'rb') as f:
            reader = StreamReader(f, validate_crcs=True, record_size_limit=1 << 30)
            try:
                for rec in reader.records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                        info.schemas[rec.name] = rec.data.decode(errors='replace')
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                        sch = schemas.get(rec.schema_id)
                        tname = sch.name if sch else ''
                        info.topics.setdefault(rec.topic, TopicStats(rec.topic, tname))
                        info.qos[rec.topic] = rec.metadata.get('offered_qos_profiles', '')
                    elif isinstance(rec, Message):
                        ch = channels.get(rec.channel_id)
                        if ch is None:
                            continue
                        st = info.topics[ch.topic]
                        st.count += 1
                        if st.first_ns is None:
                            st.first_ns = rec.log_time
                        st.last_ns = rec.log_time
                        if wanted is not None and ch.topic not in wanted:
                            continue
                        if start_ns is not None and rec.log_time < start_ns:
                            continue
                        if end_ns is not None and rec.log_time > end_ns:
                            continue
                        yield RecordedMessage(ch.topic, st.type, rec.data, rec.log_time,
                                              rec.publish_time, rec.sequence)
                    elif isinstance(rec, Footer):
                        info.closed = True
                    elif hasattr(rec, 'profile'):
                        info.profile = rec.profile
            except (McapError, EOFError, struct.error, ValueError, OSError) as exc:
                info.problem = f'{type(exc).__name__}: {exc}'.strip()
            except Exception as exc:  # noqa: B902 - a corrupt chunk can fail in a decompressor
                info.problem = f'{type(exc).__name__}: {exc}'.strip()
        if not info.closed and not info.problem:
            info.problem = 'no footer'

    def scan(self) -> RecordingInfo:
        for _ in self.messages():
            pass
        if not self.info.topics and not self.info.closed:
            raise RecordingError(f'{self.path}: truncated MCAP file with no readable data '
                                 f'({self.info.problem})')
        return self.info


def read_all(path: str, topics: Optional[Sequence[str]] = None
             ) -> Tuple[List[RecordedMessage], RecordingInfo]:
    reader = RecordingReader(path)
    msgs = list(reader.messages(topics))
    return msgs, reader.info


def format_info(info: RecordingInfo) -> str:
    """A `ros2 bag info`-like text."""
    def ts(ns: Optional[int]) -> str:
        return '-' if ns is None else f'{ns / 1e9:.3f} s'

    start, end = info.start_ns, info.end_ns
    dur = (end - start) / 1e9 if start is not None and end is not None else 0.0
    lines = [
        f'File:             {info.path}',
        f'Size:             {info.size_bytes / 1024:.1f} KiB',
        'Storage:          mcap (profile ' + (info.profile or '?') + ')',
        f'Closed:           {"yes" if info.closed else "NO: the file was not closed (" + info.problem + "); complete chunks were read"}',  # noqa: E501
        f'Duration:         {dur:.3f} s',
        f'Start:            {ts(start)}',
        f'End:              {ts(end)}',
        f'Messages:         {info.message_count}',
        'Topics:',
    ]
    width = max([len(t) for t in info.topics] + [5])
    for name in sorted(info.topics):
        t = info.topics[name]
        span = ((t.last_ns - t.first_ns) / 1e9) if t.count > 1 else 0.0
        rate = (t.count - 1) / span if span > 0 else 0.0
        lines.append(f'  {name:<{width}}  {t.type:<32} {t.count:>7} msgs  {rate:8.1f} Hz')
    return '\n'.join(lines)
