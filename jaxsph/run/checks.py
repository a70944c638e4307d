"""Checks of what ``rollout``, ``ensemble`` and ``simulate`` are given, before anything runs.

A case compiles for its particle counts and its float dtype: a ``Params``, start state or
neighbour list of another dtype or particle count used to fail deep inside ``lax.scan``
("carry input and carry output must have equal types", a broadcasting error, or
``'dict' object has no attribute 'viscosity'``). These checks say instead which input
differs, how, and what to pass.

They read only types, shapes and dtypes (``jax.typeof``, which tracers have too), never
values: they run eagerly before the jitted call, work the same under ``jit``, ``grad``,
``jvp`` and ``vmap`` (a traced leaf has its per-example shape), and trigger no compile.

Dtypes: every float leaf of the params and the state must have the case's float dtype
(that of ``case.state.fluid.x``, chosen by the builder's ``dtype=``). Weakly typed values
— Python floats, ``jnp.asarray(1e-3)``, ``jax.grad`` of a Python float — take the case's
dtype, as in JAX. Nothing is cast silently: a float64 ``Params`` on a float32 case would
be computed in float32 (and its gradients come back rounded to float32), a float32
``Params`` on a float64 case rounds the parameters to float32 — either is refused with a
message saying how to make them agree.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from ..core.state import Params, State, validate_params
from .param_names import check_name

__all__ = ["DtypeMismatchError", "case_dtype", "check_neighbours", "check_params",
           "check_state", "check_wrt", "run_inputs"]


class DtypeMismatchError(TypeError, ValueError):
    """An input's float dtype is not the case's. A TypeError (what JAX raised for it) and a
    ValueError (what the command line reports as a one-line error)."""


def case_dtype(case) -> np.dtype:
    """The float dtype a case computes in: that of its state's fluid positions."""
    return np.dtype(case.state.fluid.x.dtype)


def _aval(x):
    """(shape, dtype, weak) of an array, tracer or number, or None for anything else."""
    try:
        a = jax.typeof(x)
    except Exception:  # noqa: BLE001 - a string, a list …: validate_params names it
        return None
    dtype = getattr(a, "dtype", None)
    if dtype is None:
        return None
    return tuple(a.shape), np.dtype(dtype), bool(getattr(a, "weak_type", False))


def _dtype_advice(given, wanted) -> str:
    x64 = ("; float64 needs jax.config.update('jax_enable_x64', True) first"
           if given == np.float64 else "")
    return (f"build the case in {given} (dtype='{given}' to its builder{x64}), or give the "
            f"params and state in the case's {wanted}")


def _mismatched_floats(pairs, dtype):
    """The names of the (name, value) pairs whose value is a strongly typed float of
    another dtype than ``dtype``, and their dtypes."""
    bad = {}
    for name, value in pairs:
        a = _aval(value)
        if a is None or a[2] or not np.issubdtype(a[1], np.floating):
            continue
        if a[1] != dtype:
            bad[name] = a[1]
    return bad


def _params_from_mapping(case, values: Mapping) -> Params:
    """``case.params`` with the fields named in ``values`` replaced (numbers and lists
    become arrays of the case's dtype; arrays and tracers are kept as they are)."""
    names = [f.name for f in dataclasses.fields(Params)]
    unknown = [k for k in values if k not in names]
    if unknown:
        what = "is not a Params field" if len(unknown) == 1 else "are not Params fields"
        raise ValueError(f"params: {', '.join(repr(k) for k in unknown)} {what}: the fields "
                         f"are {', '.join(names)}")
    dtype = case_dtype(case)
    new = {}
    for k, v in values.items():
        if isinstance(v, (str, bytes)) or v is None:
            raise ValueError(f"params[{k!r}]={v!r} must be a number"
                             + (" or a vector" if k == "gravity" else ""))
        if isinstance(v, (int, float, list, tuple)) and not isinstance(v, bool):
            try:
                v = jnp.asarray(v, dtype)
            except (TypeError, ValueError):
                raise ValueError(f"params[{k!r}]={v!r} must be a number"
                                 + (" or a vector" if k == "gravity" else "")) from None
        new[k] = v
    return dataclasses.replace(case.params, **new)


