"""EHD thruster physics: from volts and amperes to newtons, and back.

One ion thruster (corona emitter, air gap ``d``, collector) obeys two laws:

* thrust from ion current (the paper's eq. 1 with a loss factor ``beta``)::

      F = beta * I * d / mu                      (N; I in A, d in m, mu in m^2/(V s))

  ``beta = 1`` is the paper's ideal law; ``beta = 0.6`` (:data:`BETA_BERKELEY`)
  is the loss factor of the Berkeley group's public ionocraft simulators.
  ``mu`` is the ion mobility of air, 2e-4 m^2/(V s) (:data:`DEFAULT_MOBILITY`,
  the paper's value).

* Townsend's corona law for the current at voltage ``V``::

      I = C * V * (V - V0)   for V > V0,   I = 0 for V <= V0      (A; C in A/V^2, V0 in V)

From these, electrical power ``P = V I`` (W) and thrust per watt
``F / P = beta d / (mu V)`` (N/W), and the inverses::

      I(F) = F mu / (beta d)
      V(I) = (V0 + sqrt(V0^2 + 4 I / C)) / 2     (the root above onset; I <= 0 gives V0)
      V(F) = V(I(F))

Every function is closed-form and vectorized with NumPy broadcasting (the
per-thruster parameters can be arrays of shape (N,) against commands of shape
(..., N)).  The supply law is written once, in :func:`corona_thrust`,
:func:`corona_voltage`, :func:`voltage_drive` and :func:`current_drive`:
NumPy ufunc expressions that take floats as well as arrays, so the compiled
simulation kernel inlines them (numba) and the NumPy functions here call
them.  Voltage is the magnitude of the applied voltage (V >= 0).

>>> e = ThrusterElectrics(gap=500e-6, onset_voltage=1640.0, townsend_C=5e-10, beta=0.6)
>>> round(e.thrust(2000.0) * 1e6, 2)            # uN at 2 kV
540.0
>>> round(e.voltage_for_thrust(540e-6), 6)
2000.0
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from types import MappingProxyType, SimpleNamespace

import numpy as np

from ..errors import VehicleError

__all__ = [
    "DEFAULT_MOBILITY",
    "BETA_IDEAL",
    "BETA_BERKELEY",
    "LOSS_FACTORS",
    "ELECTRICAL_KEYS",
    "ThrusterElectrics",
    "electrical_violations",
    "max_thrust_from_supply",
    "ElectricsArrays",
    "thrust_coefficient",
    "make_supply_law",
    "corona_thrust",
    "corona_voltage",
    "voltage_drive",
    "current_drive",
    "thrust_from_current",
    "current_for_thrust",
    "townsend_current",
    "voltage_for_current",
    "thrust_from_voltage",
    "voltage_for_thrust",
    "electrical_power",
    "thrust_per_watt",
    "vehicle_electrics",
    "electrics_arrays",
]

#: Ion mobility of air (m^2/(V s)), the paper's nominal value (below eq. 1).
DEFAULT_MOBILITY = 2e-4

#: Loss factor of the paper's ideal law, eq. 1: ``F = I d / mu``.
BETA_IDEAL = 1.0

#: Thrust loss factor 0.6 of the Berkeley ionocraft (Drew, Lambert, Schindler,
#: Pister, IEEE RA-L 2018), as used in the authors' public simulators
#: (natolambert/dynamicslearn, ``learn/envs/ionocraft_rigid.py``:
#: ``F = beta I (500e-6) / mu`` with ``beta = .6``, ``mu = 2e-4``).
BETA_BERKELEY = 0.6

#: Named loss factors accepted for ``beta`` in a vehicle file's electrical table.
LOSS_FACTORS = MappingProxyType({"ideal": BETA_IDEAL, "berkeley": BETA_BERKELEY})

#: Keys of an ``[electrical]`` table and their units.
ELECTRICAL_KEYS = MappingProxyType({
    "gap": "m", "onset_voltage": "V", "townsend_C": "A/V^2", "beta": "-",
    "mobility": "m^2/(V s)", "max_voltage": "V",
})


def _out(value):
    """A 0-d result as a Python float, anything else as an array."""
    value = np.asarray(value, dtype=float)
    return float(value) if value.ndim == 0 else value


def thrust_coefficient(gap, beta=BETA_IDEAL, mobility=DEFAULT_MOBILITY):
    """Thrust per ampere of ion current, ``beta d / mu`` (N/A).

    Plain arithmetic, so it also works on SymPy expressions.

    Parameters
    ----------
    gap : float or array_like
        Electrode gap d (m).
    beta : float or array_like, optional
        Thrust loss factor (dimensionless, 0 < beta <= 1), default 1 (eq. 1).
    mobility : float or array_like, optional
        Ion mobility mu (m^2/(V s)), default 2e-4.

    Returns
    -------
    float, array or SymPy expression
        N/A.

    >>> thrust_coefficient(500e-6, 0.6)
    1.5
    """
    return beta * gap / mobility


def make_supply_law(jit=None):
    """The EHD supply law, each function decorated with `jit` (e.g. ``numba.njit(inline="always")``).

    The module's :func:`corona_thrust`, :func:`corona_voltage`,
    :func:`voltage_drive` and :func:`current_drive` are this factory's
    functions undecorated; a compiled kernel instantiates the same source
    with its compiler (the functions call each other, so they are compiled
    together).

    Parameters
    ----------
    jit : callable, optional
        Decorator applied to every function (default none: plain NumPy).

    Returns
    -------
    types.SimpleNamespace
        ``corona_thrust``, ``corona_voltage``, ``voltage_drive``, ``current_drive``.
    """
    wrap = jit if jit is not None else (lambda f: f)

    @wrap
    def corona_thrust(voltage, townsend_C, onset_voltage, thrust_per_current=1.0):
        """Townsend's law times a thrust coefficient: ``k C V (V - V0)`` above onset, 0 at and below it.

        With ``thrust_per_current = 1`` (the default) this is the corona current
        ``I = C V (V - V0)`` (A); with ``k = beta d / mu`` the thrust (N).  One
        expression for floats and NumPy arrays (ufuncs only, no branch), inlined
        by the compiled simulation kernel: a NaN voltage counts as below onset.

        Parameters
        ----------
        voltage : float or numpy.ndarray
            Applied voltage magnitude V (V).
        townsend_C : float or numpy.ndarray
            Townsend coefficient C (A/V^2), > 0.
        onset_voltage : float or numpy.ndarray
            Corona onset voltage V0 (V), >= 0.
        thrust_per_current : float or numpy.ndarray, optional
            Factor k (N/A for a thrust), default 1 (the current itself).

        Returns
        -------
        float or numpy.ndarray
            ``k C V (V - V0)`` (A with k = 1, N with k in N/A), >= 0.

        >>> round(float(corona_thrust(3000.0, 1e-10, 2000.0, 1.5)) * 1e3, 12)     # mN
        0.45
        """
        v = np.fmax(voltage, onset_voltage)
        return thrust_per_current * townsend_C * v * np.fmax(v - onset_voltage, 0.0)


    @wrap
    def corona_voltage(thrust, townsend_C, onset_voltage, thrust_per_current=1.0):
        """Voltage (V) at which :func:`corona_thrust` gives `thrust`: the root above onset.

        ``V = (V0 + sqrt(V0^2 + 4 F / (k C))) / 2``; a demand ``F <= 0`` gives
        ``V0`` (no corona yet).  No supply limit (see :func:`voltage_drive`).
        Floats or NumPy arrays, inlined by the compiled simulation kernel.

        Parameters
        ----------
        thrust : float or numpy.ndarray
            Demand F: thrust (N), or current (A) with ``thrust_per_current = 1``.
        townsend_C : float or numpy.ndarray
            Townsend coefficient C (A/V^2), > 0.
        onset_voltage : float or numpy.ndarray
            Onset voltage V0 (V), >= 0.
        thrust_per_current : float or numpy.ndarray, optional
            Factor k (N/A), default 1.

        Returns
        -------
        float or numpy.ndarray
            Voltage (V), >= V0.

        >>> float(corona_voltage(4.5e-4, 1e-10, 2000.0, 1.5))
        3000.0
        """
        return 0.5 * (onset_voltage + np.sqrt(onset_voltage * onset_voltage + 4.0 * np.maximum(thrust, 0.0)
                                              / (thrust_per_current * townsend_C)))


    @wrap
    def voltage_drive(thrust, thrust_per_current, townsend_C, onset_voltage, max_voltage):
        """A thrust command sent as a supply voltage: the voltage, the thrust it gives, and whether a limit acted.

        The voltage is :func:`corona_voltage` of the command, limited to
        `max_voltage`; the thrust is :func:`corona_thrust` at that voltage (0 for
        a command <= 0).  A limit acts for a negative command (the thruster only
        pushes) and for one beyond the supply.  Floats or NumPy arrays, inlined
        by the compiled simulation kernel.

        Parameters
        ----------
        thrust : float or numpy.ndarray
            Commanded thrust (N).
        thrust_per_current : float or numpy.ndarray
            ``beta d / mu`` (N/A).
        townsend_C : float or numpy.ndarray
            Townsend coefficient C (A/V^2).
        onset_voltage : float or numpy.ndarray
            Onset voltage V0 (V).
        max_voltage : float or numpy.ndarray
            Supply limit (V).

        Returns
        -------
        voltage : float or numpy.ndarray
            Supply voltage (V), in ``[V0, max_voltage]``.
        delivered : float or numpy.ndarray
            Thrust at that voltage (N).
        limited : bool or numpy.ndarray of bool
            A limit acted.

        >>> [float(x) for x in voltage_drive(6e-4, 1.5, 1e-10, 2000.0, 3000.0)[:2]]
        [3000.0, 0.00045]
        """
        root = corona_voltage(thrust, townsend_C, onset_voltage, thrust_per_current)
        voltage = np.minimum(root, max_voltage)
        limited = (thrust < 0.0) | (root > max_voltage)
        return voltage, corona_thrust(voltage, townsend_C, onset_voltage, thrust_per_current), limited


    @wrap
    def current_drive(thrust, thrust_per_current, townsend_C, onset_voltage, max_voltage):
        """A thrust command sent as a supply current: the current, the thrust it gives, and whether a limit acted.

        The current ``F / k`` limited to ``[0, C Vmax (Vmax - V0)]`` (the
        Townsend current at `max_voltage`); the thrust ``k I``.  Floats or NumPy
        arrays, inlined by the compiled simulation kernel.

        Parameters
        ----------
        thrust : float or numpy.ndarray
            Commanded thrust (N).
        thrust_per_current : float or numpy.ndarray
            ``beta d / mu`` (N/A).
        townsend_C : float or numpy.ndarray
            Townsend coefficient C (A/V^2).
        onset_voltage : float or numpy.ndarray
            Onset voltage V0 (V).
        max_voltage : float or numpy.ndarray
            Supply limit (V).

        Returns
        -------
        current : float or numpy.ndarray
            Supply current (A).
        delivered : float or numpy.ndarray
            Thrust of that current (N).
        limited : bool or numpy.ndarray of bool
            A limit acted.

        >>> [float(x) for x in current_drive(6e-4, 1.5, 1e-10, 2000.0, 3000.0)[:2]]
        [0.0003, 0.00045]
        """
        demand = thrust / thrust_per_current
        current = np.minimum(np.maximum(demand, 0.0), corona_thrust(max_voltage, townsend_C, onset_voltage))
        return current, thrust_per_current * current, current != demand

    return SimpleNamespace(corona_thrust=corona_thrust, corona_voltage=corona_voltage, voltage_drive=voltage_drive,
                           current_drive=current_drive)


def _supply_law():
    law = make_supply_law()
    for f in vars(law).values():
        f.__qualname__ = f.__name__
    return law.corona_thrust, law.corona_voltage, law.voltage_drive, law.current_drive


corona_thrust, corona_voltage, voltage_drive, current_drive = _supply_law()


def thrust_from_current(current, gap, beta=BETA_IDEAL, mobility=DEFAULT_MOBILITY):
    """Thrust ``F = beta I d / mu`` (N) of an ion current (eq. 1 with loss factor).

    Parameters
    ----------
    current : float or array_like
        Ion current I (A).
    gap : float or array_like
        Electrode gap d (m).
    beta : float or array_like, optional
        Loss factor (-), default 1.
    mobility : float or array_like, optional
        Ion mobility mu (m^2/(V s)), default 2e-4.

    Returns
    -------
    float or numpy.ndarray
        Thrust (N), broadcast over the inputs.

    >>> round(thrust_from_current(0.5e-3, 500e-6, beta=0.6) * 1e3, 12)   # mN
    0.75
    """
    return _out(np.asarray(current, dtype=float) * thrust_coefficient(
        np.asarray(gap, dtype=float), beta, mobility))


def current_for_thrust(thrust, gap, beta=BETA_IDEAL, mobility=DEFAULT_MOBILITY):
    """Ion current ``I = F mu / (beta d)`` (A) that gives a thrust.

    Parameters
    ----------
    thrust : float or array_like
        Thrust F (N).
    gap : float or array_like
        Electrode gap d (m).
    beta : float or array_like, optional
        Loss factor (-), default 1.
    mobility : float or array_like, optional
        Ion mobility mu (m^2/(V s)), default 2e-4.

    Returns
    -------
    float or numpy.ndarray
        Current (A).

    >>> round(current_for_thrust(0.75e-3, 500e-6, beta=0.6) * 1e3, 12)   # mA
    0.5
    """
    return _out(np.asarray(thrust, dtype=float) / thrust_coefficient(
        np.asarray(gap, dtype=float), beta, mobility))


def townsend_current(voltage, townsend_C, onset_voltage):
    """Corona current ``I = C V (V - V0)`` above onset, 0 at and below it (A).

    Parameters
    ----------
    voltage : float or array_like
        Applied voltage magnitude V (V).
    townsend_C : float or array_like
        Townsend coefficient C (A/V^2), > 0.
    onset_voltage : float or array_like
        Corona onset voltage V0 (V), >= 0.

    Returns
    -------
    float or numpy.ndarray
        Current (A), >= 0.

    >>> townsend_current([1000.0, 3000.0], 1e-10, 2000.0).tolist()
    [0.0, 0.0003]
    """
    return _out(corona_thrust(np.asarray(voltage, dtype=float), np.asarray(townsend_C, dtype=float),
                              np.asarray(onset_voltage, dtype=float)))


def voltage_for_current(current, townsend_C, onset_voltage, max_voltage=math.inf, clip=True):
    """Voltage (V) that drives a corona current: the root above onset.

    ``V = (V0 + sqrt(V0^2 + 4 I / C)) / 2``, the positive root of
    ``C V (V - V0) = I``.  A current ``I <= 0`` gives ``V0`` (no corona yet).

    Parameters
    ----------
    current : float or array_like
        Corona current I (A).
    townsend_C : float or array_like
        Townsend coefficient C (A/V^2).
    onset_voltage : float or array_like
        Onset voltage V0 (V).
    max_voltage : float or array_like, optional
        Supply limit (V); with `clip` the result is at most this.  Default inf.
    clip : bool, optional
        True (default): clip the result to ``[V0, max_voltage]``.  False: the
        exact root (NaN for a negative current), even above `max_voltage`.

    Returns
    -------
    float or numpy.ndarray
        Voltage (V).

    >>> voltage_for_current(3e-4, 1e-10, 2000.0)
    3000.0
    """
    return _supply_voltage(current, 1.0, townsend_C, onset_voltage, max_voltage, clip)


def _supply_voltage(demand, thrust_per_current, townsend_C, onset_voltage, max_voltage, clip):
    """:func:`voltage_drive`'s voltage (`clip`) or the bare root, NaN for a negative demand."""
    demand = np.asarray(demand, dtype=float)
    args = (np.asarray(thrust_per_current, dtype=float), np.asarray(townsend_C, dtype=float),
            np.asarray(onset_voltage, dtype=float))
    with np.errstate(invalid="ignore"):
        if clip:
            return _out(voltage_drive(demand, *args, max_voltage)[0])
        return _out(np.where(demand >= 0, corona_voltage(demand, args[1], args[2], args[0]), np.nan))


