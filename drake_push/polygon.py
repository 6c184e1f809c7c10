"""Planar polygons: validated, normalised, immutable values, and the convex
geometry the planner and the mechanics share.

A :class:`Polygon` is simple (not self-intersecting), has non-zero area, and
stores its vertices counter-clockwise, whatever order it was given. Non-convex
polygons are split into convex pieces (ear-clipping triangulation merged by
Hertel & Mehlhorn 1983) for the algorithms that need convex pieces: Minkowski
sums and separating-axis collision tests.

This module is pure numpy; it imports no pydrake.

Example:
    >>> square = Polygon([[0, 0], [0, 1], [1, 1], [1, 0]])  # clockwise in
    >>> square.area
    1.0
    >>> square.vertices[1].tolist()  # counter-clockwise out
    [1.0, 0.0]
    >>> Polygon([[0, 0], [1, 1], [1, 0], [0, 1]])
    Traceback (most recent call last):
    ...
    drake_push.polygon.PolygonError: edges 0 ((0, 0)-(1, 1)) and 2 ((1, 0)-(0, 1)) cross: the polygon is not simple
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property

import numpy as np
import numpy.typing as npt

from drake_push.angles import wrap_angle

#: An (N, 2) float array of points or polygon vertices.
Points = npt.NDArray[np.float64]

_EPS = 1e-12


class PolygonError(ValueError):
    """A polygon is not valid: too few vertices, not simple, or zero area."""


def _fmt(p: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in p) + ")"


def signed_area(vertices: Points) -> float:
    """Shoelace area of a closed polygon; positive when counter-clockwise."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _segments_intersect(p1, p2, q1, q2) -> bool:
    """Closed segments p1p2 and q1q2 share at least one point."""
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    scale = max(np.ptp(np.array([p1, p2, q1, q2]), axis=0).max(), 1.0)
    tol = _EPS * scale * scale
    if ((d1 > tol and d2 < -tol) or (d1 < -tol and d2 > tol)) and (
        (d3 > tol and d4 < -tol) or (d3 < -tol and d4 > tol)
    ):
        return True

    def on_segment(a, b, c, d) -> bool:  # c on segment ab, given d = cross
        return (
            abs(d) <= tol
            and min(a[0], b[0]) - tol <= c[0] <= max(a[0], b[0]) + tol
            and min(a[1], b[1]) - tol <= c[1] <= max(a[1], b[1]) + tol
        )

    return (
        on_segment(q1, q2, p1, d1)
        or on_segment(q1, q2, p2, d2)
        or on_segment(p1, p2, q1, d3)
        or on_segment(p1, p2, q2, d4)
    )


