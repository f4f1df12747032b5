"""physics/prefetch.py: the cache hints compile for the kernels' array types, change no value,
and never fault, even for an index past the array (the DCDEM kernel hints at grain a + 2)."""
import numpy as np
from numba import njit

from pdcdem.physics.prefetch import prefetch_read, prefetch_write


@njit
def _hinted_sum(ary, out, ahead):
    total = 0
    for i in range(ary.shape[0]):
        prefetch_read(ary, i + ahead, 0)
        prefetch_write(out, i + ahead, 0)
        out[i, 0] = ary[i, 0] * 2
        total += ary[i, 0]
    return total


def test_hints_change_nothing_and_never_fault():
    for dtype in (np.int64, np.int32, np.float64):
        ary = np.arange(12, dtype=dtype).reshape(6, 2)
        out = np.zeros_like(ary)
        # 2 ahead runs past the last row; 10**9 rows ahead is far outside any mapping
        for ahead in (0, 2, 10 ** 9):
            out[:] = 0
            assert _hinted_sum(ary, out, ahead) == ary[:, 0].sum()
            assert np.array_equal(out[:, 0], 2 * ary[:, 0]) and not out[:, 1].any()
