"""Serial protocol of the tuna H-bridge board, version 2 (ROS-free; the spec is docs/protocol.md).

Frame (little-endian):

    offset  size  field
    0       2     start bytes 0xA5 0x5A
    2       1     protocol version (2)
    3       1     message id
    4       1     payload length N (bytes; must equal the fixed length of the message id)
    5       2     sequence number (uint16, per sender and message id, +1 per frame, wraps)
    7       N     payload
    7+N     4     CRC-32C (Castagnoli) over bytes 2 .. 7+N-1

The parser (:class:`FrameParser`) is a byte-stream state machine: it never raises on input,
counts and drops candidates with a bad length, version or CRC and resynchronises one byte
after a rejected start, so a valid frame that follows (or is embedded in) noise is still
found. It enforces the sequence numbers (:class:`SequenceRules`): duplicates and stale frames
are dropped and counted, gaps counted. A valid frame of protocol v1 is recognised and counted
(``v1_frames``), never delivered, so a v2 host can refuse a v1 board by name.

Lockstep (a board on simulated time, the emulator's ``--timing lockstep``): CONFIG's flags ask
for it and CONFIG_ACK says whether it is in force (``Config.lockstep``); the host answers each
telemetry with one STEP (:class:`StepCommand`: the coil command and the board time of the
telemetry it answers), and the board advances one telemetry period per answer.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math
import struct
from typing import Callable, Deque, Dict, List, Optional, Tuple, Union

from tuna_common.constants import BUS_VOLTAGE_V

START = b'\xa5\x5a'
VERSION = 2
HEADER_LEN = 7
N_JOINTS = 3
DEFAULT_BAUD = 921600

# Message ids
MSG_COIL_COMMAND = 0x01   # host -> board
MSG_TELEMETRY = 0x02      # board -> host
MSG_GROUND_TRUTH = 0x03   # board -> host (emulator extension; the real fish has none)
MSG_HEARTBEAT = 0x04      # both ways
MSG_CONFIG = 0x05         # host -> board
MSG_CONFIG_ACK = 0x06     # board -> host: the configuration now in force
MSG_ERROR = 0x07          # board -> host
MSG_HELLO = 0x08          # both ways: version handshake, starts a session (v2)
MSG_STEP = 0x09           # host -> board: a coil command answering one telemetry (lockstep)

# Roles in HELLO
ROLE_HOST = 0
ROLE_BOARD = 1

# Status flags of the telemetry (uint16)
STATUS_COILS_ENABLED = 1 << 0   # at least one bridge is driving
STATUS_WATCHDOG = 1 << 1        # command watchdog tripped: all coils off
STATUS_OVERCURRENT = 1 << 2     # a coil current exceeded max_current: that bridge cut
STATUS_VOLTAGE_LIMITED = 1 << 3  # a command beyond max_voltage was saturated
STATUS_CONFIGURED = 1 << 4      # a CONFIG from the host is in force
STATUS_RX_ERRORS = 1 << 5       # the board has dropped corrupt frames since the last telemetry

# Flags of CONFIG / CONFIG_ACK (uint8, the payload's last byte)
CONFIG_GROUND_TRUTH = 1 << 0    # send GROUND_TRUTH after each telemetry (emulator extension)
CONFIG_LOCKSTEP = 1 << 1        # board time advances only on STEP answers (emulator extension)

# Error codes
ERR_BAD_CRC = 1
ERR_BAD_LENGTH = 2
ERR_UNKNOWN_ID = 3
ERR_CONFIG_REJECTED = 4
ERR_WATCHDOG = 5
ERR_OVERCURRENT = 6
ERR_BAD_VERSION = 7
ERROR_NAMES = {ERR_BAD_CRC: 'bad_crc', ERR_BAD_LENGTH: 'bad_length',
               ERR_UNKNOWN_ID: 'unknown_id', ERR_CONFIG_REJECTED: 'config_rejected',
               ERR_WATCHDOG: 'watchdog', ERR_OVERCURRENT: 'overcurrent',
               ERR_BAD_VERSION: 'bad_version'}

# Scales of the raw fields
VOLT_LSB = 1e-3          # V per count (int16 millivolts: +-32.767 V)
CURRENT_LSB = 1e-3       # A per count (int16 milliamps)
BUS_LSB = 1e-3           # V per count (uint16 millivolts)
HALL_COUNTS = 4096       # 12-bit Hall sensor over one turn
HALL_ZERO = 2048         # count of a straight joint on the emulator (calibrated on the fish)
GYRO_LSB_DPS = 1.0 / 65.5   # MPU6050 +-500 dps range: deg/s per count
ACCEL_LSB_G = 1.0 / 16384.0  # MPU6050 +-2 g range: g per count
MAX_VOLTAGE_WIRE = 32.767  # V, the largest voltage a command frame can carry

_COIL = struct.Struct('<BBhhh')          # enable mask, drive mode, 3 x mV
_TELEM = struct.Struct('<IHHHhhhhhhhhhHHH')  # t_us, 3 hall, 3 gyro, 3 accel, 3 mA, bus mV,
#                                              status, last command seq
_TRUTH = struct.Struct('<Iffffff')       # t_us, x, y, psi (m, m, rad), vx, vy, wz (body)
_HEART = struct.Struct('<IB')            # sender time us, state
_CONFIG = struct.Struct('<HHHHB')        # telemetry Hz, watchdog ms, max mV, max mA, flags
_ERROR = struct.Struct('<BHH')           # code, related sequence, count
_HELLO = struct.Struct('<BBI')           # protocol version, role, session id
_STEP = struct.Struct('<IBBhhh')         # t_us of the telemetry answered, then _COIL
_HEADER = struct.Struct('<BBBH')         # version, id, length, sequence number

PAYLOAD_LEN: Dict[int, int] = {
    MSG_COIL_COMMAND: _COIL.size, MSG_TELEMETRY: _TELEM.size, MSG_GROUND_TRUTH: _TRUTH.size,
    MSG_HEARTBEAT: _HEART.size, MSG_CONFIG: _CONFIG.size, MSG_CONFIG_ACK: _CONFIG.size,
    MSG_ERROR: _ERROR.size, MSG_HELLO: _HELLO.size, MSG_STEP: _STEP.size,
}


# ---------------------------------------------------------------------- frame checks
# CRC-32C (Castagnoli; iSCSI, RFC 3720 B.4), the frame check of protocol v2: these four
# constants are its only definition (the emulator, the bridge and docs/protocol.md use them).
CRC32C_POLY = 0x1EDC6F41    # generator, normal form (x^32 implied); processed reflected
CRC32C_INIT = 0xFFFFFFFF
CRC32C_XOROUT = 0xFFFFFFFF
CRC32C_CHECK = 0xE3069283   # CRC-32C of b'123456789', the catalogue's check value


def _reflect(x: int, bits: int) -> int:
    return int(f'{x:0{bits}b}'[::-1], 2)


def _crc32c_table() -> List[int]:
    poly = _reflect(CRC32C_POLY, 32)   # 0x82F63B78
    table = []
    for b in range(256):
        c = b
        for _ in range(8):
            c = (c >> 1) ^ poly if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE32C = _crc32c_table()


def crc32c(data: bytes) -> int:
    """CRC-32C: poly 0x1EDC6F41 reflected, init and xor-out 0xFFFFFFFF (table-driven, pure
    Python; its cost per frame is measured in docs/protocol.md)."""
    crc = CRC32C_INIT
    t = _TABLE32C
    for b in data:
        crc = t[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc ^ CRC32C_XOROUT


def _crc16_table() -> List[int]:
    table = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


_TABLE16 = _crc16_table()


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor): the frame
    check of protocol v1, kept only to recognise a v1 peer."""
    t = _TABLE16
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ t[((crc >> 8) ^ b) & 0xFF]
    return crc


