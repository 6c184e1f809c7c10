"""A quasi-static rollout in free space: a controller pushing the part along
segments with the paper's noise, so controllers can be compared without Drake.

Every push: a fresh three-point pressure distribution is drawn (the part's
support varies from push to push); the controller sees the true pose plus a
position error uniform in a ball (1 cm in the paper) and picks an action;
the pusher is placed where the action's point would be if the estimate were
true, approaches along the push from 1.5 cm back and moves along the action's
direction turned by an error uniform in +/- 10 degrees, touching the true
part wherever it meets it (or missing it); the push is integrated with
:func:`drake_push.mechanics.push.simulate_push`. The run switches to the next
segment when the estimate's projection reaches a segment's end, and
succeeds when the *true* pose is within the goal tolerance of the last
segment's end.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from drake_push import onetime
from drake_push.angles import angle_difference
from drake_push.control.actions import Action, boundary_distance
from drake_push.control.controllers import Controller, advance_segment
from drake_push.mechanics.pusher import PUSHER_RADIUS, pusher_start
from drake_push.mechanics.supports import SupportDistribution, sample_three_point_supports
from drake_push.planning.types import Segment
from drake_push.polygon import Polygon, rotation
from drake_push.scenario import NoiseSettings

#: The paper's execution and sensing noise: the scenario's schema, one type
#: (fields by keyword only: its order is the scenario file's).
Noise = NoiseSettings

#: The paper's noise (the scenario's defaults): the rollout's default.
PAPER_NOISE = NoiseSettings()
#: No noise at all.
NO_NOISE = NoiseSettings(position=0.0, direction=0.0, angle=0.0)


@dataclass(frozen=True)
class Rollout:
    """The course of a run.

    Attributes:
        poses: ``(K + 1, 3)`` true poses, the start first.
        estimates: ``(K, 3)`` the pose estimates the controller acted on.
        actions: the ``K`` actions taken (as commanded, part frame).
        segment_index: ``(K,)`` the segment each push followed.
        success: the true pose reached the goal tolerance.
        goal: the goal pose.
    """

    poses: np.ndarray
    estimates: np.ndarray
    actions: tuple[Action, ...]
    segment_index: np.ndarray
    success: bool
    goal: np.ndarray

    @property
    def pushes(self) -> int:
        return len(self.actions)

    @property
    def final_error(self) -> tuple[float, float]:
        """Position (m) and absolute angle (rad) error of the last pose."""
        return pose_error(self.poses[-1], self.goal)

    @property
    def path_length(self) -> float:
        return float(np.linalg.norm(np.diff(self.poses[:, :2], axis=0), axis=1).sum())


def pose_error(pose: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """Position distance and absolute wrapped angle difference."""
    return (
        float(np.hypot(pose[0] - goal[0], pose[1] - goal[1])),
        float(abs(angle_difference(pose[2], goal[2]))),
    )


def compose(pose: np.ndarray, displacement: np.ndarray) -> np.ndarray:
    """The pose reached from ``pose`` by a displacement in its own frame."""
    xy = np.asarray(pose[:2]) + rotation(pose[2]) @ np.asarray(displacement[:2])
    return np.array([xy[0], xy[1], pose[2] + displacement[2]])


def execute_push(
    polygon: Polygon,
    supports: SupportDistribution,
    action: Action,
    direction_error: float,
    mu_contact: float,
    pusher_radius: float = PUSHER_RADIUS,
    steps: int = 10,
    estimate_error: np.ndarray | None = None,
    approach: float = 0.015,
) -> np.ndarray:
    """The displacement ``(dx, dy, dtheta)`` (part's starting frame) of one
    action with its direction turned by ``direction_error``.

    With ``estimate_error`` None the disc starts touching the true part at the
    action's point. Otherwise the disc is placed where the action's point
    would be if the part were at the *estimated* pose, ``estimate_error``
    ``(dx, dy, dtheta)`` (estimate minus truth, in the true part's frame)
    away from the truth, backed off ``approach`` along the push (further, in
    steps of ``approach``, if it would start overlapping the part) and moved
    ``approach`` farther: it touches the true part wherever it meets it, or
    misses it.
    """
    from drake_push.mechanics.push import simulate_push  # compiled (numba): on first use

    onetime.need("mechanics")  # being compiled in another process, maybe

    vector = rotation(direction_error) @ action.vector
    start = pusher_start(polygon, action.point, pusher_radius)
    if estimate_error is None:
        return simulate_push(
            polygon, supports, start, vector, mu_contact, pusher_radius, steps
        ).displacement
    error = np.asarray(estimate_error, dtype=np.float64)
    # The believed frame, expressed in the true part's frame.
    start = compose(error, np.array([start[0], start[1], 0.0]))[:2]
    vector = rotation(error[2]) @ vector
    length = float(np.linalg.norm(vector))
    u = vector / length
    back = approach
    while back < 10 * approach:
        candidate = start - back * u
        clear = boundary_distance(polygon, candidate[None])[0] >= pusher_radius
        if clear and not polygon.contains(candidate[None])[0]:
            break
        back += approach
    else:
        return np.zeros(3)
    total = back + length
    return simulate_push(
        polygon,
        supports,
        start - back * u,
        total * u,
        mu_contact,
        pusher_radius,
        int(np.ceil(steps * total / length)),
    ).displacement


def rollout(
    polygon: Polygon,
    controller: Controller,
    segments: Sequence[Segment],
    rng: np.random.Generator,
    noise: NoiseSettings = PAPER_NOISE,
    mu_contact: float = 0.3,
    pusher_radius: float = PUSHER_RADIUS,
    tolerance: tuple[float, float] = (0.01, 0.1),
    max_pushes: int = 200,
    steps: int = 10,
    place_from_estimate: bool = True,
) -> Rollout:
    """Runs ``controller`` along ``segments`` from the first segment's start.

    Args:
        polygon: the part, centred on its centre of mass.
        controller: anything with ``act(pose_estimate, segment, rng)``.
        segments: consecutive C-space runs (world frame).
        rng: the only source of randomness (supports, noise, controller).
        noise: execution and sensing noise.
        mu_contact: pusher-part friction of the simulated world.
        pusher_radius: the disc's radius.
        tolerance: goal tolerance (position m, angle rad).
        max_pushes: give up after this many pushes.
        steps: integration steps per push.
        place_from_estimate: place the pusher by the estimated pose (approaching
            along the push, so it lands wherever it meets the true part); if
            False it touches the true part at the action's point.
    """
    if not segments:
        raise ValueError("rollout needs at least one segment")
    goal = np.asarray(segments[-1].end, dtype=np.float64)
    pose = np.asarray(segments[0].start, dtype=np.float64)
    poses, estimates, actions, index = [pose], [], [], []
    current = 0
    weight = polygon.radius_of_gyration
    success = False
    for _ in range(max_pushes):
        offset = rng.normal(size=2)
        offset *= noise.position * np.sqrt(rng.random()) / max(np.linalg.norm(offset), 1e-300)
        estimate = pose + np.array([offset[0], offset[1], noise.angle * rng.uniform(-1, 1)])
        # Next segment once the estimate projects past this one's end or is
        # within the position tolerance of it (weighted C-space distance).
        current, _ = advance_segment(estimate, segments, current, weight, tolerance[0], align=False)
        action = controller.act(estimate, segments[current], rng)
        supports = sample_three_point_supports(polygon, 1, rng)
        supports = SupportDistribution(supports.points[0], supports.loads[0])
        error = noise.direction * rng.uniform(-1.0, 1.0)
        offset_part = None
        if place_from_estimate:
            # The estimate relative to the truth, in the true part's frame.
            local = rotation(pose[2]).T @ (estimate[:2] - pose[:2])
            offset_part = np.array([local[0], local[1], estimate[2] - pose[2]])
        displacement = execute_push(
            polygon, supports, action, error, mu_contact, pusher_radius, steps, offset_part
        )
        pose = compose(pose, displacement)
        poses.append(pose)
        estimates.append(estimate)
        actions.append(action)
        index.append(current)
        distance, angle = pose_error(pose, goal)
        if distance <= tolerance[0] and angle <= tolerance[1]:
            success = True
            break
    return Rollout(
        np.array(poses),
        np.array(estimates).reshape(-1, 3),
        tuple(actions),
        np.array(index, dtype=int),
        success,
        goal,
    )
