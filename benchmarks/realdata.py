"""Quality of the dominant plane on real footage (../shared/realdata), with overlay pictures.

Measures, per setting (the defaults and the paper's method, docs/paper.toml):
- CamVid 0016E5 dev frames: IoU of the plane against the ground mask (road and pavement) and
  against the road mask, per frame and as the mean;
- the highway dashcam: the share of plane in the lane polygon ahead and in the sky box;
- the OpenBot indoor log: the share of plane in the lower half of each frame (all floor) and
  in the top eight rows (wall);
- on CamVid and the dashcam, whether the chosen motion is the ground's: the share of corners
  tracked (Lucas-Kanade, forward-backward checked) from known ground that the ground's
  homography takes where they went, within the plane test's tolerance (``corners_fit``);
- the status counts of every clip;
- with ``--strides``, the same measures at the defaults with only every k-th frame of each
  clip: the clip at 1/k of its frame rate, k times the motion per frame;
- with ``--seeds``, the defaults at each stride again with ``plane.seed`` set to each seed
  listed: the range of every measure over the robust fit's draws.

    python benchmarks/realdata.py --out docs             # writes the section of benchmarks.md
    python benchmarks/realdata.py --quick                # a few frames per clip, prints only
    python benchmarks/realdata.py --out docs --strides 1,2,3   # also at lower frame rates
    python benchmarks/realdata.py --out docs --strides 1,2,3 --seeds 0,1,2,3   # and over seeds

The section between the realdata markers of docs/benchmarks.md is replaced; the overlay
pictures go to docs/realdata-<clip>.png. A ``--config`` that sets ``frames.roi_px`` is refused:
every measure scores whole frames.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from vpcli.config import PipelineParams, load_params
from vpcli.core.metrics import resize_nearest, score_frame
from vpcli.core.pipeline import Pipeline, to_gray
from vpcli.core.records import FrameResult
from vpcli.sources import SourceOptions, open_source

ROOT = Path(__file__).resolve().parent.parent
REALDATA = ROOT.parent / "shared" / "realdata"
"""The real clips and logs beside the project; the benchmarks' one definition of it."""
PAPER_TOML = ROOT / "docs" / "paper.toml"

DASHCAM_LANE_PX = np.array([(330, 520), (700, 520), (560, 380), (440, 380)], np.int32)
"""The lane straight ahead in the 960x540 dashcam frames (always road)."""
DASHCAM_SKY_PX = (0, 0, 600, 110)
"""x, y, width, height of the sky box of the dashcam frames (never road)."""
OVERLAY_FRAME = 24
"""The frame of each clip shown in the overlay pictures (with a stride: the next one kept)."""
OPENBOT_TOP_ROWS = 8
"""The top rows of the OpenBot frames that are wall (of 96)."""
DASHCAM_ROAD_PX = (192, 378, 576, 162)
"""x, y, width, height of the road below the traffic in the dashcam frames (always road)."""
CAMVID_GROUND_ERODE_PX = 7
"""Corners start this far inside CamVid's ground mask (not on the cars and kerbs at its edge)."""
CORNERS_MAX = 100
"""Corners tracked per frame pair at most."""
CORNERS_FB_PX = 0.5
"""A corner tracked there and back must return within this (full-resolution pixels)."""
CORNERS_MIN = 3
"""Pairs with fewer tracked corners get no value."""
CORNER_CLIPS = ("camvid", "dashcam")
"""The clips whose ground corners are tracked. Not OpenBot: on its glossy floor most corners
are reflections, which move as the mirrored room does, not as the floor."""

MARK_START = "<!-- realdata:start (written by benchmarks/realdata.py) -->"
MARK_END = "<!-- realdata:end -->"


@dataclass(frozen=True)
class Clip:
    """A real clip: where it is, how it is read, and which regions are scored."""

    name: str
    path: Path
    fps: float
    description: str


CLIPS = (
    Clip(
        "camvid",
        REALDATA / "camvid_0016E5_dev" / "frames",
        15.0,
        "CamVid 0016E5, street from a car, 480x360 at 15 Hz, hand-drawn road and ground masks",
    ),
    Clip(
        "dashcam",
        REALDATA / "dashcam" / "solidWhiteRight.mp4",
        25.0,
        "highway dashcam, 960x540 at 25 Hz (udacity solidWhiteRight)",
    ),
    Clip(
        "openbot",
        REALDATA / "openbot_track" / "images",
        14.0,
        "OpenBot indoor robot, camera 5-10 cm above the floor, 256x96 at about 14 Hz",
    ),
)