@dataclass(frozen=True)
class FrameCheck:
    """The check field of a frame: ``size`` bytes (little-endian) holding ``func`` of the
    bytes it covers (version byte to payload end)."""

    name: str
    size: int
    func: Callable[[bytes], int]

    def truncated(self, size: int) -> 'FrameCheck':
        """The same check cut to its low ``size`` bytes: a weaker variant, only for measuring
        the parser's false acceptance (tests and bench/bench_protocol.py)."""
        if not 1 <= size <= self.size:
            raise ValueError(f'a truncated check needs 1..{self.size} bytes, got {size}')
        mask = (1 << (8 * size)) - 1
        return FrameCheck(f'{self.name} low {8 * size} bits', size,
                          lambda data: self.func(data) & mask)


CHECK = FrameCheck('CRC-32C', 4, crc32c)
CHECK_LEN = CHECK.size
OVERHEAD = HEADER_LEN + CHECK_LEN
MAX_FRAME = OVERHEAD + max(PAYLOAD_LEN.values())

# Protocol v1, frozen as it was (docs/protocol.md, "Version 1"): only to recognise a v1 peer.
V1_VERSION = 1
V1_CHECK = FrameCheck('CRC-16/CCITT-FALSE', 2, crc16)
V1_PAYLOAD_LEN: Dict[int, int] = {0x01: 8, 0x02: 34, 0x03: 28, 0x04: 5, 0x05: 9, 0x06: 9,
                                  0x07: 5}

