"""Message definition text as rosbag2 writes it, checked by an independent parser."""

from mcap_ros2._dynamic import generate_dynamic
from tuna_bringup.msgdefs import first_field_is_stamp, full_definition, nested_types


def test_nested_types_skip_constants_and_primitives():
    text = 'uint8 A=1\nstd_msgs/Header header\nfloat64[] x\nPoint p  # c\nstring<=5 s\n'
    assert nested_types(text, 'geometry_msgs') == ['std_msgs/Header', 'geometry_msgs/Point']


def test_full_definitions_parse():
    for t in ('nav_msgs/msg/Odometry', 'sensor_msgs/msg/Imu', 'tuna_msgs/msg/GaitCommand',
              'diagnostic_msgs/msg/DiagnosticArray', 'rosgraph_msgs/msg/Clock'):
        text = full_definition(t)
        decoders = generate_dynamic(t, text)
        assert t in decoders or t.replace('/msg/', '/') in decoders
    odom = full_definition('nav_msgs/msg/Odometry')
    assert 'MSG: geometry_msgs/PoseWithCovariance' in odom
    assert odom.count('MSG: std_msgs/Header') == 1


def test_first_field_is_stamp():
    assert first_field_is_stamp('nav_msgs/msg/Odometry')
    assert first_field_is_stamp('rosgraph_msgs/msg/Clock')
    assert first_field_is_stamp('tuna_msgs/msg/CoilCommand')
    assert not first_field_is_stamp('std_msgs/msg/String')
