"""Named, pluggable sweep metrics.

A metric computes one or more output columns for each design of a sweep.
It is registered under a name with :func:`register_metric` and is either

* **batched**: ``fn(batch) -> {column: array}`` (or :class:`MetricValues`
  to mark some designs failed), where `batch` is a :class:`DesignBatch`
  giving the designs' parameters and cached batched analysis (vehicles,
  hover trim, hover linearization: :class:`~ionocraft.model.vehicle.BatchVehicles`,
  :func:`~ionocraft.model.trim.batch_hover_trim`,
  :func:`~ionocraft.model.linearization.batch_jacobians`); or
* **per design**: ``fn(vehicle) -> value``, ``tuple`` or ``{column: value}``
  with a :class:`~ionocraft.model.vehicle.Vehicle`; an exception fails that
  design (its message becomes the design's ``status``).

A user adds a metric in Python::

    from ionocraft.sweep import register_metric

    @register_metric("arm_over_mass", columns=("arm_over_mass",))
    def arm_over_mass(vehicle):
        return vehicle.parameters["arm"].value / vehicle.mass

A metric that needs a module outside ionocraft (an optional library) is
registered with ``requires``: it is listed, and a sweep that asks for it where
the module is not installed stops at once with one line saying what is missing.

>>> sorted(m for m in ("hover_feasible", "controllability_rank") if m in metric_names())
['controllability_rank', 'hover_feasible']
"""

from __future__ import annotations

import inspect

import numpy as np

from ..analysis.authority import acai_from_allocation
from ..analysis.gramian import gramian
from ..analysis.lie import accessibility
from ..analysis.linear_controllability import batch_controllability_rank
from ..analysis.observability import observability
from ..control.lqr import batch_hover_lqr
from ..errors import IonocraftError, ParameterError
from ..model.actuators import sourced_table
from ..model.expressions import evaluate_array
from ..model.linearization import batch_jacobians
from ..model.schema import POWER_KEYS
from ..model.thruster import current_for_thrust, voltage_for_thrust
from ..model.trim import batch_hover_trim
from ..model.vehicle import batch_vehicles, distinct_rows
from ..simulation import simulate
from .registry import (  # noqa: F401 (re-exported: the registry is part of this module's API)
    DTYPES,
    Metric,
    MetricValues,
    column_units,
    get_metric,
    list_metrics,
    metric_names,
    metric_units,
    register_metric,
    resolve_metrics,
    unregister_metric,
)
from .registry import MAX_REASON as _MAX_REASON

__all__ = ["Metric", "MetricValues", "DesignBatch", "register_metric", "unregister_metric", "get_metric",
           "metric_names", "list_metrics", "resolve_metrics", "compute_metrics", "evaluate_designs", "metric_units",
           "column_units", "DTYPES"]


# --------------------------------------------------------------------------- design batches

