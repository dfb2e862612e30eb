"""H-bridge bridge node: the graph's side of the serial link to the fish's board.

It publishes and subscribes what the simulator does (joint_states, imu, odom when the board
reports ground truth; joint<i>/coil_command), so the rest of the graph cannot tell them apart.
The board owns time. Protocol: docs/protocol.md (tuna_joint_control.protocol). Timing
(parameter ``timing``):

- realtime (the fish): every sample is stamped with the board clock mapped to host (ROS wall)
  time by protocol.ClockMap; each coil command goes out as it comes.
- lockstep (a board on simulated time: ``tuna emulator --timing lockstep``): the bridge
  publishes /clock from board time and stamps each step (/clock, joint_states, imu, odom) with
  the board time exactly, once, when the step is complete; it gathers the joints' coil
  commands stamped with that time into one STEP answer (hbridge.Lockstep), and sends that
  frame again when the board repeats the step. The steps are published from the start
  service ``hbridge/start`` on (or at once with autostart), which succeeds once DDS has
  matched the graph (tuna_common.start_gate); from ``duration`` of board time on nothing is
  answered. Like the simulator in lockstep, the run is deterministic.

Handshake (hbridge.Handshake): on each connection HELLO until the board answers, then CONFIG
until it is acknowledged; nothing but HELLO goes out, and no telemetry is published, before the
board has answered. A board that speaks protocol v1 is refused: the node prints one line
(``error: PORT: the board speaks serial protocol v1, ...``) and exits with code 2; so is a
board whose timing the CONFIG_ACK says is not this node's.

Lifecycle (rclpy.lifecycle, as ros2_control's hardware components): the node starts
unconfigured, with the port closed. configure opens the port and completes the handshake
(HELLO, the protocol version, CONFIG and its acknowledgement) within configure_timeout, or
fails with the reason on /diagnostics; inactive, the board's measurements are published and
every coil is commanded off whatever the controllers say; activate arms (the only state in
which a coil command reaches the board); deactivate disarms (coils off at once, port kept);
cleanup and shutdown close the port. While armed, a fault disarms (the node deactivates
itself): the link lost (on wall time: in lockstep board time stands still while the link is
down), the board's watchdog (its ERROR frame, or the WATCHDOG status flag rising in its
telemetry: the ERROR may have gone into the silence that tripped it) or over-current report,
a board that restarted (a HELLO of a new session: the board is configured again at once).
With rearm_after_fault it arms again rearm_delay after the board is back and configured; a
disarm by hand (``tuna disarm``) stays. initial_state makes the node take those transitions
itself at start (configure again after a failed one); the launcher leaves it unconfigured and
drives them. Those decisions are :class:`hbridge.Arming`'s.

Measurements beyond the joint angles: coil currents and the board's status flags on
coil_state (tuna_msgs/CoilState) with every telemetry frame, the bus voltage on battery
(sensor_msgs/BatteryState) at 10 Hz. QoS (tuna_common.qos.sensor_data): on wall time the
measurements are sensor data (best effort, volatile, keep last 10), in lockstep streams.

Threads: a reader thread owns the port (open, read, parse, publish, reconnect with backoff);
coil commands and timers run in the executor and write under a lock.

Safety: coils are enabled only while fresh coil commands with enable arrive; a joint without a
command for command_timeout (wall time; in lockstep board time, where every answer is fresh)
is commanded 0 V and disabled; voltages beyond max_voltage are limited and NaN/inf refused
(both counted); the board's own watchdog cuts the coils if this node goes silent for
board_watchdog (of board time).
"""

import collections
import math
import secrets
import threading
import time
from typing import Deque, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
import numpy as np
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState, Imu, JointState
import serial
from std_srvs.srv import Trigger
from tuna_common import names, qos
from tuna_common.diagnostics import status_array
from tuna_common.node_main import run
from tuna_common.params import declare_spec
from tuna_common.start_gate import StartGate
from tuna_msgs.msg import CoilCommand, CoilState

