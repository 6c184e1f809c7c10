"""The planner's compiled loops: the grid search (:mod:`drake_push.planning.search`)
and the C-space raster and hull normals (:mod:`drake_push.planning.cspace`).

These are numba functions. The planner does not import this module at
start: :mod:`drake_push.planning.compiled` calls them through an extension
module that numba's ahead-of-time compiler built from this file once per
install (importing it costs a millisecond, importing numba and loading its
JIT cache about a second), and imports this module, and numba with it, only
to build that extension or to run the same functions just in time when the
extension cannot be built or is refused (``DRAKE_PUSH_KERNELS=jit``, or
arguments of types it was not built for).

Every function is compiled ``nogil=True`` (and the extension's wrappers
release the GIL too, see :func:`drake_push.planning.compiled.build`): they
touch no Python object, so the planner's worker thread
(:mod:`drake_push.planning.background`) searches on the spare core while the
simulation runs Python on the other.

Any change here changes the extension's key, so the next run rebuilds it.
"""

from __future__ import annotations

import numba
import numpy as np

OPEN = 1
CLOSED = 2


@numba.njit(cache=True, nogil=True)
def _heuristic(c, target, ny, nk, s, wd):
    if target < 0:
        return 0.0  # no target: plain Dijkstra order
    ci, cj, ck = c // (ny * nk), (c // nk) % ny, c % nk
    ti, tj, tk = target // (ny * nk), (target // nk) % ny, target % nk
    dk = abs(ck - tk)
    dk = min(dk, nk - dk)
    return s * np.sqrt((ci - ti) ** 2 + (cj - tj) ** 2) + wd * dk


@numba.njit(cache=True, nogil=True)
def _sift_up(heap, pos, key, p):
    c = heap[p]
    while p > 0:
        q = (p - 1) >> 1
        if key[heap[q]] <= key[c]:
            break
        heap[p] = heap[q]
        pos[heap[p]] = p
        p = q
    heap[p] = c
    pos[c] = p


@numba.njit(cache=True, nogil=True)
def _sift_down(heap, pos, key, p, n):
    c = heap[p]
    while True:
        q = 2 * p + 1
        if q >= n:
            break
        if q + 1 < n and key[heap[q + 1]] < key[heap[q]]:
            q += 1
        if key[heap[q]] >= key[c]:
            break
        heap[p] = heap[q]
        pos[heap[p]] = p
        p = q
    heap[p] = c
    pos[c] = p


