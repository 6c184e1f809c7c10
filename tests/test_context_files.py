"""Rule library files (issue 13): every class of corruption is refused in one
line naming the file (truncated, damaged, empty, a header of the wrong kind,
fields of the wrong type, arrays of the wrong shape, dtype or with NaN),
old files still load, saves merge under a lock so two runs at once keep
both runs' rules, and ``drake-push rules`` fails in one line and exits
quietly into a closed pipe. Rules refined by observed pushes (issue 14)
keep their refined samples and counts through a file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from drake_push.cli import main
from drake_push.control import context
from drake_push.control.actions import ActionSet, ForwardTable
from drake_push.control.context import (
    LIBRARY_FORMAT,
    LIBRARY_VERSION,
    ContextKey,
    ContextRule,
    RuleFileError,
    RuleLibrary,
)

from .conftest import ROOT

ACTIONS = 5


def make_rule(code: int, seed: int = 0, trials: int = 10, sector: int = 0, task: str = "t",
              relearnt: int = 0):  # fmt: skip
    rng = np.random.default_rng(seed)
    table = ForwardTable(
        ActionSet(
            rng.normal(size=(ACTIONS, 2)), rng.normal(size=(ACTIONS, 2)),
            rng.integers(0, 4, ACTIONS), rng.normal(size=ACTIONS),
        ),
        rng.normal(size=(ACTIONS, 2, 3)),
        0.3,
        0.005,
    )  # fmt: skip
    key = ContextKey("abcdef012345", "orthogonal", code, sector)
    return ContextRule(key, table, (0.1, 0.2, 0.3), task, trials, 1.5, relearnt)


def refined_rule(rule: ContextRule, counts: tuple[int, ...]) -> ContextRule:
    """``rule`` refined ``counts[a]`` times on action ``a`` by the same push."""
    for action, count in enumerate(counts):
        for _ in range(count):
            rule = rule.refined(action, [0.01, -0.002, 0.05], scale=0.5)
    return rule


#: The second rule has been refined by three pushes (twice on action 3).
GOOD = RuleLibrary((
    make_rule(5), refined_rule(make_rule(12, seed=1, sector=3, relearnt=2), (1, 0, 0, 2, 0)),
))  # fmt: skip


@pytest.fixture
def good_file(tmp_path) -> Path:
    path = tmp_path / "rules.npz"
    GOOD.save(path)
    return path


def contents(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(path) as data:
        arrays = {name: data[name] for name in data.files}
    return json.loads(str(arrays.pop("header"))), arrays


def rewrite(path: Path, header, arrays: dict[str, np.ndarray]) -> None:
    """``path`` with another header (data, or a raw string) and arrays."""
    text = header if isinstance(header, str) else json.dumps(header)
    np.savez(path, header=np.array(text), **arrays)


def refusal(path: Path) -> str:
    """The one-line message ``load`` refuses ``path`` with."""
    with pytest.raises(RuleFileError) as caught:
        RuleLibrary.load(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and "\n" not in message
    assert isinstance(caught.value, ValueError) and caught.value.path == path
    return message


def same_rules(a: RuleLibrary, b: RuleLibrary) -> bool:
    return [r.key for r in a.rules] == [r.key for r in b.rules] and all(
        np.array_equal(x.table.samples, y.table.samples)
        and np.array_equal(x.table.actions.points, y.table.actions.points)
        and (x.pose, x.trials, x.scenario, x.relearnt) == (y.pose, y.trials, y.scenario, y.relearnt)
        and x.refinements == y.refinements
        for x, y in zip(a.rules, b.rules)
    )


# --- The archive -------------------------------------------------------------------


def test_a_saved_file_has_a_version_and_reads_back(good_file):
    header, _ = contents(good_file)
    assert header["format"] == LIBRARY_FORMAT and header["version"] == LIBRARY_VERSION == 2
    assert same_rules(RuleLibrary.load(good_file), GOOD)


def test_an_old_file_without_a_version_still_loads(good_file):
    header, arrays = contents(good_file)
    del header["version"]
    rewrite(good_file, header, arrays)
    assert same_rules(RuleLibrary.load(good_file), GOOD)


def test_a_file_from_before_rules_were_learnt_again_loads_them_as_never_relearnt(good_file):
    header, arrays = contents(good_file)
    assert [r["relearnt"] for r in header["rules"]] == [0, 2]
    for rule in header["rules"]:
        del rule["relearnt"]
    rewrite(good_file, header, arrays)
    assert [r.relearnt for r in RuleLibrary.load(good_file).rules] == [0, 0]


def test_a_refined_rule_reads_back_with_its_samples_and_its_counts(good_file):
    header, _ = contents(good_file)
    assert [r["refinements"] for r in header["rules"]] == [[0] * ACTIONS, [1, 0, 0, 2, 0]]
    loaded = RuleLibrary.load(good_file)
    refined = loaded.rules[1]
    assert refined.refinements == (1, 0, 0, 2, 0) and refined.refined_pushes == 3
    learnt = make_rule(12, seed=1, sector=3).table.samples
    np.testing.assert_array_equal(refined.table.samples, GOOD.rules[1].table.samples)
    assert not np.allclose(refined.table.samples[[0, 3]], learnt[[0, 3]])  # moved
    np.testing.assert_array_equal(refined.table.samples[[1, 2, 4]], learnt[[1, 2, 4]])
    # And it learns on from where it was: a push more is counted with the rest.
    again = loaded.refined(refined.key, 3, [0.0, 0.0, 0.0])
    assert again.find_control(refined.key).refinements == (1, 0, 0, 3, 0)
    mean = refined.table.mean[3]
    np.testing.assert_allclose(again.find_control(refined.key).table.mean[3], mean - mean / 5)


def test_a_file_from_before_rules_were_refined_loads_them_as_never_refined(good_file):
    header, arrays = contents(good_file)
    for rule in header["rules"]:
        del rule["refinements"]
    rewrite(good_file, header, arrays)
    loaded = RuleLibrary.load(good_file)
    assert [r.refinements for r in loaded.rules] == [(0,) * ACTIONS] * 2
    np.testing.assert_array_equal(loaded.rules[1].table.samples, GOOD.rules[1].table.samples)


@pytest.mark.parametrize("fraction", [0.0, 0.001, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99])
def test_a_truncated_file_is_refused(good_file, fraction):
    data = good_file.read_bytes()
    size = max(int(len(data) * fraction), 0) if fraction < 0.99 else len(data) - 1
    good_file.write_bytes(data[:size])
    message = refusal(good_file)
    assert ("empty file" if size == 0 else "damaged or truncated") in message


def test_every_flipped_byte_is_refused_or_harmless(good_file):
    """A byte flipped anywhere (damage on disk) either fails the archive's
    checks, in one line, or lies where it changes nothing (a timestamp)."""
    data = good_file.read_bytes()
    refused = 0
    for offset in range(0, len(data), 5):
        damaged = bytearray(data)
        damaged[offset] ^= 0xFF
        good_file.write_bytes(bytes(damaged))
        try:
            loaded = RuleLibrary.load(good_file)
        except RuleFileError as error:
            assert "\n" not in str(error) and str(error).startswith(str(good_file))
            refused += 1
            continue
        assert same_rules(loaded, GOOD), offset
    assert refused > 0.7 * len(range(0, len(data), 5))  # most bytes matter


@pytest.mark.parametrize(
    "content, message",
    [(b"hello", "damaged or truncated"), (b"PK\x03\x04" + b"\0" * 40, "damaged or truncated"),
     (b"\x93NUMPY", "damaged or truncated")],
)  # fmt: skip
def test_a_file_that_is_no_archive_is_refused(tmp_path, content, message):
    path = tmp_path / "x.npz"
    path.write_bytes(content)
    assert "not a rule library" in refusal(path) and message in refusal(path)


def test_a_missing_file_a_folder_and_an_unreadable_file_are_named(tmp_path, good_file):
    assert "no such file" in refusal(tmp_path / "none.npz")
    assert "is a folder" in refusal(tmp_path)
    if os.geteuid() != 0:  # root reads anything
        good_file.chmod(0)
        assert "cannot be read" in refusal(good_file)


def test_a_foreign_archive_is_refused(tmp_path):
    table = tmp_path / "table.npz"
    np.savez(table, samples=np.zeros(3))
    assert "not a rule library: no array 'header'" in refusal(table)


def test_an_array_whose_header_claims_more_than_its_data_is_refused_unread(good_file, monkeypatch):
    """A 24 TB shape in an .npy header is refused before anything is allocated."""
    huge = good_file.with_name("huge.npz")
    with zipfile.ZipFile(good_file) as source, zipfile.ZipFile(huge, "w") as target:
        for info in source.infolist():
            data = source.read(info)
            if info.filename == "r0_samples.npy":
                header = {"descr": "<f8", "fortran_order": False, "shape": (10**12, 1000, 3)}
                with target.open(info.filename, "w") as stream:
                    np.lib.format.write_array_header_1_0(stream, header)
                    stream.write(b"\0" * 64)
                continue
            target.writestr(info, data)
    assert "declares" in refusal(huge)
    # And the arrays of a library, uncompressed, have a bound.
    monkeypatch.setattr(context, "MAX_LIBRARY_BYTES", 100)
    assert "more than the 100 a library may hold" in refusal(good_file)


# --- The header -------------------------------------------------------------------------


def header_change(change):
    def apply(header):
        change(header)
        return header

    return apply


@pytest.mark.parametrize(
    "header, message",
    [
        ("[1, 2]", "header is a JSON list, not an object"),
        ("3", "header is a JSON number, not an object"),
        ('"rules"', "header is a JSON string, not an object"),
        ("null", "header is a JSON null, not an object"),
        ("true", "header is a JSON boolean, not an object"),
        ("{not json", "header is not JSON"),
        ("", "header is not JSON"),
        ({"rules": []}, "format None"),
        ({"format": "drake_push.table/1", "rules": []}, "format 'drake_push.table/1'"),
        ({"format": LIBRARY_FORMAT, "version": 3, "rules": []}, "version 3 is newer"),
        ({"format": LIBRARY_FORMAT, "version": "2", "rules": []}, "version: '2'"),
        ({"format": LIBRARY_FORMAT, "version": 0, "rules": []}, "version: 0"),
        ({"format": LIBRARY_FORMAT, "version": True, "rules": []}, "version: True"),
        ({"format": LIBRARY_FORMAT, "version": 2}, "rules: missing, expected a list"),
        ({"format": LIBRARY_FORMAT, "rules": {"a": 1}}, "rules: {'a': 1} (dict), expected a list"),
        ({"format": LIBRARY_FORMAT, "rules": [3]}, "rule 0: 3 (int), expected a JSON object"),
    ],
)  # fmt: skip
def test_a_header_of_the_wrong_kind_is_refused(good_file, header, message):
    _, arrays = contents(good_file)
    rewrite(good_file, header, arrays)
    assert message in refusal(good_file)


def test_a_header_that_is_not_one_string_is_refused(good_file):
    _, arrays = contents(good_file)
    np.savez(good_file, header=np.arange(3.0), **arrays)
    assert "its header is not one string" in refusal(good_file)


NAN = float("nan")


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("part", 5, "part: 5 (int), expected a part signature"),
        ("part", "", "part: '' (str)"),
        ("neighbourhood", "diagonal", "neighbourhood: 'diagonal' (str), expected one of"),
        ("code", -1, "code: -1 (int), expected an integer in [0, 63]"),
        ("code", 64, "code: 64 (int), expected an integer in [0, 63]"),
        ("code", 1.5, "code: 1.5 (float)"),
        ("code", True, "code: True (bool)"),
        ("code", "5", "code: '5' (str)"),
        ("sector", -1, "sector: -1 (int), expected an integer >= 0"),
        ("sector", None, "sector: missing"),
        ("pose", [0.1], "pose: [0.1] (list), expected 3 finite numbers"),
        ("pose", [0.1, 0.2, 0.3, 0.4], "pose: [0.1, 0.2, 0.3, 0.4] (list)"),
        ("pose", [0.1, "a", 0.3], "pose: [0.1, 'a', 0.3] (list)"),
        ("pose", [0.1, NAN, 0.3], "pose: [0.1, nan, 0.3] (list)"),
        ("pose", [0.1, 0.2, True], "pose: [0.1, 0.2, True] (list)"),
        ("pose", 0.1, "pose: 0.1 (float)"),
        ("scenario", 3, "scenario: 3 (int), expected a string"),
        ("trials", -1, "trials: -1 (int), expected an integer >= 0"),
        ("trials", 2.5, "trials: 2.5 (float)"),
        ("relearnt", -1, "relearnt: -1 (int), expected an integer >= 0"),
        ("relearnt", 1.5, "relearnt: 1.5 (float), expected an integer >= 0"),
        ("relearnt", "1", "relearnt: '1' (str)"),
        ("refinements", [1, 0, 0, 2], "refinements: [1, 0, 0, 2] (list), expected a list of 5 "
                                      "integers >= 0 (pushes that refined each action)"),
        ("refinements", [1, 0, 0, 2, 0, 0], "refinements: [1, 0, 0, 2, 0, 0] (list), expected"),
        ("refinements", [1, 0, -1, 2, 0], "refinements: [1, 0, -1, 2, 0] (list), expected"),
        ("refinements", [1, 0, 0.5, 2, 0], "refinements: [1, 0, 0.5, 2, 0] (list), expected"),
        ("refinements", [1, 0, 1.0, 2, 0], "refinements: [1, 0, 1.0, 2, 0] (list), expected"),
        ("refinements", [1, 0, True, 2, 0], "refinements: [1, 0, True, 2, 0] (list), expected"),
        ("refinements", [1, 0, "2", 2, 0], "refinements: [1, 0, '2', 2, 0] (list), expected"),
        ("refinements", [1, 0, 2**63, 2, 0], "refinements: [1, 0, 9223372036854775808"),
        ("refinements", 3, "refinements: 3 (int), expected a list of 5 integers"),
        ("refinements", {"0": 1}, "refinements: {'0': 1} (dict), expected a list"),
        ("learn_time_s", "x", "learn_time_s: 'x' (str), expected a finite number >= 0"),
        ("learn_time_s", -1.0, "learn_time_s: -1.0 (float)"),
        ("mu_contact", float("inf"), "mu_contact: inf (float), expected a finite number >= 0"),
        ("pusher_radius", 0.0, "pusher_radius: 0.0 (float), expected a finite number > 0"),
        ("pusher_radius", NAN, "pusher_radius: nan (float)"),
    ],
)  # fmt: skip
def test_a_rule_field_of_the_wrong_type_or_range_is_refused(good_file, field, value, message):
    header, arrays = contents(good_file)
    if value is None:
        del header["rules"][1][field]
    else:
        header["rules"][1][field] = value
    rewrite(good_file, header, arrays)
    text = refusal(good_file)
    assert "rule 1" in text and message in text


def test_two_rules_for_one_context_are_refused(good_file):
    header, arrays = contents(good_file)
    header["rules"][1].update(code=5, sector=0)
    rewrite(good_file, header, arrays)
    assert "two rules for context 5" in refusal(good_file)


# --- The arrays ------------------------------------------------------------------------


def _set(name, value):
    return lambda arrays: arrays.__setitem__(name, value(arrays[name]))


@pytest.mark.parametrize(
    "change, message",
    [
        (_set("r0_samples", lambda a: a[:-1]), "r0_samples: shape (4, 2, 3), expected (5, S, 3)"),
        (_set("r0_samples", lambda a: a[..., :2]), "r0_samples: shape (5, 2, 2)"),
        (_set("r0_samples", lambda a: a[:, 0]), "r0_samples: shape (5, 3)"),
        (_set("r0_samples", lambda a: a[:, :0]), "r0_samples: shape (5, 0, 3)"),
        (_set("r0_points", lambda a: np.zeros((5, 3))), "r0_points: shape (5, 3), expected (5, 2)"),
        (_set("r0_points", lambda a: np.float64(1.0)), "r0_points: shape ()"),
        (_set("r0_vectors", lambda a: a[:-1]), "r0_vectors: shape (4, 2), expected (5, 2)"),
        (_set("r0_edges", lambda a: np.zeros((5, 2), int)), "r0_edges: shape (5, 2)"),
        (_set("r0_angles", lambda a: np.zeros(6)), "r0_angles: shape (6,), expected (5,)"),
        (_set("r0_edges", lambda a: a.astype(float)), "r0_edges: dtype float64, expected integers"),
        (_set("r0_samples", lambda a: a.astype(int)), "r0_samples: dtype int64, expected floats"),
        (_set("r0_samples", lambda a: a.astype(complex)), "dtype complex128, expected floats"),
        (_set("r0_angles", lambda a: a.astype(str)), "r0_angles: dtype <U"),
        (_set("r0_edges", lambda a: -a - 1), "r0_edges: negative edge index"),
        (_set("r0_vectors", lambda a: np.zeros_like(a)), "r0_vectors: a push of length 0"),
        (lambda arrays: arrays.pop("r1_angles"), "no array 'r1_angles'"),
    ],
)  # fmt: skip
def test_an_array_of_the_wrong_shape_or_dtype_is_refused(good_file, change, message):
    header, arrays = contents(good_file)
    change(arrays)
    rewrite(good_file, header, arrays)
    assert message in refusal(good_file)


@pytest.mark.parametrize("name", ["points", "vectors", "angles", "samples"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_an_array_holding_nan_or_inf_is_refused(good_file, name, bad):
    header, arrays = contents(good_file)
    arrays[f"r1_{name}"].flat[3] = bad
    rewrite(good_file, header, arrays)
    text = refusal(good_file)
    assert f"rule 1 (context 12/3): r1_{name}: holds NaN or infinite values" in text


def test_an_object_array_is_refused_without_unpickling(good_file):
    header, arrays = contents(good_file)
    arrays["r0_angles"] = np.array([object()] * ACTIONS, dtype=object)
    np.savez(good_file, header=np.array(json.dumps(header)), **arrays)  # pickles it
    assert "r0_angles" in refusal(good_file)


def test_a_rule_with_no_actions_is_valid(tmp_path):
    empty = ForwardTable(
        ActionSet(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, int), np.zeros(0)),
        np.zeros((0, 2, 3)), 0.3, 0.005,
    )  # fmt: skip
    library = RuleLibrary((ContextRule(ContextKey("p", "orthogonal", 63), empty),))
    library.save(tmp_path / "r.npz")
    assert len(RuleLibrary.load(tmp_path / "r.npz").rules[0].table.actions) == 0


def test_a_save_never_writes_a_file_that_load_would_refuse(good_file):
    before = good_file.read_bytes()
    bad = make_rule(7)
    bad.table.samples[0, 0, 0] = np.nan  # a failed trial, say
    with pytest.raises(RuleFileError, match="rules.npz: not written: rule 2 .* NaN"):
        GOOD.with_rule(bad).save(good_file)
    assert good_file.read_bytes() == before
    assert sorted(p.name for p in good_file.parent.iterdir()) == ["rules.npz", "rules.npz.lock"]


# --- Merging saves ----------------------------------------------------------------------


def test_a_save_keeps_the_rules_already_in_the_file(good_file):
    RuleLibrary((make_rule(9, seed=9),)).save(good_file)
    loaded = RuleLibrary.load(good_file)
    assert [str(r.key) for r in loaded.rules] == ["5", "12/3", "9"]  # the file's first


@pytest.mark.parametrize(
    "file_trials, new_trials, kept", [(10, 20, "new"), (20, 10, "file"), (10, 10, "file")]
)
def test_on_one_context_the_rule_with_more_trials_is_kept_ties_keep_the_files(
    tmp_path, file_trials, new_trials, kept
):
    path = tmp_path / "r.npz"
    RuleLibrary((make_rule(5, seed=1, trials=file_trials, task="file"),)).save(path)
    RuleLibrary((make_rule(5, seed=2, trials=new_trials, task="new"),)).save(path)
    (rule,) = RuleLibrary.load(path).rules
    assert rule.scenario == kept and rule.trials == max(file_trials, new_trials)
    seed = 2 if kept == "new" else 1
    np.testing.assert_array_equal(rule.table.samples, make_rule(5, seed=seed).table.samples)


def test_on_one_context_a_rule_learnt_again_wins_over_the_one_it_replaced(tmp_path):
    path = tmp_path / "r.npz"
    RuleLibrary((make_rule(5, seed=1, trials=90, task="corner"),)).save(path)
    RuleLibrary((make_rule(5, seed=2, trials=30, task="slot", relearnt=1),)).save(path)
    assert RuleLibrary.load(path).rules[0].scenario == "slot"  # fewer trials, but newer
    RuleLibrary((make_rule(5, seed=3, trials=90, task="corner"),)).save(path)
    assert RuleLibrary.load(path).rules[0].scenario == "slot"  # the old one does not come back


def evidence_rule(task: str, relearnt: int, trials: int, pushes: int, seed: int = 1):
    """Context 5's rule, learnt as ``seed`` says and refined by ``pushes`` pushes."""
    rule = make_rule(5, seed=seed, trials=trials, task=task, relearnt=relearnt)
    return refined_rule(rule, (pushes, 0, 0, 0, 0))


