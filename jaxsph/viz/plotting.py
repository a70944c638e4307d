"""matplotlib pictures of trajectories (no display needed: the Agg backend is used).

Snapshots and movies colour the fluid by speed (or pressure, density) with a colour bar and
mark the run's probes and gauges (``probes_plot`` draws their series over time).
"""
from __future__ import annotations

import io
import math
import os
import uuid
from pathlib import Path

import numpy as np

from ..run.analysis import martin_moyce, surge_front


def pyplot():
    """``matplotlib.pyplot``, on the Agg backend unless one was chosen already (no display)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


_plt = pyplot  # the name used inside this module


def save_figure(fig, out, dpi=110):
    """Lay out, write and close ``fig``; returns the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    _plt().close(fig)
    return out


def draw_frame(ax, traj, index: int, color_by: str = "speed", vmax: float | None = None,
               frame: dict | None = None):
    """Scatter fluid particles of frame ``index`` coloured by 'speed' (m/s), 'pressure' (Pa)
    or 'density' (kg/m^D); walls grey, the wheel (if any) red, free bodies orange.

    3D trajectories are shown as a mid-depth slab (``slab``) seen along z: projecting every
    particle would draw the side walls' samples as a grid over the whole picture. Pass
    ``frame`` (from ``traj.frame(index)``) if it is already loaded. ``vmax`` fixes the top
    of the colour scale (e.g. shared between frames of a movie).
    """
    fr = traj.frame(index) if frame is None else frame
    x = fr["position"]
    c = color_values(fr, color_by)
    b = traj.boundary_position
    wheel = fr.get("wheel_position")
    bodies = fr.get("body_samples")
    title = f"t = {fr['time']:.3f} s"
    if traj.dim == 3:
        lo, hi = slab(traj)
        def inside(p):
            return (p[:, 2] >= lo) & (p[:, 2] <= hi)

        keep = inside(x)
        x, c, b = x[keep], c[keep], b[inside(b)]
        if wheel is not None:
            wheel = wheel[inside(wheel)]
        if bodies is not None:
            bodies = bodies[inside(bodies)]
        title += f", slab z = {lo:.2f}…{hi:.2f} m"
    vmin, vmax = colour_limits(traj, color_by, vmax)
    dx = traj.config["dx"]
    size = max(0.3, 20000.0 / max(len(x), 1))
    ax.scatter(b[:, 0], b[:, 1], s=size, c="0.6", marker="s", linewidths=0)
    sc = ax.scatter(x[:, 0], x[:, 1], s=size, c=c, cmap="viridis", vmin=vmin, vmax=vmax,
                    linewidths=0)
    if wheel is not None:
        ax.scatter(wheel[:, 0], wheel[:, 1], s=size, c="firebrick", marker="s", linewidths=0)
    if bodies is not None:
        ax.scatter(bodies[:, 0], bodies[:, 1], s=size, c="darkorange", marker="s", linewidths=0)
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    lo, hi = extent(traj)
    ax.set_xlim(lo[0] - dx, hi[0] + dx)
    ax.set_ylim(lo[1] - dx, hi[1] + dx)
    return sc


def colour_limits(traj, color_by: str, vmax: float | None = None) -> tuple:
    """(vmin, vmax) of the colour scale ``draw_frame`` uses: from 0 (speed m/s, pressure
    Pa) up to ``vmax`` (None: each frame's own top); density (kg/m^D) around ρ0, where
    compression of a few per cent is what matters: 0.98 ρ0 to ``vmax`` or 1.03 ρ0."""
    if color_by == "density":
        rho0 = float(traj.params["rest_density"])
        return 0.98 * rho0, (1.03 * rho0 if vmax is None else vmax)
    return 0.0, vmax


