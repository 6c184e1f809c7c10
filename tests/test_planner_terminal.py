"""Terminal connections: a start or goal touching an obstacle sits in a
blocked grid cell, and is joined to a free cell nearby by one straight
segment that the exact collision checker accepts. Plans then start and end
exactly where asked, the grid part of the path stays proven free, and a
connection never invents a path through an obstacle."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph

from drake_push.angles import wrap_angle
from drake_push.planning import search
from drake_push.planning.collision import CollisionChecker, densify
from drake_push.planning.planner import (
    CONNECT_CELLS,
    START_PENETRATION,
    GridPlanner,
    Planner,
    plan,
)
from drake_push.scenario import load_scenario, scenario_from_dict

from .conftest import ROOT
from .test_planner import _assert_valid_path

#: The 9 cm square's half side; a pose this far plus GAP from a wall touches it.
HALF = 0.045
#: Gap between a touching part and the wall, m.
GAP = 0.001
#: The wall block's left face (x) and its extent in y.
WALL_X, WALL_Y = 0.40, (0.05, 0.35)
COARSE = [(0.02, 16)]
#: A square touching the wall's left face, and a start well clear of it.
TOUCHING_X = WALL_X - HALF - GAP
FREE_START = (0.08, 0.2, 0.0)


def _wall_scenario(start, goal, levels=COARSE):
    """A 9 cm square on a 60 x 40 cm table with a wall block in the middle."""
    return scenario_from_dict(
        {
            "name": "wall",
            "bounds": [0.0, 0.0, 0.6, 0.4],
            "object": {"shape": "square"},
            "obstacles": [
                {
                    "name": "wall",
                    "polygon": [
                        [WALL_X, WALL_Y[0]],
                        [0.45, WALL_Y[0]],
                        [0.45, WALL_Y[1]],
                        [WALL_X, WALL_Y[1]],
                    ],
                }
            ],
            "start": list(start),
            "goal": list(goal),
            "planner": {"levels": [list(level) for level in levels]},
        },
        "<wall>",
    )


def _assert_grid_part_is_proven_free(planner: GridPlanner, path: np.ndarray) -> None:
    """The straight runs between the connections pass only free cells."""
    g = planner.grid
    for a, b in zip(path[:-1], path[1:]):
        assert search.segment_free(
            planner._free, planner._shape, g.x0, g.y0, g.theta0, g.cell_size, g.dtheta, a, b
        ), (a, b)


def _min_clearance(scenario, a, b) -> float:
    checker = CollisionChecker.from_scenario(scenario)
    return float(
        checker.clearance(densify(np.stack([a, b]), scenario.part.bounding_radius, 1e-3)).min()
    )


def test_a_goal_touching_a_wall_is_connected_and_reached_exactly():
    scenario = _wall_scenario(FREE_START, (TOUCHING_X, 0.2, 0.0))
    result, planner = plan(scenario)
    assert not planner.goal_free and planner.goal_connected
    assert result.feasible and result.goal_connected and not result.start_connected
    np.testing.assert_array_equal(result.path[-1], scenario.goal)  # exactly, not to a cell
    np.testing.assert_allclose(result.path[0], scenario.start, atol=1e-12)
    _assert_valid_path(scenario, result.path)
    _assert_grid_part_is_proven_free(planner.active, result.path[:-1])
    # The connection starts at the centre of a free cell the search started from.
    g = planner.grid
    last = g.cell_of(result.path[-2])
    assert g.flat(last) in planner.goal_sources and planner.cspace.free[last]
    np.testing.assert_allclose(result.path[-2], g.centre(last), atol=1e-12)
    assert _min_clearance(scenario, result.path[-2], result.path[-1]) >= 0.0
    # The connection is short: at most the neighbourhood's diagonal.
    assert (
        np.hypot(*(result.path[-1] - result.path[-2])[:2])
        <= CONNECT_CELLS * g.cell_size * 2**0.5 + 1e-12
    )


def test_connected_goal_distances_match_a_multi_source_dijkstra():
    """Oracle: every closed cell's distance is the least, over the
    connecting cells, of connection length plus the grid distance from it
    (scipy's Dijkstra on the 26-neighbour graph built explicitly)."""
    scenario = _wall_scenario(FREE_START, (TOUCHING_X, 0.2, 0.0))
    planner = GridPlanner(scenario, 0.02, 16)
    assert len(planner.goal_sources) > 1
    planner.complete()
    g = planner.grid
    free = planner.cspace.free.reshape(-1)
    offsets, cost = search.neighbour_offsets(g.cell_size, g.dtheta, planner.rotation_weight)
    i, j, k = np.unravel_index(np.arange(g.size), g.shape)
    rows, cols, weights = [], [], []
    for (di, dj, dk), c in zip(offsets, cost):
        ni, nj, nk = i + di, j + dj, (k + dk) % g.shape[2]
        ok = (ni >= 0) & (ni < g.shape[0]) & (nj >= 0) & (nj < g.shape[1])
        a = np.flatnonzero(ok)
        b = np.ravel_multi_index((ni[ok], nj[ok], nk[ok]), g.shape)
        keep = free[a] & free[b]
        rows.append(a[keep])
        cols.append(b[keep])
        weights.append(np.full(keep.sum(), c))
    graph = scipy.sparse.csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(g.size, g.size),
    )
    each = scipy.sparse.csgraph.dijkstra(graph, indices=planner.goal_sources)
    expected = (each + planner.goal_source_costs[:, None]).min(0)
    closed = planner._search.state == search.CLOSED
    assert closed.sum() > 100
    np.testing.assert_allclose(planner._search.distance[closed], expected[closed], rtol=1e-9)
    assert np.isinf(expected[free & ~closed]).all()  # nothing reachable was left open


