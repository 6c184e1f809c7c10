"""Runs that go physically wrong (issue 13): a part that leaves the table
or tips over ends the episode with its own stop reason (``left_table``,
``tipped``) through the episode monitor, and a Drake ``RuntimeError`` in
the middle of a run ends it as ``simulation_failed`` with Drake's message;
``drake-push run`` then exits 1 and says so."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from drake_push.control.monitor import (
    FALLEN_DEPTH,
    TIPPED_TILT,
    EpisodeLog,
    EpisodeSettings,
    physical_problem,
)
from drake_push.control.records import ExecutorState
from drake_push.planning.planner import Planner
from drake_push.scenario import load_scenario, with_overrides
from drake_push.sim import diagram as diagram_module
from drake_push.sim import episode as episode_module
from drake_push.sim.diagram import episode_settings
from drake_push.sim.episode import run_episode
from drake_push.sim.episode_monitor import EpisodeMonitor

from .conftest import ROOT

SETTINGS = EpisodeSettings(
    start=(0.3, 0.3, 0.0), goal=(0.5, 0.5, 0.0), position_tolerance=0.01, angle_tolerance=0.1,
    max_pushes=50, max_traps=2, rotation_weight=0.1, bounds=(0.0, 0.0, 0.8, 0.8), part_radius=0.05,
)  # fmt: skip


@pytest.mark.parametrize(
    "pose, tilt, height, reason",
    [
        ((0.4, 0.4, 0.0), 0.0, 0.003, None),
        ((0.0, 0.0, 1.0), 0.0, 0.003, None),  # at the corner: on the table
        ((-0.049, 0.4, 0.0), 0.0, 0.003, None),  # within its radius of the edge
        ((-0.051, 0.4, 0.0), 0.0, 0.003, "left_table"),
        ((0.4, 0.851, 0.0), 0.0, 0.003, "left_table"),
        ((15.0, 0.4, 0.0), 0.0, 0.003, "left_table"),  # the 15 m
        ((0.4, 0.4, 0.0), 0.0, -FALLEN_DEPTH - 1e-3, "left_table"),  # fell through
        ((0.4, 0.4, 0.0), 0.0, -1e-4, None),  # sunk into a compliant table: fine
        ((np.nan, 0.4, 0.0), 0.0, 0.003, "left_table"),
        ((0.4, 0.4, 0.0), TIPPED_TILT - 1e-3, 0.003, None),
        ((0.4, 0.4, 0.0), TIPPED_TILT + 1e-3, 0.003, "tipped"),
        ((0.4, 0.4, 0.0), math.radians(178), 0.003, "tipped"),  # the 178 degrees
        ((0.4, 0.4, 0.0), np.nan, 0.003, "tipped"),
    ],
)
def test_the_physical_rules(pose, tilt, height, reason):
    assert physical_problem(pose, tilt, SETTINGS, height) == reason
    log = EpisodeLog().sampled(0.0, np.array(pose), tilt, SETTINGS, height)
    assert log.reason == (reason or "")
    assert len(log.trajectory) == 1  # the pose that ended it is recorded


def test_without_bounds_only_the_tilt_and_height_are_judged():
    free = dataclasses.replace(SETTINGS, bounds=None)
    assert physical_problem((1e3, 1e3, 0.0), 0.0, free, 0.0) is None
    assert physical_problem((1e3, 1e3, 0.0), 1.0, free, 0.0) == "tipped"


def test_a_stop_for_a_physical_reason_re_planned_around_every_stuck_state():
    log = dataclasses.replace(EpisodeLog(), reason="tipped")
    assert log.avoid == ()


@pytest.fixture(scope="module")
def free_task():
    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_a.yaml")
    planner = Planner(scenario)
    planner.first_plan()
    return scenario, planner


def _monitor_log(scenario, planner, X_WP: RigidTransform, pushes: int = 0) -> EpisodeLog:
    settings = episode_settings(scenario, planner.rotation_weight)
    system = EpisodeMonitor(0, planner.active, settings)
    context = system.CreateDefaultContext()
    system.body_poses_input.FixValue(context, [X_WP])
    system.executor_state_input.FixValue(context, ExecutorState(((0.0, 0.0, 0.0, 0.0),)))
    return system.episode_log(context)


@pytest.mark.parametrize(
    "rpy, offset, reason",
    [
        ((0.0, 0.0, 0.0), (0.0, 0.0, 0.003), ""),
        ((math.radians(45), 0.0, 0.0), (0.0, 0.0, 0.003), "tipped"),
        ((0.0, math.radians(-90), 0.3), (0.0, 0.0, 0.003), "tipped"),
        ((0.0, 0.0, 0.0), (15.0, 0.0, 0.003), "left_table"),
        ((0.0, 0.0, 0.0), (0.0, 0.0, -0.5), "left_table"),
    ],
)
def test_the_monitor_system_ends_the_episode_for_a_part_gone_wrong(free_task, rpy, offset, reason):
    scenario, planner = free_task
    x, y, theta = scenario.start
    X_WP = RigidTransform(
        RollPitchYaw(rpy[0], rpy[1], theta + rpy[2]),
        [x + offset[0], y + offset[1], offset[2]],
    )
    assert _monitor_log(scenario, planner, X_WP).reason == reason


@pytest.fixture(scope="module")
def short_scenario():
    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_a.yaml")
    return with_overrides(scenario, **{"run.max_sim_time": 2.0})


@pytest.mark.parametrize(
    "change, reason",
    [
        ({"tipped_tilt": -1.0}, "tipped"),  # any tilt is too much: ends at the first sample
        ({"bounds": (5.0, 5.0, 6.0, 6.0), "part_radius": 0.0}, "left_table"),
    ],
)
def test_a_run_ends_with_the_monitors_physical_stop(monkeypatch, short_scenario, change, reason):
    original = diagram_module.episode_settings
    monkeypatch.setattr(
        diagram_module,
        "episode_settings",
        lambda *args: dataclasses.replace(original(*args), **change),
    )
    result = run_episode(short_scenario, "learned", 0)
    assert result.stop_reason == reason and not result.success
    assert result.sim_time_s < 0.2 and result.pushes == 0
    assert result.stop_message.startswith("the part ")
    assert result.to_dict()["stop_message"] == result.stop_message


def test_a_drake_failure_mid_run_is_a_stop_reason_with_its_message(monkeypatch, short_scenario):
    def failing(simulator, context, runner, max_sim_time, meshcat, recording):
        simulator.Initialize()
        simulator.AdvanceTo(0.3)
        raise RuntimeError("MultibodyPlant's discrete update solver failed to converge\nat t=0.3")

    monkeypatch.setattr(episode_module, "_simulate", failing)
    lines = []
    result = run_episode(short_scenario, "learned", 0, progress=lines.append)
    assert result.stop_reason == "simulation_failed" and not result.success
    assert 0.0 < result.sim_time_s <= 0.3  # what ran before the failure is kept
    assert result.stop_message == (
        "the simulation failed: MultibodyPlant's discrete update solver failed to converge at t=0.3"
    )
    assert any(f"the simulation failed at t = {result.sim_time_s:.3f} s" in x for x in lines)
    assert result.trajectory[-1][0] == pytest.approx(result.sim_time_s)


def test_run_exits_1_and_says_why(monkeypatch, capsys, short_scenario):
    from drake_push import cli

    original = diagram_module.episode_settings
    monkeypatch.setattr(
        diagram_module,
        "episode_settings",
        lambda *args: dataclasses.replace(original(*args), tipped_tilt=-1.0),
    )
    path = ROOT / "scenarios" / "l_shape_free_a.yaml"
    code = cli.main(["run", str(path), "--quiet", "--max-sim-time", "2", "--no-cache"])
    out = capsys.readouterr().out
    assert code == cli.EXIT_NO_PATH
    assert "did not reach the goal (tipped)" in out and "the part tipped over" in out
