"""A tank of water at rest: pressure must be hydrostatic, density at rest density."""
import numpy as np
import pytest

import jaxsph

G, RHO0 = 9.81, 1000.0


def settle(dim, dx, t_end, **kw):
    # A viscosity of 0.01 m²/s only damps the start-up sloshing; the settled state does not
    # depend on it.
    case = jaxsph.hydrostatic_tank(dim=dim, dx=dx, viscosity=0.01, **kw)
    n = int(round(t_end / case.config.dt))
    state, obs = jaxsph.rollout(case, n_steps=n)
    x, p = np.asarray(state.fluid.x), np.asarray(state.fluid.p)
    fill = case.geometry["fill_height"]
    width = case.geometry["tank_upper"][0]
    lateral = [0] + ([2] if dim == 3 else [])
    bulk = ((x[:, 1] > 0.2 * fill) & (x[:, 1] < 0.8 * fill)
            & np.all((x[:, lateral] > 0.2 * width) & (x[:, lateral] < 0.8 * width), axis=1))
    return case, x, p, obs, bulk, fill


def test_hydrostatic_pressure_2d():
    case, x, p, obs, bulk, fill = settle(2, 0.025, 3.0)
    exact = RHO0 * G * (fill - x[:, 1])
    rel = np.mean(np.abs(p[bulk] - exact[bulk])) / np.mean(exact[bulk])
    assert rel < 0.05, f"bulk pressure off by {rel:.1%} on average"
    slope = np.polyfit(x[bulk, 1], p[bulk], 1)[0]
    assert abs(slope / (-RHO0 * G) - 1) < 0.05
    err = float(np.mean(np.asarray(obs.density_error_mean)[-50:]))
    assert err <= 0.01
    assert float(obs.max_speed[-1]) < 0.1  # settled


def test_hydrostatic_pressure_3d_coarse():
    case, x, p, obs, bulk, fill = settle(3, 0.1, 2.0)
    slope = np.polyfit(x[bulk, 1], p[bulk], 1)[0]
    assert abs(slope / (-RHO0 * G) - 1) < 0.1
    assert float(np.mean(np.asarray(obs.density_error_mean)[-20:])) <= 0.01


@pytest.mark.parametrize("boundary_pressure", ["akinci", "mirror", "adami"])
def test_both_boundary_rules_hold_the_water(boundary_pressure):
    case, x, p, obs, bulk, fill = settle(2, 0.05, 2.0, boundary_pressure=boundary_pressure)
    assert np.all(np.isfinite(x))
    assert x[:, 1].min() > 0.0 and x[:, 0].min() > 0.0 and x[:, 0].max() < 1.0
    assert float(np.mean(np.asarray(obs.density_error_mean)[-20:])) <= 0.01


def closed_box_kinetic_energy(solver="basic", boundary_pressure="akinci"):
    """Kinetic energy per step, J/m, of water filling a closed 1 m box for 2000 steps of
    5e-4 s: no gravity, ν = 1e-6 m²/s, k = 2e5 Pa."""
    from jaxsph.scenes.geometry import fluid_block, tank_walls

    cfg = jaxsph.Config(dim=2, dx=0.05, dt=5e-4, solver=solver,
                        boundary_pressure=boundary_pressure)
    params = jaxsph.Params.create(2, viscosity=1e-6, stiffness=2e5, gravity=0.0)
    case = jaxsph.make_case(fluid_block([0, 0], [1, 1], 0.05), tank_walls([0, 0], [1, 1], 0.05),
                            cfg, params, tank_lower=[0, 0], tank_upper=[1, 1], v_ref=1.0)
    _, obs = jaxsph.rollout(case, n_steps=2000, checkpoint=False)
    return np.asarray(obs.kinetic_energy)


def test_closed_box_without_gravity_does_not_gain_energy():
    """Walls must do no net work: water filling a closed box, no gravity, nearly inviscid.

    The start state is not exactly at rest (the Akinci wall volumes make the first fluid
    layer 3 % over-dense), so some kinetic energy appears at once; it must not grow after.
    With pressure mirroring (2 p_i/ρ_i²) the same run pumps energy in without bound.
    """
    ke = closed_box_kinetic_energy("basic", "akinci")
    early = ke[100:400].max()
    assert ke[-500:].max() < 3.0 * early, (early, ke[-500:].max())
