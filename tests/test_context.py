"""Local context: neighbourhoods, the rule library, the context controller,
the switching controller's learning, and trials in the simulated world."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from drake_push.control.actions import Action, ActionSet, ForwardTable
from drake_push.control.context import (
    FREE_CONTEXT,
    NEIGHBOURHOODS,
    ContextController,
    ContextKey,
    ContextRule,
    Relearning,
    RuleLibrary,
    context_code,
    describe_context,
    learning_curve,
    local_context,
    orientation_sector,
    part_signature,
    prediction_error,
    subset_table,
)
from drake_push.control.controllers import predicted_outcomes
from drake_push.control.factory import learned_table, make_controller
from drake_push.control.monitor import EpisodeLog, StuckState
from drake_push.control.records import ExecutorState, PushRecord
from drake_push.planning.cspace import Grid
from drake_push.planning.types import Segment
from drake_push.polygon import displacement_in_frame
from drake_push.scenario import scenario_from_dict
from drake_push.shapes import shape
from drake_push.sim.switching_controller import LearningLog, SwitchingController

PEG = shape("peg")
SIGNATURE = part_signature(PEG, 0.3, 0.005)

# --- Neighbourhoods on hand-made grids --------------------------------------

GRID = Grid(x0=0.0, y0=0.0, theta0=0.0, cell_size=0.01, shape=(7, 7, 8))


def centre(i: int, j: int, k: int) -> np.ndarray:
    return GRID.centre((i, j, k))


@pytest.mark.parametrize("name, size", [("orthogonal", 6), ("full", 26), ("deep", 12)])
def test_each_neighbourhood_reads_each_of_its_cells(name, size):
    """Blocking one cell at a neighbour's offset sets exactly that bit."""
    offsets = NEIGHBOURHOODS[name]
    assert len(offsets) == size == len({tuple(o) for o in offsets})
    assert not any((o == 0).all() for o in offsets)
    for bit, offset in enumerate(offsets):
        free = np.ones(GRID.shape, bool)
        cell = np.array([3, 3, 4]) + offset
        free[cell[0], cell[1], cell[2] % 8] = False
        bits = local_context(free, GRID, centre(3, 3, 4), offsets)
        assert context_code(bits) == 1 << bit, (name, bit)


def test_contexts_are_named_by_their_blocked_neighbours():
    assert describe_context(0b001100) == "+y -y"
    full = NEIGHBOURHOODS["full"]
    bit = next(b for b, o in enumerate(full) if tuple(o) == (1, -1, 0))
    assert describe_context(1 << bit, full) == "+x-y"


def test_the_full_neighbourhood_sees_a_diagonal_wall_the_orthogonal_one_misses():
    free = np.ones(GRID.shape, bool)
    free[4, 4, :] = False  # a post diagonally next to cell (3, 3)
    assert (
        context_code(local_context(free, GRID, centre(3, 3, 2), NEIGHBOURHOODS["orthogonal"])) == 0
    )
    full = local_context(free, GRID, centre(3, 3, 2), NEIGHBOURHOODS["full"])
    assert full.sum() == 3  # (1, 1, -1), (1, 1, 0), (1, 1, 1)


def test_the_deep_neighbourhood_sees_a_wall_two_cells_away():
    free = np.ones(GRID.shape, bool)
    free[5, :, :] = False
    deep = local_context(free, GRID, centre(3, 3, 2), NEIGHBOURHOODS["deep"])
    assert deep.tolist() == [0] * 6 + [1] + [0] * 5  # only +2 x
    # Off the table counts as blocked, and theta wraps round.
    edge = local_context(np.ones(GRID.shape, bool), GRID, centre(0, 3, 7), NEIGHBOURHOODS["deep"])
    assert edge[[1, 7]].tolist() == [1, 1] and edge.sum() == 2


# --- Keys and signatures -------------------------------------------------------


def test_a_part_signature_names_the_part_and_its_contact_settings():
    assert part_signature(PEG, 0.3, 0.005) == SIGNATURE
    assert part_signature(shape("L"), 0.3, 0.005) != SIGNATURE
    assert part_signature(PEG, 0.5, 0.005) != SIGNATURE
    assert part_signature(PEG, 0.3, 0.006) != SIGNATURE


@pytest.mark.parametrize(
    "theta, sectors, expected",
    [(0.0, 4, 0), (0.7, 4, 0), (0.8, 4, 1), (np.pi, 4, 2), (-np.pi / 2, 4, 3), (-0.1, 4, 0),
     (3.0, 1, 0), (2 * np.pi + 0.1, 8, 0)],
)  # fmt: skip
def test_orientation_sectors_split_the_turn(theta, sectors, expected):
    assert orientation_sector(theta, sectors) == expected


# --- The library -----------------------------------------------------------------


def make_rule(code: int, actions: int = 5, seed: int = 0, sector: int = 0) -> ContextRule:
    rng = np.random.default_rng(seed)
    table = ForwardTable(
        ActionSet(
            rng.normal(size=(actions, 2)), rng.normal(size=(actions, 2)),
            rng.integers(0, 4, actions), rng.normal(size=actions),
        ),
        rng.normal(size=(actions, 2, 3)),
        0.3,
        0.005,
    )  # fmt: skip
    key = ContextKey(SIGNATURE, "orthogonal", code, sector)
    return ContextRule(key, table, (0.1, 0.2, 0.3), "peg_in_hole", 2 * actions, 1.5)