@pytest.mark.parametrize(
    "file, new, kept",
    [
        ((0, 10, 0), (0, 10, 2), "new"),  # the same rule, refined since it was saved
        ((0, 10, 2), (0, 10, 0), "file"),  # ... and never undone by its unrefined self
        ((0, 10, 2), (0, 10, 2), "file"),  # a tie keeps the file's
        ((0, 10, 5), (0, 20, 0), "new"),  # more trials, before refinements
        ((0, 20, 0), (0, 10, 5), "file"),
        ((1, 10, 0), (0, 10, 9), "file"),  # learnt again, before both
        ((0, 10, 9), (1, 5, 0), "new"),
    ],
)  # fmt: skip
def test_on_one_context_rules_rank_by_relearnt_then_trials_then_refining_pushes(
    tmp_path, file, new, kept
):
    path = tmp_path / "r.npz"
    RuleLibrary((evidence_rule("file", *file),)).save(path)
    RuleLibrary((evidence_rule("new", *new, seed=2),)).save(path)
    (rule,) = RuleLibrary.load(path).rules
    winner = evidence_rule(kept, *(new if kept == "new" else file), seed=2 if kept == "new" else 1)
    assert rule.scenario == kept and rule.refinements == winner.refinements
    assert (rule.relearnt, rule.trials) == (winner.relearnt, winner.trials)
    np.testing.assert_array_equal(rule.table.samples, winner.table.samples)
    # In memory, the same order (this library's on a tie); merged() overlays.
    mine, theirs = RuleLibrary((evidence_rule("file", *file),)), RuleLibrary((
        evidence_rule("new", *new, seed=2),))  # fmt: skip
    assert mine.merged_keeping_tried(theirs).rules[0].scenario == kept
    assert mine.merged(theirs).rules[0].scenario == "new"


