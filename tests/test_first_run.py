"""A first run says what its one-time work is as it happens: a line naming
it before it starts, its duration after it; the mechanics compiled in a
second process and waited for where they are needed; the planner's
extension built there for the next runs, and a run that ends first waits
for it, saying so; an interrupted run leaves no second process behind."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from drake_push import firstrun, onetime
from drake_push.control import factory
from drake_push.planning import compiled

from .conftest import ROOT


@pytest.fixture
def lines():
    """The one-time lines, as a command's progress would print them."""
    said: list[str] = []
    previous = onetime.report_to(said.append)
    yield said
    onetime.report_to(previous)


def _fake_child(monkeypatch, script: str) -> None:
    """Helper's second process replaced by ``script`` (its own lines)."""
    real = subprocess.Popen

    def popen(command, **options):
        assert command[1] == "-c" and "from drake_push.firstrun import _main" in command[2]
        return real([sys.executable, "-c", script, *command[4:]], **options)

    monkeypatch.setattr(firstrun.subprocess, "Popen", popen)


@pytest.mark.quick
def test_each_part_is_said_when_waited_for_and_once(monkeypatch, lines):
    _fake_child(monkeypatch, "print('a numba warning'); print('done mechanics 12.3', flush=True);"
                             "print('failed kernels no C compiler found', flush=True)")  # fmt: skip
    helper = firstrun.Helper(["mechanics", "kernels"])
    assert helper.wait("mechanics")
    assert helper.wait("mechanics")  # said once
    assert re.fullmatch(
        r"one-time: the pushing mechanics: compiled in 12\.3 s \(waited \d+\.\d s for them\)",
        lines[0],
    )
    helper.finish()  # the kernels' line not read yet: it waits, and says so
    assert lines[1].startswith(
        "one-time: waiting for the second process to finish the planner's kernels ("
    )
    assert lines[2:] == [
        "one-time: the planner's kernels: not compiled in the second process (no C compiler found)"
    ]
    assert helper.process.returncode == 0
    assert not helper.wait("tables")  # not a part it was given


@pytest.mark.quick
def test_a_child_that_dies_is_reported_with_its_last_words(monkeypatch, lines):
    _fake_child(monkeypatch, "import sys; print('MemoryError', flush=True); sys.exit(3)")
    helper = firstrun.Helper(["mechanics"])
    assert not helper.wait("mechanics")  # the table's builder compiles them itself
    assert lines == [
        "one-time: the pushing mechanics: not compiled in the second process "
        "(the second process ended (exit status 3): MemoryError)"
    ]


@pytest.mark.quick
def test_an_interrupted_run_stops_the_child(monkeypatch):
    _fake_child(monkeypatch, "import sys, time\nprint('started', flush=True)\ntime.sleep(600)")
    helper = firstrun.Helper(["kernels"])
    assert helper.process.stdout.readline() == "started\n"  # running, not just spawned
    helper.stop()
    assert helper.process.returncode is not None
    assert helper.process.returncode != 0  # SIGINT ended it, it did not finish


