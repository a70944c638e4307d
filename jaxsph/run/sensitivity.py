"""Forward-mode sensitivity of a rollout: how fast the state's derivative grows, and how far
ahead a gradient of the case can be trusted.

Free-surface impacts are chaotic: the exact derivative of the discrete map grows like
e^{λt}, and once it has grown by orders of magnitude a gradient (AD, FD, or an optimiser's
step) no longer tells which way the loss goes over any usable parameter step.
``sensitivity`` measures that growth for a user's own case with one forward-mode pass per
parameter (``jax.jvp`` inside the scan: memory of one state and its tangent, whatever the
length).

Growth alone misses a second failure: a loss can be rough — kinked by the hard pressure
clamp and by particles changing neighbours — so that its exact derivative says nothing about
any finite change although the tangent has not grown much yet. ``sensitivity`` therefore
also runs the rollout at p·(1 ± h) for a few small relative steps h (``secant_steps``, in the
same scan: the cost of 2 forward runs per step and parameter) and compares the secant of the
state with its tangent at every step; a window is trusted only where both hold.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..core.settings import positive_float, positive_int
from ..core.step import make_step
from ..neighbours.system import run_with_regrow
from .checks import check_wrt
from .rollout import check_steps
from .param_names import param_value, with_params

__all__ = ["DEFAULT_GROWTH_FACTOR", "DEFAULT_SECANT_STEPS", "DEFAULT_SECANT_TOLERANCE",
           "DEFAULT_WINDOW", "Sensitivity", "sensitivity"]

#: ``horizon``: the number of steps after the reference step until the tangent norm is this
#: many times its value there.
DEFAULT_GROWTH_FACTOR = 1e3
#: Steps of the sliding window of the finite-time growth rate.
DEFAULT_WINDOW = 10
#: Relative parameter steps h of the secant check (the run at p·(1 ± h)), largest first.
DEFAULT_SECANT_STEPS = (1e-2, 1e-3, 1e-4)
#: Largest relative mismatch |secant − tangent| / |tangent| still counted as linear.
DEFAULT_SECANT_TOLERANCE = 0.1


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
        secant_steps: the relative steps h of the secant check, largest first (empty: no
            check was run).
        secant_error: parameter → (len(secant_steps), n_steps): how far the tangent is
            from predicting the finite change of the run at p·(1 ± h):
            |(S(p(1+h)) − S(p(1−h)))/(2h) − p ∂S/∂p| relative to |p ∂S/∂p| — of the
            wheel's ω over the last ``window`` steps when the wheel turns (NaN until one
            window after its first turn), else of the whole state (the norm above). 0.01
            means the linearisation predicts a change of h to 1 %; NaN where the tangent is
            still below the secant's round-off.
        secant_tolerance: the largest ``secant_error`` counted as linear.
        rough_step: parameter → the first step index at which ``secant_error`` at the
            smallest h exceeds ``secant_tolerance`` (None: never within the run, or not
            checked): from there on no finite difference — and no optimiser step — sees
            what the exact derivative says. In a case whose wheel turns the check
            follows the wheel's ω (what its losses read), counted from the first turn;
            otherwise the whole state.
        state_secant_error: parameter → (K, n_steps): the whole state's mismatch alone.
        loss_value, loss_gradient, loss_secants: with ``loss=``: L, p ∂L/∂p (forward mode),
            and parameter → (K,) central secants (L(p(1+h)) − L(p(1−h)))/(2h), the same
            quantity measured over finite changes; ``loss_secant_error`` and
            ``loss_trusted`` compare them.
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
    secant_steps: tuple = ()
    secant_error: dict = dataclasses.field(default_factory=dict)
    secant_tolerance: float = DEFAULT_SECANT_TOLERANCE
    rough_step: dict = dataclasses.field(default_factory=dict)
    state_secant_error: dict = dataclasses.field(default_factory=dict)
    loss_value: float | None = None
    loss_gradient: dict = dataclasses.field(default_factory=dict)
    loss_secants: dict = dataclasses.field(default_factory=dict)

    @property
    def loss_secant_error(self) -> dict:
        """parameter → (K,) |secant − tangent| / |tangent| of the ``loss`` at each h."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return {n: np.abs(np.asarray(self.loss_secants[n]) - g) / abs(g)
                    for n, g in self.loss_gradient.items() if n in self.loss_secants}

    @property
    def loss_trusted(self) -> bool | None:
        """Whether the ``loss``'s exact derivative can be used (None: no loss was given):
        the run ends within ``trusted_steps`` and, for every parameter, the loss's secant
        at the smallest h agrees with its tangent within ``secant_tolerance``."""
        if self.loss_value is None:
            return None
        t = self.trusted_steps
        if t is not None and int(np.shape(self.time)[0]) > t:
            return False
        errs = self.loss_secant_error
        if not errs or any(e.size == 0 for e in errs.values()):
            return False  # no secant was run: nothing shows the loss is smooth
        return all(bool(e[-1] <= self.secant_tolerance) for e in errs.values())

    @property
    def trusted_steps(self) -> int | None:
        """Run length (steps from the start) up to which every parameter's gradient is
        trustworthy: both the growth and the secant check hold —
        ``min(reference_step + 1 + min(horizon), min(rough_step))`` (None: neither limit
        was reached within the run)."""
        limits = [self.reference_step + 1 + h for h in self.horizon.values() if h is not None]
        limits += [r for r in self.rough_step.values() if r is not None]
        return min(limits) if limits else None

    def trusted_by(self) -> str:
        """Which limit sets ``trusted_steps``: 'growth', 'secant' or 'none'."""
        t = self.trusted_steps
        if t is None:
            return "none"
        rough = [r for r in self.rough_step.values() if r is not None]
        return "secant" if rough and min(rough) == t else "growth"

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
        if self.secant_steps:
            for name in self.wrt:
                r = self.rough_step.get(name)
                err = np.asarray(self.secant_error.get(name, np.zeros((0, 0))))
                worst = (np.nanmax(err[-1]) if err.size and np.any(np.isfinite(err[-1]))
                         else math.nan)
                lines.append(f"  {name}: secant check at h = "
                             f"{', '.join(f'{h:g}' for h in self.secant_steps)}: " + (
                                 "nothing resolved (NaN: within a window of the first turn, "
                                 "or the tangent below round-off)" if not err.size or not
                                 np.any(np.isfinite(err[-1])) else
                                 f"rough from step {r} (error > {self.secant_tolerance:g} at "
                                 f"h = {self.secant_steps[-1]:g})" if r is not None else
                                 f"linear throughout (largest error {worst:.2g} at "
                                 f"h = {self.secant_steps[-1]:g})"))
        else:
            lines.append("  no secant check (secant_steps=()): trusted_steps is the growth "
                         "limit alone")
        if self.loss_value is not None:
            lines.append(f"  loss = {self.loss_value:.6g}")
            errs = self.loss_secant_error
            for name in self.wrt:
                g = self.loss_gradient.get(name)
                sec = np.asarray(self.loss_secants.get(name, ()))
                lines.append(f"    {name}: p·∂L/∂p = {g:.4g}" + (
                    "; secants " + ", ".join(f"{v:.4g} (h {h:g}, error {e:.2g})" for v, h, e in
                                             zip(sec, self.secant_steps, errs[name]))
                    if sec.size else "; no secant (secant_steps=())"))
            lines.append(f"  loss_trusted: {self.loss_trusted}")
        trusted = self.trusted_steps
        lines.append(f"  trusted_steps: {trusted}" + (
            f" (no horizon or roughness within the {n} steps)" if trusted is None
            else f" (set by the {self.trusted_by()} check)"))
        per = ("fluid_position", "fluid_velocity", "wheel_angle", "wheel_angular_velocity",
               "norm", "growth_rate")
        first = self.norm[self.wrt[0]] if self.wrt else time
        lines.append(f"  arrays: time {np.shape(time)}, wheel_omega {np.shape(self.wheel_omega)}"
                     f"; {', '.join(per)}: {{parameter: {np.shape(first)}}}"
                     + (f"; secant_error: {{parameter: ({len(self.secant_steps)}, {n})}}"
                        if self.secant_steps else ""))
        return "\n".join(lines)


