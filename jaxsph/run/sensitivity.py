"""Forward-mode sensitivity of a rollout: how fast the state's derivative grows, and how far
ahead a gradient of the case can be trusted.

Free-surface impacts are chaotic: the exact derivative of the discrete map grows like
e^{λt}, and once it has grown by orders of magnitude a gradient (AD, FD, or an optimiser's
step) no longer tells which way the loss goes over any usable parameter step.
``sensitivity`` measures that growth for a user's own case with one forward-mode pass per
parameter (``jax.jvp`` inside the scan: memory of one state and its tangent, whatever the
length).
"""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..core.config import positive_float, positive_int
from ..core.state import validate_params
from ..core.step import make_step
from ..neighbours.system import run_with_regrow
from .rollout import check_steps

__all__ = ["DEFAULT_GROWTH_FACTOR", "DEFAULT_WINDOW", "Sensitivity", "sensitivity"]

#: ``horizon``: the number of steps after the reference step until the tangent norm is this
#: many times its value there.
DEFAULT_GROWTH_FACTOR = 1e3
#: Steps of the sliding window of the finite-time growth rate.
DEFAULT_WINDOW = 10


@dataclasses.dataclass(repr=False)
class Sensitivity:
    """What ``sensitivity`` returns; every array has one entry per step (n_steps,), entry s
    for the state after step s + 1, and each dict has one entry per parameter of ``wrt``.

    The tangents are relative: ∂(state)/∂(log p) = p·∂(state)/∂p — the change of the state
    per unit relative change of the parameter (a 1 % change moves it by 0.01 × this).

    Attributes:
        wrt: the parameter names.
        time: (n_steps,) time after each step, s.
        fluid_position: RMS over the fluid particles of |p ∂x_i/∂p|, m.
        fluid_velocity: RMS over the fluid particles of |p ∂v_i/∂p|, m/s.
        wheel_angle: |p ∂θ/∂p|, rad (0 without a wheel).
        wheel_angular_velocity: |p ∂ω/∂p|, rad/s (0 without a wheel).
        norm: the combined tangent norm, dimensionless: every part as a displacement in
            particle spacings, √((x/dx)² + (v·dt/dx)² + (θ·R/dx)² + (ω·dt·R/dx)²) with the
            RMS values above, R the wheel's tip radius (largest sample distance from the
            axle, m; 0 without a wheel) and dt the time step.
        growth_rate: finite-time growth rate of ``norm``,
            (log norm[s] − log norm[s − window]) / (window·dt), 1/s; NaN for s < window.
        reference_step: index of the step the horizon is counted from: the first step
            after which the wheel turns (ω ≠ 0, "the surge first touches the wheel"), or 0
            when there is no wheel or it never turns within the run.
        horizon: parameter → the number of steps after ``reference_step`` until ``norm``
            first reaches ``growth_factor`` × its value at ``reference_step`` (None: not
            within the run). A gradient of a loss that ends later than
            ``reference_step + horizon`` (see ``trusted_steps``) cannot be trusted.
        growth_factor: the factor of the horizon. window: the growth rate's window, steps.
        wheel_omega: (n_steps,) the wheel's ω of the primal run, rad/s.
    """

    wrt: tuple
    time: np.ndarray
    fluid_position: dict
    fluid_velocity: dict
    wheel_angle: dict
    wheel_angular_velocity: dict
    norm: dict
    growth_rate: dict
    reference_step: int
    horizon: dict
    growth_factor: float
    window: int
    wheel_omega: np.ndarray

    @property
    def trusted_steps(self) -> int | None:
        """Run length (steps from the start) up to which every parameter's gradient is
        trustworthy: ``reference_step + 1 + min(horizon)`` (None: no horizon was reached)."""
        reached = [h for h in self.horizon.values() if h is not None]
        return None if not reached else self.reference_step + 1 + min(reached)

    def median_growth_rate(self, name: str) -> float:
        """Median finite-time growth rate of ``norm[name]`` from ``reference_step`` on, 1/s
        (NaN when the run is no longer than the window)."""
        r = np.asarray(self.growth_rate[name])[self.reference_step:]
        return float(np.nanmedian(r)) if np.any(np.isfinite(r)) else math.nan

    def __repr__(self) -> str:
        """A few lines: steps and time span, the parameters, each one's horizon and growth,
        and the arrays' shapes (not their values: ``print(sens)`` of a long run stays short)."""
        time = np.asarray(self.time)
        n = int(time.shape[0]) if time.ndim else 0
        span = f", t = {time[0]:.4g}…{time[-1]:.4g} s" if n else ""
        turn = ("the wheel's first turn" if np.any(np.asarray(self.wheel_omega) != 0)
                else "no wheel turn: the start")
        lines = [f"Sensitivity: {n} steps{span}, wrt {', '.join(self.wrt)}",
                 f"  reference step {self.reference_step} ({turn}); horizon = steps after it "
                 f"until the norm grows {self.growth_factor:g}×; growth-rate window "
                 f"{self.window} steps"]
        for name in self.wrt:
            h = self.horizon.get(name)
            norm = np.asarray(self.norm[name])
            grown = (float(norm[-1] / max(norm[self.reference_step], 1e-300))
                     if norm.size > self.reference_step else math.nan)
            lines.append(f"  {name}: horizon {'not reached' if h is None else f'{h} steps'}, "
                         f"median growth rate {self.median_growth_rate(name):.3g}/s, norm "
                         f"×{grown:.3g} from the reference step to the end")
        trusted = self.trusted_steps
        lines.append(f"  trusted_steps: {trusted}" + (
            f" (no horizon reached within the {n} steps)" if trusted is None else ""))
        per = ("fluid_position", "fluid_velocity", "wheel_angle", "wheel_angular_velocity",
               "norm", "growth_rate")
        first = self.norm[self.wrt[0]] if self.wrt else time
        lines.append(f"  arrays: time {np.shape(time)}, wheel_omega {np.shape(self.wheel_omega)}"
                     f"; {', '.join(per)}: {{parameter: {np.shape(first)}}}")
        return "\n".join(lines)


