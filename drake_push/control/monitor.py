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

:class:`EpisodeLog` is the whole episode's record, a pure value: the true
pose sampled every :data:`TRAJECTORY_PERIOD`, and after each push the cell,
the distance to the goal and the detectors' verdicts, ending in a stop
reason. The ``episode_monitor`` system (:mod:`drake_push.sim.episode_monitor`)
keeps it as abstract state.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drake_push.angles import align_angle, angle_difference
from drake_push.control.rollout import pose_error

LIMIT_CYCLE_WINDOW = 24
LIMIT_CYCLE_REVISITS = 4
LIMIT_CYCLE_PROGRESS = 0.01
TRAP_MOVE = 0.002
TRAP_RUN = 6
CHATTER_RUN = 6
CHATTER_TURN = np.radians(120.0)
CHATTER_RADIUS = 0.02
#: The true pose is recorded this often (s of simulated time).
TRAJECTORY_PERIOD = 0.05
#: A part tilted further than this off the table plane has tipped over: it
#: no longer slides on its supports, and no planar push model holds (rad).
TIPPED_TILT = math.radians(30.0)
#: A part whose frame sinks this far below the table top has fallen off it (m).
FALLEN_DEPTH = 0.02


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


class Rows:
    """An append-only sequence that is a value: ``rows.append(x)`` returns a
    new ``Rows`` and leaves ``rows`` as it was.

    Appending to the newest view shares its storage (O(1)); appending to an
    older view copies it first. An episode's trajectory grows by a row every
    50 ms of simulated time, and Drake copies abstract state on every
    update: a tuple would copy the whole trajectory each time.

    >>> a = Rows().append(1).append(2)
    >>> b, c = a.append(3), a.append(4)
    >>> list(a), list(b), list(c)
    ([1, 2], [1, 2, 3], [1, 2, 4])
    """

    __slots__ = ("_items", "_n")

    def __init__(self, items: list | None = None, n: int | None = None):
        self._items = [] if items is None else items
        self._n = len(self._items) if n is None else n

    def append(self, item) -> Rows:
        if len(self._items) == self._n:
            self._items.append(item)
            return Rows(self._items, self._n + 1)
        return Rows(self._items[: self._n] + [item])

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, index):
        if isinstance(index, slice):
            return self._items[: self._n][index]
        if index < 0:
            index += self._n
        if not 0 <= index < self._n:
            raise IndexError(index)
        return self._items[index]

    def __iter__(self):
        return iter(self._items[: self._n])

    def __eq__(self, other) -> bool:
        return isinstance(other, Rows) and list(self) == list(other)

    def __deepcopy__(self, memo: dict):
        return self  # a value: nothing reachable through it ever changes

    def __repr__(self) -> str:
        return f"Rows({list(self)!r})"


@dataclass(frozen=True)
class EpisodeSettings:
    """What an episode's stop rules need: the goal and its tolerance, the
    budget, and the planner's metric.

    Attributes:
        start, goal: ``(x, y, theta)``.
        position_tolerance, angle_tolerance: success (m, rad).
        max_pushes: the push budget.
        max_traps: stuck states re-planned around before one ends the run.
        rotation_weight: the planner's metric (m per rad), for how far a
            push moved the part: turning in place still makes headway.
        trajectory_period: how often the true pose is recorded (s).
        bounds: the table ``(xmin, ymin, xmax, ymax)``; ``None``: not checked.
        part_radius: the farthest the part reaches from its frame's origin
            (m): with the origin further than this off the table, all of the
            part is off it.
        tipped_tilt: tilt off the table plane beyond which the part has
            tipped over (rad).
        fallen_depth: how far below the table top the part's frame may sink
            before it has fallen off (m).
    """

    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    position_tolerance: float
    angle_tolerance: float
    max_pushes: int
    max_traps: int
    rotation_weight: float
    trajectory_period: float = TRAJECTORY_PERIOD
    bounds: tuple[float, float, float, float] | None = None
    part_radius: float = math.inf
    tipped_tilt: float = TIPPED_TILT
    fallen_depth: float = FALLEN_DEPTH


def physical_problem(pose: Sequence[float], tilt: float, settings: EpisodeSettings,
                     height: float | None = None) -> str | None:  # fmt: skip
    """``"left_table"``, ``"tipped"`` or ``None`` for the part at ``pose``
    (``tilt`` off the table plane, its frame ``height`` above the table
    top), by the rules of :meth:`EpisodeLog.sampled`.

    >>> s = EpisodeSettings((0, 0, 0), (0, 0, 0), 0.01, 0.1, 10, 1, 0.05,
    ...                     bounds=(0.0, 0.0, 0.8, 0.8), part_radius=0.05)
    >>> physical_problem((0.4, 0.4, 0.0), 0.0, s), physical_problem((0.9, 0.4, 0.0), 0.0, s)
    (None, 'left_table')
    >>> physical_problem((0.4, 0.4, 0.0), math.radians(40), s), physical_problem((0.4, 0.4, 0), 0, s, -0.5)
    ('tipped', 'left_table')
    """
    x, y = float(pose[0]), float(pose[1])
    if not (math.isfinite(x) and math.isfinite(y)):
        return "left_table"
    if settings.bounds is not None:
        xmin, ymin, xmax, ymax = settings.bounds
        r = settings.part_radius
        if x < xmin - r or x > xmax + r or y < ymin - r or y > ymax + r:
            return "left_table"
    if height is not None and not height >= -settings.fallen_depth:
        return "left_table"
    if not float(tilt) <= settings.tipped_tilt:
        return "tipped"
    return None


