"""The URDF parses with a standard library and its kinematics are the simulator's."""

import io
import math
import os

import numpy as np
import pytest
from tuna_description.geometry import (fin_planform, fish_geometry, segment_mesh, top_outline,
                                       world_poses)
from tuna_description.state import (fin_transform, moving_transforms, quaternion_yaw,
                                    static_transforms, Trail, yaw_quaternion)
from tuna_description.urdf import mesh_files, urdf_xml
from tuna_sim.model import ChainModel
from tuna_sim.params import BodyParams, EMJointParams, FishParams
import yourdfpy

MESHES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'meshes')


def load(xml: str) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.StringIO(xml), build_scene_graph=True, load_meshes=False,
                              build_collision_scene_graph=False)


def planar(T: np.ndarray) -> tuple:
    """(x, y, yaw) of a 4x4 transform that should be a planar one (z, roll, pitch zero)."""
    assert abs(T[2, 3]) < 1e-12 and np.allclose(T[2, :3], [0, 0, 1], atol=1e-12)
    return T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])


@pytest.mark.parametrize('fin', ['rigid', 'passive'])
def test_urdf_parses_with_the_fishs_links_joints_and_limits(fin: str) -> None:
    body = BodyParams(fin_joint=fin)
    em = EMJointParams()
    geom = fish_geometry(body)
    robot = load(urdf_xml(geom))
    assert robot.validate()
    assert set(robot.link_map) == {'base_link', 'link1', 'link2', 'link3', 'caudal_fin',
                                   'imu_link'}
    assert robot.base_link == 'base_link'
    for i in (1, 2, 3):
        j = robot.joint_map[f'joint{i}']
        assert j.type == 'revolute' and list(j.axis) == [0, 0, 1]
        assert j.limit.lower == -em.theta_stop and j.limit.upper == em.theta_stop == 0.6
        assert j.limit.effort > 1.0 and j.limit.velocity > 15.0
        assert float(j.dynamics.damping) == pytest.approx(em.viscous)
    fj = robot.joint_map['caudal_fin_joint']
    assert fj.type == ('revolute' if fin == 'passive' else 'fixed')
    assert robot.actuated_joint_names == (['joint1', 'joint2', 'joint3']
                                          + (['caudal_fin_joint'] if fin == 'passive' else []))
    # Inertials are the simulator's segment table: total mass and each segment's yaw inertia.
    segs = body.segments()
    masses = [robot.link_map[n].inertial.mass for n in
              ('base_link', 'link1', 'link2', 'link3', 'caudal_fin')]
    assert masses == pytest.approx([s.mass for s in segs])
    assert sum(masses) == pytest.approx(ChainModel(FishParams(body=body)).total_mass)
    izz = [robot.link_map[n].inertial.inertia[2, 2] for n in
           ('base_link', 'link1', 'link2', 'link3', 'caudal_fin')]
    assert izz == pytest.approx([s.inertia for s in segs], rel=1e-5)
    # Visuals are meshes of the body, not boxes.
    for name in ('base_link', 'link1', 'caudal_fin'):
        g = robot.link_map[name].visuals[0].geometry
        assert g.mesh is not None and g.box is None
        assert g.mesh.filename == f'package://tuna_description/meshes/{name}.stl'


