"""The planner: paths never collide (sampled so no part point moves more than
1 mm between samples), reach the goal, are shortest on the grid, re-plan
from anywhere, and infeasibility is reported as such."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph

from drake_push.angles import wrap_angle
from drake_push.planning import search
from drake_push.planning.collision import CollisionChecker, densify
from drake_push.planning.planner import GridPlanner, plan
from drake_push.scenario import load_scenario

from .conftest import INFEASIBLE, ROOT, SCENARIO_FILES

FEASIBLE_FILES = [f for f in SCENARIO_FILES if f.stem not in INFEASIBLE]


@pytest.fixture(scope="module")
def plans():
    """Each feasible scenario planned once with the default settings."""
    out = {}
    for path in FEASIBLE_FILES:
        scenario = load_scenario(path)
        out[path.stem] = (scenario, *plan(scenario))
    return out


def _assert_valid_path(scenario, path):
    checker = CollisionChecker.from_scenario(scenario)
    samples = densify(path, scenario.part.bounding_radius, 1e-3)
    # The sampling really is that fine: no vertex moves more than 1 mm.
    from drake_push.polygon import transform_points_batch

    moved = np.linalg.norm(
        np.diff(transform_points_batch(scenario.part.vertices, samples), axis=0), axis=-1
    )
    assert moved.max() <= 1e-3 + 1e-12
    clearance = checker.clearance(samples)
    worst = int(np.argmin(clearance))
    assert clearance[worst] >= -1e-9, (
        f"collides at {samples[worst]} (clearance {clearance[worst]:.2e})"
    )


@pytest.mark.parametrize("name", [f.stem for f in FEASIBLE_FILES])
@pytest.mark.quick
def test_default_settings_solve_every_feasible_scenario(plans, name):
    scenario, result, _ = plans[name]
    assert result.feasible, result.message
    np.testing.assert_allclose(result.path[0], scenario.start, atol=1e-12)
    np.testing.assert_allclose(result.path[-1][:2], scenario.goal[:2], atol=1e-9)
    assert abs(wrap_angle(result.path[-1][2] - scenario.goal[2])) < 1e-9
    _assert_valid_path(scenario, result.path)
    # Segments chain the path, start to goal.
    assert len(result.segments) == len(result.path) - 1
    for segment, a, b in zip(result.segments, result.path[:-1], result.path[1:]):
        np.testing.assert_allclose(segment.start, a)
        np.testing.assert_allclose(segment.end, b)
    assert sum(s.length(result.rotation_weight) for s in result.segments) == pytest.approx(
        result.length
    )


@pytest.mark.parametrize("name", [f.stem for f in FEASIBLE_FILES])
def test_the_raw_cell_path_is_collision_free_too(plans, name):
    scenario, result, _ = plans[name]
    _assert_valid_path(scenario, np.concatenate([result.path[:1], result.cell_path]))


def test_a_part_through_a_narrow_gap_turns_a_quarter_and_back(plans):
    scenario, result, _ = plans["gap_rotation"]
    # The 10 cm side cannot pass the 7 cm gap: the part must turn to about
    # pi/2 and back, about pi of rotation in all.
    assert result.rotation > 0.9 * np.pi
    thetas = np.interp(
        np.linspace(0, 1, 2000), np.linspace(0, 1, len(result.path)), result.path[:, 2]
    )
    assert np.abs(wrap_angle(thetas)).max() > 1.3


def test_the_peg_enters_the_slot(plans):
    scenario, result, _ = plans["peg_in_hole"]
    assert result.cell_size <= 0.0025 + 1e-12  # coarser grids cannot fit the 3 mm clearance
    assert result.path[-2][1] < 0.35 < result.path[-1][1]  # the last run goes into the slot


def test_infeasible_scenario_is_reported_infeasible():
    scenario = load_scenario(ROOT / "scenarios" / "no_path.yaml")
    result, planner = plan(scenario)
    assert not result.feasible
    assert result.proven_infeasible
    assert "no collision-free path exists" in result.message
    assert result.path.shape == (0, 3) and result.segments == ()
    # Found from the goal side: the search exhausted the pocket only, and
    # the proof came before the finest level had to be built.
    assert planner.expansions < 0.05 * planner.grid.size
    assert len(result.levels) < len(scenario.planner.levels)


@pytest.mark.quick
def test_an_unproven_failure_says_it_is_about_the_resolution():
    # One coarse level: the 7 cm gap cannot be passed on a 20 mm grid, but
    # nothing proves it impossible, so the planner must not claim so.
    scenario = load_scenario(ROOT / "scenarios" / "gap_rotation.yaml")
    result, _ = plan(scenario, levels=[(0.02, 16)])
    assert not result.feasible and not result.proven_infeasible
    assert "no path found at the finest resolution tried (20 mm, 16 slices)" in result.message


def test_levels_whose_goal_cell_is_blocked_are_skipped_unbuilt():
    scenario = load_scenario(ROOT / "scenarios" / "peg_in_hole.yaml")
    result, planner = plan(scenario)
    from drake_push.planning.planner import PRECHECK_CELLS

    failed = result.levels[:-1]
    assert len(failed) == 3 and all(
        "goal" in r["message"] and "blocked" in r["message"] for r in failed
    )
    large = [r for r in failed if r["cells"] > PRECHECK_CELLS]
    assert large and all(
        r["message"].startswith("skipped") and "free_fraction" not in r for r in large
    )
    assert planner.grid.cell_size == result.cell_size


def _free_poses(planner, rng, count):
    free = np.argwhere(planner.cspace.free)
    cells = free[rng.choice(len(free), count, replace=False)]
    g = planner.grid
    return np.stack([g.centre(c) for c in cells]) + rng.uniform(-0.5, 0.5, (count, 3)) * [
        g.cell_size,
        g.cell_size,
        g.dtheta,
    ]


@pytest.mark.parametrize("name", ["corridor_turns", "clutter_t", "gap_rotation"])
def test_replanning_from_anywhere_gives_valid_shortest_paths(plans, name, rng):
    scenario, _, planner = plans[name]
    fresh_distances = []
    for pose in _free_poses(planner, rng, 12):
        result = planner.plan_from(pose)
        if not result.feasible:
            # Only possible when the pose is in a free pocket cut off from the goal.
            fresh = GridPlanner(scenario, result.cell_size, result.theta_slices)
            assert not fresh.plan_from(pose).feasible
            continue
        np.testing.assert_allclose(result.path[0], pose)
        _assert_valid_path(scenario, result.path)
        # A resumed search gives the same distance as a fresh one from there.
        fresh = GridPlanner(scenario, result.cell_size, result.theta_slices)
        fresh_distances.append((planner.distance_to_goal(pose), fresh.distance_to_goal(pose)))
    assert fresh_distances
    resumed, fresh = np.array(fresh_distances).T
    np.testing.assert_allclose(resumed, fresh, rtol=1e-9)


def test_search_distances_match_dijkstra_on_the_explicit_graph():
    """Oracle: scipy's Dijkstra on the 26-neighbour graph built explicitly."""
    scenario = load_scenario(ROOT / "scenarios" / "corridor_turns.yaml")
    planner = GridPlanner(scenario, 0.02, 16)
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
    goal = g.flat(g.cell_of(scenario.goal))
    expected = scipy.sparse.csgraph.dijkstra(graph, indices=goal)
    rng = np.random.default_rng(1)
    for pose in _free_poses(planner, rng, 40):
        cell = g.flat(g.cell_of(pose))
        assert planner.distance_to_goal(pose) == pytest.approx(expected[cell], rel=1e-9, abs=1e-12)


