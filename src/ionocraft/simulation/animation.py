"""The animation of a simulated vehicle (GIF): body, thrust vectors and path, at one constant rate.

:func:`animate` takes a :class:`~ionocraft.simulation.core.SimulationResult`
and writes the GIF atomically, rendered by blitting onto one figure and
written by Pillow (no ffmpeg), with the run's provenance record as its
comment; :func:`playback_frames` and :func:`frame_indices` choose the
frames.  The still figures are :mod:`ionocraft.simulation.figures`.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .. import __version__
from ..errors import ParameterError
from ..io.outputs import atomic_write, check_output_path, provenance_json
from ..model.airframe import rotation_body_to_world
from ..model.states import STATE_NAMES
from ..units import display_unit, scale_axis
from .figures import _active_until, _check_vehicle, _figure, _record

__all__ = ["animate", "frame_indices", "playback_frames"]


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


def _nice_up(value):
    """The 1-2-5 number at or above `value` (> 0).

    >>> _nice_up(0.1025), _nice_up(3.0), _nice_up(0.01)
    (0.2, 5.0, 0.01)
    """
    exp = math.floor(math.log10(value))
    for m in (1, 2, 5, 10):
        if m * 10.0 ** exp >= value * (1 - 1e-12):
            return float(m * 10.0 ** exp) if exp >= 0 else m / 10.0 ** -exp
    return 10.0 ** (exp + 1)


def playback_frames(result, vehicle=0, fps=25, max_frames=200):
    """An animation's frames at one constant playback rate: (sample indices, rate, last time shown).

    The frames cover the motion, as the time series does: up to 1.5 times the
    last time a position, angle or thrust is more than 2 % of its range from
    its final value (the whole run when the motion lasts past 40 % of it).
    They are evenly spaced in time, ``rate / fps`` seconds of flight apart, a
    whole number of record intervals, at the 1-2-5 rate (times real time)
    that fits the window in at most `max_frames` frames (or the next whole
    number of record intervals above it).

    Parameters
    ----------
    result : SimulationResult
    vehicle : int, optional
    fps : int, optional
        Frames per second of the animation (default 25).
    max_frames : int, optional
        At most this many frames (default 200).

    Returns
    -------
    indices : numpy.ndarray of int
        Increasing sample indices, evenly spaced, the first finite sample first.
    rate : float
        Seconds of flight per second of playback (0.1: ten times slower than real time).
    end : float
        Time (s) of the last frame.
    """
    i = _check_vehicle(result, vehicle)
    x = result.states[i]
    ok = np.flatnonzero(np.all(np.isfinite(x), axis=1))
    if ok.size == 0:
        raise ParameterError("nothing to animate: the run has no finite state")
    fps = max(float(fps), 1e-9)
    n_max = max(2, int(max_frames))
    t = result.time
    first, last = int(ok[0]), int(ok[-1])
    t0, t1 = float(t[first]), float(t[last])
    rec_dt = float(t[1] - t[0]) if t.size > 1 else float(result.dt)
    if last == first or rec_dt <= 0:
        return np.array([first]), 1.0, t0
    ia = [STATE_NAMES.index(s) for s in ("x", "y", "z", "pitch", "roll", "yaw")]
    lim = result.thrust_limits[i][np.isfinite(result.thrust_limits[i])]
    channels = [(x[:, j], 1e-6) for j in ia] + [
        (result.thrust_applied[i, :, j], 1e-3 * max(float(np.max(np.abs(lim), initial=0.0)), 1e-12))
        for j in range(result.thrust_applied.shape[2])]
    active = _active_until(t, channels)
    end = t1
    if active - t0 < 0.4 * (t1 - t0):
        end = min(t1, t0 + max(1.5 * (active - t0), 20 * float(result.dt)))
    rate = _nice_up(max((end - t0) / ((n_max - 1) / fps), 1e-300))
    stride = max(1, math.ceil(rate / fps / rec_dt - 1e-9))            # records between frames
    indices = np.arange(first, last + 1, stride)
    indices = indices[t[indices] <= end + 1e-12 * max(abs(end), 1.0)]
    while indices.size > n_max:                                        # a coarse record: the next stride
        stride += 1
        indices = np.arange(first, last + 1, stride)
        indices = indices[t[indices] <= end + 1e-12 * max(abs(end), 1.0)]
    return indices, stride * rec_dt * fps, float(t[indices[-1]])


def animate(result, vehicle_model, path, vehicle=0, fps=25, max_frames=200, arm_scale=None, provenance=None,
            dpi=90, size=5.6):
    """Write a GIF of one simulated vehicle: body, thrust vectors and path.

    The animation plays at **one constant rate** against real time, stated
    in its title (:func:`playback_frames`: frames evenly spaced in time over
    the motion, so a 0.1 s turn in a 6 s run is not three frames; the title
    says when the steady rest is left out), each frame prints its time, and
    the path flown so far is drawn (magenta, over the body).  The body is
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
    # a GIF's frame delays are whole centiseconds (browsers play shorter ones at 0.1 s): the rate is the played one
    step_ms = max(20, 10 * int(round(100 / max(int(fps), 1))))
    frames, rate, shown_end = playback_frames(result, i, 1000 / step_ms, max_frames)

    fig = _figure(figsize=(size, size), dpi=dpi)
    ax = fig.add_axes((0.04, 0.08, 0.9, 0.82), projection="3d")
    factor, unit = display_unit("m", np.abs(centre) + half)
    for k, (axis, name) in enumerate(((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z"))):
        getattr(ax, f"set_{name}lim")(centre[k] - half, centre[k] + half)
        getattr(ax, f"set_{name}label")(f"{name} ({unit})", fontsize=8)
        scale_axis(axis, factor)
        axis.set_tick_params(labelsize=7)
    ax.set_box_aspect((1, 1, 1))
    t_end = float(result.time[ok[-1]])
    shown = "" if shown_end >= t_end - 1e-12 * max(t_end, 1.0) else \
        f"; t ≤ {shown_end:.3g} s of {t_end:.3g} s (steady afterwards)"
    fig.text(0.5, 0.985, f"{result.vehicle_names[i]}: {result.scenario} ({result.model})\n"
             f"playback {rate:.3g}x real time, constant{shown}", ha="center", va="top", fontsize=9)
    drawn = "body drawn to scale" if scale == 1 else f"body drawn x{scale:g} (not to scale)"
    fmax_text = f"{fmax * 1e3:.3g} mN" if fmax < 0.1 else f"{fmax:.3g} N"
    fig.text(0.5, 0.015, f"{drawn}; arrows: thrust (one arm long = {fmax_text}); magenta: path so far",
             ha="center", va="bottom", fontsize=8)
    clock = fig.text(0.5, 0.91, "", ha="center", va="top", fontsize=10, family="monospace")
    arm_lines = [ax.plot([], [], [], color="k", lw=2.2, solid_capstyle="round")[0] for _ in arms]
    arrows = [ax.plot([], [], [], color=f"C{j % 10}", lw=2.2)[0] for j in range(len(arms))]
    trail, = ax.plot([], [], [], color="m", lw=1.8)          # drawn after the body: over it
    here, = ax.plot([], [], [], color="m", marker="o", markersize=3.5, ls="none")
    dynamic = [*arm_lines, *arrows, trail, here]
    for artist in (*dynamic, clock):
        artist.set_animated(True)
    canvas = fig.canvas
    canvas.draw()                                   # the static part (axes, panes, labels), once
    background = canvas.copy_from_bbox(fig.bbox)
    t_all = result.time
    images = []
    start = int(ok[0])
    for k in frames:
        trail.set_data_3d(pos[start:k + 1, 0], pos[start:k + 1, 1], pos[start:k + 1, 2])
        here.set_data_3d(pos[k:k + 1, 0], pos[k:k + 1, 1], pos[k:k + 1, 2])
        rot = rotation_body_to_world(x[k, ip], x[k, ir], x[k, iw])
        p = pos[k]
        tips = p + scale * arms @ rot.T
        for j, tip in enumerate(tips):
            arm_lines[j].set_data_3d([p[0], tip[0]], [p[1], tip[1]], [p[2], tip[2]])
            thrust = result.thrust_applied[i, k, j]
            length = scale * body * thrust / fmax if (np.isfinite(thrust) and fmax > 0) else 0.0
            end = tip + length * (rot @ dirs[j])
            arrows[j].set_data_3d([tip[0], end[0]], [tip[1], end[1]], [tip[2], end[2]])
        clock.set_text(f"t = {t_all[k]:.3f} s")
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
    durations = [step_ms] * (len(frames_p) - 1) + [1000]
    record = _record(result, provenance)

    comment = provenance_json(record) if record is not None else f"ionocraft {__version__}"

    def write(tmp):
        frames_p[0].save(tmp, format="GIF", save_all=True, append_images=frames_p[1:], duration=durations,
                         loop=0, comment=comment.encode("utf-8"))

    atomic_write(path, write)
    return os.fspath(path)
