"""Thrusters that are not instantaneous: a first-order lag, a rate limit, an EHD supply's voltage slew limit.

A vehicle file may describe its thrusters' response in an ``[actuator]``
table (every thruster alike):

.. code-block:: toml

    [actuator]
    time_constant = 0.005     # s: first-order lag of the delivered thrust behind its command
    rate_limit = 0.05         # N/s: largest |d thrust / dt| (a rotor's spin-up), optional
    voltage_slew_rate = 2e5   # V/s: largest |dV/dt| of an EHD thruster's supply, optional
    source = "assumption"     # where the numbers come from (a reference, or the word assumption)

Like every table of a vehicle file it may also hold ``notes`` and keys of
the user's own, ``x_...`` (:mod:`ionocraft.model.schema`), which it ignores.

The simulator (``simulate(actuator=...)``, ``--actuator-time-constant``,
``--thrust-rate-limit``) advances each thruster once per control step with
the command held over the step: the exact solution of ``tau u' = c - u``,
``u_{k+1} = c + (u_k - c) exp(-dt / tau)``, and applies over the step the
average thrust of that exponential (so each step's impulse is exact); a
change larger than ``rate_limit dt`` is cut to it (a ramp, whose average is
the mean of its ends).  An EHD thruster driven through its supply
(``--actuation voltage`` or ``current``) may also be slew limited: its
supply voltage moves at most ``voltage_slew_rate dt`` per step, a linear
ramp of the voltage, over which the thrust ``k C V (V - V0)`` is quadratic
in V, so Simpson's rule gives its mean exactly.  The thrust limits and the
EHD supply act on the command before the lag; the thrust mismatch gain
after it.  The actuators start at their first command.

>>> act = ActuatorModel(time_constant=0.01, rate_limit=None, source="assumption")
>>> keep, average, step, volt_step = act.step_factors(1e-3)
>>> round(keep, 6), round(average, 6), step, volt_step
(0.904837, 0.951626, inf, inf)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError, VehicleFileError
from .schema import check_keys

__all__ = ["ACTUATOR_KEYS", "ActuatorModel", "actuator_model", "sourced_table"]

#: Keys of the ``[actuator]`` table and their units.
ACTUATOR_KEYS = {"time_constant": "s", "rate_limit": "N/s", "voltage_slew_rate": "V/s", "source": ""}


@dataclass(frozen=True)
class ActuatorModel:
    """The thrusters' response (see the module docstring).

    Attributes
    ----------
    time_constant : float
        First-order lag (s); 0: none.
    rate_limit : float or None
        Largest rate of change of the delivered thrust (N/s); None: none.
    voltage_slew_rate : float or None
        Largest rate of change of an EHD thruster's supply voltage (V/s); None: none.
    source : str
        Where the numbers come from.
    """

    time_constant: float = 0.0
    rate_limit: float | None = None
    source: str = "assumption"
    voltage_slew_rate: float | None = None

    def __post_init__(self):
        tau = self.time_constant
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not (math.isfinite(tau) and tau >= 0):
            raise ParameterError(f"actuator time_constant must be a finite number of seconds >= 0, got {tau!r}")
        rate = self.rate_limit
        if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float))
                                 or not (rate > 0 and not math.isnan(rate))):
            raise ParameterError(f"actuator rate_limit must be a number of N/s > 0, got {rate!r}")
        slew = self.voltage_slew_rate
        if slew is not None and (isinstance(slew, bool) or not isinstance(slew, (int, float))
                                 or not (slew > 0 and not math.isnan(slew))):
            raise ParameterError(f"actuator voltage_slew_rate must be a number of V/s > 0, got {slew!r}")

    @property
    def active(self):
        """True if the thrusters lag or are rate limited."""
        return (self.time_constant > 0 or (self.rate_limit is not None and math.isfinite(self.rate_limit))
                or self.slew_limited)

    @property
    def slew_limited(self):
        """True if an EHD supply's voltage slew limit acts."""
        return self.voltage_slew_rate is not None and math.isfinite(self.voltage_slew_rate)

    def step_factors(self, dt):
        """``(keep, average, max_step, max_volt_step)`` for a step dt (s).

        ``keep = exp(-dt / tau)``: the part of the gap to the command left
        after a step; ``average = (tau / dt) (1 - keep)``: the mean over the
        step of that part; ``max_step = rate_limit dt`` (N, inf without a
        limit); ``max_volt_step = voltage_slew_rate dt`` (V, inf without
        one).  No lag: 0, 0.

        Parameters
        ----------
        dt : float
        """
        tau = float(self.time_constant)
        if tau > 0:
            keep = math.exp(-dt / tau)
            average = tau / dt * -math.expm1(-dt / tau)
        else:
            keep = average = 0.0
        step = math.inf if self.rate_limit is None else float(self.rate_limit) * dt
        volt_step = math.inf if self.voltage_slew_rate is None else float(self.voltage_slew_rate) * dt
        return keep, average, step, volt_step

    def to_dict(self):
        """JSON-ready."""
        out = {"time_constant_s": float(self.time_constant), "rate_limit_N_per_s": self.rate_limit,
               "source": self.source}
        if self.voltage_slew_rate is not None:
            out["voltage_slew_rate_V_per_s"] = self.voltage_slew_rate
        return out


def sourced_table(vehicle, name, keys):
    """A vehicle file's optional ``[name]`` table of the given keys and a required ``source`` (None without one).

    Parameters
    ----------
    vehicle : Vehicle
    name : str
        The table ("actuator", "wind").
    keys : mapping of str to str
        Its keys and their units (``source`` among them).

    Returns
    -------
    dict or None

    Raises
    ------
    VehicleFileError
        Not a table, an unknown key (other than ``notes`` and ``x_...``, see
        :func:`ionocraft.model.schema.check_keys`), or no ``source``.
    """
    table = getattr(vehicle, "spec", {}).get(name)
    if table is None:
        return None
    where = f"{vehicle.name}: [{name}]"
    if not isinstance(table, dict):
        raise VehicleFileError(f"{where} must be a table with keys "
                               + ", ".join(f"{k} ({u})" if u else k for k, u in keys.items()))
    check_keys(table, keys, where)        # also when the vehicle was loaded (check_vehicle_keys)
    source = table.get("source")
    if not isinstance(source, str) or not source.strip():
        raise VehicleFileError(f"{where} needs a source: a reference, or the word \"assumption\"")
    return table


def actuator_model(vehicle):
    """The ``[actuator]`` table of a vehicle's file as an :class:`ActuatorModel` (None without one).

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    ActuatorModel or None

    Raises
    ------
    VehicleFileError
        An unknown key, a value that is not a number, or no ``source``.
    """
    table = sourced_table(vehicle, "actuator", ACTUATOR_KEYS)
    if table is None:
        return None
    where = f"{vehicle.name}: [actuator]"
    source = table["source"]
    values = {}
    for key in ("time_constant", "rate_limit", "voltage_slew_rate"):
        if key in table:
            value = table[key]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise VehicleFileError(f"{where} {key} must be a number ({ACTUATOR_KEYS[key]}), got {value!r}")
            values[key] = float(value)
    try:
        return ActuatorModel(time_constant=values.get("time_constant", 0.0), rate_limit=values.get("rate_limit"),
                             voltage_slew_rate=values.get("voltage_slew_rate"), source=source.strip())
    except ParameterError as exc:
        raise VehicleFileError(f"{where}: {exc}") from None
