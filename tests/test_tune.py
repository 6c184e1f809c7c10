"""``drake-push tune``: the learned controller's action grid measured on a
tiny grid (k in {2, 4}, l in {3, 5}, d = 2 cm) with the rollout on one short
free-table task, and one Drake-world episode of the paper's action set."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from pathlib import Path

import pytest

from drake_push.cli import main
from drake_push.control import factory
from drake_push.evaluation import tune
from drake_push.evaluation.tune import PAPER, Candidate, CandidateRow
from drake_push.scenario import load_scenario

from . import golden
from .conftest import ROOT

#: A short free-table task for the L (about 15 pushes with 2 cm pushes).
SHORT_TASK = """\
name: tune_short
bounds: [-0.10, -0.10, 0.30, 0.30]
object:
  shape: L
  height: 0.03
  mass: 0.2
start: [0.14, 0.10, 0.4]
goal: [0.0, 0.0, 0.0]
tolerance:
  position: 0.01
  angle: 0.1
"""
TINY_GRID = tune.grid([2, 4], [3, 5], [0.02])
SEEDS = 2
BUDGET = 40.0


@pytest.fixture(scope="module")
def short_task(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tune") / "tune_short.yaml"
    path.write_text(SHORT_TASK)
    return path


@pytest.fixture(scope="module")
def tiny(short_task) -> tune.TuneResult:
    return tune.tune([load_scenario(short_task)], TINY_GRID, seeds=SEEDS, budget=BUDGET)


def test_the_paper_set_is_the_controllers_default():
    assert (PAPER.points_per_edge, PAPER.directions, PAPER.push_length) == (
        factory.PAPER_POINTS_PER_EDGE,
        factory.PAPER_DIRECTIONS,
        factory.PAPER_PUSH_LENGTH,
    )
    # The default table is the paper's 120 actions for the L.
    from drake_push.shapes import shape

    default = factory.make_controller("learned", shape("L"))
    assert len(default.table.actions) == 120


def test_the_table_has_one_row_per_candidate(tiny):
    assert len(TINY_GRID) == 4 and PAPER in TINY_GRID
    assert sorted(r.candidate for r in tiny.rollout) == TINY_GRID
    assert tiny.sim == ()
    for row in tiny.rollout:
        assert row.episodes == SEEDS
        assert 0.0 <= row.success_rate <= 1.0
        assert 0.0 <= row.successful_push_ratio <= 1.0
        assert row.distance_per_push > 0
        # k points on each of the L's 6 edges, l directions, less the unreachable.
        (size,) = row.actions
        assert 0 < size <= 6 * row.candidate.points_per_edge * row.candidate.directions
    assert len(tiny.measures) == len(TINY_GRID) * SEEDS
    for m in tiny.measures:
        assert 0 <= m.successful_pushes <= m.pushes
        assert m.sim_time_s <= BUDGET
        assert m.success == (m.stop_reason == "success")
        if m.success:
            assert m.final_error[0] <= 0.01 and m.final_error[1] <= 0.1
    # The markdown and CSV tables have the same rows.
    rows = list(csv.DictReader(io.StringIO(tune.to_csv(tiny))))
    assert len(rows) == len(TINY_GRID)
    assert sum(int(r["chosen"]) for r in rows) == 1 and sum(int(r["paper"]) for r in rows) == 1
    markdown = tune.to_markdown(tiny)
    assert (
        sum(line.startswith("| ") and "**choice**" in line for line in markdown.splitlines()) == 1
    )
    assert markdown.count("(paper)") == 1


def test_the_numbers_are_reproducible(tiny, short_task):
    task = tune.prepare_task(load_scenario(short_task))
    again = tune.evaluate([task], TINY_GRID, list(range(SEEDS)), BUDGET)
    assert again == list(tiny.measures)
    # Another seed is another episode.
    other = tune.measure_rollout(task, PAPER, SEEDS, BUDGET)
    assert other != next(m for m in tiny.measures if m.candidate == PAPER and m.seed == 0)


def _finite(value: float) -> float:
    return value if math.isfinite(value) else math.inf


def test_the_choice_follows_the_stated_rule_on_the_table(tiny):
    rows = list(tiny.rollout)
    left = [r for r in rows if r.success_rate == max(r.success_rate for r in rows)]
    fewest = min(_finite(r.pushes_to_goal) for r in left)
    left = [r for r in left if _finite(r.pushes_to_goal) == fewest]
    farthest = max(r.distance_per_push for r in left)
    left = [r for r in left if r.distance_per_push == farthest]
    assert tiny.choice is rows[0]
    assert tiny.choice in left
    assert sum(r.candidate == tiny.choice.candidate for r in rows) == 1


def _row(candidate: Candidate, success: float, pushes: float, per_push: float, ratio: float):
    return CandidateRow(candidate, "rollout", 4, (100,), success, pushes, per_push, ratio, 30.0)


def test_the_rule_orders_success_then_pushes_then_distance_then_ratio():
    a, b, c, d, e = (Candidate(k, 5, 0.02) for k in (1, 2, 3, 6, 8))
    rows = [
        _row(a, 0.5, 10.0, 0.03, 0.9),  # fewest pushes, but less success
        _row(b, 1.0, 40.0, 0.01, 0.9),
        _row(c, 1.0, 30.0, 0.01, 0.2),  # fewer pushes than b: before it
        _row(d, 1.0, 30.0, 0.02, 0.1),  # same pushes as c, farther per push: first
        _row(e, 0.0, math.nan, 0.05, 1.0),  # nothing solved: last
    ]
    assert [r.candidate for r in tune.rank(rows)] == [d, c, b, a, e]
    # A full tie falls to the smaller (k, l, d).
    tied = [_row(b, 1.0, 30.0, 0.02, 0.5), _row(a, 1.0, 30.0, 0.02, 0.5)]
    assert tune.rank(tied)[0].candidate == a


def test_the_verdict_names_the_paper_and_the_gap():
    other = Candidate(6, 7, 0.03)
    rows = tune.rank([_row(other, 1.0, 20.0, 0.025, 0.8), _row(PAPER, 1.0, 30.0, 0.018, 0.7)])
    result = tune.TuneResult((), tuple(rows), (), rows[0], rows[1], {})
    assert not result.paper_wins
    verdict = result.verdict()
    assert "does not win" in verdict and "ranks 2 of 2" in verdict
    assert "30.0 pushes" in verdict and "20.0 pushes" in verdict and other.label in verdict
    won = dataclasses.replace(result, choice=rows[1], rollout=(rows[1], rows[0]))
    assert won.paper_wins and "wins here too" in won.verdict()


def test_the_paper_set_is_measured_even_off_the_grid(short_task):
    result = tune.tune([load_scenario(short_task)], [Candidate(2, 3, 0.02)], seeds=1, budget=8.0)
    assert sorted(r.candidate for r in result.rollout) == sorted([Candidate(2, 3, 0.02), PAPER])
    assert result.paper.candidate == PAPER
    assert "k=4, l=5, d=2 cm" in result.verdict()


def test_the_command_writes_the_tables(short_task, tmp_path, capsys):
    out = tmp_path / "tuned"
    code = main(["tune", str(short_task), "--k", "2", "--l", "3", "--d", "0.02", "--seeds", "1",
                 "--budget", "8", "--out", str(out), "--quiet"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0
    assert "**Choice:" in captured.out and "k=4, l=5, d=2 cm" in captured.out
    assert captured.err == ""
    assert (out / "tune.md").read_text() == captured.out
    rows = list(csv.DictReader(io.StringIO((out / "tune.csv").read_text())))
    assert {(r["k"], r["l"], r["d_m"]) for r in rows} == {("2", "3", "0.02"), ("4", "5", "0.02")}
    episodes = list(csv.DictReader(io.StringIO((out / "tune_episodes.csv").read_text())))
    assert len(episodes) == 2 and {e["scenario"] for e in episodes} == {"tune_short"}


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        (["--k", "0"], "--k: k (points per edge) must be an integer in 1..20, got 0"),
        (["--k", "2,-1"], "got -1"),
        (["--k", "2.5"], "--k: '2.5' is not an integer"),
        (["--l", "0"], "--l: l (push directions) must be an integer in 1..31, got 0"),
        (["--l", "40"], "got 40"),
        (["--d", "0"], "--d: d (push length, m) must be in [0.002, 0.1], got 0.0"),
        (["--d", "1e-300"], "got 1e-300"),
        (["--d", "-0.02"], "got -0.02"),
        (["--d", "nan"], "got nan"),
        (["--d", "0.02,"], "give comma-separated numbers"),
        (["--seeds", "0"], "--seeds must be from 1 to 10000"),
        (["--budget", "0"], "--budget must be a positive number of seconds"),
        (["no_such_task"], "no_such_task: no such scenario file or built-in scenario"),
        (["no_path"], "no path to tune on"),
        (["--rollout", "--sim"], "not allowed with argument"),
    ],
)
def test_bad_input_is_one_clear_error_and_exit_2(arguments, message, tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["tune", *arguments, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_drake_world_episode_of_the_paper_set_is_the_learned_controllers():
    """The candidate's controller, passed to the diagram, drives the very
    episode the default learned controller does (the recorded one)."""
    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_a.yaml")
    task = tune.prepare_task(scenario)
    measure = tune.measure_sim(task, PAPER, 0, golden.SHORT_RUN)
    recorded = golden.load()["l_shape_free_a-learned"]
    assert measure.pushes == recorded["pushes"]
    assert measure.stop_reason == recorded["stop_reason"] == "max_sim_time"
    assert not measure.success and measure.actions == 120
    assert 0 < measure.successful_pushes <= measure.pushes
    # Pushes move the part a few centimetres each, no more than a push.
    assert 0.005 < measure.distance / measure.pushes < 0.04


def test_a_candidates_overrides_give_a_scenario_its_action_set():
    from drake_push.scenario import ActionSettings

    candidate = Candidate(3, 7, 0.03)
    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_a.yaml", candidate.overrides)
    assert scenario.actions == ActionSettings(3, 7, ActionSettings().max_angle, 0.03)
    assert candidate.actions() == scenario.actions  # what tune measures it with
    wider = ActionSettings(max_angle=1.2)
    assert candidate.actions(wider) == ActionSettings(3, 7, 1.2, 0.03)
