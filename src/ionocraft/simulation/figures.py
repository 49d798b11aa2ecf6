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
import warnings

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
from ..model.thruster import corona_thrust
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


#: A batch's median and band are taken over at most this many vehicles (evenly spread over the batch).
BAND_VEHICLES = 2000
#: Two lines closer than this share of their axis's span lie on each other (distinct styles, a note).
OVERLAP_SHARE = 3e-3
#: The thrust axis shows the change from t = 0 when the thrusts move by less than this share of their limits.
DEVIATION_SHARE = 0.05
#: Styles of the lines of one overlapping group, in drawing order: a broad light line under narrower ones.
_OVERLAP_STYLES = ({"lw": 4.0, "alpha": 0.45}, {"lw": 1.4}, {"lw": 1.6, "ls": (0, (1, 1.5))},
                   {"lw": 0, "marker": "x", "markersize": 4})
_ACTUATION_TEXT = {"thrust": "thrust commands", "voltage": "supply-voltage commands",
                   "current": "supply-current commands"}


#: Two lines overlap when they are that close over at least this share of the records.
OVERLAP_TIME_SHARE = 0.9


def _overlap_groups(series, span, time_share=None):
    """Groups of the rows of `series` (K, R) that lie on each other: (indices, share of the records).

    Two rows overlap when they differ by <= OVERLAP_SHARE * span over at least OVERLAP_TIME_SHARE of their
    finite records (symmetric thrusters that part only for a moment hide each other the rest of the run;
    `time_share` instead of it); a group is a chain of overlapping rows, its share the records where all
    of them are that close.
    """
    need = OVERLAP_TIME_SHARE if time_share is None else float(time_share)
    k = len(series)
    tol = OVERLAP_SHARE * span if span > 0 else 0.0
    rows = [np.asarray(v, dtype=float) for v in series]
    parent = list(range(k))

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a

    def close_share(members):
        stack = np.stack([rows[j] for j in members])
        ok = np.all(np.isfinite(stack), axis=0)
        if not ok.any():
            return 0.0
        return float(np.mean(np.ptp(stack[:, ok], axis=0) <= tol))

    for a in range(k):
        for b in range(a + 1, k):
            if close_share([a, b]) >= need:
                parent[root(b)] = root(a)
    groups = {}
    for a in range(k):
        groups.setdefault(root(a), []).append(a)
    return [(g, close_share(g)) for g in groups.values() if len(g) > 1]


def _and(items):
    items = [str(v) for v in items]
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _quantiles(values):
    """5th, 50th and 95th percentiles over the vehicles (axis 0) of `values` (V, R), NaN where none is finite."""
    values = np.asarray(values, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)       # all-NaN records (every vehicle stopped)
        if np.isnan(values).any():
            return np.nanpercentile(values, [5.0, 50.0, 95.0], axis=0)
        return np.percentile(values, [5.0, 50.0, 95.0], axis=0)


