"""Figures of simulation results: time series, 3D path, animation (GIF).

All functions take a :class:`~ionocraft.simulation.core.SimulationResult`,
return the matplotlib figure (or write the GIF) and, given a path, write the
file atomically through :func:`ionocraft.io.outputs.save_figure` (the format
from the extension: any that matplotlib writes) with the provenance record
of the run embedded (``result.provenance`` when the result has one, or the
`provenance` argument).  matplotlib is imported lazily with the
non-interactive Agg canvas; the GIF is rendered by blitting onto one figure
and written by Pillow (no ffmpeg), with the provenance as its comment.

Every axis carries its unit.  An axis whose values barely change (rounding
noise of 1e-14 m on a planar path) is given a minimum span so it shows a
flat line, not magnified noise; the 3D path has the same scale on its
three axes.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .. import __version__
from ..errors import ParameterError
from ..io.outputs import (
    atomic_write,
    check_output_path,
    figure_formats,
    provenance_json,
    save_figure,
)
from ..model.airframe import rotation_body_to_world
from ..model.states import STATE_NAMES
from ..units import display_unit, scale_axis
from .quaternion import tilt_angle

__all__ = ["plot_time_series", "plot_path_3d", "animate", "frame_indices"]

#: Smallest span shown on an axis, relative to the largest magnitude it shows.
MIN_RELATIVE_SPAN = 1e-6
_POSITION_FLOOR = 1e-6     # m: smallest span of a position axis
_ANGLE_FLOOR = 1e-3        # deg
_RATE_FLOOR = 1e-5         # rad/s


def _figure(**kwargs):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _record(result, provenance):
    return provenance if provenance is not None else getattr(result, "provenance", None)


def _check(path):
    if path is None:
        return

    check_output_path(path, "figure", figure_formats())


def _save(fig, path, record=None):
    if path is None:
        return
    save_figure(fig, path, record, dpi=120, option="figure")


def _check_vehicle(result, vehicle):
    if not 0 <= int(vehicle) < result.n_vehicles:
        raise ParameterError(f"vehicle index {vehicle} out of range (0..{result.n_vehicles - 1})")
    return int(vehicle)


def _min_span(ax, values, floor, axis="y"):
    """Widen an axis to at least ``max(floor, MIN_RELATIVE_SPAN * largest |value|)`` around its data."""
    arr = np.asarray(values, dtype=float).ravel()
    arr = arr[np.isfinite(arr)]
    if not arr.size:
        return
    lo, hi = float(arr.min()), float(arr.max())
    need = max(float(floor), MIN_RELATIVE_SPAN * float(np.max(np.abs(arr))))
    if hi - lo < need:
        mid = 0.5 * (lo + hi)
        getattr(ax, f"set_{axis}lim")(mid - 0.55 * need, mid + 0.55 * need)


def _active_until(t, channels):
    """Last time any channel is more than 2 % of its range away from its final value."""
    end = float(t[0])
    for signal, floor in channels:
        sig = np.asarray(signal, dtype=float)
        fin = np.flatnonzero(np.isfinite(sig))
        if fin.size < 2:
            continue
        values = sig[fin]
        spread = float(np.ptp(values))
        if spread <= floor:
            continue
        moving = np.flatnonzero(np.abs(values - values[-1]) > 0.02 * spread)
        if moving.size:
            end = max(end, float(t[fin[moving[-1]]]))
    return end


def plot_time_series(result, path=None, vehicle=0, provenance=None, time_window="auto"):
    """States and thrusts against time, with the reference and the thrust limits drawn.

    Parameters
    ----------
    result : SimulationResult
    path : str or os.PathLike, optional
        Write the figure there (any format matplotlib writes).
    vehicle : int, optional
        Which simulated vehicle (default 0).
    provenance : dict, optional
        Provenance record embedded in the file (default
        ``result.provenance`` when the result has one).
    time_window : 'auto', None or (float, float), optional
        Time range shown: ``'auto'`` (default) zooms on the motion when it
        ends before 40 % of the run (up to 1.5 times the last time a signal
        is more than 2 % of its range from its final value; the title says
        so), None shows the whole run, a pair shows that range (s).

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check(path)
    i = _check_vehicle(result, vehicle)
    t = result.time
    x = result.states[i]
    ref = result.reference[i]
    fig = _figure(figsize=(10, 8.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    pos = [x[:, STATE_NAMES.index(n)] for n in ("x", "y", "z")]
    for name, style, values in zip(("x", "y", "z"), ("C0", "C1", "C2"), pos):
        j = STATE_NAMES.index(name)
        axes[0].plot(t, values, style, label=name)
        axes[0].axhline(ref[j], color=style, ls=":", lw=0.8)
    shown = np.r_[np.ravel(pos), ref[[STATE_NAMES.index(n) for n in ("x", "y", "z")]]]
    factor, unit = display_unit("m", shown)
    axes[0].set_ylabel(f"position ({unit})")
    scale_axis(axes[0].yaxis, factor)
    _min_span(axes[0], shown, _POSITION_FLOOR)
    axes[0].legend(loc="upper right", ncol=3, fontsize=9)
    att, att_ref = [], []
    for name, style in (("pitch", "C0"), ("roll", "C1"), ("yaw", "C2")):
        j = STATE_NAMES.index(name)
        att.append(np.degrees(x[:, j]))
        att_ref.append(math.degrees(ref[j]))
        axes[1].plot(t, att[-1], style, label=name)
        axes[1].axhline(att_ref[-1], color=style, ls=":", lw=0.8)
    if result.attitude is not None:
        # the quaternion model: the tilt from upright (no singular attitude), and body rates, since the
        # Euler-angle rates are unbounded at pitch +-90 deg
        tilt = np.degrees(tilt_angle(result.attitude[i, :, :4]))
        att.append(tilt)
        axes[1].plot(t, tilt, "k", lw=1.0, label="tilt")
    axes[1].set_ylabel("attitude (deg)")
    _min_span(axes[1], np.r_[np.ravel(att), att_ref], _ANGLE_FLOOR)
    axes[1].legend(loc="upper right", ncol=4 if result.attitude is not None else 3, fontsize=9)
    rates = []
    if result.attitude is not None:
        for k, (name, style) in enumerate((("roll_rate_body", "C1"), ("pitch_rate_body", "C0"),
                                           ("yaw_rate_body", "C2"))):
            rates.append(result.attitude[i, :, 4 + k])
            axes[2].plot(t, rates[-1], style, label=name)
        axes[2].set_ylabel("body rates (rad/s)")
    else:
        for name, style in (("pitch_dot", "C0"), ("roll_dot", "C1"), ("yaw_dot", "C2")):
            rates.append(x[:, STATE_NAMES.index(name)])
            axes[2].plot(t, rates[-1], style, label=name)
        axes[2].set_ylabel("angular rates (rad/s)")
    _min_span(axes[2], np.ravel(rates), _RATE_FLOOR)
    axes[2].legend(loc="upper right", ncol=3, fontsize=9)
    limits = result.thrust_limits[i]
    finite = limits[np.isfinite(limits)]
    scale, unit = (1e3, "mN") if np.nanmax(np.abs(finite), initial=0) < 0.1 else (1.0, "N")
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
    axes[3].legend(loc="upper right", ncol=min(4, len(result.input_names)), fontsize=9)
    note = ""
    finite_t = t[np.all(np.isfinite(x), axis=1)]
    if time_window == "auto" and finite_t.size > 2:
        t0, t1 = float(t[0]), float(finite_t[-1])
        channels = ([(p, _POSITION_FLOOR) for p in pos] + [(np.radians(a), 1e-5) for a in att]
                    + [(r, _RATE_FLOOR) for r in rates]
                    + [(result.thrust_applied[i, :, j], 1e-3 * max(float(np.max(np.abs(finite), initial=0)), 1e-12))
                       for j in range(result.thrust_applied.shape[2])])
        active = _active_until(t, channels)
        if active - t0 < 0.4 * (t1 - t0):
            right = min(t1, t0 + max(1.5 * (active - t0), 20 * float(result.dt)))
            axes[3].set_xlim(t0, right)
            note = f"\nshown: t ≤ {right:.3g} s of {t1:.3g} s (steady afterwards)"
    elif time_window not in ("auto", None):
        lo_t, hi_t = (float(v) for v in time_window)
        if not hi_t > lo_t:
            raise ParameterError(f"time_window must be (start, stop) with stop > start, got {time_window!r}")
        axes[3].set_xlim(lo_t, hi_t)
        note = f"\nshown: {lo_t:.3g} s ≤ t ≤ {hi_t:.3g} s"
    # a gust's interval shaded on every axis (the run's distinct gusts, from its provenance)
    gusts = ((result.provenance or {}).get("settings") or {}).get("gust") or []
    for g in gusts:
        for ax in axes:
            ax.axvspan(g["start_s"], g["start_s"] + g["duration_s"], color="0.88", lw=0, zorder=0)
    if gusts:
        peaks = ", ".join(f"{math.hypot(*g['velocity_m_per_s']):.3g} m/s" for g in gusts)
        note += f"\nshaded: {gusts[0]['shape']} gust ({peaks} peak)"
    fig.suptitle(f"{result.vehicle_names[i]}: {result.scenario} ({result.model}, {result.method}), "
                 f"{result.stop_reason[i]}" + note, fontsize=11)
    _save(fig, path, _record(result, provenance))
    return fig


def _equal_box(points, floor=_POSITION_FLOOR):
    """Centre and half-width of a cube holding `points` (n, 3): equal scale on the three axes."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not pts.size:
        return np.zeros(3), floor
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    half = 0.5 * float(np.max(hi - lo))
    half = max(half * 1.05, 0.5 * floor, 0.5 * MIN_RELATIVE_SPAN * float(np.max(np.abs(pts))))
    return 0.5 * (lo + hi), half


def plot_path_3d(result, path=None, max_vehicles=50, provenance=None):
    """3D path of the simulated vehicles (start ``o``, end ``x``, reference ``*``), equal scale on the three axes.

    Parameters
    ----------
    result : SimulationResult
    path : str or os.PathLike, optional
        Write the figure there (any format matplotlib writes).
    max_vehicles : int, optional
        Draw at most this many vehicles (default 50).
    provenance : dict, optional
        Provenance record embedded in the file (default
        ``result.provenance`` when the result has one).

    Returns
    -------
    matplotlib.figure.Figure
        The three axes have the same span (the largest extent of the
        paths), so a planar path looks planar.
    """
    _check(path)
    fig = _figure(figsize=(7, 6.4), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ix, iy, iz = (STATE_NAMES.index(n) for n in ("x", "y", "z"))
    drawn = []
    n = min(result.n_vehicles, int(max_vehicles))
    for i in range(n):
        x = result.states[i]
        ok = np.all(np.isfinite(x), axis=1)
        ax.plot(x[ok, ix], x[ok, iy], x[ok, iz], lw=1.2 if result.n_vehicles == 1 else 0.6)
        if ok.any():
            drawn.append(x[ok][:, [ix, iy, iz]])
            ax.scatter(*x[ok][0, [ix, iy, iz]], marker="o", s=18, color="C2", depthshade=False)
            ax.scatter(*x[ok][-1, [ix, iy, iz]], marker="x", s=24, color="C3", depthshade=False)
    ref = result.reference[0]
    ax.scatter(ref[ix], ref[iy], ref[iz], marker="*", s=80, color="k", depthshade=False)
    centre, half = _equal_box(np.vstack(drawn + [ref[[ix, iy, iz]][None, :]]))
    factor, unit = display_unit("m", np.abs(centre) + half)
    for k, (axis, name) in enumerate(((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z"))):
        getattr(ax, f"set_{name}lim")(centre[k] - half, centre[k] + half)
        getattr(ax, f"set_{name}label")(f"{name} ({unit})")
        scale_axis(axis, factor)
    ax.set_box_aspect((1, 1, 1))
    n_more = result.n_vehicles - n
    ax.set_title(f"{result.vehicle_names[0]}: {result.scenario}, {result.n_vehicles} vehicle(s)"
                 + (f" ({n_more} not drawn)" if n_more > 0 else "")
                 + "\no start, x end, * reference; equal scale on x, y, z", fontsize=10)
    _save(fig, path, _record(result, provenance))
    return fig


# --------------------------------------------------------------------------- animation

def _nice_factor(value):
    """The 1-2-5 number at or above `value` (>= 1)."""
    if value <= 1:
        return 1.0
    exp = math.floor(math.log10(value))
    for m in (1, 2, 5, 10):
        if m * 10 ** exp >= value:
            return float(m * 10 ** exp)
    return float(10 ** (exp + 1))


def _body_scale(span, body, arm_scale=None):
    """Drawing scale of the body: 1 (true scale) unless it would be under a tenth of the view.

    Parameters
    ----------
    span : float
        Largest extent of the path (m).
    body : float
        Largest thruster distance from the centre of mass (m).
    arm_scale : float, optional
        Given scale (returned after checking).

    Returns
    -------
    float

    >>> _body_scale(0.003, 0.01), _body_scale(2.0, 0.01)
    (1.0, 50.0)
    """
    if arm_scale is not None:
        scale = float(arm_scale)
        if not (np.isfinite(scale) and scale > 0):
            raise ParameterError(f"arm_scale must be > 0, got {arm_scale}")
        return scale
    true_half = 0.5 * span + 1.6 * body
    return 1.0 if body >= 0.1 * true_half else _nice_factor(0.2 * span / body)


def frame_indices(result, vehicle=0, max_frames=200, idle_share=0.25, view=None, thrust_scale=None):
    """Sample indices of an animation's frames, spaced evenly in a measure of visible motion.

    The measure adds, between samples, the displacement over the view's
    half-width, the change of (pitch, roll, yaw) in rad, and half the change
    of the thrusts over the largest thrust limit: its arc length.  A share
    `idle_share` of the frames is spaced evenly in time so quiet stretches
    still move on.  A 0.1 s yaw turn in a 6 s run then gets most frames.

    Parameters
    ----------
    result : SimulationResult
    vehicle : int, optional
    max_frames : int, optional
        At most this many frames (default 200).
    idle_share : float, optional
        Weight of elapsed time in the spacing, 0 to 1 (default 0.25).
    view : float, optional
        Half-width of the view (m); default the half-extent of the path (at
        least 1 mm).
    thrust_scale : float, optional
        Thrust (N) of a full-length arrow; default the largest finite limit.

    Returns
    -------
    numpy.ndarray of int
        Increasing sample indices, the first and last finite samples included.
    """
    if not 0.0 <= float(idle_share) <= 1.0:
        raise ParameterError(f"idle_share must be between 0 and 1, got {idle_share}")
    i = _check_vehicle(result, vehicle)
    x = result.states[i]
    ok = np.flatnonzero(np.all(np.isfinite(x), axis=1))
    if ok.size == 0:
        raise ParameterError("nothing to animate: the run has no finite state")
    n = max(2, min(int(max_frames), ok.size))
    if ok.size <= n:
        return ok
    ix = [STATE_NAMES.index(s) for s in ("x", "y", "z")]
    ia = [STATE_NAMES.index(s) for s in ("pitch", "roll", "yaw")]
    pos = x[ok][:, ix]
    if view is None:
        view = max(0.5 * float(np.max(np.ptp(pos, axis=0))), 1e-3)
    thrust = np.nan_to_num(result.thrust_applied[i, ok], nan=0.0)
    if thrust_scale is None:
        lim = result.thrust_limits[i][:, 1]
        lim = lim[np.isfinite(lim)]
        thrust_scale = float(lim.max()) if lim.size else float(np.max(np.abs(thrust), initial=0.0))
    step = (np.linalg.norm(np.diff(pos, axis=0), axis=1) / view
            + np.linalg.norm(np.diff(x[ok][:, ia], axis=0), axis=1))
    if thrust_scale > 0:
        step = step + 0.5 * np.linalg.norm(np.diff(thrust, axis=0), axis=1) / thrust_scale
    arc = np.r_[0.0, np.cumsum(step)]
    t = result.time[ok]
    elapsed = (t - t[0]) / (t[-1] - t[0]) if t[-1] > t[0] else np.linspace(0, 1, t.size)
    w = float(idle_share) if arc[-1] > 0 else 1.0
    measure = (1 - w) * (arc / arc[-1] if arc[-1] > 0 else 0.0) + w * elapsed
    pick = np.searchsorted(measure, np.linspace(0.0, measure[-1], n), side="left")
    pick = np.unique(np.clip(pick, 0, ok.size - 1))
    return ok[np.unique(np.r_[0, pick, ok.size - 1])]


def animate(result, vehicle_model, path, vehicle=0, fps=25, max_frames=200, arm_scale=None, provenance=None,
            idle_share=0.25, dpi=90, size=5.6):
    """Write a GIF of one simulated vehicle: body, thrust vectors and path.

    Frames are placed where things happen (:func:`frame_indices`: evenly in
    the arc length of the visible motion, with a share `idle_share` evenly in
    time), so a 0.1 s turn in a 6 s run is not three frames; each frame
    prints its time and how fast it plays against real time.  The body is
    drawn at true scale unless that would make it smaller than a tenth of the
    view, when it is magnified by a round factor that the frame states.  The
    GIF's comment holds the provenance record.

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
        Frames per second of the GIF (default 25); the last frame is held 1 s.
    max_frames : int, optional
        At most this many frames (default 200).
    arm_scale : float, optional
        Drawing scale of the body relative to its real size; default 1 (true
        scale), or the 1-2-5 factor that makes the body about a fifth of the
        path's extent when at true scale it would be under a tenth of the view.
    provenance : dict, optional
        Provenance record written as the GIF comment (default
        ``result.provenance`` when the result has one).
    idle_share : float, optional
        Share of the frames spaced evenly in time (default 0.25).
    dpi : float, optional
        Resolution (default 90: 504 x 504 pixels with the default `size`).
    size : float, optional
        Width and height of the frame in inches (default 5.6).

    Returns
    -------
    str
        The path written.
    """
    from PIL import Image

    if not os.fspath(path).lower().endswith(".gif"):
        raise ParameterError(f"animation file must end in .gif, got {os.fspath(path)!r}")
    check_output_path(path, "animation", ("gif",))
    i = _check_vehicle(result, vehicle)
    x = result.states[i]
    ok = np.flatnonzero(np.all(np.isfinite(x), axis=1))
    if ok.size == 0:
        raise ParameterError("nothing to animate: the run has no finite state")
    ix, iy, iz = (STATE_NAMES.index(n) for n in ("x", "y", "z"))
    ip, ir, iw = (STATE_NAMES.index(n) for n in ("pitch", "roll", "yaw"))
    pos = x[:, [ix, iy, iz]]
    lo = np.min(pos[ok], axis=0)
    hi = np.max(pos[ok], axis=0)
    span = float(np.max(hi - lo))
    arms = np.array([t.position for t in vehicle_model.thrusters], dtype=float)
    dirs = np.array([t.direction for t in vehicle_model.thrusters], dtype=float)
    body = max(float(np.max(np.linalg.norm(arms, axis=1))), 1e-9)
    scale = _body_scale(span, body, arm_scale)
    centre = 0.5 * (lo + hi)
    half = 0.5 * span + 1.6 * scale * body
    limits = result.thrust_limits[i][:, 1]
    finite = limits[np.isfinite(limits)]
    fmax = float(finite.max()) if finite.size else float(np.nanmax(result.thrust_applied[i], initial=0.0))
    frames = frame_indices(result, i, max_frames, idle_share, view=half, thrust_scale=fmax)

    fig = _figure(figsize=(size, size), dpi=dpi)
    ax = fig.add_axes((0.04, 0.08, 0.9, 0.82), projection="3d")
    factor, unit = display_unit("m", np.abs(centre) + half)
    for k, (axis, name) in enumerate(((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z"))):
        getattr(ax, f"set_{name}lim")(centre[k] - half, centre[k] + half)
        getattr(ax, f"set_{name}label")(f"{name} ({unit})", fontsize=8)
        scale_axis(axis, factor)
        axis.set_tick_params(labelsize=7)
    ax.set_box_aspect((1, 1, 1))
    fig.text(0.5, 0.985, f"{result.vehicle_names[i]}: {result.scenario} ({result.model})", ha="center",
             va="top", fontsize=10)
    drawn = "body drawn to scale" if scale == 1 else f"body drawn x{scale:g} (not to scale)"
    fmax_text = f"{fmax * 1e3:.3g} mN" if fmax < 0.1 else f"{fmax:.3g} N"
    fig.text(0.5, 0.015, f"{drawn}; arrows: thrust (one arm long = {fmax_text}); grey: path", ha="center",
             va="bottom", fontsize=8)
    clock = fig.text(0.5, 0.935, "", ha="center", va="top", fontsize=10, family="monospace")
    trail, = ax.plot([], [], [], color="0.55", lw=0.9)
    arm_lines = [ax.plot([], [], [], color="k", lw=2.2, solid_capstyle="round")[0] for _ in arms]
    arrows = [ax.plot([], [], [], color=f"C{j % 10}", lw=2.2)[0] for j in range(len(arms))]
    dynamic = [trail, *arm_lines, *arrows]
    for artist in (*dynamic, clock):
        artist.set_animated(True)
    canvas = fig.canvas
    canvas.draw()                                   # the static part (axes, panes, labels), once
    background = canvas.copy_from_bbox(fig.bbox)
    t_all = result.time
    gap = np.gradient(t_all[frames]) if frames.size > 1 else np.zeros(1)
    images = []
    start = int(ok[0])
    for n_frame, k in enumerate(frames):
        trail.set_data_3d(pos[start:k + 1, 0], pos[start:k + 1, 1], pos[start:k + 1, 2])
        rot = rotation_body_to_world(x[k, ip], x[k, ir], x[k, iw])
        p = pos[k]
        tips = p + scale * arms @ rot.T
        for j, tip in enumerate(tips):
            arm_lines[j].set_data_3d([p[0], tip[0]], [p[1], tip[1]], [p[2], tip[2]])
            thrust = result.thrust_applied[i, k, j]
            length = scale * body * thrust / fmax if (np.isfinite(thrust) and fmax > 0) else 0.0
            end = tip + length * (rot @ dirs[j])
            arrows[j].set_data_3d([tip[0], end[0]], [tip[1], end[1]], [tip[2], end[2]])
        speed = gap[n_frame] * fps
        pace = "" if n_frame == frames.size - 1 else f"  ({speed:.2g}x real time)"
        clock.set_text(f"t = {t_all[k]:.3f} s{pace}")
        canvas.restore_region(background)
        for artist in dynamic:
            ax.draw_artist(artist)
        fig.draw_artist(clock)
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    # one palette for every frame (no flicker), from the first and last frames together
    both = Image.new("RGB", (images[0].width, 2 * images[0].height))
    both.paste(images[0], (0, 0))
    both.paste(images[-1], (0, images[0].height))
    palette = both.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    frames_p = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    step_ms = max(20, int(round(1000 / max(int(fps), 1))))
    durations = [step_ms] * (len(frames_p) - 1) + [1000]
    record = _record(result, provenance)

    comment = provenance_json(record) if record is not None else f"ionocraft {__version__}"

    def write(tmp):
        frames_p[0].save(tmp, format="GIF", save_all=True, append_images=frames_p[1:], duration=durations,
                         loop=0, comment=comment.encode("utf-8"))

    atomic_write(path, write)
    return os.fspath(path)
