"""The context-sensing system: a noisy pose estimate and the local context."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_push.control.context import (  # the context's pure math, re-exported
    FULL_NEIGHBOURS,
    NEIGHBOURHOODS,
    ORTHOGONAL_NEIGHBOURS,
    context_code,
    local_context,
)
from drake_push.planning.cspace import Grid
from drake_push.sim.world import planar_pose, tilt
from drake_push.sim.worlds import Worlds, context_grid_in, declare_world_input, world_index
from drake_push.streams import Stream, stream_rng

__all__ = [
    "FULL_NEIGHBOURS",
    "NEIGHBOURHOODS",
    "ORTHOGONAL_NEIGHBOURS",
    "ContextSensor",
    "context_code",
    "local_context",
]


class ContextSensor(LeafSystem):
    """Senses the part: a noisy estimate of its pose, and its local context.

    The estimate is the part's true planar pose plus a position error
    uniform in a disc of radius ``position_noise`` and an angle error uniform
    in ``[-angle_noise, angle_noise]``, drawn afresh every ``period`` seconds
    from ``default_rng([seed, 2, sample])``: a pure function of the seed and
    the sample's index. The context is the occupancy of the C-space cells
    orthogonally adjacent to the estimate's cell (:func:`local_context`).

    Ports:
        input ``body_poses``: the plant's body poses (``RigidTransform`` list).
        output ``estimated_pose``: ``(x, y, theta)``, 3-vector.
        output ``true_pose``: ``(x, y, theta)`` of the part, 3-vector (for
            monitoring and plots; the controllers do not read it).
        output ``context``: ``K`` values, 1 where a neighbour is blocked.
        input ``world``: which world the run is in (a
            :class:`~drake_push.sim.worlds.WorldLog`); optional: with
            ``worlds``, the context is read on that world's C-space.

    State: discrete ``[x, y, theta, samples]`` (the last estimate and how many
    have been drawn), updated every ``period``; an initialization event draws
    the first estimate.
    """

    def __init__(
        self,
        part_body_index: int,
        free: np.ndarray,
        grid: Grid,
        seed: int,
        position_noise: float = 0.01,
        angle_noise: float = 0.0,
        period: float = 0.05,
        neighbours: np.ndarray = ORTHOGONAL_NEIGHBOURS,
        worlds: Worlds | None = None,
    ):
        super().__init__()
        self._body = int(part_body_index)
        self._free = free
        self._grid = grid
        self._worlds = worlds
        self._seed = int(seed)
        self._position_noise = float(position_noise)
        self._angle_noise = float(angle_noise)
        self._neighbours = np.asarray(neighbours, dtype=np.int64)
        self.body_poses_input = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self.world_input = declare_world_input(self)
        self._state = self.DeclareDiscreteState(4)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.estimated_pose_output = self.DeclareVectorOutputPort(
            "estimated_pose",
            BasicVector(3),
            lambda context, out: out.SetFromVector(
                context.get_discrete_state(self._state).value()[:3]
            ),
            prerequisites_of_calc={self.xd_ticket()},
        )
        self.true_pose_output = self.DeclareVectorOutputPort(
            "true_pose", BasicVector(3), self._calc_true_pose
        )
        self.context_output = self.DeclareVectorOutputPort(
            "context",
            BasicVector(len(self._neighbours)),
            self._calc_context,
            prerequisites_of_calc={
                self.xd_ticket(), self.input_port_ticket(self.world_input.get_index())
            },
        )

    def true_pose(self, context) -> np.ndarray:
        X_WP = self.body_poses_input.Eval(context)[self._body]
        return planar_pose(X_WP)

    def tilt(self, context) -> float:
        """Angle (rad) between the part's z axis and the world's: 0 while it
        rests flat on its supports."""
        return tilt(self.body_poses_input.Eval(context)[self._body])

    def _calc_true_pose(self, context, out) -> None:
        out.SetFromVector(self.true_pose(context))

    def _draw(self, context, sample: int) -> np.ndarray:
        rng = stream_rng(self._seed, Stream.SENSOR, sample)
        radius = self._position_noise * np.sqrt(rng.random())
        angle = rng.uniform(-np.pi, np.pi)
        pose = self.true_pose(context)
        # Keep the estimate's angle continuous with the true one (no wrapping):
        # the planner's segments carry unwrapped angles.
        return pose + [
            radius * np.cos(angle),
            radius * np.sin(angle),
            self._angle_noise * rng.uniform(-1.0, 1.0),
        ]

    def _update(self, context, discrete_state) -> None:
        samples = int(context.get_discrete_state(self._state).value()[3])
        estimate = self._draw(context, samples)
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.append(estimate, samples + 1)
        )

    def _initialize(self, context, discrete_state) -> None:
        self._update(context, discrete_state)

    def _calc_context(self, context, out) -> None:
        estimate = context.get_discrete_state(self._state).value()[:3]
        world = world_index(self.world_input, context)
        free, grid = context_grid_in(self._worlds, world, self._free, self._grid)
        out.SetFromVector(local_context(free, grid, estimate, self._neighbours))
