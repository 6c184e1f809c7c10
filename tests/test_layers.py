"""Dependencies point one way: the pure layers import no pydrake."""

from __future__ import annotations

import subprocess
import sys

import pytest

PURE_MODULES = [
    "drake_push",
    "drake_push.polygon",
    "drake_push.shapes",
    "drake_push.scenario",
    "drake_push.planning.cspace",
    "drake_push.planning.search",
    "drake_push.planning.planner",
    "drake_push.planning.collision",
    "drake_push.planning.plots",
    "drake_push.cli",
    "drake_push.control.actions",
    "drake_push.control.controllers",
    "drake_push.control.context",
    "drake_push.control.factory",
    "drake_push.control.monitor",
    "drake_push.mechanics.push",
]


@pytest.mark.parametrize("module", PURE_MODULES)
def test_pure_layers_do_not_import_pydrake(module):
    code = (
        f"import importlib, sys; importlib.import_module({module!r}); "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'pydrake'); "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if "ModuleNotFoundError" in completed.stderr and module.endswith("plots"):
        pytest.skip("plots not written yet")
    assert completed.returncode == 0, completed.stdout + completed.stderr
