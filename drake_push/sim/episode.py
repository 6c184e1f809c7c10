"""One pushing episode: a pure function of (scenario, controller, seed,
settings) to a result, and sweeps of episodes in worker processes.

The run ends when, between two pushes, the part's *true* pose is within the
scenario's tolerance of the goal (success); or the budget of pushes or
simulated time is spent; or a stuck state is detected (a limit cycle, see
:mod:`drake_push.control.monitor`); or the planner found no path at all.
The controllers see only the sensor's noisy estimate.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context

import numpy as np
from pydrake.geometry import Meshcat, Rgba
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import EventStatus

from drake_push.angles import align_angle, angle_difference
from drake_push.control.context import RuleLibrary
from drake_push.control.monitor import (
    LIMIT_CYCLE_PROGRESS,
    LIMIT_CYCLE_WINDOW,
    TRAP_RUN,
    detect_chatter,
    detect_limit_cycle,
    detect_trap_run,
    stuck_kind,
)
from drake_push.control.rollout import pose_error
from drake_push.files import write_text_atomically
from drake_push.scenario import Scenario, load_scenario
from drake_push.sim.diagram import PushingDiagram, make_diagram
from drake_push.sim.transit import Skip, TransitShortcut
from drake_push.streams import Stream, stream_rng

#: The true pose is recorded this often (s of simulated time).
TRAJECTORY_PERIOD = 0.05


@dataclass
class EpisodeResult:
    """What an episode did. ``to_dict`` gives the JSON written by
    ``drake-push run --json``."""

    scenario: str
    controller: str
    seed: int
    success: bool
    stop_reason: str
    final_pose: list[float]
    final_error: dict[str, float]
    pushes: int
    sim_time_s: float
    wall_time_s: float
    build_time_s: float
    replans: int
    limit_cycle: bool
    chatter: bool
    chatter_pushes: int
    trajectory: list[list[float]]
    #: The first plan (from the start): feasible, message, path, grid.
    plan: dict
    #: The path being followed when the run ended (after any re-plans).
    final_plan: list[list[float]] = field(default_factory=list)
    contexts_met: dict[str, int] = field(default_factory=dict)
    blocked_pushes: int = 0
    lifted_pushes: int = 0
    support_feet: list[list[float]] | None = None
    support_changes: list[list[int]] = field(default_factory=list)
    #: Largest tilt of the part off the table plane seen (degrees, sampled
    #: with the trajectory): a pushed part should slide, not tip.
    max_tilt_deg: float = 0.0
    real_time_factor: float = 0.0
    #: Local context (``controller="context"``): rules known at the start,
    #: learnt in the run (with their trials and wall time), and pushes per
    #: rule used.
    context_rules: dict = field(default_factory=dict)
    #: Trap states met (no push made progress over the limit-cycle window),
    #: and escaped (the part then got closer to the goal than it had been).
    traps_met: int = 0
    traps_escaped: int = 0
    #: Pushes chosen where the context rule predicted no push makes progress.
    predicted_traps: int = 0
    #: Limit cycles met (the run re-plans around them, up to ``run.max_traps``
    #: stuck states in all), and every stuck state: its push, kind, the best
    #: distance to the goal before it, and the cells re-planned around.
    limit_cycles: int = 0
    stuck: list[dict] = field(default_factory=list)
    #: Simulated time of the pusher's moves that were made at once rather
    #: than integrated (``run.skip_transit``), and how many such skips.
    skipped_time_s: float = 0.0
    skips: int = 0
    #: Simulated time per push (s): integrated time over pushes made.
    sim_time_per_push_s: float = 0.0
    #: The rule library at the end (not in the JSON; ``--rules`` saves it).
    rule_library: RuleLibrary | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        data = dict(self.__dict__)
        data.pop("rule_library")
        return _plain(data)


def _plain(value):
    """``value`` with numpy scalars and arrays turned into JSON types."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> Rgba:
    return Rgba(r, g, b, a)


