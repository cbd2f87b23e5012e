"""Speed and memory benchmark of ``vpcli analyze`` against decode, flow and a baseline.

Renders a deterministic 640x480 H.264 clip (a textured floor seen by a forward-moving,
gently turning camera, with boxes standing on it), then measures in one run, as frames/s
(median of ``--repeats`` runs, each over the whole clip):

1. decode only (PyAV, gray): the limit for any tool;
2. decode plus the default optical flow (DIS at the default preset and scale): the floor
   for any implementation of the method; the other DIS presets are measured too;
3. ``vpcli analyze`` writing CSV and MCAP (``-q --no-rrd``);
4. ``vpcli analyze`` writing every output (``-q --layers``: CSV, MCAP with the plane, .rrd);
5. a baseline in the style of public implementations: Farneback flow at full resolution,
   affine RANSAC on a grid, numpy at full resolution for the rest;

and the peak memory (max RSS) of ``vpcli analyze`` with every output on the clip and on a
clip ten times longer. It prints a table and writes ``benchmarks-speed.md`` and
``benchmarks-speed.png`` into ``--out``.

    python benchmarks/speed.py --out docs                 # the full run (several minutes)
    python benchmarks/speed.py --frames 20 --repeats 1 --no-memory --out /tmp/b   # smoke test
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import av
import cv2
import numpy as np
import numpy.typing as npt

sys.path.insert(0, str(Path(__file__).resolve().parent))
import speed_batch

WIDTH, HEIGHT = 640, 480
FPS = 30
FOCAL_PX = 400.0
CAMERA_HEIGHT_M = 0.4
PITCH_RAD = math.radians(45.0)
SPEED_M_PER_FRAME = 0.01
TEXTURE_PX = 1024
TEXTURE_MPP = 0.005
OBSTACLE_PERIOD_M = 1.5
CRF = 18
CLIP_VERSION = 1

NOTES_MARKER = "<!-- notes below are kept when speed.py rewrites this file -->"

REAL_CLIP = (
    Path(__file__).resolve().parents[2] / "shared" / "realdata" / "dashcam" / "solidWhiteRight.mp4"
)
"""The real footage measured beside the rendered clip when it is there (a highway dashcam,
960x540, 220 frames at 25 Hz; ../shared/realdata/README.md)."""

REAL_ROWS = (
    ("flow_real", "6. real dashcam: decode + default flow"),
    ("csv_mcap_real", "7. real dashcam: vpcli analyze, CSV + MCAP"),
    ("csv_mcap_real_usac", "8. real dashcam: analyze CSV + MCAP, --set plane.robust_method=usac"),
)
"""The rows of the real clip: key and label."""

Gray = npt.NDArray[np.uint8]
F64 = npt.NDArray[np.float64]


# ---------------------------------------------------------------------------------------
# The clip


def periodic_texture(size: int, *, seed: int, features_px: tuple[float, ...]) -> Gray:
    """Return a tileable band-limited noise texture (sum of octaves), uint8 full contrast."""
    rng = np.random.default_rng(seed)
    f = np.fft.fftfreq(size)
    radius2 = f[:, None] ** 2 + f[None, :] ** 2
    total = np.zeros((size, size), np.float64)
    for i, feature in enumerate(features_px):
        spectrum = np.fft.fft2(rng.standard_normal((size, size)))
        sigma = 1.0 / (2.0 * math.pi * feature)
        band = np.real(np.fft.ifft2(spectrum * np.exp(-radius2 / (2.0 * sigma * sigma))))
        total += band / band.std() * (0.8**i)
    lo, hi = np.percentile(total, (1, 99))
    scaled = np.clip((total - lo) / (hi - lo) * 255.0, 0, 255)
    return np.asarray(scaled, np.uint8)


@dataclass(frozen=True)
class Box:
    """The front face of a box on the floor: x centre, z distance, width, height (metres)."""

    x_m: float
    z_m: float
    width_m: float
    height_m: float
    texture: int


def boxes_near(z_m: float) -> list[Box]:
    """Return the boxes from just behind to well ahead of a camera at z, far ones first."""
    first = math.floor(z_m / OBSTACLE_PERIOD_M)
    out = []
    for k in range(first + 3, first - 1, -1):
        rng = np.random.default_rng(1000 + k)
        side = 1.0 if k % 2 else -1.0
        out.append(
            Box(
                x_m=side * float(rng.uniform(0.15, 0.3)),
                z_m=(k + 0.5) * OBSTACLE_PERIOD_M + float(rng.uniform(-0.2, 0.2)),
                width_m=float(rng.uniform(0.25, 0.4)),
                height_m=float(rng.uniform(0.25, 0.5)),
                texture=k % 3,
            )
        )
    return out


class Camera:
    """A pinhole camera CAMERA_HEIGHT_M above the floor, pitched down by PITCH_RAD."""

    def __init__(self, x_m: float, z_m: float, yaw_rad: float) -> None:
        self.x_m, self.z_m = x_m, z_m
        self.forward = np.array([math.sin(yaw_rad), 0.0, math.cos(yaw_rad)])
        self.right = np.array([math.cos(yaw_rad), 0.0, -math.sin(yaw_rad)])

    def project(self, points: F64) -> tuple[F64, F64]:
        """Return image points (N, 2) and depths (N,) of world points (N, 3), y up."""
        d = points - np.array([self.x_m, CAMERA_HEIGHT_M, self.z_m])
        xr, yu, zf = d @ self.right, d[:, 1], d @ self.forward
        c, s = math.cos(PITCH_RAD), math.sin(PITCH_RAD)
        zc = zf * c - yu * s
        yc = -(yu * c + zf * s)
        u = FOCAL_PX * xr / zc + (WIDTH - 1) / 2.0
        v = FOCAL_PX * yc / zc + (HEIGHT - 1) / 2.0
        return np.stack([u, v], axis=1), zc

    def floor_point(self, ahead_m: float, side_m: float) -> F64:
        """Return the floor point ahead and to the side of the camera, world coordinates."""
        p = ahead_m * self.forward + side_m * self.right
        return np.array([self.x_m + p[0], 0.0, self.z_m + p[2]])


class ClipRenderer:
    """Renders the drive frame by frame: warped tileable floor, then boxes far to near."""

    def __init__(self, seed: int = 0) -> None:
        self.floor = periodic_texture(TEXTURE_PX, seed=seed, features_px=(2.0, 6.0, 18.0))
        self.box_textures = [
            periodic_texture(256, seed=seed + 1 + t, features_px=(2.0, 6.0)) for t in range(3)
        ]

    def frame(self, camera: Camera) -> Gray:
        """Return the gray image the camera sees."""
        period = TEXTURE_PX * TEXTURE_MPP
        x0 = period * math.floor(camera.x_m / period)
        z0 = period * math.floor(camera.z_m / period)
        world = np.array(
            [
                camera.floor_point(a, s)
                for a, s in ((0.15, -0.5), (0.15, 0.5), (2.5, 1.5), (2.5, -1.5))
            ]
        )
        image_pts, _ = camera.project(world)
        tex_pts = np.stack([(world[:, 0] - x0), (world[:, 2] - z0)], axis=1) / TEXTURE_MPP
        h = cv2.getPerspectiveTransform(tex_pts.astype(np.float32), image_pts.astype(np.float32))
        out = np.asarray(
            cv2.warpPerspective(
                self.floor, h, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP
            ),
            np.uint8,
        )
        for box in boxes_near(camera.z_m):
            self._draw_box(out, camera, box)
        return out

    def _draw_box(self, out: Gray, camera: Camera, box: Box) -> None:
        """Draw the textured front face of a box over the image, if it is in front."""
        x1, x2 = box.x_m - box.width_m / 2, box.x_m + box.width_m / 2
        corners = np.array(
            [
                [x1, box.height_m, box.z_m],
                [x2, box.height_m, box.z_m],
                [x2, 0.0, box.z_m],
                [x1, 0.0, box.z_m],
            ]
        )
        image_pts, depth = camera.project(corners)
        if depth.min() < 0.05:
            return
        tex = self.box_textures[box.texture]
        tw, th = box.width_m / TEXTURE_MPP, box.height_m / TEXTURE_MPP
        tex_pts = np.array([[0, 0], [tw, 0], [tw, th], [0, th]], np.float32)
        h = cv2.getPerspectiveTransform(tex_pts, image_pts.astype(np.float32))
        crop = np.ascontiguousarray(tex[: math.ceil(th) + 1, : math.ceil(tw) + 1])
        cv2.warpPerspective(
            crop,
            h,
            (WIDTH, HEIGHT),
            dst=out,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )


def drive(count: int, seed: int = 0) -> Iterator[Gray]:
    """Yield the frames of the drive: forward at SPEED_M_PER_FRAME, yaw swinging gently."""
    renderer = ClipRenderer(seed)
    x = z = 0.0
    for i in range(count):
        yaw = 0.15 * math.sin(2.0 * math.pi * i / 240.0)
        yield renderer.frame(Camera(x, z, yaw))
        x += SPEED_M_PER_FRAME * math.sin(yaw)
        z += SPEED_M_PER_FRAME * math.cos(yaw)


def make_clip(path: Path, count: int, seed: int = 0) -> Path:
    """Write the drive of ``count`` frames as a 640x480 H.264 mp4 (cached by name)."""
    if path.is_file():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    with av.open(str(part), "w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=FPS)
        stream.width, stream.height = WIDTH, HEIGHT
        stream.pix_fmt = "yuv420p"
        stream.options = {"crf": str(CRF)}
        for image in drive(count, seed=seed):
            frame = av.VideoFrame.from_ndarray(image, format="gray")
            container.mux(stream.encode(frame.reformat(format="yuv420p")))
        container.mux(stream.encode(None))
    part.replace(path)
    return path


# ---------------------------------------------------------------------------------------
# The measurements


def decode_frames(path: Path, limit: int | None = None) -> Iterator[Gray]:
    """Yield the gray frames of a video as ``vpcli analyze`` reads them (PyAV, threaded)."""
    from vpcli.sources.video import VideoSource

    with VideoSource(path) as source:
        for n, frame in enumerate(source):
            if limit is not None and n >= limit:
                return
            yield frame.image


def run_decode(path: Path) -> int:
    """Decode every frame; return the count."""
    return sum(1 for _ in decode_frames(path))


def run_decode_flow(path: Path, preset: str, limit: int | None = None) -> int:
    """Decode, scale as the default pipeline does, and compute the DIS flow of each pair.

    With the default flow confidence (``confidence.fb_check``) the pipeline estimates the
    flow both ways per pair, and so does this baseline: "decode + its flow".
    """
    from vpcli.config import FlowParams, PipelineParams
    from vpcli.core.flow import make_flow

    defaults = PipelineParams()
    flow = make_flow(FlowParams(method="dis", dis_preset=preset))  # type: ignore[arg-type]
    scale = defaults.frames.scale
    prev: Gray | None = None
    n = 0
    for gray in decode_frames(path, limit):
        cur = np.asarray(
            cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA), np.uint8
        )
        if prev is not None:
            flow(cur, prev)
            if defaults.confidence.fb_check:
                flow(prev, cur)
        prev = cur
        n += 1
    return n


def run_analyze(path: Path, out: Path, options: list[str]) -> int:
    """Run ``vpcli analyze`` in this process through the Typer app; return frames read."""
    import json

    from typer.testing import CliRunner

    from vpcli.cli import app

    args = ["analyze", str(path), "-q", "--force", "--out", str(out), *options]
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    if result.exit_code != 0:
        raise RuntimeError(f"vpcli {' '.join(args)} failed: {result.output}")
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    return int(summary["frames_read"])


def baseline_force(
    flow: npt.NDArray[np.float32], xs: F64, ys: F64, *, sigma_px: float, tolerance_px: float
) -> tuple[float, float]:
    """Return the control force from a full-resolution flow, in plain numpy (the baseline)."""
    h, w = xs.shape
    step = 8
    gy, gx = np.mgrid[step // 2 : h : step, step // 2 : w : step]
    src = np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)
    dst = src + flow[gy.ravel(), gx.ravel()]
    m, _inliers = cv2.estimateAffine2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=1.0)
    if m is None:
        return 0.0, 0.0
    ux = m[0, 0] * xs + m[0, 1] * ys + m[0, 2] - xs
    uy = m[1, 0] * xs + m[1, 1] * ys + m[1, 2] - ys
    residual = np.sqrt((flow[..., 0] - ux) ** 2 + (flow[..., 1] - uy) ** 2)
    plane = (residual < tolerance_px).astype(np.float64)
    smooth = cv2.GaussianBlur(plane, (0, 0), sigma_px)
    grad_y, grad_x = np.gradient(smooth)
    px = grad_x - ux * plane
    py = grad_y - uy * plane
    return float(px.mean()), float(py.mean())


def run_baseline(path: Path, out: Path, limit: int | None) -> int:
    """Decode, Farneback at full resolution, affine RANSAC, numpy potential; write a CSV."""
    import csv

    prev: Gray | None = None
    xs = ys = np.zeros((0, 0))
    n = 0
    with (out / "baseline.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frame", "force_x", "force_y", "theta_rad"])
        for gray in decode_frames(path, limit):
            if prev is not None:
                if xs.shape != gray.shape:
                    ys, xs = np.mgrid[0 : gray.shape[0], 0 : gray.shape[1]].astype(np.float64)
                flow = np.asarray(
                    cv2.calcOpticalFlowFarneback(prev, gray, None, 0.5, 3, 15, 3, 5, 1.2, 0),
                    np.float32,
                )
                fx, fy = baseline_force(flow, xs, ys, sigma_px=24.0, tolerance_px=1.0)
                writer.writerow([n, fx, fy, math.atan2(-fx, -fy)])
            prev = gray
            n += 1
    return n


@dataclass
class Row:
    """One measured configuration: a key, a label, frames/s of every repeat."""

    key: str
    label: str
    rates: list[float]
    cpu_ms: list[float] = field(default_factory=list)
    """Per repeat: the process's CPU time per frame (every thread), in milliseconds."""

    @property
    def median(self) -> float:
        """Median frames/s."""
        return statistics.median(self.rates)

    @property
    def cpu_ms_per_frame(self) -> float:
        """Median CPU milliseconds per frame (nan when not measured)."""
        return statistics.median(self.cpu_ms) if self.cpu_ms else math.nan

    @property
    def cores_busy(self) -> float:
        """CPU time over wall time at the medians: how many cores the run kept busy."""
        return self.cpu_ms_per_frame / self.ms_per_frame

    @property
    def ms_per_frame(self) -> float:
        """Milliseconds per frame at the median rate."""
        return 1000.0 / self.median if self.median > 0 else math.inf


