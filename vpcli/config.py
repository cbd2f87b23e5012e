"""Parameter records of the pipeline: the parameter table, its defaults; loading from TOML.

The TOML file mirrors the records: one table per record (``[flow]``, ``[plane]``,
``[ground]``, ``[confidence]``, ``[field]``, ``[control]``, ``[frames]``, ``[limits]``),
keys named as the fields. Each field is declared with :func:`vpcli.schema.param`: its
default, range, unit, command-line flag and help; ``docs/parameters.md`` is generated from
them (``python -m vpcli.params_doc``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, ClassVar, Literal, get_args

from vpcli.errors import UsageError
from vpcli.limits import LimitsParams
from vpcli.schema import check, param, set_values, show

FlowMethod = Literal["dis", "farneback", "lk"]
DisPreset = Literal["ultrafast", "fast", "medium"]
FlowDirection = Literal["backward", "forward"]
MotionModel = Literal["affine", "homography"]
RobustMethod = Literal["usac", "ransac", "lmeds", "magsac"]
PlaneSelection = Literal["ground", "largest"]
TieBreak = Literal["residual", "share"]

FLOW_METHODS: tuple[str, ...] = get_args(FlowMethod)
DIS_PRESETS: tuple[str, ...] = get_args(DisPreset)
FLOW_DIRECTIONS: tuple[str, ...] = get_args(FlowDirection)
MOTION_MODELS: tuple[str, ...] = get_args(MotionModel)
ROBUST_METHODS: tuple[str, ...] = get_args(RobustMethod)
PLANE_SELECTIONS: tuple[str, ...] = get_args(PlaneSelection)
TIE_BREAKS: tuple[str, ...] = get_args(TieBreak)


def _region_rule(region: tuple[float, ...]) -> str | None:
    """Why a ground region is invalid, or None."""
    x0, x1, y0, y1 = region
    if 0.0 <= x0 < x1 <= 1.0 and 0.0 <= y0 < y1 <= 1.0:
        return None
    return "need 0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1 (fractions of the image width and height)"


def _roi_rule(roi: tuple[int, ...]) -> str | None:
    """Why a region of interest is invalid, or None."""
    x, y, w, h = roi
    if x < 0 or y < 0 or w < 8 or h < 8:
        return "x and y must be >= 0, width and height >= 8 pixels"
    return None


class _Section:
    """A section of the parameter file: validated by the table."""

    SECTION: ClassVar[str] = ""

    def validate(self) -> None:
        """Raise UsageError on a value of the wrong type or out of range."""
        check(self, self.SECTION)


@dataclass(frozen=True)
class FlowParams(_Section):
    """Optical flow back end and its settings."""

    SECTION = "flow"

    method: FlowMethod = param(
        "dis",
        "Optical flow back end.",
        doc="`dis` (OpenCV Dense Inverse Search), `farneback`, or `lk` (pyramidal "
        "Lucas-Kanade on a grid, the paper's choice, upsampled bilinearly to a dense field; "
        "failed points are NaN and count as obstacle).",
        flag="--flow",
    )
    dis_preset: DisPreset = param("medium", "DIS preset.", flag="--dis-preset")
    farneback_pyr_scale: float = param(0.5, "Farneback pyramid scale.", low=0.05, high=0.95)
    farneback_levels: int = param(3, "Farneback pyramid levels.", low=1, high=10)
    farneback_winsize_px: int = param(15, "Farneback averaging window.", unit="px", low=3, high=101)
    farneback_iterations: int = param(3, "Farneback iterations per level.", low=1, high=50)
    farneback_poly_n: int = param(5, "Farneback polynomial expansion size.", choices=(5, 7))
    farneback_poly_sigma: float = param(
        1.2, "Farneback polynomial expansion sigma.", low=0.5, high=3.0
    )
    lk_grid_step_px: int = param(
        8, "Lucas-Kanade: grid spacing of the tracked points.", unit="px", low=2, high=256
    )
    lk_window_px: int = param(21, "Lucas-Kanade window size.", unit="px", low=5, high=101)
    lk_levels: int = param(3, "Lucas-Kanade pyramid levels (0: no pyramid).", low=0, high=8)
    direction: FlowDirection = param(
        "backward",
        "Which way the flow is computed.",
        doc="`backward`: flow from frame t to t−1, the plane tested at the pixels of frame t, "
        "whose result it is, so every floor pixel of t is matched under forward motion; "
        "`forward`: from t−1 to t, the plane tested at the pixels of t−1 (the paper's reading, "
        "`docs/paper.toml`). With the flow confidence on, the other direction is computed too "
        "(forward–backward check), so the flow costs two estimates a pair; see "
        "[method.md](method.md#finding-the-ground).",
    )
    prewarp: bool = param(
        True,
        "Compute the flow after warping by the previous frame's ground motion where it is large.",
        doc="Where that motion moves a pixel by more than `prewarp_start_px` (fully from "
        "`prewarp_full_px`), the second image is warped by it before the flow, and the flow "
        "is composed back: the large displacements near the robot that the flow misses. Only "
        'with `ground.select = "ground"` and a ground in the previous frame. Chosen on the '
        "CamVid frames (IoU of the ground 0.709 → 0.827).",
    )
    prewarp_start_px: float = param(
        1.0,
        "Below this predicted motion (at the reference width) a pixel is not warped.",
        unit="px",
        low=0.0,
        high=1e3,
    )
    prewarp_full_px: float = param(
        3.0,
        "From this predicted motion (at the reference width) a pixel is warped by all of it.",
        doc="Between the two the warp rises linearly.",
        unit="px",
        low=0.0,
        high=1e3,
    )
    prewarp_lag_pairs: int = param(
        2,
        "The prewarp is by the ground chosen this many pairs before (1: the last pair's).",
        doc="With 2, a pair's flow is measured while the ground of the pair before it is "
        "still being chosen, in another thread: the two cores are kept busy, at the cost of "
        "a prediction one pair older (the flow is composed back, so only its accuracy "
        "depends on it). With 1, each pair waits for the last one's ground (the method "
        "before this parameter); see [benchmarks-speed.md](benchmarks-speed.md). The "
        "outputs do not depend on the threads: `Pipeline.step` gives the same.",
        low=1,
        high=2,
    )
    remeasure: bool = param(
        True,
        "A pair without a ground and without a prediction is measured again, warped by its "
        "best candidate.",
        doc="When no candidate is supported well enough (`ground.min_region_support`) and "
        "there was no previous ground to prewarp with (the first pair, or the ground lost), "
        "the flow is computed once more with the second image warped by the best valid "
        "candidate's motion, and the ground chosen on that flow. The flow of a large "
        "displacement is poor without a warp, and a rough guess of the motion is enough to "
        "warp by. The ground found so needs translational parallax in the ground region "
        "(`min_parallax_px`): a flow warped by a guess is drawn towards it. Costs one more "
        "flow on such pairs only. Only with `prewarp`.",
    )


@dataclass(frozen=True)
class PlaneParams(_Section):
    """Planar-motion fit (RANSAC) and the dominant-plane tolerance test."""

    SECTION = "plane"

    model: MotionModel = param(
        "homography",
        "Planar motion model.",
        doc="`homography` (exact for a plane, 8 unknowns) or `affine` (the paper's 3-point model).",
        flag="--model",
    )
    robust_method: RobustMethod = param(
        "ransac",
        "Robust estimator of the planar motion.",
        doc="`ransac`, `lmeds`: OpenCV's classic estimators (`ransac` polishes its inliers "
        "with Levenberg-Marquardt). `usac`: RANSAC in OpenCV's USAC framework (uniform draws "
        "scored by their inlier count, no local optimisation), then a least-squares fit of "
        "its inliers: as many inliers as `ransac` at a fraction of its time where few "
        "samples fit (real footage; [benchmarks-speed.md](benchmarks-speed.md)), but other "
        "draws, so other decisions on frames at the edge. `magsac`: OpenCV USAC MAGSAC++.",
    )
    tolerance_px: float = param(
        0.3,
        "Plane tolerance, pixels of the processed image.",
        doc="ε of eq. (3): a pixel is on the plane when |u − û| < `tolerance_px` + "
        "`tolerance_rel` · |û|.",
        unit="px",
        low=1e-3,
        low_open=True,
        high=1e3,
        flag="--tolerance",
    )
    tolerance_rel: float = param(
        0.15,
        "Extra tolerance relative to the planar flow magnitude.",
        doc="0 = the paper's fixed ε. 0.3 + 0.15 · |û| was chosen with "
        "`benchmarks/quality.py` ([benchmarks.md](benchmarks.md)): with the rest at defaults "
        "it raised the mean IoU from 0.903 (0.5 + 0.1 · |û|) to 0.921, the worst scene from "
        "0.805 to 0.841 and the turn direction from 91.0 % to 93.6 %.",
        low=0.0,
        high=10.0,
        flag="--tolerance-rel",
    )
    min_fraction: float = param(
        0.05,
        "Least fraction of the image the plane must cover.",
        doc="Otherwise the frame's status is `no_plane` and T = R = 0. The paper's rule is 0.5 "
        "(`docs/paper.toml`): on real footage the road often covers less than half of the "
        "view, and a drive towards a wall must keep the floor until little of it is left.",
        low=0.0,
        high=1.0,
        flag="--min-plane",
    )
    tolerance_ref_width_px: int = param(
        160,
        "Processed width at which the absolute tolerances are given.",
        doc="The absolute tolerances (`tolerance_px`, `confidence.fb_tolerance_px`, "
        "`ground.min_parallax_px`) scale with the processed width, so that the same scene "
        "gives the same plane at any `--scale`; 0 = use them as they are (the paper, "
        "`docs/paper.toml`).",
        unit="px",
        low=0,
        high=100_000,
    )
    ransac_iterations: int = param(
        500,
        "RANSAC iterations.",
        doc="The most iterations of the robust fit.",
        low=1,
        high=1_000_000,
        flag="--ransac-iterations",
    )
    ransac_confidence: float = param(
        0.995,
        "Stop once a model is found with this confidence.",
        low=0.5,
        high=1.0,
    )
    ransac_threshold_ratio: float = param(
        0.5,
        "RANSAC inlier threshold as a fraction of the mask tolerance.",
        doc="At the median flow magnitude; a tighter fit threshold keeps a compromise plane "
        "from absorbing obstacles whose flow differs little.",
        low=0.05,
        high=2.0,
    )
    seed: int = param(
        0,
        "Seed of the robust fit: the order in which it draws the flow samples.",
        doc="0 fits the samples in grid order (the results of earlier versions); another "
        "seed shuffles them with a seeded generator before each fit, so OpenCV's RANSAC and "
        "LMedS (whose own random generator is fixed) draw other samples; the USAC estimators' "
        "sampler (`usac`, `magsac`) is seeded with it too. Runs with the same seed are identical.",
        low=0,
        high=2**31 - 1,
        flag="--seed",
    )
    fit_step_px: int = param(
        8,
        "The fit samples the flow on a grid with this step.",
        doc="About 1200 points at 320x240.",
        unit="px",
        low=1,
        high=256,
    )
    clean_px: int = param(
        2,
        "Radius of a morphological open + close of the plane mask (0 = off, the paper).",
        unit="px",
        low=0,
        high=50,
    )
    fill_unseen: bool = param(
        True,
        "Mark as plane the pixels whose planar motion leaves the image at the top or bottom.",
        doc="Their flow cannot be measured; the paper's test calls them obstacle, a false band "
        "along the bottom edge under forward motion; `docs/paper.toml` sets it to false. In "
        "the quality benchmark: mean IoU 0.921 → 0.937, worst scene 0.841 → 0.888, turn "
        "direction 93.6 % → 96.8 % against false. On by default since the simulator's "
        "repulsive weight went from 12 to 3 (the old weight leaned on the false band as a "
        "forward push; see [simulate.md](simulate.md)).",
    )

    beyond_share: float = param(
        0.9,
        "Obstacle patches whose flow puts them beyond the ground, enclosed by this share "
        "of ground, are ground.",
        doc="The flow of a point nearer than the ground along the same ray (whatever stands "
        "on it) moves faster than the ground's planar flow there; one beyond it (a light "
        "mirrored by a glossy floor, a wet road's reflection, a flow that falls short of a "
        "large displacement) moves slower. A connected obstacle patch below the ground's "
        "horizon whose one-pixel border inside the image is at least this share ground "
        "becomes ground when the median of its residual along the planar flow, relative to "
        "it, lies between `-beyond_rel_max` and `-beyond_rel_min`, and runs along the planar "
        "flow more than across it (`vpcli/core/beyond.py`). 0 = off (`docs/paper.toml`); "
        "above 1 never.",
        low=0.0,
        high=2.0,
    )
    beyond_rel_min: float = param(
        0.1,
        "A patch beyond the ground moves at least this share slower than the ground there.",
        doc="Its median residual along the planar flow, relative to it, is below minus this.",
        low=0.0,
        high=1.0,
    )
    beyond_rel_max: float = param(
        0.95,
        "A patch that moves this much slower than the ground or more is not taken as ground.",
        doc="It barely moves: far away, or moving with the camera, like a car ahead at the "
        "same speed, which is an obstacle.",
        low=0.0,
        high=1.0,
    )


@dataclass(frozen=True)
class GroundParams(_Section):
    """How the ground is chosen among the planar-motion candidates (docs/method.md)."""

    SECTION = "ground"

    select: PlaneSelection = param(
        "ground",
        "How the dominant plane is chosen.",
        doc="`ground`: choose the ground among the candidates; `largest`: the paper's largest "
        "plane, one robust fit on every sample (`docs/paper.toml`).",
    )
    use_region: bool = param(
        True,
        "Fit a candidate on the samples of the ground region, and score every candidate by "
        "the share of the region's trusted samples it explains.",
    )
    region: tuple[float, float, float, float] = param(
        (0.2, 0.8, 0.65, 1.0),
        "The ground region: x0, x1, y0, y1 as fractions of the processed image's size.",
        doc="The bottom centre: where the robot's floor must be. Set it where a hood or bumper "
        "covers the bottom of the view.",
        rule=_region_rule,
        allowed="0 ≤ x0 < x1 ≤ 1, 0 ≤ y0 < y1 ≤ 1",
    )
    min_region_support: float = param(
        0.3,
        "Least share of the region's trusted samples the ground explains.",
        doc="A candidate that explains less is not the ground (unless it continues the "
        "previous frame's ground where the region holds too few trusted samples to tell); "
        "the ground is the best of the candidates that pass.",
        low=0.0,
        high=1.0,
    )
    tie_break: TieBreak = param(
        "residual",
        "Among candidates of about equal region support, which is the ground.",
        doc="`residual`: the one with the smallest median flow residual on the region's "
        "trusted samples (supports within 0.05 count as equal); `share`: the one that "
        "explains most of the whole view, which lets a ground that also explains a wall "
        "ahead win over the floor's own fit.",
    )
    rival: bool = param(
        True,
        "Pixels that another planar motion explains clearly better are not ground.",
        doc="A robust fit on the trusted samples above the ground region (two tries of at "
        "most 100 draws, the second on what the first left), kept when it explains the "
        "lower half of the region clearly worse than the best planar motion there (4 times "
        "the median residual of the better of the ground and a robust fit of that lower "
        "half alone, + `rival_margin_px`) and its "
        "horizon is not the ground's (a quarter of the height apart): a wall ahead or a "
        "facade, not the far floor. Where the ground moves at least `min_parallax_px`, "
        "plane pixels whose mean residual over a 9 px window (trusted pixels only) is "
        "under `rival_ratio` times "
        "the ground's, by `rival_margin_px`, in patches of at least `rival_min_area`, are "
        "not ground. A wall near the floor moves like the floor within the tolerance.",
    )
    rival_first: bool = param(
        True,
        "With `rival`: the region's and the prior's candidates grow only onto the samples "
        "the rival does not explain clearly better.",
        doc="The rival is fitted before the candidates grow (the same fits serve the plane "
        "test), against the region's own fit when that explains at least 70 % of the region "
        "(a poorer one grows as before); a sample goes to the rival where its residual is "
        "under `rival_ratio` times the fit's and smaller by `rival_margin_px`. Driving at a "
        "wall, the floor's fit grown onto the wall's foot (which moves like the floor within "
        "the tolerance) became a compromise of both planes that explained the whole view, "
        "and no rival was left (docs/method.md).",
    )
    region_fallback: bool = param(
        False,
        "When no candidate is valid, try the region's own fit, not grown onto the view.",
        doc="The region's robust fit refitted on the region's inliers only, scored like the "
        "others; not valid without translational parallax in the region (a turn on the "
        "spot). Driving at a wall that fills most of the view, every grown candidate is a "
        "compromise between the floor and the wall, which the normal check (with "
        "intrinsics) rejects, while the floor still fills the ground region. Off by default: "
        "in closed loop a few such pairs in front of a wall reversed the robot's turn on "
        "the spot (docs/method.md).",
    )
    nearest_fallback: bool = param(
        True,
        "When no candidate is valid, try a fit of the nearest floor alone, not grown.",
        doc="A robust fit of the ground region's lower half alone (the nearest floor), "
        "scored like the others; not valid without translational parallax in the region "
        "(a turn on the spot); tried only where the region's own fit explains that half at "
        "least twice worse than the half's own fit (a fit of half the region is poorly "
        "conditioned). With intrinsics, driving at a wall whose foot is inside the "
        "region, every grown candidate and the region's own fit are compromises of floor "
        "and wall, which the normal check rejects, while the lower half is still floor. "
        "Without intrinsics the grown candidates stay valid (docs/method.md).",
    )
    rival_ratio: float = param(
        0.6,
        "A pixel goes to the rival where its residual is under this share of the ground's.",
        low=0.0,
        high=1.0,
    )
    rival_margin_px: float = param(
        0.05,
        "The rival's residual is also this much smaller than the ground's.",
        doc="At the reference width, like the tolerance.",
        unit="px",
        low=0.0,
        high=1e3,
    )
    rival_min_area: float = param(
        0.05,
        "Least share of the image a patch taken by the rival covers.",
        doc="Smaller patches stay ground: on the street frames they were pieces of road "
        "beside the pavement or a car.",
        low=0.0,
        high=1.0,
    )
    candidates: int = param(
        3,
        "Robust fits one after another on the samples the previous fits left.",
        doc="0 = the region and the prior only.",
        low=0,
        high=10,
    )
    continuity: bool = param(
        True,
        "The previous frame's ground predicts the current one.",
        doc="The prediction, refitted, is a candidate, and a candidate that agrees with it "
        "gets `continuity_bonus`.",
    )
    continuity_bonus: float = param(
        0.15,
        "Added to the region support of a candidate that agrees with the prediction.",
        low=0.0,
        high=1.0,
    )
    continuity_tolerance_rel: float = param(
        0.25,
        "How far a candidate may differ from the prediction and agree with it.",
        doc="A candidate agrees when its planar flow on the region differs from the "
        "prediction's by less than this share of the prediction's flow (+ 1 px), as a median.",
        low=0.0,
        high=10.0,
    )
    continuity_max_misses: int = param(
        5,
        "Frames in a row without a ground after which the prediction is dropped.",
        doc="The ground is then found again from the region alone.",
        low=0,
        high=10_000,
    )
    horizon: bool = param(
        True,
        "Pixels above the ground's horizon are not ground.",
        doc="The horizon is the median over 5 frames of the top of the ground's telling "
        "inliers (half a grid step above the highest); a candidate whose homography puts its "
        "own horizon (the vertex of its vertical flow) below the whole ground region is not "
        "the ground.",
    )
    horizon_margin_px: float = param(
        0.0,
        "The horizon cut is this much lower (positive) or higher (negative).",
        unit="px",
        low=-1e3,
        high=1e3,
    )
    vanishing_line_margin: float = param(
        0.1,
        "Rows this share of the height above the ground's vanishing line are not ground.",
        doc="The vanishing line is the vertex of the ground's vertical flow, extrapolated from "
        "the near ground; the share allows for its error (up to 11 % of the height on the "
        "CamVid overlays). 1 or more switches this cut off.",
        low=0.0,
        high=10.0,
    )
    min_parallax_px: float = param(
        0.6,
        "Least planar flow of a telling inlier (at the reference width).",
        doc="Near the focus of expansion every flow is small and any surface passes the "
        "tolerance test. Its translational part with `translational_parallax`.",
        unit="px",
        low=0.0,
        high=1e3,
    )
    min_parallax_rel: float = param(
        0.0,
        "Also at least this share of the median planar flow in the ground region (0 = off).",
        low=0.0,
        high=10.0,
    )
    translational_parallax: bool = param(
        True,
        "Judge telling inliers by the translational part of the planar flow.",
        doc="The planar flow less the flow the camera's rotation alone would give, from the "
        "decomposition of the homography (given or nominal intrinsics). In a turn every "
        "pixel moves, near or far, and any surface passes the tolerance test; only the "
        "translational part tells a wall from the floor. Off: the whole planar flow.",
    )
    normal: bool = param(
        True,
        "The ground's normal lies near the camera's down axis.",
        doc="From the decomposition of its homography: with intrinsics (`--camera`, "
        "`--calibration`, a log's CameraInfo) its whole tilt, within `max_tilt_deg`; without "
        "them its lateral part, within `max_lateral_tilt_deg` (nominal intrinsics: a facade "
        "beside the road is rejected, a wall ahead is not).",
    )
    max_tilt_deg: float = param(
        45.0,
        "With intrinsics: the largest tilt of the ground's normal from the camera's down axis.",
        doc="A camera pitched down by p sees the floor's normal p and a wall's 90 - p from "
        "its down axis: 45 tells them apart for any pitch below 45 deg (at 40, a camera "
        "pitched 40 deg lost its floor).",
        unit="deg",
        low=0.0,
        high=90.0,
    )
    max_lateral_tilt_deg: float = param(
        40.0,
        "Without intrinsics: the largest sideways tilt of the ground's normal.",
        doc="Its lateral part from the nominal intrinsics' decomposition: a facade beside "
        "the road is tilted about 90 deg sideways. (45 gave the same IoU on the real clips "
        "but made the dashcam's plane fraction more sensitive to JPEG noise.)",
        unit="deg",
        low=0.0,
        high=90.0,
    )


@dataclass(frozen=True)
class ConfidenceParams(_Section):
    """Where the flow is trusted, and how untrusted pixels get their label (docs/method.md)."""

    SECTION = "confidence"

    fb_check: bool = param(
        True,
        "Forward–backward consistency of the flow.",
        doc="The flow from t to t−1 and back must return within `fb_tolerance_px` + "
        "`fb_tolerance_rel` · |u| (costs a second flow estimate a pair).",
    )
    fb_tolerance_px: float = param(
        1.0,
        "Absolute part of the round-trip tolerance (at the reference width).",
        unit="px",
        low=0.0,
        high=1e3,
    )
    fb_tolerance_rel: float = param(
        0.1, "Part of the round-trip tolerance growing with the flow.", low=0.0, high=10.0
    )
    texture_min: float = param(
        0.25,
        "Least smaller eigenvalue of the structure tensor; 0 = off.",
        doc="7x7 window, on the frame scaled to a standard deviation of 50 gray levels. "
        "Untextured asphalt, sky and glare have arbitrary flow.",
        low=0.0,
        high=1e6,
    )
    photometric: bool = param(
        True,
        "Untrusted pixels that the ground's motion explains in gray values are ground.",
        doc="A pixel whose gray value agrees with the previous frame warped by the ground's "
        "motion (mean absolute difference over 5x5 under `photometric_tolerance`) is ground "
        "even where its flow is untrusted or disagrees; untrusted pixels that do not agree "
        "are obstacles. Off: untrusted pixels are obstacles.",
    )
    photometric_tolerance: float = param(
        6.0, "Tolerance of the photometric test.", unit="gray levels", low=0.0, high=255.0
    )
    enclosed_share: float = param(
        0.9,
        "Untrusted obstacle patches whose border is at least this share ground are ground.",
        doc="A connected patch of untrusted pixels left obstacle (its flow cannot be "
        "trusted and the photometric test fails: a lane mark's aperture problem, glare) "
        "takes the label of the pixels around it when this share of its one-pixel border "
        "inside the image is ground. A textureless object keeps its trusted edges, which "
        "disagree with the ground, around it. 0 = off; above 1 never.",
        low=0.0,
        high=2.0,
    )


@dataclass(frozen=True)
class FieldParams(_Section):
    """Gradient (repulsive) and planar-flow (attractive) parts of the potential field."""

    SECTION = "field"

    sigma_px: float = param(
        12.0,
        "Gaussian sigma of the plane before the gradient, pixels.",
        doc="σ of the Gaussian G in g = ∇(G * d) (eq. 5).",
        unit="px",
        low=0.3,
        high=500.0,
        flag="--sigma",
    )
    repulsive_weight: float = param(
        1.0,
        "Weight of the gradient field.",
        doc="Weight of g (d is 0/255, as in the paper).",
        low=0.0,
        high=1e6,
        flag="--repulsive-weight",
    )
    attractive_weight: float = param(
        1.0,
        "Weight of the planar flow.",
        doc="Weight of −û on the plane (eq. 6).",
        low=0.0,
        high=1e6,
        flag="--attractive-weight",
    )
    grid_step_px: int = param(
        16,
        "Spacing of the arrow grid in the Rerun layers (display only).",
        unit="px",
        low=2,
        high=512,
    )


@dataclass(frozen=True)
class ControlParams(_Section):
    """Control law: T = Tm cos(theta), R = Rm sin(theta); beyond spot_turn_deg a spot turn."""

    SECTION = "control"

    max_translation_m: float = param(
        0.05,
        "Tm, largest translation per frame, metres.",
        doc="T = Tm cos θ.",
        unit="m",
        low=0.0,
        high=1e3,
        flag="--tm",
    )
    max_rotation_rad: float = param(
        0.2,
        "Rm, largest rotation per frame, radians.",
        doc="R = Rm sin θ, counter-clockwise positive.",
        unit="rad",
        low=0.0,
        high=math.pi,
        flag="--rm",
    )
    spot_turn_deg: float = param(
        60.0,
        "Above this |θ| the robot turns on the spot: T = 0, R = ±Rm towards the force.",
        doc="180 is the paper's law (T = Tm cos θ < 0 backs up, R = Rm sin θ, which is "
        "almost 0 for a force straight behind: a robot that cannot back up then stands "
        "still, sees no flow in the next pair and drives off on the angle of noise). 90: a "
        "force behind the robot turns it at full rate towards the force. 60 (the default): also a "
        "force far to the side turns on the spot instead of driving a wide arc beside an "
        "obstacle that has left the view (docs/simulate.md).",
        unit="deg",
        low=0.0,
        high=180.0,
    )
    force_speed_gain: float = param(
        0.0,
        "The simulator's robot scales T by min(1, gain |force| / reference); 0: off.",
        doc="The reference is a running mean of the force's size after full steps of Tm, "
        "so it does not depend on the resolution or the frame rate. 0 is the paper's law "
        "(the angle only). Applied by `vpcli simulate`, which keeps the reference across "
        "frames; analyze's T column is the per-frame law.",
        low=0.0,
        high=1e3,
    )
    min_motion_px: float = param(
        0.05,
        "Below this median planar-flow magnitude T = R = 0.",
        doc="The frame's status is then `no_motion`.",
        unit="px",
        low=0.0,
        high=1e3,
    )


@dataclass(frozen=True)
class FrameParams(_Section):
    """Which part of each frame is processed: a processing scale and a region of interest."""

    SECTION = "frames"

    scale: float = param(
        0.5,
        "Processing scale of the frames.",
        doc="640x480 input is processed at 320x240.",
        low=0.05,
        high=4.0,
        flag="--scale",
    )
    min_width_px: int = param(
        240,
        "The processing scale is raised (never above 1) where a frame would be narrower.",
        doc="Too few pixels to tell planes apart: a 320x240 camera is processed at 240x180 and "
        "a 256x96 one at 240x90, not at 160x120 and 128x48 (160 until 2026-12-24; "
        "docs/method.md, the processing width).",
        unit="px",
        low=0,
        high=100_000,
    )
    roi_px: tuple[int, int, int, int] | None = param(
        None,
        "Region of interest x,y,width,height in input pixels (cropped before scaling).",
        unit="px",
        flag="--roi",
        metavar="X,Y,W,H",
        rule=_roi_rule,
        allowed="x, y ≥ 0; width, height ≥ 8",
    )
    rectify: bool = param(
        True,
        "Remove the lens distortion of the intrinsics from every processed frame.",
        doc="Only with intrinsics that have distortion coefficients (`--camera` with more "
        "than four numbers, a calibration file or an MCAP log's `D`): each frame is resampled "
        "into the pinhole image of the same camera matrix before the flow, and the layers "
        "are in that rectified image. Off: the coefficients are recorded and ignored.",
    )


SECTIONS: tuple[tuple[str, type], ...] = (
    ("flow", FlowParams),
    ("plane", PlaneParams),
    ("ground", GroundParams),
    ("confidence", ConfidenceParams),
    ("field", FieldParams),
    ("control", ControlParams),
    ("frames", FrameParams),
    ("limits", LimitsParams),
)
"""The sections of the parameter file and their records: the pipeline's parameter table."""


