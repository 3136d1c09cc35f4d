"""The run directory's writers: Parquet columns, the order and content of the outputs.

``arrow_column`` (the pandas-free Parquet column) is checked against
``pyarrow.array`` itself on every dtype a time series holds and a few it does not.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from windward.io import arrow_column


@pytest.mark.parametrize("values", [
    np.linspace(-1.0, 1.0, 9),
    np.array([0.5, np.nan, np.inf, -np.inf, -0.0]),
    np.arange(9, dtype=np.int64) - 4,
    np.arange(9, dtype=np.int32),
    np.arange(9, dtype=np.uint8),
    np.ones(9, dtype=np.float32),
    np.arange(18.0)[::2],  # a strided view (a column of a 2-D record)
    np.array([True, False, True]),
    np.array([], dtype=float),
])
def test_arrow_column_is_pyarrow_array(values):
    got, want = arrow_column(values), pa.array(values)
    assert got.type == want.type and len(got) == len(want)
    assert got.null_count == want.null_count == 0  # NaN stays a value, as pyarrow keeps it
    np.testing.assert_array_equal(got.to_numpy(zero_copy_only=False),
                                  want.to_numpy(zero_copy_only=False))
