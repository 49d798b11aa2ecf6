"""Figures of sweep results: metric maps over two parameters, and metric against one with its spread.

:func:`plot_map` draws a heat map of a metric over two swept parameters
(the median where a cell holds several designs: Monte Carlo draws or further
grid axes), with the **controllability boundary** (Kalman rank below the
number of states, hatched ``//``, dashed red contour) and the
**hover-feasibility boundary** (no admissible hover thrust, hatched ``\\\\``,
solid black contour) drawn where the results hold ``controllability_rank``
and ``hover_feasible``.  Cells are judged by the fraction of their designs
that are controllable (feasible); the boundary is where it crosses 1/2.

The colour scale comes from the **feasible** designs only (hover feasible
and, for the authority metrics such as the ACAI or the Gramian, of full
Kalman rank): the infeasible cells are drawn grey and their values (an ACAI
of -3e-4 next to feasible values of 3e-6) do not stretch the scale.  The best
feasible design (largest metric; smallest for costs such as hover power or
settling time), among the controllable ones when the sweep has the rank, is
marked with a star and its value.

:func:`plot_spread` draws a metric against one parameter: the median and a
percentile band (default 5-95 %) of the designs at each value (grid values,
or bins of a sampled parameter), i.e. the Monte Carlo spread.

Axes carry units: metric units from the metric registry
(:func:`~ionocraft.sweep.metrics.metric_units`), parameter units from the
`units` argument (or the ``settings.units`` of the provenance record written
by the sweep), shown with an SI prefix that fits the values (``mN``,
``µN, µN m``, ``mg``) and angles in degrees.  The data of the drawn artists
stay in SI units: only the tick labels are scaled.

Both take the dict of arrays of :func:`ionocraft.sweep.storage.read_results`
(or a path), use matplotlib's object API (no pyplot, no display) and write
through :func:`ionocraft.io.outputs.save_figure` (any format matplotlib writes,
atomically, with the provenance record embedded).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import ParameterError

__all__ = ["plot_map", "plot_spread", "plot_sweep", "plot_design", "plot_pareto", "plot_sensitivity", "column_units",
           "FIGURE_FORMATS"]

from .metrics import column_units  # noqa: E402  (re-exported: the units the figures use)

#: Common figure formats (any extension of :func:`ionocraft.io.outputs.figure_formats` is accepted).
FIGURE_FORMATS = ("png", "pdf", "svg")

_MAX_LEVELS = 60
_N_STATES = 12

#: Metrics that only mean something for a controllable hover: their uncontrollable designs are infeasible.
_AUTHORITY_METRICS = frozenset({"acai", "acai_relative", "gramian_min_eig", "gramian_trace", "gramian_log_det",
                                "settling_time", "saturation_fraction", "max_attitude"})
#: Columns defined for every design (feasible or not): never masked.
_EVERY_DESIGN = frozenset({"hover_feasible", "hover_margin", "controllability_rank", "thrust_to_weight"})
#: Costs: the best design has the smallest value.
_SMALLER_IS_BETTER = frozenset({"hover_power", "hover_current", "hover_voltage", "hover_power_factor",
                                "settling_time", "saturation_fraction", "max_attitude"})

_INFEASIBLE_COLOUR = "0.62"


# --------------------------------------------------------------------------- units

# The unit display of every figure lives in ionocraft.units (figures of lower layers use it too).
from ..io.outputs import check_output_path, figure_formats, save_figure
from ..units import axis_label as _label  # noqa: E402
from ..units import display_unit as _display_unit  # noqa: E402
from ..units import scale_axis as _scale_axis  # noqa: E402
from .metrics import metric_units
from .optimize import DesignProblem, constraint_values, parse_constraint
from .storage import read_results


def _units_for(units, provenance):
    """Column -> unit: the metric registry, then the provenance record's ``settings.units``, then `units`."""
    out = dict(metric_units())
    if isinstance(provenance, dict):
        out.update((provenance.get("settings") or {}).get("units") or {})
    out.update(units or {})
    return out


# --------------------------------------------------------------------------- data

def _data(data):
    if isinstance(data, (str, os.PathLike)):
        return read_results(data)
    return data


