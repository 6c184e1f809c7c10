"""What the simulated world costs, and what each cheaper world changes.

Candidate worlds (``VARIANTS``: the support's contact, Drake's discrete
approximation, the plant step and the push speed, each a set of scenario
overrides) are measured two ways, in this one process:

* ``pushes``: the same nominal pushes in five situations (free space, and the
  four contact situations of ``bench_timestep.py``: sliding along a wall,
  turning on a gap's edge, insertion into a slot, pushing into a corner),
  each repeated over ``--samples`` draws of the episodes' uncertainty (feet
  set ``s``, a push-direction error within +/-10 deg), in the private trial
  world (:class:`drake_push.sim.trials.TrialWorld`) at each variant's step.
  Every outcome ``(dx, dy, dtheta)`` is compared with the same push in the
  fine **reference** (hydroelastic feet, 2 ms steps, the push speed of
  today): per nominal push, the RMS difference over the samples against
  that push's own noise spread (the std over the samples in the reference,
  floored at 0.5 mm and 0.5 deg as in ``bench_timestep.py``). A variant
  **matches** where no push of any situation moves by more than its noise.
  CPU time per push and per plant step are printed beside it.
* ``sensed``: the same pushes as an episode's executor makes them: the
  pusher placed by a pose estimate off by a sensing error (uniform in the
  ``noise.position`` disc), lowered the sensing margin short of the
  estimated contact, closing in and pushing on to the estimated end. The
  spread is then the episodes' own (feet, direction and sensing), the one
  an episode's outcome is judged against.
* ``episodes``: whole episodes (``run_episode`` in this process, the
  diagram built each time, as a sweep's worker does) on a few scenarios
  with the learned controller: CPU time per push and per simulated second,
  plant steps per push, success and pushes.

Usage:
    python benchmarks/bench_world_cost.py [--parts pushes,episodes]
        [--variants hydro_5,point_lagged_10,...] [--samples 5]
        [--situations free,wall_slide,gap_turn,slot,corner]
        [--episodes l_shape_free_a,wall_slide,gap_turn] [--seeds 2] [--json OUT]

Progress goes to stderr, the tables (Markdown) to stdout.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time

import numpy as np
from bench_timestep import (  # noqa: I001 (benchmarks/ is on sys.path)
    FLOOR_DEG,
    FLOOR_MM,
    Push,
    Situation,
    direction_errors,
    rotate,
    situations,
)
from common import ROOT, load, log, run_from_this_tree

run_from_this_tree()

#: name -> (what it is, overrides). ``physics.plant.time_step`` also sets
#: the trial world's step here (the pushes part measures in the trial world).
HYDRO = {"physics.foot_contact": "hydroelastic"}
VARIANTS: dict[str, tuple[str, dict]] = {
    "reference": ("hydroelastic feet, 2 ms", {**HYDRO, "physics.plant.time_step": 0.002}),
    "default": ("the defaults: point feet, lagged, 10 ms", {}),
    "hydro_5": ("hydroelastic feet, 5 ms (8c45f01's episodes)",
                {**HYDRO, "physics.plant.time_step": 0.005}),  # fmt: skip
    "hydro_10": ("hydroelastic feet, 10 ms (8c45f01's trials)",
                 {**HYDRO, "physics.plant.time_step": 0.01}),  # fmt: skip
    "hydro_1": ("hydroelastic feet, 1 ms", {**HYDRO, "physics.plant.time_step": 0.001}),
    "hydro_coarse_10": (
        "hydroelastic feet, 4x coarser foot mesh, 10 ms",
        {**HYDRO, "physics.plant.time_step": 0.01, "_foot_resolution": 2.0},
    ),
    "point_lagged_5": (
        "point feet, lagged, 5 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.005},
    ),
    "point_lagged_10": (
        "point feet, lagged, 10 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01},
    ),
    "point_lagged_20": (
        "point feet, lagged, 20 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.02},
    ),
    "point_lagged_40": (
        "point feet, lagged, 40 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.04},
    ),
    "point_lagged_5_pc": (
        "point feet, lagged, 5 ms, 2x coarser pusher mesh",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.005,
         "_pusher_resolution": 2.0},
    ),  # fmt: skip
    "point_lagged_10_pc": (
        "point feet, lagged, 10 ms, 2x coarser pusher mesh",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "_pusher_resolution": 2.0},
    ),  # fmt: skip
    "point_lagged_10_s3": (
        "point feet sinking 0.3 mm, lagged, 10 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01, "_foot_sink": 3.0},
    ),
    "point_lagged_10_s10": (
        "point feet sinking 1 mm, lagged, 10 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01, "_foot_sink": 10.0},
    ),
    "point_lagged_10_st": (
        "point feet, lagged, 10 ms, stiction tolerance 1e-3 m/s",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "physics.plant.stiction_tolerance": 0.001},
    ),  # fmt: skip
    "point_similar_10": (
        "point feet, similar, 10 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "physics.plant.discrete_contact_approximation": "similar"},
    ),  # fmt: skip
    "point_sap_10": (
        "point feet, sap, 10 ms",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "physics.plant.discrete_contact_approximation": "sap"},
    ),  # fmt: skip
    "point_lagged_10_v10": (
        "point feet, lagged, 10 ms, push 0.1 m/s",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "pusher.push_speed": 0.1},
    ),  # fmt: skip
    "point_lagged_5_v10": (
        "point feet, lagged, 5 ms, push 0.1 m/s",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.005,
         "pusher.push_speed": 0.1},
    ),  # fmt: skip
    "point_lagged_10_v08": (
        "point feet, lagged, 10 ms, push 0.08 m/s",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "pusher.push_speed": 0.08},
    ),  # fmt: skip
    "point_lagged_10_a10": (
        "point feet, lagged, 10 ms, closing in at 0.1 m/s",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "pusher.approach_speed": 0.1},
    ),  # fmt: skip
    "point_lagged_10_a15": (
        "point feet, lagged, 10 ms, closing in at 0.15 m/s",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.01,
         "pusher.approach_speed": 0.15},
    ),  # fmt: skip
    "point_lagged_20_v10": (
        "point feet, lagged, 20 ms, push 0.1 m/s",
        {"physics.foot_contact": "point", "physics.plant.time_step": 0.02,
         "pusher.push_speed": 0.1},
    ),  # fmt: skip
}
DEFAULT_VARIANTS = (
    "hydro_5", "hydro_10", "hydro_coarse_10", "point_lagged_5", "point_lagged_10",
    "point_lagged_20", "point_lagged_40", "point_similar_10", "point_sap_10",
    "point_lagged_10_v10", "point_lagged_20_v10",
)  # fmt: skip
PUSH_LENGTH = 0.02


def free_situation() -> Situation:
    """The L of ``l_shape_free_a`` (centroid frame) in free space, pushed on
    several edges."""
    pose = (0.1, 0.1, 0.3)
    return Situation("free", "l_shape_free_a", "the L in free space", (
        Push("long edge near the corner, straight", pose, (-0.025, -0.02833333), 0.0),
        Push("long edge near the end, straight (turns)", pose, (0.05, -0.02833333), 0.0),
        Push("long edge mid, 30 deg", pose, (0.01, -0.02833333), 30.0),
        Push("short end, straight", pose, (0.06166667, -0.013), 0.0),
        Push("inner edge, -40 deg", pose, (0.03, 0.00166667), -40.0),
    ))  # fmt: skip


def variant_scenario(name: str, base, trial_step_from_plant: bool):
    """``base`` with the variant's overrides; the trial world's step is the
    plant's when ``trial_step_from_plant`` (as the pushes part measures)."""
    from drake_push.scenario import with_overrides

    overrides = {k: v for k, v in VARIANTS[name][1].items() if not k.startswith("_")}
    step = overrides.pop("physics.plant.time_step", None)
    scenario = with_overrides(base, [f"{k}={v}" for k, v in overrides.items()])
    if step is not None:
        plant = dict(scenario.physics.plant)
        plant["time_step"] = float(step)  # unchecked: 40 ms is past the loader's range
        physics = dataclasses.replace(scenario.physics, plant=tuple(plant.items()))
        scenario = dataclasses.replace(scenario, physics=physics)
    if trial_step_from_plant:
        step = scenario.physics.time_step if step is not None else scenario.context.trial_time_step
        scenario = dataclasses.replace(
            scenario, context=dataclasses.replace(scenario.context, trial_time_step=float(step))
        )
    return scenario


