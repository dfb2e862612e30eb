"""The swimming fish seen from above, as an animated GIF (ROS-free: numpy and Pillow).

The body is the one of ``tuna_description.geometry``: each link's top outline, posed by the
recorded joint angles and the head pose. Frames are sampled at ``fps`` over the last
``seconds`` of the recording (joint angles and pose linearly interpolated), so the cost does
not grow with the run's length beyond one interpolation over the window. Without a head pose
(board runs have no odom) the head stays at the origin, heading +x; without a fin angle (the
passive fin's is not in joint_states) the fin is drawn straight on the last link.

View: the world frame (odom) fixed on the window's extent, or, when the fish covers more than
``FOLLOW_BODY_LENGTHS`` body lengths in the window, a view that follows the head's mean
position (world grid lines show the motion). A scale bar and the time are drawn in each frame.
"""

from dataclasses import dataclass
import math
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from PIL import Image, ImageDraw, ImageFont
from tuna_description.geometry import (FishGeometry, FRAME_BASE, FRAME_FIN, top_outline,
                                       world_poses)

FOLLOW_BODY_LENGTHS = 4.0   # a window wider than this follows the fish
FOLLOW_VIEW_LENGTHS = 3.0   # view width when following
SUPERSAMPLE = 2             # drawn at twice the size, then reduced: smooth edges
NICE_LENGTHS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0)

BACKGROUND = (236, 244, 250)
GRID = (210, 224, 236)
TRAIL = (225, 110, 30)
BODY = (72, 112, 160)
HEAD = (52, 86, 132)
FIN = (40, 64, 104)
EDGE = (20, 36, 64)
TEXT = (30, 30, 30)


@dataclass
class SwimTrack:
    """What the animation needs from a recording (s, rad, m)."""

    joint_t: np.ndarray                   # (N,)
    joint_pos: np.ndarray                 # (N, n_joints), joint1..n
    odom_t: Optional[np.ndarray] = None   # (M,) or None: head fixed at the origin
    odom_xy: Optional[np.ndarray] = None  # (M, 2)
    odom_yaw: Optional[np.ndarray] = None  # (M,), unwrapped
    fin_t: Optional[np.ndarray] = None    # passive fin angle, if recorded
    fin_angle: Optional[np.ndarray] = None


def frame_times(t_first: float, t_last: float, seconds: float, fps: float) -> np.ndarray:
    """Frame instants over the last ``seconds`` (fewer if the recording is shorter)."""
    start = max(t_first, t_last - seconds)
    n = int(math.floor((t_last - start) * fps + 1e-9)) + 1
    return start + np.arange(n) / fps


def _window(t: np.ndarray, t0: float, t1: float) -> slice:
    """Indices covering [t0, t1] plus one sample each side, for interpolation."""
    a = max(0, int(np.searchsorted(t, t0)) - 1)
    b = min(len(t), int(np.searchsorted(t, t1, side='right')) + 1)
    return slice(a, b)


Samples = Tuple[np.ndarray, np.ndarray, np.ndarray]


def sample_track(track: SwimTrack, times: np.ndarray) -> Samples:
    """Head poses (k, 3), joint angles (k, n) and fin angles (k,) at the frame times."""
    sl = _window(track.joint_t, times[0], times[-1])
    jt, jp = track.joint_t[sl], track.joint_pos[sl]
    angles = np.stack([np.interp(times, jt, jp[:, i]) for i in range(jp.shape[1])], axis=1)
    head = np.zeros((len(times), 3))
    if track.odom_t is not None and len(track.odom_t):
        so = _window(track.odom_t, times[0], times[-1])
        ot = track.odom_t[so]
        head[:, 0] = np.interp(times, ot, track.odom_xy[so, 0])
        head[:, 1] = np.interp(times, ot, track.odom_xy[so, 1])
        head[:, 2] = np.interp(times, ot, track.odom_yaw[so])
    fin = np.zeros(len(times))
    if track.fin_t is not None and len(track.fin_t):
        sf = _window(track.fin_t, times[0], times[-1])
        fin = np.interp(times, track.fin_t[sf], track.fin_angle[sf])
    return head, angles, fin


def _outline_links(geom: FishGeometry) -> List[str]:
    """The drawn links, head to fin (the imu frame has no body)."""
    return [FRAME_BASE] + [f'link{i}' for i in range(1, geom.n_joints + 1)] + [FRAME_FIN]


def fish_polygons(geom: FishGeometry, head: Sequence[float], angles: Sequence[float],
                  fin_angle: float = 0.0) -> Dict[str, np.ndarray]:
    """Each link's top outline (k, 2) in the world frame (m)."""
    poses = world_poses(geom, tuple(head), angles, fin_angle)
    out = {}
    for name in _outline_links(geom):
        x, y, yaw = poses[name]
        c, s = math.cos(yaw), math.sin(yaw)
        pts = top_outline(geom, name)
        out[name] = np.stack([x + c * pts[:, 0] - s * pts[:, 1],
                              y + s * pts[:, 0] + c * pts[:, 1]], axis=1)
    return out


