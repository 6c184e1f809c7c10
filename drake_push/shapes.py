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


#: The paper's L: 10 cm x 8 cm with 3 cm wide arms.
_L = [[0.0, 0.0], [0.10, 0.0], [0.10, 0.03], [0.03, 0.03], [0.03, 0.08], [0.0, 0.08]]
#: A T: 10 cm bar 3 cm deep on a 3 cm wide, 6 cm stem.
_T = [[-0.05, 0.0], [0.05, 0.0], [0.05, 0.03], [0.015, 0.03], [0.015, 0.09],
      [-0.015, 0.09], [-0.015, 0.03], [-0.05, 0.03]]  # fmt: skip
#: A U: 10 cm x 7 cm with 2.5 cm walls and a 5 cm wide notch.
_U = [[0.0, 0.0], [0.10, 0.0], [0.10, 0.07], [0.075, 0.07], [0.075, 0.025],
      [0.025, 0.025], [0.025, 0.07], [0.0, 0.07]]  # fmt: skip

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
