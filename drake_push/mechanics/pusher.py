"""The round pusher's geometry: where its centre stands to touch a polygon.

Kept apart from the compiled mechanics (:mod:`drake_push.mechanics.push`) so
that the Drake systems, which only place the pusher, do not import numba.
Pure numpy; imports no pydrake.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from drake_push.polygon import Polygon

#: Default pusher radius (m): a 1 cm diameter finger.
PUSHER_RADIUS = 0.005


def pusher_start(polygon: Polygon, contact_points: npt.ArrayLike, radius: float) -> np.ndarray:
    """Disc centres touching the boundary at ``contact_points`` (..., 2) from outside.

    Each point is put on its nearest edge and the centre placed ``radius``
    along that edge's outward normal.
    """
    p = np.asarray(contact_points, dtype=np.float64)
    edges = polygon.edges  # (E, 2, 2)
    a = edges[:, 0]
    d = edges[:, 1] - a
    t = np.clip(np.einsum("...ed,ed->...e", p[..., None, :] - a, d) / (d * d).sum(-1), 0, 1)
    foot = a + t[..., None] * d
    edge = np.linalg.norm(p[..., None, :] - foot, axis=-1).argmin(axis=-1)
    normal = np.stack([d[:, 1], -d[:, 0]], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    return p + radius * normal[edge]
