"""The learned controller's action parameters chosen by measurement
(``drake-push tune``), as the paper chose its k = 4, l = 5, d = 2 cm.

A *candidate* is an action set: ``k`` contact points per edge, ``l`` push
directions within +/- 60 degrees of the edge's inward normal, and the push
length ``d`` (:func:`drake_push.control.actions.generate_actions`). Each
candidate's learned controller (its own forward table) is run on sample
tasks, for a few seeds each, within a budget of simulated time, and
measured as the paper measured its controllers:

* **success**: the true pose reached the scenario's goal tolerance within
  the budget;
* **pushes to the goal**: pushes of the successful episodes;
* **distance per push**: how far the part moved per push, in C-space with
  rotation weighted by the planner's rotation weight (m/rad), as the
  episode monitor measures a push's move;
* **successful pushes**: the fraction of the pushes that reduced the
  planner's distance to the goal (the navigation function of the first
  plan's grid, :meth:`~drake_push.planning.planner.GridPlanner.distance_to_goal`);
  the push that reaches the goal counts as one. The distance is the grid's
  (2 cm cells on the free tasks' first level), so a push shorter than a cell
  often leaves it unchanged: short pushes score lower here than their
  progress deserves.

Two evaluators:

* ``rollout``: the quasi-static rollout (:mod:`drake_push.control.rollout`)
  along the first plan's segments, with the scenario's noise and friction.
  It is free space: obstacles do not stop the part, so on a contact task it
  measures how well the candidate follows the plan, not the contact. Its
  clock: a push takes its travel (the 1.5 cm approach plus the push) at the
  pusher's push speed, and the lifted moves between pushes take no time (as
  the Drake world's ``run.skip_transit`` makes them); on the default tasks
  the paper's action set takes about 0.7 s a push in either.
* ``sim``: the Drake world (:func:`drake_push.sim.episode.run_episode`) with
  the budget as ``max_sim_time``; slower, so used to confirm the rollout's
  best few candidates and the paper's.

**The choice** (:func:`rank`): the highest success rate, then the fewest
mean pushes to the goal, then the most distance per push, then the higher
successful-push ratio; the candidate's ``(k, l, d)`` breaks any tie left
(smaller first, so the choice is unique). With ``sim`` the choice is made on
the Drake world's table. When every candidate succeeds, the rule prefers
longer pushes (fewer of them reach the goal): success within the budget is
what holds them back, so the budget and the tasks' tolerances matter.

Every episode is a pure function of (scenario, candidate, seed): the rollout
draws from ``np.random.default_rng([seed, crc32(scenario name)])`` (the same
numbers for every candidate: common random numbers sharpen the comparison),
the Drake world from the episode seed; the forward tables use table seed 0.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import sys
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_push.files import write_text_atomically
from drake_push.planning.planner import Planner, PlanResult
from drake_push.scenario import RANGES, ActionSettings, Scenario

# The controllers (drake_push.control) are imported where they are used:
# the command line builds this command's parser from the defaults below on
# every start, and ``drake-push plan`` must not load the control layer.

#: The default grid: the paper's values and their neighbours.
DEFAULT_POINTS_PER_EDGE = (2, 3, 4, 6)
DEFAULT_DIRECTIONS = (3, 5, 7)
DEFAULT_PUSH_LENGTHS = (0.01, 0.02, 0.03)
#: The default sample tasks: the paper's two free-table tasks and a contact task.
DEFAULT_SCENARIOS = ("l_shape_free_a", "l_shape_free_b", "wall_slide")
#: Seeds per (candidate, task) by default.
DEFAULT_SEEDS = 3
#: Simulated time per episode by default (s): the paper's action set needs
#: about 30 s on the default tasks (rollout and Drake world alike), so this
#: leaves room for a candidate four times as slow.
DEFAULT_BUDGET = 120.0
#: Candidates confirmed in the Drake world with ``sim`` (the paper's besides).
DEFAULT_CONFIRM = 3

#: The bounds a candidate must be within: more points or directions than
#: these only repeat near-identical pushes, and a push longer than 10 cm is
#: longer than the parts.
MAX_POINTS_PER_EDGE = int(RANGES["actions.points_per_edge"].high)
MAX_DIRECTIONS = int(RANGES["actions.directions"].high)
#: A candidate's push length, as the scenario loader allows it
#: (``actions.push_length``): a candidate is a scenario's action set.
MIN_PUSH_LENGTH = RANGES["actions.push_length"].low
MAX_PUSH_LENGTH = RANGES["actions.push_length"].high

#: The rollout's approach before each push (m), as
#: :func:`drake_push.control.rollout.execute_push` drives it.
APPROACH = 0.015

EVALUATORS = ("rollout", "sim")


class TuneError(ValueError):
    """Bad input to a tuning run (a parameter out of bounds, a task without
    a path): the command line reports it in one line, exit status 2."""


def check_candidate(points_per_edge: int, directions: int, push_length: float) -> None:
    """Raises :class:`TuneError` naming the first parameter out of its bounds."""
    if not (isinstance(points_per_edge, int) and 1 <= points_per_edge <= MAX_POINTS_PER_EDGE):
        raise TuneError(
            f"k (points per edge) must be an integer in 1..{MAX_POINTS_PER_EDGE}, "
            f"got {points_per_edge!r}"
        )
    if not (isinstance(directions, int) and 1 <= directions <= MAX_DIRECTIONS):
        raise TuneError(
            f"l (push directions) must be an integer in 1..{MAX_DIRECTIONS}, got {directions!r}"
        )
    if not (math.isfinite(push_length) and MIN_PUSH_LENGTH <= push_length <= MAX_PUSH_LENGTH):
        raise TuneError(
            f"d (push length, m) must be in [{MIN_PUSH_LENGTH:g}, {MAX_PUSH_LENGTH:g}], "
            f"got {push_length!r}"
        )


@dataclass(frozen=True, order=True)
class Candidate:
    """One action set: ``k`` points per edge, ``l`` directions, push length ``d`` (m)."""

    points_per_edge: int
    directions: int
    push_length: float

    def __post_init__(self) -> None:
        check_candidate(self.points_per_edge, self.directions, self.push_length)

    @property
    def label(self) -> str:
        return f"k={self.points_per_edge} l={self.directions} d={self.push_length * 100:g}cm"

    def actions(self, base: ActionSettings | None = None) -> ActionSettings:
        """This candidate's action set: ``base`` (a scenario's ``actions``;
        default the paper's) with its ``k``, ``l`` and ``d``."""
        return dataclasses.replace(
            base or ActionSettings(),
            points_per_edge=self.points_per_edge,
            directions=self.directions,
            push_length=self.push_length,
        )

    @property
    def overrides(self) -> tuple[str, ...]:
        """The scenario overrides that run this action set (``--set``), e.g.
        ``("actions.points_per_edge=3", "actions.directions=7", "actions.push_length=0.03")``."""
        return (
            f"actions.points_per_edge={self.points_per_edge}",
            f"actions.directions={self.directions}",
            f"actions.push_length={self.push_length:g}",
        )