# Sequence rules (SequenceRules): uint16 numbers; a frame at most SEQ_WINDOW - 1 ahead of the
# last accepted one of its id is new, anything else not equal to it is stale; RESYNC_RUN
# consecutive stale frames numbered one after another re-anchor the id (a sender that
# restarted without a HELLO reaching us).
SEQ_MOD = 1 << 16
SEQ_WINDOW = 1 << 15
RESYNC_RUN = 3


class ProtocolError(ValueError):
    """A message that cannot be encoded (out of range, wrong shape) or decoded."""


# ---------------------------------------------------------------------- messages
@dataclass
class CoilCommand:
    """Host -> board. volts: per joint, V (sent as int16 mV); enable: per joint;
    drive_mode: 0 cruise, 1 burst."""

    volts: Tuple[float, ...]
    enable: Tuple[bool, ...]
    drive_mode: int = 0


@dataclass
class Telemetry:
    """Board -> host, raw as the board reads it.

    t_us: board clock (uint32 us, wraps after 71.6 min); hall: 3 x 12-bit counts;
    gyro, accel: MPU6050 raw int16 (x, y, z); current_ma: 3 x int16 mA; bus_mv: uint16 mV;
    status: STATUS_* flags; last_cmd_seq: sequence number of the last coil command applied.
    """

    t_us: int
    hall: Tuple[int, int, int]
    gyro: Tuple[int, int, int]
    accel: Tuple[int, int, int]
    current_ma: Tuple[int, int, int]
    bus_mv: int
    status: int
    last_cmd_seq: int


@dataclass
class GroundTruth:
    """Emulator extension: head pose (m, m, rad) in odom and twist (m/s, m/s, rad/s) in
    base_link, at board time t_us."""

    t_us: int
    pose: Tuple[float, float, float]
    twist: Tuple[float, float, float]


@dataclass
class Heartbeat:
    """Both ways, 10 Hz. t_us: sender's clock; state: 0 idle, 1 driving, 2 watchdog."""

    t_us: int
    state: int = 0


