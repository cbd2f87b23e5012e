"""Scoring the dominant plane of an analysis against ground-truth floor masks.

The planes come from the ``/vp/dominant_plane`` topic of an analysis MCAP (analyze ran with
``--layers``); the truth is a folder of PNG masks (nonzero = floor), matched to the planes
by timestamp through ``index.csv`` when the folder has one, else by the number in each
file name (a frame index or a timestamp in nanoseconds). See docs/evaluate.md.
"""

from __future__ import annotations

import csv
import json
import re
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vpcli.core.metrics import FloorScore, score_frame, summarise_scores
from vpcli.core.rectify import Rectifier
from vpcli.errors import InputError, UsageError
from vpcli.headers import check_image
from vpcli.readers import read_control_rows, read_metadata, read_plane_images
from vpcli.run_folder import MASK_INDEX_NAME

MASK_SUFFIXES = (".png", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
INDEX_NAME = MASK_INDEX_NAME
MAX_TIME_TOLERANCE_NS = 1_000_000
"""Timestamps match when they differ by at most this (and half the frame interval)."""


@dataclass(frozen=True)
class TruthIndex:
    """The truth masks of a folder, by timestamp or by frame index, and the rule used."""

    by_timestamp: dict[int, Path]
    by_frame: dict[int, Path]
    rule: str
    """``index.csv``, ``file name = frame index`` or ``file name = timestamp_ns``."""
    count: int


def _last_number(name: str) -> int | None:
    """Return the last group of digits in a file stem, or None."""
    groups = re.findall(r"\d+", name)
    return int(groups[-1]) if groups else None


def read_truth_index(folder: Path, *, frames: set[int], stamps: set[int]) -> TruthIndex:
    """Index the masks of a folder; ``frames`` and ``stamps`` are the analysis's, to choose
    whether file-name numbers are frame indices or timestamps."""
    if not folder.exists():
        raise InputError(f"truth masks not found: {folder}")
    if not folder.is_dir():
        raise InputError(f"--truth must be a folder of PNG masks, got the file {folder}")
    index = folder / INDEX_NAME
    if index.is_file():
        return _read_index_csv(index)
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MASK_SUFFIXES)
    if not files:
        raise InputError(f"no mask images (PNG) in {folder}")
    numbered: dict[int, Path] = {}
    for p in files:
        n = _last_number(p.stem)
        if n is None:
            continue
        if n in numbered:
            raise InputError(f"{folder}: {numbered[n].name} and {p.name} carry the same number {n}")
        numbered[n] = p
    if not numbered:
        raise InputError(
            f"the masks in {folder} have no number in their names (frame index or "
            f"timestamp) and there is no {INDEX_NAME}"
        )
    as_stamp = sum(1 for n in numbered if n in stamps)
    as_frame = sum(1 for n in numbered if n in frames)
    if as_stamp > as_frame:
        return TruthIndex(numbered, {}, "file name = timestamp_ns", len(numbered))
    return TruthIndex({}, numbered, "file name = frame index", len(numbered))


def _read_index_csv(index: Path) -> TruthIndex:
    """Read ``index.csv``: a ``file`` column and ``timestamp_ns`` and/or a frame column."""
    try:
        with index.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"cannot read {index}: {exc}") from exc
    header = set(rows[0]) if rows else set()
    frame_key = next((k for k in ("frame_index", "frame") if k in header), None)
    if "file" not in header or ("timestamp_ns" not in header and frame_key is None):
        raise InputError(
            f"{index} needs a 'file' column and a 'timestamp_ns' or 'frame_index' column"
        )
    by_stamp: dict[int, Path] = {}
    by_frame: dict[int, Path] = {}
    for line, row in enumerate(rows, start=2):
        try:
            path = index.parent / str(row["file"])
            if row.get("timestamp_ns"):
                by_stamp[int(row["timestamp_ns"])] = path
            if frame_key is not None and row.get(frame_key):
                by_frame[int(row[frame_key])] = path
        except (TypeError, ValueError) as exc:
            raise InputError(f"{index} line {line}: not an integer frame or timestamp") from exc
    return TruthIndex(by_stamp, by_frame, INDEX_NAME, len(rows))


def _nearest(sorted_stamps: np.ndarray, t: int, tolerance_ns: int) -> int | None:
    """Return the stamp of ``sorted_stamps`` nearest to t within the tolerance, or None."""

    if len(sorted_stamps) == 0:
        return None
    i = int(np.searchsorted(sorted_stamps, t))
    best: int | None = None
    for j in (i - 1, i):
        if 0 <= j < len(sorted_stamps):
            s = int(sorted_stamps[j])
            if abs(s - t) <= tolerance_ns and (best is None or abs(s - t) < abs(best - t)):
                best = s
    return best


def _time_tolerance(stamps: Sequence[int]) -> int:
    """Return the matching tolerance: 1 ms, or half the median frame interval if smaller."""

    if len(stamps) < 2:
        return MAX_TIME_TOLERANCE_NS
    ordered = np.sort(np.asarray(stamps, dtype=np.int64))
    gaps = ordered[1:] - ordered[:-1]
    gaps = gaps[gaps > 0]
    if len(gaps) == 0:
        return MAX_TIME_TOLERANCE_NS
    return int(min(MAX_TIME_TOLERANCE_NS, float(np.median(gaps)) / 2))


