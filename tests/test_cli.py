"""The drake-push command: exit status 0 / 1 / 2, JSON contents, pictures,
one clear line for bad input and nothing half-written."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from drake_push.cli import main

from .conftest import ROOT

SCENARIOS = ROOT / "scenarios"


def test_plan_writes_json_with_path_segments_and_timings(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert (
        main(["plan", str(SCENARIOS / "corridor_turns.yaml"), "--json", str(out), "--quiet"]) == 0
    )
    document = json.loads(out.read_text())
    assert document["feasible"] is True
    assert document["path"][0] == [0.12, 0.12, 0.0]
    assert document["path"][-1][:2] == pytest.approx([0.75, 0.48])
    assert len(document["segments"]) == len(document["path"]) - 1
    assert document["segments"][0]["start"] == document["path"][0]
    for key in ("build_cspace_s", "search_s", "wall_s"):
        assert document["timings"][key] >= 0
    assert "path found" in capsys.readouterr().out


def test_infeasible_plan_exits_1_and_says_so(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", str(SCENARIOS / "no_path.yaml"), "--json", str(out), "--quiet"]) == 1
    assert "no path" in capsys.readouterr().out
    document = json.loads(out.read_text())
    assert document["feasible"] is False and document["path"] == []


def test_a_bare_name_finds_the_built_in_scenario(capsys):
    assert main(["plan", "l_shape_free_a", "--quiet"]) == 0


@pytest.mark.parametrize(
    "args, message",
    [
        (["plan", "no_such_scenario"], "no such scenario file or built-in scenario"),
        (["plan", "missing.yaml"], "missing.yaml: cannot read the file"),
        (
            ["plan", str(SCENARIOS / "corridor_turns.yaml"), "--json", "/no/such/folder/x.json"],
            "does not exist",
        ),
        (["plan", str(SCENARIOS / "corridor_turns.yaml"), "--cell-size", "0.01"], "go together"),
        (
            [
                "plan",
                str(SCENARIOS / "corridor_turns.yaml"),
                "--cell-size",
                "-1",
                "--theta-slices",
                "8",
            ],
            "must be positive",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line(args, message, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_bad_scenario_file_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "name: bad\nbounds: [0, 0, 1, 1]\nobject: {shape: L}\nstart: [0.5, 0.5, 0]\ngoal: [5, 5, 0]\n"
    )
    out = tmp_path / "plan.json"
    # The installed console script, as a user runs it.
    completed = subprocess.run(
        [sys.executable, "-m", "drake_push.cli", "plan", str(bad), "--json", str(out)],
        capture_output=True,
        text=True,
    )
    assert completed.returncode == 2
    assert f"{bad}: goal: pose [5.0, 5.0, 0.0] puts the object off the table" in completed.stderr
    assert "Traceback" not in completed.stderr
    assert not out.exists() and list(tmp_path.iterdir()) == [bad]


def test_plot_writes_a_png(tmp_path):
    pytest.importorskip("drake_push.planning.plots")
    out = tmp_path / "plan.png"
    assert main(["plan", str(SCENARIOS / "gap_rotation.yaml"), "--plot", str(out), "--quiet"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_mode & 0o044  # readable by others, as any written file
    assert out.stat().st_size > 20_000
