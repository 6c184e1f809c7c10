"""The drake-push command's outputs and signals: every output is checked
before any work (exit 2, one line), a write that fails after the work loses
no other output (exit 3, one line), and Ctrl-C is one line and exit 130
with no traceback and no file left behind."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import drake_push.cli as cli
import drake_push.files
from drake_push.cli import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OUTPUT_FAILED, main
from drake_push.control.context import RuleLibrary
from drake_push.sim.episode import EpisodeResult

from .conftest import ROOT

SCENARIO = ROOT / "scenarios" / "l_shape_free_a.yaml"
LONG = "a" * 251 + ".json"  # 256 bytes: over the file system's limit


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


@pytest.fixture
def scenario(tmp_path):
    """A copy of a scenario in its own folder, which the outputs share."""
    path = tmp_path / "task.yaml"
    shutil.copyfile(SCENARIO, path)
    return path


@pytest.fixture
def episode(monkeypatch):
    """``run`` up to the episode, which is never run (the checks must come
    first): a stand-in that counts its calls and returns a finished result
    with one learnt rule library, writing the recording it is asked for."""
    import drake_push.sim.episode

    calls = []

    def run_episode(scenario, controller, seed, *, html=None, **options):
        calls.append(controller)
        if html is not None:
            html.write_text("<html>recording</html>")
        return EpisodeResult(
            scenario=scenario.name, controller=controller, seed=seed, success=True,
            stop_reason="success", final_pose=[0.0, 0.0, 0.0],
            final_error={"position": 0.001, "angle": 0.01}, pushes=3, sim_time_s=1.0,
            wall_time_s=1.0, build_time_s=0.1, replans=0, limit_cycle=False, chatter=False,
            chatter_pushes=0, trajectory=[], plan={}, rule_library=RuleLibrary(),
        )  # fmt: skip

    monkeypatch.setattr(drake_push.sim.episode, "run_episode", run_episode)

    class Meshcat:  # no server for a stand-in run
        def web_url(self) -> str:
            return "http://localhost"

    import pydrake.geometry

    monkeypatch.setattr(pydrake.geometry, "Meshcat", Meshcat)
    return calls


# --- checked before any work: exit 2, one line ----------------------------------


OUTPUT_CASES = [
    (lambda d, s: [str(d)], "cannot be written: is a folder"),
    (lambda d, s: [str(d / "missing" / "out")], "does not exist"),
    (lambda d, s: [str(d / LONG)], "the file name is too long (256 bytes; at most 255)"),
    (lambda d, s: [str(s)], "is the scenario file, which it would overwrite"),
    (lambda d, s: [str(d / "sub" / ".." / s.name)], "is the scenario file"),
    (lambda d, s: [str(d / "link.yaml")], "is the scenario file"),
    (lambda d, s: ["/dev/null"], "not a regular file"),
]
OUTPUT_IDS = ["folder", "no-folder", "long-name", "scenario", "scenario-spelt", "scenario-link",
              "device"]  # fmt: skip


@pytest.mark.parametrize("make, message", OUTPUT_CASES, ids=OUTPUT_IDS)
@pytest.mark.parametrize("option", ["--json", "--plot"])
def test_plan_refuses_an_output_it_cannot_write_before_planning(
    tmp_path, scenario, monkeypatch, capsys, make, message, option
):
    (tmp_path / "link.yaml").symlink_to(scenario)
    import drake_push.planning.planner

    monkeypatch.setattr(drake_push.planning.planner, "plan", lambda *a, **k: pytest.fail("ran"))
    before = scenario.read_bytes()
    assert main(["plan", str(scenario), option, *make(tmp_path, scenario), "--quiet"]) == 2
    assert message in one_error_line(capsys)
    assert scenario.read_bytes() == before


@pytest.mark.parametrize("make, message", OUTPUT_CASES, ids=OUTPUT_IDS)
@pytest.mark.parametrize("option", ["--json", "--html", "--rules"])
def test_run_refuses_an_output_it_cannot_write_before_running(
    tmp_path, scenario, episode, capsys, make, message, option
):
    (tmp_path / "link.yaml").symlink_to(scenario)
    extra = ["--controller", "context"] if option == "--rules" else []
    before = scenario.read_bytes()
    assert main(["run", str(scenario), option, *make(tmp_path, scenario), *extra, "--quiet"]) == 2
    assert message in one_error_line(capsys)
    assert episode == [] and scenario.read_bytes() == before


@pytest.mark.parametrize(
    "first, second",
    [("--json", "--html"), ("--rules", "--json"), ("--rules", "--html")],
)
def test_two_outputs_on_one_file_are_refused(tmp_path, scenario, episode, capsys, first, second):
    """``--rules X --json X`` used to leave JSON in X and lose the library;
    a hard link is the same file too."""
    shared = tmp_path / "out"
    shared.write_text("keep")
    (tmp_path / "hard").hardlink_to(shared)
    for spelling in (shared, tmp_path / "." / "out", tmp_path / "hard"):
        args = ["run", str(scenario), "--controller", "context", first, str(shared),
                second, str(spelling), "--quiet"]  # fmt: skip
        assert main(args) == 2
        assert "are the same file; give each output its own" in one_error_line(capsys)
    assert episode == [] and shared.read_text() == "keep"


def test_a_rule_file_name_leaves_room_for_its_lock_file(tmp_path, scenario, episode, capsys):
    rules = tmp_path / ("r" * 250 + ".npz")  # 254 bytes; its .lock would be 259
    assert main(["run", str(scenario), "--controller", "context", "--rules", str(rules)]) == 2
    assert "and 5 for its lock file" in one_error_line(capsys) and episode == []


def test_plan_refuses_an_unknown_picture_format(tmp_path, scenario, capsys):
    assert main(["plan", str(scenario), "--plot", str(tmp_path / "plan.bmpx")]) == 2
    assert "unknown picture format '.bmpx'" in one_error_line(capsys)


# --- a write that still fails: the others written, exit 3, one line -------------------


def failing_for(monkeypatch, name: str, error: OSError):
    """``write_atomically`` fails for the file called ``name`` only, as a
    full disk or a revoked permission would after the checks."""
    real = drake_push.files.write_atomically

    def write_atomically(path, write):
        if os.path.basename(path) == name:
            raise error
        return real(path, write)

    for module in (cli, drake_push.files, sys.modules["drake_push.control.context"]):
        monkeypatch.setattr(module, "write_atomically", write_atomically, raising=False)


@pytest.mark.parametrize("failing", ["rules.npz", "out.json", "out.html"])
def test_run_writes_every_other_output_when_one_fails(
    tmp_path, scenario, episode, monkeypatch, capsys, failing
):
    """The run reached the goal, then the rule library could not be saved:
    the JSON and the recording are still written (and the other ways
    round), and the failed one is named in one line, exit 3."""
    failing_for(monkeypatch, failing, PermissionError(13, "Permission denied"))
    outputs = {"--rules": "rules.npz", "--json": "out.json", "--html": "out.html"}
    args = ["run", str(scenario), "--controller", "context", "--quiet"]
    for option, name in outputs.items():
        args += [option, str(tmp_path / name)]
    assert main(args) == EXIT_OUTPUT_FAILED
    err = one_error_line(capsys)
    option = next(o for o, n in outputs.items() if n == failing)
    assert f"could not write {option} {tmp_path / failing}" in err
    assert "(Permission denied); the other 2 outputs written" in err
    written = sorted(p.name for p in tmp_path.iterdir())
    # The library's save locks a sibling PATH.lock (left in place: removing
    # it would race a waiting writer), whether or not its write then failed.
    assert written == sorted({"task.yaml", "rules.npz.lock", *outputs.values()} - {failing})
    if failing != "out.json":
        assert json.loads((tmp_path / "out.json").read_text())["success"] is True
    if failing != "rules.npz":
        assert len(RuleLibrary.load(tmp_path / "rules.npz")) == 0


def test_plan_writes_the_picture_when_the_json_fails(tmp_path, scenario, monkeypatch, capsys):
    failing_for(monkeypatch, "plan.json", OSError(28, "No space left on device"))
    plot = tmp_path / "plan.png"
    args = ["plan", str(scenario), "--json", str(tmp_path / "plan.json"), "--plot", str(plot)]
    assert main([*args, "--quiet"]) == EXIT_OUTPUT_FAILED
    err = one_error_line(capsys)
    assert "could not write --json" in err and "(No space left on device); the other" in err
    assert plot.read_bytes()[:4] == b"\x89PNG" and not (tmp_path / "plan.json").exists()


def test_plan_with_every_output_failing_says_so_in_one_line(
    tmp_path, scenario, monkeypatch, capsys
):
    failing_for(monkeypatch, "plan.json", OSError(5, "Input/output error"))
    assert main(["plan", str(scenario), "--json", str(tmp_path / "plan.json"), "--quiet"]) == 3
    err = one_error_line(capsys)
    assert err.strip().endswith("(Input/output error)")


# --- Ctrl-C ----------------------------------------------------------------------------


def test_an_interrupt_is_one_line_and_exit_130(tmp_path, scenario, monkeypatch, capsys):
    import drake_push.planning.planner

    def plan(*args, **options):
        raise KeyboardInterrupt

    monkeypatch.setattr(drake_push.planning.planner, "plan", plan)
    assert main(["plan", str(scenario), "--json", str(tmp_path / "p.json")]) == EXIT_INTERRUPTED
    assert one_error_line(capsys).strip().endswith("drake-push: interrupted")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["task.yaml"]


def test_an_interrupt_while_writing_leaves_no_file(
    tmp_path, scenario, episode, monkeypatch, capsys
):
    """Ctrl-C in the middle of the final writes: the outputs written are
    whole, the one being written is not there at all, nor its temporary."""
    real = drake_push.files.write_atomically

    def write_atomically(path, write):
        if str(path).endswith(".json"):

            def interrupted(target):
                with open(target, "w") as stream:
                    stream.write('{"half": ')
                raise KeyboardInterrupt

            return real(path, interrupted)
        return real(path, write)

    monkeypatch.setattr(cli, "write_atomically", write_atomically)
    args = ["run", str(scenario), "--json", str(tmp_path / "out.json"), "--quiet"]
    assert main(args) == EXIT_INTERRUPTED
    assert one_error_line(capsys).strip() == "drake-push: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["task.yaml"]


def test_ctrl_c_during_a_real_run_is_one_line_and_exit_130(tmp_path, scenario):
    """The installed command, interrupted while it simulates: SIGINT as a
    terminal sends it (the test's own process may ignore it, as a
    background job does, so the child restores the default)."""
    out = tmp_path / "out.json"
    child = subprocess.Popen(
        [sys.executable, "-m", "drake_push.cli", "run", str(scenario), "--json", str(out),
         "--html", str(tmp_path / "out.html")],
        stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    lines = []
    for line in child.stderr:  # the episode's first line after cli's: it is under way
        lines.append(line)
        if len(lines) > 1 and "building the world" in lines[-2]:
            break
    child.send_signal(signal.SIGINT)
    rest = child.stderr.read()
    status = child.wait(timeout=60)
    if status == 0:  # finished before the signal arrived: nothing to test
        pytest.skip("the run ended before it could be interrupted")
    # 130, or the signal itself once the line is out (CPython re-raises
    # SIGINT at exit after an interrupt inside pydrake's C++): a shell
    # reports both as 130.
    assert status in (EXIT_INTERRUPTED, -signal.SIGINT), "".join(lines) + rest
    assert "Traceback" not in rest and rest.strip().splitlines()[-1] == "drake-push: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["task.yaml"]


#: The console script's ``main``, saying ``started`` on stderr the moment
#: its SIGINT handler is installed (and not before).
READY_WHEN_THE_ENTRY_HANDLES_SIGINT = """
import signal, sys
from drake_push import entry
install = signal.signal
def announcing(number, handler):
    previous = install(number, handler)
    if number == signal.SIGINT and handler is entry._on_sigint:
        print("started", file=sys.stderr, flush=True)
    return previous