@functools.lru_cache(maxsize=16)
def _tangent_fn(config, neighbour_system, n_steps: int, name: str):
    """One jitted ``run(state, nbrs, params) -> ((x, v, θ, ω, ω primal), overflow)`` per setup:
    the per-step RMS tangents of a rollout w.r.t. log ``name`` (forward mode in the scan)."""
    step = make_step(config, neighbour_system)

    def run(state, nbrs, params):
        leaves, treedef = jax.tree_util.tree_flatten(state)
        floats = [jnp.issubdtype(jnp.result_type(a), jnp.inexact) for a in leaves]

        def split(s):
            ls = jax.tree_util.tree_leaves(s)
            return ([a for a, f in zip(ls, floats) if f], [a for a, f in zip(ls, floats) if not f])

        def merge(fl, other):
            fl, other = iter(fl), iter(other)
            return jax.tree_util.tree_unflatten(
                treedef, [next(fl) if f else next(other) for f in floats])

        # Relative tangent: d params = p · e_name, so the tangent is ∂/∂(log p).
        dparams = jax.tree_util.tree_map(jnp.zeros_like, params)
        dparams = dataclasses.replace(dparams, **{name: getattr(params, name)})

        def body(carry, _):
            s, ds, nb = carry
            fl, other = split(s)

            def f(fl_, p_):
                s2, nb2, obs = step(merge(fl_, other), nb, p_)
                fl2, other2 = split(s2)
                return fl2, (other2, nb2, obs)

            fl2, dfl2, (other2, nb2, obs) = jax.jvp(f, (fl, params), (ds, dparams), has_aux=True)
            s2 = merge(fl2, other2)
            d = merge(dfl2, other2)  # the integer leaves are not read from d
            rms = lambda a: jnp.sqrt(jnp.mean(jnp.sum(a * a, -1)))  # noqa: E731
            out = (rms(d.fluid.x), rms(d.fluid.v), jnp.abs(d.wheel.angle),
                   jnp.abs(d.wheel.angular_velocity), obs.wheel_angular_velocity)
            return (s2, dfl2, nb2), out

        fl0, _ = split(state)
        ds0 = [jnp.zeros_like(a) for a in fl0]
        (_, _, final_nbrs), out = lax.scan(body, (state, ds0, nbrs), None, length=n_steps)
        return out, final_nbrs.overflow

    return jax.jit(run)