@pytest.mark.quick
def test_the_real_child_imports_this_package_from_any_folder(tmp_path):
    """The second process's start, from a folder with another drake_push in
    it: it still imports this one (an unknown part is its cheapest answer)."""
    (tmp_path / "drake_push").mkdir()
    (tmp_path / "drake_push" / "__init__.py").write_text("raise ImportError('the wrong one')\n")
    tree = str(ROOT)
    done = subprocess.run([sys.executable, "-c", firstrun._CHILD, tree, "nothing"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout == "failed nothing no such part 'nothing' (known: mechanics, kernels)\n"


def test_nothing_is_started_when_all_is_compiled(monkeypatch, lines):
    monkeypatch.setattr(firstrun, "missing", lambda: [])
    assert firstrun.start() is None
    assert lines == []


def test_a_missing_mechanics_is_waited_for_where_it_is_needed(monkeypatch, lines):
    """The table's builder waits (need), and only once."""
    _fake_child(monkeypatch, "print('done mechanics 0.1', flush=True)")
    monkeypatch.setattr(firstrun, "missing", lambda: ["mechanics"])
    helper = firstrun.start()
    try:
        assert lines[0] == (
            "one-time: compiling the pushing mechanics, in a second process "
            "(once per install, about 10-20 s) ..."
        )
        onetime.need("mechanics")
        assert lines[1].startswith("one-time: the pushing mechanics: compiled in 0.1 s")
        onetime.need("mechanics")
        assert len(lines) == 2
    finally:
        helper.stop()
        helper.forget()


def test_a_planner_whose_extension_is_being_built_uses_the_jit(monkeypatch, tmp_path):
    monkeypatch.setenv("DRAKE_PUSH_KERNEL_DIR", str(tmp_path))  # no extension here
    monkeypatch.delenv("DRAKE_PUSH_KERNELS", raising=False)
    monkeypatch.setattr(compiled, "_backend", None)
    assert compiled.missing()
    compiled.defer("being built elsewhere")
    try:
        backend = compiled.backend()
        assert backend.module is None and backend.reason == "being built elsewhere"
        assert not list(tmp_path.iterdir())  # nothing built here
        compiled.defer(None)  # the other process is done: the JIT is dropped
        assert compiled._backend is None
    finally:
        compiled.defer(None)
        monkeypatch.setattr(compiled, "_backend", None)


def test_building_a_forward_table_is_said_with_its_duration(tmp_path, monkeypatch, lines):
    from drake_push.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_a.yaml")
    monkeypatch.setenv("DRAKE_PUSH_CACHE_DIR", str(tmp_path))
    factory.learned_table.cache_clear()
    arguments = (scenario.part, 0.3, scenario.pusher.radius, 0, scenario.actions)
    try:
        factory.learned_table(*arguments)
        assert len(lines) == 2
        assert lines[0].startswith("one-time: ") and "forward table for this part" in lines[0]
        assert re.search(r"forward table for this part: done in \d+\.\d s$", lines[1])
        factory.learned_table.cache_clear()
        factory.learned_table(*arguments)  # from the cache now: nothing to say
        assert len(lines) == 2
    finally:
        factory.learned_table.cache_clear()


def test_the_first_runs_progress_lines(tmp_path):
    """A real first run with the mechanics missing from numba's cache (an
    empty one) and no forward tables: the one-time lines come first, in
    order, each announced before it is done, and before the first push.
    The planner's extension is the one already built here (building it
    costs 20-30 s more, and is tested in test_startup)."""
    if compiled.backend().module is None:
        pytest.skip("no compiled kernels here (no C compiler)")
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
        "DRAKE_PUSH_CACHE_DIR": str(tmp_path / "tables"),
        "DRAKE_PUSH_KERNEL_DIR": str(compiled._find(compiled.module_name()).parent),
    }
    env.pop("DRAKE_PUSH_KERNELS", None)
    done = subprocess.run(
        [sys.executable, "-m", "drake_push.entry", "run", "l_shape_free_a", "--max-pushes", "1",
         "--json", str(tmp_path / "run.json")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode in (0, 1), done.stderr
    said = [line.removeprefix("[l_shape_free_a] ") for line in done.stderr.splitlines()]
    one_time = [line for line in said if line.startswith("one-time: ")]
    assert one_time[0] == (
        "one-time: compiling the pushing mechanics, in a second process "
        "(once per install, about 10-20 s) ..."
    )
    assert said[0] == one_time[0]  # the very first line
    assert re.fullmatch(
        r"one-time: the pushing mechanics: compiled in \d+\.\d s \(waited \d+\.\d s for them\)",
        one_time[1],
    )
    assert one_time[2].startswith("one-time: building the learned controller's forward table")
    assert one_time[2].endswith("(once per part and action set, about 1 s) ...")
    assert re.search(r"forward table for this part: done in \d+\.\d s$", one_time[3])
    assert len(one_time) == 4
    # A warm second run has no one-time work left.
    again = subprocess.run(
        [sys.executable, "-m", "drake_push.entry", "run", "l_shape_free_a", "--max-pushes", "1"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert again.returncode in (0, 1), again.stderr
    assert "one-time" not in again.stderr
