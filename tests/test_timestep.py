"""The plant step chosen on evidence: one contact push in the default world
at the recommended step against the same push in the fine reference world.

``benchmarks/bench_world_cost.py`` pushes the part in free space and in
contact (along a wall, about a gap's edge, into a slot, into a corner) in
candidate worlds (the feet's contact, Drake's approximation, the step) and
compares every outcome with hydroelastic feet at 2 ms, against the spread
that the episodes' noise already gives the same push there. Point-contact
feet at 10 ms stayed within it everywhere but along a wall, where they are
1.15-1.33 times it (the section "The world's cost" of ``docs/benchmarks.md``).

The push checked here is the benchmark's gap-turn push "23 deg, bottom face
near the end, up": the 10 x 5 cm block of ``gap_turn`` turned 0.4 rad with
its top face 1 mm below the gap's left edge, pushed 2 cm up near its right
end, so that it turns about the edge (by about 28 deg). Over five feet sets
and direction errors its outcome in the reference spreads by a std of 1.7 mm
and 0.9 deg: the tolerance. Not timed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drake_push.scenario import PLANT_CONFIG_DEFAULTS, load_scenario
from drake_push.sim.trials import TrialWorld

from .conftest import ROOT

#: The largest plant step whose outcomes matched the reference (bench_world_cost).
RECOMMENDED_STEP = 0.01
FINEST_STEP = 0.002
#: The noise spread of this push in the reference (std over feet sets and
#: direction errors): the tolerance.
TOLERANCE_MM = 1.7
TOLERANCE_DEG = 0.9

POSE = np.array([0.23, 0.22811358314310812, 0.4])  # 1 mm below the gap's left edge
POINT = np.array([0.0375, -0.025])  # bottom face, 12.5 mm from the right end
VECTOR = np.array([0.0, 0.02])  # 2 cm along the face's inward normal


def push_at(dt: float, overrides=()) -> np.ndarray:
    scenario = load_scenario(ROOT / "scenarios" / "gap_turn.yaml", overrides=list(overrides))
    scenario = dataclasses.replace(
        scenario, context=dataclasses.replace(scenario.context, trial_time_step=dt)
    )
    world = TrialWorld(scenario, samples=1, seed=0)
    try:
        return world.push(POSE, POINT, VECTOR, 0)
    finally:
        if hasattr(world, "close"):
            world.close()


def test_gap_turn_push_at_the_recommended_step_matches_2_ms_within_the_noise():
    fine = push_at(FINEST_STEP, ["physics.foot_contact=hydroelastic"])  # the reference
    coarse = push_at(RECOMMENDED_STEP)  # the default world
    # The push does what it is meant to: the block turns about the edge.
    assert math.degrees(fine[2]) > 15.0, fine
    position_mm = 1e3 * float(np.hypot(*(coarse[:2] - fine[:2])))
    angle_deg = math.degrees(abs(coarse[2] - fine[2]))
    assert position_mm <= TOLERANCE_MM, (position_mm, fine, coarse)
    assert angle_deg <= TOLERANCE_DEG, (angle_deg, fine, coarse)


def test_episodes_default_step_is_not_coarser_than_the_recommended_one():
    assert PLANT_CONFIG_DEFAULTS["time_step"] <= RECOMMENDED_STEP
