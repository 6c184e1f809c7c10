"""One builder for the whole system: world, planner, context sensor,
switching controller and push executor in one ``Diagram``.

Data flow::

    plant --body_poses--> context_sensor --estimated_pose--> planner --segment--+
                             |  `--context-----------------------------------+  |
                             `--estimated_pose--> switching_controller <-----+--+
                                                        |
                                      push_command      v
                              plant <--desired state-- push_executor
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams
from pydrake.systems.framework import Context, Diagram, DiagramBuilder

from drake_push.control.context import ContextController, RuleLibrary, part_signature
from drake_push.control.controllers import Controller
from drake_push.control.factory import CONTEXT_CONTROLLER, check_controller, make_controller
from drake_push.mechanics.supports import SupportDistribution, sample_three_point_supports
from drake_push.planning.cspace import CSpace, build_cspace, make_grid
from drake_push.planning.planner import Planner, PlanResult
from drake_push.scenario import Scenario
from drake_push.sim.context_sensor import NEIGHBOURHOODS, ContextSensor
from drake_push.sim.planner_system import PlannerSystem
from drake_push.sim.push_executor import PushExecutor
from drake_push.sim.switching_controller import SwitchingController
from drake_push.sim.trials import TrialLearner, TrialWorld
from drake_push.sim.world import (
    RIM_HEIGHT,
    START_CLEARANCE,
    World,
    add_world,
    part_pose_transform,
)
from drake_push.streams import Stream

#: Feet are drawn more strictly than the controllers' model distributions:
#: the pusher's force, above the table, and the feet's friction, on it, make
#: a tipping moment; with every foot carrying at least a fifth of the weight
#: the centre of mass sits far enough inside the feet's triangle that pushes
#: do not unload a foot (at 0.12, feet lifted and parts rocked by 1-6 deg).
FOOT_MIN_LOAD_SHARE = 0.2
FOOT_MIN_AREA_FRACTION = 0.15
#: How high the pusher's bottom rides when pushing (m above the table).
PUSH_HEIGHT = 0.002
#: The pusher lowers this much further from the estimated part than the
#: sensing error (m).
SENSING_MARGIN_EXTRA = 0.002
#: Periods of the systems (s): multiples of the plant step.
SENSOR_PERIOD = 0.05
PLANNER_PERIOD = 0.05
EXECUTOR_PERIOD = 0.01


def sample_feet(
    scenario: Scenario, seed: int, index: int = 0, stream: int = Stream.SUPPORTS
) -> SupportDistribution:
    """The three support points (part frame) of set ``index`` of episode
    ``seed`` (``stream``: the random stream; trials use their own)."""
    words = [int(seed), int(stream)] + ([int(index)] if index else [])
    rng = np.random.default_rng(words)
    polygon = scenario.part
    d = sample_three_point_supports(
        polygon,
        1,
        rng,
        weight=1.0,
        min_load_share=FOOT_MIN_LOAD_SHARE,
        min_area_fraction=FOOT_MIN_AREA_FRACTION,
    )
    return SupportDistribution(d.points[0], d.loads[0])


@dataclass
class PushingDiagram:
    """The built system and handles into it.

    Attributes:
        diagram: the ``Diagram``; subsystems ``plant``, ``scene_graph``,
            ``planner``, ``context_sensor``, ``switching_controller``,
            ``push_executor`` (and ``meshcat_visualizer`` with Meshcat).
        world: the plant's handles.
        plan: the first plan (from the scenario's start).
        planner: the :class:`Planner` the planner system re-plans with.
        seed: the episode's seed.
        controller: the default controller's name.
        visualizer: the ``MeshcatVisualizer``, or ``None``.
        context_cspace: the C-space the local context is read on.
        learner: the rule learner (``controller="context"`` only).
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

    def subsystem(self, name: str):
        return self.diagram.GetSubsystemByName(name)

    @property
    def planner_system(self) -> PlannerSystem:
        return self.subsystem("planner")

    @property
    def context_sensor(self) -> ContextSensor:
        return self.subsystem("context_sensor")

    @property
    def switching_controller(self) -> SwitchingController:
        return self.subsystem("switching_controller")

    @property
    def push_executor(self) -> PushExecutor:
        return self.subsystem("push_executor")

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
            part_pose_transform(start, self.world.part_z + START_CLEARANCE),
        )
        plant.SetPositions(plant_context, self.world.pusher, self.initial_pusher_position())

    def initial_pusher_position(self) -> np.ndarray:
        start = self.scenario.start
        return np.array([start[0], start[1], self.lift_height])

    @property
    def lift_height(self) -> float:
        """Pusher bottom height that clears the part, the obstacles and the rims."""
        s = self.scenario
        top = max(self.world.part_z + s.object.height, s.physics.obstacle_height, RIM_HEIGHT)
        return top + 0.01


