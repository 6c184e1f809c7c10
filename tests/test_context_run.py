"""The whole method on a contact task, in CI time: ``drake-push run
--controller context --rules FILE`` learns rules, saves them, and a later
run reuses them without learning them again."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from drake_push.cli import main
from drake_push.control.context import RuleLibrary, part_signature
from drake_push.scenario import load_scenario

from .conftest import ROOT


@pytest.fixture(scope="module")
def peg(tmp_path_factory):
    """The peg-in-hole task, the peg pushed onto the slot's bottom (the
    context controller's 5/5 task in 8c45f01's world, 4/5 in today's with
    one trial per action: seed 0 ends in a limit cycle at 60 pushes, see
    docs/benchmarks.md, "The world's cost"; with the goal 5 mm short of the
    bottom, success is luck, 1/5), with one trial per action (half the
    learning). Seeds 1 and 2: the first learns, the second reuses."""
    folder = tmp_path_factory.mktemp("context")
    data = yaml.safe_load((ROOT / "scenarios" / "peg_in_hole_seated.yaml").read_text())
    data["context"] = {"trial_samples": 1}
    path = folder / "peg.yaml"
    path.write_text(yaml.safe_dump(data))
    return folder, path


@pytest.fixture(scope="module")
def two_runs(peg):
    folder, path = peg
    rules = folder / "rules.npz"
    documents = []
    for seed, name in ((1, "first.json"), (2, "second.json")):
        out = folder / name
        status = main(["run", str(path), "--controller", "context", "--seed", str(seed),
                       "--rules", str(rules), "--json", str(out), "--quiet", "--max-pushes", "60"])  # fmt: skip
        documents.append((status, json.loads(out.read_text())))
    return rules, documents, load_scenario(path)


def test_the_context_controller_puts_the_peg_in_the_hole(two_runs):
    rules, documents, scenario = two_runs
    status, first = documents[0]
    assert status == 0 and first["success"] and first["stop_reason"] == "success"
    assert first["final_error"]["position"] <= scenario.tolerance.position
    assert first["final_error"]["angle"] <= scenario.tolerance.angle
    final = np.array(first["final_pose"])
    assert final[1] > 0.35  # inside the slot (its mouth is at y = 0.35)
    assert first["controller"] == "context"
    c = first["context_rules"]
    assert c["known_at_start"] == 0 and c["learnt"] >= 1
    assert c["trials"] > 0 and c["learning_time_s"] > 0
    # Every context met away from free space got a rule, learnt once.
    assert sorted(c["learnt_rules"]) == sorted(set(c["learnt_rules"]))
    met = {code for code in first["contexts_met"] if code != "0"}
    assert met <= set(c["learnt_rules"])
    assert (
        sum(c["pushes_per_rule"].values()) == first["pushes"] == sum(first["contexts_met"].values())
    )


def test_the_saved_rules_are_reused_and_not_learnt_again(two_runs):
    rules, documents, scenario = two_runs
    (_, first), (_, second) = documents
    library = RuleLibrary.load(rules)
    learnt_first = set(first["context_rules"]["learnt_rules"])
    c = second["context_rules"]
    assert c["known_at_start"] == len(learnt_first)
    assert not set(c["learnt_rules"]) & learnt_first  # none learnt twice
    assert {str(r.key) for r in library.rules} == learnt_first | set(c["learnt_rules"])
    reused = sum(n for rule, n in c["pushes_per_rule"].items() if rule in learnt_first)
    assert reused > 0
    signature = part_signature(scenario.part, 0.3, scenario.pusher.radius)
    assert all(r.key.part == signature and r.scenario == scenario.name for r in library.rules)


def test_rules_listing_and_bad_rules_files(two_runs, tmp_path, capsys):
    rules, _, _ = two_runs
    assert main(["rules", str(rules)]) == 0
    out = capsys.readouterr().out
    assert f"{len(RuleLibrary.load(rules))} context rules" in out and "learnt on peg_in_hole" in out
    bad = tmp_path / "bad.npz"
    bad.write_text("not numpy")
    assert main(["run", "peg_in_hole", "--controller", "context", "--rules", str(bad)]) == 2
    assert "bad.npz: not a rule library" in capsys.readouterr().err
    assert bad.read_text() == "not numpy"  # left as it was
    assert main(["run", "peg_in_hole", "--rules", str(tmp_path / "r.npz")]) == 2
    assert "--rules needs --controller context" in capsys.readouterr().err
