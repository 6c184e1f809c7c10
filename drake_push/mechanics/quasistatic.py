"""Quasi-static pushing of a part resting on point supports: the minimum-power
principle.

A part rests on supports ``r_i`` carrying normal loads ``N_i``. Moving with the
twist ``xi = (vx, vy, omega)`` (velocity of the part frame's origin and the
counter-clockwise angular rate, in the part frame), support ``i`` slides at
``v_i = (vx - omega * y_i, vy + omega * x_i)`` and dissipates
``mu_s * N_i * |v_i|``. Quasi-statically, the part moves with the twist that
minimises this frictional power among the twists the pusher allows (Mason 1982,
"Manipulator grasping and pushing operations"; Peshkin & Sanderson 1988, "The
motion of a pushed, sliding workpiece"). The power ``D(xi)`` is convex and
positively homogeneous, and its gradient is the wrench the pusher supplies, so
the motion depends on neither ``mu_s`` nor a common scale of the loads
(Goyal, Ruina & Papadopoulos 1991: ``D``'s level set is the limit surface).

The point contact with the pusher has three modes (Mason 1986; Lynch, Maekawa
& Tanie 1992):

* *stick*: minimise ``D`` with the contact point moving with the pusher; the
  multiplier is the pusher force, consistent iff it lies inside the friction
  cone ``|f . t| <= mu_c f . n``;
* *slide* on a cone edge ``n + sigma mu_c t``: minimise ``D`` with the pusher
  force along that edge (one linear constraint), scale the motion so the
  contact's normal velocity matches the pusher's, consistent iff the contact
  slips the way that makes the friction point along that edge;
* a separating push (``n . v_pusher <= 0``) moves nothing.

``D`` has a kink wherever the centre of rotation sits exactly on a support (a
flat facet of the limit surface). Each support is tested exactly as the centre
of rotation (the support's friction may take any value of magnitude at most
``mu_s N_i``: the subgradient condition is solved in closed form), pure
translation is tested exactly (force line through the centre of friction), and
otherwise the smooth minimum is found by damped Newton iteration in twist space
(where pure translation is an ordinary smooth point) started from the
ellipsoidal limit-surface approximation of Lynch et al. 1992.

The kernels are compiled with numba: one problem is a few dozen branches and
small loops (mode selection, kink tests, a line search), which numpy cannot
vectorise without doing every branch for every problem; compiled, one
prediction with three supports takes one to two microseconds.

If Newton stalls (the minimum lies very close to a kink, where the curvature
is unbounded), the minimum is found by continuation on the smoothed power
``sum N_i sqrt(|v_i|^2 + eps^2)`` with ``eps`` decreasing to zero, then
polished on the exact power. With few supports the exact kink test runs
before Newton (it is cheaper than a failed Newton run); with many it runs only
if Newton does not reach a stationary point (a smooth stationary point of the
convex ``D`` is its global minimum). Collinear supports make the motion
indeterminate and are refused.

This module is pure numpy/numba; it imports no pydrake.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

#: Kink acceptance: a support is the centre of rotation if the friction it must
#: supply is at most (1 + this) times its limit.
KINK_TOLERANCE = 1e-9
#: A force line closer than this to the centre of friction (relative to the
#: support region's size) gives pure translation.
TRANSLATION_TOLERANCE = 1e-12
#: mu_contact above this is treated as this (an infinitely rough pusher).
MU_CAP = 1e6


@numba.njit(cache=True)
def _smoothed(rx, ry, w, tx, ty, om, eps, want):
    """Power D = sum w_i sqrt(|v_i|^2 + eps^2) (eps = 0: the exact power), its
    gradient and, if ``want``, its Hessian's upper triangle, as scalars
    (d, g0, g1, g2, h00, h01, h02, h11, h12, h22). Scalars, not arrays: heap
    allocation would cost more than the arithmetic."""
    d = 0.0
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    h00 = 0.0
    h01 = 0.0
    h02 = 0.0
    h11 = 0.0
    h12 = 0.0
    h22 = 0.0
    e2 = eps * eps
    for i in range(rx.shape[0]):
        ux = tx - om * ry[i]
        uy = ty + om * rx[i]
        s = math.sqrt(ux * ux + uy * uy + e2)
        d += w[i] * s
        if s <= 0.0:
            continue
        hx = ux / s
        hy = uy / s
        g0 += w[i] * hx
        g1 += w[i] * hy
        g2 += w[i] * (rx[i] * hy - ry[i] * hx)
        if not want:
            continue
        # Hessian of sqrt(|J xi|^2 + eps^2) is J^T (I - u u^T / s^2) J / s,
        # J = [[1, 0, -y], [0, 1, x]].
        c = w[i] / s
        m00 = c * (1.0 - hx * hx)
        m01 = -c * hx * hy
        m11 = c * (1.0 - hy * hy)
        jx = -ry[i]
        jy = rx[i]
        h00 += m00
        h01 += m01
        h11 += m11
        h02 += m00 * jx + m01 * jy
        h12 += m01 * jx + m11 * jy
        h22 += jx * (m00 * jx + m01 * jy) + jy * (m01 * jx + m11 * jy)
    return d, g0, g1, g2, h00, h01, h02, h11, h12, h22


@numba.njit(cache=True)
def _other_gradient(rx, ry, w, k, tx, ty, om):
    """Gradient of D without support k's term."""
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    for i in range(rx.shape[0]):
        if i == k:
            continue
        ux = tx - om * ry[i]
        uy = ty + om * rx[i]
        s = math.sqrt(ux * ux + uy * uy)
        if s <= 0.0:
            continue
        hx = ux / s
        hy = uy / s
        g0 += w[i] * hx
        g1 += w[i] * hy
        g2 += w[i] * (rx[i] * hy - ry[i] * hx)
    return g0, g1, g2


