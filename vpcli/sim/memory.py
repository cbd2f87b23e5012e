"""The robot's short memory of where obstacles stand on the floor, for what leaves the view.

The camera sees the floor only from some distance ahead (0.34 m for the default camera)
and within its field of view, so an obstacle the robot has turned away from, or has come
alongside, is out of sight while it is closest: a turn on the spot in front of a pillar,
then a drive past it, scrapes it with the robot's side. The memory keeps the floor points
where obstacles were seen standing (their feet in the plane image), in the robot's frame,
moved by the robot's own commands; a step that would bring the robot's disc within a
margin of one is refused (docs/simulate.md, "The side memory"). It is the robot's, not the
method's: the core pipeline keeps no such state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.config import CameraParams
from vpcli.core.camera import CameraIntrinsics
from vpcli.core.plane import planar_flow_at
from vpcli.core.records import ImageU8

F64 = npt.NDArray[np.float64]

FOOT_WINDOW = 0.06
"""Side of the box filter that finds solid obstacle in the plane image, as a share of its
height (7 px at 120 rows): the plane error's scattered flipped pixels are not obstacles
(20 % flipped fill 0.6 of a 7 x 7 box with a chance of 3e-10)."""
FOOT_SHARE = 0.6
"""Share of obstacle pixels in that box from which a pixel counts as solid obstacle."""


@dataclass(frozen=True)
class GroundTest:
    """The plane test of the pair a plane image comes from: the ground's motion and tolerance.

    A face standing on the floor passes that test up to where its flow differs from the
    floor's seen at the same pixel by the tolerance: a face point at depth Z and the floor
    point behind it on the same ray, at Z', differ by |û| (Z'/Z - 1) under the camera's
    translation, so the plane climbs the face up to Z' = (1 + r) Z with
    r = tolerance_rel + tolerance_px / |û|, and a foot taken from the plane lies that much
    too far along its ray (docs/simulate.md, "The side memory").
    """

    matrix: F64
    """The ground's motion, from the plane image's pixels to the other frame's."""
    tolerance_px: float
    """The test's absolute tolerance at the plane image's size."""
    tolerance_rel: float
    least_flow_px: float
    """The least |û| the climb is worked out with (``ground.min_parallax_px`` at this size):
    below it the test tells nothing, and the climb would have no bound."""

    def climb(self, pixels: F64) -> F64:
        """Return r at the pixels (N, 2: column, row): a foot there is up to 1 + r too far."""
        xs = pixels[:, 0].astype(np.float32)
        ys = pixels[:, 1].astype(np.float32)
        ux, uy = planar_flow_at(self.matrix, xs, ys)
        flow = np.maximum(np.hypot(ux, uy).astype(np.float64), self.least_flow_px)
        return np.asarray(self.tolerance_rel + self.tolerance_px / flow, np.float64)


