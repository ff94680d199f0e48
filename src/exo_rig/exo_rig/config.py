"""The one loader of the project's YAML configuration files (docs/API_exo_sim.md: API, key
layout, what is refused, the form of the error messages).

Units are part of every key name; angles keep the unit written in the file (``_deg``), with
``*_rad`` properties for code.  The dataclasses below are the schema: each field carries its
rules and the comment that :func:`dump_config` writes beside it.
"""

import copy
import dataclasses
import functools
import math
import numbers
import operator
import os
import re
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import yaml

from exo_rig.contract import JOINT_NAMES

__all__ = [
    "ConfigError", "Config", "ModelConfig", "ValveConfig", "RigConfig", "JointGains",
    "ControllerConfig", "ReferenceConfig", "JOINT_NAMES", "CONTROLLER_TYPES", "REFERENCE_TYPES",
    "GAIT_SPEEDS", "load_config", "config_from_dict", "config_to_dict", "dump_config",
    "dump_overrides", "with_overrides", "model_with_overrides", "parse_override",
    "effective_model", "default_config_path", "yaml_scalar",
]

#: controller.type: the controllers of exo_control
CONTROLLER_TYPES = ("psmc", "pid", "pid_antiwindup")
#: reference.type: the trajectories of exo_tools.trajectories
REFERENCE_TYPES = ("sinusoid", "step", "ramp", "gait", "csv")
#: reference.gait.speed: the walking speeds of the gait data
GAIT_SPEEDS = ("VerySlow", "Slow", "Free", "Fast", "VeryFast")


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names file and dotted key."""


def _spec(doc, *, gt=None, ge=None, le=None, choices=None, path=False, default=dataclasses.MISSING):
    """Field with its validation rules and the one-line comment written beside it in YAML."""
    meta = {"doc": doc, "gt": gt, "ge": ge, "le": le, "choices": choices, "path": path}
    return field(default=default, metadata=meta)


# ------------------------------------------------------------------------ model

@dataclass(frozen=True)
class AlphaConfig:
    """Knee transmission ratio α (MODEL.md 1.5): α = alpha0 + alpha1·cos(θ_j), j = hip
    (``cos_hip``) or knee (``cos_knee``); ``const``: α = alpha0 (alpha1 unused)."""

    mode: str = _spec("cos_hip | cos_knee | const", choices=("cos_hip", "cos_knee", "const"))
    alpha0: float = _spec("constant part of alpha [-]")
    alpha1: float = _spec("cosine amplitude of alpha [-]")


@dataclass(frozen=True)
class LinksConfig:
    """Thigh (1) and shank (2) of the two-link leg (Table I; l_i, MODEL.md I-10)."""

    m1_kg: float = _spec("thigh mass [kg]", gt=0.0)
    m2_kg: float = _spec("shank mass [kg]", gt=0.0)
    a1_m: float = _spec("thigh length [m]", gt=0.0)
    a2_m: float = _spec("shank length [m] (does not enter the model, I-10)", gt=0.0)
    l1_m: float = _spec("hip to thigh centre of mass [m]", ge=0.0)
    l2_m: float = _spec("knee to shank centre of mass [m]", ge=0.0)
    I1_kg_m2: float = _spec("thigh inertia about its centre of mass [kg m^2]", ge=0.0)
    I2_kg_m2: float = _spec("shank inertia about its centre of mass [kg m^2]", ge=0.0)


@dataclass(frozen=True)
class PmaConfig:
    """Three-element PMA model (eq. 2-3): F = f0 + f1 P - (k0 + k1 P) x - (b0 + b1 P) dx/dt."""

    f0_n: float = _spec("contractile force offset [N]", ge=0.0)
    f1_n_per_bar: float = _spec("contractile force per bar [N/bar]", ge=0.0)
    k0_n_per_m: float = _spec("spring stiffness [N/m]", ge=0.0)
    k1_n_per_m_bar: float = _spec("spring stiffness per bar [N/(m bar)]", ge=0.0)
    b0_inflation_n_s_per_m: float = _spec("damping while inflating [N s/m]", ge=0.0)
    b1_inflation_n_s_per_m_bar: float = _spec("damping per bar while inflating [N s/(m bar)]", ge=0.0)
    b0_deflation_n_s_per_m: float = _spec("damping while deflating [N s/m]", ge=0.0)
    b1_deflation_n_s_per_m_bar: float = _spec("damping per bar while deflating [N s/(m bar)]", ge=0.0)
    pulley_radius_m: float = _spec("pulley radius r = D/2 [m]", gt=0.0)


@dataclass(frozen=True)
class MusclePressures:
    """Nominal pressures of a joint's muscle pair: a = flexor (inflated by +ΔP), b = extensor."""

    a: float = _spec("P0a, flexor nominal pressure [bar]", ge=0.0)
    b: float = _spec("P0b, extensor nominal pressure [bar]", ge=0.0)