def check_params(case, params=None, *, batched: bool = False) -> Params:
    """The ``Params`` to run ``case`` with: ``case.params`` for None; a dict of Params
    fields (e.g. ``{"viscosity": 1e-3}``) replaces those fields of ``case.params``
    (not ``batched``: ensembles take ``jaxsph.sweep``). TypeError for anything else,
    ValueError naming a field of the wrong shape (``batched``: after the leading axis),
    ``DtypeMismatchError`` naming the fields of another float dtype."""
    if params is None:
        params = case.params
    elif isinstance(params, Mapping) and not batched:
        params = _params_from_mapping(case, params)
    elif not isinstance(params, Params):
        got = type(params).__name__
        if batched:
            raise TypeError(f"params must be a batched jaxsph.Params, got a {got}: make one "
                            "with jaxsph.sweep(case.params, viscosity=[1e-4, 1e-3]) or "
                            "jaxsph.stack_params([...])")
        raise TypeError(f"params must be a jaxsph.Params (e.g. case.params, or "
                        f"dataclasses.replace(case.params, viscosity=1e-3)) or a dict of its "
                        f"fields, got a {got}")
    dtype = case_dtype(case)
    fields = [(f.name, getattr(params, f.name)) for f in dataclasses.fields(Params)]
    # shapes: a scalar per field, gravity (dim,) — in an ensemble after the batch axis
    # (not batched alike: the caller says so)
    avals = {name: _aval(value) for name, value in fields}
    leads = {a[0][0] if a[0] else None for a in avals.values() if a is not None}
    uniform = len(leads) == 1 and None not in leads
    for name, value in fields:
        a = avals[name]
        want = _aval(getattr(case.params, name))
        if a is None or want is None or (batched and not uniform):
            continue
        shape = a[0][1:] if batched else a[0]
        if shape != want[0]:
            if not batched and len(a[0]) == len(want[0]) + 1 and a[0][1:] == want[0]:
                raise ValueError(f"params.{name} has shape {a[0]}, one member's is {want[0]}: "
                                 "rollout and simulate take one parameter set; run a batch "
                                 "with jaxsph.ensemble (or vmap the rollout)")
            raise ValueError(f"params.{name} has shape {shape}, the case's has {want[0]}"
                             + (f" (gravity is a vector of dim={case.config.dim} components)"
                                if name == "gravity" else " (a scalar)"))
    bad = _mismatched_floats(fields, dtype)
    if bad:
        given = np.result_type(*bad.values())
        floats = [n for n, v in fields if (a := _aval(v)) is not None and not a[2]
                  and np.issubdtype(a[1], np.floating)]
        what = ("params are" if list(bad) == floats else
                f"params.{next(iter(bad))} is" if len(bad) == 1 else
                f"params ({', '.join(bad)}) are")
        raise DtypeMismatchError(
            f"{what} {given} but the case is {dtype}: {_dtype_advice(given, dtype)}, e.g. "
            f"jax.tree_util.tree_map(lambda a: jnp.asarray(a, '{dtype}'), params)")
    return params


def _counts(state) -> dict:
    """Particle counts and dimension of a state, by the names a user knows them by."""
    def rows(x):
        a = _aval(x)
        return None if a is None or not a[0] else a[0]

    out = {}
    for what, x in (("fluid particles", state.fluid.x), ("boundary samples", state.boundary.x),
                    ("wheel samples", getattr(state.wheel_body, "samples", None))):
        shape = rows(x)
        if shape is not None:
            out[what] = shape[0]
            out.setdefault("dimensions", shape[-1] if len(shape) > 1 else None)
    return out


