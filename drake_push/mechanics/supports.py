"""Pressure distributions: where the part rests on the table and how hard.

The paper's model of an uncertain support is a randomly varying three-point
pressure distribution. Sampled here physically consistently: three points in
the part's footprint whose loads are positive, sum to the weight and balance
about the centre of mass, so the loads are the centre of mass's barycentric
weights in their triangle (the only balanced loads on three points; the same
load shares three stiff feet under a rigid part take, see the project's Drake
notes). A uniform distribution (a fine grid of equal supports) is offered for
comparison with published experiments on uniform parts (Yu et al. 2016).

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drake_push.polygon import Polygon, convex_hull
from drake_push.streams import Stream

#: Rejection rule for degenerate triangles: a sample is kept only if every
#: barycentric weight of the centre of mass is at least this (no support
#: carries less than this share of the weight, so the triangle is neither
#: thin around the centre of mass nor has a nearly idle support) ...
MIN_LOAD_SHARE = 0.05
#: ... and the triangle's area is at least this fraction of the footprint's.
MIN_AREA_FRACTION = 0.02
#: Feet are drawn more strictly than the controllers' model distributions:
#: the pusher's force, above the table, and the feet's friction, on it, make
#: a tipping moment; with every foot carrying at least a fifth of the weight
#: the centre of mass sits far enough inside the feet's triangle that pushes
#: do not unload a foot (at 0.12, feet lifted and parts rocked by 1-6 deg).
FOOT_MIN_LOAD_SHARE = 0.2
FOOT_MIN_AREA_FRACTION = 0.15
#: The centre of mass lies at least this far (m) inside every side of the
#: feet's triangle, or a fifth of the footprint's least width if that is
#: less (:func:`foot_edge_distance`). A horizontal push ``F`` at height
#: ``h`` above the feet tips the part over a side ``d`` from the centre of
#: mass once ``F h > m g d``; the pusher touches about ``h = 8 mm`` up, so
#: at ``d = 5 mm`` it takes twice the force that slides the part at mu 0.3.
#: A thin triangle (``d`` of 2 mm on a 3 cm bar) tipped the part under
#: ordinary pushes.
FOOT_MIN_EDGE_DISTANCE = 0.005


@dataclass(frozen=True)
class SupportDistribution:
    """Point supports and their normal loads, in the part frame.

    Attributes:
        points: ``(..., N, 2)`` support positions.
        loads: ``(..., N)`` normal loads (newtons, or any common scale).
    """

    points: np.ndarray
    loads: np.ndarray

    @property
    def centre_of_friction(self) -> np.ndarray:
        """``(..., 2)`` load-weighted mean of the supports."""
        w = self.loads / self.loads.sum(axis=-1, keepdims=True)
        return np.einsum("...n,...nd->...d", w, self.points)

    def __len__(self) -> int:
        return 1 if self.points.ndim == 2 else int(np.prod(self.points.shape[:-2]))


def barycentric(points: np.ndarray, target: npt.ArrayLike) -> np.ndarray:
    """Barycentric coordinates of ``target`` (2,) in triangles ``points`` (..., 3, 2)."""
    p = np.asarray(points, dtype=np.float64)
    q = np.asarray(target, dtype=np.float64)
    a, b, c = p[..., 0, :], p[..., 1, :], p[..., 2, :]
    det = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (c[..., 0] - a[..., 0]) * (
        b[..., 1] - a[..., 1]
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = (
            (q[0] - a[..., 0]) * (c[..., 1] - a[..., 1])
            - (c[..., 0] - a[..., 0]) * (q[1] - a[..., 1])
        ) / det
        l2 = (
            (b[..., 0] - a[..., 0]) * (q[1] - a[..., 1])
            - (q[0] - a[..., 0]) * (b[..., 1] - a[..., 1])
        ) / det
    return np.stack([1.0 - l1 - l2, l1, l2], axis=-1)


def sample_points_in(polygon: Polygon, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points uniform over the polygon (rejection from its bounding box)."""
    lo = polygon.vertices.min(axis=0)
    hi = polygon.vertices.max(axis=0)
    out = np.empty((0, 2))
    while len(out) < count:
        need = count - len(out)
        candidates = lo + (hi - lo) * rng.random((2 * need + 16, 2))
        out = np.concatenate([out, candidates[polygon.contains(candidates)]])
    return out[:count]


