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
``benchmarks/bench_context.py`` and ``benchmarks/bench_trials.py``. Nearly
all of it is the plant's step (hydroelastic contact surfaces of the feet,
pusher and walls, and the SAP solve); no Python runs per step (the push is a
``TrajectorySource``), a trial resets only the plant's state in a context of
its feet set, and worker processes (``DRAKE_PUSH_TRIAL_WORKERS``, off by
default, see :func:`trial_workers`) can share a rule's trials.

Trials step the plant at ``context.trial_time_step`` (10 ms by default, as
the episode now does; the step's convergence against a 2 ms hydroelastic
reference, trial by trial, is in ``docs/benchmarks.md``, "The world's
cost"), on the episode's support model (point-contact feet by default).

What a trial does not know: the episode's true feet (each sample stands the
part on feet drawn from a separate random stream) and the true pose (the
part is placed at the sensed estimate, moved to the nearest pose that does
not overlap an obstacle). Each sample's push direction is turned by an error
uniform within the scenario's push-direction noise, so the table's spread
covers what a real push may do. An action whose approach the executor would
refuse in that pose (the pusher cannot be lowered clear of the part and the
obstacles, as :func:`~drake_push.control.pusher_path.plan_pusher_path`
decides for the executor) is *unavailable*.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import select
import struct
import subprocess
import sys
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_push.control.actions import ActionSet, ForwardTable
from drake_push.control.context import (
    NEIGHBOURHOODS,
    ContextKey,
    ContextRule,
    describe_context,
    subset_table,
)
from drake_push.control.pusher_path import PusherPathSettings, plan_pusher_path
from drake_push.control.records import PushCommand
from drake_push.mechanics.pusher import pusher_start
from drake_push.mechanics.supports import sample_feet
from drake_push.planning.collision import CollisionChecker
from drake_push.polygon import displacement_in_frame, rotation
from drake_push.scenario import Scenario
from drake_push.sim.world import World, add_world, planar_pose
from drake_push.streams import Stream, stream_rng

#: The pusher starts this far behind the contact, along the push (m).
TRIAL_BACK_OFF = 0.003
#: Simulated time after the push for the part to come to rest (s).
TRIAL_SETTLE = 0.05
#: The trial pose keeps at least this clearance from obstacles (m).
TRIAL_CLEARANCE = 0.0005
#: Environment variable: worker processes of a trial world, a whole number
#: (``0``, the default: every trial in this process) or ``auto``.
TRIAL_WORKERS_ENV = "DRAKE_PUSH_TRIAL_WORKERS"
#: A run of fewer trials is made in this process alone (starting a worker
#: costs a few seconds, once per trial world).
MIN_PARALLEL_TRIALS = 24
#: Jobs sent ahead to a worker, so that it never waits for this process.
WORKER_QUEUE = 2


def trial_workers(value: int | str | None = None) -> int:
    """How many worker processes a trial world uses: ``value``, or the
    environment's ``DRAKE_PUSH_TRIAL_WORKERS``, or none.

    None by default: on the 2-vCPU development machine a worker did not pay
    (a trial's CPU time grows by 1.5-2x when both vCPUs are busy, so two
    processes make trials little faster than one, and the worker's start
    and the other sessions' load ate the rest; ``docs/benchmarks.md``,
    "Cheaper trials"). Where cores are real and idle, set it.

    ``auto`` is one worker when the machine seems to have a core to spare
    for it: two or more CPUs, this process is not itself one of several (a
    ``multiprocessing`` child, as in :func:`~drake_push.sim.episode.run_episodes`
    sweeps, which already keep every core busy), and the one-minute load
    average leaves a core idle. Results do not depend on it: a trial's
    outcome is a function of its inputs alone, whoever makes it.

    >>> trial_workers(0), trial_workers("2")
    (0, 2)
    >>> trial_workers("many")
    Traceback (most recent call last):
    ...
    ValueError: DRAKE_PUSH_TRIAL_WORKERS: must be auto or a whole number >= 0, got 'many'
    """
    import multiprocessing

    raw = os.environ.get(TRIAL_WORKERS_ENV, "0") if value is None else value
    if isinstance(raw, str) and raw.strip().lower() == "auto":
        cpus = os.cpu_count() or 1
        spare = (
            cpus >= 2
            and multiprocessing.parent_process() is None
            and os.getloadavg()[0] <= cpus - 1
        )
        return 1 if spare else 0
    try:
        if isinstance(raw, bool) or float(raw) != int(raw):
            raise ValueError
        count = int(raw)
    except (TypeError, ValueError):
        count = -1
    if count < 0:
        raise ValueError(
            f"{TRIAL_WORKERS_ENV}: must be auto or a whole number >= 0, got {raw!r}"
        ) from None
    return count


