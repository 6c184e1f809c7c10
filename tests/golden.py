"""Episodes recorded before a refactor, to check that the code still makes
the same ones, seed for seed.

A moved function must not move the part: every scenario, with every
controller, on a fixed seed and a short budget, is recorded here as its
trajectory (the true pose every 50 ms), its stop reason and counts. The
short runs of ``test_sim_episode`` (three free-space controllers) and
``test_same_episodes`` (the context controller) compare against it.

Recording again is a decision, not a fix: do it only when a change *means*
to change the episodes, and say so in the commit::

    python -m tests.golden            # writes tests/data/episodes.json
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = ROOT / "tests" / "data" / "episodes.json"
#: Simulated seconds of the free-space controllers' runs (as
#: ``test_sim_episode.SHORT_RUN``) and of the context controller's runs.
SHORT_RUN = 10.0
CONTEXT_RUN = 4.0
#: The context runs learn with one trial per action (as in
#: ``test_context_run``): the same code path at a fifth of the cost.
CONTEXT_TRIAL_SAMPLES = 1
#: Agreement asked of the trajectories (m and rad): the same arithmetic on
#: the same wheels gives the same bits; this only forgives a summation
#: reordered by a refactor, far below anything the physics would notice.
TOLERANCE = 1e-9
FREE_CONTROLLERS = ("learned", "handcoded", "geometric")


def summary(result) -> dict:
    """What is compared of an :class:`EpisodeResult`."""
    return {
        "stop_reason": result.stop_reason,
        "pushes": int(result.pushes),
        "replans": int(result.replans),
        "skips": int(result.skips),
        "blocked_pushes": int(result.blocked_pushes),
        "traps_met": int(result.traps_met),
        "limit_cycles": int(result.limit_cycles),
        "contexts_met": dict(result.contexts_met),
        "trajectory": [[float(v) for v in row] for row in result.trajectory],
        "final_pose": [float(v) for v in result.final_pose],
    }


def context_scenario(path: Path):
    """The scenario at ``path`` as the context runs use it."""
    import yaml

    from drake_push.scenario import scenario_from_dict

    data = yaml.safe_load(path.read_text())
    data["context"] = {**data.get("context", {}), "trial_samples": CONTEXT_TRIAL_SAMPLES}
    return scenario_from_dict(data, source=str(path))


def load() -> dict:
    return json.loads(GOLDEN.read_text())["episodes"]


def assert_same(key: str, result) -> None:
    """``result`` is the recorded episode ``key``, to :data:`TOLERANCE`."""
    recorded = load().get(key)
    assert recorded is not None, f"no recorded episode {key!r}: run python -m tests.golden"
    got = summary(result)
    for name in recorded:
        if name in ("trajectory", "final_pose"):
            continue
        assert got[name] == recorded[name], (key, name, got[name], recorded[name])
    a, b = np.array(got["trajectory"]), np.array(recorded["trajectory"])
    assert a.shape == b.shape, (key, a.shape, b.shape)
    worst = float(np.abs(a - b).max()) if a.size else 0.0
    assert worst <= TOLERANCE, (key, "trajectory differs by", worst)
    np.testing.assert_allclose(got["final_pose"], recorded["final_pose"], atol=TOLERANCE, rtol=0)


def record() -> None:
    import os
    import tempfile

    from drake_push.scenario import load_scenario
    from drake_push.sim.episode import run_episode

    os.environ["DRAKE_PUSH_CACHE_DIR"] = tempfile.mkdtemp()  # learn every rule afresh
    episodes = {}
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        for controller in FREE_CONTROLLERS:
            result = run_episode(load_scenario(path), controller, 0, max_sim_time=SHORT_RUN)
            episodes[f"{path.stem}-{controller}"] = summary(result)
            print(path.stem, controller, result.stop_reason, result.pushes, flush=True)
        result = run_episode(context_scenario(path), "context", 0, max_sim_time=CONTEXT_RUN)
        episodes[f"{path.stem}-context"] = summary(result)
        print(path.stem, "context", result.stop_reason, result.pushes, flush=True)
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    GOLDEN.write_text(json.dumps({"commit": commit, "episodes": episodes}) + "\n")
    print(f"wrote {len(episodes)} episodes to {GOLDEN}")


if __name__ == "__main__":
    sys.exit(record())
