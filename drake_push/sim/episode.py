"""One pushing episode: a pure function of (scenario, controller, seed,
settings) to a result, and sweeps of episodes in worker processes.

The run ends when, between two pushes, the part's *true* pose is within the
scenario's tolerance of the goal (success); or the budget of pushes or
simulated time is spent; or a stuck state is detected (a limit cycle, see
:mod:`drake_push.control.monitor`); or the planner found no path at all.
The controllers see only the sensor's noisy estimate.
"""

from __future__ import annotations

import dataclasses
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

from drake_push.angles import align_angle
from drake_push.control.context import RuleLibrary
from drake_push.control.monitor import EpisodeLog
from drake_push.control.rollout import pose_error
from drake_push.files import write_text_atomically
from drake_push.scenario import Scenario, load_scenario
from drake_push.sim.config import apply_simulator_config
from drake_push.sim.diagram import VISUALIZER_PREFIX, PushingDiagram, make_diagram
from drake_push.sim.transit import Skip, TransitShortcut
from drake_push.sim.world import planar_pose
from drake_push.sim.worlds import WorldLog, arriving_obstacles, describe, lands_on
from drake_push.streams import Stream, stream_rng
from drake_push.world_changes import (
    Applied,
    applied_at,
    due_changes,
    push_changes,
    timed_changes,
)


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
    #: Pushes cut short because the part tilted past ``run.tilt_guard``.
    tilt_stops: int = 0
    #: Simulated time per push (s): integrated time over pushes made.
    sim_time_per_push_s: float = 0.0
    #: Why the run ended, in words, when it went physically wrong
    #: (``left_table``, ``tipped``) or the simulation failed (with Drake's
    #: message); ``""`` otherwise.
    stop_message: str = ""
    #: How the controllers' pose was estimated (``estimation.method``:
    #: ``raw`` or ``filter``), and that pose beside the true one: rows
    #: ``[t, x, y, theta]`` at the trajectory's times (the last at the end).
    estimation: str = "raw"
    estimate_trajectory: list[list[float]] = field(default_factory=list)
    #: Position error (m) of that pose against the true one: at the end, and
    #: the median and mean over the trajectory's rows.
    estimate_error: dict[str, float] = field(default_factory=dict)
    #: A world that changes (``changes:``): ``made``, per change made,
    #: ``[time, pushes, description]`` (the simulated time and pushes over
    #: when it was made); ``deferred``, per change made late because its
    #: obstacle would have landed on the part or the pusher, ``[due time,
    #: made time, description]``; ``pending``, the changes due but never
    #: made (still in the way when the run ended); ``change_wall_s``, per
    #: change made, the wall time (s) of making it, the new world's first
    #: plan included (a timing field). Empty without changes.
    world_changes: dict = field(default_factory=dict)
    #: The rule library at the end (not in the JSON; ``--rules`` saves it).
    rule_library: RuleLibrary | None = field(default=None, repr=False)
    #: The episode monitor's log at the end: per push, the cell, the
    #: planner's distance to the goal and the move (not in the JSON).
    episode_log: EpisodeLog | None = field(default=None, repr=False)

    def to_dict(self) -> dict:
        data = dict(self.__dict__)
        data.pop("rule_library")
        data.pop("episode_log")
        return _plain(data)

    @classmethod
    def from_context(cls, handles: PushingDiagram, context, *, skips: Sequence[Skip] = (),
                     support_changes: Sequence[Sequence[int]] = (), build_time_s: float = 0.0,
                     wall_time_s: float = 0.0, real_time_factor: float = 0.0,
                     failure: str = "", pending_changes: Sequence[str] = (),
                     change_wall_s: Sequence[float] = ()) -> EpisodeResult:  # fmt: skip
        """What the episode simulated in ``context`` did, read from its
        systems' states: the episode monitor's log, the executor's pushes,
        the planner's path and the switching controller's rules. The
        arguments are what only the runner knows (``failure``: Drake's
        message when the simulation failed, which ends the episode as
        ``simulation_failed``)."""
        scenario = handles.scenario
        log = handles.episode_monitor.episode_log(
            handles.episode_monitor.GetMyContextFromRoot(context)
        )
        executor = handles.push_executor
        state = executor.executor_state(executor.GetMyContextFromRoot(context))
        planner = handles.planner_system
        plan_state = planner.plan_state(planner.GetMyContextFromRoot(context))
        sensor = handles.context_sensor
        pose = sensor.true_pose(sensor.GetMyContextFromRoot(context))
        t_end = context.get_time()
        trajectory = list(log.trajectory)
        previous = trajectory[-1][3] if trajectory else float(scenario.start[2])
        if trajectory and trajectory[-1][0] >= t_end - 1e-12:
            # Sampled at the very end already: keep one row, the final pose's.
            previous = trajectory[-2][3] if len(trajectory) > 1 else previous
            trajectory.pop()
        trajectory.append([t_end, float(pose[0]), float(pose[1]),
                           float(align_angle(pose, previous)[2])])  # fmt: skip
        estimates = _estimate_trajectory(handles, context, log, t_end)
        made = state.log[: state.pushes]  # the pushes made (not one commanded as it ended)
        contexts: dict[str, int] = {}
        for record in made:
            contexts[str(record.context)] = contexts.get(str(record.context), 0) + 1
        final_library, context_rules = _context_rules(handles, context, made)
        error = pose_error(pose, scenario.goal)
        reason = "simulation_failed" if failure else (log.reason or "max_sim_time")
        return cls(
            **_identity(handles, build_time_s),
            context_rules=context_rules,
            rule_library=final_library,
            episode_log=log,
            predicted_traps=sum(r.predicted_trap for r in made),
            traps_met=log.traps,
            limit_cycles=sum(s.kind == "limit_cycle" for s in log.stuck),
            stuck=[s.to_dict() for s in log.stuck],
            traps_escaped=sum(s.kind == "trap" and log.escaped(s) for s in log.stuck),
            success=reason == "success",
            stop_reason=reason,
            final_pose=[float(v) for v in pose],
            final_error={"position": error[0], "angle": error[1]},
            pushes=int(state.pushes),
            sim_time_s=float(t_end),
            wall_time_s=wall_time_s,
            replans=int(plan_state.replans),
            limit_cycle=log.limit_cycle,
            chatter=log.chatter > 0,
            chatter_pushes=int(log.chatter),
            trajectory=trajectory,
            contexts_met=contexts,
            final_plan=plan_state.path.tolist(),
            blocked_pushes=sum(r.blocked for r in made),
            lifted_pushes=sum(r.lifted for r in made),
            tilt_stops=sum(r.tilt_stopped for r in made),
            real_time_factor=float(real_time_factor),
            support_changes=[list(c) for c in support_changes],
            max_tilt_deg=math.degrees(log.max_tilt),
            skipped_time_s=float(sum(s.skipped_s for s in skips)),
            skips=len(skips),
            sim_time_per_push_s=float(t_end / state.pushes) if state.pushes else 0.0,
            stop_message=_stop_message(reason, failure, log),
            estimation=scenario.estimation.method,
            estimate_trajectory=estimates,
            estimate_error=_estimate_error(trajectory, estimates),
            world_changes=_world_changes(handles, context, pending_changes, change_wall_s),
        )


