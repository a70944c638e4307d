"""Frozen pytrees for the simulation state, the differentiable parameters and observables."""
from __future__ import annotations

import dataclasses
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .pytree import pytree_dataclass
from .rigid import RigidBody, WheelState


@pytree_dataclass
class Params:
    """Traced, differentiable physical parameters (SI units).

    Attributes:
        viscosity: kinematic viscosity ν, m²/s (scalar).
        stiffness: state-equation stiffness k in p = k(ρ/ρ0 − 1), Pa (scalar).
        rest_density: ρ0, kg/m^dim (kg/m² in 2D, kg/m³ in 3D) (scalar).
        gravity: gravitational acceleration vector, m/s², shape (dim,).
        wheel_inertia: I, moment of inertia of the wheel about its axle, kg·m² (2D: per
            unit depth, kg·m²/m). Unused without a wheel.
        wheel_friction: c_f, linear axle friction, torque per angular velocity, N·m·s
            (2D: per unit depth).
        wheel_load: τ_load, a constant load torque acting against the counter-clockwise
            (+z) sense, N·m (2D: per unit depth) — e.g. a weight lifted by the axle.
        inflow_speed: U, the speed of an open channel's inflow along its axis, m/s
            (``core.open_boundary``; > 0 there). Unused without open boundaries.
        body_density: (B,) the densities of the case's free bodies
            (``core.free_body.FreeBodies``), kg/m^dim, each > 0: a body's mass and inertia
            are its density times its volume and unit inertia. None (the default) in a
            case without free bodies.

    The wheel obeys I ω̇ = τ − c_f ω − τ_load (τ: torque of the fluid about the axle).
    """

    viscosity: jax.Array
    stiffness: jax.Array
    rest_density: jax.Array
    gravity: jax.Array
    wheel_inertia: jax.Array
    wheel_friction: jax.Array
    wheel_load: jax.Array
    inflow_speed: jax.Array
    body_density: jax.Array | None = None

    @classmethod
    def create(cls, dim: int, viscosity=1e-6, stiffness=1e6, rest_density=1000.0, gravity=9.81,
               wheel_inertia=1.0, wheel_friction=0.0, wheel_load=0.0, inflow_speed=0.0,
               body_density=None, dtype=None):
        """Build Params; ``gravity`` may be a magnitude (pointing along −y) or a vector;
        ``body_density`` a sequence of B densities (kg/m^dim) or None.

        ``dtype`` defaults to JAX's default float (float64 only with x64 enabled).
        """
        dtype = jnp.result_type(float) if dtype is None else dtype
        values = dict(viscosity=viscosity, stiffness=stiffness, rest_density=rest_density,
                      gravity=gravity, wheel_inertia=wheel_inertia,
                      wheel_friction=wheel_friction, wheel_load=wheel_load,
                      inflow_speed=inflow_speed)
        if body_density is not None:
            values["body_density"] = np.atleast_1d(np.asarray(body_density, dtype=object))
        for name, value in values.items():  # a string or a dict: name it, not numpy's words
            try:
                values[name] = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{name}={value!r} must be a number") from None
        g = values["gravity"]
        if g.ndim == 0:
            vec = np.zeros(dim)
            vec[1] = -float(g)
            values["gravity"] = vec
        from .config import check_in_range

        for name, v in values.items():  # before the cast: beyond float32 it would be inf
            for x in np.ravel(v):
                check_in_range(name, x, dtype)
        p = cls(**{name: jnp.asarray(v, dtype) for name, v in values.items()})
        validate_params(p, dim)
        return p


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def validate_params(params: Params, dim, config=None) -> None:
    """Raise ValueError naming the bad value; silently skips traced values.

    ``dim`` is 2 or 3, or a ``Config`` (then also ``config``). Each scalar must be finite
    and in range (stiffness > 0: without pressure the fluid is not a fluid), and the
    products the step forms (ρ0², k·(ρ/ρ0 − 1), …) must be representable in the params'
    dtype (``config.check_representable``; the kernel's and the mass's terms need ``config``).
    """
    from .config import Config, check_representable

    if isinstance(dim, Config):
        config, dim = dim, dim.dim
    checks = [
        ("viscosity", params.viscosity, lambda v: v >= 0, "must be >= 0 (kinematic, m²/s)"),
        ("stiffness", params.stiffness, lambda v: v > 0,
         "must be > 0 (Pa): the state equation p = k(ρ/ρ0 − 1) needs it; use e.g. 1e6, or "
         "leave it out to get one matched to dt"),
        ("rest_density", params.rest_density, lambda v: v > 0, "must be > 0 (e.g. 1000 kg/m^dim)"),
        ("wheel_inertia", params.wheel_inertia, lambda v: v > 0,
         "must be > 0 (kg·m², per unit depth in 2D); give it or a positive wheel density"),
        ("wheel_friction", params.wheel_friction, lambda v: v >= 0,
         "must be >= 0 (axle friction, N·m·s)"),
        ("wheel_load", params.wheel_load, lambda v: True, "must be a finite torque (N·m)"),
        ("inflow_speed", params.inflow_speed,
         (lambda v: v > 0) if getattr(config, "open_boundary", None) is not None
         else (lambda v: v >= 0),
         "must be > 0 in an open channel (m/s, along the stream: the inflow enters "
         "downstream) and >= 0 elsewhere"),
    ]
    values = {}
    for name, value, ok, what in checks:
        if not _is_concrete(value):
            continue
        arr = np.asarray(value)
        if arr.shape != ():
            raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
        v = float(arr)
        if not (math.isfinite(v) and ok(v)):
            raise ValueError(f"{name}={v!r} is invalid: {what}")
        values[name] = v
    density = getattr(params, "body_density", None)
    if density is not None and _is_concrete(density):
        arr = np.asarray(density)
        if arr.ndim != 1:
            raise ValueError(f"body_density must be a sequence of one density per free body "
                             f"(kg/m^dim), got shape {arr.shape}")
        for k, v in enumerate(np.asarray(arr, float)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"body_density[{k}]={v!r} is invalid: must be > 0 (kg/m^dim; "
                                 "water is 1000)")
    g_norm = 0.0
    if _is_concrete(params.gravity):
        g = np.asarray(params.gravity)
        if g.shape != (dim,):
            raise ValueError(f"gravity must have shape ({dim},) for dim={dim}, got {g.shape}")
        if not np.all(np.isfinite(g)):
            raise ValueError(f"gravity={g.tolist()} must be finite")
        top = float(np.max(np.abs(g))) if g.size else 0.0
        g_norm = top * float(np.linalg.norm(g / top)) if top > 0 else 0.0
    if "stiffness" in values and "rest_density" in values:
        dtype = np.result_type(np.asarray(params.rest_density), np.asarray(params.stiffness))
        if not np.issubdtype(dtype, np.floating):
            raise ValueError(f"params must be floating point, got {dtype}")
        check_representable(config, dim, dtype, stiffness=values["stiffness"],
                            rest_density=values["rest_density"],
                            viscosity=values.get("viscosity", 0.0), gravity=g_norm)


