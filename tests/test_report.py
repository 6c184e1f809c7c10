"""The evaluation report on a small, real results file
(``tests/data/results_small.jsonl``, made by ``tests/data/make_results_small.py``),
its numbers checked against ones computed here from the raw records."""

from __future__ import annotations

import copy
import csv
import json
import re
import shutil
import warnings
from io import BytesIO

import pytest

from drake_push.cli import main
from drake_push.evaluation.report import (
    HOLDING,
    NOT_HOLDING,
    NOT_MEASURED,
    QUALIFIED,
    ResultsError,
    breakdown_rows,
    chain_seconds,
    claims,
    controller_rows,
    cost_rows,
    gallery_choices,
    learning_curve_figure,
    load_results,
    load_results_files,
    projection_rows,
    rules_figure,
    rules_rows,
    wilson_interval,
    write_report,
)

from .conftest import ROOT

SMALL = ROOT / "tests" / "data" / "results_small.jsonl"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def raw() -> list[dict]:
    """The file's lines, parsed here without the report's code."""
    return [json.loads(line) for line in SMALL.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def results() -> list[dict]:
    return load_results(SMALL)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory, results):
    out = tmp_path_factory.mktemp("report")
    write_report(results, out, source=SMALL)
    return out


def test_the_small_file_is_small_and_mixed(raw):
    # What the other tests lean on: several controllers, successes and
    # failures, and one line of each broken status.
    assert SMALL.stat().st_size < 1_000_000
    statuses = [r["status"] for r in raw]
    assert statuses.count("crashed") == 1 and statuses.count("failed") == 1
    done = [r for r in raw if r["status"] == "done"]
    assert {r["key"]["controller"] for r in done} == {"handcoded", "learned", "context"}
    assert any(r["success"] for r in done) and not all(r["success"] for r in done)
    assert all(len(r["trajectory"]) > 1 for r in done)


def test_load_results_reads_every_line(raw, results):
    assert len(results) == len(raw)
    assert [r["key"] for r in results] == [r["key"] for r in raw]


