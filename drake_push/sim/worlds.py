"""The worlds of one run whose obstacles change (a scenario's ``changes:``).

:mod:`drake_push.world_changes` says, as pure functions of the scenario,
which obstacles are in force when. This module is what the diagram makes of
it:

* :class:`Worlds`: per world a run can meet (``world_states``), what the
  systems need of it, built once when first asked for (equal worlds share
  it): the scenario with that world's obstacles, the context C-space, the
  exact collision checker, the pusher's path settings and the planner.
* :class:`WorldSchedule`: the system that says which world the run is in,
  on its ``world`` output; every system whose work depends on the
  obstacles reads it and takes that world's part from the :class:`Worlds`.

Only the runner changes the world (:meth:`WorldSchedule.set_world`, the
same stop at which it moves the obstacles' roles in the scene graph): no
system may change another's geometry. Its state is in the context, so an
episode stays a pure function of its inputs, and a scenario without
changes has one world, the one every system was built with.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from drake_push.planning.collision import CollisionChecker
from drake_push.planning.cspace import CSpace
from drake_push.planning.planner import Planner
from drake_push.polygon import Polygon
from drake_push.scenario import Obstacle, ObstacleChange, Scenario
from drake_push.world_changes import (
    Applied,
    WorldState,
    obstacles_after,
    with_obstacles,
    world_states,
)

#: Sides of the polygon that stands for the pusher's disc when a change is
#: checked against it (its vertices on the circle: within 2 % of the radius).
PUSHER_SIDES = 16


@dataclass(frozen=True)
class WorldLog:
    """Which world a run is in, and how it got there.

    Attributes:
        index: the world (an index into :attr:`Worlds.states`).
        applied: the schedule's position.
        changes: per change made, ``(time, pushes, description)``: the
            simulated time and pushes completed when it was made.
        deferred: per change made later than due because its obstacle would
            have landed on the part or the pusher, ``(due time, made time,
            description)``.
    """

    index: int = 0
    applied: Applied = Applied()
    changes: tuple[tuple[float, int, str], ...] = ()
    deferred: tuple[tuple[float, float, str], ...] = ()

    def __deepcopy__(self, memo: dict):
        return self  # immutable: Drake copies abstract state on every update


class WorldSchedule(LeafSystem):
    """Says which world the run is in.

    Ports:
        output ``world``: the :class:`WorldLog` (abstract).

    State: one abstract :class:`WorldLog`, changed only by
    :meth:`set_world` (the runner's, between simulator advances).
    """

    def __init__(self, first: WorldLog | None = None):
        super().__init__()
        self._first = first or WorldLog()
        self._state = self.DeclareAbstractState(AbstractValue.Make(self._first))
        self.world_output = self.DeclareStateOutputPort("world", self._state)

    def world(self, context) -> WorldLog:
        return context.get_abstract_state(self._state).get_value()

    def set_world(self, context, log: WorldLog) -> None:
        """Moves the run in ``context`` (this system's) to ``log``'s world."""
        context.get_mutable_abstract_state(self._state).set_value(log)


def declare_world_input(system: LeafSystem):
    """A ``world`` input port (:class:`WorldLog`) on ``system``; unconnected,
    the system stays in the world it was built with (see :func:`world_index`)."""
    return system.DeclareAbstractInputPort("world", AbstractValue.Make(WorldLog()))


def world_index(port, context) -> int:
    """The world ``port`` (from :func:`declare_world_input`) says, or 0 when
    it is not connected."""
    return port.Eval(context).index if port.HasValue(context) else 0


@dataclass
class WorldParts:
    """What the systems need of one world (built by :class:`Worlds`).

    Attributes:
        obstacles: the obstacles in force.
        scenario: the scenario with those obstacles and no changes (the
            run's own scenario when it has no changes).
        checker: the part against those obstacles and the table's edges.
        context_cspace: the C-space the local context is read on.
        planner: the planner, made ready (first plan, made pure) by
            :meth:`Worlds.prepare`.
    """

    obstacles: tuple[Obstacle, ...]
    scenario: Scenario
    checker: CollisionChecker
    context_cspace: CSpace | None = None
    planner: Planner | None = None


class Worlds:
    """Every world of one run, each world's parts built when first needed.

    Args:
        scenario: the run's scenario (with its ``changes:``).
        context_cspace: builds a world's context C-space from its scenario
            (:func:`drake_push.control.context.context_cspace`).
        first: parts of the first world already made (its planner, say), by
            name of a :class:`WorldParts` field.
    """

    def __init__(self, scenario: Scenario, context_cspace: Callable[[Scenario], CSpace],
                 **first):  # fmt: skip
        self.scenario = scenario
        self.states: tuple[WorldState, ...] = world_states(scenario)
        self._make_context_cspace = context_cspace
        self._parts: dict[tuple[Obstacle, ...], WorldParts] = {}
        self._extras: dict[tuple[str, tuple[Obstacle, ...]], object] = {}
        parts = self.parts(0)
        for name, value in first.items():
            setattr(parts, name, value)

    @property
    def changing(self) -> bool:
        """Whether the run can meet more than one world."""
        return len(self.states) > 1

    def index(self, applied: Applied) -> int:
        """The world at the schedule's position ``applied``."""
        for index, state in enumerate(self.states):
            if state.applied == applied:
                return index
        raise ValueError(f"{applied} is not a position the run can rest at")

    def obstacles(self, index: int) -> tuple[Obstacle, ...]:
        return self.states[index].obstacles

    def parts(self, index: int) -> WorldParts:
        """World ``index``'s parts (shared with the worlds of equal obstacles)."""
        obstacles = self.obstacles(index)
        parts = self._parts.get(obstacles)
        if parts is None:
            scenario = (
                with_obstacles(self.scenario, obstacles) if self.scenario.changes else self.scenario
            )
            parts = WorldParts(obstacles, scenario, CollisionChecker.from_scenario(scenario))
            self._parts[obstacles] = parts
        return parts

    def checker(self, index: int) -> CollisionChecker:
        return self.parts(index).checker

    def context_cspace(self, index: int) -> CSpace:
        parts = self.parts(index)
        if parts.context_cspace is None:
            parts.context_cspace = self._make_context_cspace(parts.scenario)
        return parts.context_cspace

    def planner(self, index: int) -> Planner:
        """World ``index``'s planner; it must have been made ready
        (:meth:`prepare`; the first world's comes ready)."""
        planner = self.parts(index).planner
        if planner is None:
            raise RuntimeError(f"the planner of world {index} was not prepared")
        return planner

    def prepare(self, index: int, pose: Sequence[float]) -> Planner:
        """Makes world ``index``'s planner ready for re-plans: its first plan
        from ``pose`` (where the part is thought to be when the world
        changes), which picks its active level, and the planner made pure
        (:meth:`Planner.make_pure`: every later answer is the completed
        search's, however far it has gone; the planner system's worker
        completes it during the run). A world met before keeps the planner
        it had."""
        parts = self.parts(index)
        if parts.planner is None:
            planner = Planner(parts.scenario)
            planner.first_plan(np.asarray(pose, dtype=np.float64))
            planner.make_pure()
            parts.planner = planner
        return parts.planner

    def extra(self, name: str, index: int, make: Callable[[WorldParts], object]):
        """A part of world ``index`` that another module builds (the pusher's
        path settings, a trial learner): ``make(parts)``, once per world."""
        key = (name, self.obstacles(index))
        if key not in self._extras:
            self._extras[key] = make(self.parts(index))
        return self._extras[key]


def context_grid_in(worlds: Worlds | None, world: int, free: np.ndarray, grid):
    """The context C-space's ``(free, grid)`` in world ``world``: those a
    system was built with (``free``, ``grid``) in the first world, or when
    the run has no ``worlds``; else that world's."""
    if world and worlds is not None:
        cspace = worlds.context_cspace(world)
        return cspace.free, cspace.grid
    return free, grid


def pusher_polygon(radius: float) -> Polygon:
    """The pusher's disc as a polygon round it (every vertex on the circle's
    outside: the polygon holds the disc)."""
    angles = np.arange(PUSHER_SIDES) * 2 * np.pi / PUSHER_SIDES
    outer = radius / np.cos(np.pi / PUSHER_SIDES)
    return Polygon(np.column_stack([outer * np.cos(angles), outer * np.sin(angles)]))


def lands_on(arriving: Sequence[Obstacle], part: Polygon, part_pose: Sequence[float],
             pusher_radius: float, pusher_position: Sequence[float],
             obstacle_height: float) -> str | None:  # fmt: skip
    """Whether obstacles ``arriving`` would land on the part at
    ``part_pose`` or on the pusher (its tip at ``pusher_position``, world
    ``(x, y, z)``; only when it is lower than the obstacles' top): ``"the
    part"``, ``"the pusher"``, or ``None`` when clear."""
    if not arriving:
        return None
    polygons = [o.polygon for o in arriving]
    unbounded = (-np.inf, -np.inf, np.inf, np.inf)
    if CollisionChecker(part, polygons, unbounded).clearance(np.asarray(part_pose))[0] < 0.0:
        return "the part"
    if float(pusher_position[2]) < obstacle_height:
        disc = pusher_polygon(pusher_radius)
        pose = np.array([pusher_position[0], pusher_position[1], 0.0])
        if CollisionChecker(disc, polygons, unbounded).clearance(pose)[0] < 0.0:
            return "the pusher"
    return None


def arriving_obstacles(scenario: Scenario, old: Applied, new: Applied) -> tuple[Obstacle, ...]:
    """The obstacles in force at ``new`` that were not at ``old``."""
    before = set(obstacles_after(scenario, old))
    return tuple(o for o in obstacles_after(scenario, new) if o not in before)


def describe(changes: Sequence[ObstacleChange]) -> str:
    return "; ".join(c.describe() for c in changes)


__all__ = [
    "WorldLog",
    "WorldParts",
    "WorldSchedule",
    "Worlds",
    "arriving_obstacles",
    "context_grid_in",
    "declare_world_input",
    "lands_on",
    "world_index",
]

