"""A world that changes: the obstacles of a scenario over the run's time.

A scenario's ``changes:`` (:class:`~drake_push.scenario.ObstacleChange`,
checked by the loader) schedule obstacles to be moved, added or removed
during a run. This module says, as pure functions of the scenario, which
obstacles are in force when; the simulated world, the planner and the
context sensor follow it.

When a change applies:

* ``at: t`` applies from the first moment the simulation passes ``t``:
  at every time ``>= t``, in seconds of simulated time since the episode
  began (``at: 0`` is the start of the run);
* ``after_pushes: k`` applies once push ``k`` is over, before push ``k + 1``
  is chosen: whenever ``k`` or more pushes are complete (``after_pushes: 0``
  is the start of the run too).

The changes of each trigger kind form a queue, in the file's order (the
loader refuses a queue out of order); changes of one queue whose triggers
are equal apply together, in that order. The two queues run side by side,
and which of a time and a push count comes first is only known during the
run; but the loader has every obstacle's changes in one queue, so the queues
change disjoint obstacles and the world after ``i`` changes of the time
queue and ``j`` of the push queue (an :class:`Applied`) is the same whatever
came first. Its obstacles are listed in one canonical order: the file's
obstacles, a moved one in its place, a removed one dropped, then those
added, the time queue's first (:func:`obstacles_after`).

A run keeps an :class:`Applied` (``Applied()`` before anything), and at each
check (``time``, ``pushes``) applies :func:`due_changes` and moves on to
:func:`applied_at`; or reads :func:`obstacles_at` directly, the same world.
:func:`world_states` lists every world a run can meet, for validation and
for building each world's C-space ahead; :func:`obstacle_versions` every
obstacle polygon that is ever in force, for building geometry ahead.

>>> from drake_push.scenario import scenario_from_dict
>>> s = scenario_from_dict({
...     "name": "t", "bounds": [0, 0, 0.6, 0.6], "object": {"shape": "square_small"},
...     "start": [0.1, 0.1, 0], "goal": [0.5, 0.5, 0],
...     "obstacles": [{"name": "door", "polygon": [[0.3, 0], [0.35, 0], [0.35, 0.3], [0.3, 0.3]]}],
...     "changes": [{"after_pushes": 4, "add": {"name": "plug",
...                  "polygon": [[0.3, 0.4], [0.35, 0.4], [0.35, 0.6], [0.3, 0.6]]}},
...                 {"at": 10.0, "remove": "door"}]})
>>> [o.name for o in obstacles_at(s, time=12.0, pushes=3)]
[]
>>> [o.name for o in obstacles_at(s, time=5.0, pushes=4)]
['door', 'plug']
>>> [c.describe() for c in due_changes(s, Applied(), time=10.0, pushes=4)]
["at 10 s: remove 'door'", "after 4 pushes: add 'plug'"]
>>> [(w.applied.timed, w.applied.pushed, len(w.obstacles)) for w in world_states(s)]
[(0, 0, 1), (0, 1, 2), (1, 0, 0), (1, 1, 1)]

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass

from drake_push.scenario import Obstacle, ObstacleChange, Scenario


@dataclass(frozen=True)
class Applied:
    """How far a run is through the schedule: the number of changes applied
    from the front of each queue.

    Attributes:
        timed: changes of the ``at`` queue applied.
        pushed: changes of the ``after_pushes`` queue applied.
    """

    timed: int = 0
    pushed: int = 0


@dataclass(frozen=True)
class WorldState:
    """One world a run can meet.

    Attributes:
        applied: the schedule's position that gives it.
        obstacles: the obstacles in force (:func:`obstacles_after`).
        changes: the changes applied to the file's obstacles to make it,
            canonical order (the time queue's, then the push queue's).
    """

    applied: Applied
    obstacles: tuple[Obstacle, ...]
    changes: tuple[ObstacleChange, ...]

    def describe(self) -> str:
        """When the world begins, in words: ``"at the start"``, or its
        last change of each queue."""
        last = [
            queue[-1].describe().split(":")[0]
            for queue in (
                [c for c in self.changes if c.trigger == "at"],
                [c for c in self.changes if c.trigger == "after_pushes"],
            )
            if queue and queue[-1].when > 0
        ]
        return " and ".join(last) if last else "at the start"


def timed_changes(scenario: Scenario) -> tuple[ObstacleChange, ...]:
    """The ``at`` queue: the changes triggered by time, in order."""
    return tuple(c for c in scenario.changes if c.trigger == "at")


def push_changes(scenario: Scenario) -> tuple[ObstacleChange, ...]:
    """The ``after_pushes`` queue: the changes triggered by pushes, in order."""
    return tuple(c for c in scenario.changes if c.trigger == "after_pushes")


def applied_at(scenario: Scenario, time: float, pushes: int) -> Applied:
    """The schedule's position once the run is at ``time`` (s since the
    episode began) with ``pushes`` pushes complete: every change whose
    trigger has passed (``at <= time``, ``after_pushes <= pushes``)."""
    return Applied(
        timed=sum(1 for c in timed_changes(scenario) if c.when <= time),
        pushed=sum(1 for c in push_changes(scenario) if c.when <= pushes),
    )


def due_changes(
    scenario: Scenario, applied: Applied, time: float, pushes: int
) -> tuple[ObstacleChange, ...]:
    """The changes to apply now: those past ``applied`` in each queue whose
    trigger has passed at (``time``, ``pushes``), the time queue's first;
    empty when nothing is due. The run's position is then
    ``applied_at(scenario, time, pushes)``.

    Raises:
        ValueError: ``applied`` is beyond the position at (``time``,
            ``pushes``): time or the push count went back.
    """
    now = applied_at(scenario, time, pushes)
    if applied.timed > now.timed or applied.pushed > now.pushed:
        raise ValueError(
            f"{applied} is beyond the schedule's position {now} at time {time:g} s "
            f"and {pushes} pushes: time and pushes only go forward"
        )
    return (
        timed_changes(scenario)[applied.timed : now.timed]
        + push_changes(scenario)[applied.pushed : now.pushed]
    )


def apply_changes(
    obstacles: Iterable[Obstacle], changes: Iterable[ObstacleChange]
) -> tuple[Obstacle, ...]:
    """``obstacles`` after each of ``changes`` in turn
    (:meth:`ObstacleChange.apply <drake_push.scenario.ObstacleChange.apply>`).

    Raises:
        KeyError: a change names an obstacle that is not there (moved or
            removed) or is (added).
    """
    world = tuple(obstacles)
    for change in changes:
        world = change.apply(world)
    return world


def changes_applied(scenario: Scenario, applied: Applied) -> tuple[ObstacleChange, ...]:
    """The changes ``applied`` stands for, canonical order."""
    timed, pushed = timed_changes(scenario), push_changes(scenario)
    if not (0 <= applied.timed <= len(timed) and 0 <= applied.pushed <= len(pushed)):
        raise ValueError(
            f"{applied} is not a position of a schedule of {len(timed)} timed and "
            f"{len(pushed)} push-triggered changes"
        )
    return timed[: applied.timed] + pushed[: applied.pushed]


def obstacles_after(scenario: Scenario, applied: Applied) -> tuple[Obstacle, ...]:
    """The obstacles in force at the schedule's position ``applied``."""
    return apply_changes(scenario.obstacles, changes_applied(scenario, applied))