def _is_float(a) -> bool:
    """Whether a leaf is differentiated (a float array); integer and bool leaves are not."""
    return jnp.issubdtype(jnp.result_type(a), jnp.inexact)


def _directions(params, name: str, secant_steps: tuple = ()):
    """What ``_tangent_fn``'s run takes for parameter ``name``: the relative tangent (a
    ``Params`` of zeros with p at ``name``: the tangent is ∂/∂(log p)) and, with secant
    steps h, the 2K perturbed ``Params`` (p(1+h)…, then p(1−h)…, a leading (2K,) axis;
    None without)."""
    value = param_value(params, name)
    dparams = with_params(jax.tree_util.tree_map(jnp.zeros_like, params), {name: value})
    if not secant_steps:
        return dparams, None
    h = jnp.asarray(tuple(float(x) for x in secant_steps), jnp.result_type(value))
    factors = jnp.concatenate([1 + h, 1 - h])
    k2 = 2 * len(secant_steps)
    many = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (k2,) + jnp.shape(a)), params)
    return dparams, with_params(many, {name: value * factors})


@functools.lru_cache(maxsize=16)
def _tangent_fn(config, neighbour_system, n_steps: int, secant_steps: tuple = ()):
    """One jitted ``run(state, nbrs, params, dparams, pparams) -> (outputs, overflow)`` per
    setup, whatever the parameter (``_directions`` gives its tangent ``dparams`` and
    perturbed ``pparams``: one compile serves every name): the per-step RMS tangents of a
    rollout along ``dparams`` (forward mode in the scan), and with ``secant_steps`` (K
    relative steps h) the mismatch of the secant of the runs at p·(1 ± h) — 2K members
    stepped beside the tangent, vmapped — against the tangent.

    outputs: (x, v, θ, ω, signed ω tangent, ω primal), each (n_steps,), the observables
    (n_steps, ...) and the tangents of their float leaves; with secant steps also the
    (x, v, θ, ω) mismatches, each (n_steps, K) in the tangent's units, and the perturbed
    members' observables (n_steps, 2K, ...).
    """
    step = make_step(config, neighbour_system)
    hs = tuple(float(h) for h in secant_steps)
    # the observables' float leaves are differentiated (a loss of them gets its tangent)
    def obs_floats(obs):
        return [a for a in jax.tree_util.tree_leaves(obs) if _is_float(a)]

    k = len(hs)

    def run(state, nbrs, params, dparams, pparams):
        leaves, treedef = jax.tree_util.tree_flatten(state)
        floats = [_is_float(a) for a in leaves]

        def split(s):
            ls = jax.tree_util.tree_leaves(s)
            return ([a for a, f in zip(ls, floats) if f], [a for a, f in zip(ls, floats) if not f])

        def merge(fl, other):
            fl, other = iter(fl), iter(other)
            return jax.tree_util.tree_unflatten(
                treedef, [next(fl) if f else next(other) for f in floats])

        rms = lambda a: jnp.sqrt(jnp.mean(jnp.sum(a * a, -1), -1))  # noqa: E731
        if k:
            h = jnp.asarray(hs, jnp.result_type(state.fluid.x))
            many = lambda a: jnp.broadcast_to(a, (2 * k,) + jnp.shape(a))  # noqa: E731
            pstep = jax.vmap(step)

        def body(carry, _):
            s, ds, nb, ps, pnb = carry
            fl, other = split(s)

            def f(fl_, p_):
                s2, nb2, obs = step(merge(fl_, other), nb, p_)
                fl2, other2 = split(s2)
                return (fl2, obs_floats(obs)), (other2, nb2, obs)

            (fl2, obs_f), (dfl2, dobs_f), (other2, nb2, obs) = jax.jvp(
                f, (fl, params), (ds, dparams), has_aux=True)
            s2 = merge(fl2, other2)
            d = merge(dfl2, other2)  # the integer leaves are not read from d
            out = (rms(d.fluid.x), rms(d.fluid.v), jnp.abs(d.wheel.angle),
                   jnp.abs(d.wheel.angular_velocity), d.wheel.angular_velocity,
                   obs.wheel_angular_velocity, obs, dobs_f)
            if k:
                ps, pnb, pobs = pstep(ps, pnb, pparams)
                sec = lambda a: (a[:k] - a[k:]) / (2 * h.reshape((k,) + (1,) * (a.ndim - 1)))  # noqa: E731
                mis = (rms(sec(ps.fluid.x) - d.fluid.x), rms(sec(ps.fluid.v) - d.fluid.v),
                       jnp.abs(sec(ps.wheel.angle) - d.wheel.angle),
                       sec(ps.wheel.angular_velocity) - d.wheel.angular_velocity)
                out = out + mis + (pobs,)
            return (s2, dfl2, nb2, ps, pnb), out

        fl0, _ = split(state)
        ds0 = [jnp.zeros_like(a) for a in fl0]
        if k:
            ps0 = jax.tree_util.tree_map(many, state)
            pnb0 = jax.tree_util.tree_map(many, nbrs)
        else:
            ps0 = pnb0 = None
        (_, _, final_nbrs, _, final_pnb), out = lax.scan(
            body, (state, ds0, nbrs, ps0, pnb0), None, length=n_steps)
        overflow = final_nbrs.overflow
        if k:  # a perturbed member that overflowed grows the shared list too
            overflow = overflow | jax.tree_util.tree_map(jnp.any, final_pnb.overflow)
        return out, overflow

    return jax.jit(run)


