"""Behaviour is pinned: short float64 runs must equal those stored before the restructuring.

tests/data/regression_*.npz were written by tests/make_regression_data.py at commit 7b3fa0a
(the flat package, before solvers/coupling/neighbour backends were split out). Any change
of the numbers beyond round-off (1e-12 of each quantity's scale) fails here.
"""
from pathlib import Path

import numpy as np
import pytest

import jaxsph

from make_regression_data import CASES, N_STEPS, record

DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("name", sorted(CASES))
def test_matches_stored_trajectory(name):
    builder, kwargs = CASES[name]
    case = getattr(jaxsph, builder)(**kwargs)
    ref = np.load(DATA / f"regression_{name}.npz")
    got = record(case, N_STEPS)
    assert sorted(got) == sorted(ref.files)
    for key in ref.files:
        want, have = ref[key], got[key]
        assert have.shape == want.shape, key
        if want.dtype == bool or np.issubdtype(want.dtype, np.integer):
            np.testing.assert_array_equal(have, want, err_msg=key)
        else:
            scale = max(1.0, float(np.max(np.abs(want))))
            np.testing.assert_allclose(have, want, rtol=1e-12, atol=1e-12 * scale, err_msg=key)
    if name == "waterwheel":  # the stored run really exercises the coupling
        assert np.max(np.abs(ref["obs_wheel_angular_velocity"])) > 1.0