@dataclass(frozen=True)
class NominalPressures:
    hip: MusclePressures = _spec("hip pair")
    knee: MusclePressures = _spec("knee pair")


@dataclass(frozen=True)
class JointLimit:
    lower_deg: float = _spec("lower joint stop [deg]", ge=-90.0, le=90.0)
    upper_deg: float = _spec("upper joint stop [deg]", ge=-90.0, le=90.0)

    @property
    def lower_rad(self) -> float:
        return math.radians(self.lower_deg)

    @property
    def upper_rad(self) -> float:
        return math.radians(self.upper_deg)


@dataclass(frozen=True)
class JointLimitsConfig:
    """Penalty joint stops, push only (a spring-damper acting only beyond the limit)."""

    hip: JointLimit = _spec("hip stops")
    knee: JointLimit = _spec("knee stops")
    stop_stiffness_n_m_per_rad: float = _spec("stop spring [N m/rad]", ge=0.0)
    stop_damping_n_m_s_per_rad: float = _spec("stop damper [N m s/rad]", ge=0.0)


@dataclass(frozen=True)
class ModelConfig:
    """Plant physics (MODEL.md section 1); every printed-paper variant is an option here."""

    convention: str = _spec("anatomical (theta1 from downward vertical, I-6) | paper (from horizontal)",
                            choices=("anatomical", "paper"))
    mass_matrix: str = _spec("lagrangian (M11 with 2 k2, I-1) | paper (printed M11)",
                             choices=("lagrangian", "paper"))
    moment_arm: str = _spec("abs_sin (r|sin theta|, eq. 5-6) | const (r) | abs_cos (r|cos theta|), I-7",
                            choices=("abs_sin", "const", "abs_cos"))
    damping: str = _spec("fixed (a: inflation, b: deflation) | switch (by sign of dDP/dt), I-11",
                         choices=("fixed", "switch"))
    tau1_sign: str = _spec("corrected (-b1b dxb) | paper (printed +b1b dxb), I-3; affects tau1 helper only",
                           choices=("corrected", "paper"))
    tension_only: bool = _spec("clip negative (pushing) muscle forces to 0, I-8")
    alpha: AlphaConfig = _spec("knee transmission ratio")
    gravity_m_per_s2: float = _spec("gravitational acceleration [m/s^2]", ge=0.0)
    links: LinksConfig = _spec("two-link leg")
    pma: PmaConfig = _spec("pneumatic muscle parameters (Table I)")
    nominal_pressure_bar: NominalPressures = _spec("P0a, P0b per joint [bar]")
    pressure_clip_bar: tuple[float, float] | None = _spec(
        "null or [min, max]: clip Pa, Pb [bar]")
    joint_limits: JointLimitsConfig = _spec("joint stops")


# -------------------------------------------------------------- integrator, rig

@dataclass(frozen=True)
class IntegratorConfig:
    method: str = _spec("rk4 (classical) | sie (semi-implicit Euler)", choices=("rk4", "sie"))
    step_s: float = _spec("fixed integration step, input held (ZOH) [s]", gt=0.0)


@dataclass(frozen=True)
class ValveConfig:
    """Per-muscle valve + line: first-order lag after a transport delay, clipped to supply."""

    time_constant_s: float = _spec("first-order pressure lag, 0 = none [s]", ge=0.0)
    transport_delay_s: float = _spec("transport delay, rounded to whole steps, 0 = none [s]", ge=0.0)
    supply_min_bar: float = _spec("lowest deliverable pressure [bar]", ge=0.0)
    supply_max_bar: float = _spec("highest deliverable pressure (supply) [bar]", gt=0.0)


@dataclass(frozen=True)
class EncoderConfig:
    counts_per_rev: int = _spec("encoder counts per revolution, 0 = ideal (no quantisation)", ge=0)
    noise_std_rad: float = _spec("white measurement noise, std [rad], 0 = none", ge=0.0)
    seed: int = _spec("seed of the measurement noise")

    @property
    def resolution_rad(self) -> float:
        """Quantisation step [rad]; 0.0 for an ideal encoder."""
        return 2.0 * math.pi / self.counts_per_rev if self.counts_per_rev else 0.0