def extent(traj) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners, m, (D,) each, of what a picture of ``traj`` shows: the walls'
    samples (an open channel's up to the top of its search box); without walls (a
    periodic box: Taylor–Green) the domain the file records
    (``geometry`` 'search_box_origin' + 'search_box', or 'tank_lower'/'tank_upper'), else
    the fluid of the first frame."""
    b = np.asarray(traj.boundary_position)
    g, dim = traj.geometry, traj.dim
    if b.size and traj.config.get("open_boundary"):
        # an open channel's walls are its floor (and side walls): up to the search box's
        # top, which clears the water and the wheel (the parking lot below stays out)
        lo, hi = b.min(axis=0), b.max(axis=0)
        hi[1] = max(hi[1], float(g["tank_upper"][1]))  # (make_case records it)
        return lo, hi
    if b.size:
        return b.min(axis=0), b.max(axis=0)
    for lo_key, hi_key, is_size in (("search_box_origin", "search_box", True),
                                    ("tank_lower", "tank_upper", False)):
        try:
            lo, hi = (np.asarray(g[lo_key], float), np.asarray(g[hi_key], float))
        except (KeyError, TypeError, ValueError):
            continue
        hi = lo + hi if is_size else hi
        if lo.shape == hi.shape == (dim,) and np.all(np.isfinite(lo + hi)) and np.all(hi > lo):
            return lo, hi
    x = np.asarray(traj.frame(0)["position"]) if traj.n_frames else np.zeros((0, dim))
    if not x.size:
        return np.zeros(dim), np.ones(dim)
    return x.min(axis=0), x.max(axis=0)


def slab(traj) -> tuple[float, float]:
    """(z_lo, z_hi), m: the mid-depth slab a 3D frame is drawn from — a fifth of the tank's
    depth, at least 4 particle spacings (so a thin tank still shows whole particles)."""
    lo, hi = extent(traj)
    mid, depth = 0.5 * (lo[2] + hi[2]), hi[2] - lo[2]
    half = max(0.1 * depth, 2.0 * traj.config["dx"])
    return float(mid - half), float(mid + half)


COLOR_BY = {"speed": "speed [m/s]", "pressure": "pressure [Pa]", "density": "density [kg/m^D]"}


def color_values(frame: dict, color_by: str):
    """(N,) per-particle values of a frame to colour by: one of ``COLOR_BY``."""
    if color_by not in COLOR_BY:
        raise ValueError(f"color_by={color_by!r}: choose one of {list(COLOR_BY)}")
    if color_by == "speed":
        return np.linalg.norm(frame["velocity"], axis=1)
    return frame[color_by]


def frames_in_time(times, n: int) -> np.ndarray:
    """Indices of at most ``n`` frames spread evenly over the run's time: ``n`` target
    times evenly spaced from the first frame's time to the last's, each mapped to the
    frame nearest it, repeats dropped; the first and last frame always among them.

    By index, a last frame written a few steps after the one before it (the final,
    partial chunk of a run) would be picked as well as that one: two nearly identical
    pictures. Args: ``times`` (T,) the frames' times, s (non-decreasing); ``n`` ≥ 1.
    Returns increasing indices (at most min(n, T); ``n`` = 1: the first frame); empty for
    T = 0.
    """
    times = np.asarray(times, float).reshape(-1)
    count = times.size
    if count == 0:
        return np.zeros(0, int)
    n = max(1, min(int(n), count))
    if n == 1:
        return np.array([0])  # (one picture: the start, as by index)
    targets = np.linspace(times[0], times[-1], n)
    # nearest frame to each target (ties: the earlier one); searchsorted keeps it O(n log T)
    right = np.clip(np.searchsorted(times, targets), 1, count - 1)
    left = right - 1
    nearest = np.where(targets - times[left] <= times[right] - targets, left, right)
    nearest[0], nearest[-1] = 0, count - 1
    return np.unique(nearest)


def snapshots(traj, out, n: int = 4, color_by: str = "speed"):
    """Save a PNG with up to ``n`` frames spread evenly over the run's time
    (``frames_in_time``), the run's probes and gauges marked (``ProbeMarks``), and a
    colour bar; returns the path."""
    plt = _plt()
    idx = frames_in_time(traj.times, n)
    cols = min(len(idx), 2)
    rows = math.ceil(len(idx) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 3.2 * rows), squeeze=False)
    frames = [traj.frame(int(i)) for i in idx]
    vmax = None
    if color_by == "speed":
        vmax = max(float(np.linalg.norm(f["velocity"], axis=1).max()) for f in frames) or 1.0
    marks = ProbeMarks(traj)
    for ax, i, fr in zip(axes.flat, idx, frames):
        sc = draw_frame(ax, traj, int(i), color_by=color_by, vmax=vmax, frame=fr)
        marks.draw(ax, fr)
    for ax in list(axes.flat)[len(idx):]:
        ax.axis("off")
    fig.colorbar(sc, ax=axes, label=COLOR_BY[color_by], shrink=0.8)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------- probes
#: The probe series a trajectory may hold (``core.probes``, /observables/probes/…): the
#: observable, its ``Probes`` field in the file's config, the label prefix, the axis label.
PROBE_SERIES = (("probes/pressure", "pressure", "P", "pressure [Pa]"),
                ("probes/velocity", "velocity", "V", "velocity [m/s]"),
                ("probes/gauge", "gauge", "G", "water height [m]"))
#: How a gauge panel's legend says what the heights are (``Probes.gauge_mode``).
GAUGE_MODE_WORDS = {"wetted": "wetted length", "top": "highest wet point"}


def probe_layout(traj) -> dict:
    """Where the probes of ``traj`` sit (its config's ``probes``): 'pressure' (P, D),
    'velocity' (Q, D), 'gauge' (G, D−1) arrays, m (empty without any), 'gauge_floor',
    'gauge_top' (m, or None): the lowest and highest point of the gauge lines, and
    'gauge_mode' ('wetted' or 'top'; files written before the mode existed: 'top', under
    their old key 'gauges')."""
    given = traj.config.get("probes") or {}
    dim = traj.dim
    out = {}
    for _, field, _, _ in PROBE_SERIES:
        width = dim - 1 if field == "gauge" else dim
        points = given.get(field) if field != "gauge" else given.get("gauge",
                                                                     given.get("gauges"))
        out[field] = np.asarray(points or np.zeros((0, width)), float).reshape(-1, width)
    out["gauge_floor"], out["gauge_top"] = given.get("gauge_floor"), given.get("gauge_top")
    out["gauge_mode"] = given.get("gauge_mode", "wetted" if "gauge" in given else "top")
    return out


def has_probes(traj) -> bool:
    """Whether ``traj`` holds any probe or gauge series (``PROBE_SERIES``)."""
    names = set(traj.observable_names)
    return any(path in names for path, _, _, _ in PROBE_SERIES)


def _coords(values) -> str:
    return ", ".join(f"{v:.4g}" for v in values)


def probe_label(field: str, k: int, position, dim: int) -> str:
    """'P1 (3.215, 0.12) m', 'V2 (…) m' or 'G1 x = 0.5 m' (3D: 'G1 (x, z) = (…) m'): the
    ``k``-th probe of ``field`` ('pressure', 'velocity', 'gauge') and where it sits."""
    prefix = {f: p for _, f, p, _ in PROBE_SERIES}[field]
    if field == "gauge":
        where = (f"x = {position[0]:.4g}" if dim == 2
                 else f"(x, z) = ({_coords(position)})")
        return f"{prefix}{k + 1} {where} m"
    return f"{prefix}{k + 1} ({_coords(position)}) m"


def probes_plot(traj, out):
    """The probe and gauge series of ``traj`` over time as a PNG, one panel per kind:
    pressures (Pa), velocities (m/s: each component, one colour per probe) and water
    heights (m: the gauges' wetted lengths or highest wet points, as the legend's title
    says), each line labelled with its probe's position.
    Returns the path. ValueError if ``traj`` holds no probe series (``has_probes``)."""
    names = set(traj.observable_names)
    kinds = [k for k in PROBE_SERIES if k[0] in names]
    if not kinds:
        raise ValueError(f"{traj.path} holds no probe or gauge series: probe plots need a run "
                         "with [probes] in its scene (or --probe-pressure, "
                         "--probe-wall-pressure, --probe-velocity, --probe-gauge)")
    title = f"{traj.scenario.get('name', 'run')} {traj.dim}D: probes and gauges"
    series = [(k, *traj.observable(k[0])[1:]) for k in kinds]
    if not any(t.size for _, t, _ in series):
        return _no_observables(traj, out, title)
    plt = _plt()
    layout = probe_layout(traj)
    fig, axes = plt.subplots(len(kinds), 1, figsize=(7.5, 2.3 * len(kinds) + 0.6),
                             sharex=True, squeeze=False)
    axes = axes[:, 0]
    components = "xyz"[:traj.dim]
    for ax, ((_, field, _, ylabel), t, values) in zip(axes, series):
        values = np.asarray(values, float)
        positions = layout[field]
        n = values.shape[1] if values.ndim > 1 else 0
        for k in range(n):
            label = (probe_label(field, k, positions[k], traj.dim) if k < len(positions)
                     else f"{field} #{k + 1}")  # a file without the positions in its config
            if field == "velocity":  # (S, Q, D): one colour per probe, a style per component
                for d, style in zip(range(values.shape[2]), ("-", "--", ":")):
                    ax.plot(t, values[:, k, d], style, color=f"C{k % 10}", lw=0.9,
                            label=f"{label}: v_{components[d]}")
            else:
                ax.plot(t, values[:, k], color=f"C{k % 10}", lw=0.9, label=label)
        if field == "velocity":
            ax.axhline(0, color="0.5", lw=0.5)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        lines = len(ax.get_lines()) - (field == "velocity")
        # outside the axes: a dozen labels would hide the curves
        legend_title = (GAUGE_MODE_WORDS.get(layout["gauge_mode"], layout["gauge_mode"])
                        if field == "gauge" else None)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  ncol=1 + (lines - 1) // 12, frameon=False, title=legend_title,
                  title_fontsize=7)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title)
    return save_figure(fig, out)


class ProbeMarks:
    """Draws the probes and gauges of a trajectory onto its frames' axes (``draw_frame``):
    pressure probes as white circles, velocity probes as white triangles, labelled P1…,
    V1… as in ``probes_plot``; each gauge as a dashed vertical line from its floor to its
    top (labelled G1…) with a tick at the water height it read at the frame's step (its
    wetted length above the floor, in gauge mode 'wetted'). In 3D the
    points are seen along z like the particles; those outside the drawn slab are hollow,
    gauge lines outside it dotted. Without probes it draws nothing.

    The layout and the gauge series are read once (a movie draws many frames)."""

    # white with a black edge: visible on every colour of the map and on the grey walls,
    # and both are in a GIF's shared palette (a bright colour of a few pixels is not)
    STYLE = {"pressure": dict(marker="o", color="white"),
             "velocity": dict(marker="^", color="white")}

    def __init__(self, traj):
        self.traj = traj
        self.layout = layout = probe_layout(traj)
        self.gauge_steps = self.gauge_heights = None
        # what every frame shares, found once: the drawn slab (3D) and the gauges' extent
        self.z_range = slab(traj) if traj.dim == 3 else (None, None)
        self.floor, self.top = layout["gauge_floor"], layout["gauge_top"]
        if len(layout["gauge"]):
            lo, hi = extent(traj)
            self.floor = float(lo[1]) if self.floor is None else float(self.floor)
            self.top = float(hi[1]) if self.top is None else float(self.top)
            if "probes/gauge" in traj.observable_names:
                steps, _, heights = traj.observable("probes/gauge")
                self.gauge_steps, self.gauge_heights = np.asarray(steps), np.asarray(heights)

    def __bool__(self) -> bool:
        return any(len(self.layout[f]) for _, f, _, _ in PROBE_SERIES)

    def draw(self, ax, frame: dict) -> int:
        """Mark the probes on ``ax`` (a frame drawn by ``draw_frame``); ``frame``: that
        frame (its 'step' picks the gauges' readings). Returns the number of marks."""
        traj, layout = self.traj, self.layout
        if not self:
            return 0
        dim = traj.dim
        z_lo, z_hi = self.z_range
        text = dict(fontsize=7, textcoords="offset points", xytext=(4, 3),
                    bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.7))
        count = 0
        for field, style in self.STYLE.items():
            for k, pt in enumerate(layout[field]):
                inside = dim == 2 or z_lo <= pt[2] <= z_hi
                ax.plot(pt[0], pt[1], ls="none", ms=5, mew=0.8, mec="k", marker=style["marker"],
                        mfc=style["color"] if inside else "none", zorder=5)
                ax.annotate(probe_label(field, k, pt, dim).split()[0], (pt[0], pt[1]),
                            zorder=6, **text)
                count += 1
        floor, top = self.floor, self.top
        reading = None
        if self.gauge_steps is not None and self.gauge_steps.size:
            # the readings of the step nearest the frame's (frame 0: before the first step)
            reading = self.gauge_heights[int(np.argmin(np.abs(self.gauge_steps
                                                              - frame.get("step", 0))))]
        for k, g in enumerate(layout["gauge"]):
            inside = dim == 2 or z_lo <= g[1] <= z_hi
            ax.plot([g[0], g[0]], [floor, top], "--" if inside else ":", color="k", lw=0.7,
                    zorder=4)
            ax.annotate(f"G{k + 1}", (g[0], top), zorder=6, **text)
            if reading is not None:
                y = floor + float(reading[k])
                ax.plot(g[0], y, ls="none", marker="_", ms=9, mew=1.5, color="k", zorder=5)
            count += 1
        return count


