"""Controllers by name, as the command line and the Drake systems ask for them.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import functools

import numpy as np

from drake_push.control.actions import ForwardTable, build_forward_table, generate_actions
from drake_push.control.controllers import (
    Controller,
    GeometricController,
    HandCodedController,
    LearnedController,
)
from drake_push.mechanics.push import PUSHER_RADIUS
from drake_push.mechanics.supports import sample_three_point_supports
from drake_push.polygon import Polygon

#: The free-space controllers, by the names the command line takes.
CONTROLLER_NAMES = ("handcoded", "geometric", "learned")

#: Pressure distributions the learned controller's forward table averages
#: over (the paper's model of the part's unknown support).
TABLE_DISTRIBUTIONS = 100


@functools.lru_cache(maxsize=16)
def learned_table(
    polygon: Polygon, mu_contact: float, pusher_radius: float, table_seed: int
) -> ForwardTable:
    """The learned controller's forward table (the paper's k = 4, l = 5,
    d = 2 cm actions over :data:`TABLE_DISTRIBUTIONS` pressure
    distributions), built once per process for each set of arguments: a
    sweep's episodes share it (tables and controllers are immutable)."""
    actions = generate_actions(polygon, pusher_radius=pusher_radius)
    supports = sample_three_point_supports(
        polygon, TABLE_DISTRIBUTIONS, np.random.default_rng(table_seed)
    )
    table = build_forward_table(polygon, actions, supports, mu_contact, pusher_radius)
    for array in (table.samples, table.actions.points, table.actions.vectors):
        array.setflags(write=False)  # shared by every caller
    return table


def make_controller(
    name: str,
    polygon: Polygon,
    mu_contact: float = 0.3,
    pusher_radius: float = PUSHER_RADIUS,
    table_seed: int = 0,
) -> Controller:
    """A free-space controller for ``polygon``.

    Args:
        name: one of :data:`CONTROLLER_NAMES`.
        polygon: the part, in its own frame.
        mu_contact: the pusher-part friction the controller's model assumes.
        pusher_radius: the pusher's radius.
        table_seed: seeds the pressure distributions of the learned
            controller's forward table (the controller is learnt once, not
            per episode, so it does not depend on the episode's seed).

    Raises:
        ValueError: for an unknown name.
    """
    if name == "handcoded":
        return HandCodedController(polygon, mu_contact=mu_contact, pusher_radius=pusher_radius)
    if name == "geometric":
        return GeometricController(polygon, mu_contact=mu_contact, pusher_radius=pusher_radius)
    if name == "learned":
        return LearnedController.from_table(
            polygon,
            learned_table(polygon, float(mu_contact), float(pusher_radius), int(table_seed)),
        )
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")