@dataclass(frozen=True)
class RigConfig:
    """Real-rig imperfections (MODEL.md section 6). ``enabled`` switches all of them; with it
    off (the default) the plant is the nominal ideal model."""

    enabled: bool = _spec("use valve, encoder and parameter mismatch below")
    valve: ValveConfig = _spec("valve and line dynamics")
    encoder: EncoderConfig = _spec("angle measurement")
    model_overrides: Mapping[str, Any] = _spec(
        "rig parameters differing from the nominal model: {dotted key below model: value}")


# ------------------------------------------------------------------- controller

@dataclass(frozen=True)
class JointGains:
    """PSMC / PID gains of one joint (MODEL.md 1.7: K=kp, B=kd, L=ki, H=lambda, F bound)."""

    K_bar_per_rad: float = _spec("proportional gain [bar/rad]", ge=0.0)
    B_bar_s_per_rad: float = _spec("derivative gain [bar s/rad]", ge=0.0)
    L_bar_per_rad_s: float = _spec("integral gain [bar/(rad s)]", ge=0.0)
    H_s: float = _spec("PSMC sliding-surface time constant lambda [s]", ge=0.0)
    F_bar: float = _spec("command bound |DP| <= F, must be <= P0a and P0b [bar]", gt=0.0)


@dataclass(frozen=True)
class ControllerJoints:
    hip: JointGains = _spec("hip gains")
    knee: JointGains = _spec("knee gains")


@dataclass(frozen=True)
class ControllerConfig:
    type: str = _spec("psmc | pid (clipped to F, no anti-windup) | pid_antiwindup",
                      choices=CONTROLLER_TYPES)
    sample_time_s: float = _spec("controller period, a whole multiple of integrator.step_s [s]", gt=0.0)
    joints: ControllerJoints = _spec("per-joint gains")


# -------------------------------------------------------------------- reference

@dataclass(frozen=True)
class SinusoidJoint:
    center_deg: float = _spec("c [deg]")
    amplitude_deg: float = _spec("A [deg]")


@dataclass(frozen=True)
class SinusoidReference:
    """q = c - A cos(2 pi (t - start_s) / period_s); held at c - A before start_s."""

    period_s: float = _spec("period [s]", gt=0.0)
    start_s: float = _spec("start time [s]", ge=0.0)
    hip: SinusoidJoint = _spec("hip")
    knee: SinusoidJoint = _spec("knee")


@dataclass(frozen=True)
class FromTo:
    from_deg: float = _spec("initial value [deg]")
    to_deg: float = _spec("final value [deg]")


@dataclass(frozen=True)
class StepReference:
    """q = from before time_s, to from time_s on."""

    time_s: float = _spec("step time [s]", ge=0.0)
    hip: FromTo = _spec("hip")
    knee: FromTo = _spec("knee")


@dataclass(frozen=True)
class RampReference:
    """q = from before start_s, linear to `to` at end_s, held after."""

    start_s: float = _spec("ramp start [s]", ge=0.0)
    end_s: float = _spec("ramp end, > start_s [s]", ge=0.0)
    hip: FromTo = _spec("hip")
    knee: FromTo = _spec("knee")


@dataclass(frozen=True)
class GaitReference:
    """Normative gait cycle (mean of the data file's band), repeated from start_s."""

    speed: str = _spec("VerySlow | Slow | Free | Fast | VeryFast",
                       choices=GAIT_SPEEDS)
    cycle_time_s: float = _spec("duration of one gait cycle [s]", gt=0.0)
    start_s: float = _spec("start of the first cycle [s]", ge=0.0)
    data_path: str | None = _spec("gait data CSV, relative to this config file; null = the project's copy",
                                     path=True, default=None)


@dataclass(frozen=True)
class CsvReference:
    path: str = _spec("reference CSV, relative to this config file", path=True)


@dataclass(frozen=True)
class ReferenceConfig:
    """``type`` selects one block; only that block is required, the others are optional
    (None when absent) and validated when present.  ``params`` is the active block."""

    type: str = _spec("sinusoid | step | ramp | gait | csv", choices=REFERENCE_TYPES)
    sinusoid: SinusoidReference | None = _spec("paper sinusoid (MODEL.md 4)", default=None)
    step: StepReference | None = _spec("step", default=None)
    ramp: RampReference | None = _spec("ramp", default=None)
    gait: GaitReference | None = _spec("normative gait", default=None)
    csv: CsvReference | None = _spec("samples from a CSV file", default=None)

    @property
    def params(self):
        return getattr(self, self.type)


