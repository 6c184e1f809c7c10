"""The particle filter over the part's pose: fusing uniform readings,
predicting pushes, contact with a wall, and its degenerate cases."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from drake_push.control.estimation import FilterSettings, PoseBelief, systematic_resample
from drake_push.planning.collision import CollisionChecker
from drake_push.polygon import Polygon
from drake_push.shapes import shape

SETTINGS = FilterSettings()
RADIUS = SETTINGS.position_noise
TRIALS = 50


def sensor_reading(true_pose, rng: np.random.Generator) -> np.ndarray:
    """What the context sensor reports: uniform in the disc, exact angle."""
    radius = RADIUS * np.sqrt(rng.random())
    direction = rng.uniform(-np.pi, np.pi)
    return np.asarray(true_pose) + [radius * np.cos(direction), radius * np.sin(direction), 0.0]


def fused(readings, rng, checker=None) -> PoseBelief:
    belief = PoseBelief.initial(readings[0], SETTINGS, rng)
    if checker is not None:
        belief = belief.constrained(checker, rng)
    for reading in readings[1:]:
        belief = belief.updated(reading, rng)
        if checker is not None:
            belief = belief.constrained(checker, rng)
    return belief


def test_fusing_readings_at_rest_beats_the_raw_sensor():
    """The error falls with the number of readings; with 10 the median is
    below 3 mm, where one raw reading is off by about 6.7 mm on average."""
    true_pose = np.array([0.3, 0.2, 0.4])
    counts = (1, 3, 10)
    errors = {k: [] for k in counts}
    raw = []
    for trial in range(TRIALS):
        sensor = np.random.default_rng([trial, 0])
        readings = [sensor_reading(true_pose, sensor) for _ in range(max(counts))]
        raw.append(np.linalg.norm(readings[0][:2] - true_pose[:2]))
        for k in counts:
            belief = fused(readings[:k], np.random.default_rng([trial, 1]))
            errors[k].append(np.linalg.norm(belief.estimate()[:2] - true_pose[:2]))
    medians = [float(np.median(errors[k])) for k in counts]
    assert 0.005 < np.mean(raw) < 0.0085  # the sensor is as noisy as stated
    assert medians[0] > medians[1] > medians[2], medians
    assert medians[2] < 0.003, medians
    # The angle is read exactly (angle_noise 0): the estimate keeps it.
    assert abs(belief.estimate()[2] - true_pose[2]) < SETTINGS.angle_bound


def test_a_push_moves_the_estimate_in_the_parts_own_frame():
    start = np.array([0.2, 0.1, 0.7])
    belief = PoseBelief.initial(start, SETTINGS, np.random.default_rng(3))
    before = belief.estimate()
    pushed = belief.predicted(np.tile([0.02, 0.0, 0.0], (8, 1)), np.random.default_rng(4))
    expected = before + [0.02 * np.cos(0.7), 0.02 * np.sin(0.7), 0.0]
    # The floor's jitter (0.2 mm a particle) averages out over 400 particles.
    assert np.abs(pushed.estimate() - expected)[:2].max() < 1e-4
    assert abs(pushed.estimate()[2] - expected[2]) < 5e-4
    turned = belief.predicted(np.tile([0.0, 0.0, 0.1], (8, 1)), np.random.default_rng(4))
    assert abs(turned.estimate()[2] - (before[2] + 0.1)) < 5e-4
    blocked = belief.predicted(None, np.random.default_rng(4))
    assert np.abs(blocked.estimate() - before)[:2].max() < 1e-4
    np.testing.assert_allclose(blocked.weights, belief.weights, rtol=1e-12)


def test_each_particle_moves_by_the_outcome_rotated_by_its_own_angle():
    exact = FilterSettings(position_jitter=0.0, angle_jitter=0.0, outcome_jitter=0.0)
    particles = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, np.pi / 2], [0.0, 0.0, np.pi]])
    belief = PoseBelief(particles, np.ones(3), exact)
    moved = belief.predicted([[0.02, 0.01, 0.3]], np.random.default_rng(0)).particles
    expected = [[0.02, 0.01, 0.3], [0.99, 1.02, np.pi / 2 + 0.3], [-0.02, -0.01, np.pi + 0.3]]
    np.testing.assert_allclose(moved, expected, atol=1e-12)


def test_the_outcome_spread_becomes_the_beliefs_spread():
    belief = PoseBelief.initial(
        [0.0, 0.0, 0.0], FilterSettings(position_noise=1e-4), np.random.default_rng(1)
    )
    outcomes = np.array([[0.01, 0.0, 0.0], [0.03, 0.0, 0.0]])  # std 1 cm along x
    spread = belief.predicted(outcomes, np.random.default_rng(2)).spread()
    assert 0.009 < spread[0] < 0.012 and spread[1] < 0.001


# A 5 cm square resting against a wall on its +x side.
PART = shape("square_small")
AGAINST_WALL = np.array([0.3, 0.2, 0.0])
WALL = Polygon([[0.325, 0.1], [0.4, 0.1], [0.4, 0.3], [0.325, 0.3]])
CHECKER = CollisionChecker(PART, [WALL], (0.0, 0.0, 0.6, 0.4))


def test_the_wall_setup_is_as_described():
    clearance = CHECKER.clearance([AGAINST_WALL, AGAINST_WALL + [0.002, 0, 0]])
    np.testing.assert_allclose(clearance, [0.0, -0.002], atol=1e-12)


@pytest.mark.parametrize("count", [1, 3])
def test_the_wall_removes_the_penetrating_half_of_the_readings_set(count):
    """At rest against the wall, the wall cuts the readings' set in half:
    no particle of weight above epsilon (relative to the heaviest)
    penetrates, the estimate is never inside the wall (without the
    constraint it is in about a third to a half of the trials), and the
    spread normal to the wall about halves. The mean's error normal to the
    wall falls less (a half-disc's mean is off its straight edge): the
    measured medians are 4.7 -> 3.05 mm for one reading, 2.0 -> 1.7 mm for
    three."""
    free_error, wall_error, free_spread, wall_spread = [], [], [], []
    free_inside = wall_inside = 0
    tolerance = SETTINGS.penetration_tolerance
    for trial in range(TRIALS):
        sensor = np.random.default_rng([trial, 0])
        readings = [sensor_reading(AGAINST_WALL, sensor) for _ in range(count)]
        free = fused(readings, np.random.default_rng([trial, 1]))
        wall = fused(readings, np.random.default_rng([trial, 1]), CHECKER)
        heavy = wall.weights > 2 * SETTINGS.outside_likelihood * wall.weights.max()
        assert (CHECKER.clearance(wall.particles[heavy]) >= -tolerance).all()
        free_inside += int(CHECKER.clearance(free.estimate())[0] < -tolerance)
        wall_inside += int(CHECKER.clearance(wall.estimate())[0] < -tolerance)
        free_error.append(abs(free.estimate()[0] - AGAINST_WALL[0]))
        wall_error.append(abs(wall.estimate()[0] - AGAINST_WALL[0]))
        free_spread.append(free.spread()[0])
        wall_spread.append(wall.spread()[0])
    assert wall_inside == 0 and free_inside >= 10, (free_inside, wall_inside)
    assert np.median(wall_spread) < 0.7 * np.median(free_spread)
    assert np.median(wall_error) < 0.9 * np.median(free_error)


def test_a_push_into_the_wall_leaves_the_particles_against_it():
    """Pushed 2 cm toward a wall 8 mm away, the part stops against it. With
    the checker, the prediction stops each particle there too, and the
    estimate's error normal to the wall falls from millimetres to a
    fraction of one (measured medians: 3.2 mm without, 0.23 mm with)."""
    start = AGAINST_WALL - [0.008, 0.0, 0.0]
    outcomes = np.tile([0.02, 0.0, 0.0], (16, 1))
    outcomes += np.random.default_rng(5).normal(size=(16, 3)) * [0.002, 0.002, 0.01]
    free_error, stopped_error = [], []
    for trial in range(TRIALS // 2):
        sensor = np.random.default_rng([trial, 0])
        first = sensor_reading(start, sensor)
        reading = sensor_reading(AGAINST_WALL, sensor)
        errors = []
        for checker in (None, CHECKER):
            rng = np.random.default_rng([trial, 1])
            initial = PoseBelief.initial(first, SETTINGS, rng)
            belief = initial.predicted(outcomes, rng, checker)
            if checker is not None:  # particles that start clear end clear
                clear = CHECKER.clearance(initial.particles) >= -SETTINGS.penetration_tolerance
                assert (
                    CHECKER.clearance(belief.particles[clear]) >= -SETTINGS.penetration_tolerance
                ).all()
            belief = belief.updated(reading, rng)
            errors.append(abs(belief.estimate()[0] - AGAINST_WALL[0]))
        free_error.append(errors[0])
        stopped_error.append(errors[1])
    assert np.median(stopped_error) < 5e-4 < 2e-3 < np.median(free_error)


def cycle(seed: int) -> PoseBelief:
    rng = np.random.default_rng(seed)
    belief = PoseBelief.initial(AGAINST_WALL - [0.004, 0, 0], SETTINGS, rng)
    belief = belief.predicted(np.tile([0.004, 0.0, 0.0], (4, 1)), rng, CHECKER)
    for reading in ([0.305, 0.2, 0.0], [0.297, 0.205, 0.0], [0.301, 0.193, 0.0]):
        belief = belief.updated(reading, rng).constrained(CHECKER, rng)
    return belief


def test_the_same_generator_gives_the_same_belief():
    a, b, c = cycle(11), cycle(11), cycle(12)
    assert np.array_equal(a.particles, b.particles) and np.array_equal(a.weights, b.weights)
    assert not np.array_equal(a.particles, c.particles)


def test_systematic_resampling_copies_each_particle_floor_or_ceil_of_n_w():
    rng = np.random.default_rng(0)
    weights = rng.random(50) ** 4
    weights /= weights.sum()
    for seed in range(20):
        copies = np.bincount(
            systematic_resample(weights, np.random.default_rng(seed)), minlength=50
        )
        assert copies.sum() == 50
        assert (copies >= np.floor(50 * weights) - 1e-9).all()
        assert (copies <= np.ceil(50 * weights) + 1e-9).all()


def test_a_reading_far_from_every_particle_reseeds():
    belief = PoseBelief.initial([0.1, 0.1, 0.0], SETTINGS, np.random.default_rng(0))
    far = np.array([0.4, 0.3, 0.2])
    reseeded = belief.updated(far, np.random.default_rng(1))
    assert np.isfinite(reseeded.particles).all() and np.isfinite(reseeded.weights).all()
    assert reseeded.weights.sum() == pytest.approx(1.0)
    distance = np.linalg.norm(reseeded.particles[:, :2] - far[:2], axis=1)
    assert distance.max() <= RADIUS
    assert np.abs(reseeded.particles[:, 2] - far[2]).max() <= SETTINGS.angle_bound


def test_weights_stay_finite_and_normalised():
    rng = np.random.default_rng(2)
    belief = PoseBelief.initial(AGAINST_WALL, SETTINGS, rng)
    # Every particle penetrates a wall placed over the part: the constraint
    # tells nothing among them, and must not divide by zero.
    buried = CollisionChecker(
        PART, [Polygon([[0.2, 0.1], [0.4, 0.1], [0.4, 0.3], [0.2, 0.3]])], (0, 0, 0.6, 0.4)
    )
    for step in range(30):
        belief = belief.predicted(None, rng).updated(sensor_reading(AGAINST_WALL, rng), rng)
        belief = belief.constrained(buried if step % 3 == 0 else CHECKER, rng)
        assert np.isfinite(belief.weights).all() and (belief.weights >= 0).all()
        assert belief.weights.sum() == pytest.approx(1.0, abs=1e-12)
        assert 1.0 <= belief.effective_sample_size <= len(belief) * (1 + 1e-12)
        assert np.isfinite(belief.estimate()).all() and np.isfinite(belief.spread()).all()


def test_an_exact_angle_gets_a_tiny_but_nonzero_spread():
    belief = PoseBelief.initial([0.0, 0.0, 1.0], SETTINGS, np.random.default_rng(0))
    offsets = np.abs(belief.particles[:, 2] - 1.0)
    assert 0.0 < offsets.max() <= SETTINGS.angle_floor
    noisy = PoseBelief.initial(
        [0.0, 0.0, 1.0], FilterSettings(angle_noise=0.05), np.random.default_rng(0)
    )
    assert 0.04 < np.abs(noisy.particles[:, 2] - 1.0).max() <= 0.05


def test_the_estimate_is_a_circular_mean_that_stays_unwrapped():
    particles = np.array([[0.0, 0.0, np.pi - 0.1], [0.0, 0.0, np.pi + 0.1]])
    belief = PoseBelief(particles, [0.6, 0.4])
    mean_offset = np.arctan2(0.4 * np.sin(0.2), 0.6 + 0.4 * np.cos(0.2))  # about the heavier
    assert belief.estimate()[2] == pytest.approx(np.pi - 0.1 + mean_offset, abs=1e-12)
    assert belief.estimate()[2] > np.pi - 0.1  # not the wrapped -pi + ...
    wrapped = PoseBelief(np.array([[0.0, 0.0, 3.1], [0.0, 0.0, -3.1]]), [0.5, 0.5])
    assert abs(abs(wrapped.estimate()[2]) - np.pi) < 1e-9
    assert wrapped.spread()[2] == pytest.approx(np.pi - 3.1)


def test_beliefs_and_settings_are_immutable_and_checked():
    belief = PoseBelief.initial([0.0, 0.0, 0.0], SETTINGS, np.random.default_rng(0))
    with pytest.raises(ValueError):
        belief.particles[0, 0] = 1.0
    with pytest.raises(ValueError):
        belief.updated([0.0, np.nan, 0.0], np.random.default_rng(0))
    with pytest.raises(ValueError):
        PoseBelief(np.zeros((3, 2)), np.ones(3))
    with pytest.raises(ValueError):
        FilterSettings(outside_likelihood=0.0)


def test_the_filter_imports_no_pydrake():
    code = (
        "import sys, drake_push.control.estimation\n"
        "sys.exit(any(m.split('.')[0] == 'pydrake' for m in sys.modules))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
