"""``vpcli analyze``: the whole visual-potential pipeline over a video, image folder or log."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from vpcli.analysis import OutputOptions, Progress, analyze_into, open_run
from vpcli.commands.common import (
    OUTPUTS_PANEL,
    ForceOption,
    QuietOption,
    RrdOption,
    command_errors,
    recorded_command,
)
from vpcli.commands.table_options import SET_HELP, add_table_options, flag_overrides
from vpcli.config import (
    SECTIONS,
    FrameSelection,
    PipelineParams,
    load_params,
    params_with_assignments,
)
from vpcli.errors import UsageError
from vpcli.run_folder import RunFolder

if TYPE_CHECKING:
    from vpcli.run import RunSummary
    from vpcli.sources import SourceOptions
    from vpcli.sources.calibration import Calibration

# The pipeline, sources and sinks (numpy, OpenCV, PyAV, rerun) are imported when the command
# runs, so that `vpcli --help` and `--version` start fast (docs/benchmarks-startup.md).


class TimeChoice(str, Enum):
    """Time bases of MCAP logs."""

    log = "log"
    header = "header"


PIPE = "Pipeline (over --config and --set)"
SEL = "Frame selection"
SELECTION: tuple[tuple[str, type], ...] = (("selection", FrameSelection),)
"""The frame selection's options, from its table."""
OUT = OUTPUTS_PANEL
INP = "Input"


def build_params(
    config: Path | None, assignments: list[str], flags: Mapping[str, Any]
) -> PipelineParams:
    """Defaults, then the config file, then ``--set``, then the named flags; validated."""
    params = params_with_assignments(load_params(config), assignments)
    return params.with_overrides(flags).validate()


def output_options(values: Mapping[str, Any]) -> OutputOptions:
    """What the MCAP and the recording hold beyond the series, from analyze's option values."""
    v = values
    return OutputOptions(
        images=v["images"],
        image_scale=v["image_scale"],
        ros2=v["ros2"],
        rrd_images_every=v["rrd_images_every"],
    ).validate()


def run_settings(
    values: Mapping[str, Any],
) -> tuple[PipelineParams, FrameSelection, SourceOptions, Calibration | None]:
    """Parameters, frame selection, source options and intrinsics asked for, from options.

    ``values`` maps option parameter names (``config``, ``fps``, ``flow``, ...) to values;
    ``vpcli batch`` shares analyze's options through it.
    """
    from vpcli.sources import SourceOptions, check_fps
    from vpcli.sources.calibration import camera_request

    v = values
    params = build_params(v["config"], v["set_"] or [], flag_overrides(v, SECTIONS))
    given = flag_overrides(v, SELECTION)
    selection = FrameSelection(**{k.partition(".")[2]: x for k, x in given.items()}).validate()
    time_base, fps = v["time_base"], v["fps"]
    check_fps(30.0 if fps is None else fps)
    requested = camera_request(v["camera"], v["calibration"])
    options = SourceOptions(
        fps=30.0 if fps is None else fps,
        topic=v["topic"],
        time_base=time_base.value if time_base is not None else "log",
        strict=v["strict"],
        timestamps=v["timestamps"],
        limits=params.limits,
        stream=v["stream"],
        rotation=not v["ignore_rotation"],
    )
    return params, selection, options, requested


