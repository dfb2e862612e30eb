"""ROS-free tests of the MCAP writer/reader, read back with independent readers."""

import os

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import get_typestore, Stores
from tuna_bringup.bagfile import (format_info, parse_qos_yaml, QosDescription, RecordingError,
                                  RecordingReader, RecordingWriter, stamp_from_cdr)

STRING_DEF = 'string data\n'
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _cdr_string(text: str) -> bytes:
    msg = TYPESTORE.types['std_msgs/msg/String'](data=text)
    return bytes(TYPESTORE.serialize_cdr(msg, 'std_msgs/msg/String'))


def _write(path, n=50, finish=True, flush_ns=0):
    w = RecordingWriter(str(path), flush_period_ns=flush_ns)
    w.add_topic('/chatter', 'std_msgs/msg/String', STRING_DEF,
                [QosDescription(depth=10, durability='transient_local')])
    for i in range(n):
        w.write('/chatter', _cdr_string(f'hello {i}'), 1_000_000_000 + i * 10_000_000)
    if finish:
        w.finish()
    return w


def test_roundtrip_with_independent_readers(tmp_path):
    path = tmp_path / 'bag' / 'bag.mcap'
    os.makedirs(path.parent)
    _write(path)
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == 'ros2'
        msgs = list(reader.iter_decoded_messages())
    assert [m[3].data for m in msgs] == [f'hello {i}' for i in range(50)]
    schema, channel = msgs[0][0], msgs[0][1]
    assert schema.encoding == 'ros2msg' and schema.name == 'std_msgs/msg/String'
    assert channel.message_encoding == 'cdr'
    assert parse_qos_yaml(channel.metadata['offered_qos_profiles'])[0].durability == \
        'transient_local'
    with RosbagsReader(path.parent) as bag:
        got = [TYPESTORE.deserialize_cdr(raw, c.msgtype).data for c, _, raw in bag.messages()]
        assert got == [f'hello {i}' for i in range(50)]
        assert bag.connections[0].ext.offered_qos_profiles[0].depth == 10


def test_unclosed_file_keeps_flushed_chunks(tmp_path):
    path = tmp_path / 'crash.mcap'
    w = _write(path, n=30, finish=False, flush_ns=0)  # flush after every message
    w._file.flush()
    # Simulate a kill: the file is left as it is, without summary or footer.
    info = RecordingReader(str(path)).scan()
    assert not info.closed
    assert info.topics['/chatter'].count == 30
    assert 'not closed' in format_info(info)


def test_truncated_mid_chunk(tmp_path):
    path = tmp_path / 'cut.mcap'
    _write(path, n=200)
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    info = RecordingReader(str(path)).scan()
    assert not info.closed
    assert info.problem


@pytest.mark.parametrize('content,needle', [
    (None, 'no such file'), (b'', 'empty'), (b'hello world, not mcap', 'not an MCAP'),
    (b'\x89MCAP0\r\n', 'truncated')])
def test_bad_files_give_one_line_errors(tmp_path, content, needle):
    path = tmp_path / 'x.mcap'
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(RecordingError) as err:
        RecordingReader(str(path)).scan()
    assert needle in str(err.value)
    assert '\n' not in str(err.value)


def test_stamp_from_cdr():
    stamp = TYPESTORE.types['builtin_interfaces/msg/Time'](sec=12, nanosec=345)
    clock = TYPESTORE.types['rosgraph_msgs/msg/Clock'](clock=stamp)
    data = bytes(TYPESTORE.serialize_cdr(clock, 'rosgraph_msgs/msg/Clock'))
    assert stamp_from_cdr(data) == 12_000_000_345
    assert stamp_from_cdr(b'\x00\x01') is None


def test_a_full_disk_fails_once_with_a_reason_and_loses_no_flushed_data(tmp_path):
    """/dev/full refuses every write with ENOSPC, as a full disk does."""
    from tuna_bringup.bagfile import RecordingWriteFailed
    w = RecordingWriter('/dev/full', flush_period_ns=0)
    with pytest.raises(RecordingWriteFailed) as exc:
        w.add_topic('/a', 'std_msgs/msg/String', 'string data\n', [QosDescription()])
        for k in range(10):
            w.write('/a', b'\x00\x01\x00\x00\x02\x00\x00\x00x\x00', k)
    assert 'No space left on device' in str(exc.value) and '/dev/full' in str(exc.value)
    assert 'keeps nothing' in str(exc.value)
    # Refused from then on with the same reason; finish() only closes.
    with pytest.raises(RecordingWriteFailed, match='No space left'):
        w.write('/a', b'', 99)
    w.finish()
    assert w.closed
