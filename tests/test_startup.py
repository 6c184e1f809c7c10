"""A fast start (issue 10): ``drake-push plan`` imports neither pydrake nor
numba nor anything else it does not use, calls the kernels compiled ahead of
time, and plans exactly what the numba JIT functions plan.

Nothing here is timed; ``benchmarks/bench_startup.py`` measures the start.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from drake_push.planning import compiled, search
from drake_push.planning.planner import GridPlanner

from .conftest import ROOT, SCENARIO_FILES

#: Modules that ``plan`` must not import (prefixes).
HEAVY = (
    "pydrake",
    "numba",
    "llvmlite",
    "scipy",
    "matplotlib",
    "mpl_toolkits",
    "drake_push.sim",
    "drake_push.control",
    "drake_push.mechanics",
    "drake_push.planning.kernels",
    "drake_push.planning.plots",
)

#: Plans every built-in scenario and a few other grids and weights, and
#: prints the results without their timings, the kernels' backend and the
#: heavy modules imported.
PLAN_ALL = r"""
import json, sys
from pathlib import Path
from drake_push.cli import main
from drake_push.planning import compiled
from drake_push.planning.planner import plan
from drake_push.scenario import load_scenario

def strip(x):
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items() if not k.endswith("_s")}
    if isinstance(x, list):
        return [strip(v) for v in x]
    return x

files = [Path(f) for f in sys.argv[1:]]
plans = {}
for f in files:
    result, _ = plan(load_scenario(f))
    plans[f.stem] = strip(result.to_dict())
for name, levels, weight in (
    ("gap_turn", ((0.01, 32),), 0.05),
    ("corridor_turns", ((0.005, 64),), None),
    ("peg_in_hole", ((0.02, 16),), 0.0),
):
    f = next(f for f in files if f.stem == name)
    result, _ = plan(load_scenario(f), levels=levels, rotation_weight=weight)
    plans[f"{name} {levels} {weight}"] = strip(result.to_dict())
