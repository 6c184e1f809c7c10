"""The part's configuration space on a tessellated (x, y, theta) grid.

Per theta slice, each C-space obstacle is a Minkowski sum of an obstacle's
convex piece and the reflected, rotated convex piece of the part: the "trace"
construction of Guibas, Ramshaw & Stolfi (1983) and Lozano-Perez (1983), here
extended to the rotation over a whole slice and to the extent of a cell.

A cell (centre ``c``, slice ``[theta_k - dtheta/2, theta_k + dtheta/2]``) is
*free* only if every pose in the closed cell keeps the part clear of every
obstacle and inside the table. For a convex part piece ``P`` and obstacle
piece ``O`` the cell is blocked when ``c`` lies in

    C = O (+) -(hull(R(theta_lo) P u R(theta_hi) P) (+) D(eps)) (+) Q,

where ``D(eps)`` is a disc of radius ``eps = r_max (1 - cos(dtheta / 2))``
(how far a point at radius ``r_max`` strays from the chord between its end
positions) and ``Q`` the cell's square. ``C`` is convex; we test ``c``
against its supporting half-planes ``n . c <= h_C(n)``, with
``h_C(n) = h_O(n) + h_H(-n) + eps |n| + (|n_x| + |n_y|) s / 2``, for the
facet normals of ``O``, of both rotated copies of ``P``, of ``Q``, and a fan
of extra directions. Any set of directions gives a superset of ``C``, so the
test is conservative whatever directions are used; these make it tight.

Only the C-space construction and the raster live here; the search is in
:mod:`drake_push.planning.search`. Pure numpy, with loops compiled by numba
(:mod:`drake_push.planning.kernels`); no pydrake.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drake_push.planning.compiled import Kernel
from drake_push.planning.memory import check_memory, cspace_bytes
from drake_push.polygon import Polygon, convex_hull, edge_normals, rotation, signed_area

#: Extra half-plane directions per C-obstacle, beyond the facet normals.
EXTRA_DIRECTIONS = 16
#: Distances within this of a C-obstacle's boundary count as blocked.
_SAFETY = 1e-9


@dataclass(frozen=True)
class Grid:
    """A regular (x, y, theta) grid. Cell ``(i, j, k)`` is centred at
    ``(x0 + i s, y0 + j s, theta0 + k dtheta)``; theta wraps round.

    The grid is anchored so that the goal pose is a cell centre.
    """

    x0: float
    y0: float
    theta0: float
    cell_size: float
    shape: tuple[int, int, int]

    @property
    def dtheta(self) -> float:
        return 2.0 * np.pi / self.shape[2]

    @property
    def size(self) -> int:
        return math.prod(int(n) for n in self.shape)  # Python ints: no int64 wrap-around

    def xs(self) -> np.ndarray:
        return self.x0 + self.cell_size * np.arange(self.shape[0])

    def ys(self) -> np.ndarray:
        return self.y0 + self.cell_size * np.arange(self.shape[1])

    def thetas(self) -> np.ndarray:
        return self.theta0 + self.dtheta * np.arange(self.shape[2])

    def cell_of(self, pose: Sequence[float]) -> tuple[int, int, int] | None:
        """The cell whose closed region contains ``pose`` (nearest centre), or
        ``None`` if that falls outside the grid."""
        i = int(np.floor((pose[0] - self.x0) / self.cell_size + 0.5))
        j = int(np.floor((pose[1] - self.y0) / self.cell_size + 0.5))
        k = int(np.floor((pose[2] - self.theta0) / self.dtheta + 0.5)) % self.shape[2]
        if 0 <= i < self.shape[0] and 0 <= j < self.shape[1]:
            return i, j, k
        return None

    def centre(self, cell: Sequence[int]) -> np.ndarray:
        i, j, k = cell
        return np.array(
            [
                self.x0 + i * self.cell_size,
                self.y0 + j * self.cell_size,
                self.theta0 + k * self.dtheta,
            ]
        )

    def flat(self, cell: Sequence[int]) -> int:
        i, j, k = cell
        return (i * self.shape[1] + j) * self.shape[2] + k

    def unflat(self, index: int) -> tuple[int, int, int]:
        ny, nk = self.shape[1], self.shape[2]
        return index // (ny * nk), (index // nk) % ny, index % nk


def make_grid(
    bounds: Sequence[float], cell_size: float, theta_slices: int, anchor: Sequence[float]
) -> Grid:
    """A grid over the table's ``bounds`` with ``anchor`` (the goal) a cell centre."""
    xmin, ymin, xmax, ymax = bounds
    ax, ay, at = anchor
    i0 = np.floor((ax - xmin) / cell_size)
    j0 = np.floor((ay - ymin) / cell_size)
    x0, y0 = ax - i0 * cell_size, ay - j0 * cell_size
    nx = int(np.floor((xmax - x0) / cell_size)) + 1
    ny = int(np.floor((ymax - y0) / cell_size)) + 1
    return Grid(float(x0), float(y0), float(at), float(cell_size), (nx, ny, int(theta_slices)))