def test_a_start_touching_a_wall_is_connected():
    scenario = _wall_scenario((TOUCHING_X, 0.1, 0.0), (0.08, 0.3, 0.5))
    result, planner = plan(scenario)
    assert not planner.cspace.is_free(scenario.start)
    assert result.feasible and result.start_connected and not result.goal_connected
    np.testing.assert_array_equal(result.path[0], scenario.start)
    _assert_valid_path(scenario, result.path)  # the connection included: the start is free
    _assert_grid_part_is_proven_free(planner.active, result.path[1:])


def test_sliding_along_a_wall_connects_both_ends():
    scenario = _wall_scenario((TOUCHING_X, 0.08, 0.0), (TOUCHING_X, 0.3, 0.0))
    result, planner = plan(scenario)
    assert result.feasible and result.start_connected and result.goal_connected
    np.testing.assert_array_equal(result.path[0], scenario.start)
    np.testing.assert_array_equal(result.path[-1], scenario.goal)
    _assert_valid_path(scenario, result.path)
    _assert_grid_part_is_proven_free(planner.active, result.path[1:-1])
    # Along the wall, not round it: at most a few cells longer than straight.
    assert result.length < 0.22 + 6 * planner.grid.cell_size


@pytest.mark.parametrize("depth", [0.0005, 0.002, 0.005])
def test_a_pose_slightly_penetrating_a_wall_still_gets_a_plan(depth):
    scenario = _wall_scenario(FREE_START, (0.08, 0.3, 0.5))
    planner = GridPlanner(scenario, 0.02, 16)
    pose = np.array([WALL_X - HALF + depth, 0.2, 0.0])
    checker = CollisionChecker.from_scenario(scenario)
    own = float(checker.clearance(pose)[0])
    assert own == pytest.approx(-depth, abs=1e-12)
    result = planner.plan_from(pose)
    assert result.feasible and result.start_connected, result.message
    np.testing.assert_array_equal(result.path[0], pose)
    # The connection backs out of contact, never deeper than the estimate...
    assert _min_clearance(scenario, result.path[0], result.path[1]) >= own - 1e-12
    # ... and the rest is collision-free.
    _assert_valid_path(scenario, result.path[1:])
    assert np.isfinite(planner.distance_to_goal(pose))


def test_a_pose_far_inside_an_obstacle_gets_no_plan_and_infinite_distance():
    scenario = _wall_scenario(FREE_START, (0.08, 0.3, 0.5))
    planner = GridPlanner(scenario, 0.02, 16)
    pose = np.array([WALL_X - HALF + 2 * START_PENETRATION, 0.2, 0.0])
    result = planner.plan_from(pose)
    assert not result.feasible and result.reason == "start_blocked"
    assert planner.distance_to_goal(pose) == np.inf


