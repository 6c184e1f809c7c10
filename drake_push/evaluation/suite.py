"""The evaluation suite: 30 part shapes x 20 task layouts, as scenario files.

``drake-push suite`` writes ``scenarios/suite/``: one ordinary scenario file
per (task, shape), ``<task>__<shape>.yaml``, and ``index.json`` naming each
task's class and difficulty, each shape's source and size, and for each
scenario whether a path exists and what was changed to fit the part.

Every task is a function of the part's size: a corridor is the part's width
plus a clearance, a slot the part's width plus 3 mm a side, a table large
enough for the layout. Each file is read back by the scenario loader (which
refuses a start or goal in collision or off the table) and planned by
:func:`drake_push.planning.planner.plan`: a path found on the grid is
collision-free at every pose, the proof that the task can be done. A task
that does not fit a part is relaxed step by step (the corridor or gap
widened, the clutter drawn again, the table enlarged) until the planner
finds a path; the index's ``changes`` say what was done, and a file for
which nothing works is still written, marked ``"feasible": false`` with the
planner's reason. ``trap_pocket`` is infeasible on purpose: its goal lies in
a closed pocket, and the planner proves there is no path.

Generation is deterministic: numbers are written rounded to 0.1 mm (and
0.1 mrad), clutter is drawn from a generator seeded by :data:`SEED` and the
task, and a file's feasibility is planned from its own text, so running the
generator twice gives byte-identical files.

Example:
    >>> [t.name for t in TASKS][:3]
    ['free_short', 'free_long', 'free_turn_half']
    >>> len(TASKS), len(SUITE_SHAPES)
    (20, 30)
"""

from __future__ import annotations

import json
import math
import tempfile
import textwrap
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from drake_push.angles import wrap_angle
from drake_push.files import write_text_atomically
from drake_push.polygon import Polygon, rotation
from drake_push.scenario import Scenario, ScenarioError, scenario_from_dict
from drake_push.shapes import MIT_SHAPES
from drake_push.shapes import shape as library_shape

#: The seed of every random placement (the clutter).
SEED = 12
#: The committed suite, beside the package.
SUITE_DIR = Path(__file__).resolve().parent.parent.parent / "scenarios" / "suite"
INDEX_NAME = "index.json"
#: The ``generator`` of the index this module writes: how it knows its own.
GENERATOR = "drake_push.evaluation.suite"
#: Obstacle bars are this thick (m), as in the hand-written scenarios.
WALL = 0.02
#: Free room (m) kept around a part's bounding circle at a free start or goal.
MARGIN = 0.05
#: How many times a layout that does not fit is relaxed before giving up.
MAX_STEPS = 4
#: Touching poses (against a wall, in a corner) keep this gap (m).
TOUCH = 0.001


@dataclass(frozen=True)
class SuiteShape:
    """A part of the suite.

    Attributes:
        name: its name in the suite (file names, the index).
        library_name: its name in :mod:`drake_push.shapes` (``object.shape``).
        source: where the part comes from.
    """

    name: str
    library_name: str
    source: str

    @property
    def polygon(self) -> Polygon:
        return library_shape(self.library_name)


_MIT = "MIT pushing dataset (Yu et al. 2016)"
#: Parts added to reach 30: sizes from 5 to 14 cm, and more concavities.
_MORE = ("square_small square_large bar rect_small pentagon octagon trapezoid parallelogram "
         "cross e_shape z_shape h_shape chevron star crescent").split()  # fmt: skip
#: The 30 parts, in the index's order.
SUITE_SHAPES: tuple[SuiteShape, ...] = (
    *(SuiteShape(n, n, _MIT) for n in MIT_SHAPES),
    SuiteShape("pusht", "pusht", "Push-T (Florence et al. 2021; Chi et al. 2023)"),
    SuiteShape("l", "L", "this project: the paper's L"),
    SuiteShape("t", "T", "this project"),
    SuiteShape("u", "U", "this project"),
    SuiteShape("peg", "peg", "this project: the paper's peg (Figure 7)"),
    *(SuiteShape(n, n, "this suite") for n in _MORE),
)


def across(polygon: Polygon) -> float:
    """The part's size: the diameter (m) of the disc of the same area.

    No extent of the required parts fits the issue's "4 to 16 cm across":
    the MIT tri3 is 17.7 cm along a leg, the peg 2.5 cm wide. The
    equal-area diameter, which does not depend on orientation or aspect,
    puts all of them between 5 and 14 cm.
    """
    return 2.0 * math.sqrt(polygon.area / math.pi)


