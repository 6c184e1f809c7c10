"""Start-up time of ``drake-push plan`` (issue 10, "a fast start").

Runs ``python -m drake_push.cli plan SCENARIO --quiet`` as a new process N
times with ``PYTHONPATH`` set to this tree, and prints the median (and the
fastest and slowest) wall time. With ``--baseline DIR`` (a checkout of
another commit, e.g. ``git worktree add /tmp/base9415 9415d43``) it runs the
same with ``PYTHONPATH=DIR``, alternating the two sides so that the load of
a shared machine falls on both alike, and prints the ratio.

Also timed: the imports that ``drake-push run`` makes before its simulation
starts (``drake_push.cli`` and ``drake_push.sim.episode``), the same with the
planner's compiled code made ready (``warm_up``: the baseline loads numba's
JIT cache of the search and raster there), and, with
``--script``, the ``drake-push`` console script on ``PATH`` (whichever tree
it was installed from, with whatever wrapper starts it, e.g. a pyenv shim).

Every side is run once untimed first, so numba's cache (the baseline) or
the kernels compiled ahead of time (this tree) are built before timing.

    python benchmarks/bench_startup.py --baseline /tmp/base9415 -n 15

With ``--first-run``, the first ``drake-push run`` of a fresh clone instead:
each repetition clones the tree's commit (and the baseline's) into a new
folder, with a new ``XDG_CACHE_HOME`` (no forward tables, no kernels) and
bytecode writing on, as a new user's first run has, runs ``run SCENARIO
--html --json`` in it and then again (warm), timestamping every line the run
prints. The one-time work is the first run's wall time less the warm
run's (and its CPU time, with the second process's, less the warm run's:
what a loaded machine cannot hide); also shown, when each run's first push
line came. The sides alternate, so a loaded machine loads both alike.

    python benchmarks/bench_startup.py --first-run --baseline-commit 8c45f01 -n 3
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent.parent


def _env(tree: Path, write_bytecode: bool) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    if write_bytecode:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _time(command: list[str], env: dict, cwd: Path) -> tuple[float, float]:
    """Wall time and CPU time (user + system, of the process and its
    children) of one run of ``command``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True)
    elapsed = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(command)} failed ({done.returncode}):\n{done.stderr}")
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return elapsed, cpu


def _check_tree(tree: Path, env: dict) -> None:
    where = subprocess.run(
        [sys.executable, "-c", "import drake_push; print(drake_push.__file__)"],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if not Path(where).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"PYTHONPATH={tree} imports drake_push from {where}, not that tree")


def _timestamped(command: list[str], env: dict, cwd: Path) -> tuple[float, float, list[str]]:
    """Wall time and CPU time (user + system, with its children) of
    ``command``, and its output lines, each led by the seconds since it
    started."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    child = subprocess.Popen(
        command, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines = [f"{time.perf_counter() - started:6.1f} s  {line.rstrip()}" for line in child.stdout]
    if child.wait() not in (0, 1):
        raise SystemExit(f"{' '.join(command)} failed:\n" + "\n".join(lines))
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu, lines


def _first_push(lines: list[str]) -> float:
    """When the run's first push line came (its progress says every few
    pushes where the part is), in seconds from the start."""
    for line in lines:
        if re.search(r"\] push \d+, t = ", line):
            return float(line.split()[0])
    return float("nan")


def _first_run(commit: str, scenario: str, scratch: Path) -> dict:
    """A fresh clone of ``commit``'s first ``run`` and a warm repeat."""
    tree = scratch / "clone"
    subprocess.run(["git", "clone", "--quiet", str(HERE), str(tree)], check=True)
    subprocess.run(["git", "-C", str(tree), "checkout", "--quiet", commit], check=True)
    env = _env(tree, write_bytecode=True)
    env["XDG_CACHE_HOME"] = str(scratch / "cache")
    for variable in ("DRAKE_PUSH_CACHE_DIR", "DRAKE_PUSH_KERNEL_DIR", "DRAKE_PUSH_KERNELS",
                     "NUMBA_CACHE_DIR"):  # fmt: skip
        env.pop(variable, None)
    _check_tree(tree, env)
    command = [sys.executable, "-m", "drake_push.entry", "run", scenario,
               "--html", str(scratch / "run.html"), "--json", str(scratch / "run.json")]  # fmt: skip
    first, first_cpu, lines = _timestamped(command, env, tree)
    warm, warm_cpu, warm_lines = _timestamped(command, env, tree)
    return {
        "first": first, "warm": warm, "first_cpu": first_cpu, "warm_cpu": warm_cpu,
        "first_push": _first_push(lines), "warm_first_push": _first_push(warm_lines),
        "lines": lines,
    }  # fmt: skip


