"""The CLI fuzzer (benchmarks/fuzz_cli.py): its cases are reproducible and
classified right, the output-path cases (this part of issue 13) all end in
one line and exit 0 or 2, and (``--slow``) a bounded run of every kind."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest

from .conftest import ROOT


def _load_fuzzer():
    spec = importlib.util.spec_from_file_location("fuzz_cli", ROOT / "benchmarks" / "fuzz_cli.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_cli"] = module
    spec.loader.exec_module(module)
    return module


fuzz_cli = _load_fuzzer()


def test_the_same_seed_makes_the_same_cases(tmp_path):
    rules = fuzz_cli.base_rule_file(tmp_path)
    made = []
    for run in ("a", "b"):
        (tmp_path / run).mkdir()
        rng = np.random.default_rng(5)
        cases = [fuzz_cli.make_case(rng, n, list(fuzz_cli.KINDS), tmp_path / run,
                                    rules.read_bytes(), 2) for n in range(120)]  # fmt: skip
        made.append([(c.kind, c.mutation) for c in cases])
        files = sorted(p.relative_to(tmp_path / run) for p in (tmp_path / run).rglob("*"))
        made.append([(str(f), (tmp_path / run / f).read_bytes()) for f in files
                     if f.suffix and (tmp_path / run / f).is_file()])  # fmt: skip
    # The mutations name the case's folders (numbered, in each run's own folder).
    assert [(k, m.replace("/a/", "/").replace("/b/", "/")) for k, m in made[0]] == [
        (k, m.replace("/a/", "/").replace("/b/", "/")) for k, m in made[2]]
    assert made[1] == made[3]
    assert {kind for kind, _ in made[0]} == set(fuzz_cli.KINDS)


def test_a_traceback_and_a_hang_are_counted_as_failures(tmp_path):
    env = {"PYTHONPATH": str(ROOT)}
    crash = fuzz_cli.Case(0, "plan", "crash", ["plan", str(tmp_path / "x.yaml"), "--quiet"])
    outcome = fuzz_cli.run_case(crash, 30, env)
    assert not outcome.failed and outcome.status == 2  # a missing file: one line
    assert (
        fuzz_cli.exception_class(
            "Traceback (most recent call last):\n  File x\nzipfile.BadZipFile: File is not a zip"
        )
        == "zipfile.BadZipFile"
    )
    assert fuzz_cli.exception_class("drake-push: error: x") == ""
    hang = fuzz_cli.run_case(
        fuzz_cli.Case(1, "plan", "hang", ["plan", "corridor_turns"]), 0.05, env
    )
    assert hang.status is None and hang.failed
    summary = fuzz_cli.Summary([outcome, hang], 1.0)
    assert summary.hangs == 1 and summary.exit_codes() == {"2": 1, "hang": 1}
    assert list(summary.by_class()) == ["plan: hang"]


def test_output_cases_end_in_one_line_and_exit_0_or_2():
    """Outputs that cannot be written are refused before any work (exit 2),
    the others written (exit 0): never a traceback, never exit 3."""
    summary = fuzz_cli.fuzz(8, seed=3, kinds=["outputs"])
    assert len(summary.outcomes) == 8 and not summary.failures, fuzz_cli.report(summary, 3, 3)
    assert set(summary.exit_codes()) <= {"0", "2"}


@pytest.mark.slow
def test_a_bounded_fuzz_of_every_kind_has_no_traceback_and_no_hang():
    """AFTER ISSUE 13's PARTS A AND B ARE MERGED (scenario and rule-file
    validation): until then this finds their failures, by design. About 100
    s: cases start for 60 s; a case over its limit (90 s for a run of two
    pushes, under load) is a hang."""
    summary = fuzz_cli.fuzz(200, seed=13, budget_s=60, timeouts={"run": 90, "run-rules": 90})
    assert len(summary.outcomes) >= 10
    assert not summary.failures, fuzz_cli.report(summary, 13, 3)


@pytest.mark.parametrize("kind", ["bench", "report", "tune", "suite", "cache", "signal"])
def test_each_of_issue_26s_kinds_runs_clean(kind):
    """A few cases of each kind: none is a traceback, a hang, a blow-up, data
    loss, an orphan or scratch left (the 1000-case run is in
    docs/benchmarks.md)."""
    summary = fuzz_cli.fuzz(3, seed=26, kinds=[kind])
    assert len(summary.outcomes) == 3 and not summary.failures, fuzz_cli.report(summary, 26, 3)


def test_data_loss_orphans_and_scratch_are_failures(tmp_path):
    env = {"PYTHONPATH": str(ROOT)}
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    (scratch / "left.txt").write_text("")
    case = fuzz_cli.Case(0, "report", "lost", ["plan", str(tmp_path / "x.yaml"), "--quiet"],
                         check=lambda status, err: "results.jsonl changed", scratch=scratch)
    outcome = fuzz_cli.run_case(case, 30, env)
    assert outcome.status == 2 and outcome.loss == "results.jsonl changed" and outcome.scratch == 1
    assert outcome.failed
    summary = fuzz_cli.Summary([outcome], 1.0)
    assert summary.data_loss == 1 and summary.scratch_left == 1
    assert list(summary.by_class()) == ["report: data loss"]