@numba.njit(cache=True)
def _kink_on_plane(rx, ry, w, a0, a1, a2):
    """The support (index) that is the centre of rotation for the force line
    with wrench a, or -1. Exact: support k sticks with friction u (|u| <= 1,
    in units of its load) and the rest slide; the moment balance about r_k
    gives the pusher force magnitude, the force balance gives u."""
    n = rx.shape[0]
    for k in range(n):
        if w[k] <= 0.0:
            continue
        denom = a0 * ry[k] - a1 * rx[k] + a2  # = a . e_k = moment arm of the line about r_k
        if denom == 0.0:
            continue
        om = 1.0 / denom
        g0, g1, g2 = _other_gradient(rx, ry, w, k, om * ry[k], -om * rx[k], om)
        lam = (g2 - (rx[k] * g1 - ry[k] * g0)) / denom
        u0 = (lam * a0 - g0) / w[k]
        u1 = (lam * a1 - g1) / w[k]
        if u0 * u0 + u1 * u1 <= (1.0 + KINK_TOLERANCE) ** 2 and lam > 0.0:
            return k
    return -1


@numba.njit(cache=True)
def _newton_on_plane(rx, ry, w, basis, z0, z1, eps, max_iter):
    """Damped Newton for the (smoothed) power on xi = xi0 + z0 b + z1 c.

    ``basis`` is the tuple (xi0, b, c) flattened to nine scalars. Returns
    (z0, z1, converged): converged when the reduced gradient reached
    tolerance, or when D admits no representable decrease and the gradient
    is small.
    """
    x0, x1, x2, b0, b1, b2, c0, c1, c2 = basis
    for _ in range(max_iter):
        tx = x0 + z0 * b0 + z1 * c0
        ty = x1 + z0 * b1 + z1 * c1
        om = x2 + z0 * b2 + z1 * c2
        d, g0, g1, g2, h00, h01, h02, h11, h12, h22 = _smoothed(rx, ry, w, tx, ty, om, eps, True)
        gz0 = g0 * b0 + g1 * b1 + g2 * b2
        gz1 = g0 * c0 + g1 * c1 + g2 * c2
        gnorm = math.sqrt(gz0 * gz0 + gz1 * gz1)
        if gnorm <= 1e-13 * (1.0 + d):
            return z0, z1, True
        hb0 = h00 * b0 + h01 * b1 + h02 * b2
        hb1 = h01 * b0 + h11 * b1 + h12 * b2
        hb2 = h02 * b0 + h12 * b1 + h22 * b2
        hc0 = h00 * c0 + h01 * c1 + h02 * c2
        hc1 = h01 * c0 + h11 * c1 + h12 * c2
        hc2 = h02 * c0 + h12 * c1 + h22 * c2
        r00 = b0 * hb0 + b1 * hb1 + b2 * hb2
        r01 = b0 * hc0 + b1 * hc1 + b2 * hc2
        r11 = c0 * hc0 + c1 * hc1 + c2 * hc2
        det = r00 * r11 - r01 * r01
        if det > 1e-300 and r00 > 0.0:
            dz0 = -(r11 * gz0 - r01 * gz1) / det
            dz1 = -(-r01 * gz0 + r00 * gz1) / det
        else:
            dz0 = -gz0
            dz1 = -gz1
        slope = gz0 * dz0 + gz1 * dz1
        if slope >= 0.0:  # not a descent direction: fall back to the gradient
            dz0 = -gz0
            dz1 = -gz1
            slope = -gnorm * gnorm
        step = 1.0
        accepted = False
        n0 = z0
        n1 = z1
        for _ in range(60):
            n0 = z0 + step * dz0
            n1 = z1 + step * dz1
            dn = _smoothed(
                rx,
                ry,
                w,
                x0 + n0 * b0 + n1 * c0,
                x1 + n0 * b1 + n1 * c1,
                x2 + n0 * b2 + n1 * c2,
                eps,
                False,
            )[0]
            if dn <= d + 1e-4 * step * slope:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            # No decrease representable: at the minimum to machine precision
            # unless the gradient is still large (a kink nearby).
            return z0, z1, gnorm <= 1e-9 * (1.0 + d)
        z0 = n0
        z1 = n1
    return z0, z1, False


