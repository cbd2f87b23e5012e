"""The pictures: evaluate's IoU plot, the simulator's path.png and the benchmark charts."""

from __future__ import annotations

import math
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

from tests.conftest import ROOT, load_script
from vpcli.commands.iou_plot import figure_png, iou_figure
from vpcli.core.metrics import FloorScore
from vpcli.sim.loop import StepRecord
from vpcli.sim.maps import Pose, load_map
from vpcli.sim.plot import figure_bgr, path_figure


def scores(n: int = 120, span_s: float = 11.9, *, lost: tuple[int, ...] = ()) -> list[FloorScore]:
    """Scores whose precision equals the IoU (recall 1) on the first half of the frames."""
    out = []
    for i in range(n):
        iou = 0.8 + 0.1 * math.sin(i / 9)
        precision = iou if i < n // 2 else min(1.0, iou + 0.05)
        recall = 1.0 if i < n // 2 else 0.95
        out.append(
            FloorScore(
                frame_index=i,
                timestamp_ns=1_700_000_000_000_000_000 + round(i * span_s / (n - 1) * 1e9),
                iou=iou,
                precision=precision,
                recall=recall,
                plane_fraction=0.5,
                truth_fraction=0.5,
                no_plane=i in lost,
            )
        )
    return out


def line(ax: Axes, label: str) -> Line2D:
    """Return the line of the axes with this legend label (prefix)."""
    found = [ln for ln in ax.get_lines() if str(ln.get_label()).startswith(label)]
    assert len(found) == 1, [ln.get_label() for ln in ax.get_lines()]
    return found[0]


def ydata(ln: Line2D) -> np.ndarray:
    """Return a line's y values as an array."""
    return np.asarray(ln.get_ydata(), dtype=float)


def legend_texts(ax: Axes) -> list[str]:
    """Return the texts of the axes' legend."""
    legend = ax.get_legend()
    assert legend is not None
    return [t.get_text() for t in legend.get_texts()]


# --- evaluate's IoU plot ----------------------------------------------------------------------


def test_precision_stays_visible_where_it_equals_the_iou() -> None:
    ax = iou_figure(scores(), title="t").axes[0]
    iou, precision = line(ax, "IoU"), line(ax, "precision")
    assert np.allclose(ydata(iou)[:60], ydata(precision)[:60])
    # drawn on top, narrower and dashed, in another colour: the IoU shows around the dashes
    assert precision.get_zorder() > iou.get_zorder()
    assert iou.get_linewidth() >= 2 * precision.get_linewidth()
    assert precision.get_linestyle() not in ("-", "solid")
    assert precision.get_color() != iou.get_color()


def test_the_mean_line_is_labelled_with_its_value() -> None:
    s = scores()
    ax = iou_figure(s, title="t").axes[0]
    mean = line(ax, "mean IoU")
    expected = sum(x.iou for x in s) / len(s)
    assert mean.get_label() == f"mean IoU {expected:.3f}"
    assert np.allclose(mean.get_ydata(), expected)
    assert f"mean IoU {expected:.3f}" in legend_texts(ax)


@pytest.mark.parametrize("span_s", [11.9, 3.7, 48.0, 0.9])
def test_the_ticks_fall_on_round_values(span_s: float) -> None:
    fig = iou_figure(scores(span_s=span_s), title="t")
    figure_png(fig)  # lay out and draw, as the command does
    ax = fig.axes[0]
    lo, hi = ax.get_xlim()
    ticks = [t for t in ax.get_xticks() if lo - 1e-9 <= t <= hi + 1e-9]
    assert len(ticks) >= 4
    step = ticks[1] - ticks[0]
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 2.5, 5, 10)) < 1e-9, ticks
    assert all(abs(t / step - round(t / step)) < 1e-9 for t in ticks), ticks
    yticks = [t for t in ax.get_yticks() if -1e-9 <= t <= 1 + 1e-9]
    assert np.allclose(yticks, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])


def test_axes_have_units_and_frames_without_a_plane_are_marked() -> None:
    ax = iou_figure(scores(lost=(5, 6, 40)), title="run: mean IoU").axes[0]
    assert ax.get_xlabel() == "time from the first scored frame (s)"
    assert "0 to 1" in ax.get_ylabel()
    assert ax.get_title() == "run: mean IoU"
    lost = line(ax, "no plane found")
    assert len(ydata(lost)) == 3 and lost.get_linestyle() == "None"


def test_one_scored_frame_still_plots() -> None:
    png = figure_png(iou_figure(scores(n=2)[:1], title="one"))
    assert png.startswith(b"\x89PNG")


# --- the simulator's path.png -----------------------------------------------------------------