@dataclass
class ClipResult:
    """The scores of one setting on one clip."""

    clip: str
    statuses: Counter[str] = field(default_factory=Counter)
    measures: dict[str, list[float]] = field(default_factory=dict)
    seconds: float = 0.0
    frames: int = 0

    def add(self, name: str, value: float) -> None:
        """Record one frame's value of a measure."""
        self.measures.setdefault(name, []).append(value)

    def mean(self, name: str) -> float:
        """Return the mean of a measure over the frames (0 when none)."""
        values = self.measures.get(name, [])
        return float(np.mean(values)) if values else 0.0

    def share_ok(self) -> float:
        """Return the share of analysed frames with status ok."""
        n = sum(self.statuses.values())
        return self.statuses.get("ok", 0) / n if n else 0.0


def frames_of(
    clip: Clip, limit: int | None, *, stride: int = 1
) -> Iterator[tuple[int, int, np.ndarray]]:
    """Yield (index, timestamp_ns, image) of a clip, read as `vpcli analyze` reads it.

    ``stride`` k keeps every k-th frame (the first, k+1-th, ...) with its own index and time:
    the clip at 1/k of its frame rate. ``limit`` counts the frames read before the stride.
    """
    with open_source([clip.path], SourceOptions(fps=clip.fps)) as source:
        for k, frame in enumerate(source):
            if limit is not None and k >= limit:
                return
            if k % stride == 0:
                yield frame.index, frame.timestamp_ns, frame.image


def share(plane: np.ndarray, region: np.ndarray) -> float:
    """Return the share of a region's pixels (full-resolution mask) marked as plane."""
    r = resize_nearest(region, plane.shape[:2]) > 0
    n = int(r.sum())
    return float((plane[r] > 0).sum()) / n if n else 0.0


def dashcam_regions(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Return the lane polygon and the sky box as masks of a frame's shape."""
    h, w = shape
    lane = np.zeros((h, w), np.uint8)
    poly = np.round(DASHCAM_LANE_PX * np.array([w / 960.0, h / 540.0])).astype(np.int32)
    cv2.fillPoly(lane, [poly], 255)
    return lane, dashcam_box(DASHCAM_SKY_PX, shape)


def dashcam_box(box: tuple[int, int, int, int], shape: tuple[int, int]) -> np.ndarray:
    """Return a box (x, y, width, height in 960x540 pixels) as a mask of a frame's shape."""
    h, w = shape
    sx, sy = w / 960.0, h / 540.0
    x, y, bw, bh = box
    mask = np.zeros((h, w), np.uint8)
    mask[round(y * sy) : round((y + bh) * sy), round(x * sx) : round((x + bw) * sx)] = 255
    return mask


def openbot_regions(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Return the lower half (floor) and the top eight rows (wall) as masks."""
    h, w = shape
    lower = np.zeros((h, w), np.uint8)
    lower[h // 2 :] = 255
    top = np.zeros((h, w), np.uint8)
    top[: round(OPENBOT_TOP_ROWS * h / 96)] = 255
    return lower, top


def track_corners(
    prev: np.ndarray, cur: np.ndarray, area: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return corners of ``prev`` inside ``area`` and where they are in ``cur``, (N, 2) each.

    Shi-Tomasi corners tracked by pyramidal Lucas-Kanade, kept when the track back from
    ``cur`` returns within CORNERS_FB_PX: a reference for the motion that owes nothing to
    the pipeline's dense flow.
    """
    w = prev.shape[1]
    found = cv2.goodFeaturesToTrack(
        prev, CORNERS_MAX, 0.02, max(3, round(w / 96)), mask=area, blockSize=7
    )
    if found is None:
        return np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32)
    win = (2 * max(3, round(w / 90)) + 1,) * 2
    ahead, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, found, None, winSize=win, maxLevel=4)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, ahead, None, winSize=win, maxLevel=4)
    ok = (st.ravel() == 1) & (st2.ravel() == 1)
    ok &= np.linalg.norm((back - found)[:, 0], axis=1) < CORNERS_FB_PX
    return found[ok, 0], ahead[ok, 0]


