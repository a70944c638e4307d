"""Checkpoint schemes: how a rollout trades reverse-mode memory for recomputation.

A scheme is a value (a frozen dataclass, hashed by its fields, so a jitted rollout is cached
per scheme): ``NoCheckpoint()``, ``StepCheckpoint()``, ``NestedCheckpoint(segment=None)`` or
``AutoCheckpoint()``. ``checkpoint_scheme`` maps the older spellings onto them (False, True,
'step', 'nested'). For n steps of a state of size S (the particles' x, v, ρ, p and the list):

============================ ======================== ==================================
scheme                       reverse-mode memory      forward passes in ``jax.grad``
============================ ======================== ==================================
``NoCheckpoint()``           every intermediate of    1 (fastest; for runs you do not
                             every step (≫ n·S)       differentiate)
``StepCheckpoint()``         n·S (one state per step) 2 (each step's physics recomputed)
``NestedCheckpoint()``       ~2·√n·S (segments of     3 (each segment also recomputed)
                             ~√n steps)
``AutoCheckpoint()``         per step below           as the scheme it picks
                             ``NESTED_MIN_STEPS``
                             steps, nested from there
============================ ======================== ==================================

Forward values are the same under every scheme, bit for bit; so are the derivatives up to
rounding. Layer: core (``core.step.make_step`` takes one too), so both ``core`` and ``run``
can read it.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["AutoCheckpoint", "CheckpointScheme", "NESTED_MIN_STEPS", "NestedCheckpoint",
           "NoCheckpoint", "StepCheckpoint", "checkpoint_scheme"]

#: From this many steps on, ``AutoCheckpoint()`` (``checkpoint=True``) nests the checkpoints.
NESTED_MIN_STEPS = 256


class CheckpointScheme:
    """A checkpoint scheme (base class): see the module's table."""

    #: whether each step's physics is a ``jax.checkpoint`` (recomputed in reverse mode)
    rematerialises_step = True

    def for_steps(self, n_steps: int) -> CheckpointScheme:
        """The scheme a run of ``n_steps`` uses (``AutoCheckpoint`` picks one; a
        ``NestedCheckpoint`` gets its segment length): what the jitted scan is built for."""
        return self


@dataclasses.dataclass(frozen=True)
class NoCheckpoint(CheckpointScheme):
    """Store every intermediate: the fastest forward run and the most reverse-mode memory
    (every array of every step's physics). For runs you do not differentiate (was False)."""

    rematerialises_step = False


@dataclasses.dataclass(frozen=True)
class StepCheckpoint(CheckpointScheme):
    """Rematerialise each step: reverse mode keeps one state + neighbour list per step
    (memory ∝ n) and recomputes each step's physics once more (was 'step'). The neighbour
    update is not recomputed: integer data the backward pass only reads."""


@dataclasses.dataclass(frozen=True)
class NestedCheckpoint(CheckpointScheme):
    """Rematerialise each step and segments of ``segment`` steps (default None: ~√n):
    reverse mode keeps the states at segment starts plus one segment's steps (memory
    ∝ n/segment + segment, ~2√n at the default) for one more forward pass (was 'nested').
    With a ``gradient_horizon`` the horizon's blocks of K steps are the segments."""

    segment: int | None = None

    def __post_init__(self):
        s = self.segment
        if s is not None and (isinstance(s, bool) or not isinstance(s, (int, np.integer))
                              or s < 1):
            raise ValueError(f"NestedCheckpoint(segment={s!r}): a segment is a whole number "
                             "of steps >= 1, or None for ~√n")

    def for_steps(self, n_steps: int) -> NestedCheckpoint:
        n = int(n_steps)
        inner = max(1, math.isqrt(n)) if self.segment is None else min(int(self.segment), n)
        return NestedCheckpoint(inner)


@dataclasses.dataclass(frozen=True)
class AutoCheckpoint(CheckpointScheme):
    """``StepCheckpoint()`` below ``NESTED_MIN_STEPS`` steps, ``NestedCheckpoint()`` from
    there on, so reverse-mode memory grows as √n for long runs and short ones skip the
    extra forward pass (was True: the default of ``rollout`` and ``fit``)."""

    def for_steps(self, n_steps: int) -> CheckpointScheme:
        if int(n_steps) >= NESTED_MIN_STEPS:
            return NestedCheckpoint().for_steps(n_steps)
        return StepCheckpoint()


_OLD = {False: NoCheckpoint(), True: AutoCheckpoint()}
_NAMED = {"step": StepCheckpoint(), "nested": NestedCheckpoint()}


def checkpoint_scheme(value) -> CheckpointScheme:
    """``value`` as a scheme: a ``CheckpointScheme`` as is, or one of the older spellings
    False (``NoCheckpoint()``), True (``AutoCheckpoint()``), 'step' (``StepCheckpoint()``),
    'nested' (``NestedCheckpoint()``). ValueError naming ``value`` for anything else."""
    if isinstance(value, CheckpointScheme):
        return value
    if isinstance(value, (bool, np.bool_)):
        return _OLD[bool(value)]
    if isinstance(value, str) and value in _NAMED:
        return _NAMED[value]
    raise ValueError(f"checkpoint={value!r}: use AutoCheckpoint() (or True), NoCheckpoint() "
                     "(False), StepCheckpoint() ('step') or NestedCheckpoint(segment=None) "
                     "('nested')")
