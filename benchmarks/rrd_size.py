"""Measure the size of the Rerun recording per analysed frame at default settings.

Runs the default pipeline (layers on) on a real video at its own size (the dashcam is
960x540, processed at 480x270) and on a clip rendered by the simulator at the same size,
writes each with ``RerunSink`` and prints bytes per frame: the average over the whole
file, the steady-state (marginal) cost of one more frame, what the JPEG image and the plane
PNG take of it, the same with ``--rrd-images-every``, and a JPEG quality sweep (bytes and
PSNR of the camera image) from which ``JPEG_QUALITY`` is chosen on the rendered clip.

    python benchmarks/rrd_size.py                       # both clips, markdown table
    python benchmarks/rrd_size.py --video ../shared/realdata/dashcam/solidWhiteRight.mp4
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from realdata import REALDATA  # the one definition of ../shared/realdata for benchmarks

from vpcli.config import PipelineParams
from vpcli.core import FrameResult, Pipeline
from vpcli.sinks import rerun_rrd
from vpcli.sinks.display import encode_jpeg
from vpcli.sinks.rerun_rrd import RerunSink, plane_png

FRAME_NS = 33_333_333
DASHCAM = REALDATA / "dashcam" / "solidWhiteRight.mp4"
QUALITIES = (40, 45, 50, 55, 60, 75)

Gray = npt.NDArray[np.uint8]


def rendered_frames(count: int, width: int = 960, height: int = 540) -> Iterator[Gray]:
    """Yield frames of the simulator driving towards boxes, at width x height."""
    from vpcli.sim.maps import CameraParams, EnvMap, Pose
    from vpcli.sim.render import Renderer

    mpp = 0.05
    occ = np.zeros((200, 200), bool)
    occ[0:4, :] = occ[-4:, :] = occ[:, 0:4] = occ[:, -4:] = True  # walls 10 m apart
    occ[90:110, 120:130] = True  # a box 1.5 m to the left ahead... and one to the right
    occ[120:135, 150:160] = True
    focal = 300.0 * width / 320.0
    env = EnvMap(
        name="rrd-size",
        occupied=occ,
        metres_per_pixel=mpp,
        start=Pose(2.0, 5.0, 0.0),
        camera=CameraParams(focal_px=focal, width_px=width, height_px=height),
    )
    renderer = Renderer(env)
    for i in range(count):
        yield renderer.render(Pose(2.0 + 0.04 * i, 5.0, 0.003 * i)).image


def video_frames(path: Path, count: int) -> Iterator[Gray]:
    """Yield up to count gray frames of a video at its own size."""
    capture = cv2.VideoCapture(str(path))
    try:
        for _ in range(count):
            ok, frame = capture.read()
            if not ok:
                return
            yield np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), np.uint8)
    finally:
        capture.release()


def analyse(frames: Iterator[Gray]) -> tuple[list[FrameResult], tuple[int, int]]:
    """Run the default pipeline with layers; return the results and the input size (w, h)."""
    pipeline = Pipeline(PipelineParams(), layers=True)
    results = []
    size = (0, 0)
    for i, frame in enumerate(frames):
        size = (frame.shape[1], frame.shape[0])
        result = pipeline.step(frame, frame_index=i, timestamp_ns=i * FRAME_NS)
        if result is not None:
            results.append(result)
    return results, size


def recording_size(results: list[FrameResult], folder: Path, images_every: int = 1) -> int:
    """Write the results to a recording and return its size in bytes."""
    path = folder / f"size{len(results)}-{images_every}.rrd"
    with RerunSink(
        path, recording_name="rrd-size", params=PipelineParams(), images_every=images_every
    ) as sink:
        for result in results:
            sink.write(result)
    return path.stat().st_size


def psnr_db(images: list[Gray], quality: int) -> float:
    """Return the PSNR of the JPEGs of images at a quality over all their pixels, dB."""
    squared = 0.0
    count = 0
    for image in images:
        decoded = np.asarray(
            cv2.imdecode(np.frombuffer(encode_jpeg(image, quality), np.uint8), 0), np.float64
        )
        squared += float(np.sum((decoded - image) ** 2))
        count += image.size
    mse = squared / count
    return 10 * math.log10(255.0**2 / mse) if mse > 0 else float("inf")


def whole_file_at(results: list[FrameResult], folder: Path, quality: int) -> float:
    """Return the whole-file bytes per frame with the camera JPEG at a quality."""
    default = rerun_rrd.JPEG_QUALITY
    rerun_rrd.JPEG_QUALITY = quality
    try:
        return recording_size(results, folder) / len(results)
    finally:
        rerun_rrd.JPEG_QUALITY = default


def measure(name: str, results: list[FrameResult], size: tuple[int, int]) -> tuple[str, str]:
    """Return the markdown rows of one clip: the sizes, and the JPEG quality sweep."""
    half = results[: len(results) // 2]
    # the JPEG and PNG columns are averaged over the frames the marginal cost covers
    images = [r.layers.image for r in results[len(half) :] if r.layers is not None]
    planes = [r.layers.dominant_plane for r in results[len(half) :] if r.layers is not None]
    marginal_n = len(results) - len(half)
    out: dict[int, tuple[float, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for every in (1, 5):
            full = recording_size(results, Path(tmp), every)
            part = recording_size(half, Path(tmp), every)
            out[every] = (full / len(results), (full - part) / marginal_n)
        sweep = [
            f"{whole_file_at(results, Path(tmp), q):,.0f} B, {psnr_db(images, q):.1f} dB"
            for q in QUALITIES
        ]
    jpeg = float(np.mean([len(encode_jpeg(i, rerun_rrd.JPEG_QUALITY)) for i in images]))
    png = float(np.mean([len(plane_png(p)) for p in planes]))
    ok = sum(r.status.value == "ok" for r in results)
    h, w = images[0].shape
    row = (
        f"| {name} | {size[0]}x{size[1]} → {w}x{h} | {len(results)} ({ok} ok) "
        f"| {out[1][0]:,.0f} | {out[1][1]:,.0f} | {jpeg:,.0f} | {png:,.0f} "
        f"| {out[1][1] - jpeg - png:,.0f} | {out[5][0]:,.0f} | {out[5][1]:,.0f} |"
    )
    return row, f"| {name} | {' | '.join(sweep)} |"


def main(argv: list[str] | None = None) -> int:
    """Measure and print a markdown table of bytes per frame."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=221, help="input frames (default 221)")
    parser.add_argument("--video", type=Path, help="measure only this video")
    args = parser.parse_args(argv)
    clips: list[tuple[str, Iterator[Gray]]] = []
    if args.video is not None:
        clips.append((f"video {args.video.name}", video_frames(args.video, args.frames)))
    else:
        if DASHCAM.exists():
            clips.append((f"dashcam {DASHCAM.name}", video_frames(DASHCAM, args.frames)))
        clips.append(("rendered clip (simulator)", rendered_frames(args.frames)))
    rows: list[str] = []
    sweeps: list[str] = []
    for name, frames in clips:
        results, size = analyse(frames)
        if len(results) < 4:
            sys.stderr.write(f"{name}: too few analysed frames\n")
            return 1
        row, sweep = measure(name, results, size)
        rows.append(row)
        sweeps.append(sweep)
    lines = [
        f"Bytes per analysed frame, JPEG_QUALITY = {rerun_rrd.JPEG_QUALITY}:",
        "",
        "| clip | input → processed | frames | whole file | marginal | JPEG | plane PNG "
        "| fields, arrow, plots | whole file, images every 5 | marginal, images every 5 |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "Whole-file bytes per frame and PSNR of the camera image by JPEG quality:",
        "",
        "| clip | " + " | ".join(f"q{q}" for q in QUALITIES) + " |",
        "|---|" + "---|" * len(QUALITIES),
        *sweeps,
    ]
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
