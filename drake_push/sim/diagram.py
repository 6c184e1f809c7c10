"""One builder for the whole system: world, planner, context sensor,
switching controller and push executor in one ``Diagram``.

Data flow::

    plant --body_poses--> context_sensor --estimated_pose--> planner --segment--+
      |                      |  `--context-----------------------------------+  |
      |                      `--estimated_pose--> switching_controller <-----+--+
      |                      `--estimated_pose--> episode_monitor  |       ^
      |                               push_command      v              |
      |                       plant <--desired state-- push_executor   | avoid_cells
      |--body_poses (tilt guard)----------------------> |  | executor_state
      `--body_poses--------------------------------> episode_monitor --+--> planner

A ``world_schedule`` says which world the run is in (one, unless the
scenario schedules ``changes:``) on its ``world`` output, read by the
sensor, planner, executor, switching controller, monitor and estimator;
only the runner moves it, when it makes a change
(:mod:`drake_push.sim.worlds`).

With ``estimation.method: filter`` a ``pose_estimator`` sits between the
sensor's ``estimated_pose`` (its reading) and every reader of it, and gives
the ``context`` too; it reads the executor's state. With
``controller="context"`` the switching controller also reads the executor's
state and the monitor's ``episode_log``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from drake_push.control.context import ContextController, Relearning, RuleLibrary, part_signature
from drake_push.control.context import context_cspace as build_context_cspace
from drake_push.control.controllers import Controller
from drake_push.control.factory import CONTEXT_CONTROLLER, check_controller, make_controller
from drake_push.control.monitor import EpisodeSettings
from drake_push.control.pusher_path import DWELL, PushAvailability, PusherPathSettings
from drake_push.mechanics import supports
from drake_push.planning.cspace import CSpace, describe_grid, make_grid
from drake_push.planning.memory import check_memory, cspace_bytes
from drake_push.planning.planner import Planner, PlanResult
from drake_push.scenario import Scenario
from drake_push.sim.context_sensor import NEIGHBOURHOODS, ContextSensor
from drake_push.sim.episode_monitor import EpisodeMonitor
from drake_push.sim.planner_system import PlannerSystem
from drake_push.sim.pose_estimator import PoseEstimator, filter_settings
from drake_push.sim.push_executor import PushExecutor
from drake_push.sim.switching_controller import SwitchingController
from drake_push.sim.trials import TrialLearner, TrialWorld
from drake_push.sim.world import (
    RIM_HEIGHT,
    World,
    add_world,
)
from drake_push.sim.worlds import WorldLog, Worlds, WorldSchedule

#: How high the pusher's bottom rides when pushing (m above the table).
PUSH_HEIGHT = 0.002
#: The pusher lowers this much further from the estimated part than the
#: sensing error (m).
SENSING_MARGIN_EXTRA = 0.002
#: Periods of the systems (s): multiples of the plant step.
SENSOR_PERIOD = 0.05
PLANNER_PERIOD = 0.05
EXECUTOR_PERIOD = 0.01
#: The Meshcat visualizer's path under ``/drake`` (its geometry's paths are
#: ``/drake/visualizer/<geometry name>`` for the world's own).
VISUALIZER_PREFIX = "visualizer"


@dataclass(frozen=True)
class DiagramOptions:
    """How :func:`make_diagram` builds a scenario's system (all optional).

    Attributes:
        controller: the default controller's name (``handcoded``,
            ``geometric``, ``learned``, ``context`` (the local-context
            switching controller), or a key of ``controllers``).
        seed: the episode's seed: support feet, sensing and push noise.
        table_seed: seeds the learned controller's forward table.
        replan: ``tube`` or ``continual`` (default: the scenario's
            ``planner.replan``).
        controllers: controllers by name (default: the one named
            ``controller``, made by :func:`make_controller`).
        rules: context code to controller name (see
            :class:`SwitchingController`).
        library: the context rules known at the start (``context`` only);
            the run's library, grown by what it learns, is in the switching
            controller's state.
        planner, first_plan: a planner already made for this scenario and
            its first plan, to skip planning again.
    """

    controller: str = "learned"
    seed: int = 0
    table_seed: int = 0
    replan: str | None = None
    controllers: Mapping[str, Controller] | None = None
    rules: Mapping[int, str] | None = None
    library: RuleLibrary | None = None
    planner: Planner | None = None
    first_plan: PlanResult | None = None


def lift_height(scenario: Scenario, part_z: float) -> float:
    """Pusher bottom height that clears the part, the obstacles and the rims."""
    top = max(part_z + scenario.object.height, scenario.physics.obstacle_height, RIM_HEIGHT)
    return top + 0.01


def check_context_grid(scenario: Scenario) -> None:
    """Refuses, before anything is built, a context grid (``context.cell_size``
    and ``theta_slices`` over the table) over the memory budget.

    Raises:
        GridTooLargeError: one line naming the grid and the budget.
    """
    c = scenario.context
    grid = make_grid(scenario.bounds, c.cell_size, c.theta_slices, scenario.goal)
    check_memory(
        cspace_bytes(scenario.part, [o.polygon for o in scenario.obstacles], grid.shape),
        f"the local context's {describe_grid(grid)}",
        "use a coarser context.cell_size or fewer context.theta_slices",
    )


def episode_settings(scenario: Scenario, rotation_weight: float) -> EpisodeSettings:
    """The stop rules of an episode of ``scenario``."""
    return EpisodeSettings(
        start=tuple(float(v) for v in scenario.start),
        goal=tuple(float(v) for v in scenario.goal),
        position_tolerance=scenario.tolerance.position,
        angle_tolerance=scenario.tolerance.angle,
        max_pushes=scenario.run.max_pushes,
        max_traps=scenario.run.max_traps,
        rotation_weight=rotation_weight,
        bounds=tuple(float(v) for v in scenario.bounds),
        part_radius=float(np.linalg.norm(scenario.part.vertices, axis=1).max()),
    )


@dataclass(frozen=True)
class PushingDiagram:
    """The built system and handles into it.

    Attributes:
        diagram: the ``Diagram``; subsystems ``plant``, ``scene_graph``,
            ``planner``, ``context_sensor``, ``switching_controller``,
            ``push_executor``, ``episode_monitor``, ``world_schedule`` (and
            ``meshcat_visualizer`` with Meshcat, ``pose_estimator`` with
            ``estimation.method: filter``).
        world: the plant's handles.
        plan: the first plan (from the scenario's start).
        planner: the :class:`Planner` the planner system re-plans with.
        seed: the episode's seed.
        controller: the default controller's name.
        visualizer: the ``MeshcatVisualizer``, or ``None``.
        context_cspace: the C-space the local context is read on.
        learner: the rule learner (``controller="context"`` only).
        worlds: the run's worlds (one, unless the scenario schedules
            ``changes:``); the ``world_schedule`` subsystem says which one
            the run is in.
    """

    diagram: Diagram
    world: World
    scenario: Scenario
    plan: PlanResult
    planner: Planner
    seed: int
    controller: str
    visualizer: MeshcatVisualizer | None
    meshcat: Meshcat | None
    context_cspace: CSpace | None = None
    learner: TrialLearner | None = None
    worlds: Worlds | None = None

    def subsystem(self, name: str):
        return self.diagram.GetSubsystemByName(name)

    @property
    def world_schedule(self) -> WorldSchedule:
        return self.subsystem("world_schedule")

    @property
    def planner_system(self) -> PlannerSystem:
        return self.subsystem("planner")

    @property
    def context_sensor(self) -> ContextSensor:
        return self.subsystem("context_sensor")

    @property
    def pose_estimator(self) -> PoseEstimator | None:
        """The pose filter, or ``None`` (``estimation.method: raw``)."""
        if self.diagram.HasSubsystemNamed("pose_estimator"):
            return self.subsystem("pose_estimator")
        return None

    @property
    def switching_controller(self) -> SwitchingController:
        return self.subsystem("switching_controller")

    @property
    def push_executor(self) -> PushExecutor:
        return self.subsystem("push_executor")

    @property
    def episode_monitor(self) -> EpisodeMonitor:
        return self.subsystem("episode_monitor")

    def release(self) -> None:
        """Drops what this diagram's own systems hold (the planner and its
        grids and searches, the worlds, the C-spaces, the controllers, the
        rule learner and its trial world), once the diagram will not run
        again: the handles cannot be used after it.

        pydrake 1.51 never frees a Python ``LeafSystem`` once it was added
        to a builder, nor the ``Diagram`` with it (drake#23161), so without
        this every diagram built in a process keeps all that its systems hold:
        a ``gap_turn`` episode left about 130 MB behind. :func:`run_episode`
        calls it on the handles it built itself. Only the attributes of
        this package's systems are dropped (pydrake's own bookkeeping,
        ``_pydrake_*``, stays); Drake's C++ systems are not touched.
        """
        self.planner_system.close()
        for system in self.diagram.GetSystems():
            if type(system).__module__.startswith("drake_push."):
                for name in [n for n in vars(system) if not n.startswith("_pydrake")]:
                    delattr(system, name)

    def create_context(self) -> Context:
        """A context with the part at the scenario's start, resting on its
        supports, and the pusher lifted above it."""
        context = self.diagram.CreateDefaultContext()
        self.set_initial_state(context)
        return context

    def set_initial_state(self, context: Context) -> None:
        """Resets ``context`` to the start of the episode."""
        self.diagram.SetDefaultContext(context)
        context.SetTime(0.0)
        plant = self.world.plant
        plant_context = plant.GetMyMutableContextFromRoot(context)
        start = self.scenario.start
        plant.SetFreeBodyPose(
            plant_context,
            self.world.part_body,
            self.world.start_transform(start),
        )
        plant.SetPositions(plant_context, self.world.pusher, self.initial_pusher_position())

    def initial_pusher_position(self) -> np.ndarray:
        start = self.scenario.start
        return np.array([start[0], start[1], self.lift_height])

    @property
    def lift_height(self) -> float:
        """Pusher bottom height that clears the part, the obstacles and the rims."""
        return lift_height(self.scenario, self.world.part_z)


def make_diagram(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    options: DiagramOptions | None = None,
    **changes,
) -> PushingDiagram:
    """Builds the pushing system for ``scenario``.

    Args:
        scenario: the task, with its physics, pusher, noise and run settings.
        meshcat: draw (and record) into this Meshcat; the caller makes it.
        options: how to build (:class:`DiagramOptions`; default: its defaults).
        changes: fields of ``options`` to change, e.g.
            ``make_diagram(scenario, controller="handcoded", seed=3)``.

    Raises:
        ValueError: for an unknown controller name.
        TypeError: for a keyword that is not a field of :class:`DiagramOptions`.
    """
    options = dataclasses.replace(options or DiagramOptions(), **changes)
    controller, seed = options.controller, options.seed
    controllers = options.controllers
    local_context = controller == CONTEXT_CONTROLLER and controllers is None
    if controllers is None:
        check_controller(controller)
        base = "learned" if local_context else controller
        controllers = {
            base: make_controller(
                base,
                scenario.part,
                scenario.physics.friction.pusher_part,
                scenario.pusher.radius,
                options.table_seed,
                scenario.actions,
            )
        }
    worlds = Worlds(scenario, build_context_cspace)
    for index in range(len(worlds.states)):
        # Before planning: a refused run ends at once.
        check_context_grid(worlds.parts(index).scenario)
    first_world = worlds.parts(0).scenario  # the scenario itself, without changes
    planner, first_plan = options.planner, options.first_plan
    if (
        planner is None
        or first_plan is None
        or tuple(planner.scenario.obstacles) != worlds.obstacles(0)
    ):
        planner = Planner(first_world)
        first_plan = planner.first_plan()
    # Re-plans are pure functions of the estimate however much the planner
    # has searched (PlannerSystem makes it pure); its navigation function is
    # completed during the run, in a worker thread (planner.background).
    worlds.parts(0).planner = planner

    builder = DiagramBuilder()
    physics = scenario.physics
    feet = None
    if physics.supports != "uniform":
        sets = physics.support_sets if physics.resample_supports_every > 0 else 1
        feet = [supports.sample_feet(scenario.part, seed, index) for index in range(sets)]
    world = add_world(builder, scenario, feet)
    plant = world.plant
    settings = scenario.context
    context_cspace = worlds.context_cspace(0)
    schedule = builder.AddNamedSystem("world_schedule", WorldSchedule(first_world_log(worlds)))
    sensor = builder.AddNamedSystem(
        "context_sensor",
        ContextSensor(
            part_body_index=int(world.part_body.index()),
            free=context_cspace.free,
            grid=context_cspace.grid,
            seed=seed,
            position_noise=scenario.noise.position,
            angle_noise=scenario.noise.angle,
            period=SENSOR_PERIOD,
            neighbours=NEIGHBOURHOODS[settings.neighbourhood],
            worlds=worlds,
        ),
    )
    planner_system = builder.AddNamedSystem(
        "planner",
        PlannerSystem(
            planner,
            first_plan.segments if first_plan.feasible else (),
            PLANNER_PERIOD,
            tolerance=scenario.tolerance.position,
            replan=scenario.planner.replan if options.replan is None else options.replan,
            worlds=worlds,
        ),
    )
    start = scenario.start
    lift = lift_height(scenario, world.part_z)
    filtering = scenario.estimation.method == "filter"
    executor = builder.AddNamedSystem(
        "push_executor",
        PushExecutor(
            settings=PusherPathSettings(
                part=scenario.part,
                obstacles=[o.polygon for o in worlds.obstacles(0)],
                bounds=scenario.bounds,
                pusher_radius=scenario.pusher.radius,
                push_height=PUSH_HEIGHT,
                lift_height=lift,
                push_speed=scenario.pusher.push_speed,
                approach_speed=scenario.pusher.closing_speed,
                travel_speed=scenario.pusher.travel_speed,
                direction_noise=scenario.noise.direction,
                sensing_margin=scenario.noise.position + SENSING_MARGIN_EXTRA,
                # Skipped, a lifted move costs no simulated time; a low one
                # passes within the sensing margin of the part and is simulated.
                low_transit=not scenario.run.skip_transit,
                end_dwell=DWELL + (scenario.estimation.dwell if filtering else 0.0),
            ),
            seed=seed,
            initial_position=np.array([start[0], start[1], lift]),
            period=EXECUTOR_PERIOD,
            tilt_guard=scenario.run.tilt_guard,
            part_body_index=int(world.part_body.index()),
            worlds=worlds,
        ),
    )
    context_controller = learner = None
    if local_context:
        free = controllers["learned"]
        mu, radius = scenario.physics.friction.pusher_part, scenario.pusher.radius
        context_controller = ContextController(
            free,
            part_signature(scenario.part, mu, radius),
            neighbourhood=settings.neighbourhood,
            sectors=settings.orientation_sectors,
        )
        learner = TrialLearner(
            TrialWorld(first_world, settings.trial_samples, seed, PUSH_HEIGHT),
            actions=free.table.actions,
            pusher_path=executor.settings,
            seed=seed,
            mu_contact=mu,
            pusher_radius=radius,
        )
    in_world = None
    if worlds.changing:
        in_world = _parts_in_world(worlds, executor, learner, scenario, seed)
    switching = builder.AddNamedSystem(
        "switching_controller",
        SwitchingController(
            controllers,
            default=controller,
            seed=seed,
            rules=options.rules,
            period=EXECUTOR_PERIOD,
            context_size=sensor.context_output.size(),
            context_controller=context_controller,
            learner=learner,
            library=options.library,
            relearning=(
                Relearning(scenario.name, settings.relearn_distance)
                if local_context and settings.relearn
                else None
            ),
            availability=(
                PushAvailability(executor.settings) if scenario.run.only_available_pushes else None
            ),
            refine=local_context and settings.refine,
            in_world=in_world,
            refine_from=settings.refine_from,
        ),
    )
    monitor = builder.AddNamedSystem(
        "episode_monitor",
        EpisodeMonitor(
            part_body_index=int(world.part_body.index()),
            planner=planner.active,
            settings=episode_settings(scenario, planner.rotation_weight),
            worlds=worlds,
        ),
    )
    if local_context:
        builder.Connect(executor.executor_state_output, switching.executor_state_input)
    builder.Connect(plant.get_body_poses_output_port(), sensor.body_poses_input)
    if executor.body_poses_input is not None:
        builder.Connect(plant.get_body_poses_output_port(), executor.body_poses_input)
    pose, context_bits = sensor.estimated_pose_output, sensor.context_output
    if filtering:
        estimator = builder.AddNamedSystem(
            "pose_estimator",
            PoseEstimator(
                worlds.checker(0),
                filter_settings(scenario),
                seed,
                context_cspace.free,
                context_cspace.grid,
                period=SENSOR_PERIOD,
                offset=SENSOR_PERIOD / 2,
                neighbours=NEIGHBOURHOODS[settings.neighbourhood],
                worlds=worlds,
            ),
        )
        builder.Connect(schedule.world_output, estimator.world_input)
        builder.Connect(sensor.estimated_pose_output, estimator.reading_input)
        builder.Connect(executor.executor_state_output, estimator.executor_state_input)
        pose, context_bits = estimator.estimated_pose_output, estimator.context_output
        if hasattr(switching, "estimator_state_input"):  # context.refine_from: resting
            builder.Connect(estimator.belief_output, switching.estimator_state_input)
    for system in (sensor, planner_system, executor, switching, monitor):
        builder.Connect(schedule.world_output, system.world_input)
    builder.Connect(pose, planner_system.estimated_pose_input)
    builder.Connect(pose, switching.estimated_pose_input)
    builder.Connect(pose, monitor.estimated_pose_input)
    builder.Connect(context_bits, switching.context_input)
    builder.Connect(planner_system.segment_output, switching.segment_input)
    builder.Connect(switching.push_command_output, executor.push_command_input)
    builder.Connect(
        executor.pusher_desired_state_output, plant.get_desired_state_input_port(world.pusher)
    )
    builder.Connect(plant.get_body_poses_output_port(), monitor.body_poses_input)
    builder.Connect(executor.executor_state_output, monitor.executor_state_input)
    builder.Connect(monitor.avoid_cells_output, planner_system.avoid_cells_input)
    if local_context:
        builder.Connect(monitor.episode_log_output, switching.episode_log_input)
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            world.scene_graph,
            meshcat,
            MeshcatVisualizerParams(publish_period=0.04, prefix=VISUALIZER_PREFIX),
        )
        visualizer.set_name("meshcat_visualizer")
    diagram = builder.Build()
    diagram.set_name("drake_push")
    return PushingDiagram(
        diagram, world, scenario, first_plan, planner, seed, controller, visualizer, meshcat,
        context_cspace, learner, worlds,
    )  # fmt: skip


def first_world_log(worlds: Worlds) -> WorldLog:
    """Where a run starts in the schedule: after the changes due at the
    start (recorded as made at time 0, before any push)."""
    first = worlds.states[0]
    return WorldLog(0, first.applied, tuple((0.0, 0, c.describe()) for c in first.changes))


def _parts_in_world(worlds: Worlds, executor: PushExecutor, learner: TrialLearner | None,
                    scenario: Scenario, seed: int):  # fmt: skip
    """``in_world(index) -> (availability, learner)`` for the switching
    controller: each world's, made when the run first needs it (a trial
    world is a plant of its own)."""
    only_available = scenario.run.only_available_pushes

    def make(index: int, parts) -> tuple:
        settings = executor.settings_in(index)
        availability = PushAvailability(settings) if only_available else None
        world_learner = None
        if learner is not None:
            world_learner = TrialLearner(
                TrialWorld(parts.scenario, learner.world.samples, seed, PUSH_HEIGHT),
                actions=learner.actions, pusher_path=settings, seed=seed,
                mu_contact=learner.mu_contact, pusher_radius=learner.pusher_radius,
                progress=learner.progress,
            )  # fmt: skip
        return availability, world_learner

    return lambda index: worlds.extra("control", index, lambda parts: make(index, parts))
