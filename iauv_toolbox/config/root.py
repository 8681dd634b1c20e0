"""The whole configuration, its loader and its self-documenting YAML dump."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError, model_validator

from .base import StrictModel
from .control import ControlConfig
from .estimation import EstimationConfig
from .mavlink import MavlinkConfig
from .mission import MissionConfig
from .perception import PerceptionConfig
from .runtime import RuntimeConfig
from .sensors import SensorsConfig
from .simulation import SimConfig
from .vehicle import VehicleConfig
from .world import PanelConfig, TankConfig

DEFAULT_CONFIG_PATH = Path(__file__).with_name("default.yaml")


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names every offending key."""


class Config(StrictModel):
    """Everything tunable in the toolbox. Load with :func:`load_config`."""

    vehicle: VehicleConfig = VehicleConfig()
    """The vehicle."""
    tank: TankConfig = TankConfig()
    """The water tank."""
    panel: PanelConfig = PanelConfig()
    """The docking panel."""
    sensors: SensorsConfig = SensorsConfig()
    """Navigation sensors (the simulator's models and the estimator's noise assumptions)."""
    sim: SimConfig = SimConfig()
    """The MuJoCo simulator."""
    estimation: EstimationConfig = EstimationConfig()
    """EKF-SLAM."""
    perception: PerceptionConfig = PerceptionConfig()
    """The ORB panel detector."""
    control: ControlConfig = ControlConfig()
    """Controllers, guidance and allocation."""
    mission: MissionConfig = MissionConfig()
    """The docking mission."""
    runtime: RuntimeConfig = RuntimeConfig()
    """Loop rates and simulated trial starts."""
    mavlink: MavlinkConfig = MavlinkConfig()
    """The vehicle's boards over MAVLink (``iauv dock --vehicle mavlink``, ``iauv boards``)."""

    @model_validator(mode="after")
    def _plant_matches_vehicle(self) -> Config:
        n_thr, n_gain = len(self.vehicle.thrusters), len(self.sim.plant.thrusters.gain)
        if n_gain not in (0, n_thr):
            raise ValueError(
                f"sim.plant.thrusters.gain has {n_gain} entries, vehicle.thrusters {n_thr}: "
                "one per thruster, or none"
            )
        return self

    @model_validator(mode="after")
    def _mavlink_matches_vehicle(self) -> Config:
        n_thr, n_ch = len(self.vehicle.thrusters), len(self.mavlink.channels)
        if n_thr != n_ch:
            raise ValueError(
                f"mavlink.channels has {n_ch} entries, vehicle.thrusters {n_thr}: one per thruster"
            )
        ratio = 1.0 / (self.control.rate_hz * self.mavlink.lockstep_step_s)
        if abs(ratio - round(ratio)) > 1e-6:
            raise ValueError(
                "the control period (1 / control.rate_hz) must be a whole number of "
                f"mavlink.lockstep_step_s ({self.mavlink.lockstep_step_s} s)"
            )
        return self

    @model_validator(mode="after")
    def _layout(self) -> Config:
        from ..geometry.layout import LayoutLimits, check_layout

        lim = self.mission.layout
        problems = check_layout(
            self.vehicle,
            self.panel,
            LayoutLimits(
                approach_distance_m=self.mission.approach_distance_m,
                predock_distance_m=self.mission.predock_distance_m,
                min_mouth_gap_m=lim.min_mouth_gap_m,
                max_mouth_gap_m=lim.max_mouth_gap_m,
                min_visible_fraction_predock=lim.min_visible_fraction_predock,
                clearance_m=lim.clearance_m,
                capture_factor=lim.capture_factor,
            ),
        )
        if problems:
            raise ValueError("docking layout rejected: " + "; ".join(problems))
        return self


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


#: What a person wrote for a value of the wrong type, in YAML's words.
_EXPECTED = {
    "float_type": "a number",
    "int_type": "a whole number (no decimal point)",
    "bool_type": "true or false",
    "string_type": "a string",
    "tuple_type": "a list",
    "list_type": "a list",
    "dict_type": "a mapping",
    "model_type": "a mapping",
    "model_attributes_type": "a mapping",
}


def _shown(value: Any) -> str:
    text = _yaml_scalar(value) if isinstance(value, bool | int | float | str | None) else ""
    text = text or type(value).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def _format_validation_error(err: ValidationError) -> str:
    """The errors as one line: ``key: what is wrong; key: ...``."""
    parts = []
    for e in err.errors():
        key = (
            ".".join(
                p
                if isinstance(p, str) and p.isprintable()
                else repr(p)
                if isinstance(p, str)
                else str(p)
                for p in e["loc"]
            )
            or "(top level)"
        )
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        elif e["type"] in _EXPECTED:
            msg = f"expected {_EXPECTED[e['type']]}, got {_shown(e['input'])}"
        elif e["type"] == "missing":
            msg = "required key missing"
        parts.append(f"{key}: {' '.join(msg.split())}")
    return "; ".join(parts)


