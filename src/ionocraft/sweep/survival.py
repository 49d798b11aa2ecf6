"""Survival of thruster failures: sweep metrics, design constraints and a Monte Carlo rate under arcing.

Three answers to "does this design survive a lost thruster?":

* **static** (metric ``one_failure``): for each single lost thruster, a
  relaxed hover (hover in place while spinning, :mod:`ionocraft.analysis.relaxed_hover`)
  of the remaining thrusters within their limits, batched over the designs
  (:func:`ionocraft.analysis.failure_hover.single_failure_hover`); columns
  ``survives_one_failure`` (a ``--constraint`` of ``ionocraft design``),
  ``one_failure_margin`` (N: the worst failure's headroom below the upper
  thrust limits, negative: by how much it is short), ``one_failure_worst``,
  ``one_failure_spin`` and ``one_failure_controllable``;
* **simulated** (metric ``survival``): each thruster in turn is lost
  (``kind=off``) at :data:`SURVIVAL_AT` s in a level hover, and the vehicle
  must keep its position within :data:`SURVIVAL_BOUND` m of the hover point
  for :data:`SURVIVAL_HOLD` s after, under :data:`SURVIVAL_CONTROLLER`: one
  batched :func:`~ionocraft.simulation.simulate` call of all designs per lost
  thruster (``survival_half``: each thruster in turn keeps half its thrust,
  ``kind=gain``).  :func:`register_survival_metric` registers the same metric with
  another bound, time, fault kind, controller or simulate options (the hook
  for a detection delay and reconfiguration, when ``simulate`` has them);
* **Monte Carlo** (:func:`survival_rate`, ``ionocraft survival``): the
  fraction of vehicles that keep their position within the bound for the
  whole run under faults with random events (``kind=arcing``: dropouts at a
  rate, drawn per vehicle), and :func:`survival_table` over arcing rates and
  controllers.

Position error is the distance of the centre of mass from the hover point,
at every step (records of every step); a vehicle that stops (pitch or roll
beyond 90 deg, a diverged state) has not survived.

>>> from ionocraft.model.vehicle import load_vehicle
>>> r = survival_rate(load_vehicle("paper-ehdav"), ["thruster=1,kind=arcing,rate=2,duration=0.002"],
...                   n_vehicles=4, duration=0.3)
>>> r.n_vehicles, 0.0 <= r.rate <= 1.0
(4, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis.failure_hover import single_failure_hover
from ..analysis.linear_controllability import batch_controllability_rank
from ..control import registry
from ..errors import ParameterError
from ..model.faults import Fault, parse_fault
from ..simulation import Scenario, SettlingBand, simulate
from .registry import MetricValues, register_metric

__all__ = ["SURVIVAL_BOUND", "SURVIVAL_AT", "SURVIVAL_HOLD", "SURVIVAL_CONTROLLER", "SurvivalRate",
           "expand_faults", "failure_survival", "register_survival_metric", "survival_rate", "survival_table",
           "position_errors", "hold_scenario"]

#: Default bound (m) on the distance from the hover point.
SURVIVAL_BOUND = 0.5
#: Default time (s) of the failure in a level hover (the simulated metric).
SURVIVAL_AT = 0.1
#: Default time (s) the position must be held after the failure (the simulated metric).
SURVIVAL_HOLD = 1.0
#: Default controller of the simulated metric.
SURVIVAL_CONTROLLER = "lqr"
#: Designs per simulate call of the simulated metric (records of every step: ~10 MB per 100 designs and s).
_SIM_BATCH = 200
#: Vehicle-records a survival run keeps at most (the error statistics; the bound is checked at every step).
_MAX_RECORDS = 1_000_000


def position_errors(result):
    """Largest distance (m) of each vehicle from its reference position over the records; NaN if it stopped.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    numpy.ndarray, shape (N,)
    """
    p = result.states[:, :, [0, 2, 4]] - result.reference[:, None, [0, 2, 4]]
    with np.errstate(invalid="ignore"):
        err = np.sqrt(np.nanmax(np.sum(p * p, axis=2), axis=1))
    done = np.array([s == "completed" for s in result.stop_reason], dtype=bool)
    return np.where(done, err, np.nan)


def hold_scenario(bound):
    """The scenario of a survival run: a level hover at the origin, held; its band is the position bound.

    The kernel checks the band at every step, whatever is recorded: a vehicle
    survives when it never leaves it and completes the run (its settling
    time is 0).

    Parameters
    ----------
    bound : float
        Largest distance (m) from the hover point.

    Returns
    -------
    Scenario
    """
    if not (isinstance(bound, (int, float)) and not isinstance(bound, bool) and math.isfinite(bound) and bound > 0):
        raise ParameterError(f"the survival bound must be a distance > 0 (m), got {bound!r}")
    return Scenario(name="survival-hold", description=f"hold a level hover at the origin within {bound:g} m",
                    duration=2.0, settling=(SettlingBand(("x", "y", "z"), "norm", 0.0, float(bound), "position"),))


def _fly(vehicles, bound, duration, n_vehicles=1, **options):
    """(held (N,), largest distance over the records (N,), result) of a survival run."""
    dt = options.get("dt") or 1e-3
    count = getattr(vehicles, "n_designs", None) or n_vehicles
    every = max(1, math.ceil(count * duration / dt / _MAX_RECORDS))
    res = simulate(vehicles, hold_scenario(bound), duration=duration, n_vehicles=n_vehicles, record_every=every,
                   progress=False, **options)
    held = res.step_metrics["settling_time_s"] == 0.0          # never outside the band, and completed
    return np.asarray(held, dtype=bool), position_errors(res), res


def _controller_keywords(controller, controllable_subsystem):
    """simulate()'s keywords for a controller: controllable_subsystem where it applies (an LQR of its own)."""
    spec = registry.get(controller)
    takes = spec.law == "lqr" and not spec.integral and not spec.own_design
    return {"controller": controller, **({"controllable_subsystem": True} if controllable_subsystem and takes
                                         else {})}