def corners_fit(
    start: np.ndarray,
    end: np.ndarray,
    matrix: np.ndarray,
    *,
    full_shape: tuple[int, int],
    shape: tuple[int, int],
    tolerance_px: float,
    tolerance_rel: float,
) -> np.ndarray:
    """Return, per tracked corner, whether a motion of the processed frames explains its track.

    ``start``, ``end``: full-resolution points; ``matrix``: the motion at the processed size
    ``shape``; the test is the plane test's, |track - planar flow| < tolerance_px +
    tolerance_rel * |planar flow|, in processed pixels.
    """
    sy, sx = full_shape[0] / shape[0], full_shape[1] / shape[1]
    scale = np.array([sx, sy])

    def processed(points: np.ndarray) -> np.ndarray:  # pixel centres, as cv2.resize maps them
        return (points.astype(np.float64) + 0.5) / scale - 0.5

    a, b = processed(start), processed(end)
    if len(a) == 0:
        return np.zeros(0, bool)
    mapped = cv2.perspectiveTransform(a[None], np.asarray(matrix, np.float64))[0]
    planar = np.linalg.norm(mapped - a, axis=1)
    return np.asarray(np.linalg.norm(b - mapped, axis=1) < tolerance_px + tolerance_rel * planar)


def ground_area(clip: Clip, index: int, full_shape: tuple[int, int]) -> np.ndarray:
    """Return where the corners of a clip's frame start: ground in every frame (0/255 mask)."""
    if clip.name == "camvid":
        truth = read_mask(clip.path.parent / "masks_ground" / f"{index:06d}.png")
        size = 2 * CAMVID_GROUND_ERODE_PX + 1
        return cv2.erode(resize_nearest(truth, full_shape), np.ones((size, size), np.uint8))
    if clip.name == "dashcam":
        return dashcam_box(DASHCAM_ROAD_PX, full_shape)
    raise ValueError(f"no known ground for clip {clip.name!r}")


def score_corners(
    acc: ClipResult,
    result: FrameResult,
    pair: tuple[np.ndarray, np.ndarray],
    area: np.ndarray,
    pipeline: Pipeline,
    shape: tuple[int, int],
) -> None:
    """Record the share of the pair's tracked ground corners the chosen motion explains.

    A pair without a motion explains none; one with fewer than CORNERS_MIN tracked corners
    gets no value.
    """
    start, end = track_corners(pair[0], pair[1], area)
    if len(start) < CORNERS_MIN:
        return
    if result.fit is None:
        acc.add("corners_fit", 0.0)
        return
    plane = pipeline.params.plane
    fits = corners_fit(
        start,
        end,
        result.fit.matrix,
        full_shape=(pair[0].shape[0], pair[0].shape[1]),
        shape=shape,
        tolerance_px=plane.tolerance_px * pipeline.tolerance_scale(shape[1]),
        tolerance_rel=plane.tolerance_rel,
    )
    acc.add("corners_fit", float(fits.mean()))


def read_mask(path: Path) -> np.ndarray:
    """Read a 0/255 truth mask."""
    mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise SystemExit(f"cannot read mask {path}")
    return mask


Scorer = Callable[[ClipResult, FrameResult, np.ndarray], None]


def camvid_scorer(clip: Clip) -> Scorer:
    """Score IoU against the ground and the road masks of the frame the result belongs to."""
    root = clip.path.parent

    def score(acc: ClipResult, result: FrameResult, plane: np.ndarray) -> None:
        k = result.frame_index
        no_plane = result.status.value == "no_plane"
        for kind in ("ground", "road"):
            truth = read_mask(root / f"masks_{kind}" / f"{k:06d}.png")
            s = score_frame(plane, truth, frame_index=k, timestamp_ns=0, no_plane=no_plane)
            acc.add(f"iou_{kind}", s.iou)

    return score