class Part:
    """The part's geometry that layouts are sized from."""

    def __init__(self, polygon: Polygon):
        self.polygon = polygon
        #: Largest distance (m) of a vertex from the centre of mass.
        self.radius = float(polygon.bounding_radius)

    def extents(self, theta: float) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the part at angle ``theta``, about
        its centre of mass."""
        placed = self.polygon.vertices @ rotation(theta).T
        return (
            float(placed[:, 0].min()),
            float(placed[:, 0].max()),
            float(placed[:, 1].min()),
            float(placed[:, 1].max()),
        )

    def width(self, theta: float) -> float:
        """The part's extent along x at angle ``theta``."""
        x0, x1, _, _ = self.extents(theta)
        return x1 - x0

    def height(self, theta: float) -> float:
        """The part's extent along y at angle ``theta``."""
        _, _, y0, y1 = self.extents(theta)
        return y1 - y0

    def narrowest(self) -> float:
        """The angle (whole degrees in [0, 180)) at which the part is
        narrowest along y: its long axis along x."""
        return _whole_degree_argmin(self.height)

    def widest(self) -> float:
        """The angle (whole degrees in [0, 180)) at which the part is widest
        along x."""
        return _whole_degree_argmin(lambda theta: -self.width(theta))


def _whole_degree_argmin(function: Callable[[float], float]) -> float:
    angles = np.radians(np.arange(180))
    # Rounded first, so that ties (a rectangle at 0 and 90 degrees) go to
    # the smaller angle on every machine.
    values = [round(function(float(a)), 9) for a in angles]
    return round(float(angles[int(np.argmin(values))]), 4)


@dataclass
class Layout:
    """A task laid out for one part, in any frame (:func:`_finish` moves
    the table's corner to the origin).

    Attributes:
        bounds: ``[xmin, ymin, xmax, ymax]``.
        obstacles: ``(name, vertices)`` pairs.
        start, goal: poses ``[x, y, theta]``.
        description: one paragraph.
        tolerance: ``(position, angle)``, or ``None`` for the defaults.
    """

    bounds: list[float]
    obstacles: list[tuple[str, list[list[float]]]]
    start: list[float]
    goal: list[float]
    description: str
    tolerance: tuple[float, float] | None = None


@dataclass(frozen=True)
class Task:
    """A task layout of the suite.

    Attributes:
        name: ``[a-z0-9_]+``.
        task_class: one of free, wall, corner, corridor, gap, peg, clutter, trap.
        difficulty: 1 (easiest) to 5.
        build: ``build(part, step)`` lays the task out; ``step`` 0 is the task
            as designed, each further step relaxes it (a wider corridor, ...).
        relaxation: what a step does, for the index's ``changes``
            (``{step}`` is the step's number, ``{twice}`` twice it and ``{cm}``
            five times it).
        feasible: ``False`` for a task infeasible on purpose.
    """

    name: str
    task_class: str
    difficulty: int
    build: Callable[[Part, int], Layout]
    relaxation: str
    feasible: bool = True


def _box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]


def _around(poses: Iterable[Sequence[float]], room: float) -> list[float]:
    """The table holding a circle of radius ``room`` about each pose."""
    xy = np.array([pose[:2] for pose in poses])
    return [*(xy.min(0) - room).tolist(), *(xy.max(0) + room).tolist()]


def _centred_x(part: Part, theta: float, x: float) -> float:
    """The x of a pose at ``theta`` whose extent along x is centred on ``x``."""
    x0, x1, _, _ = part.extents(theta)
    return x - (x0 + x1) / 2


def _cm(value: float) -> str:
    return f"{value * 100:.1f} cm"


# The free table.


def _free(distance: tuple[float, float], turn: float, what: str) -> Callable[[Part, int], Layout]:
    def build(part: Part, step: int) -> Layout:
        start, goal = [0.0, 0.0, 0.0], [distance[0], distance[1], turn]
        return Layout(
            _around([start, goal], part.radius + MARGIN + 0.025 * step), [], start, goal,
            f"The free table: {what}.",
        )  # fmt: skip

    return build


# Along a wall and into a corner. The wall's lower face is y = 0.


def _wall_slide(part: Part, step: int) -> Layout:
    _, _, _, y1 = part.extents(0.0)
    y = -TOUCH - y1
    start, goal = [0.0, y, 0.0], [0.25, y, 0.0]
    x0, x1, _, _ = part.extents(0.0)
    wall = _box(x0 - 0.03, 0.0, 0.25 + x1 + 0.03, WALL)
    bottom = y - part.radius - 0.08 - 0.05 * step
    return Layout(
        [wall[0][0] - 0.02, bottom, wall[1][0] + 0.02, WALL + 0.02], [("wall", wall)], start, goal,
        "Slide the part 25 cm along a wall, 1 mm off it from start to goal.",
    )  # fmt: skip