class resolutions:
    """Scales the hydroelastic feet's and the pusher's resolution hints and
    the point feet's sink (knobs not in the scenario format) while a
    variant's world is built."""

    def __init__(self, variant: str):
        knobs = VARIANTS[variant][1]
        self.factors = {"FOOT_RESOLUTION": knobs.get("_foot_resolution", 1.0),
                        "PUSHER_RESOLUTION": knobs.get("_pusher_resolution", 1.0),
                        "FOOT_SINK": knobs.get("_foot_sink", 1.0)}  # fmt: skip

    def __enter__(self):
        import drake_push.sim.world as world

        self.world = world
        self.saved = {name: getattr(world, name) for name in self.factors}
        for name, factor in self.factors.items():
            setattr(world, name, self.saved[name] * factor)

    def __exit__(self, *exc):
        for name, value in self.saved.items():
            setattr(self.world, name, value)


def measure_pushes(sit: Situation, variant: str, samples: int, seed: int,
                   sensed: bool = False) -> dict:  # fmt: skip
    from drake_push.scenario import load_scenario
    from drake_push.sim.diagram import SENSING_MARGIN_EXTRA
    from drake_push.sim.trials import TRIAL_BACK_OFF, TRIAL_SETTLE, TrialWorld

    base = load_scenario(ROOT / "scenarios" / f"{sit.scenario}.yaml")
    scenario = variant_scenario(variant, base, trial_step_from_plant=True)
    with resolutions(variant):
        tw = TrialWorld(scenario, samples=samples, seed=seed)
    errors = direction_errors(base, len(sit.pushes), samples, seed)
    offsets = sensing_offsets(base, len(sit.pushes), samples, seed)
    margin = base.noise.position + SENSING_MARGIN_EXTRA
    out = np.full((len(sit.pushes), samples, 3), np.nan)
    cpu = np.zeros((len(sit.pushes), samples))
    failures = []
    for i, p in enumerate(sit.pushes):
        nominal = p.vector(base.part)
        for s in range(samples):
            started = time.process_time()
            try:
                vector = rotate(nominal, errors[i, s])
                if sensed:
                    out[i, s] = sensed_push(tw, np.array(p.pose), offsets[i, s],
                                            np.array(p.point), vector, s, margin)  # fmt: skip
                else:
                    out[i, s] = tw.push(np.array(p.pose), np.array(p.point), vector, s)
            except Exception as error:  # a step Drake refuses: reported, not raised
                failures.append(f"{p.label} sample {s}: {type(error).__name__}: {error}"[:160])
            cpu[i, s] = time.process_time() - started
    tw.close()
    dt = scenario.context.trial_time_step
    if sensed:
        back = TRIAL_BACK_OFF + margin
        sim = back / scenario.pusher.closing_speed + PUSH_LENGTH / scenario.pusher.push_speed
    else:
        sim = (TRIAL_BACK_OFF + PUSH_LENGTH) / scenario.pusher.push_speed
    sim += TRIAL_SETTLE
    return {"outcomes": out.tolist(), "cpu_s": cpu.tolist(), "dt": dt,
            "steps_per_push": sim / dt, "failures": failures}  # fmt: skip


