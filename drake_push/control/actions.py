"""Push actions and the forward table that predicts their outcome.

An action ``(x, y, dx, dy)`` is a push in the part frame: the pusher touches
the boundary at ``(x, y)`` and its centre travels the straight vector
``(dx, dy)`` (fixed in the world during the push; its length is the push
length ``d``). The paper's action set takes ``k`` points per edge and ``l``
directions within ``+/- theta_max`` of each edge's inward normal (k = 4,
l = 5, theta_max = 60 deg, d = 2 cm: 120 actions for the L-shape). Points the
pusher cannot reach, such as the bottom of a notch narrower than the pusher,
are left out.

The forward table runs every action through the quasi-static model
(:func:`drake_push.mechanics.push.push_displacements`) under many sampled
pressure distributions, and keeps each action's predicted displacement
``(dx, dy, dtheta)`` in the part's starting frame: all the samples, their
mean and their spread.

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from drake_push.mechanics.pusher import PUSHER_RADIUS, pusher_start
from drake_push.mechanics.supports import SupportDistribution
from drake_push.polygon import Polygon


@dataclass(frozen=True)
class Action:
    """A push in the part frame: contact ``(x, y)`` and pusher travel ``(dx, dy)``."""

    x: float
    y: float
    dx: float
    dy: float

    @property
    def point(self) -> np.ndarray:
        return np.array([self.x, self.y])

    @property
    def vector(self) -> np.ndarray:
        return np.array([self.dx, self.dy])

    def scaled(self, factor: float) -> Action:
        """The same push, ``factor`` times as long."""
        return Action(self.x, self.y, self.dx * factor, self.dy * factor)


@dataclass(frozen=True)
class ActionSet:
    """Actions as arrays.

    Attributes:
        points: ``(A, 2)`` contact points, part frame.
        vectors: ``(A, 2)`` pusher travel, part frame.
        edges: ``(A,)`` index of the edge each point is on.
        angles: ``(A,)`` angle of the push from the edge's inward normal
            (counter-clockwise positive).
    """

    points: np.ndarray
    vectors: np.ndarray
    edges: np.ndarray
    angles: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    def __getitem__(self, index: int) -> Action:
        p, v = self.points[index], self.vectors[index]
        return Action(float(p[0]), float(p[1]), float(v[0]), float(v[1]))

    @property
    def push_length(self) -> np.ndarray:
        return np.linalg.norm(self.vectors, axis=-1)

    @property
    def inward_normals(self) -> np.ndarray:
        """``(A, 2)`` inward normal of each action's edge."""
        c, s = np.cos(-self.angles), np.sin(-self.angles)
        u = self.vectors / self.push_length[:, None]
        return np.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], axis=-1)


def boundary_distance(polygon: Polygon, points: np.ndarray) -> np.ndarray:
    """Distance of points (M, 2) from the polygon's boundary, (M,)."""
    p = np.asarray(points, dtype=np.float64)
    a = polygon.edges[:, 0]
    d = polygon.edges[:, 1] - a
    t = np.clip(np.einsum("med,ed->me", p[:, None, :] - a, d) / (d * d).sum(-1), 0, 1)
    foot = a + t[..., None] * d
    return np.linalg.norm(p[:, None, :] - foot, axis=-1).min(axis=-1)


def reachable(polygon: Polygon, contact_points: np.ndarray, pusher_radius: float) -> np.ndarray:
    """Whether a disc of ``pusher_radius`` can touch each boundary point from
    outside: the disc placed against the point's edge overlaps no other part
    of the polygon (a notch narrower than the disc excludes its bottom)."""
    centres = pusher_start(polygon, contact_points, pusher_radius)
    clear = boundary_distance(polygon, centres) >= pusher_radius * (1.0 - 1e-9)
    return clear & ~polygon.contains(centres)