@dataclass(frozen=True)
class StuckState:
    """A stuck state met: at which push, a ``trap`` or a ``limit_cycle``,
    the best distance to the goal before it, and the cells gone round in
    (re-plans avoid them)."""

    push: int
    kind: str
    best_distance: float
    cells: tuple[tuple[int, int, int], ...]

    def to_dict(self) -> dict:
        return {"push": self.push, "kind": self.kind, "best_distance": self.best_distance,
                "cells": [list(c) for c in self.cells]}  # fmt: skip


@dataclass(frozen=True)
class EpisodeLog:
    """The record of an episode so far; each method returns a new one.

    Attributes:
        trajectory: ``[t, x, y, theta]`` rows of the true pose, angles
            unwrapped (continuous from the start's angle).
        estimate_trajectory: ``[t, x, y, theta]`` rows, at the same times,
            of the pose the planner and the controllers were given (the
            estimate, or the raw reading), angles as the estimate has them.
        next_sample: when the next row is due (s).
        max_tilt: the largest tilt of the part off the table seen (rad).
        pushes: pushes completed, as last seen.
        cells, distances, positions, moves: after each push: the part's
            planner grid cell (``(-1, -1, -1)`` off the grid), its planner
            distance to the goal, its position, and how far the push moved
            it (m, rotation weighted).
        last_pose: the true pose after the last push.
        chatter: pushes that ended a chattering run.
        window_start: the push after which stuck states are looked for (a
            recovery starts a fresh window).
        stuck: the stuck states met.
        reason: why the episode ended (``success``, ``trapped``,
            ``limit_cycle``, ``max_pushes``; ``left_table`` or ``tipped``
            when the part went physically wrong, see :meth:`sampled`), or
            ``""`` while it runs.
        recovered: the last push met a stuck state that the run re-plans
            around (the cells are :attr:`avoid`).
        error: ``(distance, angle)`` to the goal after the last push.
        world: the world (of a run whose obstacles change) the cells and
            distances since :attr:`window_start` are of.
    """

    trajectory: Rows = field(default_factory=Rows)
    estimate_trajectory: Rows = field(default_factory=Rows)
    next_sample: float = 0.0
    max_tilt: float = 0.0
    pushes: int = 0
    cells: tuple[tuple[int, int, int], ...] = ()
    distances: tuple[float, ...] = ()
    positions: tuple[tuple[float, float], ...] = ()
    moves: tuple[float, ...] = ()
    last_pose: tuple[float, float, float] | None = None
    chatter: int = 0
    window_start: int = 0
    stuck: tuple[StuckState, ...] = ()
    reason: str = ""
    recovered: bool = False
    error: tuple[float, float] = (math.inf, math.inf)
    world: int = 0

    def __deepcopy__(self, memo: dict):
        return self  # immutable: Drake copies abstract state on every update

    @property
    def avoid(self) -> tuple[tuple[tuple[int, int, int], ...], ...]:
        """The cells of each stuck state the run re-planned around, in order
        (the last stuck state, when it ended the run, is not one)."""
        ended_by_stuck = self.reason in ("trapped", "limit_cycle")
        recovered = self.stuck[:-1] if ended_by_stuck else self.stuck
        return tuple(s.cells for s in recovered)

    @property
    def traps(self) -> int:
        return sum(s.kind == "trap" for s in self.stuck)

    @property
    def limit_cycle(self) -> bool:
        return any(s.kind == "limit_cycle" for s in self.stuck)

    def in_world(self, world: int) -> EpisodeLog:
        """This log once the run is in world ``world``: stuck states are
        looked for in a fresh window (the pushes before the change went
        round another world's cells, towards another distance to the goal)."""
        if world == self.world:
            return self
        return dataclasses.replace(self, world=int(world), window_start=len(self.cells))

    def due(self, time: float) -> bool:
        """Whether a trajectory row is due at ``time``."""
        return time >= self.next_sample - 1e-9

    def sampled(self, time: float, pose: np.ndarray, tilt: float,
                settings: EpisodeSettings, height: float | None = None,
                estimate: np.ndarray | None = None) -> EpisodeLog:  # fmt: skip
        """With a trajectory row at ``time`` (the angle unwrapped); the
        episode ends ``left_table`` when the part is off the table (its
        frame's origin further than ``part_radius`` outside the bounds, or
        ``height``, its frame's height above the table top, below
        ``-fallen_depth``), or ``tipped`` when its ``tilt`` exceeds
        ``tipped_tilt``: no push can bring it back, and a run that carried
        on would only spend its budget (see :func:`physical_problem`).
        ``estimate``, when given, is recorded in :attr:`estimate_trajectory`."""
        period = settings.trajectory_period
        previous = self.trajectory[-1][3] if len(self.trajectory) else float(settings.start[2])
        theta = align_angle(pose, previous)[2]
        new = dataclasses.replace(
            self,
            trajectory=self.trajectory.append([time, float(pose[0]), float(pose[1]), float(theta)]),
            next_sample=(math.floor(time / period + 1e-6) + 1) * period,
            max_tilt=max(self.max_tilt, float(tilt)),
        )
        if estimate is not None:
            row = [time, *map(float, estimate)]
            new = dataclasses.replace(new, estimate_trajectory=self.estimate_trajectory.append(row))
        problem = physical_problem(pose, tilt, settings, height)
        if problem is not None:
            return dataclasses.replace(new, reason=problem)
        return new

    def pushed(self, pushes: int, log: Sequence, pose: np.ndarray,
               cell: tuple[int, int, int] | None, distance: float,
               settings: EpisodeSettings) -> EpisodeLog:  # fmt: skip
        """After push ``pushes`` (``log``: the :class:`PushRecord` of every
        push made), the part at ``pose`` (in ``cell`` of the planner's grid,
        ``distance`` from the goal): the goal, the detectors and the budget
        are checked, in that order."""
        distance_to_goal, angle = pose_error(pose, settings.goal)
        new = dataclasses.replace(self, pushes=int(pushes), recovered=False,
                                  error=(distance_to_goal, angle))  # fmt: skip
        if distance_to_goal <= settings.position_tolerance and angle <= settings.angle_tolerance:
            return dataclasses.replace(new, reason="success")
        previous = self.last_pose if self.last_pose is not None else settings.start
        turn = abs(float(angle_difference(pose[2], previous[2])))
        moved = float(np.linalg.norm(np.asarray(pose[:2]) - np.asarray(previous[:2])))
        new = dataclasses.replace(
            new,
            cells=self.cells + ((-1, -1, -1) if cell is None else tuple(int(c) for c in cell),),
            distances=self.distances + (distance if cell is not None else math.inf,),
            positions=self.positions + ((float(pose[0]), float(pose[1])),),
            moves=self.moves + (moved + settings.rotation_weight * turn,),
            last_pose=tuple(float(v) for v in pose),
        )
        if detect_chatter(
            np.array([r.direction for r in log]),
            np.array([r.contact_point for r in log]),
            np.array(new.positions),
        ):
            new = dataclasses.replace(new, chatter=new.chatter + 1)
        kind, span = new._stuck_kind(log)
        if kind is not None:
            stuck = StuckState(int(pushes), kind, float(np.min(new.distances)),
                               tuple(sorted(set(new.cells[-span:]))))  # fmt: skip
            new = dataclasses.replace(new, stuck=new.stuck + (stuck,))
            if len(new.stuck) > settings.max_traps:
                return dataclasses.replace(new, reason="trapped" if kind == "trap" else kind)
            # Recover: re-plan around the cells gone round in, in a fresh window.
            return dataclasses.replace(new, window_start=len(new.cells), recovered=True)
        if pushes >= settings.max_pushes:
            return dataclasses.replace(new, reason="max_pushes")
        return new

    def _stuck_kind(self, log: Sequence) -> tuple[str | None, int]:
        recent = len(self.cells) - self.window_start
        span = 0
        if recent > LIMIT_CYCLE_WINDOW and detect_limit_cycle(
            self.cells[self.window_start :], self.distances[self.window_start :]
        ):
            span = LIMIT_CYCLE_WINDOW
        elif recent >= TRAP_RUN:
            span = TRAP_RUN
        if not span:
            return None, 0
        window = log[-span:]
        blocked = [r.blocked for r in window]
        predicted = [r.predicted_trap for r in window]
        if span == LIMIT_CYCLE_WINDOW:
            return stuck_kind(blocked, predicted, self.moves[-span:]), span
        if detect_trap_run(blocked, predicted, self.moves[-span:]):
            return "trap", span
        return None, span

    def escaped(self, stuck: StuckState) -> bool:
        """Whether the run got out of a trap: reached the goal, or later got
        closer to it than it had been before the trap."""
        return self.reason == "success" or (
            min(self.distances[stuck.push :], default=math.inf)
            < stuck.best_distance - LIMIT_CYCLE_PROGRESS
        )


__all__ = [
    "TRAJECTORY_PERIOD",
    "EpisodeLog",
    "EpisodeSettings",
    "Rows",
    "StuckState",
    "detect_chatter",
    "detect_limit_cycle",
    "detect_trap_run",
    "physical_problem",
    "stuck_kind",
]
