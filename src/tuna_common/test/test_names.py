"""Frame names of one fish among several."""

from tuna_common import names


def test_frame_prefix_is_empty_in_the_default_namespace_only() -> None:
    assert names.frame_prefix(names.DEFAULT_NAMESPACE) == ''
    assert names.frame_prefix('/fish2') == 'fish2/'
    assert names.frame_prefix('/lab/fish2') == 'lab/fish2/'
    for ns in ('/tuna', '/fish2', '/lab/fish2'):
        assert names.frame_prefix_problem(names.frame_prefix(ns)) == ''


def test_bad_frame_prefixes_are_refused_with_the_rule() -> None:
    for bad in ('/fish2/', 'fish2', 'a b/', 'a//'):
        assert 'must be' in names.frame_prefix_problem(bad), bad


def test_streams_are_told_from_latched_topics_by_name():
    for topic in ('/clock', '/tuna/joint_states', '/fish2/imu', '/tuna/odom', '/tuna/fin_state',
                  '/tuna/joint3/reference', '/tuna/joint1/coil_command',
                  '/tuna/joint2/swing_estimate', 'joint_states'):
        assert names.is_stream(topic), topic
    for topic in ('/tf_static', '/tuna/robot_description', '/tuna/gait_command', '/tf',
                  '/tuna/body_markers', '/diagnostics', '/tuna/joint_states_old'):
        assert not names.is_stream(topic), topic