# ------------------------------------------------------------- experiment, root

@dataclass(frozen=True)
class JointAnglesDeg:
    hip: float = _spec("hip [deg]")
    knee: float = _spec("knee [deg]")

    @property
    def rad(self) -> tuple[float, float]:
        return (math.radians(self.hip), math.radians(self.knee))


@dataclass(frozen=True)
class ExperimentConfig:
    duration_s: float = _spec("simulated run length [s]", gt=0.0)
    control_start_s: float = _spec("controller switched on; DP = 0 before [s]", ge=0.0)
    initial_position_deg: JointAnglesDeg = _spec("initial joint angles, at rest [deg]")
    metric_start_s: float = _spec("tracking metrics computed from here on [s]", ge=0.0)


@dataclass(frozen=True)
class Config:
    model: ModelConfig = _spec("plant physics (MODEL.md section 1)")
    integrator: IntegratorConfig = _spec("plant integration")
    rig: RigConfig = _spec("real-rig extensions (MODEL.md section 6)")
    controller: ControllerConfig = _spec("controller")
    reference: ReferenceConfig = _spec("reference trajectory")
    experiment: ExperimentConfig = _spec("experiment")
    source: str = field(default="<dict>", compare=False, metadata={"internal": True})


# ----------------------------------------------------------------- YAML reading

class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``5e-4`` as a float (YAML 1.2) and refuses duplicate keys."""


_Loader.add_implicit_resolver(   # on a copy of SafeLoader's resolvers (PyYAML copies them)
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _construct_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            raise ConfigError(f"{loader.name}: line {key_node.start_mark.line + 1}: "
                              f"duplicate key {key!r}")
        seen[key] = True
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def yaml_error_text(exc: yaml.YAMLError) -> tuple:
    """(line, column, what is wrong) of a YAML error, 1-based; line and column None when
    the parser gave no position. One line, for a one-line error message."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    what = " ".join(str(getattr(exc, "problem", None) or exc).split())
    context = getattr(exc, "context", None)
    if context and getattr(exc, "problem", None):
        what = f"{' '.join(str(context).split())}: {what}"
    return (None, None, what) if mark is None else (mark.line + 1, mark.column + 1, what)


def _read_yaml(path: str):
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.load(fh, Loader=_Loader)   # a SafeLoader; named after fh.name, the path
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        line, column, what = yaml_error_text(exc)
        where = f"{path}:{line}:{column}" if line is not None else path
        raise ConfigError(f"{where}: invalid YAML: {what}") from None
    if not isinstance(data, (dict, type(None))):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data or {}   # an empty file: no keys


def _load_chain(path: str, seen: tuple):
    """Read ``path`` and its ``base`` chain; return (merged dict, {dotted key: defining file},
    files of the chain, base first)."""
    norm = os.path.normpath(path)
    if os.path.abspath(norm) in seen:
        raise ConfigError(f"{norm}: base: circular base chain")
    data = _read_yaml(norm)
    base = data.pop("base", None)
    if base is None:
        merged, origins, chain = {}, {}, ()
    else:
        if not isinstance(base, str) or not base:
            raise ConfigError(f"{norm}: base: must be a file name, got {base!r}")
        base_path = os.path.join(os.path.dirname(norm), base)
        if not os.path.isfile(base_path):
            raise ConfigError(f"{norm}: base: file not found: {os.path.normpath(base_path)}")
        merged, origins, chain = _load_chain(base_path, seen + (os.path.abspath(norm),))
    _merge_into(merged, data, "", origins, norm)
    return merged, origins, chain + (norm,)


def _merge_into(dst: dict, src: dict, prefix: str, origins: dict, src_file: str):
    """Deep merge src over dst (mappings merge, everything else replaces); record origins."""
    for key, value in src.items():
        dotted = f"{prefix}{key}"
        origins[dotted] = src_file
        if isinstance(value, dict):
            if not isinstance(dst.get(key), dict):
                dst[key] = {}
            _merge_into(dst[key], value, dotted + ".", origins, src_file)
        else:
            dst[key] = copy.deepcopy(value)


# ------------------------------------------------------------------- validation