def failure_survival(vehicles, bound=SURVIVAL_BOUND, at=SURVIVAL_AT, hold=SURVIVAL_HOLD,
                     controller=SURVIVAL_CONTROLLER, kind="off", value=0.0, model="paper", simulate_options=None):
    """Whether each design keeps its position within `bound` after losing each thruster in turn.

    For each thruster j: one :func:`~ionocraft.simulation.simulate` call of
    every design, level hover at the origin, ``Fault(j, kind, at=at,
    value=value)``, for ``at + hold`` s.

    Parameters
    ----------
    vehicles : BatchVehicles or Vehicle
        The designs (a Vehicle: one).
    bound : float, optional
        Largest distance (m) from the hover point (default :data:`SURVIVAL_BOUND`).
    at, hold : float, optional
        Failure time and the time held after it (s).
    controller : str, optional
        Any controller of :mod:`ionocraft.control.registry`.
    kind : {'off', 'stuck', 'gain'}, optional
        The fault (``value``: a stuck thrust in N, a gain's fraction).
    value : float, optional
    model : str, optional
    simulate_options : dict, optional
        More keywords of :func:`~ionocraft.simulation.simulate` (e.g. a
        detection delay and reconfiguration once it has them, ``damping``,
        ``dt``).

    Returns
    -------
    dict
        ``held`` (n,) bool: for every lost thruster; ``error`` (n, M): the
        largest distance (m; NaN: the run stopped); ``worst_error`` (n,);
        ``worst`` (n,): the thruster whose loss gives it (from 1).
    """
    hold_scenario(bound)
    if not (math.isfinite(hold) and hold > 0):
        raise ParameterError(f"survival hold must be a time > 0 (s), got {hold}")
    m = vehicles.n_thrusters
    n = getattr(vehicles, "n_designs", 1)
    error = np.full((n, m), np.nan)
    options = dict(simulate_options or {})
    held = np.ones(n, dtype=bool)
    for j in range(m):
        ok, error[:, j], _ = _fly(vehicles, bound, at + hold, model=model, controller=controller,
                                  faults=[Fault(j + 1, kind, at=at, value=value)], **options)
        held &= ok
    filled = np.where(np.isnan(error), np.inf, error)
    worst = np.argmax(filled, axis=1)
    return {"held": held, "error": error, "worst_error": error[np.arange(n), worst], "worst": worst + 1}


