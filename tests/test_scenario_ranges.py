"""Scenario values (issue 13): every numeric setting within a physically
meaningful range, and any file's bytes read into one clear error, never a
traceback (undecodable text, numbers too large for a float, deep nesting,
names the system refuses)."""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import pytest

from drake_push import scenario as scenario_module
from drake_push.scenario import (
    PLANT_CONFIG_FIELDS,
    RANGES,
    SIMULATOR_CONFIG_FIELDS,
    ContextSettings,
    Friction,
    HydroelasticModuli,
    NoiseSettings,
    PhysicsSettings,
    PushedObject,
    PusherSettings,
    RunSettings,
    ScenarioError,
    Tolerance,
    load_scenario,
    scenario_from_dict,
    with_overrides,
)

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "scenarios").glob("*.yaml"))
SUITE = sorted((ROOT / "scenarios" / "suite").glob("*.yaml"))

BASE = {
    "name": "t",
    "bounds": [0.0, 0.0, 0.4, 0.4],
    "object": {"shape": "square"},
    "start": [0.2, 0.2, 0.0],
    "goal": [0.3, 0.3, 0.0],
}
BASE_YAML = (
    "name: t\nbounds: [0, 0, 0.4, 0.4]\nobject: {shape: square}\n"
    "start: [0.2, 0.2, 0]\ngoal: [0.3, 0.3, 0]\n"
)


def test_every_shipped_and_suite_scenario_loads_within_the_ranges():
    assert len(SUITE) == 600 and len(SHIPPED) >= 10
    for path in SHIPPED + SUITE:
        assert load_scenario(path).name == path.stem


#: Each settings dataclass and the dotted prefix of its fields.
SETTINGS = [
    (PushedObject, "object"),
    (Tolerance, "tolerance"),
    (PhysicsSettings, "physics"),
    (Friction, "physics.friction"),
    (HydroelasticModuli, "physics.hydroelastic_modulus"),
    (PusherSettings, "pusher"),
    (NoiseSettings, "noise"),
    (RunSettings, "run"),
    (ContextSettings, "context"),
]


def _numeric_keys() -> list[str]:
    keys = []
    for cls, prefix in SETTINGS:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if hints[f.name] in (int, float):
                keys.append(f"{prefix}.{f.name}")
    keys += [f"physics.plant.{n}" for n, t in PLANT_CONFIG_FIELDS.items() if t is float]
    keys += [f"run.simulator.{n}" for n, t in SIMULATOR_CONFIG_FIELDS.items() if t is float]
    keys += ["planner.cell_size", "planner.theta_slices", "planner.rotation_weight"]
    return keys


def test_every_numeric_setting_has_a_range():
    missing = [key for key in _numeric_keys() if key not in RANGES]
    assert missing == []
    for key, allowed in RANGES.items():
        assert allowed.low <= allowed.high and allowed.why, key


def test_the_defaults_are_within_their_ranges():
    for cls, prefix in SETTINGS:
        for f in dataclasses.fields(cls):
            value = getattr(cls(**({"polygon": None} if cls is PushedObject else {})), f.name)
            allowed = RANGES.get(f"{prefix}.{f.name}")
            if allowed is not None and value is not None and not isinstance(value, bool):
                assert allowed.low <= value <= allowed.high, f"{prefix}.{f.name}"


def _is_integer(key: str) -> bool:
    allowed = RANGES[key]
    return all(float(v).is_integer() for v in (allowed.low, allowed.high)) and key.endswith(
        ("slices", "pushes", "traps", "sectors", "samples", "every", "sets")
    )


SETTING_KEYS = [k for k in _numeric_keys() if k in RANGES]


@pytest.mark.parametrize("key", SETTING_KEYS)
def test_each_range_accepts_its_ends_and_refuses_beyond_them(key):
    base = scenario_from_dict(dict(BASE))
    allowed = RANGES[key]
    integer = _is_integer(key)
    ends = (int(allowed.low), int(allowed.high)) if integer else (allowed.low, allowed.high)
    for value in ends:
        if value == 0 and key == "run.simulator.accuracy":
            continue
        with_overrides(base, **{key: value})  # accepted
    step = 1 if integer else max(abs(allowed.high) * 0.5, 1e-3)
    above = ends[1] + step
    with pytest.raises(ScenarioError) as error:
        with_overrides(base, **{key: above})
    message = str(error.value)
    assert f"{key}: " in message and allowed.describe() in message and "\n" not in message
    below = ends[0] - (1 if integer else max(abs(allowed.low) * 0.5, 1e-9))
    with pytest.raises(ScenarioError) as error:
        with_overrides(base, **{key: below})
    assert f"{key}: " in str(error.value)