def region_scorer(
    regions: Callable[[tuple[int, int]], tuple[np.ndarray, np.ndarray]], names: tuple[str, str]
) -> Callable[[Clip], Scorer]:
    """Score the share of plane in two fixed regions of each frame."""

    def make(_clip: Clip) -> Scorer:
        cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}

        def score(acc: ClipResult, _result: FrameResult, plane: np.ndarray) -> None:
            full = _full_shape[acc.clip]
            if full not in cache:
                cache[full] = regions(full)
            a, b = cache[full]
            acc.add(names[0], share(plane, a))
            acc.add(names[1], share(plane, b))

        return score

    return make


_full_shape: dict[str, tuple[int, int]] = {}

SCORERS: dict[str, Callable[[Clip], Scorer]] = {
    "camvid": camvid_scorer,
    "dashcam": region_scorer(dashcam_regions, ("lane_plane", "sky_plane")),
    "openbot": region_scorer(openbot_regions, ("lower_plane", "top_plane")),
}


@dataclass
class Overlay:
    """The frame picked for the overlay picture of a clip, with its plane."""

    image: np.ndarray
    plane: np.ndarray
    frame_index: int
    status: str


def run_clip(
    params: PipelineParams, clip: Clip, *, limit: int | None, overlay_at: int, stride: int = 1
) -> tuple[ClipResult, Overlay | None]:
    """Run the pipeline over a clip (every ``stride``-th frame) and score every analysed frame."""
    acc = ClipResult(clip.name)
    scorer = SCORERS[clip.name](clip)
    pipeline = Pipeline(params, layers=True)
    overlay: Overlay | None = None
    previous: tuple[int, np.ndarray] | None = None
    tracking = 0.0  # the corners' time, not counted in the frames/s
    t0 = time.perf_counter()
    for index, stamp, image in frames_of(clip, limit, stride=stride):
        full = (image.shape[0], image.shape[1])
        _full_shape[clip.name] = full
        result = pipeline.step(image, frame_index=index, timestamp_ns=stamp)
        gray = to_gray(image)
        if result is not None:
            assert result.layers is not None
            acc.frames += 1
            acc.statuses[result.status.value] += 1
            plane = result.layers.dominant_plane
            scorer(acc, result, plane)
            if previous is not None and clip.name in CORNER_CLIPS:
                t1 = time.perf_counter()
                area = ground_area(clip, previous[0], full)
                score_corners(acc, result, (previous[1], gray), area, pipeline, plane.shape[:2])
                tracking += time.perf_counter() - t1
            if index == overlay_at or (overlay is None and limit is not None):
                overlay = Overlay(gray, plane, index, result.status.value)
        previous = (index, gray)
    acc.seconds = time.perf_counter() - t0 - tracking
    return acc, overlay


def draw_overlays(
    clip: Clip, overlays: Sequence[tuple[str, Overlay]], out: Path, truth: np.ndarray | None
) -> None:
    """Save the clip's overlay picture: the plane in green over the frame, per setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    fig, axes = plt.subplots(1, len(overlays), figsize=(5.2 * len(overlays), 4.0), squeeze=False)
    for ax, (label, ov) in zip(axes[0], overlays, strict=True):
        gray = ov.image
        h, w = gray.shape
        plane = cv2.resize(ov.plane, (w, h), interpolation=cv2.INTER_NEAREST) > 0
        rgb = np.repeat(gray[..., None], 3, axis=2).astype(np.float32) / 255.0
        tint = np.array([0.1, 0.9, 0.2], np.float32)
        rgb[plane] = 0.45 * rgb[plane] + 0.55 * tint
        red = np.array([0.95, 0.15, 0.1], np.float32)
        rgb[~plane] = 0.75 * rgb[~plane] + 0.25 * red
        ax.imshow(np.clip(rgb, 0, 1), extent=(0, w, h, 0))
        if truth is not None:
            t = cv2.resize(truth, (w, h), interpolation=cv2.INTER_NEAREST)
            ax.contour(t > 0, levels=[0.5], colors=["yellow"], linewidths=1.2)
        ax.set_title(f"{label}: frame {ov.frame_index} ({ov.status})", fontsize=10)
        ax.set_xlabel("x (px)")
        ax.set_ylabel("y (px)")
    handles = [
        Patch(color=(0.1, 0.9, 0.2), label="dominant plane"),
        Patch(color=(0.95, 0.15, 0.1), label="obstacle"),
    ]
    if truth is not None:
        handles.append(Patch(color="yellow", label="truth (ground mask) outline"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=9)
    fig.suptitle(clip.description, fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.95))
    fig.savefig(out, dpi=90)
    plt.close(fig)


def settings(extra: dict[str, PipelineParams]) -> dict[str, PipelineParams]:
    """Return the settings measured: the defaults, the paper's method, and any extras."""
    out = {"defaults": PipelineParams(), "paper (docs/paper.toml)": load_params(PAPER_TOML)}
    out.update(extra)
    return out


