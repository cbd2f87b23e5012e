"""``vpcli analyze``: the whole visual-potential pipeline over a video, image folder or log."""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import nullcontext
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from vpcli import __version__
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
    params_to_toml,
    params_with_assignments,
)
from vpcli.errors import InputError, UsageError, VpcliError
from vpcli.run_folder import (
    RunFolder,
    lock_folder,
    prepare_folder,
    write_params,
    write_summary,
)

if TYPE_CHECKING:
    from vpcli.run import RunSummary, Sink, StopRequest
    from vpcli.sources import Frame, SourceOptions
    from vpcli.sources.base import SourceStats
    from vpcli.sources.calibration import Calibration, IntrinsicsChoice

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
            help="Camera intrinsics fx,fy,cx,cy in pixels of the input frames "
            "(default: the log's calibration, else none).",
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
    from vpcli.sources import open_source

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
    source = open_source(inputs, options)
    folder = RunFolder(out if out is not None else Path("runs") / source.name)
    read = (config, calibration, timestamps)
    folder.check_inputs([*inputs, *(p for p in read if p is not None)])
    summary, error = analyze_into(
        source,
        params,
        selection,
        folder,
        force=force,
        layers=layers,
        rrd=rrd,
        quiet=quiet,
        outputs=outputs,
        command=recorded_command(sys.argv),
        camera=requested,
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


def analyze_into(
    source: Any,
    params: PipelineParams,
    selection: FrameSelection,
    folder: RunFolder,
    *,
    force: bool,
    layers: bool,
    rrd: bool,
    quiet: bool,
    outputs: OutputOptions | None = None,
    command: str = "",
    camera: Calibration | None = None,
    stop: StopRequest | None = None,
    on_frame: Callable[[], None] | None = None,
    summary_extra: Mapping[str, Any] | None = None,
) -> tuple[RunSummary, BaseException | None]:
    """Run one analysis into a run folder; return the summary and the error that stopped it.

    ``stop`` replaces the SIGINT/SIGTERM handlers (a batch worker's own stop flag);
    ``on_frame`` is called after every frame; ``summary_extra`` is added to summary.json.
    """
    from vpcli.commands.progress import progress_bar, progress_enabled
    from vpcli.core.pipeline import Pipeline
    from vpcli.run import run_analysis, stop_on_signals
    from vpcli.sources import select

    with source, lock_folder(folder.root):
        seen = _Seen(iter(source))
        first, frames = peek(select(seen, selection))
        choice = resolve_intrinsics(camera, source, first)
        opts = outputs or OutputOptions()
        pipeline = Pipeline(
            params, layers=layers or rrd or opts.images, intrinsics=choice.intrinsics
        )
        prepare_folder(folder, force=force)
        from vpcli.sinks.csv_table import ControlCsvWriter

        header = f"vpcli {__version__} effective parameters\ninput: {source.name}"
        # The MCAP records the parameters without the command line, so that the same
        # input and parameters give the same bytes whatever --out or the paths typed.
        params_toml = params_to_toml(params, header=header)
        if command:
            header += f"\ncommand: {command}"
        write_params(folder.params, params, header=header)
        sinks: list[Sink] = [
            ControlCsvWriter(folder.csv),
            opts.mcap_sink(
                folder.mcap,
                layers=layers,
                grid_step_px=params.field.grid_step_px,
                metadata={
                    "vpcli_version": __version__,
                    "input": source.name,
                    "params_toml": params_toml,
                },
            ),
        ]
        if rrd:
            from vpcli.sinks.rerun_rrd import RerunSink

            sinks.append(
                RerunSink(
                    folder.rrd,
                    recording_name=source.name,
                    params=params,
                    images_every=opts.rrd_images_every,
                )
            )
        total = source.estimated_frames()
        if total is not None:
            total = _selected_total(total, selection)
        with (
            stop_on_signals() if stop is None else nullcontext(stop) as stop_request,
            progress_bar(
                f"analyze {source.name}", total, enabled=progress_enabled(quiet)
            ) as advance,
        ):

            def frame_done(_frame: object) -> None:
                advance(1)
                if on_frame is not None:
                    on_frame()

            summary, error = run_analysis(
                frames,
                pipeline,
                sinks,
                stats=source.stats,
                on_frame=frame_done,
                stop=stop_request,
            )
        summary.intrinsics = choice.record
        summary.warnings.extend(choice.warnings)
        if error is None and summary.frames_read == 0:
            error = InputError(_no_frames(seen, selection, source.stats))
        data = summary.to_dict()
        data["input"] = source.name
        data.update(summary_extra or {})
        if error is not None and not summary.stopped_early:
            data["error"] = str(error)
        data["outputs"] = [p.name for p in (folder.csv, folder.mcap, folder.rrd) if p.exists()]
        write_summary(folder.summary, data)
    return summary, error


@dataclass(frozen=True)
class OutputOptions:
    """What the MCAP and the recording hold beyond the control series."""

    images: bool = False
    image_scale: float = 1.0
    ros2: bool = False
    rrd_images_every: int = 1

    def validate(self) -> OutputOptions:
        """Raise UsageError on an out-of-range value; return self."""
        if not 0.0 < self.image_scale <= 1.0:
            raise UsageError(f"--image-scale must be in (0, 1], got {self.image_scale}")
        if self.rrd_images_every < 1:
            raise UsageError(f"--rrd-images-every must be at least 1, got {self.rrd_images_every}")
        return self

    def mcap_sink(
        self, path: Path, *, layers: bool, grid_step_px: int, metadata: dict[str, str]
    ) -> Sink:
        """Return the MCAP sink: Foxglove's JSON/protobuf, or ROS 2 CDR with ``ros2``."""
        if self.ros2:
            from vpcli.sinks.ros2_log import Ros2McapSink

            cls: Any = Ros2McapSink
        else:
            from vpcli.sinks.mcap_log import McapSink

            cls = McapSink
        return cls(  # type: ignore[no-any-return]
            path,
            layers=layers,
            images=self.images,
            image_scale=self.image_scale,
            grid_step_px=grid_step_px,
            metadata=metadata,
        )


class _Seen:
    """Passes a source's frames through, counting them and keeping the last one's time."""

    def __init__(self, frames: Iterator[Frame]) -> None:
        self._frames = frames
        self.count = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def __iter__(self) -> Iterator[Frame]:
        """Yield the frames."""
        return self

    def __next__(self) -> Frame:
        """Return the next frame."""
        frame = next(self._frames)
        self.count += 1
        if self.first_ns is None:
            self.first_ns = frame.timestamp_ns
        self.last_ns = frame.timestamp_ns
        return frame


def _no_frames(seen: _Seen, selection: FrameSelection, stats: SourceStats) -> str:
    """Say why a run analysed no frame: the selection, or no frame could be decoded."""
    if seen.count and seen.first_ns is not None and seen.last_ns is not None:
        span = (seen.last_ns - seen.first_ns) / 1e9
        return (
            f"--start {selection.start_s:g} s is beyond the end of the input "
            f"({seen.count} frames, the last at {span:.3f} s)"
        )
    reasons = [w for w in stats.warnings if w.startswith("skipped undecodable")]
    if reasons:
        reason = reasons[0].split("): ", 1)[-1]
        return f"no frame could be decoded: {reason} ({stats.undecodable} skipped)"
    if stats.undecodable:
        return f"no frame could be decoded ({stats.undecodable} skipped)"
    other = f": {stats.warnings[0]}" if stats.warnings else ": the input holds no frames"
    return f"no frame could be decoded{other}"


def peek(frames: Iterator[Frame]) -> tuple[Frame | None, Iterator[Frame]]:
    """Return the first frame and an iterator over all of them.

    An error reading the first frame is raised again by the iterator, inside the run,
    so it is reported like any error during the run.
    """
    try:
        first = next(frames)
    except StopIteration:
        return None, iter(())
    except (VpcliError, OSError) as exc:
        return None, _raise(exc)
    return first, itertools.chain([first], frames)


def _raise(exc: BaseException) -> Iterator[Frame]:
    """Raise an error when iterated."""
    raise exc
    yield  # pragma: no cover - makes this a generator


def resolve_intrinsics(
    requested: Calibration | None, source: Any, first: Frame | None
) -> IntrinsicsChoice:
    """Return the run's intrinsics: the user's, else the MCAP log's own, else none."""
    from vpcli.sources.calibration import IntrinsicsChoice, choose_intrinsics
    from vpcli.sources.mcap_log import McapSource

    size = None if first is None else (first.image.shape[1], first.image.shape[0])
    logged, note = None, "no --camera or --calibration given"
    if isinstance(source, McapSource) and source.info is not None and source.topic is not None:
        from vpcli.sources.mcap_calibration import read_log_calibration

        found = read_log_calibration(source.paths, source.info, source.topic)
        logged, note = found.calibration, found.note
        choice = choose_intrinsics(requested, logged, note, size)
        return IntrinsicsChoice(choice.intrinsics, choice.record, found.warnings + choice.warnings)
    return choose_intrinsics(requested, logged, note, size)


def _selected_total(total: int, selection: FrameSelection) -> int:
    """Estimate how many frames a selection keeps of ``total`` (for the progress bar)."""
    n = max(0, (total + selection.every - 1) // selection.every)
    if selection.max_frames is not None:
        n = min(n, selection.max_frames)
    return n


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
