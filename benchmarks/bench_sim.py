"""Benchmark of the Drake world: whole pushing episodes, an external check of
the simulated physics, and simulation speed.

Prints, as Markdown, three parts (``--parts`` picks some of them; a fourth,
``timestep``, runs only when asked):

* ``success``: the paper's two L-shape tasks (``scenarios/l_shape_free_a.yaml``
  and ``l_shape_free_b.yaml``) at the paper's noise (the scenarios' defaults:
  position sensing within a 1 cm disc, push direction within +/-10 deg),
  hydroelastic contact, three stiff support feet drawn from each seed, for the
  controllers ``handcoded``, ``geometric`` and ``learned`` over seeds
  ``0 .. --seeds - 1``. Episodes run in ``--workers`` spawned processes
  (:func:`drake_push.sim.episode.run_episodes`). Per task and controller:
  success rate, median pushes, simulated and wall time, re-plans, limit-cycle
  and chatter counts, final error, stop reasons. Wall times here are with
  every worker busy, so they are not the speed figures.
* ``yu``: Yu et al. 2016 (Table IV) in the Drake world with uniform support
  (``physics.supports: uniform``: the part's bottom face finely triangulated
  on the compliant table): a 90 mm, 837 g steel square (13 mm tall), a
  9.5 mm round pusher, pusher-part friction 0.25, contact 18 mm from the
  side's centre, 150 mm of contact travel along the side's inward normal
  (the pusher starts 3 mm short and moves 153 mm at ~20 mm/s, then holds
  still for 0.5 s). Final (dx, dy, dtheta) in the part's starting frame at
  plant steps of 2, 5 and 10 ms, beside the four published surfaces, their
  mean, and the quasi-static model (``simulate_push`` on
  ``uniform_supports(square, 20)``, as in ``bench_mechanics.py``).
* ``timestep``: the learned controller's episodes on both L tasks at plant
  steps of 5 ms and 10 ms (the default), same seeds: success, pushes, speed,
  tilt and final error.
* ``speed``: whole ``l_shape_free_a`` episodes with the learned controller, in
  this one process, one at a time (nothing else of this script runs
  meanwhile), ``--speed-seeds`` seeds, each without and with recording
  (``html=`` a temporary file, which also builds a Meshcat and writes the
  playback), interleaved A B / B A so that machine noise hits both alike.
  Simulated seconds per wall second (of ``Simulator.AdvanceTo`` alone, and of
  the whole episode), wall time per episode, its split into build (diagram,
  first plan, the learned controller's forward table) and simulation, and
  the recorded / plain ratio. Targets: at least 4x faster than real time
  with hydroelastic contact; an L-shape episode in under 10 s of wall time.
  One untimed warm-up (a learned controller and a Meshcat) comes first, so
  numba's cache load is not charged to the first episode.

Parts run in the order yu, speed, success, so the single-core figures are
taken before the worker pool starts. The load average of the machine is
printed with each part: the machine is shared, read timings with it.

Usage:
    python benchmarks/bench_sim.py [--seeds 5] [--workers 2] [--speed-seeds 3]
        [--parts yu,speed,success] [--quick] [--json OUT]

``--quick``: 2 seeds, 1 speed seed, the Yu push at 5 ms only (about 3 min).
Progress goes to stderr; the tables go to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
from common import ROOT as REPO
from common import load, load_variant, log, median, run_from_this_tree, scenario_path, variant_file

run_from_this_tree()

from bench_mechanics import YU_2016  # noqa: E402

from drake_push.registry import FREE_SPACE_CONTROLLERS  # noqa: E402
from drake_push.scenario import PLANT_CONFIG_DEFAULTS  # noqa: E402

L_TASKS = ("l_shape_free_a", "l_shape_free_b")
CONTROLLERS = FREE_SPACE_CONTROLLERS
#: Targets (from the issue).
REAL_TIME_TARGET = 4.0
EPISODE_WALL_TARGET_S = 10.0
#: The Yu et al. push.
YU_SIDE = 0.09
YU_MASS = 0.837
YU_HEIGHT = 0.013
YU_PUSHER_RADIUS = 0.00475
YU_MU = 0.25
YU_OFFSET = -0.018
YU_TRAVEL = 0.15
YU_APPROACH = 0.003
YU_SPEED = 0.02
YU_PUSH_HEIGHT = 0.002


# ------------------------------------------------------------- Yu et al. 2016


def yu_drake(time_step: float, checks: bool = True) -> dict:
    """The Yu et al. push in the Drake world at plant step ``time_step``.
    ``checks``: watch, every step once the push begins, the part's height
    and tilt and the numbers of hydroelastic and point contacts (a monitor
    that costs some wall time)."""
    from pydrake.all import (
        DiagramBuilder,
        EventStatus,
        PiecewisePolynomial,
        Simulator,
        TrajectorySource,
    )

    from drake_push.scenario import scenario_from_dict
    from drake_push.sim.world import add_world, planar_pose, tilt

    h, r = YU_SIDE / 2, YU_PUSHER_RADIUS
    scenario = scenario_from_dict(
        {
            "name": "yu_2016",
            "bounds": [-0.3, -0.4, 0.3, 0.2],
            "object": {
                "polygon": [[-h, -h], [h, -h], [h, h], [-h, h]],
                "mass": YU_MASS,
                "height": YU_HEIGHT,
            },
            "start": [0, 0, 0],
            "goal": [0, 0, 0],
            "pusher": {"radius": r},
            "physics": {
                "supports": "uniform",
                "plant": {"time_step": time_step},
                "friction": {"pusher_part": YU_MU, "part_table": 0.3, "part_obstacle": 0.25},
            },
        }
    )
    started = time.perf_counter()
    builder = DiagramBuilder()
    world = add_world(builder, scenario, None)
    duration = (YU_TRAVEL + YU_APPROACH) / YU_SPEED
    x0 = np.array([YU_OFFSET, h + r + YU_APPROACH, YU_PUSH_HEIGHT])
    x1 = x0 + [0.0, -(YU_TRAVEL + YU_APPROACH), 0.0]
    knots = [0.0, 0.5, 0.5 + duration, 1.0 + duration]
    trajectory = PiecewisePolynomial.FirstOrderHold(knots, np.array([x0, x0, x1, x1]).T)
    source = builder.AddSystem(TrajectorySource(trajectory, output_derivative_order=1))
    builder.Connect(
        source.get_output_port(), world.plant.get_desired_state_input_port(world.pusher)
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = world.plant.GetMyMutableContextFromRoot(context)
    world.plant.SetFreeBodyPose(plant_context, world.part_body, world.start_transform(np.zeros(3)))
    world.plant.SetPositions(plant_context, world.pusher, x0)
    build_s = time.perf_counter() - started
    heights, tilts, hydro, point = [], [], 0, 0

    def monitor(root_context):
        nonlocal hydro, point
        if root_context.get_time() < knots[1]:
            return EventStatus.Succeeded()
        X = world.plant.EvalBodyPoseInWorld(plant_context, world.part_body)
        heights.append(X.translation()[2] - world.part_z)
        tilts.append(math.degrees(tilt(X)))
        contacts = world.plant.get_contact_results_output_port().Eval(plant_context)
        hydro = max(hydro, contacts.num_hydroelastic_contacts())
        point = max(point, contacts.num_point_pair_contacts())
        return EventStatus.Succeeded()

    if checks:
        simulator.set_monitor(monitor)
    started = time.perf_counter()
    simulator.AdvanceTo(knots[-1])
    sim_wall = time.perf_counter() - started
    pose = planar_pose(world.plant.EvalBodyPoseInWorld(plant_context, world.part_body))
    return {
        "time_step": time_step,
        "dx_mm": pose[0] * 1e3,
        "dy_mm": pose[1] * 1e3,
        "dtheta_deg": math.degrees(pose[2]),
        "sim_time_s": knots[-1],
        "build_s": build_s,
        "sim_wall_s": sim_wall,
        "lift_mm": (min(heights) * 1e3, max(heights) * 1e3) if checks else None,
        "max_tilt_deg": max(tilts) if checks else None,
        "max_hydroelastic_contacts": hydro if checks else None,
        "max_point_contacts": point if checks else None,
    }


def yu_model() -> tuple[float, float, float]:
    from drake_push.mechanics import simulate_push, uniform_supports
    from drake_push.polygon import Polygon

    square = Polygon(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * YU_SIDE / 2)
    trail = simulate_push(
        square,
        uniform_supports(square, 20),
        [YU_OFFSET, YU_SIDE / 2 + YU_PUSHER_RADIUS],
        [0, -YU_TRAVEL],
        YU_MU,
        YU_PUSHER_RADIUS,
        300,
    )
    x, y, th = trail.displacement
    return x * 1e3, y * 1e3, math.degrees(th)


def bench_yu(time_steps: list[float]) -> dict:
    log(f"Yu et al. 2016 push at dt {', '.join(f'{dt * 1e3:g} ms' for dt in time_steps)}")
    runs = []
    for dt in time_steps:
        run = yu_drake(dt)
        log(
            f"  dt {dt * 1e3:g} ms: ({run['dx_mm']:.1f} mm, {run['dy_mm']:.1f} mm, "
            f"{run['dtheta_deg']:.1f} deg) in {run['sim_wall_s']:.1f} s wall"
        )
        runs.append(run)
    model = yu_model()
    mean = np.mean(list(YU_2016.values()), axis=0)
    print("## Yu et al. 2016 (Table IV) in the Drake world, uniform support\n")
    print(f"({load()})\n")
    print(
        "90 mm square, 837 g, 13 mm tall; 9.5 mm round pusher 2 mm above the table; "
        "pusher-part friction 0.25; contact 18 mm from the side's centre; 150 mm of "
        "contact travel along the inward normal at ~20 mm/s. Final displacement in "
        "the part's starting frame (push along -y, contact at x = -18 mm).\n"
    )
    print("| | x (mm) | y (mm) | theta (deg) |")
    print("| --- | --- | --- | --- |")
    for name, (x, y, th) in YU_2016.items():
        print(f"| published, {name} | {x:.1f} | {y:.1f} | {th:.1f} |")
    print(f"| published, mean of four | {mean[0]:.1f} | {mean[1]:.1f} | {mean[2]:.1f} |")
    print(
        f"| quasi-static model, uniform 400 supports | {model[0]:.1f} | {model[1]:.1f} "
        f"| {model[2]:.1f} |"
    )
    for run in runs:
        bold = "**" if run["time_step"] == PLANT_CONFIG_DEFAULTS["time_step"] else ""  # the default
        print(
            f"| {bold}Drake, dt {run['time_step'] * 1e3:g} ms{bold} | {bold}{run['dx_mm']:.1f}{bold} "
            f"| {bold}{run['dy_mm']:.1f}{bold} | {bold}{run['dtheta_deg']:.1f}{bold} |"
        )
    print()
    print(
        "| dt | minus published mean (mm, mm, deg) | minus model (mm, mm, deg) "
        "| minus the finest dt (mm, mm, deg) | part height during the push (µm) "
        "| max tilt (deg) | contacts: hydroelastic max / point max "
        "| simulated s | wall s (AdvanceTo) | sim s per wall s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    finest = min(runs, key=lambda run: run["time_step"])
    ref = np.array([finest["dx_mm"], finest["dy_mm"], finest["dtheta_deg"]])
    for run in runs:
        d = np.array([run["dx_mm"], run["dy_mm"], run["dtheta_deg"]])
        dm, dq, df = d - mean, d - np.array(model), d - ref
        lo, hi = run["lift_mm"]
        print(
            f"| {run['time_step'] * 1e3:g} ms | {dm[0]:+.1f}, {dm[1]:+.1f}, {dm[2]:+.1f} "
            f"| {dq[0]:+.1f}, {dq[1]:+.1f}, {dq[2]:+.1f} "
            f"| {df[0]:+.2f}, {df[1]:+.2f}, {df[2]:+.2f} | {lo * 1e3:.2f} to {hi * 1e3:.2f} "
            f"| {run['max_tilt_deg']:.4f} | {run['max_hydroelastic_contacts']} / "
            f"{run['max_point_contacts']} | {run['sim_time_s']:.2f} | {run['sim_wall_s']:.1f} "
            f"| {run['sim_time_s'] / run['sim_wall_s']:.2f} |"
        )
    print()
    return {"drake": runs, "model": model, "published_mean": mean.tolist()}


# --------------------------------------------------------------------- speed


def bench_speed(seeds: int) -> dict:
    from pydrake.geometry import Meshcat

    from drake_push.control.factory import make_controller
    from drake_push.sim.episode import run_episode

    scenario = load_variant("l_shape_free_a")
    log("speed: warm-up (learned controller's table, a Meshcat)")
    make_controller("learned", scenario.part, scenario.physics.friction.pusher_part)
    Meshcat()
    runs: dict[str, list[dict]] = {"plain": [], "recorded": []}
    with tempfile.TemporaryDirectory() as folder:
        for seed in range(seeds):
            order = ("plain", "recorded") if seed % 2 == 0 else ("recorded", "plain")
            for mode in order:
                html = Path(folder) / f"seed{seed}.html" if mode == "recorded" else None
                result = run_episode(scenario, "learned", seed, html=html).to_dict()
                result.pop("trajectory", None)
                result.pop("plan", None)
                result["html_bytes"] = html.stat().st_size if html is not None else 0
                runs[mode].append(result)
                log(
                    f"  seed {seed} {mode}: {result['stop_reason']}, {result['pushes']} pushes, "
                    f"{result['sim_time_s']:.1f} s simulated in {result['wall_time_s']:.1f} s wall "
                    f"(build {result['build_time_s']:.2f} s), "
                    f"{result['real_time_factor']:.2f}x real time"
                )
    print("## Speed: l_shape_free_a, learned controller, one process, one episode at a time\n")
    print(f"({load()})\n")
    print(
        "Simulated s per wall s: of `Simulator.AdvanceTo` alone (`real_time_factor`) and of "
        "the whole episode (build included). Build: diagram, first plan and the learned "
        "controller's forward table (`build_time_s`); with recording also the Meshcat. "
        "Simulation: the rest of the wall time (with recording: publishing and writing "
        "the HTML playback too).\n"
    )
    print(
        "| seed | recording | result | pushes | simulated s | wall s | build s | simulation s "
        "| sim/wall (AdvanceTo) | sim/wall (episode) | HTML MB |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for seed in range(seeds):
        for mode in ("plain", "recorded"):
            r = runs[mode][seed]
            print(
                f"| {seed} | {'on' if mode == 'recorded' else 'off'} | {r['stop_reason']} "
                f"| {r['pushes']} | {r['sim_time_s']:.1f} | {r['wall_time_s']:.1f} "
                f"| {r['build_time_s']:.2f} | {r['wall_time_s'] - r['build_time_s']:.1f} "
                f"| {r['real_time_factor']:.2f} | {r['sim_time_s'] / r['wall_time_s']:.2f} "
                f"| {r['html_bytes'] / 1e6:.1f} |"
            )
    print()
    summary = {}
    print(
        "| recording | median sim/wall (AdvanceTo) | median sim/wall (episode) "
        "| median wall s per episode | median build s | median simulation s "
        f"| >= {REAL_TIME_TARGET:g}x real time | episode < {EPISODE_WALL_TARGET_S:g} s wall |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for mode in ("plain", "recorded"):
        rs = runs[mode]
        rtf = statistics.median(r["real_time_factor"] for r in rs)
        whole = statistics.median(r["sim_time_s"] / r["wall_time_s"] for r in rs)
        wall = statistics.median(r["wall_time_s"] for r in rs)
        build = statistics.median(r["build_time_s"] for r in rs)
        simulation = statistics.median(r["wall_time_s"] - r["build_time_s"] for r in rs)
        summary[mode] = {"rtf": rtf, "episode_rtf": whole, "wall_s": wall, "build_s": build}
        print(
            f"| {'on' if mode == 'recorded' else 'off'} | {rtf:.2f} | {whole:.2f} | {wall:.1f} "
            f"| {build:.2f} | {simulation:.1f} "
            f"| {'met' if rtf >= REAL_TIME_TARGET else 'NOT met'} "
            f"| {'met' if wall < EPISODE_WALL_TARGET_S else 'NOT met'} |"
        )
    ratios = [r["wall_time_s"] / p["wall_time_s"] for p, r in zip(runs["plain"], runs["recorded"])]
    rtf_ratios = [
        p["real_time_factor"] / r["real_time_factor"]
        for p, r in zip(runs["plain"], runs["recorded"])
    ]
    print()
    print(
        f"Recorded / plain, per seed (same seed: same episode): wall time "
        f"{', '.join(f'{x:.2f}' for x in ratios)} (median {statistics.median(ratios):.2f}); "
        f"AdvanceTo speed plain / recorded {', '.join(f'{x:.2f}' for x in rtf_ratios)} "
        f"(median {statistics.median(rtf_ratios):.2f}).\n"
    )
    return {"runs": runs, "summary": summary, "wall_ratio": ratios, "rtf_ratio": rtf_ratios}


# ------------------------------------------------------------------- success


def bench_success(seeds: int, workers: int) -> dict:
    from drake_push.sim.episode import run_episodes

    jobs = [
        (scenario_path(task), controller, seed)
        for task in L_TASKS
        for controller in CONTROLLERS
        for seed in range(seeds)
    ]
    log(f"success: {len(jobs)} episodes over {workers} workers")
    started = time.perf_counter()
    results = run_episodes(jobs, workers)
    total = time.perf_counter() - started
    log(f"  done in {total:.0f} s")
    print(
        f"## Success on the paper's L-shape tasks ({seeds} seeds, {workers} workers, "
        f"{len(jobs)} episodes in {total:.0f} s)\n"
    )
    print(f"({load()})\n")
    print(
        "Noise: the scenarios' defaults (position sensing within a 1 cm disc, push "
        "direction within +/-10 deg); three stiff support feet drawn from each seed; "
        "hydroelastic contact, dt 5 ms; success when the true pose is within 1 cm and "
        "0.1 rad of the goal between two pushes; budget 300 pushes / 900 s simulated. "
        "Medians over all episodes (pushes and times of successes only). Lifted: pushes "
        "whose approach needed the pusher lifted over the part. Tilt: the largest angle "
        "between the part's z axis and the world's in the episode (it rests flat on its "
        f"feet). Wall times with {workers} episodes running at once.\n"
    )
    print(
        "| task | controller | success | pushes (median) | simulated s (median) "
        "| wall s (median) | sim/wall (median) | re-plans (median / max) | limit cycles "
        "| chatter | lifted pushes (median) | part tilt deg (median / max) "
        "| final error mm, rad (median) | stop reasons |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    table = {}
    for task in L_TASKS:
        for controller in CONTROLLERS:
            rs = [
                r
                for (path, c, _), r in zip(jobs, results)
                if Path(path).stem == task and c == controller
            ]
            done = [r for r in rs if "error" not in r]
            ok = [r for r in done if r["success"]]
            reasons = Counter(
                r.get("stop_reason", "error") if "error" not in r else "error" for r in rs
            )
            replans = [r["replans"] for r in done]
            table[(task, controller)] = rs
            print(
                f"| {task} | {controller} | {len(ok)}/{len(rs)} "
                f"| {median([r['pushes'] for r in ok], '{:.0f}')} "
                f"| {median([r['sim_time_s'] for r in ok])} "
                f"| {median([r['wall_time_s'] for r in ok])} "
                f"| {median([r['real_time_factor'] for r in done], '{:.2f}')} "
                f"| {median(replans, '{:.0f}')} / {max(replans) if replans else '-'} "
                f"| {sum(r['limit_cycle'] for r in done)} | {sum(r['chatter'] for r in done)} "
                f"| {median([r.get('lifted_pushes') for r in done], '{:.0f}')} "
                f"| {median([r.get('max_tilt_deg') for r in done])} / "
                f"{max((r.get('max_tilt_deg') or 0 for r in done), default=0):.1f} "
                f"| {median([r['final_error']['position'] * 1e3 for r in done])}, "
                f"{median([r['final_error']['angle'] for r in done], '{:.3f}')} "
                f"| {', '.join(f'{k} {v}' for k, v in sorted(reasons.items()))} |"
            )
    print()
    errors = [r for r in results if "error" in r]
    for r in errors:
        print(f"- error: {r['scenario']} {r['controller']} seed {r['seed']}: {r['error']}")
    if errors:
        print()
    return {"results": results, "total_wall_s": total}


# ---------------------------------------------------------------------- main


def bench_time_step(seeds: int, workers: int) -> dict:
    """The learned controller's L-task episodes at plant steps of 5 and 10 ms
    (the same seeds, so the same feet and noise draws)."""
    from drake_push.sim.episode import run_episodes

    folder = Path(tempfile.mkdtemp(prefix="bench_sim_dt_"))
    jobs, keys = [], []
    for task in L_TASKS:
        for dt in (0.005, 0.01):
            path = variant_file(task, folder, {"physics.plant.time_step": dt})
            for seed in range(seeds):
                jobs.append((path, "learned", seed))
                keys.append((task, dt))
    log(f"time step: {len(jobs)} episodes over {workers} workers")
    started = time.perf_counter()
    results = run_episodes(jobs, workers)
    total = time.perf_counter() - started
    print(f"## Plant time step on whole episodes (learned controller, {seeds} seeds)\n")
    print(f"({load()}; {len(jobs)} episodes over {workers} workers in {total:.0f} s)\n")
    print(
        "| task | dt | success | pushes (median) | sim/wall (median, 2 workers) "
        "| part tilt deg (max) | final error mm (median) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    rows = {}
    for key, result in zip(keys, results):
        rows.setdefault(key, []).append(result)
    for (task, dt), group in rows.items():
        ok = [r for r in group if "error" not in r]
        print(
            f"| {task} | {dt * 1000:g} ms | {sum(r['success'] for r in ok)}/{len(group)} "
            f"| {median([r['pushes'] for r in ok], '{:.0f}')} "
            f"| {median([r['real_time_factor'] for r in ok], '{:.2f}')} "
            f"| {max(r['max_tilt_deg'] for r in ok):.2f} "
            f"| {median([1000 * r['final_error']['position'] for r in ok])} |"
        )
    print()
    return {"results": results, "total_wall_s": total}


def header() -> None:
    import pydrake

    try:
        commit = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "?"
    version = getattr(pydrake, "__version__", None)
    if version is None:
        from importlib.metadata import version as dist_version

        version = dist_version("drake")
    print(
        f"Commit {commit}; Python {platform.python_version()}, drake {version}, "
        f"{os.cpu_count()} cores; {load()}.\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds per task and controller")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (success)")
    parser.add_argument("--speed-seeds", type=int, default=3, help="seeds of the speed part")
    parser.add_argument(
        "--parts",
        default="yu,speed,success",
        help="comma-separated: yu, speed, success, timestep (not run by default)",
    )
    parser.add_argument("--quick", action="store_true", help="2 seeds, 1 speed seed, Yu at 5 ms")
    parser.add_argument("--json", type=Path, help="write every raw result here")
    args = parser.parse_args()
    parts = {p.strip() for p in args.parts.split(",") if p.strip()}
    unknown = parts - {"yu", "speed", "success", "timestep"}
    if unknown:
        parser.error(f"unknown parts: {', '.join(sorted(unknown))}")
    if args.quick:
        args.seeds, args.speed_seeds = 2, 1
    time_steps = [PLANT_CONFIG_DEFAULTS["time_step"]] if args.quick else [0.002, 0.005, 0.01]
    started = time.perf_counter()
    header()
    out: dict = {"args": {k: str(v) for k, v in vars(args).items()}}
    if "yu" in parts:
        out["yu"] = bench_yu(time_steps)
    if "speed" in parts:
        out["speed"] = bench_speed(args.speed_seeds)
    if "success" in parts:
        out["success"] = bench_success(args.seeds, args.workers)
    if "timestep" in parts:
        out["timestep"] = bench_time_step(args.seeds, args.workers)
    total = time.perf_counter() - started
    print(f"Whole benchmark: {total:.0f} s wall.")
    log(f"done in {total:.0f} s")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