@dataclass(frozen=True)
class CSpace:
    """The free cells of a grid for one part among obstacles.

    Attributes:
        grid: the tessellation.
        free: (nx, ny, n_theta) bool, True where every pose in the cell is
            collision-free and on the table.
        build_time_s: wall time spent building it.
    """

    grid: Grid
    free: np.ndarray
    build_time_s: float

    def is_free(self, pose: Sequence[float]) -> bool:
        cell = self.grid.cell_of(pose)
        return cell is not None and bool(self.free[cell])


def _slice_sweeps(piece: np.ndarray, grid: Grid):
    """A convex part piece swept over each theta slice.

    Returns:
        vertices (K, 2n, 2) of the piece at both ends of each slice, the
        outward facet normals of their convex hull (K, m, 2; padded by
        repeating a normal), and ``eps``, how far the arc between the ends
        strays outside the hull.
    """
    lo = grid.thetas() - grid.dtheta / 2
    hi = grid.thetas() + grid.dtheta / 2
    rotated = []
    for angle in (lo, hi):
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        x, y = piece[None, :, 0], piece[None, :, 1]
        rotated.append(np.stack([c * x - s * y, s * x + c * y], -1))
    ends = np.concatenate(rotated, 1)
    # The hull's facets are edges of either copy or "bridges" between them
    # (not always joining a vertex to its own rotated copy), so take them
    # from the hull itself.
    order = np.lexsort((ends[..., 1], ends[..., 0]), axis=-1)
    normals = _hull_normals(np.take_along_axis(ends, order[..., None], axis=1))
    eps = float(np.linalg.norm(piece, axis=1).max()) * (1.0 - np.cos(grid.dtheta / 2))
    return ends, normals, eps


#: Outward unit facet normals of the convex hull of each row of a (K, n, 2)
#: array, each row sorted by x then y (compiled; see
#: :mod:`drake_push.planning.kernels`).
_hull_normals = Kernel("_hull_normals")


def _wall_mask(sweeps, bounds: Sequence[float], grid: Grid) -> np.ndarray:
    """(nx, ny, K) True where the part, swept over the cell, stays on the table."""
    half = grid.cell_size / 2
    K = grid.shape[2]
    reach = np.full((K, 4), -np.inf)  # max of +x, -x, +y, -y extents per slice
    for sweep, _, eps in sweeps:
        ext = np.stack(
            [
                sweep[..., 0].max(1),
                -sweep[..., 0].min(1),
                sweep[..., 1].max(1),
                -sweep[..., 1].min(1),
            ],
            1,
        )
        reach = np.maximum(reach, ext + eps)
    xmin, ymin, xmax, ymax = bounds
    xs, ys = grid.xs(), grid.ys()
    ok_x = (xs[:, None] - half - reach[None, :, 1] > xmin + _SAFETY) & (
        xs[:, None] + half + reach[None, :, 0] < xmax - _SAFETY
    )  # (nx, K)
    ok_y = (ys[:, None] - half - reach[None, :, 3] > ymin + _SAFETY) & (
        ys[:, None] + half + reach[None, :, 2] < ymax - _SAFETY
    )  # (ny, K)
    return ok_x[:, None, :] & ok_y[None, :, :]


