"""Playbacks replay a sweep's episode exactly: its overrides and the rule
library its chain had, checked against the record."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from drake_push.evaluation.playback import chain_library_path, compare, replay
from drake_push.evaluation.report import load_results, write_report
from drake_push.evaluation.sweep import LIBRARIES_FOLDER, RESULTS_FILE, run_sweep

ROOT = Path(__file__).resolve().parents[1]
#: Two tasks of one part, short (as in test_sweep): the first learns the
#: rule of the context it starts in, the second starts with that library.
CHAIN = ("wall_slide_a", "wall_slide_b")
SETTINGS = ("run.max_sim_time=0.3", "context.trial_samples=1", "context.trial_time_step=0.02")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("suite")
    for name in CHAIN:
        text = (ROOT / "scenarios" / "wall_slide.yaml").read_text()
        (folder / f"{name}.yaml").write_text(text.replace("name: wall_slide", f"name: {name}"))
    out = tmp_path_factory.mktemp("out")
    run_sweep([folder], ["context"], 1, out, workers=0, overrides=SETTINGS)
    records = {r["scenario"]: r for r in load_results(out / RESULTS_FILE)}
    return folder, out, records


def test_the_chain_library_is_the_previous_episodes(sweep):
    folder, out, records = sweep
    results = list(records.values())
    assert chain_library_path(records["wall_slide_a"], results, out) is None
    path = chain_library_path(records["wall_slide_b"], results, out)
    assert path is not None and path.parent == out / LIBRARIES_FOLDER and path.is_file()


def test_a_replay_of_a_chain_episode_is_the_recorded_one(sweep, tmp_path):
    folder, out, records = sweep
    second = records["wall_slide_b"]
    assert second["rule_library"]["known_at_start"] >= 1  # it did start with rules
    played = replay(second, list(records.values()), out, tmp_path, folder / "wall_slide_b.yaml")
    assert played.matches, played.note
    assert played.html is not None and played.html.stat().st_size > 10_000
    assert "<html" in played.html.read_text()[:2000].lower()


def test_a_replay_that_differs_says_what_differs(sweep, tmp_path):
    folder, out, records = sweep
    tampered = json.loads(json.dumps(records["wall_slide_a"]))
    tampered["pushes"] += 1
    tampered["final_pose"][0] += 1e-3
    played = replay(tampered, [tampered], out, tmp_path, folder / "wall_slide_a.yaml")
    assert played.matches is False
    assert "pushes" in played.note and "final pose off by 0.001" in played.note


def test_a_missing_library_is_said_not_replayed(sweep, tmp_path):
    folder, out, records = sweep
    second = records["wall_slide_b"]
    played = replay(second, [second], out, tmp_path, folder / "wall_slide_b.yaml")
    assert played.html is None and played.matches is None
    assert "not replayed" in played.note and "not in the results" in played.note


def test_compare_names_each_field():
    record = {"pushes": 3, "stop_reason": "success", "success": True, "final_pose": [0, 0, 0]}
    assert compare(record, dict(record)) == ""
    other = dict(record, stop_reason="budget", success=False, final_pose=[0, 0, 1e-8])
    assert compare(record, other) == (
        "stop_reason 'success' -> 'budget'; success True -> False; final pose off by 1e-08"
    )


def test_the_report_links_the_playbacks(sweep, tmp_path):
    folder, out, records = sweep
    report = write_report(
        list(records.values()), tmp_path, source=out / RESULTS_FILE, roots=[folder],
        playbacks=True,
    )  # fmt: skip
    text = report.read_text()
    assert "[Meshcat playback](playback/" in text
    assert "it differs" not in text
    assert sorted(p.suffix for p in (tmp_path / "playback").iterdir()) == [".html"]