def front_history(traj):
    """Dam break: (T, Z) of the stored frames, non-dimensional as in Martin & Moyce."""
    a = traj.geometry["column_width"]
    g = float(np.linalg.norm(traj.params["gravity"]))
    dx = traj.config["dx"]
    T = traj.times * math.sqrt(2.0 * g / a)
    Z = np.array([surge_front(traj.frame(i)["position"], dx) / a for i in range(traj.n_frames)])
    return T, Z


def surge_front_plot(traj, out, extra: dict | None = None):
    """Dam break: front Z(T) of the run (and ``extra`` label → (T, Z)) vs Martin & Moyce."""
    plt = _plt()
    ref = martin_moyce()
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(ref[:, 0], ref[:, 1], "ko", label="Martin & Moyce 1952")
    T, Z = front_history(traj)
    ax.plot(T, Z, "-", label=f"jaxsph dx={traj.config['dx']:g} m")
    for label, (t, z) in (extra or {}).items():
        ax.plot(t, z, "--", label=label)
    ax.set_xlabel("T = t √(2g/a)")
    ax.set_ylabel("Z = z / a")
    ax.set_xlim(0, max(3.5, float(T.max()) if T.size else 3.5))
    ax.legend()
    ax.grid(alpha=0.3)
    return save_figure(fig, out)


