"""CPG node: the thin ROS adapter of tuna_cpg.cpg.

Steps the oscillators on ROS time. With use_sim_time it advances on every /clock message
(so in lockstep it answers each simulator step with the references for that step, stamped
with it); otherwise on a timer at ``rate``. Gait commands come from parameters at start and
from the gait_command topic; refused commands are logged and reported on /diagnostics.

With ``swing_correction`` it subscribes to every joint's swing_estimate and corrects the
published reference angle and velocity with tuna_cpg.swing_corrector (a multivariable
Newton/Broyden step on all joints' complex swing amplitudes); the amplitude and phase fields
of the reference stay the CPG's own, so the estimates remain relative to the command.
"""

import math

from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rosgraph_msgs.msg import Clock
from rclpy.node import Node
from sensor_msgs.msg import Imu
from tuna_common import diagnostics, names, qos
from tuna_common.diagnostics import status_array
from tuna_common.node_main import run
from tuna_common.params import declare_spec
from tuna_msgs.msg import GaitCommand as GaitCommandMsg
from tuna_msgs.msg import JointReference, SwingEstimate

from .cpg import Cpg, GaitCommand, validate_command
from .heading import GyroHeading, HeadingController, HeadingControllerConfig
from .node_params import CPG, gait
from .swing_corrector import SwingCorrector, SwingCorrectorConfig
from .swing_prior import priors

GAIT_PARAMS = ('frequency', 'phase_lag', 'amplitudes', 'offsets', 'drive_mode')


