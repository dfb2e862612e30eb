"""Gait changes while the fish swims: merging a partial gait into the current one, and a run's
schedule of changes (ROS-free).

A change names only what changes: any of the gait keys (``frequency`` Hz, ``phase_lag`` rad,
``amplitudes`` rad, ``offsets`` rad, ``drive_mode``) and a heading (a target in rad to hold from
then on, or ``'off'``); the rest stays as it is (:func:`merge`). A schedule is a list of
changes, each ``at`` a time in s since the start of the run, strictly increasing. It is checked
as a whole before it runs (:func:`problems`): every gait it leads to is checked with the CPG's
own :func:`tuna_cpg.cpg.validate_command`, so an entry the CPG would refuse at its time is
refused before anything starts. The CPG node applies the entries at their time on its own
clock (:class:`Schedule`: simulated time in lockstep, so a scheduled run is deterministic).

The node gets its schedule as a JSON text (:func:`to_json`, :func:`from_json`): a list of
``{"at": s, "gait": {...}, "heading": rad | "off"}`` in the node's units (phase lag in rad).
"""

from dataclasses import dataclass, field
import json
import math
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from .cpg import DRIVE_MODES, GaitCommand, validate_command

GAIT_KEYS = ('frequency', 'phase_lag', 'amplitudes', 'offsets', 'drive_mode')
ENTRY_KEYS = ('at', 'gait', 'heading')
HEADING_OFF = 'off'
HEADING_LIMIT_RAD = math.pi   # |heading target| <= pi (the cpg's heading_target range)


@dataclass(frozen=True)
class Heading:
    """What the heading loop does: ``mode`` off or heading (hold ``target`` rad, relative to
    the heading at the start)."""

    mode: str = HEADING_OFF
    target: float = 0.0


@dataclass(frozen=True)
class Entry:
    """One change of a schedule: at ``at`` s since the start, the ``gait`` keys given (node
    units) and, unless None, the heading."""

    at: float
    gait: Dict[str, Any] = field(default_factory=dict)
    heading: Optional[Heading] = None

    @property
    def at_ns(self) -> int:
        return int(round(self.at * 1e9))


@dataclass(frozen=True)
class Segment:
    """A stretch of a run with one commanded gait and heading: [start, end) s since the start
    (end None: to the end of the run); ``entry`` is the 1-based schedule entry that began it
    (0: the run's initial gait)."""

    start: float
    end: Optional[float]
    gait: GaitCommand
    heading: Heading
    entry: int = 0


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def command_values(cmd: GaitCommand) -> Dict[str, Any]:
    """A command as the gait keys (node units)."""
    return {'frequency': float(cmd.frequency_hz), 'phase_lag': float(cmd.phase_lag_rad),
            'amplitudes': [float(a) for a in cmd.amplitudes],
            'offsets': [float(o) for o in cmd.offsets], 'drive_mode': cmd.drive_mode}


def change_problems(changes: Mapping[str, Any]) -> List[str]:
    """Why a partial gait cannot even be merged: an unknown key or a value of the wrong type
    (ranges are the CPG's, see :func:`validate_command`)."""
    out = []
    for key, value in changes.items():
        if key not in GAIT_KEYS:
            out.append(f'unknown gait key {key!r} (known: {", ".join(GAIT_KEYS)})')
        elif key in ('frequency', 'phase_lag'):
            if not _number(value):
                out.append(f'{key} must be a finite number (got {value!r})')
        elif key in ('amplitudes', 'offsets'):
            if (not isinstance(value, (list, tuple)) or not value
                    or not all(_number(v) for v in value)):
                out.append(f'{key} must be a list of numbers, one per joint (got {value!r})')
        elif key == 'drive_mode' and value not in DRIVE_MODES:
            out.append(f'drive_mode must be one of {", ".join(DRIVE_MODES)} (got {value!r})')
    return out


def merge(cmd: GaitCommand, changes: Mapping[str, Any]) -> GaitCommand:
    """``cmd`` with the given gait keys replaced (only those; node units). Raises ValueError
    for a change that cannot be merged (:func:`change_problems`); whether the CPG takes the
    result is :func:`validate_command`'s to say."""
    why = change_problems(changes)
    if why:
        raise ValueError('; '.join(why))
    v = command_values(cmd)
    v.update(changes)
    return GaitCommand(float(v['frequency']), float(v['phase_lag']),
                       tuple(float(a) for a in v['amplitudes']),
                       tuple(float(o) for o in v['offsets']), v['drive_mode'])


def heading_problem(value: Any) -> str:
    if value == HEADING_OFF:
        return ''
    if not _number(value) or abs(value) > HEADING_LIMIT_RAD:
        return (f'heading must be a number of rad in [-pi, pi] or {HEADING_OFF!r} '
                f'(got {value!r})')
    return ''


