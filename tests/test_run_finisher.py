"""The run loop finishes pairs in a thread of its own: same results, in order, nothing lost."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.test_core_ground import perspective_floor_frames
from vpcli.config import PipelineParams
from vpcli.core.pipeline import Pipeline
from vpcli.core.records import FrameResult
from vpcli.errors import InputError, OutputError
from vpcli.run import Finisher, run_analysis
from vpcli.sources.base import Frame


def drive(n: int) -> list[Frame]:
    """Frames of a floor in perspective under a far background: a plane and a horizon."""
    images = perspective_floor_frames(n, 20.0)
    return [Frame(index=k, timestamp_ns=k * 100_000_000, image=im) for k, im in enumerate(images)]


class ListSink:
    """Keeps what it is given; slow, and failing at a given write, if asked."""

    def __init__(self, *, delay_s: float = 0.0, fail_at: int | None = None) -> None:
        self.results: list[FrameResult] = []
        self.delay_s = delay_s
        self.fail_at = fail_at
        self.closed_with: int | None = None

    def __enter__(self) -> ListSink:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.closed_with = len(self.results)

    def write(self, result: FrameResult) -> None:
        time.sleep(self.delay_s)
        if self.fail_at is not None and len(self.results) == self.fail_at:
            raise OutputError("cannot write out.csv: disk full")
        self.results.append(result)


def fingerprint(r: FrameResult) -> tuple[Any, ...]:
    """What a result says, comparable across runs."""
    assert r.layers is not None and r.fit is not None
    return (
        r.frame_index,
        r.status,
        r.command,
        r.plane_fraction,
        r.fit.matrix.tobytes(),
        r.layers.dominant_plane.tobytes(),
        r.layers.gradient.tobytes(),
    )


def test_the_threaded_run_gives_what_step_gives_in_order() -> None:
    frames = drive(8)
    serial = Pipeline(PipelineParams(), layers=True)
    expected = [
        serial.step(f.image, frame_index=f.index, timestamp_ns=f.timestamp_ns) for f in frames
    ]
    sink = ListSink(delay_s=0.02)  # slower than the pipeline: the queue fills
    summary, error = run_analysis(frames, Pipeline(PipelineParams(), layers=True), [sink])
    assert error is None and summary.frames_analysed == 7 == len(sink.results)
    assert [fingerprint(r) for r in sink.results] == [fingerprint(r) for r in expected[1:]]
    assert sink.closed_with == 7  # closed after the last write


def test_a_sink_error_stops_the_run_and_what_was_written_is_counted() -> None:
    sink = ListSink(fail_at=2)
    summary, error = run_analysis(drive(10), Pipeline(PipelineParams()), [sink])
    assert isinstance(error, OutputError)
    assert summary.stopped_early and "disk full" in summary.stop_reason
    assert summary.frames_analysed == 2 == len(sink.results) == sink.closed_with
    assert summary.frames_read < 10  # it stopped reading within a few frames


def test_pairs_begun_before_a_source_error_are_written() -> None:
    def failing() -> Iterator[Frame]:
        yield from drive(6)
        raise InputError("video.mp4: the file ends inside a frame")

    sink = ListSink(delay_s=0.05)
    summary, error = run_analysis(failing(), Pipeline(PipelineParams()), [sink])
    assert isinstance(error, InputError) and summary.stopped_early
    assert [r.frame_index for r in sink.results] == [1, 2, 3, 4, 5]
    assert summary.frames_analysed == 5


def test_close_with_discard_drops_what_is_queued() -> None:
    frames = drive(5)
    pipeline = Pipeline(PipelineParams())
    sink = ListSink(delay_s=0.2)
    written: list[int] = []
    finisher = Finisher(pipeline, [sink], lambda r: written.append(r.frame_index))
    for f in frames:
        start = pipeline.begin(f.image, frame_index=f.index, timestamp_ns=f.timestamp_ns)
        if start is not None:
            finisher.put(start)
    assert finisher.close(discard=True) is None
    assert 1 <= len(sink.results) < 4 and written == [r.frame_index for r in sink.results]


def test_a_failed_finisher_raises_at_the_next_put() -> None:
    frames = drive(6)
    pipeline = Pipeline(PipelineParams())
    finisher = Finisher(pipeline, [ListSink(fail_at=0)], lambda r: None)
    starts = [
        pipeline.begin(f.image, frame_index=f.index, timestamp_ns=f.timestamp_ns) for f in frames
    ]
    finisher.put(starts[1])  # type: ignore[arg-type]
    deadline = time.monotonic() + 10.0
    with pytest.raises(OutputError, match="disk full"):
        while time.monotonic() < deadline:
            finisher.put(starts[2])  # type: ignore[arg-type]
            time.sleep(0.01)
    assert isinstance(finisher.close(), OutputError)


def test_the_recording_written_from_the_thread_has_every_frame_on_its_timelines(
    tmp_path: Path,
) -> None:
    from tests.test_sink_rerun import column, temporal_chunks
    from vpcli.sinks import rerun_rrd

    frames = drive(6)
    path = tmp_path / "analysis.rrd"
    sink = rerun_rrd.RerunSink(path, recording_name="test", params=PipelineParams())
    summary, error = run_analysis(frames, Pipeline(PipelineParams(), layers=True), [sink])
    assert error is None and summary.frames_analysed == 5
    chunks = temporal_chunks(path)
    for entity in (rerun_rrd.ENTITY_IMAGE, rerun_rrd.ENTITY_PLANE, rerun_rrd.ENTITY_THETA):
        batches = chunks["/" + entity]
        assert sorted(column(batches, rerun_rrd.TIMELINE_FRAME)) == [1, 2, 3, 4, 5]
        times = column(batches, rerun_rrd.TIMELINE_TIME)
        assert len(times) == 5
