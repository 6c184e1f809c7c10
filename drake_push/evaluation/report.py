"""The evaluation report: ``report.md``, PNG figures and the same data as CSV,
made from a results file (``drake-push bench``'s ``results.jsonl``).

    drake-push report RESULTS.jsonl [--out DIR] [--playbacks]

* :func:`load_results` reads a results file: one JSON record a line; a
  truncated last line (a sweep killed mid-write) is skipped with a warning;
  a later line for the same key replaces an earlier one (a re-run).
* The tables, each a list of rows (dicts), the same rows the CSV files
  hold: :func:`controller_rows` (per controller), :func:`breakdown_rows`
  (per task class, shape or scenario, and controller), :func:`rules_rows`
  and :func:`learning_curve_rows` (the context controller's rules per part),
  :func:`gallery_choices` (the episodes drawn) and :func:`claims` (the
  paper's three claims, each with its verdict computed from the tables).
* The figures, each a new :class:`matplotlib.figure.Figure` (never pyplot's
  global state): :func:`success_figure`, :func:`heatmap_figure`,
  :func:`rules_figure`, :func:`learning_curve_figure`, :func:`trail_figure`.
* :func:`write_report` writes them all into a folder; :func:`markdown_table`
  and :func:`rows_to_csv` are how it writes a table.

Success, limit-cycle and chatter rates are over the ``done`` episodes of
feasible tasks (crashed and failed episodes are counted and shown, never
silently dropped), each with a 95 % Wilson score interval
(:func:`wilson_interval`), which stays inside [0, 1] and is honest at the
few episodes per cell a sweep gives. The report runs no Drake: it draws the
records, and names the ``drake-push run ... --html`` command that makes an
episode's Meshcat playback; with ``playbacks`` (``--playbacks``) it replays
the gallery's episodes itself (:mod:`drake_push.evaluation.playback`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shlex
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from drake_push.evaluation.playback import episode_name
from drake_push.evaluation.sweep import record_problem
from drake_push.files import write_atomically, write_text_atomically
from drake_push.registry import CONTEXT_CONTROLLER, CONTROLLER_NAMES

#: 95 % two-sided normal quantile, for the Wilson score interval.
Z_95 = 1.959963984540054
#: The paper's n for the orthogonal neighbourhood (x, y, theta): about 2^n
#: rules are claimed to suffice, against 2^(2n) possible contexts.
CONTEXT_DIMENSIONS = 3
RULES_CLAIMED = 2**CONTEXT_DIMENSIONS
RULES_POSSIBLE = 2 ** (2 * CONTEXT_DIMENSIONS)
#: A limit-cycle or chatter rate is significant when its 95 % interval lies
#: wholly above this.
SIGNIFICANT_RATE = 0.05
#: Task classes that are not "complicated" for claim 1: the free table, and
#: scenarios outside a suite (their class is unknown).
SIMPLE_TASK_CLASSES = ("free", "other")
HOLDING, NOT_HOLDING, QUALIFIED, NOT_MEASURED = (
    "holding",
    "not holding",
    "holding with qualifications",
    "not measured",
)


class ResultsError(ValueError):
    """A results file that cannot be read: the message names the file and line."""


# ---------------------------------------------------------------- reading


def _key_id(key: dict) -> str:
    return json.dumps(key, sort_keys=True)


#: The field :func:`load_results` adds to each record: the folder of the
#: results file it came from (where its sweep keeps ``libraries/``).
RESULTS_DIR_FIELD = "_results_dir"


def _episode_id(key: dict) -> str:
    """An episode whatever code ran it: its key without the code version."""
    return json.dumps({k: v for k, v in key.items() if k != "code_version"}, sort_keys=True)


def load_results_files(paths: Sequence[str | os.PathLike]) -> list[dict]:
    """The records of several results files, one report's worth: e.g. the
    free-space controllers of one sweep and the context controller of a
    later one, or a sweep's parts run on different machines.

    Each file is read as :func:`load_results` reads it. The files must not
    hold the same episode twice (the same scenario, controller, seed and
    overrides, whatever the code version): which one to count is the
    user's choice, so it is refused.

    Raises:
        ResultsError: a file cannot be read, or repeats an episode of an
            earlier file (naming both files and the episode).
    """
    records: list[dict] = []
    seen: dict[str, Path] = {}
    for path in map(Path, paths):
        for record in load_results(path):
            episode = _episode_id(record["key"])
            if episode in seen:
                key = record["key"]
                raise ResultsError(
                    f"{path}: repeats the episode {key['scenario']} / {key['controller']} / "
                    f"seed {key['seed']} of {seen[episode]}: give each episode once"
                )
            seen[episode] = path
            records.append(record)
    return records


def load_results(path: str | os.PathLike) -> list[dict]:
    """The records of a results file, one per key.

    Args:
        path: a JSON-lines results file (``drake-push bench``'s).

    Returns:
        The records in the order their keys first appear; a later line for
        the same key replaces the earlier one.

    Raises:
        ResultsError: the file does not exist, or a line other than the last
            is not a JSON object with a ``key`` (naming the line).

    A last line that does not parse (the sweep was killed while writing it)
    is skipped with a :class:`UserWarning`.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ResultsError(f"{path}: no such results file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ResultsError(f"{path}: cannot read it: {error}") from None
    lines = text.splitlines()
    last = max((i for i, line in enumerate(lines, start=1) if line.strip()), default=0)
    records: dict[str, dict] = {}
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as error:
            if number == last:
                warnings.warn(
                    f"{path}:{number}: skipped a truncated last line ({error.msg})", stacklevel=2
                )
                continue
            raise ResultsError(f"{path}:{number}: not a JSON record: {error.msg}") from None
        except (RecursionError, ValueError) as error:  # ValueError: an int of 4300+ digits
            why = "nested too deeply" if isinstance(error, RecursionError) else str(error)
            raise ResultsError(f"{path}:{number}: not a readable record: {why}") from None
        problem = record_problem(record)
        if problem is not None:
            raise ResultsError(f"{path}:{number}: {problem}")
        record[RESULTS_DIR_FIELD] = str(path.resolve().parent)
        records[_key_id(record["key"])] = record
    return list(records.values())


# ---------------------------------------------------------------- numbers


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (default 95 %).

    >>> [round(v, 3) for v in wilson_interval(5, 10)]
    [0.237, 0.763]
    >>> wilson_interval(0, 0)
    (nan, nan)

    Args:
        successes: events counted.
        trials: out of this many (0 gives NaNs: nothing measured).
        z: the normal quantile of the confidence level.
    """
    if trials <= 0:
        return (math.nan, math.nan)
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    # At 0/n and n/n the bound is 0 or 1 exactly; rounding leaves it 1e-17
    # off, which puts the rate outside its own interval.
    low = 0.0 if successes <= 0 else max(0.0, centre - half)
    high = 1.0 if successes >= trials else min(1.0, centre + half)
    return (min(low, p), max(high, p))


def controller_order(results: Iterable[dict]) -> list[str]:
    """The controllers in the results: the registry's order, then others."""
    names = {r["key"]["controller"] for r in results}
    return [c for c in CONTROLLER_NAMES if c in names] + sorted(names - set(CONTROLLER_NAMES))


def _done(record: dict) -> bool:
    return record.get("status", "done") == "done"


def _feasible(record: dict) -> bool:
    return (record.get("suite") or {}).get("feasible") is not False


def _limit_cycled(record: dict) -> bool:
    return bool(record.get("limit_cycle")) or record.get("limit_cycles", 0) > 0


def _rate(prefix: str, events: int, trials: int) -> dict:
    low, high = wilson_interval(events, trials)
    return {
        f"{prefix}_rate": events / trials if trials else math.nan,
        f"{prefix}_ci_low": low,
        f"{prefix}_ci_high": high,
    }


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


def _counts(records: list[dict]) -> dict:
    """Episode counts and the success rate of a group of records."""
    done = [r for r in records if _done(r)]
    measured = [r for r in done if _feasible(r)]
    successes = sum(bool(r.get("success")) for r in measured)
    return {
        "episodes": len(records),
        "done": len(done),
        "crashed": sum(r.get("status") == "crashed" for r in records),
        "failed": sum(r.get("status") == "failed" for r in records),
        "infeasible": len(done) - len(measured),
        "measured": len(measured),
        "successes": successes,
        **_rate("success", successes, len(measured)),
    }


def controller_rows(results: Sequence[dict]) -> list[dict]:
    """One row per controller: episodes (done, crashed, failed, on
    infeasible tasks), success rate with its 95 % Wilson interval, mean
    pushes, wall and simulated time, limit-cycle and chatter rates with
    their intervals, and traps met and escaped. Rates and means are over the
    done episodes of feasible tasks (``measured``)."""
    rows = []
    for controller in controller_order(results):
        records = [r for r in results if r["key"]["controller"] == controller]
        row = {"controller": controller, **_counts(records)}
        measured = [r for r in records if _done(r) and _feasible(r)]
        cycles = sum(_limit_cycled(r) for r in measured)
        chatter = sum(bool(r.get("chatter")) for r in measured)
        row.update(
            pushes_mean=_mean([r.get("pushes", 0) for r in measured]),
            wall_time_mean_s=_mean([r.get("wall_time_s", 0.0) for r in measured]),
            wall_time_total_s=float(sum(r.get("wall_time_s", 0.0) for r in measured)),
            sim_time_mean_s=_mean([r.get("sim_time_s", 0.0) for r in measured]),
            limit_cycle_episodes=cycles,
            **_rate("limit_cycle", cycles, len(measured)),
            chatter_episodes=chatter,
            **_rate("chatter", chatter, len(measured)),
            chatter_pushes=int(sum(r.get("chatter_pushes", 0) for r in measured)),
            traps_met=int(sum(r.get("traps_met", 0) for r in measured)),
            traps_escaped=int(sum(r.get("traps_escaped", 0) for r in measured)),
        )
        rows.append(row)
    return rows


def _group_of(record: dict, by: str) -> str:
    if by == "scenario":
        return record["key"]["scenario"]
    return str((record.get("suite") or {}).get(by, "unknown"))


def breakdown_rows(results: Sequence[dict], by: str) -> list[dict]:
    """One row per (group, controller) met: counts and success rate with its
    95 % Wilson interval.

    Args:
        results: records from :func:`load_results`.
        by: ``task_class``, ``shape`` or ``task`` (the record's ``suite``
            entry), or ``scenario`` (the key's).
    """
    if by not in ("task_class", "shape", "task", "scenario"):
        raise ValueError(f"breakdown by {by!r}: choose task_class, shape, task or scenario")
    rows = []
    for group in sorted({_group_of(r, by) for r in results}):
        for controller in controller_order(results):
            records = [
                r
                for r in results
                if _group_of(r, by) == group and r["key"]["controller"] == controller
            ]
            if records:
                rows.append({by: group, "controller": controller, **_counts(records)})
    return rows


def _context_records(results: Sequence[dict]) -> list[dict]:
    return [
        r
        for r in results
        if r["key"]["controller"] == CONTEXT_CONTROLLER
        and _done(r)
        and isinstance(r.get("rule_library"), dict)
        and r.get("context_rules")
    ]


def _chain(records: list[dict]) -> list[dict]:
    """A part's context episodes in their chain's order (then by seed and
    scenario, for chains run once per seed)."""
    return sorted(
        records,
        key=lambda r: (r["rule_library"].get("order", 0), r["key"]["seed"], r["key"]["scenario"]),
    )


def _parts(results: Sequence[dict]) -> dict[str, list[dict]]:
    parts: dict[str, list[dict]] = {}
    for record in _context_records(results):
        parts.setdefault(str(record["rule_library"]["part"]), []).append(record)
    return {part: _chain(records) for part, records in sorted(parts.items())}


def rules_rows(results: Sequence[dict]) -> list[dict]:
    """Per part (the context controller's episodes): the distinct contexts
    met and rules learnt over all its tasks, beside 2^n and 2^(2n).

    ``rules`` is the library the part needed in the end: the rules known at
    the start of its chain plus the distinct contexts a rule was learnt for
    (a context learnt again in another seed's chain counts once).
    """
    rows = []
    for part, chain in _parts(results).items():
        met: set[str] = set()
        learnt: set[str] = set()
        for record in chain:
            met.update(record.get("contexts_met", {}))
            learnt.update(record["context_rules"].get("learnt_rules", []))
        known = min(r["context_rules"].get("known_at_start", 0) for r in chain)
        shapes = sorted({str((r.get("suite") or {}).get("shape", "unknown")) for r in chain})
        rows.append(
            {
                "part": part,
                "shapes": " ".join(shapes),
                "episodes": len(chain),
                "tasks": len({r["key"]["scenario"] for r in chain}),
                "contexts_met": len(met),
                "known_at_start": known,
                "rules_learnt": len(learnt),
                "rules": known + len(learnt),
                "trials": int(sum(r["context_rules"].get("trials", 0) for r in chain)),
                "learning_time_s": float(
                    sum(r["context_rules"].get("learning_time_s", 0.0) for r in chain)
                ),
                "learnt_in_last_episode": len(
                    set(chain[-1]["context_rules"].get("learnt_rules", []))
                    - {k for r in chain[:-1] for k in r["context_rules"].get("learnt_rules", [])}
                ),
                "two_to_n": RULES_CLAIMED,
                "two_to_2n": RULES_POSSIBLE,
            }
        )
    return rows


def learning_curve_rows(results: Sequence[dict]) -> list[dict]:
    """Per part, one row per context episode in chain order: the tasks done
    so far and the distinct rules learnt so far (the learning curve)."""
    rows = []
    for part, chain in _parts(results).items():
        learnt: set[str] = set()
        known = chain[0]["context_rules"].get("known_at_start", 0)
        for done, record in enumerate(chain, start=1):
            learnt.update(record["context_rules"].get("learnt_rules", []))
            rows.append(
                {
                    "part": part,
                    "shape": str((record.get("suite") or {}).get("shape", "unknown")),
                    "tasks_done": done,
                    "scenario": record["key"]["scenario"],
                    "seed": record["key"]["seed"],
                    "order": record["rule_library"].get("order", 0),
                    "rules_learnt": len(learnt),
                    "rules": known + len(learnt),
                }
            )
    return rows


# ------------------------------------------------------------ the gallery


#: Parallel efficiency of a sweep's workers, measured: 2 workers ran 1.70x
#: as fast as 1 on this project's 2-core machines (``docs/benchmarks.md``).
WORKER_EFFICIENCY = 0.85
#: Workers the projection is given for (machines x cores).
PROJECTED_WORKERS = (1, 2, 4, 8, 16, 32, 64, 128)


def _wall(record: dict) -> float:
    value = record.get("wall_time_s")
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else 0.0


def cost_rows(results: Sequence[dict]) -> list[dict]:
    """What the sweep cost, per controller and in all: episodes, worker
    seconds (the episodes' wall times summed), of which the context rules'
    trials, the mean per episode, the pushes, and the worker seconds per
    push with the trials left out (what a faster simulation would have to
    cut). Wall times were measured on the sweep's own workers, with
    whatever shared their machine."""
    rows = []
    groups = [
        (c, [r for r in results if r["key"]["controller"] == c]) for c in controller_order(results)
    ]
    groups.append(("all", list(results)))
    for name, records in groups:
        wall = sum(_wall(r) for r in records)
        learning = sum(float((r.get("context_rules") or {}).get("learning_time_s") or 0.0)
                       for r in records)  # fmt: skip
        pushes = sum(int(r.get("pushes") or 0) for r in records if _wall(r) > 0)
        rows.append({
            "controller": name, "episodes": len(records), "worker_s": wall,
            "learning_s": learning, "mean_s": wall / len(records) if records else 0.0,
            "pushes": pushes, "per_push_s": (wall - learning) / pushes if pushes else 0.0,
        })  # fmt: skip
    return rows


def chain_seconds(results: Sequence[dict]) -> dict[str, float]:
    """Per part and seed, the context episodes' wall time summed: a part's
    tasks carry its rule library one to the next, so they run one after
    another whatever the workers (:mod:`drake_push.evaluation.sweep`).
    Named ``shape (part id) seed s``."""
    chains: dict[str, float] = {}
    for record in results:
        if record["key"]["controller"] != CONTEXT_CONTROLLER:
            continue
        shape = (record.get("suite") or {}).get("shape")
        part = (record.get("rule_library") or {}).get("part")
        label = " ".join(
            str(v) if i == 0 else f"({v})" for i, v in enumerate(x for x in (shape, part) if x)
        )
        name = f"{label or 'the part'} seed {record['key']['seed']}"
        chains[name] = chains.get(name, 0.0) + _wall(record)
    return chains


def projection_rows(results: Sequence[dict], efficiency: float = WORKER_EFFICIENCY,
                    workers: Sequence[int] = PROJECTED_WORKERS) -> list[dict]:  # fmt: skip
    """The sweep's projected wall time on ``W`` workers (machines x cores):
    ``max(total / (W efficiency), longest chain)``. The first term is the
    measured worker seconds shared out; the second is the floor that a
    part's chain of context episodes sets, since they run in order."""
    total = sum(_wall(r) for r in results)
    longest = max(chain_seconds(results).values(), default=0.0)
    return [
        {
            "workers": w,
            "projected_s": max(total / (w * efficiency), longest),
            "bound_by": "the longest chain" if longest >= total / (w * efficiency) else "work",
        }
        for w in workers
    ]


def find_scenario_file(record: dict, roots: Sequence[Path] = ()) -> Path | None:
    """The record's scenario file, if it exists: ``key.scenario_file`` as
    given, or under one of ``roots`` (the results' folder, say)."""
    given = record["key"].get("scenario_file")
    if not given:
        return None
    path = Path(given)
    for candidate in [path, *(Path(root) / path for root in roots)]:
        if candidate.is_file():
            return candidate
    return None


def _difficulty(record: dict, roots: Sequence[Path], indexes: dict[Path, dict]) -> float:
    """The task's difficulty: the record's suite entry, else the suite index
    beside the scenario file (read once into ``indexes``), else 0."""
    suite = record.get("suite") or {}
    if isinstance(suite.get("difficulty"), (int, float)):
        return float(suite["difficulty"])
    path = find_scenario_file(record, roots)
    if path is None:
        return 0.0
    index_path = path.parent / "index.json"
    if index_path not in indexes:
        try:
            indexes[index_path] = json.loads(index_path.read_text())
        except (OSError, ValueError):
            indexes[index_path] = {}
    for task in indexes[index_path].get("tasks", []) or []:
        if isinstance(task, dict) and task.get("task") == suite.get("task"):
            return float(task.get("difficulty", 0) or 0)
    return 0.0


def gallery_choices(results: Sequence[dict], roots: Sequence[Path] = ()) -> list[dict]:
    """The episodes the gallery draws: per controller, its hardest solved
    episode (highest task difficulty, then most pushes) and its failure on
    the hardest task (the same order), among done episodes of feasible tasks.

    Returns:
        Rows ``{"episode", "controller", "why", "scenario", "seed",
        "success", "pushes", "difficulty", "record"}``.
    """
    rows = []
    indexes: dict[Path, dict] = {}
    for controller in controller_order(results):
        measured = [
            r for r in results if r["key"]["controller"] == controller and _done(r) and _feasible(r)
        ]

        def hardness(record: dict) -> tuple:
            # Ties broken by name, so the choice does not depend on line order.
            return (
                _difficulty(record, roots, indexes),
                record.get("pushes", 0),
                episode_name(record),
            )

        for why, pool in (
            ("hardest solved", [r for r in measured if r.get("success")]),
            ("a failure", [r for r in measured if not r.get("success")]),
        ):
            if pool:
                record = max(pool, key=hardness)
                rows.append(
                    {
                        "episode": episode_name(record),
                        "controller": controller,
                        "why": why,
                        "scenario": record["key"]["scenario"],
                        "seed": record["key"]["seed"],
                        "success": bool(record.get("success")),
                        "pushes": record.get("pushes", 0),
                        "difficulty": _difficulty(record, roots, indexes),
                        "stop_reason": record.get("stop_reason", ""),
                        "record": record,
                    }
                )
    return rows


def playback_command(record: dict, out_dir: str | os.PathLike = "playback") -> str:
    """The shell command that makes the episode's Meshcat playback with
    ``drake-push run`` (with the scenario file's own settings: overrides a
    sweep applied are not in the record), making its folder first: ``run``
    writes only into a folder that exists.

        >>> key = {"scenario": "wall_slide", "scenario_file": "scenarios/wall_slide.yaml",
        ...        "controller": "learned", "seed": 2}
        >>> playback_command({"key": key, "scenario": "wall_slide"})
        'mkdir -p playback && drake-push run scenarios/wall_slide.yaml --controller learned --seed 2 --html playback/wall_slide__learned__seed2.html'
    """
    key = record["key"]
    scenario = key.get("scenario_file") or key["scenario"]
    html = Path(out_dir) / f"{episode_name(record)}.html"
    # ``run`` writes into a folder that exists (it checks its outputs
    # before any work), so the command makes it first.
    return (
        f"mkdir -p {shlex.quote(str(html.parent))} && drake-push run {shlex.quote(str(scenario))} "
        f"--controller {key['controller']} --seed {key['seed']} --html {shlex.quote(str(html))}"
    )


def _playbacks(gallery, results, source, search, out: Path, progress,
               failures: list[str] | None = None) -> dict[str, str]:  # fmt: skip
    """Replays the gallery's episodes into ``out/playback``: the report's line
    for each (its link, or why there is none). Each episode Drake failed to
    replay is added to ``failures`` as ``episode: why``."""
    from drake_push.evaluation.playback import describe, replay

    default_dir = _sources(source)[0].resolve().parent if source else out
    lines = {}
    for g in gallery:
        scenario_file = find_scenario_file(g["record"], search)
        if scenario_file is None:
            lines[g["episode"]] = "Not replayed: its scenario file is not found."
            continue
        # A context episode's library is in the folder of the file it came from.
        results_dir = Path(g["record"].get(RESULTS_DIR_FIELD) or default_dir)
        played = replay(g["record"], results, results_dir, out / "playback", scenario_file,
                        progress)  # fmt: skip
        lines[g["episode"]] = describe(played, out)
        if played.failed and failures is not None:
            failures.append(f"{played.episode}: {played.note}")
    return lines


# ------------------------------------------------------------ the claims


def _sources(source) -> list[Path]:
    """``source`` (a path, several, or ``None``) as a list of paths."""
    if source is None:
        return []
    if isinstance(source, (str, os.PathLike)):
        return [Path(source)]
    return [Path(p) for p in source]


def _pooled(records: list[dict], event) -> tuple[int, int]:
    return sum(bool(event(r)) for r in records), len(records)


def _fmt_rate(events: int, trials: int) -> str:
    if trials == 0:
        return "not measured"
    low, high = wilson_interval(events, trials)
    return f"{events}/{trials} = {events / trials:.0%} [{low:.0%}, {high:.0%}]"


def _claim_context_only(results: Sequence[dict]) -> dict:
    claim = "Only the context controller solves some of the complicated tasks."
    measured = [
        r
        for r in results
        if _done(r)
        and _feasible(r)
        and (r.get("suite") or {}).get("task_class") not in SIMPLE_TASK_CLASSES
    ]
    free_names = [c for c in controller_order(measured) if c != CONTEXT_CONTROLLER]
    by_scenario: dict[str, dict[str, list[dict]]] = {}
    for record in measured:
        by_scenario.setdefault(record["key"]["scenario"], {}).setdefault(
            record["key"]["controller"], []
        ).append(record)
    compared = {
        s: c
        for s, c in by_scenario.items()
        if CONTEXT_CONTROLLER in c and any(name in c for name in free_names)
    }
    if not compared:
        return {
            "claim": claim,
            "verdict": NOT_MEASURED,
            "evidence": "no complicated task (task class other than 'free'; scenarios outside "
            "a suite, class 'other', do not count) was run by the context controller and a "
            "free-space controller",
        }
    only = sorted(
        s
        for s, c in compared.items()
        if any(r.get("success") for r in c[CONTEXT_CONTROLLER])
        and not any(r.get("success") for name in free_names for r in c.get(name, []))
    )
    solved_by_context = _pooled(
        [r for c in compared.values() for r in c[CONTEXT_CONTROLLER]], lambda r: r.get("success")
    )
    evidence = [
        f"{len(compared)} complicated tasks run by context and a free-space controller; "
        f"context solves {_fmt_rate(*solved_by_context)} of its episodes on them"
    ]
    if not only:
        evidence.append("no task is solved by context and by no free-space controller")
        return {"claim": claim, "verdict": NOT_HOLDING, "evidence": "; ".join(evidence)}
    context = _pooled(
        [r for s in only for r in compared[s][CONTEXT_CONTROLLER]], lambda r: r.get("success")
    )
    context_low = wilson_interval(*context)[0]
    separated, missing = True, []
    parts = [f"context {_fmt_rate(*context)}"]
    for name in free_names:
        records = [r for s in only for r in compared[s].get(name, [])]
        if not records:
            missing.append(name)
            continue
        free = _pooled(records, lambda r: r.get("success"))
        parts.append(f"{name} {_fmt_rate(*free)}")
        separated &= wilson_interval(*free)[1] < context_low
    evidence.append(
        f"solved by context and no free-space controller: {', '.join(only)} "
        f"(success on them, 95 % Wilson intervals: {'; '.join(parts)})"
    )
    if missing:
        evidence.append(f"not run on them: {', '.join(missing)}")
    if separated and not missing:
        verdict = HOLDING
    else:
        verdict = QUALIFIED
        if not separated:
            evidence.append("the intervals overlap: too few episodes to call it significant")
    return {"claim": claim, "verdict": verdict, "evidence": "; ".join(evidence)}


def _claim_no_cycling(results: Sequence[dict]) -> dict:
    claim = "The context controller shows no significant limit cycling or chatter (the others do)."
    rows = {row["controller"]: row for row in controller_rows(results)}
    context = rows.get(CONTEXT_CONTROLLER)
    if context is None or context["measured"] == 0:
        return {"claim": claim, "verdict": NOT_MEASURED, "evidence": "no context episodes done"}

    def describe(row: dict) -> str:
        return (
            f"{row['controller']}: limit cycles "
            f"{_fmt_rate(row['limit_cycle_episodes'], row['measured'])}, chatter "
            f"{_fmt_rate(row['chatter_episodes'], row['measured'])}"
        )

    def significant(row: dict) -> bool:
        return max(row["limit_cycle_ci_low"], row["chatter_ci_low"]) > SIGNIFICANT_RATE

    others = [row for name, row in rows.items() if name != CONTEXT_CONTROLLER and row["measured"]]
    evidence = [describe(context), *map(describe, others)]
    evidence.append(f"significant: the 95 % interval lies wholly above {SIGNIFICANT_RATE:.0%}")
    if significant(context):
        verdict = NOT_HOLDING
    else:
        qualifications = []
        if max(context["limit_cycle_ci_high"], context["chatter_ci_high"]) > SIGNIFICANT_RATE:
            qualifications.append(
                f"context's intervals reach above {SIGNIFICANT_RATE:.0%}: too few episodes to "
                "rule it out"
            )
        calm = [row["controller"] for row in others if not significant(row)]
        if not others:
            qualifications.append("no other controller was measured")
        elif calm:
            qualifications.append(f"nor do {', '.join(calm)}")
        verdict = QUALIFIED if qualifications else HOLDING
        evidence.extend(qualifications)
    return {"claim": claim, "verdict": verdict, "evidence": "; ".join(evidence)}


def _claim_rule_count(results: Sequence[dict]) -> dict:
    claim = (
        f"About 2^n = {RULES_CLAIMED} rules are needed per part, not 2^(2n) = {RULES_POSSIBLE} "
        f"(n = {CONTEXT_DIMENSIONS}, the orthogonal neighbourhood)."
    )
    rows = rules_rows(results)
    if not rows:
        return {"claim": claim, "verdict": NOT_MEASURED, "evidence": "no context episodes done"}
    # "About 2^n rather than 2^(2n)": nearer 2^n than 2^(2n) on a log scale.
    threshold = 2 ** (1.5 * CONTEXT_DIMENSIONS)
    evidence = [
        "rules per part: "
        + ", ".join(
            f"{r['shapes']} ({r['part']}): {r['rules']} for {r['contexts_met']} contexts "
            f"met in {r['tasks']} tasks"
            for r in rows
        )  # fmt: skip
    ]
    evidence.append(f"'about 2^n': at most 2^(1.5n) = {threshold:.1f}, nearer 2^n on a log scale")
    worst = max(r["rules"] for r in rows)
    if worst > threshold:
        verdict = NOT_HOLDING
    else:
        qualifications = []
        rising = [r["shapes"] for r in rows if r["learnt_in_last_episode"] > 0]
        if rising:
            qualifications.append(
                f"the learning curve still rises at the last task for {', '.join(rising)}"
            )
        if all(r["tasks"] < 3 for r in rows):
            qualifications.append("fewer than 3 tasks per part")
        verdict = QUALIFIED if qualifications else HOLDING
        evidence.extend(qualifications)
    return {"claim": claim, "verdict": verdict, "evidence": "; ".join(evidence)}


#: How each verdict is reached, as the report states it.
CLAIM_RULES = (
    "1: over the complicated tasks (task class not free; class 'other', outside a suite, not "
    "counted) run by context and a free-space controller: not holding when no task is solved "
    "by context and by no free-space controller; holding when some are and, pooled over them, "
    "context's 95 % interval lies wholly above every free-space controller's; else with "
    "qualifications.",
    "2: not holding when context's limit-cycle or chatter rate is significant (its 95 % "
    f"interval wholly above {SIGNIFICANT_RATE:.0%}); holding when neither is, both intervals "
    f"stay below {SIGNIFICANT_RATE:.0%} and every other controller's rate is significant; "
    "else with qualifications.",
    "3: per part, rules = known at the chain's start + distinct contexts learnt; not holding "
    f"when a part needs more than 2^(1.5n) = {2 ** (1.5 * CONTEXT_DIMENSIONS):.1f} (nearer "
    "2^(2n) than 2^n on a log scale); with qualifications when a part's learning curve still "
    "rises at its last task, or no part has 3 tasks; else holding.",
)


def claims(results: Sequence[dict]) -> list[dict]:
    """The paper's three claims, each ``{"number", "claim", "verdict",
    "evidence"}``, the verdict computed from the results (the rules are
    :data:`CLAIM_RULES`): ``holding``, ``not holding``, ``holding with
    qualifications``, or ``not measured`` when there are no episodes to
    judge it by."""
    return [
        {"number": number, **claim(results)}
        for number, claim in enumerate(
            (_claim_context_only, _claim_no_cycling, _claim_rule_count), start=1
        )
    ]


# ------------------------------------------------------------ the figures


def success_figure(rows: Sequence[dict]) -> Figure:
    """Success rate per controller with its 95 % Wilson interval
    (``rows`` from :func:`controller_rows`)."""
    figure = Figure(figsize=(6, 3.5), layout="constrained")
    ax = figure.add_subplot()
    names = [r["controller"] for r in rows]
    rates = np.array([r["success_rate"] for r in rows], dtype=float)
    low = np.array([r["success_ci_low"] for r in rows], dtype=float)
    high = np.array([r["success_ci_high"] for r in rows], dtype=float)
    x = np.arange(len(rows))
    ax.bar(x, np.nan_to_num(rates), color="#4c72b0")
    # matplotlib refuses a negative error bar: a bound a rounding off the
    # rate would be one.
    below = np.clip(np.nan_to_num(rates - low), 0.0, None)
    above = np.clip(np.nan_to_num(high - rates), 0.0, None)
    ax.errorbar(x, np.nan_to_num(rates), yerr=[below, above], fmt="none", ecolor="black", capsize=4)
    for i, r in enumerate(rows):
        ax.annotate(f"{r['successes']}/{r['measured']}", (i, 0.02), ha="center", color="white")
    ax.set_xticks(x, names)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title("Success per controller (95 % Wilson intervals)")
    return figure


def heatmap_figure(rows: Sequence[dict], by: str) -> Figure:
    """Success rate by ``by`` (rows) and controller (columns), each cell
    labelled ``successes/episodes``; grey where nothing was measured
    (``rows`` from :func:`breakdown_rows`)."""
    groups = sorted({r[by] for r in rows})
    controllers = [c for c in CONTROLLER_NAMES if any(r["controller"] == c for r in rows)]
    controllers += sorted({r["controller"] for r in rows} - set(controllers))
    rates = np.full((len(groups), len(controllers)), np.nan)
    labels = [["" for _ in controllers] for _ in groups]
    for r in rows:
        i, j = groups.index(r[by]), controllers.index(r["controller"])
        rates[i, j] = r["success_rate"]
        labels[i][j] = f"{r['successes']}/{r['measured']}"
    title = f"Success by {by.replace('_', ' ')} and controller"
    figure = Figure(figsize=_heatmap_size(title, groups, controllers), layout="constrained")
    ax = figure.add_subplot()
    ax.set_facecolor("#d9d9d9")
    image = ax.imshow(np.ma.masked_invalid(rates), cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    for i in range(len(groups)):
        for j in range(len(controllers)):
            ax.text(j, i, labels[i][j] or "n/a", ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(controllers)), controllers)
    ax.set_yticks(range(len(groups)), groups)
    ax.set_title(title)
    figure.colorbar(image, ax=ax, label="success rate")
    return figure


#: Inches a character takes at the default font size (10 pt), title (12 pt)
#: and cell labels, roughly: enough to size a figure by what it must show.
_CHARACTER_IN = 0.085


def _heatmap_size(title: str, groups: Sequence[str], controllers: Sequence[str]) -> tuple:
    """A heatmap's (width, height), in inches, from what it shows: the cells,
    the longest group name beside them, the colour bar, and a title that
    must fit above (with one controller a figure sized by cells alone
    clips its own title)."""
    labels = max((len(str(g)) for g in groups), default=0) * _CHARACTER_IN
    columns = max((len(c) for c in controllers), default=0) * _CHARACTER_IN
    cells = len(controllers) * max(1.3, columns + 0.3)
    width = max(labels + cells + 1.6, len(title) * _CHARACTER_IN * 1.2 + 0.6)
    # At least 5 inches: a narrower figure clipped the colour bar's labels.
    return (max(5.0, width), max(2.4, 1.2 + 0.45 * len(groups)))


def rules_figure(rows: Sequence[dict]) -> Figure:
    """Per part: contexts met and rules learnt, against 2^n and 2^(2n)
    (``rows`` from :func:`rules_rows`), a pair of horizontal bars per part,
    so that the paper's 30 parts stay readable."""
    figure = Figure(figsize=(6.5, 1.6 + 0.32 * len(rows)), layout="constrained")
    ax = figure.add_subplot()
    y = np.arange(len(rows))
    ax.barh(y - 0.2, [r["contexts_met"] for r in rows], 0.4, label="contexts met", color="#8da0cb")
    ax.barh(y + 0.2, [r["rules"] for r in rows], 0.4, label="rules (library size)", color="#fc8d62")
    ax.axvline(RULES_CLAIMED, color="green", linestyle="--", label=f"2^n = {RULES_CLAIMED}")
    ax.axvline(RULES_POSSIBLE, color="red", linestyle=":", label=f"2^(2n) = {RULES_POSSIBLE}")
    ax.set_yticks(y, [r["shapes"] or r["part"] for r in rows])
    ax.invert_yaxis()  # the table's order, top to bottom
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xlim(0, RULES_POSSIBLE * 1.5)
    ticks = [0, 1, 2, 4, 8, 16, 32, 64]
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.set_xlabel("count")
    ax.set_title("Context rules per part")
    figure.legend(fontsize=8, loc="outside lower center", ncol=4)
    return figure


#: Parts up to which the learning curve names each in its legend; beyond,
#: their lines are drawn faint and the median and range across parts bold.
LEGEND_PARTS = 8


def learning_curve_figure(rows: Sequence[dict]) -> Figure:
    """Rules against tasks done, one line per part, from the rules known at
    the start of its chain (``rows`` from :func:`learning_curve_rows`).
    With more than :data:`LEGEND_PARTS` parts, the lines go unnamed and the
    median and range across the parts are drawn over them."""
    from matplotlib.ticker import MaxNLocator

    figure = Figure(figsize=(6.5, 4), layout="constrained")
    ax = figure.add_subplot()
    parts = sorted({r["part"] for r in rows})
    named = len(parts) <= LEGEND_PARTS
    curves = []
    for part in parts:
        mine = [r for r in rows if r["part"] == part]
        start = mine[0]["rules"] - mine[0]["rules_learnt"]
        x = [0] + [r["tasks_done"] for r in mine]
        y = [start] + [r["rules"] for r in mine]
        curves.append(y)
        if named:
            ax.plot(x, y, marker="o", label=f"{mine[0]['shape']} ({part})")
        else:
            ax.plot(x, y, color="#8da0cb", alpha=0.45, linewidth=0.9)
    if not named:
        longest = max(len(c) for c in curves)
        x = np.arange(longest)
        # Per tasks done, over the parts whose chains are that long.
        values = [[c[i] for c in curves if len(c) > i] for i in x]
        ax.fill_between(x, [min(v) for v in values], [max(v) for v in values], color="#8da0cb",
                        alpha=0.2, label=f"range over {len(parts)} parts")  # fmt: skip
        ax.plot(x, [float(np.median(v)) for v in values], color="#1f3a93", linewidth=2.2,
                label="median part")  # fmt: skip
    ax.axhline(RULES_CLAIMED, color="green", linestyle="--", label=f"2^n = {RULES_CLAIMED}")
    ax.axhline(RULES_POSSIBLE, color="red", linestyle=":", label=f"2^(2n) = {RULES_POSSIBLE}")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylim(0, RULES_POSSIBLE * 1.1)
    ax.set_xlabel("tasks done (chain order)")
    ax.set_ylabel("rules (library size)")
    ax.set_title("Learning curve: rules as tasks accumulate")
    if rows:
        ax.legend(fontsize=8, loc="upper left", ncol=2 if named and len(parts) > 4 else 1)
    return figure


def _draw_world_changes(ax, scenario, record: dict) -> None:
    """A changing world on a trail: every obstacle a change brings, outlined
    in red and hatched; every obstacle a change takes away, outlined dashed;
    and each change made marked on the part's true path where it was then,
    with its time."""
    from matplotlib.patches import Polygon as PolygonPatch

    from drake_push.world_changes import obstacle_versions, world_states

    states = world_states(scenario)
    first, ever = states[0].obstacles, set().union(*(set(w.obstacles) for w in states))
    for obstacle in obstacle_versions(scenario):
        if obstacle not in first and obstacle in ever:
            ax.add_patch(PolygonPatch(obstacle.polygon.vertices, closed=True, facecolor="none",
                                      edgecolor="#c92a2a", hatch="///", linewidth=1.0, zorder=3))  # fmt: skip
    for obstacle in first:
        if any(obstacle not in w.obstacles for w in states):
            ax.add_patch(PolygonPatch(obstacle.polygon.vertices, closed=True, facecolor="white",
                                      edgecolor="#495057", linestyle="--", linewidth=1.0,
                                      zorder=3))  # fmt: skip
    trajectory = np.asarray(record.get("trajectory") or [], dtype=float)
    made = (record.get("world_changes") or {}).get("made") or []
    for k, (time, _pushes, what) in enumerate(made):
        if not trajectory.size:
            break
        row = trajectory[min(np.searchsorted(trajectory[:, 0], time), len(trajectory) - 1)]
        ax.plot(row[1], row[2], marker="*", markersize=11, color="#c92a2a", zorder=9,
                label="world changes" if k == 0 else None)  # fmt: skip
        ax.annotate(f"{time:.1f} s: {what.split(': ', 1)[-1]}", (row[1], row[2]),
                    xytext=(6, 6), textcoords="offset points", fontsize=7, color="#c92a2a",
                    zorder=9)  # fmt: skip


def trail_figure(record: dict, roots: Sequence[Path] = ()) -> Figure:
    """An episode's execution trail: the first plan and the last path
    followed against the part's true path, on the table and obstacles of
    its scenario file when that file can be found (else on bare axes); in a
    world that changes, the obstacles that come and go and where the part
    was at each change."""
    figure = Figure(figsize=(5, 5), layout="constrained")
    ax = figure.add_subplot()
    path = find_scenario_file(record, roots)
    if path is not None:
        from drake_push.planning.plots import plot_scene
        from drake_push.scenario import ScenarioError, load_scenario

        try:
            scenario = load_scenario(path)
        except ScenarioError:
            scenario = None
        if scenario is not None:
            plot_scene(ax, scenario)
            if scenario.changes:
                _draw_world_changes(ax, scenario, record)
            final = record.get("final_pose")
            if final:
                from matplotlib.patches import Polygon as PolygonPatch

                ax.add_patch(PolygonPatch(scenario.part.placed(final), closed=True,
                                          facecolor="none", edgecolor="black", linestyle="--",
                                          linewidth=1.2, zorder=6, label="final pose"))  # fmt: skip
    ax.set_aspect("equal")
    plan = np.asarray((record.get("plan") or {}).get("path") or [], dtype=float)
    if plan.size:
        ax.plot(plan[:, 0], plan[:, 1], color="#d6336c", linestyle="--", linewidth=1.5,
                label="first plan", zorder=7)  # fmt: skip
    final_plan = np.asarray(record.get("final_plan") or [], dtype=float)
    if final_plan.size and not np.array_equal(final_plan, plan):
        ax.plot(final_plan[:, 0], final_plan[:, 1], color="#7b3294", linestyle=":", linewidth=1.5,
                label="last path followed", zorder=7)  # fmt: skip
    trajectory = np.asarray(record.get("trajectory") or [], dtype=float)
    if trajectory.size:
        ax.plot(trajectory[:, 1], trajectory[:, 2], color="black", linewidth=1.2,
                label="true path", zorder=8)  # fmt: skip
    key = record["key"]
    ax.set_title(
        f"{key['scenario']}, {key['controller']}, seed {key['seed']}: "
        f"{'solved' if record.get('success') else record.get('stop_reason', 'not solved')}, "
        f"{record.get('pushes', 0)} pushes",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="best")
    return figure


# ------------------------------------------------------------ writing


def _cell(value) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.4g}"
    return str(value)


#: The columns of the tables that have no rows without context-controller
#: episodes, so that their CSV still says what it would hold (a header and
#: no rows, not an empty file); tests/test_report.py checks them against
#: the rows made from a results file with context episodes.
EMPTY_COLUMNS: dict[str, tuple[str, ...]] = {
    "rules": ("part", "shapes", "episodes", "tasks", "contexts_met", "known_at_start",
              "rules_learnt", "rules", "trials", "learning_time_s", "learnt_in_last_episode",
              "two_to_n", "two_to_2n"),
    "learning_curve": ("part", "shape", "tasks_done", "scenario", "seed", "order",
                       "rules_learnt", "rules"),
}  # fmt: skip


def rows_to_csv(rows: Sequence[dict], columns: Sequence[str] | None = None) -> str:
    """The rows as CSV text (columns in the first row's order; with no rows,
    a header of ``columns`` if given, else nothing)."""
    buffer = io.StringIO()
    fieldnames = list(rows[0]) if rows else list(columns or ())
    if fieldnames:
        writer = csv.DictWriter(buffer, fieldnames=fieldnames, lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(v) for k, v in row.items()})
    return buffer.getvalue()