#: The paper's action set (the learned controller's defaults,
#: ``drake_push.control.factory.PAPER_*``; a test checks they agree).
PAPER = Candidate(4, 5, 0.02)


def grid(
    points_per_edge: Sequence[int] = DEFAULT_POINTS_PER_EDGE,
    directions: Sequence[int] = DEFAULT_DIRECTIONS,
    push_lengths: Sequence[float] = DEFAULT_PUSH_LENGTHS,
) -> list[Candidate]:
    """Every combination, sorted, duplicates dropped.

    >>> [c.label for c in grid([2, 4], [5], [0.02])]
    ['k=2 l=5 d=2cm', 'k=4 l=5 d=2cm']
    """
    return sorted(
        {
            Candidate(k, n, float(d))
            for k in points_per_edge
            for n in directions
            for d in push_lengths
        }
    )


@dataclass(frozen=True)
class EpisodeMeasure:
    """One episode of one candidate.

    Attributes:
        evaluator: ``rollout`` or ``sim``.
        scenario: the task's name.
        candidate: the action set.
        seed: the episode's seed.
        actions: the size of the candidate's action set for this part.
        success: reached the goal within the budget.
        pushes: pushes made within the budget.
        successful_pushes: of those, the ones that reduced the planner's
            distance to the goal (the one reaching the goal counts).
        distance: total move of the part over the pushes (m, rotation weighted).
        sim_time_s: simulated time used (the rollout's is its clock).
        stop_reason: why it ended.
        final_error: position (m) and angle (rad) from the goal at the end.
    """

    evaluator: str
    scenario: str
    candidate: Candidate
    seed: int
    actions: int
    success: bool
    pushes: int
    successful_pushes: int
    distance: float
    sim_time_s: float
    stop_reason: str
    final_error: tuple[float, float]


