"""Re-plan latency of the any-time planner (issue 14, part 3), side by side:
foreground only (``planner.background: false``: each re-plan searches what
it needs itself) against background finished (the worker thread of
:mod:`drake_push.planning.background` has completed the active level and
built and completed the finer ones).

Per scenario, in one process:

* **first plan**: ``Planner.first_plan()`` (the same call either way; the
  worker starts after it), and what ``make_diagram`` used to add before the
  simulation could start, the active level's synchronous ``complete()``;
* **re-plans** over an episode's worth of poses (``--poses``, default 200: 60 %
  near the path, 20 % anywhere on the table, 20 % in contact, within 3 mm
  of an obstacle or penetrating by up to 5 mm), each timed once, in the
  same order on a fresh foreground-only planner and on one whose worker has
  finished: median, p90, max (ms), and the median by kind of answer (from a
  free cell, connected to a free cell, on a finer level);
* that every answer is the same bit for bit on both sides (``same``).

With ``--episode SECONDS``, also one real episode per scenario and side
(learned controller, seed 0, ``planner.replan: continual``, so the planner
answers at every 50 ms update): the latencies the planner system recorded
(``PlannerSystem.replan_latencies``), and whether the two episodes' results
are equal (every field but wall times).

    python benchmarks/bench_replan.py
    python benchmarks/bench_replan.py --episode 30 --scenarios corridor_zigzag__bar
"""

from __future__ import annotations

import argparse
import json
import time

import common
import numpy as np

common.run_from_this_tree()

from drake_push.planning.background import BackgroundPlanner  # noqa: E402
from drake_push.planning.collision import CollisionChecker  # noqa: E402
from drake_push.planning.planner import Planner  # noqa: E402

DEFAULT_SCENARIOS = (
    "peg_in_hole",
    "suite/corridor_zigzag__bar",
    "gap_rotation",
    "clutter_t",
)


def scenario_file(name: str):
    path = common.ROOT / "scenarios" / f"{name}.yaml"
    return path if path.exists() else common.scenario_path(name)


