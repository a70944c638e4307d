"""Timing shared by the experiments: a jitted call's wall time, after a warm-up call that
compiles it, over several repeats (the machines are shared and noisy: report medians)."""
from __future__ import annotations

import statistics
import time

import jax


def timed(fn, *args, repeats: int = 5):
    """(median s, fastest s) of ``repeats`` calls of ``fn(*args)`` after one warm-up call,
    each waited for with ``jax.block_until_ready``."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)