def wheel_plot(traj, out):
    """Waterwheel: angular velocity ω(t) and the fluid's torque τ(t) (total, pressure,
    viscous) as a two-panel PNG; returns the path."""
    if not traj.has_wheel:
        raise ValueError(f"{traj.path} has no wheel: wheel plots need a waterwheel trajectory")
    plt = _plt()
    _, t, omega = traj.observable("wheel/angular_velocity")
    if not t.size:
        return _no_observables(traj, out, "waterwheel: angular velocity and torque of the fluid")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    a1.plot(t, omega, "C0")
    a1.set_ylabel("ω [rad/s]")
    a1.axhline(0, color="0.5", lw=0.5)
    a1.grid(alpha=0.3)
    unit = "N·m/m" if traj.dim == 2 else "N·m"
    for name, style in (("torque", "k-"), ("torque_pressure", "C1--"), ("torque_viscous", "C2:")):
        _, tt, v = traj.observable(f"wheel/{name}")
        a2.plot(tt, v, style, lw=0.8, label=name.replace("_", " "))
    a2.set_ylabel(f"torque [{unit}]")
    a2.set_xlabel("t [s]")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    a1.set_title("waterwheel: angular velocity and torque of the fluid")
    return save_figure(fig, out)


def observables_plot(traj, out):
    """Per-step diagnostics as a PNG: density error (mean and max, %), kinetic energy and
    pressure iterations over time, plus ω(t) and the fluid's torque with a wheel. A file
    without any (a run that ended before its first step) gets a picture that says so."""
    plt = _plt()
    title = f"{traj.scenario.get('name', 'run')} {traj.dim}D: per-step diagnostics"
    _, t, mean = traj.observable("density_error_mean")
    if not t.size:
        return _no_observables(traj, out, title)
    rows = 4 if traj.has_wheel else 2
    fig, axes = plt.subplots(rows, 1, figsize=(6.5, 2.0 * rows + 0.6), sharex=True)
    _, _, peak = traj.observable("density_error_max")
    axes[0].semilogy(t, np.maximum(100 * mean, 1e-6), label="mean")
    axes[0].semilogy(t, np.maximum(100 * peak, 1e-6), lw=0.6, label="max")
    axes[0].set_ylabel("density error [%]")
    axes[0].legend(fontsize=8)
    _, _, ke = traj.observable("kinetic_energy")
    axes[1].plot(t, ke, "C2")
    axes[1].set_ylabel("kinetic energy [J" + ("/m]" if traj.dim == 2 else "]"))
    if traj.has_wheel:
        _, tw, omega = traj.observable("wheel/angular_velocity")
        _, _, torque = traj.observable("wheel/torque")
        axes[2].plot(tw, omega, "C0")
        axes[2].set_ylabel("ω [rad/s]")
        axes[3].plot(tw, torque, "k", lw=0.7)
        axes[3].set_ylabel("torque [N·m" + ("/m]" if traj.dim == 2 else "]"))
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(title)
    return save_figure(fig, out)


