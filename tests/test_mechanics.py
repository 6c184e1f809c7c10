"""Oracles and properties of the quasi-static pushing model (drake_push.mechanics)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar

from drake_push.mechanics import (
    CCW,
    CW,
    UNDETERMINED,
    push_displacements,
    pusher_start,
    quasistatic_twist,
    rotation_sense,
    sample_three_point_supports,
    simulate_push,
    solve_quasistatic,
    uniform_supports,
)
from drake_push.mechanics.supports import (
    FOOT_MIN_AREA_FRACTION,
    FOOT_MIN_EDGE_DISTANCE,
    FOOT_MIN_LOAD_SHARE,
    MIN_AREA_FRACTION,
    MIN_LOAD_SHARE,
    barycentric,
    foot_edge_distance,
    least_width,
    sample_feet,
)
from drake_push.polygon import Polygon
from drake_push.shapes import shape

SHAPES = ["L", "square", "triangle", "T"]
SIDE = 0.09
SQUARE = Polygon(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * SIDE / 2)


def random_pushes(polygon: Polygon, count: int, rng: np.random.Generator, max_angle=1.3):
    """Contact points on random edges, inward normals, pusher velocities within
    ``max_angle`` of the normal."""
    v = polygon.vertices
    e = rng.integers(len(v), size=count)
    a, b = v[e], v[(e + 1) % len(v)]
    point = a + rng.uniform(0.02, 0.98, (count, 1)) * (b - a)
    normal = np.stack([-(b - a)[:, 1], (b - a)[:, 0]], 1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    angle = rng.uniform(-max_angle, max_angle, count)
    c, s = np.cos(angle), np.sin(angle)
    velocity = np.stack(
        [c * normal[:, 0] - s * normal[:, 1], s * normal[:, 0] + c * normal[:, 1]], 1
    )
    return point, normal, 0.01 * velocity


def power(twist, points, weights):
    v = np.stack([twist[0] - twist[2] * points[:, 1], twist[1] + twist[2] * points[:, 0]], 1)
    return float((weights * np.linalg.norm(v, axis=1)).sum())


def friction_wrench(twist, points, weights):
    """Gradient of the power (the pusher's wrench), supports at zero speed left out."""
    v = np.stack([twist[0] - twist[2] * points[:, 1], twist[1] + twist[2] * points[:, 0]], 1)
    speed = np.linalg.norm(v, axis=1)
    moving = speed > 1e-12 * np.abs(twist).max()
    u = v[moving] / speed[moving, None]
    w, r = weights[moving], points[moving]
    return np.array([w @ u[:, 0], w @ u[:, 1], w @ (r[:, 0] * u[:, 1] - r[:, 1] * u[:, 0])])


def cross2(a, b):
    """z-component of the cross product of 2-vectors (broadcast)."""
    a, b = np.asarray(a), np.asarray(b)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def contact_velocity(twist, point):
    return np.array([twist[0] - twist[2] * point[1], twist[1] + twist[2] * point[0]])


def brute_force_twist(points, loads, p, n, v, mu):
    """An independent solution: scipy minimisers for each contact mode, then the
    mode whose consistency condition holds."""
    w = loads / loads.sum()
    t = np.array([-n[1], n[0]])
    if n @ v <= 0:
        return np.zeros(3)
    if mu > 0:
        e, x0 = np.array([p[1], -p[0], 1.0]), np.array([v[0], v[1], 0.0])
        res = minimize_scalar(
            lambda s: power(x0 + s * e, points, w), bracket=(-1e3, 1e3), tol=1e-14
        )
        xi = x0 + res.x * e
        f = friction_wrench(xi, points, w)[:2]
        if f @ n > 0 and abs(f @ t) <= mu * (f @ n):
            return xi
    candidates = []
    for sigma in (1, -1) if mu > 0 else (1,):
        f = (n + sigma * mu * t) / np.hypot(1, mu)
        a = np.array([f[0], f[1], p[0] * f[1] - p[1] * f[0]])
        q, _ = np.linalg.qr(np.column_stack([a, np.eye(3)[:, :2]]))
        basis, x0 = q[:, 1:3], a / (a @ a)
        best = min(
            (
                minimize(
                    lambda z, x0=x0, basis=basis: power(x0 + basis @ z, points, w),
                    start,
                    method="Nelder-Mead",
                    options=dict(xatol=1e-10, fatol=1e-15, maxiter=5000),
                )
                for start in ([0, 0], [30, -30])
            ),
            key=lambda r: r.fun,
        )
        xi = x0 + basis @ best.x
        vn = contact_velocity(xi, p) @ n
        if vn <= 0:
            continue
        xi = xi * (n @ v) / vn
        slip = (contact_velocity(xi, p) - v) @ t
        candidates.append((max(0.0, sigma * slip), tuple(xi)))
    return np.array(min(candidates)[1])


@pytest.fixture(scope="module")
def three_point():
    rng = np.random.default_rng(7)
    return {name: sample_three_point_supports(shape(name), 400, rng) for name in SHAPES}


def test_pure_layers_do_not_import_pydrake():
    code = (
        "import sys, drake_push.mechanics, drake_push.control, drake_push.control.plots; "
        "sys.exit(1 if any(m.split('.')[0] == 'pydrake' for m in sys.modules) else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# --- supports -------------------------------------------------------------------


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.quick
def test_three_point_supports_are_balanced_and_inside(name, three_point):
    polygon, d = shape(name), three_point[name]
    assert d.points.shape == (400, 3, 2) and d.loads.shape == (400, 3)
    assert np.all(d.loads >= MIN_LOAD_SHARE * 1.0 - 1e-12)
    np.testing.assert_allclose(d.loads.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        d.centre_of_friction, np.broadcast_to(polygon.centroid, (400, 2)), atol=1e-12
    )
    assert polygon.contains(d.points.reshape(-1, 2)).all()
    e1, e2 = d.points[:, 1] - d.points[:, 0], d.points[:, 2] - d.points[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert area.min() >= MIN_AREA_FRACTION * polygon.area
    np.testing.assert_allclose(barycentric(d.points, polygon.centroid), d.loads, atol=1e-12)


def test_three_point_supports_are_seeded():
    a = sample_three_point_supports(shape("L"), 20, np.random.default_rng(3), weight=2.0)
    b = sample_three_point_supports(shape("L"), 20, np.random.default_rng(3), weight=2.0)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_allclose(a.loads.sum(axis=1), 2.0)


def edge_distances(feet) -> np.ndarray:
    """The centre of mass's distance to each side of the feet's triangle
    (it is the loads' balance point)."""
    points, loads = feet.points.reshape(3, 2), feet.loads.reshape(3)
    com = loads @ points
    out = []
    for i in range(3):
        a, b = points[(i + 1) % 3], points[(i + 2) % 3]
        edge = b - a
        out.append(abs(edge[0] * (com - a)[1] - edge[1] * (com - a)[0]) / np.hypot(*edge))
    return np.array(out)


def test_feet_keep_the_centre_of_mass_clear_of_their_sides():
    """A 14 x 4 cm bar: the stability rule turns away the thin triangles a
    part tips over (a side 2 mm from the centre of mass tipped the bar
    under ordinary pushes), and a part too narrow for 5 mm gets a fifth of
    its width."""
    bar = shape("bar")
    assert least_width(bar) == pytest.approx(0.04)
    assert foot_edge_distance(bar) == FOOT_MIN_EDGE_DISTANCE
    thin = [edge_distances(sample_feet(bar, seed)).min() for seed in range(40)]
    assert min(thin) >= FOOT_MIN_EDGE_DISTANCE
    loose = [
        edge_distances(sample_three_point_supports(
            bar, 1, np.random.default_rng([seed, 1]), min_load_share=FOOT_MIN_LOAD_SHARE,
            min_area_fraction=FOOT_MIN_AREA_FRACTION)).min()
        for seed in range(40)
    ]  # fmt: skip
    assert min(loose) < 0.8 * FOOT_MIN_EDGE_DISTANCE  # the rule has something to turn away
    narrow = Polygon([[0.0, 0.0], [0.1, 0.0], [0.1, 0.01], [0.0, 0.01]])
    assert foot_edge_distance(narrow) == pytest.approx(0.002)
    assert edge_distances(sample_feet(narrow, 0)).min() >= 0.002 - 1e-12


@pytest.mark.parametrize("name", SHAPES)
def test_feet_are_one_strict_draw_from_their_own_stream(name):
    polygon = shape(name)
    for seed, index, stream in [(0, 0, 1), (4, 0, 6), (4, 2, 6), (7, 1, 1)]:
        feet = sample_feet(polygon, seed, index, stream=stream)
        # The words of the episodes recorded before issue 11: the index only
        # for sets after the first.
        words = [seed, stream] + ([index] if index else [])
        d = sample_three_point_supports(polygon, 1, np.random.default_rng(words),
                                        min_load_share=FOOT_MIN_LOAD_SHARE,
                                        min_area_fraction=FOOT_MIN_AREA_FRACTION,
                                        min_edge_distance=foot_edge_distance(polygon))  # fmt: skip
        np.testing.assert_array_equal(feet.points, d.points[0])
        np.testing.assert_array_equal(feet.loads, d.loads[0])
        assert feet.points.shape == (3, 2) and feet.loads.sum() == pytest.approx(1.0)
        assert feet.loads.min() >= FOOT_MIN_LOAD_SHARE and polygon.contains(feet.points).all()
        assert edge_distances(feet).min() >= foot_edge_distance(polygon) - 1e-12
    assert not np.array_equal(sample_feet(polygon, 4, 0, stream=6).points,
                              sample_feet(polygon, 4, 1, stream=6).points)  # fmt: skip


def test_uniform_supports_cover_the_footprint():
    d = uniform_supports(shape("L"), 40)
    assert shape("L").contains(d.points).all()
    # Cell centres inside the L: the mean sits within a cell of the centroid.
    assert np.linalg.norm(d.centre_of_friction - shape("L").centroid) < 0.1 / 40
    np.testing.assert_allclose(d.loads.sum(), 1.0)


# --- the minimum-power solver ---------------------------------------------------


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.parametrize("mu", [0.0, 0.3, np.inf])
def test_push_through_centre_of_friction_along_normal_translates(name, mu, three_point):
    polygon, d = shape(name), three_point[name]
    # The centre of friction is the centroid; find a boundary point whose normal line passes it.
    for (a, b), normal in zip(polygon.edges, -np.array(_outward(polygon))):
        t = ((polygon.centroid - a) @ (b - a)) / ((b - a) @ (b - a))
        foot = a + t * (b - a)
        if 0.05 < t < 0.95 and np.allclose(
            polygon.centroid - foot, normal * np.linalg.norm(polygon.centroid - foot)
        ):
            break
    else:
        pytest.fail("no edge faces the centroid")
    v = 0.02 * normal
    twist = quasistatic_twist(d.points, d.loads, foot, normal, v, mu)
    np.testing.assert_allclose(twist, np.broadcast_to([v[0], v[1], 0.0], twist.shape), atol=1e-12)


def _outward(polygon):
    e = polygon.edges[:, 1] - polygon.edges[:, 0]
    n = np.stack([e[:, 1], -e[:, 0]], 1)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("name", SHAPES)
def test_offset_pushes_turn_the_way_masons_rule_says(name, three_point):
    """Every push whose sense Mason's rule determines turns that way (2000 random trials)."""
    rng = np.random.default_rng(11)
    polygon, d = shape(name), three_point[name]
    count = 2000
    p, n, v = random_pushes(polygon, count, rng)
    mu = rng.choice([0.0, 0.2, 0.5, 1.0, np.inf], count)
    k = rng.integers(len(d.loads), size=count)
    twist = quasistatic_twist(d.points[k], d.loads[k], p, n, v, mu)
    sense = rotation_sense(p, n, v, mu, d.centre_of_friction[k])
    determined = sense != UNDETERMINED
    assert determined.mean() > 0.5
    assert np.all(np.sign(twist[determined, 2]) == sense[determined])


def test_scaling_loads_changes_nothing(three_point):
    rng = np.random.default_rng(5)
    d = three_point["L"]
    p, n, v = random_pushes(shape("L"), 400, rng)
    mu = rng.choice([0.0, 0.3, 1.0], 400)
    base = quasistatic_twist(d.points, d.loads, p, n, v, mu)
    scaled = quasistatic_twist(d.points, 9.81 * 0.37 * d.loads, p, n, v, mu)
    np.testing.assert_allclose(scaled, base, rtol=1e-9, atol=1e-12)


def test_frictionless_pusher_leaves_the_tangential_velocity_free(three_point):
    rng = np.random.default_rng(6)
    d = three_point["T"]
    p, n, v = random_pushes(shape("T"), 400, rng, max_angle=1.2)
    t = np.stack([-n[:, 1], n[:, 0]], 1)
    twist = quasistatic_twist(d.points, d.loads, p, n, v, 0.0)
    # Only n . v matters: adding any tangential pusher velocity changes nothing ...
    shifted = quasistatic_twist(
        d.points, d.loads, p, n, v + rng.uniform(-0.02, 0.02, (400, 1)) * t, 0.0
    )
    np.testing.assert_allclose(shifted, twist, rtol=1e-9, atol=1e-12)
    # ... the contact keeps up along the normal, and slips freely along the tangent.
    vc = np.stack([twist[:, 0] - twist[:, 2] * p[:, 1], twist[:, 1] + twist[:, 2] * p[:, 0]], 1)
    np.testing.assert_allclose((vc * n).sum(1), (v * n).sum(1), rtol=1e-9)
    assert np.abs(((vc - v) * t).sum(1)).max() > 1e-3


def test_frictionless_pusher_is_the_limit_of_small_friction(three_point):
    rng = np.random.default_rng(13)
    d = three_point["L"]
    p, n, v = random_pushes(shape("L"), 400, rng)
    frictionless = quasistatic_twist(d.points, d.loads, p, n, v, 0.0)
    nearly = quasistatic_twist(d.points, d.loads, p, n, v, 1e-10)
    # The twist is Lipschitz in mu (about 1.5 rad/s per unit mu at 1 cm/s here).
    np.testing.assert_allclose(nearly, frictionless, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("mu", [0.2, 0.6, np.inf])
@pytest.mark.quick
def test_contact_modes_are_consistent(mu, three_point):
    """Stick: the contact moves with the pusher. Slide: it keeps the normal velocity and
    slips the way that puts the friction on the cone edge the mode names."""
    rng = np.random.default_rng(8)
    d = three_point["L"]
    p, n, v = random_pushes(shape("L"), 400, rng)
    twist, mode, _ = solve_quasistatic(d.points, d.loads, p, n, v, mu)
    vc = np.stack([twist[:, 0] - twist[:, 2] * p[:, 1], twist[:, 1] + twist[:, 2] * p[:, 0]], 1)
    t = np.stack([-n[:, 1], n[:, 0]], 1)
    np.testing.assert_allclose((vc * n).sum(1), (v * n).sum(1), rtol=1e-9, atol=1e-14)
    stick = mode == 0
    np.testing.assert_allclose(vc[stick], v[stick], atol=1e-10)
    slip = ((vc - v) * t).sum(1)
    assert np.all(slip[mode == 1] <= 1e-12) and np.all(slip[mode == -1] >= -1e-12)
    assert stick.any() and (mode == 1).any() and (mode == -1).any()


@pytest.mark.parametrize(
    "points, loads",
    [
        ([[0, 0], [0.01, 0.01], [0.03, 0.03]], [1, 1, 1]),  # on one line
        ([[0, 0], [0.05, 0], [0.02, 0.03]], [1, 1, 0]),  # only two carry load
    ],
)
def test_collinear_supports_are_refused(points, loads):
    with pytest.raises(ValueError, match="collinear"):
        quasistatic_twist(points, loads, [0, -0.01], [0, 1], [0, 1], 0.3)


def test_separating_push_moves_nothing(three_point):
    d = three_point["square"]
    twist, mode, _ = solve_quasistatic(
        d.points, d.loads, [0.01, -0.045], [0, 1], [0.005, -0.01], 0.5
    )
    assert np.all(twist == 0) and np.all(mode == 2)


def test_matches_an_independent_minimiser(three_point):
    """Against scipy minimisers (Nelder-Mead / Brent) for every mode, kinks included."""
    rng = np.random.default_rng(9)
    worst, kinks = 0.0, 0
    for name in ("square", "L"):
        d = three_point[name]
        p, n, v = random_pushes(shape(name), 15, rng)
        for i in range(15):
            mu = [0.0, 0.3, 1.0][i % 3]
            twist, _, status = solve_quasistatic(d.points[i], d.loads[i], p[i], n[i], v[i], mu)
            expected = brute_force_twist(d.points[i], d.loads[i], p[i], n[i], v[i], mu)
            worst = max(worst, np.abs(twist - expected).max() / 0.01)
            kinks += status == 1
    assert worst < 1e-5
    assert kinks >= 3  # the kink branch was exercised


def test_kink_solutions_rotate_exactly_about_a_support(three_point):
    rng = np.random.default_rng(10)
    d = three_point["L"]
    p, n, v = random_pushes(shape("L"), 400, rng)
    twist, mode, status = solve_quasistatic(d.points, d.loads, p, n, v, 0.0)
    kink = np.flatnonzero(status == 1)
    assert 0.1 < len(kink) / 400 < 0.7  # common with three supports, as expected
    for i in kink:
        cor = np.array([-twist[i, 1], twist[i, 0]]) / twist[i, 2]
        assert np.min(np.linalg.norm(d.points[i] - cor, axis=1)) < 1e-12


def test_centre_of_rotation_bounds_hold_for_every_distribution(three_point):
    """Peshkin & Sanderson style bounds: the centre of rotation projects on the force
    direction inside the supports' projection, and for a force line at distance
    d <= a (supports within a of the centre of friction) it lies within a^2 / d of it."""
    rng = np.random.default_rng(12)
    checked = 0
    for name in SHAPES:
        d = three_point[name]
        p, n, v = random_pushes(shape(name), 400, rng)
        mu = rng.choice([0.0, 0.4, np.inf], 400)
        twist, mode, status = solve_quasistatic(d.points, d.loads, p, n, v, mu)
        cof = d.centre_of_friction
        for i in np.flatnonzero((mode != 2) & (np.abs(twist[:, 2]) > 1e-9)):
            t = np.array([-n[i, 1], n[i, 0]])
            if mode[i] == 0:
                if status[i] == 1:
                    continue
                force = friction_wrench(
                    np.array([*contact_velocity(twist[i], cof[i]), twist[i, 2]]),
                    d.points[i] - cof[i],
                    d.loads[i],
                )[:2]
            else:
                force = n[i] + mode[i] * min(mu[i], 1e6) * t
            f = force / np.linalg.norm(force)
            r = d.points[i] - cof[i]
            a = np.linalg.norm(r, axis=1).max()
            line = cross2(p[i] - cof[i], f)  # signed distance of the force line
            cor = np.array([-twist[i, 1], twist[i, 0]]) / twist[i, 2] - cof[i]
            along, across = cor @ f, cross2(cor, f)
            assert (r @ f).min() - 1e-9 <= along <= (r @ f).max() + 1e-9
            if abs(line) <= a:
                assert abs(across) * abs(line) <= a * a * (1 + 1e-9)
            checked += 1
    assert checked > 1000


def test_uniform_square_matches_the_ellipsoidal_and_exact_limits():
    """Uniform square, sticking contact. c = m_max / f_max = 0.3826 a; the ellipsoidal
    limit surface puts the centre of rotation at c^2 / d beyond the centre of mass,
    opposite the force line. Measured against the exact solution it is ~40% farther
    than the true one (the ellipsoid is a cross-check, not an oracle); the exact
    small-offset limit is r d -> I_f (the second moment of the support along the
    force), here a^2 / 12."""
    d = uniform_supports(SQUARE, 30)
    w = d.loads / d.loads.sum()
    c = w @ np.linalg.norm(d.points, axis=1)
    assert c / SIDE == pytest.approx(0.3826, abs=2e-3)
    ratios = []
    for offset in (0.0005, 0.005, 0.01, 0.02, 0.03):
        twist = quasistatic_twist(d.points, d.loads, [offset, -SIDE / 2], [0, 1], [0, 0.01], np.inf)
        force, moment = np.split(friction_wrench(twist, d.points, w), [2])
        f = force / np.linalg.norm(force)
        line = moment[0] / np.linalg.norm(force)  # signed distance of the force line
        cor = np.array([-twist[1], twist[0]]) / twist[2]
        assert abs(cor @ f) < 1e-2 * np.linalg.norm(cor)  # on the perpendicular ...
        assert np.sign(cross2(cor, f)) == -np.sign(line)  # ... on the far side
        r_times_d = np.linalg.norm(cor) * abs(line)
        ratios.append(r_times_d / c**2)
        if offset == 0.0005:
            i_f = w @ (d.points @ f) ** 2
            assert r_times_d == pytest.approx(i_f, rel=2e-3)
            assert i_f == pytest.approx(SIDE**2 / 12, rel=1e-2)
    assert all(0.5 < q < 0.7 for q in ratios), ratios


# --- Mason's rule ---------------------------------------------------------------


@pytest.mark.parametrize(
    "point, normal, velocity, mu, expected",
    [
        ([0.02, -0.05], [0, 1], [0, 1], 0.3, CCW),  # right of centre, pushed up
        ([-0.02, -0.05], [0, 1], [0, 1], 0.3, CW),
        ([0.0, -0.05], [0, 1], [0, 1], 0.3, UNDETERMINED),  # through the centre
        ([0.0, -0.05], [0, 1], [0.5, 1], 0.3, CCW),  # edges split, the push decides
        ([0.0, -0.05], [0, 1], [-0.5, 1], 0.3, CW),
        ([0.002, -0.05], [0, 1], [-1, 1], 0.3, CW),  # cone edges split, the push outvotes
        ([0.02, -0.05], [0, 1], [0, -1], 0.3, UNDETERMINED),  # separating
        ([0.02, -0.05], [0, 1], [-0.2, 1], 0.0, CCW),  # frictionless: the normal decides
    ],
)
@pytest.mark.quick
def test_masons_rule_cases(point, normal, velocity, mu, expected):
    assert rotation_sense(point, normal, velocity, mu) == expected


# --- finite pushes --------------------------------------------------------------


def test_finite_push_through_the_centre_translates():
    d = uniform_supports(SQUARE, 12)
    trail = simulate_push(SQUARE, d, [0, -SIDE / 2 - 0.005], [0, 0.02], 0.3, 0.005, 20)
    np.testing.assert_allclose(trail.displacement, [0, 0.02, 0], atol=1e-9)
    assert trail.in_contact[1:].all()


@pytest.mark.quick
def test_finite_push_matches_the_twist_for_a_short_push():
    d = uniform_supports(shape("L"), 15)
    polygon = shape("L")
    point, vector = np.array([0.03, -0.02833333333]), np.array([0.0, 1e-6])
    start = pusher_start(polygon, point, 0.005)
    moved = simulate_push(polygon, d, start, vector, 0.3, 0.005, 4).displacement
    twist = quasistatic_twist(d.points, d.loads, point, [0, 1], vector, 0.3)
    np.testing.assert_allclose(moved, twist, rtol=1e-4, atol=1e-13)


def test_finite_push_has_free_travel_before_contact():
    d = uniform_supports(SQUARE, 12)
    trail = simulate_push(SQUARE, d, [0, -SIDE / 2 - 0.015], [0, 0.03], 0.3, 0.005, 60)
    np.testing.assert_allclose(trail.displacement, [0, 0.02, 0], atol=1e-3)
    assert not trail.in_contact[1:15].any() and trail.in_contact[-10:].all()


def test_integration_converges_with_steps():
    d = sample_three_point_supports(shape("L"), 20, np.random.default_rng(2))
    polygon = shape("L")
    p = polygon.edges[0, 0] + 0.3 * (polygon.edges[0, 1] - polygon.edges[0, 0])
    vectors = 0.02 * np.array([[np.sin(0.5), np.cos(0.5)]])
    fine = push_displacements(polygon, d, p[None], vectors, 0.3, steps=320)
    # First order where the contact switches from sticking to sliding (the twist is
    # continuous there but not smooth), second order elsewhere.
    for steps, position, angle in ((10, 1e-3, 4e-2), (40, 2e-4, 1.5e-2)):
        error = np.abs(push_displacements(polygon, d, p[None], vectors, 0.3, steps=steps) - fine)
        assert error[..., :2].max() < position and error[..., 2].max() < angle
        assert np.median(error[..., 2]) < angle / 20


#: Yu et al. 2016, Table IV: mean final (x mm, y mm, theta deg) on four surfaces.
YU_2016 = {
    "abs": (40.1, -67.6, 74.7),
    "delrin": (38.8, -50.7, 78.5),
    "plywood": (36.4, -93.6, 70.2),
    "polyurethane": (40.2, -85.0, 69.3),
}


def yu_push(resolution: int = 15, steps: int = 150):
    """The Yu et al. push: 90 mm square, 9.5 mm round pusher, mu 0.25, contact 18 mm
    left of the top side's centre, 150 mm along -y."""
    d = uniform_supports(SQUARE, resolution)
    radius = 0.00475
    return simulate_push(SQUARE, d, [-0.018, SIDE / 2 + radius], [0, -0.15], 0.25, radius, steps)


def test_reproduces_yu_et_al_2016_within_the_spread_of_surfaces():
    trail = yu_push()
    x, y, theta = (
        trail.displacement[0] * 1e3,
        trail.displacement[1] * 1e3,
        np.degrees(trail.displacement[2]),
    )
    published = np.array(list(YU_2016.values()))
    assert published[:, 0].min() - 5 <= x <= published[:, 0].max() + 5
    assert published[:, 1].min() <= y <= published[:, 1].max()
    assert published[:, 2].min() <= theta <= published[:, 2].max()
    # The contact slid along the face towards the near corner, keeping contact.
    q = _pusher_in_part(trail, -1)
    assert q[1] == pytest.approx(SIDE / 2 + 0.00475, abs=1e-5)  # still on the top face
    assert -SIDE / 2 < q[0] < -0.018 - 0.020
    assert trail.in_contact[1:].all()


def _pusher_in_part(trail, k):
    c, s = np.cos(trail.poses[k, 2]), np.sin(trail.poses[k, 2])
    return np.array([[c, s], [-s, c]]) @ (trail.pusher[k] - trail.poses[k, :2])


def test_contact_rolls_from_face_to_corner_then_separates():
    """Started nearer the corner than in Yu et al., the contact slides off the face,
    rolls round the corner (the normal turning with the disc) and is then lost."""
    radius = 0.00475
    trail = simulate_push(
        SQUARE,
        uniform_supports(SQUARE, 12),
        [-0.03, SIDE / 2 + radius],
        [0, -0.15],
        0.25,
        radius,
        150,
    )
    corner = SQUARE.vertices[3]
    on_corner = [
        k
        for k in range(1, 151)
        if trail.in_contact[k]
        and _pusher_in_part(trail, k)[0] < -SIDE / 2
        and np.linalg.norm(_pusher_in_part(trail, k) - corner) == pytest.approx(radius, abs=2e-4)
    ]
    assert len(on_corner) >= 3
    assert not trail.in_contact[-10:].any()
    final = trail.poses[-1].copy()
    assert np.all(trail.poses[-10:] == final)  # nothing moves once contact is lost


# --- two contacts: a round pusher in a concave corner ---------------------------


def _corner_state(rng):
    """A disc touching both edges at the L's inner corner and a push into the corner."""
    polygon = shape("L")
    corner = polygon.vertices[3]  # the concave vertex; the notch is x > corner, y > corner
    radius = 0.005
    p1, n1 = corner + [rng.uniform(0.001, 0.02), 0.0], np.array([0.0, -1.0])
    p2, n2 = corner + [0.0, rng.uniform(0.001, 0.02)], np.array([-1.0, 0.0])
    angle = rng.uniform(-np.pi / 2 + 0.05, -0.05) - np.pi / 2  # between -x and -y
    return polygon, radius, p1, n1, p2, n2, np.array([np.cos(angle), np.sin(angle)])


def test_two_contacts_never_penetrate_and_match_the_modes():
    """Cases: 1 one contact opens, 2 jammed (both stick), 3 both slide, 4 frictionless."""
    from drake_push.mechanics.quasistatic import normalise_supports, two_contact_twist

    rng = np.random.default_rng(21)
    polygon = shape("L")
    d = sample_three_point_supports(polygon, 200, rng)
    cx, cy, scale, cmean, rx, ry, w = normalise_supports(d.points, d.loads)
    cases = np.zeros(5, int)
    for i in range(200):
        _, _, p1, n1, p2, n2, v = _corner_state(rng)
        mu = [0.0, 0.2, 0.5, 1.5][i % 4]
        args = (rx[i], ry[i], w[i], cmean[i], cx[i], cy[i], scale[i])
        tx, ty, om, case = two_contact_twist(*args, *p1, *n1, *p2, *n2, *v, mu, 0.0, 0.0, 0.0)
        twist = np.array([tx, ty, om])
        rates = [n @ (contact_velocity(twist, p) - v) for p, n in ((p1, n1), (p2, n2))]
        assert min(rates) >= -1e-9  # neither contact penetrates
        if case in (2, 3, 4):
            np.testing.assert_allclose(rates, 0.0, atol=1e-9)  # both stay closed
        if case == 2:
            np.testing.assert_allclose(twist, [v[0], v[1], 0.0], atol=1e-12)  # jammed
        if case == 4 and mu == 0.0:
            # Frictionless: minimum power among twists meeting both normal constraints.
            c = np.array([[n[0], n[1], p[0] * n[1] - p[1] * n[0]] for p, n in ((p1, n1), (p2, n2))])
            e = np.cross(c[0], c[1])
            weights = d.loads[i] / d.loads[i].sum()
            best = minimize_scalar(
                lambda s, twist=twist, e=e, i=i, weights=weights: power(
                    twist + s * e, d.points[i], weights
                ),
                bracket=(-1e-3, 1e-3),
                tol=1e-12,
            )
            assert abs(best.x) * np.linalg.norm(e) < 1e-6 * np.linalg.norm(twist)
        cases[case] += 1
        assert case != 4 or mu == 0.0  # with friction a consistent mode was found
    assert cases[1] > 0 and cases[2] > 0 and cases[3] > 0 and cases[4] > 0


def test_push_into_a_concave_corner_keeps_both_contacts():
    polygon, radius = shape("L"), 0.005
    corner = polygon.vertices[3]
    d = uniform_supports(polygon, 20)
    trail = simulate_push(
        polygon,
        d,
        corner + [radius, radius],
        0.02 * np.array([-1.0, -1.0]) / np.sqrt(2),
        0.3,
        radius,
        40,
    )
    q = _pusher_in_part(trail, -1)
    # The disc ends touching both edges of the (moved) corner: x and y both one radius away.
    assert q - corner == pytest.approx([radius, radius], abs=1e-4)
    assert trail.displacement[2] > 0.05  # the L turns counter-clockwise as it is wedged
    fine = simulate_push(
        polygon,
        d,
        corner + [radius, radius],
        0.02 * np.array([-1.0, -1.0]) / np.sqrt(2),
        0.3,
        radius,
        320,
    )
    np.testing.assert_allclose(trail.displacement, fine.displacement, atol=2e-3)
