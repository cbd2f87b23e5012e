"""The per-frame visual-potential step: flow, plane fit, dominant plane, potential, command."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import PipelineParams
from vpcli.core.beyond import label_beyond
from vpcli.core.camera import CameraIntrinsics, plane_normal
from vpcli.core.confidence import (
    FlowCheck,
    label_enclosed,
    photometric_agrees,
    texture_strength,
)
from vpcli.core.control import STOP, motion_command
from vpcli.core.flow import FlowEstimator, GroundPrediction, keeps_corners_near, make_flow
from vpcli.core.ground import (
    Candidate,
    Samples,
    best_candidate,
    candidates,
    needs_parallax,
    nominal_camera,
    region_mask,
)
from vpcli.core.ground import choose as choose_ground
from vpcli.core.numeric import median
from vpcli.core.plane import (
    PLANE,
    clean_mask,
    dominant_plane,
    fit_planar_motion,
    grid_correspondences,
    grid_flow,
    grid_points,
    planar_flow_at,
)
from vpcli.core.potential import control_force, gradient_field, mean_planar_flow_on_plane
from vpcli.core.records import (
    FloatArray,
    FrameResult,
    ImageU8,
    Layers,
    PlaneFit,
    Reason,
    Status,
)
from vpcli.core.rectify import Rectifier
from vpcli.core.refine import fill_unseen, to_forward
from vpcli.core.rival import RivalFits, cede_to_rival
from vpcli.errors import UsageError

MIN_PROCESSED_PX = 16
"""Frames smaller than this on either side after ROI and scaling are not analysed."""

BoolArray = npt.NDArray[np.bool_]

MIN_TRUSTED_SHARE = 0.02
"""A pair whose flow is trusted at fewer than this share of its pixels has no usable flow."""

GUESS_MOST_SHARE = 0.5
"""A pair is measured again only with a guess that moves no image corner by more than this
share of the width (and sends none to infinity): a poorly supported fit can be wild, and a
flow warped by it follows it (``flow.remeasure``)."""

_NOT_CHOSEN = object()
"""The ground of a pair not chosen yet."""

HORIZON_FRAMES = 5
"""The ground's horizon is the median of its estimates in the last this many frames."""

PlaneHook = Callable[[ImageU8], ImageU8]
"""Called with the dominant plane before the potential is computed; returns the plane to use."""


@dataclass(frozen=True)
class MeasuredFlows:
    """The flows of one frame pair: all that the thread reading the frames computes of it.

    The rest of the measurement (the flow check, the samples, the fits' threshold) is left to
    ``choose`` (:meth:`Pipeline._sampled`), so that the frames' thread, whose flows set the
    pace, runs little besides them.
    """

    seen_b: ImageU8
    """b as the flow saw it: prewarped by the prediction, when there is one."""
    flow: FloatArray
    """The flow from a to ``seen_b``."""
    reverse: FloatArray | None
    """The flow from ``seen_b`` to a (None: no forward-backward check)."""


@dataclass(frozen=True)
class MeasuredPair:
    """A frame pair whose flow is measured (``Pipeline.measure``): what ``choose`` needs."""

    sequence: int
    """Pairs measured before this one since the pipeline was made."""
    first: bool
    """The first pair since the pipeline (re)started: the ground's state starts afresh."""
    frame_index: int
    timestamp_ns: int
    cur: ImageU8
    a: ImageU8
    """The frame the flow starts from (``cur`` for the backward flow)."""
    b: ImageU8
    """The frame the flow goes to (``prev`` for the backward flow), not prewarped."""
    predicted: GroundPrediction | None
    """The ground's motion b was prewarped by (``flow.prewarp_lag_pairs`` before), or None."""
    flows: MeasuredFlows