def _wall_approach(part: Part, step: int) -> Layout:
    x0, x1, _, y1 = part.extents(0.0)
    goal = [0.25, -TOUCH - y1, 0.0]
    start = [0.0, goal[1] - 0.15 - 0.05 * step, 0.8]
    wall = _box(-part.radius - 0.05, 0.0, 0.25 + x1 + 0.05, WALL)
    return Layout(
        [wall[0][0] - 0.02, start[1] - part.radius - MARGIN, wall[1][0] + 0.02, WALL + 0.02],
        [("wall", wall)], start, goal,
        "Bring the part from the open table, turned 0.8 rad, to rest against a wall (1 mm off it).",
    )  # fmt: skip


def _corner(far: bool) -> Callable[[Part, int], Layout]:
    def build(part: Part, step: int) -> Layout:
        x0, x1, y0, y1 = part.extents(0.0)
        goal = [-TOUCH - x1, -TOUCH - y1, 0.0]
        if far:
            start = [goal[0] - 0.25, goal[1] - 0.18 - 0.05 * step, 1.0]
            what = "from the open table, turned 1 rad"
        else:
            start = [goal[0] - 0.25 - 0.05 * step, goal[1], 0.0]
            what = "from 25 cm along the wall, against it"
        wall = _box(min(start[0], goal[0]) - part.radius - 0.05, 0.0, WALL, WALL)
        stop = _box(0.0, y0 - TOUCH - y1 - 0.03, WALL, 0.0)
        bottom = min(start[1] - part.radius - MARGIN, stop[0][1] - 0.05)
        return Layout(
            [wall[0][0] - 0.02, bottom, WALL + 0.03, WALL + 0.02], [("wall", wall), ("end_stop", stop)],
            start, goal,
            f"Seat the part in the corner a wall makes with an end stop, {what}; the goal is 1 mm "
            "off both, in a cell the planner's grid counts as blocked, and only the wall and the "
            "stop can place the part within the 6 mm tolerance under 1 cm sensing error.",
            tolerance=(0.006, 0.05),
        )  # fmt: skip

    return build


# Corridors.


def _corridor_straight(part: Part, step: int) -> Layout:
    _, _, y0, y1 = part.extents(0.0)
    gap = (y1 - y0) + 0.02 + 0.01 * step
    length = 0.20
    y = -(y0 + y1) / 2
    start, goal = [-part.radius - 0.05, y, 0.0], [length + part.radius + 0.05, y, 0.0]
    top = max(gap / 2 + 0.04, part.radius + MARGIN)
    return Layout(
        [start[0] - part.radius - MARGIN, -top, goal[0] + part.radius + MARGIN, top],
        [("block_south", _box(0.0, -top, length, -gap / 2)), ("block_north", _box(0.0, gap / 2, length, top))],
        start, goal,
        f"Push the part straight through a {_cm(length)} corridor {_cm(gap)} wide, "
        "2 cm wider than the part.",
    )  # fmt: skip


def _corridor_turns(part: Part, step: int) -> Layout:
    lane = 2 * part.radius + 0.03 + 0.02 * step
    thick = 0.03
    height = 3 * lane
    wall_1 = _box(lane, 0.0, lane + thick, 2 * lane)
    wall_2 = _box(2 * lane + thick, lane, 2 * lane + 2 * thick, height)
    start = [lane / 2, lane / 2, 0.0]
    goal = [2 * lane + 2 * thick + lane / 2, height - lane / 2, 0.0]
    return Layout(
        [0.0, 0.0, 3 * lane + 2 * thick, height], [("wall_1", wall_1), ("wall_2", wall_2)], start, goal,
        f"Through a corridor with four turns, in lanes {_cm(lane)} wide (the part can turn "
        "anywhere): up the first lane, over the first wall, down the second, under the second "
        "wall and up to the goal.",
    )  # fmt: skip


def _corridor_zigzag(part: Part, step: int) -> Layout:
    x0, x1, y0, y1 = part.extents(0.0)
    # 4 cm more than the part: room for the pusher (1 cm across) beside it
    # at the turns, with the 1 cm sensing error either side.
    lane = (x1 - x0) + 0.04 + 0.01 * step
    gap = (y1 - y0) + 0.04 + 0.01 * step
    height = 2 * gap + 0.06
    walls, x = [], lane
    for index in range(3):
        y_from, y_to = (0.0, height - gap) if index % 2 == 0 else (gap, height)
        walls.append((f"wall_{index + 1}", _box(x, y_from, x + WALL, y_to)))
        x += WALL + lane
    y = gap / 2 - (y0 + y1) / 2
    start = [lane / 2 - (x0 + x1) / 2, y, 0.0]
    goal = [x - lane / 2 - (x0 + x1) / 2, y, 0.0]
    return Layout(
        [0.0, 0.0, x, height], walls, start, goal,
        f"A zigzag corridor of three walls, in lanes {_cm(lane)} wide with {_cm(gap)} at the "
        "turns, 4 cm more than the part: it cannot always turn, and must mostly keep its angle.",
    )  # fmt: skip