def _world_changes(handles: PushingDiagram, context, pending: Sequence[str],
                   wall_s: Sequence[float]) -> dict:  # fmt: skip
    """The result's ``world_changes`` (empty for a world that does not change)."""
    if not handles.scenario.changes:
        return {}
    schedule = handles.world_schedule
    log = schedule.world(schedule.GetMyContextFromRoot(context))
    return {
        "made": [list(c) for c in log.changes],
        "deferred": [list(d) for d in log.deferred],
        "pending": list(pending),
        "change_wall_s": [float(w) for w in wall_s],
    }


def _estimate_trajectory(handles: PushingDiagram, context, log: EpisodeLog,
                         t_end: float) -> list[list[float]]:  # fmt: skip
    """The monitor's estimate rows, the last replaced by the estimate at
    ``t_end`` (as the trajectory's last row is the final pose)."""
    estimator = handles.pose_estimator
    source = estimator if estimator is not None else handles.context_sensor
    port = source.estimated_pose_output
    estimate = port.Eval(source.GetMyContextFromRoot(context))
    rows = list(log.estimate_trajectory)
    if rows and rows[-1][0] >= t_end - 1e-12:
        rows.pop()
    rows.append([t_end, *map(float, estimate)])
    return rows


def errors_at_rest(trajectory: Sequence, estimates: Sequence) -> np.ndarray:
    """Position errors (m) of the estimate rows at the rows where the part
    rests: it moved under 0.1 mm since the row before and until the next
    (the estimate the controllers decide a push on). Both row lists are an
    :class:`EpisodeResult`'s ``trajectory`` and ``estimate_trajectory``
    (the same times)."""
    true = np.asarray(trajectory, dtype=np.float64)
    estimate = np.asarray(estimates, dtype=np.float64)
    step = np.linalg.norm(np.diff(true[:, 1:3], axis=0), axis=1) > 1e-4
    moving = np.r_[True, step] | np.r_[step, True]
    return np.hypot(*(estimate[~moving, 1:3] - true[~moving, 1:3]).T)