@dataclass(frozen=True)
class CandidateRow:
    """A candidate's measures over its episodes (one row of the table).

    Attributes:
        candidate: the action set.
        evaluator: which evaluator measured it.
        episodes: how many episodes.
        actions: the size of its action set on each task's part (the
            tasks' order; points a pusher cannot reach are left out).
        success_rate: fraction of the episodes that reached the goal.
        pushes_to_goal: mean pushes of the successful episodes (``nan``: none).
        distance_per_push: total move over total pushes (m).
        successful_push_ratio: successful pushes over pushes.
        sim_time_s: mean simulated time per episode (s).
    """

    candidate: Candidate
    evaluator: str
    episodes: int
    actions: tuple[int, ...]
    success_rate: float
    pushes_to_goal: float
    distance_per_push: float
    successful_push_ratio: float
    sim_time_s: float

    def sort_key(self) -> tuple:
        """The choice's rule as a key: smaller is better (see the module)."""
        pushes = self.pushes_to_goal if math.isfinite(self.pushes_to_goal) else math.inf
        return (
            -self.success_rate,
            pushes,
            -self.distance_per_push,
            -self.successful_push_ratio,
            self.candidate,
        )


def summarise(measures: Sequence[EpisodeMeasure]) -> list[CandidateRow]:
    """One row per candidate (and evaluator), in the candidates' order."""
    groups: dict[tuple[Candidate, str], list[EpisodeMeasure]] = {}
    for m in measures:
        groups.setdefault((m.candidate, m.evaluator), []).append(m)
    rows = []
    for (candidate, evaluator), group in sorted(groups.items()):
        pushes = sum(m.pushes for m in group)
        solved = [m.pushes for m in group if m.success]
        rows.append(
            CandidateRow(
                candidate=candidate,
                evaluator=evaluator,
                episodes=len(group),
                actions=tuple({m.scenario: m.actions for m in group}.values()),
                success_rate=sum(m.success for m in group) / len(group),
                pushes_to_goal=float(np.mean(solved)) if solved else math.nan,
                distance_per_push=sum(m.distance for m in group) / pushes if pushes else 0.0,
                successful_push_ratio=(
                    sum(m.successful_pushes for m in group) / pushes if pushes else 0.0
                ),
                sim_time_s=float(np.mean([m.sim_time_s for m in group])),
            )
        )
    return rows


def rank(rows: Sequence[CandidateRow]) -> list[CandidateRow]:
    """The rows best first, by the stated rule (:meth:`CandidateRow.sort_key`)."""
    return sorted(rows, key=CandidateRow.sort_key)


@dataclass
class _Task:
    """A sample task and what every candidate's episodes on it share."""

    scenario: Scenario
    plan: PlanResult
    planner: Planner
    rng_word: int = field(init=False)

    def __post_init__(self) -> None:
        # A stable word per task: the same task draws the same numbers in
        # every process (``hash`` of a str is salted per process).
        self.rng_word = zlib.crc32(self.scenario.name.encode())

    @property
    def name(self) -> str:
        return self.scenario.name


def prepare_task(scenario: Scenario) -> _Task:
    """Plans ``scenario`` once and completes its navigation function, so the
    planner's distance to the goal is a pure function of the pose.

    Raises:
        TuneError: the planner finds no path (a tuning task must have one).
    """
    planner = Planner(scenario)
    plan = planner.first_plan()
    if not plan.feasible:
        raise TuneError(f"{scenario.name}: no path to tune on: {plan.message}")
    planner.active.complete()
    return _Task(scenario, plan, planner)


def _controller(task: _Task, candidate: Candidate):
    from drake_push.control.factory import make_controller

    scenario = task.scenario
    return make_controller(
        "learned",
        scenario.part,
        scenario.physics.friction.pusher_part,
        scenario.pusher.radius,
        0,
        candidate.actions(scenario.actions),
    )