class DesignBatch:
    """The designs of one chunk, with their batched analysis computed on demand and cached.

    Parameters
    ----------
    vehicle : Vehicle
        The base vehicle.
    names : sequence of str
        Swept parameter names.
    values : array_like, shape (n, len(names))
        Their values per design.
    ids : array_like of int, shape (n,), optional
        Design ids (default ``0 .. n-1``).
    model : {'paper', 'rigid_body'}, optional
        Dynamic model for linearizations.

    Attributes
    ----------
    vehicles : ionocraft.model.vehicle.BatchVehicles
    hover : ionocraft.model.trim.BatchHoverTrim
    linearization : tuple of numpy.ndarray
        Hover (A, B), shapes (n, 12, 12) and (n, 12, N); NaN where hover is
        infeasible.
    hover_linearization : tuple
        The distinct hover linearizations and each design's index into them
        (computed once per distinct system).
    """

    def __init__(self, vehicle, names, values, ids=None, model="paper"):
        self.base = vehicle
        self.names = list(names)
        self.values = np.asarray(values, dtype=float).reshape(-1, len(self.names))
        self.ids = (np.arange(self.values.shape[0]) if ids is None
                    else np.asarray(ids, dtype=np.int64).reshape(-1))
        self.model = model
        self._cache = {}

    @property
    def n(self):
        """Number of designs in the batch."""
        return int(self.values.shape[0])

    @property
    def parameters(self):
        """Swept parameter name to its values, shape (n,) each."""
        return {name: self.values[:, j] for j, name in enumerate(self.names)}

    @property
    def vehicles(self):
        if "vehicles" not in self._cache:
            self._cache["vehicles"] = batch_vehicles(self.base, self.parameters)
        return self._cache["vehicles"]

    @property
    def hover(self):
        if "hover" not in self._cache:
            self._cache["hover"] = batch_hover_trim(self.vehicles)
        return self._cache["hover"]

    @property
    def linearization(self):
        if "linearization" not in self._cache:
            a_d, b_d, index = self.hover_linearization
            ok = index >= 0
            a = np.full((self.n,) + a_d.shape[1:], np.nan)
            b = np.full((self.n,) + b_d.shape[1:], np.nan)
            a[ok] = a_d[index[ok]]
            b[ok] = b_d[index[ok]]
            self._cache["linearization"] = (a, b)
        return self._cache["linearization"]

    @property
    def hover_linearization(self):
        """The distinct hover linearizations of the batch: ``(A, B, index)``.

        ``A[index[i]]``, ``B[index[i]]`` is the linearization of design i
        (bit for bit what :attr:`linearization` holds), ``index[i] = -1``
        where hover is infeasible.  Designs whose Jacobian inputs (hover
        thrust, allocation matrix, mass, gravity, inertia, damping: what
        :func:`~ionocraft.model.linearization.batch_jacobians` reads) are the
        same bit for bit share one linearization, as designs that differ only
        in their thrust limits do, so metrics of (A, B) computed on the distinct
        systems and expanded with `index` are exact.
        """
        if "hover_linearization" not in self._cache:
            trim, bv = self.hover, self.vehicles
            ok = np.flatnonzero(trim.feasible)
            key = np.concatenate([trim.thrust[ok], bv.allocation_matrix()[ok].reshape(ok.size, 6 * bv.n_thrusters),
                                  bv.mass[ok, None], bv.gravity[ok, None], bv.inertia[ok], bv.damping[ok]], axis=1)
            first, inverse = distinct_rows(key)
            a, b = batch_jacobians(bv.subset(ok[first]), trim.thrust[ok[first]], model=self.model)
            index = np.full(self.n, -1, dtype=np.int64)
            index[ok] = inverse
            self._cache["hover_linearization"] = (a, b, index)
        return self._cache["hover_linearization"]

    def hover_errors(self):
        """Per design: None where hover is feasible, else why not (for metrics that need the trim)."""
        return list(self.hover.errors)

    def vehicle(self, index):
        """Design `index` as a :class:`~ionocraft.model.vehicle.Vehicle` (single-design API).

        Parameters
        ----------
        index : int
        """
        return self.vehicles.vehicle(int(index))

    def subset(self, index):
        """A batch of the designs selected by integer `index`, keeping what is cached.

        Parameters
        ----------
        index : array_like of int
        """
        index = np.asarray(index, dtype=np.int64).reshape(-1)
        out = DesignBatch(self.base, self.names, self.values[index], self.ids[index], self.model)
        if "vehicles" in self._cache:
            out._cache["vehicles"] = self._cache["vehicles"].subset(index)
        if "hover" in self._cache:
            out._cache["hover"] = self._cache["hover"].subset(index)
        if "linearization" in self._cache:
            a, b = self._cache["linearization"]
            out._cache["linearization"] = (a[index], b[index])
        if "hover_linearization" in self._cache:
            a, b, which = self._cache["hover_linearization"]
            out._cache["hover_linearization"] = (a, b, which[index])
        return out


# --------------------------------------------------------------------------- evaluation

def evaluate_designs(vehicle, names, values, metrics, model="paper"):
    """Metric columns and success flags of designs given as rows of parameter values (one batch).

    Parameters
    ----------
    vehicle : Vehicle
    names : sequence of str
        The parameters of the columns of `values`.
    values : array_like, shape (n, len(names))
    metrics : sequence of Metric
    model : str, optional

    Returns
    -------
    columns : dict of str to numpy.ndarray
        Float columns, shape (n,) each.
    ok : numpy.ndarray of bool, shape (n,)
        The designs whose status is ``ok``.
    """
    cols, status = compute_metrics(DesignBatch(vehicle, names, values, model=model), metrics)
    return ({c: np.asarray(v, dtype=float) for c, v in cols.items()},
            np.array([st == "ok" for st in status], dtype=bool))


