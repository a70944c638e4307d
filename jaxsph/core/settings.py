"""The numerical settings of a run, each declared once: one field, one check, one help text.

``SchemeSettings`` holds the settings a user chooses and the simulation then runs with
(kernel, solver, time stepping, boundary rules, neighbour search …). Two classes extend it:

* ``core.config.Config`` — the resolved, static configuration of one case (adds the
  dimension, spacing, probes, periodic axes and the wheel's motion; resolves names to
  objects and "choose for me" Nones to values);
* ``scenes.numerics.Numerics`` — what a scenario builder, a scene file's ``[numerics]``
  table and the ``jaxsph run`` flags take (adds what is resolved into a Config or the
  parameters: stiffness, iterations, tolerance, the expected speed, the dtype …).

Each field's metadata carries its help text (scene files, the CLI, the docs), the kind a
scene file must give, its choices, and ``validate``: the one function that checks a given
value and returns it normalised (strings of a choice lower-cased, numbers as floats). Both
classes run it for every field at construction (``normalise_fields``), so a setting is
checked by the same rule wherever it is given.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

from . import adjoint as adjoint_
from .kernels import Kernel, get_kernel
from .physics import (BOUNDARY_PRESSURE, DEFAULT_CLAMP_WIDTH, PRESSURE_CLAMPS,
                      VISCOSITY_CORRECTIONS, WALL_VISCOSITY)
from .solvers import Solver, get_solver

#: Largest value of a 32-bit signed integer: step counters and loop bounds are int32.
INT32_MAX = 2**31 - 1
#: Upper bounds of the integer settings (far above any sensible value, well inside int32).
MAX_ITERATIONS = 100_000
MAX_CHUNK_LENGTH = 1_000_000
#: The neighbour-list skin may be at most this many dx, the capacity multiplier at most this.
MAX_SKIN_FACTOR = 10.0
MAX_CAPACITY_MULTIPLIER = 100.0
#: 'fixed': every step is ``Config.dt`` (differentiable; time = step·dt). 'adaptive': each
#: step takes the largest dt the CFL, viscous and sound-speed limits allow at the current
#: state, at most ``Config.dt`` (forward-only; see ``config.adaptive_dt``).
TIME_STEPS = ("fixed", "adaptive")
#: Upper bound of the shifting coefficient: on its own the shift δx = −A·H²·∇C relaxes a
#: lattice perturbation of mode k by a factor |1 − A·λ_k| per step, with λ up to 16 (cubic)
#: and 10.7 (Wendland) on the square lattice at the default supports: past A ≈ 0.12–0.19 the
#: shortest modes grow. With iterative SESPH, which relaxes the density too, less is
#: stable (see ``scenes.vortex.DEFAULT_SHIFTING``).
MAX_SHIFTING = 0.2
#: Upper bound of ``transport_velocity`` (p_b/k). The background pressure moves a particle
#: by Δt²·a_b = −2Δt²(p_b/ρ0)∇C per step (C the colour of ``core.shifting``): a shift with
#: A·H² = 2Δt²·p_b/ρ0 = 2·(p_b/k)·(cΔt)², which grows with the pressure gain. At iterative
#: SESPH's default gain 0.5 (cubic, H = 2dx) p_b = k is A ≈ 0.48, past the shift's own
#: stability limit (~0.12): measured on the Taylor–Green vortex (50 × 50), cubic SESPH runs
#: up to p_b ≈ 0.3k (energy gained from 0.2k on), Wendland SESPH to 0.12k (blows up at
#: 0.15k), the basic solver (gain 1) gains energy from 0.12k on. 1 bounds the setting, not
#: stability; see ``core.transport.DEFAULT_TRANSPORT_VELOCITY`` for the measured choice.
MAX_TRANSPORT_VELOCITY = 1.0


# ------------------------------------------------------------------- checks of one value
def finite_float(name, value, what) -> float:
    """``float(value)`` if it is a finite number, else ValueError naming it and ``what``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v):
        raise ValueError(f"{name}={value!r} must be a finite number: {what}")
    return v


def positive_float(name, value, what) -> float:
    """``float(value)`` if it is a finite number > 0, else ValueError naming it and ``what``."""
    try:
        v = float(value)
        ok = math.isfinite(v) and v > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name}={value!r} must be a positive number: {what}")
    return v


