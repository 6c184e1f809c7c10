"""Controllers by name, as the command line and the Drake systems ask for them.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import sys
from pathlib import Path

import numpy as np

from drake_push.control.actions import ForwardTable, build_forward_table, generate_actions
from drake_push.control.controllers import (
    Controller,
    GeometricController,
    HandCodedController,
    LearnedController,
)
from drake_push.mechanics.pusher import PUSHER_RADIUS
from drake_push.mechanics.supports import sample_three_point_supports
from drake_push.polygon import Polygon
from drake_push.registry import (
    CONTEXT_CONTROLLER,
    CONTROLLER_NAMES,
    FREE_SPACE_CONTROLLERS,
    check_controller,
)

# The controllers' names (FREE_SPACE_CONTROLLERS, CONTEXT_CONTROLLER, and
# CONTROLLER_NAMES: all of them) and the one check of a name live in
# drake_push.registry, which the command line reads without importing this
# layer; they are this module's too.
__all__ = [
    "CONTEXT_CONTROLLER",
    "CONTROLLER_NAMES",
    "FREE_SPACE_CONTROLLERS",
    "PAPER_DIRECTIONS",
    "PAPER_MAX_ANGLE",
    "PAPER_POINTS_PER_EDGE",
    "PAPER_PUSH_LENGTH",
    "TABLE_DISTRIBUTIONS",
    "check_controller",
    "learned_table",
    "make_controller",
    "table_key",
]

#: Pressure distributions the learned controller's forward table averages
#: over (the paper's model of the part's unknown support).
TABLE_DISTRIBUTIONS = 100

#: The paper's action parameters, the learned controller's defaults: points
#: per edge ``k``, push directions ``l`` and push length ``d`` (m).
PAPER_POINTS_PER_EDGE = 4
PAPER_DIRECTIONS = 5
PAPER_PUSH_LENGTH = 0.02
PAPER_MAX_ANGLE = math.radians(60.0)


#: The modules whose code computes a forward table: a table cached on disk
#: is keyed by their text, so a change to the model never reuses an old one.
_TABLE_MODEL_SOURCES = (
    "control/actions.py",
    "mechanics/push.py",
    "mechanics/quasistatic.py",
    "mechanics/supports.py",
    "polygon.py",
)


def table_key(
    polygon: Polygon,
    mu_contact: float,
    pusher_radius: float,
    table_seed: int,
    points_per_edge: int = PAPER_POINTS_PER_EDGE,
    directions: int = PAPER_DIRECTIONS,
    push_length: float = PAPER_PUSH_LENGTH,
    max_angle: float = PAPER_MAX_ANGLE,
) -> str:
    """What a learned table is a pure function of, hashed: the polygon, the
    contact settings, the seed, the action parameters, the number of
    distributions and the text of the code that computes it."""
    digest = hashlib.sha256()
    digest.update(np.asarray(polygon.vertices, dtype=np.float64).tobytes())
    digest.update(np.array([mu_contact, pusher_radius], dtype=np.float64).tobytes())
    digest.update(f"{int(table_seed)}/{TABLE_DISTRIBUTIONS}/{np.__version__}".encode())
    digest.update(f"/actions {int(points_per_edge)}/{int(directions)}".encode())
    digest.update(np.array([push_length, max_angle], dtype=np.float64).tobytes())
    package = Path(__file__).resolve().parent.parent
    for name in _TABLE_MODEL_SOURCES:
        digest.update((package / name).read_bytes())
    return digest.hexdigest()[:24]


def _table_file(key: str) -> Path | None:
    """Where the table of ``key`` is cached (in the user cache beside the
    context rules, :mod:`drake_push.control.rule_cache`), or ``None`` when
    ``DRAKE_PUSH_TABLE_CACHE=0``."""
    if os.environ.get("DRAKE_PUSH_TABLE_CACHE", "1") == "0":
        return None
    from drake_push.control.rule_cache import default_cache_dir

    return default_cache_dir() / "tables" / f"{key}.npz"


@functools.lru_cache(maxsize=16)
def learned_table(
    polygon: Polygon,
    mu_contact: float,
    pusher_radius: float,
    table_seed: int,
    points_per_edge: int = PAPER_POINTS_PER_EDGE,
    directions: int = PAPER_DIRECTIONS,
    push_length: float = PAPER_PUSH_LENGTH,
    max_angle: float = PAPER_MAX_ANGLE,
) -> ForwardTable:
    """The learned controller's forward table (by default the paper's
    k = 4, l = 5, d = 2 cm actions of :func:`generate_actions`, over
    :data:`TABLE_DISTRIBUTIONS` pressure distributions), built once per
    process for each set of arguments: a sweep's episodes share it (tables
    and controllers are immutable). ``points_per_edge``, ``directions`` and
    ``push_length`` are the action set's ``k``, ``l`` and ``d`` (``drake-push
    tune`` measures others).

    It is also kept in the user cache (``<cache>/tables/``, keyed by
    :func:`table_key`), so a new process reads it (milliseconds) rather than
    building it (about half a second, and numba's import and kernels, about
    a second more). A cached file that cannot be read, or does not match the
    action set, is built again and replaced; a cache that cannot be written
    is left alone (``DRAKE_PUSH_TABLE_CACHE=0`` turns it off)."""
    actions = generate_actions(
        polygon,
        points_per_edge=points_per_edge,
        directions=directions,
        max_angle=max_angle,
        push_length=push_length,
        pusher_radius=pusher_radius,
    )
    key = table_key(
        polygon, mu_contact, pusher_radius, table_seed, points_per_edge, directions, push_length,
        max_angle,
    )  # fmt: skip
    path = _table_file(key)
    table = _read_table(path, actions) if path is not None else None
    if table is None:
        supports = sample_three_point_supports(
            polygon, TABLE_DISTRIBUTIONS, np.random.default_rng(table_seed)
        )
        table = build_forward_table(polygon, actions, supports, mu_contact, pusher_radius)
        if path is not None:
            _write_table(path, table)
    for array in (table.samples, table.actions.points, table.actions.vectors):
        array.setflags(write=False)  # shared by every caller
    return table


def _read_table(path: Path, actions) -> ForwardTable | None:
    if not path.is_file():
        return None
    try:
        table = ForwardTable.load(path)
    except Exception:  # a damaged file of the cache's: built again
        return None
    same = (
        table.samples.shape == (len(actions), TABLE_DISTRIBUTIONS, 3)
        and np.isfinite(table.samples).all()
        and np.array_equal(table.actions.points, actions.points)
        and np.array_equal(table.actions.vectors, actions.vectors)
    )
    return table if same else None


def _write_table(path: Path, table: ForwardTable) -> None:
    from drake_push.files import write_atomically

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, lambda target: table.save(target))
    except OSError as error:  # a read-only or full cache costs only the rebuild
        print(f"drake-push: warning: could not cache the forward table: {error}", file=sys.stderr)


def make_controller(
    name: str,
    polygon: Polygon,
    mu_contact: float = 0.3,
    pusher_radius: float = PUSHER_RADIUS,
    table_seed: int = 0,
    points_per_edge: int = PAPER_POINTS_PER_EDGE,
    directions: int = PAPER_DIRECTIONS,
    push_length: float = PAPER_PUSH_LENGTH,
    max_angle: float = PAPER_MAX_ANGLE,
) -> Controller:
    """A free-space controller for ``polygon``.

    Args:
        name: one of :data:`FREE_SPACE_CONTROLLERS`.
        polygon: the part, in its own frame.
        mu_contact: the pusher-part friction the controller's model assumes.
        pusher_radius: the pusher's radius.
        table_seed: seeds the pressure distributions of the learned
            controller's forward table (the controller is learnt once, not
            per episode, so it does not depend on the episode's seed).
        points_per_edge, directions, push_length, max_angle: the learned
            controller's action set (``k``, ``l``, ``d`` and the directions'
            spread; default the paper's 4, 5, 2 cm and 60 degrees: a
            scenario's ``actions``); the other controllers ignore them.

    Raises:
        ValueError: for an unknown name (naming the known ones).
    """
    check_controller(name, FREE_SPACE_CONTROLLERS)
    if name == "learned":
        return LearnedController.from_table(
            polygon,
            learned_table(
                polygon,
                float(mu_contact),
                float(pusher_radius),
                int(table_seed),
                int(points_per_edge),
                int(directions),
                float(push_length),
                float(max_angle),
            ),
        )
    kind = {"handcoded": HandCodedController, "geometric": GeometricController}[name]
    return kind(polygon, mu_contact=mu_contact, pusher_radius=pusher_radius)