def thrust_from_voltage(voltage, gap, townsend_C, onset_voltage, beta=BETA_IDEAL,
                        mobility=DEFAULT_MOBILITY):
    """Thrust (N) at a voltage: ``F = (beta d / mu) C V (V - V0)`` above onset, else 0.

    Parameters
    ----------
    voltage : float or array_like
        Applied voltage magnitude (V).
    gap : float or array_like
        Electrode gap d (m).
    townsend_C : float or array_like
        Townsend coefficient C (A/V^2).
    onset_voltage : float or array_like
        Onset voltage V0 (V).
    beta : float or array_like, optional
        Loss factor (-), default 1.
    mobility : float or array_like, optional
        Ion mobility (m^2/(V s)), default 2e-4.

    Returns
    -------
    float or numpy.ndarray
        Thrust (N).

    >>> round(thrust_from_voltage(3000.0, 1e-3, 1e-10, 2000.0) * 1e3, 12)   # mN
    1.5
    """
    return _out(corona_thrust(np.asarray(voltage, dtype=float), np.asarray(townsend_C, dtype=float),
                              np.asarray(onset_voltage, dtype=float),
                              thrust_coefficient(np.asarray(gap, dtype=float), beta, mobility)))


def voltage_for_thrust(thrust, gap, townsend_C, onset_voltage, beta=BETA_IDEAL,
                       mobility=DEFAULT_MOBILITY, max_voltage=math.inf, clip=True):
    """Voltage (V) that gives a thrust: ``V(I(F))``, the root above onset.

    ``I = F mu / (beta d)``, then ``V = (V0 + sqrt(V0^2 + 4 I / C)) / 2``.

    Behaviour at the limits (with `clip`, the default): a thrust ``<= 0``
    gives the onset voltage ``V0`` (zero current, zero thrust); a thrust above
    the supply's reach gives `max_voltage`, so the thruster saturates at
    ``thrust_from_voltage(max_voltage)``.  A caller that needs to know detects
    saturation as ``thrust > thrust_from_voltage(max_voltage, ...)``.

    Parameters
    ----------
    thrust : float or array_like
        Thrust F (N).
    gap : float or array_like
        Electrode gap d (m).
    townsend_C : float or array_like
        Townsend coefficient C (A/V^2).
    onset_voltage : float or array_like
        Onset voltage V0 (V).
    beta : float or array_like, optional
        Loss factor (-), default 1.
    mobility : float or array_like, optional
        Ion mobility (m^2/(V s)), default 2e-4.
    max_voltage : float or array_like, optional
        Supply limit (V), default inf.
    clip : bool, optional
        Clip to ``[V0, max_voltage]`` (default True); False gives the exact
        root (NaN for a negative thrust).

    Returns
    -------
    float or numpy.ndarray
        Voltage (V).

    >>> voltage_for_thrust(1.5e-3, 1e-3, 1e-10, 2000.0)
    3000.0
    >>> voltage_for_thrust(1.5e-3, 1e-3, 1e-10, 2000.0, max_voltage=2500.0)
    2500.0
    """
    return _supply_voltage(thrust, thrust_coefficient(np.asarray(gap, dtype=float), beta, mobility), townsend_C,
                           onset_voltage, max_voltage, clip)


