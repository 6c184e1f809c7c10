"""Episodes in the Drake world: a short run of every scenario that must stay
physical, the paper's L task to the goal, bit-identical reruns, the
``drake-push run`` command, and the stuck-state detectors it reports.

Every scenario file in ``scenarios/`` is run (globbed), so a new scenario is
covered without editing this file.
"""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
import yaml
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_push.angles import wrap_angle
from drake_push.cli import main
from drake_push.control.monitor import (
    CHATTER_RADIUS,
    CHATTER_RUN,
    LIMIT_CYCLE_REVISITS,
    LIMIT_CYCLE_WINDOW,
    detect_chatter,
    detect_limit_cycle,
)
from drake_push.polygon import convex_separation, transform_points_batch
from drake_push.scenario import load_scenario, scenario_from_dict
from drake_push.sim.diagram import make_diagram
from drake_push.sim.episode import run_episode, run_episodes

from . import golden
from .conftest import INFEASIBLE, ROOT, SCENARIO_FILES

SCENARIOS = ROOT / "scenarios"
#: Runs where a free-space controller is trapped from the start: the
#: hand-coded and geometric behaviours' one push each needs the pusher
#: between the part and a rim. (The learned controller chooses among the
#: pushes that can be made, ``run.only_available_pushes``, and gets out:
#: test_the_learned_controller_pushes_only_where_the_pusher_can_go.)
TRAPPED_FREE_SPACE = {("corner_trap", "handcoded"), ("corner_trap", "geometric")}
#: Runs whose pushes are made but hold the part pinned for the short run.
PINNED_FIRST = {("corner_trap", "learned")}
#: Simulated seconds of each scenario's short run.
SHORT_RUN = golden.SHORT_RUN
#: How far the part may press into a compliant obstacle or rim (m).
PENETRATION = 0.002


# --- A short run of every scenario -----------------------------------------


CONTROLLERS = ("learned", "handcoded", "geometric")
#: Runs seen to tip the part onto its body (see test_the_part_slides_without_tipping).


@pytest.fixture(
    scope="module",
    params=[(f, c) for f in SCENARIO_FILES for c in CONTROLLERS],
    ids=[f"{f.stem}-{c}" for f in SCENARIO_FILES for c in CONTROLLERS],
)
def short_run(request):
    path, controller = request.param
    scenario = load_scenario(path)
    handles = make_diagram(scenario, controller=controller, seed=0)
    result = run_episode(scenario, max_sim_time=SHORT_RUN, handles=handles)
    assert result.controller == controller
    return scenario, handles, result


def test_the_trajectory_samples_the_whole_run(short_run):
    scenario, _, result = short_run
    t = np.array(result.trajectory)[:, 0]
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    assert t[-1] == pytest.approx(result.sim_time_s, abs=1e-12)
    if scenario.name in INFEASIBLE:
        return
    assert np.diff(t).max() <= 0.05 + 1e-9  # sampled every 50 ms
    if result.stop_reason == "max_sim_time":
        assert result.sim_time_s == pytest.approx(SHORT_RUN, abs=1e-9)
    else:
        assert result.stop_reason in ("success", "trapped", "limit_cycle")
        assert result.sim_time_s < SHORT_RUN
    # The last sample is the final pose (its angle may be a turn away:
    # the trajectory's angles are unwrapped, the final pose's wrapped).
    last = result.trajectory[-1][1:]
    assert last[:2] == result.final_pose[:2]
    assert abs(wrap_angle(last[2] - result.final_pose[2])) < 1e-12


def test_the_episode_is_the_recorded_one(short_run):
    """Seed for seed, the trajectory recorded before the last refactor
    (``tests/golden.py``): moving code must not move the part."""
    scenario, _, result = short_run
    golden.assert_same(f"{scenario.name}-{result.controller}", result)


def test_the_part_stays_on_the_table(short_run):
    """Inside the bounds, give or take 2 mm (the rims are compliant)."""
    scenario, _, result = short_run
    poses = np.array(result.trajectory)[:, 1:]
    placed = transform_points_batch(scenario.part.vertices, poses)
    xmin, ymin, xmax, ymax = scenario.bounds
    assert placed[..., 0].min() >= xmin - PENETRATION
    assert placed[..., 1].min() >= ymin - PENETRATION
    assert placed[..., 0].max() <= xmax + PENETRATION
    assert placed[..., 1].max() <= ymax + PENETRATION


