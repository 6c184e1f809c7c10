"""Push actions, the forward table and the free-space controllers
(hand-coded, geometric, learned), with a quasi-static rollout to compare them.

Pure numpy; imports no pydrake.
"""

from __future__ import annotations

import importlib

#: Where each name lives: imported on first use (PEP 562), so that importing
#: one submodule (say ``supports``) does not import the others and numba.
_WHERE = {
    "Action": "drake_push.control.actions",
    "ActionSet": "drake_push.control.actions",
    "ForwardTable": "drake_push.control.actions",
    "build_forward_table": "drake_push.control.actions",
    "generate_actions": "drake_push.control.actions",
    "Controller": "drake_push.control.controllers",
    "GeometricController": "drake_push.control.controllers",
    "HandCodedController": "drake_push.control.controllers",
    "LearnedController": "drake_push.control.controllers",
    "segment_progress": "drake_push.control.controllers",
    "wanted_motion": "drake_push.control.controllers",
    "NO_NOISE": "drake_push.control.rollout",
    "Noise": "drake_push.control.rollout",
    "Rollout": "drake_push.control.rollout",
    "rollout": "drake_push.control.rollout",
}


__all__ = [
    "NO_NOISE",
    "Action",
    "ActionSet",
    "Controller",
    "ForwardTable",
    "GeometricController",
    "HandCodedController",
    "LearnedController",
    "Noise",
    "Rollout",
    "build_forward_table",
    "generate_actions",
    "rollout",
    "segment_progress",
    "wanted_motion",
]


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