b = compiled.backend()
print(json.dumps({
    "plans": plans,
    "aot": b.module is not None,
    "reason": b.reason,
    "fallbacks": b.fallbacks,
    "modules": sorted(sys.modules),
}))
"""


def _run(code: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, **(env or {})},
        timeout=600,
    )


def _heavy(modules) -> list[str]:
    return [m for m in modules if m.startswith(HEAVY)]


def _require_aot() -> None:
    b = compiled.backend()
    if b.module is None:
        pytest.skip(f"the kernels are not compiled ahead of time here: {b.reason}")


def test_plan_command_imports_no_pydrake_numba_or_plotting(tmp_path):
    _require_aot()
    out = tmp_path / "plan.json"
    code = (
        "import json, sys\n"
        "from drake_push.cli import main\n"
        "from drake_push.planning import compiled\n"
        "status = main(['plan', 'l_shape_free_a', '--quiet', '--json', sys.argv[1]])\n"
        "b = compiled.backend()\n"
        "print(json.dumps({'status': status, 'aot': b.module is not None,\n"
        "                  'fallbacks': b.fallbacks, 'modules': sorted(sys.modules)}))\n"
    )
    done = _run(code, str(out))
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])
    assert report["status"] == 0
    assert report["aot"] and report["fallbacks"] == 0
    assert _heavy(report["modules"]) == []
    assert json.loads(out.read_text())["feasible"] is True


def test_python_m_cli_plan_imports_nothing_heavy():
    _require_aot()
    code = (
        "import runpy, sys\n"
        "sys.argv = ['drake_push.cli', 'plan', 'corridor_turns', '--quiet']\n"
        "try:\n"
        "    runpy.run_module('drake_push.cli', run_name='__main__')\n"
        "except SystemExit as exit:\n"
        "    print('status', exit.code)\n"
        "print(' '.join(sorted(sys.modules)))\n"
    )
    done = _run(code)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("corridor_turns: path found")
    assert lines[1] == "status 0"
    assert _heavy(lines[2].split()) == []


def test_compiled_kernels_plan_exactly_what_the_jit_plans():
    """Every built-in scenario (and other grids and weights) planned with the
    extension and with the numba JIT functions gives the same results, to
    the last bit: paths, segments, cell paths, expansions, messages."""
    _require_aot()
    files = [str(f) for f in SCENARIO_FILES]
    aot = _run(PLAN_ALL, *files)
    jit = _run(PLAN_ALL, *files, env={"DRAKE_PUSH_KERNELS": "jit"})
    assert aot.returncode == 0, aot.stderr
    assert jit.returncode == 0, jit.stderr
    aot, jit = json.loads(aot.stdout), json.loads(jit.stdout)
    assert aot["aot"] and aot["fallbacks"] == 0
    assert not jit["aot"] and jit["reason"] == "DRAKE_PUSH_KERNELS=jit"
    assert "numba" in jit["modules"] and "numba" not in aot["modules"]
    assert set(aot["plans"]) == set(jit["plans"])
    for name in aot["plans"]:
        assert aot["plans"][name] == jit["plans"][name], name
    assert any(p["feasible"] for p in aot["plans"].values())
    assert any(not p["feasible"] for p in aot["plans"].values())


def _planner(scenario_name: str = "corridor_turns") -> GridPlanner:
    from drake_push.scenario import load_scenario

    return GridPlanner(load_scenario(ROOT / "scenarios" / f"{scenario_name}.yaml"), 0.02, 16)


def test_arguments_the_extension_was_not_built_for_go_to_the_jit():
    """An AOT function reads whatever memory it is given, so arguments are
    checked: a strided, read-only or differently typed array runs the JIT
    function, which gives the answer it always gave."""
    _require_aot()
    p = _planner()
    g = p.grid
    args = (p._free, p._shape, g.x0, g.y0, g.theta0, g.cell_size, g.dtheta)
    rng = np.random.default_rng(3)
    lo = np.array([g.x0, g.y0, -np.pi])
    hi = np.array([g.x0 + g.cell_size * g.shape[0], g.y0 + g.cell_size * g.shape[1], np.pi])
    poses = lo + (hi - lo) * rng.random((60, 3))
    b = compiled.backend()
    jit = search.segment_free.jit()
    for a, c in zip(poses[::2], poses[1::2]):
        expected = jit(*args, a, c)
        before = b.fallbacks
        assert search.segment_free(*args, a, c) == expected
        assert b.fallbacks == before
        strided = np.repeat(c, 2)[::2]  # the same values, not contiguous
        assert search.segment_free(*args, a, strided) == expected
        assert b.fallbacks == before + 1
        frozen = a.copy()
        frozen.flags.writeable = False
        assert search.segment_free(*args, frozen, c) == expected
        assert search.segment_free(*args, a.astype(np.float32), c) == jit(
            *args, a.astype(np.float32), c
        )
        assert b.fallbacks == before + 3
    # Scalars: a Python int where a float is wanted is typed as int by the JIT.
    a, c = poses[0], poses[1]
    assert search.segment_free(p._free, p._shape, 0, *args[3:], a, c) == jit(
        p._free, p._shape, 0, *args[3:], a, c
    )


def test_search_arrays_of_both_index_widths_use_the_extension():
    """Grids under 2**31 cells index with int32, larger ones with int64; the
    extension has both, and both search alike."""
    _require_aot()
    p = _planner()
    g = p.grid
    goal = g.flat(g.cell_of(p.scenario.goal))
    start = g.flat(g.cell_of(p.scenario.start))
    b = compiled.backend()
    before = b.fallbacks
    searches = []
    for index in (np.int32, np.int64):
        s = search.GridSearch(p._free, g.shape, g.cell_size, g.dtheta, 0.05, goal)
        for name in ("parent", "heap", "pos"):
            setattr(s, name, getattr(s, name).astype(index))
        assert s.reach(start)
        searches.append(s)
    assert b.fallbacks == before
    wide, narrow = searches[1], searches[0]
    np.testing.assert_array_equal(wide.path(start), narrow.path(start))
    assert wide.distance[start] == narrow.distance[start]
    assert wide.expansions == narrow.expansions


def test_kernel_constants_agree():
    from drake_push.planning import kernels

    assert (kernels.OPEN, kernels.CLOSED) == (search.OPEN, search.CLOSED)


def test_the_extension_is_keyed_by_the_kernels_source(tmp_path, monkeypatch):
    """Another source of the kernels would get another extension."""
    key = compiled.module_name()
    real = compiled._PACKAGE_DIR
    fake = tmp_path / "planning"
    fake.mkdir()
    (fake / "kernels.py").write_text((real / "kernels.py").read_text() + "\n# changed\n")
    monkeypatch.setattr(compiled, "_PACKAGE_DIR", fake)
    assert compiled.module_name() != key
    (fake / "kernels.py").write_text((real / "kernels.py").read_text())
    assert compiled.module_name() == key


def test_builds_of_other_keys_are_removed_only_when_stale(tmp_path):
    """A process still running another source keeps its build for a while,
    rather than the two rebuilding and removing each other's in turn."""
    suffix = ".cpython-311-x86_64-linux-gnu.so"
    current = tmp_path / f"{compiled._PREFIX}aaaa{suffix}"
    fresh = tmp_path / f"{compiled._PREFIX}bbbb{suffix}"
    stale = tmp_path / f"{compiled._PREFIX}cccc{suffix}"
    other = tmp_path / "unrelated.so"
    for path in (current, fresh, stale, other):
        path.write_bytes(b"")
    old = os.stat(stale).st_mtime - compiled.STALE_AFTER - 60
    os.utime(stale, (old, old))
    os.utime(other, (old, old))
    compiled._remove_stale(tmp_path, f"{compiled._PREFIX}aaaa")
    assert current.exists() and fresh.exists() and other.exists()
    assert not stale.exists()


def test_package_imports_are_lazy():
    """Importing the packages (and one light submodule) imports no numba."""
    code = (
        "import sys\n"
        "import drake_push, drake_push.control, drake_push.mechanics\n"
        "import drake_push.mechanics.supports, drake_push.planning.planner\n"
        "print(' '.join(sorted(sys.modules)))\n"
        "from drake_push.mechanics import simulate_push\n"
        "from drake_push.control import LearnedController\n"
        "print('numba' in sys.modules)\n"
    )
    done = _run(code)
    assert done.returncode == 0, done.stderr
    modules, loaded = done.stdout.splitlines()
    assert [m for m in modules.split() if m.startswith(("numba", "pydrake", "matplotlib"))] == []
    assert loaded == "True"
