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
  or fine ones (exit 0).

A traceback is any stderr containing ``Traceback``; a hang is a case over
its time limit (its process group is killed). The summary counts the exit
codes, tracebacks (by exception class) and hangs, per kind, and prints the
first few cases of each failure class with the command to reproduce them.

    python benchmarks/fuzz_cli.py --cases 1000 --seed 13
    python benchmarks/fuzz_cli.py --cases 50 --kinds plan,rules --show 3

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
import zipfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.yaml"))
#: How often each kind is drawn.
KINDS = {"plan": 0.35, "run": 0.2, "rules": 0.2, "run-rules": 0.1, "outputs": 0.15}
#: Time limits (s): over it, a case is a hang. A run builds a Drake world
#: (seconds on an idle machine, tens under load) before its two pushes.
TIMEOUTS = {"plan": 60.0, "run": 240.0, "rules": 60.0, "run-rules": 240.0, "outputs": 60.0}
#: The exit codes a case may end with (0, 1, 2: see ``drake-push --help``).
ACCEPTED = {0, 1, 2}
#: The task ``run --rules`` runs: the rule library is made for its part.
RULES_TASK = "peg_in_hole"


@dataclasses.dataclass
class Case:
    number: int
    kind: str
    mutation: str
    args: list[str]


@dataclasses.dataclass
class Outcome:
    case: Case
    status: int | None  # None: a hang
    seconds: float
    error: str  # the exception class of a traceback, or ""
    last_line: str

    @property
    def failed(self) -> bool:
        return self.status is None or bool(self.error) or self.status not in ACCEPTED


@dataclasses.dataclass
class Summary:
    outcomes: list[Outcome]
    seconds: float

    @property
    def tracebacks(self) -> int:
        return sum(bool(o.error) for o in self.outcomes)

    @property
    def hangs(self) -> int:
        return sum(o.status is None for o in self.outcomes)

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
            what = "hang" if o.status is None else o.error or f"exit {o.status}"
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
        archive.writestr("header.npy", b"not an array")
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


# --- running ------------------------------------------------------------------------------


def make_case(rng: np.random.Generator, number: int, kinds: list[str], folder: Path,
              rules: bytes, max_pushes: int) -> Case:  # fmt: skip
    weights = np.array([KINDS[k] for k in kinds])
    kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
    case_folder = folder / f"case{number:05d}"
    case_folder.mkdir()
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


def run_case(case: Case, timeout: float, env: dict[str, str]) -> Outcome:
    started = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-m", "drake_push.cli", *case.args],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, start_new_session=True,
    )  # fmt: skip
    try:
        _, err = child.communicate(timeout=timeout)
        status = child.returncode
    except subprocess.TimeoutExpired:
        os.killpg(child.pid, signal.SIGKILL)
        _, err = child.communicate()
        status = None
    text = err.decode(errors="replace")
    lines = text.strip().splitlines()
    return Outcome(case, status, time.perf_counter() - started, exception_class(text),
                   lines[-1] if lines else "")  # fmt: skip


def fuzz(cases: int, seed: int, kinds: list[str] | None = None, max_pushes: int = 2,
         budget_s: float | None = None, timeouts: dict[str, float] | None = None,
         progress=None) -> Summary:  # fmt: skip
    """Runs ``cases`` cases (fewer if ``budget_s`` runs out: no case starts
    after it) drawn from ``seed``; the same seed gives the same cases."""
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
        for number in range(cases):
            if budget_s is not None and time.perf_counter() - started > budget_s:
                break
            case = make_case(rng, number, kinds, folder, rules, max_pushes)
            outcome = run_case(case, limits[case.kind], env)
            outcomes.append(outcome)
            if progress is not None:
                progress(outcome)
    return Summary(outcomes, time.perf_counter() - started)


def report(summary: Summary, seed: int, show: int) -> str:
    lines = [f"{len(summary.outcomes)} cases (seed {seed}) in {summary.seconds:.0f} s"]
    lines.append(f"exit codes: {summary.exit_codes()}")
    lines.append(f"tracebacks: {summary.tracebacks}, hangs: {summary.hangs}, "
                 f"other failing exits: {sum(1 for o in summary.failures if o.status is not None and not o.error)}")  # fmt: skip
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
            lines.append(f"      {o.last_line[:200]}")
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
    args = parser.parse_args(argv)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    unknown = [k for k in kinds if k not in KINDS]
    if unknown:
        parser.error(f"unknown kind {unknown[0]!r}")

    def progress(o: Outcome) -> None:
        if args.verbose or o.failed:
            status = "hang" if o.status is None else o.status
            print(f"[{o.case.number}] {o.case.kind} {status} {o.error} {o.seconds:.1f}s "
                  f"{o.case.mutation}", file=sys.stderr, flush=True)  # fmt: skip

    summary = fuzz(args.cases, args.seed, kinds, args.max_pushes, args.budget, progress=progress)
    print(report(summary, args.seed, args.show))
    return 1 if summary.failures else 0


if __name__ == "__main__":
    sys.exit(main())