def validate_batch(params: Params, config) -> int:
    """``validate_params`` for every member of a batched Params (leading axis B); a bad
    member is named by its index. Returns B. Traced values are skipped."""
    leaves = jax.tree_util.tree_leaves(params)
    if not leaves or any(not _is_concrete(x) for x in leaves):
        sizes = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
        return next(iter(sizes)) if len(sizes) == 1 else None
    sizes = {np.shape(x)[0] if np.ndim(x) else None for x in leaves}
    if len(sizes) != 1 or None in sizes:
        raise ValueError("params must be batched: every field needs the same leading axis "
                         "(use jaxsph.sweep or jaxsph.stack_params)")
    b = sizes.pop()
    host = jax.tree_util.tree_map(np.asarray, params)
    for i in range(b):
        member = jax.tree_util.tree_map(lambda x: x[i], host)
        try:
            validate_params(member, config)
        except ValueError as e:
            raise ValueError(f"ensemble member {i}: {e}") from None
    return b


@pytree_dataclass
class FluidState:
    """Fluid particles. N fluid particles, D dimensions.

    Attributes:
        x: positions, m, (N, D).
        v: velocities, m/s, (N, D).
        rho: density of the last step, kg/m^D, (N,).
        p: pressure that acted during the last step (iterative SESPH: the sum of the
            pressure iterates), Pa, (N,).
        kind: (N,) int8 kind of each particle in a case with open boundaries
            (``core.open_boundary``: FLUID 0, INLET 1, OUTLET 2, PARKED 3; N is then the
            case's capacity); None (the default) in a closed case: every particle is fluid.
    """

    x: jax.Array
    v: jax.Array
    rho: jax.Array
    p: jax.Array
    kind: jax.Array | None = None


