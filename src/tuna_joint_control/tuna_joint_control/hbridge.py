"""ROS-free core of the H-bridge bridge: calibration of the raw telemetry and the command guard.

Calibration (SI units, radians):
    theta_i = direction_i * (hall_i - zero_i) * 2 pi / 4096                       (rad)
    omega   = gyro_lsb * gyro_raw - gyro_bias                                     (rad/s)
    a       = accel_lsb * accel_raw - accel_bias                                  (m/s^2)
    i_k     = CURRENT_LSB * current_raw (A), V_bus = BUS_LSB * bus_raw (V)   (1 mA, 1 mV)

Handshake (explicit times, s): on each connection HELLO until the board answers with its
HELLO, then CONFIG until CONFIG_ACK; a board that speaks protocol v1 is refused, and so is a
board whose timing (the CONFIG_ACK's lockstep flag) is not the bridge's.

Lockstep (:class:`Lockstep`, board times): each board time's step (telemetry, and ground
truth when configured) published once, complete and in order; the joints' coil commands
stamped with it gathered into one STEP answer; a step the board sends again answered by the
same STEP frame again.

Command guard (explicit times, s): per joint the latest coil command; a non-finite voltage is
refused (that joint off, counted), a voltage beyond max_voltage is limited (counted); a joint
whose last command is older than timeout_s is off. The frame to send always satisfies
|V| <= max_voltage and carries enable only for fresh, enabled, finite commands, and only while
the guard is armed (the bridge's lifecycle state active): a disarmed guard sends every coil
off at 0 V whatever it is told, and forgets the commands it had when it is disarmed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Sequence, Tuple

from . import protocol as p

from tuna_common.constants import GRAVITY
GYRO_LSB = p.GYRO_LSB_DPS * math.pi / 180.0   # rad/s per count (MPU6050 +-500 dps)
ACCEL_LSB = p.ACCEL_LSB_G * GRAVITY            # m/s^2 per count (MPU6050 +-2 g)
# The bridge's timing: realtime (the fish; wall time, board stamps mapped to host time) or
# lockstep (a board on simulated time, the emulator's --timing lockstep; /clock from it).
TIMINGS = ('realtime', 'lockstep')
DEFAULT_TIMING = 'realtime'
# A bridge started alone stays disarmed after a fault until armed again (tuna run's config
# arms it again by default: rearm_after_fault).
REARM_AFTER_FAULT = False


@dataclass
class Calibration:
    """Raw counts -> SI. hall_zero: count of the straight joint; direction: +1 or -1."""

    hall_zero: Sequence[int] = (p.HALL_ZERO,) * p.N_JOINTS
    direction: Sequence[float] = (1.0,) * p.N_JOINTS
    gyro_lsb: float = GYRO_LSB
    accel_lsb: float = ACCEL_LSB
    gyro_bias: Sequence[float] = (0.0, 0.0, 0.0)
    accel_bias: Sequence[float] = (0.0, 0.0, 0.0)

    def problems(self) -> List[str]:
        out = []
        if len(self.hall_zero) != p.N_JOINTS or not all(
                0 <= z < p.HALL_COUNTS for z in self.hall_zero):
            out.append(f'hall_zero_counts needs {p.N_JOINTS} counts in [0, {p.HALL_COUNTS})')
        if len(self.direction) != p.N_JOINTS or \
                not all(d in (1.0, -1.0) for d in self.direction):
            out.append(f'joint_direction needs {p.N_JOINTS} values, each +1 or -1')
        for name in ('gyro_lsb', 'accel_lsb'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                out.append(f'{name} must be a positive number')
        for name in ('gyro_bias', 'accel_bias'):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                out.append(f'{name} needs 3 finite values (x, y, z)')
        return out

    def joint_angles(self, hall: Sequence[int]) -> List[float]:
        """rad; the difference is wrapped to one turn so a zero near 0 or 4095 works."""
        res = 2.0 * math.pi / p.HALL_COUNTS
        out = []
        for h, z, d in zip(hall, self.hall_zero, self.direction):
            c = (h - z + p.HALL_COUNTS // 2) % p.HALL_COUNTS - p.HALL_COUNTS // 2
            out.append(d * c * res)
        return out

    def gyro(self, raw: Sequence[int]) -> Tuple[float, float, float]:
        return tuple(self.gyro_lsb * r - b for r, b in zip(raw, self.gyro_bias))

    def accel(self, raw: Sequence[int]) -> Tuple[float, float, float]:
        return tuple(self.accel_lsb * r - b for r, b in zip(raw, self.accel_bias))

    @staticmethod
    def currents(raw_ma: Sequence[int]) -> List[float]:
        """Coil currents (A) from the board's counts."""
        return [p.CURRENT_LSB * r for r in raw_ma]

    @staticmethod
    def bus_voltage(raw_mv: int) -> float:
        """Bus voltage (V) from the board's count."""
        return p.BUS_LSB * raw_mv