def sensed_push(tw, pose, offset, point, vector, sample: int, margin: float) -> np.ndarray:
    """One push as an episode's executor makes it, in the trial world: the
    part at ``pose`` on feet set ``sample``, the pusher placed by the
    *estimate* ``pose + offset`` (a sensing error): lowered ``margin`` plus
    the trial back-off short of the estimated contact at ``point`` (part
    frame), closing in and pushing on along ``vector`` at the push speed to
    the estimated end. The displacement of the true part, in its starting
    frame."""
    from pydrake.trajectories import PiecewisePolynomial

    from drake_push.mechanics.push import pusher_start
    from drake_push.polygon import rotation
    from drake_push.sim.trials import (
        TRIAL_BACK_OFF,
        TRIAL_SETTLE,
        displacement_in_frame,
    )
    from drake_push.sim.world import planar_pose

    world, plant = tw.world, tw.world.plant
    context, simulator = tw._context_for(sample)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetFreeBodyPose(plant_context, world.part_body, world.start_transform(pose))
    estimate = np.asarray(pose, dtype=np.float64) + np.asarray(offset, dtype=np.float64)
    length = float(np.linalg.norm(vector))
    u_P = vector / max(length, 1e-12)
    p_PTouch = pusher_start(tw.scenario.part, point[None], tw.scenario.pusher.radius)[0]
    R_WP = rotation(estimate[2])
    back = margin + TRIAL_BACK_OFF
    p_WStart = estimate[:2] + R_WP @ (p_PTouch - back * u_P)
    u_W = R_WP @ u_P
    plant.SetPositions(plant_context, world.pusher, [p_WStart[0], p_WStart[1], tw.push_height])
    speed, closing_speed = tw.scenario.pusher.push_speed, tw.scenario.pusher.closing_speed
    closing, duration = back / closing_speed, back / closing_speed + length / speed
    # Closing in at the approach speed up to the estimated contact, then the push.
    p_WTouch = p_WStart + back * u_W
    p_WEnd = p_WTouch + length * u_W
    z = tw.push_height
    knots = np.array([[*p_WStart, z], [*p_WTouch, z], [*p_WEnd, z], [*p_WEnd, z]]).T
    tw.pusher_source.UpdateTrajectory(
        PiecewisePolynomial.FirstOrderHold([0.0, closing, duration, duration + 1.0], knots)
    )
    simulator.Initialize()
    simulator.AdvanceTo(duration + TRIAL_SETTLE)
    after = planar_pose(plant.EvalBodyPoseInWorld(plant_context, world.part_body))
    return displacement_in_frame(np.asarray(pose), after)


