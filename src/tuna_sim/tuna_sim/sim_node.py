"""Simulator node: the thin ROS adapter of tuna_sim.simulator.FishSimulator.

It owns time: it publishes /clock, and stamps every joint state, IMU sample and odometry with
the step they belong to. Timing modes:

- lockstep: after step k has been published, the simulator waits until it holds the inputs of
  step k from every joint (coil commands; with ideal joints, the CPG references) and only then
  integrates one control period. Delivery order cannot change a result: the run is
  deterministic and as fast as the graph allows.
- realtime: a wall-clock timer steps once per control period with the latest inputs.

The run starts when the `sim/start` service is called (or at once with autostart) and stops
advancing at `duration` (0: never).

`fin_joint` passive puts the caudal fin on its spring-damper joint (`fin_stiffness`,
`fin_damping`). The fin joint is not actuated and not sensed on the robot, so joint_states
keeps the n actuated joints (the controllers and the run summary expect exactly those); the
fin's ground-truth angle and rate go on `fin_state` (for TF) and in the sim diagnostics
(`fin_angle_rad`).

The diagnostics also give the run's speed (measurements, not control, so on the wall clock):
`real_time_factor`, simulated time over wall time since the start (in lockstep bound by the
graph's messaging), and `physics_real_time_factor`, simulated time over the wall time spent
integrating (the simulator core's own cost inside the node). A status is also published when
the run reaches its end, so the recording holds the final figures.
"""

import dataclasses
import math
import time
from typing import Dict, List, Optional

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState
from std_srvs.srv import Trigger
from tuna_common import names, qos
from tuna_common.diagnostics import status_array
from tuna_common.node_main import run
from tuna_common.params import declare_spec
from tuna_common.start_gate import StartGate
from tuna_joint_control.measurements import battery_state, BATTERY_RATE_HZ, coil_state
from tuna_msgs.msg import CoilCommand, CoilState, JointReference

from .joints import swing_prescription
from .node_params import problems as sim_problems, SIM
from .params import FishParams
from .simulator import FishSimulator

from tuna_common.constants import GRAVITY  # what a level accelerometer reads on z
# Lockstep: a step still unanswered after this much wall time is reported (with the joints that
# have not answered). Nothing is published again: the streams are transient local
# (tuna_common.qos), so a reader that matched late still gets the step, and a resend would
# only put duplicates in the recording.
STALL_REPORT_S = 2.0


