"""The pusher's path as a pure function (:mod:`drake_push.control.pusher_path`):
properties of planned paths on random parts, poses, actions and obstacles,
with shapely as the independent geometry oracle."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
from shapely.geometry import LineString
from shapely.geometry import Point as ShapelyPoint
from shapely.geometry import Polygon as ShapelyPolygon

from drake_push.control.actions import generate_actions
from drake_push.control.pusher_path import (
    APPROACH,
    MAX_APPROACH,
    PushApproaches,
    PushAvailability,
    PusherPathSettings,
    available_pushes,
    direction_error,
    interpolate,
    plan_pusher_path,
)
from drake_push.control.records import PushCommand
from drake_push.polygon import Polygon, rotation
from drake_push.shapes import SHAPES

BOUNDS = (0.0, 0.0, 0.5, 0.5)
RADIUS = 0.005
PUSH_HEIGHT, LIFT_HEIGHT = 0.002, 0.06
NOISE = np.radians(10.0)
#: Round-off allowed in distances (m).
TOLERANCE = 1e-9


def square(centre, half: float) -> np.ndarray:
    return np.asarray(centre) + half * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])


def random_case(seed: int):
    """A part, an estimate well inside the table, a few square obstacles
    (2-4 cm) around it, and a pusher start: low, 5-15 cm from the part's
    origin or 4-10 cm behind the push, or lifted above the part."""
    rng = np.random.default_rng([20261217, seed])
    name = sorted(SHAPES)[seed % len(SHAPES)]
    part = SHAPES[name]
    estimate = (*rng.uniform(0.18, 0.32, 2), float(rng.uniform(-np.pi, np.pi)))
    placed = ShapelyPolygon(part.placed(estimate))
    obstacles, count = [], int(rng.integers(0, 4))
    while len(obstacles) < count:
        box = square(rng.uniform(0.05, 0.45, 2), rng.uniform(0.01, 0.02))
        if ShapelyPolygon(box).distance(placed) > 0.002:
            obstacles.append(Polygon(box))
    settings = PusherPathSettings(
        part=part,
        obstacles=tuple(obstacles),
        bounds=BOUNDS,
        pusher_radius=RADIUS,
        push_height=PUSH_HEIGHT,
        lift_height=LIFT_HEIGHT,
        direction_noise=NOISE,
        low_transit=bool(seed % 3),
    )
    actions = generate_actions(part, pusher_radius=RADIUS)
    action = actions[int(rng.integers(len(actions)))]
    kind = rng.integers(3)
    if kind == 0:  # low, somewhere beside the part
        heading = rng.uniform(-np.pi, np.pi)
        beside = estimate[:2] + rng.uniform(0.05, 0.15) * np.array(
            [np.cos(heading), np.sin(heading)]
        )
        here = np.array([*beside, PUSH_HEIGHT])
    elif kind == 1:  # low, behind the push (as after a push on that side)
        u_P = action.vector / np.linalg.norm(action.vector)
        p_P = action.point - rng.uniform(0.04, 0.1) * u_P + rng.uniform(-0.01, 0.01, 2)
        here = np.array([*(estimate[:2] + rotation(estimate[2]) @ p_P), PUSH_HEIGHT])
    else:
        here = np.array([*estimate[:2], LIFT_HEIGHT])
    command = PushCommand(action, tuple(map(float, estimate)), "learned", 0)
    return settings, command, here


def path(settings, command, here, index=0, time=1.0, seed=5):
    return plan_pusher_path(settings, command, here, seed=seed, index=index, time=time)


def low_stretches(waypoints) -> list[tuple[np.ndarray, np.ndarray]]:
    """The pusher's moves at push height, as ``(from, to)`` in the plane."""
    w = np.asarray(waypoints)
    return [
        (a[1:3], b[1:3])
        for a, b in zip(w[:-1], w[1:])
        if abs(a[3] - PUSH_HEIGHT) < 1e-12 and abs(b[3] - PUSH_HEIGHT) < 1e-12
    ]


CASES = range(60)


