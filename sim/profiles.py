"""Plant profiles: draw one concrete ``sim.plant`` (and water) per trial from its seed.

``nominal`` draws nothing (the configuration as it stands). ``realistic`` and ``hard`` draw
every deviation of :class:`~iauv_toolbox.config.plant.PlantConfig` from the distributions of
``sim.profiles.<name>`` (see :mod:`iauv_toolbox.config.plant` for the ranges and their
grounds), plus a constant horizontal current and, where the profile sets one, a turbidity.
The draw uses its own generator, ``SeedSequence([seed, PROFILE_STREAM])``, so it changes no
other random stream of the trial.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from iauv_toolbox.config import Config, config_from_dict
from iauv_toolbox.config.plant import PROFILE_NAMES, ProfileConfig

#: Spawn key of the profile draw's generator (apart from the trial's other streams).
PROFILE_STREAM = 12


def _pm(rng: np.random.Generator, half: float, n: int) -> list[float]:
    return [float(x) for x in rng.uniform(-half, half, n)] if half > 0 else [0.0] * n


def _in(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(lo) if lo == hi else float(rng.uniform(lo, hi))


def draw_profile(cfg: Config, profile: str, seed: int) -> dict[str, Any]:
    """The configuration overrides one trial of ``profile`` runs with (``{}`` for nominal).

    Returns a mapping ``{"sim": {"plant": ..., "current": ..., "optics": ...}}`` to merge into
    the configuration; it is also what the trial's report records as drawn.
    """
    if profile not in PROFILE_NAMES:
        raise ValueError(f"profile must be one of {', '.join(PROFILE_NAMES)}, is {profile!r}")
    if profile == "nominal":
        return {}
    p: ProfileConfig = getattr(cfg.sim.profiles, profile)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), PROFILE_STREAM]))
    n_thr = len(cfg.vehicle.thrusters)
    gains = [1.0 + g for g in _pm(rng, p.thruster_gain_frac, n_thr)]
    weak: dict[str, Any] | None = None
    if p.weak_thruster_gain is not None:
        i = int(rng.integers(n_thr))
        g = _in(rng, p.weak_thruster_gain)
        gains[i] *= g
        weak = {"index": i, "name": cfg.vehicle.thrusters[i].name, "gain": g}
    cb = [float(rng.uniform(-h, h)) if h > 0 else 0.0 for h in p.center_of_buoyancy_m]
    sign = 1.0 if rng.random() < 0.5 else -1.0
    plant = {
        "mass_frac": _pm(rng, p.mass_frac, 1)[0],
        "inertia_frac": _pm(rng, p.inertia_frac, 3),
        "added_mass_frac": _pm(rng, p.added_mass_frac, 6),
        "damping_linear_frac": _pm(rng, p.damping_frac, 6),
        "damping_quadratic_frac": _pm(rng, p.damping_frac, 6),
        "center_of_buoyancy_offset_m": cb,
        "net_buoyancy_offset_n": _in(rng, p.net_buoyancy_n),
        "thrusters": {
            "gain": gains,
            "deadband": _in(rng, p.thruster_deadband),
            "time_constant_frac": _pm(rng, p.thruster_time_constant_frac, 1)[0],
        },
        "camera": {
            "focal_length_frac": _pm(rng, p.focal_length_frac, 1)[0],
            "principal_point_offset_px": _pm(rng, p.principal_point_px, 2),
            "radial_distortion": [_pm(rng, p.radial_k1, 1)[0], 0.0],
            "position_offset_m": _pm(rng, p.camera_position_m, 3),
            "rotation_offset_deg": _pm(rng, p.camera_rotation_deg, 3),
        },
        "dvl_misalignment_rpy_deg": _pm(rng, p.dvl_misalignment_deg, 3),
        "ahrs_heading_bias_near_panel_deg": sign * _in(rng, p.heading_bias_near_panel_deg),
        "compute_latency_s": _in(rng, p.compute_latency_s),
    }
    speed = float(rng.uniform(0.0, p.current_m_s)) if p.current_m_s > 0 else 0.0
    heading = float(rng.uniform(-math.pi, math.pi))
    current = [speed * math.cos(heading), speed * math.sin(heading), 0.0]
    sim: dict[str, Any] = {"plant": plant, "current": {"constant_ned_m_s": current}}
    if p.turbidity is not None:
        sim["optics"] = {"turbidity": _in(rng, p.turbidity)}
    out: dict[str, Any] = {"sim": sim}
    if weak is not None:
        out["weak_thruster"] = weak
    return out


def apply_profile(cfg: Config, profile: str, seed: int) -> tuple[Config, dict[str, Any]]:
    """``(configuration of the trial, what was drawn)``; nominal returns ``cfg`` itself.

    The drawn overrides are validated like any configuration (unknown keys, ranges).
    """
    drawn = draw_profile(cfg, profile, seed)
    if not drawn:
        return cfg, {}
    over = {"sim": drawn["sim"]}
    return config_from_dict(_merge(cfg.model_dump(mode="json"), over)), drawn


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


__all__ = ["PROFILE_STREAM", "apply_profile", "draw_profile"]
