"""Benchmark of the trials that learn a context rule: 9415d43 against now.

For each contact scenario (a pose in contact, the actions 9415d43's executor
could make there, both trial samples: one rule's trials) it prints, as
Markdown:

* per-trial wall time (median) and per-rule wall time (all the rule's
  trials, ``TrialWorld.run``) of 9415d43 (run in a subprocess from a
  checkout of it, ``--baseline``) and of the current code, serial and with
  one worker process, and the largest outcome difference from 9415d43;
* an ablation: the current code with each lever turned off
  (``cpp_pusher=False``: the Python ``TrialPusher``; ``feet_contexts=False``:
  the whole default context and the feet roles reset at every trial), both
  off (9415d43's computation in the current code), and with a worker.

The old and new runs alternate, scenario by scenario, in one process tree,
so that the machine's load falls on both alike; CPU time is printed beside
wall time (the machine may be shared), and with ``--repeats N`` the fastest
of N rules is kept. The load average is printed. Each variant learns its
rule twice in one world and times the second (the first warms up and, with
a worker, starts it; its time is printed too).

Usage:
    git worktree add /tmp/base9415 9415d43
    python benchmarks/bench_trials.py [--baseline /tmp/base9415] [--repeats 1]
        [--scenarios wall_slide,corner_trap,peg_in_hole_seated] [--json OUT]

The rule's actions and pose come from ``tests/data/trials_9415d43.json``
(recorded from 9415d43: its executor's available pushes at each pose).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from common import ROOT, load, log

FIXTURE = ROOT / "tests" / "data" / "trials_9415d43.json"
KEY = 11  # the direction errors' stream, as a rule's context would pick


def measure(name: str, options: dict) -> dict:
    """One rule's trials at the fixture's pose with this process's code."""
    from drake_push import load_scenario
    from drake_push.control.actions import generate_actions
    from drake_push.sim.trials import TrialWorld

    record = json.loads(FIXTURE.read_text())[name]
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    actions = generate_actions(scenario.part)
    available = np.zeros(len(actions), bool)
    available[record["available"]] = True
    built = time.perf_counter()
    world = TrialWorld(scenario, 2, 0, 0.002, **options)
    build_s = time.perf_counter() - built
    per_trial: list[float] = []
    push = world.push

    def timed(*args):
        started = time.perf_counter()
        outcome = push(*args)
        per_trial.append(time.perf_counter() - started)
        return outcome

    world.push = timed  # run() calls it for every trial made in this process
    first = time.perf_counter()
    world.run(
        np.array(record["pose"]), actions, available, key=KEY
    )  # warm-up (and a worker's start)
    first = time.perf_counter() - first
    per_trial.clear()
    cpu, wall = time.process_time(), time.perf_counter()
    result = world.run(np.array(record["pose"]), actions, available, key=KEY)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    if hasattr(world, "close"):
        world.close()
    return {
        "trials": result.trials,
        "rule_s": wall,
        "rule_cpu_s": cpu,
        "trial_ms": 1000 * float(np.median(per_trial)) if per_trial else float("nan"),
        "trials_here": len(per_trial),
        "build_s": build_s,
        "first_rule_s": first,
        "samples": result.samples.tolist(),
    }


def components(name: str = "wall_slide") -> dict:
    """CPU time of what the levers remove, each part alone (robust where
    whole trials are not: the machine is shared): the reset before a trial
    (9415d43: the whole default context, and on a second feet set the feet
    roles again; now: the plant's state), that reset plus the first step
    (where the feet's contact geometry is rebuilt), and one evaluation of
    the Python pusher's output (made at every step)."""
    from pydrake.systems.framework import BasicVector

    from drake_push import load_scenario
    from drake_push.sim.trials import TrialWorld
    from drake_push.sim.world import START_CLEARANCE, part_pose_transform  # (9415d43 has both)

    scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    world = TrialWorld(scenario, 2, 0, 0.002, workers=0, cpp_pusher=False, feet_contexts=False)
    context, plant = world.context, world.world.plant

    def best(f, n: int) -> float:
        runs = []
        for _ in range(5):
            started = time.process_time()
            for _ in range(n):
                f()
            runs.append((time.process_time() - started) / n * 1000)
        return min(runs)

    def old_reset(feet_set: int):
        def reset():
            world.diagram.SetDefaultContext(context)
            context.SetTime(0.0)
            if feet_set:
                world.world.set_active_feet(context, feet_set, 0)

        return reset

    def new_reset():
        plant.SetDefaultContext(plant.GetMyMutableContextFromRoot(context))
        context.SetTime(0.0)

    def and_step(reset):
        def f():
            reset()
            plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), world.world.part_body,
                                  part_pose_transform([0.2, 0.15, 0.0], world.world.part_z + START_CLEARANCE))  # fmt: skip
            world.simulator.Initialize()
            world.simulator.AdvanceTo(0.01)

        return f

    source = world.pusher_source
    source_context, value = source.GetMyContextFromRoot(context), BasicVector(6)
    return {
        "reset_ms": {"9415d43 set 0": best(old_reset(0), 100),
                     "9415d43 set 1": best(old_reset(1), 100), "now": best(new_reset, 100)},
        "reset_and_step_ms": {"9415d43 set 0": best(and_step(old_reset(0)), 30),
                              "9415d43 set 1": best(and_step(old_reset(1)), 30),
                              "now": best(and_step(new_reset), 30)},
        "python_pusher_us": 1000 * best(lambda: source._calc(source_context, value), 1000),
    }  # fmt: skip