class SideMemory:
    """Floor points (robot frame: x ahead, y left, metres) where obstacles were seen standing."""

    def __init__(
        self,
        camera: CameraParams,
        intrinsics: CameraIntrinsics,
        *,
        radius_m: float,
        margin_m: float,
        steps: int,
        range_m: float,
        distance_m: float = math.inf,
    ) -> None:
        """Remember the feet seen up to ``range_m`` ahead of the robot until it has driven
        ``distance_m`` or taken ``steps`` steps since they were last in view.

        ``intrinsics`` are those of the plane images it will observe (processing size),
        with their radial distortion k1 if any: none when the pipeline rectifies the frames.
        """
        self.camera = camera
        self.intrinsics = intrinsics
        self.reach_m = radius_m + margin_m
        self.steps = steps
        self.range_m = range_m
        self.points: F64 = np.zeros((0, 2))
        self.distance_m = distance_m
        self.ages = np.zeros(0, np.int64)
        self.travelled_m = np.zeros(0, np.float64)
        """Distance the robot has driven since each point was last in view."""
        self._pitch = math.radians(camera.pitch_deg)
        self._k1 = intrinsics.distortion[0] if intrinsics.has_distortion else 0.0
        """The radial distortion of the plane images: none once the pipeline rectified them."""

    def observe(self, plane: ImageU8, *, cut_rows: int = 0, test: GroundTest | None = None) -> None:
        """Replace what the view now shows: forget the points in it, add the feet it shows.

        ``cut_rows`` top rows are beyond the ground's horizon (``PairStart.cut_rows``): not
        plane, but not seen as obstacle either, so they neither show feet nor free floor.
        ``test``: the pair's plane test, whose climb up a face the feet are taken nearer by.
        """
        if len(self.points):
            keep = ~self.in_view(self.points, from_row=cut_rows)
            self._keep(keep)
        feet = self.feet(plane, cut_rows=cut_rows, test=test)
        self.points = np.concatenate([self.points, feet])
        self.ages = np.concatenate([self.ages, np.zeros(len(feet), np.int64)])
        self.travelled_m = np.concatenate([self.travelled_m, np.zeros(len(feet))])

    def remember(self, points: F64, *, ages: npt.NDArray[np.int64] | None = None) -> None:
        """Replace the points (robot frame, metres) with these, just seen unless ``ages``."""
        self.points = np.asarray(points, np.float64).reshape(-1, 2)
        n = len(self.points)
        self.ages = np.zeros(n, np.int64) if ages is None else np.asarray(ages, np.int64)
        self.travelled_m = np.zeros(n)

    def _keep(self, keep: npt.NDArray[np.bool_]) -> None:
        """Keep only the points where ``keep`` is true."""
        self.points, self.ages = self.points[keep], self.ages[keep]
        self.travelled_m = self.travelled_m[keep]

    def move(self, translation_m: float, rotation_rad: float) -> None:
        """Move the points by a step of the robot (T along heading + R/2, then R); age them.

        A point is forgotten after ``steps`` steps or ``distance_m`` driven, and beyond
        twice ``range_m``. A turn on the spot moves the points but wears them out only by
        steps: what stood beside the robot still does.
        """
        if not len(self.points):
            return
        half = 0.5 * rotation_rad
        shifted = self.points - translation_m * np.array([math.cos(half), math.sin(half)])
        c, s = math.cos(rotation_rad), math.sin(rotation_rad)
        self.points = shifted @ np.array([[c, -s], [s, c]])
        self.ages = self.ages + 1
        self.travelled_m = self.travelled_m + abs(translation_m)
        keep = (self.ages <= self.steps) & (self.travelled_m <= self.distance_m)
        self._keep(keep & (np.hypot(*self.points.T) <= 2.0 * self.range_m))

    def blocking_side(self, translation_m: float, rotation_rad: float) -> int | None:
        """Return the side (1 left, -1 right) of the nearest point the step would bring the
        robot's disc nearer than the margin to, or None when the step is free."""
        if translation_m <= 0.0 or not len(self.points):
            return None
        half = 0.5 * rotation_rad
        centre = translation_m * np.array([math.cos(half), math.sin(half)])
        before = np.hypot(*self.points.T)
        after = np.hypot(*(self.points - centre).T)
        hit = (after < self.reach_m) & (after < before)
        if not hit.any():
            return None
        nearest = self.points[hit][int(np.argmin(after[hit]))]
        return 1 if nearest[1] >= 0.0 else -1

    def feet(self, plane: ImageU8, *, cut_rows: int = 0, test: GroundTest | None = None) -> F64:
        """Return the floor points where solid obstacle stands lowest in each column of the
        plane image (255 plane), up to ``range_m`` ahead; the bottom row where it reaches it.

        Not in the ``cut_rows`` top rows: the box filter sees only the rows below them.
        With the pair's plane ``test``, each point is taken nearer along its ray by the
        test's climb up a face (``GroundTest``): at the nearest the face can stand.
        """
        pixels = self.foot_pixels(plane, cut_rows=cut_rows)
        if not len(pixels):
            return np.zeros((0, 2))
        points, seen = self._to_floor(pixels)
        if test is not None and len(points):
            # the camera-centred floor vector of each foot, shortened by the climb
            ahead = points[:, 0] - self.camera.forward_offset_m
            factor = 1.0 / (1.0 + test.climb(pixels[seen]))
            points = np.stack(
                [ahead * factor + self.camera.forward_offset_m, points[:, 1] * factor], axis=1
            )
        near: F64 = points[np.hypot(*points.T) <= self.range_m]
        return near

    def foot_pixels(self, plane: ImageU8, *, cut_rows: int = 0) -> F64:
        """Return the pixels (N, 2: column, row) where solid obstacle stands lowest in each
        column of the plane image, in the rows that can see the floor up to ``range_m``."""
        h = plane.shape[0]
        far = self._row_at(self.range_m + abs(self.camera.forward_offset_m))
        top = 0 if self._k1 else max(0, min(h - 1, math.floor(far)))
        k = max(3, round(FOOT_WINDOW * h) | 1)
        top = max(top, cut_rows)
        if top >= h:
            return np.zeros((0, 2))
        # outside the image counts as not obstacle: a reflected border would count the
        # few pixels of a corner several times, and their noise with them
        obstacle = (plane[top:] == 0).astype(np.float32)
        share = cv2.blur(obstacle, (k, k), borderType=cv2.BORDER_CONSTANT)
        solid = share >= FOOT_SHARE
        found = solid.any(axis=0)
        rows = top + (solid.shape[0] - 1 - np.argmax(solid[::-1], axis=0))
        cols = np.flatnonzero(found).astype(np.float64)
        return np.stack([cols, rows[found].astype(np.float64)], axis=1)

    def to_floor(self, pixels: F64) -> F64:
        """Return the floor points the pixels (N, 2: column, row) below the horizon see."""
        return self._to_floor(pixels)[0]

    def _to_floor(self, pixels: F64) -> tuple[F64, npt.NDArray[np.bool_]]:
        """Return the floor points the pixels below the horizon see, and which pixels those are."""
        k = self.intrinsics
        matrix = np.array([[k.fx_px, 0, k.cx_px], [0, k.fy_px, k.cy_px], [0, 0, 1]], np.float64)
        dist = np.array([self._k1, 0.0, 0.0, 0.0, 0.0])
        norm = cv2.undistortPoints(pixels.reshape(-1, 1, 2), matrix, dist).reshape(-1, 2)
        xn, yn = norm[:, 0], norm[:, 1]
        down = math.sin(self._pitch) + yn * math.cos(self._pitch)
        ok = down > 1e-6
        t = self.camera.height_m / down[ok]
        ahead = t * (math.cos(self._pitch) - yn[ok] * math.sin(self._pitch))
        return np.stack([ahead + self.camera.forward_offset_m, -t * xn[ok]], axis=1), ok

    def in_view(self, points: F64, *, from_row: int = 0) -> npt.NDArray[np.bool_]:
        """Return which floor points (robot frame) the camera sees, up to ``range_m``, in the
        image rows from ``from_row`` down."""
        k = self.intrinsics
        f = points[:, 0] - self.camera.forward_offset_m
        z = f * math.cos(self._pitch) + self.camera.height_m * math.sin(self._pitch)
        y = -f * math.sin(self._pitch) + self.camera.height_m * math.cos(self._pitch)
        x = -points[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            xn, yn = x / z, y / z
            gain = 1.0 + self._k1 * (xn * xn + yn * yn)
            u = k.fx_px * xn * gain + k.cx_px
            v = k.fy_px * yn * gain + k.cy_px
        near = np.hypot(*points.T) <= self.range_m
        inside = (u >= 0) & (u <= k.width_px - 1) & (v >= from_row) & (v <= k.height_px - 1)
        return np.asarray((z > 0) & near & inside)

    def _row_at(self, distance_m: float) -> float:
        """Return the image row of the floor ``distance_m`` ahead of the camera (pinhole)."""
        k = self.intrinsics
        depression = math.atan2(self.camera.height_m, distance_m)
        return k.cy_px + k.fy_px * math.tan(depression - self._pitch)


def to_world(points: F64, x_m: float, y_m: float, heading_rad: float) -> F64:
    """Return robot-frame points (N, 2: ahead, left) in the world frame of a pose."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    world: F64 = points @ np.array([[c, s], [-s, c]]) + np.array([x_m, y_m])
    return world