def read_mask(path: Path) -> np.ndarray:
    """Read a truth mask as a 2-D uint8 image (nonzero = floor)."""

    if not path.is_file():
        raise InputError(f"truth mask not found: {path}")

    check_image(path, f"truth mask {path}")  # its header against the budgets, before decoding
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise InputError(f"cannot read the truth mask {path}")
    if image.ndim == 3:
        image = image[..., :3].max(axis=2)
    return np.asarray(image != 0, np.uint8)


def _roi(metadata: Mapping[str, str]) -> tuple[int, int, int, int] | None:
    """Return the analysis's region of interest from its recorded parameters, if any."""

    text = metadata.get("params_toml", "")
    try:
        roi = tomllib.loads(text).get("frames", {}).get("roi_px") if text else None
    except tomllib.TOMLDecodeError:
        return None
    if isinstance(roi, list) and len(roi) == 4 and all(isinstance(v, int) for v in roi):
        return roi[0], roi[1], roi[2], roi[3]
    return None


def _rectifier(metadata: Mapping[str, str], mcap: Path) -> Rectifier | None:
    """Return the rectifier of an analysis that removed the lens distortion, if any."""
    text = metadata.get("rectification_json")
    if not text:
        return None
    try:
        return Rectifier.from_record(json.loads(text))
    except (json.JSONDecodeError, UsageError) as exc:
        raise InputError(f"{mcap}: its rectification record is not valid: {exc}") from exc


def evaluate_analysis(mcap: Path, truth: Path) -> tuple[list[FloorScore], dict[str, Any]]:
    """Score every plane of an analysis MCAP that has a truth mask; return scores and report."""

    rows = read_control_rows(mcap)
    by_time = {int(r["timestamp_ns"]): r for r in rows}
    planes = read_plane_images(mcap)
    first = next(planes)  # raises InputError when there are none
    stamps = sorted(by_time)
    frames = {int(r["frame"]) for r in rows}
    index = read_truth_index(truth, frames=frames, stamps=set(stamps))
    metadata = read_metadata(mcap)
    roi = _roi(metadata)
    rectifier = _rectifier(metadata, mcap)
    tolerance = _time_tolerance(stamps)
    truth_stamps = np.array(sorted(index.by_timestamp), dtype=np.int64)
    scores: list[FloorScore] = []
    used: set[Path] = set()
    plane_frames = 0
    unmatched = 0
    stretched = 0
    first_stretch = ""

    def planes_all() -> Iterator[tuple[int, np.ndarray]]:
        yield first
        yield from planes

    for t, plane in planes_all():
        plane_frames += 1
        row = by_time.get(t)
        frame = int(row["frame"]) if row is not None else -1
        status = str(row["status"]) if row is not None else ""
        path: Path | None = None
        if len(truth_stamps):
            s = _nearest(truth_stamps, t, tolerance)
            path = index.by_timestamp[s] if s is not None else None
        if path is None and row is not None:
            path = index.by_frame.get(frame)
        if path is None:
            unmatched += 1
            continue
        mask = read_mask(path)
        if roi is not None:
            x, y, w, h = roi
            if mask.shape[0] >= y + h and mask.shape[1] >= x + w:
                mask = mask[y : y + h, x : x + w]
        if rectifier is not None:  # the planes are in the rectified frame
            mask = rectifier.apply_mask(mask)
        used.add(path)
        if _aspect_differs(mask.shape, plane.shape):
            stretched += 1
            if stretched == 1:
                first_stretch = (
                    f"{path.name} is {mask.shape[1]}x{mask.shape[0]}, the plane "
                    f"{plane.shape[1]}x{plane.shape[0]}"
                )
        scores.append(
            score_frame(
                plane, mask, frame_index=frame, timestamp_ns=t, no_plane=status == "no_plane"
            )
        )
    if not scores:
        raise InputError(
            f"no plane of {mcap} matches a truth mask in {truth} (rule: {index.rule}); "
            "check that the masks belong to this input"
        )
    report = {
        "analysis": str(mcap),
        "truth": str(truth),
        "match_rule": index.rule,
        "plane_frames": plane_frames,
        "truth_masks": index.count,
        "matched": len(scores),
        "planes_without_truth": unmatched,
        "truth_without_plane": max(index.count - len(used), 0),
        "summary": summarise_scores(scores),
        "warnings": [
            f"{stretched} truth masks have another aspect ratio than the planes and were "
            f"stretched to fit ({first_stretch}); check that they belong to this input"
        ]
        if stretched
        else [],
    }
    return scores, report


ASPECT_TOLERANCE = 0.02
"""Truth and plane aspect ratios may differ by this fraction (rounding of scaled sizes)."""


def _aspect_differs(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    """True when two (rows, columns) shapes have clearly different aspect ratios."""
    ra = a[1] / max(a[0], 1)
    rb = b[1] / max(b[0], 1)
    return abs(ra - rb) > ASPECT_TOLERANCE * rb


def indexed_masks(truth: Path) -> list[Path]:
    """The mask files an ``index.csv`` names (they may lie outside the truth folder)."""
    index = truth / INDEX_NAME
    if not index.is_file():
        return []
    found = _read_index_csv(index)
    return sorted({*found.by_timestamp.values(), *found.by_frame.values()})