def nice_length(target: float) -> float:
    """The largest of 1, 2, 5 x 10^k m not above ``target`` (the scale bar)."""
    fit = [v for v in NICE_LENGTHS if v <= target]
    return fit[-1] if fit else NICE_LENGTHS[0]


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Moving mean over n samples, edges held: a camera that does not wiggle with the head."""
    if n <= 1 or len(x) < 2:
        return x
    pad = np.concatenate([np.full(n // 2, x[0]), x, np.full(n - 1 - n // 2, x[-1])])
    return np.convolve(pad, np.ones(n) / n, mode='valid')


@dataclass
class GifInfo:
    frames: int
    seconds: float
    follow: bool
    scale_bar_m: float
    bytes: int


def render_swim_gif(path: str, geom: FishGeometry, track: SwimTrack, seconds: float = 4.0,
                    fps: float = 25.0, size: Tuple[int, int] = (640, 360),
                    swing_hz: float = 3.0, note: str = '') -> Optional[GifInfo]:
    """Write the animation to ``path``; None if the recording has fewer than two frames."""
    if track.joint_t.size < 2:
        return None
    times = frame_times(float(track.joint_t[0]), float(track.joint_t[-1]), seconds, fps)
    if len(times) < 2:
        return None
    head, angles, fin = sample_track(track, times)
    polys = [fish_polygons(geom, head[k], angles[k], fin[k]) for k in range(len(times))]
    has_odom = track.odom_t is not None and len(track.odom_t) > 0
    # The head's trail, or with the head fixed the fin tip's (the swing's envelope).
    if has_odom:
        trail = head[:, :2]
    else:
        trail = np.array([p[FRAME_FIN][1] for p in polys])  # a trailing corner of the fin
    allpts = np.concatenate([np.concatenate(list(p.values())) for p in polys])
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    body = geom.body_length
    w, h = size
    margin = 0.15 * body
    span = np.maximum(hi - lo, 1e-6) + 2.0 * margin
    ppm = min(w / span[0], h / span[1])
    follow = ppm < w / (FOLLOW_BODY_LENGTHS * body)
    if follow:
        ppm = w / (FOLLOW_VIEW_LENGTHS * body)
        n_avg = max(1, int(round(fps / max(swing_hz, 0.1))))   # one swing period
        centre = np.stack([_smooth(head[:, 0], n_avg), _smooth(head[:, 1], n_avg)], axis=1)
    else:
        centre = np.tile(0.5 * (lo + hi), (len(times), 1))
    bar = nice_length(0.25 * w / ppm)
    ss = SUPERSAMPLE
    sw, sh, sp = w * ss, h * ss, ppm * ss   # the supersampled image: size, pixels per m
    font = ImageFont.load_default(size=13 * ss)
    frames = []
    for k, t in enumerate(times):
        cx, cy = centre[k]

        def px(pts, cx=cx, cy=cy):
            return [(sw / 2 + (x - cx) * sp, sh / 2 - (y - cy) * sp) for x, y in pts]

        img = Image.new('RGB', (sw, sh), BACKGROUND)
        dr = ImageDraw.Draw(img)
        # World grid at the scale bar's spacing.
        x0, x1 = cx - sw / (2 * sp), cx + sw / (2 * sp)
        y0, y1 = cy - sh / (2 * sp), cy + sh / (2 * sp)
        for gx in np.arange(math.ceil(x0 / bar) * bar, x1, bar):
            dr.line(px([(gx, y0), (gx, y1)]), fill=GRID, width=ss)
        for gy in np.arange(math.ceil(y0 / bar) * bar, y1, bar):
            dr.line(px([(x0, gy), (x1, gy)]), fill=GRID, width=ss)
        for name, poly in polys[k].items():
            fill = HEAD if name == FRAME_BASE else FIN if name == FRAME_FIN else BODY
            dr.polygon(px(poly), fill=fill, outline=EDGE, width=ss)
        # The trail over the body: the body covers the head's last body length of path.
        if k > 0:
            dr.line(px(trail[:k + 1]), fill=TRAIL, width=2 * ss, joint='curve')
        (hx, hy), = px([trail[k]])
        dr.ellipse([hx - 3 * ss, hy - 3 * ss, hx + 3 * ss, hy + 3 * ss], fill=TRAIL)
        # Scale bar, bottom left.
        bx, by = 14 * ss, sh - 16 * ss
        dr.line([(bx, by), (bx + bar * sp, by)], fill=TEXT, width=3 * ss)
        for xe in (bx, bx + bar * sp):
            dr.line([(xe, by - 5 * ss), (xe, by + 5 * ss)], fill=TEXT, width=2 * ss)
        label = f'{bar * 100:g} cm' if bar < 1.0 else f'{bar:g} m'
        dr.text((bx, by - 22 * ss), label, fill=TEXT, font=font)
        head_txt = 'view follows the fish' if follow else 'world frame (odom)'
        if not has_odom:
            head_txt = 'head fixed at the origin (no odom)'
        dr.text((10 * ss, 8 * ss), f't = {t:.2f} s    {head_txt}', fill=TEXT, font=font)
        if note:
            dr.text((10 * ss, 26 * ss), note, fill=TEXT, font=font)
        frames.append(img.reduce(ss))
    # One palette for all frames: stable colours, and no dithering noise to compress.
    pal = frames[-1].quantize(colors=48, method=Image.Quantize.MEDIANCUT)
    quant = [f.quantize(palette=pal, dither=Image.Dither.NONE) for f in frames]
    quant[0].save(path, format='GIF', save_all=True, append_images=quant[1:],
                  duration=int(round(1000.0 / fps)), loop=0)
    return GifInfo(len(frames), float(times[-1] - times[0]), bool(follow), bar,
                   os.path.getsize(path))