def _column(data, name, what):
    if name not in data:
        numeric = [k for k, v in data.items() if np.asarray(v).dtype != object and k != "design_id"]
        raise ParameterError(f"{what} {name!r} is not a column of the results; columns are: {', '.join(numeric)}")
    values = np.asarray(data[name])
    if values.dtype == object:
        raise ParameterError(f"{what} {name!r} is not numeric")
    return values.astype(float)


def _levels(values, bins):
    """Cell centres and the index of each value's cell (unique values, or bins when there are many)."""
    finite = np.isfinite(values)
    uniq = np.unique(values[finite])
    if uniq.size <= _MAX_LEVELS:
        index = np.full(values.shape, -1)
        index[finite] = np.searchsorted(uniq, values[finite])
        return uniq, index
    edges = np.quantile(values[finite], np.linspace(0, 1, bins + 1))
    edges = np.unique(edges)
    centres = 0.5 * (edges[:-1] + edges[1:])
    index = np.full(values.shape, -1)
    index[finite] = np.clip(np.searchsorted(edges, values[finite], side="right") - 1, 0, centres.size - 1)
    return centres, index


def _feasible(data, metric, n_states):
    """Per design: whether its value of `metric` counts (feasible), and the reasons a design may not."""
    n = np.asarray(data[metric]).shape[0]
    ok = np.ones(n, dtype=bool)
    why = []
    if metric in _EVERY_DESIGN:
        return ok, why
    if "hover_feasible" in data:
        ok &= _column(data, "hover_feasible", "metric") == 1
        why.append("no hover")
    if metric in _AUTHORITY_METRICS and "controllability_rank" in data:
        ok &= _column(data, "controllability_rank", "metric") >= n_states
        why.append(f"rank < {n_states}")
    return ok, why


def _check_path(path):
    """Check a figure path before any work: a format matplotlib writes, a writable folder."""
    text = check_output_path(os.fspath(path), "--plot", figure_formats())
    return os.path.splitext(text)[1].lower().lstrip(".")


def _save(fig, path, provenance=None):
    _check_path(path)
    save_figure(fig, path, provenance, dpi=120)


def _new_figure(figsize=(7.6, 6.0)):
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def _fmt_value(value, factor, shown):
    text = f"{value * factor:.3g}"
    return text + (f" {shown}" if shown else "")


def _edges(centres):
    """Cell edges of `centres` as ``pcolormesh(shading="nearest")`` draws them: midway, the ends mirrored."""
    c = np.asarray(centres, dtype=float)
    if c.size == 1:
        half = 0.5 * (abs(c[0]) if c[0] != 0 else 1.0)
        return np.array([c[0] - half, c[0] + half])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.r_[c[0] - (mid[0] - c[0]), mid, c[-1] + (c[-1] - mid[-1])]


def _cell_outline(ax, xe, ye, mask, **style):
    """Draw the outline of the cells where `mask` (ny, nx) is True along the cell edges (a LineCollection)."""
    from matplotlib.collections import LineCollection

    mask = np.asarray(mask, dtype=bool)
    pad = np.pad(mask, 1, constant_values=False)
    segs = []
    # vertical edges: between columns j-1 and j of a row where the mask changes
    change = pad[1:-1, 1:] != pad[1:-1, :-1]                   # (ny, nx + 1)
    for iy, jx in zip(*np.nonzero(change)):
        segs.append([(xe[jx], ye[iy]), (xe[jx], ye[iy + 1])])
    change = pad[1:, 1:-1] != pad[:-1, 1:-1]                   # (ny + 1, nx)
    for iy, jx in zip(*np.nonzero(change)):
        segs.append([(xe[jx], ye[iy]), (xe[jx + 1], ye[iy])])
    lines = LineCollection(segs, **style)
    ax.add_collection(lines, autolim=False)
    return lines


def _hatch_cells(ax, xe, ye, mask, hatch, colour):
    """Hatch the cells where `mask` is True (an unfilled pcolor on the same cell edges)."""
    shape = np.asarray(mask).shape
    coll = ax.pcolor(xe, ye, np.ma.masked_where(~np.asarray(mask, dtype=bool), np.zeros(shape)), facecolor="none",
                     edgecolor=colour, linewidth=0.0, hatch=hatch)
    coll.set_facecolor("none")
    return coll


# --------------------------------------------------------------------------- figures