def sensitivity(case, params=None, n_steps: int = 100, wrt=("viscosity", "stiffness"), *,
                growth_factor: float = DEFAULT_GROWTH_FACTOR, window: int = DEFAULT_WINDOW,
                secant_steps=DEFAULT_SECANT_STEPS,
                secant_tolerance: float = DEFAULT_SECANT_TOLERANCE, loss=None,
                state=None, neighbours=None) -> Sensitivity:
    """Per-step growth of the state's derivative w.r.t. each parameter of ``wrt``.

    One forward-mode pass (``jax.jvp`` through each step of a ``lax.scan``) per parameter:
    the cost of ~2–3 forward runs each, and the memory of one, whatever ``n_steps``; the
    secant check adds 2 forward runs per relative step and parameter, stepped in the same
    scan (the default three steps: ~6 more forward runs per parameter).

    The trustworthy horizon: the tangent norm (see ``Sensitivity.norm``) is taken at the
    reference step — the first step after which the wheel turns, i.e. the impact (step 0
    without a wheel) — and the horizon is the number of steps after it until the norm has
    grown by ``growth_factor`` (default 1e3). On the 2D waterwheel (float64) the exact
    gradient and central finite differences stop agreeing to better than ~1e-3 about
    where the norm has grown by that much (experiments/gradient_horizon.py): losses that end
    later measure chaos more than the parameter.

    Roughness: growth is not the only way a gradient stops predicting finite changes. At
    ν = 0.01 m²/s on the coarse 2D waterwheel the norm grows 1e3× only 66 steps after the
    impact, yet a loss over the first 20 of them has FD slopes of +333, −121, +180 at
    relative steps 1e-2…1e-4 against AD's −3.6: the hard clamp's kinks. The secant check
    (``secant_steps``) runs the rollout at p·(1 ± h) and measures at every step how far the
    tangent is from the secant (``Sensitivity.secant_error``); ``rough_step`` is where it
    first exceeds ``secant_tolerance`` at the smallest h, and ``trusted_steps`` ends at
    whichever comes first (experiments/gradient_roughness.py).

    Args:
        case: the scenario; its config must have ``time_step='fixed'``.
        params: ``Params`` (default ``case.params``).
        n_steps: steps to run (static).
        wrt: the ``Params`` fields (one name or several; each must be non-zero: the
            tangent is relative to its value).
        growth_factor: growth (> 1) of the norm that ends the horizon.
        window: steps of the sliding window of the growth rate (and of the wheel ω's
            secant mismatch).
        secant_steps: relative steps h of the secant check (each in (0, 0.5)), default
            (1e-2, 1e-3, 1e-4); ``()`` skips the check (growth alone, ~3× cheaper). In
            float32 the smallest step is round-off-bound sooner: prefer float64.
        secant_tolerance: the largest relative secant mismatch counted as linear (0.1).
        loss: optional ``loss(obs) -> scalar`` of the run's ``Observables`` (each field
            with the leading (n_steps,) axis, as ``rollout`` returns them): its forward-mode
            derivative and its central secants at ``secant_steps`` are compared
            (``Sensitivity.loss_trusted``). This is the check that sees a window whose
            derivative cancels (mean ω over steps where ω's tangent changes sign), which no
            per-step measure can.
        state: the start state (default the case's).
        neighbours: the start neighbour list (default the case's).

    Returns:
        a ``Sensitivity``.
    """
    n_steps = check_steps(n_steps)
    window = positive_int("window", window, "steps of the growth-rate window (e.g. 10)")
    growth_factor = positive_float("growth_factor", growth_factor, "a growth factor > 1, e.g. 1e3")
    if not growth_factor > 1:
        raise ValueError(f"growth_factor={growth_factor!r} must be > 1 (e.g. 1e3)")
    secant_steps = _check_secant_steps(secant_steps)
    secant_tolerance = positive_float("secant_tolerance", secant_tolerance,
                                      "a relative mismatch, e.g. 0.1")
    params, wrt = check_wrt(case, params, wrt, "sensitivity")
    for n in wrt:
        if not np.any(np.asarray(param_value(params, n)) != 0):
            raise ValueError(f"{n}=0: the tangent is relative to the value (∂/∂log p); give a "
                             f"non-zero {n}")
    state = case.state if state is None else state
    nbrs = case.neighbours if neighbours is None else neighbours
    dt, dx = case.config.dt, case.config.dx
    samples = np.asarray(state.wheel_body.samples)
    radius = float(np.max(np.linalg.norm(samples, axis=-1))) if samples.size else 0.0

    parts = {k: {} for k in ("x", "v", "theta", "omega")}
    norm, rate, omega, secant_error, rough = {}, {}, None, {}, {}
    state_secant_error, loss_value, loss_gradient, loss_secants = {}, None, {}, {}
    if loss is not None and not callable(loss):
        raise ValueError(f"loss={loss!r} must be a function of the run's Observables "
                         "(leading (n_steps,) axis) returning a scalar, e.g. "
                         "lambda obs: obs.wheel_angular_velocity[-20:].mean()")
    eps = float(jnp.finfo(jnp.result_type(state.fluid.x)).eps)
    extent = float(np.max(np.abs(np.asarray(state.fluid.x)))) + dx
    weights = (1 / dx, dt / dx, radius / dx, dt * radius / dx)
    fn = _tangent_fn(case.config, case.neighbour_system, n_steps, secant_steps)
    for n in wrt:
        dparams, pparams = _directions(params, n, secant_steps)
        (out, nbrs, _) = run_with_regrow(lambda nb: fn(state, nb, params, dparams, pparams),
                                         case.neighbour_system, nbrs, state,
                                         where="in sensitivity")
        x, v, th, om, dom, omega = (np.asarray(a, float) for a in out[:6])
        obs, dobs = out[6], out[7]
        for key, a in zip(parts, (x, v, th, om)):
            parts[key][n] = a
        s = np.sqrt(sum((w * a) ** 2 for w, a in zip(weights, (x, v, th, om))))
        norm[n] = s
        with np.errstate(divide="ignore", invalid="ignore"):
            log = np.log(s)
            r = np.full(n_steps, np.nan)
            if window < n_steps:
                r[window:] = (log[window:] - log[:-window]) / (window * dt)
        rate[n] = np.where(np.isfinite(r), r, np.nan)
        if secant_steps:
            err, state_secant_error[n] = _secant_error(
                out[8:12], s, dom, omega, weights, secant_steps, window, eps, extent)
            secant_error[n] = err
            above = np.flatnonzero(err[-1] > secant_tolerance)
            rough[n] = int(above[0]) if above.size else None
        if loss is not None:
            loss_value, loss_gradient[n], loss_secants[n] = _loss_check(
                loss, obs, dobs, out[12] if secant_steps else None, secant_steps)

    turning = np.flatnonzero(omega != 0)
    reference = int(turning[0]) if turning.size else 0
    horizon = {n: _horizon(norm[n], reference, growth_factor) for n in wrt}
    time = (np.asarray(state.step) + 1 + np.arange(n_steps)) * dt
    return Sensitivity(wrt=wrt, time=time, fluid_position=parts["x"], fluid_velocity=parts["v"],
                       wheel_angle=parts["theta"], wheel_angular_velocity=parts["omega"],
                       norm=norm, growth_rate=rate, reference_step=reference, horizon=horizon,
                       growth_factor=growth_factor, window=window, wheel_omega=omega,
                       secant_steps=secant_steps, secant_error=secant_error,
                       secant_tolerance=secant_tolerance, rough_step=rough,
                       state_secant_error=state_secant_error, loss_value=loss_value,
                       loss_gradient=loss_gradient, loss_secants=loss_secants)


