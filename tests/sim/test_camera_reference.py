"""Camera frames are byte-identical to reference frames recorded before render-speed work.

Render-time optimisations that must not change the image (draw order, skipped redundant work,
buffer handling) are held to the frames recorded before them: far, mid and near the panel,
with the default water model and pixel noise (fixed seed) and with a plant camera whose
intrinsics differ from the calibration (the ``cv2.remap`` path). Frames are compared by their
SHA-256; the range image (depth buffer) of the default camera too.

Software OpenGL output depends on the Mesa / LLVM build and the MuJoCo version: the file holds
one set of references per renderer (its description, MuJoCo version included, is the key), and
the test is skipped, saying so, on a renderer without one. The first set (MuJoCo 4.0.1) was
recorded before the render-speed work; MuJoCo 4.1.0's, which a fresh install now gets, was
added after it and came out identical, frame for frame. Record the
current renderer's with ``python tests/sim/test_camera_reference.py`` (the other renderers'
sets are kept) only when an image change is intended or for a new renderer.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from iauv_toolbox.config import Config  # noqa: E402
from iauv_toolbox.geometry.layout import panel_frame  # noqa: E402
from iauv_toolbox.types import NedPose  # noqa: E402
from sim.simulator import Simulator  # noqa: E402

REFERENCE = Path(__file__).parent / "data" / "render_reference.json"

#: Vehicle poses in the panel frame: (distance in front [m], to the right [m], down [m],
#: yaw off the panel normal [deg]); far sees tank walls and structure, near the target on its pedestal, docked only
#: the target.
POSES: dict[str, tuple[float, float, float, float]] = {
    "far": (4.5, 0.6, -0.2, 12.0),
    "mid": (1.6, -0.15, 0.05, -6.0),
    "near": (0.70, 0.02, 0.0, 1.5),
    "docked": (0.57, 0.0, 0.0, 0.0),
}

#: A camera whose intrinsics and mount differ from the calibration (remap path).
PLANT_CAMERA: dict[str, Any] = {
    "focal_length_frac": -0.02,
    "principal_point_offset_px": (3.0, -2.0),
    "radial_distortion": (-0.05, 0.01),
    "rotation_offset_deg": (0.5, 0.0, 0.3),
}

CASES = ("default", "plant_camera")


def _config(case: str) -> Config:
    if case == "default":
        return Config()
    return Config.model_validate({"sim": {"plant": {"camera": PLANT_CAMERA}}})


def _pose(cfg: Config, name: str) -> NedPose:
    ahead, right, down, yaw_deg = POSES[name]
    p0, R = panel_frame(cfg.panel)
    pos = p0 + R @ np.array([-ahead, right, down])
    return NedPose.from_arrays(pos, (0.0, 0.0, math.radians(cfg.panel.pose.yaw_deg + yaw_deg)))


def _sha(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def render_frames(case: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], str]:
    """Images and range images per pose of ``case``, and the OpenGL renderer's name."""
    cfg = _config(case)
    images, ranges = {}, {}
    with Simulator(cfg, seed=7, camera=True) as sim:
        for name in POSES:
            sim.reset(_pose(cfg, name))
            images[name] = sim.render_camera().image
            ranges[name] = sim._camera.make_renderer().render_range(sim.data)
        renderer = _gl_renderer(sim)
    return images, ranges, renderer


def _gl_renderer(sim: Simulator) -> str:
    from OpenGL import GL

    r = sim._camera.make_renderer()
    r._gl.make_current()
    name = GL.glGetString(GL.GL_RENDERER) + b" / " + GL.glGetString(GL.GL_VERSION)
    return f"{name.decode()} / mujoco {mujoco.__version__}"


def _references() -> dict[str, dict[str, Any]]:
    """Renderer description -> its references (``{case: {"image": ..., "range": ...}}``)."""
    data: dict[str, Any] = json.loads(REFERENCE.read_text())
    if "renderer" in data:  # the single-renderer layout of the first recording
        return {data["renderer"]: {k: v for k, v in data.items() if k != "renderer"}}
    refs: dict[str, dict[str, Any]] = data["by_renderer"]
    return refs


@pytest.mark.parametrize("case", CASES)
def test_frames_are_byte_identical_to_the_recorded_references(case: str) -> None:
    refs = _references()
    images, ranges, renderer = render_frames(case)
    if renderer not in refs:
        pytest.skip(f"references recorded with {sorted(refs)!r}, this is {renderer!r}")
    ref = refs[renderer]
    for name in POSES:
        assert _sha(images[name]) == ref[case]["image"][name], f"{case} {name}: image changed"
        if case == "default":
            assert _sha(ranges[name]) == ref[case]["range"][name], f"{name}: range changed"


def _write_reference() -> None:
    refs = _references() if REFERENCE.exists() else {}
    out: dict[str, Any] = {}
    renderer = ""
    for case in CASES:
        images, ranges, renderer = render_frames(case)
        out[case] = {
            "image": {k: _sha(v) for k, v in images.items()},
            "range": {k: _sha(v) for k, v in ranges.items()},
        }
        dump = os.environ.get("IAUV_RENDER_REFERENCE_DUMP")
        if dump:  # the frames themselves, to compare changed images against
            Path(dump).mkdir(parents=True, exist_ok=True)
            for k, v in images.items():
                np.save(Path(dump) / f"{case}_{k}.npy", v)
    refs[renderer] = out
    REFERENCE.write_text(json.dumps({"by_renderer": refs}, indent=1) + "\n")


if __name__ == "__main__":
    _write_reference()
