"""The shape library: named parts for scenario files (``object.shape``).

Each shape is a :class:`~drake_push.polygon.Polygon` in metres, translated so
that its area centroid (the centre of mass at uniform density) is the frame's
origin, so a pose places the centre of mass.

Example:
    >>> from drake_push.shapes import shape
    >>> bool(abs(shape("L").centroid).max() < 1e-12)
    True
    >>> sorted(SHAPES)[:3]
    ['L', 'T', 'U']
"""

from __future__ import annotations

import numpy as np

from drake_push.polygon import Polygon


def _centred(vertices: list[list[float]]) -> Polygon:
    polygon = Polygon(vertices)
    return polygon.translated(-polygon.centroid)


def _regular(sides: int, circumradius: float) -> list[list[float]]:
    angles = np.arange(sides) * 2 * np.pi / sides
    return np.stack([circumradius * np.cos(angles), circumradius * np.sin(angles)], 1).tolist()


def _ellipse(width: float, height: float, sides: int = 24) -> list[list[float]]:
    """An ellipse as a ``sides``-gon (a multiple of 4) with vertices on both
    axes, so that its bounding box is exactly ``width`` x ``height``."""
    angles = np.arange(sides) * 2 * np.pi / sides
    return np.stack([width / 2 * np.cos(angles), height / 2 * np.sin(angles)], 1).tolist()


def _right_triangle(leg_x: float, leg_y: float) -> list[list[float]]:
    return [[0.0, 0.0], [leg_x, 0.0], [0.0, leg_y]]


def _box(width: float, height: float) -> list[list[float]]:
    return [[0.0, 0.0], [width, 0.0], [width, height], [0.0, height]]


def _star(points: int, outer: float, inner: float) -> list[list[float]]:
    angles = np.pi / 2 + np.arange(2 * points) * np.pi / points
    radii = np.where(np.arange(2 * points) % 2 == 0, outer, inner)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], 1).tolist()


def _crescent(outer: float, inner: float, offset: float, arc_points: int = 12) -> list[list[float]]:
    """A disc of radius ``outer`` less a disc of radius ``inner`` centred
    ``offset`` to its right: the long way round the outer circle between
    the two circles' crossings, and back along the inner one."""
    x = (outer**2 - inner**2 + offset**2) / (2 * offset)
    y = np.sqrt(outer**2 - x**2)
    outer_from = np.arctan2(y, x)
    outer_angles = np.linspace(outer_from, 2 * np.pi - outer_from, arc_points)
    inner_from = np.arctan2(-y, x - offset) + 2 * np.pi
    inner_to = np.arctan2(y, x - offset)
    # Interior points of the inner arc only: its ends are the crossings.
    inner_angles = np.linspace(inner_from, inner_to, arc_points)[1:-1]
    outer_arc = np.stack([outer * np.cos(outer_angles), outer * np.sin(outer_angles)], 1)
    inner_arc = np.stack([offset + inner * np.cos(inner_angles), inner * np.sin(inner_angles)], 1)
    return np.concatenate([outer_arc, inner_arc]).tolist()


#: The paper's L: 10 cm x 8 cm with 3 cm wide arms.
_L = [[0.0, 0.0], [0.10, 0.0], [0.10, 0.03], [0.03, 0.03], [0.03, 0.08], [0.0, 0.08]]
#: A T: 10 cm bar 3 cm deep on a 3 cm wide, 6 cm stem.
_T = [[-0.05, 0.0], [0.05, 0.0], [0.05, 0.03], [0.015, 0.03], [0.015, 0.09],
      [-0.015, 0.09], [-0.015, 0.03], [-0.05, 0.03]]  # fmt: skip
#: A U: 10 cm x 7 cm with 2.5 cm walls and a 5 cm wide notch.
_U = [[0.0, 0.0], [0.10, 0.0], [0.10, 0.07], [0.075, 0.07], [0.075, 0.025],
      [0.025, 0.025], [0.025, 0.07], [0.0, 0.07]]  # fmt: skip

#: The Push-T task's T: a 12 cm x 3 cm bar on a 3 cm x 9 cm stem.
_PUSH_T = [[-0.015, 0.0], [0.015, 0.0], [0.015, 0.09], [0.06, 0.09], [0.06, 0.12],
           [-0.06, 0.12], [-0.06, 0.09], [-0.015, 0.09]]  # fmt: skip
#: A plus: two 10 cm x 3 cm bars crossed at their middles.
_CROSS = [[0.035, 0.0], [0.065, 0.0], [0.065, 0.035], [0.10, 0.035], [0.10, 0.065],
          [0.065, 0.065], [0.065, 0.10], [0.035, 0.10], [0.035, 0.065], [0.0, 0.065],
          [0.0, 0.035], [0.035, 0.035]]  # fmt: skip
