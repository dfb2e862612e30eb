"""`tuna teleop`: keyboard teleoperation of a running fish, in the terminal.

Keys: up / down the swing frequency (+- 0.25 Hz), left / right the heading to hold (+- 0.1
rad; the first press holds the heading the fish has, turned by 0.1 rad), + / - every
amplitude (x 1.1 or / 1.1), space glide (amplitudes 0; space again swims on with the ones
before), h no heading control, S stops the run (as ``tuna stop``) and quits, q quits (the run
goes on). Each change goes to the cpg as ``tuna gait`` / ``tuna heading`` send it (one atomic
parameter set, only the keys that change); its answer, or the reason of a refusal, is shown.

The screen is three lines kept up to date: what the cpg runs (from its ``active_gait``), what
the fish does (the joints' swing over the last swing period from ``joint_states``, speed and
heading from ``odom``: none with a real board), and the answer to the last key.

The key handling and the display are ROS-free (:class:`Teleop`, :func:`parse_keys`,
:class:`SwingWindow`) and tested on their own; the terminal and ROS side is :func:`run`.
"""

import argparse
from collections import deque
import math
import os
import sys
import time
from typing import Any, Deque, Dict, List, Optional, Sequence, Tuple

FREQUENCY_STEP_HZ = 0.25
HEADING_STEP_RAD = 0.1
AMPLITUDE_FACTOR = 1.1
MAX_FREQUENCY_HZ = 8.0      # the cpg's range (tuna_cpg.cpg.GaitLimits)
HEADING_LIMIT_RAD = math.pi  # the cpg's heading_target range
REFRESH_S = 0.2

HELP = ('up/down frequency  left/right heading  +/- amplitude  space glide  '
        'h heading off  S stop the run  q quit')

_SEQUENCES = {'\x1b[A': 'up', '\x1b[B': 'down', '\x1b[C': 'right', '\x1b[D': 'left',
              '\x1bOA': 'up', '\x1bOB': 'down', '\x1bOC': 'right', '\x1bOD': 'left'}


# ---------------------------------------------------------------------- ROS-free
def parse_keys(buffer: str) -> Tuple[List[str], str]:
    """Keys from terminal input: arrow escape sequences by name ('up', 'down', 'left',
    'right'), other characters as they are; the rest an incomplete sequence (kept for the
    next read). An unknown escape sequence is dropped."""
    keys = []
    i = 0
    while i < len(buffer):
        c = buffer[i]
        if c != '\x1b':
            keys.append(c)
            i += 1
            continue
        rest = buffer[i:]
        if len(rest) < 3:
            return keys, rest   # the sequence is still coming
        seq = rest[:3]
        if seq in _SEQUENCES:
            keys.append(_SEQUENCES[seq])
        i += 3
    return keys, ''


class SwingWindow:
    """The joints' swing over the last ``window`` s of joint states: (max - min) / 2 per
    joint, and the mean of a scalar (the speed) over the same window."""

    def __init__(self, window: float = 1.0) -> None:
        self.window = window
        self._joints: Deque[Tuple[float, Sequence[float]]] = deque()
        self._speed: Deque[Tuple[float, float]] = deque()

    def add_joints(self, t: float, positions: Sequence[float]) -> None:
        self._joints.append((t, list(positions)))
        self._trim(self._joints, t)

    def add_speed(self, t: float, speed: float) -> None:
        self._speed.append((t, speed))
        self._trim(self._speed, t)

    def _trim(self, d: Deque, t: float) -> None:
        while d and (d[0][0] < t - self.window or d[0][0] > t):
            d.popleft()   # too old, or from before time went back (a new run)

    def swing(self) -> Optional[List[float]]:
        if len(self._joints) < 2:
            return None
        cols = list(zip(*(p for _, p in self._joints)))
        return [(max(c) - min(c)) / 2.0 for c in cols]

    def speed(self) -> Optional[float]:
        if not self._speed:
            return None
        return sum(s for _, s in self._speed) / len(self._speed)


