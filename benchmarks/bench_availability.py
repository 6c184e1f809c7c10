"""Which pushes can be made from a pose: all at once against one at a time.

The learned and context controllers choose only among the pushes the
executor can make from the estimate (``run.only_available_pushes``). The
executor's own test is :func:`~drake_push.control.pusher_path.plan_pusher_path`,
one push at a time; :class:`~drake_push.control.pusher_path.PushAvailability`
gives the same verdict for a whole action set at once (its pose-free part
kept per action set). For each scenario this times both over random poses
on the table (the part anywhere, any angle: near walls and obstacles as
often as in the open), checks that they agree push for push, and prints a
table: pushes per set, how many can be made on average, milliseconds per
pose for each, and the ratio (both measured in the same run).

    python benchmarks/bench_availability.py --poses 30
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from drake_push.control.factory import make_controller
from drake_push.control.pusher_path import PushAvailability, PusherPathSettings, plan_pusher_path
from drake_push.control.records import PushCommand
from drake_push.scenario import load_scenario
from drake_push.sim.diagram import PUSH_HEIGHT, SENSING_MARGIN_EXTRA

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = (
    "suite/corridor_turns__pusht",
    "suite/peg_deep__l",
    "suite/trap_corner__rect1",
    "suite/clutter_dense__hex",
    "suite/clutter_sparse__star",
    "corner_trap",
)
#: The pusher's lifted height (m): availability does not depend on it.
LIFT_HEIGHT = 0.06


def settings_of(scenario) -> PusherPathSettings:
    """The executor's path settings for ``scenario`` (as
    :func:`drake_push.sim.diagram.make_diagram` builds them), without
    direction error: the controller asks about the nominal push."""
    return PusherPathSettings(
        part=scenario.part,
        obstacles=tuple(o.polygon for o in scenario.obstacles),
        bounds=scenario.bounds,
        pusher_radius=scenario.pusher.radius,
        push_height=PUSH_HEIGHT,
        lift_height=LIFT_HEIGHT,
        direction_noise=0.0,
        sensing_margin=scenario.noise.position + SENSING_MARGIN_EXTRA,
    )


def one_scenario(name: str, poses: int, rng: np.random.Generator) -> dict:
    scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
    actions = make_controller("learned", scenario.part, actions=scenario.actions).table.actions
    settings = settings_of(scenario)
    availability = PushAvailability(settings)
    started = time.perf_counter()
    availability(actions, scenario.start)  # the pose-free part, once per action set
    first = time.perf_counter() - started
    xmin, ymin, xmax, ymax = scenario.bounds
    at_once, one_by_one, available, disagree = [], [], [], 0
    for _ in range(poses):
        pose = np.array(
            [rng.uniform(xmin, xmax), rng.uniform(ymin, ymax), rng.uniform(-np.pi, np.pi)]
        )
        here = np.array([pose[0], pose[1], LIFT_HEIGHT])
        t = time.perf_counter()
        mask = availability(actions, pose)
        at_once.append(time.perf_counter() - t)
        t = time.perf_counter()
        expected = np.array([
            not plan_pusher_path(settings, PushCommand(actions[a], tuple(pose)), here, seed=0)[1].blocked
            for a in range(len(actions))
        ])  # fmt: skip
        one_by_one.append(time.perf_counter() - t)
        disagree += int((mask != expected).any())
        available.append(int(mask.sum()))
    return {
        "scenario": name,
        "obstacles": len(scenario.obstacles),
        "pushes": len(actions),
        "available": statistics.mean(available),
        "first_ms": 1e3 * first,
        "at_once_ms": 1e3 * statistics.median(at_once),
        "one_by_one_ms": 1e3 * statistics.median(one_by_one),
        "disagree": disagree,
        "poses": poses,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--poses", type=int, default=30, help="random poses per scenario")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = [one_scenario(name, args.poses, rng) for name in SCENARIOS]
    print("| scenario | obstacles | pushes | can be made (mean) | first call ms | at once ms "
          "(median) | one by one ms (median) | ratio | poses disagreeing |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['obstacles']} | {r['pushes']} | {r['available']:.0f} | "
              f"{r['first_ms']:.0f} | {r['at_once_ms']:.2f} | {r['one_by_one_ms']:.0f} | "
              f"{r['one_by_one_ms'] / r['at_once_ms']:.0f}x | {r['disagree']} of {r['poses']} |")  # fmt: skip


if __name__ == "__main__":
    main()