def draw_scene(handles: PushingDiagram, path: np.ndarray | None = None) -> None:
    """Draws the planned path (the part's frame origin, lifted 1 mm), the goal
    footprint and a camera looking down at the table, under ``drake_push/``."""
    meshcat = handles.meshcat
    if meshcat is None:
        return
    scenario = handles.scenario
    z = handles.world.part_z + scenario.object.height + 0.002
    if path is not None and len(path) > 1:
        points = np.vstack([path[:, 0], path[:, 1], np.full(len(path), z)])
        meshcat.SetLine("drake_push/path", points, 3.0, _rgba(0.1, 0.6, 0.2))
    goal = scenario.part.placed(scenario.goal)
    loop = np.vstack([goal, goal[:1]])
    meshcat.SetLine(
        "drake_push/goal",
        np.vstack([loop[:, 0], loop[:, 1], np.full(len(loop), 0.001)]),
        3.0,
        _rgba(0.8, 0.1, 0.1),
    )
    xmin, ymin, xmax, ymax = scenario.bounds
    centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0])
    span = max(xmax - xmin, ymax - ymin)
    meshcat.SetCameraPose(centre + [0.0, -0.75 * span, 0.9 * span], centre)
    # Meshcat's own floor grid and axes only clutter a table-top scene.
    meshcat.SetProperty("/Grid", "visible", False)
    meshcat.SetProperty("/Axes", "visible", False)


#: Colour of the skipped stretches of the pusher's path in a playback.
SKIP_COLOUR = (0.85, 0.1, 0.75, 1.0)  # magenta: apart from the rod, the path and the goal


def draw_skip(meshcat: Meshcat | None, skip: Skip, previous: Skip | None, recording: bool) -> None:
    """Draws a skipped stretch of the pusher's path (its tip's centre) under
    ``drake_push/transit/``: shown from its skip until the next one, in the
    live view and, when ``recording``, in the playback."""
    if meshcat is None or len(skip.path) < 2:
        return
    points = np.asarray(skip.path, dtype=np.float64).T
    path = f"drake_push/transit/{skip.push}"
    meshcat.SetLine(path, points, 2.0, _rgba(*SKIP_COLOUR))
    if recording:
        meshcat.SetProperty(path, "visible", False, time_in_recording=0.0)
        meshcat.SetProperty(path, "visible", True, time_in_recording=skip.time)
    if previous is not None:
        before = f"drake_push/transit/{previous.push}"
        if recording:
            meshcat.SetProperty(before, "visible", False, time_in_recording=skip.time)
        else:
            meshcat.SetProperty(before, "visible", False)


