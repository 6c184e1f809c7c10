"""The pose filter in the diagram (``estimation.method: filter``): which
readings it fuses, how it predicts pushes, that it keeps the part out of
obstacles, and what it does to an episode against the raw sensor."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.control.actions import Action
from drake_push.control.context import ORTHOGONAL_NEIGHBOURS, context_cspace
from drake_push.control.estimation import FilterSettings
from drake_push.control.records import ExecutorState, PushRecord
from drake_push.planning.collision import CollisionChecker
from drake_push.scenario import ScenarioError, load_scenario, with_overrides
from drake_push.sim.diagram import make_diagram
from drake_push.sim.episode import errors_at_rest, run_episode
from drake_push.sim.pose_estimator import (
    EstimatorState,
    PoseEstimator,
    resting_at,
    resting_mean,
)

from .conftest import ROOT

WALL_SLIDE = ROOT / "scenarios" / "wall_slide.yaml"
FREE_TABLE = ROOT / "scenarios" / "l_shape_free_a.yaml"


@pytest.fixture(scope="module")
def scenario():
    """The free table: the pure tests' pushes meet nothing."""
    return load_scenario(FREE_TABLE)


def make_estimator(scenario) -> PoseEstimator:
    cspace = context_cspace(scenario)
    return PoseEstimator(
        CollisionChecker.from_scenario(scenario),
        FilterSettings(particles=200),
        seed=3,
        free=cspace.free,
        grid=cspace.grid,
        neighbours=ORTHOGONAL_NEIGHBOURS,
    )


@pytest.fixture(scope="module")
def estimator(scenario):
    return make_estimator(scenario)


@pytest.fixture(scope="module")
def wall_slide():
    return load_scenario(WALL_SLIDE)


def record(time: float, pressing, outcomes=(), blocked=False) -> PushRecord:
    return PushRecord(
        time=time, action=Action(0.0, 0.0, 0.02, 0.0), controller="learned", context=0,
        pose_estimate=(0.0, 0.0, 0.0), direction_error=0.0, contact_point=(0.0, 0.0),
        direction=(1.0, 0.0), blocked=blocked, outcomes=outcomes, pressing=pressing,
    )  # fmt: skip


def executor(*records: PushRecord) -> ExecutorState:
    return ExecutorState(((0.0, 0.0, 0.0, 0.0),), len(records), False, records)


def reading_near(true_pose, rng, radius=0.01) -> np.ndarray:
    r, a = radius * np.sqrt(rng.random()), rng.uniform(-np.pi, np.pi)
    return np.asarray(true_pose, dtype=float) + [r * np.cos(a), r * np.sin(a), 0.0]


def test_readings_are_fused_only_while_no_push_presses():
    log = (record(0.0, (0.2, 0.9)), record(1.0, (1.3, 2.0)))
    assert resting_at(log, 0, 0.1)  # before the first push closes in
    assert not resting_at(log, 0, 0.5)  # it presses
    assert resting_at(log, 1, 1.1)  # over, and the next one not yet
    assert not resting_at(log, 1, 1.5)
    assert resting_at(log, 2, 2.5)


def test_a_reading_of_a_moving_part_is_not_fused(scenario, estimator):
    pose = np.array(scenario.start, dtype=float)
    rng = np.random.default_rng(0)
    state = estimator.step(EstimatorState(), reading_near(pose, rng), executor(), 0.025)
    assert state.fused == 1 and state.belief is not None
    pushing = executor(record(0.03, (0.05, 0.9), outcomes=((0.02, 0.0, 0.0),)))
    later = estimator.step(state, reading_near(pose + [0.01, 0, 0], rng), pushing, 0.525)
    assert later.fused == 1 and later.predicted == 0
    assert later.belief is state.belief  # nothing fused, nothing predicted


def test_each_rest_keeps_the_mean_of_its_readings_and_no_prediction(scenario, estimator):
    """Rest j (before push j) sums the readings fused in it, and only
    those: not the readings while a push presses, nor any prediction."""
    pose = np.array(scenario.start, dtype=float)
    rng = np.random.default_rng(1)
    push = record(0.1, (0.2, 0.9), outcomes=((0.02, 0.0, 0.0),))
    state, readings = EstimatorState(), {0: [], 1: []}
    for k in range(24):  # readings every 50 ms, taken 25 ms before each update
        taken = 0.05 * k
        moved = pose + ([0.02, 0.0, 0.0] if taken >= 0.9 else 0.0)
        reading = reading_near(moved, rng)
        log = executor(push) if taken >= 0.1 else executor()
        state = estimator.step(state, reading, log, taken + 0.025)
        if not 0.2 <= taken < 0.9:
            readings[0 if taken < 0.2 else 1].append(reading)
    assert [entry[3] for entry in state.resting] == [4, 6]
    for rest in (0, 1):
        mean, count = resting_mean(state, rest)
        assert count == len(readings[rest])
        np.testing.assert_allclose(mean, np.mean(readings[rest], axis=0), atol=1e-15)
    assert resting_mean(state, 2) is None  # no reading there (yet)
    # The means are the sensor's alone: 2 cm apart, as the true poses, up to its error.
    moved = resting_mean(state, 1)[0] - resting_mean(state, 0)[0]
    assert abs(moved[0] - 0.02) < 0.01 and abs(moved[2]) < 1e-12


