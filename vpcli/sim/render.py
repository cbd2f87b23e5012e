"""A textured camera renderer of a map's floor, extruded obstacles and moving boxes, with truth.

Camera: at ``height_m`` above the floor, looking along the robot's heading, pitched down by
``pitch_deg``; image x right, y down, principal point at the image centre, optional radial
distortion (``distortion_k1``, OpenCV's model). Each pixel's ray is fixed in the robot
frame, so per frame only a fan of horizontal rays is cast against the occupancy grid (one
per azimuth bin). Each pixel then takes the wall face its bin hit, intersects its own ray
with that face's plane, and sees the wall if it reaches it before the floor and below the
obstacle height; the floor otherwise, or the far background (sky, at infinity: it does not
move when the camera translates) when it points above the horizon or over a wall. Moving
boxes given per frame are intersected exactly (slab test per pixel) and hide whatever is
behind them. Rendering is supersampled and area-averaged; the truth masks are the share
of a pixel's subsamples that see the floor (>= 0.5), the sky or a moving box (> 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.core.camera import CameraIntrinsics
from vpcli.core.records import ImageU8
from vpcli.sim.appearance import Appearance
from vpcli.sim.maps import CameraParams, EnvMap, MovingBox, Pose

FloatArray = npt.NDArray[np.float32]
F64Array = npt.NDArray[np.float64]

TEXTURE_MPP = 0.01
"""Texture resolution on the floor and on walls, metres per texture pixel."""
WALL_TEXTURE_LENGTH_M = 10.24
"""Walls repeat their texture every this many metres along the wall."""
FLOOR_TEXTURE_M = 20.48
"""The floor texture repeats every this many metres in x and y (maps larger than this)."""
SKY_COLUMNS = 2048
SKY_ROWS = 512
MOVER_COLUMNS = 1024
MOVER_ROWS = 512
"""Moving boxes repeat their texture every 10.24 m around and 5.12 m up."""


@dataclass(frozen=True)
class RenderedFrame:
    """One rendered camera frame and its ground truth."""

    image: ImageU8
    floor_mask: ImageU8
    """255 where the pixel sees the floor, 0 elsewhere (walls, sky, moving boxes)."""
    sky_mask: ImageU8 | None = None
    """255 where the pixel sees the far background (sky)."""
    mover_mask: ImageU8 | None = None
    """255 where the pixel sees a moving box (all 0 when none was given)."""


def undistort_normalised(xd: F64Array, yd: F64Array, k1: float) -> tuple[F64Array, F64Array]:
    """Invert x_d = x (1 + k1 r^2) on normalised coordinates (Newton on the radius).

    From r = r_d, Newton's steps approach the root monotonically for either sign of k1
    while r (1 + k1 r^2) increases, which ``CameraParams.validate`` guarantees in the image.
    """
    rd = np.hypot(xd, yd)
    r = rd.copy()
    for _ in range(50):
        step = (r * (1.0 + k1 * r * r) - rd) / (1.0 + 3.0 * k1 * r * r)
        r -= step
        if float(np.max(np.abs(step))) < 1e-12:
            break
    scale = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
    return xd * scale, yd * scale


def distort_normalised(x: F64Array, y: F64Array, k1: float) -> tuple[F64Array, F64Array]:
    """Apply x_d = x (1 + k1 r^2) to normalised undistorted coordinates."""
    g = 1.0 + k1 * (x * x + y * y)
    return x * g, y * g


def camera_intrinsics(camera: CameraParams) -> CameraIntrinsics:
    """Return the intrinsics of a rendered camera (principal point at the centre, its k1)."""
    cx, cy = (camera.width_px - 1) / 2.0, (camera.height_px - 1) / 2.0
    k1 = camera.distortion_k1
    return CameraIntrinsics(
        camera.focal_px,
        camera.focal_px,
        cx,
        cy,
        camera.width_px,
        camera.height_px,
        distortion=(k1, 0.0, 0.0, 0.0) if k1 != 0.0 else (),
        distortion_model="plumb_bob" if k1 != 0.0 else "",
    )


def horizon_row_px(camera: CameraParams) -> float:
    """Return the image row (pixel centres from 0) of the horizon: y = cy - f tan(pitch).

    This and the other row helpers below assume a pinhole (distortion_k1 = 0).
    """
    cy = (camera.height_px - 1) / 2.0
    return cy - camera.focal_px * math.tan(math.radians(camera.pitch_deg))


def floor_row_px(camera: CameraParams, distance_m: float) -> float:
    """Return the image row where the floor at a horizontal distance ahead is seen."""
    cy = (camera.height_px - 1) / 2.0
    depression = math.atan2(camera.height_m, distance_m)
    return cy + camera.focal_px * math.tan(depression - math.radians(camera.pitch_deg))


def wall_top_row_px(camera: CameraParams, distance_m: float, wall_height_m: float) -> float:
    """Return the image row where the top edge of a wall at a distance ahead is seen."""
    cy = (camera.height_px - 1) / 2.0
    elevation = math.atan2(wall_height_m - camera.height_m, distance_m)
    return cy + camera.focal_px * math.tan(-elevation - math.radians(camera.pitch_deg))


def floor_homography(camera: CameraParams) -> F64Array:
    """Return the 3x3 homography from robot-frame floor points (forward, left, 1) to pixels."""
    phi = math.radians(camera.pitch_deg)
    f = camera.focal_px
    cx, cy = (camera.width_px - 1) / 2.0, (camera.height_px - 1) / 2.0
    h = camera.height_m
    # camera coordinates of a floor point (a, b, 0), camera h above the robot origin:
    # X = -b, Y = h cos(phi) - a sin(phi), Z = a cos(phi) + h sin(phi).
    to_cam = np.array(
        [
            [0.0, -1.0, 0.0],
            [-math.sin(phi), 0.0, h * math.cos(phi)],
            [math.cos(phi), 0.0, h * math.sin(phi)],
        ]
    )
    k = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    out: F64Array = k @ to_cam
    return out


class Renderer:
    """Renders gray camera frames and ground-truth floor masks of a map at given poses."""

    def __init__(self, env: EnvMap, *, supersample: int = 2) -> None:
        self.env = env
        self.camera = env.camera.validate()
        self.appearance: Appearance = env.appearance.validate()
        self.supersample = supersample
        self._build_textures()
        self._build_rays()
        self._build_grid()

    def _build_textures(self) -> None:
        """Make the floor, wall and sky textures and stack them into one atlas."""
        env = self.env
        seed = env.texture_seed
        period = round(FLOOR_TEXTURE_M / TEXTURE_MPP)
        fh = min(math.ceil(env.height_m / TEXTURE_MPP) + 2, period)
        fw = min(math.ceil(env.width_m / TEXTURE_MPP) + 2, period)
        if env.open_border:  # the floor goes on beyond the map: tile it everywhere
            fh = fw = period
        self._floor_period = (fw if fw == period else 0, fh if fh == period else 0)
        look = env.appearance
        tile = look.floor.make(fh, fw, seed * 3 + 1)
        if look.lane_marks:
            tile = self._paint_lane_marks(tile)
        # one extra row and column, wrapped, so bilinear sampling is seamless at the period
        floor = np.pad(tile, ((0, 1), (0, 1)), mode="wrap")
        fh, fw = floor.shape
        wh = math.ceil(env.obstacle_height_m / TEXTURE_MPP) + 2
        ww = round(WALL_TEXTURE_LENGTH_M / TEXTURE_MPP)
        wall = look.wall.make(wh, ww, seed * 3 + 2)
        sky = look.sky.make(SKY_ROWS, SKY_COLUMNS, seed * 3 + 3)
        width = max(fw, ww, SKY_COLUMNS)
        pad = 4
        mover = look.mover.make(MOVER_ROWS, MOVER_COLUMNS, seed * 3 + 4)
        atlas = np.zeros((fh + wh + SKY_ROWS + MOVER_ROWS + 3 * pad, width), np.uint8)
        atlas[:fh, :fw] = floor
        self._wall_row0 = fh + pad
        atlas[self._wall_row0 : self._wall_row0 + wh, :ww] = wall
        self._sky_row0 = self._wall_row0 + wh + pad
        atlas[self._sky_row0 : self._sky_row0 + SKY_ROWS, :SKY_COLUMNS] = sky
        self._mover_row0 = self._sky_row0 + SKY_ROWS + pad
        atlas[self._mover_row0 : self._mover_row0 + MOVER_ROWS, :MOVER_COLUMNS] = mover
        self._atlas = atlas
        self._wall_cols = ww

    def _paint_lane_marks(self, tile: ImageU8) -> ImageU8:
        """Return the floor tile with the lane marks painted on (world x along columns).

        Each texel takes the share of its area that a mark covers, so the marks' edges and
        centre lines are exact to well under a texel.
        """
        th, tw = tile.shape
        half = TEXTURE_MPP / 2
        x_m = np.arange(tw, dtype=np.float64) * TEXTURE_MPP
        y_m = self.env.height_m - np.arange(th, dtype=np.float64) * TEXTURE_MPP
        periodic_y = self._floor_period[1] > 0
        out = tile.astype(np.float64)
        for mark in self.env.appearance.lane_marks:
            dy = y_m - mark.y_m
            if periodic_y:
                dy = np.mod(dy + FLOOR_TEXTURE_M / 2, FLOOR_TEXTURE_M) - FLOOR_TEXTURE_M / 2
            cov_y = np.clip((mark.width_m / 2 + half - np.abs(dy)) / TEXTURE_MPP, 0.0, 1.0)
            cov_x = np.ones(tw)
            if mark.gap_m > 0:
                cycle = mark.dash_m + mark.gap_m
                p = np.mod(x_m - mark.x0_m, cycle)
                cov_x = np.zeros(tw)
                for start in (-cycle, 0.0, cycle):  # the dash of this cycle and its neighbours
                    lo = np.maximum(p - half, start)
                    hi = np.minimum(p + half, start + mark.dash_m)
                    cov_x += np.clip(hi - lo, 0.0, TEXTURE_MPP) / TEXTURE_MPP
            cov = np.outer(cov_y, np.minimum(cov_x, 1.0))
            out += cov * (mark.gray - out)
        painted: ImageU8 = np.clip(out + 0.5, 0, 255).astype(np.uint8)
        return painted

    def _build_rays(self) -> None:
        """Precompute each (supersampled) pixel's ray in the robot frame."""
        cam = self.camera
        s = self.supersample
        w, h = cam.width_px * s, cam.height_px * s
        cx, cy = (cam.width_px - 1) / 2.0, (cam.height_px - 1) / 2.0
        ub = (np.arange(w, dtype=np.float64) + 0.5) / s - 0.5
        vb = (np.arange(h, dtype=np.float64) + 0.5) / s - 0.5
        xn, yn = np.meshgrid((ub - cx) / cam.focal_px, (vb - cy) / cam.focal_px)
        if cam.distortion_k1 != 0.0:
            xn, yn = undistort_normalised(xn, yn, cam.distortion_k1)
        phi = math.radians(cam.pitch_deg)
        fwd = math.cos(phi) - yn * math.sin(phi)
        left = -xn
        up = -math.sin(phi) - yn * math.cos(phi)
        hn = np.hypot(fwd, left)
        azimuth = np.arctan2(left, fwd)
        slope = up / hn  # height change per metre of horizontal travel
        elevation = np.arctan2(up, hn)
        down = up < 0
        floor_r = np.where(down, cam.height_m / np.where(down, -slope, 1.0), np.inf)
        self._azimuth = azimuth.astype(np.float32)
        self._fwd_n = (fwd / hn).astype(np.float32)
        self._left_n = (left / hn).astype(np.float32)
        self._slope = slope.astype(np.float32)
        self._floor_r = floor_r.astype(np.float32)
        norm = np.sqrt(1.0 + slope * slope)
        self._unit = tuple(
            (c / norm).astype(np.float32) for c in (fwd / hn, left / hn, slope)
        )  # the unit ray in the robot frame (forward, left, up), for the highlights
        self._sky_y = (
            self._sky_row0 + np.clip((0.5 - elevation / math.pi) * (SKY_ROWS - 1), 0, SKY_ROWS - 1)
        ).astype(np.float32)
        # azimuth bins: one ray per bin is cast against the map each frame
        nbins = 2 * w
        lo, hi = float(azimuth.min()), float(azimuth.max())
        self._bin_azimuth = np.linspace(lo, hi, nbins)
        step = (hi - lo) / max(nbins - 1, 1)
        self._bin = np.clip(np.rint((azimuth - lo) / max(step, 1e-12)), 0, nbins - 1)
        self._bin = self._bin.astype(np.intp)

    def _build_grid(self) -> None:
        """Pad the occupancy grid (y up) with a border of obstacle cells; set the ray range."""
        env = self.env
        self._occ = np.pad(env.occupied[::-1], 1, constant_values=not env.open_border)
        diag = math.hypot(env.width_m, env.height_m) + 2 * env.metres_per_pixel
        finite = np.isfinite(self._floor_r)
        if finite.all():
            self._range_m = min(diag, float(self._floor_r.max()) + env.metres_per_pixel)
        else:
            self._range_m = diag
        self._march_m = 0.45 * env.metres_per_pixel
        self._samples = np.arange(1, math.ceil(self._range_m / self._march_m) + 2) * self._march_m

    def camera_pose(self, pose: Pose) -> Pose:
        """Return the camera's ground position and heading for a robot pose."""
        off = self.camera.forward_offset_m
        return Pose(
            pose.x_m + off * math.cos(pose.heading_rad),
            pose.y_m + off * math.sin(pose.heading_rad),
            pose.heading_rad,
        )

    def cast(self, pose: Pose) -> tuple[F64Array, npt.NDArray[np.bool_], F64Array]:
        """Cast the bin rays: return per bin the face axis (x face?) and plane coordinate.

        Returns (hit, x_face, plane_m): whether the ray hit a wall within range, whether
        the face is perpendicular to x (a plane x = plane_m) or to y (y = plane_m).
        """
        mpp = self.env.metres_per_pixel
        ang = pose.heading_rad + self._bin_azimuth
        dx, dy = np.cos(ang), np.sin(ang)
        t = self._samples
        px = pose.x_m + dx[:, None] * t[None, :]
        py = pose.y_m + dy[:, None] * t[None, :]
        ix = np.floor(px / mpp).astype(np.intp) + 1
        iy = np.floor(py / mpp).astype(np.intp) + 1
        gh, gw = self._occ.shape
        np.clip(ix, 0, gw - 1, out=ix)
        np.clip(iy, 0, gh - 1, out=iy)
        occ = self._occ[iy, ix]
        hit = occ.any(axis=1)
        k = np.argmax(occ, axis=1)
        rows = np.arange(len(ang))
        # cells of the last free sample (a) and the first occupied one (b); the march step
        # is under a cell, so they differ by at most one in each index.
        kp = np.maximum(k - 1, 0)
        ax, ay = ix[rows, kp], iy[rows, kp]
        bx, by = ix[rows, k], iy[rows, k]
        with np.errstate(divide="ignore", invalid="ignore"):
            xb = (np.maximum(ax, bx) - 1) * mpp
            yb = (np.maximum(ay, by) - 1) * mpp
            tx = np.where(np.abs(dx) > 1e-12, (xb - pose.x_m) / dx, np.inf)
            ty = np.where(np.abs(dy) > 1e-12, (yb - pose.y_m) / dy, np.inf)
        diag = (ax != bx) & (ay != by)
        # diagonal step: the ray passes through the cell beside the corner it crosses first
        first_x = tx < ty
        side_occ = np.where(first_x, self._occ[ay, bx], self._occ[by, ax])
        x_face = np.where(diag, first_x == side_occ, ax != bx)
        plane = np.where(x_face, xb, yb)
        return hit.astype(np.float64), x_face, plane.astype(np.float64)

    def render(self, pose: Pose, movers: tuple[MovingBox, ...] = ()) -> RenderedFrame:
        """Render the gray image and the ground-truth masks seen from a robot pose.

        ``movers``: obstacles with their own pose in this frame (e.g. a vehicle ahead).
        """
        cam_pose = self.camera_pose(pose)
        hit_b, xface_b, plane_b = self.cast(cam_pose)
        env = self.env
        c = np.float32(math.cos(cam_pose.heading_rad))
        s_ = np.float32(math.sin(cam_pose.heading_rad))
        x0, y0 = np.float32(cam_pose.x_m), np.float32(cam_pose.y_m)
        dxw = c * self._fwd_n - s_ * self._left_n
        dyw = s_ * self._fwd_n + c * self._left_n
        b = self._bin
        xface = xface_b[b]
        plane = plane_b[b].astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            r_wall = np.where(xface, (plane - x0) / dxw, (plane - y0) / dyw)
        r_wall[(hit_b[b] == 0) | ~(r_wall >= 0)] = np.inf
        floor = self._floor_r < r_wall
        inv = np.float32(1.0 / TEXTURE_MPP)
        rf = np.where(floor, self._floor_r, np.float32(0.0))
        map_x = (x0 + rf * dxw) * inv
        map_y = (np.float32(env.height_m) - (y0 + rf * dyw)) * inv
        px_, py_ = self._floor_period
        if px_:
            map_x = np.mod(map_x, np.float32(px_))
        if py_:
            map_y = np.mod(map_y, np.float32(py_))
        other = np.flatnonzero(~floor)
        wall_px = np.zeros(floor.shape, bool)
        if len(other):
            rw = r_wall.reshape(-1)[other]
            z = np.float32(self.camera.height_m) + self._slope.reshape(-1)[other] * np.where(
                np.isfinite(rw), rw, np.float32(0.0)
            )
            wall = np.isfinite(rw) & (z <= env.obstacle_height_m)
            wall_px.reshape(-1)[other] = wall
            dxo, dyo = dxw.reshape(-1)[other], dyw.reshape(-1)[other]
            rw0 = np.where(wall, rw, np.float32(0.0))
            along = np.where(
                xface.reshape(-1)[other], y0 + rw0 * dyo + np.float32(5.12), x0 + rw0 * dxo
            )
            wx = np.mod(along * inv, np.float32(self._wall_cols))
            wy = self._wall_row0 + (np.float32(env.obstacle_height_m) - z) * inv
            az = np.mod(cam_pose.heading_rad + self._azimuth.reshape(-1)[other], 2 * math.pi)
            sx = az * ((SKY_COLUMNS - 1) / (2 * math.pi))
            sy = self._sky_y.reshape(-1)[other]
            mx, my = map_x.reshape(-1), map_y.reshape(-1)
            mx[other] = np.where(wall, wx, sx)
            my[other] = np.where(wall, wy, sy)
        sky_px = ~floor & ~wall_px
        mover_px = np.zeros(floor.shape, bool)
        if movers:
            r_static = np.where(floor, self._floor_r, np.where(wall_px, r_wall, np.inf))
            for box in movers:
                seen = self._draw_mover(box.validate(), cam_pose, dxw, dyw, r_static, map_x, map_y)
                mover_px |= seen
            floor &= ~mover_px
            sky_px &= ~mover_px
        big: ImageU8 = np.asarray(
            cv2.remap(self._atlas, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE),
            np.uint8,
        )
        look = self.appearance
        if look.gloss > 0 and look.lights:
            big = self._add_highlights(big, floor, cam_pose)
        cam = self.camera
        size = (cam.width_px, cam.height_px)
        if self.supersample > 1:
            image = cv2.resize(big, size, interpolation=cv2.INTER_AREA)
            frac = cv2.resize(floor.astype(np.float32), size, interpolation=cv2.INTER_AREA)
            mask = np.where(frac >= 0.5, 255, 0).astype(np.uint8)
            sky_frac = cv2.resize(sky_px.astype(np.float32), size, interpolation=cv2.INTER_AREA)
            sky_mask = np.where(sky_frac > 0.5, 255, 0).astype(np.uint8)
            if movers:
                mover_frac = cv2.resize(
                    mover_px.astype(np.float32), size, interpolation=cv2.INTER_AREA
                )
                mover_mask = np.where(mover_frac > 0.5, 255, 0).astype(np.uint8)
            else:
                mover_mask = np.zeros(mask.shape, np.uint8)
        else:
            image = big
            mask = np.where(floor, 255, 0).astype(np.uint8)
            sky_mask = np.where(sky_px, 255, 0).astype(np.uint8)
            mover_mask = np.where(mover_px, 255, 0).astype(np.uint8)
        return RenderedFrame(
            image=np.ascontiguousarray(image, np.uint8),
            floor_mask=mask,
            sky_mask=sky_mask,
            mover_mask=mover_mask,
        )

    def _draw_mover(
        self,
        box: MovingBox,
        cam_pose: Pose,
        dxw: FloatArray,
        dyw: FloatArray,
        r_static: FloatArray,
        map_x: FloatArray,
        map_y: FloatArray,
    ) -> npt.NDArray[np.bool_]:
        """Intersect every ray with a box (slab test); where it is nearest, point the texture
        lookup at the box's faces; return where the box is seen. ``r_static`` is lowered."""
        c, s_ = math.cos(box.heading_rad), math.sin(box.heading_rad)
        ox = (cam_pose.x_m - box.x_m) * c + (cam_pose.y_m - box.y_m) * s_
        oy = -(cam_pose.x_m - box.x_m) * s_ + (cam_pose.y_m - box.y_m) * c
        oz = self.camera.height_m
        dx = dxw * np.float32(c) + dyw * np.float32(s_)
        dy = -dxw * np.float32(s_) + dyw * np.float32(c)
        dz = self._slope
        half = (box.length_m / 2, box.width_m / 2)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = [
                ((-half[0] - ox) / dx, (half[0] - ox) / dx),
                ((-half[1] - oy) / dy, (half[1] - oy) / dy),
                ((0.0 - oz) / dz, (box.height_m - oz) / dz),
            ]
        lows = np.stack([np.minimum(a, b) for a, b in t])
        highs = np.stack([np.maximum(a, b) for a, b in t])
        t_near = lows.max(axis=0)
        t_far = highs.min(axis=0)
        seen: npt.NDArray[np.bool_] = (t_near <= t_far) & (t_near > 0) & (t_near < r_static)
        if not seen.any():
            return seen
        face = np.argmax(lows, axis=0)[seen]
        tn = t_near[seen]
        lx = ox + tn * dx[seen] + half[0]
        ly = oy + tn * dy[seen] + half[1]
        lz = oz + tn * dz[seen]
        # front/back faces: across and up; sides: along and up; the roof: along and across
        u = np.where(face == 0, ly, np.where(face == 1, lx + 2 * half[1], lx))
        v = np.where(face == 2, ly, box.height_m - lz)
        inv = np.float32(1.0 / TEXTURE_MPP)
        map_x[seen] = np.mod(u * inv, np.float32(MOVER_COLUMNS))
        map_y[seen] = self._mover_row0 + np.clip(v * inv, 0, MOVER_ROWS - 1)
        r_static[seen] = tn
        return seen

    def _add_highlights(
        self, big: ImageU8, floor: npt.NDArray[np.bool_], cam_pose: Pose
    ) -> ImageU8:
        """Blend floor pixels towards white around each light's mirror image (glossy floor)."""
        look = self.appearance
        fwd, left, up = self._unit
        c, s_ = math.cos(cam_pose.heading_rad), math.sin(cam_pose.heading_rad)
        h = self.camera.height_m
        strength = np.zeros(floor.shape, np.float32)
        for light in look.lights:
            vx, vy, vz = light.x_m - cam_pose.x_m, light.y_m - cam_pose.y_m, -light.z_m - h
            n = math.sqrt(vx * vx + vy * vy + vz * vz)
            # the mirror image's direction in the robot frame (forward, left, up)
            a, b, z = (vx * c + vy * s_) / n, (-vx * s_ + vy * c) / n, vz / n
            cos = fwd * np.float32(a) + left * np.float32(b) + up * np.float32(z)
            width2 = np.float32(look.highlight_width_rad**2 / 2.0)
            strength += np.exp((cos - np.float32(1.0)) / width2)
        alpha = np.float32(look.gloss) * np.minimum(strength, np.float32(1.0)) * floor
        out = big.astype(np.float32)
        out += alpha * (np.float32(255.0) - out)
        result: ImageU8 = np.clip(out + 0.5, 0, 255).astype(np.uint8)
        return result
