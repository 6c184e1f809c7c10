"""Scenario files: every file in scenarios/ loads; every bad input of the
contract (docs/scenario-format.md) is refused with one message naming
the file and the key."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from drake_push.scenario import (
    DEFAULT_LEVELS,
    PLANT_CONFIG_DEFAULTS,
    ScenarioError,
    apply_overrides,
    load_scenario,
    parse_override,
    scenario_data,
    scenario_from_dict,
    with_overrides,
)
from drake_push.shapes import SHAPES

from .conftest import SCENARIO_FILES, scenario_ids

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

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


# --- Overrides: one way to change a setting ---------------------------------------


@pytest.mark.parametrize(
    "text, key, value",
    [
        ("noise.position=0.005", "noise.position", 0.005),
        ("run.max_pushes=50", "run.max_pushes", 50),
        ("physics.plant.time_step=0.002", "physics.plant.time_step", 0.002),
        ("context.neighbourhood=full", "context.neighbourhood", "full"),
        ("run.skip_transit=false", "run.skip_transit", False),
        ("start=[0.1, 0.2, 0]", "start", [0.1, 0.2, 0]),
        # YAML 1.1 reads 1e-9 as text; an override means the number.
        ("physics.plant.penetration_allowance=1e-4", "physics.plant.penetration_allowance", 1e-4),
        ("planner.levels=[[0.02, 16], [1e-2, 32]]", "planner.levels", [[0.02, 16], [0.01, 32]]),
        (" noise.angle = 0.1", "noise.angle", 0.1),
        ("description=a = b", "description", "a = b"),
    ],
)
def test_an_override_is_a_dotted_key_and_a_yaml_value(text, key, value):
    parsed_key, parsed = parse_override(text)
    assert parsed_key == key
    assert parsed == value and type(parsed) is type(value)


@pytest.mark.parametrize(
    "text, message",
    [
        ("noise.position", "must be KEY=VALUE"),
        ("=0.005", "KEY must be dotted names"),
        ("noise..position=1", "KEY must be dotted names"),
        (".noise=1", "KEY must be dotted names"),
        ("noise.position=[1", "VALUE is not valid YAML"),
    ],
)
def test_a_malformed_override_is_one_clear_error(text, message):
    with pytest.raises(ScenarioError, match=message) as error:
        load_scenario(SCENARIO_FILES[0], [text])
    assert str(SCENARIO_FILES[0]) in str(error.value) and repr(text) in str(error.value)
    assert len(str(error.value).splitlines()) == 1


def test_overrides_create_the_mappings_on_their_way_and_leave_the_data_alone():
    data = {"noise": {"angle": 0.1}, "physics": None}
    changed = apply_overrides(data, [("noise.position", 0.005), ("physics.plant.time_step", 0.002)])
    assert changed == {
        "noise": {"angle": 0.1, "position": 0.005},
        "physics": {"plant": {"time_step": 0.002}},
    }
    assert data == {"noise": {"angle": 0.1}, "physics": None}
    with pytest.raises(ScenarioError, match="bounds is a list, not a mapping"):
        apply_overrides({"bounds": [0, 0, 1, 1]}, [("bounds.xmin", 0.1)])


def test_load_scenario_applies_overrides_with_the_files_checks():
    path = SCENARIO_FILES[0]
    scenario = load_scenario(
        path,
        ["noise.position=0.005", "run.max_pushes=50", "physics.plant.time_step=0.002",
         "context.neighbourhood=full"],
    )  # fmt: skip
    assert scenario.noise.position == 0.005 and scenario.run.max_pushes == 50
    assert scenario.physics.time_step == 0.002 and scenario.context.neighbourhood == "full"
    assert scenario.source == str(path)
    plain = load_scenario(path)
    assert (scenario.name, scenario.bounds, scenario.pusher) == (
        plain.name,
        plain.bounds,
        plain.pusher,
    )
    # The later override of a key wins, as a later line of a file would.
    assert load_scenario(path, ["run.max_pushes=5", "run.max_pushes=7"]).run.max_pushes == 7


@pytest.mark.parametrize(
    "override, key",
    [
        ("noise.positoin=0.01", r"noise\.positoin: unknown key \(did you mean 'position'\?\)"),
        ("noise.position=-1", r"noise\.position: must be >= 0"),
        ("physics.plant.timestep=0.01", r"physics\.plant\.timestep: unknown key"),
        ("physics.plant.contact_model=soft", r"physics\.plant\.contact_model: must be one of"),
        ("run.max_pushes=0", r"run\.max_pushes: must be an integer >= 1"),
        ("context.neighbourhood=fuller", r"context\.neighbourhood: must be one of"),
        ("start=[9, 9, 0]", r"start: pose \[9\.0, 9\.0, 0\.0\] puts the object off the table"),
        ("colour=red", r"colour: unknown key"),
    ],
)
def test_a_bad_override_gets_the_loaders_message_and_says_it_was_an_override(override, key):
    path = SCENARIO_FILES[0]
    with pytest.raises(ScenarioError, match=rf"^{path}: {key}.*\(set by the override ") as error:
        load_scenario(path, [override])
    assert override.split("=")[0] in str(error.value)
    assert len(str(error.value).splitlines()) == 1


def test_a_files_own_fault_is_not_blamed_on_an_override(tmp_path):
    bad = tmp_path / "bad.yaml"
    data = {**copy.deepcopy(VALID), "noise": {"position": -1}}
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError, match=r"noise\.position: must be >= 0, got -1$"):
        load_scenario(bad, ["run.max_pushes=5"])


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=scenario_ids(SCENARIO_FILES))
def test_a_scenarios_data_reads_back_to_the_same_scenario(path):
    scenario = load_scenario(path)
    again = scenario_from_dict(scenario_data(scenario), source=scenario.source)
    for name in ("name", "description", "bounds", "tolerance", "planner", "physics", "pusher",
                 "noise", "run", "context", "source"):  # fmt: skip
        assert getattr(again, name) == getattr(scenario, name), name
    np.testing.assert_array_equal(again.start, scenario.start)
    np.testing.assert_array_equal(again.goal, scenario.goal)
    assert again.object.shape == scenario.object.shape
    np.testing.assert_array_equal(again.part.vertices, scenario.part.vertices)
    assert [o.name for o in again.obstacles] == [o.name for o in scenario.obstacles]
    for a, b in zip(again.obstacles, scenario.obstacles):
        np.testing.assert_array_equal(a.polygon.vertices, b.polygon.vertices)


def test_with_overrides_changes_a_loaded_scenario_and_only_what_it_names():
    scenario = load_scenario(SCENARIO_FILES[0])
    changed = with_overrides(scenario, ["noise.position=0.005"], **{"run.max_pushes": 50})
    assert changed.noise.position == 0.005 and changed.run.max_pushes == 50
    assert changed.noise.direction == scenario.noise.direction
    assert changed.physics == scenario.physics and changed.context == scenario.context
    assert scenario.noise.position != 0.005  # a new value; the old one is untouched
    assert with_overrides(scenario, {"planner.replan": "continual"}).planner.replan == "continual"
    one_level = with_overrides(scenario, ["planner.cell_size=0.01", "planner.theta_slices=32"])
    assert one_level.planner.levels == ((0.01, 32),)
    assert with_overrides(one_level, ["planner.cell_size=0.005"]).planner.levels == ((0.005, 32),)
    with pytest.raises(ScenarioError, match=r"noise\.positoin: unknown key.*set by the override"):
        with_overrides(scenario, **{"noise.positoin": 0.005})


def test_physics_plant_keeps_what_the_file_gives_and_reads_the_defaults_under_it():
    scenario = scenario_from_dict(copy.deepcopy(VALID))
    assert scenario.physics.plant == ()
    # The default point-contact feet read the fallback model under the defaults.
    fallback = {**PLANT_CONFIG_DEFAULTS, "contact_model": "hydroelastic_with_fallback"}
    assert scenario.physics.plant_config == fallback
    assert scenario.physics.time_step == PLANT_CONFIG_DEFAULTS["time_step"] == 0.01
    data = {**copy.deepcopy(VALID), "physics": {"plant": {"penetration_allowance": 0.002,
                                                          "time_step": 0.002}}}  # fmt: skip
    scenario = scenario_from_dict(data)
    assert scenario.physics.plant == (("penetration_allowance", 0.002), ("time_step", 0.002))
    assert scenario.physics.plant_config == {**fallback, "time_step": 0.002,
                                             "penetration_allowance": 0.002}  # fmt: skip
    assert scenario.physics.time_step == 0.002
    # Hydroelastic feet keep the strict model of the defaults.
    data = {**copy.deepcopy(VALID), "physics": {"foot_contact": "hydroelastic"}}
    assert scenario_from_dict(data).physics.plant_config == PLANT_CONFIG_DEFAULTS


@pytest.mark.parametrize(
    "simulator, message",
    [
        ({"accuracy": 0}, r"run\.simulator\.accuracy: must be positive"),
        ({"use_error_control": 1}, r"run\.simulator\.use_error_control: must be true or false"),
        ({"integration_scheme": 3}, r"run\.simulator\.integration_scheme: must be text"),
        ({"max_step": 0.1}, r"run\.simulator\.max_step: unknown key"),
    ],
)
def test_a_bad_simulator_setting_names_its_key(simulator, message):
    data = {**copy.deepcopy(VALID), "run": {"simulator": simulator}}
    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict(data, "bad.yaml")


def test_the_simulator_settings_are_kept_as_given():
    assert scenario_from_dict(copy.deepcopy(VALID)).run.simulator == ()
    data = {**copy.deepcopy(VALID), "run": {"max_pushes": 3, "simulator": {"accuracy": 1e-3}}}
    run = scenario_from_dict(data).run
    assert run.simulator == (("accuracy", 0.001),) and run.max_pushes == 3


def test_physics_with_a_default_written_out_is_the_default_physics():
    plain = scenario_from_dict(copy.deepcopy(VALID)).physics
    stated = {**copy.deepcopy(VALID), "physics": {
        "foot_contact": "point",
        "plant": {"contact_model": "hydroelastic_with_fallback", "time_step": 0.01},
    }}  # fmt: skip
    assert scenario_from_dict(stated).physics == plain
    assert hash(scenario_from_dict(stated).physics) == hash(plain)
    other = {**copy.deepcopy(VALID), "physics": {"plant": {"time_step": 0.002}}}
    assert scenario_from_dict(other).physics != plain
