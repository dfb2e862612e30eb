"""The firmware's C core (firmware/core: protocol, watchdog, limits, telemetry, lockstep;
docs/firmware.md) compiled for the host as a shared library, and its ctypes binding: the
structures of tj_board.h and tj_protocol.h and the functions the emulator's board
(:class:`tuna_sim.board.Board`) calls. Nothing of the board's logic is here.

The shared library is firmware/build/host/libtunacore.so, built with make on first use
(gcc); ``TUNA_FIRMWARE_DIR`` names the firmware folder when this module is not under the
repository (it is found by walking up from this file, so the installed copy finds it too).
"""

from __future__ import annotations

import ctypes
import os
import subprocess
from typing import Optional

_U8, _U16, _I16, _U32, _U64 = (ctypes.c_uint8, ctypes.c_uint16, ctypes.c_int16,
                               ctypes.c_uint32, ctypes.c_uint64)
STATS_FIELDS = ('frames', 'bytes', 'bad_crc', 'bad_length', 'bad_version', 'v1_frames',
                'unknown_id', 'skipped_bytes', 'seq_duplicates', 'seq_stale', 'seq_gaps',
                'lost_frames', 'seq_resyncs', 'sessions')


class Sensors(ctypes.Structure):
    _fields_ = [('hall', _U16 * 3), ('gyro', _I16 * 3), ('accel', _I16 * 3),
                ('current_ma', _I16 * 3), ('bus_mv', _U16)]


class Drive(ctypes.Structure):
    _fields_ = [('mv', _I16 * 3), ('on_mask', _U8), ('drive_mode', _U8)]


class Params(ctypes.Structure):
    _fields_ = [('session', _U32), ('bus_mv', _U16), ('tick_us', _U16),
                ('stop_counts', _U16), ('hall_zero', _U16 * 3), ('has_ground_truth', _U8),
                ('lockstep', _U8), ('command_delay_ticks', _U16)]


class Counters(ctypes.Structure):
    _fields_ = [(n, _U32) for n in ('commands', 'voltage_limited', 'overcurrent_ticks',
                                    'stop_cuts', 'configs', 'configs_rejected',
                                    'telemetry_sent', 'trips', 'hellos')] + [
        ('last_trip_cmd_us', _U64), ('last_trip_us', _U64), ('tx_bytes', _U32),
        ('steps', _U32), ('resends', _U32), ('stale_steps', _U32)]


class Stats(ctypes.Structure):
    _fields_ = [(n, _U32) for n in STATS_FIELDS]


class CoreConfig(ctypes.Structure):
    _fields_ = [('telemetry_hz', _U16), ('watchdog_ms', _U16), ('max_mv', _U16),
                ('max_ma', _U16), ('flags', _U8)]


class CoreTelemetry(ctypes.Structure):
    _fields_ = [('t_us', _U32), ('hall', _U16 * 3), ('gyro', _I16 * 3), ('accel', _I16 * 3),
                ('current_ma', _I16 * 3), ('bus_mv', _U16), ('status', _U16),
                ('last_cmd_seq', _U16)]


WRITE_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.POINTER(_U8), ctypes.c_size_t)
HOOK_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.POINTER(CoreTelemetry))


def firmware_dir() -> str:
    """The repository's firmware/ folder (TUNA_FIRMWARE_DIR, else up from this file)."""
    env = os.environ.get('TUNA_FIRMWARE_DIR')
    if env:
        return env
    d = os.path.dirname(os.path.abspath(__file__))
    while d != os.path.dirname(d):
        if os.path.isfile(os.path.join(d, 'firmware', 'core', 'tj_board.h')):
            return os.path.join(d, 'firmware')
        d = os.path.dirname(d)
    raise FileNotFoundError('firmware/ not found above this module: set TUNA_FIRMWARE_DIR')


_lib: Optional[ctypes.CDLL] = None


def core_library() -> ctypes.CDLL:
    """The firmware core as a host shared library (make builds it when out of date)."""
    global _lib
    if _lib is not None:
        return _lib
    fw = firmware_dir()
    run = subprocess.run(['make', '-s', '-C', fw, 'build/host/libtunacore.so'],
                         capture_output=True, text=True, timeout=300)
    if run.returncode != 0:
        raise RuntimeError(f'building the firmware core failed:\n{run.stdout}{run.stderr}')
    lib = ctypes.CDLL(os.path.join(fw, 'build', 'host', 'libtunacore.so'))
    vp = ctypes.c_void_p
    sig = {
        'tjh_board_size': ([], ctypes.c_size_t),
        'tj_board_init': ([vp, ctypes.POINTER(Params), WRITE_FN, vp], None),
        'tj_board_set_telemetry_hook': ([vp, HOOK_FN, vp], None),
        'tj_board_boot': ([vp, ctypes.POINTER(Sensors)], None),
        'tj_board_receive': ([vp, ctypes.c_char_p, ctypes.c_size_t], ctypes.c_size_t),
        'tj_board_ticks_due': ([vp], _U32),
        'tj_board_resend': ([vp], None),
        'tj_board_period_ticks': ([vp, ctypes.POINTER(CoreConfig)], _U32),
        'tjh_board_in_resend': ([vp], ctypes.c_int),
        'tjh_board_waiting': ([vp], ctypes.c_int),
        'tj_board_tick_begin': ([vp, ctypes.POINTER(Sensors), ctypes.POINTER(Drive)], None),
        'tj_board_tick_end': ([vp, ctypes.POINTER(Sensors)], None),
        'tj_board_tick_end_silent': ([vp], None),
        'tj_board_telemetry_due': ([vp], ctypes.c_int),
        'tj_board_send': ([vp, _U8, ctypes.c_char_p, _U8], None),
        'tj_board_status': ([vp], _U16),
        'tj_board_coils_enabled': ([vp], ctypes.c_int),
        'tjh_board_counters': ([vp], ctypes.POINTER(Counters)),
        'tjh_board_stats': ([vp], ctypes.POINTER(Stats)),
        'tjh_board_config': ([vp], ctypes.POINTER(CoreConfig)),
        'tjh_board_configured': ([vp], ctypes.c_int),
        'tjh_board_t_us': ([vp], _U64),
        'tjh_board_last_cmd_seq': ([vp], _U16),
        'tjh_board_last_cmd_us': ([vp], _U64),
        'tjh_board_set_config': ([vp, ctypes.POINTER(CoreConfig)], None),
        'tjh_board_peer_session': ([vp], ctypes.c_int64),
    }
    for name, (args, res) in sig.items():
        f = getattr(lib, name)
        f.argtypes, f.restype = args, res
    _lib = lib
    return lib


class _StatsView:
    """The core parser's counters under protocol.LinkStats' names."""

    def __init__(self, ptr) -> None:
        self._ptr = ptr

    def as_dict(self):
        s = self._ptr.contents
        return {n: int(getattr(s, n)) for n in STATS_FIELDS}

    def __getattr__(self, name):
        if name in STATS_FIELDS:
            return int(getattr(self._ptr.contents, name))
        raise AttributeError(name)


class _SequenceView:
    def __init__(self, lib, board) -> None:
        self._lib, self._b = lib, board

    @property
    def session(self) -> Optional[int]:
        s = int(self._lib.tjh_board_peer_session(self._b))
        return None if s < 0 else s


class ParserView:
    """What the emulator and the tests read of protocol.FrameParser: stats, sequence."""

    def __init__(self, lib, board) -> None:
        self.stats = _StatsView(lib.tjh_board_stats(board))
        self.sequence = _SequenceView(lib, board)