@pytest.mark.parametrize('n,fin', [(3, 'rigid'), (3, 'passive'), (5, 'rigid')])
def test_forward_kinematics_is_the_simulators_on_random_angles(n: int, fin: str) -> None:
    """yourdfpy's FK of the URDF and the geometry core's world poses put every joint at the
    simulator's joint points p_1..p_(n+1) and give every link the simulator's body angle."""
    params = FishParams(body=BodyParams(n_joints=n, fin_joint=fin))
    model = ChainModel(params)
    geom = fish_geometry(params.body)
    robot = load(urdf_xml(geom))
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = np.zeros(model.nq)
        q[:2] = rng.uniform(-1.0, 1.0, 2)
        q[2] = rng.uniform(-math.pi, math.pi)
        q[3:] = rng.uniform(-0.6, 0.6, model.nj)
        phi, r, p, _ = model.points(q)
        angles = q[3:3 + n]
        fin_angle = q[3 + n] if fin == 'passive' else 0.0
        cfg = {f'joint{i + 1}': angles[i] for i in range(n)}
        if fin == 'passive':
            cfg['caudal_fin_joint'] = fin_angle
        robot.update_cfg(cfg)
        head = np.array([[math.cos(q[2]), -math.sin(q[2]), 0, q[0]],
                         [math.sin(q[2]), math.cos(q[2]), 0, q[1]], [0, 0, 1, 0],
                         [0, 0, 0, 1]])
        poses = world_poses(geom, tuple(q[:3]), angles, fin_angle)
        links = ['base_link'] + [f'link{i}' for i in range(1, n + 1)] + ['caudal_fin']
        for k, name in enumerate(links):
            x, y, yaw = planar(head @ robot.get_transform(name, 'base_link'))
            assert math.remainder(yaw - phi[k], 2 * math.pi) == pytest.approx(0, abs=1e-12)
            assert poses[name][2] == pytest.approx(phi[k], abs=1e-12)
            if k == 0:
                origin = q[:2]
            else:
                origin = p[k - 1]     # link k hangs from joint k; the fin from p_(n+1)
            assert (x, y) == pytest.approx(tuple(origin), abs=1e-12)
            assert poses[name][:2] == pytest.approx(tuple(origin), abs=1e-12)
            # The centre of mass from the URDF inertial is the simulator's body centre.
            com = head @ robot.get_transform(name, 'base_link') @ np.append(
                robot.link_map[name].inertial.origin[:3, 3], 1.0)
            assert com[:2] == pytest.approx(tuple(r[k]), abs=1e-12)


def test_transforms_from_joint_states_match_the_urdf() -> None:
    geom = fish_geometry(BodyParams(fin_joint='passive'))
    robot = load(urdf_xml(geom))
    angles = [0.3, -0.2, 0.5]
    tfs = moving_transforms(geom, ['joint3', 'joint1', 'joint2'], [0.5, 0.3, -0.2])
    robot.update_cfg({'joint1': 0.3, 'joint2': -0.2, 'joint3': 0.5, 'caudal_fin_joint': -0.4})
    for parent, child, x, y, yaw in tfs + [fin_transform(geom, -0.4)]:
        assert (x, y, yaw) == pytest.approx(planar(robot.get_transform(child, parent)),
                                            abs=1e-12)
    assert [t[1] for t in tfs] == ['link1', 'link2', 'link3']
    assert [t[1] for t in static_transforms(geom)] == ['imu_link']   # the fin moves
    assert [t[1] for t in static_transforms(fish_geometry())] == ['caudal_fin', 'imu_link']
    with pytest.raises(ValueError, match='no joint3'):
        moving_transforms(geom, ['joint1', 'joint2'], angles[:2])
    with pytest.raises(ValueError, match='not finite'):
        moving_transforms(geom, ['joint1', 'joint2', 'joint3'], [0.1, float('nan'), 0.0])
    for yaw in (-3.0, -0.4, 0.0, 1.2, 3.1):
        assert quaternion_yaw(*yaw_quaternion(yaw)) == pytest.approx(yaw)


def test_frame_prefix_names_every_link_and_joint() -> None:
    robot = load(urdf_xml(fish_geometry(), frame_prefix='fish2/'))
    assert all(n.startswith('fish2/') for n in robot.link_map)
    assert all(n.startswith('fish2/') for n in robot.joint_map)
    assert robot.base_link == 'fish2/base_link'