@numba.njit(cache=True)
def _min_power_on_plane(rx, ry, w, c_mean, a0, a1, a2, h0, h1, h2):
    """Minimises D(xi) subject to a . xi = 1 (a force line with wrench a).

    Supports are in coordinates centred on the centre of friction, weights sum
    to one; (h0, h1, h2) is a warm start (any positive multiple of a guess,
    or zeros for none). Returns the twist (tx, ty, om) and a status: 0 smooth
    minimum, 1 kink (a support is the centre of rotation), 2 pure translation,
    3 stalled: no representable decrease of D but the gradient is above
    tolerance (the minimum lies within ~1e-8 of a kink; accurate to ~1e-7).
    """
    n = rx.shape[0]
    # Pure translation: force line through the centre of friction.
    fn = math.sqrt(a0 * a0 + a1 * a1)
    if abs(a2) <= TRANSLATION_TOLERANCE * fn:
        return a0 / (fn * fn), a1 / (fn * fn), 0.0, 2
    # A stationary point where D is smooth is the global minimum (D is
    # convex), so the kinks need testing only when Newton does not reach one.
    # With few supports the exact kink test is cheaper than a failed Newton
    # run and goes first; with many (N^2 work) it goes after.
    kinks_first = n <= 16
    if kinks_first:
        k = _kink_on_plane(rx, ry, w, a0, a1, a2)
        if k >= 0:
            om = 1.0 / (a0 * ry[k] - a1 * rx[k] + a2)
            return om * ry[k], -om * rx[k], om, 1
    # The plane a . xi = 1 as xi0 + z0 b + z1 c, (b, c) orthonormal, normal to a.
    an2 = a0 * a0 + a1 * a1 + a2 * a2
    an = math.sqrt(an2)
    e0 = a0 / an
    e1 = a1 / an
    e2 = a2 / an
    if abs(e0) < 0.9:
        p0, p1, p2 = 1.0, 0.0, 0.0
    else:
        p0, p1, p2 = 0.0, 1.0, 0.0
    dot = p0 * e0 + p1 * e1 + p2 * e2
    b0 = p0 - dot * e0
    b1 = p1 - dot * e1
    b2 = p2 - dot * e2
    bn = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    b0 /= bn
    b1 /= bn
    b2 /= bn
    c0 = e1 * b2 - e2 * b1
    c1 = e2 * b0 - e0 * b2
    c2 = e0 * b1 - e1 * b0
    x0 = a0 / an2
    x1 = a1 / an2
    x2 = a2 / an2
    basis = (x0, x1, x2, b0, b1, b2, c0, c1, c2)
    # Start: the warm start, or the ellipsoidal limit surface, xi ~ (f, m / c^2)
    # (Lynch et al. 1992).
    s0 = a0
    s1 = a1
    s2 = a2 / (c_mean * c_mean)
    if h0 * a0 + h1 * a1 + h2 * a2 > 0.0:
        s0 = h0
        s1 = h1
        s2 = h2
    sa = s0 * a0 + s1 * a1 + s2 * a2
    s0 = s0 / sa - x0
    s1 = s1 / sa - x1
    s2 = s2 / sa - x2
    start0 = s0 * b0 + s1 * b1 + s2 * b2
    start1 = s0 * c0 + s1 * c1 + s2 * c2
    z0, z1, converged = _newton_on_plane(rx, ry, w, basis, start0, start1, 0.0, 40)
    if not converged and not kinks_first:
        k = _kink_on_plane(rx, ry, w, a0, a1, a2)
        if k >= 0:
            om = 1.0 / (a0 * ry[k] - a1 * rx[k] + a2)
            return om * ry[k], -om * rx[k], om, 1
    if not converged:
        # Near a support's kink plain Newton crawls (the curvature there is
        # unbounded). Continuation on a smoothed power sqrt(|v|^2 + eps^2)
        # with eps -> 0 reaches the smooth minimum from any side.
        z0 = start0
        z1 = start1
        for eps in (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-10, 1e-12):
            z0, z1, _ = _newton_on_plane(rx, ry, w, basis, z0, z1, eps, 30)
        z0, z1, converged = _newton_on_plane(rx, ry, w, basis, z0, z1, 0.0, 40)
    tx = x0 + z0 * b0 + z1 * c0
    ty = x1 + z0 * b1 + z1 * c1
    om = x2 + z0 * b2 + z1 * c2
    return tx, ty, om, 0 if converged else 3


@numba.njit(cache=True)
def _stick(rx, ry, w, px, py, vx, vy, s_start):
    """Minimises D with the contact point p moving at (vx, vy) (unit speed).

    The feasible twists are xi(s) = (vx, vy, 0) + s (py, -px, 1): a 1-D convex
    problem, solved by safeguarded Newton on D'(s) with a bracket (kinks, where
    the centre of rotation crosses a support, are handled exactly), from
    ``s_start`` (a warm start for the angular rate) if it is in the bracket. Returns
    the twist and the pusher force (f0, f1) (the multiplier).
    """
    n = rx.shape[0]
    e0 = py
    e1 = -px
    # Exact kinks: support k at zero velocity needs (r_k - p) . v = 0.
    for k in range(n):
        if w[k] <= 0.0:
            continue
        dx = rx[k] - px
        dy = ry[k] - py
        r2 = dx * dx + dy * dy
        if r2 == 0.0 or abs(dx * vx + dy * vy) > 1e-14 * math.sqrt(r2):
            continue
        # v + s z x (r_k - p) = 0  ->  s = (v . (z x d)) / -|d|^2 with z x d = (-dy, dx).
        s = -(vx * -dy + vy * dx) / r2
        tx = vx + s * e0
        ty = vy + s * e1
        g0, g1, g2 = _other_gradient(rx, ry, w, k, tx, ty, s)
        dprime = g0 * e0 + g1 * e1 + g2
        if abs(dprime) <= w[k] * math.sqrt(r2) * (1.0 + KINK_TOLERANCE):
            # The support's friction u (|u| <= 1) along its would-be velocity
            # direction cancels D'; its other component is undetermined (zero).
            jx = -dy
            jy = dx
            coef = -dprime / r2
            return tx, ty, s, g0 + coef * jx, g1 + coef * jy
    lo = -1.0
    hi = 1.0

    while lo > -1e12:
        r = _smoothed(rx, ry, w, vx + lo * e0, vy + lo * e1, lo, 0.0, False)
        if r[1] * e0 + r[2] * e1 + r[3] <= 0.0:
            break
        lo *= 4.0
    while hi < 1e12:
        r = _smoothed(rx, ry, w, vx + hi * e0, vy + hi * e1, hi, 0.0, False)
        if r[1] * e0 + r[2] * e1 + r[3] >= 0.0:
            break
        hi *= 4.0
    s = s_start if lo < s_start < hi else 0.0
    for _ in range(200):
        _, g0, g1, g2, h00, h01, h02, h11, h12, h22 = _smoothed(
            rx, ry, w, vx + s * e0, vy + s * e1, s, 0.0, True
        )
        dp = g0 * e0 + g1 * e1 + g2
        if dp > 0.0:
            hi = s
        else:
            lo = s
        d2 = (
            e0 * (h00 * e0 + h01 * e1 + h02)
            + e1 * (h01 * e0 + h11 * e1 + h12)
            + (h02 * e0 + h12 * e1 + h22)
        )
        if abs(dp) <= 1e-14:
            break
        if d2 > 0.0:
            sn = s - dp / d2
        else:
            sn = 0.5 * (lo + hi)
        if not (lo < sn < hi):
            sn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * (1.0 + abs(s)):
            break
        s = sn
    r = _smoothed(rx, ry, w, vx + s * e0, vy + s * e1, s, 0.0, False)
    return vx + s * e0, vy + s * e1, s, r[1], r[2]


