"""Bad input, odd counts and interrupts on ``bench``, ``report``, ``tune``,
``suite`` and the caches: one line and the documented exit status, never a
traceback, a hang or a lost file. One parametrised test per class of fault."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
from pathlib import Path

import pytest

from drake_push.cli import main
from drake_push.evaluation import suite
from drake_push.evaluation.report import (
    controller_rows,
    heatmap_figure,
    load_results,
    playback_command,
    success_figure,
    wilson_interval,
    write_report,
)

from .conftest import ROOT

SMALL = ROOT / "tests" / "data" / "results_small.jsonl"
FREE = ROOT / "tests" / "data" / "scenarios" / "short_free.yaml"


def _record(scenario: str, controller: str, seed: int, success: bool) -> dict:
    """A minimal done record of a free-space episode."""
    return {
        "key": {"scenario": scenario, "controller": controller, "seed": seed},
        "status": "done",
        "success": success,
        "stop_reason": "success" if success else "budget",
        "pushes": 3,
        "wall_time_s": 1.0,
        "sim_time_s": 2.0,
        "trajectory": [[0.0, 0.1, 0.1, 0.0], [1.0, 0.2, 0.1, 0.0]],
    }


# -- 1. rates at 0 % and 100 % ---------------------------------------------------------


@pytest.mark.parametrize("successes, trials", [(0, 3), (0, 6), (10, 10), (13, 13), (0, 2400),
                                               (2400, 2400), (1, 1), (0, 1)])  # fmt: skip
def test_the_wilson_interval_holds_its_rate_exactly_at_0_and_100_percent(successes, trials):
    low, high = wilson_interval(successes, trials)
    rate = successes / trials
    assert low <= rate <= high
    assert (low == 0.0) == (successes == 0) and (high == 1.0) == (successes == trials)


@pytest.mark.parametrize("successes, trials", [(0, 3), (0, 6), (10, 10), (13, 13)])
def test_the_report_is_written_at_0_and_100_percent(tmp_path, successes, trials):
    records = [_record("t", "handcoded", seed, seed < successes) for seed in range(trials)]
    success_figure(controller_rows(records))  # raised on a negative error bar
    assert write_report(records, tmp_path).is_file()


# -- the report with one controller, and what it says -----------------------------------


def _one_controller(tmp_path: Path) -> Path:
    lines = [line for line in SMALL.read_text().splitlines(keepends=True)
             if json.loads(line)["key"]["controller"] == "handcoded"]  # fmt: skip
    path = tmp_path / "results.jsonl"
    path.write_text("".join(lines))
    return path


def test_the_report_says_on_stdout_where_it_wrote_and_how_it_went(tmp_path, capsys):
    results = _one_controller(tmp_path)
    assert main(["report", str(results), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and str(tmp_path / "r" / "report.md") in out[0]
    assert "handcoded" in out[0] and "episodes" in out[0]


def test_a_table_with_nothing_to_say_replaces_an_earlier_reports(tmp_path):
    """A table with no rows is never an earlier report's file: one whose
    columns are known keeps only its header (scripts read the same files
    whatever the results held); any other is not written, and report.md
    says why."""
    from drake_push.evaluation.report import EMPTY_COLUMNS

    results = _one_controller(tmp_path)
    out = tmp_path / "r"
    out.mkdir()
    (out / "rules.csv").write_text("an earlier report's\n")
    assert main(["report", str(results), "--out", str(out), "--quiet"]) == 0
    assert all(p.stat().st_size > 0 for p in out.glob("*.csv"))
    for name in ("rules", "learning_curve"):
        assert (out / f"{name}.csv").read_text().splitlines() == [",".join(EMPTY_COLUMNS[name])]


@pytest.mark.parametrize("groups", [["L", "rectangle", "square"], ["a_much_longer_shape_name"]])
def test_a_heatmap_of_one_controller_is_wide_enough_for_its_title(groups):
    rows = [{"shape": g, "controller": "handcoded", "success_rate": 0.5, "successes": 1,
             "measured": 2} for g in groups]  # fmt: skip
    figure = heatmap_figure(rows, "shape")
    title = figure.axes[0].title
    figure.canvas.draw()
    box = title.get_window_extent()
    width = figure.get_figwidth() * figure.dpi
    assert box.x0 >= 0 and box.x1 <= width


def test_the_playback_command_runs_where_no_playback_folder_is(tmp_path):
    record = {"key": {"scenario": str(FREE), "scenario_file": "scenarios/short_free.yaml",
                      "controller": "handcoded", "seed": 0}}  # fmt: skip
    command = playback_command(record)
    # The run itself is not made here: its first part must make the folder the
    # run checks for (drake-push checks its outputs before any work).
    making = command.split(" && ")[0]
    subprocess.run(making, shell=True, cwd=tmp_path, check=True)
    html = shlex.split(command.split(" && ")[1])[-1]
    assert (tmp_path / html).parent.is_dir()


# -- 3. every output folder checked before any work --------------------------------------


def _bad_folders(tmp_path: Path) -> dict[str, str]:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    return {
        "under /proc": "/proc/drake-push-out",
        "under a file": str(a_file / "out"),
        "a file": str(a_file),
        "empty": "",
        "a name too long": str(tmp_path / ("x" * 300)),
    }


BAD_FOLDERS = ["under /proc", "under a file", "a file", "empty", "a name too long"]


@pytest.mark.parametrize("case", BAD_FOLDERS)
@pytest.mark.parametrize("command", ["report", "tune", "suite", "bench"])
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_work(
    tmp_path, capsys, monkeypatch, command, case
):
    out = _bad_folders(tmp_path)[case]
    # Work that would start is made to fail loudly: the refusal must come first.
    monkeypatch.setattr(suite, "generate", lambda **_: pytest.fail("the suite was generated"))
    argv = {
        "report": ["report", str(SMALL), "--out", out],
        "tune": ["tune", str(FREE), "--k", "2", "--l", "3", "--d", "0.02", "--seeds", "1",
                 "--out", out],
        "suite": ["suite", "--out", out],
        "bench": ["bench", str(FREE), "--workers", "0",
                  "--controllers", "handcoded", "--out", out],
    }[command]  # fmt: skip
    assert main([*argv, "--quiet"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--out" in error[0] and "Traceback" not in error[0]


@pytest.mark.parametrize("inside", ["report.md", "controllers.csv", "success.png"])
def test_a_folder_where_the_report_writes_a_file_is_refused(tmp_path, capsys, inside):
    (tmp_path / "r" / inside).mkdir(parents=True)
    assert main(["report", str(SMALL), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert f"{inside} in it is a folder" in capsys.readouterr().err


# -- 4. nothing lost: the suite removes only what it wrote -----------------------------


@pytest.mark.parametrize("theirs", ["free_short__rect1.yaml", "mine__notes.yaml", "index.json"])
def test_the_suite_touches_no_file_it_did_not_write(tmp_path, capsys, monkeypatch, theirs):
    index = json.dumps(
        {
            "generator": suite.GENERATOR,
            "scenarios": [{"file": "a__x.yaml", "name": "a__x", "feasible": True, "changes": []}],
        }
    )
    monkeypatch.setattr(suite, "generate", lambda **_: {"a__x.yaml": "one\n", "index.json": index})
    (tmp_path / theirs).write_text("the user's own\n")
    code = main(["suite", "--out", str(tmp_path), "--quiet"])
    if theirs == "mine__notes.yaml":  # not a name the suite writes: written beside it
        assert code == 0 and (tmp_path / "a__x.yaml").is_file()
    else:  # one the suite writes: refused before the suite is made
        assert code == 2 and "not" in capsys.readouterr().err
        assert not (tmp_path / "a__x.yaml").exists()
    assert (tmp_path / theirs).read_text() == "the user's own\n"


# -- 2. YAML alias bombs, in a file and in --set; bounded messages ----------------------


def _laughs(levels: int = 9) -> str:
    """A YAML value of 9^levels strings in a few hundred bytes."""
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join(lines)


SHORT_FREE = FREE.read_text()


@pytest.mark.parametrize("key", ["name", "bounds", "start", "object.shape", "physics.foot_radius",
                                 "planner.replan", "changes"])  # fmt: skip
@pytest.mark.parametrize("command", ["plan", "run", "bench"])
def test_an_alias_bomb_in_a_scenario_file_is_refused_at_once(tmp_path, capsys, key, command):
    import yaml

    top, _, inner = key.partition(".")
    text = yaml.safe_dump({k: v for k, v in yaml.safe_load(SHORT_FREE).items() if k != top})
    holder = f"{top}:\n  {inner}: *l8\n" if inner else f"{top}: *l8\n"
    path = tmp_path / "bomb.yaml"
    path.write_text(_laughs() + "\n" + text + holder)
    extra = ["--workers", "0", "--out", str(tmp_path / "out")] if command == "bench" else []
    assert main([command, str(path), *extra, "--quiet"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and len(error[0]) < 400 and "aliases" in error[0]


@pytest.mark.parametrize("value", [
    "&a [*a]",
    "&a [1, 2, 3, 4, 5, 6, 7, 8, 9]",  # fine on its own: refused for the key, not for size
    "[" * 30_000 + "]" * 30_000,
    "1" * 5000,
])  # fmt: skip
def test_a_set_value_too_large_deep_or_long_is_one_line(capsys, value):
    bomb = "{" + _laughs().replace("\n", ", ").replace(": &", ": &") + "}"
    for text in (value, bomb):
        code = main(["plan", str(FREE), "--set", f"name={text}", "--quiet"])
        error = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(error) == 1 and len(error[0]) < 500


def test_a_changes_list_past_its_count_is_refused_in_one_line(tmp_path, capsys):
    changes = "changes:\n" + "".join("  - {at: 1.0, remove: nothing}\n" for _ in range(1001))
    path = tmp_path / "many.yaml"
    path.write_text(SHORT_FREE + "\n" + changes)
    assert main(["plan", str(path), "--quiet"]) == 2
    assert "1001 changes are more than 1000" in capsys.readouterr().err


# -- 4, 9. results lines: the last one kept, every one checked -------------------------


def _results_with(tmp_path: Path, last: str, newline: bool = True) -> Path:
    lines = SMALL.read_text().splitlines()[:2]
    path = tmp_path / "results.jsonl"
    path.write_text("\n".join([*lines, last]) + ("\n" if newline else ""))
    return path


def test_bench_resume_keeps_a_whole_last_record_without_its_newline(tmp_path):
    from drake_push.evaluation.sweep import read_results

    last = SMALL.read_text().splitlines()[2]
    path = _results_with(tmp_path, last, newline=False)
    assert len(read_results(path)) == 3 == len(load_results(path))
    assert len(read_results(path, repair=True)) == 3
    assert path.read_text().endswith(last + "\n")
    # A line cut short is still cut off.
    cut = _results_with(tmp_path, last[: len(last) // 2], newline=False)
    assert len(read_results(cut, repair=True)) == 2 and cut.read_text().endswith("}\n")


def _bad_record(kind: str) -> str:
    record = json.loads(SMALL.read_text().splitlines()[0])
    if kind == "deep":
        deep = "[" * 100_000 + "]" * 100_000
        return '{"key": {"scenario": "a", "controller": "b", "seed": 0}, "x": ' + deep + "}"
    if kind == "no status, context":
        record["key"]["controller"] = "context"
        record.pop("status")
        return json.dumps(record)
    field, value = {
        "pushes text": ("pushes", "many"),
        "pushes 400 digits": ("pushes", "1" * 400),
        "pushes null": ("pushes", None),
        "success null": ("success", None),
        "trajectory text": ("trajectory", "notalist"),
        "success text": ("success", "yes"),
        "status unknown": ("status", "finished"),
        "suite list": ("suite", [1]),
        "seed text": ("key", {**record["key"], "seed": "0"}),
        "final pose short": ("final_pose", [0.1]),
    }[kind]
    record[field] = value
    text = json.dumps(record)
    return text.replace('"' + "1" * 400 + '"', "1" * 400)


BAD_RECORDS = ["deep", "pushes text", "pushes 400 digits", "pushes null", "success null",
               "trajectory text", "success text",
               "status unknown", "suite list", "seed text", "final pose short"]  # fmt: skip


@pytest.mark.parametrize("kind", BAD_RECORDS)
@pytest.mark.parametrize("command", ["report", "bench"])
def test_a_results_line_of_the_wrong_shape_is_one_line_naming_it(tmp_path, capsys, kind, command):
    path = _results_with(tmp_path, _bad_record(kind))
    path.write_text(path.read_text() + SMALL.read_text().splitlines()[3] + "\n")  # not the last
    argv = {"report": ["report", str(path), "--out", str(tmp_path / "r")],
            "bench": ["bench", str(FREE), "--workers", "0",
                      "--controllers", "handcoded", "--out", str(tmp_path)]}[command]  # fmt: skip
    assert main([*argv, "--quiet"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and ":3" in error[0].replace("line 3", ":3")


def test_a_context_record_without_status_is_read_as_done_by_both(tmp_path):
    from drake_push.evaluation.sweep import read_results

    path = _results_with(tmp_path, _bad_record("no status, context"))
    assert len(read_results(path)) == 3 == len(load_results(path))


# -- 5. every count bounded ---------------------------------------------------------------


@pytest.mark.parametrize("argv", [
    ["bench", str(FREE), "--seeds", "1000000000", "--workers", "0"],
    ["bench", str(FREE), "--seeds", "0", "--workers", "0"],
    ["bench", str(FREE), "--workers", "1000"],
    ["bench", str(FREE), "--workers", "-1"],
    ["tune", str(FREE), "--seeds", "1000000000"],
    ["tune", str(FREE), "--confirm", "1000000000"],
    ["tune", str(FREE), "--k", ",".join(["2"] * 200), "--l", ",".join(["3"] * 200)],
])  # fmt: skip
def test_a_count_past_its_bound_is_refused_in_one_line(tmp_path, capsys, argv):
    assert main([*argv, "--quiet", "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "must be from" in error[0]


# -- 8. the caches: their folders, their files, and only their own deleted -------------


def _cache_dirs(tmp_path: Path) -> dict[str, str]:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    return {
        "~nouser": "~no_such_user_drake_push/cache",
        "too long": str(tmp_path / ("c" * 300)),
        "a file": str(a_file),
        "under a file": str(a_file / "cache"),
    }


CACHE_CASES = ["~nouser", "too long", "a file", "under a file"]


@pytest.mark.parametrize("case", CACHE_CASES)
@pytest.mark.parametrize("how", ["--cache-dir", "variable"])
@pytest.mark.parametrize("command", ["run", "rules"])
def test_a_cache_folder_that_cannot_be_used_is_one_line(tmp_path, capsys, monkeypatch, case, how,
                                                        command):  # fmt: skip
    folder = _cache_dirs(tmp_path)[case]
    argv = {"run": ["run", str(FREE), "--controller", "context", "--quiet"],
            "rules": ["rules", "--cache"]}[command]  # fmt: skip
    if how == "--cache-dir":
        argv += ["--cache-dir", folder]
    else:
        monkeypatch.setenv("DRAKE_PUSH_CACHE_DIR", folder)
    # Refused before any work: a run that started would fail the test here.
    import drake_push.sim.episode as episode

    monkeypatch.setattr(episode, "run_episode", lambda *a, **k: pytest.fail("the run started"))
    code = main(argv)
    error = capsys.readouterr().err.strip().splitlines()
    if command == "rules" and case in ("too long", "under a file"):
        assert code in (0, 2)  # a listing of a cache that is not there yet may be empty
    else:
        assert code == 2
    assert len(error) <= 1 and not any("Traceback" in line for line in error)


@pytest.mark.parametrize("case", CACHE_CASES)
def test_the_table_cache_under_a_folder_that_cannot_be_used_is_skipped(tmp_path, monkeypatch,
                                                                       capsys, case):  # fmt: skip
    from drake_push.control import factory

    monkeypatch.setenv("DRAKE_PUSH_CACHE_DIR", _cache_dirs(tmp_path)[case])
    factory._warn_once.cache_clear()
    path = factory._table_file("0" * 24)
    if path is not None:  # named: reading and writing it must fail softly
        from drake_push.scenario import load_scenario

        scenario = load_scenario(FREE)
        actions = factory.generate_actions(scenario.part)
        assert factory._read_table(path, actions) is None
        factory._write_table(path, factory.build_forward_table(
            scenario.part, actions, factory.sample_three_point_supports(
                scenario.part, 2, __import__("numpy").random.default_rng(0))))  # fmt: skip
    assert "Traceback" not in capsys.readouterr().err


def test_a_table_file_that_would_inflate_past_its_action_set_is_not_read(tmp_path, monkeypatch):
    import numpy as np

    from drake_push.control import factory
    from drake_push.scenario import load_scenario

    scenario = load_scenario(FREE)
    actions = factory.generate_actions(scenario.part)
    path = tmp_path / "table.npz"
    np.savez_compressed(path, samples=np.zeros((len(actions) * 20, 100, 3)))  # 20 times too big
    assert path.stat().st_size < 1 << 20
    monkeypatch.setattr(factory.ForwardTable, "load", lambda p: pytest.fail("it was inflated"))
    assert factory._read_table(path, actions) is None


@pytest.mark.parametrize("physics", ['[1, 2]', '{"pusher": {"radius": "wide"}}', '"text"',
                                     '{"physics": [1], "pusher": 3}', '[' * 5000])  # fmt: skip
def test_a_physics_json_of_any_shape_lists_without_a_traceback(tmp_path, capsys, physics):
    from drake_push.control.rule_cache import RuleCache

    from .test_rule_cache import PEG, make_rule

    cache = RuleCache(tmp_path)
    cache.store(PEG, [make_rule(3)])
    (cache.folder(PEG) / "physics.json").write_text(physics)
    assert main(["rules", "--cache", "--cache-dir", str(tmp_path)]) == 0
    assert "1 context rules" in capsys.readouterr().out


@pytest.mark.parametrize("theirs", ["rules/notes.txt", "rules/mine/keep.npz",
                                    "rules/{key}/notes.txt", "rules/{key}/keep.npz"])  # fmt: skip
def test_clearing_the_cache_removes_only_what_it_wrote(tmp_path, capsys, theirs):
    from drake_push.control.rule_cache import RuleCache, physics_key

    from .test_rule_cache import PEG, make_rule

    cache = RuleCache(tmp_path)
    cache.store(PEG, [make_rule(3), make_rule(5)])
    mine = tmp_path / theirs.format(key=physics_key(PEG))
    mine.parent.mkdir(parents=True, exist_ok=True)
    mine.write_text("the user's own\n")
    assert main(["rules", "--clear-cache", "--cache-dir", str(tmp_path)]) == 0
    assert "removed 2 rules" in capsys.readouterr().out
    assert mine.read_text() == "the user's own\n"
    assert len(cache.load(PEG)) == 0


def test_a_rule_cache_that_cannot_be_written_after_the_run_is_exit_3(tmp_path, monkeypatch,
                                                                     capsys):  # fmt: skip
    from drake_push import cli
    from drake_push.control.rule_cache import RuleCache

    from .test_rule_cache import PEG, make_rule

    cache = RuleCache(tmp_path)
    folder = cache.folder(PEG)
    folder.mkdir(parents=True)
    from drake_push.control.rule_cache import rule_file_name

    (folder / rule_file_name(make_rule(3).key)).mkdir()  # a folder where the rule goes
    with pytest.raises(OSError, match="1 of 1 rules not written"):
        cache.store(PEG, [make_rule(3)])
    code = cli.write_outputs("run", [("the rule cache", lambda: cache.store(PEG, [make_rule(3)]))],
                             lambda line: None)  # fmt: skip
    assert code == cli.EXIT_OUTPUT_FAILED
    assert "could not write the rule cache" in capsys.readouterr().err


# -- 10. Drake failing while the world is built: one line, exit 4 or 3 -----------------


def _failing(*args, **kwargs):
    raise RuntimeError("Meshcat: failed to listen on any port in [7000, 7099]\nat meshcat.cc:1")


@pytest.mark.parametrize("where", ["Meshcat in run", "Meshcat in the episode", "the diagram"])
def test_drake_failing_while_the_world_is_built_is_one_line(tmp_path, capsys, monkeypatch, where):
    import pydrake.geometry

    import drake_push.sim.episode as episode
    from drake_push.cli import EXIT_DRAKE_FAILED

    target = {"Meshcat in run": (pydrake.geometry, "Meshcat"),
              "Meshcat in the episode": (episode, "Meshcat"),
              "the diagram": (episode, "make_diagram")}[where]  # fmt: skip
    monkeypatch.setattr(*target, _failing)
    if where == "Meshcat in the episode":  # the CLI's own Meshcat is not made
        monkeypatch.setattr(pydrake.geometry, "Meshcat", lambda: None)
    html = tmp_path / "out.html"
    assert main(["run", str(FREE), "--html", str(html), "--quiet"]) == EXIT_DRAKE_FAILED
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "Traceback" not in error[0] and "failed to listen" in error[0]
    assert not html.exists()


def test_drake_failing_in_a_playback_is_one_line_and_the_report_is_whole(tmp_path, capsys,
                                                                         monkeypatch):  # fmt: skip
    import drake_push.sim.episode as episode
    from drake_push.cli import EXIT_OUTPUT_FAILED

    monkeypatch.setattr(episode, "Meshcat", _failing)
    out = tmp_path / "r"
    assert main(["report", str(SMALL), "--out", str(out), "--playbacks", "--quiet"]) == (
        EXIT_OUTPUT_FAILED
    )
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "playbacks" in error[0] and "failed to listen" in error[0]
    assert "Not replayed: Drake failed" in (out / "report.md").read_text()


# -- 8. exit 3 from run when the rule cache cannot be written --------------------------


def _fake_result(library):
    from types import SimpleNamespace

    return SimpleNamespace(
        final_error={"position": 0.0, "angle": 0.0}, success=True, stop_reason="success",
        controller="context", seed=0, pushes=1, sim_time_s=1.0, wall_time_s=1.0, replans=0,
        limit_cycle=False, chatter=False, traps_met=0, traps_escaped=0, stop_message="",
        context_rules={}, rule_library=library, to_dict=lambda: {"success": True},
    )  # fmt: skip


@pytest.mark.parametrize("fault", ["a folder where the rule goes", "disk full", "a file for the key"])
def test_run_exits_3_when_the_rule_cache_cannot_be_written(tmp_path, capsys, monkeypatch, fault):
    import errno

    import numpy as np

    import drake_push.sim.episode as episode
    from drake_push.cli import EXIT_OUTPUT_FAILED
    from drake_push.control.context import RuleLibrary
    from drake_push.control.rule_cache import RuleCache, rule_file_name
    from drake_push.scenario import load_scenario

    from .test_rule_cache import make_rule

    rule = make_rule(3)
    monkeypatch.setattr(episode, "run_episode",
                        lambda *a, **k: _fake_result(RuleLibrary((rule,))))  # fmt: skip
    cache = RuleCache(tmp_path / "cache")
    folder = cache.folder(load_scenario(FREE))
    if fault == "a folder where the rule goes":
        (folder / rule_file_name(rule.key)).mkdir(parents=True)
    elif fault == "a file for the key":
        folder.parent.mkdir(parents=True)
        folder.write_text("")
    else:

        def full(*args, **kwargs):
            raise OSError(errno.ENOSPC, "No space left on device")

        monkeypatch.setattr(np, "savez_compressed", full)
    json_out = tmp_path / "out.json"
    code = main(["run", str(FREE), "--controller", "context", "--cache-dir", str(cache.root),
                 "--json", str(json_out), "--quiet"])  # fmt: skip
    err = capsys.readouterr().err
    error = [line for line in err.splitlines() if "error:" in line]  # a load may warn besides
    assert code == EXIT_OUTPUT_FAILED and "Traceback" not in err
    assert len(error) == 1 and "could not write the rule cache" in error[0]
    assert "the other 1 output written" in error[0] and json_out.is_file()


# -- 5. every count has an upper bound in the range table --------------------------------


COUNTS = {
    "bench.seeds": ["bench", str(FREE), "--workers", "0", "--seeds", "{n}"],
    "bench.workers": ["bench", str(FREE), "--workers", "{n}"],
    "tune.seeds": ["tune", str(FREE), "--seeds", "{n}"],
    "tune.confirm": ["tune", str(FREE), "--confirm", "{n}"],
    "tune.candidates": ["tune", str(FREE), "--k", "{k}", "--l", "{k}", "--d", "0.02"],
    "changes.count": None,
    "bench.episodes": None,
}


@pytest.mark.parametrize("key", sorted(COUNTS))
def test_every_count_is_bounded_in_the_range_table_and_refused_past_it(tmp_path, capsys, key):
    import math

    from drake_push.scenario import RANGES

    bound = RANGES[key].high
    assert math.isfinite(bound) and bound <= 1_000_000, f"{key}: no stated upper bound"
    if COUNTS[key] is None:  # refused by the loader or the sweep: tested above and below
        return
    past = int(bound) + 1
    k = ",".join(str(2 + i % 10) for i in range(math.isqrt(past) + 1))
    argv = [a.format(n=past, k=k) for a in COUNTS[key]]
    assert main([*argv, "--quiet", "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "must be from" in error[0] and "got" in error[0]


def test_a_sweep_past_its_episode_bound_is_refused_before_it_starts(tmp_path, capsys):
    from drake_push.scenario import RANGES

    seeds = RANGES["bench.seeds"].high  # with the 4 controllers, over enough copies of one file
    folder = tmp_path / "many"
    folder.mkdir()
    text = FREE.read_text()
    copies = int(RANGES["bench.episodes"].high // (seeds * 4)) + 1
    for i in range(copies):
        (folder / f"s{i:03d}.yaml").write_text(text.replace("name: short_free", f"name: s{i}"))
    code = main(["bench", str(folder), "--seeds", str(int(seeds)), "--workers", "0",
                 "--out", str(tmp_path / "out"), "--quiet"])  # fmt: skip
    error = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(error) == 1 and "episodes" in error[0]
    assert not (tmp_path / "out").exists()


# -- 7, 4. SIGINT and SIGTERM on run and bench: one line, no orphan, no scratch, nothing lost -


WALL = ROOT / "tests" / "data" / "scenarios" / "short_wall.yaml"


def _live_processes(group: int) -> list[str]:
    """The processes of session/group ``group`` still running (a zombie has
    ended: only its parent's wait, here the sandbox's init, is left)."""
    import psutil

    alive = []
    for process in psutil.process_iter(["pid", "status", "cmdline"]):
        try:
            if os.getpgid(process.pid) == group and process.status() != psutil.STATUS_ZOMBIE:
                alive.append(" ".join(process.info["cmdline"] or [])[:120])
        except (ProcessLookupError, psutil.Error):
            continue
    return alive


def _interrupted(tmp_path: Path, argv: list[str], after: str, signum: int):
    """Runs ``drake-push ARGV`` in a session of its own, sends ``signum`` once
    it printed a line holding ``after``, and returns (status, the lines
    after the signal, the scratch folder's contents, processes left)."""
    import signal
    import sys

    scratch = tmp_path / "scratch"
    scratch.mkdir()
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(scratch),
           "DRAKE_PUSH_CACHE_DIR": str(tmp_path / "cache")}  # fmt: skip
    child = subprocess.Popen(
        [sys.executable, "-m", "drake_push.cli", *argv], stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    before = []
    try:
        for line in child.stderr:
            before.append(line)
            if after in line:
                break
        else:
            pytest.fail("the command ended before the signal: " + "".join(before))
        child.send_signal(signum)
        rest = child.stderr.read()
        status = child.wait(timeout=120)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    return status, "".join(before), rest, sorted(p.name for p in scratch.iterdir()), \
        _live_processes(child.pid)  # fmt: skip


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_an_interrupted_context_run_is_one_line_and_keeps_the_rules_it_learnt(tmp_path, signame):
    import signal

    from drake_push.cli import EXIT_INTERRUPTED, EXIT_TERMINATED
    from drake_push.control.rule_cache import RuleCache
    from drake_push.scenario import load_scenario

    signum = getattr(signal, signame)
    json_out = tmp_path / "out.json"
    status, before, rest, scratch, left = _interrupted(
        tmp_path, ["run", str(WALL), "--controller", "context", "--json", str(json_out)],
        "learnt the rule of context", signum,
    )  # fmt: skip
    code = EXIT_INTERRUPTED if signum == signal.SIGINT else EXIT_TERMINATED
    assert status in (code, -signum), before + rest  # a shell's $? is 128 + N for both
    assert "Traceback" not in before + rest
    lines = rest.strip().splitlines()
    assert lines[-1] == ("drake-push: interrupted" if code == EXIT_INTERRUPTED
                         else "drake-push: terminated")  # fmt: skip
    assert all(line.startswith("[short_wall]") for line in lines[:-1]), rest  # progress only
    assert scratch == [] and left == []
    assert not json_out.exists()  # written whole at the end, or not at all
    # The rules learnt before the signal are in the cache for the next run.
    learnt = before.count("learnt the rule of context")
    assert learnt >= 1
    assert len(RuleCache(tmp_path / "cache").load(load_scenario(WALL))) >= learnt


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_an_interrupted_bench_on_a_local_cluster_is_one_line_and_loses_no_record(tmp_path,
                                                                                signame):  # fmt: skip
    import signal

    from drake_push.cli import EXIT_INTERRUPTED, EXIT_TERMINATED
    from drake_push.evaluation.sweep import read_results

    signum = getattr(signal, signame)
    out = tmp_path / "out"
    status, before, rest, scratch, left = _interrupted(
        # Enough episodes that the first progress line (at most one per 5 s)
        # comes while most are still to run, however idle the machine: 4
        # episodes could all end before it.
        tmp_path, ["bench", str(FREE), "--seeds", "40", "--workers", "2",
                   "--controllers", "handcoded", "--out", str(out)],
        "/40 episodes", signum,
    )  # fmt: skip
    code = EXIT_INTERRUPTED if signum == signal.SIGINT else EXIT_TERMINATED
    assert status in (code, -signum), before + rest
    assert "Traceback" not in before + rest and "Error" not in rest  # no process printed one
    assert rest.strip().splitlines() == [
        "drake-push: interrupted" if code == EXIT_INTERRUPTED else "drake-push: terminated"
    ]
    assert scratch == [] and left == []  # Dask's scratch and every worker and episode gone
    # The episode said done is recorded, whole.
    lines = (out / "results.jsonl").read_text().splitlines(keepends=True)
    assert lines and all(line.endswith("\n") for line in lines)
    assert 1 <= len(read_results(out / "results.jsonl")) == len(lines) < 40


# -- 6. a --scheduler that takes the connection but is not Dask ---------------------------


@pytest.fixture(params=["http", "silent", "bytes"])
def not_a_scheduler(request):
    """A server on a free local port: an HTTP server's answer, none at all,
    or random bytes, to whatever is sent."""
    import socket
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    answer = {"http": b"HTTP/1.0 200 OK\r\nContent-Length: 2\r\n\r\nhi",
              "silent": b"", "bytes": bytes(range(256)) * 4}[request.param]  # fmt: skip
    held = []

    def serve() -> None:
        while True:
            try:
                connection, _ = server.accept()
            except OSError:  # closed: the test is over
                return
            held.append(connection)
            if answer:
                try:
                    connection.recv(4096)
                    connection.sendall(answer)
                except OSError:
                    pass

    threading.Thread(target=serve, daemon=True).start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    server.close()
    for connection in held:
        connection.close()


def test_a_scheduler_that_is_not_dask_is_refused_in_one_line_within_its_limit(tmp_path,
                                                                             not_a_scheduler):  # fmt: skip
    import sys

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = tmp_path / "out"
    try:
        done = subprocess.run(
            [sys.executable, "-m", "drake_push.cli", "bench", str(FREE), "--scheduler",
             not_a_scheduler, "--controllers", "handcoded", "--out", str(out), "--quiet"],
            capture_output=True, text=True, env=env, timeout=90,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail(f"bench --scheduler {not_a_scheduler} hung")
    error = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(error) == 1, done.stderr
    assert "scheduler" in error[0] and "Traceback" not in done.stderr
    assert not out.exists()  # refused before anything was written


# -- 10. tune's candidates are what the scenario loader takes ----------------------------


@pytest.mark.parametrize("option, key, value", [
    ("--d", "actions.push_length", "1e-300"), ("--d", "actions.push_length", "0.001"),
    ("--d", "actions.push_length", "0.002"), ("--d", "actions.push_length", "0.1"),
    ("--d", "actions.push_length", "0.10001"), ("--d", "actions.push_length", "1e300"),
    ("--k", "actions.points_per_edge", "20"), ("--k", "actions.points_per_edge", "21"),
    ("--l", "actions.directions", "31"), ("--l", "actions.directions", "32"),
])  # fmt: skip
def test_tune_takes_a_candidate_exactly_when_the_scenario_loader_does(tmp_path, capsys,
                                                                      monkeypatch, option, key,
                                                                      value):  # fmt: skip
    from drake_push.evaluation import tune
    from drake_push.scenario import ScenarioError, load_scenario

    try:
        load_scenario(FREE, [f"{key}={value}"])
        loads = True
    except ScenarioError:
        loads = False
    class Taken(Exception):
        pass

    def taken(*args, **kwargs):
        raise Taken

    monkeypatch.setattr(tune, "tune", taken)  # reached only when the candidate is taken
    argv = {"--k": "2", "--l": "3", "--d": "0.02"} | {option: value}
    argv = ["tune", str(FREE), *[x for pair in argv.items() for x in pair], "--seeds", "1",
            "--quiet", "--out", str(tmp_path / "out")]  # fmt: skip
    if loads:
        with pytest.raises(Taken):
            main(argv)
        return
    assert main(argv) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and option in error[0]


# -- 3. bench's outputs: checked first, and a write that fails later loses nothing -------


@pytest.mark.parametrize("case", ["results.jsonl a folder", "libraries a file"])
def test_a_bench_folder_whose_files_are_of_the_wrong_kind_is_refused_first(tmp_path, capsys,
                                                                           case):  # fmt: skip
    out = tmp_path / "out"
    out.mkdir()
    if case == "results.jsonl a folder":
        (out / "results.jsonl").mkdir()
    else:
        (out / "libraries").write_text("the user's own\n")
    assert main(["bench", str(FREE), "--workers", "0", "--controllers", "handcoded",
                 "--out", str(out), "--quiet"]) == 2  # fmt: skip
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--out" in error[0]
    assert sorted(p.name for p in out.iterdir()) == [case.split()[0]]


@pytest.mark.parametrize("fault", ["disk full on the second append", "a folder for the library"])
def test_a_write_that_fails_during_a_sweep_keeps_every_record_before_it(tmp_path, capsys,
                                                                        monkeypatch, fault):  # fmt: skip
    import errno

    from drake_push.evaluation import sweep
    from drake_push.evaluation.sweep import read_results

    out = tmp_path / "out"
    controller = "handcoded"
    if fault == "disk full on the second append":
        real_init = sweep.ResultsWriter.__init__

        class Full:  # the file's stream, full once a record is in it
            def __init__(self, stream):
                self.stream, self.lines = stream, 0

            def write(self, text):
                if self.lines == 1:
                    raise OSError(errno.ENOSPC, "No space left on device")
                self.lines += 1
                return self.stream.write(text)

            def __getattr__(self, name):
                return getattr(self.stream, name)

        def init(self, path):
            real_init(self, path)
            self._stream = Full(self._stream)

        monkeypatch.setattr(sweep.ResultsWriter, "__init__", init)
    else:  # every chain's library lands on one path, a folder
        controller = "context"
        monkeypatch.setattr(sweep, "key_digest", lambda key: "one")
        (out / "libraries" / "one.npz").mkdir(parents=True)
    code = main(["bench", str(FREE), "--workers", "0", "--seeds", "2", "--controllers",
                 controller, "--out", str(out), "--quiet"])  # fmt: skip
    error = capsys.readouterr().err.strip().splitlines()
    records = read_results(out / "results.jsonl")
    if fault == "disk full on the second append":
        assert code == 3 and len(error) == 1 and "No space left" in error[0]
        assert len(records) == 1 and "1 records appended before it are kept" in error[0]
    else:  # the sweep goes on: the episode is run again by a resume
        assert code == 0 and error == [] and len(records) == 2


# -- 9. a results line's names never name a file outside the report's folder -----------


@pytest.mark.parametrize("scenario", ["/".join(["..", "..", "escape"]), "a/b", "x" * 500, "nul\0byte", "ünï code",
                                      "..", ".hidden"])  # fmt: skip
def test_a_scenario_name_of_any_text_names_a_file_in_the_report_folder(tmp_path, capsys,
                                                                       scenario):  # fmt: skip
    from drake_push.evaluation.playback import MAX_EPISODE_NAME, episode_name

    records = [json.loads(line) for line in SMALL.read_text().splitlines()[:3]]
    for record in records:
        record["key"]["scenario"] = scenario
    path = tmp_path / "in" / "results.jsonl"
    path.parent.mkdir()
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    out = tmp_path / "in" / "r"
    assert main(["report", str(path), "--out", str(out), "--quiet"]) == 0
    made = {p.relative_to(tmp_path) for p in tmp_path.rglob("*")}
    assert all(str(p).startswith("in") for p in made)  # nothing beside the folders given
    assert {p.parent for p in out.rglob("*.png")} == {out}
    name = episode_name(records[0])
    assert "/" not in name and "\0" not in name and len(name) <= MAX_EPISODE_NAME
