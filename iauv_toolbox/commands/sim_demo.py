"""``iauv sim-demo``: drive the simulated Girona 500 with fixed thrust patterns and plot it.

No estimator, no controller: the vehicle holds a sequence of thruster setpoints (surge, turn,
sway and dive, turn back, coast) for ``--seconds``, so what you see is the simulator alone —
rigid body with added mass, damping on the water-relative velocity, buoyancy at the centre of
buoyancy, lagged thrusters, current, optional perturbation jet, contacts with tank and panel.

Writes to ``--out``: ``trajectory.png`` (top view with tank and panel, depth, attitude,
thruster forces over time), ``camera_approach.png`` (a rendered frame from the 2 m approach
point facing the panel), ``camera_last.png`` (the camera at the end of the run) and
``summary.json``; prints the summary.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

#: The demo's thrust pattern: (fraction of the run where the segment starts, label, setpoints
#: of [surge_port, surge_starboard, heave_bow, heave_stern, sway]); held until the next one.
DEMO_PATTERN: tuple[tuple[float, str, tuple[float, float, float, float, float]], ...] = (
    (0.00, "surge ahead", (0.35, 0.35, 0.0, 0.0, 0.0)),
    (0.20, "turn to starboard", (0.3, -0.15, 0.0, 0.0, 0.0)),
    (0.40, "sway and dive", (0.0, 0.0, 0.12, 0.12, 0.3)),
    (0.60, "turn to port and rise", (0.15, 0.3, -0.12, -0.12, 0.0)),
    (0.80, "coast", (0.0, 0.0, 0.0, 0.0, 0.0)),
)
#: Start of the run: NED position [m] and yaw [deg], in open water in the tank's west half.
DEMO_START = ((2.5, 1.5, 2.5), 10.0)
#: Control period of the demo loop (how often it advances the simulator) [s].
DEMO_PERIOD_S = 0.1


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "sim-demo",
        help="drive the simulated vehicle with thrust patterns; plot trajectory and a camera frame",
        description=(
            "Drive the simulated Girona 500 with fixed thrust patterns (no estimator, no "
            "controller) and write trajectory.png, camera_approach.png, camera_last.png and "
            "summary.json to --out; prints the summary."
        ),
    )
    p.add_argument("--config", metavar="FILE", help="configuration YAML (default: built-in)")
    p.add_argument("--seconds", type=float, default=60.0, help="simulated time [s] (default 60)")
    p.add_argument(
        "--out", metavar="DIR", default="runs/sim_demo", help="output folder (runs/sim_demo)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of current, sensors, perturbation")
    p.add_argument(
        "--perturbation", action="store_true", help="switch the §7 perturbation thruster on"
    )
    p.add_argument("--no-camera", action="store_true", help="skip rendering (no camera PNGs)")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the outputs of an earlier run in --out (refused without it)",
    )
    p.set_defaults(func=run)


#: Files a run writes into --out (what --force allows to be replaced).
OUTPUTS = ("trajectory.png", "camera_approach.png", "camera_last.png", "summary.json")


def run(args: argparse.Namespace) -> int:
    from ..config import ConfigError, load_config
    from ._common import check_out_dir

    if not (math.isfinite(args.seconds) and 0.0 < args.seconds <= 3600.0):
        print(f"iauv sim-demo: --seconds must be in (0, 3600], is {args.seconds}", file=sys.stderr)
        return 2
    try:
        cfg = load_config(args.config)
    except ConfigError as err:
        print(f"iauv sim-demo: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    problem = check_out_dir(out, OUTPUTS, args.force)
    if problem is not None:  # before the simulator starts: nothing on disk is replaced
        print(f"iauv sim-demo: {problem}", file=sys.stderr)
        return 2
    summary = simulate_and_plot(
        cfg,
        seconds=float(args.seconds),
        out=out,
        seed=int(args.seed),
        perturbation=bool(args.perturbation),
        camera=not args.no_camera,
    )
    for k, v in summary.items():
        print(f"{k:>28}: {v}")
    print(f"{'written':>28}: {', '.join(sorted(p.name for p in out.iterdir()))} in {out}")
    return 0


def simulate_and_plot(
    cfg: Any, seconds: float, out: Path, seed: int, perturbation: bool, camera: bool
) -> dict[str, Any]:
    """Run the demo, write the figures and ``summary.json``; returns the summary."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import numpy as np

    from ..geometry.layout import pose_in_front
    from ..interfaces.measurements import ThrusterCommand
    from ..runtime.backends import load_backend
    from ..types import NedPose

    # the simulator through its entry point (``iauv_toolbox.backends``): the core never
    # imports the ``sim`` package by name
    backend: Any = load_backend("sim")
    sim = backend.Simulator(cfg, seed=seed, camera=False, perturbation=perturbation)
    try:
        if camera:
            p, yaw = pose_in_front(cfg.panel, cfg.mission.approach_distance_m)
            sim.reset(NedPose(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.0, yaw))
            _save_png(out / "camera_approach.png", sim.render_camera().image)
        (n0, e0, d0), yaw0 = DEMO_START
        sim.reset(NedPose(n0, e0, d0, 0.0, 0.0, math.radians(yaw0)))
        rows: list[list[float]] = []
        counts: dict[str, int] = {}
        seg = -1
        n = int(round(seconds / DEMO_PERIOD_S))
        wall0 = time.perf_counter()
        for k in range(n + 1):
            t = k * DEMO_PERIOD_S
            frac = t / seconds
            s = max(i for i, (f, _, _) in enumerate(DEMO_PATTERN) if f <= frac + 1e-12)
            if s != seg:
                seg = s
                sim.command(ThrusterCommand(t, np.array(DEMO_PATTERN[s][2], dtype=float)))
            if k > 0:
                for m in sim.advance(t):
                    counts[type(m).__name__] = counts.get(type(m).__name__, 0) + 1
            st = sim.true_state()
            rows.append(
                [
                    st.stamp_s,
                    *st.pose.position,
                    *st.pose.rpy,
                    *st.twist.as_array(),
                    *sim.thruster_forces_n(),
                    *sim.perturbation_force_on_vehicle_n(),
                ]
            )
        wall = time.perf_counter() - wall0
        if camera:
            _save_png(out / "camera_last.png", sim.render_camera().image)
        report = None
        try:
            report = sim.contact_report()
        except RuntimeError:
            pass
    finally:
        sim.close()
    a = np.array(rows)
    speed = np.linalg.norm(a[:, 7:10], axis=1)
    travelled = float(np.sum(np.linalg.norm(np.diff(a[:, 1:4], axis=0), axis=1)))
    pert = np.linalg.norm(a[:, 18:21], axis=1)
    summary: dict[str, Any] = {
        "simulated_s": round(float(a[-1, 0]), 3),
        "wall_s": round(wall, 3),
        "realtime_factor": round(float(a[-1, 0]) / max(wall, 1e-9), 1),
        "distance_travelled_m": round(travelled, 3),
        "max_speed_m_s": round(float(speed.max()), 3),
        "final_position_ned_m": [round(float(x), 3) for x in a[-1, 1:4]],
        "final_yaw_deg": round(math.degrees(float(a[-1, 6])), 2),
        "depth_range_m": [round(float(a[:, 3].min()), 3), round(float(a[:, 3].max()), 3)],
        "max_abs_roll_deg": round(math.degrees(float(np.abs(a[:, 4]).max())), 2),
        "max_abs_pitch_deg": round(math.degrees(float(np.abs(a[:, 5]).max())), 2),
        "perturbation_force_n_range": [round(float(pert.min()), 2), round(float(pert.max()), 2)],
        "measurements": dict(sorted(counts.items())),
        "hull_collision_events": getattr(report, "collision_events", None),
    }
    _plot(cfg, a, out / "trajectory.png", seconds)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return summary


