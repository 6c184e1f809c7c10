"""The built-in scenarios by name: every one found from any folder, a
"did you mean" for a near miss, ``drake-push scenarios`` listing them one
line each, ``--version``, and messages that count in English."""

from __future__ import annotations

import re

import pytest

from drake_push import catalogue
from drake_push.cli import EXIT_BAD_INPUT, main

from .conftest import ROOT, SCENARIO_FILES

pytestmark = pytest.mark.quick


def test_every_scenario_file_of_the_repository_is_a_built_in_name():
    names = catalogue.builtin_names()
    files = sorted((ROOT / "scenarios").rglob("*.yaml"))
    assert len(names) == len(files) and len(set(names)) == len(names)
    assert {f.stem for f in SCENARIO_FILES} <= set(names)
    assert "changing/door_opens" in names and "suite/clutter_dense__l" in names
    # The hand-written ones first, the suite's last.
    assert names.index("peg_in_hole") < names.index("changing/door_opens")
    assert names.index("changing/door_opens") < names.index("suite/clutter_dense__l")
    assert catalogue.BUILTIN_DIR.resolve() == (ROOT / "scenarios").resolve()


@pytest.mark.parametrize(
    "argument, name",
    [
        ("peg_in_hole", "peg_in_hole"),
        ("changing/door_opens", "changing/door_opens"),
        ("scenarios/changing/door_opens.yaml", "changing/door_opens"),
        ("suite/free_short__l.yml", "suite/free_short__l"),
    ],
)
def test_a_built_in_is_found_by_its_name_or_the_readme_s_path(argument, name):
    assert catalogue.find_builtin(argument) == catalogue.BUILTIN_DIR / f"{name}.yaml"


@pytest.mark.parametrize("argument", ["", "../pyproject", "/etc/passwd", "no_such", "suite"])
def test_what_is_not_a_built_in_is_none(argument):
    assert catalogue.find_builtin(argument) is None


def test_built_in_folders_are_found_by_name():
    assert catalogue.find_builtin_folder("suite") == catalogue.BUILTIN_DIR / "suite"
    assert catalogue.find_builtin_folder("scenarios/changing/") == (
        catalogue.BUILTIN_DIR / "changing"
    )
    assert catalogue.find_builtin_folder("peg_in_hole") is None


def test_changing_door_opens_plans_by_name_from_another_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "changing/door_opens", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("door_opens: path found: ")
    # The world after the door opens is one straight segment: said in English.
    assert "path found: 1 segment, " in out and "1 segments" not in out


@pytest.mark.parametrize(
    "typed, suggested",
    [
        ("peg_in_hol", "did you mean peg_in_hole or peg_in_hole_seated?"),
        ("door_opens", "did you mean changing/door_opens?"),
        ("l_shape_fre_a", "did you mean l_shape_free_a or l_shape_free_b?"),
    ],
)
def test_a_near_miss_gets_a_did_you_mean(typed, suggested, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["plan", typed]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"{typed}: no such scenario file or built-in scenario; {suggested}" in err
    assert "drake-push scenarios lists the built-in ones" in err


def test_a_name_like_none_says_where_the_list_is(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "zzzz"]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "did you mean" not in err and "drake-push scenarios lists" in err


def test_the_scenarios_command_lists_each_built_in_on_one_line(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    hand_written = catalogue.builtin_names(suite=False)
    assert lines[0].startswith(f"{len(catalogue.builtin_names())} built-in scenarios in ")
    listed = [line.split()[0] for line in lines[1:]]
    assert listed == hand_written + ["suite/"]
    peg = next(line for line in lines if line.split()[0] == "peg_in_hole")
    assert "Peg-in-hole by pushing" in peg and len(peg) <= 100
    assert re.search(r"suite/ +600 generated tasks", lines[-1])


def test_the_scenarios_command_lists_the_suite_with_all(capsys):
    assert main(["scenarios", "--all"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines[1:]] == catalogue.builtin_names()


def test_version_names_the_distribution_and_where_it_was_imported_from(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert re.match(r"drake-push \S+ from \S+drake_push \(Python 3\.\d+\.\d+, Drake \S+\)\n", out)
    assert str(ROOT / "drake_push") in out