def machine() -> str:
    """Describe the machine and the load."""
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} logical cores "
        f"(load average {load}), Python {platform.python_version()}, OpenCV {cv2.__version__}"
    )


def pct(v: float) -> str:
    """Format a share as a percentage."""
    return f"{100 * v:.1f} %"


MEASURES = (
    ("camvid", "iou_ground"),
    ("camvid", "iou_road"),
    ("camvid", "corners_fit"),
    ("camvid", "ok"),
    ("dashcam", "lane_plane"),
    ("dashcam", "sky_plane"),
    ("dashcam", "corners_fit"),
    ("dashcam", "ok"),
    ("openbot", "lower_plane"),
    ("openbot", "top_plane"),
    ("openbot", "ok"),
)
"""The table's columns: (clip, measure); ``ok`` is the share of frames with status ok."""


def measure_values(per: dict[str, ClipResult]) -> list[float | None]:
    """Return one setting's value of each column of MEASURES (None: the clip was not run)."""
    out: list[float | None] = []
    for clip, name in MEASURES:
        r = per.get(clip)
        if r is None or (name != "ok" and name not in r.measures):
            out.append(None)  # not run, or no frame had a value (corners: too few tracked)
        else:
            out.append(r.share_ok() if name == "ok" else r.mean(name))
    return out


def format_value(column: int, value: float) -> str:
    """Format one column's value: an IoU with three decimals, a share as a percentage."""
    return f"{value:.3f}" if MEASURES[column][1].startswith("iou") else pct(value)


def measure_cells(per: dict[str, ClipResult]) -> list[str]:
    """Return the table cells of one setting's clips: CamVid, dashcam, OpenBot ('-' if absent)."""
    return ["-" if v is None else format_value(i, v) for i, v in enumerate(measure_values(per))]


def range_cells(runs: Sequence[dict[str, ClipResult]]) -> list[str]:
    """Return each column's least and greatest value over runs ('-' where a clip was not run)."""
    cells = []
    for i, values in enumerate(zip(*(measure_values(per) for per in runs), strict=True)):
        known = [v for v in values if v is not None]
        if not known:
            cells.append("-")
        elif min(known) == max(known):
            cells.append(format_value(i, min(known)))
        else:
            cells.append(f"{format_value(i, min(known))} to {format_value(i, max(known))}")
    return cells


MEASURE_HEADER = (
    "| CamVid IoU ground | CamVid IoU road | CamVid ground corners fit | CamVid ok "
    "| dashcam lane plane | dashcam sky plane | dashcam road corners fit | dashcam ok "
    "| OpenBot lower half plane | OpenBot top rows plane | OpenBot ok |"
)
MEASURE_RULE = "|---" * (len(MEASURES) + 1) + "|"
"""The rule under a table of a label column and the MEASURES columns."""


def kept(k: int) -> str:
    """Name which frames a stride keeps: 'every frame', 'every 2nd', ..."""
    if k == 1:
        return "every frame"
    return f"every {k}{ {2: 'nd', 3: 'rd'}.get(k, 'th') }"


def stride_label(k: int) -> str:
    """Name the defaults at a stride: 'defaults', 'defaults, every 2nd frame', ..."""
    return "defaults" if k == 1 else f"defaults, {kept(k)} frame"