def sample_three_point_supports(
    polygon: Polygon,
    count: int,
    rng: np.random.Generator,
    weight: float = 1.0,
    centre_of_mass: npt.ArrayLike | None = None,
    min_load_share: float = MIN_LOAD_SHARE,
    min_area_fraction: float = MIN_AREA_FRACTION,
    min_edge_distance: float = 0.0,
) -> SupportDistribution:
    """Random balanced three-point pressure distributions.

    Each sample draws three points uniformly over the footprint and takes as
    loads ``weight`` times the centre of mass's barycentric coordinates in
    their triangle, so the loads are positive, sum to the weight and balance
    about the centre of mass. Samples whose triangle does not contain the
    centre of mass with every barycentric weight at least ``min_load_share``,
    or whose area is under ``min_area_fraction`` of the footprint, or whose
    sides pass closer than ``min_edge_distance`` to the centre of mass, are
    rejected and redrawn (degenerate, nearly collinear supports make the
    motion indeterminate; a side near the centre of mass lets the part tip
    over it).

    Args:
        polygon: the part's footprint, part frame.
        count: number of distributions.
        rng: the random generator (seed it for reproducible draws).
        weight: total normal load.
        centre_of_mass: defaults to the polygon's area centroid.
        min_load_share: rejection threshold on the smallest load share.
        min_area_fraction: rejection threshold on the triangle's area.
        min_edge_distance: rejection threshold on the centre of mass's
            distance to the triangle's sides (m).

    Returns:
        ``points (count, 3, 2)`` and ``loads (count, 3)``.

    Example:
        >>> from drake_push.shapes import shape
        >>> d = sample_three_point_supports(shape("L"), 5, np.random.default_rng(0))
        >>> bool(np.allclose(d.centre_of_friction, shape("L").centroid))
        True
    """
    com = polygon.centroid if centre_of_mass is None else np.asarray(centre_of_mass, float)
    if min_load_share >= 1.0 / 3.0:
        raise ValueError("min_load_share must be below 1/3")
    points = np.empty((0, 3, 2))
    loads = np.empty((0, 3))
    attempts = 0
    while len(points) < count:
        attempts += 1
        if attempts > 1000:
            raise RuntimeError(
                "could not sample balanced three-point supports: is the centre of mass "
                "inside the footprint's convex hull?"
            )
        need = count - len(points)
        trial = sample_points_in(polygon, 3 * (8 * need + 32), rng).reshape(-1, 3, 2)
        lam = barycentric(trial, com)
        e1 = trial[:, 1] - trial[:, 0]
        e2 = trial[:, 2] - trial[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        ok = np.all(lam >= min_load_share, axis=1) & (area >= min_area_fraction * polygon.area)
        if min_edge_distance > 0:
            # The distance to the side opposite foot i is lam_i times that
            # foot's altitude, 2 area / |opposite side|.
            opposite = np.linalg.norm(trial[:, [2, 0, 1]] - trial[:, [1, 2, 0]], axis=2)
            distance = lam * (2.0 * area)[:, None] / np.maximum(opposite, 1e-300)
            ok &= np.all(distance >= min_edge_distance, axis=1)
        points = np.concatenate([points, trial[ok]])
        loads = np.concatenate([loads, weight * lam[ok]])
    return SupportDistribution(points[:count], loads[:count])


def sample_feet(
    polygon: Polygon, seed: int, index: int = 0, *, stream: int = Stream.SUPPORTS
) -> SupportDistribution:
    """The three support feet (part frame) of set ``index`` of episode
    ``seed``: one balanced three-point distribution drawn, with the stricter
    ``FOOT_MIN_*`` rejection rules, from ``default_rng([seed, stream])``
    (``[seed, stream, index]`` for ``index > 0``). ``stream``: the random
    stream (:class:`~drake_push.streams.Stream`; the episode's feet by
    default, the trials' have their own).

    Returns:
        ``points (3, 2)`` and ``loads (3,)``, the loads summing to 1.

    Example:
        >>> from drake_push.shapes import shape
        >>> feet = sample_feet(shape("L"), 0, stream=1)
        >>> feet.points.shape, bool(np.isclose(feet.loads.sum(), 1.0))
        ((3, 2), True)
    """
    words = [int(seed), int(stream)] + ([int(index)] if index else [])
    rng = np.random.default_rng(words)
    d = sample_three_point_supports(
        polygon,
        1,
        rng,
        weight=1.0,
        min_load_share=FOOT_MIN_LOAD_SHARE,
        min_area_fraction=FOOT_MIN_AREA_FRACTION,
        min_edge_distance=foot_edge_distance(polygon),
    )
    return SupportDistribution(d.points[0], d.loads[0])


def least_width(polygon: Polygon) -> float:
    """The footprint's least width (m): the smallest distance between two
    parallel lines enclosing it, attained with one of them along a side of
    its convex hull."""
    points = convex_hull(polygon.vertices)
    widths = []
    for a, b in zip(points, np.roll(points, -1, axis=0)):
        edge = b - a
        length = float(np.hypot(*edge))
        if length > 0:
            normal = np.array([-edge[1], edge[0]]) / length
            widths.append(float(np.ptp((points - a) @ normal)))
    return min(widths)


def foot_edge_distance(polygon: Polygon) -> float:
    """How far inside the feet's triangle the centre of mass must lie (m):
    :data:`FOOT_MIN_EDGE_DISTANCE`, or a fifth of the footprint's least
    width for a part too narrow for that."""
    return min(FOOT_MIN_EDGE_DISTANCE, 0.2 * least_width(polygon))


def uniform_supports(
    polygon: Polygon, resolution: int = 20, weight: float = 1.0
) -> SupportDistribution:
    """Uniform pressure: equal supports at the centres of a square grid's
    cells inside the footprint.

    Args:
        polygon: the part's footprint, part frame.
        resolution: grid cells along the footprint's longer side.
        weight: total normal load, shared equally.

    Returns:
        ``points (N, 2)`` and ``loads (N,)``.
    """
    lo = polygon.vertices.min(axis=0)
    hi = polygon.vertices.max(axis=0)
    h = float((hi - lo).max()) / resolution
    xs = np.arange(lo[0] + h / 2, hi[0], h)
    ys = np.arange(lo[1] + h / 2, hi[1], h)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    grid = grid[polygon.contains(grid)]
    return SupportDistribution(grid, np.full(len(grid), weight / len(grid)))