class Teleop:
    """What each key asks of the cpg, from the gait it runs (``gait``: the cpg's gait and
    heading parameters, as its active_gait gives them, with the changes asked for since:
    keys pressed faster than the cpg answers add up) and the fish's heading."""

    def __init__(self) -> None:
        self.gait: Optional[Dict[str, Any]] = None
        self.confirmed: Optional[Dict[str, Any]] = None   # as the cpg last said
        self.heading: Optional[float] = None   # the fish's, rad (odometry)
        self.glide_amplitudes: Optional[List[float]] = None   # the ones before space
        self.last = 'waiting for the cpg'
        self.quit = False
        self.stop_run = False

    def on_active(self, gait: Dict[str, Any]) -> None:
        """The cpg's active gait: what it runs now."""
        self.confirmed = dict(gait)
        self.gait = dict(gait)

    def on_key(self, key: str) -> Optional[Tuple[str, Dict[str, Any]]]:
        """(what, parameters to set) for a key, or None (nothing to ask, or not a key)."""
        asked = self._ask(key)
        if asked is not None and self.gait is not None:
            self.gait.update(asked[1])   # the next key builds on it
        return asked

    def _ask(self, key: str) -> Optional[Tuple[str, Dict[str, Any]]]:
        if key in ('q', '\x04'):
            self.quit = True
            return None
        if key == 'S':
            self.stop_run = True
            self.quit = True
            return None
        g = self.gait
        if g is None:
            self.last = 'no gait from the cpg yet'
            return None
        f = float(g['frequency'])
        amps = [float(a) for a in g['amplitudes']]
        if key in ('up', 'down'):
            step = FREQUENCY_STEP_HZ if key == 'up' else -FREQUENCY_STEP_HZ
            new = round(min(MAX_FREQUENCY_HZ, max(0.0, f + step)), 6)
            return f'frequency {new:g} Hz', {'frequency': new}
        if key in ('left', 'right'):
            if g.get('heading_mode') == 'heading':
                base = float(g['heading_target'])
            else:
                base = self.heading if self.heading is not None else 0.0
            step = HEADING_STEP_RAD if key == 'left' else -HEADING_STEP_RAD
            new = round(min(HEADING_LIMIT_RAD, max(-HEADING_LIMIT_RAD, base + step)), 6)
            return (f'heading {new:+.2f} rad',
                    {'heading_mode': 'heading', 'heading_target': new})
        if key in ('+', '=', '-', '_'):
            factor = AMPLITUDE_FACTOR if key in ('+', '=') else 1.0 / AMPLITUDE_FACTOR
            new_amps = [round(a * factor, 6) for a in amps]
            return ('amplitudes ' + ' '.join(f'{a:.3f}' for a in new_amps),
                    {'amplitudes': new_amps})
        if key == ' ':
            if self.glide_amplitudes is None:
                self.glide_amplitudes = amps
                return 'glide (amplitudes 0)', {'amplitudes': [0.0] * len(amps)}
            back, self.glide_amplitudes = self.glide_amplitudes, None
            return ('swim on (amplitudes ' + ' '.join(f'{a:.3f}' for a in back) + ')',
                    {'amplitudes': back})
        if key == 'h':
            return 'no heading control', {'heading_mode': 'off'}
        return None

    def answer(self, what: str, accepted: bool, reason: str = '') -> None:
        if accepted:
            self.last = f'{what}: accepted'
        else:
            self.last = f'{what}: refused by the cpg: {reason}'
            if what.startswith('glide'):
                self.glide_amplitudes = None
            if self.confirmed is not None:
                self.gait = dict(self.confirmed)   # what the cpg runs, not what was asked

    def lines(self, swing: Optional[List[float]], speed: Optional[float]) -> List[str]:
        """The three status lines."""
        g = self.gait
        if g is None:
            cmd = 'commanded  (no gait from the cpg yet)'
        else:
            heading = (f'heading {g["heading_target"]:+.2f} rad held'
                       if g.get('heading_mode') == 'heading' else 'heading free')
            cmd = (f'commanded  {g["frequency"]:.2f} Hz  lag {g["phase_lag"] / math.pi:.2f} pi'
                   '  amplitudes ' + ' '.join(f'{a:.3f}' for a in g['amplitudes'])
                   + f' rad  {heading}')
        parts = ['swing ' + (' '.join(f'{a:.3f}' for a in swing) + ' rad' if swing else '-'),
                 f'speed {speed:+.3f} m/s' if speed is not None else 'speed -',
                 f'heading {self.heading:+.2f} rad' if self.heading is not None
                 else 'heading -']
        return [cmd, 'achieved   ' + '  '.join(parts), f'last       {self.last}']