# Gaps in a wall across the table; the wall's lower face is y = 0.


def _gap_layout(part: Part, theta: float, gap: float, goal_theta: float | None = None) -> tuple:
    side = max(gap / 2 + 0.15, part.radius + 0.1)
    start = [_centred_x(part, theta, 0.0), -(part.radius + 0.06), theta]
    goal_theta = theta if goal_theta is None else goal_theta
    goal = [_centred_x(part, goal_theta, 0.0), WALL + part.radius + 0.06, goal_theta]
    obstacles = [
        ("wall_west", _box(-side, 0.0, -gap / 2, WALL)),
        ("wall_east", _box(gap / 2, 0.0, side, WALL)),
    ]
    bounds = [-side, start[1] - part.radius - MARGIN, side, goal[1] + part.radius + MARGIN]
    return bounds, obstacles, start, goal


def _gap_straight(part: Part, step: int) -> Layout:
    gap = part.width(0.0) + 0.03 + 0.01 * step
    return Layout(
        *_gap_layout(part, 0.0, gap),
        f"Through a {_cm(gap)} gap in a wall, 3 cm wider than the part.",
    )


def _gap_rotation(part: Part, step: int) -> Layout:
    theta = part.widest()
    gap = part.height(part.narrowest()) + 0.015 + 0.01 * step
    widest = part.width(theta)
    return Layout(
        *_gap_layout(part, theta, gap),
        f"Through a {_cm(gap)} gap in a wall, 1.5 cm wider than the part's narrowest width: "
        f"the part starts and ends at its widest ({_cm(widest)}) across the gap, "
        + (
            "so it has to turn on the way through and back after."
            if widest > gap
            else "which is no wider than the gap: this part is round enough to pass unturned."
        ),
    )


def _gap_turn(part: Part, step: int) -> Layout:
    theta = part.narrowest()
    thin = part.height(theta)
    corridor = thin + 0.04 + 0.01 * step
    gap = thin + 0.02 + 0.01 * step
    _, _, y0, y1 = part.extents(theta)
    start = [-0.15, corridor / 2 - (y0 + y1) / 2, theta]
    goal_theta = round(theta + math.pi / 2, 4)
    goal = [_centred_x(part, goal_theta, 0.0), corridor + WALL + part.radius + 0.04, goal_theta]
    side = 0.15 + part.radius + MARGIN
    turns_in_corridor = max(part.height(a) for a in np.radians(np.arange(180))) < corridor
    return Layout(
        [-side, -WALL - 0.04, side, goal[1] + part.radius + MARGIN],
        [
            ("floor_bar", _box(-side, -WALL, side, 0.0)),
            ("wall_west", _box(-side, corridor, -gap / 2, corridor + WALL)),
            ("wall_east", _box(gap / 2, corridor, side, corridor + WALL)),
        ],
        start, goal,
        f"The part lies lengthwise in a {_cm(corridor)} corridor below a wall and must go up "
        f"through a {_cm(gap)} gap in the wall, turned a quarter. "
        + ("This part can turn in the corridor." if turns_in_corridor else
           "It is too long to turn in the corridor and to pass the gap lengthwise: it has to "
           "turn with one end in the gap."),
    )  # fmt: skip


# Peg in hole: a slotted block above the start, the slot's mouth at y = 0.


def _peg(seated: bool) -> Callable[[Part, int], Layout]:
    def build(part: Part, step: int) -> Layout:
        theta = round(part.narrowest() + math.pi / 2, 4)
        x0, x1, y0, y1 = part.extents(theta)
        clearance = 0.003 + 0.001 * step
        slot = (x1 - x0) + 2 * clearance
        depth = y1 - y0
        half = slot / 2 + 0.135
        block = [[-half, 0.0], [-slot / 2, 0.0], [-slot / 2, depth], [slot / 2, depth],
                 [slot / 2, 0.0], [half, 0.0], [half, depth + WALL], [-half, depth + WALL]]  # fmt: skip
        short = TOUCH if seated else 0.005
        goal = [-(x0 + x1) / 2, depth - short - y1, theta]
        start = [-0.13, -max(0.23, part.radius + 0.12), round(theta + 1.2, 4)]
        what = (
            "until it sits on the slot's bottom (the goal is 1 mm off it, in a cell the planner's "
            "grid counts as blocked)"
            if seated
            else "its far end 5 mm short of the slot's bottom"
        )
        return Layout(
            [-half - 0.1, start[1] - part.radius - MARGIN, half + 0.1, depth + WALL + 0.05],
            [("slotted_block", block)], start, goal,
            f"Peg-in-hole by pushing: the part, narrow end first, pushed into a {_cm(slot)} slot "
            f"({clearance * 1000:.0f} mm of clearance a side) {what}. The slot's walls, not the "
            "1 cm sensing, put the part within tolerance.",
            tolerance=(0.004, 0.05) if seated else (0.003, 0.03),
        )  # fmt: skip

    return build