#: What a diagnostics picture of a file without per-step observables says.
NO_OBSERVABLES = "no observables recorded"


def _no_observables(traj, out, title):
    """A picture with ``title`` that says the file holds no per-step observables (instead
    of empty axes); returns the path."""
    fig, ax = _plt().subplots(figsize=(6.5, 2.2))
    ax.axis("off")
    n = traj.n_frames
    ax.text(0.5, 0.5, f"{NO_OBSERVABLES}: {Path(traj.path).name} holds {n} frame"
            f"{'' if n == 1 else 's'} and no per-step values\n(its run ended before it "
            "recorded a step)",
            ha="center", va="center", transform=ax.transAxes)
    ax.set_title(title)
    return save_figure(fig, out)


#: Frames per second a movie may have: GIF frame delays are whole hundredths of a second.
MAX_FPS = {".gif": 100, ".mp4": 1000}


def check_movie(out, fps=15, *, overwrite: bool = False, flag: str = "--out") -> Path:
    """``Path(out)`` if an animation can be written there at ``fps``, else ValueError (or
    OSError) saying what to change: a .gif or .mp4 name, ffmpeg for .mp4, a writable
    folder, 0 < fps ≤ ``MAX_FPS``, and — unless ``overwrite`` — no file there already
    (FileExistsError; an empty one does not count). Checked before anything is drawn (or
    run). ``flag``: the command-line option the message names for the file (``--out`` of
    ``jaxsph render``, ``--movie`` of ``jaxsph run``)."""
    from ..io.exporters import check_writable

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in MAX_FPS:
        raise ValueError(f"animation {out}: use a .gif or .mp4 file name")
    try:
        ok = (not isinstance(fps, bool) and math.isfinite(float(fps))
              and 0 < float(fps) <= MAX_FPS[suffix])
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"fps={fps!r} is invalid: frames per second must be a number > 0 and "
                         f"≤ {MAX_FPS[suffix]} for a {suffix} movie")
    if suffix == ".mp4" and not _ffmpeg_available():
        raise ValueError("writing .mp4 needs ffmpeg: pip install imageio-ffmpeg "
                         "(or jaxsph[movie]), or write a .gif instead")
    out = check_writable(out, "animation")
    if not overwrite and out.is_file() and out.stat().st_size > 0:
        raise FileExistsError(f"{out} exists ({out.stat().st_size} bytes): pass --overwrite "
                              f"(overwrite=True) or choose another {flag}")
    return out


