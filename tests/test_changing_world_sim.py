"""A world that changes, simulated (issue 14): the scheduled changes are made
in the Drake world (the obstacles' contact and visual roles), the planner
re-plans on the new C-space, a change that would land on the part waits
until the part is clear, and the result says what was made when."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pydrake.geometry import Role

from drake_push.control.context import context_cspace
from drake_push.planning.collision import CollisionChecker
from drake_push.polygon import Polygon
from drake_push.scenario import Obstacle, scenario_from_dict
from drake_push.sim.diagram import make_diagram
from drake_push.sim.episode import run_episode
from drake_push.sim.worlds import Worlds, lands_on, pusher_polygon
from drake_push.world_changes import Applied, obstacles_after

from .conftest import ROOT

WALL = [[0.19, 0.0], [0.21, 0.0], [0.21, 0.15], [0.19, 0.15]]
BEHIND = [[0.03, 0.06], [0.09, 0.06], [0.09, 0.14], [0.03, 0.14]]
#: A 5 cm square pushed 26 cm east on a small table. A box is due over the
#: start at 0.3 s (the part is still there: it must wait), and once two
#: pushes are over a wall rises across the straight way.
TINY = {
    "name": "tiny_changes",
    "bounds": [0.0, 0.0, 0.40, 0.30],
    "object": {"shape": "square_small"},
    "obstacles": [
        {"name": "post", "polygon": [[0.30, 0.26], [0.34, 0.26], [0.34, 0.30], [0.30, 0.30]]}
    ],
    "start": [0.07, 0.10, 0.0],
    "goal": [0.33, 0.10, 0.0],
    "changes": [
        {"at": 0.3, "add": {"name": "behind", "polygon": BEHIND}},
        {"after_pushes": 2, "add": {"name": "wall", "polygon": WALL}},
    ],
}


def proximity_names(handles, context) -> set[str]:
    """Names of the geometries that can touch something, in ``context``."""
    scene_graph = handles.world.scene_graph
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    return {inspector.GetName(g) for g in inspector.GetAllGeometryIds(Role.kProximity)}


def illustrated_names(handles, context) -> set[str]:
    scene_graph = handles.world.scene_graph
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    return {inspector.GetName(g) for g in inspector.GetAllGeometryIds(Role.kIllustration)}


@pytest.fixture(scope="module")
def tiny_run():
    scenario = scenario_from_dict(copy.deepcopy(TINY), "tiny.yaml")
    return scenario, run_episode(scenario, "learned", seed=0)


def test_every_obstacle_version_is_built_and_only_the_first_worlds_touch_anything():
    scenario = scenario_from_dict(copy.deepcopy(TINY), "tiny.yaml")
    handles = make_diagram(scenario, controller="learned")
    context = handles.create_context()
    names = proximity_names(handles, context)
    assert "post::post_0" in names or any(n.endswith("post_0") for n in names)
    assert not any("wall" in n or "behind" in n for n in names)
    # Every version is drawn (a recording must hold them all; the runner
    # hides those not in force).
    assert {"wall_0", "behind_0"} <= illustrated_names(handles, context)
    # Moving the roles to the world with the wall: the wall touches, in
    # this context only.
    worlds = handles.worlds
    with_wall = worlds.index(Applied(timed=0, pushed=1))
    handles.world.set_obstacles(context, worlds.obstacles(0), worlds.obstacles(with_wall))
    assert any("wall" in n for n in proximity_names(handles, context))
    assert not any("wall" in n for n in proximity_names(handles, handles.create_context()))
    handles.world.set_obstacles(context, worlds.obstacles(with_wall), worlds.obstacles(0))
    assert not any("wall" in n for n in proximity_names(handles, context))


def test_a_moved_obstacle_has_one_geometry_per_place_and_one_in_force():
    scenario = scenario_from_dict(
        {**copy.deepcopy(TINY), "changes": [{"at": 0.5, "move": "post", "by": [-0.1, 0.0, 0.0]}]}
    )
    handles = make_diagram(scenario, controller="learned")
    context = handles.create_context()
    every = {o.name for o, _, _ in handles.world.obstacle_geometry}
    assert every == {"post"} and len(handles.world.obstacle_geometry) == 2
    before = {n for n in proximity_names(handles, context) if "post" in n}
    worlds = handles.worlds
    handles.world.set_obstacles(context, worlds.obstacles(0), worlds.obstacles(1))
    after = {n for n in proximity_names(handles, context) if "post" in n}
    assert len(before) == len(after) == 1 and before != after


def test_the_run_makes_each_change_when_due_and_the_blocked_one_when_the_part_is_clear(tiny_run):
    scenario, result = tiny_run
    made = result.world_changes["made"]
    assert [m[2] for m in made] == ["after 2 pushes: add 'wall'", "at 0.3 s: add 'behind'"]
    wall_time, wall_pushes, _ = made[0]
    assert wall_pushes == 2
    # The box over the start waited for the part (and the pusher behind it).
    (due, done, words), = result.world_changes["deferred"]
    assert due == pytest.approx(0.3, abs=0.01) and done > due and words == made[1][2]
    assert result.world_changes["pending"] == []
    # Each change made the planner re-plan on the new world.
    assert result.replans >= 2
    # The final plan is clear of the final world's obstacles.
    checker = CollisionChecker(
        scenario.part, [Polygon(WALL), Polygon(BEHIND)] + [o.polygon for o in scenario.obstacles],
        scenario.bounds,
    )
    assert not checker.path_in_collision(np.array(result.final_plan), max_step=2e-3)


def test_the_new_obstacles_are_physically_there(tiny_run):
    scenario, result = tiny_run
    trajectory = np.array(result.trajectory)
    wall_time = result.world_changes["made"][0][0]
    box_time = result.world_changes["made"][1][0]
    unbounded = (-1.0, -1.0, 1.0, 1.0)
    wall = CollisionChecker(scenario.part, [Polygon(WALL)], unbounded)
    box = CollisionChecker(scenario.part, [Polygon(BEHIND)], unbounded)
    after_wall = trajectory[trajectory[:, 0] > wall_time][:, 1:]
    after_box = trajectory[trajectory[:, 0] > box_time][:, 1:]
    # Hydroelastic contact lets a part sink a millimetre or two into a
    # compliant wall; never through it.
    assert wall.clearance(after_wall).min() > -0.003
    assert box.clearance(after_box).min() > -0.003
    # The part went round the wall (its top is at y = 0.15; the part's half
    # width is 2.5 cm), not through where it stood.
    beside = (after_wall[:, 0] > 0.17) & (after_wall[:, 0] < 0.23)
    assert beside.any() and after_wall[beside, 1].min() > 0.15
    assert result.success


def visible(meshcat, path: str) -> bool | None:
    import msgpack

    packed = meshcat._GetPackedProperty(path, "visible")
    return msgpack.unpackb(packed)["value"] if packed else None


def test_meshcat_shows_only_the_obstacles_in_force(tmp_path):
    from pydrake.geometry import Meshcat

    scenario = scenario_from_dict(copy.deepcopy(TINY), "tiny.yaml")
    meshcat = Meshcat()
    run_episode(scenario, "learned", seed=0, meshcat=meshcat, max_pushes=1)
    assert visible(meshcat, "/drake/visualizer/wall_0") is False
    assert visible(meshcat, "/drake/visualizer/behind_0") is False
    meshcat.Delete()
    html = tmp_path / "run.html"
    result = run_episode(scenario, "learned", seed=0, meshcat=meshcat, html=html, max_pushes=3)
    assert len(result.world_changes["made"]) == 1  # the wall, after 2 pushes
    assert visible(meshcat, "/drake/visualizer/wall_0") is True
    assert visible(meshcat, "/drake/visualizer/behind_0") is False
    assert html.stat().st_size > 0


def test_a_world_without_changes_has_no_world_changes_in_its_result():
    scenario = scenario_from_dict({k: v for k, v in copy.deepcopy(TINY).items() if k != "changes"})
    result = run_episode(scenario, "handcoded", seed=0, max_pushes=2)
    assert result.world_changes == {}
    assert "world_changes" in result.to_dict()


def test_an_obstacle_lands_on_the_part_or_the_pusher_only_when_it_overlaps_them():
    part = Polygon([[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]])
    box = (Obstacle("box", Polygon([[0.1, 0.0], [0.2, 0.0], [0.2, 0.1], [0.1, 0.1]])),)
    low, high = 0.002, 0.05
    assert lands_on(box, part, (0.11, 0.05, 0.0), 0.005, (0.5, 0.5, low), 0.02) == "the part"
    assert lands_on(box, part, (0.05, 0.05, 0.0), 0.005, (0.5, 0.5, low), 0.02) is None
    assert lands_on(box, part, (0.05, 0.05, 0.0), 0.005, (0.097, 0.05, low), 0.02) == "the pusher"
    assert lands_on(box, part, (0.05, 0.05, 0.0), 0.005, (0.097, 0.05, high), 0.02) is None
    assert lands_on(box, part, (0.05, 0.05, 0.0), 0.005, (0.09, 0.05, low), 0.02) is None
    assert lands_on((), part, (0.15, 0.05, 0.0), 0.005, (0.15, 0.05, low), 0.02) is None
    # The pusher's polygon holds its disc.
    disc = pusher_polygon(0.01)
    angles = np.linspace(0, 2 * np.pi, 200)
    assert disc.contains(0.00999 * np.column_stack([np.cos(angles), np.sin(angles)])).all()


def test_worlds_of_equal_obstacles_share_their_parts():
    data = copy.deepcopy(TINY)
    data["changes"] = [
        {"after_pushes": 1, "move": "post", "by": [-0.1, 0.0, 0.0]},
        {"after_pushes": 3, "move": "post", "by": [0.1, 0.0, 0.0]},
    ]
    scenario = scenario_from_dict(data)
    worlds = Worlds(scenario, context_cspace)
    assert len(worlds.states) == 3
    assert worlds.obstacles(0) == worlds.obstacles(2) != worlds.obstacles(1)
    assert worlds.parts(0) is worlds.parts(2) and worlds.parts(1) is not worlds.parts(0)
    assert worlds.context_cspace(2) is worlds.context_cspace(0)
    assert worlds.index(Applied(0, 1)) == 1
    with pytest.raises(ValueError):
        worlds.index(Applied(0, 5))
    with pytest.raises(RuntimeError, match="not prepared"):
        worlds.planner(1)
    planner = worlds.prepare(1, scenario.start)
    assert worlds.planner(1) is planner and worlds.prepare(1, scenario.goal) is planner
    assert tuple(planner.scenario.obstacles) == obstacles_after(scenario, Applied(0, 1))


def test_drake_push_run_simulates_a_changing_world(tmp_path, capsys):
    """`drake-push run` no longer refuses a scenario with changes: the door
    of door_opens goes at 4 s, and the JSON says so."""
    import json

    from drake_push.cli import main

    path = ROOT / "scenarios" / "changing" / "door_opens.yaml"
    out = tmp_path / "run.json"
    code = main(["run", str(path), "--controller", "learned", "--max-sim-time", "4.5",
                 "--json", str(out), "--quiet"])  # fmt: skip
    assert code == 1  # the goal is not reached in 4.5 s; the run is not refused
    data = json.loads(out.read_text())
    (made,) = data["world_changes"]["made"]
    assert made[0] == pytest.approx(4.0, abs=0.01) and made[2] == "at 4 s: remove 'door'"


def test_the_trail_figure_shows_the_obstacles_that_come_and_go_and_each_change():
    """The report's trail of a changing world: the door that goes outlined
    dashed, and the change marked on the true path with its time."""
    from drake_push.evaluation.report import trail_figure

    record = {
        "key": {"scenario": "door_opens", "controller": "context", "seed": 0,
                "scenario_file": str(ROOT / "scenarios" / "changing" / "door_opens.yaml")},
        "success": True, "pushes": 3,
        "trajectory": [[0.0, 0.12, 0.26, 0.0], [4.0, 0.16, 0.3, 0.0], [8.0, 0.3, 0.27, 0.0]],
        "world_changes": {"made": [[4.0, 5, "at 4 s: remove 'door'"]]},
    }  # fmt: skip
    figure = trail_figure(record)
    ax = figure.axes[0]
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["4.0 s: remove 'door'"]
    (star,) = [line for line in ax.lines if line.get_marker() == "*"]
    assert tuple(star.get_xydata()[0]) == (0.16, 0.3)  # where the part was at 4 s
    dashed = [p for p in ax.patches if p.get_linestyle() == "--"]
    door = np.array([[0.33, 0.20], [0.37, 0.20], [0.37, 0.36], [0.33, 0.36]])
    assert any(np.allclose(p.get_xy()[:4], door) for p in dashed)


def test_drake_push_plan_plans_every_world_of_a_changing_scenario(tmp_path, capsys):
    """`drake-push plan` plans the first world, then each world a change
    makes, from the start: door_opens' second world is the shorter way."""
    import json

    from drake_push.cli import main

    out = tmp_path / "plan.json"
    path = ROOT / "scenarios" / "changing" / "door_opens.yaml"
    assert main(["plan", str(path), "--quiet", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "in the world at 4 s, from the start: path found" in printed
    data = json.loads(out.read_text())
    (opened,) = data["worlds"]
    assert opened["world"] == "at 4 s" and opened["obstacles"] == ["wall_south", "wall_north"]
    assert opened["feasible"] and opened["length"] < 0.75 * data["length"]