def _progress(distances: Sequence[float], success: bool) -> int:
    """Pushes that reduced the planner's distance to the goal, from the
    distance before the first push and after each; with ``success`` the
    last push reached the goal and counts, whatever its cell's distance
    (the goal's own cell may be blocked, in contact)."""
    steps = list(zip(distances[:-1], distances[1:]))
    if success and steps:
        return sum(after < before for before, after in steps[:-1]) + 1
    return sum(after < before for before, after in steps)


def _moves(poses: np.ndarray, rotation_weight: float) -> float:
    """Total move over consecutive poses (m, rotation weighted), as the
    episode monitor measures a push's."""
    steps = np.diff(np.asarray(poses, dtype=np.float64), axis=0)
    turns = np.abs((steps[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    return float((np.linalg.norm(steps[:, :2], axis=1) + rotation_weight * turns).sum())


def measure_rollout(task: _Task, candidate: Candidate, seed: int, budget: float) -> EpisodeMeasure:
    """One rollout episode of ``candidate`` on ``task`` within ``budget`` s.

    The rollout runs until the goal or a push cap that the budget cannot
    exceed, and is then cut at the budget: the rollout draws its numbers in
    push order, so the cut run is the one a budgeted run would have made.
    """
    from drake_push.control.rollout import pose_error, rollout

    scenario = task.scenario
    controller = _controller(task, candidate)
    speed = scenario.pusher.push_speed
    shortest = (APPROACH + controller.min_scale * candidate.push_length) / speed
    cap = min(scenario.run.max_pushes, int(math.ceil(budget / shortest)) + 1)
    tolerance = (scenario.tolerance.position, scenario.tolerance.angle)
    run = rollout(
        scenario.part,
        controller,
        task.plan.segments,
        np.random.default_rng([int(seed), task.rng_word]),
        noise=scenario.noise,
        mu_contact=scenario.physics.friction.pusher_part,
        pusher_radius=scenario.pusher.radius,
        tolerance=tolerance,
        max_pushes=cap,
    )
    durations = np.array([(APPROACH + np.hypot(a.dx, a.dy)) / speed for a in run.actions])
    clock = np.cumsum(durations)
    pushes = int(np.searchsorted(clock, budget, side="right"))
    poses = run.poses[: pushes + 1]
    success = run.success and pushes == run.pushes
    if success:
        reason = "success"
    elif pushes == scenario.run.max_pushes:
        reason = "max_pushes"
    else:  # the cap is past the budget, so the budget ended it
        reason = "max_sim_time"
    distances = [task.planner.active.distance_to_goal(p) for p in poses]
    return EpisodeMeasure(
        evaluator="rollout",
        scenario=task.name,
        candidate=candidate,
        seed=int(seed),
        actions=len(controller.table.actions),
        success=bool(success),
        pushes=pushes,
        successful_pushes=_progress(distances, success),
        distance=_moves(poses, task.planner.rotation_weight),
        sim_time_s=float(clock[pushes - 1]) if pushes else 0.0,
        stop_reason=reason,
        final_error=pose_error(poses[-1], run.goal),
    )


def measure_sim(task: _Task, candidate: Candidate, seed: int, budget: float) -> EpisodeMeasure:
    """One Drake-world episode of ``candidate``'s learned controller on
    ``task`` with ``budget`` s of simulated time.

    The per-push record (the planner's distance after each push, and each
    push's move) is the episode monitor's log, ``result.episode_log``.
    """
    from drake_push.sim.diagram import make_diagram
    from drake_push.sim.episode import run_episode

    scenario = task.scenario
    controller = _controller(task, candidate)
    handles = make_diagram(scenario, controller="learned", seed=int(seed),
                           controllers={"learned": controller})  # fmt: skip
    result = run_episode(scenario, handles=handles, max_sim_time=budget)
    log = result.episode_log
    start = task.planner.active.distance_to_goal(scenario.start)
    distance = float(sum(log.moves))
    if result.success:
        # The monitor ends the run on the goal without adding the last push
        # to its lists: its move is from the pose after the one before.
        previous = log.last_pose if log.last_pose is not None else scenario.start
        distance += _moves(np.array([previous, result.final_pose]), task.planner.rotation_weight)
    # A success adds the goal-reaching push (its distance is never looked up).
    distances = [start, *log.distances] + ([0.0] if result.success else [])
    return EpisodeMeasure(
        evaluator="sim",
        scenario=task.name,
        candidate=candidate,
        seed=int(seed),
        actions=len(controller.table.actions),
        success=bool(result.success),
        pushes=int(result.pushes),
        successful_pushes=_progress(distances, result.success),
        distance=distance,
        sim_time_s=float(result.sim_time_s),
        stop_reason=result.stop_reason,
        final_error=(result.final_error["position"], result.final_error["angle"]),
    )


MEASURES: dict[str, Callable[[_Task, Candidate, int, float], EpisodeMeasure]] = {
    "rollout": measure_rollout,
    "sim": measure_sim,
}


def evaluate(
    tasks: Sequence[_Task],
    candidates: Sequence[Candidate],
    seeds: Sequence[int],
    budget: float,
    evaluator: str = "rollout",
    progress: Callable[[str], None] | None = None,
) -> list[EpisodeMeasure]:
    """Every (candidate, task, seed) episode with one evaluator, in that order."""
    measure = MEASURES[evaluator]
    total = len(candidates) * len(tasks) * len(seeds)
    done, started, out = 0, time.perf_counter(), []
    for candidate in candidates:
        for task in tasks:
            for seed in seeds:
                out.append(measure(task, candidate, seed, budget))
                done += 1
            if progress is not None:
                elapsed = time.perf_counter() - started
                left = elapsed / done * (total - done)
                solved = sum(m.success for m in out[-len(seeds) :])
                progress(
                    f"{evaluator}: {candidate.label} on {task.name}: {solved}/{len(seeds)} "
                    f"reached the goal ({done}/{total} episodes, about {left:.0f} s left)"
                )
    return out


@dataclass(frozen=True)
class TuneResult:
    """A tuning run: its episodes, tables, the choice and the paper's place.

    Attributes:
        measures: every episode, rollout first.
        rollout: the rollout's rows, best first.
        sim: the Drake world's rows, best first (empty without ``sim``).
        choice: the best row of the deciding table (``sim``'s if any).
        paper: the paper's row in that table.
        settings: what was run (tasks, seeds, budget, grid).
    """

    measures: tuple[EpisodeMeasure, ...]
    rollout: tuple[CandidateRow, ...]
    sim: tuple[CandidateRow, ...]
    choice: CandidateRow
    paper: CandidateRow
    settings: dict

    @property
    def deciding(self) -> tuple[CandidateRow, ...]:
        return self.sim or self.rollout

    @property
    def paper_wins(self) -> bool:
        return self.choice.candidate == PAPER

    def verdict(self) -> str:
        """One sentence: does the paper's action set win here?"""
        table = "Drake-world" if self.sim else "rollout"
        paper, choice = self.paper, self.choice
        place = [r.candidate for r in self.deciding].index(PAPER) + 1
        if self.paper_wins:
            return (
                f"The paper's k=4, l=5, d=2 cm wins here too ({table} table, "
                f"{_measures_text(paper)})."
            )
        return (
            f"The paper's k=4, l=5, d=2 cm does not win here: it ranks {place} of "
            f"{len(self.deciding)} in the {table} table ({_measures_text(paper)}), against the "
            f"choice {choice.candidate.label} ({_measures_text(choice)})."
        )


def _measures_text(row: CandidateRow) -> str:
    pushes = f"{row.pushes_to_goal:.1f}" if math.isfinite(row.pushes_to_goal) else "-"
    return (
        f"success {row.success_rate:.0%}, {pushes} pushes to the goal, "
        f"{row.distance_per_push * 100:.2f} cm per push, "
        f"{row.successful_push_ratio:.0%} successful pushes"
    )


def tune(
    scenarios: Sequence[Scenario],
    candidates: Sequence[Candidate],
    seeds: int = DEFAULT_SEEDS,
    budget: float = DEFAULT_BUDGET,
    sim: bool = False,
    confirm: int = DEFAULT_CONFIRM,
    progress: Callable[[str], None] | None = None,
) -> TuneResult:
    """Measures ``candidates`` on ``scenarios`` and chooses one.

    The paper's candidate is always measured (added to the grid if it is not
    in it), so the report can say where it stands.

    Args:
        scenarios: the sample tasks (each must have a path).
        candidates: the grid.
        seeds: seeds ``0 .. seeds - 1`` per candidate and task.
        budget: simulated time per episode (s).
        sim: confirm the rollout's best ``confirm`` and the paper's in the
            Drake world, and choose on that table.
        confirm: how many of the rollout's best to confirm.
        progress: called with a line of text as episodes finish.

    Raises:
        TuneError: no candidates, no scenarios, a bad seed count or budget,
            or a task without a path.
    """
    if not scenarios:
        raise TuneError("tune needs at least one scenario")
    if not candidates:
        raise TuneError("tune needs at least one candidate")
    if seeds < 1:
        raise TuneError(f"seeds must be at least 1, got {seeds}")
    if not (math.isfinite(budget) and budget > 0):
        raise TuneError(f"budget must be a positive number of seconds, got {budget}")
    if confirm < 1:
        raise TuneError(f"confirm must be at least 1, got {confirm}")
    candidates = sorted(set(candidates) | {PAPER})
    tasks = [prepare_task(s) for s in scenarios]
    seed_list = list(range(seeds))
    measures = evaluate(tasks, candidates, seed_list, budget, "rollout", progress)
    rollout_rows = rank(summarise(measures))
    sim_rows: list[CandidateRow] = []
    if sim:
        chosen = [r.candidate for r in rollout_rows[:confirm]]
        confirmed = sorted(set(chosen) | {PAPER})
        sim_measures = evaluate(tasks, confirmed, seed_list, budget, "sim", progress)
        measures = measures + sim_measures
        sim_rows = rank(summarise(sim_measures))
    deciding = sim_rows or rollout_rows
    paper = next(r for r in deciding if r.candidate == PAPER)
    return TuneResult(
        measures=tuple(measures),
        rollout=tuple(rollout_rows),
        sim=tuple(sim_rows),
        choice=deciding[0],
        paper=paper,
        settings={
            "scenarios": [s.name for s in scenarios],
            "seeds": seed_list,
            "budget_s": float(budget),
            "candidates": len(candidates),
            "evaluators": ["rollout", "sim"] if sim else ["rollout"],
            "confirm": confirm if sim else 0,
        },
    )


CSV_FIELDS = (
    "evaluator",
    "rank",
    "k",
    "l",
    "d_m",
    "actions",
    "episodes",
    "success_rate",
    "pushes_to_goal",
    "distance_per_push_m",
    "successful_push_ratio",
    "sim_time_s",
    "chosen",
    "paper",
)


def to_csv(result: TuneResult) -> str:
    """The tables as CSV, one row per (evaluator, candidate), best first."""
    stream = io.StringIO()
    writer = csv.writer(stream, lineterminator="\n")
    writer.writerow(CSV_FIELDS)
    for evaluator, rows in (("rollout", result.rollout), ("sim", result.sim)):
        for place, row in enumerate(rows, 1):
            c = row.candidate
            writer.writerow([
                evaluator, place, c.points_per_edge, c.directions, f"{c.push_length:g}",
                _sizes(row), row.episodes, f"{row.success_rate:.6g}",
                "" if math.isnan(row.pushes_to_goal) else f"{row.pushes_to_goal:.6g}",
                f"{row.distance_per_push:.6g}", f"{row.successful_push_ratio:.6g}",
                f"{row.sim_time_s:.6g}",
                int(rows is result.deciding and row is result.choice), int(c == PAPER),
            ])  # fmt: skip
    return stream.getvalue()


def _sizes(row: CandidateRow) -> str:
    """The action-set sizes per task, ``120/120/80``."""
    return "/".join(str(n) for n in row.actions)


def _table(rows: Sequence[CandidateRow], choice: CandidateRow | None) -> list[str]:
    lines = [
        "| rank | k | l | d (cm) | actions per task | episodes | success | pushes to goal "
        "| cm per push | successful pushes | sim time (s) |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for place, row in enumerate(rows, 1):
        c = row.candidate
        marks = (" **choice**" if row is choice else "") + (" (paper)" if c == PAPER else "")
        pushes = f"{row.pushes_to_goal:.1f}" if math.isfinite(row.pushes_to_goal) else "-"
        lines.append(
            f"| {place}{marks} | {c.points_per_edge} | {c.directions} | {c.push_length * 100:g} "
            f"| {_sizes(row)} | {row.episodes} | {row.success_rate:.0%} | {pushes} "
            f"| {row.distance_per_push * 100:.2f} | {row.successful_push_ratio:.0%} "
            f"| {row.sim_time_s:.1f} |"
        )
    return lines


def to_markdown(result: TuneResult, command: str | None = None) -> str:
    """The report: settings, the rule, the tables and the verdict."""
    s = result.settings
    lines = [
        "# The learned controller's action parameters, by measurement",
        "",
        f"Tasks: {', '.join(s['scenarios'])}; seeds {s['seeds'][0]}..{s['seeds'][-1]}; "
        f"budget {s['budget_s']:g} s of simulated time per episode; "
        f"{s['candidates']} candidates (k points per edge, l directions within +/- 60 deg "
        "of the edge normal, push length d).",
    ]
    if command:
        lines += ["", f"Command: `{command}`"]
    lines += [
        "",
        "Rule: the highest success rate, then the fewest pushes to the goal (mean over the "
        "successful episodes), then the most distance per push (m, rotation weighted by the "
        "planner's m/rad), then the higher ratio of successful pushes (pushes that reduced the "
        "planner's distance to the goal)"
        + (
            "; chosen on the Drake-world table, among the rollout's best and the paper's."
            if result.sim
            else "."
        ),
        "",
        f"**Choice: {result.choice.candidate.label}.** {result.verdict()}",
        "",
        "To run it (a scenario's `actions`, or on the command line): `"
        + " ".join(f"--set {o}" for o in result.choice.candidate.overrides)
        + "`.",
        "",
        "## Quasi-static rollout (free space, the plan's segments)",
        "",
        *_table(result.rollout, result.choice if not result.sim else None),
    ]
    if result.sim:
        lines += ["", "## Drake world", "", *_table(result.sim, result.choice)]
    return "\n".join(lines) + "\n"


#: The files :func:`write_reports` writes in its folder.
REPORT_FILES = ("tune.md", "tune.csv", "tune_episodes.csv")


def write_reports(result: TuneResult, folder: Path, command: str | None = None) -> list[Path]:
    """Writes ``tune.md``, ``tune.csv`` (the tables) and
    ``tune_episodes.csv`` (every episode) into ``folder``, each whole or not
    at all."""
    folder.mkdir(parents=True, exist_ok=True)
    episodes = io.StringIO()
    writer = csv.writer(episodes, lineterminator="\n")
    writer.writerow(["evaluator", "scenario", "k", "l", "d_m", "seed", "actions", "success",
                     "pushes", "successful_pushes", "distance_m", "sim_time_s", "stop_reason",
                     "final_position_error_m", "final_angle_error_rad"])  # fmt: skip
    for m in result.measures:
        c = m.candidate
        writer.writerow([
            m.evaluator, m.scenario, c.points_per_edge, c.directions, f"{c.push_length:g}",
            m.seed, m.actions, int(m.success), m.pushes, m.successful_pushes,
            f"{m.distance:.6g}", f"{m.sim_time_s:.6g}", m.stop_reason,
            f"{m.final_error[0]:.6g}", f"{m.final_error[1]:.6g}",
        ])  # fmt: skip
    outputs = {
        folder / "tune.md": to_markdown(result, command),
        folder / "tune.csv": to_csv(result),
        folder / "tune_episodes.csv": episodes.getvalue(),
    }
    for path, text in outputs.items():
        write_text_atomically(path, text)
    return list(outputs)


def stderr_progress(line: str) -> None:
    """A progress line on stderr."""
    print(f"[tune {time.strftime('%H:%M:%S')}] {line}", file=sys.stderr, flush=True)


__all__ = [
    "DEFAULT_BUDGET",
    "DEFAULT_DIRECTIONS",
    "DEFAULT_POINTS_PER_EDGE",
    "DEFAULT_PUSH_LENGTHS",
    "DEFAULT_SCENARIOS",
    "DEFAULT_SEEDS",
    "PAPER",
    "Candidate",
    "TuneError",
    "CandidateRow",
    "EpisodeMeasure",
    "TuneResult",
    "check_candidate",
    "evaluate",
    "grid",
    "measure_rollout",
    "measure_sim",
    "rank",
    "summarise",
    "to_csv",
    "to_markdown",
    "tune",
    "write_reports",
]