def markdown_table(rows: Sequence[dict], columns: Sequence[tuple[str, str]] | None = None) -> str:
    """A Markdown table of ``rows``: ``columns`` are (header, field) pairs
    (default every field but ``*_ci_low``/``*_ci_high``); a field ``x_rate``
    is shown as a percentage with its interval."""
    if not rows:
        return "_none_\n"
    if columns is None:
        columns = [(f, f) for f in rows[0] if not f.endswith(("_ci_low", "_ci_high"))]
    lines = ["| " + " | ".join(h for h, _ in columns) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]  # fmt: skip
    for row in rows:
        cells = []
        for _, field in columns:
            if field.endswith("_rate"):
                prefix = field[: -len("_rate")]
                rate = row[field]
                cells.append(
                    "n/a"
                    if math.isnan(rate)
                    else f"{rate:.0%} [{row[prefix + '_ci_low']:.0%}, {row[prefix + '_ci_high']:.0%}]"
                )
            else:
                value = row[field]
                cells.append(f"{value:.3g}" if isinstance(value, float) and not math.isnan(value)
                             else ("n/a" if isinstance(value, float) else str(value)))  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _save_figure(figure: Figure, path: Path) -> None:
    write_atomically(path, lambda target: figure.savefig(target, dpi=110, format="png"))