def parse(data: Any) -> Tuple[List[Entry], List[str]]:
    """Entries from a list of mappings ``{at, gait, heading}`` (node units), and every reason
    an entry is malformed (its keys and types; :func:`problems` checks the gaits)."""
    if data is None or data == []:
        return [], []
    if not isinstance(data, list):
        return [], [f'the schedule must be a list of entries (got {type(data).__name__})']
    entries, out = [], []
    for i, item in enumerate(data, 1):
        where = f'schedule entry {i}'
        if not isinstance(item, Mapping):
            out.append(f'{where} must be a mapping with at and gait and/or heading')
            continue
        bad = [k for k in item if k not in ENTRY_KEYS]
        if bad:
            out.append(f'{where}: unknown key(s) {", ".join(map(repr, bad))} '
                       f'(known: {", ".join(ENTRY_KEYS)})')
        at = item.get('at')
        if not _number(at) or at < 0:
            out.append(f'{where}: at must be a time in s since the start, >= 0 (got {at!r})')
            continue
        gait = item.get('gait', {})
        if gait is None:
            gait = {}
        if not isinstance(gait, Mapping):
            out.append(f'{where} (at {at:g} s): gait must be a mapping of gait keys')
            continue
        why = change_problems(gait)
        out.extend(f'{where} (at {at:g} s): {w}' for w in why)
        heading = None
        if 'heading' in item:
            w = heading_problem(item['heading'])
            if w:
                out.append(f'{where} (at {at:g} s): {w}')
            else:
                h = item['heading']
                heading = (Heading() if h == HEADING_OFF else Heading('heading', float(h)))
        if not gait and 'heading' not in item:
            out.append(f'{where} (at {at:g} s): changes nothing (give gait and/or heading)')
        if not why:
            entries.append(Entry(float(at), dict(gait), heading))
    return entries, out


def problems(entries: Sequence[Entry], initial: GaitCommand, limits: Any = None,
             end: Optional[float] = None) -> List[str]:
    """Every reason the schedule must be refused: times not strictly increasing, an entry at
    or after the run's ``end`` (s, None: no end), and each gait it leads to that the CPG would
    refuse (validate_command against ``limits``, a CpgConfig or GaitLimits)."""
    out = []
    cmd = initial
    last = None
    for i, e in enumerate(entries, 1):
        where = f'schedule entry {i} (at {e.at:g} s)'
        if last is not None and e.at_ns <= last.at_ns:
            out.append(f'{where}: times must increase (the entry before is at {last.at:g} s)')
        if end is not None and end > 0 and e.at >= end:
            out.append(f'{where}: not before the end of the run ({end:g} s)')
        last = e
        try:
            cmd = merge(cmd, e.gait)
        except ValueError as exc:
            out.append(f'{where}: {exc}')
            continue
        out.extend(f'{where}: the cpg would refuse the gait: {r}'
                   for r in validate_command(cmd, limits))
    return out


def to_json(entries: Sequence[Entry]) -> str:
    """The node's ``schedule`` parameter ('' for none)."""
    if not entries:
        return ''
    items = []
    for e in entries:
        d: Dict[str, Any] = {'at': e.at}
        if e.gait:
            d['gait'] = dict(e.gait)
        if e.heading is not None:
            d['heading'] = (HEADING_OFF if e.heading.mode == HEADING_OFF
                            else e.heading.target)
        items.append(d)
    return json.dumps(items, sort_keys=True)


def from_json(text: str) -> Tuple[List[Entry], List[str]]:
    """Entries from the node's ``schedule`` parameter, and why it is malformed."""
    if not text.strip():
        return [], []
    try:
        data = json.loads(text)
    except ValueError as exc:
        return [], [f'the schedule is not valid JSON: {exc}']
    return parse(data)


def segments(entries: Sequence[Entry], initial: GaitCommand,
             heading: Heading = Heading(), end: Optional[float] = None) -> List[Segment]:
    """The stretches of a run with this schedule, each with its commanded gait and heading
    (the entries must have passed :func:`problems`)."""
    out = [Segment(0.0, None, initial, heading, 0)]
    for i, e in enumerate(entries, 1):
        prev = out[-1]
        gait = merge(prev.gait, e.gait)
        out[-1] = Segment(prev.start, e.at, prev.gait, prev.heading, prev.entry)
        out.append(Segment(e.at, None, gait, e.heading or prev.heading, i))
    if end is not None:
        last = out[-1]
        out[-1] = Segment(last.start, end, last.gait, last.heading, last.entry)
    return out


class Schedule:
    """The entries not yet applied, handed out when their time has come: :meth:`due` with the
    time since the start (ns, integer: what is due does not depend on round-off)."""

    def __init__(self, entries: Sequence[Entry]) -> None:
        self._entries = list(entries)   # in order (problems() refuses any other)
        self._next = 0

    def __len__(self) -> int:
        return len(self._entries) - self._next

    def due(self, elapsed_ns: int) -> List[Tuple[int, Entry]]:
        """(1-based index, entry) of every entry with at <= elapsed, in order; each once."""
        out = []
        while self._next < len(self._entries) and \
                self._entries[self._next].at_ns <= elapsed_ns:
            self._next += 1
            out.append((self._next, self._entries[self._next - 1]))
        return out