signal.signal = announcing
sys.exit(entry.main())
"""


@pytest.mark.parametrize("delay", [0.0, 0.02, 0.1, 0.3])
def test_ctrl_c_while_the_command_starts_is_one_line_too(tmp_path, scenario, delay):
    """Interrupted while Python loads the package and its imports (the
    console script's entry, :mod:`drake_push.entry`): never a traceback.
    The child says when it has imported the entry module (the console
    script's first line): before that, the interpreter starts (a Ctrl-C
    while it imports ``site`` is Python's own fatal error) and imports the
    package and the entry, which load nothing else: a window of a few
    milliseconds no Python code can close.

    So the child says it has started only once the entry's handler is in
    place (its ``signal.signal`` call, watched): a line printed before
    ``main()`` left a window, between that line and the handler, in which
    a loaded machine could deliver the signal (Python's own traceback)."""
    child = subprocess.Popen(
        [sys.executable, "-c", READY_WHEN_THE_ENTRY_HANDLES_SIGINT,
         "plan", str(scenario), "--json", str(tmp_path / "out.json")],
        stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    assert child.stderr.readline() == "started\n"  # the entry handles SIGINT: the command's turn
    time.sleep(delay)
    child.send_signal(signal.SIGINT)
    rest = child.stderr.read()
    status = child.wait(timeout=60)
    if status == 0:
        pytest.skip("the command ended before it could be interrupted")
    assert status in (EXIT_INTERRUPTED, -signal.SIGINT), rest  # a shell's $? is 130 for both
    assert "Traceback" not in rest and rest.strip().splitlines()[-1] == "drake-push: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["task.yaml"]


def test_an_interrupt_that_surfaces_as_another_error_is_reported_as_the_interrupt(
    monkeypatch, capsys
):
    """numpy turns a Ctrl-C inside its C core's import into an ImportError:
    after a SIGINT, whatever ends the command is the interrupt; without
    one, an error is not hidden."""
    from drake_push import entry

    def interrupted_import(argv=None):
        monkeypatch.setattr(entry, "_interrupted", True)
        raise ImportError("PyCapsule_Import could not import module 'datetime'")

    monkeypatch.setattr(cli, "main", interrupted_import)
    assert entry.main() == EXIT_INTERRUPTED
    assert capsys.readouterr().err == "drake-push: interrupted\n"

    def broken(argv=None):
        raise ImportError("a real one")

    monkeypatch.setattr(entry, "_interrupted", False)
    monkeypatch.setattr(cli, "main", broken)
    with pytest.raises(ImportError, match="a real one"):
        entry.main()


def test_the_console_script_is_the_entry_module():
    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    assert 'drake-push = "drake_push.entry:main"' in text
    from drake_push import entry

    assert entry.EXIT_INTERRUPTED == EXIT_INTERRUPTED


def test_the_exit_codes_are_distinct():
    codes = [cli.EXIT_OK, cli.EXIT_NO_PATH, EXIT_BAD_INPUT, EXIT_OUTPUT_FAILED, EXIT_INTERRUPTED]
    assert codes == [0, 1, 2, 3, 130]
