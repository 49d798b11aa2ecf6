"""The registry of sweep metrics: declaring a metric, its columns, units and availability, finding it by name.

:func:`register_metric` adds a metric (a decorator), :func:`get_metric` and
:func:`resolve_metrics` find them by name or column; :mod:`ionocraft.sweep.metrics`
re-exports all of it, with the built-in metrics and their evaluation (see there).
Metrics of other modules (:mod:`ionocraft.sweep.survival`) register here, below
the module that evaluates them, so that it can import them without a cycle.

>>> "hover_feasible" in metric_names()
True
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field

from ..errors import ParameterError

__all__ = ["Metric", "MetricValues", "register_metric", "unregister_metric", "get_metric", "metric_names",
           "list_metrics", "resolve_metrics", "metric_units", "column_units", "DTYPES", "MAX_REASON"]

#: Column types a metric may declare.
DTYPES = ("float", "int", "bool", "str")

_REGISTRY = {}
#: Longest failure reason kept per design (characters).
MAX_REASON = 300


@dataclass(frozen=True, eq=False)
class Metric:
    """A registered metric.

    Attributes
    ----------
    name : str
    columns : tuple of (str, str)
        Output column names and types (one of :data:`DTYPES`).
    function : callable
    batched : bool
    requires : tuple of str
        Modules that must be importable for the metric to be available.
    description : str
    units : dict of str to str
        Unit of each output column (``""``: dimensionless; a column missing
        from it has no declared unit), for axis labels and file metadata.
    """

    name: str
    columns: tuple
    function: object = field(repr=False)
    batched: bool = False
    requires: tuple = ()
    description: str = ""
    units: dict = field(default_factory=dict)

    @property
    def column_names(self):
        """Names of the output columns."""
        return [c for c, _ in self.columns]

    def unit(self, column):
        """Unit of output `column` (``""`` when dimensionless), or None if it declares none.

        Parameters
        ----------
        column : str
        """
        return self.units.get(column)

    def unavailable(self):
        """None if the metric can run here, else one line saying why not."""
        for module in self.requires:
            try:
                found = importlib.util.find_spec(module) is not None
            except (ImportError, ValueError):
                found = False
            if not found:
                return f"metric {self.name!r} is unavailable: it needs the module {module}, which is not installed"
        return None


@dataclass(frozen=True, eq=False)
class MetricValues:
    """What a batched metric returns when some designs fail.

    Attributes
    ----------
    values : mapping of str to array_like
        One array of length n per column (anything for failed designs).
    errors : sequence of (str or None)
        Length n: why each design failed, None where it succeeded.
    """

    values: dict
    errors: list


def _normalize_columns(name, columns, dtypes):
    if columns is None:
        columns = (name,)
    if isinstance(columns, str):
        columns = (columns,)
    if isinstance(columns, dict):
        items = list(columns.items())
    else:
        items = [(c, (dtypes or {}).get(c, "float")) for c in columns]
    if not items:
        raise ParameterError(f"metric {name!r} must have at least one column")
    for col, dtype in items:
        if not isinstance(col, str) or not col.isidentifier():
            raise ParameterError(f"metric {name!r}: column name {col!r} is not an identifier")
        if dtype not in DTYPES:
            raise ParameterError(f"metric {name!r}: column {col!r} has type {dtype!r}; types are {', '.join(DTYPES)}")
    return tuple(items)


def register_metric(name, columns=None, *, batched=False, requires=(), description="", dtypes=None,
                    replace=False, units=None):
    """Register a sweep metric (use as a decorator).

    Parameters
    ----------
    name : str
        Metric name, as given to ``--metrics``.
    columns : sequence of str or mapping of str to str, optional
        Output column names (default: one column named `name`), or a mapping
        of column name to type (``'float'``, ``'int'``, ``'bool'``, ``'str'``).
    batched : bool, optional
        True if the function takes a :class:`DesignBatch` and returns arrays;
        False (default) if it takes one :class:`~ionocraft.model.vehicle.Vehicle`.
    requires : sequence of str, optional
        Modules that must be importable for the metric to be available.
    description : str, optional
        One line shown by ``ionocraft sweep --list-metrics``.
    dtypes : mapping of str to str, optional
        Column types when `columns` is a sequence (default ``'float'``).
    replace : bool, optional
        Allow replacing a metric of the same name (default False).
    units : str or mapping of str to str, optional
        Unit of each output column (``""`` for dimensionless), e.g.
        ``{"hover_power": "W"}``; a string gives the unit of a one-column
        metric.  Used to label figure axes.

    Returns
    -------
    callable
        The decorator; it returns the function unchanged.

    Examples
    --------
    >>> @register_metric("total_max_thrust_doc", replace=True)
    ... def total_max_thrust(vehicle):
    ...     return float(vehicle.thrust_limits[:, 1].sum())
    >>> get_metric("total_max_thrust_doc").column_names
    ['total_max_thrust_doc']
    >>> unregister_metric("total_max_thrust_doc")
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ParameterError(f"metric name {name!r} is not an identifier")
    cols = _normalize_columns(name, columns, dtypes)
    column_units = _normalize_units(name, cols, units)

    def decorator(fn):
        if not callable(fn):
            raise ParameterError(f"metric {name!r}: {fn!r} is not callable")
        if name in _REGISTRY and not replace:
            raise ParameterError(f"a metric named {name!r} is already registered (pass replace=True)")
        _REGISTRY[name] = Metric(name=name, columns=cols, function=fn, batched=bool(batched),
                                 requires=tuple(requires), description=description, units=column_units)
        return fn

    return decorator


