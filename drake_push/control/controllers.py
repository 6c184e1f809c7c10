"""The three free-space controllers: hand-coded, geometric and learned.

Each follows a :class:`~drake_push.planning.types.Segment` (a straight run in
C-space, world frame) and answers one question, ``act(pose_estimate,
segment, rng) -> Action``: which push to make next. They keep no mutable
state (a Drake system can call them from its Context), so the same inputs
give the same push.

All three aim at the same *wanted motion*: the part's displacement, in its
own frame, from the estimated pose to the point one step (a push length, in
C-space with rotation weighted by the part's radius of gyration) further
along the segment than the estimate's projection onto it (see
:func:`wanted_motion`).

* :class:`HandCodedController`: three behaviours, translate along the
  segment (push through the centre of mass), rotate clockwise, rotate
  counter-clockwise (push far from the centre of mass along an edge
  normal), picked by the orientation error.
* :class:`GeometricController`: the line through the centre of mass opposite
  to the wanted translation picks the edge furthest along it; Mason's rule
  (Mason 1986) picks a point on that edge whose push gives the wanted sense
  of rotation; a short push; if no point works, the adjacent edges are
  tried.
* :class:`LearnedController`: inverts a forward table (the outcomes of the
  action set under sampled pressure distributions) with the distance
  function stated in its docstring.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from drake_push.angles import align_angle
from drake_push.control.actions import (
    Action,
    ActionSet,
    ForwardTable,
    generate_actions,
    reachable,
)
from drake_push.mechanics.mason import CCW, CW, UNDETERMINED, rotation_sense
from drake_push.mechanics.pusher import PUSHER_RADIUS
from drake_push.planning.types import Segment
from drake_push.polygon import Polygon, rotation

#: Behaviours of the hand-coded controller.
TRANSLATE = "translate"
ROTATE_CW = "rotate_cw"
ROTATE_CCW = "rotate_ccw"


class Controller(Protocol):
    """What the rollout (and later a Drake system) needs from a controller."""

    def act(self, pose_estimate: np.ndarray, segment: Segment, rng: np.random.Generator) -> Action:
        """The next push for a part estimated at ``pose_estimate`` (x, y, theta)."""
        ...


def segment_progress(pose: np.ndarray, segment: Segment, rotation_weight: float) -> float:
    """Fraction in [0, 1] of the segment's point closest to ``pose`` (C-space
    with rotation weighted by ``rotation_weight`` metres per radian)."""
    w = np.array([1.0, 1.0, rotation_weight])
    delta = segment.delta * w
    length2 = float(delta @ delta)
    if length2 == 0.0:
        return 1.0
    return float(np.clip(((np.asarray(pose) - segment.start) * w) @ delta / length2, 0.0, 1.0))


def advance_segment(
    pose: np.ndarray,
    segments: Sequence[Segment],
    index: int,
    rotation_weight: float,
    tolerance: float,
    *,
    align: bool = True,
) -> tuple[int, np.ndarray]:
    """The segment to follow from ``pose``: the next one is taken while
    ``pose`` projects past the current segment's end, or lies within
    ``tolerance`` of it (C-space distance, rotation weighted by
    ``rotation_weight`` m/rad); the last segment is never left.

    Args:
        pose: ``(x, y, theta)``, e.g. a sensed estimate.
        segments: the path (world frame, unwrapped angles).
        index: the segment followed so far.
        rotation_weight: m/rad in the projection and the distance.
        tolerance: how near a segment's end counts as there (m).
        align: move ``pose``'s angle by whole turns to within pi of each
            segment's before comparing (sensed angles wrap); ``False`` for
            poses already on the path's turn (a rollout's, which are
            composed and never wrapped).

    Returns:
        The index of the segment to follow, and ``pose`` (with ``align``,
        aligned to that segment's start angle).

    >>> path = [Segment((0.0, 0.0, 0.0), (0.1, 0.0, 0.0)), Segment((0.1, 0.0, 0.0), (0.1, 0.1, 0.0))]
    >>> advance_segment(np.array([0.095, 0.0, 0.0]), path, 0, 0.05, 0.01)[0]
    1
    >>> advance_segment(np.array([0.05, 0.0, 2 * np.pi]), path, 0, 0.05, 0.01)[1].tolist()
    [0.05, 0.0, 0.0]
    """
    w = np.array([1.0, 1.0, rotation_weight])
    pose = np.asarray(pose, dtype=np.float64)
    if align:
        pose = align_angle(pose, segments[index].start[2])
    while index < len(segments) - 1:
        segment = segments[index]
        if align:
            pose = align_angle(pose, segment.end[2])
        near_end = np.linalg.norm((pose - segment.end) * w) <= tolerance
        if segment_progress(pose, segment, rotation_weight) >= 1.0 or near_end:
            index += 1
        else:
            break
    if align:
        pose = align_angle(pose, segments[index].start[2])
    return index, pose


def wanted_motion(
    pose: np.ndarray, segment: Segment, step: float, rotation_weight: float
) -> np.ndarray:
    """The displacement ``(dx, dy, dtheta)``, in the part frame at ``pose``,
    to the point ``step`` further along ``segment`` than ``pose``'s projection
    onto it (clamped at the segment's end)."""
    w = np.array([1.0, 1.0, rotation_weight])
    length = float(np.linalg.norm(segment.delta * w))
    s = segment_progress(pose, segment, rotation_weight)
    target = segment.point(min(1.0, s + step / length) if length > 0 else 1.0)
    world = target - np.asarray(pose, dtype=np.float64)
    local = rotation(pose[2]).T @ world[:2]
    return np.array([local[0], local[1], world[2]])


def _ray_exit(polygon: Polygon, origin: np.ndarray, direction: np.ndarray) -> tuple[int, float]:
    """The edge where the ray from ``origin`` along ``direction`` leaves the
    polygon for the last time, and the distance along the ray."""
    a = polygon.edges[:, 0]
    e = polygon.edges[:, 1] - a
    best_edge, best_t = -1, -np.inf
    for i in range(len(e)):
        # origin + t direction = a_i + s e_i
        m = np.array([[direction[0], -e[i, 0]], [direction[1], -e[i, 1]]])
        if abs(np.linalg.det(m)) < 1e-15:
            continue
        t, s = np.linalg.solve(m, a[i] - origin)
        if t > 0 and -1e-12 <= s <= 1 + 1e-12 and t > best_t:
            best_edge, best_t = i, t
    return best_edge, best_t


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z-component of the cross product of 2-vectors, broadcast."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _inward_normals(polygon: Polygon) -> np.ndarray:
    e = polygon.edges[:, 1] - polygon.edges[:, 0]
    n = np.stack([-e[:, 1], e[:, 0]], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _translation_push(
    polygon: Polygon, centre: np.ndarray, direction: np.ndarray, length: float
) -> Action:
    """A push through the centre of mass along ``direction``: the contact is
    where the line through the centre of mass leaves the part behind it."""
    edge, t = _ray_exit(polygon, centre, -direction)
    point = centre - t * direction
    return Action(float(point[0]), float(point[1]), *(length * direction).tolist())


@dataclass(frozen=True)
class HandCodedController:
    """Three behaviours and the rule that picks among them.

    The rule: with the orientation error ``e`` (the wanted motion's rotation)
    above ``+angle_band`` rotate counter-clockwise, below ``-angle_band``
    rotate clockwise, otherwise translate. Translating pushes through the
    centre of mass along the wanted translation. Rotating pushes along an
    edge's inward normal at one of the action set's points whose push turns
    the part the wanted way by Mason's rule, with a moment arm at least half
    the largest available, preferring the push most aligned with the wanted
    translation, ``rotation_push`` of the push length long (a full push near a
    corner turns the part several times the band and the rule oscillates).

    Args:
        polygon: the part (its centroid is the centre of mass).
        push_length: length of the translating pushes.
        angle_band: orientation error (rad) tolerated while translating.
        rotation_push: length of the rotating pushes, as a fraction of ``push_length``.
        mu_contact: pusher-part friction assumed by Mason's rule.
        pusher_radius: used to exclude unreachable points.
    """

    polygon: Polygon
    push_length: float = 0.02
    angle_band: float = 0.1
    rotation_push: float = 0.5
    mu_contact: float = 0.3
    pusher_radius: float = PUSHER_RADIUS
    _normal_actions: ActionSet = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        actions = generate_actions(
            self.polygon, 4, 1, 0.0, self.push_length, pusher_radius=self.pusher_radius
        )
        object.__setattr__(self, "_normal_actions", actions)

    @property
    def rotation_weight(self) -> float:
        return self.polygon.radius_of_gyration

    def behaviour(self, wanted: np.ndarray) -> str:
        """The rule: which behaviour the wanted motion calls for."""
        if wanted[2] > self.angle_band:
            return ROTATE_CCW
        if wanted[2] < -self.angle_band:
            return ROTATE_CW
        return TRANSLATE

    def act(self, pose_estimate: np.ndarray, segment: Segment, rng: np.random.Generator) -> Action:
        wanted = wanted_motion(pose_estimate, segment, self.push_length, self.rotation_weight)
        kind = self.behaviour(wanted)
        centre = self.polygon.centroid
        translation = wanted[:2]
        norm = float(np.linalg.norm(translation))
        direction = translation / norm if norm > 1e-12 else np.array([1.0, 0.0])
        if kind == TRANSLATE:
            return _translation_push(self.polygon, centre, direction, self.push_length)
        acts = self._normal_actions
        normals = acts.vectors / acts.push_length[:, None]
        sense = rotation_sense(acts.points, normals, normals, self.mu_contact, centre)
        wanted_sense = CCW if kind == ROTATE_CCW else CW
        arm = np.abs(_cross(acts.points - centre, normals))
        ok = (sense == wanted_sense) & (arm >= 0.5 * arm[sense == wanted_sense].max(initial=0))
        if not ok.any():
            return _translation_push(self.polygon, centre, direction, self.push_length)
        score = np.where(ok, normals @ direction, -np.inf)
        return acts[int(np.argmax(score))].scaled(self.rotation_push)


@dataclass(frozen=True)
class GeometricController:
    """The geometric rule.

    The ray from the centre of mass opposite to the wanted translation picks
    the edge where it last leaves the part (the edge furthest along it). On
    that edge, ``points_per_edge`` candidate points are pushed along the
    wanted translation (clipped to within ``max_angle`` of the edge's inward
    normal) and Mason's rule gives each one's sense of rotation. When the
    wanted rotation is within ``angle_band`` the point nearest the line
    through the centre of mass is taken (it translates); otherwise the points
    with the wanted sense, the one with the longest moment arm when the
    wanted rotation is large compared with the wanted translation (over the
    rotation weight), else the shortest. If the edge has no such point the
    adjacent edges are tried, then a push through the centre of mass. Pushes
    are short (``incremental`` of ``push_length``): the rule knows the sense
    of rotation, not its amount.
    """

    polygon: Polygon
    push_length: float = 0.02
    incremental: float = 0.5
    angle_band: float = 0.05
    mu_contact: float = 0.3
    max_angle: float = np.radians(60.0)
    points_per_edge: int = 9
    pusher_radius: float = PUSHER_RADIUS

    @property
    def rotation_weight(self) -> float:
        return self.polygon.radius_of_gyration

    def _candidates(self, edge: int, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.polygon.edges[edge]
        inward = _inward_normals(self.polygon)[edge]
        fractions = (np.arange(self.points_per_edge) + 0.5) / self.points_per_edge
        points = a + fractions[:, None] * (b - a)
        # Clip the push direction into the allowed fan about the normal.
        angle = np.arctan2(_cross(inward, direction), inward @ direction)
        angle = float(np.clip(angle, -self.max_angle, self.max_angle))
        c, s = np.cos(angle), np.sin(angle)
        push = np.array([c * inward[0] - s * inward[1], s * inward[0] + c * inward[1]])
        keep = reachable(self.polygon, points, self.pusher_radius)
        return points[keep], np.broadcast_to(push, (int(keep.sum()), 2))

    def act(self, pose_estimate: np.ndarray, segment: Segment, rng: np.random.Generator) -> Action:
        wanted = wanted_motion(pose_estimate, segment, self.push_length, self.rotation_weight)
        centre = self.polygon.centroid
        norm = float(np.linalg.norm(wanted[:2]))
        length = self.incremental * self.push_length
        if norm < 1e-9:
            direction = np.array([1.0, 0.0])
        else:
            direction = wanted[:2] / norm
        if abs(wanted[2]) <= self.angle_band * min(1.0, norm / self.push_length + 1e-9):
            return _translation_push(self.polygon, centre, direction, length)
        wanted_sense = CCW if wanted[2] > 0 else CW
        first, _ = _ray_exit(self.polygon, centre, -direction)
        count = len(self.polygon)
        large = abs(wanted[2]) * self.rotation_weight > 0.5 * norm
        for edge in (first, (first - 1) % count, (first + 1) % count):
            points, pushes = self._candidates(edge, direction)
            if len(points) == 0:
                continue
            sense = rotation_sense(points, _inward_normals(self.polygon)[edge], pushes,
                                   self.mu_contact, centre)  # fmt: skip
            ok = sense == wanted_sense
            if not ok.any():
                continue
            arm = np.abs(_cross(points - centre, pushes))
            pick = np.where(ok, arm if large else -arm, -np.inf).argmax()
            p, u = points[pick], pushes[pick] * length
            return Action(float(p[0]), float(p[1]), float(u[0]), float(u[1]))
        return _translation_push(self.polygon, centre, direction, length)


@dataclass(frozen=True)
class LearnedController:
    """Inverts a forward table.

    For the wanted motion ``w`` (part frame) and each action ``a`` with
    predicted mean displacement ``m_a`` and spread ``s_a``, the push is scaled
    by ``alpha`` in ``[min_scale, 1]`` (quasi-static motion is, to first
    order, proportional to the push length, so a push ``alpha`` as long moves
    the part about ``alpha m_a``) and scored with

        ``dist(a, alpha) = |W (w - alpha m_a)|^2 + spread_weight alpha^2 |W s_a|^2``,

    ``W = diag(1, 1, rotation_weight)`` (metres per radian; default the
    part's radius of gyration). The action and scale of least distance win;
    ``alpha`` has a closed form per action. The spread term prefers pushes
    whose outcome the unknown pressure distribution changes least.
    """

    table: ForwardTable
    rotation_weight: float
    spread_weight: float = 1.0
    min_scale: float = 0.25
    step: float | None = None

    @classmethod
    def from_table(cls, polygon: Polygon, table: ForwardTable, **kwargs) -> LearnedController:
        kwargs.setdefault("rotation_weight", polygon.radius_of_gyration)
        return cls(table, **kwargs)

    def scores(self, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(distance (A,), scale (A,))`` of every action for a wanted motion."""
        w = np.array([1.0, 1.0, self.rotation_weight]) ** 2
        mean = self.table.mean
        spread = self.table.spread
        mm = (mean * mean * w).sum(-1) + self.spread_weight * (spread * spread * w).sum(-1)
        alpha = np.clip((mean * wanted * w).sum(-1) / np.maximum(mm, 1e-300), self.min_scale, 1.0)
        residual = wanted - alpha[:, None] * mean
        distance = (residual**2 * w).sum(-1) + self.spread_weight * alpha**2 * (spread**2 * w).sum(
            -1
        )
        return distance, alpha

    def act(self, pose_estimate: np.ndarray, segment: Segment, rng: np.random.Generator,
            available: np.ndarray | None = None) -> Action:  # fmt: skip
        """The push of least distance; with ``available`` (``(A,)``, which
        pushes the executor can make from the estimate,
        :func:`~drake_push.control.pusher_path.available_pushes`), the best
        of those, or of all when none is."""
        best, alpha = self.choice(pose_estimate, segment, available)
        return self.table.actions[best].scaled(alpha)

    def choice(self, pose_estimate: np.ndarray, segment: Segment,
               available: np.ndarray | None = None) -> tuple[int, float]:  # fmt: skip
        """``(row, scale)`` of the push :meth:`act` makes: the table row
        chosen and the scale ``alpha`` of its push."""
        step = self.step if self.step is not None else float(self.table.actions.push_length.mean())
        wanted = wanted_motion(pose_estimate, segment, step, self.rotation_weight)
        distance, alpha = self.scores(wanted)
        if available is not None and np.any(available):
            distance = np.where(available, distance, np.inf)
        best = int(np.argmin(distance))
        return best, float(alpha[best])


def predicted_outcomes(table: ForwardTable, row: int, scale: float) -> tuple:
    """Row ``row``'s displacement samples for its push scaled by ``scale``
    (to first order a quasi-static push ``scale`` times as long moves the
    part ``scale`` times as far, as :class:`LearnedController` assumes), as
    a tuple of ``(dx, dy, dtheta)``: :attr:`PushCommand.outcomes
    <drake_push.control.records.PushCommand.outcomes>`."""
    return tuple(tuple(float(v) for v in sample) for sample in scale * table.samples[row])


__all__ = [
    "ROTATE_CCW",
    "ROTATE_CW",
    "TRANSLATE",
    "UNDETERMINED",
    "Controller",
    "GeometricController",
    "HandCodedController",
    "LearnedController",
    "predicted_outcomes",
    "segment_progress",
    "wanted_motion",
]
