"""``drake-push bench``: every (scenario, controller, seed) episode of a
suite, on Dask, into one results file that a killed sweep resumes.

    drake-push bench SUITE... [--controllers handcoded,geometric,learned,context]
                     [--seeds N] [--workers K | --scheduler ADDRESS] [--out DIR]
                     [--max-pushes K] [--max-sim-time S] [--set KEY=VALUE ...]

**Tasks.** SUITE is scenario files or folders (a folder stands for its
``*.yaml``, sorted). Every (scenario, controller, seed) is one episode, run by
:func:`drake_push.sim.episode.run_episode`; seeds are ``0 .. N-1``. A scenario
in a folder with an ``index.json`` (``scenarios/suite/``) gets its index
entry as the record's ``suite`` field.

**Engine.** Dask (``dask.distributed``): a ``LocalCluster`` of ``workers``
single-threaded worker processes (default: one per core), or the running
scheduler at ``scheduler`` (or ``$DASK_SCHEDULER_ADDRESS``) when one machine
is not enough. ``workers=0`` runs every episode in this process, without
Dask (for tests and debugging). Diagrams do not pickle: a task carries the
scenario's path, and the worker loads it.

**Results.** Each finished episode is one line of ``DIR/results.jsonl``,
appended at once (flushed and fsync'ed) by this process only: the record of
``drake-push run --json`` (trajectory included) plus ``key``, ``status``,
``suite`` and, for the context controller, ``rule_library`` (the contract in
issue 12's design note). ``status`` is ``done``, ``failed`` (the episode
raised: ``error`` holds the message) or ``crashed`` (its process died: a C++
abort). A scenario file in a folder that does not load is reported on the
progress stream and gets a ``failed`` line per (controller, seed), so the
results file says what the table lacks; the rest runs.

**Resume.** The key is the scenario's name, path and sha256, the
controller, the seed, the code version (:func:`code_version`: ``git
describe --always --dirty``) and the ``--set`` overrides. Run the same command again with the same
``DIR`` and every key already in the file is skipped, whatever its status;
a last line cut short by a kill is dropped and its episode run again. A
changed scenario file or code is a new key.

**Crashes.** On Dask, each worker thread runs its episodes in a child
process of its own (started once and reused, so pydrake and the compiled
kernels load once). When an episode aborts, only that child dies: the
episode is ``crashed``, the Dask worker lives on and starts a fresh child
for the next one. Relying on Dask to notice dead workers instead would
retry the task on other workers (``allowed-failures``, a setting of a remote
scheduler we do not own) and could blame the innocent tasks queued on the
same worker.

**Rule libraries.** The context controller learns a rule the first time it
meets a context and keeps it for later tasks of the same part, as in the
paper. The sweep makes this deterministic with a *chain* per (part and
physics, seed): the physics key of :mod:`drake_push.control.rule_cache`
(which contains the part signature), so rules never cross physics. A
chain's episodes run one after the other in the order of their scenario
file names, each starting with the library the previous one ended with;
chains run in parallel with each other and with the free-space episodes. A
parallel sweep therefore learns exactly what a serial one does.

**Order.** Episodes run part by part: a part (a chain's physics key: one
shape and its physics) ranks by its first scenario file name, and every
episode of an earlier part is scheduled ahead of a later part's, its chain
first. A sweep cut short therefore holds whole parts (every task,
controller and the rule chain), and a report of it compares like with
like. The order decides when an episode runs, never its record. The library
after each context episode is kept in ``DIR/libraries/`` (written before
its line), so a resumed chain continues from where it stopped. The user's
rule cache is never read or written: the sweep passes each episode its
library explicitly, as ``drake-push run --rules`` does.

**Progress.** A plain-text line on the progress stream, at most every few
seconds: episodes done of the total, successes, crashes and failures so far,
elapsed and estimated time left.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drake_push.registry import CONTEXT_CONTROLLER, CONTROLLER_NAMES, check_controller
from drake_push.scenario import RANGES, Scenario, ScenarioError, load_scenario, shown_value

#: The results file in the output folder.
RESULTS_FILE = "results.jsonl"
#: Where the rule library after each context episode is kept (for resuming).
LIBRARIES_FOLDER = "libraries"
#: The environment variable naming a running Dask scheduler.
SCHEDULER_VARIABLE = "DASK_SCHEDULER_ADDRESS"
#: How long to try to reach a scheduler before giving up (s).
SCHEDULER_TIMEOUT_S = 5.0
#: At most one progress line per this many seconds (and one at the end).
PROGRESS_PERIOD_S = 5.0
#: The record fields that measure time on the wall clock: they differ
#: between two runs of the same episode (nested ones as dotted paths).
TIMING_FIELDS = (
    "wall_time_s",
    "build_time_s",
    "real_time_factor",
    "context_rules.learning_time_s",
    "world_changes.change_wall_s",
)


class SweepError(ValueError):
    """Bad input to a sweep (an unknown controller, no scenarios, an
    unreachable scheduler...): one message, exit status 2 from the CLI."""


class SweepOutputError(Exception):
    """The sweep could not write its results after all (a full disk, say):
    one message, exit status 3 from the CLI; the records before are kept,
    so the same command resumes."""


# -- what a results line must hold -----------------------------------------------

#: The statuses a record may have.
STATUSES = ("done", "failed", "crashed")
#: Record fields read as counts or seconds: when present, a finite number
#: of at most this size (a 400-digit integer is no count of pushes).
NUMBER_FIELDS = ("pushes", "wall_time_s", "sim_time_s", "build_time_s", "chatter_pushes",
                 "traps_met", "traps_escaped", "limit_cycles", "replans")  # fmt: skip
LARGEST_NUMBER = 1e12
#: Fields read as yes or no.
FLAG_FIELDS = ("success", "limit_cycle", "chatter")
#: Fields read as text.
TEXT_FIELDS = ("status", "error", "stop_reason")
#: Fields read as mappings.
MAPPING_FIELDS = ("suite", "context_rules", "rule_library", "world_changes", "final_error")


def _is_number(value: Any) -> bool:
    return (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and (not isinstance(value, int) or abs(value) <= LARGEST_NUMBER)
        and math.isfinite(value)
        and abs(value) <= LARGEST_NUMBER
    )


def _is_rows(value: Any, width: int) -> bool:
    """A list of rows of at least ``width`` numbers (a trajectory, a path)."""
    return isinstance(value, list) and all(
        isinstance(row, list) and len(row) >= width and all(_is_number(v) for v in row)
        for row in value
    )


def record_problem(record: Any) -> str | None:
    """What is wrong with a results line's record, in a few words, or
    ``None`` when the sweep and the report can read it: a mapping with a
    ``key`` of ``scenario`` and ``controller`` (text) and ``seed`` (an
    integer >= 0), and every field they read of the type they read it as.
    Fields they do not read are not looked at."""
    if not isinstance(record, dict):
        return "a record must be a JSON object"
    key = record.get("key")
    if not isinstance(key, dict):
        return "a record must have a 'key' object"
    for name in ("scenario", "controller"):
        if not isinstance(key.get(name), str):
            return f"the key's {name!r} must be text"
    seed = key.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        return "the key's 'seed' must be an integer >= 0"
    for name in ("scenario_file", "code_version"):
        if key.get(name) is not None and not isinstance(key[name], str):
            return f"the key's {name!r} must be text"
    if record.get("status", "done") not in STATUSES:
        return f"'status' must be one of {', '.join(STATUSES)}"
    for name in TEXT_FIELDS:
        if record.get(name) is not None and not isinstance(record[name], str):
            return f"{name!r} must be text"
    # Present means of its type: a null is no count (the readers take a
    # missing field as 0 or false, not a null).
    for name in NUMBER_FIELDS:
        if name in record and not _is_number(record[name]):
            return f"{name!r} must be a number of at most {LARGEST_NUMBER:g}"
    for name in FLAG_FIELDS:
        if name in record and not isinstance(record[name], bool):
            return f"{name!r} must be true or false"
    for name in MAPPING_FIELDS:
        if record.get(name) is not None and not isinstance(record[name], dict):
            return f"{name!r} must be an object"
    return _nested_problem(record)


def _nested_problem(record: dict) -> str | None:
    """:func:`record_problem`'s checks of the fields inside fields."""
    if record.get("trajectory") is not None and not _is_rows(record["trajectory"], 4):
        return "'trajectory' must be a list of [t, x, y, theta] rows"
    plan = record.get("plan")
    if plan is not None and (not isinstance(plan, dict) or
                             not _is_rows(plan.get("path") or [], 2)):  # fmt: skip
        return "'plan' must be an object whose 'path' is a list of [x, y, ...] rows"
    if record.get("final_plan") is not None and not _is_rows(record["final_plan"], 2):
        return "'final_plan' must be a list of [x, y, ...] rows"
    final = record.get("final_pose")
    if final is not None and not (_is_rows([final], 3) and len(final) == 3):
        return "'final_pose' must be [x, y, theta]"
    if record.get("contexts_met") is not None and not isinstance(
        record["contexts_met"], (dict, list)
    ):
        return "'contexts_met' must be an object or a list"
    rules = record.get("context_rules") or {}
    for name in ("known_at_start", "trials", "learnt", "learning_time_s"):
        if rules.get(name) is not None and not _is_number(rules[name]):
            return f"'context_rules.{name}' must be a number"
    learnt = rules.get("learnt_rules")
    if learnt is not None and not (
        isinstance(learnt, list) and all(isinstance(k, str) for k in learnt)
    ):
        return "'context_rules.learnt_rules' must be a list of text"
    order = (record.get("rule_library") or {}).get("order")
    if order is not None and not (_is_number(order) and float(order).is_integer()):
        return "'rule_library.order' must be an integer"
    made = (record.get("world_changes") or {}).get("made")
    if made is not None and not (isinstance(made, list) and all(
            isinstance(m, list) and len(m) == 3 and _is_number(m[0]) and isinstance(m[2], str)
            for m in made)):  # fmt: skip
        return "'world_changes.made' must be a list of [time, pushes, text]"
    return None