CONTROLLER_COLUMNS = (
    ("controller", "controller"), ("episodes", "episodes"), ("done", "done"),
    ("crashed", "crashed"), ("failed", "failed"), ("infeasible", "infeasible"),
    ("success (95 % CI)", "success_rate"), ("mean pushes", "pushes_mean"),
    ("mean wall s", "wall_time_mean_s"), ("mean sim s", "sim_time_mean_s"),
    ("limit cycles (95 % CI)", "limit_cycle_rate"), ("chatter (95 % CI)", "chatter_rate"),
    ("traps met", "traps_met"), ("traps escaped", "traps_escaped"),
)  # fmt: skip


def _breakdown_columns(by: str) -> tuple:
    return ((by.replace("_", " "), by), ("controller", "controller"), ("done", "done"),
            ("crashed", "crashed"), ("failed", "failed"), ("success (95 % CI)", "success_rate"))  # fmt: skip


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 3600 else f"{seconds / 60:.1f} min"


def _cost_section(cost: list[dict], projection: list[dict], results: Sequence[dict]) -> list[str]:
    chains = chain_seconds(results)
    longest = max(chains.items(), key=lambda item: item[1], default=None)
    md = ["## What the sweep cost", "",
          "Worker time is the episodes' wall times summed, as measured on the sweep's workers "
          "(with whatever shared their machine); the trials are the context rules' learning; "
          "per push is the worker time less the trials, over the pushes made.", "",
          markdown_table(
              [{**r, "worker": _hours(r["worker_s"]), "learning": _hours(r["learning_s"]),
                "mean": f"{r['mean_s']:.1f} s", "per_push": f"{r['per_push_s']:.2f} s"}
               for r in cost],
              (("controller", "controller"), ("episodes", "episodes"), ("worker time", "worker"),
               ("of it trials", "learning"), ("mean per episode", "mean"), ("pushes", "pushes"),
               ("per push, trials aside", "per_push")),
          )]  # fmt: skip
    if longest is not None:
        md += [f"The longest chain of context episodes (one part's tasks, one after another: "
               f"its rules carry over) is {longest[0]}'s, {_hours(longest[1])}: no number of "
               "workers runs the sweep faster.", ""]  # fmt: skip
    md += [f"Projected wall time on W workers (machines x cores), "
           f"max(worker time / (W x {WORKER_EFFICIENCY:g}), longest chain), {WORKER_EFFICIENCY:g} "
           "being the efficiency measured with 2 workers against 1:", "",
           markdown_table(
               [{**r, "projected": _hours(r["projected_s"])} for r in projection],
               (("workers", "workers"), ("projected", "projected"), ("bound by", "bound_by")),
           )]  # fmt: skip
    return md


