"""The evaluation suite (issue 12): the committed ``scenarios/suite/`` is
complete, valid and what the generator writes; the shapes have their stated
sizes."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from drake_push.cli import main
from drake_push.evaluation import suite
from drake_push.planning.planner import Planner
from drake_push.polygon import signed_area
from drake_push.scenario import load_scenario, scenario_from_dict
from drake_push.shapes import MIT_SHAPES, shape

SUITE = suite.SUITE_DIR
TASK_CLASSES = {"free", "wall", "corner", "corridor", "gap", "peg", "clutter", "trap"}


@pytest.fixture(scope="module")
def index() -> dict:
    return json.loads((SUITE / suite.INDEX_NAME).read_text())


def _by_file(index: dict) -> dict[str, dict]:
    return {entry["file"]: entry for entry in index["scenarios"]}


def test_the_index_lists_30_shapes_by_20_tasks_and_the_folder_holds_exactly_those(index):
    assert index["version"] == 1 and index["generator"] == "drake_push.evaluation.suite"
    tasks = {t["task"]: t for t in index["tasks"]}
    shapes = {s["shape"] for s in index["shapes"]}
    assert len(tasks) == 20 and len(shapes) == 30
    assert {t["task_class"] for t in tasks.values()} == TASK_CLASSES
    assert all(1 <= t["difficulty"] <= 5 for t in tasks.values())
    pairs = {(e["task"], e["shape"]) for e in index["scenarios"]}
    assert len(index["scenarios"]) == 600 and pairs == {(t, s) for t in tasks for s in shapes}
    for entry in index["scenarios"]:
        assert entry["file"] == f"{entry['name']}.yaml" == f"{entry['task']}__{entry['shape']}.yaml"
        assert entry["task_class"] == tasks[entry["task"]]["task_class"]
        assert (SUITE / entry["file"]).is_file()
        assert entry["feasible"] or entry["reason"]
    assert {p.name for p in SUITE.glob("*.yaml")} == set(_by_file(index))
    # Infeasible only where meant: the closed pocket.
    assert {e["task"] for e in index["scenarios"] if not e["feasible"]} == {"trap_pocket"}


# Task i on shape i: every task once, 20 different shapes.
SAMPLE = [
    f"{task.name}__{shape_.name}.yaml"
    for task, shape_ in zip(suite.TASKS, suite.SUITE_SHAPES, strict=False)
]


@pytest.mark.parametrize("file", SAMPLE)
def test_a_sample_loads_and_plans_as_the_index_says(index, file):
    entry = _by_file(index)[file]
    scenario = load_scenario(SUITE / file)  # also refuses a start or goal in collision
    assert scenario.name == entry["name"]
    library = next(s.library_name for s in suite.SUITE_SHAPES if s.name == entry["shape"])
    assert scenario.object.shape == library and scenario.part == shape(library)
    result = Planner(scenario).first_plan()
    assert result.feasible == entry["feasible"]
    if not entry["feasible"]:
        assert result.proven_infeasible  # the pocket's planner proof, not a give-up


# Free, a misfit the generator widened, random clutter, and the trap.
REPRODUCED = [("free_short", "rect1"), ("peg_slot", "tri3"), ("clutter_dense", "star"),
              ("trap_pocket", "l")]  # fmt: skip


def test_generation_is_byte_for_byte_reproducible_and_equals_the_committed_files(index, tmp_path):
    tasks = [t for t in suite.TASKS if t.name in {t for t, _ in REPRODUCED}]
    shapes = [s for s in suite.SUITE_SHAPES if s.name in {s for _, s in REPRODUCED}]
    first = suite.generate(tasks, shapes)
    suite.write_suite(tmp_path / "a", first)
    suite.write_suite(tmp_path / "b", suite.generate(tasks, shapes))
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir())
    assert len(names) == len(tasks) * len(shapes) + 1
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    committed = _by_file(index)
    generated = {e["file"]: e for e in json.loads(first[suite.INDEX_NAME])["scenarios"]}
    for task, shape_name in REPRODUCED:
        file = f"{task}__{shape_name}.yaml"
        assert (tmp_path / "a" / file).read_bytes() == (SUITE / file).read_bytes()
        assert generated[file] == committed[file]
    assert committed["peg_slot__tri3.yaml"]["changes"]  # the misfit says what was done


def _suite_shape(name: str) -> suite.SuiteShape:
    return next(s for s in suite.SUITE_SHAPES if s.name == name)


def test_a_layout_the_part_does_not_fit_is_relaxed_and_the_index_says_how():
    def build(part: suite.Part, step: int) -> suite.Layout:
        layout = suite.TASKS[4].build(part, 0)  # wall_slide
        if step == 0:
            layout.start[1] += 0.01  # into the wall: the loader refuses it
        return layout

    task = suite.Task("misfit", "wall", 2, build, "moved the start off the wall ({step})")
    entry = suite.build_entry(task, _suite_shape("rect_small"))
    assert entry.index["feasible"] and "reason" not in entry.index
    assert entry.index["changes"] == ["moved the start off the wall (1) to fit the part"]
    part = suite.Part(shape("rect_small"))
    assert entry.text == suite.scenario_text("misfit__rect_small", "rect_small", build(part, 1))
    assert scenario_from_dict(yaml.safe_load(entry.text)).name == "misfit__rect_small"


def test_a_task_that_never_fits_is_still_written_and_marked_infeasible_with_the_reason():
    pocket = next(t for t in suite.TASKS if t.name == "trap_pocket")
    meant_feasible = dataclasses.replace(
        pocket, name="pocket", feasible=True, relaxation="try {step}"
    )
    entry = suite.build_entry(meant_feasible, _suite_shape("rect_small"))
    assert not entry.index["feasible"]
    assert entry.index["changes"][: suite.MAX_STEPS] == [
        f"try {step} to fit the part" for step in range(1, suite.MAX_STEPS + 1)
    ]
    assert "marked infeasible" in entry.index["changes"][-1]
    assert entry.index["reason"].startswith("no path: no collision-free path exists")
    assert scenario_from_dict(yaml.safe_load(entry.text)).name == "pocket__rect_small"


def _extent(name: str) -> np.ndarray:
    vertices = shape(name).vertices
    return vertices.max(0) - vertices.min(0)


@pytest.mark.parametrize(
    "name, width, height",
    [("rect1", 0.090, 0.090), ("rect2", 0.090, 0.113), ("rect3", 0.135, 0.090),
     ("tri1", 0.126, 0.126), ("tri2", 0.126, 0.151), ("tri3", 0.126, 0.177),
     ("ellip1", 0.105, 0.105), ("ellip2", 0.105, 0.131), ("ellip3", 0.105, 0.157),
     ("pusht", 0.12, 0.12)],
)  # fmt: skip
def test_the_benchmark_parts_have_their_stated_sizes(name, width, height):
    np.testing.assert_allclose(_extent(name), [width, height], atol=1e-4)


def test_the_mit_parts_are_what_the_dataset_says():
    assert set(MIT_SHAPES) <= {s.name for s in suite.SUITE_SHAPES}
    hexagon = shape("hex")
    np.testing.assert_allclose(np.hypot(*hexagon.vertices.T), 0.0605, atol=1e-4)
    assert len(hexagon) == 6
    for name, legs in (
        ("tri1", (0.126, 0.126)),
        ("tri2", (0.126, 0.151)),
        ("tri3", (0.126, 0.177)),
    ):
        triangle = shape(name)
        assert len(triangle) == 3
        assert triangle.area == pytest.approx(legs[0] * legs[1] / 2, abs=1e-9)  # a right angle
    # Ellipses: every vertex on the ellipse (a 24-gon inscribed in it).
    for name, (a, b) in (("ellip1", (0.105, 0.105)), ("ellip3", (0.105, 0.157))):
        x, y = shape(name).vertices.T
        np.testing.assert_allclose((x / (a / 2)) ** 2 + (y / (b / 2)) ** 2, 1.0, atol=1e-9)
    # The Push-T T: a 12 x 3 cm bar on a 3 x 9 cm stem.
    assert shape("pusht").area == pytest.approx(0.12 * 0.03 + 0.03 * 0.09, abs=1e-12)


def test_the_suite_shapes_are_valid_centred_parts_4_to_16_cm_across(index):
    required = {*MIT_SHAPES, "pusht", "l", "t", "u", "peg"}
    convex = {s["shape"]: s["convex"] for s in index["shapes"]}
    assert any(convex.values()) and not all(convex.values())
    for suite_shape in suite.SUITE_SHAPES:
        polygon = suite_shape.polygon
        assert signed_area(polygon.vertices) > 0  # counter-clockwise
        np.testing.assert_allclose(polygon.centroid, 0.0, atol=1e-12)
        assert convex[suite_shape.name] == polygon.is_convex
        assert 0.04 <= suite.across(polygon) <= 0.16, suite_shape.name
        if suite_shape.name not in required:
            # The added parts are 4 to 16 cm across in both directions too.
            assert 0.04 <= _extent(suite_shape.library_name).min(), suite_shape.name
            assert _extent(suite_shape.library_name).max() <= 0.16, suite_shape.name
    assert suite.across(shape("ellip1")) == pytest.approx(0.105, rel=0.02)  # about a circle's
    assert math.isclose(suite.across(shape("rect1")), 2 * math.sqrt(0.09**2 / math.pi))


def test_write_suite_replaces_stale_files_and_differences_name_each_file(tmp_path):
    files = {"a__x.yaml": "one\n", suite.INDEX_NAME: "{}\n"}
    # Stale: written by the suite before (its index lists it); a user's file is left.
    (tmp_path / "old__y.yaml").write_text("stale\n")
    (tmp_path / "mine__z.yaml").write_text("the user's\n")
    (tmp_path / suite.INDEX_NAME).write_text(json.dumps(
        {"generator": suite.GENERATOR, "scenarios": [{"file": "old__y.yaml"}]}))  # fmt: skip
    assert suite.write_suite(tmp_path, files) == ["old__y.yaml"]
    assert (tmp_path / "mine__z.yaml").read_text() == "the user's\n"
    (tmp_path / "mine__z.yaml").unlink()
    assert suite.differences(tmp_path, files) == []
    (tmp_path / "a__x.yaml").write_text("edited\n")
    (tmp_path / "extra.yaml").write_text("\n")
    changed = {"a__x.yaml": "one\n", "b__x.yaml": "two\n", suite.INDEX_NAME: "{}\n"}
    assert suite.differences(tmp_path, changed) == [
        "a__x.yaml: differs",
        "b__x.yaml: missing",
        "extra.yaml: not generated",
    ]


def test_the_suite_command_checks_a_folder_and_refuses_bad_input(tmp_path, monkeypatch, capsys):
    files = {"a__x.yaml": "one\n", suite.INDEX_NAME: "{}\n"}
    # The check regenerates with suite.generate: a tiny stand-in keeps this cheap.
    monkeypatch.setattr(suite, "generate", lambda progress=None: dict(files))
    suite.write_suite(tmp_path / "ok", files)
    assert main(["suite", "--check", "--out", str(tmp_path / "ok"), "--quiet"]) == 0
    (tmp_path / "ok" / "a__x.yaml").write_text("edited\n")
    assert main(["suite", "--check", "--out", str(tmp_path / "ok"), "--quiet"]) == 1
    assert "a__x.yaml: differs" in capsys.readouterr().out
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    assert main(["suite", "--out", str(not_a_folder)]) == 2
    assert main(["suite", "--check", "--out", str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err