@dataclass
class Config:
    """Host -> board (CONFIG) and board -> host (CONFIG_ACK, the values in force).

    telemetry_hz: 10..1000; watchdog_ms: 10..1000; max_voltage: V (0..32.767);
    max_current: A (0..32.767); ground_truth: ask for GROUND_TRUTH frames if the board has any;
    lockstep: the host runs in lockstep (in CONFIG_ACK: the board does). Both are bits of the
    flags byte (CONFIG_GROUND_TRUTH, CONFIG_LOCKSTEP).
    """

    telemetry_hz: int = 100
    watchdog_ms: int = 100
    max_voltage: float = BUS_VOLTAGE_V
    max_current: float = 12.0
    ground_truth: bool = True
    lockstep: bool = False

    def problems(self) -> List[str]:
        p = []
        if not 10 <= self.telemetry_hz <= 1000:
            p.append(f'telemetry_hz {self.telemetry_hz} outside [10, 1000]')
        if not 10 <= self.watchdog_ms <= 1000:
            p.append(f'watchdog_ms {self.watchdog_ms} outside [10, 1000]')
        for name in ('max_voltage', 'max_current'):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= MAX_VOLTAGE_WIRE):
                p.append(f'{name} {v} outside [0, {MAX_VOLTAGE_WIRE}]')
        return p


@dataclass
class ErrorReport:
    """Board -> host. code: ERR_*; seq: sequence number concerned (0 if none); count: how
    many of this error the board has seen (uint16, saturating)."""

    code: int
    seq: int = 0
    count: int = 0


@dataclass
class Hello:
    """Both ways (v2): the version handshake. version: the protocol the sender speaks;
    role: ROLE_HOST or ROLE_BOARD; session: uint32 the sender draws at random on each start
    (board boot, host connection). A HELLO with a new session resets the receiver's sequence
    history of that sender."""

    session: int
    role: int = ROLE_HOST
    version: int = VERSION


@dataclass
class StepCommand:
    """Host -> board, lockstep only: ``command`` answers the telemetry of board time ``t_us``
    (uint32 us, as that telemetry carried it); the board holds its previous command for its
    command delay, then applies this one and advances one telemetry period."""

    t_us: int
    command: CoilCommand


Message = Union[CoilCommand, Telemetry, GroundTruth, Heartbeat, Config, ErrorReport, Hello,
                StepCommand]


def _i16(x: float) -> int:
    return max(-32768, min(32767, int(round(x))))


def encode_payload(msg: Message, msg_id: Optional[int] = None) -> Tuple[int, bytes]:
    """(message id, payload bytes) of a message; ProtocolError if it cannot be sent."""
    if isinstance(msg, CoilCommand):
        return MSG_COIL_COMMAND, _COIL.pack(*_coil_fields(msg))
    if isinstance(msg, StepCommand):
        return MSG_STEP, _STEP.pack(msg.t_us & 0xFFFFFFFF, *_coil_fields(msg.command))
    if isinstance(msg, Telemetry):
        return MSG_TELEMETRY, _TELEM.pack(msg.t_us & 0xFFFFFFFF, *msg.hall, *msg.gyro,
                                          *msg.accel, *msg.current_ma, msg.bus_mv, msg.status,
                                          msg.last_cmd_seq & 0xFFFF)
    if isinstance(msg, GroundTruth):
        return MSG_GROUND_TRUTH, _TRUTH.pack(msg.t_us & 0xFFFFFFFF, *msg.pose, *msg.twist)
    if isinstance(msg, Heartbeat):
        return MSG_HEARTBEAT, _HEART.pack(msg.t_us & 0xFFFFFFFF, msg.state)
    if isinstance(msg, Config):
        p = msg.problems()
        if p:
            raise ProtocolError('invalid configuration: ' + '; '.join(p))
        mid = MSG_CONFIG if msg_id is None else msg_id
        flags = (CONFIG_GROUND_TRUTH if msg.ground_truth else 0) | (
            CONFIG_LOCKSTEP if msg.lockstep else 0)
        return mid, _CONFIG.pack(msg.telemetry_hz, msg.watchdog_ms,
                                 int(round(msg.max_voltage * 1000)),
                                 int(round(msg.max_current * 1000)), flags)
    if isinstance(msg, ErrorReport):
        return MSG_ERROR, _ERROR.pack(msg.code, msg.seq & 0xFFFF, min(msg.count, 0xFFFF))
    if isinstance(msg, Hello):
        if msg.role not in (ROLE_HOST, ROLE_BOARD) or not 0 <= msg.version <= 255:
            raise ProtocolError(f'a HELLO needs role 0 or 1 and a version byte, got {msg}')
        return MSG_HELLO, _HELLO.pack(msg.version, msg.role, msg.session & 0xFFFFFFFF)
    raise ProtocolError(f'cannot encode {type(msg).__name__}')


