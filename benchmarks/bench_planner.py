"""Benchmark: the grid planner against OMPL RRTConnect, scenario by scenario.

For each scenario (default: every ``scenarios/*.yaml``) this prints, in one
run, side by side:

* our planner (:func:`drake_push.planning.planner.plan`, coarse to fine): the
  wall time of a first plan on a fresh planner (median of ``--plan-repeats``
  fresh plans), split into C-space build, search and the rest (Python
  overhead, array allocation), per grid level; the time to re-plan with
  :meth:`GridPlanner.plan_from` from free poses sampled near the path and far
  from it, split into re-plans whose cell the search had already closed (a
  parent walk plus shortcutting) and re-plans that resume the search; the
  path's length ``translation + w |rotation|`` and an exact collision check
  of the path (``CollisionChecker.path_in_collision(path, max_step=1e-3)``);
* OMPL RRTConnect on SE(2) (bounds = the table), the state validity checker
  the exact polygon check ``CollisionChecker.in_collision``, followed by
  ``SimpleSetup.simplifySolution``: over ``--runs`` seeded runs with a
  per-run timeout, the median and IQR of the time to a solution (a run that
  times out counts as the timeout, so the median is a lower bound when runs
  fail), the success rate, and the median length of the simplified path
  under the same metric (computed here from its states, with the rotation
  between consecutive states wrapped to [-pi, pi), which is how SE(2)
  interpolates);
* the ratios and the targets: first plan no slower than OMPL's median, every
  re-plan under 1 ms, path no longer than OMPL's simplified path, and, where
  there is no path, infeasibility proven in under 0.5 s.

Motion validation for OMPL: a motion is valid when the part is collision-free
at samples spaced so that no point of the part moves more than 1 mm between
consecutive samples (``|dp| + r_max |dtheta| <= 1 mm``, r_max the part's
bounding radius): the same criterion as ``path_in_collision``. By default the
samples of one motion are checked in one batched ``in_collision`` call (a
Python ``MotionValidator`` subclass); ``--ompl-motion discrete`` uses OMPL's
own ``DiscreteMotionValidator`` instead, one Python call per state, with a
resolution of ``1 mm * min(1, w / r_max)`` of the SE(2) distance (the SO(2)
weight is set to ``w``, so that distance bounds part motion by ``r_max / w``
times itself); measured here, that is 4-70x slower to a solution and the
simplifier then takes seconds, because each state costs one Python call.
The SO(2) subspace weight is the metric's rotation weight ``w`` in both
modes, so RRTConnect's nearest neighbours and the simplifier use the metric
we report.

Where our planner proves that there is no path, OMPL can only time out, so
it gets ``--infeasible-runs`` runs (default 3) instead of ``--runs``. OMPL's
RNG is seeded once per process (``RNG.setSeed``, before any planner exists);
each new planner's RNG draws its seed from that, so the same command gives
the same OMPL paths (checked: two full runs, identical lengths), whatever
the timing of runs stopped by their timeout.

Numba-compiled code pays a one-off compile / cache load per process: one
untimed warm-up plan (on the first scenario) runs before anything is timed.

Usage:
    python benchmarks/bench_planner.py [SCENARIO ...] [--runs N] [--timeout S]
        [--json OUT]

Progress goes to stderr; the tables (Markdown) go to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from common import ROOT as REPO
from common import log, run_from_this_tree

run_from_this_tree()

from drake_push.angles import wrap_angle  # noqa: E402
from drake_push.planning.collision import CollisionChecker, densify  # noqa: E402
from drake_push.planning.planner import GridPlanner, PlanResult, plan  # noqa: E402
from drake_push.scenario import Scenario, load_scenario  # noqa: E402

#: The part may move at most this far between two checked poses of a motion.
MOTION_STEP_M = 1e-3
#: Targets.
REPLAN_TARGET_S = 1e-3
INFEASIBLE_TARGET_S = 0.5


# ---------------------------------------------------------------- our planner


def path_problems(result: PlanResult, pose: np.ndarray, scenario: Scenario) -> list[str]:
    """Consistency checks of a returned path: ends, length, collisions."""
    problems = []
    path = result.path
    if not np.allclose(path[0], pose, atol=1e-9):
        problems.append(f"path starts at {path[0].tolist()}, not at {pose.tolist()}")
    if (
        not np.allclose(path[-1, :2], scenario.goal[:2], atol=1e-9)
        or abs(float(wrap_angle(path[-1, 2] - scenario.goal[2]))) > 1e-9
    ):
        problems.append(f"path ends at {path[-1].tolist()}, not at the goal")
    d = np.diff(path, axis=0)
    own = float(np.hypot(d[:, 0], d[:, 1]).sum() + result.rotation_weight * np.abs(d[:, 2]).sum())
    if not math.isclose(own, result.length, rel_tol=1e-9, abs_tol=1e-12):
        problems.append(f"result.length {result.length} != recomputed {own}")
    return problems


def time_first_plans(
    scenario: Scenario, repeats: int
) -> tuple[list[dict], PlanResult, GridPlanner]:
    """``repeats`` first plans, each on a fresh planner (C-space built anew)."""
    runs = []
    result = planner = None
    for _ in range(repeats):
        started = time.perf_counter()
        result, planner = plan(scenario)
        wall = time.perf_counter() - started
        runs.append(
            {
                "wall_s": wall,
                "build_cspace_s": result.build_cspace_s,
                "search_s": result.search_s,
                "levels": [dict(level) for level in result.levels],
            }
        )
    assert result is not None and planner is not None
    return runs, result, planner


def sample_replan_poses(
    scenario: Scenario,
    checker: CollisionChecker,
    path: np.ndarray,
    count: int,
    rng: np.random.Generator,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Collision-free poses near the path (within ~2 cm, ~0.2 rad of a point on
    it) and far from it (more than 10 cm from every point of it, or the
    farthest found if the table has no such room)."""
    xmin, ymin, xmax, ymax = scenario.bounds
    near, far = [], []
    if len(path):
        dense = densify(path, scenario.part.bounding_radius, 5e-3)
    else:  # no path: sample near the start instead
        dense = scenario.start[None, :]
    for _ in range(200):
        if len(near) >= count:
            break
        base = dense[rng.integers(len(dense))]
        pose = base + rng.normal(0.0, [0.01, 0.01, 0.1])
        pose[2] = wrap_angle(pose[2])
        if not checker.in_collision(pose)[0]:
            near.append(pose)
    candidates = []
    for _ in range(50):
        poses = np.column_stack(
            [
                rng.uniform(xmin, xmax, 200),
                rng.uniform(ymin, ymax, 200),
                rng.uniform(-np.pi, np.pi, 200),
            ]
        )
        poses = poses[~checker.in_collision(poses)]
        gap = np.min(np.hypot(*(poses[:, None, :2] - dense[None, :, :2]).transpose(2, 0, 1)), 1)
        candidates.extend(zip(gap, poses))
        if sum(g > 0.10 for g, _ in candidates) >= count:
            break
    candidates.sort(key=lambda c: -c[0])
    far = [pose for _, pose in candidates[:count]]
    return near, far


