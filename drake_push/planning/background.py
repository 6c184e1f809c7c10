"""The any-time planner in continuous operation: a :class:`Planner`'s
remaining work done in a worker thread while the part moves.

The paper's planner "can be viewed to be continually in operation"; here it
is. After the first plan, a :class:`BackgroundPlanner` makes the planner pure
(:meth:`Planner.make_pure`) and, on a daemon thread, in this order:

1. completes the active level's navigation function (every re-plan from a
   free cell is then a parent walk);
2. builds the finer levels that re-plans fall back to (from a pose too close
   to an obstacle for the active grid), coarse first, and completes each in
   turn. Dijkstra's order from the goal closes the cells about the goal
   first, where a part in contact needs the finer grid most. Levels over
   :data:`MAX_CELLS` cells are left to the foreground, which builds them on
   first use as before.

The worker never searches the planner's own search. It continues a
private one (:meth:`GridPlanner.private_search
<drake_push.planning.planner.GridPlanner.private_search>`: a new search of
the level that repeats the level's calls from before it was made pure, the
first plan's A*), outside every lock, and hands it over complete
(:meth:`GridPlanner.adopt <drake_push.planning.planner.GridPlanner.adopt>`,
a swap under the level's lock). A query therefore never waits for the
worker's search: meanwhile it continues the level's own search as far as
it needs, as without a worker. (The first version searched the level's own
search in chunks under its lock, stopped by a query's flag; on a machine
with no spare core the worker, at the lowest priority, could be
descheduled holding the lock, and a query waited up to 134 ms for it.) The
price: a second search of the level in memory while the worker runs (29
bytes a cell), and the worker repeating the first plan's expansions.

The search kernels are compiled ``nogil=True``
(:mod:`drake_push.planning.kernels`), so the worker really runs on the
spare core, at the lowest priority (:data:`NICENESS`): on a machine with no
spare core it yields to everything else and only finishes later. It
searches in chunks of :data:`CHUNK_EXPANSIONS` cells, between which it
looks at its stop flag (and the kernel looks at it every 256 cells). A
level is built outside every lock.

Nothing the worker does changes an answer: a pure planner's answers are
those of its completed searches whatever has been explored, a query
continues the search itself, in the same order, as far as it needs, and
the search handed over is that same search completed. The worker only
makes queries faster (once it has handed a level over, every query on it
is a parent walk). So an episode is the same with the worker
on or off, and whatever the worker had reached when a query came.

Shutdown: the worker ends when its work is done (bounded: a few searches
to completion and a few levels built), at :meth:`BackgroundPlanner.close`
(or leaving a ``with`` block; its search stops within 256 cells, its
private search is dropped), and
before the interpreter exits (an ``atexit`` hook stops and joins every
worker still running, so none is left inside a compiled call). An
exception in the worker ends it and is kept in
:attr:`BackgroundPlanner.error`; the foreground does the work itself as it
would have without a worker.
"""

from __future__ import annotations

import atexit
import os
import threading
import time
import weakref

import numpy as np

from drake_push.planning.cspace import make_grid
from drake_push.planning.memory import GridTooLargeError
from drake_push.planning.planner import Planner

#: Cells expanded per chunk of background search, at most: about 10 ms
#: (0.5-0.7 us a cell). Queries never wait for a chunk (it runs on a
#: private search, holding no lock). Between chunks the worker takes the
#: GIL back, and on a busy machine each hand-over may cost the simulation's
#: thread a scheduler tick, so chunks are long (512-cell chunks put 5 ms on
#: a tenth of gap_rotation's in-episode re-plans).
CHUNK_EXPANSIONS = 16384
#: Finer levels with more cells than this are not built in the background
#: (the peg's 2.5 mm / 128-slice level has 5.2 M): they cost the memory and
#: the core of a level that may never be used.
MAX_CELLS = 8_000_000
#: The worker thread's nice value (Linux; 19 is the lowest priority): it
#: takes only the CPU nobody else wants. At the default priority, with a
#: sweep on both cores, its core-bound search made the simulation's thread
#: wait for a time slice in a tenth of gap_rotation's re-plans (4.5 ms p90
#: instead of 0.75 ms); at 19, none.
NICENESS = 19
#: How long :meth:`BackgroundPlanner.close` waits for the worker (s): one
#: chunk, or one level's C-space being built, takes far less.
JOIN_TIMEOUT = 30.0

_running: weakref.WeakSet[BackgroundPlanner] = weakref.WeakSet()
# By the planner's id, holding the workers weakly: a worker holds its
# planner, so while an entry lives its id cannot be reused. (Keyed weakly
# by the planner instead, the entry could never go: its value holds its key.)
_by_planner: weakref.WeakValueDictionary[int, BackgroundPlanner] = weakref.WeakValueDictionary()


@atexit.register
def _stop_all() -> None:
    """Stops every worker still running, so that the interpreter never exits
    with one inside a compiled call."""
    for worker in list(_running):
        worker.close()


def background_for(planner: Planner, **settings) -> BackgroundPlanner:
    """The worker running on ``planner``, or a new one started with
    ``settings`` (:class:`BackgroundPlanner`'s): one worker per planner,
    however many systems share it (two would only search the same cells in
    turn)."""
    worker = _by_planner.get(id(planner))
    if worker is None or worker.planner is not planner or not worker.running:
        worker = BackgroundPlanner(planner, **settings)
        _by_planner[id(planner)] = worker
    return worker


