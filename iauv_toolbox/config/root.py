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


def _format_validation_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        lines.append(f"  {key}: {msg}")
    return "\n".join(lines)


def config_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Config:
    """Validate a nested mapping (e.g. parsed YAML) into a frozen :class:`Config`."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: the top level must be a mapping, is {type(data).__name__}")
    try:
        return Config.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(
            f"{source}: invalid configuration\n{_format_validation_error(err)}"
        ) from None


def read_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML file with the safe loader; ``!!python`` tags and other tricks are errors."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{p}: cannot read configuration ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{p}: not valid (safe) YAML: {err}") from None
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
