"""arrays.lexsort_unit: numpy's lexsort of (float in [0, 1], int key) rows, whatever the ties."""

import numpy as np
import pytest

from headaging_addon.core.arrays import lexsort_unit


@pytest.mark.parametrize("seed", range(40))
def test_lexsort_unit_is_numpys_lexsort_on_random_rows_with_ties(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 3000))
    key = rng.integers(0, max(1, n // int(rng.integers(1, 8))), n) * 7919  # runs of one key
    x = rng.random(n)
    if seed % 2:
        x = np.round(x, int(rng.integers(1, 3)))  # equal parameters on one key
    if n:
        x[rng.integers(0, n, n // 4)] = float(seed % 3 == 0)  # the ends 0 and 1
    assert np.array_equal(lexsort_unit(x, key), np.lexsort((x, key)))


def test_lexsort_unit_keeps_the_order_where_half_the_parameter_is_lost_in_rounding():
    # beside a rank of about 5000, 1e-13 is below half a unit in the last place: the two parameters
    # of each key become equal there, the first row holding the larger one
    key = np.repeat(np.arange(5000), 2)
    x = np.tile([0.3 + 2e-13, 0.3], 5000)
    assert np.array_equal(lexsort_unit(x, key), np.lexsort((x, key)))
    assert lexsort_unit(x, key)[-2:].tolist() == [9999, 9998]
