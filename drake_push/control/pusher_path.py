"""The pusher's path for one push: where it lowers, how it closes in, where
it backs off, and whether the push can be made at all.

Each push: from where the pusher is, move (low if the straight way is clear
of the estimated part and the obstacles, else lifted to ``lift_height``) to
the approach point, at least ``APPROACH`` behind the action's contact point
along the push and ``sensing_margin`` (the sensing error plus a little)
clear of the estimated part, so that it cannot land on the true one; lower
to ``push_height``; close in at travel speed to ``sensing_margin`` short of
the estimated contact, then at push speed drive on through the push's
length, along the action's direction turned by an error uniform in
``[-direction_noise, direction_noise]`` (``default_rng([seed, 3, k])`` for
push ``k``), and back off ``RETRACT`` plus the sensing margin. The pusher is
placed by the *estimated* pose, so it touches the true part wherever it
meets it. A push whose approach point is in an obstacle or a rim, or has no
clear start behind the part, is *blocked*: the pusher waits 0.1 s instead.

The push executor (:class:`drake_push.sim.push_executor.PushExecutor`)
drives the pusher along these paths; the trials
(:class:`drake_push.sim.trials.TrialLearner`) ask the same function which
pushes can be made from a pose.

Frames: ``W`` the world, ``P`` the part (at the estimated pose); ``p_WX`` is
point ``X`` in the world, ``u_P`` a direction in the part's frame,
``R_WP`` the part's orientation.

Pure numpy; imports no pydrake.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from drake_push.control.actions import boundary_distance
from drake_push.control.records import PushCommand, PushRecord, Waypoint
from drake_push.mechanics.pusher import pusher_start
from drake_push.polygon import Polygon, rotation
from drake_push.streams import Stream, stream_rng

#: How far behind the contact point a push starts at least (m), as in the
#: rollout; further (in steps of APPROACH_STEP, up to MAX_APPROACH) until the
#: pusher clears the estimated part by the sensing margin.
APPROACH = 0.015
APPROACH_STEP = 0.005
MAX_APPROACH = 0.15
#: How far the pusher backs off after a push (m), beyond the sensing margin:
#: far enough that a low move along the part clears it (see clear_path).
RETRACT = 0.008
#: Pause at the corners of the pusher's path (s), so the PD settles.
DWELL = 0.04
#: How long a blocked push waits in place (s).
BLOCKED_WAIT = 0.1
#: After a push's end the part is at rest this soon (s): the PD's lag
#: closes within it. :attr:`PushRecord.pressing
#: <drake_push.control.records.PushRecord.pressing>` ends here.
SETTLE = 0.02


@dataclass(frozen=True)
class PusherPathSettings:
    """What the pusher's paths depend on besides the command: the scene,
    the pusher and the noise.

    Attributes:
        part: the part's footprint (part frame).
        obstacles: the obstacles' footprints (world frame).
        bounds: ``(xmin, ymin, xmax, ymax)`` inside the table's rims.
        pusher_radius: the pusher rod's radius (m).
        push_height: the pusher's bottom above the table when pushing (m).
        lift_height: the pusher's bottom when lifted clear of everything (m).
        push_speed: speed of the push from the estimated contact on (m/s).
        approach_speed: speed of the closing-in within the sensing margin,
            up to the estimated contact, where the true part may be met
            already (m/s; ``None``: ``push_speed``).
        travel_speed: speed of every other move (m/s).
        direction_noise: bound of the push-direction error (rad).
        clearance: a low move keeps this much more than the sensing margin
            from the estimated part (m).
        sensing_margin: how far from the estimated part the pusher is
            lowered (m): the sensing error plus a little.
        low_transit: ``False``: the pusher always lifts to travel (where the
            runner skips the moves clear of everything,
            :mod:`drake_push.sim.transit`, the lifted way costs almost no
            simulated time, while a low way round the part passes within the
            sensing margin of it and must be simulated).
        end_dwell: how long the pusher holds at the end of a push, touching
            the resting part, before it retracts (s): ``DWELL``, or longer
            so that a pose filter sees readings of the part at rest (within
            the sensing margin, the transit shortcut never skips it).
    """

    part: Polygon
    obstacles: tuple[Polygon, ...]
    bounds: tuple[float, float, float, float]
    pusher_radius: float
    push_height: float
    lift_height: float
    push_speed: float = 0.05
    travel_speed: float = 0.3
    direction_noise: float = float(np.radians(10.0))
    clearance: float = 0.003
    sensing_margin: float = 0.012
    low_transit: bool = True
    end_dwell: float = DWELL
    approach_speed: float | None = None

    def __post_init__(self):
        set_field = object.__setattr__  # normalised once, in the constructor
        set_field(self, "obstacles", tuple(self.obstacles))
        set_field(self, "bounds", tuple(float(b) for b in self.bounds))
        for name in ("pusher_radius", "push_height", "lift_height", "push_speed",
                     "travel_speed", "direction_noise", "clearance", "sensing_margin",
                     "end_dwell"):  # fmt: skip
            set_field(self, name, float(getattr(self, name)))
        set_field(self, "low_transit", bool(self.low_transit))
        closing = self.push_speed if self.approach_speed is None else self.approach_speed
        set_field(self, "approach_speed", float(closing))
        if len(self.bounds) != 4:
            raise ValueError(f"bounds must be (xmin, ymin, xmax, ymax), got {self.bounds}")
        if self.push_speed <= 0 or self.travel_speed <= 0 or self.approach_speed <= 0:
            raise ValueError("push_speed, approach_speed and travel_speed must be positive")

    @property
    def retract_distance(self) -> float:
        """How far the pusher backs off along the push after it (m)."""
        return RETRACT + self.sensing_margin


def direction_error(settings: PusherPathSettings, seed: int, index: int) -> float:
    """The push-direction error (rad) of push ``index`` of episode ``seed``:
    uniform in ``[-direction_noise, direction_noise]``, from
    ``stream_rng(seed, Stream.PUSH_DIRECTION, index)`` (a pure function of
    the seed and the push's index)."""
    rng = stream_rng(int(seed), Stream.PUSH_DIRECTION, int(index))
    return settings.direction_noise * rng.uniform(-1.0, 1.0)


def plan_pusher_path(
    settings: PusherPathSettings,
    command: PushCommand,
    here: npt.ArrayLike,
    *,
    seed: int,
    index: int = 0,
    time: float = 0.0,
) -> tuple[tuple[Waypoint, ...], PushRecord]:
    """The pusher's path for push ``index`` of ``command`` from position
    ``here`` (world ``(x, y, z)``), starting at ``time``.

    Args:
        settings: the scene, the pusher and the noise.
        command: the push (``command.action`` must not be ``None``) and the
            pose estimate the pusher is placed by.
        here: where the pusher is.
        seed, index: the episode's seed and the push's index, which draw the
            direction error (:func:`direction_error`).
        time: when the path starts (s).

    Returns:
        The ``(time, x, y, z)`` corners of the path (for a blocked push: a
        wait in place) and the push's :class:`PushRecord`.
    """
    action = command.action
    here = np.asarray(here)
    estimate = np.asarray(command.pose_estimate, dtype=np.float64)
    error = direction_error(settings, seed, index)
    length = float(np.linalg.norm(action.vector))
    u_P = rotation(error) @ (action.vector / max(length, 1e-12))
    p_PTouch, back, clear = push_approach(settings, action.point, u_P)
    R_WP = rotation(estimate[2])
    p_WApproach = estimate[:2] + R_WP @ (p_PTouch - back * u_P)
    p_WEnd = estimate[:2] + R_WP @ (p_PTouch + length * u_P)
    u_W = R_WP @ u_P
    p_WRetract = p_WEnd - settings.retract_distance * u_W
    p_WContact = estimate[:2] + R_WP @ action.point
    record = dict(
        time=time,
        action=action,
        controller=command.controller,
        context=command.context,
        rule=command.rule,
        predicted_trap=command.predicted_trap,
        outcomes=command.outcomes,
        row=command.row,
        scale=command.scale,
        pose_estimate=tuple(map(float, estimate)),
        direction_error=float(error),
        contact_point=(float(p_WContact[0]), float(p_WContact[1])),
        direction=(float(u_W[0]), float(u_W[1])),
    )
    low, high = settings.push_height, settings.lift_height
    if not (clear and reachable(settings, p_WApproach) and reachable(settings, p_WEnd)):
        wait = (time + BLOCKED_WAIT, *here)
        return ((time, *here), wait), PushRecord(**record, blocked=True, pressing=(time, time))
    corners = [here]
    lifted = (
        not settings.low_transit
        or here[2] > low + 1e-3
        or not clear_path(settings, here[:2], p_WApproach, estimate)
    )
    if lifted:
        corners += [
            np.array([here[0], here[1], high]),
            np.array([p_WApproach[0], p_WApproach[1], high]),
        ]
    corners.append(np.array([p_WApproach[0], p_WApproach[1], low]))
    waypoints = [(time, *map(float, here))]
    t = time
    for a, b in zip(corners[:-1], corners[1:]):
        t += max(np.linalg.norm(b - a) / settings.travel_speed, 0.02)
        waypoints.append((t, *map(float, b)))
    t += DWELL
    waypoints.append((t, *map(float, corners[-1])))
    pressing_from = t
    # Close in at travel speed while the disc clears the whole estimated
    # part by the sensing margin; from there on contact may come (on the
    # target edge or another: a notch's side), so: push speed.
    fast = fast_approach(settings, p_PTouch - back * u_P, u_P, back)
    if fast > 0:
        p_WSlow = estimate[:2] + R_WP @ (p_PTouch - (back - fast) * u_P)
        t += max(fast / settings.travel_speed, 0.02)
        waypoints.append((t, float(p_WSlow[0]), float(p_WSlow[1]), low))
        pressing_from = t
    closing = back - fast  # within the sensing margin, short of the estimated contact
    if settings.approach_speed != settings.push_speed and closing > 1e-9:
        p_WTouch = estimate[:2] + R_WP @ p_PTouch
        t += closing / settings.approach_speed
        waypoints.append((t, float(p_WTouch[0]), float(p_WTouch[1]), low))
        t += length / settings.push_speed
    else:
        t += (closing + length) / settings.push_speed
    waypoints.append((t, float(p_WEnd[0]), float(p_WEnd[1]), low))
    pressing_to = t + min(SETTLE, settings.end_dwell)
    t += settings.end_dwell
    waypoints.append((t, float(p_WEnd[0]), float(p_WEnd[1]), low))
    t += max(settings.retract_distance / settings.travel_speed, 0.02)
    waypoints.append((t, float(p_WRetract[0]), float(p_WRetract[1]), low))
    pressing = (pressing_from, pressing_to)
    return tuple(waypoints), PushRecord(**record, lifted=lifted, pressing=pressing)


def push_approach(
    settings: PusherPathSettings, point: np.ndarray, u_P: np.ndarray
) -> tuple[np.ndarray, float, bool]:
    """Where a push at contact ``point`` along ``u_P`` (part frame) starts:
    ``(p_PTouch, back, clear)``, the disc's centre at contact, how far
    behind it the pusher is lowered, and whether that start is clear.

    The pusher is lowered where the disc clears the *estimated* part by the
    sensing margin (so that it cannot land on the true part), at least
    ``APPROACH`` behind the contact and further in steps of
    ``APPROACH_STEP`` up to ``MAX_APPROACH``; and it must sweep from there
    to the contact without crossing the part (a start found beyond another
    of its edges, past a notch's side say, would drive the pusher through
    it). All in the part's frame: it does not depend on the pose.
    """
    part, radius = settings.part, settings.pusher_radius
    p_PTouch = pusher_start(part, np.asarray(point, dtype=np.float64)[None], radius)[0]
    back = APPROACH
    clear = False
    while back <= MAX_APPROACH:
        p_PCandidate = p_PTouch - back * u_P
        margin = boundary_distance(part, p_PCandidate[None])[0] - radius
        clear = margin >= settings.sensing_margin and not part.contains(p_PCandidate[None])[0]
        if clear:
            break
        back += APPROACH_STEP
    clear = clear and sweep_clear(settings, p_PCandidate, p_PTouch)
    return p_PTouch, back, bool(clear)


@dataclass(frozen=True)
class PushApproaches:
    """The nominal approach of every action of a set (no direction error),
    part frame: what of a push's feasibility does not depend on the pose.

    Attributes:
        clear: ``(A,)`` a clear start behind the part exists (:func:`push_approach`).
        approach: ``(A, 2)`` where the pusher is lowered (part frame).
        end: ``(A, 2)`` where the full-length push ends (part frame).
    """

    clear: np.ndarray
    approach: np.ndarray
    end: np.ndarray

    @classmethod
    def of(
        cls, settings: PusherPathSettings, points: np.ndarray, vectors: np.ndarray
    ) -> PushApproaches:
        """The approaches of the pushes at ``points`` (A, 2) by ``vectors`` (A, 2)."""
        count = len(points)
        clear = np.zeros(count, dtype=bool)
        approach, end = np.zeros((count, 2)), np.zeros((count, 2))
        for a in range(count):
            length = float(np.linalg.norm(vectors[a]))
            u_P = np.asarray(vectors[a], dtype=np.float64) / max(length, 1e-12)
            p_PTouch, back, clear[a] = push_approach(settings, points[a], u_P)
            approach[a] = p_PTouch - back * u_P
            end[a] = p_PTouch + length * u_P
        return cls(clear, approach, end)


def available_pushes(
    settings: PusherPathSettings, approaches: PushApproaches, estimate: npt.ArrayLike
) -> np.ndarray:
    """``(A,)`` whether each push of ``approaches`` can be made from the
    pose ``estimate``: exactly :func:`plan_pusher_path`'s test for a push
    without direction error (a clear start behind the part, and both the
    approach point and the full push's end reachable: inside the rims and
    clear of every obstacle), for all the actions at once. The executor
    still decides each push with its drawn direction error, so a push
    available here may be refused there (rarely: near an obstacle's edge).
    """
    estimate = np.asarray(estimate, dtype=np.float64)
    R_WP = rotation(estimate[2])
    p_WApproach = estimate[:2] + approaches.approach @ R_WP.T
    p_WEnd = estimate[:2] + approaches.end @ R_WP.T
    ok = approaches.clear.copy()
    if ok.any():
        ok[ok] = reachable_points(settings, p_WApproach[ok])
    if ok.any():
        ok[ok] = reachable_points(settings, p_WEnd[ok])
    return ok


class PushAvailability:
    """``availability(actions, estimate)``: :func:`available_pushes` for an
    action set, its pose-free part (:class:`PushApproaches`) computed once
    per action set and kept (a free-space table's, and each context rule's).
    """

    def __init__(self, settings: PusherPathSettings):
        self.settings = settings
        self._approaches: dict[int, tuple[object, PushApproaches]] = {}

    def __call__(self, actions, estimate: npt.ArrayLike) -> np.ndarray:
        kept = self._approaches.get(id(actions))
        if kept is None or kept[0] is not actions:
            kept = (actions, PushApproaches.of(self.settings, actions.points, actions.vectors))
            self._approaches[id(actions)] = kept  # the set is kept, so its id is not reused
        return available_pushes(self.settings, kept[1], estimate)


def fast_approach(
    settings: PusherPathSettings, p_PStart: np.ndarray, u_P: np.ndarray, back: float
) -> float:
    """How far (m) the disc can move from ``p_PStart`` along ``u_P`` (part
    frame), up to ``back``, while clearing the part by the sensing margin
    (sampled every millimetre)."""
    steps = np.arange(0.0, back + 1e-12, 0.001)
    points = p_PStart + steps[:, None] * u_P
    near = (
        boundary_distance(settings.part, points) < settings.pusher_radius + settings.sensing_margin
    )
    if not near.any():
        return float(back)
    first = int(np.argmax(near))
    return float(steps[first - 1]) if first > 0 else 0.0


def sweep_clear(settings: PusherPathSettings, p_PStart: np.ndarray, p_PTouch: np.ndarray) -> bool:
    """The disc moving from ``p_PStart`` to ``p_PTouch`` (part frame) stays
    outside the part until it touches it there."""
    count = max(2, int(np.ceil(np.linalg.norm(p_PTouch - p_PStart) / 0.001)) + 1)
    points = p_PStart + np.linspace(0.0, 1.0, count)[:, None] * (p_PTouch - p_PStart)
    distance = boundary_distance(settings.part, points)
    inside = settings.part.contains(points)
    return bool(np.all(distance >= settings.pusher_radius * (1 - 1e-6)) and not inside.any())


def reachable(settings: PusherPathSettings, p_W: np.ndarray) -> bool:
    """The pusher, lowered at ``p_W`` (world ``(x, y)``), is inside the
    table's rims and clear of every obstacle."""
    return bool(reachable_points(settings, np.asarray(p_W, dtype=np.float64)[None, :2])[0])


def reachable_points(settings: PusherPathSettings, p_W: np.ndarray) -> np.ndarray:
    """:func:`reachable` for each of the points ``p_W`` (M, 2), (M,)."""
    p_W = np.asarray(p_W, dtype=np.float64).reshape(-1, 2)
    xmin, ymin, xmax, ymax = settings.bounds
    r = settings.pusher_radius
    x, y = p_W[:, 0], p_W[:, 1]
    ok = (xmin + r <= x) & (x <= xmax - r) & (ymin + r <= y) & (y <= ymax - r)
    for obstacle in settings.obstacles:
        # Only points within the obstacle's box grown by r can touch it.
        low, high = obstacle.vertices.min(axis=0) - r, obstacle.vertices.max(axis=0) + r
        near = ok & np.all((p_W >= low) & (p_W <= high), axis=1)
        if near.any():
            q = p_W[near]
            ok[near] = ~obstacle.contains(q) & (boundary_distance(obstacle, q) >= r)
    return ok


def clear_path(
    settings: PusherPathSettings, p_WA: np.ndarray, p_WB: np.ndarray, estimate: np.ndarray
) -> bool:
    """Whether the pusher can move low from ``p_WA`` to ``p_WB``: every
    point of the way is reachable and clears the part at ``estimate`` by the
    sensing margin plus ``clearance`` (the true part may be that far off)
    (the two ends, where the pusher stands by the part, are not tested)."""
    p_WA, p_WB = np.asarray(p_WA[:2]), np.asarray(p_WB[:2])
    count = max(3, int(np.ceil(np.linalg.norm(p_WB - p_WA) / 0.003)) + 1)
    points_W = (p_WA + np.linspace(0.0, 1.0, count)[:, None] * (p_WB - p_WA))[1:-1]
    points_P = (points_W - estimate[:2]) @ rotation(estimate[2])  # into the part frame
    if settings.part.contains(points_P).any():
        return False
    # The true part may be the sensing error away from the estimate.
    margin = settings.pusher_radius + settings.sensing_margin + settings.clearance
    if (boundary_distance(settings.part, points_P) < margin).any():
        return False
    return all(reachable(settings, p) for p in points_W[:: max(1, count // 20)])


def interpolate(waypoints: Sequence[Waypoint], time: float) -> np.ndarray:
    """``[q; v]`` (6) of the piecewise linear path at ``time``: held at the
    first corner before it starts and at the last after it ends.

    Example:
        >>> path = ((0.0, 0.0, 0.0, 0.1), (2.0, 0.2, 0.0, 0.1))
        >>> interpolate(path, 1.0).round(3).tolist()
        [0.1, 0.0, 0.1, 0.1, 0.0, 0.0]
    """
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


__all__ = [
    "APPROACH",
    "APPROACH_STEP",
    "BLOCKED_WAIT",
    "DWELL",
    "MAX_APPROACH",
    "RETRACT",
    "PushApproaches",
    "PushAvailability",
    "PusherPathSettings",
    "available_pushes",
    "clear_path",
    "direction_error",
    "fast_approach",
    "interpolate",
    "plan_pusher_path",
    "push_approach",
    "reachable",
    "reachable_points",
    "sweep_clear",
]