def test_a_rule_is_found_once_added_and_replaced_not_duplicated():
    library = RuleLibrary()
    key = ContextKey(SIGNATURE, "orthogonal", 5)
    assert library.find_control(key) is None and key not in library
    grown = library.with_rule(make_rule(5))
    assert len(library) == 0  # immutable
    assert grown.find_control(key).trials == 10 and key in grown
    assert grown.find_control(ContextKey(SIGNATURE, "orthogonal", 5, sector=1)) is None
    assert grown.find_control(ContextKey(SIGNATURE, "full", 5)) is None
    again = grown.with_rule(make_rule(5, seed=1))
    assert len(again) == 1 and again.find_control(key) is not grown.find_control(key)
    with pytest.raises(ValueError, match="two rules"):
        RuleLibrary((make_rule(5), make_rule(5, seed=2)))


def test_the_library_round_trips_through_its_file(tmp_path):
    library = RuleLibrary((make_rule(5), make_rule(63, actions=0), make_rule(12, sector=3)))
    path = tmp_path / "rules.npz"
    library.save(path)
    loaded = RuleLibrary.load(path)
    assert [r.key for r in loaded.rules] == [r.key for r in library.rules]
    for a, b in zip(library.rules, loaded.rules):
        np.testing.assert_array_equal(a.table.samples, b.table.samples)
        np.testing.assert_array_equal(a.table.actions.points, b.table.actions.points)
        np.testing.assert_array_equal(a.table.actions.vectors, b.table.actions.vectors)
        np.testing.assert_array_equal(a.table.actions.edges, b.table.actions.edges)
        assert (a.pose, a.scenario, a.trials, a.learn_time_s) == (
            b.pose,
            b.scenario,
            b.trials,
            b.learn_time_s,
        )
        assert (a.table.mu_contact, a.table.pusher_radius) == (
            b.table.mu_contact,
            b.table.pusher_radius,
        )
    # No temporary left behind; the lock file stays (removing it would race).
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rules.npz", "rules.npz.lock"]


def test_a_file_that_is_not_a_library_is_refused_by_name(tmp_path):
    bad = tmp_path / "table.npz"
    np.savez(bad, samples=np.zeros(3))
    with pytest.raises(ValueError, match="table.npz: not a rule library"):
        RuleLibrary.load(bad)
    text = tmp_path / "notes.npz"
    text.write_text("hello")
    with pytest.raises(ValueError, match="notes.npz: not a rule library"):
        RuleLibrary.load(text)


# --- Rules refined by the pushes they choose (issue 14) ----------------------------

#: Three pushes, two trial samples each: +x, +y, and a turn.
HAND_SAMPLES = np.array([
    [[0.010, 0.000, 0.00], [0.012, 0.002, 0.02]],
    [[0.000, 0.008, 0.00], [0.000, 0.010, 0.00]],
    [[0.002, 0.000, 0.20], [0.000, 0.000, 0.10]],
])  # fmt: skip
WEIGHT = 0.05  # m/rad


def hand_rule(code: int = 9) -> ContextRule:
    actions = ActionSet(np.zeros((3, 2)), np.array([[0.02, 0.0], [0.0, 0.02], [0.02, 0.0]]),
                        np.zeros(3, int), np.zeros(3))  # fmt: skip
    table = ForwardTable(actions, HAND_SAMPLES.copy(), 0.3, 0.005)
    return ContextRule(ContextKey(SIGNATURE, "orthogonal", code), table, (0.1, 0.2, 0.0), "t", 6)


def test_a_rule_starts_unrefined_and_its_counts_are_one_integer_per_action():
    rule = hand_rule()
    assert rule.refinements == (0, 0, 0) and rule.refined_pushes == 0
    given = ContextRule(rule.key, rule.table, refinements=np.array([1, 0, 4]))
    assert given.refinements == (1, 0, 4) and type(given.refinements[0]) is int
    assert given.refined_pushes == 5 and hash(given.refinements) == hash((1, 0, 4))
    for bad, message in [((1, 2), r"shape \(2,\), expected \(3,\)"), ((0, -1, 0), r"\[0, -1, 0\], expected integers >= 0"),
                         ((0.5, 0, 0), r"\[0.5, 0.0, 0.0\], expected integers >= 0"), (((1, 2, 3),), r"shape \(1, 3\)")]:  # fmt: skip
        with pytest.raises(ValueError, match="rule of context 9: refinements: " + message):
            ContextRule(rule.key, rule.table, refinements=bad)


def test_a_push_moves_its_row_towards_what_it_did_and_nothing_else():
    rule = hand_rule()
    observed = np.array([0.002, 0.004, 0.03])  # the +y push went less far, and turned
    refined = rule.refined(1, observed)
    # The row's mean moves a third of the way (2 trials + this push).
    old_mean = HAND_SAMPLES[1].mean(axis=0)
    np.testing.assert_allclose(refined.table.mean[1], old_mean + (observed - old_mean) / 3)
    np.testing.assert_allclose(refined.table.mean[1], [0.002 / 3, 0.009 - 0.005 / 3, 0.01])
    np.testing.assert_allclose(refined.table.spread[1], rule.table.spread[1], atol=1e-15)
    # Other rows, the action set and the rule's other fields are untouched.
    np.testing.assert_array_equal(refined.table.samples[[0, 2]], HAND_SAMPLES[[0, 2]])
    assert refined.table.actions is rule.table.actions
    assert refined.refinements == (0, 1, 0) and refined.refined_pushes == 1
    assert (refined.key, refined.pose, refined.scenario, refined.trials, refined.relearnt) == (
        rule.key, rule.pose, rule.scenario, rule.trials, rule.relearnt)  # fmt: skip
    # The rule it came from is as it was: a new rule, not a changed one.
    np.testing.assert_array_equal(rule.table.samples, HAND_SAMPLES)
    assert rule.refinements == (0, 0, 0) and refined.table.samples is not rule.table.samples
    # And the prediction is nearer what the push did.
    before = prediction_error(rule, 1, observed, rotation_weight=WEIGHT)
    after = prediction_error(refined, 1, observed, rotation_weight=WEIGHT)
    assert after == pytest.approx(before * 2 / 3) and after < before