class _Panel:
    """One axis of signals: one vehicle's, or a batch's median, 5-95 % band and one draw.

    Signals are added first (:meth:`add`), then drawn together (:meth:`finish`), so that lines lying on top
    of each other are found and drawn in distinct widths and styles (a broad light line under narrower
    ones), and the legend says which overlap.
    """

    def __init__(self, ax, t, vehicle, pick):
        self.ax, self.t, self.i, self.pick = ax, t, vehicle, pick
        self.specs = []
        self.shown = []                         # every drawn value (axis spans, the time window)
        self.lines = []                         # the main line of each signal (median of a batch), in add order
        self.groups = []
        self.notes = []

    def add(self, get, color, label, scale=1.0, offset=0.0, style=None, name=None):
        """`get(indices)` -> (len, R) SI values, drawn as ``scale * (value - offset)``; `name` in overlap notes."""
        self.specs.append((get, color, label, scale, offset, dict(style or {}), name or label))

    def finish(self, floor=0.0):
        """Draw the signals; lines within :data:`OVERLAP_SHARE` of the span (at least `floor`) are overlapping."""
        mains, extra = [], []
        for get, _, _, scale, offset, _, _ in self.specs:
            if self.pick is None:
                mains.append(scale * (np.asarray(get([self.i]), dtype=float)[0] - offset))
                extra.append(None)
            else:
                q = scale * (_quantiles(get(self.pick)) - offset)
                one = scale * (np.asarray(get([self.i]), dtype=float)[0] - offset)
                mains.append(q[1])
                extra.append((q[0], q[2], one))
        allv = np.concatenate([np.ravel(v) for v in mains]) if mains else np.zeros(0)
        allv = allv[np.isfinite(allv)]
        span = float(np.ptp(allv)) if allv.size else 0.0
        # lines that lie on each other (nearly) all the time are drawn in distinct styles; the notes add the
        # wider groups that do most of the time (they part for a while: there they are seen apart)
        mostly = _overlap_groups(mains, max(span, floor)) if len(mains) > 1 else []
        self.groups = _overlap_groups(mains, max(span, floor), 0.99) if mostly else []
        self.notes = self.groups + [(g, share) for g, share in mostly if g not in [a for a, _ in self.groups]]
        rank = {j: p for g, _ in self.groups for p, j in enumerate(g)}
        lines = {}
        for k in sorted(range(len(self.specs)), key=lambda k: rank.get(k, 0)):
            _, color, label, _, _, style, _ = self.specs[k]
            if k in rank:
                style = style | _OVERLAP_STYLES[min(rank[k], len(_OVERLAP_STYLES) - 1)]
                if "marker" in style:             # markers along the line, not at every record
                    style["markevery"] = max(1, len(self.t) // 200)
            if extra[k] is not None:
                lo, hi, one = extra[k]
                self.ax.fill_between(self.t, lo, hi, color=color, alpha=0.18, lw=0)
                self.ax.plot(self.t, one, color=color, lw=0.8, ls=(0, (2, 1.5)), alpha=0.9)
                self.shown.extend([lo, hi, one])
            lines[k], = self.ax.plot(self.t, mains[k], color=color, label=label, **({"lw": 1.5} | style))
            self.shown.append(mains[k])
        self.lines = [lines[k] for k in range(len(self.specs))]

    def values(self):
        return np.concatenate([np.ravel(v) for v in self.shown]) if self.shown else np.zeros(0)

    def legend(self, noun=None, extra=(), **kwargs):
        """The legend: every signal, `extra` handles, and a note per overlapping group."""
        from matplotlib.lines import Line2D

        handles = list(self.lines) + list(extra)
        for g, share in self.notes:
            names = [self.specs[j][6] for j in g]
            text = f"{noun} {_and(names)} overlap" if noun else f"{_and(names)} overlap"
            if share < 0.995:
                text += f" ({100 * share:.0f} % of the time)"
            handles.append(Line2D([], [], color="none", label=text))
        kwargs.setdefault("ncol", min(4, len(handles)))
        return self.ax.legend(handles=handles, loc="upper right", fontsize=9, **kwargs)


def plot_time_series(result, path=None, vehicle=0, provenance=None, time_window="auto"):
    """States, thrusts (and the supply) against time, with the reference and the limits drawn.

    One vehicle's run; for a batch (N > 1: Monte Carlo) every panel shows
    the **median** of the vehicles at each time (solid), their **5-95 %
    band** (shaded) and vehicle `vehicle` as **one draw** (thin dashed),
    and the title says N and how many completed and reached the target.
    The title says how the thrusters were driven (thrust commands, or the
    supply voltage or current); a supply-driven run gets a panel of the
    supply voltage (or current) the control law commanded
    (:meth:`~ionocraft.simulation.result.SimulationResult.supply_command`).
    Thrusts that move by less than 5 % of their limits (an open-loop
    doublet about hover) are shown as their change from t = 0, so the
    motion is not a flat line between the limits.  Lines that lie on top of
    each other (the symmetric thrusters of a yaw turn) are drawn in distinct
    widths and styles, and the legend says which overlap.

    Parameters
    ----------
    result : SimulationResult
    path : str or os.PathLike, optional
        Write the figure there (any format matplotlib writes).
    vehicle : int, optional
        Which simulated vehicle (default 0): the run shown, or of a batch
        the one draw drawn over its median and band.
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
        Axes: position, attitude, rates, thrust and, for the ``voltage`` and
        ``current`` actuations, the supply.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    _check(path)
    i = _check_vehicle(result, vehicle)
    t = result.time
    n_vehicles = result.n_vehicles
    pick = None
    if n_vehicles > 1:
        pick = (np.arange(n_vehicles) if n_vehicles <= BAND_VEHICLES
                else np.unique(np.linspace(0, n_vehicles - 1, BAND_VEHICLES).round().astype(int)))
    x = result.states[i]
    ref = result.reference[i]
    # the supply of the vehicles drawn only (a batch's band: its picked vehicles and the one draw)
    drawn_vehicles = np.union1d(pick, [i]) if pick is not None else None
    supply = (result.supply_command(drawn_vehicles if pick is not None else i)
              if hasattr(result, "supply_command") else None)
    n_axes = 5 if supply is not None else 4
    fig = _figure(figsize=(10, 8.5 + (1.9 if supply is not None else 0) + (0.4 if pick is not None else 0)),
                  layout="constrained")
    axes = fig.subplots(n_axes, 1, sharex=True)
    panels = [_Panel(ax, t, i, pick) for ax in axes]

    def state(j):
        return lambda rows: result.states[rows, :, j]

    for name, style in zip(("x", "y", "z"), ("C0", "C1", "C2")):
        j = STATE_NAMES.index(name)
        panels[0].add(state(j), style, name)
        axes[0].axhline(ref[j], color=style, ls=":", lw=0.8)
    panels[0].finish(_POSITION_FLOOR)
    shown = np.r_[panels[0].values(), ref[[STATE_NAMES.index(n) for n in ("x", "y", "z")]]]
    factor, unit = display_unit("m", shown)
    axes[0].set_ylabel(f"position ({unit})")
    scale_axis(axes[0].yaxis, factor)
    _min_span(axes[0], shown, _POSITION_FLOOR)
    panels[0].legend()
    att_ref = []
    for name, style in (("pitch", "C0"), ("roll", "C1"), ("yaw", "C2")):
        j = STATE_NAMES.index(name)
        att_ref.append(math.degrees(ref[j]))
        panels[1].add(state(j), style, name, scale=180.0 / math.pi)
        axes[1].axhline(att_ref[-1], color=style, ls=":", lw=0.8)
    if result.attitude is not None:
        # the quaternion model: the tilt from upright (no singular attitude), and body rates, since the
        # Euler-angle rates are unbounded at pitch +-90 deg
        panels[1].add(lambda rows: tilt_angle(result.attitude[rows, :, :4]), "k", "tilt", scale=180.0 / math.pi,
                       style={"lw": 1.0})
    panels[1].finish(_ANGLE_FLOOR)
    axes[1].set_ylabel("attitude (deg)")
    _min_span(axes[1], np.r_[panels[1].values(), att_ref], _ANGLE_FLOOR)
    panels[1].legend()
    if result.attitude is not None:
        for k, (name, style) in enumerate((("roll_rate_body", "C1"), ("pitch_rate_body", "C0"),
                                           ("yaw_rate_body", "C2"))):
            panels[2].add(lambda rows, k=k: result.attitude[rows, :, 4 + k], style, name)
        axes[2].set_ylabel("body rates (rad/s)")
    else:
        for name, style in (("pitch_dot", "C0"), ("roll_dot", "C1"), ("yaw_dot", "C2")):
            panels[2].add(state(STATE_NAMES.index(name)), style, name)
        axes[2].set_ylabel("angular rates (rad/s)")
    panels[2].finish(_RATE_FLOOR)
    _min_span(axes[2], panels[2].values(), _RATE_FLOOR)
    panels[2].legend()

    # thrust: the applied thrusts (median of a batch) and, for one vehicle, the commands (thin dashed)
    m = result.thrust_applied.shape[2]
    limits = result.thrust_limits[i]
    finite = limits[np.isfinite(limits)]
    applied_rows = (result.thrust_applied[i].T if pick is None else
                    np.stack([_quantiles(result.thrust_applied[pick, :, j])[1] for j in range(m)]))
    start = np.flatnonzero(np.all(np.isfinite(applied_rows), axis=0))
    u0 = applied_rows[:, start[0]] if start.size else np.zeros(m)
    moved = float(np.nanmax(np.abs(applied_rows - u0[:, None]), initial=0.0))
    if pick is None:
        cmd = result.thrust_commanded[i].T
        moved = max(moved, float(np.nanmax(np.abs(cmd - cmd[:, start[0]][:, None]), initial=0.0))
                    if start.size else 0.0)
    limit_span = float(np.max(np.abs(finite), initial=0.0))
    deviation = bool(limit_span > 0 and 0 < moved < DEVIATION_SHARE * limit_span)
    offsets = u0 if deviation else np.zeros(m)
    if deviation:
        factor_t, unit_t = display_unit("N", [moved])
    else:
        factor_t, unit_t = display_unit("N", np.r_[finite, np.ravel(applied_rows)])
    names = result.input_names
    for j in range(m):
        color = f"C{j % 10}"
        label = f"{names[j]} applied" if pick is None else names[j]
        panels[3].add(lambda rows, j=j: result.thrust_applied[rows, :, j], color, label, scale=factor_t,
                      offset=offsets[j], name=str(j + 1))
        if pick is None:
            axes[3].plot(t, (result.thrust_commanded[i, :, j] - offsets[j]) * factor_t, color=color, ls="--", lw=0.7)
    panels[3].finish()
    if not deviation:
        for lo, hi in limits:
            for value in (lo, hi):
                if np.isfinite(value):
                    axes[3].axhline(value * factor_t, color="k", ls=":", lw=0.8)
    what = "thrust" if pick is None else "thrust applied"
    if deviation:
        lim_factor, lim_unit = display_unit("N", finite)
        lim_text = ", ".join(f"{v * lim_factor:.3g}" for v in np.unique(finite)) + f" {lim_unit}"
        axes[3].set_ylabel(f"{what} change\nfrom t = 0 ({unit_t})" + ("\n(dashed: commanded)" if pick is None else ""))
        f0, s0 = display_unit("N", u0)
        at0 = (f"each {u0[0] * f0:.4g} {s0}" if np.allclose(u0, u0[0], rtol=1e-9, atol=0) else
               ", ".join(f"{v * f0:.4g}" for v in u0) + f" {s0}")
        axes[3].set_title(f"thrust shown as its change from t = 0 ({at0} at t = 0): it moves by "
                          f"{moved * factor_t:.3g} {unit_t}, against limits at {lim_text} (off the view)",
                          fontsize=8, loc="left")
    else:
        axes[3].set_ylabel(f"{what} ({unit_t})" + ("\n(dashed: commanded)" if pick is None else ""))
    panels[3].legend("thrusters")
    if deviation:                  # room above the data for the legend
        vals = panels[3].values()
        vals = vals[np.isfinite(vals)]
        lo_d, hi_d = float(vals.min()), float(vals.max())
        pad = max(hi_d - lo_d, 1e-30)
        axes[3].set_ylim(lo_d - 0.12 * pad, hi_d + 0.55 * pad)
    axes[-1].set_xlabel("time (s)")

    if supply is not None:
        kind, unit_s, values = supply
        el = np.asarray(result.electrics)
        el = el[i] if el.shape[0] > 1 else el[0]
        if kind == "voltage":
            top = el[3]
        else:
            top = corona_thrust(el[3], el[1], el[2])
        top = top[np.isfinite(top)]
        factor_s, shown_s = display_unit(unit_s, np.r_[np.ravel(values), top])
        for j in range(m):
            get = ((lambda r, j=j: values[np.searchsorted(drawn_vehicles, r), :, j]) if pick is not None
                   else (lambda r, j=j: values[None, :, j]))
            panels[4].add(get, f"C{j % 10}", f"supply {j + 1}", scale=factor_s, name=str(j + 1))
        panels[4].finish()
        for value in np.unique(top):
            axes[4].axhline(value * factor_s, color="k", ls=":", lw=0.8)
        axes[4].set_ylabel(f"supply {kind} ({shown_s})\ncommanded")
        limit = [Line2D([], [], color="k", ls=":", lw=0.8, label="supply limit (max_voltage)" if kind == "voltage"
                        else "supply limit (current at max_voltage)")]
        panels[4].legend("supplies", extra=limit if top.size else (), ncol=3)
        axes[4].set_title(f"the supply {kind} each thrust command asks for (from the thrusters' electrics, as the "
                          "control law converts it; not recorded by the kernel)", fontsize=8, loc="left")

    note = ""
    finite_t = t[np.all(np.isfinite(x), axis=1)]
    if pick is not None:
        alive = np.isfinite(result.states[pick][:, :, 0]).any(axis=0)
        finite_t = t[alive]
    if time_window == "auto" and finite_t.size > 2:
        t0, t1 = float(t[0]), float(finite_t[-1])
        channels = ([(np.asarray(v), _POSITION_FLOOR) for v in panels[0].shown]
                    + [(np.radians(v), 1e-5) for v in panels[1].shown]
                    + [(np.asarray(v), _RATE_FLOOR) for v in panels[2].shown]
                    + [(np.asarray(v) / factor_t, 1e-3 * max(limit_span, 1e-12)) for v in panels[3].shown])
        if supply is not None:
            channels += [(np.asarray(v), 1e-9 * max(float(np.nanmax(np.abs(v), initial=0.0)), 1e-300))
                         for v in panels[4].shown]
        active = _active_until(t, channels)
        if active - t0 < 0.4 * (t1 - t0):
            right = min(t1, t0 + max(1.5 * (active - t0), 20 * float(result.dt)))
            axes[-1].set_xlim(t0, right)
            note = f"\nshown: t ≤ {right:.3g} s of {t1:.3g} s (steady afterwards)"
    elif time_window not in ("auto", None):
        lo_t, hi_t = (float(v) for v in time_window)
        if not hi_t > lo_t:
            raise ParameterError(f"time_window must be (start, stop) with stop > start, got {time_window!r}")
        axes[-1].set_xlim(lo_t, hi_t)
        note = f"\nshown: {lo_t:.3g} s ≤ t ≤ {hi_t:.3g} s"
    # a gust's interval shaded on every axis (the run's distinct gusts, from its provenance)
    gusts = ((result.provenance or {}).get("settings") or {}).get("gust") or []
    for g in gusts:
        for ax in axes:
            ax.axvspan(g["start_s"], g["start_s"] + g["duration_s"], color="0.88", lw=0, zorder=0)
    if gusts:
        peaks = ", ".join(f"{math.hypot(*g['velocity_m_per_s']):.3g} m/s" for g in gusts)
        note += f"\nshaded: {gusts[0]['shape']} gust ({peaks} peak)"
    actuation = _ACTUATION_TEXT.get(getattr(result, "actuation", "thrust"), str(getattr(result, "actuation", "")))
    head = f"{result.vehicle_names[i]}: {result.scenario} ({result.model}, {result.method}), {actuation}"
    key = [Line2D([], [], color="0.3", ls=":", lw=0.8, label="reference, limits")]
    if pick is None:
        title = f"{head}, {result.stop_reason[i]}"
    else:
        completed = sum(1 for r in result.stop_reason if r == "completed")
        reached = None
        try:
            reached = int(np.sum(result.vehicle_metrics()["target_reached"]))
        except Exception:             # a result made by hand without metrics: the title goes without it
            reached = None
        title = (f"{head}\nN = {n_vehicles:,} vehicles: {completed:,} completed"
                 + (f", {reached:,} reached the target" if reached is not None else "")
                 + "; median and 5-95 % band of "
                 + (f"{pick.size:,} of the {n_vehicles:,}" if pick.size < n_vehicles else "the vehicles"))
        key = [Line2D([], [], color="0.3", lw=1.5, label="median"),
               Patch(facecolor="0.3", alpha=0.18, label="5-95 % of the vehicles"),
               Line2D([], [], color="0.3", lw=0.8, ls=(0, (2, 1.5)), label=f"vehicle {i} (one draw)")] + key
    fig.legend(handles=key, loc="outside lower center", ncol=len(key), fontsize=9, frameon=False)
    fig.suptitle(title + note, fontsize=11)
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


def _waypoints(result):
    """The run's waypoints (K, 3) in m from its provenance, or None."""
    settings = (getattr(result, "provenance", None) or {}).get("settings") or {}
    rows = (settings.get("waypoints") or {}).get("waypoints") or []
    if not rows:
        return None
    start = result.initial_state[0] if result.initial_state is not None else np.zeros(len(STATE_NAMES))
    out, last = [], [float(start[STATE_NAMES.index(n)]) for n in ("x", "y", "z")]
    for row in rows:
        last = [float(row.get(n, v)) for n, v in zip(("x", "y", "z"), last)]
        out.append(list(last))
    return np.array(out, dtype=float)


def plot_path_3d(result, path=None, max_vehicles=50, provenance=None):
    """3D path of the simulated vehicles beside its top view (x-y), equal scale on every axis.

    Start ``o`` (green), end ``X`` (red, drawn on top of everything, so a
    vehicle that ends on its reference still shows it), reference ``*``
    (hollow, black) and, for a run with waypoints, the waypoints (numbered
    squares) and the order they are flown in (thin dotted line).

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
        ``fig.axes[0]`` the 3D view (the three axes have the same span, the
        largest extent of the paths, so a planar path looks planar),
        ``fig.axes[1]`` the top view (x-y, equal aspect).
    """
    from matplotlib.lines import Line2D

    _check(path)
    fig = _figure(figsize=(12.5, 6.8), layout="constrained")
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    top = fig.add_subplot(1, 2, 2)
    ax.computed_zorder = False            # the zorder given below, not the depth sort (the end over the reference)
    ix, iy, iz = (STATE_NAMES.index(n) for n in ("x", "y", "z"))
    drawn = []
    n = min(result.n_vehicles, int(max_vehicles))
    lw = 1.2 if result.n_vehicles == 1 else 0.6
    start_style = dict(marker="o", s=22, color="C2", zorder=6)
    # one vehicle: a large end marker; a batch: small ones, so the (larger, hollow) reference shows around them
    end_style = dict(marker="X", s=70 if n == 1 else 24, color="C3", edgecolors="white",
                     linewidths=0.8 if n == 1 else 0.4, zorder=8)
    ref_style = dict(marker="*", s=190, facecolors="none", edgecolors="k", linewidths=1.3, zorder=7)
    for i in range(n):
        x = result.states[i]
        ok = np.all(np.isfinite(x), axis=1)
        ax.plot(x[ok, ix], x[ok, iy], x[ok, iz], lw=lw, color=f"C{i % 10}" if n > 1 else "C0", zorder=2)
        top.plot(x[ok, ix], x[ok, iy], lw=lw, color=f"C{i % 10}" if n > 1 else "C0", zorder=2)
        if ok.any():
            drawn.append(x[ok][:, [ix, iy, iz]])
            p0, p1 = x[ok][0, [ix, iy, iz]], x[ok][-1, [ix, iy, iz]]
            ax.scatter(*p0, depthshade=False, **start_style)
            top.scatter(p0[0], p0[1], **start_style)
            ax.scatter(*p1, depthshade=False, **end_style)
            top.scatter(p1[0], p1[1], **end_style)
    ref = result.reference[0]
    ax.scatter(ref[ix], ref[iy], ref[iz], depthshade=False, **ref_style)
    top.scatter(ref[ix], ref[iy], **ref_style)
    handles = [Line2D([], [], marker="o", color="C2", ls="none", label="start"),
               Line2D([], [], marker="X", color="C3", markeredgecolor="white", markersize=9, ls="none",
                      label="end (drawn on top)"),
               Line2D([], [], marker="*", markerfacecolor="none", markeredgecolor="k", markersize=13, ls="none",
                      label="reference (final target)")]
    wp = _waypoints(result)
    if wp is not None:
        ax.plot(wp[:, 0], wp[:, 1], wp[:, 2], color="0.35", ls=":", lw=0.9, zorder=3)
        ax.scatter(wp[:, 0], wp[:, 1], wp[:, 2], marker="s", s=36, facecolors="none", edgecolors="C4",
                   linewidths=1.4, depthshade=False, zorder=5)
        top.plot(wp[:, 0], wp[:, 1], color="0.35", ls=":", lw=0.9, zorder=3)
        top.scatter(wp[:, 0], wp[:, 1], marker="s", s=44, facecolors="none", edgecolors="C4", linewidths=1.4,
                    zorder=5)
        seen = {}                           # waypoints at one place share a label: "1, 5, 6"
        for k, p in enumerate(wp):
            seen.setdefault(tuple(np.round(p[:2], 9)), []).append(str(k + 1))
        for (px, py), numbers in seen.items():
            top.annotate(", ".join(numbers), (px, py), xytext=(5, 5), textcoords="offset points", fontsize=8,
                         color="C4")
        handles.append(Line2D([], [], marker="s", markerfacecolor="none", markeredgecolor="C4", color="0.35",
                              ls=":", label=f"waypoints 1-{len(wp)} (in order)"))
        drawn.append(wp)
    centre, half = _equal_box(np.vstack(drawn + [ref[[ix, iy, iz]][None, :]]))
    factor, unit = display_unit("m", np.abs(centre) + half)
    for k, (axis, name) in enumerate(((ax.xaxis, "x"), (ax.yaxis, "y"), (ax.zaxis, "z"))):
        getattr(ax, f"set_{name}lim")(centre[k] - half, centre[k] + half)
        getattr(ax, f"set_{name}label")(f"{name} ({unit})")
        scale_axis(axis, factor)
    ax.set_box_aspect((1, 1, 1))
    top.set_xlim(centre[0] - half, centre[0] + half)
    top.set_ylim(centre[1] - half, centre[1] + half)
    top.set_aspect("equal")
    top.set_xlabel(f"x ({unit})")
    top.set_ylabel(f"y ({unit})")
    scale_axis(top.xaxis, factor)
    scale_axis(top.yaxis, factor)
    top.grid(alpha=0.3)
    top.set_title("top view (x-y), equal scale", fontsize=10)
    top.legend(handles=handles, loc="best", fontsize=9, framealpha=0.85)
    n_more = result.n_vehicles - n
    fig.suptitle(f"{result.vehicle_names[0]}: {result.scenario}, {result.n_vehicles} vehicle(s)"
                 + (f" ({n_more} not drawn)" if n_more > 0 else ""), fontsize=11)
    ax.set_title("3D view, equal scale on x, y, z", fontsize=10)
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
