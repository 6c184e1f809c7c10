"""What episodes run one after another in one process leave behind (session 11).

Runs N episodes of one scenario and controller in this process (seeds 0 to
N - 1), collects garbage after each, and prints the resident memory and how
many planners, searches and C-spaces are still alive. ``--no-release``
first undoes :meth:`PushingDiagram.release` (the episode's systems keep
what they hold, as before session 11), so that the two are measured on the
same machine, one after the other:

    python benchmarks/bench_episode_memory.py scenarios/suite/gap_turn__rect1.yaml learned -n 4
    python benchmarks/bench_episode_memory.py scenarios/suite/gap_turn__rect1.yaml learned -n 4 \\
        --no-release

A sweep's worker runs its episodes like this, so what one leaves is what a
worker grows by per episode.
"""

from __future__ import annotations

import argparse
import gc
import os
from pathlib import Path


def resident_mb() -> float:
    with open(f"/proc/{os.getpid()}/status") as status:
        for line in status:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    return float("nan")


def alive(kind) -> int:
    return sum(isinstance(o, kind) for o in gc.get_objects())


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("controller")
    parser.add_argument("-n", "--episodes", type=int, default=3)
    parser.add_argument("--no-release", action="store_true",
                        help="keep what the episodes' systems hold (as before session 11)")
    args = parser.parse_args(argv)

    from drake_push.planning.cspace import CSpace
    from drake_push.planning.planner import GridPlanner
    from drake_push.planning.search import GridSearch
    from drake_push.scenario import load_scenario
    from drake_push.sim.diagram import PushingDiagram
    from drake_push.sim.episode import run_episode

    if args.no_release:
        PushingDiagram.release = lambda handles: handles.planner_system.close()
    scenario = load_scenario(args.scenario)
    print(f"{scenario.name}, {args.controller}, release {'off' if args.no_release else 'on'}")
    print("episode | resident MB | planners | searches | C-spaces alive")
    for seed in range(args.episodes):
        run_episode(scenario, args.controller, seed=seed)
        gc.collect()
        print(f"{seed + 1} | {resident_mb():.0f} | {alive(GridPlanner)} | {alive(GridSearch)} | "
              f"{alive(CSpace)}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