def test_the_prediction_error_is_translation_plus_weighted_rotation():
    rule = hand_rule()  # row 0's mean: (0.011, 0.001, 0.01)
    error = prediction_error(rule, 0, [0.014, 0.005, 0.11], rotation_weight=WEIGHT)
    assert error == pytest.approx(0.005 + WEIGHT * 0.1)  # hypot(3, 4) mm + 50 mm/rad x 0.1 rad
    assert prediction_error(rule.table, 0, [0.014, 0.005, 0.11], rotation_weight=0.0) == (
        pytest.approx(0.005))  # fmt: skip
    # A half-length push is predicted to move the part half as far.
    assert prediction_error(rule, 0, [0.0055, 0.0005, 0.005], 0.5, rotation_weight=WEIGHT) == (
        pytest.approx(0.0, abs=1e-15))  # fmt: skip
    with pytest.raises(ValueError, match="rotation_weight: -1.0 .float., expected a finite"):
        prediction_error(rule, 0, [0.0, 0.0, 0.0], rotation_weight=-1.0)


def test_the_same_push_again_and_again_drives_the_error_down_to_nothing():
    """A running mean: after n pushes of y the row's mean is
    ``(2 m_0 + n y) / (2 + n)``, so its error is ``2 e_0 / (2 + n)``."""
    rule = hand_rule()
    y = np.array([0.004, -0.002, -0.05])
    errors, refined = learning_curve(rule, [(2, y, 1.0)] * 200, rotation_weight=WEIGHT)
    first = prediction_error(rule, 2, y, rotation_weight=WEIGHT)
    assert first == pytest.approx(np.hypot(0.003, 0.002) + WEIGHT * 0.2)
    np.testing.assert_allclose(errors, 2 * first / (2 + np.arange(200)), rtol=1e-9)
    assert (np.diff(errors) < 0).all() and errors[-1] < 0.01 * errors[0]
    assert refined.refinements == (0, 0, 200)
    np.testing.assert_allclose(refined.table.mean[2], (2 * HAND_SAMPLES[2].mean(0) + 200 * y) / 202)


def test_scattered_pushes_bring_the_row_to_their_mean():
    rule = hand_rule()
    rng = np.random.default_rng(3)
    observed = np.array([0.005, 0.0, 0.0]) + rng.normal(scale=[0.002, 0.001, 0.02], size=(2000, 3))
    errors, refined = learning_curve(rule, [(0, o, 1.0) for o in observed], rotation_weight=WEIGHT)
    prior = 2 * HAND_SAMPLES[0].mean(axis=0)
    for n in (1, 10, 2000):  # trials and pushes, each weighing one
        partial = rule
        for o in observed[:n]:
            partial = partial.refined(0, o)
        np.testing.assert_allclose(partial.table.mean[0], (prior + observed[:n].sum(0)) / (2 + n))
    np.testing.assert_allclose(refined.table.mean[0], observed.mean(0), atol=1e-4)
    assert abs(refined.table.mean[0, 0] - 0.005) < 2e-4  # the trials said 0.011; pushes, 0.005
    assert len(errors) == 2000 and errors[:10].mean() > errors[-500:].mean()


def test_a_shortened_push_refines_the_row_as_a_full_length_one():
    """The controller may push ``alpha`` of a row's length: the motion seen
    counts as ``1 / alpha`` of a full push's."""
    rule = hand_rule()
    full = rule.refined(0, [0.008, 0.001, 0.02])
    half = rule.refined(0, [0.004, 0.0005, 0.01], scale=0.5)
    np.testing.assert_allclose(half.table.samples, full.table.samples, rtol=1e-12)
    np.testing.assert_allclose(half.table.mean[0], HAND_SAMPLES[0].mean(0) + (
        np.array([0.008, 0.001, 0.02]) - HAND_SAMPLES[0].mean(0)) / 3)  # fmt: skip
    unscaled = rule.refined(0, [0.004, 0.0005, 0.01])
    assert not np.allclose(unscaled.table.mean[0], half.table.mean[0])


@pytest.mark.parametrize(
    "action, observed, scale, message",
    [
        (3, [0.0, 0.0, 0.0], 1.0, r"action: 3 \(int\), expected an integer in \[0, 2\]"),
        (-1, [0.0, 0.0, 0.0], 1.0, r"action: -1 \(int\)"),
        (1.0, [0.0, 0.0, 0.0], 1.0, r"action: 1.0 \(float\)"),
        (True, [0.0, 0.0, 0.0], 1.0, r"action: True \(bool\)"),
        (0, [0.0, 0.0], 1.0, r"observed: \[0.0, 0.0\] \(shape \(2,\)\), expected \(dx, dy, dtheta\)"),
        (0, [[0.0, 0.0, 0.0]], 1.0, r"observed: .* \(shape \(1, 3\)\)"),
        (0, [0.0, np.nan, 0.0], 1.0, r"observed: \[0.0, nan, 0.0\].*3 finite numbers"),
        (0, [0.0, 0.0, np.inf], 1.0, r"observed: \[0.0, 0.0, inf\]"),
        (0, "far", 1.0, r"observed: 'far' \(str\)"),
        (0, [0.0, 0.0, 0.0], 0.0, r"scale: 0.0 \(float\), expected a finite number > 0"),
        (0, [0.0, 0.0, 0.0], -0.5, r"scale: -0.5 \(float\)"),
        (0, [0.0, 0.0, 0.0], np.nan, r"scale: nan \(float\)"),
        (0, [0.0, 0.0, 0.0], np.inf, r"scale: inf \(float\)"),
        (0, [0.0, 0.0, 0.0], "1", r"scale: '1' \(str\)"),
        (0, [1e308, 0.0, 0.0], 1e-3, r"observed / scale = \[inf, 0.0, 0.0\] is not finite"),
    ],
)  # fmt: skip
def test_a_push_that_cannot_refine_a_rule_is_refused_naming_why(action, observed, scale, message):
    rule = hand_rule()
    with pytest.raises(ValueError, match="refining the rule of context 9: " + message):
        rule.refined(action, observed, scale)
    with pytest.raises(ValueError, match="prediction error: " + message):
        prediction_error(rule, action, observed, scale, rotation_weight=WEIGHT)
    np.testing.assert_array_equal(rule.table.samples, HAND_SAMPLES)
    # An index from numpy (as np.argmin gives) is a row like any other.
    assert rule.refined(np.int64(2), np.zeros(3)).refinements == (0, 0, 1)