def _estimate_error(trajectory: Sequence, estimates: Sequence) -> dict[str, float]:
    """Position error of the estimate rows against the true rows at the
    same times (rows whose times differ are left out)."""
    true = {round(row[0], 9): row for row in trajectory}
    errors = [
        math.hypot(row[1] - true[t][1], row[2] - true[t][2])
        for row in estimates
        if (t := round(row[0], 9)) in true
    ]
    if not errors:
        return {}
    return {
        "final": float(errors[-1]),
        "median": float(np.median(errors)),
        "mean": float(np.mean(errors)),
    }


#: The stop reasons of a run gone physically wrong, in words.
PHYSICAL_STOPS = {
    "left_table": "the part left the table",
    "tipped": "the part tipped over",
}


def _stop_message(reason: str, failure: str, log: EpisodeLog) -> str:
    if reason == "simulation_failed":
        return f"the simulation failed: {failure}"
    if reason == "tipped":
        return f"{PHYSICAL_STOPS[reason]} ({math.degrees(log.max_tilt):.0f} degrees off the table plane)"
    return PHYSICAL_STOPS.get(reason, "")


def library_so_far(handles: PushingDiagram, context) -> RuleLibrary | None:
    """The rules known at the start and those learnt until now, or ``None``
    without a context controller. A rule the learner finished is in it even
    when the interrupt came before the controller's state took it: the
    library in ``context``, then the rules the controller and the learner
    kept as they were made (a rule learnt again replaces the old one)."""
    try:
        switching = handles.switching_controller
        if switching.context_controller is None:
            return None
    except Exception:  # noqa: BLE001 - no switching controller: no rules
        return None
    try:
        library = switching.library(switching.GetMyContextFromRoot(context))
    except Exception:  # noqa: BLE001 - a context left half-way: the lists still hold
        library = switching.initial_library
    learner = getattr(handles, "learner", None)
    for rule in [*switching.learnt_rules, *getattr(learner, "learnt", ())]:
        held = library.find_control(rule.key)
        # The library's own is newer (refined by pushes) unless this one
        # was learnt again after it.
        if held is None or held.relearnt < rule.relearnt:
            library = library.with_rule(rule)
    return library


def _context_rules(handles: PushingDiagram, context, made) -> tuple[RuleLibrary | None, dict]:
    """The rule library at the end, and what the result says of it."""
    switching = handles.switching_controller
    if switching.context_controller is None:
        return None, {}
    initial = switching.initial_library
    switching_context = switching.GetMyContextFromRoot(context)
    final_library = switching.library(switching_context)
    learnt = [r for r in final_library.rules if r.key not in initial]
    log = switching.learning_log(switching_context)  # every rule learnt here, new or again
    used: dict[str, int] = {}
    for record in made:
        used[record.rule] = used.get(record.rule, 0) + 1
    return final_library, {
        "known_at_start": len(initial),
        "learnt": len(learnt),
        "relearnt": len(log.relearnt),
        "learning_time_s": log.learn_time_s,
        "trials": log.trials,
        "learnt_rules": [str(r.key) for r in learnt],
        "relearnt_rules": [str(key) for key in log.relearnt],
        "pushes_per_rule": used,
        "refined_pushes": len(log.refinements),
        "prediction_errors": [list(entry) for entry in log.refinements],
        "prediction_checks": [list(check) for check in log.checks],
    }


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