def _normalize_units(name, cols, units):
    if units is None:
        return {}
    names = [c for c, _ in cols]
    if isinstance(units, str):
        if len(names) != 1:
            raise ParameterError(f"metric {name!r} has {len(names)} columns: give units as a mapping column -> unit")
        return {names[0]: units}
    out = {}
    for col, unit in dict(units).items():
        if col not in names:
            raise ParameterError(f"metric {name!r}: units given for {col!r}, which is not one of its columns "
                                 f"({', '.join(names)})")
        if not isinstance(unit, str):
            raise ParameterError(f"metric {name!r}: the unit of {col!r} must be a string, got {unit!r}")
        out[col] = unit
    return out


def column_units(vehicle, metrics=None):
    """Units of a sweep's columns: the vehicle's parameter units and the metrics' column units.

    Parameters
    ----------
    vehicle : Vehicle
        Its ``parameters[name].unit`` label the parameter axes.
    metrics : sequence of (str or Metric), optional
        Metrics whose units to add (default: every registered metric).

    Returns
    -------
    dict of str to str
        For the `units` argument of :func:`~ionocraft.sweep.figures.plot_map`,
        :func:`~ionocraft.sweep.figures.plot_spread` and :func:`~ionocraft.sweep.figures.plot_sweep`.
    """
    out = {name: p.unit for name, p in vehicle.parameters.items() if getattr(p, "unit", None) is not None}
    if metrics is None:
        out.update(metric_units())
    else:
        for m in resolve_metrics(metrics):
            out.update(m.units)
    return out


def metric_units():
    """Unit of every column of every registered metric (``""``: dimensionless).

    Returns
    -------
    dict of str to str
        Column name to unit, for the columns whose metric declares one.

    >>> metric_units()["controllability_rank"], metric_units()["hover_margin"]
    ('', 'N')
    """
    out = {}
    for m in _REGISTRY.values():
        for col in m.column_names:
            if col in m.units and col not in out:
                out[col] = m.units[col]
    return out


def unregister_metric(name):
    """Remove a registered metric (no error if there is none).

    Parameters
    ----------
    name : str
    """
    _REGISTRY.pop(name, None)


def metric_names():
    """Names of the registered metrics, in registration order."""
    return list(_REGISTRY)


def get_metric(name):
    """The registered :class:`Metric` called `name`.

    Parameters
    ----------
    name : str

    Raises
    ------
    ParameterError
        If there is no such metric.
    """
    if name not in _REGISTRY:
        raise ParameterError(f"unknown metric {name!r}; metrics are: {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


def list_metrics():
    """Every registered metric as a dict: name, columns, batched, available, reason, description."""
    out = []
    for m in _REGISTRY.values():
        reason = m.unavailable()
        out.append({"name": m.name, "columns": m.column_names, "batched": m.batched,
                    "available": reason is None, "reason": reason, "description": m.description,
                    "units": dict(m.units)})
    return out


def resolve_metrics(names):
    """Metrics for a list of names (metric names or the name of one of a metric's columns).

    Parameters
    ----------
    names : str or sequence of (str or Metric)
        A comma-separated string or a sequence.

    Returns
    -------
    list of Metric
        In the order given, without repeats.

    Raises
    ------
    ParameterError
        For an unknown name, an empty list, or a metric whose module is not
        installed.
    """
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",")]
    names = list(names)
    if not names or any(isinstance(n, str) and not n for n in names):
        raise ParameterError("--metrics needs a comma-separated list of metric names, "
                             f"e.g. hover_feasible,controllability_rank; metrics are: {', '.join(_REGISTRY)}")
    by_column = {}
    for m in _REGISTRY.values():
        for c in m.column_names:
            by_column.setdefault(c, m)
    out = []
    for n in names:
        if isinstance(n, Metric):
            metric = n
        elif n in _REGISTRY:
            metric = _REGISTRY[n]
        elif n in by_column:
            metric = by_column[n]
        else:
            raise ParameterError(f"unknown metric {n!r}; metrics are: {', '.join(_REGISTRY)}")
        reason = metric.unavailable()
        if reason:
            raise ParameterError(reason)
        if metric not in out:
            out.append(metric)
    return out
