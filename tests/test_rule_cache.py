"""The rule cache: keyed by the part and physics (not the task), written
whole, safe with two runs at once, refusing a corrupt entry without losing
the rest; and ``drake-push run``'s cache flags."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from drake_push.cli import build_parser, main
from drake_push.control.actions import ActionSet, ForwardTable
from drake_push.control.context import ContextKey, ContextRule, RuleLibrary, part_signature
from drake_push.control.rule_cache import (
    CACHE_DIR_VARIABLE,
    EXCLUDED_FIELDS,
    INCLUDED_FIELDS,
    RuleCache,
    default_cache_dir,
    physics_description,
    physics_key,
    rule_file_name,
)
from drake_push.scenario import (
    Friction,
    HydroelasticModuli,
    Obstacle,
    ObstacleChange,
    Scenario,
    load_scenario,
    scenario_from_dict,
)
from drake_push.shapes import shape

from .conftest import ROOT

PEG_FILE = ROOT / "scenarios" / "peg_in_hole.yaml"
PEG = load_scenario(PEG_FILE)
SIGNATURE = part_signature(PEG.part, 0.3, PEG.pusher.radius)


def make_rule(code: int, seed: int = 0, actions: int = 4, task: str = "peg_in_hole"):
    rng = np.random.default_rng(seed)
    table = ForwardTable(
        ActionSet(
            rng.normal(size=(actions, 2)), rng.normal(size=(actions, 2)),
            rng.integers(0, 4, actions), rng.normal(size=actions),
        ),
        rng.normal(size=(actions, 2, 3)),
        0.3,
        0.005,
    )  # fmt: skip
    return ContextRule(ContextKey(SIGNATURE, "orthogonal", code), table, (0.1, 0.2, 0.3), task, 8)


def replaced(scenario: Scenario, path: str, value) -> Scenario:
    """``scenario`` with the field at dotted ``path`` set to ``value``."""
    head, _, rest = path.partition(".")
    if not rest:
        return dataclasses.replace(scenario, **{head: value})
    return dataclasses.replace(scenario, **{head: replaced(getattr(scenario, head), rest, value)})


def with_plant(scenario: Scenario, **fields) -> Scenario:
    plant = {**scenario.physics.plant_config, **fields}
    return replaced(scenario, "physics.plant", tuple(plant.items()))


# --- The key ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "change",
    [
        lambda s: replaced(s, "object.polygon", shape("L")),
        lambda s: replaced(s, "object.height", 0.04),
        lambda s: replaced(s, "object.mass", 0.3),
        lambda s: replaced(s, "physics.friction", Friction(pusher_part=0.4)),
        lambda s: replaced(s, "physics.friction", Friction(part_table=0.25)),
        lambda s: replaced(s, "physics.friction", Friction(part_obstacle=0.5)),
        lambda s: replaced(s, "physics.hydroelastic_modulus", HydroelasticModuli(pusher=1e6)),
        lambda s: replaced(s, "physics.dissipation", 2.0),
        lambda s: replaced(s, "physics.supports", "uniform"),
        lambda s: replaced(s, "physics.foot_radius", 0.002),
        lambda s: replaced(s, "physics.obstacle_height", 0.02),
        lambda s: with_plant(s, time_step=0.005),
        lambda s: replaced(s, "physics.foot_contact", "hydroelastic"),
        lambda s: with_plant(s, contact_model="point"),
        lambda s: with_plant(s, penetration_allowance=0.001),
        lambda s: replaced(s, "pusher.radius", 0.006),
        lambda s: replaced(s, "pusher.push_speed", 0.04),
        lambda s: replaced(s, "pusher.travel_speed", 0.2),
        lambda s: replaced(s, "noise.position", 0.005),
        lambda s: replaced(s, "noise.direction", 0.1),
        lambda s: replaced(s, "noise.angle", 0.05),
        lambda s: replaced(s, "context.neighbourhood", "full"),
        lambda s: replaced(s, "context.cell_size", 0.005),
        lambda s: replaced(s, "context.theta_slices", 64),
        lambda s: replaced(s, "context.orientation_sectors", 4),
        lambda s: replaced(s, "context.trial_samples", 3),
        lambda s: replaced(s, "context.trial_time_step", 0.005),
        lambda s: replaced(s, "actions.points_per_edge", 3),
        lambda s: replaced(s, "actions.directions", 7),
        lambda s: replaced(s, "actions.push_length", 0.03),
        lambda s: replaced(s, "actions.max_angle", 0.5),
    ],
)  # fmt: skip
def test_another_part_or_other_physics_misses(change):
    assert physics_key(change(PEG)) != physics_key(PEG)


@pytest.mark.parametrize(
    "change",
    [
        lambda s: replaced(s, "obstacles", (Obstacle("box", shape("square")),)),
        lambda s: replaced(s, "obstacles", ()),
        lambda s: replaced(s, "changes", (ObstacleChange("at", 5.0, "remove", s.obstacles[0].name),)),
        lambda s: replaced(s, "start", np.array([0.2, 0.15, 0.0])),
        lambda s: replaced(s, "goal", np.array([0.3, 0.2, 1.0])),
        lambda s: replaced(s, "name", "another_task"),
        lambda s: replaced(s, "bounds", (0.0, 0.0, 1.0, 1.0)),
        lambda s: replaced(s, "run.max_pushes", 7),
        lambda s: replaced(s, "tolerance.position", 0.002),
        lambda s: replaced(s, "object.shape", "something"),
        lambda s: replaced(s, "context.relearn", False),
        lambda s: replaced(s, "context.relearn_distance", 0.05),
        lambda s: replaced(s, "context.refine", True),
        lambda s: replaced(s, "estimation.method", "filter"),
    ],
)  # fmt: skip
def test_another_task_of_the_same_part_and_physics_hits(change):
    assert physics_key(change(PEG)) == physics_key(PEG)


def test_every_scenario_field_is_either_keyed_or_listed_as_excluded():
    """A field added to Scenario must be put on one side or the other."""
    top = {f.name for f in dataclasses.fields(Scenario)}
    excluded = {name for name in EXCLUDED_FIELDS if "." not in name}
    assert top == set(INCLUDED_FIELDS) | excluded and not set(INCLUDED_FIELDS) & excluded


def test_every_field_of_the_keyed_settings_is_in_the_key():
    """Hashed generically: each leaf field of the keyed dataclasses is in
    the description, so a new field is keyed without a change."""
    description = physics_description(PEG)
    for name in INCLUDED_FIELDS:
        value = getattr(PEG, name)
        for f in dataclasses.fields(value):
            if f"{name}.{f.name}" not in EXCLUDED_FIELDS:
                assert f.name in description[name], f"{name}.{f.name}"
    assert set(description["physics"]["friction"]) == {"pusher_part", "part_table", "part_obstacle"}
    assert description["actions"] == {"points_per_edge": 4, "directions": 5,
                                      "max_angle": pytest.approx(np.radians(60)), "push_length": 0.02}  # fmt: skip
    assert description["trial_model_version"] >= 1


def test_the_key_reads_the_plant_config_as_a_mapping_and_the_same_file_the_same_way():
    reordered = replaced(PEG, "physics.plant", tuple(reversed(PEG.physics.plant)))
    assert physics_key(reordered) == physics_key(PEG)
    assert physics_key(load_scenario(PEG_FILE)) == physics_key(PEG)
    # A setting written out at its default is the default.
    data = yaml.safe_load(PEG_FILE.read_text())
    data["physics"] = {"plant": {"time_step": 0.01}, "friction": {"pusher_part": 0.3},
                       "foot_contact": "point"}  # fmt: skip
    assert physics_key(scenario_from_dict(data)) == physics_key(PEG)
    # The seated peg is another task of the same part.
    seated = load_scenario(ROOT / "scenarios" / "peg_in_hole_seated.yaml")
    assert not np.array_equal(seated.goal, PEG.goal)
    assert physics_key(seated) == physics_key(PEG)


def test_rules_stored_for_one_task_load_for_another_and_not_for_other_physics(tmp_path):
    cache = RuleCache(tmp_path)
    assert len(cache.load(PEG)) == 0
    assert cache.store(PEG, RuleLibrary((make_rule(5), make_rule(12)))) == 2
    other_task = replaced(replaced(PEG, "obstacles", ()), "name", "free_task")
    loaded = cache.load(other_task)
    assert sorted(r.key.code for r in loaded.rules) == [5, 12]
    np.testing.assert_array_equal(
        loaded.find_control(make_rule(5).key).table.samples, make_rule(5).table.samples
    )
    assert len(cache.load(replaced(PEG, "physics.friction", Friction(part_table=0.2)))) == 0
    assert len(cache.load(replaced(PEG, "pusher.radius", 0.004))) == 0
    assert len(cache.load(with_plant(PEG, time_step=0.002))) == 0
    folder = cache.folder(PEG)
    assert folder.parent == tmp_path / "rules" and folder.name == physics_key(PEG)
    description = json.loads((folder / "physics.json").read_text())
    assert description["pusher"]["radius"] == PEG.pusher.radius


# --- Writes ----------------------------------------------------------------------


def test_a_failing_write_leaves_no_file_nor_temporary_and_keeps_the_old_rule(tmp_path, monkeypatch):
    cache = RuleCache(tmp_path, warn=(warnings := []).append)
    assert cache.store(PEG, [make_rule(5)]) == 1
    folder = cache.folder(PEG)
    before = (folder / rule_file_name(make_rule(5).key)).read_bytes()

    def failing(handle, **arrays):
        handle.write(b"PK\x03\x04 half a zip")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", failing)
    # Told to the caller (drake-push run: exit 3), not only warned of.
    with pytest.raises(OSError, match="2 of 2 rules not written.*No space left"):
        cache.store(PEG, [make_rule(5, seed=1), make_rule(9)])
    names = {p.name for p in folder.iterdir()}
    assert names == {"physics.json", rule_file_name(make_rule(5).key)}
    assert (folder / rule_file_name(make_rule(5).key)).read_bytes() == before
    monkeypatch.undo()
    assert [r.key.code for r in cache.load(PEG).rules] == [5]


def test_a_write_in_progress_is_not_read(tmp_path):
    cache = RuleCache(tmp_path)
    cache.store(PEG, [make_rule(5)])
    (cache.folder(PEG) / ".x-orthogonal-9-0.npz.abc123.npz").write_bytes(b"PK half")
    assert [r.key.code for r in cache.load(PEG).rules] == [5]


WRITER = """
import sys, time
from pathlib import Path
from drake_push.control.rule_cache import RuleCache
from drake_push.scenario import load_scenario
from tests.test_rule_cache import PEG_FILE, make_rule

