"""Seeded, deterministic, band-limited noise textures for the floor, walls and sky."""

from __future__ import annotations

import cv2
import numpy as np

from vpcli.core.records import ImageU8


def noise_texture(
    height_px: int,
    width_px: int,
    *,
    seed: int,
    scales_px: tuple[float, ...] = (3.0, 8.0, 24.0),
    weights: tuple[float, ...] = (0.5, 0.35, 0.3),
    mean: float = 128.0,
    contrast: float = 45.0,
) -> ImageU8:
    """Return a uint8 (H, W) texture: a weighted sum of blurred noise octaves.

    Each octave is white noise on a grid ``scale`` times coarser, upsampled bicubically and
    blurred with sigma = scale / 2, so it carries no detail finer than about ``scale`` px.
    ``contrast`` is the standard deviation of the result in gray levels.
    """
    rng = np.random.default_rng(seed)
    acc = np.zeros((height_px, width_px), np.float32)
    for scale, weight in zip(scales_px, weights, strict=True):
        gh = max(2, int(np.ceil(height_px / scale)) + 2)
        gw = max(2, int(np.ceil(width_px / scale)) + 2)
        coarse = rng.standard_normal((gh, gw)).astype(np.float32)
        up = np.asarray(
            cv2.resize(
                coarse, (round(gw * scale), round(gh * scale)), interpolation=cv2.INTER_CUBIC
            )[:height_px, :width_px],
            dtype=np.float32,
        )
        up = np.asarray(cv2.GaussianBlur(up, (0, 0), max(0.5, scale / 2.0)), dtype=np.float32)
        acc += np.float32(weight / max(float(up.std()), 1e-6)) * up
    acc /= max(float(acc.std()), 1e-6)
    out: ImageU8 = np.clip(mean + contrast * acc, 0, 255).astype(np.uint8)
    return out