def time_replans(
    planner: GridPlanner,
    scenario: Scenario,
    checker: CollisionChecker,
    poses: list[np.ndarray],
    repeats: int = 5,
) -> list[dict]:
    """Times ``planner.plan_from(pose)`` for each pose: the first call (which
    resumes the search when the pose's cell is not explored yet), then, once
    the cell is explored, the median of ``repeats`` more calls (a parent walk
    and shortcutting only; repeated because single sub-millisecond calls
    are at the mercy of the noisy machine). A pose that is collision-free
    but whose cell is blocked at the answering grid's resolution makes
    ``plan_from`` fall back to a finer level (built on first use): that
    first call is timed as such."""
    records = []
    for pose in poses:
        blocked_cell = not planner.cspace.is_free(pose)
        before = planner.expansions
        started = time.perf_counter()
        result = planner.plan_from(pose)
        wall = time.perf_counter() - started
        record = {
            "pose": pose.tolist(),
            "first_call_s": wall,
            "feasible": result.feasible,
            "blocked_cell": blocked_cell,
            "resumed_search": planner.expansions > before,
            "new_expansions": planner.expansions - before,
            "grid": [result.cell_size, result.theta_slices],
            "message": result.message,
        }
        if result.feasible:
            again = []
            for _ in range(repeats):
                started = time.perf_counter()
                planner.plan_from(pose)
                again.append(time.perf_counter() - started)
            record["explored_s"] = statistics.median(again)
            record["length"] = result.length
            record["in_collision"] = checker.path_in_collision(result.path, max_step=MOTION_STEP_M)
            record["problems"] = path_problems(result, pose, scenario)
        records.append(record)
    return records


