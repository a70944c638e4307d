"""A scene's plan: what a builder knows after checking its arguments and before sampling
anything (its size), and the step that samples and assembles the case.

Each builder is written as its planning function, ``plan_fn(**arguments) -> Plan``, and
``scene_builder`` turns that into the builder users call: ``dambreak(dx=0.02)`` plans and
builds (refusing beyond the memory available unless ``force``), ``dambreak.plan(dx=0.02)``
only plans — what ``registry.estimate`` returns (``Plan.size``) costs no sampling.

The planning functions carry no return annotation: the documentation (read from the
source) shows them as the builders they become, which return a ``Case``.
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
from typing import Callable

from .case import Case
from .sizing import check_memory

__all__ = ["Plan", "scene_builder"]


@dataclasses.dataclass(frozen=True)
class Plan:
    """A scene checked and sized, not yet sampled.

    Attributes:
        size: ``sizing.scene_size``'s dict (n_fluid, n_boundary, n_wheel, n_total, bytes,
            available_bytes, dim, dx).
        make: samples the particles and assembles the case, no arguments → ``Case``.
        force: build even when ``size`` exceeds the memory available.
    """

    size: dict
    make: Callable[[], Case]
    force: bool = False

    def build(self) -> Case:
        """The case; ValueError (naming the particles and GiB) when ``size`` exceeds the
        memory available, unless ``force``."""
        check_memory(self.size, self.force)
        return self.make()


def scene_builder(plan_fn):
    """The builder of planning function ``plan_fn``: same arguments, returns
    ``plan_fn(...).build()``, a ``Case``; ``builder.plan`` is ``plan_fn``."""
    @functools.wraps(plan_fn)
    def build(*args, **kwargs) -> Case:
        return plan_fn(*args, **kwargs).build()

    # help() and inspect: plan_fn's arguments, returning a Case
    build.__signature__ = inspect.signature(plan_fn).replace(return_annotation="Case")
    build.plan = plan_fn
    return build
