"""The background planner (issue 14, part 3): a worker thread that completes
the navigation functions and builds finer levels changes no answer of
``plan_from``, whatever it has done so far; its search is the complete
search cut into chunks; its kernels release the GIL; it shuts down cleanly
(close, ``with``, an error, interpreter exit)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from drake_push.planning import search
from drake_push.planning.background import BackgroundPlanner
from drake_push.planning.collision import CollisionChecker
from drake_push.planning.planner import GridPlanner, Planner
from drake_push.scenario import (
    ScenarioError,
    load_scenario,
    scenario_data,
    scenario_from_dict,
    with_overrides,
)

from .conftest import ROOT

#: Small, quick tasks whose re-plans fall back to finer levels: the bar in a
#: zigzag corridor (answers at 10 mm), the T in clutter (20 mm), the turn
#: through a gap (5 mm).
SCENARIOS = {
    "corridor_zigzag__bar": ROOT / "scenarios/suite/corridor_zigzag__bar.yaml",
    "clutter_t": ROOT / "scenarios/clutter_t.yaml",
    "gap_rotation": ROOT / "scenarios/gap_rotation.yaml",
}


def replan_poses(scenario, path: np.ndarray, seed: int = 0, count: int = 30) -> np.ndarray:
    """Poses a run re-plans from, a third of each kind: near the path (1 cm,
    0.1 rad), anywhere on the table, and in contact (within 3 mm of an
    obstacle or wall, or penetrating by up to 5 mm, as a noisy estimate of a
    part in contact may), every one on the table and off obstacles by at
    most the sensing error."""
    rng = np.random.default_rng(seed)
    checker = CollisionChecker.from_scenario(scenario)
    xmin, ymin, xmax, ymax = scenario.bounds
    near, far, contact = [], [], []
    while (
        len(near) < count // 3 or len(far) < count // 3 or len(contact) < count - 2 * (count // 3)
    ):
        a = rng.integers(len(path) - 1)
        on_path = path[a] + rng.random() * (path[a + 1] - path[a])
        candidates = np.array(
            [
                on_path + rng.normal(0.0, [0.01, 0.01, 0.1]),
                [rng.uniform(xmin, xmax), rng.uniform(ymin, ymax), rng.uniform(-np.pi, np.pi)],
                on_path + rng.normal(0.0, [0.03, 0.03, 0.5]),
            ]
        )
        clearance = checker.clearance(candidates)
        if clearance[0] >= 0 and len(near) < count // 3:
            near.append(candidates[0])
        if clearance[1] >= 0 and len(far) < count // 3:
            far.append(candidates[1])
        if -0.005 <= clearance[2] <= 0.003 and len(contact) < count - 2 * (count // 3):
            contact.append(candidates[2])
    return np.array(near + far + contact)


def answer(result) -> tuple:
    """Everything a plan says, bit for bit (not what it cost)."""
    return (
        result.feasible,
        result.reason,
        result.segments,
        result.path.tobytes(),
        result.cell_path.tobytes(),
        result.cell_size,
        result.theta_slices,
        result.start_connected,
        result.goal_connected,
    )


@pytest.fixture(scope="module", params=list(SCENARIOS))
def task(request):
    """A scenario, its first plan, the re-plan poses, and the answers of a
    pure foreground-only planner (no worker) to them."""
    scenario = load_scenario(SCENARIOS[request.param])
    planner = Planner(scenario)
    first = planner.first_plan()
    assert first.feasible
    planner.make_pure()
    poses = replan_poses(scenario, first.path)
    expected = [answer(planner.plan_from(pose)) for pose in poses]
    return scenario, first, poses, expected


def fresh(scenario) -> Planner:
    planner = Planner(scenario)
    planner.first_plan()
    return planner


def test_the_poses_cover_every_kind_of_replan(task):
    """The poses exercise what the worker could change: free cells, starts
    connected to a free cell, and falls back to finer levels."""
    _, first, _, expected = task
    assert any(not a[7] for a in expected if a[0])  # from a free cell
    assert any(a[7] for a in expected if a[0])  # connected
    if first.cell_size > 0.01:
        assert any(a[5] < first.cell_size for a in expected if a[0])  # a finer level


def test_answers_do_not_depend_on_the_order_of_queries(task):
    """Pure: the same answers from a fresh planner asked in reverse order."""
    scenario, _, poses, expected = task
    planner = fresh(scenario)
    planner.make_pure()
    answers = [answer(planner.plan_from(pose)) for pose in poses[::-1]][::-1]
    assert answers == expected


def test_pure_answers_are_the_completed_searchs(task):
    """On the active level, a pure planner answers as the completed
    navigation function does (what the planner system used before)."""
    scenario, first, poses, expected = task
    level = fresh(scenario).active
    level.complete()
    for pose, want in zip(poses, expected):
        if (want[5], want[6]) == (first.cell_size, first.theta_slices):  # not a finer level's
            assert answer(level.plan_from(pose)) == want


@pytest.mark.parametrize("stage", ["active_partly", "active_done", "finer_built", "all_done"])
def test_answers_are_the_same_at_every_point_of_background_progress(task, stage):
    """The worker's steps taken synchronously, stopped at several points:
    part of the active level's search, all of it, the finer levels built but
    not searched, everything; then the same poses."""
    scenario, _, poses, expected = task
    planner = fresh(scenario)
    worker = BackgroundPlanner(planner, start=False)
    active = planner.active
    with active.lock:
        if stage == "active_partly":
            active.advance(max(1, active.expansions // 2))
        else:
            active.complete()
    if stage in ("finer_built", "all_done"):
        for index in range(planner.active_index + 1, len(planner.levels)):
            if worker._build(index) and stage == "all_done":  # (not the largest levels)
                planner.level(index).complete()
    answers = [answer(planner.plan_from(pose)) for pose in poses]
    assert answers == expected


def test_answers_are_the_same_while_the_worker_runs(task):
    """Queries made while the worker thread runs (small chunks, so that the
    two interleave often), and again once it is done."""
    scenario, _, poses, expected = task
    planner = fresh(scenario)
    with BackgroundPlanner(planner, chunk=64, niceness=0) as worker:  # it must finish here
        during = [answer(planner.plan_from(pose)) for pose in poses]
        assert worker.wait(600)
    assert worker.done and worker.error is None
    assert worker.levels_completed[0] == planner.active_index
    assert planner.active.exhausted
    after = [answer(planner.plan_from(pose)) for pose in poses]
    assert during == expected
    assert after == expected


def test_chunks_add_up_to_the_complete_search():
    """Chunks of any size, with Dijkstra-ordered queries between them, leave
    the search's arrays exactly as one complete search does."""
    scenario = load_scenario(SCENARIOS["clutter_t"])
    level = GridPlanner(scenario, 0.01, 32)
    g = level.grid
    free = level._free
    goal = g.flat(g.cell_of(scenario.goal))
    targets = np.flatnonzero(free)[::997]

    def new():
        return search.GridSearch(free, g.shape, g.cell_size, g.dtheta, 0.03, goal)

    whole = new()
    whole.complete()
    for chunk in (1, 37, 4096):
        s = new()
        for m, target in enumerate(targets):
            s.advance(chunk)
            if m % 3 == 0:
                s.reach(int(target), toward=-1)
        while not s.advance(chunk):
            pass
        closed = whole.state == search.CLOSED
        np.testing.assert_array_equal(s.state, whole.state)
        np.testing.assert_array_equal(s.distance[closed], whole.distance[closed])
        np.testing.assert_array_equal(s.parent[closed], whole.parent[closed])
        assert s.expansions == whole.expansions


