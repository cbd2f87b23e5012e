"""The fast hypot and median give numpy's own values, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from vpcli.core.numeric import length, median


@pytest.mark.parametrize("scale", [1e-3, 1.0, 40.0, 1e4])
def test_length_is_hypot_bit_for_bit_on_flow_fields(scale: float) -> None:
    """float32 fields of every magnitude a flow takes: the same bits as np.hypot."""
    rng = np.random.default_rng(3)
    x = (rng.normal(size=(240, 320)) * scale).astype(np.float32)
    y = (rng.normal(size=(240, 320)) * scale).astype(np.float32)
    got = length(x, y)
    assert got.dtype == np.float32
    assert np.array_equal(got, np.hypot(x, y))
    # squared and added in float32, about a third of the values would be one unit off
    fast = np.sqrt(x * x + y * y)
    assert not np.array_equal(fast, np.hypot(x, y))


def test_length_broadcasts_and_writes_into_out() -> None:
    """Column and row coordinates broadcast to the grid; ``out`` is filled and returned."""
    xs = np.arange(320, dtype=np.float32)[None, :] - 159.5
    ys = np.arange(240, dtype=np.float32)[:, None] - 119.5
    out = np.empty((240, 320), np.float32)
    got = length(xs, ys, out=out)
    assert got is out
    assert np.array_equal(out, np.hypot(xs, ys))


def test_length_keeps_hypot_at_infinities_and_nan() -> None:
    """+inf wherever a component is infinite, also beside a NaN; NaN otherwise with a NaN."""
    special = np.array([np.inf, -np.inf, np.nan, 0.0, 1.0, -3.0, 3e38], np.float32)
    x, y = np.meshgrid(special, special)
    with np.errstate(over="ignore"):  # 3e38 squared: both overflow to +inf
        assert np.array_equal(length(x, y), np.hypot(x, y), equal_nan=True)
    assert length(np.float32([np.inf]), np.float32([np.nan]))[0] == np.inf


def test_length_of_float64_is_the_library_hypot() -> None:
    """float64 has no wider type to round from: its values are np.hypot's."""
    rng = np.random.default_rng(4)
    x, y = rng.normal(size=(2, 5000)) * 100.0
    got = length(x, y)
    assert got.dtype == np.float64
    assert np.array_equal(got, np.hypot(x, y))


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