def _reason(exc):
    text = str(exc).replace("\n", " ").strip() or type(exc).__name__
    if not isinstance(exc, IonocraftError):
        text = f"{type(exc).__name__}: {text}"
    return text[:_MAX_REASON]


def _takes_model(fn):
    try:
        return "model" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def _as_row(metric, result):
    """Per-design result -> tuple of column values."""
    cols = metric.column_names
    if isinstance(result, dict):
        missing = [c for c in cols if c not in result]
        if missing:
            raise ParameterError(f"metric {metric.name!r} returned no value for column {missing[0]!r}")
        return tuple(result[c] for c in cols)
    if isinstance(result, (tuple, list)):
        if len(result) != len(cols):
            raise ParameterError(f"metric {metric.name!r} returned {len(result)} values for {len(cols)} columns")
        return tuple(result)
    if len(cols) != 1:
        raise ParameterError(f"metric {metric.name!r} returned one value for {len(cols)} columns")
    return (result,)


def _to_store(value, dtype):
    if dtype == "str":
        return None if value is None else str(value)
    if value is None:
        return np.nan
    return float(value)


def _run_batched(metric, batch):
    result = metric.function(batch)
    if isinstance(result, MetricValues):
        values, errors = result.values, list(result.errors)
    else:
        values, errors = result, [None] * batch.n
    if len(errors) != batch.n:
        raise ParameterError(f"metric {metric.name!r} returned {len(errors)} errors for {batch.n} designs")
    columns = {}
    for col, dtype in metric.columns:
        if col not in values:
            raise ParameterError(f"metric {metric.name!r} returned no column {col!r}")
        if dtype == "str":
            arr = np.array([_to_store(v, dtype) for v in values[col]], dtype=object)
        else:
            arr = np.asarray(values[col], dtype=float).reshape(-1)
        if arr.shape != (batch.n,):
            raise ParameterError(f"metric {metric.name!r} column {col!r} has {arr.size} values for {batch.n} designs")
        columns[col] = arr
    return columns, errors


def compute_metrics(batch, metrics):
    """Evaluate metrics on a batch of designs; failures are recorded per design.

    Invalid designs (a parameter out of range, mass <= 0, ...) fail with the
    vehicle's message and are not passed to the metrics.  A batched metric
    that raises is retried design by design, so one bad design does not
    fail the others.  ``KeyboardInterrupt`` is not caught.

    Parameters
    ----------
    batch : DesignBatch
    metrics : sequence of Metric

    Returns
    -------
    columns : dict of str to numpy.ndarray
        Per output column, shape (n,): float (NaN where missing; bools and
        ints as 0/1 and whole numbers) or object (str columns, None missing).
    status : list of str
        ``"ok"`` or ``"failed: <reason>"`` per design.
    """
    n = batch.n
    columns = {}
    for m in metrics:
        for col, dtype in m.columns:
            columns[col] = np.full(n, None, dtype=object) if dtype == "str" else np.full(n, np.nan)
    reasons = {}                 # design -> its failures, in the order they occur
    vb = batch.vehicles
    for i in np.flatnonzero(~vb.valid).tolist():
        reasons.setdefault(i, []).append(vb.errors[i])
    vidx = np.flatnonzero(vb.valid)
    sub = batch if vidx.size == n else batch.subset(vidx)
    for m in metrics:
        if sub.n == 0:
            break
        if m.batched:
            try:
                cols, errors = _run_batched(m, sub)
            except Exception:          # isolate the designs that fail
                cols = {c: columns[c][vidx].copy() for c in m.column_names}
                errors = [None] * sub.n
                for j in range(sub.n):
                    try:
                        one, err = _run_batched(m, sub.subset([j]))
                    except Exception as exc:
                        errors[j] = _reason(exc)
                        continue
                    for c in m.column_names:
                        cols[c][j] = one[c][0]
                    errors[j] = err[0]
        else:
            cols = {c: columns[c][vidx].copy() for c in m.column_names}
            errors = [None] * sub.n
            pass_model = _takes_model(m.function)
            for j in range(sub.n):
                try:
                    vehicle = sub.vehicle(j)
                    result = m.function(vehicle, model=sub.model) if pass_model else m.function(vehicle)
                    row = _as_row(m, result)
                    for (c, dtype), value in zip(m.columns, row):
                        cols[c][j] = _to_store(value, dtype)
                except Exception as exc:
                    errors[j] = _reason(exc)
        for c in m.column_names:
            columns[c][vidx] = cols[c]
        cleaned = {}              # designs that fail alike share one message object: clean it once
        failing = [j for j, err in enumerate(errors) if err]
        for j, design in zip(failing, vidx[failing].tolist()):
            err = errors[j]
            text = cleaned.get(id(err))
            if text is None:
                text = cleaned[id(err)] = str(err).replace("\n", " ")[:_MAX_REASON]
            reasons.setdefault(design, []).append((m.name, text))
    status = ["ok"] * n
    joined = {}
    for i, r in reasons.items():
        key = tuple(r)
        text = joined.get(key)
        if text is None:
            text = joined[key] = _status(r)
        status[i] = text
    return columns, status


