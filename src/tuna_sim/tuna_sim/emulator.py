"""`emulator`: the tuna H-bridge board emulated on the device side of a serial link.

    emulator --link PATH [--timing realtime|lockstep] [--seed N] [--fault-rate R]
             [--drop-rate R] [--faults FILE.yaml] [--control SOCK] ...
    emulator --port /dev/ttyUSB1 ...       # a real serial port (e.g. a null-modem pair)

With --link it opens a pseudo-terminal, puts it in raw mode and makes PATH a symlink to the
terminal's device (/dev/pts/N): the bridge opens PATH like a USB serial adapter. The board
(tuna_sim.board.Board) is the firmware's own C core (firmware/core, through ctypes) with the
fish's physics behind it: it speaks the protocol of tuna_joint_control.protocol
(docs/protocol.md; a HELLO at boot and in answer to each HELLO of the host) as the fish's
firmware does, lockstep included (the core's emulator extension). --seed N seeds
the sensor noise (as `tuna run --seed N` seeds the simulator's) and, with N + 1, the faults.

Timing (--timing):
- realtime (default): board time follows the wall clock in ticks of the integration step;
  bytes are read between ticks, so a command is applied at most one tick (1 ms) after it
  arrives.
- lockstep: board time advances only on the host's answers (STEP frames, docs/protocol.md
  *Lockstep*): one telemetry period per answer, the answer's command applied after
  --command-delay (the simulator's command_delay, default 2 ms), exactly as `tuna run
  --backend sim` steps. Nothing depends on the wall clock but the resend: a telemetry whose
  answer has not come within --resend-timeout (wall time, default 0.1 s) is sent again, so a
  frame lost either way only delays the run. Run the bridge with timing lockstep (`tuna run
  --backend hbridge --timing lockstep`); the handshake refuses a host of the other timing.

Fault injection, on the control socket (a UNIX stream socket, default PATH.ctl; one line in,
one JSON line out; `tuna_sim.emulator.control(sock, 'status')` is a client):

    status              board time, coils, watchdog trips, counters, faults
    corrupt R           flip one bit in each byte with probability R (both directions)
    drop R              drop each written chunk (one tick's frames) with probability R
    stall S             the firmware freezes for S s: no byte read or written, no telemetry
                        made; the fish and the independent watchdog go on (it cuts the
                        coils 0.1 s after the last command; the first telemetry after the
                        stall says WATCHDOG)
    unplug S            the device disappears for S s: the pty is closed, PATH removed, then a
                        new pty is made and PATH points to it
    reset               the board reboots (real time only): a new Board over the same fish,
                        a new session, its HELLO, its clock from 0, its configuration, coils,
                        watchdog and counters lost (the link stays: the host must notice the
                        new session and do the handshake again)
    brownout V S        the bus sags to V volts for S s of board time: the bridges put out at
                        most V (the physics feels it) and the telemetry reports V
    quit                exit

Fault campaign (--faults FILE.yaml): a list of entries (or a mapping with the list under
'faults'), each applied once when the emulator time (the fish's time since the emulator
started: board time until a reset, not restarted by one) reaches ``at`` (s):

    - {at: 2.0, fault: stall, seconds: 0.3}
    - {at: 4.0, fault: unplug, seconds: 0.5}
    - {at: 6.0, fault: corrupt, rate: 0.01, seconds: 2.0}   # back to --fault-rate after
    - {at: 9.0, fault: drop, rate: 0.05, seconds: 1.0}      # back to --drop-rate after
    - {at: 11.0, fault: reset}
    - {at: 13.0, fault: brownout, volts: 6.0, seconds: 1.0}

(corrupt and drop without ``seconds`` stay.) ``enabled: true`` holds a fault, once due, until
the coils are on (a stall or an unplug of interest). As a mapping, ``{faults: [...], repeat: P,
from: armed}``: ``repeat`` (s) runs the whole schedule again every P s (a soak); ``from:
armed`` counts ``at`` from the first coil the host enabled instead of from the start (a test
does not know how long the graph takes to start). Each fault applied is printed and listed in
status (``fault_log``: emulator time s, host wall time s (time.time), the command);
``trip_log`` lists every watchdog trip of every boot in emulator time (``trips``: the current
boot's, in its board time).

In lockstep the faults cost wall time only: a corrupted or dropped telemetry (or ground
truth) leaves its step incomplete at the host, a corrupted or dropped STEP leaves the board
waiting; either way the resend after --resend-timeout repeats the step and the host its
answer. A stall discards what arrives for S s and board time does not advance meanwhile (so
the watchdog, on board time, does not trip); an unplug is followed by the host's reconnect,
whose CONFIG makes the board resend the waiting step.

--telemetry-log FILE writes every telemetry frame as first sent (before any corruption; a
lockstep resend is not written again) as CSV, so a test can check that nothing else was
published. SIGINT/SIGTERM exit cleanly (PATH and the socket are removed).
"""

