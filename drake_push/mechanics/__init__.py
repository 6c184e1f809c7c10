"""Quasi-static pushing mechanics: pressure distributions, the minimum-power
motion of a pushed part, Mason's voting rule and finite pushes with a round
pusher.

Pure numpy (with numba-compiled kernels); imports no pydrake.
"""

from drake_push.mechanics.mason import CCW, CW, UNDETERMINED, rotation_sense
from drake_push.mechanics.push import (
    PUSHER_RADIUS,
    PushTrail,
    push_displacements,
    pusher_start,
    simulate_push,
)
from drake_push.mechanics.quasistatic import quasistatic_twist, solve_quasistatic
from drake_push.mechanics.supports import (
    SupportDistribution,
    sample_three_point_supports,
    uniform_supports,
)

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
