"""Write tests/data/regression_*.npz: short float64 trajectories that tests/test_regression.py
checks every later version of the code against (to 1e-12).

Produced at commit 7b3fa0a (before the subpackage restructuring); regenerated when the
viscous term was calibrated (ν/κ, ``physics.viscous_calibration``) and walls and wheel took
the Adami no-slip ghost velocity (``Config.wall_viscosity='adami'``), which changes every
default flow; the waterwheel's regenerated again when the wheel's ghost velocity took the
body's own velocity field (``physics.adami_wall_velocity``; flows without a wheel are
unchanged bit for bit, and so is every flow with ``viscosity_correction='none'``, the
default). Rerun only when a change of results is intended and explained in the commit
message.

    python tests/make_regression_data.py
"""
from pathlib import Path

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxsph  # noqa: E402

OUT = Path(__file__).parent / "data"
N_STEPS = 200
# name -> (builder, keyword arguments); all 2D, coarse, float64
CASES = {
    "dambreak": ("dambreak", dict(dim=2, dx=0.05)),
    "dambreak_basic_mirror": ("dambreak", dict(dim=2, dx=0.05, solver="basic",
                                               boundary_pressure="mirror")),
    "waterwheel": ("waterwheel", dict(dim=2, dx=0.05, axle=[1.6, 0.6])),
}


def record(case, n_steps=N_STEPS):
    state, obs = jaxsph.rollout(case, case.params, n_steps, checkpoint=False)
    out = {f"obs_{k}": np.asarray(v) for k, v in obs.recorded().items()}
    out.update(x=np.asarray(state.fluid.x), v=np.asarray(state.fluid.v),
               rho=np.asarray(state.fluid.rho), p=np.asarray(state.fluid.p))
    return out


def main():
    OUT.mkdir(exist_ok=True)
    for name, (builder, kwargs) in CASES.items():
        # The data are made with the kdtree backend, which test_regression.py compares with
        # at round-off (other backends sum each row in another order).
        case = getattr(jaxsph, builder)(**kwargs, neighbour_backend="kdtree")
        data = record(case)
        np.savez_compressed(OUT / f"regression_{name}.npz", **data)
        print(name, case.n_fluid, "fluid;", "max |omega|",
              float(np.max(np.abs(data["obs_wheel_angular_velocity"]))))


if __name__ == "__main__":
    main()
