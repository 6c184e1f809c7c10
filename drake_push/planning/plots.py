"""Pictures of the global planner: the scene, the path, the C-space.

Matplotlib only, through its object API (axes passed in, or a
:class:`matplotlib.figure.Figure` returned, never pyplot's global state), so
the same code draws in a notebook, a test or a headless CLI run:

- :func:`plot_scene`: table walls, obstacles, the part at start and goal.
- :func:`plot_path_footprints`: the part's footprints along a planned path
  and its centre-of-mass trace (as Lynch & Mason's Figure 3).
- :func:`plot_cspace_slice`: one theta slice of the grid C-space, blocked
  cells shaded, with the exact C-obstacles and the path's projection.
- :func:`plot_cspace_3d`: the exact C-obstacles stacked over theta (as the
  paper's Figure 2), with the path as a line through them.
- :func:`plan_figure`: all of these on one figure for a plan result.

Pure numpy + matplotlib; no pydrake.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence

import matplotlib.colors as mcolors
import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from matplotlib.patches import Polygon as PolygonPatch
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
from mpl_toolkits.mplot3d.axes3d import Axes3D

from drake_push.angles import wrap_angle
from drake_push.planning.cspace import CSpace, exact_cobstacle
from drake_push.planning.planner import GridPlanner, Planner, PlanResult
from drake_push.polygon import transform_points
from drake_push.scenario import Scenario

#: Colour ramp from start to goal: viridis without its pale yellow end, which
#: vanishes on white.
PATH_COLORMAP = mcolors.LinearSegmentedColormap.from_list(
    "path_ramp", colormaps["viridis"](np.linspace(0.0, 0.85, 64))
)
START_COLOR = PATH_COLORMAP(0.0)
GOAL_COLOR = PATH_COLORMAP(1.0)
OBSTACLE_COLOR = "#6b6b6b"
WALL_COLOR = "#2b2b2b"
BLOCKED_COLOR = "#c9c9c9"
COBSTACLE_EDGE_COLOR = "#b2182b"
PATH_COLOR = "#d6336c"


def interpolate_path(
    path: np.ndarray, rotation_weight: float, spacing: float | None = None, count: int | None = None
) -> np.ndarray:
    """Configurations evenly spaced along a piecewise-linear C-space path.

    Spacing is measured in the planner's metric, translation plus
    ``rotation_weight`` times rotation, so a pure turn in place still gets
    footprints.

    Args:
        path: (K, 3) configurations ``[x, y, theta]``, theta unwrapped.
        rotation_weight: m/rad.
        spacing: metric length between samples (m); the last sample is the
            path's end, so the final gap may be shorter.
        count: number of samples instead of ``spacing`` (at least 2).

    Returns:
        (M, 3) configurations, the first and last equal to the path's ends.
    """
    path = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    if len(path) < 2:
        return path.copy()
    d = np.diff(path, axis=0)
    step = np.hypot(d[:, 0], d[:, 1]) + rotation_weight * np.abs(d[:, 2])
    arc = np.concatenate([[0.0], np.cumsum(step)])
    total = arc[-1]
    if total <= 0.0:
        return path[[0, -1]]
    if count is not None:
        s = np.linspace(0.0, total, max(int(count), 2))
    else:
        spacing = total / 20 if spacing is None or spacing <= 0 else spacing
        s = np.append(np.arange(0.0, total, spacing), total)
        if len(s) > 2 and total - s[-2] < 0.25 * spacing:
            s = np.delete(s, -2)  # a sliver of a gap just doubles the goal's outline
    return np.column_stack([np.interp(s, arc, path[:, i]) for i in range(3)])


def plot_scene(ax: Axes, scenario: Scenario, show_start_goal: bool = True) -> Axes:
    """Draws the table's walls, the obstacles and the part at start and goal.

    Args:
        ax: 2-D axes to draw on; its aspect is set equal and its limits to
            the table plus a margin for the walls.
        scenario: the task.
        show_start_goal: also draw the part's footprints at start and goal.

    Returns:
        ``ax``.
    """
    xmin, ymin, xmax, ymax = scenario.bounds
    width = max(xmax - xmin, ymax - ymin)
    wall = 0.025 * width
    # The walls: a dark band just outside the table's edge.
    for x, y, w, h in (
        (xmin - wall, ymin - wall, xmax - xmin + 2 * wall, wall),
        (xmin - wall, ymax, xmax - xmin + 2 * wall, wall),
        (xmin - wall, ymin, wall, ymax - ymin),
        (xmax, ymin, wall, ymax - ymin),
    ):
        ax.add_patch(Rectangle((x, y), w, h, facecolor=WALL_COLOR, edgecolor="none", zorder=2))
    for obstacle in scenario.obstacles:
        ax.add_patch(
            PolygonPatch(
                obstacle.polygon.vertices,
                closed=True,
                facecolor=OBSTACLE_COLOR,
                edgecolor=WALL_COLOR,
                linewidth=0.8,
                zorder=2,
            )
        )
    if show_start_goal:
        for pose, color, label in (
            (scenario.start, START_COLOR, "start"),
            (scenario.goal, GOAL_COLOR, "goal"),
        ):
            ax.add_patch(
                PolygonPatch(
                    scenario.part.placed(pose),
                    closed=True,
                    facecolor=mcolors.to_rgba(color, 0.35),
                    edgecolor=color,
                    linewidth=1.8,
                    zorder=4,
                    label=label,
                )
            )
    margin = 1.5 * wall
    ax.set_xlim(xmin - margin, xmax + margin)
    ax.set_ylim(ymin - margin, ymax + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def plot_path_footprints(
    ax: Axes,
    scenario: Scenario,
    result: PlanResult,
    every: float | None = None,
    colorbar: bool = False,
) -> Axes:
    """Draws the planned path as the part's outlines along it and the trace
    of its centre of mass (the scene itself is :func:`plot_scene`'s).

    Args:
        ax: 2-D axes, usually already holding :func:`plot_scene`.
        scenario: the task that was planned.
        result: the plan; nothing is drawn for an infeasible one.
        every: metric path length between footprints, m (translation plus
            ``result.rotation_weight`` times rotation); default a twentieth
            of the path.
        colorbar: add a colour bar keyed by the fraction of the path.

    Returns:
        ``ax``.
    """
    if not result.feasible or len(result.path) == 0:
        return ax
    poses = interpolate_path(result.path, result.rotation_weight, spacing=every)
    fraction = np.linspace(0.0, 1.0, len(poses))
    outlines = [scenario.part.placed(p) for p in poses]
    ax.add_collection(
        PolyCollection(
            outlines,
            facecolors="none",
            edgecolors=PATH_COLORMAP(fraction),
            linewidths=1.0,
            zorder=3,
        )
    )
    dense = interpolate_path(result.path, result.rotation_weight, count=400)
    centroid = scenario.part.centroid
    trace = np.array([transform_points(centroid[None, :], p)[0] for p in dense])
    ax.plot(
        trace[:, 0], trace[:, 1], color="black", linewidth=1.2, zorder=5, label="centre of mass"
    )
    corners = np.array([transform_points(centroid[None, :], p)[0] for p in result.path])
    ax.plot(
        corners[:, 0],
        corners[:, 1],
        linestyle="none",
        marker="o",
        markersize=3.5,
        color="black",
        zorder=5,
        label="segment ends",
    )
    if colorbar:
        mappable = ax.figure.colorbar(
            _scalar_mappable(), ax=ax, fraction=0.03, pad=0.02, shrink=0.6, ticks=[0.0, 0.5, 1.0]
        )
        mappable.set_label("fraction of the path")
    return ax


def _scalar_mappable():
    from matplotlib.cm import ScalarMappable

    return ScalarMappable(norm=mcolors.Normalize(0.0, 1.0), cmap=PATH_COLORMAP)


def _slice_of(cspace: CSpace, theta: np.ndarray) -> np.ndarray:
    g = cspace.grid
    return np.floor((np.asarray(theta) - g.theta0) / g.dtheta + 0.5).astype(int) % g.shape[2]


def _wall_rectangle(scenario: Scenario, theta: float) -> tuple[float, float, float, float]:
    """Where the part's frame may be at ``theta`` with the part on the table:
    the walls' exact C-obstacle is everything outside this box."""
    rotated = transform_points(scenario.part.vertices, (0.0, 0.0, theta))
    xmin, ymin, xmax, ymax = scenario.bounds
    return (
        xmin - rotated[:, 0].min(),
        ymin - rotated[:, 1].min(),
        xmax - rotated[:, 0].max(),
        ymax - rotated[:, 1].max(),
    )


def plot_cspace_slice(
    ax: Axes,
    cspace: CSpace,
    k: int,
    path: np.ndarray | None = None,
    scenario: Scenario | None = None,
    rotation_weight: float = 0.05,
) -> Axes:
    """Draws theta slice ``k`` of the grid C-space.

    Blocked cells are shaded (each cell drawn over its own extent). With
    ``scenario``, the exact C-obstacles at the slice's centre angle are
    outlined on top: the shading covers them with a margin, since a cell is
    blocked unless every pose in it (the whole slice of angles, the whole
    square) is free. With ``path``, its (x, y) projection is drawn thin,
    and thick where the path's angle lies in this slice.

    Args:
        ax: 2-D axes.
        cspace: the grid C-space.
        k: slice index, ``0 <= k < cspace.grid.shape[2]``.
        path: (K, 3) configurations, theta unwrapped, or ``None``.
        scenario: the task, to outline its exact C-obstacles and walls.
        rotation_weight: m/rad, only to interpolate ``path`` evenly.

    Returns:
        ``ax``.
    """
    g = cspace.grid
    nx, ny, nk = g.shape
    k = int(k) % nk
    s = g.cell_size
    extent = (g.x0 - s / 2, g.x0 + (nx - 0.5) * s, g.y0 - s / 2, g.y0 + (ny - 0.5) * s)
    ax.imshow(
        (~cspace.free[:, :, k]).T.astype(np.uint8),
        origin="lower",
        extent=extent,
        cmap=mcolors.ListedColormap(["white", BLOCKED_COLOR]),
        vmin=0,
        vmax=1,
        interpolation="nearest",
        zorder=1,
    )
    theta = g.theta0 + wrap_angle(k * g.dtheta)
    if scenario is not None:
        pieces = [
            p for o in scenario.obstacles for p in exact_cobstacle(o.polygon, scenario.part, theta)
        ]
        ax.add_collection(
            PolyCollection(
                pieces, facecolors="none", edgecolors=COBSTACLE_EDGE_COLOR, linewidths=0.7, zorder=2
            )
        )
        x0, y0, x1, y1 = _wall_rectangle(scenario, theta)
        ax.add_patch(
            Rectangle(
                (x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor=COBSTACLE_EDGE_COLOR,
                linewidth=0.7, linestyle="--", zorder=2,
            )
        )  # fmt: skip
    if path is not None and len(path) > 0:
        dense = interpolate_path(path, rotation_weight, count=600)
        ax.plot(dense[:, 0], dense[:, 1], color=PATH_COLOR, linewidth=0.8, alpha=0.6, zorder=3)
        here = np.where(_slice_of(cspace, dense[:, 2]) == k, dense[:, 1], np.nan)
        ax.plot(dense[:, 0], here, color=PATH_COLOR, linewidth=2.6, zorder=4)
    ends = (path[0], path[-1]) if path is not None and len(path) > 0 else None
    if ends is None and scenario is not None:
        ends = (scenario.start, scenario.goal)
    if ends is not None:
        ax.plot(*ends[0][:2], marker="o", color=START_COLOR, markersize=5, zorder=5)
        ax.plot(*ends[1][:2], marker="*", color=GOAL_COLOR, markersize=10, zorder=5)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_title(
        f"θ = {round(float(np.degrees(theta)), 1) + 0.0:.1f}° (slice {k} of {nk}), "
        f"{cspace.free[:, :, k].mean():.0%} free",
        fontsize="medium",
    )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return ax


def plot_cspace_3d(
    ax3d: Axes3D,
    scenario: Scenario,
    cspace_or_planner: CSpace | GridPlanner | Planner,
    n_slices: int = 8,
    path: np.ndarray | None = None,
    rotation_weight: float | None = None,
) -> Axes3D:
    """Draws the exact C-obstacles over (x, y, theta) and the path through them.

    For ``n_slices`` of the grid's slices, evenly spread over the turn, each
    obstacle's C-obstacle at the slice's angle (``O (+) -R(theta) P`` per pair
    of convex pieces, see :func:`~drake_push.planning.cspace.exact_cobstacle`)
    is a translucent polygon at height theta; the walls' C-obstacle is the
    outside of the dashed box. Angles are wrapped into
    ``[theta_goal - pi, theta_goal + pi)``, so the path's line breaks where
    it crosses that seam.

    Args:
        ax3d: 3-D axes (``projection="3d"``).
        scenario: the task.
        cspace_or_planner: the grid (or a planner holding it), for the
            slice angles.
        n_slices: how many slices to draw.
        path: (K, 3) configurations, theta unwrapped, or ``None``.
        rotation_weight: m/rad, to interpolate ``path`` evenly; default the
            scenario's.

    Returns:
        ``ax3d``.
    """
    cspace = cspace_or_planner.cspace if hasattr(cspace_or_planner, "cspace") else cspace_or_planner
    g = cspace.grid
    nk = g.shape[2]
    indices = np.unique(np.linspace(0, nk, max(1, min(n_slices, nk)), endpoint=False).astype(int))
    thetas = np.sort(g.theta0 + wrap_angle(indices * g.dtheta))
    colors = colormaps["tab10"](np.arange(max(len(scenario.obstacles), 1)) % 10)
    faces, face_colors, boxes = [], [], []
    for theta in thetas:
        for color, obstacle in zip(colors, scenario.obstacles):
            for piece in exact_cobstacle(obstacle.polygon, scenario.part, theta):
                faces.append(np.column_stack([piece, np.full(len(piece), theta)]))
                face_colors.append(color)
        x0, y0, x1, y1 = _wall_rectangle(scenario, theta)
        box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
        boxes.append(np.column_stack([box, np.full(5, theta)]))
    if faces:
        ax3d.add_collection3d(
            Poly3DCollection(
                faces,
                facecolors=[mcolors.to_rgba(c, 0.35) for c in face_colors],
                edgecolors=[mcolors.to_rgba(c, 0.8) for c in face_colors],
                linewidths=0.4,
            )
        )
    ax3d.add_collection3d(
        Line3DCollection(boxes, colors=WALL_COLOR, linewidths=0.5, linestyles="--", alpha=0.6)
    )
    if path is not None and len(path) > 0:
        weight = scenario.rotation_weight() if rotation_weight is None else rotation_weight
        dense = interpolate_path(path, weight, count=600)
        wrapped = g.theta0 + wrap_angle(dense[:, 2] - g.theta0)
        # NaN breaks the line where the wrapped angle jumps across the seam.
        jumps = np.flatnonzero(np.abs(np.diff(wrapped)) > np.pi) + 1
        x = np.insert(dense[:, 0], jumps, np.nan)
        y = np.insert(dense[:, 1], jumps, np.nan)
        z = np.insert(wrapped, jumps, np.nan)
        ax3d.plot(x, y, z, color=PATH_COLOR, linewidth=2.2, zorder=10)
        # Its shadow on the floor, so that height (theta) and depth (y) are
        # not confused in the projection.
        floor = np.full_like(z, g.theta0 - np.pi)
        ax3d.plot(x, y, floor, color=PATH_COLOR, linewidth=1.0, alpha=0.5)
        ax3d.scatter(*dense[0, :2], wrapped[0], color=START_COLOR, s=25, depthshade=False)
        ax3d.scatter(
            *dense[-1, :2], wrapped[-1], color=GOAL_COLOR, s=60, marker="*", depthshade=False
        )
    xmin, ymin, xmax, ymax = scenario.bounds
    ax3d.set_xlim(xmin, xmax)
    ax3d.set_ylim(ymin, ymax)
    ax3d.set_zlim(g.theta0 - np.pi, g.theta0 + np.pi)
    ax3d.set_box_aspect((xmax - xmin, ymax - ymin, 0.8 * max(xmax - xmin, ymax - ymin)), zoom=1.15)
    ax3d.set_xlabel("x [m]")
    ax3d.set_ylabel("y [m]")
    ax3d.set_zlabel("θ [rad]")
    ax3d.view_init(elev=22, azim=-58)
    return ax3d


def _middle_slice(
    cspace: CSpace, path: np.ndarray, weight: float, taken: Sequence[int]
) -> tuple[int, bool]:
    """The slice the path turns furthest into from the start's and goal's
    slices, and whether the path passes through it; a quarter turn from the
    goal's when the path never leaves the start's and goal's slices."""
    nk = cspace.grid.shape[2]
    a, b = taken
    if len(path) == 0:
        if a == b:
            return (a + nk // 4) % nk, False
        # No path: half-way round from the start's slice to the goal's.
        return int((a + ((b - a + nk // 2) % nk - nk // 2) / 2) % nk), False
    dense = interpolate_path(path, weight, count=200)
    ks = _slice_of(cspace, dense[:, 2])

    def gap(k: int) -> int:
        return min(min((k - t) % nk, (t - k) % nk) for t in taken)

    best = int(max(ks, key=gap))
    if gap(best) > 0:
        return best, True
    return (b + nk // 4) % nk, False


def plan_figure(scenario: Scenario, result: PlanResult, planner: GridPlanner | Planner) -> Figure:
    """One figure for a plan: footprints, three C-space slices, the 3-D view.

    The large panel shows the scene and the part's footprints along the
    path; the slices are those of the start's angle, the goal's, and the
    angle the path turns furthest to; the 3-D panel stacks the exact
    C-obstacles over theta. The title gives the scenario, whether a path was
    found, its length and the time spent. An infeasible result gets the
    scene, the slices and the 3-D view, and "no path" in the title.

    Args:
        scenario: the task.
        result: what :func:`~drake_push.planning.planner.plan` returned.
        planner: the level that answered (``plan``'s second value).

    Returns:
        A new figure (not registered with pyplot); save it with
        ``fig.savefig(path, dpi=120)``.
    """
    cspace = planner.cspace
    g = cspace.grid
    path = result.path if result.feasible else None
    fig = Figure(figsize=(16, 9), layout="constrained")
    grid = fig.add_gridspec(2, 4, width_ratios=(2.3, 1, 1, 1), height_ratios=(1.25, 1.0))
    ax_scene = fig.add_subplot(grid[:, 0])
    ax_3d = fig.add_subplot(grid[0, 1:], projection="3d")
    ax_slices = [fig.add_subplot(grid[1, 1 + i]) for i in range(3)]

    plot_scene(ax_scene, scenario)
    plot_path_footprints(ax_scene, scenario, result, colorbar=result.feasible)
    ax_scene.set_title(scenario.description.strip() or scenario.name, fontsize="small", wrap=True)

    k_start = _slice_of(cspace, scenario.start[2])
    k_goal = _slice_of(cspace, scenario.goal[2])
    k_middle, on_path = _middle_slice(
        cspace, result.path, result.rotation_weight, (k_start, k_goal)
    )
    via = "via" if on_path else "off the path" if result.feasible else "between"
    for ax, k, label in zip(ax_slices, (k_start, k_middle, k_goal), ("start", via, "goal")):
        plot_cspace_slice(ax, cspace, k, path, scenario, result.rotation_weight)
        ax.set_title(f"{label}: {ax.get_title()}", fontsize="small")
    for ax in ax_slices[1:]:
        ax.set_ylabel("")

    plot_cspace_3d(ax_3d, scenario, cspace, path=path, rotation_weight=result.rotation_weight)
    ax_3d.set_title(
        "exact C-obstacles at every few θ slices (one colour per obstacle)", fontsize="small"
    )

    handles = [
        Patch(facecolor=mcolors.to_rgba(START_COLOR, 0.35), edgecolor=START_COLOR, label="start"),
        Patch(facecolor=mcolors.to_rgba(GOAL_COLOR, 0.35), edgecolor=GOAL_COLOR, label="goal"),
        Patch(facecolor=OBSTACLE_COLOR, edgecolor=WALL_COLOR, label="obstacle, wall"),
    ]
    if result.feasible:
        handles += [
            Line2D(
                [],
                [],
                color="black",
                marker="o",
                markersize=3.5,
                label="centre of mass, segment ends",
            ),
            Line2D([], [], color=PATH_COLOR, linewidth=2.6, label="path in the slice's θ range"),
        ]
    handles += [
        Patch(facecolor=BLOCKED_COLOR, label="blocked cell (conservative)"),
        Patch(facecolor="none", edgecolor=COBSTACLE_EDGE_COLOR, label="exact C-obstacle at θ"),
        Line2D(
            [],
            [],
            color=COBSTACLE_EDGE_COLOR,
            linestyle="--",
            linewidth=0.8,
            label="wall limit at θ",
        ),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize="small")

    grid_text = f"{g.cell_size * 1000:g} mm / {g.shape[2]}-slice grid"
    levels = (
        f", level {len(result.levels)} of {len(scenario.planner.levels)}" if result.levels else ""
    )
    timing = (
        f"C-space {result.build_cspace_s * 1000:.1f} ms + search {result.search_s * 1000:.1f} ms"
        f" ({result.expansions} cells expanded)"
    )
    if result.feasible:
        headline = (
            f"{scenario.name}: path found, length {result.length:.3f} m = "
            f"{result.translation:.3f} m + {result.rotation_weight * 1000:.1f} mm/rad × "
            f"{result.rotation:.2f} rad, {len(result.segments)} segments"
        )
        fig.suptitle(f"{headline}\n{grid_text}{levels}; {timing}", fontsize="large")
    else:
        fig.suptitle(
            f"{scenario.name}: no path\n{grid_text}{levels}; {timing}\n"
            + "\n".join(textwrap.wrap(result.message, 150)),
            fontsize="large",
        )
    return fig