def timed(fn: Callable[[], int]) -> tuple[float, float]:
    """Return frames/s and CPU ms per frame of one call of fn (which returns its frames)."""
    started, cpu = time.perf_counter(), time.process_time()
    frames = fn()
    wall_s, cpu_s = time.perf_counter() - started, time.process_time() - cpu
    return frames / wall_s, 1000.0 * cpu_s / max(1, frames)


def measure(
    clip: Path,
    work: Path,
    *,
    repeats: int,
    baseline_frames: int | None,
    log: Callable[[str], None],
    real: Path | None = None,
    real_frames: int | None = None,
) -> list[Row]:
    """Measure every configuration, interleaved: repeat k of each runs before repeat k+1.

    ``real``: a real clip measured too (decode + flow, analyze at the defaults and with the
    ``usac`` estimator), over its first ``real_frames`` frames (None: all).
    """
    from vpcli.config import DIS_PRESETS, PipelineParams

    default = PipelineParams().flow.dis_preset
    out = work / "run"
    out.mkdir(parents=True, exist_ok=True)
    configs: list[tuple[str, str, Callable[[], int]]] = [
        ("decode", "1. decode only (PyAV, gray)", lambda: run_decode(clip)),
        (
            "flow",
            f"2. decode + default flow (DIS {default}, both ways for the confidence check)",
            lambda: run_decode_flow(clip, default),
        ),
        (
            "csv_mcap",
            "3. vpcli analyze, CSV + MCAP (-q --no-rrd)",
            lambda: run_analyze(clip, out, ["--no-rrd"]),
        ),
        (
            "all",
            "4. vpcli analyze, all outputs (-q --layers)",
            lambda: run_analyze(clip, out, ["--layers"]),
        ),
        (
            "baseline",
            "5. baseline: Farneback full-res, affine RANSAC, numpy",
            lambda: run_baseline(clip, out, baseline_frames),
        ),
    ]
    for preset in DIS_PRESETS:
        if preset == default:
            continue
        configs.append(
            (
                f"flow_{preset}",
                f"   decode + DIS {preset}",
                lambda p=preset: run_decode_flow(clip, p),  # type: ignore[misc]
            )
        )
        configs.append(
            (
                f"csv_mcap_{preset}",
                f"   analyze CSV + MCAP, --dis-preset {preset}",
                lambda p=preset: run_analyze(clip, out, ["--no-rrd", "--dis-preset", p]),  # type: ignore[misc]
            )
        )
        configs.append(
            (
                f"all_{preset}",
                f"   analyze all outputs, --dis-preset {preset}",
                lambda p=preset: run_analyze(clip, out, ["--layers", "--dis-preset", p]),  # type: ignore[misc]
            )
        )
    if real is not None:
        limit = [] if real_frames is None else ["--max-frames", str(real_frames)]
        runs: tuple[Callable[[], int], ...] = (
            lambda: run_decode_flow(real, default, real_frames),
            lambda: run_analyze(real, out, ["--no-rrd", *limit]),
            lambda: run_analyze(
                real, out, ["--no-rrd", "--set", "plane.robust_method=usac", *limit]
            ),
        )
        configs += [(key, label, fn) for (key, label), fn in zip(REAL_ROWS, runs, strict=True)]
    rows = [Row(key, label, []) for key, label, _ in configs]
    run_analyze(clip, out, ["--layers", "--max-frames", "5"])  # warm up imports and caches
    for k in range(repeats):
        for row, (_key, _label, fn) in zip(rows, configs, strict=True):
            rate, cpu_ms = timed(fn)
            row.rates.append(rate)
            row.cpu_ms.append(cpu_ms)
            log(
                f"repeat {k + 1}/{repeats}  {row.label.strip():55s} {rate:8.1f} frames/s "
                f"{cpu_ms:6.1f} CPU ms/frame"
            )
    return rows