root, first, last = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
cache, scenario = RuleCache(root), load_scenario(PEG_FILE)
Path(root, f"ready{first}").touch()
while not Path(root, "go").exists():
    time.sleep(0.001)
for round_ in range(3):
    for code in range(first, last + 1):
        cache.store(scenario, [make_rule(code, seed=code)])
    cache.store(scenario, [make_rule(63, seed=round_)])  # both write this one too
"""


def test_two_runs_at_once_keep_both_runs_rules(tmp_path):
    """Two processes storing different rules (and one the same) at once."""
    first, second = list(range(1, 11)), list(range(11, 21))
    writers = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path), str(c[0]), str(c[-1])],
                         cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
        for c in (first, second)
    ]  # fmt: skip
    deadline = time.monotonic() + 60
    while not all((tmp_path / f"ready{c}").exists() for c in (1, 11)):
        assert time.monotonic() < deadline and all(w.poll() is None for w in writers)
        time.sleep(0.01)
    (tmp_path / "go").touch()
    assert [w.wait(60) for w in writers] == [0, 0]
    warnings: list[str] = []
    loaded = RuleCache(tmp_path, warn=warnings.append).load(PEG)
    assert not warnings
    assert sorted(r.key.code for r in loaded.rules) == first + second + [63]
    for code in first + second:
        np.testing.assert_array_equal(
            loaded.find_control(make_rule(code).key).table.samples,
            make_rule(code, seed=code).table.samples,
        )
    folder = RuleCache(tmp_path).folder(PEG)
    assert [p.name for p in folder.iterdir() if p.name.startswith(".")] == []


# --- Corrupt entries -----------------------------------------------------------------


def test_a_corrupt_entry_is_refused_by_name_without_losing_the_rest(tmp_path):
    warnings: list[str] = []
    cache = RuleCache(tmp_path, warn=warnings.append)
    cache.store(PEG, [make_rule(code) for code in (1, 2, 3, 4)])
    folder = cache.folder(PEG)
    garbage = folder / rule_file_name(make_rule(2).key)
    garbage.write_bytes(b"not a zip at all")
    truncated = folder / rule_file_name(make_rule(3).key)
    truncated.write_bytes(truncated.read_bytes()[:100])
    misnamed = folder / rule_file_name(make_rule(4).key)
    RuleLibrary((make_rule(7),)).save(misnamed)  # holds another rule than its name says
    loaded = cache.load(PEG)
    assert [r.key.code for r in loaded.rules] == [1]
    assert len(warnings) == 3
    for path, warning in zip(sorted((garbage, truncated, misnamed)), warnings):
        assert str(path) in warning and "\n" not in warning
    with pytest.raises(ValueError, match="not a rule library"):
        RuleLibrary.load(truncated)  # a truncated zip too (and so for --rules FILE)
    assert garbage.read_bytes() == b"not a zip at all"  # left for the user to look at
    # A fresh rule for a refused key replaces the corrupt file.
    cache.store(PEG, [make_rule(2)])
    assert sorted(r.key.code for r in cache.load(PEG).rules) == [1, 2]


def _nan_samples(arrays):
    arrays["r0_samples"][0, 0, 0] = np.nan


@pytest.mark.parametrize(
    "header, change, message",
    [("[1]", None, "header is a JSON list"),
     (None, _nan_samples, "r0_samples: holds NaN"),
     (None, lambda a: a.__setitem__("r0_samples", a["r0_samples"][:-1]), "r0_samples: shape"),
     ("pose", None, "pose: [0.5] (list), expected 3 finite numbers")],
)  # fmt: skip
def test_an_entry_failing_the_library_checks_is_skipped_in_one_line(tmp_path, header, change,
                                                                    message):  # fmt: skip
    """The rule files' validation (issue 13) reaches the cache: a corrupt
    entry is skipped with one line naming it and its fault; the rest load."""
    warnings: list[str] = []
    cache = RuleCache(tmp_path, warn=warnings.append)
    cache.store(PEG, [make_rule(code) for code in (1, 2)])
    path = cache.folder(PEG) / rule_file_name(make_rule(2).key)
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    meta = json.loads(str(arrays["header"]))
    if header == "pose":
        meta["rules"][0]["pose"] = [0.5]
    arrays["header"] = np.array(header if header not in (None, "pose") else json.dumps(meta))
    if change is not None:
        change(arrays)
    np.savez(path, **arrays)
    assert [r.key.code for r in cache.load(PEG).rules] == [1]
    (warning,) = warnings
    assert warning.startswith(f"rule cache: skipped {path}: ") and message in warning
    assert "\n" not in warning


def test_listing_and_clearing(tmp_path):
    cache = RuleCache(tmp_path, warn=lambda line: None)
    assert cache.entries() == [] and cache.clear() == 0
    cache.store(PEG, [make_rule(1), make_rule(2)])
    other = replaced(PEG, "pusher.radius", 0.004)
    cache.store(other, [make_rule(3)])
    entries = {e.key: e for e in cache.entries()}
    assert {k: len(e.rules) for k, e in entries.items()} == {
        physics_key(PEG): 2,
        physics_key(other): 1,
    }
    assert entries[physics_key(other)].description["pusher"]["radius"] == 0.004
    assert cache.clear(other) == 1 and len(cache.load(PEG)) == 2
    assert cache.clear() == 2 and cache.entries() == []


# --- Where the cache lives --------------------------------------------------------------


def test_the_folder_comes_from_the_variable_then_xdg_then_home(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv(CACHE_DIR_VARIABLE, str(tmp_path / "mine"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "mine" and RuleCache().root == tmp_path / "mine"
    monkeypatch.setenv(CACHE_DIR_VARIABLE, "")  # empty: unset
    assert default_cache_dir() == tmp_path / "xdg" / "drake_push"
    monkeypatch.delenv(CACHE_DIR_VARIABLE)
    assert RuleCache().root == tmp_path / "xdg" / "drake_push"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/path")  # XDG: ignored
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "drake_push"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "drake_push"
    assert RuleCache(tmp_path / "given").rules_dir == tmp_path / "given" / "rules"


# --- The command line ---------------------------------------------------------------------


def test_the_run_flags_parse():
    args = build_parser().parse_args(["run", "peg_in_hole", "--controller", "context",
                                      "--cache-dir", "/somewhere"])  # fmt: skip
    assert args.cache_dir == "/somewhere" and not args.no_cache
    args = build_parser().parse_args(
        ["run", "peg_in_hole", "--controller", "context", "--no-cache"]
    )
    assert args.no_cache and args.cache_dir is None


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--rules", "{tmp}/r.npz", "--cache-dir", "{tmp}"], "--rules and --cache-dir"),
        (["--cache-dir", "{tmp}", "--no-cache"], "--cache-dir and --no-cache"),
        (["--cache-dir", ""], "--cache-dir must name a folder"),
        (["--cache-dir", "{tmp}/a_file"], "not a folder"),
        (["--cache-dir", "{tmp}/a_file/below"], "cannot be used"),
        (["--no-cache=yes"], "ignored explicit argument"),
    ],
)  # fmt: skip
def test_bad_cache_flags_exit_2_with_one_line(extra, message, tmp_path, capsys):
    (tmp_path / "a_file").write_text("x")
    extra = [e.format(tmp=tmp_path) for e in extra]
    assert main(["run", "peg_in_hole", "--controller", "context", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_cache_dir_needs_the_context_controller(tmp_path, capsys):
    assert main(["run", "peg_in_hole", "--cache-dir", str(tmp_path)]) == 2
    assert "--cache-dir needs --controller context" in capsys.readouterr().err


def test_an_unusable_cache_from_the_variable_is_named(tmp_path, monkeypatch, capsys):
    (tmp_path / "a_file").write_text("x")
    monkeypatch.setenv(CACHE_DIR_VARIABLE, str(tmp_path / "a_file"))
    assert main(["run", "peg_in_hole", "--controller", "context"]) == 2
    err = capsys.readouterr().err
    assert (
        f"${CACHE_DIR_VARIABLE}" in err and "a_file" in err and len(err.strip().splitlines()) == 1
    )


def test_rules_lists_and_clears_the_cache(tmp_path, monkeypatch, capsys):
    cache = RuleCache(tmp_path)
    cache.store(PEG, [make_rule(5), make_rule(12, task="peg_in_hole_seated")])
    assert main(["rules", "--cache-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "2 context rules for 1 parts and physics" in out and physics_key(PEG) in out
    assert "learnt on peg_in_hole, peg_in_hole_seated" in out
    monkeypatch.setenv(CACHE_DIR_VARIABLE, str(tmp_path))
    assert main(["rules", "--cache"]) == 0 and physics_key(PEG) in capsys.readouterr().out
    assert main(["rules"]) == 2
    assert "give a RULES.npz file, or --cache" in capsys.readouterr().err
    assert main(["rules", "x.npz", "--cache"]) == 2
    assert main(["rules", "--clear-cache"]) == 0
    assert "removed 2 rules" in capsys.readouterr().out and cache.entries() == []


# --- End to end, in CI time ---------------------------------------------------------------


@pytest.fixture(scope="module")
def wall(tmp_path_factory):
    """The wall-slide task (it starts in contact, so the first push needs a
    rule) with one trial per action at a coarse 20 ms step (cheap rules:
    what is tested is where they come from and go to)."""
    folder = tmp_path_factory.mktemp("cached_runs")
    data = yaml.safe_load((ROOT / "scenarios" / "wall_slide.yaml").read_text())
    data["context"] = {"trial_samples": 1, "trial_time_step": 0.02}
    path = folder / "wall.yaml"
    path.write_text(yaml.safe_dump(data))
    return folder, path


def run(path: Path, out: Path, *extra: str) -> dict:
    status = main(["run", str(path), "--controller", "context", "--max-pushes", "1",
                   "--json", str(out), *extra])  # fmt: skip
    assert status in (0, 1)
    return json.loads(out.read_text())["context_rules"]


def snapshot(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in folder.rglob("*")}


def test_a_second_run_takes_the_rules_from_the_cache_and_learns_none(wall, capsys, monkeypatch):
    folder, path = wall
    cache_dir = folder / "cache"
    first = run(path, folder / "first.json", "--cache-dir", str(cache_dir))
    assert first["from_cache"] == 0 and first["known_at_start"] == 0 and first["learnt"] >= 1
    err = capsys.readouterr().err
    assert f"0 rules from the cache, {first['learnt']} new stored" in err
    stored = RuleCache(cache_dir).load(load_scenario(path))
    assert sorted(str(r.key) for r in stored.rules) == sorted(first["learnt_rules"])

    monkeypatch.setenv(CACHE_DIR_VARIABLE, str(cache_dir))  # the default cache from now on
    second = run(path, folder / "second.json")
    assert second["from_cache"] == second["known_at_start"] == first["learnt"]
    assert second["learnt"] == 0 and second["trials"] == 0
    assert f"{first['learnt']} rules from the cache, 0 new stored" in capsys.readouterr().err

    # --rules FILE means that file only, and --no-cache no cache: neither
    # reads the cache (they learn again) nor writes to it.
    before = snapshot(cache_dir)
    rules = folder / "rules.npz"
    only_file = run(path, folder / "third.json", "--rules", str(rules))
    assert only_file["known_at_start"] == 0 and only_file["learnt"] >= 1
    assert "from_cache" not in only_file and rules.exists()
    none = run(path, folder / "fourth.json", "--no-cache")
    assert none["known_at_start"] == 0 and none["learnt"] >= 1 and "from_cache" not in none
    assert snapshot(cache_dir) == before