def cobstacle_halfplanes(
    obstacle_piece: np.ndarray, part_piece: np.ndarray, grid: Grid, sweep=None
) -> tuple[np.ndarray, np.ndarray]:
    """Supporting half-planes of each slice's cell-grown C-obstacle.

    ``sweep`` is ``_slice_sweeps(part_piece, grid)``, if already computed.

    Returns:
        normals (K, M, 2) and offsets (K, M): the cell centre ``c`` is blocked
        in slice ``k`` when ``normals[k] @ c <= offsets[k]`` for every row.
    """
    K = grid.shape[2]
    sweep, sweep_normals, eps = _slice_sweeps(part_piece, grid) if sweep is None else sweep
    fan = np.arange(EXTRA_DIRECTIONS) * 2 * np.pi / EXTRA_DIRECTIONS + np.pi / EXTRA_DIRECTIONS
    fixed = np.concatenate(
        [
            edge_normals(obstacle_piece),
            np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]),
            np.stack([np.cos(fan), np.sin(fan)], 1),
        ]
    )
    normals = np.concatenate([np.broadcast_to(fixed, (K,) + fixed.shape), -sweep_normals], 1)
    h_obstacle = np.einsum("kmd,vd->kmv", normals, obstacle_piece).max(-1)
    h_sweep = np.einsum("kmd,kvd->kmv", -normals, sweep).max(-1)
    h_square = (np.abs(normals[..., 0]) + np.abs(normals[..., 1])) * grid.cell_size / 2
    return normals, h_obstacle + h_sweep + eps + h_square + _SAFETY


#: Marks blocked every cell centre inside each convex polygon (given as
#: half-planes) of its slice (compiled; see :mod:`drake_push.planning.kernels`).
_raster = Kernel("_raster")


def build_cspace(
    part: Polygon, obstacles: Sequence[Polygon], bounds: Sequence[float], grid: Grid
) -> CSpace:
    """Marks each cell of ``grid`` free or blocked (conservatively).

    Args:
        part: the part in its own frame (rotated about that frame's origin).
        obstacles: fixed obstacle polygons in the world.
        bounds: table ``(xmin, ymin, xmax, ymax)``; walls the part stays inside.
        grid: the tessellation, see :func:`make_grid`.
    """
    started = time.perf_counter()
    _check_grid_memory(part, obstacles, grid)
    part_pieces = [np.asarray(p) for p in part.convex_pieces]
    sweeps = [_slice_sweeps(piece, grid) for piece in part_pieces]
    free = _wall_mask(sweeps, bounds, grid)
    free = np.ascontiguousarray(free)
    all_normals, all_offsets = [], []
    for obstacle in obstacles:
        for obstacle_piece in obstacle.convex_pieces:
            for part_piece, sweep in zip(part_pieces, sweeps):
                n, h = cobstacle_halfplanes(np.asarray(obstacle_piece), part_piece, grid, sweep)
                all_normals.append(n)
                all_offsets.append(h)
    _raster_all(free, all_normals, all_offsets, grid)
    return CSpace(grid, free, time.perf_counter() - started)


def describe_grid(grid: Grid) -> str:
    """``'1 mm / 64-slice grid (801 x 801 x 64 cells)'``, for messages."""
    nx, ny, nk = grid.shape
    return f"{grid.cell_size * 1000:g} mm / {nk}-slice grid ({nx:,} x {ny:,} x {nk:,} cells)"


def _check_grid_memory(part: Polygon, obstacles: Sequence[Polygon], grid: Grid) -> None:
    """Refuses, before allocating, a C-space over the memory budget."""
    check_memory(
        cspace_bytes(part, obstacles, grid.shape),
        f"the C-space of a {describe_grid(grid)}",
        "use a coarser cell size or fewer theta slices",
    )


def _raster_all(free: np.ndarray, all_normals: list, all_offsets: list, grid: Grid) -> None:
    """Marks blocked the cell centres inside each slice's convex polygons,
    given per polygon group as (K, M, 2) normals and (K, M) offsets."""
    if not all_normals:
        return
    width = max(n.shape[1] for n in all_normals)
    # Pad with 0 . c <= 1 rows, which every point satisfies.
    normals = np.concatenate(
        [np.pad(n, ((0, 0), (0, width - n.shape[1]), (0, 0))) for n in all_normals]
    )
    offsets = np.concatenate(
        [np.pad(h, ((0, 0), (0, width - h.shape[1])), constant_values=1.0) for h in all_offsets]
    )
    slices = np.tile(np.arange(grid.shape[2]), len(all_normals))
    _raster(free, normals, offsets, grid.x0, grid.y0, grid.cell_size, slices)