@pytest.mark.parametrize("case", CASES)
def test_a_planned_approach_stays_out_of_the_obstacles_and_the_estimated_part(case):
    settings, command, here = random_case(case)
    waypoints, record = path(settings, command, here)
    if record.blocked:
        return
    part = ShapelyPolygon(settings.part.placed(command.pose_estimate))
    obstacles = [ShapelyPolygon(o.vertices) for o in settings.obstacles]
    w = np.asarray(waypoints)
    is_low = np.abs(w[:, 3] - PUSH_HEIGHT) < 1e-12
    assert set(np.round(w[:, 3], 12)) <= {PUSH_HEIGHT, LIFT_HEIGHT}
    # Where the pusher is lowered (or arrives low): clear of the estimated
    # part by the sensing margin, and of every obstacle and rim.
    if record.lifted:
        (lowered,) = [i for i in range(1, len(w)) if is_low[i] and w[i - 1, 3] == LIFT_HEIGHT]
    else:
        lowered = 1
    assert is_low[lowered:].all()
    approach = w[lowered, 1:3]
    assert part.distance(ShapelyPoint(approach)) >= RADIUS + settings.sensing_margin - TOLERANCE
    for box in obstacles:
        assert box.distance(ShapelyPoint(approach)) >= RADIUS - TOLERANCE
    xmin, ymin, xmax, ymax = BOUNDS
    assert xmin + RADIUS <= approach[0] <= xmax - RADIUS
    assert ymin + RADIUS <= approach[1] <= ymax - RADIUS
    # A low way there keeps clear of the estimated part all along, and out
    # of the obstacles (checked at about 20 points along it: on these ways
    # of at most 20 cm, closer than an obstacle is wide).
    if not record.lifted:
        way = LineString([here[:2], approach])
        assert not way.intersects(part)
        assert not any(way.intersects(box) for box in obstacles)
        inner = [way.interpolate(s, normalized=True) for s in np.linspace(0.02, 0.98, 50)]
        assert min(part.distance(p) for p in inner) >= RADIUS
    # The close-in along the push meets the part first at the contact: the
    # disc moving from the approach point along the driven direction clears
    # the part until it touches it beside the contact point.
    u = np.array(record.direction)
    contact = np.array(record.contact_point)
    steps = np.arange(0.0, MAX_APPROACH + 2 * RADIUS, 1e-4)
    distances = np.array([part.distance(ShapelyPoint(approach + s * u)) for s in steps])
    first = int(np.argmax(distances <= RADIUS + 1e-6))
    assert first > 0 and distances[first] <= RADIUS + 1e-6
    assert np.linalg.norm(approach + steps[first] * u - contact) <= RADIUS + 2e-4
    assert steps[first] >= APPROACH - 2e-4


@pytest.mark.parametrize("case", CASES)
def test_interpolate_hits_the_waypoints_and_runs_forward_in_time(case):
    settings, command, here = random_case(case)
    waypoints, _ = path(settings, command, here)
    w = np.asarray(waypoints)
    assert np.all(np.diff(w[:, 0]) > 0)
    for t, *q in waypoints:
        np.testing.assert_allclose(interpolate(waypoints, t)[:3], q, atol=1e-15)
    # Before the start and after the end the path holds still.
    np.testing.assert_array_equal(interpolate(waypoints, w[0, 0] - 1.0), [*w[0, 1:], 0, 0, 0])
    np.testing.assert_array_equal(interpolate(waypoints, w[-1, 0] + 1.0), [*w[-1, 1:], 0, 0, 0])
    # Between two corners the pusher moves along the straight line at the
    # constant velocity that takes it from one to the next in time.
    for a, b in zip(w[:-1], w[1:]):
        times = np.linspace(a[0], b[0], 7)[:-1]
        states = np.array([interpolate(waypoints, t) for t in times])
        velocity = (b[1:] - a[1:]) / (b[0] - a[0])
        np.testing.assert_allclose(states[:, 3:], np.tile(velocity, (len(times), 1)), atol=1e-12)
        fraction = (times - a[0]) / (b[0] - a[0])
        expected = a[1:] + fraction[:, None] * (b[1:] - a[1:])
        np.testing.assert_allclose(states[:, :3], expected, atol=1e-12)


@pytest.mark.parametrize("case", range(0, 60, 4))
def test_the_direction_error_stays_within_the_noise_bound(case):
    settings, command, here = random_case(case)
    action = command.action
    commanded = rotation(command.pose_estimate[2]) @ action.vector
    commanded /= np.linalg.norm(commanded)
    errors = []
    for index in range(25):
        _, record = path(settings, command, here, index=index, seed=case)
        driven = np.array(record.direction)
        cross = commanded[0] * driven[1] - commanded[1] * driven[0]
        turned = np.arctan2(cross, commanded @ driven)
        assert turned == pytest.approx(record.direction_error, abs=1e-12)
        assert abs(record.direction_error) <= NOISE
        # The documented stream: default_rng([seed, 3, push index]).
        rng = np.random.default_rng([case, 3, index])
        assert record.direction_error == NOISE * rng.uniform(-1.0, 1.0)
        assert record.direction_error == direction_error(settings, case, index)
        errors.append(record.direction_error)
    assert min(errors) < 0 < max(errors)
    exact = dataclasses.replace(settings, direction_noise=0.0)
    _, record = path(exact, command, here, index=3, seed=case)
    assert record.direction_error == 0.0
    np.testing.assert_allclose(record.direction, commanded, atol=1e-15)


def test_a_blocked_push_waits_in_place():
    settings, command, here = next(
        c for c in map(random_case, CASES) if c[2][2] == LIFT_HEIGHT and not path(*c)[1].blocked
    )
    waypoints, record = path(settings, command, here, time=2.0)
    w = np.asarray(waypoints)
    approach = w[np.abs(w[:, 3] - PUSH_HEIGHT) < 1e-12][0]  # where it lowers
    walled = dataclasses.replace(settings, obstacles=(Polygon(square(approach[1:3], 0.004)),))
    waypoints, record = path(walled, command, here, time=2.0)
    assert record.blocked and not record.lifted
    w = np.asarray(waypoints)
    np.testing.assert_array_equal(w[:, 1:], np.tile(here, (len(w), 1)))
    assert w[0, 0] == 2.0 and w[-1, 0] == pytest.approx(2.1)