def _coil_fields(msg: CoilCommand) -> Tuple[int, ...]:
    """enable mask, drive mode and 3 x mV of a coil command; ProtocolError if unsendable."""
    if len(msg.volts) != N_JOINTS or len(msg.enable) != N_JOINTS:
        raise ProtocolError(f'a coil command needs {N_JOINTS} voltages and enables')
    mv = []
    for v in msg.volts:
        if not math.isfinite(v) or abs(v) > MAX_VOLTAGE_WIRE:
            raise ProtocolError(f'coil voltage {v} V is not finite or beyond '
                                f'{MAX_VOLTAGE_WIRE} V')
        mv.append(_i16(v / VOLT_LSB))
    mask = sum(1 << i for i, e in enumerate(msg.enable) if e)
    if msg.drive_mode not in (0, 1):
        raise ProtocolError(f'drive mode must be 0 or 1, got {msg.drive_mode}')
    return (mask, msg.drive_mode, *mv)


def _coil(mask: int, mode: int, mv) -> CoilCommand:
    return CoilCommand(tuple(m * VOLT_LSB for m in mv),
                       tuple(bool(mask >> i & 1) for i in range(N_JOINTS)), mode)


def decode_payload(msg_id: int, payload: bytes) -> Message:
    """The message of a frame whose length was checked; ProtocolError for an unknown id."""
    if msg_id == MSG_COIL_COMMAND:
        mask, mode, *mv = _COIL.unpack(payload)
        return _coil(mask, mode, mv)
    if msg_id == MSG_STEP:
        t_us, mask, mode, *mv = _STEP.unpack(payload)
        return StepCommand(t_us, _coil(mask, mode, mv))
    if msg_id == MSG_TELEMETRY:
        v = _TELEM.unpack(payload)
        return Telemetry(v[0], tuple(v[1:4]), tuple(v[4:7]), tuple(v[7:10]),
                         tuple(v[10:13]), v[13], v[14], v[15])
    if msg_id == MSG_GROUND_TRUTH:
        v = _TRUTH.unpack(payload)
        return GroundTruth(v[0], tuple(v[1:4]), tuple(v[4:7]))
    if msg_id == MSG_HEARTBEAT:
        return Heartbeat(*_HEART.unpack(payload))
    if msg_id in (MSG_CONFIG, MSG_CONFIG_ACK):
        hz, wd, mv, ma, flags = _CONFIG.unpack(payload)
        return Config(hz, wd, mv / 1000.0, ma / 1000.0, bool(flags & CONFIG_GROUND_TRUTH),
                      bool(flags & CONFIG_LOCKSTEP))
    if msg_id == MSG_ERROR:
        return ErrorReport(*_ERROR.unpack(payload))
    if msg_id == MSG_HELLO:
        version, role, session = _HELLO.unpack(payload)
        return Hello(session, role, version)
    raise ProtocolError(f'unknown message id 0x{msg_id:02x}')


def encode_frame(msg_id: int, seq: int, payload: bytes, check: FrameCheck = CHECK) -> bytes:
    """One frame around a payload (the payload length is not checked against the id).

    ``check`` other than CHECK makes a frame of a weaker variant (tests only)."""
    return _frame(VERSION, check, msg_id, seq, payload)


