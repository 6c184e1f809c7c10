"""The context C-space: the grid the local context is read on, built once
by the library for the diagram's sensor and the notebooks."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.control.context import context_cspace
from drake_push.planning.cspace import build_cspace, make_grid
from drake_push.scenario import load_scenario, with_overrides

from .conftest import ROOT


@pytest.mark.parametrize("name", ["peg_in_hole_seated", "wall_slide"])
def test_the_context_cspace_is_the_part_among_the_obstacles_on_the_context_grid(name):
    scenario = with_overrides(load_scenario(ROOT / "scenarios" / f"{name}.yaml"),
                              ["context.cell_size=0.02", "context.theta_slices=16"])  # fmt: skip
    cspace = context_cspace(scenario)
    grid = cspace.grid
    assert grid.cell_size == 0.02 and grid.shape[2] == 16
    # The goal is a cell centre of the grid.
    np.testing.assert_allclose(grid.centre(grid.cell_of(scenario.goal))[:2], scenario.goal[:2])
    expected = build_cspace(
        scenario.part,
        [o.polygon for o in scenario.obstacles],
        scenario.bounds,
        make_grid(scenario.bounds, 0.02, 16, scenario.goal),
    )
    np.testing.assert_array_equal(cspace.free, expected.free)
    assert 0 < cspace.free.sum() < cspace.free.size  # obstacles block some cells


def test_the_episodes_sensor_reads_the_same_context_cspace():
    from drake_push.sim.diagram import make_diagram

    scenario = load_scenario(ROOT / "scenarios" / "peg_in_hole_seated.yaml")
    handles = make_diagram(scenario, controller="context", seed=0)
    built = handles.context_cspace
    ours = context_cspace(scenario)
    assert built.grid == ours.grid
    np.testing.assert_array_equal(built.free, ours.free)
