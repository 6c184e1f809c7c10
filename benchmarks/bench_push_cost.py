"""Worker time per push, and quality, on suite tasks: this tree against a
baseline checkout, side by side in one run.

Two long-lived worker processes, one per tree (``PYTHONPATH`` set to it),
run the same episodes in the same order, at the same time, so that both see
the same machine: each episode is ``run_episode`` in the worker (the
diagram built every time, as a sweep's worker does; imports and the
planner's compiled kernels are paid once per process, as on a sweep's
worker). The context controller's rules are carried along each part's
tasks (its chain), as ``drake-push bench`` carries them.

Per tree and controller it prints the worker time (the episodes' wall
time, the sweep's measure) and CPU time per push with the context rules'
learning left out, the learning per rule and per trial, and the quality:
success, pushes, final errors. Per pair of episodes (same task, controller
and seed), an exact McNemar test on success.

Usage:
    git worktree add /tmp/base24 8c45f01
    python benchmarks/bench_push_cost.py --baseline /tmp/base24
        [--parts l,rect1,tri2,pusht] [--classes CLASS,...] [--controllers ...]
        [--assign round_robin|all] [--seeds 1] [--json OUT] [--stream OUT.jsonl]
        [--from-json SAVED]  (SAVED: a --json file, or a --stream file, whole or cut short)

``--assign round_robin`` (the default) gives each task one controller in
turn, so every controller runs on a quarter of the tasks; ``all`` runs
every controller on every task. Progress goes to stderr, the tables
(Markdown) to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from common import ROOT, load, log

PARTS = ("l", "rect1", "tri2", "pusht")
CLASSES = (
    "clutter_sparse", "corner_seat", "corridor_turns", "free_long", "free_turn_half",
    "gap_turn", "peg_slot", "trap_corner", "wall_slide", "gap_rotation",
)  # fmt: skip
CONTROLLERS = ("handcoded", "geometric", "learned", "context")

#: The worker: reads a job per line, runs it, writes its record per line.
WORKER = r"""
import json, sys, time
from drake_push import load_scenario
from drake_push.sim.episode import run_episode
from drake_push.sim.diagram import make_diagram
libraries, warm = {}, set()
for line in sys.stdin:
    job = json.loads(line)
    scenario = load_scenario(job["path"])
    if job["part"] not in warm:
        # Untimed: the part's free-space table (cached on disk, as a sweep's
        # later episodes find it) and, the first time, the compiled kernels.
        make_diagram(scenario, None, controller="learned", seed=0).release()
        warm.add(job["part"])
    chain = (job["part"], job["seed"])
    library = libraries.get(chain) if job["controller"] == "context" else None
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        result = run_episode(scenario, job["controller"], job["seed"], library=library)
        error = ""
    except Exception as exc:  # reported, not raised: the other tree goes on
        result, error = None, f"{type(exc).__name__}: {exc}"[:300]
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    record = dict(job, wall_s=wall, cpu_s=cpu, error=error)
    if result is not None:
        if job["controller"] == "context" and result.rule_library is not None:
            libraries[chain] = result.rule_library
        rules = result.context_rules or {}
        record.update(
            success=bool(result.success), stop_reason=result.stop_reason,
            pushes=int(result.pushes), sim_time_s=float(result.sim_time_s),
            final_error=result.final_error, learning_s=float(rules.get("learning_time_s") or 0.0),
            trials=int(rules.get("trials") or 0), learnt=int(rules.get("learnt") or 0),
            build_s=float(result.build_time_s),
        )
    print(json.dumps(record), flush=True)
