"""Benchmark of the local-context method on contact-rich tasks.

Prints, as Markdown (``--parts`` picks some):

* ``table``: the five contact tasks (``wall_slide``, ``gap_turn``,
  ``peg_in_hole`` (goal 5 mm short of the slot's bottom),
  ``peg_in_hole_seated`` (goal on it), ``corner_trap``) at the paper's noise (1 cm position
  sensing, +/-10 deg push direction), for the controllers ``handcoded``,
  ``geometric``, ``learned`` and ``context`` over seeds ``0 .. --seeds - 1``,
  every context episode starting with an empty rule library. Per task and
  controller: successes, median pushes of the successes, limit cycles,
  chatter, traps met and escaped, blocked pushes, stop reasons; for the
  context controller also the contexts met, rules learnt, trials and the
  wall time spent learning. The paper's claim to test: only the context
  controller solves the contact tasks, without significant limit cycling
  or chatter, and it needs about 2^n (n = 3) rules rather than 2^(2n).
* ``neighbourhoods``: the context controller with the ``orthogonal`` (6),
  ``deep`` (12) and ``full`` (26) neighbourhoods on ``peg_in_hole_seated``
  and ``corner_trap``: do richer contexts help, and what do they cost in rules?
* ``variants`` (only when asked for): the context controller with four
  orientation sectors (a rule per code and quarter turn), and with a 5 mm /
  64-slice context grid, against the defaults, on ``gap_turn``,
  ``peg_in_hole_seated`` and ``corner_trap``.
* ``replan``: the context controller with ``planner.replan: tube`` (re-plan
  when the estimate leaves a 3 cm tube, the default) and ``continual``
  (re-plan from the estimate at every planner update) on the five tasks.
* ``library``: rules carried from task to task. ``wall_slide`` then
  ``gap_turn`` (the same 10 cm x 5 cm block) with the library of the first
  run passed to the second, against the second from an empty library: rules
  learnt, learning time, and whether the carried rules were used.

Episodes run in ``--workers`` spawned processes
(:func:`drake_push.sim.episode.run_episodes`); wall times are with every
worker busy. The load average is printed with each part.

Usage:
    python benchmarks/bench_context.py [--seeds 5] [--workers 2]
        [--parts table,neighbourhoods,replan,library] [--neighbourhood-seeds 3] [--json OUT]

Progress goes to stderr; the tables go to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

from common import load, load_variant, log, scenario_path, variant_file
from common import median as _median

from drake_push.registry import CONTROLLER_NAMES
from drake_push.scenario import REPLAN_MODES

TASKS = ("wall_slide", "gap_turn", "peg_in_hole", "peg_in_hole_seated", "corner_trap")
CONTROLLERS = CONTROLLER_NAMES


#: The tables' medians: counts and seconds, to the unit.
median = partial(_median, fmt="{:.0f}")


def summarise(rows: list[dict]) -> dict:
    ok = [r for r in rows if "error" not in r]
    wins = [r for r in ok if r["success"]]
    reasons: dict[str, int] = {}
    for r in ok:
        reasons[r["stop_reason"]] = reasons.get(r["stop_reason"], 0) + 1
    rules = [r["context_rules"] for r in ok if r.get("context_rules")]
    return {
        "episodes": len(rows),
        "errors": len(rows) - len(ok),
        "successes": len(wins),
        "pushes": [r["pushes"] for r in wins],
        "limit_cycles": sum(r["limit_cycles"] for r in ok),
        "chatter": sum(r["chatter_pushes"] for r in ok),
        "traps_met": sum(r["traps_met"] for r in ok),
        "traps_escaped": sum(r["traps_escaped"] for r in ok),
        "blocked": sum(r["blocked_pushes"] for r in ok),
        "all_pushes": sum(r["pushes"] for r in ok),
        "reasons": reasons,
        "contexts_met": [len(r["contexts_met"]) for r in ok],
        "rules_learnt": [c["learnt"] for c in rules],
        "trials": [c["trials"] for c in rules],
        "learning_s": [c["learning_time_s"] for c in rules],
        "wall_s": [r["wall_time_s"] for r in ok],
    }


def print_table(title: str, groups: dict[tuple[str, str], list[dict]], seeds: int) -> dict:
    print(f"\n### {title}\n")
    print(
        "| task | controller | success | median pushes | limit cycles | chatter pushes | "
        "traps met / escaped | blocked pushes | contexts met | rules learnt | learning s "
        "| wall s | stop reasons |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    out = {}
    for (task, name), rows in groups.items():
        s = summarise(rows)
        out[f"{task}/{name}"] = s
        context = bool(s["rules_learnt"])
        print(
            f"| {task} | {name} | {s['successes']}/{s['episodes']} | {median(s['pushes'])} | "
            f"{s['limit_cycles']} | {s['chatter']} | {s['traps_met']} / {s['traps_escaped']} | "
            f"{s['blocked']} of {s['all_pushes']} | {median(s['contexts_met'])} | "
            + (f"{median(s['rules_learnt'])} ({min(s['rules_learnt'])}-{max(s['rules_learnt'])}) | "
               f"{median(s['learning_s'])} | " if context else "- | - | ")
            + f"{median(s['wall_s'])} | "
            + ", ".join(f"{k} {v}" for k, v in sorted(s["reasons"].items()))
            + (f", errors {s['errors']}" if s["errors"] else "")
            + " |"
        )  # fmt: skip
    return out


def bench_table(seeds: int, workers: int) -> dict:
    from drake_push.sim.episode import run_episodes

    log(f"table: {len(TASKS)} tasks x {len(CONTROLLERS)} controllers x {seeds} seeds; {load()}")
    jobs = [(scenario_path(t), c, s) for t in TASKS for c in CONTROLLERS for s in range(seeds)]
    started = time.perf_counter()
    results = run_episodes(jobs, workers)
    log(f"table: {len(jobs)} episodes in {time.perf_counter() - started:.0f} s; {load()}")
    groups: dict[tuple[str, str], list[dict]] = {}
    for (path, name, _), result in zip(jobs, results):
        groups.setdefault((Path(path).stem, name), []).append(result)
    return print_table(
        f"Contact tasks, {seeds} seeds, paper's noise (1 cm sensing, +/-10 deg pushes)",
        groups, seeds,
    )  # fmt: skip


def bench_neighbourhoods(seeds: int, workers: int) -> dict:
    from drake_push.sim.episode import run_episodes

    tasks = ("peg_in_hole_seated", "corner_trap")
    kinds = ("orthogonal", "deep", "full")
    log(f"neighbourhoods: {len(tasks)} tasks x {len(kinds)} x {seeds} seeds; {load()}")
    with tempfile.TemporaryDirectory() as folder:
        jobs, labels = [], []
        for kind in kinds:
            for task in tasks:
                path = variant_file(task, Path(folder), {"context.neighbourhood": kind})
                for seed in range(seeds):
                    jobs.append((path, "context", seed))
                    labels.append((task, f"context, {kind}"))
        results = run_episodes(jobs, workers)
    groups: dict[tuple[str, str], list[dict]] = {}
    for label, result in zip(labels, results):
        groups.setdefault(label, []).append(result)
    return print_table(f"Neighbourhoods, {seeds} seeds", dict(sorted(groups.items())), seeds)


def bench_variants(seeds: int, workers: int) -> dict:
    from drake_push.sim.episode import run_episodes

    tasks = ("gap_turn", "peg_in_hole_seated", "corner_trap")
    variants = {
        "default (1 cm, 32 slices, 1 sector)": {},
        "4 orientation sectors": {"context.orientation_sectors": 4},
        "5 mm / 64-slice context grid": {"context.cell_size": 0.005, "context.theta_slices": 64},
    }
    log(f"variants: {len(tasks)} tasks x {len(variants)} x {seeds} seeds; {load()}")
    with tempfile.TemporaryDirectory() as folder:
        jobs, labels = [], []
        for label, settings in variants.items():
            for task in tasks:
                path = variant_file(task, Path(folder), settings)
                for seed in range(seeds):
                    jobs.append((path, "context", seed))
                    labels.append((task, f"context, {label}"))
        results = run_episodes(jobs, workers)
    groups: dict[tuple[str, str], list[dict]] = {}
    for label, result in zip(labels, results):
        groups.setdefault(label, []).append(result)
    return print_table(f"Orientation sectors and context grid, {seeds} seeds", groups, seeds)


def bench_replan(seeds: int, workers: int) -> dict:
    from drake_push.sim.episode import run_episodes

    log(f"replan: {len(TASKS)} tasks x tube/continual x {seeds} seeds; {load()}")
    with tempfile.TemporaryDirectory() as folder:
        jobs, labels = [], []
        for mode in REPLAN_MODES:
            for task in TASKS:
                path = variant_file(task, Path(folder), {"planner.replan": mode})
                for seed in range(seeds):
                    jobs.append((path, "context", seed))
                    labels.append((task, f"context, {mode}"))
        results = run_episodes(jobs, workers)
    groups: dict[tuple[str, str], list[dict]] = {}
    for label, result in zip(labels, results):
        groups.setdefault(label, []).append(result)
    return print_table(
        f"Re-planning: tube vs continual, {seeds} seeds", dict(sorted(groups.items())), seeds
    )


def bench_library(seed: int) -> dict:
    from drake_push.sim.episode import run_episode

    log(f"library: wall_slide then gap_turn, seed {seed}; {load()}")
    first = run_episode(load_variant("wall_slide"), "context", seed)
    gap = load_variant("gap_turn")
    carried = run_episode(gap, "context", seed, library=first.rule_library)
    fresh = run_episode(gap, "context", seed)
    known = {str(r.key) for r in first.rule_library.rules}
    used = sum(n for rule, n in carried.context_rules["pushes_per_rule"].items() if rule in known)
    print("\n### Rules carried from task to task (same part)\n")
    print(
        "| run | success | pushes | rules at start | rules learnt | learning s | pushes by carried rules |"
    )
    print("|---|---|---|---|---|---|---|")
    rows = {}
    for label, r, carried_pushes in (
        ("wall_slide, empty library", first, "-"),
        ("gap_turn, wall_slide's library", carried, used),
        ("gap_turn, empty library", fresh, "-"),
    ):
        c = r.context_rules
        print(
            f"| {label} | {r.success} | {r.pushes} | {c['known_at_start']} | {c['learnt']} | "
            f"{c['learning_time_s']:.0f} | {carried_pushes} |"
        )
        rows[label] = {**c, "success": r.success, "pushes": r.pushes}
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--parts", default="table,neighbourhoods,replan,library")
    parser.add_argument("--neighbourhood-seeds", type=int, default=3)
    parser.add_argument("--json", help="write the figures as JSON here")
    args = parser.parse_args()
    parts = args.parts.split(",")
    from importlib.metadata import version

    print(f"## Local context benchmark\n\ndrake {version('drake')}, "
          f"{load()}, command: `python benchmarks/bench_context.py "
          f"{' '.join(sys.argv[1:])}`")  # fmt: skip
    figures = {}
    if "table" in parts:
        figures["table"] = bench_table(args.seeds, args.workers)
    if "neighbourhoods" in parts:
        figures["neighbourhoods"] = bench_neighbourhoods(args.neighbourhood_seeds, args.workers)
    if "variants" in parts:
        figures["variants"] = bench_variants(args.neighbourhood_seeds, args.workers)
    if "replan" in parts:
        figures["replan"] = bench_replan(args.neighbourhood_seeds, args.workers)
    if "library" in parts:
        figures["library"] = bench_library(0)
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1, default=str))


if __name__ == "__main__":
    main()
