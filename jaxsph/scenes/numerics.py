"""Scenario numerics: the settings every builder shares, in one frozen ``Numerics``.

A scenario builder (``dambreak``, ``waterwheel`` …) takes the geometry and physics of its
scene plus these settings, either as a ``Numerics`` (``numerics=Numerics(dt=1e-4)``) or as
keyword arguments of the same names (``dambreak(dt=1e-4, solver="basic")``). The same fields
are the ``[numerics]`` table of a scene file and the ``jaxsph run`` flags of that name
(``--dt``, ``--solver`` …): the field metadata below is their help text.

``Numerics.resolve`` fills in what was left as None: a stiffness from the pressure gain
(iterative SESPH) or from a sound speed (basic solver), and the largest stable dt.

``dtype='float64'`` needs JAX's x64 mode, a process-wide switch the library never flips:
without it JAX would quietly give float32 arrays, so the builders refuse (``require_x64``)
with the line to add, ``X64_LINE``, before building anything.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp

import math

import numpy as np

from ..core.config import (CFL_FACTOR, MAX_CHUNK_LENGTH, MAX_ITERATIONS, TIME_STEPS,
                           capacity_multiplier, check_in_range, check_representable, Config,
                           shifting_coefficient, max_stable_dt, positive_float, positive_int,
                           range_hint, stiffness_for_gain, transport_velocity_factor,
                           viscous_dt)
from ..core.physics import DEFAULT_CLAMP_WIDTH, PRESSURE_CLAMPS
from ..core.solvers import BasicSESPH, check_clamp, get_solver
from ..core.state import Params

#: Pressure gain (see ``config.pressure_gain``) used to pick a default stiffness for the
#: iterative solver from dt: each iteration removes about this fraction of the error.
DEFAULT_GAIN = 0.5
#: Default sound speed of the basic solver as a multiple of the expected flow speed
#: (weakly compressible rule of thumb: density error ~ (v/c)² ≈ 1 %).
BASIC_MACH_FACTOR = 10.0
#: dtype names a scene file or the command line may give.
DTYPES = {"float32": jnp.float32, "float64": jnp.float64}
#: The line that turns JAX's x64 mode on: process-wide, so the program's (script's,
#: notebook's) business, never the library's; the command line runs it for dtype float64.
X64_LINE = 'jax.config.update("jax_enable_x64", True)'


def x64_enabled() -> bool:
    """Whether JAX gives float64 arrays now: x64 on, process-wide (``X64_LINE``,
    JAX_ENABLE_X64=1) or inside a ``jax.enable_x64(True)`` block."""
    import jax

    return np.dtype(jax.dtypes.canonicalize_dtype(np.float64)) == np.float64


def require_x64(dtype, caller: str | None = None, *,
                asked: str = "dtype='float64' was asked for",
                instead: str = "ask for dtype='float32'") -> None:
    """ValueError if ``dtype`` (a name, NumPy or JAX dtype; None: nothing asked) is float64
    while JAX's x64 mode is off: JAX would silently truncate every array to float32 (with
    only a UserWarning each). The message names dtype='float64', that x64 is off, and the
    line that fixes it (``X64_LINE``); ``caller`` (e.g. 'waterwheel()') leads it, ``asked``
    says where the float64 comes from (e.g. "run.h5 holds a dtype='float64' run"),
    ``instead`` the other way out."""
    if dtype is None:
        return
    try:
        wanted = np.dtype(DTYPES.get(dtype, dtype) if isinstance(dtype, str) else dtype)
    except TypeError:
        return  # not a dtype: named by the dtype checks
    if wanted != np.float64 or x64_enabled():
        return
    raise ValueError(
        f"{caller + ': ' if caller else ''}{asked}, but JAX's x64 mode is off, so JAX "
        "would silently build a float32 case. Enable x64 at the top of the "
        "program (script or notebook), before any JAX array is made:\n"
        f"    {X64_LINE}\n"
        "(or set JAX_ENABLE_X64=1 in the environment; the jaxsph command line does this for "
        f"dtype float64), or {instead}")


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
        "akinci", "pressure at the boundary: akinci (energy-consistent, Akinci et al. 2012), "
        "mirror (p_b = p_i, the course project's rule) or adami (p_b extrapolated from the "
        "fluid with the hydrostatic head, Adami, Hu & Adams 2012)", "str",
        choices=("akinci", "mirror", "adami"))
    skin: float | None = _setting(
        None, "neighbour-list skin, m (default dx/2): rebuilt once a particle moved skin/2",
        "float", check="nonnegative")
    capacity_multiplier: float = _setting(
        1.25, "neighbour-list headroom over the initial pair count (≥ 1)", "float",
        check="positive")
    neighbour_backend: str = _setting(
        "auto", "neighbour search: auto (numba on CPUs, jax-cells on GPUs), numba (compiled "
        "cell list on the host, fastest on CPUs), jax-cells (cell list inside XLA, for "
        "GPUs), kdtree (scipy on the host) or jax-md", "str")
    v_ref: float | None = _setting(
        None, "the largest flow speed expected, m/s, for the CFL check and the default dt "
        "(default: the scene's estimate, e.g. the dam-break front speed 2√(g·height))",
        "float", check="positive")
    check_dt: bool = _setting(
        True, "reject a dt above the CFL / sound-speed limit (false: you own stability)", "bool")
    time_step: str = _setting(
        "fixed", "fixed (every step is dt: differentiable, the default) or adaptive (forward "
        "runs: each step the largest dt the CFL limit at the current peak speed and the "
        "viscous and sound-speed limits allow, at most dt; recorded per step as the "
        "time_step observable)", "str", choices=("fixed", "adaptive"))
    pressure_clamp: str = _setting(
        "hard", "how the state equation keeps p >= 0: hard (max(p, 0), exact; the default) "
        "or smooth (k·ε·softplus((ρ/ρ0 − 1)/ε), C^∞: smoother losses for gradients and "
        "finite differences, a slightly different flow) or none (p = k(ρ/ρ0 − 1) may be "
        "negative: periodic and closed flows without a free surface)", "str", choices=PRESSURE_CLAMPS)
    pressure_clamp_width: float = _setting(
        DEFAULT_CLAMP_WIDTH, "smooth clamp: its width ε as a density-error fraction "
        "(default 0.001)", "float", check="positive")
    shifting: float = _setting(
        0.0, "particle shifting coefficient A (0: off, the default): each step moves every "
        "fluid particle by −A·H²·∇C (C the SPH colour; tangential at a free surface) to keep "
        "the particles isotropic — Lind et al. 2012; e.g. 0.03 for a Taylor–Green vortex, "
        "at most 0.2", "float", check="nonnegative")
    wall_viscosity: str = _setting(
        "adami", "velocity a wall sample shows the viscous term: adami (no-slip ghost "
        "velocity 2v_b − ṽ_b, Adami et al. 2012; the default) or sample (its own velocity: "
        "the earlier, too weak wall drag)", "str", choices=("adami", "sample"))
    viscosity_correction: str = _setting(
        "none", "viscous term: none (the SPH tutorial's operator, whose response on ordered "
        "particles depends on the shear's direction; the default) or isotropic (pair "
        "weights giving the same response in every direction: flows whose particles stay "
        "ordered, e.g. the rings of taylor_couette, its default; in disordered flows it "
        "adds dissipation)", "str",
        choices=("isotropic", "none"))
    transport_velocity: float = _setting(
        0.0, "transport-velocity formulation (Adami, Hu & Adams 2013): its background "
        "pressure as a multiple of the stiffness, p_b = value·k (0: off, the default); the "
        "particles move with v + Δt·a_b, a_b the push of a uniform p_b, which keeps them "
        "isotropic. Flows without a free surface only (needs pressure_clamp = none); e.g. "
        "0.1 for a Taylor–Green vortex, at most 1", "float", check="nonnegative")
    adjoint: str | None = _setting(
        None, "how reverse mode goes through the pressure loop: autodiff (JAX's own, the "
        "solvers' default) or custom (gather transposes of the fluid pair sums, a few per cent "
        "faster, first derivatives only); the values are the same", "str",
        choices=("custom", "autodiff"))
    dtype: Any = _setting(
        None, "float dtype of the state: float32 or float64 (default JAX's default float; "
        "float64 needs x64 enabled, which the command line does for you)", "str",
        choices=tuple(DTYPES))

    def __post_init__(self):
        """Each given value checked (a ValueError naming it); None stays "choose for me"."""
        for name, what in (("dt", "the time step in seconds"),
                           ("stiffness", "the state-equation stiffness in Pa, e.g. 1e6"),
                           ("tolerance", "a fraction of the rest density, e.g. 1e-3"),
                           ("support_radius", "the kernel support H in metres, e.g. 2·dx"),
                           ("v_ref", "the largest flow speed expected, m/s")):
            value = getattr(self, name)
            if value is not None:
                positive_float(name, value, what)
        positive_int("iterations", self.iterations, "pressure iterations per step (e.g. 10)",
                     MAX_ITERATIONS)
        positive_int("chunk_length", self.chunk_length, "steps per jitted chunk (default 50)",
                     MAX_CHUNK_LENGTH)
        if self.skin is not None:
            try:
                skin = float(self.skin)
            except (TypeError, ValueError):
                skin = math.nan
            if not (math.isfinite(skin) and skin >= 0):
                raise ValueError(f"skin={self.skin!r} must be a distance >= 0 (m), default dx/2")
        capacity_multiplier(self.capacity_multiplier)
        shifting_coefficient(self.shifting)
        transport_velocity_factor(self.transport_velocity)
        if isinstance(self.time_step, str):  # scene files and flags compare without case
            object.__setattr__(self, "time_step", self.time_step.lower())
        if self.time_step not in TIME_STEPS:
            raise ValueError(f"time_step={self.time_step!r}: choose one of {list(TIME_STEPS)} "
                             "('adaptive' is for forward runs; 'fixed' to differentiate)")
        if isinstance(self.pressure_clamp, str):  # scene files and flags compare without case
            object.__setattr__(self, "pressure_clamp", self.pressure_clamp.lower())
        check_clamp(self.pressure_clamp, self.pressure_clamp_width)
        if isinstance(self.wall_viscosity, str):  # scene files and flags compare without case
            object.__setattr__(self, "wall_viscosity", self.wall_viscosity.lower())
        if self.wall_viscosity not in ("adami", "sample"):
            raise ValueError(f"wall_viscosity={self.wall_viscosity!r}: choose 'adami' or "
                             "'sample'")
        if isinstance(self.viscosity_correction, str):
            object.__setattr__(self, "viscosity_correction", self.viscosity_correction.lower())
        if self.viscosity_correction not in ("isotropic", "none"):
            raise ValueError(f"viscosity_correction={self.viscosity_correction!r}: choose "
                             "'isotropic' or 'none'")
        for name in ("kernel", "solver", "boundary_pressure", "neighbour_backend"):
            value = getattr(self, name)
            if isinstance(value, str) or (name in ("kernel", "solver")
                                          and not isinstance(value, (list, dict, tuple, set))
                                          and value is not None and hasattr(value, "name")):
                continue
            raise ValueError(f"{name}={value!r} must be a name (a string)"
                             + ("" if name in ("boundary_pressure", "neighbour_backend")
                                else f" or a {name.capitalize()} instance"))
        if not isinstance(self.check_dt, (bool, np.bool_)):
            raise ValueError(f"check_dt={self.check_dt!r} must be True or False")
        if self.dtype is not None:
            # raises for a bad name or a non-float dtype; x64 is checked where a case is
            # built (collect, resolve, state_dtype), not here: a Numerics is only settings
            self._requested_dtype()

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
        result = dataclasses.replace(base, **overrides) if overrides else base
        # Every builder starts here: float64 without x64 is refused before anything is built.
        require_x64(result._requested_dtype(), caller)
        return result

    @classmethod
    def from_config(cls, config: Config, stiffness: float | None = None, **overrides) -> "Numerics":
        """The settings that reproduce ``config`` (and ``stiffness``, Pa) exactly, e.g. for
        re-creating a stored run (``rebuild_case``)."""
        values = dict(dt=config.dt, stiffness=None if stiffness is None else float(stiffness),
                      solver=config.solver, kernel=config.kernel.name,
                      support_radius=config.support_radius, chunk_length=config.chunk_length,
                      boundary_pressure=config.boundary_pressure, skin=config.skin,
                      capacity_multiplier=config.capacity_multiplier,
                      neighbour_backend=config.neighbour_backend, time_step=config.time_step,
                      pressure_clamp=config.pressure_clamp,
                      pressure_clamp_width=config.pressure_clamp_width,
                      shifting=config.shifting, wall_viscosity=config.wall_viscosity,
                      viscosity_correction=config.viscosity_correction,
                      transport_velocity=config.transport_velocity)
        return cls(**{**values, **overrides})

    def _requested_dtype(self):
        """The dtype asked for (None: JAX's default float), checked as a float dtype name or
        dtype, whether or not JAX's x64 mode would give it."""
        if self.dtype is None:
            return None
        if isinstance(self.dtype, str):
            if self.dtype not in DTYPES:
                raise ValueError(f"dtype={self.dtype!r}: choose one of {list(DTYPES)}")
            return DTYPES[self.dtype]
        return float_dtype(self.dtype, check_x64=False)

    @property
    def state_dtype(self):
        """The JAX dtype for the state (None: JAX's default float); ValueError for float64
        while JAX's x64 mode is off (``require_x64``)."""
        requested = self._requested_dtype()
        require_x64(requested)
        return requested

    def speed(self, estimate: float) -> float:
        """The expected peak flow speed, m/s: ``v_ref`` if given, else the scene's ``estimate``."""
        return float(estimate) if self.v_ref is None else float(self.v_ref)

    @property
    def effective_dtype(self):
        """The float dtype JAX gives ``dtype`` (float32 unless x64 is enabled, whatever was
        asked for; ``resolve`` and the builders refuse float64 without x64), JAX's default
        float without one."""
        import jax

        requested = self._requested_dtype()
        return np.dtype(jax.dtypes.canonicalize_dtype(
            jnp.result_type(float) if requested is None else requested))

    def setup(self, dim: int, dx: float, v_ref: float, physical: dict, **resolve_kwargs):
        """The builders' one funnel from these numerics to a case's ``(Config, Params, k)``:
        ``resolve`` (its keywords ``wheel_motion``, ``viscosity`` and ``gravity`` (|g|) in
        ``resolve_kwargs``; the rest density from ``physical``), then ``Params.create`` of
        ``physical`` (viscosity, rest_density, gravity, wheel terms …) with the stiffness
        k (Pa, returned as the float ``resolve`` chose) in the state dtype. The case itself
        is ``make_case(…, **numerics.case_options())``."""
        config, k = self.resolve(dim, dx, v_ref, rest_density=physical["rest_density"],
                                 **resolve_kwargs)
        params = Params.create(dim, stiffness=k, dtype=self.state_dtype, **physical)
        return config, params, k

    def case_options(self) -> dict:
        """The ``make_case`` keywords these numerics decide: ``check_dt`` and the state's
        ``dtype``."""
        return {"check_dt": self.check_dt, "dtype": self.state_dtype}

    def resolve(self, dim: int, dx: float, v_ref: float, rest_density: float,
                wheel_motion: str = "free", viscosity: float = 0.0,
                gravity: float = 0.0) -> tuple[Config, float]:
        """A consistent ``(Config, stiffness)`` for spacing ``dx`` (m) and expected speed
        ``v_ref`` (m/s): whatever was left as None is filled in.

        Stiffness (Pa): basic solver ρ0·(10·v_ref)² (sound speed 10× the flow); iterative
        SESPH the k whose pressure gain (``config.pressure_gain``) is 0.5 at this dt (the
        CFL dt when dt is None, or with ``time_step='adaptive'``, whose dt is only a cap: up
        to the sound-speed limit of that k, √2 × the CFL dt, is accepted). dt (s): the largest allowed by the CFL limit at v_ref and
        the sound-speed limit of that stiffness and the viscous limit of ``viscosity``
        (m²/s; ``config.max_stable_dt``). The iterative solver's stiffness is matched to
        the smaller of the CFL and viscous dt.

        Every value must fit the state's dtype (``effective_dtype``; ``gravity`` is |g|,
        m/s²): a given one beyond its range (float32: 3.4e38) is named with the range, and
        a derived stiffness that would not fit is named by the inputs it came from
        (``config.check_representable``), before any of them is cast.
        """
        v_ref = positive_float("v_ref", v_ref, "the largest flow speed expected, m/s")
        requested = self.state_dtype  # float64 without x64: refused, naming the fix
        dtype = self.effective_dtype
        given = [("rest_density", rest_density, "kg/m^dim"), ("viscosity", viscosity, "m²/s"),
                 ("gravity", gravity, "m/s²"), ("v_ref", v_ref, "m/s")]
        if self.stiffness is not None:
            given.append(("stiffness", self.stiffness, "Pa"))
        for name, value, unit in given:
            check_in_range(name, value, dtype, unit, requested)
        check_representable(None, dim, dtype, stiffness=self.stiffness or 0.0,
                            rest_density=rest_density, viscosity=viscosity, gravity=gravity,
                            requested=requested)
        solver = self.solver
        if isinstance(solver, str):
            solver = solver.lower()
            options = {} if solver == "basic" else {"iterations": self.iterations,
                                                    "tolerance": self.tolerance}
            if self.adjoint is not None:
                options["adjoint"] = self.adjoint
            solver_obj = get_solver(solver, **options)
        else:
            solver_obj = get_solver(solver)
            if self.adjoint is not None and self.adjoint != solver_obj.adjoint:
                if "adjoint" not in {f.name for f in dataclasses.fields(solver_obj)}:
                    raise ValueError(f"adjoint={self.adjoint!r}: solver {solver_obj.name!r} has "
                                     "no adjoint field; leave adjoint unset")
                solver_obj = dataclasses.replace(solver_obj, adjoint=self.adjoint)
        base = dict(dim=dim, dx=dx, support_radius=self.support_radius, kernel=self.kernel,
                    solver=solver_obj, chunk_length=self.chunk_length,
                    boundary_pressure=self.boundary_pressure, skin=self.skin,
                    capacity_multiplier=self.capacity_multiplier, wheel_motion=wheel_motion,
                    neighbour_backend=self.neighbour_backend, time_step=self.time_step,
                    pressure_clamp=self.pressure_clamp,
                    pressure_clamp_width=self.pressure_clamp_width, shifting=self.shifting,
                    wall_viscosity=self.wall_viscosity,
                    viscosity_correction=self.viscosity_correction,
                    transport_velocity=self.transport_velocity)
        cfl_dt = CFL_FACTOR * dx / v_ref
        visc_dt = viscous_dt(Config(dt=cfl_dt, **base), viscosity)
        # Both limits of the flow (not of the stiffness still to choose): the stiffness is
        # matched to it, so a viscous dt does not leave the pressure too weak.
        flow_dt = min(cfl_dt, visc_dt)
        stiffness, dt = self.stiffness, self.dt
        if stiffness is None:
            if isinstance(solver_obj, BasicSESPH):
                stiffness = rest_density * (BASIC_MACH_FACTOR * v_ref) ** 2
            else:
                # `or`: a dt of 0 is reported by the Config below, not here. An adaptive
                # run's dt is a cap: its steps are the flow's, so is the stiffness.
                probe = Config(dt=flow_dt if self.time_step == "adaptive" else dt or flow_dt,
                               **base)
                stiffness = stiffness_for_gain(probe, rest_density, DEFAULT_GAIN)
        derived = None
        if self.stiffness is None:
            derived = self._stiffness_source(float(stiffness), solver_obj, rest_density,
                                             v_ref, viscosity, cfl_dt, visc_dt)
            if not float(stiffness) <= float(np.finfo(dtype).max):  # inf or beyond the range
                raise ValueError(
                    f"{derived}, is beyond the range of {dtype.name}, this case's dtype "
                    f"(magnitudes up to {float(np.finfo(dtype).max):.3g}): give stiffness "
                    f"(Pa), or change the inputs named, or {range_hint(dtype, requested)}")
        if dt is None:
            probe = Config(dt=flow_dt, **base)
            dt = max_stable_dt(probe, float(stiffness), rest_density, v_ref, viscosity)
        config = Config(dt=dt, **base)
        check_representable(config, dim, dtype, stiffness=float(stiffness),
                            rest_density=rest_density, viscosity=viscosity, gravity=gravity,
                            stiffness_from=derived, requested=requested)
        return config, float(stiffness)

    def _stiffness_source(self, k, solver, rest_density, v_ref, viscosity, cfl_dt,
                          visc_dt) -> str:
        """Words naming a derived stiffness and the inputs it came from (for messages)."""
        head = f"the stiffness k = {k:.3g} Pa, derived from rest_density={rest_density:g}"
        if isinstance(solver, BasicSESPH):
            return head + f" and v_ref={v_ref:g} m/s (k = ρ0·(10·v_ref)²)"
        if self.time_step != "adaptive" and self.dt is not None:
            return head + f" and dt={self.dt:g} s (k ∝ ρ0·(dx/dt)²)"
        if visc_dt < cfl_dt:
            return head + (f" and the viscous dt of viscosity={viscosity:g} m²/s "
                           "(k ∝ ρ0·(dx/dt)²)")
        return head + f" and the CFL dt of v_ref={v_ref:g} m/s (k ∝ ρ0·v_ref²)"


def float_dtype(dtype, *, check_x64: bool = True):
    """``dtype`` as a NumPy float dtype (float32, float64 …), else ValueError naming it;
    float64 while JAX's x64 mode is off too (``require_x64``) unless ``check_x64`` is False."""
    try:
        d = np.dtype(dtype)
    except TypeError:
        raise ValueError(f"dtype={dtype!r} is not a dtype: use float32 or float64") from None
    if not np.issubdtype(d, np.floating):
        raise ValueError(f"dtype={d.name} must be a floating-point dtype (float32 or float64): "
                         "positions and velocities would be truncated")
    if check_x64:
        require_x64(d)
    return jnp.dtype(d)
