"""The fast median gives numpy's own values, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from vpcli.core.numeric import length, median


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_median_is_numpys_for_every_count(dtype: type) -> None:
    """Odd and even counts, with infinities and with a NaN: np.median's value."""
    rng = np.random.default_rng(5)
    for n in range(1, 70):
        values = rng.normal(size=n).astype(dtype)
        assert median(values) == float(np.median(values)), n
        values[rng.integers(n)] = np.inf
        assert median(values) == float(np.median(values)), n
        values[rng.integers(n)] = np.nan
        assert np.isnan(median(values)), n


def test_median_of_integers_lists_and_nothing() -> None:
    """Integers average in float64 as np.median does; a list is read; no values raise."""
    assert median(np.array([1, 2, 4, 10])) == 3.0
    assert median([3.0, 1.0, 2.0]) == 2.0
    assert median(np.array([[5.0, 1.0], [2.0, 9.0]])) == 3.5
    with pytest.raises(ValueError, match="no values"):
        median(np.zeros(0, np.float32))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_length_is_hypot_within_rounding(dtype: type) -> None:
    """Lengths of pixel motions from 1e-3 to 1e4 px, in the arrays' own precision."""
    rng = np.random.default_rng(5)
    size = np.exp(rng.uniform(np.log(1e-3), np.log(1e4), 50_000))
    angle = rng.uniform(0, 2 * np.pi, size.size)
    x, y = (size * np.cos(angle)).astype(dtype), (size * np.sin(angle)).astype(dtype)
    got, want = length(x, y), np.hypot(x, y)
    assert got.dtype == dtype and got.shape == x.shape
    ulps = np.abs(got - want) / np.spacing(want)
    assert ulps.max() <= 2.0
    assert np.count_nonzero(ulps) > 0  # it is not hypot itself: it rounds the squares' sum
    # whole images (2-D, strided views of a flow) as well as samples
    flow = np.stack([x[:40_000].reshape(200, 200), y[:40_000].reshape(200, 200)], axis=-1)
    whole = length(flow[..., 0], flow[..., 1])
    assert np.array_equal(whole, length(x[:40_000], y[:40_000]).reshape(200, 200))


def test_length_of_zeros_inf_and_nan() -> None:
    """0 of zeros, inf of an infinite or overflowing value, NaN of a NaN."""
    x = np.float32([0.0, -0.0, 3.0, np.inf, 3e38, np.nan, 1.0])
    y = np.float32([0.0, 0.0, -4.0, 1.0, 0.0, 1.0, np.nan])
    got = length(x, y)
    assert np.array_equal(got[:5], np.float32([0.0, 0.0, 5.0, np.inf, np.inf]))
    assert np.all(np.isnan(got[5:]))
