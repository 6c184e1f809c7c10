"""The scenario's ``actions``: the learned controller's action set (the
paper's k, l, d) set from a file or an override, as ``drake-push tune``
measures it."""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest

from drake_push.control.actions import generate_actions
from drake_push.control.factory import (
    PAPER_DIRECTIONS,
    PAPER_MAX_ANGLE,
    PAPER_POINTS_PER_EDGE,
    PAPER_PUSH_LENGTH,
)
from drake_push.scenario import ActionSettings, ScenarioError, load_scenario, with_overrides

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

FREE = Path(__file__).resolve().parents[1] / "scenarios" / "l_shape_free_a.yaml"


def test_the_defaults_are_the_papers_and_generate_actions_own():
    defaults = ActionSettings()
    assert (defaults.points_per_edge, defaults.directions, defaults.push_length) == (
        PAPER_POINTS_PER_EDGE, PAPER_DIRECTIONS, PAPER_PUSH_LENGTH,
    )  # fmt: skip
    assert defaults.max_angle == PAPER_MAX_ANGLE
    parameters = inspect.signature(generate_actions).parameters
    for name in ("points_per_edge", "directions", "max_angle", "push_length"):
        assert parameters[name].default == pytest.approx(getattr(defaults, name))
    assert load_scenario(FREE).actions == defaults


def test_an_override_sets_the_learned_controllers_actions():
    from drake_push.sim.diagram import make_diagram

    scenario = load_scenario(
        FREE, ["actions.points_per_edge=3", "actions.directions=7", "actions.push_length=0.03"]
    )
    assert scenario.actions == ActionSettings(3, 7, np.radians(60.0), 0.03)
    handles = make_diagram(scenario, controller="learned")
    (controller,) = handles.switching_controller.controllers.values()
    table = controller.table
    edges = len(scenario.part.edges)
    assert len(table.actions.push_length) == edges * 3 * 7
    assert np.allclose(table.actions.push_length, 0.03)


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("actions.points_per_edge", 0, "actions.points_per_edge"),
        ("actions.points_per_edge", 2.5, "actions.points_per_edge"),
        ("actions.directions", 100, "outside [1, 31]"),
        ("actions.push_length", 0.0, "actions.push_length"),
        ("actions.push_length", 1.0, "outside [0.002, 0.1] m"),
        ("actions.max_angle", 2.0, "actions.max_angle"),
        ("actions.speed", 1, "actions.speed"),
    ],
)
def test_bad_actions_are_one_error_naming_the_key(key, value, message):
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        with_overrides(load_scenario(FREE), **{key: value})