def test_the_kernels_release_the_gil():
    """A whole search in one compiled call on a thread leaves the main
    thread free to run Python meanwhile."""
    scenario = load_scenario(SCENARIOS["gap_rotation"])
    level = GridPlanner(scenario, 0.005, 64)  # about 0.2 s to complete
    level.plan_from(scenario.start)
    search_ = level._search
    thread = threading.Thread(target=search_.complete)
    started = last = time.perf_counter()
    gaps, steps = [], 0
    thread.start()
    while thread.is_alive():
        now = time.perf_counter()
        gaps.append(now - last)
        last = now
        steps += 1
    took = time.perf_counter() - started
    assert search_.exhausted
    # Held, the GIL would stop this loop for the whole call (switch interval
    # or not: a compiled call does not give it up).
    assert steps > 1000 and max(gaps) < max(0.5 * took, 0.02), (took, max(gaps), steps)


def test_close_stops_the_worker_part_way_and_answers_stay_the_same():
    scenario = load_scenario(ROOT / "scenarios/peg_in_hole.yaml")
    planner = fresh(scenario)
    worker = BackgroundPlanner(planner, chunk=256)
    time.sleep(0.05)
    worker.close()
    # (How soon it ends is not a test's business: at the lowest priority on
    # a busy machine the worker waits to be scheduled to see the flag.)
    assert not worker.running and not worker.done and worker.error is None
    assert not planner.active.exhausted  # it really stopped part-way
    pose = scenario.start + np.array([0.01, 0.01, 0.1])
    reference = fresh(scenario)
    reference.active.complete()
    assert answer(planner.plan_from(pose)) == answer(reference.active.plan_from(pose))


def test_an_error_ends_the_worker_and_changes_no_answer(task, monkeypatch):
    scenario, _, poses, expected = task
    planner = fresh(scenario)

    def fail(index):
        raise RuntimeError("no level for you")

    monkeypatch.setattr(planner, "prebuild", fail)
    with BackgroundPlanner(planner, niceness=0) as worker:
        assert worker.wait(600)
    assert isinstance(worker.error, RuntimeError) and not worker.done
    monkeypatch.undo()
    assert [answer(planner.plan_from(pose)) for pose in poses] == expected


