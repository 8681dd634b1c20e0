"""Write designed gains as a configuration overlay for ``--config``.

The overlay holds only the keys the design sets, at their schema paths
(``iauv config --dump``)::

    control.velocity.gains.<axis>.kp / ti_s     velocity PI
    control.pose.gains.<axis>.kp                pose P (ti_s 0, td_s 0)
    control.feedforward.source: explicit
    control.feedforward.coefficients.<axis>     (a, b, c) = (0, d_lin, d_quad) identified

The feed-forward table is written for all four axes (``source: explicit`` reads every
axis from it): the axes not tuned keep the base configuration's coefficients. Keys left out
(integral limits, derivative filters, ``feedforward.scale``) keep the base configuration's
values: ``iauv dock --config base.yaml --config overlay.yaml`` layers it on a base.
Everything the design started from — the identified models, the data they came from, the
bandwidths, latency and margins — is in YAML comments at the top.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from ..config import Config
from ..control.feedforward import feedforward_coefficients
from ..control.tuning import AXES
from .design import AxisDesign

_UNITS = {
    "surge": ("kg", "N s/m", "N s^2/m^2", "N", "m/s"),
    "sway": ("kg", "N s/m", "N s^2/m^2", "N", "m/s"),
    "heave": ("kg", "N s/m", "N s^2/m^2", "N", "m/s"),
    "yaw": ("kg m^2", "N m s/rad", "N m s^2/rad^2", "N m", "rad/s"),
}


def _r(x: float, digits: int = 4) -> float:
    """``x`` rounded to ``digits`` significant digits (0 stays 0)."""
    if abs(x) < 1e-9 or not math.isfinite(x):
        return 0.0 if math.isfinite(x) else float(x)
    return float(f"{x:.{digits}g}")


def overlay_dict(designs: Mapping[str, AxisDesign], base: Config) -> dict[str, Any]:
    """The overlay's keys (see the module docstring) for ``designs`` on ``base``."""
    vel: dict[str, Any] = {}
    pose: dict[str, Any] = {}
    for axis, d in designs.items():
        vel[axis] = {"kp": _r(d.velocity_gains.kp), "ti_s": _r(d.velocity_gains.ti_s)}
        pose[axis] = {"kp": _r(d.pose_gains.kp), "ti_s": 0.0, "td_s": 0.0}
    ff = base.control.feedforward
    table = feedforward_coefficients(base.vehicle, ff) / (ff.scale if ff.scale > 0 else 1.0)
    coeffs: dict[str, Any] = {}
    for i, axis in enumerate(AXES):
        if axis in designs:
            a, b, c = designs[axis].feedforward
        else:
            a, b, c = (float(v) for v in table[i])
        coeffs[axis] = {"a": _r(a), "b": _r(b), "c": _r(c)}
    return {
        "control": {
            "pose": {"gains": pose},
            "velocity": {"gains": vel},
            "feedforward": {"source": "explicit", "coefficients": coeffs},
        }
    }


def _comment_lines(
    designs: Mapping[str, AxisDesign], provenance: Mapping[str, Any], base: Config
) -> list[str]:
    spec = next(iter(designs.values())).spec
    lines = [
        "Configuration overlay written by `iauv tune` (iauv_toolbox.tuning): velocity PI,",
        "feed-forward (the identified damping) and pose P designed with python-control from",
        "per-axis models identified from step-test data. Layer it on the configuration it was",
        "designed for:  iauv dock --config BASE.yaml --config THIS.yaml",
        "",
        "source:",
    ]
    lines += [f"  {k}: {v}" for k, v in provenance.items()]
    ctl = base.control
    lines += [
        "",
        "design inputs:",
        f"  control rate {ctl.rate_hz:g} Hz (zero-order hold: half a period of delay)",
        f"  latency allowance {spec.latency_s:g} s on top of the identified delay",
        f"  phase margin >= {spec.min_phase_margin_deg:g} deg, gain margin >= "
        f"{spec.min_gain_margin_db:g} dB (both loops); crossover lowered by x{spec.backoff:g} "
        "until they hold",
        f"  PI zero {spec.integral_factor:g}x below the velocity crossover; pose crossover "
        f"{spec.pose_factor:g}x below it",
        f"  kept from the base: integral limits, derivative filters, feedforward.scale "
        f"{ctl.feedforward.scale:g}",
        "",
    ]
    for axis, d in designs.items():
        m = d.model
        um, ul, uq, uf, uv = _UNITS[axis]
        lines += [
            f"{axis}: identified M {m.mass:.4g} {um}, d_lin {m.d_lin:.4g} {ul}, d_quad "
            f"{m.d_quad:.4g} {uq}, delay {m.delay_s:.3f} s, bias {m.bias:+.3g} {uf}, thruster "
            f"lag {m.actuator_lag_s:g} s (assumed)",
            f"  fit R^2 {m.r2:.4f}, NRMSE {m.nrmse:.4f}, {m.n_samples} samples over "
            f"{m.t_span_s[0]:.1f}-{m.t_span_s[1]:.1f} s, v {m.v_range[0]:+.3g}..{m.v_range[1]:+.3g} "
            f"{uv}, u {m.u_range[0]:+.3g}..{m.u_range[1]:+.3g} {uf}",
            f"  design delay {d.design_delay_s:.3f} s",
        ]
        for name, rep in (("velocity", d.velocity), ("pose", d.pose)):
            si = rep.step_info
            lines.append(
                f"  {name} loop: crossover {rep.bandwidth_rad_s:.3f} rad/s (asked "
                f"{rep.requested_bandwidth_rad_s:.3f}), PM {rep.margins.phase_margin_deg:.1f} deg, "
                f"GM {rep.gain_margin_db:.1f} dB; step: rise {si['RiseTime']:.2f} s, overshoot "
                f"{si['Overshoot']:.1f} %, settling (2 %) {si['SettlingTime']:.2f} s"
            )
    return lines


def overlay_text(
    designs: Mapping[str, AxisDesign], base: Config, provenance: Mapping[str, Any]
) -> str:
    """The overlay as YAML text: design inputs as comments, then :func:`overlay_dict`."""
    if not designs:
        raise ValueError("overlay_text: no designs")
    head = "\n".join(("# " + ln).rstrip() for ln in _comment_lines(designs, provenance, base))
    body = yaml.safe_dump(overlay_dict(designs, base), sort_keys=False, default_flow_style=False)
    return head + "\n" + body


def write_overlay(path: str | Path, text: str) -> Path:
    """Create ``path`` with ``text``; never overwrites (FileExistsError if it exists)."""
    p = Path(path)
    with p.open("x", encoding="utf-8") as f:
        f.write(text)
    return p