class _Ctx:
    """Where values came from, so that an error names the file that set the key."""

    def __init__(self, source: str, origins: dict | None = None, chain: tuple = ()):
        self.source = source
        self.origins = origins or {}
        self.chain = chain or (source,)  # files, base first

    def file_of(self, dotted: str) -> str:
        while dotted:
            if dotted in self.origins:
                return self.origins[dotted]
            dotted = dotted.rpartition(".")[0]
        return self.source

    def error(self, dotted: str, msg: str, related=()) -> ConfigError:
        """Error at ``dotted``; for a check across keys (``related``), the file named is the
        one latest in the base chain that set any of them (where the conflict was made)."""
        files = [self.file_of(k) for k in (dotted, *related)]
        rank = {f: i for i, f in enumerate(self.chain)}
        return ConfigError(f"{max(files, key=lambda f: rank.get(f, -1))}: {dotted}: {msg}")


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and type(v).__name__ != "bool_"


def _fmt(v) -> str:
    """Value for messages: strings quoted, integral floats without '.0' (-1.0 -> -1)."""
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return str(v)


class _Field(typing.NamedTuple):
    name: str
    kind: str        # dataclass | tuple | mapping | bool | int | float | str
    tp: Any          # the dataclass, or the tuple length
    optional: bool   # None allowed
    required: bool   # no default
    meta: Mapping


