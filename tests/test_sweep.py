"""``drake-push bench`` (:mod:`drake_push.evaluation.sweep`) on a tiny suite:
two scenarios cut to a fraction of a second of simulated time.

The same episodes run serially, on a LocalCluster and on a cluster reached
by its address give the same records; a killed sweep resumes with each
episode once; an episode that aborts its process is ``crashed`` and one
that raises ``failed``, the rest done; a broken file in a folder is
reported and the rest runs; and the context controller's rules travel
along their chain the same way serially and on Dask.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
from pathlib import Path

import cloudpickle
import pytest

from drake_push.cli import main
from drake_push.evaluation import sweep
from drake_push.evaluation.sweep import (
    RESULTS_FILE,
    EpisodeTask,
    SweepError,
    key_text,
    read_results,
    run_one,
    run_sweep,
    without_timing,
)

ROOT = Path(__file__).resolve().parent.parent
#: A free-table task and a contact task; short enough for a test.
TINY = ("l_shape_free_a", "wall_slide")
SHORT = ("run.max_sim_time=0.3",)
CONTROLLERS = ("handcoded", "learned")

# The crash and failure hooks below are defined here; Dask's workers cannot
# import this file, so they travel by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def by_key(records: list[dict]) -> dict[str, dict]:
    return {key_text(r["key"]): without_timing(r) for r in records}


def results(out: Path) -> list[dict]:
    return read_results(out / RESULTS_FILE)


@pytest.fixture(scope="module")
def suite(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("suite")
    for name in TINY:
        shutil.copy(ROOT / "scenarios" / f"{name}.yaml", folder)
    return folder


@pytest.fixture(scope="module")
def serial(suite, tmp_path_factory) -> Path:
    """The reference: the tiny sweep run serially, in this process."""
    out = tmp_path_factory.mktemp("serial")
    summary = run_sweep([suite], CONTROLLERS, 1, out, workers=0, overrides=SHORT)
    assert (summary.total, summary.ran, summary.skipped) == (4, 4, 0)
    return out


@pytest.fixture(scope="module")
def cluster():
    """A running two-worker Dask cluster, reached by its address."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=logging.ERROR,
    ) as running:
        yield running


def test_records_follow_the_contract(serial, suite):
    records = results(serial)
    assert len(records) == 4
    for record in records:
        assert record["status"] == "done"
        key = record["key"]
        assert set(key) >= {"scenario", "scenario_file", "scenario_sha256", "controller", "seed",
                            "code_version"}  # fmt: skip
        assert record["scenario"] == key["scenario"] and record["controller"] == key["controller"]
        assert Path(key["scenario_file"]).parent == suite
        assert record["trajectory"] and record["sim_time_s"] == pytest.approx(0.3, abs=0.05)
        # No index.json beside them: the suite field says "other".
        assert record["suite"]["task_class"] == "other"
        assert record["suite"]["feasible"] is True
        assert "rule_library" not in record  # free-space controllers
    assert {(r["scenario"], r["controller"]) for r in records} == {
        (s, c) for s in TINY for c in CONTROLLERS
    }


def test_serial_local_cluster_and_scheduler_address_agree(serial, suite, cluster, tmp_path):
    reference = by_key(results(serial))
    local = tmp_path / "local"
    run_sweep([suite], CONTROLLERS, 1, local, workers=2, overrides=SHORT)
    assert by_key(results(local)) == reference
    remote = tmp_path / "remote"
    run_sweep([suite], CONTROLLERS, 1, remote, scheduler=cluster.scheduler_address, overrides=SHORT)
    assert by_key(results(remote)) == reference


