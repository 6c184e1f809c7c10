"""Controllers by name, as the command line and the Drake systems ask for them.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
from pathlib import Path

import numpy as np

from drake_push import onetime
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
from drake_push.scenario import ActionSettings

# The controllers' names (FREE_SPACE_CONTROLLERS, CONTEXT_CONTROLLER, and
# CONTROLLER_NAMES: all of them) and the one check of a name live in
# drake_push.registry, which the command line reads without importing this
# layer; they are this module's too.
__all__ = [
    "CONTEXT_CONTROLLER",
    "CONTROLLER_NAMES",
    "FREE_SPACE_CONTROLLERS",
    "PAPER_ACTIONS",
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

#: The paper's action set, the learned controller's default (a scenario's
#: ``actions`` default): points per edge ``k``, push directions ``l`` over
#: +/- 60 degrees, and push length ``d`` (m).
PAPER_ACTIONS = ActionSettings()
PAPER_POINTS_PER_EDGE = PAPER_ACTIONS.points_per_edge
PAPER_DIRECTIONS = PAPER_ACTIONS.directions
PAPER_PUSH_LENGTH = PAPER_ACTIONS.push_length
PAPER_MAX_ANGLE = PAPER_ACTIONS.max_angle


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
    actions: ActionSettings = PAPER_ACTIONS,
) -> str:
    """What a learned table is a pure function of, hashed: the polygon, the
    contact settings, the seed, the action set, the number of
    distributions and the text of the code that computes it."""
    digest = hashlib.sha256()
    digest.update(np.asarray(polygon.vertices, dtype=np.float64).tobytes())
    digest.update(np.array([mu_contact, pusher_radius], dtype=np.float64).tobytes())
    digest.update(f"{int(table_seed)}/{TABLE_DISTRIBUTIONS}/{np.__version__}".encode())
    digest.update(f"/actions {int(actions.points_per_edge)}/{int(actions.directions)}".encode())
    digest.update(np.array([actions.push_length, actions.max_angle], dtype=np.float64).tobytes())
    package = Path(__file__).resolve().parent.parent
    for name in _TABLE_MODEL_SOURCES:
        digest.update((package / name).read_bytes())
    return digest.hexdigest()[:24]


def _table_file(key: str) -> Path | None:
    """Where the table of ``key`` is cached (in the user cache beside the
    context rules, :mod:`drake_push.control.rule_cache`), or ``None`` when
    ``DRAKE_PUSH_TABLE_CACHE=0``, or when the cache's folder is one that
    cannot be used (``~nouser``, a name too long): the table is then built,
    as with no cache, after a one-line warning."""
    if os.environ.get("DRAKE_PUSH_TABLE_CACHE", "1") == "0":
        return None
    from drake_push.control.rule_cache import CacheDirError, default_cache_dir

    try:
        return default_cache_dir() / "tables" / f"{key}.npz"
    except CacheDirError as error:
        _warn_once(f"not caching the forward table: {error}")
        return None


@functools.cache
def _warn_once(message: str) -> None:
    print(f"drake-push: warning: {message}", file=sys.stderr)


#: A cached table's arrays may take at most this many times the bytes its
#: samples should (plus a little for the action set): a 4 MB file of
#: zeros inflates to gigabytes, and is refused before it is read.
TABLE_SIZE_SLACK = 2


@functools.lru_cache(maxsize=16)
def learned_table(
    polygon: Polygon,
    mu_contact: float,
    pusher_radius: float,
    table_seed: int,
    actions: ActionSettings = PAPER_ACTIONS,
) -> ForwardTable:
    """The learned controller's forward table over ``actions`` (by default
    the paper's k = 4, l = 5, d = 2 cm of :func:`generate_actions`; ``drake-push
    tune`` measures others), over :data:`TABLE_DISTRIBUTIONS` pressure
    distributions, built once per process for each set of arguments: a
    sweep's episodes share it (tables and controllers are immutable).

    It is also kept in the user cache (``<cache>/tables/``, keyed by
    :func:`table_key`), so a new process reads it (milliseconds) rather than
    building it (about half a second, and numba's import and kernels, about
    a second more). A cached file that cannot be read, or does not match the
    action set, is built again and replaced; a cache that cannot be written
    is left alone (``DRAKE_PUSH_TABLE_CACHE=0`` turns it off)."""
    action_set = generate_actions(
        polygon,
        points_per_edge=actions.points_per_edge,
        directions=actions.directions,
        max_angle=actions.max_angle,
        push_length=actions.push_length,
        pusher_radius=pusher_radius,
    )
    key = table_key(polygon, mu_contact, pusher_radius, table_seed, actions)
    path = _table_file(key)
    table = _read_table(path, action_set) if path is not None else None
    if table is None:
        onetime.need("mechanics")  # being compiled in another process, maybe
        with onetime.step(*_table_step()):
            supports = sample_three_point_supports(
                polygon, TABLE_DISTRIBUTIONS, np.random.default_rng(table_seed)
            )
            table = build_forward_table(polygon, action_set, supports, mu_contact, pusher_radius)
        if path is not None:
            _write_table(path, table)
    for array in (table.samples, table.actions.points, table.actions.vectors):
        array.setflags(write=False)  # shared by every caller
    return table


def _table_step() -> tuple[str, str]:
    """What building a table is called in the one-time lines, and its cost:
    with the mechanics' compiling when numba's cache does not hold them."""
    from drake_push.mechanics import compiled_on_disk

    what = "building the learned controller's forward table for this part"
    if compiled_on_disk():
        return what, "once per part and action set, about 1 s"
    return (
        f"compiling the pushing mechanics (numba) and {what}",
        "the mechanics once per install, about 10-20 s; the table once per part, about 1 s",
    )


def _read_table(path: Path, actions) -> ForwardTable | None:
    """The cached table at ``path`` if it is the one for ``actions``, else
    ``None`` (missing, damaged, too large for its action set, or not
    readable at all: it is built again)."""
    try:
        if not path.is_file() or not _sized_for(path, len(actions)):
            return None
        table = ForwardTable.load(path)
    except Exception:  # a damaged file of the cache's (or an unusable path): built again
        return None
    same = (
        table.samples.shape == (len(actions), TABLE_DISTRIBUTIONS, 3)
        and np.isfinite(table.samples).all()
        and np.array_equal(table.actions.points, actions.points)
        and np.array_equal(table.actions.vectors, actions.vectors)
    )
    return table if same else None


def _sized_for(path: Path, actions: int) -> bool:
    """Whether the arrays in the archive at ``path`` take no more than
    :data:`TABLE_SIZE_SLACK` times what a table of ``actions`` actions
    holds, read from the archive's directory, before anything is inflated."""
    import zipfile

    expected = actions * (TABLE_DISTRIBUTIONS * 3 + 2 + 2 + 1 + 1) * 8
    with zipfile.ZipFile(path) as archive:
        inflated = sum(info.file_size for info in archive.infolist())
    return inflated <= TABLE_SIZE_SLACK * expected + (1 << 16)


def _write_table(path: Path, table: ForwardTable) -> None:
    from drake_push.files import write_atomically

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, lambda target: table.save(target))
    except (OSError, ValueError) as error:  # a read-only or full cache costs only the rebuild
        print(f"drake-push: warning: could not cache the forward table: {error}", file=sys.stderr)


def make_controller(
    name: str,
    polygon: Polygon,
    mu_contact: float = 0.3,
    pusher_radius: float = PUSHER_RADIUS,
    table_seed: int = 0,
    actions: ActionSettings = PAPER_ACTIONS,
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
        actions: the learned controller's action set (a scenario's
            ``actions``; default the paper's k = 4, l = 5, d = 2 cm over
            +/- 60 degrees); the other controllers ignore it.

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
                actions,
            ),
        )
    kind = {"handcoded": HandCodedController, "geometric": GeometricController}[name]
    return kind(polygon, mu_contact=mu_contact, pusher_radius=pusher_radius)