def bench_ours(scenario: Scenario, repeats: int, replans: int, seed: int) -> dict:
    checker = CollisionChecker.from_scenario(scenario)
    runs, result, planner = time_first_plans(scenario, repeats)
    walls = [r["wall_s"] for r in runs]
    median_run = sorted(runs, key=lambda r: r["wall_s"])[len(runs) // 2]
    out = {
        "feasible": result.feasible,
        "message": result.message,
        "cell_size": result.cell_size,
        "theta_slices": result.theta_slices,
        "plan_repeats": repeats,
        "plan_wall_s": statistics.median(walls),
        "plan_wall_min_s": min(walls),
        "plan_wall_max_s": max(walls),
        # The split of the median run (so that the parts add up to its wall time).
        "build_cspace_s": median_run["build_cspace_s"],
        "search_s": median_run["search_s"],
        "other_s": median_run["wall_s"] - median_run["build_cspace_s"] - median_run["search_s"],
        "levels": median_run["levels"],
        "rotation_weight": result.rotation_weight,
        "expansions": result.expansions,
    }
    if result.feasible:
        out.update(
            length=result.length,
            translation_m=result.translation,
            rotation_rad=result.rotation,
            segments=len(result.segments),
            path_in_collision=checker.path_in_collision(result.path, max_step=MOTION_STEP_M),
            problems=path_problems(result, scenario.start, scenario),
            path=result.path.tolist(),
        )
    rng = np.random.default_rng(seed)
    near, far = sample_replan_poses(
        scenario, checker, result.path if result.feasible else np.zeros((0, 3)), replans, rng
    )
    out["replans"] = {
        "near": time_replans(planner, scenario, checker, near),
        "far": time_replans(planner, scenario, checker, far),
    }
    return out


# ---------------------------------------------------------------------- OMPL


def bench_ompl(scenario: Scenario, runs: int, timeout: float, motion: str) -> dict:
    from ompl import base as ob
    from ompl import geometric as og

    checker = CollisionChecker.from_scenario(scenario)
    weight = scenario.rotation_weight()
    radius = scenario.part.bounding_radius
    counts = {"states": 0, "motions": 0, "motion_states": 0}

    def pose_of(state) -> np.ndarray:
        return np.array([state.getX(), state.getY(), state.getYaw()])

    def state_valid(state) -> bool:
        counts["states"] += 1
        return not bool(checker.in_collision(pose_of(state))[0])

    class BatchedMotionValidator(ob.MotionValidator):
        """Checks a motion's samples (1 mm of part motion apart, end included)
        in one batched call; the start is valid already."""

        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 (OMPL's name)
            a, b = pose_of(s1), pose_of(s2)
            d = b - a
            d[2] = wrap_angle(d[2])
            travel = math.hypot(d[0], d[1]) + radius * abs(d[2])
            n = max(1, math.ceil(travel / MOTION_STEP_M))
            counts["motions"] += 1
            counts["motion_states"] += n
            poses = a + (np.arange(1, n + 1)[:, None] / n) * d
            return not bool(checker.in_collision(poses).any())

    records = []
    for run in range(runs):
        space = ob.SE2StateSpace()
        bounds = ob.RealVectorBounds(2)
        xmin, ymin, xmax, ymax = scenario.bounds
        bounds.setLow(0, xmin)
        bounds.setLow(1, ymin)
        bounds.setHigh(0, xmax)
        bounds.setHigh(1, ymax)
        space.setBounds(bounds)
        space.setSubspaceWeight(1, weight)
        setup = og.SimpleSetup(space)
        setup.setStateValidityChecker(state_valid)
        info = setup.getSpaceInformation()
        validator = None
        if motion == "batched":
            validator = BatchedMotionValidator(info)  # kept alive until the run ends
            info.setMotionValidator(validator)
        else:
            resolution = MOTION_STEP_M * min(1.0, weight / radius)
            info.setStateValidityCheckingResolution(resolution / space.getMaximumExtent())
        setup.setPlanner(og.RRTConnect(info))
        start, goal = space.allocState(), space.allocState()
        for state, pose in ((start, scenario.start), (goal, scenario.goal)):
            state.setX(float(pose[0]))
            state.setY(float(pose[1]))
            state.setYaw(float(wrap_angle(pose[2])))
        setup.setStartAndGoalStates(start, goal)
        setup.setup()
        for key in counts:
            counts[key] = 0
        started = time.perf_counter()
        setup.solve(timeout)
        solve_s = time.perf_counter() - started
        record = {"run": run, "success": bool(setup.haveExactSolutionPath()), "solve_s": solve_s}
        if record["success"]:
            record["raw_states"] = setup.getSolutionPath().getStateCount()
            started = time.perf_counter()
            setup.simplifySolution(timeout)
            record["simplify_s"] = time.perf_counter() - started
            states = np.array([pose_of(s) for s in setup.getSolutionPath().getStates()])
            d = np.diff(states, axis=0)
            dtheta = wrap_angle(d[:, 2])
            record["translation_m"] = float(np.hypot(d[:, 0], d[:, 1]).sum())
            record["rotation_rad"] = float(np.abs(dtheta).sum())
            record["length"] = record["translation_m"] + weight * record["rotation_rad"]
            record["ompl_length"] = setup.getSolutionPath().length()
            unwrapped = states.copy()
            unwrapped[1:, 2] = states[0, 2] + np.cumsum(dtheta)
            record["path_in_collision"] = checker.path_in_collision(unwrapped, MOTION_STEP_M)
            record["path"] = states.tolist()
        record.update(counts)
        records.append(record)
        log(
            f"  OMPL run {run + 1}/{runs}: "
            + (
                f"solved in {solve_s * 1000:.0f} ms, simplified in {record['simplify_s'] * 1000:.0f} ms, "
                f"length {record['length']:.3f}"
                if record["success"]
                else f"no solution within {timeout:g} s"
            )
            + f" ({counts['states']} state checks, {counts['motions']} motions)"
        )
        del validator
    times = [r["solve_s"] if r["success"] else timeout for r in records]
    ok = [r for r in records if r["success"]]
    out = {
        "runs": runs,
        "timeout_s": timeout,
        "motion_validation": motion,
        "success_rate": len(ok) / runs,
        "time_median_s": statistics.median(times),
        "time_q1_s": float(np.percentile(times, 25)),
        "time_q3_s": float(np.percentile(times, 75)),
        "records": records,
    }
    if ok:
        out["simplify_median_s"] = statistics.median(r["simplify_s"] for r in ok)
        out["solve_plus_simplify_median_s"] = statistics.median(
            r["solve_s"] + r["simplify_s"] for r in ok
        )
        out["length_median"] = statistics.median(r["length"] for r in ok)
        out["any_path_in_collision"] = any(r["path_in_collision"] for r in ok)
    return out


# -------------------------------------------------------------------- report


def ms(seconds: float | None) -> str:
    return (
        "-"
        if seconds is None
        else f"{seconds * 1000:.3g}"
        if seconds < 0.01
        else f"{seconds * 1000:.1f}"
    )


def _median_max(values: list[float]) -> dict:
    return {
        "n": len(values),
        "median_s": statistics.median(values) if values else None,
        "max_s": max(values) if values else None,
    }


def replan_stats(records: list[dict]) -> dict:
    """Re-plan times by kind: first calls to an explored cell, first calls
    that resumed the search, explored cells timed again (per-pose median),
    poses whose cell is blocked at this resolution (with the full-plan
    fallback), poses the search from the goal cannot reach."""
    feasible = [r for r in records if r["feasible"] and not r["blocked_cell"]]
    blocked = [r for r in records if r["blocked_cell"]]
    return {
        "first_explored": _median_max(
            [r["first_call_s"] for r in feasible if not r["resumed_search"]]
        ),
        "first_resumed": _median_max([r["first_call_s"] for r in feasible if r["resumed_search"]]),
        "explored": _median_max([r["explored_s"] for r in feasible]),
        "blocked": _median_max([r["first_call_s"] for r in blocked]),
        "blocked_fallback_solved": sum(r["feasible"] for r in blocked),
        "blocked_explored": _median_max([r["explored_s"] for r in blocked if r["feasible"]]),
        "unreachable": sum(1 for r in records if not r["feasible"] and not r["blocked_cell"]),
    }


def summarise(name: str, ours: dict, ompl: dict) -> dict:
    replans = ours["replans"]["near"] + ours["replans"]["far"]
    stats = replan_stats(replans)
    bad_replans = [
        r
        for r in replans
        if (r["feasible"] and (r["in_collision"] or r["problems"]))
        or (not r["feasible"] and r.get("problems"))
    ]
    row = {"scenario": name, "replan": stats, "bad_replans": bad_replans}
    if ours["feasible"]:
        row["time_ratio"] = ours["plan_wall_s"] / ompl["time_median_s"]
        row["length_ratio"] = (
            ours["length"] / ompl["length_median"] if "length_median" in ompl else None
        )
        row["target_time"] = ours["plan_wall_s"] <= ompl["time_median_s"]
        row["target_length"] = (
            ours["length"] <= ompl["length_median"] if "length_median" in ompl else None
        )
        first_calls = [
            r["first_call_s"] for r in replans if r["feasible"] and not r["blocked_cell"]
        ]
        row["target_replan_explored"] = (
            stats["explored"]["median_s"] < REPLAN_TARGET_S if stats["explored"]["n"] else None
        )
        row["target_replan_all"] = max(first_calls) < REPLAN_TARGET_S if first_calls else None
        row["target_infeasible"] = None
    else:
        row["time_ratio"] = ours["plan_wall_s"] / ompl["time_median_s"]
        row["target_infeasible"] = ours["plan_wall_s"] < INFEASIBLE_TARGET_S
    return row


def verdict(flag: bool | None) -> str:
    return "n/a" if flag is None else "met" if flag else "NOT met"


def _cell(stats: dict, kind: str, with_n: bool = True) -> str:
    """``n, median / max`` in ms of one kind of re-plan."""
    if not stats[kind]["n"]:
        return "0" if with_n else "-"
    prefix = f"{stats[kind]['n']}, " if with_n else ""
    return prefix + f"{ms(stats[kind]['median_s'])} / {ms(stats[kind]['max_s'])}"


def code_version() -> str:
    """The commit measured, and whether the planner's files differ from it."""
    import subprocess

    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args],
                cwd=REPO,
                capture_output=True,
                text=True,
                check=True,
                # Never take the index lock: others commit in this repository.
                env={**os.environ, "GIT_OPTIONAL_LOCKS": "0"},
            ).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--", "drake_push/planning", "drake_push/scenario.py")
    return commit + (
        " (planner files modified: " + dirty.replace("\n", "; ") + ")" if dirty else ""
    )


