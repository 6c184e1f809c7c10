"""The push executor: turns push commands into pusher set-points."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_push.control.actions import Action, boundary_distance
from drake_push.mechanics.pusher import pusher_start
from drake_push.polygon import Polygon, rotation
from drake_push.sim.switching_controller import PushCommand
from drake_push.streams import Stream, stream_rng

#: How far behind the contact point a push starts at least (m), as in the
#: rollout; further (in steps of APPROACH_STEP, up to MAX_APPROACH) until the
#: pusher clears the estimated part by the sensing margin.
APPROACH = 0.015
APPROACH_STEP = 0.005
MAX_APPROACH = 0.15
#: How far the pusher backs off after a push (m), beyond the sensing margin:
#: far enough that a low move along the part clears it (see _clear_path).
RETRACT = 0.008
#: Pause at the corners of the pusher's path (s), so the PD settles.
DWELL = 0.04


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


@dataclass(frozen=True)
class ExecutorState:
    """The executor's state.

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

    waypoints: tuple[tuple[float, float, float, float], ...]
    pushes: int = 0
    busy: bool = False
    log: tuple[PushRecord, ...] = ()

    @property
    def end_time(self) -> float:
        return self.waypoints[-1][0]


def interpolate(waypoints: Sequence[tuple[float, float, float, float]], time: float) -> np.ndarray:
    """``[q; v]`` (6) of the piecewise linear path at ``time``."""
    if time >= waypoints[-1][0]:
        return np.concatenate([waypoints[-1][1:], np.zeros(3)])
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        if time < b[0]:
            if time < a[0]:
                return np.concatenate([a[1:], np.zeros(3)])
            span = b[0] - a[0]
            s = (time - a[0]) / span
            qa, qb = np.asarray(a[1:]), np.asarray(b[1:])
            return np.concatenate([qa + s * (qb - qa), (qb - qa) / span])
    return np.concatenate([waypoints[-1][1:], np.zeros(3)])