@pytree_dataclass
class BoundaryState:
    """Boundary samples (static walls). M samples.

    Attributes:
        x: positions, m, (M, D).
        v: velocities, m/s, (M, D) (zero for static walls).
        volume: Akinci volume 1/Σ_k W_bk over samples of the same body, m^D, (M,).
            The boundary "mass" is Ψ_b = ρ0 · volume (Akinci et al. 2012).
    """

    x: jax.Array
    v: jax.Array
    volume: jax.Array


@pytree_dataclass
class State:
    """The whole simulation state.

    Attributes:
        fluid: FluidState.
        boundary: BoundaryState (static walls).
        time: simulated time, s (scalar).
        step: step counter (int32 scalar).
        wheel: ``WheelState`` (θ, ω) of the rigid wheel; (0, 0) without one.
        wheel_body: ``RigidBody`` (body-frame samples, volumes, axle); without a wheel the
            empty body (no samples: ``rigid.has_body`` is False). Left out (None), both
            are filled in, so every State has the same structure with or without a wheel.
        time_residual: the part of the simulated time ``time`` has not absorbed yet, s
            (scalar, ``time``'s dtype): adaptive steps add their varying dt by compensated
            (Kahan) summation, the true time being ``time − time_residual``; always 0 with
            fixed steps (time = step·dt). Left out (None), 0.
        bodies: the free rigid bodies (``core.free_body.FreeBodies``: samples, poses,
            velocities), or None (the default) in a case without any.
    """

    fluid: FluidState
    boundary: BoundaryState
    time: jax.Array
    step: jax.Array
    wheel: object = None
    wheel_body: object = None
    time_residual: object = None
    bodies: object = None

    def __post_init__(self):
        # Only a State built by hand leaves the body out (pytree transforms rebuild it
        # from one that has it); its fluid positions give dim and dtype of the empty body.
        x = getattr(self.fluid, "x", None)
        if (self.wheel is None or self.wheel_body is None) and isinstance(x, (jax.Array,
                                                                              np.ndarray)):
            if self.wheel_body is None:
                object.__setattr__(self, "wheel_body", RigidBody.empty(x.shape[-1], x.dtype))
            if self.wheel is None:
                object.__setattr__(self, "wheel", WheelState.zero(x.dtype))
        t = self.time
        if self.time_residual is None and isinstance(t, (jax.Array, np.ndarray, float)):
            object.__setattr__(self, "time_residual", jnp.zeros((), jnp.result_type(t)))


