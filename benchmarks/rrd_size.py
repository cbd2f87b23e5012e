"""Measure the size of the Rerun recording per analysed frame at default settings.

Runs the pipeline (layers on, default parameters: 640x480 input processed at 320x240) on a
synthetic textured sequence, writes it with ``RerunSink`` and prints bytes per frame: the
average over the whole file and the steady-state (marginal) cost of one more frame.

    python benchmarks/rrd_size.py                      # floor texture with 16 px detail
    python benchmarks/rrd_size.py --texture noise      # 8 px detail: worst case for JPEG
    python benchmarks/rrd_size.py --video ../shared/realdata/dashcam/solidWhiteRight.mp4
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import PipelineParams
from vpcli.core import FrameResult, Pipeline
from vpcli.sinks.rerun_rrd import JPEG_QUALITY, RerunSink

WIDTH, HEIGHT = 640, 480
FRAME_NS = 33_333_333
DETAIL_PX = {"floor": 16, "noise": 8}

Gray = npt.NDArray[np.uint8]


def synthetic_frames(count: int, *, detail_px: int, seed: int = 0) -> Iterator[Gray]:
    """Yield a floor texture moving down the image (forward motion) with two fixed boxes."""
    rng = np.random.default_rng(seed)
    w, h = WIDTH * 2, HEIGHT * 3
    coarse = rng.integers(0, 256, (h // detail_px + 2, w // detail_px + 2), dtype=np.uint8)
    floor = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    boxes = []
    for x, y, bw, bh in ((60, 100, 140, 200), (470, 160, 110, 150)):
        cells = rng.integers(0, 256, (bh // detail_px + 1, bw // detail_px + 1), dtype=np.uint8)
        boxes.append((x, y, cv2.resize(cells, (bw, bh), interpolation=cv2.INTER_CUBIC)))
    for i in range(count):
        top = HEIGHT * 2 - 4.0 * i  # 4 px per frame at 640x480, 2 px when processed
        shift = np.array([[1, 0, -WIDTH / 2], [0, 1, -top]], np.float32)
        frame = cv2.warpAffine(floor, shift, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR)
        noise = rng.normal(0.0, 2.0, frame.shape)
        frame = np.clip(frame + noise, 0, 255).astype(np.uint8)
        for x, y, box in boxes:
            frame[y : y + box.shape[0], x : x + box.shape[1]] = box
        yield frame


def video_frames(path: Path, count: int) -> Iterator[Gray]:
    """Yield up to count gray frames of a video, resized to 640x480."""
    capture = cv2.VideoCapture(str(path))
    try:
        for _ in range(count):
            ok, frame = capture.read()
            if not ok:
                return
            gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            small = cv2.resize(gray, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
            yield np.asarray(small, np.uint8)
    finally:
        capture.release()


def analyse(frames: Iterator[Gray]) -> list[FrameResult]:
    """Run the default pipeline with layers on the frames."""
    pipeline = Pipeline(PipelineParams(), layers=True)
    results = []
    for i, frame in enumerate(frames):
        result = pipeline.step(frame, frame_index=i, timestamp_ns=i * FRAME_NS)
        if result is not None:
            results.append(result)
    return results


def recording_size(results: list[FrameResult], folder: Path) -> int:
    """Write the results to a recording and return its size in bytes."""
    path = folder / f"size{len(results)}.rrd"
    with RerunSink(path, recording_name="rrd-size", params=PipelineParams()) as sink:
        for result in results:
            sink.write(result)
    return path.stat().st_size


def main(argv: list[str] | None = None) -> int:
    """Measure and print bytes per frame."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120, help="input frames (default 120)")
    parser.add_argument("--texture", choices=sorted(DETAIL_PX), default="floor")
    parser.add_argument("--video", type=Path, help="measure on a real video instead")
    args = parser.parse_args(argv)
    if args.video is not None:
        source = f"video {args.video}"
        results = analyse(video_frames(args.video, args.frames))
    else:
        detail = DETAIL_PX[args.texture]
        source = f"synthetic {args.texture} texture ({detail} px detail)"
        results = analyse(synthetic_frames(args.frames, detail_px=detail))
    if len(results) < 4:
        sys.stderr.write("too few analysed frames\n")
        return 1
    half = results[: len(results) // 2]
    with tempfile.TemporaryDirectory() as tmp:
        full = recording_size(results, Path(tmp))
        part = recording_size(half, Path(tmp))
    jpeg = np.mean(
        [
            len(cv2.imencode(".jpg", r.layers.image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1])
            for r in results
            if r.layers is not None
        ]
    )
    statuses = {s: sum(r.status.value == s for r in results) for s in ("ok", "no_plane")}
    h, w = results[0].layers.image.shape if results[0].layers is not None else (0, 0)
    lines = [
        f"source: {source}, input {WIDTH}x{HEIGHT}, processed {w}x{h}",
        f"analysed frames: {len(results)} ({statuses['ok']} ok, {statuses['no_plane']} no plane)",
        f"file: {full} bytes",
        f"bytes/frame (whole file): {full / len(results):.0f}",
        f"bytes/frame (marginal):   {(full - part) / (len(results) - len(half)):.0f}",
        f"  of which JPEG image (quality {JPEG_QUALITY}): {jpeg:.0f}",
    ]
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
