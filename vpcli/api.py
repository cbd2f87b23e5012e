"""The Python API: :func:`analyze` writes a run folder as ``vpcli analyze`` does, and
:func:`frames` yields the per-frame results in memory, writing nothing (docs/api.md)."""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

from vpcli.analysis import OutputOptions, analyze_into, open_run
from vpcli.closing import ClosedOnExit
from vpcli.config import PipelineParams, load_params
from vpcli.errors import UsageError

if TYPE_CHECKING:
    from vpcli.core.pipeline import Pipeline
    from vpcli.core.records import FrameResult
    from vpcli.run import RunSummary
    from vpcli.sources import Frame, FrameSelection, FrameSource, SourceOptions
    from vpcli.sources.base import SourceStats

PathLike: TypeAlias = "str | os.PathLike[str]"
"""A path as text or a path object."""

Inputs: TypeAlias = "PathLike | Sequence[PathLike]"
"""One input path, or the parts of one split MCAP log (or image files)."""


def analyze(
    inputs: Inputs,
    out: PathLike | None = None,
    *,
    params: PipelineParams | Mapping[str, Any] | None = None,
    config: PathLike | None = None,
    selection: FrameSelection | None = None,
    source: SourceOptions | None = None,
    camera: str | None = None,
    calibration: PathLike | None = None,
    layers: bool = False,
    rrd: bool = True,
    force: bool = False,
    outputs: OutputOptions | None = None,
) -> RunSummary:
    """Analyse an input into a run folder, as ``vpcli analyze`` does; return the summary.

    The files are those of the command with the same settings, byte for byte
    (``params.toml`` records no command line). An error that stops the run early is
    raised after the outputs are finalised and summary.json is written.
    """
    paths = _paths(inputs)
    run_params = _params(params, config)
    options = _source_options(source, run_params)
    sel = _selection(selection)
    requested = _camera(camera, calibration)
    extra = tuple(_path(p) for p in (config, calibration) if p is not None)
    timestamps = (options.timestamps,) if options.timestamps is not None else ()
    src, folder = open_run(
        paths, None if out is None else _path(out), options, read=(*extra, *timestamps)
    )
    summary, error = analyze_into(
        src,
        run_params,
        sel,
        folder,
        force=force,
        layers=layers,
        rrd=rrd,
        outputs=(outputs or OutputOptions()).validate(),
        camera=requested,
    )
    if error is not None:
        raise error
    return summary


def frames(
    inputs: Inputs,
    *,
    params: PipelineParams | Mapping[str, Any] | None = None,
    config: PathLike | None = None,
    selection: FrameSelection | None = None,
    source: SourceOptions | None = None,
    camera: str | None = None,
    calibration: PathLike | None = None,
    layers: bool = False,
) -> FrameResults:
    """Return an iterator over the results of an input, frame by frame, writing no file.

    The input is opened at once (errors in the arguments are raised here) and closed
    when the iterator is exhausted, closed, or left as a context manager. With
    ``layers`` each result carries its images and fields (``FrameResult.layers``).
    """
    run_params = _params(params, config)
    options = _source_options(source, run_params)
    from vpcli.sources import open_source

    opened = open_source(_paths(inputs), options)
    return FrameResults(
        opened,
        run_params,
        _selection(selection),
        camera=_camera(camera, calibration),
        layers=layers,
    )


class FrameResults(ClosedOnExit):
    """The per-frame results of one input, computed as they are iterated.

    Iterate it (or use it in ``with``); the source is closed when the results are
    exhausted, on :meth:`close` and on leaving the ``with`` block. ``intrinsics`` is the
    record of the camera intrinsics used (as in summary.json); ``stats`` counts what the
    source skipped.
    """

    def __init__(
        self,
        source: FrameSource,
        params: PipelineParams,
        selection: FrameSelection,
        *,
        camera: Any = None,
        layers: bool = False,
    ) -> None:
        from vpcli.analysis import check_roi, peek, resolve_intrinsics
        from vpcli.core.pipeline import Pipeline
        from vpcli.sources.base import FramePicker

        self._source = source
        self._open = False
        source.__enter__()
        self._open = True
        try:
            first, decoded = peek(source.frames(FramePicker(selection)))
            choice = resolve_intrinsics(camera, source, first)
            pipeline = Pipeline(params, layers=layers, intrinsics=choice.intrinsics)
            if first is not None:
                check_roi(params, first)
        except BaseException:
            self._close_source()
            raise
        self.intrinsics: dict[str, Any] = choice.record
        self.warnings: list[str] = list(choice.warnings)
        self._results = self._run(decoded, pipeline)

    @property
    def stats(self) -> SourceStats:
        """What the source skipped or noticed so far."""
        return self._source.stats

    def _run(self, decoded: Iterator[Frame], pipeline: Pipeline) -> Iterator[FrameResult]:
        """Step the pipeline over the frames; close the source at the end or on an error."""
        try:
            for frame in decoded:
                result = pipeline.step(
                    frame.image, frame_index=frame.index, timestamp_ns=frame.timestamp_ns
                )
                if result is not None:
                    yield result
        finally:
            self._close_source()

    def __iter__(self) -> FrameResults:
        """Return self: the results can be iterated once."""
        return self

    def __next__(self) -> FrameResult:
        """Return the next frame's result."""
        return next(self._results)

    def close(self) -> None:
        """Close the source; the iterator then stops."""
        results = getattr(self, "_results", None)
        if results is not None:
            results.close()  # type: ignore[attr-defined]
        self._close_source()

    def _close_source(self) -> None:
        """Close the source once."""
        if self._open:
            self._open = False
            self._source.__exit__(None, None, None)

    def __enter__(self) -> FrameResults:
        """Return self; leaving the block closes the source."""
        return self


def _path(value: PathLike) -> Path:
    """Return a path object for a path given as text or a path object."""
    return Path(os.fspath(value))


def _paths(inputs: Inputs) -> list[Path]:
    """Return the input paths: one, or the list given."""
    if isinstance(inputs, str | os.PathLike):
        return [_path(inputs)]
    paths = [_path(p) for p in inputs]
    if not paths:
        raise UsageError("no input given")
    return paths


def _params(
    params: PipelineParams | Mapping[str, Any] | None, config: PathLike | None
) -> PipelineParams:
    """Return the validated parameters: defaults, then the config file, then overrides.

    ``params`` is either complete parameters (then no config may be given) or
    ``{"section.key": value}`` overrides over the defaults or the config.
    """
    if isinstance(params, PipelineParams):
        if config is not None:
            raise UsageError("give the parameters as PipelineParams or as a config, not both")
        return params.validate()
    base = load_params(None if config is None else _path(config))
    return base.with_overrides(params or {}).validate()


def _source_options(source: SourceOptions | None, params: PipelineParams) -> SourceOptions:
    """Return how to read the input; its limits are the parameters' ``[limits]``."""
    from dataclasses import replace

    from vpcli.sources import SourceOptions, check_fps

    options = replace(source or SourceOptions(), limits=params.limits)
    check_fps(options.fps)
    return options


def _selection(selection: FrameSelection | None) -> FrameSelection:
    """Return the validated frame selection (all frames by default)."""
    from vpcli.sources import FrameSelection

    return (selection or FrameSelection()).validate()


def _camera(camera: str | None, calibration: PathLike | None) -> Any:
    """Return the intrinsics asked for: ``fx,fy,cx,cy`` text or a calibration file."""
    from vpcli.sources.calibration import camera_request

    return camera_request(camera, None if calibration is None else _path(calibration))