def _check_secant_steps(steps) -> tuple:
    """``secant_steps`` as a tuple of floats in (0, 0.5), largest first; () for none."""
    if steps is None:
        return ()
    try:
        hs = tuple(float(h) for h in np.atleast_1d(np.asarray(steps, dtype=float)))
    except (TypeError, ValueError):
        raise ValueError(f"secant_steps={steps!r}: give relative steps, e.g. (1e-2, 1e-3, 1e-4), "
                         "or () for none") from None
    for h in hs:
        if not (math.isfinite(h) and 0 < h < 0.5):
            raise ValueError(f"secant_steps contains {h!r}: each relative step must be in "
                             "(0, 0.5), e.g. (1e-2, 1e-3, 1e-4)")
    return tuple(sorted(set(hs), reverse=True))


def _secant_error(mismatch, norm, omega_tangent, omega, weights, steps, window: int,
                  eps: float, extent: float):
    """((K, n_steps) relative secant mismatch, (K, n_steps) the state's alone).

    When the wheel turns: the wheel ω's mismatch over a trailing window of ``window``
    steps — the quantity a wheel's loss reads — from one full window after its first turn
    on (NaN before: the first contact is one discrete event, rough at any h, that a window
    mean of ω smooths out; the loss check sees it where it matters). Otherwise the whole
    state's (combined norm, as ``norm``). NaN where the tangent is below what the secant
    at that h can resolve (round-off of the perturbed runs)."""
    mx, mv, mth, mom = (np.asarray(a, float).T for a in mismatch)  # each (K, n_steps)
    wx, wv, wth, wom = weights
    state = np.sqrt((wx * mx) ** 2 + (wv * mv) ** 2 + (wth * mth) ** 2 + (wom * mom) ** 2)
    hs = np.asarray(steps)[:, None]
    # a secant of positions ~extent resolves changes down to eps·extent/h (in dx units)
    floor_state = 10 * eps * extent * wx / hs
    with np.errstate(divide="ignore", invalid="ignore"):
        state_err = np.where(norm[None] > floor_state, state / norm[None], np.nan)
        kernel = np.ones(window)
        num = np.sqrt(np.stack([np.convolve(m ** 2, kernel)[:m.size] for m in mom]))
        den = np.sqrt(np.convolve(omega_tangent ** 2, kernel)[:omega_tangent.size])[None]
        scale = np.sqrt(np.convolve(omega ** 2, kernel)[:omega.size])[None]
        floor_omega = 10 * eps * np.maximum(scale, 1e-300) / hs
        omega_err = np.where(den > floor_omega, num / den, np.nan)
    turning = np.flatnonzero(omega != 0)
    if not turning.size:
        return state_err, state_err
    omega_err[:, :turning[0] + window] = np.nan
    return omega_err, state_err


