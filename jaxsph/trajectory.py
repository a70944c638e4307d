"""H5MD 1.1 trajectory files: writer (flushed per frame, crash-safe) and reader.

Layout (see DESIGN.md)::

    /h5md                                 version=[1,1]; creator {name, version}; author
    /particles/fluid/{position,velocity}/{step,time,value[T,N,D]}
    /particles/fluid/{density,pressure}/{step,time,value[T,N]}
    /particles/fluid/box                  dimension, boundary=["none",…]; edges
    /particles/boundary/position          [M,D] static walls (plain dataset)
    /particles/boundary/box
    /particles/wheel/position/{step,time,value[T,M_w,D]}   wheel samples (world frame)
    /particles/wheel/{body_samples[M_w,D], volume[M_w], axle[D]}   rigid-body description
    /observables/<name>/{step,time,value[S]}
    /observables/wheel/{angle,angular_velocity,torque,torque_pressure,torque_viscous}
    /observables/wheel/force/{step,time,value[S,D]}
    /parameters                           config, params, scenario, geometry (JSON attrs)

The file is opened in SWMR mode (HDF5 single-writer/multiple-reader): every dataset is
created up front and flushed after each frame, so a reader — or a run killed mid-write —
sees every finished frame.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .rigid import moving_positions

FRAME_FIELDS = {"position": True, "velocity": True, "density": False, "pressure": False}
#: Per-step observables stored by every run: ``Observables`` field → path under /observables.
OBSERVABLES = {name: name for name in ("density_error_mean", "density_error_max",
                                       "kinetic_energy", "max_speed", "iterations",
                                       "neighbour_rebuilt")}
#: ... and by runs with a wheel. ``wheel/force`` is (S, D); the rest are (S,).
WHEEL_OBSERVABLES = {
    "wheel_angle": "wheel/angle",
    "wheel_angular_velocity": "wheel/angular_velocity",
    "wheel_torque": "wheel/torque",
    "wheel_torque_pressure": "wheel/torque_pressure",
    "wheel_torque_viscous": "wheel/torque_viscous",
    "wheel_force": "wheel/force",
}


def observables_of(case) -> dict:
    """The ``Observables`` fields a trajectory of ``case`` stores → their H5MD paths."""
    return {**OBSERVABLES, **(WHEEL_OBSERVABLES if case.state.wheel_body is not None else {})}


def params_to_dict(params) -> dict:
    """Params pytree → JSON-able dict of floats / lists (SI units)."""
    out = {}
    for f in dataclasses.fields(params):
        v = np.asarray(getattr(params, f.name))
        out[f.name] = v.tolist()
    return out


class TrajectoryWriter:
    """Append frames and observables to an H5MD file.

    Args:
        path: output file (``.h5``); parent folders are created.
        case: the ``Case`` being run (dimensions, boundary, metadata).
        params: the ``Params`` of this run (saved so the run can be repeated).
        extra: more JSON-able metadata for ``/parameters`` (e.g. t_end).
    """

    def __init__(self, path, case, params, extra: dict | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        dim, n = case.config.dim, case.n_fluid
        dtype = np.asarray(case.state.fluid.x).dtype
        f = h5py.File(self.path, "w", libver="latest")
        self.file = f
        h5 = f.create_group("h5md")
        h5.attrs["version"] = np.array([1, 1], dtype=np.int32)
        creator = h5.create_group("creator")
        creator.attrs["name"] = "jaxsph"
        creator.attrs["version"] = __version__
        h5.create_group("author").attrs["name"] = "jaxsph user"

        fluid = f.create_group("particles/fluid")
        self._box(fluid, case)
        self.frames = {}
        for name, vector in FRAME_FIELDS.items():
            shape = (n, dim) if vector else (n,)
            g = fluid.create_group(name)
            self.frames[name] = (
                g.create_dataset("step", (0,), maxshape=(None,), dtype=np.int64, chunks=(256,)),
                g.create_dataset("time", (0,), maxshape=(None,), dtype=np.float64, chunks=(256,)),
                g.create_dataset("value", (0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                                 chunks=(1,) + shape),
            )
        boundary = f.create_group("particles/boundary")
        self._box(boundary, case)
        boundary.create_dataset("position", data=np.asarray(case.state.boundary.x))
        boundary.create_dataset("volume", data=np.asarray(case.state.boundary.volume))

        self.wheel = None
        body = case.state.wheel_body
        if body is not None:
            wheel = f.create_group("particles/wheel")
            self._box(wheel, case)
            wheel.create_dataset("body_samples", data=np.asarray(body.samples))
            wheel.create_dataset("volume", data=np.asarray(body.volume))
            wheel.create_dataset("axle", data=np.asarray(body.axle))
            shape = tuple(body.samples.shape)
            g = wheel.create_group("position")
            self.wheel = (
                g.create_dataset("step", (0,), maxshape=(None,), dtype=np.int64, chunks=(256,)),
                g.create_dataset("time", (0,), maxshape=(None,), dtype=np.float64, chunks=(256,)),
                g.create_dataset("value", (0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                                 chunks=(1,) + shape),
            )

        self.observables = {}
        obs = f.create_group("observables")
        for name, path in observables_of(case).items():
            g = obs.create_group(path)
            extra = (dim,) if name == "wheel_force" else ()
            self.observables[name] = (
                g.create_dataset("step", (0,), maxshape=(None,), dtype=np.int64, chunks=(4096,)),
                g.create_dataset("time", (0,), maxshape=(None,), dtype=np.float64,
                                 chunks=(4096,)),
                g.create_dataset("value", (0,) + extra, maxshape=(None,) + extra,
                                 dtype=np.float64, chunks=(4096,) + extra),
            )
        par = f.create_group("parameters")
        par.attrs["config"] = json.dumps(case.config.to_dict())
        par.attrs["params"] = json.dumps(params_to_dict(params))
        par.attrs["scenario"] = json.dumps(case.scenario)
        par.attrs["geometry"] = json.dumps(case.geometry)
        par.attrs["extra"] = json.dumps(extra or {})
        par.attrs["units"] = "SI (m, s, kg; kg/m^2 and J/m in 2D)"
        f.swmr_mode = True
        f.flush()

    @staticmethod
    def _box(group, case):
        box = group.create_group("box")
        box.attrs["dimension"] = np.int32(case.config.dim)
        box.attrs["boundary"] = np.array(["none"] * case.config.dim, dtype="S4")
        lo = np.asarray(case.geometry["search_box_origin"])
        box.create_dataset("edges", data=np.asarray(case.geometry["search_box"]))
        box.attrs["jaxsph_origin"] = lo

    def write_frame(self, state) -> None:
        """Append one frame (fluid position, velocity, density, pressure; wheel samples) and
        flush."""
        fluid = state.fluid
        data = {"position": fluid.x, "velocity": fluid.v, "density": fluid.rho,
                "pressure": fluid.p}
        step, time = int(state.step), float(state.time)
        groups = [(self.frames[name], data[name]) for name in self.frames]
        if self.wheel is not None:
            groups.append((self.wheel, moving_positions(state)))
        for (ds_step, ds_time, ds_value), value in groups:
            k = ds_step.shape[0]
            for ds in (ds_step, ds_time, ds_value):
                ds.resize(k + 1, axis=0)
            ds_step[k], ds_time[k] = step, time
            ds_value[k] = np.asarray(value)
            for ds in (ds_step, ds_time, ds_value):
                ds.flush()

    def write_observables(self, steps, times, values: dict) -> None:
        """Append per-step observables: ``steps`` (S,), ``times`` (S,), ``values[name]`` (S,)
        or (S, D), keyed by ``Observables`` field name."""
        steps = np.asarray(steps)
        if steps.size == 0:
            return
        for name, (ds_step, ds_time, ds_value) in self.observables.items():
            k = ds_step.shape[0]
            for ds in (ds_step, ds_time, ds_value):
                ds.resize(k + steps.size, axis=0)
            ds_step[k:] = steps
            ds_time[k:] = np.asarray(times)
            ds_value[k:] = np.asarray(values[name], dtype=np.float64)
            for ds in (ds_step, ds_time, ds_value):
                ds.flush()

    def finish(self, summary: dict) -> None:
        """Close the file and record the run summary as ``/parameters`` attr ``summary``.

        SWMR forbids new attributes while writing, so the file is re-opened briefly.
        """
        self.close()
        with h5py.File(self.path, "a", libver="latest") as f:
            f["parameters"].attrs["summary"] = json.dumps(summary, default=float)

    def close(self) -> None:
        if self.file.id.valid:
            self.file.flush()
            self.file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclasses.dataclass
class Trajectory:
    """A trajectory file opened for reading; frames are loaded on demand.

    Attributes:
        path: the file.
        steps, times: (T,) step numbers and simulated times (s) of the stored frames.
        dim, n_fluid: dimension and fluid particle count.
        boundary_position: (M, D) static boundary samples, m.
        config, params, scenario, geometry: metadata dicts (SI units).
        has_wheel: True if the run had a rigid wheel (frames then hold 'wheel_position').
    """

    path: Path
    steps: np.ndarray
    times: np.ndarray
    dim: int
    n_fluid: int
    boundary_position: np.ndarray
    config: dict
    params: dict
    scenario: dict
    geometry: dict
    summary: dict
    has_wheel: bool = False

    @property
    def n_frames(self) -> int:
        return int(self.steps.size)

    def frame(self, index: int) -> dict:
        """Frame ``index`` (negative counts from the end) as a dict of numpy arrays."""
        n = self.n_frames
        if not -n <= index < n:
            raise IndexError(f"frame {index} out of range: the file holds {n} frames")
        index %= n
        with _open(self.path) as f:
            out = {name: f[f"particles/fluid/{name}/value"][index] for name in FRAME_FIELDS}
            if self.has_wheel:
                out["wheel_position"] = f["particles/wheel/position/value"][index]
        out["step"], out["time"] = int(self.steps[index]), float(self.times[index])
        return out

    def observable(self, name: str):
        """(steps, times, values) arrays of observable ``name`` (a path such as
        'kinetic_energy' or 'wheel/angular_velocity')."""
        with _open(self.path) as f:
            g = f["observables"].get(name)
            if g is None or "value" not in g:
                raise KeyError(f"no observable {name!r}: have {_observable_paths(f)}")
            return g["step"][()], g["time"][()], g["value"][()]

    def observable_names(self) -> list[str]:
        """Paths of the stored observables, e.g. ['density_error_max', …, 'wheel/torque']."""
        with _open(self.path) as f:
            return _observable_paths(f)


def _observable_paths(f) -> list[str]:
    names = []
    f["observables"].visititems(lambda k, v: names.append(k) if isinstance(v, h5py.Group)
                                and "value" in v else None)
    return sorted(names)


def _open(path):
    try:
        return h5py.File(path, "r", libver="latest", swmr=True)
    except OSError as e:
        raise OSError(f"cannot read {path} as an HDF5 trajectory: {e}") from e


def read_trajectory(path) -> Trajectory:
    """Open a jaxsph H5MD file; raises a clear error if it is not one."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist")
    with _open(path) as f:
        if "h5md" not in f or "particles/fluid/position" not in f:
            raise ValueError(f"{path} is not a jaxsph H5MD trajectory (no /particles/fluid)")
        pos = f["particles/fluid/position"]
        # Frames are written field by field; a crash can leave later fields one short.
        has_wheel = "particles/wheel/position" in f
        values = [f[f"particles/fluid/{k}/value"] for k in FRAME_FIELDS]
        if has_wheel:
            values.append(f["particles/wheel/position/value"])
        n = min(v.shape[0] for v in values)
        par = f["parameters"].attrs
        return Trajectory(
            path=path, steps=pos["step"][:n], times=pos["time"][:n],
            dim=int(pos["value"].shape[2]), n_fluid=int(pos["value"].shape[1]),
            boundary_position=f["particles/boundary/position"][()],
            config=json.loads(par["config"]), params=json.loads(par["params"]),
            scenario=json.loads(par["scenario"]), geometry=json.loads(par["geometry"]),
            summary=json.loads(par["summary"]) if "summary" in par else {},
            has_wheel=has_wheel,
        )
