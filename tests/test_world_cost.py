"""The cheaper world (``docs/benchmarks.md``, "The world's cost"): the
support feet by point contact, the feet kept off everything but the table,
the pusher closing in at its own speed, and one push per contact situation
at the default world against the fine reference (hydroelastic feet, 2 ms).
Not timed: ``benchmarks/bench_world_cost.py`` measures the cost.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from drake_push.control.actions import Action
from drake_push.control.pusher_path import PusherPathSettings, plan_pusher_path
from drake_push.control.records import PushCommand
from drake_push.mechanics.supports import sample_feet
from drake_push.planning.collision import CollisionChecker
from drake_push.scenario import ScenarioError, load_scenario
from drake_push.sim.trials import TrialWorld
from drake_push.sim.world import FOOT_SINK, add_world, foot_stiffness

from .conftest import ROOT

SCENARIOS = ROOT / "scenarios"


def world_of(scenario, sets: int = 1):
    builder = DiagramBuilder()
    feet = [sample_feet(scenario.part, 0, j) for j in range(sets)]
    world = add_world(builder, scenario, feet)
    return world, builder.Build()


def contacts_at_rest(scenario, seconds: float = 0.2):
    """The part left on its feet for ``seconds``: the names of the point
    pairs and of the hydroelastic pairs in contact at the end, the normal
    forces of the point pairs, and the part's height above the table."""
    from pydrake.systems.analysis import Simulator

    world, diagram = world_of(scenario)
    context = diagram.CreateDefaultContext()
    plant = world.plant
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(plant_context, world.part_body, world.start_transform(scenario.start))
    Simulator(diagram, context).AdvanceTo(seconds)
    results = plant.get_contact_results_output_port().Eval(plant_context)
    inspector = plant.get_geometry_query_input_port().Eval(plant_context).inspector()
    points, forces = [], []
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        pair = info.point_pair()
        points.append(frozenset(inspector.GetName(g) for g in (pair.id_A, pair.id_B)))
        forces.append(abs(info.contact_force()[2]))
    surfaces = []
    for i in range(results.num_hydroelastic_contacts()):
        surface = results.hydroelastic_contact_info(i).contact_surface()
        surfaces.append(frozenset(inspector.GetName(g) for g in (surface.id_M(), surface.id_N())))
    height = plant.EvalBodyPoseInWorld(plant_context, world.part_body).translation()[2]
    return world, points, surfaces, np.array(forces), height


def test_point_feet_are_the_only_point_contacts_and_carry_the_part():
    scenario = load_scenario(
        SCENARIOS / "l_shape_free_a.yaml", overrides=["physics.foot_contact=point"]
    )
    assert scenario.physics.plant_config["contact_model"] == "hydroelastic_with_fallback"
    world, points, surfaces, forces, height = contacts_at_rest(scenario)
    assert sorted(sorted(p) for p in points) == [[f"part::foot_{k}", "table"] for k in range(3)]
    assert surfaces == []  # the part's sides stand clear of the table
    weight = scenario.object.mass * 9.81
    assert forces.sum() == pytest.approx(weight, rel=0.01)
    # Each foot sinks about FOOT_SINK under its share of the weight.
    assert foot_stiffness(scenario) == pytest.approx(weight / 3 / FOOT_SINK)
    assert world.part_z - height == pytest.approx(FOOT_SINK, rel=0.5)


def test_hydroelastic_feet_stay_strictly_hydroelastic():
    scenario = load_scenario(
        SCENARIOS / "l_shape_free_a.yaml", overrides=["physics.foot_contact=hydroelastic"]
    )
    assert scenario.physics.plant_config["contact_model"] == "hydroelastic"
    _, points, surfaces, _, _ = contacts_at_rest(scenario)
    assert points == []
    assert sorted(sorted(p) for p in surfaces) == [[f"part::foot_{k}", "table"] for k in range(3)]


def test_point_feet_under_strict_hydroelastic_contact_are_refused_in_one_line():
    with pytest.raises(ScenarioError) as error:
        load_scenario(
            SCENARIOS / "l_shape_free_a.yaml",
            overrides=["physics.foot_contact=point", "physics.plant.contact_model=hydroelastic"],
        )
    message = str(error.value)
    assert "physics.plant.contact_model" in message and "\n" not in message


def test_a_file_asking_for_strict_hydroelastic_contact_keeps_hydroelastic_feet():
    """Files written when strict hydroelastic was the default, and said so,
    still load, and get the world they asked for."""
    scenario = load_scenario(
        SCENARIOS / "l_shape_free_a.yaml", overrides=["physics.plant.contact_model=hydroelastic"]
    )
    assert scenario.physics.foot_contact == "hydroelastic" and not scenario.physics.point_feet
    assert scenario.physics.plant_config["contact_model"] == "hydroelastic"
    plain = load_scenario(SCENARIOS / "l_shape_free_a.yaml")
    assert plain.physics.point_feet
    assert plain.physics.plant_config["contact_model"] == "hydroelastic_with_fallback"


