"""The episode's rules as a pure value (:class:`EpisodeLog`), the
``episode_monitor`` system that keeps it, and the planner's recovery
through its ``avoid_cells`` input: fixed inputs, stated outcomes."""

from __future__ import annotations

from collections import namedtuple

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from drake_push.control.monitor import (
    TRAJECTORY_PERIOD,
    TRAP_RUN,
    EpisodeLog,
    EpisodeSettings,
    Rows,
)
from drake_push.control.records import ExecutorState
from drake_push.planning.planner import Planner
from drake_push.scenario import load_scenario
from drake_push.sim.diagram import episode_settings
from drake_push.sim.episode_monitor import EpisodeMonitor
from drake_push.sim.planner_system import PlannerSystem

from .conftest import ROOT

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

#: What the rules read of a push record.
Record = namedtuple("Record", "direction contact_point blocked predicted_trap")
SETTINGS = EpisodeSettings(start=(0.3, 0.3, 0.0), goal=(0.0, 0.0, 0.0), position_tolerance=0.01,
                           angle_tolerance=0.1, max_pushes=50, max_traps=2,
                           rotation_weight=0.1)  # fmt: skip


def push(log: EpisodeLog, pose, *, blocked=False, cell=(1, 1, 0), distance=0.5, records=None):
    """``log`` after one more push that left the part at ``pose``."""
    records = (records or []) + [Record((1.0, 0.0), (0.0, 0.0), blocked, False)]
    return log.pushed(log.pushes + 1, records, np.array(pose), cell, distance, SETTINGS), records


def test_rows_are_values():
    a = Rows().append([0.0])
    b = a.append([1.0])
    c = a.append([2.0])  # appending to an older view copies it
    assert list(a) == [[0.0]] and list(b) == [[0.0], [1.0]] and list(c) == [[0.0], [2.0]]
    assert b[-1] == [1.0] and len(c) == 2 and b[:1] == [[0.0]]
    with pytest.raises(IndexError):
        a[1]


def test_samples_are_due_every_period_and_unwrap_the_angle():
    log = EpisodeLog()
    assert log.due(0.0)
    log = log.sampled(0.0, np.array([0.3, 0.3, 3.1]), 0.01, SETTINGS)
    assert not log.due(TRAJECTORY_PERIOD - 0.005) and log.due(TRAJECTORY_PERIOD)
    # The sensed angle wrapped past pi: the row's angle stays continuous.
    log = log.sampled(TRAJECTORY_PERIOD, np.array([0.3, 0.3, -3.1]), 0.02, SETTINGS)
    assert log.trajectory[-1][3] == pytest.approx(2 * np.pi - 3.1, abs=1e-12)
    assert log.max_tilt == 0.02


def test_a_push_that_reaches_the_goal_ends_the_episode():
    log, _ = push(EpisodeLog(), (0.005, 0.0, 0.05))
    assert log.reason == "success" and log.pushes == 1
    assert log.error == pytest.approx((0.005, 0.05))


def test_the_budget_ends_the_episode():
    log = EpisodeLog()
    records = None
    settings_pushes = SETTINGS.max_pushes
    for k in range(settings_pushes):
        assert not log.reason
        log, records = push(log, (0.3 - 0.004 * k, 0.3, 0.0), records=records, cell=(k, 0, 0))
    assert log.reason == "max_pushes" and log.pushes == settings_pushes


def test_blocked_pushes_make_a_trap_that_is_re_planned_around_then_ends_the_run():
    log, records = EpisodeLog(), None
    for _ in range(TRAP_RUN):
        log, records = push(log, (0.3, 0.3, 0.0), blocked=True, records=records, cell=(4, 4, 0))
    assert log.recovered and not log.reason
    assert [s.kind for s in log.stuck] == ["trap"] and log.traps == 1
    assert log.avoid == (((4, 4, 0),),)
    assert log.window_start == TRAP_RUN  # a fresh window
    for _ in range(2 * TRAP_RUN):  # two more traps: the third stuck state ends it
        log, records = push(log, (0.3, 0.3, 0.0), blocked=True, records=records, cell=(4, 4, 0))
    assert log.reason == "trapped" and len(log.stuck) == SETTINGS.max_traps + 1
    assert len(log.avoid) == SETTINGS.max_traps  # the last one was not re-planned around
    assert not log.escaped(log.stuck[0])


@pytest.fixture(scope="module")
def free_task():
    scenario = load_scenario(ROOT / "scenarios" / "l_shape_free_a.yaml")
    planner = Planner(scenario)
    first = planner.first_plan()
    planner.active.complete()
    return scenario, planner, first


def at(pose) -> RigidTransform:
    return RigidTransform(RotationMatrix.MakeZRotation(pose[2]), [pose[0], pose[1], 0.01])


def test_the_monitor_system_records_and_decides_from_its_inputs(free_task):
    scenario, planner, _ = free_task
    system = EpisodeMonitor(0, planner.active, episode_settings(scenario, planner.rotation_weight))
    context = system.CreateDefaultContext()
    system.body_poses_input.FixValue(context, [at(scenario.start)])
    system.executor_state_input.FixValue(context, ExecutorState(((0.0, 0.0, 0.0, 0.0),)))
    log = system.episode_log(context)
    np.testing.assert_allclose(list(log.trajectory), [[0.0, *scenario.start]], atol=1e-12)
    assert log.reason == "" and system.avoid_cells_output.Eval(context) == ()
    Simulator(system, context).AdvanceTo(0.02)  # the per-step updates keep it
    kept = context.get_abstract_state(0).get_value()
    assert list(kept.trajectory) == list(log.trajectory)
    # A push completed with the part at the goal: the output says so at once.
    system.body_poses_input.FixValue(context, [at(scenario.goal)])
    record = Record((1.0, 0.0), (0.0, 0.0), False, False)
    system.executor_state_input.FixValue(
        context, ExecutorState(((0.0, 0.0, 0.0, 0.0),), pushes=1, log=(record,))
    )
    assert system.episode_log(context).reason == "success"
    system.set_max_pushes(context, 7)
    assert system.settings(context).max_pushes == 7


def test_the_planner_re_plans_around_cells_on_its_input_at_once(free_task):
    scenario, planner, first = free_task
    system = PlannerSystem(planner, first.segments, period=0.05)
    context = system.CreateDefaultContext()
    system.estimated_pose_input.FixValue(context, np.asarray(scenario.start))
    system.avoid_cells_input.FixValue(context, ())
    before = system.plan_state(context)
    assert before.recoveries == 0 and before.avoided == frozenset()
    # The cell halfway along the first segment is to be avoided.
    middle = first.segments[0].point(0.5)
    cell = tuple(int(c) for c in planner.active.grid.cell_of(np.asarray(middle)))
    system.avoid_cells_input.FixValue(context, ((cell,),))
    after = system.plan_state(context)  # seen before any update: the output re-plans
    assert after.recoveries == 1 and cell in after.avoided
    assert after.replans == before.replans + 1
    assert after.path.shape != before.path.shape or not np.allclose(after.path, before.path)
    Simulator(system, context).AdvanceTo(0.001)  # the per-step update keeps it
    assert context.get_abstract_state(0).get_value().recoveries == 1
    assert system.plan_state(context).avoided == after.avoided  # not re-planned twice
