"""Push actions, the forward table and the free-space controllers
(hand-coded, geometric, learned), with a quasi-static rollout to compare them.

Pure numpy; imports no pydrake, and no numba: the compiled mechanics load
when a forward table is built or a rollout is run.
"""

from drake_push.control.actions import (
    Action,
    ActionSet,
    ForwardTable,
    build_forward_table,
    generate_actions,
)
from drake_push.control.controllers import (
    Controller,
    GeometricController,
    HandCodedController,
    LearnedController,
    advance_segment,
    segment_progress,
    wanted_motion,
)
from drake_push.control.rollout import NO_NOISE, Noise, Rollout, rollout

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
    "advance_segment",
    "build_forward_table",
    "generate_actions",
    "rollout",
    "segment_progress",
    "wanted_motion",
]