@pytree_dataclass
class Observables:
    """Per-step observables; inside ``rollout`` every field gets a leading (n_steps,) axis.

    One class for every run: the parts a run records only with some settings are optional
    fields, None (an empty pytree: nothing is stacked, stored or differentiated) when the
    run does not record them — ``time_step`` (adaptive runs) and the probe readings (runs
    with ``Config.probes``). ``recorded()`` gives the ones present; ``observable_names``
    the ones a configuration records.

    Attributes:
        time: simulated time at the end of the step, s.
        density_error_mean: mean over fluid of (ρ*/ρ0 − 1)⁺ of the last iterate (fraction).
        density_error_max: max over fluid of (ρ*/ρ0 − 1) of the last iterate (fraction).
        kinetic_energy: ½ Σ m |v|², J (J/m in 2D).
        max_speed: max fluid speed, m/s.
        iterations: pressure iterations used this step.
        neighbour_overflow: True if the neighbour list overflowed (results invalid).
        neighbour_rebuilt: True if the neighbour list was rebuilt this step.
        finite: False once any position or velocity is NaN/inf.
        in_domain: False once a fluid particle left the neighbour-search box (it tunnelled
            through a wall or the run is unstable).
        wheel_angle: θ at the end of the step, rad (0 without a wheel).
        wheel_angular_velocity: ω at the end of the step, rad/s (+: counter-clockwise).
        wheel_torque: torque of the fluid on the wheel about the axle over the step, N·m
            (2D: per unit depth) = pressure + viscous parts below.
        wheel_torque_pressure, wheel_torque_viscous: its pressure and viscous parts.
        wheel_force: (D,) net force of the fluid on the wheel (what the axle holds), N.
        time_step: ``Config.time_step='adaptive'`` only: the dt this step took, s (0 for a
            step skipped after the run's stop time: ``rollout``'s chunks are fixed-length,
            the steps past ``t_stop`` do nothing).
        probe_pressure: with probes (``Config.probes``; see ``core.probes``) only: (P,)
            Shepard-interpolated fluid pressure at the pressure probes, Pa.
        probe_velocity: with probes only: (Q, D) Shepard-interpolated fluid velocity at the
            velocity probes, m/s.
        probe_gauge: with probes only: (G,) water height at each gauge, m: the wetted length
            of its line, or the height of its highest wet point above the gauge floor
            (``Probes.gauge_mode``). ``gauge_height``: its old name (deprecated). The probe
            readings are read from the state at the end of the step and are
            differentiable, so ``fit`` can take them as targets.
        open_mass_in, open_mass_out: with open boundaries (``Config.open_boundary``) only:
            the mass that crossed the inlet plane into the fluid and the fluid mass that
            crossed the outlet plane this step, kg (kg/m in 2D).
        open_mass_back: with open boundaries only: the fluid mass lost upstream of the
            inlet buffer this step (a backflow over it), kg (kg/m in 2D).
        open_spare_exhausted: with open boundaries only: True if the inlet found no parked
            particle to refill its buffer this step (the case's capacity is too small; the
            run stops: see ``core.open_boundary``).

        body_position, body_velocity: with free bodies (``State.bodies``) only: (B, D) each
            body's centre of mass at the end of the step, m, and its velocity, m/s.
        body_orientation: with free bodies only: 2D (B,) θ, rad; 3D (B, 4) the unit
            quaternion (w, x, y, z), body → world.
        body_angular_velocity: with free bodies only: 2D (B,) ω, rad/s; 3D (B, 3).
        body_force, body_torque: with free bodies only: (B, D) the fluid's force on each
            body over the step (pressure + viscous), N, and its torque about the body's
            centre (2D (B,), 3D (B, 3)), N·m (2D: per unit depth).
        body_contact_force: with free bodies only: (B, D) the contacts' force on each body
            (walls, wheel, other bodies; ``core.contact``), N.

    With open boundaries the density errors, the kinetic energy and the largest speed are
    those of the FLUID particles only (not the buffers', not the parked ones').
    """

    time: jax.Array
    density_error_mean: jax.Array
    density_error_max: jax.Array
    kinetic_energy: jax.Array
    max_speed: jax.Array
    iterations: jax.Array
    neighbour_overflow: jax.Array
    neighbour_rebuilt: jax.Array
    finite: jax.Array
    in_domain: jax.Array
    wheel_angle: jax.Array
    wheel_angular_velocity: jax.Array
    wheel_torque: jax.Array
    wheel_torque_pressure: jax.Array
    wheel_torque_viscous: jax.Array
    wheel_force: jax.Array
    time_step: jax.Array | None = None
    probe_pressure: jax.Array | None = None
    probe_velocity: jax.Array | None = None
    probe_gauge: jax.Array | None = None
    open_mass_in: jax.Array | None = None
    open_mass_out: jax.Array | None = None
    open_mass_back: jax.Array | None = None
    open_spare_exhausted: jax.Array | None = None
    body_position: jax.Array | None = None
    body_velocity: jax.Array | None = None
    body_orientation: jax.Array | None = None
    body_angular_velocity: jax.Array | None = None
    body_force: jax.Array | None = None
    body_torque: jax.Array | None = None
    body_contact_force: jax.Array | None = None

    def recorded(self) -> dict:
        """name → value of the observables this run recorded (the optional ones that are
        None left out)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None}

    @property
    def gauge_height(self):
        """The old name of ``probe_gauge`` (deprecated)."""
        return getattr(self, observable_name("gauge_height", stacklevel=3))


#: The old classes of the observables of adaptive runs and runs with probes: one class now,
#: whose optional fields those runs fill in (the names stay for code written against them).
AdaptiveObservables = ProbeObservables = AdaptiveProbeObservables = Observables
#: The optional fields of ``Observables``: what an adaptive run adds, what probes add.
ADAPTIVE_FIELDS = ("time_step",)
#: The probe fields of ``Observables``: ``probe_K`` for each probe kind K.
PROBE_FIELDS = ("probe_pressure", "probe_velocity", "probe_gauge")
#: The fields of ``Observables`` that runs with open boundaries add.
OPEN_FIELDS = ("open_mass_in", "open_mass_out", "open_mass_back", "open_spare_exhausted")
#: The fields of ``Observables`` that runs with free bodies add.
BODY_FIELDS = ("body_position", "body_velocity", "body_orientation", "body_angular_velocity",
               "body_force", "body_torque", "body_contact_force")
#: Old observable names → their names now (each still read, with a DeprecationWarning).
RENAMED_OBSERVABLES = {"gauge_height": "probe_gauge"}


def observable_name(name: str, stacklevel: int = 2) -> str:
    """``name`` as observables are named now: an old name (``RENAMED_OBSERVABLES``) becomes
    the new one with a DeprecationWarning naming it (``stacklevel``: whose line the warning
    shows, 2: the caller's); any other name comes back as it is."""
    new = RENAMED_OBSERVABLES.get(name) if isinstance(name, str) else None
    if new is None:
        return name
    warnings.warn(f"the observable {name!r} is deprecated: use {new!r}", DeprecationWarning,
                  stacklevel=stacklevel)
    return new


class ObservableDict(dict):
    """A dict of observables (name → series) that still answers the old names
    (``RENAMED_OBSERVABLES``) of its keys, with a DeprecationWarning; iteration, ``len``
    and ``keys()`` show the new names only."""

    def __getitem__(self, name):
        if not dict.__contains__(self, name) and name in RENAMED_OBSERVABLES:
            name = observable_name(name, stacklevel=3)
        return dict.__getitem__(self, name)

    def __contains__(self, name):
        return dict.__contains__(self, name) or (
            name in RENAMED_OBSERVABLES and dict.__contains__(self, RENAMED_OBSERVABLES[name]))

    def get(self, name, default=None):
        return self[name] if name in self else default


def observables_class(config) -> type:
    """The class of a run's observables: ``Observables`` for every ``config`` (kept for
    code written when adaptive runs and runs with probes had classes of their own)."""
    return Observables


def observable_names(config, bodies: bool = False) -> tuple:
    """The names of the observables a run of ``config`` records: every field of
    ``Observables`` but the optional ones it leaves None (``time_step`` unless
    ``time_step='adaptive'``, the probe readings without ``config.probes``, the flows
    without ``config.open_boundary``, the bodies' unless ``bodies``: the case has free
    bodies)."""
    skip = set() if config.adaptive else set(ADAPTIVE_FIELDS)
    if not bodies:
        skip |= set(BODY_FIELDS)
    if getattr(config, "probes", None) is None:
        skip |= set(PROBE_FIELDS)
    if getattr(config, "open_boundary", None) is None:
        skip |= set(OPEN_FIELDS)
    return tuple(f.name for f in dataclasses.fields(Observables) if f.name not in skip)