import argparse
import dataclasses
import errno
import json
import math
import os
import select
import signal
import socket
import sys
import time
import tty
from typing import Dict, List, Optional, Tuple

import numpy as np
from tuna_joint_control import protocol as p

from .board import Board, LinkFaults, TIMINGS
from .params import COMMAND_DELAY_S, FishParams
from .simulator import FishSimulator


def _latency_stats(latency: list) -> Dict[str, Optional[float]]:
    """Median, mean, 90th and 99th percentile and worst (s) of the host's command latency;
    None if none."""
    x = np.asarray(latency, dtype=float)
    keys = ('median', 'mean', 'p90', 'p99', 'max')
    if x.size == 0:
        return {f'command_latency_{k}_s': None for k in keys}
    values = (np.median(x), np.mean(x), np.percentile(x, 90), np.percentile(x, 99), x.max())
    return {f'command_latency_{k}_s': float(v) for k, v in zip(keys, values)}


MAX_LAG_S = 1.0   # behind wall time by more than this: resynchronise (counted)
RESEND_TIMEOUT_S = 0.1   # lockstep: wall time without an answer before a resend


FAULTS = {   # fault -> (its keys besides at, fault and enabled; required ones)
    'corrupt': ({'rate', 'seconds'}, {'rate'}),
    'drop': ({'rate', 'seconds'}, {'rate'}),
    'stall': ({'seconds'}, {'seconds'}),
    'unplug': ({'seconds'}, {'seconds'}),
    'reset': (set(), set()),
    'brownout': ({'volts', 'seconds'}, {'volts', 'seconds'}),
}
Schedule = List[Tuple[float, str, bool]]   # (emulator time s, command, wait for coils on)


def _number(entry: dict, key: str, where: str) -> float:
    v = entry[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f'{where}: {key} must be a number, got {v!r}')
    return float(v)


