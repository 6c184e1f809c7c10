"""The Drake systems, wired and alone: the diagram's subsystems and
connections, then each LeafSystem with fixed inputs (context sensor,
planner, switching controller, push executor) against the pure functions
it is built on."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from shapely.geometry import LineString
from shapely.geometry import Point as ShapelyPoint
from shapely.geometry import Polygon as ShapelyPolygon

from drake_push.angles import align_angle, wrap_angle
from drake_push.control.actions import Action, generate_actions
from drake_push.control.factory import make_controller
from drake_push.control.pusher_path import APPROACH, MAX_APPROACH, PusherPathSettings, interpolate
from drake_push.control.records import ExecutorState, PlanState, PushCommand
from drake_push.planning.cspace import Grid
from drake_push.planning.planner import Planner
from drake_push.planning.types import Segment
from drake_push.polygon import Polygon, rotation
from drake_push.scenario import load_scenario
from drake_push.shapes import SHAPES
from drake_push.sim.context_sensor import ContextSensor, context_code, local_context
from drake_push.sim.diagram import make_diagram
from drake_push.sim.planner_system import PlannerSystem
from drake_push.sim.push_executor import PushExecutor
from drake_push.sim.switching_controller import SwitchingController

from .conftest import ROOT

SCENARIOS = ROOT / "scenarios"
L_PART = SHAPES["L"]

# --- The diagram -------------------------------------------------------------


@pytest.fixture(scope="module")
def corridor():
    return make_diagram(
        load_scenario(SCENARIOS / "corridor_turns.yaml"), controller="handcoded", seed=0
    )


def connections(diagram) -> set[tuple[str, str, str, str]]:
    """``(source system, output port, sink system, input port)`` names."""
    out = set()
    for (sink, input_index), (source, output_index) in diagram.connection_map().items():
        out.add(
            (
                source.get_name(),
                source.get_output_port(output_index).get_name(),
                sink.get_name(),
                sink.get_input_port(input_index).get_name(),
            )
        )
    return out


def test_the_diagram_has_the_named_subsystems(corridor):
    names = {s.get_name() for s in corridor.diagram.GetSystems()}
    assert names == {
        "plant",
        "scene_graph",
        "planner",
        "context_sensor",
        "switching_controller",
        "push_executor",
        "episode_monitor",
        "world_schedule",
    }
    assert corridor.planner_system.get_name() == "planner"
    assert corridor.context_sensor.get_name() == "context_sensor"
    assert corridor.switching_controller.get_name() == "switching_controller"
    assert corridor.push_executor.get_name() == "push_executor"


def test_the_diagram_is_wired_as_its_docstring_draws(corridor):
    plant = corridor.world.plant
    desired = plant.get_desired_state_input_port(corridor.world.pusher).get_name()
    wires = connections(corridor.diagram)
    ours = {w for w in wires if {w[0], w[2]} - {"plant", "scene_graph"}}
    assert ours == {
        ("plant", "body_poses", "context_sensor", "body_poses"),
        ("context_sensor", "estimated_pose", "planner", "estimated_pose"),
        ("context_sensor", "estimated_pose", "switching_controller", "estimated_pose"),
        ("context_sensor", "context", "switching_controller", "context"),
        ("planner", "segment", "switching_controller", "segment"),
        ("switching_controller", "push_command", "push_executor", "push_command"),
        ("push_executor", "pusher_desired_state", "plant", desired),
        ("plant", "body_poses", "episode_monitor", "body_poses"),
        ("push_executor", "executor_state", "episode_monitor", "executor_state"),
        ("episode_monitor", "avoid_cells", "planner", "avoid_cells"),
        # The tilt guard reads the part's pose; the monitor records the estimate.
        ("plant", "body_poses", "push_executor", "body_poses"),
        ("context_sensor", "estimated_pose", "episode_monitor", "estimated_pose"),
        # Which world the run is in (one here: the scenario has no changes).
        *(
            ("world_schedule", "world", name, "world")
            for name in ("context_sensor", "planner", "push_executor", "switching_controller",
                         "episode_monitor")
        ),
    }
    # The desired-state port is the pusher instance's, not the part's.
    assert desired.startswith("pusher")


def test_connected_inputs_see_their_sources_values(corridor):
    """Evaluated in a live context, each input equals its source's output."""
    diagram = corridor.diagram
    context = corridor.create_context()
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    sensor, planner = corridor.context_sensor, corridor.planner_system
    controller, executor = corridor.switching_controller, corridor.push_executor
    plant = corridor.world.plant

    def sub(system):
        return system.GetMyContextFromRoot(context)

    estimate = sensor.estimated_pose_output.Eval(sub(sensor))
    np.testing.assert_array_equal(planner.estimated_pose_input.Eval(sub(planner)), estimate)
    np.testing.assert_array_equal(controller.estimated_pose_input.Eval(sub(controller)), estimate)
    np.testing.assert_array_equal(
        controller.context_input.Eval(sub(controller)), sensor.context_output.Eval(sub(sensor))
    )
    assert controller.segment_input.Eval(sub(controller)) == planner.segment_output.Eval(
        sub(planner)
    )
    assert executor.push_command_input.Eval(sub(executor)) == controller.push_command_output.Eval(
        sub(controller)
    )
    np.testing.assert_array_equal(
        plant.get_desired_state_input_port(corridor.world.pusher).Eval(sub(plant)),
        executor.pusher_desired_state_output.Eval(sub(executor)),
    )
    # The sensor reads the part's body pose: its true pose is the plant's.
    X = plant.EvalBodyPoseInWorld(sub(plant), corridor.world.part_body)
    np.testing.assert_allclose(
        sensor.true_pose_output.Eval(sub(sensor))[:2], X.translation()[:2], atol=1e-15
    )