def plot_map(data, x, y, metric, path=None, n_states=_N_STATES, bins=30, units=None, provenance=None, best="auto",
             log=None):
    """Heat map of a metric over two parameters, with controllability and hover boundaries.

    Parameters
    ----------
    data : dict of str to numpy.ndarray, or str
        Sweep results (:func:`~ionocraft.sweep.storage.read_results`) or the
        path of a sweep output.
    x, y : str
        Parameters on the horizontal and vertical axes.
    metric : str
        Column shown in colour (median per cell of its feasible designs).
    path : str or os.PathLike, optional
        Write the figure there (any format matplotlib writes, from the
        extension; atomically, with `provenance` embedded).
    n_states : int, optional
        Full rank (default 12): a design is controllable when
        ``controllability_rank >= n_states``.
    bins : int, optional
        Bins per axis when a parameter has more than 60 distinct values
        (sampled parameters).
    units : mapping of str to str, optional
        Unit of each column (``""`` dimensionless), e.g. the vehicle's
        parameter units (:func:`~ionocraft.sweep.metrics.column_units`); metric units default to the
        metric registry's, then to ``provenance["settings"]["units"]``.
    provenance : dict, optional
        Provenance record embedded in the file (see
        :func:`ionocraft.io.outputs.save_figure`).
    best : {'auto', 'max', 'min'} or None, optional
        Mark the best feasible cell: its largest value (``'max'``), smallest
        (``'min'``), or ``'auto'`` (smallest for costs such as
        ``hover_power``, ``settling_time``; largest otherwise); None: no mark.
        Where the data has ``controllability_rank``, the cell is chosen among
        those of full rank (the legend then says so).
    log : bool, optional
        Logarithmic colour scale; default when the feasible values are
        positive and span more than three decades.

    Returns
    -------
    matplotlib.figure.Figure
        ``fig.axes[0].collections[0]`` is the colour mesh (feasible cells;
        its colour limits span their values), ``collections[1]`` the grey
        mesh of the infeasible cells.
    """
    from matplotlib.colors import ListedColormap, LogNorm, Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if path is not None:
        _check_path(path)
    if best not in ("auto", "max", "min", None):
        raise ParameterError(f"best must be 'auto', 'max', 'min' or None, got {best!r}")
    data = _data(data)
    xv, yv, mv = _column(data, x, "parameter"), _column(data, y, "parameter"), _column(data, metric, "metric")
    if x == y:
        raise ParameterError("a map needs two different parameters")
    all_units = _units_for(units, provenance)
    xc, xi = _levels(xv, bins)
    yc, yi = _levels(yv, bins)
    shape = (yc.size, xc.size)
    ok = (xi >= 0) & (yi >= 0)
    cell = yi[ok] * xc.size + xi[ok]

    def per_cell(values, stat, where=None):
        out = np.full(shape[0] * shape[1], np.nan)
        vals = values[ok]
        keep = np.ones(vals.size, dtype=bool) if where is None else where[ok]
        order = np.argsort(cell, kind="stable")
        cs, vs, ks = cell[order], vals[order], keep[order]
        starts = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]]) if cs.size else np.zeros(0, dtype=int)
        for s, e in zip(starts, np.r_[starts[1:], cs.size]):
            chunk = vs[s:e][ks[s:e]]
            chunk = chunk[np.isfinite(chunk)]
            if chunk.size:
                out[cs[s]] = stat(chunk)
        return out.reshape(shape)

    feasible, why = _feasible(data, metric, n_states)
    feasible_frac = per_cell(feasible.astype(float), np.mean)
    good_cell = feasible_frac >= 0.5
    grid = np.where(good_cell, per_cell(mv, np.median, where=feasible), np.nan)
    bad_cell = (feasible_frac < 0.5) & np.isfinite(feasible_frac)
    counts = np.bincount(cell, minlength=shape[0] * shape[1]) if cell.size else np.zeros(1)
    shown_values = grid[np.isfinite(grid)]

    if log is None:
        log = bool(shown_values.size and shown_values.min() > 0 and shown_values.max() > 1e3 * shown_values.min())
    if log and not (shown_values.size and shown_values.min() > 0):
        log = False
    if shown_values.size:
        lo, hi = float(shown_values.min()), float(shown_values.max())
        norm = LogNorm(lo, hi) if log else Normalize(lo, hi)
    else:
        norm = Normalize()
    factor_m, unit_m = _display_unit(all_units.get(metric), shown_values)
    if log:
        factor_m, unit_m = 1.0, all_units.get(metric)
    factor_x, unit_x = _display_unit(all_units.get(x), xc)
    factor_y, unit_y = _display_unit(all_units.get(y), yc)

    fig, ax = _new_figure()
    mesh = ax.pcolormesh(xc, yc, np.ma.masked_invalid(grid), shading="nearest", cmap="viridis", norm=norm)
    ax.pcolormesh(xc, yc, np.ma.masked_where(~bad_cell, np.zeros(shape)), shading="nearest",
                  cmap=ListedColormap([_INFEASIBLE_COLOUR]), vmin=0, vmax=1)
    ax.set_facecolor("white")
    per_cell_note = " (median per cell)" if counts.max() > 1 else ""
    bar = fig.colorbar(mesh, ax=ax, label=_label(metric, unit_m, per_cell_note))
    _scale_axis(bar.ax.yaxis, factor_m)
    handles = []
    # the boundaries follow the cells drawn (their edges, as pcolormesh places them), not a contour between
    # the cell centres, which cuts through the cells
    xe, ye = _edges(xc), _edges(yc)
    controllable_cell = np.ones(shape, dtype=bool)
    if "controllability_rank" in data:
        rank = _column(data, "controllability_rank", "metric")
        frac = per_cell(np.where(np.isfinite(rank), (rank >= n_states).astype(float), np.nan), np.mean)
        controllable_cell = frac >= 0.5
        low = (frac < 0.5) & np.isfinite(frac)
        if low.any():
            _hatch_cells(ax, xe, ye, low, "//", "red")
            _cell_outline(ax, xe, ye, low, colors="red", linestyles="--", linewidths=1.5)
        handles.append(Line2D([], [], color="red", linestyle="--", label=f"rank < {n_states} (hatched //)"))
    if "hover_feasible" in data:
        feas = _column(data, "hover_feasible", "metric")
        frac = per_cell(feas, np.mean)
        no_hover = (frac < 0.5) & np.isfinite(frac)
        if no_hover.any():
            _hatch_cells(ax, xe, ye, no_hover, "\\\\", "black")
            _cell_outline(ax, xe, ye, no_hover, colors="black", linewidths=1.5)
        handles.append(Line2D([], [], color="black", label="hover infeasible (hatched \\\\)"))
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize="small", framealpha=0.85)

    notes = []
    if bad_cell.any():
        notes.append(Patch(facecolor=_INFEASIBLE_COLOUR, edgecolor="0.3",
                           label=f"infeasible ({' or '.join(why)}): value not in the colour scale"))
    if (~np.isfinite(feasible_frac) | (good_cell & ~np.isfinite(grid))).any():
        notes.append(Patch(facecolor="white", edgecolor="0.3", label="no value"))
    direction = best
    if best == "auto":
        direction = "min" if metric in _SMALLER_IS_BETTER else "max"
    # the star: the best of the designs one would build, the controllable ones where the rank is known (a
    # hover power factor of 1 at alpha = 0 is the best value of an uncontrollable design)
    candidates = np.isfinite(grid) & controllable_cell
    only_controllable = bool(candidates.any() and (np.isfinite(grid) & ~controllable_cell).any())
    if not candidates.any():
        candidates = np.isfinite(grid)
    if direction is not None and candidates.any():
        flat = np.where(candidates, grid, np.inf if direction == "min" else -np.inf).ravel()
        k = int(np.argmin(flat) if direction == "min" else np.argmax(flat))
        by, bx = divmod(k, xc.size)
        value = grid[by, bx]
        tied = candidates & (np.abs(grid - value) <= 1e-9 * max(abs(value), 1e-300))
        what = "best design" if counts.max() <= 1 else "best cell (median)"
        if only_controllable:
            what += f" of rank {n_states}"
        shown_value = _fmt_value(value, factor_m, unit_m)
        n_tied = int(tied.sum())
        if n_tied == 1:
            ax.plot([xc[bx]], [yc[by]], marker="*", markersize=16, color="white", markeredgecolor="black",
                    markeredgewidth=1.2, linestyle="none", zorder=5)
            notes.append(Line2D([], [], marker="*", markersize=12, color="white", markeredgecolor="black",
                                linestyle="none",
                                label=f"{what}: {metric} = {shown_value} at {x} = {_fmt_value(xc[bx], factor_x, unit_x)}, "
                                      f"{y} = {_fmt_value(yc[by], factor_y, unit_y)}"))
        else:
            # a tie: no single best, so the whole tied set is marked (outlined, a dot on each cell)
            ty, tx = np.nonzero(tied)
            ax.plot(xc[tx], yc[ty], marker="o", markersize=3.5, color="white", markeredgecolor="black",
                    markeredgewidth=0.6, linestyle="none", zorder=5)
            _cell_outline(ax, xe, ye, tied, colors="white", linewidths=2.2, zorder=6)

            def span(values, factor, unit):
                lo, hi = float(np.min(values)), float(np.max(values))
                return (_fmt_value(lo, factor, unit) if lo == hi else
                        f"{_fmt_value(lo, factor, None)} to {_fmt_value(hi, factor, unit)}")

            notes.append(Line2D([], [], marker="o", markersize=5, color="white", markeredgecolor="black",
                                linestyle="-", linewidth=2.2,
                                label=f"best: {n_tied} tied cells" + (f" of rank {n_states}" if only_controllable else "")
                                      + f" (outlined, dotted), {metric} = {shown_value}\n"
                                      f"{x} {span(xc[tx], factor_x, unit_x)}, {y} {span(yc[ty], factor_y, unit_y)}"))
    if notes:
        fig.legend(handles=notes, loc="outside lower center", fontsize="small", frameon=False, ncol=1)
    ax.set_xlabel(_label(x, unit_x))
    ax.set_ylabel(_label(y, unit_y))
    _scale_axis(ax.xaxis, factor_x)
    _scale_axis(ax.yaxis, factor_y)
    n = int(ok.sum())
    scale = "log colour scale, " if log else ""
    ax.set_title(f"{metric} over {x} and {y} ({n} designs; {scale}colours from the "
                 f"{int(np.sum(feasible & ok))} feasible)", fontsize="medium")
    if path is not None:
        _save(fig, path, provenance)
    return fig