def erode_convex(piece: np.ndarray, distance: float) -> np.ndarray | None:
    """A convex CCW polygon with every edge moved inward by ``distance``
    (its erosion by a disc), or ``None`` if nothing of non-zero area is left."""
    normals = edge_normals(piece)
    offsets = np.einsum("md,md->m", normals, piece) - distance
    scale = 4 * (np.abs(piece).max() + distance + 1.0)
    polygon = np.array([[-scale, -scale], [scale, -scale], [scale, scale], [-scale, scale]])
    for n, h in zip(normals, offsets):  # Sutherland-Hodgman clipping
        side = polygon @ n - h
        out = []
        for i in range(len(polygon)):
            a, b = polygon[i], polygon[(i + 1) % len(polygon)]
            sa, sb = side[i], side[(i + 1) % len(polygon)]
            if sa <= 0:
                out.append(a)
            if (sa < 0 < sb) or (sb < 0 < sa):
                out.append(a + (b - a) * (sa / (sa - sb)))
        if len(out) < 3:
            return None
        polygon = np.array(out)
    hull = convex_hull(polygon)
    if len(hull) < 3 or signed_area(hull) <= 1e-18:
        return None
    return hull


def build_surely_blocked(
    part: Polygon, obstacles: Sequence[Polygon], bounds: Sequence[float], grid: Grid
) -> np.ndarray:
    """(nx, ny, K) True where *every* pose in the cell collides: the inner
    counterpart of :func:`build_cspace`, for proving that no path exists.

    Over a slice, every point ``x`` of ``R(theta_k) P`` eroded by
    ``delta = r_max dtheta / 2`` stays inside the rotated piece, so that eroded
    piece ``A_k`` is inside the part at every angle of the slice. A cell is
    surely blocked when its centre lies in ``(O (+) -A_k) (-) Q`` (strictly)
    for some pair of pieces, or when ``A_k`` sticks out of the table from
    anywhere in the cell. Any continuous collision-free path passes through
    a chain of 26-adjacent cells none of which is surely blocked, so if the
    start's and the goal's cells are not connected through such cells there
    is no collision-free path at all.
    """
    _check_grid_memory(part, obstacles, grid)
    K = grid.shape[2]
    half = grid.cell_size / 2
    thetas = grid.thetas()
    c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
    blocked = np.zeros(grid.shape, dtype=bool)
    xmin, ymin, xmax, ymax = bounds
    xs, ys = grid.xs(), grid.ys()
    all_normals, all_offsets = [], []
    for piece in part.convex_pieces:
        piece = np.asarray(piece)
        delta = float(np.linalg.norm(piece, axis=1).max()) * grid.dtheta / 2
        eroded = erode_convex(piece, delta)
        if eroded is None:
            continue
        x, y = eroded[None, :, 0], eroded[None, :, 1]
        A = np.stack([c * x - s * y, s * x + c * y], -1)  # (K, n, 2)
        # Off the table from every pose of the cell (one side suffices).
        blocked |= (xs[:, None] - half + A[..., 0].max(1)[None, :] > xmax + _SAFETY)[:, None, :]
        blocked |= (xs[:, None] + half + A[..., 0].min(1)[None, :] < xmin - _SAFETY)[:, None, :]
        blocked |= (ys[:, None] - half + A[..., 1].max(1)[None, :] > ymax + _SAFETY)[None, :, :]
        blocked |= (ys[:, None] + half + A[..., 1].min(1)[None, :] < ymin - _SAFETY)[None, :, :]
        n = edge_normals(eroded)
        rotated_normals = np.stack(
            [c * n[None, :, 0] - s * n[None, :, 1], s * n[None, :, 0] + c * n[None, :, 1]], -1
        )
        for obstacle in obstacles:
            for o in obstacle.convex_pieces:
                o = np.asarray(o)
                fixed = np.concatenate(
                    [edge_normals(o), np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])]
                )
                normals = np.concatenate(
                    [np.broadcast_to(fixed, (K,) + fixed.shape), -rotated_normals], 1
                )
                h = (
                    np.einsum("kmd,vd->kmv", normals, o).max(-1)
                    + np.einsum("kmd,kvd->kmv", -normals, A).max(-1)
                    - (np.abs(normals[..., 0]) + np.abs(normals[..., 1])) * half
                    - _SAFETY
                )
                all_normals.append(normals)
                all_offsets.append(h)
    free = np.ascontiguousarray(~blocked)
    _raster_all(free, all_normals, all_offsets, grid)
    return ~free


def exact_cobstacle(obstacle: Polygon, part: Polygon, theta: float) -> list[np.ndarray]:
    """The C-obstacle of ``obstacle`` for the part at one angle, as convex
    pieces (``O (+) -R(theta) P`` per pair of pieces): for pictures and tests."""
    out = []
    R = rotation(theta)
    for o in obstacle.convex_pieces:
        for p in part.convex_pieces:
            q = -(np.asarray(p) @ R.T)
            out.append(convex_hull((o[:, None, :] + q[None, :, :]).reshape(-1, 2)))
    return out
