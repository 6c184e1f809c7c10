"""The planner system: follows the planned path, re-planning when the part
leaves it."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from drake_push.angles import align_angle
from drake_push.control.controllers import advance_segment, segment_progress
from drake_push.control.records import PlanState
from drake_push.planning.background import BackgroundPlanner, background_for
from drake_push.planning.planner import Planner
from drake_push.planning.types import Segment
from drake_push.scenario import REPLAN_MODES, PlannerSettings, Tolerance
from drake_push.sim.worlds import Worlds, declare_world_input, world_index


def distance_to_segment(pose: np.ndarray, segment: Segment, rotation_weight: float) -> float:
    """C-space distance (rotation weighted) from ``pose`` to the segment."""
    w = np.array([1.0, 1.0, rotation_weight])
    s = segment_progress(pose, segment, rotation_weight)
    return float(np.linalg.norm((np.asarray(pose) - segment.point(s)) * w))


class PlannerSystem(LeafSystem):
    """Emits the segment to follow; advances along the path; re-plans.

    Every ``period`` seconds, with the estimate ``e`` (angle aligned to the
    current segment):

    * the next segment is taken while ``e`` projects past the current
      segment's end or lies within ``tolerance`` of it (as in the
      quasi-static rollout);
    * if ``e`` is further than ``tube`` (C-space distance, rotation weighted
      by the planner's metric) from the current segment, the path is
      re-planned from ``e`` with :meth:`Planner.plan_from` (the resumable
      search makes this a parent walk, or a short resumed search);
    * with ``replan="continual"`` (the paper's any-time planner in
      continuous operation), the path is re-planned from ``e`` at every
      update, so the segment to follow always starts where the part is
      sensed to be (a parent walk on the completed navigation function:
      0.2-0.8 ms on the built-in scenarios). ``replans`` then counts the
      updates whose path took another route than the one before (its first
      segment ends elsewhere).

    The :class:`~drake_push.planning.planner.Planner` is setup held on
    ``self``, made *pure* when the system is built
    (:meth:`Planner.make_pure`): its searches are continued only in
    Dijkstra's order, so every re-plan is the answer of the completed
    navigation function, a pure function of the estimate, however much of
    it has been searched (the search is a memo that never changes an
    answer). With ``background`` (the scenario's ``planner.background``) a
    :class:`~drake_push.planning.background.BackgroundPlanner` completes the
    active level and builds and completes the finer ones in a worker thread
    while the simulation runs; a re-plan that comes first does the part of
    the search it needs itself. Either way, the same answers.

    :attr:`replan_latencies` records the wall time of every call to the
    planner (instrumentation on ``self``, like a profiler's: no state or
    output depends on it).

    In a run whose obstacles change (``worlds``), when the ``world`` input
    names another world than the plan's, the path is re-planned from the
    estimate at once on that world's planner (the avoided cells, of the old
    world's grid, are dropped).

    Ports:
        input ``estimated_pose``: ``(x, y, theta)``.
        input ``world``: which world the run is in (optional).
        output ``segment``: the current :class:`Segment` (abstract).
        output ``plan_state``: the whole :class:`PlanState` (abstract).
        output ``distance_to_goal``: planner distance from the estimate
            along the current path to the goal, 1-vector.

    State: one abstract :class:`PlanState`, changed only by a periodic
    unrestricted update (and set at initialization from the first plan).
    """

    def __init__(
        self,
        planner: Planner,
        first_segments: tuple[Segment, ...],
        period: float = 0.05,
        tube: float = 0.03,
        tolerance: float = Tolerance.position,
        replan: str = PlannerSettings.replan,
        background: bool | None = None,
        worlds: Worlds | None = None,
    ):
        super().__init__()
        if replan not in REPLAN_MODES:
            raise ValueError(f"replan must be one of {REPLAN_MODES}, got {replan!r}")
        self._continual = replan == "continual"
        self._planner = planner
        self._worlds = worlds
        planner.make_pure()
        if background is None:
            background = planner.scenario.planner.background
        self._run_background = bool(background)
        self._background: BackgroundPlanner | None = None
        if background and first_segments:
            # Its work is bounded (it ends when done); close() stops it sooner.
            # Not tied to this system's lifetime: Drake's hold on the
            # system's event callbacks keeps a diagram's systems alive.
            self._background = background_for(planner)
        self._world_workers: list[BackgroundPlanner] = []  # those of later worlds
        self._latencies: list[float] = []
        # Active-level planners with stuck cells blocked, by planner and set (a memo).
        self._avoiding: dict[tuple[int, frozenset], object] = {}
        self._weight = planner.rotation_weight
        self._tube = float(tube)
        self._tolerance = float(tolerance)
        self._initial = PlanState(tuple(first_segments))
        self.estimated_pose_input = self.DeclareVectorInputPort("estimated_pose", 3)
        self.avoid_cells_input = self.DeclareAbstractInputPort(
            "avoid_cells", AbstractValue.Make(())
        )
        self.world_input = declare_world_input(self)
        self._state = self.DeclareAbstractState(AbstractValue.Make(self._initial))
        # The recovery must act at the very step a stuck state is declared,
        # before any system reads the segment; the periodic update then
        # advances along whatever path the recovery left (Drake hands both
        # handlers of one step the same state: per-step first).
        self.DeclarePerStepUnrestrictedUpdateEvent(self._recover)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.plan_state_output = self.DeclareAbstractOutputPort(
            "plan_state", lambda: AbstractValue.Make(self._initial), self._calc_plan_state
        )
        ticket = {self.plan_state_output.cache_entry().ticket()}
        self.segment_output = self.DeclareAbstractOutputPort(
            "segment",
            lambda: AbstractValue.Make(Segment((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))),
            self._calc_segment,
            prerequisites_of_calc=ticket,
        )
        self.distance_output = self.DeclareVectorOutputPort(
            "distance_to_goal", BasicVector(1), self._calc_distance
        )

    @property
    def planner(self) -> Planner:
        return self._planner

    @property
    def background(self) -> BackgroundPlanner | None:
        """The planner's worker thread, or ``None`` (``planner.background:
        false``, or no first plan)."""
        return self._background

    @property
    def replan_latencies(self) -> tuple[float, ...]:
        """Wall seconds of each call this system made to the planner (every
        re-plan, each continual update, each recovery's), in order."""
        return tuple(self._latencies)

    def close(self) -> None:
        """Stops the planner's worker thread after its chunk, if it still
        runs (it also ends when its work is done, and at interpreter exit):
        what a runner calls when the episode ends."""
        for worker in [self._background, *self._world_workers]:
            if worker is not None:
                worker.close()

    def plan_state(self, context) -> PlanState:
        """The plan as of ``context``: its state, re-planned around any stuck
        state the ``avoid_cells`` input has added."""
        return self.plan_state_output.Eval(context)

    def _initialize(self, context, state) -> None:
        state.get_mutable_abstract_state(self._state).set_value(self._initial)

    def _calc_plan_state(self, context, output) -> None:
        plan: PlanState = context.get_abstract_state(self._state).get_value()
        try:
            requests = self.avoid_cells_input.Eval(context)
        except RuntimeError:  # not connected: a planner system on its own
            requests = ()
        world = world_index(self.world_input, context)
        if world != plan.world:
            plan = self.changed_world(plan, self.estimated_pose_input.Eval(context), world)
        if len(requests) > plan.recoveries:
            estimate = self.estimated_pose_input.Eval(context)
            for cells in requests[plan.recoveries :]:
                plan = self.avoiding(plan, estimate, cells)
        output.set_value(plan)

    def changed_world(self, plan: PlanState, estimate: np.ndarray, world: int) -> PlanState:
        """The plan once the run is in world ``world``: a path from
        ``estimate`` on its planner; if there is none, the old path is kept
        (a failed re-plan), to be re-planned at the next departure."""
        reference = plan.segment.start[2] if plan.segments else float(estimate[2])
        pose = align_angle(estimate, reference)
        result = self._plan_from(pose, frozenset(), world)
        if result.feasible and result.segments:
            return PlanState(result.segments, 0, plan.replans + 1, plan.failed_replans,
                             frozenset(), plan.recoveries, world)  # fmt: skip
        return PlanState(plan.segments, plan.index, plan.replans, plan.failed_replans + 1,
                         frozenset(), plan.recoveries, world)  # fmt: skip

    def _recover(self, context, state) -> EventStatus:
        plan = self.plan_state_output.Eval(context)
        if plan is context.get_abstract_state(self._state).get_value():
            return EventStatus.DidNothing()  # most steps: no stuck state to plan around
        state.get_mutable_abstract_state(self._state).set_value(plan)
        return EventStatus.Succeeded()

    def _update(self, context, state) -> EventStatus:
        plan: PlanState = state.get_abstract_state(self._state).get_value()
        if not plan.segments:
            return EventStatus.DidNothing()
        estimate = self.estimated_pose_input.Eval(context)
        new = self.advance(plan, estimate)
        if new is plan:
            # (Drake applies the state if this step's recovery changed it.)
            return EventStatus.DidNothing()
        if new.recoveries != plan.recoveries:
            new = dataclasses.replace(new, recoveries=plan.recoveries)
        state.get_mutable_abstract_state(self._state).set_value(new)
        return EventStatus.Succeeded()

    def advance(self, plan: PlanState, estimate: np.ndarray) -> PlanState:
        """The state after seeing ``estimate``: the next segments taken, or a
        new path from ``estimate`` if it left the tube."""
        index = plan.index
        segments = plan.segments
        if self._continual:
            pose = align_angle(estimate, segments[index].start[2])
            result = self._plan_from(pose, plan.avoided, plan.world)
            if not (result.feasible and result.segments):
                return PlanState(segments, index, plan.replans, plan.failed_replans + 1,
                                 plan.avoided, world=plan.world)  # fmt: skip
            new_segments = result.segments
            w = np.array([1.0, 1.0, self._weight])
            while (
                len(new_segments) > 1
                and np.linalg.norm(new_segments[0].delta * w) <= self._tolerance
            ):
                new_segments = new_segments[1:]  # a waypoint the part is already at
            result = dataclasses.replace(result, segments=new_segments)
            route_changed = not np.allclose(result.segments[0].end, segments[index].end, atol=1e-9)
            return PlanState(result.segments, 0, plan.replans + int(route_changed),
                             plan.failed_replans, plan.avoided, world=plan.world)  # fmt: skip
        index, pose = advance_segment(estimate, segments, index, self._weight, self._tolerance)
        if distance_to_segment(pose, segments[index], self._weight) > self._tube:
            result = self._plan_from(pose, plan.avoided, plan.world)
            if result.feasible and result.segments:
                return PlanState(result.segments, 0, plan.replans + 1, plan.failed_replans,
                                 plan.avoided, world=plan.world)  # fmt: skip
            return PlanState(segments, index, plan.replans, plan.failed_replans + 1, plan.avoided,
                             world=plan.world)  # fmt: skip
        if index != plan.index:
            return PlanState(segments, index, plan.replans, plan.failed_replans, plan.avoided,
                             world=plan.world)  # fmt: skip
        return plan

    def avoiding(self, plan: PlanState, estimate: np.ndarray, cells) -> PlanState:
        """The plan re-made from ``estimate`` treating ``cells`` (of the
        active grid; with those avoided before) as blocked: the recovery
        from a stuck state. If no path avoids them, the path from the
        estimate without them is taken, and the avoided set is cleared."""
        avoided = plan.avoided | frozenset(tuple(int(v) for v in c) for c in cells)
        recoveries = plan.recoveries + 1
        reference = plan.segment.start[2] if plan.segments else 0.0
        pose = align_angle(estimate, reference)
        result = self._plan_from(pose, avoided, plan.world)
        found = result.feasible and bool(result.segments)
        if not found:
            avoided = frozenset()
            result = self._plan_from(pose, avoided, plan.world)
        if result.feasible and result.segments:
            return PlanState(result.segments, 0, plan.replans + 1, plan.failed_replans, avoided,
                             recoveries, plan.world)  # fmt: skip
        return PlanState(plan.segments, plan.index, plan.replans, plan.failed_replans + 1,
                         avoided, recoveries, plan.world)  # fmt: skip

    def planner_in(self, world: int) -> Planner:
        """The planner of world ``world`` (the one built with for the first),
        made pure; the first time a later world's is asked for, its worker
        is started too (with ``background``)."""
        if not world or self._worlds is None:
            return self._planner
        planner = self._worlds.planner(world)
        if not planner.pure:
            planner.make_pure()
            if self._run_background:
                self._world_workers.append(background_for(planner))
        return planner

    def _plan_from(self, pose: np.ndarray, avoided: frozenset = frozenset(), world: int = 0):
        """``Planner.plan_from`` on world ``world``'s pure planner, a pure
        function of ``pose`` (see the class docstring), timed into
        :attr:`replan_latencies`. With ``avoided`` cells, on the active
        level with those cells blocked (one pure copy per set: its own
        search from the goal, continued as queries need)."""
        started = time.perf_counter()
        try:
            planner = self.planner_in(world)
            if avoided:
                key = (id(planner), avoided)
                avoiding = self._avoiding.get(key)
                if avoiding is None:
                    avoiding = planner.active.avoiding(sorted(avoided))
                    avoiding.make_pure()
                    self._avoiding[key] = avoiding
                return avoiding.plan_from(pose)
            return planner.plan_from(pose)
        finally:
            self._latencies.append(time.perf_counter() - started)

    def _calc_segment(self, context, output) -> None:
        segment = self.plan_state(context).segment
        output.set_value(segment if segment is not None else Segment((0.0,) * 3, (0.0,) * 3))

    def _calc_distance(self, context, output) -> None:
        plan = self.plan_state(context)
        if not plan.segments:
            output.SetAtIndex(0, np.inf)
            return
        estimate = self.estimated_pose_input.Eval(context)
        segment = plan.segments[plan.index]
        pose = align_angle(estimate, segment.start[2])
        s = segment_progress(pose, segment, self._weight)
        rest = sum(seg.length(self._weight) for seg in plan.segments[plan.index + 1 :])
        output.SetAtIndex(
            0,
            distance_to_segment(pose, segment, self._weight)
            + (1 - s) * segment.length(self._weight)
            + rest,
        )