def run_episode(
    scenario: Scenario,
    controller: str | None = None,
    seed: int | None = None,
    *,
    meshcat: Meshcat | None = None,
    html: str | os.PathLike | None = None,
    progress: Callable[[str], None] | None = None,
    max_pushes: int | None = None,
    max_sim_time: float | None = None,
    handles: PushingDiagram | None = None,
    library: RuleLibrary | None = None,
) -> EpisodeResult:
    """Builds the diagram (unless ``handles`` is given) and runs one episode.

    Args:
        scenario: the task.
        controller: ``handcoded``, ``geometric``, ``learned`` or
            ``context`` (the local-context switching controller; default
            ``learned``, or ``handles``' own).
        seed: the episode's seed: support feet, sensing and push noise
            (default 0, or ``handles``' own).
        meshcat: draw into it; with ``html`` the run is recorded.
        html: write a self-contained Meshcat playback here (needs a Meshcat;
            one is made if ``meshcat`` is None).
        progress: called with a line of text every few pushes.
        max_pushes, max_sim_time: the budget (default: the scenario's ``run``).
        handles: a diagram already built by :func:`make_diagram` for this
            scenario (its controller, seed and Meshcat are used).
        library: context rules known at the start (``controller="context"``);
            the result's ``rule_library`` holds them and those learnt.

    Raises:
        ValueError: ``handles`` were built for another scenario, controller
            or seed than the ones given.

    The trajectory's angles are unwrapped (continuous over the run, starting
    from the scenario's start angle); ``final_pose``'s angle is wrapped to
    (-pi, pi].
    """
    wall_start = time.perf_counter()
    if handles is not None:
        given = {"controller": controller, "seed": seed}
        built = {"controller": handles.controller, "seed": handles.seed}
        for name, value in given.items():
            if value is not None and value != built[name]:
                raise ValueError(
                    f"run_episode: {name}={value!r}, but the handles were built with "
                    f"{name}={built[name]!r}; build them again with make_diagram"
                )
        if handles.scenario is not scenario:
            raise ValueError("run_episode: the handles were built for another scenario")
        controller, seed = handles.controller, handles.seed
        meshcat = handles.meshcat if meshcat is None else meshcat
        if html is not None and handles.visualizer is None:
            raise ValueError("run_episode: html needs handles built with a Meshcat")
    else:
        controller = "learned" if controller is None else controller
        seed = 0 if seed is None else int(seed)
        if html is not None and meshcat is None:
            meshcat = Meshcat()
        handles = make_diagram(scenario, meshcat, controller=controller, seed=seed, library=library)
    build_time = time.perf_counter() - wall_start
    if handles.learner is not None:
        handles.learner.progress = progress  # learning a rule takes seconds: say so
    max_pushes = scenario.run.max_pushes if max_pushes is None else int(max_pushes)
    max_sim_time = scenario.run.max_sim_time if max_sim_time is None else float(max_sim_time)
    plan = handles.plan
    plan_summary = {
        "feasible": plan.feasible,
        "message": plan.message,
        "path": plan.path.tolist(),
        "grid": {"cell_size": plan.cell_size, "theta_slices": plan.theta_slices},
    }
    feet = handles.world.feet
    base = dict(
        scenario=scenario.name,
        controller=controller,
        seed=int(seed),
        plan=plan_summary,
        support_feet=None if feet is None else feet.points.tolist(),
        build_time_s=build_time,
    )
    if not plan.feasible:
        if meshcat is not None:
            draw_scene(handles)
            if html is not None:
                # No motion to record: the playback shows the scene as it is.
                handles.diagram.ForcedPublish(handles.create_context())
                write_text_atomically(html, meshcat.StaticHtml())
        error = pose_error(scenario.start, scenario.goal)
        return EpisodeResult(
            **base, success=False, stop_reason="no_path", final_pose=scenario.start.tolist(),
            final_error={"position": error[0], "angle": error[1]}, pushes=0, sim_time_s=0.0,
            wall_time_s=time.perf_counter() - wall_start, replans=0, limit_cycle=False,
            chatter=False, chatter_pushes=0, trajectory=[[0.0, *scenario.start.tolist()]],
        )  # fmt: skip

    diagram = handles.diagram
    context = handles.create_context()
    simulator = Simulator(diagram, context)
    sensor = handles.context_sensor
    executor = handles.push_executor
    planner_system = handles.planner_system
    sensor_context = sensor.GetMyContextFromRoot(context)
    executor_context = executor.GetMyContextFromRoot(context)
    planner_context = planner_system.GetMyContextFromRoot(context)
    active = handles.planner.active
    grid = active.grid
    tolerance = scenario.tolerance

    trajectory: list[list[float]] = []
    cells: list[tuple[int, int, int]] = []
    distances: list[float] = []
    positions: list[np.ndarray] = []
    # How far each push moved the part (m, rotation weighted as the planner's
    # metric): a push that turns the part in place still makes headway.
    moves: list[float] = []
    configs: list[np.ndarray] = [np.array(scenario.start, dtype=np.float64)]
    weight = handles.planner.rotation_weight
    status = {"reason": "", "pushes": 0, "limit_cycle": False, "chatter": 0}
    status["max_tilt"] = 0.0
    status["next_sample"] = 0.0
    status.update(window_start=0, stuck=[], traps=0)
    max_traps = scenario.run.max_traps
    resample_every = scenario.physics.resample_supports_every if feet is not None else 0
    last_report = [time.perf_counter()]
    shortcut = (
        TransitShortcut(handles, executor.sensing_margin) if scenario.run.skip_transit else None
    )
    skips: list[Skip] = []

    def monitor(root_context) -> EventStatus:
        t = root_context.get_time()
        state = executor.executor_state(executor_context)
        sample = t >= status["next_sample"] - 1e-9
        if not sample and state.pushes == status["pushes"]:
            return skip_check(root_context)  # nothing to record or decide at this step
        pose = sensor.true_pose(sensor_context)
        if sample:
            status["next_sample"] = (
                math.floor(t / TRAJECTORY_PERIOD + 1e-6) + 1
            ) * TRAJECTORY_PERIOD
            previous = trajectory[-1][3] if trajectory else float(scenario.start[2])
            theta = float(align_angle(pose, previous)[2])
            trajectory.append([t, float(pose[0]), float(pose[1]), theta])
            status["max_tilt"] = max(status["max_tilt"], sensor.tilt(sensor_context))
        if state.pushes != status["pushes"]:
            status["pushes"] = state.pushes
            distance, angle = pose_error(pose, scenario.goal)
            if distance <= tolerance.position and angle <= tolerance.angle:
                status["reason"] = "success"
                return EventStatus.ReachedTermination(diagram, "goal reached")
            cell = grid.cell_of(pose)
            cells.append(tuple(int(c) for c in cell) if cell is not None else (-1, -1, -1))
            distances.append(active.distance_to_goal(pose) if cell is not None else math.inf)
            positions.append(pose[:2].copy())
            previous = configs[-1]
            turn = abs(float(angle_difference(pose[2], previous[2])))
            moves.append(float(np.linalg.norm(pose[:2] - previous[:2])) + weight * turn)
            configs.append(pose.copy())
            log = state.log[: state.pushes]
            if detect_chatter(
                np.array([r.direction for r in log]),
                np.array([r.contact_point for r in log]),
                np.array(positions),
            ):
                status["chatter"] += 1
            since = status["window_start"]
            recent = len(cells) - since
            kind, span = None, 0
            if recent > LIMIT_CYCLE_WINDOW and detect_limit_cycle(cells[since:], distances[since:]):
                span = LIMIT_CYCLE_WINDOW
            elif recent >= TRAP_RUN:
                span = TRAP_RUN
            if span:
                window = log[-span:]
                blocked = [r.blocked for r in window]
                predicted = [r.predicted_trap for r in window]
                if span == LIMIT_CYCLE_WINDOW:
                    kind = stuck_kind(blocked, predicted, moves[-span:])
                elif detect_trap_run(blocked, predicted, moves[-span:]):
                    kind = "trap"
            if kind is not None:
                trap = kind == "trap"
                status["stuck"].append({
                    "push": int(state.pushes), "kind": "trap" if trap else "limit_cycle",
                    "best_distance": float(np.min(distances)),
                    "cells": sorted(set(cells[-span:])),
                })  # fmt: skip
                if trap:
                    status["traps"] += 1
                else:
                    status["limit_cycle"] = True
                if len(status["stuck"]) > max_traps:
                    status["reason"] = "trapped" if trap else "limit_cycle"
                    return EventStatus.ReachedTermination(diagram, "stuck: " + status["reason"])
                # Recover: the runner re-plans around the cells gone round in.
                status["window_start"] = len(cells)
                status["recover"] = True
                return EventStatus.ReachedTermination(diagram, "re-plan around a stuck region")
            if state.pushes >= max_pushes:
                status["reason"] = "max_pushes"
                return EventStatus.ReachedTermination(diagram, "push budget spent")
            if resample_every and state.pushes % resample_every == 0:
                # Stop so the runner can move the feet (a context change
                # that no system may make), then carry on.
                status["resample"] = True
                return EventStatus.ReachedTermination(diagram, "re-sample the supports")
            now = time.perf_counter()
            if progress is not None and now - last_report[0] > 2.0:
                last_report[0] = now
                progress(
                    f"push {state.pushes}, t = {t:.1f} s, {distance * 100:.1f} cm and "
                    f"{math.degrees(angle):.0f} deg from the goal"
                )
        return skip_check(root_context)

    def skip_check(root_context) -> EventStatus:
        if shortcut is not None:
            window = shortcut.check(root_context)
            if window is not None:
                status["skip"] = window  # the runner moves the pusher on
                return EventStatus.ReachedTermination(diagram, "skip the pusher's idle move")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    visualizer = handles.visualizer
    if meshcat is not None:
        draw_scene(handles, plan.path)
    if visualizer is not None and html is not None:
        visualizer.StartRecording(False)
    sim_start = time.perf_counter()
    simulator.Initialize()
    support_changes: list[list[int]] = []
    active_feet = 0
    while True:
        simulator.AdvanceTo(max_sim_time)
        if context.get_time() >= max_sim_time:
            break
        window = status.pop("skip", None)
        if window is not None:
            start, until = window
            if start > context.get_time():
                # Simulated up to where the way becomes clear (the pusher
                # lifting off the part's side, say); nothing else can end
                # the run before then but the time budget.
                simulator.AdvanceTo(min(start, max_sim_time))
            skip = shortcut.skip_now(context, until) if not status["reason"] else None
            if skip is not None:
                skips.append(skip)
                recording = visualizer is not None and html is not None
                draw_skip(meshcat, skip, skips[-2] if len(skips) > 1 else None, recording)
            continue
        if status.pop("recover", False):
            planner_system.avoid(planner_context, status["stuck"][-1]["cells"])
            continue
        if not status.pop("resample", False):
            break
        rng = stream_rng(int(seed), Stream.SUPPORT_CHANGE, len(support_changes))
        new = (active_feet + int(rng.integers(1, len(handles.world.feet_sets)))) % len(
            handles.world.feet_sets
        )
        handles.world.set_active_feet(context, new, active_feet)
        active_feet = new
        support_changes.append([int(status["pushes"]), new])
    sim_wall = time.perf_counter() - sim_start
    if not status["reason"]:
        status["reason"] = "max_sim_time"
    t_end = context.get_time()
    pose = sensor.true_pose(sensor_context)
    previous = trajectory[-1][3] if trajectory else float(scenario.start[2])
    if trajectory and trajectory[-1][0] >= t_end - 1e-12 and len(trajectory) > 1:
        previous = trajectory[-2][3]
    last_theta = float(align_angle(pose, previous)[2])
    if trajectory and trajectory[-1][0] >= t_end - 1e-12:
        trajectory.pop()  # sampled at the very end already: keep one row
    trajectory.append([t_end, float(pose[0]), float(pose[1]), last_theta])
    state = executor.executor_state(executor_context)
    plan_state = planner_system.plan_state(planner_context)
    if visualizer is not None and html is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    if meshcat is not None:
        draw_scene(handles, plan_state.path)
    if html is not None:
        write_text_atomically(html, meshcat.StaticHtml())
    contexts: dict[str, int] = {}
    for record in state.log[: state.pushes]:  # the pushes made (not one commanded as it ended)
        contexts[str(record.context)] = contexts.get(str(record.context), 0) + 1
    error = pose_error(pose, scenario.goal)
    switching = handles.switching_controller
    final_library, context_rules = None, {}
    if switching.context_controller is not None:
        initial = switching.initial_library
        final_library = switching.library(switching.GetMyContextFromRoot(context))
        learnt = [r for r in final_library.rules if r.key not in initial]
        used: dict[str, int] = {}
        for record in state.log[: state.pushes]:
            used[record.rule] = used.get(record.rule, 0) + 1
        context_rules = {
            "known_at_start": len(initial),
            "learnt": len(learnt),
            "learning_time_s": sum(r.learn_time_s for r in learnt),
            "trials": sum(r.trials for r in learnt),
            "learnt_rules": [str(r.key) for r in learnt],
            "pushes_per_rule": used,
        }
    return EpisodeResult(
        **base,
        context_rules=context_rules,
        rule_library=final_library,
        predicted_traps=sum(r.predicted_trap for r in state.log[: state.pushes]),
        traps_met=int(status["traps"]),
        limit_cycles=sum(s["kind"] == "limit_cycle" for s in status["stuck"]),
        stuck=status["stuck"],
        traps_escaped=sum(
            s["kind"] == "trap"
            and (
                status["reason"] == "success"
                or min(distances[s["push"] :], default=math.inf)
                < s["best_distance"] - LIMIT_CYCLE_PROGRESS
            )
            for s in status["stuck"]
        ),  # fmt: skip
        success=status["reason"] == "success",
        stop_reason=status["reason"],
        final_pose=[float(v) for v in pose],
        final_error={"position": error[0], "angle": error[1]},
        pushes=int(state.pushes),
        sim_time_s=float(t_end),
        wall_time_s=time.perf_counter() - wall_start,
        replans=int(plan_state.replans),
        limit_cycle=bool(status["limit_cycle"]),
        chatter=status["chatter"] > 0,
        chatter_pushes=int(status["chatter"]),
        trajectory=trajectory,
        contexts_met=contexts,
        final_plan=plan_state.path.tolist(),
        blocked_pushes=sum(r.blocked for r in state.log[: state.pushes]),
        lifted_pushes=sum(r.lifted for r in state.log[: state.pushes]),
        real_time_factor=float(t_end / sim_wall) if sim_wall > 0 else 0.0,
        support_changes=support_changes,
        max_tilt_deg=math.degrees(status["max_tilt"]),
        skipped_time_s=float(sum(s.skipped_s for s in skips)),
        skips=len(skips),
        sim_time_per_push_s=float(t_end / state.pushes) if state.pushes else 0.0,
    )