def test_a_push_moves_the_belief_by_its_predicted_outcome(scenario, estimator):
    pose = np.array(scenario.start, dtype=float)
    rng = np.random.default_rng(1)
    state = EstimatorState()
    for k in range(4):  # four readings at rest
        state = estimator.step(state, reading_near(pose, rng), executor(), 0.025 + 0.05 * k)
    before = np.array(state.estimate)
    move = np.array([0.02, 0.005, 0.1])
    pushed = executor(record(0.2, (0.2, 0.9), outcomes=(tuple(move), tuple(move))))
    # The reading after the push was taken at 0.975, after its pressing ended.
    true_after = pose.copy()
    c, s = np.cos(pose[2]), np.sin(pose[2])
    true_after[:2] += [c * move[0] - s * move[1], s * move[0] + c * move[1]]
    true_after[2] += move[2]
    after = estimator.step(state, reading_near(true_after, rng), pushed, 1.0)
    assert after.predicted == 1 and after.fused == 5 and not after.lost
    shift = np.array(after.estimate) - before
    assert np.linalg.norm(shift[:2]) == pytest.approx(np.linalg.norm(move[:2]), abs=0.004)
    assert shift[2] == pytest.approx(move[2], abs=0.01)


def test_a_blocked_push_moves_nothing_and_a_push_without_a_table_re_seeds(scenario, estimator):
    pose = np.array(scenario.start, dtype=float)
    rng = np.random.default_rng(2)
    state = estimator.step(EstimatorState(), reading_near(pose, rng), executor(), 0.025)
    blocked = executor(record(0.03, (0.03, 0.03), blocked=True))
    reading = reading_near(pose, rng)
    after_blocked = estimator.step(state, reading, blocked, 0.075)
    assert after_blocked.predicted == 1 and not after_blocked.lost
    # As if no push had been made, but for the prediction's small jitter.
    unpushed = estimator.step(state, reading, executor(), 0.075)
    assert np.linalg.norm(np.subtract(after_blocked.estimate, unpushed.estimate)[:2]) < 0.001
    # A hand-coded push has no outcomes: while it presses nothing happens...
    untabled = executor(
        record(0.03, (0.03, 0.03), blocked=True), record(0.1, (0.1, 0.5))
    )
    pressing = estimator.step(after_blocked, reading_near(pose, rng), untabled, 0.3)
    assert pressing.predicted == 1 and pressing.fused == after_blocked.fused
    # ... and once it is over, the first reading at rest seeds the belief
    # afresh: every particle within the sensor's disc about that reading.
    reading = reading_near(pose + [0.03, 0.0, 0.0], rng)
    seeded = estimator.step(pressing, reading, untabled, 0.575)
    assert seeded.predicted == 2 and not seeded.lost and seeded.fused == pressing.fused + 1
    particles = seeded.belief.particles
    assert np.hypot(*(particles[:, :2] - reading[:2]).T).max() <= 0.0101
    # Before that reading the belief was lost (one taken mid-push is not used).
    assert estimator.step(pressing, reading, untabled, 0.5249).predicted == 1


def test_the_belief_never_places_the_part_inside_an_obstacle(wall_slide):
    """Held against the wall of wall_slide (its start is 1 mm from it), with
    readings that straddle it: the estimate never penetrates the wall by more
    than the filter's tolerance, and the particles that do carry under 1 %
    of the weight (kept, at a thousandth of the weight, until resampled)."""
    estimator = make_estimator(wall_slide)
    checker = CollisionChecker.from_scenario(wall_slide)
    pose = np.array(wall_slide.start, dtype=float)
    assert 0.0 < checker.clearance(pose)[0] < 0.002
    rng = np.random.default_rng(4)
    state = EstimatorState()
    for k in range(6):
        state = estimator.step(state, reading_near(pose, rng), executor(), 0.025 + 0.05 * k)
        tolerance = FilterSettings().penetration_tolerance
        assert checker.clearance(state.estimate)[0] >= -tolerance - 1e-9
        inside = checker.clearance(state.belief.particles) < -tolerance
        assert state.belief.weights[inside].sum() < 0.01
    assert np.linalg.norm(np.subtract(state.estimate, pose)[:2]) < 0.006


