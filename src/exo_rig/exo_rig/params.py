"""Node parameters declared from one table of :class:`Param` rows per node, by
:func:`declare_parameters`: a descriptor per row, checked ranges and choices, and integers
accepted for float parameters both at start-up (``-p duration_s:=30``) and at run time
(``ros2 param set /controller hip.K_bar_per_rad 80``), with rclpy's public API: at start-up a
row is first declared dynamically typed, so that an integer override of a float is taken as
it is (and a wrong type or range gets our message), then declared again, typed, with the
checked value (rclpy's pre-set callbacks do not run for declarations); at run time a pre-set
parameters callback turns an integer into a float for the float rows.
"""
from __future__ import annotations

import functools
import math
import weakref
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.parameter import Parameter

from exo_rig.nodes import default_config_file

_PYTHON_TYPES = {"float": float, "int": int, "bool": bool, "str": str}
_PARAMETER_TYPES = {
    "float": Parameter.Type.DOUBLE, "int": Parameter.Type.INTEGER, "bool": Parameter.Type.BOOL,
    "str": Parameter.Type.STRING, "float[]": Parameter.Type.DOUBLE_ARRAY,
    "int[]": Parameter.Type.INTEGER_ARRAY, "str[]": Parameter.Type.STRING_ARRAY,
}
KINDS = tuple(_PARAMETER_TYPES)


@dataclass(frozen=True)
class Param:
    """One node parameter. ``kind``: one of :data:`KINDS`; ``default``: a value of that kind,
    or a function of no argument giving it (evaluated at declaration); ``range``: (lo, hi),
    inclusive, also on each element of a list; ``choices``: the allowed values of a str
    parameter; ``description`` starts with the unit in brackets where there is one.
    """

    name: str
    kind: str
    default: Any
    description: str
    range: Sequence[float] | None = None
    read_only: bool = True
    choices: Sequence[str] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"parameter {self.name}: kind {self.kind!r} is not one of {KINDS}")

    def with_default(self, default: Any) -> Param:
        """The same row with another default (e.g. taken from the experiment config)."""
        return replace(self, default=default)

    def descriptor(self) -> ParameterDescriptor:
        desc = ParameterDescriptor(name=self.name, description=self.description,
                                   read_only=self.read_only,
                                   additional_constraints="|".join(self.choices),
                                   type=_PARAMETER_TYPES[self.kind].value)
        if self.range is not None:
            lo, hi = self.range
            if self.kind == "int":
                desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            elif self.kind == "float":
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(lo), to_value=float(hi), step=0.0)]
        return desc


class ParameterError(ValueError):
    """A parameter value the node cannot start with; the message names the parameter."""


def _as_kind(row: Param, value: Any) -> Any:
    """``value`` as the row's kind (integers accepted for floats); ParameterError if not."""
    kind = row.kind
    if kind.endswith("[]"):
        item = _PYTHON_TYPES[kind[:-2]]
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f"parameter {row.name} must be a list of {kind[:-2]}, "
                                 f"got {value!r}")
        return [_scalar(row, item, v) for v in value]
    return _scalar(row, _PYTHON_TYPES[kind], value)


def _scalar(row: Param, item: type, value: Any) -> Any:
    if item is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, item) or (item is not bool and isinstance(value, bool)):
        raise ParameterError(f"parameter {row.name} must be of type {row.kind}, got {value!r}")
    return value


def check_value(row: Param, value: Any) -> str:
    """'' if ``value`` (already of the row's kind) is allowed, else the reason."""
    values = value if row.kind.endswith("[]") else [value]
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            return f"{row.name} must be finite, got {v!r}"
        if row.range is not None and isinstance(v, (int, float)) and not isinstance(v, bool):
            lo, hi = row.range
            if not lo <= v <= hi:
                return f"{row.name} must lie in [{lo:g}, {hi:g}], got {v!r}"
    if row.choices and value not in row.choices:
        return f"{row.name} must be one of {', '.join(row.choices)}, got {value!r}"
    return ""


def _coerce_integers(rows: Mapping[str, Param], parameters: list) -> list:
    """The pre-set parameters callback: integers become floats for the float rows."""
    out = []
    for p in parameters:
        kind = rows[p.name].kind if p.name in rows else None
        if kind == "float" and p.type_ == Parameter.Type.INTEGER:
            p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        elif kind == "float[]" and p.type_ == Parameter.Type.INTEGER_ARRAY:
            p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
        out.append(p)
    return out


