"""Scenario files: every file in scenarios/ loads; every bad input of the
contract (../shared/scenario-format.md) is refused with one message naming
the file and the key."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from drake_push.scenario import DEFAULT_LEVELS, ScenarioError, load_scenario, scenario_from_dict
from drake_push.shapes import SHAPES

from .conftest import SCENARIO_FILES, scenario_ids

VALID = {
    "name": "l_shape_corridor",
    "description": "free text",
    "bounds": [-0.20, -0.20, 0.60, 0.60],
    "object": {
        "polygon": [[0.0, 0.0], [0.10, 0.0], [0.10, 0.03], [0.03, 0.03], [0.03, 0.08], [0.0, 0.08]],
        "height": 0.03,
        "mass": 0.2,
    },
    "obstacles": [
        {"name": "wall_a", "polygon": [[0.15, -0.10], [0.20, -0.10], [0.20, 0.35], [0.15, 0.35]]}
    ],
    "start": [0.40, 0.40, 0.8],
    "goal": [0.0, 0.0, 0.0],
    "tolerance": {"position": 0.01, "angle": 0.1},
}


def test_the_contracts_example_loads_with_its_meaning():
    scenario = scenario_from_dict(copy.deepcopy(VALID), "example.yaml")
    assert scenario.name == "l_shape_corridor"
    assert scenario.bounds == (-0.2, -0.2, 0.6, 0.6)
    assert scenario.part.area == pytest.approx(0.1 * 0.03 + 0.03 * 0.05)
    # The pose places the object frame (the polygon's own coordinates), not the centroid.
    np.testing.assert_allclose(scenario.part.vertices[0], [0.0, 0.0])
    assert scenario.obstacles[0].name == "wall_a"
    assert scenario.tolerance.position == 0.01 and scenario.tolerance.angle == 0.1
    assert scenario.planner.levels == DEFAULT_LEVELS


def test_optional_keys_take_their_defaults():
    data = {k: copy.deepcopy(VALID[k]) for k in ("name", "bounds", "start", "goal")}
    data["object"] = {"shape": "L"}
    scenario = scenario_from_dict(data)
    assert scenario.obstacles == ()
    assert scenario.object.height == 0.03 and scenario.object.mass == 0.2
    assert scenario.tolerance.position == 0.01 and scenario.tolerance.angle == 0.1
    assert scenario.part == SHAPES["L"]


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=scenario_ids())
def test_every_project_scenario_loads(path):
    scenario = load_scenario(path)
    assert scenario.name == path.stem


def _mutate(change):
    data = copy.deepcopy(VALID)
    change(data)
    return data


def _set(path, value):
    def change(data):
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value

    return change


def _delete(key):
    return lambda data: data.pop(key)


BAD = [
    ("missing name", _delete("name"), "name: required key is missing"),
    ("missing bounds", _delete("bounds"), "bounds: required key is missing"),
    ("missing object", _delete("object"), "object: required key is missing"),
    ("missing start", _delete("start"), "start: required key is missing"),
    ("missing goal", _delete("goal"), "goal: required key is missing"),
    ("unknown key", _set(["obstacle"], []), "obstacle: unknown key (did you mean 'obstacles'?)"),
    ("unknown object key", _set(["object", "colour"], "red"), "object.colour: unknown key"),
    ("bad name", _set(["name"], "L Shape"), "name: must match [a-z0-9_]+"),
    ("bounds length", _set(["bounds"], [0, 0, 1]), "bounds: must be a list of 4 numbers"),
    ("bounds text", _set(["bounds"], "0 0 1 1"), "bounds: must be a list of 4 numbers"),
    ("bounds order", _set(["bounds"], [1, 0, 0, 1]), "bounds: must be [xmin, ymin, xmax, ymax]"),
    ("bounds inf", _set(["bounds", 2], float("inf")), "bounds[2]: must be finite"),
    ("start nan", _set(["start", 1], float("nan")), "start[1]: must be finite"),
    ("start text", _set(["start", 0], "0.4"), "start[0]: must be a number"),
    ("start bool", _set(["start", 0], True), "start[0]: must be a number"),
    ("goal length", _set(["goal"], [0, 0]), "goal: must be a list of 3 numbers"),
    (
        "both polygon and shape",
        _set(["object", "shape"], "L"),
        "object: give exactly one of 'polygon' and 'shape'",
    ),
    ("unknown shape", lambda d: d.update(object={"shape": "Q"}), "object.shape: unknown shape 'Q'"),
    (
        "two vertices",
        _set(["object", "polygon"], [[0, 0], [1, 0]]),
        "object.polygon: a polygon needs at least 3",
    ),
    (
        "self-intersecting",
        _set(["object", "polygon"], [[0, 0], [0.1, 0.1], [0.1, 0], [0, 0.1]]),
        "object.polygon: edges 0",
    ),
    (
        "zero area",
        _set(["object", "polygon"], [[0, 0], [0.1, 0], [0.2, 0]]),
        "object.polygon: the edges at vertex",
    ),
    (
        "vertex not a pair",
        _set(["obstacles", 0, "polygon", 1], [0.2]),
        "obstacles[0].polygon[1]: must be a list of 2 numbers",
    ),
    (
        "obstacle vertex nan",
        _set(["obstacles", 0, "polygon", 2, 0], float("nan")),
        "obstacles[0].polygon[2][0]: must be finite",
    ),
    (
        "obstacle without polygon",
        _set(["obstacles", 0], {"name": "w"}),
        "obstacles[0].polygon: required key is missing",
    ),
    ("obstacles not a list", _set(["obstacles"], {"polygon": []}), "obstacles: must be a list"),
    ("negative mass", _set(["object", "mass"], -1), "object.mass: must be positive"),
    ("zero height", _set(["object", "height"], 0), "object.height: must be positive"),
    ("tolerance", _set(["tolerance", "angle"], -0.1), "tolerance.angle: must be positive"),
    (
        "start in collision",
        _set(["start"], [0.12, 0.0, 0.0]),
        "start: pose [0.12, 0.0, 0.0] puts the object in collision with obstacle 'wall_a'",
    ),
    (
        "goal off the table",
        _set(["goal"], [0.55, 0.0, 0.0]),
        "goal: pose [0.55, 0.0, 0.0] puts the object off the table",
    ),
    (
        "planner levels",
        _set(["planner"], {"levels": [[0.01]]}),
        "planner.levels[0]: must be [cell_size, theta_slices]",
    ),
    (
        "planner slices",
        _set(["planner"], {"cell_size": 0.01, "theta_slices": 2}),
        "planner.theta_slices: must be an integer >= 4",
    ),
    (
        "planner key",
        _set(["planner"], {"cellsize": 0.01}),
        "planner.cellsize: unknown key (did you mean 'cell_size'?)",
    ),
]


@pytest.mark.parametrize("change, message", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input_is_refused_naming_file_and_key(tmp_path, change, message):
    path = tmp_path / "task.yaml"
    path.write_text(yaml.safe_dump(_mutate(change)))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    text = str(caught.value)
    assert text.startswith(f"{path}: "), text
    assert message in text, text
    assert "\n" not in text


def test_unreadable_empty_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read the file"):
        load_scenario(tmp_path / "missing.yaml")
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(ScenarioError, match="empty.yaml: the file is empty"):
        load_scenario(tmp_path / "empty.yaml")
    (tmp_path / "broken.yaml").write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match="broken.yaml: not valid YAML"):
        load_scenario(tmp_path / "broken.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="list.yaml: must be a mapping"):
        load_scenario(tmp_path / "list.yaml")


def test_touching_an_obstacle_is_allowed():
    # The object's right edge x = 0.15 touches wall_a's left edge exactly.
    scenario = scenario_from_dict(_mutate(_set(["start"], [0.05, 0.0, 0.0])))
    assert scenario.start[0] == 0.05