#: An E: 7 cm x 10 cm, a 2 cm spine and three 2 cm arms.
_E = [[0.0, 0.0], [0.07, 0.0], [0.07, 0.02], [0.02, 0.02], [0.02, 0.04], [0.05, 0.04],
      [0.05, 0.06], [0.02, 0.06], [0.02, 0.08], [0.07, 0.08], [0.07, 0.10], [0.0, 0.10]]  # fmt: skip
#: A Z: 9 cm x 10 cm, 2.5 cm thick top and bottom bars joined by a slanted web.
_Z = [[0.0, 0.0], [0.09, 0.0], [0.09, 0.025], [0.035, 0.025], [0.09, 0.075], [0.09, 0.10],
      [0.0, 0.10], [0.0, 0.075], [0.055, 0.075], [0.0, 0.025]]  # fmt: skip
#: An H: 9 cm x 10 cm, 2.5 cm uprights and a 2.5 cm crossbar.
_H = [[0.0, 0.0], [0.025, 0.0], [0.025, 0.0375], [0.065, 0.0375], [0.065, 0.0], [0.09, 0.0],
      [0.09, 0.10], [0.065, 0.10], [0.065, 0.0625], [0.025, 0.0625], [0.025, 0.10],
      [0.0, 0.10]]  # fmt: skip
#: A chevron: an arrowhead 10 cm wide and 8 cm tall, 3 cm thick.
_CHEVRON = [[0.0, 0.0], [0.05, 0.05], [0.10, 0.0], [0.10, 0.03], [0.05, 0.08], [0.0, 0.03]]

#: The shapes of the MIT pushing dataset (Yu et al. 2016, "More than a million
#: ways to be pushed"), at their stated sizes.
MIT_SHAPES = ("rect1", "rect2", "rect3", "tri1", "tri2", "tri3",
              "ellip1", "ellip2", "ellip3", "hex")  # fmt: skip

#: Name -> polygon, centred on its area centroid. Extend with :func:`register_shape`.
SHAPES: dict[str, Polygon] = {
    "L": _centred(_L),
    "T": _centred(_T),
    "U": _centred(_U),
    "rectangle": _centred([[0.0, 0.0], [0.10, 0.0], [0.10, 0.05], [0.0, 0.05]]),
    "square": _centred([[0.0, 0.0], [0.09, 0.0], [0.09, 0.09], [0.0, 0.09]]),
    "triangle": _centred([[0.0, 0.0], [0.10, 0.0], [0.03, 0.08]]),
    "hexagon": _centred(_regular(6, 0.05)),
    "peg": _centred([[0.0, 0.0], [0.025, 0.0], [0.025, 0.08], [0.0, 0.08]]),
    # The MIT pushing dataset's parts (widths along x, then y).
    "rect1": _centred(_box(0.090, 0.090)),
    "rect2": _centred(_box(0.090, 0.113)),
    "rect3": _centred(_box(0.135, 0.090)),
    "tri1": _centred(_right_triangle(0.126, 0.126)),
    "tri2": _centred(_right_triangle(0.126, 0.151)),
    "tri3": _centred(_right_triangle(0.126, 0.177)),
    "ellip1": _centred(_ellipse(0.105, 0.105)),
    "ellip2": _centred(_ellipse(0.105, 0.131)),
    "ellip3": _centred(_ellipse(0.105, 0.157)),
    "hex": _centred(_regular(6, 0.0605)),
    "pusht": _centred(_PUSH_T),
    # More parts, for the suite's range of sizes and concavities.
    "square_small": _centred(_box(0.05, 0.05)),
    "square_large": _centred(_box(0.12, 0.12)),
    "bar": _centred(_box(0.14, 0.04)),
    "rect_small": _centred(_box(0.06, 0.04)),
    "pentagon": _centred(_regular(5, 0.05)),
    "octagon": _centred(_regular(8, 0.055)),
    "trapezoid": _centred([[0.0, 0.0], [0.12, 0.0], [0.09, 0.06], [0.03, 0.06]]),
    "parallelogram": _centred([[0.0, 0.0], [0.10, 0.0], [0.13, 0.05], [0.03, 0.05]]),
    "cross": _centred(_CROSS),
    "e_shape": _centred(_E),
    "z_shape": _centred(_Z),
    "h_shape": _centred(_H),
    "chevron": _centred(_CHEVRON),
    "star": _centred(_star(5, 0.06, 0.025)),
    "crescent": _centred(_crescent(0.05, 0.035, 0.035)),
}


def shape(name: str) -> Polygon:
    """The library shape called ``name``.

    Raises:
        KeyError: naming the unknown shape and the known ones.
    """
    try:
        return SHAPES[name]
    except KeyError:
        raise KeyError(
            f"unknown shape {name!r}; known shapes: {', '.join(sorted(SHAPES))}"
        ) from None


def register_shape(name: str, vertices) -> Polygon:
    """Adds a shape (centred on its centroid) so scenario files can name it."""
    SHAPES[name] = _centred(vertices)
    return SHAPES[name]
