"""The plot of ``vpcli evaluate``: IoU, precision and recall of the floor over time."""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from vpcli.core.metrics import FloorScore

IOU_COLOUR = "#1f4e9c"
PRECISION_COLOUR = "#e07b00"
RECALL_COLOUR = "#2e9142"
NO_PLANE_COLOUR = "#c62828"


def iou_figure(scores: Sequence[FloorScore], *, title: str) -> Figure:
    """Return the figure: IoU (thick), precision (dashed, on top), recall, the mean IoU."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator, MultipleLocator

    t0 = scores[0].timestamp_ns
    times = [(s.timestamp_ns - t0) / 1e9 for s in scores]
    iou = [s.iou for s in scores]
    mean = sum(iou) / len(iou)
    fig = Figure(figsize=(10, 4.4), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    marker = "o" if len(scores) < 2 else None
    # IoU <= precision and IoU <= recall, and they are equal when the other is 1: IoU is
    # drawn wide underneath, precision and recall dashed and dotted on top of it.
    ax.plot(times, iou, color=IOU_COLOUR, lw=3.2, label="IoU", zorder=2, marker=marker)
    for label, values, colour, width, dashes in (
        ("precision", [s.precision for s in scores], PRECISION_COLOUR, 1.5, (5, 3)),
        ("recall", [s.recall for s in scores], RECALL_COLOUR, 2.0, (1, 2)),
    ):
        ax.plot(
            times,
            values,
            color=colour,
            lw=width,
            ls=(0, dashes),
            label=label,
            zorder=3,
            marker=marker,
        )
    ax.axhline(mean, color=IOU_COLOUR, lw=1, ls="-.", label=f"mean IoU {mean:.3f}", zorder=1)
    lost = [(t, s.iou) for t, s in zip(times, scores, strict=True) if s.no_plane]
    if lost:
        ax.plot(
            [t for t, _ in lost],
            [v for _, v in lost],
            ls="none",
            marker="x",
            ms=7,
            mew=1.5,
            color=NO_PLANE_COLOUR,
            label="no plane found",
            zorder=4,
        )
    span = max(times[-1], 1e-9)
    ax.set_xlim(0.0, span if len(times) > 1 else 1.0)
    ax.xaxis.set_major_locator(MaxNLocator(nbins=10, steps=[1, 2, 2.5, 5, 10]))
    ax.set_ylim(-0.02, 1.02)
    ax.yaxis.set_major_locator(MultipleLocator(0.2))
    ax.yaxis.set_minor_locator(MultipleLocator(0.1))
    ax.grid(True, which="major", color="#dddddd", lw=0.8)
    ax.grid(True, which="minor", color="#f0f0f0", lw=0.6)
    ax.set_axisbelow(True)
    ax.set_xlabel("time from the first scored frame (s)")
    ax.set_ylabel("score of the floor class (0 to 1)")
    ax.set_title(title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=5, frameon=False)
    return fig


def figure_png(fig: Figure) -> bytes:
    """Return a figure as PNG bytes (rendered with Agg; no pyplot, no display)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    return buffer.getvalue()