def plot_spread(data, x, metric, path=None, percentiles=(5.0, 95.0), bins=20, units=None, provenance=None,
                feasible_only=True, n_states=_N_STATES):
    """A metric against one parameter: median and percentile band of the designs at each value.

    Parameters
    ----------
    data : dict of str to numpy.ndarray, or str
        Sweep results or the path of a sweep output.
    x : str
        Parameter on the horizontal axis.
    metric : str
        Column on the vertical axis.
    path : str or os.PathLike, optional
        Write the figure there (any format matplotlib writes, atomically,
        with `provenance` embedded).
    percentiles : tuple of float, optional
        Lower and upper percentile of the band (default 5 and 95).
    bins : int, optional
        Quantile bins when `x` has more than 60 distinct values.
    units : mapping of str to str, optional
        Unit of each column (see :func:`plot_map`).
    provenance : dict, optional
        Provenance record embedded in the file.
    feasible_only : bool, optional
        Leave out the infeasible designs (no hover or, for the authority
        metrics, rank below `n_states`; see :func:`plot_map`), whose values
        would stretch the scale (default True).  Columns defined for every
        design (``hover_margin``, ``controllability_rank``, ...) keep all.
    n_states : int, optional
        Full Kalman rank (default 12).

    Returns
    -------
    matplotlib.figure.Figure
        The lines and band hold SI values; the tick labels are scaled.
    """
    if path is not None:
        _check_path(path)
    lo_p, hi_p = (float(p) for p in percentiles)
    if not 0 <= lo_p < hi_p <= 100:
        raise ParameterError(f"percentiles must satisfy 0 <= low < high <= 100, got {percentiles}")
    data = _data(data)
    xv, mv = _column(data, x, "parameter"), _column(data, metric, "metric")
    all_units = _units_for(units, provenance)
    n_missing = int(np.sum(~np.isfinite(mv)))
    n_infeasible = 0
    if feasible_only:
        feasible, why = _feasible(data, metric, n_states)
        n_infeasible = int(np.sum(~feasible & np.isfinite(mv)))
        mv = np.where(feasible, mv, np.nan)
    xc, xi = _levels(xv, bins)
    med = np.full(xc.size, np.nan)
    lo = np.full(xc.size, np.nan)
    hi = np.full(xc.size, np.nan)
    count = np.zeros(xc.size, dtype=int)
    for k in range(xc.size):
        vals = mv[(xi == k) & np.isfinite(mv)]
        count[k] = vals.size
        if vals.size:
            med[k] = np.median(vals)
            lo[k], hi[k] = np.percentile(vals, [lo_p, hi_p])
    fig, ax = _new_figure((7.6, 5.4))
    per = int(np.median(count[count > 0])) if np.any(count > 0) else 0
    ax.fill_between(xc, lo, hi, alpha=0.3, color="C0", linewidth=0,
                    label=f"{lo_p:g}-{hi_p:g} percentile band")
    ax.plot(xc, med, "o-", color="C0", markersize=3, label=f"median ({per} designs per point)")
    factor_x, unit_x = _display_unit(all_units.get(x), xc)
    factor_m, unit_m = _display_unit(all_units.get(metric), np.r_[lo, hi])
    ax.set_xlabel(_label(x, unit_x))
    ax.set_ylabel(_label(metric, unit_m))
    _scale_axis(ax.xaxis, factor_x)
    _scale_axis(ax.yaxis, factor_m)
    title = f"{metric} against {x}"
    left_out = []
    if n_infeasible:
        left_out.append(f"{n_infeasible} infeasible ({' or '.join(why)})")
    if n_missing:
        left_out.append(f"{n_missing} without a value")
    if left_out:
        title += f"\n(not shown: {', '.join(left_out)})"
    ax.set_title(title, fontsize="medium")
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    if path is not None:
        _save(fig, path, provenance)
    return fig