@dataclass(frozen=True)
class PairStart:
    """A frame pair whose ground is chosen (``Pipeline.begin``): what ``finish`` needs."""

    frame_index: int
    timestamp_ns: int
    cur: ImageU8
    a: ImageU8
    """The frame the flow starts from (``cur`` for the backward flow)."""
    b: ImageU8
    """The frame the flow goes to (``prev`` for the backward flow), not prewarped."""
    flow: FloatArray
    """The flow from a to b (from a to the prewarped b with a prediction)."""
    predicted: GroundPrediction | None
    """The ground's predicted motion b was prewarped by, or None."""
    check: FlowCheck | None
    """The flow-confidence test (None when it is off)."""
    samples: int
    """Flow samples the fits were given."""
    fit: PlaneFit | None
    cut_rows: int
    """Rows beyond the ground's horizon, not plane."""
    border_rows: int
    """Rows the repulsive field treats as border (``Pipeline._border_rows``)."""
    rival_from: tuple[RivalFits, Candidate] | None = None
    """What ``finish`` judges the ground's rival with (core/rival.py): the fits above the
    ground region (made in ``begin`` when ``ground.rival_first`` grows the candidates apart
    from them, else in ``finish``) and the chosen ground; None without a rival to look for."""


def to_gray(image: np.ndarray) -> ImageU8:
    """Return a uint8 gray image from gray, BGR or BGRA input."""
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        image = cv2.cvtColor(image, code)
    if image.dtype != np.uint8:
        raise ValueError(f"expected uint8 pixels, got {image.dtype}")
    return np.ascontiguousarray(image)


def _inf_where_not_finite(flow: FloatArray) -> FloatArray:
    """Return the flow with +inf in both components of every pixel with a non-finite one."""
    with np.errstate(invalid="ignore", over="ignore"):  # +inf and -inf sum to NaN
        total = float(flow.sum())
    if math.isfinite(total):  # a NaN or inf anywhere makes the sum non-finite
        return flow
    finite = np.isfinite(flow[..., 0]) & np.isfinite(flow[..., 1])
    if bool(finite.all()):  # the sum overflowed
        return flow
    return np.where(finite[..., None], flow, np.float32(np.inf))


def field_plane(plane: ImageU8, cut_rows: int) -> ImageU8:
    """Return the plane the repulsive field is computed on: the vanishing line is a border.

    Rows beyond the ground's vanishing line (sky, far background) are not ground, but they
    are not an obstacle in front of the robot either: a full-width band of obstacle at the
    top would push every robot backwards. They take the labels of the first row below the
    line, so the field has no gradient across it (as at the image border, which the
    smoothing replicates). Rows below the line that the horizon cut removed stay obstacles:
    they may be a wall or a car standing on the ground (``Pipeline._border_rows``).
    """
    if cut_rows <= 0:
        return plane
    out: ImageU8 = plane.copy()
    out[:cut_rows] = plane[cut_rows]
    return out


def check_roi_fits(roi_px: tuple[int, int, int, int], width_px: int, height_px: int) -> None:
    """Raise UsageError when a region of interest does not fit a frame of this size."""
    x, y, w, h = roi_px
    if x + w > width_px or y + h > height_px:
        raise UsageError(
            f"region of interest x={x} y={y} w={w} h={h} does not fit the "
            f"{width_px}x{height_px} frame"
        )