@pytest.mark.parametrize("value", ["points", "", 3])
def test_an_unknown_foot_contact_is_refused_naming_the_key(value):
    with pytest.raises(ScenarioError, match=r"physics\.foot_contact"):
        load_scenario(SCENARIOS / "l_shape_free_a.yaml", overrides=[f"physics.foot_contact={value!r}"])


@pytest.mark.parametrize("foot_contact", ["point", "hydroelastic"])
def test_the_feet_never_meet_walls_obstacles_or_the_pusher_even_after_role_changes(foot_contact):
    """A foot drawn near the part's edge pokes out of its side; it must
    not meet a slot's mouth or the pusher first. Role changes in a context
    drop filters, so they are declared again."""
    scenario = load_scenario(
        SCENARIOS / "peg_in_hole_seated.yaml", overrides=[f"physics.foot_contact={foot_contact}"]
    )
    world, diagram = world_of(scenario, sets=3)
    context = diagram.CreateDefaultContext()
    assert len(world.walls) == 4 + sum(len(o.polygon.convex_pieces) for o in scenario.obstacles) + 1

    def filtered(foot_set: int) -> bool:
        query = world.scene_graph.get_query_output_port().Eval(
            world.scene_graph.GetMyContextFromRoot(context)
        )
        inspector = query.inspector()
        return all(
            inspector.CollisionFiltered(foot, wall)
            for foot in world.foot_collision_ids[foot_set]
            for wall in world.walls
        )

    assert filtered(0)
    world.set_active_feet(context, 1, 0)
    assert filtered(1)
    world.set_active_feet(context, 0, 1)
    assert filtered(0)
    obstacles = list(scenario.obstacles)
    world.set_obstacles(context, obstacles, obstacles[1:])
    world.set_obstacles(context, obstacles[1:], obstacles)
    assert filtered(0)


def path_settings(approach_speed=None) -> PusherPathSettings:
    scenario = load_scenario(SCENARIOS / "l_shape_free_a.yaml")
    return PusherPathSettings(
        part=scenario.part, obstacles=(), bounds=scenario.bounds, pusher_radius=0.005,
        push_height=0.002, lift_height=0.05, push_speed=0.05, travel_speed=0.3,
        direction_noise=0.0, sensing_margin=0.012, approach_speed=approach_speed,
    )  # fmt: skip


def test_the_pusher_closes_in_at_the_approach_speed_then_pushes_at_the_push_speed():
    action = Action(0.0, -0.02833333, 0.0, 0.02)
    command = PushCommand(action, (0.1, 0.1, 0.0))
    here = (0.1, 0.0, 0.002)
    slow, _ = plan_pusher_path(path_settings(), command, here, seed=0)
    fast, _ = plan_pusher_path(path_settings(0.15), command, here, seed=0)
    same, _ = plan_pusher_path(path_settings(0.05), command, here, seed=0)
    assert same == slow  # an approach speed equal to the push speed changes nothing
    # The fast path has one more corner: the estimated contact.
    assert len(fast) == len(slow) + 1
    touch = np.array([0.1, 0.1 - 0.02833333 - 0.005])
    corner = np.array(fast[-4][1:3])
    np.testing.assert_allclose(corner, touch, atol=1e-6)
    closing = np.linalg.norm(np.array(fast[-4][1:3]) - np.array(fast[-5][1:3]))
    assert fast[-4][0] - fast[-5][0] == pytest.approx(closing / 0.15)
    assert fast[-3][0] - fast[-4][0] == pytest.approx(0.02 / 0.05)
    # The whole path is shorter by the closing stretch's time saved.
    saved = closing / 0.05 - closing / 0.15
    assert slow[-1][0] - fast[-1][0] == pytest.approx(saved)
    assert saved > 0.1


# --- convergence: one contact push per situation against the reference ------

def against(scenario_name: str, pose, direction, gap: float = 0.001) -> tuple:
    """``pose`` moved along ``direction`` until it is ``gap`` from an
    obstacle or rim (bisection on the planner's clearance)."""
    checker = CollisionChecker.from_scenario(load_scenario(SCENARIOS / f"{scenario_name}.yaml"))
    pose, u = np.asarray(pose, dtype=np.float64), np.asarray(direction, dtype=np.float64)
    u = np.array([*(u / np.linalg.norm(u)), 0.0])
    low, high = 0.0, 0.2
    for _ in range(50):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if checker.clearance(pose + middle * u)[0] >= gap else (low, middle)
    return tuple(pose + low * u)


