"""Rendered scenes for the detector tests (imported by conftest and the tests): the MuJoCo simulator's camera, seen from chosen poses.

``scene.view(distance_m, bearing_rad, ...)`` puts the vehicle ``distance_m`` (body centre to
target centre, the paper's convention) from the target on a ray ``bearing_rad`` off the
panel's normal, heading at the target (plus ``heading_rad``), renders the camera and returns
the frame with the true panel pose in the body frame. One simulator per test module
(rendering costs ~50-100 ms a frame, the model build ~1 s).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from iauv_toolbox.config import Config  # noqa: E402
from iauv_toolbox.geometry.camera import project_points  # noqa: E402
from iauv_toolbox.geometry.layout import panel_frame  # noqa: E402
from iauv_toolbox.geometry.rotations import relative_pose, rpy_to_matrix  # noqa: E402
from iauv_toolbox.interfaces.detection import PanelDetection  # noqa: E402
from iauv_toolbox.interfaces.measurements import CameraFrame  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402


@dataclass(frozen=True)
class View:
    """A rendered frame and the truth it was rendered with."""

    frame: CameraFrame
    position_body_m: np.ndarray  # true target centre in the body frame [m]
    rpy_body_rad: np.ndarray  # true panel orientation relative to the body [rad]
    label: str = ""

    def errors(self, det: PanelDetection) -> tuple[float, float]:
        """(position error [m], orientation error angle [deg]) of a detection."""
        dp = float(np.linalg.norm(det.position_body_m - self.position_body_m))
        Ra = rpy_to_matrix(*det.rpy_body_rad)
        Rb = rpy_to_matrix(*self.rpy_body_rad)
        c = np.clip((np.trace(Ra.T @ Rb) - 1.0) / 2.0, -1.0, 1.0)
        return dp, math.degrees(math.acos(c))


class Scene:
    """The simulator placed at poses relative to the panel."""

    def __init__(self, cfg: Config) -> None:
        from sim import Simulator

        self.cfg = cfg
        self.sim = Simulator(cfg, seed=0, camera=True)
        self.panel_p, self.panel_R = panel_frame(cfg.panel)
        self.panel_yaw = math.radians(cfg.panel.pose.yaw_deg)

    def at(self, pose: NedPose, label: str = "") -> View:
        self.sim.reset(pose)
        frame = self.sim.render_camera()
        s = self.sim.true_state().pose
        tp = self.sim.true_panel_pose()
        p, rpy = relative_pose(s.position, s.rpy, tp.position, tp.rpy)
        return View(frame, p, rpy, label)

    def view(
        self,
        distance_m: float,
        bearing_rad: float = 0.0,
        heading_rad: float = 0.0,
        lateral_m: float = 0.0,
        vertical_m: float = 0.0,
        pitch_rad: float = 0.0,
        label: str = "",
    ) -> View:
        off = np.array(
            [-distance_m * math.cos(bearing_rad), -distance_m * math.sin(bearing_rad), vertical_m]
        )
        pos = self.panel_p + self.panel_R @ (off + np.array([0.0, lateral_m, 0.0]))
        yaw = self.panel_yaw + bearing_rad + heading_rad
        return self.at(NedPose.from_arrays(pos, (0.0, pitch_rad, yaw)), label)


def visible_fraction(view: View, cfg) -> float:
    """Fraction of a 9 x 9 grid on the target that projects inside the image [-]."""
    t = cfg.panel.target
    ys, zs = np.meshgrid(
        np.linspace(-t.width_m / 2, t.width_m / 2, 9),
        np.linspace(-t.height_m / 2, t.height_m / 2, 9),
    )
    from iauv_toolbox.geometry.rotations import rpy_to_matrix

    R_bp = rpy_to_matrix(*view.rpy_body_rad)
    pts_body = (
        R_bp @ np.vstack([np.zeros(ys.size), ys.ravel(), zs.ravel()])
    ).T + view.position_body_m
    f = view.frame
    pts_cam = (pts_body - f.t_body_camera_m) @ f.R_body_camera  # R^T p per row
    uv, front = project_points(f.K, pts_cam)
    h, w = f.image.shape[:2]
    inside = front & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return float(inside.mean())


def views_at_2m(scene: Scene) -> list[View]:
    return [
        scene.view(2.0, math.radians(b), vertical_m=0.05 * (i - 2), label=f"2 m, bearing {b} deg")
        for i, b in enumerate((-30, -15, 0, 15, 30))
    ]


def sweep_views(scene: Scene, cfg) -> list[View]:
    """24 seeded poses over 1-4 m and relative yaw +-30 deg, panel fully in view."""
    rng = np.random.default_rng(20)
    out: list[View] = []
    while len(out) < 24:
        d = float(rng.uniform(1.0, 4.0))
        b = float(rng.uniform(-30.0, 30.0))
        v = scene.view(
            d,
            math.radians(b),
            heading_rad=math.radians(rng.uniform(-5.0, 5.0)),
            vertical_m=float(rng.uniform(-0.1, 0.1)),
            label=f"{d:.2f} m, bearing {b:+.1f} deg",
        )
        if visible_fraction(v, cfg) == 1.0:
            out.append(v)
    return out


def negative_views(scene: Scene, cfg) -> list[View]:
    """54 frames: tank walls/floor and structure without the target (42), partial views (12)."""
    rng = np.random.default_rng(21)
    n, e, dn = cfg.tank.size_m
    out: list[View] = []
    from iauv_toolbox.types import NedPose

    while len(out) < 24:  # anywhere in the tank, looking anywhere but at the target
        pose = NedPose(
            float(rng.uniform(1.5, n - 1.5)),
            float(rng.uniform(1.5, e - 1.5)),
            float(rng.uniform(1.0, dn - 1.0)),
            0.0,
            0.0,
            float(rng.uniform(-math.pi, math.pi)),
        )
        v = scene.at(pose, "tank")
        if visible_fraction(v, cfg) == 0.0:
            out.append(v)
    while len(out) < 32:  # nose down at the floor
        pose = NedPose(
            float(rng.uniform(1.5, n - 1.5)),
            float(rng.uniform(1.5, e - 1.5)),
            float(rng.uniform(2.5, dn - 0.8)),
            0.0,
            -0.7,
            float(rng.uniform(-math.pi, math.pi)),
        )
        v = scene.at(pose, "floor")
        if visible_fraction(v, cfg) == 0.0:
            out.append(v)
    while len(out) < 42:  # the structure (funnels, mock-up panels, legs) but not the target
        v = scene.view(
            float(rng.uniform(1.3, 2.2)),
            math.radians(rng.uniform(-20, 20)),
            vertical_m=float(rng.uniform(0.6, 1.1)),
            lateral_m=float(rng.uniform(-0.3, 0.3)),
            label="structure",
        )
        if visible_fraction(v, cfg) == 0.0:
            out.append(v)
    while len(out) < 54:  # the target partly out of the image
        d = float(rng.uniform(0.6, 1.5))
        v = scene.view(
            d,
            math.radians(rng.uniform(-15, 15)),
            lateral_m=float(rng.choice([-1, 1]) * rng.uniform(0.2, 0.45) * d),
            vertical_m=float(rng.uniform(-0.3, 0.3) * d),
            label="partial",
        )
        if 0.05 <= visible_fraction(v, cfg) <= 0.6:
            out.append(v)
    return out


def make_unseen_template(width_px: int = 600, height_px: int = 600, seed: int = 123) -> np.ndarray:
    """A target the detector has never seen: ``tools/make_target.py`` with another seed and
    shape (RGB uint8)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "tools" / "make_target.py"
    spec = importlib.util.spec_from_file_location("make_target_tool", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return np.asarray(mod.make_target(width_px, height_px, seed)[:, :, ::-1], dtype=np.uint8)


def photo_like(
    template_rgb: np.ndarray,
    width_m: float,
    K: np.ndarray,
    R_cam_panel: np.ndarray,
    t_cam_panel_m: np.ndarray,
    size: tuple[int, int],
    seed: int = 0,
) -> np.ndarray:
    """A photo-like view: cluttered background, blur, noise, reduced contrast, a brightness
    gradient and JPEG compression (RGB uint8)."""
    import cv2

    from iauv_toolbox.perception.synthetic import warp_template

    rng = np.random.default_rng(seed)
    w, h = size
    bg = rng.integers(60, 200, (h // 8, w // 8, 3)).astype(np.uint8)
    bg = cv2.resize(bg, (w, h), interpolation=cv2.INTER_CUBIC)
    for _ in range(40):  # clutter with corners of its own
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.rectangle(
            bg, (x, y), (x + int(rng.integers(5, 60)), y + int(rng.integers(5, 60))), c, -1
        )
    height_m = width_m * template_rgb.shape[0] / template_rgb.shape[1]
    img = warp_template(
        template_rgb,
        width_m,
        height_m,
        K,
        R_cam_panel,
        t_cam_panel_m,
        size,
        bg,
        rng,
        blur_sigma_px=0.8,
        noise_sigma=4.0,
        contrast=0.8,
    ).astype(np.float64)
    img *= np.linspace(0.8, 1.15, w)[None, :, None]  # uneven lighting
    img = np.clip(img, 0, 255).astype(np.uint8)
    ok, jpg = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    return np.asarray(cv2.imdecode(jpg, cv2.IMREAD_COLOR)[:, :, ::-1], dtype=np.uint8)


def png_header_only(path: Path, width: int, height: int) -> None:
    """A PNG whose header claims ``width`` x ``height`` but carries no pixel data."""

    import struct
    import zlib

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))
