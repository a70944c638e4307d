"""A gradient a design or a fit can use where the flow is chaotic and the loss kinked.

After a surge hits the wheel, the exact derivative of a loss of ω says little about any
finite change of a parameter: the loss jumps between nearby parameter values (chaos, the
hard pressure clamp's kinks, particles changing neighbours), so AD, FD and the secant over
a usable step all disagree (``jaxsph.sensitivity(..., loss=...)`` measures it).
``ensemble_gradient`` estimates instead the derivative of the *smoothed* loss

    L_σ(p) = E_u[ L(p · exp(σ u)) ],   u ~ N(0, 1) per parameter (plus a jitter of the
                                       initial positions, ξ ~ N(0, (jitter · dx)²) each),

the loss averaged over parameter values within a relative spread σ — the quantity a
design or an optimiser step of that size sees. Two estimators come from the same members,
run as one vmapped forward-mode call:

* first order (pathwise): the mean of the members' exact derivatives, E[∂L/∂log p];
* zeroth order (Gaussian smoothing, Stein's identity: ∂L_σ/∂log p = E[L · u] / σ), as the
  least-squares slope of the antithetic pairs' half-differences (L(+u) − L(−u)) / (2σ) on
  u — the pairs (u, −u) share their jitter; exact for a linear loss.

Both are unbiased for ∂L_σ/∂log p when L is continuous in p; where it is rough the
pathwise one has a huge variance (members' derivatives of ±10³ around a mean of ±1) and the
zeroth-order one a bounded one. They are combined with the weight that minimises the
variance (Suh et al. 2022, "Do differentiable simulators give better policy gradients?",
the α-order estimator), and where they disagree beyond their standard errors the zeroth
order is used alone.
``check=True`` also measures the secant of the ensemble-mean loss over ±``check_step``
(common members), what the gradient should predict.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..core.settings import positive_float, positive_int
from ..neighbours.system import run_with_regrow
from .checks import check_neighbours, check_state, check_wrt
from .rollout import NoCheckpoint, check_steps, compiled_rollout
from .param_names import param_value, with_params

__all__ = ["EnsembleGradient", "ensemble_gradient"]


@dataclasses.dataclass(repr=False)
class EnsembleGradient:
    """What ``ensemble_gradient`` returns. Gradients are absolute, ∂L̄/∂p (what ``jax.grad``
    gives for one run); ``*_std_error`` are one standard error of the member mean.

    Attributes:
        wrt: the parameter names; members: the number of runs (antithetic pairs × 2).
        spread: σ, the relative parameter spread; jitter: the initial-position jitter, in
            particle spacings dx.
        value, value_std_error: the ensemble-mean loss L̄ (an estimate of L_σ(p)).
        gradient, std_error: name → the combined estimate of ∂L_σ/∂p and its standard error.
        first_order, first_order_std_error: name → mean of the members' exact derivatives.
        zeroth_order, zeroth_order_std_error: name → the Gaussian-smoothing estimate.
        weight: name → α, the first-order weight of the combination (0…1).
        agree: name → whether the two estimators agree within 3 combined standard errors
            (False: the loss is rough at the members' scale — trust the zeroth order).
        member_values: (members,) each member's loss; member_gradients: name →
            (members,) each member's exact ∂L/∂p.
        secant, secant_std_error: with ``check=True``, name → (L̄(p(1+h)) − L̄(p(1−h)))
            / (2hp) over the same members (h = ``check_step``), else empty.
        check_step: h of the secant; seconds: wall time of the estimate (compile
            included), and of the check in ``check_seconds``.
    """

    wrt: tuple
    members: int
    spread: float
    jitter: float
    value: float
    value_std_error: float
    gradient: dict
    std_error: dict
    first_order: dict
    first_order_std_error: dict
    zeroth_order: dict
    zeroth_order_std_error: dict
    weight: dict
    agree: dict
    member_values: np.ndarray
    member_gradients: dict
    secant: dict = dataclasses.field(default_factory=dict)
    secant_std_error: dict = dataclasses.field(default_factory=dict)
    check_step: float | None = None
    seconds: float = 0.0
    check_seconds: float = 0.0

    def __repr__(self) -> str:
        lines = [f"EnsembleGradient: {self.members} members (spread σ = {self.spread:g}, "
                 f"jitter {self.jitter:g} dx), loss {self.value:.6g} ± "
                 f"{self.value_std_error:.2g}, {self.seconds:.1f} s"]
        for n in self.wrt:
            line = (f"  ∂L/∂{n} = {self.gradient[n]:.4g} ± {self.std_error[n]:.2g} "
                    f"(first order {self.first_order[n]:.4g} ± "
                    f"{self.first_order_std_error[n]:.2g}, zeroth order "
                    f"{self.zeroth_order[n]:.4g} ± {self.zeroth_order_std_error[n]:.2g}, "
                    f"weight {self.weight[n]:.2f}"
                    + ("" if self.agree[n] else ", the estimators disagree: rough loss") + ")")
            if n in self.secant:
                line += (f"; secant over ±{self.check_step:g}: {self.secant[n]:.4g} ± "
                         f"{self.secant_std_error[n]:.2g}")
            lines.append(line)
        return "\n".join(lines)


@functools.lru_cache(maxsize=8)
def _members_fn(config, neighbour_system, n_steps: int, names: tuple, loss, tangents: bool):
    """jit(vmap(member)): member(theta (P,) log params, x0, base, nbrs) -> ((L, ∂L/∂θ (P,)),
    overflow) by forward mode (``jacfwd`` over P log-parameters; zeros without
    ``tangents``: the check's forward-only runs), one compile per loss."""
    run = compiled_rollout(config, neighbour_system, n_steps, NoCheckpoint())

    def member(theta, x0, base, state, nbrs):
        def f(th):
            params = with_params(base, {n: jnp.exp(th[j]) for j, n in enumerate(names)})
            s = dataclasses.replace(state, fluid=dataclasses.replace(state.fluid, x=x0))
            _, final_nbrs, obs = run(s, nbrs, params)
            value = loss(obs)
            return value, (value, final_nbrs.overflow)

        if not tangents:
            value, (_, overflow) = f(theta)
            return (value, jnp.zeros_like(theta)), overflow
        jac, (value, overflow) = jax.jacfwd(f, has_aux=True)(theta)
        return (value, jac), overflow

    return jax.jit(jax.vmap(member, in_axes=(0, 0, None, None, None)))


def ensemble_gradient(case, loss, params=None, n_steps: int = 100, wrt=("viscosity",), *,
                      members: int = 32, spread: float = 0.02, jitter: float = 1e-6,
                      seed: int = 0, check: bool = False, check_step: float = 0.02,
                      state=None, neighbours=None) -> EnsembleGradient:
    """The gradient of the loss averaged over nearby parameters and start positions.

    Args:
        case: the scenario (``time_step='fixed'``).
        loss: ``loss(obs) -> scalar`` of the run's ``Observables`` (leading (n_steps,) axis
            on every field), e.g. ``lambda obs: obs.wheel_angular_velocity[-20:].mean()``.
            Pass the same function object again to reuse the compiled program.
        params: ``Params`` (default ``case.params``); each ``wrt`` value must be > 0.
        n_steps: steps of every member's run (static).
        wrt: the ``Params`` fields to differentiate (one name or several).
        members: runs in the ensemble, even (antithetic pairs), ≥ 4; the standard errors
            fall as 1/√members, the cost grows linearly (each member is one forward-mode
            run: ~(1 + len(wrt)) forward runs' work).
        spread: σ, the relative parameter spread of the smoothing (each member uses
            p·exp(σu), u ~ N(0, 1)): the scale of change the gradient describes. Take it at
            least twice the step a design or fit will make: where the loss is rough its
            slope depends on the scale (coarse waterwheel, ν = 0.002: −239 at σ = 2 %, −37
            at 4 %), and a secant over ±σ averages that slope over as wide a range as the
            smoothing (README, "A gradient for rough windows"). Default 2 %.
        jitter: standard deviation of the initial-position jitter, in particle spacings
            (default 1e-6; 0 for none).
        seed: the random members' seed (the same seed gives the same members).
        check: also run the members at p(1 ± ``check_step``) (forward only, 2 × members
            runs) and report the ensemble secant that the gradient should predict.
        state: the start state (default the case's).
        neighbours: the start neighbour list (default the case's).

    Returns:
        an ``EnsembleGradient``.
    """
    n_steps = check_steps(n_steps)
    if not callable(loss):
        raise ValueError(f"loss={loss!r} must be a function of the run's Observables returning "
                         "a scalar, e.g. lambda obs: obs.wheel_angular_velocity[-20:].mean()")
    members = positive_int("members", members, "an even number of runs, e.g. 32")
    spread = positive_float("spread", spread, "a relative spread, e.g. 0.02")
    if spread >= 0.5:
        raise ValueError(f"spread={spread!r} is a relative spread: give one below 0.5, e.g. 0.02")
    jitter = float(jitter)
    if not (math.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"jitter={jitter!r} must be ≥ 0 particle spacings (e.g. 1e-6)")
    check_step = positive_float("check_step", check_step, "a relative step, e.g. 0.02")
    params, wrt = check_wrt(case, params, wrt, "ensemble_gradient", "('viscosity',)")
    if members < 4 or members % 2 or members // 2 <= len(wrt):
        raise ValueError(f"members={members}: give an even number ≥ 4 (antithetic pairs), "
                         "with more pairs than parameters, e.g. 32")
    for n in wrt:
        if np.ndim(param_value(params, n)) != 0 or not float(param_value(params, n)) > 0:
            raise ValueError(f"{n}={param_value(params, n)!r}: the members spread it relatively "
                             f"(p·exp(σu)); give a scalar {n} > 0")
    state = check_state(case, state)
    nbrs = check_neighbours(case, neighbours)
    dtype = jnp.result_type(state.fluid.x)
    p0 = np.array([float(param_value(params, n)) for n in wrt])

    rng = np.random.default_rng(seed)
    pairs = members // 2
    u_half = rng.standard_normal((pairs, len(wrt)))
    xi_half = rng.standard_normal((pairs,) + tuple(np.shape(state.fluid.x)))
    u = np.concatenate([u_half, -u_half])            # (M, P): antithetic pairs i, i + M/2
    xi = np.concatenate([xi_half, xi_half])          # a pair shares its jitter
    x0 = jnp.asarray(np.asarray(state.fluid.x) + jitter * case.config.dx * xi, dtype)

    def run_members(theta, tangents=True):
        fn = _members_fn(case.config, case.neighbour_system, n_steps, wrt, loss, tangents)

        def attempt(nb):
            (values, jac), overflow = fn(jnp.asarray(theta, dtype), x0, params, state, nb)
            return (values, jac), jax.tree_util.tree_map(jnp.any, overflow)

        (values, jac), grown, _ = run_with_regrow(attempt, case.neighbour_system, nbrs, state,
                                                  where="in ensemble_gradient")
        return np.asarray(values, float), np.asarray(jac, float), grown

    t0 = time.perf_counter()
    log_p = np.log(p0)[None] + spread * u
    values, jac, nbrs = run_members(log_p)
    if not np.all(np.isfinite(values)):
        bad = np.flatnonzero(~np.isfinite(values))
        raise FloatingPointError(f"{bad.size} of {members} members' loss is not finite (first: "
                                 f"member {bad[0]}, {dict(zip(wrt, np.exp(log_p[bad[0]])))}): "
                                 "lower spread or check the case runs at those values")
    seconds = time.perf_counter() - t0
    se = lambda a: float(np.std(a, ddof=1) / math.sqrt(a.shape[0]))  # noqa: E731
    first, first_se, zeroth, zeroth_se = {}, {}, {}, {}
    combined, combined_se, weight, agree = {}, {}, {}, {}
    member_grads = {}
    # Zeroth order as a least-squares slope: the pairs' half-differences
    # y_i = (L(+u_i) − L(−u_i)) / (2σ) regressed on u_i (all parameters at once). For a
    # linear loss it is exact (the plain Stein mean Σ y u / n carries the noise of Σu²/n ≠ 1);
    # for a rough one it is the slope of the smoothed loss over the members. Its error: the
    # sandwich (heteroscedasticity-robust) covariance of the regression.
    y = (values[:pairs] - values[pairs:]) / (2 * spread)          # (pairs,)
    gram_inv = np.linalg.inv(u_half.T @ u_half)                    # (P, P)
    slope = gram_inv @ u_half.T @ y                                 # (P,) ∂L_σ/∂log p
    resid = y - u_half @ slope
    meat = (u_half * resid[:, None] ** 2).T @ u_half
    slope_cov = gram_inv @ meat @ gram_inv * pairs / max(pairs - len(wrt), 1)
    for j, n in enumerate(wrt):
        # relative (∂/∂log p) per member and per pair, then absolute by the base value
        g1 = jac[:, j]                                   # (M,) each member's ∂L/∂log p
        g1_pair = 0.5 * (g1[:pairs] + g1[pairs:])       # pairs are the independent samples
        scale = 1.0 / p0[j]
        first[n], first_se[n] = float(g1_pair.mean()) * scale, se(g1_pair) * scale
        zeroth[n] = float(slope[j]) * scale
        zeroth_se[n] = float(math.sqrt(max(slope_cov[j, j], 0.0))) * scale
        gap = abs(first[n] - zeroth[n])
        agree[n] = bool(gap <= 3 * math.hypot(first_se[n], zeroth_se[n]))
        # inverse-variance weight; where the two disagree the pathwise mean is biased — a
        # derivative that spikes where the loss drops steeply, sampled too rarely — so the
        # zeroth order is used alone (Suh et al.'s robustness check)
        v1, v0 = first_se[n] ** 2, zeroth_se[n] ** 2
        a = float(v0 / (v0 + v1)) if agree[n] and v0 + v1 > 0 else 0.0
        combined[n] = a * first[n] + (1 - a) * zeroth[n]
        combined_se[n] = math.sqrt(a * a * v1 + (1 - a) ** 2 * v0)
        weight[n] = a
        member_grads[n] = g1 * np.exp(-log_p[:, j])  # ∂L/∂p at each member's own value
    pair_mean = 0.5 * (values[:pairs] + values[pairs:])
    result = EnsembleGradient(
        wrt=wrt, members=members, spread=spread, jitter=jitter, value=float(values.mean()),
        value_std_error=se(pair_mean), gradient=combined, std_error=combined_se,
        first_order=first, first_order_std_error=first_se, zeroth_order=zeroth,
        zeroth_order_std_error=zeroth_se, weight=weight, agree=agree, member_values=values,
        member_gradients=member_grads, seconds=seconds)
    if check:
        t1 = time.perf_counter()
        result.check_step = check_step
        dlog = math.log1p(check_step) - math.log1p(-check_step)
        for j, n in enumerate(wrt):
            shift = np.zeros(len(wrt))
            shift[j] = 1.0
            up, _, nbrs = run_members(log_p + math.log1p(check_step) * shift, False)
            down, _, nbrs = run_members(log_p + math.log1p(-check_step) * shift, False)
            diff = (up - down) / dlog                    # (M,) per member, ∂/∂log p units
            diff_pair = 0.5 * (diff[:pairs] + diff[pairs:])
            result.secant[n] = float(diff_pair.mean()) / p0[j]
            result.secant_std_error[n] = se(diff_pair) / p0[j]
        result.check_seconds = time.perf_counter() - t1
    return result
