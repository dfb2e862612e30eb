"""The fish's links, joints and body shape, read from the simulator's body table (ROS-free).

One source: every length, mass and width comes from ``tuna_sim.params`` (``BodyParams``,
``EMJointParams``, ``SensorParams``); this module only arranges them as a kinematic tree.

Frames (REP-103: x forward, y left, z up), all planar rotations about z:

* ``base_link``: the head, origin at the head's centre of mass (the pose ``odom`` reports).
* ``link<i>`` (i = 1..n): origin at joint i, which lies at x = -l_head / 2 in ``base_link``
  for i = 1 and at x = -l_(i-1) in ``link<i-1>`` otherwise; the link extends along -x.
  Joint i turns ``link<i>`` by theta_i about z relative to its parent, as in the simulator
  (phi_i = psi + theta_1 + ... + theta_i).
* ``caudal_fin``: origin at the end of link n (x = -l_n); fixed to it, or turned by the
  passive fin angle theta_f with ``fin_joint = 'passive'``.
* ``imu_link``: fixed in ``base_link`` at ``SensorParams.imu_offset``.

Shape: each segment is a loft of elliptic sections (half-width w/2, half-height h/2 from the
segment table), tapering from one segment's width to the next; the head has a rounded nose;
the caudal fin is a thin crescent in the x-z plane with the table's chord and span.
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from tuna_sim.params import BodyParams, EMJointParams, SensorParams

FRAME_BASE = 'base_link'
FRAME_IMU = 'imu_link'
FRAME_FIN = 'caudal_fin'
FIN_JOINT = 'caudal_fin_joint'
IMU_JOINT = 'imu_joint'
# Fastest swing the paper drives (5 Hz, reference section 5) at the full stop angle: the
# velocity limit written into the URDF joints (rad/s).
MAX_SWING_HZ = 5.0
# Peduncle: the last link narrows to this fraction of its own width and height.
PEDUNCLE_FRACTION = 0.45


@dataclass(frozen=True)
class Link:
    """One link of the tree and the joint that carries it (None for the root)."""

    name: str
    parent: Optional[str]
    joint: Optional[str]
    joint_type: str            # 'revolute' | 'fixed' | 'root'
    origin_x: float            # joint origin along the parent's x axis (m)
    origin_y: float
    length: float              # along -x from the link origin (m); 0 for imu_link
    mass: float                # kg
    com_x: float               # centre of mass in the link frame (m)
    izz: float                 # yaw inertia about the centre of mass (kg m^2)
    width: float               # horizontal extent (m)
    height: float              # vertical extent (m)
    limit: float = 0.0         # |theta| stop of a revolute joint (rad)
    effort: float = 0.0        # N m
    velocity: float = 0.0      # rad/s
    damping: float = 0.0       # N m s/rad
    friction: float = 0.0      # N m
    stiffness: float = 0.0     # N m/rad (passive fin spring)


@dataclass(frozen=True)
class FishGeometry:
    """The kinematic tree of one fish, in chain order: base_link, link1..n, caudal_fin,
    imu_link."""

    links: Tuple[Link, ...]
    n_joints: int
    passive_fin: bool
    profiles: Dict[str, Tuple[np.ndarray, np.ndarray, np.ndarray]]

    def link(self, name: str) -> Link:
        for lk in self.links:
            if lk.name == name:
                return lk
        raise KeyError(name)

    @property
    def joint_names(self) -> List[str]:
        """The actuated joints, joint1..n, in order."""
        return [lk.joint for lk in self.links if lk.name.startswith('link')]

    @property
    def body_length(self) -> float:
        """Nose to fin tip along the straight spine (m)."""
        return sum(lk.length for lk in self.links)


def _profile(x0: float, x1: float, w0: float, w1: float, h0: float, h1: float,
             stations: int, nose: bool = False) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stations x (from x0 forward to x1 behind), half-widths and half-heights (m)."""
    u = np.linspace(0.0, 1.0, stations)
    x = x0 + (x1 - x0) * u
    if nose:
        # Quarter ellipse from the nose tip (u = 0) to the full section (u = 1).
        s = np.sqrt(np.clip(u * (2.0 - u), 0.0, 1.0))
        return x, 0.5 * w1 * s, 0.5 * h1 * s
    return x, 0.5 * (w0 + (w1 - w0) * u), 0.5 * (h0 + (h1 - h0) * u)


