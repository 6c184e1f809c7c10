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
"""

from __future__ import annotations

import argparse
import os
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
