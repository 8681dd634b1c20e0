"""Helpers of the command-line tests: run ``iauv`` in-process and read what a person sees."""

from __future__ import annotations

import contextlib
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from iauv_toolbox.cli import main
from iauv_toolbox.config import Config
from iauv_toolbox.geometry.camera import camera_matrix
from iauv_toolbox.perception.synthetic import panel_pose_in_camera, warp_template
from iauv_toolbox.perception.template import read_image, resolve_template_path


@dataclass
class Ran:
    code: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        return [x for x in self.err.splitlines() if x.strip()]


def run_cli(*args: str | Path) -> Ran:
    """``iauv ARGS`` in this process; stdout and stderr captured, SystemExit turned into its code."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse errors
            code = int(exc.code) if isinstance(exc.code, int) else 2
    return Ran(code, out.getvalue(), err.getvalue())


def assert_one_line_error(r: Ran, *must_contain: str) -> None:
    """Exit 2, exactly one line on stderr (containing every ``must_contain``), no traceback."""
    assert r.code == 2, (r.code, r.err)
    assert len(r.err_lines) == 1, r.err
    assert "Traceback" not in r.err + r.out
    for text in must_contain:
        assert text in r.err, (text, r.err)


def assert_clean(r: Ran) -> None:
    """Either an orderly result (exit 0 or 1) or a one-line error with exit 2."""
    assert "Traceback" not in r.err + r.out, r.err
    if r.code == 2:
        assert len(r.err_lines) == 1, r.err
    else:
        assert r.code in (0, 1), (r.code, r.err)


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` with its content."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


HFOV_DEG = 45.0
SIZE = (640, 480)


def panel_photo(cfg: Config | None = None, range_m: float = 1.5) -> np.ndarray:
    """An RGB image of the shipped target seen from ``range_m`` (the defaults' camera)."""
    cfg = cfg if cfg is not None else Config()
    t = cfg.panel.target
    tpl = read_image(resolve_template_path(t.template_file), cfg.perception.max_image_pixels)
    K = camera_matrix(HFOV_DEG, *SIZE)
    R, tvec = panel_pose_in_camera(range_m, math.radians(10), 0.05, -0.03)
    return warp_template(tpl, t.width_m, t.height_m, K, R, tvec, SIZE, noise_sigma=2.0)


@pytest.fixture(scope="session")
def photo_rgb() -> np.ndarray:
    return panel_photo()


@pytest.fixture()
def in_tmp(tmp_path: Path) -> Path:
    """Run in ``tmp_path`` so a relative default output folder lands there."""
    old = os.getcwd()
    os.chdir(tmp_path)
    yield tmp_path  # type: ignore[misc]
    os.chdir(old)


def write_rgb(path: Path, img: np.ndarray) -> Path:
    assert cv2.imwrite(str(path), np.ascontiguousarray(img[:, :, ::-1]))
    return path