# Clutter: blocks drawn at random, the same draw for every part (scaled to it).


#: The share of a clutter table that its blocks' keep-out discs cover.
CLUTTER_COVER = 0.35


def _clutter(count: int, clearance: float) -> Callable[[Part, int], Layout]:
    """``count`` blocks, ``clearance`` more than the part's narrowest width
    apart, on a table (0.6 m a side at least) that their keep-out discs
    cover :data:`CLUTTER_COVER` of."""

    def build(part: Part, step: int) -> Layout:
        # Blocks keep at least the part's narrowest width and the clearance
        # between their enclosing circles: no two of them close a way the
        # part could take turned to its narrowest.
        passage = part.height(part.narrowest()) + clearance
        largest = 0.015 + 0.4 * part.radius
        keep_out = math.sqrt(2) * (0.015 + largest) / 2 + passage / 2
        side = max(0.6, math.sqrt(count * math.pi * keep_out**2 / CLUTTER_COVER)) + 0.05 * step
        start = [part.radius + MARGIN, part.radius + MARGIN, 0.0]
        goal = [side - part.radius - MARGIN, side - part.radius - MARGIN, round(math.pi / 2, 4)]
        rng = np.random.default_rng([SEED, count, step])
        obstacles: list[tuple[str, list[list[float]]]] = []
        circles: list[tuple[np.ndarray, float]] = []
        for _ in range(100_000):
            if len(obstacles) == count:
                break
            half = rng.uniform(0.015, largest, size=2)
            angle = rng.uniform(0.0, math.pi)
            triangle = rng.uniform() < 0.3
            r = float(np.hypot(*half))
            centre = rng.uniform(r + 0.01, side - r - 0.01, size=2)
            clear_of_poses = all(
                np.hypot(*(centre - pose[:2])) > r + part.radius + 0.03 for pose in (start, goal)
            )
            clear_of_others = all(
                np.hypot(*(centre - other)) > r + other_r + passage for other, other_r in circles
            )
            if not (clear_of_poses and clear_of_others):
                continue
            corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
            if triangle:
                corners = corners[[0, 1, 3]]
            placed = corners @ rotation(angle).T + centre
            obstacles.append((f"block_{len(obstacles) + 1}", placed.tolist()))
            circles.append((centre, r))
        else:
            raise RuntimeError(f"cannot place {count} blocks on a {side:.3f} m table")
        return Layout(
            [0.0, 0.0, side, side], obstacles, start, goal,
            f"Thread the part between {count} blocks placed at random (seeded) on a "
            f"{_cm(side)} table, {_cm(passage)} or more apart (the part's narrowest width and "
            f"{clearance * 100:.0f} cm), from one corner to the other, turning a quarter.",
        )  # fmt: skip

    return build


# Traps.


def _trap_corner(part: Part, step: int) -> Layout:
    x0, x1, y0, y1 = part.extents(0.0)
    travel = 0.194
    side = max(0.40, travel + (x1 - x0) + 0.115) + 0.05 * step
    start = [side - TOUCH - x1, side - TOUCH - y1, 0.0]
    goal = [start[0] - travel, start[1], 0.0]
    return Layout(
        [0.0, 0.0, side, side], [], start, goal,
        "The part starts wedged in the table's corner, 1 mm from both rims, and must go along "
        "the top rim to a goal against it. The pushes a free-space controller wants need the "
        "pusher between the part and the rim: a trap, unless a push along the rim slides the "
        "part out (as scenarios/corner_trap.yaml).",
        tolerance=(0.01, 0.1),
    )  # fmt: skip


def _trap_pocket(part: Part, step: int) -> Layout:
    inner = 2 * part.radius + 0.03
    outer = inner / 2 + WALL
    half = outer + 2 * part.radius + 0.13
    start = [-half + part.radius + MARGIN, -half + part.radius + MARGIN, 0.0]
    x0, x1, y0, y1 = part.extents(0.0)
    goal = [-(x0 + x1) / 2, -(y0 + y1) / 2, 0.0]
    return Layout(
        [-half, -half, half, half],
        [
            ("pocket_south", _box(-outer, -outer, outer, -inner / 2)),
            ("pocket_north", _box(-outer, inner / 2, outer, outer)),
            ("pocket_west", _box(-outer, -inner / 2, -inner / 2, inner / 2)),
            ("pocket_east", _box(inner / 2, -inner / 2, outer, inner / 2)),
        ],
        start, goal,
        "The goal lies in a walled pocket with no opening: there is no collision-free path, on "
        "purpose, and the planner must say so.",
    )  # fmt: skip


