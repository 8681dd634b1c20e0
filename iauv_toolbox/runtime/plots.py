"""Plots of runs and campaigns (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

# a Figure of its own, not pyplot: importing this module must not switch the process's
# backend (a notebook that writes a run's plots keeps its inline figures)
from matplotlib.figure import Figure

from .recorder import Recorder

_PHASE_COLOURS = {
    "transit": "#dddddd",
    "search": "#f2e6c9",
    "approach": "#d9ead3",
    "align": "#cfe2f3",
    "homing": "#d0e0e3",
    "predock": "#fce5cd",
    "push": "#f4cccc",
    "backoff": "#ead1dc",
    "recovery": "#ead1dc",
    "docked": "#b6d7a8",
}


def plot_trajectory(rec: Recorder, path: str | Path, title: str = "") -> Path:
    """North, east, down and yaw against time, estimate and ground truth, like the paper's Fig. 5.

    Detections are ticks along the top of each panel, gated ones in red; phases are shaded
    and labelled.
    """
    a = rec.arrays()
    t = a["t_s"]
    fig = Figure(figsize=(10, 9))
    axes = fig.subplots(4, 1, sharex=True)
    labels = ["north [m]", "east [m]", "down [m]", "yaw [deg]"]
    idx = [0, 1, 2, 5]
    changes = rec.phase_changes
    for ax, lab, i in zip(axes, labels, idx, strict=True):
        scale = np.degrees if i == 5 else (lambda x: x)
        ax.plot(t, scale(a["est_pose"][:, i]), color="C0", lw=1.4, label="estimate (EKF)")
        if np.isfinite(a["true_pose"][:, i]).any():
            ax.plot(
                t, scale(a["true_pose"][:, i]), color="k", lw=0.9, ls="--", label="ground truth"
            )
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
        for k, (ts, ph, _) in enumerate(changes):
            te = changes[k + 1][0] if k + 1 < len(changes) else (t[-1] if len(t) else ts)
            if ph in _PHASE_COLOURS:
                ax.axvspan(ts, te, color=_PHASE_COLOURS[ph], alpha=0.5, lw=0)
        ylo, yhi = ax.get_ylim()
        if rec.detections_t_s:
            ax.plot(rec.detections_t_s, np.full(len(rec.detections_t_s), yhi), "|", color="g", ms=6)
        if rec.detections_gated_t_s:
            ax.plot(
                rec.detections_gated_t_s,
                np.full(len(rec.detections_gated_t_s), yhi),
                "|",
                color="r",
                ms=9,
            )
        ax.set_ylim(ylo, yhi + 0.02 * (yhi - ylo))
    top = axes[0]
    for ts, ph, _ in changes:
        if ph in _PHASE_COLOURS:
            top.annotate(
                ph,
                (ts, 1.0),
                xycoords=("data", "axes fraction"),
                fontsize=7,
                rotation=45,
                va="bottom",
            )
    axes[0].legend(loc="lower left", fontsize=8)
    axes[-1].set_xlabel("time [s]  (green ticks: panel detections; red: gated)")
    fig.suptitle(title or "docking trajectory", y=0.995)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    return p


def plot_campaign_errors(
    rows: list[dict[str, Any]], path: str | Path, paper_sigma: dict[str, float]
) -> Path:
    """Per-trial pre-docking errors (north, east, down in cm, yaw in deg) with the paper's sigma."""
    fig = Figure(figsize=(13, 3.6))
    axes = fig.subplots(1, 4)
    keys = [
        ("north_m", 100, "north [cm]"),
        ("east_m", 100, "east [cm]"),
        ("down_m", 100, "down [cm]"),
        ("yaw_rad", float(np.degrees(1.0)), "yaw [deg]"),
    ]
    paper = [
        paper_sigma["north_m"] * 100,
        paper_sigma["east_m"] * 100,
        paper_sigma["down_m"] * 100,
        paper_sigma["yaw_deg"],
    ]
    for ax, (k, s, lab), ps in zip(axes, keys, paper, strict=True):
        vals = [r["prewaypoint_error"][k] * s for r in rows if r.get("prewaypoint_error")]
        pert = [bool(r["perturbation"]) for r in rows if r.get("prewaypoint_error")]
        x = np.arange(len(vals))
        v = np.asarray(vals)
        pm = np.asarray(pert, dtype=bool)
        if len(v):
            ax.scatter(x[~pm], v[~pm], s=12, label="calm")
            ax.scatter(x[pm], v[pm], s=12, marker="^", label="perturbed")
        for sgn in (-1, 1):
            ax.axhline(sgn * ps, color="r", ls="--", lw=1)
            if len(v) > 1:
                ax.axhline(np.mean(v) + sgn * np.std(v), color="C2", ls=":", lw=1)
        ax.set_title(lab, fontsize=10)
        ax.set_xlabel("trial")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(
        "error at the 0.7 m pre-docking waypoint (red: paper's ±σ; green: this campaign's ±σ)"
    )
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    return p