#: A frame's header: the length of the pickle that follows.
_HEADER = struct.Struct("<Q")


def send(fd: int, message) -> None:
    """Writes ``message`` to ``fd`` as one frame: its pickle's length (8
    bytes), then the pickle (the messages of :mod:`drake_push.sim.trial_worker`)."""
    data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        view = view[os.write(fd, view) :]


def _read_exactly(fd: int, size: int) -> bytes | None:
    chunks, left = [], size
    while left:
        chunk = os.read(fd, left)
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def receive(fd: int):
    """The next message, or ``None`` at the end of the stream."""
    header = _read_exactly(fd, _HEADER.size)
    if header is None:
        return None
    data = _read_exactly(fd, _HEADER.unpack(header)[0])
    return None if data is None else pickle.loads(data)


def _stop_worker(process: subprocess.Popen, write_fd: int, read_fd: int) -> None:
    for fd in (write_fd, read_fd):
        try:
            os.close(fd)  # the worker reads the end of its input and exits
        except OSError:
            pass
    try:
        process.wait(timeout=5)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


class _Worker:
    """A :mod:`drake_push.sim.trial_worker` process with its own copy of a
    trial world (built while this process carries on alone)."""

    def __init__(self, world: TrialWorld):
        to_read, to_write = os.pipe()
        from_read, from_write = os.pipe()
        package_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [package_root] + [p for p in [env.get("PYTHONPATH")] if p]
        )
        env[TRIAL_WORKERS_ENV] = "0"
        self.process = subprocess.Popen(
            [sys.executable, "-m", "drake_push.sim.trial_worker", str(to_read), str(from_write)],
            pass_fds=(to_read, from_write), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            env=env,
        )  # fmt: skip
        os.close(to_read)
        os.close(from_write)
        self.write_fd, self.read_fd = to_write, from_read
        self.ready, self.alive = False, True
        self.in_flight: set[int] = set()
        self._finalizer = weakref.finalize(self, _stop_worker, self.process, to_write, from_read)
        options = {"cpp_pusher": world.cpp_pusher, "feet_contexts": world.feet_contexts}
        self.send(("init", world.scenario, world.samples, world.seed, world.push_height, options))

    def send(self, message) -> None:
        try:
            send(self.write_fd, message)
        except OSError:
            self.alive = False

    def poll(self, timeout: float = 0.0) -> list:
        """Messages that have arrived (waiting up to ``timeout`` for one)."""
        messages = []
        while self.alive and select.select([self.read_fd], [], [], timeout)[0]:
            timeout = 0.0
            message = receive(self.read_fd)
            if message is None or message[0] == "error":
                if message is not None:
                    print(f"drake_push: a trial worker failed, trials go on without it:\n"
                          f"{message[1]}", file=sys.stderr)  # fmt: skip
                self.alive = False
            elif message[0] == "ready":
                self.ready = True
            else:
                messages.append(message)
        return messages

    def close(self) -> None:
        self._finalizer()