def parse_record(line: bytes | str) -> tuple[dict | None, str | None]:
    """A results line as ``(record, None)``, or ``(None, why not)``: not
    JSON, nested too deeply to read, or not a record (:func:`record_problem`)."""
    try:
        record = json.loads(line)
    except RecursionError:
        return None, "nested too deeply to read"
    except ValueError as error:  # JSONDecodeError, or an integer of over 4300 digits
        return None, f"not JSON ({getattr(error, 'msg', None) or error})"
    problem = record_problem(record)
    return (None, problem) if problem else (record, None)


@dataclass(frozen=True)
class EpisodeTask:
    """One episode as a worker needs it: a path, not a diagram (diagrams do
    not pickle), and the overrides to load the scenario with."""

    path: str
    controller: str
    seed: int
    overrides: tuple[str, ...] = ()


#: What runs an episode: ``(task, library) -> (record, library after)``,
#: where the record is :meth:`EpisodeResult.to_dict`. It must pickle (a
#: module-level function).
EpisodeFunction = Callable[[EpisodeTask, Any], tuple[dict, Any]]


def run_one(task: EpisodeTask, library=None) -> tuple[dict, Any]:
    """Loads the task's scenario and runs its episode with ``library``
    (context rules known at the start, for the context controller).

    Returns:
        The ``drake-push run --json`` record and the rule library at the
        end (``None`` for a free-space controller).
    """
    from drake_push.sim.episode import run_episode

    scenario = load_scenario(task.path, list(task.overrides))
    result = run_episode(scenario, task.controller, task.seed, library=library)
    return result.to_dict(), result.rule_library


@dataclass(frozen=True)
class SuiteScenario:
    """A scenario of the sweep, read once in the client."""

    path: str
    name: str
    sha256: str
    #: The record's ``suite`` field (``feasible`` may be filled in later).
    suite: dict
    #: The rule chain it belongs to: the rule cache's physics key.
    chain: str
    #: The part signature (what the context rules are keyed by).
    part: str


@dataclass(frozen=True)
class BrokenScenario:
    """A scenario file in a folder that did not load."""

    path: str
    error: str
    sha256: str = ""


@dataclass
class SweepSummary:
    """What a sweep did (the results are in ``results``)."""

    results: Path
    total: int
    #: Episodes found in the results file from an earlier run.
    skipped: int
    ran: int = 0
    successes: int = 0
    crashed: int = 0
    failed: int = 0
    broken: list[BrokenScenario] = field(default_factory=list)
    elapsed_s: float = 0.0


