"""Compiled graph search on the implicit (x, y, theta) grid.

A* runs *from the goal*, with the 26 neighbours of a cell (theta wraps round)
and edge cost ``|dp| + w |dtheta|`` between cell centres. Because the
heuristic (the same metric to the target cell) is consistent, every cell the
search has closed holds its exact distance to the goal and a parent pointer
towards it: a navigation function over the explored region. Re-planning from
a closed cell is a walk along parents; from a cell not yet closed the search
is resumed (its open list re-keyed for the new target), so the work done
for the first plan is never repeated. An exhausted open list proves that no
path exists on this grid.

Moving between two free neighbouring cells is collision-free: the straight
line between their centres stays within the two closed cells (half in
each), and a free cell is free over its whole closed extent.

Straight shortcuts are checked with an exact voxel traversal (Amanatides &
Woo 1987) that visits every cell the segment passes through.
"""

from __future__ import annotations

import numba
import numpy as np

OPEN = 1
CLOSED = 2


def neighbour_offsets(cell_size: float, dtheta: float, rotation_weight: float):
    """The 26 neighbour offsets (di, dj, dk) and their costs."""
    offsets = np.array(
        [
            (i, j, k)
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
            if (i, j, k) != (0, 0, 0)
        ],
        dtype=np.int64,
    )
    cost = cell_size * np.hypot(offsets[:, 0], offsets[:, 1]) + rotation_weight * dtheta * np.abs(
        offsets[:, 2]
    )
    return offsets, cost