_TABLE = "enlarged the table by {cm} cm"
#: The 20 tasks, easiest first within a class.
TASKS: tuple[Task, ...] = (
    Task("free_short", "free", 1, _free((0.15, 0.0), 0.0, "15 cm straight, no turn"), _TABLE),
    Task("free_long", "free", 1, _free((0.30, 0.25), 0.5, "39 cm diagonally, turning 0.5 rad"), _TABLE),
    Task("free_turn_half", "free", 2, _free((0.12, 0.0), round(math.pi / 2, 4), "12 cm, turning a quarter"), _TABLE),
    Task("free_turn_full", "free", 2, _free((0.12, 0.08), round(math.pi, 4), "14 cm, turning a half"), _TABLE),
    Task("wall_slide", "wall", 2, _wall_slide, _TABLE),
    Task("wall_approach", "wall", 2, _wall_approach, "moved the start {cm} cm further from the wall"),
    Task("corner_seat", "corner", 3, _corner(far=False), "moved the start {cm} cm further along the wall"),
    Task("corner_from_far", "corner", 3, _corner(far=True), "moved the start {cm} cm further from the wall"),
    Task("corridor_straight", "corridor", 2, _corridor_straight, "widened the corridor by {step} cm"),
    Task("corridor_turns", "corridor", 3, _corridor_turns, "widened the lanes by {twice} cm"),
    Task("corridor_zigzag", "corridor", 4, _corridor_zigzag, "widened the lanes and turns by {step} cm"),
    Task("gap_straight", "gap", 2, _gap_straight, "widened the gap by {step} cm"),
    Task("gap_rotation", "gap", 3, _gap_rotation, "widened the gap by {step} cm"),
    Task("gap_turn", "gap", 5, _gap_turn, "widened the corridor and the gap by {step} cm"),
    Task("peg_slot", "peg", 4, _peg(seated=False), "widened the slot by {step} mm a side"),
    Task("peg_deep", "peg", 5, _peg(seated=True), "widened the slot by {step} mm a side"),
    Task("clutter_sparse", "clutter", 3, _clutter(5, clearance=0.02), "drew the blocks again (draw {step}) on a table {cm} cm larger"),
    Task("clutter_dense", "clutter", 4, _clutter(9, clearance=0.01), "drew the blocks again (draw {step}) on a table {cm} cm larger"),
    Task("trap_corner", "trap", 4, _trap_corner, _TABLE),
    Task("trap_pocket", "trap", 5, _trap_pocket, _TABLE, feasible=False),
)  # fmt: skip


# Writing the files.


def _number(value: float, digits: int = 4) -> str:
    """``value`` rounded to ``digits`` decimals, written short (``0.1``, not
    ``0.1000``); never ``-0.0``."""
    rounded = round(float(value), digits) + 0.0
    text = f"{rounded:.{digits}f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def _vector(values: Sequence[float]) -> str:
    return "[" + ", ".join(_number(v) for v in values) + "]"


def _finish(layout: Layout) -> Layout:
    """The layout moved so that the table's corner is the origin, its
    angles in [-pi, pi)."""
    dx, dy = -layout.bounds[0], -layout.bounds[1]

    def moved(points: list[list[float]]) -> list[list[float]]:
        return [[x + dx, y + dy] for x, y in points]

    return Layout(
        [0.0, 0.0, layout.bounds[2] + dx, layout.bounds[3] + dy],
        [(name, moved(points)) for name, points in layout.obstacles],
        [layout.start[0] + dx, layout.start[1] + dy, float(wrap_angle(layout.start[2]))],
        [layout.goal[0] + dx, layout.goal[1] + dy, float(wrap_angle(layout.goal[2]))],
        layout.description,
        layout.tolerance,
    )


def scenario_text(name: str, library_name: str, layout: Layout) -> str:
    """The scenario file of ``layout`` for the part ``library_name``."""
    layout = _finish(layout)
    lines = [
        "# Generated by drake_push.evaluation.suite (drake-push suite): do not edit.",
        f"name: {name}",
        "description: >",
        *textwrap.wrap(layout.description, 76, initial_indent="  ", subsequent_indent="  "),
        f"bounds: {_vector(layout.bounds)}",
        "object:",
        f"  shape: {library_name}",
    ]
    if layout.obstacles:
        lines.append("obstacles:")
        for obstacle, points in layout.obstacles:
            lines += [
                f"  - name: {obstacle}",
                "    polygon: [" + ", ".join(_vector(p) for p in points) + "]",
            ]
    lines += [f"start: {_vector(layout.start)}", f"goal: {_vector(layout.goal)}"]
    if layout.tolerance is not None:
        lines += [
            "tolerance:",
            f"  position: {_number(layout.tolerance[0])}",
            f"  angle: {_number(layout.tolerance[1])}",
        ]
    return "\n".join(lines) + "\n"


