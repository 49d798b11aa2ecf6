"""Figures of simulation results: time series, 3D path, animation (GIF).

All functions take a :class:`~ionocraft.simulation.core.SimulationResult`,
return the matplotlib figure (or write the GIF) and, given a path, write the
file atomically (a temporary sibling renamed into place).  matplotlib is
imported lazily with the non-interactive Agg canvas; the GIF uses
matplotlib's Pillow writer (no ffmpeg).
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..errors import ParameterError
from ..states import STATE_NAMES

__all__ = ["plot_time_series", "plot_path_3d", "animate"]


def _figure(**kwargs):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path):
    from ..outputs import atomic_write

    if path is None:
        return
    ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
    if ext not in ("png", "pdf", "svg"):
        raise ParameterError(f"figure file must end in .png, .pdf or .svg, got {os.fspath(path)!r}")
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format=ext))


def _check_vehicle(result, vehicle):
    if not 0 <= int(vehicle) < result.n_vehicles:
        raise ParameterError(f"vehicle index {vehicle} out of range (0..{result.n_vehicles - 1})")
    return int(vehicle)


def plot_time_series(result, path=None, vehicle=0):
    """States and thrusts against time, with the reference and the thrust limits drawn.

    Parameters
    ----------
    result : SimulationResult
    path : str or os.PathLike, optional
        Write the figure there (.png, .pdf or .svg).
    vehicle : int, optional
        Which simulated vehicle (default 0).

    Returns
    -------
    matplotlib.figure.Figure
    """
    i = _check_vehicle(result, vehicle)
    t = result.time
    x = result.states[i]
    ref = result.reference[i]
    fig = _figure(figsize=(10, 9), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    for name, style in (("x", "C0"), ("y", "C1"), ("z", "C2")):
        j = STATE_NAMES.index(name)
        axes[0].plot(t, x[:, j], style, label=name)
        axes[0].axhline(ref[j], color=style, ls=":", lw=0.8)
    axes[0].set_ylabel("position (m)")
    axes[0].legend(loc="upper right", ncol=3, fontsize=8)
    for name, style in (("pitch", "C0"), ("roll", "C1"), ("yaw", "C2")):
        j = STATE_NAMES.index(name)
        axes[1].plot(t, np.degrees(x[:, j]), style, label=name)
        axes[1].axhline(math.degrees(ref[j]), color=style, ls=":", lw=0.8)
    axes[1].set_ylabel("attitude (deg)")
    axes[1].legend(loc="upper right", ncol=3, fontsize=8)
    for name, style in (("pitch_dot", "C0"), ("roll_dot", "C1"), ("yaw_dot", "C2")):
        axes[2].plot(t, x[:, STATE_NAMES.index(name)], style, label=name)
    axes[2].set_ylabel("rates (rad/s)")
    axes[2].legend(loc="upper right", ncol=3, fontsize=8)
    limits = result.thrust_limits[i]
    scale, unit = (1e3, "mN") if np.nanmax(np.abs(limits[np.isfinite(limits)]), initial=0) < 0.1 else (1.0, "N")
    for j, name in enumerate(result.input_names):
        color = f"C{j % 10}"
        axes[3].plot(t, result.thrust_applied[i, :, j] * scale, color=color, label=f"{name} applied")
        axes[3].plot(t, result.thrust_commanded[i, :, j] * scale, color=color, ls="--", lw=0.7)
    for lo, hi in limits:
        for value in (lo, hi):
            if np.isfinite(value):
                axes[3].axhline(value * scale, color="k", ls=":", lw=0.8)
    axes[3].set_ylabel(f"thrust ({unit})\n(dashed: commanded)")
    axes[3].set_xlabel("time (s)")
    axes[3].legend(loc="upper right", ncol=min(4, len(result.input_names)), fontsize=8)
    fig.suptitle(f"{result.vehicle_names[i]}: {result.scenario} ({result.model}, {result.method}), "
                 f"{result.stop_reason[i]}", fontsize=10)
    _save(fig, path)
    return fig


def plot_path_3d(result, path=None, max_vehicles=50):
    """3D path of the simulated vehicles (start o, end x, reference *).

    Parameters
    ----------
    result : SimulationResult
    path : str or os.PathLike, optional
        Write the figure there.
    max_vehicles : int, optional
        Draw at most this many vehicles (default 50).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _figure(figsize=(7, 6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ix, iy, iz = (STATE_NAMES.index(n) for n in ("x", "y", "z"))
    for i in range(min(result.n_vehicles, int(max_vehicles))):
        x = result.states[i]
        ok = np.all(np.isfinite(x), axis=1)
        ax.plot(x[ok, ix], x[ok, iy], x[ok, iz], lw=1.0 if result.n_vehicles == 1 else 0.6)
        if ok.any():
            ax.scatter(*x[ok][0, [ix, iy, iz]], marker="o", s=15)
            ax.scatter(*x[ok][-1, [ix, iy, iz]], marker="x", s=20)
    ref = result.reference[0]
    ax.scatter(ref[ix], ref[iy], ref[iz], marker="*", s=60, color="k")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{result.vehicle_names[0]}: {result.scenario}, {result.n_vehicles} vehicle(s)", fontsize=10)
    _save(fig, path)
    return fig


def animate(result, vehicle_model, path, vehicle=0, fps=25, max_frames=200, arm_scale=None):
    """Write a GIF of one simulated vehicle: body, thrust vectors and path.

    Parameters
    ----------
    result : SimulationResult
    vehicle_model : Vehicle
        The vehicle's geometry (thruster positions and directions) to draw.
    path : str or os.PathLike
        Output file, ending in .gif.
    vehicle : int, optional
        Which simulated vehicle (default 0).
    fps : int, optional
        Frames per second of the GIF (default 25).
    max_frames : int, optional
        At most this many frames, evenly spaced in time (default 200).
    arm_scale : float, optional
        Drawing scale of the body relative to its real size; default so the
        body spans about a fifth of the path's extent.

    Returns
    -------
    str
        The path written.
    """
    from matplotlib.animation import PillowWriter

    from ..outputs import atomic_write
    from ..dynamics import rotation_body_to_world

    if not os.fspath(path).lower().endswith(".gif"):
        raise ParameterError(f"animation file must end in .gif, got {os.fspath(path)!r}")
    i = _check_vehicle(result, vehicle)
    x = result.states[i]
    ok = np.where(np.all(np.isfinite(x), axis=1))[0]
    if ok.size == 0:
        raise ParameterError("nothing to animate: the run has no finite state")
    frames = ok[np.unique(np.linspace(0, ok.size - 1, min(int(max_frames), ok.size)).astype(int))]
    ix, iy, iz = (STATE_NAMES.index(n) for n in ("x", "y", "z"))
    pos = x[:, [ix, iy, iz]]
    lo = np.nanmin(pos[ok], axis=0)
    hi = np.nanmax(pos[ok], axis=0)
    span = max(float(np.max(hi - lo)), 1e-3)
    arms = np.array([t.position for t in vehicle_model.thrusters])
    size = max(float(np.max(np.linalg.norm(arms, axis=1))), 1e-6)
    scale = arm_scale if arm_scale is not None else 0.2 * span / size
    dirs = np.array([t.direction for t in vehicle_model.thrusters])
    centre = (lo + hi) / 2
    half = span / 2 + scale * size * 1.5
    limits = result.thrust_limits[i][:, 1]
    fmax = np.max(limits[np.isfinite(limits)]) if np.any(np.isfinite(limits)) else np.nanmax(result.thrust_applied[i])

    fig = _figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")

    def draw(k):
        ax.cla()
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.plot(pos[ok[0]:k + 1, 0], pos[ok[0]:k + 1, 1], pos[ok[0]:k + 1, 2], color="0.6", lw=0.8)
        rot = rotation_body_to_world(x[k, STATE_NAMES.index("pitch")], x[k, STATE_NAMES.index("roll")],
                                     x[k, STATE_NAMES.index("yaw")])
        p = pos[k]
        tips = p + scale * arms @ rot.T
        for j, tip in enumerate(tips):
            ax.plot([p[0], tip[0]], [p[1], tip[1]], [p[2], tip[2]], color="k", lw=2)
            thrust = result.thrust_applied[i, k, j]
            if np.isfinite(thrust) and fmax > 0:
                arrow = tip + (scale * size * 0.8 * thrust / fmax) * (rot @ dirs[j])
                ax.plot([tip[0], arrow[0]], [tip[1], arrow[1]], [tip[2], arrow[2]], color=f"C{j % 10}", lw=2)
        ax.set_title(f"{result.vehicle_names[i]} {result.scenario}: t = {result.time[k]:.3f} s", fontsize=9)

    def write(tmp):
        writer = PillowWriter(fps=int(fps))
        with writer.saving(fig, tmp, dpi=80):
            for k in frames:
                draw(k)
                writer.grab_frame()

    atomic_write(path, write)
    return os.fspath(path)