def load_schedule(path: str, base_corrupt: float = 0.0, base_drop: float = 0.0
                  ) -> Tuple[Schedule, Optional[float], str]:
    """The fault campaign of a YAML file: (emulator time s, control command, whether it waits
    for the coils to be on) sorted by time,
    the repeat period (s, None: once) and what ``at`` counts from ('boot' or 'armed': the
    first coil enabled). A corrupt or drop with ``seconds`` is followed by
    the command that sets the rate back to ``base_corrupt`` / ``base_drop``. Raises
    ValueError with the reason for anything it cannot run (nothing is clamped)."""
    import yaml
    with open(path, encoding='utf-8') as f:
        doc = yaml.safe_load(f)
    repeat, origin = None, 'boot'
    if isinstance(doc, dict):
        unknown = set(doc) - {'faults', 'repeat', 'from'}
        if unknown:
            raise ValueError(f'{path}: unknown keys {sorted(unknown)} (faults, repeat, from)')
        if 'repeat' in doc:
            repeat = _number(doc, 'repeat', path)
        origin = doc.get('from', 'boot')
        if origin not in ('boot', 'armed'):
            raise ValueError(f'{path}: from must be boot or armed, got {origin!r}')
        doc = doc.get('faults')
    if not isinstance(doc, list) or not doc:
        raise ValueError(f'{path}: expected a non-empty list of faults')
    out: Schedule = []
    for i, e in enumerate(doc):
        where = f'{path}: fault {i + 1}'
        if not isinstance(e, dict) or 'at' not in e or 'fault' not in e:
            raise ValueError(f'{where}: expected a mapping with at and fault')
        kind = e['fault']
        if kind not in FAULTS:
            raise ValueError(f'{where}: unknown fault {kind!r} ({", ".join(FAULTS)})')
        allowed, required = FAULTS[kind]
        keys = set(e) - {'at', 'fault', 'enabled'}
        wait = e.get('enabled', False)
        if not isinstance(wait, bool):
            raise ValueError(f'{where}: enabled must be true or false, got {wait!r}')
        if keys - allowed or required - keys:
            raise ValueError(f'{where}: {kind} takes {sorted(required)} '
                             f'(optional {sorted(allowed - required)}), got {sorted(keys)}')
        at = _number(e, 'at', where)
        if at < 0:
            raise ValueError(f'{where}: at must not be negative')
        v = {k: _number(e, k, where) for k in keys}
        if 'rate' in v and not 0.0 <= v['rate'] <= 1.0:
            raise ValueError(f'{where}: rate must be in [0, 1]')
        if 'seconds' in v and not 0.0 < v['seconds'] <= 60.0:
            raise ValueError(f'{where}: seconds must be in (0, 60]')
        if kind in ('corrupt', 'drop'):
            if wait and 'seconds' in v:
                raise ValueError(f'{where}: a {kind} with seconds cannot wait (enabled)')
            out.append((at, f'{kind} {v["rate"]}', wait))
            if 'seconds' in v:
                base = base_corrupt if kind == 'corrupt' else base_drop
                out.append((at + v['seconds'], f'{kind} {base}', False))
        elif kind == 'brownout':
            out.append((at, f'brownout {v["volts"]} {v["seconds"]}', wait))
        elif kind == 'reset':
            out.append((at, 'reset', wait))
        else:
            out.append((at, f'{kind} {v["seconds"]}', wait))
    out.sort(key=lambda x: x[0])
    if repeat is not None and not out[-1][0] < repeat <= 1e6:
        raise ValueError(f'{path}: repeat must be after the last fault (> {out[-1][0]} s)')
    return out, repeat, origin


