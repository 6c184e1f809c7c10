"""Memory guards (issue 13): every grid's bytes are estimated before it is
allocated, the estimate bounds what building it takes, and a grid over the
budget is refused in one line before anything is allocated; and what an
episode built is let go when it ends (session 11)."""

from __future__ import annotations

import gc
import subprocess
import sys
import time
import tracemalloc
import weakref
from pathlib import Path

import numpy as np
import pytest

from drake_push.planning import memory
from drake_push.planning.background import background_for
from drake_push.planning.cspace import build_cspace, build_surely_blocked, make_grid
from drake_push.planning.memory import GridTooLargeError, check_memory, cspace_bytes
from drake_push.planning.planner import GridTooLargeError as PlannerGridTooLargeError
from drake_push.planning.planner import GridPlanner, Planner, plan
from drake_push.planning.search import GridSearch
from drake_push.scenario import load_scenario
from drake_push.sim.diagram import make_diagram
from drake_push.sim.episode import run_episode

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ["corner_trap", "clutter_t", "peg_in_hole", "suite/clutter_dense__bar"]
GRIDS = [(0.02, 16), (0.005, 64), (0.01, 512)]


def test_the_planners_error_is_the_memory_guards():
    assert PlannerGridTooLargeError is GridTooLargeError


@pytest.mark.parametrize("name", SCENARIOS)
@pytest.mark.parametrize("cell_size, slices", GRIDS)
@pytest.mark.parametrize("build", [build_cspace, build_surely_blocked])
def test_the_estimate_bounds_the_peak_of_building_a_cspace(name, cell_size, slices, build):
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    grid = make_grid(scenario.bounds, cell_size, slices, scenario.goal)
    obstacles = [o.polygon for o in scenario.obstacles]
    build(scenario.part, obstacles, scenario.bounds, grid)  # compile and cache first
    tracemalloc.start()
    try:
        build(scenario.part, obstacles, scenario.bounds, grid)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    estimate = cspace_bytes(scenario.part, obstacles, grid.shape)
    # An upper bound, and not so loose that it refuses grids that would fit.
    assert peak <= estimate <= 8 * peak


def test_the_budget_is_half_the_available_memory_at_most_the_cap():
    budget = memory.memory_budget()
    assert 0 < budget <= memory.MEMORY_CAP
    assert budget <= memory.available_memory() * memory.MEMORY_FRACTION + 1


@pytest.mark.parametrize("estimate", [2.0**40, 7.6 * 2**30, 1e30])
def test_an_estimate_over_the_budget_is_refused_in_one_line(estimate):
    with pytest.raises(GridTooLargeError) as error:
        check_memory(estimate, "the test grid", "use fewer cells", budget=2**30)
    message = str(error.value)
    assert message.startswith("the test grid would need about ") and "\n" not in message
    assert "1.0 GiB allowed" in message and message.endswith("use fewer cells")
    check_memory(2**29, "the test grid", "use fewer cells", budget=2**30)  # within


def _small_cap(monkeypatch, cap: int = 2**20) -> None:
    monkeypatch.setattr(memory, "MEMORY_CAP", cap)


@pytest.mark.parametrize("build", [build_cspace, build_surely_blocked])
@pytest.mark.parametrize("shape", [(200, 200, 64), (1, 1, 10**12), (10**6, 10**6, 4)])
def test_a_cspace_over_the_budget_is_refused_before_it_is_allocated(monkeypatch, build, shape):
    from drake_push.planning.cspace import Grid

    _small_cap(monkeypatch)
    scenario = load_scenario(ROOT / "scenarios" / "clutter_t.yaml")
    grid = Grid(0.0, 0.0, 0.0, 0.001, shape)
    tracemalloc.start()
    try:
        with pytest.raises(GridTooLargeError, match=r"the C-space of a 1 mm / \d+-slice grid"):
            build(scenario.part, [o.polygon for o in scenario.obstacles], scenario.bounds, grid)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2**20


def test_a_search_over_the_budget_is_refused_before_it_is_allocated(monkeypatch):
    _small_cap(monkeypatch)
    shape = (1000, 1000, 64)
    with pytest.raises(GridTooLargeError, match="the search over 64,000,000 cells"):
        GridSearch(np.ones(1, dtype=bool), shape, 0.01, 0.1, 0.1, 0)


