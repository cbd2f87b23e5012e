"""Paths drawn on the map, like the paper's Fig. 8, 11-13: start triangle, path, collision."""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from vpcli.sim.loop import StepRecord
from vpcli.sim.maps import EnvMap, Pose

BGR = tuple[int, int, int]
PATH_COLOURS: tuple[BGR, ...] = (
    (200, 60, 0),
    (0, 140, 0),
    (160, 0, 160),
    (0, 120, 200),
    (120, 120, 0),
    (80, 80, 200),
)


def _scale_for(env: EnvMap, target_px: int = 800) -> int:
    """Return an integer upscaling so the longer map side is about ``target_px``."""
    return max(1, round(target_px / int(max(env.occupied.shape))))


def draw_paths(
    env: EnvMap,
    paths: Sequence[Sequence[StepRecord]],
    *,
    start: Pose | None = None,
    radius_m: float = 0.0,
) -> npt.NDArray[np.uint8]:
    """Return a BGR image of the map with each path drawn (the first one on top)."""
    k = _scale_for(env)
    base = np.where(env.occupied, 0, 255).astype(np.uint8)
    img = cv2.cvtColor(
        cv2.resize(base, None, fx=k, fy=k, interpolation=cv2.INTER_NEAREST), cv2.COLOR_GRAY2BGR
    )

    def px(x_m: float, y_m: float) -> tuple[int, int]:
        c, r = env.to_pixel(x_m, y_m)
        return round(c * k), round(r * k)

    for i in reversed(range(len(paths))):
        recs = paths[i]
        if not recs:
            continue
        colour = PATH_COLOURS[i % len(PATH_COLOURS)]
        pts = np.array([px(r.x_m, r.y_m) for r in recs], np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], False, colour, 2 if i == 0 else 1, cv2.LINE_AA)
        last = recs[-1]
        if last.collided:
            c = px(last.x_m, last.y_m)
            size = max(6, round(radius_m / env.metres_per_pixel * k))
            cv2.line(img, (c[0] - size, c[1] - size), (c[0] + size, c[1] + size), (0, 0, 230), 2)
            cv2.line(img, (c[0] - size, c[1] + size), (c[0] + size, c[1] - size), (0, 0, 230), 2)
    s = start or env.start
    size_m = max(0.25, radius_m)
    tri = []
    for ang, scale in ((0.0, 1.4), (2.5, 1.0), (-2.5, 1.0)):
        a = s.heading_rad + ang
        tri.append(px(s.x_m + scale * size_m * math.cos(a), s.y_m + scale * size_m * math.sin(a)))
    cv2.fillPoly(img, [np.array(tri, np.int32)], (0, 160, 255), cv2.LINE_AA)
    cv2.polylines(img, [np.array(tri, np.int32)], True, (0, 0, 0), 1, cv2.LINE_AA)
    return np.asarray(img, dtype=np.uint8)