class Pipeline:
    """Runs the visual-potential method on a stream of gray frames, one pair at a time."""

    def __init__(
        self,
        params: PipelineParams,
        *,
        layers: bool = False,
        intrinsics: CameraIntrinsics | None = None,
    ) -> None:
        self.params = params.validate()
        self.layers = layers
        self.intrinsics: CameraIntrinsics | None = None
        """The camera intrinsics of the frames ``prepare`` makes (ROI cropped, scaled,
        rectified: without distortion)."""
        self.rectifier: Rectifier | None = None
        """Removes the lens distortion from the processed frames (None: a pinhole camera)."""
        if intrinsics is not None:
            roi = self.params.frames.roi_px
            width = roi[2] if roi is not None else intrinsics.width_px
            processed = intrinsics.for_processing(roi, self.scale_for(width))
            if processed.has_distortion and self.params.frames.rectify:
                self.rectifier = Rectifier(processed)
                processed = processed.undistorted()
            self.intrinsics = processed
        self._flow: FlowEstimator = make_flow(params.flow)
        self._flow_again: FlowEstimator | None = None
        """The estimator of ``choose``'s second measurement, which may run beside
        ``measure`` in another thread (an estimator keeps buffers of its own)."""
        self._prev: ImageU8 | None = None
        self._input_shape: tuple[int, int] | None = None
        self._coords: tuple[FloatArray, FloatArray] | None = None
        self._grid: tuple[FloatArray, FloatArray, np.ndarray, np.ndarray] | None = None
        self.too_small = 0
        self._prior: np.ndarray | None = None
        self._misses = 0
        self._horizons: list[float] = []
        self._lines: list[float] = []
        """The ground's vanishing-line rows in the last frames (inside the image only)."""
        self._measured = 0
        """Pairs measured so far (the next pair's sequence number)."""
        self._restart = True
        """The next pair measured is the first since a (re)start."""
        self._first_sequence = 0
        """The sequence number of the first pair since the last (re)start."""
        self._grounds: dict[int, GroundPrediction | None] = {}
        """The ground chosen per pair sequence number (None: none), the last few pairs, as
        the prediction a later pair is prewarped by."""

    def reset(self) -> None:
        """Forget the previous frame: the next frame starts a new pair, the ground afresh."""
        self._prev = None
        self._input_shape = None
        self._restart = True

    @property
    def measured_pairs(self) -> int:
        """Return how many pairs were measured so far."""
        return self._measured

    def chosen_needed(self) -> int:
        """Return how many pairs must be chosen before the next frame can be measured.

        The next pair is prewarped by the ground of the pair ``flow.prewarp_lag_pairs``
        before it, or, when that one has none, by the last pair's (see :meth:`_prewarp_by`).
        Ask again after the wait: once the earlier pair is chosen, the answer may grow by
        one. 0: no ground is needed (no prewarp, or the next pair starts afresh).
        """
        p = self.params
        if not p.flow.prewarp or p.ground.select == "largest" or self._restart:
            return 0
        needed = 0
        for k in self._prewarp_pairs(self._measured):
            needed = k + 1
            if self._grounds.get(k, _NOT_CHOSEN) is not None:
                break  # not chosen yet (wait for it), or a ground to prewarp by
        return needed

    def _prewarp_pairs(self, sequence: int) -> list[int]:
        """Return the pairs whose ground a pair may be prewarped by, in the order tried."""
        lag = self.params.flow.prewarp_lag_pairs
        tried = [sequence - lag] if lag > 1 else []
        return [k for k in [*tried, sequence - 1] if k >= self._first_sequence]

    def _prewarp_by(self, sequence: int) -> GroundPrediction | None:
        """Return the ground a pair is prewarped by: that of the pair ``flow.prewarp_lag_pairs``
        before it, else the last pair's; None when neither has one."""
        for k in self._prewarp_pairs(sequence):
            ground = self._grounds.get(k, _NOT_CHOSEN)
            if ground is _NOT_CHOSEN:
                raise RuntimeError(
                    f"pair {sequence} is measured before the ground of pair {k} is chosen "
                    "(Pipeline.chosen_needed)"
                )
            if ground is not None:
                assert isinstance(ground, GroundPrediction)
                return ground
        return None

    def scale_for(self, width_px: int) -> float:
        """Return the processing scale of a frame (after the ROI) of this width.

        ``frames.scale``, raised (never above 1) where it would make the frame narrower than
        ``frames.min_width_px``: too few pixels to tell planes apart.
        """
        fp = self.params.frames
        if fp.scale >= 1.0 or width_px * fp.scale >= fp.min_width_px:
            return fp.scale
        return min(1.0, fp.min_width_px / width_px)

    def prepare(self, gray: ImageU8) -> ImageU8:
        """Crop the region of interest, scale and rectify a gray input frame for processing."""
        fp = self.params.frames
        if fp.roi_px is not None:
            x, y, w, h = fp.roi_px
            check_roi_fits(fp.roi_px, gray.shape[1], gray.shape[0])
            gray = gray[y : y + h, x : x + w]
        scale = self.scale_for(gray.shape[1])
        if scale != 1.0:
            ih, iw = gray.shape
            size = (max(8, round(iw * scale)), max(8, round(ih * scale)))
            interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
            gray = np.asarray(cv2.resize(gray, size, interpolation=interp), np.uint8)
        if self.rectifier is not None:
            gray = self.rectifier.apply(gray)
        return np.ascontiguousarray(gray)

    def step(
        self,
        image: np.ndarray,
        *,
        frame_index: int,
        timestamp_ns: int,
        plane_hook: PlaneHook | None = None,
    ) -> FrameResult | None:
        """Add a frame; return the result of the pair it ends, or None for a first frame.

        A frame whose size differs from the previous one starts a new pair; a frame
        smaller than MIN_PROCESSED_PX after ROI and scaling is counted in ``too_small``.
        """
        start = self.begin(image, frame_index=frame_index, timestamp_ns=timestamp_ns)
        return None if start is None else self.finish(start, plane_hook)

    def begin(self, image: np.ndarray, *, frame_index: int, timestamp_ns: int) -> PairStart | None:
        """Add a frame, measure and choose the ground of the pair it ends; None for a first
        frame.

        The first half of :meth:`step` (``choose(measure(...))``): ``finish`` the returned
        pair for its result. ``finish`` reads nothing that this half changes, so the next
        frame may begin while the previous pair is finished elsewhere, e.g. in another thread.
        """
        measured = self.measure(image, frame_index=frame_index, timestamp_ns=timestamp_ns)
        return None if measured is None else self.choose(measured)

    def measure(
        self, image: np.ndarray, *, frame_index: int, timestamp_ns: int
    ) -> MeasuredPair | None:
        """Add a frame and measure the flow of the pair it ends; None for a first frame.

        A frame whose size differs from the previous one restarts the pipeline. Needs the
        ground of the pair ``flow.prewarp_lag_pairs`` before (:meth:`chosen_needed`): with 2,
        the next frame may be measured while the last pair is chosen in another thread, since
        of what ``choose`` changes this half reads only the grounds it waits for.
        """
        gray = to_gray(image)
        shape = (gray.shape[0], gray.shape[1])
        if min(shape) * self.params.frames.scale < MIN_PROCESSED_PX:
            self.too_small += 1
            self.reset()
            return None
        cur = self.prepare(gray)
        if min(cur.shape) < MIN_PROCESSED_PX:
            self.too_small += 1
            self.reset()
            return None
        if self._input_shape != shape:
            self.reset()
        prev = self._prev
        self._prev = cur
        self._input_shape = shape
        if prev is None:
            return None
        return self._measure_pair(prev, cur, frame_index, timestamp_ns)

    def _pixel_coords(self, shape: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
        """Return cached pixel x (1, W) and y (H, 1) coordinates, which broadcast to a shape."""
        h, w = shape
        if self._coords is None or (self._coords[1].shape[0], self._coords[0].shape[1]) != shape:
            xs = np.arange(w, dtype=np.float32)[None, :]
            ys = np.arange(h, dtype=np.float32)[:, None]
            self._coords = (xs, ys)
        return self._coords

    def _measure_pair(
        self, prev: ImageU8, cur: ImageU8, frame_index: int, timestamp_ns: int
    ) -> MeasuredPair:
        """Measure one processed frame pair: the flow (prewarped by an earlier ground), its
        check and the grid's correspondences."""
        p = self.params
        sequence, first = self._measured, self._restart
        if first:
            self._first_sequence = sequence
        self._measured, self._restart = sequence + 1, False
        # backward: flow from t to t-1, so the plane test happens at the pixels of frame t
        # (every pixel of t has a source in t-1 under forward motion); see refine.py
        backward = p.flow.direction == "backward"
        a, b = (cur, prev) if backward else (prev, cur)
        predicted = None
        if p.flow.prewarp and p.ground.select != "largest":
            predicted = self._prewarp_by(sequence)
        return MeasuredPair(
            sequence=sequence,
            first=first,
            frame_index=frame_index,
            timestamp_ns=timestamp_ns,
            cur=cur,
            a=a,
            b=b,
            predicted=predicted,
            flows=self._flows(a, b, predicted, self._flow),
        )

    def choose(self, measured: MeasuredPair) -> PairStart:
        """Choose the ground of a measured pair (the pairs in the order they were measured).

        Changes only the ground's state (its prior, horizon and the grounds the prewarp
        reads), so it may run beside :meth:`measure` and :meth:`finish` in other threads.
        """
        p = self.params
        m = measured
        if m.first:
            self._prior, self._misses, self._horizons, self._lines = None, 0, [], []
        a, b, predicted = m.a, m.b, m.predicted
        h, w = m.cur.shape
        scale = self.tolerance_scale(w)
        tol_px = p.plane.tolerance_px * scale
        flow = m.flows.flow
        check, src, dst, threshold = self._sampled(a, m.flows, predicted, tol_px)
        start, full = p.flow.prewarp_start_px * scale, p.flow.prewarp_full_px * scale
        chosen: Candidate | None = None
        rival_from = None
        if p.ground.select == "largest":
            fit = fit_planar_motion(src, dst, p.plane, threshold_px=threshold)
        else:
            state = (self._prior, self._misses, self._horizons, self._lines)
            chosen, rivals, guess = self._choose_ground(src, dst, check, (h, w), tol_px, threshold)
            if (
                chosen is None
                and predicted is None
                and guess is not None
                and p.flow.prewarp
                and p.flow.remeasure
                and keeps_corners_near(guess.fit.matrix, (h, w), GUESS_MOST_SHARE * w)
            ):
                # measured again, the second frame prewarped by the best (not good enough) guess
                self._prior, self._misses, self._horizons, self._lines = state
                predicted = GroundPrediction(guess.fit.matrix, start, full)
                if self._flow_again is None:
                    self._flow_again = make_flow(p.flow)
                again = self._flows(a, b, predicted, self._flow_again)
                flow = again.flow
                check, src, dst, threshold = self._sampled(a, again, predicted, tol_px)
                # a flow warped by a guess is drawn to it: a ground needs parallax here too
                chosen, rivals, _ = self._choose_ground(
                    src, dst, check, (h, w), tol_px, threshold, parallax_needed=True
                )
            fit = chosen.fit if chosen is not None else None
            if chosen is not None and rivals is not None:
                rival_from = (rivals, chosen)
        ground = None
        if chosen is not None:
            ground = GroundPrediction(chosen.fit.matrix, start, full)
            if p.flow.prewarp:  # made here, so that the frames' thread only samples the frame
                ground.warp_maps((h, w))
        self._grounds[m.sequence] = ground
        # the pair measured beside this one reads the ground lag pairs before it, not older
        self._grounds.pop(m.sequence - p.flow.prewarp_lag_pairs - 1, None)
        cut = 0
        if chosen is not None and p.ground.horizon and self._horizons:
            # applied after fill_unseen: rows beyond the ground's horizon leave the image too
            row = median(self._horizons) - p.ground.horizon_margin_px
            cut = max(0, min(h - 1, math.ceil(row)))
        return PairStart(
            frame_index=m.frame_index,
            timestamp_ns=m.timestamp_ns,
            cur=m.cur,
            a=a,
            b=b,
            flow=flow,
            predicted=predicted,
            check=check,
            samples=len(src),
            fit=fit,
            cut_rows=cut,
            border_rows=self._border_rows(cut),
            rival_from=rival_from,
        )

    def _flows(
        self, a: ImageU8, b: ImageU8, predicted: GroundPrediction | None, estimator: FlowEstimator
    ) -> MeasuredFlows:
        """Return the flows from a to b (prewarped by ``predicted``) and back (for the check)."""
        seen_b = b if predicted is None else predicted.warp(b)
        flow = estimator(a, seen_b)
        reverse = estimator(seen_b, a) if self.params.confidence.fb_check else None
        return MeasuredFlows(seen_b=seen_b, flow=flow, reverse=reverse)

    def _sampled(
        self,
        a: ImageU8,
        flows: MeasuredFlows,
        predicted: GroundPrediction | None,
        tol_px: float,
    ) -> tuple[FlowCheck | None, FloatArray, FloatArray, float]:
        """Return the flows' check, the grid's correspondences (the whole motion) and the
        robust fits' threshold."""
        p = self.params
        h, w = a.shape
        check = self._flow_check(a, flows)
        step = p.plane.fit_step_px
        xs, ys = grid_points((h, w), step_px=step)
        sub = grid_flow(flows.flow, step_px=step)
        if predicted is not None:  # on the grid only: finish composes the whole flow
            sub = predicted.compose(sub, xs, ys)
        src, dst = grid_correspondences(sub, xs, ys)
        moved = np.linalg.norm(dst - src, axis=1) if len(src) else np.zeros(0, np.float32)
        threshold = p.plane.ransac_threshold_ratio * (
            tol_px + p.plane.tolerance_rel * (median(moved) if len(moved) else 0.0)
        )
        return check, src, dst, threshold

    def finish(self, start: PairStart, plane_hook: PlaneHook | None = None) -> FrameResult:
        """Run the rest of the method on a begun pair: dominant plane, potential, command.

        Reads nothing that :meth:`begin` changes; one pair at a time (the display grid and
        pixel coordinates it caches are its own).
        """
        p = self.params
        cur, a, b, fit = start.cur, start.a, start.b, start.fit
        flow = start.flow if start.predicted is None else start.predicted.compose(start.flow)
        trusted_px = None if start.check is None else start.check.everywhere()
        frame_index, timestamp_ns = start.frame_index, start.timestamp_ns
        backward = p.flow.direction == "backward"
        h, w = cur.shape
        tol_px = p.plane.tolerance_px * self.tolerance_scale(w)
        if fit is None:
            untrusted = trusted_px is not None and float(trusted_px.mean()) < MIN_TRUSTED_SHARE
            reason = Reason.NO_FLOW if start.samples < 8 or untrusted else Reason.NO_GROUND
            if p.ground.select == "largest":
                reason = Reason.NO_FIT
            return self._without_plane(
                frame_index,
                timestamp_ns,
                cur,
                None,
                np.zeros((h, w), np.uint8),
                0.0,
                reason=reason,
            )
        xs, ys = self._pixel_coords((h, w))
        ux, uy = planar_flow_at(fit.matrix, xs, ys)
        safe_flow = _inf_where_not_finite(flow)
        plane = dominant_plane(
            safe_flow,
            ux,
            uy,
            tolerance_px=tol_px,
            tolerance_rel=p.plane.tolerance_rel,
            clean_px=0 if trusted_px is not None else p.plane.clean_px,
        )
        if trusted_px is not None:
            plane = self._label_untrusted(plane, trusted_px, a, b, fit.matrix)
        if 0.0 < p.plane.beyond_share <= 1.0:
            plane = label_beyond(
                plane,
                safe_flow,
                ux,
                uy,
                cut_rows=start.cut_rows,
                share=p.plane.beyond_share,
                rel_min=p.plane.beyond_rel_min,
                rel_max=p.plane.beyond_rel_max,
            )
        rival = None
        if start.rival_from is not None:
            rivals, chosen = start.rival_from
            rival = rivals.against(chosen)
        if rival is not None:
            plane = cede_to_rival(
                plane,
                safe_flow,
                (ux, uy),
                rival,
                trusted_px,
                ground=p.ground,
                tolerance_scale=self.tolerance_scale(w),
            )
        if trusted_px is not None and p.plane.clean_px > 0:
            plane = clean_mask(plane, p.plane.clean_px)
        if p.plane.fill_unseen:
            plane = fill_unseen(plane, uy)
        cut = start.cut_rows
        plane[:cut] = 0
        if backward:
            ux, uy, fit = to_forward(ux, uy, fit)
        on_idx = np.flatnonzero(plane)
        fraction = float(len(on_idx)) / plane.size
        sampled = on_idx[::7]
        planar_px = (
            median(np.hypot(ux.ravel()[sampled], uy.ravel()[sampled])) if len(on_idx) else 0.0
        )
        if fraction < p.plane.min_fraction:
            return self._without_plane(
                frame_index,
                timestamp_ns,
                cur,
                fit,
                plane,
                fraction,
                ux,
                uy,
                planar_px,
                reason=Reason.SMALL_PLANE,
            )
        if plane_hook is not None:
            plane = plane_hook(plane)
        reason = Reason.NONE
        if planar_px < p.control.min_motion_px:
            status, command, reason = Status.NO_MOTION, STOP, Reason.STILL
            grad = None
        else:
            grad = gradient_field(field_plane(plane, start.border_rows), sigma_px=p.field.sigma_px)
            force = control_force(
                grad.mean(),
                mean_planar_flow_on_plane(plane, ux, uy),
                repulsive_weight=p.field.repulsive_weight,
                attractive_weight=p.field.attractive_weight,
            )
            status, command = Status.OK, motion_command(*force, p.control)
        layers = self._layers(cur, plane, ux, uy, grad) if self.layers else None
        normal, pitch = self._ground_normal(fit, (h, w))
        return FrameResult(
            frame_index=frame_index,
            timestamp_ns=timestamp_ns,
            status=status,
            plane_fraction=fraction,
            command=command,
            planar_flow_px=planar_px,
            fit=fit,
            layers=layers,
            ground_normal=normal,
            camera_pitch_rad=pitch,
            reason=reason,
        )

    def _border_rows(self, cut: int) -> int:
        """Return how many top rows the field treats as border: those beyond the vanishing line.

        Rows between the vanishing line and the cut are not ground but may hold what stands
        on it (a wall ahead, a car whose base ends the road's inliers): they stay obstacles.
        """
        if cut <= 0 or not self._lines:
            return 0
        return max(0, min(cut, math.floor(median(self._lines))))

    def _camera_matrix(self, shape: tuple[int, int]) -> np.ndarray | None:
        """Return K of the processed frame, or None without intrinsics or for another size."""
        if self.intrinsics is None or self.intrinsics.size != (shape[1], shape[0]):
            return None
        return self.intrinsics.matrix()

    def _ground_normal(
        self, fit: PlaneFit, shape: tuple[int, int]
    ) -> tuple[tuple[float, float, float] | None, float | None]:
        """Return the ground normal and camera pitch of a forward fit (None without K)."""
        k = self._camera_matrix(shape)
        if k is None or self.params.plane.model != "homography":
            return None, None
        res = plane_normal(fit.matrix, k)
        if res is None:
            return None, None
        n = res.normal
        return (float(n[0]), float(n[1]), float(n[2])), float(res.pitch_rad)

    def tolerance_scale(self, width_px: int) -> float:
        """Return the factor of the absolute tolerance: processed width / reference width."""
        ref = self.params.plane.tolerance_ref_width_px
        return width_px / ref if ref > 0 else 1.0

    def _flow_check(self, a: ImageU8, flows: MeasuredFlows) -> FlowCheck | None:
        """Return the confidence test of the flow from a, or None when it is off."""
        c = self.params.confidence
        if not c.fb_check and c.texture_min <= 0.0:
            return None
        return FlowCheck(
            flow=flows.flow,
            reverse=flows.reverse,
            texture=texture_strength(a) if c.texture_min > 0.0 else None,
            fb_tolerance_px=c.fb_tolerance_px * self.tolerance_scale(a.shape[1]),
            fb_tolerance_rel=c.fb_tolerance_rel,
            texture_min=c.texture_min,
        )

    def _choose_ground(
        self,
        src: FloatArray,
        dst: FloatArray,
        check: FlowCheck | None,
        shape: tuple[int, int],
        tol_px: float,
        threshold_px: float,
        *,
        parallax_needed: bool = False,
    ) -> tuple[Candidate | None, RivalFits | None, Candidate | None]:
        """Fit the candidates, choose the ground and update the prior of the next frame.

        Returns the ground (None when there is none), the fits above the ground region on
        the samples it was chosen on (None: ``ground.rival`` is off) and the best candidate
        even when it is not good enough (None: no valid candidate).
        ``parallax_needed``: a candidate without translational parallax in the ground region is
        not valid (as the region fallback's, ``ground.needs_parallax``).
        """
        p = self.params
        if check is None:
            trusted = np.ones(len(src), bool)
        else:
            ix = np.clip(src[:, 0].astype(np.intp), 0, shape[1] - 1)
            iy = np.clip(src[:, 1].astype(np.intp), 0, shape[0] - 1)
            trusted = check.at(ix, iy)
        samples = Samples(src, dst, trusted, region_mask(src, shape, p.ground.region))
        known = self._camera_matrix(shape)
        camera = nominal_camera(shape) if known is None else known
        rivals = None
        if p.ground.rival:
            rivals = RivalFits(
                samples,
                plane=p.plane,
                threshold_px=threshold_px,
                tolerance_scale=self.tolerance_scale(shape[1]),
                shape=shape,
                region_top=p.ground.region[2],
                margin_px=p.ground.rival_margin_px,
            )
        found = candidates(
            samples,
            plane=p.plane,
            ground=p.ground,
            tolerance_px=tol_px,
            threshold_px=threshold_px,
            camera=camera,
            prior=self._prior,
            has_intrinsics=known is not None,
            apart=(
                functools.partial(rivals.apart_from, ground=p.ground)
                if rivals is not None and p.ground.rival_first
                else None
            ),
        )
        if parallax_needed:
            found = [needs_parallax(c, p.plane, p.ground, tol_px) for c in found]
        chosen = choose_ground(found, p.ground)
        guess = chosen if chosen is not None else best_candidate(found, p.ground)
        if chosen is not None:
            self._prior, self._misses = chosen.fit.matrix, 0
            line = chosen.horizon_row_px  # the plane's vanishing line, used inside the image
            if line is not None and not 0.0 <= line < shape[0]:
                line = None
            if line is not None:
                self._lines = [*self._lines[-(HORIZON_FRAMES - 1) :], line]
            if chosen.top_row_px is not None:
                # each sample stands for its grid cell, which reaches half a step above it
                top = chosen.top_row_px - 0.5 * p.plane.fit_step_px
                # nor is anything beyond the plane's own vanishing line
                if line is not None:
                    top = max(top, line - p.ground.vanishing_line_margin * shape[0])
                self._horizons = [*self._horizons[-(HORIZON_FRAMES - 1) :], top]
        else:
            self._misses += 1
            if self._misses > p.ground.continuity_max_misses:
                self._prior = None
                self._horizons = []
                self._lines = []
        return chosen, rivals, guess

    def _label_untrusted(
        self, plane: ImageU8, trusted: BoolArray, a: ImageU8, b: ImageU8, matrix: np.ndarray
    ) -> ImageU8:
        """Return the plane where untrusted pixels take the photometric test's answer.

        Untrusted patches that fail it but are enclosed by ground take the ground's label
        (``confidence.enclosed_share``).
        """
        c = self.params.confidence
        untrusted = ~trusted
        out: ImageU8 = plane * trusted  # untrusted pixels are obstacle...
        if c.photometric:  # ...unless the two images agree under the ground's motion
            out |= photometric_agrees(a, b, matrix, c.photometric_tolerance).view(np.uint8) * PLANE
        if 0.0 < c.enclosed_share <= 1.0:
            out = label_enclosed(out, untrusted, c.enclosed_share)
        return out

    def _without_plane(
        self,
        frame_index: int,
        timestamp_ns: int,
        cur: ImageU8,
        fit: PlaneFit | None,
        plane: ImageU8,
        fraction: float,
        ux: FloatArray | None = None,
        uy: FloatArray | None = None,
        planar_px: float = 0.0,
        *,
        reason: Reason,
    ) -> FrameResult:
        """Return the result of a pair in which no fit reached the minimum plane fraction."""
        layers = None
        if self.layers:
            zeros = np.zeros(cur.shape, np.float32)
            layers = self._layers(
                cur, plane, zeros if ux is None else ux, zeros if uy is None else uy, None
            )
        return FrameResult(
            frame_index=frame_index,
            timestamp_ns=timestamp_ns,
            status=Status.NO_PLANE,
            plane_fraction=fraction,
            command=STOP,
            planar_flow_px=planar_px,
            fit=fit,
            layers=layers,
            reason=reason,
        )

    def _layers(
        self,
        cur: ImageU8,
        plane: ImageU8,
        ux: FloatArray,
        uy: FloatArray,
        grad: object,
    ) -> Layers:
        """Sample the vector fields on the display grid."""
        from vpcli.core.potential import GradientField

        h, w = cur.shape
        if self._grid is None or self._grid[2].shape != (h, w):
            step = self.params.field.grid_step_px
            ys = np.arange(step // 2, h, step)
            xs = np.arange(step // 2, w, step)
            gx, gy = np.meshgrid(xs, ys)
            iy, ix = gy.reshape(-1), gx.reshape(-1)
            self._grid = (
                ix.astype(np.float32),
                iy.astype(np.float32),
                np.zeros((h, w), np.uint8),
                np.stack([iy, ix]),
            )
        x_px, y_px, _, idx = self._grid
        iy, ix = idx[0], idx[1]
        planar = np.stack([ux[iy, ix], uy[iy, ix]], axis=1)
        if isinstance(grad, GradientField):
            gxs, gys = grad.sample(x_px, y_px)
            gradient = np.stack([gxs, gys], axis=1) * self.params.field.repulsive_weight
        else:
            gradient = np.zeros_like(planar)
        on = (plane[iy, ix] > 0)[:, None]
        potential = gradient - self.params.field.attractive_weight * planar * on
        return Layers(
            image=cur,
            dominant_plane=plane,
            grid_x_px=x_px,
            grid_y_px=y_px,
            planar_flow=planar.astype(np.float32),
            gradient=gradient.astype(np.float32),
            potential=potential.astype(np.float32),
        )
