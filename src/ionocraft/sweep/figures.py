"""Figures of sweep results: metric maps over two parameters, and metric against one with its spread.

:func:`plot_map` draws a heat map of a metric over two swept parameters
(the median where a cell holds several designs: Monte Carlo draws or further
grid axes), with the **controllability boundary** (Kalman rank below the
number of states, hatched ``//``, dashed red contour) and the
**hover-feasibility boundary** (no admissible hover thrust, hatched ``\\\\``,
solid black contour) drawn where the results hold ``controllability_rank``
and ``hover_feasible``.  Cells are judged by the fraction of their designs
that are controllable (feasible); the boundary is where it crosses 1/2.

:func:`plot_spread` draws a metric against one parameter: the median and a
percentile band (default 5-95 %) of the designs at each value (grid values,
or bins of a sampled parameter), i.e. the Monte Carlo spread.

Both take the dict of arrays of :func:`ionocraft.sweep.engine.read_results`
(or a path) and use matplotlib's object API (no pyplot, no display).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import ParameterError

__all__ = ["plot_map", "plot_spread", "plot_sweep", "FIGURE_FORMATS"]

#: File extensions a figure may be written as.
FIGURE_FORMATS = ("png", "pdf", "svg")

_MAX_LEVELS = 60
_N_STATES = 12


def _data(data):
    if isinstance(data, (str, os.PathLike)):
        from .engine import read_results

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


def _check_path(path):
    ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
    if ext not in FIGURE_FORMATS:
        raise ParameterError(f"--plot {os.fspath(path)!r}: unsupported figure type {ext or '(none)'!r}; "
                             f"use {', '.join('.' + f for f in FIGURE_FORMATS)}")
    return ext


def _save(fig, path):
    from ..outputs import atomic_write

    ext = _check_path(path)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=ext, dpi=120))


def _new_figure():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.2, 5.4), layout="constrained")
    return fig, fig.add_subplot()


def plot_map(data, x, y, metric, path=None, n_states=_N_STATES, bins=30):
    """Heat map of a metric over two parameters, with controllability and hover boundaries.

    Parameters
    ----------
    data : dict of str to numpy.ndarray, or str
        Sweep results (:func:`~ionocraft.sweep.engine.read_results`) or the
        path of a sweep output.
    x, y : str
        Parameters on the horizontal and vertical axes.
    metric : str
        Column shown in colour (median per cell).
    path : str or os.PathLike, optional
        Write the figure there (``.png``, ``.pdf`` or ``.svg``, atomically).
    n_states : int, optional
        Full rank (default 12): a design is controllable when
        ``controllability_rank >= n_states``.
    bins : int, optional
        Bins per axis when a parameter has more than 60 distinct values
        (sampled parameters).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D

    if path is not None:
        _check_path(path)
    data = _data(data)
    xv, yv, mv = _column(data, x, "parameter"), _column(data, y, "parameter"), _column(data, metric, "metric")
    if x == y:
        raise ParameterError("a map needs two different parameters")
    xc, xi = _levels(xv, bins)
    yc, yi = _levels(yv, bins)
    shape = (yc.size, xc.size)
    ok = (xi >= 0) & (yi >= 0)
    cell = yi[ok] * xc.size + xi[ok]

    def per_cell(values, stat):
        out = np.full(shape[0] * shape[1], np.nan)
        vals = values[ok]
        order = np.argsort(cell, kind="stable")
        cs, vs = cell[order], vals[order]
        starts = np.flatnonzero(np.r_[True, cs[1:] != cs[:-1]]) if cs.size else np.zeros(0, dtype=int)
        for s, e in zip(starts, np.r_[starts[1:], cs.size]):
            chunk = vs[s:e]
            chunk = chunk[np.isfinite(chunk)]
            if chunk.size:
                out[cs[s]] = stat(chunk)
        return out.reshape(shape)

    fig, ax = _new_figure()
    grid = per_cell(mv, np.median)
    counts = np.bincount(cell, minlength=shape[0] * shape[1]) if cell.size else np.zeros(1)
    mesh = ax.pcolormesh(xc, yc, np.ma.masked_invalid(grid), shading="nearest", cmap="viridis")
    ax.set_facecolor("0.85")
    fig.colorbar(mesh, ax=ax, label=metric + (" (median per cell)" if counts.max() > 1 else ""))
    handles = []
    can_contour = xc.size >= 2 and yc.size >= 2
    if "controllability_rank" in data and can_contour:
        rank = _column(data, "controllability_rank", "metric")
        frac = per_cell(np.where(np.isfinite(rank), (rank >= n_states).astype(float), np.nan), np.mean)
        if np.nanmin(frac, initial=1.0) < 0.5 <= np.nanmax(frac, initial=0.0):
            ax.contourf(xc, yc, np.ma.masked_invalid(frac), levels=[-0.01, 0.5], colors="none", hatches=["//"])
            ax.contour(xc, yc, np.ma.masked_invalid(frac), levels=[0.5], colors="red", linestyles="--",
                       linewidths=1.5)
        handles.append(Line2D([], [], color="red", linestyle="--", label=f"rank < {n_states} (hatched //)"))
    if "hover_feasible" in data and can_contour:
        feas = _column(data, "hover_feasible", "metric")
        frac = per_cell(feas, np.mean)
        if np.nanmin(frac, initial=1.0) < 0.5 <= np.nanmax(frac, initial=0.0):
            ax.contourf(xc, yc, np.ma.masked_invalid(frac), levels=[-0.01, 0.5], colors="none", hatches=["\\\\"])
            ax.contour(xc, yc, np.ma.masked_invalid(frac), levels=[0.5], colors="black", linewidths=1.5)
        handles.append(Line2D([], [], color="black", label="hover infeasible (hatched \\\\)"))
    if handles:
        ax.legend(handles=handles, loc="upper right", fontsize="small", framealpha=0.85)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    n = int(ok.sum())
    ax.set_title(f"{metric} over {x} and {y} ({n} designs; grey: no value)", fontsize="medium")
    if path is not None:
        _save(fig, path)
    return fig


