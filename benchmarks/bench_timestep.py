"""Convergence of push outcomes in contact with the plant's time step (issue 10).

Pushes a part in contact with obstacles in the private trial world
(:class:`drake_push.sim.trials.TrialWorld`, the world a context rule is learnt
in, with the scenario's obstacles, rims, hydroelastic contact and support
feet) at plant steps of 2, 5, 10 and 20 ms, and compares every outcome (the
part's displacement ``(dx, dy, dtheta)`` in its starting frame) with the same
push at the finest step, 2 ms.

Four contact situations, each from a built-in scenario, each with several
poses where the part touches or nearly touches an obstacle (1 mm off it) and
2 cm pushes (the episodes' push length) that drive it along or into it:

* ``wall_slide``: the 10 x 5 cm block against the wall, pushed along it and
  into it;
* ``gap_turn``: the block tilted with its top face on the gap's edge, pushed
  near its lower end so that it turns about the edge;
* ``slot``: the 25 x 80 mm peg inside the 31 mm slot of
  ``peg_in_hole_seated`` and at its mouth, pushed in (straight, at an angle,
  off-centre, and onto the slot's bottom);
* ``corner``: the 9 cm square wedged in ``corner_trap``'s corner, pushed into
  the corner and along a rim.

Every nominal push is repeated over the episodes' uncertainty, ``--samples``
times: sample ``s`` stands the part on the trial world's feet set ``s`` (feet
drawn as an episode draws its own) and turns the push by a direction error
uniform within the scenario's noise (+/-10 deg). The same samples are pushed
at every step, so a difference from 2 ms is the step's alone. The noise's own
spread is measured at 2 ms: per nominal push, the standard deviation of the
outcomes over the samples (position: the root of the summed variances of dx
and dy), and the median absolute deviation from the samples' median.

The table reports, per situation and step, the difference from 2 ms (median
and max over every push and sample: position in mm, angle in deg) beside the
noise spread, the wall time per push and simulated seconds per wall second,
the largest tilt of the part off the table and its height change while pushed
(a part that tips or bounces shows there), and the pusher's PD tracking
(gains p = 2000, d = 80, known stable at 5-10 ms): the largest distance
between the rod's and the desired position while pushing, and in a separate
free-space move at the executor's travel speed (0.3 m/s over 10 cm, then
stop), its lag and the error left 0.1 s after the stop. A step whose push
raises (Drake refuses to step) or whose outcome is not finite or leaves the
part tipped is reported as unstable, not crashed on.

A step **matches** the finest when, in every situation, no nominal push is
moved by it (the RMS over its samples of the difference from the finest step)
by more than that push's own noise std, position and angle, the std floored
at ``FLOOR_MM`` and ``FLOOR_DEG``: the step changes an outcome by less than
the noise does. The conclusion line names the largest step that matches (every
finer one matching too). A second table compares the coarser steps with the
episode's step (``--episode-step``, 5 ms) in the same way: what a trial at
that step predicts of the episode's world.

Usage:
    python benchmarks/bench_timestep.py [--steps 0.002,0.005,0.01,0.02]
        [--samples 5] [--situations wall_slide,gap_turn,slot,corner]
        [--seed 0] [--episode-step 0.005] [--json OUT] [--from-json SAVED]

Progress goes to stderr; the tables go to stdout. About 2-4 minutes on one
core of the 2-core development machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
from common import ROOT, load, log

from drake_push.streams import Stream, stream_rng

STEPS = (0.002, 0.005, 0.010, 0.020)
#: The episodes' push length (m) and the executor's travel speed (m/s).
PUSH_LENGTH = 0.02
TRAVEL_SPEED = 0.3
#: A part tilted more than this, or whose outcome moved more than this, blew up.
UNSTABLE_TILT_DEG = 10.0
UNSTABLE_MOVE = 0.1
#: The gap (m) left between the part and the obstacle it is placed against.
GAP = 0.001
#: Noise spreads below these count as these (mm, deg) when a step's
#: difference is compared with them: differences that small are below
#: anything an episode resolves (1 cm sensing error; the tightest goal
#: tolerance is 4 mm and 2.9 deg), and a push that the contacts pin down
#: (the square in its corner turns 0.0 deg whatever the feet) has no spread
#: to compare with.
FLOOR_MM = 0.5
FLOOR_DEG = 0.5


# --- situations -------------------------------------------------------------


@dataclass(frozen=True)
class Push:
    """A nominal push: the part at ``pose``, pushed at ``point`` (part frame,
    on its boundary) at ``angle_deg`` from that edge's inward normal (CCW
    positive), ``PUSH_LENGTH`` long."""

    label: str
    pose: tuple[float, float, float]
    point: tuple[float, float]
    angle_deg: float

    def vector(self, part) -> np.ndarray:
        from drake_push.mechanics.push import pusher_start

        point = np.asarray(self.point, dtype=np.float64)
        outward = pusher_start(part, point[None], 1.0)[0] - point
        inward = -outward / np.linalg.norm(outward)
        a = math.radians(self.angle_deg)
        c, s = math.cos(a), math.sin(a)
        return PUSH_LENGTH * np.array(
            [c * inward[0] - s * inward[1], s * inward[0] + c * inward[1]]
        )


@dataclass(frozen=True)
class Situation:
    name: str
    scenario: str
    what: str
    pushes: tuple[Push, ...]


def against(checker, pose, direction, gap: float = GAP) -> tuple[float, float, float]:
    """``pose`` moved along ``direction`` (x, y) until its clearance from the
    obstacles and rims first falls to ``gap`` (0.1 mm steps, then bisection;
    ``pose`` must be clearer)."""
    pose = np.asarray(pose, dtype=np.float64)
    u = np.asarray(direction, dtype=np.float64)
    u = u / np.linalg.norm(u)

    def clear(d: float) -> bool:
        return bool(checker.clearance(pose + np.array([u[0] * d, u[1] * d, 0.0]))[0] >= gap)

    if not clear(0.0):
        raise ValueError(f"pose {pose} is already within {gap} m of an obstacle")
    lo = 0.0
    while clear(lo + 1e-4):
        lo += 1e-4
        if lo > 0.2:
            raise ValueError(f"nothing within 0.2 m of {pose} along {direction}")
    hi = lo + 1e-4
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clear(mid) else (lo, mid)
    return tuple(float(v) for v in pose + np.array([u[0] * lo, u[1] * lo, 0.0]))


def situations() -> dict[str, Situation]:
    """The four contact situations (poses found against their obstacles)."""
    from drake_push.planning.collision import CollisionChecker
    from drake_push.scenario import load_scenario

    def checker(name):
        return CollisionChecker.from_scenario(load_scenario(ROOT / "scenarios" / f"{name}.yaml"))

    out = {}
    # The 10 x 5 cm block (half sizes 50 x 25 mm) 1 mm below the wall (y = 0.30).
    c = checker("wall_slide")
    flat = against(c, (0.20, 0.26, 0.0), (0, 1))
    tilted = against(
        c, (0.20, 0.26, -0.05), (0, 1)
    )  # turned 3 deg clockwise: its top-left corner on the wall
    out["wall_slide"] = Situation("wall_slide", "wall_slide", "10 x 5 cm block along and into a wall", (
        Push("flat, end face high, along", flat, (-0.05, 0.0125), 0.0),
        Push("flat, end face low, 30 deg into the wall", flat, (-0.05, -0.0125), 30.0),
        Push("flat, bottom face, 60 deg along", flat, (0.025, -0.025), -60.0),
        Push("flat, bottom face off-centre, into the wall", flat, (-0.03, -0.025), 0.0),
        Push("tilted 3 deg, bottom face, into the wall", tilted, (-0.025, -0.025), 0.0),
    ))  # fmt: skip
    # The block tilted with its top face 1 mm below the gap's left edge (0.215, 0.25).
    c = checker("gap_turn")
    low = against(c, (0.23, 0.21, 0.4), (0, 1))
    steep = against(c, (0.23, 0.215, 0.7), (0, 1))
    out["gap_turn"] = Situation("gap_turn", "gap_turn", "10 x 5 cm block turned about a gap's edge", (
        Push("23 deg, bottom face near the end, up", low, (0.0375, -0.025), 0.0),
        Push("23 deg, bottom face near the end, 30 deg to the far end", low, (0.0375, -0.025), 30.0),
        Push("23 deg, bottom face mid, 30 deg to the near end", low, (0.0125, -0.025), -30.0),
        Push("40 deg, bottom face near the end, up", steep, (0.0375, -0.025), 0.0),
        Push("40 deg, bottom face mid, 30 deg to the near end", steep, (0.0125, -0.025), -30.0),
    ))  # fmt: skip
    # The 25 x 80 mm peg (half 12.5 x 40 mm) in the 31 mm slot (x 0.2345-0.2655,
    # mouth y 0.35, bottom y 0.43).
    c = checker("peg_in_hole_seated")
    inside = (0.25, 0.33, 0.0)  # 2 cm in, 3 mm off each wall
    cocked = against(c, (0.25, 0.33, 0.04), (-1, 0))  # turned 2.3 deg, on the left wall
    mouth = against(c, (0.244, 0.30, 0.0), (0, 1))  # 6 mm left: its corner under the mouth's edge
    deep = (0.25, 0.375, 0.0)  # 15 mm from the bottom: the push seats it
    out["slot"] = Situation("slot", "peg_in_hole_seated", "25 x 80 mm peg into a 31 mm slot", (
        Push("inside, straight in", inside, (0.0, -0.04), 0.0),
        Push("inside, off-centre, 20 deg", inside, (0.006, -0.04), 20.0),
        Push("cocked on a wall, in", cocked, (-0.006, -0.04), 0.0),
        Push("at the mouth, 6 mm off, in", mouth, (0.0, -0.04), -10.0),
        Push("deep, onto the bottom", deep, (0.0, -0.04), 0.0),
    ))  # fmt: skip
    # The 9 cm square (half 45 mm) 1 mm from both rims of corner_trap's corner.
    c = checker("corner_trap")
    wedged = against(c, (0.33, 0.33, 0.0), (1, 1))
    turned = against(c, (0.33, 0.33, 0.12), (1, 1))
    out["corner"] = Situation("corner", "corner_trap", "9 cm square pushed into a table corner", (
        Push("wedged, left face, into the rim", wedged, (-0.045, 0.02), 0.0),
        Push("wedged, left face low, 30 deg into the corner", wedged, (-0.045, -0.02), 30.0),
        Push("wedged, bottom face, into the rim", wedged, (0.02, -0.045), 0.0),
        Push("wedged, bottom face, 60 deg along the rim", wedged, (0.0, -0.045), 60.0),
        Push("turned 7 deg, left face, into the corner", turned, (-0.045, 0.0), 20.0),
    ))  # fmt: skip
    return out


# --- the trial world at a given step ---------------------------------------


def with_trial_step(scenario, dt: float):
    """``scenario`` whose trial world steps at ``dt`` (what
    :class:`TrialWorld` reads: ``context.trial_time_step``)."""
    return dataclasses.replace(
        scenario, context=dataclasses.replace(scenario.context, trial_time_step=float(dt))
    )


def trial_world(scenario, dt: float, samples: int, seed: int = 0, *, one_simulator: bool = False):
    """A :class:`TrialWorld` stepping at ``dt``. ``one_simulator``: every
    trial in ``tw.simulator`` (where a monitor can watch it), not in a
    simulator per feet set, where that version of the trial world has them
    (the outcomes are the same)."""
    import inspect

    from drake_push.sim.trials import TrialWorld

    options = {}
    if one_simulator and "feet_contexts" in inspect.signature(TrialWorld).parameters:
        options["feet_contexts"] = False
    return TrialWorld(with_trial_step(scenario, dt), samples=samples, seed=seed, **options)


def set_pusher_motion(tw, context, start, z: float, u, speed: float, duration: float) -> None:
    """The trial world's pusher set point: from ``start`` along ``u`` at
    ``speed`` for ``duration``, then held (whichever source the trial world
    drives its pusher with)."""
    source = tw.pusher_source
    if hasattr(source, "UpdateTrajectory"):
        from drake_push.sim.trials import push_trajectory

        source.UpdateTrajectory(
            push_trajectory(np.asarray(start), z, np.asarray(u), speed, duration)
        )
    else:
        source.set_push(source.GetMyMutableContextFromRoot(context), start, z, u, speed, duration)


def direction_errors(scenario, pushes: int, samples: int, seed: int) -> np.ndarray:
    """``(pushes, samples)`` push-direction errors (rad), uniform within the
    scenario's noise; the same at every step."""
    rng = stream_rng(seed, Stream.TIMESTEP_BENCH, 0)
    return scenario.noise.direction * rng.uniform(-1.0, 1.0, (pushes, samples))


