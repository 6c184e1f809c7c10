"""Quasi-static pushing mechanics: pressure distributions, the minimum-power
motion of a pushed part, Mason's voting rule and finite pushes with a round
pusher.

Pure numpy (with numba-compiled kernels); imports no pydrake.
"""

from __future__ import annotations

import importlib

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


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