@numba.njit(cache=True, nogil=True)
def rekey(heap, pos, key, g, heap_size, target, ny, nk, s, wd):
    """Re-keys the open list for a new target and restores the heap."""
    n = heap_size[0]
    for p in range(n):
        c = heap[p]
        key[c] = g[c] + _heuristic(c, target, ny, nk, s, wd)
    for p in range(n // 2 - 1, -1, -1):
        _sift_down(heap, pos, key, p, n)


@numba.njit(cache=True, nogil=True)
def seed(source, g, key, parent, state, heap, pos, heap_size):
    g[source] = 0.0
    key[source] = 0.0
    parent[source] = source
    state[source] = OPEN
    heap[0] = source
    pos[source] = 0
    heap_size[0] = 1


@numba.njit(cache=True, nogil=True)
def seed_many(sources, costs, g, key, parent, state, heap, pos, heap_size):
    """Opens several source cells at once, each at its own initial distance:
    the search then runs from a virtual source joined to each by an edge of
    that cost, so closed cells hold the least (initial cost + grid distance)
    over the sources. ``sources`` must be distinct free cells."""
    heap_size[0] = 0
    for m in range(sources.shape[0]):
        c = sources[m]
        g[c] = costs[m]
        key[c] = costs[m]
        parent[c] = c
        state[c] = OPEN
        p = heap_size[0]
        heap[p] = c
        pos[c] = p
        heap_size[0] = p + 1
        _sift_up(heap, pos, key, p)


@numba.njit(cache=True, nogil=True)
def run(
    free, shape, offsets, cost, toward, stop, budget, interrupt, g, key, parent, state, heap,
    pos, heap_size, s, wd, counters,
):  # fmt: skip
    """Expands cells until ``stop`` is closed (returns True), the open list is
    empty, ``budget`` cells have been expanded by this call (``budget < 0``:
    no limit), or another thread sets a flag of ``interrupt`` (looked at
    every 256 expansions; all three False); ``stop = -1`` explores everything
    reachable. New keys are ordered ``toward`` a cell (the A* heuristic; -1:
    by distance alone, Dijkstra's order), which must be the cell the open
    list was last re-keyed for. ``counters[0]`` accumulates the expansions."""
    nx, ny, nk = shape[0], shape[1], shape[2]
    if stop >= 0 and state[stop] == CLOSED:
        return True
    expanded = 0
    while heap_size[0] > 0:
        if budget >= 0 and expanded >= budget:
            return False
        if expanded & 255 == 0:
            for flag in range(interrupt.shape[0]):
                if interrupt[flag] != 0:
                    return False
        expanded += 1
        c = heap[0]
        n = heap_size[0] - 1
        heap_size[0] = n
        if n > 0:
            heap[0] = heap[n]
            pos[heap[0]] = 0
            _sift_down(heap, pos, key, 0, n)
        pos[c] = -1
        state[c] = CLOSED
        counters[0] += 1
        # Expand even the target before stopping: a resumed search relies on
        # every closed cell having relaxed its neighbours.
        ci, cj, ck = c // (ny * nk), (c // nk) % ny, c % nk
        gc = g[c]
        for m in range(offsets.shape[0]):
            i = ci + offsets[m, 0]
            j = cj + offsets[m, 1]
            if i < 0 or i >= nx or j < 0 or j >= ny:
                continue
            k = (ck + offsets[m, 2]) % nk
            d = (i * ny + j) * nk + k
            if not free[d] or state[d] == CLOSED:
                continue
            candidate = gc + cost[m]
            if state[d] == OPEN:
                if candidate < g[d]:
                    g[d] = candidate
                    parent[d] = c
                    key[d] = candidate + _heuristic(d, toward, ny, nk, s, wd)
                    _sift_up(heap, pos, key, pos[d])
            else:
                g[d] = candidate
                parent[d] = c
                key[d] = candidate + _heuristic(d, toward, ny, nk, s, wd)
                state[d] = OPEN
                p = heap_size[0]
                heap[p] = d
                pos[d] = p
                heap_size[0] = p + 1
                _sift_up(heap, pos, key, p)
        if c == stop:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def path_cells(parent, start):
    """How many cells lie on the parent walk from ``start`` to the source."""
    n = 1
    c = start
    while parent[c] != c:
        c = parent[c]
        n += 1
    return n


@numba.njit(cache=True, nogil=True)
def walk_parents(parent, start, out):
    """Writes the cells from ``start`` to the source into ``out``; returns the count."""
    n = 0
    c = start
    while True:
        out[n] = c
        n += 1
        if parent[c] == c:
            return n
        c = parent[c]


@numba.njit(cache=True, nogil=True)
def segment_free(free, shape, x0, y0, theta0, s, dtheta, a, b):
    """True if every configuration on the straight segment a -> b (x, y,
    theta; theta unwrapped) lies in a free cell: a 3-D voxel traversal."""
    nx, ny, nk = shape[0], shape[1], shape[2]
    u0 = np.empty(3)
    u1 = np.empty(3)
    u0[0] = (a[0] - x0) / s + 0.5
    u0[1] = (a[1] - y0) / s + 0.5
    u0[2] = (a[2] - theta0) / dtheta + 0.5
    u1[0] = (b[0] - x0) / s + 0.5
    u1[1] = (b[1] - y0) / s + 0.5
    u1[2] = (b[2] - theta0) / dtheta + 0.5
    cell = np.empty(3, dtype=np.int64)
    last = np.empty(3, dtype=np.int64)
    step = np.empty(3, dtype=np.int64)
    t_max = np.empty(3)
    t_delta = np.empty(3)
    for ax in range(3):
        cell[ax] = int(np.floor(u0[ax]))
        last[ax] = int(np.floor(u1[ax]))
        d = u1[ax] - u0[ax]
        if d > 0:
            step[ax] = 1
            t_delta[ax] = 1.0 / d
            t_max[ax] = (cell[ax] + 1 - u0[ax]) / d
        elif d < 0:
            step[ax] = -1
            t_delta[ax] = -1.0 / d
            t_max[ax] = (cell[ax] - u0[ax]) / d
        else:
            step[ax] = 0
            t_delta[ax] = np.inf
            t_max[ax] = np.inf
    guard = 0
    limit = abs(last[0] - cell[0]) + abs(last[1] - cell[1]) + abs(last[2] - cell[2]) + 3
    while True:
        i, j = cell[0], cell[1]
        if i < 0 or i >= nx or j < 0 or j >= ny:
            return False
        k = cell[2] % nk
        if not free[(i * ny + j) * nk + k]:
            return False
        if cell[0] == last[0] and cell[1] == last[1] and cell[2] == last[2]:
            return True
        guard += 1
        if guard > limit:
            return False  # lost to rounding: refuse rather than guess
        ax = 0
        if t_max[1] < t_max[ax]:
            ax = 1
        if t_max[2] < t_max[ax]:
            ax = 2
        if t_max[ax] > 1.0:
            return True
        cell[ax] += step[ax]
        t_max[ax] += t_delta[ax]


@numba.njit(cache=True, nogil=True)
def shortcut(free, shape, x0, y0, theta0, s, dtheta, points, keep):
    """Greedy string pulling: from each kept waypoint, jump to the furthest
    later waypoint it sees in a straight free line. Visibility along a
    grid path is nearly monotone, so the furthest one is found by galloping
    (1, 2, 4, ... ahead) and then bisecting: O(log n) traversals per kept
    waypoint instead of O(n). Marks ``keep``; returns the number kept."""
    n = points.shape[0]
    keep[:] = False
    keep[0] = True
    keep[n - 1] = True
    count = 1
    i = 0
    while i < n - 1:
        good = i + 1  # a neighbouring cell centre is always reachable
        bad = n
        step = 1
        while good + step < n:
            j = good + step
            if segment_free(free, shape, x0, y0, theta0, s, dtheta, points[i], points[j]):
                good = j
                step *= 2
            else:
                bad = j
                break
        while bad - good > 1:
            j = (good + bad) // 2
            if segment_free(free, shape, x0, y0, theta0, s, dtheta, points[i], points[j]):
                good = j
            else:
                bad = j
        keep[good] = True
        count += 1
        i = good
    return count


@numba.njit(cache=True, nogil=True)
def _edge_normal(p, p0, p1, k):
    """The outward unit normal of edge ``k`` of the CCW polygon ``p[p0:p1]``
    (from its vertex ``k`` to the next), and the polygon's support along it,
    ``max n.p``."""
    a = p0 + k
    b = p0 + (k + 1) % (p1 - p0)
    ex = p[b, 0] - p[a, 0]
    ey = p[b, 1] - p[a, 1]
    length = np.sqrt(ey * ey + ex * ex)
    nx = ey / length
    ny = -ex / length
    high = -np.inf
    for j in range(p0, p1):
        high = max(high, nx * p[j, 0] + ny * p[j, 1])
    return nx, ny, high


@numba.njit(cache=True, nogil=True)
def _gap(p, p0, p1, q, q0, q1):
    """The separating-axis gap of convex polygons ``p[p0:p1]`` and
    ``q[q0:q1]`` (CCW rows) along ``p``'s edge normals: the largest, over
    its edges, of ``min n.q - max n.p`` (as ``polygon.convex_separation``
    computes it, one polygon at a time)."""
    best = -np.inf
    for k in range(p1 - p0):
        nx, ny, high = _edge_normal(p, p0, p1, k)
        low = np.inf
        for j in range(q0, q1):
            low = min(low, nx * q[j, 0] + ny * q[j, 1])
        best = max(best, low - high)
    return best


@numba.njit(cache=True, nogil=True)
def _edge_supports(p, ends):
    """For every edge of the polygons ``p[ends[i]:ends[i + 1]]``: its unit
    normal (as :func:`_gap` computes it) and the polygon's support along it,
    ``max n.p``. The obstacles' do not move: computed once per call."""
    normals = np.empty((p.shape[0], 2))
    high = np.empty(p.shape[0])
    for i in range(ends.shape[0] - 1):
        p0, p1 = ends[i], ends[i + 1]
        for k in range(p1 - p0):
            normals[p0 + k, 0], normals[p0 + k, 1], high[p0 + k] = _edge_normal(p, p0, p1, k)
    return normals, high


@numba.njit(cache=True, nogil=True)
def _fixed_gap(normals, high, b0, b1, q, q0, q1):
    """:func:`_gap` of the polygon whose edges ``b0:b1`` have ``normals`` and
    supports ``high`` (:func:`_edge_supports`) against ``q[q0:q1]``."""
    best = -np.inf
    for k in range(b0, b1):
        low = np.inf
        for j in range(q0, q1):
            low = min(low, normals[k, 0] * q[j, 0] + normals[k, 1] * q[j, 1])
        best = max(best, low - high[k])
    return best


@numba.njit(cache=True, nogil=True)
def _clearance_at(x, y, theta, vertices, pieces, piece_ends, obstacles, obstacle_ends, bounds,
                  normals, high, placed, near):  # fmt: skip
    """The part's clearance at one pose (see :func:`clearance_many`);
    ``normals`` and ``high`` the obstacles' :func:`_edge_supports`,
    ``placed`` scratch space for the pieces' placed vertices. Only the
    (part piece, obstacle piece) pairs where ``near`` is True count
    (:func:`segments_clear` leaves out those it has proved far)."""
    c, s = np.cos(theta), np.sin(theta)
    x_low, x_high, y_low, y_high = np.inf, -np.inf, np.inf, -np.inf
    for v in range(vertices.shape[0]):
        wx = c * vertices[v, 0] - s * vertices[v, 1] + x
        wy = s * vertices[v, 0] + c * vertices[v, 1] + y
        x_low, x_high = min(x_low, wx), max(x_high, wx)
        y_low, y_high = min(y_low, wy), max(y_high, wy)
    result = min(
        min(x_low - bounds[0], bounds[2] - x_high), min(y_low - bounds[1], bounds[3] - y_high)
    )
    for v in range(pieces.shape[0]):
        placed[v, 0] = c * pieces[v, 0] - s * pieces[v, 1] + x
        placed[v, 1] = s * pieces[v, 0] + c * pieces[v, 1] + y
    for a in range(piece_ends.shape[0] - 1):
        a0, a1 = piece_ends[a], piece_ends[a + 1]
        for b in range(obstacle_ends.shape[0] - 1):
            if not near[a, b]:
                continue
            b0, b1 = obstacle_ends[b], obstacle_ends[b + 1]
            gap = max(
                _gap(placed, a0, a1, obstacles, b0, b1),
                _fixed_gap(normals, high, b0, b1, placed, a0, a1),
            )
            result = min(result, gap)
    return result


@numba.njit(cache=True, nogil=True)
def clearance_many(poses, vertices, pieces, piece_ends, obstacles, obstacle_ends, bounds, out):
    """``out[m]``: the part's clearance at ``poses[m]`` (``CollisionChecker.clearance``,
    the same arithmetic in the same order): the least of its margins inside
    the table ``bounds`` (xmin, ymin, xmax, ymax; ``vertices`` the part's
    outline) and, for every pair of a part piece (rows ``piece_ends[a]:piece_ends[a + 1]``
    of ``pieces``) and an obstacle piece (likewise), their separating-axis gap."""
    placed = np.empty((pieces.shape[0], 2))
    normals, high = _edge_supports(obstacles, obstacle_ends)
    every = np.ones((piece_ends.shape[0] - 1, obstacle_ends.shape[0] - 1), dtype=np.bool_)
    for m in range(poses.shape[0]):
        out[m] = _clearance_at(
            poses[m, 0], poses[m, 1], poses[m, 2], vertices, pieces, piece_ends, obstacles,
            obstacle_ends, bounds, normals, high, placed, every,
        )  # fmt: skip


#: :func:`segments_clear` checks every this many samples first.
SAMPLE_STRIDE = 4


@numba.njit(cache=True, nogil=True)
def segments_clear(pose, deltas, steps, floor, vertices, pieces, piece_ends, obstacles,
                   obstacle_ends, bounds, out):  # fmt: skip
    """``out[m]``: whether the part keeps a clearance of at least ``floor``
    at every sample ``pose + (t / steps[m]) deltas[m]``, t = 0 .. steps[m],
    of the straight segment from ``pose`` by ``deltas[m]``; stops at a
    segment's first sample found below it (the answer is the same), the
    samples taken every :data:`SAMPLE_STRIDE`-th first. Pairs of pieces
    proved to stay above ``floor`` over a segment are left out of its
    samples (:func:`_near_pairs`)."""
    placed = np.empty((pieces.shape[0], 2))
    normals, high = _edge_supports(obstacles, obstacle_ends)
    centres, radii = _piece_discs(pieces, piece_ends)
    near = np.empty((piece_ends.shape[0] - 1, obstacle_ends.shape[0] - 1), dtype=np.bool_)
    for m in range(deltas.shape[0]):
        _near_pairs(pose, deltas[m], floor, centres, radii, normals, high, obstacle_ends, near)
        clear = True
        n = steps[m]
        # Every SAMPLE_STRIDE-th sample first, then the rest: the same
        # samples, but a segment that fails has a run of failing samples,
        # met about twice as soon (on clutter_t's connections, 4344 samples
        # checked before the first failure against 8426 in order).
        for coarse in (True, False):
            for t in range(n + 1):
                if (t % SAMPLE_STRIDE == 0) != coarse:
                    continue
                f = t / n
                x = pose[0] + f * deltas[m, 0]
                y = pose[1] + f * deltas[m, 1]
                theta = pose[2] + f * deltas[m, 2]
                c = _clearance_at(
                    x, y, theta, vertices, pieces, piece_ends, obstacles, obstacle_ends, bounds,
                    normals, high, placed, near,
                )  # fmt: skip
                if not c >= floor:
                    clear = False
                    break
            if not clear:
                break
        out[m] = clear


#: How much more than the floor a pair's bound must show to be skipped (m):
#: far above the rounding of the few operations that separate the bound
#: from the gap it bounds.
_SKIP_MARGIN = 1e-9


@numba.njit(cache=True, nogil=True)
def _piece_discs(pieces, piece_ends):
    """Each part piece's vertex centroid (part frame) and the radius about
    it that holds all its vertices."""
    count = piece_ends.shape[0] - 1
    centres = np.zeros((count, 2))
    radii = np.zeros(count)
    for a in range(count):
        a0, a1 = piece_ends[a], piece_ends[a + 1]
        for v in range(a0, a1):
            centres[a, 0] += pieces[v, 0] / (a1 - a0)
            centres[a, 1] += pieces[v, 1] / (a1 - a0)
        for v in range(a0, a1):
            dx, dy = pieces[v, 0] - centres[a, 0], pieces[v, 1] - centres[a, 1]
            radii[a] = max(radii[a], np.sqrt(dx * dx + dy * dy))
    return centres, radii


@numba.njit(cache=True, nogil=True)
def _near_pairs(pose, delta, floor, centres, radii, normals, high, obstacle_ends, near):
    """``near[a, b]``: whether part piece ``a`` and obstacle piece ``b`` may
    come closer than ``floor`` anywhere on the segment from ``pose`` by
    ``delta``; False only where their gap provably stays above it, so that
    skipping those pairs leaves every sample's ``clearance >= floor`` as it
    was.

    The bound: the pair's gap is at least its :func:`_fixed_gap`, whose term
    for obstacle edge ``k`` is at least ``n_k . c - r - high_k`` for a
    piece within radius ``r`` of ``c``; over the segment the piece's centre
    moves by at most ``|delta_xy| + |centre| |delta_theta|`` (the sample's
    translation, and an arc about the part's origin)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    travel = np.sqrt(delta[0] * delta[0] + delta[1] * delta[1])
    for a in range(centres.shape[0]):
        ox, oy = centres[a, 0], centres[a, 1]
        x = c * ox - s * oy + pose[0]
        y = s * ox + c * oy + pose[1]
        reach = radii[a] + travel + np.sqrt(ox * ox + oy * oy) * abs(delta[2])
        for b in range(obstacle_ends.shape[0] - 1):
            bound = -np.inf
            for k in range(obstacle_ends[b], obstacle_ends[b + 1]):
                bound = max(bound, normals[k, 0] * x + normals[k, 1] * y - high[k])
            near[a, b] = not (bound - reach >= floor + _SKIP_MARGIN)


@numba.njit(cache=True, nogil=True)
def _hull_normals(points):
    """Outward unit facet normals of the convex hull of each row of
    ``points`` (K, n, 2), each row sorted by x then y, by Andrew's monotone
    chain; (K, n, 2), each row padded by repeating its last normal."""
    K, n = points.shape[0], points.shape[1]
    out = np.empty((K, n, 2))
    hull = np.empty((2 * n + 1, 2))
    for k in range(K):
        p = points[k]
        m = 0
        for sweep in range(2):
            start = m
            for t in range(n):
                q = p[t] if sweep == 0 else p[n - 1 - t]
                while m >= start + 2:
                    o, a = hull[m - 2], hull[m - 1]
                    if (a[0] - o[0]) * (q[1] - o[1]) - (a[1] - o[1]) * (q[0] - o[0]) > 1e-15:
                        break
                    m -= 1
                hull[m] = q
                m += 1
            m -= 1  # the last point starts the other chain
        count = 0
        for t in range(m):
            a, b = hull[t], hull[(t + 1) % m]
            ex, ey = b[0] - a[0], b[1] - a[1]
            length = np.sqrt(ex * ex + ey * ey)
            if length > 0:
                out[k, count, 0] = ey / length
                out[k, count, 1] = -ex / length
                count += 1
        for t in range(count, n):
            out[k, t] = out[k, count - 1]
    return out


@numba.njit(cache=True, nogil=True)
def _raster(free, normals, offsets, x0, y0, s, k_of):
    """Marks blocked every cell centre inside each convex polygon (given as
    half-planes) of its slice."""
    nx, ny = free.shape[0], free.shape[1]
    for p in range(normals.shape[0]):
        k = k_of[p]
        # The axis-aligned normals (rows of the fixed block) give the bbox.
        xhi, xlo, yhi, ylo = np.inf, -np.inf, np.inf, -np.inf
        for m in range(normals.shape[1]):
            nxm, nym = normals[p, m, 0], normals[p, m, 1]
            if nxm == 1.0 and nym == 0.0:
                xhi = min(xhi, offsets[p, m])
            elif nxm == -1.0 and nym == 0.0:
                xlo = max(xlo, -offsets[p, m])
            elif nxm == 0.0 and nym == 1.0:
                yhi = min(yhi, offsets[p, m])
            elif nxm == 0.0 and nym == -1.0:
                ylo = max(ylo, -offsets[p, m])
        i0 = max(0, int(np.ceil((xlo - x0) / s)))
        i1 = min(nx - 1, int(np.floor((xhi - x0) / s)))
        j0 = max(0, int(np.ceil((ylo - y0) / s)))
        j1 = min(ny - 1, int(np.floor((yhi - y0) / s)))
        for i in range(i0, i1 + 1):
            cx = x0 + i * s
            for j in range(j0, j1 + 1):
                if not free[i, j, k]:
                    continue
                cy = y0 + j * s
                inside = True
                for m in range(normals.shape[1]):
                    if normals[p, m, 0] * cx + normals[p, m, 1] * cy > offsets[p, m]:
                        inside = False
                        break
                if inside:
                    free[i, j, k] = False