def validate_polygon(vertices: npt.ArrayLike) -> Points:
    """Checks a vertex list and returns it normalised to counter-clockwise.

    Repeated consecutive vertices (and a closing vertex equal to the first)
    are dropped; collinear vertices are kept.

    Raises:
        PolygonError: naming the vertex or edges at fault.
    """
    try:
        v = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise PolygonError(f"vertices must be [[x, y], ...] numbers: {error}") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise PolygonError(f"vertices must be a list of [x, y] pairs, got shape {v.shape}")
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if bad.size:
        raise PolygonError(f"vertex {bad[0]} {v[bad[0]].tolist()} is not finite")
    keep = np.ones(len(v), dtype=bool)
    if len(v) > 1:
        keep[1:] = np.any(v[1:] != v[:-1], axis=1)
    v = v[keep]
    if len(v) > 1 and np.all(v[0] == v[-1]):
        v = v[:-1]
    if len(v) < 3:
        raise PolygonError(f"a polygon needs at least 3 distinct vertices, got {len(v)}")
    n = len(v)
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # adjacent edges share a vertex
            if _segments_intersect(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                raise PolygonError(
                    f"edges {i} ({_fmt(v[i])}-{_fmt(v[(i + 1) % n])}) and {j} "
                    f"({_fmt(v[j])}-{_fmt(v[(j + 1) % n])}) cross: the polygon is not simple"
                )
    # Adjacent edges folding back onto each other also make it non-simple.
    for i in range(n):
        a, b, c = v[i - 1], v[i], v[(i + 1) % n]
        if abs(_cross(a, b, c)) <= _EPS and np.dot(b - a, c - b) < 0:
            raise PolygonError(f"the edges at vertex {i} {_fmt(b)} fold back on each other")
    area = signed_area(v)
    extent = float(np.ptp(v, axis=0).max())
    if abs(area) <= 1e-9 * extent * extent:
        raise PolygonError("the polygon has zero area")
    if area < 0:
        v = np.roll(v[::-1], 1, axis=0)  # keep vertex 0 first
    return v


def convex_hull(points: npt.ArrayLike) -> Points:
    """Counter-clockwise convex hull (Andrew's monotone chain), no collinear points."""
    p = np.unique(np.asarray(points, dtype=np.float64), axis=0)
    if len(p) <= 2:
        return p

    def half(seq):
        out: list[np.ndarray] = []
        for q in seq:
            while len(out) >= 2 and _cross(out[-2], out[-1], q) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _is_convex_ccw(v: Points) -> bool:
    a, b, c = np.roll(v, 1, axis=0), v, np.roll(v, -1, axis=0)
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - b[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - b[:, 0])
    return bool(np.all(cross >= -_EPS * max(np.ptp(v, axis=0).max() ** 2, 1e-30)))


def _point_in_triangle(p, a, b, c) -> bool:
    return _cross(a, b, p) >= 0 and _cross(b, c, p) >= 0 and _cross(c, a, p) >= 0


def triangulate(vertices: Points) -> list[tuple[int, int, int]]:
    """Ear-clipping triangulation of a simple counter-clockwise polygon.

    Returns triangles as counter-clockwise index triples into ``vertices``.
    """
    index = list(range(len(vertices)))
    triangles: list[tuple[int, int, int]] = []
    guard = 0
    while len(index) > 3:
        guard += 1
        if guard > 10 * len(vertices) ** 2:
            raise PolygonError("triangulation failed: is the polygon simple?")
        m = len(index)
        for t in range(m):
            i0, i1, i2 = index[t - 1], index[t], index[(t + 1) % m]
            a, b, c = vertices[i0], vertices[i1], vertices[i2]
            if _cross(a, b, c) <= _EPS * 1e-3:
                continue  # reflex or degenerate: not an ear
            if any(
                _point_in_triangle(vertices[j], a, b, c)
                for j in index
                if j not in (i0, i1, i2)
                and not np.all(vertices[j] == a)
                and not np.all(vertices[j] == b)
                and not np.all(vertices[j] == c)
            ):
                continue
            triangles.append((i0, i1, i2))
            index.pop(t)
            break
        else:
            # Only collinear triples remain: drop a collinear middle vertex.
            for t in range(m):
                a, b, c = (vertices[index[t - 1]], vertices[index[t]], vertices[index[(t + 1) % m]])
                if abs(_cross(a, b, c)) <= _EPS:
                    index.pop(t)
                    break
            else:
                raise PolygonError("triangulation failed: is the polygon simple?")
    triangles.append((index[0], index[1], index[2]))
    return triangles


def convex_decomposition(vertices: Points) -> list[Points]:
    """Splits a simple counter-clockwise polygon into convex pieces.

    Triangulates by ear clipping, then removes diagonals whose removal keeps
    both neighbours convex (Hertel & Mehlhorn 1983: at most 4x the minimum
    number of pieces). A convex polygon comes back as one piece.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if _is_convex_ccw(v):
        return [convex_hull(v)]
    pieces: list[list[int]] = [list(t) for t in triangulate(v)]
    merged = True
    while merged:
        merged = False
        for a in range(len(pieces)):
            for b in range(a + 1, len(pieces)):
                pa, pb = pieces[a], pieces[b]
                shared = _shared_edge(pa, pb)
                if shared is None:
                    continue
                union = _merge_along(pa, pb, shared)
                if _is_convex_ccw(v[union]):
                    pieces[a] = union
                    pieces.pop(b)
                    merged = True
                    break
            if merged:
                break
    return [convex_hull(v[p]) for p in pieces]


def _shared_edge(pa: list[int], pb: list[int]) -> tuple[int, int] | None:
    edges_b = {(pb[i], pb[(i + 1) % len(pb)]) for i in range(len(pb))}
    for i in range(len(pa)):
        u, w = pa[i], pa[(i + 1) % len(pa)]
        if (w, u) in edges_b:
            return u, w
    return None


def _merge_along(pa: list[int], pb: list[int], edge: tuple[int, int]) -> list[int]:
    u, w = edge
    ia = pa.index(w)  # walk pa from w round to u
    walk_a = [pa[(ia + k) % len(pa)] for k in range(len(pa))]
    ib = pb.index(u)  # walk pb from u round to w
    walk_b = [pb[(ib + k) % len(pb)] for k in range(len(pb))]
    return walk_a[:-1] + walk_b[:-1]


def rotation(theta: float) -> np.ndarray:
    """2x2 rotation matrix R(theta), counter-clockwise."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def displacement_in_frame(start: Sequence[float], end: Sequence[float]) -> np.ndarray:
    """``(dx, dy, dtheta)``: how a part moved from pose ``start`` to pose
    ``end`` (world ``[x, y, theta]``), in its frame at ``start`` (the
    forward tables' and the trials' displacement); ``dtheta`` wrapped to
    ``[-pi, pi)``.

    >>> displacement_in_frame([1.0, 0.0, np.pi / 2], [1.0, 0.5, np.pi / 2]).round(12).tolist()
    [0.5, 0.0, 0.0]
    """
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    world_delta = end - start
    world_delta[2] = wrap_angle(world_delta[2])
    delta_P = rotation(start[2]).T @ world_delta[:2]
    return np.array([delta_P[0], delta_P[1], world_delta[2]])


def transform_points(points: Points, pose: Sequence[float]) -> Points:
    """Points given in a frame at ``pose = [x, y, theta]``, expressed in the world."""
    return np.asarray(points) @ rotation(pose[2]).T + np.asarray(pose[:2], dtype=np.float64)


def transform_points_batch(points: Points, poses: npt.ArrayLike) -> np.ndarray:
    """(M, N, 2): ``points`` (N, 2) placed at each of ``poses`` (M, 3)."""
    q = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    c, s = np.cos(q[:, 2])[:, None], np.sin(q[:, 2])[:, None]
    x, y = points[None, :, 0], points[None, :, 1]
    return np.stack([c * x - s * y + q[:, :1], s * x + c * y + q[:, 1:2]], axis=-1)


def edge_normals(vertices: Points) -> np.ndarray:
    """Outward unit normals of the edges of a counter-clockwise polygon, (N, 2)."""
    e = np.roll(vertices, -1, axis=-2) - vertices
    n = np.stack([e[..., 1], -e[..., 0]], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def convex_separation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis gap between convex polygons, batched.

    Args:
        a: (..., Na, 2) counter-clockwise convex polygons.
        b: (..., Nb, 2) counter-clockwise convex polygons (broadcast with a).

    Returns:
        (...,) the largest gap between the two along any edge normal of
        either polygon: positive when they are apart by at least that much,
        zero when they touch, negative (minus a penetration depth bound) when
        their interiors overlap.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)

    def gaps(p, q):
        n = edge_normals(p)  # (..., Np, 2)
        proj_p = np.einsum("...kd,...jd->...kj", n, p).max(axis=-1)
        proj_q = np.einsum("...kd,...jd->...kj", n, q).min(axis=-1)
        return (proj_q - proj_p).max(axis=-1)

    return np.maximum(gaps(a, b), gaps(b, a))


class Polygon:
    """A simple polygon, normalised counter-clockwise and immutable.

    Args:
        vertices: (N, 2) vertices in either order, N >= 3.

    Raises:
        PolygonError: if the vertices do not make a simple polygon of
            non-zero area.
    """

    __slots__ = ("_vertices", "__dict__")

    def __init__(self, vertices: npt.ArrayLike):
        v = validate_polygon(vertices)
        v.setflags(write=False)
        self._vertices = v

    @property
    def vertices(self) -> Points:
        """(N, 2) counter-clockwise vertices (read-only)."""
        return self._vertices

    def __len__(self) -> int:
        return len(self._vertices)

    def __repr__(self) -> str:
        return f"Polygon({self._vertices.tolist()})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Polygon) and np.array_equal(self._vertices, other._vertices)

    def __hash__(self) -> int:
        return hash(self._vertices.tobytes())

    @cached_property
    def area(self) -> float:
        return signed_area(self._vertices)

    @cached_property
    def centroid(self) -> np.ndarray:
        """Area centroid: the centre of mass at uniform density."""
        v, w = self._vertices, np.roll(self._vertices, -1, axis=0)
        cross = v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]
        c = ((v + w) * cross[:, None]).sum(axis=0) / (6.0 * self.area)
        c.setflags(write=False)
        return c

    @cached_property
    def radius_of_gyration(self) -> float:
        """RMS distance of the area from the centroid, sqrt(J / A)."""
        v = self._vertices - self.centroid
        w = np.roll(v, -1, axis=0)
        cross = v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]
        j = (cross * ((v**2).sum(1) + (v * w).sum(1) + (w**2).sum(1))).sum() / 12.0
        return float(np.sqrt(j / self.area))

    @cached_property
    def is_convex(self) -> bool:
        return _is_convex_ccw(self._vertices)

    @cached_property
    def convex_pieces(self) -> tuple[Points, ...]:
        """Convex counter-clockwise pieces whose union is the polygon."""
        pieces = tuple(convex_decomposition(self._vertices))
        for p in pieces:
            p.setflags(write=False)
        return pieces

    @cached_property
    def edges(self) -> np.ndarray:
        """(N, 2, 2) edges: edge i runs from vertex i to vertex i + 1."""
        return np.stack([self._vertices, np.roll(self._vertices, -1, axis=0)], axis=1)

    @property
    def bounding_radius(self) -> float:
        """Largest distance of a vertex from the frame's origin."""
        return float(np.linalg.norm(self._vertices, axis=1).max())

    def translated(self, offset: Sequence[float]) -> Polygon:
        return Polygon(self._vertices + np.asarray(offset, dtype=np.float64))

    def placed(self, pose: Sequence[float]) -> Points:
        """Vertices in the world with the polygon's frame at ``pose``."""
        return transform_points(self._vertices, pose)

    def contains(self, points: npt.ArrayLike) -> np.ndarray:
        """Whether points lie inside or on the polygon (even-odd rule), (M,)."""
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        v, w = self._vertices, np.roll(self._vertices, -1, axis=0)
        inside = np.zeros(len(p), dtype=bool)
        for (x1, y1), (x2, y2) in zip(v, w):
            crosses = (y1 > p[:, 1]) != (y2 > p[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                x_at = x1 + (p[:, 1] - y1) * (x2 - x1) / (y2 - y1)
            inside ^= crosses & (p[:, 0] < x_at)
        on_edge = np.zeros(len(p), dtype=bool)
        for (x1, y1), (x2, y2) in zip(v, w):
            d = np.array([x2 - x1, y2 - y1])
            t = np.clip(((p - [x1, y1]) @ d) / (d @ d), 0.0, 1.0)
            on_edge |= np.linalg.norm(p - ([x1, y1] + t[:, None] * d), axis=1) <= 1e-12
        return inside | on_edge