@numba.njit(cache=True)
def _heuristic(c, target, ny, nk, s, wd):
    if target < 0:
        return 0.0  # no target: plain Dijkstra order
    ci, cj, ck = c // (ny * nk), (c // nk) % ny, c % nk
    ti, tj, tk = target // (ny * nk), (target // nk) % ny, target % nk
    dk = abs(ck - tk)
    dk = min(dk, nk - dk)
    return s * np.sqrt((ci - ti) ** 2 + (cj - tj) ** 2) + wd * dk


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def rekey(heap, pos, key, g, heap_size, target, ny, nk, s, wd):
    """Re-keys the open list for a new target and restores the heap."""
    n = heap_size[0]
    for p in range(n):
        c = heap[p]
        key[c] = g[c] + _heuristic(c, target, ny, nk, s, wd)
    for p in range(n // 2 - 1, -1, -1):
        _sift_down(heap, pos, key, p, n)


@numba.njit(cache=True)
def seed(source, g, key, parent, state, heap, pos, heap_size):
    g[source] = 0.0
    key[source] = 0.0
    parent[source] = source
    state[source] = OPEN
    heap[0] = source
    pos[source] = 0
    heap_size[0] = 1


@numba.njit(cache=True)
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


@numba.njit(cache=True)
def run(
    free, shape, offsets, cost, target, g, key, parent, state, heap, pos, heap_size, s, wd, counters
):
    """Expands cells until ``target`` is closed (returns True) or the open list
    is empty (False); ``target = -1`` explores everything reachable.
    ``counters[0]`` accumulates the expansions."""
    nx, ny, nk = shape[0], shape[1], shape[2]
    if target >= 0 and state[target] == CLOSED:
        return True
    while heap_size[0] > 0:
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
                    key[d] = candidate + _heuristic(d, target, ny, nk, s, wd)
                    _sift_up(heap, pos, key, pos[d])
            else:
                g[d] = candidate
                parent[d] = c
                key[d] = candidate + _heuristic(d, target, ny, nk, s, wd)
                state[d] = OPEN
                p = heap_size[0]
                heap[p] = d
                pos[d] = p
                heap_size[0] = p + 1
                _sift_up(heap, pos, key, p)
        if c == target:
            return True
    return False


@numba.njit(cache=True)
def path_cells(parent, start):
    """How many cells lie on the parent walk from ``start`` to the source."""
    n = 1
    c = start
    while parent[c] != c:
        c = parent[c]
        n += 1
    return n


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


@numba.njit(cache=True)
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


class GridSearch:
    """A resumable A* from one source cell (or several, each with an initial
    distance) over a grid's free cells.

    Holds the search's arrays (distances, parents, the indexed open list);
    :meth:`reach` closes a target cell, resuming where the last call stopped
    and re-keying the open list when the target changes; :meth:`complete`
    closes everything reachable. Closed cells hold exact distances to the
    source and a parent pointer towards it.

    Args:
        free: flat (nx * ny * n_theta,) bool, True where a cell is free.
        shape: (nx, ny, n_theta).
        cell_size: m; dtheta: rad; rotation_weight: m/rad (the metric).
        source: flat index of the source cell (must be free), or an array of
            distinct source cells.
        source_cost: with an array of sources, each one's initial distance
            (default 0). The heuristic stays consistent, so closed cells
            still hold exact distances: the least initial distance plus grid
            distance over the sources; parent walks end at a source.
    """

    def __init__(self, free, shape, cell_size, dtheta, rotation_weight, source, source_cost=None):
        n = int(np.prod(shape))
        self.free = free
        self.shape = np.asarray(shape, dtype=np.int64)
        self.cell_size = float(cell_size)
        self.wd = float(rotation_weight) * float(dtheta)
        self.offsets, self.cost = neighbour_offsets(cell_size, dtheta, rotation_weight)
        # Only `state` needs initialising (calloc'd pages cost nothing until
        # touched); the others are read only for cells the search has seen.
        index = np.int32 if n < 2**31 else np.int64
        self.state = np.zeros(n, dtype=np.int8)
        self.distance = np.empty(n)
        self.key = np.empty(n)
        self.parent = np.empty(n, dtype=index)
        self.heap = np.empty(n, dtype=index)
        self.pos = np.empty(n, dtype=index)
        self.heap_size = np.zeros(1, dtype=np.int64)
        self.counters = np.zeros(1, dtype=np.int64)
        self.target = -2  # no target keyed yet
        if np.ndim(source) == 0:
            seed(
                int(source),
                self.distance,
                self.key,
                self.parent,
                self.state,
                self.heap,
                self.pos,
                self.heap_size,
            )
        else:
            sources = np.asarray(source, dtype=np.int64)
            costs = (
                np.zeros(len(sources))
                if source_cost is None
                else np.asarray(source_cost, dtype=np.float64)
            )
            if len(sources) == 0 or len(costs) != len(sources):
                raise ValueError("give at least one source and one cost per source")
            seed_many(
                sources,
                costs,
                self.distance,
                self.key,
                self.parent,
                self.state,
                self.heap,
                self.pos,
                self.heap_size,
            )

    @property
    def expansions(self) -> int:
        return int(self.counters[0])

    @property
    def exhausted(self) -> bool:
        """Every cell that can reach the source is closed."""
        return int(self.heap_size[0]) == 0

    def closed(self, cell: int) -> bool:
        return bool(self.state[cell] == CLOSED)

    def reach(self, target: int) -> bool:
        """Closes ``target`` (flat index; -1 for everything); True if reached."""
        if target >= 0 and self.closed(target):
            return True
        if target != self.target:
            rekey(
                self.heap, self.pos, self.key, self.distance, self.heap_size, target,
                self.shape[1], self.shape[2], self.cell_size, self.wd,
            )  # fmt: skip
            self.target = target
        return run(
            self.free, self.shape, self.offsets, self.cost, target, self.distance,
            self.key, self.parent, self.state, self.heap, self.pos, self.heap_size,
            self.cell_size, self.wd, self.counters,
        )  # fmt: skip

    def complete(self) -> None:
        self.reach(-1)

    def path(self, start: int) -> np.ndarray:
        """Flat indices from a closed ``start`` along parents to the source."""
        cells = np.empty(path_cells(self.parent, start), dtype=np.int64)
        walk_parents(self.parent, start, cells)
        return cells