def sensitivity(case, params=None, n_steps: int = 100, wrt=("viscosity", "stiffness"), *,
                growth_factor: float = DEFAULT_GROWTH_FACTOR, window: int = DEFAULT_WINDOW,
                state=None, neighbours=None) -> Sensitivity:
    """Per-step growth of the state's derivative w.r.t. each parameter of ``wrt``.

    One forward-mode pass (``jax.jvp`` through each step of a ``lax.scan``) per parameter:
    the cost of ~2–3 forward runs each, and the memory of one, whatever ``n_steps``.

    The trustworthy horizon: the tangent norm (see ``Sensitivity.norm``) is taken at the
    reference step — the first step after which the wheel turns, i.e. the impact (step 0
    without a wheel) — and the horizon is the number of steps after it until the norm has
    grown by ``growth_factor`` (default 1e3). On the 2D waterwheel (float64) the exact
    gradient and central finite differences stop agreeing to better than ~1e-3 about
    where the norm has grown by that much (experiments/gradient_horizon.py): losses that end
    later measure chaos more than the parameter.

    Args:
        case: the scenario; its config must have ``time_step='fixed'``.
        params: ``Params`` (default ``case.params``).
        n_steps: steps to run (static).
        wrt: the ``Params`` fields (one name or several; each must be non-zero: the
            tangent is relative to its value).
        growth_factor: growth (> 1) of the norm that ends the horizon.
        window: steps of the sliding window of the growth rate.
        state, neighbours: start state and list (default the case's).

    Returns:
        a ``Sensitivity``.
    """
    n_steps = check_steps(n_steps)
    window = positive_int("window", window, "steps of the growth-rate window (e.g. 10)")
    growth_factor = positive_float("growth_factor", growth_factor, "a growth factor > 1, e.g. 1e3")
    if not growth_factor > 1:
        raise ValueError(f"growth_factor={growth_factor!r} must be > 1 (e.g. 1e3)")
    if case.config.adaptive:
        raise ValueError("sensitivity needs time_step='fixed' (an adaptive run is forward-only): "
                         "dataclasses.replace(case.config, time_step='fixed')")
    params = case.params if params is None else params
    validate_params(params, case.config)
    wrt = (wrt,) if isinstance(wrt, str) else tuple(wrt)
    fields = {f.name for f in dataclasses.fields(params)}
    if not wrt:
        raise ValueError("wrt is empty: give Params fields, e.g. ('viscosity', 'stiffness')")
    for n in wrt:
        if n not in fields:
            raise ValueError(f"wrt {n!r} is not a Params field: choose from {sorted(fields)}")
        if not np.any(np.asarray(getattr(params, n)) != 0):
            raise ValueError(f"{n}=0: the tangent is relative to the value (∂/∂log p); give a "
                             f"non-zero {n}")
    state = case.state if state is None else state
    nbrs = case.neighbours if neighbours is None else neighbours
    dt, dx = case.config.dt, case.config.dx
    samples = np.asarray(state.wheel_body.samples)
    radius = float(np.max(np.linalg.norm(samples, axis=-1))) if samples.size else 0.0

    parts = {k: {} for k in ("x", "v", "theta", "omega")}
    norm, rate, omega = {}, {}, None
    for n in wrt:
        fn = _tangent_fn(case.config, case.neighbour_system, n_steps, n)
        (out, nbrs, _) = run_with_regrow(lambda nb: fn(state, nb, params), case.neighbour_system,
                                         nbrs, state, where="in sensitivity")
        x, v, th, om, omega = (np.asarray(a, float) for a in out)
        for k, a in zip(parts, (x, v, th, om)):
            parts[k][n] = a
        s = np.sqrt((x / dx) ** 2 + (v * dt / dx) ** 2 + (th * radius / dx) ** 2
                    + (om * dt * radius / dx) ** 2)
        norm[n] = s
        with np.errstate(divide="ignore", invalid="ignore"):
            log = np.log(s)
            r = np.full(n_steps, np.nan)
            if window < n_steps:
                r[window:] = (log[window:] - log[:-window]) / (window * dt)
        rate[n] = np.where(np.isfinite(r), r, np.nan)

    turning = np.flatnonzero(omega != 0)
    reference = int(turning[0]) if turning.size else 0
    horizon = {n: _horizon(norm[n], reference, growth_factor) for n in wrt}
    time = (np.asarray(state.step) + 1 + np.arange(n_steps)) * dt
    return Sensitivity(wrt=wrt, time=time, fluid_position=parts["x"], fluid_velocity=parts["v"],
                       wheel_angle=parts["theta"], wheel_angular_velocity=parts["omega"],
                       norm=norm, growth_rate=rate, reference_step=reference, horizon=horizon,
                       growth_factor=growth_factor, window=window, wheel_omega=omega)


def _horizon(norm: np.ndarray, reference: int, factor: float) -> int | None:
    """Steps after ``reference`` until ``norm`` ≥ factor·norm[reference] (the first non-zero
    value from ``reference`` on, if it is 0 there); None if never within the run."""
    nonzero = np.flatnonzero(norm[reference:] > 0)
    if not nonzero.size:
        return None
    start = reference + int(nonzero[0])
    above = np.flatnonzero(~(norm[start:] < factor * norm[start]))  # NaN/inf count as grown
    return None if not above.size else start - reference + int(above[0])


def horizon_warning(case, params, n_steps: int, window_steps: int, names, *,
                  growth_factor: float = DEFAULT_GROWTH_FACTOR, state=None, neighbours=None):
    """The ``Sensitivity`` of ``names`` over ``n_steps`` and a warning text when a loss over
    the last ``window_steps`` of them ends past the trustworthy horizon (else None)."""
    sens = sensitivity(case, params, n_steps, wrt=names, growth_factor=growth_factor,
                       state=state, neighbours=neighbours)
    trusted = sens.trusted_steps
    if trusted is None or n_steps <= trusted:
        return sens, None
    worst = min((h, n) for n, h in sens.horizon.items() if h is not None)
    growth = {n: float(sens.norm[n][-1] / max(sens.norm[n][sens.reference_step], 1e-300))
              for n in names}
    rates = {n: sens.median_growth_rate(n) for n in names}
    text = (f"the fitted run ({n_steps} steps, loss over the last {window_steps}) ends "
            f"{n_steps - trusted} steps past the trustworthy horizon: the state's derivative "
            f"w.r.t. {worst[1]} grows by {growth_factor:g}× within {worst[0]} steps of step "
            f"{sens.reference_step} (the wheel's first turn), so only the first {trusted} steps "
            "can be trusted; growth over the run "
            + ", ".join(f"{n} ×{growth[n]:.3g} (median rate {rates[n]:.3g}/s)" for n in names)
            + ". Shorten the run, fit segments (multiple shooting), or use "
            "rollout(..., gradient_horizon=K)")
    return sens, text