def encode_v1_frame(msg_id: int, seq: int, payload: bytes) -> bytes:
    """A frame of protocol v1 (CRC-16), as a v1 board sends it: for tests of the refusal."""
    return _frame(V1_VERSION, V1_CHECK, msg_id, seq, payload)


def _frame(version: int, check: FrameCheck, msg_id: int, seq: int, payload: bytes) -> bytes:
    if len(payload) > 255:
        raise ProtocolError('payload longer than 255 bytes')
    body = _HEADER.pack(version, msg_id, len(payload), seq & 0xFFFF) + payload
    return START + body + check.func(body).to_bytes(check.size, 'little')


def encode(msg: Message, seq: int, msg_id: Optional[int] = None) -> bytes:
    """The frame of a message with sequence number ``seq``."""
    mid, payload = encode_payload(msg, msg_id)
    return encode_frame(mid, seq, payload)


@dataclass
class Frame:
    """A frame that passed the checks: id, sequence number, payload and its raw bytes."""

    msg_id: int
    seq: int
    payload: bytes
    raw: bytes

    def message(self) -> Message:
        return decode_payload(self.msg_id, self.payload)


@dataclass
class LinkStats:
    """Counters of one receiving end (all monotonic)."""

    frames: int = 0          # frames delivered
    bytes: int = 0
    bad_crc: int = 0         # complete candidates whose check failed
    bad_length: int = 0
    bad_version: int = 0     # a version byte that is neither ours nor a valid v1 frame
    v1_frames: int = 0       # valid frames of protocol v1 (CRC-16 correct): a v1 peer
    unknown_id: int = 0
    skipped_bytes: int = 0   # bytes discarded while hunting for a start
    seq_duplicates: int = 0  # dropped: the sequence number of the last accepted frame again
    seq_stale: int = 0       # dropped: older than the last accepted frame of that id
    seq_gaps: int = 0        # events where the sequence number jumped ahead
    lost_frames: int = 0     # frames missing according to the sequence numbers
    seq_resyncs: int = 0     # ids re-anchored after RESYNC_RUN consecutive stale frames
    sessions: int = 0        # HELLOs that started a new session of the peer
    per_id: Dict[int, int] = field(default_factory=dict)

    def as_dict(self) -> Dict[str, int]:
        return {k: v for k, v in self.__dict__.items() if k != 'per_id'}


class SequenceRules:
    """The sequence rules of a receiver, per message id of one sender (uint16, wrapping).

    Against the last accepted number L of the frame's id, a frame numbered s with
    d = (s - L) mod 2^16 is: d = 0 a duplicate, dropped; 0 < d < 2^15 new, accepted, and
    d > 1 a gap of d - 1 lost frames; otherwise stale (sent before L), dropped. The first
    frame of an id anchors it. RESYNC_RUN stale frames of one id numbered one after another
    re-anchor it at the last of them (a sender that restarted and whose HELLO was lost). A
    HELLO with a session other than the peer's last one clears all of it first (a new session:
    the sender counts from anew).
    """

    def __init__(self, stats: LinkStats) -> None:
        self.stats = stats
        self.session: Optional[int] = None
        self._last: Dict[int, int] = {}
        self._run: Dict[int, Tuple[int, int]] = {}   # id -> (last stale seq, run length)

    def reset(self) -> None:
        self.session = None
        self._last.clear()
        self._run.clear()

    def admit(self, msg_id: int, seq: int, session: Optional[int] = None) -> bool:
        """True if the frame is to be delivered; counts what it is. ``session``: of a HELLO."""
        s = self.stats
        if session is not None and session != self.session:
            self.reset()
            self.session = session
            s.sessions += 1
        last = self._last.get(msg_id)
        if last is not None:
            d = (seq - last) % SEQ_MOD
            if d == 0:
                s.seq_duplicates += 1
                return False
            if d >= SEQ_WINDOW:
                prev = self._run.get(msg_id)
                run = prev[1] + 1 if prev and (seq - prev[0]) % SEQ_MOD == 1 else 1
                if run < RESYNC_RUN:
                    self._run[msg_id] = (seq, run)
                    s.seq_stale += 1
                    return False
                s.seq_resyncs += 1
            elif d > 1:
                s.seq_gaps += 1
                s.lost_frames += d - 1
        self._run.pop(msg_id, None)
        self._last[msg_id] = seq
        return True


