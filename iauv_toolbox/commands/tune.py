"""``iauv tune``: identify the per-axis velocity dynamics and design the PID cascade.

Step tests in the simulator (the back end registered as ``sim``, through the same registry
``iauv dock`` uses) or a recording of a run (``--from-recording``, e.g. of ``iauv dock
--record``) give per-axis models; the velocity PI + feed-forward and the pose P are designed
from them with python-control and written as a configuration overlay for ``--config``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from ..config import Config, ConfigError, config_from_dict, dump_config_yaml
from ..config.plant import PROFILE_NAMES
from ..config.root import _deep_merge
from ..control.tuning import AXES
from ..runtime.outputs import folder_problem
from ._common import add_config_args, config_from_args


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "tune",
        help="identify the velocity dynamics and design the PID gains; writes a config overlay",
        description="Identify surge, sway, heave and yaw velocity dynamics (M dv/dt + (d_lin + "
        "d_quad |v|) v = u(t - T_d)) from open-loop force step tests in the simulator, or from "
        "a recorded run (--from-recording), design the velocity PI + feed-forward and the pose "
        "P with python-control (phase margin >= 60 deg, gain margin >= 6 dB, the requested "
        "bandwidth lowered until they hold) and write them as a configuration overlay (--out) "
        "that iauv dock --config BASE --config OUT layers on its base.",
    )
    add_config_args(p)
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE.yaml",
        help="the overlay to write; an existing file is refused before any test runs",
    )
    p.add_argument(
        "--from-recording",
        metavar="FILE.mcap",
        help="identify from this recording (iauv dock --record) instead of simulator step tests",
    )
    p.add_argument(
        "--axes",
        nargs="+",
        choices=AXES,
        default=list(AXES),
        help="axes to identify and tune (default: all four)",
    )
    p.add_argument(
        "--bandwidth",
        nargs="+",
        type=float,
        metavar="RAD_S",
        help="requested velocity-loop crossover [rad/s]: one value for every axis or one per "
        "--axes entry (default: 2 for surge, sway, heave; 4 for yaw); lowered until the "
        "margins hold",
    )
    p.add_argument(
        "--pose-factor",
        type=float,
        default=3.0,
        help="pose-loop crossover = velocity crossover / this factor (default: 3)",
    )
    p.add_argument(
        "--latency",
        type=float,
        default=0.1,
        metavar="S",
        help="latency allowance [s] on top of the identified delay (default: 0.1, the 60-100 ms "
        "of compute latency the gains must tolerate)",
    )
    p.add_argument(
        "--seed",
        type=int,
        help="seed of the simulated step tests (default: 0; not with a recording)",
    )
    p.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        help="simulated plant for the step tests: nominal (the on-board model; the default), "
        "realistic or hard (deviations drawn with --seed); not with a recording",
    )
    p.add_argument(
        "--velocity-source",
        choices=("sensors", "estimate"),
        default="sensors",
        help="identify from the DVL/AHRS measurements (default) or from the EKF's velocity",
    )
    p.add_argument(
        "--min-r2",
        type=float,
        default=0.9,
        metavar="R2",
        help="refuse to design from a fit whose simulated velocity explains less than this "
        "fraction of the measured variance (an axis the data do not excite; default: 0.9)",
    )
    p.set_defaults(func=run)


def _err(msg: str) -> int:
    print(f"iauv tune: {msg}", file=sys.stderr)
    return 2


def _out_problem(out: Path) -> str | None:
    if out.exists():
        return f"--out {str(out)!r} already exists; iauv tune never overwrites a file"
    if out.suffix.lower() not in (".yaml", ".yml"):
        return f"--out {str(out)!r} must end in .yaml or .yml"
    folder = out.parent if str(out.parent) else Path(".")
    problem = folder_problem(folder)
    return None if problem is None else f"--out {str(out)!r}: its folder {str(folder)!r} {problem}"


def _bandwidths(args: argparse.Namespace) -> dict[str, float] | str:
    from ..tuning import DEFAULT_BANDWIDTH_RAD_S

    bw = args.bandwidth
    if bw is None:
        return {a: DEFAULT_BANDWIDTH_RAD_S[a] for a in args.axes}
    if len(bw) not in (1, len(args.axes)):
        return (
            f"--bandwidth takes 1 value or {len(args.axes)} (one per --axes entry), got {len(bw)}"
        )
    if any(not (math.isfinite(b) and b > 0) for b in bw):
        return f"--bandwidth must be finite and > 0 [rad/s], is {bw}"
    vals = bw * len(args.axes) if len(bw) == 1 else bw
    return dict(zip(args.axes, vals, strict=True))


def _start_poses(cfg: Config) -> dict[str, Any]:
    """Mid-tank start poses, 1.5 m from the centre away from the panel, heading along the
    tank's long side for surge (and heave, yaw) and across it for sway, so each doublet
    travels along the long side."""
    from ..types import NedPose

    n, e, d = (s / 2.0 for s in cfg.tank.size_m)
    long_north = cfg.tank.size_m[0] >= cfg.tank.size_m[1]
    if long_north:
        n -= math.copysign(1.5, cfg.panel.pose.north_m - n)
    else:
        e -= math.copysign(1.5, cfg.panel.pose.east_m - e)
    yaw = 0.0 if long_north else math.pi / 2
    poses = {a: NedPose(n, e, d, 0.0, 0.0, yaw) for a in AXES}
    poses["sway"] = NedPose(n, e, d, 0.0, 0.0, yaw + math.pi / 2)
    return poses


def run(args: argparse.Namespace) -> int:
    if args.controller == "mpc":
        return _err(
            "--controller mpc: iauv tune designs the PID cascade's gains (its step tests hold "
            "the other axes with the cascade); leave --controller out"
        )
    if args.from_recording is not None:
        given = [
            f for f, v in (("--seed", args.seed), ("--profile", args.profile)) if v is not None
        ]
        if given:
            return _err(
                f"{' and '.join(given)}: for the simulator's step tests, not with "
                "--from-recording (the recorded vehicle is the plant)"
            )
    args.seed = 0 if args.seed is None else args.seed
    args.profile = "nominal" if args.profile is None else args.profile
    if args.seed < 0:
        return _err(f"--seed must be >= 0, is {args.seed}")
    if not (math.isfinite(args.latency) and args.latency >= 0):
        return _err(f"--latency must be finite and >= 0 [s], is {args.latency}")
    if not (math.isfinite(args.pose_factor) and args.pose_factor > 0):
        return _err(f"--pose-factor must be finite and > 0, is {args.pose_factor}")
    if not 0.0 <= args.min_r2 <= 1.0:  # also false for NaN
        return _err(f"--min-r2 must lie in [0, 1], is {args.min_r2}")
    if len(set(args.axes)) != len(args.axes):
        return _err(f"--axes lists an axis twice: {args.axes}")
    bws = _bandwidths(args)
    if isinstance(bws, str):
        return _err(bws)
    out = Path(args.out)
    problem = _out_problem(out)
    if problem is not None:
        return _err(problem)
    # the cascade holds the other axes in the step tests, whatever back end the base selects
    cfg = config_from_args(args, {"control": {"backend": "pid"}})
    if cfg is None:
        return 2

    from ..tuning import (
        DesignError,
        DesignSpec,
        design,
        design_table,
        identify,
        overlay_dict,
        overlay_text,
        run_step_tests,
        step_data_from_recording,
        write_overlay,
    )

    provenance: dict[str, Any] = {"base configuration": " + ".join(args.config or ["defaults"])}
    if args.from_recording is not None:
        from ..runtime.recording import RecordingError, read_recording

        if Path(args.from_recording).is_dir():
            return _err(
                f"--from-recording {args.from_recording}: is a folder, not a recording "
                "(the .mcap file iauv dock --record writes)"
            )
        try:
            rec = read_recording(args.from_recording)
        except RecordingError as err:
            return _err(f"--from-recording {err}")
        try:
            data = {
                a: step_data_from_recording(rec, a, velocity_source=args.velocity_source)
                for a in args.axes
            }
        except (ValueError, ConfigError) as err:
            return _err(f"--from-recording {args.from_recording}: {err}")
        d0 = next(iter(data.values()))
        spans = d0.info["spans_s"]
        provenance |= {
            "data": f"recording {args.from_recording} ({rec.source} run)",
            "sha256": d0.info["sha256"],
            "velocity": args.velocity_source,
            "used": f"{sum(b - a for a, b in spans):.1f} s of free flight in {len(spans)} "
            f"stretch(es), phases {', '.join(d0.info['excluded_phases'])} left out",
        }
    else:
        from ..runtime.backends import load_backend

        try:
            be: Any = load_backend("sim")
        except LookupError as err:
            return _err(str(err))
        if not hasattr(be, "make_vehicle"):
            return _err("the installed 'sim' back end has no make_vehicle(); update the project")
        poses = _start_poses(cfg)
        factories = {
            a: (lambda p=poses[a]: be.make_vehicle(cfg, args.seed, p, args.profile))
            for a in args.axes
        }
        print(
            f"step tests in the simulator: axes {' '.join(args.axes)}, seed {args.seed}, "
            f"plant profile {args.profile}",
            flush=True,
        )
        src = f"simulator step tests, seed {args.seed}, profile {args.profile}"
        data = run_step_tests(
            cfg, factories, args.axes, velocity_source=args.velocity_source, source=src
        )
        provenance |= {
            "data": src,
            "velocity": args.velocity_source,
            "plans": "; ".join(
                f"{a} +-{d.info['amplitudes']} for {d.info['on_s']} s, {d.info['off_s']} s off"
                for a, d in data.items()
            ),
        }
    try:
        models = identify(data)
    except ValueError as err:
        return _err(f"identification failed: {err}")
    print(models_table(models))
    poor = [f"{a} (R^2 {m.r2:.3f})" for a, m in models.items() if not m.r2 >= args.min_r2]
    if poor:
        return _err(
            f"--axes: the data do not identify {', '.join(poor)} (--min-r2 {args.min_r2:g}); "
            "leave the axis out or use data that excite it"
        )
    specs = {
        a: DesignSpec(
            velocity_bandwidth_rad_s=bws[a],
            pose_factor=args.pose_factor,
            latency_s=args.latency,
        )
        for a in args.axes
    }
    try:
        designs = design(models, 1.0 / cfg.control.rate_hz, specs)
    except DesignError as err:
        return _err(f"--bandwidth: {err}")
    print(design_table(designs))
    try:  # the overlay must validate on its base before it is written
        base = _deep_merge(_base_dict(cfg), overlay_dict(designs, cfg))
        config_from_dict(base, f"{out} on its base")
    except ConfigError as err:
        return _err(str(err))
    try:
        write_overlay(out, overlay_text(designs, cfg, provenance))
    except FileExistsError:
        return _err(f"--out {str(out)!r} appeared while the tests ran; not overwritten")
    except OSError as err:
        return _err(f"--out {str(out)!r}: cannot write ({err.strerror or err})")
    cfgs = " ".join(f"--config {c}" for c in (args.config or []))
    print(f"wrote {out} (use: iauv dock {cfgs + ' ' if cfgs else ''}--config {out})")
    return 0


def _base_dict(cfg: Config) -> dict[str, Any]:
    import yaml

    data: dict[str, Any] = yaml.safe_load(dump_config_yaml(cfg))
    return data


def models_table(models: dict[str, Any]) -> str:
    """Fixed-width table of identified models (what ``iauv tune`` prints)."""
    lines = [
        f"{'axis':6} {'M':>9} {'d_lin':>9} {'d_quad':>9} {'delay':>6} {'bias':>8} {'R2':>7} "
        f"{'NRMSE':>7} {'samples':>7}",
        f"{'':6} {'kg|kgm2':>9} {'Ns/m':>9} {'Ns2/m2':>9} {'s':>6} {'N|Nm':>8} {'':>7} {'':>7} "
        f"{'':>7}",
    ]
    for a, m in models.items():
        lines.append(
            f"{a:6} {m.mass:9.2f} {m.d_lin:9.2f} {m.d_quad:9.2f} {m.delay_s:6.3f} {m.bias:8.2f} "
            f"{m.r2:7.4f} {m.nrmse:7.4f} {m.n_samples:7d}"
        )
    return "\n".join(lines)