def test_shortcut_segments_checked_free_really_are(rng):
    """Every straight segment the voxel traversal accepts is collision-free."""
    scenario = load_scenario(ROOT / "scenarios" / "clutter_t.yaml")
    planner = GridPlanner(scenario, 0.01, 32)
    g = planner.grid
    checker = CollisionChecker.from_scenario(scenario)
    poses = _free_poses(planner, rng, 400)
    accepted = 0
    for a, b in zip(poses[::2], poses[1::2]):
        b = b.copy()
        b[2] = a[2] + wrap_angle(b[2] - a[2])
        if search.segment_free(
            planner._free, planner._shape, g.x0, g.y0, g.theta0, g.cell_size, g.dtheta, a, b
        ):
            accepted += 1
            samples = densify(np.stack([a, b]), scenario.part.bounding_radius, 1e-3)
            assert checker.clearance(samples).min() >= -1e-9
    assert accepted > 10


@pytest.mark.quick
def test_theta_wraps_the_short_way_round():
    from drake_push.scenario import scenario_from_dict

    scenario = scenario_from_dict(
        {
            "name": "wrap",
            "bounds": [0, 0, 0.5, 0.5],
            "object": {"shape": "L"},
            "start": [0.1, 0.1, 3.0],
            "goal": [0.4, 0.4, -3.0],
        }
    )
    result, _ = plan(scenario)
    assert result.rotation == pytest.approx(2 * np.pi - 6.0, abs=1e-9)