def _status(reasons):
    """``ok``, or ``failed: `` and each distinct reason with the metrics that gave it."""
    if not reasons:
        return "ok"
    grouped = {}
    for item in reasons:
        metric, text = item if isinstance(item, tuple) else (None, item)
        grouped.setdefault(text, [])
        if metric:
            grouped[text].append(metric)
    parts = [text + (f" ({', '.join(names)})" if names else "") for text, names in grouped.items()]
    return "failed: " + "; ".join(parts)


# --------------------------------------------------------------------------- built-in metrics

@register_metric("hover_feasible", columns={"hover_feasible": "bool", "hover_margin": "float"}, batched=True,
                 units={"hover_feasible": "", "hover_margin": "N"},
                 description="level hover within every thruster's limits; margin (N) of the tightest "
                             "thruster, negative = violation")
def _hover_feasible(batch):
    trim = batch.hover
    return {"hover_feasible": trim.feasible.astype(float), "hover_margin": trim.margin}


@register_metric("thrust_to_weight", batched=True, units="",
                 description="sum of every thruster's max_thrust over the weight m g")
def _thrust_to_weight(batch):
    bv = batch.vehicles
    return {"thrust_to_weight": bv.max_thrust.sum(axis=1) / bv.weight}


@register_metric("hover_power_factor", batched=True, units="",
                 description="sum of hover thrusts over the weight (1/cos(alpha) for the EHDAV); "
                             "thrust, hence ion current, paid for tilt")
def _hover_power_factor(batch):
    trim = batch.hover
    bv = batch.vehicles
    return MetricValues({"hover_power_factor": trim.thrust.sum(axis=1) / bv.weight}, batch.hover_errors())


@register_metric("controllability_rank", columns={"controllability_rank": "int"}, batched=True, units="",
                 description="Kalman rank of the hover linearization (scaled staircase of "
                             "ionocraft.analysis.linear_controllability)")
def _controllability_rank(batch):
    a, b, index = batch.hover_linearization
    ok = index >= 0
    rank = np.full(batch.n, np.nan)
    if a.shape[0]:
        rank[ok] = batch_controllability_rank(a, b)[index[ok]]
    rank[rank < 0] = np.nan
    return MetricValues({"controllability_rank": rank}, batch.hover_errors())


# --------------------------------------------------------------------------- metrics of other modules

@register_metric("acai", columns=("acai", "acai_relative"), batched=True,
                 units={"acai": "N, N m (SI ACAI)", "acai_relative": ""},
                 description="available control authority index (Du et al. 2015), SI: signed distance (N, N m "
                             "mixed) of the hover wrench to the attainable [thrust, roll, pitch, yaw torque] set; "
                             "acai_relative: its dimensionless margin (> 1e-9: positively controllable)")
def _acai(batch):
    bv = batch.vehicles
    value, relative = acai_from_allocation(bv.allocation_matrix(), bv.min_thrust, bv.max_thrust, bv.weight)
    return {"acai": value, "acai_relative": relative}