def electrical_power(voltage, current):
    """Electrical power ``P = V I`` (W).

    Parameters
    ----------
    voltage : float or array_like
        Voltage (V).
    current : float or array_like
        Current (A).

    Returns
    -------
    float or numpy.ndarray
        Power (W).

    >>> electrical_power(2000.0, 1e-4)
    0.2
    """
    return _out(np.asarray(voltage, dtype=float) * np.asarray(current, dtype=float))


def thrust_per_watt(voltage, gap, beta=BETA_IDEAL, mobility=DEFAULT_MOBILITY):
    """Thrust per electrical watt ``F / P = beta d / (mu V)`` (N/W).

    Independent of the current (hence of Townsend's law): ``F / (V I)`` with
    ``F = beta I d / mu``.

    Parameters
    ----------
    voltage : float or array_like
        Voltage (V), > 0.
    gap : float or array_like
        Electrode gap d (m).
    beta : float or array_like, optional
        Loss factor (-), default 1.
    mobility : float or array_like, optional
        Ion mobility (m^2/(V s)), default 2e-4.

    Returns
    -------
    float or numpy.ndarray
        N/W.

    >>> round(thrust_per_watt(2000.0, 500e-6, beta=0.6) * 1e3, 12)   # mN/W
    0.75
    """
    return _out(thrust_coefficient(np.asarray(gap, dtype=float), beta, mobility)
                / np.asarray(voltage, dtype=float))