def plot_sweep(data, path, spec, metric=None, units=None, provenance=None):
    """The default figure of a sweep: a map over the first two grid axes, else the spread over one.

    Parameters
    ----------
    data : dict of str to numpy.ndarray, or str
        Sweep results or the path of a sweep output.
    path : str or os.PathLike
        Where to write the figure.
    spec : SweepSpec
        The sweep (which parameters are grid axes, which are sampled).
    metric : str, optional
        Column to show; default the first metric column other than
        ``hover_feasible`` and ``controllability_rank`` (which a map draws as
        boundaries), else ``controllability_rank``.
    units : mapping of str to str, optional
        Unit of each column (parameters and metrics), see :func:`plot_map`.
    provenance : dict, optional
        Provenance record embedded in the figure file.

    Returns
    -------
    str
        ``'map'`` or ``'spread'``.
    """
    _check_path(path)
    data = _data(data)
    params = set(spec.parameter_names)
    if metric is None:
        numeric = [k for k, v in data.items() if k not in params and k != "design_id"
                   and np.asarray(v).dtype != object]
        preferred = [k for k in numeric if k not in ("hover_feasible", "hover_margin", "controllability_rank")]
        metric = (preferred or [k for k in numeric if k == "controllability_rank"] or numeric or [None])[0]
        if metric is None:
            raise ParameterError("nothing to plot: the results have no numeric metric column")
    grids = [g.name for g in spec.grids if len(g.values) > 1]
    if len(grids) >= 2:
        plot_map(data, grids[0], grids[1], metric, path, units=units, provenance=provenance)
        return "map"
    axes = grids or [s.name for s in spec.samples]
    if not axes:
        raise ParameterError("nothing to plot: the sweep varies no parameter")
    plot_spread(data, axes[0], metric, path, units=units, provenance=provenance)
    return "spread"


