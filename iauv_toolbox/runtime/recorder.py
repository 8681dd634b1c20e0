"""Time series of one run: estimates, ground truth (when the back end has it), phases, detections."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..types import FloatArray


@dataclass
class Recorder:
    """Append-only log, one row per control tick, plus event lists."""

    t_s: list[float] = field(default_factory=list)
    est_pose: list[FloatArray] = field(default_factory=list)  # n, e, d, roll, pitch, yaw
    est_twist: list[FloatArray] = field(default_factory=list)  # u, v, w, p, q, r
    true_pose: list[FloatArray] = field(default_factory=list)
    phase: list[str] = field(default_factory=list)
    wrench: list[FloatArray] = field(default_factory=list)
    setpoints: list[FloatArray] = field(default_factory=list)
    detections_t_s: list[float] = field(default_factory=list)
    detections_gated_t_s: list[float] = field(default_factory=list)
    phase_changes: list[tuple[float, str, str]] = field(default_factory=list)
    est_panel: list[FloatArray] = field(default_factory=list)  # n, e, d, roll, pitch, yaw
    seated: list[bool] = field(default_factory=list)  # ground truth, when the back end has it

    def log(
        self,
        t: float,
        est_pose: FloatArray | None,
        est_twist: FloatArray | None,
        true_pose: FloatArray | None,
        phase: str,
        wrench: FloatArray,
        setpoints: FloatArray,
        est_panel: FloatArray | None = None,
    ) -> None:
        nan6 = np.full(6, np.nan)
        self.t_s.append(t)
        self.est_pose.append(nan6 if est_pose is None else est_pose)
        self.est_twist.append(nan6 if est_twist is None else est_twist)
        self.true_pose.append(nan6 if true_pose is None else true_pose)
        self.phase.append(phase)
        self.wrench.append(wrench)
        self.setpoints.append(setpoints)
        self.est_panel.append(nan6 if est_panel is None else est_panel)

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-tick series as arrays."""
        return {
            "t_s": np.asarray(self.t_s),
            "est_pose": np.asarray(self.est_pose).reshape(-1, 6),
            "est_twist": np.asarray(self.est_twist).reshape(-1, 6),
            "true_pose": np.asarray(self.true_pose).reshape(-1, 6),
            "wrench": np.asarray(self.wrench).reshape(len(self.t_s), -1),
            "setpoints": np.asarray(self.setpoints).reshape(len(self.t_s), -1),
            "est_panel": np.asarray(self.est_panel).reshape(-1, 6),
        }
