"""Not simulating the pusher's moves where nothing can happen.

Most of an episode's simulated time went on the pusher lifting, travelling
and lowering between pushes while the part rested. When a push starts, and
the part is at rest, the runner asks :class:`TransitShortcut` how far along
the new path the pusher's tip stays clear of the *true* part by the sensing
margin, and of every obstacle and rim (:func:`drake_push.control.transit.clear_window`);
it then places the pusher there at once (positions and velocities of its
joints, as the path has them) and the executor's path goes on from that
point (:meth:`PushExecutor.skip_ahead`). Nothing is skipped while the part
moves, or while the pusher is within the sensing margin of it, so the part
feels every contact it would have felt; only the simulated clock runs less.

It is a change of the plant's state between two ``AdvanceTo`` calls (no
system may change another's state), made by the runner
(:func:`drake_push.sim.episode.run_episode`), like the re-sampling of the
support feet. The push's record keeps the skipped time and the skipped
stretch of path, which the playback draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_push.control.transit import TransitWorld, clear_window
from drake_push.sim.world import RIM_HEIGHT, planar_pose

#: The part is at rest when its centre moves slower than this (m/s) and it
#: turns about the vertical slower than ``REST_SPIN`` (rad/s): over a 1 s
#: transit it would creep at most a tenth of a millimetre and a tenth of a
#: degree. Measured on resting parts: 1e-5 m/s and 1e-6 rad/s; what is left
#: is the part rocking on its stiff feet (up to 5e-3 rad/s about a
#: horizontal axis, micrometres), which moves it nowhere in the plane. A
#: part still falling onto its feet at the start (5 cm/s) or bouncing on
#: landing (1e-4 m/s sideways) is not at rest.
REST_SPEED = 1e-4
REST_SPIN = 2e-3
#: A push whose part is not yet at rest when it starts is checked again at
#: every step for this long (s), then simulated whole.
REST_WAIT = 0.1
#: Skips shorter than this (s of simulated time) are not worth a stop.
MIN_SKIP = 0.02


@dataclass(frozen=True)
class Skip:
    """One skipped stretch of the pusher's path.

    Attributes:
        push: the push's index in the executor's log.
        time: when it was skipped (s, simulated).
        skipped_s: the simulated time not integrated.
        path: the pusher's ``(x, y, z)`` corners along it (world frame).
    """

    push: int
    time: float
    skipped_s: float
    path: tuple[tuple[float, float, float], ...]


class TransitShortcut:
    """Finds and makes the skips of one episode's diagram.

    Args:
        handles: the :class:`~drake_push.sim.diagram.PushingDiagram`.
        part_margin: clearance from the true part below which nothing is
            skipped (m): the executor's sensing margin.
    """

    def __init__(self, handles, part_margin: float):
        scenario = handles.scenario
        self._plant = handles.world.plant
        self._executor = handles.push_executor
        self._world = handles.world
        self._checked = 0
        self._template = dict(
            part=scenario.part,
            part_top=handles.world.part_z + scenario.object.height,
            obstacles=tuple(o.polygon for o in scenario.obstacles),
            obstacle_height=scenario.physics.obstacle_height,
            bounds=tuple(scenario.bounds),
            rim_height=RIM_HEIGHT,
            radius=scenario.pusher.radius,
            part_margin=float(part_margin),
        )

    def set_obstacles(self, obstacles) -> None:
        """The world's obstacles (polygons) from now on: a scheduled change."""
        self._template["obstacles"] = tuple(obstacles)

    def part_at_rest(self, root_context) -> bool:
        plant = self._plant
        plant_context = plant.GetMyContextFromRoot(root_context)
        velocity = plant.EvalBodySpatialVelocityInWorld(plant_context, self._world.part_body)
        return (
            np.linalg.norm(velocity.translational()) < REST_SPEED
            and abs(velocity.rotational()[2]) < REST_SPIN
        )

    def check(self, root_context) -> tuple[float, float] | None:
        """When a push has started since the last check: the first stretch
        ``(a, b)`` of its path, at least ``MIN_SKIP`` long, that the pusher
        could be moved through at once (the part at rest, the tip clear);
        else ``None``. The runner simulates up to ``a``, then calls
        :meth:`apply`."""
        executor = self._executor
        state = executor.executor_state(executor.GetMyContextFromRoot(root_context))
        if len(state.log) == self._checked or not state.busy:
            return None
        if not self.part_at_rest(root_context):
            if root_context.get_time() < state.log[-1].time + REST_WAIT:
                return None  # asked again at the next step
            self._checked = len(state.log)
            return None
        self._checked = len(state.log)
        return self._window(root_context, state.end_time)

    def _window(self, root_context, end: float) -> tuple[float, float] | None:
        if not self.part_at_rest(root_context):
            return None
        executor = self._executor
        state = executor.executor_state(executor.GetMyContextFromRoot(root_context))
        plant_context = self._plant.GetMyContextFromRoot(root_context)
        X_WP = self._plant.EvalBodyPoseInWorld(plant_context, self._world.part_body)
        world = TransitWorld(part_pose=tuple(planar_pose(X_WP)), **self._template)
        now = root_context.get_time()
        # The checked way starts at the pusher's actual position (the PD
        # lags the path by a little).
        p_WPusher = self._plant.GetPositions(plant_context, self._world.pusher)
        waypoints = ((now, *map(float, p_WPusher)),) + tuple(
            w for w in state.waypoints if w[0] > now
        )
        return clear_window(waypoints, now, min(end, state.end_time), world, MIN_SKIP)

    def skip_now(self, root_context, until: float) -> Skip | None:
        """Checks again, at the window's start, that the way to ``until`` is
        clear and the part at rest, and if so moves the pusher on
        (:meth:`apply`) as far as it still is."""
        window = self._window(root_context, until)
        if window is None or window[0] > root_context.get_time() + 1e-9:
            return None
        return self.apply(root_context, window[1])

    def apply(self, root_context, until: float) -> Skip:
        """Moves the pusher on to where its path has it at ``until``."""
        executor = self._executor
        executor_context = executor.GetMyMutableContextFromRoot(root_context)
        p_WPusher, v_WPusher = executor.skip_ahead(executor_context, until)
        plant_context = self._plant.GetMyMutableContextFromRoot(root_context)
        # The pusher's joints are its world x, y, z.
        self._plant.SetPositions(plant_context, self._world.pusher, p_WPusher)
        self._plant.SetVelocities(plant_context, self._world.pusher, v_WPusher)
        state = executor.executor_state(executor_context)
        record = state.log[-1]
        return Skip(len(state.log) - 1, root_context.get_time(), until - root_context.get_time(),
                    record.skipped_path)  # fmt: skip


__all__ = ["MIN_SKIP", "REST_SPEED", "REST_SPIN", "Skip", "TransitShortcut"]