#: Horizon (s) of the Gramian metric.
GRAMIAN_HORIZON = 1.0


@register_metric("gramian", columns=("gramian_min_eig", "gramian_trace", "gramian_log_det"), batched=True,
                 units={"gramian_min_eig": "state² s/N² (mixed SI)", "gramian_trace": "state² s/N² (mixed SI)",
                        "gramian_log_det": "ln of mixed SI"},
                 description=f"finite-horizon ({GRAMIAN_HORIZON:g} s) controllability Gramian of the hover "
                             "linearization: smallest eigenvalue, trace, log-determinant (-inf: singular)")
def _gramian(batch):
    a, b, index = batch.hover_linearization
    ok = np.flatnonzero(index >= 0)            # hover feasible: no error
    out = {c: np.full(batch.n, np.nan) for c in ("gramian_min_eig", "gramian_trace", "gramian_log_det")}
    if ok.size:
        g = gramian(a, b, GRAMIAN_HORIZON)
        out["gramian_min_eig"][ok] = g.min_eigenvalue[index[ok]]
        out["gramian_trace"][ok] = g.trace[index[ok]]
        out["gramian_log_det"][ok] = g.log_det[index[ok]]
    return MetricValues(out, batch.hover_errors())


@register_metric("hover_power", columns=("hover_power", "hover_current", "hover_voltage"), batched=True,
                 units={"hover_power": "W", "hover_current": "A", "hover_voltage": "V"},
                 description="electrical hover power (W) and total ion current (A) of all thrusters, highest "
                             "thruster voltage (V), from each thruster's [electrical] data (I = F mu/(beta d), "
                             "Townsend voltage)")
def _hover_power(batch):
    if "hover_power" not in batch._cache:          # (hover_endurance uses it too)
        batch._cache["hover_power"] = _compute_hover_power(batch)
    return batch._cache["hover_power"]


def _compute_hover_power(batch):
    bv = batch.vehicles
    errors = batch.hover_errors()
    out = {c: np.full(batch.n, np.nan) for c in ("hover_power", "hover_current", "hover_voltage")}
    e = bv.electrical
    if e is None:
        return MetricValues(out, [err or f"{bv.base.name} has no thruster electrical data (add an [electrical] "
                                         "table: gap, onset_voltage, townsend_C, max_voltage)" for err in errors])
    missing = np.flatnonzero(np.isnan(e["gap"][0]))
    if missing.size:
        text = f"thruster {missing[0] + 1} has no electrical data"
        return MetricValues(out, [err or text for err in errors])
    thrust = batch.hover.thrust
    current = current_for_thrust(thrust, e["gap"], e["beta"], e["mobility"])
    voltage = voltage_for_thrust(thrust, e["gap"], e["townsend_C"], e["onset_voltage"], e["beta"], e["mobility"],
                                 e["max_voltage"])
    out["hover_power"] = np.sum(voltage * current, axis=1)
    out["hover_current"] = np.sum(current, axis=1)
    out["hover_voltage"] = np.max(voltage, axis=1)
    return MetricValues(out, errors)


@register_metric("hover_endurance", columns=("hover_endurance", "total_hover_power"), batched=True,
                 units={"hover_endurance": "s", "total_hover_power": "W"},
                 description="hover time (s) on the battery of the vehicle file's [power] table: battery_energy "
                             "(J) / (hover_power / supply_efficiency + avionics_power), the power drawn from the "
                             "battery (total_hover_power, W)")
def _hover_endurance(batch):
    out = {c: np.full(batch.n, np.nan) for c in ("hover_endurance", "total_hover_power")}
    bv = batch.vehicles
    table = sourced_table(bv, "power", POWER_KEYS)        # its keys: ionocraft.model.schema
    errors = batch.hover_errors()
    if table is None or "battery_energy" not in table:
        return MetricValues(out, [err or f"{bv.name} has no [power] table with battery_energy (J), "
                                         "supply_efficiency, avionics_power (W) and a source" for err in errors])
    power = _hover_power(batch).values["hover_power"]
    values = {k: evaluate_array(table.get(k, default), bv.parameters, size=batch.n)
              for k, default in (("battery_energy", 0.0), ("supply_efficiency", 1.0), ("avionics_power", 0.0))}
    drawn = power / values["supply_efficiency"] + values["avionics_power"]
    out["total_hover_power"] = drawn
    with np.errstate(divide="ignore", invalid="ignore"):
        out["hover_endurance"] = np.where(drawn > 0, values["battery_energy"] / drawn, np.nan)
    return MetricValues(out, errors)


