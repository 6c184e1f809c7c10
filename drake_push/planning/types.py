"""Small frozen values passed between the planner and the controllers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segment:
    """A straight run in C-space, from ``start`` to ``end``, each ``(x, y, theta)``.

    Angles are unwrapped along a path (consecutive configurations differ by
    the rotation actually made), so ``end[2] - start[2]`` is the rotation of
    the run and may exceed pi in magnitude only if the path really turns that far.
    """

    start: tuple[float, float, float]
    end: tuple[float, float, float]

    @property
    def delta(self) -> np.ndarray:
        """(dx, dy, dtheta) of the run in the world frame."""
        return np.subtract(self.end, self.start)

    def point(self, s: float) -> np.ndarray:
        """The configuration a fraction ``s`` in [0, 1] along the run."""
        return np.asarray(self.start) + s * self.delta

    def length(self, rotation_weight: float) -> float:
        """Translation plus ``rotation_weight`` (m/rad) times |rotation|."""
        d = self.delta
        return float(np.hypot(d[0], d[1]) + rotation_weight * abs(d[2]))

    def to_dict(self) -> dict:
        return {"start": list(self.start), "end": list(self.end)}
