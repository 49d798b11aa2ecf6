"""Vehicle sizing: what voltage, current and power hover takes, and what margin is left.

:func:`size_vehicle` takes the hover trim (:func:`~ionocraft.model.trim.hover_trim`)
and, for each thruster with electrical data (:mod:`ionocraft.model.thruster`),
turns its hover thrust into current ``I = F mu / (beta d)``, voltage (the
Townsend root above onset) and power ``P = V I``; thrust per watt is
``beta d / (mu V)``.  Margins:

* ``thrust_to_weight`` = sum of every thruster's maximum thrust / weight
  (the maximum is ``max_thrust``, or the thrust at ``max_voltage``);
* ``max_hover_tilt`` = ``arccos(weight / sum of max thrust)`` (rad), the
  largest tilt common to all thrusters at which their full thrust still
  holds the weight (None below thrust-to-weight 1);
* when the vehicle has a tilt parameter (``alpha``), the largest alpha for
  which :func:`~ionocraft.model.trim.hover_trim` still succeeds, found by
  bisection.  For the EHDAV presets, whose thrusters share the tilt and
  each carry ``m g / (N cos alpha)``, both are the same angle.

>>> from ionocraft.model.vehicle import load_vehicle
>>> r = size_vehicle(load_vehicle("paper-ehdav"))
>>> round(r.thrust_to_weight, 4), round(r.max_hover_tilt, 4), round(r.max_hover_alpha, 4)
(3.0429, 1.2359, 1.2359)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import HoverInfeasibleError
from ..io.display import RichDisplay
from ..io.outputs import jsonable
from ..io.reprs import short_repr
from ..model.thruster import vehicle_electrics
from ..model.trim import hover_trim
from ..units import format_si

__all__ = ["SizingReport", "size_vehicle", "max_hover_tilt", "max_tilt_parameter", "format_si"]

def max_hover_tilt(thrust_to_weight):
    """Largest common tilt (rad) at which full thrust still holds hover: ``arccos(1 / (T/W))``.

    Parameters
    ----------
    thrust_to_weight : float
        Sum of the maximum thrusts over the weight.

    Returns
    -------
    float or None
        Tilt in [0, pi/2] (pi/2 for unlimited thrust), None when
        thrust-to-weight is below 1 (no tilt can hover).

    >>> round(max_hover_tilt(2.0), 6) == round(math.pi / 3, 6)
    True
    """
    if not thrust_to_weight >= 1.0:
        return None
    return float(math.acos(1.0 / thrust_to_weight)) if math.isfinite(thrust_to_weight) else math.pi / 2


def _can_hover(vehicle):
    try:
        hover_trim(vehicle)
        return True
    except HoverInfeasibleError:
        return False


def max_tilt_parameter(vehicle, name="alpha", tolerance=1e-10):
    """Largest value of a tilt parameter (rad) for which hover trim succeeds, by bisection.

    Searches ``[start, upper)`` where start is 0 (or the parameter's lower
    bound if that is positive) and upper is the parameter's upper bound
    (pi/2 if it has none), assuming hover is feasible on an interval starting
    at `start` (true when tilting only reduces the vertical thrust available).

    Parameters
    ----------
    vehicle : Vehicle
    name : str, optional
        Name of the tilt parameter (default ``alpha``).
    tolerance : float, optional
        Width of the final bracket (rad), default 1e-10.

    Returns
    -------
    float or None
        The largest feasible value (rad), the value just below the upper
        bound when every value up to it hovers, or None when the vehicle has
        no such parameter or cannot hover at `start` either.

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> round(max_tilt_parameter(load_vehicle("paper-ehdav")), 6)
    1.235938
    """
    if name not in vehicle.parameters:
        return None
    p = vehicle.parameters[name]
    upper = p.upper if p.upper is not None else math.pi / 2
    start = 0.0 if p.lower is None or p.lower < 0 else p.lower
    nudge = 1e-12 * max(1.0, abs(upper))
    if start == p.lower:
        start += nudge
    if not start < upper:
        return None
    lo, hi = start, upper - nudge

    def feasible(value):
        return _can_hover(vehicle.with_parameters({name: value}))

    if not feasible(lo):
        return None
    if feasible(hi):
        return float(hi)
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return float(lo)


@dataclass(frozen=True, eq=False)
class SizingReport(RichDisplay):
    """Result of :func:`size_vehicle`.  Arrays are per thruster (N,); NaN = unknown.

    Attributes
    ----------
    vehicle : Vehicle
    can_hover : bool
    verdict : str
        One line: why it can or cannot hover.
    hover_thrust : numpy.ndarray or None
        Hover thrust (N), None when it cannot hover.
    required_thrust : numpy.ndarray or None
        When it cannot hover: the thrusts hover would need (N), if defined.
    hover_current, hover_voltage, hover_power, hover_thrust_per_watt : numpy.ndarray or None
        A, V, W, N/W at hover; NaN for a thruster without electrical data.
    max_thrust : numpy.ndarray
        Maximum thrust per thruster (N).
    max_voltage, max_current, max_power : numpy.ndarray
        Voltage (V), current (A) and power (W) at maximum thrust (the voltage
        is the supply limit unless the file gives a lower max_thrust); NaN
        where the electrics are unknown.
    thrust_to_weight : float
        Sum of max_thrust over the weight.
    max_hover_tilt : float or None
        ``arccos(1 / thrust_to_weight)`` (rad).
    tilt_parameter : str or None
        Name of the tilt parameter searched (``alpha``) if the vehicle has it.
    max_hover_alpha : float or None
        Largest tilt-parameter value that still hovers (bisection on hover_trim).
    electrics : str
        ``known`` (every thruster), ``partial`` or ``unknown``.
    """

    def __repr__(self):
        """One line: vehicle and the verdict."""
        return short_repr(self, repr(getattr(self.vehicle, "name", "?")), self.verdict)

    vehicle: object
    can_hover: bool
    verdict: str
    hover_thrust: np.ndarray | None
    required_thrust: np.ndarray | None
    hover_current: np.ndarray | None
    hover_voltage: np.ndarray | None
    hover_power: np.ndarray | None
    hover_thrust_per_watt: np.ndarray | None
    max_thrust: np.ndarray
    max_voltage: np.ndarray
    max_current: np.ndarray
    max_power: np.ndarray
    thrust_to_weight: float
    max_hover_tilt: float | None
    tilt_parameter: str | None
    max_hover_alpha: float | None
    electrics: str

    def _display_title(self):
        return f"sizing of {self.vehicle.name}"

    def _display_rows(self):
        rows = [("can hover", self.can_hover, ""), ("verdict", self.verdict, ""),
                ("thrust-to-weight", self.thrust_to_weight, "")]
        if self.hover_power is not None:
            rows += [("hover power, all thrusters", self.hover_power_total, "W"),
                     ("hover current, all thrusters", self.hover_current_total, "A"),
                     ("hover voltage per thruster", [float(x) for x in self.hover_voltage], "V")]
        if self.max_hover_tilt is not None:
            rows.append(("largest tilt that hovers", self.max_hover_tilt, "rad"))
        return rows

    @property
    def weight(self):
        """Vehicle weight m g (N)."""
        return self.vehicle.weight

    @property
    def hover_power_total(self):
        """Total electrical power at hover (W); NaN if any thruster's electrics are unknown."""
        if self.hover_power is None:
            return math.nan
        return float(np.sum(self.hover_power))

    @property
    def hover_current_total(self):
        """Total current at hover (A); NaN if unknown."""
        return math.nan if self.hover_current is None else float(np.sum(self.hover_current))

    @property
    def hover_thrust_per_watt_total(self):
        """Sum of hover thrusts over total hover power (N/W); NaN if unknown."""
        power = self.hover_power_total
        if self.hover_thrust is None or not power > 0:
            return math.nan
        return float(np.sum(self.hover_thrust)) / power

    @property
    def max_power_total(self):
        """Total electrical power with every thruster at max voltage (W); NaN if unknown."""
        return float(np.sum(self.max_power))

    @property
    def tilt_agrees(self):
        """Whether the bisected tilt parameter equals max_hover_tilt (1e-6 rad); None if not comparable."""
        if self.max_hover_alpha is None or self.max_hover_tilt is None:
            return None
        return bool(abs(self.max_hover_alpha - self.max_hover_tilt) < 1e-6)

    def to_dict(self):
        """JSON-ready dictionary (the ``size --json`` output); unknown values are null."""
        v = self.vehicle

        def lst(a):
            return None if a is None else np.asarray(a, dtype=float).tolist()

        out = {
            "vehicle": v.name, "source": v.source,
            "parameters": {n: {"value": p.value, "unit": p.unit} for n, p in v.parameters.items()},
            "mass": v.mass, "weight": v.weight, "n_thrusters": v.n_thrusters,
            "thruster_names": [t.name for t in v.thrusters],
            "can_hover": self.can_hover, "verdict": self.verdict,
            "electrics": self.electrics,
            "hover_thrust": lst(self.hover_thrust),
            "required_thrust": lst(self.required_thrust),
            "hover_current": lst(self.hover_current),
            "hover_voltage": lst(self.hover_voltage),
            "hover_power": lst(self.hover_power),
            "hover_thrust_per_watt": lst(self.hover_thrust_per_watt),
            "hover_current_total": self.hover_current_total,
            "hover_power_total": self.hover_power_total,
            "hover_thrust_per_watt_total": self.hover_thrust_per_watt_total,
            "max_thrust": lst(self.max_thrust),
            "max_voltage": lst(self.max_voltage),
            "max_current": lst(self.max_current),
            "max_power": lst(self.max_power),
            "max_power_total": self.max_power_total,
            "thrust_to_weight": self.thrust_to_weight,
            "max_hover_tilt": self.max_hover_tilt,
            "tilt_parameter": self.tilt_parameter,
            "max_hover_alpha": self.max_hover_alpha,
            "max_hover_alpha_agrees": self.tilt_agrees,
            "units": {"thrust": "N", "current": "A", "voltage": "V", "power": "W",
                      "thrust_per_watt": "N/W", "tilt": "rad", "mass": "kg", "weight": "N"},
        }
        return jsonable(out)

    def text(self):
        """Readable multi-line report (the ``size`` output)."""
        v = self.vehicle
        lines = [f"vehicle {v.name}" + (f" ({v.source})" if v.source and v.source != v.name else ""),
                 f"  mass {format_si(v.mass * 1e3, 'g')}, weight {format_si(v.weight, 'N')}, "
                 f"{v.n_thrusters} thrusters, electrical data: {self.electrics}"]
        if self.tilt_parameter:
            p = v.parameters[self.tilt_parameter]
            lines[-1] += f", {self.tilt_parameter} = {p.value:.4g} rad"
        lines.append("")
        header = f"  {'thruster':<10} {'thrust':>10} {'current':>10} {'voltage':>10} {'power':>10} {'thrust/W':>11}"
        if self.can_hover:
            lines.append("hover (level, least-norm trim):")
            lines.append(header)
            for i, t in enumerate(v.thrusters):
                lines.append(f"  {t.name:<10} {format_si(self.hover_thrust[i], 'N'):>10} "
                             f"{format_si(self.hover_current[i], 'A'):>10} "
                             f"{format_si(self.hover_voltage[i], 'V'):>10} "
                             f"{format_si(self.hover_power[i], 'W'):>10} "
                             f"{format_si(self.hover_thrust_per_watt[i], 'N/W'):>11}")
            lines.append(f"  {'total':<10} {format_si(float(np.sum(self.hover_thrust)), 'N'):>10} "
                         f"{format_si(self.hover_current_total, 'A'):>10} {'':>10} "
                         f"{format_si(self.hover_power_total, 'W'):>10} "
                         f"{format_si(self.hover_thrust_per_watt_total, 'N/W'):>11}")
            if self.electrics != "known":
                lines.append("  (current, voltage and power unknown where the vehicle file has no "
                             "[electrical] data)")
        else:
            lines.append("hover: not possible (see verdict)")
        lines.append("")
        lines.append("at maximum thrust:")
        lines.append(header[:header.rindex("power") + len("power")])
        for i, t in enumerate(v.thrusters):
            volts = format_si(self.max_voltage[i], "V")
            lines.append(f"  {t.name:<10} {format_si(self.max_thrust[i], 'N'):>10} "
                         f"{format_si(self.max_current[i], 'A'):>10} {volts:>10} "
                         f"{format_si(self.max_power[i], 'W'):>10}")
        lines.append(f"  thrust-to-weight (sum of max thrust / weight): {self.thrust_to_weight:.4g}")
        if self.max_hover_tilt is None:
            lines.append("  max hover tilt: none (thrust-to-weight below 1)")
        else:
            lines.append(f"  max hover tilt arccos(W / sum F_max): {self.max_hover_tilt:.6g} rad "
                         f"({math.degrees(self.max_hover_tilt):.4g} deg)")
        if self.tilt_parameter:
            if self.max_hover_alpha is None:
                lines.append(f"  largest {self.tilt_parameter} with a hover trim: none")
            else:
                agree = {True: " (agrees)", False: " (differs: thrusters do not share one tilt)",
                         None: ""}[self.tilt_agrees]
                lines.append(f"  largest {self.tilt_parameter} with a hover trim (bisection): "
                             f"{self.max_hover_alpha:.6g} rad ({math.degrees(self.max_hover_alpha):.4g} deg){agree}")
        lines.append("")
        lines.append(f"verdict: {self.verdict}")
        return "\n".join(lines)


