"""Trials: pushes tried in a second copy of the simulated world.

A context rule (:mod:`drake_push.control.context`) is learnt from trials:
the part is placed, in a private copy of the world with the scenario's
obstacles, rims and contact settings, at the pose where the context was
sensed, and every action of the rule's action set is pushed once per sample;
the part's displacement in its starting frame is recorded, as the free-space
forward table records the quasi-static model's. Here, unlike in the
quasi-static model, the obstacles push back: a push into a wall moves the
part little or makes it slide along it, a push near an edge turns the part
about it.

Why trials in the simulated world, not a quasi-static model with obstacle
contacts: the simulated world *is* the system the rule will drive (the same
hydroelastic contact, friction and rims), so the rule needs no second model
to be validated against it; multi-contact quasi-static pushing (pusher, part,
one or two obstacle contacts, each sticking, sliding or separating) is a
complementarity problem that this project does not solve yet. The price is
time: about 20-60 ms of wall time per trial, measured in
``benchmarks/bench_context.py``.

Trials step the plant at ``context.trial_time_step`` (10 ms by default, the
episode's 5 ms would double the cost: at 10 ms trial outcomes differ from
5 ms ones by a median 0.1 mm and 0.1 deg, at most 0.9 mm and 1.3 deg, in
contact with a wall, a corner and a slot).

What a trial does not know: the episode's true feet (each sample stands the
part on feet drawn from a separate random stream) and the true pose (the
part is placed at the sensed estimate, moved to the nearest pose that does
not overlap an obstacle). Each sample's push direction is turned by an error
uniform within the scenario's push-direction noise, so the table's spread
covers what a real push may do. An action whose approach the executor would
refuse in that pose (the pusher cannot be lowered clear of the part and the
obstacles, as :meth:`PushExecutor.plan_push` decides) is *unavailable*.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from drake_push.control.actions import ActionSet, ForwardTable
from drake_push.control.context import (
    NEIGHBOURHOODS,
    ContextKey,
    ContextRule,
    describe_context,
    subset_table,
)
from drake_push.control.rollout import wrap_angle
from drake_push.mechanics.push import pusher_start
from drake_push.planning.collision import CollisionChecker
from drake_push.polygon import rotation
from drake_push.scenario import Scenario
from drake_push.sim.world import START_CLEARANCE, World, add_world, part_pose_transform, planar_pose

#: Random streams (second word of ``default_rng`` seeds) of the trials.
TRIAL_SUPPORT_STREAM = 6
TRIAL_DIRECTION_STREAM = 7
#: The pusher starts this far behind the contact, along the push (m).
TRIAL_BACK_OFF = 0.003
#: Simulated time after the push for the part to come to rest (s).
TRIAL_SETTLE = 0.05
#: The trial pose keeps at least this clearance from obstacles (m).
TRIAL_CLEARANCE = 0.0005


class TrialPusher(LeafSystem):
    """Drives the pusher along one straight push.

    Numeric parameter ``[x0, y0, z, ux, uy, speed, duration]``: the desired
    position is ``(x0, y0, z) + speed * min(t, duration) * (ux, uy, 0)``.

    Ports:
        output ``pusher_desired_state``: ``[x, y, z, vx, vy, vz]``.
    """

    def __init__(self):
        super().__init__()
        self._parameter = self.DeclareNumericParameter(BasicVector(np.zeros(7)))
        self.DeclareVectorOutputPort("pusher_desired_state", BasicVector(6), self._calc)

    def set_push(self, context, start: np.ndarray, z: float, u: np.ndarray, speed: float,
                 duration: float) -> None:  # fmt: skip
        context.get_mutable_numeric_parameter(self._parameter).SetFromVector(
            [start[0], start[1], z, u[0], u[1], speed, duration]
        )

    def _calc(self, context, output) -> None:
        x0, y0, z, ux, uy, speed, duration = context.get_numeric_parameter(
            self._parameter
        ).get_value()
        t = context.get_time()
        s = speed * min(t, duration)
        moving = speed if t < duration else 0.0
        output.SetFromVector([x0 + s * ux, y0 + s * uy, z, moving * ux, moving * uy, 0.0])


@dataclass(frozen=True)
class TrialResult:
    """The outcome of a rule's trials.

    Attributes:
        pose: where the part was placed (the estimate, moved clear).
        samples: ``(A, S, 3)`` displacement of the part in its starting
            frame for each action and sample (zeros where unavailable).
        available: ``(A,)`` whether the executor can make each push there.
        trials: pushes simulated.
        wall_time_s: time spent.
    """

    pose: np.ndarray
    samples: np.ndarray
    available: np.ndarray
    trials: int
    wall_time_s: float


class TrialWorld:
    """A private copy of the world for trial pushes.

    Args:
        scenario: the task (part, obstacles, physics, pusher, noise).
        reachable: ``reachable(action_index, pose) -> bool`` tells whether
            the executor would make that push there (see
            :meth:`drake_push.sim.push_executor.PushExecutor.plan_push`).
        samples: trials per action (each on its own feet set).
        seed: seeds the trial feet and direction errors (not the episode's
            own streams: a trial does not know the true feet).
        push_height: the pusher's bottom above the table (m).
    """

    def __init__(self, scenario: Scenario, samples: int = 2, seed: int = 0,
                 push_height: float = 0.002):  # fmt: skip
        from drake_push.sim.diagram import sample_feet  # (imports this module's users)

        # The trial world steps at the context settings' trial_time_step.
        plant = dict(scenario.physics.plant)
        plant["time_step"] = scenario.context.trial_time_step
        scenario = dataclasses.replace(
            scenario, physics=dataclasses.replace(scenario.physics, plant=tuple(plant.items()))
        )
        self.scenario = scenario
        self.samples = int(samples)
        self.seed = int(seed)
        self.push_height = float(push_height)
        builder = DiagramBuilder()
        feet = None
        if scenario.physics.supports != "uniform":
            feet = [
                sample_feet(scenario, self.seed, j, TRIAL_SUPPORT_STREAM)
                for j in range(self.samples)
            ]
        self.world: World = add_world(builder, scenario, feet)
        self.pusher_source = builder.AddNamedSystem("trial_pusher", TrialPusher())
        builder.Connect(
            self.pusher_source.get_output_port(),
            self.world.plant.get_desired_state_input_port(self.world.pusher),
        )
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.simulator = Simulator(self.diagram, self.context)
        self.checker = CollisionChecker.from_scenario(scenario)

    def clear_pose(self, pose: np.ndarray) -> np.ndarray:
        """``pose``, or the nearest pose (same angle, on a 1 mm lattice within
        2 cm) that keeps ``TRIAL_CLEARANCE`` from obstacles and rims."""
        pose = np.asarray(pose, dtype=np.float64)
        if self.checker.clearance(pose)[0] >= TRIAL_CLEARANCE:
            return pose
        steps = np.arange(-20, 21) * 0.001
        dx, dy = np.meshgrid(steps, steps, indexing="ij")
        offsets = np.stack([dx.ravel(), dy.ravel()], 1)
        offsets = offsets[np.argsort(np.hypot(offsets[:, 0], offsets[:, 1]), kind="stable")]
        candidates = np.column_stack([pose[0] + offsets[:, 0], pose[1] + offsets[:, 1],
                                      np.full(len(offsets), pose[2])])  # fmt: skip
        ok = self.checker.clearance(candidates) >= TRIAL_CLEARANCE
        if not ok.any():
            return pose
        return candidates[int(np.argmax(ok))]

    def push(
        self, pose: np.ndarray, point: np.ndarray, vector: np.ndarray, sample: int
    ) -> np.ndarray:
        """One trial: the part at ``pose`` on feet set ``sample``, pushed at
        ``point`` along ``vector`` (part frame). Returns the displacement
        ``(dx, dy, dtheta)`` in the starting part frame."""
        world, plant = self.world, self.world.plant
        context = self.context
        self.diagram.SetDefaultContext(context)
        context.SetTime(0.0)
        if world.feet_sets and sample:
            world.set_active_feet(context, sample % len(world.feet_sets), 0)
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetFreeBodyPose(
            plant_context,
            world.part_body,
            part_pose_transform(pose, world.part_z + START_CLEARANCE),
        )
        length = float(np.linalg.norm(vector))
        u = vector / max(length, 1e-12)
        touching = pusher_start(self.scenario.part, point[None], self.scenario.pusher.radius)[0]
        R = rotation(pose[2])
        start = pose[:2] + R @ (touching - TRIAL_BACK_OFF * u)
        u_world = R @ u
        plant.SetPositions(plant_context, world.pusher, [start[0], start[1], self.push_height])
        speed = self.scenario.pusher.push_speed
        duration = (TRIAL_BACK_OFF + length) / speed
        self.pusher_source.set_push(
            self.pusher_source.GetMyMutableContextFromRoot(context),
            start, self.push_height, u_world, speed, duration,
        )  # fmt: skip
        self.simulator.Initialize()
        self.simulator.AdvanceTo(duration + TRIAL_SETTLE)
        after = planar_pose(plant.EvalBodyPoseInWorld(plant_context, world.part_body))
        world_delta = after - pose
        world_delta[2] = wrap_angle(world_delta[2])
        local = R.T @ world_delta[:2]
        return np.array([local[0], local[1], world_delta[2]])

    def run(self, pose: np.ndarray, actions: ActionSet, available: np.ndarray,
            key: int = 0) -> TrialResult:  # fmt: skip
        """Every available action, ``samples`` times, from ``pose`` (moved
        clear first). ``key`` picks the direction errors' random stream (the
        rule's context), so trials are a pure function of their inputs."""
        started = time.perf_counter()
        pose = self.clear_pose(pose)
        count = len(actions)
        out = np.zeros((count, self.samples, 3))
        rng = np.random.default_rng([self.seed, TRIAL_DIRECTION_STREAM, int(key)])
        errors = self.scenario.noise.direction * rng.uniform(-1.0, 1.0, (count, self.samples))
        trials = 0
        for a in np.flatnonzero(available):
            for s in range(self.samples):
                vector = rotation(errors[a, s]) @ actions.vectors[a]
                out[a, s] = self.push(pose, actions.points[a], vector, s)
                trials += 1
        return TrialResult(pose, out, np.asarray(available, bool), trials,
                           time.perf_counter() - started)  # fmt: skip


