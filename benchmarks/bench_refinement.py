"""Rules that learn from every push: repeated tasks, refined against not.

A task is run ``--repeats`` times (seeds 0, 1, ...) with the context
controller and the pose filter, the rule library carried from each run to
the next (as a user repeating a task would keep it), in two arms side by
side: ``context.refine: false`` (rules as the trials learnt them, the
paper's) and ``true`` (each push a rule chose refines its row,
:meth:`~drake_push.control.context.ContextRule.refined`). Printed:

- per repetition and arm: success, pushes, rules known, pushes that refined;
- the learning curve: the refined arm's prediction error (m, rotation
  weighted) of each push, by how many pushes its table row had seen before
  (0: as the trials learnt it).

    python benchmarks/bench_refinement.py                       # wall_slide, 6 repeats
    python benchmarks/bench_refinement.py --task peg_in_hole --repeats 5
    python benchmarks/bench_refinement.py --same-part --repeats 8  # one part (seed 0) each time
    python benchmarks/bench_refinement.py --same-part --estimation raw --noise 0.001
    python benchmarks/bench_refinement.py --same-part --refine-from resting  # rests' mean readings

With ``--same-part`` every repetition has seed 0: the same part on the
same feet (and the same sensor noise draws), as a user repeating a task
with one object; the refined rules then learn that part's pushes, which
the trials (on feet of their own) do not know. The learning curve is also
given by how many pushes the *rule* (any of its rows) had refined.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import numpy as np

from drake_push.control.context import RuleLibrary
from drake_push.polygon import displacement_in_frame
from drake_push.scenario import load_scenario, with_overrides
from drake_push.sim.episode import run_episode

ROOT = Path(__file__).resolve().parent.parent
#: Bins of "pushes the row had seen before" for the learning curve.
BINS = ((0, 0), (1, 1), (2, 2), (3, 5), (6, 10), (11, 10**9))
#: Bins of "pushes the rule (any row) had refined before".
RULE_BINS = ((0, 0), (1, 2), (3, 5), (6, 10), (11, 20), (21, 40), (41, 10**9))


def pose_at(trajectory: np.ndarray, time: float) -> np.ndarray:
    """The ``[t, x, y, theta]`` rows' pose at ``time`` (linear between rows,
    angles unwrapped as the rows have them)."""
    return np.array([np.interp(time, trajectory[:, 0], trajectory[:, i]) for i in (1, 2, 3)])


def true_error(trajectory: np.ndarray, check, weight: float) -> float:
    """A push's prediction error against the part's true move: the
    simulator's pose at the push's start and when it was judged, in the
    part frame at the start, against the displacement its row predicted;
    the metric of :func:`~drake_push.control.context.prediction_error`."""
    start, judged, *predicted = check
    moved = displacement_in_frame(pose_at(trajectory, start), pose_at(trajectory, judged))
    e = moved - np.asarray(predicted)
    return float(np.hypot(e[0], e[1]) + weight * abs(e[2]))


def arm(task: str, repeats: int, refine: bool, same_part: bool = False,
        overrides: dict | None = None) -> tuple[list[dict], list[tuple[int, int, float, float]]]:  # fmt: skip
    """The repetitions of one arm, and ``(row seen, rule seen, error, true
    error)`` per refining push: how many pushes its row, and its rule, had
    refined before, and its prediction error against the estimate's move
    (what refined the row) and against the true one."""
    scenario = with_overrides(
        load_scenario(ROOT / "scenarios" / f"{task}.yaml"),
        **{"estimation.method": "filter", **(overrides or {}), "context.refine": refine},
    )
    library = RuleLibrary()
    rows, curve = [], []
    for repetition in range(repeats):
        seed = 0 if same_part else repetition
        counts = {str(r.key): list(r.refinements) for r in library.rules}
        result = run_episode(scenario, "context", seed, library=library)
        library = result.rule_library
        trajectory = np.array(result.trajectory)
        weight = scenario.rotation_weight()
        entries = result.context_rules.get("prediction_errors", [])
        checks = result.context_rules.get("prediction_checks", [])
        for (_, rule, row, error), check in zip(entries, checks):
            seen = counts.setdefault(rule, [0] * (row + 1))
            seen.extend([0] * (row + 1 - len(seen)))
            curve.append((seen[row], sum(seen), error, true_error(trajectory, check, weight)))
            seen[row] += 1
        rows.append({
            "repetition": repetition, "seed": seed, "refine": refine, "success": result.success,
            "stop_reason": result.stop_reason, "pushes": result.pushes,
            "rules": len(library), "refined_pushes": result.context_rules["refined_pushes"],
            "learnt": result.context_rules["learnt"], "wall_time_s": result.wall_time_s,
        })  # fmt: skip
        r = rows[-1]
        print(f"  {'refined' if refine else 'as learnt'} run {repetition + 1} (seed {seed}): {r['stop_reason']}, "
              f"{r['pushes']} pushes, {r['rules']} rules ({r['learnt']} new), "
              f"{r['refined_pushes']} refining pushes, {r['wall_time_s']:.0f} s",
              flush=True)  # fmt: skip
    return rows, curve


def plot(plain: list[dict], refined: list[dict], curve: list, out: Path, title: str) -> None:
    """The learning curve as a figure: pushes per repetition for both arms,
    and the refined arm's prediction error, against the measured move that
    refined the row and against the true one, by pushes the row had seen
    (points, and the bins' medians)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
    for rows, label, marker in ((plain, "as learnt", "o"), (refined, "refined", "s")):
        left.plot([r["repetition"] + 1 for r in rows], [r["pushes"] for r in rows],
                  marker=marker, label=label)  # fmt: skip
    left.set(xlabel="repetition", ylabel="pushes to the goal", title="pushes per run")
    left.legend()
    seen = np.array([c[0] for c in curve], dtype=float)
    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, len(seen))
    for index, label, colour in ((2, "against the measured move", "#adb5bd"),
                                 (3, "against the true move", "#1c7ed6")):  # fmt: skip
        error = 1000 * np.array([c[index] for c in curve])
        right.scatter(seen + jitter, error, s=10, color=colour, alpha=0.6)
        centres, medians = [], []
        for low, high in BINS:
            mask = (seen >= low) & (seen <= high)
            if mask.any():
                centres.append(np.median(seen[mask]))
                medians.append(np.median(error[mask]))
        right.plot(centres, medians, color=colour, marker="D", label=f"{label} (median)")
    right.set(xlabel="pushes the row had seen before", ylabel="prediction error (mm)",
              title="a row's error as it is refined")  # fmt: skip
    right.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="wall_slide")
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--same-part", action="store_true",
                        help="every repetition with seed 0 (one part, one set of feet)")
    parser.add_argument("--estimation", choices=("raw", "filter"), default="filter",
                        help="the estimate the rules are refined from (default filter)")
    parser.add_argument("--noise", type=float, default=None,
                        help="the sensor's position noise, m (default the scenario's)")
    parser.add_argument("--refine-from", choices=("estimate", "resting"), default="estimate",
                        help="what a push's displacement is measured from (context.refine_from)")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--plot", type=Path, metavar="OUT.png",
                        help="also draw the learning curve and the pushes per run")
    parser.add_argument("--replot", type=Path, metavar="RUN.json",
                        help="only draw --plot from a run's --json, without running")
    args = parser.parse_args()
    if args.replot:
        if not args.plot:
            parser.error("--replot needs --plot OUT.png")
        data = json.loads(args.replot.read_text())
        plot(data["plain"], data["refined"], data["curve"], args.plot, args.replot.stem)
        return
    overrides = {"estimation.method": args.estimation, "context.refine_from": args.refine_from}
    if args.noise is not None:
        overrides["noise.position"] = args.noise
    print(f"{args.task}: {args.repeats} repetitions per arm, the library carried over"
          + (", the same part each time" if args.same_part else "") + f"; {overrides}")
    plain, _ = arm(args.task, args.repeats, False, args.same_part, overrides)
    refined, curve = arm(args.task, args.repeats, True, args.same_part, overrides)
    print("\n| repetition | pushes (as learnt) | pushes (refined) | success (as learnt) "
          "| success (refined) |\n| --- | --- | --- | --- | --- |")  # fmt: skip
    for a, b in zip(plain, refined):
        print(f"| {a['repetition'] + 1} | {a['pushes']} | {b['pushes']} | {a['success']} | {b['success']} |")
    print(f"\nmean pushes: as learnt {statistics.mean(r['pushes'] for r in plain):.1f}, "
          f"refined {statistics.mean(r['pushes'] for r in refined):.1f}; after the first run: "
          f"{statistics.mean(r['pushes'] for r in plain[1:]):.1f} against "
          f"{statistics.mean(r['pushes'] for r in refined[1:]):.1f}")  # fmt: skip
    for which, index in (("row", 0), ("rule", 1)):
        print(f"\n| pushes the {which} had seen | refining pushes | error against the estimate: "
              "median / mean (mm) | against the true move: median / mean (mm) |\n"
              "| --- | --- | --- | --- |")  # fmt: skip
        bins = BINS if which == "row" else RULE_BINS
        for low, high in bins:
            points = [p for p in curve if low <= p[index] <= high]
            if points:
                label = str(low) if low == high else (f"{low}-{high}" if high < 10**9 else f"{low}+")
                est, true = [1000 * p[2] for p in points], [1000 * p[3] for p in points]
                print(f"| {label} | {len(points)} | {statistics.median(est):.2f} / "
                      f"{statistics.mean(est):.2f} | {statistics.median(true):.2f} / "
                      f"{statistics.mean(true):.2f} |")
    if len(curve) > 2:
        from scipy import stats

        seen, true = [p[0] for p in curve], [p[3] for p in curve]
        rho, p = stats.spearmanr(seen, true)
        print(f"\nSpearman rho of the true error against pushes the row had seen: {rho:.3f} "
              f"(p = {p:.3f}, n = {len(curve)})")
    if args.json:
        args.json.write_text(json.dumps({"plain": plain, "refined": refined, "curve": curve}))
    if args.plot:
        plot(plain, refined, curve, args.plot,
             f"{args.task}, {args.repeats} runs, " + ", ".join(f"{k} {v}" for k, v in overrides.items()))  # fmt: skip


if __name__ == "__main__":
    main()
