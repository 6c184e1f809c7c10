"""Cheaper trials (issue 10): the same outcomes as the old computation's,
made faster (a C++ pusher source, a context per feet set, worker processes).

``tests/data/trials_9415d43.json`` holds six pushes at a pose in contact on
three scenarios, with the outcomes 9415d43 computed (recorded before the
trials changed; ``benchmarks/bench_trials.py`` compares with that commit).
``tests/data/trials_recorded.json`` holds the same pushes' outcomes under
today's physics, recorded with the old computation, both levers off
(``python -m tests.record_trials``). Last recorded for issue 24: the feet
kept off the walls and the pusher, point-contact feet and 10 ms steps moved
them by up to 1.4 mm and 1.8 deg (sliding along the wall), 0.3 mm and
0.01 deg (the corner), 0.7 mm and 0.8 deg (the seated peg); before that, at
6dcb62b, the pusher's force limit and the stable feet had moved them from
9415d43's by up to 2.7 mm and 0.07 rad.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pydrake")

from drake_push import load_scenario  # noqa: E402
from drake_push.control.actions import generate_actions  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RECORDED = json.loads((ROOT / "tests" / "data" / "trials_recorded.json").read_text())
#: The faster computation agrees with the old one to round-off (measured
#: against 9415d43: 5e-14 m, 1.2e-12 rad).
TOLERANCE_M, TOLERANCE_RAD = 1e-9, 1e-8


def world_and_mask(name: str, **options):
    from drake_push.sim.trials import TrialWorld

    scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    actions = generate_actions(scenario.part)
    mask = np.zeros(len(actions), bool)
    mask[RECORDED[name]["actions"]] = True
    return TrialWorld(scenario, 2, 0, 0.002, **options), actions, mask


def assert_close_to_recorded(name: str, samples: np.ndarray) -> None:
    record = RECORDED[name]
    difference = np.abs(samples[record["actions"]] - np.array(record["samples"]))
    assert difference[..., :2].max() <= TOLERANCE_M, difference
    assert difference[..., 2].max() <= TOLERANCE_RAD, difference


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_trials_in_contact_match_the_recorded_ones(name):
    world, actions, mask = world_and_mask(name, workers=0)
    record = RECORDED[name]
    result = world.run(np.array(record["pose"]), actions, mask, key=record["key"])
    assert result.trials == 2 * mask.sum()
    assert np.array_equal(result.pose, record["pose"])
    assert_close_to_recorded(name, result.samples)
    assert not result.samples[~mask].any()  # unavailable actions stay zero


@pytest.fixture(scope="module")
def wall_slide():
    return world_and_mask("wall_slide", workers=0)


def test_the_old_computation_is_kept_and_still_agrees(wall_slide):
    """With both levers off (the Python pusher, the whole context and the
    feet roles reset at every trial) the trials are the recorded ones exactly."""
    from drake_push.sim.trials import TrialPusher

    old, actions, mask = world_and_mask("wall_slide", workers=0, cpp_pusher=False,
                                        feet_contexts=False)  # fmt: skip
    assert isinstance(old.pusher_source, TrialPusher)
    record = RECORDED["wall_slide"]
    result = old.run(np.array(record["pose"]), actions, mask, key=record["key"])
    assert np.array_equal(result.samples[record["actions"]], np.array(record["samples"]))


def test_a_trial_does_not_depend_on_the_trials_before_it(wall_slide):
    world, actions, _ = wall_slide
    record = RECORDED["wall_slide"]
    pose = np.array(record["pose"])
    pushes = [(a, s) for a in record["actions"][:3] for s in (0, 1)]
    forward = [world.push(pose, actions.points[a], actions.vectors[a], s) for a, s in pushes]
    backward = [world.push(pose, actions.points[a], actions.vectors[a], s)
                for a, s in reversed(pushes)][::-1]  # fmt: skip
    assert np.array_equal(np.array(forward), np.array(backward))
    # The public API the benchmarks use is intact.
    assert world.samples == 2 and world.scenario.physics.time_step == 0.01
    assert world.clear_pose(pose).shape == (3,)


def test_a_worker_gives_the_same_outcomes_and_a_failed_one_is_made_good(monkeypatch):
    import drake_push.sim.trials as trials

    monkeypatch.setattr(trials, "MIN_PARALLEL_TRIALS", 1)
    world, actions, mask = world_and_mask("corner_trap", workers=1)
    record = RECORDED["corner_trap"]
    pose = np.array(record["pose"])
    try:
        # The first run starts the worker; wait until it is ready, so that
        # the second run shares its trials with it.
        world.run(pose, actions, mask, key=record["key"])
        worker = world._workers[0]
        for _ in range(600):
            if worker.ready:
                break
            worker.poll(0.1)
        assert worker.ready and worker.alive
        made_here = []
        push = world.push
        world.push = lambda *args: made_here.append(args) or push(*args)
        shared = world.run(pose, actions, mask, key=record["key"])
        assert len(made_here) < shared.trials  # the worker made some
        assert_close_to_recorded("corner_trap", shared.samples)
        # A worker that dies: this process makes its trials.
        worker.process.kill()
        worker.process.wait()
        again = world.run(pose, actions, mask, key=record["key"])
        assert not worker.alive
        assert np.array_equal(again.samples, shared.samples)
    finally:
        world.close()


@pytest.mark.parametrize("value", ["many", "-1", "1.5", -2, True, None])
def test_bad_worker_settings_are_refused(value, monkeypatch):
    from drake_push.sim.trials import TRIAL_WORKERS_ENV, trial_workers

    if value is None:  # from the environment
        monkeypatch.setenv(TRIAL_WORKERS_ENV, "several")
    with pytest.raises(
        ValueError, match=r"DRAKE_PUSH_TRIAL_WORKERS: must be auto or a whole number"
    ):
        trial_workers(value)


def test_worker_settings(monkeypatch):
    import os

    from drake_push.sim.trials import TRIAL_WORKERS_ENV, trial_workers

    assert trial_workers(0) == 0 and trial_workers("3") == 3 and trial_workers(2.0) == 2
    monkeypatch.delenv(TRIAL_WORKERS_ENV, raising=False)
    assert trial_workers() == 0  # off by default: it did not pay on 2 vCPUs
    monkeypatch.setenv(TRIAL_WORKERS_ENV, "1")
    assert trial_workers() == 1
    monkeypatch.setenv(TRIAL_WORKERS_ENV, " Auto ")
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert trial_workers() == 0  # no core to spare
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert trial_workers() == 1
    monkeypatch.setattr(os, "getloadavg", lambda: (1.5, 1.0, 1.0))
    assert trial_workers() == 0  # the other core is busy


def test_a_bad_worker_setting_is_refused_when_the_world_is_built(monkeypatch):
    from drake_push.sim.trials import TRIAL_WORKERS_ENV

    monkeypatch.setenv(TRIAL_WORKERS_ENV, "lots")
    with pytest.raises(ValueError, match=TRIAL_WORKERS_ENV):
        world_and_mask("wall_slide")