@pytest.mark.parametrize("tail", ["", "\n\n"], ids=["no newline", "blank lines after"])
def test_a_truncated_last_line_is_skipped_with_a_warning(tmp_path, raw, tail):
    text = SMALL.read_text()
    last = text.rstrip("\n").rsplit("\n", 1)[1]
    cut = tmp_path / "results.jsonl"
    cut.write_text(text.rstrip("\n")[: -len(last) // 2] + tail)  # half the last line
    with pytest.warns(UserWarning, match=f"results.jsonl:{len(raw)}: skipped a truncated"):
        loaded = load_results(cut)
    assert [r["key"] for r in loaded] == [r["key"] for r in raw[:-1]]


def test_a_later_line_for_the_same_key_replaces_the_earlier(tmp_path, raw):
    again = copy.deepcopy(raw[0])
    again["success"] = not raw[0]["success"]
    path = tmp_path / "results.jsonl"
    shutil.copy(SMALL, path)
    with path.open("a") as stream:
        stream.write(json.dumps(again) + "\n")
    loaded = load_results(path)
    assert len(loaded) == len(raw)
    assert loaded[0]["success"] is again["success"]


def test_a_broken_line_before_the_last_is_an_error_naming_it(tmp_path):
    lines = SMALL.read_text().splitlines()
    lines[2] = lines[2][:50]
    path = tmp_path / "results.jsonl"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ResultsError, match=r"results.jsonl:3: not a JSON record"):
        load_results(path)
    with pytest.raises(ResultsError, match="no such results file"):
        load_results(tmp_path / "missing.jsonl")


def test_wilson_interval_at_known_cases():
    low, high = wilson_interval(5, 10)
    assert low == pytest.approx(0.2366, abs=5e-4) and high == pytest.approx(0.7634, abs=5e-4)
    # At 0/n and n/n the interval keeps to [0, 1] and has width.
    assert wilson_interval(0, 4)[0] == 0.0 and 0.4 < wilson_interval(0, 4)[1] < 0.5
    assert wilson_interval(4, 4)[1] == 1.0 and 0.5 < wilson_interval(4, 4)[0] < 0.6


def test_per_controller_numbers_match_the_records(raw, results):
    rows = {row["controller"]: row for row in controller_rows(results)}
    assert set(rows) == {r["key"]["controller"] for r in raw}
    for controller, row in rows.items():
        mine = [r for r in raw if r["key"]["controller"] == controller]
        done = [r for r in mine if r["status"] == "done"]
        successes = sum(r["success"] for r in done)
        assert row["episodes"] == len(mine) and row["done"] == len(done)
        assert row["crashed"] == sum(r["status"] == "crashed" for r in mine)
        assert row["failed"] == sum(r["status"] == "failed" for r in mine)
        assert (row["successes"], row["measured"]) == (successes, len(done))
        assert row["success_rate"] == pytest.approx(successes / len(done))
        assert (row["success_ci_low"], row["success_ci_high"]) == wilson_interval(
            successes, len(done)
        )
        assert row["pushes_mean"] == pytest.approx(sum(r["pushes"] for r in done) / len(done))
        assert row["traps_met"] == sum(r["traps_met"] for r in done)


@pytest.mark.parametrize("by", ["task_class", "shape"])
def test_breakdowns_match_the_records(raw, results, by):
    rows = breakdown_rows(results, by)
    expected = {}
    for r in raw:
        cell = expected.setdefault((r["suite"][by], r["key"]["controller"]), [0, 0])
        if r["status"] == "done":
            cell[0] += r["success"]
            cell[1] += 1
    assert {(row[by], row["controller"]): [row["successes"], row["done"]] for row in rows} == (
        expected
    )


def test_rules_per_part_count_distinct_contexts_learnt(raw, results):
    context = [r for r in raw if r["key"]["controller"] == "context" and r["status"] == "done"]
    for row in rules_rows(results):
        chain = [r for r in context if r["rule_library"]["part"] == row["part"]]
        learnt = {k for r in chain for k in r["context_rules"]["learnt_rules"]}
        met = {k for r in chain for k in r["contexts_met"]}
        assert row["rules"] == len(learnt) and row["contexts_met"] == len(met)
        assert (row["two_to_n"], row["two_to_2n"]) == (8, 64)
    assert {row["part"] for row in rules_rows(results)} == {
        r["rule_library"]["part"] for r in context
    }


def test_gallery_has_the_hardest_solved_and_a_failure_per_controller(raw, results):
    choices = gallery_choices(results)
    done = [r for r in raw if r["status"] == "done"]
    for controller in {r["key"]["controller"] for r in done}:
        mine = [c for c in choices if c["controller"] == controller]
        solved = [r for r in done if r["key"]["controller"] == controller and r["success"]]
        failed = [r for r in done if r["key"]["controller"] == controller and not r["success"]]
        assert [c["why"] for c in mine] == ["hardest solved"] * bool(solved) + ["a failure"] * bool(
            failed
        )
        if solved:  # no suite index here: the hardest is the one with the most pushes
            assert mine[0]["pushes"] == max(r["pushes"] for r in solved)


def test_every_figure_in_the_report_exists_and_is_a_png(report_dir):
    text = (report_dir / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert "success.png" in figures and "heatmap_task_class.png" in figures
    assert any(name.startswith("trail_") for name in figures)
    for name in figures:
        assert (report_dir / name).read_bytes()[:8] == PNG_MAGIC, name


def test_the_csv_files_hold_the_tables(report_dir, results):
    with (report_dir / "controllers.csv").open() as stream:
        table = list(csv.DictReader(stream))
    rows = controller_rows(results)
    assert [t["controller"] for t in table] == [r["controller"] for r in rows]
    for t, r in zip(table, rows, strict=True):
        assert int(t["successes"]) == r["successes"] and int(t["measured"]) == r["measured"]
        assert float(t["success_ci_low"]) == pytest.approx(r["success_ci_low"], rel=1e-3)
    with (report_dir / "by_shape.csv").open() as stream:
        by_shape = list(csv.DictReader(stream))
    assert [(t["shape"], t["controller"], int(t["successes"])) for t in by_shape] == [
        (r["shape"], r["controller"], r["successes"]) for r in breakdown_rows(results, "shape")
    ]
    # The Markdown table shows the same rates.
    text = (report_dir / "report.md").read_text()
    for r in rows:
        line = next(line for line in text.splitlines() if line.startswith(f"| {r['controller']} |"))
        assert f"{r['success_rate']:.0%} [{r['success_ci_low']:.0%}, " in line
    with (report_dir / "claims.csv").open() as stream:
        verdicts = [t["verdict"] for t in csv.DictReader(stream)]
    assert verdicts == [c["verdict"] for c in claims(results)]
    for verdict in verdicts:
        assert f"**{verdict}**" in text


def test_claims_are_not_measured_without_context_episodes(results):
    free_only = [r for r in results if r["key"]["controller"] != "context"]
    assert [c["verdict"] for c in claims(free_only)] == [NOT_MEASURED] * 3


def _record(controller, scenario, task_class, success, seed, **fields):
    """A made-up done record, with only what the claims read."""
    return {
        "key": {"scenario": scenario, "controller": controller, "seed": seed},
        "status": "done",
        "suite": {"task": scenario, "task_class": task_class, "shape": "rect1", "feasible": True},
        "success": success,
        "pushes": 10,
        "limit_cycle": False,
        "chatter": False,
        **fields,
    }


def test_claim_1_holds_only_when_the_intervals_separate():
    many = [_record("context", "gap_a", "gap", True, s) for s in range(10)]
    many += [_record("learned", "gap_a", "gap", False, s) for s in range(10)]
    assert claims(many)[0]["verdict"] == HOLDING
    few = many[:2] + many[10:12]  # 2/2 against 0/2: the intervals overlap
    assert claims(few)[0]["verdict"] == QUALIFIED
    shared = many + [_record("learned", "gap_a", "gap", True, 99)]
    assert claims(shared)[0]["verdict"] == NOT_HOLDING


def test_claim_2_and_3_verdicts_follow_the_rates_and_counts():
    cycling = [_record("learned", "gap_a", "gap", False, s, limit_cycle=True) for s in range(20)]
    calm = [_record("context", "gap_a", "gap", True, s) for s in range(80)]
    assert claims(cycling + calm)[1]["verdict"] == HOLDING
    assert (
        claims(cycling + [dict(r, key={**r["key"], "controller": "context"}) for r in cycling])[1][
            "verdict"
        ]
        == NOT_HOLDING
    )

    def chain(learnt_per_task):
        return [
            _record(
                "context",
                f"task_{i}",
                "wall",
                True,
                0,
                rule_library={"part": "p", "known_at_start": 0, "order": i},
                context_rules={"known_at_start": 0, "learnt_rules": learnt, "trials": 1},
                contexts_met={k: 1 for k in learnt},
            )  # fmt: skip
            for i, learnt in enumerate(learnt_per_task)
        ]

    few = chain([["1", "2", "3"], ["4", "5"], ["1", "6"], []])
    assert claims(few)[2]["verdict"] == HOLDING
    assert rules_rows(few)[0]["rules"] == 6
    many = chain([[str(k) for k in range(30)], [], [], []])
    assert claims(many)[2]["verdict"] == NOT_HOLDING


def test_the_cost_adds_up_the_wall_times_and_the_projection_is_floored_by_the_chain():
    """Worker time per controller and in all; trials from the context
    rules; a part's context chain (one seed) summed; and the projection
    max(total / (W efficiency), longest chain)."""
    library = {"part": "abc", "known_at_start": 0}
    records = [_record("learned", f"t{i}", "wall", True, 0, wall_time_s=10.0) for i in range(4)]
    records += [
        _record("context", f"t{i}", "wall", True, seed, wall_time_s=30.0,
                rule_library=library, context_rules={"learning_time_s": 20.0})  # fmt: skip
        for i in range(4)
        for seed in (0, 1)
    ]
    records.append(_record("learned", "t9", "wall", False, 0, wall_time_s=None))  # crashed: no time
    cost = {r["controller"]: r for r in cost_rows(records)}
    assert cost["learned"]["worker_s"] == 40.0 and cost["learned"]["episodes"] == 5
    assert cost["context"]["worker_s"] == 240.0 and cost["context"]["learning_s"] == 160.0
    assert cost["all"]["worker_s"] == 280.0 and cost["all"]["mean_s"] == pytest.approx(280 / 13)
    # Per push, the trials left out, over the pushes of the episodes that were timed.
    assert cost["learned"]["pushes"] == 40 and cost["learned"]["per_push_s"] == 1.0
    assert cost["context"]["pushes"] == 80 and cost["context"]["per_push_s"] == 1.0
    assert cost["all"]["per_push_s"] == pytest.approx(120 / 120)
    assert chain_seconds(records) == {"rect1 (abc) seed 0": 120.0, "rect1 (abc) seed 1": 120.0}
    rows = {r["workers"]: r for r in projection_rows(records, efficiency=0.5, workers=(1, 2, 8))}
    assert rows[1]["projected_s"] == 560.0 and rows[1]["bound_by"] == "work"
    assert rows[2]["projected_s"] == 280.0
    assert rows[8]["projected_s"] == 120.0 and rows[8]["bound_by"] == "the longest chain"


def test_the_cli_writes_the_report(tmp_path, capsys):
    # A few of the lines (the whole file's report is checked above), and the
    # report written beside them.
    few = tmp_path / "results.jsonl"
    few.write_text("".join(SMALL.read_text().splitlines(keepends=True)[:3]))
    out = tmp_path / "report"
    assert main(["report", str(few), "--out", str(out), "--quiet"]) == 0
    report = (out / "report.md").read_text()
    assert report.startswith("# Evaluation report")
    # Its one line on stdout, --quiet or not; progress only on stderr.
    said = capsys.readouterr()
    assert said.out.startswith(f"wrote {out / 'report.md'} (3 episodes; figures and tables "
                               "beside it); reached the goal: ")  # fmt: skip
    assert said.out.count("\n") == 1
    assert said.err == ""
    # The gallery's playback commands make their folder: they work as pasted.
    commands = [line.strip() for line in report.splitlines() if "drake-push run " in line]
    assert commands and all(c.startswith("mkdir -p playback && drake-push run ") for c in commands)
    assert main(["report", str(tmp_path / "missing.jsonl")]) == 2
    error = capsys.readouterr().err
    assert "missing.jsonl: no such results file" in error and len(error.splitlines()) == 1
    assert main(["report", str(few), "--out", str(few)]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_the_hardest_solved_is_the_hardest_task_of_the_suite_index(tmp_path):
    # Difficulty comes from the suite's index.json beside the scenario file;
    # pushes only break ties.
    (tmp_path / "index.json").write_text(
        json.dumps(
            {"tasks": [{"task": "easy", "difficulty": 1}, {"task": "hard", "difficulty": 5}]}
        )
    )
    records = []
    for task, pushes in (("easy", 40), ("hard", 12)):
        (tmp_path / f"{task}__rect1.yaml").write_text("name: x\n")
        record = _record("learned", f"{task}__rect1", "wall", True, 0, pushes=pushes)
        record["suite"]["task"] = task
        record["key"]["scenario_file"] = str(tmp_path / f"{task}__rect1.yaml")
        records.append(record)
    (hardest,) = gallery_choices(records)
    assert (hardest["scenario"], hardest["difficulty"]) == ("hard__rect1", 5.0)


def test_several_results_files_make_one_report_and_may_not_repeat_an_episode(tmp_path, capsys):
    """Two sweeps' files (say, the free-space controllers of one and the
    context controller of a later one) report as one; the same episode in
    both, whatever the code version, is refused naming both files."""
    lines = SMALL.read_text().splitlines(keepends=True)
    records = [json.loads(line) for line in lines if line.strip()]
    context = [i for i, r in enumerate(records) if r["key"]["controller"] == "context"]
    others = [i for i in range(len(records)) if i not in context]
    (tmp_path / "a").mkdir(), (tmp_path / "b").mkdir()
    first, second = tmp_path / "a" / "results.jsonl", tmp_path / "b" / "results.jsonl"
    first.write_text("".join(lines[i] for i in others))
    second.write_text("".join(lines[i] for i in context))
    merged = load_results_files([first, second])
    assert [r["key"] for r in merged] == [
        r["key"] for r in load_results(first) + load_results(second)
    ]
    assert len(merged) == len(load_results(SMALL))
    # Each record knows its file's folder (a context episode's libraries are there).
    assert {r["_results_dir"] for r in merged} == {str(first.parent), str(second.parent)}
    out = tmp_path / "report"
    assert main(["report", str(first), str(second), "--out", str(out), "--quiet"]) == 0
    text = (out / "report.md").read_text()
    assert f"`{first}`" in text and f"`{second}`" in text
    whole = tmp_path / "whole"
    write_report(load_results(SMALL), whole, source=SMALL)
    assert (out / "controllers.csv").read_text() == (whole / "controllers.csv").read_text()
    # One episode in both files, run by another code version: refused.
    again = json.loads(lines[context[0]])
    again["key"]["code_version"] = "another"
    first.write_text(first.read_text() + json.dumps(again) + "\n")
    with pytest.raises(ResultsError, match=r"repeats the episode .* of .*a/results.jsonl"):
        load_results_files([first, second])
    assert main(["report", str(first), str(second), "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert "give each episode once" in error and len(error.splitlines()) == 1


@pytest.mark.parametrize("parts", [2, 30])
def test_the_rules_figures_stay_readable_at_the_papers_30_parts(parts):
    """30 parts once collapsed the learning curve's axes under its legend
    (matplotlib only warned): the figures draw with no warning, axes of a
    readable size, and the median over the parts once there are many."""
    curve = [
        {"part": f"p{p:02d}", "shape": f"s{p}", "tasks_done": t, "rules_learnt": t + p % 5,
         "rules": t + p % 5}  # fmt: skip
        for p in range(parts)
        for t in range(1, 20)
    ]
    rules = [{"part": f"p{p:02d}", "shapes": f"s{p}", "contexts_met": 40, "rules": 39}
             for p in range(parts)]  # fmt: skip
    for figure in (learning_curve_figure(curve), rules_figure(rules)):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            figure.savefig(BytesIO(), format="png", dpi=60)
        (ax,) = figure.axes
        box = ax.get_position()
        assert box.height > 0.4 and box.width > 0.4
    labels = [t.get_text() for t in learning_curve_figure(curve).axes[0].get_legend().get_texts()]
    assert ("median part" in labels) == (parts > 8)
    assert len(labels) == (4 if parts > 8 else parts + 2)


def test_a_one_controller_report_has_readable_heatmaps_and_no_empty_csv(tmp_path):
    """With only the learned controller (no context episodes) the rules and
    learning-curve tables have no rows: their CSVs still carry their header,
    the columns the rows have when there are context episodes; and the
    heatmaps are wide enough for their title and colour bar."""
    from drake_push.evaluation import report as module

    records = [line for line in SMALL.read_text().splitlines(keepends=True)
               if json.loads(line)["key"]["controller"] == "learned"]  # fmt: skip
    assert records
    one = tmp_path / "results.jsonl"
    one.write_text("".join(records))
    out = tmp_path / "report"
    assert main(["report", str(one), "--out", str(out), "--quiet"]) == 0
    for name in module.EMPTY_COLUMNS:
        with (out / f"{name}.csv").open() as handle:
            rows = list(csv.reader(handle))
        assert rows == [list(module.EMPTY_COLUMNS[name])], name
    full = module.load_results_files([SMALL])
    assert list(module.rules_rows(full)[0]) == list(module.EMPTY_COLUMNS["rules"])
    assert list(module.learning_curve_rows(full)[0]) == list(module.EMPTY_COLUMNS["learning_curve"])
    figure = module.heatmap_figure(module.breakdown_rows(module.load_results_files([one]), "shape"),
                                   "shape")  # fmt: skip
    assert figure.get_size_inches()[0] >= 5.0