@functools.cache
def _schema(cls) -> tuple:
    """Fields of a config dataclass, resolved once (validation runs per batch member)."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.metadata.get("internal"):
            continue  # Config.source
        tp, optional = hints[f.name], False
        if typing.get_origin(tp) in (typing.Union, types.UnionType):  # X | None
            tp, optional = [a for a in typing.get_args(tp) if a is not type(None)][0], True
        origin = typing.get_origin(tp)
        if dataclasses.is_dataclass(tp):
            kind = "dataclass"
        elif origin is tuple:
            kind, tp = "tuple", len(typing.get_args(tp))
        elif origin is Mapping:
            kind = "mapping"
        elif tp in (bool, int, float, str):
            kind = tp.__name__
        else:  # pragma: no cover - schema error
            raise TypeError(f"unsupported config type {tp!r} of {cls.__name__}.{f.name}")
        out.append(_Field(f.name, kind, tp, optional, f.default is dataclasses.MISSING, f.metadata))
    return tuple(out)


def _build(cls, data, dotted: str, ctx: _Ctx):
    if not isinstance(data, dict):
        raise ctx.error(dotted or "(top level)", f"must be a mapping, got {_fmt(data)}")
    schema = _schema(cls)
    names = [f.name for f in schema]
    for key in data:
        if key not in names:
            raise ctx.error(f"{dotted}.{key}" if dotted else str(key),
                            f"unknown key (allowed: {', '.join(names)})")
    values = {}
    for f in schema:
        key = f"{dotted}.{f.name}" if dotted else f.name
        if f.name in data:
            values[f.name] = _convert(f, data[f.name], key, ctx)
        elif f.required:
            raise ctx.error(key, "missing key")
    return cls(**values)


def _convert(f: _Field, value, key, ctx):
    kind, meta = f.kind, f.meta
    if kind == "float" and type(value) is float and math.isfinite(value):
        pass  # the common case, checked against the bounds below
    elif value is None and f.optional:
        return None
    elif kind == "dataclass":
        return _build(f.tp, value, key, ctx)
    elif kind == "tuple":  # fixed-length tuple of floats
        if not isinstance(value, (list, tuple)) or len(value) != f.tp or not all(map(_is_real, value)):
            raise ctx.error(key, f"must be null or a list of {f.tp} numbers, got {_fmt(value)}")
        out = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in out):
            raise ctx.error(key, f"must be finite, got {_fmt(value)}")
        return out
    elif kind == "mapping":  # rig.model_overrides: {dotted key: value}
        if not isinstance(value, (dict, type(None))):
            raise ctx.error(key, f"must be a mapping, got {_fmt(value)}")
        return types.MappingProxyType(dict(value or {}))
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ctx.error(key, f"must be true or false, got {_fmt(value)}")
        return value
    elif kind == "int":
        if not isinstance(value, numbers.Integral) or isinstance(value, bool):
            raise ctx.error(key, f"must be an integer, got {_fmt(value)}")
        value = int(value)
    elif kind == "float":
        if not _is_real(value):
            raise ctx.error(key, f"must be a number, got {_fmt(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise ctx.error(key, f"must be finite, got {value}")
    else:  # str
        if not isinstance(value, str):
            raise ctx.error(key, f"must be a string, got {_fmt(value)}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ctx.error(key, f"must be one of {', '.join(choices)}, got {value!r}")
        if meta.get("path") and not os.path.isabs(value):
            value = os.path.abspath(os.path.join(os.path.dirname(ctx.file_of(key)), value))
        return value
    for rule, op in _BOUNDS:
        bound = meta[rule]
        if bound is not None and not _ORDER[op](value, bound):
            raise ctx.error(key, f"must be {op} {_fmt(bound)}, got {_fmt(value)}")
    return value


def _check_model(m: ModelConfig, prefix: str, ctx: _Ctx):
    """Cross-field physical checks of a model section (prefix = its dotted location)."""
    for i, link in ((1, "thigh"), (2, "shank")):
        com, length = getattr(m.links, f"l{i}_m"), getattr(m.links, f"a{i}_m")
        if com > length:
            raise ctx.error(f"{prefix}.links.l{i}_m",
                            f"centre of mass must lie on the {link} (<= a{i}_m = {length}), got {com}",
                            [f"{prefix}.links.a{i}_m"])
    al = m.alpha
    if al.mode == "const":
        if not al.alpha0 > 0.0:
            raise ctx.error(f"{prefix}.alpha.alpha0", f"must be > 0 for mode const, got {al.alpha0}",
                            [f"{prefix}.alpha.mode"])
    elif al.alpha0 < 0.0:
        raise ctx.error(f"{prefix}.alpha.alpha0", f"must be >= 0, got {al.alpha0}")
    elif not al.alpha0 + al.alpha1 > 0.0:
        raise ctx.error(f"{prefix}.alpha.alpha1",
                        f"alpha0 + alpha1 (alpha at 0 deg) must be > 0, got {al.alpha0 + al.alpha1}",
                        [f"{prefix}.alpha.alpha0", f"{prefix}.alpha.mode"])
    clip = m.pressure_clip_bar
    if clip is not None and not 0.0 <= clip[0] < clip[1]:
        raise ctx.error(f"{prefix}.pressure_clip_bar", f"must be [min, max] with 0 <= min < max, got {list(clip)}")
    for j in JOINT_NAMES:
        _require(getattr(m.joint_limits, j), f"{prefix}.joint_limits.{j}", "upper_deg", ">", "lower_deg", ctx)


_ORDER = {">": operator.gt, ">=": operator.ge, "<": operator.lt, "<=": operator.le}
_BOUNDS = (("gt", ">"), ("ge", ">="), ("le", "<="))   # the bounds of _spec


def _require(section, prefix: str, key: str, op: str, other: str, ctx: _Ctx):
    """Two keys of one section (at dotted ``prefix``) in order, ``key op other``; else an
    error at ``prefix.key`` naming the other key and its value."""
    value, bound = getattr(section, key), getattr(section, other)
    if not _ORDER[op](value, bound):
        raise ctx.error(f"{prefix}.{key}", f"must be {op} {other} = {bound}, got {value}", [f"{prefix}.{other}"])


def _apply_dotted(d: dict, dotted: str, value, ctx: _Ctx):
    """Set the dotted key in the nested dict ``d``, making the missing sections (e.g. an
    optional reference block); below ``model_overrides`` the rest is one dotted key."""
    parts = dotted.split(".")
    node = d
    for i, part in enumerate(parts[:-1]):
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ctx.error(dotted, "unknown key")
        if part == "model_overrides":
            nxt[".".join(parts[i + 1:])] = value  # a mapping of dotted keys
            return
        node = nxt
    node[parts[-1]] = value


def _check(cfg: Config, ctx: _Ctx):
    m = cfg.model
    _check_model(m, "model", ctx)

    # rig mismatch: the overridden model must be valid too
    if cfg.rig.model_overrides:
        _model_overridden(m, cfg.rig.model_overrides, "rig.model_overrides", ctx)
    _require(cfg.rig.valve, "rig.valve", "supply_max_bar", ">", "supply_min_bar", ctx)

    # controller vs plant
    step = cfg.integrator.step_s
    ratio = cfg.controller.sample_time_s / step
    if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        raise ctx.error("controller.sample_time_s",
                        f"must be a whole multiple of integrator.step_s = {step}, got {cfg.controller.sample_time_s}",
                        ["integrator.step_s"])
    for j in JOINT_NAMES:
        fb = getattr(cfg.controller.joints, j).F_bar
        p0 = getattr(m.nominal_pressure_bar, j)
        if fb > min(p0.a, p0.b):
            raise ctx.error(f"controller.joints.{j}.F_bar",
                            f"must be <= the joint's nominal pressures P0a = {p0.a}, P0b = {p0.b} "
                            f"(model.nominal_pressure_bar.{j}) so that no pressure goes negative, got {fb}",
                            [f"model.nominal_pressure_bar.{j}.a", f"model.nominal_pressure_bar.{j}.b"])

    # reference: the active block must be there
    ref = cfg.reference
    if ref.params is None:
        raise ctx.error(f"reference.{ref.type}", f"missing key (required by reference.type = {ref.type})",
                        ["reference.type"])
    if ref.ramp is not None:
        _require(ref.ramp, "reference.ramp", "end_s", ">", "start_s", ctx)
    if ref.type in ("gait", "csv"):
        key = "data_path" if ref.type == "gait" else "path"
        p = getattr(ref.params, key)
        if p is not None and not os.path.isfile(p):
            raise ctx.error(f"reference.{ref.type}.{key}", f"file not found: {p}")

    # experiment
    ex = cfg.experiment
    _require(ex, "experiment", "control_start_s", "<=", "duration_s", ctx)
    _require(ex, "experiment", "metric_start_s", "<", "duration_s", ctx)
    for j in JOINT_NAMES:
        lim = getattr(m.joint_limits, j)
        a = getattr(ex.initial_position_deg, j)
        if not lim.lower_deg <= a <= lim.upper_deg:
            raise ctx.error(f"experiment.initial_position_deg.{j}",
                            f"must lie within the joint limits [{lim.lower_deg}, {lim.upper_deg}], got {a}",
                            [f"model.joint_limits.{j}.lower_deg", f"model.joint_limits.{j}.upper_deg"])


def _model_overridden(m: ModelConfig, overrides: Mapping[str, Any], prefix: str, ctx: _Ctx) -> ModelConfig:
    """``m`` with values replaced by dotted keys below model, validated as the model section at
    ``prefix`` (``model``, or ``rig.model_overrides`` for the rig's mismatch)."""
    d = config_to_dict(m)
    for key, value in overrides.items():   # only keys the model has: no section is made
        section, _, name = key.rpartition(".") if isinstance(key, str) else ("", "", None)
        node = d
        for part in section.split(".") if section else ():
            node = node.get(part) if isinstance(node, dict) else None
        if not isinstance(node, dict) or name not in node:
            raise ctx.error(f"{prefix}.{key}", "unknown model parameter (keys are dotted paths "
                                               "below model, e.g. pma.f1_n_per_bar)")
        node[name] = value
    out = _build(ModelConfig, d, prefix, ctx)
    _check_model(out, prefix, ctx)
    return out


def _finish(data: dict, ctx: _Ctx) -> Config:
    cfg = _build(Config, data, "", ctx)
    _check(cfg, ctx)
    return dataclasses.replace(cfg, source=ctx.source)


# ------------------------------------------------------------------- public API

def load_config(path) -> Config:
    """Load, merge (``base:`` chain) and validate a YAML config file; relative paths inside
    it are resolved against the directory of the file that sets them. Raises ConfigError."""
    path = os.path.normpath(os.fspath(path))
    data, origins, chain = _load_chain(path, ())
    return _finish(data, _Ctx(path, origins, chain))


def config_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Validate a dict of the file layout (no ``base``); relative paths resolve against cwd."""
    return _finish(copy.deepcopy(dict(data)), _Ctx(source))


def config_to_dict(obj):
    """A Config (or a section) as a plain nested dict in the file layout (no ``base``; paths
    absolute); loads back equal."""
    if dataclasses.is_dataclass(obj):   # absent optional blocks left out
        return {f.name: config_to_dict(v) if f.kind in ("dataclass", "mapping", "tuple") else v
                for f in _schema(type(obj)) if (v := getattr(obj, f.name)) is not None or f.required}
    if isinstance(obj, Mapping):
        return {k: config_to_dict(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return [config_to_dict(v) for v in obj]
    return obj


def with_overrides(cfg: Config, overrides: Mapping[str, Any]) -> Config:
    """New Config with values replaced by dotted key, e.g.
    ``with_overrides(cfg, {"model.pma.f1_n_per_bar": 540.0})``; re-validated (ConfigError)."""
    d = config_to_dict(cfg)
    ctx = _Ctx(f"{cfg.source} (overrides)")
    for key, value in overrides.items():
        if not isinstance(key, str) or not key:
            raise ctx.error(str(key), "override keys must be dotted strings")
        _apply_dotted(d, key, copy.deepcopy(value), ctx)
    return dataclasses.replace(_finish(d, ctx), source=cfg.source)


def parse_override(text: str) -> tuple[str, Any]:
    """``"model.pma.f1_n_per_bar=540"`` -> ``("model.pma.f1_n_per_bar", 540.0)`` (value read as YAML)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r}: expected key=value")
    try:
        value = yaml.load(raw, Loader=_Loader) if raw.strip() else None
    except yaml.YAMLError as exc:
        _line, column, what = yaml_error_text(exc)
        at = f" at column {column + len(key) + 1} of the option" if column is not None else ""
        raise ConfigError(f"override {text!r}: invalid value{at}: {what}") from None
    return key.strip(), value