@pytest.mark.parametrize(
    "key, value, fragment",
    [
        ("physics.foot_radius", 1.0, "physics.foot_radius: 1.0 is outside [0.0001, 0.05] m"),
        ("object.height", 1e9, "object.height: 1000000000.0 is outside [0.001, 0.5] m"),
        ("tolerance.position", 1e9, "tolerance.position: 1000000000.0 is outside"),
        ("physics.plant.time_step", 1e-12, "physics.plant.time_step: 1e-12 is outside"),
        (
            "planner.theta_slices",
            10**12,
            "planner.theta_slices: 1000000000000 is outside [4, 4096]",
        ),
        ("planner.theta_slices", 3_000_000, "planner.theta_slices: 3000000 is outside"),
        ("context.cell_size", 5e-5, "context.cell_size: 5e-05 is outside [0.001, 0.2] m"),
        ("pusher.radius", 1e9, "pusher.radius: 1000000000.0 is outside"),
        ("noise.position", 1000, "noise.position: 1000 is outside"),
        ("noise.direction", 1e9, "noise.direction: 1000000000.0 is outside"),
    ],
)
def test_the_issues_values_are_refused_by_range(key, value, fragment):
    with pytest.raises(ScenarioError) as error:
        with_overrides(scenario_from_dict(dict(BASE)), **{key: value})
    assert fragment in str(error.value)


@pytest.mark.parametrize("level", [[0.0001, 16], [0.01, 10**6]])
def test_each_planner_level_is_bounded_like_a_single_grid(level):
    data = {**BASE, "planner": {"levels": [[0.02, 16], level]}}
    with pytest.raises(ScenarioError, match=r"planner\.levels\[1\]\[[01]\]: .* is outside"):
        scenario_from_dict(data)


@pytest.mark.parametrize(
    "bounds, message",
    [
        ([0, 0, 0.01, 0.4], "width 0.01 m is outside"),
        ([0, 0, 0.4, 50], "depth 50 m is outside [0.02, 20] m"),
        ([0, 0, 0.4, 150], "bounds[3]: 150 is outside [-100, 100] m"),
        ([-1e6, 0, 0.4, 0.4], r"bounds[0]: -1000000.0 is outside"),
    ],
)
def test_the_table_is_table_sized(bounds, message):
    with pytest.raises(ScenarioError) as error:
        scenario_from_dict({**BASE, "bounds": bounds})
    assert message in str(error.value)


HUGE = 10**400


@pytest.mark.parametrize(
    "where",
    [
        ("start", 0), ("goal", 2), ("bounds", 1), ("object", "mass"), ("object", "height"),
        ("noise", "position"), ("run", "max_pushes"), ("planner", "theta_slices"),
        ("context", "theta_slices"), ("tolerance", "position"),
    ],
)  # fmt: skip
@pytest.mark.parametrize("sign", [1, -1])
def test_an_integer_too_large_for_a_float_is_named_not_an_overflow(where, sign):
    import copy

    data = copy.deepcopy(BASE)
    section, item = where
    if isinstance(item, int):
        data[section][item] = sign * HUGE
    else:
        data.setdefault(section, {})[item] = sign * HUGE
    with pytest.raises(ScenarioError) as error:
        scenario_from_dict(data, "f.yaml")
    message = str(error.value)
    assert message.startswith(f"f.yaml: {section}") and "digits" in message
    assert len(message) < 300


@pytest.mark.parametrize(
    "content, offset",
    [
        (b"\xfc\x00\x9b\xff" * 50, 0),  # binary
        (BASE_YAML.replace("name: t", "description: caf\xe9\nname: t").encode("latin-1"), 16),
        ("name: t\n".encode("utf-16"), 0),  # a byte-order mark that is not UTF-8
        (BASE_YAML.encode() + b"# \x80\n", len(BASE_YAML) + 2),  # a lone continuation byte
    ],
    ids=["binary", "latin1", "utf16", "continuation"],
)
def test_bytes_that_are_not_utf8_are_one_line_naming_the_offset(tmp_path, content, offset):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert message.startswith(f"{path}: not UTF-8 text: byte 0x") and "\n" not in message
    assert f"at offset {offset} " in message


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("a: " + "9" * 5000, "not readable YAML"),  # over Python's int-to-text limit
        ("[" * 20000, "YAML"),  # nested too deeply for the parser
        ("name: [unclosed\n  bounds: 1\n", "not valid YAML"),
        (BASE_YAML.replace("start: [0.2", "start: [" + "9" * 400), "start[0]: an integer of about"),
    ],
)  # fmt: skip
def test_unreadable_yaml_is_one_line(tmp_path, text, fragment):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert fragment in str(error.value) and "\n" not in str(error.value)


def test_a_utf8_description_still_loads(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text(BASE_YAML + "description: café au lait, 5 °C\n", encoding="utf-8")
    assert load_scenario(path).description.startswith("café")


@pytest.mark.parametrize("name", ["x" * 300 + ".yaml", "d" * 256 + "/s.yaml"])
def test_a_file_name_the_system_refuses_is_one_line(tmp_path, name):
    with pytest.raises(ScenarioError, match="cannot read the file: File name too long"):
        load_scenario(tmp_path / name)


@pytest.mark.parametrize("argument", ["x" * 300, "x" * 300 + ".yaml", "/tmp/" + "y" * 4000, "a\0b"])
def test_the_clis_scenario_lookup_refuses_unlookable_names_in_one_line(argument, capsys):
    from drake_push.cli import EXIT_BAD_INPUT, main

    assert main(["plan", argument]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("drake-push plan: error: ")
    assert "Traceback" not in err


def test_the_range_table_is_the_one_in_the_module_docs():
    assert "RANGES" in scenario_module.__doc__ and math.isclose(
        RANGES["noise.direction"].high, math.pi / 2
    )
