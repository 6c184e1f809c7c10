"""A world that changes: every changing-world scenario, over seeds.

For each scenario of ``scenarios/changing/`` (or those given) and seed, one
episode with the context controller (the issue's target: every one solved,
over 5 seeds). Printed per scenario: successes, pushes and simulated time
(median), the changes made (simulated time and pushes over when made; the
deferred ones), the wall time of making a change (the scene graph's roles,
the new world's first plan and its navigation function: the re-plan
latency at a change, median and max), and whether the part took the way
the change leaves or opens:

* ``blocked_corridor``: over the block (the way below it is plugged);
* ``door_closes``: by the far gap (the near one is closed);
* ``door_opens``: through the gap the door leaves (not round the wall's
  north end).

Each episode learns its own rules (``run_episode`` does not use the rule
cache), so the figures include learning them.

    python benchmarks/bench_changing.py                  # 3 scenarios, 5 seeds
    python benchmarks/bench_changing.py --seeds 1 --scenarios door_opens
    python benchmarks/bench_changing.py --json out.json  # every episode's figures
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from drake_push.scenario import load_scenario
from drake_push.sim.episode import run_episode

ROOT = Path(__file__).resolve().parent.parent
FOLDER = ROOT / "scenarios" / "changing"


def took_the_way(name: str, trajectory: np.ndarray, change_time: float) -> bool | None:
    """Whether the part's path after the change went the way the change
    leaves (``None`` for a scenario this benchmark does not know)."""
    after = trajectory[trajectory[:, 0] >= change_time]
    if name == "blocked_corridor":
        return bool(after[:, 2].max() > 0.42)  # over the block's top (y = 0.42)
    if name == "door_closes":
        return bool(after[:, 1].max() > 0.44)  # by the far gap (x > 0.44)
    if name == "door_opens":
        return bool(trajectory[:, 2].max() < 0.44)  # never round the north end
    return None


def episode(name: str, seed: int, controller: str) -> dict:
    scenario = load_scenario(FOLDER / f"{name}.yaml")
    start = time.perf_counter()
    result = run_episode(scenario, controller, seed)
    trajectory = np.array(result.trajectory)
    made = result.world_changes.get("made", [])
    first = made[0][0] if made else float("inf")
    return {
        "scenario": name, "seed": seed, "controller": controller,
        "success": result.success, "stop_reason": result.stop_reason,
        "pushes": result.pushes, "sim_time_s": result.sim_time_s,
        "wall_time_s": time.perf_counter() - start,
        "changes": made, "deferred": result.world_changes.get("deferred", []),
        "pending": result.world_changes.get("pending", []),
        "change_wall_s": result.world_changes.get("change_wall_s", []),
        "took_the_way": took_the_way(name, trajectory, first) if made else False,
        "rules_learnt": result.context_rules.get("learnt", 0) if result.context_rules else 0,
    }  # fmt: skip


def summary(rows: list[dict]) -> str:
    lines = [
        "| scenario | successes | took the new way | pushes | sim s | changes made (t s, pushes) "
        "| deferred | change wall ms (median / max) | wall s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in sorted({r["scenario"] for r in rows}):
        mine = [r for r in rows if r["scenario"] == name]
        made = [c for r in mine for c in r["changes"]]
        walls = [1000 * w for r in mine for w in r["change_wall_s"]]
        when = ", ".join(f"{c[0]:.2f}/{c[1]}" for c in made[:5]) + (" ..." if len(made) > 5 else "")
        lines.append(
            f"| {name} | {sum(r['success'] for r in mine)}/{len(mine)} "
            f"| {sum(bool(r['took_the_way']) for r in mine)}/{len(mine)} "
            f"| {statistics.median(r['pushes'] for r in mine):.0f} "
            f"| {statistics.median(r['sim_time_s'] for r in mine):.1f} | {when} "
            f"| {sum(len(r['deferred']) for r in mine)} "
            f"| {statistics.median(walls) if walls else float('nan'):.0f} / "
            f"{max(walls) if walls else float('nan'):.0f} "
            f"| {statistics.mean(r['wall_time_s'] for r in mine):.0f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", default=",".join(sorted(p.stem for p in FOLDER.glob("*.yaml"))))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--controller", default="context")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    jobs = [(n, s, args.controller) for n in args.scenarios.split(",") for s in range(args.seeds)]
    rows = []
    with ProcessPoolExecutor(args.workers) as pool:
        for row in pool.map(episode, *zip(*jobs)):
            print(f"[bench] {row['scenario']} seed {row['seed']}: {row['stop_reason']}, "
                  f"{row['pushes']} pushes, changes {row['changes']}", flush=True)  # fmt: skip
            rows.append(row)
    print(summary(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