def print_tables(results: list[dict], args: argparse.Namespace) -> None:
    p = print
    p(f"Code: {code_version()}; {os.cpu_count()} CPUs; Python {platform.python_version()}.\n")
    p(
        "## Our planner (first plan: median of "
        f"{args.plan_repeats} fresh plans after one untimed warm-up plan)\n"
    )
    p(
        "| scenario | answered at | first plan ms (min-max) | C-space ms | search ms | other ms "
        "| per level: C-space / search ms | length | transl. m | rot. rad | w m/rad "
        "| path in collision |"
    )
    p("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        o = r["ours"]
        levels = ", ".join(
            f"{lv['cell_size'] * 1000:g}/{lv['theta_slices']}: "
            f"{ms(lv['build_cspace_s'])} / {ms(lv['search_s'])}"
            for lv in o["levels"]
        )
        grid = f"{o['cell_size'] * 1000:g} mm / {o['theta_slices']}" + (
            "" if o["feasible"] else " (no path)"
        )
        p(
            f"| {r['scenario']} | {grid} | {ms(o['plan_wall_s'])} ({ms(o['plan_wall_min_s'])}-"
            f"{ms(o['plan_wall_max_s'])}) | {ms(o['build_cspace_s'])} | {ms(o['search_s'])} | "
            f"{ms(o['other_s'])} | {levels} | "
            + (
                f"{o['length']:.3f} | {o['translation_m']:.3f} | {o['rotation_rad']:.3f} | "
                f"{o['rotation_weight']:.4f} | {o['path_in_collision']} |"
                if o["feasible"]
                else f"- | - | - | {o['rotation_weight']:.4f} | - |"
            )
        )
    p(
        "\n## Re-planning with `plan_from` on the returned planner "
        f"({args.replans} free poses near the path + {args.replans} far from it)\n"
    )
    p(
        "First call: the cell was already explored, or the search had to resume. Explored: "
        "every solved pose timed again once its cell is explored (per-pose median of 5 calls). "
        "Blocked: the pose is collision-free but its cell is blocked at the answering grid's "
        "resolution, so `plan_from` falls back to a finer level (building it on first use); "
        "its first call, and the repeats once explored. Times in ms as median / max.\n"
    )
    p(
        "| scenario | first call, explored: n, med / max | first call, resumed: n, med / max "
        "| explored (median of 5): med / max | blocked at this resolution: n, solved on a finer "
        "level, first call med / max, explored med / max | unreachable | bad paths |"
    )
    p("|---|---|---|---|---|---|---|")
    for r in results:
        s = r["summary"]["replan"]

        blocked = (
            f"{s['blocked']['n']}, {s['blocked_fallback_solved']}, "
            f"{ms(s['blocked']['median_s'])} / {ms(s['blocked']['max_s'])}, "
            f"{ms(s['blocked_explored']['median_s'])} / {ms(s['blocked_explored']['max_s'])}"
            if s["blocked"]["n"]
            else "0"
        )
        p(
            f"| {r['scenario']} | {_cell(s, 'first_explored')} | {_cell(s, 'first_resumed')} | "
            f"{_cell(s, 'explored', False)} | {blocked} | {s['unreachable']} | "
            f"{len(r['summary']['bad_replans'])} |"
        )
    p(
        f"\n## OMPL RRTConnect + simplifySolution ({args.runs} seeded runs, "
        f"{args.timeout:g} s timeout, {args.ompl_motion} motion validation at 1 mm of part motion)\n"
    )
    p(
        "| scenario | runs | success | solve ms: median [IQR] | simplify ms median "
        "| solve+simplify ms median | simplified length median | paths in collision |"
    )
    p("|---|---|---|---|---|---|---|---|")
    for r in results:
        m = r["ompl"]
        p(
            f"| {r['scenario']} | {m['runs']} | {m['success_rate'] * 100:.0f}% | "
            f"{ms(m['time_median_s'])} [{ms(m['time_q1_s'])}-{ms(m['time_q3_s'])}]"
            + (" (all timed out)" if m["success_rate"] == 0 else "")
            + " | "
            + (
                f"{ms(m['simplify_median_s'])} | {ms(m['solve_plus_simplify_median_s'])} | "
                f"{m['length_median']:.3f} | {m['any_path_in_collision']} |"
                if "length_median" in m
                else "- | - | - | - |"
            )
        )
    p("\n## Ratios and targets\n")
    p(
        "| scenario | ours / OMPL time | ours / OMPL length | plan <= OMPL median | "
        "re-plan < 1 ms (explored: median over poses) | re-plan < 1 ms (every first call) | length <= OMPL "
        "| infeasible < 0.5 s |"
    )
    p("|---|---|---|---|---|---|---|---|")
    for r in results:
        s = r["summary"]
        lr = s.get("length_ratio")
        if r["ours"]["feasible"]:
            p(
                f"| {r['scenario']} | {s['time_ratio']:.2f} | "
                + (f"{lr:.3f}" if lr is not None else "-")
                + f" | {verdict(s['target_time'])} | {verdict(s['target_replan_explored'])} | "
                f"{verdict(s['target_replan_all'])} | {verdict(s['target_length'])} | n/a |"
            )
        else:
            p(
                f"| {r['scenario']} | {s['time_ratio']:.3f} (vs OMPL timeout) | - | n/a | n/a | n/a "
                f"| n/a | {verdict(s['target_infeasible'])} ({ms(r['ours']['plan_wall_s'])} ms) |"
            )
    problems = []
    for r in results:
        o = r["ours"]
        if o["feasible"] and (o["path_in_collision"] or o["problems"]):
            problems.append(
                f"{r['scenario']}: first plan: collision={o['path_in_collision']} {o['problems']}"
            )
        for b in r["summary"]["bad_replans"]:
            problems.append(
                f"{r['scenario']}: re-plan from {np.round(b['pose'], 5).tolist()}: "
                f"collision={b.get('in_collision', b.get('fallback_in_collision'))} "
                f"{b.get('problems')}"
            )
        if r["ompl"].get("any_path_in_collision"):
            problems.append(f"{r['scenario']}: an OMPL simplified path collides")
    p("\nProblems found: " + ("none" if not problems else ""))
    for line in problems:
        p(f"- {line}")


def default_scenarios() -> list[Path]:
    return sorted((REPO / "scenarios").glob("*.yaml"))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "scenarios", nargs="*", type=Path, help="scenario YAML files (default: scenarios/*.yaml)"
    )
    parser.add_argument("--runs", type=int, default=10, help="OMPL runs per scenario (default 10)")
    parser.add_argument(
        "--timeout", type=float, default=10.0, help="OMPL per-run timeout, s (default 10)"
    )
    parser.add_argument(
        "--infeasible-runs",
        type=int,
        default=3,
        help="OMPL runs where our planner proves there is no path: each can only time out "
        "(default 3, at most --runs)",
    )
    parser.add_argument(
        "--plan-repeats",
        type=int,
        default=5,
        help="fresh first plans timed per scenario (default 5)",
    )
    parser.add_argument(
        "--replans",
        type=int,
        default=10,
        help="re-plan poses near the path, and as many far (default 10)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of OMPL's RNG and of the pose sampler"
    )
    parser.add_argument(
        "--ompl-motion",
        choices=("batched", "discrete"),
        default="batched",
        help="OMPL motion validation: one batched check per motion (default) or OMPL's "
        "DiscreteMotionValidator, one Python call per state",
    )
    parser.add_argument("--json", type=Path, help="write every measurement here")
    args = parser.parse_args(argv)

    from ompl import util as ou

    ou.setLogLevel(ou.LOG_WARN)
    ou.RNG.setSeed(args.seed + 1)  # OMPL rejects seed 0; set once, before any planner exists

    paths = args.scenarios or default_scenarios()
    scenarios = [load_scenario(p) for p in paths]
    started = time.perf_counter()
    plan(scenarios[0])
    log(
        f"warm-up (untimed): one plan of {scenarios[0].name} in "
        f"{time.perf_counter() - started:.2f} s (numba compile / cache load)"
    )
    results = []
    for index, scenario in enumerate(scenarios):
        log(f"{scenario.name}: our planner")
        ours = bench_ours(scenario, args.plan_repeats, args.replans, args.seed + index)
        log(
            f"  first plan {ours['plan_wall_s'] * 1000:.1f} ms (median of {args.plan_repeats}): "
            f"{ours['message']}"
        )
        runs = args.runs if ours["feasible"] else min(args.runs, args.infeasible_runs)
        log(f"{scenario.name}: OMPL RRTConnect, {runs} runs")
        ompl = bench_ompl(scenario, runs, args.timeout, args.ompl_motion)
        result = {
            "scenario": scenario.name,
            "source": str(scenario.source),
            "ours": ours,
            "ompl": ompl,
        }
        result["summary"] = summarise(scenario.name, ours, ompl)
        results.append(result)
    print_tables(results, args)
    if args.json:
        args.json.write_text(
            json.dumps(
                {
                    "command": " ".join(sys.argv),
                    "code": code_version(),
                    "machine": {
                        "python": platform.python_version(),
                        "platform": platform.platform(),
                    },
                    "args": {k: str(v) for k, v in vars(args).items()},
                    "results": results,
                },
                indent=1,
                default=lambda x: (
                    x.tolist()
                    if isinstance(x, np.ndarray)
                    else bool(x)
                    if isinstance(x, np.bool_)
                    else float(x)
                ),
            )
        )
        log(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
