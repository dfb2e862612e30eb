"""CPG node: the thin ROS adapter of tuna_cpg.cpg.

Steps the oscillators on ROS time. With use_sim_time it advances on every /clock message
(so in lockstep it answers each simulator step with the references for that step, stamped
with it); otherwise on a timer at ``rate``. Gait commands come from parameters at start, from
the gait_command topic, from parameter sets at run time (``tuna gait``, ``tuna heading``: only
the keys given change; a refusal is the set's answer, with the reason) and from the run's
``schedule`` (tuna_cpg.schedule: applied at the step its time has come, on the node's clock,
so deterministic in lockstep). Refused topic commands are logged and reported on
/diagnostics. Whatever changed it, the gait the CPG runs is published, latched, on
active_gait (stamped with the time from which it applies) and kept in the gait parameters.
The gyro heading is integrated from the first step whatever the heading mode, so a heading
set later is still relative to the start.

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
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu
from tuna_common import diagnostics, names, qos
from tuna_common.diagnostics import status_array
from tuna_common.node_main import run
from tuna_common.params import declare_spec
from tuna_msgs.msg import ActiveGait, GaitCommand as GaitCommandMsg
from tuna_msgs.msg import JointReference, SwingEstimate

from . import schedule
from .cpg import Cpg, GaitCommand, validate_command
from .heading import GyroHeading, HeadingController, HeadingControllerConfig
from .node_params import CPG, gait, schedule_problems
from .swing_corrector import SwingCorrector, SwingCorrectorConfig
from .swing_prior import priors

GAIT_PARAMS = schedule.GAIT_KEYS   # frequency, phase_lag, amplitudes, offsets, drive_mode
HEADING_PARAMS = ('heading_mode', 'heading_target', 'yaw_rate_target')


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
        text = declare_spec(self, CPG['schedule'])
        reasons = schedule_problems(text, cmd, self.cfg)
        if reasons:
            raise ValueError('schedule refused: ' + '; '.join(reasons))
        self.schedule = schedule.Schedule(schedule.from_json(text)[0])
        self._t0_ns = None      # the first step: the schedule's times count from it
        self._syncing = False   # the node itself updates its gait parameters
        self._active = None     # what active_gait last said
        self.add_on_set_parameters_callback(self._on_set)
        self.refused = ''
        self.pubs = [self.create_publisher(JointReference, names.joint_reference(i), qos.STREAM)
                     for i in range(1, n + 1)]
        self.diag = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.STATUS)
        self.active_pub = self.create_publisher(ActiveGait, names.ACTIVE_GAIT, qos.LATCHED)
        self._publish_active('parameters', self.get_clock().now().nanoseconds)
        self.create_subscription(GaitCommandMsg, names.GAIT_COMMAND, self._on_command,
                                 qos.LATCHED)
        if self.correct:
            for i in range(1, n + 1):
                self.create_subscription(SwingEstimate, names.swing_estimate(i),
                                         self._on_estimate, qos.STREAM)
        # Always: the gyro heading counts from the start even if a heading is set later.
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
            if cmd != self.cpg.command:
                self._adopt(cmd, 'gait_command')
        except ValueError as exc:
            self.refused = str(exc)
            self.get_logger().error(f'gait command refused, keeping the current gait: {exc}')
            return
        self.refused = ''

    def _now_ns(self) -> int:
        """The time from which a change applies: the last step (before the first, now)."""
        return self._last_ns if self._last_ns is not None else \
            self.get_clock().now().nanoseconds

    def _adopt(self, cmd: GaitCommand, source: str, entry: int = 0,
               stamp_ns=None) -> None:
        """Run ``cmd`` from now on (ValueError with the reasons if the CPG refuses it), keep
        the gait parameters in step and publish it on active_gait."""
        self.cpg.set_command(cmd)
        self._command_corrector()
        self._publish_active(source, self._now_ns() if stamp_ns is None else stamp_ns, entry)
        self.get_logger().info(
            f'gait ({source}): {cmd.frequency_hz:.2f} Hz, lag '
            f'{cmd.phase_lag_rad / math.pi:.3f} pi, amplitudes {list(cmd.amplitudes)}, '
            f'offsets {list(cmd.offsets)}, {cmd.drive_mode}')
        if source != 'set':
            self._sync_parameters()

    def _sync_parameters(self) -> None:
        """The gait and heading parameters as the node runs them (a parameter get tells the
        truth after a topic command or a schedule entry)."""
        v = schedule.command_values(self.cpg.command)
        params = [Parameter(k, value=v[k]) for k in GAIT_PARAMS]
        params += [Parameter('heading_mode', value=self.heading_mode),
                   Parameter('heading_target', value=float(self.heading_target))]
        self._syncing = True
        try:
            self.set_parameters(params)
        finally:
            self._syncing = False

    def _set_heading(self, mode: str, target: float = None, rate: float = None) -> None:
        if target is not None:
            self.heading_target = float(target)
        if rate is not None:
            self.yaw_rate_target = float(rate)
        if mode != self.heading_mode:
            self.heading.reset()
            if mode == 'off':
                self.cpg.set_offset_bias(0.0)   # the offsets return to the command's
            self.heading_mode = mode

    def _on_set(self, params) -> SetParametersResult:
        """A parameter set at run time: the gait keys given are merged into the current
        command and the whole checked as the CPG does; the heading keys as their specs say.
        All or nothing, with every reason."""
        if self._syncing:
            return SetParametersResult(successful=True)
        changes, heading, reasons = {}, {}, []
        for p in params:
            if p.name in GAIT_PARAMS or p.name in HEADING_PARAMS:
                value = list(p.value) if isinstance(p.value, (list, tuple)) or \
                    type(p.value).__name__ == 'array' else p.value
                why = CPG[p.name].problem(value)
                if why:
                    reasons.append(f'{p.name} {why}')
                elif p.name in GAIT_PARAMS:
                    changes[p.name] = value
                else:
                    heading[p.name] = value
        if reasons:
            return SetParametersResult(successful=False, reason='; '.join(reasons))
        if not changes and not heading:
            return SetParametersResult(successful=True)
        cmd = self.cpg.command
        if changes:
            try:
                cmd = schedule.merge(cmd, changes)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            reasons = validate_command(cmd, self.cfg)
            if reasons:
                return SetParametersResult(successful=False, reason='; '.join(reasons))
        self._set_heading(heading.get('heading_mode', self.heading_mode),
                          heading.get('heading_target'), heading.get('yaw_rate_target'))
        if changes and cmd != self.cpg.command:
            self._adopt(cmd, 'set')
        else:
            self._publish_active('set', self._now_ns())
        return SetParametersResult(successful=True)

    def _publish_active(self, source: str, stamp_ns: int, entry: int = 0) -> None:
        """active_gait, if the gait or the heading changed since it was last published."""
        cmd = self.cpg.command
        now = (cmd, self.heading_mode, float(self.heading_target), float(self.yaw_rate_target))
        if now == self._active:
            return
        self._active = now
        m = ActiveGait(frequency=cmd.frequency_hz, phase_lag=cmd.phase_lag_rad,
                       amplitude=list(cmd.amplitudes), offset=list(cmd.offsets),
                       drive_mode=names.drive_mode_code(cmd.drive_mode),
                       heading_mode=self.heading_mode,
                       heading_target=float(self.heading_target),
                       yaw_rate_target=float(self.yaw_rate_target), source=source,
                       schedule_entry=entry)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.active_pub.publish(m)

    def _apply_schedule(self, t_ns: int) -> None:
        """Every schedule entry whose time (since the first step) has come by ``t_ns``: it
        applies from this step on."""
        for index, e in self.schedule.due(t_ns - self._t0_ns):
            if e.heading is not None:
                self._set_heading(e.heading.mode, e.heading.target)
            cmd = schedule.merge(self.cpg.command, e.gait)   # checked before the start
            if cmd != self.cpg.command:
                self._adopt(cmd, 'schedule', index, stamp_ns=t_ns)
            else:
                self._publish_active('schedule', t_ns, index)
                self._sync_parameters()
            self.get_logger().info(f'schedule entry {index} (at {e.at:g} s) applied at '
                                   f't = {(t_ns - self._t0_ns) * 1e-9:.3f} s')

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
        if not self.gyro.ready or self.heading_mode == 'off':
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
            self._t0_ns = t_ns
            self._apply_schedule(t_ns)   # entries at 0 s
            cmd = self.cpg.command
            self.cpg.reset(t_ns * 1e-9)  # start from rest at the first instant of ROS time
            self.cpg.set_command(cmd)
            self._last_ns = t_ns
            self._next_pub_ns = t_ns
            self.corrector.reset()
            self._command_corrector()
            samples = self.cpg.sample()
        elif t_ns > self._last_ns:
            if len(self.schedule):
                self._apply_schedule(self._last_ns)   # due at the last step: from it on
            dt = (t_ns - self._last_ns) * 1e-9
            samples = self.cpg.step(dt)
            self._last_ns = t_ns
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