def test_a_run_that_refines_a_loaded_rule_saves_it_over_the_rule_it_loaded(tmp_path):
    path = tmp_path / "r.npz"
    RuleLibrary((make_rule(5, seed=1, task="corner"), make_rule(9, seed=3))).save(path)
    loaded = RuleLibrary.load(path)
    key = loaded.rules[0].key
    refined = loaded.refined(key, 2, [0.01, 0.0, 0.1]).refined(key, 2, [0.01, 0.0, 0.1])
    refined.save(path)
    again = RuleLibrary.load(path)
    assert [r.key.code for r in again.rules] == [5, 9]
    assert again.find_control(key).refinements == (0, 0, 2, 0, 0)
    np.testing.assert_array_equal(again.find_control(key).table.samples,
                                  refined.find_control(key).table.samples)  # fmt: skip
    # Another run, still holding the rule as it was loaded, does not undo it.
    loaded.save(path)
    assert RuleLibrary.load(path).find_control(key).refinements == (0, 0, 2, 0, 0)


def test_a_save_over_a_corrupt_file_refuses_and_leaves_it(good_file):
    good_file.write_bytes(b"PK damaged")
    with pytest.raises(RuleFileError, match="damaged or truncated"):
        GOOD.save(good_file)
    assert good_file.read_bytes() == b"PK damaged"
    GOOD.save(good_file, merge=False)  # replacing, as the rule cache does
    assert same_rules(RuleLibrary.load(good_file), GOOD)


