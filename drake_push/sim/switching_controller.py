"""The switching controller system: picks a controller by the sensed local
context and the current segment, and emits the next push."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_push.angles import align_angle
from drake_push.control.actions import ActionSet
from drake_push.control.context import (
    ContextController,
    ContextKey,
    ContextRule,
    Relearning,
    RuleLibrary,
    prediction_error,
)
from drake_push.control.controllers import Controller, LearnedController, predicted_outcomes
from drake_push.control.factory import CONTEXT_CONTROLLER as CONTEXT
from drake_push.control.monitor import EpisodeLog
from drake_push.control.records import ExecutorState, PushCommand
from drake_push.planning.types import Segment
from drake_push.polygon import displacement_in_frame
from drake_push.sim.context_sensor import context_code
from drake_push.sim.pose_estimator import EstimatorState, resting_mean
from drake_push.sim.worlds import declare_world_input, world_index
from drake_push.streams import Stream, stream_rng


@dataclass(frozen=True)
class LearningLog:
    """What the switching controller has learnt in an episode.

    Attributes:
        stuck_seen: the stuck states of the episode already acted on.
        relearnt: the contexts whose rule was learnt again, in order.
        trials: pushes tried for every rule learnt (new or again).
        learn_time_s: wall time of those trials.
        judged: pushes whose outcome has been looked at for refinement.
        refinements: per push that refined a rule (``context.refine``):
            ``(push, rule, row, error)``, the push's index, its rule and
            table row, and the row's :func:`prediction_error
            <drake_push.control.context.prediction_error>` (m) before the
            push refined it.
        checks: per refining push, in the same order, ``(start, judged,
            dx, dy, dtheta)``: when the push was chosen and when its outcome
            was judged (s), and the displacement its row predicted then
            (part frame at the start): what an evaluation needs to judge the
            prediction against the part's true move instead of the
            estimate's (the controller never sees the true pose).
    """

    stuck_seen: int = 0
    relearnt: tuple[ContextKey, ...] = ()
    trials: int = 0
    learn_time_s: float = 0.0
    judged: int = 0
    refinements: tuple[tuple[int, str, int, float], ...] = ()
    checks: tuple[tuple[float, float, float, float, float], ...] = ()

    def learnt(self, rule: ContextRule) -> LearningLog:
        """This log with ``rule``'s trials counted."""
        return dataclasses.replace(self, trials=self.trials + rule.trials,
                                   learn_time_s=self.learn_time_s + rule.learn_time_s)  # fmt: skip


class SwitchingController(LeafSystem):
    """Chooses a controller by local context and emits its push.

    Two modes:

    * **Fixed rules** (the free-space controllers): ``rules`` maps a context
      code (:func:`context_code`) to the name of a controller in
      ``controllers``; contexts without a rule use ``default``.
    * **Local context** (``context_controller`` given; the paper's method):
      each context (code, and orientation sector if asked for) has its own
      rule, a forward table, in the rule library held in this system's
      state. ``find_control`` looks the context's rule up; when there is
      none, ``learn_rule`` (the ``learner``) builds one from trials, once,
      and the library grows. The all-free context uses the free-space table.
      With ``relearning``, a rule learnt elsewhere is learnt again where
      the part is when the run meets a stuck state in its context
      (:class:`~drake_push.control.context.Relearning`).

    With ``availability`` (``availability(actions, pose) -> (A,)``: which
    pushes of a set the executor can make from the estimate,
    :class:`~drake_push.control.pusher_path.PushAvailability`), the
    table-driven controllers (learned, and the context controller's rules)
    choose only among the pushes that can be made; the hand-coded and
    geometric behaviours, which make one push each, are left as they are.

    In a run whose obstacles change, ``in_world(index)`` gives the
    ``(availability, learner)`` of each world after the first, and the
    ``world`` input says which world the run is in; the rule library
    carries over (a context's rule is about the neighbourhood, not where
    it was met).

    Ports:
        input ``estimated_pose``: ``(x, y, theta)``.
        input ``segment``: the planner's current :class:`Segment` (abstract).
        input ``context``: the local context bits.
        input ``executor_state``: the executor's state (abstract; local
            context mode only): rules are learnt only for contexts met when
            the executor is idle and about to ask for a push.
        input ``episode_log``: the episode monitor's
            :class:`~drake_push.control.monitor.EpisodeLog` (abstract; local
            context mode only, read for its stuck states when
            ``relearning`` is given; may be left unconnected otherwise).
        input ``world``: which world the run is in (optional).
        input ``estimator_state``: the pose estimator's
            :class:`~drake_push.sim.pose_estimator.EstimatorState` (abstract;
            only with ``refine`` and ``refine_from="resting"``): the mean
            readings of the part's rests that pushes are judged by.
        output ``push_command``: a :class:`PushCommand` (abstract), computed
            when the executor asks for it (pull-driven). In local-context
            mode it is empty (``action=None``: the executor waits one period)
            while the context's rule is still to be learnt.
        output ``rule_library`` (local-context mode): the
            :class:`RuleLibrary` (abstract).

    State: none in fixed-rule mode. In local-context mode one abstract
    :class:`RuleLibrary` and one :class:`LearningLog` (the stuck states
    seen and the contexts learnt again), changed by a periodic unrestricted update every
    ``period`` seconds, offset by half a period from the executor's ticks so
    that a rule learnt for the sensed context is there when the executor
    next asks. The controllers' randomness comes from ``default_rng([seed,
    4, k])`` with ``k`` the time in steps of ``period``, so a command is a
    pure function of its inputs, the library and the time.
    """

    def __init__(
        self,
        controllers: Mapping[str, Controller],
        default: str,
        seed: int,
        rules: Mapping[int, str] | None = None,
        period: float = 0.05,
        context_size: int = 6,
        context_controller: ContextController | None = None,
        learner: Callable[[ContextKey, np.ndarray], ContextRule] | None = None,
        library: RuleLibrary | None = None,
        relearning: Relearning | None = None,
        availability: Callable[[ActionSet, np.ndarray], np.ndarray] | None = None,
        refine: bool = False,
        in_world: Callable[[int], tuple] | None = None,
        refine_from: str = "estimate",
    ):
        super().__init__()
        if refine_from not in ("estimate", "resting"):
            raise ValueError(f"refine_from must be 'estimate' or 'resting', got {refine_from!r}")
        self._refine = bool(refine)
        self._refine_from = refine_from
        self._relearning = relearning
        self._availability = availability
        self._in_world = in_world
        self._context_controller = context_controller
        if context_controller is not None:
            if learner is None:
                raise ValueError("the local-context controller needs a learner")
            default = CONTEXT
        elif default not in controllers:
            raise ValueError(f"default controller {default!r} is not among {sorted(controllers)}")
        self._controllers = dict(controllers)
        self._default = default
        self._rules = dict(rules or {})
        self._seed = int(seed)
        self._period = float(period)
        self._learner = learner
        #: Every rule a learner returned, in order, kept outside the context
        #: too: an interrupt between two steps must not lose one
        #: (:func:`drake_push.sim.episode.library_so_far`).
        self.learnt_rules: list[ContextRule] = []
        self.estimated_pose_input = self.DeclareVectorInputPort("estimated_pose", 3)
        self.segment_input = self.DeclareAbstractInputPort(
            "segment", AbstractValue.Make(Segment((0.0,) * 3, (0.0,) * 3))
        )
        self.context_input = self.DeclareVectorInputPort("context", context_size)
        self.world_input = declare_world_input(self)
        prerequisites = {
            self.time_ticket(),
            self.estimated_pose_input.ticket(),
            self.segment_input.ticket(),
            self.context_input.ticket(),
            self.world_input.ticket(),
        }
        self._library_state = None
        if context_controller is not None:
            self.executor_state_input = self.DeclareAbstractInputPort(
                "executor_state", AbstractValue.Make(ExecutorState(((0.0, 0.0, 0.0, 0.0),)))
            )
            self._initial_library = library or RuleLibrary()
            self._library_state = self.DeclareAbstractState(
                AbstractValue.Make(self._initial_library)
            )
            self.episode_log_input = self.DeclareAbstractInputPort(
                "episode_log", AbstractValue.Make(EpisodeLog())
            )
            self._learning_state = self.DeclareAbstractState(AbstractValue.Make(LearningLog()))
            if self._refine and refine_from == "resting":
                self.estimator_state_input = self.DeclareAbstractInputPort(
                    "estimator_state", AbstractValue.Make(EstimatorState())
                )
            self.DeclarePeriodicUnrestrictedUpdateEvent(period, period / 2, self._learn)
            self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
            self.rule_library_output = self.DeclareStateOutputPort(
                "rule_library", self._library_state
            )
            prerequisites.add(self.abstract_state_ticket(self._library_state))
        self.push_command_output = self.DeclareAbstractOutputPort(
            "push_command",
            lambda: AbstractValue.Make(PushCommand(None, (0.0, 0.0, 0.0))),
            self._calc_command,
            prerequisites_of_calc=prerequisites,
        )

    @property
    def controller_names(self) -> tuple[str, ...]:
        return (CONTEXT,) if self._context_controller is not None else tuple(self._controllers)

    @property
    def controllers(self) -> Mapping[str, Controller]:
        """The free-space controllers by name (read-only; in local-context
        mode, the one the context controller falls back on)."""
        return MappingProxyType(self._controllers)

    @property
    def initial_library(self) -> RuleLibrary | None:
        """The rules known at the start (local-context mode)."""
        return self._initial_library if self._library_state is not None else None

    @property
    def context_controller(self) -> ContextController | None:
        return self._context_controller

    def library(self, context) -> RuleLibrary:
        """The rule library in ``context`` (local-context mode)."""
        return context.get_abstract_state(self._library_state).get_value()

    def learning_log(self, context) -> LearningLog:
        """What has been learnt so far in ``context`` (local-context mode)."""
        return context.get_abstract_state(self._learning_state).get_value()

    def choose(self, context_bits: np.ndarray) -> str:
        """The controller's name for a context (fixed-rule mode)."""
        if self._context_controller is not None:
            return CONTEXT
        return self._rules.get(context_code(context_bits), self._default)

    def context_key(self, estimate: np.ndarray, context_bits: np.ndarray) -> ContextKey:
        return self._context_controller.key(context_code(context_bits), float(estimate[2]))

    def command(
        self,
        estimate: np.ndarray,
        segment: Segment,
        context_bits: np.ndarray,
        time: float,
        library: RuleLibrary | None = None,
        world: int = 0,
    ) -> PushCommand:
        """The command for these inputs (what the output port holds), in
        world ``world`` (which pushes can be made depends on its obstacles)."""
        availability = self.world_parts(world)[0]
        pose = align_angle(estimate, segment.start[2])
        code = context_code(context_bits)
        if self._context_controller is not None:
            key = self.context_key(estimate, context_bits)
            library = library or RuleLibrary()
            if self._context_controller.needs_rule(library, key):
                return PushCommand(None, tuple(map(float, pose)), CONTEXT, code, str(key))
            decision = self._context_controller.decide(library, key, pose, segment, availability)
            return PushCommand(decision.action, tuple(map(float, pose)), CONTEXT, code,
                               str(key), decision.predicted_trap, decision.outcomes,
                               decision.row, decision.scale)  # fmt: skip
        name = self.choose(context_bits)
        rng = stream_rng(self._seed, Stream.CONTROLLER, int(round(time / self._period)))
        controller = self._controllers[name]
        if isinstance(controller, LearnedController):
            available = None
            if availability is not None:
                available = availability(controller.table.actions, pose)
            row, alpha = controller.choice(pose, segment, available)
            action = controller.table.actions[row].scaled(alpha)
            outcomes = predicted_outcomes(controller.table, row, alpha)
            return PushCommand(action, tuple(map(float, pose)), name, code, outcomes=outcomes)
        action = controller.act(pose, segment, rng)
        return PushCommand(action, tuple(map(float, pose)), name, code)

    def _calc_command(self, context, output) -> None:
        output.set_value(
            self.command(
                self.estimated_pose_input.Eval(context),
                self.segment_input.Eval(context),
                self.context_input.Eval(context),
                context.get_time(),
                self.library(context) if self._library_state is not None else None,
                world_index(self.world_input, context),
            )
        )

    def world_parts(self, world: int) -> tuple:
        """``(availability, learner)`` in world ``world`` (the ones this
        system was built with in the first world, or without ``in_world``)."""
        if not world or self._in_world is None:
            return self._availability, self._learner
        return self._in_world(world)

    def _initialize(self, context, state) -> None:
        state.get_mutable_abstract_state(self._library_state).set_value(self._initial_library)
        state.get_mutable_abstract_state(self._learning_state).set_value(LearningLog())

    def refined(self, library: RuleLibrary, log: LearningLog, executor: ExecutorState,
                estimate: np.ndarray, time: float = 0.0,
                resting: EstimatorState | None = None) -> tuple[RuleLibrary, LearningLog]:  # fmt: skip
        """The library and log once the pushes over have refined their rules
        (``time``: now, recorded in :attr:`LearningLog.checks`).

        Called when no push is under way, so the executor's last push
        (busy until its next update) is over and ``estimate`` (at rest) is
        where it left the part. How a push's observed displacement is
        measured (``refine_from``):

        * ``estimate``: the estimate's move from the pose the push was
          chosen for to ``estimate``, judged at once;
        * ``resting``: the move of the mean sensor reading from the rest
          before the push to the rest after it (``resting``, the pose
          estimator's state: :func:`~drake_push.sim.pose_estimator.resting_mean`),
          judged once the rest after it is over (the next push has started
          pressing), so a push is judged one push later. Neither mean holds
          a prediction; with the paper's 1 cm sensor and about eight
          readings a rest, each is within about 2 mm per axis.

        Either way, in the part frame at the push's start (angles aligned),
        it refines the rule's row (:meth:`RuleLibrary.refined`). Pushes of
        the free-space table, of a behaviour, blocked ones, and any earlier
        push not judged in time (or, from rests, a rest without a reading)
        are not used.
        """
        done = executor.pushes + (1 if executor.busy else 0)
        if self._refine_from == "resting":
            # Push j's rest after it is over once push j + 1 has started.
            judge, judged_now = list(range(log.judged, done - 1)), done - 1
        else:
            judge, judged_now = [done - 1], done
        if judged_now <= log.judged:
            return library, log
        log = dataclasses.replace(log, judged=judged_now)
        for j in judge:
            record = executor.log[j]
            if record.blocked or record.row < 0 or not record.rule:
                continue
            rule = next((r for r in library.rules if str(r.key) == record.rule), None)
            if rule is None or record.row >= len(rule.table.actions):
                continue
            if self._refine_from == "resting":
                before = None if resting is None else resting_mean(resting, j)
                after = None if resting is None else resting_mean(resting, j + 1)
                if before is None or after is None:
                    continue
                observed = displacement_in_frame(before[0], after[0])
                judged = float(executor.log[j + 1].pressing[0])
            else:
                observed = displacement_in_frame(record.pose_estimate, estimate)
                judged = float(time)
            weight = self._context_controller.free.rotation_weight
            error = prediction_error(
                rule, record.row, observed, record.scale, rotation_weight=weight
            )
            predicted = record.scale * rule.table.mean[record.row]
            library = library.refined(rule.key, record.row, observed, record.scale)
            entry = (j, record.rule, int(record.row), float(error))
            check = (float(record.time), judged, *map(float, predicted))
            log = dataclasses.replace(
                log, refinements=log.refinements + (entry,), checks=log.checks + (check,)
            )
        return library, log

    def _learn(self, context, state) -> None:
        """``learn_rule`` for the sensed context if it has no rule, or if
        its rule is to be learnt again (a stuck state just met, the rule
        learnt elsewhere), when the executor is about to ask for a push."""
        executor = self.executor_state_input.Eval(context)
        if context.get_time() < executor.end_time - self._period / 2:
            return  # a push is under way: contexts met mid-push are not acted in
        estimate = np.array(self.estimated_pose_input.Eval(context), dtype=np.float64)
        key = self.context_key(estimate, self.context_input.Eval(context))
        learner = self.world_parts(world_index(self.world_input, context))[1]
        library = self.library(context)
        log = self.learning_log(context)
        if self._refine:
            resting = (
                self.estimator_state_input.Eval(context) if self._refine_from == "resting" else None
            )
            library, log = self.refined(
                library, log, executor, estimate, context.get_time(), resting
            )
            state.get_mutable_abstract_state(self._library_state).set_value(library)
            state.get_mutable_abstract_state(self._learning_state).set_value(log)
        if self._context_controller.needs_rule(library, key):
            rule = learner(key, estimate)
            self.learnt_rules.append(rule)
            state.get_mutable_abstract_state(self._library_state).set_value(library.with_rule(rule))
            state.get_mutable_abstract_state(self._learning_state).set_value(log.learnt(rule))
            return
        if self._relearning is None or not self.episode_log_input.HasValue(context):
            return
        stuck = len(self.episode_log_input.Eval(context).stuck)
        if stuck == log.stuck_seen:
            return
        log = dataclasses.replace(log, stuck_seen=stuck)
        old = library.find_control(key)
        if old is not None and key not in log.relearnt and self._relearning.stale(old, estimate):
            rule = dataclasses.replace(learner(key, estimate), relearnt=old.relearnt + 1)
            self.learnt_rules.append(rule)
            state.get_mutable_abstract_state(self._library_state).set_value(library.with_rule(rule))
            log = dataclasses.replace(log.learnt(rule), relearnt=log.relearnt + (key,))
        state.get_mutable_abstract_state(self._learning_state).set_value(log)