def model_with_overrides(model: ModelConfig, overrides: Mapping[str, Any],
                         source: str = "<overrides>") -> ModelConfig:
    """New ModelConfig with values replaced by dotted keys *below* ``model``, validated like
    the model section of a file; cheaper than :func:`with_overrides` for many parameter sets."""
    return _model_overridden(model, overrides, "model", _Ctx(source))


def effective_model(cfg: Config, rig: bool | None = None) -> ModelConfig:
    """The model a plant simulates: the nominal ``cfg.model``, or with ``rig.model_overrides``
    applied when the rig is active (``rig`` True, or None and ``cfg.rig.enabled``)."""
    active = cfg.rig.enabled if rig is None else bool(rig)
    if not active or not cfg.rig.model_overrides:
        return cfg.model
    return _model_overridden(cfg.model, cfg.rig.model_overrides, "rig.model_overrides", _Ctx(cfg.source))


def yaml_scalar(v) -> str:
    """A scalar as this loader writes and reads it back exactly (floats by repr, null,
    true/false, strings quoted where YAML needs it)."""
    if isinstance(v, float):
        return repr(v)  # round-trips exactly; our loader reads 1e-05 too
    return yaml.safe_dump(v, default_flow_style=True, width=10**6).strip().removesuffix("...").strip()


