"""Finite pushes: a round pusher moving in a straight line, integrated over
time through the quasi-static model.

The pusher is a disc of radius ``pusher_radius`` whose centre travels a
straight line (fixed in the world, i.e. in the part's starting frame). At
every step the contact is the point of the part's boundary closest to the
disc's centre, and the contact normal points from the disc's centre to it,
so the contact slides along an edge, rolls over a corner (face-to-corner
transition: the normal turns with the disc) or is lost (separation: the disc
moves on alone until it touches again) as the mechanics say. A disc in a
concave corner touching two edges at once is solved as a two-contact problem
(:func:`~drake_push.mechanics.quasistatic.two_contact_twist`). The part's
twist comes from :func:`~drake_push.mechanics.quasistatic.quasistatic_twist`
(minimum power: Mason 1982; Peshkin & Sanderson 1988; contact modes after
Lynch, Maekawa & Tanie 1992); it is integrated with the explicit midpoint
rule and the SE(2) exponential, and the discretisation's residual overlap or
gap at a pushing contact is removed along the contact normal after each step
(quasi-statically the contact keeps the pusher's normal velocity).

Quasi-static motion is rate-independent, so a push is described by the
pusher's travel, not its speed.

This module is pure numpy/numba; it imports no pydrake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from drake_push.mechanics.pusher import PUSHER_RADIUS, pusher_start  # noqa: F401 (re-exported)
from drake_push.mechanics.quasistatic import normalise_supports, twist_one, two_contact_twist
from drake_push.mechanics.supports import SupportDistribution
from drake_push.polygon import Polygon


@numba.njit(cache=True)
def _closest_on_boundary(vx, vy, qx, qy):
    """Closest point of a polygon's boundary (vertices vx, vy) to q, its
    distance, whether q is inside (even-odd rule), and the runner-up: the
    closest point on any other edge and its distance."""
    n = vx.shape[0]
    best = np.inf
    bx = 0.0
    by = 0.0
    second = np.inf
    sx = 0.0
    sy = 0.0
    inside = False
    for i in range(n):
        j = (i + 1) % n
        ex = vx[j] - vx[i]
        ey = vy[j] - vy[i]
        ee = ex * ex + ey * ey
        t = ((qx - vx[i]) * ex + (qy - vy[i]) * ey) / ee
        if t < 0.0:
            t = 0.0
        elif t > 1.0:
            t = 1.0
        cx = vx[i] + t * ex
        cy = vy[i] + t * ey
        d = math.hypot(qx - cx, qy - cy)
        if d < best:
            second = best
            sx = bx
            sy = by
            best = d
            bx = cx
            by = cy
        elif d < second:
            second = d
            sx = cx
            sy = cy
        if (vy[i] > qy) != (vy[j] > qy):
            x_at = vx[i] + (qy - vy[i]) * ex / ey
            if qx < x_at:
                inside = not inside
    return bx, by, best, inside, sx, sy, second


@numba.njit(cache=True)
def _exp_step(x, y, th, tx, ty, om, h):
    """Pose after moving with the body twist (tx, ty, om) for time h (SE(2) exp)."""
    phi = om * h
    if abs(phi) < 1e-9:
        a = 1.0 - phi * phi / 6.0
        b = 0.5 * phi
    else:
        a = math.sin(phi) / phi
        b = (1.0 - math.cos(phi)) / phi
    dx = (a * tx - b * ty) * h
    dy = (b * tx + a * ty) * h
    c = math.cos(th)
    s = math.sin(th)
    return x + c * dx - s * dy, y + s * dx + c * dy, th + phi


@numba.njit(cache=True)
def _contact_twist(
    vx, vy, rx, ry, w, cm, cx, cy, L, x, y, th, px, py, ux, uy, radius, mu, gap, hx, hy, ho
):
    """Twist of the part at pose (x, y, th) with the pusher centre at (px, py)
    moving along (ux, uy) (world), or zero when not touching (farther than
    ``radius + gap``). A disc in a concave corner touching two edges at once
    goes to :func:`~drake_push.mechanics.quasistatic.two_contact_twist`.
    Also returns the contact flag and the (nearest) contact point in the part
    frame."""
    c = math.cos(th)
    s = math.sin(th)
    qx = c * (px - x) + s * (py - y)
    qy = -s * (px - x) + c * (py - y)
    bx, by, dist, inside, sx, sy, d2 = _closest_on_boundary(vx, vy, qx, qy)
    if inside or dist > radius + gap or dist == 0.0:
        return 0.0, 0.0, 0.0, False, bx, by
    nx = (bx - qx) / dist
    ny = (by - qy) / dist
    lvx = c * ux + s * uy
    lvy = -s * ux + c * uy
    # A second contact: another edge touching too, with a normal ~10 degrees or
    # more from the first's (a concave corner; a convex corner's neighbouring
    # edge meets the disc at, or next to, the same vertex with nearly the same
    # normal, and is one contact).
    if (
        d2 <= radius + gap
        and d2 > 0.0
        and (((qx - bx) * (qx - sx) + (qy - by) * (qy - sy)) / (dist * d2) <= 0.985)
    ):
        tx, ty, om, _ = two_contact_twist(
            rx, ry, w, cm, cx, cy, L, bx, by, nx, ny, sx, sy,
            (sx - qx) / d2, (sy - qy) / d2, lvx, lvy, mu, hx, hy, ho,
        )  # fmt: skip
        return tx, ty, om, True, bx, by
    tx, ty, om, _, _ = twist_one(rx, ry, w, cm, cx, cy, L, bx, by, nx, ny, lvx, lvy, mu, hx, hy, ho)
    return tx, ty, om, True, bx, by


@numba.njit(cache=True)
def _project_contact(vx, vy, x, y, th, px, py, radius, pushing):
    """Puts the part back on the contact constraint after a step.

    An overlap with the disc is always removed along the contact normal. A gap
    is closed too when the step was a push (quasi-statically the contact's
    normal velocity equals the pusher's, so a gap there is discretisation
    error, not separation; the pusher separates only when the mechanics give
    no motion, and then nothing is closed).
    """
    c = math.cos(th)
    s = math.sin(th)
    qx = c * (px - x) + s * (py - y)
    qy = -s * (px - x) + c * (py - y)
    bx, by, dist, inside, _, _, _ = _closest_on_boundary(vx, vy, qx, qy)
    if inside or dist == 0.0 or (dist > radius and not pushing):
        return x, y
    depth = radius - dist  # negative: a gap, closed by moving the part towards the disc
    # World direction from the disc centre to the contact.
    wx = c * (bx - qx) - s * (by - qy)
    wy = s * (bx - qx) + c * (by - qy)
    return x + depth * wx / dist, y + depth * wy / dist


@numba.njit(cache=True)
def _run_push(vx, vy, rx, ry, w, cm, cx, cy, L, sx, sy, ux, uy, length, radius, mu, steps, trail):
    """One push from the pusher centre (sx, sy) along unit (ux, uy) for
    ``length``; the part starts at the origin of its frame. Fills trail
    (steps + 1, 6): part pose (x, y, theta), pusher centre (x, y), contact flag.
    """
    x = 0.0
    y = 0.0
    th = 0.0
    h = length / steps
    # The discretisation leaves gaps of O(h^2) while the contact rolls; a
    # really separating pusher opens one of O(h) per step.
    gap = 1e-2 * h
    # The previous step's twist warm-starts the next solve.
    hx = 0.0
    hy = 0.0
    ho = 0.0
    px = sx
    py = sy
    trail[0, 0] = 0.0
    trail[0, 1] = 0.0
    trail[0, 2] = 0.0
    trail[0, 3] = px
    trail[0, 4] = py
    trail[0, 5] = 1.0
    for k in range(steps):
        t1x, t1y, o1, touching, _, _ = _contact_twist(
            vx, vy, rx, ry, w, cm, cx, cy, L, x, y, th, px, py, ux, uy, radius, mu, gap, hx, hy, ho
        )
        if touching:
            # Explicit midpoint rule: twist at the half step.
            mx, my, mth = _exp_step(x, y, th, t1x, t1y, o1, 0.5 * h)
            t2x, t2y, o2, touching2, _, _ = _contact_twist(
                vx,
                vy,
                rx,
                ry,
                w,
                cm,
                cx,
                cy,
                L,
                mx,
                my,
                mth,
                px + 0.5 * h * ux,
                py + 0.5 * h * uy,
                ux,
                uy,
                radius,
                mu,
                gap,
                t1x,
                t1y,
                o1,
            )
            if not touching2:
                t2x, t2y, o2 = t1x, t1y, o1
            hx, hy, ho = t2x, t2y, o2
            x, y, th = _exp_step(x, y, th, t2x, t2y, o2, h)
        px += h * ux
        py += h * uy
        pushing = touching and (t1x != 0.0 or t1y != 0.0 or o1 != 0.0)
        x, y = _project_contact(vx, vy, x, y, th, px, py, radius, pushing)
        trail[k + 1, 0] = x
        trail[k + 1, 1] = y
        trail[k + 1, 2] = th
        trail[k + 1, 3] = px
        trail[k + 1, 4] = py
        trail[k + 1, 5] = 1.0 if touching else 0.0


@numba.njit(cache=True)
def _push_batch(vx, vy, points, loads, starts, directions, lengths, radius, mu, steps, out):
    """out (A, S, 3): displacement of every push a under every distribution s."""
    cx, cy, scale, cmean, rxs, rys, ws = normalise_supports(points, loads)
    trail = np.empty((steps + 1, 6))
    for a in range(starts.shape[0]):
        for s in range(points.shape[0]):
            _run_push(
                vx,
                vy,
                rxs[s],
                rys[s],
                ws[s],
                cmean[s],
                cx[s],
                cy[s],
                scale[s],
                starts[a, 0],
                starts[a, 1],
                directions[a, 0],
                directions[a, 1],
                lengths[a],
                radius,
                mu,
                steps,
                trail,
            )
            out[a, s, 0] = trail[steps, 0]
            out[a, s, 1] = trail[steps, 1]
            out[a, s, 2] = trail[steps, 2]


def compile_now() -> None:
    """Compiles the pushes into numba's cache (beside this source, or in its
    user-wide cache where that folder cannot be written): both entry points
    a run calls, a forward table's batch and one push's whole course, on a
    square. The first call in an install takes about 10-20 s; afterwards it
    loads them in about half a second. :mod:`drake_push.firstrun` calls it
    in a second process while a first run gets on with the rest."""
    from drake_push.mechanics.supports import uniform_supports
    from drake_push.shapes import shape

    square = shape("square")
    supports = uniform_supports(square, 4)
    push_displacements(square, supports, [[0.0, -0.05]], [[0.0, 0.01]], 0.3, steps=2)
    simulate_push(square, supports, [0.0, -0.08], [0.0, 0.01], 0.3, steps=2)


def push_displacements(
    polygon: Polygon,
    supports: SupportDistribution,
    contact_points: npt.ArrayLike,
    push_vectors: npt.ArrayLike,
    mu_contact: float,
    pusher_radius: float = PUSHER_RADIUS,
    steps: int = 10,
) -> np.ndarray:
    """Displacements of the part under many pushes and many distributions.

    Args:
        polygon: the part, part frame.
        supports: ``S`` distributions, points ``(S, N, 2)`` (or one, ``(N, 2)``).
        contact_points: ``(A, 2)`` starting contact points on the boundary.
        push_vectors: ``(A, 2)`` the pusher's straight-line travel (direction
            and length), in the part's starting frame.
        mu_contact: pusher-part friction coefficient.
        pusher_radius: the disc's radius.
        steps: integration steps per push.

    Returns:
        ``(A, S, 3)``: the part's final ``(dx, dy, dtheta)`` in its starting
        frame (``(A, 3)`` for a single distribution).
    """
    points = np.asarray(supports.points, dtype=np.float64)
    single = points.ndim == 2
    points = np.ascontiguousarray(points.reshape(-1, points.shape[-2], 2))
    loads = np.ascontiguousarray(np.asarray(supports.loads, float).reshape(points.shape[:2]))
    starts_contact = np.atleast_2d(np.asarray(contact_points, dtype=np.float64))
    vectors = np.atleast_2d(np.asarray(push_vectors, dtype=np.float64))
    lengths = np.linalg.norm(vectors, axis=-1)
    if np.any(lengths <= 0):
        raise ValueError("push vectors must be non-zero")
    directions = vectors / lengths[:, None]
    starts = pusher_start(polygon, starts_contact, pusher_radius)
    v = polygon.vertices
    out = np.empty((len(starts), len(points), 3))
    _push_batch(
        np.ascontiguousarray(v[:, 0]),
        np.ascontiguousarray(v[:, 1]),
        points,
        loads,
        np.ascontiguousarray(starts),
        np.ascontiguousarray(directions),
        np.ascontiguousarray(lengths),
        float(pusher_radius),
        float(mu_contact),
        int(steps),
        out,
    )
    return out[:, 0] if single else out


@dataclass(frozen=True)
class PushTrail:
    """The course of one push.

    Attributes:
        poses: ``(steps + 1, 3)`` part pose in its starting frame.
        pusher: ``(steps + 1, 2)`` disc centre in the same frame.
        in_contact: ``(steps + 1,)`` whether the disc touched the part during
            the step that ended there.
    """

    poses: np.ndarray
    pusher: np.ndarray
    in_contact: np.ndarray

    @property
    def displacement(self) -> np.ndarray:
        return self.poses[-1]


def simulate_push(
    polygon: Polygon,
    supports: SupportDistribution,
    pusher_centre: npt.ArrayLike,
    push_vector: npt.ArrayLike,
    mu_contact: float,
    pusher_radius: float = PUSHER_RADIUS,
    steps: int = 100,
) -> PushTrail:
    """One push with its whole course, from a given disc centre.

    Args:
        polygon: the part, part frame (its pose starts at the origin).
        supports: one distribution, points ``(N, 2)``.
        pusher_centre: the disc's starting centre, part frame (touching or
            short of the part; the disc moves freely until it touches).
        push_vector: the disc centre's straight travel.
        mu_contact: pusher-part friction coefficient.
        pusher_radius: the disc's radius.
        steps: integration steps.

    Example:
        >>> from drake_push.shapes import shape
        >>> from drake_push.mechanics.supports import uniform_supports
        >>> sq = shape("square")
        >>> trail = simulate_push(sq, uniform_supports(sq, 10), [0, -0.05], [0, 0.02], 0.3)
        >>> np.round(trail.displacement, 4).tolist()  # through the centre: pure translation
        [0.0, 0.02, 0.0]
    """
    points = np.asarray(supports.points, dtype=np.float64)
    if points.ndim != 2:
        raise ValueError("simulate_push takes one distribution")
    cx, cy, scale, cmean, rxs, rys, ws = normalise_supports(
        np.ascontiguousarray(points[None]),
        np.ascontiguousarray(np.asarray(supports.loads, float)[None]),
    )
    vector = np.asarray(push_vector, dtype=np.float64)
    length = float(np.linalg.norm(vector))
    start = np.asarray(pusher_centre, dtype=np.float64)
    trail = np.empty((steps + 1, 6))
    v = polygon.vertices
    _run_push(
        np.ascontiguousarray(v[:, 0]),
        np.ascontiguousarray(v[:, 1]),
        rxs[0],
        rys[0],
        ws[0],
        cmean[0],
        cx[0],
        cy[0],
        scale[0],
        start[0],
        start[1],
        vector[0] / length,
        vector[1] / length,
        length,
        float(pusher_radius),
        float(mu_contact),
        int(steps),
        trail,
    )
    return PushTrail(trail[:, :3].copy(), trail[:, 3:5].copy(), trail[:, 5] > 0)