def telemetry_problem(t: p.Telemetry) -> Optional[str]:
    """Why a CRC-valid telemetry frame still cannot be true (None if plausible)."""
    if any(h >= p.HALL_COUNTS for h in t.hall):
        return 'Hall count beyond 12 bits'
    return None


@dataclass
class _Joint:
    voltage: float = 0.0
    enable: bool = False
    drive_mode: int = 0
    t: Optional[float] = None


@dataclass
class GuardCounters:
    commands: int = 0
    rejected: int = 0      # non-finite voltage or bad drive mode
    limited: int = 0       # |V| > max_voltage, saturated
    timeouts: int = 0      # joints switched off for want of commands
    disarmed: int = 0      # commands taken while disarmed (sent as off)


@dataclass
class CommandGuard:
    """The last word on what goes to the coils."""

    max_voltage: float
    timeout_s: float = 0.1
    n: int = p.N_JOINTS
    armed: bool = False
    counters: GuardCounters = field(default_factory=GuardCounters)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_voltage) and 0 <= self.max_voltage
                <= p.MAX_VOLTAGE_WIRE):
            raise ValueError(f'max_voltage must be in [0, {p.MAX_VOLTAGE_WIRE}] V')
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError('timeout_s must be positive')
        self._joints = [_Joint() for _ in range(self.n)]
        self._timed_out = [False] * self.n

    def update(self, joint: int, voltage: float, enable: bool, drive_mode: int,
               now: float) -> Optional[str]:
        """Take a command for joint (1-based) at time now (s); returns 'rejected',
        'limited' or None."""
        j = self._joints[joint - 1]
        self.counters.commands += 1
        event = None
        if not math.isfinite(voltage) or drive_mode not in (0, 1):
            self.counters.rejected += 1
            j.voltage, j.enable, event = 0.0, False, 'rejected'
        else:
            if abs(voltage) > self.max_voltage:
                self.counters.limited += 1
                voltage = math.copysign(self.max_voltage, voltage)
                event = 'limited'
            j.voltage, j.enable, j.drive_mode = float(voltage), bool(enable), drive_mode
        j.t = now
        self._timed_out[joint - 1] = False
        if not self.armed:
            self.counters.disarmed += 1
        return event

    def arm(self) -> None:
        """From now on fresh, enabled commands reach the coils."""
        self.armed = True

    def disarm(self) -> None:
        """Every coil off from now on; the commands taken so far are forgotten."""
        self.armed = False
        self._joints = [_Joint() for _ in range(self.n)]
        self._timed_out = [False] * self.n

    def fresh(self, joint: int, now: float) -> bool:
        j = self._joints[joint - 1]
        return j.t is not None and now - j.t < self.timeout_s

    def any_enabled(self, now: float) -> bool:
        return self.armed and any(j.enable and self.fresh(i + 1, now)
                                  for i, j in enumerate(self._joints))

    def check_timeouts(self, now: float) -> bool:
        """True when a joint has just gone stale (a disabling frame should go out now)."""
        changed = False
        for i, j in enumerate(self._joints):
            if j.enable and not self.fresh(i + 1, now) and not self._timed_out[i]:
                self._timed_out[i] = True
                self.counters.timeouts += 1
                changed = True
        return changed

    def output(self, now: float) -> p.CoilCommand:
        """The command frame content at time now: stale or disabled joints at 0 V, off."""
        volts, enable, modes = [], [], []
        for i, j in enumerate(self._joints):
            on = self.armed and j.enable and self.fresh(i + 1, now)
            volts.append(j.voltage if on else 0.0)
            enable.append(on)
            if on:
                modes.append(j.drive_mode)
        return p.CoilCommand(tuple(volts), tuple(enable), max(modes) if modes else 0)