#: Runs known to tip past the bound, and why. Issue 24 (open): point-contact
#: feet at 10 ms tip the block to 3.4 degrees on one push of this run; at
#: 5 ms, or with hydroelastic feet at 10 ms, the same run stays under
#: 0.5 degrees (docs/benchmarks.md, "The world's cost"). Expected to fail
#: until the world is fixed, and a failure here once it no longer tips.
KNOWN_TO_TIP = {"gap_turn-learned": "point feet at 10 ms tip it to 3.4 deg (issue 24)"}


def test_the_part_slides_without_tipping(short_run, request):
    """On three 3 mm feet the part's body meets the table at a tilt of about
    4 degrees (an edge 4 cm beyond the feet); pushed, it should stay well
    below that (the learned runs stay under 1.5 degrees)."""
    scenario, handles, result = short_run
    known = KNOWN_TO_TIP.get(request.node.callspec.id)
    if known is not None:
        assert result.max_tilt_deg >= 3.0, f"no longer tips: take it out of KNOWN_TO_TIP ({known})"
        pytest.xfail(known)
    assert result.max_tilt_deg < 3.0


def test_the_part_never_sinks_into_an_obstacle(short_run):
    scenario, _, result = short_run
    poses = np.array(result.trajectory)[:, 1:]
    worst = np.inf
    for piece in scenario.part.convex_pieces:
        placed = transform_points_batch(piece, poses)  # (M, N, 2)
        for obstacle in scenario.obstacles:
            for obstacle_piece in obstacle.polygon.convex_pieces:
                worst = min(worst, convex_separation(placed, obstacle_piece).min())
    assert worst >= -PENETRATION


def test_the_run_makes_progress_or_reports_no_path(short_run):
    scenario, handles, result = short_run
    if scenario.name in INFEASIBLE:
        assert result.stop_reason == "no_path" and result.success is False
        assert result.pushes == 0 and result.sim_time_s == 0.0
        assert result.trajectory == [[0.0, *scenario.start.tolist()]]
        assert result.final_pose == scenario.start.tolist()
        assert result.plan["feasible"] is False
        return
    if (scenario.name, result.controller) in TRAPPED_FREE_SPACE:
        # Every push a free-space controller wants needs the pusher between
        # the part and a rim: none can be made, the run is stuck (a trap,
        # not a limit cycle) and the recovery's re-plans cannot change that.
        # Six blocked pushes in a row make a trap; after run.max_traps
        # re-plans the next one ends the run.
        assert result.stop_reason == "trapped"
        assert result.traps_met == scenario.run.max_traps + 1
        assert result.traps_escaped == 0 and result.limit_cycles == 0
        assert result.blocked_pushes >= 0.9 * result.pushes
        assert len(result.stuck) == result.traps_met  # the last ends the run, the rest re-plan
        assert result.replans >= result.traps_met - 1
        moved = np.linalg.norm(np.array(result.final_pose[:2]) - scenario.start[:2])
        assert moved < 0.005
        return
    if (scenario.name, result.controller) in PINNED_FIRST:
        # Its pushes are made, but for the first seconds they press the part
        # into the corner: it gets out only after re-planning round the stuck
        # states met (the whole run: test_the_learned_controller_pushes_only_...).
        assert result.stop_reason == "max_sim_time" and result.pushes >= 5
        assert result.blocked_pushes <= result.pushes / 10
        return
    assert result.stop_reason in ("max_sim_time", "success")
    assert result.pushes >= 3
    start, end = scenario.start, np.array(result.final_pose)
    assert np.linalg.norm(end[:2] - start[:2]) > 0.01  # the pushes moved it
    active = handles.planner.active
    first = handles.plan.segments[0].delta
    closer = active.distance_to_goal(end) < active.distance_to_goal(start)
    along = float((end - start)[:2] @ first[:2]) > 0
    assert closer or along, (active.distance_to_goal(start), active.distance_to_goal(end))


def test_the_learned_controller_pushes_only_where_the_pusher_can_go():
    """In the corner trap the learned table's best pushes need the pusher
    between the part and a rim. Choosing from the whole table (the paper's
    way, ``run.only_available_pushes: false``) every push is refused and
    the run is trapped where it started; choosing among the pushes that
    can be made, its pushes are made, and after re-planning round the
    stuck states they meet (the part pinned in the corner) it reaches the
    goal."""
    scenario = load_scenario(SCENARIOS / "corner_trap.yaml")
    paper_way = load_scenario(
        SCENARIOS / "corner_trap.yaml", [("run.only_available_pushes", False)]
    )
    whole = run_episode(paper_way, "learned", 0, max_sim_time=SHORT_RUN)
    assert whole.stop_reason == "trapped" and whole.blocked_pushes == whole.pushes
    available = run_episode(scenario, "learned", 0)
    assert available.blocked_pushes <= available.pushes / 10
    assert available.success and available.traps_escaped == available.traps_met >= 1