def test_a_library_refines_one_rule_in_its_place():
    rules = (hand_rule(5), hand_rule(9), hand_rule(12))
    library = RuleLibrary(rules)
    key = rules[1].key
    refined = library.refined(key, 0, [0.02, 0.0, 0.0], scale=0.5)
    assert [r.key.code for r in refined.rules] == [5, 9, 12]  # the order kept
    assert refined.rules[0] is rules[0] and refined.rules[2] is rules[2]
    assert refined.find_control(key).refinements == (1, 0, 0)
    np.testing.assert_allclose(refined.find_control(key).table.mean[0],
                               [(0.022 + 0.04) / 3, 0.002 / 3, 0.02 / 3])  # fmt: skip
    assert library.find_control(key) is rules[1] and rules[1].refinements == (0, 0, 0)
    with pytest.raises(KeyError, match="no rule for context 7 to refine"):
        library.refined(ContextKey(SIGNATURE, "orthogonal", 7), 0, [0.0, 0.0, 0.0])


def test_the_context_controller_follows_its_rule_once_refined():
    """A rule whose one +y push is found never to move the part (a wall the
    trials did not meet, say) comes to predict a trap: the refined table,
    not the learnt one, decides."""
    c = controller()
    key = c.key(9, 0.0)
    library = RuleLibrary((hand_rule(9),))
    decision = c.decide(library, key, POSE, SEGMENT)  # the segment runs along +y
    assert decision.action.vector.tolist() == pytest.approx([0.0, 0.02])
    assert not decision.predicted_trap and decision.gain > 0.5
    gains = []
    for _ in range(100):
        library = library.refined(key, 1, [0.0, 0.0, 0.0])
        gains.append(c.decide(library, key, POSE, SEGMENT).gain)
    assert library.find_control(key).refinements == (0, 100, 0)
    assert (np.diff(gains) < 0).all()
    assert c.decide(library, key, POSE, SEGMENT).predicted_trap


# --- The context controller ------------------------------------------------------

FREE = make_controller("learned", PEG, 0.3, 0.005)
SEGMENT = Segment((0.20, 0.10, 0.0), (0.20, 0.30, 0.0))
POSE = np.array([0.20, 0.12, 0.0])


def controller() -> ContextController:
    return ContextController(FREE, SIGNATURE)


def test_the_free_context_uses_the_free_space_table():
    decision = controller().decide(
        RuleLibrary(), controller().key(FREE_CONTEXT, 0.0), POSE, SEGMENT
    )
    assert decision.action == FREE.act(POSE, SEGMENT, np.random.default_rng(0))
    assert not decision.predicted_trap and decision.gain > 0.5


def test_a_context_without_a_rule_is_not_guessed():
    c = controller()
    key = c.key(5, 0.0)
    assert c.needs_rule(RuleLibrary(), key) and not c.needs_rule(RuleLibrary(), c.key(0, 0.0))
    with pytest.raises(KeyError, match="no rule for context 5"):
        c.decide(RuleLibrary(), key, POSE, SEGMENT)


def test_the_rule_of_the_context_decides_and_a_rule_that_cannot_move_the_part_is_a_trap():
    c = controller()
    table = FREE.table
    # In this "context" only the pushes that move the part sideways work:
    # the rule's table predicts that and the controller picks one of them,
    # though free space would push straight on.
    sideways = np.abs(table.mean[:, 0]) > 2 * np.abs(table.mean[:, 1])
    rule = ContextRule(c.key(9, 0.0), subset_table(table, sideways))
    decision = c.decide(RuleLibrary((rule,)), c.key(9, 0.0), POSE, SEGMENT)
    chosen = np.flatnonzero(np.all(np.isclose(table.actions.points, decision.action.point), axis=1))
    assert sideways[chosen].any()
    assert decision.gain < 0.5  # it knows sideways pushes barely help
    # A rule whose every push leaves the part where it is: no progress.
    stuck = ForwardTable(table.actions, np.zeros_like(table.samples), 0.3, 0.005)
    decision = c.decide(
        RuleLibrary((ContextRule(c.key(3, 0.0), stuck),)), c.key(3, 0.0), POSE, SEGMENT
    )
    assert decision.predicted_trap and decision.gain < 0.05
    # A rule with no available push at all: a trap, and the free-space push
    # (which the executor will find blocked), not an endless wait.
    empty = ContextRule(c.key(63, 0.0), subset_table(table, np.zeros(len(table.actions), bool)))
    decision = c.decide(RuleLibrary((empty,)), c.key(63, 0.0), POSE, SEGMENT)
    assert decision.predicted_trap and decision.gain == 0.0
    assert decision.action == FREE.act(POSE, SEGMENT, np.random.default_rng(0))


