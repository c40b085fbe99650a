"""One declarative parameter schema per node (issue 13), in the spirit of
generate_parameter_library's YAML in ros2_controllers.

A node's schema is a tuple of :class:`Param` defined once at module level (its
``PARAMETERS``).  From it come

* the declarations, with their ``ParameterDescriptor`` (description, read-only flag,
  range or choices): :func:`declare_parameters`, which returns the validated values by
  name; every error is a :class:`~ros_plumbing.node_main.NodeConfigError` that names the
  parameter, so a bad value stops the node at start-up with exit code 2;
* the live set (the parameters a running node applies: ``live=True``, :func:`live_names`)
  and the runtime validation of a change of one: its ``validator`` is the same code at
  start-up and at runtime (:func:`ros_plumbing.parameters.refuse_live_changes`);
* the README's parameter tables (:func:`markdown_table`, stack_bringup.parameter_docs).

Validation at start-up, in this order: rclpy's type and range check, ``choices``,
finiteness of floats (scalars and arrays; NaN allowed with ``allow_nan``), then the
``validator``.  At runtime rclpy checks the type and range, and the ``validator`` runs;
a check of a change as a whole stays the node's (``check_live_change``).  Checks that
span several parameters (joint-limit arrays against the robot's axes, one bit rate
against another) stay in the node, after the declarations.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from .node_main import NodeConfigError

_T = Parameter.Type


@dataclass(frozen=True)
class Param:
    """One parameter of a node: its name, its default (a value, or a ``Parameter.Type``
    for a parameter without one: its value is then ``None`` unless it was set), its
    description, a range (``lo``, ``hi``: numbers, enforced by rclpy) or ``choices``
    (strings), whether NaN is allowed (floats are finite otherwise), whether it is
    read-only (it can never change in a running node) or ``live`` (the node applies a
    change while running; neither: start-up only, a change is refused with the reason),
    a ``validator`` (value -> '' or the problem, without the parameter's name) run at
    start-up and, for a live parameter, on every change, and ``empty`` (array
    parameters): what an empty or unset value means; its value is then a list, never
    ``None``."""
    name: str
    default: object
    description: str
    lo: float | int | None = None
    hi: float | int | None = None
    choices: tuple | None = None
    allow_nan: bool = False
    read_only: bool = False
    live: bool = False
    validator: Callable[[object], str] | None = None
    empty: str = ""

    def __post_init__(self):
        if self.read_only and self.live:
            raise ValueError(f"{self.name}: a parameter cannot be read-only and live")
        if (self.lo is None) != (self.hi is None):
            raise ValueError(f"{self.name}: a range needs both lo and hi")

    def but(self, **changes) -> "Param":
        """This parameter with some fields changed (a shared parameter in one node)."""
        return dataclasses.replace(self, **changes)

    @property
    def type(self) -> Parameter.Type:
        """The ROS parameter type."""
        if isinstance(self.default, Parameter.Type):
            return self.default
        return Parameter.Type.from_parameter_value(self.default)

    @property
    def explained(self) -> str:
        """The description, with what an empty value means."""
        return self.description + (f" Empty: {self.empty}." if self.empty else "")

    @property
    def full_description(self) -> str:
        """The descriptor's description: :attr:`explained` and the choices."""
        return self.explained + (f" One of {list(self.choices)}." if self.choices else "")

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(description=self.full_description, read_only=self.read_only)
        if self.choices:
            desc.additional_constraints = "one of: " + ", ".join(self.choices)
        if self.lo is not None:
            if self.type == _T.DOUBLE:
                desc.floating_point_range = [FloatingPointRange(from_value=float(self.lo), to_value=float(self.hi),
                                                                step=0.0)]
            elif self.type == _T.INTEGER:
                desc.integer_range = [IntegerRange(from_value=int(self.lo), to_value=int(self.hi), step=1)]
        return desc

    def normalized(self, value):
        """The value as the node gets it: an array with ``empty`` as a list."""
        if self.empty:
            return list(value or [])
        return value

    def problem(self, value) -> str:
        """'' or what is wrong with ``value`` at start-up, naming the parameter."""
        if self.choices is not None and value is not None and value not in self.choices:
            return f"parameter {self.name}: {value!r} is not one of {list(self.choices)}"
        if isinstance(value, float) and not math.isfinite(value) and not (self.allow_nan and math.isnan(value)):
            return f"parameter {self.name}: must be finite, got {value!r}"
        if self.type == _T.DOUBLE_ARRAY and value is not None and not self.allow_nan and not all(
                isinstance(v, (int, float)) and math.isfinite(v) for v in value):
            return f"parameter {self.name}: must be finite numbers, got {list(value)!r}"
        return self.validation(value)

    def validation(self, value) -> str:
        """'' or the validator's problem with ``value``, naming the parameter (at start-up
        and for every change of a live parameter)."""
        if self.validator is None or value is None:
            return ""
        why = self.validator(value)
        return f"parameter {self.name}: {why}" if why else ""


def rejects(parse: Callable, *errors: type[Exception]) -> Callable[[object], str]:
    """A validator from a function that raises one of ``errors`` on a bad value (its
    message is the problem)."""
    def validator(value) -> str:
        try:
            parse(value)
        except errors as exc:
            return str(exc)
        return ""
    return validator


def declare_param(node: Node, param: Param, default=None):
    """Declare one parameter and return its validated value (``default``, when given,
    replaces the schema's: a default that depends on the robot description)."""
    try:
        value = node.declare_parameter(param.name, param.default if default is None else default,
                                       param.descriptor()).value
    except Exception as exc:      # rclpy raises on out-of-range or wrongly typed overrides
        raise NodeConfigError(f"parameter {param.name}: {exc}") from None
    value = param.normalized(value)
    why = param.problem(value)
    if why:
        raise NodeConfigError(why)
    return value


def declare_parameters(node: Node, schema: tuple[Param, ...], defaults: dict | None = None) -> dict:
    """Declare every parameter of ``schema`` on ``node``, in order, and return their
    validated values by name.  ``defaults`` replaces the schema's default of some
    (by name)."""
    defaults = defaults or {}
    return {p.name: declare_param(node, p, defaults.get(p.name)) for p in schema}


def live_names(schema: tuple[Param, ...]) -> tuple[str, ...]:
    """The names of the live parameters of ``schema``."""
    return tuple(p.name for p in schema if p.live)


def check_names(schema: tuple[Param, ...]) -> None:
    """A schema names each parameter once (ValueError otherwise)."""
    names = [p.name for p in schema]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"parameters declared twice: {twice}")