def generate_actions(
    polygon: Polygon,
    points_per_edge: int = 4,
    directions: int = 5,
    max_angle: float = np.radians(60.0),
    push_length: float = 0.02,
    pusher_radius: float = PUSHER_RADIUS,
) -> ActionSet:
    """The paper's action set for any polygon.

    Points sit at fractions ``(j + 1/2) / k`` along each edge (so none is a
    corner); directions are ``l`` angles evenly spread over
    ``[-max_angle, max_angle]`` about the edge's inward normal.

    Example:
        >>> from drake_push.shapes import shape
        >>> len(generate_actions(shape("L")))  # 6 edges x 4 points x 5 directions
        120
    """
    edges = polygon.edges
    fractions = (np.arange(points_per_edge) + 0.5) / points_per_edge
    angles = np.linspace(-max_angle, max_angle, directions) if directions > 1 else np.zeros(1)
    pts, vecs, edge_index, angle_list = [], [], [], []
    for e, (a, b) in enumerate(edges):
        d = b - a
        inward = np.array([-d[1], d[0]]) / np.linalg.norm(d)
        for f in fractions:
            p = a + f * d
            for ang in angles:
                c, s = np.cos(ang), np.sin(ang)
                u = np.array([c * inward[0] - s * inward[1], s * inward[0] + c * inward[1]])
                pts.append(p)
                vecs.append(push_length * u)
                edge_index.append(e)
                angle_list.append(ang)
    points = np.array(pts)
    keep = reachable(polygon, points, pusher_radius)
    return ActionSet(
        points[keep], np.array(vecs)[keep], np.array(edge_index)[keep], np.array(angle_list)[keep]
    )


@dataclass(frozen=True)
class ForwardTable:
    """Predicted outcomes of an action set under sampled pressure distributions.

    Attributes:
        actions: the pushes.
        samples: ``(A, S, 3)`` displacement ``(dx, dy, dtheta)`` of the part
            in its starting frame, for each action and distribution.
        mu_contact: pusher-part friction used.
        pusher_radius: pusher radius used.
    """

    actions: ActionSet
    samples: np.ndarray
    mu_contact: float
    pusher_radius: float

    @property
    def mean(self) -> np.ndarray:
        """``(A, 3)`` mean predicted displacement."""
        return self.samples.mean(axis=1)

    @property
    def spread(self) -> np.ndarray:
        """``(A, 3)`` standard deviation of the predicted displacement."""
        return self.samples.std(axis=1)

    def save(self, path: str | os.PathLike) -> None:
        """Writes the table to a ``.npz`` file."""
        np.savez_compressed(
            path,
            points=self.actions.points,
            vectors=self.actions.vectors,
            edges=self.actions.edges,
            angles=self.actions.angles,
            samples=self.samples,
            mu_contact=self.mu_contact,
            pusher_radius=self.pusher_radius,
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> ForwardTable:
        """Reads a table written by :meth:`save`."""
        with np.load(path) as data:
            actions = ActionSet(data["points"], data["vectors"], data["edges"], data["angles"])
            return cls(
                actions, data["samples"], float(data["mu_contact"]), float(data["pusher_radius"])
            )


def build_forward_table(
    polygon: Polygon,
    actions: ActionSet,
    supports: SupportDistribution,
    mu_contact: float = 0.3,
    pusher_radius: float = PUSHER_RADIUS,
    steps: int = 10,
) -> ForwardTable:
    """Runs every action under every distribution in one compiled pass.

    Args:
        polygon: the part.
        actions: the pushes.
        supports: ``S`` distributions (points ``(S, N, 2)``).
        mu_contact: pusher-part friction.
        pusher_radius: the disc's radius.
        steps: integration steps per push (midpoint rule).
    """
    # The compiled mechanics (numba) load only when a table is built.
    from drake_push.mechanics.push import push_displacements

    samples = push_displacements(
        polygon, supports, actions.points, actions.vectors, mu_contact, pusher_radius, steps
    )
    if samples.ndim == 2:
        samples = samples[:, None, :]
    return ForwardTable(actions, samples, float(mu_contact), float(pusher_radius))