def test_the_interpreter_exits_promptly_with_a_worker_running():
    """A worker left running (no close) on the peg's 5.2 M-cell level does not
    hold the interpreter's exit: the atexit hook stops it after a chunk."""
    code = textwrap.dedent(
        f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from drake_push.planning.background import BackgroundPlanner
        from drake_push.planning.planner import Planner
        from drake_push.scenario import load_scenario
        planner = Planner(load_scenario({str(ROOT / "scenarios/peg_in_hole.yaml")!r}))
        planner.first_plan()
        worker = BackgroundPlanner(planner)
        time.sleep(0.1)
        assert worker.running
        print("exiting", flush=True)
        """
    )
    process = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    line = process.stdout.readline()
    assert line.strip() == "exiting", process.stderr.read()
    started = time.perf_counter()
    out, err = process.communicate(timeout=60)
    assert process.returncode == 0, err
    assert time.perf_counter() - started < 2.0


def test_the_setting_is_optional_and_checked(tmp_path):
    """``planner.background``: true unless a file says otherwise (old files
    load as before), written back by ``scenario_data``, and one clear
    error for a value that is not true or false."""
    scenario = load_scenario(SCENARIOS["clutter_t"])
    assert scenario.planner.background is True
    off = with_overrides(scenario, ["planner.background=false"])
    assert off.planner.background is False
    assert scenario_from_dict(scenario_data(off), "<again>").planner.background is False
    with pytest.raises(ScenarioError, match=r"planner\.background: must be true or false, got 1"):
        with_overrides(scenario, ["planner.background=1"])


def _without_wall_times(result) -> dict:
    data = result.to_dict()
    for key in ("wall_time_s", "build_time_s", "real_time_factor"):
        data.pop(key, None)
    return data


def test_an_episode_is_the_same_with_the_worker_on_or_off():
    """Continual re-planning (a re-plan at every planner update) on the bar's
    zigzag: the same episode, field for field, with ``planner.background``
    on and off; the planner system recorded a latency per re-plan."""
    from drake_push.sim.diagram import make_diagram
    from drake_push.sim.episode import run_episode

    results, systems = {}, {}
    for background in (False, True):
        scenario = load_scenario(
            SCENARIOS["corridor_zigzag__bar"],
            [("planner.replan", "continual"), ("planner.background", background)],
        )
        handles = make_diagram(scenario, controller="learned", seed=0)
        result = run_episode(scenario, "learned", 0, max_sim_time=4.0, handles=handles)
        results[background] = _without_wall_times(result)
        systems[background] = handles.planner_system
    assert results[True] == results[False]
    assert systems[False].background is None
    # The run closed the worker when the episode ended (or it had finished).
    worker = systems[True].background
    assert worker is not None and worker.wait(600) and not worker.running
    for system in systems.values():
        latencies = system.replan_latencies
        assert len(latencies) >= 4.0 / 0.05 - 1  # one per update
        assert all(0.0 < t < 5.0 for t in latencies)


def test_the_planner_system_closes_its_worker():
    """The peg's worker (about 2 s of search), started by the planner
    system, stops part-way when the system is closed, as a runner does when
    the episode ends."""
    from drake_push.sim.planner_system import PlannerSystem

    planner = Planner(load_scenario(ROOT / "scenarios/peg_in_hole.yaml"))
    system = PlannerSystem(planner, planner.first_plan().segments)
    worker = system.background
    assert worker is not None and worker.running
    system.close()
    assert not worker.running and not worker.done and worker.error is None


def test_a_query_never_waits_for_the_workers_search():
    """With one chunk as long as the whole search (about 2 s on the peg's
    5.2 M-cell level), the level's lock stays free while the worker
    searches: it continues a private search and would only take the lock
    to hand it over complete. Closed part-way, it hands nothing over.
    (The first worker searched the level's own search under its lock, and
    a query waited for it, up to 134 ms when the worker was descheduled.)"""
    scenario = load_scenario(ROOT / "scenarios/peg_in_hole.yaml")
    planner = fresh(scenario)
    level = planner.active
    expansions = level.expansions
    with BackgroundPlanner(planner, chunk=2**40, finer_levels=False) as worker:
        probes = []
        deadline = time.perf_counter() + 60.0
        while len(probes) < 5 and time.perf_counter() < deadline:
            time.sleep(0.01)
            searching = worker.running and worker.chunks == 0  # inside its one long chunk
            free = level.lock._lock.acquire(blocking=False)
            if free:
                level.lock._lock.release()
            if searching and worker.running and worker.chunks == 0:
                probes.append(free)
        worker.close()
    assert probes == [True] * 5
    assert not worker.done and not level.exhausted
    assert level.expansions == expansions  # the level's own search was not touched


def test_a_search_that_repeats_anothers_calls_stands_where_it_stood():
    """A new search repeating a search's calls (an A* towards a target, a
    re-keyed search towards another, a budgeted chunk in Dijkstra's order)
    holds the same open list, states, distances and parents; completed,
    the two are the same search. ``repeat`` needs a new search."""
    scenario = load_scenario(SCENARIOS["clutter_t"])
    level = GridPlanner(scenario, 0.01, 32)
    level.plan_from(scenario.start)  # the first plan's A* towards the start
    original = level._search
    targets = np.flatnonzero(level._free)[::1999]
    original.reach(int(targets[1]))
    original.advance(500)
    again = level._new_search()
    again.repeat(original.calls)
    assert again.expansions == original.expansions > 500
    size = int(original.heap_size[0])
    np.testing.assert_array_equal(again.heap[:size], original.heap[:size])
    seen = original.state != 0
    np.testing.assert_array_equal(again.state, original.state)
    for name in ("distance", "key", "parent"):
        np.testing.assert_array_equal(getattr(again, name)[seen], getattr(original, name)[seen])
    for s in (original, again):
        s.reach(-1, toward=-1)
    closed = original.state == search.CLOSED
    np.testing.assert_array_equal(again.state, original.state)
    np.testing.assert_array_equal(again.parent[closed], original.parent[closed])
    with pytest.raises(ValueError, match="new search"):
        again.repeat(original.calls)


def test_a_search_queried_too_often_before_it_was_pure_is_left_to_the_foreground(monkeypatch):
    """A search records at most ``MAX_CALLS`` runs for repeating; past that
    it records none, the level gives no private search, and the worker
    leaves the level to the queries (which answer as ever)."""
    monkeypatch.setattr(search, "MAX_CALLS", 3)
    scenario = load_scenario(SCENARIOS["clutter_t"])
    planner = fresh(scenario)  # the first plan: one call
    level = planner.active
    for _ in range(5):
        level._search.advance(1)  # five more runs: past the limit
    assert level._search.calls is None
    with BackgroundPlanner(planner, finer_levels=False, niceness=0) as worker:
        assert worker.wait(600)
    assert worker.done and worker.levels_completed == []
    assert level.private_search() is None and not level.exhausted
    reference = fresh(scenario)
    reference.active.complete()
    pose = scenario.start + np.array([0.01, 0.01, 0.1])
    assert answer(planner.plan_from(pose)) == answer(reference.active.plan_from(pose))


def test_private_searches_complete_to_the_levels_own():
    """The active level's private search repeats the first plan's A*, a
    finer level built since the planner was pure is searched afresh;
    either, completed and adopted, answers as the level's own completed
    search. ``adopt`` takes only a completed search, once;
    ``private_search`` only a pure level."""
    scenario = load_scenario(SCENARIOS["gap_rotation"])
    planner = fresh(scenario)
    reference = fresh(scenario)
    reference.make_pure()
    with pytest.raises(ValueError, match="make_pure"):
        planner.active.private_search()
    planner.make_pure()
    for index in range(planner.active_index, min(planner.active_index + 2, len(planner.levels))):
        level = planner.level(index)
        private = level.private_search()
        assert private is not level._search
        if index == planner.active_index:
            assert private.expansions == level.expansions > 0  # the first plan's, repeated
        else:
            assert private.expansions == 0  # built pure: nothing to repeat
        with pytest.raises(ValueError, match="completed search"):
            level.adopt(private)
        private.complete()
        assert level.adopt(private) and level._search is private
        assert not level.adopt(private)  # complete already
        own = reference.level(index)
        own.complete()
        closed = own._search.state == search.CLOSED
        np.testing.assert_array_equal(private.state, own._search.state)
        np.testing.assert_array_equal(private.parent[closed], own._search.parent[closed])
    poses = replan_poses(scenario, reference.plan_from(scenario.start).path, count=9)
    assert [answer(planner.plan_from(p)) for p in poses] == [
        answer(reference.plan_from(p)) for p in poses
    ]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="thread priorities are Linux's")
def test_the_worker_runs_at_the_lowest_priority():
    """It takes only CPU nobody else wants (the simulation's thread keeps its own)."""
    import os

    from drake_push.planning.background import NICENESS

    planner = fresh(load_scenario(ROOT / "scenarios/peg_in_hole.yaml"))
    with BackgroundPlanner(planner, finer_levels=False) as worker:
        time.sleep(0.05)
        assert worker.running
        thread_id = worker._thread.native_id
        assert os.getpriority(os.PRIO_PROCESS, thread_id) == NICENESS
        assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) < NICENESS
