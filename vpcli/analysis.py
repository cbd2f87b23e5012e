"""One analysis run into a run folder: source, pipeline and sinks, params and summary.

``vpcli analyze``, ``vpcli batch`` and :func:`vpcli.analyze` all run through
:func:`analyze_into`, so that the three write the same files byte for byte.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vpcli import __version__
from vpcli.config import PipelineParams, params_to_toml
from vpcli.errors import InputError, UsageError, VpcliError
from vpcli.run_folder import (
    RunFolder,
    lock_folder,
    prepare_folder,
    write_params,
    write_summary,
)

if TYPE_CHECKING:
    from vpcli.core.pipeline import Pipeline
    from vpcli.run import RunSummary, Sink, StopRequest
    from vpcli.sources import Frame, FrameSelection, FrameSource, SourceOptions
    from vpcli.sources.base import FramePicker, SourceStats
    from vpcli.sources.calibration import Calibration, IntrinsicsChoice

# numpy, OpenCV, PyAV and rerun are imported when a run starts, so that importing this
# module (and `vpcli --help`) stays fast.

Progress = Callable[[str, int | None], AbstractContextManager[Callable[[int], None]]]
"""Makes a progress display from a label and a total: a context yielding ``advance(n)``."""


@contextmanager
def no_progress(_label: str, _total: int | None) -> Iterator[Callable[[int], None]]:
    """A progress display that shows nothing."""
    yield _ignore


def _ignore(_n: int) -> None:
    """Advance nothing."""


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


def open_run(
    inputs: Sequence[Path],
    out: Path | None,
    options: SourceOptions,
    *,
    read: Sequence[Path | None] = (),
) -> tuple[FrameSource, RunFolder]:
    """Return the source of the inputs and the run folder (``runs/<input name>`` by default).

    ``read`` names the other files the run reads (config, calibration, timestamps): like
    the inputs, no file of the run folder may be one of them.
    """
    from vpcli.sources import open_source

    source = open_source(list(inputs), options)
    folder = RunFolder(out if out is not None else Path("runs") / source.name)
    folder.check_inputs([*inputs, *(p for p in read if p is not None)])
    return source, folder


def analyze_into(
    source: FrameSource,
    params: PipelineParams,
    selection: FrameSelection,
    folder: RunFolder,
    *,
    force: bool,
    layers: bool,
    rrd: bool,
    outputs: OutputOptions | None = None,
    command: str = "",
    camera: Calibration | None = None,
    stop: StopRequest | None = None,
    on_frame: Callable[[], None] | None = None,
    summary_extra: Mapping[str, Any] | None = None,
    progress: Progress = no_progress,
) -> tuple[RunSummary, BaseException | None]:
    """Run one analysis into a run folder; return the summary and the error that stopped it.

    Nothing is written before the first frame is read and checked against the parameters
    (the ROI must fit it). ``stop`` replaces the SIGINT/SIGTERM handlers (a batch worker's
    own stop flag); ``on_frame`` is called after every frame; ``summary_extra`` is added to
    summary.json; ``progress`` shows the run's progress (nothing by default).
    """
    from vpcli.core.pipeline import Pipeline
    from vpcli.run import run_analysis, stop_on_signals
    from vpcli.sinks.csv_table import ControlCsvWriter
    from vpcli.sources.base import FramePicker

    with source, lock_folder(folder.root):
        picker = FramePicker(selection)
        first, frames = peek(source.frames(picker))
        choice = resolve_intrinsics(camera, source, first)
        opts = outputs or OutputOptions()
        pipeline = Pipeline(
            params, layers=layers or rrd or opts.images, intrinsics=choice.intrinsics
        )
        if first is not None:
            check_roi(params, first)
        prepare_folder(folder, force=force)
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
                    **rectification_metadata(pipeline),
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
            total = selected_total(total, selection)
        with (
            stop_on_signals() if stop is None else nullcontext(stop) as stop_request,
            progress(f"analyze {source.name}", total) as advance,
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
        summary.intrinsics = dict(choice.record)
        if "distortion" in choice.record:
            summary.intrinsics["rectified"] = pipeline.rectifier is not None
        summary.warnings.extend(choice.warnings)
        if error is None and summary.frames_read == 0:
            error = InputError(no_frames_reason(picker, selection, source.stats))
        data = summary.to_dict()
        data["input"] = source.name
        data.update(summary_extra or {})
        if error is not None and not summary.stopped_early:
            data["error"] = str(error)
        data["outputs"] = [p.name for p in (folder.csv, folder.mcap, folder.rrd) if p.exists()]
        write_summary(folder.summary, data)
    return summary, error


def check_roi(params: PipelineParams, first: Frame) -> None:
    """Raise UsageError when the region of interest does not fit the first frame."""
    from vpcli.core.pipeline import check_roi_fits

    roi = params.frames.roi_px
    if roi is not None:
        height, width = first.image.shape[:2]
        check_roi_fits(roi, width, height)


def no_frames_reason(picker: FramePicker, selection: FrameSelection, stats: SourceStats) -> str:
    """Say why a run analysed no frame: the selection, or no frame could be decoded."""
    if picker.offered and picker.first_ns is not None and picker.last_ns is not None:
        span = (picker.last_ns - picker.first_ns) / 1e9
        return (
            f"--start {selection.start_s:g} s is beyond the end of the input "
            f"({picker.offered} frames, the last at {span:.3f} s)"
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


def rectification_metadata(pipeline: Pipeline) -> dict[str, str]:
    """Return the MCAP metadata entry that lets ``evaluate`` rectify truth masks, if any."""
    if pipeline.rectifier is None:
        return {}
    return {"rectification_json": json.dumps(pipeline.rectifier.record(), sort_keys=True)}


def resolve_intrinsics(
    requested: Calibration | None, source: FrameSource, first: Frame | None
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


def selected_total(total: int, selection: FrameSelection) -> int:
    """Estimate how many frames a selection keeps of ``total`` (for the progress bar)."""
    n = max(0, (total + selection.every - 1) // selection.every)
    if selection.max_frames is not None:
        n = min(n, selection.max_frames)
    return n
