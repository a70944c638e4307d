"""Run-level helpers for wheel designs (``scenes.wheel_design``): what needs rollouts."""
from __future__ import annotations

import dataclasses

from ..scenes.case import Case
from ..scenes.wheel_design import wheel_design
from .rollout import NoCheckpoint, rollout


def design_neighbours(case: Case, designs, n_steps: int):
    """A neighbour list that holds every design of ``designs`` for ``n_steps`` steps from
    ``case.state``: the case's list, grown by an eager rollout of each design in turn.

    Under ``jax.grad`` a rollout cannot grow its list (the positions are traced), and a
    shorter paddle packs its samples closer, so more pairs; pass the result as
    ``neighbours`` (``dataclasses.replace(case, neighbours=...)``) before differentiating.
    One list for all designs also keeps one compiled rollout. ``designs``: dicts of
    ``wheel_design`` keywords, e.g. the ends of a sweep.
    """
    nbrs = case.neighbours
    for design in designs:
        c = wheel_design(dataclasses.replace(case, neighbours=nbrs), **design)
        _, _, nbrs = rollout(c, n_steps=n_steps, checkpoint=NoCheckpoint(),
                             return_neighbours=True)
    return nbrs