def _ffmpeg_available() -> bool:
    import matplotlib.animation as animation

    plt = _plt()
    try:
        import imageio_ffmpeg
        plt.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):  # not installed, or its binary is missing
        pass
    return animation.FFMpegWriter.isAvailable()


def gif_writer(fps: float, colors: int = 128):
    """A matplotlib movie writer for GIFs whose frames share one palette, not dithered.

    Pillow's default (a palette per frame, Floyd–Steinberg dithering) fills the flat
    background and the colour map with noise that GIF's LZW compression cannot shrink and
    that flickers from frame to frame; one adaptive palette of ``colors`` colours taken from
    the middle frame (whose colour range is the movie's) without dithering makes files about
    a third smaller and steady.
    """
    import matplotlib.animation as animation
    from PIL import Image

    class PaletteGifWriter(animation.AbstractMovieWriter):
        def setup(self, fig, outfile, dpi=None):
            super().setup(fig, outfile, dpi=dpi)
            self._frames = []

        def grab_frame(self, **savefig_kwargs):
            buf = io.BytesIO()
            self.fig.savefig(buf, **{**savefig_kwargs, "format": "rgba", "dpi": self.dpi})
            w, h = self.frame_size
            self._frames.append(Image.frombuffer("RGBA", (w, h), buf.getbuffer(), "raw",
                                                 "RGBA", 0, 1).convert("RGB"))

        def finish(self):
            palette = self._frames[len(self._frames) // 2].quantize(
                colors=colors, dither=Image.Dither.NONE)
            frames = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in self._frames]
            frames[0].save(self.outfile, save_all=True, append_images=frames[1:],
                           duration=round(1000 / self.fps), loop=0, optimize=True)

    return PaletteGifWriter(fps=fps)