@numba.njit(cache=True)
def _solve_normalised(rx, ry, w, c_mean, px, py, nx, ny, vx, vy, mu, h0, h1, h2):
    """One prediction in normalised coordinates (centre of friction at the
    origin, unit support scale, unit pusher speed). Returns the twist of the
    origin and the mode: 0 stick, 1 slide with force n + mu t, -1 slide with
    n - mu t, 2 separating, plus the inner solver status."""
    vn = nx * vx + ny * vy
    if vn <= 0.0:
        return 0.0, 0.0, 0.0, 2, 0
    tnx = -ny
    tny = nx
    first = 1.0
    if mu > 0.0:
        sx, sy, so, f0, f1 = _stick(rx, ry, w, px, py, vx, vy, h2)
        fn = f0 * nx + f1 * ny
        ft = f0 * tnx + f1 * tny
        if fn > 0.0 and abs(ft) <= mu * fn * (1.0 + 1e-12):
            return sx, sy, so, 0, 0
        # The sticking force leaves the cone past one edge: that edge's slide
        # is usually the consistent one, so it is tried first.
        if ft < 0.0:
            first = -1.0
    best_violation = np.inf
    bx = 0.0
    by = 0.0
    bo = 0.0
    bmode = 1
    bstatus = 0
    for attempt in range(2):
        if mu == 0.0 and attempt > 0:
            break
        sigma = first if attempt == 0 else -first
        norm = math.sqrt(1.0 + mu * mu)
        fx = (nx + sigma * mu * tnx) / norm
        fy = (ny + sigma * mu * tny) / norm
        tx, ty, om, status = _min_power_on_plane(
            rx, ry, w, c_mean, fx, fy, px * fy - py * fx, h0, h1, h2
        )
        cvx = tx - om * py
        cvy = ty + om * px
        cn = cvx * nx + cvy * ny
        if cn <= 0.0:
            violation = 1e300
            scale = 0.0
        else:
            scale = vn / cn
            slip = (scale * cvx - vx) * tnx + (scale * cvy - vy) * tny
            violation = max(0.0, sigma * slip) if mu > 0.0 else 0.0
        if violation < best_violation:
            best_violation = violation
            bx = scale * tx
            by = scale * ty
            bo = scale * om
            bmode = int(sigma)
            bstatus = status
        if violation <= 1e-12:
            break
    return bx, by, bo, bmode, bstatus


@numba.njit(cache=True)
def normalise_supports(points, loads):
    """Per distribution: the centre of friction (cx, cy), the support scale L
    (largest distance from it), supports in units of L about it, load shares,
    and the mean support distance (the ellipsoid's c, in units of L).

    Args:
        points: (S, N, 2); loads: (S, N).
    """
    s_count = points.shape[0]
    n = points.shape[1]
    cx = np.empty(s_count)
    cy = np.empty(s_count)
    scale = np.empty(s_count)
    cmean = np.empty(s_count)
    rxs = np.empty((s_count, n))
    rys = np.empty((s_count, n))
    ws = np.empty((s_count, n))
    for s in range(s_count):
        total = 0.0
        mx = 0.0
        my = 0.0
        for i in range(n):
            total += loads[s, i]
            mx += loads[s, i] * points[s, i, 0]
            my += loads[s, i] * points[s, i, 1]
        mx /= total
        my /= total
        cx[s] = mx
        cy[s] = my
        big = 0.0
        for i in range(n):
            d = math.hypot(points[s, i, 0] - mx, points[s, i, 1] - my)
            if d > big:
                big = d
        scale[s] = big
        cm = 0.0
        for i in range(n):
            rxs[s, i] = (points[s, i, 0] - mx) / big
            rys[s, i] = (points[s, i, 1] - my) / big
            ws[s, i] = loads[s, i] / total
            cm += ws[s, i] * math.hypot(rxs[s, i], rys[s, i])
        cmean[s] = cm
    return cx, cy, scale, cmean, rxs, rys, ws