def _episode_job(job: tuple[str, str, int, dict]) -> dict:
    path, controller, seed, options = job
    result = run_episode(load_scenario(path), controller, seed, **options)
    return result.to_dict()


def run_episodes(
    jobs: Sequence[tuple[str | os.PathLike, str, int]],
    workers: int | None = None,
    keep_trajectory: bool = False,
    **options,
) -> list[dict]:
    """Runs ``(scenario_path, controller, seed)`` episodes in worker processes.

    Diagrams do not pickle, so each worker builds its own; and a Drake abort
    in one worker cannot take the sweep down: when a worker dies, the jobs it
    left unfinished are re-run one per fresh process, and only the job that
    dies alone gets ``{"error": ...}``. Results come back in the jobs' order,
    as :meth:`EpisodeResult.to_dict` dicts. Must be called from a module
    guarded by ``if __name__ == "__main__"`` (worker processes are spawned).
    """
    payload = [(str(p), c, int(s), options) for p, c, s in jobs]
    results: list[dict | None] = [None] * len(payload)
    workers = max(1, min(len(payload), workers or os.cpu_count() or 1))
    pending = list(range(len(payload)))
    while pending:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = {i: pool.submit(_episode_job, payload[i]) for i in pending}
            broken = []
            for i, future in futures.items():
                try:
                    results[i] = future.result()
                except BrokenProcessPool:
                    broken.append(i)
                except Exception as error:  # the episode itself raised
                    results[i] = _failed(payload[i], error)
        if broken and workers == 1:
            # One worker runs the jobs in order: the first broken one killed it.
            results[broken[0]] = _failed(payload[broken[0]], "the worker process died")
            broken = broken[1:]
        pending, workers = broken, 1
    out = []
    for result in results:
        assert result is not None
        if not keep_trajectory:
            result.pop("trajectory", None)
        out.append(result)
    return out


def _failed(job: tuple, error: object) -> dict:
    message = error if isinstance(error, str) else f"{type(error).__name__}: {error}"
    return {"scenario": job[0], "controller": job[1], "seed": job[2], "error": message}


__all__ = ["EpisodeResult", "draw_scene", "run_episode", "run_episodes"]