def positive_int(name, value, what, upper: int = INT32_MAX) -> int:
    """``int(value)`` if it is a whole number in [1, upper], else ValueError naming it."""
    ok = False
    if not isinstance(value, (bool, str)):
        try:
            v = int(value)
            ok = v == value and 1 <= v <= upper
        except (TypeError, ValueError, OverflowError):
            ok = False
    if not ok:
        raise ValueError(f"{name}={value!r} must be a whole number from 1 to {upper}: {what}")
    return v


def off_or_up_to(name: str, value, upper: float, what: str) -> float:
    """``value`` as a float; ValueError naming ``name``, its range 0 (off, the default) …
    ``upper`` and ``what`` it is, unless it is a number in that range (bools refused)."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        f = math.nan
    if isinstance(value, bool) or not 0.0 <= f <= upper:
        raise ValueError(f"{name}={value!r} must be a number from 0 (off, the default) to "
                         f"{upper:g}: {what}")
    return f


def shifting_coefficient(value) -> float:
    """The particle-shifting coefficient as a float; ValueError unless 0 ≤ value ≤ MAX_SHIFTING."""
    return off_or_up_to("shifting", value, MAX_SHIFTING, "the coefficient A of the shift "
                        "−A·H²·∇C per step (e.g. 0.03 for a Taylor–Green vortex)")


def transport_velocity_factor(value) -> float:
    """p_b/k of the transport velocity as a float; ValueError unless it is a number from 0
    to MAX_TRANSPORT_VELOCITY."""
    return off_or_up_to("transport_velocity", value, MAX_TRANSPORT_VELOCITY,
                        "the background pressure of the transport-velocity formulation as a "
                        "multiple of the stiffness, p_b = value·k (e.g. 0.1 for a Taylor–Green "
                        "vortex)")


def capacity_multiplier(value) -> float:
    """The neighbour-list headroom factor as a float; ValueError unless 1 ≤ value ≤ 100."""
    try:
        cap = float(value)
    except (TypeError, ValueError):
        cap = math.nan
    if not 1.0 <= cap <= MAX_CAPACITY_MULTIPLIER:
        raise ValueError(f"capacity_multiplier={value!r} must be a number "
                         f"from 1 to {MAX_CAPACITY_MULTIPLIER:g} (default 1.25)")
    return cap


def skin_distance(value, dx: float | None = None) -> float:
    """The neighbour-list skin (m) as a float: a distance ≥ 0, and at most MAX_SKIN_FACTOR·dx
    when the spacing ``dx`` is known (a Config; a Numerics does not know it yet)."""
    try:
        skin = float(value)
    except (TypeError, ValueError):
        skin = math.nan
    upper = math.inf if dx is None else MAX_SKIN_FACTOR * dx
    if not 0 <= skin <= upper:
        within = (f"from 0 to {MAX_SKIN_FACTOR:g}·dx = {upper:g} m" if dx is not None
                  else ">= 0 (m)")
        raise ValueError(f"skin={value!r} must be a distance {within} (default dx/2)")
    return skin


def clamp_width(value) -> float:
    """The smooth clamp's width ε as a float; ValueError unless it is a density-error
    fraction in (0, 1)."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value < 1
    if not ok:
        raise ValueError(f"pressure_clamp_width={value!r} must be a density-error fraction in "
                         f"(0, 1), e.g. {DEFAULT_CLAMP_WIDTH:g}")
    return float(value)


# ------------------------------------------------------------------ the fields' validators
def _choice(choices, hint: str = ""):
    """Validator of a string setting: one of ``choices``, compared without case (scene files
    and flags are case-blind)."""
    def validate(name, value, _owner):
        v = value.lower() if isinstance(value, str) else value
        if not isinstance(v, str) or v not in choices:
            raise ValueError(f"{name}={value!r}: choose one of {list(choices)}{hint}")
        return v
    return validate


def _optional(check):
    """Validator passing None (\"choose for me\") and checking anything else with ``check``."""
    return lambda name, value, owner: None if value is None else check(name, value, owner)


def _kernel(name, value, _owner):
    # a name stays a name (a Numerics keeps it for scene files); get_kernel names a bad one
    if isinstance(value, str):
        get_kernel(value)
        return value.lower()
    if isinstance(value, Kernel):
        return value
    raise ValueError(f"kernel={value!r}: give a kernel name ('cubic', 'wendland') or a Kernel")