def active_to_gait(m: Any) -> Dict[str, Any]:
    """An active_gait message as the cpg's gait parameters."""
    return {'frequency': float(m.frequency), 'phase_lag': float(m.phase_lag),
            'amplitudes': [float(a) for a in m.amplitude],
            'offsets': [float(o) for o in m.offset], 'heading_mode': m.heading_mode,
            'heading_target': float(m.heading_target)}


# ---------------------------------------------------------------------- terminal and ROS
class _Screen:
    """The status block, redrawn in place (ANSI: cursor up, clear to the end of the line)."""

    def __init__(self, out) -> None:
        self.out = out
        self.drawn = 0

    def draw(self, lines: List[str]) -> None:
        width = max(20, os.get_terminal_size(self.out.fileno()).columns - 1) \
            if self.out.isatty() else 1000
        text = ''
        if self.drawn:
            text += f'\x1b[{self.drawn}F'
        text += ''.join(line[:width] + '\x1b[K\r\n' for line in lines)
        self.out.write(text)
        self.out.flush()
        self.drawn = len(lines)


def run(s, a: argparse.Namespace) -> int:
    import select
    import termios
    import tty
    from nav_msgs.msg import Odometry
    from rcl_interfaces.srv import SetParametersAtomically
    from rclpy.parameter import Parameter
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                           ReliabilityPolicy)
    from sensor_msgs.msg import JointState
    from tuna_common import names, qos
    from tuna_msgs.msg import ActiveGait
    from .introspect import resolve

    if not sys.stdin.isatty():
        print('error: tuna teleop needs a terminal (stdin is not one)', file=sys.stderr)
        return 2
    full = resolve('cpg/set_parameters_atomically', s.namespace)
    client = s.node.create_client(SetParametersAtomically, full)
    s.wait_for(f'no graph: no cpg in namespace {s.namespace} answers', client.service_is_ready)
    tele = Teleop()
    window = SwingWindow()
    light = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)

    def on_active(m) -> None:
        tele.on_active(active_to_gait(m))
        f = tele.gait['frequency']
        window.window = 1.0 / f if f > 0.5 else 2.0
        if tele.last == 'waiting for the cpg':
            tele.last = '-'

    def on_joints(m) -> None:
        window.add_joints(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position)

    def on_odom(m) -> None:
        t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        window.add_speed(t, m.twist.twist.linear.x)
        q = m.pose.pose.orientation
        tele.heading = 2.0 * math.atan2(q.z, q.w)

    s.node.create_subscription(ActiveGait, resolve(names.ACTIVE_GAIT, s.namespace),
                               on_active, qos.LATCHED)
    s.node.create_subscription(JointState, resolve(names.JOINT_STATES, s.namespace),
                               on_joints, light)
    s.node.create_subscription(Odometry, resolve(names.ODOM, s.namespace), on_odom, light)
    pending: List[Tuple[str, Any]] = []
    screen = _Screen(sys.stdout)
    print(f'tuna teleop: {s.namespace} (ROS domain {s.domain})   {HELP}')
    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    buffer = ''
    code = 0
    try:
        tty.setcbreak(fd)
        last_draw = 0.0
        while not tele.quit:
            ready, _, _ = select.select([fd], [], [], 0.02)
            if ready:
                data = os.read(fd, 64).decode(errors='replace')
                if not data:
                    break   # the terminal went away
                keys, buffer = parse_keys(buffer + data)
                for key in keys:
                    asked = tele.on_key(key)
                    if asked is not None:
                        what, changes = asked
                        request = SetParametersAtomically.Request(parameters=[
                            Parameter(k, value=v).to_parameter_msg()
                            for k, v in changes.items()])
                        pending.append((what, client.call_async(request)))
                        tele.last = f'{what}: asked'
            s.spin(0.03)
            for what, fut in [p for p in pending if p[1].done()]:
                pending.remove((what, fut))
                result = fut.result().result
                tele.answer(what, result.successful, result.reason)
            now = time.monotonic()
            if now - last_draw >= REFRESH_S or ready:
                last_draw = now
                screen.draw(tele.lines(window.swing(), window.speed()))
    except KeyboardInterrupt:
        pass
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
    if tele.stop_run:
        from .live import cmd_stop
        print('stopping the run (S) ...', flush=True)
        a.no_wait, a.wait = False, 300.0
        code = cmd_stop(s, a)
    return code


def add_parser(sub) -> None:
    from .live import _common
    p = sub.add_parser('teleop', help='drive the running fish from the keyboard (arrows: '
                       'frequency and heading, +/- amplitude, space glide, S stop, q quit)')
    _common(p, run)