def stride_lines(strided: dict[int, dict[str, ClipResult]]) -> list[str]:
    """Return the table of the defaults at lower frame rates (every k-th frame of each clip)."""
    rates = [c.fps for c in CLIPS]
    lines = [
        "",
        "### Lower frame rates",
        "",
        "The defaults with only every k-th frame of each clip kept (`--strides`): each clip at",
        "1/k of its frame rate, so k times the motion between the frames of a pair. The",
        "targets of issue 9 are set at the clips' own rates (k = 1). Frame rates, CamVid /",
        "dashcam / OpenBot: "
        + "; ".join(f"k = {k}: " + " / ".join(f"{r / k:.1f} Hz" for r in rates) for k in strided)
        + ".",
        "",
        "| frames kept " + MEASURE_HEADER,
        MEASURE_RULE,
    ]
    for k in sorted(strided):
        lines.append("| " + " | ".join([kept(k), *measure_cells(strided[k])]) + " |")
    return lines


def seed_lines(seeded: dict[int, dict[int, dict[str, ClipResult]]]) -> list[str]:
    """Return the table of the defaults' range over the robust fit's seeds, per stride."""
    seeds = sorted({s for per in seeded.values() for s in per})
    lines = [
        "",
        "### Over the robust fit's seeds",
        "",
        "The defaults again with `plane.seed` = " + ", ".join(str(s) for s in seeds),
        "(`--seeds`): the robust fits draw other samples, so a pair at the edge of a decision",
        "can go the other way, and with it the prediction and the prewarp of the pairs after",
        "it. Each cell is the least and the greatest value over the seeds. A change whose",
        "effect on one seed is within this range may be that of a draw.",
        "",
        "| frames kept " + MEASURE_HEADER,
        MEASURE_RULE,
    ]
    for k in sorted(seeded):
        runs = [seeded[k][s] for s in sorted(seeded[k])]
        lines.append("| " + " | ".join([kept(k), *range_cells(runs)]) + " |")
    return lines


def markdown(
    results: dict[str, dict[str, ClipResult]],
    command: str,
    pictures: list[str],
    strided: dict[int, dict[str, ClipResult]] | None = None,
    seeded: dict[int, dict[int, dict[str, ClipResult]]] | None = None,
) -> str:
    """Return the Markdown section of the results (and of the lower frame rates, if measured)."""
    x0, y0, bw, bh = DASHCAM_ROAD_PX
    lines = [
        MARK_START,
        "## Real footage (`benchmarks/realdata.py`)",
        "",
        f"Produced by `{command}` on {time.strftime('%Y-%m-%d')}; machine: {machine()}.",
        "The clips are in `../shared/realdata/` (see its README). They are not a held-out set:",
        "the CamVid frames chose the prewarp thresholds, the settled-support share, the",
        "vanishing-line margin and `ground.min_parallax_px` (docs/method.md), the rotation-free",
        "parallax of the telling inliers was found by looking at OpenBot frames in a turn, the",
        "rival's small-patch limit (`ground.rival_min_area`) was set on the CamVid frames, the",
        "enclosed untrusted patches were measured on all three (they act on OpenBot's track",
        "lines), and the ground finder's earlier defaults were set while looking at all three",
        "clips, so these figures are optimistic; held-out sequences are measured outside the",
        "repository.",
        "",
        "The corners columns check the chosen motion itself, where the shares of plane cannot:",
        "a textureless road passes the photometric test under almost any motion. Up to",
        f"{CORNERS_MAX} Shi-Tomasi corners of each pair's first frame, in ground known from the",
        f"clip (CamVid: its ground mask, {CAMVID_GROUND_ERODE_PX} px inside; dashcam: the road",
        f"box x {x0}-{x0 + bw}, y {y0}-{y0 + bh} below the traffic),",
        "are tracked into the second by pyramidal Lucas-Kanade and kept when the track back",
        f"returns within {CORNERS_FB_PX} px; a pair's value is the share of them whose track",
        "the chosen ground's homography explains within the plane test's tolerance (none",
        "without a ground), and the cell is the mean over the pairs. Lucas-Kanade errs too (a",
        "corner on a lane mark's edge slides along it), so 100 % is not expected; the paper's",
        "row shows what a wrong plane scores. OpenBot has no such column: on its glossy floor",
        "most corners are reflections, which move as the mirrored room does, not as the floor",
        "(12 to 21 % of them fit the defaults' ground at Lucas-Kanade windows of 31 to 7 px,",
        "23 % the paper's plane, on 2026-12-25).",
        "",
        "| setting " + MEASURE_HEADER,
        MEASURE_RULE,
    ]
    for label, per in results.items():
        lines.append("| " + " | ".join([label, *measure_cells(per)]) + " |")
    lines += ["", "Status counts (frames analysed):", ""]
    lines += [
        "| setting | clip | ok | no_plane | no_motion | frames/s |",
        "|---|---|---|---|---|---|",
    ]
    for label, per in results.items():
        for name, r in per.items():
            fps = r.frames / r.seconds if r.seconds else 0.0
            lines.append(
                f"| {label} | {name} | {r.statuses.get('ok', 0)} | "
                f"{r.statuses.get('no_plane', 0)} | {r.statuses.get('no_motion', 0)} | {fps:.0f} |"
            )
    camvid = {label: per["camvid"] for label, per in results.items() if "camvid" in per}
    if camvid:
        lines += ["", "CamVid IoU against the ground mask, per frame:", ""]
        labels = list(camvid)
        lines.append("| frame | " + " | ".join(labels) + " |")
        lines.append("|---" * (len(labels) + 1) + "|")
        n = min(len(r.measures.get("iou_ground", [])) for r in camvid.values())
        for k in range(n):
            row = [f"{camvid[label].measures['iou_ground'][k]:.3f}" for label in labels]
            lines.append(f"| {k + 1} | " + " | ".join(row) + " |")
    if strided:
        lines += stride_lines(strided)
    if seeded:
        lines += seed_lines(seeded)
    lines += [""]
    for pic in pictures:
        lines.append(f"![{pic}]({pic})")
        lines.append("")
    lines.append(MARK_END)
    return "\n".join(lines) + "\n"