def config_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Validate a nested mapping (e.g. parsed YAML) into a frozen :class:`Config`."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: the top level must be a mapping, is {type(data).__name__}")
    try:
        return Config.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(
            f"{source}: invalid configuration: {_format_validation_error(err)}"
        ) from None


def _yaml_problem(err: yaml.YAMLError) -> str:
    """A YAML parser error in one line: what is wrong and where (line, column)."""
    if isinstance(err, yaml.MarkedYAMLError):
        what = " ".join(x for x in (err.context, err.problem) if x) or "syntax error"
        mark = err.problem_mark or err.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        return " ".join(f"{what}{where}".split())
    return " ".join(str(err).split())


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML file with the safe loader; ``!!python`` tags and other tricks are errors."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise ConfigError(f"{p}: cannot read configuration ({err.strerror or err})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{p}: not a text file (not UTF-8: byte {err.start} is 0x{raw[err.start]:02x})"
        ) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{p}: not valid (safe) YAML: {_yaml_problem(err)}") from None
    except RecursionError:
        raise ConfigError(f"{p}: not valid (safe) YAML: nested too deeply") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: the top level must be a mapping, is {type(data).__name__}")
    return data


def load_config(
    path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> Config:
    """Load a configuration.

    Parameters
    ----------
    path : str or Path, optional
        A YAML file. Keys it leaves out keep their defaults (``default.yaml``); lists
        (thrusters, probes, funnels) are replaced whole. ``None`` loads the defaults.
    overrides : mapping, optional
        Nested values applied on top, e.g. ``{"control": {"backend": "mpc"}}``.

    Raises
    ------
    ConfigError
        Unreadable file, unsafe YAML, unknown key, wrong type or out-of-range value; the
        message names every offending key.
    """
    data: dict[str, Any] = {}
    source = "<defaults>"
    if path is not None:
        data = read_yaml(path)
        source = str(path)
    if overrides:
        data = _deep_merge(data, overrides)
    return config_from_dict(data, source)


def _yaml_scalar(v: Any) -> str:
    return (
        yaml.safe_dump(v, default_flow_style=True, width=10_000).strip().removesuffix("...").strip()
    )


def _emit(model: BaseModel, indent: int, lines: list[str]) -> None:
    pad = "  " * indent
    fields = type(model).model_fields
    for name, info in fields.items():
        value = getattr(model, name)
        if info.description:
            for dl in info.description.strip().splitlines():
                lines.append(f"{pad}# {dl.strip()}")
        if isinstance(value, BaseModel) and not type(value).model_fields:
            lines.append(f"{pad}{name}: {{}}")
        elif isinstance(value, BaseModel):
            lines.append(f"{pad}{name}:")
            _emit(value, indent + 1, lines)
        elif isinstance(value, tuple) and value and isinstance(value[0], BaseModel):
            lines.append(f"{pad}{name}:")
            for item in value:
                sub: list[str] = []
                _emit(item, 0, sub)
                sub = [s for s in sub if not s.lstrip().startswith("#")]
                lines.append(f"{pad}  - {sub[0]}")
                lines.extend(f"{pad}    {s}" for s in sub[1:])
        else:
            dumped = value if not isinstance(value, tuple) else list(value)
            lines.append(f"{pad}{name}: {_yaml_scalar(dumped)}")


def dump_config_yaml(cfg: Config | None = None) -> str:
    """The configuration as commented YAML (units in the comments); loads back to ``cfg``."""
    cfg = cfg if cfg is not None else Config()
    lines = [
        "# iauv_toolbox configuration. Generated by `iauv config --dump`; copy and edit.",
        "# Units are in key names (_m, _s, _n, _deg, _rad, _hz ...) or in the comment above a key.",
        "# Unknown keys are errors. Keys you leave out keep these defaults.",
    ]
    _emit(cfg, 0, lines)
    return "\n".join(lines) + "\n"


# --- the configuration reference (docs/configuration.md) -----------------------------------

#: Units read from the end of a key's name, longest suffix first (when the description gives
#: none in brackets, e.g. ``[m/s]``).
_NAME_UNITS: tuple[tuple[str, str], ...] = (
    ("_kg_m3", "kg/m^3"),
    ("_kg_m2", "kg m^2"),
    ("_m_s2", "m/s^2"),
    ("_rad_s", "rad/s"),
    ("_deg_s", "deg/s"),
    ("_m_s", "m/s"),
    ("_1_m", "1/m"),
    ("_kgf", "kgf"),
    ("_kg", "kg"),
    ("_hz", "Hz"),
    ("_deg", "deg"),
    ("_rad", "rad"),
    ("_px", "px"),
    ("_us", "µs"),
    ("_ms", "ms"),
    ("_nm", "N m"),
    ("_n", "N"),
    ("_pa", "Pa"),
    ("_m", "m"),
    ("_s", "s"),
)


def _unit(name: str, description: str) -> str:
    import re

    m = re.search(r"\[([^\]]+)\]", description)
    if m:
        return m.group(1)
    for suffix, unit in _NAME_UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def _type_name(annotation: Any) -> str:
    import types
    import typing

    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Literal:
        return "one of " + ", ".join(f"`{a}`" for a in args)
    if origin is typing.Union or origin is types.UnionType:
        inner = [a for a in args if a is not type(None)]
        names = " or ".join(_type_name(a) for a in inner)
        return f"{names} or null" if len(inner) < len(args) else names
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_plural(_type_name(args[0]))}"
        if args and all(a == args[0] for a in args):
            return f"list of {len(args)} {_plural(_type_name(args[0]))}"
        return "list [" + ", ".join(_type_name(a) for a in args) + "]"
    if origin is list:
        return f"list of {_type_name(args[0])}" if args else "list"
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return "mapping"
    scalar = {float: "float", int: "int", bool: "bool", str: "string"}
    if annotation in scalar:
        return scalar[annotation]
    return str(annotation).replace("typing.", "")


