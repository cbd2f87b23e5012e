"""Scores of a dominant plane against a ground-truth floor mask: IoU, precision, recall.

The scored class is the floor (the dominant plane): a predicted mask is "floor" where it is
nonzero (the pipeline writes 255), a truth mask likewise. Conventions for empty classes:
IoU is 1 when neither mask has floor; precision is 1 when nothing is predicted as floor
(no false positive); recall is 1 when the truth has no floor (nothing to miss).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class FloorScore:
    """Scores of one frame's dominant plane against its truth (floor class)."""

    frame_index: int
    timestamp_ns: int
    iou: float
    precision: float
    recall: float
    plane_fraction: float
    """Fraction of the image the prediction marks as floor."""
    truth_fraction: float
    """Fraction of the image the truth marks as floor."""
    no_plane: bool = False
    """The analysis reported no dominant plane for this frame (status ``no_plane``)."""


def resize_nearest(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Return a 2-D mask resized to ``shape`` (rows, columns) by nearest neighbour."""
    if mask.shape[:2] == shape:
        return mask
    h, w = shape
    return np.asarray(cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST))


def floor_counts(predicted: np.ndarray, truth: np.ndarray) -> tuple[int, int, int, int]:
    """Return (true positives, false positives, false negatives, pixels) of the floor class.

    Both masks are 2-D of the same shape; nonzero is floor.
    """
    if predicted.shape != truth.shape:
        raise ValueError(f"mask shapes differ: {predicted.shape} and {truth.shape}")
    p = np.asarray(predicted) != 0
    t = np.asarray(truth) != 0
    tp = int(np.count_nonzero(p & t))
    fp = int(np.count_nonzero(p)) - tp
    fn = int(np.count_nonzero(t)) - tp
    return tp, fp, fn, int(p.size)


def floor_scores(predicted: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Return (IoU, precision, recall) of the floor class for two same-shape masks."""
    tp, fp, fn, _ = floor_counts(predicted, truth)
    union = tp + fp + fn
    iou = tp / union if union else 1.0
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    return iou, precision, recall


def score_frame(
    predicted: np.ndarray,
    truth: np.ndarray,
    *,
    frame_index: int,
    timestamp_ns: int,
    no_plane: bool = False,
) -> FloorScore:
    """Score one frame; the truth is resized to the prediction's size (nearest neighbour)."""
    if predicted.ndim != 2 or truth.ndim != 2:
        raise ValueError("masks must be 2-D")
    truth = resize_nearest(truth, (predicted.shape[0], predicted.shape[1]))
    tp, fp, fn, n = floor_counts(predicted, truth)
    iou, precision, recall = floor_scores(predicted, truth)
    return FloorScore(
        frame_index=frame_index,
        timestamp_ns=timestamp_ns,
        iou=iou,
        precision=precision,
        recall=recall,
        plane_fraction=(tp + fp) / n if n else 0.0,
        truth_fraction=(tp + fn) / n if n else 0.0,
        no_plane=no_plane,
    )


def summarise_scores(scores: Sequence[FloorScore]) -> dict[str, Any]:
    """Return the summary of many frames' scores (JSON-ready, no NaN).

    Keys: ``frames`` (scored), ``mean_iou``, ``median_iou``, ``min_iou``,
    ``mean_precision``, ``mean_recall``, ``frames_without_plane``, ``worst_frame``
    (``frame_index``, ``timestamp_ns``, ``iou``; None when nothing was scored).
    """
    n = len(scores)
    ious = np.array([s.iou for s in scores], dtype=np.float64)
    worst: dict[str, Any] | None = None
    if n:
        k = int(np.argmin(ious))
        worst = {
            "frame_index": scores[k].frame_index,
            "timestamp_ns": scores[k].timestamp_ns,
            "iou": float(ious[k]),
        }

    def mean(values: Sequence[float]) -> float:
        return float(np.mean(values)) if len(values) else 0.0

    return {
        "frames": n,
        "mean_iou": mean(list(ious)),
        "median_iou": float(np.median(ious)) if n else 0.0,
        "min_iou": float(ious.min()) if n else 0.0,
        "mean_precision": mean([s.precision for s in scores]),
        "mean_recall": mean([s.recall for s in scores]),
        "frames_without_plane": sum(1 for s in scores if s.no_plane),
        "worst_frame": worst,
    }
