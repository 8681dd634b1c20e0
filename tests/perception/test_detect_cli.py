"""``iauv detect`` run as a real console script (subprocess), on files a user would give it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from perception_scenes import make_unseen_template, photo_like, png_header_only

from iauv_toolbox.geometry.camera import camera_matrix
from iauv_toolbox.geometry.rotations import matrix_to_rpy
from iauv_toolbox.perception.pose import R_PANEL_TARGET
from iauv_toolbox.perception.synthetic import panel_pose_in_camera, water_background

HFOV_DEG = 62.0
SIZE = (1024, 768)


def iauv(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "iauv_toolbox.cli", "detect", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _write_rgb(path: Path, img: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), np.ascontiguousarray(img[:, :, ::-1]))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("detect")
    tpl = make_unseen_template(500, 350, seed=77)  # a target the detector has never seen
    R, t = panel_pose_in_camera(1.6, math.radians(-20), -0.12, 0.06, math.radians(6))
    K = camera_matrix(HFOV_DEG, *SIZE)
    photo = photo_like(tpl, 0.50, K, R, t, SIZE, seed=5)
    empty_scene = water_background(*SIZE, np.random.default_rng(1), clutter=40)
    flat = np.full((200, 300, 3), 90, np.uint8)
    return {
        "template": _write_rgb(d / "my_target.png", tpl),
        "photo": _write_rgb(d / "photo.jpg", photo),
        "no_panel": _write_rgb(d / "no_panel.png", empty_scene),
        "flat": _write_rgb(d / "flat.png", flat),
        "R": R,
        "t": t,
        "dir": d,
    }


def test_json_pose_of_unseen_template_in_photo_within_1cm_and_1deg(files) -> None:
    """--json on a photo-like JPEG of a never-seen 0.50 m target: exit 0, detected true, the
    camera-frame position within 1 cm and roll/pitch/yaw within 1 deg of the truth."""
    r = iauv(
        files["photo"],
        "--template",
        files["template"],
        "--template-width-m",
        "0.5",
        "--hfov-deg",
        str(HFOV_DEG),
        "--json",
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["detected"] is True
    p = out["pose"]
    assert np.linalg.norm(np.array([p["x_m"], p["y_m"], p["z_m"]]) - files["t"]) <= 0.01
    rpy_true = np.degrees(matrix_to_rpy(files["R"] @ R_PANEL_TARGET))
    rpy = np.array([p["roll_deg"], p["pitch_deg"], p["yaw_deg"]])
    assert np.all(np.abs(rpy - rpy_true) <= 1.0), (rpy, rpy_true)
    assert out["inliers"] >= 12


def test_text_output_names_the_pose_and_inliers(files) -> None:
    """Without --json the same call prints one line with x/y/z, roll/pitch/yaw and inliers."""
    r = iauv(
        files["photo"],
        "--template",
        files["template"],
        "--template-width-m",
        "0.5",
        "--hfov-deg",
        str(HFOV_DEG),
    )
    assert r.returncode == 0, r.stderr
    assert "panel found" in r.stdout and "inliers" in r.stdout and "yaw" in r.stdout


def test_no_panel_reports_not_found_with_exit_1(files) -> None:
    """An image without the target: exit 1, JSON detected false with a reason."""
    r = iauv(
        files["no_panel"], "--template", files["template"], "--template-width-m", "0.5", "--json"
    )
    assert r.returncode == 1, r.stderr
    out = json.loads(r.stdout)
    assert out["detected"] is False and out["reason"]


@pytest.mark.parametrize(
    ("kind", "message"),
    [("empty", "empty"), ("corrupt", "corrupt"), ("huge", "limit"), ("missing", "no such file")],
)
def test_bad_image_file_gives_clear_error_and_exit_2(files, kind: str, message: str) -> None:
    """Empty, corrupt, huge (60000 x 60000 px header) and missing images: exit 2 and a message
    on stderr naming the problem."""
    d: Path = files["dir"]  # type: ignore[assignment]
    path = d / f"{kind}.png"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "corrupt":
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    elif kind == "huge":
        png_header_only(path, 60_000, 60_000)
    r = iauv(path, "--template", files["template"], "--template-width-m", "0.5")
    assert r.returncode == 2
    assert message in r.stderr.lower(), r.stderr


def test_featureless_template_gives_clear_error_and_exit_2(files) -> None:
    """A flat grey template: exit 2, stderr says it is featureless/uniform."""
    r = iauv(files["photo"], "--template", files["flat"], "--template-width-m", "0.3")
    assert r.returncode == 2
    assert "uniform" in r.stderr or "featureless" in r.stderr, r.stderr


def test_template_without_width_is_an_error(files) -> None:
    """--template without --template-width-m: exit 2 (the metric size cannot be guessed)."""
    r = iauv(files["photo"], "--template", files["template"])
    assert r.returncode == 2 and "--template-width-m" in r.stderr


def test_defaults_come_from_the_configuration_file(files, tmp_path: Path) -> None:
    """With --config naming the unseen template, a width and the camera hfov, the photo is
    found without --template/--hfov-deg (exit 0) and the pose uses the configured width.
    (The width is 0.30 m, not the photo's 0.50 m: the load-time layout check rejects a
    target too wide for the hulls to clear its pedestal.)"""
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        "panel:\n  target:\n"
        f"    template_file: {files['template']}\n    width_m: 0.3\n    height_m: 0.21\n"
        f"vehicle:\n  camera:\n    hfov_deg: {HFOV_DEG}\n"
    )
    r = iauv(files["photo"], "--config", cfg, "--json")
    assert r.returncode == 0, r.stderr + r.stdout
    out = json.loads(r.stdout)
    assert out["detected"] is True
    # the configured 0.30 m width (the photo shows a 0.50 m target) scales the pose by 0.6
    p = out["pose"]
    pos = np.array([p["x_m"], p["y_m"], p["z_m"]])
    assert np.linalg.norm(pos - 0.6 * files["t"]) <= 0.01, (pos, files["t"])
