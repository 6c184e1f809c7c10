"""Fuzzing the ``drake-push`` command (issue 13): bad input must get one
line and exit 0, 1 or 2, never a traceback or a hang.

Each case is one new process of ``python -m drake_push.cli`` on a file this
script made from a shipped one (``scenarios/*.yaml``, or a rule library it
writes itself), chosen and mutated by a seeded random generator, so a case
is reproduced by its seed and number:

- ``plan`` and ``run --max-pushes 2`` on a mutated scenario: a value of
  another type, a huge or tiny number (``1e300``, a 400-digit integer,
  ``5e-5``), NaN or infinity, a missing key, an unknown key, binary bytes,
  Latin-1 text, a file cut short;
- ``rules`` and ``run --controller context --rules`` on a corrupted rule
  library: cut short, empty, random or flipped bytes, a header that is not
  a JSON object, arrays of the wrong shape or dtype or holding NaN, a pose
  of one value, a missing member;
- ``outputs``: ``plan`` with ``--json``/``--plot`` on a folder, a missing
  folder, a name too long, the scenario file, one path for both (exit 2),
  or fine ones (exit 0);

and (issue 26) the commands added since:

- ``bench``: bad options (counts past their bounds, unknown controllers, a
  scheduler that is no Dask scheduler, ``--set`` values), output folders
  that cannot be written, a mutated or alias-bomb scenario, and a resume
  over a ``results.jsonl`` holding other records, a line cut short, a last
  line without its newline, or a bad line (every whole record there before
  must be there after, once);
- ``report``: a results file of mutated records (wrong types, huge or
  non-finite numbers, missing fields, deep nesting, cut short, binary, all
  successes or none), and output folders (the results file must be
  unchanged);
- ``tune``: bad ``--k``/``--l``/``--d``/``--seeds``/``--confirm``/
  ``--budget`` and ``--out``, and small valid ones (a user's file in
  ``--out`` must be unchanged);
- ``suite``: ``--out`` folders holding the user's files, among them names
  the suite writes and a foreign ``index.json`` (every one must be
  unchanged), and folders that cannot be written;
- ``cache``: ``rules --cache`` and ``--clear-cache`` (and a short context
  run) on a cache with damaged ``physics.json`` and rule files, symbolic
  links and the user's own files, and cache folders that cannot be used
  (``~nouser``, a name too long, a file): a listing changes nothing, a
  clear removes nothing of the user's;
- ``signal``: SIGINT or SIGTERM to ``run`` and ``bench`` (serial or on a
  LocalCluster) while they start or once they work: exit 130 or 143 (or 0
  if it ended first), one last line, no process of the command left, its
  scratch folder (``TMPDIR``) empty, every results line whole.

A traceback is any stderr containing ``Traceback``; a hang is a case over
its time limit (its process group is killed); a blow-up is a case whose
processes hold more than :data:`BLOWUP_MB` at once (killed too); data loss
is a case whose check of the files it was given fails; an orphan is a
process of the case's session still running after it ended; scratch is a
file left in the case's ``TMPDIR``. The summary counts the exit codes and
each failure, per kind, and prints the first few cases of each failure class
with the command to reproduce them.

    python benchmarks/fuzz_cli.py --cases 1000 --seed 13
    python benchmarks/fuzz_cli.py --cases 50 --kinds plan,rules --show 3
    python benchmarks/fuzz_cli.py --cases 1000 --kinds bench,report,tune,suite,cache,signal --jobs 2

Exit status: 0 when no case failed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import threading
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))
#: How often each kind is drawn (the first five: issue 13's; the rest: 26's).
KINDS = {"plan": 0.35, "run": 0.2, "rules": 0.2, "run-rules": 0.1, "outputs": 0.15,
         "bench": 0.25, "report": 0.25, "tune": 0.15, "suite": 0.1, "cache": 0.2,
         "signal": 0.1}  # fmt: skip
#: Time limits (s): over it, a case is a hang. A run builds a Drake world
#: (seconds on an idle machine, tens under load) before its two pushes.
TIMEOUTS = {"plan": 60.0, "run": 240.0, "rules": 60.0, "run-rules": 240.0, "outputs": 60.0,
            "bench": 240.0, "report": 120.0, "tune": 180.0, "suite": 60.0, "cache": 180.0,
            "signal": 180.0}  # fmt: skip
#: The exit codes a case may end with (see ``drake-push --help``): 0, 1, 2
#: (bad input), 3 (an output not written after the work), 4 (Drake failed
#: before the work).
ACCEPTED = {0, 1, 2, 3, 4}
#: And a signalled case: 130 (SIGINT), 143 (SIGTERM), or the signal itself
#: once the line is out (as a shell reports, 128 + N either way).
SIGNALLED = {130, 143, -2, -15}
#: A case whose processes hold more than this much memory at once (MiB) is a
#: blow-up (an episode of the short scenarios holds a few hundred).
BLOWUP_MB = 3072
#: The short scenarios the new kinds run (a few pushes, about a second).
SHORT = ROOT / "tests" / "data" / "scenarios" / "short_free.yaml"
SHORT_WALL = ROOT / "tests" / "data" / "scenarios" / "short_wall.yaml"
RESULTS = ROOT / "tests" / "data" / "results_small.jsonl"
NEW_KINDS = ("bench", "report", "tune", "suite", "cache", "signal")
#: The task ``run --rules`` runs: the rule library is made for its part.
RULES_TASK = "peg_in_hole"


@dataclasses.dataclass
class Case:
    number: int
    kind: str
    mutation: str
    args: list[str]
    #: What the case's files must hold after it: a problem, or "" (data loss).
    check: Callable[[int | None, str], str] | None = None
    #: ``(signal, line, delay)``: sent ``delay`` s after a stderr line holding
    #: ``line`` (``""``: after the start).
    signal: tuple[int, str, float] | None = None
    #: Extra environment (a cache folder, say).
    env: dict[str, str] = dataclasses.field(default_factory=dict)
    #: The case's own TMPDIR, which must be empty after it.
    scratch: Path | None = None
    #: Where it runs (a relative path given is under it).
    cwd: Path | None = None


@dataclasses.dataclass
class Outcome:
    case: Case
    status: int | None  # None: a hang
    seconds: float
    error: str  # the exception class of a traceback, or ""
    last_line: str
    loss: str = ""  # what the case's check found lost or changed
    peak_mb: float = 0.0
    blowup: bool = False
    orphans: int = 0  # processes of its session running after it ended
    scratch: int = 0  # files left in its TMPDIR

    @property
    def accepted(self) -> set[int]:
        return ACCEPTED | (SIGNALLED if self.case.signal is not None else set())

    @property
    def failed(self) -> bool:
        return (self.status is None or bool(self.error) or self.status not in self.accepted
                or bool(self.loss) or self.blowup or bool(self.orphans)
                or bool(self.scratch))  # fmt: skip


@dataclasses.dataclass
class Summary:
    outcomes: list[Outcome]
    seconds: float

    @property
    def tracebacks(self) -> int:
        return sum(bool(o.error) for o in self.outcomes)

    @property
    def hangs(self) -> int:
        return sum(o.status is None and not o.blowup for o in self.outcomes)

    @property
    def blowups(self) -> int:
        return sum(o.blowup for o in self.outcomes)

    @property
    def data_loss(self) -> int:
        return sum(bool(o.loss) for o in self.outcomes)

    @property
    def orphans(self) -> int:
        return sum(bool(o.orphans) for o in self.outcomes)

    @property
    def scratch_left(self) -> int:
        return sum(bool(o.scratch) for o in self.outcomes)

    @property
    def failures(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.failed]

    def exit_codes(self) -> dict[str, int]:
        counts = collections.Counter(
            "hang" if o.status is None else str(o.status) for o in self.outcomes
        )
        return dict(sorted(counts.items()))

    def by_class(self) -> dict[str, list[Outcome]]:
        """Failures by class: the kind and the exception (or the odd exit)."""
        classes: dict[str, list[Outcome]] = collections.defaultdict(list)
        for o in self.failures:
            what = ("blow-up" if o.blowup else "hang" if o.status is None else o.error
                    or ("data loss" if o.loss else "")
                    or ("orphans" if o.orphans else "") or ("scratch left" if o.scratch else "")
                    or f"exit {o.status}")  # fmt: skip
            classes[f"{o.case.kind}: {what}"].append(o)
        return dict(sorted(classes.items(), key=lambda item: -len(item[1])))


# --- scenario mutations -----------------------------------------------------------------


def _leaves(data, path=()):
    """Every (path, value) of a nested dict/list, leaves and inner nodes."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield (*path, key), value
            yield from _leaves(value, (*path, key))
    elif isinstance(data, list):
        for index, value in enumerate(data):
            yield (*path, index), value
            yield from _leaves(value, (*path, index))


