"""The context controller's episodes are the recorded ones, seed for seed
(``tests/golden.py``; the free-space controllers' are checked on the short
runs of ``test_sim_episode``).

Every scenario file is run, the context rules learnt afresh (the session's
private rule cache starts empty, and each scenario's physics key differs),
with one trial per action and a 4 s budget.
"""

from __future__ import annotations

import pytest

from drake_push.sim.episode import run_episode

from . import golden
from .conftest import SCENARIO_FILES, scenario_ids


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=scenario_ids())
def test_the_context_episode_is_the_recorded_one(path):
    scenario = golden.context_scenario(path)
    result = run_episode(scenario, "context", 0, max_sim_time=golden.CONTEXT_RUN)
    assert result.controller == "context"
    golden.assert_same(f"{path.stem}-context", result)


def test_every_scenario_and_controller_is_recorded():
    """A new scenario file must be recorded (``python -m tests.golden``),
    or its episodes would go unchecked."""
    recorded = set(golden.load())
    for path in SCENARIO_FILES:
        for controller in (*golden.FREE_CONTROLLERS, "context"):
            assert f"{path.stem}-{controller}" in recorded