def fish_geometry(body: Optional[BodyParams] = None, joint: Optional[EMJointParams] = None,
                  sensors: Optional[SensorParams] = None, stations: int = 12) -> FishGeometry:
    """The tree of the fish the simulator models with these parameters (defaults: its own)."""
    body = body or BodyParams()
    joint = joint or EMJointParams()
    sensors = sensors or SensorParams()
    head = body.head
    tail = body.tail_links()
    fin = body.fin
    n = len(tail)
    # Stall torque: the torque constant at the stop side's saturation, at the current limit.
    effort = joint.k0 * (1.0 + joint.k1 * joint.theta_sat / joint.theta_ref) * joint.i_max
    velocity = 2.0 * math.pi * MAX_SWING_HZ * joint.theta_stop
    links = [Link(FRAME_BASE, None, None, 'root', 0.0, 0.0, head.length, head.mass, 0.0,
                  head.inertia, head.width, head.height)]
    profiles = {FRAME_BASE: _profile(0.5 * head.length, -0.5 * head.length, 0.0, head.width,
                                     0.0, head.height, stations, nose=True)}
    parent, origin = FRAME_BASE, -0.5 * head.length
    for i, seg in enumerate(tail, start=1):
        name = f'link{i}'
        links.append(Link(name, parent, f'joint{i}', 'revolute', origin, 0.0, seg.length,
                          seg.mass, -0.5 * seg.length, seg.inertia, seg.width, seg.height,
                          limit=joint.theta_stop, effort=effort, velocity=velocity,
                          damping=joint.viscous, friction=joint.coulomb))
        if i < n:
            w1, h1 = tail[i].width, tail[i].height
        else:
            w1, h1 = PEDUNCLE_FRACTION * seg.width, PEDUNCLE_FRACTION * seg.height
        profiles[name] = _profile(0.0, -seg.length, seg.width, w1, seg.height, h1, stations)
        parent, origin = name, -seg.length
    fin_type = 'revolute' if body.passive_fin else 'fixed'
    links.append(Link(FRAME_FIN, parent, FIN_JOINT, fin_type, origin, 0.0, fin.length,
                      fin.mass, -0.5 * fin.length, fin.inertia, fin.width, fin.height,
                      limit=body.fin_stop if body.passive_fin else 0.0,
                      damping=body.fin_damping if body.passive_fin else 0.0,
                      stiffness=body.fin_stiffness if body.passive_fin else 0.0))
    imu_x, imu_y = sensors.imu_offset
    links.append(Link(FRAME_IMU, FRAME_BASE, IMU_JOINT, 'fixed', float(imu_x), float(imu_y),
                      0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    return FishGeometry(tuple(links), n, body.passive_fin, profiles)


Pose2 = Tuple[float, float, float]   # x (m), y (m), yaw (rad)


def joint_transforms(geom: FishGeometry, angles: Sequence[float],
                     fin_angle: float = 0.0) -> Dict[str, Tuple[str, Pose2]]:
    """child link -> (parent link, pose of the child frame in the parent frame).

    ``angles`` are theta_1..theta_n (rad); ``fin_angle`` theta_f (rad, used only with the
    passive fin). Fixed joints (imu_link, a rigid fin) are included with zero rotation.
    """
    if len(angles) != geom.n_joints:
        raise ValueError(f'expected {geom.n_joints} joint angles, got {len(angles)}')
    out = {}
    k = 0
    for lk in geom.links:
        if lk.parent is None:
            continue
        if lk.name.startswith('link'):
            yaw = float(angles[k])
            k += 1
        elif lk.name == FRAME_FIN and geom.passive_fin:
            yaw = float(fin_angle)
        else:
            yaw = 0.0
        out[lk.name] = (lk.parent, (lk.origin_x, lk.origin_y, yaw))
    return out


def compose(a: Pose2, b: Pose2) -> Pose2:
    """Pose b (given in frame a) expressed in a's parent: a * b."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def world_poses(geom: FishGeometry, head: Pose2, angles: Sequence[float],
                fin_angle: float = 0.0) -> Dict[str, Pose2]:
    """Pose of every link frame in the world (odom) frame, given the head's pose."""
    poses = {FRAME_BASE: tuple(float(v) for v in head)}
    for child, (parent, local) in joint_transforms(geom, angles, fin_angle).items():
        poses[child] = compose(poses[parent], local)
    return poses


def top_outline(geom: FishGeometry, name: str) -> np.ndarray:
    """Closed outline (k, 2) of a link seen from above, in the link frame (m)."""
    if name == FRAME_FIN:
        lk = geom.link(name)
        x = np.array([0.0, -lk.length, -lk.length, 0.0])
        y = 0.5 * lk.width * np.array([1.0, 1.0, -1.0, -1.0])
        return np.stack([x, y], axis=1)
    x, hw, _ = geom.profiles[name]
    return np.concatenate([np.stack([x, hw], axis=1), np.stack([x[::-1], -hw[::-1]], axis=1)])


def fin_planform(geom: FishGeometry, points: int = 17) -> np.ndarray:
    """Closed crescent (k, 2) of the caudal fin in its x-z plane (x, z), in m.

    Leading edge a half ellipse from the hinge to the tips at x = -chord, z = +-span/2; the
    trailing edge curves forward to x = -0.4 chord at the centre line (a lunate fin).
    ``points`` (odd, so that the leading edge reaches the hinge) per edge.
    """
    lk = geom.link(FRAME_FIN)
    c, half = lk.length, 0.5 * lk.height
    t = np.linspace(-0.5 * math.pi, 0.5 * math.pi, points)
    lead = np.stack([-c * (1.0 - np.cos(t)), half * np.sin(t)], axis=1)
    trail = np.stack([-c + 0.6 * c * np.cos(t[::-1]), half * np.sin(t[::-1])], axis=1)
    return np.concatenate([lead, trail[1:-1]])


def segment_mesh(geom: FishGeometry, name: str, around: int = 16) -> np.ndarray:
    """Triangles (k, 3, 3) of a link's surface in the link frame (m), outward normals by
    the right-hand rule."""
    if name == FRAME_FIN:
        return _extrude(fin_planform(geom), 0.5 * geom.link(name).width)
    x, hw, hh = geom.profiles[name]
    t = np.linspace(0.0, 2.0 * math.pi, around, endpoint=False)
    ring = np.stack([np.repeat(x[:, None], around, axis=1), hw[:, None] * np.cos(t),
                     hh[:, None] * np.sin(t)], axis=2)          # (stations, around, 3)
    tris = []
    for k in range(len(x) - 1):
        for j in range(around):
            a, b = ring[k, j], ring[k, (j + 1) % around]
            c, d = ring[k + 1, j], ring[k + 1, (j + 1) % around]
            tris += [(a, c, b), (b, c, d)]
    for k, sign in ((0, 1.0), (len(x) - 1, -1.0)):
        if hw[k] > 0.0:     # a cap unless the section closes to a point (the nose)
            centre = np.array([x[k], 0.0, 0.0])
            for j in range(around):
                a, b = ring[k, j], ring[k, (j + 1) % around]
                tris.append((centre, a, b) if sign > 0 else (centre, b, a))
    return np.array(tris, dtype=float)


def _extrude(poly_xz: np.ndarray, half_y: float) -> np.ndarray:
    """A thin plate: the x-z polygon at y = +-half_y, side walls between (fan caps from the
    polygon's centroid, fine for the star-shaped crescent)."""
    m = len(poly_xz)
    top = np.stack([poly_xz[:, 0], np.full(m, half_y), poly_xz[:, 1]], axis=1)
    bot = top * np.array([1.0, -1.0, 1.0])
    ct, cb = top.mean(axis=0), bot.mean(axis=0)
    tris = []
    for j in range(m):
        k = (j + 1) % m
        tris += [(ct, top[k], top[j]), (cb, bot[j], bot[k]),
                 (top[j], top[k], bot[j]), (bot[j], top[k], bot[k])]
    return np.array(tris, dtype=float)


def stl_bytes(tris: np.ndarray, name: str = 'tuna') -> bytes:
    """Binary STL of triangles (k, 3, 3) in m."""
    v = np.asarray(tris, dtype=np.float32)
    nrm = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    lens = np.linalg.norm(nrm, axis=1, keepdims=True)
    nrm = np.where(lens > 0, nrm / np.maximum(lens, 1e-30), 0.0).astype(np.float32)
    rec = np.zeros(len(v), dtype=[('n', '<f4', 3), ('v', '<f4', (3, 3)), ('a', '<u2')])
    rec['n'] = nrm
    rec['v'] = v
    header = (f'binary STL {name}'.encode('ascii') + b' ' * 80)[:80]
    return header + np.uint32(len(v)).tobytes() + rec.tobytes()