@numba.njit(cache=True)
def twist_one(rx, ry, w, cmean, cx, cy, L, px, py, nx, ny, vx, vy, mu, hx=0.0, hy=0.0, ho=0.0):
    """One prediction in physical units for a normalised distribution.

    (hx, hy, ho) is an optional warm start: a guess of the twist of the
    origin (the previous step's, during a push). Returns (vx, vy, omega) of
    the part origin, the mode and the status.
    """
    speed = math.hypot(vx, vy)
    nn = math.hypot(nx, ny)
    if speed == 0.0 or nn == 0.0:
        return 0.0, 0.0, 0.0, 2, 0
    tx, ty, om, m, st = _solve_normalised(
        rx,
        ry,
        w,
        cmean,
        (px - cx) / L,
        (py - cy) / L,
        nx / nn,
        ny / nn,
        vx / speed,
        vy / speed,
        min(mu, MU_CAP),
        (hx - ho * cy) / speed,
        (hy + ho * cx) / speed,
        ho * L / speed,
    )
    # Back to physical units: velocity of the centre of friction, then of the origin.
    w_rate = om * speed / L
    return tx * speed + w_rate * cy, ty * speed - w_rate * cx, w_rate, m, st


@numba.njit(cache=True)
def _minimise_on_line(rx, ry, w, x0, x1, x2, e0, e1, e2):
    """Minimises D(x + s e) over s (convex in s) by safeguarded Newton on the
    derivative inside an expanding bracket; returns the twist."""
    lo = -1.0
    hi = 1.0
    while lo > -1e12:
        r = _smoothed(rx, ry, w, x0 + lo * e0, x1 + lo * e1, x2 + lo * e2, 0.0, False)
        if r[1] * e0 + r[2] * e1 + r[3] * e2 <= 0.0:
            break
        lo *= 4.0
    while hi < 1e12:
        r = _smoothed(rx, ry, w, x0 + hi * e0, x1 + hi * e1, x2 + hi * e2, 0.0, False)
        if r[1] * e0 + r[2] * e1 + r[3] * e2 >= 0.0:
            break
        hi *= 4.0
    s = 0.0
    for _ in range(200):
        _, g0, g1, g2, h00, h01, h02, h11, h12, h22 = _smoothed(
            rx, ry, w, x0 + s * e0, x1 + s * e1, x2 + s * e2, 0.0, True
        )
        dp = g0 * e0 + g1 * e1 + g2 * e2
        if dp > 0.0:
            hi = s
        else:
            lo = s
        if abs(dp) <= 1e-14:
            break
        d2 = (
            e0 * (h00 * e0 + h01 * e1 + h02 * e2)
            + e1 * (h01 * e0 + h11 * e1 + h12 * e2)
            + e2 * (h02 * e0 + h12 * e1 + h22 * e2)
        )
        sn = s - dp / d2 if d2 > 0.0 else 0.5 * (lo + hi)
        if not (lo < sn < hi):
            sn = 0.5 * (lo + hi)
        if hi - lo <= 1e-15 * (1.0 + abs(s)):
            break
        s = sn
    return x0 + s * e0, x1 + s * e1, x2 + s * e2


@numba.njit(cache=True)
def _det3(a00, a01, a02, a10, a11, a12, a20, a21, a22):
    return (
        a00 * (a11 * a22 - a12 * a21)
        - a01 * (a10 * a22 - a12 * a20)
        + a02 * (a10 * a21 - a11 * a20)
    )


@numba.njit(cache=True)
def _jammed(p1x, p1y, n1x, n1y, p2x, p2y, n2x, n2y, vx, vy, mu):
    """Whether both contacts can stick while the part translates with the
    pusher: forces in the two friction cones (non-negative combinations of
    the four cone edges) must supply the supports' friction wrench of that
    translation, force (vx, vy) and no moment about the centre of friction
    (coordinates centred there). An LP feasibility problem with three
    equations and four unknowns, settled exactly by its basic solutions
    (Cramer's rule on each choice of three edges)."""
    g = [(0.0, 0.0, 0.0)] * 4
    k = 0
    for j in range(2):
        px, py, nx, ny = (p1x, p1y, n1x, n1y) if j == 0 else (p2x, p2y, n2x, n2y)
        for sigma in (1.0, -1.0):
            ex = nx - sigma * mu * ny
            ey = ny + sigma * mu * nx
            g[k] = (ex, ey, px * ey - py * ex)
            k += 1
    for skip in range(4):
        if skip == 0:
            a, b, c = g[1], g[2], g[3]
        elif skip == 1:
            a, b, c = g[0], g[2], g[3]
        elif skip == 2:
            a, b, c = g[0], g[1], g[3]
        else:
            a, b, c = g[0], g[1], g[2]
        det = _det3(a[0], b[0], c[0], a[1], b[1], c[1], a[2], b[2], c[2])
        if abs(det) < 1e-14:
            continue
        x0 = _det3(vx, b[0], c[0], vy, b[1], c[1], 0.0, b[2], c[2]) / det
        x1 = _det3(a[0], vx, c[0], a[1], vy, c[1], a[2], 0.0, c[2]) / det
        x2 = _det3(a[0], b[0], vx, a[1], b[1], vy, a[2], b[2], 0.0) / det
        if x0 >= -1e-12 and x1 >= -1e-12 and x2 >= -1e-12:
            return True
    return False


@numba.njit(cache=True)
def _gradient(rx, ry, w, tx, ty, om):
    r = _smoothed(rx, ry, w, tx, ty, om, 0.0, False)
    return r[1], r[2], r[3]


@numba.njit(cache=True)
def _edge(nx, ny, sigma, mu):
    """Unit cone edge n + sigma mu t (t = n turned 90 degrees counter-clockwise)."""
    norm = math.sqrt(1.0 + mu * mu)
    return (nx - sigma * mu * ny) / norm, (ny + sigma * mu * nx) / norm


