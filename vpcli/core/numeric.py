"""numpy's median without its fixed cost, the length of flow vectors, and linear sums of
images in few passes."""

from __future__ import annotations

import math
from typing import Any, TypeVar

import cv2
import numpy as np
import numpy.typing as npt

Real = TypeVar("Real", bound=np.floating[Any])
FloatImage = npt.NDArray[np.float32]


def median(values: npt.ArrayLike) -> float:
    """Return ``float(np.median(values))`` of a 1-D array, without its fixed cost.

    ``np.median`` spends about 20 µs a call in argument handling, more than the partition
    itself on the few hundred samples of a frame. The same partition, the same mean of the
    two middle values for an even count, NaN when any value is NaN; raises on no values.
    """
    a = np.asarray(values).ravel()
    n = a.size
    if n == 0:
        raise ValueError("the median of no values")
    k = n // 2
    floating = a.dtype.kind == "f"
    # NaN sorts last: the last value tells whether there is one, as in np.median
    kth = (k, n - 1) if n % 2 else (k - 1, k, n - 1)
    part = np.partition(a, kth if floating else kth[:-1])
    if floating and np.isnan(part[-1]):
        return math.nan
    if n % 2:
        return float(part[k])
    if floating:  # np.mean of two values in their own precision: their sum halved
        return float((part[k - 1] + part[k]) / 2)
    return float(np.mean(part[k - 1 : k + 1]))


def length(x: npt.NDArray[Real], y: npt.NDArray[Real]) -> npt.NDArray[Real]:
    """Return ``sqrt(x * x + y * y)`` of two arrays of one shape, in their own precision.

    The length of pixel motions, an eighth of ``np.hypot``'s cost: numpy takes hypot from libm
    one value at a time, guarding against overflow and underflow that motions measured in
    pixels cannot reach. Within an ulp or two of ``np.hypot`` (it rounds the sum of squares
    once more); +inf where a square overflows, NaN where either value is NaN.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        out: npt.NDArray[Real] = np.square(x)
        out += np.square(y)
        np.sqrt(out, out=out)
    return out


def linear_sum(a: float, x: FloatImage, b: float, y: FloatImage, c: float) -> FloatImage:
    """Return ``a x + b y + c`` (float32 arrays that broadcast together) as a new float32 array.

    One pass over the result: ``cv2.addWeighted`` for two 2-D arrays of one shape; for a row
    (1, W) and a column (H, 1), the constant is added to the smaller term before they
    broadcast. Within a few ulps of the sum taken term by term.
    """
    fa, fb, fc = np.float32(a), np.float32(b), np.float32(c)
    with np.errstate(over="ignore", invalid="ignore"):
        if x.shape == y.shape and x.ndim == 2 and x.size > 1:
            return np.asarray(cv2.addWeighted(x, float(a), y, float(b), float(c)), np.float32)
        if x.size <= y.size:
            out = np.add(fa * x + fc, fb * y, dtype=np.float32)
        else:
            out = np.add(fa * x, fb * y + fc, dtype=np.float32)
    return np.asarray(out, np.float32)