# --- The paper's L task, to the goal -----------------------------------------


def test_the_l_task_reaches_the_goal():
    scenario = load_scenario(SCENARIOS / "l_shape_free_a.yaml")
    result = run_episode(scenario, "learned", 0)
    assert result.success and result.stop_reason == "success"
    error = result.final_error
    assert error["position"] <= scenario.tolerance.position
    assert error["angle"] <= scenario.tolerance.angle
    # The reported error is the final pose's.
    final = np.array(result.final_pose)
    assert np.linalg.norm(final[:2] - scenario.goal[:2]) == pytest.approx(
        error["position"], abs=1e-12
    )
    assert abs(wrap_angle(final[2] - scenario.goal[2])) == pytest.approx(error["angle"], abs=1e-12)
    assert 5 <= result.pushes < scenario.run.max_pushes
    assert not result.limit_cycle
    assert result.sim_time_s < scenario.run.max_sim_time


# --- Reproducibility -------------------------------------------------------------


@pytest.fixture(scope="module")
def l_task():
    return load_scenario(SCENARIOS / "l_shape_free_a.yaml")


@pytest.fixture(scope="module")
def fresh_runs(l_task):
    """The same (scenario, controller, seed) on two fresh diagrams, and
    another seed."""
    return [run_episode(l_task, "handcoded", seed, max_sim_time=4.0) for seed in (7, 7, 8)]


def test_the_same_seed_on_a_fresh_diagram_gives_the_same_trajectory(fresh_runs):
    first, again, _ = fresh_runs
    assert first.pushes >= 1
    assert first.trajectory == again.trajectory  # bit-identical
    assert first.final_pose == again.final_pose
    assert first.support_feet == again.support_feet


def test_another_seed_gives_other_feet_and_another_run(l_task, fresh_runs):
    first, _, other = fresh_runs
    assert np.abs(np.subtract(first.support_feet, other.support_feet)).max() > 0.005
    assert first.trajectory != other.trajectory
    feet = [make_diagram(l_task, controller="handcoded", seed=s).world.feet.points for s in (0, 1)]
    assert np.abs(feet[0] - feet[1]).max() > 0.005


def test_a_sweep_in_worker_processes_gives_the_same_results(fresh_runs):
    """Each worker builds its own diagram: same numbers, in the jobs' order."""
    jobs = [
        (SCENARIOS / "no_path.yaml", "handcoded", 0),
        (SCENARIOS / "l_shape_free_a.yaml", "handcoded", 7),
    ]
    results = run_episodes(jobs, workers=2, keep_trajectory=True, max_sim_time=4.0)
    assert [r["scenario"] for r in results] == ["no_path", "l_shape_free_a"]
    assert results[0]["stop_reason"] == "no_path"
    expected = fresh_runs[0].to_dict()
    assert results[1]["trajectory"] == expected["trajectory"]
    assert results[1]["pushes"] == expected["pushes"]
    assert "trajectory" not in run_episodes(jobs[:1], workers=1, max_sim_time=4.0)[0]


def test_resampled_feet_change_between_pushes_reproducibly():
    """``physics.resample_supports_every: 2``: after every second push the
    part stands on another of the seed's sets of feet; the same seed
    changes them the same way."""
    data = yaml.safe_load((SCENARIOS / "l_shape_free_a.yaml").read_text())
    data["physics"] = {"resample_supports_every": 2, "support_sets": 3}
    scenario = scenario_from_dict(data, "resampled.yaml")
    runs = [run_episode(scenario, "handcoded", 7, max_sim_time=6.0) for _ in range(2)]
    changes = runs[0].support_changes
    assert len(changes) >= 2
    pushes = [c[0] for c in changes]
    assert pushes == list(range(2, 2 * len(changes) + 1, 2))
    sets = [0] + [c[1] for c in changes]
    assert all(a != b for a, b in zip(sets[:-1], sets[1:]))
    assert set(sets) <= {0, 1, 2}
    assert runs[1].support_changes == changes and runs[1].trajectory == runs[0].trajectory
    assert runs[0].max_tilt_deg < 3.0  # the swaps do not throw the part about