# The lifecycle states a bridge can be asked to reach by itself at start (initial_state).
INITIAL_STATES = ('unconfigured', 'inactive', 'active')


class Arming:
    """The bridge's own lifecycle decisions (a manager, the launcher or ``tuna arm``, takes
    every other transition). Times are the caller's monotonic seconds.

    - A fault while active disarms: :meth:`fault` says whether to deactivate. With ``rearm``,
      :meth:`next` then asks for 'activate' once the node is inactive, ``rearm_delay`` s after
      the fault, with the board ready. A disarm on request (:meth:`cleared`) is not undone.
    - ``goal`` (the node's initial_state): 'configure' while unconfigured (again ``backoff``
      s after a failed one), then 'activate' once inactive and ready; dropped once reached,
      after which a manager decides.
    """

    def __init__(self, goal: str, rearm: bool, rearm_delay: float, backoff: float) -> None:
        if goal not in INITIAL_STATES:
            raise ValueError(f'initial state {goal!r}: one of {", ".join(INITIAL_STATES)}')
        self.goal = None if goal == 'unconfigured' else goal
        self.rearm, self.rearm_delay, self.backoff = rearm, rearm_delay, backoff
        self.fault_at: Optional[float] = None   # the disarm a re-arm is pending for
        self.configure_at = 0.0

    def fault(self, state: str, now: float) -> bool:
        """A fault at ``now``: True if the node is armed and must disarm."""
        if state != 'active':
            return False
        self.fault_at = now if self.rearm else None
        return True

    def cleared(self) -> None:
        """Armed, or disarmed on request: no re-arm pending."""
        self.fault_at = None

    def next(self, state: str, now: float, ready: bool) -> Optional[Tuple[str, str]]:
        """The transition to take now and why ('rearm' or 'initial'), or None."""
        if self.goal is not None and state == self.goal:
            self.goal = None
        if (self.fault_at is not None and state == 'inactive' and ready
                and now - self.fault_at >= self.rearm_delay):
            return 'activate', 'rearm'
        if self.goal is not None and state == 'unconfigured' and now >= self.configure_at:
            return 'configure', 'initial'
        if self.goal == 'active' and state == 'inactive' and ready:
            return 'activate', 'initial'
        return None

    def failed(self, transition: str, now: float) -> None:
        """A transition :meth:`next` asked for failed: a configure waits ``backoff`` s."""
        if transition == 'configure':
            self.configure_at = now + self.backoff


V1_FRAMES_TO_REFUSE = 3   # valid v1 frames in one connection that identify a v1 board


class PeerRefused(ValueError):
    """The board on the link speaks another protocol version: nothing is sent to it."""