#: (scenario, pose, contact point (part frame), push (part frame)): one push
#: of each situation of benchmarks/bench_world_cost.py.
SITUATIONS = {
    "free": ("l_shape_free_a", (0.1, 0.1, 0.3), (0.05, -0.02833333), (0.0, 0.02)),
    "wall_slide": ("wall_slide", ("wall_slide", (0.2, 0.26, 0.0), (0, 1)), (-0.05, 0.0125), (0.02, 0.0)),
    "gap_turn": ("gap_turn", (0.23, 0.22811358314310812, 0.4), (0.0375, -0.025), (0.0, 0.02)),
    "slot": ("peg_in_hole_seated", (0.25, 0.33, 0.0), (0.0, -0.04), (0.0, 0.02)),
    "corner": ("corner_trap", ("corner_trap", (0.33, 0.33, 0.12), (1, 1)), (-0.045, 0.0),
               (0.02 * np.cos(np.radians(20)), 0.02 * np.sin(np.radians(20)))),
}  # fmt: skip


def trial_push(name: str, overrides: list[str], step: float, sample: int) -> np.ndarray:
    scenario_name, pose, point, vector = SITUATIONS[name]
    scenario = load_scenario(SCENARIOS / f"{scenario_name}.yaml", overrides=overrides)
    scenario = dataclasses.replace(
        scenario, context=dataclasses.replace(scenario.context, trial_time_step=step)
    )
    if isinstance(pose[0], str):
        pose = against(*pose)
    world = TrialWorld(scenario, samples=sample + 1, seed=0)
    try:
        return world.push(np.asarray(pose), np.array(point), np.array(vector), sample)
    finally:
        world.close()


#: Per situation, the spread (std, mm and deg) that an episode's noise
#: (feet, +/-10 deg push direction, 1 cm sensing) gives its pushes at the
#: reference (bench_world_cost.py, "sensed"), floored at 2.5 mm and 1.5 deg.
SPREAD = {
    "free": (3.56, 4.31),
    "wall_slide": (2.5, 1.5),
    "gap_turn": (2.5, 8.0),
    "slot": (4.64, 1.97),
    "corner": (2.5, 1.5),
}


@pytest.mark.parametrize("name", list(SITUATIONS))
def test_a_contact_push_in_the_default_world_matches_the_fine_reference(name):
    """The default world (its feet, its trial step) against hydroelastic
    feet at 2 ms, the same push and feet set: within the spread an
    episode's noise gives these pushes (:data:`SPREAD`); the benchmark's
    tables hold the full comparison."""
    default = load_scenario(SCENARIOS / f"{SITUATIONS[name][0]}.yaml")
    step = default.context.trial_time_step
    got = trial_push(name, [], step, sample=1)
    reference = trial_push(name, ["physics.foot_contact=hydroelastic"], 0.002, sample=1)
    moved = np.hypot(*reference[:2])
    assert moved > 1e-3 or abs(reference[2]) > np.radians(1), f"{name}: the push did nothing"
    millimetres, degrees = SPREAD[name]
    assert 1e3 * np.hypot(*(got[:2] - reference[:2])) < millimetres
    assert abs(np.degrees(got[2] - reference[2])) < degrees


# --- The stop rules stop where they did --------------------------------------

#: Episodes recorded before this issue (``tests/data/episodes.json`` as it was
#: at 8c45f01): a stuck state's stop (``trapped`` after 36 pushes) and the
#: budget's (``max_sim_time`` after 11 pushes).
BEFORE = json.loads((ROOT / "tests" / "data" / "stops_8c45f01.json").read_text())["episodes"]


@pytest.mark.parametrize("key", sorted(BEFORE))
def test_the_stop_rules_stop_where_they_did_in_the_world_they_were_recorded_in(key, monkeypatch):
    """The sensor, the monitor and the planner now skip their idle ticks
    (``EventStatus.DidNothing``). In the world the episodes were recorded
    in (hydroelastic feet, 5 ms, the feet free to meet walls) every stop
    falls at the same push, on the same trajectory bit for bit."""
    from drake_push.sim.episode import run_episode
    from drake_push.sim.world import World

    from .golden import SHORT_RUN, summary

    monkeypatch.setattr(World, "filter_feet", lambda self, root_context=None: None)
    name, controller = key.rsplit("-", 1)
    scenario = load_scenario(
        SCENARIOS / f"{name}.yaml",
        overrides=["physics.foot_contact=hydroelastic", "physics.plant.time_step=0.005"],
    )
    got = summary(run_episode(scenario, controller, 0, max_sim_time=SHORT_RUN))
    recorded = BEFORE[key]
    assert (got["stop_reason"], got["pushes"]) == (recorded["stop_reason"], recorded["pushes"])
    for field in ("replans", "skips", "blocked_pushes", "traps_met", "limit_cycles"):
        assert got[field] == recorded[field], field
    np.testing.assert_array_equal(got["trajectory"], recorded["trajectory"])