@command_errors
def analyze(
    inputs: Annotated[
        list[Path],
        typer.Argument(
            metavar="INPUT",
            help="A video file, a folder or glob of images, or one or more MCAP files "
            "(the parts of one split log).",
            show_default=False,
        ),
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="Output folder.",
            show_default="runs/<input name>",
            rich_help_panel=OUT,
            metavar="DIR",
        ),
    ] = None,
    force: ForceOption = False,
    layers: Annotated[
        bool,
        typer.Option(
            "--layers",
            help="Also write the dominant plane and the field arrows per frame to the MCAP.",
            rich_help_panel=OUT,
        ),
    ] = False,
    images: Annotated[
        bool,
        typer.Option(
            "--images",
            help="Also write the processed camera frames to the MCAP (JPEG).",
            rich_help_panel=OUT,
        ),
    ] = False,
    image_scale: Annotated[
        float,
        typer.Option(
            "--image-scale",
            help="Downscale the --images frames by this factor (0 < S <= 1).",
            rich_help_panel=OUT,
        ),
    ] = 1.0,
    ros2: Annotated[
        bool,
        typer.Option(
            "--ros2",
            help="Write the MCAP in the ROS 2 profile (CDR): TwistStamped on /vp/cmd_vel.",
            rich_help_panel=OUT,
        ),
    ] = False,
    rrd_images_every: Annotated[
        int,
        typer.Option(
            "--rrd-images-every",
            help="Log the image layers to the Rerun recording every N frames (plots: every frame).",
            rich_help_panel=OUT,
        ),
    ] = 1,
    rrd: RrdOption = True,
    quiet: QuietOption = False,
    config: Annotated[
        Path | None,
        typer.Option("--config", "-c", help="TOML file of pipeline parameters.", metavar="FILE"),
    ] = None,
    fps: Annotated[
        float | None,
        typer.Option(
            "--fps",
            help="Frame rate of an image folder (for timestamps).",
            show_default="30.0",
            rich_help_panel=INP,
        ),
    ] = None,
    timestamps: Annotated[
        Path | None,
        typer.Option(
            "--timestamps",
            help="Table of capture times of an image folder (KITTI times.txt, TUM rgb.txt, "
            "OpenBot rgbFrames.txt, or any CSV of frame and time); replaces --fps.",
            rich_help_panel=INP,
            metavar="FILE",
        ),
    ] = None,
    topic: Annotated[
        str | None,
        typer.Option(
            "--topic",
            help="Image topic of an MCAP log.",
            show_default="the only image topic",
            metavar="TOPIC",
            rich_help_panel=INP,
        ),
    ] = None,
    time_base: Annotated[
        TimeChoice | None,
        typer.Option(
            "--time",
            help="MCAP time base: log time or the message header stamp.",
            show_default="log",
            rich_help_panel=INP,
        ),
    ] = None,
    stream: Annotated[
        int | None,
        typer.Option(
            "--stream",
            help="Video stream of a file with several, counted from 0 (as `vpcli info` lists).",
            show_default="the only one",
            rich_help_panel=INP,
        ),
    ] = None,
    ignore_rotation: Annotated[
        bool,
        typer.Option(
            "--ignore-rotation",
            help="Analyse video frames as stored, ignoring the rotation a phone records.",
            rich_help_panel=INP,
        ),
    ] = False,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Stop at the first undecodable frame instead of skipping.",
            rich_help_panel=INP,
        ),
    ] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help=SET_HELP, metavar="SECTION.KEY=VALUE", rich_help_panel=PIPE),
    ] = None,
    camera: Annotated[
        str | None,
        typer.Option(
            "--camera",
            help="Camera intrinsics fx,fy,cx,cy in pixels of the input frames, optionally "
            "followed by the lens distortion k1[,k2[,p1,p2[,k3[,k4,k5,k6]]]] (OpenCV's "
            "order), which is then removed from every frame (default: the log's "
            "calibration, else none).",
            rich_help_panel=INP,
        ),
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(
            "--calibration",
            help="Camera calibration file: ROS camera_info YAML, or TOML/JSON "
            "(see docs/inputs.md).",
            rich_help_panel=INP,
        ),
    ] = None,
    **table_values: Any,
) -> None:
    """Analyse a video, image folder or MCAP log: control force, T and R for every frame."""
    values = {**locals(), **table_values}
    params, selection, options, requested = run_settings(values)
    outputs = output_options(values)
    check_input_options(
        inputs,
        {
            "--fps": ("images", fps is not None),
            "--topic": ("mcap", topic is not None),
            "--time": ("mcap", time_base is not None),
            "--stream": ("video", stream is not None),
            "--ignore-rotation": ("video", ignore_rotation),
        },
    )
    source, folder = open_run(inputs, out, options, read=(config, calibration, timestamps))
    summary, error = analyze_into(
        source,
        params,
        selection,
        folder,
        force=force,
        layers=layers,
        rrd=rrd,
        outputs=outputs,
        command=recorded_command(sys.argv),
        camera=requested,
        progress=progress_display(quiet),
    )
    if not quiet:
        print_summary(summary, folder, rrd=rrd)
    if error is not None:
        raise error


add_table_options(analyze, SELECTION, SEL, before="set_")
add_table_options(analyze, SECTIONS, PIPE)


KIND_NAMES = {"images": "image folders", "mcap": "MCAP logs", "video": "video files"}


def check_input_options(inputs: list[Path], given: dict[str, tuple[str, bool]]) -> None:
    """Raise UsageError for an option given that does not apply to the input's kind."""
    from vpcli.sources import source_kind

    kinds = {"mcap" if k == "rosbag2" else k for k in map(source_kind, inputs)}
    for option, (kind, used) in given.items():
        if used and kinds and kind not in kinds:
            raise UsageError(
                f"{option} applies to {KIND_NAMES[kind]} only, and {inputs[0]} is not one"
            )


def print_summary(summary: RunSummary, folder: RunFolder, *, rrd: bool) -> None:
    """Print the short end-of-run summary."""
    lines = [
        f"frames read      {summary.frames_read}  ({summary.frames_per_s:.1f} frames/s)",
        f"frames analysed  {summary.frames_analysed}  (no plane: {summary.frames_no_plane}, "
        f"no motion: {summary.frames_no_motion})",
    ]
    skipped = summary.frames_undecodable + summary.stamps_out_of_order + summary.stamps_duplicate
    if skipped:
        lines.append(
            f"skipped          {summary.frames_undecodable} undecodable, "
            f"{summary.stamps_out_of_order} out of order, {summary.stamps_duplicate} duplicate"
        )
    lines.append(
        f"mean command     T = {summary.mean_translation_m:+.4f} m, "
        f"R = {summary.mean_rotation_rad:+.4f} rad per frame"
    )
    from vpcli.sources.calibration import describe_intrinsics

    lines.append(f"intrinsics       {describe_intrinsics(summary.intrinsics)}")
    lines.extend(f"warning          {w}" for w in summary.warnings)
    if summary.stopped_early:
        lines.append(f"stopped early    {summary.stop_reason}")
    lines.append(f"results          {folder.root}/")
    files = [folder.csv, folder.mcap] + ([folder.rrd] if rrd else [])
    lines.extend(f"                 {p.name}" for p in files if p.exists())
    if rrd and folder.rrd.exists():
        lines.append(f"open with        rerun {folder.rrd}")
    typer.echo("\n".join(lines))


def progress_display(quiet: bool) -> Progress:
    """Return the run's progress bar on stderr (nothing when quiet or not a terminal)."""
    from vpcli.commands.progress import progress_bar, progress_enabled

    enabled = progress_enabled(quiet)

    def display(label: str, total: int | None) -> Any:
        return progress_bar(label, total, enabled=enabled)

    return display