class Handshake:
    """The host's side of the version handshake on one connection (docs/protocol.md).

    States: ``hello`` (only HELLO goes out, every ``retry_s``), ``config`` (the board answered
    with a HELLO of this version: commands and heartbeats may go out, telemetry is taken,
    CONFIG goes out every ``retry_s``), ``ready`` (CONFIG acknowledged) and ``refused`` (the
    board speaks another version; ``refusal`` says why, in one line).
    """

    def __init__(self, config: p.Config, retry_s: float = 0.5) -> None:
        if not (math.isfinite(retry_s) and retry_s > 0):
            raise ValueError('retry_s must be positive')
        self.config = config
        self.retry_s = retry_s
        self.state = 'hello'
        self.session = 0
        self.refusal: Optional[str] = None
        self.board_session: Optional[int] = None
        self._v1_base = 0
        self._last_tx: Optional[float] = None

    def start(self, session: int, v1_frames: int = 0) -> None:
        """A new connection. session: this host's HELLO session (uint32, drawn at random);
        v1_frames: the parser's v1_frames count now (only later ones count against the
        board)."""
        self.state = 'hello'
        self.session = session & 0xFFFFFFFF
        self.refusal = None
        self.board_session = None
        self._v1_base = v1_frames
        self._last_tx = None

    @property
    def established(self) -> bool:
        """The board answered in this protocol version: frames other than HELLO may flow."""
        return self.state in ('config', 'ready')

    def due(self, now: float) -> Optional[p.Message]:
        """The handshake message to send at ``now``, if any (HELLO, then CONFIG)."""
        if self.state not in ('hello', 'config'):
            return None
        if self._last_tx is not None and now - self._last_tx < self.retry_s:
            return None
        self._last_tx = now
        if self.state == 'hello':
            return p.Hello(self.session, p.ROLE_HOST)
        return self.config

    def on_message(self, msg_id: int, msg: p.Message) -> Optional[str]:
        """Take a delivered message; returns 'answered', 'configured', 'refused', 'rebooted'
        (a board HELLO of another session once answered: the board restarted, CONFIG again)
        or None."""
        if self.state == 'refused':
            return None
        if isinstance(msg, p.Hello) and msg.role == p.ROLE_BOARD:
            if msg.version != p.VERSION:
                return self._refuse(f'the board announces serial protocol v{msg.version}')
            rebooted = self.board_session is not None and msg.session != self.board_session
            self.board_session = msg.session
            if self.state == 'hello':
                self.state = 'config'
                self._last_tx = None   # CONFIG at once
                return 'answered'
            if rebooted:
                # The board restarted on this connection (a new session): it lost its
                # configuration, so CONFIG again at once.
                self.state = 'config'
                self._last_tx = None
                return 'rebooted'
        elif msg_id == p.MSG_CONFIG_ACK and self.state == 'config':
            if msg.lockstep != self.config.lockstep:
                return self._refuse_timing(msg.lockstep)
            self.state = 'ready'
            return 'configured'
        return None

    def check_peer(self, stats: p.LinkStats) -> Optional[str]:
        """The refusal (one line) once the parser has seen V1_FRAMES_TO_REFUSE valid v1
        frames on this connection; None while the board may be of this version."""
        if self.state != 'refused' and \
                stats.v1_frames - self._v1_base >= V1_FRAMES_TO_REFUSE:
            self._refuse(f'the board speaks serial protocol v{p.V1_VERSION}')
        return self.refusal

    def _refuse(self, what: str) -> str:
        self.state = 'refused'
        self.refusal = (f'{what}, this bridge v{p.VERSION}: refused, no coil command sent '
                        f'(the board needs protocol v{p.VERSION} firmware; docs/protocol.md)')
        return 'refused'

    def _refuse_timing(self, board_lockstep: bool) -> str:
        if board_lockstep:
            what = ('the board runs in lockstep (an emulator with --timing lockstep), this '
                    'bridge on real time: refused (run the bridge with timing lockstep: '
                    'tuna run --timing lockstep)')
        else:
            what = ('the board runs on real time, this bridge in lockstep: refused (lockstep '
                    'needs a board in lockstep, tuna emulator --timing lockstep; the fish '
                    'runs on real time)')
        self.state = 'refused'
        self.refusal = what
        return 'refused'


@dataclass
class LockstepStep:
    """One step of a lockstep board: board time (integer ns, unwrapped) and its frames."""

    t_ns: int
    telemetry: p.Telemetry
    truth: Optional[p.GroundTruth]


@dataclass
class LockstepCounters:
    steps: int = 0            # steps published
    repeats: int = 0          # the board sent the step published last again (it waits)
    answers: int = 0          # STEP frames sent
    answer_resends: int = 0   # STEP frames sent again, for a repeated step
    late_commands: int = 0    # coil commands for another step than the one waiting
    stale_steps: int = 0      # telemetry from before the step published last (board restart)