def first_run_main(args) -> int:
    import tempfile

    sides = {"this tree": args.commit, "baseline": args.baseline_commit}
    sides = {
        name: subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", commit],
                             capture_output=True, text=True, check=True).stdout.strip()
        for name, commit in sides.items() if commit
    }  # fmt: skip
    results: dict[str, list[dict]] = {name: [] for name in sides}
    for repetition in range(args.n):
        for name, commit in sides.items():
            load = os.getloadavg()[0]
            with tempfile.TemporaryDirectory(prefix="first-run-") as scratch:
                r = _first_run(commit, args.scenario, Path(scratch))
            results[name].append(r)
            print(f"{name} ({commit}) #{repetition + 1}: first run {r['first']:.1f} s "
                  f"(first push line at {r['first_push']:.1f} s), warm {r['warm']:.1f} s "
                  f"(at {r['warm_first_push']:.1f} s), one-time {r['first'] - r['warm']:.1f} s "
                  f"wall, {r['first_cpu'] - r['warm_cpu']:.1f} s CPU; load {load:.2f} before, "
                  f"{os.getloadavg()[0]:.2f} after", flush=True)  # fmt: skip
    for name, runs in results.items():
        print(f"\n{name}'s first first run, as it printed:")
        print("\n".join(f"  {line}" for line in runs[0]["lines"]))
    print(f"\n{args.n} fresh clones a side, alternating; {os.cpu_count()} cores")
    print(f"{'side':10s} {'first s':>8s} {'warm s':>7s} {'one-time s':>10s} "
          f"{'1st push s':>10s} {'warm 1st push s':>15s} {'before 1st push s':>17s} "
          f"{'one-time CPU s':>14s} (medians)")  # fmt: skip

    def median(runs, f):
        return statistics.median(f(r) for r in runs)

    for name, runs in results.items():
        print(f"{name:10s} {median(runs, lambda r: r['first']):8.1f} "
              f"{median(runs, lambda r: r['warm']):7.1f} "
              f"{median(runs, lambda r: r['first'] - r['warm']):10.1f} "
              f"{median(runs, lambda r: r['first_push']):10.1f} "
              f"{median(runs, lambda r: r['warm_first_push']):15.1f} "
              f"{median(runs, lambda r: r['first_push'] - r['warm_first_push']):17.1f} "
              f"{median(runs, lambda r: r['first_cpu'] - r['warm_cpu']):14.1f}")  # fmt: skip
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--first-run", action="store_true", help="time a fresh clone's first run")
    parser.add_argument("--commit", default="HEAD", help="--first-run: this side's commit")
    parser.add_argument("--baseline-commit", help="--first-run: the other side's commit")
    parser.add_argument("--scenario", default="l_shape_free_a")
    parser.add_argument("-n", type=int, default=15, help="processes per measurement")
    parser.add_argument("--baseline", type=Path, help="a checkout of another commit")
    parser.add_argument("--script", action="store_true", help="also time drake-push on PATH")
    parser.add_argument(
        "--write-bytecode",
        action="store_true",
        help="let the children write .pyc files (unset PYTHONDONTWRITEBYTECODE)",
    )
    args = parser.parse_args(argv)
    if args.first_run:
        return first_run_main(args)

    sides = {"this tree": HERE}
    if args.baseline is not None:
        sides["baseline"] = args.baseline.resolve()
    envs = {name: _env(tree, args.write_bytecode) for name, tree in sides.items()}
    for name, tree in sides.items():
        _check_tree(tree, envs[name])

    def plan_cmd(tree: Path) -> list[str]:
        scenario = tree / "scenarios" / f"{args.scenario}.yaml"
        return [sys.executable, "-m", "drake_push.cli", "plan", str(scenario), "--quiet"]

    run_imports = [sys.executable, "-c", "import drake_push.cli, drake_push.sim.episode"]
    run_ready = [
        sys.executable,
        "-c",
        "import drake_push.cli, drake_push.sim.episode\n"
        "from drake_push.planning.planner import warm_up\n"
        "warm_up()",
    ]
    rows: list[tuple[str, str, list[str]]] = []
    for name, tree in sides.items():
        rows.append(("plan", name, plan_cmd(tree)))
    for name in sides:
        rows.append(("run imports", name, run_imports))
    for name in sides:
        rows.append(("run imports + planner", name, run_ready))
    if args.script:
        script = shutil.which("drake-push")
        if script is None:
            raise SystemExit("--script: no drake-push on PATH")
        rows.append(
            ("drake-push plan (PATH)", "installed", [script, "plan", args.scenario, "--quiet"])
        )

    def env_of(side: str) -> dict:
        return envs.get(side, {**os.environ})

    for _, side, command in rows:  # warm: build caches, load pages
        _time(command, env_of(side), sides.get(side, HERE))
    times: dict[int, list[tuple[float, float]]] = {i: [] for i in range(len(rows))}
    for _ in range(args.n):
        for i, (_, side, command) in enumerate(rows):
            times[i].append(_time(command, env_of(side), sides.get(side, HERE)))

    bytecode = (
        "unset" if args.write_bytecode else os.environ.get("PYTHONDONTWRITEBYTECODE", "unset")
    )
    print(
        f"{args.n} processes each, alternating; {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.2f}; PYTHONDONTWRITEBYTECODE={bytecode}"
    )
    print(
        f"{'what':26s} {'side':10s} {'wall median s':>13s} {'min s':>7s} {'max s':>7s} "
        f"{'cpu median s':>12s}"
    )
    medians: dict[tuple[str, str], tuple[float, float]] = {}
    for i, (what, side, _) in enumerate(rows):
        wall = [w for w, _ in times[i]]
        cpu = [c for _, c in times[i]]
        medians[what, side] = statistics.median(wall), statistics.median(cpu)
        print(
            f"{what:26s} {side:10s} {statistics.median(wall):13.3f} {min(wall):7.3f} "
            f"{max(wall):7.3f} {statistics.median(cpu):12.3f}"
        )
    if args.baseline is not None:
        for what in ("plan", "run imports", "run imports + planner"):
            (wb, cb), (wt, ct) = medians[what, "baseline"], medians[what, "this tree"]
            print(f"{what}: baseline / this tree = {wb / wt:.2f}x wall, {cb / ct:.2f}x cpu")
    return 0


if __name__ == "__main__":
    sys.exit(main())