def push_trajectory(start: np.ndarray, z: float, u: np.ndarray, speed: float,
                    duration: float) -> PiecewisePolynomial:  # fmt: skip
    """The pusher's desired position along one straight push, as a
    first-order hold: ``(x0, y0, z) + speed * min(t, duration) * (ux, uy, 0)``
    (held beyond ``duration``). Fed to a ``TrajectorySource`` with
    ``output_derivative_order=1`` it gives ``[x, y, z, vx, vy, vz]``, the
    velocity ``speed * u`` for ``t < duration`` and zero from ``duration`` on
    (the hold segment after it), as :class:`TrialPusher` computes in Python."""
    end = np.array([start[0] + speed * duration * u[0], start[1] + speed * duration * u[1], z])
    knots = np.column_stack([[start[0], start[1], z], end, end])
    return PiecewisePolynomial.FirstOrderHold([0.0, duration, duration + 1.0], knots)


class TrialPusher(LeafSystem):
    """Drives the pusher along one straight push (the Python source of
    9415d43, kept for comparison: it runs Python at every step;
    :func:`push_trajectory` in a ``TrajectorySource`` does the same in C++).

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
        samples: trials per action (each on its own feet set).
        seed: seeds the trial feet and direction errors (not the episode's
            own streams: a trial does not know the true feet).
        push_height: the pusher's bottom above the table (m).
        workers: worker processes that share a run's trials (see
            :func:`trial_workers`; ``None``: ``DRAKE_PUSH_TRIAL_WORKERS``, or
            none). Started at the first run of at least
            ``MIN_PARALLEL_TRIALS`` trials; the outcomes are the same.
        cpp_pusher, feet_contexts: the levers that made trials cheaper
            (issue 10), on by default, off to measure what each gave: the
            push as a C++ ``TrajectorySource`` instead of a Python system,
            and a context per feet set instead of the feet roles reassigned
            at every trial. Neither changes an outcome.
    """

    def __init__(self, scenario: Scenario, samples: int = 2, seed: int = 0,
                 push_height: float = 0.002, *, workers: int | str | None = None,
                 cpp_pusher: bool = True, feet_contexts: bool = True):  # fmt: skip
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
                sample_feet(scenario.part, self.seed, j, stream=Stream.TRIAL_SUPPORTS)
                for j in range(self.samples)
            ]
        self.world: World = add_world(builder, scenario, feet)
        self.cpp_pusher = bool(cpp_pusher)
        if self.cpp_pusher:
            # No Python runs per step: the push is a first-order hold,
            # replaced before each trial.
            self.pusher_source = builder.AddNamedSystem(
                "trial_pusher",
                TrajectorySource(push_trajectory(np.zeros(2), 0.0, np.array([1.0, 0.0]), 0.0, 1.0),
                                 output_derivative_order=1),
            )  # fmt: skip
        else:
            self.pusher_source = builder.AddNamedSystem("trial_pusher", TrialPusher())
        builder.Connect(
            self.pusher_source.get_output_port(),
            self.world.plant.get_desired_state_input_port(self.world.pusher),
        )
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.simulator = Simulator(self.diagram, self.context)
        self.checker = CollisionChecker.from_scenario(scenario)
        # One context (and simulator) per feet set, its feet made active
        # once: a trial then resets only the plant's state, instead of the
        # whole diagram's default context and the feet roles again (which
        # rebuilt the feet's contact geometry at every trial on a second set).
        self.feet_contexts = bool(feet_contexts)
        self._simulators: dict[int, tuple] = {}
        setting = os.environ.get(TRIAL_WORKERS_ENV, "0") if workers is None else workers
        self.workers = trial_workers(setting)  # validated now; auto decided again at the start
        self._auto = isinstance(setting, str) and setting.strip().lower() == "auto"
        self._workers: list[_Worker] = []
        self._started = False
        self._runs = 0

    def close(self) -> None:
        """Stops the worker processes (also done when the world is collected)."""
        for worker in self._workers:
            worker.close()
        self._workers = []

    def _context_for(self, sample: int):
        """The context and simulator a trial on feet set ``sample`` runs in,
        reset to the default state (parameters and feet roles as for that
        set)."""
        world = self.world
        feet_set = sample % len(world.feet_sets) if world.feet_sets else 0
        if not self.feet_contexts:
            context = self.context
            self.diagram.SetDefaultContext(context)
            context.SetTime(0.0)
            if feet_set:
                world.set_active_feet(context, feet_set, 0)
            return context, self.simulator
        if feet_set not in self._simulators:
            if feet_set == 0:
                context, simulator = self.context, self.simulator
            else:
                context = self.diagram.CreateDefaultContext()
                world.set_active_feet(context, feet_set, 0)
                simulator = Simulator(self.diagram, context)
            self._simulators[feet_set] = (context, simulator)
        context, simulator = self._simulators[feet_set]
        plant = world.plant
        plant.SetDefaultContext(plant.GetMyMutableContextFromRoot(context))
        context.SetTime(0.0)
        return context, simulator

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
        context, simulator = self._context_for(sample)
        plant_context = plant.GetMyMutableContextFromRoot(context)
        X_WP = world.start_transform(pose)
        plant.SetFreeBodyPose(plant_context, world.part_body, X_WP)
        length = float(np.linalg.norm(vector))
        u_P = vector / max(length, 1e-12)
        p_PTouch = pusher_start(self.scenario.part, point[None], self.scenario.pusher.radius)[0]
        R_WP = rotation(pose[2])
        p_WStart = pose[:2] + R_WP @ (p_PTouch - TRIAL_BACK_OFF * u_P)
        u_W = R_WP @ u_P
        plant.SetPositions(
            plant_context, world.pusher, [p_WStart[0], p_WStart[1], self.push_height]
        )
        speed = self.scenario.pusher.push_speed
        duration = (TRIAL_BACK_OFF + length) / speed
        if self.cpp_pusher:
            self.pusher_source.UpdateTrajectory(
                push_trajectory(p_WStart, self.push_height, u_W, speed, duration)
            )
        else:
            self.pusher_source.set_push(
                self.pusher_source.GetMyMutableContextFromRoot(context),
                p_WStart, self.push_height, u_W, speed, duration,
            )  # fmt: skip
        simulator.Initialize()
        simulator.AdvanceTo(duration + TRIAL_SETTLE)
        X_WP_after = plant.EvalBodyPoseInWorld(plant_context, world.part_body)
        return displacement_in_frame(pose, planar_pose(X_WP_after))

    def _outcomes(self, pose, actions: ActionSet, jobs: list, vectors: list) -> dict:
        """Outcome of each job ``(action, sample)`` by index, shared with
        the workers: each worker is sent the next jobs as it finishes one,
        this process makes the rest, and makes again any a worker that fails
        leaves undone. Who makes a trial does not change its outcome."""

        def here(i: int) -> np.ndarray:
            a, s = jobs[i]
            return self.push(pose, actions.points[a], vectors[i], s)

        if not self._started and len(jobs) >= MIN_PARALLEL_TRIALS:
            # Once per world, at its first large run: is there a core to spare now?
            self._started = True
            count = trial_workers("auto") if self._auto else self.workers
            self._workers = [_Worker(self) for _ in range(count)]
        workers = [w for w in self._workers if w.alive]
        if not workers:
            return {i: here(i) for i in range(len(jobs))}
        self._runs += 1
        run = self._runs
        results: dict[int, np.ndarray] = {}
        redo: list[int] = []
        next_job = 0

        def collect(worker: _Worker, timeout: float) -> None:
            for _, r, i, outcome in worker.poll(timeout):
                if r == run and i in worker.in_flight:
                    worker.in_flight.discard(i)
                    results[i] = np.asarray(outcome)
            if not worker.alive:
                redo.extend(sorted(worker.in_flight))
                worker.in_flight.clear()

        while True:
            for worker in workers:
                collect(worker, 0.0)
                while (worker.alive and worker.ready and len(worker.in_flight) < WORKER_QUEUE
                       and next_job < len(jobs)):  # fmt: skip
                    a, s = jobs[next_job]
                    worker.send(
                        ("job", run, next_job, pose, actions.points[a], vectors[next_job], s)
                    )
                    worker.in_flight.add(next_job)
                    next_job += 1
            if redo:
                i = redo.pop()
            elif next_job < len(jobs):
                i, next_job = next_job, next_job + 1
            else:
                break
            results[i] = here(i)
        while any(w.in_flight for w in workers) or redo:
            for worker in workers:
                if worker.in_flight:
                    collect(worker, 0.05)
            while redo:
                i = redo.pop()
                results[i] = here(i)
        return results

    def run(self, pose: np.ndarray, actions: ActionSet, available: np.ndarray,
            key: int = 0) -> TrialResult:  # fmt: skip
        """Every available action, ``samples`` times, from ``pose`` (moved
        clear first). ``key`` picks the direction errors' random stream (the
        rule's context), so trials are a pure function of their inputs."""
        started = time.perf_counter()
        pose = self.clear_pose(pose)
        count = len(actions)
        out = np.zeros((count, self.samples, 3))
        rng = stream_rng(self.seed, Stream.TRIAL_DIRECTION, int(key))
        errors = self.scenario.noise.direction * rng.uniform(-1.0, 1.0, (count, self.samples))
        jobs = [(a, s) for a in np.flatnonzero(available) for s in range(self.samples)]
        vectors = [rotation(errors[a, s]) @ actions.vectors[a] for a, s in jobs]
        for i, value in self._outcomes(pose, actions, jobs, vectors).items():
            out[jobs[i]] = value
        trials = len(jobs)
        return TrialResult(pose, out, np.asarray(available, bool), trials,
                           time.perf_counter() - started)  # fmt: skip