class Lockstep:
    """The host's side of lockstep (docs/protocol.md, *Lockstep*), on board time.

    Steps: :meth:`take` gets the board's TELEMETRY and GROUND_TRUTH frames; a board time is
    published once, when its step is complete (its telemetry, and its ground truth if
    ``truth``), and never before :meth:`start` (until then the step is held). Answers:
    :meth:`command` takes each joint's coil command stamped with the step's time (through the
    guard, at board time) and returns the STEP for the step once all ``n`` are in; the node
    sends it and hands the frame to :meth:`sent`. When the board sends the step published last
    again (it waits: the answer or the step was lost), :meth:`take` returns that frame to send
    again, byte for byte. From board time ``duration_ns`` on (if > 0) no step is answered.
    """

    def __init__(self, guard: CommandGuard, truth: bool, duration_ns: int = 0,
                 autostart: bool = True) -> None:
        if duration_ns < 0:
            raise ValueError('duration_ns must not be negative')
        self.guard = guard
        self.n = guard.n
        self.truth = truth
        self.duration_ns = duration_ns
        self.started = autostart
        self.finished = False
        self.counters = LockstepCounters()
        self.clock = p.ClockMap()
        self.current: Optional[LockstepStep] = None   # the step published last
        self._held: Optional[LockstepStep] = None
        self._partial: Dict[int, Dict[str, p.Message]] = {}
        self._joints: set = set()
        self._answer: Optional[bytes] = None

    @property
    def held(self) -> Optional[LockstepStep]:
        """The complete step waiting for :meth:`start`."""
        return self._held

    def start(self) -> Optional[LockstepStep]:
        """Start publishing; returns the held step to publish now, if any."""
        self.started = True
        step, self._held = self._held, None
        if step is not None:
            self._publish(step)
        return step

    def take(self, msg: p.Message) -> Tuple[Optional[str], object]:
        """A TELEMETRY or GROUND_TRUTH frame of the board: ('step', LockstepStep) to publish,
        ('resend', frame bytes) to send again, ('held', step), or (None, None)."""
        t_ns = self.clock.board_us(msg.t_us) * 1000
        cur = self.current.t_ns if self.current is not None else None
        if cur is not None and t_ns <= cur:
            if t_ns < cur:
                self.counters.stale_steps += isinstance(msg, p.Telemetry)
                return None, None
            if not isinstance(msg, p.Telemetry):
                return None, None
            self.counters.repeats += 1
            if self._answer is not None:
                self.counters.answer_resends += 1
                return 'resend', self._answer
            return None, None
        parts = self._partial.setdefault(t_ns, {})
        parts['truth' if isinstance(msg, p.GroundTruth) else 'telemetry'] = msg
        if 'telemetry' not in parts or (self.truth and 'truth' not in parts):
            return None, None
        for k in [k for k in self._partial if k <= t_ns]:
            del self._partial[k]
        step = LockstepStep(t_ns, parts['telemetry'], parts.get('truth'))
        if not self.started:
            self._held = step
            return 'held', step
        self._publish(step)
        return 'step', step

    def _publish(self, step: LockstepStep) -> None:
        self.current = step
        self._joints = set()
        self._answer = None
        self.counters.steps += 1
        if self.duration_ns > 0 and step.t_ns >= self.duration_ns:
            self.finished = True

    def command(self, joint: int, stamp_ns: int, voltage: float, enable: bool,
                drive_mode: int) -> Tuple[Optional[p.StepCommand], Optional[str]]:
        """A joint's coil command stamped stamp_ns: (the STEP to send, once all joints of the
        waiting step are in, else None; the guard's event: 'rejected', 'limited' or None)."""
        cur = self.current
        if cur is None or stamp_ns != cur.t_ns or self._answer is not None:
            self.counters.late_commands += 1
            return None, None
        now = cur.t_ns * 1e-9
        event = self.guard.update(joint, voltage, enable, drive_mode, now)
        self._joints.add(joint)
        if len(self._joints) < self.n or self.finished:
            return None, event
        return p.StepCommand(cur.telemetry.t_us, self.guard.output(now)), event

    def sent(self, frame: bytes) -> None:
        """The STEP frame sent for the waiting step (sent again on a repeat)."""
        self._answer = frame
        self.counters.answers += 1

    def missing(self) -> List[int]:
        """Joints (1-based) whose command for the waiting step has not come."""
        if self.current is None or self._answer is not None or self.finished:
            return []
        return [j for j in range(1, self.n + 1) if j not in self._joints]
