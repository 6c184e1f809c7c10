"""Makes ``tests/data/results_small.jsonl``: a small, real results file for
the report's tests and notebook 05.

    PYTHONPATH=. python tests/data/make_results_small.py [OUT.jsonl]

Three built-in scenarios and two short ones of ``tests/data/scenarios/`` (so
that some episodes succeed within the budget), three controllers, one or two
seeds, short budgets (a few simulated seconds, so the file stays small),
each episode run by
:func:`drake_push.sim.episode.run_episode` and written as a line of the
results file of issue 12 (``key``, ``status``, ``suite``, ``rule_library``;
see ``drake_push/evaluation/sweep.py``). The context controller learns with
one trial sample per action, and its rule library carries from task to task
of one part in the order of ``SCENARIOS``, as a sweep does. Two lines are
added by hand: one ``crashed`` and one ``failed``, as a sweep writes them.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

from drake_push.control.context import RuleLibrary, part_signature
from drake_push.files import write_text_atomically
from drake_push.scenario import load_scenario, with_overrides
from drake_push.sim.episode import run_episode

ROOT = Path(__file__).resolve().parents[2]
#: (scenario file from the project's root, task class, simulated-time
#: budget s). The rectangle's three tasks make one rule chain, in this order.
SCENARIOS = (
    ("tests/data/scenarios/short_free.yaml", "free", 6.0),
    ("tests/data/scenarios/short_wall.yaml", "wall", 6.0),
    ("scenarios/wall_slide.yaml", "wall", 4.0),
    ("scenarios/corner_trap.yaml", "corner", 4.0),
    ("scenarios/gap_turn.yaml", "gap", 4.0),
)
CONTROLLERS = ("handcoded", "learned", "context")
SEEDS = {"handcoded": (0, 1), "learned": (0, 1), "context": (0,)}


def code_version() -> str:
    """``git describe --always --dirty`` of the project (or "unknown")."""
    try:
        return subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=ROOT, capture_output=True, text=True, check=True,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(out: Path) -> None:
    version = code_version()
    lines: list[dict] = []
    libraries: dict[str, RuleLibrary] = {}
    orders: dict[str, int] = {}
    for file, task_class, budget in SCENARIOS:
        data = (ROOT / file).read_bytes()
        base = load_scenario(ROOT / file)
        name = base.name
        for controller in CONTROLLERS:
            scenario = base
            if controller == "context":
                scenario = with_overrides(base, **{"context.trial_samples": 1})
            for seed in SEEDS[controller]:
                part = part_signature(
                    scenario.part, scenario.physics.friction.pusher_part, scenario.pusher.radius
                )
                library = libraries.get(part, RuleLibrary()) if controller == "context" else None
                print(f"{name} {controller} seed {seed}", file=sys.stderr, flush=True)
                result = run_episode(
                    scenario, controller, seed, max_sim_time=budget, library=library
                )
                record = result.to_dict()
                record["key"] = {
                    "scenario": name,
                    "scenario_file": file,
                    "scenario_sha256": hashlib.sha256(data).hexdigest(),
                    "controller": controller,
                    "seed": seed,
                    "code_version": version,
                }
                record["status"] = "done"
                record["suite"] = {
                    "task": name,
                    "task_class": task_class,
                    "shape": base.object.shape or "custom",
                    "feasible": bool(result.plan.get("feasible")),
                    "changes": [],
                }
                if controller == "context":
                    record["rule_library"] = {
                        "part": part,
                        "known_at_start": len(library),
                        "order": orders.get(part, 0),
                    }
                    orders[part] = orders.get(part, 0) + 1
                    libraries[part] = result.rule_library
                lines.append(record)
    # What a sweep writes when a worker dies, or an episode raises.
    for status, controller, error in (
        ("crashed", "learned", "the worker died (exit code -6: SIGABRT)"),
        ("failed", "handcoded", "RuntimeError: a made-up failure, written by hand"),
    ):
        name = "corner_trap"
        file = Path("scenarios") / f"{name}.yaml"
        lines.append({
            "key": {
                "scenario": name,
                "scenario_file": str(file),
                "scenario_sha256": hashlib.sha256((ROOT / file).read_bytes()).hexdigest(),
                "controller": controller,
                "seed": 7,
                "code_version": version,
            },
            "status": status,
            "error": error,
            "suite": {"task": name, "task_class": "corner", "shape": "square", "feasible": True,
                      "changes": []},
            "scenario": name,
            "controller": controller,
            "seed": 7,
        })  # fmt: skip
    write_text_atomically(out, "".join(json.dumps(line) + "\n" for line in lines))
    print(f"wrote {out}: {len(lines)} lines", file=sys.stderr)


if __name__ == "__main__":
    main(
        Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("results_small.jsonl")
    )
