"""Joint controller node: the thin ROS adapter of tuna_joint_control.controller.

One instance per joint (parameter joint_index). It pairs the joint state and the CPG reference
of the same stamp (the step they belong to), runs the core once per pair, and publishes the
coil command with that stamp, so in lockstep the simulator gets exactly one answer per step.
If no joint state has arrived for stale_timeout of ROS time it commands 0 V and says so.
"""

import math
from typing import Dict

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from tuna_common import names, qos
from tuna_common.node_main import run
from tuna_common.params import declare
from tuna_cpg.cpg import JointReferenceSample
from tuna_msgs.msg import CoilCommand, JointReference, SwingEstimate

from .controller import JointControllerConfig, JointControllerCore

MAX_PENDING = 200  # unmatched stamps kept while waiting for the other input


class JointControllerNode(Node):

    def __init__(self) -> None:
        super().__init__('joint_controller')
        self.index = declare(self, 'joint_index', 1, 'joint this controller drives (1 = head)',
                             1, 32, read_only=True)
        mode = declare(self, 'mode', 'open_loop',
                       'open_loop: servo on the CPG reference; closed_loop: FFT + PID on top',
                       choices=('open_loop', 'closed_loop'), read_only=True)
        estimator = declare(self, 'estimator', 'fast', 'swing estimator',
                            choices=('fast', 'paper'), read_only=True)
        bus = declare(self, 'bus_voltage', 13.5, 'limit of the commanded coil voltage',
                      0.1, 48.0, unit='V', read_only=True)
        stale = declare(self, 'stale_timeout', 0.1,
                        'joint-state age (ROS time) after which the coil is switched off',
                        0.001, 10.0, unit='s', read_only=True)
        self.core = JointControllerCore(JointControllerConfig(
            mode=mode, estimator=estimator, bus_voltage=bus, stale_timeout_s=stale))
        self.stale_timeout_ns = int(stale * 1e9)
        self.name = names.joint_name(self.index)
        self.angles: Dict[int, float] = {}
        self.refs: Dict[int, JointReference] = {}
        self.last_state_ns = None
        self.last_cmd = None
        self.last_estimate_t = None
        self.stale = False
        self.cmd_pub = self.create_publisher(CoilCommand, names.coil_command(self.index),
                                             qos.STREAM)
        self.est_pub = self.create_publisher(SwingEstimate, names.swing_estimate(self.index),
                                             qos.STATUS)
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.STATUS)
        self.create_subscription(JointState, names.JOINT_STATES, self._on_state, qos.STREAM)
        self.create_subscription(JointReference, names.joint_reference(self.index),
                                 self._on_reference, qos.STREAM)
        self.create_timer(1.0, self._publish_status)

    @staticmethod
    def _ns(stamp) -> int:
        return stamp.sec * 1_000_000_000 + stamp.nanosec

    def _on_state(self, msg: JointState) -> None:
        try:
            i = list(msg.name).index(self.name)
            angle = float(msg.position[i])
        except (ValueError, IndexError):
            return  # a state without this joint
        t = self._ns(msg.header.stamp)
        self.angles[t] = angle
        self._match(t)

    def _on_reference(self, msg: JointReference) -> None:
        t = self._ns(msg.header.stamp)
        self.refs[t] = msg
        self._match(t)
        # No fresh joint state: the core answers with 0 V (stale feedback).
        if (t not in self.refs or t in self.angles) or self.last_state_ns is None:
            return
        if t - self.last_state_ns > self.stale_timeout_ns:
            del self.refs[t]
            self._control(t, None, msg)

    def _match(self, t: int) -> None:
        if self.last_cmd is not None and t == self.last_state_ns:
            if t in self.angles and t in self.refs:
                del self.angles[t], self.refs[t]
                self.cmd_pub.publish(self.last_cmd)  # a step published again
            return
        if t in self.angles and t in self.refs:
            angle = self.angles.pop(t)
            ref = self.refs.pop(t)
            self.last_state_ns = t
            self._control(t, angle, ref)
            # Older unmatched entries can no longer be paired.
            for d in (self.angles, self.refs):
                for k in [k for k in d if k < t]:
                    del d[k]
        for d in (self.angles, self.refs):
            while len(d) > MAX_PENDING:
                del d[min(d)]

    def _control(self, t_ns: int, angle, ref: JointReference) -> None:
        r = JointReferenceSample(
            angle=ref.angle, velocity=ref.velocity, frequency_hz=ref.frequency,
            amplitude=ref.amplitude, offset=ref.offset, phase=ref.phase,
            phase_lag_rad=ref.phase_lag,
            drive_mode=names.drive_mode_name(min(ref.drive_mode, 1)), joint=self.index)
        ok = angle is not None and math.isfinite(angle)
        out = self.core.update(t_ns * 1e-9, angle if ok else None, r,
                               measured_stamp=t_ns * 1e-9 if ok else None)
        if out.stale and not self.stale:
            self.get_logger().warn('joint feedback is stale: commanding 0 V')
        self.stale = out.stale
        cmd = CoilCommand(joint_index=self.index, voltage=float(out.voltage),
                          drive_mode=names.drive_mode_code(out.drive_mode),
                          enable=not out.stale)
        cmd.header.stamp = ref.header.stamp
        cmd.header.frame_id = self.name
        self.cmd_pub.publish(cmd)
        self.last_cmd = cmd
        est = out.estimate
        if est is not None and est.t != self.last_estimate_t:
            self.last_estimate_t = est.t
            m = SwingEstimate(joint_index=self.index, estimator=self.core.config.estimator,
                              frequency=est.frequency_hz, amplitude=est.amplitude,
                              offset=est.offset, phase=est.phase,
                              amplitude_error=out.amplitude_error,
                              offset_error=out.offset_error, phase_error=out.phase_error,
                              valid=bool(est.valid), converged=bool(est.converged))
            m.header.stamp = ref.header.stamp
            m.header.frame_id = self.name
            self.est_pub.publish(m)

    def _publish_status(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(
            name=f'{self.get_namespace().rstrip("/")}/{self.get_name()}',
            level=DiagnosticStatus.WARN if self.stale else DiagnosticStatus.OK,
            message='stale feedback: coil off' if self.stale else 'running')
        st.values = [KeyValue(key='mode', value=self.core.config.mode),
                     KeyValue(key='estimator', value=self.core.config.estimator)]
        arr.status = [st]
        self.diag_pub.publish(arr)


def main(args=None) -> int:
    return run(JointControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
