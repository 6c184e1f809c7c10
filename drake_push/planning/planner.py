"""The global planner: grid C-space, A* navigation from the goal, segments.

:class:`GridPlanner` holds one grid level: its C-space and a resumable search
from the goal, so that :meth:`GridPlanner.plan_from` any other pose costs a
walk along parent pointers (or resumes the search). :func:`plan` runs the
coarse-to-fine schedule of a scenario's ``planner.levels``: the first level
that finds a path answers; if the finest level's search exhausts its open
list, no path exists at that resolution.

The path metric is translation plus ``rotation_weight`` (m/rad) times the
absolute rotation. Paths are the search's cell path shortened by straight
shortcuts that an exact voxel traversal proves free; each straight run is a
:class:`~drake_push.planning.types.Segment`.

A free cell is free over its whole extent, so a start or goal *touching* an
obstacle (a block slid against a wall, a peg at the bottom of its slot, a
re-plan from a part in contact) usually sits in a blocked cell. Such a pose
is *connected*: one straight segment, checked by the exact
:class:`~drake_push.planning.collision.CollisionChecker`, joins it to a free
cell nearby (within :data:`CONNECT_CELLS` cells and :data:`CONNECT_SLICES`
slices). A connection never crosses an obstacle, so it never invents a path.

Re-planning inside a run uses a *pure* planner (:meth:`Planner.make_pure`):
every search is continued only in Dijkstra's order from the goal, so a
closed cell's distance and parent are final the moment it closes, and every
answer is the one a completed navigation function gives, whatever has been
explored so far. That lets a worker thread
(:mod:`drake_push.planning.background`) finish the searches and build finer
levels while the part moves, without changing any answer: a query only
does itself the part of the search it needs, and the worker continues a
private search of its own (:meth:`GridPlanner.private_search`) that it
hands over once complete (:meth:`GridPlanner.adopt`). A
:class:`PlannerLock` per level (and one for the planner's own state) keeps
the threads apart.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from drake_push.angles import wrap_angle
from drake_push.planning import compiled, search
from drake_push.planning.collision import CollisionChecker
from drake_push.planning.cspace import (
    CSpace,
    Grid,
    build_cspace,
    build_surely_blocked,
    describe_grid,
    make_grid,
)
from drake_push.planning.memory import GridTooLargeError, check_memory, cspace_bytes, search_bytes
from drake_push.planning.types import Segment
from drake_push.scenario import Scenario

#: Levels larger than this check their start and goal cells before building.
PRECHECK_CELLS = 200_000
#: The largest grid a level may have (about 40 bytes of memory a cell).
MAX_CELLS = 60_000_000
#: How far a connection from a pose in a blocked cell may reach: cells
#: either side in x and y ...
CONNECT_CELLS = 3
#: ... and theta slices either side.
CONNECT_SLICES = 2
#: How deep (m) a start pose may penetrate an obstacle and still be
#: connected: the paper's sensing error (1 cm), since a re-plan starts from
#: a noisy estimate of a part that may be in contact. Deeper, the estimate is
#: not of a part in contact, and the pose gets no plan.
START_PENETRATION = 0.01
#: Connections checked in the first batch, each next batch twice as many:
#: the nearest usually connects, and a pose that connects nowhere checks
#: them all in a few calls (the answer is the same for any batching).
CONNECT_BATCH = 1


class PlannerLock:
    """The re-entrant lock that every method reading or advancing a level's
    search holds (``with lock:``). The background worker searches a private
    search outside it and takes it only to hand that search over
    (:meth:`GridPlanner.adopt`), so a query waits at most for a swap.
    """

    def __init__(self) -> None:
        self._lock = threading.RLock()

    def __enter__(self) -> PlannerLock:
        self._lock.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self._lock.release()


def _locked(method):
    """Runs a planner method holding its :class:`PlannerLock`."""

    @functools.wraps(method)
    def locked(self, *args, **kwargs):
        with self.lock:
            return method(self, *args, **kwargs)

    return locked


def check_level(scenario: Scenario, cell_size: float, theta_slices: int) -> Grid:
    """The grid of one planner level, refused before anything is allocated
    when it has more than :data:`MAX_CELLS` cells or its C-space, inner
    C-space and search together would exceed the memory budget
    (:mod:`drake_push.planning.memory`).

    Raises:
        GridTooLargeError: one line naming the level, its size and the limit.
    """
    if not (cell_size > 0 and theta_slices >= 1):
        raise GridTooLargeError(
            f"a planner level needs a positive cell size and slices, got {cell_size!r}, {theta_slices!r}"
        )
    grid = make_grid(scenario.bounds, cell_size, theta_slices, scenario.goal)
    advice = "use a coarser cell size or fewer slices"
    if grid.size > MAX_CELLS:
        raise GridTooLargeError(
            f"the planner's {describe_grid(grid)} over this table has more than the "
            f"{MAX_CELLS:,} cells this planner allows (about 40 bytes a cell); {advice}"
        )
    obstacles = [o.polygon for o in scenario.obstacles]
    # The C-space and the inner one (a proof of no path) live with the search.
    estimate = 2 * cspace_bytes(scenario.part, obstacles, grid.shape) + search_bytes(grid.size)
    check_memory(estimate, f"the planner's {describe_grid(grid)}", advice)
    return grid


@dataclass(frozen=True)
class PlanResult:
    """A planned path, or the reason there is none.

    Attributes:
        feasible: whether a path was found.
        path: (K, 3) configurations ``[x, y, theta]``, start first, goal last;
            theta unwrapped along the path (the last equals the goal's theta
            up to a multiple of 2 pi). Straight lines between them are
            collision-free.
        segments: the straight runs between consecutive path configurations.
        cell_path: (L, 3) centres of the grid cells the search went through.
        cell_size, theta_slices: the grid level that answered.
        rotation_weight: the metric's weight on rotation, m/rad.
        build_cspace_s, search_s: wall time over all levels tried.
        jit_load_s: time spent loading the compiled code before planning
            (once per process; not part of the plan).
        expansions: cells the search closed.
        message: why there is no path, or a summary.
        levels: one record per level tried.
        proven_infeasible: no collision-free path exists at all (not only
            at this resolution), proven on an inner C-space.
        reason: why there is no path: ``"start_blocked"`` or
            ``"goal_blocked"`` (that pose's cell is blocked at this
            resolution and no free cell nearby connects to it),
            ``"unreachable"`` (the search ran out of cells), ``"proven"``;
            empty when feasible.
        start_connected: the start's cell is blocked; the first segment is
            its connection to a free cell (checked by the exact collision
            checker, not the grid; it may start inside an obstacle when the
            start itself penetrates one, see :data:`START_PENETRATION`).
        goal_connected: the goal's cell is blocked; the last segment is the
            connection from a free cell to the exact goal, collision-free by
            the exact checker.
    """

    feasible: bool
    path: np.ndarray
    segments: tuple[Segment, ...]
    cell_path: np.ndarray
    cell_size: float
    theta_slices: int
    rotation_weight: float
    build_cspace_s: float
    search_s: float
    expansions: int
    message: str
    levels: tuple[dict, ...] = field(default=())
    jit_load_s: float = 0.0
    proven_infeasible: bool = False
    reason: str = ""
    start_connected: bool = False
    goal_connected: bool = False

    @property
    def translation(self) -> float:
        d = np.diff(self.path, axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum()) if len(d) else 0.0

    @property
    def rotation(self) -> float:
        d = np.diff(self.path, axis=0)
        return float(np.abs(d[:, 2]).sum()) if len(d) else 0.0

    @property
    def length(self) -> float:
        return self.translation + self.rotation_weight * self.rotation

    def to_dict(self) -> dict:
        return {
            "feasible": self.feasible,
            "proven_infeasible": self.proven_infeasible,
            "reason": self.reason,
            "message": self.message,
            "path": self.path.tolist(),
            "segments": [s.to_dict() for s in self.segments],
            "cell_path": self.cell_path.tolist(),
            "connections": {"start": self.start_connected, "goal": self.goal_connected},
            "length": self.length if self.feasible else None,
            "translation_m": self.translation if self.feasible else None,
            "rotation_rad": self.rotation if self.feasible else None,
            "rotation_weight": self.rotation_weight,
            "grid": {"cell_size": self.cell_size, "theta_slices": self.theta_slices},
            "expansions": self.expansions,
            "timings": {
                "build_cspace_s": self.build_cspace_s,
                "search_s": self.search_s,
                "total_s": self.build_cspace_s + self.search_s,
                "jit_load_s": self.jit_load_s,
            },
            "levels": list(self.levels),
        }


class GridPlanner:
    """One grid level: the C-space and a resumable search from the goal.

    When the goal's cell is blocked, the search starts instead from every
    free cell nearby whose straight segment to the goal is collision-free
    (exact checker), each at an initial distance equal to that segment's
    length. Seeding them all, rather than the nearest one, keeps the
    navigation function exact: every closed cell holds the least, over the
    connecting cells, of grid distance plus connection, so a part arriving
    from any side ends at the connection on that side instead of detouring
    to the one nearest the goal.

    Attributes:
        goal_free: the goal's own cell is free.
        goal_connected: it is not, and the search starts from connecting
            cells (:attr:`goal_sources`) instead.
        goal_sources: flat indices of the cells the search starts from;
            goal_source_costs: their connection lengths (0 for a free goal
            cell).
        pure: the search is continued only in Dijkstra's order (see
            :meth:`make_pure`).
        lock: the :class:`PlannerLock` every method that reads or advances
            the search holds (a copy made by :meth:`avoiding` shares it).

    Args:
        scenario: the task (part, obstacles, bounds, goal).
        cell_size: grid cell edge, m.
        theta_slices: number of slices over the full turn.
        rotation_weight: metric weight on rotation, m/rad (default: the
            scenario's).
        lock: share this lock (default: a new one).
    """

    def __init__(
        self,
        scenario: Scenario,
        cell_size: float,
        theta_slices: int,
        rotation_weight: float | None = None,
        lock: PlannerLock | None = None,
    ):
        self.lock = lock if lock is not None else PlannerLock()
        self.pure = False
        self.scenario = scenario
        self.rotation_weight = (
            scenario.rotation_weight() if rotation_weight is None else float(rotation_weight)
        )
        grid = check_level(scenario, cell_size, theta_slices)
        self.cspace: CSpace = build_cspace(
            scenario.part, [o.polygon for o in scenario.obstacles], scenario.bounds, grid
        )
        self.search_s = 0.0
        self._free = self.cspace.free.reshape(-1)
        self._shape = np.array(grid.shape, dtype=np.int64)
        self._checker = CollisionChecker.from_scenario(scenario)
        self._setup_search()

    def _setup_search(self) -> None:
        """The search from the goal's cell, or from the free cells that
        connect to the goal when its own cell is blocked."""
        scenario, grid = self.scenario, self.cspace.grid
        goal_cell = grid.cell_of(scenario.goal)
        self.goal_free = goal_cell is not None and bool(self.cspace.free[goal_cell])
        self.goal_connected = False
        if self.goal_free:
            self.goal_sources = np.array([grid.flat(goal_cell)], dtype=np.int64)
            self.goal_source_costs = np.zeros(1)
        else:
            flat, centres, lengths = self._nearby_free(scenario.goal)
            usable = _segments_clear(self._checker, scenario.goal, centres, floor=0.0)
            self.goal_sources, self.goal_source_costs = flat[usable], lengths[usable]
            self.goal_connected = bool(len(self.goal_sources))
        self._search = self._new_search()
        # The search's calls before it was made pure (what private_search
        # repeats; None: too many were made to keep).
        self._calls_before_pure: tuple | None = ()
        if self.pure and self._search is not None:
            self._search.calls = None

    def _new_search(self) -> search.GridSearch | None:
        """A fresh search from the goal's cell or its connecting cells
        (``None`` if the goal connects to no free cell)."""
        grid = self.grid
        metric = (grid.shape, grid.cell_size, grid.dtheta, self.rotation_weight)
        if self.goal_free:
            return search.GridSearch(self._free, *metric, int(self.goal_sources[0]))
        if self.goal_connected:
            return search.GridSearch(self._free, *metric, self.goal_sources, self.goal_source_costs)
        return None

    def avoiding(self, cells: Sequence[Sequence[int]]) -> GridPlanner:
        """A copy of this level with ``cells`` (``(i, j, k)``) blocked too,
        except the goal's cell and the cells that connect to it: re-planning
        around a region where a run got stuck. The copy shares the C-space's
        grid and starts its own search."""
        other = copy.copy(self)
        free = self.cspace.free.copy()
        keep = set(int(c) for c in self.goal_sources)
        goal_cell = self.grid.cell_of(self.scenario.goal)
        if goal_cell is not None:
            keep.add(self.grid.flat(goal_cell))
        for cell in cells:
            cell = tuple(int(v) for v in cell)
            inside = all(0 <= v < n for v, n in zip(cell, free.shape))
            if inside and self.grid.flat(cell) not in keep:
                free[cell] = False
        other.cspace = dataclasses.replace(self.cspace, free=free)
        other._free = free.reshape(-1)
        other.search_s = 0.0
        other._setup_search()
        return other

    @property
    def grid(self) -> Grid:
        return self.cspace.grid

    @property
    def expansions(self) -> int:
        return self._search.expansions if self._search else 0

    @property
    def exhausted(self) -> bool:
        """The search has closed every cell that can reach the goal."""
        return self._search is not None and self._search.exhausted

    def prove_no_path(self, pose: Sequence[float]) -> bool:
        """True if no collision-free path from ``pose`` to the goal exists at
        all: the pose's cell is cut off from the goal's even through every
        cell that is not surely blocked (see :func:`build_surely_blocked`)."""
        g = self.grid
        start, goal = g.cell_of(pose), g.cell_of(self.scenario.goal)
        if start is None or goal is None:
            return False
        obstacles = [o.polygon for o in self.scenario.obstacles]
        blocked = build_surely_blocked(self.scenario.part, obstacles, self.scenario.bounds, g)
        maybe_free = np.ascontiguousarray(~blocked).reshape(-1)
        inner = search.GridSearch(
            maybe_free, g.shape, g.cell_size, g.dtheta, self.rotation_weight, g.flat(goal)
        )
        return not inner.reach(g.flat(start))

    def make_pure(self) -> None:
        """From now on the search is continued only in Dijkstra's order from
        the goal (an open list keyed by distance alone), never re-keyed
        towards a query's cell.

        Cells then close in one fixed order whatever is asked, and a closed
        cell's distance and parent never change again; so every answer
        (:meth:`plan_from`, :meth:`distance_to_goal`,
        :meth:`start_connection`) is the one the completed search gives, a
        pure function of the pose, however far the search has gone: a
        query continues it only until the cells it needs are closed, and
        :meth:`advance` (a worker thread) may continue it in between. The
        work done before (the first plan's A* towards the start) is part of
        that fixed order, as it was of :meth:`complete`'s.
        """
        if not self.pure:
            self.pure = True
            if self._search is not None:
                calls = self._search.calls
                self._calls_before_pure = None if calls is None else tuple(calls)
                self._search.calls = None  # pure from here: nothing more to repeat

    def private_search(self, interrupt: np.ndarray | None = None) -> search.GridSearch | None:
        """A search of this level for another thread to continue on its
        own, outside every lock, and hand back with :meth:`adopt`: a new
        search that has repeated this level's calls from before
        :meth:`make_pure` (the first plan's A* towards the start;
        :meth:`GridSearch.repeat <drake_push.planning.search.GridSearch.repeat>`),
        so that, continued in Dijkstra's order, it closes the same cells in
        the same order as this level's own search. It reads nothing a query
        changes, so it needs no lock, and copies nothing (on this machine
        page faults made copying the peg's 5 M-cell search cost 0.1-0.35 s).
        ``None`` without a search, if a flag of ``interrupt`` (an int8
        array) was set before the repeat was over, or if the search made
        more calls before it was pure than it records
        (:data:`~drake_push.planning.search.MAX_CALLS`).

        Raises:
            ValueError: the level is not pure (a search continued in another
                order would not be this level's).
            GridTooLargeError: no memory for a second search.
        """
        if not self.pure:
            raise ValueError("private_search needs a pure level: call make_pure() first")
        if self._calls_before_pure is None:
            return None
        private = self._new_search()
        if private is None:
            return None
        private.calls = None
        return private if private.repeat(self._calls_before_pure, interrupt) else None

    @_locked
    def adopt(self, private: search.GridSearch) -> bool:
        """Takes ``private`` (from :meth:`private_search`, completed) as this
        level's search, unless this level's own is complete already. The
        two agree on every cell this level's had closed (the same order),
        so no answer changes; every later query is a parent walk. True if
        it was taken.

        Raises:
            ValueError: ``private`` is not exhausted (a partial search may
                be behind this level's own).
        """
        if not private.exhausted:
            raise ValueError("adopt takes a completed search (exhausted), not a partial one")
        if self._search is None or self._search.exhausted:
            return False
        self._search = private
        return True

    @_locked
    def complete(self) -> None:
        """Runs the search over every cell that can reach the goal, so that
        every later :meth:`plan_from` is a walk along parent pointers."""
        if self._search is None:
            return
        started = time.perf_counter()
        self._search.complete()
        self.search_s += time.perf_counter() - started

    def advance(self, budget: int, interrupt: np.ndarray | None = None) -> bool:
        """Continues the search by at most ``budget`` expansions in
        Dijkstra's order, ending sooner once a flag of ``interrupt`` (an int8
        array another thread may set) is set: a bounded chunk of
        :meth:`complete`, the same cells in the same order however it is cut
        into chunks. True once it is exhausted (or there is no search). The
        caller holds the lock."""
        if self._search is None:
            return True
        started = time.perf_counter()
        done = self._search.advance(budget, interrupt)
        self.search_s += time.perf_counter() - started
        return done

    @property
    def explored_fraction(self) -> float:
        """Fraction of the free cells whose distance to the goal is known."""
        if self._search is None:
            return 0.0
        return float((self._search.state == search.CLOSED).sum() / max(1, self._free.sum()))

    @_locked
    def distance_to_goal(self, pose: Sequence[float]) -> float:
        """Grid distance from the pose's cell to the goal; for a pose in a
        blocked cell (a part in contact), its connection's length plus the
        connecting cell's distance (see :meth:`start_connection`). Inf if
        there is no path."""
        if self._search is None:
            return np.inf
        cell = self.grid.cell_of(pose)
        if cell is not None and self.cspace.free[cell]:
            target = self.grid.flat(cell)
            return float(self._search.distance[target]) if self._reach(target) else np.inf
        connection = self.start_connection(pose)
        return connection[1] if connection is not None else np.inf

    def _reach(self, target: int) -> bool:
        """Closes the free cell ``target`` (flat index) in the search; False
        when it cannot reach the goal."""
        if not self._search.closed(target):
            started = time.perf_counter()
            self._search.reach(target, toward=-1 if self.pure else None)
            self.search_s += time.perf_counter() - started
        return self._search.closed(target)

    def _nearby_free(self, pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The free cells near ``pose`` (see :func:`_nearby_cells`): flat
        indices, centres (theta unwrapped to the pose's) and metric
        distances to the pose, ordered by distance, then index."""
        _, flat, centres, lengths = _nearby_cells(self.grid, pose, self.rotation_weight)
        free = self._free[flat]
        return flat[free], centres[free], lengths[free]

    @_locked
    def start_connection(self, pose: Sequence[float]) -> tuple[int, float, np.ndarray] | None:
        """How a pose whose cell is blocked joins the navigation function.

        Among the free cells near the pose that reach the goal and whose
        straight segment from the pose is acceptable (collision-free by the
        exact checker when the pose is; when the pose penetrates by at most
        :data:`START_PENETRATION`, never deeper than the pose), the one least
        in connection length plus its distance to the goal; ties go to the
        lower cell index. Candidates are tried in order of a lower bound on
        that sum (the sum itself for cells already closed), and the search
        is resumed only for those that could still win; the result is the
        same minimum whatever the search had explored, so once the search is
        complete, the answer is a pure function of the pose.

        Returns:
            (flat index of the cell, connection length + its distance, the
            cell's centre with theta unwrapped to the pose's), or None.
        """
        if self._search is None:
            return None
        pose = np.asarray(pose, dtype=np.float64)
        flat, centres, lengths = self._nearby_free(pose)
        if not len(flat):
            return None
        floor = _connection_floor(self._checker, pose, START_PENETRATION)
        if floor is None:
            return None
        # Each candidate's sum where its distance is known (closed cells),
        # else a lower bound on it: the metric distance from its centre to
        # the goal (grid paths are never shorter, connections included).
        bound = lengths + _metric(centres, self.scenario.goal, self.rotation_weight)
        closed = self._search.state[flat] == search.CLOSED
        bound[closed] = lengths[closed] + self._search.distance[flat[closed]]
        order = np.lexsort((flat, bound))
        if self._search.exhausted:
            # Complete: a cell not closed cannot reach the goal at all, so
            # its segment need not be checked (a pocket of free cells cut
            # off from the goal: checking them all cost a pose that falls
            # to a finer level a millisecond).
            order = order[closed[order]]
        usable = np.zeros(len(flat), dtype=np.bool_)
        checked = 0  # candidates (in that order) whose segment has been checked
        batch_size = CONNECT_BATCH
        best = None
        for rank, m in enumerate(order):
            if best is not None and bound[m] > best[1] + 1e-12:
                break  # no later candidate can beat the best one
            if rank >= checked:  # a few at a time: most queries need only the first
                batch = order[checked : checked + batch_size]
                usable[batch] = _segments_clear(self._checker, pose, centres[batch], floor)
                checked += len(batch)
                batch_size *= 2
            if not usable[m] or not self._reach(int(flat[m])):
                continue
            total = float(lengths[m] + self._search.distance[flat[m]])
            if best is None or (total, flat[m]) < (best[1], best[0]):
                best = (int(flat[m]), total, centres[m])
        return best

    @_locked
    def plan_from(self, pose: Sequence[float]) -> PlanResult:
        """The path from ``pose`` to the goal on this grid.

        The first call explores from the goal until the pose's cell is
        reached; later calls reuse that work (a parent walk when the cell is
        already explored). The timings and ``expansions`` of the result say
        what this call cost, not part of the answer.
        """
        pose = np.asarray(pose, dtype=np.float64)
        g = self.grid
        search_before = self.search_s
        cell = g.cell_of(pose)
        if self._search is None:
            return self._none(
                "the goal's cell is blocked at this resolution and no free cell nearby "
                "connects to the goal",
                search_before,
                "goal_blocked",
            )
        start_connected = cell is None or not self.cspace.free[cell]
        if start_connected:
            connection = self.start_connection(pose)
            if connection is None:
                return self._none(
                    "the start's cell is blocked at this resolution and no free cell nearby "
                    "that reaches the goal connects to it",
                    search_before,
                    "start_blocked",
                )
            target = connection[0]
        else:
            target = g.flat(cell)
            if not self._reach(target):
                return self._none(
                    "no collision-free path at this resolution: the search from the goal "
                    f"exhausted its {self.expansions} reachable cells",
                    search_before,
                )
        started = time.perf_counter()
        cells = self._search.path(target)
        count = len(cells)
        ny, nk = g.shape[1], g.shape[2]
        i, j, k = cells // (ny * nk), (cells // nk) % ny, cells % nk
        centres = np.stack(
            [g.x0 + i * g.cell_size, g.y0 + j * g.cell_size, g.theta0 + k * g.dtheta], 1
        )
        # Unwrap theta along the path, starting from the pose's own angle.
        dk = np.diff(k)
        dk = (dk + nk // 2) % nk - nk // 2 if nk > 2 else dk
        theta = np.empty(count + 1)
        theta[0] = pose[2]
        theta[1] = pose[2] + wrap_angle(centres[0, 2] - pose[2])
        theta[2:] = theta[1] + np.cumsum(dk) * g.dtheta
        points = np.concatenate([pose[None, :2], centres[:, :2]])
        points = np.column_stack([points, theta])
        if start_connected:
            # The grid knows nothing of the connection: shorten from its cell.
            path = np.concatenate([pose[None], self._shorten(points[1:])])
        else:
            path = self._shorten(points)
        if len(path) > 1 and _close(path[0], path[1]):
            path = path[1:]
        if self.goal_connected:
            goal = self.scenario.goal
            # The goal's own angle, on the turn nearest the path's (exact, so
            # that the plan ends where asked, not a rounding error away).
            turn = 2 * np.pi * np.round((path[-1, 2] - goal[2]) / (2 * np.pi))
            end = np.array([goal[0], goal[1], goal[2] + turn])
            path = np.concatenate([path, end[None]])
        self.search_s += time.perf_counter() - started
        connected = [
            name
            for name, flag in (("start", start_connected), ("goal", self.goal_connected))
            if flag
        ]
        rows = [tuple(row) for row in path.tolist()]
        segments = tuple(Segment(a, b) for a, b in zip(rows[:-1], rows[1:]))
        return PlanResult(
            feasible=True,
            path=path,
            segments=segments,
            cell_path=np.column_stack([centres[:, :2], theta[1:]]),
            cell_size=g.cell_size,
            theta_slices=g.shape[2],
            rotation_weight=self.rotation_weight,
            build_cspace_s=self.cspace.build_time_s,
            search_s=self.search_s - search_before,
            expansions=self.expansions,
            message=f"path of {len(segments)} segment{'s' if len(segments) != 1 else ''} on a {g.cell_size * 1000:g} mm / "
            f"{g.shape[2]}-slice grid"
            + (f" ({' and '.join(connected)} connected to a free cell)" if connected else ""),
            start_connected=start_connected,
            goal_connected=self.goal_connected,
        )

    def _shorten(self, points: np.ndarray, passes: int = 4) -> np.ndarray:
        """String pulling, repeated on the path resampled at about a cell's
        spacing, so that shortcuts may start and end part-way along a run
        (a staircase of corners gets cut, not only skipped). Each pass keeps
        a subset of points of a path whose straight runs are proven free, so
        the result is free and never longer than the cell path."""
        g = self.grid
        args = (self._free, self._shape, g.x0, g.y0, g.theta0, g.cell_size, g.dtheta)
        keep = np.zeros(len(points), dtype=np.bool_)
        search.shortcut(*args, points, keep)
        path = points[keep]
        length = _metric_length(path, self.rotation_weight)
        for _ in range(passes):
            d = np.diff(path, axis=0)
            pieces = np.maximum(
                1,
                np.ceil(
                    np.maximum(np.hypot(d[:, 0], d[:, 1]) / g.cell_size, np.abs(d[:, 2]) / g.dtheta)
                ),
            ).astype(int)
            # Run m's samples path[m] + (step / pieces[m]) d[m], step = 0 ..
            # pieces[m] - 1, all runs at once (the same values, one by one).
            run = np.repeat(np.arange(len(d)), pieces)
            step = np.arange(len(run)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
            dense = np.concatenate([path[run] + (step / pieces[run])[:, None] * d[run], path[-1:]])
            keep = np.zeros(len(dense), dtype=np.bool_)
            search.shortcut(*args, dense, keep)
            shorter = dense[keep]
            new_length = _metric_length(shorter, self.rotation_weight)
            if new_length >= length - 1e-9:
                if len(shorter) < len(path) and new_length <= length + 1e-12:
                    path = shorter
                break
            path, length = shorter, new_length
        return path

    def _none(self, message: str, search_before: float, reason: str = "unreachable") -> PlanResult:
        g = self.grid
        return PlanResult(
            reason=reason,
            feasible=False,
            path=np.zeros((0, 3)),
            segments=(),
            cell_path=np.zeros((0, 3)),
            cell_size=g.cell_size,
            theta_slices=g.shape[2],
            rotation_weight=self.rotation_weight,
            build_cspace_s=self.cspace.build_time_s,
            search_s=self.search_s - search_before,
            expansions=self.expansions,
            message=message,
        )


_WARM = False


def warm_up() -> float:
    """Loads the compiled search and raster code (the first time on a
    machine, compiles it), so that the timings of a real plan measure the
    plan. The extension compiled ahead of time is ready once imported; the
    numba JIT fallback is loaded by planning a tiny task. Returns the
    seconds it took; 0 after the first call in a process."""
    global _WARM
    if _WARM:
        return 0.0
    started = time.perf_counter()
    if compiled.backend().module is not None:
        _WARM = True
        return time.perf_counter() - started
    from drake_push.scenario import scenario_from_dict

    tiny = scenario_from_dict(
        {
            "name": "warm_up",
            "bounds": [0.0, 0.0, 0.4, 0.3],
            "object": {"shape": "square"},
            "obstacles": [{"polygon": [[0.14, 0.0], [0.16, 0.0], [0.16, 0.15], [0.14, 0.15]]}],
            "start": [0.06, 0.06, 0.0],
            "goal": [0.30, 0.08, 0.5],
        },
        source="<warm-up>",
    )
    planner = GridPlanner(tiny, 0.02, 8)
    planner.plan_from(tiny.start)
    planner.complete()
    # A goal in a blocked cell seeds the search from several cells.
    sources = np.flatnonzero(planner._free)[:2]
    g = planner.grid
    search.GridSearch(
        planner._free, g.shape, g.cell_size, g.dtheta, 0.1, sources, np.zeros(2)
    ).complete()
    _WARM = True
    return time.perf_counter() - started


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    """``np.allclose(a, b)`` for finite vectors (its tolerances, without
    its generality's cost: a re-plan asks once)."""
    return bool((np.abs(a - b) <= 1e-8 + 1e-5 * np.abs(b)).all())


def _metric_length(path: np.ndarray, rotation_weight: float) -> float:
    d = np.diff(path, axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum() + rotation_weight * np.abs(d[:, 2]).sum())


def _metric(poses: np.ndarray, pose: Sequence[float], rotation_weight: float) -> np.ndarray:
    """(M,) the planner's metric from each of ``poses`` (M, 3) to ``pose``."""
    d = np.asarray(poses, dtype=np.float64) - np.asarray(pose, dtype=np.float64)
    return np.hypot(d[:, 0], d[:, 1]) + rotation_weight * np.abs(wrap_angle(d[:, 2]))


@functools.cache
def _window(r: int, q: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Offsets ``(di, dj, dk)`` of the cells within ``r`` cells and ``q``
    slices, in ``meshgrid``'s ``ij`` order (read-only: they are shared)."""
    offsets = np.meshgrid(
        np.arange(-r, r + 1), np.arange(-r, r + 1), np.arange(-q, q + 1), indexing="ij"
    )
    out = tuple(a.ravel() for a in offsets)
    for a in out:
        a.flags.writeable = False
    return out


def _nearby_cells(
    grid: Grid, pose: Sequence[float], rotation_weight: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cells a pose may connect to: within :data:`CONNECT_CELLS` cells in
    x and y and :data:`CONNECT_SLICES` slices (fewer on a grid too coarse
    to hold that many distinct ones) of the pose's cell, on the grid.

    Returns:
        (M, 3) cell indices, (M,) flat indices, (M, 3) centres with theta
        unwrapped to the nearest turn of the pose's, and (M,) metric
        distances from the pose; ordered by distance, then flat index.
    """
    s, (nx, ny, nk) = grid.cell_size, grid.shape
    i = int(np.floor((pose[0] - grid.x0) / s + 0.5))
    j = int(np.floor((pose[1] - grid.y0) / s + 0.5))
    k = int(np.floor((pose[2] - grid.theta0) / grid.dtheta + 0.5))
    di, dj, dk = _window(CONNECT_CELLS, min(CONNECT_SLICES, (nk - 1) // 2))
    ci, cj, ck = i + di, j + dj, (k + dk) % nk
    inside = (ci >= 0) & (ci < nx) & (cj >= 0) & (cj < ny)
    ci, cj, ck = ci[inside], cj[inside], ck[inside]
    theta = grid.theta0 + ck * grid.dtheta
    centres = np.column_stack(
        [grid.x0 + ci * s, grid.y0 + cj * s, pose[2] + wrap_angle(theta - pose[2])]
    )
    flat = (ci * ny + cj) * nk + ck
    lengths = _metric(centres, pose, rotation_weight)
    order = np.lexsort((flat, lengths))
    return (
        np.column_stack([ci, cj, ck])[order],
        flat[order],
        centres[order],
        lengths[order],
    )


def _connection_floor(
    checker: CollisionChecker, pose: Sequence[float], penetration: float
) -> float | None:
    """The least clearance a connection from ``pose`` may pass through.

    A collision-free pose needs a collision-free segment (floor 0). A pose
    that penetrates by at most ``penetration`` (a noisy estimate of a part
    in contact) needs a segment that never goes deeper than the pose itself
    (floor: its own clearance), so that a connection backs out of contact
    and never crosses an obstacle. A deeper pose connects nowhere (None).
    """
    own = float(checker.compiled_clearance(pose)[0])
    if own < -penetration:
        return None
    return min(own, 0.0)


def _segments_clear(
    checker: CollisionChecker, pose: Sequence[float], centres: np.ndarray, floor: float
) -> np.ndarray:
    """(M,) whether the straight segment from ``pose`` to each of ``centres``
    keeps a clearance of at least ``floor``, sampled as
    :meth:`CollisionChecker.path_in_collision` samples it (no point of the
    part moves more than 1 mm between samples; see :func:`densify`)."""
    if not len(centres):
        return np.zeros(0, dtype=np.bool_)
    pose = np.asarray(pose, dtype=np.float64)
    d = np.asarray(centres, dtype=np.float64) - pose
    travel = np.hypot(d[:, 0], d[:, 1]) + checker.part.bounding_radius * np.abs(d[:, 2])
    pieces = np.maximum(1, np.ceil(travel / 1e-3)).astype(np.int64)
    # The samples densify(np.stack([pose, centre]), radius, 1e-3) takes (the
    # pose, then pieces[m] equal steps), checked in one compiled loop.
    return checker.segments_clear(pose, d, pieces, floor)


def _cell_free_or_connected(
    scenario: Scenario,
    grid: Grid,
    pose: Sequence[float],
    rotation_weight: float,
    penetration: float,
) -> bool:
    """Whether a plan on ``grid`` may start or end at ``pose`` (its cell is
    free, or a free cell nearby connects to it; reaching the goal is not
    checked), without building the whole C-space: the same tests on a grid
    of just those cells."""
    obstacles = [o.polygon for o in scenario.obstacles]
    s, nk = grid.cell_size, grid.shape[2]
    cell = grid.cell_of(pose)
    if cell is not None:
        centre = grid.centre(cell)
        column = Grid(centre[0], centre[1], grid.theta0, s, (1, 1, nk))
        if build_cspace(scenario.part, obstacles, scenario.bounds, column).free[0, 0, cell[2]]:
            return True
    cells, _, centres, _ = _nearby_cells(grid, pose, rotation_weight)
    if not len(cells):
        return False
    lo, hi = cells[:, :2].min(0), cells[:, :2].max(0)
    window = Grid(grid.x0 + lo[0] * s, grid.y0 + lo[1] * s, grid.theta0, s, (*(hi - lo + 1), nk))
    free = build_cspace(scenario.part, obstacles, scenario.bounds, window).free
    centres = centres[free[cells[:, 0] - lo[0], cells[:, 1] - lo[1], cells[:, 2]]]
    checker = CollisionChecker.from_scenario(scenario)
    floor = _connection_floor(checker, pose, penetration)
    if floor is None:
        return False
    return any(
        _segments_clear(checker, pose, centres[m : m + CONNECT_BATCH], floor).any()
        for m in range(0, len(centres), CONNECT_BATCH)
    )


class Planner:
    """Coarse-to-fine planning, kept alive for re-planning.

    Levels are built lazily, coarse first. :meth:`first_plan` stops at the
    first level that finds a path (or proves there is none); that level is
    the *active* one, and :meth:`plan_from` re-plans on it, falling back to
    finer levels for a pose whose cell is blocked at the active resolution.
    Other attributes (``cspace``, ``grid``, ``expansions``, ``complete``,
    ...) are the active level's :class:`GridPlanner`'s. Its :attr:`lock`
    guards the levels built and the choice among them; each level has its
    own (taken after the planner's, never before); with :meth:`make_pure`,
    every answer is a pure function of the pose (see the module's
    docstring).

    Args:
        scenario: the task.
        levels: (cell size, theta slices) per level, coarse first; default
            the scenario's ``planner.levels``.
        rotation_weight: m/rad; default the scenario's.
    """

    def __init__(
        self,
        scenario: Scenario,
        levels: Sequence[tuple[float, int]] | None = None,
        rotation_weight: float | None = None,
    ):
        self.lock = PlannerLock()
        self.pure = False
        self.scenario = scenario
        self.levels = tuple(levels or scenario.planner.levels)
        self.rotation_weight = (
            scenario.rotation_weight() if rotation_weight is None else float(rotation_weight)
        )
        # Every level is checked now, before any is built: a re-plan may need
        # a finer level in the middle of a run, and must not fail there.
        for cell_size, slices in self.levels:
            check_level(scenario, cell_size, slices)
        self._built: dict[int, GridPlanner] = {}
        self.active_index = len(self.levels) - 1

    def level(self, index: int) -> GridPlanner:
        """The planner of level ``index``, built on first use."""
        with self.lock:
            if index not in self._built:
                self._built[index] = self._new_level(index)
            return self._built[index]

    def _new_level(self, index: int) -> GridPlanner:
        cell_size, slices = self.levels[index]
        level = GridPlanner(self.scenario, cell_size, slices, self.rotation_weight)
        if self.pure:
            level.make_pure()
        return level

    def built(self, index: int) -> bool:
        """Whether level ``index`` has been built."""
        return index in self._built

    def prebuild(self, index: int) -> GridPlanner:
        """Level ``index``, built *without* holding the lock (a worker
        thread's way: queries go on meanwhile) and then kept, unless a query
        built it first. A level built here is the one :meth:`level` would
        build: both are fresh, and (pure) searched in one order."""
        if index in self._built:
            return self._built[index]
        level = self._new_level(index)
        with self.lock:
            return self._built.setdefault(index, level)

    def make_pure(self) -> None:
        """Makes every answer a pure function of the pose, whatever has been
        searched so far (:meth:`GridPlanner.make_pure`), for the levels built
        and those built later. Call it after :meth:`first_plan`: that plan's
        A* towards the start stays part of the active level's search."""
        with self.lock:
            self.pure = True
            for level in self._built.values():
                level.make_pure()

    @property
    def active(self) -> GridPlanner:
        return self.level(self.active_index)

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.active, name)

    def first_plan(
        self, start: Sequence[float] | None = None, progress: Callable[[str], None] | None = None
    ) -> PlanResult:
        """Plans from ``start`` (default: the scenario's) to the goal.

        A large level whose start or goal cell is blocked is skipped before
        its C-space is built. When a level's search exhausts the cells that
        reach the goal, an inner C-space (cells where every pose collides)
        is checked at the same level: if the start is cut off from the goal
        even there, no collision-free path exists at all, and planning stops
        with that proof. Timings are summed over the levels tried.
        """
        scenario = self.scenario
        start = scenario.start if start is None else np.asarray(start, dtype=np.float64)
        jit_load_s = warm_up()
        records = []
        build_total = search_total = 0.0
        result = None
        proven = False
        for index, (cell_size, slices) in enumerate(self.levels):
            record = {"cell_size": cell_size, "theta_slices": slices}
            started = time.perf_counter()
            grid = make_grid(scenario.bounds, cell_size, slices, scenario.goal)
            # Checking the two cells first costs about a millisecond: worth it
            # only where building the level would cost more.
            blocked = [
                name
                for name, pose, penetration in (
                    ("start", start, START_PENETRATION),
                    ("goal", scenario.goal, 0.0),
                )
                if grid.size > PRECHECK_CELLS
                and not _cell_free_or_connected(
                    scenario, grid, pose, self.rotation_weight, penetration
                )
            ]
            if blocked and index < len(self.levels) - 1:
                elapsed = time.perf_counter() - started
                build_total += elapsed
                record.update(
                    cells=grid.size, build_cspace_s=elapsed, search_s=0.0, expansions=0, feasible=False,
                    message=f"skipped: the {' and '.join(blocked)} cell is blocked at this resolution "
                    "and no free cell nearby connects to it",
                )  # fmt: skip
            else:
                planner = self.level(index)
                self.active_index = index
                result = planner.plan_from(start)
                build_total += result.build_cspace_s
                search_total += result.search_s
                record.update(
                    cells=planner.grid.size, free_fraction=float(planner.cspace.free.mean()),
                    build_cspace_s=result.build_cspace_s, search_s=result.search_s,
                    expansions=result.expansions, feasible=result.feasible, message=result.message,
                )  # fmt: skip
                if not result.feasible and planner.exhausted:
                    proof_started = time.perf_counter()
                    proven = planner.prove_no_path(start)
                    record["proof_s"] = time.perf_counter() - proof_started
                    record["proven_infeasible"] = proven
                    search_total += record["proof_s"]
            records.append(record)
            if progress is not None:
                progress(
                    f"level {cell_size * 1000:g} mm / {slices} slices: {record['message']} "
                    f"(C-space {record['build_cspace_s'] * 1000:.1f} ms, search {record['search_s'] * 1000:.1f} ms"
                    + (f", proof {record['proof_s'] * 1000:.1f} ms" if "proof_s" in record else "")
                    + ")"
                )
            if (result is not None and result.feasible) or proven:
                break
        assert result is not None
        message, reason = result.message, result.reason
        if proven:
            grid = self.active.grid
            message = (
                "no collision-free path exists: even counting as blocked only the cells where every "
                f"pose collides, the start is cut off from the goal (proven on the {grid.cell_size * 1000:g} mm / "
                f"{grid.shape[2]}-slice grid)"
            )
            reason = "proven"
        elif not result.feasible:
            finest = self.levels[-1]
            message = f"no path found at the finest resolution tried ({finest[0] * 1000:g} mm, {finest[1]} slices): {result.message}"
        return PlanResult(
            **{
                **result.__dict__,
                "build_cspace_s": build_total,
                "search_s": search_total,
                "message": message,
                "reason": reason,
                "levels": tuple(records),
                "jit_load_s": jit_load_s,
                "proven_infeasible": proven,
            }
        )

    @_locked
    def plan_from(self, pose: Sequence[float]) -> PlanResult:
        """Re-plans from ``pose`` on the active level; if the pose's cell is
        blocked there (the pose is closer to an obstacle than that grid can
        represent) and no nearby free cell connects to it, on the first finer
        level where one of them does. A connection on the active level is
        preferred to a finer level: it costs no new level, and keeps the
        active level's navigation function.

        An unbuilt finer level is first checked cheaply on the pose's cells
        alone and skipped unbuilt if it cannot answer. A pure planner
        (:meth:`make_pure`) skips that check, whose window of cells may
        round differently from the whole level's at a cell on an obstacle's
        boundary: it asks every finer level, built or not, so that the answer
        does not depend on which levels a worker has built; only a pose too
        deep in an obstacle to connect anywhere is refused at once.
        """
        result = self.active.plan_from(pose)
        if result.feasible or result.reason != "start_blocked":
            return result
        if self.pure and (_connection_floor(self.active._checker, pose, START_PENETRATION) is None):
            return result  # in collision everywhere: blocked at every level
        for index in range(self.active_index + 1, len(self.levels)):
            cell_size, slices = self.levels[index]
            if (
                not self.pure
                and index not in self._built
                and not _cell_free_or_connected(
                    self.scenario,
                    make_grid(self.scenario.bounds, cell_size, slices, self.scenario.goal),
                    pose,
                    self.rotation_weight,
                    START_PENETRATION,
                )
            ):
                continue
            finer = self.level(index).plan_from(pose)
            if finer.feasible or finer.reason != "start_blocked":
                return finer
        return result


def plan(
    scenario: Scenario,
    levels: Sequence[tuple[float, int]] | None = None,
    rotation_weight: float | None = None,
    start: Sequence[float] | None = None,
    progress: Callable[[str], None] | None = None,
) -> tuple[PlanResult, Planner]:
    """Plans from ``start`` (default: the scenario's) to the goal, coarse to
    fine; see :meth:`Planner.first_plan`.

    Args:
        scenario: the task.
        levels: (cell size, theta slices) per level, coarse first; default
            the scenario's ``planner.levels``.
        rotation_weight: m/rad; default the scenario's.
        start: plan from here instead of the scenario's start.
        progress: called with a line of text per level tried.

    Returns:
        The result, and the :class:`Planner` to re-plan with (its active
        level is the one that answered).
    """
    planner = Planner(scenario, levels, rotation_weight)
    return planner.first_plan(start, progress), planner