from . import protocol as p
from .measurements import battery_state, BATTERY_RATE_HZ, coil_state
from .hbridge import Arming, CommandGuard, Handshake, Lockstep, PeerRefused, telemetry_problem
from .node_params import calibration, HBRIDGE, hbridge_problems

HEARTBEAT_PERIOD_S = 0.1
CONFIG_RETRY_S = 0.5
STALL_REPORT_S = 2.0   # lockstep: a step unanswered this long (wall time) is reported
TELEMETRY_FRESH_S = 0.5   # telemetry older than this (wall time): the link is not up
AGE_WINDOW = 30_000   # coil-command ages kept for the latency figures (100 s of 3 joints)
OK, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class HBridgeNode(LifecycleNode):

    def __init__(self, **kwargs) -> None:
        super().__init__('hbridge', **kwargs)   # kwargs: tuna_common.compose
        h = {k: declare_spec(self, spec) for k, spec in HBRIDGE.items()}
        problems = hbridge_problems(h)
        if problems:
            raise ValueError('; '.join(problems))
        self.n, self.port, self.prefix = h['n_joints'], h['port'], h['frame_prefix']
        self.baud, rate, wd = h['baud'], h['telemetry_rate'], h['board_watchdog']
        self.cmd_timeout, vmax, imax = h['command_timeout'], h['max_voltage'], h['max_current']
        self.want_truth = h['ground_truth']
        self.backoff_min, self.backoff_max = h['reconnect_min'], h['reconnect_max']
        self.link_timeout, self.timing = h['link_timeout'], h['timing']
        duration, autostart = h['duration'], h['autostart']
        self.initial_state, self.configure_timeout = h['initial_state'], h['configure_timeout']
        self.rearm, self.rearm_delay = h['rearm_after_fault'], h['rearm_delay']
        self.cal = calibration(h)
        lockstep = self.timing == 'lockstep'
        self.config = p.Config(int(rate), int(round(wd * 1000)), vmax, imax,
                               bool(self.want_truth), lockstep)
        self.guard = CommandGuard(vmax, self.cmd_timeout)
        # Lockstep: the steps of the board's time and their answers (None on real time).
        self.steps = Lockstep(self.guard, bool(self.want_truth), int(round(duration * 1e9)),
                              bool(autostart)) if lockstep else None
        self.names = [names.joint_name(i) for i in range(1, self.n + 1)]

        self.clock_pub = self.create_publisher(Clock, names.CLOCK, qos.STREAM) \
            if lockstep else None
        sensor = qos.sensor_data(lockstep)
        self.js_pub = self.create_publisher(JointState, names.JOINT_STATES, sensor)
        self.imu_pub = self.create_publisher(Imu, names.IMU, sensor)
        self.odom_pub = self.create_publisher(Odometry, names.ODOM, sensor)
        self.coil_pub = self.create_publisher(CoilState, names.COIL_STATE, sensor)
        self.battery_pub = self.create_publisher(BatteryState, names.BATTERY, sensor)
        self._battery_every = max(1, int(round(rate / BATTERY_RATE_HZ)))
        self.diag_pub = self.create_publisher(DiagnosticArray, names.DIAGNOSTICS, qos.STATUS)
        subs = [self.create_subscription(CoilCommand, names.coil_command(i),
                                         lambda m, j=i: self._on_command(j, m), qos.STREAM)
                for i in range(1, self.n + 1)]
        if lockstep:
            self.start_gate = StartGate(self, {
                'clock': self.clock_pub, 'joint_states': self.js_pub, 'imu': self.imu_pub,
                'odom': self.odom_pub}, subs, 'hbridge/start')
            self.create_service(Trigger, 'hbridge/start', self._on_start)
        self._step_wall = 0.0

        self.parser = p.FrameParser()
        self.seq = p.Sequencer()
        self.handshake = Handshake(self.config, CONFIG_RETRY_S)
        self.refused: Optional[str] = None
        self.clock_map = p.ClockMap()
        self.lock = threading.Lock()
        self.ser: Optional[serial.Serial] = None
        self.connected = False
        self.reconnects = 0
        self.board_reboots = 0
        self.connect_failures = 0
        self.last_error = ''
        self.board_config: Optional[p.Config] = None
        self.last_rx = 0.0
        self.last_telemetry = 0.0
        self.board_status = 0
        self.board_errors = {}
        self.bad_values = 0
        self.telemetry_count = 0
        self.commands_sent = 0
        self.write_errors = 0
        self._last_idle_tx = 0.0
        self._published = 0
        # Wall time: each coil command's age on arrival (ns), the last AGE_WINDOW of them.
        self.command_ages: Deque[int] = collections.deque(maxlen=AGE_WINDOW)
        self._last_hb = 0.0
        self._prev_errors = 0
        self._stop = threading.Event()
        self.reader: Optional[threading.Thread] = None
        # Lifecycle: the state label, faults (set by the reader thread, acted on in the
        # executor), the re-arm after a fault.
        self.lifecycle = 'unconfigured'
        self.fault: Optional[str] = None
        self.last_fault = ''
        self.disarm_reason = ''
        self.disarms = 0
        self.rearms = 0
        self.arming = Arming(self.initial_state, self.rearm, self.rearm_delay, self.backoff_max)
        self._for_fault = False

        wall = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(0.01, self.cmd_timeout / 10.0), self._on_tick, clock=wall)
        self.create_timer(1.0, self._publish_status, clock=wall)

    # ------------------------------------------------------------------ lifecycle (executor)
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the port and complete the handshake, or fail with the reason."""
        self.guard.disarm()
        self.fault = None
        self._stop = threading.Event()
        self.reader = threading.Thread(target=self._reader, name='hbridge-reader', daemon=True)
        self.reader.start()
        deadline = time.monotonic() + self.configure_timeout
        while time.monotonic() < deadline and not self.refused:
            if self.handshake.state == 'ready':
                self.lifecycle = 'inactive'
                self.disarm_reason = 'configured, not yet armed (arm it with tuna arm)'
                self.get_logger().info('configured: the board answered and took the '
                                       'configuration (disarmed)')
                return OK
            time.sleep(0.01)
        why = self.refused or (
            f'{self.port}: no complete handshake within {self.configure_timeout} s (state '
            f'{self.handshake.state}; {self.last_error or "the board is silent"})')
        self.last_fault = 'configure failed: ' + why
        if not self.refused:   # a refusal ends the node with its one line
            self.get_logger().error(self.last_fault)
        self._stop_reader()
        self._publish_status()
        return FAILURE

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Arm: from now on the controllers' coil commands reach the board."""
        # A board just configured, or one on a loaded host, may take a moment to report.
        deadline = time.monotonic() + self.configure_timeout
        while self._not_ready() and time.monotonic() < deadline and self.connected:
            time.sleep(0.01)
        why = self._not_ready()
        if why:
            self.last_fault = 'activate refused: ' + why
            self.get_logger().error(self.last_fault)
            self._publish_status()   # the reason, for whoever asked
            return FAILURE
        with self.lock:
            self.guard.arm()
        self.lifecycle = 'active'
        if self.last_fault.startswith('activate refused'):
            self.last_fault = ''
        self.arming.cleared()
        self.get_logger().info('armed: coil commands reach the board')
        return OK

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Disarm: every coil off at once; the port stays open."""
        self._coils_off()
        self.lifecycle = 'inactive'
        if not self._for_fault:
            self.arming.cleared()   # a disarm by hand is not undone by the re-arm
            self.disarm_reason = 'on request (arm it with tuna arm)'
        self.get_logger().info('disarmed: coils off')
        return OK

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._coils_off()
        self._stop_reader()
        self.lifecycle = 'unconfigured'
        return OK

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._coils_off()
        self._stop_reader()
        self.lifecycle = 'finalized'
        return OK

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._coils_off()
        self._stop_reader()
        self.lifecycle = 'unconfigured'
        return OK

    def _not_ready(self) -> Optional[str]:
        """Why the board cannot be armed now, or None."""
        if not self.connected:
            return f'the link is down ({self.last_error})'
        if self.handshake.state != 'ready':
            return f'the board has not taken the configuration (handshake {self.handshake.state})'
        if self.steps is None and time.monotonic() - self.last_telemetry > TELEMETRY_FRESH_S:
            return f'no telemetry for {TELEMETRY_FRESH_S} s'
        return None

    def _coils_off(self) -> None:
        with self.lock:
            self.guard.disarm()
        if self.steps is None:
            self._send_command(time.monotonic())   # lockstep: the next answer says so

    def _stop_reader(self) -> None:
        self._stop.set()
        if self.reader is not None:
            self.reader.join(timeout=2.0)
            self.reader = None
        self._close()

    def _lifecycle_tick(self, now: float) -> None:
        """Faults disarm; the re-arm after one; the transitions initial_state asks for."""
        fault, self.fault = self.fault, None
        if fault and self.arming.fault(self.lifecycle, now):
            self.disarms += 1
            self.last_fault = self.disarm_reason = fault
            self.get_logger().error(f'disarmed: {fault}')
            self._for_fault = True
            try:
                self.trigger_deactivate()
            finally:
                self._for_fault = False
        step = self.arming.next(self.lifecycle, now, not self._not_ready())
        if step is None:
            return
        transition, why = step
        trigger = self.trigger_configure if transition == 'configure' else self.trigger_activate
        if trigger() == OK:
            if why == 'rearm':
                self.rearms += 1
                self.get_logger().warn(f'armed again after: {self.last_fault}')
        elif not self.refused:
            self.arming.failed(transition, now)

    # ------------------------------------------------------------------ commands (executor)
    def _on_command(self, joint: int, msg: CoilCommand) -> None:
        if self.steps is not None:
            self._on_step_command(joint, msg)
            return
        now = time.monotonic()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if stamp:   # the joint state's (board sample mapped to host time): the loop's latency
            self.command_ages.append(self.get_clock().now().nanoseconds - stamp)
        event = self.guard.update(joint, float(msg.voltage), bool(msg.enable),
                                  int(msg.drive_mode), now)
        self._report(joint, msg, event)
        self._send_command(now)

    def _on_step_command(self, joint: int, msg: CoilCommand) -> None:
        """Lockstep: the commands of the waiting step, gathered into its STEP answer."""
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.lock:
            step, event = self.steps.command(joint, stamp, float(msg.voltage),
                                             bool(msg.enable), int(msg.drive_mode))
        self._report(joint, msg, event)
        if step is not None:
            frame = self.seq.frame(step)
            with self.lock:
                self.steps.sent(frame)
            self._write(frame, step=True)

    def _report(self, joint: int, msg: CoilCommand, event: Optional[str]) -> None:
        if event == 'rejected':
            self.get_logger().warn(f'joint {joint}: refused coil command {msg.voltage} V '
                                   f'(drive mode {msg.drive_mode}): coil off',
                                   throttle_duration_sec=2.0)
        elif event == 'limited':
            self.get_logger().warn(f'joint {joint}: {msg.voltage:.2f} V limited to '
                                   f'{self.guard.max_voltage} V', throttle_duration_sec=2.0)

    def _on_start(self, request, response):
        """hbridge/start (lockstep): publish the steps from now on, once the graph matched."""
        response.success = False
        if self.steps.started:
            response.message = 'already started'
            return response
        if self.lifecycle != 'active':
            response.message = f'not armed (lifecycle state {self.lifecycle}): activate it first'
            return response
        waiting = self.start_gate.unmatched()
        if waiting:
            response.message = 'not yet matched: ' + ', '.join(waiting)
            return response
        with self.lock:
            step = self.steps.start()
        if step is not None:
            self._publish_step(step)
        response.success = True
        response.message = 'started (lockstep)'
        self.get_logger().info('lockstep run started')
        return response

    def _send_command(self, now: float) -> None:
        self._write(self.seq.frame(self.guard.output(now)))
        self.commands_sent += 1

    def _on_tick(self) -> None:
        if self.refused:
            raise PeerRefused(self.refused)   # node_main prints it and exits with code 2
        now = time.monotonic()
        self._lifecycle_tick(now)
        if self.steps is not None:
            self._report_stall(now)
        elif self.guard.check_timeouts(now):
            self.get_logger().warn(f'no coil command for {self.cmd_timeout} s: coils off')
            self._send_command(now)
        elif not self.guard.any_enabled(now) and now - self._last_idle_tx > HEARTBEAT_PERIOD_S:
            self._last_idle_tx = now
            self._send_command(now)   # keep saying "off" (a lost frame must not matter)
        if now - self._last_hb > HEARTBEAT_PERIOD_S:
            self._last_hb = now
            with self.lock:   # the guard's times: board times in lockstep
                t = now if self.steps is None else (
                    self.steps.current.t_ns * 1e-9 if self.steps.current else 0.0)
                driving = self.guard.any_enabled(t)
            self._write(self.seq.frame(p.Heartbeat(int(now * 1e6) & 0xFFFFFFFF,
                                                   1 if driving else 0)))

    def _report_stall(self, now: float) -> None:
        with self.lock:
            missing = self.steps.missing()
            t_ns = self.steps.current.t_ns if self.steps.current else 0
        if missing and now - self._step_wall > STALL_REPORT_S:
            self.get_logger().warn(
                f'step t = {t_ns / 1e9} s unanswered for {now - self._step_wall:.1f} s: '
                f'waiting for {", ".join(self.names[j - 1] for j in missing)}',
                throttle_duration_sec=5.0)

    def _write(self, data: bytes, handshake: bool = False, step: bool = False) -> None:
        """Write a frame; before the board has answered the handshake only HELLO/CONFIG, and
        a STEP only once the board has acknowledged the configuration (its timing)."""
        with self.lock:
            ser = self.ser
            if ser is None or not self.connected or not (
                    handshake or self.handshake.established) or (
                    step and self.handshake.state != 'ready'):
                return
            try:
                ser.write(data)
            except (serial.SerialException, OSError) as exc:
                self.write_errors += 1
                self.last_error = f'write: {exc}'
                self.connected = False   # the reader thread reopens

    # ------------------------------------------------------------------ link (reader thread)
    def _open(self) -> bool:
        try:
            # pyserial raises 'Write timeout' when its timer has run out after os.write, even
            # if every byte went out: a thread descheduled for 50 ms on a busy host reopened a
            # healthy link (a CI run). So a write may take as long as the board may be silent.
            ser = serial.Serial(self.port, self.baud, timeout=0.02,
                                write_timeout=self.link_timeout)
            ser.reset_input_buffer()
        except (serial.SerialException, OSError, ValueError) as exc:
            self.last_error = f'open {self.port}: {exc}'
            return False
        self.parser.reset()
        self.clock_map.reset()
        with self.lock:
            self.ser = ser
            self.connected = True
            self.handshake.start(secrets.randbits(32), self.parser.stats.v1_frames)
        self.last_rx = time.monotonic()
        return True

    def _close(self) -> None:
        with self.lock:
            ser, self.ser = self.ser, None
            self.connected = False
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass

    def _reader(self) -> None:
        backoff = self.backoff_min
        first = True
        while not self._stop.is_set():
            if not self._open():
                self.connect_failures += 1
                if self.connect_failures == 1 or self.connect_failures % 20 == 0:
                    self.get_logger().warn(f'{self.last_error}; retrying')
                self._stop.wait(backoff)
                backoff = min(2.0 * backoff, self.backoff_max)
                continue
            backoff = self.backoff_min
            if not first:
                self.reconnects += 1
            first = False
            self.get_logger().info(f'connected to the board on {self.port}')
            self._read_until_lost()
            self._close()
            if self.refused:
                return   # the executor's next tick ends the node with the reason
            if not self._stop.is_set():
                self.get_logger().warn(f'link lost ({self.last_error}); reconnecting')
                if self.steps is None:   # lockstep: board time stands still meanwhile
                    self.fault = f'link lost ({self.last_error})'

    def _read_until_lost(self) -> None:
        ser = self.ser
        while not self._stop.is_set() and self.connected:
            with self.lock:   # here, not in the executor: configure waits for it
                hs = self.handshake.due(time.monotonic())
            if hs is not None:
                self._write(self.seq.frame(hs), handshake=True)
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError) as exc:
                self.last_error = f'read: {exc}'
                return
            now = time.monotonic()
            if not data:
                if now - self.last_rx > self.link_timeout:
                    self.last_error = f'board silent for {self.link_timeout} s'
                    return
                continue
            self.last_rx = now
            host = self.get_clock().now().nanoseconds * 1e-9
            for f in self.parser.feed(data):
                self._on_frame(f, host)
            why = self.handshake.check_peer(self.parser.stats)
            if why:
                self.refused = f'{self.port}: {why}'
                self.last_error = 'refused: ' + why
                return

    def _on_frame(self, f: p.Frame, host: float) -> None:
        msg = f.message()
        with self.lock:
            event = self.handshake.on_message(f.msg_id, msg)
        if event == 'answered':
            self.get_logger().info(f'the board speaks protocol v{msg.version} (session '
                                   f'{msg.session:08x})')
        elif event == 'rebooted':
            self.board_reboots += 1
            self.clock_map.reset()   # its clock started again from 0
            why = (f'the board restarted (new session {msg.session:08x}): its configuration '
                   'lost, configuring it again')
            self.get_logger().warn(why)
            if self.guard.armed:
                self.fault = why
            with self.lock:
                self.guard.disarm()   # at once; the executor deactivates
        elif event == 'configured':
            self.board_config = msg
            self.get_logger().info(f'board configured: {msg}')
            if self.steps is not None:
                with self.lock:   # a step is complete with ground truth if the board sends it
                    self.steps.truth = msg.ground_truth
        if not self.handshake.established:
            return   # before the board has answered (or once it is refused): nothing taken
        if isinstance(msg, p.Telemetry):
            why = telemetry_problem(msg)
            if why:
                self.bad_values += 1
                return
            if msg.status & p.STATUS_WATCHDOG and not self.board_status & p.STATUS_WATCHDOG \
                    and self.guard.armed:
                # The trip's ERROR frame may have been lost (the board sends it into the
                # silence that tripped it): its status flag says so too.
                self.fault = 'the board reports watchdog (status flag)'
            self.board_status = msg.status
            self.last_telemetry = time.monotonic()
            self.telemetry_count += 1
            if self.steps is None:
                self._publish_telemetry(msg, self._stamp(self.clock_map.update(msg.t_us, host)))
        elif isinstance(msg, p.GroundTruth) and self.steps is None:
            stamp = self.clock_map.to_host(msg.t_us)
            if self.want_truth and stamp is not None:
                self._publish_truth(msg, self._stamp(stamp))
        elif isinstance(msg, p.ErrorReport):
            key = p.ERROR_NAMES.get(msg.code, f'code_{msg.code}')
            self.board_errors[key] = self.board_errors.get(key, 0) + 1
            if msg.code in (p.ERR_WATCHDOG, p.ERR_OVERCURRENT, p.ERR_CONFIG_REJECTED):
                self.get_logger().warn(f'board reports {key}', throttle_duration_sec=1.0)
            if msg.code in (p.ERR_WATCHDOG, p.ERR_OVERCURRENT) and self.guard.armed:
                self.fault = f'the board reports {key}'
        if self.steps is not None and isinstance(msg, (p.Telemetry, p.GroundTruth)):
            with self.lock:
                kind, what = self.steps.take(msg)
            if kind == 'step':
                self._publish_step(what)
            elif kind == 'resend':
                self._write(what, step=True)   # the board waits: its answer again

    @staticmethod
    def _stamp(t: float):
        return Time(nanoseconds=int(round(t * 1e9))).to_msg()

    def _publish_step(self, step) -> None:
        """Lockstep: /clock, joint states, IMU and odometry of one board time, its stamp."""
        stamp = Time(nanoseconds=step.t_ns).to_msg()
        c = Clock()
        c.clock = stamp
        self.clock_pub.publish(c)
        self._publish_telemetry(step.telemetry, stamp)
        if step.truth is not None:
            self._publish_truth(step.truth, stamp)
        self._step_wall = time.monotonic()
        if self.steps.finished:
            self.get_logger().info(f'reached the end of the run at t = {step.t_ns / 1e9} s: '
                                   'no more answers')

    def _publish_telemetry(self, t: p.Telemetry, stamp) -> None:
        js = JointState()
        js.header.stamp = stamp
        js.name = self.names
        js.position = self.cal.joint_angles(t.hall)
        self.js_pub.publish(js)
        self.coil_pub.publish(coil_state(
            stamp, self.names, self.cal.currents(t.current_ma),
            bool(t.status & p.STATUS_COILS_ENABLED), bool(t.status & p.STATUS_WATCHDOG),
            bool(t.status & p.STATUS_OVERCURRENT)))
        if self._published % self._battery_every == 0:
            self.battery_pub.publish(battery_state(self.cal.bus_voltage(t.bus_mv), stamp))
        self._published += 1
        gx, gy, gz = self.cal.gyro(t.gyro)
        ax, ay, az = self.cal.accel(t.accel)
        imu = Imu()
        imu.header.stamp = stamp
        imu.header.frame_id = self.prefix + names.FRAME_IMU
        imu.orientation_covariance[0] = -1.0  # the MPU6050 gives no orientation
        imu.angular_velocity.x, imu.angular_velocity.y, imu.angular_velocity.z = gx, gy, gz
        imu.linear_acceleration.x = ax
        imu.linear_acceleration.y = ay
        imu.linear_acceleration.z = az
        self.imu_pub.publish(imu)

    def _publish_truth(self, g: p.GroundTruth, stamp) -> None:
        od = Odometry()
        od.header.stamp = stamp
        od.header.frame_id = self.prefix + names.FRAME_ODOM
        od.child_frame_id = self.prefix + names.FRAME_BASE
        x, y, psi = g.pose
        od.pose.pose.position.x, od.pose.pose.position.y = float(x), float(y)
        od.pose.pose.orientation.z = math.sin(0.5 * psi)
        od.pose.pose.orientation.w = math.cos(0.5 * psi)
        vx, vy, wz = g.twist
        od.twist.twist.linear.x, od.twist.twist.linear.y = float(vx), float(vy)
        od.twist.twist.angular.z = float(wz)
        self.odom_pub.publish(od)

    # ------------------------------------------------------------------ status
    def link_stats(self) -> dict:
        s = self.parser.stats
        return dict(connected=self.connected, protocol=p.VERSION,
                    handshake=self.handshake.state,
                    configured=self.handshake.state == 'ready',
                    frames=s.frames, telemetry=self.telemetry_count, bytes=s.bytes,
                    bad_crc=s.bad_crc, bad_length=s.bad_length, bad_version=s.bad_version,
                    v1_frames=s.v1_frames, unknown_id=s.unknown_id, bad_values=self.bad_values,
                    skipped_bytes=s.skipped_bytes, seq_gaps=s.seq_gaps,
                    lost_frames=s.lost_frames, seq_duplicates=s.seq_duplicates,
                    seq_stale=s.seq_stale, seq_resyncs=s.seq_resyncs, sessions=s.sessions,
                    reconnects=self.reconnects, board_reboots=self.board_reboots,
                    connect_failures=self.connect_failures, write_errors=self.write_errors,
                    commands_in=self.guard.counters.commands,
                    commands_rejected=self.guard.counters.rejected,
                    commands_limited=self.guard.counters.limited,
                    command_timeouts=self.guard.counters.timeouts,
                    frames_out=self.commands_sent, board_status=self.board_status,
                    **self._age_stats(),
                    timing=self.timing, lifecycle=self.lifecycle, armed=self.guard.armed,
                    commands_disarmed=self.guard.counters.disarmed, disarms=self.disarms,
                    rearms=self.rearms, last_fault=self.last_fault,
                    **self._lockstep_stats(),
                    **{f'board_{k}': v for k, v in self.board_errors.items()})

    def _age_stats(self) -> dict:
        """Wall time: median, p99 and worst age (ms) of the coil commands on arrival, from the
        board's sample of the joint state they answer (mapped to host time)."""
        if self.steps is not None or not self.command_ages:
            return {}
        x = np.asarray(self.command_ages, dtype=float) * 1e-6
        return dict(command_age_median_ms=round(float(np.median(x)), 3),
                    command_age_p99_ms=round(float(np.percentile(x, 99)), 3),
                    command_age_max_ms=round(float(x.max()), 3), command_age_count=x.size)

    def _lockstep_stats(self) -> dict:
        if self.steps is None:
            return {}
        c = self.steps.counters
        cur = self.steps.current
        return dict(steps=c.steps, step_repeats=c.repeats, answers=c.answers,
                    answer_resends=c.answer_resends, late_commands=c.late_commands,
                    stale_steps=c.stale_steps, started=self.steps.started,
                    board_time_s=cur.t_ns / 1e9 if cur else 0.0)

    def _publish_status(self) -> None:
        st_vals = self.link_stats()
        now = time.monotonic()
        errors = (st_vals['bad_crc'] + st_vals['bad_length'] + st_vals['bad_version']
                  + st_vals['bad_values'])
        fresh = self.connected and now - self.last_telemetry < 0.5
        if self.refused:
            level, text = DiagnosticStatus.ERROR, self.last_error
        elif self.last_fault.startswith('activate refused') and self.lifecycle == 'inactive':
            level, text = DiagnosticStatus.ERROR, self.last_fault
        elif self.lifecycle == 'unconfigured':
            level, text = DiagnosticStatus.ERROR, (
                f'unconfigured: {self.last_fault}' if self.last_fault else
                'unconfigured (port closed): configure it (tuna arm)')
        elif not self.connected:
            level, text = DiagnosticStatus.ERROR, f'disconnected: {self.last_error}'
        elif not self.handshake.established:
            level, text = DiagnosticStatus.ERROR, 'no HELLO from the board yet (handshake)'
        elif self.steps is not None and self.handshake.state != 'ready':
            level, text = DiagnosticStatus.ERROR, 'no CONFIG_ACK from the board yet (handshake)'
        elif not fresh:
            level, text = DiagnosticStatus.ERROR, 'no telemetry'
        elif errors > self._prev_errors or self.board_status & p.STATUS_WATCHDOG:
            level, text = DiagnosticStatus.WARN, 'link errors' if errors > self._prev_errors \
                else 'board watchdog tripped'
        elif self.lifecycle != 'active':
            level, text = DiagnosticStatus.WARN, f'disarmed: {self.disarm_reason}'
        else:
            level, text = DiagnosticStatus.OK, 'link up, armed'
        self._prev_errors = errors
        if self.steps is not None and self.steps.current is not None:
            stamp = Time(nanoseconds=self.steps.current.t_ns).to_msg()   # board time
        else:
            stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(status_array(
            stamp,
            f'{self.get_namespace().rstrip("/")}/{self.get_name()}', text, st_vals,
            level=level, hardware_id=self.port))

    def close(self) -> None:
        """Coils off, then stop the reader (Ctrl-C in any lifecycle state)."""
        self._coils_off()
        self._stop_reader()


def main(args=None) -> int:
    return run(HBridgeNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