class FrameParser:
    """Incremental parser: ``feed(data)`` returns the frames completed by ``data``.

    Never raises on input. A candidate start whose header is impossible (another version, a
    length that is not the id's) or whose check fails is counted and dropped, and the search
    resumes one byte after it, so no byte of a later valid frame is lost; a valid v1 frame is
    counted as such (and dropped the same way). Frames that pass go through the sequence rules
    (:class:`SequenceRules`). ``check``: the frame check (CHECK; a truncated one only to
    measure false acceptance).
    """

    def __init__(self, check: FrameCheck = CHECK) -> None:
        self.check = check
        self.buf = bytearray()
        self.stats = LinkStats()
        self.sequence = SequenceRules(self.stats)

    def reset(self) -> None:
        """Forget buffered bytes and sequence history (after a reconnect); keep counters."""
        self.buf.clear()
        self.sequence.reset()

    def feed(self, data: bytes) -> List[Frame]:
        self.stats.bytes += len(data)
        buf = self.buf
        buf += data
        out: List[Frame] = []
        pos = 0
        n = len(buf)
        cs = self.check.size
        while True:
            i = buf.find(START, pos)
            if i < 0:
                # Keep a trailing 0xA5: it may be the first half of a start.
                keep = 1 if n and buf[-1] == START[0] else 0
                self.stats.skipped_bytes += n - pos - keep
                pos = n - keep
                break
            self.stats.skipped_bytes += i - pos
            pos = i
            if n - i < HEADER_LEN:
                break
            ver, mid, length = buf[i + 2], buf[i + 3], buf[i + 4]
            if ver != VERSION:
                v1 = self._v1_frame(buf, i, n)
                if v1 is None:
                    break   # may be a v1 frame: wait for the rest
                if v1:
                    self.stats.v1_frames += 1
                else:
                    self.stats.bad_version += 1
                pos = i + 1
                continue
            expected = PAYLOAD_LEN.get(mid)
            if expected is None:
                self.stats.unknown_id += 1
                pos = i + 1
                continue
            if length != expected:
                self.stats.bad_length += 1
                pos = i + 1
                continue
            end = i + HEADER_LEN + length + cs
            if end > n:
                break
            sent = int.from_bytes(buf[end - cs:end], 'little')
            if self.check.func(buf[i + 2:end - cs]) != sent:
                self.stats.bad_crc += 1
                pos = i + 1
                continue
            seq = buf[i + 5] | buf[i + 6] << 8
            frame = Frame(mid, seq, bytes(buf[i + HEADER_LEN:end - cs]), bytes(buf[i:end]))
            pos = end
            session = frame.message().session if mid == MSG_HELLO else None
            if self.sequence.admit(mid, seq, session):
                out.append(frame)
                self.stats.frames += 1
                self.stats.per_id[mid] = self.stats.per_id.get(mid, 0) + 1
        del buf[:pos]
        return out

    @staticmethod
    def _v1_frame(buf: bytearray, i: int, n: int) -> Optional[bool]:
        """Is the candidate at i a valid v1 frame? None: not known until more bytes come."""
        if buf[i + 2] != V1_VERSION or V1_PAYLOAD_LEN.get(buf[i + 3]) != buf[i + 4]:
            return False
        end = i + HEADER_LEN + buf[i + 4] + V1_CHECK.size
        if end > n:
            return None
        return V1_CHECK.func(buf[i + 2:end - 2]) == buf[end - 2] | buf[end - 1] << 8


