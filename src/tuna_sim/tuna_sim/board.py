"""The emulated tuna H-bridge board (ROS-free): the firmware's own core with the fish behind it.

The board's logic is the firmware's C core (firmware/core, docs/firmware.md), the code that
runs on the fish's STM32F405, compiled for the host and called through ctypes
(:mod:`tuna_sim.firmware_core`): the protocol's parser and sequence rules, the HELLO, CONFIG
and its acknowledgement, the coil commands, the watchdog, the voltage and current limits, the
telemetry grid, heartbeats and ERROR frames, and the emulator's lockstep extension. What is
Python here is what the fish is: the simulator (``FishSimulator``, em joints) the bridges
drive, the sensor sampling, the bus voltage (a brown-out), the ground truth (an emulator
extension, sent through the core's numbering right after each telemetry), and, outside the
board, the link faults (:class:`LinkFaults`).

The board owns time: its clock is the simulator's time (``FishSimulator.t``, ``t = sim.t -
t0``), advanced in ticks of the integration step (the core's tick, a whole number of
microseconds). Bytes from the host go in with :meth:`Board.receive`, bytes to the host come
out of :meth:`Board.take_output`. Nothing here reads a clock or touches a file: the process
entry (``emulator.py``) moves the bytes and, in real time, paces the board.

One tick (:meth:`Board.tick`): ``tj_board_tick_begin`` with the coil currents at the tick's
start (watchdog, limits, the command of a lockstep step once its delay has passed: the
drive), the simulator's step with that drive (the bridges put out at most the bus voltage
now), then ``tj_board_tick_end`` with the sensors after the step (the frames due). The sensors
are sampled, and their noise drawn, only when a telemetry is due.

Timing (``timing``):
- realtime: :meth:`Board.advance_to` runs the ticks up to a board time (the emulator follows
  the wall clock); a coil command is applied from the next tick.
- lockstep (the core's emulator extension; the fish runs on real time): board time advances
  only on the host's answers. After the telemetry of board time t_k the core waits; a STEP
  naming t_k makes :meth:`Board.receive` run one telemetry period of ticks (the previous
  command held for ``command_delay``, then the answer's), after which the core sends the
  telemetry of t_k+1: exactly ``FishSimulator.step_command(period, volts, mode,
  command_delay)``, as the simulator node steps in lockstep. The frames behind a STEP in the
  same bytes are handled after its period. :meth:`Board.resend` sends the waiting telemetry
  again (the emulator does after a wall-time timeout); a CONFIG also does. The samples are
  taken once per board time, so a resend draws no noise and the run is the same whatever was
  lost or repeated on the link.

Emulator faults: ``frozen = True`` (a firmware stall, real time) runs the physics and the
core's clock and watchdog but sends nothing; :meth:`Board.brownout` sags the bus (the bridges
cannot put out more, the telemetry reports it); a Board made over a running simulator is a
reboot (its clock from 0, a new session).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
import math
import secrets
from typing import Callable, List, Optional, Tuple

import numpy as np
from tuna_common.constants import GRAVITY
from tuna_joint_control import protocol as p

from . import firmware_core as fc
from .simulator import FishSimulator

_DEG = math.pi / 180.0
TIMINGS = ('realtime', 'lockstep')


@dataclass
class WatchdogTrip:
    """One watchdog trip: board time of the last coil command and of the cut-off (s)."""

    last_command_t: float
    trip_t: float


@dataclass
class BoardCounters:
    commands: int = 0
    voltage_limited: int = 0
    overcurrent_ticks: int = 0
    configs: int = 0
    configs_rejected: int = 0
    telemetry_sent: int = 0
    trips: List[WatchdogTrip] = field(default_factory=list)
    # Board time (s) from the last telemetry frame sent to each coil command's arrival: the
    # latency of the host's loop as the plant sees it (the simulator's command_delay).
    command_latency: List[float] = field(default_factory=list)
    # Lockstep: answers taken (periods run), telemetry resent, STEPs naming another time.
    steps: int = 0
    resends: int = 0
    stale_steps: int = 0


def _ticks(duration: float, dt: float) -> Optional[int]:
    """The whole number of ticks of dt in duration (None if it is not one, or negative)."""
    n = round(duration / dt)
    if n < 0 or abs(n * dt - duration) > 1e-9 * max(1.0, duration):
        return None
    return int(n)


def _sat16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


class Board:
    """The board around a FishSimulator (em joints), its logic the firmware core's."""

    core = 'firmware'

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
        tick_us = round(sim.dt * 1e6)
        if abs(tick_us * 1e-6 - sim.dt) > 1e-12 or not 1 <= tick_us <= 65535:
            raise ValueError(f'the firmware core needs a whole number of microseconds per '
                             f'tick (1..65535), got dt = {sim.dt} s')
        delay_ticks = _ticks(command_delay, sim.dt)
        if delay_ticks is None or delay_ticks > 65535:
            raise ValueError('command_delay must be a non-negative multiple of dt')
        self.timing = timing
        self.lockstep = timing == 'lockstep'
        self.sim = sim
        self.command_delay = delay_ticks * sim.dt
        self.bus_voltage = float(bus_voltage)
        self.t0 = sim.t   # board time 0: the boot
        self._sag: Optional[Tuple[float, float]] = None   # brown-out: (volts, end board time)
        self.frozen = False   # the firmware stalls: physics and the watchdog only
        self.brownouts = 0
        self.has_ground_truth = ground_truth
        self.on_telemetry = on_telemetry
        self.session = secrets.randbits(32) if session is None else session & 0xFFFFFFFF
        self._counts = BoardCounters()
        self.applied = np.zeros(p.N_JOINTS)       # bridge voltages of the last tick, V
        self._out = bytearray()
        self._booted = False
        self._last_tel_t: Optional[float] = None
        self._truth: Optional[p.GroundTruth] = None
        self._trips_seen = 0
        self._drive = fc.Drive()
        self._now = fc.Sensors()   # the tick's currents and bus (no noise drawn)
        self._now.hall[:] = [p.HALL_ZERO] * p.N_JOINTS

        self._lib = fc.core_library()
        self._mem = ctypes.create_string_buffer(self._lib.tjh_board_size())
        self._b = ctypes.cast(self._mem, ctypes.c_void_p)
        prm = fc.Params(self.session, int(round(self.bus_voltage * 1000)), tick_us, 0,
                        (ctypes.c_uint16 * 3)(*([p.HALL_ZERO] * 3)), 1 if ground_truth else 0,
                        1 if self.lockstep else 0, delay_ticks)
        self._write_cb = fc.WRITE_FN(self._on_write)
        self._hook_cb = fc.HOOK_FN(self._on_core_telemetry)
        self._lib.tj_board_init(self._b, ctypes.byref(prm), self._write_cb, None)
        self._lib.tj_board_set_telemetry_hook(self._b, self._hook_cb, None)
        cfg = config or p.Config(max_voltage=min(bus_voltage, p.MAX_VOLTAGE_WIRE))
        flags = (p.CONFIG_GROUND_TRUTH if cfg.ground_truth and ground_truth else 0) | \
            (p.CONFIG_LOCKSTEP if self.lockstep else 0)
        core_cfg = fc.CoreConfig(cfg.telemetry_hz, cfg.watchdog_ms,
                                 int(round(cfg.max_voltage * 1000)),
                                 int(round(cfg.max_current * 1000)), flags)
        if self.lockstep and not self._lib.tj_board_period_ticks(self._b,
                                                                 ctypes.byref(core_cfg)):
            raise ValueError(f'lockstep: the telemetry period 1/{cfg.telemetry_hz} s must be '
                             f'a whole number of ticks of {sim.dt} s, at least the command '
                             f'delay {self.command_delay} s')
        self._lib.tjh_board_set_config(self._b, ctypes.byref(core_cfg))
        self.parser = fc.ParserView(self._lib, self._b)
        self._counters = self._lib.tjh_board_counters(self._b)

    # ------------------------------------------------------------------ the core's state
    @property
    def t(self) -> float:
        """Board time (s)."""
        return self.sim.t - self.t0

    def t_us(self) -> int:
        return int(round(self.t * 1e6)) & 0xFFFFFFFF

    @property
    def config(self) -> p.Config:
        """The configuration in force (the core's)."""
        c = self._lib.tjh_board_config(self._b).contents
        return p.Config(c.telemetry_hz, c.watchdog_ms, c.max_mv / 1000.0, c.max_ma / 1000.0,
                        bool(c.flags & p.CONFIG_GROUND_TRUTH), bool(c.flags & p.CONFIG_LOCKSTEP))

    @property
    def counters(self) -> BoardCounters:
        """The core's counters (and the command latency, the watchdog trips) up to now."""
        self._sync_counters()
        return self._counts

    @property
    def configured(self) -> bool:
        return bool(self._lib.tjh_board_configured(self._b))

    @property
    def hellos(self) -> int:
        """HELLOs of the host answered."""
        return int(self._counters.contents.hellos)

    @property
    def waiting(self) -> bool:
        """Lockstep: a telemetry has been sent and its answer not yet taken."""
        return bool(self._lib.tjh_board_waiting(self._b))

    @property
    def bus_now(self) -> float:
        """The bus voltage now (V): the supply, or the sagged level during a brown-out."""
        return self._sag[0] if self._sag is not None else self.bus_voltage

    @property
    def last_cmd_seq(self) -> int:
        """Sequence number of the last coil command (or STEP) applied."""
        return int(self._lib.tjh_board_last_cmd_seq(self._b))

    def coils_enabled(self) -> bool:
        return bool(self._lib.tj_board_coils_enabled(self._b))

    def status_flags(self) -> int:
        return int(self._lib.tj_board_status(self._b))

    def _on_write(self, ctx, data, n) -> None:
        self._out += ctypes.string_at(data, n)

    def _on_core_telemetry(self, ctx, t) -> None:
        """After each TELEMETRY the core sends: its ground truth (same sample) if asked for;
        the log and counters for a first sending only (a lockstep resend is no new sample)."""
        if not self._lib.tjh_board_in_resend(self._b):
            self._sync_counters()   # the commands applied since the last one: their latency
            t = t.contents
            tel = p.Telemetry(t.t_us, tuple(t.hall), tuple(t.gyro), tuple(t.accel),
                              tuple(t.current_ma), t.bus_mv, t.status, t.last_cmd_seq)
            self._last_tel_t = self.t
            self._counts.telemetry_sent += 1
            if self.on_telemetry is not None:
                self.on_telemetry(tel)
        cfg = self._lib.tjh_board_config(self._b).contents
        if self._truth is not None and cfg.flags & p.CONFIG_GROUND_TRUTH:
            mid, payload = p.encode_payload(self._truth)
            self._lib.tj_board_send(self._b, mid, payload, len(payload))

    def _sync_counters(self) -> None:
        """The core's counters into ``counters``: after each receive, before each telemetry
        (so a command's latency counts from the telemetry before it) and when read."""
        c, mine = self._counters.contents, self._counts
        new = int(c.commands) - mine.commands
        if new > 0 and self._last_tel_t is not None and len(mine.command_latency) < 100_000:
            t_cmd = self._lib.tjh_board_last_cmd_us(self._b) * 1e-6   # board time applied
            mine.command_latency += [t_cmd - self._last_tel_t] * new
        mine.commands = int(c.commands)
        mine.voltage_limited = int(c.voltage_limited)
        mine.overcurrent_ticks = int(c.overcurrent_ticks)
        mine.configs = int(c.configs)
        mine.configs_rejected = int(c.configs_rejected)
        mine.steps = int(c.steps)
        mine.resends = int(c.resends)
        mine.stale_steps = int(c.stale_steps)
        if int(c.trips) > self._trips_seen:
            self._trips_seen = int(c.trips)
            mine.trips.append(WatchdogTrip(c.last_trip_cmd_us * 1e-6, c.last_trip_us * 1e-6))

    # ------------------------------------------------------------------ host side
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
        """Bytes from the host, handled at the current board time (lockstep: a STEP among
        them runs its period before the bytes behind it are handled)."""
        data = bytes(data)
        while True:
            used = int(self._lib.tj_board_receive(self._b, data, len(data)))
            self._sync_counters()
            data = data[used:]
            due = int(self._lib.tj_board_ticks_due(self._b))
            for _ in range(due):
                self.tick()
            if not data or not (used or due):
                return

    def take_output(self) -> bytes:
        """Bytes for the host produced since the last call."""
        out = bytes(self._out)
        self._out.clear()
        return out

    def resend(self) -> None:
        """Lockstep: send the waiting telemetry (and its ground truth) again, new sequence
        numbers, the status flags of now; the sample itself is not taken again."""
        self._lib.tj_board_resend(self._b)
        self._sync_counters()

    # ------------------------------------------------------------------ time
    def boot(self) -> None:
        """Power on: the core's boot (HELLO, the sample of board time 0), once."""
        if self._booted:
            return
        self._booted = True
        self._lib.tj_board_boot(self._b, ctypes.byref(self._sensors()))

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
        """One tick: the core's limits on the currents now, the physics with its drive (at
        most the bus voltage now: a brown-out), then the core's frames with the sensors after
        the step, sampled only when a telemetry is due (so the sensor noise is drawn once per
        telemetry). A frozen firmware (a stall) sends nothing; its board time and watchdog go
        on."""
        d, now = self._drive, self._currents_now()
        self._lib.tj_board_tick_begin(self._b, ctypes.byref(now), ctypes.byref(d))
        if self._sag is not None and self.t + 1e-9 >= self._sag[1]:
            self._sag = None
        bus = self.bus_now
        mv, on = d.mv, d.on_mask
        volts = np.array([min(bus, max(-bus, mv[k] * p.VOLT_LSB)) if on >> k & 1 else 0.0
                          for k in range(p.N_JOINTS)])
        self.applied = volts
        self.sim.step(self.sim.dt, voltages=volts,
                      drive_mode='burst' if d.drive_mode == 1 else 'cruise')
        if self.frozen:
            self._lib.tj_board_tick_end_silent(self._b)
        elif self._lib.tj_board_telemetry_due(self._b):
            self._lib.tj_board_tick_end(self._b, ctypes.byref(self._sensors()))
        else:   # nothing is sent from the sensors: the start's currents stand in
            self._lib.tj_board_tick_end(self._b, ctypes.byref(now))

    # ------------------------------------------------------------------ the fish's sensors
    def _currents_now(self) -> fc.Sensors:
        """The sensors the limits act on: the coil currents and the bus now (no noise drawn;
        the Hall counts stand at the zero)."""
        s = self._now
        s.current_ma[:] = [_sat16(i / p.CURRENT_LSB) for i in self.sim.currents()]
        s.bus_mv = int(round(self.bus_now / p.BUS_LSB)) & 0xFFFF
        return s

    def _sensors(self) -> fc.Sensors:
        """A full sample of the sensors for the core (and its ground truth, kept for the
        telemetry hook)."""
        hall, gyro, accel, cur, bus_mv, self._truth = self.sample()
        u16, i16 = ctypes.c_uint16 * 3, ctypes.c_int16 * 3
        return fc.Sensors(u16(*hall), i16(*gyro), i16(*accel), i16(*cur), bus_mv)

    def sample(self):
        """The raw sensor readings now: Hall counts, gyro, accelerometer (MPU6050 raw), coil
        currents (mA), bus voltage (mV), and the ground truth if asked for (else None)."""
        r = self.sim.read_sensors()
        res = 2.0 * math.pi / p.HALL_COUNTS
        hall = tuple(int(round(a / res) + p.HALL_ZERO) % p.HALL_COUNTS for a in r.joint_angles)
        gz = _sat16(r.gyro_z / _DEG / p.GYRO_LSB_DPS)
        ax = _sat16(r.accel[0] / GRAVITY / p.ACCEL_LSB_G)
        ay = _sat16(r.accel[1] / GRAVITY / p.ACCEL_LSB_G)
        az = _sat16(1.0 / p.ACCEL_LSB_G)
        cur = tuple(_sat16(i / p.CURRENT_LSB) for i in self.sim.currents())
        truth = None
        if self.has_ground_truth and self.config.ground_truth:
            truth = p.GroundTruth(self.t_us(), tuple(float(v) for v in r.odom_pose),
                                  tuple(float(v) for v in r.odom_twist))
        return (hall, (0, 0, gz), (ax, ay, az), cur,
                int(round(self.bus_now / p.BUS_LSB)) & 0xFFFF, truth)


