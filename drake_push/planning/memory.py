"""Memory guards: every grid's bytes estimated before it is allocated.

A grid of cells over the table (the planner's C-space and navigation
function, the local context's C-space) costs memory in proportion to its
cells, and a fine cell size or many theta slices make it grow as their
product: a 0.05 mm context grid is 7.6 GiB, 10^12 slices 7 TiB. Such a grid
is refused, in one line and before anything is allocated, when its
estimate exceeds :func:`memory_budget`: half the memory the machine has
available now (``MemAvailable`` of ``/proc/meminfo``, else
``os.sysconf``), and never more than :data:`MEMORY_CAP`.

The estimates (:func:`cspace_bytes`, :func:`search_bytes`) are upper
bounds of the peak that building takes (a test measures them with
``tracemalloc``), so that a refused run fails in milliseconds and an
accepted one does not die of an allocation halfway.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from drake_push.polygon import Polygon

#: The share of the machine's available memory one grid may take.
MEMORY_FRACTION = 0.5
#: The most one grid may take, whatever the machine has (bytes).
MEMORY_CAP = 16 * 2**30
#: Slack on the estimates: numpy's temporaries beyond those counted.
ESTIMATE_SLACK = 1.5
#: Directions added to every C-obstacle's half-planes (as in ``cspace``).
_EXTRA_DIRECTIONS = 16


class GridTooLargeError(ValueError):
    """A grid would need more cells or memory than allowed; the message
    says which grid, its size, the budget and what to change."""


def available_memory() -> int:
    """Bytes of memory the machine has available now (free plus what the
    kernel can reclaim); :data:`MEMORY_CAP` if the system does not say."""
    try:
        with open("/proc/meminfo") as stream:
            for line in stream:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return MEMORY_CAP


def memory_budget() -> int:
    """The bytes one grid may take: :data:`MEMORY_FRACTION` of the available
    memory, at most :data:`MEMORY_CAP`."""
    return int(min(MEMORY_CAP, MEMORY_FRACTION * available_memory()))


def format_bytes(count: float) -> str:
    """``count`` bytes in binary units, e.g. ``'7.6 GiB'``."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(count) < 1024 or unit == "PiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1024
    raise AssertionError  # unreachable


def check_memory(estimate: float, what: str, advice: str, budget: int | None = None) -> None:
    """Refuses an allocation of ``estimate`` bytes over the budget.

    Args:
        estimate: bytes the allocation would take.
        what: the grid, for the message (``"the planner's 1 mm / 64-slice grid"``).
        advice: the settings to change, for the message.
        budget: bytes allowed (default :func:`memory_budget`).

    Raises:
        GridTooLargeError: one line naming the grid, the estimate and the budget.
    """
    budget = memory_budget() if budget is None else budget
    if estimate > budget:
        raise GridTooLargeError(
            f"{what} would need about {format_bytes(estimate)} of memory, more than the "
            f"{format_bytes(budget)} allowed (half the memory available, at most "
            f"{format_bytes(MEMORY_CAP)}); {advice}"
        )


def _pieces(polygon: Polygon) -> list[int]:
    return [len(p) for p in polygon.convex_pieces]


def cspace_bytes(part: Polygon, obstacles: Sequence[Polygon], shape: Sequence[int]) -> float:
    """An upper bound of the peak bytes :func:`~drake_push.planning.cspace.build_cspace`
    (or ``build_surely_blocked``) takes for a grid of ``shape``.

    Per theta slice, each part piece of ``n`` vertices keeps its swept
    vertices and hull normals (about 64n bytes) and needs as much again
    while sorting them; each pair of an obstacle piece (``v`` vertices) and
    a part piece keeps ``M = v + 20 + 2n`` half-planes (24 bytes each) and
    needs ``8 M max(v, 2n)`` bytes while computing their offsets; the
    rasteriser copies all half-planes twice. Per cell: the free mask and
    two more masks while it is built (3 bytes).
    """
    nx, ny, slices = (int(v) for v in shape)
    part_pieces = _pieces(part)
    obstacle_pieces = [v for o in obstacles for v in _pieces(o)]
    per_slice = 96.0 + 64.0 * sum(part_pieces) + 128.0 * max(part_pieces)
    halfplanes, transient = 0.0, 0.0
    widest = 0
    for v in obstacle_pieces:
        for n in part_pieces:
            rows = v + 4 + _EXTRA_DIRECTIONS + 2 * n
            widest = max(widest, rows)
            halfplanes += 24.0 * rows
            transient = max(transient, 8.0 * rows * (max(v, 2 * n) + 4))
    pairs = len(obstacle_pieces) * len(part_pieces)
    per_slice += halfplanes + transient + 2 * 24.0 * widest * pairs + 8.0 * pairs
    per_slice += 2.0 * (nx + ny)  # the walls' masks per row and column
    cells = float(nx) * ny * slices
    return ESTIMATE_SLACK * (3.0 * cells + slices * per_slice)


def search_bytes(cells: float) -> float:
    """Bytes of the navigation function's search over ``cells`` cells
    (:class:`~drake_push.planning.search.GridSearch`: a state byte, two
    doubles and three indices a cell)."""
    index = 4 if cells < 2**31 else 8
    return float(cells) * (1 + 8 + 8 + 3 * index)


__all__ = [
    "ESTIMATE_SLACK",
    "MEMORY_CAP",
    "MEMORY_FRACTION",
    "GridTooLargeError",
    "available_memory",
    "check_memory",
    "cspace_bytes",
    "format_bytes",
    "memory_budget",
    "search_bytes",
]