def record(step: int, x: float, y: float, *, collided: bool = False) -> StepRecord:
    return StepRecord(step, step * 0.1, x, y, 0.0, 0.05, 0.0, 0.0, 1.0, collided, "ok")


@pytest.fixture(scope="module")
def room() -> object:
    return load_map(ROOT / "sample_data" / "maps" / "room.png")


def test_path_figure_is_in_metres_with_a_scale_a_title_and_a_legend(room: object) -> None:
    paths = [
        [record(i, 1.2 + 0.1 * i, 1.2) for i in range(30)],
        [record(i, 1.2, 1.2 + 0.1 * i) for i in range(20)] + [record(20, 1.2, 3.2, collided=True)],
        [record(i, 1.3, 1.2 + 0.05 * i) for i in range(10)],
    ]
    fig = path_figure(room, paths, start=Pose(1.2, 1.2, 0.0), radius_m=0.2)  # type: ignore[arg-type]
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")
    assert ax.get_xlim() == (0.0, room.width_m) and ax.get_ylim() == (0.0, room.height_m)  # type: ignore[attr-defined]
    assert ax.get_title() == "room: 3 trials, 1 with a collision (0.05 m per map pixel)"
    bars = [a for a in ax.artists if isinstance(a, AnchoredSizeBar)]
    assert len(bars) == 1
    labels = legend_texts(ax)
    assert labels == [
        "obstacle",
        "path of trial 0",
        "paths of trials 1-2",
        "start and heading",
        "collision (1)",
    ]
    hit = line(ax, "collision")
    assert (list(np.asarray(hit.get_xdata())), list(ydata(hit))) == ([1.2], [3.2])
    first = line(ax, "path of trial 0")
    assert first.get_zorder() > line(ax, "paths of trials").get_zorder()


def test_path_figure_renders_as_a_colour_image(room: object) -> None:
    fig = path_figure(room, [[record(i, 1.2 + 0.1 * i, 1.2) for i in range(30)]])  # type: ignore[arg-type]
    image = figure_bgr(fig)
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert image.shape[1] == 1050
    # the path's blue (BGR 0x9c, 0x4e, 0x1f) is in the picture
    blue = np.all(np.abs(image.astype(int) - (0x9C, 0x4E, 0x1F)) < 30, axis=2)
    assert blue.sum() > 100


# --- the benchmark charts ---------------------------------------------------------------------


def load(name: str) -> ModuleType:
    return load_script(ROOT / "benchmarks" / f"{name}.py", f"bench_{name}")


def test_quality_chart_has_labelled_axes_and_a_legend_entry_per_setting() -> None:
    quality = load("quality")
    points = [
        ("defaults", 0.94, 0.89, 330.0),
        ("paper", 0.33, 0.17, 98.0),
        ("lk", 0.87, 0.78, 273.0),
    ]
    ax = quality.draw_chart(points).axes[0]
    assert ax.get_xscale() == "log"
    assert "frames per second" in ax.get_xlabel()
    assert "IoU" in ax.get_ylabel()
    labels = legend_texts(ax)
    assert labels[:3] == ["1  defaults", "2  paper", "3  lk"]
    # the target lines of issue 9 (mean IoU 0.92, worst scene 0.85), drawn and labelled
    assert any("0.92" in lab for lab in labels) and any("0.85" in lab for lab in labels)
    levels = sorted(round(float(line.get_ydata()[0]), 2) for line in ax.lines[-2:])
    assert levels == [0.85, 0.92]


def test_speed_chart_is_redrawn_from_its_report(tmp_path: Path) -> None:
    speed = load("speed")
    report = "\n".join(
        [
            "| configuration | frames/s (median) | ms/frame | of decode+flow | runs (frames/s) |",
            "|---|---:|---:|---:|---|",
            "| 1. decode only (PyAV, gray) | 905.7 | 1.10 | 5.62 | 1099, 906, 826 |",
            "| 2. decode + default flow (DIS medium) | 161.1 | 6.21 | 1.00 | 191, 161, 157 |",
            "| 3. vpcli analyze, CSV + MCAP (-q --no-rrd) | 120.0 | 8.34 | 0.74 | 129, 120, 120 |",
            "| 5. baseline: Farneback, affine RANSAC | 9.4 | 106 | 0.06 | 10, 9, 9 |",
            "",
        ]
    )
    rows = speed.rows_from_report(report)
    assert [r.key for r in rows] == ["decode", "flow", "analyze", "baseline"]
    assert rows[1].median == 161.0
    (tmp_path / "benchmarks-speed.md").write_text(report)
    assert speed.main(["--chart-only", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "benchmarks-speed.png").read_bytes().startswith(b"\x89PNG")
