"""A scene's plan: what a builder knows after checking its arguments and before sampling
anything (its size), and the step that samples and assembles the case.

Each builder is written as its planning function, ``plan_fn(**arguments) -> Plan``, and
``scene_builder`` turns that into the builder users call: ``dambreak(dx=0.02)`` plans and
builds (refusing beyond the memory available unless ``force``), ``dambreak.plan(dx=0.02)``
only plans — what ``registry.estimate`` returns (``Plan.size``) costs no sampling.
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
    """

    size: dict
    make: Callable[[], Case]

    def build(self, force: bool = False) -> Case:
        """The case; ValueError (naming the particles and GiB) when ``size`` exceeds the
        memory available, unless ``force``."""
        check_memory(self.size, force)
        return self.make()


def scene_builder(plan_fn):
    """The builder of planning function ``plan_fn``: same arguments plus ``force``, returns
    ``plan_fn(...).build(force)``; ``builder.plan`` is ``plan_fn``. Its signature (what
    ``registry.builder_arguments`` and ``help`` read) is ``plan_fn``'s with ``force``."""
    @functools.wraps(plan_fn)
    def build(*args, force: bool = False, **kwargs) -> Case:
        return plan_fn(*args, **kwargs).build(force=force)

    sig = inspect.signature(plan_fn)
    params = list(sig.parameters.values())
    at = next((i for i, p in enumerate(params) if p.kind is p.VAR_KEYWORD), len(params))
    force = inspect.Parameter("force", inspect.Parameter.KEYWORD_ONLY, default=False,
                              annotation="bool")
    build.__signature__ = sig.replace(parameters=params[:at] + [force] + params[at:],
                                      return_annotation="Case")
    build.plan = plan_fn
    return build
