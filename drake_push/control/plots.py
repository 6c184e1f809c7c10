"""Pictures of rollouts (execution trails, as the paper's Figure 5) and of
forward tables. matplotlib is imported by the caller's axes only."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from drake_push.control.actions import ForwardTable
from drake_push.control.rollout import Rollout
from drake_push.polygon import Polygon

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def _outline(ax: Axes, polygon: Polygon, pose: np.ndarray, **style) -> None:
    v = polygon.placed(pose)
    v = np.vstack([v, v[:1]])
    ax.plot(v[:, 0], v[:, 1], **style)


def plot_rollout(
    ax: Axes,
    polygon: Polygon,
    run: Rollout,
    every: int = 3,
    color: str = "tab:blue",
    label: str | None = None,
) -> None:
    """Draws a run: the part's outline every ``every`` pushes, the path of its
    centre of mass, the start (solid) and the goal (dashed black)."""
    for k in range(0, len(run.poses), every):
        _outline(ax, polygon, run.poses[k], color=color, alpha=0.25, linewidth=0.8)
    ax.plot(run.poses[:, 0], run.poses[:, 1], color=color, linewidth=1.5, label=label)
    _outline(ax, polygon, run.poses[0], color=color, linewidth=2.0)
    _outline(ax, polygon, run.poses[-1], color=color, linewidth=2.0)
    _outline(ax, polygon, run.goal, color="black", linestyle="--", linewidth=1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_forward_table(ax: Axes, polygon: Polygon, table: ForwardTable, scale: float = 1.0) -> None:
    """Draws the part, each action's push (grey arrow at its contact) and its
    mean predicted displacement of the centre of mass (coloured by the mean
    rotation, red counter-clockwise, blue clockwise)."""
    _outline(ax, polygon, np.zeros(3), color="black", linewidth=1.5)
    a = table.actions
    ax.quiver(*a.points.T, *a.vectors.T, angles="xy", scale_units="xy", scale=1 / scale,
              color="0.6", width=0.003, pivot="tip")  # fmt: skip
    mean = table.mean
    rotation = mean[:, 2]
    limit = max(float(np.abs(rotation).max()), 1e-9)
    ax.quiver(np.zeros(len(mean)), np.zeros(len(mean)), mean[:, 0], mean[:, 1], rotation,
              cmap="coolwarm", clim=(-limit, limit), angles="xy", scale_units="xy",
              scale=1 / scale, width=0.004)  # fmt: skip
    margin = 1.2 * float(a.push_length.max()) * scale
    lo, hi = polygon.vertices.min(axis=0) - margin, polygon.vertices.max(axis=0) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
