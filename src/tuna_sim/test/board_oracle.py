"""A TEST ORACLE, not the emulator's board: the board's logic written once more in Python
(protocol, watchdog, limits, lockstep), as the emulator ran it before the firmware core took
over (tuna_sim.board.Board is the firmware's C core with the fish behind it). It stays only
so that test_firmware_board.py can cross-check the core against an independent reading of
docs/protocol.md, byte for byte over the same fish; nothing outside the tests imports it.

Its behaviour (the protocol version of tuna_joint_control.protocol, docs/protocol.md):
- HELLO at boot (board time 0) and in answer to each HELLO of the host, with the board's
  session id (drawn at random unless given);
- the host's frames pass the sequence rules of the protocol's parser: a duplicate or stale
  coil command is never applied;
- coil command: per-joint voltage (saturated to ``max_voltage``, flag VOLTAGE_LIMITED),
  enable, drive mode; applied from the next tick;
- watchdog: no coil command for ``watchdog_s`` (default 0.1 s) -> every coil off, flag
  WATCHDOG, one ERROR frame; the next command re-arms it; the flag stays on the next
  telemetry sent even if a command re-armed it meanwhile (the ERROR may have been lost in
  the silence that tripped it);
- frozen (``frozen = True``: the firmware stalls): the fish and the independent watchdog go
  on, nothing is read, no telemetry or heartbeat is produced;
- overcurrent: |i| > ``max_current`` -> that bridge off for the tick, flag OVERCURRENT;
- telemetry at ``telemetry_hz`` (default 100 Hz), stamped with the board clock (uint32 us);
  GROUND_TRUTH after each telemetry when the host asked for it (emulator extension);
- heartbeat at 10 Hz of board time; CONFIG answered by CONFIG_ACK (or ERROR
  config_rejected), whose lockstep flag is the board's timing whatever the host asked;
- corrupt frames are counted; an ERROR frame per error kind at most every 0.1 s (a valid
  frame of protocol v1 counts as bad_version);
- board time starts at 0 at the board's boot: a Board made over a running simulator (a reset
  of the emulator) has its clock from ``t0`` = the simulator's time then (``t = sim.t - t0``);
- brown-out (:meth:`Board.brownout`): the bus sags to V for S s of board time; the bridges
  cannot put out more than the bus (|V_applied| <= V_bus, the physics feels it) and the
  telemetry's bus voltage reports it.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
from typing import Callable, Optional, Tuple

import numpy as np
from tuna_joint_control import protocol as p

from tuna_common.constants import GRAVITY
from tuna_sim.board import BoardCounters, TIMINGS, WatchdogTrip, _sat16, _ticks
from tuna_sim.simulator import FishSimulator

HEARTBEAT_PERIOD_S = 0.1
ERROR_HOLDOFF_S = 0.1
_DEG = math.pi / 180.0


class PythonBoardOracle:
    """The test oracle's board around a FishSimulator (em joints); Board's interface."""

    core = 'python oracle'

    def __init__(self, sim: FishSimulator, bus_voltage: float, ground_truth: bool = True,
                 config: Optional[p.Config] = None,
                 on_telemetry: Optional[Callable[[p.Telemetry], None]] = None,
                 session: Optional[int] = None, timing: str = 'realtime',
                 command_delay: float = 0.0) -> None:
        if sim.joint_mode != 'em':
            raise ValueError('the board drives coils: the simulator needs em joints')
        if sim.n != p.N_JOINTS:
            raise ValueError(f'the board has {p.N_JOINTS} bridges, the simulator {sim.n}')
        if timing not in TIMINGS:
            raise ValueError(f'timing must be one of {", ".join(TIMINGS)}, got {timing!r}')
        self.timing = timing
        self.lockstep = timing == 'lockstep'
        self.sim = sim
        self._delay_ticks = _ticks(command_delay, sim.dt)
        if self._delay_ticks is None:
            raise ValueError('command_delay must be a non-negative multiple of dt')
        self.command_delay = self._delay_ticks * sim.dt
        self.bus_voltage = float(bus_voltage)
        self.t0 = sim.t   # board time 0: the boot
        self._sag: Optional[Tuple[float, float]] = None   # brown-out: (volts, end board time)
        self.frozen = False   # the firmware stalls: physics and the watchdog only
        self.brownouts = 0
        self.has_ground_truth = ground_truth
        self.config = dataclasses.replace(
            config or p.Config(max_voltage=min(bus_voltage, p.MAX_VOLTAGE_WIRE)),
            lockstep=self.lockstep)
        why = self._lockstep_problem(self.config)
        if why:
            raise ValueError(why)
        self.configured = False
        self.on_telemetry = on_telemetry
        self.session = secrets.randbits(32) if session is None else session & 0xFFFFFFFF
        self.hellos = 0   # HELLOs of the host answered
        self._booted = False
        self.parser = p.FrameParser()
        self.seq = p.Sequencer()
        self.counters = BoardCounters()
        self._out = bytearray()
        self._volts = np.zeros(p.N_JOINTS)       # commanded (after saturation), V
        self._enable = np.zeros(p.N_JOINTS, dtype=bool)
        self._mode = 0
        self.applied = np.zeros(p.N_JOINTS)       # bridge voltages of the last tick, V
        self._last_cmd_t: Optional[float] = None
        self._last_tel_t: Optional[float] = None
        self._last_cmd_seq = 0
        self._tripped = False
        self._status_sticky = 0
        self._next_telemetry_k = 0
        self._next_heartbeat_t = 0.0
        self._error_t: dict = {}
        self._rx_seen = {code: 0 for code in _RX_ERRORS}
        # Lockstep: the telemetry (and ground truth) sent last, until its answer comes.
        self._pending: Optional[Tuple[p.Telemetry, Optional[p.GroundTruth]]] = None

    # ------------------------------------------------------------------ host side
    @property
    def t(self) -> float:
        """Board time (s)."""
        return self.sim.t - self.t0

    def t_us(self) -> int:
        return int(round(self.t * 1e6)) & 0xFFFFFFFF

    @property
    def bus_now(self) -> float:
        """The bus voltage now (V): the supply, or the sagged level during a brown-out."""
        return self._sag[0] if self._sag is not None else self.bus_voltage

    def brownout(self, volts: float, seconds: float) -> None:
        """The bus sags to ``volts`` (V, in [0, the supply]) for ``seconds`` of board time."""
        if not (math.isfinite(volts) and 0.0 <= volts <= self.bus_voltage):
            raise ValueError(f'brown-out voltage must be in [0, {self.bus_voltage}] V, '
                             f'got {volts}')
        if not (math.isfinite(seconds) and 0.0 < seconds <= 60.0):
            raise ValueError(f'brown-out seconds must be in (0, 60], got {seconds}')
        self._sag = (float(volts), self.t + seconds)
        self.brownouts += 1

    def receive(self, data: bytes) -> None:
        """Bytes from the host, handled at the current board time."""
        for f in self.parser.feed(data):
            self._handle(f)
        self._report_rx_errors()

    def _report_rx_errors(self) -> None:
        """RX_ERRORS and an ERROR per kind for the frames the parser dropped so far (in
        lockstep also right before an answer's period runs, as the core reports them)."""
        s = self.parser.stats
        for code, counters in _RX_ERRORS.items():
            n = sum(getattr(s, c) for c in counters)
            if n > self._rx_seen[code]:
                self._rx_seen[code] = n
                self._status_sticky |= p.STATUS_RX_ERRORS
                self._error(code, 0, n)

    def take_output(self) -> bytes:
        """Bytes for the host produced since the last call."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def _send(self, msg: p.Message, msg_id: Optional[int] = None) -> None:
        self._out += self.seq.frame(msg, msg_id)

    def _error(self, code: int, seq: int, count: int) -> None:
        last = self._error_t.get(code)
        if last is not None and self.t - last < ERROR_HOLDOFF_S:
            return
        self._error_t[code] = self.t
        self._send(p.ErrorReport(code, seq, min(count, 0xFFFF)))

    def _handle(self, f: p.Frame) -> None:
        msg = f.message()
        if isinstance(msg, p.Hello):
            if msg.role == p.ROLE_HOST:
                self.hellos += 1
                self._send(p.Hello(self.session, p.ROLE_BOARD))
        elif isinstance(msg, p.CoilCommand):
            self._apply_command(msg, f.seq)
        elif isinstance(msg, p.StepCommand):
            if self.lockstep:
                self._step(msg, f.seq)
            else:
                self._apply_command(msg.command, f.seq)   # a real-time board: a command
        elif isinstance(msg, p.Config) and f.msg_id == p.MSG_CONFIG:
            problems = msg.problems()
            why = self._lockstep_problem(msg)
            if problems or why:
                self.counters.configs_rejected += 1
                self._error(p.ERR_CONFIG_REJECTED, f.seq, self.counters.configs_rejected)
                return
            if not self.has_ground_truth:
                msg.ground_truth = False
            msg.lockstep = self.lockstep   # the acknowledgement says what is in force
            self.config = msg
            self.configured = True
            # Restart the telemetry grid at the new rate from the next grid point.
            self._next_telemetry_k = int(math.floor(
                (self.t + 0.5 * self.sim.dt) * msg.telemetry_hz)) + 1
            self.counters.configs += 1
            self._send(msg, p.MSG_CONFIG_ACK)
            if self.waiting:
                self.resend()   # the host is configured: it takes the waiting step now
        # Heartbeats from the host prove the link only; they do not feed the watchdog.

    def _lockstep_problem(self, cfg: p.Config) -> str:
        """Why a lockstep board cannot run a configuration ('' if it can)."""
        if not self.lockstep:
            return ''
        n = _ticks(1.0 / cfg.telemetry_hz, self.sim.dt)
        if n is None or n < 1:
            return (f'lockstep: the telemetry period 1/{cfg.telemetry_hz} s must be a whole '
                    f'number of ticks of {self.sim.dt} s')
        if self._delay_ticks > n:
            return (f'lockstep: the command delay {self.command_delay} s exceeds the telemetry '
                    f'period 1/{cfg.telemetry_hz} s')
        return ''

    # ------------------------------------------------------------------ lockstep
    @property
    def waiting(self) -> bool:
        """Lockstep: a telemetry has been sent and its answer not yet taken."""
        return self._pending is not None

    def resend(self) -> None:
        """Lockstep: send the waiting telemetry (and its ground truth) again, new sequence
        numbers, the status flags of now; the sample itself is not taken again."""
        if self._pending is None:
            return
        tel, truth = self._pending
        self._send(dataclasses.replace(tel, status=self.status_flags(),
                                       last_cmd_seq=self._last_cmd_seq))
        self._status_sticky = 0
        if truth is not None and self.config.ground_truth:
            self._send(truth)
        self.counters.resends += 1

    def _step(self, msg: p.StepCommand, seq: int) -> None:
        """Lockstep: the answer to the waiting telemetry runs one period; any other is
        stale."""
        if self._pending is None or msg.t_us != self._pending[0].t_us:
            self.counters.stale_steps += 1
            return
        self._pending = None
        self._report_rx_errors()
        n = _ticks(1.0 / self.config.telemetry_hz, self.sim.dt)
        for _ in range(self._delay_ticks):
            self.tick()
        self._apply_command(msg.command, seq)
        for _ in range(n - self._delay_ticks):
            self.tick()
        self.counters.steps += 1
        self._send_telemetry()

    def _apply_command(self, cmd: p.CoilCommand, seq: int) -> None:
        self.counters.commands += 1
        lim = min(self.config.max_voltage, self.bus_voltage)
        v = np.asarray(cmd.volts, dtype=float)
        if np.any(np.abs(v) > lim):
            self.counters.voltage_limited += 1
            self._status_sticky |= p.STATUS_VOLTAGE_LIMITED
            v = np.clip(v, -lim, lim)
        self._volts = v
        self._enable = np.array(cmd.enable, dtype=bool)
        self._mode = cmd.drive_mode
        self._last_cmd_t = self.t
        self._last_cmd_seq = seq
        self._tripped = False
        if self._last_tel_t is not None and len(self.counters.command_latency) < 100_000:
            self.counters.command_latency.append(self.t - self._last_tel_t)

    # ------------------------------------------------------------------ time
    def boot(self) -> None:
        """Power on: the HELLO and the sample of board time 0 (once)."""
        if self._booted:
            return
        self._booted = True
        self._send(p.Hello(self.session, p.ROLE_BOARD))   # the boot announcement
        if self.lockstep:
            self._send_telemetry()   # then wait for its answer
        elif self._next_telemetry_k == 0:
            self._emit()  # the sample of board time 0

    def advance_to(self, t: float) -> int:
        """Real time: run ticks until board time reaches ``t`` (s); returns the number of
        ticks."""
        if self.lockstep:
            raise RuntimeError('a lockstep board advances on the host\'s answers only')
        n = 0
        dt = self.sim.dt
        self.boot()
        while self.t + 0.5 * dt <= t:
            self.tick()
            n += 1
        return n

    def tick(self) -> None:
        """One integration step: watchdog, limits, physics, then what is due to send."""
        dt = self.sim.dt
        self._watchdog()
        if self._sag is not None and self.t + 1e-9 >= self._sag[1]:
            self._sag = None
        bus = self.bus_now
        volts = np.clip(np.where(self._enable, self._volts, 0.0), -bus, bus)
        cur = self.sim.currents()
        over = np.abs(cur) > self.config.max_current
        if np.any(over):
            self.counters.overcurrent_ticks += 1
            self._status_sticky |= p.STATUS_OVERCURRENT
            volts = np.where(over, 0.0, volts)
            self._error(p.ERR_OVERCURRENT, 0, self.counters.overcurrent_ticks)
        self.applied = volts
        self.sim.step(dt, voltages=volts, drive_mode=p_mode_name(self._mode))
        if not self.frozen:
            self._emit()

    def _watchdog(self) -> None:
        if self._tripped or self._last_cmd_t is None or not self._enable.any():
            return
        timeout = self.config.watchdog_ms * 1e-3
        if self.t - self._last_cmd_t >= timeout - 1e-9:
            self._tripped = True
            self._status_sticky |= p.STATUS_WATCHDOG
            self._enable[:] = False
            self._volts[:] = 0.0
            self.counters.trips.append(WatchdogTrip(self._last_cmd_t, self.t))
            self._send(p.ErrorReport(p.ERR_WATCHDOG, self._last_cmd_seq,
                                     min(len(self.counters.trips), 0xFFFF)))

    def coils_enabled(self) -> bool:
        return bool(self._enable.any()) and not self._tripped

    def _emit(self) -> None:
        # Telemetry on a grid of the telemetry period from board time 0 (no drift): the
        # first tick at or after each grid point (lockstep: sent by the step itself).
        period = 1.0 / self.config.telemetry_hz
        k = int(math.floor((self.t + 0.5 * self.sim.dt) / period))
        if k >= self._next_telemetry_k and not self.lockstep:
            self._next_telemetry_k = k + 1
            self._send_telemetry()
        if self.t + 1e-9 >= self._next_heartbeat_t:
            self._next_heartbeat_t = self.t + HEARTBEAT_PERIOD_S
            state = 2 if self._tripped else (1 if self.coils_enabled() else 0)
            self._send(p.Heartbeat(self.t_us(), state))

    def status_flags(self) -> int:
        s = self._status_sticky
        if self.coils_enabled():
            s |= p.STATUS_COILS_ENABLED
        if self._tripped:
            s |= p.STATUS_WATCHDOG
        if self.configured:
            s |= p.STATUS_CONFIGURED
        return s

    def _send_telemetry(self) -> None:
        tel, truth = self.sample()
        self._status_sticky = 0  # sticky flags cover one telemetry period
        self._send(tel)
        self._last_tel_t = self.t
        self.counters.telemetry_sent += 1
        if self.on_telemetry is not None:
            self.on_telemetry(tel)
        if truth is not None:
            self._send(truth)
        if self.lockstep:
            self._pending = (tel, truth)

    def sample(self) -> Tuple[p.Telemetry, Optional[p.GroundTruth]]:
        """Raw telemetry (and ground truth if asked for) at the current state."""
        r = self.sim.read_sensors()
        res = 2.0 * math.pi / p.HALL_COUNTS
        hall = tuple(int(round(a / res) + p.HALL_ZERO) % p.HALL_COUNTS for a in r.joint_angles)
        gz = _sat16(r.gyro_z / _DEG / p.GYRO_LSB_DPS)
        ax = _sat16(r.accel[0] / GRAVITY / p.ACCEL_LSB_G)
        ay = _sat16(r.accel[1] / GRAVITY / p.ACCEL_LSB_G)
        az = _sat16(1.0 / p.ACCEL_LSB_G)
        cur = tuple(_sat16(i / p.CURRENT_LSB) for i in self.sim.currents())
        t_us = self.t_us()
        tel = p.Telemetry(t_us, hall, (0, 0, gz), (ax, ay, az), cur,
                          int(round(self.bus_now / p.BUS_LSB)) & 0xFFFF,
                          self.status_flags(), self._last_cmd_seq)
        truth = None
        if self.config.ground_truth and self.has_ground_truth:
            truth = p.GroundTruth(t_us, tuple(float(v) for v in r.odom_pose),
                                  tuple(float(v) for v in r.odom_twist))
        return tel, truth


# Error code -> the parser counters it reports (all frames the board could not use).
_RX_ERRORS = {p.ERR_BAD_CRC: ('bad_crc',), p.ERR_BAD_LENGTH: ('bad_length',),
              p.ERR_UNKNOWN_ID: ('unknown_id',), p.ERR_BAD_VERSION: ('bad_version', 'v1_frames')}


def p_mode_name(code: int) -> str:
    return 'burst' if code == 1 else 'cruise'
