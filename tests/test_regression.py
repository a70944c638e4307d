"""Behaviour is pinned: short float64 runs must equal those stored before the restructuring.

tests/data/regression_*.npz were written by tests/make_regression_data.py at commit 7b3fa0a
(the flat package, before solvers/coupling/neighbour backends were split out). Any change
of the numbers beyond round-off (1e-12 of each quantity's scale) fails here.

The data were made with the 'kdtree' neighbour backend, the default then; the runs here
name it, so that the comparison stays at round-off. Other backends order each row's
neighbours differently, so every SPH sum adds the same terms in another order: a 1e-16
difference that the flow amplifies over 200 steps (measured: 5e-10 of scale for the dam
break, 8e-8 for the waterwheel, 8e-5 for the weakly compressible basic solver). The
default backend is checked against the same data at that level, with every integer
(rebuild steps, iteration counts) equal.
"""
from pathlib import Path

import numpy as np
import pytest

import jaxsph

from make_regression_data import CASES, N_STEPS, record

DATA = Path(__file__).parent / "data"


#: Tolerance (of each quantity's scale) per backend: kdtree made the data.
TOLERANCE = {"kdtree": 1e-12, "auto": 1e-3}


@pytest.mark.parametrize("backend", sorted(TOLERANCE))
@pytest.mark.parametrize("name", sorted(CASES))
def test_matches_stored_trajectory(name, backend):
    builder, kwargs = CASES[name]
    case = getattr(jaxsph, builder)(**kwargs, neighbour_backend=backend)
    tol = TOLERANCE[backend]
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
            np.testing.assert_allclose(have, want, rtol=tol, atol=tol * scale, err_msg=key)
    if name == "waterwheel":  # the stored run really exercises the coupling
        assert np.max(np.abs(ref["obs_wheel_angular_velocity"])) > 1.0