#: Scenario and duration (s) of the closed-loop metric.
CLOSED_LOOP_SCENARIO = "hover-recovery"
CLOSED_LOOP_DURATION = 2.0
_SIM_BATCH = 1000


#: Sensors of the ``observability_rank`` metric: the IMU an ionocraft carries (docs/observability.md).
OBSERVABILITY_SENSORS = ("gyro", "accelerometer")


@register_metric("observability_rank", columns={"observability_rank": "int"}, units="",
                 description="observability rank at hover from the onboard IMU (gyro, accelerometer): "
                             "ionocraft.analysis.observability, the controllability test on (A^T, C^T)")
def _observability_rank(vehicle, model="paper"):
    return observability(vehicle, OBSERVABILITY_SENSORS, model=model).rank


@register_metric("stlc", columns={"stlc": "str", "accessibility_rank": "int"},
                 units={"stlc": "", "accessibility_rank": ""},
                 description="small-time local controllability at hover (yes / no / undecided) and the Lie-algebra "
                             "accessibility rank, brackets of depth <= 4 (ionocraft.analysis.stlc; 0.1-0.4 s a design)")
def _stlc(vehicle, model="paper"):
    res = accessibility(vehicle, model=model, depth=4, stlc=True)
    return {"stlc": res.stlc, "accessibility_rank": res.rank}


@register_metric("closed_loop", columns=("settling_time", "saturation_fraction", "max_attitude"), batched=True,
                 units={"settling_time": "s", "saturation_fraction": "", "max_attitude": "rad"},
                 description=f"hover LQR, {CLOSED_LOOP_DURATION:g} s of the '{CLOSED_LOOP_SCENARIO}' scenario "
                             "(ionocraft.simulation): settling time (s, empty if not settled), fraction of the "
                             "time a thruster saturates, largest |pitch| or |roll| (rad); a diverging run fails")
def _closed_loop(batch):
    errors = batch.hover_errors()
    a, b = batch.linearization
    rank = batch_controllability_rank(a, b)
    for j in np.flatnonzero((rank >= 0) & (rank < a.shape[1])):
        errors[j] = f"uncontrollable hover linearization (rank {rank[j]} < {a.shape[1]}): no hover LQR"
    out = {c: np.full(batch.n, np.nan) for c in ("settling_time", "saturation_fraction", "max_attitude")}
    ok = np.flatnonzero([e is None for e in errors])
    thrust = batch.hover.thrust
    for start in range(0, ok.size, _SIM_BATCH):
        idx = ok[start:start + _SIM_BATCH]
        vehicles = batch.vehicles.subset(idx)          # the designs as arrays: no per-design Vehicle objects
        # the hover LQRs of all designs in one batched Riccati solve, from the batch's trim and Jacobians
        controllers = batch_hover_lqr(vehicles, thrust[idx], a[idx], b[idx], model=batch.model)
        # each chunk is a short run: the kernel flies it one by one until the sweep has run long enough
        # in this process to pay for compiling its batched variant (the same numbers either way)
        res = simulate(vehicles, CLOSED_LOOP_SCENARIO, duration=CLOSED_LOOP_DURATION, model=batch.model,
                       controllers=controllers, progress=False)
        # the figures of the runs' summaries, computed for all vehicles at once
        figures = res.vehicle_metrics()
        for k, j in enumerate(idx):
            if res.stop_reason[k] != "completed":
                errors[j] = f"simulation {res.stop_reason[k]}"
        out["settling_time"][idx] = figures["settling_time_s"]
        out["saturation_fraction"][idx] = figures["saturated_fraction"]
        out["max_attitude"][idx] = figures["max_abs_attitude_rad"]
    return MetricValues(out, errors)


# the metrics of other modules register on import (they import the registry, not this module)
from . import survival  # noqa: E402, F401