def test_only_the_pushes_that_can_be_made_are_chosen_and_judged():
    c = controller()
    table = FREE.table
    free_choice = c.decide(RuleLibrary(), c.key(0, 0.0), POSE, SEGMENT).action
    chosen = np.all(np.isclose(table.actions.points, free_choice.point), axis=1) & np.all(
        np.isclose(table.actions.vectors * (np.linalg.norm(free_choice.vector)
                   / np.linalg.norm(table.actions.vectors, axis=1))[:, None],
                   free_choice.vector), axis=1)  # fmt: skip
    assert chosen.sum() == 1
    # The best push cannot be made here: the next best that can is chosen.
    blocked_best = lambda actions, pose: ~chosen  # noqa: E731
    decision = c.decide(RuleLibrary(), c.key(0, 0.0), POSE, SEGMENT, blocked_best)
    assert decision.action != free_choice and not decision.predicted_trap
    # The learned controller does the same with the mask given directly.
    rng = np.random.default_rng(0)
    assert FREE.act(POSE, SEGMENT, rng, available=~chosen) == decision.action
    assert FREE.act(POSE, SEGMENT, rng, available=np.ones(len(chosen), bool)) == free_choice
    # Only pushes that would move the part backwards can be made: a predicted trap.
    backwards = table.mean[:, 1] < -0.002  # the segment runs along +y
    decision = c.decide(RuleLibrary(), c.key(0, 0.0), POSE, SEGMENT, lambda a, p: backwards)
    assert (
        decision.predicted_trap
        and backwards[
            np.flatnonzero(np.all(np.isclose(table.actions.points, decision.action.point), axis=1))
        ].any()
    )
    # None can be made: a predicted trap (the executor will refuse the push).
    none = lambda actions, pose: np.zeros(len(actions), bool)  # noqa: E731
    decision = c.decide(RuleLibrary(), c.key(0, 0.0), POSE, SEGMENT, none)
    assert decision.predicted_trap and decision.gain == 0.0
    # A rule's own (smaller) action set is what the mask is asked for.
    sideways = np.abs(table.mean[:, 0]) > 2 * np.abs(table.mean[:, 1])
    rule = ContextRule(c.key(9, 0.0), subset_table(table, sideways))
    asked = []
    c.decide(RuleLibrary((rule,)), c.key(9, 0.0), POSE, SEGMENT,
             lambda actions, pose: asked.append(len(actions)) or np.ones(len(actions), bool))  # fmt: skip
    assert asked == [int(sideways.sum())]


# --- The switching controller learns once per context ----------------------------


class CountingLearner:
    def __init__(self):
        self.calls: list[ContextKey] = []

    def __call__(self, key: ContextKey, pose: np.ndarray) -> ContextRule:
        self.calls.append(key)
        return ContextRule(key, FREE.table, tuple(pose))


def switching_system(learner, library=None, relearning=None):
    system = SwitchingController(
        {"learned": FREE}, "learned", 3, period=0.01, context_controller=controller(),
        learner=learner, library=library, relearning=relearning,
    )  # fmt: skip
    context = system.CreateDefaultContext()
    system.estimated_pose_input.FixValue(context, POSE)
    system.segment_input.FixValue(context, SEGMENT)
    return system, context


def idle(end: float = 0.0) -> ExecutorState:
    return ExecutorState(((end, 0.0, 0.0, 0.1),))


def test_a_rule_learnt_for_a_context_is_reused_not_relearnt():
    learner = CountingLearner()
    system, context = switching_system(learner)
    bits = np.array([1, 0, 1, 0, 0, 0], float)
    system.context_input.FixValue(context, bits)
    system.executor_state_input.FixValue(context, idle())
    # Before the rule exists the command is empty: the executor waits.
    assert system.push_command_output.Eval(context).action is None
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.1)  # ten learning ticks in the same context
    assert learner.calls == [ContextKey(SIGNATURE, "orthogonal", 5)]
    library = system.library(context)
    assert len(library) == 1
    command = system.push_command_output.Eval(context)
    assert command.action is not None and command.rule == "5" and command.controller == "context"
    # Another context is learnt once too; the first is not learnt again.
    system.context_input.FixValue(context, np.array([0, 0, 0, 1, 0, 0], float))
    simulator.AdvanceTo(0.2)
    assert [k.code for k in learner.calls] == [5, 8]
    # The free context needs no rule.
    system.context_input.FixValue(context, np.zeros(6))
    simulator.AdvanceTo(0.3)
    assert len(learner.calls) == 2
    assert system.push_command_output.Eval(context).rule == "0"


def test_rules_known_at_the_start_are_not_learnt_and_none_is_learnt_mid_push():
    learner = CountingLearner()
    known = RuleLibrary((ContextRule(ContextKey(SIGNATURE, "orthogonal", 5), FREE.table),))
    system, context = switching_system(learner, known)
    system.context_input.FixValue(context, np.array([1, 0, 1, 0, 0, 0], float))
    system.executor_state_input.FixValue(context, idle())
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.1)
    assert learner.calls == []
    system.context_input.FixValue(context, np.array([0, 1, 0, 0, 0, 0], float))
    system.executor_state_input.FixValue(context, idle(end=10.0))  # a push under way
    simulator.AdvanceTo(0.3)
    assert learner.calls == []
    system.executor_state_input.FixValue(context, idle(end=0.0))
    simulator.AdvanceTo(0.4)
    assert [k.code for k in learner.calls] == [2]


def stuck_log(count: int) -> EpisodeLog:
    """An episode log that has met ``count`` stuck states."""
    return EpisodeLog(stuck=tuple(StuckState(p, "trap", 0.1, ((0, 0, 0),)) for p in range(count)))