class TrialLearner:
    """``learn_rule(key, pose)``: a context's rule from trials.

    Args:
        world: the trial world.
        actions: the action set every rule is learnt over (the free-space
            table's, so that rules and the free table are comparable).
        executor: the episode's executor; its :meth:`plan_push` decides
            which pushes can be made from the trial pose.
        lift_height: where the executor's pusher rides when lifted (m).
        mu_contact, pusher_radius: recorded in the rule's table.
        progress: called with a line of text when a rule is learnt (it
            takes seconds: the run would otherwise seem to hang).
    """

    def __init__(self, world: TrialWorld, actions: ActionSet, executor, lift_height: float,
                 mu_contact: float, pusher_radius: float,
                 progress: Callable[[str], None] | None = None):  # fmt: skip
        self.progress = progress
        self.world = world
        self.actions = actions
        self.executor = executor
        self.lift_height = float(lift_height)
        self.mu_contact = float(mu_contact)
        self.pusher_radius = float(pusher_radius)
        self.neighbours = NEIGHBOURHOODS[world.scenario.context.neighbourhood]

    def available(self, pose: np.ndarray) -> np.ndarray:
        """``(A,)`` whether the executor would make each push from ``pose``
        (its approach can be lowered clear of the part and the obstacles)."""
        from drake_push.sim.switching_controller import PushCommand

        here = np.array([pose[0], pose[1], self.lift_height])
        pose_tuple = tuple(map(float, pose))
        ok = np.zeros(len(self.actions), dtype=bool)
        for a in range(len(self.actions)):
            _, record = self.executor.plan_push(
                PushCommand(self.actions[a], pose_tuple), 0, here, 0.0
            )
            ok[a] = not record.blocked
        return ok

    def learn_rule(self, key: ContextKey, pose: np.ndarray) -> ContextRule:
        """Tries every available action at ``pose`` (moved clear of the
        obstacles) and keeps the outcomes as the rule of ``key``."""
        started = time.perf_counter()
        pose = self.world.clear_pose(np.asarray(pose, dtype=np.float64))
        available = self.available(pose)
        if self.progress is not None:
            self.progress(
                f"learning the rule of context {key} ({describe_context(key.code, self.neighbours)}) "
                f"at ({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.2f}): {int(available.sum())} of "
                f"{len(available)} pushes can be made there, {int(available.sum()) * self.world.samples} trials"
            )
        result = self.world.run(pose, self.actions, available, key=key.code * 64 + key.sector)
        table = ForwardTable(self.actions, result.samples, self.mu_contact, self.pusher_radius)
        rule = ContextRule(
            key, subset_table(table, available), tuple(map(float, result.pose)),
            self.world.scenario.name, result.trials, time.perf_counter() - started,
        )  # fmt: skip
        if self.progress is not None:
            self.progress(f"learnt the rule of context {key} in {rule.learn_time_s:.1f} s")
        return rule

    __call__ = learn_rule