"""


def jobs(parts, classes, controllers, seeds: int, assign: str) -> list[dict]:
    out = []
    suite = ROOT / "scenarios" / "suite"
    for seed in range(seeds):
        k = 0
        for part in parts:
            for name in classes:
                path = suite / f"{name}__{part}.yaml"
                if not path.exists():
                    raise SystemExit(f"no suite task {path.name}")
                chosen = controllers if assign == "all" else (controllers[k % len(controllers)],)
                k += 1
                for controller in chosen:
                    out.append({"task": path.stem, "path": str(path), "part": part,
                                "controller": controller, "seed": seed})  # fmt: skip
    return out


def run_tree(tree: Path, todo: list[dict], label: str, out: list, cache: Path,
             stream: Path | None = None) -> None:  # fmt: skip
    # A cache of its own: the trees' tables and rules never mix.
    env = dict(os.environ, PYTHONPATH=str(tree), DRAKE_PUSH_CACHE_DIR=str(cache / label))
    env.pop("DRAKE_PUSH_TRIAL_WORKERS", None)
    worker = subprocess.Popen([sys.executable, "-c", WORKER], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, env=env, cwd=tree)  # fmt: skip
    for i, job in enumerate(todo):
        worker.stdin.write(json.dumps(job) + "\n")
        worker.stdin.flush()
        line = worker.stdout.readline()
        if not line:
            raise RuntimeError(f"{label}: the worker died at {job['task']} {job['controller']}")
        record = json.loads(line)
        out.append(record)
        if stream is not None:  # each record as it comes: a cut-short run keeps what it made
            with _STREAM_LOCK, stream.open("a") as handle:
                handle.write(json.dumps({"tree": label, **record}) + "\n")
        log(f"{label} {i + 1}/{len(todo)} {job['task']} {job['controller']}: "
            f"{record.get('pushes', '-')} pushes, {record['wall_s']:.1f} s"
            + (f" ERROR {record['error']}" if record["error"] else ""))  # fmt: skip
    worker.stdin.close()
    worker.wait()


_STREAM_LOCK = threading.Lock()


def read_records(path: Path) -> dict[str, list[dict]]:
    """A saved run: the ``--json`` file, or the ``--stream`` file of one,
    whole or cut short."""
    if path.suffix == ".jsonl":
        records: dict[str, list[dict]] = {"baseline": [], "new": []}
        for line in path.read_text().splitlines():
            if line.strip():
                record = json.loads(line)
                records[record.pop("tree")].append(record)
        return records
    return json.loads(path.read_text())


def mcnemar(b: int, c: int) -> float:
    """Exact two-sided McNemar p-value for ``b`` and ``c`` discordant pairs."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def summarise(records: dict[str, list[dict]]) -> None:
    # Only the episodes both trees ran (all of them, unless the run was cut short).
    key = lambda r: (r["task"], r["controller"], r["seed"])  # noqa: E731
    both = {key(r) for r in records["baseline"]} & {key(r) for r in records["new"]}
    base = [r for r in records["baseline"] if key(r) in both]
    new = [r for r in records["new"] if key(r) in both]
    print(f"{len(both)} episodes run by both trees.")
    controllers = [c for c in CONTROLLERS if any(r["controller"] == c for r in base)]
    print("\n## Worker time per push, trials aside (both trees at once, same episodes)\n")
    print("(Learning is timed by the wall clock, so CPU per push is given only where "
          "nothing was learnt; a trial's CPU is estimated below.)\n")
    print("| controller | episodes | tree | worker s | of it learning | pushes "
          "| worker s per push, trials aside | CPU s per push, trials aside | ratio (baseline / new) |")
    print("|---|---|---|---|---|---|---|---|---|")
    totals = {}
    for controller in [*controllers, "all"]:
        per = {}
        for label, rows in (("baseline", base), ("new", new)):
            rows = [r for r in rows if controller in ("all", r["controller"]) and not r["error"]]
            wall = sum(r["wall_s"] for r in rows)
            cpu = sum(r["cpu_s"] for r in rows)
            learning = sum(r["learning_s"] for r in rows)
            pushes = sum(r["pushes"] for r in rows)
            per[label] = ((wall - learning) / max(pushes, 1), (cpu - learning) / max(pushes, 1),
                          wall, learning, pushes, len(rows))  # fmt: skip
        ratio = per["baseline"][0] / per["new"][0] if per["new"][0] else math.nan
        totals[controller] = ratio
        for label in ("baseline", "new"):
            w, c, wall, learning, pushes, n = per[label]
            print(f"| {controller} | {n} | {label} | {wall:.0f} | {learning:.0f} | {pushes} "
                  f"| {w:.3f} | {f'{c:.3f}' if not learning else '-'} "
                  f"| {f'{ratio:.2f}' if label == 'new' else ''} |")  # fmt: skip
    worker = {label: sum(r["wall_s"] for r in rows if not r["error"])
              for label, rows in (("baseline", base), ("new", new))}  # fmt: skip
    cpu = {label: sum(r["cpu_s"] for r in rows if not r["error"])
           for label, rows in (("baseline", base), ("new", new))}  # fmt: skip
    if cpu["baseline"] and cpu["new"]:
        # On a loaded machine the wall times carry the load of their moment;
        # CPU time is each episode's own work (trials included: they run in
        # the worker's process).
        share = cpu["new"] / cpu["baseline"]
        print(f"\nCPU time, all of it (learning included): baseline {cpu['baseline']:.0f} s, "
              f"new {cpu['new']:.0f} s ({1 / share:.2f}x less). Projected whole sweep by CPU "
              f"(one seed, 2400 episodes, CPU-bound on 2 cores): 10.5 h x {share:.2f} = "
              f"**{10.5 * share:.1f} h**.")  # fmt: skip
        trials = {label: sum(r["trials"] for r in rows if r["controller"] == "context")
                  for label, rows in (("baseline", base), ("new", new))}  # fmt: skip
        if trials["baseline"] and trials["new"]:
            # A trial's CPU: the context episodes' CPU less their pushes' (at
            # the other controllers' CPU per push), over their trials.
            per_trial = {}
            for label, rows in (("baseline", base), ("new", new)):
                free = [r for r in rows if r["controller"] != "context" and not r["error"]]
                per_push = sum(r["cpu_s"] for r in free) / max(sum(r["pushes"] for r in free), 1)
                context = [r for r in rows if r["controller"] == "context" and not r["error"]]
                learning = sum(r["cpu_s"] - per_push * r["pushes"] for r in context)
                per_trial[label] = learning / trials[label]
            print(f"A trial's CPU: baseline {1e3 * per_trial['baseline']:.0f} ms, new "
                  f"{1e3 * per_trial['new']:.0f} ms "
                  f"({per_trial['baseline'] / per_trial['new']:.2f}x cheaper).")  # fmt: skip
    if worker["baseline"] and worker["new"]:
        # The whole sweep (2400 episodes, the four controllers alike, as in
        # this sample) cost 10.5 h on 2 cores at 8c45f01 (docs/evaluation/full).
        share = worker["new"] / worker["baseline"]
        print(f"\nWorker time, all of it (learning included): baseline {worker['baseline']:.0f} s, "
              f"new {worker['new']:.0f} s ({1 / share:.2f}x less). Projected whole sweep "
              f"(one seed, 2400 episodes): 10.5 h x {share:.2f} = **{10.5 * share:.1f} h** "
              "on 2 cores (the sample's mix of tasks, not the sweep's).")  # fmt: skip
    rules = {}
    for label, rows in (("baseline", base), ("new", new)):
        rows = [r for r in rows if r["controller"] == "context" and not r["error"]]
        trials, learnt, learning = (sum(r[k] for r in rows) for k in ("trials", "learnt", "learning_s"))
        rules[label] = (learning / max(trials, 1), learning / max(learnt, 1), trials, learnt)
    if rules["baseline"][2]:
        print("\n| tree | rules learnt | trials | s per trial | s per rule |\n|---|---|---|---|---|")
        for label, (per_trial, per_rule, trials, learnt) in rules.items():
            print(f"| {label} | {learnt} | {trials} | {per_trial:.4f} | {per_rule:.2f} |")
        print(f"\nA trial: {rules['baseline'][0] / max(rules['new'][0], 1e-12):.2f}x cheaper "
              "(the learning's wall time over its trials).")
    print("\n## Quality (the same episodes)\n")
    print("| controller | pairs | solved baseline | solved new | only baseline | only new "
          "| McNemar p | median pushes base / new | median final error mm base / new |")
    print("|---|---|---|---|---|---|---|---|---|")
    key = lambda r: (r["task"], r["controller"], r["seed"])  # noqa: E731
    new_by = {key(r): r for r in new if not r["error"]}
    for controller in [*controllers, "all"]:
        pairs = [(b, new_by[key(b)]) for b in base
                 if not b["error"] and key(b) in new_by and controller in ("all", b["controller"])]  # fmt: skip
        only_b = sum(b["success"] and not n["success"] for b, n in pairs)
        only_n = sum(n["success"] and not b["success"] for b, n in pairs)

        def median(values):
            values = sorted(values)
            return values[len(values) // 2] if values else math.nan

        def error_mm(r):
            e = r.get("final_error") or {}
            return 1e3 * float(e.get("position", e.get("distance", math.nan)) if isinstance(e, dict) else e[0])

        print(f"| {controller} | {len(pairs)} | {sum(b['success'] for b, _ in pairs)} "
              f"| {sum(n['success'] for _, n in pairs)} | {only_b} | {only_n} | {mcnemar(only_b, only_n):.3f} "
              f"| {median([b['pushes'] for b, _ in pairs])} / {median([n['pushes'] for _, n in pairs])} "
              f"| {median([error_mm(b) for b, _ in pairs]):.1f} / {median([error_mm(n) for _, n in pairs]):.1f} |")  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", type=Path, help="a checkout of the baseline commit")
    parser.add_argument("--parts", default=",".join(PARTS))
    parser.add_argument("--classes", default=",".join(CLASSES))
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--assign", choices=("round_robin", "all"), default="round_robin")
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--stream", type=Path, help="append each record here as it comes (JSONL)")
    parser.add_argument("--from-json", type=Path, help="print the tables of a saved run")
    args = parser.parse_args(argv)
    if args.from_json:
        records = read_records(args.from_json)
    else:
        if args.baseline is None:
            parser.error("--baseline is needed (or --from-json)")
        todo = jobs(args.parts.split(","), args.classes.split(","),
                    args.controllers.split(","), args.seeds, args.assign)  # fmt: skip
        log(f"{len(todo)} episodes per tree, both trees at once ({load()})")
        records = {"baseline": [], "new": []}
        cache = Path(tempfile.mkdtemp(prefix="bench-push-cost-"))
        threads = [
            threading.Thread(target=run_tree, args=(args.baseline.resolve(), todo, "baseline",
                                                    records["baseline"], cache, args.stream)),
            threading.Thread(target=run_tree, args=(ROOT, todo, "new", records["new"], cache,
                                                    args.stream)),
        ]  # fmt: skip
        started = time.perf_counter()
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        log(f"done in {time.perf_counter() - started:.0f} s")
        if args.json:
            args.json.write_text(json.dumps(records))
    print(f"# Worker time per push on suite tasks ({load()})")
    summarise(records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
