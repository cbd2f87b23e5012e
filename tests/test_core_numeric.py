"""The fast median gives numpy's own values, bit for bit; lengths and linear sums round
as the formulas do, within a few ulps."""

from __future__ import annotations

import numpy as np
import pytest

from vpcli.core.numeric import length, linear_sum, median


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


def _term_by_term(a: float, x: np.ndarray, b: float, y: np.ndarray, c: float) -> np.ndarray:
    """Return a x + b y + c in float64, from the float32 values (the exact sum, nearly)."""
    return (
        float(np.float32(a)) * x.astype(np.float64)
        + float(np.float32(b)) * y.astype(np.float64)
        + float(np.float32(c))
    )


@pytest.mark.parametrize(
    ("x_shape", "y_shape"),
    [((240, 320), (240, 320)), ((1, 320), (240, 1)), ((240, 1), (1, 320)), ((500,), (500,))],
)
def test_linear_sum_is_the_formula_within_a_few_ulps(
    x_shape: tuple[int, ...], y_shape: tuple[int, ...]
) -> None:
    """Whole images (one pass in OpenCV), a row and a column, and 1-D samples."""
    rng = np.random.default_rng(8)
    x = rng.uniform(-5.0, 330.0, x_shape).astype(np.float32)
    y = rng.uniform(-5.0, 250.0, y_shape).astype(np.float32)
    a, b, c = 1.0213, -0.00317, -2.5
    got = linear_sum(a, x, b, y, c)
    want = _term_by_term(a, x, b, y, c)
    assert got.dtype == np.float32 and got.shape == np.broadcast_shapes(x_shape, y_shape)
    # a few roundings of values up to about 340: each at most half an ulp of the largest term
    ulp = np.spacing(np.float32(340.0))
    assert float(np.abs(got - want).max()) <= 3 * ulp
    assert not np.shares_memory(got, x) and not np.shares_memory(got, y)


def test_linear_sum_of_images_does_not_depend_on_where_they_lie_in_memory() -> None:
    """The same values at other addresses and with one or two OpenCV threads: the same bits
    (cv2.magnitude fails this: its fused path depends on the alignment)."""
    import cv2

    rng = np.random.default_rng(9)
    shape = (61, 83)
    x = rng.uniform(0.0, 300.0, shape).astype(np.float32)
    y = rng.uniform(0.0, 300.0, shape).astype(np.float32)
    first = linear_sum(1.0213, x, 0.00317, y, -2.5)
    threads = cv2.getNumThreads()
    try:
        for n in (1, 2):
            cv2.setNumThreads(n)
            for offset in range(1, 9):
                buffer = np.empty(2 * x.size + 16, np.float32)
                xs = buffer[offset : offset + x.size].reshape(shape)
                ys = buffer[x.size + 8 : 2 * x.size + 8].reshape(shape)
                xs[...], ys[...] = x, y
                again = linear_sum(1.0213, xs, 0.00317, ys, -2.5)
                assert np.array_equal(again.view(np.uint32), first.view(np.uint32))
    finally:
        cv2.setNumThreads(threads)


def test_linear_sum_keeps_inf_and_nan() -> None:
    """A NaN or an infinite coordinate gives NaN or inf there, and nothing else changes."""
    x = np.array([[1.0, np.nan, np.inf, 2.0]], np.float32)
    y = np.array([[1.0, 1.0, 1.0, np.nan]], np.float32)
    got = linear_sum(2.0, x, 3.0, y, 1.0)
    assert got[0, 0] == 6.0 and np.isnan(got[0, 1]) and got[0, 2] == np.inf
    assert np.isnan(got[0, 3])
