"""What the state publisher computes, without ROS: transforms from joint states, the head's
trail and the text shown beside the fish.

Transforms are (parent, child, x, y, yaw): planar poses of the child frame in the parent
frame (m, rad), from :func:`tuna_description.geometry.joint_transforms`.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Deque, Dict, List, Optional, Sequence, Tuple

from .geometry import FishGeometry, FRAME_FIN, joint_transforms

Transform = Tuple[str, str, float, float, float]


def yaw_quaternion(yaw: float) -> Tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` (rad) about z."""
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad) of a quaternion, atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def moving_transforms(geom: FishGeometry, names: Sequence[str],
                      positions: Sequence[float]) -> List[Transform]:
    """The transforms of the actuated joints named in a JointState (link<i-1> -> link<i>).

    Raises ValueError if a joint of the fish is missing or its angle is not finite.
    """
    by_name = dict(zip(names, positions))
    angles = []
    for j in geom.joint_names:
        if j not in by_name:
            raise ValueError(f'joint state has no {j} (names: {list(names)})')
        a = float(by_name[j])
        if not math.isfinite(a):
            raise ValueError(f'{j} angle is not finite: {a}')
        angles.append(a)
    local = joint_transforms(geom, angles)
    return [(parent, child, x, y, yaw) for child, (parent, (x, y, yaw)) in local.items()
            if child.startswith('link')]


def fin_transform(geom: FishGeometry, angle: float) -> Transform:
    """link<n> -> caudal_fin at the passive fin angle (rad)."""
    parent, (x, y, yaw) = joint_transforms(geom, [0.0] * geom.n_joints, angle)[FRAME_FIN]
    return (parent, FRAME_FIN, x, y, yaw)


def static_transforms(geom: FishGeometry) -> List[Transform]:
    """The fixed joints: base_link -> imu_link, and link<n> -> caudal_fin for a rigid fin."""
    local = joint_transforms(geom, [0.0] * geom.n_joints)
    return [(parent, child, x, y, yaw) for child, (parent, (x, y, yaw)) in local.items()
            if geom.link(child).joint_type == 'fixed']


@dataclass
class TrailPoint:
    t: float
    x: float
    y: float


class Trail:
    """The head's recent path: points at least ``spacing`` s apart over the last ``window`` s.

    Time is the stamp of the samples (ROS time), so a replay or a lockstep run draws the same
    trail.
    """

    def __init__(self, window: float, spacing: float) -> None:
        if not (window > 0.0 and spacing > 0.0 and spacing <= window):
            raise ValueError('trail needs 0 < spacing <= window')
        self.window = window
        self.spacing = spacing
        self.points: Deque[TrailPoint] = deque()

    def add(self, t: float, x: float, y: float) -> bool:
        """Add a sample; True if it became a point. A stamp going back clears the trail (a
        replay that loops, a restarted simulator)."""
        if self.points and t < self.points[-1].t:
            self.points.clear()
        if self.points and t - self.points[-1].t < self.spacing:
            return False
        self.points.append(TrailPoint(t, x, y))
        while self.points and self.points[0].t < t - self.window:
            self.points.popleft()
        return True


class StampGroups:
    """Samples of several kinds gathered by stamp, released in stamp order once complete.

    ``add(kind, stamp, item)`` returns the groups it completes: (stamp, {kind: item}) for
    every stamp up to the newest complete one. Each stamp is released once, so what is
    computed from a group does not depend on the order the kinds arrived in (lockstep runs
    record the same bytes). A group still incomplete when a later one completes, or once
    ``max_pending`` stamps wait, is released as it is: a kind that stops coming delays
    nothing for long and loses nothing. A sample at or before the last release is returned
    alone at once; one before it also starts over (a replay that loops, a restarted
    simulator), releasing what waits.
    """

    def __init__(self, kinds: Sequence[str], max_pending: int = 50) -> None:
        if not kinds or max_pending < 1:
            raise ValueError('StampGroups needs at least one kind and max_pending >= 1')
        self.kinds = frozenset(kinds)
        self.max_pending = max_pending
        self._pending: Dict[int, Dict[str, Any]] = {}
        self._released: Optional[int] = None

    def add(self, kind: str, stamp: int, item: Any) -> List[Tuple[int, Dict[str, Any]]]:
        if kind not in self.kinds:
            raise ValueError(f'unknown kind {kind!r} (kinds: {sorted(self.kinds)})')
        if self._released is not None and stamp <= self._released:
            out = [(stamp, {kind: item})]
            if stamp < self._released:
                out += [(t, self._pending.pop(t)) for t in sorted(self._pending)]
                self._released = None
            return out
        group = self._pending.setdefault(stamp, {})
        group[kind] = item
        upto = stamp if len(group) == len(self.kinds) else None
        if upto is None and len(self._pending) > self.max_pending:
            upto = min(self._pending)
        if upto is None:
            return []
        out = [(t, self._pending.pop(t)) for t in sorted(self._pending) if t <= upto]
        self._released = upto
        return out


def gait_text(speed: Optional[float], gait: Optional[Dict[str, object]]) -> str:
    """The caption beside the fish: forward speed (None: no odometry) and the commanded
    gait."""
    line = 'no odometry' if speed is None else f'{speed:+.3f} m/s'
    if gait:
        amps = '/'.join(f'{a:.2f}' for a in gait['amplitudes'])
        line += (f"\n{gait['frequency']:.2f} Hz  lag {gait['phase_lag'] / math.pi:.2f} pi"
                 f"\nA {amps} rad  {gait['drive_mode']}")
    return line


class GaitHistory:
    """The commanded gaits by the time from which each applies (the cpg's active_gait stamps),
    so the caption at time t shows the gait that drove the fish up to t: the last one stamped
    before t, or the first if none is. It does not depend on when a change arrives, as long
    as it arrives before the next caption is due (lockstep: the cpg publishes it steps ahead).
    """

    def __init__(self, keep: int = 16) -> None:
        self._items: List[Tuple[float, Dict[str, Any]]] = []
        self._keep = keep

    def add(self, t: float, gait: Dict[str, Any]) -> None:
        self._items.append((t, gait))
        self._items.sort(key=lambda item: item[0])
        del self._items[:-self._keep]

    def __bool__(self) -> bool:
        return bool(self._items)

    def at(self, t: float) -> Optional[Dict[str, Any]]:
        if not self._items:
            return None
        best = self._items[0][1]
        for when, gait in self._items:
            if when < t:
                best = gait
        return best