class PushExecutor(LeafSystem):
    """Executes push commands with the pusher rod.

    Each push: from where the pusher is, move (low if the straight way is
    clear of the estimated part and the obstacles, else lifted to
    ``lift_height``) to the approach point, at least ``APPROACH`` behind the
    action's contact point along the push and ``sensing_margin`` (the
    sensing error plus a little) clear of the estimated part, so that it
    cannot land on the true one; lower to ``push_height``; close in at
    travel speed to ``sensing_margin`` short of the estimated contact, then
    at push speed drive on through the push's length, along the action's
    direction turned by an error uniform in
    ``[-direction_noise, direction_noise]`` (``default_rng([seed, 3, k])``
    for push ``k``), and back off ``RETRACT`` plus the sensing margin. The pusher is placed by the
    *estimated* pose, so it touches the true part wherever it meets it.

    With ``low_transit=False`` the pusher always lifts to travel: where the
    runner skips the moves clear of everything (:mod:`drake_push.sim.transit`),
    the lifted way costs almost no simulated time, while a low way round
    the part passes within the sensing margin of it and must be simulated.

    Ports:
        input ``push_command``: a :class:`PushCommand` (abstract), read when
            the previous push is done.
        output ``pusher_desired_state``: ``[x, y, z, vx, vy, vz]`` for the
            pusher's joints (the plant's PD follows it).
        output ``executor_state``: the :class:`ExecutorState` (abstract).

    State: one abstract :class:`ExecutorState`, changed in a periodic
    unrestricted update every ``period`` seconds.
    """

    def __init__(
        self,
        polygon: Polygon,
        obstacles: Sequence[Polygon],
        bounds: tuple[float, float, float, float],
        pusher_radius: float,
        seed: int,
        initial_position: np.ndarray,
        push_height: float,
        lift_height: float,
        push_speed: float = 0.05,
        travel_speed: float = 0.3,
        direction_noise: float = np.radians(10.0),
        clearance: float = 0.003,
        period: float = 0.01,
        sensing_margin: float = 0.012,
        low_transit: bool = True,
    ):
        super().__init__()
        self._low_transit = bool(low_transit)
        self._polygon = polygon
        self._obstacles = tuple(obstacles)
        self._bounds = bounds
        self._radius = float(pusher_radius)
        self._seed = int(seed)
        self._push_height = float(push_height)
        self._lift_height = float(lift_height)
        self._push_speed = float(push_speed)
        self._travel_speed = float(travel_speed)
        self._direction_noise = float(direction_noise)
        self._clearance = float(clearance)
        self._sensing_margin = float(sensing_margin)
        q0 = np.asarray(initial_position, dtype=np.float64)
        self._initial = ExecutorState(((0.0, float(q0[0]), float(q0[1]), float(q0[2])),))
        self.push_command_input = self.DeclareAbstractInputPort(
            "push_command", AbstractValue.Make(PushCommand(None, (0.0, 0.0, 0.0)))
        )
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
        record = dataclasses.replace(
            state.log[-1],
            skipped_s=state.log[-1].skipped_s + shift,
            skipped_path=tuple(tuple(map(float, c)) for c in corners),
        )
        new = dataclasses.replace(state, waypoints=waypoints, log=state.log[:-1] + (record,))
        context.get_mutable_abstract_state(self._state).set_value(new)
        return desired[:3], desired[3:]

    def _calc_desired_state(self, context, output) -> None:
        output.SetFromVector(
            interpolate(self.executor_state(context).waypoints, context.get_time())
        )

    def _update(self, context, state) -> None:
        current: ExecutorState = context.get_abstract_state(self._state).get_value()
        time = context.get_time()
        if time < current.end_time - 1e-9:
            return
        pushes = current.pushes + (1 if current.busy else 0)
        command: PushCommand = self.push_command_input.Eval(context)
        if command.action is None:
            new = ExecutorState(current.waypoints[-1:], pushes, False, current.log)
        else:
            here = np.asarray(current.waypoints[-1][1:])
            waypoints, record = self.plan_push(command, pushes, here, time)
            new = ExecutorState(waypoints, pushes, True, current.log + (record,))
        state.get_mutable_abstract_state(self._state).set_value(new)

    def plan_push(
        self, command: PushCommand, index: int, here: np.ndarray, time: float
    ) -> tuple[tuple[tuple[float, float, float, float], ...], PushRecord]:
        """The pusher's path for push ``index`` from position ``here``."""
        action = command.action
        estimate = np.asarray(command.pose_estimate, dtype=np.float64)
        rng = stream_rng(self._seed, Stream.PUSH_DIRECTION, index)
        error = self._direction_noise * rng.uniform(-1.0, 1.0)
        polygon, radius = self._polygon, self._radius
        length = float(np.linalg.norm(action.vector))
        u = rotation(error) @ (action.vector / max(length, 1e-12))
        touching = pusher_start(polygon, action.point[None], radius)[0]
        # Lower where the disc clears the *estimated* part by the sensing
        # margin, so that it cannot land on the true part.
        back = APPROACH
        clear = False
        while back <= MAX_APPROACH:
            candidate = touching - back * u
            margin = boundary_distance(polygon, candidate[None])[0] - radius
            clear = margin >= self._sensing_margin and not polygon.contains(candidate[None])[0]
            if clear:
                break
            back += APPROACH_STEP
        # The disc must sweep from there to the contact without crossing the
        # (estimated) part: a start found beyond another of its edges (past
        # a notch's side, say) would drive the pusher through it.
        clear = clear and self._sweep_clear(candidate, touching)
        R = rotation(estimate[2])
        start = estimate[:2] + R @ (touching - back * u)
        end = estimate[:2] + R @ (touching + length * u)
        u_world = R @ u
        retract = end - self.retract_distance * u_world
        contact = estimate[:2] + R @ action.point
        record = dict(
            time=time,
            action=action,
            controller=command.controller,
            context=command.context,
            rule=command.rule,
            predicted_trap=command.predicted_trap,
            pose_estimate=tuple(map(float, estimate)),
            direction_error=float(error),
            contact_point=(float(contact[0]), float(contact[1])),
            direction=(float(u_world[0]), float(u_world[1])),
        )
        low, high = self._push_height, self._lift_height
        if not (clear and self._reachable(start) and self._reachable(end)):
            wait = (time + 0.1, *here)
            return ((time, *here), wait), PushRecord(**record, blocked=True)
        corners = [here]
        lifted = (
            not self._low_transit
            or here[2] > low + 1e-3
            or not self._clear_path(here[:2], start, estimate)
        )
        if lifted:
            corners += [np.array([here[0], here[1], high]), np.array([start[0], start[1], high])]
        corners.append(np.array([start[0], start[1], low]))
        waypoints = [(time, *map(float, here))]
        t = time
        for a, b in zip(corners[:-1], corners[1:]):
            t += max(np.linalg.norm(b - a) / self._travel_speed, 0.02)
            waypoints.append((t, *map(float, b)))
        t += DWELL
        waypoints.append((t, *map(float, corners[-1])))
        # Close in at travel speed while the disc clears the whole estimated
        # part by the sensing margin; from there on contact may come (on the
        # target edge or another: a notch's side), so: push speed.
        fast = self._fast_approach(touching - back * u, u, back)
        if fast > 0:
            slow = estimate[:2] + R @ (touching - (back - fast) * u)
            t += max(fast / self._travel_speed, 0.02)
            waypoints.append((t, float(slow[0]), float(slow[1]), low))
        t += (back - fast + length) / self._push_speed
        waypoints.append((t, float(end[0]), float(end[1]), low))
        t += DWELL
        waypoints.append((t, float(end[0]), float(end[1]), low))
        t += max(self.retract_distance / self._travel_speed, 0.02)
        waypoints.append((t, float(retract[0]), float(retract[1]), low))
        return tuple(waypoints), PushRecord(**record, lifted=lifted)

    def _fast_approach(self, start: np.ndarray, u: np.ndarray, back: float) -> float:
        """How far (m) the disc can move from ``start`` along ``u`` (part
        frame) while clearing the part by the sensing margin."""
        steps = np.arange(0.0, back + 1e-12, 0.001)
        points = start + steps[:, None] * u
        near = boundary_distance(self._polygon, points) < self._radius + self._sensing_margin
        if not near.any():
            return float(back)
        first = int(np.argmax(near))
        return float(steps[first - 1]) if first > 0 else 0.0

    def _sweep_clear(self, start: np.ndarray, touching: np.ndarray) -> bool:
        """The disc moving from ``start`` to ``touching`` (part frame) stays
        outside the part until it touches it there."""
        count = max(2, int(np.ceil(np.linalg.norm(touching - start) / 0.001)) + 1)
        points = start + np.linspace(0.0, 1.0, count)[:, None] * (touching - start)
        distance = boundary_distance(self._polygon, points)
        inside = self._polygon.contains(points)
        return bool(np.all(distance >= self._radius * (1 - 1e-6)) and not inside.any())

    @property
    def sensing_margin(self) -> float:
        """How far from the estimated part the pusher is lowered (m)."""
        return self._sensing_margin

    @property
    def retract_distance(self) -> float:
        """How far the pusher backs off along the push after it (m)."""
        return RETRACT + self._sensing_margin

    def _reachable(self, point: np.ndarray) -> bool:
        """The pusher, lowered at ``point``, is inside the table's rims and
        clear of every obstacle."""
        xmin, ymin, xmax, ymax = self._bounds
        r = self._radius
        if not (xmin + r <= point[0] <= xmax - r and ymin + r <= point[1] <= ymax - r):
            return False
        for obstacle in self._obstacles:
            if obstacle.contains(point[None])[0] or boundary_distance(obstacle, point[None])[0] < r:
                return False
        return True

    def _clear_path(self, a: np.ndarray, b: np.ndarray, estimate: np.ndarray) -> bool:
        """Whether the pusher can move low from ``a`` to ``b``: every point
        of the way is reachable and clears the estimated part by the sensing
        margin plus ``clearance`` (the true part may be that far off)
        (the two ends, where the pusher stands by the part, are not tested)."""
        a, b = np.asarray(a[:2]), np.asarray(b[:2])
        count = max(3, int(np.ceil(np.linalg.norm(b - a) / 0.003)) + 1)
        points = (a + np.linspace(0.0, 1.0, count)[:, None] * (b - a))[1:-1]
        local = (points - estimate[:2]) @ rotation(estimate[2])  # into the part frame
        if self._polygon.contains(local).any():
            return False
        # The true part may be the sensing error away from the estimate.
        margin = self._radius + self._sensing_margin + self._clearance
        if (boundary_distance(self._polygon, local) < margin).any():
            return False
        return all(self._reachable(p) for p in points[:: max(1, count // 20)])
