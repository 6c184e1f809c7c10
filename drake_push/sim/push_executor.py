"""The push executor: turns push commands into pusher set-points."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from drake_push.control.pusher_path import PusherPathSettings, interpolate, plan_pusher_path
from drake_push.control.records import ExecutorState, PushCommand, PushRecord, Waypoint
from drake_push.sim.world import tilt
from drake_push.sim.worlds import Worlds, declare_world_input, world_index

#: After a push cut short by the tilt guard the part is taken to rest this
#: long after the pusher has backed off (s): a tilted part falls back flat.
FALL_BACK = 0.1


class PushExecutor(LeafSystem):
    """Executes push commands with the pusher rod.

    Each push follows the path of
    :func:`~drake_push.control.pusher_path.plan_pusher_path`: lifted (or low,
    where the way is clear) to an approach point behind the contact, clear
    of the *estimated* part by ``sensing_margin``; lowered to
    ``push_height``; closing in, then pushing at ``push_speed`` along the
    action's direction turned by an error uniform in
    ``[-direction_noise, direction_noise]`` (``default_rng([seed, 3, k])``
    for push ``k``); and backing off. A push that cannot be made there is
    blocked: the pusher waits 0.1 s.

    With ``settings.low_transit`` false the pusher always lifts to travel: where the
    runner skips the moves clear of everything (:mod:`drake_push.sim.transit`),
    the lifted way costs almost no simulated time, while a low way round
    the part passes within the sensing margin of it and must be simulated.

    With a ``tilt_guard`` (rad), a push during which the part tilts further
    than that off the table is cut short: the pusher backs off along the
    push at once, by the retract distance, and the push is over (its record
    says ``tilt_stopped``). A part jammed against a wall rides up it, and a
    narrow one tips over its feet, under a push that carries on; backing
    off lets it fall back flat. The guard reads the part's pose, as a
    sensor that sees its top face would.

    Ports:
        input ``push_command``: a :class:`PushCommand` (abstract), read when
            the previous push is done.
        input ``body_poses``: the plant's body poses (with a tilt guard).
        input ``world``: which world the run is in (optional): with
            ``worlds``, each push is planned among that world's obstacles.
        output ``pusher_desired_state``: ``[x, y, z, vx, vy, vz]`` for the
            pusher's joints (the plant's PD follows it).
        output ``executor_state``: the :class:`ExecutorState` (abstract).

    State: one abstract :class:`ExecutorState`, changed in a periodic
    unrestricted update every ``period`` seconds.
    """

    def __init__(
        self,
        settings: PusherPathSettings,
        seed: int,
        initial_position: np.ndarray,
        period: float = 0.01,
        tilt_guard: float = 0.0,
        part_body_index: int | None = None,
        worlds: Worlds | None = None,
    ):
        """
        Args:
            settings: the scene, pusher and noise the paths depend on.
            seed: the episode's seed (the push-direction errors).
            initial_position: the pusher's ``(x, y, z)`` at the start.
            period: how often a finished push is followed by the next (s).
            tilt_guard: cut a push short when the part tilts further than
                this (rad); 0: never.
            part_body_index: the part's body (``body_poses`` index), needed
                with a tilt guard.
            worlds: the run's worlds, when its obstacles change.
        """
        super().__init__()
        if tilt_guard > 0 and part_body_index is None:
            raise ValueError("a tilt guard needs the part's body index")
        self._tilt_guard = float(tilt_guard)
        self._body = part_body_index
        self._settings = settings
        self._worlds = worlds
        self._seed = int(seed)
        p_WPusher = np.asarray(initial_position, dtype=np.float64)
        corner = (0.0, float(p_WPusher[0]), float(p_WPusher[1]), float(p_WPusher[2]))
        self._initial = ExecutorState((corner,))
        self.push_command_input = self.DeclareAbstractInputPort(
            "push_command", AbstractValue.Make(PushCommand(None, (0.0, 0.0, 0.0)))
        )
        self.body_poses_input = None
        if self._tilt_guard > 0:
            self.body_poses_input = self.DeclareAbstractInputPort(
                "body_poses", AbstractValue.Make([RigidTransform()])
            )
        self.world_input = declare_world_input(self)
        self._state = self.DeclareAbstractState(AbstractValue.Make(self._initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.executor_state_output = self.DeclareStateOutputPort("executor_state", self._state)
        self.pusher_desired_state_output = self.DeclareVectorOutputPort(
            "pusher_desired_state",
            BasicVector(6),
            self._calc_desired_state,
            prerequisites_of_calc={self.time_ticket(), self.abstract_state_ticket(self._state)},
        )

    def executor_state(self, context) -> ExecutorState:
        return context.get_abstract_state(self._state).get_value()

    def _initialize(self, context, state) -> None:
        state.get_mutable_abstract_state(self._state).set_value(self._initial)

    def skip_ahead(self, context, until: float) -> tuple[np.ndarray, np.ndarray]:
        """Cuts the current push's path at ``until``: from now on it goes
        on from where it would have been then, every later corner as much
        earlier. For a runner that places the pusher there itself rather
        than simulating the way (:mod:`drake_push.sim.transit`); the push's
        record gets the skipped time and path.

        Returns:
            The path's ``[x, y, z]`` and ``[vx, vy, vz]`` at ``until``.
        """
        state = self.executor_state(context)
        now = context.get_time()
        shift = until - now
        desired = interpolate(state.waypoints, until)
        corners = [interpolate(state.waypoints, now)[:3]]
        corners += [np.asarray(w[1:]) for w in state.waypoints if now < w[0] < until]
        corners.append(desired[:3])
        later = tuple((w[0] - shift, *w[1:]) for w in state.waypoints if w[0] > until)
        waypoints = ((now, *map(float, desired[:3])),) + later
        last = state.log[-1]
        record = dataclasses.replace(
            last,
            skipped_s=last.skipped_s + shift,
            skipped_path=tuple(tuple(map(float, c)) for c in corners),
            # A skip ends before the pusher can touch the part.
            pressing=(max(now, last.pressing[0] - shift), max(now, last.pressing[1] - shift)),
        )
        new = dataclasses.replace(state, waypoints=waypoints, log=state.log[:-1] + (record,))
        context.get_mutable_abstract_state(self._state).set_value(new)
        return desired[:3], desired[3:]

    def _calc_desired_state(self, context, output) -> None:
        output.SetFromVector(
            interpolate(self.executor_state(context).waypoints, context.get_time())
        )

    def _update(self, context, state) -> EventStatus | None:
        current: ExecutorState = context.get_abstract_state(self._state).get_value()
        time = context.get_time()
        if time < current.end_time - 1e-9:
            if not self.guard_trips(context, current, time):
                # Most ticks: a push under way. Saying so spares Drake
                # copying the state back (about 10 us a tick).
                return EventStatus.DidNothing()
            state.get_mutable_abstract_state(self._state).set_value(self.cut_short(current, time))
            return None
        pushes = current.pushes + (1 if current.busy else 0)
        command: PushCommand = self.push_command_input.Eval(context)
        if command.action is None:
            new = ExecutorState(current.waypoints[-1:], pushes, False, current.log)
        else:
            p_WPusher = np.asarray(current.waypoints[-1][1:])
            settings = self.settings_in(world_index(self.world_input, context))
            waypoints, record = self.plan_push(command, pushes, p_WPusher, time, settings)
            new = ExecutorState(waypoints, pushes, True, current.log + (record,))
        state.get_mutable_abstract_state(self._state).set_value(new)

    def guard_trips(self, context, current: ExecutorState, time: float) -> bool:
        """Whether the push under way is to be cut short by the guard."""
        if self._tilt_guard <= 0 or not current.busy or not current.log:
            return False
        record = current.log[-1]
        if record.blocked or record.tilt_stopped or time < record.pressing[0]:
            return False
        X_WP = self.body_poses_input.Eval(context)[self._body]
        return tilt(X_WP) > self._tilt_guard

    def cut_short(self, current: ExecutorState, time: float) -> ExecutorState:
        """The push under way, ended at ``time``: the pusher backs off along
        it by the retract distance, at travel speed."""
        record = current.log[-1]
        here = interpolate(current.waypoints, time)[:3]
        u = np.array([record.direction[0], record.direction[1], 0.0])
        back = here - self._settings.retract_distance * u
        done = time + max(self._settings.retract_distance / self._settings.travel_speed, 0.02)
        waypoints = ((time, *map(float, here)), (done, *map(float, back)))
        record = dataclasses.replace(
            record, tilt_stopped=True, outcomes=(), row=-1,
            pressing=(record.pressing[0], done + FALL_BACK),
        )  # fmt: skip
        return dataclasses.replace(current, waypoints=waypoints, log=current.log[:-1] + (record,))

    def plan_push(
        self, command: PushCommand, index: int, here: np.ndarray, time: float,
        settings: PusherPathSettings | None = None,
    ) -> tuple[tuple[Waypoint, ...], PushRecord]:  # fmt: skip
        """The pusher's path for push ``index`` from position ``here``
        (:func:`~drake_push.control.pusher_path.plan_pusher_path`), among
        the obstacles of ``settings`` (default: the first world's)."""
        return plan_pusher_path(
            settings or self._settings, command, here, seed=self._seed, index=index, time=time
        )

    @property
    def settings(self) -> PusherPathSettings:
        """What the pusher's paths depend on besides the commands (in the
        first world: :meth:`settings_in` for the others)."""
        return self._settings

    def settings_in(self, world: int) -> PusherPathSettings:
        """:attr:`settings` with world ``world``'s obstacles."""
        if not world or self._worlds is None:
            return self._settings
        return self._worlds.extra(
            "pusher_path", world,
            lambda parts: dataclasses.replace(
                self._settings, obstacles=[o.polygon for o in parts.obstacles]
            ),
        )  # fmt: skip

    @property
    def sensing_margin(self) -> float:
        """How far from the estimated part the pusher is lowered (m)."""
        return self._settings.sensing_margin

    @property
    def retract_distance(self) -> float:
        """How far the pusher backs off along the push after it (m)."""
        return self._settings.retract_distance