def electrical_violations(values):
    """The rules an EHD thruster's electrical data must obey, checked for n designs at once.

    The one validation of electrical data: :class:`ThrusterElectrics` checks
    its values with it (n = 1), and the vehicle parser checks every design of
    a sweep with it.

    Parameters
    ----------
    values : mapping of str to numpy.ndarray
        :data:`ELECTRICAL_KEYS` to arrays of shape (n,) (SI units).

    Returns
    -------
    list of (numpy.ndarray, callable)
        In the order the rules are checked: a mask (n,) of the designs that
        break the rule, and ``message(i)`` saying what is wrong with design `i`.

    >>> bad, message = electrical_violations({"gap": np.array([1e-3, -1e-3]), "onset_voltage": np.zeros(2),
    ...     "townsend_C": np.ones(2), "beta": np.ones(2), "mobility": np.ones(2), "max_voltage": np.ones(2)})[0]
    >>> bad.tolist(), message(1)
    ([False, True], 'gap must be > 0 m, got -0.001')
    """
    gap, v0, c = values["gap"], values["onset_voltage"], values["townsend_C"]
    beta, mobility, vmax = values["beta"], values["mobility"], values["max_voltage"]
    with np.errstate(invalid="ignore"):
        return [
            (~((gap > 0) & np.isfinite(gap)), lambda i: f"gap must be > 0 m, got {gap[i]:.6g}"),
            (~((c > 0) & np.isfinite(c)), lambda i: f"townsend_C must be > 0 A/V^2, got {c[i]:.6g}"),
            (~((v0 >= 0) & np.isfinite(v0)), lambda i: f"onset_voltage must be >= 0 V, got {v0[i]:.6g}"),
            (~((beta > 0) & (beta <= 1)), lambda i: f"beta must satisfy 0 < beta <= 1, got {beta[i]:.6g}"),
            (~((mobility > 0) & np.isfinite(mobility)),
             lambda i: f"mobility must be > 0 m^2/(V s), got {mobility[i]:.6g}"),
            (~(vmax > v0), lambda i: f"max_voltage {vmax[i]:.6g} V must be above onset_voltage {v0[i]:.6g} V"),
        ]