def rotate(v: np.ndarray, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class Watch:
    """A simulator monitor: the part's tilt and height and the pusher's
    tracking error, every plant step."""

    def __init__(self, tw):
        self.tw = tw
        self.reset()

    def reset(self) -> None:
        self.tilt = 0.0
        self.z = []
        self.track = 0.0
        self.finite = True

    def __call__(self, root):
        from pydrake.systems.framework import EventStatus

        from drake_push.sim.world import tilt

        tw, world = self.tw, self.tw.world
        plant = world.plant
        pc = plant.GetMyContextFromRoot(root)
        X = plant.EvalBodyPoseInWorld(pc, world.part_body)
        self.tilt = max(self.tilt, math.degrees(tilt(X)))
        self.z.append(X.translation()[2])
        q = plant.GetPositions(pc, world.pusher)
        desired = tw.pusher_source.get_output_port().Eval(
            tw.pusher_source.GetMyContextFromRoot(root)
        )
        self.track = max(self.track, float(np.hypot(q[0] - desired[0], q[1] - desired[1])))
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(X.translation()))):
            self.finite = False
        return EventStatus.Succeeded()


def free_tracking(tw, start, end, z: float = 0.002) -> dict:
    """The pusher alone moving from ``start`` to ``end`` (xy, clear of the
    part, which stays at its scenario start) at the travel speed, then
    holding: its largest lag while moving and its error 0.1 s after the stop
    and its largest overshoot past the end (mm)."""

    world, plant, context = tw.world, tw.world.plant, tw.context
    tw.diagram.SetDefaultContext(context)
    context.SetTime(0.0)
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(
        pc, world.part_body,
        world.start_transform(tw.scenario.start),
    )  # fmt: skip
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = float(np.linalg.norm(end - start))
    u = (end - start) / length
    duration = length / TRAVEL_SPEED
    plant.SetPositions(pc, world.pusher, [start[0], start[1], z])
    set_pusher_motion(tw, context, start, z, u, TRAVEL_SPEED, duration)
    lag, after, overshoot = 0.0, 0.0, 0.0
    tw.simulator.Initialize()
    dt = tw.scenario.physics.time_step  # the trial world's step
    t = 0.0
    while t < duration + 0.1 - 1e-9:
        t = min(t + dt, duration + 0.1)
        tw.simulator.AdvanceTo(t)
        q = plant.GetPositions(pc, world.pusher)
        s = TRAVEL_SPEED * min(t, duration)
        err = float(np.hypot(*(q[:2] - (start + s * u))))
        if t <= duration:
            lag = max(lag, err)
        else:
            overshoot = max(overshoot, float((q[:2] - end) @ u))
            after = err
    return {"lag_mm": 1e3 * lag, "overshoot_mm": 1e3 * overshoot, "settled_mm": 1e3 * after}


