"""A world that changes (issue 14): scheduled obstacle changes are read and
checked by the scenario loader, with one clear error for each bad schedule,
and read back the same; the obstacles in force at each time and push count
(``drake_push.world_changes``)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from drake_push.planning.collision import CollisionChecker, densify
from drake_push.planning.planner import Planner
from drake_push.polygon import Polygon
from drake_push.scenario import (
    RANGES,
    ObstacleChange,
    ScenarioError,
    load_scenario,
    scenario_data,
    scenario_from_dict,
    with_overrides,
)
from drake_push.world_changes import (
    Applied,
    applied_at,
    apply_changes,
    due_changes,
    obstacle_versions,
    obstacles_after,
    obstacles_at,
    push_changes,
    timed_changes,
    with_obstacles,
    world_states,
)

from .conftest import ROOT

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

#: A 5 cm square part going from the south-west to the north-east of a
#: 60 cm table, past a door in the middle.
BASE = {
    "name": "t",
    "bounds": [0.0, 0.0, 0.6, 0.6],
    "object": {"shape": "square_small"},
    "start": [0.1, 0.1, 0.0],
    "goal": [0.5, 0.5, 0.0],
    "obstacles": [
        {"name": "door", "polygon": [[0.2, 0.2], [0.3, 0.2], [0.3, 0.3], [0.2, 0.3]]},
        {"name": "wall", "polygon": [[0.4, 0.0], [0.44, 0.0], [0.44, 0.3], [0.4, 0.3]]},
    ],
}
PLUG = [[0.5, 0.0], [0.55, 0.0], [0.55, 0.1], [0.5, 0.1]]


def with_changes(changes, **more) -> dict:
    data = copy.deepcopy(BASE)
    data["changes"] = copy.deepcopy(changes)
    data.update(copy.deepcopy(more))
    return data


VALID = [
    {"at": 1.5, "move": "door", "by": [0.05, 0.0, 0.3]},
    {"at": 1.5, "move": "door", "to": [[0.2, 0.35], [0.3, 0.35], [0.3, 0.4]]},
    {"at": 9.0, "remove": "door"},
    {"after_pushes": 0, "add": {"name": "plug", "polygon": PLUG}},
    {"after_pushes": 5, "remove": "plug"},
    {"after_pushes": 7, "add": {"name": "plug", "polygon": PLUG}},
    {"after_pushes": 7, "move": "wall", "by": [0.0, 0.1, 0.0]},
]


# --- Valid schedules -------------------------------------------------------------


def test_a_valid_schedule_loads_with_its_meaning():
    scenario = scenario_from_dict(with_changes(VALID), "f.yaml")
    assert len(scenario.changes) == 7
    first, to, removal, add = scenario.changes[:4]
    assert (first.trigger, first.when, first.action, first.name) == ("at", 1.5, "move", "door")
    assert first.by == (0.05, 0.0, 0.3) and first.polygon is None
    assert to.polygon == Polygon([[0.2, 0.35], [0.3, 0.35], [0.3, 0.4]]) and to.by is None
    assert (removal.action, removal.polygon, removal.by) == ("remove", None, None)
    assert (add.trigger, add.when, add.action, add.name) == ("after_pushes", 0, "add", "plug")
    assert isinstance(add.when, int) and add.polygon == Polygon(PLUG)
    assert first.describe() == "at 1.5 s: move 'door' by [0.05, 0.0, 0.3]"
    assert scenario.changes[4].describe() == "after 5 pushes: remove 'plug'"
    # The file's obstacles stay the world before any change.
    assert [o.name for o in scenario.obstacles] == ["door", "wall"]


def test_a_scenario_without_changes_has_none_and_its_data_has_no_changes_key():
    scenario = scenario_from_dict(copy.deepcopy(BASE))
    assert scenario.changes == ()
    assert "changes" not in scenario_data(scenario)
    assert scenario_from_dict(with_changes(None)).changes == ()
    assert scenario_from_dict(with_changes([])).changes == ()


def test_a_schedule_reads_back_from_its_data_and_survives_overrides():
    scenario = scenario_from_dict(with_changes(VALID), "f.yaml")
    data = scenario_data(scenario)
    assert data["changes"][0] == {"at": 1.5, "move": "door", "by": [0.05, 0.0, 0.3]}
    assert data["changes"][3] == {"after_pushes": 0, "add": {"name": "plug", "polygon": PLUG}}
    assert data["changes"][2] == {"at": 9.0, "remove": "door"}
    again = scenario_from_dict(data)
    assert again.changes == scenario.changes
    changed = with_overrides(scenario, ["noise.position=0.005"])
    assert changed.changes == scenario.changes and changed.noise.position == 0.005
    assert with_overrides(scenario, {"changes": []}).changes == ()


def test_a_moves_by_turns_the_obstacle_about_its_area_centroid():
    change = ObstacleChange("at", 1.0, "move", "door", by=(0.1, -0.05, math.pi / 2))
    square = Polygon([[0.2, 0.2], [0.3, 0.2], [0.3, 0.3], [0.2, 0.3]])
    moved = change.moved(square)
    np.testing.assert_allclose(moved.centroid, [0.35, 0.2], atol=1e-12)
    np.testing.assert_allclose(np.sort(moved.vertices[:, 0]), [0.3, 0.3, 0.4, 0.4], atol=1e-12)
    triangle = Polygon([[0.0, 0.0], [0.3, 0.0], [0.0, 0.3]])
    turned = ObstacleChange("at", 1.0, "move", "t", by=(0.0, 0.0, math.pi)).moved(triangle)
    np.testing.assert_allclose(turned.centroid, triangle.centroid, atol=1e-12)
    assert turned.area == pytest.approx(triangle.area)
    np.testing.assert_allclose(turned.vertices.max(axis=0), [0.2, 0.2], atol=1e-12)


def test_an_obstacle_may_touch_the_goal_and_be_partly_off_the_table():
    touching = [[0.525, 0.45], [0.6, 0.45], [0.6, 0.55], [0.525, 0.55]]  # the goal's east side
    hanging = [[0.55, 0.0], [0.7, 0.0], [0.7, 0.1], [0.55, 0.1]]
    scenario = scenario_from_dict(
        with_changes(
            [
                {"at": 2.0, "add": {"name": "stop", "polygon": touching}},
                {"at": 3.0, "add": {"name": "ledge", "polygon": hanging}},
            ]
        )
    )
    assert [c.name for c in scenario.changes] == ["stop", "ledge"]


def test_an_obstacle_over_the_start_later_in_the_run_is_not_an_error():
    over_start = [[0.05, 0.05], [0.15, 0.05], [0.15, 0.15], [0.05, 0.15]]
    for trigger in ({"at": 0.5}, {"after_pushes": 1}):
        scenario = scenario_from_dict(
            with_changes([{**trigger, "add": {"name": "late", "polygon": over_start}}])
        )
        assert scenario.changes[0].name == "late"


def test_the_file_obstacles_may_share_a_name_when_there_are_no_changes():
    data = copy.deepcopy(BASE)
    data["obstacles"][1]["name"] = "door"
    assert [o.name for o in scenario_from_dict(data).obstacles] == ["door", "door"]


# --- Bad schedules ----------------------------------------------------------------

OVER_GOAL = [[0.45, 0.45], [0.55, 0.45], [0.55, 0.55], [0.45, 0.55]]
OVER_START = [[0.05, 0.05], [0.15, 0.05], [0.15, 0.15], [0.05, 0.15]]
OFF_TABLE = [[0.7, 0.0], [0.8, 0.0], [0.8, 0.1], [0.7, 0.1]]


@pytest.mark.parametrize(
    "changes, key, message",
    [
        ({"at": 1}, "changes", "must be a list of changes, each a mapping of one trigger"),
        ([3], "changes[0]", "must be a mapping, got int"),
        ([{"at": 1, "remove": "door", "colour": "red"}], "changes[0].colour",
         "unknown key; known keys: at, after_pushes, move, to, by, add, remove"),
        ([{"at": 1, "after_pushes": 2, "remove": "door"}], "changes[0]",
         "give one trigger, not both: 'at' (s) or 'after_pushes'"),
        ([{"remove": "door"}], "changes[0]", "give its trigger: 'at' (s of simulated time)"),
        ([{"at": -1, "remove": "door"}], "changes[0].at", "must be >= 0, got -1"),
        ([{"at": float("inf"), "remove": "door"}], "changes[0].at", "must be finite, got inf"),
        ([{"at": float("nan"), "remove": "door"}], "changes[0].at", "must be finite, got nan"),
        ([{"at": 1e6, "remove": "door"}], "changes[0].at",
         "1000000.0 is outside [0, 86400] s (simulated time since the episode began"),
        ([{"at": "soon", "remove": "door"}], "changes[0].at", "must be a number, got 'soon'"),
        ([{"after_pushes": -1, "remove": "door"}], "changes[0].after_pushes",
         "must be an integer >= 0, got -1"),
        ([{"after_pushes": 2.5, "remove": "door"}], "changes[0].after_pushes",
         "must be an integer >= 0, got 2.5"),
        ([{"after_pushes": 10**7, "remove": "door"}], "changes[0].after_pushes",
         "10000000 is outside [0, 1e+06] (completed pushes"),
        ([{"at": 1}], "changes[0]", "give its action: 'move' (with 'to' or 'by'), 'add' or 'remove'"),
        ([{"at": 1, "move": "door", "remove": "door"}], "changes[0]",
         "give one action, not move and remove"),
        ([{"at": 1, "remove": "door", "by": [0, 0, 0]}], "changes[0].by",
         "'by' goes with 'move', not with 'remove'"),
        ([{"at": 1, "add": {"name": "x", "polygon": PLUG}, "to": PLUG}], "changes[0].to",
         "'to' goes with 'move', not with 'add'"),
        ([{"at": 1, "move": "door"}], "changes[0].move",
         "give one of 'to' (the obstacle's new polygon) and 'by' ([dx, dy, dtheta]), with the move"),
        ([{"at": 1, "move": "door", "by": [0, 0, 0], "to": PLUG}], "changes[0].move", "not both"),
        ([{"at": 1, "move": "door", "by": [0.1, 0.0]}], "changes[0].by",
         "must be a list of 3 numbers, got [0.1, 0.0]"),
        ([{"at": 1, "move": "door", "by": [50.0, 0.0, 0.0]}], "changes[0].by[0]",
         "50.0 is outside [-20, 20] m"),
        ([{"at": 1, "move": "door", "by": [0.0, 0.0, 7.0]}], "changes[0].by[2]",
         "7.0 is outside [-6.28319, 6.28319] rad"),
        ([{"at": 1, "move": "door", "to": [[0, 0], [1, 1], [1, 0], [0, 1]]}], "changes[0].to",
         "cross: the polygon is not simple"),
        ([{"at": 1, "move": "door", "to": [[0, 0], [1, 0]]}], "changes[0].to",
         "at least 3 distinct vertices"),
        ([{"at": 1, "add": {"polygon": PLUG}}], "changes[0].add.name", "required key is missing"),
        ([{"at": 1, "add": {"name": "x"}}], "changes[0].add.polygon", "required key is missing"),
        ([{"at": 1, "add": {"name": 7, "polygon": PLUG}}], "changes[0].add.name",
         "must be an obstacle's name (text), got 7"),
        ([{"at": 1, "add": {"name": "x", "polygon": [[0, 0], [0, 0], [0, 0]]}}],
         "changes[0].add.polygon", "at least 3 distinct vertices"),
        ([{"at": 1, "remove": ["door"]}], "changes[0].remove",
         "must be an obstacle's name (text), got ['door']"),
        # Out of order within a kind.
        ([{"at": 2, "remove": "door"}, {"at": 1, "remove": "wall"}], "changes[1].at",
         "1 comes before changes[0].at: 2; the changes of each trigger kind (at, after_pushes) "
         "must be listed in the order they happen"),
        ([{"after_pushes": 5, "remove": "door"}, {"at": 1, "remove": "wall"},
          {"after_pushes": 4, "add": {"name": "x", "polygon": PLUG}}], "changes[2].after_pushes",
         "4 comes before changes[0].after_pushes: 5"),
        # Names.
        ([{"at": 1, "move": "ghost", "by": [0, 0, 0]}], "changes[0].move",
         "no obstacle 'ghost' at this point of the schedule; obstacles then: door, wall"),
        ([{"at": 1, "remove": "ghost"}], "changes[0].remove", "no obstacle 'ghost'"),
        ([{"at": 1, "remove": "door"}, {"at": 2, "move": "door", "by": [0, 0.1, 0]}],
         "changes[1].move", "no obstacle 'door' at this point of the schedule (changes[0] "
         "removed it); obstacles then: wall"),
        ([{"at": 1, "add": {"name": "wall", "polygon": PLUG}}], "changes[0].add.name",
         "obstacle 'wall' (from obstacles[1]) is still there at this point of the schedule: "
         "an added obstacle needs a name not in use"),
        ([{"at": 1, "add": {"name": "x", "polygon": PLUG}},
          {"at": 2, "add": {"name": "x", "polygon": OVER_START}}], "changes[1].add.name",
         "obstacle 'x' (from changes[0]) is still there"),
        ([{"at": 1, "remove": "door"}, {"after_pushes": 3, "add": {"name": "door", "polygon": PLUG}}],
         "changes[1].after_pushes", "obstacle 'door' is changed here after pushes but by changes[0] "
         "at a time: all the changes of one obstacle must have one trigger kind"),
        # Geometry.
        ([{"at": 1, "add": {"name": "x", "polygon": OVER_GOAL}}], "changes[0].add.polygon",
         "at 1 s: add 'x' puts obstacle 'x' over the goal pose [0.5, 0.5, 0.0]: every world state "
         "must leave the goal free, or the task is impossible"),
        ([{"after_pushes": 8, "move": "door", "by": [0.25, 0.25, 0.0]}], "changes[0].by",
         "after 8 pushes: move 'door' by [0.25, 0.25, 0.0] puts obstacle 'door' over the goal"),
        ([{"at": 3, "move": "wall", "to": OVER_GOAL}], "changes[0].to",
         "at 3 s: move 'wall' to a new polygon puts obstacle 'wall' over the goal pose"),
        ([{"at": 0, "add": {"name": "x", "polygon": OVER_START}}], "changes[0].add.polygon",
         "puts obstacle 'x' over the start pose [0.1, 0.1, 0.0], and the change is made at the "
         "start (at: 0)"),
        ([{"after_pushes": 0, "move": "door", "by": [-0.15, -0.15, 0.0]}], "changes[0].by",
         "over the start pose [0.1, 0.1, 0.0], and the change is made at the start (after_pushes: 0)"),
        ([{"at": 1, "add": {"name": "x", "polygon": OFF_TABLE}}], "changes[0].add.polygon",
         "puts obstacle 'x' entirely off the table (bounds [0.0, 0.0, 0.6, 0.6]): an obstacle "
         "must keep some of itself on the table"),
        ([{"at": 1, "move": "wall", "by": [0.2, 0.0, 0.0]}], "changes[0].by",
         "entirely off the table"),  # touching the table's edge from outside is off it
        ([{"at": 1, "move": "door", "by": [0.1, 0.0, 0.0]},
          {"at": 2, "move": "door", "by": [0.1, 0.2, 0.0]}], "changes[1].by",
         "at 2 s: move 'door' by [0.1, 0.2, 0.0] puts obstacle 'door' over the goal"),
    ],
)  # fmt: skip
def test_a_bad_schedule_is_one_clear_error_naming_the_key(changes, key, message):
    with pytest.raises(ScenarioError) as error:
        scenario_from_dict(with_changes(changes), "f.yaml")
    text = str(error.value)
    assert error.value.key == key
    assert text.startswith(f"f.yaml: {key}: ") and "\n" not in text
    assert message in text


def test_with_changes_the_file_obstacles_need_names_of_their_own():
    data = with_changes([{"at": 1, "remove": "door"}])
    data["obstacles"][1]["name"] = "door"
    with pytest.raises(ScenarioError) as error:
        scenario_from_dict(data, "f.yaml")
    assert error.value.key == "obstacles[1].name"
    assert str(error.value) == (
        "f.yaml: obstacles[1].name: 'door' is also obstacles[0]'s name: with changes, every "
        "obstacle needs a name of its own (a change names the obstacle it moves or removes)"
    )


def test_a_bad_change_from_a_file_names_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(
        "name: t\nbounds: [0, 0, 0.6, 0.6]\nobject: {shape: square_small}\n"
        "start: [0.1, 0.1, 0]\ngoal: [0.5, 0.5, 0]\n"
        "changes:\n  - {at: 1.0, remove: ghost}\n"
    )
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert str(error.value) == (
        f"{path}: changes[0].remove: no obstacle 'ghost' at this point of the schedule; "
        "obstacles then: none"
    )


def test_an_override_that_sets_a_bad_schedule_is_named():
    scenario = scenario_from_dict(copy.deepcopy(BASE))
    with pytest.raises(ScenarioError) as error:
        with_overrides(scenario, {"changes": [{"at": -2.0, "remove": "door"}]})
    assert "changes[0].at: must be >= 0" in str(error.value)
    assert "(set by the override changes=" in str(error.value)


@pytest.mark.parametrize(
    "key", ["changes.at", "changes.after_pushes", "changes.by.xy", "changes.by.theta"]
)
def test_each_change_range_accepts_its_ends_and_refuses_beyond_them(key):
    allowed = RANGES[key]
    assert allowed.low <= allowed.high and allowed.why

    def change(value):
        if key == "changes.at":
            return {"at": value, "remove": "door"}
        if key == "changes.after_pushes":
            return {"after_pushes": value, "remove": "door"}
        by = [0.0, 0.0, value] if key.endswith("theta") else [value, 0.0, 0.0]
        return {"at": 1.0, "move": "door", "by": by}

    integer = key == "changes.after_pushes"
    for end in (allowed.low, allowed.high):
        value = int(end) if integer else end
        try:
            scenario_from_dict(with_changes([change(value)]))
        except ScenarioError as error:  # a move to the range's end leaves the table
            assert key == "changes.by.xy" and "off the table" in str(error)
    step = 1 if integer else 1.0
    for beyond in (allowed.low - step, allowed.high + step):
        with pytest.raises(ScenarioError) as error:
            scenario_from_dict(with_changes([change(int(beyond) if integer else beyond)]))
        assert error.value.key.startswith("changes[0].")
        assert "is outside" in str(error.value) or "must be" in str(error.value)


def test_an_obstacle_change_built_in_code_is_checked():
    with pytest.raises(ValueError, match="trigger must be one of at, after_pushes"):
        ObstacleChange("when", 1.0, "remove", "door")
    with pytest.raises(ValueError, match="action must be one of move, add, remove"):
        ObstacleChange("at", 1.0, "paint", "door")
    with pytest.raises(ValueError, match="finite and >= 0"):
        ObstacleChange("at", -1.0, "remove", "door")
    with pytest.raises(ValueError, match="whole number of pushes"):
        ObstacleChange("after_pushes", 1.5, "remove", "door")
    with pytest.raises(ValueError, match="exactly one of polygon"):
        ObstacleChange("at", 1.0, "move", "door")
    with pytest.raises(ValueError, match="an add needs a polygon"):
        ObstacleChange("at", 1.0, "add", "door")
    with pytest.raises(ValueError, match="by goes with a move"):
        ObstacleChange("at", 1.0, "remove", "door", by=(0.0, 0.0, 0.0))


# --- The world over time ------------------------------------------------------------

#: Time and push triggers side by side: the door moves at 2 s and goes at
#: 6 s; a plug comes after 3 pushes, goes after 5 and comes back elsewhere,
#: together with a second block, after 8.
PLUG_BACK = [[0.5, 0.15], [0.55, 0.15], [0.55, 0.25], [0.5, 0.25]]
SCHEDULE = [
    {"at": 2.0, "move": "door", "by": [0.0, 0.05, 0.0]},
    {"after_pushes": 3, "add": {"name": "plug", "polygon": PLUG}},
    {"after_pushes": 5, "remove": "plug"},
    {"at": 6.0, "remove": "door"},
    {"after_pushes": 8, "add": {"name": "plug", "polygon": PLUG_BACK}},
    {"after_pushes": 8, "add": {"name": "block", "polygon": OVER_START}},
]
SCHEDULED = scenario_from_dict(with_changes(SCHEDULE), "schedule.yaml")


def names(obstacles) -> list[str]:
    return [o.name for o in obstacles]


def test_the_queues_are_the_changes_of_each_trigger_kind_in_order():
    timed, pushed = timed_changes(SCHEDULED), push_changes(SCHEDULED)
    assert [c.when for c in timed] == [2.0, 6.0]
    assert [(c.when, c.action) for c in pushed] == [
        (3, "add"), (5, "remove"), (8, "add"), (8, "add")
    ]  # fmt: skip


@pytest.mark.parametrize(
    "time, pushes, applied, world",
    [
        (0.0, 0, Applied(0, 0), ["door", "wall"]),
        (1.999, 2, Applied(0, 0), ["door", "wall"]),
        (2.0, 2, Applied(1, 0), ["door", "wall"]),  # at 2 s: from 2 s on
        (2.0, 3, Applied(1, 1), ["door", "wall", "plug"]),  # after 3 pushes: once push 3 is over
        (5.9, 4, Applied(1, 1), ["door", "wall", "plug"]),
        (6.0, 4, Applied(2, 1), ["wall", "plug"]),
        (1.0, 5, Applied(0, 2), ["door", "wall"]),  # pushes may come before a time
        (100.0, 7, Applied(2, 2), ["wall"]),
        (100.0, 8, Applied(2, 4), ["wall", "plug", "block"]),  # removed, then added again
        (100.0, 10**6, Applied(2, 4), ["wall", "plug", "block"]),
    ],
)
def test_the_obstacles_at_a_time_and_push_count(time, pushes, applied, world):
    assert applied_at(SCHEDULED, time, pushes) == applied
    obstacles = obstacles_at(SCHEDULED, time, pushes)
    assert names(obstacles) == world
    assert obstacles == obstacles_after(SCHEDULED, applied)


def test_a_moved_obstacle_keeps_its_place_and_takes_its_new_polygon():
    before, after = obstacles_at(SCHEDULED, 1.0, 0), obstacles_at(SCHEDULED, 2.0, 0)
    assert after[1] == before[1]  # the wall untouched
    np.testing.assert_allclose(after[0].polygon.centroid, [0.25, 0.30], atol=1e-12)
    np.testing.assert_allclose(before[0].polygon.centroid, [0.25, 0.25], atol=1e-12)
    added_again = obstacles_at(SCHEDULED, 0.0, 8)
    assert added_again[names(added_again).index("plug")].polygon == Polygon(PLUG_BACK)


def test_due_changes_are_those_past_what_was_applied_whose_trigger_has_passed():
    assert due_changes(SCHEDULED, Applied(), 0.0, 0) == ()
    assert due_changes(SCHEDULED, Applied(), 1.0, 2) == ()
    due = due_changes(SCHEDULED, Applied(), 2.5, 3)
    assert [c.describe() for c in due] == [
        "at 2 s: move 'door' by [0.0, 0.05, 0.0]",
        "after 3 pushes: add 'plug'",
    ]
    assert due_changes(SCHEDULED, Applied(1, 1), 2.5, 3) == ()
    # Changes with equal triggers come together, in the file's order.
    due = due_changes(SCHEDULED, Applied(1, 2), 3.0, 9)
    assert [(c.action, c.name) for c in due] == [("add", "plug"), ("add", "block")]
    # Applying what is due, step by step, gives the world obstacles_at gives.
    world, applied = SCHEDULED.obstacles, Applied()
    for time, pushes in [(0.5, 1), (2.2, 3), (2.9, 5), (7.0, 5), (7.5, 8), (9.0, 9)]:
        world = apply_changes(world, due_changes(SCHEDULED, applied, time, pushes))
        applied = applied_at(SCHEDULED, time, pushes)
        assert world == obstacles_at(SCHEDULED, time, pushes)
    assert names(world) == ["wall", "plug", "block"]


def test_due_changes_refuses_time_going_back():
    with pytest.raises(ValueError, match="time and pushes only go forward"):
        due_changes(SCHEDULED, Applied(2, 0), 3.0, 0)


def test_the_world_does_not_depend_on_the_order_of_time_and_push_triggers():
    """Pushes first, then times, or the other way: the same obstacles."""
    pushes_first = apply_changes(
        apply_changes(SCHEDULED.obstacles, push_changes(SCHEDULED)[:2]),
        timed_changes(SCHEDULED)[:1],
    )
    times_first = obstacles_after(SCHEDULED, Applied(1, 2))
    assert set(pushes_first) == set(times_first) and len(times_first) == 2


def test_apply_refuses_what_the_loader_would():
    with pytest.raises(KeyError, match="there is no obstacle 'ghost'"):
        ObstacleChange("at", 1.0, "remove", "ghost").apply(SCHEDULED.obstacles)
    with pytest.raises(KeyError, match="an obstacle 'wall' is there already"):
        ObstacleChange("at", 1.0, "add", "wall", Polygon(PLUG)).apply(SCHEDULED.obstacles)
    with pytest.raises(ValueError, match="is not a position"):
        obstacles_after(SCHEDULED, Applied(3, 0))


def test_world_states_are_every_world_a_run_can_meet():
    states = world_states(SCHEDULED)
    # Positions in the time queue 0, 1, 2; in the push queue 0, 1, 2, 4 (the
    # two changes after 8 pushes come together): 3 x 4 worlds.
    assert [(s.applied.timed, s.applied.pushed) for s in states] == [
        (i, j) for i in (0, 1, 2) for j in (0, 1, 2, 4)
    ]
    for state in states:
        assert state.obstacles == obstacles_after(SCHEDULED, state.applied)
    assert states[0].describe() == "at the start"
    assert states[-1].describe() == "at 6 s and after 8 pushes"
    assert names(states[3].obstacles) == ["door", "wall", "plug", "block"]


def test_the_start_changes_make_the_first_world_and_one_kind_makes_a_chain():
    scenario = scenario_from_dict(
        with_changes(
            [
                {"after_pushes": 0, "add": {"name": "plug", "polygon": PLUG}},
                {"after_pushes": 4, "move": "plug", "by": [0.0, 0.1, 0.0]},
                {"after_pushes": 9, "remove": "wall"},
            ]
        )
    )
    states = world_states(scenario)
    assert [s.applied for s in states] == [Applied(0, 1), Applied(0, 2), Applied(0, 3)]
    assert [names(s.obstacles) for s in states] == [
        ["door", "wall", "plug"], ["door", "wall", "plug"], ["door", "plug"]
    ]  # fmt: skip
    assert [s.describe() for s in states] == ["at the start", "after 4 pushes", "after 9 pushes"]
    assert names(obstacles_at(scenario, 0.0, 0)) == ["door", "wall", "plug"]


def test_a_scenario_without_changes_has_one_world_its_own():
    scenario = scenario_from_dict(copy.deepcopy(BASE))
    (state,) = world_states(scenario)
    assert state.obstacles == scenario.obstacles and state.changes == ()
    assert obstacles_at(scenario, 1e3, 10**4) == scenario.obstacles
    assert due_changes(scenario, Applied(), 1e3, 10**4) == ()


def test_obstacle_versions_are_every_polygon_ever_in_force():
    versions = obstacle_versions(SCHEDULED)
    assert names(versions) == ["door", "wall", "door", "plug", "plug", "block"]
    assert versions[3].polygon == Polygon(PLUG) and versions[4].polygon == Polygon(PLUG_BACK)
    assert len(set(versions)) == len(versions)
    every = {o for state in world_states(SCHEDULED) for o in state.obstacles}
    assert every == set(versions)


def test_with_obstacles_is_one_world_as_a_fixed_task():
    state = world_states(SCHEDULED)[-1]
    fixed = with_obstacles(SCHEDULED, state.obstacles)
    assert fixed.changes == () and fixed.obstacles == state.obstacles
    assert fixed.part == SCHEDULED.part and SCHEDULED.changes  # the scenario is not changed


# --- The shipped scenarios ------------------------------------------------------------

CHANGING = sorted((ROOT / "scenarios" / "changing").glob("*.yaml"))


def test_the_changing_scenarios_are_shipped():
    assert {p.stem for p in CHANGING} == {"blocked_corridor", "door_closes", "door_opens"}


@pytest.mark.parametrize("path", CHANGING, ids=[p.stem for p in CHANGING])
def test_each_changing_scenario_keeps_start_and_goal_free_in_every_world(path):
    scenario = load_scenario(path)
    assert scenario.name == path.stem and scenario.changes
    states = world_states(scenario)
    assert len(states) == 2 and states[0].obstacles != states[1].obstacles
    for state in states:
        checker = CollisionChecker(
            scenario.part, [o.polygon for o in state.obstacles], scenario.bounds
        )
        clearance = checker.clearance([scenario.start, scenario.goal])
        assert (clearance >= 0.01).all(), f"{state.describe()}: clearance {clearance}"


def plans(path):
    """The scenario, its two worlds, and the first plan in each."""
    scenario = load_scenario(path)
    states = world_states(scenario)
    results = [Planner(with_obstacles(scenario, s.obstacles)).first_plan() for s in states]
    assert all(r.feasible for r in results), [r.message for r in results]
    return scenario, states, results


def sweeps(scenario, path, polygon) -> bool:
    """Whether the part, moved along ``path``, passes over ``polygon``."""
    dense = densify(path, scenario.part.bounding_radius, 0.002)
    return bool(
        (CollisionChecker(scenario.part, [polygon], scenario.bounds).clearance(dense) < 0).any()
    )


def named(obstacles, name):
    (obstacle,) = (o for o in obstacles if o.name == name)
    return obstacle.polygon


@pytest.mark.parametrize(
    "stem, name, detour",
    [
        ("blocked_corridor", "plug", lambda path: path[:, 1].max() > 0.42),  # over the block
        ("door_closes", "door", lambda path: path[:, 0].max() > 0.44),  # by the far gap
    ],
)
def test_the_way_planned_first_is_blocked_and_another_way_remains(stem, name, detour):
    scenario, (before, after), (first, then) = plans(
        ROOT / "scenarios" / "changing" / f"{stem}.yaml"
    )
    blocker = named(after.obstacles, name)
    assert sweeps(scenario, first.path, blocker)  # the first way runs where it comes
    assert not sweeps(scenario, then.path, blocker) and detour(then.path)
    assert then.length > first.length * 1.2


def test_the_door_that_opens_gives_a_shorter_way_taken_from_part_way_along_the_long_one():
    path = ROOT / "scenarios" / "changing" / "door_opens.yaml"
    scenario, (closed, opened), (first, then) = plans(path)
    door = named(closed.obstacles, "door")
    assert (
        not sweeps(scenario, first.path, door) and first.path[:, 1].max() > 0.44
    )  # round the north
    assert sweeps(scenario, then.path, door)  # through the gap the door left
    assert then.length < first.length * 0.75
    # From 10 cm along the long way (where a part may be when the door goes,
    # a few pushes in), the way through the gap is still the shorter.
    dense = densify(first.path, scenario.part.bounding_radius, 0.002)
    travelled = np.r_[0.0, np.cumsum(np.hypot(*np.diff(dense[:, :2], axis=0).T))]
    k = int(np.searchsorted(travelled, 0.10))
    replan = Planner(with_obstacles(scenario, opened.obstacles)).first_plan(start=dense[k])
    assert replan.feasible and sweeps(scenario, replan.path, door)
    assert replan.translation < travelled[-1] - travelled[k] - 0.1