def test_the_filter_is_reproducible_from_the_seed(scenario, estimator):
    pose = np.array(scenario.start, dtype=float)
    readings = [reading_near(pose, np.random.default_rng([5, k])) for k in range(3)]

    def run():
        state = EstimatorState()
        for k, reading in enumerate(readings):
            state = estimator.step(state, reading, executor(), 0.025 + 0.05 * k)
        return state

    a, b = run(), run()
    np.testing.assert_array_equal(a.belief.particles, b.belief.particles)
    assert a.estimate == b.estimate


# --- In the diagram ------------------------------------------------------------


def test_the_estimator_is_in_the_diagram_only_when_asked(wall_slide):
    raw = make_diagram(wall_slide, controller="learned", seed=0)
    assert raw.pose_estimator is None
    filtered = make_diagram(
        with_overrides(wall_slide, **{"estimation.method": "filter"}), controller="learned", seed=0
    )
    assert isinstance(filtered.pose_estimator, PoseEstimator)
    assert filtered.push_executor.settings.end_dwell > raw.push_executor.settings.end_dwell


@pytest.mark.parametrize(
    "key, value, words",
    [
        ("estimation.method", "kalman", "must be one of raw, filter"),
        ("estimation.particles", 0, "estimation.particles"),
        ("estimation.dwell", -1.0, "estimation.dwell"),
        ("estimation.smoothing", 1.0, "unknown key"),
    ],
)
def test_bad_estimation_settings_are_refused_naming_the_key(scenario, key, value, words):
    with pytest.raises(ScenarioError, match=words):
        with_overrides(scenario, **{key: value})


@pytest.fixture(scope="module")
def both_runs(wall_slide):
    """wall_slide with the learned controller, 12 pushes, raw and filtered."""
    short = with_overrides(wall_slide, **{"run.max_pushes": 12})
    raw = run_episode(short, "learned", 0)
    filtered = run_episode(with_overrides(short, **{"estimation.method": "filter"}), "learned", 0)
    return raw, filtered


def rest_errors(result) -> np.ndarray:
    """:func:`errors_at_rest` of a run, whose two trajectories share times."""
    true, estimate = np.array(result.trajectory), np.array(result.estimate_trajectory)
    assert np.array_equal(true[:, 0], estimate[:, 0])  # the same sampling
    return errors_at_rest(result.trajectory, result.estimate_trajectory)


def test_the_run_records_the_estimate_beside_the_true_pose(both_runs):
    raw, filtered = both_runs
    assert raw.estimation == "raw" and filtered.estimation == "filter"
    for result in both_runs:
        assert len(result.estimate_trajectory) == len(result.trajectory)
        assert set(result.estimate_error) == {"final", "median", "mean"}
        data = result.to_dict()
        assert data["estimate_trajectory"] == result.estimate_trajectory
    # The raw estimate is the sensor: within its 1 cm disc at every row
    # where the part rests.
    assert rest_errors(raw).max() <= 0.0101


def test_the_filter_estimates_a_resting_part_better_than_the_sensor(both_runs):
    raw, filtered = both_runs
    raw_median = float(np.median(rest_errors(raw)))
    filtered_median = float(np.median(rest_errors(filtered)))
    assert raw_median > 0.005  # the sensor is as noisy as stated
    assert filtered_median < 0.5 * raw_median, (filtered_median, raw_median)


def test_a_filtered_context_run_refines_the_rules_it_uses(wall_slide):
    """context.refine with the filter: the pushes that rules chose refine
    them, the run's JSON lists each with the row's error before, and the
    final library holds the counts (which a saved file keeps: see
    test_context_files)."""
    scenario = with_overrides(wall_slide, **{
        "estimation.method": "filter", "context.refine": True,
        "context.trial_samples": 1, "run.max_pushes": 10,
    })  # fmt: skip
    result = run_episode(scenario, "context", 0)
    rules = result.context_rules
    assert rules["refined_pushes"] >= 1
    assert rules["refined_pushes"] == len(rules["prediction_errors"])
    counts = {str(r.key): r.refined_pushes for r in result.rule_library.rules}
    for push, rule, row, error in rules["prediction_errors"]:
        assert 0 <= push < result.pushes and row >= 0 and 0.0 <= error < 0.1
        assert counts[rule] >= 1
    assert sum(counts.values()) == rules["refined_pushes"]