def test_settings_are_normalised_and_checked():
    part = SHAPES["square"]
    settings = PusherPathSettings(part, [Polygon(square((0.1, 0.1), 0.01))], [0, 0, 1, 1],
                                  RADIUS, PUSH_HEIGHT, LIFT_HEIGHT)  # fmt: skip
    assert isinstance(settings.obstacles, tuple) and settings.bounds == (0.0, 0.0, 1.0, 1.0)
    assert settings.retract_distance == pytest.approx(0.008 + settings.sensing_margin)
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.pusher_radius = 0.01  # type: ignore[misc]
    with pytest.raises(ValueError, match="speed"):
        dataclasses.replace(settings, push_speed=0.0)
    with pytest.raises(ValueError, match="bounds"):
        dataclasses.replace(settings, bounds=(0.0, 1.0))


@pytest.mark.parametrize("module", ["drake_push.control.pusher_path", "drake_push.control.records"])
def test_the_path_and_the_records_import_no_pydrake(module):
    code = (
        f"import importlib, sys; importlib.import_module({module!r}); "
        "sys.exit(any(m.split('.')[0] == 'pydrake' for m in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# --- Which pushes can be made from a pose, all at once ---------------------------------


def crowded_case(seed: int):
    """A part among 3-8 obstacles close around it (some touching its
    approaches), often near a rim: many of its pushes cannot be made."""
    rng = np.random.default_rng([20261218, seed])
    part = SHAPES[sorted(SHAPES)[seed % len(SHAPES)]]
    estimate = np.array([*rng.uniform(0.03, 0.47, 2), rng.uniform(-np.pi, np.pi)])
    placed = ShapelyPolygon(part.placed(estimate))
    obstacles = []
    for _ in range(int(rng.integers(3, 9))):
        box = square(estimate[:2] + rng.uniform(-0.12, 0.12, 2), rng.uniform(0.005, 0.03))
        if not ShapelyPolygon(box).intersects(placed):
            obstacles.append(Polygon(box))
    settings = PusherPathSettings(
        part=part, obstacles=tuple(obstacles), bounds=BOUNDS, pusher_radius=RADIUS,
        push_height=PUSH_HEIGHT, lift_height=LIFT_HEIGHT, direction_noise=0.0,
    )  # fmt: skip
    return settings, generate_actions(part, pusher_radius=RADIUS), estimate


@pytest.mark.parametrize("case", range(40))
def test_available_pushes_are_exactly_the_pushes_the_path_does_not_block(case):
    """For every action, ``available_pushes`` says what ``plan_pusher_path``
    says (no direction error, as the controller asks), in crowded scenes
    where some pushes can and some cannot be made."""
    settings, actions, estimate = crowded_case(case)
    here = np.array([*estimate[:2], LIFT_HEIGHT])
    expected = np.array([
        not path(settings, PushCommand(actions[a], tuple(estimate)), here)[1].blocked
        for a in range(len(actions))
    ])  # fmt: skip
    availability = PushAvailability(settings)
    np.testing.assert_array_equal(availability(actions, estimate), expected)
    # The pose-free part is kept per action set, and gives the same again.
    np.testing.assert_array_equal(availability(actions, estimate), expected)
    assert len(availability._approaches) == 1


def test_the_crowded_cases_hold_pushes_of_both_kinds():
    """The equivalence above is not vacuous: most scenes have pushes of both kinds."""
    mixed = 0
    for case in range(40):
        settings, actions, estimate = crowded_case(case)
        mask = PushAvailability(settings)(actions, estimate)
        mixed += bool(mask.any() and not mask.all())
    assert mixed >= 20


def test_a_push_whose_end_or_approach_is_in_an_obstacle_is_not_available():
    part = SHAPES["square"]
    actions = generate_actions(part, pusher_radius=RADIUS)
    estimate = np.array([0.25, 0.25, 0.0])
    free = PusherPathSettings(part, (), BOUNDS, RADIUS, PUSH_HEIGHT, LIFT_HEIGHT)
    assert PushAvailability(free)(actions, estimate).all()
    # A wall 12 mm off the part's -x side, longer than the side: no push
    # from there (the pusher cannot be lowered between), every other one.
    x = 0.25 - float(part.vertices[:, 0].max()) - 0.012
    wall = Polygon(np.array([[x - 0.02, 0.15], [x, 0.15], [x, 0.35], [x - 0.02, 0.35]]))
    walled = dataclasses.replace(free, obstacles=(wall,))
    approaches = PushApproaches.of(walled, actions.points, actions.vectors)
    mask = available_pushes(walled, approaches, estimate)
    from_minus_x = approaches.approach[:, 0] < -float(part.vertices[:, 0].max())
    assert from_minus_x.any() and not mask[from_minus_x].any() and mask[~from_minus_x].all()
    # Turned half a turn the part's -x side faces away from the wall: all can be made.
    assert PushAvailability(walled)(actions, np.array([0.30, 0.25, np.pi])).all()