def _set(data, path, value) -> None:
    for key in path[:-1]:
        data = data[key]
    data[path[-1]] = value


def _delete(data, path) -> None:
    for key in path[:-1]:
        data = data[key]
    del data[path[-1]]


HUGE = [1e300, 10**400, -(10**400), 1e9, -1e9, 1e12, 3e6, 2**63]
TINY = [1e-300, 5e-5, 1e-12, 0, -0.0, -1e-9, 1e-4]
ODD = ["abc", [1, 2], {"a": 1}, None, True, "", [], "1e3", "0x10", [[1, 2], [3]]]
NONFINITE = [math.nan, math.inf, -math.inf, "NaN", "nan", ".inf"]


def mutate_scenario(rng: np.random.Generator, text: str) -> tuple[str, bytes]:
    """A mutation's name and the mutated file's bytes."""
    data = yaml.safe_load(text)
    nodes = list(_leaves(data))
    numbers = [(p, v) for p, v in nodes if isinstance(v, (int, float)) and not isinstance(v, bool)]
    choice = rng.choice(
        [
            "type",
            "huge",
            "tiny",
            "nonfinite",
            "missing",
            "unknown",
            "binary",
            "latin1",
            "truncate",
            "bytes_in_text",
            "two",
        ]  # fmt: skip
    )
    if choice == "binary":
        return "binary", rng.bytes(int(rng.integers(1, 400)))
    if choice == "latin1":
        data["description"] = "pièce en L, poussée à l'arrêt"
        return "latin1 description", yaml.safe_dump(data, allow_unicode=True).encode("latin-1")
    if choice == "truncate":
        cut = int(rng.integers(0, len(text)))
        return f"truncate at {cut}", text[:cut].encode()
    if choice == "bytes_in_text":
        raw = bytearray(text.encode())
        at = int(rng.integers(0, len(raw)))
        raw[at:at] = rng.bytes(int(rng.integers(1, 8)))
        return f"bytes at {at}", bytes(raw)
    rounds = 2 if choice == "two" else 1
    names = []
    for _ in range(rounds):
        kind = choice if choice != "two" else rng.choice(["type", "huge", "tiny", "nonfinite"])
        nodes = list(_leaves(data))
        numbers = [
            (p, v) for p, v in nodes if isinstance(v, (int, float)) and not isinstance(v, bool)
        ]
        if kind in ("huge", "tiny", "nonfinite") and numbers:
            path, _ = numbers[int(rng.integers(len(numbers)))]
            pool = {"huge": HUGE, "tiny": TINY, "nonfinite": NONFINITE}[kind]
            value = pool[int(rng.integers(len(pool)))]
        elif kind == "missing" and nodes:
            path, _ = nodes[int(rng.integers(len(nodes)))]
            _delete(data, path)
            names.append(f"missing {'.'.join(map(str, path))}")
            continue
        elif kind == "unknown":
            dicts = [(p, v) for p, v in [((), data), *nodes] if isinstance(v, dict)]
            path, _ = dicts[int(rng.integers(len(dicts)))]
            path = (*path, "surprise")
            value = 1
        else:
            path, _ = nodes[int(rng.integers(len(nodes)))]
            value = ODD[int(rng.integers(len(ODD)))]
        _set(data, path, value)
        shown = value if not isinstance(value, int) or abs(value) < 10**20 else "<400 digits>"
        names.append(f"{kind} {'.'.join(map(str, path))}={shown!r}")
    return "; ".join(names), yaml.safe_dump(data).encode()


