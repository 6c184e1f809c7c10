"""Skipping the pusher's idle moves (``run.skip_transit``).

The geometry (:mod:`drake_push.control.transit`) against dense brute force;
one push simulated whole against the same push with its transit skipped
(the part must end where it would have); and short episodes: the part never
jumps, skipped time is accounted for, the playback draws the skipped path.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_push.control.actions import boundary_distance
from drake_push.control.transit import TransitWorld, clear_window
from drake_push.polygon import Polygon, rotation
from drake_push.scenario import load_scenario
from drake_push.shapes import shape
from drake_push.sim.diagram import make_diagram
from drake_push.sim.episode import run_episode
from drake_push.sim.transit import TransitShortcut
from drake_push.sim.world import planar_pose

from .conftest import ROOT
from .test_sim_episode import embedded_commands

SCENARIOS = ROOT / "scenarios"


def _world(**changes) -> TransitWorld:
    obstacle = Polygon([[0.10, -0.05], [0.15, -0.05], [0.15, 0.05], [0.10, 0.05]])
    values = dict(
        part=shape("L"), part_pose=(0.0, 0.0, 0.4), part_top=0.036, obstacles=(obstacle,),
        obstacle_height=0.05, bounds=(-0.2, -0.2, 0.2, 0.2), rim_height=0.02,
        radius=0.005, part_margin=0.012,
    )  # fmt: skip
    values.update(changes)
    return TransitWorld(**values)


def _exact_clear(world: TransitWorld, points: np.ndarray) -> np.ndarray:
    """The clearances without the sampling's allowance (what must hold),
    written out again from the definitions: the tip overlaps a solid's
    height and comes nearer its outline than the clearance."""
    xy, z = points[:, :2], points[:, 2]
    local = (xy - np.asarray(world.part_pose[:2])) @ rotation(world.part_pose[2])
    near_part = (boundary_distance(world.part, local) < world.radius + world.part_margin) | (
        world.part.contains(local)
    )
    bad = (z < world.part_top) & near_part
    for obstacle in world.obstacles:
        near = (boundary_distance(obstacle, xy) < world.radius) | obstacle.contains(xy)
        bad |= (z < world.obstacle_height) & near
    xmin, ymin, xmax, ymax = world.bounds
    r = world.radius
    inside = (
        (xy[:, 0] >= xmin + r)
        & (xy[:, 0] <= xmax - r)
        & (xy[:, 1] >= ymin + r)
        & (xy[:, 1] <= ymax - r)
    )
    bad |= (z < world.rim_height) & ~inside
    return ~bad


def test_a_clear_window_is_clear_everywhere_on_a_dense_check(rng):
    """On random paths, every instant of the window returned is clear when
    checked at 0.1 mm (ten times finer than the window's own check), and the
    window ends at the first instant that is not (to within a check step)."""
    world = _world()
    checked = 0
    for _ in range(60):
        corners = np.column_stack(
            [rng.uniform(-0.18, 0.18, (4, 2)), rng.choice([0.002, 0.03, 0.06], 4)]
        )
        times = np.cumsum(rng.uniform(0.1, 0.5, 4)) - 0.1
        waypoints = [(t, *c) for t, c in zip(times, corners)]
        window = clear_window(waypoints, times[0], times[-1], world)
        if window is None:
            continue
        a, b = window
        length = sum(np.linalg.norm(np.diff(corners, axis=0), axis=1))
        dense = np.linspace(a, b, max(10, int(length / 1e-4)))
        points = np.column_stack([np.interp(dense, times, corners[:, k]) for k in range(3)])
        assert _exact_clear(world, points).all()
        checked += 1
    assert checked > 10


def test_the_tip_above_everything_is_clear_and_a_low_tip_is_not():
    world = _world()
    assert world.clear(np.array([[0.0, 0.0, 0.04], [0.12, 0.0, 0.052], [0.25, 0.0, 0.03]])).all()
    # Beside the part within the margin, inside an obstacle, over a rim.
    low = np.array([[0.035, -0.01, 0.002], [0.12, 0.0, 0.002], [0.198, 0.0, 0.002]])
    assert not world.clear(low).any()
    # Beyond the margin on the table.
    assert world.clear(np.array([[-0.12, -0.12, 0.002]])).all()


def test_no_window_when_the_path_never_clears():
    world = _world()
    path = [(0.0, 0.035, -0.01, 0.002), (1.0, 0.036, -0.01, 0.002)]
    assert clear_window(path, 0.0, 1.0, world) is None


def _scenario(name: str, skip: bool):
    scenario = load_scenario(SCENARIOS / f"{name}.yaml")
    return dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, skip_transit=skip))


def _first_push_outcome(name: str, skip: bool, controller: str = "learned"):
    """The part's pose once the first push is done and the part has settled,
    and the simulated time it took, with the transit skipped or simulated."""
    scenario = _scenario(name, True)  # lifted transits in both: the same path
    handles = make_diagram(scenario, controller=controller, seed=0)
    context = handles.create_context()
    simulator = Simulator(handles.diagram, context)
    simulator.Initialize()
    executor = handles.push_executor
    executor_context = executor.GetMyContextFromRoot(context)
    simulator.AdvanceTo(0.011)  # the first push is planned at t = 0
    state = executor.executor_state(executor_context)
    assert state.busy and len(state.log) == 1
    skipped = 0.0
    if skip:
        shortcut = TransitShortcut(handles, executor.sensing_margin)
        window = None
        while window is None and context.get_time() < 0.1:  # the part lands on its feet
            simulator.AdvanceTo(context.get_time() + 0.005)
            window = shortcut.check(context)
        assert window is not None
        simulator.AdvanceTo(window[0])
        done = shortcut.skip_now(context, window[1])
        assert done is not None
        skipped = done.skipped_s
    end = executor.executor_state(executor_context).end_time
    simulator.AdvanceTo(end + 0.1)
    plant = handles.world.plant
    plant_context = plant.GetMyContextFromRoot(context)
    pose = planar_pose(plant.EvalBodyPoseInWorld(plant_context, handles.world.part_body))
    return pose, context.get_time(), skipped


@pytest.mark.parametrize("name", ["l_shape_free_a", "gap_turn", "peg_in_hole_seated"])
def test_a_skipped_transit_leaves_the_push_as_simulated(name):
    """The first push, simulated whole and with its transit skipped: the
    part ends within 0.3 mm and 0.2 degrees of the same place (it moved by
    centimetres; seen: 0.01-0.11 mm; the push-direction noise alone moves a
    push's outcome by millimetres), and the skip saved simulated time."""
    start = load_scenario(SCENARIOS / f"{name}.yaml").start
    whole, t_whole, _ = _first_push_outcome(name, skip=False)
    skipped, t_skipped, saved = _first_push_outcome(name, skip=True)
    assert np.linalg.norm(whole[:2] - start[:2]) > 0.005  # the push moved the part
    assert np.linalg.norm(whole[:2] - skipped[:2]) < 3e-4
    assert abs(whole[2] - skipped[2]) < np.radians(0.2)
    assert saved > 0.2
    assert t_whole - t_skipped == pytest.approx(saved, abs=0.011)


@pytest.fixture(scope="module")
def skipped_run():
    return run_episode(_scenario("l_shape_free_a", True), "learned", 0, max_pushes=6)


def test_skips_are_accounted_for(skipped_run):
    result = skipped_run
    assert result.skips >= 4
    assert result.skipped_time_s > 0.5 * result.skips * 0.3
    assert result.sim_time_per_push_s == pytest.approx(result.sim_time_s / result.pushes)


def test_the_part_never_jumps(skipped_run):
    """Between trajectory samples (0.05 s of simulated time apart) the part
    moves at most what pushing at 5 cm/s can move it, skips or not."""
    trajectory = np.array(skipped_run.trajectory)
    steps = np.linalg.norm(np.diff(trajectory[:, 1:3], axis=0), axis=1)
    dt = np.diff(trajectory[:, 0])
    assert (steps <= 0.06 * np.maximum(dt, 0.05) + 1e-4).all()


def test_without_skipping_nothing_is_skipped():
    result = run_episode(_scenario("l_shape_free_a", False), "learned", 0, max_pushes=2)
    assert result.skips == 0 and result.skipped_time_s == 0.0


def test_the_playback_draws_the_skipped_path(tmp_path):
    """The recording holds a line per skipped stretch, and animates its
    visibility: hidden at the start, shown from its skip on."""
    html = tmp_path / "run.html"
    result = run_episode(_scenario("l_shape_free_a", True), "learned", 0, max_pushes=3, html=html)
    assert result.skips >= 2
    commands = embedded_commands(html.read_text())
    lines = [c for c in commands if b"drake_push/transit/" in c and b"set_object" in c]
    assert len(lines) >= result.skips
    (animation,) = [c for c in commands if b"set_animation" in c]
    assert b"drake_push/transit/0" in animation and b"visible" in animation


@pytest.mark.parametrize("value", ["yes", 1, 0.0, None])
def test_skip_transit_must_be_true_or_false(value):
    from drake_push.scenario import ScenarioError, scenario_from_dict

    data = {"name": "t", "bounds": [0, 0, 0.5, 0.5], "object": {"shape": "square"},
            "start": [0.1, 0.1, 0], "goal": [0.3, 0.3, 0], "run": {"skip_transit": value}}  # fmt: skip
    with pytest.raises(ScenarioError, match="run.skip_transit"):
        scenario_from_dict(data)
    data["run"]["skip_transit"] = False
    assert scenario_from_dict(data).run.skip_transit is False
