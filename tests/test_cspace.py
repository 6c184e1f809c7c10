"""The grid C-space: cells marked free hold no colliding pose (against the
exact polygon test), and it is not needlessly conservative."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.planning.collision import CollisionChecker
from drake_push.planning.cspace import build_cspace, make_grid
from drake_push.scenario import load_scenario

from .conftest import ROOT

# (scenario, cell size, slices): every scenario at a coarse and a fine level.
CASES = [
    (name, cell, slices)
    for name in (
        "corridor_turns",
        "gap_rotation",
        "peg_in_hole",
        "clutter_t",
        "no_path",
        "l_shape_free_a",
    )
    for cell, slices in ((0.02, 16), (0.005, 64))
] + [("peg_in_hole", 0.0025, 128)]


def _cspace(name, cell, slices):
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    grid = make_grid(scenario.bounds, cell, slices, scenario.goal)
    cspace = build_cspace(
        scenario.part, [o.polygon for o in scenario.obstacles], scenario.bounds, grid
    )
    return scenario, cspace


def _border_free_cells(free: np.ndarray) -> np.ndarray:
    """Free cells with a blocked (or off-grid) orthogonal neighbour."""
    padded = np.pad(free, ((1, 1), (1, 1), (0, 0)), constant_values=False)
    blocked_near = np.zeros_like(free)
    for axis, shift in ((0, 1), (0, -1), (1, 1), (1, -1)):
        blocked_near |= ~np.roll(padded, shift, axis=axis)[1:-1, 1:-1]
    for shift in (1, -1):
        blocked_near |= ~np.roll(free, shift, axis=2)
    return np.argwhere(free & blocked_near)


@pytest.mark.parametrize("name, cell, slices", CASES)
def test_free_cells_contain_no_colliding_pose(name, cell, slices):
    scenario, cspace = _cspace(name, cell, slices)
    grid = cspace.grid
    rng = np.random.default_rng(7)
    border = _border_free_cells(cspace.free)
    anywhere = np.argwhere(cspace.free)
    assert len(border) > 0 and len(anywhere) > 0
    cells = np.concatenate(
        [
            border[rng.integers(0, len(border), 40_000)],
            anywhere[rng.integers(0, len(anywhere), 10_000)],
        ]
    )
    half = np.array([grid.cell_size / 2, grid.cell_size / 2, grid.dtheta / 2])
    # Corners and faces of the cells too: the closed cell must be free.
    offsets = rng.uniform(-1, 1, (len(cells), 3))
    offsets[: len(cells) // 4] = np.sign(offsets[: len(cells) // 4])
    centres = np.stack(
        [
            grid.x0 + cells[:, 0] * grid.cell_size,
            grid.y0 + cells[:, 1] * grid.cell_size,
            grid.theta0 + cells[:, 2] * grid.dtheta,
        ],
        1,
    )
    poses = centres + offsets * half
    clearance = CollisionChecker.from_scenario(scenario).clearance(poses)
    worst = int(np.argmin(clearance))
    assert clearance[worst] >= -1e-9, f"pose {poses[worst]} in free cell {cells[worst]} collides"


@pytest.mark.parametrize("name, cell, slices", CASES[::2])
def test_cells_well_clear_of_everything_are_free(name, cell, slices):
    """Not needlessly conservative: a cell whose centre pose is clear by more
    than any part point can move within the cell must be marked free."""
    scenario, cspace = _cspace(name, cell, slices)
    grid = cspace.grid
    rng = np.random.default_rng(3)
    cells = np.stack([rng.integers(0, n, 200_000) for n in grid.shape], 1)
    centres = np.stack(
        [
            grid.x0 + cells[:, 0] * grid.cell_size,
            grid.y0 + cells[:, 1] * grid.cell_size,
            grid.theta0 + cells[:, 2] * grid.dtheta,
        ],
        1,
    )
    clearance = CollisionChecker.from_scenario(scenario).clearance(centres)
    reach = grid.cell_size / np.sqrt(2) + scenario.part.bounding_radius * grid.dtheta / 2
    clear = clearance > 1.1 * reach
    free = cspace.free[cells[:, 0], cells[:, 1], cells[:, 2]]
    assert clear.any()
    assert free[clear].all(), (
        f"{(~free[clear]).sum()} clear cells marked blocked, e.g. {centres[clear & ~free][:3]}"
    )


def test_goal_is_a_cell_centre():
    scenario, cspace = _cspace("peg_in_hole", 0.0025, 128)
    cell = cspace.grid.cell_of(scenario.goal)
    np.testing.assert_allclose(cspace.grid.centre(cell), scenario.goal, atol=1e-12)


def test_theta_wraps_in_cell_lookup():
    scenario, cspace = _cspace("l_shape_free_a", 0.02, 16)
    grid = cspace.grid
    a = grid.cell_of([0.1, 0.1, 0.01])
    b = grid.cell_of([0.1, 0.1, 0.01 + 2 * np.pi])
    c = grid.cell_of([0.1, 0.1, -2 * np.pi + 0.01])
    assert a == b == c


def test_compiled_hull_normals_match_the_reference_hull():
    from drake_push.planning.cspace import _hull_normals
    from drake_push.polygon import convex_hull, edge_normals

    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 8, 2))
    points[:10, 4:] = points[:10, :4]  # repeated points, as a slice's two ends can have
    order = np.lexsort((points[..., 1], points[..., 0]), axis=-1)
    normals = _hull_normals(np.take_along_axis(points, order[..., None], axis=1))
    for k in range(len(points)):
        got = np.unique(np.round(normals[k], 9), axis=0)
        expected = np.unique(np.round(edge_normals(convex_hull(points[k])), 9), axis=0)
        np.testing.assert_allclose(got, expected, atol=1e-9)


@pytest.mark.parametrize("name, cell, slices", CASES)
def test_surely_blocked_cells_hold_only_colliding_poses(name, cell, slices):
    """The inner C-space used to prove infeasibility: every pose in a cell it
    marks blocked collides (corners and faces of the cells included)."""
    from drake_push.planning.cspace import build_surely_blocked

    scenario, cspace = _cspace(name, cell, slices)
    grid = cspace.grid
    blocked = build_surely_blocked(
        scenario.part, [o.polygon for o in scenario.obstacles], scenario.bounds, grid
    )
    assert blocked.any() and not blocked.all()
    assert not (blocked & cspace.free).any()  # inner inside outer
    rng = np.random.default_rng(11)
    cells = np.argwhere(blocked)
    cells = cells[rng.integers(0, len(cells), 40_000)]
    offsets = rng.uniform(-1, 1, (len(cells), 3))
    offsets[: len(cells) // 4] = np.sign(offsets[: len(cells) // 4])
    half = np.array([grid.cell_size / 2, grid.cell_size / 2, grid.dtheta / 2])
    centres = np.stack(
        [
            grid.x0 + cells[:, 0] * grid.cell_size,
            grid.y0 + cells[:, 1] * grid.cell_size,
            grid.theta0 + cells[:, 2] * grid.dtheta,
        ],
        1,
    )
    clearance = CollisionChecker.from_scenario(scenario).clearance(centres + offsets * half)
    assert clearance.max() < 0, (
        f"a pose in a surely blocked cell is free (clearance {clearance.max():.2e})"
    )


def test_erosion_of_a_square():
    from drake_push.planning.cspace import erode_convex

    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(
        np.sort(erode_convex(square, 0.1), axis=0), np.sort(square * 0.8 + 0.1, axis=0)
    )
    assert erode_convex(square, 0.5) is None