#: The tables, each written as ``NAME.csv``.
TABLE_NAMES = ("controllers", "by_task_class", "by_shape", "by_scenario", "rules",
               "learning_curve", "cost", "projection", "gallery", "claims")  # fmt: skip
#: The files a report writes whatever its results (the gallery's trails aside),
#: and the folder of its playbacks: what the CLI checks before any work.
REPORT_FILES = ("report.md", *(f"{name}.csv" for name in TABLE_NAMES), "success.png",
                "heatmap_task_class.png", "heatmap_shape.png", "rules.png", "learning_curve.png")  # fmt: skip
PLAYBACK_FOLDER = "playback"

#: Why a table can have no rows (the report says so in place of its CSV).
EMPTY_TABLE_REASONS = {
    "rules": "no context-controller episodes with a rule library",
    "learning_curve": "no context-controller episodes with a rule library",
    "gallery": "no done episodes to draw",
}


def write_report(
    results: Sequence[dict],
    out_dir: str | os.PathLike,
    *,
    source: str | os.PathLike | Sequence[str | os.PathLike] | None = None,
    roots: Sequence[str | os.PathLike] = (),
    playbacks: bool = False,
    progress=None,
    playback_failures: list[str] | None = None,
) -> Path:
    """Writes ``report.md``, its PNG figures and CSV tables into ``out_dir``.

    Args:
        results: records from :func:`load_results`.
        out_dir: the folder (made if missing).
        source: the results file (or files), named in the report; their
            folders are also searched for scenario files given by relative path.
        roots: more folders to look for the records' scenario files in.
        playbacks: also replay each gallery episode into a Meshcat playback
            (``playback/<episode>.html``, :mod:`drake_push.evaluation.playback`),
            checked against its record; this runs Drake, one episode each.
        progress: called with a line of text before each replay.
        playback_failures: each playback Drake failed to make (``episode:
            why``) is appended here; the report says why in its place.

    Returns:
        The path of ``report.md``. Every file is written whole or not at all.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    search = [Path(r) for r in roots] + [p.resolve().parent for p in _sources(source)]
    search.append(Path(__file__).resolve().parents[2])  # the project's own scenarios/
    tables = {
        "controllers": controller_rows(results),
        "by_task_class": breakdown_rows(results, "task_class"),
        "by_shape": breakdown_rows(results, "shape"),
        "by_scenario": breakdown_rows(results, "scenario"),
        "rules": rules_rows(results),
        "learning_curve": learning_curve_rows(results),
        "cost": cost_rows(results),
        "projection": projection_rows(results),
    }
    gallery = gallery_choices(results, search)
    verdicts = claims(results)
    tables["gallery"] = [
        {k: v for k, v in g.items() if k != "record"}
        | {"figure": f"trail_{g['episode']}.png", "playback": playback_command(g["record"])}
        for g in gallery
    ]
    tables["claims"] = verdicts
    unwritten = []
    for name, rows in tables.items():
        if rows or name in EMPTY_COLUMNS:
            # A table whose columns are known keeps its header with no rows
            # (scripts read the same files whatever the results held).
            write_text_atomically(out / f"{name}.csv", rows_to_csv(rows, EMPTY_COLUMNS.get(name)))
            continue
        # A table with no rows has no columns to write either: no file, and
        # not an earlier report's, which would describe other results.
        unwritten.append(f"`{name}.csv` ({EMPTY_TABLE_REASONS.get(name, 'no rows')})")
        (out / f"{name}.csv").unlink(missing_ok=True)

    figures = {
        "success.png": success_figure(tables["controllers"]),
        "heatmap_task_class.png": heatmap_figure(tables["by_task_class"], "task_class"),
        "heatmap_shape.png": heatmap_figure(tables["by_shape"], "shape"),
    }
    if tables["rules"]:
        figures["rules.png"] = rules_figure(tables["rules"])
        figures["learning_curve.png"] = learning_curve_figure(tables["learning_curve"])
    for g in gallery:
        figures[f"trail_{g['episode']}.png"] = trail_figure(g["record"], search)
    for name, figure in figures.items():
        _save_figure(figure, out / name)
    played = (
        _playbacks(gallery, results, source, search, out, progress, playback_failures)
        if playbacks
        else {}
    )

    md = ["# Evaluation report", ""]
    versions = sorted({str(r["key"].get("code_version", "?")) for r in results})
    md.append(
        f"{len(results)} episodes"
        + (" from " + ", ".join(f"`{p}`" for p in _sources(source)) if source else "")
        + f": {len({r['key']['scenario'] for r in results})} scenarios, "
        f"controllers {', '.join(controller_order(results)) or 'none'}, "
        f"seeds {', '.join(str(s) for s in sorted({r['key']['seed'] for r in results}))}; "
        f"code version {', '.join(versions) or 'unknown'}."
    )
    md += ["", "Rates are over the `done` episodes of feasible tasks; crashed and failed "
           "episodes are counted in their own columns. Intervals are 95 % Wilson score "
           "intervals. Every file here has its CSV twin (`*.csv`).", ""]  # fmt: skip
    if unwritten:
        md += ["Not written, having no rows: " + ", ".join(unwritten) + ".", ""]
    md += ["## The paper's claims", ""]
    for c in verdicts:
        md.append(f"{c['number']}. {c['claim']} **{c['verdict']}**: {c['evidence']}.")
    md += ["", "How the verdicts are reached (computed, not written by hand):", ""]
    md += [f"- {rule}" for rule in CLAIM_RULES]
    md += ["", "## Per controller", "", markdown_table(tables["controllers"], CONTROLLER_COLUMNS),
           "![Success per controller](success.png)", ""]  # fmt: skip
    for by, title in (("task_class", "task class"), ("shape", "shape")):
        md += [f"## By {title}", "", markdown_table(tables[f"by_{by}"], _breakdown_columns(by)),
               f"![Success by {title} and controller](heatmap_{by}.png)", ""]  # fmt: skip
    md += ["## Context rules per part", ""]
    if tables["rules"]:
        md += [
            f"Contexts met and rules learnt by the context controller per part, beside "
            f"2^n = {RULES_CLAIMED} and 2^(2n) = {RULES_POSSIBLE} (n = {CONTEXT_DIMENSIONS}, the "
            "orthogonal neighbourhood). Rules = known at the chain's start + distinct contexts "
            "learnt.",
            "",
            markdown_table(
                tables["rules"],
                (
                    ("part", "part"),
                    ("shapes", "shapes"),
                    ("tasks", "tasks"),
                    ("episodes", "episodes"),
                    ("contexts met", "contexts_met"),
                    ("rules", "rules"),
                    ("trials", "trials"),
                    ("2^n", "two_to_n"),
                    ("2^(2n)", "two_to_2n"),
                ),
            ),  # fmt: skip
            "![Rules per part](rules.png)",
            "",
            "### Learning curve",
            "",
            "![Rules as tasks accumulate](learning_curve.png)",
            "",
        ]
    else:
        md += ["Not measured: no context-controller episodes with a rule library.", ""]
    md += _cost_section(tables["cost"], tables["projection"], results)
    md += ["## Gallery of execution trails", "",
           "The first plan (dashed), the last path followed (dotted) and the part's true path "
           "(solid). Each episode's Meshcat playback is made by the command beside it (with the "
           "scenario file's own settings), or by `drake-push report --playbacks`, which replays "
           "it exactly (overrides and the rule library it started with) and checks the replay "
           "against the record.", ""]  # fmt: skip
    if not gallery:
        md += ["_no done episodes_", ""]
    for g in tables["gallery"]:
        md += [f"### {g['episode']}: {g['why']} by {g['controller']}", "",
               f"{'solved' if g['success'] else g['stop_reason']}, {g['pushes']} pushes, "
               f"task difficulty {g['difficulty']:g}.", "",
               f"![{g['episode']}]({g['figure']})", ""]  # fmt: skip
        if g["episode"] in played:
            md += [played[g["episode"]], ""]
        else:
            md += [f"    {g['playback']}", ""]
    broken = [r for r in results if not _done(r)]
    md += ["## Episodes that did not finish", ""]
    if broken:
        md += [f"- {episode_name(r)}: **{r.get('status')}**: {r.get('error', '')}" for r in broken]
    else:
        md.append("None: every episode finished.")
    md.append("")
    report = out / "report.md"
    write_text_atomically(report, "\n".join(md))
    return report
