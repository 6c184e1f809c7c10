"""The records the systems pass to one another and keep as state: the
switching controller's :class:`PushCommand`, the executor's
:class:`PushRecord` and :class:`ExecutorState`, and the planner system's
:class:`PlanState`.

Small frozen values in one module, so that the systems that send them and
the ones that read them import a value, not each other. Each returns itself
from ``__deepcopy__``: Drake copies abstract state and input values on every
update, and an immutable value can be shared instead.

Pure numpy; imports no pydrake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_push.control.actions import Action
from drake_push.planning.types import Segment

#: A corner of the pusher's piecewise linear path: ``(time, x, y, z)``.
Waypoint = tuple[float, float, float, float]


@dataclass(frozen=True)
class PushCommand:
    """What the switching controller asks the executor to do.

    Attributes:
        action: the push, in the part frame (``None``: nothing to do).
        pose_estimate: the estimate it was chosen for (angle aligned to the
            segment); the executor places the pusher by it.
        controller: the name of the controller that chose it.
        context: the local context code it was chosen in.
        rule: the context rule used (``str(ContextKey)``; empty for the
            free-space controllers).
        predicted_trap: the context controller predicts that no available
            push makes progress here.
        outcomes: what the table that chose the push predicts it will do:
            ``(dx, dy, dtheta)`` samples of the part's displacement in its
            frame at the push's start, for the push as commanded (its row's
            samples times the controller's scale of the push); empty for a
            behaviour without a table (hand-coded, geometric). The pose
            estimator's motion model.
        row, scale: the table row that chose the push and the scale of its
            push (``-1``: no row of a context rule's table: a behaviour, the
            free-space table, or a rule with no push). Refining the rule
            (``context.refine``) reads them.
    """

    def __deepcopy__(self, memo: dict):
        # Immutable: Drake copies abstract state on every update; sharing is safe.
        return self

    action: Action | None
    pose_estimate: tuple[float, float, float]
    controller: str = ""
    context: int = 0
    rule: str = ""
    predicted_trap: bool = False
    outcomes: tuple[tuple[float, float, float], ...] = ()
    row: int = -1
    scale: float = 1.0


@dataclass(frozen=True)
class PushRecord:
    """One push as executed (world frame).

    Attributes:
        time: when it was commanded (s).
        action: the commanded action (part frame).
        controller: the controller that chose it.
        context: the local context code it was chosen in.
        pose_estimate: the estimate the pusher was placed by.
        direction_error: the push-direction error applied (rad).
        contact_point: where the action's point would be if the estimate
            were true, world ``(x, y)``.
        direction: the push direction actually driven, world unit ``(x, y)``.
        blocked: the approach point was unreachable (in an obstacle or a
            rim, or off the table, or no clear start behind the part within
            ten approach lengths): nothing was done, for 0.1 s. It still
            counts as a push (an attempt) against the budget.
        lifted: the pusher lifted clear to reach the approach point.
        rule: the context rule that chose it (local-context controller).
        predicted_trap: that rule predicted no push would make progress.
        skipped_s: simulated time of the pusher's path that was not
            integrated (the part at rest and the pusher clear of everything:
            see :mod:`drake_push.sim.transit`).
        skipped_path: the pusher's ``(x, y, z)`` corners along that skipped
            stretch (world frame), so a playback can draw it.
        outcomes: the command's predicted displacements
            (:attr:`PushCommand.outcomes`).
        row, scale: the command's (:attr:`PushCommand.row`).
        tilt_stopped: the part tilted past ``run.tilt_guard`` during the
            push, which was cut short there (the pusher backed off; its
            outcome is then not the table's: ``outcomes`` empty, ``row``
            -1).
        pressing: ``(start, end)`` simulated times between which the pusher
            may move the part: from the slow close-in (push speed) to just
            after the push's end (the pusher then holds still, then
            retracts); ``(time, time)`` for a blocked push. Before and after
            it the part rests (a quasi-static part stops with the pusher).
            Moved earlier with the path by a skip.
    """

    def __deepcopy__(self, memo: dict):
        # Immutable: Drake copies abstract state on every update; sharing is safe.
        return self

    time: float
    action: Action
    controller: str
    context: int
    pose_estimate: tuple[float, float, float]
    direction_error: float
    contact_point: tuple[float, float]
    direction: tuple[float, float]
    blocked: bool = False
    lifted: bool = False
    rule: str = ""
    predicted_trap: bool = False
    skipped_s: float = 0.0
    skipped_path: tuple[tuple[float, float, float], ...] = ()
    outcomes: tuple[tuple[float, float, float], ...] = ()
    pressing: tuple[float, float] = (0.0, 0.0)
    row: int = -1
    scale: float = 1.0
    tilt_stopped: bool = False


@dataclass(frozen=True)
class ExecutorState:
    """The push executor's state.

    Attributes:
        waypoints: ``(time, x, y, z)`` corners of the pusher's piecewise
            linear path; it holds the last one after the end.
        pushes: pushes completed.
        busy: a commanded push is under way.
        log: one :class:`PushRecord` per commanded push.
    """

    def __deepcopy__(self, memo: dict):
        # Immutable: Drake copies abstract state on every update; sharing is safe.
        return self

    waypoints: tuple[Waypoint, ...]
    pushes: int = 0
    busy: bool = False
    log: tuple[PushRecord, ...] = ()

    @property
    def end_time(self) -> float:
        return self.waypoints[-1][0]


@dataclass(frozen=True)
class PlanState:
    """The planner system's state.

    Attributes:
        segments: the path being followed (world frame, unwrapped angles).
        index: the segment being followed.
        replans: how many times the path was re-planned.
        failed_replans: re-plans that found no path (the old one was kept).
        avoided: cells ``(i, j, k)`` of the planner's active grid that
            re-plans treat as blocked (regions where the run got stuck).
        recoveries: how many of the planner's ``avoid_cells`` input's
            stuck states have been re-planned around.
        world: the world (of a run whose obstacles change) the path was
            planned in.
    """

    def __deepcopy__(self, memo: dict):
        # Immutable: Drake copies abstract state on every update; sharing is safe.
        return self

    segments: tuple[Segment, ...]
    index: int = 0
    replans: int = 0
    failed_replans: int = 0
    avoided: frozenset = frozenset()
    recoveries: int = 0
    world: int = 0

    @property
    def segment(self) -> Segment | None:
        return self.segments[self.index] if self.segments else None

    @property
    def path(self) -> np.ndarray:
        """``(K + 1, 3)`` configurations of the path being followed."""
        if not self.segments:
            return np.zeros((0, 3))
        return np.array([self.segments[0].start] + [s.end for s in self.segments])


__all__ = ["ExecutorState", "PlanState", "PushCommand", "PushRecord", "Waypoint"]