def _solver(name, value, _owner):
    # as _kernel; a dict is a stored run's ``Solver.to_dict``
    if isinstance(value, str):
        get_solver(value)
        return value.lower()
    if isinstance(value, (Solver, dict)):
        return get_solver(value)
    raise ValueError(f"solver={value!r}: give a solver name ('sesph', 'iisph', 'basic') or a Solver")


def _backend(name, value, _owner):
    # The backend is the neighbour package's business (core imports nothing above it):
    # names are checked, and 'auto' resolved, when a case builds its neighbour system.
    if not isinstance(value, str) or not value:
        raise ValueError(f"neighbour_backend={value!r} must be a backend name such as 'auto', "
                         "'kdtree' or 'jax-md'")
    return value


def setting(default, help: str, kind: str, *, validate, choices: tuple = (),
            check: str | None = None):
    """A settings field and its metadata: ``help`` (scene files, CLI, docs), ``kind``
    ('float', 'int', 'str' or 'bool': what a scene file must give), ``choices`` (the
    allowed strings), ``check`` ('positive' or 'nonnegative': the scene-file check of a
    number) and ``validate(name, value, owner) -> value``, the one check of the value
    (``owner``: the instance, for a check that depends on another field such as dx)."""
    return dataclasses.field(default=default, metadata={
        "help": help, "kind": kind, "choices": tuple(choices), "check": check,
        "validate": validate})


def normalise_fields(obj, fields) -> None:
    """Run each field's ``validate`` on ``obj`` (a frozen dataclass, in construction) and
    keep the normalised values: the one place a settings class writes its own fields."""
    for f in fields:
        validate = f.metadata.get("validate")
        if validate is None:
            continue
        value = getattr(obj, f.name)
        new = validate(f.name, value, obj)
        if new is not value:
            object.__setattr__(obj, f.name, new)


def replace_fields(obj, **values) -> None:
    """Set resolved values on ``obj`` (a frozen dataclass, in its ``__post_init__``)."""
    for name, value in values.items():
        object.__setattr__(obj, name, value)


def _float(check):
    return lambda name, value, owner: check(value)


