"""``vpcli evaluate``: the dominant plane of an analysis scored against ground-truth masks.

The matching and scoring are in vpcli.evaluation; this module reads the options and
writes the per-frame CSV, the plot and the report. See docs/evaluate.md.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from vpcli.commands.common import command_errors
from vpcli.commands.export import resolve_mcap, run_inputs
from vpcli.csv_text import CsvTable, fixed
from vpcli.errors import OutputError, UsageError
from vpcli.files import refuse_overwriting_inputs, write_text_atomic
from vpcli.run_folder import MASKS_NAME

if TYPE_CHECKING:
    from vpcli.core.metrics import FloorScore

# numpy, OpenCV and matplotlib are imported where they are used, so that `vpcli --help`
# starts fast (docs/benchmarks-startup.md).

CSV_NAME = "evaluation.csv"
PLOT_NAME = "iou.png"
_SCORES = ("iou", "precision", "recall", "plane_fraction", "truth_fraction")
CSV_TABLE = CsvTable.of(
    ("frame", "timestamp_ns", *_SCORES, "status"), dict.fromkeys(_SCORES, fixed(6))
)
"""evaluation.csv: one row per scored frame, scores with 6 decimals."""


def evaluation_csv(scores: Sequence[FloorScore]) -> str:
    """Return the per-frame scores as CSV text."""
    return CSV_TABLE.text(
        (
            s.frame_index,
            s.timestamp_ns,
            s.iou,
            s.precision,
            s.recall,
            s.plane_fraction,
            s.truth_fraction,
            "no_plane" if s.no_plane else "ok",
        )
        for s in scores
    )


def _write_png(path: Path, scores: Sequence[FloorScore], *, title: str) -> None:
    """Draw the IoU plot and write it as a PNG (rendered first, then one write)."""
    from vpcli.commands.iou_plot import figure_png, iou_figure

    data = figure_png(iou_figure(scores, title=title))
    try:
        path.write_bytes(data)
    except OSError as exc:
        raise OutputError.cannot_write(path, exc) from None


def _default_truth(analysis: Path, mcap: Path) -> Path:
    """Return ``masks/`` beside the analysis (a simulator run folder), or raise."""
    folder = analysis if analysis.is_dir() else mcap.parent
    candidate = folder / MASKS_NAME
    if candidate.is_dir():
        return candidate
    raise UsageError("give the ground-truth masks with --truth FOLDER")


@command_errors
def evaluate(
    analysis: Annotated[
        Path,
        typer.Argument(
            metavar="ANALYSIS",
            help="An analysis MCAP written by vpcli analyze --layers, or its run folder.",
            show_default=False,
        ),
    ],
    truth: Annotated[
        Path | None,
        typer.Option(
            "--truth",
            "-t",
            help="Folder of ground-truth PNG masks (nonzero = floor), with or without index.csv.",
            show_default="masks/ in the run folder",
            metavar="DIR",
        ),
    ] = None,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the report as JSON on stdout.")
    ] = False,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="PNG plot of IoU over time.",
            show_default="<run folder>/iou.png",
            metavar="FILE",
        ),
    ] = None,
    csv_path: Annotated[
        Path | None,
        typer.Option(
            "--csv",
            help="Per-frame scores.",
            show_default="<run folder>/evaluation.csv",
            metavar="FILE",
        ),
    ] = None,
) -> None:
    """Score the dominant plane of an analysis against ground-truth floor masks."""
    from vpcli.evaluation import evaluate_analysis, indexed_masks

    mcap = resolve_mcap(analysis)
    truth_dir = truth if truth is not None else _default_truth(analysis, mcap)
    folder = mcap.parent
    csv_out = csv_path or folder / CSV_NAME
    plot_out = plot or folder / PLOT_NAME
    refuse_overwriting_inputs(
        [("--csv", csv_out), ("--plot", plot_out)],
        [*run_inputs(mcap), *indexed_masks(truth_dir)],
        folders=[truth_dir],
    )
    scores, report = evaluate_analysis(mcap, truth_dir)
    write_text_atomic(csv_out, evaluation_csv(scores))
    s = report["summary"]
    title = f"{mcap.parent.name}: mean IoU {s['mean_iou']:.3f}, median {s['median_iou']:.3f}"
    _write_png(plot_out, scores, title=title)
    report["csv"] = str(csv_out)
    report["plot"] = str(plot_out)
    if json_output:
        sys.stdout.write(json.dumps(report, indent=2, sort_keys=True) + "\n")
        return
    worst = s["worst_frame"]
    lines = [
        f"frames scored     {report['matched']} of {report['plane_frames']} planes "
        f"({report['planes_without_truth']} without truth, "
        f"{report['truth_without_plane']} masks unused; match: {report['match_rule']})",
        f"IoU               mean {s['mean_iou']:.3f}  median {s['median_iou']:.3f}  "
        f"worst {worst['iou']:.3f} (frame {worst['frame_index']}, "
        f"{worst['timestamp_ns'] / 1e9:.3f} s)",
        f"precision, recall {s['mean_precision']:.3f}, {s['mean_recall']:.3f} (means)",
        f"frames w/o plane  {s['frames_without_plane']}",
        f"per frame         {csv_out}",
        f"plot              {plot_out}",
        *(f"warning           {w}" for w in report["warnings"]),
    ]
    typer.echo("\n".join(lines))
