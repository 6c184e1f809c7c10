"""Which part of the pusher's path can be skipped rather than simulated.

Between two pushes the pusher lifts, travels and lowers while the part
rests: most of an episode's simulated time (about 0.9 s of the 1.4 s a push
took), and nothing happens in it. While the part is at rest and the
pusher's tip stays clear of everything it could touch, integrating that
move only moves the pusher; placing the pusher further along its path, at
the same instant, gives the same world. :func:`clear_window` finds when
along a path that holds.

It is a *simulation* shortcut, not something the robot decides: it is
judged on the true part pose (the plant's), which no controller sees. What
it must never skip is any moment where the pusher is within ``part_margin``
(the sensing margin the executor keeps from the estimated part) of the true
part, or near an obstacle or a rim, or while the part moves (the caller
checks that).

Pure numpy; imports no pydrake.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drake_push.control.actions import boundary_distance
from drake_push.polygon import Polygon, rotation

#: Spacing of the checked points along the path (m). Between two checked
#: points the disc may come half of it closer to something than at either,
#: so every clearance is asked for with that much to spare.
CHECK_STEP = 0.001
#: Clearance kept from obstacles and rims (m), beyond the disc's radius.
OBSTACLE_MARGIN = 0.001
#: The tip counts as above a solid when its bottom is this far above its top (m).
HEIGHT_MARGIN = 0.001


@dataclass(frozen=True)
class TransitWorld:
    """What the pusher's tip could touch, in the world frame.

    Attributes:
        part: the part's polygon (its own frame).
        part_pose: its true ``(x, y, theta)``.
        part_top: height of its top face above the table (m).
        obstacles: obstacle polygons (world frame).
        obstacle_height: their height (m).
        bounds: the table's ``(xmin, ymin, xmax, ymax)``; rims stand outside.
        rim_height: the rims' height (m).
        radius: the pusher's radius (m).
        part_margin: clearance kept from the true part (m): the sensing margin.
    """

    part: Polygon
    part_pose: tuple[float, float, float]
    part_top: float
    obstacles: tuple[Polygon, ...]
    obstacle_height: float
    bounds: tuple[float, float, float, float]
    rim_height: float
    radius: float
    part_margin: float

    def clear(self, points: np.ndarray) -> np.ndarray:
        """``(M,)`` whether the tip, its bottom at each ``(x, y, z)`` of
        ``points`` (M, 3), is clear by the margins (with ``CHECK_STEP / 2``
        to spare for the way between checked points)."""
        points = np.atleast_2d(np.asarray(points, dtype=np.float64))
        xy, z = points[:, :2], points[:, 2]
        spare = CHECK_STEP / 2
        ok = np.ones(len(points), dtype=bool)
        low = z < self.part_top + HEIGHT_MARGIN
        if low.any():
            pose = np.asarray(self.part_pose, dtype=np.float64)
            local = (xy[low] - pose[:2]) @ rotation(pose[2])  # into the part frame
            far = boundary_distance(self.part, local) >= self.radius + self.part_margin + spare
            ok[low] &= far & ~self.part.contains(local)
        low = z < self.obstacle_height + HEIGHT_MARGIN
        if low.any():
            need = self.radius + OBSTACLE_MARGIN + spare
            for obstacle in self.obstacles:
                q = xy[low]
                ok[low] &= (boundary_distance(obstacle, q) >= need) & ~obstacle.contains(q)
        low = z < self.rim_height + HEIGHT_MARGIN
        if low.any():
            xmin, ymin, xmax, ymax = self.bounds
            need = self.radius + OBSTACLE_MARGIN + spare
            x, y = xy[low, 0], xy[low, 1]
            ok[low] &= (
                (x >= xmin + need) & (x <= xmax - need) & (y >= ymin + need) & (y <= ymax - need)
            )
        return ok


def clear_window(
    waypoints: Sequence[tuple[float, float, float, float]],
    start: float,
    end: float,
    world: TransitWorld,
    shortest: float = 0.0,
    step: float = CHECK_STEP,
) -> tuple[float, float] | None:
    """The first stretch of time ``[a, b]`` within ``[start, end]``, at
    least ``shortest`` long, over which the pusher following the piecewise
    linear ``waypoints`` (``(t, x, y, z)`` corners) stays clear of
    everything in ``world``; ``None`` when there is none.

    >>> from drake_push.shapes import shape
    >>> world = TransitWorld(shape("square"), (0.0, 0.0, 0.0), 0.03, (), 0.05,
    ...                      (-1.0, -1.0, 1.0, 1.0), 0.02, 0.005, 0.012)
    >>> # Lift from beside the part, travel over it, lower onto its far side.
    >>> path = [(0, -0.2, 0, 0.002), (1, -0.2, 0, 0.06), (2, 0.2, 0, 0.06), (3, 0.2, 0, 0.002)]
    >>> clear_window(path, 0.0, 3.0, world)
    (0.0, 3.0)
    >>> # Lowered onto the part instead: clear until it comes within the margin.
    >>> path[-1] = (3, 0.0, 0.0, 0.002)
    >>> [round(t, 3) for t in clear_window(path, 0.0, 3.0, world)]
    [0.0, 2.684]
    >>> # Lifted from right beside the part: clear once above its top.
    >>> path = [(0, 0.05, 0, 0.002), (1, 0.05, 0, 0.06), (2, 0.2, 0, 0.06)]
    >>> [round(t, 3) for t in clear_window(path, 0.0, 2.0, world)]
    [0.5, 2.0]
    """
    times = np.array([w[0] for w in waypoints], dtype=np.float64)
    corners = np.array([w[1:] for w in waypoints], dtype=np.float64)
    if end <= start:
        return None
    # The checked instants: every corner inside the window and points at
    # most `step` apart along each piece of the path.
    instants = [start]
    for i in range(len(times) - 1):
        a, b = max(times[i], start), min(times[i + 1], end)
        if b <= a:
            continue
        span = times[i + 1] - times[i]
        length = np.linalg.norm(corners[i + 1] - corners[i]) * (b - a) / span
        count = max(1, int(np.ceil(length / step)))
        instants.extend(np.linspace(a, b, count + 1)[1:])
    if instants[-1] < end:
        instants.append(end)
    instants = np.asarray(instants)
    points = np.column_stack([np.interp(instants, times, corners[:, k]) for k in range(3)])
    ok = world.clear(points)
    # Runs of clear instants: [first, last] index pairs.
    edges = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    for first, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        a, b = float(instants[first]), float(instants[stop - 1])
        if b - a >= shortest and b > a:
            return a, b
    return None


__all__ = ["CHECK_STEP", "TransitWorld", "clear_window"]