class CpgNode(Node):

    def __init__(self) -> None:
        super().__init__('cpg')
        n = declare_spec(self, CPG['n_joints'])
        self.rate = declare_spec(self, CPG['rate'])
        conv = declare_spec(self, CPG['convergence_time'])
        limit = declare_spec(self, CPG['joint_limit'])
        f = declare_spec(self, CPG['frequency'])
        lag = declare_spec(self, CPG['phase_lag'])
        amps = declare_spec(self, CPG['amplitudes'],
                            list(CPG['amplitudes'].default)[:n] + [0.1] * max(0, n - 3))
        offs = declare_spec(self, CPG['offsets'], [0.0] * n)
        mode = declare_spec(self, CPG['drive_mode'])
        self.cfg, cmd = gait(dict(n_joints=n, convergence_time=conv, joint_limit=limit,
                                  frequency=f, phase_lag=lag, amplitudes=amps, offsets=offs,
                                  drive_mode=mode))
        reasons = validate_command(cmd, self.cfg)
        if reasons:
            raise ValueError('gait parameters refused: ' + '; '.join(reasons))
        self.cpg = Cpg(self.cfg)
        self.cpg.set_command(cmd)
        self.correct = declare_spec(self, CPG['swing_correction'])
        gain = declare_spec(self, CPG['correction_gain'])
        settle = declare_spec(self, CPG['correction_settle_periods'])
        cmax = declare_spec(self, CPG['correction_max'])
        delay = declare_spec(self, CPG['estimate_delay'])
        prior_env = declare_spec(self, CPG['correction_prior_env'])
        self._estimate_delay_ns = int(round(delay * 1e9))
        self._pending = []  # (stamp ns, joint, message), applied when due
        self._last_ns = None
        jac, corr = priors(prior_env) if n == 3 else ({}, {})
        self.corrector = SwingCorrector(SwingCorrectorConfig(
            n_joints=n, gain=gain, settle_periods=settle, max_correction_rad=cmax,
            prior=jac, correction_prior=corr))
        self._command_corrector()
        self.heading_mode = declare_spec(self, CPG['heading_mode'])
        self.heading_target = declare_spec(self, CPG['heading_target'])
        self.yaw_rate_target = declare_spec(self, CPG['yaw_rate_target'])
        turn_sign = declare_spec(self, CPG['turn_sign'])
        if abs(turn_sign) != 1.0:
            raise ValueError('turn_sign must be -1 or +1')
        self.heading = HeadingController(HeadingControllerConfig(turn_sign=turn_sign))
        self.gyro = GyroHeading()
        self._imu_pending = []  # (stamp ns, yaw rate), applied when due
        self.add_on_set_parameters_callback(self._on_set)
        self.refused = ''
        self.pubs = [self.create_publisher(JointReference, names.joint_reference(i), qos.STREAM)
                     for i in range(1, n + 1)]
        self.diag = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.STATUS)
        self.create_subscription(GaitCommandMsg, names.GAIT_COMMAND, self._on_command,
                                 qos.LATCHED)
        if self.correct:
            for i in range(1, n + 1):
                self.create_subscription(SwingEstimate, names.swing_estimate(i),
                                         self._on_estimate, qos.STREAM)
        if self.heading_mode != 'off':
            self.create_subscription(Imu, names.IMU, self._on_imu, qos.STREAM)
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
        self._command_corrector()
        self.get_logger().info(
            f'gait: {cmd.frequency_hz:.2f} Hz, lag {cmd.phase_lag_rad / math.pi:.3f} pi, '
            f'amplitudes {list(cmd.amplitudes)}, offsets {list(cmd.offsets)}, '
            f'{cmd.drive_mode}')

    def _on_set(self, params) -> SetParametersResult:
        for p in params:
            if p.name == 'heading_target':
                self.heading_target = float(p.value)
            elif p.name == 'yaw_rate_target':
                self.yaw_rate_target = float(p.value)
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
        self._command_corrector()
        return SetParametersResult(successful=True)

    def _command_corrector(self) -> None:
        cmd = self.cpg.command
        t = self.cpg.t if self._last_ns is not None else 0.0
        self.corrector.set_command(t, cmd.frequency_hz, cmd.amplitudes)

    def _on_estimate(self, m: SwingEstimate) -> None:
        if 1 <= m.joint_index <= self.cfg.n_joints:
            t_ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            self._pending.append((t_ns, m.joint_index, m))

    def _on_imu(self, m: Imu) -> None:
        t_ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        self._imu_pending.append((t_ns, float(m.angular_velocity.z)))

    def _steer(self, t_ns: int, dt: float) -> None:
        """Heading loop: gyro samples older than estimate_delay, in stamp order (as the swing
        estimates, so lockstep results do not depend on delivery), then one PI step."""
        due = sorted(e for e in self._imu_pending if e[0] + self._estimate_delay_ns <= t_ns)
        self._imu_pending = [e for e in self._imu_pending
                             if e[0] + self._estimate_delay_ns > t_ns]
        f = self.cpg.command.frequency_hz
        self.gyro.window_s = 1.0 / f if f > 0.2 else 1.0
        for t_e, r in due:
            self.gyro.add(t_e * 1e-9, r)
        if not self.gyro.ready:
            return
        limits = self.cpg.bias_limits()
        if self.heading_mode == 'heading':
            bias = self.heading.update_heading(dt, self.gyro.mean_heading(),
                                               self.heading_target, limits)
        else:
            bias = self.heading.update_yaw_rate(dt, self.gyro.mean_yaw_rate(),
                                                self.yaw_rate_target, limits)
        self.cpg.set_offset_bias(bias)

    def _apply_due_estimates(self, t_ns: int) -> None:
        """Hand the corrector every estimate stamped at least estimate_delay before t_ns."""
        due = [e for e in self._pending if e[0] + self._estimate_delay_ns <= t_ns]
        if not due:
            return
        self._pending = [e for e in self._pending if e[0] + self._estimate_delay_ns > t_ns]
        for t_e, joint, m in sorted(due, key=lambda e: (e[0], e[1])):
            self.corrector.add_estimate(joint, t_e * 1e-9, m.amplitude, m.phase, m.valid)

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
            self.corrector.reset()
            self._command_corrector()
            samples = self.cpg.sample()
        elif t_ns > self._last_ns:
            dt = (t_ns - self._last_ns) * 1e-9
            samples = self.cpg.step(dt)
            self._last_ns = t_ns
            if self.heading_mode != 'off':
                self._steer(t_ns, dt)
            if self.correct:
                self._apply_due_estimates(t_ns)
                self.corrector.update(t_ns * 1e-9)
                self.corrector.smooth(dt)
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
            angle, velocity = s.angle, s.velocity
            if self.correct:
                angle, velocity = self.corrector.corrected(s.joint, angle, velocity, s.phase,
                                                           s.frequency_hz, s.amplitude)
            msg = JointReference(joint_index=s.joint, angle=angle, velocity=velocity,
                                 frequency=s.frequency_hz, amplitude=s.amplitude,
                                 offset=s.offset, phase=s.phase, phase_lag=s.phase_lag_rad,
                                 drive_mode=names.drive_mode_code(s.drive_mode))
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            msg.header.frame_id = names.joint_name(s.joint)
            pub.publish(msg)
            self._last_msgs.append(msg)

    def _publish_status(self) -> None:
        cmd = self.cpg.command
        self.diag.publish(status_array(
            self.get_clock().now().to_msg(), f'{self.get_namespace().rstrip("/")}/cpg',
            self.refused or 'running',
            {'frequency_hz': f'{cmd.frequency_hz:.4f}',
             'phase_lag_rad': f'{cmd.phase_lag_rad:.4f}', 'drive_mode': cmd.drive_mode,
             'swing_correction': self.correct, 'correction_updates': self.corrector.updates},
            level=diagnostics.WARN if self.refused else diagnostics.OK))


def main(args=None) -> int:
    return run(CpgNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
