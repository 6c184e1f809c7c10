"""An install that is not the clone: a wheel built from this tree,
installed into a folder of its own (``pip install --target``), finds its
built-in scenarios by name from another folder.

Nothing here touches the environment's own install: the wheel and the
folder it is installed into are temporary, and only ``PYTHONPATH`` points
at them. The wheel is built as ``pip install .`` would build it (about
5 s), so this is the slowest of the quick checks' neighbours and is not
one of them.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from drake_push import catalogue

from .conftest import ROOT


def _can_build_without_isolation() -> bool:
    """Whether this environment's setuptools builds wheels itself (70.1 and
    later, or with the ``wheel`` package); otherwise pip fetches the
    build-system's requirements into an isolated environment."""
    if importlib.util.find_spec("wheel") is not None:
        return True
    from importlib import metadata

    major, minor = (int(p) for p in metadata.version("setuptools").split(".")[:2])
    return (major, minor) >= (70, 1)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The folder a wheel of this tree was installed into."""
    folder = tmp_path_factory.mktemp("wheel")
    # Built from a copy: setuptools writes build/ and *.egg-info beside the source.
    source = folder / "source"
    shutil.copytree(ROOT, source, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", "__pycache__", "build", "*.egg-info", ".pytest_cache", "docs", "notebooks"))  # fmt: skip
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(folder)]
    if _can_build_without_isolation():
        build.append("--no-build-isolation")
    done = subprocess.run([*build, str(source)], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    (wheel,) = folder.glob("drake_push-*.whl")
    target = folder / "site"
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--quiet", "--target", str(target),
         str(wheel)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    return target


def drake_push(installed: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess:
    """The installed console script, run in ``cwd`` with only the install
    on ``PYTHONPATH``. The planner's compiled kernels are shared with the
    clone's (same source, same key), so the test does not build them again."""
    env = {**os.environ, "PYTHONPATH": str(installed)}
    env["DRAKE_PUSH_KERNEL_DIR"] = str(ROOT / "drake_push" / "planning" / "__pycache__")
    script = installed / "bin" / "drake-push"
    return subprocess.run(
        [sys.executable, str(script), *args], cwd=cwd, env=env, capture_output=True, text=True
    )


def test_the_wheel_holds_every_built_in_scenario(installed):
    (wheel,) = installed.parent.glob("drake_push-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        packaged = {n for n in archive.namelist() if n.startswith("drake_push/scenarios/")}
    expected = {f"drake_push/scenarios/{name}.yaml" for name in catalogue.builtin_names()}
    assert expected <= packaged
    assert "drake_push/scenarios/suite/index.json" in packaged
    assert not (installed / "drake_push" / "scenarios").is_symlink()


def test_the_installed_command_lists_and_plans_the_built_ins_from_another_folder(
    installed, tmp_path
):
    listing = drake_push(installed, tmp_path, "scenarios")
    assert listing.returncode == 0, listing.stderr
    assert f"in {installed / 'drake_push' / 'scenarios'} " in listing.stdout
    assert "  changing/door_opens " in listing.stdout and "  peg_in_hole " in listing.stdout

    version = drake_push(installed, tmp_path, "--version")
    assert version.returncode == 0, version.stderr
    assert version.stdout.startswith(f"drake-push 0.1.0 from {installed / 'drake_push'} ")

    for name, printed in (("l_shape_free_a", "l_shape_free_a: path found: "),
                          ("changing/door_opens", "door_opens: path found: ")):  # fmt: skip
        plan = drake_push(installed, tmp_path, "plan", name, "--quiet")
        assert plan.returncode == 0, plan.stderr
        assert plan.stdout.startswith(printed)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written where it ran

    typo = drake_push(installed, tmp_path, "plan", "peg_in_hol")
    assert typo.returncode == 2 and "did you mean peg_in_hole" in typo.stderr
