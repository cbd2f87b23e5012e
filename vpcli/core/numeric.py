"""numpy's median of the few hundred samples of a frame, without its fixed cost per call."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt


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
