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

import math

import numpy as np

from drake_push.planning.compiled import Kernel
from drake_push.planning.memory import check_memory, search_bytes

#: Cell states in ``state`` (the values :mod:`drake_push.planning.kernels` writes).
OPEN = 1
CLOSED = 2
#: Runs a search records for :meth:`GridSearch.repeat`, at most: a planner
#: queried this often before it is made pure is not worth repeating.
MAX_CALLS = 100_000
#: An interrupt flag nothing sets.
_NEVER = np.zeros(2, dtype=np.int8)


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


# The compiled loops live in :mod:`drake_push.planning.kernels`; these call
# them through the extension built ahead of time (no numba import), see
# :mod:`drake_push.planning.compiled`.
rekey = Kernel("rekey")
seed = Kernel("seed")
seed_many = Kernel("seed_many")
run = Kernel("run")
path_cells = Kernel("path_cells")
walk_parents = Kernel("walk_parents")
segment_free = Kernel("segment_free")
shortcut = Kernel("shortcut")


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
        n = math.prod(int(v) for v in shape)
        check_memory(
            search_bytes(n),
            f"the search over {n:,} cells",
            "use a coarser cell size or fewer theta slices",
        )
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
        #: ``(toward, stop, expanded)`` of every run so far, for :meth:`repeat`
        #: (None: not recorded).
        self.calls: list[tuple[int, int, int]] | None = []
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

    def repeat(self, calls, interrupt: np.ndarray | None = None) -> bool:
        """Makes ``calls`` (another search's :attr:`calls`, from the same
        sources) on this new search, which then stands exactly where that
        one stood: the kernels are deterministic, and each call is repeated
        with the expansions it made as its budget (however it ended). A
        thread can so rebuild a search privately instead of copying it
        under a lock (:meth:`GridPlanner.private_search
        <drake_push.planning.planner.GridPlanner.private_search>`).

        Returns True; False if a flag of ``interrupt`` was set before the
        calls were all made (the search is then partway, to be dropped).
        """
        if self.expansions:
            raise ValueError("repeat() needs a new search, not one that has run")
        interrupt = _NEVER if interrupt is None else interrupt
        for toward, stop, expanded in calls:
            before = self.expansions
            self._run(int(toward), int(stop), int(expanded), interrupt)
            if self.expansions - before < expanded:
                return False
        return True

    @property
    def expansions(self) -> int:
        return int(self.counters[0])

    @property
    def exhausted(self) -> bool:
        """Every cell that can reach the source is closed."""
        return int(self.heap_size[0]) == 0

    def closed(self, cell: int) -> bool:
        return bool(self.state[cell] == CLOSED)

    def reach(self, target: int, toward: int | None = None) -> bool:
        """Closes ``target`` (flat index; -1 for everything); True if reached.

        The open list is ordered towards ``toward`` (default: ``target``
        itself, A*'s fewest expansions); ``toward=-1`` keeps Dijkstra's order
        by distance alone, in which cells close in the same order whichever
        targets are asked for, so that every closed cell's distance and
        parent are those a complete search gives (see :meth:`advance`).
        """
        if target >= 0 and self.closed(target):
            return True
        return self._run(target if toward is None else toward, target, -1, _NEVER)

    def advance(self, budget: int, interrupt: np.ndarray | None = None) -> bool:
        """Expands at most ``budget`` cells in Dijkstra's order (by distance
        from the source), stopping early once another thread sets a flag of
        ``interrupt`` (an int8 array; looked at every 256 cells): one
        bounded chunk of :meth:`complete`. Chunks add up to exactly the
        complete search: the order never depends on where a chunk ended, nor
        on ``reach(target, toward=-1)`` calls between them. Returns whether
        the search is exhausted."""
        if not self.exhausted:
            self._run(-1, -1, int(budget), _NEVER if interrupt is None else interrupt)
        return self.exhausted

    def _run(self, toward: int, stop: int, budget: int, interrupt: np.ndarray) -> bool:
        if toward != self.target:
            rekey(
                self.heap, self.pos, self.key, self.distance, self.heap_size, toward,
                self.shape[1], self.shape[2], self.cell_size, self.wd,
            )  # fmt: skip
            self.target = toward
        before = self.expansions
        reached = run(
            self.free, self.shape, self.offsets, self.cost, toward, stop, budget, interrupt,
            self.distance, self.key, self.parent, self.state, self.heap, self.pos,
            self.heap_size, self.cell_size, self.wd, self.counters,
        )  # fmt: skip
        if self.calls is not None:
            if len(self.calls) < MAX_CALLS:
                self.calls.append((toward, stop, self.expansions - before))
            else:
                self.calls = None  # too long a history to keep: it cannot be repeated
        return reached

    def complete(self) -> None:
        self.reach(-1)

    def path(self, start: int) -> np.ndarray:
        """Flat indices from a closed ``start`` along parents to the source."""
        cells = np.empty(path_cells(self.parent, start), dtype=np.int64)
        walk_parents(self.parent, start, cells)
        return cells