def peak_rss_mib(clip: Path, out: Path, options: list[str]) -> float:
    """Run ``vpcli analyze`` in a fresh child process; return its peak resident memory in MiB."""
    args = [sys.executable, "-m", "vpcli", "analyze", str(clip), "-q", "--force"]
    child = subprocess.Popen([*args, "--out", str(out), *options], stdout=subprocess.DEVNULL)
    _pid, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} exited with {child.returncode}")
    return usage.ru_maxrss / 1024.0  # kilobytes on Linux


# ---------------------------------------------------------------------------------------
# The report


def machine() -> list[tuple[str, str]]:
    """Describe the machine and the library versions."""
    import mcap
    import rerun

    cpu = platform.processor() or "unknown"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    ram = "unknown"
    with contextlib.suppress(OSError, ValueError, IndexError):
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                ram = f"{int(line.split()[1]) / 1024 / 1024:.1f} GiB"
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = " / ".join(f"{v:.2f}" for v in os.getloadavg())
    return [
        ("CPU", f"{cpu}, {cores} cores usable ({os.cpu_count()} online)"),
        ("RAM", ram),
        ("OS", f"{platform.system()} {platform.release()}"),
        ("Python", platform.python_version()),
        (
            "libraries",
            f"numpy {np.__version__}, opencv {cv2.__version__}, av {av.__version__}, "
            f"rerun-sdk {rerun.__version__}, mcap {getattr(mcap, '__version__', '?')}",
        ),
        ("load average at start (1/5/15 min)", load),
    ]