@numba.njit(cache=True)
def _two_constraint_line(q1x, q1y, n1x, n1y, q2x, q2y, n2x, n2y, ux, uy):
    """The line of twists meeting both contacts' normal constraints.

    Rows ``c_j = J_j^T n_j``, right-hand sides ``b_j = n_j . u``: returns a
    particular solution ``x`` in span(c1, c2), the null direction
    ``e = c1 x c2``, and False when the two rows are parallel (contact
    normals along one line)."""
    c10 = n1x
    c11 = n1y
    c12 = q1x * n1y - q1y * n1x
    c20 = n2x
    c21 = n2y
    c22 = q2x * n2y - q2y * n2x
    b1 = n1x * ux + n1y * uy
    b2 = n2x * ux + n2y * uy
    e0 = c11 * c22 - c12 * c21
    e1 = c12 * c20 - c10 * c22
    e2 = c10 * c21 - c11 * c20
    g11 = c10 * c10 + c11 * c11 + c12 * c12
    g12 = c10 * c20 + c11 * c21 + c12 * c22
    g22 = c20 * c20 + c21 * c21 + c22 * c22
    det = g11 * g22 - g12 * g12
    if det <= 1e-14 * g11 * g22:
        return 0.0, 0.0, 0.0, e0, e1, e2, False
    l1 = (b1 * g22 - b2 * g12) / det
    l2 = (b2 * g11 - b1 * g12) / det
    return l1 * c10 + l2 * c20, l1 * c11 + l2 * c21, l1 * c12 + l2 * c22, e0, e1, e2, True


@numba.njit(cache=True)
def _two_contact_modes(rx, ry, w, q1x, q1y, n1x, n1y, q2x, q2y, n2x, n2y, ux, uy, mu):
    """Both pusher contacts sliding, normalised coordinates, unit pusher speed
    (u). (One contact sticking forces the other's normal constraint to pure
    translation with the pusher, which :func:`_jammed` covers.) For each pair
    of cone edges, the twist lies on the line meeting both normal
    constraints where the supports' wrench (the gradient of D) lies in the
    span of the two edge wrenches: a 1-D root, bracketed over the whole line
    and bisected. A pair is accepted when both force magnitudes are
    non-negative and each slip opposes its friction. Returns (tx, ty, om,
    found)."""
    # Slide-slide on edges (sigma1, sigma2).
    x0, x1, x2, e0, e1, e2, ok = _two_constraint_line(
        q1x, q1y, n1x, n1y, q2x, q2y, n2x, n2y, ux, uy
    )
    if not ok:
        return 0.0, 0.0, 0.0, False
    for sigma1 in (1.0, -1.0):
        for sigma2 in (1.0, -1.0):
            f1x, f1y = _edge(n1x, n1y, sigma1, mu)
            f2x, f2y = _edge(n2x, n2y, sigma2, mu)
            a10, a11, a12 = f1x, f1y, q1x * f1y - q1y * f1x
            a20, a21, a22 = f2x, f2y, q2x * f2y - q2y * f2x
            m0 = a11 * a22 - a12 * a21
            m1 = a12 * a20 - a10 * a22
            m2 = a10 * a21 - a11 * a20
            lo = -1e9
            hi = 1e9
            glo = _dot3(_gradient(rx, ry, w, x0 + lo * e0, x1 + lo * e1, x2 + lo * e2), m0, m1, m2)
            ghi = _dot3(_gradient(rx, ry, w, x0 + hi * e0, x1 + hi * e1, x2 + hi * e2), m0, m1, m2)
            if glo * ghi > 0.0:
                continue
            # Bisection in an arctan parametrisation (s = tan(phi)) to cover the whole line.
            plo = math.atan(lo)
            phi_hi = math.atan(hi)
            for _ in range(64):
                mid = 0.5 * (plo + phi_hi)
                sm = math.tan(mid)
                gm = _dot3(
                    _gradient(rx, ry, w, x0 + sm * e0, x1 + sm * e1, x2 + sm * e2), m0, m1, m2
                )
                if (gm > 0.0) == (glo > 0.0):
                    plo = mid
                    glo = gm
                else:
                    phi_hi = mid
            sm = math.tan(0.5 * (plo + phi_hi))
            tx = x0 + sm * e0
            ty = x1 + sm * e1
            om = x2 + sm * e2
            g0, g1, g2 = _gradient(rx, ry, w, tx, ty, om)
            # Decompose g = lam1 a1 + lam2 a2 and check the residual (a kink gives none).
            h11 = a10 * a10 + a11 * a11 + a12 * a12
            h12 = a10 * a20 + a11 * a21 + a12 * a22
            h22 = a20 * a20 + a21 * a21 + a22 * a22
            r1 = g0 * a10 + g1 * a11 + g2 * a12
            r2 = g0 * a20 + g1 * a21 + g2 * a22
            dd = h11 * h22 - h12 * h12
            if dd <= 1e-14:
                continue
            lam1 = (r1 * h22 - r2 * h12) / dd
            lam2 = (r2 * h11 - r1 * h12) / dd
            res = math.sqrt(
                (g0 - lam1 * a10 - lam2 * a20) ** 2
                + (g1 - lam1 * a11 - lam2 * a21) ** 2
                + (g2 - lam1 * a12 - lam2 * a22) ** 2
            )
            if res > 1e-7 or lam1 < -1e-12 or lam2 < -1e-12:
                continue
            slip1 = -n1y * (tx - om * q1y - ux) + n1x * (ty + om * q1x - uy)
            slip2 = -n2y * (tx - om * q2y - ux) + n2x * (ty + om * q2x - uy)
            if sigma1 * slip1 <= 1e-12 and sigma2 * slip2 <= 1e-12:
                return tx, ty, om, True
    return 0.0, 0.0, 0.0, False


