"""The recording of a real run as rosbag2 Jazzy would have it: metadata, records and times."""

import os
import warnings

from conftest import tuna
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader
from tuna_bringup.bagfile import (BAG_METADATA_KEY, BAG_METADATA_RECORD,
                                  rosbag2_decode_problems)
import yaml

SECOND = 1_000_000_000


def _metadata(run_dir):
    with open(os.path.join(run_dir, 'metadata.yaml'), encoding='utf-8') as f:
        return yaml.safe_load(f)['rosbag2_bagfile_information']


def _read(run_dir):
    with open(os.path.join(run_dir, 'base.mcap'), 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        header = reader.get_header()
        msgs = [(c.topic, m.log_time, m.publish_time, d)
                for _, c, m, d in reader.iter_decoded_messages(log_time_order=False)]
    return header, records, msgs


def test_metadata_is_what_rosbag2_decodes(default_run):
    _, run_dir = default_run
    meta = _metadata(run_dir)
    assert rosbag2_decode_problems(meta) == []
    assert meta['version'] == 9 and meta['ros_distro'] == 'jazzy'
    assert meta['relative_file_paths'] == ['base.mcap']
    for entry in meta['topics_with_message_count']:
        tm = entry['topic_metadata']
        assert tm['type_description_hash'].startswith('RIHS01_'), tm['name']
        assert isinstance(tm['offered_qos_profiles'], list) and tm['offered_qos_profiles']
    header, records, _ = _read(run_dir)
    assert header.profile == 'ros2'
    assert yaml.safe_load(records[BAG_METADATA_RECORD][BAG_METADATA_KEY]) == meta
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with RosbagsReader(run_dir) as bag:
            assert bag.ros_distro == 'jazzy'
            assert bag.message_count == meta['message_count']
            assert all(c.ext.offered_qos_profiles for c in bag.connections)
    # ./tuna info reads the new file as the old ones.
    assert 'Closed:           yes' in tuna('info', run_dir).stdout


def test_one_time_base_per_file(default_run):
    """log_time and publish_time are both ROS time (simulated time in lockstep): no wall-clock
    publish times next to simulated log times (the /rosout and sim-status stamps)."""
    _, run_dir = default_run
    meta = _metadata(run_dir)
    _, _, msgs = _read(run_dir)
    logs = [m[1] for m in msgs]
    first, last = min(logs), max(logs)
    assert meta['starting_time']['nanoseconds_since_epoch'] == first
    assert meta['duration']['nanoseconds'] == last - first
    assert last < 10 * SECOND            # 3 s of simulated time, not the epoch
    for topic, log, pub, _ in msgs:
        assert abs(pub - log) < SECOND, (topic, log, pub)
        assert first - SECOND < pub < last + SECOND, (topic, pub)
    by_topic = {}
    for topic, log, pub, d in msgs:
        by_topic.setdefault(topic, []).append((log, pub, d))
    # /clock: its own value; header-stamped data: the header stamp.
    for _, pub, d in by_topic['/clock']:
        assert pub == d.clock.sec * SECOND + d.clock.nanosec
    for _, pub, d in by_topic['/tuna/joint_states']:
        assert pub == d.header.stamp.sec * SECOND + d.header.stamp.nanosec
    # /rosout is stamped with wall time by rcl: the receive time stands in.
    assert by_topic['/rosout'] and all(log == pub for log, pub, _ in by_topic['/rosout'])
    # The latched gait command has an empty stamp: the receive time too.
    assert all(log == pub for log, pub, _ in by_topic['/tuna/gait_command'])