def check_state(case, state=None) -> State:
    """The start ``State`` to run ``case`` from (``case.state`` for None): of the case's
    structure, particle counts (ValueError naming them) and float dtype
    (``DtypeMismatchError``)."""
    if state is None:
        return case.state
    if not isinstance(state, State):
        raise TypeError(f"state must be a jaxsph.State (case.state, or the final state a "
                        f"rollout or simulate of this case returned), got a "
                        f"{type(state).__name__}")
    mine, theirs = _counts(case.state), _counts(state)
    differ = [k for k in mine if theirs.get(k) != mine[k]]
    if differ:
        said = ", ".join(f"{theirs.get(k)} {k}" for k in differ)
        case_has = ", ".join(f"{mine[k]} {k}" for k in differ)
        raise ValueError(
            f"state has {said}; the case has {case_has}: a case runs the particles it was "
            "built with (its neighbour list and compiled step are sized for them); pass a "
            "state of this case (case.state or one its runs returned), or the case that "
            "goes with the state (e.g. jaxsph.load_case(file, frame) for a stored one)")
    want, leaves = (jax.tree_util.tree_flatten_with_path(s) for s in (case.state, state))
    if want[1] != leaves[1]:
        raise ValueError("state does not have the structure of the case's State: pass "
                         "case.state or a state a run of this case returned")
    paths = [jax.tree_util.keystr(p).lstrip(".") for p, _ in want[0]]
    for path, (_, w), (_, x) in zip(paths, want[0], leaves[0]):
        a, b = _aval(w), _aval(x)
        if a is not None and b is not None and a[0] != b[0]:
            raise ValueError(f"state.{path} has shape {b[0]}, the case's {a[0]}: pass a state "
                             "of this case (case.state or one its runs returned)")
    dtype = case_dtype(case)
    bad = _mismatched_floats([(p, x) for p, (_, x) in zip(paths, leaves[0])], dtype)
    # integer leaves (the step counter) must keep their dtype too
    for path, (_, w), (_, x) in zip(paths, want[0], leaves[0]):
        a, b = _aval(w), _aval(x)
        if (a is not None and b is not None and not b[2]
                and not np.issubdtype(a[1], np.floating) and a[1] != b[1]):
            raise DtypeMismatchError(f"state.{path} is {b[1]}, the case's {a[1]}: pass a "
                                     "state of this case (case.state or one its runs returned)")
    if bad:
        given = np.result_type(*bad.values())
        what = ("state is" if len(bad) == sum(
            1 for _, w in want[0] if (a := _aval(w)) is not None
            and np.issubdtype(a[1], np.floating)) else
            f"state.{next(iter(bad))} is" if len(bad) == 1 else
            f"state ({', '.join(bad)}) are")
        raise DtypeMismatchError(f"{what} {given} but the case is {dtype}: "
                                 f"{_dtype_advice(given, dtype)} (a state of this case: "
                                 "case.state or one its runs returned)")
    return state


def check_neighbours(case, neighbours=None):
    """The neighbour list to start from (``case.neighbours`` for None): one for the case's
    particles (its reference positions' shape and dtype; the list's width may have grown)."""
    if neighbours is None:
        return case.neighbours
    want = _aval(getattr(case.neighbours, "reference_position", None))
    got = _aval(getattr(neighbours, "reference_position", None))
    if want is None:
        return neighbours
    if got is None:
        raise TypeError(f"neighbours must be a neighbour list of this case (case.neighbours, "
                        f"or one a rollout returned with return_neighbours=True), got a "
                        f"{type(neighbours).__name__}")
    if got[0] != want[0]:
        raise ValueError(f"neighbours are a list for {got[0][0]} particles in {got[0][-1]}D, the "
                         f"case has {want[0][0]} (fluid + wheel) in {want[0][-1]}D: pass "
                         "case.neighbours or one a rollout of this case returned "
                         "(return_neighbours=True), or leave neighbours out")
    if not got[2] and got[1] != want[1]:
        raise DtypeMismatchError(f"neighbours are {got[1]} but the case is {want[1]}: pass "
                                 "case.neighbours or one a rollout of this case returned")
    return neighbours


def run_inputs(case, params=None, state=None):
    """``(params, state)`` for a run of ``case``: ``check_params`` and ``check_state``
    (None: the case's own)."""
    state = check_state(case, state)
    return check_params(case, params), state


def check_wrt(case, params, wrt, caller: str, example: str = "('viscosity', 'stiffness')"):
    """(params, wrt as a tuple) for the derivative tools (``sensitivity``,
    ``ensemble_gradient``): a fixed time step, valid ``Params`` (default ``case.params``) and
    ``wrt`` one or more ``Params`` field names — a ValueError naming the bad value otherwise."""
    if case.config.adaptive:
        raise ValueError(f"{caller} needs time_step='fixed' (an adaptive run is forward-only): "
                         "dataclasses.replace(case.config, time_step='fixed')")
    params = case.params if params is None else params
    validate_params(params, case.config)
    wrt = (wrt,) if isinstance(wrt, str) else tuple(wrt)
    if not wrt:
        raise ValueError(f"wrt is empty: give Params fields, e.g. {example}")
    for n in wrt:
        check_name(params, n, "wrt ")
    return params, wrt
