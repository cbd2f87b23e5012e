"""numpy's median without its fixed cost per call, and the length of flow vectors."""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

Real = TypeVar("Real", bound=np.floating[Any])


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