def register_survival_metric(name="survival", bound=SURVIVAL_BOUND, at=SURVIVAL_AT, hold=SURVIVAL_HOLD,
                             controller=SURVIVAL_CONTROLLER, kind="off", value=0.0, simulate_options=None,
                             replace=False):
    """Register a simulated survival metric: columns ``NAME_held``, ``NAME_max_error``, ``NAME_worst``.

    Parameters
    ----------
    name : str, optional
        Metric name and column prefix (default ``survival``, the built-in one).
    bound, at, hold, controller, kind, value, simulate_options : optional
        As for :func:`failure_survival`.
    replace : bool, optional
        Replace a metric of that name.

    Returns
    -------
    callable
        The batched metric function.
    """
    registry.get(controller)            # an unknown controller: one line now, not per design
    held_col, err_col, worst_col = f"{name}_held", f"{name}_max_error", f"{name}_worst"
    what = {"off": "lost", "gain": f"left with {value:g} of its thrust",
            "stuck": f"stuck at {value:g} N"}.get(kind, kind)

    def metric(batch):
        errors = batch.hover_errors()
        spec = registry.get(controller)
        if spec.needs_linearization:
            a, b = batch.linearization
            rank = batch_controllability_rank(a, b)
            for j in np.flatnonzero((rank >= 0) & (rank < a.shape[1])):
                errors[j] = f"uncontrollable hover linearization (rank {rank[j]} < {a.shape[1]}): no {controller}"
        out = {held_col: np.full(batch.n, np.nan), err_col: np.full(batch.n, np.nan),
               worst_col: np.full(batch.n, np.nan)}
        ok = np.flatnonzero([e is None for e in errors])
        for start in range(0, ok.size, _SIM_BATCH):
            idx = ok[start:start + _SIM_BATCH]
            got = failure_survival(batch.vehicles.subset(idx), bound, at, hold, controller, kind, value,
                                   batch.model, simulate_options)
            out[held_col][idx] = got["held"]
            out[err_col][idx] = got["worst_error"]
            out[worst_col][idx] = got["worst"]
        return MetricValues(out, errors)

    register_metric(name, columns={held_col: "bool", err_col: "float", worst_col: "int"}, batched=True,
                    units={held_col: "", err_col: "m", worst_col: ""}, replace=replace,
                    description=(f"each thruster {what} in turn at {at:g} s in a level hover under {controller}: "
                                 f"position within {bound:g} m for {hold:g} s after ({held_col}), the largest "
                                 "distance (m, empty: a run stopped) and the thruster whose fault gives it (one "
                                 "simulate call of all designs per thruster)"))(metric)
    return metric


@register_metric("one_failure", columns={"survives_one_failure": "bool", "one_failure_margin": "float",
                                         "one_failure_worst": "int", "one_failure_spin": "float",
                                         "one_failure_controllable": "bool"}, batched=True,
                 units={"survives_one_failure": "", "one_failure_margin": "N", "one_failure_worst": "",
                        "one_failure_spin": "rad/s", "one_failure_controllable": ""},
                 description="a relaxed hover (hover in place spinning) for the loss of any one thruster, within "
                             "the thrust limits; margin (N): the worst failure's headroom below the upper limits "
                             "(negative: short by that much); the worst thruster; the largest spin rate; whether "
                             "every reduced attitude is controllable (a batched multistart: 50-200 designs/s)")
def _one_failure(batch):
    bv = batch.vehicles
    limits = np.stack([bv.min_thrust, bv.max_thrust], axis=-1)
    res = single_failure_hover(bv.allocation_matrix(), limits, bv.inertia, bv.damping, bv.weight)
    errors = [None if np.isfinite(mg) else f"no relaxed hover found, even beyond the thrust limits, without "
              f"thruster {w}" for mg, w in zip(res.margin, res.worst)]
    spin = np.nanmax(np.abs(np.where(np.isnan(res.rate), 0.0, res.rate)), axis=1)
    return MetricValues({"survives_one_failure": res.survives.astype(float), "one_failure_margin": res.margin,
                         "one_failure_worst": res.worst.astype(float), "one_failure_spin": spin,
                         "one_failure_controllable": np.all(res.controllable, axis=1).astype(float)}, errors)


register_survival_metric()
#: The simulated metric of a thruster that keeps half its thrust (erosion, a weak supply): ``survival_half``.
register_survival_metric("survival_half", kind="gain", value=0.5)


# --------------------------------------------------------------------------- Monte Carlo

def expand_faults(faults, n_thrusters):
    """Faults of specs, dicts or Fault objects; ``thruster=all`` in a spec gives one fault per thruster.

    Parameters
    ----------
    faults : sequence of (str, dict or Fault)
    n_thrusters : int

    Returns
    -------
    list of Fault
    """
    out = []
    for f in faults:
        if isinstance(f, Fault):
            out.append(f)
            continue
        if isinstance(f, dict):
            f = ",".join(f"{k}={v}" for k, v in f.items())
        parts = [p.strip() for p in str(f).split(",")]
        every = [i for i, p in enumerate(parts) if p.replace(" ", "") == "thruster=all"]
        if not every:
            out.append(parse_fault(f))
            continue
        for k in range(1, n_thrusters + 1):
            parts[every[0]] = f"thruster={k}"
            out.append(parse_fault(",".join(parts)))
    return out


