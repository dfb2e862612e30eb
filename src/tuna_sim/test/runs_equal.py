"""Shared by the batch tests: two lists of sweep runs (tuna_sim.sweep.simulate's dicts of
arrays) equal bit for bit, NaN only where the other has NaN."""

import numpy as np


def assert_runs_equal(single, batched) -> None:
    assert len(single) == len(batched)
    for a, b in zip(single, batched):
        assert set(a) == set(b)
        for key in a:
            assert a[key].shape == b[key].shape, key
            assert np.array_equal(a[key], b[key], equal_nan=True), key