def test_distance_to_goal_of_a_contact_pose_is_its_best_connection():
    """Finite, at least the straight metric distance, and the least over the
    usable nearby cells of connection length plus distance (brute force,
    against the pruned search of :meth:`GridPlanner.start_connection`)."""
    from drake_push.planning.planner import (
        _connection_floor,
        _metric,
        _nearby_cells,
        _segments_clear,
    )

    scenario = _wall_scenario(FREE_START, (0.08, 0.3, 0.5))
    planner = GridPlanner(scenario, 0.02, 16)
    pose = np.array([TOUCHING_X + 0.0005, 0.15, 0.05])
    distance = planner.distance_to_goal(pose)
    assert np.isfinite(distance)
    assert distance >= _metric(pose[None], scenario.goal, planner.rotation_weight)[0]
    planner.complete()
    _, flat, centres, lengths = _nearby_cells(planner.grid, pose, planner.rotation_weight)
    checker = CollisionChecker.from_scenario(scenario)
    floor = _connection_floor(checker, pose, START_PENETRATION)
    usable = planner._free[flat] & _segments_clear(checker, pose, centres, floor)
    totals = lengths[usable] + planner._search.distance[flat[usable]]
    closed = planner._search.state[flat[usable]] == search.CLOSED
    assert planner.distance_to_goal(pose) == pytest.approx(totals[closed].min(), rel=1e-12)
    assert distance == pytest.approx(totals[closed].min(), rel=1e-12)


def test_connected_replans_are_pure_functions_of_the_pose(rng):
    scenario = _wall_scenario((TOUCHING_X, 0.08, 0.0), (TOUCHING_X, 0.3, 0.0))
    used, fresh = GridPlanner(scenario, 0.02, 16), GridPlanner(scenario, 0.02, 16)
    used.complete()
    fresh.complete()
    poses = np.column_stack(
        [
            TOUCHING_X + rng.uniform(-0.001, 0.0005, 6),
            rng.uniform(0.08, 0.3, 6),
            rng.uniform(-0.05, 0.05, 6),
        ]
    )
    for pose in poses:
        used.plan_from(pose)
    for pose in poses[::-1]:
        a, b = used.plan_from(pose), fresh.plan_from(pose)
        assert a.feasible and a.start_connected
        np.testing.assert_array_equal(a.path, b.path)
        assert used.distance_to_goal(pose) == fresh.distance_to_goal(pose)


def _pocket_scenario(part, interior, wall, goal):
    """The goal inside a closed box of four walls; the start outside."""
    (x0, y0), (x1, y1) = interior
    t = wall
    walls = [
        [[x0 - t, y0 - t], [x1 + t, y0 - t], [x1 + t, y0], [x0 - t, y0]],
        [[x0 - t, y1], [x1 + t, y1], [x1 + t, y1 + t], [x0 - t, y1 + t]],
        [[x0 - t, y0], [x0, y0], [x0, y1], [x0 - t, y1]],
        [[x1, y0], [x1 + t, y0], [x1 + t, y1], [x1, y1]],
    ]
    return scenario_from_dict(
        {
            "name": "closed_pocket",
            "bounds": [0.0, 0.0, 0.6, 0.5],
            "object": part,
            "obstacles": [{"polygon": w} for w in walls],
            "start": [0.1, 0.1, 0.0],
            "goal": list(goal),
            "planner": {"levels": [list(level) for level in COARSE]},
        },
        "<pocket>",
    )


def test_a_goal_against_the_inside_of_a_closed_pocket_is_connected_but_unreachable():
    interior = ((0.25, 0.15), (0.45, 0.35))
    scenario = _pocket_scenario({"shape": "square"}, interior, 0.02, (0.25 + HALF + GAP, 0.25, 0.0))
    result, planner = plan(scenario)
    assert planner.goal_connected  # free cells inside the pocket connect to it
    assert not result.feasible and result.reason in ("unreachable", "proven")


def test_a_connection_never_crosses_a_wall():
    # A 2 cm square in a 2.2 cm box with 4 mm walls: no cell inside is free
    # on a 20 mm grid, and the free cells nearby are all outside the box.
    small = {"polygon": [[-0.01, -0.01], [0.01, -0.01], [0.01, 0.01], [-0.01, 0.01]]}
    interior = ((0.289, 0.239), (0.311, 0.261))
    scenario = _pocket_scenario(small, interior, 0.004, (0.3, 0.25, 0.0))
    planner = GridPlanner(scenario, 0.02, 16)
    g = planner.grid
    i, j, _ = g.cell_of(scenario.goal)
    r = CONNECT_CELLS
    assert planner.cspace.free[i - r : i + r + 1, j - r : j + r + 1].any()
    assert not planner.goal_connected
    result, _ = plan(scenario)
    assert not result.feasible and result.reason == "goal_blocked"
    # And a start in there gets no plan either (to a free goal outside).
    outside = _pocket_scenario(small, interior, 0.004, (0.1, 0.4, 0.0))
    inside = GridPlanner(outside, 0.02, 16).plan_from((0.3, 0.25, 0.0))
    assert not inside.feasible and inside.reason == "start_blocked"