WRITER = """
import sys, time
from pathlib import Path
from drake_push.control.context import RuleLibrary
from tests.test_context_files import make_rule

path, first, last = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
Path(f"{path}.ready{first}").touch()
while not Path(f"{path}.go").exists():
    time.sleep(0.001)
# As a run does: load the file, learn one more rule, save; many times over.
for code in range(first, last + 1):
    library = RuleLibrary.load(path) if path.exists() else RuleLibrary()
    library = library.with_rule(make_rule(code, seed=code))
    library = library.with_rule(make_rule(63, seed=first, trials=first))  # both learn this one
    library.save(path)
"""


def test_two_processes_saving_one_file_at_once_keep_both_runs_rules(tmp_path):
    path = tmp_path / "shared.npz"
    first, second = list(range(1, 16)), list(range(16, 31))
    writers = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(c[0]), str(c[-1])],
                         cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
        for c in (first, second)
    ]  # fmt: skip
    deadline = time.monotonic() + 60
    while not all(Path(f"{path}.ready{c[0]}").exists() for c in (first, second)):
        assert time.monotonic() < deadline and all(w.poll() is None for w in writers)
        time.sleep(0.01)
    Path(f"{path}.go").touch()
    assert [w.wait(120) for w in writers] == [0, 0]
    loaded = RuleLibrary.load(path)
    assert sorted(r.key.code for r in loaded.rules) == first + second + [63]
    for code in first + second:
        np.testing.assert_array_equal(
            loaded.find_control(make_rule(code).key).table.samples,
            make_rule(code, seed=code).table.samples,
        )
    assert loaded.find_control(make_rule(63).key).trials == second[0]  # more trials won
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries


# --- drake-push rules and run --rules ---------------------------------------------------


def corrupt_files(folder: Path, good: Path) -> dict[str, Path]:
    """One file of each class of corruption."""
    data = good.read_bytes()
    files = {}

    def add(name: str, header_change=None, array_change=None, raw: bytes | None = None):
        path = folder / f"{name}.npz"
        if raw is not None:
            path.write_bytes(raw)
        else:
            header, arrays = contents(good)
            if header_change:
                header = header_change(header)
            if array_change:
                array_change(arrays)
            rewrite(path, header, arrays)
        files[name] = path

    add("empty", raw=b"")
    add("truncated", raw=data[: len(data) // 2])
    add("list_header", header_change=lambda h: "[1, 2]")
    add("number_header", header_change=lambda h: "3")

    def one_value_pose(header):
        header["rules"][0]["pose"] = [0.5]
        return header

    add("one_value_pose", header_change=one_value_pose)
    add("nan", array_change=lambda a: a["r0_samples"].__setitem__((0, 0, 0), np.nan))
    add("wrong_shape", array_change=_set("r0_samples", lambda s: s[:-1]))
    return files


def test_rules_refuses_each_corrupt_file_in_one_line_naming_it(tmp_path, good_file, capsys):
    for name, path in corrupt_files(tmp_path, good_file).items():
        assert main(["rules", str(path)]) == 2, name
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and captured.out == "", name
        assert lines[0].startswith(f"drake-push rules: error: {path}: "), name
        assert "--rules" not in lines[0], name


def test_run_refuses_a_corrupt_rules_file_before_running(tmp_path, good_file, capsys):
    files = corrupt_files(tmp_path, good_file)
    for name in ("truncated", "list_header", "one_value_pose", "nan"):
        before = files[name].read_bytes()
        command = ["run", "peg_in_hole", "--controller", "context", "--rules", str(files[name])]
        assert main(command) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"drake-push run: error: {files[name]}: "), name
        assert files[name].read_bytes() == before  # left as it was


@pytest.mark.parametrize(
    "argv, message",
    [(["rules"], "give a RULES.npz file, or --cache"),
     (["rules", "{tmp}/r.npz", "--cache"], "give a RULES.npz file or --cache, not both"),
     (["rules", ""], "RULES.npz must name a file"),
     (["rules", "{tmp}/none.npz"], "none.npz: no such file"),
     (["rules", "{tmp}/" + "x" * 300 + ".npz"], "cannot be read: File name too long"),
     (["rules", "{tmp}"], "is a folder")],
)  # fmt: skip
def test_rules_names_its_argument_not_the_run_option(tmp_path, capsys, argv, message):
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and "--rules" not in err[0]


def test_rules_into_a_closed_pipe_exits_quietly(tmp_path):
    """``drake-push rules F | head -1``: the listing (150 kB) outgrows the
    pipe, so the writer meets the closed pipe every time."""
    path = tmp_path / "many.npz"
    many = [make_rule(code % 64, seed=code, sector=code // 64) for code in range(1000)]
    RuleLibrary(tuple(many)).save(path)
    listing = subprocess.Popen(
        [sys.executable, "-m", "drake_push.cli", "rules", str(path)], cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    assert listing.stdout.readline().decode() == f"{path}: 1000 context rules\n"
    listing.stdout.close()  # as head does after its line
    assert listing.wait(60) == 0
    assert listing.stderr.read() == b""