def _check_changes(rows: Mapping[str, Param], parameters: list) -> SetParametersResult:
    """The on-set parameters callback: finite values, list ranges and choices of the rows."""
    for p in parameters:
        if p.name in rows and (problem := check_value(rows[p.name], p.value)):
            return SetParametersResult(successful=False, reason=problem)
    return SetParametersResult(successful=True)


def declare_parameters(node, table: Iterable[Param]) -> dict:
    """Declare every row of ``table`` on ``node`` and return {name: value} (the override
    given at start-up, else the default). Raises ParameterError with the parameter's name
    when a start-up value has the wrong type, lies outside the range or the choices."""
    rows = {row.name: row for row in table}
    values = {}
    for row in rows.values():
        default = _as_kind(row, row.default() if callable(row.default) else row.default)
        if row.kind.endswith("[]") and not default:
            raise ValueError(f"parameter {row.name}: an empty list default has no type")
        given = node.declare_parameter(row.name, default, ParameterDescriptor(dynamic_typing=True)).value
        node.undeclare_parameter(row.name)
        value = _as_kind(row, given)
        if problem := check_value(row, value):
            raise ParameterError(problem)
        values[row.name] = node.declare_parameter(row.name, value, row.descriptor(),
                                                  ignore_override=True).value
    known = _ROWS.get(node)
    if known is None:
        # One pre-set callback per node: rclpy concatenates the lists that several return.
        known = _ROWS[node] = {}
        node.add_pre_set_parameters_callback(functools.partial(_coerce_integers, known))
        node.add_on_set_parameters_callback(functools.partial(_check_changes, known))
    known.update(rows)
    return values


_ROWS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()   # node -> its rows


# ----------------------------------------------------------------------------- shared rows


CONFIG_FILE = Param(
    "config_file", "str", default_config_file,
    "experiment configuration file (YAML, exo_rig.config layout): model, controller gains, "
    "reference, experiment timing; default: the installed share/exo_rig/config/default.yaml")
REALTIME_PRIORITY = Param(
    "realtime_priority", "int", 0,
    "SCHED_FIFO priority of the node's threads (1-98; 0 = normal scheduling; ignored in "
    "lockstep; without the right to it the node warns and runs normally)", range=(0, 98))
RECEPTION_PRIORITY = Param(
    "reception_priority", "int", 60,
    "SCHED_FIFO priority of the middleware's shared-memory reception threads (1-98; 0 = as "
    "the node's other threads; ignored in lockstep; without the right to it they run "
    "normally): above every loop thread of the rig, so that a node whose own threads wait "
    "for the CPU still takes its messages and its ports are never declared broken "
    "(docs/REALTIME.md)", range=(0, 98))
DIAGNOSTICS_PERIOD_S = Param("diagnostics_period_s", "float", 1.0,
                             "[s] period of /diagnostics (wall clock)", range=(0.05, 60.0))
QOS_DEPTH = Param("qos_depth", "int", 100, "history depth of the stream topics "
                  "(docs/TOPICS.md)", range=(1, 100_000))
WRITER_DEPTH = Param(
    "writer_depth", "int", 5000,
    "history kept by the node's stream publishers: how many samples a reliable subscriber "
    "that fell behind (a busy recorder) can still have repeated (5000 = 2.5 s at 2 kHz); "
    "subscriptions keep qos_depth", range=(1, 1_000_000))
INPUT_RELIABILITY = Param(
    "input_reliability", "str", "best_effort",
    "realtime: reliability of the node's 2 kHz input (joint_states of the controller, "
    "valve_command of the plant or bridge): 'best_effort' takes the samples as they "
    "come; 'reliable' holds every later sample until a lost one is repeated, which can "
    "leave the loop behind (docs/TOPICS.md); lockstep is always reliable",
    choices=("best_effort", "reliable"))
LOOP_MODE = Param("mode", "str", "realtime", "loop: 'realtime' (wall clock) or 'lockstep' "
                  "(sim time, deterministic)", choices=("realtime", "lockstep"))


def table(*rows: Param | Iterable[Param]) -> tuple:
    """A node's table from rows and groups of rows; a name given twice is an error."""
    out: list = []
    for r in rows:
        out.extend([r] if isinstance(r, Param) else r)
    names = [r.name for r in out]
    if repeated := sorted({n for n in names if names.count(n) > 1}):
        raise ValueError(f"parameters given twice: {repeated}")
    return tuple(out)