def simulate(handles, context, duration: float):
    """Steps ``context`` to ``duration`` (absolute time); the true pose at every step."""
    sensor = handles.context_sensor
    sensor_context = sensor.GetMyContextFromRoot(context)
    samples = []

    def monitor(root_context):
        samples.append([root_context.get_time(), *sensor.true_pose(sensor_context)])
        return EventStatus.Succeeded()

    simulator = Simulator(handles.diagram, context)
    simulator.set_monitor(monitor)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    log = handles.push_executor.executor_state(
        handles.push_executor.GetMyContextFromRoot(context)
    ).log
    return np.array(samples), log


@pytest.fixture(scope="module")
def first_simulation(l_task):
    handles = make_diagram(l_task, controller="handcoded", seed=7)
    context = handles.create_context()
    samples, log = simulate(handles, context, 3.0)
    assert len(log) >= 1 and samples[-1, 0] == pytest.approx(3.0)
    return handles, context, samples, log


def test_resetting_the_context_reruns_the_episode_bit_identically(first_simulation):
    handles, context, samples, log = first_simulation
    handles.set_initial_state(context)
    assert context.get_time() == 0.0
    again, again_log = simulate(handles, context, 3.0)
    np.testing.assert_array_equal(again, samples)
    assert again_log == log


def test_resetting_state_and_time_reruns_the_episode_bit_identically(first_simulation):
    """The state part of the reset is complete: with the time set back too,
    the rerun is bit-identical (poses at every step, the push log)."""
    handles, context, samples, log = first_simulation
    handles.set_initial_state(context)
    context.SetTime(0.0)
    again, again_log = simulate(handles, context, 3.0)
    np.testing.assert_array_equal(again, samples)
    assert again_log == log


# --- drake-push run ----------------------------------------------------------


def run_cli(args, capsys) -> tuple[int, str]:
    try:
        code = main(args)
    except SystemExit as exit:  # argparse's own errors
        code = exit.code
    return code, capsys.readouterr().err


def test_run_writes_the_result_as_json(tmp_path, capsys):
    out = tmp_path / "run.json"
    scenario = SCENARIOS / "l_shape_free_a.yaml"
    code = main(
        ["run", str(scenario), "--seed", "3", "--max-sim-time", "3", "--json", str(out), "--quiet"]
    )
    assert code == 1  # 3 s is too short to reach the goal
    document = json.loads(out.read_text())
    assert document["success"] is False and document["stop_reason"] == "max_sim_time"
    assert document["controller"] == "learned" and document["seed"] == 3
    for key in ("pushes", "replans"):
        assert isinstance(document[key], int) and document[key] >= 0
    assert document["pushes"] >= 1
    for key in ("limit_cycle", "chatter"):
        assert isinstance(document[key], bool)
    assert document["sim_time_s"] == pytest.approx(3.0, abs=1e-9)
    assert 0 < document["wall_time_s"] < 120
    trajectory = np.array(document["trajectory"])
    assert trajectory.shape[1] == 4 and len(trajectory) >= 50
    assert trajectory[0, 0] == 0.0 and np.all(np.diff(trajectory[:, 0]) > 0)
    np.testing.assert_allclose(trajectory[0, 1:], [0.40, 0.40, 0.8], atol=1e-3)
    final = document["final_pose"]
    assert final[:2] == trajectory[-1, 1:3].tolist()
    assert abs(wrap_angle(final[2] - trajectory[-1, 3])) < 1e-12
    goal = np.zeros(3)
    assert document["final_error"]["position"] == pytest.approx(np.hypot(*final[:2]), abs=1e-12)
    assert document["final_error"]["angle"] == pytest.approx(
        abs(wrap_angle(final[2] - goal[2])), abs=1e-12
    )
    assert "did not reach the goal" in capsys.readouterr().out


def embedded_commands(html: str) -> list[bytes]:
    """The msgpack commands a Meshcat StaticHtml file replays from data URLs."""
    payloads = re.findall(
        r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html
    )
    return [base64.b64decode(p) for p in payloads]