def _plural(type_name: str) -> str:
    return (
        f"{type_name}s" if type_name in ("float", "int", "bool", "string", "mapping") else type_name
    )


def _bounds(info: Any) -> str:
    ops = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
    out = []
    for meta in info.metadata:
        for attr, sym in ops:
            v = getattr(meta, attr, None)
            if v is not None:
                out.append(f"{sym} {v:g}" if isinstance(v, float) else f"{sym} {v}")
    return ", ".join(out)


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _default_text(value: Any) -> str:
    if isinstance(value, BaseModel):
        return ""
    if isinstance(value, tuple) and value and isinstance(value[0], BaseModel):
        return f"{len(value)} entries (see `iauv config --dump`)"
    dumped = list(value) if isinstance(value, tuple) else value
    return f"`{_yaml_scalar(dumped)}`"


def _model_of(annotation: Any) -> type[BaseModel] | None:
    """The model class inside ``Model``, ``Model | None`` or ``tuple[Model, ...]``."""
    import typing

    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for a in typing.get_args(annotation):
        m = _model_of(a)
        if m is not None:
            return m
    return None


def _reference_rows(
    cls: type[BaseModel], instance: BaseModel | None, prefix: str, rows: list[str]
) -> None:
    from pydantic_core import PydanticUndefined

    for name, info in cls.model_fields.items():
        key = f"{prefix}{name}"
        sub = _model_of(info.annotation)
        desc = info.description or (sub.__doc__ or "" if sub is not None else "")
        if instance is not None:
            value: Any = getattr(instance, name)
            default = _default_text(value)
        elif info.default is not PydanticUndefined:
            value = info.default
            default = _default_text(value)
        elif info.default_factory is not None:
            value = info.default_factory()  # type: ignore[call-arg]
            default = _default_text(value)
        else:
            value, default = None, "required"
        typ = _type_name(info.annotation)
        bounds = _bounds(info)
        if bounds:
            typ = f"{typ} ({bounds})"
        rows.append(
            f"| `{key}` | {_cell(typ)} | {_cell(_unit(name, desc))} | {_cell(default)} "
            f"| {_cell(desc)} |"
        )
        if sub is None:
            continue
        if isinstance(value, BaseModel):
            _reference_rows(type(value), value, f"{key}.", rows)
        else:  # a list of entries, or an optional section that is off by default
            item = "[]" if "list" in _type_name(info.annotation) else ""
            _reference_rows(sub, None, f"{key}{item}.", rows)


def config_reference_markdown() -> str:
    """The configuration reference: every key (dotted path) with its type, unit, default and
    meaning, from the schema (``iauv config --reference > docs/configuration.md``)."""
    cfg = Config()
    out = [
        "# Configuration reference",
        "",
        "Generated from the schema by `iauv config --reference > docs/configuration.md` "
        "(a test keeps it in step). `iauv config --dump` prints the same defaults as a "
        "commented YAML file to copy and edit; `iauv config --check FILE` validates a file.",
        "",
        "Keys are dotted paths into the YAML file; `name[].key` is a key of every entry of the "
        "list `name`. Keys you leave out keep their defaults; lists are replaced whole. "
        "Unknown keys are errors. Types are strict: a `float` takes a number (`3` or `3.0`), "
        'never `true` or a quoted `"3"`; an `int` takes a whole number written without a '
        "decimal point; a `bool` takes only `true` or `false`; a list of N takes exactly N "
        "elements. NaN and infinity are rejected everywhere. Units are SI with angles in "
        "radians unless the key's name or the unit column says otherwise (`_deg`); `-` is "
        "dimensionless.",
        "",
    ]
    for name, info in Config.model_fields.items():
        section = getattr(cfg, name)
        out += [f"## `{name}`", "", _cell(info.description or ""), ""]
        out += ["| key | type | unit | default | meaning |", "|---|---|---|---|---|"]
        rows: list[str] = []
        _reference_rows(type(section), section, f"{name}.", rows)
        out += rows
        out.append("")
    return "\n".join(out)
