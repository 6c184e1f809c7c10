"""Polygons: normalisation, validation, convex pieces, separation tests.

shapely is the independent oracle for areas, containment and overlap.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon as ShapelyPolygon

from drake_push.polygon import (
    Polygon,
    PolygonError,
    convex_hull,
    convex_separation,
    signed_area,
    transform_points,
)
from drake_push.shapes import SHAPES

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes


def random_simple_polygon(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random polygon, star-shaped about the origin (angular gaps < pi make
    it simple), often non-convex."""
    angles = (np.arange(n) + rng.uniform(0, 0.9, n)) * 2 * np.pi / n
    radii = rng.uniform(0.3, 1.0, n)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], 1)


def random_convex(rng: np.random.Generator, n: int = 6) -> np.ndarray:
    return convex_hull(rng.normal(size=(n, 2)))


def test_clockwise_input_is_normalised_counter_clockwise():
    polygon = Polygon([[0, 0], [0, 2], [1, 2], [1, 0]])
    assert polygon.area == pytest.approx(2.0)
    assert signed_area(polygon.vertices) > 0
    assert polygon.vertices[0].tolist() == [0.0, 0.0]


def test_vertices_are_read_only():
    polygon = Polygon([[0, 0], [1, 0], [0, 1]])
    with pytest.raises(ValueError):
        polygon.vertices[0, 0] = 5.0


def test_repeated_and_closing_vertices_are_dropped():
    polygon = Polygon([[0, 0], [1, 0], [1, 0], [1, 1], [0, 0]])
    assert len(polygon) == 3


@pytest.mark.parametrize(
    "vertices, message",
    [
        ([[0, 0], [1, 0]], "at least 3"),
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "edges 0"),
        ([[0, 0], [1, 0], [2, 0]], "fold back|zero area"),
        ([[0, 0], [1, 0], [float("nan"), 1]], "vertex 2"),
        ([[0, 0], [2, 0], [2, 2], [1, -1], [0, 2]], "cross"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "pairs"),
    ],
)
def test_bad_polygons_are_refused_naming_the_fault(vertices, message):
    with pytest.raises(PolygonError, match=message):
        Polygon(vertices)


@pytest.mark.parametrize("seed", range(30))
def test_convex_pieces_tile_the_polygon(seed):
    rng = np.random.default_rng(seed)
    polygon = Polygon(random_simple_polygon(rng, int(rng.integers(4, 12))))
    reference = ShapelyPolygon(polygon.vertices)
    pieces = polygon.convex_pieces
    assert sum(signed_area(p) for p in pieces) == pytest.approx(polygon.area, rel=1e-9)
    union = shapely.union_all([ShapelyPolygon(p) for p in pieces])
    assert union.symmetric_difference(reference).area < 1e-9 * polygon.area
    for piece in pieces:
        assert Polygon(piece).is_convex


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_library_shapes_decompose_exactly(name):
    polygon = SHAPES[name]
    assert sum(signed_area(p) for p in polygon.convex_pieces) == pytest.approx(polygon.area)
    assert polygon.is_convex == (len(polygon.convex_pieces) == 1)


def test_centroid_and_radius_of_gyration_of_a_rectangle():
    a, b = 0.10, 0.05
    polygon = Polygon([[1, 2], [1 + a, 2], [1 + a, 2 + b], [1, 2 + b]])
    np.testing.assert_allclose(polygon.centroid, [1 + a / 2, 2 + b / 2], atol=1e-12)
    assert polygon.radius_of_gyration == pytest.approx(np.sqrt((a * a + b * b) / 12))


@pytest.mark.parametrize("seed", range(5))
def test_contains_agrees_with_shapely(seed):
    rng = np.random.default_rng(seed)
    polygon = Polygon(random_simple_polygon(rng, 9))
    points = rng.uniform(-1, 1, size=(2000, 2))
    expected = shapely.contains_xy(ShapelyPolygon(polygon.vertices), points[:, 0], points[:, 1])
    assert np.array_equal(polygon.contains(points), expected)


def test_separation_agrees_with_shapely_on_random_pairs(rng):
    overlaps_seen = 0
    for _ in range(400):
        a, b = random_convex(rng), random_convex(rng) + rng.uniform(-3, 3, 2)
        gap = float(convex_separation(a, b))
        shapely_a, shapely_b = ShapelyPolygon(a), ShapelyPolygon(b)
        overlapping = shapely_a.intersection(shapely_b).area > 1e-12
        overlaps_seen += overlapping
        if overlapping:
            assert gap < 0
        else:
            assert gap >= -1e-12
            # The SAT gap is a lower bound on the true distance.
            assert gap <= shapely_a.distance(shapely_b) + 1e-12
    assert 50 < overlaps_seen < 350  # both cases were exercised


def test_separation_broadcasts_over_poses():
    square = Polygon([[0, 0], [1, 0], [1, 1], [0, 1]]).vertices
    moved = np.stack([transform_points(square, [x, 0.0, 0.0]) for x in (0.5, 1.0, 2.0)])
    np.testing.assert_allclose(convex_separation(moved, square[None]), [-0.5, 0.0, 1.0])
