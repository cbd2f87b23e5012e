"""Paths drawn on the map, like the paper's Fig. 8, 11-13: start, paths, collisions, in metres."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from vpcli.sim.loop import StepRecord
from vpcli.sim.maps import EnvMap, Pose

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FIRST_COLOUR = "#1f4e9c"
OTHER_COLOURS = ("#2e9142", "#8e44ad", "#d4a017", "#17a2b8", "#a0522d")
START_COLOUR = "#ff9800"
COLLISION_COLOUR = "#d32f2f"
OBSTACLE_GREY = "#5a5a5a"


def _scale_bar_m(width_m: float) -> float:
    """Return a round scale-bar length: the longest of 1, 2, 5 x 10^k within a quarter width."""
    lengths = [m * 10.0**k for k in range(-2, 4) for m in (1.0, 2.0, 5.0)]
    return max((x for x in lengths if x <= width_m / 4), default=lengths[0])


def _start_triangle(start: Pose, size_m: float) -> list[tuple[float, float]]:
    """Return the corners of the start triangle, pointing along the heading."""
    corners = []
    for angle, scale in ((0.0, 1.4), (2.5, 1.0), (-2.5, 1.0)):
        a = start.heading_rad + angle
        corners.append(
            (start.x_m + scale * size_m * math.cos(a), start.y_m + scale * size_m * math.sin(a))
        )
    return corners


def path_figure(
    env: EnvMap,
    paths: Sequence[Sequence[StepRecord]],
    *,
    start: Pose | None = None,
    radius_m: float = 0.0,
) -> Figure:
    """Return the figure: the map in metres, each path (trial 0 on top), start, collisions."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    width_m, height_m = env.width_m, env.height_m
    fig = Figure(figsize=(10.5, max(3.5, 8.4 * height_m / width_m)), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    ax.imshow(
        env.occupied.astype(np.uint8),
        cmap=ListedColormap(["white", OBSTACLE_GREY]),
        vmin=0,
        vmax=1,
        extent=(0.0, width_m, 0.0, height_m),
        origin="upper",
        interpolation="nearest",
    )
    ax.plot([], [], ls="none", marker="s", ms=9, color=OBSTACLE_GREY, label="obstacle")
    collisions = [recs[-1] for recs in paths if recs and recs[-1].collided]
    for i in reversed(range(len(paths))):
        recs = paths[i]
        if not recs:
            continue
        xs = [r.x_m for r in recs]
        ys = [r.y_m for r in recs]
        if i == 0:
            ax.plot(xs, ys, color=FIRST_COLOUR, lw=2.2, label="path of trial 0", zorder=4)
        else:
            label = f"paths of trials 1-{len(paths) - 1}" if i == 1 else None
            colour = OTHER_COLOURS[(i - 1) % len(OTHER_COLOURS)]
            ax.plot(xs, ys, color=colour, lw=1.0, alpha=0.8, label=label, zorder=3)
    s = start or env.start
    ax.add_patch(
        Polygon(
            _start_triangle(s, max(0.25, radius_m)),
            closed=True,
            facecolor=START_COLOUR,
            edgecolor="black",
            lw=0.8,
            zorder=5,
            label="start and heading",
        )
    )
    if collisions:
        ax.plot(
            [r.x_m for r in collisions],
            [r.y_m for r in collisions],
            ls="none",
            marker="x",
            ms=12,
            mew=2.5,
            color=COLLISION_COLOUR,
            label=f"collision ({len(collisions)})",
            zorder=6,
        )
    bar_m = _scale_bar_m(width_m)
    bar = AnchoredSizeBar(
        ax.transData,
        bar_m,
        f"{bar_m:g} m",
        loc="lower right",
        pad=0.3,
        borderpad=0.6,
        sep=3,
        frameon=True,
        size_vertical=height_m / 150,
    )
    bar.patch.set_alpha(0.85)
    bar.set_zorder(7)
    ax.add_artist(bar)
    ax.set_xlim(0.0, width_m)
    ax.set_ylim(0.0, height_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    trials = len(paths)
    hits = f"{len(collisions)} with a collision" if collisions else "no collision"
    ax.set_title(
        f"{env.name}: {trials} trial{'s' if trials != 1 else ''}, {hits} "
        f"({env.metres_per_pixel:g} m per map pixel)"
    )
    order = ["obstacle", "path of trial 0", "paths of trials", "start and heading", "collision"]
    handles, labels = ax.get_legend_handles_labels()
    ranked = sorted(
        zip(handles, labels, strict=True),
        key=lambda hl: next(i for i, o in enumerate(order) if hl[1].startswith(o)),
    )
    ax.legend(
        [h for h, _ in ranked],
        [lab for _, lab in ranked],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        frameon=False,
    )
    return fig


def figure_bgr(fig: Figure) -> npt.NDArray[np.uint8]:
    """Return a figure (:func:`path_figure`) as a BGR image, rendered with matplotlib's Agg."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # type: ignore[no-untyped-call]
    rgba = np.asarray(canvas.buffer_rgba())  # type: ignore[no-untyped-call]
    return np.ascontiguousarray(rgba[..., 2::-1], dtype=np.uint8)