def _channel_scenario():
    """Two levels; a 9 cm square in a channel with 12 mm either side: too
    tight for any 20 mm cell, free on the 10 mm grid."""
    return scenario_from_dict(
        {
            "name": "channel",
            "bounds": [0.0, 0.0, 0.8, 0.5],
            "object": {"shape": "square"},
            "obstacles": [
                {"polygon": [[0.3, 0.0], [0.7, 0.0], [0.7, 0.193], [0.3, 0.193]]},
                {"polygon": [[0.3, 0.307], [0.7, 0.307], [0.7, 0.5], [0.3, 0.5]]},
            ],
            "start": [0.1, 0.1, 0.0],
            "goal": [0.1, 0.4, 0.0],
            "planner": {"levels": [[0.02, 16], [0.01, 32]]},
        },
        "<channel>",
    )


def test_replanning_prefers_a_connection_on_the_active_level_and_falls_back_when_none():
    scenario = _channel_scenario()
    result, planner = plan(scenario)
    assert isinstance(planner, Planner) and result.cell_size == 0.02
    # Touching the channel's outside face: connected on the active level.
    contact = np.array([0.3 - HALF - GAP, 0.12, 0.0])
    here = planner.plan_from(contact)
    assert here.feasible and here.start_connected and here.cell_size == 0.02
    _assert_valid_path(scenario, here.path)
    # Deep in the channel no 20 mm cell is near: the 10 mm level answers.
    deep = np.array([0.5, 0.25, 0.0])
    finer = planner.plan_from(deep)
    assert finer.feasible and finer.cell_size == 0.01 and not finer.start_connected
    _assert_valid_path(scenario, finer.path)


def test_the_peg_planned_to_the_bottom_of_its_slot():
    """scenarios/peg_in_hole.yaml with the goal 1 mm short of the slot's
    bottom (y = 0.43 - 0.04 - 0.001): the goal cell is blocked at every
    level, and the finest level connects to it."""
    scenario = load_scenario(ROOT / "scenarios" / "peg_in_hole.yaml")
    goal = np.array([0.25, 0.43 - 0.04 - GAP, 0.0])
    touching = scenario_from_dict(
        {
            "name": "peg_at_the_bottom",
            "bounds": list(scenario.bounds),
            "object": {"shape": "peg"},
            "obstacles": [{"polygon": o.polygon.vertices.tolist()} for o in scenario.obstacles],
            "start": scenario.start.tolist(),
            "goal": goal.tolist(),
        },
        "<peg at the bottom>",
    )
    result, planner = plan(touching)
    assert result.feasible and result.goal_connected, result.message
    assert result.cell_size == 0.0025
    np.testing.assert_array_equal(result.path[-1], goal)
    _assert_valid_path(touching, result.path)
    # Straight in: the connection pushes the peg the last few mm along y.
    d = result.path[-1] - result.path[-2]
    assert abs(d[0]) < 1e-9 and abs(wrap_angle(d[2])) < 1e-9 and 0 < d[1] <= 0.0075 + 1e-12


def test_connections_are_sampled_as_the_collision_checker_samples_paths(rng):
    """The batched segment check agrees with ``path_in_collision`` (1 mm)."""
    from drake_push.planning.planner import _segments_clear

    scenario = _wall_scenario(FREE_START, (0.08, 0.3, 0.5))
    checker = CollisionChecker.from_scenario(scenario)
    pose = np.array([TOUCHING_X, 0.2, 0.0])
    ends = pose + rng.uniform(-1, 1, (200, 3)) * [0.06, 0.06, 0.8]
    clear = _segments_clear(checker, pose, ends, floor=0.0)
    expected = [not checker.path_in_collision(np.stack([pose, end])) for end in ends]
    np.testing.assert_array_equal(clear, expected)
    assert 20 < clear.sum() < 180  # both kinds were drawn
