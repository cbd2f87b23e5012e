"""The prewarp by the ground of an earlier pair (``flow.prewarp_lag_pairs``), and the run that
measures the next pair while the last one's ground is chosen: the same as ``Pipeline.step``."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from tests.test_core_ground import perspective_floor_frames
from tests.test_run_finisher import ListSink, drive, fingerprint
from vpcli.config import PipelineParams
from vpcli.core.pipeline import MeasuredPair, PairStart, Pipeline
from vpcli.errors import InputError
from vpcli.run import run_analysis


def lagged(lag: int) -> PipelineParams:
    """Return the defaults with the prewarp by the ground this many pairs before."""
    return PipelineParams().with_overrides({"flow.prewarp_lag_pairs": lag})


def measured_pairs(pipeline: Pipeline, images: list[np.ndarray]) -> list[MeasuredPair]:
    """Measure and choose each frame in turn; return the measured pairs."""
    out = []
    for k, image in enumerate(images):
        m = pipeline.measure(image, frame_index=k, timestamp_ns=k * 100_000_000)
        if m is not None:
            out.append(m)
            pipeline.choose(m)
    return out


@pytest.mark.parametrize("lag", [1, 2])
def test_each_pair_is_prewarped_by_the_ground_chosen_lag_pairs_before(lag: int) -> None:
    images = perspective_floor_frames(8, 20.0)
    pipeline = Pipeline(lagged(lag))
    grounds: list[np.ndarray | None] = []
    pairs = []
    for k, image in enumerate(images):
        m = pipeline.measure(image, frame_index=k, timestamp_ns=k * 100_000_000)
        if m is None:
            continue
        pairs.append(m)
        start = pipeline.choose(m)
        grounds.append(None if start.fit is None else start.fit.matrix)
    assert all(g is not None for g in grounds)  # a floor in every pair
    assert pairs[0].predicted is None  # no ground before the first pair
    for j, m in enumerate(pairs[1:], start=1):
        earlier = max(0, j - lag)  # the second pair has only the first's
        assert m.predicted is not None
        assert np.array_equal(m.predicted.matrix, grounds[earlier]), j


def test_the_lag_changes_the_prewarp_only() -> None:
    images = perspective_floor_frames(8, 20.0)
    one = measured_pairs(Pipeline(lagged(1)), images)
    two = measured_pairs(Pipeline(lagged(2)), images)
    # the first two pairs are measured alike; from the third on the prediction is older
    assert np.array_equal(one[0].flows.flow, two[0].flows.flow) and np.array_equal(
        one[1].flows.flow, two[1].flows.flow
    )
    assert not np.array_equal(one[2].flows.flow, two[2].flows.flow)
    assert not np.array_equal(one[2].predicted.matrix, two[2].predicted.matrix)  # type: ignore[union-attr]


def test_a_pair_measured_before_the_ground_it_needs_is_an_error() -> None:
    images = perspective_floor_frames(4, 20.0)
    pipeline = Pipeline(lagged(1))
    first = pipeline.measure(images[0], frame_index=0, timestamp_ns=0)
    pair = pipeline.measure(images[1], frame_index=1, timestamp_ns=1)
    assert first is None and pair is not None and pipeline.chosen_needed() == 1
    with pytest.raises(RuntimeError, match="before the ground of pair 0"):
        pipeline.measure(images[2], frame_index=2, timestamp_ns=2)


def test_lag_two_lets_the_next_pair_be_measured_before_the_last_is_chosen() -> None:
    images = perspective_floor_frames(5, 20.0)
    pipeline = Pipeline(lagged(2))
    pipeline.measure(images[0], frame_index=0, timestamp_ns=0)
    assert pipeline.chosen_needed() == 0  # the first pair needs no ground
    p0 = pipeline.measure(images[1], frame_index=1, timestamp_ns=1)
    assert p0 is not None and pipeline.chosen_needed() == 1  # the second only has the first's
    pipeline.choose(p0)
    p1 = pipeline.measure(images[2], frame_index=2, timestamp_ns=2)
    assert p1 is not None and pipeline.chosen_needed() == 1  # the first's ground will do
    p2 = pipeline.measure(images[3], frame_index=3, timestamp_ns=3)  # p1 not chosen yet
    assert p2 is not None and p2.predicted is not None and p1.predicted is not None
    assert np.array_equal(p2.predicted.matrix, p1.predicted.matrix)


class Groundless(Pipeline):
    """Forgets the ground of the given pairs once chosen, as if none had been found."""

    def __init__(self, *args: Any, without: set[int], delay_s: float = 0.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.without = without
        self.delay_s = delay_s

    def choose(self, measured: MeasuredPair) -> PairStart:
        """Choose (slowly, if asked), then forget the ground of the pairs in ``without``."""
        time.sleep(self.delay_s)
        start = super().choose(measured)
        if measured.sequence in self.without:
            self._grounds[measured.sequence] = None
        return start


def test_when_the_earlier_pair_has_no_ground_the_last_pairs_is_waited_for() -> None:
    images = perspective_floor_frames(8, 20.0)
    pipeline = Groundless(lagged(2), without={2})
    grounds: list[np.ndarray | None] = []
    for k, image in enumerate(images):
        if len(grounds) == 4:  # the fifth pair, whose earlier pair (the third) has none
            assert pipeline.chosen_needed() == 4  # the fourth must be chosen first
        m = pipeline.measure(image, frame_index=k, timestamp_ns=k * 100_000_000)
        if m is None:
            continue
        if m.sequence == 4:
            assert m.predicted is not None and np.array_equal(m.predicted.matrix, grounds[3])
        if m.sequence == 5:  # the fourth has a ground again: two pairs back
            assert m.predicted is not None and np.array_equal(m.predicted.matrix, grounds[3])
        start = pipeline.choose(m)
        grounds.append(None if m.sequence == 2 or start.fit is None else start.fit.matrix)
    both = Groundless(lagged(2), without={2, 3})
    pairs = measured_pairs(both, images)
    assert pairs[4].predicted is None  # neither the third nor the fourth has one
    assert pairs[5].predicted is not None  # the fifth's, found without a prewarp
    assert not np.array_equal(pairs[5].predicted.matrix, grounds[3])


def test_a_new_frame_size_starts_the_ground_afresh() -> None:
    small = perspective_floor_frames(5, 20.0)
    big = [np.kron(im, np.ones((2, 2), np.uint8)) for im in small]
    pipeline = Pipeline(lagged(1))
    before = measured_pairs(pipeline, small)
    after = measured_pairs(pipeline, big)
    assert before[-1].predicted is not None
    assert after[0].first and after[0].predicted is None  # no prewarp by another size's ground
    fresh = measured_pairs(Pipeline(lagged(1)), big)
    assert [
        np.array_equal(x.flows.flow, y.flows.flow) for x, y in zip(after, fresh, strict=True)
    ] == [True] * len(fresh)


@pytest.mark.parametrize("lag", [1, 2])
def test_the_three_thread_run_gives_what_step_gives(lag: int) -> None:
    frames = drive(10)
    serial = Pipeline(lagged(lag), layers=True)
    expected = [
        serial.step(f.image, frame_index=f.index, timestamp_ns=f.timestamp_ns) for f in frames
    ]
    sink = ListSink(delay_s=0.01)
    summary, error = run_analysis(frames, Pipeline(lagged(lag), layers=True), [sink])
    assert error is None and summary.frames_analysed == 9 == len(sink.results)
    assert [fingerprint(r) for r in sink.results] == [fingerprint(r) for r in expected[1:]]


class SlowChooser(Pipeline):
    """Chooses slowly, and fails at a given pair, if asked; records the pairs measured then."""

    def __init__(self, *args: Any, fail_at: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.fail_at = fail_at
        self.ahead: list[int] = []
        self.lock = threading.Lock()

    def choose(self, measured: MeasuredPair) -> PairStart:
        """Wait, note how many pairs are measured meanwhile, fail if asked, then choose."""
        time.sleep(0.05)
        with self.lock:
            self.ahead.append(self.measured_pairs - measured.sequence - 1)
        if measured.sequence == self.fail_at:
            raise InputError("choose failed")
        return super().choose(measured)


def test_the_run_measures_one_pair_ahead_of_the_choice_and_no_further() -> None:
    pipeline = SlowChooser(lagged(2))
    summary, error = run_analysis(drive(8), pipeline, [ListSink()])
    assert error is None and summary.frames_analysed == 7
    assert max(pipeline.ahead) == 1 and pipeline.ahead.count(1) >= 4


def test_an_error_of_the_choice_stops_the_run_and_nothing_hangs() -> None:
    pipeline = SlowChooser(lagged(2), fail_at=2)
    sink = ListSink()
    summary, error = run_analysis(drive(10), pipeline, [sink])
    assert isinstance(error, InputError) and "choose failed" in summary.stop_reason
    assert [r.frame_index for r in sink.results] == [1, 2]  # what was chosen is written
    assert summary.frames_read < 10


def test_the_run_waits_for_the_last_pair_where_the_earlier_has_no_ground() -> None:
    frames = drive(10)
    serial = Groundless(lagged(2), layers=True, without={2, 5, 6})
    expected = [
        serial.step(f.image, frame_index=f.index, timestamp_ns=f.timestamp_ns) for f in frames
    ]
    sink = ListSink(delay_s=0.01)
    # slow: the last pair is still being chosen when the earlier one turns out groundless
    threaded = Groundless(lagged(2), layers=True, without={2, 5, 6}, delay_s=0.05)
    summary, error = run_analysis(frames, threaded, [sink])
    assert error is None and summary.frames_analysed == 9
    assert [fingerprint(r) for r in sink.results] == [fingerprint(r) for r in expected[1:]]


def test_measuring_a_pair_computes_its_flows_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """The frames' thread sets the pace with its flows: the flow check and the samples are
    worked out by ``choose``, in the choosing thread."""
    from vpcli.core import pipeline as core

    calls: list[str] = []
    texture = core.texture_strength

    def counted(image: np.ndarray) -> np.ndarray:
        calls.append(threading.current_thread().name)
        return texture(image)

    monkeypatch.setattr(core, "texture_strength", counted)
    pipeline = Pipeline(PipelineParams())
    images = perspective_floor_frames(3, 10.0)
    assert pipeline.measure(images[0], frame_index=0, timestamp_ns=0) is None
    measured = pipeline.measure(images[1], frame_index=1, timestamp_ns=1)
    assert measured is not None and measured.flows.reverse is not None and calls == []
    done: list[PairStart] = []
    worker = threading.Thread(target=lambda: done.append(pipeline.choose(measured)), name="c")
    worker.start()
    worker.join()
    assert calls == ["c"] and done[0].check is not None


def test_the_prewarp_maps_are_made_where_the_ground_is_chosen(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Measuring a prewarped pair samples the frame at maps the choice made: no mapping."""
    from vpcli.core.flow import GroundPrediction

    mapped: list[str] = []
    mapping = GroundPrediction.__call__

    def counted(self: GroundPrediction, x: np.ndarray, y: np.ndarray) -> Any:
        mapped.append("measure" if measuring else "choose")
        return mapping(self, x, y)

    monkeypatch.setattr(GroundPrediction, "__call__", counted)
    pipeline = Pipeline(lagged(2))
    prewarped = 0
    for k, image in enumerate(perspective_floor_frames(6, 10.0)):
        measuring = True
        m = pipeline.measure(image, frame_index=k, timestamp_ns=k)
        measuring = False
        if m is not None:
            prewarped += m.predicted is not None
            pipeline.choose(m)
    assert prewarped >= 3 and "choose" in mapped and "measure" not in mapped


def test_a_predictions_maps_are_worked_out_once_and_warp_by_them() -> None:
    from vpcli.core.flow import GroundPrediction

    image = perspective_floor_frames(1, 10.0)[0]
    matrix = np.array([[1.01, 0.002, -1.5], [0.001, 1.03, -2.0], [1e-5, 1e-4, 1.0]])
    predicted = GroundPrediction(matrix, 0.5, 2.0)
    maps = predicted.warp_maps(image.shape)
    assert predicted.warp_maps(image.shape) is maps and not maps[0].flags.writeable
    xs = np.arange(image.shape[1], dtype=np.float32)[None, :]
    ys = np.arange(image.shape[0], dtype=np.float32)[:, None]
    mx, my = GroundPrediction(matrix, 0.5, 2.0)(xs, ys)
    assert mx.tobytes() == maps[0].tobytes() and my.tobytes() == maps[1].tobytes()
    import cv2

    expected = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    assert np.array_equal(predicted.warp(image), expected)
    assert not np.array_equal(expected, image)