def show_obstacles(handles: PushingDiagram, shown, hidden, time: float | None) -> None:
    """Shows the obstacles ``shown`` and hides ``hidden`` in Meshcat (every
    obstacle version has a visual, so that a recording holds them all: see
    :mod:`drake_push.sim.world`); with ``time``, from that moment of the
    recording on as well."""
    meshcat = handles.meshcat
    if meshcat is None or handles.visualizer is None:
        return
    for obstacles, visible in ((hidden, False), (shown, True)):
        for obstacle in obstacles:
            for name in handles.world.obstacle_visual_names(obstacle):
                path = f"/drake/{VISUALIZER_PREFIX}/{name}"
                meshcat.SetProperty(path, "visible", visible)
                if time is not None:
                    meshcat.SetProperty(path, "visible", visible, time_in_recording=time)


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

    The episode's rules (goal, stuck states, budget) live in the diagram's
    ``episode_monitor``; this runner only advances the simulator until that
    monitor names a stop reason, and makes the two changes no system may:
    it swaps the support feet's roles in the scene graph, and places the
    pusher at once over the idle moves it skips (``run.skip_transit``).

    The trajectory's angles are unwrapped (continuous over the run, starting
    from the scenario's start angle); ``final_pose``'s angle is wrapped to
    (-pi, pi].
    """
    wall_start = time.perf_counter()
    if handles is not None:
        _check_handles(handles, scenario, controller, seed, html)
        meshcat = handles.meshcat if meshcat is None else meshcat
        return _run(scenario, handles, meshcat, html, progress, max_pushes, max_sim_time,
                    wall_start, time.perf_counter() - wall_start)  # fmt: skip
    controller = "learned" if controller is None else controller
    seed = 0 if seed is None else int(seed)
    if html is not None and meshcat is None:
        meshcat = Meshcat()
    handles = make_diagram(scenario, meshcat, controller=controller, seed=seed, library=library)
    build_time = time.perf_counter() - wall_start
    try:
        return _run(scenario, handles, meshcat, html, progress, max_pushes, max_sim_time,
                    wall_start, build_time)  # fmt: skip
    finally:
        # Nobody else holds these handles; pydrake would keep their systems
        # (and all they hold) alive for the rest of the process.
        handles.release()


def _run(scenario: Scenario, handles: PushingDiagram, meshcat: Meshcat | None, html, progress,
         max_pushes, max_sim_time, wall_start: float, build_time: float) -> EpisodeResult:  # fmt: skip
    """:func:`run_episode` on built handles."""
    if handles.learner is not None:
        handles.learner.progress = progress  # learning a rule takes seconds: say so
    max_sim_time = scenario.run.max_sim_time if max_sim_time is None else float(max_sim_time)
    if not handles.plan.feasible:
        return _no_path(handles, meshcat, html, wall_start, build_time)

    context = handles.create_context()
    if max_pushes is not None:
        monitor = handles.episode_monitor
        monitor.set_max_pushes(monitor.GetMyMutableContextFromRoot(context), int(max_pushes))
    simulator = Simulator(handles.diagram, context)
    apply_simulator_config(simulator, scenario)
    runner = _Runner(handles, context, progress)
    simulator.set_monitor(runner.monitor)
    recording = handles.visualizer is not None and html is not None
    if meshcat is not None:
        draw_scene(handles, handles.plan.path)
    if recording:
        handles.visualizer.StartRecording(False)
    sim_start = time.perf_counter()
    failure = ""
    try:
        _simulate(simulator, context, runner, max_sim_time, meshcat, recording)
    except RuntimeError as error:
        # Drake gave up (a solver that did not converge, say): the episode
        # ends here, with what it did so far and Drake's message, rather
        # than taking the caller (and the rest of a sweep) down.
        failure = " ".join(str(error).split()) or type(error).__name__
        if progress is not None:
            progress(f"the simulation failed at t = {context.get_time():.3f} s: {failure}")
    except KeyboardInterrupt as interrupt:  # SIGINT, or the CLI's SIGTERM (a subclass)
        # The rules learnt so far cost the most to make again: the caller
        # (drake-push run) stores them before it ends.
        interrupt.rule_library = library_so_far(handles, context)
        raise
    sim_wall = time.perf_counter() - sim_start
    # The planner's worker has nothing more to do for this run (a later run
    # on these handles searches what it needs itself).
    handles.planner_system.close()
    if recording:
        handles.visualizer.StopRecording()
        handles.visualizer.PublishRecording()
    result = EpisodeResult.from_context(
        handles, context, skips=runner.skips, support_changes=runner.support_changes,
        pending_changes=runner.pending_changes(), change_wall_s=runner.change_wall_s,
        build_time_s=build_time, wall_time_s=time.perf_counter() - wall_start,
        real_time_factor=context.get_time() / sim_wall if sim_wall > 0 else 0.0,
        failure=failure,
    )  # fmt: skip
    if meshcat is not None:
        draw_scene(handles, np.array(result.final_plan))
    if html is not None:
        write_text_atomically(html, meshcat.StaticHtml())
    return result


def _simulate(simulator: Simulator, context, runner: _Runner, max_sim_time: float,
              meshcat: Meshcat | None, recording: bool) -> None:  # fmt: skip
    """Advances ``simulator`` until the episode monitor names a stop reason
    or the time budget is spent, making the runner's skips, world changes
    and support changes on the way."""
    simulator.Initialize()
    runner.show_first_world(recording)
    while True:
        simulator.AdvanceTo(max_sim_time)
        if context.get_time() >= max_sim_time:
            break
        if runner.skip is not None:
            start, until = runner.skip
            runner.skip = None
            if start > context.get_time():
                # Simulated up to where the way becomes clear (the pusher
                # lifting off the part's side, say); nothing else can end
                # the run before then but the time budget.
                simulator.AdvanceTo(min(start, max_sim_time))
            if not runner.log().reason:
                runner.skip_now(until, meshcat, recording)
            continue
        if runner.change_due:
            runner.change_world(recording)
            continue
        if not runner.resample_due:
            break
        runner.resample()


class _Runner:
    """The simulator monitor of an episode, and the runner's three jobs.

    At the end of every step it reads the ``episode_monitor``'s log: a stop
    reason ends the run; a push after which the support feet are due to be
    re-sampled stops it so that :meth:`resample` can swap their roles; a
    scheduled change of the obstacles that is due (and clear of the part
    and the pusher) stops it so that :meth:`change_world` can make it; an
    idle pusher move the shortcut may skip stops it so that
    :meth:`skip_now` can place the pusher.
    """

    def __init__(self, handles: PushingDiagram, context, progress):
        self.handles = handles
        self.context = context
        self.progress = progress
        scenario = handles.scenario
        self.episode_monitor = handles.episode_monitor
        self.monitor_context = self.episode_monitor.GetMyContextFromRoot(context)
        self.resample_every = (
            scenario.physics.resample_supports_every if handles.world.feet is not None else 0
        )
        self.shortcut = (
            TransitShortcut(handles, handles.push_executor.sensing_margin)
            if scenario.run.skip_transit
            else None
        )
        self.pushes = 0
        self.resample_due = False
        self.skip: tuple[float, float] | None = None
        self.skips: list[Skip] = []
        self.active_feet = 0
        self.support_changes: list[list[int]] = []
        self.last_report = time.perf_counter()
        self.worlds = handles.worlds if scenario.changes else None
        self.change_due = False
        self.waiting_since: dict[str, float] = {}  # per queue that waits, since when
        self.change_wall_s: list[float] = []  # per change made, the runner's wall time
        if self.worlds is not None:
            self.schedule = handles.world_schedule
            self.schedule_context = self.schedule.GetMyMutableContextFromRoot(context)
            self.executor = handles.push_executor
            self.executor_context = self.executor.GetMyContextFromRoot(context)

    def log(self) -> EpisodeLog:
        return self.episode_monitor.episode_log(self.monitor_context)

    def monitor(self, root_context) -> EventStatus:
        diagram = self.handles.diagram
        log = self.log()
        if log.reason:
            return EventStatus.ReachedTermination(diagram, log.reason)
        if log.pushes != self.pushes:
            self.pushes = log.pushes
            if log.recovered:
                return EventStatus.Succeeded()  # the planner re-plans around it now
            if self.resample_every and log.pushes % self.resample_every == 0:
                self.resample_due = True
                return EventStatus.ReachedTermination(diagram, "re-sample the supports")
            self.report(root_context.get_time(), log)
        if self.worlds is not None and self.world_change_ready(root_context):
            self.change_due = True
            return EventStatus.ReachedTermination(diagram, "change the world")
        if self.shortcut is not None:
            window = self.shortcut.check(root_context)
            if window is not None:
                self.skip = window
                return EventStatus.ReachedTermination(diagram, "skip the pusher's idle move")
        return EventStatus.Succeeded()

    def report(self, t: float, log: EpisodeLog) -> None:
        now = time.perf_counter()
        if self.progress is not None and now - self.last_report > 2.0:
            self.last_report = now
            distance, angle = log.error
            self.progress(
                f"push {log.pushes}, t = {t:.1f} s, {distance * 100:.1f} cm and "
                f"{math.degrees(angle):.0f} deg from the goal"
            )

    def skip_now(self, until: float, meshcat: Meshcat | None, recording: bool) -> None:
        skip = self.shortcut.skip_now(self.context, until)
        if skip is not None:
            self.skips.append(skip)
            draw_skip(meshcat, skip, self.skips[-2] if len(self.skips) > 1 else None, recording)

    def pushes_over(self, root_context) -> int:
        """Pushes over at this step: those the executor has counted, and
        the one under way once its time is up (the executor counts it, and
        reads the next command, at its next tick, after this stop)."""
        state = self.executor.executor_state(self.executor_context)
        over = root_context.get_time() >= state.end_time - 1e-9
        return state.pushes + (1 if state.busy and over else 0)

    def ready(self, root_context) -> tuple[Applied, tuple, tuple]:
        """The scheduled changes that can be made now.

        Each queue (``at``, ``after_pushes``) moves on to every change due
        in it, unless one of the obstacles those changes bring would land
        on the part or the pusher: then the whole queue waits until they
        would land clear (a door does not close on a part in the doorway).
        The queues change disjoint obstacles, so one may go on while the
        other waits.

        Returns:
            The schedule's position once the changes that can be made are,
            those changes (canonical order), and per queue that waits, its
            name and what is in the way (``"the part"``, ``"the pusher"``).
        """
        scenario, world = self.handles.scenario, self.handles.world
        position = self.schedule.world(self.schedule_context).applied
        target = applied_at(scenario, root_context.get_time(), self.pushes_over(root_context))
        if target == position:
            return position, (), ()
        plant = world.plant
        plant_context = plant.GetMyContextFromRoot(root_context)
        part_pose = planar_pose(plant.EvalBodyPoseInWorld(plant_context, world.part_body))
        pusher = plant.GetPositions(plant_context, world.pusher)
        made, waiting = (), ()
        queues = {"timed": timed_changes(scenario), "pushed": push_changes(scenario)}
        for queue, changes in queues.items():
            step = dataclasses.replace(position, **{queue: getattr(target, queue)})
            if step == position:
                continue
            blocker = lands_on(
                arriving_obstacles(scenario, position, step), scenario.part, part_pose,
                scenario.pusher.radius, pusher, scenario.physics.obstacle_height,
            )  # fmt: skip
            if blocker is None:
                made += changes[getattr(position, queue) : getattr(step, queue)]
                position = step
            else:
                waiting += ((queue, blocker),)
        return position, made, waiting

    def world_change_ready(self, root_context) -> bool:
        """Whether a scheduled change can be made now (:meth:`ready`); a
        queue that starts waiting is noted, and said."""
        _, made, waiting = self.ready(root_context)
        t = root_context.get_time()
        for queue, blocker in waiting:
            if queue not in self.waiting_since:
                self.waiting_since[queue] = t
                if self.progress is not None:
                    self.progress(f"t = {t:.2f} s: a change waits: its obstacle would land on {blocker}")
        return bool(made)

    def show_first_world(self, recording: bool) -> None:
        """In Meshcat, hides the obstacle versions not in the first world."""
        if self.worlds is None:
            return
        first = self.worlds.obstacles(0)
        hidden = [o for o, _, _ in self.handles.world.obstacle_geometry if o not in first]
        show_obstacles(self.handles, (), hidden, 0.0 if recording else None)

    def change_world(self, recording: bool = False) -> None:
        """Makes the scheduled changes that can be made now: the obstacles'
        roles in the scene graph, the new world's planner made ready from
        the estimate, the transit shortcut's obstacles, and the schedule's
        state (which every system reads on its ``world`` input, the planner
        re-planning at once)."""
        self.change_due = False
        started = time.perf_counter()
        context, handles = self.context, self.handles
        world = self.schedule.world(self.schedule_context)
        applied, made, _ = self.ready(context)
        if not made:
            return
        t, pushes = context.get_time(), self.pushes_over(context)
        index = self.worlds.index(applied)
        old, new = self.worlds.obstacles(world.index), self.worlds.obstacles(index)
        handles.world.set_obstacles(context, old, new)
        show_obstacles(handles, [o for o in new if o not in old], [o for o in old if o not in new],
                       t if recording else None)  # fmt: skip
        planner = handles.planner_system
        estimate = planner.estimated_pose_input.Eval(planner.GetMyContextFromRoot(context))
        self.worlds.prepare(index, estimate)
        if self.shortcut is not None:
            self.shortcut.set_obstacles([o.polygon for o in self.worlds.obstacles(index)])
        deferred = world.deferred
        for queue, trigger in (("timed", "at"), ("pushed", "after_pushes")):
            if queue in self.waiting_since and getattr(applied, queue) != getattr(world.applied, queue):
                words = describe([c for c in made if c.trigger == trigger])
                deferred += ((float(self.waiting_since.pop(queue)), float(t), words),)
        words = describe(made)
        self.schedule.set_world(self.schedule_context, WorldLog(
            index, applied, world.changes + ((float(t), int(pushes), words),), deferred,
        ))  # fmt: skip
        self.change_wall_s.append(time.perf_counter() - started)
        if self.progress is not None:
            self.progress(f"t = {t:.2f} s, after {pushes} pushes: {words}; re-planning")

    def pending_changes(self) -> list[str]:
        """The changes due but not made (waiting for the way to clear)
        when the run ended."""
        if self.worlds is None:
            return []
        world = self.schedule.world(self.schedule_context)
        t, pushes = self.context.get_time(), self.pushes_over(self.context)
        return [c.describe() for c in due_changes(self.handles.scenario, world.applied, t, pushes)]

    def resample(self) -> None:
        """Moves the part onto another of its feet sets (a context change
        that no system may make: proximity roles live in the scene graph)."""
        self.resample_due = False
        world = self.handles.world
        rng = stream_rng(int(self.handles.seed), Stream.SUPPORT_CHANGE, len(self.support_changes))
        sets = len(world.feet_sets)
        new = (self.active_feet + int(rng.integers(1, sets))) % sets
        world.set_active_feet(self.context, new, self.active_feet)
        self.active_feet = new
        self.support_changes.append([int(self.pushes), new])


def _check_handles(handles, scenario, controller, seed, html) -> None:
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
    if html is not None and handles.visualizer is None:
        raise ValueError("run_episode: html needs handles built with a Meshcat")


def _no_path(handles, meshcat, html, wall_start: float, build_time: float) -> EpisodeResult:
    scenario = handles.scenario
    if meshcat is not None:
        draw_scene(handles)
        if html is not None:
            # No motion to record: the playback shows the scene as it is.
            handles.diagram.ForcedPublish(handles.create_context())
            write_text_atomically(html, meshcat.StaticHtml())
    error = pose_error(scenario.start, scenario.goal)
    return EpisodeResult(
        **_identity(handles, build_time), success=False, stop_reason="no_path",
        final_pose=scenario.start.tolist(), final_error={"position": error[0], "angle": error[1]},
        pushes=0, sim_time_s=0.0, wall_time_s=time.perf_counter() - wall_start, replans=0,
        limit_cycle=False, chatter=False, chatter_pushes=0,
        trajectory=[[0.0, *scenario.start.tolist()]],
    )  # fmt: skip


def _identity(handles: PushingDiagram, build_time: float) -> dict:
    """The fields of a result that say which episode it is."""
    plan = handles.plan
    feet = handles.world.feet
    return dict(
        scenario=handles.scenario.name,
        controller=handles.controller,
        seed=int(handles.seed),
        plan={
            "feasible": plan.feasible,
            "message": plan.message,
            "path": plan.path.tolist(),
            "grid": {"cell_size": plan.cell_size, "theta_slices": plan.theta_slices},
        },
        support_feet=None if feet is None else feet.points.tolist(),
        build_time_s=build_time,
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