# --------------------------------------------------------------------------- design optimization

def plot_design(optimum, vehicle, path, n_slice=201, model="paper"):
    """The optimum of :func:`~ionocraft.sweep.optimize.optimize_design`: slices through it and convergence.

    One panel per varied parameter (up to three): the objective along that
    parameter's bounds with the others at the optimum (designs that break a
    constraint drawn grey), the optimum marked; a last panel, the best
    feasible objective per generation.

    Parameters
    ----------
    optimum : DesignOptimum
    vehicle : Vehicle
        The base design the optimization varied.
    path : str or os.PathLike
    n_slice : int, optional
        Designs per slice (default 201).
    model : str, optional
        Model of the linearization-based metrics (the optimization's).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    _check_path(path)
    names = list(optimum.parameters)[:3]
    units = metric_units()
    params = vehicle.parameters
    fig = Figure(figsize=(7.6, 2.6 * (len(names) + 1)), layout="constrained")
    axes = fig.subplots(len(names) + 1, 1)
    constraints = [parse_constraint(c["text"]) for c in optimum.constraints]
    problem = DesignProblem(vehicle, optimum.bounds, [optimum.objective] + [c[0] for c in constraints], model)
    lows = np.array([c[1] for c in constraints] + [1.0])
    highs = np.array([c[2] for c in constraints] + [np.inf])
    best = np.array([optimum.parameters[n] for n in problem.names])
    obj_unit = units.get(optimum.objective)
    for ax, name in zip(axes, names):
        j = problem.names.index(name)
        lo, hi = optimum.bounds[name]
        xs = np.linspace(lo, hi, n_slice)
        x = np.tile(best, (n_slice, 1))
        x[:, j] = xs
        cols, ok = problem.evaluate(x)
        g = constraint_values(cols, ok, constraints, optimum.objective)
        good = np.all((g >= lows[:, None]) & (g <= highs[:, None]), axis=0)
        y = cols[optimum.objective]
        factor, shown = _display_unit(obj_unit, y[good] if good.any() else y)
        unit_x = getattr(params.get(name), "unit", None)
        fx, sx = _display_unit(unit_x if unit_x not in (None, "-") else None, xs)
        ax.plot(xs, np.where(good, y, np.nan), "C0", label="constraints hold")
        if np.any(~good & np.isfinite(y)):             # drawn (and in the legend) only where there is one;
            ax.plot(xs, np.where(good, np.nan, y), ".-", color=_INFEASIBLE_COLOUR, markersize=4,  # dots: an
                    label="a constraint fails")                                                 # isolated design
        shown_best = f"{fx * best[j]:.6g}" + (f" {sx}" if sx else "")
        ax.plot([best[j]], [optimum.value], "o", color="C3", label=f"optimum {name} = {shown_best}")
        ax.set_xlabel(_label(name, sx))
        ax.set_ylabel(_label(optimum.objective, shown))
        _scale_axis(ax.xaxis, fx)
        _scale_axis(ax.yaxis, factor)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    hist = np.asarray(optimum.history, dtype=float)
    ax = axes[-1]
    gen = np.arange(1, hist.size + 1)
    factor, shown = _display_unit(obj_unit, hist[np.isfinite(hist)] if np.isfinite(hist).any() else [1.0])
    ax.plot(gen, hist, "C0.-")
    ax.set_xlabel("generation")
    ax.set_ylabel(_label(f"best {optimum.objective}", shown))
    _scale_axis(ax.yaxis, factor)
    ax.grid(alpha=0.3)
    axes[0].set_title(f"{vehicle.name}: {'maximize' if optimum.sense == 'max' else 'minimize'} "
                      f"{optimum.objective} ({optimum.evaluations} designs evaluated)", fontsize="medium")
    _save(fig, path, optimum.provenance)
    return fig


#: Places tried for a label, in order: (dx, dy) in points, horizontal and vertical alignment.
_LABEL_PLACES = ((8, -8, "left", "top"), (-8, 8, "right", "bottom"), (8, 8, "left", "bottom"),
                 (-8, -8, "right", "top"), (0, 12, "center", "bottom"), (0, -12, "center", "top"),
                 (14, 0, "left", "center"), (-14, 0, "right", "center"))


def _place_labels(fig, ax, points, texts, fontsize="x-small"):
    """Annotate each point with its text at the first of :data:`_LABEL_PLACES` inside the axes and clear of
    the labels placed before it; a label with no such place is left out.  Returns the number placed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if fig.canvas is None or not hasattr(fig.canvas, "get_renderer"):
        FigureCanvasAgg(fig)
    fig.draw_without_rendering()                 # the layout first: the axes' final box
    renderer = fig.canvas.get_renderer()
    box = ax.get_window_extent(renderer)
    taken = []
    for (px, py), text in zip(points, texts):
        marker = ax.transData.transform((px, py))
        for dx, dy, ha, va in _LABEL_PLACES:
            ann = ax.annotate(text, (px, py), xytext=(dx, dy), textcoords="offset points", ha=ha, va=va,
                              fontsize=fontsize, annotation_clip=False,
                              bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
            ann.set_in_layout(False)
            ext = ann.get_window_extent(renderer)
            inside = (ext.x0 >= box.x0 and ext.x1 <= box.x1 and ext.y0 >= box.y0 and ext.y1 <= box.y1)
            clear = not any(ext.overlaps(o) for o in taken) and not ext.contains(*marker)
            if inside and clear:
                taken.append(ext)
                break
            ann.remove()
    return len(taken)


def plot_pareto(front, path, units=None):
    """A Pareto front: the second objective against the first, each design labelled with its parameters.

    Labels give each varied parameter in a readable unit (``alpha 29.5 deg``,
    ``max_voltage 1.93 kV``, from `units`) and are placed clear of each other
    inside the axes; a label with no free place is left out, and the title
    says how many are shown.

    Parameters
    ----------
    front : ParetoFront
    path : str or os.PathLike
    units : mapping of str to str, optional
        Unit of each parameter (the vehicle's:
        :func:`~ionocraft.sweep.metrics.column_units`); without one, a value
        is shown as it is.

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_path(path)
    (f1, s1), (f2, s2) = front.objectives
    all_units = dict(metric_units())
    all_units.update(units or {})
    x = np.array([p.metrics[f2] for p in front.points])
    y = np.array([p.metrics[f1] for p in front.points])
    fig, ax = _new_figure()
    fx, sx = _display_unit(all_units.get(f2), x)
    fy, sy = _display_unit(all_units.get(f1), y)
    ax.plot(x, y, "C0o-", label="Pareto-optimal designs")
    names = list(front.points[0].parameters) if front.points else []
    shown_units = {n: _display_unit(all_units.get(n), [p.parameters[n] for p in front.points]) for n in names}

    def text(p):
        parts = []
        for n in names:
            factor, unit = shown_units[n]
            parts.append(f"{n} {p.parameters[n] * factor:.3g}" + (f" {unit}" if unit else ""))
        return "\n".join(parts)

    ax.set_xlabel(_label(f"{f2} ({'less' if s2 == 'min' else 'more'} is better)", sx))
    ax.set_ylabel(_label(f"{f1} ({'more' if s1 == 'max' else 'less'} is better)", sy))
    _scale_axis(ax.xaxis, fx)
    _scale_axis(ax.yaxis, fy)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="lower right")
    # room around the front for the labels
    ax.margins(x=0.12, y=0.12)
    n = len(front.points)
    title = f"{f1} against {f2}: {n} non-dominated designs"
    ax.set_title(title, fontsize="medium")
    placed = _place_labels(fig, ax, list(zip(x, y)), [text(p) for p in front.points])
    if placed < n:
        ax.set_title(title + f" ({placed} labelled: the others' labels would overlap)", fontsize="medium")
    _save(fig, path, front.provenance)
    return fig


def _wrapped(dist):
    """``truncnormal(6.7e-05, 5e-06, 5e-05, 9e-05)`` on lines of at most two arguments (numbers kept whole)."""
    name, _, args = dist.partition("(")
    parts = args.rstrip(")").split(", ")
    lines = [", ".join(parts[i:i + 2]) for i in range(0, len(parts), 2)]
    return name + "(" + ",\n".join(lines) + ")"


def plot_sensitivity(result, path):
    """Sobol' first- and total-order indices as bars with their 95 % bootstrap intervals.

    Parameters
    ----------
    result : SensitivityResult
    path : str or os.PathLike

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check_path(path)
    fig, ax = _new_figure((7.6, 4.8))
    d = len(result.names)
    x = np.arange(d)
    w = 0.38
    for k, (values, interval, label, colour) in enumerate(
            ((result.first_order, result.first_order_interval, "first order S_i (alone)", "C0"),
             (result.total_order, result.total_order_interval, "total order S_Ti (with interactions)", "C1"))):
        err = np.abs(np.stack([values - interval[:, 0], interval[:, 1] - values]))
        ax.bar(x + (k - 0.5) * w, values, w, yerr=err, capsize=3, color=colour, label=label)
    ax.set_xticks(x, [f"{n}\n" + _wrapped(dist) for n, dist in zip(result.names, result.distributions)],
                  fontsize="x-small")
    ax.set_ylabel("share of the variance of " + result.metric + " (-)")
    top = float(np.nanmax(np.r_[result.total_order_interval[:, 1], result.first_order_interval[:, 1], 0.1]))
    ax.set_ylim(min(0.0, float(np.nanmin(result.first_order_interval[:, 0]))), min(1.05, top * 1.1) if top < 1 else
                top * 1.05)
    ax.axhline(0.0, color="0.3", lw=0.8)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(f"Sobol' indices of {result.metric} ({result.n * (d + 2)} designs, 95 % bootstrap intervals)",
                 fontsize="medium")
    _save(fig, path, result.provenance)
    return fig