# ------------------------------------------------------------------ documentation
_TYPE_NAMES = {_T.BOOL: "bool", _T.INTEGER: "int", _T.DOUBLE: "double", _T.STRING: "string",
               _T.BOOL_ARRAY: "bool[]", _T.INTEGER_ARRAY: "int[]", _T.DOUBLE_ARRAY: "double[]",
               _T.STRING_ARRAY: "string[]", _T.BYTE_ARRAY: "byte[]"}


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("<", "&lt;").replace("\n", " ")


def _default_text(p: Param) -> str:
    if isinstance(p.default, Parameter.Type):
        return "`[]`" if p.empty else "unset"
    if isinstance(p.default, str):
        return f'`"{p.default}"`'
    if isinstance(p.default, bool):
        return f"`{str(p.default).lower()}`"
    if isinstance(p.default, (list, tuple)):
        return "`[" + ", ".join(str(v) for v in p.default) + "]`"
    return f"`{p.default!r}`"


def _range_text(p: Param) -> str:
    if p.choices:
        return ", ".join(f"`{c}`" for c in p.choices)
    if p.lo is not None:
        return f"[{p.lo:g}, {p.hi:g}]"
    return ""


def _kind_text(p: Param) -> str:
    return "read-only" if p.read_only else "live" if p.live else "start-up"


def markdown_table(schema: tuple[Param, ...]) -> str:
    """A Markdown table of ``schema``: name, type, default, range or choices, read-only /
    live / start-up (a change refused with the reason), description."""
    rows = ["| Parameter | Type | Default | Range / choices | Changes | Description |",
            "|---|---|---|---|---|---|"]
    for p in schema:
        rows.append("| " + " | ".join(_cell(c) for c in (f"`{p.name}`", _TYPE_NAMES[p.type], _default_text(p),
                                                          _range_text(p), _kind_text(p), p.explained))
                    + " |")
    return "\n".join(rows) + "\n"