@pytest.mark.quick
def test_run_writes_a_self_contained_html_recording(tmp_path):
    out = tmp_path / "run.html"
    code = main(
        ["run", "l_shape_free_a", "--controller", "handcoded", "--max-sim-time", "1.5",
         "--html", str(out), "--quiet"]
    )  # fmt: skip
    assert code == 1
    html = out.read_text()
    assert 1_000_000 < len(html) < 20_000_000  # a few MB
    assert html.lstrip().startswith("<!DOCTYPE html>")
    # Self-contained: nothing loaded from the network.
    assert not re.search(r"<script[^>]*\bsrc=", html)
    assert not re.search(r"<link[^>]*href=[\"']?https?:", html)
    assert not re.search(r"fetch\([\"']https?:", html)
    commands = embedded_commands(html)
    assert len(commands) > 10
    animations = [c for c in commands if b"set_animation" in c]
    assert len(animations) == 1
    # The recording animates the part and the pusher's rod.
    assert b"/drake/visualizer/part/part" in animations[0]
    assert b"/drake/visualizer/pusher/rod" in animations[0]
    assert out.stat().st_mode & 0o044


def scenario_file(tmp_path, physics: str) -> str:
    path = tmp_path / "scene.yaml"
    path.write_text(
        "name: scene\nbounds: [-0.2, -0.2, 0.6, 0.6]\nobject: {shape: L}\n"
        f"start: [0.4, 0.4, 0.8]\ngoal: [0, 0, 0]\nphysics: {physics}\n"
    )
    return str(path)


BAD_INPUTS = {
    "negative_seed": (["--seed", "-1"], "--seed must be >= 0"),
    "zero_pushes": (["--max-pushes", "0"], "--max-pushes must be at least 1"),
    "zero_time": (["--max-sim-time", "0"], "--max-sim-time must be positive"),
    "missing_json_folder": (["--json", "{tmp}/no/such/run.json"], "does not exist"),
    "missing_html_folder": (["--html", "{tmp}/no/such/run.html"], "does not exist"),
}


@pytest.mark.parametrize("case", BAD_INPUTS, ids=list(BAD_INPUTS))
def test_bad_options_exit_2_with_one_line_and_write_nothing(case, tmp_path, capsys):
    extra, message = BAD_INPUTS[case]
    extra = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    out = tmp_path / "out.json"
    args = ["run", scenario_file(tmp_path, "{}"), "--json", str(out), *extra]
    code, err = run_cli(args, capsys)
    assert code == 2
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.yaml"]


BAD_PHYSICS = {
    "negative_time_step": ("{plant: {time_step: -1}}", "physics.plant.time_step"),
    "unknown_key": ("{plant: {timestep: 0.01}}", "physics.plant.timestep"),
    "bad_contact_model": ("{plant: {contact_model: soft}}", "physics.plant.contact_model"),
    "bad_supports": ("{supports: four_point}", "physics.supports"),
    "unreachable_friction": (
        "{friction: {pusher_part: 0.1, part_obstacle: 0.3}}",
        "physics.friction.part_obstacle",
    ),
}
# Values that Drake itself would refuse with a RuntimeError; the scenario
# reader refuses them first.
UNCHECKED_PHYSICS = {
    "negative_dissipation": ("{dissipation: -1}", "physics.dissipation"),
    "zero_penetration_allowance": (
        "{plant: {penetration_allowance: 0}}",
        "physics.plant.penetration_allowance",
    ),
    "negative_stiction_tolerance": (
        "{plant: {stiction_tolerance: -1}}",
        "physics.plant.stiction_tolerance",
    ),
}


@pytest.mark.parametrize(
    "physics, key",
    [pytest.param(*v, id=k) for k, v in {**BAD_PHYSICS, **UNCHECKED_PHYSICS}.items()],
)
def test_a_bad_physics_key_exits_2_naming_it_and_writes_nothing(physics, key, tmp_path, capsys):
    out = tmp_path / "out.json"
    args = ["run", scenario_file(tmp_path, physics), "--max-sim-time", "0.1", "--json", str(out)]
    code, err = run_cli(args + ["--quiet"], capsys)
    assert code == 2
    assert key in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.yaml"]


def test_an_unknown_controller_exits_2_naming_it_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "out.json"
    args = ["run", scenario_file(tmp_path, "{}"), "--controller", "bogus", "--json", str(out)]
    code, err = run_cli(args, capsys)
    assert code == 2
    assert "invalid choice: 'bogus'" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.yaml"]


def test_an_unknown_controller_is_reported_in_one_line(tmp_path, capsys):
    args = ["run", scenario_file(tmp_path, "{}"), "--controller", "bogus"]
    assert main(args) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


# --- Stuck-state detectors ------------------------------------------------------

A, B, C = (0, 0, 0), (1, 0, 0), (2, 0, 0)


