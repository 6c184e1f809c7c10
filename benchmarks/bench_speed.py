"""Episodes side by side with a baseline commit: whole ``drake-push``
processes, this tree against another checkout, in one run (issue 10).

Every figure is the wall time of a whole process (``python -m
drake_push.cli ...`` with ``PYTHONPATH`` set to the tree), so imports, the
first plan, the learned table and the rule learning all count, as a user
running ``drake-push run`` pays them. Baseline and new runs alternate, job by
job, so both see the same machine; ratios are baseline / new.

Parts (``--parts``):

* ``start``: ``drake-push plan l_shape_free_a`` (the fast start).
* ``free``: ``drake-push run l_shape_free_a`` (learned controller), seeds
  ``0 .. --seeds - 1``, one process at a time: wall time, simulated time,
  simulated time per push.
* ``ablation``: the same free episodes with this tree's changes turned off
  (or the optional ones on) one by one through scenario keys:
  ``physics.foot_contact`` (hydroelastic, the old feet),
  ``physics.plant.time_step`` (5 ms, the old default), both,
  ``pusher.approach_speed`` (off by default) and ``run.skip_transit``.
* ``context``: ``--controller context`` on contact tasks, one process at a
  time. First with an empty rule file (``--rules`` naming a file that does
  not exist: both trees learn every rule); then, for seed 1, both trees are
  given the *same* rule file, the one the baseline's seed-0 run left
  behind. Last, this tree's default (no ``--rules``): the user cache, empty,
  then filled by the seed-0 run, for seed 1.
* ``quality``: success, pushes and final error over ``--seeds`` seeds per
  scenario and controller, both trees, ``--workers`` processes at once
  (times there are with every worker busy).

Usage:
    python benchmarks/bench_speed.py [--baseline-commit 9415d43] [--baseline DIR]
        [--parts start,free,ablation,context,quality] [--seeds 5] [--workers 2]
        [--context-tasks wall_slide,gap_turn] [--json OUT]

The baseline checkout is made with ``git worktree add`` in a temporary
folder unless ``--baseline`` names one. Progress goes to stderr, the tables
(Markdown) to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from common import ROOT, load, log, variant_file

QUALITY = (
    ("l_shape_free_a", "learned"),
    ("l_shape_free_b", "learned"),
    ("l_shape_free_a", "handcoded"),
    ("wall_slide", "context"),
    ("gap_turn", "context"),
    ("corner_trap", "context"),
    ("peg_in_hole_seated", "context"),
    ("wall_slide", "learned"),
)


def baseline_tree(commit: str, given: str | None) -> Path:
    if given:
        return Path(given).resolve()
    folder = Path(tempfile.gettempdir()) / f"drake_push_base_{commit}"
    if not folder.exists():
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(folder), commit],
            check=True,
            capture_output=True,
        )
    return folder


def run(tree: Path, args: list[str], env: dict | None = None) -> tuple[float, int, str]:
    """Runs ``drake-push ARGS`` from ``tree``: wall time, exit code, stderr."""
    environment = dict(os.environ, PYTHONPATH=str(tree), **(env or {}))
    global LAST_CPU_S
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "drake_push.cli", *args],
        cwd=tree,
        env=environment,
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # The process's CPU time: on a loaded machine, the figure that wall
    # time is not (it counts only this process's own work).
    LAST_CPU_S = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, done.returncode, done.stderr


#: CPU time (user + system) of the last process :func:`run` waited for.
LAST_CPU_S = 0.0


def episode(tree: Path, scenario: str, controller: str, seed: int, work: Path,
            extra: list[str] = (), env: dict | None = None) -> dict:  # fmt: skip
    """One ``drake-push run`` process; its JSON plus the process wall time."""
    out = work / f"{tree.name}_{Path(scenario).stem}_{controller}_{seed}_{time.time_ns()}.json"
    wall, code, err = run(
        tree,
        ["run", str(scenario), "--controller", controller, "--seed", str(seed), "--json",
         str(out), "--quiet", *extra],
        env,
    )  # fmt: skip
    if code not in (0, 1) or not out.exists():
        return {"error": err.strip().splitlines()[-1] if err.strip() else f"exit {code}",
                "process_wall_s": wall}  # fmt: skip
    result = json.loads(out.read_text())
    out.unlink()
    result.pop("trajectory", None)
    result["process_wall_s"] = wall
    result["process_cpu_s"] = LAST_CPU_S
    return result


def warm(tree: Path, scenarios: list[str]) -> None:
    """Compiles and caches what a first run would, so that every figure is
    of a warm install: numba's kernels and the ahead-of-time planner module,
    and (this tree) the learned tables of each part in the user cache."""
    run(tree, ["plan", "l_shape_free_a", "--quiet"])
    run(tree, ["plan", "l_shape_free_a", "--quiet"])
    for scenario in scenarios:
        run(tree, ["run", scenario, "--max-pushes", "1", "--quiet"])


def med(values, fmt="{:.2f}") -> str:
    values = [v for v in values if v is not None]
    return fmt.format(float(np.median(values))) if values else "-"


def part_start(base: Path, new: Path, repeats: int = 7) -> dict:
    times = {"baseline": [], "new": []}
    for _ in range(repeats):
        for name, tree in (("baseline", base), ("new", new)):
            wall, code, _ = run(tree, ["plan", "l_shape_free_a", "--quiet"])
            assert code == 0
            times[name].append(wall)
    b, n = np.median(times["baseline"]), np.median(times["new"])
    print(f"\n### Fast start: `drake-push plan l_shape_free_a` ({load()})\n")
    print("| tree | median process wall s | min | max |\n| --- | --- | --- | --- |")
    for name, values in times.items():
        print(f"| {name} | {np.median(values):.3f} | {min(values):.3f} | {max(values):.3f} |")
    print(f"\nratio baseline / new: **{b / n:.2f}x**; target: new <= 0.5 s")
    return times


def episode_row(label: str, rows: list[dict]) -> str:
    ok = [r for r in rows if "error" not in r]
    return (
        f"| {label} | {sum(r['success'] for r in ok)}/{len(rows)} | "
        f"{med([r['pushes'] for r in ok], '{:.0f}')} | "
        f"{med([r['final_error']['position'] * 1000 for r in ok], '{:.1f}')} | "
        f"{med([r['sim_time_s'] for r in ok], '{:.1f}')} | "
        f"{med([r['sim_time_s'] / max(r['pushes'], 1) for r in ok])} | "
        f"{med([r.get('skipped_time_s', 0.0) for r in ok], '{:.1f}')} | "
        f"{med([r['process_wall_s'] for r in rows], '{:.1f}')} | "
        f"{med([r['process_cpu_s'] for r in ok if 'process_cpu_s' in r], '{:.1f}')} |"
    )


EPISODE_HEADER = (
    "| run | success | pushes (median) | final error mm (median) | simulated s (median) | "
    "simulated s per push (median) | skipped s (median) | process wall s (median) | "
    "process CPU s (median) |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


def part_free(base: Path, new: Path, seeds: int, work: Path) -> dict:
    rows = {"baseline": [], "new": []}
    for seed in range(seeds):
        for name, tree in (("baseline", base), ("new", new)):
            rows[name].append(episode(tree, "l_shape_free_a", "learned", seed, work))
            r = rows[name][-1]
            log(f"free seed {seed} {name}: {r.get('process_wall_s', 0):.1f} s, "
                f"{r.get('pushes')} pushes, {r.get('stop_reason', r.get('error'))}")  # fmt: skip
    print(f"\n### Free-space L episode, whole processes, one at a time ({load()})\n")
    print(EPISODE_HEADER)
    for name, values in rows.items():
        print(episode_row(f"{name}", values))
    ratios = [
        b["process_wall_s"] / n["process_wall_s"] for b, n in zip(rows["baseline"], rows["new"])
    ]
    per_push = [
        (b["sim_time_s"] / b["pushes"], n["sim_time_s"] / n["pushes"])
        for b, n in zip(rows["baseline"], rows["new"])
        if "error" not in b and "error" not in n
    ]
    print(f"\nwall ratio baseline / new per seed: {', '.join(f'{r:.2f}' for r in ratios)} "
          f"(median **{np.median(ratios):.2f}x**; target 5x)")  # fmt: skip
    cpu = [b["process_cpu_s"] / n["process_cpu_s"] for b, n in zip(rows["baseline"], rows["new"])
           if b.get("process_cpu_s") and n.get("process_cpu_s")]  # fmt: skip
    if cpu:
        print(f"CPU ratio baseline / new per seed: {', '.join(f'{r:.2f}' for r in cpu)} "
              f"(median **{np.median(cpu):.2f}x**)")  # fmt: skip
    if per_push:
        print(f"simulated s per push: baseline {np.median([p[0] for p in per_push]):.2f}, "
              f"new {np.median([p[1] for p in per_push]):.2f}")  # fmt: skip
    return rows


def part_ablation(base: Path, new: Path, seeds: int, work: Path) -> dict:
    hydro_5 = {"physics.foot_contact": "hydroelastic", "physics.plant.time_step": 0.005}
    variants = {
        "new, as is (point feet, 10 ms)": {},
        "new, hydroelastic feet, 5 ms (the old world)": hydro_5,
        "new, hydroelastic feet, 10 ms": {"physics.foot_contact": "hydroelastic"},
        "new, point feet, 5 ms": {"physics.plant.time_step": 0.005},
        "new, closing in at 0.15 m/s": {"pusher.approach_speed": 0.15},
        "new, no skipping (low transits)": {"run.skip_transit": False},
    }  # fmt: skip
    rows = {"baseline": [], **{k: [] for k in variants}}
    for seed in range(seeds):
        rows["baseline"].append(episode(base, "l_shape_free_a", "learned", seed, work))
        for label, changes in variants.items():
            path = variant_file("l_shape_free_a", work, changes)
            rows[label].append(episode(new, path, "learned", seed, work))
        log(f"ablation seed {seed} done")
    print(f"\n### Ablation: free-space L episode, whole processes ({load()})\n")
    print(EPISODE_HEADER)
    for label, values in rows.items():
        print(episode_row(label, values))
    return rows


def part_context(base: Path, new: Path, tasks: list[str], work: Path) -> dict:
    out: dict = {}
    for task in tasks:
        rows: dict[str, dict] = {}
        files = {}
        for name, tree in (("baseline", base), ("new", new)):
            files[name] = work / f"{name}_{task}_rules.npz"
            files[name].unlink(missing_ok=True)
            rows[f"{name}, empty rule file, seed 0"] = episode(
                tree, task, "context", 0, work, ["--rules", str(files[name])]
            )
            log(
                f"{task} {name} empty: {rows[f'{name}, empty rule file, seed 0']['process_wall_s']:.1f} s"
            )
        for name, tree in (("baseline", base), ("new", new)):
            given = work / f"{name}_{task}_given.npz"
            if files["baseline"].exists():
                shutil.copy(files["baseline"], given)
            rows[f"{name}, given the baseline's seed-0 file, seed 1"] = episode(
                tree, task, "context", 1, work, ["--rules", str(given)]
            )
        cache = work / f"cache_{task}"
        shutil.rmtree(cache, ignore_errors=True)
        env = {"DRAKE_PUSH_CACHE_DIR": str(cache)}
        rows["new, default cache, empty, seed 0"] = episode(new, task, "context", 0, work, env=env)
        rows["new, default cache, after seed 0, seed 1"] = episode(
            new, task, "context", 1, work, env=env
        )
        out[task] = rows
        print(f"\n### Context controller on `{task}`, whole processes, one at a time ({load()})\n")
        print("| run | result | pushes | rules known at start | rules learnt | trials | "
              "learning s | simulated s | process wall s |\n"
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |")  # fmt: skip
        for label, r in rows.items():
            if "error" in r:
                print(f"| {label} | error: {r['error']} | | | | | | | {r['process_wall_s']:.1f} |")
                continue
            c = r.get("context_rules", {})
            print(f"| {label} | {r['stop_reason']} | {r['pushes']} | {c.get('known_at_start', '-')} | "
                  f"{c.get('learnt', '-')} | {c.get('trials', '-')} | {c.get('learning_time_s', 0):.1f} | "
                  f"{r['sim_time_s']:.1f} | {r['process_wall_s']:.1f} |")  # fmt: skip
        given = "given the baseline's seed-0 file, seed 1"
        empty = (
            rows["baseline, empty rule file, seed 0"]["process_wall_s"]
            / rows["new, empty rule file, seed 0"]["process_wall_s"]
        )
        carried = (
            rows[f"baseline, {given}"]["process_wall_s"] / rows[f"new, {given}"]["process_wall_s"]
        )
        print(f"\nempty file: baseline / new **{empty:.2f}x** (target 3x); "
              f"given the file: baseline / new **{carried:.2f}x** (target 10x)")  # fmt: skip
    return out


def part_quality(base: Path, new: Path, seeds: int, workers: int, work: Path) -> dict:
    jobs = []
    for scenario, controller in QUALITY:
        for seed in range(seeds):
            for name, tree in (("baseline", base), ("new", new)):
                jobs.append((name, tree, scenario, controller, seed))
    log(f"quality: {len(jobs)} episodes on {workers} workers")
    done = [0]

    def one(job):
        name, tree, scenario, controller, seed = job
        extra = []
        if controller == "context":  # an empty library for both (no cache for the new tree)
            extra = ["--rules", str(work / f"q_{name}_{scenario}_{seed}.npz")]
        result = episode(tree, scenario, controller, seed, work, extra)
        done[0] += 1
        log(f"quality {done[0]}/{len(jobs)}: {name} {scenario} {controller} {seed}: "
            f"{result.get('stop_reason', result.get('error'))}")  # fmt: skip
        return job, result

    with ThreadPoolExecutor(workers) as pool:
        results = list(pool.map(one, jobs))
    table: dict = {}
    for (name, _, scenario, controller, _), result in results:
        table.setdefault((scenario, controller), {}).setdefault(name, []).append(result)
    print(
        f"\n### Quality: {seeds} seeds per scenario and controller, {workers} at once ({load()})\n"
    )
    print("| scenario | controller | tree | success | pushes (median of successes) | mean final error mm | "
          "simulated s (median) | process wall s (median, workers busy) |\n"
          "| --- | --- | --- | --- | --- | --- | --- | --- |")  # fmt: skip
    for (scenario, controller), by_tree in table.items():
        for name in ("baseline", "new"):
            rows = by_tree[name]
            ok = [r for r in rows if "error" not in r]
            wins = [r for r in ok if r["success"]]
            errors = [r["final_error"]["position"] * 1000 for r in ok]
            print(f"| {scenario} | {controller} | {name} | {len(wins)}/{len(rows)} | "
                  f"{med([r['pushes'] for r in wins], '{:.0f}')} | "
                  f"{np.mean(errors) if errors else float('nan'):.1f} | "
                  f"{med([r['sim_time_s'] for r in ok], '{:.1f}')} | "
                  f"{med([r['process_wall_s'] for r in rows], '{:.1f}')} |")  # fmt: skip
    return {f"{s}/{c}": v for (s, c), v in table.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-commit", default="9415d43")
    parser.add_argument("--baseline", help="a checkout of the baseline (default: a git worktree)")
    parser.add_argument("--parts", default="start,free,ablation,context,quality")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--speed-seeds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--context-tasks", default="wall_slide,gap_turn")
    parser.add_argument("--json")
    args = parser.parse_args()
    base = baseline_tree(args.baseline_commit, args.baseline)
    new = ROOT
    parts = args.parts.split(",")
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()  # fmt: skip
    print(f"## Side by side: baseline {args.baseline_commit} ({base}) and this tree ({commit})")
    log("warming both trees")
    scenarios = sorted(
        ({s for s, _ in QUALITY} if "quality" in parts else set())
        | (set(args.context_tasks.split(",")) if "context" in parts else set())
        | {"l_shape_free_a"}
    )  # what the parts asked for run warm
    warm(base, scenarios)
    warm(new, scenarios)
    results: dict = {}
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        if "start" in parts:
            results["start"] = part_start(base, new)
        if "free" in parts:
            results["free"] = part_free(base, new, args.speed_seeds, work)
        if "ablation" in parts:
            results["ablation"] = part_ablation(base, new, args.speed_seeds, work)
        if "context" in parts:
            results["context"] = part_context(base, new, args.context_tasks.split(","), work)
        if "quality" in parts:
            results["quality"] = part_quality(base, new, args.seeds, args.workers, work)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
