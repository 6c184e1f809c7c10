"""Mason's voting theorem: the sense of rotation of a pushed part.

Three rays leave the contact point: the two edges of the friction cone
``n +/- mu t`` and the pusher's velocity. Each votes counter-clockwise or
clockwise by the sign of its moment about the centre of friction, and the
part turns with the majority (Mason 1986, "Mechanics and planning of
manipulator pushing operations"). The rule depends on the pressure
distribution only through the centre of friction, so pass the centre of
friction (the centre of mass for balanced loads).

This module is pure numpy; it imports no pydrake.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: Sense of rotation: counter-clockwise.
CCW = 1
#: Sense of rotation: clockwise.
CW = -1
#: The votes do not settle the sense (a ray through the centre of friction
#: and the other two split).
UNDETERMINED = 0


def rotation_sense(
    contact_point: npt.ArrayLike,
    contact_normal: npt.ArrayLike,
    pusher_velocity: npt.ArrayLike,
    mu_contact: npt.ArrayLike,
    centre_of_friction: npt.ArrayLike = (0.0, 0.0),
    tolerance: float = 1e-12,
) -> np.ndarray:
    """The sense of rotation by Mason's rule, broadcast over leading dimensions.

    Args:
        contact_point: ``(..., 2)`` contact point, part frame.
        contact_normal: ``(..., 2)`` normal pointing into the part.
        pusher_velocity: ``(..., 2)`` pusher velocity.
        mu_contact: ``(...)`` pusher-part friction coefficient.
        centre_of_friction: ``(..., 2)``.
        tolerance: a ray whose moment arm is below this (relative to the
            distance of the contact from the centre of friction) abstains.

    Returns:
        ``(...)`` int: :data:`CCW` (+1), :data:`CW` (-1) or
        :data:`UNDETERMINED` (0). It is determined when at least two votes
        agree; a split or abstentions (rays through the centre of friction)
        leave it undetermined, as does a separating push (``n . v <= 0``).

    Example:
        >>> int(rotation_sense([0.02, -0.05], [0, 1], [0, 1], 0.3))  # right of centre, pushed up
        1
    """
    p = np.asarray(contact_point, dtype=np.float64)
    n = np.asarray(contact_normal, dtype=np.float64)
    v = np.asarray(pusher_velocity, dtype=np.float64)
    mu = np.asarray(mu_contact, dtype=np.float64)
    r = p - np.asarray(centre_of_friction, dtype=np.float64)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    t = np.stack([-n[..., 1], n[..., 0]], axis=-1)
    scale = np.linalg.norm(r, axis=-1)

    def vote(direction: np.ndarray) -> np.ndarray:
        u = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
        moment = r[..., 0] * u[..., 1] - r[..., 1] * u[..., 0]
        return np.where(np.abs(moment) <= tolerance * scale, 0, np.sign(moment)).astype(int)

    mu_e = np.minimum(mu, 1e12)[..., None]
    votes = np.stack([vote(n + mu_e * t), vote(n - mu_e * t), vote(v)], axis=-1)
    ccw = (votes > 0).sum(axis=-1)
    cw = (votes < 0).sum(axis=-1)
    separating = (n * v).sum(axis=-1) <= 0
    sense = np.where(ccw >= 2, CCW, np.where(cw >= 2, CW, UNDETERMINED))
    return np.where(separating, UNDETERMINED, sense).astype(int)