def file_sha256(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _git(package: Path, *arguments: str) -> bytes | None:
    try:
        done = subprocess.run(["git", *arguments], cwd=package, capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def code_version() -> str:
    """``git describe --always --dirty`` of the package's checkout, or the
    package's version when it is not one (installed, or inside some other
    repository). A dirty checkout gets a hash of its changes as well, so two
    different uncommitted edits are two code versions."""
    package = Path(__file__).resolve().parent.parent
    top = _git(package, "rev-parse", "--show-toplevel")
    described = _git(package, "describe", "--always", "--dirty")
    if top is not None and described and Path(top.decode().strip()).resolve() == package.parent:
        version = described.decode().strip()
        if version.endswith("-dirty"):
            changes = _git(package, "diff", "HEAD", "--binary") or b""
            version += "-" + hashlib.sha256(changes).hexdigest()[:8]
        return version
    from importlib import metadata

    try:
        return metadata.version("drake_push")
    except metadata.PackageNotFoundError:
        return "unknown"


def scenario_files(paths: Iterable[str | os.PathLike]) -> list[tuple[Path, bool]]:
    """The scenario files named by ``paths``, each with whether it came from
    a folder (a folder stands for its ``*.yaml``, sorted); repeats dropped.

    Raises:
        SweepError: a path that does not exist.
    """
    found: list[tuple[Path, bool]] = []
    seen: set[Path] = set()
    for given in paths:
        path = Path(given)
        if path.is_dir():
            files = [(f, True) for f in sorted(path.glob("*.yaml"))]
        elif path.is_file():
            files = [(path, False)]
        else:
            raise SweepError(f"{path}: no such scenario file or folder")
        for file, in_folder in files:
            if file.resolve() not in seen:
                seen.add(file.resolve())
                found.append((file, in_folder))
    return found


def _suite_index(folder: Path) -> dict[str, dict] | None:
    """The ``index.json`` entries of ``folder`` by file name, or ``None``."""
    index = folder / "index.json"
    if not index.is_file():
        return None
    try:
        data = json.loads(index.read_text())
        return {entry["file"]: entry for entry in data["scenarios"]}
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise SweepError(f"{index}: not a suite index: {error}") from None


def _suite_field(scenario: Scenario | None, name: str, entry: dict | None) -> dict:
    """The record's ``suite`` field (the design note's contract)."""
    if entry is not None:
        fields = ("task", "task_class", "shape", "feasible", "changes")
        return {k: entry[k] for k in fields if k in entry}
    shape = scenario.object.shape if scenario is not None else None
    return {"task": name, "task_class": "other", "shape": shape or "custom", "feasible": None}


def collect_scenarios(
    paths: Iterable[str | os.PathLike], overrides: Sequence[str] = ()
) -> tuple[list[SuiteScenario], list[BrokenScenario]]:
    """Reads the sweep's scenarios (with ``overrides``) in the client.

    Returns:
        The scenarios that load, and the files in folders that do not.

    Raises:
        SweepError: a path that does not exist, a bad suite index, or a file
            named on its own (not through a folder) that does not load.
    """
    from drake_push.control.context import part_signature
    from drake_push.control.rule_cache import physics_key

    scenarios, broken = [], []
    indexes: dict[Path, dict | None] = {}
    for path, in_folder in scenario_files(paths):
        try:
            scenario = load_scenario(path, list(overrides))
        except ScenarioError as error:
            if not in_folder:
                raise SweepError(str(error)) from None
            sha = file_sha256(path) if path.is_file() else ""
            broken.append(BrokenScenario(str(path), str(error), sha))
            continue
        folder = path.resolve().parent
        if folder not in indexes:
            indexes[folder] = _suite_index(folder)
        index = indexes[folder]
        entry = index.get(path.name) if index is not None else None
        mu, radius = scenario.physics.friction.pusher_part, scenario.pusher.radius
        scenarios.append(
            SuiteScenario(
                path=str(path),
                name=scenario.name,
                sha256=file_sha256(path),
                suite=_suite_field(scenario, scenario.name, entry),
                chain=physics_key(scenario),
                part=part_signature(scenario.part, mu, radius),
            )
        )
    return scenarios, broken


def episode_key(
    name: str,
    path: str,
    sha256: str,
    controller: str,
    seed: int,
    version: str,
    overrides: Sequence[str] = (),
) -> dict:
    """An episode's ``key`` field. ``overrides`` (``--set``) is part of it:
    the same file under other settings is another episode."""
    return {
        "scenario": name,
        "scenario_file": path,
        "scenario_sha256": sha256,
        "controller": controller,
        "seed": int(seed),
        "code_version": version,
        "overrides": list(overrides),
    }


def key_text(key: dict) -> str:
    """``key`` as one canonical string (to compare keys)."""
    return json.dumps(key, sort_keys=True, separators=(",", ":"))


def key_digest(key: dict) -> str:
    return hashlib.sha256(key_text(key).encode()).hexdigest()[:24]


def read_results(path: str | os.PathLike, *, repair: bool = False) -> list[dict]:
    """The records of a results file. Each record is written with its
    newline in one call, so what follows the last newline is either a
    whole record whose newline was lost (it is kept, as the report keeps
    it) or a line cut short by a kill (it is left out). With ``repair``,
    the file is mended so that the next line appended starts a line of its
    own: the newline is added after a whole record, a cut line is cut off.

    Raises:
        SweepError: a line that is not a results record (naming it), or a
            file that cannot be read.
    """
    path = Path(path)
    try:
        if not path.exists():
            return []
        data = path.read_bytes()
    except OSError as error:
        raise SweepError(f"{path}: cannot read it: {error.strerror or error}") from None
    end = data.rfind(b"\n") + 1
    records = []
    for number, line in enumerate(data[:end].split(b"\n")[:-1], start=1):
        if not line.strip():
            continue
        record, problem = parse_record(line)
        if record is None:
            raise SweepError(
                f"{path}: line {number} is not a results record ({problem}); move the file "
                "away or remove the line"
            )
        records.append(record)
    tail = data[end:]
    whole = parse_record(tail)[0] if tail.strip() else None
    if whole is not None:
        records.append(whole)
    if repair and end < len(data):
        try:
            with open(path, "r+b") as stream:
                if whole is not None:
                    stream.seek(0, os.SEEK_END)
                    stream.write(b"\n")
                else:
                    stream.truncate(end)
        except OSError as error:
            raise SweepOutputError(f"{path}: cannot mend its last line: {_reason(error)}") from None
    return records


class ResultsWriter:
    """Appends records to the results file, one line each, flushed and
    fsync'ed at once (a kill loses at most the line being written). It holds
    an exclusive lock on the file, so two sweeps cannot share a folder.

    Raises:
        SweepError: another sweep holds the file.
    """

    def __init__(self, path: Path):
        self.path, self.written = path, 0
        try:
            self._stream = open(path, "a", encoding="utf-8")
        except OSError as error:
            raise SweepOutputError(f"{path}: cannot open it to append: {_reason(error)}") from None
        try:
            import fcntl

            fcntl.flock(self._stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # not POSIX: no lock
            pass
        except OSError:
            self._stream.close()
            raise SweepError(
                f"{path}: another sweep is writing it; wait for it or use another --out"
            ) from None

    def append(self, record: dict) -> None:
        """Appends ``record``'s line.

        Raises:
            SweepOutputError: it could not be written (a full disk, say);
                a part written is a cut line, which a resume cuts off.
        """
        try:
            self._stream.write(json.dumps(record, separators=(",", ":")) + "\n")
            self._stream.flush()
            os.fsync(self._stream.fileno())
        except OSError as error:
            raise SweepOutputError(
                f"{self.path}: could not append a record: {_reason(error)}; the "
                f"{self.written} records appended before it are kept, and the same command "
                "resumes the sweep"
            ) from None
        self.written += 1

    def close(self) -> None:
        try:
            self._stream.close()
        except OSError:  # the flush of a line that failed already: reported then
            pass


def _reason(error: OSError) -> str:
    return error.strerror or str(error) or type(error).__name__


# -- running episodes, in this process or isolated in a child ---------------


def _outcome_done(record: dict, library) -> dict:
    return {"status": "done", "record": record, "library": library}


def _outcome_error(status: str, error: str) -> dict:
    return {"status": status, "error": error, "library": None}


def run_inline(episode: EpisodeFunction, task: EpisodeTask, library) -> dict:
    """Runs ``episode`` in this process (no isolation: an abort ends it)."""
    try:
        return _outcome_done(*episode(task, library))
    except Exception as error:
        return _outcome_error("failed", f"{type(error).__name__}: {error}")


def _write_frame(stream, payload: bytes) -> None:
    stream.write(struct.pack("<Q", len(payload)) + payload)
    stream.flush()


def _read_frame(stream) -> bytes | None:
    header = stream.read(8)
    if len(header) < 8:
        return None
    (length,) = struct.unpack("<Q", header)
    payload = stream.read(length)
    return payload if len(payload) == length else None


#: How often an episode process checks that its parent is alive (s).
ORPHAN_CHECK_S = 0.5


def _ignore_interrupts() -> None:
    """Leaves SIGINT to the sweep's own process: a Ctrl-C at a terminal goes
    to every process of its group, and a worker or episode process that
    took it would print its own traceback, where the sweep prints one line
    and ends them itself."""
    import signal

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _end_when_orphaned(parent: int) -> None:
    """Ends this process, at once and quietly, when its parent has gone (a
    killed or ended Dask worker): an orphaned episode would run on for
    minutes and then fail to write its outcome to nobody."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(ORPHAN_CHECK_S)
        os._exit(0)

    threading.Thread(target=watch, name="drake-push-orphan-watch", daemon=True).start()


def child_main() -> None:
    """The loop of an episode process (:class:`EpisodeProcess`): reads a
    pickled ``(episode, task, library)`` from stdin, writes the outcome to
    stdout, until stdin closes. Stray prints go to stderr, so they cannot
    corrupt the channel. It ignores SIGINT and ends itself when its parent
    goes (:func:`_ignore_interrupts`, :func:`_end_when_orphaned`)."""
    _ignore_interrupts()
    _end_when_orphaned(os.getppid())
    import cloudpickle

    channel = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    requests = sys.stdin.buffer
    try:
        while (request := _read_frame(requests)) is not None:
            episode, task, library = cloudpickle.loads(request)
            _write_frame(channel, cloudpickle.dumps(run_inline(episode, task, library)))
    except (BrokenPipeError, KeyboardInterrupt):  # the worker went: nobody to tell
        os._exit(0)


def dask_setup(worker) -> None:
    """Run by each LocalCluster worker as it starts (a Dask preload of this
    module, given by :func:`connect`): see :func:`_ignore_interrupts`; and
    its Dask loggers say only what is CRITICAL (a worker whose sweep was
    interrupted logged its closed streams' tracebacks)."""
    import logging

    _ignore_interrupts()
    for name in DASK_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _death(code: int) -> str:
    import signal

    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


#: Episodes an :class:`EpisodeProcess` runs before it is replaced by a fresh
#: one (``DRAKE_PUSH_CHILD_EPISODES``; 0: never), and the resident memory
#: past which it is replaced after its episode (MiB,
#: ``DRAKE_PUSH_CHILD_MAX_RSS_MB``; 0: no limit). A long-lived episode
#: process grows: the paper's sweep, at 6dcb62b, had its two grow to 12 and
#: 9 GB after about 270 episodes each, and the memory left made the
#: planner's budget refuse a grid (a failed episode). Episodes are pure
#: functions of their task, so a fresh process changes no result.
CHILD_EPISODES = 50
CHILD_MAX_RSS_MB = 4096


def _setting(name: str, default: int) -> int:
    value = os.environ.get(name, "")
    try:
        return int(value) if value.strip() else default
    except ValueError:
        raise ValueError(f"{name}: must be an integer >= 0, got {value!r}") from None


def resident_mb(pid: int) -> float | None:
    """A process's resident memory (MiB), or ``None`` where ``/proc`` does
    not tell (not Linux, or the process is gone)."""
    try:
        with open(f"/proc/{pid}/statm") as stream:
            return int(stream.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return None


class EpisodeProcess:
    """A child process that runs episodes one at a time, so that an episode
    that aborts (a C++ abort in Drake) kills it and nothing else. Started
    when first needed, again after a death, and afresh after
    ``max_episodes`` episodes or once its resident memory passes
    ``max_rss_mb`` (see :data:`CHILD_EPISODES`), so that what an episode
    leaves behind in memory cannot pile up over a sweep.

    Attributes:
        started: child processes started so far.
    """

    def __init__(self, max_episodes: int | None = None, max_rss_mb: float | None = None) -> None:
        self._process: subprocess.Popen | None = None
        self.max_episodes = (
            _setting("DRAKE_PUSH_CHILD_EPISODES", CHILD_EPISODES)
            if max_episodes is None
            else int(max_episodes)
        )
        self.max_rss_mb = (
            _setting("DRAKE_PUSH_CHILD_MAX_RSS_MB", CHILD_MAX_RSS_MB)
            if max_rss_mb is None
            else float(max_rss_mb)
        )
        if self.max_episodes < 0 or self.max_rss_mb < 0:
            raise ValueError("max_episodes and max_rss_mb must be >= 0 (0: no limit)")
        self._episodes = 0  # run by the current child
        self.started = 0

    def run(self, episode: EpisodeFunction, task: EpisodeTask, library) -> dict:
        import cloudpickle

        if self._process is None or self._process.poll() is not None:
            self._process = subprocess.Popen(
                [
                    sys.executable,
                    "-c",
                    "from drake_push.evaluation.sweep import child_main; child_main()",
                ],  # fmt: skip
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
            )
            self._episodes = 0
            self.started += 1
        process = self._process
        reply = None
        try:
            _write_frame(process.stdin, cloudpickle.dumps((episode, task, library)))
            reply = _read_frame(process.stdout)
        except (BrokenPipeError, OSError):
            pass
        if reply is None:
            code = process.wait()
            self._process = None
            return _outcome_error("crashed", f"the episode's process died ({_death(code)})")
        self._episodes += 1
        if self._worn_out(process):
            self.close()  # the next episode starts a fresh one
        return cloudpickle.loads(reply)

    def _worn_out(self, process: subprocess.Popen) -> bool:
        if self.max_episodes and self._episodes >= self.max_episodes:
            return True
        if self.max_rss_mb:
            rss = resident_mb(process.pid)
            return rss is not None and rss > self.max_rss_mb
        return False

    def close(self) -> None:
        if self._process is not None and self._process.poll() is None:
            self._process.stdin.close()
            self._process.wait()
        self._process = None


_thread_processes = threading.local()


def run_isolated(episode: EpisodeFunction, task: EpisodeTask, library) -> dict:
    """The Dask task: runs ``episode`` in this worker thread's own
    :class:`EpisodeProcess`."""
    process = getattr(_thread_processes, "process", None)
    if process is None:
        process = _thread_processes.process = EpisodeProcess()
    return process.run(episode, task, library)


# -- engines -----------------------------------------------------------------


class _SerialEngine:
    """Runs the submitted episodes one by one, in this process."""

    def __init__(self, episode: EpisodeFunction):
        self._episode = episode
        self._queue: list[tuple[Any, EpisodeTask, Any]] = []

    def submit(self, token, task: EpisodeTask, library, priority: int = 0) -> None:
        self._queue.append((priority, token, task, library))

    def pending(self) -> bool:
        return bool(self._queue)

    def next_finished(self) -> tuple[Any, dict]:
        # The highest priority first, as Dask's scheduler does; in submission
        # order among equals.
        best = max(range(len(self._queue)), key=lambda i: (self._queue[i][0], -i))
        _, token, task, library = self._queue.pop(best)
        return token, run_inline(self._episode, task, library)

    def close(self) -> None:
        pass


class _DaskEngine:
    """Runs the submitted episodes on a Dask cluster, each in an
    :class:`EpisodeProcess` of the worker thread it lands on."""

    def __init__(self, client, episode: EpisodeFunction, cluster=None, scratch: str | None = None):
        from distributed import as_completed

        self.client, self._cluster, self._episode = client, cluster, episode
        self._scratch = scratch  # the LocalCluster's own folder, removed at the end
        self._finished = as_completed()
        self._tokens: dict[str, Any] = {}

    def submit(self, token, task: EpisodeTask, library, priority: int = 0) -> None:
        future = self.client.submit(
            run_isolated, self._episode, task, library, pure=False, retries=0, priority=priority
        )
        self._tokens[future.key] = token
        self._finished.add(future)

    def pending(self) -> bool:
        return bool(self._tokens)

    def next_finished(self) -> tuple[Any, dict]:
        from distributed import KilledWorker

        future = next(self._finished)
        token = self._tokens.pop(future.key)
        try:
            return token, future.result()
        except KilledWorker as error:  # the Dask worker itself died
            return token, _outcome_error("crashed", f"the Dask worker died: {error}")
        except Exception as error:
            return token, _outcome_error("failed", f"{type(error).__name__}: {error}")

    def close(self) -> None:
        # The cluster's processes (its workers and their episode processes)
        # are named before it closes, and waited for after: the sweep ends
        # when they have, leaving no orphan (an episode process would see
        # its worker gone only within ORPHAN_CHECK_S).
        processes = _cluster_processes(self._cluster)
        try:
            with _quiet_dask():  # a worker's stream closing as it goes is no news
                self.client.close()
                if self._cluster is not None:
                    self._cluster.close()
        finally:
            _reap(processes)
            if self._scratch is not None:
                shutil.rmtree(self._scratch, ignore_errors=True)


#: The loggers Dask's shutdown speaks through (a closed comm, a cancelled
#: task), kept quiet while a cluster closes and in a LocalCluster's workers:
#: what an episode does wrong is in its record, not in the log.
DASK_LOGGERS = ("distributed", "tornado", "asyncio")


class _quiet_dask:
    """Within it, :data:`DASK_LOGGERS` say only what is CRITICAL."""

    def __enter__(self):
        import logging

        self._levels = {n: logging.getLogger(n).level for n in DASK_LOGGERS}
        for name in DASK_LOGGERS:
            logging.getLogger(name).setLevel(logging.CRITICAL)
        return self

    def __exit__(self, *exc) -> None:
        import logging

        for name, level in self._levels.items():
            logging.getLogger(name).setLevel(level)


def _cluster_processes(cluster) -> list:
    """The processes of a LocalCluster's workers and all their children
    (``psutil`` processes; none for a remote scheduler's cluster)."""
    if cluster is None:
        return []
    import psutil

    processes = []
    for worker in list(getattr(cluster, "workers", {}).values()):
        pid = getattr(getattr(worker, "process", None), "pid", None)
        if pid is None:
            continue
        try:
            process = psutil.Process(pid)
            processes += [process, *process.children(recursive=True)]
        except psutil.Error:  # gone already
            continue
    return processes


#: How long the processes of a closed LocalCluster are given to end (s)
#: before they are killed.
REAP_TIMEOUT_S = 10.0


def _reap(processes: list, timeout_s: float = REAP_TIMEOUT_S) -> None:
    """Waits for ``processes`` to end, killing those still running after
    ``timeout_s``."""
    if not processes:
        return
    import psutil

    _, alive = psutil.wait_procs(processes, timeout=timeout_s)
    for process in alive:
        try:
            process.kill()
        except psutil.Error:
            pass
    psutil.wait_procs(alive, timeout=timeout_s)


def connect(
    workers: int | None, scheduler: str | None, episode: EpisodeFunction
) -> _SerialEngine | _DaskEngine:
    """The engine: serial (``workers=0``), the scheduler at ``scheduler``,
    else a ``LocalCluster`` of ``workers`` processes (default: the cores).

    Raises:
        SweepError: the scheduler cannot be reached within
            :data:`SCHEDULER_TIMEOUT_S`, or a bad worker count.
    """
    if workers == 0:
        return _SerialEngine(episode)
    if workers is not None and workers < 0:
        raise SweepError(f"workers must be >= 0, got {workers}")
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        return _DaskEngine(_client_within(scheduler, SCHEDULER_TIMEOUT_S), episode)
    # The workers' scratch (Dask's dask-scratch-space) in a folder of ours,
    # removed when the engine closes, interrupted or not.
    scratch = tempfile.mkdtemp(prefix="drake-push-dask-")
    cluster = client = None
    try:
        # A cluster interrupted half-started printed its nannies' tracebacks
        # and left their files: the interrupt waits until it has started
        # (seconds), then closes it as any other.
        with _deferred_interrupts():
            # The scheduler's own lock files (dask-scratch-space) go there too.
            with dask.config.set({"temporary-directory": scratch}):
                cluster = LocalCluster(
                    n_workers=workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # a free port: two sweeps at once do not clash
                    # Not even Dask's errors: at the sweep's end a worker whose heartbeat
                # races the scheduler's shutdown logs a traceback at ERROR (seen on a
                # loaded machine after every episode had been recorded); what fails
                # in an episode is in its record, and a lost worker in its outcome.
                silence_logs=logging.CRITICAL,
                    preload=[__name__],  # dask_setup: the workers leave SIGINT to this process
                    local_directory=scratch,
                )
            client = Client(cluster)
        return _DaskEngine(client, episode, cluster, scratch)
    except BaseException:  # interrupted, or failed to start: nothing of it is left
        processes = _cluster_processes(cluster)
        with _quiet_dask():
            for part in (client, cluster):
                if part is not None:
                    try:
                        part.close()
                    except Exception:  # noqa: BLE001 - half-started: what is left is reaped
                        pass
        _reap(processes)
        shutil.rmtree(scratch, ignore_errors=True)
        raise


class _deferred_interrupts:
    """Within it, SIGINT and SIGTERM are noted, not acted on; as it ends,
    the first one noted is raised again with the handler it had (so a
    KeyboardInterrupt, or drake-push's Terminated, comes out of the
    ``with``). Only in the main thread, and only for a signal not ignored."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __enter__(self):
        import signal

        self._old: dict = {}
        self._noted: int | None = None
        if threading.current_thread() is not threading.main_thread():
            return self

        def note(signum, frame) -> None:
            if self._noted is None:
                self._noted = signum

        for name in self.SIGNALS:
            number = getattr(signal, name)
            old = signal.getsignal(number)
            if old is not signal.SIG_IGN and old is not None:
                self._old[number] = old
                signal.signal(number, note)
        return self

    def __exit__(self, *exc) -> None:
        import signal

        for number, old in self._old.items():
            signal.signal(number, old)
        if self._noted is not None:
            signal.raise_signal(self._noted)


def _client_within(scheduler: str, timeout_s: float):
    """A Dask client of the scheduler at ``scheduler``, connected and shaken
    hands with within ``timeout_s`` in all. ``Client``'s own ``timeout``
    bounds only the TCP connect: a server that accepts but is not Dask (an
    HTTP server, a silent port) hangs the handshake for ever. So the client
    is made in a thread of its own, and one not done in time is given up
    (the thread is a daemon: it ends with the process).

    Raises:
        SweepError: not reached, refused, or no Dask answer in time.
    """
    box: dict[str, Any] = {}

    def attempt() -> None:
        from distributed import Client

        try:
            box["client"] = Client(scheduler, timeout=timeout_s)
        except BaseException as error:  # reported by the caller's thread
            box["error"] = error

    thread = threading.Thread(target=attempt, name="drake-push-connect", daemon=True)
    thread.start()
    thread.join(timeout_s + 1.0)
    if thread.is_alive():
        raise SweepError(
            f"the server at {scheduler} took the connection but gave no Dask scheduler's "
            f"answer within {timeout_s:g} s (is it a Dask scheduler?)"
        )
    error = box.get("error")
    if isinstance(error, MemoryError):  # it read the first bytes of an answer as a length
        raise SweepError(f"the server at {scheduler} answered, but not as a Dask scheduler")
    if error is not None:
        reason = " ".join(str(error).split()) or type(error).__name__
        raise SweepError(
            f"cannot reach the Dask scheduler at {scheduler} within {timeout_s:g} s: "
            f"{reason if len(reason) <= 200 else reason[:197] + '...'}"
        )
    return box["client"]


# -- the sweep ------------------------------------------------------------------


@dataclass
class _Chain:
    """The context episodes of one part and seed, in order, and the
    library the next one starts with."""

    part: str
    positions: list[tuple[dict, SuiteScenario, EpisodeTask]]
    next: int = 0
    library: Any = None


class _Progress:
    def __init__(self, report: Callable[[str], None] | None, total: int, skipped: int):
        self._report, self.total, self.skipped = report, total, skipped
        self.started = self._last = time.monotonic()
        self.done = skipped
        self._said = -1
        self.successes = self.crashed = self.failed = 0

    def count(self, record: dict) -> None:
        self.done += 1
        status = record["status"]
        self.successes += status == "done" and bool(record.get("success"))
        self.crashed += status == "crashed"
        self.failed += status == "failed"
        self.line()

    def line(self, final: bool = False) -> None:
        now = time.monotonic()
        if self._report is None or (not final and now - self._last < PROGRESS_PERIOD_S):
            return
        if final and self._said == self.done:
            return  # the last count was said already
        self._last, self._said = now, self.done
        elapsed = now - self.started
        ran = self.done - self.skipped
        left = self.total - self.done
        eta = f", about {_duration(elapsed / ran * left)} left" if ran and left else ""
        self._report(
            f"{self.done}/{self.total} episodes"
            + (f" ({self.skipped} from before)" if self.skipped else "")
            + f", {self.successes} successes"
            + (f", {self.crashed} crashed" if self.crashed else "")
            + (f", {self.failed} failed" if self.failed else "")
            + f", {_duration(elapsed)} elapsed{eta}"
        )


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {seconds:02d} s"
    return f"{minutes // 60} h {minutes % 60:02d} min"


def _seed_list(seeds: int | Sequence[int]) -> list[int]:
    most = int(RANGES["bench.seeds"].high)
    if isinstance(seeds, int):
        if not 1 <= seeds <= most:
            raise SweepError(f"seeds must be from 1 to {most}, got {shown_value(seeds)}")
        return list(range(seeds))
    listed = [int(s) for s in seeds]
    if not listed or min(listed) < 0 or len(listed) > most:
        raise SweepError(
            f"seeds must be a list of 1 to {most} seeds >= 0, got {shown_value(listed)}"
        )
    return listed


def run_sweep(
    paths: Iterable[str | os.PathLike],
    controllers: Sequence[str] = CONTROLLER_NAMES,
    seeds: int | Sequence[int] = 1,
    out: str | os.PathLike = "bench-results",
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    overrides: Sequence[str] = (),
    progress: Callable[[str], None] | None = None,
    episode: EpisodeFunction = run_one,
) -> SweepSummary:
    """Runs every (scenario, controller, seed) episode not yet in
    ``out/results.jsonl`` and appends its record there (see the module's
    docstring).

    Args:
        paths: scenario files and folders.
        controllers: controller names.
        seeds: how many seeds (``0 .. seeds-1``), or the seeds.
        out: the output folder (made if missing).
        workers: a ``LocalCluster`` of this many processes (default: one per
            core); 0: serially in this process, without Dask.
        scheduler: the address of a running Dask scheduler (default
            ``$DASK_SCHEDULER_ADDRESS`` when ``workers`` is not given).
        overrides: ``KEY=VALUE`` settings applied to every scenario.
        progress: called with a line of text now and then (and for each
            scenario file that does not load).
        episode: what runs one episode (tests swap it).

    Raises:
        SweepError: bad input (nothing is run).
    """
    started = time.monotonic()
    controllers = [c.strip() for c in controllers]
    if not controllers:
        raise SweepError("no controllers given")
    for name in controllers:
        try:
            check_controller(name)
        except ValueError as error:
            raise SweepError(str(error)) from None
    controllers = list(dict.fromkeys(controllers))
    seed_list = _seed_list(seeds)
    if scheduler is not None and workers is not None:
        raise SweepError("give workers or a scheduler address, not both")
    if scheduler is None and workers is None:
        scheduler = os.environ.get(SCHEDULER_VARIABLE) or None
    overrides = tuple(overrides)
    scenarios, broken = collect_scenarios(paths, overrides)
    if not scenarios:
        raise SweepError(
            "no scenario to run"
            + (f": none of the {len(broken)} files loaded" if broken else "")
            + "".join(f"\n  {b.path}: {b.error}" for b in broken)
        )
    planned = len(scenarios) * len(controllers) * len(seed_list)
    most = RANGES["bench.episodes"]
    if planned > most.high:
        raise SweepError(f"{planned} episodes are more than {most.high:g} ({most.why}); "
                         "split the suite or give fewer seeds")  # fmt: skip
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SweepError(f"{out}: not a folder (the output folder)")
    results_path = out / RESULTS_FILE
    recorded = {key_text(r["key"]): r for r in read_results(results_path)}
    version = code_version()

    # Every episode, the independent ones and the chains.
    independent: list[tuple[dict, SuiteScenario, EpisodeTask]] = []
    chains: dict[tuple[str, int], _Chain] = {}
    ordered = sorted(scenarios, key=lambda s: (Path(s.path).name, s.path))
    rank = {part: i for i, part in enumerate(dict.fromkeys(s.chain for s in ordered))}
    for scenario in ordered:
        for controller in controllers:
            for seed in seed_list:
                key = episode_key(scenario.name, scenario.path, scenario.sha256, controller,
                                  seed, version, overrides)  # fmt: skip
                position = (key, scenario, EpisodeTask(scenario.path, controller, seed, overrides))
                if controller == CONTEXT_CONTROLLER:
                    chain = chains.setdefault((scenario.chain, seed), _Chain(scenario.part, []))
                    chain.positions.append(position)
                elif key_text(key) not in recorded:
                    independent.append(position)
    broken_records = [
        _broken_record(b, controller, seed, version, overrides)
        for b in broken
        for controller in controllers
        for seed in seed_list
    ]
    for b in broken:
        if progress is not None:
            progress(f"skipped {b.path}: {b.error}")
    total = len(scenarios) * len(controllers) * len(seed_list) + len(broken_records)
    skipped = sum(key_text(k) in recorded for k in _all_keys(scenarios, controllers, seed_list,
                                                             version, overrides))  # fmt: skip
    skipped += sum(key_text(r["key"]) in recorded for r in broken_records)
    summary = SweepSummary(results_path, total, skipped, broken=broken)
    pending_chains = [c for c in chains.values() if _advance(c, recorded, out)]
    new_broken = [r for r in broken_records if key_text(r["key"]) not in recorded]
    meter = _Progress(progress, total, skipped)
    if not independent and not pending_chains and not new_broken:
        return _finish(summary, meter, started)
    def say_what_runs() -> None:
        if progress is None or not (independent or pending_chains):
            return
        where = (
            "serially in this process" if workers == 0
            else f"on the Dask scheduler at {scheduler}" if scheduler is not None
            else f"on {workers or os.cpu_count() or 1} worker processes (a Dask LocalCluster)"
        )  # fmt: skip
        left = total - skipped
        progress(f"{left} episode{'s' * (left != 1)} to run"
                 + (f" ({skipped} recorded before)" if skipped else "")
                 + f" {where}; a progress line at most every {PROGRESS_PERIOD_S:g} s")  # fmt: skip

    # Said before a LocalCluster starts (it takes seconds, and each worker's
    # first episode compiles and builds its world); a scheduler's address
    # is said once it answered (else the error is the one line).
    if scheduler is None or workers == 0:
        say_what_runs()
    # Reached (or refused) before anything is written: bad input leaves no trace.
    engine = connect(workers, scheduler, episode) if independent or pending_chains else None
    if scheduler is not None and workers != 0:
        say_what_runs()
    writer = None
    try:
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / LIBRARIES_FOLDER).mkdir(exist_ok=True)
        except OSError as error:
            raise SweepOutputError(
                f"{out}: cannot make the output folder: {_reason(error)}"
            ) from None
        writer = ResultsWriter(results_path)  # locked first: the repair is ours alone
        read_results(results_path, repair=True)  # cut off a line a kill cut short
        for record in new_broken:
            _append(writer, summary, meter, record)
        if engine is None:
            return _finish(summary, meter, started)
        # Part by part (the module's "Order"), each part's chain ahead of its other
        # episodes: a chain is a sequence, the sweep's critical path.
        for chain in pending_chains:
            engine.submit(("chain", chain), chain.positions[chain.next][2], chain.library,
                          _priority(rank, chain.positions[0][1], chain=True))  # fmt: skip
        for position in independent:
            engine.submit(("one", position), position[2], None, _priority(rank, position[1]))
        while engine.pending():
            (kind, item), outcome = engine.next_finished()
            if kind == "one":
                key, scenario, _ = item
                _append(writer, summary, meter, _record(key, scenario, outcome, None))
                continue
            chain = item
            key, scenario, _ = chain.positions[chain.next]
            record = _record(key, scenario, outcome, chain)
            if outcome["status"] == "done" and outcome["library"] is not None:
                _keep_library(outcome["library"], out, key, progress)
                chain.library = outcome["library"]
            if key_text(key) not in recorded:  # else: re-run only to rebuild its library
                _append(writer, summary, meter, record)
            chain.next += 1
            if _advance(chain, recorded, out):
                engine.submit(("chain", chain), chain.positions[chain.next][2], chain.library,
                              _priority(rank, scenario, chain=True))  # fmt: skip
    finally:
        if writer is not None:
            writer.close()
        if engine is not None:
            engine.close()
    return _finish(summary, meter, started)


def _keep_library(library, out: Path, key: dict, progress) -> None:
    """Saves the library a chain's episode ended with, before its line, so a
    recorded episode's library is on disk (one writer per file, and a
    snapshot: replaced, not merged). One that cannot be saved (a folder in
    its place, a full disk) costs the chain nothing now: it goes on with the
    library in memory, and a resumed sweep runs that episode again."""
    path = out / LIBRARIES_FOLDER / f"{key_digest(key)}.npz"
    try:
        library.save(path, merge=False)
    except (OSError, ValueError) as error:  # RuleFileError is a ValueError
        reason = _reason(error) if isinstance(error, OSError) else str(error)
        if progress is not None:
            progress(f"could not keep the rule library {path} ({reason}); a resumed sweep "
                     "runs its episode again")  # fmt: skip


def _priority(rank: dict[str, int], scenario: SuiteScenario, chain: bool = False) -> int:
    """An episode's priority (higher runs first): its part's rank (the
    module's "Order"), and within a part its chain before the rest."""
    return 2 * (len(rank) - rank[scenario.chain]) + int(chain)


def _all_keys(scenarios, controllers, seeds, version, overrides) -> Iterable[dict]:
    for s in scenarios:
        for controller in controllers:
            for seed in seeds:
                yield episode_key(s.name, s.path, s.sha256, controller, seed, version, overrides)


def _advance(chain: _Chain, recorded: dict[str, dict], out: Path) -> bool:
    """Moves ``chain`` past its recorded episodes (taking up the library
    each left, from ``out/libraries``); whether an episode is left to run."""
    from drake_push.control.context import RuleLibrary

    while chain.next < len(chain.positions):
        key = chain.positions[chain.next][0]
        record = recorded.get(key_text(key))
        if record is None:
            return True
        if record.get("status", "done") == "done":
            saved = out / LIBRARIES_FOLDER / f"{key_digest(key)}.npz"
            if not saved.is_file():
                return True  # its library is lost: run it again to rebuild it
            chain.library = RuleLibrary.load(saved)
        chain.next += 1
    return False


def _record(key: dict, scenario: SuiteScenario, outcome: dict, chain: _Chain | None) -> dict:
    """The results line of a finished episode (the design note's format)."""
    suite = dict(scenario.suite)
    if outcome["status"] == "done":
        result = outcome["record"]
        if suite.get("task_class") == "other" and suite.get("feasible") is None:
            suite["feasible"] = bool(result["plan"]["feasible"])
        record = {**result, "key": key, "status": "done", "suite": suite}
    else:
        record = {
            "key": key,
            "status": outcome["status"],
            "error": outcome["error"],
            "suite": suite,
            "scenario": key["scenario"],
            "controller": key["controller"],
            "seed": key["seed"],
        }
    if chain is not None:
        known = 0 if chain.library is None else len(chain.library.for_part(chain.part))
        record["rule_library"] = {"part": chain.part, "known_at_start": known,
                                  "order": chain.next}  # fmt: skip
    return record


def _broken_record(
    broken: BrokenScenario, controller: str, seed: int, version: str, overrides: Sequence[str]
) -> dict:
    name = Path(broken.path).stem
    key = episode_key(name, broken.path, broken.sha256, controller, seed, version, overrides)
    return {
        "key": key,
        "status": "failed",
        "error": broken.error,
        "suite": _suite_field(None, name, None),
        "scenario": name,
        "controller": controller,
        "seed": seed,
    }


def _append(writer: ResultsWriter, summary: SweepSummary, meter: _Progress, record: dict) -> None:
    writer.append(record)
    _count(summary, meter, record)


def _count(summary: SweepSummary, meter: _Progress, record: dict) -> None:
    summary.ran += 1
    summary.successes += record["status"] == "done" and bool(record.get("success"))
    summary.crashed += record["status"] == "crashed"
    summary.failed += record["status"] == "failed"
    meter.count(record)


def _finish(summary: SweepSummary, meter: _Progress, started: float) -> SweepSummary:
    summary.elapsed_s = time.monotonic() - started
    meter.line(final=True)
    return summary


def without_timing(record: dict) -> dict:
    """``record`` without the fields that measure wall-clock time
    (:data:`TIMING_FIELDS`), to compare two runs of the same episode."""
    record = json.loads(json.dumps(record))
    for name in TIMING_FIELDS:
        *parents, leaf = name.split(".")
        holder = record
        for parent in parents:
            holder = holder.get(parent) if isinstance(holder, dict) else None
        if isinstance(holder, dict):
            holder.pop(leaf, None)
    return record


__all__ = [
    "EpisodeTask",
    "SweepError",
    "SweepSummary",
    "code_version",
    "read_results",
    "run_one",
    "run_sweep",
    "without_timing",
]