def test_a_rule_learnt_elsewhere_is_learnt_again_where_the_run_gets_stuck():
    learner = CountingLearner()
    key5 = ContextKey(SIGNATURE, "orthogonal", 5)
    # The rule of context 5 was learnt in another task (a corner, say).
    corner = ContextRule(key5, FREE.table, (0.5, 0.5, 0.0), "corner", trials=40)
    system, context = switching_system(learner, RuleLibrary((corner,)), Relearning("slot", 0.02))
    system.context_input.FixValue(context, np.array([1, 0, 1, 0, 0, 0], float))
    system.executor_state_input.FixValue(context, idle())
    system.episode_log_input.FixValue(context, stuck_log(0))
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.1)
    assert learner.calls == []  # not stuck: the carried rule serves
    system.episode_log_input.FixValue(context, stuck_log(1))
    simulator.AdvanceTo(0.2)
    assert learner.calls == [key5]  # stuck with a rule from elsewhere: learnt here
    rule = system.library(context).find_control(key5)
    assert rule is not corner and rule.relearnt == 1 and rule.pose == tuple(POSE)
    log = system.learning_log(context)
    assert log.relearnt == (key5,) and log.stuck_seen == 1
    # Stuck again in the same context: learnt here already, once is enough.
    system.episode_log_input.FixValue(context, stuck_log(2))
    simulator.AdvanceTo(0.3)
    assert learner.calls == [key5]
    # A library saved and merged keeps the rule learnt again over the old one,
    # though the old one had more trials.
    merged = RuleLibrary((corner,)).merged_keeping_tried(system.library(context))
    assert merged.find_control(key5).relearnt == 1


@pytest.mark.parametrize(
    "rule_scenario, rule_pose, relearning, stuck, expected_calls",
    [
        ("slot", (0.21, 0.12, 0.0), Relearning("slot", 0.02), 1, 0),  # learnt here: kept
        ("slot", (0.26, 0.12, 0.0), Relearning("slot", 0.02), 1, 1),  # 6 cm away: again
        ("slot", (0.26, 0.12, 0.0), Relearning("slot", 0.1), 1, 0),  # within 10 cm: kept
        ("corner", (0.5, 0.5, 0.0), None, 1, 0),  # relearning off
        ("corner", (0.5, 0.5, 0.0), Relearning("slot"), 0, 0),  # never stuck
    ],
)
def test_when_a_rule_is_learnt_again(rule_scenario, rule_pose, relearning, stuck, expected_calls):
    learner = CountingLearner()
    key5 = ContextKey(SIGNATURE, "orthogonal", 5)
    known = RuleLibrary((ContextRule(key5, FREE.table, rule_pose, rule_scenario),))
    system, context = switching_system(learner, known, relearning)
    system.context_input.FixValue(context, np.array([1, 0, 1, 0, 0, 0], float))
    system.executor_state_input.FixValue(context, idle())
    system.episode_log_input.FixValue(context, stuck_log(stuck))
    Simulator(system, context).AdvanceTo(0.1)
    assert len(learner.calls) == expected_calls


def test_a_stuck_state_met_mid_push_or_in_free_space_relearns_nothing():
    learner = CountingLearner()
    key5 = ContextKey(SIGNATURE, "orthogonal", 5)
    known = RuleLibrary((ContextRule(key5, FREE.table, (0.5, 0.5, 0.0), "corner"),))
    system, context = switching_system(learner, known, Relearning("slot"))
    system.context_input.FixValue(context, np.zeros(6))  # free space: no rule to relearn
    system.executor_state_input.FixValue(context, idle())
    system.episode_log_input.FixValue(context, stuck_log(1))
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.1)
    assert learner.calls == [] and system.learning_log(context).stuck_seen == 1
    # That stuck state is spent: back in context 5 nothing is relearnt for it.
    system.context_input.FixValue(context, np.array([1, 0, 1, 0, 0, 0], float))
    simulator.AdvanceTo(0.2)
    assert learner.calls == []
    # A new one met while a push is under way waits for the push to end.
    system.episode_log_input.FixValue(context, stuck_log(2))
    system.executor_state_input.FixValue(context, idle(end=10.0))
    simulator.AdvanceTo(0.3)
    assert learner.calls == []
    system.executor_state_input.FixValue(context, idle(end=0.0))
    simulator.AdvanceTo(0.4)
    assert learner.calls == [key5]


# --- Trials in the simulated world ----------------------------------------------

WALL_PEG = {
    "name": "peg_by_a_wall",
    "bounds": [0.0, 0.0, 0.4, 0.4],
    "object": {"shape": "peg"},
    "obstacles": [
        {"name": "wall", "polygon": [[0.0, 0.30], [0.4, 0.30], [0.4, 0.32], [0.0, 0.32]]}
    ],
    "start": [0.2, 0.1, 0.0],
    "goal": [0.2, 0.2, 0.0],
}


@pytest.fixture(scope="module")
def trial_world():
    from drake_push.sim.trials import TrialWorld

    return TrialWorld(scenario_from_dict(WALL_PEG), samples=1)


def test_trials_in_free_space_agree_with_the_quasi_static_table(trial_world):
    """Away from the wall the simulated world and the quasi-static model of
    issue 3 should tell the same story: a trial (on one set of feet) lands
    within the model's outcomes over its 100 pressure distributions, give or
    take 3 mm and 0.03 rad."""
    table = learned_table(PEG, 0.3, 0.005, 0)
    pose = np.array([0.2, 0.12, 0.3])
    for a in range(0, len(table.actions), 7):
        outcome = trial_world.push(pose, table.actions.points[a], table.actions.vectors[a], 0)
        low, high = table.samples[a].min(0), table.samples[a].max(0)
        slack = np.array([0.003, 0.003, 0.03])
        assert np.all(outcome >= low - slack) and np.all(outcome <= high + slack), (
            a,
            outcome,
            low,
            high,
        )


def test_a_push_into_the_wall_barely_moves_the_part(trial_world):
    # The peg upright, its top 1 mm below the wall; pushed up from below.
    pose = trial_world.clear_pose(np.array([0.2, 0.30 - 0.04 - 0.001, 0.0]))
    assert 0.30 - 0.04 - pose[1] < 0.002
    free = trial_world.push(
        np.array([0.2, 0.2, 0.0]), np.array([0.0, -0.04]), np.array([0.0, 0.02]), 0
    )
    blocked = trial_world.push(pose, np.array([0.0, -0.04]), np.array([0.0, 0.02]), 0)
    assert free[1] > 0.015
    assert blocked[1] < 0.002


