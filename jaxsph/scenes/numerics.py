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
import numpy as np

from ..core.config import (CFL_FACTOR, Config, check_in_range, check_representable,
                           max_stable_dt, range_hint, stiffness_for_gain, viscous_dt)
from ..core.settings import (MAX_ITERATIONS, SchemeSettings, normalise_fields, positive_float,
                             positive_int, setting)
# the builders' defaults, re-exported: the solvers own their default stiffness
from ..core.solvers import BASIC_MACH_FACTOR, DEFAULT_GAIN, get_solver  # noqa: F401
from ..core.state import Params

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


def _own(default, help: str, kind: str, *, choices: tuple = (), check: str | None = None):
    """A field of Numerics alone (checked in ``Numerics.__post_init__``), with the metadata
    of ``core.settings.setting``."""
    return setting(default, help, kind, choices=choices, check=check, validate=None)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Numerics(SchemeSettings):
    """Time stepping, solver, kernel and neighbour-search settings of a scenario.

    None means "choose for me" (see ``resolve``). Units are SI. Every field is also a
    builder keyword argument, a ``[numerics]`` key of a scene file and a ``jaxsph run`` flag.
    The settings a case's ``Config`` holds too (dt, solver, kernel, support_radius, …,
    adjoint) are declared once, in ``core.settings.SchemeSettings``; these are the ones
    resolved into the Config's solver and the parameters, or used only to build.
    """

    stiffness: float | None = _own(
        None, "state-equation stiffness k in p = k(ρ/ρ0 − 1), Pa — a differentiable Params "
        "field (default from dt: pressure gain 0.5 per iteration for sesph, a sound speed 10× "
        "the expected flow speed for basic; iisph's pressure solve sets its own per particle "
        "and does not use it)", "float", check="nonnegative")
    iterations: int = _own(
        10, "sesph, iisph: fixed number of pressure iterations (fixed, so reverse-mode AD "
        "works)",
        "int", check="positive")
    tolerance: float | None = _own(
        None, "sesph, iisph: stop iterating once the mean density error is below this (iisph: "
        "the two-sided residual; a while_loop: forward-only, no reverse-mode AD)", "float",
        check="positive")
    v_ref: float | None = _own(
        None, "the largest flow speed expected, m/s, for the CFL check and the default dt "
        "(default: the scene's estimate, e.g. the dam-break front speed 2√(g·height))",
        "float", check="positive")
    check_dt: bool = _own(
        True, "reject a dt above the CFL / sound-speed limit (false: you own stability)", "bool")
    dtype: Any = _own(
        None, "float dtype of the state: float32 or float64 (default JAX's default float; "
        "float64 needs x64 enabled, which the command line does for you)", "str",
        choices=tuple(DTYPES))

    def __post_init__(self):
        """Each given value checked (a ValueError naming it); None stays "choose for me".
        The shared settings by their own checks (``SchemeSettings``), these here."""
        normalise_fields(self, dataclasses.fields(SchemeSettings))
        for name, what in (("stiffness", "the state-equation stiffness in Pa, e.g. 1e6"),
                           ("tolerance", "a fraction of the rest density, e.g. 1e-3"),
                           ("v_ref", "the largest flow speed expected, m/s")):
            value = getattr(self, name)
            if value is not None:
                positive_float(name, value, what)
        positive_int("iterations", self.iterations, "pressure iterations per step (e.g. 10)",
                     MAX_ITERATIONS)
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
        re-creating a stored run (``rebuild_case``): every shared setting as the Config
        holds it (the kernel by name)."""
        values = {**config.shared_values(), "kernel": config.kernel.name,
                  "stiffness": None if stiffness is None else float(stiffness)}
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

        Stiffness (Pa): the solver's ``default_stiffness`` — basic solver ρ0·(10·v_ref)²
        (sound speed 10× the flow); iterative SESPH the k whose pressure gain
        (``config.pressure_gain``) is 0.5 at this dt (the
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
            solver = get_solver(solver, **({} if solver == "basic" else {
                "iterations": self.iterations, "tolerance": self.tolerance}))
        # every shared setting goes to the Config as given (it resolves the Nones)
        base = {**self.shared_values(), "dim": dim, "dx": dx, "solver": solver,
                "wheel_motion": wheel_motion}
        del base["dt"]
        cfl_dt = CFL_FACTOR * dx / v_ref
        visc_dt = viscous_dt(Config(dt=cfl_dt, **base), viscosity)
        # Both limits of the flow (not of the stiffness still to choose): the stiffness is
        # matched to it, so a viscous dt does not leave the pressure too weak.
        flow_dt = min(cfl_dt, visc_dt)
        stiffness, dt = self.stiffness, self.dt
        if stiffness is None:
            # The solver's rule; a gain-matched one at this dt (`or`: a dt of 0 is reported
            # by the Config below, not here). An adaptive run's dt is a cap: its steps are
            # the flow's, so is the stiffness.
            probe = Config(dt=flow_dt if self.time_step == "adaptive" else dt or flow_dt,
                           **base)
            stiffness = solver.default_stiffness(
                rest_density, v_ref, lambda gain: stiffness_for_gain(probe, rest_density, gain))
        derived = None
        if self.stiffness is None:
            derived = self._stiffness_source(float(stiffness), solver, rest_density,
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
        rule = solver.stiffness_rule(v_ref)
        if rule is not None:
            return head + f" and {rule}"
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
