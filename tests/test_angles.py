"""One angle convention: wrapped angles lie in [-pi, pi)."""

from __future__ import annotations

import numpy as np
import pytest

from drake_push.angles import align_angle, angle_difference, wrap_angle

pytestmark = pytest.mark.quick  # the first check (pytest -m quick): every layer in under 2 minutes

ANGLES = np.concatenate(
    [
        np.random.default_rng(0).uniform(-20.0, 20.0, 2000),
        np.pi * np.arange(-6, 7),  # every multiple of half a turn: the seam
        [0.0, -0.0, 1e-300, -1e-300],
    ]
)


def test_wrap_angle_lies_in_the_half_open_range():
    wrapped = wrap_angle(ANGLES)
    assert wrapped.min() >= -np.pi
    assert wrapped.max() < np.pi


def test_half_a_turn_wraps_to_minus_pi():
    assert wrap_angle(np.pi) == -np.pi
    assert wrap_angle(-np.pi) == -np.pi
    assert wrap_angle(3 * np.pi) == -np.pi


def test_wrap_angle_moves_by_whole_turns_and_is_idempotent():
    wrapped = wrap_angle(ANGLES)
    turns = (ANGLES - wrapped) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
    np.testing.assert_array_equal(wrap_angle(wrapped), wrapped)


def test_wrap_angle_leaves_angles_inside_the_range_unchanged():
    inside = ANGLES[(ANGLES >= -np.pi) & (ANGLES < np.pi)]
    np.testing.assert_allclose(wrap_angle(inside), inside, atol=1e-15)


def test_angle_difference_is_the_short_way_round():
    a, b = ANGLES[:1000], ANGLES[1000:2000]
    d = angle_difference(a, b)
    assert d.min() >= -np.pi and d.max() < np.pi
    np.testing.assert_allclose(np.cos(d), np.cos(a - b), atol=1e-12)
    np.testing.assert_allclose(np.sin(d), np.sin(a - b), atol=1e-12)
    assert angle_difference(0.1, 2 * np.pi - 0.1) == pytest.approx(0.2, abs=1e-12)
    assert angle_difference(2 * np.pi - 0.1, 0.1) == pytest.approx(-0.2, abs=1e-12)


@pytest.mark.parametrize("reference", [0.0, 0.5, -3.0, np.pi, 7.5, -40.0])
def test_align_angle_lies_within_half_a_turn_of_the_reference(reference):
    for theta in ANGLES[:200]:
        pose = np.array([0.1, -0.2, theta])
        aligned = align_angle(pose, reference)
        assert reference - np.pi - 1e-12 <= aligned[2] < reference + np.pi + 1e-12
        turns = (aligned[2] - theta) / (2 * np.pi)
        assert turns == pytest.approx(round(turns), abs=1e-9)
        np.testing.assert_array_equal(aligned[:2], pose[:2])


def test_align_angle_copies_and_accepts_sequences():
    pose = np.array([0.0, 0.0, 7.0])
    aligned = align_angle(pose, 0.5)
    assert pose[2] == 7.0  # the caller's pose is not changed
    np.testing.assert_allclose(aligned, [0.0, 0.0, 7.0 - 2 * np.pi])
    np.testing.assert_allclose(align_angle([1, 2, -7.0], 0.0), [1.0, 2.0, -7.0 + 2 * np.pi])


def test_the_historical_formulas_agree_bit_for_bit_inside_a_turn():
    """The episodes were recorded with ``pi - mod(pi - a, 2 pi)`` where the
    rollout wrapped (a difference of two nearby angles): inside (-pi, pi)
    the one convention gives the same bits."""
    inside = ANGLES[(ANGLES > -np.pi) & (ANGLES < np.pi)]
    old = np.pi - np.mod(np.pi - inside, 2 * np.pi)
    np.testing.assert_array_equal(wrap_angle(inside), old)