def plot_spread(data, x, metric, path=None, percentiles=(5.0, 95.0), bins=20):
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
        Write the figure there (``.png``, ``.pdf`` or ``.svg``, atomically).
    percentiles : tuple of float, optional
        Lower and upper percentile of the band (default 5 and 95).
    bins : int, optional
        Quantile bins when `x` has more than 60 distinct values.

    Returns
    -------
    matplotlib.figure.Figure
    """
    if path is not None:
        _check_path(path)
    lo_p, hi_p = (float(p) for p in percentiles)
    if not 0 <= lo_p < hi_p <= 100:
        raise ParameterError(f"percentiles must satisfy 0 <= low < high <= 100, got {percentiles}")
    data = _data(data)
    xv, mv = _column(data, x, "parameter"), _column(data, metric, "metric")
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
    fig, ax = _new_figure()
    per = int(np.median(count[count > 0])) if np.any(count > 0) else 0
    ax.fill_between(xc, lo, hi, alpha=0.3, color="C0", linewidth=0,
                    label=f"{lo_p:g}-{hi_p:g} percentile band")
    ax.plot(xc, med, "o-", color="C0", markersize=3, label=f"median ({per} designs per point)")
    n_missing = int(np.sum(~np.isfinite(mv)))
    ax.set_xlabel(x)
    ax.set_ylabel(metric)
    title = f"{metric} against {x}"
    if n_missing:
        title += f" ({n_missing} designs without a value not shown)"
    ax.set_title(title, fontsize="medium")
    ax.legend(fontsize="small")
    ax.grid(alpha=0.3)
    if path is not None:
        _save(fig, path)
    return fig


def plot_sweep(data, path, spec, metric=None):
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
        plot_map(data, grids[0], grids[1], metric, path)
        return "map"
    axes = grids or [s.name for s in spec.samples]
    if not axes:
        raise ParameterError("nothing to plot: the sweep varies no parameter")
    plot_spread(data, axes[0], metric, path)
    return "spread"