def _loss_check(loss, obs, dobs_floats, perturbed, steps):
    """(L, p ∂L/∂p by forward mode, (K,) central secants (L(p(1+h)) − L(p(1−h)))/(2h)) of
    ``loss(obs)``: the tangent from the scan's observable tangents, the secants from the
    perturbed members' observables (n_steps, 2K, ...)."""
    leaves, treedef = jax.tree_util.tree_flatten(obs)
    it = iter(dobs_floats)
    tangents = [next(it) if _is_float(a) else np.zeros(np.shape(a), jax.dtypes.float0)
                for a in leaves]
    value, tangent = jax.jvp(loss, (obs,), (jax.tree_util.tree_unflatten(treedef, tangents),))
    for name, a in (("loss", value), ("its tangent", tangent)):
        if np.ndim(a) != 0:
            raise ValueError(f"loss returned {name} of shape {np.shape(a)}: it must return one "
                             "scalar, e.g. obs.wheel_angular_velocity[-20:].mean()")
    if perturbed is None:
        return float(value), float(tangent), np.zeros(0)
    members = jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1), perturbed)
    values = np.asarray(jax.vmap(loss)(members), float)
    k = len(steps)
    secants = (values[:k] - values[k:]) / (2 * np.asarray(steps))
    return float(value), float(tangent), secants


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
                    growth_factor: float = DEFAULT_GROWTH_FACTOR, state=None, neighbours=None,
                    loss=None, secant_steps=DEFAULT_SECANT_STEPS[-1:]):
    """The ``Sensitivity`` of ``names`` over ``n_steps`` and a warning text when a loss over
    the last ``window_steps`` of them cannot be trusted (else None): it ends past the
    growth horizon or the secant check's rough step, or — with ``loss`` (a function of the
    observables) — its secant disagrees with its tangent at the smallest relative step
    (``secant_steps``: only that one by default, the step the verdict reads)."""
    sens = sensitivity(case, params, n_steps, wrt=names, growth_factor=growth_factor,
                       secant_steps=secant_steps, state=state, neighbours=neighbours, loss=loss)
    texts = []
    trusted = sens.trusted_steps
    if trusted is not None and n_steps > trusted:
        growth = {n: float(sens.norm[n][-1] / max(sens.norm[n][sens.reference_step], 1e-300))
                  for n in names}
        rates = {n: sens.median_growth_rate(n) for n in names}
        if sens.trusted_by() == "secant":
            worst = min((r, n) for n, r in sens.rough_step.items() if r is not None)
            why = (f"the tangent w.r.t. {worst[1]} stops predicting the run's change at a "
                   f"relative step of {sens.secant_steps[-1]:g} from step {worst[0]} on "
                   f"(secant mismatch > {sens.secant_tolerance:g})")
        else:
            worst = min((h, n) for n, h in sens.horizon.items() if h is not None)
            why = (f"the state's derivative w.r.t. {worst[1]} grows by {growth_factor:g}× "
                   f"within {worst[0]} steps of step {sens.reference_step} (the wheel's first "
                   "turn)")
        texts.append(
            f"the fitted run ({n_steps} steps, loss over the last {window_steps}) ends "
            f"{n_steps - trusted} steps past the trustworthy window: {why}, so only the first "
            f"{trusted} steps can be trusted; growth over the run "
            + ", ".join(f"{n} ×{growth[n]:.3g} (median rate {rates[n]:.3g}/s)" for n in names))
    if loss is not None and sens.secant_steps:
        bad = {n: e[-1] for n, e in sens.loss_secant_error.items()
               if not e[-1] <= sens.secant_tolerance}
        if bad:
            texts.append(
                "the loss's exact derivative does not predict its change over a relative step "
                f"of {sens.secant_steps[-1]:g}: "
                + ", ".join(f"{n}: p·∂L/∂p = {sens.loss_gradient[n]:.3g}, secant "
                            f"{sens.loss_secants[n][-1]:.3g} (off by {bad[n]:.2g})" for n in bad)
                + " — the loss is rough (clamp kinks, a window whose derivative cancels)")
    if not texts:
        return sens, None
    return sens, "; ".join(texts) + (
        ". Shorten the run, fit segments (multiple shooting: fit_reference(case, reference)), use "
        "rollout(..., gradient_horizon=K), or a smoothed ensemble gradient "
        "(jaxsph.ensemble_gradient)")