def make_diagram(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    *,
    controller: str = "learned",
    seed: int = 0,
    controllers: Mapping[str, Controller] | None = None,
    rules: Mapping[int, str] | None = None,
    first_plan: PlanResult | None = None,
    planner: Planner | None = None,
    table_seed: int = 0,
    library: RuleLibrary | None = None,
    replan: str | None = None,
) -> PushingDiagram:
    """Builds the pushing system for ``scenario``.

    Args:
        scenario: the task, with its physics, pusher, noise and run settings.
        meshcat: draw (and record) into this Meshcat; the caller makes it.
        controller: the name of the default controller (one of
            ``handcoded``, ``geometric``, ``learned``, ``context`` (the
            local-context switching controller), or a key of
            ``controllers``).
        seed: the episode's seed: support feet, sensing and push noise.
        controllers: controllers by name (default: the one named
            ``controller``, made by :func:`make_controller`).
        rules: context code to controller name (see
            :class:`SwitchingController`).
        first_plan, planner: a plan already made for this scenario (and its
            planner), to skip planning again.
        table_seed: seeds the learned controller's forward table.
        library: the context rules known at the start (``context`` only);
            the run's library, grown by what it learns, is in the switching
            controller's state.
        replan: ``tube`` or ``continual`` (default: the scenario's
            ``planner.replan``).

    Raises:
        ValueError: for an unknown controller name.
    """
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
                table_seed,
            )
        }
    if planner is None or first_plan is None:
        planner = Planner(scenario)
        first_plan = planner.first_plan()
    if first_plan.feasible:
        # Re-plans must be pure functions of the estimate: finish the
        # navigation function now (milliseconds on coarse grids).
        planner.active.complete()

    builder = DiagramBuilder()
    physics = scenario.physics
    feet = None
    if physics.supports != "uniform":
        sets = physics.support_sets if physics.resample_supports_every > 0 else 1
        feet = [sample_feet(scenario, seed, index) for index in range(sets)]
    world = add_world(builder, scenario, feet)
    plant = world.plant
    settings = scenario.context
    context_cspace = build_cspace(
        scenario.part,
        [o.polygon for o in scenario.obstacles],
        scenario.bounds,
        make_grid(scenario.bounds, settings.cell_size, settings.theta_slices, scenario.goal),
    )
    sensor = builder.AddNamedSystem(
        "context_sensor",
        ContextSensor(
            int(world.part_body.index()),
            context_cspace.free,
            context_cspace.grid,
            seed,
            scenario.noise.position,
            scenario.noise.angle,
            SENSOR_PERIOD,
            NEIGHBOURHOODS[settings.neighbourhood],
        ),
    )
    planner_system = builder.AddNamedSystem(
        "planner",
        PlannerSystem(
            planner,
            first_plan.segments if first_plan.feasible else (),
            PLANNER_PERIOD,
            tolerance=scenario.tolerance.position,
            replan=scenario.planner.replan if replan is None else replan,
        ),
    )
    handles = PushingDiagram(
        None, world, scenario, first_plan, planner, seed, controller, None, meshcat, context_cspace
    )  # type: ignore[arg-type]
    executor = builder.AddNamedSystem(
        "push_executor",
        PushExecutor(
            scenario.part,
            [o.polygon for o in scenario.obstacles],
            scenario.bounds,
            scenario.pusher.radius,
            seed,
            handles.initial_pusher_position(),
            PUSH_HEIGHT,
            handles.lift_height,
            scenario.pusher.push_speed,
            scenario.pusher.travel_speed,
            scenario.noise.direction,
            period=EXECUTOR_PERIOD,
            sensing_margin=scenario.noise.position + SENSING_MARGIN_EXTRA,
            # Skipped, a lifted move costs no simulated time; a low one
            # passes within the sensing margin of the part and is simulated.
            low_transit=not scenario.run.skip_transit,
        ),
    )
    context_controller = learner = None
    if local_context:
        free = controllers["learned"]
        mu, radius = scenario.physics.friction.pusher_part, scenario.pusher.radius
        context_controller = ContextController(
            free, part_signature(scenario.part, mu, radius), settings.neighbourhood,
            settings.orientation_sectors,
        )  # fmt: skip
        learner = TrialLearner(
            TrialWorld(scenario, settings.trial_samples, seed, PUSH_HEIGHT),
            free.table.actions, executor, handles.lift_height, mu, radius,
        )  # fmt: skip
        handles.learner = learner
    switching = builder.AddNamedSystem(
        "switching_controller",
        SwitchingController(
            controllers,
            controller,
            seed,
            rules,
            EXECUTOR_PERIOD,
            sensor.context_output.size(),
            context_controller,
            learner,
            library,
        ),  # fmt: skip
    )
    if local_context:
        builder.Connect(executor.executor_state_output, switching.executor_state_input)
    builder.Connect(plant.get_body_poses_output_port(), sensor.body_poses_input)
    builder.Connect(sensor.estimated_pose_output, planner_system.estimated_pose_input)
    builder.Connect(sensor.estimated_pose_output, switching.estimated_pose_input)
    builder.Connect(sensor.context_output, switching.context_input)
    builder.Connect(planner_system.segment_output, switching.segment_input)
    builder.Connect(switching.push_command_output, executor.push_command_input)
    builder.Connect(
        executor.pusher_desired_state_output, plant.get_desired_state_input_port(world.pusher)
    )
    if meshcat is not None:
        handles.visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            world.scene_graph,
            meshcat,
            MeshcatVisualizerParams(publish_period=0.04),
        )
        handles.visualizer.set_name("meshcat_visualizer")
    handles.diagram = builder.Build()
    handles.diagram.set_name("drake_push")
    return handles
