"""TF, robot_description and markers of a real run, read back with an independent reader."""

import io
import math
import os

from conftest import next_domain, tuna
import pytest
from test_graph import read_ros2_messages
from tuna_description.geometry import fish_geometry, joint_transforms, segment_mesh
from tuna_description.urdf import urdf_xml
from tuna_sim.params import BodyParams
import yourdfpy


def stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y ** 2 + q.z ** 2))


def by_topic(path):
    out = {}
    for channel, _, msg in read_ros2_messages(path):
        out.setdefault(channel.topic, []).append((channel, msg))
    return out


def check_tf(msgs, prefix: str, fin: str) -> None:
    geom = fish_geometry(BodyParams(fin_joint=fin))
    p = prefix
    ns = '/' + (p.rstrip('/') if p else 'tuna')
    # robot_description: the generated URDF, parsed by a standard library.
    (ch, desc), = msgs[f'{ns}/robot_description']
    assert ch.schema_id and desc.data == urdf_xml(geom, p)
    robot = yourdfpy.URDF.load(io.StringIO(desc.data), load_meshes=False)
    assert robot.base_link == p + 'base_link'
    # /tf_static: the fixed joints.
    static = {t.child_frame_id: t for _, m in msgs['/tf_static'] for t in m.transforms}
    expect_static = {p + 'imu_link'} | ({p + 'caudal_fin'} if fin == 'rigid' else set())
    assert set(static) == expect_static
    assert static[p + 'imu_link'].header.frame_id == p + 'base_link'
    # /tf at the stamps of the joint states and the odometry, equal to them.
    tf = {}
    for _, m in msgs['/tf']:
        for t in m.transforms:
            tf[(stamp(t), t.child_frame_id)] = t
    states = [m for _, m in msgs[f'{ns}/joint_states']]
    assert len(states) > 150
    imu = msgs[f'{ns}/imu'][0][1]
    assert imu.header.frame_id == p + 'imu_link'
    for js in states:
        local = joint_transforms(geom, list(js.position))
        for i in (1, 2, 3):
            t = tf[(stamp(js), f'{p}link{i}')]
            parent, (x, y, _) = local[f'link{i}']
            assert t.header.frame_id == p + parent
            assert yaw(t.transform.rotation) == pytest.approx(js.position[i - 1], abs=1e-12)
            assert (t.transform.translation.x, t.transform.translation.y) == (x, y)
    odoms = [m for _, m in msgs[f'{ns}/odom']]
    assert len(odoms) == len(states)
    for od in odoms:
        assert (od.header.frame_id, od.child_frame_id) == (p + 'odom', p + 'base_link')
        t = tf[(stamp(od), p + 'base_link')]
        assert t.header.frame_id == p + 'odom'
        assert t.transform.translation.x == od.pose.pose.position.x
        assert t.transform.translation.y == od.pose.pose.position.y
        assert t.transform.rotation.z == pytest.approx(od.pose.pose.orientation.z, abs=1e-15)
    if fin == 'passive':
        fins = [m for _, m in msgs[f'{ns}/fin_state']]
        assert len(fins) == len(states)
        moved = 0.0
        for fm in fins:
            t = tf[(stamp(fm), p + 'caudal_fin')]
            assert t.header.frame_id == p + 'link3'
            assert yaw(t.transform.rotation) == pytest.approx(fm.position[0], abs=1e-12)
            moved = max(moved, abs(fm.position[0]))
        assert moved > 0.05     # the fin swings on its joint
    # Markers: the trail follows the odometry, the caption gives the gait.
    arrays = [m for _, m in msgs[f'{ns}/markers']]
    assert len(arrays) >= 5
    last = {mk.ns: mk for mk in arrays[-1].markers}
    trail = last['trail']
    assert trail.header.frame_id == p + 'odom' and len(trail.points) > 10
    od_xy = {(o.pose.pose.position.x, o.pose.pose.position.y) for o in odoms}
    assert all((pt.x, pt.y) in od_xy for pt in trail.points)
    assert '3.00 Hz' in last['caption'].text and 'm/s' in last['caption'].text
    # The body as frame-locked triangles in each link frame: the meshes of the URDF.
    (_, body), = msgs[f'{ns}/body_markers']
    frames = {mk.header.frame_id: mk for mk in body.markers}
    assert set(frames) == {p + n for n in ('base_link', 'link1', 'link2', 'link3',
                                           'caudal_fin')}
    for name, mk in frames.items():
        tris = segment_mesh(geom, name[len(p):])
        assert mk.type == 11 and mk.frame_locked     # visualization_msgs TRIANGLE_LIST
        assert len(mk.points) == tris.size // 3
        assert (mk.points[-1].x, mk.points[-1].y) == pytest.approx(tuple(tris[-1, -1, :2]))


def test_run_records_tf_robot_description_and_markers(default_run):
    _, run_dir = default_run
    check_tf(by_topic(os.path.join(run_dir, 'base.mcap')), '', 'rigid')


def test_second_fish_has_prefixed_frames_and_a_passive_fin(runs_dir):
    """Another namespace prefixes every frame (fish side by side share /tf); the passive fin's
    transform comes from the simulator's fin_state."""
    tuna('run', '--duration', 2, '--name', 'fish2', '--namespace', '/fish2', '--fin',
         'passive', '--runs-dir', runs_dir, '--domain-id', next_domain(), '--no-status')
    check_tf(by_topic(os.path.join(runs_dir, 'fish2', 'fish2.mcap')), 'fish2/', 'passive')