@dataclass
class SuiteEntry:
    """One generated scenario: its file's text and its index entry."""

    file: str
    text: str
    index: dict = field(default_factory=dict)


def _read(text: str, source: str) -> Scenario:
    return scenario_from_dict(yaml.safe_load(text), source)


def _plan(scenario: Scenario):
    from drake_push.planning.planner import plan

    return plan(scenario)[0]


def build_entry(task: Task, suite_shape: SuiteShape) -> SuiteEntry:
    """Lays ``task`` out for ``suite_shape``, relaxing it until the planner
    finds a path (or :data:`MAX_STEPS` relaxations fail).

    Raises:
        RuntimeError: when no step gives a valid scenario file, or the
            infeasible-on-purpose task is not proven so: the generator is wrong.
    """
    name = f"{task.name}__{suite_shape.name}"
    part = Part(suite_shape.polygon)
    text = reason = None
    feasible = proven = False
    written = 0
    for step in range(MAX_STEPS + 1 if task.feasible else 1):
        candidate = scenario_text(name, suite_shape.library_name, task.build(part, step))
        try:
            scenario = _read(candidate, f"{name}.yaml")
        except ScenarioError as error:
            reason = f"the layout does not fit the part: {error}"
            continue
        text, written = candidate, step
        result = _plan(scenario)
        feasible, proven = result.feasible, result.proven_infeasible
        if feasible:
            break
        reason = f"no path: {result.message}"
    if text is None:
        raise RuntimeError(f"{name}: no layout gives a valid scenario: {reason}")
    if not task.feasible and not proven:
        raise RuntimeError(f"{name}: infeasible on purpose, but the planner did not prove it")
    changes = [
        task.relaxation.format(step=step, twice=2 * step, cm=5 * step) + " to fit the part"
        for step in range(1, written + 1)
    ]
    if not task.feasible:
        reason = "infeasible on purpose: " + reason
    elif not feasible:
        changes.append(
            f"nothing of {MAX_STEPS} relaxations fits: written as relaxed {written} times, "
            "marked infeasible"
        )
    entry = {
        "file": f"{name}.yaml",
        "name": name,
        "task": task.name,
        "task_class": task.task_class,
        "shape": suite_shape.name,
        "feasible": feasible,
        "changes": changes,
    }
    if not feasible:
        entry["reason"] = reason
    return SuiteEntry(f"{name}.yaml", text, entry)


def index_document(entries: Sequence[SuiteEntry]) -> dict:
    """The suite's ``index.json`` for ``entries``."""

    def size(polygon: Polygon) -> list[float]:
        extent = polygon.vertices.max(0) - polygon.vertices.min(0)
        return [round(float(v), 4) for v in extent]

    return {
        "version": 1,
        "generator": GENERATOR,
        "seed": SEED,
        "tasks": [
            {"task": t.name, "task_class": t.task_class, "difficulty": t.difficulty} for t in TASKS
        ],
        "shapes": [
            {
                "shape": s.name,
                "library_name": s.library_name,
                "source": s.source,
                "convex": s.polygon.is_convex,
                "size_m": size(s.polygon),
                "across_m": round(across(s.polygon), 4),
            }
            for s in SUITE_SHAPES
        ],
        "scenarios": [e.index for e in entries],
    }


def index_text(document: dict) -> str:
    """``document`` as JSON with one line per task, shape and scenario, so
    that a change to the suite is a readable diff."""
    lines = ["{"]
    for position, (key, value) in enumerate(document.items()):
        comma = "," if position < len(document) - 1 else ""
        if isinstance(value, list):
            items = [f"  {json.dumps(item)}" for item in value]
            lines += [f" {json.dumps(key)}: [", ",\n".join(items), f" ]{comma}"]
        else:
            lines.append(f" {json.dumps(key)}: {json.dumps(value)}{comma}")
    return "\n".join(lines) + "\n}\n"


def generate(
    tasks: Sequence[Task] = TASKS,
    shapes: Sequence[SuiteShape] = SUITE_SHAPES,
    progress: Callable[[str], None] | None = None,
) -> dict[str, str]:
    """The suite's files, name -> text (``index.json`` included), in memory.

    Scenarios are ordered task by task, shape by shape within a task.
    """
    entries = []
    started = time.perf_counter()
    for task in tasks:
        task_started = time.perf_counter()
        built = [build_entry(task, s) for s in shapes]
        entries += built
        if progress is not None:
            feasible = sum(e.index["feasible"] for e in built)
            changed = sum(bool(e.index["changes"]) for e in built)
            progress(
                f"{task.name}: {feasible}/{len(built)} feasible, {changed} changed to fit, "
                f"{time.perf_counter() - task_started:.1f} s ({time.perf_counter() - started:.0f} s in all)"
            )
    files = {e.file: e.text for e in entries}
    files[INDEX_NAME] = index_text(index_document(entries))
    return files


