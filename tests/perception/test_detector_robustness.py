"""The detector under field conditions, on synthetic scenes with a known truth (issue item 5).

Scenes from :mod:`iauv_toolbox.perception.scenes`: the target over a textured seabed at
1-3 m (camera to target centre) with a quarter of it hidden by a manipulator-like arm,
motion blur of 5-9 px in any direction, turbid water (c = 0.15-0.35 /m), 25-40 deg oblique
views or uneven lighting, alone and in the combinations asserted below; and seabed scenes
holding other printed pictures but not the target. Each scene is searched in full (no
tracking prior). Seeds are ``range(N)`` from a base seed (``IAUV_ROBUSTNESS_SEED``, default 1;
the scenes the detector was developed on used base seed 0), so the test can be run on scenes
nobody has looked at. Rates beyond 3 m (to 5 m) and the combinations not asserted here are
reported by ``benchmarks/detector_robustness.py``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from iauv_toolbox.config import Config, load_config
from iauv_toolbox.geometry.camera import camera_matrix
from iauv_toolbox.perception import PanelDetector
from iauv_toolbox.perception.scenes import (
    CONDITION_NAMES,
    draw_conditions,
    negative_scene,
    pose_errors,
    target_scene,
)
from iauv_toolbox.perception.template import read_image, resolve_template_path

SEED = int(os.environ.get("IAUV_ROBUSTNESS_SEED", "1"))
#: scenes per condition (1-3 m)
N_SCENES = 8
#: negative scenes
N_NEGATIVE = 24
#: the issue's bound on the position error, as a fraction of the range
MAX_REL_ERROR = 0.02

#: conditions where every frame within 3 m must be found within 2 % of the range (the issue's
#: requirement, met): clear, turbid, oblique and unevenly lit views, oblique in turbid water,
#: and motion blur alone or in turbid water (the blurred template views and guided matching
#: find the blurred frames the sharp template's ratio-tested matches missed)
MET = ("clean", "turbid", "oblique", "lighting", "oblique+turbid", "blur", "blur+turbid")
#: conditions where the requirement is not met in every frame yet (a quarter occluded, motion
#: blur with another degradation; misses at 2.4-3 m, where the target is 80-100 px wide):
#: at least MIN_HARD_RATE of these frames are found, and every detection is within 2 %.
#: Known to fail on base seed 5: one oblique, unevenly lit view 8.6 px blurred at 2.95 m is
#: found (by the blurred template views) 2.66 % off (with refinement.gain_normalisation_px
#: = 20 it is 0.89 %); over base seeds 1-3, 5, 6 and 8 it is the one wrong pose in 240 frames
HARD = ("occlusion", "blur", "occlusion+lighting", "blur+turbid", "oblique+blur+lighting")
MIN_HARD_RATE = 0.8
#: a quarter occluded *and* blurred 5-9 px, and every degradation at once: the requirement is
#: far from met (over base seeds 1-3, 5, 6 and 8: 40/48 and 23/48 frames found within 2 %,
#: 24/48 and 11/48 without the blurred views and guided matching); at least MIN_WORST_RATE
#: of these frames are found, and every detection is within 2 %
WORST = ("occlusion+blur", "all")
MIN_WORST_RATE = 0.5


def _run(setup, name: str) -> tuple[int, list[str], list[str]]:
    """(frames found, misses, wrong poses) over N_SCENES scenes of a condition at 1-3 m."""
    det, K, tpl, size, cfg = setup
    t = cfg.panel.target
    ci = CONDITION_NAMES.index(name)
    found, misses, wrong = 0, [], []
    for i in range(N_SCENES):
        rng = np.random.default_rng([SEED, ci, i])
        cond = draw_conditions(name, float(rng.uniform(1.0, 3.0)), rng)
        sc = target_scene(tpl, t.width_m, t.height_m, K, size, cond, rng)
        res = det.detect_in_camera(sc.image, K)
        label = f"{name} #{i} at {cond.range_m:.2f} m"
        if res is None:
            misses.append(f"{label}: not found ({det.last_debug.reason})")
            continue
        found += 1
        rel, _ = pose_errors(res.rvec, res.tvec, sc)
        if rel > MAX_REL_ERROR:
            wrong.append(f"{label}: position error {100 * rel:.2f} % of the range")
    return found, misses, wrong


@pytest.fixture(scope="module")
def cfg() -> Config:
    """The detector with its recovery stages for hard scenes on (``perception.blur_views`` and
    ``perception.guided``, off by default)."""
    return load_config(
        overrides={"perception": {"blur_views": {"enabled": True}, "guided": {"enabled": True}}}
    )


@pytest.fixture(scope="module")
def setup(cfg: Config) -> tuple[PanelDetector, np.ndarray, np.ndarray, tuple[int, int], Config]:
    cam = cfg.vehicle.camera
    size = (cam.width_px, cam.height_px)
    K = camera_matrix(cam.hfov_deg, *size)
    tpl = read_image(
        resolve_template_path(cfg.panel.target.template_file), cfg.perception.max_image_pixels
    )
    return PanelDetector.from_config(cfg), K, tpl, size, cfg


@pytest.mark.parametrize("name", MET)
def test_every_frame_within_3m_found_within_2_percent_of_range(setup, name: str) -> None:
    """Under each condition of MET, 8 scenes at 1-3 m: every one is detected and its
    position error is at most 2 % of the range (2 cm at 1 m, 6 cm at 3 m)."""
    _, misses, wrong = _run(setup, name)
    assert not misses and not wrong, misses + wrong


def test_occluded_and_blurred_frames_mostly_found_and_never_wrong(setup) -> None:
    """Over the HARD conditions (8 scenes each at 1-3 m): at least 80 % of the frames are
    detected, and every detection is within 2 % of the range (a miss, never a wrong pose)."""
    found, misses, wrong = 0, [], []
    for name in HARD:
        f, m, w = _run(setup, name)
        found, misses, wrong = found + f, misses + m, wrong + w
    n = N_SCENES * len(HARD)
    assert not wrong, wrong
    assert found >= MIN_HARD_RATE * n, f"{found}/{n} found; misses: {misses}"


def test_occluded_and_blurred_frames_half_found_and_never_wrong(setup) -> None:
    """Occluded and blurred, and all degradations at once (8 scenes each at 1-3 m): at least
    half of the frames are detected, and every detection is within 2 % of the range."""
    found, misses, wrong = 0, [], []
    for name in WORST:
        f, m, w = _run(setup, name)
        found, misses, wrong = found + f, misses + m, wrong + w
    n = N_SCENES * len(WORST)
    assert not wrong, wrong
    assert found >= MIN_WORST_RATE * n, f"{found}/{n} found; misses: {misses}"


def test_no_panel_reported_on_seabed_scenes_with_other_pictures(setup) -> None:
    """24 seabed scenes, each with one to three other printed pictures (collages with words,
    landscapes, stripes, a photograph) at 1-4 m, under the same degradations: no detection."""
    det, K, _, size, _ = setup
    found = []
    for i in range(N_NEGATIVE):
        rng = np.random.default_rng([SEED, 1000, i])
        name = CONDITION_NAMES[i % len(CONDITION_NAMES)].replace("occlusion", "clean")
        sc = negative_scene(K, size, rng, draw_conditions(name, 2.0, rng))
        if det.detect_in_camera(sc.image, K) is not None:
            found.append(f"negative #{i} ({name})")
    assert not found, found
