"""The pose estimator: the contact-aware particle filter in the diagram.

The context sensor's readings are the true pose plus up to 1 cm of error,
drawn afresh every 50 ms. With ``estimation.method: filter`` the planner,
the switching controller and the local context read this system's estimate
instead: a :class:`~drake_push.control.estimation.PoseBelief` that

1. **predicts** each push once it is over, with the outcomes the table that
   chose it predicts (:attr:`PushRecord.outcomes
   <drake_push.control.records.PushRecord.outcomes>`: the forward table's
   row for the learned controller, the rule's own for a context rule),
   obstacles stopping the particles as they stop the part; a blocked push
   moved nothing. A push without a prediction (the hand-coded and
   geometric behaviours have no table) leaves the belief *lost*: the next
   resting reading seeds it afresh, as if it were the first.
2. **fuses** a reading only if it was taken while the part rested: not
   between the start of a push's slow close-in and the end of its retract
   (:attr:`PushRecord.pressing
   <drake_push.control.records.PushRecord.pressing>`). A reading of a moving
   part cannot be fused with a belief that has not moved yet; the filter
   learns how the part moved only when the push is over.
3. **constrains** the belief after each fused reading with the free
   configuration space: the part penetrates no obstacle and stays on the
   table (:class:`~drake_push.planning.collision.CollisionChecker`).

The estimate is the belief's weighted mean (:meth:`PoseBelief.estimate`),
or the clear particle nearest to it should the mean penetrate an obstacle;
the local context is read off the context C-space at it, as
:class:`~drake_push.sim.context_sensor.ContextSensor` reads it off the raw
reading.

Randomness: update ``k`` draws from ``stream_rng(seed, Stream.ESTIMATOR, k)``,
so a run stays a pure function of its seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_push.control.context import ORTHOGONAL_NEIGHBOURS, local_context
from drake_push.control.estimation import FilterSettings, PoseBelief
from drake_push.control.records import ExecutorState, PushRecord
from drake_push.planning.collision import CollisionChecker
from drake_push.planning.cspace import Grid
from drake_push.sim.worlds import Worlds, context_grid_in, declare_world_input, world_index
from drake_push.streams import Stream, stream_rng


@dataclass(frozen=True)
class EstimatorState:
    """The estimator's state.

    Attributes:
        belief: the particles (``None`` until the first reading is fused).
        predicted: pushes of the executor's log whose motion the belief has
            taken in.
        lost: a push the belief could not predict was made since the last
            fused reading: the next one seeds the belief afresh.
        updates: update events so far (the random stream's index).
        fused: readings fused.
        estimate: the belief's estimate (cached: the output ports read it).
        resting: per rest of the part, ``(sum x, sum y, sum theta, count)``
            of the readings fused during it: entry ``j`` is the rest before
            push ``j`` (after push ``j - 1``), ``count`` 0 for a rest with
            no reading. Their means (:func:`resting_mean`) measure where the
            part rested with the sensor alone, no push's prediction in them
            (``context.refine_from: resting``).
    """

    belief: PoseBelief | None = None
    predicted: int = 0
    lost: bool = False
    updates: int = 0
    fused: int = 0
    estimate: tuple[float, float, float] | None = None
    resting: tuple[tuple[float, float, float, int], ...] = ()

    def __deepcopy__(self, memo: dict):
        return self  # immutable; Drake copies abstract state on every update


def resting_mean(state: EstimatorState, rest: int) -> tuple[np.ndarray, int] | None:
    """The mean reading ``(x, y, theta)`` of rest ``rest`` (the part at rest
    before push ``rest``; see :attr:`EstimatorState.resting`) and how many
    readings it is of; ``None`` if none was taken then."""
    if rest >= len(state.resting) or state.resting[rest][3] == 0:
        return None
    *sums, count = state.resting[rest]
    return np.array(sums) / count, count


def _with_reading(resting: tuple, rest: int, reading: np.ndarray) -> tuple:
    """``resting`` (see :attr:`EstimatorState.resting`) with ``reading``
    added to rest ``rest``."""
    resting = resting + ((0.0, 0.0, 0.0, 0),) * (rest + 1 - len(resting))
    x, y, theta, count = resting[rest]
    entry = (x + float(reading[0]), y + float(reading[1]), theta + float(reading[2]), count + 1)
    return resting[:rest] + (entry,) + resting[rest + 1 :]


def resting_at(log: tuple[PushRecord, ...], predicted: int, time: float) -> bool:
    """Whether no push of ``log[predicted:]`` (the ones not yet over) could
    touch the part at ``time``: each starts pressing after it."""
    return all(record.pressing[0] > time for record in log[predicted:])


class PoseEstimator(LeafSystem):
    """Estimates the part's pose from the sensor's readings and the pushes.

    Ports:
        input ``reading``: the context sensor's ``estimated_pose`` (3).
        input ``executor_state``: the push executor's
            :class:`~drake_push.control.records.ExecutorState`.
        input ``world``: which world the run is in (optional; see
            ``worlds``).
        output ``estimated_pose``: the estimate ``(x, y, theta)`` (the
            reading itself until the first update).
        output ``context``: the local context at the estimate (K bits).
        output ``belief``: the :class:`EstimatorState` (abstract), for plots.

    State: one abstract :class:`EstimatorState`, changed by a periodic
    unrestricted update every ``period`` seconds, ``offset`` after the
    sensor's (so it sees each reading once, at most ``offset`` old).
    """

    def __init__(
        self,
        checker: CollisionChecker,
        settings: FilterSettings,
        seed: int,
        free: np.ndarray,
        grid: Grid,
        period: float = 0.05,
        offset: float = 0.025,
        neighbours: np.ndarray = ORTHOGONAL_NEIGHBOURS,
        worlds: Worlds | None = None,
    ):
        """
        Args:
            checker: the part against the obstacles and the table's edges.
            settings: the filter's (its noise must be the sensor's).
            seed: the episode's seed.
            free, grid, neighbours: the context C-space, as the sensor's.
            period: the sensor's period (s).
            offset: how long after each reading the update comes (s).
            worlds: the run's worlds, when its obstacles change: the
                checker and the context C-space are then those of the world
                the ``world`` input names.
        """
        super().__init__()
        if not 0.0 < offset < period:
            raise ValueError(f"offset must be in (0, period), not {offset}")
        self._checker = checker
        self._settings = settings
        self._seed = int(seed)
        self._free = free
        self._grid = grid
        self._worlds = worlds
        self._offset = float(offset)
        self._neighbours = np.asarray(neighbours, dtype=np.int64)
        self.reading_input = self.DeclareVectorInputPort("reading", 3)
        self.executor_state_input = self.DeclareAbstractInputPort(
            "executor_state", AbstractValue.Make(ExecutorState(((0.0, 0.0, 0.0, 0.0),)))
        )
        self.world_input = declare_world_input(self)
        self._state = self.DeclareAbstractState(AbstractValue.Make(EstimatorState()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, offset, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        prerequisites = {self.abstract_state_ticket(self._state), self.reading_input.ticket()}
        self.estimated_pose_output = self.DeclareVectorOutputPort(
            "estimated_pose", BasicVector(3), self._calc_estimate,
            prerequisites_of_calc=prerequisites,
        )  # fmt: skip
        self.context_output = self.DeclareVectorOutputPort(
            "context", BasicVector(len(self._neighbours)), self._calc_context,
            prerequisites_of_calc={
                self.estimated_pose_output.cache_entry().ticket(),
                self.input_port_ticket(self.world_input.get_index()),
            },
        )  # fmt: skip
        self.belief_output = self.DeclareStateOutputPort("belief", self._state)

    @property
    def settings(self) -> FilterSettings:
        return self._settings

    def state(self, context) -> EstimatorState:
        return context.get_abstract_state(self._state).get_value()

    def estimate(self, context) -> np.ndarray:
        return np.array(self.estimated_pose_output.Eval(context))

    def _checker_at(self, context) -> CollisionChecker:
        world = world_index(self.world_input, context)
        if world and self._worlds is not None:
            return self._worlds.checker(world)
        return self._checker

    def step(self, state: EstimatorState, reading: np.ndarray, executor: ExecutorState,
             time: float, checker: CollisionChecker | None = None) -> EstimatorState:  # fmt: skip
        """The state after an update at ``time`` with the sensor's
        ``reading`` (taken ``offset`` earlier) and the executor's state;
        ``checker``: the world's obstacles (default: those it was built with)."""
        checker = self._checker if checker is None else checker
        rng = stream_rng(self._seed, Stream.ESTIMATOR, state.updates)
        taken = time - self._offset
        belief, predicted, lost = state.belief, state.predicted, state.lost
        log = executor.log
        while predicted < len(log) and log[predicted].pressing[1] <= taken:
            record = log[predicted]
            predicted += 1
            if belief is None or lost:
                continue
            if record.blocked:
                belief = belief.predicted(None, rng, checker)
            elif record.outcomes:
                belief = belief.predicted(record.outcomes, rng, checker)
            else:
                lost = True
        fused, resting = state.fused, state.resting
        if resting_at(log, predicted, taken):
            if belief is None or lost:
                belief = PoseBelief.initial(reading, self._settings, rng)
                lost = False
            else:
                belief = belief.updated(reading, rng)
            belief = belief.constrained(checker, rng)
            fused += 1
            resting = _with_reading(resting, predicted, reading)
        estimate = state.estimate if belief is None else self._estimate(belief, checker)
        return EstimatorState(belief, predicted, lost, state.updates + 1, fused, estimate, resting)

    def _estimate(self, belief: PoseBelief, checker: CollisionChecker) -> tuple[float, float, float]:
        """The belief's mean, or, when the mean penetrates an obstacle (the
        free space about it is not convex: a corner, a slot), the particle
        clear of them nearest to it (rotation weighted by the part's
        radius of gyration)."""
        mean = belief.estimate()
        tolerance = self._settings.penetration_tolerance
        if checker.clearance(mean)[0] >= -tolerance:
            return tuple(map(float, mean))
        particles = belief.particles
        clear = checker.clearance(particles) >= -tolerance
        if not clear.any():
            return tuple(map(float, mean))
        weight = checker.part.radius_of_gyration
        offsets = particles[clear] - mean
        offsets[:, 2] = weight * np.angle(np.exp(1j * offsets[:, 2]))
        nearest = particles[clear][np.argmin((offsets**2).sum(axis=1))]
        return tuple(map(float, nearest))

    def _initialize(self, context, state) -> None:
        state.get_mutable_abstract_state(self._state).set_value(EstimatorState())

    def _update(self, context, state) -> None:
        new = self.step(
            self.state(context),
            np.array(self.reading_input.Eval(context), dtype=np.float64),
            self.executor_state_input.Eval(context),
            context.get_time(),
            self._checker_at(context),
        )
        state.get_mutable_abstract_state(self._state).set_value(new)

    def _calc_estimate(self, context, output) -> None:
        estimate = self.state(context).estimate
        if estimate is None:
            output.SetFromVector(self.reading_input.Eval(context))
        else:
            output.SetFromVector(np.asarray(estimate))

    def _calc_context(self, context, output) -> None:
        pose = self.estimated_pose_output.Eval(context)
        world = world_index(self.world_input, context)
        free, grid = context_grid_in(self._worlds, world, self._free, self._grid)
        output.SetFromVector(local_context(free, grid, pose, self._neighbours))


def filter_settings(scenario) -> FilterSettings:
    """The filter for ``scenario``'s sensor (``noise``) and ``estimation``."""
    return FilterSettings(
        particles=scenario.estimation.particles,
        # A filter needs a set to fuse; a perfect sensor gets a tiny one.
        position_noise=max(scenario.noise.position, 1e-5),
        angle_noise=scenario.noise.angle,
    )


__all__ = ["EstimatorState", "PoseEstimator", "filter_settings", "resting_at"]
