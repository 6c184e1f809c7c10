"""Exact collision checks of the part against obstacles and the table's bounds.

The oracle for the grid C-space (tests sample poses in cells marked free and
check them here) and the state checker of the sampling-based baseline.
Interiors overlapping is a collision; touching is not.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from drake_push.polygon import Polygon, convex_separation, transform_points_batch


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
