"""The trial outcomes ``tests/test_trials.py`` pins, recorded again.

Recording again is a decision, not a fix: do it only when a change *means*
to change what a trial measures (and bump
``drake_push.control.rule_cache.TRIAL_MODEL_VERSION``), and say so in the
commit. The same pushes (pose, actions, key) are made with the old
computation, both levers off (the Python pusher, the feet roles reset at
every trial), as the test's exact check asks::

    python -m tests.record_trials     # rewrites tests/data/trials_recorded.json
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RECORDED = ROOT / "tests" / "data" / "trials_recorded.json"


def record() -> dict:
    from drake_push import load_scenario
    from drake_push.control.actions import generate_actions
    from drake_push.sim.trials import TrialWorld

    old = json.loads(RECORDED.read_text())
    new = {}
    for name, entry in old.items():
        scenario = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
        actions = generate_actions(scenario.part)
        mask = np.zeros(len(actions), bool)
        mask[entry["actions"]] = True
        world = TrialWorld(scenario, 2, 0, 0.002, workers=0, cpp_pusher=False,
                           feet_contexts=False)  # fmt: skip
        result = world.run(np.array(entry["pose"]), actions, mask, key=entry["key"])
        samples = result.samples[entry["actions"]]
        moved = np.abs(samples - np.array(entry["samples"]))
        print(f"{name}: moved by at most {1e3 * moved[..., :2].max():.2f} mm, "
              f"{np.degrees(moved[..., 2].max()):.2f} deg")  # fmt: skip
        new[name] = {**entry, "samples": samples.tolist()}
    return new


if __name__ == "__main__":
    data = record()
    RECORDED.write_text(json.dumps(data) + "\n")
    print(f"wrote {RECORDED.relative_to(ROOT)}")