RATIOS = (
    ("3/2  analyze CSV+MCAP / decode+flow", "csv_mcap", "flow", 0.7),
    ("4/2  analyze all outputs / decode+flow", "all", "flow", 0.5),
    ("4/5  analyze all outputs / baseline", "all", "baseline", 5.0),
)
"""The ratios the issue asks for: name, the faster-is-better row over the reference row,
and the target."""


def ratios(rows: list[Row]) -> list[tuple[str, float, float]]:
    """Return (name, value, target) of the ratios the issue asks for, of the median rates."""
    by = {r.key: r.median for r in rows}
    return [(name, by[top] / by[bottom], target) for name, top, bottom, target in RATIOS]


def paired_ratios(rows: list[Row]) -> list[list[float]]:
    """Return, per ratio of :data:`RATIOS`, its value in each repeat.

    The rows of one repeat run one after the other (``measure``), so each repeat's ratio
    compares two runs a few seconds apart: a machine whose speed drifts between repeats
    moves both alike.
    """
    by = {r.key: r.rates for r in rows}
    return [
        [a / b for a, b in zip(by[top], by[bottom], strict=True)] for _, top, bottom, _ in RATIOS
    ]


def preset_table(rows: list[Row]) -> str:
    """Return the Markdown table of the ratios at each DIS preset, each to its own floor."""
    from vpcli.config import DIS_PRESETS, PipelineParams

    default = PipelineParams().flow.dis_preset
    by = {r.key: r.median for r in rows}
    lines = [
        "| DIS preset | decode+flow | analyze CSV+MCAP | analyze all | 3/2 | 4/2 | 4/5 |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for preset in DIS_PRESETS:
        suffix = "" if preset == default else f"_{preset}"
        if f"flow{suffix}" not in by:
            continue
        floor, three, four = by[f"flow{suffix}"], by[f"csv_mcap{suffix}"], by[f"all{suffix}"]
        name = f"{preset} (default)" if preset == default else preset
        lines.append(
            f"| {name} | {floor:.1f} | {three:.1f} | {four:.1f} | {three / floor:.2f} | "
            f"{four / floor:.2f} | {four / by['baseline']:.1f} |"
        )
    return "\n".join(lines)


def table(rows: list[Row]) -> str:
    """Return the Markdown table of the measurements."""
    by = {r.key: r.median for r in rows}
    lines = [
        "| configuration | frames/s (median) | ms/frame | CPU ms/frame | cores busy | "
        "of decode+flow | runs (frames/s) |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        runs = ", ".join(f"{v:.0f}" for v in r.rates)
        lines.append(
            f"| {r.label.strip()} | {r.median:.1f} | {r.ms_per_frame:.2f} | "
            f"{r.cpu_ms_per_frame:.2f} | {r.cores_busy:.2f} | "
            f"{r.median / by['flow']:.2f} | {runs} |"
        )
    return "\n".join(lines)


CHART_COLOURS = {"decode": "#9e9e9e", "flow": "#3c82b4", "baseline": "#c83c3c"}
"""Bar colours by the first word of a row's key; every other row is a vpcli analyze run."""
CHART_KINDS = {
    "decode": "decoding only",
    "flow": "decoding and optical flow",
    "baseline": "plain OpenCV baseline",
    "analyze": "vpcli analyze",
}


def rows_from_report(text: str) -> list[Row]:
    """Return the rows of the frames/s table of a written report (to redraw its chart)."""
    rows: list[Row] = []
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| configuration |"))
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        label = cells[0]
        if label.startswith("1."):
            key = "decode"
        elif "baseline" in label:
            key = "baseline"
        elif label.startswith(("2.", "decode +")):
            key = "flow"
        else:
            key = "analyze"
        rows.append(Row(key, label, [float(x) for x in cells[-1].split(",")]))
    return rows


def chart(rows: list[Row], path: Path) -> None:
    """Draw a horizontal bar chart of the median frames/s with matplotlib and write a PNG."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    fig = Figure(figsize=(11, 0.42 * len(rows) + 1.6), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    kinds = [
        r.key.split("_")[0] if r.key.split("_")[0] in CHART_COLOURS else "analyze" for r in rows
    ]
    colours = [CHART_COLOURS.get(k, "#4caf50") for k in kinds]
    y = list(range(len(rows)))
    ax.barh(y, [r.median for r in rows], color=colours, height=0.7)
    for i, r in enumerate(rows):
        ax.annotate(
            f"{r.median:.0f}",
            (r.median, i),
            xytext=(4, 0),
            textcoords="offset points",
            va="center",
            fontsize=8,
        )
    ax.set_yticks(y, [r.label.strip() for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, max(r.median for r in rows) * 1.12)
    ax.grid(True, axis="x", color="#e4e4e4", lw=0.7)
    ax.set_axisbelow(True)
    runs = len(rows[0].rates) if rows else 0
    real = any(r.key in dict(REAL_ROWS) for r in rows)
    clips = "640x480 H.264 clip" + ("; rows 6-8: the real dashcam" if real else "")
    ax.set_xlabel(f"frames per second (median of {runs} runs; {clips})")
    ax.set_title("Speed of each stage and setting")
    present = list(dict.fromkeys(kinds))
    ax.legend(
        handles=[
            Patch(color=CHART_COLOURS.get(k, "#4caf50"), label=CHART_KINDS[k]) for k in present
        ],
        loc="lower right",
        fontsize=8,
    )
    fig.savefig(path)


def report(
    rows: list[Row],
    memory: list[tuple[str, int, float]],
    *,
    frames: int,
    repeats: int,
    baseline_frames: int | None,
    command: str,
    started: list[tuple[str, str]],
) -> str:
    """Return the Markdown report."""
    parts = [
        "# Speed and memory benchmark",
        "",
        f"Measured with `{command}` (`benchmarks/speed.py`). The clip is rendered by the script:",
        f"{frames} frames of 640x480 H.264 (libx264, crf {CRF}, {FPS} frames/s) of a textured",
        "floor seen by a camera driving forward and swinging its heading, with boxes standing",
        "on the floor. Every configuration runs over the whole clip"
        + (
            f" (the baseline over its first {baseline_frames} frames: it is slow)"
            if baseline_frames is not None and baseline_frames < frames
            else ""
        )
        + f"; the {repeats} repeats are interleaved (repeat k of every configuration",
        "before repeat k+1), so the load of the shared machine affects them alike. Rows 3 and 4",
        "run the real command (the Typer app in this process, whole run: open, analyse, write,",
        "finalise) at default parameters (DIS medium at scale 0.5: 320x240).",
        "",
        "## Machine",
        "",
        "| | |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in started],
        "",
        "## Frames per second",
        "",
        table(rows),
        "",
        "CPU ms/frame: the process's CPU time (every thread, `time.process_time`) over the",
        "frames, the median of the repeats; cores busy: CPU time over wall time. A run that",
        "keeps every usable core busy is bound by its work per frame: more threads cannot",
        "make it faster, only less work can (the flow's own threads included).",
        "",
        "![frames per second](benchmarks-speed.png)",
        "",
        "## Ratios",
        "",
        "| ratio | of the medians | paired: median of the repeats | each repeat | target | |",
        "|---|---:|---:|---|---:|---|",
    ]
    for (name, value, target), each in zip(ratios(rows), paired_ratios(rows), strict=True):
        paired = statistics.median(each)
        verdict = "met" if min(value, paired) >= target else "NOT met"
        runs = ", ".join(f"{v:.2f}" for v in each)
        parts.append(
            f"| {name} | {value:.2f} | {paired:.2f} | {runs} | >= {target:g} | {verdict} |"
        )
    parts += [
        "",
        "Of the medians: the median rate of one row over that of the other. Paired: the",
        "ratio within each repeat (its two runs a few seconds apart), then the median of",
        "those. A target is met when both are at or above it.",
    ]
    keyed = {r.key: r for r in rows}
    flow, three = keyed["flow"], keyed["csv_mcap"]
    parts += [
        "",
        f"CPU time per frame: decode + flow {flow.cpu_ms_per_frame:.1f} ms "
        f"({flow.cores_busy:.2f} cores busy), analyze with CSV + MCAP "
        f"{three.cpu_ms_per_frame:.1f} ms ({three.cores_busy:.2f} cores busy): the work "
        f"outside the flow is {three.cpu_ms_per_frame - flow.cpu_ms_per_frame:.1f} ms of CPU "
        "a frame. Where both runs keep the cores busy, 3/2 rises only with less of that work.",
        "",
        "The same ratios at each DIS preset, each against decode plus its own flow (the",
        "preset is the main cost of the whole run: a quality trade-off, see parameters.md):",
        "",
        preset_table(rows),
    ]
    parts += real_section(rows)
    if memory:
        parts += [
            "",
            "## Peak memory of `vpcli analyze` (all outputs)",
            "",
            "Maximum resident set size of a fresh `python -m vpcli analyze CLIP -q --layers`",
            "child process (`os.wait4`).",
            "",
            "| clip | frames | peak RSS (MiB) |",
            "|---|---:|---:|",
        ]
        for name, n, mib in memory:
            parts.append(f"| {name} | {n} | {mib:.1f} |")
        growth = memory[-1][2] / memory[0][2] - 1.0
        verdict = "met" if growth <= 0.10 else "NOT met"
        parts += [
            "",
            f"Growth with a 10x longer clip: {growth * 100:+.1f} % (target <= +10 %: {verdict}).",
        ]
    return "\n".join(parts) + "\n"


def real_section(rows: list[Row]) -> list[str]:
    """Return the report's lines on the real clip (none when it was not measured)."""
    keyed = {r.key: r for r in rows}
    if not all(key in keyed for key, _ in REAL_ROWS):
        return []
    flow = keyed[REAL_ROWS[0][0]]
    lines = [
        "",
        "## On real footage",
        "",
        f"Rows 6 to 8 run the real highway dashcam clip (`{REAL_CLIP.name}` of ../shared/realdata,",
        "960x540 at 25 Hz, processed at 480x270) in the same interleaved repeats. Few of its",
        "flow samples fit any one plane, so the robust fits take longer than on the rendered clip.",
        "No target is set on it; the ratios are those of row 3 on the rendered clip:",
        "",
        "| analyze CSV + MCAP | over decode + flow, of the medians | paired "
        "| CPU outside the flow (ms/frame) |",
        "|---|---:|---:|---:|",
    ]
    for key, label in REAL_ROWS[1:]:
        row = keyed[key]
        paired = statistics.median(a / b for a, b in zip(row.rates, flow.rates, strict=True))
        outside = row.cpu_ms_per_frame - flow.cpu_ms_per_frame
        name = label.split(": ", 1)[1]
        lines.append(f"| {name} | {row.median / flow.median:.2f} | {paired:.2f} | {outside:.1f} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Parse options, make the clips, measure, print and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600, help="frames of the clip (600)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of each configuration (3)")
    parser.add_argument(
        "--baseline-frames", type=int, default=None, help="frames of the baseline run (all)"
    )
    parser.add_argument("--out", type=Path, default=Path("docs"), help="folder of the report")
    parser.add_argument(
        "--workdir",
        type=Path,
        default=Path(tempfile.gettempdir()) / "vpcli-speed-bench",
        help="folder of the clips (cached) and the runs",
    )
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-memory runs")
    parser.add_argument(
        "--no-real", action="store_true", help="skip the real dashcam clip (../shared/realdata)"
    )
    parser.add_argument(
        "--real-frames", type=int, default=None, help="frames of the real clip measured (all)"
    )
    parser.add_argument("--note", default="", help="a line on the code measured, for the report")
    parser.add_argument("--batch", action="store_true", help="also measure vpcli batch")
    parser.add_argument(
        "--only-batch", action="store_true", help="measure only vpcli batch (keep the rest)"
    )
    parser.add_argument("--batch-frames", type=int, default=300, help="frames per batch clip")
    parser.add_argument("--batch-repeats", type=int, default=2, help="repeats of the batch runs")
    parser.add_argument("--no-dask", action="store_true", help="skip the Dask cluster runs")
    parser.add_argument(
        "--chart-only",
        action="store_true",
        help="redraw benchmarks-speed.png from the table of benchmarks-speed.md in --out",
    )
    args = parser.parse_args(argv)
    if args.chart_only:
        report_md = (args.out / "benchmarks-speed.md").read_text(encoding="utf-8")
        chart(rows_from_report(report_md), args.out / "benchmarks-speed.png")
        return 0
    if args.only_batch:
        return only_batch(args, argv)
    command = "python benchmarks/speed.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    started = machine()
    import vpcli

    started.append(("vpcli measured", f"{vpcli.__version__} from {Path(vpcli.__file__).parent}"))
    if args.note:
        started.append(("code", args.note))

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    work: Path = args.workdir
    log(f"rendering the {args.frames}-frame clip into {work} (cached)")
    clip = make_clip(work / f"drive-v{CLIP_VERSION}-{args.frames}.mp4", args.frames)
    real = None if args.no_real or not REAL_CLIP.is_file() else REAL_CLIP
    if real is None and not args.no_real:
        log(f"no real clip at {REAL_CLIP}: rows 6 to 8 are left out")
    rows = measure(
        clip,
        work,
        repeats=args.repeats,
        baseline_frames=args.baseline_frames,
        log=log,
        real=real,
        real_frames=args.real_frames,
    )
    memory: list[tuple[str, int, float]] = []
    if not args.no_memory:
        long_frames = args.frames * 10
        log(f"rendering the {long_frames}-frame clip (cached)")
        long_clip = make_clip(work / f"drive-v{CLIP_VERSION}-{long_frames}.mp4", long_frames)
        for name, path, n in (("clip", clip, args.frames), ("clip x10", long_clip, long_frames)):
            mib = peak_rss_mib(path, work / "memory", ["--layers"])
            log(f"peak RSS {name}: {mib:.1f} MiB")
            memory.append((name, n, mib))
    text = report(
        rows,
        memory,
        frames=args.frames,
        repeats=args.repeats,
        baseline_frames=args.baseline_frames,
        command=command.strip(),
        started=started,
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    md = out / "benchmarks-speed.md"
    old = md.read_text(encoding="utf-8") if md.is_file() else ""
    if NOTES_MARKER in old:  # keep the hand-written notes below the marker
        text += "\n" + old[old.index(NOTES_MARKER) :]
    batch_text = batch_section(args, log) if args.batch else speed_batch.kept_section(old)
    if batch_text:
        text = speed_batch.splice(text, batch_text)
    md.write_text(text, encoding="utf-8")
    chart(rows, out / "benchmarks-speed.png")
    print(text)
    return 0


def batch_section(args: argparse.Namespace, log: Callable[[str], None]) -> str:
    """Measure vpcli batch (benchmarks/speed_batch.py) and return its Markdown section."""
    return speed_batch.measure_batch(
        args.workdir / "batch",
        frames=args.batch_frames,
        repeats=args.batch_repeats,
        dask=not args.no_dask,
        log=log,
    )


def only_batch(args: argparse.Namespace, argv: list[str] | None) -> int:
    """Measure only the batch section and splice it into the existing report."""

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    command = "python benchmarks/speed.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    text = batch_section(args, log)
    text = text.replace(
        "## `vpcli batch`: scaling on this machine\n",
        f"## `vpcli batch`: scaling on this machine\n\nMeasured with `{command.strip()}`.\n",
    )
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    md = out / "benchmarks-speed.md"
    old = md.read_text(encoding="utf-8") if md.is_file() else ""
    md.write_text(speed_batch.splice(old, text), encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