def test_a_pose_in_the_wall_is_moved_clear_for_the_trials(trial_world):
    inside = np.array([0.2, 0.265, 0.0])  # 5 mm into the wall
    pose = trial_world.clear_pose(inside)
    assert trial_world.checker.clearance(pose)[0] >= 0.0005 - 1e-12
    assert np.linalg.norm(pose[:2] - inside[:2]) < 0.007 and pose[2] == inside[2]


# --- Scenario keys -----------------------------------------------------------------


def test_context_settings_default_and_read():
    scenario = scenario_from_dict(WALL_PEG)
    assert scenario.context.neighbourhood == "orthogonal" and scenario.context.trial_samples == 2
    assert scenario.planner.replan == "tube" and scenario.run.max_traps == 5
    scenario = scenario_from_dict({
        **WALL_PEG, "context": {"neighbourhood": "deep", "cell_size": 0.005, "theta_slices": 64,
                                "orientation_sectors": 4, "trial_samples": 1, "trial_time_step": 0.005,
                                "relearn": False, "relearn_distance": 0.05},
        "planner": {"replan": "continual"}, "run": {"max_traps": 2},
    })  # fmt: skip
    c = scenario.context
    assert (c.neighbourhood, c.cell_size, c.theta_slices, c.orientation_sectors, c.trial_samples,
            c.trial_time_step, c.relearn, c.relearn_distance) == ("deep", 0.005, 64, 4, 1, 0.005,
                                                                  False, 0.05)  # fmt: skip
    assert scenario.planner.replan == "continual" and scenario.run.max_traps == 2


@pytest.mark.parametrize(
    "extra, message",
    [
        ({"context": {"neighbourhood": "diagonal"}}, r"context\.neighbourhood: must be one of"),
        ({"context": {"cell_size": 0}}, r"context\.cell_size"),
        ({"context": {"theta_slices": 2}}, r"context\.theta_slices"),
        ({"context": {"trial_samples": 0}}, r"context\.trial_samples"),
        ({"context": {"trial_time_step": -0.01}}, r"context\.trial_time_step"),
        ({"context": {"relearn": "yes"}}, r"context\.relearn: must be true or false"),
        ({"context": {"refine": 1}}, r"context\.refine: must be true or false"),
        ({"context": {"relearn_distance": 0}}, r"context\.relearn_distance"),
        ({"context": {"relearn_distance": 100.0}}, r"context\.relearn_distance"),
        ({"context": {"cell": 0.01}}, r"context\.cell: unknown key \(did you mean 'cell_size'\?\)"),
        ({"planner": {"replan": "sometimes"}}, r"planner\.replan: must be tube or continual"),
        ({"run": {"max_traps": 0}}, r"run\.max_traps"),
        ({"context": {"refine_from": "truth"}}, r"context\.refine_from: must be one of estimate, resting"),
        ({"context": {"refine_from": "resting"}}, r"context\.refine_from: resting needs estimation\.method: filter"),
    ],
)
def test_bad_context_settings_get_one_clear_error(extra, message):
    from drake_push.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=message):
        scenario_from_dict({**WALL_PEG, **extra}, source="bad.yaml")


def test_the_trial_world_steps_at_its_own_time_step():
    from drake_push.sim.trials import TrialWorld

    fine = scenario_from_dict({**WALL_PEG, "physics": {"plant": {"time_step": 0.002}},
                               "context": {"trial_time_step": 0.008}})  # fmt: skip
    world = TrialWorld(fine, samples=1)
    assert world.scenario.physics.time_step == 0.008
    assert world.world.plant.time_step() == 0.008
    assert fine.physics.time_step == 0.002  # the episode's, untouched


# --- Rules refined by the pushes they choose (context.refine) --------------------


def refining_system(library):
    system = SwitchingController(
        {"learned": FREE}, "learned", 3, period=0.01, context_controller=controller(),
        learner=CountingLearner(), library=library, refine=True,
    )  # fmt: skip
    return system


def pushed(rule: str, row: int, scale: float, start, blocked: bool = False) -> ExecutorState:
    """The executor as the controller sees it when the push is over (still
    busy until its next update)."""
    record = PushRecord(
        time=0.0, action=Action(0.0, 0.0, 0.01, 0.0), controller="context", context=5,
        pose_estimate=tuple(start), direction_error=0.0, contact_point=(0.0, 0.0),
        direction=(1.0, 0.0), blocked=blocked, rule=rule, row=row, scale=scale,
    )  # fmt: skip
    return ExecutorState(((1.0, 0.0, 0.0, 0.0),), 0, True, (record,))


def test_a_push_refines_the_rule_that_chose_it_by_what_the_estimate_saw():
    key = ContextKey(SIGNATURE, "orthogonal", 5)
    rule = ContextRule(key, FREE.table, tuple(POSE))
    system = refining_system(RuleLibrary((rule,)))
    start = np.array([0.20, 0.12, 0.5])
    moved = np.array([0.008, 0.002, 0.04])  # in the part frame at the start
    c, s = np.cos(start[2]), np.sin(start[2])
    end = start + [c * moved[0] - s * moved[1], s * moved[0] + c * moved[1], moved[2]]
    end[2] += 2 * np.pi  # the estimate's angle may come a turn away
    library, log = system.refined(RuleLibrary((rule,)), LearningLog(), pushed("5", 3, 0.5, start), end,
                                  time=2.5)  # fmt: skip
    refined = library.find_control(key)
    assert refined.refinements[3] == 1 and refined.refined_pushes == 1
    samples = FREE.table.samples.shape[1]
    expected = rule.table.mean[3] + (moved / 0.5 - rule.table.mean[3]) / (samples + 1)
    np.testing.assert_allclose(refined.table.mean[3], expected, atol=1e-12)
    error = prediction_error(rule, 3, moved, 0.5, rotation_weight=FREE.rotation_weight)
    assert log.judged == 1 and log.refinements == ((0, "5", 3, pytest.approx(error)),)
    # For judging it against the true move: when it started and was judged,
    # and the move its row predicted before the refinement (half a push).
    ((started, judged, *predicted),) = log.checks
    assert (started, judged) == (0.0, 2.5)
    np.testing.assert_allclose(predicted, 0.5 * rule.table.mean[3], atol=1e-15)
    # The same push is not used twice.
    again, log_again = system.refined(library, log, pushed("5", 3, 0.5, start), end)
    assert again is library and log_again is log