def write_section(doc: Path, section: str) -> None:
    """Replace the realdata section of a Markdown file (or append it)."""
    text = doc.read_text(encoding="utf-8") if doc.exists() else "# Benchmarks\n"
    if MARK_START in text and MARK_END in text:
        head, rest = text.split(MARK_START, 1)
        _, tail = rest.split(MARK_END, 1)
        text = head + section.rstrip("\n") + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section
    doc.write_text(text, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="docs folder: section and overlay pictures")
    parser.add_argument("--quick", action="store_true", help="a few frames per clip")
    parser.add_argument("--clips", default="camvid,dashcam,openbot")
    parser.add_argument("--config", type=Path, action="append", default=[])
    parser.add_argument("--json", type=Path, help="also write the figures as JSON")
    parser.add_argument(
        "--strides",
        default="1",
        help="also measure the defaults on every k-th frame, for each k listed (e.g. 1,2,3)",
    )
    parser.add_argument(
        "--seeds",
        default="0",
        help="also measure the defaults at each stride with plane.seed set to each seed listed "
        "(e.g. 0,1,2,3), and report the range",
    )
    args = parser.parse_args(argv)
    try:
        strides = sorted({int(k) for k in args.strides.split(",")})
    except ValueError:
        parser.error(f"--strides takes whole numbers separated by commas, not {args.strides!r}")
    if not strides or strides[0] < 1:
        parser.error("--strides: each k must be at least 1")
    try:
        seeds = sorted({int(s) for s in args.seeds.split(",")})
    except ValueError:
        parser.error(f"--seeds takes whole numbers separated by commas, not {args.seeds!r}")
    if not seeds or seeds[0] < 0 or seeds[-1] > 2**31 - 1:
        parser.error("--seeds: each seed must be 0 to 2147483647")
    if not REALDATA.is_dir():
        print(f"no real data at {REALDATA}: nothing to measure", file=sys.stderr)
        return 0
    extra = {str(p): load_params(p) for p in args.config}
    for path, params in extra.items():
        if params.frames.roi_px is not None:  # every measure scores the whole frame
            parser.error(f"--config {path}: frames.roi_px is set; realdata.py scores whole frames")
    chosen = [c for c in CLIPS if c.name in args.clips.split(",")]
    limit = 6 if args.quick else None
    results: dict[str, dict[str, ClipResult]] = {}
    pictures: list[str] = []
    defaults_overlay: dict[str, Overlay] = {}
    for clip in chosen:
        overlays: list[tuple[str, Overlay]] = []
        for label, params in settings(extra).items():
            r, ov = run_clip(params, clip, limit=limit, overlay_at=OVERLAY_FRAME)
            results.setdefault(label, {})[clip.name] = r
            if ov is not None:
                overlays.append((label, ov))
                if label == "defaults":
                    defaults_overlay[clip.name] = ov
            print(
                f"{label:28s} {clip.name:8s} "
                + " ".join(f"{k}={r.mean(k):.3f}" for k in sorted(r.measures))
                + f" ok={r.share_ok():.2f} {dict(r.statuses)}",
                flush=True,
            )
        if args.out is not None and overlays:
            args.out.mkdir(parents=True, exist_ok=True)
            truth = None
            if clip.name == "camvid":
                truth = read_mask(
                    clip.path.parent / "masks_ground" / f"{overlays[0][1].frame_index:06d}.png"
                )
            name = f"realdata-{clip.name}.png"
            draw_overlays(clip, overlays, args.out / name, truth)
            pictures.append(name)
    strided: dict[int, dict[str, ClipResult]] = {}
    if len(strides) > 1 or strides[0] > 1:
        strided[1] = results.get("defaults", {})
        panels: dict[str, list[tuple[str, Overlay]]] = {
            name: [("defaults, every frame", ov)] for name, ov in defaults_overlay.items()
        }
        for k in strides:
            if k == 1:
                continue
            at = OVERLAY_FRAME + (-OVERLAY_FRAME) % k  # the first kept frame from there on
            for clip in chosen:
                r, ov = run_clip(PipelineParams(), clip, limit=limit, overlay_at=at, stride=k)
                strided.setdefault(k, {})[clip.name] = r
                if ov is not None:
                    panels.setdefault(clip.name, []).append((f"defaults, {kept(k)} frame", ov))
                print(
                    f"{stride_label(k):28s} {clip.name:8s} "
                    + " ".join(f"{m}={r.mean(m):.3f}" for m in sorted(r.measures))
                    + f" ok={r.share_ok():.2f}",
                    flush=True,
                )
        if args.out is not None:
            for clip in chosen:
                if len(panels.get(clip.name, [])) > 1:
                    name = f"realdata-{clip.name}-strides.png"
                    truth = None
                    if clip.name == "camvid":
                        index = panels[clip.name][0][1].frame_index
                        truth = read_mask(clip.path.parent / "masks_ground" / f"{index:06d}.png")
                    draw_overlays(clip, panels[clip.name], args.out / name, truth)
                    pictures.append(name)
    seeded: dict[int, dict[int, dict[str, ClipResult]]] = {}
    if seeds != [0]:
        base = PipelineParams()
        for k in strides:
            for seed in seeds:
                if seed == 0:
                    seeded.setdefault(k, {})[0] = strided.get(k, results.get("defaults", {}))
                    continue
                params = replace(base, plane=replace(base.plane, seed=seed))
                for clip in chosen:
                    r, _ = run_clip(params, clip, limit=limit, overlay_at=-1, stride=k)
                    seeded.setdefault(k, {}).setdefault(seed, {})[clip.name] = r
                    print(
                        f"{stride_label(k) + f', seed {seed}':28s} {clip.name:8s} "
                        + " ".join(f"{m}={r.mean(m):.3f}" for m in sorted(r.measures))
                        + f" ok={r.share_ok():.2f}",
                        flush=True,
                    )
    labelled = dict(results)
    for k, per in strided.items():
        if k > 1:
            labelled[stride_label(k)] = per
    for k, by_seed in seeded.items():
        for seed, per in by_seed.items():
            if seed != 0:
                labelled[f"{stride_label(k)}, plane.seed {seed}"] = per
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {
                    label: {
                        n: {
                            "means": {k: r.mean(k) for k in r.measures},
                            "statuses": dict(r.statuses),
                        }
                        for n, r in per.items()
                    }
                    for label, per in labelled.items()
                },
                indent=2,
            )
        )
    if args.out is not None and not args.quick:
        command = "python benchmarks/realdata.py --out docs"
        if args.strides != "1":
            command += f" --strides {','.join(str(k) for k in strides)}"
        if seeds != [0]:
            command += f" --seeds {','.join(str(s) for s in seeds)}"
        section = markdown(results, command, pictures, strided, seeded)
        write_section(args.out / "benchmarks.md", section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