@dataclass(frozen=True)
class PipelineParams:
    """Every parameter of the per-frame pipeline."""

    flow: FlowParams = dataclasses.field(default_factory=FlowParams)
    plane: PlaneParams = dataclasses.field(default_factory=PlaneParams)
    ground: GroundParams = dataclasses.field(default_factory=GroundParams)
    confidence: ConfidenceParams = dataclasses.field(default_factory=ConfidenceParams)
    field: FieldParams = dataclasses.field(default_factory=FieldParams)
    control: ControlParams = dataclasses.field(default_factory=ControlParams)
    frames: FrameParams = dataclasses.field(default_factory=FrameParams)
    limits: LimitsParams = dataclasses.field(default_factory=LimitsParams)

    def validate(self) -> PipelineParams:
        """Raise UsageError on a value of the wrong type or out of range; return self."""
        for name, _ in SECTIONS:
            check(getattr(self, name), name)
        return self

    def with_overrides(self, overrides: Mapping[str, Any]) -> PipelineParams:
        """Return a copy with ``{"section.key": value}`` overrides applied (None is skipped)."""
        result = self
        for dotted, value in overrides.items():
            if value is None:
                continue
            section, _, key = dotted.partition(".")
            if section not in dict(SECTIONS) or not key:
                known = ", ".join(name for name, _ in SECTIONS)
                raise UsageError(f"unknown parameter {dotted}; the sections are: {known}")
            record = set_values(getattr(result, section), {key: value}, section=section)
            result = replace(result, **{section: record})
        return result

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Return the parameters as nested plain dicts (TOML-ready)."""
        out: dict[str, dict[str, Any]] = {}
        for f in fields(self):
            section = getattr(self, f.name)
            out[f.name] = {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(section).items()
                if v is not None
            }
        return out


def load_params(path: Path | None, base: PipelineParams | None = None) -> PipelineParams:
    """Load parameters from a TOML file over ``base`` (defaults when None)."""
    params = base or PipelineParams()
    if path is None:
        return params
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError as exc:
        raise UsageError(f"config file not found: {path}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read config file {path}: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"invalid TOML in {path}: {exc}") from exc
    return params_from_mapping(data, base=params, origin=str(path))


def params_from_mapping(
    data: Mapping[str, Any], *, base: PipelineParams | None = None, origin: str = "config"
) -> PipelineParams:
    """Build parameters from nested ``{section: {key: value}}`` data over ``base``."""
    params = base or PipelineParams()
    sections = [name for name, _ in SECTIONS]
    overrides: dict[str, Any] = {}
    for section, table in data.items():
        if section not in sections:
            raise UsageError(f"{origin}: unknown section [{section}]; known: {sorted(sections)}")
        if not isinstance(table, Mapping):
            raise UsageError(f"{origin}: [{section}] must be a table")
        for key, value in table.items():
            overrides[f"{section}.{key}"] = value
    try:
        return params.with_overrides(overrides)
    except UsageError as exc:
        raise UsageError(f"{origin}: {exc}") from exc


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse one ``--set section.key=value``: the value as TOML, else as a bare string."""
    dotted, sep, raw = text.partition("=")
    dotted = dotted.strip()
    if not sep or "." not in dotted or not raw.strip():
        raise UsageError(f"--set must be section.key=value, got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word: --set flow.method=lk
    return dotted, value


def params_with_assignments(params: PipelineParams, assignments: list[str]) -> PipelineParams:
    """Apply ``--set section.key=value`` assignments in order (later ones win)."""
    for text in assignments:
        dotted, value = parse_assignment(text)
        try:
            params = params.with_overrides({dotted: value})
        except UsageError as exc:
            raise UsageError(f"--set {text}: {exc}") from exc
    return params


def params_to_toml(params: PipelineParams, *, header: str = "") -> str:
    """Serialise parameters as TOML that ``load_params`` reads back."""
    lines = [f"# {line}" for line in header.splitlines()]
    for section, table in params.to_dict().items():
        lines.append(f"\n[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {toml_value(value)}")
    return "\n".join(lines).lstrip("\n") + "\n"


def toml_value(value: Any) -> str:
    """Format one scalar or list as a TOML value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {show(value)} as TOML")


MAX_SECONDS = 1e9
"""Largest --start and --end, seconds (about 31 years; nanoseconds stay within int64)."""


@dataclass(frozen=True)
class FrameSelection:
    """Which frames of the input to analyse: a time window, a stride and a count.

    Options of analyze and batch, not sections of the parameter file: its messages name
    the options (``--every = 0 is out of range: must be >= 1``).
    """

    start_s: float = param(
        0.0,
        "Start at this time, seconds from the first frame.",
        unit="s",
        low=0.0,
        high=MAX_SECONDS,
        flag="--start",
        metavar="SECONDS",
    )
    end_s: float | None = param(
        None,
        "Stop after this time, seconds from the first frame.",
        unit="s",
        low=0.0,
        high=MAX_SECONDS,
        flag="--end",
        metavar="SECONDS",
    )
    every: int = param(1, "Analyse every N-th frame.", low=1, flag="--every", metavar="N")
    max_frames: int | None = param(
        None, "Read at most N frames.", low=1, flag="--max-frames", metavar="N"
    )

    def validate(self) -> FrameSelection:
        """Raise UsageError on an invalid selection; return self."""
        check(self, None)
        if self.end_s is not None and self.end_s <= self.start_s:
            raise UsageError(f"--end ({self.end_s}) must be after --start ({self.start_s})")
        return self


Fallback = Literal["keep", "rotate"]
FALLBACKS: tuple[str, ...] = get_args(Fallback)


@dataclass(frozen=True)
class CameraParams:
    """A camera on the robot: mounting, intrinsics, resolution and radial distortion.

    ``distortion_k1`` is OpenCV's first radial coefficient: a pixel at normalised
    undistorted position (x, y), r^2 = x^2 + y^2, appears at (x, y) (1 + k1 r^2), so
    ``cv2.undistortPoints`` with ``dist = [k1, 0, 0, 0, 0]`` removes it; k1 < 0 is barrel
    distortion (wide-angle lenses), 0 (the default) a pinhole.
    """

    height_m: float = param(0.4, "Camera height above the floor.", unit="m", low=0.02, high=5.0)
    pitch_deg: float = param(28.0, "Downward pitch.", unit="deg", low=-30.0, high=89.0)
    focal_px: float = param(300.0, "Focal length.", unit="px", low=10.0, high=10000.0)
    width_px: int = param(320, "Image width.", unit="px", low=16, high=4096)
    height_px: int = param(240, "Image height.", unit="px", low=16, high=4096)
    forward_offset_m: float = param(
        0.0, "Camera ahead of the robot's centre.", unit="m", low=-2.0, high=2.0
    )
    distortion_k1: float = param(
        0.0,
        "OpenCV's first radial distortion coefficient (k1 < 0: barrel).",
        doc="Must not fold the image corners back: k1 > -4 / (27 r^2), r the corner's "
        "distance from the principal point over the focal length.",
        low=-1.0,
        high=1.0,
    )

    def validate(self) -> CameraParams:
        """Raise UsageError on an out-of-range value; return self."""
        check(self, "camera")
        if self.distortion_k1 < 0:
            # r (1 + k1 r^2) grows only up to r = 1 / sqrt(-3 k1), where it reaches
            # 2 / (3 sqrt(-3 k1)); beyond it the lens would fold the image back.
            corner = self.corner_radius()
            limit = 2.0 / (3.0 * math.sqrt(-3.0 * self.distortion_k1))
            if corner >= limit:
                k1_min = -4.0 / (27.0 * corner * corner)
                raise UsageError(
                    f"camera.distortion_k1 = {self.distortion_k1!r} folds the image corners "
                    f"back (focal {self.focal_px:g} px, {self.width_px}x{self.height_px}): "
                    f"must be > {k1_min:.4f}"
                )
        return self

    def corner_radius(self) -> float:
        """Return the image corner's distance from the principal point over the focal length."""
        return math.hypot((self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0) / self.focal_px


@dataclass(frozen=True)
class MapParams:
    """The map sidecar's own keys (the top level of ``<map>.toml``)."""

    metres_per_pixel: float | None = param(
        None,
        "Map scale; required, in the sidecar or as --metres-per-pixel.",
        unit="m",
        low=1e-4,
        high=10.0,
    )
    obstacle_height_m: float = param(
        1.0, "Height of the walls the obstacles are extruded into.", unit="m", low=0.01, high=100.0
    )
    texture_seed: int = param(0, "Seeds the floor, wall and sky textures.", low=0, high=2**63 - 1)


@dataclass(frozen=True)
class StartParams:
    """The start pose: ``[start]`` of the map sidecar (world frame, docs/simulate.md)."""

    x_m: float | None = param(None, "Start x from the map's left edge; required.", unit="m")
    y_m: float | None = param(None, "Start y up from the map's bottom edge; required.", unit="m")
    heading_rad: float = param(0.0, "Start heading, counter-clockwise from +x.", unit="rad")
    heading_deg: float | None = param(
        None, "Start heading in degrees; replaces heading_rad when given.", unit="deg"
    )


@dataclass(frozen=True)
class SimParams:
    """Settings of one closed-loop run (the controller's own are in PipelineParams)."""

    steps: int = param(500, "Steps (frames) per trial.", low=1, high=10_000_000, flag="--steps")
    dt_s: float = param(
        0.1,
        "Seconds per step (video frame interval).",
        unit="s",
        low=1e-4,
        high=100.0,
        flag="--dt",
    )
    robot_radius_m: float = param(
        0.2,
        "Robot radius in metres.",
        doc="It must fit in the map: twice it less than the map's smaller side.",
        unit="m",
        low=0.0,
        high=100.0,
        flag="--robot-radius",
    )
    motion_error: float = param(
        0.0,
        "Relative error e: T and R are each multiplied by 1 + U(-e, e) every step.",
        low=0.0,
        high=1.0,
        flag="--motion-error",
    )
    plane_error: float = param(
        0.0,
        "Fraction of the detected plane's pixels flipped at random before the potential.",
        low=0.0,
        high=1.0,
        flag="--plane-error",
    )
    start_translation_m: float = param(
        0.05,
        "Translation of the first step, before the pipeline has a command.",
        doc="`vpcli simulate` sets it to `control.max_translation_m` unless it is set.",
        unit="m",
        low=0.0,
        high=10.0,
    )
    fallback: Fallback = param(
        "rotate",
        "Without a command (no plane / no motion): keep the last command, or rotate in place.",
        doc="`rotate` turns on the spot by Rm in the direction of the last turn, every "
        "`fallback_probe_every`-th step creeping forward by `fallback_creep` Tm. It is the "
        "default: a frame without a ground is mostly a wall close ahead, and keeping the last "
        "command drove on into it (docs/simulate.md).",
        flag="--fallback",
    )
    fallback_creep: float = param(
        0.1,
        "With `fallback = rotate`, the share of Tm a probe step moves forward while it turns.",
        doc="A turn on the spot has no parallax: every pixel fits its homography, no plane "
        "normal follows from it, and with intrinsics the ground rule finds no ground in the "
        "next pair either, so a robot that only turned would turn for ever. A tenth of Tm "
        "(5 mm at 0.05 m) is enough parallax for the next pair to show the ground again.",
        low=0.0,
        high=1.0,
    )
    fallback_probe_every: int = param(
        5,
        "Every this many steps in a row on the spot (no command, or the law's spot turn) probe.",
        doc="The other steps turn on the spot (T = 0), so a robot that faces an obstacle too "
        "close to show the floor turns away from it instead of creeping on into it. Steps "
        "without a command (with `fallback = rotate`) and the control law's turns on the "
        "spot (`control.spot_turn_deg`) count together.",
        low=1,
        high=1_000_000,
    )
    fallback_probe_back: bool = param(
        True,
        "Every second probe of a run of steps on the spot moves back by the creep, not forward.",
        doc="The probes then move the robot forward and back by turns, and a long turn on the "
        "spot does not creep into the obstacle it turns away from (it did: 4-6 mm a probe, "
        "0.225 m to 0.200 m clearance in 40 steps, docs/simulate.md). Off: every probe "
        "creeps forward. Runs even without `allow_reverse`.",
    )
    keep_spot_turn: bool = param(
        True,
        "A turn on the spot (control.spot_turn_deg) that follows one keeps its direction.",
        doc="While the force points behind the robot its lateral sign is mostly noise (a "
        "force straight behind, the plane error): without this the robot may turn back "
        "towards the obstacle it was turning away from (docs/simulate.md).",
    )
    spot_turn_steps: int = param(
        20,
        "After this many steps in a row on the spot only a force behind (over 90°) turns so.",
        doc="A pair after a turn on the spot sees the turn: its force points to the side "
        "(θ near ±90°) whatever lies ahead, and with `control.spot_turn_deg` below 90 the "
        "robot would turn on the spot for ever. After this many steps (20: 0.5 rad at Rm "
        "0.025) the law applies up to 90° (T = Tm cos θ > 0) until the force points "
        "within `control.spot_turn_deg` again.",
        low=1,
        high=1_000_000,
    )
    memory: bool = param(
        True,
        "Refuse a step that brings the robot near an obstacle seen standing on the floor lately.",
        doc="The camera sees the floor only from some distance ahead and within its field of "
        "view, so an obstacle the robot turned away from or came alongside is out of sight "
        "while it is closest. The robot remembers where obstacles stood (their feet in the "
        "plane image), moves the points by its own commands, and turns away on the spot "
        "instead of a step that would bring its disc within `memory_margin_m` of one "
        "(`vpcli/sim/memory.py`, docs/simulate.md).",
    )
    memory_after_spot_turns: bool = param(
        False,
        "With `memory`, also learn from the pair after a step that did not translate.",
        doc="A pair after a turn on the spot has no parallax: any planar motion explains the "
        "whole view, and a pair that was still called plane there showed the whole view free "
        "and forgot the pillar beside the robot (docs/simulate.md). Off: the memory keeps "
        "what it knew over such pairs (the robot's own command tells it had T = 0).",
    )
    memory_climb: bool = param(
        True,
        "With `memory`, take each foot nearer by the plane test's climb up a face.",
        doc="A face standing on the floor passes the plane test up to where its flow differs "
        "from the floor's behind it by the tolerance, so the plane climbs it and a foot taken "
        "from the plane lies too far: up to (1 + r) times along its ray, with r = "
        "`plane.tolerance_rel` + `plane.tolerance_px` / |û| at the foot (|û| at least "
        "`ground.min_parallax_px`). The foot is taken that much nearer: where the face can "
        "stand at the nearest. The flow's own smoothing carries the plane further up a face "
        "than that (docs/simulate.md); this part follows from the test. Off: the foot where "
        "the plane ends.",
    )
    memory_margin_m: float = param(
        0.08,
        "With `memory`, the least gap a step may leave between the disc and a remembered foot.",
        unit="m",
        low=0.0,
        high=10.0,
    )
    memory_steps: int = param(
        1000,
        "With `memory`, steps a foot out of view is remembered at most.",
        doc="A foot in view is replaced by what the view shows at every frame with a plane. "
        "150 until 2026-12-23, when `memory_distance_m` took over: a long turn on the spot "
        "beside a pillar wore its feet out by steps.",
        low=1,
        high=1_000_000,
    )
    memory_distance_m: float = param(
        1.5,
        "With `memory`, distance driven after which a foot out of view is forgotten.",
        doc="The points move by the robot's own commands, so their error grows with the "
        "distance driven; a turn on the spot does not wear them out.",
        unit="m",
        low=0.01,
        high=1000.0,
    )
    memory_range_m: float = param(
        1.0,
        "With `memory`, feet are taken from the view up to this far from the robot's centre.",
        unit="m",
        low=0.05,
        high=100.0,
    )
    allow_reverse: bool = param(
        False,
        "Execute T < 0 (the camera cannot see behind; off: T is clipped at 0).",
        flag="--allow-reverse",
    )

    def validate(self) -> SimParams:
        """Raise UsageError on a value of the wrong type or out of range; return self."""
        return check(self, "sim")


@dataclass(frozen=True)
class TrialParams:
    """How many trials a simulation runs, their seed and how their starts vary."""

    count: int = param(1, "Number of seeded trials.", low=1, high=100_000, flag="--trials")
    seed: int = param(0, "Random seed.", low=0, high=2**63 - 1, flag="--seed")
    start_jitter_m: float = param(
        0.0,
        "Random start offset per trial, up to this many metres in x and y.",
        doc="At most the map's larger side.",
        unit="m",
        low=0.0,
        flag="--start-jitter",
    )
    heading_jitter_deg: float = param(
        0.0,
        "Random start heading offset per trial, up to this many degrees.",
        unit="deg",
        low=0.0,
        high=180.0,
        flag="--heading-jitter-deg",
    )

    def validate(self) -> TrialParams:
        """Raise UsageError on a value of the wrong type or out of range; return self."""
        return check(self, "trials")


SIM_SECTIONS: tuple[tuple[str, type], ...] = (
    ("sim", SimParams),
    ("trials", TrialParams),
    ("camera", CameraParams),
    ("start", StartParams),
    ("map", MapParams),
)
"""The simulator's sections of the parameter table (``vpcli simulate --set``)."""