def sensing_offsets(scenario, pushes: int, samples: int, seed: int) -> np.ndarray:
    """``(pushes, samples, 3)`` estimate errors: uniform in the disc of
    ``noise.position`` and within ``noise.angle``, as the episodes' sensor
    draws them; the same for every variant."""
    rng = np.random.default_rng([seed, 24, 1])
    radius = scenario.noise.position * np.sqrt(rng.uniform(size=(pushes, samples)))
    angle = rng.uniform(0.0, 2 * np.pi, (pushes, samples))
    turn = scenario.noise.angle * rng.uniform(-1.0, 1.0, (pushes, samples))
    return np.stack([radius * np.cos(angle), radius * np.sin(angle), turn], axis=-1)


def compare(reference: np.ndarray, outcomes: np.ndarray) -> dict:
    """Per nominal push, the RMS difference over the samples against the
    reference's noise std (floored); the worst ratios and the differences."""
    xy = 1e3 * reference[..., :2]
    std_mm = np.sqrt(xy.var(axis=1).sum(axis=1))
    std_deg = np.degrees(reference[..., 2]).std(axis=1)
    d = outcomes - reference
    dpos = 1e3 * np.hypot(d[..., 0], d[..., 1])
    dang = np.degrees(np.abs(d[..., 2]))
    rms_pos = np.sqrt(np.mean(dpos**2, axis=1))
    rms_ang = np.sqrt(np.mean(dang**2, axis=1))
    ratio_pos = rms_pos / np.maximum(std_mm, FLOOR_MM)
    ratio_ang = rms_ang / np.maximum(std_deg, FLOOR_DEG)
    finite = bool(np.all(np.isfinite(outcomes)))
    return {
        "median_mm": float(np.nanmedian(dpos)), "max_mm": float(np.nanmax(dpos)),
        "median_deg": float(np.nanmedian(dang)), "max_deg": float(np.nanmax(dang)),
        "worst_pos": float(np.nanmax(ratio_pos)) if finite else math.inf,
        "worst_ang": float(np.nanmax(ratio_ang)) if finite else math.inf,
        "noise_mm": float(np.median(std_mm)), "noise_deg": float(np.median(std_deg)),
        "matches": finite and bool(np.all(ratio_pos <= 1.0) and np.all(ratio_ang <= 1.0)),
    }  # fmt: skip