def test_a_killed_sweep_resumes_with_each_episode_once(serial, suite, tmp_path):
    lines = (serial / RESULTS_FILE).read_bytes().splitlines(keepends=True)
    out = tmp_path / "resumed"
    out.mkdir()
    # As a kill leaves it: one line whole, the next cut mid-way, the rest lost.
    (out / RESULTS_FILE).write_bytes(lines[0] + lines[1][: len(lines[1]) // 2])
    summary = run_sweep([suite], CONTROLLERS, 1, out, workers=0, overrides=SHORT)
    assert (summary.skipped, summary.ran) == (1, 3)
    records = results(out)
    keys = [key_text(r["key"]) for r in records]
    assert len(keys) == len(set(keys)) == 4
    assert by_key(records) == by_key(results(serial))
    # Run again: nothing left to do, nothing appended.
    again = run_sweep([suite], CONTROLLERS, 1, out, workers=0, overrides=SHORT)
    assert (again.skipped, again.ran) == (4, 0)
    assert len(results(out)) == 4


def test_a_changed_scenario_is_another_episode(serial, tmp_path):
    folder = tmp_path / "suite"
    folder.mkdir()
    scenario = folder / "l_shape_free_a.yaml"
    shutil.copy(ROOT / "scenarios" / "l_shape_free_a.yaml", scenario)
    out = tmp_path / "out"
    first = run_sweep([folder], ["handcoded"], 1, out, workers=0, episode=fake_episode)
    scenario.write_text(scenario.read_text() + "\n# changed\n")
    second = run_sweep([folder], ["handcoded"], 1, out, workers=0, episode=fake_episode)
    assert (first.ran, second.ran, second.skipped) == (1, 1, 0)
    assert len({r["key"]["scenario_sha256"] for r in results(out)}) == 2


def crash_or_raise(task: EpisodeTask, library=None):
    """Aborts the process on wall_slide (as a C++ abort in Drake would);
    raises on seed 1 of the rest; else runs the episode."""
    if "wall_slide" in task.path:
        os.abort()
    if task.seed == 1:
        raise RuntimeError("a bug in the episode")
    return run_one(task, library)


def test_a_crashing_episode_costs_only_itself(serial, suite, cluster, tmp_path):
    out = tmp_path / "crash"
    workers = set(cluster.scheduler_info["workers"])
    summary = run_sweep(
        [suite], ["learned"], 2, out, scheduler=cluster.scheduler_address, overrides=SHORT,
        episode=crash_or_raise,
    )  # fmt: skip
    assert (summary.ran, summary.crashed, summary.failed) == (4, 2, 1)
    status = {(r["scenario"], r["seed"]): r for r in results(out)}
    assert {k: r["status"] for k, r in status.items()} == {
        ("wall_slide", 0): "crashed",
        ("wall_slide", 1): "crashed",
        ("l_shape_free_a", 0): "done",
        ("l_shape_free_a", 1): "failed",
    }
    assert "SIGABRT" in status["wall_slide", 0]["error"]
    assert status["l_shape_free_a", 1]["error"] == "RuntimeError: a bug in the episode"
    assert "trajectory" not in status["wall_slide", 0]
    # The episode that ran is the one the serial sweep ran.
    done = without_timing(status["l_shape_free_a", 0])
    assert done == by_key(results(serial))[key_text(done["key"])]
    # The Dask workers lived on: only the episodes' own processes died.
    assert set(cluster.scheduler_info["workers"]) == workers


def fake_episode(task: EpisodeTask, library=None):
    """An instant stand-in for an episode (the tests of input handling)."""
    name = Path(task.path).stem
    return {"scenario": name, "controller": task.controller, "seed": task.seed,
            "success": True, "plan": {"feasible": True}}, None  # fmt: skip


def test_an_episode_process_is_replaced_after_its_episodes_or_past_its_memory(monkeypatch):
    """A child that has run ``max_episodes`` episodes, or whose resident
    memory passed ``max_rss_mb``, is closed after its episode and the next
    starts a fresh one; the outcomes are the same whichever process ran
    them. The limits may come from the environment, and a bad one is one
    clear error."""
    tasks = [EpisodeTask(f"/x/t{i}.yaml", "learned", i) for i in range(5)]

    def outcomes(process):
        try:
            return [process.run(fake_episode, task, None) for task in tasks]
        finally:
            process.close()

    unlimited = sweep.EpisodeProcess(max_episodes=0, max_rss_mb=0)
    reference = outcomes(unlimited)
    assert unlimited.started == 1
    every_two = sweep.EpisodeProcess(max_episodes=2, max_rss_mb=0)
    assert outcomes(every_two) == reference and every_two.started == 3
    assert sweep.resident_mb(os.getpid()) > 1  # (Linux: /proc tells)
    tiny = sweep.EpisodeProcess(max_episodes=0, max_rss_mb=1)  # any child is past 1 MiB
    assert outcomes(tiny) == reference and tiny.started == 5
    monkeypatch.setenv("DRAKE_PUSH_CHILD_EPISODES", "4")
    assert sweep.EpisodeProcess().max_episodes == 4
    monkeypatch.setenv("DRAKE_PUSH_CHILD_EPISODES", "many")
    with pytest.raises(ValueError, match="DRAKE_PUSH_CHILD_EPISODES: must be an integer"):
        sweep.EpisodeProcess()


def test_episodes_run_part_by_part_each_chain_first(tmp_path):
    """A sweep cut short holds whole parts: every episode of the first
    part (by file name) runs before any of the next, its chain first."""
    folder = tmp_path / "suite"
    folder.mkdir()
    for name in ("free_short__rect1", "free_short__l", "wall_slide__rect1", "wall_slide__l"):
        shutil.copy(ROOT / "scenarios" / "suite" / f"{name}.yaml", folder)
    out = tmp_path / "out"
    run_sweep([folder], ["handcoded", "context"], 1, out, workers=0, episode=fake_episode)
    order = [(r["key"]["scenario"], r["key"]["controller"]) for r in results(out)]
    assert order == [
        ("free_short__l", "context"), ("wall_slide__l", "context"),
        ("free_short__l", "handcoded"), ("wall_slide__l", "handcoded"),
        ("free_short__rect1", "context"), ("wall_slide__rect1", "context"),
        ("free_short__rect1", "handcoded"), ("wall_slide__rect1", "handcoded"),
    ]  # fmt: skip


def test_a_broken_file_in_a_folder_is_reported_and_the_rest_runs(tmp_path):
    folder = tmp_path / "suite"
    folder.mkdir()
    shutil.copy(ROOT / "scenarios" / "l_shape_free_a.yaml", folder)
    (folder / "broken.yaml").write_text("name: broken\nbounds: [0, 0, 1]\n")
    lines: list[str] = []
    out = tmp_path / "out"
    summary = run_sweep(
        [folder], ["handcoded", "learned"], 1, out, workers=0, progress=lines.append,
        episode=fake_episode,
    )  # fmt: skip
    assert [b.path for b in summary.broken] == [str(folder / "broken.yaml")]
    assert any("broken.yaml" in line and "object" in line for line in lines)
    # What is about to run and where, before anything has.
    assert lines[1] == ("4 episodes to run serially in this process; "
                        "a progress line at most every 5 s")  # fmt: skip
    records = results(out)
    failed = [r for r in records if r["status"] == "failed"]
    assert {r["controller"] for r in failed} == {"handcoded", "learned"}
    assert all("broken.yaml" in r["error"] and r["scenario"] == "broken" for r in failed)
    assert sorted(r["scenario"] for r in records if r["status"] == "done") == 2 * ["l_shape_free_a"]
    # Resumed, the broken file is reported again but not recorded twice.
    again = run_sweep([folder], ["handcoded", "learned"], 1, out, workers=0, episode=fake_episode)
    assert (again.ran, len(results(out))) == (0, 4)


def test_the_suite_index_gives_the_suite_field(tmp_path):
    folder = tmp_path / "suite"
    folder.mkdir()
    shutil.copy(ROOT / "scenarios" / "wall_slide.yaml", folder / "wall_slide.yaml")
    entry = {"file": "wall_slide.yaml", "name": "wall_slide", "task": "wall_slide",
             "task_class": "wall", "shape": "rectangle", "feasible": True, "changes": []}  # fmt: skip
    (folder / "index.json").write_text(json.dumps({"version": 1, "scenarios": [entry]}))
    run_sweep([folder], ["handcoded"], 1, tmp_path / "out", workers=0, episode=fake_episode)
    (record,) = results(tmp_path / "out")
    assert record["suite"] == {k: entry[k] for k in ("task", "task_class", "shape", "feasible",
                                                      "changes")}  # fmt: skip


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--controllers", "learned,psychic"], "unknown controller 'psychic'"),
        (["--seeds", "0"], "--seeds must be from 1 to 10000"),
        (["--workers", "-1"], "--workers must be from 0 to"),
        (["--scheduler", "tcp://127.0.0.1:1"], "cannot reach the Dask scheduler"),
        (["--scheduler", "not an address"], "cannot reach the Dask scheduler"),
    ],
)
def test_bad_arguments_are_one_error_with_exit_2(
    arguments, message, suite, tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr(sweep, "SCHEDULER_TIMEOUT_S", 1.0)
    out = tmp_path / "out"
    assert main(["bench", str(suite), "--out", str(out), *arguments]) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("drake-push bench: error:") and message in error
    assert len(error.splitlines()) == 1
    assert not out.exists()  # nothing written


def test_the_scheduler_address_may_come_from_the_environment(suite, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep, "SCHEDULER_TIMEOUT_S", 1.0)
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://127.0.0.1:1")
    assert main(["bench", str(suite), "--out", str(tmp_path / "out")]) == 2
    assert "at tcp://127.0.0.1:1" in capsys.readouterr().err


def test_no_scenarios_and_a_broken_named_file_are_bad_input(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["bench", str(empty), "--out", str(tmp_path / "out")]) == 2
    assert "no scenario to run" in capsys.readouterr().err
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: broken\n")
    assert main(["bench", str(broken), "--out", str(tmp_path / "out")]) == 2
    assert "broken.yaml" in capsys.readouterr().err
    with pytest.raises(SweepError, match="seeds must be from 1 to 10000"):
        run_sweep([empty], ["learned"], 0, tmp_path / "out", workers=0)


#: Two tasks of the same part (a copy of wall_slide, the part against the
#: wall at the start): the first learns the rule of the context it starts
#: in, the second finds it. One trial per action at a 20 ms step, and 0.3 s
#: of simulated time: a rule and no more.
CHAIN = ("wall_slide_a", "wall_slide_b")
CHAIN_SETTINGS = (
    "run.max_sim_time=0.3",
    "context.trial_samples=1",
    "context.trial_time_step=0.02",
)


def test_rules_carry_along_the_chain_the_same_serially_and_on_dask(cluster, tmp_path, monkeypatch):
    from drake_push.control.context import RuleLibrary

    user_cache = tmp_path / "user_cache"
    monkeypatch.setenv("DRAKE_PUSH_CACHE_DIR", str(user_cache))

    folder = tmp_path / "suite"
    folder.mkdir()
    for name in CHAIN:
        text = (ROOT / "scenarios" / "wall_slide.yaml").read_text()
        (folder / f"{name}.yaml").write_text(text.replace("name: wall_slide", f"name: {name}"))
    serial_out, dask_out = tmp_path / "serial", tmp_path / "dask"
    run_sweep([folder], ["context"], 1, serial_out, workers=0, overrides=CHAIN_SETTINGS)
    records = {r["scenario"]: r for r in results(serial_out)}
    first, second = records["wall_slide_a"], records["wall_slide_b"]
    assert first["rule_library"]["order"] == 0 and second["rule_library"]["order"] == 1
    assert first["rule_library"]["part"] == second["rule_library"]["part"]
    assert first["rule_library"]["known_at_start"] == 0
    learnt = first["context_rules"]["learnt"]
    assert learnt >= 1
    assert second["rule_library"]["known_at_start"] == learnt
    assert second["context_rules"]["known_at_start"] == learnt
    assert second["context_rules"]["learnt"] == 0  # the same context: found, not learnt
    assert not (user_cache / "rules").exists()  # the user's rule cache is left alone

    run_sweep([folder], ["context"], 1, dask_out, scheduler=cluster.scheduler_address,
              overrides=CHAIN_SETTINGS)  # fmt: skip
    assert by_key(results(dask_out)) == by_key(results(serial_out))
    libraries = [sorted(p.name for p in (out / "libraries").iterdir())
                 for out in (serial_out, dask_out)]  # fmt: skip
    assert libraries[0] == libraries[1] and len(libraries[0]) == 2
    for name in libraries[0]:
        a, b = (RuleLibrary.load(out / "libraries" / name) for out in (serial_out, dask_out))
        assert [str(r.key) for r in a.rules] == [str(r.key) for r in b.rules]

    # Resumed after losing the second line, the chain takes up the first's
    # library from disk: the same record again.
    lines = (serial_out / RESULTS_FILE).read_bytes().splitlines(keepends=True)
    first_line = next(line for line in lines if b'"order":0' in line)
    (serial_out / RESULTS_FILE).write_bytes(first_line)
    summary = run_sweep([folder], ["context"], 1, serial_out, workers=0, overrides=CHAIN_SETTINGS)
    assert (summary.skipped, summary.ran) == (1, 1)
    assert by_key(results(serial_out)) == by_key(results(dask_out))


def test_the_code_version_names_the_commit_and_any_changes():
    import subprocess

    version = sweep.code_version()
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True)  # fmt: skip
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    assert head.stdout.strip() in version  # "<tag>-<n>-g<hash>" on a tagged checkout
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True).stdout.strip()  # fmt: skip
    assert ("-dirty-" in version) == bool(dirty)


def test_two_sweeps_cannot_write_one_results_file(tmp_path):
    holder = sweep.ResultsWriter(tmp_path / RESULTS_FILE)
    try:
        with pytest.raises(SweepError, match="another sweep is writing it"):
            sweep.ResultsWriter(tmp_path / RESULTS_FILE)
    finally:
        holder.close()
    sweep.ResultsWriter(tmp_path / RESULTS_FILE).close()  # free again
