"""Quasi-static pushing mechanics: pressure distributions, the minimum-power
motion of a pushed part, Mason's voting rule and finite pushes with a round
pusher.

Pure numpy (with numba-compiled kernels); imports no pydrake.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import sys
from pathlib import Path

#: Where each name lives: imported on first use (PEP 562), so that importing
#: one submodule (say ``supports``) does not import the others and numba.
_WHERE = {
    "CCW": "drake_push.mechanics.mason",
    "CW": "drake_push.mechanics.mason",
    "UNDETERMINED": "drake_push.mechanics.mason",
    "rotation_sense": "drake_push.mechanics.mason",
    "PUSHER_RADIUS": "drake_push.mechanics.pusher",
    "PushTrail": "drake_push.mechanics.push",
    "push_displacements": "drake_push.mechanics.push",
    "pusher_start": "drake_push.mechanics.pusher",
    "simulate_push": "drake_push.mechanics.push",
    "quasistatic_twist": "drake_push.mechanics.quasistatic",
    "solve_quasistatic": "drake_push.mechanics.quasistatic",
    "SupportDistribution": "drake_push.mechanics.supports",
    "sample_three_point_supports": "drake_push.mechanics.supports",
    "uniform_supports": "drake_push.mechanics.supports",
}


__all__ = [
    "CCW",
    "CW",
    "PUSHER_RADIUS",
    "PushTrail",
    "UNDETERMINED",
    "push_displacements",
    "pusher_start",
    "rotation_sense",
    "simulate_push",
    "SupportDistribution",
    "quasistatic_twist",
    "sample_three_point_supports",
    "solve_quasistatic",
    "uniform_supports",
]


def compiled_on_disk() -> bool:
    """Whether numba's cache holds the compiled pushes (a forward table's
    batch and one push's course), newer than their source, without
    importing numba: if not, the first push compiled in this install takes
    about 10-20 s (``push.compile_now``). Looked for where numba keeps it:
    ``NUMBA_CACHE_DIR`` if set, else beside the source, else its user-wide
    cache (``~/.cache/numba``)."""
    source = Path(__file__).resolve().parent / "push.py"
    folder = source.parent
    subpath = f"{folder.name}_{hashlib.sha1(str(folder).encode()).hexdigest()}"
    if os.environ.get("NUMBA_CACHE_DIR"):
        places = [Path(os.environ["NUMBA_CACHE_DIR"]) / subpath]
    else:
        home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        places = [folder / "__pycache__", home / "numba" / subpath]
    tag = f"py{sys.version_info[0]}{sys.version_info[1]}"
    try:
        changed = source.stat().st_mtime
    except OSError:
        return False
    for place in places:
        fresh = [
            any(index.stat().st_mtime >= changed for index in place.glob(f"push.{name}-*.{tag}.nbi"))
            for name in ("_push_batch", "_run_push")
        ]
        if all(fresh):
            return True
    return False


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
