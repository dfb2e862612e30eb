"""CPG node: the thin ROS adapter of tuna_cpg.cpg.

Steps the oscillators on ROS time. With use_sim_time it advances on every /clock message
(so in lockstep it answers each simulator step with the references for that step, stamped
with it); otherwise on a timer at ``rate``. Gait commands come from parameters at start and
from the gait_command topic; refused commands are logged and reported on /diagnostics.
"""

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from rclpy.node import Node
from tuna_common import names, qos
from tuna_common.node_main import run
from tuna_common.params import declare
from tuna_msgs.msg import GaitCommand as GaitCommandMsg
from tuna_msgs.msg import JointReference

from .cpg import Cpg, CpgConfig, GaitCommand, validate_command

GAIT_PARAMS = ('frequency', 'phase_lag', 'amplitudes', 'offsets', 'drive_mode')


class CpgNode(Node):

    def __init__(self) -> None:
        super().__init__('cpg')
        n = declare(self, 'n_joints', 3, 'number of joints', 1, 32, read_only=True)
        self.rate = declare(self, 'rate', 100.0, 'reference rate', 1.0, 1000.0, unit='Hz',
                            read_only=True)
        conv = declare(self, 'convergence_time', 0.5,
                       'settling time of a change of command', 0.01, 10.0, unit='s',
                       read_only=True)
        limit = declare(self, 'joint_limit', 0.6, 'joint stop, |offset| + amplitude <= it',
                        0.01, 1.5, unit='rad', read_only=True)
        self.cfg = CpgConfig(n_joints=n, convergence_time_s=conv, joint_limit_rad=limit,
                             amplitude_limit_rad=limit)
        f = declare(self, 'frequency', 3.0, 'swing frequency', 0.0, 8.0, unit='Hz')
        lag = declare(self, 'phase_lag', 0.3 * math.pi,
                      'lag of each joint behind the previous one', 0.0, math.pi, unit='rad')
        amps = declare(self, 'amplitudes', [0.26, 0.26, 0.12][:n] + [0.1] * max(0, n - 3),
                       'swing amplitude per joint', unit='rad')
        offs = declare(self, 'offsets', [0.0] * n, 'zero offset per joint', unit='rad')
        mode = declare(self, 'drive_mode', 'cruise', 'coil drive mode',
                       choices=names.DRIVE_MODES)
        cmd = GaitCommand(f, lag, tuple(amps), tuple(offs), mode)
        reasons = validate_command(cmd, self.cfg)
        if reasons:
            raise ValueError('gait parameters refused: ' + '; '.join(reasons))
        self.cpg = Cpg(self.cfg)
        self.cpg.set_command(cmd)
        self.add_on_set_parameters_callback(self._on_set)
        self.refused = ''
        self.pubs = [self.create_publisher(JointReference, names.joint_reference(i), qos.STREAM)
                     for i in range(1, n + 1)]
        self.diag = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.STATUS)
        self.create_subscription(GaitCommandMsg, names.GAIT_COMMAND, self._on_command,
                                 qos.LATCHED)
        self._last_ns = None
        self._last_msgs = []
        self._next_pub_ns = None
        self._period_ns = int(round(1e9 / self.rate))
        if self.get_parameter('use_sim_time').value:
            self.create_subscription(Clock, names.CLOCK, self._on_clock, qos.STREAM)
        else:
            self.create_timer(1.0 / self.rate, self._on_timer)
        self.create_timer(1.0, self._publish_status)

    # ------------------------------------------------------------------ commands
    def _command_from_msg(self, m: GaitCommandMsg) -> GaitCommand:
        return GaitCommand(float(m.frequency), float(m.phase_lag),
                           tuple(float(a) for a in m.amplitude),
                           tuple(float(o) for o in m.offset),
                           names.drive_mode_name(m.drive_mode) if m.drive_mode < 2 else '?')

    def _on_command(self, m: GaitCommandMsg) -> None:
        try:
            cmd = self._command_from_msg(m)
            self.cpg.set_command(cmd)
        except ValueError as exc:
            self.refused = str(exc)
            self.get_logger().error(f'gait command refused, keeping the current gait: {exc}')
            return
        self.refused = ''
        self.get_logger().info(
            f'gait: {cmd.frequency_hz:.2f} Hz, lag {cmd.phase_lag_rad / math.pi:.3f} pi, '
            f'amplitudes {list(cmd.amplitudes)}, offsets {list(cmd.offsets)}, '
            f'{cmd.drive_mode}')

    def _on_set(self, params) -> SetParametersResult:
        cur = self.cpg.command
        vals = {'frequency': cur.frequency_hz, 'phase_lag': cur.phase_lag_rad,
                'amplitudes': cur.amplitudes, 'offsets': cur.offsets,
                'drive_mode': cur.drive_mode}
        touched = False
        for p in params:
            if p.name in GAIT_PARAMS:
                vals[p.name] = tuple(p.value) if isinstance(p.value, (list, tuple)) else p.value
                touched = True
        if not touched:
            return SetParametersResult(successful=True)
        cmd = GaitCommand(vals['frequency'], vals['phase_lag'], tuple(vals['amplitudes']),
                          tuple(vals['offsets']), vals['drive_mode'])
        reasons = validate_command(cmd, self.cfg)
        if reasons:
            return SetParametersResult(successful=False, reason='; '.join(reasons))
        self.cpg.set_command(cmd)
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ stepping
    def _on_clock(self, m: Clock) -> None:
        self._advance(m.clock.sec * 1_000_000_000 + m.clock.nanosec)

    def _on_timer(self) -> None:
        self._advance(self.get_clock().now().nanoseconds)

    def _advance(self, t_ns: int) -> None:
        if self._last_ns is None:
            cmd = self.cpg.command
            self.cpg.reset(t_ns * 1e-9)  # start from rest at the first instant of ROS time
            self.cpg.set_command(cmd)
            self._last_ns = t_ns
            self._next_pub_ns = t_ns
            samples = self.cpg.sample()
        elif t_ns > self._last_ns:
            samples = self.cpg.step((t_ns - self._last_ns) * 1e-9)
            self._last_ns = t_ns
        else:
            if t_ns == self._last_ns:
                for pub, msg in zip(self.pubs, self._last_msgs):
                    pub.publish(msg)  # a step published again: the same answer again
            return
        if t_ns + self._period_ns // 2 < self._next_pub_ns:
            return
        self._next_pub_ns = max(self._next_pub_ns + self._period_ns, t_ns)
        sec, nsec = divmod(t_ns, 1_000_000_000)
        self._last_msgs = []
        for pub, s in zip(self.pubs, samples):
            msg = JointReference(joint_index=s.joint, angle=s.angle, velocity=s.velocity,
                                 frequency=s.frequency_hz, amplitude=s.amplitude,
                                 offset=s.offset, phase=s.phase, phase_lag=s.phase_lag_rad,
                                 drive_mode=names.drive_mode_code(s.drive_mode))
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            msg.header.frame_id = names.joint_name(s.joint)
            pub.publish(msg)
            self._last_msgs.append(msg)

    def _publish_status(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        cmd = self.cpg.command
        st = DiagnosticStatus(name=f'{self.get_namespace().rstrip("/")}/cpg',
                              level=DiagnosticStatus.WARN if self.refused
                              else DiagnosticStatus.OK,
                              message=self.refused or 'running')
        st.values = [KeyValue(key='frequency_hz', value=f'{cmd.frequency_hz:.4f}'),
                     KeyValue(key='phase_lag_rad', value=f'{cmd.phase_lag_rad:.4f}'),
                     KeyValue(key='drive_mode', value=cmd.drive_mode)]
        arr.status = [st]
        self.diag.publish(arr)


def main(args=None) -> int:
    return run(CpgNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
