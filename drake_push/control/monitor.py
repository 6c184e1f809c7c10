"""Stuck-state detectors for a pushing run: limit cycles and chatter.

Both read the run's push log (one entry per completed push) and are stated
so that a reader can check a flag by hand:

* **Limit cycle** (:func:`detect_limit_cycle`): over the last ``window``
  pushes, the part's C-space cell (at the planner's grid) came back to one
  cell at least ``revisits`` times, and the best distance to the goal seen
  in the window is no better than the best seen before it by more than
  ``progress`` (m, in the planner's metric). The part goes round without
  getting closer.
* **Trap or limit cycle** (:func:`stuck_kind`): a stuck window is a *trap*
  when at least half of its pushes made no headway: could not be made
  (blocked), were predicted by the context rule to make no progress, or
  moved the part less than ``TRAP_MOVE`` (in the planner's metric: turning
  in place counts as moving). No applicable push makes progress
  there. Otherwise the part moves, but round in a *limit cycle*. A trap is
  also declared without waiting for a window (:func:`detect_trap_run`) after
  ``TRAP_RUN`` consecutive pushes that made no headway.
* **Chatter** (:func:`detect_chatter`): ``run`` consecutive pushes, each
  turning the world push direction by more than ``turn`` from the one
  before (alternating actions), with all their contact points within
  ``radius`` of their mean and the part's position moving less than
  ``radius`` over them (alternating about a point).

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

LIMIT_CYCLE_WINDOW = 24
LIMIT_CYCLE_REVISITS = 4
LIMIT_CYCLE_PROGRESS = 0.01
TRAP_MOVE = 0.002
TRAP_RUN = 6
CHATTER_RUN = 6
CHATTER_TURN = np.radians(120.0)
CHATTER_RADIUS = 0.02


def detect_limit_cycle(
    cells: Sequence[tuple[int, int, int]],
    distances: Sequence[float],
    window: int = LIMIT_CYCLE_WINDOW,
    revisits: int = LIMIT_CYCLE_REVISITS,
    progress: float = LIMIT_CYCLE_PROGRESS,
) -> bool:
    """Whether the last ``window`` pushes are a limit cycle (module docstring).

    Args:
        cells: the part's grid cell after each push.
        distances: the planner's distance to the goal after each push.

    >>> detect_limit_cycle([(0, 0, 0), (1, 0, 0)] * 12, [0.5, 0.6] * 12)
    False
    >>> detect_limit_cycle([(9, 9, 9)] + [(0, 0, 0), (1, 0, 0)] * 12, [0.4] + [0.5, 0.6] * 12)
    True
    """
    if len(cells) <= window:
        return False
    recent = [tuple(c) for c in cells[-window:]]
    if max(Counter(recent).values()) < revisits:
        return False
    before = float(np.min(distances[:-window]))
    return float(np.min(distances[-window:])) > before - progress


def stuck_kind(blocked: Sequence[bool], predicted_trap: Sequence[bool], moves: Sequence[float],
               move: float = TRAP_MOVE) -> str:  # fmt: skip
    """``"trap"`` or ``"limit_cycle"`` for a stuck window (module docstring).

    Args:
        blocked: per push of the window, it could not be made.
        predicted_trap: per push, the context rule predicted no progress.
        moves: per push, how far the part moved (m).

    >>> stuck_kind([True] * 20 + [False] * 4, [False] * 24, [0.01] * 24)
    'trap'
    >>> stuck_kind([False] * 24, [False] * 24, [0.01] * 24)
    'limit_cycle'
    >>> stuck_kind([False] * 24, [False] * 12 + [True] * 12, [0.0] * 6 + [0.01] * 18)
    'trap'
    """
    idle = _idle(blocked, predicted_trap, moves, move)
    return "trap" if idle.sum() >= len(idle) / 2 else "limit_cycle"


def _idle(blocked, predicted_trap, moves, move: float) -> np.ndarray:
    blocked, predicted = np.asarray(blocked, bool), np.asarray(predicted_trap, bool)
    return blocked | predicted | (np.asarray(moves, dtype=np.float64) < move)


def detect_trap_run(blocked: Sequence[bool], predicted_trap: Sequence[bool],
                    moves: Sequence[float], run: int = TRAP_RUN, move: float = TRAP_MOVE) -> bool:  # fmt: skip
    """Whether the last ``run`` pushes all made no headway (blocked,
    predicted useless, or moving the part less than ``move``).

    >>> detect_trap_run([False] * 3 + [True] * 6, [False] * 9, [0.01] * 9)
    True
    >>> detect_trap_run([True] * 5 + [False], [False] * 6, [0.0] * 5 + [0.01])
    False
    """
    if len(blocked) < run:
        return False
    idle = _idle(blocked[-run:], predicted_trap[-run:], moves[-run:], move)
    return bool(idle.all())


def detect_chatter(
    directions: np.ndarray,
    contact_points: np.ndarray,
    positions: np.ndarray,
    run: int = CHATTER_RUN,
    turn: float = CHATTER_TURN,
    radius: float = CHATTER_RADIUS,
) -> bool:
    """Whether the last ``run`` pushes chatter (module docstring).

    Args:
        directions: ``(K, 2)`` world push directions.
        contact_points: ``(K, 2)`` world points the pushes aimed at.
        positions: ``(K, 2)`` the part's position after each push.

    >>> u = np.array([[1.0, 0.0], [-1.0, 0.0]] * 3)
    >>> detect_chatter(u, np.zeros((6, 2)), np.zeros((6, 2)))
    True
    >>> detect_chatter(np.ones((6, 2)), np.zeros((6, 2)), np.zeros((6, 2)))
    False
    """
    directions = np.asarray(directions, dtype=np.float64)
    if len(directions) < run:
        return False
    u = directions[-run:]
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    cosines = (u[1:] * u[:-1]).sum(1)
    if not np.all(cosines < np.cos(turn)):
        return False
    points = np.asarray(contact_points, dtype=np.float64)[-run:]
    if np.linalg.norm(points - points.mean(0), axis=1).max() > radius:
        return False
    p = np.asarray(positions, dtype=np.float64)[-run:]
    return bool(np.linalg.norm(p - p[0], axis=1).max() < radius)


__all__ = ["detect_chatter", "detect_limit_cycle", "detect_trap_run", "stuck_kind"]
