"""The episode monitor system: keeps the episode's record and decides when
it ends."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_push.control.monitor import EpisodeLog, EpisodeSettings
from drake_push.control.records import ExecutorState
from drake_push.planning.planner import GridPlanner
from drake_push.sim.world import planar_pose, tilt
from drake_push.sim.worlds import Worlds, declare_world_input, world_index


class EpisodeMonitor(LeafSystem):
    """Records the true pose, watches each push's outcome, and says when the
    episode is over: the goal reached, a stuck state (limit cycle, trap;
    see :mod:`drake_push.control.monitor`) met once too often, the push
    budget spent, or the part gone physically wrong (off the table, or
    tipped over; checked at every trajectory sample). The rules are the
    pure :meth:`EpisodeLog.pushed` and :meth:`EpisodeLog.sampled`.

    The first ``run.max_traps`` stuck states are not the end: their cells go
    out on ``avoid_cells`` and the planner re-plans around them.

    Ports:
        input ``body_poses``: the plant's body poses (the part's true pose).
        input ``executor_state``: the push executor's
            :class:`~drake_push.control.records.ExecutorState`.
        input ``estimated_pose``: the pose the controllers are given (the
            estimate, or the raw reading), recorded beside the true pose;
            optional.
        input ``world``: which world the run is in (optional; with
            ``worlds``, cells and distances are that world's planner's, and
            a change starts a fresh window for stuck states).
        output ``episode_log``: the :class:`EpisodeLog`, with what the
            current inputs add (so a simulator monitor reading it at the end
            of a step sees the push just completed, as the next step's
            update will record it).
        output ``avoid_cells``: per stuck state re-planned around, its cells
            of the planner's active grid (abstract tuple of tuples).

    Parameter: the :class:`EpisodeSettings` (goal, tolerance, budget).

    State: one abstract :class:`EpisodeLog`, changed only by a per-step
    unrestricted update (it must see every step: the trajectory is sampled
    every 50 ms and a push may end at any executor tick).
    """

    def __init__(self, part_body_index: int, planner: GridPlanner, settings: EpisodeSettings,
                 worlds: Worlds | None = None):  # fmt: skip
        super().__init__()
        self._body = int(part_body_index)
        self._planner = planner
        self._worlds = worlds
        # A parameter, not setup: a run may change its budget (run_episode's
        # max_pushes) without rebuilding the diagram.
        self._settings = self.DeclareAbstractParameter(AbstractValue.Make(settings))
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self.executor_state_input = self.DeclareAbstractInputPort(
            "executor_state", AbstractValue.Make(ExecutorState(((0.0, 0.0, 0.0, 0.0),)))
        )
        self.estimated_pose_input = self.DeclareVectorInputPort("estimated_pose", 3)
        self.world_input = declare_world_input(self)
        self._state = self.DeclareAbstractState(AbstractValue.Make(EpisodeLog()))
        self.DeclarePerStepUnrestrictedUpdateEvent(self._update)
        self.episode_log_output = self.DeclareAbstractOutputPort(
            "episode_log", lambda: AbstractValue.Make(EpisodeLog()), self._calc_log
        )
        self.avoid_cells_output = self.DeclareAbstractOutputPort(
            "avoid_cells",
            lambda: AbstractValue.Make(()),
            lambda context, output: output.set_value(self.episode_log_output.Eval(context).avoid),
            prerequisites_of_calc={self.episode_log_output.cache_entry().ticket()},
        )

    def settings(self, context) -> EpisodeSettings:
        return context.get_abstract_parameter(self._settings).get_value()

    def set_max_pushes(self, context, max_pushes: int) -> None:
        """Changes the push budget of the episode simulated in ``context``."""
        value = context.get_mutable_abstract_parameter(self._settings)
        value.set_value(dataclasses.replace(value.get_value(), max_pushes=int(max_pushes)))

    def episode_log(self, context) -> EpisodeLog:
        """The record as of ``context`` (its state and what its inputs add)."""
        return self.episode_log_output.Eval(context)

    def _calc_log(self, context, output) -> None:
        log: EpisodeLog = context.get_abstract_state(self._state).get_value()
        time = context.get_time()
        executor: ExecutorState = self.executor_state_input.Eval(context)
        sample = log.due(time)
        world = world_index(self.world_input, context)
        if world != log.world and not log.reason:
            log = log.in_world(world)
        if log.reason or not (sample or executor.pushes != log.pushes):
            output.set_value(log)  # nothing to record or decide at this step
            return
        settings = self.settings(context)
        X_WP = self.body_poses_input.Eval(context)[self._body]
        pose = planar_pose(X_WP)
        if sample:
            height = float(X_WP.translation()[2])  # the table top is z = 0
            estimate = (
                self.estimated_pose_input.Eval(context)
                if self.estimated_pose_input.HasValue(context)
                else None
            )
            log = log.sampled(time, pose, tilt(X_WP), settings, height, estimate)
            if log.reason:  # the part left the table or tipped: nothing more to judge
                output.set_value(log)
                return
        if executor.pushes != log.pushes:
            planner = self._planner
            if world and self._worlds is not None:
                planner = self._worlds.planner(world).active
            cell = planner.grid.cell_of(pose)
            distance = planner.distance_to_goal(pose) if cell is not None else np.inf
            pushes = executor.pushes
            log = log.pushed(pushes, executor.log[:pushes], pose, cell, distance, settings)
        output.set_value(log)

    def _update(self, context, state) -> EventStatus:
        log = self.episode_log_output.Eval(context)
        if log is context.get_abstract_state(self._state).get_value():
            return EventStatus.DidNothing()  # most steps: nothing to record
        state.get_mutable_abstract_state(self._state).set_value(log)
        return EventStatus.Succeeded()


__all__ = ["EpisodeMonitor"]
