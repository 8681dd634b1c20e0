"""Property-based: whatever configuration file, image file or campaign folder a person gives
``iauv``, it either works or says what is wrong in one line on stderr with exit 2; never a
traceback, and no file that was there before changes (issue 13, item 4)."""

from __future__ import annotations

import hashlib
import json
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from cli_helpers import assert_clean, run_cli, snapshot
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from iauv_toolbox.config import Config, dump_config_yaml

FEW = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)

# --- configuration files -------------------------------------------------------------------

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
yaml_values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=10), inner, max_size=4)
    ),
    max_leaves=12,
)


def _check_config_file(content: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cfg.yaml"
        p.write_bytes(content)
        before = snapshot(Path(d))
        r = run_cli("config", "--check", p)
        assert_clean(r)
        assert r.code in (0, 2)
        if r.code == 2:
            assert "cfg.yaml" in r.err
        assert snapshot(Path(d)) == before


@FEW
@given(st.binary(max_size=300))
def test_random_bytes_as_configuration(content: bytes) -> None:
    _check_config_file(content)


@FEW
@given(yaml_values)
def test_random_yaml_as_configuration(value: Any) -> None:
    _check_config_file(yaml.safe_dump(value).encode())


DEFAULT = yaml.safe_load(dump_config_yaml())


def _leaf_paths(data: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _leaf_paths(v, (*prefix, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in _leaf_paths(v, (*prefix, i))] + [prefix]
    return [prefix]


LEAVES = _leaf_paths(DEFAULT)


@FEW
@given(st.lists(st.tuples(st.sampled_from(LEAVES), yaml_values), min_size=1, max_size=3))
def test_mutated_default_configuration(mutations: list[tuple[tuple[Any, ...], Any]]) -> None:
    """Random values put at random keys of the full default file (or a key renamed)."""
    data = json.loads(json.dumps(DEFAULT))
    for path, value in mutations:
        node = data
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    _check_config_file(yaml.safe_dump(data).encode())


def test_every_flipped_type_names_its_key(tmp_path: Path) -> None:
    """Each float key given `true`, each int key `2.5`, each bool key `1`: exit 2 naming it."""
    cfg = Config()
    checked = 0
    for section, sub in DEFAULT.items():
        if not isinstance(sub, dict):
            continue
        for key, value in sub.items():
            bad = {bool: 1, int: 2.5, float: True}.get(type(value))
            if bad is None:
                continue
            p = tmp_path / "cfg.yaml"
            p.write_text(yaml.safe_dump({section: {key: bad}}))
            r = run_cli("config", "--check", p)
            assert r.code == 2 and f"{section}.{key}" in r.err and len(r.err_lines) == 1, r.err
            checked += 1
    assert checked >= 20 and cfg == Config()


# --- image files ---------------------------------------------------------------------------


def _check_image_file(content: bytes, suffix: str = ".png") -> None:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"img{suffix}"
        p.write_bytes(content)
        before = snapshot(Path(d))
        assert_clean(run_cli("detect", p))
        assert snapshot(Path(d)) == before


@FEW
@given(st.binary(max_size=2000), st.sampled_from([".png", ".jpg", ".bin"]))
def test_random_bytes_as_image(content: bytes, suffix: str) -> None:
    _check_image_file(content, suffix)


@settings(max_examples=15, deadline=None, database=None)
@given(st.sampled_from([".png", ".jpg"]), st.floats(0.0, 1.0))
def test_truncated_image_files(photo_rgb: np.ndarray, ext: str, keep: float) -> None:
    ok, buf = cv2.imencode(ext, photo_rgb[:, :, ::-1])
    assert ok
    data = buf.tobytes()
    _check_image_file(data[: int(keep * len(data))], ext)


@settings(max_examples=20, deadline=None, database=None)
@given(
    st.sampled_from([np.uint8, np.uint16]),
    st.sampled_from([1, 3, 4]),
    st.integers(1, 64),
    st.integers(1, 64),
    st.integers(1, 16),
    st.sampled_from([".png", ".tiff"]),
    st.integers(0, 2**32 - 1),
)
def test_odd_images_depths_and_sizes(
    dtype: type, channels: int, w: int, h: int, bits: int, ext: str, seed: int
) -> None:
    """Grey, colour and alpha images of 1..64 px at 8 and 16 bits holding 1..16-bit values."""
    top = min((1 << bits) - 1, np.iinfo(dtype).max)
    img = np.random.default_rng(seed).integers(0, top + 1, (h, w, channels)).astype(dtype)
    ok, buf = cv2.imencode(ext, img if channels > 1 else img[:, :, 0])
    assert ok
    _check_image_file(buf.tobytes(), ext)


def test_deep_images_are_scaled_by_the_bits_they_use() -> None:
    """uint16 holding 10/12/16-bit values and float images map their full range to 0..255."""
    from iauv_toolbox.perception.template import to_uint8

    for bits in (10, 12, 16):
        top = (1 << bits) - 1
        img = np.array([[0, top // 2, top]], dtype=np.uint16)
        np.testing.assert_array_equal(to_uint8(img), [[0, 127, 255]])
    f = np.array([[0.0, 0.5, 1.0, np.nan, -1.0]], dtype=np.float32)
    np.testing.assert_array_equal(to_uint8(f), [[0, 128, 255, 0, 0]])
    np.testing.assert_array_equal(to_uint8(np.array([[0.0, 500.0, 1000.0]])), [[0, 128, 255]])


# --- campaign folders ----------------------------------------------------------------------

TRIALS, SEED, FRACTION = 2, 7, 0.5


def _ident() -> dict[str, Any]:
    cfg = Config().model_dump(mode="json")
    sha = hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()
    return {
        "config_sha256": sha,
        "backend": "sim",
        "seed": SEED,
        "perturbed_fraction": FRACTION,
        "trials": TRIALS,
    }


def _complete_rows() -> list[str]:
    from iauv_toolbox.runtime.campaign import trial_plan

    return [
        json.dumps(
            {
                "seed": s,
                "perturbation": p,
                "outcome": "DOCKED",
                "docked": True,
                "false_docked": False,
                "collisions": 0,
                "time_to_dock_s": 100.0 + s,
                "phase2_time_s": 50.0,
                "prewaypoint_error": {
                    "north_m": 0.01 * s,
                    "east_m": -0.01,
                    "down_m": 0.0,
                    "yaw_rad": 0.001 * s,
                },
            }
        )
        for s, p in trial_plan(TRIALS, SEED, FRACTION)
    ]


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-5, 20), st.floats(), st.text(max_size=6)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.dictionaries(
            st.sampled_from(["seed", "perturbation", "outcome", "prewaypoint_error", "x"]),
            inner,
            max_size=4,
        ),
    ),
    max_leaves=8,
)
junk_line = st.one_of(
    st.binary(max_size=40).map(lambda b: b.decode("latin-1").replace("\n", " ")),
    json_values.map(json.dumps),
)
plan_text = st.one_of(
    st.binary(max_size=80).map(lambda b: b.decode("latin-1")),
    json_values.map(json.dumps),
    st.dictionaries(st.sampled_from(list(_ident())), json_values, max_size=5).map(
        lambda d: json.dumps({**_ident(), **d})
    ),
)


@settings(max_examples=25, deadline=None, database=None)
@given(
    st.one_of(st.none(), plan_text, st.just("VALID")),
    st.lists(junk_line, max_size=6),
    st.booleans(),
)
def test_random_campaign_folders_on_resume(
    plan: str | None, junk: list[str], with_jsonl: bool
) -> None:
    """Random campaign_plan.json (missing, bytes, JSON, a plan with random fields) and random
    trials.jsonl lines. When the plan is this campaign's, the rows of every trial follow the
    junk, so the resumed campaign has nothing left to run and only writes its summary."""
    valid = plan == "VALID" or (plan is not None and _is_ident(plan))
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "camp"
        out.mkdir()
        if plan is not None:
            (out / "campaign_plan.json").write_text(
                json.dumps(_ident()) if plan == "VALID" else plan, encoding="latin-1"
            )
        lines = list(junk) + (_complete_rows() if valid else [])
        if with_jsonl or valid:
            (out / "trials.jsonl").write_text("\n".join(lines) + "\n", encoding="latin-1")
        before = snapshot(out)
        r = run_cli(
            "campaign",
            "--trials",
            str(TRIALS),
            "--seed",
            str(SEED),
            "--perturbed-fraction",
            str(FRACTION),
            "--out",
            out,
            "--resume",
            "--workers",
            "1",
        )
        assert_clean(r)
        assert r.code == (0 if valid else 2), r.err
        after = snapshot(out)
        assert {k: after[k] for k in before} == before
        if valid:
            data = json.loads((out / "campaign.json").read_text())
            assert data["trials"] == TRIALS and data["docked"] == TRIALS


def _is_ident(text: str) -> bool:
    try:
        return bool(json.loads(text) == _ident())
    except ValueError:
        return False