def size_vehicle(vehicle, tilt_parameter="alpha"):
    """Hover electrics and thrust margins of a vehicle.

    Parameters
    ----------
    vehicle : Vehicle
    tilt_parameter : str or None, optional
        Name of the tilt parameter to search by bisection (default
        ``alpha``); skipped when the vehicle has no such parameter or None.

    Returns
    -------
    SizingReport
        Never raises for a vehicle that cannot hover: `can_hover` is False
        and `verdict` carries the :class:`~ionocraft.errors.HoverInfeasibleError`
        message.
    """
    electrics = vehicle_electrics(vehicle)
    known = [e is not None for e in electrics]
    state = "known" if all(known) else ("unknown" if not any(known) else "partial")
    max_thrust = vehicle.thrust_limits[:, 1]

    def per_thruster(fn):
        return np.array([fn(e, i) if e is not None else np.nan for i, e in enumerate(electrics)], dtype=float)

    # At maximum thrust: the supply limit, unless the file gives a lower max_thrust.
    max_current = per_thruster(lambda e, i: e.current_for_thrust(max_thrust[i]))
    max_voltage = per_thruster(lambda e, i: e.voltage_for_thrust(max_thrust[i]))
    max_power = max_voltage * max_current
    thrust_to_weight = float(np.sum(max_thrust)) / vehicle.weight

    hover = required = None
    current = voltage = power = tpw = None
    try:
        trim = hover_trim(vehicle)
    except HoverInfeasibleError as exc:
        can_hover = False
        reason = str(exc)
        prefix = f"{vehicle.name} cannot hover: "
        verdict = f"cannot hover: {reason[len(prefix):] if reason.startswith(prefix) else reason}"
        required = exc.required_thrust
    else:
        can_hover = True
        hover = trim.thrust
        current = per_thruster(lambda e, i: e.current_for_thrust(hover[i]))
        voltage = per_thruster(lambda e, i: e.voltage_for_thrust(hover[i]))
        power = voltage * current
        tpw = per_thruster(lambda e, i: e.thrust_per_watt(voltage[i]))
        margin = float(np.min(trim.margin))
        verdict = (f"can hover: thrust-to-weight {thrust_to_weight:.3g}, smallest margin to a thrust "
                   f"limit {format_si(margin, 'N')}")
        if state == "known":
            verdict += f", hover power {format_si(float(np.sum(power)), 'W')}"
        else:
            verdict += ", electrics unknown"
    search = tilt_parameter if tilt_parameter and tilt_parameter in vehicle.parameters else None
    alpha = max_tilt_parameter(vehicle, search) if search else None
    return SizingReport(
        vehicle=vehicle, can_hover=can_hover, verdict=verdict, hover_thrust=hover,
        required_thrust=None if required is None else np.asarray(required, dtype=float),
        hover_current=current, hover_voltage=voltage, hover_power=power, hover_thrust_per_watt=tpw,
        max_thrust=np.asarray(max_thrust, dtype=float), max_voltage=max_voltage, max_current=max_current,
        max_power=max_power, thrust_to_weight=thrust_to_weight,
        max_hover_tilt=max_hover_tilt(thrust_to_weight), tilt_parameter=search, max_hover_alpha=alpha,
        electrics=state,
    )
