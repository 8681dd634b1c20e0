"""The simulator's camera view: one :class:`sim.camera.CameraRenderer`, made on first use.

The renderer (OpenGL context, scene, buffers) is created once and reused for every frame of
every run of a simulator; a reset re-seeds its pixel noise only. Kinematics for a frame are
positions only (``mj_kinematics`` + ``mj_camlight``): the solver's warm start, and so the
trajectory, are untouched by rendering.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from iauv_toolbox.config import Config  # noqa: E402
from iauv_toolbox.config.plant import CameraPlantConfig  # noqa: E402
from iauv_toolbox.interfaces.measurements import CameraFrame  # noqa: E402


class CameraView:
    """Renders the vehicle's camera from a simulator's model and data.

    Parameters
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The simulator's model and data.
    cfg : Config
        ``vehicle.camera`` and ``sim.optics``.
    plant : CameraPlantConfig
        How the real camera differs from its calibration (``sim.plant.camera``).
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, cfg: Config, plant: CameraPlantConfig
    ) -> None:
        self._model, self._data, self._cfg, self._plant = model, data, cfg, plant
        self.renderer: Any = None
        """The :class:`sim.camera.CameraRenderer` once made, else None."""
        self._rng: np.random.Generator = np.random.default_rng(0)

    def reseed(self, rng: np.random.Generator) -> None:
        """Pixel noise of the next frames from ``rng`` (a new run)."""
        self._rng = rng
        if self.renderer is not None and hasattr(self.renderer, "_rng"):
            self.renderer._rng = rng  # pixel noise re-seeded with the run

    def make_renderer(self) -> Any:
        """The renderer, created on first use."""
        if self.renderer is None:
            from .camera import CameraRenderer

            self.renderer = CameraRenderer(self._model, self._cfg, rng=self._rng, plant=self._plant)
        return self.renderer

    def kinematics(self) -> None:
        """Positions of the current state for rendering (velocities and warm start untouched)."""
        mujoco.mj_kinematics(self._model, self._data)
        mujoco.mj_camlight(self._model, self._data)

    def render(self, stamp_s: float) -> CameraFrame:
        """A frame of the current state, stamped ``stamp_s`` [s] (the renderer makes the
        positions current itself, as :meth:`kinematics` does)."""
        frame: CameraFrame = self.make_renderer().render(self._data, stamp_s)
        return frame

    def close(self) -> None:
        """Release the renderer; safe to call twice."""
        if self.renderer is not None and hasattr(self.renderer, "close"):
            self.renderer.close()
        self.renderer = None


__all__ = ["CameraView"]
