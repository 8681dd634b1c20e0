"""Configuration: safe YAML, strict keys, range checks, frozen objects, shipped defaults."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from pydantic import ValidationError

from iauv_toolbox.config import (
    DEFAULT_CONFIG_PATH,
    Config,
    ConfigError,
    dump_config_yaml,
    load_config,
    read_yaml,
)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text(text)
    return p


def test_shipped_default_file_equals_the_schema_defaults() -> None:
    """default.yaml is the generated dump of the schema (regenerate with `iauv config --dump`)."""
    assert DEFAULT_CONFIG_PATH.read_text() == dump_config_yaml(), (
        "iauv_toolbox/config/default.yaml is stale: run `iauv config --dump > "
        "iauv_toolbox/config/default.yaml`"
    )


def test_default_file_loads_to_the_defaults() -> None:
    assert load_config(DEFAULT_CONFIG_PATH) == Config()


def test_dump_round_trips_a_modified_config() -> None:
    cfg = load_config(overrides={"vehicle": {"mass_kg": 120.0}, "mission": {"push_force_n": 35.0}})
    again = Config.model_validate(yaml.safe_load(dump_config_yaml(cfg)))
    assert again == cfg


def test_unknown_key_is_an_error_naming_the_key(tmp_path: Path) -> None:
    p = write(tmp_path, "vehicle:\n  mass_kgg: 3\n")
    with pytest.raises(ConfigError, match=r"vehicle\.mass_kgg: unknown key"):
        load_config(p)


def test_unknown_top_level_section_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"vehikle: unknown key"):
        load_config(write(tmp_path, "vehikle: {}\n"))


def test_out_of_range_value_names_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"vehicle\.mass_kg: Input should be greater than 0"):
        load_config(write(tmp_path, "vehicle:\n  mass_kg: -3\n"))


def test_wrong_type_names_the_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"panel\.pose\.north_m"):
        load_config(write(tmp_path, "panel:\n  pose:\n    north_m: far\n"))


def test_nan_is_rejected(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"vehicle\.mass_kg"):
        load_config(write(tmp_path, "vehicle:\n  mass_kg: .nan\n"))


def test_python_tag_is_rejected_by_the_safe_loader(tmp_path: Path) -> None:
    p = write(tmp_path, 'a: !!python/object/apply:os.system ["echo pwned"]\n')
    with pytest.raises(ConfigError, match="not valid \\(safe\\) YAML"):
        read_yaml(p)


def test_top_level_must_be_a_mapping(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_config(write(tmp_path, "- 1\n- 2\n"))


def test_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read configuration"):
        load_config(tmp_path / "nope.yaml")


def test_partial_file_keeps_other_defaults(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "vehicle:\n  mass_kg: 140\n"))
    assert cfg.vehicle.mass_kg == 140.0
    assert cfg.vehicle.inertia_kg_m2 == Config().vehicle.inertia_kg_m2


def test_config_objects_are_frozen() -> None:
    cfg = load_config()
    with pytest.raises(ValidationError):
        cfg.vehicle.mass_kg = 3.0  # type: ignore[misc]


def test_non_unit_thruster_direction_is_rejected() -> None:
    thr = [t.model_dump() for t in Config().vehicle.thrusters]
    thr[0]["direction"] = [1.0, 1.0, 0.0]
    with pytest.raises(ConfigError, match=r"vehicle\.thrusters\.0\.direction.*unit vector"):
        load_config(overrides={"vehicle": {"thrusters": thr}})


def test_buoyancy_below_gravity_centre_is_rejected() -> None:
    with pytest.raises(ConfigError, match="passively stable"):
        load_config(overrides={"vehicle": {"center_of_buoyancy_m": [0.0, 0.0, 0.05]}})


def test_cli_check_reports_bad_file(tmp_path: Path) -> None:
    from iauv_toolbox.cli import main

    assert main(["config", "--check", str(write(tmp_path, "tank:\n  size_m: [1, 2]\n"))]) == 2
    assert main(["config", "--check", str(DEFAULT_CONFIG_PATH)]) == 0


REFERENCE_PATH = Path(__file__).resolve().parents[2] / "docs" / "configuration.md"


def test_configuration_reference_is_in_step_with_the_schema() -> None:
    """docs/configuration.md is the generated reference (regenerate with `iauv config --reference`)."""
    from iauv_toolbox.config.root import config_reference_markdown

    assert REFERENCE_PATH.read_text() == config_reference_markdown(), (
        "docs/configuration.md is stale: run `iauv config --reference > docs/configuration.md`"
    )


def _leaf_keys(data: object, prefix: str = "") -> list[str]:
    if isinstance(data, dict):
        return [k for name, v in data.items() for k in _leaf_keys(v, f"{prefix}{name}.")]
    if isinstance(data, list) and data and isinstance(data[0], dict):
        return [k for name, v in data[0].items() for k in _leaf_keys(v, f"{prefix}[].{name}.")]
    return [prefix.rstrip(".").replace(".[]", "[]")]


def test_reference_has_a_row_with_type_and_default_for_every_key() -> None:
    from iauv_toolbox.config.root import config_reference_markdown

    rows = {
        line.split("|")[1].strip().strip("`"): line
        for line in config_reference_markdown().splitlines()
        if line.startswith("| `")
    }
    keys = _leaf_keys(Config().model_dump(mode="json"))
    assert len(keys) > 300
    missing = [k for k in keys if k not in rows]
    assert not missing, f"keys without a row: {missing[:5]}"
    # type and default columns are filled for every leaf (list entries: 'required' or a value)
    cells = {k: [c.strip() for c in rows[k].split("|")[2:6]] for k in keys}
    assert all(c[0] and c[2] for c in cells.values())
    assert cells["vehicle.mass_kg"][:3] == ["float (> 0)", "kg", "`98.0`"]


#: Types of the reference's numeric keys (bounds stripped): numbers and lists of numbers.
NUMERIC_TYPE = re.compile(r"(float|int|list of (\d+ )?(floats|ints))( or null)?")


def test_reference_gives_every_key_a_meaning_and_every_number_a_unit() -> None:
    """Every row of the reference says what its key means, and every numeric key has a unit
    (from the ``[unit]`` in its docstring or its name's suffix; ``-`` for a dimensionless
    number or a count)."""
    from iauv_toolbox.config.root import config_reference_markdown

    rows = [
        [c.strip() for c in line.split("|")[1:-1]]
        for line in config_reference_markdown().splitlines()
        if line.startswith("| `")
    ]
    assert len(rows) > 300
    no_meaning = [r[0] for r in rows if not "|".join(r[4:]).strip()]
    assert not no_meaning, f"keys without a meaning: {no_meaning}"
    numeric = [r for r in rows if NUMERIC_TYPE.fullmatch(re.sub(r" \(.*\)$", "", r[1]))]
    assert len(numeric) > 250
    no_unit = [r[0] for r in numeric if not r[2]]
    assert not no_unit, f"numeric keys without a unit: {no_unit}"
    by_key = {r[0].strip("`"): r for r in rows}
    assert by_key["control.mpc.fault_injection_after_steps"][2] == "-"
    assert by_key["vehicle.thrusters[].name"][4].startswith("Name of the thruster")


def test_reference_command_prints_the_reference(capsys: pytest.CaptureFixture[str]) -> None:
    from iauv_toolbox.cli import main
    from iauv_toolbox.config.root import config_reference_markdown

    assert main(["config", "--reference"]) == 0
    assert capsys.readouterr().out == config_reference_markdown()


@pytest.mark.parametrize(
    ("yaml_text", "key", "expected"),
    [
        ("vehicle:\n  mass_kg: true\n", r"vehicle\.mass_kg", "expected a number, got true"),
        ('vehicle:\n  mass_kg: "98"\n', r"vehicle\.mass_kg", "expected a number, got '98'"),
        ("vehicle:\n  camera:\n    width_px: 640.5\n", r"vehicle\.camera\.width_px", "whole"),
        ("vehicle:\n  camera:\n    width_px: true\n", r"vehicle\.camera\.width_px", "whole"),
        ("sim:\n  perturbation:\n    enabled: 1\n", r"sim\.perturbation\.enabled", "true or false"),
        (
            'sim:\n  perturbation:\n    enabled: "yes"\n',
            r"sim\.perturbation\.enabled",
            "true or false",
        ),
        ("tank:\n  size_m: 16\n", r"tank\.size_m", "expected a list, got 16"),
        ("tank:\n  size_m: [16, true, 5]\n", r"tank\.size_m\.1", "expected a number"),
        ("control:\n  backend: 1\n", r"control\.backend", "'pid' or 'mpc'"),
    ],
)
def test_types_are_strict_where_a_person_expects_it(
    tmp_path: Path, yaml_text: str, key: str, expected: str
) -> None:
    """A bool is not 1 kg, a string is not a number, 640.5 px is not an int, 1 is not true."""
    with pytest.raises(ConfigError, match=rf"{key}: .*{expected}") as info:
        load_config(write(tmp_path, yaml_text))
    assert "\n" not in str(info.value), "one line"


def test_integers_are_accepted_for_floats_and_lists_for_tuples(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "vehicle:\n  mass_kg: 98\ntank:\n  size_m: [16, 8, 5]\n"))
    assert cfg.vehicle.mass_kg == 98.0 and isinstance(cfg.vehicle.mass_kg, float)
    assert cfg.tank.size_m == (16.0, 8.0, 5.0)


def test_binary_file_is_a_one_line_error_naming_the_file(tmp_path: Path) -> None:
    p = tmp_path / "cfg.yaml"
    p.write_bytes(b"\xff\xfe\x00\x81 binary")
    with pytest.raises(ConfigError, match=r"cfg\.yaml: not a text file") as info:
        load_config(p)
    assert "\n" not in str(info.value)