def baseline(checkout: Path, name: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(checkout))
    out = subprocess.run(
        [sys.executable, __file__, "--side", "old", "--scenarios", name],
        env=env, cwd="/", capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    return json.loads(out)


VARIANTS = {
    "now, serial": {"workers": 0},
    "now, 1 worker": {"workers": 1},
    "now without C++ pusher": {"workers": 0, "cpp_pusher": False},
    "now without feet contexts": {"workers": 0, "feet_contexts": False},
    "now, both levers off": {"workers": 0, "cpp_pusher": False, "feet_contexts": False},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, default=Path("/tmp/base9415"))
    parser.add_argument("--scenarios", default="wall_slide,corner_trap,peg_in_hole_seated")
    parser.add_argument("--side", choices=("old", "all"), default="all", help=argparse.SUPPRESS)
    parser.add_argument("--repeats", type=int, default=1,
                        help="rules per variant, alternating; the fastest is kept")  # fmt: skip
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    names = args.scenarios.split(",")
    if args.side == "old":  # in the baseline's subprocess: its own code
        print(json.dumps(measure(names[0], {})))
        return
    if not (args.baseline / "drake_push").is_dir():
        sys.exit(
            f"{args.baseline}: no checkout of 9415d43 (git worktree add {args.baseline} 9415d43)"
        )
    log(f"components ({load()})")
    parts = components()
    print("\nWhat the serial levers remove (CPU ms, best of 5, wall_slide's trial world)\n")
    print("| | 9415d43, feet set 0 | 9415d43, feet set 1 | now |")
    print("|---|---|---|---|")
    for what, label in (("reset_ms", "reset before a trial"),
                        ("reset_and_step_ms", "reset and the first step")):  # fmt: skip
        v = parts[what]
        print(f"| {label} | {v['9415d43 set 0']:.2f} | {v['9415d43 set 1']:.2f} | {v['now']:.2f} |")
    print(f"\nThe Python pusher's output: {parts['python_pusher_us']:.1f} us per step in 9415d43 "
          "(a 2 cm push is 51 steps at 10 ms), none now.\n")  # fmt: skip
    rows: dict[str, dict] = {"components": parts}

    def keep(name: str, label: str, m: dict) -> None:
        best = rows[name].get(label)
        if best is None or m["rule_s"] < best["rule_s"]:
            rows[name][label] = m

    for name in names:
        rows[name] = {}
        for repeat in range(args.repeats):
            log(f"{name}: 9415d43, repeat {repeat} ({load()})")
            keep(name, "9415d43", baseline(args.baseline, name))
            for label, options in VARIANTS.items():
                log(f"{name}: {label}, repeat {repeat} ({load()})")
                keep(name, label, measure(name, options))
    print(f"\n{load()} at the end; {os.cpu_count()} CPUs\n")
    print("| scenario | trials | 9415d43 ms/trial | now ms/trial | 9415d43 s/rule | now s/rule "
          "| now + 1 worker s/rule | max outcome difference (m, rad) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for name in names:
        row = rows[name]
        old, new, par = row["9415d43"], row["now, serial"], row["now, 1 worker"]
        a, b = np.array(old["samples"]), np.array(new["samples"])
        c = np.array(par["samples"])
        dxy = max(np.abs(a - b)[..., :2].max(), np.abs(a - c)[..., :2].max())
        dth = max(np.abs(a - b)[..., 2].max(), np.abs(a - c)[..., 2].max())
        print(f"| {name} | {old['trials']} | {old['trial_ms']:.1f} | {new['trial_ms']:.1f} | "
              f"{old['rule_s']:.2f} | {new['rule_s']:.2f} | {par['rule_s']:.2f} | "
              f"{dxy:.1e}, {dth:.1e} |")  # fmt: skip
    print("\nAblation: s/rule wall (CPU s of this process) and median ms/trial\n")
    labels = ["9415d43", *VARIANTS]
    print("| variant | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for label in labels:
        cells = []
        for name in names:
            m = rows[name][label]
            cells.append(f"{m['rule_s']:.2f} ({m['rule_cpu_s']:.2f}), {m['trial_ms']:.1f} ms")
        print(f"| {label} | " + " | ".join(cells) + " |")
    par = [rows[n]["now, 1 worker"] for n in names]
    print("\nWith a worker, trials made in this process: "
          + ", ".join(f"{n} {p['trials_here']}/{p['trials']}" for n, p in zip(names, par))
          + "; its first rule (the worker starting meanwhile): "
          + ", ".join(f"{n} {p['first_rule_s']:.2f} s" for n, p in zip(names, par)))  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(rows))


if __name__ == "__main__":
    main()