def max_thrust_from_supply(values):
    """Thrust (N) at the supply limit, ``(beta d / mu) C Vmax (Vmax - V0)``, for n designs.

    Parameters
    ----------
    values : mapping of str to array_like
        :data:`ELECTRICAL_KEYS` (SI units), scalars or arrays of one shape.

    Returns
    -------
    float or numpy.ndarray

    >>> max_thrust_from_supply({"gap": 1e-3, "onset_voltage": 0.0, "townsend_C": 1e-10, "beta": 1.0,
    ...                         "mobility": 2e-4, "max_voltage": 1e3})
    0.0005
    """
    return (thrust_coefficient(values["gap"], values["beta"], values["mobility"])
            * townsend_current(values["max_voltage"], values["townsend_C"], values["onset_voltage"]))


@dataclass(frozen=True)
class ThrusterElectrics:
    """Electrical description of one EHD thruster, validated on creation.

    Attributes
    ----------
    gap : float
        Electrode gap d (m), > 0.
    onset_voltage : float
        Corona onset voltage V0 (V), >= 0.
    townsend_C : float
        Townsend coefficient C (A/V^2), > 0.
    beta : float
        Thrust loss factor (-), 0 < beta <= 1; 1 is the paper's eq. 1.
    mobility : float
        Ion mobility mu (m^2/(V s)), > 0; default 2e-4.
    max_voltage : float
        Supply limit (V), > onset_voltage; default inf.

    Raises
    ------
    VehicleError
        For a value outside the ranges above.
    """

    gap: float
    onset_voltage: float
    townsend_C: float
    beta: float = BETA_IDEAL
    mobility: float = DEFAULT_MOBILITY
    max_voltage: float = math.inf

    def __post_init__(self):
        for name in ELECTRICAL_KEYS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise VehicleError(f"electrical {name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))
        values = {name: np.array([getattr(self, name)]) for name in ELECTRICAL_KEYS}
        for bad, message in electrical_violations(values):
            if bad[0]:
                raise VehicleError(f"electrical {message(0)}")

    @property
    def thrust_per_current(self):
        """``beta d / mu`` (N/A)."""
        return thrust_coefficient(self.gap, self.beta, self.mobility)

    @property
    def max_current(self):
        """Current at `max_voltage` (A): ``C Vmax (Vmax - V0)``."""
        return townsend_current(self.max_voltage, self.townsend_C, self.onset_voltage)

    @property
    def max_thrust(self):
        """Thrust at `max_voltage` (N): ``(beta d / mu) C Vmax (Vmax - V0)``; see :func:`max_thrust_from_supply`."""
        return max_thrust_from_supply(self.as_dict())

    @property
    def max_power(self):
        """Electrical power at `max_voltage` (W)."""
        return self.max_voltage * self.max_current

    def current(self, voltage):
        """Townsend current (A) at `voltage` (V); see :func:`townsend_current`."""
        return townsend_current(voltage, self.townsend_C, self.onset_voltage)

    def thrust(self, voltage):
        """Thrust (N) at `voltage` (V); see :func:`thrust_from_voltage`."""
        return thrust_from_voltage(voltage, self.gap, self.townsend_C, self.onset_voltage,
                                   self.beta, self.mobility)

    def thrust_from_current(self, current):
        """Thrust (N) of an ion current (A); see :func:`thrust_from_current`."""
        return thrust_from_current(current, self.gap, self.beta, self.mobility)

    def current_for_thrust(self, thrust):
        """Current (A) for a thrust (N); see :func:`current_for_thrust`."""
        return current_for_thrust(thrust, self.gap, self.beta, self.mobility)

    def voltage_for_current(self, current, clip=True):
        """Voltage (V) for a current (A), clipped to [V0, max_voltage] unless `clip` is False."""
        return voltage_for_current(current, self.townsend_C, self.onset_voltage, self.max_voltage, clip)

    def voltage_for_thrust(self, thrust, clip=True):
        """Voltage (V) for a thrust (N), clipped to [V0, max_voltage] unless `clip` is False."""
        return voltage_for_thrust(thrust, self.gap, self.townsend_C, self.onset_voltage, self.beta,
                                  self.mobility, self.max_voltage, clip)

    def power(self, voltage):
        """Electrical power (W) at `voltage` (V): ``V I(V)``."""
        return electrical_power(voltage, self.current(voltage))

    def thrust_per_watt(self, voltage):
        """Thrust per watt (N/W) at `voltage` (V): ``beta d / (mu V)``."""
        return thrust_per_watt(voltage, self.gap, self.beta, self.mobility)

    def as_dict(self):
        """Field name to value (SI units, see :data:`ELECTRICAL_KEYS`)."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class ElectricsArrays:
    """Electrical parameters of a vehicle's N thrusters as arrays of shape (N,).

    Entries of thrusters without electrical data are NaN (and `defined` is
    False there).  Units as in :class:`ThrusterElectrics`.

    Attributes
    ----------
    gap, onset_voltage, townsend_C, beta, mobility, max_voltage : numpy.ndarray, shape (N,)
    thrust_per_current : numpy.ndarray, shape (N,)
        ``beta gap / mobility`` (N/A).
    max_thrust : numpy.ndarray, shape (N,)
        Thrust at max_voltage (N).
    defined : numpy.ndarray of bool, shape (N,)
    """

    gap: np.ndarray
    onset_voltage: np.ndarray
    townsend_C: np.ndarray
    beta: np.ndarray
    mobility: np.ndarray
    max_voltage: np.ndarray
    thrust_per_current: np.ndarray
    max_thrust: np.ndarray
    defined: np.ndarray

    def as_dict(self):
        """Name to array."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


def vehicle_electrics(vehicle):
    """Per-thruster electrical data of a vehicle.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    tuple of ThrusterElectrics or None
        One entry per thruster, None where the vehicle file gives no
        electrical data for that thruster.

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> [round(e.max_voltage) for e in vehicle_electrics(load_vehicle("uw-2020"))]
    [5200, 5200, 5200, 5200]
    """
    return tuple(getattr(t, "electrical", None) for t in vehicle.thrusters)


def electrics_arrays(vehicle, require=False):
    """The electrical parameters of every thruster as NumPy arrays (N,), for simulators.

    With these, thrust from a voltage command ``V`` (shape (..., N)) is
    ``corona_thrust(V, townsend_C, onset_voltage, thrust_per_current)`` and a
    thrust command goes through the supply as :func:`voltage_drive` or
    :func:`current_drive` of the same arrays.

    Parameters
    ----------
    vehicle : Vehicle
    require : bool, optional
        If True, raise :class:`~ionocraft.errors.VehicleError` when any
        thruster has no electrical data (default False: NaN there).

    Returns
    -------
    ElectricsArrays

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> arrays = electrics_arrays(load_vehicle("berkeley-2018"), require=True)
    >>> arrays.gap.tolist(), arrays.beta.tolist()
    ([0.0005, 0.0005, 0.0005, 0.0005], [0.6, 0.6, 0.6, 0.6])
    """
    electrics = vehicle_electrics(vehicle)
    missing = [i + 1 for i, e in enumerate(electrics) if e is None]
    if require and missing:
        raise VehicleError(
            f"{vehicle.name}: thruster{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))} "
            "ha{} no electrical data; add an [electrical] table (gap, onset_voltage, townsend_C, "
            "max_voltage, optional beta and mobility)".format("ve" if len(missing) > 1 else "s"))
    fields = {}
    for name in ELECTRICAL_KEYS:
        fields[name] = np.array([getattr(e, name) if e is not None else np.nan for e in electrics])
    defined = np.array([e is not None for e in electrics], dtype=bool)
    tpc = thrust_coefficient(fields["gap"], fields["beta"], fields["mobility"])
    max_thrust = np.array([e.max_thrust if e is not None else np.nan for e in electrics])
    return ElectricsArrays(thrust_per_current=tpc, max_thrust=max_thrust, defined=defined, **fields)