class Sequencer:
    """Sequence numbers of one sender, one counter per message id (uint16, wrapping)."""

    def __init__(self) -> None:
        self._next: Dict[int, int] = {}

    def next(self, msg_id: int) -> int:
        s = self._next.get(msg_id, 0)
        self._next[msg_id] = (s + 1) % SEQ_MOD
        return s

    def frame(self, msg: Message, msg_id: Optional[int] = None) -> bytes:
        mid, payload = encode_payload(msg, msg_id)
        return encode_frame(mid, self.next(mid), payload)


class ClockMap:
    """Maps the board clock (uint32 us, wrapping) to host time (s).

    The offset host - board is estimated as the smallest seen over the samples of the last
    ``window_s`` seconds of board time (the transport only ever delays a frame), so a delayed
    frame does not shift the map:

        offset(t_b) = min { host_rx,k - t_b,k : t_b - window_s < t_b,k <= t_b }
        host(t_b) = t_b + offset(t_b)

    The window is one of board time, not of samples, so lost frames do not lengthen it: it
    lets the map follow a slow drift of the board's crystal, and a board clock that loses time
    against the host (an emulator that fell behind the wall clock and gave the lost time up)
    within window_s. With a window of 500 samples the map held the old offset for 500 frames,
    5 s at 100 Hz and 7.8 s when a link with 1 % corrupted bytes let 64 % of the telemetry
    through, and every joint state meanwhile was stamped that lost time in the past (the
    joint controllers took them for stale and switched the coils off: docs/control.md). The
    running minimum is kept in a monotonic deque (O(1) amortised per sample). Explicit
    times: the caller passes the host receive time of each frame. When a less delayed frame
    lowers the offset, host times are kept increasing (never before the previous one plus
    1 us) so consumers never see time go backwards.
    """

    def __init__(self, window_s: float = 1.0) -> None:
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f'window_s must be finite and > 0, got {window_s!r}')
        self.window_s = float(window_s)
        self._mins: Deque[Tuple[float, float]] = deque()   # (board s, offset), offsets rising
        self._last_raw: Optional[int] = None
        self._wraps = 0
        self._last_out: Optional[Tuple[float, float]] = None   # (board s, host s)

    def reset(self) -> None:
        """A new connection (the board may have restarted): forget everything."""
        self._mins.clear()
        self._last_raw = None
        self._wraps = 0
        self._last_out = None

    def board_seconds(self, t_us: int) -> float:
        """Unwrapped board time (s) of a raw uint32 us stamp."""
        return self.board_us(t_us) * 1e-6

    def board_us(self, t_us: int) -> int:
        """Unwrapped board time (integer us) of a raw uint32 us stamp."""
        if self._last_raw is not None and t_us < self._last_raw and \
                self._last_raw - t_us > 0x80000000:
            self._wraps += 1
        self._last_raw = t_us
        return self._wraps * 2 ** 32 + t_us

    @property
    def offset(self) -> Optional[float]:
        """The current offset host - board (s), None before any sample."""
        return self._mins[0][1] if self._mins else None

    def to_host(self, t_us: int) -> Optional[float]:
        """Host time (s) of a board stamp with the current map (None before any sample)."""
        if not self._mins:
            return None
        return self.board_seconds(t_us) + self._mins[0][1]

    def update(self, t_us: int, host_rx: float) -> float:
        """Host time (s) of board stamp t_us received at host_rx (s)."""
        tb = self.board_seconds(t_us)
        off = host_rx - tb
        mins = self._mins
        while mins and mins[-1][1] >= off:
            mins.pop()
        mins.append((tb, off))
        while mins[0][0] <= tb - self.window_s:
            mins.popleft()
        out = tb + mins[0][1]
        if self._last_out is not None and tb > self._last_out[0]:
            out = max(out, self._last_out[1] + 1e-6)
        self._last_out = (tb, out)
        return out