class LinkFaults:
    """Fault injection on the byte stream (both directions), from one numpy Generator.

    corrupt_rate: probability per byte of one flipped bit; drop_rate: probability per chunk
    (one write of the board, i.e. about one tick's frames) of losing it entirely.
    """

    def __init__(self, corrupt_rate: float = 0.0, drop_rate: float = 0.0,
                 seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.set(corrupt_rate, drop_rate)
        self.corrupted = 0
        self.dropped = 0

    def set(self, corrupt_rate: float, drop_rate: float) -> None:
        for name, v in (('corrupt rate', corrupt_rate), ('drop rate', drop_rate)):
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f'{name} must be in [0, 1], got {v}')
        self.corrupt_rate = corrupt_rate
        self.drop_rate = drop_rate

    def apply(self, data: bytes) -> bytes:
        if not data:
            return data
        if self.drop_rate and self.rng.random() < self.drop_rate:
            self.dropped += 1
            return b''
        if not self.corrupt_rate:
            return data
        hit = np.flatnonzero(self.rng.random(len(data)) < self.corrupt_rate)
        if hit.size == 0:
            return data
        buf = bytearray(data)
        for i, bit in zip(hit, self.rng.integers(0, 8, hit.size)):
            buf[i] ^= 1 << int(bit)
        self.corrupted += int(hit.size)
        return bytes(buf)