def _publish(part: Path, out: Path, overwrite: bool) -> None:
    """Move the finished ``part`` onto ``out``; without ``overwrite`` never onto a file
    that appeared there meanwhile (a hard link fails if ``out`` exists)."""
    if not overwrite:
        try:
            os.link(part, out)
            return
        except FileExistsError:
            if out.stat().st_size > 0:
                raise FileExistsError(f"{out} exists (written while this movie was drawn): "
                                      "pass --overwrite (overwrite=True) or choose another "
                                      "--out") from None
        except OSError:  # no hard links on this file system
            pass
    os.replace(part, out)


def animate(traj, out, color_by: str = "speed", fps: int = 15, max_frames: int = 120,
            progress: bool = False, frames=None, dpi: int = 90, overwrite: bool = False):
    """Write an animation of the stored frames: ``.gif`` (Pillow, always available) or
    ``.mp4`` (needs ffmpeg: ``pip install imageio-ffmpeg`` or one on PATH), with a colour bar
    (``COLOR_BY``: speed in m/s by default) and the probes marked (``ProbeMarks``). Returns
    the path.

    An existing ``out`` is replaced only with ``overwrite`` (else FileExistsError, before
    anything is drawn).

    ``frames``: frame indices to show, as for ``jaxsph.io.exporters.parse_frames`` (default:
    up to ``max_frames`` spread evenly over the run's time, ``frames_in_time``). ``fps``: frames per second, 0 < fps ≤
    ``MAX_FPS``. ``dpi``: pixels per inch of the 7-inch-wide figure (90: 630 pixels wide).
    Every argument is checked before the first frame is drawn.
    """
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)) or not 10 <= dpi <= 600:
        raise ValueError(f"dpi={dpi!r} must be a whole number from 10 to 600")
    from ..io.exporters import parse_frames

    if color_by not in COLOR_BY:
        raise ValueError(f"color_by={color_by!r}: choose one of {list(COLOR_BY)}")
    import matplotlib.animation as animation
    from tqdm.auto import tqdm

    out = check_movie(out, fps, overwrite=overwrite)
    fps = float(fps)
    if traj.n_frames == 0:
        raise ValueError(f"{traj.path} holds no frames to animate")
    if frames is None:
        if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) \
                or max_frames < 1:
            raise ValueError(f"max_frames={max_frames!r} must be a whole number ≥ 1")
        idx = frames_in_time(traj.times, max_frames)
    else:
        idx = np.asarray(parse_frames(frames, traj.n_frames), int)
    plt = _plt()
    if out.suffix.lower() == ".gif":
        writer = gif_writer(fps)
    else:
        # H.264 in yuv420p needs even pixel sizes; the figure's follow the tank's aspect.
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=[
            "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p"])
    lo, hi = extent(traj)
    aspect = (hi[1] - lo[1] + 1e-9) / (hi[0] - lo[0] + 1e-9)
    # 7 inches wide; the colour bar takes about a seventh of it, so the picture's height
    # follows the narrower axes (a wide tank gets no empty band above and below)
    fig, ax = plt.subplots(figsize=(7, max(2.5, 6 * aspect + 0.8)))
    vmax = None
    if color_by == "pressure":
        vmax = float(np.max(traj.frame(int(idx[len(idx) // 2]))["pressure"])) or 1.0
    if color_by == "speed":
        last = traj.frame(int(idx[len(idx) // 2]))
        vmax = float(np.linalg.norm(last["velocity"], axis=1).max()) or 1.0
    # One colour bar for the whole movie: every frame is drawn on the same fixed scale (the
    # middle frame's top), so the bar is made from that scale, not from a frame's scatter
    # (``ax.clear()`` removes those).
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    vmin, vtop = colour_limits(traj, color_by, vmax)
    fig.colorbar(ScalarMappable(Normalize(vmin, vtop), cmap="viridis"), ax=ax,
                 label=COLOR_BY[color_by], fraction=0.05, pad=0.02)
    marks = ProbeMarks(traj)
    out.parent.mkdir(parents=True, exist_ok=True)
    # written aside and moved onto ``out`` when complete: a movie that fails half-way
    # (a full disk, Ctrl-C) leaves the one it was to replace as it was
    part = out.with_name(f".{out.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}{out.suffix}")
    try:
        with writer.saving(fig, str(part), dpi=dpi):
            for i in tqdm(idx, desc="animate", unit="frame", disable=not progress):
                ax.clear()
                fr = traj.frame(int(i))
                draw_frame(ax, traj, int(i), color_by=color_by, vmax=vmax, frame=fr)
                marks.draw(ax, fr)
                writer.grab_frame()
        _publish(part, out, overwrite)
    finally:
        plt.close(fig)
        part.unlink(missing_ok=True)
    return out