@dataclass(frozen=True)
class SurvivalRate:
    """The survival of a Monte Carlo under faults (:func:`survival_rate`).

    Attributes
    ----------
    rate : float
        Fraction of the vehicles whose position stayed within `bound` for the whole run.
    survived, stopped, n_vehicles : int
        Vehicles that survived, that stopped (diverged), and all.
    bound, duration : float
        m and s.
    controller : str
    faults : list of dict
    error_m : dict
        Median, 95th percentile and largest distance (m) from the hover point of the vehicles that completed,
        over the records (every step up to a million vehicle-steps, then every k-th step).
    dropouts : int
        Arcing dropouts drawn over all vehicles.
    """

    rate: float
    survived: int
    stopped: int
    n_vehicles: int
    bound: float
    duration: float
    controller: str
    faults: list = field(default_factory=list)
    error_m: dict = field(default_factory=dict)
    dropouts: int = 0

    def to_dict(self):
        """JSON-ready dict."""
        return {"survival_rate": self.rate, "survived": self.survived, "stopped": self.stopped,
                "n_vehicles": self.n_vehicles, "bound_m": self.bound, "duration_s": self.duration,
                "controller": self.controller, "faults": self.faults, "position_error_m": self.error_m,
                "arcing_dropouts": self.dropouts,
                "definition": "position within bound_m of the hover point at every step of the run, and the run "
                              "completed (no pitch or roll beyond 90 deg, no diverged state)"}


def survival_rate(vehicle, faults, n_vehicles=200, duration=2.0, bound=SURVIVAL_BOUND, controller="lqr", seed=0,
                  model="paper", controllable_subsystem=False, **simulate_options):
    """The fraction of `n_vehicles` that keep their position within `bound` for `duration` s under `faults`.

    Every vehicle starts in a level hover at the origin; random fault events
    (``kind=arcing``) are drawn per vehicle from `seed`; one simulate call.

    Parameters
    ----------
    vehicle : Vehicle
    faults : sequence of (str, dict or Fault)
        As :func:`expand_faults` takes them (``thruster=all``: each thruster).
    n_vehicles : int, optional
    duration : float, optional
        s.
    bound : float, optional
        m.
    controller : str, optional
    seed : int, optional
    model : str, optional
    controllable_subsystem : bool, optional
        An LQR on the controllable part (a flat ionocraft: yaw is not), for the controllers it applies to
        (``lqr``, ``lqr-allocation``); the others ignore it.
    **simulate_options
        More keywords of :func:`~ionocraft.simulation.simulate` (``uncertainty``, ``dt``, ...).

    Returns
    -------
    SurvivalRate
    """
    faults = expand_faults(faults, vehicle.n_thrusters)
    held, err, res = _fly(vehicle, bound, duration, n_vehicles=n_vehicles, faults=faults, seed=seed, model=model,
                          **_controller_keywords(controller, controllable_subsystem), **simulate_options)
    survived = int(np.sum(held))
    done = err[np.isfinite(err)]
    stats = ({"median": float(np.median(done)), "p95": float(np.percentile(done, 95)), "max": float(done.max())}
             if done.size else {"median": None, "p95": None, "max": None})
    events = res.provenance.get("settings", {}).get("fault_events", {}) or {}
    dropouts = int(sum((events.get("dropouts_per_vehicle") or {}).values()))
    return SurvivalRate(rate=survived / n_vehicles, survived=survived, stopped=int(np.sum(np.isnan(err))),
                        n_vehicles=int(n_vehicles), bound=float(bound), duration=float(res.run_time.max()),
                        controller=controller, faults=[f.to_dict() for f in faults], error_m=stats,
                        dropouts=dropouts)


def survival_table(vehicle, faults, rates, controllers, **options):
    """:func:`survival_rate` for each arcing rate (replacing the rate of every arcing fault) and controller.

    Parameters
    ----------
    vehicle : Vehicle
    faults : sequence
        As for :func:`survival_rate`; at least one ``kind=arcing``.
    rates : sequence of float
        Events per second (> 0).
    controllers : sequence of str
    **options
        More keywords of :func:`survival_rate`.

    Returns
    -------
    list of SurvivalRate
        Rate-major: all controllers at the first rate, then the next.
    """
    faults = expand_faults(faults, vehicle.n_thrusters)
    if not any(f.kind == "arcing" for f in faults):
        raise ParameterError("--rates replaces the rate of the arcing faults: give a --fault with kind=arcing")
    for r in rates:
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise ParameterError(f"an arcing rate must be > 0 (events/s), got {r}")
    for c in controllers:
        registry.get(c)
    out = []
    for r in rates:
        these = [Fault(**{**f.to_dict(), "until": f.until, "rate": float(r)}) if f.kind == "arcing" else f
                 for f in faults]
        out += [survival_rate(vehicle, these, controller=c, **options) for c in controllers]
    return out