class SuiteFolderError(ValueError):
    """A folder the suite may not be written into (it would overwrite or
    remove files it did not write); the message says which and why."""


def files_written_before(folder: str | Path) -> set[str]:
    """The scenario files the suite wrote in ``folder`` before: those its
    ``index.json`` lists (none when there is no index).

    Raises:
        SuiteFolderError: the folder holds an ``index.json`` the suite did
            not write (not JSON, or of another generator): replacing it
            would lose the user's file.
    """
    index = Path(folder) / INDEX_NAME
    if not index.exists():
        return set()
    try:
        data = json.loads(index.read_text())
    except (OSError, ValueError, RecursionError):
        data = None
    if not isinstance(data, dict) or data.get("generator") != GENERATOR:
        raise SuiteFolderError(
            f"{index}: not an index the suite wrote; the suite goes in an empty folder or one "
            "it wrote before"
        )
    entries = data.get("scenarios")
    files = (
        [e.get("file") for e in entries if isinstance(e, dict)] if isinstance(entries, list) else []
    )
    # Only plain names in the folder itself: an index cannot point elsewhere.
    return {f for f in files if isinstance(f, str) and f and f == Path(f).name and f != INDEX_NAME}


def suite_file_names(
    tasks: Sequence[Task] = TASKS, shapes: Sequence[SuiteShape] = SUITE_SHAPES
) -> list[str]:
    """The scenario files :func:`generate` writes (known before it runs)."""
    return [f"{task.name}__{shape.name}.yaml" for task in tasks for shape in shapes]


def check_suite_folder(folder: str | Path, names: Iterable[str]) -> None:
    """Checks that writing the suite's ``names`` into ``folder`` replaces
    only files the suite wrote there before.

    Raises:
        SuiteFolderError: naming the first file that is not the suite's.
    """
    folder = Path(folder)
    written = files_written_before(folder)
    theirs = [n for n in names if n != INDEX_NAME and n not in written and (folder / n).exists()]
    if theirs:
        more = f" (and {len(theirs) - 1} more)" if len(theirs) > 1 else ""
        raise SuiteFolderError(
            f"{folder / theirs[0]}{more}: not a file the suite wrote (its index.json does not "
            "list it), and the suite would overwrite it; move it away or use another folder"
        )


def write_suite(folder: str | Path, files: dict[str, str]) -> list[str]:
    """Writes ``files`` into ``folder`` (created if missing), each whole,
    the index last, and removes the scenario files the suite wrote there
    before (listed in the folder's old index) that ``files`` lacks. No
    other file is touched.

    Returns:
        The names of the files removed.

    Raises:
        SuiteFolderError: before anything is written, when it would
            overwrite a file the suite did not write (:func:`check_suite_folder`).
    """
    folder = Path(folder)
    check_suite_folder(folder, files)
    written = files_written_before(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        if name != INDEX_NAME:
            write_text_atomically(folder / name, text)
    stale = sorted(n for n in written - set(files) if (folder / n).is_file())
    for name in stale:
        (folder / name).unlink()
    write_text_atomically(folder / INDEX_NAME, files[INDEX_NAME])
    return stale


def differences(folder: str | Path, files: dict[str, str]) -> list[str]:
    """How ``folder`` differs from ``files``: one line per file missing,
    different or extra (a ``.yaml`` or the index); empty when equal."""
    folder = Path(folder)
    lines = []
    for name, text in files.items():
        path = folder / name
        if not path.exists():
            lines.append(f"{name}: missing")
        elif path.read_bytes() != text.encode():
            lines.append(f"{name}: differs")
    present = {p.name for p in folder.glob("*.yaml")} | (
        {INDEX_NAME} if (folder / INDEX_NAME).exists() else set()
    )
    lines += [f"{name}: not generated" for name in sorted(present - set(files))]
    return lines


def check_suite(folder: str | Path, progress: Callable[[str], None] | None = None) -> list[str]:
    """Regenerates the suite into a temporary folder and compares it with
    ``folder``; returns the :func:`differences` (empty when in step)."""
    files = generate(progress=progress)
    with tempfile.TemporaryDirectory(prefix="drake_push_suite_") as scratch:
        write_suite(scratch, files)
        regenerated = {p.name: p.read_text() for p in Path(scratch).iterdir()}
    return differences(folder, regenerated)
