"""Figures of simulation results: time series, 3D path (the animation: :mod:`ionocraft.simulation.animation`).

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
import warnings

import numpy as np

from ..errors import ParameterError
from ..io.outputs import (
    check_output_path,
    figure_formats,
    save_figure,
)
from ..model.states import STATE_NAMES
from ..model.thruster import corona_thrust
from ..units import display_unit, scale_axis
from .quaternion import tilt_angle

__all__ = ["plot_time_series", "plot_path_3d"]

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
