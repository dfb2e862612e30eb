"""Replay: republishes a recording on its topics with the recorded timing.

Messages go out as the recorded CDR bytes (no re-serialisation), paced by their log times scaled
by ``rate`` on the wall clock (a player paces in wall time by definition). If the recording has a
/clock topic it is replayed like any other, otherwise /clock is generated from the recorded time
at ``clock_rate`` Hz, so nodes with use_sim_time run against the replay as against a live run.
"""

import sys
import time
from typing import List, Optional, Sequence

import rclpy
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)
from rosgraph_msgs.msg import Clock
from tuna_common import names, qos
from tuna_common.params import declare

from .bagfile import parse_qos_yaml, RecordingError, RecordingReader
from .msgdefs import message_class


class Replay(Node):

    def __init__(self, path: Optional[str] = None, **overrides) -> None:
        super().__init__('replay')
        self.path = declare(self, 'input', path or '', 'recording (.mcap or run folder)')
        self.rate = declare(self, 'rate', float(overrides.get('rate', 1.0)),
                            'playback speed relative to the recorded time', 1e-3, 1000.0)
        self.loop = declare(self, 'loop', bool(overrides.get('loop', False)),
                            'start again at the end')
        self.topics = [t for t in declare(self, 'topics', list(overrides.get('topics') or ['']),
                                          'topics to replay; empty: all') if t]
        self.start = declare(self, 'start', float(overrides.get('start', 0.0)),
                             'start offset from the first message', 0.0, 1e9, unit='s')
        self.end = declare(self, 'end', float(overrides.get('end', 0.0)),
                           'end offset from the first message; 0: to the end', 0.0, 1e9,
                           unit='s')
        self.wait = declare(self, 'wait_for_subscribers', float(overrides.get('wait', 0.0)),
                            'wait up to this long for every topic to have a subscriber',
                            0.0, 600.0, unit='s')
        self.clock_rate = declare(self, 'clock_rate', 100.0,
                                  'rate of generated /clock when none was recorded',
                                  1.0, 10000.0, unit='Hz')
        if not self.path:
            raise ValueError('parameter input (the recording) is required')
        self.reader = RecordingReader(self.path)
        self.info = RecordingReader(self.path).scan()
        self.publishers_by_topic = {}
        for topic, stats in self.info.topics.items():
            if self.topics and topic not in self.topics:
                continue
            profiles = parse_qos_yaml(self.info.qos.get(topic, ''))
            p = profiles[0] if profiles else None
            q = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=1000,
                reliability=(ReliabilityPolicy.BEST_EFFORT
                             if p and p.reliability == 'best_effort'
                             else ReliabilityPolicy.RELIABLE),
                durability=(DurabilityPolicy.TRANSIENT_LOCAL
                            if p and p.durability == 'transient_local'
                            else DurabilityPolicy.VOLATILE))
            self.publishers_by_topic[topic] = self.create_publisher(
                message_class(stats.type), topic, q)
        self.generate_clock = names.CLOCK not in self.publishers_by_topic
        self.clock_pub = (self.create_publisher(Clock, names.CLOCK, qos.STREAM)
                          if self.generate_clock else None)
        self.published = 0

    def wait_for_subscribers(self) -> bool:
        deadline = time.monotonic() + self.wait
        pubs = list(self.publishers_by_topic.values())
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return True
            time.sleep(0.05)
        return self.wait == 0.0

    def play(self) -> int:
        t0 = self.info.start_ns or 0
        start_ns = t0 + int(self.start * 1e9)
        end_ns = t0 + int(self.end * 1e9) if self.end > 0 else None
        clock_step = int(1e9 / self.clock_rate)
        while rclpy.ok():
            wall0 = time.monotonic()
            next_clock = start_ns
            topics = list(self.publishers_by_topic)
            for msg in RecordingReader(self.path).messages(topics, start_ns, end_ns):
                target = wall0 + (msg.log_time_ns - start_ns) / 1e9 / self.rate
                if self.generate_clock:
                    while next_clock <= msg.log_time_ns:
                        self._sleep_until(wall0 + (next_clock - start_ns) / 1e9 / self.rate)
                        self._publish_clock(next_clock)
                        next_clock += clock_step
                self._sleep_until(target)
                if not rclpy.ok():
                    break
                self.publishers_by_topic[msg.topic].publish(msg.data)
                self.published += 1
            if not self.loop:
                break
        return self.published

    def _publish_clock(self, ns: int) -> None:
        c = Clock()
        c.clock.sec, c.clock.nanosec = divmod(ns, 1_000_000_000)
        self.clock_pub.publish(c)

    @staticmethod
    def _sleep_until(t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)


def replay(path: Optional[str], rate: float = 1.0, loop: bool = False,
           topics: Optional[Sequence[str]] = None, start: float = 0.0, end: float = 0.0,
           wait: float = 0.0, args: Optional[List[str]] = None) -> int:
    """Replay ``path`` from this process; returns an exit code (errors: one line, code 1)."""
    rclpy.init(args=args)
    node = None
    try:
        node = Replay(path, rate=rate, loop=loop, topics=topics, start=start, end=end,
                      wait=wait)
        if not node.info.closed:
            print(f'warning: {path}: the file was not closed ({node.info.problem}); '
                  'replaying its complete chunks', file=sys.stderr)
        if not node.wait_for_subscribers():
            print(f'warning: not every topic has a subscriber after {wait} s; replaying anyway',
                  file=sys.stderr)
        n = node.play()
        print(f'replayed {n} messages from {node.reader.path}')
        # Let reliable writers hand over their last samples before the process goes.
        time.sleep(0.5)
        return 0
    except (RecordingError, ValueError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def main(args=None) -> int:
    """`replay --ros-args -p input:=FILE [-p rate:=2.0 ...]`: plays, then exits."""
    return replay(None, args=args if args is not None else sys.argv)


if __name__ == '__main__':
    raise SystemExit(main())
