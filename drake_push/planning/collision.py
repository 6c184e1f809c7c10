"""Exact collision checks of the part against obstacles and the table's bounds.

The oracle for the grid C-space (tests sample poses in cells marked free and
check them here) and the state checker of the sampling-based baseline.
Interiors overlapping is a collision; touching is not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from drake_push.planning.compiled import Kernel
from drake_push.polygon import Polygon, convex_separation, transform_points_batch

_clearance_many = Kernel("clearance_many")
_segments_clear = Kernel("segments_clear")


class CollisionChecker:
    """Signed clearance of the part at many poses at once.

    Args:
        part: the part's polygon in its own frame.
        obstacles: obstacle polygons in the world frame.
        bounds: ``(xmin, ymin, xmax, ymax)`` of the table; the part must stay inside.
    """

    def __init__(self, part: Polygon, obstacles: Sequence[Polygon], bounds: Sequence[float]):
        self.part = part
        self.part_pieces = [np.asarray(p) for p in part.convex_pieces]
        self.obstacle_pieces = [np.asarray(p) for o in obstacles for p in o.convex_pieces]
        self.bounds = tuple(float(b) for b in bounds)
        # The same polygons as rows, for the compiled clearance.
        self._vertices = np.array(part.vertices, dtype=np.float64)  # writable, as the kernel wants
        self._pieces, self._piece_ends = _rows(self.part_pieces)
        self._obstacles, self._obstacle_ends = _rows(self.obstacle_pieces)
        self._bounds = np.array(self.bounds)

    @classmethod
    def from_scenario(cls, scenario) -> CollisionChecker:
        return cls(scenario.part, [o.polygon for o in scenario.obstacles], scenario.bounds)

    def clearance(self, poses: npt.ArrayLike) -> np.ndarray:
        """(M,) lower bound on the part's distance to obstacles and walls at
        each pose ``[x, y, theta]``; negative when it penetrates (interiors
        overlap) or sticks out of the table."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        world = transform_points_batch(self.part.vertices, poses)
        xmin, ymin, xmax, ymax = self.bounds
        result = np.minimum(
            np.minimum(world[..., 0].min(1) - xmin, xmax - world[..., 0].max(1)),
            np.minimum(world[..., 1].min(1) - ymin, ymax - world[..., 1].max(1)),
        )
        for piece in self.part_pieces:
            placed = transform_points_batch(piece, poses)
            for obstacle in self.obstacle_pieces:
                result = np.minimum(result, convex_separation(placed, obstacle[None]))
        return result

    def compiled_clearance(self, poses: npt.ArrayLike) -> np.ndarray:
        """:meth:`clearance` computed by one compiled loop over the poses
        (:func:`drake_push.planning.kernels.clearance_many`), about ten
        times faster on the planner's batches of segment samples (1.5 us a
        pose among clutter_t's 5 obstacle pieces, the T's 2). The same arithmetic in
        the same order: equal bit for bit on every pose tested
        (``tests/test_planner.py``), though the compilers do not promise it.
        The planner's connections use it for every value they compare (a
        pose's own clearance and its segment's samples alike); the pose
        filter and the trials keep :meth:`clearance`."""
        poses = np.array(poses, dtype=np.float64).reshape(-1, 3)  # a writable copy
        out = np.empty(len(poses))
        _clearance_many(
            poses, self._vertices, self._pieces, self._piece_ends, self._obstacles,
            self._obstacle_ends, self._bounds, out,
        )  # fmt: skip
        return out

    def segments_clear(
        self, pose: npt.ArrayLike, deltas: np.ndarray, steps: np.ndarray, floor: float
    ) -> np.ndarray:
        """(M,) whether the part keeps a clearance of at least ``floor`` at
        every one of the ``steps[m] + 1`` evenly spaced samples (ends
        included) of the straight segment from ``pose`` by ``deltas[m]``:
        :meth:`compiled_clearance` of those samples, each segment given up at
        its first sample below ``floor``."""
        out = np.empty(len(deltas), dtype=np.bool_)
        _segments_clear(
            np.array(pose, dtype=np.float64).reshape(3), np.array(deltas, dtype=np.float64),
            np.array(steps, dtype=np.int64), float(floor), self._vertices, self._pieces,
            self._piece_ends, self._obstacles, self._obstacle_ends, self._bounds, out,
        )  # fmt: skip
        return out

    def in_collision(self, poses: npt.ArrayLike) -> np.ndarray:
        """(M,) True where the part overlaps an obstacle or leaves the table."""
        return self.clearance(poses) < 0.0

    def path_in_collision(self, path: npt.ArrayLike, max_step: float = 1e-3) -> bool:
        """Whether any configuration on the piecewise-linear ``path`` (K, 3)
        collides, sampled so that no point of the part moves more than
        ``max_step`` between consecutive samples."""
        return bool(self.in_collision(densify(path, self.part.bounding_radius, max_step)).any())


def densify(path: npt.ArrayLike, radius: float, max_step: float) -> np.ndarray:
    """Samples a piecewise-linear (x, y, theta) path so that no point within
    ``radius`` of the part's origin moves more than ``max_step`` between samples
    (a point moves at most |dp| + radius * |dtheta|)."""
    path = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        travel = np.hypot(d[0], d[1]) + radius * abs(d[2])
        n = max(1, int(np.ceil(travel / max_step)))
        s = np.arange(1, n + 1)[:, None] / n
        out.append(a + s * d)
    return np.concatenate(out)


def _rows(pieces: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Polygons stacked as rows, and where each one ends: (R, 2), (P + 1,)."""
    ends = np.zeros(len(pieces) + 1, dtype=np.int64)
    ends[1:] = np.cumsum([len(p) for p in pieces])
    rows = np.concatenate(pieces) if pieces else np.zeros((0, 2))
    return np.array(rows, dtype=np.float64), ends