@numba.njit(cache=True)
def _dot3(g, m0, m1, m2):
    return g[0] * m0 + g[1] * m1 + g[2] * m2


@numba.njit(cache=True)
def two_contact_twist(
    rx, ry, w, cmean, cx, cy, L, p1x, p1y, n1x, n1y, p2x, p2y, n2x, n2y, vx, vy, mu, hx, hy, ho
):
    """The part's twist when the pusher touches it at two points (a round
    pusher in a concave corner), physical units, part frame.

    In order: (1) one contact alone, if the other then opens (its gap rate is
    non-negative): the usual single-contact solution; (2) both sticking, the
    part translating with the pusher, when the friction cones can supply the
    needed wrench (:func:`_jammed`); (3) both sliding
    (:func:`_two_contact_modes`); (4) if no mode is consistent
    (numerically, next to a kink), both contacts keep the pusher's normal
    velocity with tangential forces neglected: minimum power on the line of
    twists meeting both normal constraints (exact for a frictionless pusher).
    Returns (vx, vy, omega, case).
    """
    speed = math.hypot(vx, vy)
    if speed == 0.0:
        return 0.0, 0.0, 0.0, 0
    for j in range(2):
        if j == 0:
            pax, pay, nax, nay, pbx, pby, nbx, nby = p1x, p1y, n1x, n1y, p2x, p2y, n2x, n2y
        else:
            pax, pay, nax, nay, pbx, pby, nbx, nby = p2x, p2y, n2x, n2y, p1x, p1y, n1x, n1y
        tx, ty, om, m, _ = twist_one(
            rx, ry, w, cmean, cx, cy, L, pax, pay, nax, nay, vx, vy, mu, hx, hy, ho
        )
        gap_rate = nbx * (tx - om * pby - vx) + nby * (ty + om * pbx - vy)
        if gap_rate >= -1e-9 * speed:
            return tx, ty, om, 1
    # Normalised coordinates: centre of friction at the origin, unit scale, unit speed.
    q1x = (p1x - cx) / L
    q1y = (p1y - cy) / L
    q2x = (p2x - cx) / L
    q2y = (p2y - cy) / L
    ux = vx / speed
    uy = vy / speed
    mu = min(mu, MU_CAP)
    if mu > 0.0:
        if _jammed(q1x, q1y, n1x, n1y, q2x, q2y, n2x, n2y, ux, uy, mu):
            return vx, vy, 0.0, 2
        tx, ty, om, found = _two_contact_modes(
            rx, ry, w, q1x, q1y, n1x, n1y, q2x, q2y, n2x, n2y, ux, uy, mu
        )
        if found:
            w_rate = om * speed / L
            return tx * speed + w_rate * cy, ty * speed - w_rate * cx, w_rate, 3
    x0, x1, x2, e0, e1, e2, ok = _two_constraint_line(
        q1x, q1y, n1x, n1y, q2x, q2y, n2x, n2y, ux, uy
    )
    if not ok:
        # Parallel contact normals through one line: one contact's solution.
        tx, ty, om, _, _ = twist_one(
            rx, ry, w, cmean, cx, cy, L, p1x, p1y, n1x, n1y, vx, vy, mu, hx, hy, ho
        )
        return tx, ty, om, 1
    tx, ty, om = _minimise_on_line(rx, ry, w, x0, x1, x2, e0, e1, e2)
    w_rate = om * speed / L
    return tx * speed + w_rate * cy, ty * speed - w_rate * cx, w_rate, 4


@numba.njit(cache=True)
def _solve_batch(points, loads, dist_index, contact, normal, velocity, mu, out, mode, status):
    """Loops over a flat batch. points (S, N, 2), loads (S, N); the rest (B, ...)."""
    cx, cy, scale, cmean, rxs, rys, ws = normalise_supports(points, loads)
    for b in range(contact.shape[0]):
        s = dist_index[b]
        tx, ty, om, m, st = twist_one(
            rxs[s],
            rys[s],
            ws[s],
            cmean[s],
            cx[s],
            cy[s],
            scale[s],
            contact[b, 0],
            contact[b, 1],
            normal[b, 0],
            normal[b, 1],
            velocity[b, 0],
            velocity[b, 1],
            mu[b],
        )
        out[b, 0] = tx
        out[b, 1] = ty
        out[b, 2] = om
        mode[b] = m
        status[b] = st


def collinear_supports(
    points: np.ndarray, loads: np.ndarray, tolerance: float = 1e-10
) -> np.ndarray:
    """Whether each distribution's loaded supports lie on one line, ``(...)``.

    The load-weighted second moment of the supports about their centre of
    friction is singular exactly then; it is tested relative to its trace.
    """
    w = loads / loads.sum(axis=-1, keepdims=True)
    centred = points - np.einsum("...n,...nd->...d", w, points)[..., None, :]
    moment = np.einsum("...n,...ni,...nj->...ij", w, centred, centred)
    trace = np.trace(moment, axis1=-2, axis2=-1)
    return np.linalg.det(moment) <= tolerance * trace**2