def test_rotation_weight_trades_rotation_for_translation():
    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_b.yaml")
    cheap, _ = plan(scenario, rotation_weight=0.0)
    dear, _ = plan(scenario, rotation_weight=1.0)
    # With rotation free the length is pure translation; with rotation dear
    # the path never rotates more than it must.
    assert cheap.length == pytest.approx(cheap.translation)
    assert dear.rotation == pytest.approx(
        abs(wrap_angle(scenario.goal[2] - scenario.start[2])), abs=1e-9
    )


def test_complete_makes_every_replan_a_parent_walk(rng):
    scenario = load_scenario(ROOT / "scenarios" / "clutter_t.yaml")
    planner = GridPlanner(scenario, 0.01, 32)
    planner.plan_from(scenario.start)
    partial = planner.explored_fraction
    planner.complete()
    assert planner.explored_fraction > partial
    expansions = planner.expansions
    for pose in _free_poses(planner, rng, 30):
        result = planner.plan_from(pose)
        if result.feasible:
            _assert_valid_path(scenario, result.path)
    assert planner.expansions == expansions  # nothing left to search


def test_replanning_from_a_pose_too_close_for_the_active_grid_falls_back_to_a_finer_one(plans, rng):
    scenario, result, planner = plans["corridor_turns"]
    assert result.cell_size == 0.02  # answered on the coarsest level
    checker = CollisionChecker.from_scenario(scenario)
    # Poses beside the first wall, 3-8 mm clear of it: blocked cells at 20 mm.
    candidates = np.column_stack(
        [
            rng.uniform(0.15, 0.40, 4000),
            rng.uniform(0.05, 0.55, 4000),
            rng.uniform(-np.pi, np.pi, 4000),
        ]
    )
    clearance = checker.clearance(candidates)
    near = candidates[(clearance > 0.003) & (clearance < 0.008)]
    near = [p for p in near if not planner.cspace.is_free(p)][:5]
    assert len(near) == 5
    for pose in near:
        replanned = planner.plan_from(pose)
        assert replanned.feasible, replanned.message
        assert replanned.cell_size < 0.02 or replanned.start_connected
        _assert_valid_path(scenario, replanned.path)


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[f.stem for f in SCENARIO_FILES])
def test_the_compiled_clearance_is_the_numpy_one(path, rng):
    """The planner's connections check segments with the compiled clearance:
    the same values as the oracle's, here bit for bit, at random poses on
    and off the table and along segments (the kernel's own samples)."""
    scenario = load_scenario(path)
    checker = CollisionChecker.from_scenario(scenario)
    xmin, ymin, xmax, ymax = scenario.bounds
    poses = np.column_stack(
        [
            rng.uniform(xmin - 0.05, xmax + 0.05, 2000),
            rng.uniform(ymin - 0.05, ymax + 0.05, 2000),
            rng.uniform(-7.0, 7.0, 2000),
        ]
    )
    np.testing.assert_array_equal(checker.compiled_clearance(poses), checker.clearance(poses))
    # Segments from one pose: clear exactly where every numpy sample is.
    pose = poses[0]
    deltas = rng.normal(0.0, [0.02, 0.02, 0.3], (200, 3))
    steps = rng.integers(1, 40, 200)
    floor = float(checker.clearance(pose)[0]) - 0.002
    expected = [
        checker.clearance(pose + (np.arange(n + 1) / n)[:, None] * d).min() >= floor
        for d, n in zip(deltas, steps)
    ]
    np.testing.assert_array_equal(checker.segments_clear(pose, deltas, steps, floor), expected)


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[f.stem for f in SCENARIO_FILES])
def test_segment_checks_skip_only_pairs_that_stay_clear(path, rng):
    """``segments_clear`` leaves out (part piece, obstacle piece) pairs it
    proves stay above the floor over a segment; its answers stay those of
    every sample's full clearance, here on segments whose least clearance
    is the floor itself, a hair above it and a hair below (where a skip
    that was not sound would show), from poses near obstacles."""
    scenario = load_scenario(path)
    checker = CollisionChecker.from_scenario(scenario)
    xmin, ymin, xmax, ymax = scenario.bounds
    checked = 0
    while checked < 300:
        pose = np.array([rng.uniform(xmin, xmax), rng.uniform(ymin, ymax), rng.uniform(-3, 3)])
        if not 0.0 <= checker.clearance(pose)[0] < 0.03:
            continue
        d = rng.normal(0.0, [0.03, 0.03, 0.4])
        n = int(rng.integers(1, 60))
        least = checker.clearance(pose + (np.arange(n + 1) / n)[:, None] * d).min()
        for floor in (least, np.nextafter(least, np.inf), least + 1e-7, least - 1e-7):
            got = checker.segments_clear(pose, d[None], np.array([n]), float(floor))[0]
            assert got == (least >= floor), (pose, d, n, floor)
        checked += 1
