"""The drake-push command: exit status 0 / 1 / 2, JSON contents, pictures,
one clear line for bad input and nothing half-written."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from drake_push.cli import main

from .conftest import ROOT

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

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


# --- --set KEY=VALUE: the scenario's settings from the command line ---------------


def test_plan_set_changes_the_scenarios_grid(tmp_path):
    out = tmp_path / "plan.json"
    args = ["plan", str(SCENARIOS / "corridor_turns.yaml"), "--json", str(out), "--quiet",
            "--set", "planner.cell_size=0.01", "--set", "planner.theta_slices=32"]  # fmt: skip
    assert main(args) == 0
    document = json.loads(out.read_text())
    assert document["grid"] == {"cell_size": 0.01, "theta_slices": 32}


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--set", "noise.position"], "override 'noise.position': must be KEY=VALUE"),
        (["--set", "=1"], "KEY must be dotted names"),
        (
            ["--set", "noise.positoin=0.01"],
            "noise.positoin: unknown key (did you mean 'position'?)",
        ),
        (["--set", "physics.plant.time_step=-1"], "physics.plant.time_step: must be positive"),
        (["--set", "planner.replan=sometimes"], "set by the override planner.replan='sometimes'"),
    ],
)
@pytest.mark.parametrize("command", ["plan", "run"])
def test_a_bad_set_exits_2_with_one_line(command, extra, message, capsys):
    assert main([command, str(SCENARIOS / "corridor_turns.yaml"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and str(SCENARIOS / "corridor_turns.yaml") in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


class _EpisodeReachedError(Exception):
    """Raised by the stand-in run_episode: the CLI got as far as the episode."""


@pytest.fixture
def scenario_run(monkeypatch):
    """``drake-push run ARGS`` up to the episode: the scenario it would run."""
    import drake_push.sim.episode

    seen = {}

    def run_episode(scenario, controller, seed, **options):
        seen.update(scenario=scenario, options=options)
        raise _EpisodeReachedError

    monkeypatch.setattr(drake_push.sim.episode, "run_episode", run_episode)

    def run(*args: str):
        with pytest.raises(_EpisodeReachedError):
            main(["run", str(SCENARIOS / "corridor_turns.yaml"), "--quiet", *args])
        return seen["scenario"]

    return run


def test_run_set_reaches_the_episodes_scenario(scenario_run):
    scenario = scenario_run("--set", "noise.position=0.005", "--set", "run.skip_transit=false",
                            "--set", "physics.plant.time_step=0.002")  # fmt: skip
    assert scenario.noise.position == 0.005 and scenario.run.skip_transit is False
    assert scenario.physics.time_step == 0.002


def test_the_budget_flags_are_short_for_a_set(scenario_run):
    by_flags = scenario_run("--max-pushes", "7", "--max-sim-time", "12.5")
    by_set = scenario_run("--set", "run.max_pushes=7", "--set", "run.max_sim_time=12.5")
    assert by_flags.run == by_set.run
    assert (by_flags.run.max_pushes, by_flags.run.max_sim_time) == (7, 12.5)
    # An explicit --set has the last word over the short flag.
    assert scenario_run("--max-pushes", "7", "--set", "run.max_pushes=9").run.max_pushes == 9
