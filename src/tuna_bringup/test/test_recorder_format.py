"""What the recorder node puts in the bag about each topic: QoS profiles and type hashes."""

from rclpy.duration import Duration, Infinite
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.type_hash import TypeHash
from rosbags.typesys import get_typestore, Stores
from tuna_bringup.bagfile import INFINITE_NS, QosDescription
from tuna_bringup.recorder_node import advertised_type_hash, describe_qos, local_type_hash
from tuna_common import qos

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def test_describe_qos_keeps_every_policy_as_rmw_names_it():
    # A profile made here leaves the durations unspecified (0), as rmw does; discovery
    # reports what DDS uses (infinite), and that is what the recorder gets and keeps.
    assert describe_qos(qos.LATCHED) == QosDescription(
        history='keep_last', depth=1, reliability='reliable', durability='transient_local',
        liveliness='system_default', deadline_ns=0, lifespan_ns=0,
        liveliness_lease_duration_ns=0)
    # What discovery reports for /rosout: history unknown, depth 0, a 10 s lifespan.
    rosout = QoSProfile(history=HistoryPolicy.UNKNOWN, depth=0,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL,
                        liveliness=LivelinessPolicy.AUTOMATIC,
                        lifespan=Duration(seconds=10), deadline=Infinite)
    d = describe_qos(rosout)
    assert (d.history, d.depth, d.liveliness) == ('unknown', 0, 'automatic')
    assert d.lifespan_ns == 10_000_000_000 and d.deadline_ns == INFINITE_NS
    assert d.as_dict()['lifespan'] == {'sec': 10, 'nsec': 0}


def test_type_hash_as_rosbag2_derives_it():
    string = TYPESTORE.hash_rihs01('std_msgs/msg/String')
    h = TypeHash(version=1, value=bytes.fromhex(string.split('_', 1)[1]))
    other = TypeHash(version=1, value=bytes(32))
    assert advertised_type_hash([TypeHash(), h, h]) == string   # unset ones are skipped
    assert advertised_type_hash([h, other]) == ''                 # a conflict: unknown
    assert advertised_type_hash([TypeHash(), None]) == ''


def test_local_type_hash_is_rosidl_s():
    for name in ('std_msgs/msg/String', 'rosgraph_msgs/msg/Clock', 'rcl_interfaces/msg/Log',
                 'sensor_msgs/msg/JointState'):
        assert local_type_hash(name) == TYPESTORE.hash_rihs01(name), name
    assert local_type_hash('tuna_msgs/msg/GaitCommand').startswith('RIHS01_')
    assert local_type_hash('no_such_pkg/msg/Nothing') == ''