def control(sock_path: str, command: str, timeout: float = 5.0) -> Dict:
    """Send one command to a running emulator's control socket; its JSON answer."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(timeout)
        s.connect(sock_path)
        s.sendall(command.encode() + b'\n')
        data = b''
        while not data.endswith(b'\n'):
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    return json.loads(data.decode())


class Link:
    """The device side: a pty behind a symlink, or a real serial port."""

    def __init__(self, link: Optional[str], port: Optional[str], baud: int) -> None:
        self.link = link
        self.port = port
        self.baud = baud
        self.fd: Optional[int] = None
        self._slave: Optional[int] = None
        self._serial = None
        self.device = ''

    def open(self) -> None:
        if self.port:
            import serial
            self._serial = serial.Serial(self.port, self.baud, timeout=0)
            self.fd = self._serial.fileno()
            self.device = self.port
            return
        master, slave = os.openpty()
        tty.setraw(slave)   # binary frames: no echo, no line editing, no CR/LF mapping
        tty.setraw(master)
        os.set_blocking(master, False)
        self.fd, self._slave = master, slave
        self.device = os.ttyname(slave)
        tmp = f'{self.link}.tmp{os.getpid()}'
        os.symlink(self.device, tmp)
        os.replace(tmp, self.link)   # atomic: PATH never points at nothing while it exists

    def close(self) -> None:
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)
        if self._serial is not None:
            self._serial.close()
            self._serial = None
        else:
            for fd in (self.fd, self._slave):
                if fd is not None:
                    os.close(fd)
        self.fd = self._slave = None

    def read(self) -> bytes:
        if self.fd is None:
            return b''
        try:
            return os.read(self.fd, 65536)
        except BlockingIOError:
            return b''
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b''
            raise

    def write(self, data: bytes) -> int:
        """Bytes written; what does not fit (nobody reading) is lost, as on a UART."""
        if self.fd is None or not data:
            return 0
        try:
            return os.write(self.fd, data)
        except (BlockingIOError, OSError):
            return 0


class Emulator:

    def __init__(self, args: argparse.Namespace) -> None:
        base = FishParams()
        params = dataclasses.replace(
            base, joint=dataclasses.replace(base.joint, v_bus=float(args.bus_voltage)))
        # A throw-away step first: a compiled simulator kernel is built on its first call,
        # which must not stall the board's real-time clock.
        FishSimulator(params, joints='em', env=args.env, seed=args.seed, dt=args.dt).step(
            args.dt, voltages=[0.0] * p.N_JOINTS)
        sim = FishSimulator(params, joints='em', env=args.env, seed=args.seed, dt=args.dt)
        self.args = args
        self.schedule, self.repeat, self.origin = load_schedule(
            args.faults, args.fault_rate, args.drop_rate) if args.faults else ([], None, 'boot')
        self._t_origin: Optional[float] = 0.0 if self.origin == 'boot' else None
        self._next_fault = 0
        self._cycle = 0
        self.fault_log: List[Tuple[float, float, str]] = []
        self.old_trips: List[List[float]] = []   # trips of earlier boots, emulator time
        self.resets = 0
        self.log = open(args.telemetry_log, 'w', encoding='utf-8') if args.telemetry_log \
            else None
        if self.log:
            self.log.write('t_us,hall1,hall2,hall3,gyro_x,gyro_y,gyro_z,accel_x,accel_y,'
                           'accel_z,status\n')
        self.board = Board(sim, args.bus_voltage, ground_truth=not args.no_ground_truth,
                           on_telemetry=self._log_telemetry, timing=args.timing,
                           command_delay=args.command_delay)
        self.resend_timeout = args.resend_timeout
        self.faults = LinkFaults(args.fault_rate, args.drop_rate, seed=args.seed + 1)
        self.link = Link(args.link, args.port, args.baud)
        self.ctl_path = args.control or (f'{args.link}.ctl' if args.link else None)
        self.ctl: Optional[socket.socket] = None
        self.stall_until = 0.0
        self.unplug_until: Optional[float] = None
        self.running = True
        self.lag_resets = 0
        self.max_lag = 0.0
        self.unplugs = 0
        self.stalls = 0
        self.wall0 = 0.0

    def _log_telemetry(self, t: p.Telemetry) -> None:
        if self.log:
            self.log.write(','.join(str(v) for v in (t.t_us, *t.hall, *t.gyro, *t.accel,
                                                     t.status)) + '\n')

    # ------------------------------------------------------------------ control socket
    def _open_control(self) -> None:
        if not self.ctl_path:
            return
        if os.path.exists(self.ctl_path):
            os.unlink(self.ctl_path)
        self.ctl = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.ctl.bind(self.ctl_path)
        self.ctl.listen(4)
        self.ctl.setblocking(False)

    def _serve_control(self, now: float) -> None:
        try:
            conn, _ = self.ctl.accept()
        except BlockingIOError:
            return
        with conn:
            conn.settimeout(2.0)
            try:
                line = b''
                while not line.endswith(b'\n'):
                    chunk = conn.recv(4096)
                    if not chunk:
                        break
                    line += chunk
                reply = self._command(line.decode(errors='replace').split(), now)
            except (OSError, ValueError) as exc:
                reply = {'ok': False, 'error': str(exc)}
            try:
                conn.sendall(json.dumps(reply).encode() + b'\n')
            except OSError:
                pass

    def _command(self, words, now: float) -> Dict:
        if not words:
            return {'ok': False, 'error': 'empty command'}
        cmd, rest = words[0], words[1:]

        def number() -> float:
            if len(rest) != 1:
                raise ValueError(f'{cmd} takes one number')
            return float(rest[0])

        if cmd == 'status':
            return dict(ok=True, **self.status())
        if cmd == 'corrupt':
            self.faults.set(number(), self.faults.drop_rate)
        elif cmd == 'drop':
            self.faults.set(self.faults.corrupt_rate, number())
        elif cmd == 'stall':
            s = number()
            if not 0 <= s <= 60:
                raise ValueError('stall seconds must be in [0, 60]')
            self.stall_until = now + s
            self.stalls += 1
        elif cmd == 'unplug':
            s = number()
            if not 0 <= s <= 60:
                raise ValueError('unplug seconds must be in [0, 60]')
            self.link.close()
            self.unplug_until = now + s
            self.unplugs += 1
        elif cmd == 'reset':
            if rest:
                raise ValueError('reset takes no argument')
            self._reset()
        elif cmd == 'brownout':
            if len(rest) != 2:
                raise ValueError('brownout takes two numbers: volts seconds')
            self.board.brownout(float(rest[0]), float(rest[1]))
        elif cmd == 'quit':
            self.running = False
        else:
            return {'ok': False, 'error': f'unknown command {cmd!r}'}
        return {'ok': True}

    def _reset(self) -> None:
        """The board reboots: a new Board over the same fish (its physics goes on)."""
        b = self.board
        if b.lockstep:
            raise ValueError('reset: real time only (a lockstep board\'s time is the run\'s)')
        self.old_trips += [[tr.last_command_t + b.t0, tr.trip_t + b.t0]
                           for tr in b.counters.trips]
        self.board = Board(b.sim, self.args.bus_voltage,
                           ground_truth=not self.args.no_ground_truth,
                           on_telemetry=self._log_telemetry, timing=b.timing,
                           command_delay=self.args.command_delay)
        self.wall0 += b.t   # the new board's clock starts at 0 now
        self.board.boot()
        self.resets += 1

    def _run_schedule(self, now: float) -> None:
        """Apply the campaign's faults that are due at the emulator time."""
        if not self.schedule:
            return
        t = self.board.sim.t
        if self._t_origin is None:
            if not self.board.coils_enabled():
                return
            self._t_origin = t
        while True:
            at, cmd, wait = self.schedule[self._next_fault]
            at += self._t_origin + self._cycle * (self.repeat or 0.0)
            if t + 1e-9 < at or (wait and not self.board.coils_enabled()):
                return
            try:
                reply = self._command(cmd.split(), now)
            except ValueError as exc:
                reply = {'ok': False, 'error': str(exc)}
            self.fault_log.append((round(t, 6), time.time(), cmd))
            print(f'emulator: t = {t:.3f} s: {cmd}'
                  + ('' if reply.get('ok') else f' refused: {reply.get("error")}'), flush=True)
            self._next_fault += 1
            if self._next_fault == len(self.schedule):
                if self.repeat is None:
                    self.schedule = []
                    return
                self._next_fault = 0
                self._cycle += 1

    def status(self) -> Dict:
        b = self.board
        return {
            'emulator_t': b.sim.t, 'resets': self.resets, 'brownouts': b.brownouts,
            'bus_voltage': b.bus_now, 'fault_log': self.fault_log,
            'trip_log': self.old_trips + [[tr.last_command_t + b.t0, tr.trip_t + b.t0]
                                          for tr in b.counters.trips],
            't': b.t, 'coils_enabled': b.coils_enabled(), 'connected': self.link.fd is not None,
            'device': self.link.device,
            'trips': [[tr.last_command_t, tr.trip_t] for tr in b.counters.trips],
            'commands': b.counters.commands, 'telemetry_sent': b.counters.telemetry_sent,
            'voltage_limited': b.counters.voltage_limited, 'configs': b.counters.configs,
            'protocol': p.VERSION, 'board': b.core, 'session': b.session, 'hellos': b.hellos,
            'rx': b.parser.stats.as_dict(), 'applied_voltages': [float(v) for v in b.applied],
            'corrupt_rate': self.faults.corrupt_rate, 'drop_rate': self.faults.drop_rate,
            'bytes_corrupted': self.faults.corrupted, 'chunks_dropped': self.faults.dropped,
            'unplugs': self.unplugs, 'stalls': self.stalls, 'max_lag_s': self.max_lag,
            **_latency_stats(b.counters.command_latency),
            'lag_resets': self.lag_resets, 'timing': b.timing,
            'command_delay_s': b.command_delay if b.lockstep else None,
            'steps': b.counters.steps, 'resends': b.counters.resends,
            'stale_steps': b.counters.stale_steps, 'waiting': b.waiting,
        }

    # ------------------------------------------------------------------ main loop
    def _pump_in(self, now: float) -> None:
        data = self.link.read()
        if data and now >= self.stall_until:
            self.board.receive(self.faults.apply(data))

    def _pump_out(self, now: float) -> None:
        out = self.board.take_output()
        if out and now >= self.stall_until:
            self.link.write(self.faults.apply(out))

    def run(self) -> int:
        self.link.open()
        self._open_control()
        print(f'emulator: board on {self.link.device}'
              + (f' (link {self.link.link})' if self.link.link else '')
              + (f', control {self.ctl_path}' if self.ctl_path else ''), flush=True)
        if self.board.lockstep:
            try:
                self._run_lockstep()
            finally:
                self.close()
            return 0
        dt = self.board.sim.dt
        self.board.boot()   # as the firmware boots: its HELLO and the sample of time 0
        self.wall0 = time.monotonic()
        try:
            while self.running:
                now = time.monotonic()
                self._run_schedule(now)
                self._replug(now)
                self._pump_in(now)
                target = now - self.wall0
                lag = target - self.board.t
                self.max_lag = max(self.max_lag, lag)
                if lag > MAX_LAG_S:
                    self.lag_resets += 1
                    self.wall0 += lag   # give up the lost time rather than race to catch up
                    target = now - self.wall0
                while self.board.t + 0.5 * dt <= target:
                    self.board.frozen = time.monotonic() < self.stall_until
                    self.board.tick()
                    t_now = time.monotonic()
                    self._pump_out(t_now)
                    self._pump_in(t_now)
                now = time.monotonic()
                wait = max(0.0, self.wall0 + self.board.t + dt - now)
                fds = [f for f in (self.link.fd, self.ctl.fileno() if self.ctl else None)
                       if f is not None]
                ready, _, _ = select.select(fds, [], [], wait)
                if self.ctl is not None and self.ctl.fileno() in ready:
                    self._serve_control(time.monotonic())
        finally:
            self.close()
        return 0

    def _replug(self, now: float) -> None:
        if self.unplug_until is not None and now >= self.unplug_until:
            self.unplug_until = None
            self.link.open()
            print(f'emulator: replugged on {self.link.device}', flush=True)

    def _run_lockstep(self) -> None:
        """Board time advances in Board.receive, on the host's answers; here only the bytes
        move, and the waiting telemetry is resent after resend_timeout of wall time."""
        b = self.board
        b.boot()
        mark, t_sent = None, time.monotonic()
        while self.running:
            now = time.monotonic()
            self._run_schedule(now)
            self._replug(now)
            self._pump_in(now)
            c = b.counters
            if (c.telemetry_sent, c.resends) != mark:
                mark, t_sent = (c.telemetry_sent, c.resends), now
            elif b.waiting and now - t_sent >= self.resend_timeout:
                b.resend()
            self._pump_out(now)
            wait = min(0.05, max(0.0, t_sent + self.resend_timeout - time.monotonic()))
            fds = [f for f in (self.link.fd, self.ctl.fileno() if self.ctl else None)
                   if f is not None]
            ready, _, _ = select.select(fds, [], [], wait)
            if self.ctl is not None and self.ctl.fileno() in ready:
                self._serve_control(time.monotonic())

    def close(self) -> None:
        self.link.close()
        if self.ctl is not None:
            self.ctl.close()
            if self.ctl_path and os.path.exists(self.ctl_path):
                os.unlink(self.ctl_path)
            self.ctl = None
        if self.log:
            self.log.close()
            self.log = None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='emulator', description=__doc__.split('\n\n')[0])
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument('--link', help='make PATH a symlink to the pty of the emulated board')
    where.add_argument('--port', help='serve a real serial port instead of a pty')
    ap.add_argument('--baud', type=int, default=p.DEFAULT_BAUD, help='baud rate of --port')
    ap.add_argument('--control', help='control socket (default LINK.ctl)')
    ap.add_argument('--fault-rate', type=float, default=0.0,
                    help='probability per byte of a flipped bit, both directions')
    ap.add_argument('--drop-rate', type=float, default=0.0,
                    help='probability of dropping each written chunk')
    ap.add_argument('--faults', metavar='FILE.yaml',
                    help='fault campaign: faults applied at emulator times (see above)')
    ap.add_argument('--seed', type=int, default=0,
                    help='sensor noise seed (as tuna run --seed); the faults use seed + 1')
    ap.add_argument('--timing', choices=TIMINGS, default='realtime',
                    help='realtime: board time follows the wall clock; lockstep: one telemetry '
                         'period per answer of the host (deterministic)')
    ap.add_argument('--command-delay', type=float, default=COMMAND_DELAY_S,
                    help='lockstep: board time from a telemetry to its answer taking effect, '
                         's (the simulator\'s command_delay)')
    ap.add_argument('--resend-timeout', type=float, default=RESEND_TIMEOUT_S,
                    help='lockstep: wall time without an answer before the telemetry is '
                         'sent again, s')
    ap.add_argument('--env', choices=('water', 'air-pivot'), default='water')
    ap.add_argument('--bus-voltage', type=float, default=13.5, help='H-bridge supply, V')
    ap.add_argument('--dt', type=float, default=0.001, help='integration step = tick, s')
    ap.add_argument('--no-ground-truth', action='store_true',
                    help='send no GROUND_TRUTH frames (like the real fish)')
    ap.add_argument('--telemetry-log', help='CSV of every telemetry frame as sent')
    return ap


