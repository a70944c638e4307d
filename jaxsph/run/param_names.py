"""Names of the differentiable parameters the derivative tools take (``fit``,
``fit_reference``, ``sensitivity``, ``ensemble_gradient``): a scalar ``Params`` field by
its name ('viscosity'), or one element of a vector field by index ('body_density[0]',
the first free body's density; 'gravity[1]'). Each names one scalar."""
from __future__ import annotations

import dataclasses
import re

import jax.numpy as jnp
import numpy as np

__all__ = ["param_value", "parse_name", "with_params"]

_INDEXED = re.compile(r"^([A-Za-z_]\w*)\[(\d+)\]$")


def parse_name(name: str):
    """('field', index or None) of a parameter name ('viscosity' → ('viscosity', None),
    'body_density[1]' → ('body_density', 1))."""
    m = _INDEXED.match(str(name))
    return (m.group(1), int(m.group(2))) if m else (str(name), None)


def param_value(params, name: str):
    """The scalar that ``name`` names in ``params``."""
    field, k = parse_name(name)
    value = getattr(params, field)
    return value if k is None else value[..., k]


def with_params(params, values: dict):
    """``params`` with each named scalar of ``values`` (name → value) set; a value may carry
    leading batch axes (an ensemble's members along them)."""
    whole, parts = {}, {}
    for name, value in values.items():
        field, k = parse_name(name)
        if k is None:
            whole[field] = value
        else:
            parts.setdefault(field, []).append((k, value))
    for field, items in parts.items():
        current = jnp.asarray(whole.get(field, getattr(params, field)))
        for k, value in items:
            value = jnp.asarray(value, current.dtype)
            if value.ndim >= current.ndim:  # batched: broadcast the rest of the vector
                current = jnp.broadcast_to(current, value.shape + current.shape[-1:])
            current = current.at[..., k].set(value)
        whole[field] = current
    return dataclasses.replace(params, **whole)


def check_name(params, name: str, what: str = "") -> str:
    """``name`` if it names a scalar of ``params``, else a ValueError saying what to give."""
    fields = {f.name for f in dataclasses.fields(params)}
    field, k = parse_name(name)
    if field not in fields:
        raise ValueError(f"{what}{name!r} is not a Params field: choose from {sorted(fields)}")
    value = getattr(params, field)
    if value is None:
        raise ValueError(f"{what}{name!r} is not set in this case (None): "
                         + ("it has no free bodies" if field == "body_density" else
                            "give it a value first"))
    shape = np.shape(value)
    if k is None and shape != ():
        raise ValueError(f"{what}{name!r} is a vector (shape {shape}): name one element, "
                         f"e.g. '{field}[0]'")
    if k is not None and (len(shape) != 1 or not 0 <= k < shape[0]):
        raise ValueError(f"{what}{name!r}: {field} has shape {shape}, so the index must be "
                         f"0 … {shape[0] - 1 if len(shape) == 1 else '?'}")
    return name
