"""Dense optical flow between two gray frames, with OpenCV back ends (DIS, Farneback, LK)."""

from __future__ import annotations

from typing import Protocol

import cv2
import numpy as np

from vpcli.config import FlowParams
from vpcli.core.numeric import length, linear_sum
from vpcli.core.records import FloatArray, ImageU8

_DIS_PRESETS = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


class FlowEstimator(Protocol):
    """Computes the dense flow (H, W, 2) float32, pixels per frame, from prev to cur."""

    def __call__(self, prev: ImageU8, cur: ImageU8) -> FloatArray:
        """Return the flow at every pixel of ``prev``: where it moved to in ``cur``."""
        ...


class DisFlow:
    """OpenCV's Dense Inverse Search flow."""

    def __init__(self, preset: str) -> None:
        self._dis = cv2.DISOpticalFlow.create(_DIS_PRESETS[preset])

    def __call__(self, prev: ImageU8, cur: ImageU8) -> FloatArray:
        """Return the dense DIS flow."""
        flow = self._dis.calc(prev, cur, None)  # type: ignore[call-overload]
        return np.asarray(flow, dtype=np.float32)


class FarnebackFlow:
    """OpenCV's Farneback polynomial-expansion flow."""

    def __init__(self, params: FlowParams) -> None:
        self._p = params

    def __call__(self, prev: ImageU8, cur: ImageU8) -> FloatArray:
        """Return the dense Farneback flow."""
        p = self._p
        flow = cv2.calcOpticalFlowFarneback(
            prev,
            cur,
            None,
            p.farneback_pyr_scale,
            p.farneback_levels,
            p.farneback_winsize_px,
            p.farneback_iterations,
            p.farneback_poly_n,
            p.farneback_poly_sigma,
            0,
        )
        return np.asarray(flow, dtype=np.float32)