def at_rest(tw, samples: int, pose, duration: float = 0.5) -> dict:
    """The part left on each feet set at ``pose`` (clear of everything, the
    pusher far off) for ``duration``: its drop in the first steps (it starts
    10 um above its feet's contact, as a trial does), its largest tilt, and
    its height range over the last 0.25 s (a part that rocks or bounces on
    its feet shows there)."""

    world, plant, context = tw.world, tw.world.plant, tw.context
    watch = Watch(tw)
    tw.simulator.set_monitor(watch)
    dt = tw.scenario.physics.time_step
    drop, tilt, late = [], [], []
    for s in range(samples):
        tw.diagram.SetDefaultContext(context)
        context.SetTime(0.0)
        if s and world.feet_sets:
            world.set_active_feet(context, s % len(world.feet_sets), 0)
        pc = plant.GetMyMutableContextFromRoot(context)
        plant.SetFreeBodyPose(pc, world.part_body,
                              world.start_transform(np.asarray(pose)))  # fmt: skip
        far = np.array([tw.scenario.bounds[0] + 0.01, tw.scenario.bounds[1] + 0.01])
        plant.SetPositions(pc, world.pusher, [far[0], far[1], 0.002])
        set_pusher_motion(tw, context, far, 0.002, np.array([1.0, 0.0]), 0.0, 1.0)
        watch.reset()
        tw.simulator.Initialize()
        tw.simulator.AdvanceTo(duration)
        z = np.asarray(watch.z)
        rest = z[-1]
        drop.append(1e6 * (rest - z.min()))
        tilt.append(watch.tilt)
        tail = z[-max(1, int(round(0.25 / dt))) :]
        late.append(1e6 * (tail.max() - tail.min()))
    tw.simulator.clear_monitor()
    return {"overshoot_below_rest_um": float(max(drop)), "max_tilt_deg": float(max(tilt)),
            "late_height_range_um": float(max(late))}  # fmt: skip


