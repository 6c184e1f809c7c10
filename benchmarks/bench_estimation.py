"""The pose filter against the raw sensor, side by side in one run.

For each (scenario, controller) and seed, one episode with
``estimation.method: raw`` (each reading as it comes, the paper's way) and
one with ``filter`` (:mod:`drake_push.sim.pose_estimator`), everything else
equal. Printed per arm: successes, pushes (median), the estimate's position
error at the end (median over seeds; the issue's target: at most 3 mm), its
median error over the rows where the part rests (the estimate the
controllers decide on), and simulated and wall time per episode.

The context controller learns its own rules in each episode
(``run_episode`` does not use the rule cache), so each arm learns where its
estimate first meets a context.

    python benchmarks/bench_estimation.py                 # the default set, 5 seeds
    python benchmarks/bench_estimation.py --seeds 2 --tasks wall_slide:learned
    python benchmarks/bench_estimation.py --json out.json  # every episode's figures
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from drake_push.scenario import load_scenario, with_overrides
from drake_push.sim.episode import errors_at_rest, run_episode

ROOT = Path(__file__).resolve().parent.parent
#: (scenario, controller): contact tasks, and the issue's peg-in-hole target.
TASKS = (
    "wall_slide:learned",
    "corner_trap:learned",
    "gap_turn:learned",
    "peg_in_hole_seated:learned",
    "peg_in_hole:context",
)
ARMS = ("raw", "filter")


def episode(name: str, controller: str, seed: int, arm: str) -> dict:
    scenario = with_overrides(
        load_scenario(ROOT / "scenarios" / f"{name}.yaml"), **{"estimation.method": arm}
    )
    start = time.perf_counter()
    result = run_episode(scenario, controller, seed)
    rest = errors_at_rest(result.trajectory, result.estimate_trajectory)
    return {
        "scenario": name, "controller": controller, "seed": seed, "arm": arm,
        "success": result.success, "stop_reason": result.stop_reason, "pushes": result.pushes,
        "final_error_m": result.estimate_error["final"],
        "rest_median_m": float(np.median(rest)) if len(rest) else float("nan"),
        "sim_time_s": result.sim_time_s, "wall_time_s": time.perf_counter() - start,
    }  # fmt: skip


def summary(rows: list[dict]) -> str:
    lines = [
        "| scenario | controller | estimate | successes | pushes | final error (mm) "
        "| error at rest (mm) | sim s | wall s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    keys = sorted({(r["scenario"], r["controller"]) for r in rows}, key=task_order)
    for name, controller in keys:
        for arm in ARMS:
            arm_rows = [r for r in rows if (r["scenario"], r["controller"], r["arm"])
                        == (name, controller, arm)]  # fmt: skip
            if not arm_rows:
                continue
            lines.append(
                f"| {name} | {controller} | {arm} | {sum(r['success'] for r in arm_rows)}/"
                f"{len(arm_rows)} | {statistics.median(r['pushes'] for r in arm_rows):.0f} | "
                f"{1000 * statistics.median(r['final_error_m'] for r in arm_rows):.2f} | "
                f"{1000 * statistics.median(r['rest_median_m'] for r in arm_rows):.2f} | "
                f"{statistics.mean(r['sim_time_s'] for r in arm_rows):.1f} | "
                f"{statistics.mean(r['wall_time_s'] for r in arm_rows):.1f} |"
            )
    for arm in ARMS:
        arm_rows = [r for r in rows if r["arm"] == arm]
        if arm_rows:
            lines.append(
                f"\nall tasks, {arm}: final error median "
                f"{1000 * statistics.median(r['final_error_m'] for r in arm_rows):.2f} mm, "
                f"mean {1000 * statistics.mean(r['final_error_m'] for r in arm_rows):.2f} mm; "
                f"at rest median {1000 * statistics.median(r['rest_median_m'] for r in arm_rows):.2f}"
                f" mm; {sum(r['success'] for r in arm_rows)}/{len(arm_rows)} successes"
            )
    return "\n".join(lines)


def task_order(key) -> int:
    text = f"{key[0]}:{key[1]}"
    return TASKS.index(text) if text in TASKS else len(TASKS)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--tasks", nargs="*", default=list(TASKS),
                        help="scenario:controller pairs (default: %(default)s)")  # fmt: skip
    parser.add_argument("--json", type=Path, help="write every episode's figures here")
    args = parser.parse_args()
    rows = []
    total = len(args.tasks) * args.seeds * len(ARMS)
    for task in args.tasks:
        name, controller = task.split(":")
        for seed in range(args.seeds):
            for arm in ARMS:
                rows.append(episode(name, controller, seed, arm))
                r = rows[-1]
                print(f"[{len(rows)}/{total}] {name} {controller} seed {seed} {arm}: "
                      f"{r['stop_reason']}, {r['pushes']} pushes, final error "
                      f"{1000 * r['final_error_m']:.2f} mm, at rest "
                      f"{1000 * r['rest_median_m']:.2f} mm, {r['wall_time_s']:.0f} s",
                      flush=True)  # fmt: skip
    print()
    print(summary(rows))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