def cycling(window: int = LIMIT_CYCLE_WINDOW) -> tuple[list, list]:
    """One push far out (distance 0.4), then ``window`` pushes alternating
    between two cells, never closer than 0.5."""
    cells = [(9, 9, 9)] + [A, B] * (window // 2)
    distances = [0.4] + [0.5, 0.6] * (window // 2)
    return cells, distances


def test_a_limit_cycle_is_flagged():
    cells, distances = cycling()
    assert detect_limit_cycle(cells, distances)


def test_a_limit_cycle_needs_more_pushes_than_the_window():
    cells, distances = cycling()
    assert len(cells) == LIMIT_CYCLE_WINDOW + 1
    assert not detect_limit_cycle(cells[1:], distances[1:])  # exactly the window: too few
    assert not detect_limit_cycle(cells[:5], distances[:5])


def test_revisits_are_counted_inside_the_window_only():
    window, revisits = 8, 4
    # A visited 4 times in the last 8 pushes: a cycle.
    inside = [C] * 3 + [A, B, A, B, A, C, A, C]
    assert detect_limit_cycle(inside, [0.1] * len(inside), window, revisits, 0.01)
    # A visited 3 times in the window (its 4th visit is just before it): none.
    edge = [C] * 2 + [A] + [A, B, A, B, C, C, A, C]
    assert not detect_limit_cycle(edge, [0.1] * len(edge), window, revisits, 0.01)


def test_progress_within_the_window_is_not_a_limit_cycle():
    cells, distances = cycling()
    # The best distance in the window beats the best before it by exactly
    # `progress` (the same float expression on both sides): not stuck.
    improved = distances[:-1] + [0.4 - 0.25]
    assert not detect_limit_cycle(cells, improved, progress=0.25)
    # By a hair less than `progress`: still stuck.
    assert detect_limit_cycle(cells, distances[:-1] + [0.4 - 0.25 + 1e-9], progress=0.25)
    # Steady progress everywhere: never a cycle, however often a cell repeats.
    falling = list(np.linspace(1.0, 0.0, len(cells)))
    assert not detect_limit_cycle(cells, falling)
    assert LIMIT_CYCLE_REVISITS <= LIMIT_CYCLE_WINDOW // 2  # the alternation revisits enough


def chattering(run: int = CHATTER_RUN):
    directions = np.array([[1.0, 0.0], [-1.0, 0.0]] * run)[:run]
    points = np.full((run, 2), 0.3) + 0.001 * np.arange(run)[:, None]
    positions = np.full((run, 2), 0.25)
    return directions, points, positions


def test_alternating_pushes_about_a_point_are_chatter():
    assert detect_chatter(*chattering())


def test_chatter_needs_a_whole_run():
    u, p, q = chattering()
    assert not detect_chatter(u[1:], p[1:], q[1:])
    # Longer histories are judged on their last `run` pushes.
    calm = np.array([[0.0, 1.0]] * 10)
    assert detect_chatter(
        np.vstack([calm, u]),
        np.vstack([p[:1].repeat(10, 0), p]),
        np.vstack([q[:1].repeat(10, 0), q]),
    )
    assert not detect_chatter(
        np.vstack([u, calm[:1]]), np.vstack([p, p[:1]]), np.vstack([q, q[:1]])
    )


@pytest.mark.parametrize(
    "turn_deg, chatter",
    [(180.0, True), (130.0, True), (110.0, False), (90.0, False)],
)
def test_chatter_needs_sharp_turns(turn_deg, chatter):
    _, p, q = chattering()
    angles = np.radians(turn_deg) * (np.arange(CHATTER_RUN) % 2)
    u = 3.0 * np.stack([np.cos(angles), np.sin(angles)], 1)  # lengths do not matter
    assert detect_chatter(u, p, q) is chatter


def test_chatter_needs_the_pushes_to_stay_in_one_place():
    u, p, q = chattering()
    spread = p.copy()
    spread[-1] += [CHATTER_RADIUS * 1.5, 0.0]  # one contact far from the others' mean
    assert not detect_chatter(u, spread, q)
    moving = q + np.linspace(0.0, 1.2 * CHATTER_RADIUS, CHATTER_RUN)[:, None] * [1.0, 0.0]
    assert not detect_chatter(u, p, moving)
    creeping = q + np.linspace(0.0, 0.8 * CHATTER_RADIUS, CHATTER_RUN)[:, None] * [1.0, 0.0]
    assert detect_chatter(u, p, creeping)