class TrialLearner:
    """``learn_rule(key, pose)``: a context's rule from trials.

    Args:
        world: the trial world.
        actions: the action set every rule is learnt over (the free-space
            table's, so that rules and the free table are comparable).
        pusher_path: the episode's executor's path settings
            (:attr:`PushExecutor.settings
            <drake_push.sim.push_executor.PushExecutor.settings>`):
            :func:`~drake_push.control.pusher_path.plan_pusher_path` decides
            with them which pushes can be made from the trial pose, the
            pusher coming lifted (at their ``lift_height``).
        seed: the episode's seed (the executor's direction errors: a push
            is tried as the episode's first would be made).
        mu_contact, pusher_radius: recorded in the rule's table.
        progress: called with a line of text when a rule is learnt (it
            takes seconds: the run would otherwise seem to hang).
    """

    def __init__(self, world: TrialWorld, actions: ActionSet, pusher_path: PusherPathSettings,
                 seed: int, mu_contact: float, pusher_radius: float,
                 progress: Callable[[str], None] | None = None):  # fmt: skip
        self.progress = progress
        #: The rules learnt, in order (kept as each is made, before it is
        #: told: an interrupt after the line loses none).
        self.learnt: list[ContextRule] = []
        self.world = world
        self.actions = actions
        self.pusher_path = pusher_path
        self.seed = int(seed)
        self.mu_contact = float(mu_contact)
        self.pusher_radius = float(pusher_radius)
        self.neighbours = NEIGHBOURHOODS[world.scenario.context.neighbourhood]

    def available(self, pose: np.ndarray) -> np.ndarray:
        """``(A,)`` whether the executor would make each push from ``pose``
        (its approach can be lowered clear of the part and the obstacles)."""
        p_WPusher = np.array([pose[0], pose[1], self.pusher_path.lift_height])
        pose_tuple = tuple(map(float, pose))
        ok = np.zeros(len(self.actions), dtype=bool)
        for a in range(len(self.actions)):
            _, record = plan_pusher_path(
                self.pusher_path, PushCommand(self.actions[a], pose_tuple), p_WPusher,
                seed=self.seed, index=0, time=0.0,
            )  # fmt: skip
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
        result = self.world.run(pose, self.actions, available, key=key.stream_word)
        table = ForwardTable(self.actions, result.samples, self.mu_contact, self.pusher_radius)
        rule = ContextRule(
            key, subset_table(table, available), tuple(map(float, result.pose)),
            self.world.scenario.name, result.trials, time.perf_counter() - started,
        )  # fmt: skip
        self.learnt.append(rule)
        if self.progress is not None:
            self.progress(f"learnt the rule of context {key} in {rule.learn_time_s:.1f} s")
        return rule

    __call__ = learn_rule
