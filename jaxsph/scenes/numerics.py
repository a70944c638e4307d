"""Scenario numerics: the settings every builder shares, in one frozen ``Numerics``.

A scenario builder (``dambreak``, ``waterwheel`` …) takes the geometry and physics of its
scene plus these settings, either as a ``Numerics`` (``numerics=Numerics(dt=1e-4)``) or as
keyword arguments of the same names (``dambreak(dt=1e-4, solver="basic")``). The same fields
are the ``[numerics]`` table of a scene file and the ``jaxsph run`` flags of that name
(``--dt``, ``--solver`` …): the field metadata below is their help text.

``Numerics.resolve`` fills in what was left as None: a stiffness from the pressure gain
(iterative SESPH) or from a sound speed (basic solver), and the largest stable dt.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp

from ..core.config import CFL_FACTOR, Config, max_stable_dt, stiffness_for_gain
from ..core.solvers import BasicSESPH, get_solver

#: Pressure gain (see ``config.pressure_gain``) used to pick a default stiffness for the
#: iterative solver from dt: each iteration removes about this fraction of the error.
DEFAULT_GAIN = 0.5
#: Default sound speed of the basic solver as a multiple of the expected flow speed
#: (weakly compressible rule of thumb: density error ~ (v/c)² ≈ 1 %).
BASIC_MACH_FACTOR = 10.0
#: dtype names a scene file or the command line may give.
DTYPES = {"float32": jnp.float32, "float64": jnp.float64}


def _setting(default, help: str, kind: str, *, choices: tuple = (), check: str | None = None):
    """A ``Numerics`` field whose metadata describes it for scene files and the CLI.

    ``kind``: 'float', 'int', 'str' or 'bool' (the type a scene file must give); ``check``:
    'positive' or 'nonnegative' for numbers; ``choices``: the allowed strings.
    """
    return dataclasses.field(default=default, metadata={
        "help": help, "kind": kind, "choices": tuple(choices), "check": check})


@dataclasses.dataclass(frozen=True)
class Numerics:
    """Time stepping, solver, kernel and neighbour-search settings of a scenario.

    None means "choose for me" (see ``resolve``). Units are SI. Every field is also a
    builder keyword argument, a ``[numerics]`` key of a scene file and a ``jaxsph run`` flag.
    """

    dt: float | None = _setting(
        None, "time step, s (default: the largest stable one, from CFL and sound speed)",
        "float", check="positive")
    stiffness: float | None = _setting(
        None, "state-equation stiffness k in p = k(ρ/ρ0 − 1), Pa — a differentiable Params "
        "field (default from dt: pressure gain 0.5 per iteration for sesph, a sound speed 10× "
        "the expected flow speed for basic)", "float", check="nonnegative")
    solver: Any = _setting(
        "sesph", "pressure solver: sesph (iterative SESPH) or basic (one state-equation "
        "pass); in Python also a Solver instance", "str", choices=("sesph", "basic"))
    iterations: int = _setting(
        10, "sesph: fixed number of pressure iterations (fixed, so reverse-mode AD works)",
        "int", check="positive")
    tolerance: float | None = _setting(
        None, "sesph: stop iterating once the mean density error is below this (a "
        "while_loop: forward-only, no reverse-mode AD)", "float", check="positive")
    kernel: Any = _setting("cubic", "SPH kernel: cubic (spline) or wendland (C2)", "str",
                           choices=("cubic", "wendland"))
    support_radius: float | None = _setting(
        None, "kernel support H, m (default 2·dx for cubic, 3·dx for wendland)", "float",
        check="positive")
    chunk_length: int = _setting(50, "steps per jitted chunk (frames go between chunks)",
                                 "int", check="positive")
    boundary_pressure: str = _setting(
        "akinci", "pressure at the boundary: akinci (energy-consistent, Akinci et al. 2012) "
        "or mirror (p_b = p_i, the course project's rule)", "str", choices=("akinci", "mirror"))
    skin: float | None = _setting(
        None, "neighbour-list skin, m (default dx/2): rebuilt once a particle moved skin/2",
        "float", check="nonnegative")
    capacity_multiplier: float = _setting(
        1.25, "neighbour-list headroom over the initial pair count (≥ 1)", "float",
        check="positive")
    neighbour_backend: str = _setting(
        "auto", "neighbour search: auto, kdtree (host, fastest on CPUs) or jax-md (device, "
        "for GPUs)", "str")
    v_ref: float | None = _setting(
        None, "the largest flow speed expected, m/s, for the CFL check and the default dt "
        "(default: the scene's estimate, e.g. the dam-break front speed 2√(g·height))",
        "float", check="positive")
    check_dt: bool = _setting(
        True, "reject a dt above the CFL / sound-speed limit (false: you own stability)", "bool")
    dtype: Any = _setting(
        None, "float dtype of the state: float32 or float64 (default JAX's default float; "
        "float64 needs x64 enabled, which the command line does for you)", "str",
        choices=tuple(DTYPES))

    @classmethod
    def names(cls) -> tuple:
        """The field names, i.e. the builder keyword arguments this class collects."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def collect(cls, numerics: "Numerics | None" = None, overrides: dict | None = None, *,
                caller: str = "the builder") -> "Numerics":
        """``numerics`` (default: all defaults) with the keyword arguments ``overrides`` on top.

        Raises TypeError for a keyword that is not a field, listing the fields, as Python does
        for an unexpected keyword argument.
        """
        overrides = dict(overrides or {})
        unknown = sorted(set(overrides) - set(cls.names()))
        if unknown:
            raise TypeError(f"{caller} got unexpected keyword argument(s) "
                            f"{', '.join(map(repr, unknown))}; its numerics settings are "
                            f"{', '.join(cls.names())}")
        base = cls() if numerics is None else numerics
        if not isinstance(base, cls):
            raise TypeError(f"numerics={numerics!r} must be a jaxsph Numerics")
        return dataclasses.replace(base, **overrides) if overrides else base

    @classmethod
    def from_config(cls, config: Config, stiffness: float | None = None, **overrides) -> "Numerics":
        """The settings that reproduce ``config`` (and ``stiffness``, Pa) exactly, e.g. for
        re-creating a stored run (``rebuild_case``)."""
        values = dict(dt=config.dt, stiffness=None if stiffness is None else float(stiffness),
                      solver=config.solver, kernel=config.kernel.name,
                      support_radius=config.support_radius, chunk_length=config.chunk_length,
                      boundary_pressure=config.boundary_pressure, skin=config.skin,
                      capacity_multiplier=config.capacity_multiplier,
                      neighbour_backend=config.neighbour_backend)
        return cls(**{**values, **overrides})

    @property
    def state_dtype(self):
        """The JAX dtype for the state (None: JAX's default float)."""
        if self.dtype is None or not isinstance(self.dtype, str):
            return self.dtype
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype={self.dtype!r}: choose one of {list(DTYPES)}")
        return DTYPES[self.dtype]

    def speed(self, estimate: float) -> float:
        """The expected peak flow speed, m/s: ``v_ref`` if given, else the scene's ``estimate``."""
        return float(estimate) if self.v_ref is None else float(self.v_ref)

    def resolve(self, dim: int, dx: float, v_ref: float, rest_density: float,
                wheel_motion: str = "free") -> tuple[Config, float]:
        """A consistent ``(Config, stiffness)`` for spacing ``dx`` (m) and expected speed
        ``v_ref`` (m/s): whatever was left as None is filled in.

        Stiffness (Pa): basic solver ρ0·(10·v_ref)² (sound speed 10× the flow); iterative
        SESPH the k whose pressure gain (``config.pressure_gain``) is 0.5 at this dt (the
        CFL dt when dt is None). dt (s): the largest allowed by the CFL limit at v_ref and
        the sound-speed limit of that stiffness (``config.max_stable_dt``).
        """
        solver = self.solver
        if isinstance(solver, str):
            solver = solver.lower()
            options = {} if solver == "basic" else {"iterations": self.iterations,
                                                    "tolerance": self.tolerance}
            solver_obj = get_solver(solver, **options)
        else:
            solver_obj = get_solver(solver)
        base = dict(dim=dim, dx=dx, support_radius=self.support_radius, kernel=self.kernel,
                    solver=solver_obj, chunk_length=self.chunk_length,
                    boundary_pressure=self.boundary_pressure, skin=self.skin,
                    capacity_multiplier=self.capacity_multiplier, wheel_motion=wheel_motion,
                    neighbour_backend=self.neighbour_backend)
        cfl_dt = CFL_FACTOR * dx / v_ref
        stiffness, dt = self.stiffness, self.dt
        if stiffness is None:
            if isinstance(solver_obj, BasicSESPH):
                stiffness = rest_density * (BASIC_MACH_FACTOR * v_ref) ** 2
            else:
                # `or`: a dt of 0 is reported by the Config below, not here
                probe = Config(dt=dt or cfl_dt, **base)
                stiffness = stiffness_for_gain(probe, rest_density, DEFAULT_GAIN)
        if dt is None:
            probe = Config(dt=cfl_dt, **base)
            dt = max_stable_dt(probe, float(stiffness), rest_density, v_ref)
        return Config(dt=dt, **base), float(stiffness)
