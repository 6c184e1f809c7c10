"""Scenarios nobody wrote by hand: random parts (non-convex, frames off the
centroid) among random obstacles. Whatever the planner answers must hold:
a path never collides and starts and ends where asked; a proof of
infeasibility is never contradicted by a finer grid."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.planning.planner import plan
from drake_push.scenario import ScenarioError, scenario_from_dict

from .test_planner import _assert_valid_path


def _star(rng: np.random.Generator, n: int, radius: float) -> list[list[float]]:
    angles = (np.arange(n) + rng.uniform(0, 0.9, n)) * 2 * np.pi / n
    radii = radius * rng.uniform(0.45, 1.0, n)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], 1).tolist()


def _random_scenario(seed: int):
    rng = np.random.default_rng(seed)
    part = np.array(_star(rng, int(rng.integers(3, 9)), 0.05))
    part += rng.uniform(-0.02, 0.02, 2)  # the frame need not be the centroid
    obstacles = []
    for _ in range(int(rng.integers(1, 6))):
        centre = rng.uniform(0.1, 0.5, 2)
        obstacles.append(
            {"polygon": (np.array(_star(rng, int(rng.integers(3, 8)), 0.06)) + centre).tolist()}
        )
    for _ in range(200):
        start = [*rng.uniform(0.06, 0.54, 2), rng.uniform(-np.pi, np.pi)]
        goal = [*rng.uniform(0.06, 0.54, 2), rng.uniform(-np.pi, np.pi)]
        data = {
            "name": f"random_{seed}",
            "bounds": [0.0, 0.0, 0.6, 0.6],
            "object": {"polygon": part.tolist()},
            "obstacles": obstacles,
            "start": start,
            "goal": goal,
            "planner": {"levels": [[0.02, 16], [0.01, 32]]},
        }
        try:
            return scenario_from_dict(data, f"<random {seed}>")
        except ScenarioError:
            continue  # start or goal in collision: draw again
    pytest.skip("no collision-free start and goal found")


@pytest.mark.parametrize("seed", range(16))
def test_random_scenarios_get_sound_answers(seed):
    scenario = _random_scenario(seed)
    result, planner = plan(scenario)
    if result.feasible:
        np.testing.assert_allclose(result.path[0], scenario.start, atol=1e-12)
        np.testing.assert_allclose(result.path[-1][:2], scenario.goal[:2], atol=1e-9)
        _assert_valid_path(scenario, result.path)
    elif result.proven_infeasible:
        finer, _ = plan(scenario, levels=[(0.005, 64)])
        assert not finer.feasible, "a finer grid found a path the proof ruled out"
    else:
        assert result.reason in ("start_blocked", "goal_blocked", "unreachable")


def _pocket(gap: float, seed: int):
    """The goal in a walled pocket whose one door is ``gap`` wide."""
    rng = np.random.default_rng(seed)
    t = 0.02
    lo, hi = 0.25, 0.55
    door = rng.uniform(lo + 0.02, hi - 0.02 - gap)
    walls = [
        [[lo - t, lo - t], [hi + t, lo - t], [hi + t, lo], [lo - t, lo]],
        [[lo - t, hi], [hi + t, hi], [hi + t, hi + t], [lo - t, hi + t]],
        [[hi, lo], [hi + t, lo], [hi + t, hi], [hi, hi]],
        [[lo - t, lo], [lo, lo], [lo, door], [lo - t, door]],
        [[lo - t, door + gap], [lo, door + gap], [lo, hi], [lo - t, hi]],
    ]
    return scenario_from_dict(
        {
            "name": "pocket",
            "bounds": [0.0, 0.0, 0.8, 0.8],
            "object": {"shape": "rectangle"},  # 10 cm x 5 cm
            "obstacles": [{"polygon": w} for w in walls],
            "start": [0.1, 0.1, rng.uniform(-np.pi, np.pi)],
            "goal": [0.4, 0.4, rng.uniform(-np.pi, np.pi)],
        }
    )


@pytest.mark.parametrize("gap, seed", [(0.03, 0), (0.045, 1), (0.048, 2), (0.08, 3), (0.12, 4)])
def test_a_pocket_door_is_passed_or_proven_closed(gap, seed):
    scenario = _pocket(gap, seed)
    result, _ = plan(scenario)
    if gap < 0.05:  # narrower than the part's short side: no path can exist
        assert not result.feasible
        if result.proven_infeasible:
            finer, _ = plan(scenario, levels=[(0.0025, 128)])
            assert not finer.feasible
        else:  # too close to call at the finest level: say so, do not claim a proof
            assert "finest resolution" in result.message
    if gap >= 0.08:
        assert result.feasible, result.message
        _assert_valid_path(scenario, result.path)
