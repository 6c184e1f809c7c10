"""In-episode re-plan latency with the background worker on, side by side
for several checkouts (this one and, say, an older commit's worktree), in
alternating rounds of one run: what the planner system records
(``PlannerSystem.replan_latencies``) over a continual-re-planning episode
(learned controller, seed 0, ``planner.replan: continual``,
``planner.background: true``).

It answers "did this change make re-plans wait less while the worker
runs?", which depends on how loaded the machine is: run it as the
machine will be used (a sweep on both cores leaves the nice-19 worker no
spare core). Each episode runs in its own process with the tree's package
first on ``sys.path``.

    git worktree add /tmp/old <commit>
    python benchmarks/bench_replan_trees.py --trees /tmp/old . --rounds 3
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import common
import numpy as np

#: What each episode's process runs: argv = tree, scenario file, seconds.
CHILD = r"""
import json, sys, time
tree, path, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
sys.path.insert(0, tree)
import numpy as np
import drake_push
assert drake_push.__file__.startswith(tree), drake_push.__file__
from drake_push.scenario import load_scenario
from drake_push.sim.diagram import make_diagram
from drake_push.sim.episode import run_episode
scenario = load_scenario(path, [("planner.replan", "continual"), ("planner.background", True)])
handles = make_diagram(scenario, controller="learned", seed=0)
started = time.perf_counter()
result = run_episode(scenario, "learned", 0, max_sim_time=seconds, handles=handles)
wall = time.perf_counter() - started
worker = handles.planner_system.background
print(json.dumps({
    "ms": (1e3 * np.array(handles.planner_system.replan_latencies)).tolist(),
    "wall_s": wall,
    "worker_done": None if worker is None else bool(worker.done),
    "stop_reason": result.stop_reason,
    "pushes": result.pushes,
}))
"""


def scenario_file(tree: Path, name: str) -> Path:
    for candidate in (
        tree / "scenarios" / f"{name}.yaml",
        tree / "scenarios" / "suite" / f"{name}.yaml",
    ):
        if candidate.exists():
            return candidate
    raise SystemExit(f"no scenario {name!r} in {tree}/scenarios")


def one(tree: Path, name: str, seconds: float) -> dict:
    process = subprocess.run(
        [sys.executable, "-c", CHILD, str(tree), str(scenario_file(tree, name)), str(seconds)],
        capture_output=True, text=True,
    )  # fmt: skip
    if process.returncode != 0:
        raise SystemExit(f"{tree} {name}: the episode failed:\n{process.stderr[-2000:]}")
    return json.loads(process.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trees", nargs="+", default=[str(common.ROOT)], type=Path)
    parser.add_argument("--scenarios", nargs="+", default=["peg_in_hole", "gap_rotation"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated time per episode")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    trees = [tree.resolve() for tree in args.trees]
    rows = []
    for round_ in range(1, args.rounds + 1):
        for name in args.scenarios:
            for tree in trees:
                common.log(f"round {round_}, {name}, {tree}: {common.load()}")
                row = one(tree, name, args.seconds)
                rows.append({"round": round_, "scenario": name, "tree": str(tree), **row})
    print(f"\n{common.load()}\n")
    print(
        "| scenario | tree | median | p90 | p99 | 2nd largest | max | over 5 ms | episode wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.scenarios:
        for tree in trees:
            runs = [r for r in rows if r["scenario"] == name and r["tree"] == str(tree)]

            def per(f, runs=runs) -> str:
                return ", ".join(f"{f(np.array(r['ms']), r):.3g}" for r in runs)

            print(
                f"| {name} | {tree} | {per(lambda ms, r: np.median(ms))} "
                f"| {per(lambda ms, r: np.percentile(ms, 90))} | {per(lambda ms, r: np.percentile(ms, 99))} "
                f"| {per(lambda ms, r: np.sort(ms)[-2])} | {per(lambda ms, r: ms.max())} "
                f"| {', '.join(str(int((np.array(r['ms']) > 5).sum())) for r in runs)} "
                f"| {per(lambda ms, r: r['wall_s'])} |"
            )
    if args.json:
        with open(args.json, "w") as stream:
            json.dump(rows, stream)


if __name__ == "__main__":
    main()