@dataclasses.dataclass(frozen=True, kw_only=True)
class SchemeSettings:
    """The settings ``Config`` and ``Numerics`` share (SI units; None: "choose for me").

    Attributes:
        dt: time step, s (a Numerics may leave it None: the largest stable one).
        solver: a ``Solver`` or a name ('sesph' = iterative SESPH, 'basic').
        kernel: a ``Kernel`` or a name ('cubic', 'wendland').
        support_radius: kernel support H, m (default 2·dx for the cubic spline, 3·dx for
            Wendland C2).
        chunk_length: steps per jitted chunk in ``simulate``.
        boundary_pressure: 'mirror' (p_b = p_i, ρ_b = ρ_i: boundary term 2p_i/ρ_i², as in
            the SPH tutorial), 'akinci' (p_i/ρ_i², energy-consistent; Akinci et al. 2012) or
            'adami' ((p_i + p_b)/ρ_i² with each sample's p_b extrapolated from the fluid
            around it plus the head (g − a_b)·(x_b − x_f): Adami, Hu & Adams 2012,
            ``core.wall_pressure``). The same rule applies to the walls and the wheel.
        skin: neighbour-list skin, m (default 0.5·dx); the list is rebuilt only after some
            particle moved more than skin/2.
        capacity_multiplier: neighbour-list headroom over the initial pair count.
        neighbour_backend: builder of the fluid neighbour rows: 'numba' (a compiled,
            multithreaded cell list on the host, called from jit: fastest on CPUs),
            'jax-cells' (a cell list inside XLA: for GPUs), 'kdtree' (scipy's cKDTree on the
            host), 'jax-md' (jax-md's cell list), or 'auto' (resolved when a case builds its
            neighbour system: 'numba' when JAX runs on the CPU, 'kdtree' there without
            numba, else 'jax-cells').
        time_step: 'fixed' (every step is ``dt``: differentiable, time = step·dt) or
            'adaptive' (forward runs: each step's dt from the current state by
            ``config.adaptive_dt``, at most ``dt``; ``jax.grad``/``jax.jvp`` through it raise).
        pressure_clamp: how the state equation keeps p ≥ 0 (``physics.state_equation``):
            'hard' (max(·, 0), the default: the exact SESPH state equation), 'smooth'
            (k·ε·softplus((ρ/ρ0 − 1)/ε): C^∞, so losses of the parameters are smooth
            enough for finite differences and optimisers at small steps) or 'none' (flows
            without a free surface). The step hands it to the pressure problem.
        pressure_clamp_width: ε of the smooth clamp, a density-error fraction (default
            ``physics.DEFAULT_CLAMP_WIDTH`` = 1e-3); ignored by the others.
        shifting: particle-shifting coefficient A ≥ 0 (default 0: off): after each
            position update every fluid particle moves by δx = −A·H²·∇C (C the SPH colour
            field; tangential only at a free surface) and its velocity is corrected to the
            new place (``core.shifting``; Lind et al. 2012). Up to ``MAX_SHIFTING``.
        wall_viscosity: the velocity a wall or wheel sample shows the viscous term:
            'adami' (default: the no-slip ghost velocity 2v_b − ṽ_b of Adami, Hu & Adams
            2012, ṽ_b the Shepard mean of the fluid around the sample) or 'sample' (the
            sample's own velocity: a wall that drags too little — plane Poiseuille reads
            0.4–0.6 ν at H = 2dx; ``physics.adami_wall_velocity``).
        viscosity_correction: 'none' (default: the tutorial operator alone, whose response
            on an ordered lattice depends on the shear's direction: 0.68–1.38 κ on a square
            lattice, cubic spline, H = 2dx) or 'isotropic' (pair weights that remove that
            dependence, ``core.isotropy``): for flows whose particles stay ordered (the
            rings of a Taylor–Couette cylinder); in a disordered flow it adds dissipation.
        transport_velocity: the background pressure p_b of the transport-velocity
            formulation as a multiple of the stiffness, p_b = value·k (default 0: off;
            ``core.transport``; Adami, Hu & Adams 2013). For flows without a free surface
            only: needs ``pressure_clamp='none'``. Up to ``MAX_TRANSPORT_VELOCITY``.
        adjoint: how reverse mode goes through the pressure loop: 'autodiff' (JAX's own
            transposes, the default) or 'custom' (gathers, ``core.adjoint``: first
            derivatives only; measured within ±7 % of 'autodiff', experiments/adjoint_speed.py).
            The values are the same.
    """

    dt: float | None = setting(
        None, "time step, s (default: the largest stable one, from CFL and sound speed)",
        "float", check="positive",
        validate=_optional(lambda n, v, o: positive_float(n, v, "the time step in seconds")))
    solver: Any = setting(
        "sesph", "pressure solver: sesph (iterative SESPH), iisph (implicit incompressible "
        "SPH, warm-started) or basic (one state-equation pass); in Python also a Solver "
        "instance", "str", choices=("sesph", "iisph", "basic"),
        validate=_solver)
    kernel: Any = setting(
        "cubic", "SPH kernel: cubic (spline) or wendland (C2)", "str",
        choices=("cubic", "wendland"), validate=_kernel)
    support_radius: float | None = setting(
        None, "kernel support H, m (default 2·dx for cubic, 3·dx for wendland)", "float",
        check="positive", validate=_optional(
            lambda n, v, o: positive_float(n, v, "the kernel support H in metres, e.g. 2·dx")))
    chunk_length: int = setting(
        50, "steps per jitted chunk (frames go between chunks)", "int", check="positive",
        validate=lambda n, v, o: positive_int(n, v, "steps per jitted chunk (default 50)",
                                              MAX_CHUNK_LENGTH))
    boundary_pressure: str = setting(
        "akinci", "pressure at the boundary: akinci (energy-consistent, Akinci et al. 2012), "
        "mirror (p_b = p_i, the course project's rule) or adami (p_b extrapolated from the "
        "fluid with the hydrostatic head, Adami, Hu & Adams 2012)", "str",
        choices=tuple(BOUNDARY_PRESSURE), validate=_choice(tuple(BOUNDARY_PRESSURE)))
    skin: float | None = setting(
        None, "neighbour-list skin, m (default dx/2): rebuilt once a particle moved skin/2",
        "float", check="nonnegative",
        validate=_optional(lambda n, v, o: skin_distance(v, getattr(o, "dx", None))))
    capacity_multiplier: float = setting(
        1.25, "neighbour-list headroom over the initial pair count (≥ 1)", "float",
        check="positive", validate=_float(capacity_multiplier))
    neighbour_backend: str = setting(
        "auto", "neighbour search: auto (numba on CPUs, jax-cells on GPUs), numba (compiled "
        "cell list on the host, fastest on CPUs), jax-cells (cell list inside XLA, for "
        "GPUs), kdtree (scipy on the host) or jax-md", "str", validate=_backend)
    time_step: str = setting(
        "fixed", "fixed (every step is dt: differentiable, the default) or adaptive (forward "
        "runs: each step the largest dt the CFL limit at the current peak speed and the "
        "viscous and sound-speed limits allow, at most dt; recorded per step as the "
        "time_step observable)", "str", choices=TIME_STEPS,
        validate=_choice(TIME_STEPS, " ('adaptive' is for forward runs; 'fixed' to "
                                     "differentiate)"))
    pressure_clamp: str = setting(
        "hard", "how the state equation keeps p >= 0: hard (max(p, 0), exact; the default) "
        "or smooth (k·ε·softplus((ρ/ρ0 − 1)/ε), C^∞: smoother losses for gradients and "
        "finite differences, a slightly different flow) or none (p = k(ρ/ρ0 − 1) may be "
        "negative: periodic and closed flows without a free surface)", "str",
        choices=PRESSURE_CLAMPS,
        validate=_choice(PRESSURE_CLAMPS, " ('hard' = max(p, 0), 'smooth' = a softplus of "
                                          "width pressure_clamp_width, 'none' = no clamp, for "
                                          "flows without a free surface)"))
    pressure_clamp_width: float = setting(
        DEFAULT_CLAMP_WIDTH, "smooth clamp: its width ε as a density-error fraction "
        "(default 0.001)", "float", check="positive", validate=_float(clamp_width))
    shifting: float = setting(
        0.0, "particle shifting coefficient A (0: off, the default): each step moves every "
        "fluid particle by −A·H²·∇C (C the SPH colour; tangential at a free surface) to keep "
        "the particles isotropic — Lind et al. 2012; e.g. 0.03 for a Taylor–Green vortex, "
        "at most 0.2", "float", check="nonnegative", validate=_float(shifting_coefficient))
    wall_viscosity: str = setting(
        "adami", "velocity a wall sample shows the viscous term: adami (no-slip ghost "
        "velocity 2v_b − ṽ_b, Adami et al. 2012; the default) or sample (its own velocity: "
        "the earlier, too weak wall drag)", "str", choices=WALL_VISCOSITY,
        validate=_choice(WALL_VISCOSITY))
    viscosity_correction: str = setting(
        "none", "viscous term: none (the SPH tutorial's operator, whose response on ordered "
        "particles depends on the shear's direction; the default) or isotropic (pair "
        "weights giving the same response in every direction: flows whose particles stay "
        "ordered, e.g. the rings of taylor_couette, its default; in disordered flows it "
        "adds dissipation)", "str", choices=VISCOSITY_CORRECTIONS,
        validate=_choice(VISCOSITY_CORRECTIONS))
    transport_velocity: float = setting(
        0.0, "transport-velocity formulation (Adami, Hu & Adams 2013): its background "
        "pressure as a multiple of the stiffness, p_b = value·k (0: off, the default); the "
        "particles move with v + Δt·a_b, a_b the push of a uniform p_b, which keeps them "
        "isotropic. Flows without a free surface only (needs pressure_clamp = none); e.g. "
        "0.1 for a Taylor–Green vortex, at most 1", "float", check="nonnegative",
        validate=_float(transport_velocity_factor))
    adjoint: str = setting(
        "autodiff", "how reverse mode goes through the pressure loop: autodiff (JAX's own, "
        "the default) or custom (gather transposes of the fluid pair sums, no scatter-adds; "
        "first derivatives only, no reliable speed gain measured); the values are the same", "str",
        choices=adjoint_.ADJOINTS, validate=lambda n, v, o: adjoint_.checked_adjoint(v))

    @classmethod
    def shared_names(cls) -> tuple:
        """The names of the shared settings, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(SchemeSettings))

    def shared_values(self) -> dict:
        """name → value of the shared settings (as this instance holds them)."""
        return {n: getattr(self, n) for n in SchemeSettings.shared_names()}