# --- the measurement --------------------------------------------------------


def run_situation(sit: Situation, steps, samples: int, seed: int) -> dict:
    from drake_push.scenario import load_scenario

    base = load_scenario(ROOT / "scenarios" / f"{sit.scenario}.yaml")
    part = base.part
    errors = direction_errors(base, len(sit.pushes), samples, seed)
    result = {"situation": sit.name, "scenario": sit.scenario, "what": sit.what,
              "pushes": [dataclasses.asdict(p) for p in sit.pushes], "steps": {}}  # fmt: skip
    for dt in steps:
        built = time.perf_counter()
        tw = trial_world(base, dt, samples, seed, one_simulator=True)
        build_s = time.perf_counter() - built
        shape = (len(sit.pushes), samples)
        out = np.full(shape + (3,), np.nan)
        tilt, lift, track = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        failures, finite = [], True
        # Every push and sample, with a monitor on every plant step.
        watch = Watch(tw)
        tw.simulator.set_monitor(watch)
        for i, p in enumerate(sit.pushes):
            nominal = p.vector(part)
            for s in range(samples):
                watch.reset()
                try:
                    out[i, s] = tw.push(np.array(p.pose), np.array(p.point),
                                        rotate(nominal, errors[i, s]), s)  # fmt: skip
                except Exception as exc:  # a step Drake cannot take: reported, not raised
                    failures.append(f"{p.label} sample {s}: {type(exc).__name__}: {exc}"[:200])
                tilt[i, s] = watch.tilt
                z = np.asarray(watch.z)
                # The part's rise above its resting height (the first 5 % settle the drop).
                rest = z[len(z) // 20 :] if len(z) > 20 else z
                lift[i, s] = 1e6 * (rest.max() - np.median(rest)) if len(rest) else np.nan
                track[i, s] = watch.track
                finite &= watch.finite
        tw.simulator.clear_monitor()
        tracking = free_tracking(tw, (0.05, 0.05), (0.35, 0.05))
        resting = at_rest(
            tw, samples, base.start if sit.scenario != "corner_trap" else (0.2, 0.2, 0.0)
        )
        # Timed pass in a trial world as the rules use it (nothing watching):
        # samples 0 and 1 of every push, the faster of two runs each; the
        # outcomes must be bit-identical to the watched pass's.
        fast = trial_world(base, dt, samples, seed)
        timed = min(2, samples)
        wall = np.zeros((len(sit.pushes), timed))
        cpu = np.zeros((len(sit.pushes), timed))
        identical = True
        for i, p in enumerate(sit.pushes):
            for s in range(timed):
                best, best_cpu = math.inf, math.inf
                for _ in range(2):
                    started, started_cpu = time.perf_counter(), time.process_time()
                    try:
                        again = fast.push(np.array(p.pose), np.array(p.point),
                                          rotate(p.vector(part), errors[i, s]), s)  # fmt: skip
                    except Exception:
                        again = np.full(3, np.nan)
                    best = min(best, time.perf_counter() - started)
                    best_cpu = min(best_cpu, time.process_time() - started_cpu)
                    identical &= bool(np.array_equal(again, out[i, s], equal_nan=True))
                wall[i, s], cpu[i, s] = best, best_cpu
        if hasattr(fast, "close"):
            fast.close()
        from drake_push.sim.trials import TRIAL_BACK_OFF, TRIAL_SETTLE

        sim_per_push = (TRIAL_BACK_OFF + PUSH_LENGTH) / base.pusher.push_speed + TRIAL_SETTLE
        moved = np.hypot(out[..., 0], out[..., 1])
        unstable = bool(
            failures or not finite or not np.all(np.isfinite(out))
            or np.nanmax(tilt) > UNSTABLE_TILT_DEG or np.nanmax(moved) > UNSTABLE_MOVE
        )  # fmt: skip
        result["steps"][f"{dt:g}"] = {
            "dt": dt,
            "outcomes": out.tolist(),
            "repeat_identical": identical,
            "at_rest": resting,
            "wall_s": wall.tolist(),
            "cpu_s": cpu.tolist(),
            "build_s": build_s,
            "sim_s_per_push": sim_per_push,
            "max_tilt_deg": float(np.nanmax(tilt)),
            "median_tilt_deg": float(np.nanmedian(tilt)),
            "max_lift_um": float(np.nanmax(lift)),
            "tilt_deg": tilt.tolist(),
            "push_tracking_mm": (1e3 * track).tolist(),
            "max_push_tracking_mm": 1e3 * float(np.nanmax(track)),
            "median_push_tracking_mm": 1e3 * float(np.nanmedian(track)),
            "free_tracking": tracking,
            "failures": failures,
            "unstable": unstable,
        }
        log(f"{sit.name} dt {1e3 * dt:g} ms: {out.shape[0] * out.shape[1]} pushes, "
            f"median {1e3 * np.median(wall):.0f} ms wall each, tilt <= {np.nanmax(tilt):.2f} deg"
            + (", UNSTABLE" if unstable else ""))  # fmt: skip
    return result


def spread(samples: np.ndarray) -> dict:
    """Noise spread of one nominal push's outcomes ``(S, 3)``: std and MAD,
    position (mm) and angle (deg)."""
    xy = 1e3 * samples[:, :2]
    th = np.degrees(samples[:, 2])
    return {
        "std_mm": float(np.sqrt(xy.var(0).sum())),
        "std_deg": float(th.std()),
        "mad_mm": float(np.median(np.hypot(*(xy - np.median(xy, 0)).T))),
        "mad_deg": float(np.median(np.abs(th - np.median(th)))),
    }


def summarise(results: list[dict], steps, reference: float | None = None) -> dict:
    """Per situation and step: the differences from the ``reference`` step
    (the finest by default), the noise spread there, and whether the step
    matches (see the module docstring)."""
    reference = min(steps) if reference is None else reference
    steps = tuple(dt for dt in steps if dt >= reference)
    fine = f"{reference:g}"
    rows = []
    for r in results:
        ref = np.asarray(r["steps"][fine]["outcomes"])
        noise = [spread(ref[i]) for i in range(ref.shape[0])]
        noise_med = {k: float(np.median([n[k] for n in noise])) for k in noise[0]}
        for st in r["steps"].values():
            if st["dt"] < reference:
                continue
            out = np.asarray(st["outcomes"])
            d = out - ref
            dpos = 1e3 * np.hypot(d[..., 0], d[..., 1])  # (pushes, samples) mm
            dang = np.degrees(np.abs(d[..., 2]))
            ok = np.isfinite(dpos)
            # Per nominal push: the step's RMS difference over the samples
            # against the noise's spread of that push (floored).
            rms_pos = np.sqrt(np.nanmean(dpos**2, axis=1))
            rms_ang = np.sqrt(np.nanmean(dang**2, axis=1))
            ratio_pos = rms_pos / np.maximum([n["std_mm"] for n in noise], FLOOR_MM)
            ratio_ang = rms_ang / np.maximum([n["std_deg"] for n in noise], FLOOR_DEG)
            wall = np.asarray(st["wall_s"])
            row = {
                "situation": r["situation"], "dt": st["dt"],
                "diff_mm_median": float(np.median(dpos[ok])) if ok.any() else math.nan,
                "diff_mm_max": float(dpos[ok].max()) if ok.any() else math.nan,
                "diff_deg_median": float(np.median(dang[ok])) if ok.any() else math.nan,
                "diff_deg_max": float(dang[ok].max()) if ok.any() else math.nan,
                "worst_ratio_pos": float(np.max(ratio_pos)),
                "worst_ratio_ang": float(np.max(ratio_ang)),
                "ratio_pos": ratio_pos.tolist(), "ratio_ang": ratio_ang.tolist(),
                "noise": noise_med,
                "noise_per_push": noise,
                "wall_ms_per_push": 1e3 * float(np.median(wall)),
                "cpu_ms_per_push": 1e3 * float(np.median(st.get("cpu_s", st["wall_s"]))),
                "sim_per_wall": st["sim_s_per_push"] / float(np.median(wall)),
                "max_tilt_deg": st["max_tilt_deg"],
                "median_tilt_deg": st["median_tilt_deg"],
                "median_push_tracking_mm": st["median_push_tracking_mm"],
                "max_lift_um": st["max_lift_um"],
                "max_push_tracking_mm": st["max_push_tracking_mm"],
                "free_tracking": st["free_tracking"],
                "at_rest": st["at_rest"],
                "repeat_identical": st["repeat_identical"],
                "unstable": st["unstable"],
                "failures": st["failures"],
            }  # fmt: skip
            row["matches"] = bool(
                not row["unstable"] and ok.all()
                and row["worst_ratio_pos"] <= 1.0 and row["worst_ratio_ang"] <= 1.0
            )  # fmt: skip
            rows.append(row)
    verdict = {f"{dt:g}": all(r["matches"] for r in rows if r["dt"] == dt) for dt in steps}
    # The largest step such that it and every finer step match.
    largest = reference
    for dt in sorted(steps):
        if not verdict[f"{dt:g}"]:
            break
        largest = dt
    return {"rows": rows, "matches": verdict, "largest_matching": largest,
            "floor_mm": FLOOR_MM, "floor_deg": FLOOR_DEG, "reference": reference}  # fmt: skip


def markdown(summary: dict, results: list[dict], samples: int) -> str:
    fine_dt = min(r["dt"] for r in summary["rows"])
    lines = [
        f"Per situation: {len(results[0]['pushes'])} nominal pushes x {samples} samples (feet set and "
        "direction error within +/-10 deg). Diff: the outcome's difference from the same push and "
        f"sample at {1e3 * fine_dt:g} ms, position (mm) and angle (deg), median / max over all of them. Noise: the "
        f"spread of one nominal push's outcomes over its samples at {1e3 * fine_dt:g} ms, std (MAD in brackets), "
        "median over the situation's pushes. Step / noise: the worst nominal push's RMS diff over "
        f"its samples divided by its own noise std (floored at {summary['floor_mm']} mm and "
        f"{summary['floor_deg']} deg), position and angle; a step matches when both are <= 1.",
        "",
        "| situation | dt | diff, mm (median / max) | diff, deg (median / max) "
        "| noise, mm: std (MAD) | noise, deg: std (MAD) | step / noise (worst push) | matches "
        "| wall (CPU) ms per push | sim/wall | tilt deg (median / max) | max rise um "
        "| pusher lag pushing, mm (median / max) | stable |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in summary["rows"]:
        n = r["noise"]
        fine = r["dt"] == fine_dt
        dmm = "-" if fine else f"{r['diff_mm_median']:.2f} / {r['diff_mm_max']:.2f}"
        ddeg = "-" if fine else f"{r['diff_deg_median']:.2f} / {r['diff_deg_max']:.2f}"
        ratio = "-" if fine else f"{r['worst_ratio_pos']:.2f}, {r['worst_ratio_ang']:.2f}"
        match = "-" if fine else ("yes" if r["matches"] else "**no**")
        lines.append(
            f"| {r['situation']} | {1e3 * r['dt']:g} ms | {dmm} | {ddeg} "
            f"| {n['std_mm']:.1f} ({n['mad_mm']:.1f}) | {n['std_deg']:.1f} ({n['mad_deg']:.1f}) "
            f"| {ratio} | {match} | {r['wall_ms_per_push']:.0f} ({r['cpu_ms_per_push']:.0f}) "
            f"| {r['sim_per_wall']:.1f} "
            f"| {r['median_tilt_deg']:.2f} / {r['max_tilt_deg']:.2f} | {r['max_lift_um']:.0f} "
            f"| {r['median_push_tracking_mm']:.1f} / {r['max_push_tracking_mm']:.1f} "
            f"| {'UNSTABLE' if r['unstable'] else 'yes'} |"
        )
    lines.append("")
    by_dt: dict[float, list] = {}
    for r in summary["rows"]:
        by_dt.setdefault(r["dt"], []).append(r)
    lines += [
        f"| dt | matches {1e3 * fine_dt:g} ms in all situations | median wall (CPU) ms per push "
        "| median sim/wall "
        f"| speed-up over {1e3 * fine_dt:g} ms | part at rest: sink below rest in the first steps, um / max tilt deg "
        "/ height range in the last 0.25 s, um (worst situation) | pusher alone at 0.3 m/s: lag / "
        "overshoot / error 0.1 s after the stop, mm | outcomes bit-identical on a repeat |",
        "|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    base = np.median([r["wall_ms_per_push"] for r in by_dt[fine_dt]])
    for dt, rs in sorted(by_dt.items()):
        w = float(np.median([r["wall_ms_per_push"] for r in rs]))
        rest = [r["at_rest"] for r in rs]
        ft = [r["free_tracking"] for r in rs]
        match = "-" if dt == fine_dt else ("yes" if summary["matches"][f"{dt:g}"] else "**no**")
        c = float(np.median([r["cpu_ms_per_push"] for r in rs]))
        lines.append(
            f"| {1e3 * dt:g} ms | {match} | {w:.0f} ({c:.0f}) "
            f"| {np.median([r['sim_per_wall'] for r in rs]):.1f} "
            f"| {base / w:.1f}x "
            f"| {max(x['overshoot_below_rest_um'] for x in rest):.0f} / "
            f"{max(x['max_tilt_deg'] for x in rest):.2f} / {max(x['late_height_range_um'] for x in rest):.1f} "
            f"| {max(x['lag_mm'] for x in ft):.1f} / {max(x['overshoot_mm'] for x in ft):.2f} / "
            f"{max(x['settled_mm'] for x in ft):.2f} "
            f"| {'yes' if all(r['repeat_identical'] for r in rs) else 'no'} |"
        )
    lines.append("")
    lines.append(
        f"Largest step matching {1e3 * fine_dt:g} ms within the noise in every situation (every finer step "
        f"matching too): **{1e3 * summary['largest_matching']:g} ms**."
    )
    return "\n".join(lines)


def against_episode(summary: dict) -> str:
    """The coarser steps against the episode's step instead of the finest:
    what a trial at that step predicts of the episode's world."""
    ref = summary["reference"]
    lines = [
        f"Against the episode's step ({1e3 * ref:g} ms) instead of the finest: a trial at a "
        "coarser step predicts the episode's world this well (step / noise: the worst push's RMS "
        f"diff over its noise std at {1e3 * ref:g} ms, position and angle).",
        "",
        "| situation | dt | diff, mm (median / max) | diff, deg (median / max) "
        "| step / noise (worst push) | matches |",
        "|---|---|---|---|---|---|",
    ]  # fmt: skip
    for r in summary["rows"]:
        if r["dt"] == ref:
            continue
        lines.append(
            f"| {r['situation']} | {1e3 * r['dt']:g} ms "
            f"| {r['diff_mm_median']:.2f} / {r['diff_mm_max']:.2f} "
            f"| {r['diff_deg_median']:.2f} / {r['diff_deg_max']:.2f} "
            f"| {r['worst_ratio_pos']:.2f}, {r['worst_ratio_ang']:.2f} "
            f"| {'yes' if r['matches'] else '**no**'} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--steps",
        default=",".join(f"{s:g}" for s in STEPS),
        help="plant steps (s), comma-separated; the smallest is the reference",
    )
    parser.add_argument("--samples", type=int, default=5, help="samples per nominal push")
    parser.add_argument("--situations", default="wall_slide,gap_turn,slot,corner")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--episode-step",
        type=float,
        default=0.005,
        help="also compare the coarser steps with this one (s)",
    )
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--from-json", help="print the tables of an earlier --json, no run")
    args = parser.parse_args(argv)  # fmt: skip
    if args.from_json:
        with open(args.from_json) as f:
            saved = json.load(f)
        steps, results = tuple(saved["steps"]), saved["results"]
        print(markdown(summarise(results, steps), results, saved["samples"]))
        if args.episode_step in steps and args.episode_step > min(steps):
            print("\n" + against_episode(summarise(results, steps, args.episode_step)))
        return 0
    steps = tuple(sorted(float(s) for s in args.steps.split(",")))
    known = situations()
    names = [n.strip() for n in args.situations.split(",") if n.strip()]
    for n in names:
        if n not in known:
            parser.error(f"unknown situation {n!r}; known: {', '.join(known)}")
    started = time.perf_counter()
    log(f"steps {', '.join(f'{1e3 * s:g} ms' for s in steps)}, {args.samples} samples; {load()}")
    results = [run_situation(known[n], steps, args.samples, args.seed) for n in names]
    summary = summarise(results, steps)
    took = time.perf_counter() - started
    print(f"({load()} on {os.cpu_count()} cores; {took:.0f} s)\n")
    print(markdown(summary, results, args.samples))
    if args.episode_step in steps and args.episode_step > min(steps):
        print("\n" + against_episode(summarise(results, steps, args.episode_step)))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"steps": steps, "samples": args.samples, "seed": args.seed,
                       "wall_s": took, "results": results, "summary": summary}, f, indent=1)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
