"""The fast median gives numpy's own values, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from vpcli.core.numeric import median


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
