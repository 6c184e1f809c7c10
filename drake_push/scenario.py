"""Scenario files (``docs/scenario-format.md``) loaded into typed values.

A scenario is a YAML file: the table's bounds, fixed polygonal obstacles, the
pushed object, its start and goal poses. :func:`load_scenario` checks every
key and refuses bad input with one :class:`ScenarioError` that names the file
and the key (and, for a polygon, the vertex or edge) at fault.

Optional keys added by this project (all with defaults):

``planner``
    ``cell_size`` (m) and ``theta_slices`` for one fixed grid, or ``levels``
    (a list of ``[cell_size, theta_slices]``, coarse first) for the
    coarse-to-fine schedule; ``rotation_weight`` (m/rad) in the path metric;
    ``replan`` (``tube``, the default: re-plan from the sensed pose when it
    leaves a 3 cm tube about the path; ``continual``: re-plan from it at
    every planner update, the paper's any-time planner); ``background``
    (default true): while the part moves, a worker thread completes the
    navigation function and builds the finer levels re-plans fall back to
    (:mod:`drake_push.planning.background`), so that a re-plan is a parent
    walk; false does that work only when a re-plan needs it. Episodes are
    the same either way.

``physics``
    The simulated world (``drake-push run``). ``plant``: fields of Drake's
    ``MultibodyPlantConfig``, applied by Drake in the sim layer
    (``drake_push.sim.config``) over this project's defaults
    (:data:`PLANT_CONFIG_DEFAULTS`: ``time_step: 0.01``,
    ``discrete_contact_approximation: lagged``, ``contact_model:
    hydroelastic``, read as ``hydroelastic_with_fallback`` under point-contact
    feet) and Drake's own for the rest; ``supports``: ``three_point`` (three
    stiff feet at positions drawn from the episode's seed, the default) or
    ``uniform`` (the part's finely meshed bottom face on the table);
    ``foot_contact``: how the three feet meet the table, ``point`` (Drake's
    point contact, the default: the paper's three-point support, about half
    the cost of a step) or ``hydroelastic`` (contact surfaces, as
    before); every other pair is hydroelastic either way;
    ``foot_radius`` (m);
    ``friction``: the pair coefficients ``pusher_part``, ``part_table``,
    ``part_obstacle`` (default 0.3 each); ``hydroelastic_modulus`` (Pa) of the
    compliant ``table``, ``pusher`` and ``obstacles``; ``dissipation``
    (Hunt-Crossley, s/m); ``obstacle_height`` (m); ``resample_supports_every``
    (pushes; 0, the default, keeps one set of feet for the episode, else the
    feet move to another of ``support_sets`` sets drawn from the seed after
    every so many pushes: the paper's randomly varying support).

``pusher``
    ``radius`` (m, default 0.005), ``push_speed`` and ``travel_speed`` (m/s),
    ``max_force`` (N, default ten times the force that slides the part on
    the table: ``drake_push.sim.world.pusher_max_force``).

``noise``
    ``position``: sensing error radius (m, default 0.01); ``direction``: push
    direction error bound (rad, default 10 degrees); ``angle``: orientation
    sensing error bound (rad, default 0).

``estimation``
    What the planner, the controllers and the context sensor take the part's
    pose to be: ``method`` ``raw`` (the default: each sensor reading as it
    comes, the paper's way) or ``filter`` (a contact-aware particle filter
    of ``particles`` particles, default 400, that fuses the readings taken
    while the part rests with each push's predicted motion and the free
    configuration space: ``drake_push.sim.pose_estimator``). With the
    filter the pusher holds at the end of each push ``dwell`` seconds more
    (default 0.1: two more readings of the resting part).

``run``
    ``max_pushes`` (default 300) and ``max_sim_time`` (s, default 900): the
    episode's budget; ``max_traps`` (default 5): trap states met before the
    run gives up; ``skip_transit`` (default true); ``only_available_pushes``
    (default true: the learned and context controllers choose only among
    the pushes the executor can make from the estimate); ``simulator``: fields of
    Drake's ``SimulatorConfig`` for the episode's simulator, applied by
    Drake (``drake_push.sim.config.apply_simulator_config``; default none:
    the simulator as built).

``context``
    The local context (``--controller context``): ``neighbourhood``
    (``orthogonal``: the 6 cells sharing a face, the paper's; ``full``: all
    26 around; ``deep``: the orthogonal cells one and two cells away, 12),
    read on its own grid of ``cell_size`` (m, default 0.01) and
    ``theta_slices`` (default 32); ``orientation_sectors`` (default 1: one
    rule per context code, as in the paper; more gives the same code at
    different orientations separate rules); ``trial_samples`` (default 2:
    trials per action when a rule is learnt); ``trial_time_step`` (s,
    default 0.01: the trial world's plant step; trials at 10 ms differ from
    5 ms ones by a median 0.1 mm and 0.1 deg in contact, at half the cost);
    ``relearn`` (default true) and ``relearn_distance`` (m, default 0.02):
    when the run meets a stuck state while the sensed context's rule was
    learnt in another task or farther than ``relearn_distance`` from the
    part, that rule is learnt again where the part is and replaces the old
    one (once per context and run; see
    :class:`~drake_push.control.context.Relearning`); ``refine`` (default
    false): each push a rule chose refines that rule's table row with the
    displacement the estimate saw (:meth:`ContextRule.refined
    <drake_push.control.context.ContextRule.refined>`; meant for
    ``estimation.method: filter``, whose estimate at rest is within a few
    millimetres, where a raw reading's 1 cm would swamp a 2 cm push);
    ``refine_from`` (default ``estimate``): what the displacement is
    measured from: ``estimate``, the estimate when the push was chosen and
    when the next is (the filter's estimate after a push leans on the very
    row's prediction), or ``resting``, the mean of the sensor's readings
    while the part rested before the push and after it, which holds no
    prediction (needs ``estimation.method: filter``, whose estimator keeps
    them; each push is then judged once the next one starts).

``actions``
    The learned controller's action set (also the context controller's,
    whose rules are learnt over the same actions; the hand-coded and
    geometric behaviours have their own): ``points_per_edge`` (the paper's
    k, default 4) contact points on each edge, ``directions`` (l, default 5)
    push directions spread over ``max_angle`` (rad, default 60 degrees)
    either side of the edge's inward normal, each pushed ``push_length``
    (d, m, default 0.02): the paper's k = 4, l = 5, d = 2 cm. ``drake-push
    tune`` measures other sets (see ``docs/benchmarks.md``).

``changes``
    Obstacles that change during the run (default none): a list of
    scheduled changes, each one trigger and one action::

        changes:
          - after_pushes: 6                  # once push 6 is over
            add: {name: plug, polygon: [[0.41, 0.0], [0.45, 0.0], [0.45, 0.20], [0.41, 0.20]]}
          - at: 12.5                         # s of simulated time since the episode began
            move: door
            by: [-0.14, 0.0, 0.0]            # dx, dy (m), dtheta (rad) about its area centroid
          - at: 30.0
            move: door
            to: [[0.06, 0.37], [0.20, 0.37], [0.20, 0.40], [0.06, 0.40]]  # its new polygon
          - after_pushes: 20
            remove: plug

    The trigger is ``at`` (seconds, >= 0) or ``after_pushes`` (completed
    pushes, >= 0), exactly one. The action is exactly one of ``move: NAME``
    with ``to:`` a polygon (world frame; it may change the shape) or
    ``by: [dx, dy, dtheta]`` (a rigid motion of the obstacle about its area
    centroid); ``add: {name, polygon}``; ``remove: NAME``. The changes of
    each trigger kind form a queue, in the order given, which must be the
    order they happen (``at`` and ``after_pushes`` values each
    non-decreasing; equal ones apply together, in order). The two queues run
    side by side: their relative order is only known during the run, so all
    the changes of one obstacle (its ``add``, ``move`` and ``remove``) must
    be of one trigger kind, and the world after any set of triggers is the
    same whatever came first. With changes the obstacles' names must be
    unique; an added name must not be one in use, a moved or removed one
    must be in use at that point of its queue (a name removed may be added
    again later). Every obstacle a change adds or moves must stay on the
    table (not entirely outside the bounds) and clear of the goal pose (the
    task must stay possible in every world); one added or moved at the start
    (``at: 0`` or ``after_pushes: 0``) must also be clear of the start pose.
    When each change applies: :mod:`drake_push.world_changes`.

Every numeric setting is checked against :data:`RANGES`, one table of
physically meaningful bounds for a table-top pushing task (with the unit
and the reason of each); a value outside is refused with the key, the
value and the range, e.g. ``physics.foot_radius: 1.0 is outside [0.0001,
0.05] m``.

Any key can also be set from outside the file, as a dotted-key override
(``noise.position=0.005``, ``drake-push run --set``): :func:`load_scenario`'s
``overrides`` and :func:`with_overrides` apply them to the scenario's data
and read the result with the same checks as a file.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from drake_push.polygon import (
    Polygon,
    PolygonError,
    convex_separation,
    rotation,
    transform_points,
)
from drake_push.registry import NEIGHBOURHOOD_NAMES
from drake_push.shapes import SHAPES

#: Coarse-to-fine grid schedule: (cell size in m, theta slices). The planner
#: stops at the first level that finds a path; the last level decides
#: infeasibility. The coarsest grids that solved each kind of task in a
#: first probe: a free table 20 mm / 16 slices, corridors 7-20 mm / 16-48,
#: a gap that forces a turn 10 mm / 64, clutter 10 mm / 32, a peg with 3 mm
#: of side clearance 3-4 mm / 64-96.
DEFAULT_LEVELS: tuple[tuple[float, int], ...] = (
    (0.02, 16),
    (0.01, 32),
    (0.005, 64),
    (0.0025, 128),
)


@dataclass(frozen=True)
class Range:
    """The physically meaningful values of one numeric setting.

    Attributes:
        low, high: the allowed interval, both ends included (m, s, kg, rad,
            Pa, ... as ``unit`` says).
        unit: the unit, for the message (``""`` for a count).
        why: what the bounds stand for.
    """

    low: float
    high: float
    unit: str
    why: str

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"[{self.low:g}, {self.high:g}]{unit}"


#: Allowed values of every numeric setting a scenario may give, for a
#: table-top pushing task (a part of a few centimetres to a few decimetres,
#: pushed by a rod over a table of at most a few metres). A value outside is
#: refused with the key, the value and the range, before anything runs: a
#: setting far outside a sensible range does not fail loudly later, it
#: silently gives a run that means nothing (a 1e9 m tolerance "succeeds"
#: after one push) or one that never ends (a 1e-12 s time step). Keys of
#: ``planner.cell_size`` and ``planner.theta_slices`` also bound each level of
#: ``planner.levels``; ``coordinate`` bounds every coordinate (bounds,
#: polygons, poses).
RANGES: dict[str, Range] = {
    "coordinate": Range(-100.0, 100.0, "m", "a table top, in metres from its frame's origin"),
    "bounds.size": Range(0.02, 20.0, "m", "a table side from 2 cm to 20 m"),
    "object.height": Range(0.001, 0.5, "m", "a part a rod can push on a table: 1 mm to 50 cm tall"),
    "object.mass": Range(0.001, 50.0, "kg", "1 g to 50 kg"),
    "tolerance.position": Range(1e-4, 0.1, "m", "0.1 mm to 10 cm: small against the table"),
    "tolerance.angle": Range(1e-4, math.pi, "rad", "up to half a turn"),
    "planner.cell_size": Range(2.5e-4, 0.2, "m", "0.25 mm to 20 cm grid cells"),
    "planner.theta_slices": Range(4, 4096, "", "4 to 4096 slices a turn"),
    "planner.rotation_weight": Range(0.0, 10.0, "m/rad", "metres a radian of turning costs"),
    "physics.plant.time_step": Range(
        1e-4,
        0.02,
        "s",
        "0.1 ms, already some 12x slower than real time, to 20 ms, where contact stays stable",
    ),
    "physics.plant.penetration_allowance": Range(1e-6, 0.05, "m", "1 um to 5 cm"),
    "physics.plant.stiction_tolerance": Range(1e-6, 0.1, "m/s", "1 um/s to 10 cm/s"),
    "physics.plant.sap_near_rigid_threshold": Range(0.0, 1.0, "", "Drake's SAP parameter"),
    "physics.foot_radius": Range(1e-4, 0.05, "m", "support feet of 0.1 mm to 5 cm under the part"),
    "physics.friction.pusher_part": Range(0.01, 2.0, "", "Coulomb coefficients of real materials"),
    "physics.friction.part_table": Range(0.01, 2.0, "", "Coulomb coefficients of real materials"),
    "physics.friction.part_obstacle": Range(
        0.01, 2.0, "", "Coulomb coefficients of real materials"
    ),
    "physics.hydroelastic_modulus.table": Range(1e4, 1e11, "Pa", "foam (1e4) to steel (1e11)"),
    "physics.hydroelastic_modulus.pusher": Range(1e4, 1e11, "Pa", "foam (1e4) to steel (1e11)"),
    "physics.hydroelastic_modulus.obstacles": Range(1e4, 1e11, "Pa", "foam (1e4) to steel (1e11)"),
    "physics.dissipation": Range(0.0, 100.0, "s/m", "Hunt-Crossley dissipation"),
    "physics.obstacle_height": Range(0.002, 1.0, "m", "2 mm to 1 m tall obstacles"),
    "physics.resample_supports_every": Range(0, 100_000, "", "pushes between support changes"),
    "physics.support_sets": Range(2, 1000, "", "sets of feet drawn for the episode"),
    "pusher.radius": Range(5e-4, 0.05, "m", "a rod 1 mm to 10 cm across"),
    "pusher.push_speed": Range(1e-3, 1.0, "m/s", "1 mm/s to 1 m/s: quasi-static pushing"),
    "pusher.travel_speed": Range(1e-3, 5.0, "m/s", "1 mm/s to 5 m/s"),
    "pusher.approach_speed": Range(
        1e-3, 1.0, "m/s", "1 mm/s to 1 m/s: the last stretch before contact"
    ),
    "pusher.max_force": Range(0.01, 10_000.0, "N", "a finger's push to a robot arm's"),
    "estimation.particles": Range(10, 100_000, "", "a filter's particles: 10 to 100,000"),
    "estimation.dwell": Range(0.0, 10.0, "s", "a pause of up to 10 s after each push"),
    "actions.points_per_edge": Range(1, 20, "", "contact points on each edge (the paper's k)"),
    "actions.directions": Range(1, 31, "", "push directions per point (the paper's l)"),
    "actions.max_angle": Range(
        0.0, math.radians(89.0), "rad", "pushes into the edge: less than 90 degrees off its normal"
    ),
    "actions.push_length": Range(0.002, 0.1, "m", "one push, 2 mm to 10 cm (the paper's d)"),
    "noise.position": Range(0.0, 0.1, "m", "sensing errors up to 10 cm"),
    "noise.direction": Range(0.0, math.pi / 2, "rad", "push direction errors up to 90 degrees"),
    "noise.angle": Range(0.0, math.pi / 2, "rad", "orientation errors up to 90 degrees"),
    "run.max_pushes": Range(1, 1_000_000, "", "pushes in one episode"),
    "run.max_sim_time": Range(1e-3, 86_400.0, "s", "up to a simulated day"),
    "run.tilt_guard": Range(0.0, math.pi / 2, "rad", "0 (off) to 90 degrees off the table"),
    "run.max_traps": Range(1, 10_000, "", "stuck states re-planned around"),
    "run.simulator.max_step_size": Range(1e-6, 1.0, "s", "the integrator's step"),
    "run.simulator.accuracy": Range(1e-12, 1.0, "", "the integrator's relative accuracy"),
    "run.simulator.start_time": Range(0.0, 86_400.0, "s", "up to a simulated day"),
    "run.simulator.target_realtime_rate": Range(0.0, 1e6, "", "0: as fast as possible"),
    "context.cell_size": Range(1e-3, 0.2, "m", "1 mm to 20 cm context cells"),
    "context.theta_slices": Range(4, 1024, "", "4 to 1024 slices a turn"),
    "context.orientation_sectors": Range(1, 64, "", "rules per context code"),
    "context.trial_samples": Range(1, 100, "", "trials per action when a rule is learnt"),
    "context.trial_time_step": Range(1e-4, 0.02, "s", "as physics.plant.time_step"),
    "context.relearn_distance": Range(1e-3, 10.0, "m", "1 mm to 10 m from where a rule was learnt"),
    "changes.at": Range(0.0, 86_400.0, "s", "simulated time since the episode began: up to a day"),
    "changes.after_pushes": Range(0, 1_000_000, "", "completed pushes, as run.max_pushes"),
    "changes.by.xy": Range(-20.0, 20.0, "m", "a move across a table of up to 20 m"),
    "changes.by.theta": Range(-2 * math.pi, 2 * math.pi, "rad", "up to a full turn either way"),
    # Counts: how many of a thing a file or a command may ask for. Past
    # these, the work (or the memory for its bookkeeping) is out of any
    # run's reach, so it is refused in one line before it starts.
    "changes.count": Range(0, 1000, "", "scheduled changes in one episode (each is re-planned)"),
    "bench.seeds": Range(1, 10_000, "", "seeds per (scenario, controller) of a sweep"),
    "bench.episodes": Range(1, 1_000_000, "", "episodes of one sweep (the paper's is 2400)"),
    "bench.workers": Range(0, 256, "", "LocalCluster processes (and at most 4 per core here)"),
    "tune.seeds": Range(1, 10_000, "", "seeds per candidate and task"),
    "tune.confirm": Range(1, 1000, "", "candidates confirmed in the Drake world"),
    "tune.candidates": Range(1, 10_000, "", "action sets measured (k x l x d)"),
}

#: LocalCluster processes a sweep may start per core: past it, the load
#: starves every episode (1000 workers on 2 cores ran none in 100 s).
WORKERS_PER_CORE = 4


#: A pose's ``[x, y, theta]``: theta may be unwrapped, but not without end.
_POSE_RANGES = (
    RANGES["coordinate"],
    RANGES["coordinate"],
    Range(-1000.0, 1000.0, "rad", "an angle, unwrapped by at most some 160 turns"),
)


def _range_key(key: str) -> str:
    """The :data:`RANGES` key of a dotted key: ``planner.levels[1][0]`` is
    a ``planner.cell_size``, ``obstacles[2].polygon[0][1]`` a coordinate,
    ``changes[3].at`` a ``changes.at``, ``changes[0].by[2]`` a
    ``changes.by.theta`` (and ``by[0]``, ``by[1]`` are ``changes.by.xy``)."""
    level = re.fullmatch(r"planner\.levels\[\d+\]\[([01])\]", key)
    if level:
        return ("planner.cell_size", "planner.theta_slices")[int(level.group(1))]
    change = re.fullmatch(r"changes\[\d+\]\.(at|after_pushes|by\[([012])\])", key)
    if change:
        if change.group(2) is None:
            return f"changes.{change.group(1)}"
        return "changes.by.theta" if change.group(2) == "2" else "changes.by.xy"
    return key


class ScenarioError(ValueError):
    """A scenario file (or dict) is not valid; the message names file and key.

    Attributes:
        key: the dotted key at fault (``""`` for the whole file, ``None``
            when no key is to blame, e.g. an unreadable file).
    """

    def __init__(self, message: str, key: str | None = None):
        super().__init__(message)
        self.key = key


@dataclass(frozen=True)
class Obstacle:
    """A fixed obstacle: a polygon in the world frame."""

    name: str
    polygon: Polygon


#: The triggers of a scheduled change (``changes:``): simulated time in
#: seconds since the episode began, or a number of completed pushes.
CHANGE_TRIGGERS = ("at", "after_pushes")
#: What a scheduled change does to one obstacle.
CHANGE_ACTIONS = ("move", "add", "remove")


@dataclass(frozen=True)
class ObstacleChange:
    """One scheduled change of the obstacles (a ``changes:`` entry).

    When it applies is :mod:`drake_push.world_changes`' business; what it
    does is :meth:`apply`.

    >>> from drake_push.polygon import Polygon
    >>> box = Obstacle("box", Polygon([[0, 0], [0.1, 0], [0.1, 0.1], [0, 0.1]]))
    >>> change = ObstacleChange("after_pushes", 3, "move", "box", by=(0.2, 0.0, 0.0))
    >>> change.describe()
    "after 3 pushes: move 'box' by [0.2, 0.0, 0.0]"
    >>> change.apply((box,))[0].polygon.vertices.min(axis=0).tolist()
    [0.2, 0.0]

    Attributes:
        trigger: ``"at"`` (simulated time) or ``"after_pushes"``.
        when: seconds since the episode began (``at``) or completed pushes
            (``after_pushes``, an integer).
        action: ``"move"``, ``"add"`` or ``"remove"``.
        name: the obstacle moved, added or removed.
        polygon: the obstacle's polygon after the change (world frame): an
            added obstacle's, or a move's ``to``; ``None`` for a move ``by``
            and a removal.
        by: a move's rigid motion ``(dx, dy, dtheta)`` (m, m, rad): the
            obstacle turned by ``dtheta`` about its area centroid and shifted
            by ``(dx, dy)``; ``None`` otherwise.
    """

    trigger: str
    when: float
    action: str
    name: str
    polygon: Polygon | None = None
    by: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.trigger not in CHANGE_TRIGGERS:
            raise ValueError(
                f"trigger must be one of {', '.join(CHANGE_TRIGGERS)}, got {self.trigger!r}"
            )
        if self.action not in CHANGE_ACTIONS:
            raise ValueError(
                f"action must be one of {', '.join(CHANGE_ACTIONS)}, got {self.action!r}"
            )
        if not (math.isfinite(self.when) and self.when >= 0):
            raise ValueError(f"when must be finite and >= 0, got {self.when!r}")
        if self.trigger == "after_pushes" and self.when != int(self.when):
            raise ValueError(f"after_pushes must be a whole number of pushes, got {self.when!r}")
        if self.action == "move":
            if (self.polygon is None) == (self.by is None):
                raise ValueError("a move has exactly one of polygon (to) and by")
            if self.by is not None and len(self.by) != 3:
                raise ValueError(f"by must be (dx, dy, dtheta), got {self.by!r}")
        elif self.by is not None:
            raise ValueError(f"by goes with a move, not with {self.action}")
        elif (self.polygon is None) != (self.action == "remove"):
            raise ValueError(
                "an add needs a polygon" if self.action == "add" else "a remove takes no polygon"
            )

    def describe(self) -> str:
        """The change in words, for messages: ``at 12 s: remove 'door'``."""
        when = (
            f"at {self.when:g} s"
            if self.trigger == "at"
            else f"after {int(self.when)} push{'es' if self.when != 1 else ''}"
        )
        what = f"{self.action} {self.name!r}"
        if self.by is not None:
            what += f" by {[float(v) for v in self.by]}"
        elif self.action == "move":
            what += " to a new polygon"
        return f"{when}: {what}"

    def apply(self, obstacles: tuple[Obstacle, ...]) -> tuple[Obstacle, ...]:
        """``obstacles`` after this change: an added obstacle goes last, a
        moved one keeps its place.

        Raises:
            KeyError: a moved or removed name is not among ``obstacles``, or
                an added one is (a schedule the loader accepted never does).
        """
        names = [o.name for o in obstacles]
        if self.action == "add":
            if self.name in names:
                raise KeyError(f"{self.describe()}: an obstacle {self.name!r} is there already")
            return (*obstacles, Obstacle(self.name, self.polygon))
        if self.name not in names:
            raise KeyError(f"{self.describe()}: there is no obstacle {self.name!r}")
        if self.action == "remove":
            return tuple(o for o in obstacles if o.name != self.name)
        return tuple(
            Obstacle(o.name, self.moved(o.polygon)) if o.name == self.name else o for o in obstacles
        )

    def moved(self, polygon: Polygon) -> Polygon:
        """Where a move puts an obstacle whose polygon is ``polygon``."""
        if self.action != "move":
            raise ValueError(f"{self.describe()} is not a move")
        if self.by is None:
            return self.polygon
        dx, dy, dtheta = self.by
        centroid = polygon.centroid
        turned = (polygon.vertices - centroid) @ rotation(dtheta).T
        return Polygon(turned + centroid + np.array([dx, dy]))


@dataclass(frozen=True)
class PushedObject:
    """The pushed part: a polygon in its own frame, extruded to ``height``."""

    polygon: Polygon
    shape: str | None = None
    height: float = 0.03
    mass: float = 0.2


@dataclass(frozen=True)
class Tolerance:
    position: float = 0.01
    angle: float = 0.1


#: When the planner system re-plans: when the estimate leaves the tube
#: about the path, or at every update.
REPLAN_MODES = ("tube", "continual")


@dataclass(frozen=True)
class PlannerSettings:
    """Grid resolution schedule and the path metric's rotation weight.

    Attributes:
        levels: (cell size m, theta slices) per level, coarse to fine.
        rotation_weight: metres of translation that one radian of rotation
            costs; ``None`` means the part's radius of gyration (so rotating
            costs about the distance the part's area moves).
        replan: ``tube`` or ``continual`` (:data:`REPLAN_MODES`).
        background: the planner works on in a worker thread during a run
            (it changes how fast a re-plan answers, never what).
    """

    levels: tuple[tuple[float, int], ...] = DEFAULT_LEVELS
    rotation_weight: float | None = None
    replan: str = "tube"
    background: bool = True


#: ``MultibodyPlantConfig`` fields a scenario may set, with the types their
#: values are checked against here (Drake fills and checks the struct itself,
#: ``drake_push.sim.config``; a test keeps these names equal to Drake's).
PLANT_CONFIG_FIELDS: dict[str, type] = {
    "time_step": float,
    "penetration_allowance": float,
    "stiction_tolerance": float,
    "contact_model": str,
    "discrete_contact_approximation": str,
    "contact_surface_representation": str,
    "sap_near_rigid_threshold": float,
    "adjacent_bodies_collision_filters": bool,
    "use_sampled_output_ports": bool,
}
#: This project's defaults for ``physics.plant``, over Drake's own. The
#: "lagged" approximation kept the part's normal force steady where "sap"
#: and "similar" made it jump (and, with point-contact feet, moved push
#: outcomes 2-10x further from the fine reference). 10 ms steps with the
#: point-contact feet cost a quarter of 5 ms hydroelastic ones per push and
#: stay within the episodes' noise spread of 2 ms hydroelastic pushes in
#: free space, on a gap's edge, in a slot and in a corner, and within 1.3x
#: of it sliding along a wall (``benchmarks/bench_world_cost.py``; the
#: figures are in ``docs/benchmarks.md``, "The world's cost"). Strict
#: hydroelastic contact refuses a geometry without hydroelastic properties
#: instead of falling back to points; point-contact feet switch the
#: default to the fallback model (:attr:`PhysicsSettings.plant_config`).
PLANT_CONFIG_DEFAULTS: dict[str, Any] = {
    "time_step": 0.01,
    "discrete_contact_approximation": "lagged",
    "contact_model": "hydroelastic",
}
#: How the support feet meet the table (``physics.foot_contact``):
#: ``hydroelastic`` contact surfaces, or ``point`` contact (Drake's
#: point-pair model on each foot; every other pair stays hydroelastic).
FOOT_CONTACTS = ("hydroelastic", "point")
#: The text values Drake accepts (checked here so that ``drake-push plan``
#: refuses them too; a test builds a plant with each).
_PLANT_CHOICES = {
    "contact_model": ("hydroelastic", "hydroelastic_with_fallback", "point"),
    "discrete_contact_approximation": ("lagged", "sap", "similar", "tamsi"),
    "contact_surface_representation": ("polygon", "triangle"),
}


#: ``SimulatorConfig`` fields ``run.simulator`` may set, with their value
#: types (a test keeps these names equal to Drake's).
SIMULATOR_CONFIG_FIELDS: dict[str, type] = {
    "integration_scheme": str,
    "max_step_size": float,
    "accuracy": float,
    "use_error_control": bool,
    "start_time": float,
    "target_realtime_rate": float,
    "publish_every_time_step": bool,
}


@dataclass(frozen=True)
class Friction:
    """Coulomb friction of each contact pair (Drake combines two geometries'
    coefficients harmonically; the world assigns per-geometry values that
    give these pair values)."""

    pusher_part: float = 0.3
    part_table: float = 0.3
    part_obstacle: float = 0.3


@dataclass(frozen=True)
class HydroelasticModuli:
    """Hydroelastic moduli (Pa) of the compliant geometries."""

    table: float = 1.0e7
    pusher: float = 5.0e6
    obstacles: float = 1.0e7


@dataclass(frozen=True)
class PhysicsSettings:
    """The simulated world. ``plant`` holds the ``MultibodyPlantConfig``
    fields the scenario sets, as ``(name, value)`` pairs in its order; the
    sim layer applies them over :data:`PLANT_CONFIG_DEFAULTS`."""

    plant: tuple[tuple[str, Any], ...] = ()
    supports: str = "three_point"
    foot_radius: float = 0.003
    foot_contact: str = "point"
    friction: Friction = field(default_factory=Friction)
    hydroelastic_modulus: HydroelasticModuli = field(default_factory=HydroelasticModuli)
    dissipation: float = 5.0
    obstacle_height: float = 0.05
    resample_supports_every: int = 0
    support_sets: int = 8

    @property
    def point_feet(self) -> bool:
        """The part stands on feet that meet the table by point contact."""
        return self.supports == "three_point" and self.foot_contact == "point"

    @property
    def plant_config(self) -> dict[str, Any]:
        """The fields that differ from Drake's defaults: this project's
        defaults with the scenario's settings over them. Point-contact feet
        need Drake's ``hydroelastic_with_fallback`` model (strict
        ``hydroelastic`` refuses a geometry without hydroelastic
        properties); every other pair is still hydroelastic, as
        :func:`drake_push.sim.world.add_world` builds them."""
        defaults = dict(PLANT_CONFIG_DEFAULTS)
        if self.point_feet:
            defaults["contact_model"] = "hydroelastic_with_fallback"
        return {**defaults, **dict(self.plant)}

    # Equal when they build the same world: ``plant`` compares as applied,
    # so a default written out is the default, and its order is no physics.
    def _compared(self) -> tuple:
        fields = (getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "plant")
        return (tuple(sorted(self.plant_config.items())), *fields)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PhysicsSettings):
            return NotImplemented
        return self._compared() == other._compared()

    def __hash__(self) -> int:
        return hash(self._compared())

    @property
    def time_step(self) -> float:
        return float(self.plant_config["time_step"])


@dataclass(frozen=True)
class PusherSettings:
    """The pusher rod: a vertical cylinder of ``radius`` moved in the plane,
    pressing with at most ``max_force`` (N; ``None``: ten times the force
    that slides the part on the table,
    :func:`drake_push.sim.world.pusher_max_force`)."""

    radius: float = 0.005
    push_speed: float = 0.05
    travel_speed: float = 0.3
    max_force: float | None = None
    approach_speed: float | None = None

    @property
    def closing_speed(self) -> float:
        """The speed (m/s) of the last stretch before the estimated contact,
        where the true part may already be met: ``approach_speed``, or the
        push speed when it is not set."""
        return self.push_speed if self.approach_speed is None else float(self.approach_speed)


@dataclass(frozen=True)
class ActionSettings:
    """The learned (and context) controller's action set, the paper's
    ``k``, ``l`` and ``d`` (:func:`drake_push.control.actions.generate_actions`):
    ``points_per_edge`` contact points on each edge, ``directions`` push
    directions spread over ``[-max_angle, max_angle]`` (rad) about the edge's
    inward normal, each pushed ``push_length`` (m)."""

    points_per_edge: int = 4
    directions: int = 5
    max_angle: float = math.radians(60.0)
    push_length: float = 0.02


@dataclass(frozen=True)
class NoiseSettings:
    """Sensing and execution noise (the paper's: 1 cm, +/- 10 degrees); also
    the free-space rollout's (``drake_push.control.Noise`` is this type).

    Attributes:
        position: position sensing error, uniform in a disc of this radius (m).
        direction: push direction error, uniform in ``[-direction, direction]`` (rad).
        angle: orientation sensing error, uniform in ``[-angle, angle]`` (rad);
            not in the paper, zero by default.
    """

    position: float = 0.01
    direction: float = math.radians(10.0)
    angle: float = 0.0


#: The pose estimators ``estimation.method`` may name.
ESTIMATION_METHODS = ("raw", "filter")
#: ``context.refine_from``: what a refining push's displacement is measured from.
REFINE_SOURCES = ("estimate", "resting")


@dataclass(frozen=True)
class EstimationSettings:
    """How the part's pose is estimated from the sensor's readings:
    ``method`` ``raw`` (each reading as it comes) or ``filter`` (the
    particle filter of :mod:`drake_push.control.estimation` in the diagram,
    with ``particles`` particles; the pusher holds ``dwell`` seconds longer
    at the end of each push, so that it sees the part at rest)."""

    method: str = "raw"
    particles: int = 400
    dwell: float = 0.1


@dataclass(frozen=True)
class RunSettings:
    """An episode's budget, and how it is simulated.

    ``skip_transit``: the pusher's moves while the part rests and the pusher
    is clear of everything are not integrated but made at once
    (``drake_push.sim.transit``); ``false`` simulates every move.
    ``only_available_pushes``: the table-driven controllers (learned and
    context) choose only among the pushes the executor can make from the
    estimate (``drake_push.control.pusher_path.available_pushes``); ``false``
    chooses from the whole table, as the paper's controllers did.
    ``tilt_guard`` (rad): a push stops, and the pusher backs off, as soon
    as the part tilts further than this off the table (a part jammed against
    a wall rides up it; a narrow part tips over its feet); 0 turns it off.
    """

    max_pushes: int = 300
    max_sim_time: float = 900.0
    max_traps: int = 5
    skip_transit: bool = True
    only_available_pushes: bool = True
    tilt_guard: float = math.radians(10.0)
    #: ``SimulatorConfig`` fields the scenario sets, ``(name, value)`` pairs.
    simulator: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class ContextSettings:
    """How the local context is sensed and its rules learnt."""

    neighbourhood: str = "orthogonal"
    cell_size: float = 0.01
    theta_slices: int = 32
    orientation_sectors: int = 1
    trial_samples: int = 2
    trial_time_step: float = 0.01
    relearn: bool = True
    relearn_distance: float = 0.02
    refine: bool = False
    refine_from: str = "estimate"


@dataclass(frozen=True)
class Scenario:
    """One pushing task. Poses are ``[x, y, theta]`` arrays (m, m, rad)."""

    name: str
    bounds: tuple[float, float, float, float]
    object: PushedObject
    start: np.ndarray
    goal: np.ndarray
    obstacles: tuple[Obstacle, ...] = ()
    #: Scheduled changes of the obstacles, in the file's order
    #: (:mod:`drake_push.world_changes`); ``obstacles`` is the world before any.
    changes: tuple[ObstacleChange, ...] = ()
    tolerance: Tolerance = field(default_factory=Tolerance)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    physics: PhysicsSettings = field(default_factory=PhysicsSettings)
    pusher: PusherSettings = field(default_factory=PusherSettings)
    actions: ActionSettings = field(default_factory=ActionSettings)
    noise: NoiseSettings = field(default_factory=NoiseSettings)
    run: RunSettings = field(default_factory=RunSettings)
    context: ContextSettings = field(default_factory=ContextSettings)
    estimation: EstimationSettings = field(default_factory=EstimationSettings)
    description: str = ""
    source: str = "<dict>"

    @property
    def part(self) -> Polygon:
        return self.object.polygon

    def rotation_weight(self) -> float:
        if self.planner.rotation_weight is not None:
            return self.planner.rotation_weight
        return self.part.radius_of_gyration


_TOP_KEYS = {
    "name": True,
    "bounds": True,
    "object": True,
    "start": True,
    "goal": True,
    "description": False,
    "obstacles": False,
    "changes": False,
    "tolerance": False,
    "planner": False,
    "physics": False,
    "pusher": False,
    "actions": False,
    "noise": False,
    "run": False,
    "context": False,
    "estimation": False,
}


def _looks_numeric(text: str) -> bool:
    """A number with an exponent that YAML 1.1 left as text (``1e-9``)."""
    if "e" not in text.lower():
        return False
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


#: A message shows at most this many characters of a value.
SHOWN_CHARACTERS = 80


def shown_value(value: Any, limit: int = SHOWN_CHARACTERS) -> str:
    """``repr(value)`` for a message, kept to one short line, and never
    made whole first: a list of a billion items (YAML aliases make one in a
    few bytes) is shown by its first few, and an integer of hundreds of
    digits by its length (its text may not even be printable: Python
    refuses to write an int of over 4300 digits).

    >>> shown_value([1, 2, 3])
    '[1, 2, 3]'
    >>> shown_value(10**400)
    'an integer of about 401 digits'
    >>> len(shown_value([[0] * 1000] * 1000))
    80
    """
    text = _bounded_repr(value, limit + 1, 0)
    return text if len(text) <= limit else text[: limit - 3] + "..."


_shown = shown_value


def _bounded_repr(value: Any, budget: int, depth: int) -> str:
    """A repr of ``value`` of about ``budget`` characters at most, made
    item by item (so in time of the order of ``budget``)."""
    if budget <= 0 or depth > 20:
        return "..."
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**20:
        digits = int(abs(value).bit_length() * math.log10(2)) + 1
        return f"{'-' if value < 0 else ''}an integer of about {digits} digits"
    if isinstance(value, str):
        return repr(value[:budget]) + ("..." if len(value) > budget else "")
    if isinstance(value, (list, tuple, dict)):
        opening, closing = ("{", "}") if isinstance(value, dict) else ("[", "]")
        if isinstance(value, tuple):
            opening, closing = "(", ")"
        items = value.items() if isinstance(value, dict) else value
        parts, used = [], 2
        for item in items:
            if used >= budget:
                parts.append("...")
                break
            if isinstance(value, dict):
                key = _bounded_repr(item[0], budget - used, depth + 1)
                text = f"{key}: {_bounded_repr(item[1], budget - used - len(key) - 2, depth + 1)}"
            else:
                text = _bounded_repr(item, budget - used, depth + 1)
            parts.append(text)
            used += len(text) + 2
        return opening + ", ".join(parts) + closing
    text = repr(value)
    return text if len(text) <= budget else text[:budget] + "..."


class _Reader:
    """Checks values, raising ScenarioError with the file and key path."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, message: str) -> None:
        where = f"{self.source}: {key}: " if key else f"{self.source}: "
        raise ScenarioError(where + message, key)

    def mapping(self, key: str, value: Any, known: dict[str, bool]) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"must be a mapping, got {type(value).__name__}")
        for k in value:
            if k not in known:
                import difflib  # only for this message: it imports heapq and more

                hint = difflib.get_close_matches(str(k), list(known), n=1)
                self.fail(
                    f"{key}.{k}" if key else str(k),
                    "unknown key"
                    + (f" (did you mean {shown_value(hint[0])}?)" if hint else "")
                    + f"; known keys: {', '.join(known)}",
                )
        for k, required in known.items():
            if required and k not in value:
                self.fail(f"{key}.{k}" if key else k, "required key is missing")
        return value

    def number(self, key: str, value: Any, positive: bool = False) -> float:
        if isinstance(value, str) and _looks_numeric(value):
            mantissa, exponent = f"{float(value):e}".split("e")
            mantissa = mantissa.rstrip("0") + ("0" if mantissa.rstrip("0").endswith(".") else "")
            self.fail(
                key,
                f"must be a number, got the text {shown_value(value)}: YAML reads an exponent as a "
                f"number only with a decimal point and a signed exponent; write {mantissa}e{exponent}",
            )
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"must be a number, got {_shown(value)}")
        if isinstance(value, int):
            try:
                float(value)
            except OverflowError:
                self.fail(key, f"{_shown(value)} is too large to be a number")
        if not math.isfinite(value):
            self.fail(key, f"must be finite, got {shown_value(value)}")
        if positive and value <= 0:
            self.fail(key, f"must be positive, got {shown_value(value)}")
        self.within(key, value, RANGES.get(_range_key(key)))
        return float(value)

    def integer(self, key: str, value: Any, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            self.fail(key, f"must be an integer >= {minimum}, got {_shown(value)}")
        self.within(key, value, RANGES.get(_range_key(key)))
        return int(value)

    def within(self, key: str, value: float, allowed: Range | None) -> None:
        """Refuses ``value`` outside ``allowed`` (no check when ``None``)."""
        if allowed is not None and allowed.low == 0 and value < 0:
            self.fail(key, f"must be >= 0, got {_shown(value)}")
        if allowed is not None and not allowed.low <= value <= allowed.high:
            self.fail(key, f"{_shown(value)} is outside {allowed.describe()} ({allowed.why})")

    def vector(
        self, key: str, value: Any, length: int, allowed: tuple[Range, ...] = ()
    ) -> np.ndarray:
        """``length`` numbers; element ``i`` also within ``allowed[i]`` if given."""
        if not isinstance(value, (list, tuple)) or len(value) != length:
            self.fail(key, f"must be a list of {length} numbers, got {_shown(value)}")
        numbers = []
        for i, v in enumerate(value):
            numbers.append(self.number(f"{key}[{i}]", v))
            if allowed:
                self.within(f"{key}[{i}]", v, allowed[i])
        return np.array(numbers)

    def polygon(self, key: str, value: Any) -> Polygon:
        if not isinstance(value, (list, tuple)):
            self.fail(key, f"must be a list of [x, y] vertices, got {_shown(value)}")
        coordinate = RANGES["coordinate"]
        for i, vertex in enumerate(value):
            self.vector(f"{key}[{i}]", vertex, 2, (coordinate, coordinate))
        try:
            return Polygon(value)
        except PolygonError as error:
            self.fail(key, str(error))
        raise AssertionError  # unreachable


def scenario_from_dict(data: Any, source: str = "<dict>") -> Scenario:
    """Builds a :class:`Scenario` from parsed YAML, checking every key.

    Raises:
        ScenarioError: naming ``source`` and the key at fault.
    """
    r = _Reader(source)
    if data is None:
        r.fail("", "the file is empty")
    r.mapping("", data, _TOP_KEYS)

    name = data["name"]
    if not isinstance(name, str) or not re.fullmatch(r"[a-z0-9_]+", name):
        r.fail("name", f"must match [a-z0-9_]+, got {shown_value(name)}")
    description = data.get("description", "") or ""
    if not isinstance(description, str):
        r.fail("description", "must be text")

    coordinate = RANGES["coordinate"]
    b = r.vector("bounds", data["bounds"], 4, (coordinate,) * 4)
    if not (b[0] < b[2] and b[1] < b[3]):
        r.fail(
            "bounds",
            f"must be [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax, got {b.tolist()}",
        )
    size = RANGES["bounds.size"]
    for side, length in (("width", b[2] - b[0]), ("depth", b[3] - b[1])):
        if not size.low <= length <= size.high:
            r.fail(
                "bounds",
                f"the table's {side} {length:g} m is outside {size.describe()} ({size.why})",
            )
    bounds = tuple(float(v) for v in b)

    o = r.mapping(
        "object", data["object"], {"polygon": False, "shape": False, "height": False, "mass": False}
    )
    if ("polygon" in o) == ("shape" in o):
        r.fail("object", "give exactly one of 'polygon' and 'shape'")
    if "shape" in o:
        shape_name = o["shape"]
        if not isinstance(shape_name, str) or shape_name not in SHAPES:
            r.fail(
                "object.shape",
                f"unknown shape {shown_value(shape_name)}; known shapes: {', '.join(sorted(SHAPES))}",
            )
        polygon = SHAPES[shape_name]
    else:
        shape_name = None
        polygon = r.polygon("object.polygon", o["polygon"])
    pushed = PushedObject(
        polygon=polygon,
        shape=shape_name,
        height=r.number("object.height", o.get("height", 0.03), positive=True),
        mass=r.number("object.mass", o.get("mass", 0.2), positive=True),
    )

    raw_obstacles = data.get("obstacles") or []
    if not isinstance(raw_obstacles, list):
        r.fail("obstacles", "must be a list of {name, polygon} mappings")
    obstacles = []
    for i, entry in enumerate(raw_obstacles):
        key = f"obstacles[{i}]"
        r.mapping(key, entry, {"name": False, "polygon": True})
        obstacle_name = entry.get("name", f"obstacle_{i}")
        if not isinstance(obstacle_name, str):
            r.fail(f"{key}.name", "must be text")
        obstacles.append(Obstacle(obstacle_name, r.polygon(f"{key}.polygon", entry["polygon"])))

    t = r.mapping("tolerance", data.get("tolerance") or {}, {"position": False, "angle": False})
    tolerance = Tolerance(
        position=r.number(
            "tolerance.position", t.get("position", Tolerance.position), positive=True
        ),
        angle=r.number("tolerance.angle", t.get("angle", Tolerance.angle), positive=True),
    )

    planner = _planner_settings(r, data.get("planner") or {})
    physics = _physics_settings(r, data.get("physics") or {})
    pusher = _dataclass_from(r, "pusher", data.get("pusher") or {}, PusherSettings)
    actions = _dataclass_from(
        r, "actions", data.get("actions") or {}, ActionSettings, nonnegative=True
    )
    noise = _dataclass_from(r, "noise", data.get("noise") or {}, NoiseSettings, nonnegative=True)
    run = _run_settings(r, data.get("run") or {})
    context = _context_settings(r, data.get("context") or {})
    estimation = _estimation_settings(r, data.get("estimation") or {})
    if context.refine_from == "resting" and estimation.method != "filter":
        r.fail("context.refine_from",
               "resting needs estimation.method: filter (its estimator keeps the resting "
               f"readings), got estimation.method: {estimation.method}")  # fmt: skip

    scenario = Scenario(
        name=name,
        bounds=bounds,
        object=pushed,
        start=r.vector("start", data["start"], 3, _POSE_RANGES),
        goal=r.vector("goal", data["goal"], 3, _POSE_RANGES),
        obstacles=tuple(obstacles),
        tolerance=tolerance,
        planner=planner,
        physics=physics,
        pusher=pusher,
        actions=actions,
        noise=noise,
        run=run,
        context=context,
        estimation=estimation,
        description=description,
        source=source,
    )
    for key in ("start", "goal"):
        problem = pose_problem(scenario, getattr(scenario, key))
        if problem:
            r.fail(key, problem)
    changes = _changes(r, data.get("changes"), scenario)
    return dataclasses.replace(scenario, changes=changes) if changes else scenario


#: A trigger kind in words, for messages.
_TRIGGER_WORDS = {"at": "at a time", "after_pushes": "after pushes"}
#: The keys of a ``changes:`` entry.
_CHANGE_KEYS = (*CHANGE_TRIGGERS, "move", "to", "by", "add", "remove")


def _changes(r: _Reader, raw: Any, scenario: Scenario) -> tuple[ObstacleChange, ...]:
    """The ``changes:`` list, checked entry by entry and then replayed, each
    trigger kind's queue in its order, against the obstacles of the time."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        r.fail(
            "changes",
            "must be a list of changes, each a mapping of one trigger (at or after_pushes) "
            f"and one action (move, add or remove), got {type(raw).__name__}",
        )
    if not raw:
        return ()
    count = RANGES["changes.count"]
    if len(raw) > count.high:
        r.fail("changes", f"{len(raw)} changes are more than {count.high:g} ({count.why})")
    origin: dict[str, str] = {}  # name -> where it comes from, for messages
    for j, obstacle in enumerate(scenario.obstacles):
        if obstacle.name in origin:
            r.fail(
                f"obstacles[{j}].name",
                f"{shown_value(obstacle.name)} is also {origin[obstacle.name]}'s name: with changes, every "
                "obstacle needs a name of its own (a change names the obstacle it moves or removes)",
            )
        origin[obstacle.name] = f"obstacles[{j}]"

    changes: list[ObstacleChange] = []
    latest: dict[str, tuple[int, float]] = {}  # trigger -> (index, when) of its latest change
    kind_of: dict[str, tuple[str, int]] = {}  # name -> (trigger, index) of its first change
    for i, entry in enumerate(raw):
        change = _change(r, f"changes[{i}]", entry)
        trigger, when = change.trigger, change.when
        if trigger in latest and when < latest[trigger][1]:
            j, before = latest[trigger]
            r.fail(
                f"changes[{i}].{trigger}",
                f"{when:g} comes before changes[{j}].{trigger}: {before:g}; the changes of each "
                "trigger kind (at, after_pushes) must be listed in the order they happen",
            )
        latest[trigger] = (i, when)
        first_trigger, j = kind_of.setdefault(change.name, (trigger, i))
        if first_trigger != trigger:
            r.fail(
                f"changes[{i}].{trigger}",
                f"obstacle {shown_value(change.name)} is changed here {_TRIGGER_WORDS[trigger]} but by "
                f"changes[{j}] {_TRIGGER_WORDS[first_trigger]}: all the changes of one obstacle "
                "must have one trigger kind (at or after_pushes), since which of a time and a push "
                "count comes first is only known during the run",
            )
        changes.append(change)

    # Each queue replayed on the file's obstacles. The queues change disjoint
    # sets of obstacles (checked above), so the world is the same whatever
    # order the run interleaves them in, and each obstacle's history is its
    # queue's.
    for trigger in CHANGE_TRIGGERS:
        world = {o.name: o.polygon for o in scenario.obstacles}
        where = dict(origin)
        for i, change in enumerate(changes):
            if change.trigger != trigger:
                continue
            name, key = change.name, f"changes[{i}]"
            if change.action == "add":
                if name in world:
                    r.fail(
                        f"{key}.add.name",
                        f"obstacle {shown_value(name)} (from {where[name]}) is still there at this point of "
                        "the schedule: an added obstacle needs a name not in use",
                    )
            elif name not in world:
                gone = f" ({where[name]} removed it)" if name in where else ""
                r.fail(
                    f"{key}.{change.action}",
                    f"no obstacle {shown_value(name)} at this point of the schedule{gone}; "
                    f"obstacles then: {', '.join(world) or 'none'}",
                )
            if change.action == "remove":
                del world[name]
                where[name] = key
                continue
            if change.action == "add":
                polygon, field_key = change.polygon, f"{key}.add.polygon"
            else:
                polygon = change.moved(world[name])
                field_key = f"{key}.{'by' if change.by is not None else 'to'}"
            _check_placed(r, field_key, scenario, change, polygon)
            world[name] = polygon
            where[name] = key
    return tuple(changes)


def _change(r: _Reader, key: str, entry: Any) -> ObstacleChange:
    """One ``changes:`` entry, its keys and values checked (not yet against
    the obstacles)."""
    r.mapping(key, entry, dict.fromkeys(_CHANGE_KEYS, False))
    triggers = [k for k in CHANGE_TRIGGERS if k in entry]
    if len(triggers) != 1:
        r.fail(
            key,
            "give one trigger, not both: 'at' (s) or 'after_pushes' (completed pushes)"
            if triggers
            else "give its trigger: 'at' (s of simulated time) or 'after_pushes' (completed pushes)",
        )
    (trigger,) = triggers
    if trigger == "at":
        when: float = r.number(f"{key}.at", entry["at"])
    else:
        when = r.integer(f"{key}.after_pushes", entry["after_pushes"], 0)
    actions = [k for k in CHANGE_ACTIONS if k in entry]
    if len(actions) != 1:
        r.fail(
            key,
            f"give one action, not {' and '.join(actions)}: 'move', 'add' or 'remove'"
            if actions
            else "give its action: 'move' (with 'to' or 'by'), 'add' or 'remove'",
        )
    (action,) = actions
    for extra in ("to", "by"):
        if extra in entry and action != "move":
            r.fail(f"{key}.{extra}", f"'{extra}' goes with 'move', not with '{action}'")
    polygon = by = None
    if action == "add":
        added = r.mapping(f"{key}.add", entry["add"], {"name": True, "polygon": True})
        name = _obstacle_name(r, f"{key}.add.name", added["name"])
        polygon = r.polygon(f"{key}.add.polygon", added["polygon"])
    else:
        name = _obstacle_name(r, f"{key}.{action}", entry[action])
    if action == "move":
        if ("to" in entry) == ("by" in entry):
            r.fail(
                f"{key}.move",
                "give one of 'to' (the obstacle's new polygon) and 'by' ([dx, dy, dtheta]), "
                + ("not both" if "to" in entry else "with the move"),
            )
        if "to" in entry:
            polygon = r.polygon(f"{key}.to", entry["to"])
        else:
            dx, dy, dtheta = r.vector(f"{key}.by", entry["by"], 3)
            by = (float(dx), float(dy), float(dtheta))
    return ObstacleChange(trigger, when, action, name, polygon, by)


def _obstacle_name(r: _Reader, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        r.fail(key, f"must be an obstacle's name (text), got {_shown(value)}")
    return value


def _check_placed(
    r: _Reader, key: str, scenario: Scenario, change: ObstacleChange, polygon: Polygon
) -> None:
    """Refuses an obstacle a change adds or moves that is entirely off the
    table, over the goal, or over the start when the change is at the start."""
    what = f"{change.describe()} puts obstacle {shown_value(change.name)}"
    if not _on_table(polygon, scenario.bounds):
        r.fail(
            key,
            f"{what} entirely off the table (bounds {list(scenario.bounds)}): "
            "an obstacle must keep some of itself on the table",
        )
    if _overlaps_part(scenario, scenario.goal, polygon):
        r.fail(
            key,
            f"{what} over the goal pose {np.round(scenario.goal, 6).tolist()}: every world "
            "state must leave the goal free, or the task is impossible",
        )
    if change.when == 0 and _overlaps_part(scenario, scenario.start, polygon):
        r.fail(
            key,
            f"{what} over the start pose {np.round(scenario.start, 6).tolist()}, and the change "
            f"is made at the start ({change.trigger}: 0)",
        )


def _on_table(polygon: Polygon, bounds: tuple[float, float, float, float]) -> bool:
    """Whether some of ``polygon``'s interior is on the table."""
    xmin, ymin, xmax, ymax = bounds
    table = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    return any(convex_separation(piece, table) < -1e-9 for piece in polygon.convex_pieces)


def _overlaps_part(scenario: Scenario, pose: np.ndarray, polygon: Polygon) -> bool:
    """Whether the part at ``pose`` overlaps ``polygon`` (touching is not)."""
    for part_piece in scenario.part.convex_pieces:
        placed = transform_points(part_piece, pose)
        for piece in polygon.convex_pieces:
            if convex_separation(placed, piece) < -1e-9:
                return True
    return False


def _planner_settings(r: _Reader, p: Any) -> PlannerSettings:
    r.mapping(
        "planner",
        p,
        {"cell_size": False, "theta_slices": False, "levels": False, "rotation_weight": False,
         "replan": False, "background": False},
    )  # fmt: skip
    replan = p.get("replan", PlannerSettings.replan)
    if replan not in REPLAN_MODES:
        r.fail("planner.replan", f"must be {' or '.join(REPLAN_MODES)}, got {shown_value(replan)}")
    background = p.get("background", PlannerSettings.background)
    if not isinstance(background, bool):
        r.fail("planner.background", f"must be true or false, got {shown_value(background)}")
    if "levels" in p and ("cell_size" in p or "theta_slices" in p):
        r.fail("planner", "give either 'levels' or 'cell_size' and 'theta_slices', not both")
    levels = DEFAULT_LEVELS
    if "levels" in p:
        if not isinstance(p["levels"], list) or not p["levels"]:
            r.fail("planner.levels", "must be a non-empty list of [cell_size, theta_slices]")
        levels = []
        for i, level in enumerate(p["levels"]):
            key = f"planner.levels[{i}]"
            if not isinstance(level, (list, tuple)) or len(level) != 2:
                r.fail(key, f"must be [cell_size, theta_slices], got {shown_value(level)}")
            levels.append(
                (
                    r.number(key + "[0]", level[0], positive=True),
                    r.integer(key + "[1]", level[1], 4),
                )
            )
        levels = tuple(levels)
    elif "cell_size" in p or "theta_slices" in p:
        cell = r.number("planner.cell_size", p.get("cell_size", 0.005), positive=True)
        slices = r.integer("planner.theta_slices", p.get("theta_slices", 64), 4)
        levels = ((cell, slices),)
    weight = p.get("rotation_weight")
    if weight is not None:
        weight = r.number("planner.rotation_weight", weight)
        if weight < 0:
            r.fail("planner.rotation_weight", f"must be >= 0, got {shown_value(weight)}")
    return PlannerSettings(
        levels=levels, rotation_weight=weight, replan=replan, background=background
    )


def _estimation_settings(r: _Reader, e: Any) -> EstimationSettings:
    r.mapping("estimation", e, {f: False for f in EstimationSettings.__dataclass_fields__})
    method = e.get("method", EstimationSettings.method)
    if method not in ESTIMATION_METHODS:
        r.fail("estimation.method",
               f"must be one of {', '.join(ESTIMATION_METHODS)}, got {shown_value(method)}")  # fmt: skip
    numbers = {k: v for k, v in e.items() if k != "method"}
    settings = _dataclass_from(r, "estimation", numbers, EstimationSettings, nonnegative=True)
    if settings.particles < 1:
        r.fail(
            "estimation.particles",
            f"must be an integer >= 1, got {shown_value(settings.particles)}",
        )
    return dataclasses.replace(settings, method=method)


def _context_settings(r: _Reader, c: Any) -> ContextSettings:
    r.mapping("context", c, {f: False for f in ContextSettings.__dataclass_fields__})
    neighbourhood = c.get("neighbourhood", "orthogonal")
    if neighbourhood not in NEIGHBOURHOOD_NAMES:
        r.fail("context.neighbourhood",
               f"must be one of {', '.join(NEIGHBOURHOOD_NAMES)}, got {shown_value(neighbourhood)}")  # fmt: skip
    refine_from = c.get("refine_from", ContextSettings.refine_from)
    if refine_from not in REFINE_SOURCES:
        r.fail("context.refine_from",
               f"must be one of {', '.join(REFINE_SOURCES)}, got {shown_value(refine_from)}")  # fmt: skip
    numbers = {k: v for k, v in c.items() if k not in ("neighbourhood", "refine_from")}
    settings = _dataclass_from(r, "context", numbers, ContextSettings)
    if settings.theta_slices < 4:
        r.fail("context.theta_slices", f"must be >= 4, got {shown_value(settings.theta_slices)}")
    return dataclasses.replace(settings, neighbourhood=neighbourhood, refine_from=refine_from)


def _dataclass_from(r: _Reader, key: str, value: Any, cls: type, nonnegative: bool = False):
    """A flat settings dataclass from a mapping of numbers (ints for int fields)."""
    defaults = cls()
    names = {f: False for f in defaults.__dataclass_fields__}
    r.mapping(key, value, names)
    values = {}
    for name, raw in value.items():
        default = getattr(defaults, name)
        if default is None and raw is None:  # optional, derived when not given
            values[name] = None
        elif isinstance(default, bool):
            if not isinstance(raw, bool):
                r.fail(f"{key}.{name}", f"must be true or false, got {shown_value(raw)}")
            values[name] = raw
        elif isinstance(default, int):
            values[name] = r.integer(f"{key}.{name}", raw, 1)
        else:
            number = r.number(f"{key}.{name}", raw, positive=not nonnegative)
            if number < 0:
                r.fail(f"{key}.{name}", f"must be >= 0, got {shown_value(raw)}")
            values[name] = number
    return cls(**values)


def _run_settings(r: _Reader, value: Any) -> RunSettings:
    r.mapping("run", value, {f: False for f in RunSettings.__dataclass_fields__})
    flat = {k: v for k, v in value.items() if k not in ("simulator", "tilt_guard")}
    run = _dataclass_from(r, "run", flat, RunSettings)
    if "tilt_guard" in value:  # 0 turns the guard off
        guard = _nonnegative(r, "run.tilt_guard", value["tilt_guard"])
        run = dataclasses.replace(run, tilt_guard=guard)
    raw = r.mapping(
        "run.simulator", value.get("simulator") or {}, dict.fromkeys(SIMULATOR_CONFIG_FIELDS, False)
    )
    simulator = {}  # as given: Drake applies it over the simulator as built
    for name, raw_value in raw.items():
        key, kind = f"run.simulator.{name}", SIMULATOR_CONFIG_FIELDS[name]
        if kind is bool:
            if not isinstance(raw_value, bool):
                r.fail(key, f"must be true or false, got {shown_value(raw_value)}")
            simulator[name] = raw_value
        elif kind is str:
            if not isinstance(raw_value, str):
                r.fail(key, f"must be text, got {shown_value(raw_value)}")
            simulator[name] = raw_value  # Drake checks the scheme's name
        else:
            positive = name in ("max_step_size", "accuracy")
            simulator[name] = r.number(key, raw_value, positive=positive)
            if simulator[name] < 0:
                r.fail(key, f"must be >= 0, got {shown_value(raw_value)}")
    return dataclasses.replace(run, simulator=tuple(simulator.items()))


def _nonnegative(r: _Reader, key: str, value: Any) -> float:
    number = r.number(key, value)
    if number < 0:
        r.fail(key, f"must be >= 0, got {shown_value(value)}")
    return number


def _physics_settings(r: _Reader, p: Any) -> PhysicsSettings:
    defaults = PhysicsSettings()
    r.mapping("physics", p, {f: False for f in defaults.__dataclass_fields__})
    plant = {}  # as given: Drake applies it over our defaults (drake_push.sim.config)
    raw_plant = r.mapping(
        "physics.plant", p.get("plant") or {}, dict.fromkeys(PLANT_CONFIG_FIELDS, False)
    )
    for name, raw in raw_plant.items():
        key, kind = f"physics.plant.{name}", PLANT_CONFIG_FIELDS[name]
        if kind is float:
            plant[name] = r.number(key, raw, positive=name != "sap_near_rigid_threshold")
            if plant[name] < 0:
                r.fail(key, f"must be >= 0, got {shown_value(raw)}")
        elif kind is bool:
            if not isinstance(raw, bool):
                r.fail(key, f"must be true or false, got {shown_value(raw)}")
            plant[name] = raw
        else:
            choices = _PLANT_CHOICES[name]
            if raw not in choices:
                r.fail(key, f"must be one of {', '.join(choices)}; got {shown_value(raw)}")
            plant[name] = raw
    if plant.get("time_step", PLANT_CONFIG_DEFAULTS["time_step"]) <= 0:
        r.fail("physics.plant.time_step", "must be positive: the world is a discrete plant")
    supports = p.get("supports", defaults.supports)
    if supports not in ("three_point", "uniform"):
        r.fail("physics.supports", f"must be three_point or uniform, got {shown_value(supports)}")
    # A file that asks for strict hydroelastic contact and says nothing of
    # the feet (every file written before physics.foot_contact existed, when
    # strict hydroelastic was the default) keeps the world it asked for:
    # hydroelastic feet.
    strict = plant.get("contact_model") == "hydroelastic"
    foot_contact = p.get("foot_contact", "hydroelastic" if strict else defaults.foot_contact)
    if foot_contact not in FOOT_CONTACTS:
        r.fail(
            "physics.foot_contact",
            f"must be one of {', '.join(FOOT_CONTACTS)}; got {shown_value(foot_contact)}",
        )
    if foot_contact == "point" and supports == "three_point" and strict:
        r.fail(
            "physics.plant.contact_model",
            "hydroelastic (strict) refuses the point-contact feet of physics.foot_contact: "
            "point; use hydroelastic_with_fallback, or physics.foot_contact: hydroelastic",
        )
    friction = _dataclass_from(r, "physics.friction", p.get("friction") or {}, Friction)
    moduli = _dataclass_from(
        r, "physics.hydroelastic_modulus", p.get("hydroelastic_modulus") or {}, HydroelasticModuli
    )
    return PhysicsSettings(
        plant=tuple(plant.items()),
        supports=supports,
        foot_contact=foot_contact,
        foot_radius=r.number(
            "physics.foot_radius", p.get("foot_radius", defaults.foot_radius), True
        ),
        friction=friction,
        hydroelastic_modulus=moduli,
        dissipation=_nonnegative(
            r, "physics.dissipation", p.get("dissipation", defaults.dissipation)
        ),
        obstacle_height=r.number(
            "physics.obstacle_height", p.get("obstacle_height", defaults.obstacle_height), True
        ),
        resample_supports_every=r.integer(
            "physics.resample_supports_every",
            p.get("resample_supports_every", defaults.resample_supports_every),
            0,
        ),
        support_sets=r.integer(
            "physics.support_sets", p.get("support_sets", defaults.support_sets), 2
        ),
    )


def pose_problem(scenario: Scenario, pose: np.ndarray) -> str | None:
    """Why the part cannot stand at ``pose`` (off the table, or overlapping an
    obstacle), or ``None`` if it can. Touching is allowed."""
    placed = transform_points(scenario.part.vertices, pose)
    xmin, ymin, xmax, ymax = scenario.bounds
    tol = 1e-9
    outside = (
        (placed[:, 0] < xmin - tol)
        | (placed[:, 0] > xmax + tol)
        | (placed[:, 1] < ymin - tol)
        | (placed[:, 1] > ymax + tol)
    )
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        return (
            f"pose {np.round(pose, 6).tolist()} puts the object off the table: its vertex {i} "
            f"lands at {np.round(placed[i], 6).tolist()}, outside bounds {list(scenario.bounds)}"
        )
    for obstacle in scenario.obstacles:
        if _overlaps_part(scenario, pose, obstacle.polygon):
            return f"pose {np.round(pose, 6).tolist()} puts the object in collision with obstacle {shown_value(obstacle.name)}"
    return None


#: Overrides: ``KEY=VALUE`` strings, or a mapping of dotted keys to values.
Overrides = Iterable[str] | Mapping[str, Any]


def load_scenario(path: str | Path, overrides: Overrides = ()) -> Scenario:
    """Reads and checks a scenario YAML file, with ``overrides`` applied.

    Args:
        path: the YAML file.
        overrides: dotted-key settings applied to the file's data before it
            is checked (see :func:`parse_override`), e.g.
            ``["noise.position=0.005", "run.max_pushes=50"]``.

    Raises:
        ScenarioError: for a missing file, bad YAML, a malformed override,
            or any bad key; the message names the file and the key (and the
            override that set it).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise ScenarioError(f"{_short(path)}: cannot read the file: {reason}") from None
    return _with_data_overrides(read_yaml_text(raw, str(path)), overrides, str(path))


def read_yaml_text(raw: bytes, source: str) -> Any:
    """The YAML data of a scenario file's bytes (UTF-8, as YAML requires).

    Raises:
        ScenarioError: one line, for bytes that are not UTF-8 text (naming
            the byte and its offset), YAML that does not parse, or YAML
            nested or sized beyond what can be read (:func:`read_yaml`).
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        byte = raw[error.start : error.start + 1].hex()
        raise ScenarioError(
            f"{source}: not UTF-8 text: byte 0x{byte} at offset {error.start} cannot be decoded "
            "(a binary file, or text saved in another encoding such as Latin-1; save it as UTF-8)"
        ) from None
    return read_yaml(text, f"{source}: ")


#: The most values a scenario's YAML may hold once its aliases are expanded
#: (a scenario holds a few hundred; the suite's largest, about 200), and the
#: deepest it may nest (a polygon of a change is 5 deep). An alias repeats
#: what its anchor names, so nine aliases of nine make 9^9 values of 200
#: bytes: the "billion laughs" that filled 3 GB in a minute, refused here
#: before anything is expanded.
YAML_MAX_VALUES = 100_000
YAML_MAX_DEPTH = 64


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a document larger than
    :data:`YAML_MAX_VALUES` values or deeper than :data:`YAML_MAX_DEPTH`
    once expanded, or one whose aliases refer to themselves, after it is
    parsed and before any of it is built (the parsed node graph shares
    each anchor's node, so measuring it costs what the file is)."""

    def compose_document(self):
        node = super().compose_document()
        _check_expanded(node)
        return node


class _YamlTooLargeError(Exception):
    """YAML past :data:`YAML_MAX_VALUES` or :data:`YAML_MAX_DEPTH`."""


def _node_children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return []


def _check_expanded(root: yaml.Node) -> None:
    """Measures ``root`` as if every alias were expanded, each distinct node
    once (depth first, without recursion).

    Raises:
        _YamlTooLargeError: naming the limit passed, or the alias cycle.
    """
    measured: dict[int, tuple[int, int]] = {}  # id -> (values, depth)
    entered: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, finished = stack.pop()
        if id(node) in measured:
            continue
        children = _node_children(node)
        if not finished:
            entered.add(id(node))
            stack.append((node, True))
            for child in children:
                if id(child) in entered:
                    raise _YamlTooLargeError("an alias refers to the value it is in")
                if id(child) not in measured:
                    stack.append((child, False))
            continue
        entered.discard(id(node))
        values = 1 + sum(measured[id(c)][0] for c in children)
        depth = 1 + max((measured[id(c)][1] for c in children), default=0)
        if values > YAML_MAX_VALUES:
            raise _YamlTooLargeError(
                f"it holds more than {YAML_MAX_VALUES:,} values once its aliases are expanded "
                "(a scenario holds a few hundred)"
            )
        if depth > YAML_MAX_DEPTH:
            raise _YamlTooLargeError(f"it is nested more than {YAML_MAX_DEPTH} deep")
        measured[id(node)] = (values, depth)


def read_yaml(text: str, where: str) -> Any:
    """``text`` as YAML data, within :data:`YAML_MAX_VALUES` and
    :data:`YAML_MAX_DEPTH`: the one reader of scenario files and of
    ``--set`` values.

    Args:
        text: the YAML.
        where: what the message starts with (``"FILE: "``, say).

    Raises:
        ScenarioError: one line, for YAML that does not parse, or that is
            too large, too deep, or holds an integer of thousands of digits.
    """
    try:
        return yaml.load(text, Loader=_BoundedLoader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as error:
        problem = " ".join(str(error).split())  # one line
        raise ScenarioError(f"{where}not valid YAML: {problem}") from None
    except _YamlTooLargeError as error:
        raise ScenarioError(f"{where}not readable YAML: {error}") from None
    except RecursionError:
        raise ScenarioError(f"{where}not readable YAML: nested too deeply") from None
    except ValueError as error:  # an integer of over 4300 digits, say
        problem = " ".join(str(error).split())
        raise ScenarioError(f"{where}not readable YAML: {problem}") from None


def _short(path: Path) -> str:
    """A path for a message: a name of hundreds of characters is cut."""
    text = str(path)
    return text if len(text) <= 120 else f"{text[:60]}...{text[-40:]} ({len(text)} characters)"


def with_overrides(scenario: Scenario, overrides: Overrides = (), **settings: Any) -> Scenario:
    """``scenario`` with dotted-key settings changed, checked as a file is.

    The scenario's data (:func:`scenario_data`) gets the settings and is read
    again by :func:`scenario_from_dict`, so a bad key or value gets the
    loader's message.

    >>> s = scenario_from_dict({"name": "t", "bounds": [0, 0, 1, 1], "object": {"shape": "L"},
    ...                         "start": [0.5, 0.5, 0], "goal": [0.5, 0.5, 1]})
    >>> with_overrides(s, ["noise.position=0.005"]).noise.position
    0.005
    >>> with_overrides(s, **{"run.max_pushes": 50}).run.max_pushes
    50

    Args:
        scenario: the scenario to start from (it is not changed).
        overrides: ``KEY=VALUE`` strings (VALUE read as YAML), or a mapping
            of dotted keys to Python values.
        settings: more dotted keys and values, e.g. ``**{"noise.angle": 0.1}``.

    Raises:
        ScenarioError: for a malformed override, or a bad key or value.
    """
    pairs = _override_pairs(overrides, scenario.source) + list(settings.items())
    return _with_data_overrides(scenario_data(scenario), pairs, scenario.source)


def parse_override(text: str, source: str = "<override>") -> tuple[str, Any]:
    """``"KEY=VALUE"`` as ``(key, value)``, the value read as YAML.

    A number with an exponent that YAML 1.1 leaves as text (``1e-9``) is
    read as the number it is meant to be.

    >>> parse_override("noise.position=0.005")
    ('noise.position', 0.005)
    >>> parse_override("physics.plant.penetration_allowance=1e-4")
    ('physics.plant.penetration_allowance', 0.0001)
    >>> parse_override("planner.levels=[[0.02, 16], [0.01, 32]]")
    ('planner.levels', [[0.02, 16], [0.01, 32]])

    Raises:
        ScenarioError: when ``text`` is not ``KEY=VALUE`` with a dotted key
            or VALUE is not valid YAML.
    """
    key, equals, raw = text.partition("=")
    key = key.strip()
    if not equals:
        raise ScenarioError(
            f"{source}: override {shown_value(text)}: must be KEY=VALUE, e.g. noise.position=0.005"
        )
    shown = shown_value(text)
    _check_override_key(key, f"{source}: override {shown}")
    value = read_yaml(raw, f"{source}: override {shown}: VALUE is ")
    return key, _exponents_as_numbers(value)


def apply_overrides(data: Mapping[str, Any], overrides: Iterable[tuple[str, Any]]) -> dict:
    """A copy of a scenario's ``data`` with each ``(dotted key, value)`` set,
    the mappings on the way created as needed.

    >>> apply_overrides({"noise": {"angle": 0.1}}, [("noise.position", 0.005), ("run.max_pushes", 5)])
    {'noise': {'angle': 0.1, 'position': 0.005}, 'run': {'max_pushes': 5}}

    Raises:
        ScenarioError: when a key is not dotted names, or runs through a value
            that is not a mapping.
    """
    data = copy.deepcopy(dict(data))
    for key, value in overrides:
        _check_override_key(key, f"override {shown_value(key)}")
        *path, last = key.split(".")
        node = data
        for depth, name in enumerate(path):
            child = node.get(name)
            if child is None:
                child = node[name] = {}
            elif not isinstance(child, dict):
                where = ".".join(path[: depth + 1])
                raise ScenarioError(
                    f"override {shown_value(key)}: {where} is a {type(child).__name__}, not a mapping of keys",
                    where,
                )
            node = child
        node[last] = value
    return data


def scenario_data(scenario: Scenario) -> dict[str, Any]:
    """The scenario as the data of a file that reads back to it (what
    :func:`with_overrides` changes). Settings are written out in full,
    except a default planner schedule, and a one-level schedule is written
    as ``cell_size`` and ``theta_slices``.

    Note that the data describes the scenario's values, not the file it came
    from (a scenario built with ``dataclasses.replace`` is described as it is).
    """

    def settings(value: Any) -> dict[str, Any]:
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}

    def polygon(value: Polygon) -> list[list[float]]:
        return np.asarray(value.vertices, dtype=float).tolist()

    def change(value: ObstacleChange) -> dict[str, Any]:
        when = value.when if value.trigger == "at" else int(value.when)
        data: dict[str, Any] = {value.trigger: when}
        if value.action == "add":
            data["add"] = {"name": value.name, "polygon": polygon(value.polygon)}
        elif value.action == "remove":
            data["remove"] = value.name
        else:
            data["move"] = value.name
            if value.by is not None:
                data["by"] = list(value.by)
            else:
                data["to"] = polygon(value.polygon)
        return data

    pushed = scenario.object
    shape = (
        pushed.shape
        if pushed.shape is not None and SHAPES.get(pushed.shape) is pushed.polygon
        else None
    )
    planner: dict[str, Any] = {
        "replan": scenario.planner.replan,
        "background": scenario.planner.background,
    }
    levels = scenario.planner.levels
    if len(levels) == 1:
        planner["cell_size"], planner["theta_slices"] = levels[0]
    elif tuple(levels) != DEFAULT_LEVELS:
        planner["levels"] = [list(level) for level in levels]
    if scenario.planner.rotation_weight is not None:
        planner["rotation_weight"] = scenario.planner.rotation_weight
    physics = settings(scenario.physics)
    physics["plant"] = dict(scenario.physics.plant)
    physics["friction"] = settings(scenario.physics.friction)
    physics["hydroelastic_modulus"] = settings(scenario.physics.hydroelastic_modulus)
    run = settings(scenario.run)
    run["simulator"] = dict(scenario.run.simulator)
    return {
        "name": scenario.name,
        "description": scenario.description,
        "bounds": list(scenario.bounds),
        "object": {
            **({"shape": shape} if shape is not None else {"polygon": polygon(pushed.polygon)}),
            "height": pushed.height,
            "mass": pushed.mass,
        },
        "obstacles": [{"name": o.name, "polygon": polygon(o.polygon)} for o in scenario.obstacles],
        # Only when there are any: a scenario without changes reads as before.
        **({"changes": [change(c) for c in scenario.changes]} if scenario.changes else {}),
        "start": np.asarray(scenario.start, dtype=float).tolist(),
        "goal": np.asarray(scenario.goal, dtype=float).tolist(),
        "tolerance": settings(scenario.tolerance),
        "planner": planner,
        "physics": physics,
        "pusher": settings(scenario.pusher),
        "noise": settings(scenario.noise),
        "run": run,
        "context": settings(scenario.context),
        "estimation": settings(scenario.estimation),
    }


def _check_override_key(key: str, where: str) -> None:
    if not re.fullmatch(r"[A-Za-z0-9_]+(\.[A-Za-z0-9_]+)*", key):
        raise ScenarioError(
            f"{where}: KEY must be dotted names such as noise.position, got {shown_value(key)}"
        )


def _exponents_as_numbers(value: Any) -> Any:
    """``value`` with the text YAML 1.1 makes of ``1e-9`` read as a number."""
    if isinstance(value, str) and _looks_numeric(value):
        return float(value)
    if isinstance(value, list):
        return [_exponents_as_numbers(v) for v in value]
    if isinstance(value, dict):
        return {k: _exponents_as_numbers(v) for k, v in value.items()}
    return value


def _override_pairs(overrides: Overrides, source: str) -> list[tuple[str, Any]]:
    if isinstance(overrides, Mapping):
        return list(overrides.items())
    if isinstance(overrides, str):
        overrides = [overrides]  # one KEY=VALUE, not its characters
    return [item if isinstance(item, tuple) else parse_override(item, source) for item in overrides]


def _with_data_overrides(data: Any, overrides: Overrides, source: str) -> Scenario:
    """``scenario_from_dict`` of ``data`` with ``overrides`` applied; an error
    at an overridden key says which override set it."""
    pairs = _override_pairs(overrides, source)
    if not pairs or not isinstance(data, dict):
        return scenario_from_dict(data, source=source)  # (the file's own fault first)
    try:
        changed = apply_overrides(data, pairs)
    except ScenarioError as error:
        raise ScenarioError(f"{source}: {error}", error.key) from None
    try:
        return scenario_from_dict(changed, source=source)
    except ScenarioError as error:
        culprit = _culprit(error.key, [key for key, _ in pairs])
        if culprit is None:
            raise
        value = dict(pairs)[culprit]
        raise ScenarioError(
            f"{error} (set by the override {culprit}={shown_value(value)})", error.key
        ) from None


def _culprit(key: str | None, overridden: list[str]) -> str | None:
    """The last override at, inside or above the faulty ``key``, if any."""
    if not key:
        return None
    plain = re.sub(r"\[\d+\]", "", key)  # obstacles[0].polygon -> obstacles.polygon
    for candidate in reversed(overridden):
        if (
            plain == candidate
            or plain.startswith(candidate + ".")
            or candidate.startswith(plain + ".")
        ):
            return candidate
    return None
