"""Parameter declaration with descriptors: every parameter has a description and a range.

Out-of-range and NaN values are refused by rclpy's range check with a reason; extra checks
(e.g. a choice among strings) go through ``add_validator``.
"""

from typing import Any, Callable, Optional, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node

from .spec import ParamSpec


def declare(node: Node, name: str, default, description: str,
            lo: Optional[float] = None, hi: Optional[float] = None,
            choices: Optional[Sequence[str]] = None, read_only: bool = False,
            unit: str = ''):
    """Declare ``name`` with a descriptor and return its value.

    ``lo``/``hi`` give a FloatingPointRange (float default) or IntegerRange (int default);
    ``choices`` restricts a string parameter. An override outside them raises with the reason.
    """
    text = f'{description} [{unit}]' if unit else description
    desc = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None and hi is not None:
        if isinstance(default, bool):
            raise TypeError('a range makes no sense for a bool parameter')
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
    if choices is not None:
        desc.additional_constraints = 'one of: ' + ', '.join(choices)
    value = node.declare_parameter(name, default, desc).value
    if choices is not None:
        if value not in choices:
            raise InvalidParameterValueException(name, value,
                                                 f'must be one of {list(choices)}')
        add_validator(node, name,
                      lambda v: None if v in choices else f'must be one of {list(choices)}')
    return value


def declare_spec(node: Node, spec: ParamSpec, default: Any = None) -> Any:
    """Declare the parameter ``spec`` describes (its default, or ``default`` if given: a
    default that depends on another parameter) and return its value."""
    return declare(node, spec.name, spec.default if default is None else default,
                   spec.description, spec.lo, spec.hi, spec.choices, spec.read_only, spec.unit)


def add_validator(node: Node, name: str, check: Callable[[object], Optional[str]]) -> None:
    """Refuse runtime sets of ``name`` for which ``check(value)`` returns a reason."""

    def on_set(params):
        for p in params:
            if p.name == name:
                reason = check(p.value)
                if reason:
                    return SetParametersResult(successful=False, reason=f'{name}: {reason}')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