def validate(a: argparse.Namespace) -> list:
    problems = []
    for name in ('fault_rate', 'drop_rate'):
        v = getattr(a, name)
        if not 0.0 <= v <= 1.0:
            problems.append(f'--{name.replace("_", "-")} must be in [0, 1] (got {v})')
    if not 0.0 < a.bus_voltage <= p.MAX_VOLTAGE_WIRE:
        problems.append(f'--bus-voltage must be in (0, {p.MAX_VOLTAGE_WIRE}] V')
    if not 1e-5 <= a.dt <= 0.01:
        problems.append('--dt must be in [1e-5, 0.01] s')
    elif not 0.0 <= a.command_delay <= 0.1 or \
            abs(round(a.command_delay / a.dt) * a.dt - a.command_delay) > 1e-9:
        problems.append('--command-delay must be a multiple of --dt in [0, 0.1] s')
    if not 0.001 <= a.resend_timeout <= 60.0:
        problems.append('--resend-timeout must be in [0.001, 60] s')
    if a.seed < 0:
        problems.append('--seed must not be negative')
    if a.faults:
        try:
            load_schedule(a.faults, a.fault_rate, a.drop_rate)
        except (OSError, ValueError) as exc:
            problems.append(f'--faults: {exc}')
        except Exception as exc:   # a YAML syntax error
            problems.append(f'--faults: {a.faults}: {exc}')
    if a.link and not os.path.isdir(os.path.dirname(os.path.abspath(a.link))):
        problems.append(f'--link: folder of {a.link} does not exist')
    return problems


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    problems = validate(args)
    if problems:
        print('error: ' + '; '.join(problems), file=sys.stderr)
        return 2
    try:
        emu = Emulator(args)
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2

    def stop(signum, frame):
        emu.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    return emu.run()


if __name__ == '__main__':
    raise SystemExit(main())