def obstacles_at(scenario: Scenario, time: float, pushes: int) -> tuple[Obstacle, ...]:
    """The obstacles in force at ``time`` (s since the episode began) with
    ``pushes`` pushes complete: after every change whose trigger has passed."""
    return obstacles_after(scenario, applied_at(scenario, time, pushes))


def _stops(queue: tuple[ObstacleChange, ...]) -> list[int]:
    """The positions a run can rest at in one queue: after the changes
    triggered at the start, then after each group of equal triggers."""
    stops = [sum(1 for c in queue if c.when <= 0)]
    for index in range(stops[0], len(queue)):
        if index + 1 == len(queue) or queue[index + 1].when != queue[index].when:
            stops.append(index + 1)
    return stops


def world_states(scenario: Scenario) -> tuple[WorldState, ...]:
    """Every world a run of ``scenario`` can meet, in schedule order.

    A run rests, in each queue, after the changes triggered at the start and
    after each group of changes with equal triggers (the changes of a group
    apply together, so the worlds between them are never met). With changes
    of one trigger kind the worlds are a chain, the start's first; with both,
    every pair of positions can be met (the order of a time and a push count
    is the run's), and they come in order of the time queue's position, then
    the push queue's. A scenario without changes has one world, its own.
    Two positions may give equal obstacles (a move and a move back):
    ``WorldState.obstacles`` are hashable, to share work between them.
    """
    timed, pushed = timed_changes(scenario), push_changes(scenario)
    states = []
    for i in _stops(timed):
        for j in _stops(pushed):
            applied = Applied(i, j)
            changes = timed[:i] + pushed[:j]
            states.append(WorldState(applied, apply_changes(scenario.obstacles, changes), changes))
    return tuple(states)


def obstacle_versions(scenario: Scenario) -> tuple[Obstacle, ...]:
    """Every obstacle polygon that is ever in force, once each, with its
    name: the file's obstacles, then each one a change adds or moves (a name
    may come more than once, with each polygon it takes), in schedule order.
    What a world built once for the whole run must hold."""
    versions = list(scenario.obstacles)
    for queue in (timed_changes(scenario), push_changes(scenario)):
        world = scenario.obstacles
        for change in queue:
            world = change.apply(world)
            if change.action != "remove":
                (placed,) = (o for o in world if o.name == change.name)
                if placed not in versions:
                    versions.append(placed)
    return tuple(versions)


def with_obstacles(scenario: Scenario, obstacles: Iterable[Obstacle]) -> Scenario:
    """``scenario`` with ``obstacles`` as its world and no changes: one world
    state as a fixed task (to plan on, say)."""
    return dataclasses.replace(scenario, obstacles=tuple(obstacles), changes=())