def _broadcast_problem(
    support_points, support_loads, contact_point, contact_normal, pusher_velocity, mu_contact
):
    points = np.asarray(support_points, dtype=np.float64)
    loads = np.asarray(support_loads, dtype=np.float64)
    if points.ndim < 2 or points.shape[-1] != 2:
        raise ValueError(f"support_points must be (..., N, 2), got shape {points.shape}")
    if loads.shape != points.shape[:-1]:
        raise ValueError(
            f"support_loads must be (..., N) matching support_points {points.shape}, got {loads.shape}"
        )
    if np.any(loads < 0) or np.any(loads.sum(axis=-1) <= 0):
        raise ValueError("support loads must be non-negative with a positive sum")
    if np.any(collinear_supports(points, loads)):
        raise ValueError(
            "the loaded supports are collinear (or fewer than two): the motion is indeterminate"
        )
    contact = np.asarray(contact_point, dtype=np.float64)
    normal = np.asarray(contact_normal, dtype=np.float64)
    velocity = np.asarray(pusher_velocity, dtype=np.float64)
    mu = np.asarray(mu_contact, dtype=np.float64)
    for name, arr in (
        ("contact_point", contact),
        ("contact_normal", normal),
        ("pusher_velocity", velocity),
    ):
        if arr.ndim < 1 or arr.shape[-1] != 2:
            raise ValueError(f"{name} must be (..., 2), got shape {arr.shape}")
    if np.any(mu < 0) or np.any(np.isnan(mu)):
        raise ValueError("mu_contact must be non-negative")
    dist_shape = points.shape[:-2]
    lead = np.broadcast_shapes(
        contact.shape[:-1], normal.shape[:-1], velocity.shape[:-1], mu.shape, dist_shape
    )
    size = int(np.prod(lead, dtype=np.int64))
    flat_points = np.ascontiguousarray(points.reshape(-1, points.shape[-2], 2))
    flat_loads = np.ascontiguousarray(loads.reshape(-1, loads.shape[-1]))
    index = np.broadcast_to(np.arange(flat_points.shape[0]).reshape(dist_shape), lead).reshape(size)
    flat = [
        np.ascontiguousarray(np.broadcast_to(a, lead + (2,)).reshape(size, 2))
        for a in (contact, normal, velocity)
    ]
    flat_mu = np.ascontiguousarray(np.broadcast_to(mu, lead).reshape(size))
    return lead, flat_points, flat_loads, np.ascontiguousarray(index), flat, flat_mu


def solve_quasistatic(
    support_points: npt.ArrayLike,
    support_loads: npt.ArrayLike,
    contact_point: npt.ArrayLike,
    contact_normal: npt.ArrayLike,
    pusher_velocity: npt.ArrayLike,
    mu_contact: npt.ArrayLike,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`quasistatic_twist` plus the contact mode and solver status.

    Returns:
        ``(twist, mode, status)``: twist ``(..., 3)``; mode ``(...,)`` int,
        0 stick, +1 slide with the pusher force along ``n + mu t``, -1 along
        ``n - mu t`` (``t`` is ``n`` turned 90 degrees counter-clockwise), 2 no
        motion (separating or zero push); status ``(...,)`` int, 0 smooth
        minimum (or stick), 1 a support is the centre of rotation, 2 pure
        translation, 3 stalled at floating-point precision next to a kink
        (relative error about 1e-7 against an independent minimiser).
    """
    lead, points, loads, index, (contact, normal, velocity), mu = _broadcast_problem(
        support_points, support_loads, contact_point, contact_normal, pusher_velocity, mu_contact
    )
    size = contact.shape[0]
    out = np.empty((size, 3))
    mode = np.empty(size, dtype=np.int64)
    status = np.empty(size, dtype=np.int64)
    _solve_batch(points, loads, index, contact, normal, velocity, mu, out, mode, status)
    return out.reshape(lead + (3,)), mode.reshape(lead), status.reshape(lead)


def quasistatic_twist(
    support_points: npt.ArrayLike,
    support_loads: npt.ArrayLike,
    contact_point: npt.ArrayLike,
    contact_normal: npt.ArrayLike,
    pusher_velocity: npt.ArrayLike,
    mu_contact: npt.ArrayLike,
) -> np.ndarray:
    """The part's instantaneous motion under a point push, by minimum power.

    Implements the minimum-power principle of Mason 1982 and Peshkin &
    Sanderson 1988 with the stick/slide contact modes of Mason 1986 and Lynch,
    Maekawa & Tanie 1992; see the module docstring for the method. Everything
    is in the part frame. Table friction is uniform, so its coefficient does
    not change the motion and is not an argument.

    Args:
        support_points: ``(N, 2)`` support positions (or ``(..., N, 2)``, one
            distribution per leading index, broadcast with the contact
            arguments). At least three non-collinear supports with positive
            load make the motion determinate.
        support_loads: ``(N,)`` non-negative normal loads (any common scale).
        contact_point: ``(..., 2)`` contact point on the part's boundary.
        contact_normal: ``(..., 2)`` contact normal pointing into the part
            (any length).
        pusher_velocity: ``(..., 2)`` velocity of the pusher's contact point.
        mu_contact: ``(...)`` pusher-part friction coefficient; 0 is a
            frictionless pusher, ``inf`` an infinitely rough one.

    Returns:
        ``(..., 3)`` twist ``(vx, vy, omega)``: the velocity of the part
        frame's origin and the counter-clockwise angular rate. Zero for a
        separating push (``n . v <= 0``).

    Example:
        >>> import numpy as np
        >>> square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * 0.05
        >>> twist = quasistatic_twist(square, np.ones(4), [0.0, -0.05], [0, 1], [0, 0.01], 0.3)
        >>> np.round(twist, 6).tolist()  # a push through the centre translates
        [0.0, 0.01, 0.0]
    """
    return solve_quasistatic(
        support_points, support_loads, contact_point, contact_normal, pusher_velocity, mu_contact
    )[0]