class SimNode(Node):

    def __init__(self, **kwargs) -> None:
        super().__init__('sim', **kwargs)   # kwargs: tuna_common.compose
        p = {name: declare_spec(self, spec) for name, spec in SIM.items()}
        why = sim_problems(p)
        if why:
            raise ValueError('; '.join(why))
        self.n, self.joint_mode, env = p['n_joints'], p['joints'], p['env']
        self.bus_voltage, self.timing = p['bus_voltage'], p['timing']
        self.duration, self.prefix = p['duration'], p['frame_prefix']
        self.delay = p['command_delay']
        rate, dt, seed, autostart = p['control_rate'], p['dt'], p['seed'], p['autostart']
        fin_joint, fin_k, fin_c = p['fin_joint'], p['fin_stiffness'], p['fin_damping']
        self.period_ns = int(round(1e9 / rate))
        base = FishParams()
        params = dataclasses.replace(
            base, joint=dataclasses.replace(base.joint, v_bus=float(self.bus_voltage)))
        if fin_joint == 'passive':
            params = params.with_fin_joint(fin_joint, fin_stiffness=float(fin_k),
                                           fin_damping=float(fin_c))
        self.sim = FishSimulator(params, joints=self.joint_mode, env=env, seed=seed, dt=dt)
        self.k = 0
        self.running = False
        self.finished = False
        self._wall_start: Optional[float] = None
        self._wall_end: Optional[float] = None
        self._physics_s = 0.0
        self.inputs: Dict[int, Dict[int, object]] = {}
        self.latest: Dict[int, object] = {}
        self.drive_mode = 'cruise'
        self.names = [names.joint_name(i) for i in range(1, self.n + 1)]

        self.clock_pub = self.create_publisher(Clock, names.CLOCK, qos.STREAM)
        self.js_pub = self.create_publisher(JointState, names.JOINT_STATES, qos.STREAM)
        self.imu_pub = self.create_publisher(Imu, names.IMU, qos.STREAM)
        self.odom_pub = self.create_publisher(Odometry, names.ODOM, qos.STREAM)
        self.fin_pub = (self.create_publisher(JointState, names.FIN_STATE, qos.STREAM)
                        if fin_joint == 'passive' else None)
        # As the board reports them: the coil currents with every step, the bus at 10 Hz.
        self.coil_pub = self.create_publisher(CoilState, names.COIL_STATE, qos.STREAM)
        self.battery_pub = self.create_publisher(BatteryState, names.BATTERY, qos.STREAM)
        self._battery_every = max(1, int(round(rate / BATTERY_RATE_HZ)))
        self._coils_on = False
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.STATUS)
        self.input_subs = []
        for i in range(1, self.n + 1):
            if self.joint_mode == 'ideal':
                self.input_subs.append(self.create_subscription(
                    JointReference, names.joint_reference(i),
                    lambda m, j=i: self._on_input(j, m), qos.STREAM))
            else:
                self.input_subs.append(self.create_subscription(
                    CoilCommand, names.coil_command(i),
                    lambda m, j=i: self._on_input(j, m), qos.STREAM))
        # What must have matched before a start: each output the subscribers of the graph (this
        # node's graph view can lag the peers'), each joint input its publisher (a coil
        # command sent before this reader matched is lost to it: a CI run's recorder had all
        # three step-0 commands, the simulator none).
        self.start_gate = StartGate(self, {
            'clock': self.clock_pub, 'joint_states': self.js_pub, 'imu': self.imu_pub,
            'odom': self.odom_pub}, self.input_subs, 'sim/start')
        self.create_service(Trigger, 'sim/start', self._on_start)
        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        if self.timing == 'realtime':
            self.create_timer(self.period_ns * 1e-9, self._on_realtime_tick, clock=wall)
        else:
            self.create_timer(STALL_REPORT_S / 2, self._report_stall, clock=wall)
        self._sent_wall = 0.0
        self.create_timer(1.0, self._publish_status, clock=wall)
        if autostart:
            self._start()

    # ------------------------------------------------------------------ control of the run
    def _on_start(self, request, response):
        if self.running or self.finished:
            response.success = False
            response.message = 'already started'
            return response
        waiting = self.start_gate.unmatched()
        if waiting:
            response.success = False
            response.message = 'not yet matched: ' + ', '.join(waiting)
            return response
        self._start()
        response.success = True
        response.message = f'started ({self.timing})'
        return response

    def _start(self) -> None:
        self.running = True
        self._wall_start = time.monotonic()
        self._publish_state()
        self.get_logger().info(f'simulation started: {self.timing}, joints {self.joint_mode}')

    def _t_ns(self) -> int:
        return self.k * self.period_ns

    def _on_input(self, joint: int, msg) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.latest[joint] = msg
        if self.timing != 'lockstep' or not self.running:
            return
        if stamp < self._t_ns():
            return  # an answer to a step already taken
        self.inputs.setdefault(stamp, {})[joint] = msg
        self._try_lockstep()

    def _try_lockstep(self) -> None:
        while self.running and not self.finished:
            got = self.inputs.get(self._t_ns())
            if got is None or len(got) < self.n:
                return
            del self.inputs[self._t_ns()]
            self._advance([got[j] for j in range(1, self.n + 1)])

    def _on_realtime_tick(self) -> None:
        if not self.running or self.finished:
            return
        self._advance([self.latest.get(j) for j in range(1, self.n + 1)])

    # ------------------------------------------------------------------ stepping
    def _advance(self, inputs: List[Optional[object]]) -> None:
        h = self.period_ns * 1e-9
        if self.joint_mode == 'ideal':
            presc = self._prescription(inputs)
            t0 = time.perf_counter()
            self.sim.step(h, prescribed=presc)
        else:
            volts = np.array([0.0 if m is None or not m.enable or not math.isfinite(m.voltage)
                              else m.voltage for m in inputs])
            self._coils_on = any(m is not None and m.enable and math.isfinite(m.voltage)
                                 for m in inputs)
            modes = [m.drive_mode for m in inputs if m is not None]
            mode = names.drive_mode_name(max(modes)) if modes else 'cruise'
            t0 = time.perf_counter()
            self.sim.step_command(h, volts, mode, self.delay)
        self._physics_s += time.perf_counter() - t0
        self.k += 1
        self._publish_state()
        if self.duration > 0 and self._t_ns() >= int(round(self.duration * 1e9)):
            self.finished = True
            self.running = False
            self._wall_end = time.monotonic()
            rtf, phys = self._speed()
            self.get_logger().info(f'reached the end of the run at t = {self._t_ns() / 1e9} s '
                                   f'(real-time factor {rtf:.2f}, physics {phys:.0f})')
            self._publish_status()

    def _speed(self) -> tuple:
        """(real_time_factor, physics_real_time_factor) of the run so far (NaN before)."""
        sim_s = self._t_ns() * 1e-9
        if self._wall_start is None or sim_s <= 0.0:
            return math.nan, math.nan
        wall = (self._wall_end or time.monotonic()) - self._wall_start
        return (sim_s / wall if wall > 0.0 else math.nan,
                sim_s / self._physics_s if self._physics_s > 0.0 else math.nan)

    def _prescription(self, refs: List[Optional[JointReference]]):
        """Joint trajectories over the next period from the references' swing parameters."""
        if not all(r is not None for r in refs):
            self.get_logger().warn('ideal joints without a reference: holding straight',
                                   throttle_duration_sec=5.0)
        return swing_prescription(
            self.sim.t, [r.offset if r else 0.0 for r in refs],
            [r.amplitude if r else 0.0 for r in refs], [r.phase if r else 0.0 for r in refs],
            [2.0 * math.pi * r.frequency if r else 0.0 for r in refs])

    def _report_stall(self) -> None:
        if not self.running or self.finished:
            return
        if time.monotonic() - self._sent_wall < STALL_REPORT_S:
            return
        got = self.inputs.get(self._t_ns(), {})
        missing = [self.names[j - 1] for j in range(1, self.n + 1) if j not in got]
        self.get_logger().warn(
            f'step {self.k} (t = {self._t_ns() / 1e9} s) unanswered for '
            f'{time.monotonic() - self._sent_wall:.1f} s: waiting for {", ".join(missing)}',
            throttle_duration_sec=5.0)

    def _publish_state(self) -> None:
        t_ns = self._t_ns()
        sec, nsec = divmod(t_ns, 1_000_000_000)
        c = Clock()
        c.clock.sec, c.clock.nanosec = sec, nsec
        self.clock_pub.publish(c)
        r = self.sim.read_sensors()
        js = JointState()
        js.header.stamp = c.clock
        js.name = self.names
        js.position = [float(a) for a in r.joint_angles]
        self.js_pub.publish(js)
        imu = Imu()
        imu.header.stamp = c.clock
        imu.header.frame_id = self.prefix + names.FRAME_IMU
        imu.orientation_covariance[0] = -1.0  # the MPU6050 gives no orientation
        imu.angular_velocity.z = float(r.gyro_z)
        imu.linear_acceleration.x = float(r.accel[0])
        imu.linear_acceleration.y = float(r.accel[1])
        imu.linear_acceleration.z = GRAVITY
        self.imu_pub.publish(imu)
        od = Odometry()
        od.header.stamp = c.clock
        od.header.frame_id = self.prefix + names.FRAME_ODOM
        od.child_frame_id = self.prefix + names.FRAME_BASE
        x, y, psi = (float(v) for v in r.odom_pose)
        od.pose.pose.position.x, od.pose.pose.position.y = x, y
        od.pose.pose.orientation.z = math.sin(0.5 * psi)
        od.pose.pose.orientation.w = math.cos(0.5 * psi)
        vx, vy, wz = (float(v) for v in r.odom_twist)
        od.twist.twist.linear.x, od.twist.twist.linear.y = vx, vy
        od.twist.twist.angular.z = wz
        self.odom_pub.publish(od)
        self.coil_pub.publish(coil_state(c.clock, self.names, self.sim.currents(),
                                         self._coils_on))
        if self.k % self._battery_every == 0:
            self.battery_pub.publish(battery_state(self.bus_voltage, c.clock))
        if self.fin_pub is not None:
            fin = JointState()
            fin.header.stamp = c.clock
            fin.name = [names.FIN_JOINT]
            fin.position = [float(self.sim.fin_angle())]
            fin.velocity = [float(self.sim.fin_velocity())]
            self.fin_pub.publish(fin)
        self._sent_wall = time.monotonic()

    def _publish_status(self) -> None:
        state = 'finished' if self.finished else ('running' if self.running else 'waiting')
        values = {'sim_time_s': f'{self._t_ns() / 1e9:.3f}', 'timing': self.timing,
                  'joints': self.joint_mode}
        if self.sim.passive_fin:
            values['fin_angle_rad'] = f'{self.sim.fin_angle():.4f}'
        rtf, phys = self._speed()
        if math.isfinite(rtf):
            values['real_time_factor'] = f'{rtf:.3f}'
        if math.isfinite(phys):
            values['physics_real_time_factor'] = f'{phys:.1f}'
        # Stamped with the simulated time the simulator owns, as every other stamp of the run.
        stamp = Time()
        stamp.sec, stamp.nanosec = divmod(self._t_ns(), 1_000_000_000)
        self.diag_pub.publish(status_array(
            stamp, f'{self.get_namespace().rstrip("/")}/sim', state, values))


def main(args=None) -> int:
    return run(SimNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
