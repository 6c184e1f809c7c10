"""Planar angles, with one convention: wrapped angles lie in [-pi, pi).

A path's angles are *unwrapped* (consecutive configurations differ by less
than half a turn, so a path may turn past pi), while sensed and simulated
angles may wrap. These three functions are the only place that turns one
into the other:

* :func:`wrap_angle` brings an angle into [-pi, pi);
* :func:`angle_difference` is the wrapped ``a - b``, the signed short way
  round from ``b`` to ``a``;
* :func:`align_angle` moves a pose's angle by whole turns to lie within pi
  of a reference (an unwrapped path's angle).

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Angle(s) wrapped to [-pi, pi).

    Half a turn either way maps to -pi; wrapping twice changes nothing.

    >>> float(wrap_angle(0.5)), float(wrap_angle(np.pi)), float(wrap_angle(-np.pi))
    (0.5, -3.141592653589793, -3.141592653589793)
    >>> [round(float(a), 12) for a in wrap_angle(np.array([3 * np.pi / 2, -7.0]))]
    [-1.570796326795, -0.71681469282]
    """
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def angle_difference(a: float | np.ndarray, b: float | np.ndarray) -> float | np.ndarray:
    """The signed rotation from ``b`` to ``a`` the short way round, in [-pi, pi).

    >>> round(float(angle_difference(0.1, 2 * np.pi - 0.1)), 12)
    0.2
    >>> round(float(angle_difference(-3.0, 3.0)), 12)
    0.28318530718
    """
    return wrap_angle(np.asarray(a) - np.asarray(b))


def align_angle(pose: np.ndarray, reference: float) -> np.ndarray:
    """A copy of ``pose`` ``(x, y, theta)`` with its angle moved by whole
    turns to lie within pi of ``reference``, in [reference - pi, reference + pi)
    (sensed angles wrap; a path's angles are unwrapped).

    >>> align_angle(np.array([0.1, 0.2, 0.1]), 2 * np.pi).round(12).tolist()
    [0.1, 0.2, 6.38318530718]
    """
    pose = np.array(pose, dtype=np.float64)
    # Written as it always was, (reference + mod) - pi, so that the aligned
    # angles are bit for bit those of the recorded episodes.
    pose[2] = reference + np.mod(pose[2] - reference + np.pi, 2 * np.pi) - np.pi
    return pose