class BackgroundPlanner:
    """Runs a :class:`Planner`'s any-time work on a daemon thread.

    Use it as a context manager, or call :meth:`close` when done::

        result, planner = plan(scenario)
        with BackgroundPlanner(planner) as worker:
            ...  # planner.plan_from(pose) answers as without the worker
            worker.wait()  # block until the work is done (optional)

    Args:
        planner: the planner; made pure here (call after its first plan).
        chunk: cells searched per chunk, between which the worker looks at
            its stop flag and gives the GIL back.
        max_cells: the largest finer level built in the background.
        finer_levels: build and complete the finer levels too (else only the
            active level's navigation function is completed).
        start: start the thread now (else call :meth:`start`).
        niceness: the thread's nice value (default :data:`NICENESS`, the
            lowest priority; 0 for one that must finish on a busy machine,
            as the tests that wait for it do).

    Attributes:
        error: the exception that ended the worker, or ``None``.
        busy_s: wall seconds the worker spent working (building, searching).
        chunks: chunks of search it ran.
        levels_completed: indices of the levels whose search it finished
            (and handed over, unless a query had completed it first).
    """

    def __init__(
        self,
        planner: Planner,
        chunk: int = CHUNK_EXPANSIONS,
        max_cells: int = MAX_CELLS,
        finer_levels: bool = True,
        start: bool = True,
        niceness: int = NICENESS,
    ):
        if chunk < 1:
            raise ValueError(f"chunk must be at least 1 cell, got {chunk!r}")
        planner.make_pure()
        self.planner = planner
        self.chunk = int(chunk)
        self.max_cells = int(max_cells)
        self.finer_levels = bool(finer_levels)
        self.niceness = int(niceness)
        self.error: BaseException | None = None
        self.busy_s = 0.0
        self.chunks = 0
        self.levels_completed: list[int] = []
        self._stop = threading.Event()
        self._interrupt = np.zeros(1, dtype=np.int8)  # the kernel's copy of the stop flag
        self._done = threading.Event()
        self._stopped_early = False
        self._thread: threading.Thread | None = None
        if start:
            self.start()

    def start(self) -> BackgroundPlanner:
        """Starts the worker (once)."""
        if self._thread is None:
            self._thread = threading.Thread(
                target=self._run, name="drake_push-background-planner", daemon=True
            )
            _running.add(self)
            self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def done(self) -> bool:
        """The worker has finished all its work (not stopped early, no error)."""
        return self._done.is_set() and self.error is None and not self._stopped_early

    def wait(self, timeout: float | None = None) -> bool:
        """Blocks until the worker ends (done, stopped or failed); True if it did."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def close(self, timeout: float = JOIN_TIMEOUT) -> None:
        """Stops the worker (its search within 256 cells, a level being built
        once built) and joins it."""
        self._stop.set()
        self._interrupt[0] = 1
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        _running.discard(self)

    stop = close

    def __enter__(self) -> BackgroundPlanner:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "running" if self.running else ("done" if self.done else "stopped")
        return (
            f"<BackgroundPlanner {state}: {self.chunks} chunks, {self.busy_s:.3f} s, "
            f"levels completed {self.levels_completed}>"
        )

    def _run(self) -> None:
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self.niceness)
        except (AttributeError, OSError):  # not Linux: the thread keeps the process's
            pass
        try:
            first = self.planner.active_index
            last = len(self.planner.levels) if self.finer_levels else first + 1
            for index in range(first, last):
                if self._stop.is_set():
                    break
                if self._build(index):
                    private = self._private(index)
                    if private is not None:
                        self._complete(index, private)
        except BaseException as error:  # kept for the owner; the foreground is unaffected
            self.error = error
        finally:
            self._stopped_early = self._stop.is_set()
            self._done.set()
            _running.discard(self)

    def _build(self, index: int) -> bool:
        """Builds level ``index`` (outside the lock) unless it is too large;
        whether it is there to complete."""
        planner = self.planner
        if not planner.built(index):
            cell_size, slices = planner.levels[index]
            scenario = planner.scenario
            if make_grid(scenario.bounds, cell_size, slices, scenario.goal).size > self.max_cells:
                return False
            started = time.perf_counter()
            try:
                planner.prebuild(index)
            except GridTooLargeError:
                return False  # not enough memory now; the foreground decides if it needs it
            finally:
                self.busy_s += time.perf_counter() - started
        return True

    def _private(self, index: int):
        """A private search of built level ``index``
        (:meth:`GridPlanner.private_search`), or ``None`` if the level is
        complete already or there is no memory for a second search."""
        level = self.planner.level(index)
        if level.exhausted:
            return None
        started = time.perf_counter()
        try:
            return level.private_search(self._interrupt)  # None if closed meanwhile
        except GridTooLargeError:
            return None
        finally:
            self.busy_s += time.perf_counter() - started

    def _complete(self, index: int, private) -> None:
        """Completes ``private``, level ``index``'s private search, chunk by
        chunk outside every lock, and hands it over to the level."""
        while not self._stop.is_set():
            started = time.perf_counter()
            try:
                finished = private.advance(self.chunk, self._interrupt)
            finally:
                self.busy_s += time.perf_counter() - started
            self.chunks += 1
            if finished:
                self.planner.level(index).adopt(private)
                self.levels_completed.append(index)
                return