def replan_poses(scenario, path: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``count`` poses a run re-plans from: 60 % near the path (1 cm, 0.1
    rad), 20 % anywhere on the table, 20 % in contact (within 3 mm of an
    obstacle or wall, or penetrating by up to 5 mm), shuffled."""
    rng = np.random.default_rng(seed)
    checker = CollisionChecker.from_scenario(scenario)
    xmin, ymin, xmax, ymax = scenario.bounds
    wanted = {"near": int(0.6 * count), "far": int(0.2 * count)}
    wanted["contact"] = count - wanted["near"] - wanted["far"]
    found: dict[str, list] = {kind: [] for kind in wanted}
    while any(len(found[k]) < wanted[k] for k in wanted):
        a = rng.integers(len(path) - 1)
        on_path = path[a] + rng.random() * (path[a + 1] - path[a])
        candidates = {
            "near": on_path + rng.normal(0.0, [0.01, 0.01, 0.1]),
            "far": np.array(
                [rng.uniform(xmin, xmax), rng.uniform(ymin, ymax), rng.uniform(-np.pi, np.pi)]
            ),
            "contact": on_path + rng.normal(0.0, [0.03, 0.03, 0.5]),
        }
        for kind, pose in candidates.items():
            c = float(checker.clearance(pose)[0])
            ok = -0.005 <= c <= 0.003 if kind == "contact" else c >= 0
            if ok and len(found[kind]) < wanted[kind]:
                found[kind].append(pose)
    poses = np.array([p for kind in wanted for p in found[kind]])
    return poses[rng.permutation(len(poses))]


def answer(result) -> tuple:
    return (
        result.feasible, result.reason, result.segments, result.path.tobytes(),
        result.cell_path.tobytes(), result.cell_size, result.theta_slices,
        result.start_connected,
    )  # fmt: skip


def kind(result, active_cell: float) -> str:
    if not result.feasible:
        return "none"
    if result.cell_size < active_cell:
        return "finer"
    return "connected" if result.start_connected else "free"


def replans(planner: Planner, poses: np.ndarray) -> tuple[np.ndarray, list, list]:
    """Times ``plan_from`` once per pose, in order: (ms, answers, kinds)."""
    times, answers, kinds = [], [], []
    active_cell = planner.active.grid.cell_size
    for pose in poses:
        started = time.perf_counter()
        result = planner.plan_from(pose)
        times.append(1e3 * (time.perf_counter() - started))
        answers.append(answer(result))
        kinds.append(kind(result, active_cell))
    return np.array(times), answers, kinds


def best_of(planner: Planner, poses: np.ndarray, repeats: int) -> np.ndarray:
    """Each pose's fastest ``plan_from`` over ``repeats`` passes (ms): the
    code's own cost, without the preemptions a loaded machine adds to
    single timings."""
    best = np.full(len(poses), np.inf)
    for _ in range(repeats):
        for m, pose in enumerate(poses):
            started = time.perf_counter()
            planner.plan_from(pose)
            best[m] = min(best[m], 1e3 * (time.perf_counter() - started))
    return best


def stats(ms: np.ndarray) -> str:
    if not len(ms):
        return "-"
    return f"{np.median(ms):.3g} / {np.percentile(ms, 90):.3g} / {ms.max():.3g}"


def by_kind(ms: np.ndarray, kinds: list) -> str:
    kinds = np.array(kinds)
    parts = []
    for name in ("free", "connected", "finer", "none"):
        mask = kinds == name
        if mask.any():
            parts.append(f"{name} {mask.sum()}: {np.median(ms[mask]):.3g}")
    return ", ".join(parts)


def measure(name: str, count: int, repeats: int = 1) -> dict:
    from drake_push.scenario import load_scenario

    scenario = load_scenario(scenario_file(name))
    # Foreground only.
    fg = Planner(scenario)
    started = time.perf_counter()
    first = fg.first_plan()
    fg_first = time.perf_counter() - started
    fg.make_pure()
    poses = replan_poses(scenario, first.path, count)
    fg_ms, fg_answers, fg_kinds = replans(fg, poses)
    # Background: first plan, worker, wait for it, then the same poses.
    bg = Planner(scenario)
    started = time.perf_counter()
    bg.first_plan()
    # At the default priority: only the finished worker's answers are timed
    # here, and at nice 19 on a machine with no spare core it may never finish.
    worker = BackgroundPlanner(bg, niceness=0)
    bg_first = time.perf_counter() - started
    worker.wait()
    bg_wait = time.perf_counter() - started - bg_first
    bg_ms, bg_answers, bg_kinds = replans(bg, poses)
    bg_best = best_of(bg, poses, repeats) if repeats > 1 else bg_ms
    worker.close()
    # What make_diagram did before: complete the active level before the run.
    old = Planner(scenario)
    started = time.perf_counter()
    old.first_plan()
    old_first = time.perf_counter() - started
    started = time.perf_counter()
    old.active.complete()
    old_complete = time.perf_counter() - started
    grid = first.cell_size, first.theta_slices
    return {
        "scenario": name,
        "grid": f"{grid[0] * 1000:g} mm / {grid[1]}",
        "first_plan_ms": {"foreground": 1e3 * fg_first, "background": 1e3 * bg_first},
        "before_run_ms_previously": 1e3 * (old_first + old_complete),
        "worker": {
            "wall_s": bg_wait,
            "busy_s": worker.busy_s,
            "chunks": worker.chunks,
            "levels_completed": [
                f"{bg.levels[i][0] * 1000:g}/{bg.levels[i][1]}" for i in worker.levels_completed
            ],
            "error": repr(worker.error) if worker.error else None,
        },
        "foreground_ms": fg_ms.tolist(),
        "background_ms": bg_ms.tolist(),
        "background_best_ms": bg_best.tolist(),
        "kinds": bg_kinds,
        "same": fg_answers == bg_answers and fg_kinds == bg_kinds,
    }


def episode(name: str, seconds: float) -> dict:
    """One continual-re-planning episode per side: the planner system's
    recorded latencies, and whether the results agree."""
    from drake_push.scenario import load_scenario
    from drake_push.sim.diagram import make_diagram
    from drake_push.sim.episode import run_episode

    out = {}
    results = {}
    for side, background in (("foreground", False), ("background", True)):
        scenario = load_scenario(
            scenario_file(name),
            [("planner.replan", "continual"), ("planner.background", background)],
        )
        handles = make_diagram(scenario, controller="learned", seed=0)
        result = run_episode(scenario, "learned", 0, max_sim_time=seconds, handles=handles)
        system = handles.planner_system
        out[side] = 1e3 * np.array(system.replan_latencies)
        system.close()
        data = result.to_dict()
        for key in ("wall_time_s", "build_time_s", "real_time_factor"):
            data.pop(key, None)
        results[side] = data
        common.log(f"{name} episode, {side}: {result.stop_reason}, {result.pushes} pushes")
    return {
        "foreground_ms": out["foreground"].tolist(),
        "background_ms": out["background"].tolist(),
        "same_result": results["foreground"] == results["background"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS))
    parser.add_argument("--poses", type=int, default=200)
    parser.add_argument("--episode", type=float, default=0.0, metavar="SECONDS")
    parser.add_argument(
        "--repeats", type=int, default=1,
        help="also time each pose this many times on the finished worker's planner and report "
        "the best (the code's own cost on a loaded machine)",
    )  # fmt: skip
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    common.log(common.load())
    from drake_push.planning.planner import warm_up

    warm_up()
    rows = []
    for name in args.scenarios:
        common.log(f"{name}: {common.load()}")
        row = measure(name, args.poses, args.repeats)
        if args.episode > 0:
            row["episode"] = episode(name, args.episode)
        rows.append(row)
    print(f"\n{common.load()}\n")
    print(
        "| scenario | grid | first plan ms: fg / bg | before the run ms, previously (plan + complete) "
        "| worker: wall s, busy s, levels completed | re-plan ms fg: median / p90 / max "
        "| re-plan ms bg finished: median / p90 / max | bg finished, median by kind | same |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        w = r["worker"]
        print(
            f"| {r['scenario']} | {r['grid']} | {r['first_plan_ms']['foreground']:.3g} / "
            f"{r['first_plan_ms']['background']:.3g} | {r['before_run_ms_previously']:.4g} | "
            f"{w['wall_s']:.2f}, {w['busy_s']:.2f}, {', '.join(w['levels_completed'])}"
            f"{' ' + w['error'] if w['error'] else ''} | "
            f"{stats(np.array(r['foreground_ms']))} | {stats(np.array(r['background_ms']))} | "
            f"{by_kind(np.array(r['background_ms']), r['kinds'])} | {r['same']} |"
        )
    if args.repeats > 1:
        print(
            f"\nBest of {args.repeats} per pose, worker finished (ms):\n\n"
            "| scenario | median / p90 / max | median / max by kind | poses over 1 ms |\n|---|---|---|---|"
        )
        for r in rows:
            best, kinds = np.array(r["background_best_ms"]), np.array(r["kinds"])
            per_kind = ", ".join(
                f"{k} {np.median(best[kinds == k]):.3g} / {best[kinds == k].max():.3g}"
                for k in ("free", "connected", "finer", "none")
                if (kinds == k).any()
            )
            print(f"| {r['scenario']} | {stats(best)} | {per_kind} | {int((best > 1).sum())} |")
    if any("episode" in r for r in rows):
        print(
            "\n| scenario | episode re-plans | fg: median / p90 / max ms | bg: median / p90 / max ms | same result |"
        )
        print("|---|---|---|---|---|")
        for r in rows:
            if "episode" in r:
                e = r["episode"]
                print(
                    f"| {r['scenario']} | {len(e['background_ms'])} | {stats(np.array(e['foreground_ms']))} | "
                    f"{stats(np.array(e['background_ms']))} | {e['same_result']} |"
                )
    if args.json:
        with open(args.json, "w") as stream:
            json.dump(rows, stream)


if __name__ == "__main__":
    main()