def test_from_rests_a_push_is_judged_by_the_mean_readings_about_it_once_the_next_starts():
    """``refine_from="resting"``: push 0 refines its row by the move of the
    mean reading from the rest before it to the rest after it, in the part
    frame at the first, once push 1 has started pressing (that rest is then
    over); the estimate plays no part."""
    from drake_push.sim.pose_estimator import EstimatorState

    key = ContextKey(SIGNATURE, "orthogonal", 5)
    rule = ContextRule(key, FREE.table, tuple(POSE))
    library = RuleLibrary((rule,))
    system = SwitchingController(
        {"learned": FREE}, "learned", 3, period=0.01, context_controller=controller(),
        learner=CountingLearner(), library=library, refine=True, refine_from="resting",
    )  # fmt: skip
    assert system.HasInputPort("estimator_state")

    def push(time, rule_name, row, pressing):
        return PushRecord(
            time=time, action=Action(0.0, 0.0, 0.01, 0.0), controller="context", context=5,
            pose_estimate=(9.0, 9.0, 9.0), direction_error=0.0, contact_point=(0.0, 0.0),
            direction=(1.0, 0.0), rule=rule_name, row=row, scale=1.0, pressing=pressing,
        )  # fmt: skip

    before, after = np.array([0.20, 0.12, 0.5]), np.array([0.2084, 0.1230, 0.54])
    rests = EstimatorState(resting=(
        (*(3 * before), 3), (*(5 * after), 5),
    ))  # fmt: skip
    first = push(0.0, "5", 3, (0.1, 0.8))
    far = np.array([5.0, 5.0, 0.0])  # the estimate: not what judges
    # Push 0 over, push 1 not yet commanded: its rest after may go on.
    one = ExecutorState(((1.0, 0.0, 0.0, 0.0),), 1, False, (first,))
    same, log = system.refined(library, LearningLog(), one, far, 0.9, rests)
    assert same is library and log.judged == 0
    # Push 1 commanded and over: push 0 is judged now.
    two = ExecutorState(((1.0, 0.0, 0.0, 0.0),), 2, False, (first, push(0.85, "", -1, (0.9, 1.6))))
    refined, log = system.refined(library, log, two, far, 1.7, rests)
    assert log.judged == 1 and [entry[0] for entry in log.refinements] == [0]
    moved = displacement_in_frame(before, after)
    samples = FREE.table.samples.shape[1]
    expected = rule.table.mean[3] + (moved - rule.table.mean[3]) / (samples + 1)
    np.testing.assert_allclose(refined.find_control(key).table.mean[3], expected, atol=1e-12)
    ((started, judged, *_),) = log.checks
    assert (started, judged) == (0.0, 0.9)  # from the push's choice to the next one's pressing
    # A rest without a reading judges nothing.
    empty = EstimatorState(resting=((*(3 * before), 3), (0.0, 0.0, 0.0, 0)))
    same, log = system.refined(library, LearningLog(), two, far, 1.7, empty)
    assert same is library and log.judged == 1 and log.refinements == ()


@pytest.mark.parametrize(
    "rule, row, blocked",
    [("5", 3, True), ("5", -1, False), ("", 3, False), ("9", 3, False)],
    ids=["blocked", "free-space table", "no rule", "rule not in the library"],
)
def test_a_push_that_tells_nothing_of_a_rule_refines_nothing(rule, row, blocked):
    key = ContextKey(SIGNATURE, "orthogonal", 5)
    library = RuleLibrary((ContextRule(key, FREE.table, tuple(POSE)),))
    system = refining_system(library)
    start = np.array([0.20, 0.12, 0.0])
    out, log = system.refined(library, LearningLog(), pushed(rule, row, 1.0, start, blocked),
                              start + [0.01, 0.0, 0.0])  # fmt: skip
    assert out is library and log.judged == 1 and log.refinements == ()


def test_the_command_carries_the_row_its_prediction_and_scale():
    key = ContextKey(SIGNATURE, "orthogonal", 5)
    rule = ContextRule(key, FREE.table, tuple(POSE))
    system = refining_system(RuleLibrary((rule,)))
    context = system.CreateDefaultContext()
    system.estimated_pose_input.FixValue(context, POSE)
    system.segment_input.FixValue(context, SEGMENT)
    system.context_input.FixValue(context, np.array([1, 0, 1, 0, 0, 0], float))
    system.executor_state_input.FixValue(context, idle())
    command = system.push_command_output.Eval(context)
    assert command.rule == "5" and command.row >= 0 and 0 < command.scale <= 1
    assert command.outcomes == predicted_outcomes(rule.table, command.row, command.scale)
    np.testing.assert_allclose(command.action.vector,
                               rule.table.actions.vectors[command.row] * command.scale)  # fmt: skip
    # In the free context the free-space table chooses: nothing to refine.
    system.context_input.FixValue(context, np.zeros(6))
    free = system.push_command_output.Eval(context)
    assert free.row == -1 and free.outcomes