# --- rule-file corruption ---------------------------------------------------------------


def base_rule_file(folder: Path) -> Path:
    """A valid rule library of three rules for :data:`RULES_TASK`'s part."""
    sys.path.insert(0, str(ROOT))
    from drake_push.control.actions import ActionSet, ForwardTable
    from drake_push.control.context import ContextKey, ContextRule, RuleLibrary, part_signature
    from drake_push.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / f"{RULES_TASK}.yaml")
    signature = part_signature(scenario.part, 0.3, scenario.pusher.radius)
    rng = np.random.default_rng(0)
    rules = []
    for code in (3, 5, 12):
        n = 4
        actions = ActionSet(rng.normal(size=(n, 2)), rng.normal(size=(n, 2)),
                            rng.integers(0, 4, n), rng.normal(size=n))  # fmt: skip
        table = ForwardTable(actions, rng.normal(size=(n, 2, 3)) * 0.01, 0.3, 0.005)
        key = ContextKey(signature, "orthogonal", code)
        rules.append(ContextRule(key, table, (0.1, 0.2, 0.3), RULES_TASK, 8))
    path = folder / "base.npz"
    RuleLibrary(tuple(rules)).save(path)
    return path


def _arrays(raw: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(raw), allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


def _npz(arrays: dict[str, np.ndarray]) -> bytes:
    stream = io.BytesIO()
    np.savez_compressed(stream, **arrays)
    return stream.getvalue()


def corrupt_rules(rng: np.random.Generator, raw: bytes) -> tuple[str, bytes]:
    choice = rng.choice(
        [
            "truncate",
            "empty",
            "random",
            "flip",
            "header",
            "header_field",
            "shape",
            "nan",
            "dtype",
            "pose",
            "missing_member",
            "not_zip_member",
        ]  # fmt: skip
    )
    if choice == "truncate":
        cut = int(rng.integers(0, len(raw)))
        return f"truncate at {cut}", raw[:cut]
    if choice == "empty":
        return "empty", b""
    if choice == "random":
        return "random bytes", rng.bytes(int(rng.integers(1, 2000)))
    if choice == "flip":
        data = bytearray(raw)
        for at in rng.integers(0, len(data), int(rng.integers(1, 6))):
            data[at] ^= 1 << int(rng.integers(8))
        return "flipped bits", bytes(data)
    arrays = _arrays(raw)
    header = json.loads(str(arrays["header"]))
    names = [n for n in arrays if n != "header"]
    if choice == "header":
        options = ["[]", "3", '"text"', "null", "{", '{"format": 99}', "{}"]
        value = options[int(rng.integers(len(options)))]
        arrays["header"] = np.array(value)
        return f"header {value}", _npz(arrays)
    if choice == "header_field":
        rule = header["rules"][int(rng.integers(len(header["rules"])))]
        field = list(rule)[int(rng.integers(len(rule)))]
        value = ODD[int(rng.integers(len(ODD)))]
        rule[field] = value
        arrays["header"] = np.array(json.dumps(header))
        return f"header rule {field}={value!r}", _npz(arrays)
    if choice == "pose":
        header["rules"][0]["pose"] = [0.1]
        arrays["header"] = np.array(json.dumps(header))
        return "pose of one value", _npz(arrays)
    name = names[int(rng.integers(len(names)))]
    if choice == "shape":
        arrays[name] = np.zeros((int(rng.integers(0, 7)), 3, 2))
        return f"{name} of shape {arrays[name].shape}", _npz(arrays)
    if choice == "nan":
        array = arrays[name].astype(float)
        array.flat[int(rng.integers(array.size))] = math.nan
        arrays[name] = array
        return f"{name} holds NaN", _npz(arrays)
    if choice == "dtype":
        arrays[name] = arrays[name].astype(str)
        return f"{name} as strings", _npz(arrays)
    if choice == "missing_member":
        del arrays[name]
        return f"{name} missing", _npz(arrays)
    stream = io.BytesIO()  # a zip, but of no arrays
    with zipfile.ZipFile(stream, "w") as archive:
        # A fixed date: the same seed makes the same bytes.
        archive.writestr(zipfile.ZipInfo("header.npy", (2026, 1, 1, 0, 0, 0)), b"not an array")
    return "zip of a non-array", stream.getvalue()


# --- output paths -----------------------------------------------------------------------


def output_case(rng: np.random.Generator, folder: Path, scenario: Path) -> tuple[str, list[str]]:
    choices = {
        "folder": lambda: ["--json", str(folder)],
        "missing folder": lambda: ["--json", str(folder / "missing" / "x.json")],
        "name too long": lambda: ["--plot", str(folder / ("p" * 252 + ".png"))],
        "the scenario": lambda: ["--json", str(scenario)],
        "one path for both": lambda: ["--json", str(folder / "o"), "--plot", str(folder / "o")],
        "a device": lambda: ["--json", "/dev/null"],
        "long but fits": lambda: ["--json", str(folder / ("j" * 250 + ".json"))],
        "fine": lambda: ["--json", str(folder / "plan.json"), "--plot", str(folder / "p.png")],
    }
    name = list(choices)[int(rng.integers(len(choices)))]
    return name, choices[name]()


# --- issue 26: bench, report, tune, suite, the caches, signals ---------------------------


def _pick(rng: np.random.Generator, options):
    return options[int(rng.integers(len(options)))]


def _snapshot(folder: Path) -> dict[str, object]:
    """Every file (its bytes), folder and link under ``folder``."""
    found: dict[str, object] = {}
    if not folder.exists():
        return found
    for path in sorted(folder.rglob("*")):
        name = str(path.relative_to(folder))
        if path.is_symlink():
            found[name] = ("link", os.readlink(path))
        elif path.is_dir():
            found[name] = "folder"
        else:
            found[name] = path.read_bytes()
    return found


def _unchanged(before: dict[str, object], folder: Path, names=None) -> str:
    """What of ``before`` (or of its ``names``) is not in ``folder`` as it was."""
    after = _snapshot(folder)
    for name, content in before.items():
        if names is not None and name not in names:
            continue
        if after.get(name) != content:
            return f"{name} {'removed' if name not in after else 'changed'}"
    return ""


def _bad_out(rng: np.random.Generator, folder: Path) -> tuple[str, str]:
    a_file = folder / "a_file"
    a_file.write_text("the user's own\n")
    return _pick(rng, [
        ("under /proc", "/proc/drake-push-fuzz"),
        ("a file", str(a_file)),
        ("under a file", str(a_file / "out")),
        ("empty", ""),
        ("a name too long", str(folder / ("x" * 300))),
        ("a device", "/dev/null"),
    ])  # fmt: skip


SETTINGS = ["run.max_pushes", "noise.position", "planner.cell_size", "pusher.radius",
            "physics.friction.pusher_part", "name", "start", "changes", "context.cell_size"]  # fmt: skip


def _set_value(rng: np.random.Generator) -> tuple[str, str]:
    key = _pick(rng, SETTINGS)
    value = _pick(rng, [
        "1e300", "-1", "0", "nan", ".inf", "abc", "[1, 2]", "{a: 1}", "null", "1" * 400,
        "[" * 3000 + "]" * 3000, "&a [*a]", "{" + ", ".join(f"k{i}: *k{i}" for i in range(3)) + "}",
        "[&l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol], " + ", ".join(
            f"&l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, 8)) + "]",
        "0.001", "2",
    ])  # fmt: skip
    return f"--set {key}=<{len(value)} chars>", f"{key}={value}"


def _records(rng: np.random.Generator, count: int) -> list[dict]:
    lines = RESULTS.read_text().splitlines()
    return [json.loads(lines[int(i)]) for i in rng.choice(len(lines), count, replace=False)]


def mutate_record(rng: np.random.Generator, record: dict) -> tuple[str, str]:
    """A mutation's name and the record's line after it."""
    choice = _pick(rng, ["type", "huge", "nonfinite", "missing", "deep", "key", "nested"])
    fields = [k for k in record if k != "key"]
    field = _pick(rng, fields)
    if choice == "deep":
        depth = int(_pick(rng, [100, 5000, 200_000]))
        text = json.dumps(record)
        return f"{field} nested {depth} deep", text[:-1] + f', "{field}x": ' + "[" * depth + "]" * depth + "}"
    if choice == "missing":
        name = _pick(rng, ["status", "key", "success", "pushes", "trajectory", field])
        record.pop(name, None)
        return f"no {name}", json.dumps(record)
    if choice == "key":
        name = _pick(rng, ["scenario", "controller", "seed"])
        record["key"][name] = _pick(rng, [None, 3, "0", -1, [1], 2**70, True, "x" * 500])
        return f"key.{name} odd", json.dumps(record)
    if choice == "nested":
        name = _pick(rng, ["trajectory", "final_pose", "context_rules", "plan", "world_changes"])
        record[name] = _pick(rng, ["notalist", [0.1], [[1, "a"]], {"learnt": "x"}, {"made": [1]},
                                   [[math.nan] * 4], {"path": "x"}])  # fmt: skip
        return f"{name} odd", json.dumps(record)
    value = {"type": ODD, "huge": HUGE, "nonfinite": NONFINITE}[choice]
    value = value[int(rng.integers(len(value)))]
    name = _pick(rng, ["pushes", "success", "status", "wall_time_s", "sim_time_s", "stop_reason",
                       "limit_cycle", "suite", field])  # fmt: skip
    record[name] = value
    text = json.dumps(record, allow_nan=True)
    return f"{name}={str(value)[:20]!r}", text


def _results_file(rng: np.random.Generator, path: Path) -> str:
    """A results file of a few records, some mutated or the file damaged."""
    records = _records(rng, int(rng.integers(1, 6)))
    how = _pick(rng, ["mutated", "mutated", "cut", "no newline", "binary", "empty", "all success",
                      "no success", "fine"])  # fmt: skip
    lines = [json.dumps(r) for r in records]
    if how == "mutated":
        at = int(rng.integers(len(lines)))
        name, lines[at] = mutate_record(rng, records[at])
        how = f"line {at + 1}: {name}"
    text = "".join(line + "\n" for line in lines)
    if how == "cut":
        text = text[: int(rng.integers(1, len(text)))]
    elif how == "no newline":
        text = text.rstrip("\n")
    elif how == "binary":
        text = text + rng.bytes(int(rng.integers(1, 200))).decode("latin-1")
    elif how == "empty":
        text = ""
    elif how in ("all success", "no success"):
        for r in records:
            r["success"] = how == "all success"
            r["stop_reason"] = "success" if how == "all success" else "max_pushes"
        text = "".join(json.dumps(r) + "\n" for r in records)
    path.write_bytes(text.encode("latin-1", errors="replace") if how == "binary" else text.encode())
    return how


def report_case(rng, folder: Path):
    results = folder / "results.jsonl"
    how = _results_file(rng, results)
    before = _snapshot(folder)
    out_how, out = _pick(rng, [("out", str(folder / "r")), ("out", str(folder / "r")),
                               ("bad", None), ("folder where report.md goes", "report")])  # fmt: skip
    if out_how == "bad":
        out_how, out = _bad_out(rng, folder)
        before = _snapshot(folder)
    elif out == "report":
        (folder / "r" / "report.md").mkdir(parents=True)
        out = str(folder / "r")
        before = _snapshot(folder)
    args = ["report", str(results), "--out", out]

    def check(status, err):
        return _unchanged(before, folder, [n for n in before if not n.startswith("r/")] or None)

    return f"{how}; --out {out_how}", args, check


def _bench_args(extra=()):
    return ["bench", str(SHORT), "--workers", "0", "--controllers", "handcoded",
            "--max-pushes", "1", *extra]  # fmt: skip


def bench_case(rng, folder: Path):
    choice = _pick(rng, ["option", "option", "set", "out", "scenario", "resume", "resume"])
    out = folder / "out"
    if choice == "option":
        option, value = _pick(rng, [
            ("--seeds", _pick(rng, ["0", "-1", "1000000000", "10001", "x", "1e3"])),
            ("--workers", _pick(rng, ["-1", "1000", "257", "x"])),
            ("--controllers", _pick(rng, ["", "nope", ",", "context,nope", "handcoded,handcoded"])),
            ("--scheduler", _pick(rng, ["tcp://127.0.0.1:1", "not an address", "",
                                        "tcp://[::1]:1", "http://127.0.0.1:1"])),
            ("--max-pushes", _pick(rng, ["0", "-1", "1000000000", "x"])),
            ("--max-sim-time", _pick(rng, ["0", "-1", "nan", "inf", "1e300"])),
        ])  # fmt: skip
        args = ["bench", str(SHORT), "--controllers", "handcoded", "--max-pushes", "1",
                "--out", str(out), option, value]  # fmt: skip
        if option != "--scheduler" and option != "--workers":
            args += ["--workers", "0"]
        return f"{option} {value!r}", args, None
    if choice == "set":
        name, value = _set_value(rng)
        return name, _bench_args(["--out", str(out), "--set", value]), None
    if choice == "out":
        name, value = _bad_out(rng, folder)
        return f"--out {name}", _bench_args(["--out", value]), None
    if choice == "scenario":
        source = _pick(rng, [SHORT, SHORT_WALL])
        mutation, data = mutate_scenario(rng, source.read_text())
        path = folder / source.name
        path.write_bytes(data)
        args = ["bench", str(path), "--workers", "0", "--controllers", "handcoded",
                "--max-pushes", "1", "--out", str(out)]  # fmt: skip
        return f"{source.stem}: {mutation}", args, None
    # A resume over a results file holding others' records, damaged or not.
    out.mkdir()
    results = out / "results.jsonl"
    records = _records(rng, int(rng.integers(1, 4)))
    whole = [json.dumps(r, separators=(",", ":")) for r in records]
    how = _pick(rng, ["fine", "cut last", "no newline", "bad middle line", "bad last line"])
    text = "".join(line + "\n" for line in whole)
    if how == "cut last":
        text += whole[0][: int(rng.integers(1, len(whole[0])))]
    elif how == "no newline":
        text = text.rstrip("\n")
    elif how == "bad middle line":
        name, bad = mutate_record(rng, json.loads(whole[0]))
        text = whole[0] + "\n" + bad + "\n" + "".join(line + "\n" for line in whole[1:])
        how = f"bad middle line ({name})"
    elif how == "bad last line":
        name, bad = mutate_record(rng, json.loads(whole[0]))
        text += bad + "\n"
        how = f"bad last line ({name})"
    results.write_text(text)
    before = results.read_bytes()

    def check(status, err):
        now = results.read_bytes() if results.is_file() else b""
        if status == 2:  # refused: untouched
            return "" if now == before else "results.jsonl changed by a refused resume"
        lines = now.decode(errors="replace").splitlines()
        for line in whole:  # every whole record there before, as often as before
            if lines.count(line) != text.splitlines().count(line):
                return f"a record there before is there {lines.count(line)} times"
        old = len(before.decode(errors="replace").splitlines())

        def key(line: str) -> str:
            try:
                return json.dumps(json.loads(line).get("key"), sort_keys=True)
            except (ValueError, AttributeError, RecursionError):
                return line  # a damaged line: itself

        earlier = {key(line) for line in lines[:old]}
        added = [key(line) for line in lines[old:] if line.strip()]
        if len(added) != len(set(added)) or set(added) & earlier:
            return "an episode recorded twice"
        return ""

    return f"resume: {how}", _bench_args(["--out", str(out)]), check


def tune_case(rng, folder: Path):
    choice = _pick(rng, ["option", "option", "option", "out", "fine"])
    out = folder / "out"
    out.mkdir()
    (out / "notes.txt").write_text("the user's own\n")
    base = {"--k": "2", "--l": "3", "--d": "0.02", "--seeds": "1", "--budget": "1"}
    name = "fine"
    if choice == "option":
        option = _pick(rng, list(base) + ["--confirm"])
        value = _pick(rng, ["0", "-1", "1e-300", "1e300", "nan", "inf", "x", "", "2,", "2.5",
                            "1000000000", ",".join(["2"] * 150), "0.001", "0.1", "21", "32"])  # fmt: skip
        base[option] = value
        name = f"{option} {value[:20]!r}"
    args = ["tune", str(SHORT), *[x for pair in base.items() for x in pair]]
    if choice == "out":
        name, value = _bad_out(rng, folder)
        name = f"--out {name}"
        args += ["--out", value]
    else:
        args += ["--out", str(out)]
    before = _snapshot(out)

    def check(status, err):
        return _unchanged(before, out, ["notes.txt"])

    return name, args, check


SUITE_NAMES = ["free_short__rect1.yaml", "wall_slide__tri2.yaml", "index.json"]


def suite_case(rng, folder: Path):
    choice = _pick(rng, ["theirs", "theirs", "theirs", "out"])
    out = folder / "suite"
    if choice == "out":
        name, value = _bad_out(rng, folder)
        return f"--out {name}", ["suite", "--out", value], None
    out.mkdir()
    # Always one of the suite's own names, or its index, as the user's: the
    # suite must refuse before it generates (a real generation plans 600
    # files, minutes: not a fuzz case).
    theirs = [_pick(rng, SUITE_NAMES)]
    theirs += [n for n in ("mine__notes.yaml", "notes.txt", "index.json.bak")
               if rng.random() < 0.5]  # fmt: skip
    texts = ["the user's own\n", "{}", '{"generator": "someone else"}', "[" * 5000, ""]
    for name in theirs:
        (out / name).write_text(_pick(rng, texts))
    if theirs[0] != "index.json" and rng.random() < 0.5:  # the suite's own index, not listing it
        (out / "index.json").write_text(json.dumps({
            "generator": "drake_push.evaluation.suite",
            "scenarios": _pick(rng, [3, [], [{"file": "../outside.yaml"}], [{"file": 7}]])}))
        theirs.append("index.json (the suite's, not listing it)")
    before = _snapshot(out)
    args = ["suite", "--out", str(out)]

    def check(status, err):
        return _unchanged(before, out)

    return f"{choice}: {', '.join(theirs)}", args, check


def cache_case(rng, folder: Path):
    sys.path.insert(0, str(ROOT))
    from drake_push.control.rule_cache import RuleCache
    from drake_push.scenario import load_scenario

    cache = folder / "cache"
    where = _pick(rng, ["fine", "fine", "fine", "~nouser", "long", "a file", "under a file",
                        "relative"])  # fmt: skip
    a_file = folder / "a_file"
    a_file.write_text("the user's own\n")
    root = {"fine": str(cache), "~nouser": "~no_such_user_fuzz/cache",
            "long": str(folder / ("c" * 300)), "a file": str(a_file),
            "under a file": str(a_file / "cache"), "relative": "relative/cache"}[where]  # fmt: skip
    user: list[str] = []
    damage = []
    if where == "fine":
        key = RuleCache(cache).folder(load_scenario(SHORT_WALL))
        key.mkdir(parents=True)
        (key / "physics.json").write_text(_pick(rng, [
            '{"pusher": {"radius": 0.005}}', "[1, 2]", '{"pusher": {"radius": "wide"}}', '"x"',
            "[" * 5000, "", '{"physics": [1]}', '{"pusher": {"radius": 1e400}}']))  # fmt: skip
        rule = key / "f051d87f34a6-orthogonal-63-0.npz"
        rule.write_bytes(_pick(rng, [b"", b"PK\x03\x04" + rng.bytes(100), rng.bytes(300)]))
        damage.append("physics.json and a rule file damaged")
        for name in ("rules/notes.txt", "rules/mine/keep.npz", f"rules/{key.name}/notes.txt",
                     f"rules/{key.name}/keep.npz", "tables/mine.txt"):
            if rng.random() < 0.5:
                (cache / name).parent.mkdir(parents=True, exist_ok=True)
                (cache / name).write_text("the user's own\n")
                user.append(name)
        if rng.random() < 0.3:
            (cache / "rules" / ("0" * 16)).symlink_to(folder / "elsewhere")
            (folder / "elsewhere").mkdir()
            (folder / "elsewhere" / "x.npz").write_text("the user's own\n")
            damage.append("a link to a folder elsewhere")
    command = _pick(rng, ["list", "list", "clear", "clear", "run"])
    how = _pick(rng, ["--cache-dir", "variable"])
    args = {"list": ["rules", "--cache"], "clear": ["rules", "--clear-cache"],
            "run": ["run", str(SHORT), "--controller", "context", "--max-pushes", "1"]}[command]  # fmt: skip
    env = {}
    if how == "--cache-dir":
        args = [*args, "--cache-dir", root]
    else:
        env["DRAKE_PUSH_CACHE_DIR"] = root
    before = _snapshot(cache)
    elsewhere = _snapshot(folder / "elsewhere")
    keep = [n for n in before if n in user]

    def check(status, err):
        lost = _unchanged(elsewhere, folder / "elsewhere")
        if lost:
            return f"outside the cache: {lost}"
        if command == "list":
            return _unchanged(before, cache)
        return _unchanged(before, cache, keep)

    return f"{command} ({how} {where}; {', '.join(damage) or 'no damage'}; user's: {len(user)})", \
        args, check, env  # fmt: skip


def signal_case(rng, folder: Path):
    import signal as signals

    signum = _pick(rng, [signals.SIGINT, signals.SIGTERM])
    what = _pick(rng, ["run", "run", "run-context", "bench", "bench", "bench-cluster"])
    out = folder / "out"
    if what == "run":
        args = ["run", str(SHORT), "--json", str(folder / "run.json")]
        line = _pick(rng, ["started", "building the world"])
    elif what == "run-context":
        args = ["run", str(SHORT_WALL), "--controller", "context", "--max-pushes", "3"]
        line = _pick(rng, ["building the world", "learning the rule", "learnt the rule"])
    else:
        workers = "2" if what == "bench-cluster" else "0"
        args = ["bench", str(SHORT), "--workers", workers, "--controllers", "handcoded",
                "--seeds", "3", "--out", str(out)]  # fmt: skip
        line = _pick(rng, ["started", "episodes (", "1/3 episodes"])
    delay = float(_pick(rng, [0.0, 0.05, 0.3, 1.0, 2.0]))

    def check(status, err):
        # 130 or 143: the command's own line last. -2 or -15 (the signal
        # itself, after the command's work and its line, as Python re-raises
        # one that came too late to be handled): what was written is whole,
        # as checked below.
        if status in (130, 143):
            last = err.strip().splitlines()[-1] if err.strip() else ""
            if last not in ("drake-push: interrupted", "drake-push: terminated"):
                return f"the last line is {last[:80]!r}"
        results = out / "results.jsonl"
        if results.is_file():
            text = results.read_text()
            if text and not text.endswith("\n"):
                return "a results line cut short"
            for line_ in text.splitlines():
                try:
                    json.loads(line_)
                except ValueError:
                    return "a results line that is not JSON"
        if (folder / "run.json").exists():
            try:
                json.loads((folder / "run.json").read_text())
            except ValueError:
                return "run.json half-written"
        return ""

    name = f"{signals.Signals(signum).name} to {what} {delay:g} s after {line!r}"
    return name, args, check, (int(signum), line, delay)


def make_new_case(rng: np.random.Generator, number: int, kind: str, case_folder: Path) -> Case:
    """A case of one of issue 26's kinds."""
    scratch = case_folder / "tmp"
    scratch.mkdir()
    made = {"bench": bench_case, "report": report_case, "tune": tune_case, "suite": suite_case,
            "cache": cache_case, "signal": signal_case}[kind](rng, case_folder)  # fmt: skip
    env: dict[str, str] = {}
    signal_ = None
    if kind == "cache":
        mutation, args, check, env = made
    elif kind == "signal":
        mutation, args, check, signal_ = made
    else:
        mutation, args, check = made
    # A signal waits for a progress line; rules has no --quiet.
    quiet = [] if kind == "signal" or args[0] == "rules" else ["--quiet"]
    return Case(number, kind, mutation, [*args, *quiet], check, signal_, env, scratch,
                case_folder)


# --- running ------------------------------------------------------------------------------


def make_case(rng: np.random.Generator, number: int, kinds: list[str], folder: Path,
              rules: bytes, max_pushes: int) -> Case:  # fmt: skip
    weights = np.array([KINDS[k] for k in kinds])
    kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
    case_folder = folder / f"case{number:05d}"
    case_folder.mkdir()
    if kind in NEW_KINDS:
        return make_new_case(rng, number, kind, case_folder)
    source = SCENARIOS[int(rng.integers(len(SCENARIOS)))]
    if kind in ("plan", "run"):
        mutation, data = mutate_scenario(rng, source.read_text())
        path = case_folder / source.name
        path.write_bytes(data)
        extra = ["--max-pushes", str(max_pushes)] if kind == "run" else []
        args = [kind, str(path), *extra]
        mutation = f"{source.stem}: {mutation}"
    elif kind in ("rules", "run-rules"):
        mutation, data = corrupt_rules(rng, rules)
        path = case_folder / "rules.npz"
        path.write_bytes(data)
        if kind == "rules":
            args = ["rules", str(path)]
        else:
            args = ["run", RULES_TASK, "--controller", "context", "--rules", str(path),
                    "--max-pushes", str(max_pushes)]  # fmt: skip
    else:
        scenario = case_folder / source.name
        shutil.copyfile(source, scenario)
        mutation, extra = output_case(rng, case_folder, scenario)
        args = ["plan", str(scenario), *extra]
        mutation = f"{source.stem}: {mutation}"
    return Case(number, kind, mutation, [*args, "--quiet"])


_ERROR_LINE = re.compile(r"^(\w+(?:\.\w+)*(?:Error|Exception|Interrupt|Exit|Warning)?)(?::|$)")


def exception_class(stderr: str) -> str:
    """The exception a traceback ends with (its last unindented line)."""
    if "Traceback" not in stderr:
        return ""
    for line in reversed(stderr.strip().splitlines()):
        if line and not line[0].isspace():
            match = _ERROR_LINE.match(line)
            if match:
                return match.group(1)
    return "Traceback"


#: The console script (``drake-push = drake_push.entry:main``), saying when
#: its entry is loaded and its handlers set (as main() sets them first).
ENTRY = ("import sys; from drake_push.entry import _install, main; _install(); "
         "print('started', file=sys.stderr, flush=True); sys.exit(main())")


def _as_at_a_terminal() -> None:
    """In the case's process before it starts: SIGINT as a terminal leaves
    it. A fuzzer started in the background by a shell without job control
    has SIGINT ignored, and its children would inherit that: every SIGINT
    case would then test an ignored signal."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: How long a process of a case's session may outlive the case before it is
#: an orphan (s): multiprocessing's resource tracker ends once it reads the
#: end of its pipe, which a loaded machine may take a moment to schedule.
ORPHAN_GRACE_S = 3.0


def _session(pid: int) -> list:
    """The live processes of session ``pid`` (a zombie has ended)."""
    import psutil

    found = []
    for process in psutil.process_iter():
        try:
            if os.getsid(process.pid) == pid and process.status() != psutil.STATUS_ZOMBIE:
                found.append(process)
        except (ProcessLookupError, PermissionError, psutil.Error):
            continue
    return found


def _resident_mb(processes: list) -> float:
    import psutil

    total = 0.0
    for process in processes:
        try:
            total += process.memory_info().rss / 2**20
        except psutil.Error:
            continue
    return total


def run_case(case: Case, timeout: float, env: dict[str, str]) -> Outcome:
    """Runs ``case`` in a session of its own; sends its signal, if any;
    samples its processes' memory; kills it at its time limit or past
    :data:`BLOWUP_MB`; then checks its files, its scratch and its session."""
    import psutil

    env = {**env, **case.env}
    if case.scratch is not None:
        env["TMPDIR"] = str(case.scratch)
    started = time.perf_counter()
    # A signalled case runs the console script's entry, which handles
    # signals from its first line, and waits for its line saying so: before
    # it the interpreter itself starts (Python's own, not ours).
    command = ["-c", ENTRY, *case.args] if case.signal is not None else ["-m", "drake_push.cli",
                                                                          *case.args]  # fmt: skip
    child = subprocess.Popen(
        [sys.executable, *command],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True,
        cwd=case.cwd, preexec_fn=_as_at_a_terminal,
    )  # fmt: skip
    lines: list[bytes] = []
    seen = threading.Event() if case.signal is not None else None

    def read() -> None:
        for line in child.stderr:
            lines.append(line)
            if seen is not None and case.signal[1].encode() in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    sent = case.signal is None
    status = None
    blowup = False
    peak = 0.0
    try:
        root = psutil.Process(child.pid)
    except psutil.Error:
        root = None
    while True:
        now = time.perf_counter() - started
        if child.poll() is not None:
            status = child.returncode
            break
        if not sent and seen.is_set():
            time.sleep(case.signal[2])
            try:
                child.send_signal(case.signal[0])
            except ProcessLookupError:
                pass
            sent = True
        if root is not None:
            try:
                peak = max(peak, _resident_mb([root, *root.children(recursive=True)]))
            except psutil.Error:
                pass
        if peak > BLOWUP_MB:
            blowup = True
        if blowup or now > timeout:
            try:
                os.killpg(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            child.wait()
            break
        time.sleep(0.05)
    reader.join(timeout=10)
    text = b"".join(lines).decode(errors="replace")
    left = _session(child.pid)
    waited = time.perf_counter()
    while left and time.perf_counter() - waited < ORPHAN_GRACE_S:
        time.sleep(0.1)
        left = _session(child.pid)
    for process in left:  # counted, then ended: the next case starts clean
        try:
            process.kill()
        except psutil.Error:
            pass
    scratch = len(list(case.scratch.iterdir())) if case.scratch is not None else 0
    loss = ""
    if case.check is not None and status is not None:
        try:
            loss = case.check(status, text)
        except Exception as error:  # noqa: BLE001 - the check itself failing is a finding
            loss = f"the check failed: {type(error).__name__}: {error}"
    out_lines = text.strip().splitlines()
    return Outcome(case, status, time.perf_counter() - started, exception_class(text),
                   out_lines[-1] if out_lines else "", loss, peak, blowup, len(left),
                   scratch)  # fmt: skip


def fuzz(cases: int, seed: int, kinds: list[str] | None = None, max_pushes: int = 2,
         budget_s: float | None = None, timeouts: dict[str, float] | None = None,
         progress=None, jobs: int = 1, only: set[int] | None = None) -> Summary:  # fmt: skip
    """Runs ``cases`` cases (fewer if ``budget_s`` runs out: no case starts
    after it) drawn from ``seed``; the same seed gives the same cases.
    ``jobs`` cases run at once (each is drawn before any runs, in order)."""
    from concurrent.futures import ThreadPoolExecutor

    kinds = list(kinds or KINDS)
    limits = {**TIMEOUTS, **(timeouts or {})}
    rng = np.random.default_rng(seed)
    started = time.perf_counter()
    outcomes = []
    with tempfile.TemporaryDirectory(prefix="fuzz-cli-") as scratch:
        folder = Path(scratch)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               "DRAKE_PUSH_CACHE_DIR": str(folder / "cache")}  # fmt: skip
        rules = base_rule_file(folder).read_bytes()
        made = [make_case(rng, number, kinds, folder, rules, max_pushes) for number in range(cases)]
        if only is not None:  # drawn all the same: the rest of the draw is as in the full run
            made = [case for case in made if case.number in only]

        def one(case: Case) -> Outcome | None:
            if budget_s is not None and time.perf_counter() - started > budget_s:
                return None
            outcome = run_case(case, limits[case.kind], env)
            if progress is not None:
                progress(outcome)
            return outcome

        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            outcomes = [o for o in pool.map(one, made) if o is not None]
    return Summary(outcomes, time.perf_counter() - started)


def report(summary: Summary, seed: int, show: int) -> str:
    lines = [f"{len(summary.outcomes)} cases (seed {seed}) in {summary.seconds:.0f} s"]
    lines.append(f"exit codes: {summary.exit_codes()}")
    odd_exits = sum(1 for o in summary.failures if o.status is not None
                    and not o.error and o.status not in o.accepted)  # fmt: skip
    lines.append(f"tracebacks: {summary.tracebacks}, hangs: {summary.hangs}, "
                 f"memory blow-ups: {summary.blowups}, data loss: {summary.data_loss}, "
                 f"orphans: {summary.orphans}, scratch left: {summary.scratch_left}, "
                 f"other failing exits: {odd_exits}")  # fmt: skip
    if summary.outcomes:
        peak = max(summary.outcomes, key=lambda o: o.peak_mb)
        lines.append(f"largest memory of a case: {peak.peak_mb:.0f} MiB (case {peak.case.number}, "
                     f"{peak.case.kind}); longest case: "
                     f"{max(o.seconds for o in summary.outcomes):.1f} s")  # fmt: skip
    for kind in KINDS:
        mine = [o for o in summary.outcomes if o.case.kind == kind]
        if mine:
            codes = collections.Counter("hang" if o.status is None else o.status for o in mine)
            bad = sum(o.failed for o in mine)
            lines.append(f"  {kind:9s} {len(mine):4d} cases, {bad:3d} failing; exits "
                         f"{dict(sorted(codes.items(), key=str))}")  # fmt: skip
    for name, outcomes in summary.by_class().items():
        lines.append(f"{name}: {len(outcomes)}")
        for o in outcomes[:show]:
            lines.append(f"    case {o.case.number} ({o.case.mutation}): "
                         f"drake-push {' '.join(o.case.args)}")  # fmt: skip
            lines.append(f"      {(o.loss or o.last_line)[:200]}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=13)
    parser.add_argument(
        "--kinds", default=",".join(KINDS), help="comma-separated, of " + ",".join(KINDS)
    )
    parser.add_argument("--max-pushes", type=int, default=2)
    parser.add_argument("--budget", type=float, help="start no case after this many seconds")
    parser.add_argument("--show", type=int, default=2, help="cases shown per failure class")
    parser.add_argument("--verbose", action="store_true", help="a line per case")
    parser.add_argument("--jobs", type=int, default=1, help="cases run at once")
    parser.add_argument("--only", help="comma-separated case numbers: run only those (as drawn "
                        "by the same --cases, --seed and --kinds)")  # fmt: skip
    args = parser.parse_args(argv)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        parser.error(f"unknown kind {unknown[0]!r}")

    def progress(o: Outcome) -> None:
        if args.verbose or o.failed:
            status = "hang" if o.status is None else o.status
            print(f"[{o.case.number}] {o.case.kind} {status} {o.error} {o.seconds:.1f}s "
                  f"{o.case.mutation}" + (f" LOSS {o.loss}" if o.loss else "")
                  + (f" orphans {o.orphans}" if o.orphans else "")
                  + (f" scratch {o.scratch}" if o.scratch else ""), file=sys.stderr,
                  flush=True)  # fmt: skip

    only = {int(n) for n in args.only.split(",")} if args.only else None
    summary = fuzz(args.cases, args.seed, kinds, args.max_pushes, args.budget, progress=progress,
                   jobs=args.jobs, only=only)
    print(report(summary, args.seed, args.show))
    return 1 if summary.failures else 0


if __name__ == "__main__":
    sys.exit(main())