@pytest.mark.parametrize(
    "levels",
    [
        [(0.01, 10**12)],  # the pre-check allocated 7 TiB here
        [(1e-9, 64)],  # cells beyond int64
        [(0.02, 16), (0.0005, 4096)],  # a finer level a re-plan may need, mid-run
    ],
)
def test_the_planner_refuses_every_level_before_building_any(levels):
    scenario = load_scenario(ROOT / "scenarios" / "corner_trap.yaml")
    started = time.perf_counter()
    with pytest.raises(GridTooLargeError, match="the planner's .* grid"):
        Planner(scenario, levels)
    assert time.perf_counter() - started < 1.0


def test_a_level_within_the_cells_but_over_the_memory_budget_is_refused(monkeypatch):
    _small_cap(monkeypatch, 2**22)
    scenario = load_scenario(ROOT / "scenarios" / "corner_trap.yaml")
    with pytest.raises(GridTooLargeError, match="would need about .* of memory"):
        Planner(scenario, [(0.02, 16), (0.0025, 128)])


RUN_CASES = {
    # The context grid: 1 mm / 1024 slices over a 19 m table is 1.5 TiB.
    "context": "bounds: [0, 0, 19, 19]\ncontext: {cell_size: 0.001, theta_slices: 1024}\n",
    # A planner level over the cells allowed.
    "planner": "bounds: [0, 0, 3, 3]\nplanner: {cell_size: 0.001, theta_slices: 4096}\n",
    # Out of range (the issue's): refused on loading.
    "slices": "planner: {cell_size: 0.01, theta_slices: 1000000000000}\n",
    "context_cell": "context: {cell_size: 5.0e-5}\n",
}


@pytest.mark.parametrize("case", sorted(RUN_CASES))
@pytest.mark.parametrize("command", ["plan", "run"])
def test_a_refused_run_ends_in_under_5_s_in_one_line(tmp_path, case, command):
    text = "name: t\nbounds: [0, 0, 0.4, 0.4]\nobject: {shape: square}\n"
    text += "start: [0.2, 0.2, 0]\ngoal: [0.3, 0.3, 0]\n"
    extra = RUN_CASES[case]
    if extra.startswith("bounds"):
        first, extra = extra.split("\n", 1)
        text = text.replace("bounds: [0, 0, 0.4, 0.4]", first)
    path = tmp_path / "refused.yaml"
    path.write_text(text + extra)
    if command == "plan" and case == "context":
        pytest.skip("plan builds no context grid")
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "drake_push.cli", command, str(path), "--max-pushes", "2"][
            : 4 if command == "plan" else 6
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    elapsed = time.perf_counter() - started
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert f"drake-push {command}: error: " in done.stderr
    assert elapsed < 5.0


def _alive(kind) -> int:
    gc.collect()
    return sum(isinstance(o, kind) for o in gc.get_objects())


def test_an_episode_leaves_no_planner_behind():
    """pydrake never frees a Python system added to a builder (drake#23161);
    ``run_episode`` drops what its own diagram's systems hold, so that a
    process running episodes one after another (a sweep's worker) keeps
    none of their planners, grids or searches."""
    scenario = load_scenario(ROOT / "scenarios" / "suite" / "wall_slide__rect1.yaml")
    before = _alive(GridPlanner), _alive(GridSearch)
    run_episode(scenario, "learned", seed=0, max_pushes=2)
    assert (_alive(GridPlanner), _alive(GridSearch)) <= before


def test_released_handles_let_go_of_the_planner_and_the_learner():
    scenario = load_scenario(ROOT / "scenarios" / "suite" / "wall_slide__rect1.yaml")
    handles = make_diagram(scenario, controller="context", seed=0)
    planner, learner = weakref.ref(handles.planner), weakref.ref(handles.learner)
    handles.release()
    del handles
    gc.collect()
    assert planner() is None and learner() is None


def test_a_closed_background_worker_lets_go_of_its_planner():
    """The registry of one worker per planner holds its workers weakly: a
    finished worker, and with it its planner, can go."""
    scenario = load_scenario(ROOT / "scenarios" / "clutter_t.yaml")
    _, planner = plan(scenario)
    worker = background_for(planner)
    assert background_for(planner) is worker  # one worker per planner
    worker.close()
    assert background_for(planner) is not worker  # a stopped worker is replaced
    background_for(planner).close()
    ref = weakref.ref(planner)
    del worker, planner
    gc.collect()
    assert ref() is None