def pushes_part(variants, names, samples: int, seed: int, sensed: bool = False) -> dict:
    table = {**situations(), "free": free_situation()}
    results: dict[str, dict] = {}
    for name in names:
        sit = table[name]
        results[name] = {}
        for variant in ("reference", *variants):
            started = time.perf_counter()
            results[name][variant] = measure_pushes(sit, variant, samples, seed, sensed)
            cpu = np.median(results[name][variant]["cpu_s"])
            log(f"pushes: {name} {variant}: {1e3 * cpu:.0f} ms CPU per push "
                f"({time.perf_counter() - started:.0f} s)")  # fmt: skip
    return results


def print_pushes(results: dict, variants, title: str) -> dict:
    print(f"\n## {title}\n")
    print("Differences from the reference over every push and sample (median / max); "
          "worst: the largest ratio of a push's RMS difference to its noise std (<= 1 matches).\n")
    print("| situation | variant | CPU ms per push | plant steps per push | CPU ms per step "
          "| diff mm | diff deg | noise mm / deg | worst pos / ang | matches |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    verdict = {v: True for v in variants}
    cost = {v: [] for v in ("reference", *variants)}
    for name, by_variant in results.items():
        ref = np.asarray(by_variant["reference"]["outcomes"])
        for variant in ("reference", *variants):
            r = by_variant[variant]
            cpu = 1e3 * float(np.median(r["cpu_s"]))
            cost[variant].append(cpu)
            c = compare(ref, np.asarray(r["outcomes"]))
            if variant != "reference":
                verdict[variant] &= c["matches"]
            print(f"| {name} | {variant} | {cpu:.1f} | {r['steps_per_push']:.0f} "
                  f"| {cpu / r['steps_per_push']:.2f} "
                  f"| {c['median_mm']:.2f} / {c['max_mm']:.2f} | {c['median_deg']:.2f} / {c['max_deg']:.2f} "
                  f"| {c['noise_mm']:.2f} / {c['noise_deg']:.2f} | {c['worst_pos']:.2f} / {c['worst_ang']:.2f} "
                  f"| {'yes' if variant == 'reference' or c['matches'] else 'NO'}"
                  + (f" ({len(r['failures'])} failed)" if r["failures"] else "") + " |")  # fmt: skip
    names = list(results)
    print("\nWorst push's RMS difference over its noise std, position / angle "
          "(<= 1 matches), per situation:\n")
    print(f"| variant | {' | '.join(names)} |\n|---|{'---|' * len(names)}")
    for variant in variants:
        cells = []
        for name in names:
            ref = np.asarray(results[name]["reference"]["outcomes"])
            c = compare(ref, np.asarray(results[name][variant]["outcomes"]))
            cell = f"{c['worst_pos']:.2f} / {c['worst_ang']:.2f}"
            cells.append(cell if c["matches"] else f"**{cell}**")
        print(f"| {variant} | {' | '.join(cells)} |")
    base = next((b for b in ("hydro_5",) if b in cost), "reference")
    print(f"\n| variant | what | CPU per push: {base} / variant (median over situations) "
          "| matches everywhere |")
    print("|---|---|---|---|")
    for variant in variants:
        ratio = float(np.median(np.asarray(cost[base]) / np.asarray(cost[variant])))
        print(f"| {variant} | {VARIANTS[variant][0]} | {ratio:.2f} "
              f"| {'yes' if verdict[variant] else 'NO'} |")  # fmt: skip
    return verdict


def episodes_part(variants, scenarios, seeds: int) -> dict:
    from drake_push.scenario import load_scenario
    from drake_push.sim.episode import run_episode

    out: dict[str, dict] = {}
    for variant in variants:
        out[variant] = {}
        for name in scenarios:
            base = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
            scenario = variant_scenario(variant, base, trial_step_from_plant=False)
            runs = []
            for seed in range(seeds):
                started, started_cpu = time.perf_counter(), time.process_time()
                with resolutions(variant):
                    result = run_episode(scenario, "learned", seed)
                runs.append({
                    "cpu_s": time.process_time() - started_cpu,
                    "wall_s": time.perf_counter() - started,
                    "pushes": result.pushes, "success": result.success,
                    "sim_s": result.sim_time_s, "dt": scenario.physics.time_step,
                    "final_error": result.final_error,
                })  # fmt: skip
            out[variant][name] = runs
            per_push = sum(r["cpu_s"] for r in runs) / max(1, sum(r["pushes"] for r in runs))
            log(f"episodes: {variant} {name}: {1e3 * per_push:.0f} ms CPU per push")
    return out


def print_episodes(results: dict) -> None:
    print("\n## Whole episodes (learned controller, diagram built each time, this process)\n")
    print("| variant | scenario | episodes | solved | pushes (mean) | CPU s per episode "
          "| CPU ms per push | plant steps per push | simulated s per push |")
    print("|---|---|---|---|---|---|---|---|---|")
    for variant, by_scenario in results.items():
        for name, runs in by_scenario.items():
            pushes = sum(r["pushes"] for r in runs)
            cpu = sum(r["cpu_s"] for r in runs)
            sim = sum(r["sim_s"] for r in runs)
            print(f"| {variant} | {name} | {len(runs)} | {sum(r['success'] for r in runs)} "
                  f"| {pushes / len(runs):.1f} | {cpu / len(runs):.2f} | {1e3 * cpu / max(pushes, 1):.0f} "
                  f"| {sim / runs[0]['dt'] / max(pushes, 1):.0f} | {sim / max(pushes, 1):.2f} |")  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--parts", default="pushes,sensed,episodes")
    parser.add_argument("--variants", default=",".join(DEFAULT_VARIANTS))
    parser.add_argument("--situations", default="free,wall_slide,gap_turn,slot,corner")
    parser.add_argument("--samples", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", default="l_shape_free_a,wall_slide,gap_turn")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--json", default=None)
    parser.add_argument("--from-json", default=None, help="print the tables of a saved run")
    args = parser.parse_args(argv)
    if args.from_json:
        with open(args.from_json) as handle:
            saved = json.load(handle)
        variants = [v for v in saved["variants"] if v != "reference"]
        for v, spec in saved["variants"].items():
            VARIANTS.setdefault(v, tuple(spec))
        print("# The world's cost (a saved run)")
        if "pushes" in saved:
            print_pushes(saved["pushes"], variants, "Trial pushes (feet and push-direction "
                         "noise) against the reference (hydroelastic feet, 2 ms)")  # fmt: skip
        if "sensed" in saved:
            print_pushes(saved["sensed"], variants, "Episode pushes (the pusher placed by a "
                         "pose estimate 1 cm off, closing in through the sensing margin; feet "
                         "and direction noise) against the reference")  # fmt: skip
        if "episodes" in saved:
            print_episodes(saved["episodes"])
        return 0
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variants {unknown}; known: {', '.join(VARIANTS)}")
    parts = set(args.parts.split(","))
    print(f"# The world's cost ({load()})")
    saved: dict = {"variants": {v: VARIANTS[v] for v in ("reference", *variants)}}
    names = args.situations.split(",")
    if "pushes" in parts:
        saved["pushes"] = pushes_part(variants, names, args.samples, args.seed)
        saved["verdict"] = print_pushes(
            saved["pushes"], variants,
            "Trial pushes (feet and push-direction noise) against the reference "
            "(hydroelastic feet, 2 ms)",
        )  # fmt: skip
    if "sensed" in parts:
        saved["sensed"] = pushes_part(variants, names, args.samples, args.seed, sensed=True)
        saved["sensed_verdict"] = print_pushes(
            saved["sensed"], variants,
            "Episode pushes (the pusher placed by a pose estimate 1 cm off, closing in "
            "through the sensing margin; feet and direction noise) against the reference",
        )  # fmt: skip
    if "episodes" in parts:
        saved["episodes"] = episodes_part(variants, args.episodes.split(","), args.seeds)
        print_episodes(saved["episodes"])
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(saved, handle)
    return 0


if __name__ == "__main__":
    sys.exit(main())
