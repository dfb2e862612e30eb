"""The one-screen summary of a run, computed from its recording (not from live data)."""

import math
import os
from typing import Any, Dict, List, Optional

import numpy as np
from rclpy.serialization import deserialize_message

from .analysis import fit_swing, mean_speed, phase_lag, second_half
from .bagfile import RecordingReader
from .msgdefs import message_class


def _decode(msgs, type_name: str) -> List[Any]:
    cls = message_class(type_name)
    return [deserialize_message(m.data, cls) for m in msgs]


def summarize(path: str, cfg: Dict[str, Any], namespace: Optional[str] = None
              ) -> Dict[str, Any]:
    """Figures of a run: duration, message counts, mean speed, swing achieved vs commanded."""
    ns = (namespace or cfg.get('namespace', '/tuna')).rstrip('/')
    reader = RecordingReader(path)
    by_topic: Dict[str, list] = {}
    for m in reader.messages():
        by_topic.setdefault(m.topic, []).append(m)
    info = reader.info
    out: Dict[str, Any] = {
        'recording': info.path,
        'closed': info.closed,
        'counts': {t: s.count for t, s in sorted(info.topics.items())},
        'rates_hz': {},
    }
    for t, s in info.topics.items():
        span = (s.last_ns - s.first_ns) / 1e9 if s.count > 1 else 0.0
        out['rates_hz'][t] = (s.count - 1) / span if span > 0 else 0.0
    clocks = by_topic.get('/clock', [])
    last = _decode(clocks[-1:], 'rosgraph_msgs/msg/Clock')
    out['sim_duration_s'] = (last[0].clock.sec + last[0].clock.nanosec * 1e-9) if last else 0.0
    odom = _decode(by_topic.get(f'{ns}/odom', []), 'nav_msgs/msg/Odometry')
    if odom:
        t = np.array([o.header.stamp.sec + o.header.stamp.nanosec * 1e-9 for o in odom])
        x = np.array([o.pose.pose.position.x for o in odom])
        y = np.array([o.pose.pose.position.y for o in odom])
        h = second_half(t)
        out['mean_speed_mps'] = mean_speed(t[h], x[h], y[h])
        out['distance_m'] = float(math.hypot(x[-1] - x[0], y[-1] - y[0]))
    else:
        out['mean_speed_mps'] = float('nan')
    gait = cfg['gait']
    f = float(gait['frequency'])
    lag_cmd = float(gait['phase_lag_pi']) * math.pi
    js = _decode(by_topic.get(f'{ns}/joint_states', []), 'sensor_msgs/msg/JointState')
    joints = []
    if js and f > 0:
        t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in js])
        h = second_half(t)
        fits = []
        for i, name in enumerate(js[0].name):
            theta = np.array([m.position[i] for m in js])
            fits.append(fit_swing(t[h], theta[h], f))
        for i, fit in enumerate(fits):
            row = {'joint': i + 1,
                   'amplitude_cmd': float(gait['amplitudes'][i]),
                   'offset_cmd': float(gait['offsets'][i]),
                   'amplitude': fit.amplitude if fit else float('nan'),
                   'offset': fit.offset if fit else float('nan')}
            if i > 0 and fits[i - 1] and fit:
                row['phase_lag_cmd_pi'] = lag_cmd / math.pi
                row['phase_lag_pi'] = phase_lag(fits[i - 1].phase, fit.phase) / math.pi
            joints.append(row)
    out['joints'] = joints
    return out


def format_summary(s: Dict[str, Any], run_dir: str = '') -> str:
    lines = ['', '=== tuna run summary ' + '=' * 40]
    if run_dir:
        lines.append(f'run folder        {run_dir}')
    lines.append(f'recording         {os.path.basename(s["recording"])}'
                 + ('' if s['closed'] else '  (NOT closed)'))
    lines.append(f'simulated time    {s["sim_duration_s"]:.2f} s')
    sp = s.get('mean_speed_mps', float('nan'))
    lines.append(f'mean speed        {sp:.4f} m/s over the second half'
                 + (f' ({sp / 0.45:.3f} body lengths/s)' if sp == sp else ''))
    if s['joints']:
        lines.append('joint   amplitude (rad)      offset (rad)        phase lag (pi rad)')
        lines.append('        achieved / cmd       achieved / cmd      achieved / cmd')
        for j in s['joints']:
            lag = (f'{j["phase_lag_pi"]:+.3f} / {j["phase_lag_cmd_pi"]:.3f}'
                   if 'phase_lag_pi' in j else '-')
            lines.append(f'  {j["joint"]}     {j["amplitude"]:.4f} / {j["amplitude_cmd"]:.4f}'
                         f'     {j["offset"]:+.4f} / {j["offset_cmd"]:+.4f}     {lag}')
    lines.append('topic                                   messages     rate')
    for t, c in s['counts'].items():
        lines.append(f'  {t:<36} {c:>8}  {s["rates_hz"][t]:7.1f} Hz')
    lines.append('=' * 61)
    return '\n'.join(lines)
