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
from drake_push.planning.planner import GridPlanner, Planner, PlannerLock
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


def test_the_foreground_gets_the_lock_first():
    """The worker waits while a query holds or wants the lock."""
    lock = PlannerLock()
    with lock:
        got = []
        thread = threading.Thread(target=lambda: got.append(lock.background(timeout=0.05)))
        thread.start()
        thread.join()
        assert got == [False]
    assert lock.background(timeout=1.0)
    lock.release_background()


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
    started = time.perf_counter()
    worker.close()
    assert time.perf_counter() - started < 1.0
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
    started = time.perf_counter()
    system.close()
    assert time.perf_counter() - started < 1.0
    assert not worker.running and not worker.done and worker.error is None


def test_a_query_stops_a_long_chunk_at_once():
    """With one chunk as long as the whole search (about 2 s on the peg's
    5.2 M-cell level), a query still gets the level's lock part-way through
    it: the search looks at the lock's flag every 256 cells. (Had the query
    waited for the chunk, the level would be exhausted when it got the
    lock. How long it waits is a benchmark's business, not a test's: on a
    machine with no spare core the worker, at the lowest priority, may hold
    the lock unscheduled for a while.)"""
    scenario = load_scenario(ROOT / "scenarios/peg_in_hole.yaml")
    planner = fresh(scenario)
    level = planner.active
    with BackgroundPlanner(planner, chunk=2**40, finer_levels=False) as worker:
        time.sleep(0.05)
        exhausted = []
        for _ in range(5):
            with level.lock:
                exhausted.append(level.exhausted)
            time.sleep(0.02)
        assert worker.running  # the search was not over
        worker.close()
    assert not level.exhausted
    assert exhausted == [False] * 5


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