class GridLucasKanadeFlow:
    """Pyramidal Lucas-Kanade on a regular grid (the paper's choice), made dense.

    Grid points whose tracking fails get NaN flow; the dense field is the bilinear
    upsampling of the grid, so a failed point spreads NaN over its cell, which the
    tolerance test then marks as obstacle.
    """

    def __init__(self, params: FlowParams) -> None:
        self._step = params.lk_grid_step_px
        self._win = (params.lk_window_px, params.lk_window_px)
        self._levels = params.lk_levels
        self._shape: tuple[int, int] | None = None
        self._points = np.empty((0, 1, 2), np.float32)
        self._grid_shape = (0, 0)

    def _grid(self, shape: tuple[int, int]) -> None:
        """Lay the grid of tracked points for an image shape."""
        h, w = shape
        gh, gw = max(2, h // self._step), max(2, w // self._step)
        ys = (np.arange(gh, dtype=np.float32) + 0.5) * (h / gh) - 0.5
        xs = (np.arange(gw, dtype=np.float32) + 0.5) * (w / gw) - 0.5
        gx, gy = np.meshgrid(xs, ys)
        self._points = np.stack([gx, gy], axis=-1).reshape(-1, 1, 2).astype(np.float32)
        self._grid_shape = (gh, gw)
        self._shape = shape

    def __call__(self, prev: ImageU8, cur: ImageU8) -> FloatArray:
        """Return the grid LK flow, upsampled to every pixel."""
        shape = (prev.shape[0], prev.shape[1])
        if shape != self._shape:
            self._grid(shape)
        nxt, status, _err = cv2.calcOpticalFlowPyrLK(
            prev,
            cur,
            self._points,
            None,
            winSize=self._win,
            maxLevel=self._levels,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
        )
        grid = (nxt - self._points).reshape(*self._grid_shape, 2)
        grid[status.reshape(self._grid_shape) == 0] = np.nan
        h, w = shape
        dense = cv2.resize(grid, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.asarray(dense, dtype=np.float32)


def make_flow(params: FlowParams) -> FlowEstimator:
    """Return the flow estimator the parameters name."""
    if params.method == "dis":
        return DisFlow(params.dis_preset)
    if params.method == "farneback":
        return FarnebackFlow(params)
    return GridLucasKanadeFlow(params)


def keeps_corners_near(matrix: np.ndarray, shape: tuple[int, int], most_px: float) -> bool:
    """Return whether a homography maps each image corner, in front, to within ``most_px``.

    A motion whose vanishing line crosses the image sends pixels to infinity: no prediction
    to warp by.
    """
    h, w = shape
    corners = np.array(
        [[0.0, 0.0, 1.0], [w - 1.0, 0.0, 1.0], [0.0, h - 1.0, 1.0], [w - 1.0, h - 1.0, 1.0]]
    )
    mapped = corners @ np.asarray(matrix, np.float64).T
    if not np.all(np.isfinite(mapped)) or not np.all(mapped[:, 2] > 1e-6):
        return False
    moved = mapped[:, :2] / mapped[:, 2:3] - corners[:, :2]
    return bool(np.all(np.hypot(moved[:, 0], moved[:, 1]) <= most_px))


class GroundPrediction:
    """A map x -> x + s(x) (H x - x): the predicted ground motion H where it is large.

    ``s`` rises from 0 where H moves a pixel by at most ``start_px`` to 1 where it moves it by
    ``full_px`` or more: small motions, which the flow follows by itself, are left alone,
    so the flow of far objects is not drawn towards the ground's.
    """

    def __init__(self, matrix: np.ndarray, start_px: float, full_px: float) -> None:
        self.matrix = matrix.astype(np.float64)
        self.start_px = start_px
        self.full_px = full_px
        self._maps: dict[tuple[int, int], tuple[FloatArray, FloatArray]] = {}

    def __call__(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return the mapped coordinates of points (float32 arrays that broadcast together).

        Row (1, W) and column (H, 1) coordinates give the whole grid: each projective
        coordinate is then one sum of a row and a column (:func:`linear_sum`).
        """
        (a, b, c), (d, e, f), (g, k, m) = self.matrix.tolist()
        inv = linear_sum(g, x, k, y, m)
        dx = linear_sum(a, x, b, y, c)
        dy = linear_sum(d, x, e, y, f)
        with np.errstate(divide="ignore", invalid="ignore"):
            np.divide(np.float32(1.0), inv, out=inv)
            dx *= inv
            dx -= x
            dy *= inv
            dy -= y
        weight = self._weight(dx, dy)
        dx *= weight
        dy *= weight
        dx += x
        dy += y
        return dx, dy

    def _weight(self, dx: FloatArray, dy: FloatArray) -> FloatArray:
        """Return the share of the predicted motion (dx, dy) applied per point.

        ``clip((|d| - start) / (full - start), 0, 1)`` in float32 (a step at ``start`` when
        ``full <= start``), with |d| from :func:`vpcli.core.numeric.length`.
        """
        start, full = self.start_px, self.full_px
        share = length(dx, dy)
        if full <= start:
            return (share > start).astype(np.float32)
        share -= np.float32(start)
        share *= np.float32(1.0 / (full - start))
        np.clip(share, 0.0, 1.0, out=share)
        return share

    def warp_maps(self, shape: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
        """Return the mapped point (x, y) of every pixel of an image of this shape, read-only.

        Worked out once per shape: the pipeline makes them where the ground is chosen, so
        the thread that computes the flows only samples the image (:meth:`warp`).
        """
        maps = self._maps.get(shape)
        if maps is None:
            h, w = shape
            xs = np.arange(w, dtype=np.float32)[None, :]
            ys = np.arange(h, dtype=np.float32)[:, None]
            maps = self(xs, ys)
            for m in maps:
                m.flags.writeable = False
            self._maps[shape] = maps
        return maps

    def warp(self, image: ImageU8) -> ImageU8:
        """Return ``image`` sampled at the mapped point of every pixel (edges replicated)."""
        mx, my = self.warp_maps((image.shape[0], image.shape[1]))
        out = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return np.asarray(out, np.uint8)

    def compose(
        self,
        residual: FloatArray,
        xs: FloatArray | None = None,
        ys: FloatArray | None = None,
    ) -> FloatArray:
        """Return the flow x -> map(x + residual(x)) - x, to the unwarped image.

        ``residual`` (H, W, 2) is given at the pixel columns ``xs`` (1, W) and rows ``ys``
        (H, 1), by default every pixel's; a sampling grid's give the same values there.
        """
        h, w = residual.shape[:2]
        if xs is None or ys is None:
            xs = np.arange(w, dtype=np.float32)[None, :]
            ys = np.arange(h, dtype=np.float32)[:, None]
        rx, ry = cv2.split(residual)
        rx += xs
        ry += ys
        mx, my = self(rx, ry)
        mx -= xs
        my -= ys
        return np.asarray(cv2.merge([mx, my]), np.float32)
