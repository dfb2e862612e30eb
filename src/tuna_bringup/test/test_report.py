"""The run report on synthetic recordings (no graph): report.md, report.html, the swim GIF."""

import base64
import io
import math
import os
import re
import time
from typing import Optional

from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
import numpy as np
import pytest
from PIL import Image
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from tuna_bringup import animation, config, report
from tuna_bringup.bagfile import QosDescription, RecordingWriter
from tuna_bringup.msgdefs import full_definition
from tuna_msgs.msg import CoilCommand, JointReference, SwingEstimate
import yaml

NS = '/tuna'
F = 3.0             # Hz, the default gait
LAG = 0.3 * math.pi
AMPS = (0.26, 0.26, 0.12)


def _stamp(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def write_synthetic_run(folder: str, duration: float, rate: float = 100.0,
                        odom: bool = True, fin_joint: str = 'rigid',
                        name: Optional[str] = None) -> str:
    """A run folder as `tuna run` leaves it: config.yaml and an MCAP of the graph's topics.

    The fish swims +x at 0.2 m/s with a yawing head; the joints swing the default gait with a
    small third harmonic, so the spectrum has something to show beside the fundamental.
    """
    name = name or os.path.basename(folder)
    os.makedirs(folder, exist_ok=True)
    cfg = config.load_config(None, {'duration': duration, 'name': name,
                                    'backend': 'sim' if odom else 'hbridge',
                                    'sim': {'fin_joint': fin_joint}})
    with open(os.path.join(folder, 'config.yaml'), 'w', encoding='utf-8') as f:
        yaml.safe_dump(cfg, f)
    w = RecordingWriter(os.path.join(folder, f'{name}.mcap'))
    types = {'/clock': 'rosgraph_msgs/msg/Clock', f'{NS}/joint_states':
             'sensor_msgs/msg/JointState', f'{NS}/imu': 'sensor_msgs/msg/Imu'}
    if odom:
        types[f'{NS}/odom'] = 'nav_msgs/msg/Odometry'
    for i in (1, 2, 3):
        types[f'{NS}/joint{i}/reference'] = 'tuna_msgs/msg/JointReference'
        types[f'{NS}/joint{i}/coil_command'] = 'tuna_msgs/msg/CoilCommand'
        types[f'{NS}/joint{i}/swing_estimate'] = 'tuna_msgs/msg/SwingEstimate'
    for topic, type_name in types.items():
        w.add_topic(topic, type_name, full_definition(type_name), [QosDescription()])
    w0 = 2.0 * math.pi * F
    for k in range(int(round(duration * rate)) + 1):
        t = k / rate
        st = _stamp(t)
        ns = int(round(t * 1e9))
        ref = [AMPS[i] * math.sin(w0 * t - i * LAG) for i in range(3)]
        ang = [r + 0.1 * AMPS[i] * math.sin(3.0 * (w0 * t - i * LAG))
               for i, r in enumerate(ref)]
        w.write('/clock', serialize_message(Clock(clock=st)), ns, ns)
        js = JointState(name=['joint1', 'joint2', 'joint3'], position=ang)
        js.header.stamp = st
        w.write(f'{NS}/joint_states', serialize_message(js), ns, ns)
        imu = Imu()
        imu.header.stamp = st
        w.write(f'{NS}/imu', serialize_message(imu), ns, ns)
        if odom:
            od = Odometry()
            od.header.stamp = st
            yaw = 0.1 * math.sin(w0 * t + 1.0)
            od.pose.pose.position.x = 0.2 * t
            od.pose.pose.position.y = 0.01 * math.sin(w0 * t)
            od.pose.pose.orientation.z = math.sin(0.5 * yaw)
            od.pose.pose.orientation.w = math.cos(0.5 * yaw)
            od.twist.twist.linear.x = 0.2 + 0.05 * math.sin(2.0 * w0 * t)
            w.write(f'{NS}/odom', serialize_message(od), ns, ns)
        for i in range(3):
            r = JointReference(angle=ref[i])
            r.header.stamp = st
            w.write(f'{NS}/joint{i + 1}/reference', serialize_message(r), ns, ns)
            c = CoilCommand(joint_index=i + 1, voltage=13.5 * math.sin(w0 * t - i * LAG + 0.5))
            c.header.stamp = st
            w.write(f'{NS}/joint{i + 1}/coil_command', serialize_message(c), ns, ns)
            if k and k % int(round(rate / F)) == 0:
                e = SwingEstimate(joint_index=i + 1, frequency=F, amplitude=AMPS[i],
                                  valid=True, converged=True)
                e.header.stamp = st
                w.write(f'{NS}/joint{i + 1}/swing_estimate', serialize_message(e), ns, ns)
    w.finish()
    return folder


def _images(html_text: str) -> dict:
    """id -> decoded image of every <img> in the page (all must be data URIs)."""
    out = {}
    for tag in re.findall(r'<img [^>]*>', html_text):
        key = re.search(r'id="fig-([a-z]+)"', tag).group(1)
        src = re.search(r'src="([^"]+)"', tag).group(1)
        assert src.startswith('data:image/'), key
        out[key] = Image.open(io.BytesIO(base64.b64decode(src.split(',', 1)[1])))
    return out


def _nose(frame: Image.Image) -> tuple:
    """Column and row of the rightmost dark pixel of a GIF frame: the nose of a fish heading
    +x (the labels and the scale bar lie on the left)."""
    rgb = np.asarray(frame.convert('RGB')).astype(int)
    ys, xs = np.nonzero(rgb.sum(axis=2) < 400)
    k = int(np.argmax(xs))
    return int(xs[k]), int(ys[k])


def test_report_writes_md_and_html_with_every_figure(tmp_path):
    run = write_synthetic_run(str(tmp_path / 'swim'), 6.0)
    md_path = report.make_report(run)
    md = open(md_path, encoding='utf-8').read()
    # report.md as before: the summary block and the four original plots, plus the new ones.
    assert '=== tuna run summary' in md
    for title in ('Joint angles', 'Speed', 'Coil voltages', 'Swing estimates', 'swim.gif',
                  'path.png', 'spectrum.png'):
        assert title in md
    for name in re.findall(r'\]\(([^)]+)\)', md):
        assert os.path.isfile(os.path.join(run, name)), name
    page = open(os.path.join(run, 'report.html'), encoding='utf-8').read()
    imgs = _images(page)
    assert set(imgs) == set(report.TITLES)
    for key, im in imgs.items():
        assert im.size[0] > 100 and im.size[1] > 100, key
    assert '=== tuna run summary' in page and '<table>' in page
    gif = imgs['swim']
    assert gif.format == 'GIF' and gif.n_frames == 101   # the last 4 s at 25 fps
    assert gif.info['duration'] == 40
    # The fish swims +x in a fixed world view: the head moves right across the frames.
    gif.seek(0)
    first = _nose(gif)
    gif.seek(100)
    last = _nose(gif)
    assert last[0] - first[0] > 100


def test_board_run_without_odom_keeps_the_head_at_the_origin(tmp_path):
    run = write_synthetic_run(str(tmp_path / 'board'), 5.0, odom=False)
    report.make_report(run)
    page = open(os.path.join(run, 'report.html'), encoding='utf-8').read()
    imgs = _images(page)
    assert 'path' not in imgs and 'speed' not in imgs
    assert {'swim', 'joints', 'spectrum', 'coils', 'estimates'} <= set(imgs)
    gif = imgs['swim']
    noses = set()
    for k in (0, 37, 100):
        gif.seek(k)
        noses.add(_nose(gif))
    assert len(noses) == 1    # the head does not move; the tail does


def test_passive_fin_without_its_angle_is_drawn_on_the_last_link(tmp_path):
    run = write_synthetic_run(str(tmp_path / 'fin'), 3.0, fin_joint='passive')
    report.make_report(run)
    assert Image.open(os.path.join(run, 'swim.gif')).n_frames == 76   # 3 s: 0..3 s
    geom = report._geometry({'sim': {'fin_joint': 'passive'}}, 3)
    polys = animation.fish_polygons(geom, (0.0, 0.0, 0.0), [0.1, 0.2, 0.3])
    fin, link3 = polys['caudal_fin'], polys['link3']
    # The fin's hinge edge lies on the end of link 3, along link 3's direction.
    hinge = 0.5 * (fin[0] + fin[-1])
    end = 0.5 * (link3[len(link3) // 2 - 1] + link3[len(link3) // 2])
    assert np.allclose(hinge, end, atol=1e-9)
    d = fin[1] - fin[0]
    assert math.isclose(math.atan2(-d[1], -d[0]), 0.6, abs_tol=1e-9)


def test_straight_fish_spans_the_body_length():
    geom = report._geometry({'sim': {}}, 3)
    pts = np.concatenate(list(animation.fish_polygons(geom, (1.0, 2.0, 0.0),
                                                      [0.0] * 3).values()))
    nose = 1.0 + 0.5 * geom.link('base_link').length
    assert math.isclose(pts[:, 0].max(), nose, abs_tol=1e-9)
    assert math.isclose(pts[:, 0].min(), nose - geom.body_length, abs_tol=1e-9)
    turned = np.concatenate(list(animation.fish_polygons(geom, (0.0, 0.0, math.pi / 2),
                                                         [0.0] * 3).values()))
    assert math.isclose(turned[:, 1].max(), 0.5 * geom.link('base_link').length, abs_tol=1e-9)


def test_a_fast_fish_is_followed(tmp_path):
    geom = report._geometry({'sim': {}}, 3)
    t = np.arange(0.0, 6.0, 0.01)
    ang = 0.2 * np.sin(2 * np.pi * 3.0 * t)[:, None] * np.ones(3)
    xy = np.stack([1.0 * t, 0.0 * t], axis=1)   # 1 m/s: 9 body lengths in 4 s
    track = animation.SwimTrack(t, ang, t, xy, 0.0 * t)
    info = animation.render_swim_gif(str(tmp_path / 'fast.gif'), geom, track)
    assert info.follow and info.frames == 101
    slow = animation.SwimTrack(t, ang, t, 0.05 * xy, 0.0 * t)
    assert not animation.render_swim_gif(str(tmp_path / 'slow.gif'), geom, slow).follow


def test_amplitude_spectrum_reads_amplitude_and_frequency():
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 60.0, 0.01) + rng.normal(0.0, 1e-4, 6000)   # jittered stamps
    x = 0.1 + 0.26 * np.sin(2 * np.pi * 3.0 * t) + 0.02 * np.sin(2 * np.pi * 9.0 * t + 1.0)
    f, a = report.amplitude_spectrum(t, x)
    k = int(np.argmax(a))
    assert abs(f[k] - 3.0) < 0.03 and abs(a[k] - 0.26) < 0.005
    near9 = (f > 8.5) & (f < 9.5)
    assert abs(a[near9].max() - 0.02) < 0.002
    assert a[0] < 0.01     # the offset is removed


def test_minmax_decimation_keeps_the_envelope():
    t = np.arange(0.0, 600.0, 0.01)
    y = np.sin(2 * np.pi * 3.0 * t) * (1.0 + (t > 300.0))
    td, yd = report.minmax_decimate(t, y)
    assert len(td) <= report.MAX_POINTS and np.all(np.diff(td) >= 0)
    assert yd.max() == y.max() and yd.min() == y.min()
    assert np.abs(yd[td < 300.0]).max() > 0.999   # no alias: each bin still reaches +-1
    short = report.minmax_decimate(t[:100], y[:100])
    assert np.array_equal(short[0], t[:100])


def test_long_run_animation_and_plots_stay_bounded(tmp_path):
    run = write_synthetic_run(str(tmp_path / 'long'), 60.0)
    t0 = time.monotonic()
    report.make_report(run)
    elapsed = time.monotonic() - t0
    assert Image.open(os.path.join(run, 'swim.gif')).n_frames == 101
    # Generous: a shared machine; the figure of interest is in the module docstring.
    assert elapsed < 60.0, elapsed


def test_summary_speed_in_body_lengths_uses_the_models_length(tmp_path):
    from tuna_bringup.summary import format_summary, summarize
    from tuna_sim.params import BodyParams
    run = write_synthetic_run(str(tmp_path / 'bl'), 4.0)
    cfg = yaml.safe_load(open(os.path.join(run, 'config.yaml')))
    s = summarize(os.path.join(run, 'bl.mcap'), cfg)
    length = BodyParams().length
    assert s['body_length_m'] == length and abs(length - 0.442) < 1e-12  # Table I
    text = format_summary(s)
    assert f'({s["mean_speed_mps"] / length:.3f} body lengths/s)' in text


def _two_gaits():
    """10 s of three joints: 3 Hz / 0.26 rad up to 5 s, then 2 Hz / 0.2 rad (set at run
    time), with the change recorded on active_gait."""
    from tuna_bringup.bagfile import RecordingInfo
    from tuna_bringup.summary import RunData
    d = RunData(RecordingInfo('x.mcap', 0, True))
    t = np.arange(0.0, 10.0 + 1e-9, 0.01)
    first = t < 5.0
    f = np.where(first, 3.0, 2.0)
    amp = np.where(first, 0.26, 0.2)
    phase = np.where(first, 2 * np.pi * 3.0 * t, 2 * np.pi * (3.0 * 5.0 + 2.0 * (t - 5.0)))
    d.joint_names = ['joint1', 'joint2', 'joint3']
    d.joint_t = t
    d.joint_pos = np.column_stack([amp * np.sin(phase - k * 0.3 * np.pi) for k in range(3)])
    d.odom_t, d.odom_xy = t, np.column_stack([0.1 * f * t, 0 * t])
    d.odom_yaw = 0 * t
    gait = {'phase_lag': 0.3 * np.pi, 'offsets': [0.0] * 3, 'drive_mode': 0,
            'heading_mode': 'off', 'heading_target': 0.0, 'schedule_entry': 0}
    d.active = [dict(gait, t=0.0, frequency=3.0, amplitudes=[0.26] * 3, source='parameters'),
                dict(gait, t=5.0, frequency=2.0, amplitudes=[0.2] * 3, source='set')]
    return d


def test_segments_give_commanded_against_achieved_in_summary_and_report():
    from tuna_bringup.report import _segment_table
    from tuna_bringup.summary import format_summary, segment_summaries
    segs = segment_summaries(_two_gaits())
    assert [(g['start_s'], g['end_s'], g['source']) for g in segs] == [
        (0.0, 5.0, 'parameters'), (5.0, 10.0, 'set')]
    assert segs[0]['frequency_hz'] == pytest.approx(3.0, abs=1e-3)
    assert segs[1]['frequency_hz'] == pytest.approx(2.0, abs=1e-3)
    for g, a in zip(segs, (0.26, 0.2)):
        assert all(j['amplitude'] == pytest.approx(a, abs=1e-6) and j['amplitude_cmd'] == a
                   for j in g['joints'])
        assert g['joints'][2]['phase_lag_pi'] == pytest.approx(0.3, abs=1e-6)
        assert g['heading_cmd_rad'] is None
    s = {'recording': 'x.mcap', 'closed': True, 'duration_s': 10.0, 'time_source': 'simulated',
         'counts': {}, 'rates_hz': {}, 'joints': segs[-1]['joints'], 'segments': segs}
    text = format_summary(s)
    assert '  2  5.00 - 10.00 s  (set at run time)' in text
    assert 'frequency 2.000 / 2.000 Hz' in text
    table = _segment_table(s)
    assert table.count('<tr>') == 3 and '0.2000 / 0.2000' in table
    assert _segment_table(dict(s, segments=segs[:1])) == ''
