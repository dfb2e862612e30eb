"""Node parameters as data: name, default, description, unit and admissible values (ROS-free).

A node declares each parameter from its :class:`ParamSpec` (``tuna_common.params.
declare_spec``: the descriptor's description and range come from the spec), and the launcher's
configuration check (``tuna_bringup.config.validate``) asks the same spec, through
:meth:`ParamSpec.problem`, about every value it would hand a node, so what a node would
refuse is refused before any process starts.
"""

from dataclasses import dataclass
import math
from typing import Any, Dict, Iterable, Optional, Tuple


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter. ``lo``/``hi``: closed range of a number (a FloatingPointRange or
    IntegerRange in the descriptor); ``choices``: the strings a string parameter may take."""

    name: str
    default: Any
    description: str
    lo: Optional[float] = None
    hi: Optional[float] = None
    choices: Optional[Tuple[str, ...]] = None
    unit: str = ''
    read_only: bool = True

    def problem(self, value: Any) -> str:
        """Why the node would refuse ``value`` ('' if it would take it): the type rclpy
        requires (that of the default), the range and the choices."""
        kind = _kind(self.default)
        if _kind(value) != kind:
            return f'must be {_KIND_TEXT[kind]} (got {value!r})'
        if self.lo is not None and self.hi is not None:
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and self.lo <= value <= self.hi):
                unit = f' {self.unit}' if self.unit else ''
                return f'= {value!r} is outside [{_text(self.lo)}, {_text(self.hi)}]{unit}'
        if self.choices is not None and value not in self.choices:
            return f'must be one of {", ".join(self.choices)} (got {value!r})'
        return ''


_KIND_TEXT = {'bool': 'true or false', 'int': 'an integer', 'float': 'a floating-point number',
              'str': 'a string', 'float[]': 'a list of floating-point numbers',
              'str[]': 'a list of strings', 'int[]': 'a list of integers',
              'bool[]': 'a list of true/false', '?': 'a parameter value'}


def _text(x: float) -> str:
    return str(x) if isinstance(x, int) else f'{x:.6g}'


def _kind(value: Any) -> str:
    """The ROS parameter type of ``value``, as rclpy infers it."""
    for t, name in ((bool, 'bool'), (int, 'int'), (float, 'float'), (str, 'str')):
        if isinstance(value, t):
            return name
    if isinstance(value, (list, tuple)) and value:
        kinds = {_kind(v) for v in value}
        return kinds.pop() + '[]' if len(kinds) == 1 else '?'
    return '?'


def table(specs: Iterable[ParamSpec]) -> Dict[str, ParamSpec]:
    """name -> spec, refusing a name given twice."""
    out: Dict[str, ParamSpec] = {}
    for s in specs:
        if s.name in out:
            raise ValueError(f'parameter {s.name} specified twice')
        out[s.name] = s
    return out