def _yaml_lines(obj, indent: int) -> list[str]:
    """Block YAML lines of a config dataclass, each value with its field's comment, or of a
    plain nested mapping; scalars as :func:`yaml_scalar` writes them."""
    if isinstance(obj, Mapping):
        items = [(k, v, "") for k, v in obj.items()]
    else:   # absent optional blocks left out
        items = [(f.name, v, f"  # {f.meta['doc']}") for f in _schema(type(obj))
                 if (v := getattr(obj, f.name)) is not None or f.required]
    pad = "  " * indent
    lines = []
    for k, v, doc in items:
        if isinstance(v, Mapping) or dataclasses.is_dataclass(v):
            lines.append(f"{pad}{k}:{' {}' if doc and not v else ''}{doc}")
            lines.extend(_yaml_lines(v, indent + 1))
        elif isinstance(v, tuple):
            lines.append(f"{pad}{k}: [{', '.join(yaml_scalar(x) for x in v)}]{doc}")
        else:
            lines.append(f"{pad}{k}: {yaml_scalar(v)}{doc}")
    return lines


def _write_yaml(lines: list[str], path, header: str) -> str:
    text = "\n".join([f"# {line}" for line in header.splitlines()] + lines) + "\n"
    if path is not None:
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
    return text


def dump_config(cfg: Config, path=None, header: str = "") -> str:
    """YAML text of ``cfg`` (full, no ``base``) with a comment beside every value; written to
    ``path`` if given.  ``load_config`` of the result gives a Config equal to ``cfg``."""
    return _write_yaml(_yaml_lines(cfg, 0), path, header)


def dump_overrides(base: str, overrides: Mapping[str, Any], path=None, header: str = "") -> str:
    """YAML text of ``base: <base>`` and the dotted ``overrides`` as nested keys (in their
    order; below ``rig.model_overrides`` one dotted key each), written to ``path`` if given;
    not validated."""
    nested: dict = {}
    ctx = _Ctx(f"{base} (overrides)")
    for key, value in overrides.items():
        _apply_dotted(nested, key, value, ctx)
    return _write_yaml([f"base: {base}"] + _yaml_lines(nested, 0), path, header)


def default_config_path(name: str = "default.yaml") -> str:
    """Path of a config file shipped with the project (``$EXO_CONFIG_DIR``, the source tree's
    ``config/``, the installed ``share/exo_rig/config/``, in this order)."""
    here = os.path.dirname(os.path.abspath(__file__))
    dirs = (os.environ.get("EXO_CONFIG_DIR"), os.path.join(here, "..", "..", "..", "config"),
            os.path.join(sys.prefix, "share", "exo_rig", "config"))
    candidates = [os.path.join(d, name) for d in dirs if d]
    for c in candidates:
        if os.path.isfile(c):
            return os.path.normpath(c)
    looked = ", ".join(os.path.normpath(c) for c in candidates)
    raise ConfigError(f"{name}: config file not found (looked in: {looked})")
