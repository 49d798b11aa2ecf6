"""The control-affine form ``x' = f(x) + sum_i g_i(x) v_i`` of a vehicle around an operating thrust.

Both dynamic models are affine in the body wrench (translation ``R F_body / m``,
rotation torque over inertia, mapped to Euler-angle accelerations), hence in
the thrusts.  Around an operating thrust ``u0`` (the hover trim by default)::

    x' = f(x) + sum_i g_i(x) v_i,     f(x) = F(x, u0),   g_i(x) = dF/du_i (x),   v = u - u0

SymPy matrices built from the single model source
(:func:`ionocraft.model.linearization.symbolic_model`), with numeric
evaluation through :mod:`ionocraft.model.dynamics`.  The Lie brackets of
:mod:`ionocraft.analysis.lie` and the invariants of
:mod:`ionocraft.analysis.conserved` start from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..errors import ParameterError
from ..model.dynamics import check_model, check_thrust, vehicle_derivative
from ..model.linearization import body_wrench, jacobians, symbolic_model
from ..model.trim import hover_trim
from .taylor import CLEAN

__all__ = ["ControlAffineForm", "control_affine_form", "operating_wrench"]


@dataclass(frozen=True, eq=False)
class ControlAffineForm:
    """``x' = f(x) + G(x) v`` of a vehicle and model around an operating thrust.

    The SymPy matrices are built on first use (the numeric methods and the
    Taylor fields of :func:`ionocraft.analysis.lie.taylor_fields` never need
    them, so the Lie-bracket rank does not import SymPy).

    Attributes
    ----------
    model : str
    vehicle : Vehicle
    thrust : numpy.ndarray, shape (N,)
        Operating thrust u0 (N); ``v = u - u0``.
    symbolic : bool
        Whether the SymPy matrices keep the vehicle's parameters as symbols.
    state_symbols : tuple of sympy.Symbol
        The 12 states, paper order.
    drift : sympy.Matrix, shape (12, 1)
        f(x) = F(x, u0).
    input_fields : sympy.Matrix, shape (12, N)
        Column i is g_i(x) = dF/du_i (x) (per N of thruster i).
    wrench_fields : sympy.Matrix, shape (12, 6)
        dF/dw (x) for the body wrench (force x, y, z per N; torque roll x,
        pitch y, yaw z per N m); ``input_fields = wrench_fields @ allocation``.
    symbols : dict
        Parameter name to SymPy symbol when built with ``symbolic=True``
        (empty otherwise: the vehicle's numbers are substituted).
    """

    model: str
    vehicle: object
    thrust: np.ndarray
    symbolic: bool = False

    @cached_property
    def _sympy(self):
        """(state symbols, drift, input fields, wrench fields, parameter symbols), built once."""
        return _symbolic_form(self.vehicle, self.model, self.thrust, self.symbolic)

    @property
    def state_symbols(self):
        return self._sympy[0]

    @property
    def drift(self):
        return self._sympy[1]

    @property
    def input_fields(self):
        return self._sympy[2]

    @property
    def wrench_fields(self):
        return self._sympy[3]

    @property
    def symbols(self):
        return self._sympy[4]

    def drift_at(self, state):
        """Numeric f(x) (NumPy, batched over leading dimensions of `state`).

        Parameters
        ----------
        state : array_like, shape (..., 12)

        Returns
        -------
        numpy.ndarray, shape (..., 12)
        """
        state = np.asarray(state, dtype=float)
        return vehicle_derivative(self.vehicle, state, np.broadcast_to(self.thrust, state.shape[:-1]
                                                                       + self.thrust.shape), self.model)

    def input_fields_at(self, state):
        """Numeric G(x) = [g_1 ... g_N] (exact Jacobian of the model in the thrust).

        Parameters
        ----------
        state : array_like, shape (..., 12)

        Returns
        -------
        numpy.ndarray, shape (..., 12, N)
        """
        state = np.asarray(state, dtype=float)
        thrust = np.broadcast_to(self.thrust, state.shape[:-1] + self.thrust.shape)
        return jacobians(self.vehicle, state, thrust, self.model)[1]


def _exact_number(value):
    import sympy

    value = float(value)
    return sympy.Integer(0) if value == 0 else sympy.Float(value)


def operating_wrench(alloc, thrust):
    """``alloc @ thrust`` with components that are rounding residue of their terms set to 0.

    The hover trim balances torques only up to rounding; a residual torque of
    1e-20 N m must not turn into a drift direction.  Residue: at most
    :data:`ionocraft.analysis.taylor.CLEAN` times ``|alloc| @ |thrust|``.

    Parameters
    ----------
    alloc : numpy.ndarray, shape (6, N)
        Allocation matrix (body wrench per N of each thruster).
    thrust : numpy.ndarray, shape (N,)
        Thrust per thruster (N).

    Returns
    -------
    numpy.ndarray, shape (6,)
        Body force (N) and torque (N m).
    """
    return body_wrench(alloc, thrust, residue=CLEAN)


def control_affine_form(vehicle, model="paper", thrust=None, symbolic=False):
    """The control-affine form ``x' = f(x) + sum_i g_i(x) v_i`` of a vehicle.

    Parameters
    ----------
    vehicle : Vehicle
    model : {'paper', 'rigid_body'}, optional
    thrust : array_like, shape (N,), optional
        Operating thrust u0 (N); default the hover trim
        (:func:`ionocraft.model.trim.hover_trim`).  The drift f is the model at u0.
    symbolic : bool, optional
        If True, keep the vehicle's parameters as SymPy symbols (its file's
        expressions evaluated symbolically); the drift then uses the hover
        wrench ``[0, 0, m g, 0, 0, 0]``, which every hover trim produces.
        Default False: the vehicle's numbers are substituted.

    Returns
    -------
    ControlAffineForm

    Examples
    --------
    >>> from ionocraft.model.vehicle import load_vehicle
    >>> form = control_affine_form(load_vehicle("paper-ehdav", {"alpha": 0}))
    >>> form.input_fields[11, :]          # yaw_dot row: no thruster turns a flat vehicle
    Matrix([[0, 0, 0, 0]])
    """
    check_model(model)
    if thrust is None:
        thrust = hover_trim(vehicle).thrust
    thrust = check_thrust(vehicle, thrust)
    if thrust.ndim != 1:
        raise ParameterError(f"thrust must be one operating point of {vehicle.n_thrusters} thrusts, "
                             f"got shape {thrust.shape}")
    form = ControlAffineForm(model=model, vehicle=vehicle, thrust=thrust, symbolic=bool(symbolic))
    if symbolic:
        _ = form._sympy          # the vehicle's symbolic evaluation: its errors come here, not later
    return form


def _symbolic_form(vehicle, model, thrust, symbolic):
    """The SymPy parts of :class:`ControlAffineForm`: states, drift, input and wrench fields, symbols."""
    import sympy

    f_generic, state, wrench, params = symbolic_model(model)
    jac_w = f_generic.jacobian(wrench)
    if symbolic:
        sv = vehicle.symbolic()
        values = [sv.mass, *sv.inertia, *sv.damping, sv.gravity]
        allocation = sv.allocation
        w0 = [0, 0, sv.mass * sv.gravity, 0, 0, 0]
        symbols = dict(sv.symbols)
    else:
        values = [_exact_number(v) for v in (vehicle.mass, *vehicle.inertia, *vehicle.damping, vehicle.gravity)]
        alloc = vehicle.allocation_matrix()
        allocation = sympy.Matrix(alloc.shape[0], alloc.shape[1], [_exact_number(a) for a in alloc.ravel()])
        w0 = [_exact_number(w) for w in operating_wrench(alloc, thrust)]
        symbols = {}
    subs = dict(zip(params, values))
    drift = f_generic.subs(dict(zip(wrench, w0))).subs(subs)
    wrench_fields = jac_w.subs(subs)
    input_fields = wrench_fields * allocation
    return tuple(state), drift, input_fields, wrench_fields, symbols