def _save_png(path: Path, rgb: Any) -> None:
    import cv2

    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"cannot write {path}")


def _plot(cfg: Any, a: Any, path: Path, seconds: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..geometry.layout import panel_frame

    t = a[:, 0]
    fig, ax = plt.subplots(2, 2, figsize=(12, 8), constrained_layout=True)
    top = ax[0, 0]
    N, E, _ = cfg.tank.size_m
    top.plot([0, 0, E, E, 0], [0, N, N, 0, 0], "k-", lw=1, label="tank")
    p0, R = panel_frame(cfg.panel)
    hw = cfg.panel.structure.back_plate_half_size_yz_m[0]
    ends = np.array([p0 + R @ np.array([0.0, s * hw, 0.0]) for s in (-1, 1)])
    top.plot(ends[:, 1], ends[:, 0], "r-", lw=4, label="panel")
    top.plot(a[:, 2], a[:, 1], "b-", label="vehicle")
    top.plot(a[0, 2], a[0, 1], "go", label="start")
    step = max(1, len(a) // 25)
    top.quiver(
        a[::step, 2],
        a[::step, 1],
        np.sin(a[::step, 6]),
        np.cos(a[::step, 6]),
        scale=25,
        width=0.003,
        color="b",
    )
    top.set_xlabel("east [m]")
    top.set_ylabel("north [m]")
    top.set_aspect("equal")
    top.set_title("top view (arrows: heading)")
    top.legend(loc="lower right", fontsize=8)
    ax[0, 1].plot(t, a[:, 3])
    ax[0, 1].invert_yaxis()
    ax[0, 1].set_ylabel("depth [m]")
    ax[0, 1].set_title("depth")
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax[1, 0].plot(t, np.degrees(a[:, 4 + i]), label=name)
    ax[1, 0].set_ylabel("[deg]")
    ax[1, 0].set_title("attitude")
    ax[1, 0].legend(fontsize=8)
    for i, th in enumerate(cfg.vehicle.thrusters):
        ax[1, 1].plot(t, a[:, 13 + i], label=th.name)
    ax[1, 1].set_ylabel("[N]")
    ax[1, 1].set_title("produced thruster forces")
    ax[1, 1].legend(fontsize=8)
    for axis in (ax[0, 1], ax[1, 0], ax[1, 1]):
        axis.set_xlabel("time [s]")
        for f, _label, _ in DEMO_PATTERN:
            axis.axvline(f * seconds, color="grey", lw=0.5, ls=":")
    fig.suptitle("iauv sim-demo: thrust patterns " + " / ".join(p[1] for p in DEMO_PATTERN))
    fig.savefig(path, dpi=110)
    plt.close(fig)