# --- Context sensor ------------------------------------------------------------

GRID = Grid(x0=0.0, y0=0.0, theta0=0.0, cell_size=0.01, shape=(5, 5, 8))
NEIGHBOURS = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]


def cell_pose(i: int, j: int, k: int, jitter=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A pose in cell (i, j, k), ``jitter`` cells (and slices) off its centre."""
    step = np.array([GRID.cell_size, GRID.cell_size, GRID.dtheta])
    return GRID.centre((i, j, k)) + np.asarray(jitter) * step


def test_a_free_neighbourhood_gives_an_empty_context():
    free = np.ones(GRID.shape, bool)
    bits = local_context(free, GRID, cell_pose(2, 2, 3))
    np.testing.assert_array_equal(bits, np.zeros(6))
    assert context_code(bits) == 0


@pytest.mark.parametrize("bit", range(6), ids=["+x", "-x", "+y", "-y", "+theta", "-theta"])
def test_a_blocked_neighbour_sets_its_own_bit(bit):
    free = np.ones(GRID.shape, bool)
    di, dj, dk = NEIGHBOURS[bit]
    free[2 + di, 2 + dj, 3 + dk] = False
    # Anywhere inside the cell (up to 0.45 of a cell off its centre) counts.
    for jitter in [(0, 0, 0), (0.45, -0.45, 0.45), (-0.3, 0.2, -0.45)]:
        pose = cell_pose(2, 2, 3, jitter)
        bits = local_context(free, GRID, pose)
        expected = np.zeros(6)
        expected[bit] = 1
        np.testing.assert_array_equal(bits, expected)
        assert context_code(bits) == 1 << bit
    # The cell itself blocked, or a diagonal cell, is not in the context.
    free = np.ones(GRID.shape, bool)
    free[2, 2, 3] = free[3, 3, 3] = free[1, 1, 4] = False
    assert context_code(local_context(free, GRID, cell_pose(2, 2, 3))) == 0


@pytest.mark.parametrize(
    "cell, code",
    [
        ((4, 2, 0), 0b000001),  # +x off the table
        ((0, 2, 0), 0b000010),  # -x
        ((2, 4, 0), 0b000100),  # +y
        ((2, 0, 0), 0b001000),  # -y
        ((0, 0, 5), 0b001010),  # a corner: -x and -y
        ((4, 4, 5), 0b000101),
    ],
)
def test_neighbours_off_the_table_count_as_blocked(cell, code):
    free = np.ones(GRID.shape, bool)
    assert context_code(local_context(free, GRID, cell_pose(*cell))) == code


@pytest.mark.parametrize(
    "k, blocked_k, bit",
    [(0, 7, 5), (7, 0, 4), (0, 1, 4), (7, 6, 5)],
    ids=["below_0_is_7", "above_7_is_0", "inside_up", "inside_down"],
)
def test_theta_wraps_round(k, blocked_k, bit):
    free = np.ones(GRID.shape, bool)
    free[2, 2, blocked_k] = False
    for turns in (-2, 0, 1, 3):
        pose = cell_pose(2, 2, k)
        pose[2] += turns * 2 * np.pi
        assert context_code(local_context(free, GRID, pose)) == 1 << bit


def test_the_context_is_that_of_the_grids_own_cell():
    grid = Grid(x0=0.0, y0=0.0, theta0=0.0, cell_size=0.5, shape=(6, 3, 8))
    free = np.ones(grid.shape, bool)
    free[4, 1, 0] = False  # +x of cell (3, 1, 0)
    pose = np.array([1.25, 0.5, 0.0])  # x half-way between cells 2 and 3, exactly
    assert grid.cell_of(pose) == (3, 1, 0)
    assert context_code(local_context(free, grid, pose)) == 0b000001


def make_sensor(seed=11, position_noise=0.01, angle_noise=0.05, free=None, pose=None):
    free = np.ones(GRID.shape, bool) if free is None else free
    sensor = ContextSensor(1, free, GRID, seed, position_noise, angle_noise, period=0.05)
    context = sensor.CreateDefaultContext()
    pose = np.array([0.02, 0.021, 2.9]) if pose is None else pose
    X = RigidTransform(RollPitchYaw(0.0, 0.0, pose[2]), [pose[0], pose[1], 0.003])
    sensor.body_poses_input.FixValue(context, [RigidTransform(), X])
    return sensor, context, pose


def estimates(seed: int, samples: int = 100, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    sensor, context, pose = make_sensor(seed, **kwargs)
    simulator = Simulator(sensor, context)
    simulator.Initialize()
    out = []
    for n in range(samples):
        simulator.AdvanceTo(0.05 * n + 0.01)
        out.append(sensor.estimated_pose_output.Eval(context).copy())
    return np.array(out), pose


def test_estimates_lie_within_the_noise_bounds_and_fill_the_disc():
    position_noise, angle_noise = 0.01, 0.05
    e, pose = estimates(11, 100, position_noise=position_noise, angle_noise=angle_noise)
    r = np.linalg.norm(e[:, :2] - pose[:2], axis=1)
    assert r.max() <= position_noise * (1 + 1e-12)
    # Uniform in the disc: E[r^2] = R^2 / 2 (100 draws: sigma ~ 0.03 R^2).
    assert np.mean(r**2) / position_noise**2 == pytest.approx(0.5, abs=0.1)
    assert np.abs(e[:, 2] - pose[2]).max() <= angle_noise * (1 + 1e-12)
    assert np.abs(e[:, 2] - pose[2]).max() > 0.8 * angle_noise
    assert len(np.unique(e[:, 0])) == 100  # a fresh draw every period


def test_estimates_are_reproducible_from_the_seed():
    first, _ = estimates(11, 20)
    again, _ = estimates(11, 20)
    other, _ = estimates(12, 20)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).min() > 0


def test_the_estimate_is_the_documented_function_of_seed_and_sample():
    """``default_rng([seed, 2, sample])``: radius R sqrt(u), a uniform
    bearing, an angle error uniform in [-angle_noise, angle_noise]."""
    sensor, context, pose = make_sensor(5, 0.01, 0.05)
    simulator = Simulator(sensor, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.3)
    state = context.get_discrete_state_vector().value()
    sample = int(state[3]) - 1  # the index of the last draw
    rng = np.random.default_rng([5, 2, sample])
    radius, bearing = 0.01 * np.sqrt(rng.random()), rng.uniform(-np.pi, np.pi)
    expected = pose + [
        radius * np.cos(bearing),
        radius * np.sin(bearing),
        0.05 * rng.uniform(-1, 1),
    ]
    np.testing.assert_allclose(sensor.estimated_pose_output.Eval(context), expected, atol=1e-15)


def test_true_pose_wraps_and_context_follows_the_estimate():
    free = np.ones(GRID.shape, bool)
    free[3, 2, :] = False  # everything on +x of cell (2, 2) blocked
    pose = np.array([0.02, 0.02, 2 * np.pi + 0.1])
    sensor, context, _ = make_sensor(3, position_noise=0.004, angle_noise=0.0, free=free, pose=pose)
    Simulator(sensor, context).Initialize()
    np.testing.assert_allclose(sensor.true_pose_output.Eval(context), [0.02, 0.02, 0.1], atol=1e-12)
    estimate = sensor.estimated_pose_output.Eval(context)
    bits = sensor.context_output.Eval(context)
    np.testing.assert_array_equal(bits, local_context(free, GRID, estimate))
    # Within 4 mm of the centre of cell (2, 2) the estimate stays in it.
    np.testing.assert_array_equal(bits, [1, 0, 0, 0, 0, 0])


# --- Planner system ------------------------------------------------------------


@pytest.fixture(scope="module")
def corridor_planner():
    planner = Planner(load_scenario(SCENARIOS / "corridor_turns.yaml"))
    result = planner.first_plan()
    planner.active.complete()
    assert result.feasible and len(result.segments) >= 4
    return planner, result.segments


@pytest.fixture(scope="module")
def free_planner():
    planner = Planner(load_scenario(SCENARIOS / "l_shape_free_a.yaml"))
    result = planner.first_plan()
    planner.active.complete()
    return planner, result.segments


def initial_plan(system: PlannerSystem) -> PlanState:
    """The plan state a fresh context holds (the first plan, segment 0)."""
    return system.plan_state(system.CreateDefaultContext())


def unit(segment: Segment) -> np.ndarray:
    d = segment.delta
    return d / np.linalg.norm(d[:2])


def test_advance_stays_on_a_segment_until_its_end(corridor_planner):
    planner, segments = corridor_planner
    system = PlannerSystem(planner, segments, tolerance=0.001)
    plan = initial_plan(system)
    for s in (0.0, 0.3, 0.9):
        assert system.advance(plan, segments[0].point(s)) is plan


def test_advance_takes_the_next_segment_past_an_end(corridor_planner):
    planner, segments = corridor_planner
    system = PlannerSystem(planner, segments, tolerance=0.001)
    plan = initial_plan(system)
    past_end = np.asarray(segments[0].end) + 0.005 * unit(segments[0])
    new = system.advance(plan, past_end)
    assert (new.index, new.replans, new.segments) == (1, 0, segments)
    # Several at once: at the end of segment 1 (which is 1.4 cm long).
    new = system.advance(plan, np.asarray(segments[1].end))
    assert new.index == 2 and new.replans == 0
    # On the last segment, at the goal, there is nothing further to take.
    last = PlanState(segments, len(segments) - 1)
    assert system.advance(last, np.asarray(segments[-1].end)) is last


def test_advance_takes_the_next_segment_within_tolerance_of_the_end(corridor_planner):
    planner, segments = corridor_planner
    before_end = np.asarray(segments[0].end) - 0.006 * unit(segments[0])
    loose = PlannerSystem(planner, segments, tolerance=0.01)
    strict = PlannerSystem(planner, segments, tolerance=0.001)
    assert loose.advance(initial_plan(loose), before_end).index == 1
    assert strict.advance(initial_plan(strict), before_end).index == 0


def test_advance_replans_when_the_estimate_leaves_the_tube(free_planner):
    planner, segments = free_planner
    system = PlannerSystem(planner, segments, tube=0.03)
    plan = initial_plan(system)
    d = unit(segments[0])
    normal = np.array([-d[1], d[0], 0.0])
    inside = segments[0].point(0.5) + 0.025 * normal
    assert system.advance(plan, inside) is plan
    outside = segments[0].point(0.5) + 0.05 * normal
    new = system.advance(plan, outside)
    assert (new.index, new.replans, new.failed_replans) == (0, 1, 0)
    np.testing.assert_allclose(new.segments[0].start, outside, atol=1e-12)
    goal = planner.scenario.goal
    np.testing.assert_allclose(new.segments[-1].end[:2], goal[:2], atol=1e-12)
    assert abs(wrap_angle(new.segments[-1].end[2] - goal[2])) < 1e-9
    # A second excursion counts a second re-plan.
    again = system.advance(new, new.segments[0].start + 0.06 * normal)
    assert again.replans == 2


def test_a_sensed_angle_a_turn_away_is_the_same_pose(free_planner):
    planner, segments = free_planner
    system = PlannerSystem(planner, segments)
    for turns in (-1, 1, 2):
        estimate = np.asarray(segments[0].start) + [0.0, 0.0, turns * 2 * np.pi]
        plan = initial_plan(system)
        assert system.advance(plan, estimate) is plan
    np.testing.assert_allclose(align_angle([0, 0, 7.0], 0.5), [0, 0, 7.0 - 2 * np.pi])


def test_planner_system_outputs_with_a_fixed_estimate(corridor_planner):
    planner, segments = corridor_planner
    weight = planner.rotation_weight
    system = PlannerSystem(planner, segments, period=0.05, tolerance=0.001)
    context = system.CreateDefaultContext()
    system.estimated_pose_input.FixValue(context, np.asarray(segments[0].start))
    total = sum(s.length(weight) for s in segments)
    assert system.distance_output.Eval(context)[0] == pytest.approx(total, rel=1e-12)
    assert system.segment_output.Eval(context) == segments[0]
    system.estimated_pose_input.FixValue(context, np.asarray(segments[0].end))
    simulator = Simulator(system, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.01)  # the update at t = 0
    plan = system.plan_state(context)
    assert plan.index == 1 and plan.replans == 0
    assert system.segment_output.Eval(context) == segments[1]
    assert system.plan_state_output.Eval(context) == plan
    rest = sum(s.length(weight) for s in segments[1:])
    assert system.distance_output.Eval(context)[0] == pytest.approx(rest, rel=1e-12)


# --- Switching controller ------------------------------------------------------


@pytest.fixture(scope="module")
def controllers():
    return {
        "learned": make_controller("learned", L_PART, 0.3, 0.005),
        "handcoded": make_controller("handcoded", L_PART, 0.3, 0.005),
    }


SEGMENT = Segment((0.20, 0.10, 0.3), (0.05, 0.30, 1.1))


@pytest.mark.parametrize(
    "bits, chosen",
    [
        ([0, 0, 0, 0, 0, 0], "learned"),
        ([1, 0, 0, 0, 0, 0], "handcoded"),  # context code 1 has a rule
        ([0, 1, 0, 0, 1, 0], "learned"),  # code 18 has none: the default
    ],
)
@pytest.mark.parametrize("time", [0.0, 0.37, 12.01])
def test_the_command_is_the_chosen_controllers_act(controllers, bits, chosen, time):
    seed = 5
    system = SwitchingController(controllers, "learned", seed, rules={1: "handcoded"}, period=0.01)
    context = system.CreateDefaultContext()
    context.SetTime(time)
    # The sensed angle wrapped a turn away from the segment's.
    estimate = np.array([0.18, 0.13, 0.35 - 2 * np.pi])
    system.estimated_pose_input.FixValue(context, estimate)
    system.segment_input.FixValue(context, SEGMENT)
    system.context_input.FixValue(context, np.array(bits, float))
    command = system.push_command_output.Eval(context)
    aligned = np.array([0.18, 0.13, 0.35])
    rng = np.random.default_rng([seed, 4, round(time / 0.01)])
    expected = controllers[chosen].act(aligned, SEGMENT, rng)
    assert isinstance(command, PushCommand)
    assert command.action == expected
    assert command.controller == chosen
    assert command.context == context_code(bits)
    np.testing.assert_allclose(command.pose_estimate, aligned, atol=1e-12)


def test_an_unknown_default_controller_is_refused(controllers):
    with pytest.raises(ValueError, match="geometric"):
        SwitchingController(controllers, "geometric", 0)


# --- Push executor --------------------------------------------------------------

BOUNDS = (0.0, 0.0, 0.5, 0.5)
RADIUS = 0.005
PUSH_HEIGHT, LIFT_HEIGHT = 0.002, 0.06
NOISE = np.radians(10.0)
ESTIMATE = (0.25, 0.22, 0.6)
ACTIONS = generate_actions(L_PART, pusher_radius=RADIUS)
#: A spread of the L's actions: several edges, straight and slanted pushes.
SOME_ACTIONS = [ACTIONS[i] for i in range(0, len(ACTIONS), 17)]


def make_executor(obstacles=(), bounds=BOUNDS, noise=NOISE, seed=3) -> PushExecutor:
    settings = PusherPathSettings(
        part=L_PART,
        obstacles=[Polygon(o) for o in obstacles],
        bounds=bounds,
        pusher_radius=RADIUS,
        push_height=PUSH_HEIGHT,
        lift_height=LIFT_HEIGHT,
        push_speed=0.05,
        travel_speed=0.3,
        direction_noise=noise,
    )
    return PushExecutor(settings, seed, np.array([ESTIMATE[0], ESTIMATE[1], LIFT_HEIGHT]))


def command(action: Action, estimate=ESTIMATE) -> PushCommand:
    return PushCommand(action, tuple(estimate), "learned", 0)


def commanded_direction(action: Action, estimate=ESTIMATE) -> np.ndarray:
    v = rotation(estimate[2]) @ action.vector
    return v / np.linalg.norm(v)


def signed_angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b))


def test_the_driven_direction_is_within_the_noise_bound():
    executor = make_executor()
    here = np.array([ESTIMATE[0], ESTIMATE[1], LIFT_HEIGHT])
    action = SOME_ACTIONS[2]
    errors, recorded = [], []
    for index in range(60):
        waypoints, record = executor.plan_push(command(action), index, here, 1.0)
        error = signed_angle(commanded_direction(action), np.array(record.direction))
        assert error == pytest.approx(record.direction_error, abs=1e-12)
        assert abs(error) <= NOISE * (1 + 1e-12)
        # The documented stream: default_rng([seed, 3, push index]).
        rng = np.random.default_rng([3, 3, index])
        assert record.direction_error == pytest.approx(NOISE * rng.uniform(-1, 1), abs=1e-15)
        errors.append(error)
        recorded.append(record.direction_error)
    errors = np.array(errors)
    assert np.abs(errors).max() > 0.8 * NOISE and errors.min() < 0 < errors.max()
    # The same push index gives the same error; no noise gives none.
    assert executor.plan_push(command(action), 7, here, 3.0)[1].direction_error == recorded[7]
    exact = make_executor(noise=0.0).plan_push(command(action), 7, here, 1.0)[1]
    np.testing.assert_allclose(exact.direction, commanded_direction(action), atol=1e-15)


def low_points(waypoints) -> np.ndarray:
    w = np.array(waypoints)
    return w[np.abs(w[:, 3] - PUSH_HEIGHT) < 1e-12]


@pytest.mark.parametrize("action", SOME_ACTIONS, ids=lambda a: f"{a.x:+.3f},{a.y:+.3f}")
def test_a_lifted_pusher_lowers_only_at_the_approach_point(action):
    executor = make_executor()
    here = np.array([ESTIMATE[0], ESTIMATE[1], LIFT_HEIGHT])  # above the part
    waypoints, record = executor.plan_push(command(action), 4, here, 2.0)
    w = np.array(waypoints)
    assert record.lifted and not record.blocked
    np.testing.assert_array_equal(w[0], [2.0, *here])
    assert np.all(np.diff(w[:, 0]) > 0)
    # Each move is vertical or level, between the lift and the push heights.
    for a, b in zip(w[:-1], w[1:]):
        assert np.allclose(a[1:3], b[1:3], atol=1e-15) or a[3] == b[3]
    assert set(np.round(w[:, 3], 12)) == {PUSH_HEIGHT, LIFT_HEIGHT}
    # The descent ends at the approach point, the first low waypoint ...
    first_low = int(np.flatnonzero(np.abs(w[:, 3] - PUSH_HEIGHT) < 1e-12)[0])
    approach = w[first_low, 1:3]
    np.testing.assert_allclose(w[first_low - 1, 1:3], approach, atol=1e-15)
    assert w[first_low - 1, 3] == LIFT_HEIGHT
    # ... which is clear of the estimated part (shapely as the oracle) ...
    # (by the pusher's radius and the sensing margin, so that it cannot land
    # on the true part) ...
    part = ShapelyPolygon(L_PART.placed(ESTIMATE))
    assert part.distance(ShapelyPoint(approach)) >= RADIUS + executor.sensing_margin - 1e-9
    assert part.distance(ShapelyPoint(approach)) <= MAX_APPROACH + RADIUS
    # ... and every low waypoint lies on the push line from there.
    u = np.array(record.direction)
    low = low_points(waypoints)[:, 1:3] - approach
    assert np.abs(low[:, 0] * u[1] - low[:, 1] * u[0]).max() < 1e-12
    # The push: along the driven direction, the action's length plus the
    # approach, at push speed, its line passing the contact point at the
    # pusher's radius; then back off RETRACT plus the sensing margin.
    end = low_points(waypoints)[-2, 1:3]
    travel = end - approach
    np.testing.assert_allclose(travel / np.linalg.norm(travel), u, atol=1e-12)
    length = np.linalg.norm(action.vector)
    assert np.linalg.norm(travel) >= length + APPROACH - 1e-12
    line = LineString([approach, end])
    assert line.distance(ShapelyPoint(record.contact_point)) <= RADIUS + 1e-9
    # After the dwell at the approach point the pusher closes in at travel
    # speed to the sensing margin short of the estimated contact, then
    # pushes on at push speed.
    (i,) = [
        k
        for k in range(len(w) - 1)
        if np.allclose(w[k, 1:4], [*approach, PUSH_HEIGHT])
        and not np.allclose(w[k + 1, 1:3], approach)
    ]
    margin = executor.sensing_margin
    if not np.allclose(w[i + 1, 1:3], end, atol=1e-12):
        # The fast part ends where the disc stops clearing the whole
        # estimated part by the sensing margin (sampled every millimetre).
        slow = w[i + 1, 1:3]
        assert part.distance(ShapelyPoint(slow)) >= RADIUS + margin - 1e-9
        beyond = slow + 0.0015 * u
        assert part.distance(ShapelyPoint(beyond)) < RADIUS + margin
        fast = np.linalg.norm(slow - approach)
        assert w[i + 1, 0] - w[i, 0] == pytest.approx(max(fast / 0.3, 0.02), rel=1e-12)
        i += 1
    duration = w[i + 1, 0] - w[i, 0]
    assert duration == pytest.approx(np.linalg.norm(end - w[i, 1:3]) / 0.05, rel=1e-9)
    np.testing.assert_allclose(w[i + 1, 1:3], end, atol=1e-12)
    np.testing.assert_allclose(w[-1, 1:3], end - executor.retract_distance * u, atol=1e-12)
    contact = np.array(ESTIMATE[:2]) + rotation(ESTIMATE[2]) @ action.point
    np.testing.assert_allclose(record.contact_point, contact, atol=1e-12)


def test_a_low_pusher_with_a_clear_way_stays_low():
    executor = make_executor()
    action = SOME_ACTIONS[0]
    lifted_path, record = executor.plan_push(command(action), 0, np.array([0, 0, LIFT_HEIGHT]), 0.0)
    approach = low_points(lifted_path)[0, 1:3]
    # Start 3 cm further back along the push line, already at push height.
    here = np.array([*(approach - 0.03 * np.array(record.direction)), PUSH_HEIGHT])
    waypoints, record = executor.plan_push(command(action), 0, here, 5.0)
    assert not record.lifted and not record.blocked
    w = np.array(waypoints)
    np.testing.assert_array_equal(w[:, 3], PUSH_HEIGHT)
    np.testing.assert_allclose(w[1, 1:3], approach, atol=1e-12)
    assert w[1, 0] - w[0, 0] == pytest.approx(0.03 / 0.3, rel=1e-9)  # travel speed


def blocked_path_is_a_wait(waypoints, record, here, time):
    assert record.blocked and not record.lifted
    w = np.array(waypoints)
    np.testing.assert_array_equal(w[:, 1:], np.tile(here, (len(w), 1)))
    assert w[0, 0] == time and w[-1, 0] == pytest.approx(time + 0.1)


def test_an_approach_point_inside_an_obstacle_blocks_the_push():
    action = SOME_ACTIONS[1]
    here = np.array([0.1, 0.1, LIFT_HEIGHT])
    path, _ = make_executor().plan_push(command(action), 0, here, 0.0)
    approach = low_points(path)[0, 1:3]
    square = approach + 0.004 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
    waypoints, record = make_executor([square]).plan_push(command(action), 0, here, 1.5)
    blocked_path_is_a_wait(waypoints, record, here, 1.5)
    # Near an obstacle but not touching (pusher radius + 1 mm away): not blocked.
    beside = square + (0.008 + RADIUS + 0.001) * np.array(record.direction)[::-1] * [1, -1]
    assert not make_executor([beside]).plan_push(command(action), 0, here, 1.5)[1].blocked


def test_an_approach_point_beyond_the_rims_blocks_the_push():
    action = SOME_ACTIONS[1]
    here = np.array([0.1, 0.1, LIFT_HEIGHT])
    path, _ = make_executor().plan_push(command(action), 0, here, 0.0)
    approach = low_points(path)[0, 1:3]
    # Bounds whose nearest edge passes 2 mm from the approach point: the
    # pusher (radius 5 mm) would stand in the rim.
    xmin, ymin, xmax, ymax = BOUNDS
    gaps = {
        "x0": approach[0] - xmin,
        "y0": approach[1] - ymin,
        "x1": xmax - approach[0],
        "y1": ymax - approach[1],
    }
    side = min(gaps, key=gaps.get)
    shift = gaps[side] - 0.002
    moved = {
        "x0": (xmin + shift, ymin, xmax, ymax),
        "y0": (xmin, ymin + shift, xmax, ymax),
        "x1": (xmin, ymin, xmax - shift, ymax),
        "y1": (xmin, ymin, xmax, ymax - shift),
    }[side]
    waypoints, record = make_executor(bounds=moved).plan_push(command(action), 0, here, 0.5)
    blocked_path_is_a_wait(waypoints, record, here, 0.5)


def test_interpolate_gives_positions_and_velocities():
    waypoints = ((1.0, 0.0, 0.0, 0.1), (2.0, 0.3, 0.0, 0.1), (4.0, 0.3, 0.2, 0.0))
    cases = {
        0.0: ([0.0, 0.0, 0.1], [0, 0, 0]),  # before the start: hold the first
        1.0: ([0.0, 0.0, 0.1], [0.3, 0.0, 0.0]),
        1.5: ([0.15, 0.0, 0.1], [0.3, 0.0, 0.0]),
        2.0: ([0.3, 0.0, 0.1], [0.0, 0.1, -0.05]),
        3.0: ([0.3, 0.1, 0.05], [0.0, 0.1, -0.05]),
        4.0: ([0.3, 0.2, 0.0], [0, 0, 0]),  # the end: hold the last
        9.0: ([0.3, 0.2, 0.0], [0, 0, 0]),
    }
    for t, (q, v) in cases.items():
        np.testing.assert_allclose(
            interpolate(waypoints, t), [*q, *v], atol=1e-15, err_msg=f"t={t}"
        )


def test_interpolate_follows_a_planned_push():
    executor = make_executor()
    waypoints, record = executor.plan_push(
        command(SOME_ACTIONS[3]), 0, np.array([0.1, 0.1, LIFT_HEIGHT]), 0.0
    )
    for t, *q in waypoints:
        np.testing.assert_allclose(interpolate(waypoints, t)[:3], q, atol=1e-15)
    # Half-way along the push the pusher moves at push speed along the push.
    w = np.array(waypoints)
    low = np.flatnonzero(np.abs(w[:, 3] - PUSH_HEIGHT) < 1e-12)
    i = low[-4]  # the push proper: the segment before the dwell and the retract
    state = interpolate(waypoints, (w[i, 0] + w[i + 1, 0]) / 2)
    np.testing.assert_allclose(state[3:5], 0.05 * np.array(record.direction), atol=1e-12)
    assert state[5] == 0.0


def test_push_executor_outputs_with_a_fixed_command():
    executor = make_executor()
    context = executor.CreateDefaultContext()
    start = np.array([ESTIMATE[0], ESTIMATE[1], LIFT_HEIGHT])
    np.testing.assert_array_equal(
        executor.pusher_desired_state_output.Eval(context), [*start, 0, 0, 0]
    )
    cmd = command(SOME_ACTIONS[4])
    executor.push_command_input.FixValue(context, cmd)
    simulator = Simulator(executor, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.015)
    state = executor.executor_state(context)
    expected, record = executor.plan_push(cmd, 0, start, 0.0)
    assert state.busy and state.pushes == 0 and state.log == (record,)
    assert state.waypoints == expected
    np.testing.assert_allclose(
        executor.pusher_desired_state_output.Eval(context), interpolate(expected, 0.015), atol=1e-15
    )
    # When the path ends the push counts, and the (unchanged) command is
    # executed again as push 1, with its own direction error.
    simulator.AdvanceTo(expected[-1][0] + 0.015)
    state = executor.executor_state(context)
    assert state.pushes == 1 and len(state.log) == 2 and state.busy
    assert state.log[1].direction_error != state.log[0].direction_error


def test_push_executor_holds_still_without_an_action():
    executor = make_executor()
    context = executor.CreateDefaultContext()
    executor.push_command_input.FixValue(context, PushCommand(None, ESTIMATE))
    simulator = Simulator(executor, context)
    simulator.Initialize()
    simulator.AdvanceTo(0.5)
    state = executor.executor_state(context)
    assert (state.pushes, state.busy, state.log) == (0, False, ())
    np.testing.assert_array_equal(
        executor.pusher_desired_state_output.Eval(context),
        [ESTIMATE[0], ESTIMATE[1], LIFT_HEIGHT, 0, 0, 0],
    )


# --- The tilt guard ------------------------------------------------------------


def guarded_executor(guard: float = np.radians(10.0)) -> PushExecutor:
    base = make_executor()
    return PushExecutor(base.settings, 3, np.array([ESTIMATE[0], ESTIMATE[1], LIFT_HEIGHT]),
                        tilt_guard=guard, part_body_index=0)  # fmt: skip


def pushing(executor: PushExecutor):
    """The executor's state with one push planned from t = 1 s, and a time
    inside its pressing window."""
    here = np.array([ESTIMATE[0], ESTIMATE[1], LIFT_HEIGHT])
    waypoints, record = executor.plan_push(command(SOME_ACTIONS[2]), 0, here, 1.0)
    state = ExecutorState(waypoints, 0, True, (record,))
    return state, 0.5 * (record.pressing[0] + record.pressing[1]), record


def tilted_by(degrees: float) -> list[RigidTransform]:
    return [RigidTransform(RollPitchYaw(np.radians(degrees), 0.0, 0.0), [0.25, 0.22, 0.0])]


def test_a_push_that_tilts_the_part_past_the_guard_is_cut_short():
    executor = guarded_executor()
    context = executor.CreateDefaultContext()
    state, time, record = pushing(executor)
    executor.body_poses_input.FixValue(context, tilted_by(15.0))
    assert executor.guard_trips(context, state, time)
    cut = executor.cut_short(state, time)
    stopped = cut.log[-1]
    assert stopped.tilt_stopped and stopped.outcomes == () and stopped.row == -1
    (t0, *here), (t1, *back) = cut.waypoints
    assert t0 == time and t1 > time and cut.end_time < state.end_time
    np.testing.assert_allclose(here, interpolate(state.waypoints, time)[:3])
    moved = np.subtract(back, here)
    np.testing.assert_allclose(moved[:2], -executor.retract_distance * np.array(record.direction))
    assert moved[2] == 0.0 and stopped.pressing[1] > t1  # the part falls back after
    # Once cut, it is not cut again; below the guard, or before the pusher
    # presses, or with the guard off, nothing is cut.
    assert not executor.guard_trips(context, cut, time + 0.01)
    executor.body_poses_input.FixValue(context, tilted_by(5.0))
    assert not executor.guard_trips(context, state, time)
    executor.body_poses_input.FixValue(context, tilted_by(15.0))
    assert not executor.guard_trips(context, state, record.pressing[0] - 0.01)
    assert make_executor().body_poses_input is None


def test_the_tilt_guard_is_a_run_setting_zero_turning_it_off():
    from drake_push.scenario import ScenarioError, with_overrides

    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_a.yaml")
    assert scenario.run.tilt_guard == pytest.approx(np.radians(10.0))
    assert with_overrides(scenario, **{"run.tilt_guard": 0}).run.tilt_guard == 0.0
    with pytest.raises(ScenarioError, match=r"run\.tilt_guard"):
        with_overrides(scenario, **{"run.tilt_guard": -0.1})
    with pytest.raises(ScenarioError, match=r"run\.tilt_guard"):
        with_overrides(scenario, **{"run.tilt_guard": 2.0})
    with pytest.raises(ValueError, match="body index"):
        PushExecutor(make_executor().settings, 0, np.zeros(3), tilt_guard=0.1)