def test_installed_meshes_are_the_generated_ones() -> None:
    """meshes/ is generated (python -m tuna_description.urdf --meshes meshes): a change of the
    body table must regenerate it."""
    files = mesh_files(fish_geometry())
    assert sorted(files) == sorted(f for f in os.listdir(MESHES) if f.endswith('.stl'))
    for name, data in files.items():
        with open(os.path.join(MESHES, name), 'rb') as f:
            assert f.read() == data, f'{name} is stale: regenerate the meshes'


def test_shapes_have_the_tables_dimensions() -> None:
    geom = fish_geometry()
    body = BodyParams()
    assert geom.body_length == pytest.approx(sum(s.length for s in body.segments()))
    for lk, seg in zip(geom.links, body.segments()):
        tris = segment_mesh(geom, lk.name)
        pts = tris.reshape(-1, 3)
        assert pts[:, 0].max() - pts[:, 0].min() == pytest.approx(seg.length, rel=1e-9)
        assert pts[:, 1].max() - pts[:, 1].min() == pytest.approx(seg.width, rel=0.02)
        assert pts[:, 2].max() - pts[:, 2].min() == pytest.approx(seg.height, rel=0.02)
        out = top_outline(geom, lk.name)
        assert np.ptp(out[:, 0]) == pytest.approx(seg.length)
    # The head's nose is at +l/2, rounded: the outline closes to a point there.
    head = top_outline(geom, 'base_link')
    assert head[0] == pytest.approx([body.head.length / 2, 0.0])
    fin = fin_planform(geom)
    assert np.ptp(fin[:, 1]) == pytest.approx(body.fin.height)


def test_trail_keeps_a_window_of_spaced_points() -> None:
    tr = Trail(window=1.0, spacing=0.095)
    for k in range(300):
        tr.add(k * 0.01, k * 0.001, 0.0)
    ts = [p.t for p in tr.points]
    assert ts[-1] == pytest.approx(2.9) and ts[0] == pytest.approx(1.9)    # every 10th
    assert len(ts) == 11 and all(b - a >= 0.095 for a, b in zip(ts, ts[1:]))
    tr.add(0.0, 0.0, 0.0)           # time went back: a new trail
    assert len(tr.points) == 1
    with pytest.raises(ValueError):
        Trail(window=1.0, spacing=2.0)


def test_stamp_groups_release_each_stamp_once_whatever_the_arrival_order() -> None:
    from tuna_description.state import StampGroups
    orders = [['odom', 'joints', 'fin'], ['fin', 'joints', 'odom'], ['joints', 'odom', 'fin']]
    released = []
    for order in orders:
        g = StampGroups(('joints', 'odom', 'fin'))
        out = []
        for t in (0, 10, 20):
            for kind in order:
                out += g.add(kind, t, (kind, t))
        released.append(out)
    assert released[0] == released[1] == released[2]
    assert [t for t, _ in released[0]] == [0, 10, 20]
    assert all(len(group) == 3 for _, group in released[0])


def test_stamp_groups_never_hold_back_or_lose_a_sample() -> None:
    from tuna_description.state import StampGroups
    g = StampGroups(('joints', 'odom'), max_pending=3)
    assert g.add('joints', 0, 'j0') == []
    # odom 0 never comes: joints 0 goes out with the next complete stamp, alone.
    assert g.add('odom', 10, 'o10') == []
    assert g.add('joints', 10, 'j10') == [(0, {'joints': 'j0'}),
                                          (10, {'joints': 'j10', 'odom': 'o10'})]
    # A kind that stops: released once max_pending stamps wait.
    out = []
    for t in (20, 30, 40, 50):
        out += g.add('joints', t, f'j{t}')
    assert out == [(20, {'joints': 'j20'})]
    # Late (at or before the last release) goes out alone at once; before it starts over.
    assert g.add('odom', 20, 'o20') == [(20, {'odom': 'o20'})]
    assert g.add('joints', 5, 'j5') == [(5, {'joints': 'j5'}), (30, {'joints': 'j30'}),
                                        (40, {'joints': 'j40'}), (50, {'joints': 'j50'})]
    with pytest.raises(ValueError):
        g.add('imu', 60, None)
