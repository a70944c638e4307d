"""Frozen dataclasses registered as JAX pytrees.

Fields declared with ``static_field()`` become pytree metadata (hashed, not traced);
every other field is a traced leaf.
"""
from __future__ import annotations

import dataclasses

import jax


def static_field(**kwargs):
    """A dataclass field that is static metadata of the pytree (not traced)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def pytree_dataclass(cls):
    """Make ``cls`` a frozen dataclass and register it as a pytree."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    data, meta = [], []
    for f in dataclasses.fields(cls):
        (meta if f.metadata.get("static", False) else data).append(f.name)
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def replace(obj, **changes):
    """``dataclasses.replace`` re-exported so callers need one import."""
    return dataclasses.replace(obj, **changes)
