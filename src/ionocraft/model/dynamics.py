"""Equations of motion over the paper's 12-state vector.

Two models, each written once as a scalar function of the state components,
the body wrench and the rigid-body parameters, using only ``+ - * /`` and
``sin``/``cos``.  The same source is instantiated three ways: with NumPy
(vectorized over a leading batch dimension: N vehicles, N = 1 the single
case), with SymPy (exact Jacobians, symbolic A and B), and with ``math``
for compiled (numba) simulation kernels.  There is no second implementation.
The rotation and the Euler kinematics are those of
:mod:`ionocraft.model.airframe`.

``paper``
    Eqs. 8-13 and 25-28 in their consistent matrix reading (the paper's
    eqs. 21 and 32): world-frame translation ``m a = R F_body - B v - m g e_z``
    and angular accelerations of the Euler angles equal to body torque over
    inertia with linear damping: ``pitch'' = (tau_y - B_pitch pitch')/J_y``,
    ``roll'' = (tau_x - B_roll roll')/J_x``, ``yaw'' = (tau_z - B_yaw yaw')/J_z``.
    No gyroscopic terms; Euler-angle rates are treated as body rates.

``rigid_body``
    Newton-Euler: body rates ``w = E(roll, pitch) [roll', pitch', yaw']``
    (z-y-x Euler kinematics), ``J w' = tau - w x J w - D w`` (gyroscopic term,
    damping on body rates), mapped back to Euler-angle accelerations.
    Translation as in ``paper``.  Singular at pitch = +-90 deg.

Both linearize to the same A and B at hover.

``quaternion`` (simulation only)
    The rigid body of ``rigid_body`` with the attitude a unit quaternion and
    body rates as states (13, :data:`ionocraft.model.states.QUATERNION_STATE_NAMES`):
    no attitude is singular, so it flies through pitch = +-90 deg and flips.
    The same translation and Euler equations (one helper each); only the
    rotation and the attitude kinematics are the quaternion's
    (:func:`ionocraft.model.airframe.rotate_by_quaternion`,
    :func:`~ionocraft.model.airframe.quaternion_rate`).
    :func:`quaternion_state_derivative` evaluates it,
    :func:`quaternion_state` and :func:`euler_state` convert states.

>>> import numpy as np
>>> x = np.zeros((2, 12)); w = np.array([[0, 0, 9.81e-3, 0, 0, 0]] * 2)
>>> xdot = state_derivative(x, w, mass=1e-3, inertia=[1e-9, 1e-9, 2e-9],
...                         damping=np.zeros(6), gravity=9.81)
>>> bool(np.abs(xdot).max() < 1e-12)
True
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..errors import ParameterError
from .airframe import body_rates, euler_from_quaternion, euler_rates, make_kinematics, quaternion_from_euler
from .states import N_STATES, QUATERNION_STATE_NAMES, STATE_NAMES

__all__ = [
    "MODELS",
    "check_model",
    "check_state",
    "check_thrust",
    "model_function",
    "state_derivative",
    "vehicle_derivative",
    "symbolic_derivative",
    "SIMULATION_MODELS",
    "quaternion_state_derivative",
    "quaternion_rhs",
    "quaternion_state",
    "parameter_matrix",
    "PARAMETER_ROWS",
    "euler_state",
]

#: Names of the dynamic models (12 states, the analysis models).
MODELS = ("paper", "rigid_body")
#: The models a simulation can fly: the analysis models and the 13-state ``quaternion`` model.
SIMULATION_MODELS = MODELS + ("quaternion",)

#: Argument order of the scalar model functions (after the 12 states and 6 wrench components).
PARAMETER_ARGS = ("mass", "inertia_x", "inertia_y", "inertia_z",
                  "damping_x", "damping_y", "damping_z",
                  "damping_roll", "damping_pitch", "damping_yaw", "gravity")


def _parameter_groups():
    """The rows of each parameter of :data:`PARAMETER_ARGS` by name: mass, inertia (3), damping (6), gravity."""
    groups = {}
    for i, arg in enumerate(PARAMETER_ARGS):
        name = arg.split("_")[0]
        start, stop = groups.get(name, (i, i))
        groups[name] = (start, i + 1)
    return {name: slice(a, b) for name, (a, b) in groups.items()}


#: The plant-parameter rows (the simulation kernel's layout, :data:`PARAMETER_ARGS` order) of each
#: parameter: ``mass`` 0, ``inertia`` 1-3, ``damping`` 4-9, ``gravity`` 10.
PARAMETER_ROWS = _parameter_groups()


def parameter_matrix(mass, inertia, damping, gravity):
    """Per-vehicle plant parameters in :data:`PARAMETER_ARGS` order, shape (N, 11): the one layout.

    Parameters
    ----------
    mass : array_like, shape (N,)
        kg.
    inertia : array_like, shape (N, 3)
        kg m^2 about body x, y, z.
    damping : array_like, shape (N, 6)
        N s/m along x, y, z; N m s/rad about roll, pitch, yaw.
    gravity : array_like, shape (N,)
        m/s^2.

    Returns
    -------
    numpy.ndarray, shape (N, 11)

    >>> parameter_matrix([1.0], [[1, 2, 3]], [[0] * 6], [9.81])[0, PARAMETER_ROWS["gravity"]].tolist()
    [9.81]
    """
    mass = np.atleast_1d(np.asarray(mass, dtype=float))
    out = np.zeros((mass.shape[0], len(PARAMETER_ARGS)))
    for name, value in (("mass", mass), ("inertia", inertia), ("damping", damping), ("gravity", gravity)):
        rows = PARAMETER_ROWS[name]
        out[:, rows] = np.asarray(value, dtype=float).reshape(mass.shape[0], rows.stop - rows.start)
    return out


def _make_models(sin, cos, jit=None):
    """Instantiate both models with the given ``sin`` and ``cos``.

    `jit`, if given, decorates the inner helper ``translation`` and the
    kinematics of :func:`ionocraft.model.airframe.make_kinematics` so that a
    compiler (numba) can call them from the compiled model functions.

    Returns a dict with ``'paper'`` and ``'rigid_body'``: each takes 12 state
    components (paper order), the 6 body-wrench components (force x, y, z in
    N; torque about body x (roll), y (pitch), z (yaw) in N m), then
    :data:`PARAMETER_ARGS`, and returns the 12 state derivatives as a tuple.
    The physics itself lives in ``'paper_trig'`` and ``'rigid_body_trig'``:
    they take the six velocities and rates (``x_dot, y_dot, z_dot, pitch_dot,
    roll_dot, yaw_dot``), the cosines and sines of pitch, roll and yaw
    (``cp, sp, cr, sr, cy, sy``), the wrench and the parameters, and return
    the six accelerations, so that a compiled integrator can supply the
    trigonometry cheaply; the wrappers compute it with `sin` and `cos`.
    """
    wrap = jit if jit is not None else (lambda f: f)
    kin = make_kinematics(jit)
    rotate, body_rates = kin["rotate_body_to_world"], kin["body_rates"]
    body_rate_coupling, euler_rates = kin["body_rate_coupling"], kin["euler_rates"]
    gyroscopic_torque = kin["gyroscopic_torque"]
    rotate_q, quaternion_rate = kin["rotate_by_quaternion"], kin["quaternion_rate"]

    @wrap
    def world_acceleration(x_dot, y_dot, z_dot, f_world_x, f_world_y, f_world_z,
                           mass, damping_x, damping_y, damping_z, gravity):
        # m a = F_world - B v - m g e_z (eq. 25 with linear drag)
        acc_x = (f_world_x - damping_x * x_dot) / mass
        acc_y = (f_world_y - damping_y * y_dot) / mass
        acc_z = (f_world_z - damping_z * z_dot) / mass - gravity
        return acc_x, acc_y, acc_z

    @wrap
    def translation(x_dot, y_dot, z_dot, cp, sp, cr, sr, cy, sy, fx, fy, fz,
                    mass, damping_x, damping_y, damping_z, gravity):
        # R = Rz(yaw) Ry(pitch) Rx(roll), eq. 5, applied to the body force (eq. 25).
        f_world_x, f_world_y, f_world_z = rotate(cp, sp, cr, sr, cy, sy, fx, fy, fz)
        return world_acceleration(x_dot, y_dot, z_dot, f_world_x, f_world_y, f_world_z,
                                  mass, damping_x, damping_y, damping_z, gravity)

    @wrap
    def euler_equations(rate_x, rate_y, rate_z, torque_x, torque_y, torque_z, inertia_x, inertia_y, inertia_z,
                        damping_roll, damping_pitch, damping_yaw):
        # Euler's equations with linear damping on body rates: J w' = tau - w x J w - D w.
        gyro_x, gyro_y, gyro_z = gyroscopic_torque(rate_x, rate_y, rate_z, inertia_x, inertia_y, inertia_z)
        rate_x_dot = (torque_x - gyro_x - damping_roll * rate_x) / inertia_x
        rate_y_dot = (torque_y - gyro_y - damping_pitch * rate_y) / inertia_y
        rate_z_dot = (torque_z - gyro_z - damping_yaw * rate_z) / inertia_z
        return rate_x_dot, rate_y_dot, rate_z_dot

    def paper_trig(x_dot, y_dot, z_dot, pitch_dot, roll_dot, yaw_dot, cp, sp, cr, sr, cy, sy,
                   fx, fy, fz, torque_x, torque_y, torque_z,
                   mass, inertia_x, inertia_y, inertia_z, damping_x, damping_y, damping_z,
                   damping_roll, damping_pitch, damping_yaw, gravity):
        acc_x, acc_y, acc_z = translation(x_dot, y_dot, z_dot, cp, sp, cr, sr, cy, sy, fx, fy, fz,
                                          mass, damping_x, damping_y, damping_z, gravity)
        pitch_dd = (torque_y - damping_pitch * pitch_dot) / inertia_y
        roll_dd = (torque_x - damping_roll * roll_dot) / inertia_x
        yaw_dd = (torque_z - damping_yaw * yaw_dot) / inertia_z
        return acc_x, acc_y, acc_z, pitch_dd, roll_dd, yaw_dd

    def rigid_body_trig(x_dot, y_dot, z_dot, pitch_dot, roll_dot, yaw_dot, cp, sp, cr, sr, cy, sy,
                        fx, fy, fz, torque_x, torque_y, torque_z,
                        mass, inertia_x, inertia_y, inertia_z, damping_x, damping_y, damping_z,
                        damping_roll, damping_pitch, damping_yaw, gravity):
        acc_x, acc_y, acc_z = translation(x_dot, y_dot, z_dot, cp, sp, cr, sr, cy, sy, fx, fy, fz,
                                          mass, damping_x, damping_y, damping_z, gravity)
        # Body rates from Euler-angle rates (z-y-x): w = E(roll, pitch) eta_dot.
        rate_x, rate_y, rate_z = body_rates(cp, sp, cr, sr, pitch_dot, roll_dot, yaw_dot)
        rate_x_dot, rate_y_dot, rate_z_dot = euler_equations(rate_x, rate_y, rate_z, torque_x, torque_y, torque_z,
                                                             inertia_x, inertia_y, inertia_z,
                                                             damping_roll, damping_pitch, damping_yaw)
        # E_dot eta_dot, the part of w_dot that does not involve eta_ddot.
        c_x, c_y, c_z = body_rate_coupling(cp, sp, cr, sr, pitch_dot, roll_dot, yaw_dot)
        # eta_ddot = E^-1 (w_dot - E_dot eta_dot).
        pitch_dd, roll_dd, yaw_dd = euler_rates(cp, sp, cr, sr, rate_x_dot - c_x, rate_y_dot - c_y,
                                                rate_z_dot - c_z)
        return acc_x, acc_y, acc_z, pitch_dd, roll_dd, yaw_dd

    def paper(x, x_dot, y, y_dot, z, z_dot, pitch, pitch_dot, roll, roll_dot, yaw, yaw_dot,
              fx, fy, fz, torque_x, torque_y, torque_z,
              mass, inertia_x, inertia_y, inertia_z, damping_x, damping_y, damping_z,
              damping_roll, damping_pitch, damping_yaw, gravity):
        acc_x, acc_y, acc_z, pitch_dd, roll_dd, yaw_dd = paper_trig(
            x_dot, y_dot, z_dot, pitch_dot, roll_dot, yaw_dot,
            cos(pitch), sin(pitch), cos(roll), sin(roll), cos(yaw), sin(yaw),
            fx, fy, fz, torque_x, torque_y, torque_z,
            mass, inertia_x, inertia_y, inertia_z, damping_x, damping_y, damping_z,
            damping_roll, damping_pitch, damping_yaw, gravity)
        return (x_dot, acc_x, y_dot, acc_y, z_dot, acc_z,
                pitch_dot, pitch_dd, roll_dot, roll_dd, yaw_dot, yaw_dd)

    def rigid_body(x, x_dot, y, y_dot, z, z_dot, pitch, pitch_dot, roll, roll_dot, yaw, yaw_dot,
                   fx, fy, fz, torque_x, torque_y, torque_z,
                   mass, inertia_x, inertia_y, inertia_z, damping_x, damping_y, damping_z,
                   damping_roll, damping_pitch, damping_yaw, gravity):
        acc_x, acc_y, acc_z, pitch_dd, roll_dd, yaw_dd = rigid_body_trig(
            x_dot, y_dot, z_dot, pitch_dot, roll_dot, yaw_dot,
            cos(pitch), sin(pitch), cos(roll), sin(roll), cos(yaw), sin(yaw),
            fx, fy, fz, torque_x, torque_y, torque_z,
            mass, inertia_x, inertia_y, inertia_z, damping_x, damping_y, damping_z,
            damping_roll, damping_pitch, damping_yaw, gravity)
        return (x_dot, acc_x, y_dot, acc_y, z_dot, acc_z,
                pitch_dot, pitch_dd, roll_dot, roll_dd, yaw_dot, yaw_dd)

    def quaternion(x, y, z, x_dot, y_dot, z_dot, qw, qx, qy, qz, rate_x, rate_y, rate_z,
                   fx, fy, fz, torque_x, torque_y, torque_z,
                   mass, inertia_x, inertia_y, inertia_z, damping_x, damping_y, damping_z,
                   damping_roll, damping_pitch, damping_yaw, gravity):
        # the rigid body of ``rigid_body`` with the attitude a unit quaternion: no singular attitude
        f_world_x, f_world_y, f_world_z = rotate_q(qw, qx, qy, qz, fx, fy, fz)
        acc_x, acc_y, acc_z = world_acceleration(x_dot, y_dot, z_dot, f_world_x, f_world_y, f_world_z,
                                                 mass, damping_x, damping_y, damping_z, gravity)
        qw_dot, qx_dot, qy_dot, qz_dot = quaternion_rate(qw, qx, qy, qz, rate_x, rate_y, rate_z)
        rate_x_dot, rate_y_dot, rate_z_dot = euler_equations(rate_x, rate_y, rate_z, torque_x, torque_y, torque_z,
                                                             inertia_x, inertia_y, inertia_z,
                                                             damping_roll, damping_pitch, damping_yaw)
        return (x_dot, y_dot, z_dot, acc_x, acc_y, acc_z, qw_dot, qx_dot, qy_dot, qz_dot,
                rate_x_dot, rate_y_dot, rate_z_dot)

    return {"paper": paper, "rigid_body": rigid_body, "quaternion": quaternion,
            "paper_trig": paper_trig, "rigid_body_trig": rigid_body_trig}


def check_model(model):
    """Return `model` if it is a known model name, else raise :class:`~ionocraft.errors.ParameterError`.

    Parameters
    ----------
    model : str
        Candidate name, one of :data:`MODELS`.

    >>> check_model("paper")
    'paper'
    """
    if model not in MODELS:
        raise ParameterError(f"unknown model {model!r}; models are: {', '.join(MODELS)}")
    return model


def check_state(state):
    """States as a float array whose last axis has the 12 states, or a one-line error.

    Parameters
    ----------
    state : array_like, shape (..., 12)
        States in paper order (SI units).

    Returns
    -------
    numpy.ndarray
    """
    state = np.asarray(state, dtype=float)
    if state.shape[-1:] != (N_STATES,):
        raise ParameterError(f"state must have {N_STATES} components ({', '.join(STATE_NAMES)}), "
                             f"got shape {state.shape}")
    return state


def check_thrust(vehicle, thrust):
    """Thrusts as a float array whose last axis has one entry per thruster, or a one-line error.

    Parameters
    ----------
    vehicle : Vehicle
    thrust : array_like, shape (..., N)
        Thrust of each thruster (N).

    Returns
    -------
    numpy.ndarray
    """
    thrust = np.asarray(thrust, dtype=float)
    if thrust.shape[-1:] != (vehicle.n_thrusters,):
        raise ParameterError(f"thrust must have {vehicle.n_thrusters} components (one per thruster), "
                             f"got shape {thrust.shape}")
    return thrust


@lru_cache(maxsize=None)
def _models(backend):
    if backend == "numpy":
        return _make_models(np.sin, np.cos)
    if backend == "math":
        return _make_models(math.sin, math.cos)
    if backend == "sympy":
        import sympy

        return _make_models(sympy.sin, sympy.cos)
    raise ParameterError(f"unknown backend {backend!r}; backends are numpy, math, sympy")


def model_function(model, backend="numpy"):
    """The scalar model function for a backend.

    Parameters
    ----------
    model : {'paper', 'rigid_body', 'quaternion'}
    backend : {'numpy', 'math', 'sympy'}
        ``math`` gives plain-float functions suitable for ``numba.njit``.

    Returns
    -------
    callable
        ``f(*state12, *wrench6, *parameters)`` returning a 12-tuple (the
        ``quaternion`` model: 13 states in, 13 derivatives out); the
        parameter order is :data:`PARAMETER_ARGS`.
    """
    return _models(backend)[model if model == "quaternion" else check_model(model)]


def state_derivative(state, wrench, mass, inertia, damping, gravity, model="paper"):
    """State derivative for a batch of vehicles (NumPy).

    Parameters
    ----------
    state : array_like, shape (..., 12)
        States in the paper's order (:data:`ionocraft.model.states.STATE_NAMES`).
    wrench : array_like, shape (..., 6)
        Body force (N) and body torque about the centre of mass (N m).
    mass : float or array_like, shape (...)
        Mass (kg).
    inertia : array_like, shape (..., 3)
        Principal inertia about body x (roll), y (pitch), z (yaw) (kg m^2).
    damping : array_like, shape (..., 6)
        Damping coefficients x, y, z (N s/m), roll, pitch, yaw (N m s/rad).
    gravity : float or array_like, shape (...)
        Gravitational acceleration (m/s^2).
    model : {'paper', 'rigid_body'}, optional
        Dynamic model, default ``'paper'``.

    Returns
    -------
    numpy.ndarray, shape (..., 12)
        Time derivative of the state.
    """
    fn = model_function(check_model(model), "numpy")
    state = check_state(state)
    wrench = np.asarray(wrench, dtype=float)
    if wrench.shape[-1:] != (6,):
        raise ParameterError(f"wrench must have 6 components, got shape {wrench.shape}")
    inertia = np.asarray(inertia, dtype=float)
    damping = np.asarray(damping, dtype=float)
    args = (*np.moveaxis(state, -1, 0), *np.moveaxis(wrench, -1, 0), np.asarray(mass, dtype=float),
            *np.moveaxis(inertia, -1, 0), *np.moveaxis(damping, -1, 0), np.asarray(gravity, dtype=float))
    shape = np.broadcast_shapes(*(np.shape(a) for a in args))
    return np.stack([np.broadcast_to(c, shape) for c in fn(*args)], axis=-1)


def vehicle_derivative(vehicle, state, thrust, model="paper"):
    """State derivative of a :class:`~ionocraft.model.vehicle.Vehicle` under given thrusts.

    Parameters
    ----------
    vehicle : Vehicle
    state : array_like, shape (..., 12)
    thrust : array_like, shape (..., N)
        Thrust of each thruster (N); not clipped to the limits here.
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    numpy.ndarray, shape (..., 12)
    """
    thrust = check_thrust(vehicle, thrust)
    wrench = thrust @ vehicle.allocation_matrix().T
    return state_derivative(state, wrench, vehicle.mass, vehicle.inertia, vehicle.damping,
                            vehicle.gravity, model)


def symbolic_derivative(model, state, wrench, mass, inertia, damping, gravity):
    """The model's right-hand side as a SymPy column (12 x 1).

    Parameters
    ----------
    model : {'paper', 'rigid_body'}
    state : sequence of 12 SymPy expressions
    wrench : sequence of 6 SymPy expressions
    mass, gravity : SymPy expressions
    inertia : sequence of 3 SymPy expressions
    damping : sequence of 6 SymPy expressions

    Returns
    -------
    sympy.Matrix, shape (12, 1)
    """
    import sympy

    fn = model_function(check_model(model), "sympy")
    return sympy.Matrix(fn(*state, *wrench, mass, *inertia, *damping, gravity))


def quaternion_state_derivative(state, wrench, mass, inertia, damping, gravity, wind=None):
    """Derivative of the ``quaternion`` model's state for a batch of vehicles (NumPy).

    Parameters
    ----------
    state : array_like, shape (..., 13)
        :data:`ionocraft.model.states.QUATERNION_STATE_NAMES` (SI; the
        quaternion is used as given, not normalized).
    wrench : array_like, shape (..., 6)
        Body force (N) and body torque (N m).
    mass : float or array_like, shape (...)
        Mass (kg).
    inertia : array_like, shape (..., 3)
        Principal inertia about body x, y, z (kg m^2).
    damping : array_like, shape (..., 6)
        Damping x, y, z (N s/m), roll, pitch, yaw (N m s/rad, on body rates).
    gravity : float or array_like, shape (...)
        Gravitational acceleration (m/s^2).
    wind : array_like, shape (..., 3), optional
        Air velocity (m/s, world frame): the drag acts on the airspeed.

    Returns
    -------
    numpy.ndarray, shape (..., 13)

    >>> x = quaternion_state(np.zeros(12))
    >>> xdot = quaternion_state_derivative(x, [0, 0, 9.81e-3, 0, 0, 0], 1e-3, [1e-9, 1e-9, 2e-9], np.zeros(6), 9.81)
    >>> bool(np.abs(xdot).max() < 1e-12)
    True
    """
    fn = model_function("quaternion", "numpy")
    state = np.asarray(state, dtype=float)
    if state.shape[-1:] != (len(QUATERNION_STATE_NAMES),):
        raise ParameterError(f"a quaternion-model state has {len(QUATERNION_STATE_NAMES)} components "
                             f"({', '.join(QUATERNION_STATE_NAMES)}), got shape {state.shape}")
    wrench = np.asarray(wrench, dtype=float)
    if wrench.shape[-1:] != (6,):
        raise ParameterError(f"wrench must have 6 components, got shape {wrench.shape}")
    comps = list(np.moveaxis(state, -1, 0))
    air = [0.0, 0.0, 0.0] if wind is None else list(np.moveaxis(np.asarray(wind, dtype=float), -1, 0))
    inertia = np.asarray(inertia, dtype=float)
    damping = np.asarray(damping, dtype=float)
    params = (np.asarray(mass, dtype=float), *np.moveaxis(inertia, -1, 0), *np.moveaxis(damping, -1, 0),
              np.asarray(gravity, dtype=float))
    out = quaternion_rhs(fn, comps, list(np.moveaxis(wrench, -1, 0)), params, air)
    shape = np.broadcast_shapes(*(np.shape(a) for a in (*comps, *params, *air, *np.moveaxis(wrench, -1, 0))))
    return np.stack([np.broadcast_to(c, shape) for c in out], axis=-1)


def quaternion_rhs(fn, components, wrench, parameters, air):
    """The quaternion model's 13 derivatives from components: the drag on the airspeed, the position on the ground.

    The one place the wind enters the quaternion model (``quaternion_state_derivative`` and the simulator's
    RK4 call it, on arrays or, for one vehicle, on floats with the ``math`` instance).

    Parameters
    ----------
    fn : callable
        ``model_function("quaternion", backend)``.
    components : sequence of 13
        The state's components.
    wrench : sequence of 6
        Body force and torque.
    parameters : sequence of 11
        :data:`PARAMETER_ARGS` values.
    air : sequence of 3
        The air's velocity (m/s, world).

    Returns
    -------
    tuple of 13
    """
    ground = list(components[3:6])
    comps = list(components)
    comps[3:6] = [ground[i] - air[i] for i in range(3)]
    out = fn(*comps, *wrench, *parameters)
    return (*ground, *out[3:])


def quaternion_state(state):
    """The ``quaternion`` model's state (..., 13) of paper states (..., 12): same pose and motion.

    Parameters
    ----------
    state : array_like, shape (..., 12)
        Paper order; the Euler-angle rates become body rates.  Roll and yaw
        come back (:func:`euler_state`) in (-pi, pi], pitch in [-pi/2, pi/2].

    Returns
    -------
    numpy.ndarray, shape (..., 13)
    """
    x = check_state(state)
    c = np.moveaxis(x, -1, 0)
    pitch, roll, yaw = c[6], c[8], c[10]
    q = quaternion_from_euler(roll, pitch, yaw)
    rates = body_rates(np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll), c[7], c[9], c[11])
    return np.concatenate([np.stack([c[0], c[2], c[4], c[1], c[3], c[5]], axis=-1), q,
                           np.stack(np.broadcast_arrays(*rates), axis=-1)], axis=-1)


def euler_state(state):
    """Paper states (..., 12) of ``quaternion``-model states (..., 13): Euler angles and their rates.

    Parameters
    ----------
    state : array_like, shape (..., 13)

    Returns
    -------
    numpy.ndarray, shape (..., 12)
        The Euler-angle rates divide by cos(pitch): infinite at pitch =
        +-90 deg, where the Euler angles are singular (the quaternion is not).
    """
    x = np.asarray(state, dtype=float)
    c = np.moveaxis(x, -1, 0)
    roll, pitch, yaw = euler_from_quaternion(np.moveaxis(c[6:10], 0, -1))
    with np.errstate(divide="ignore", invalid="ignore"):
        pitch_dot, roll_dot, yaw_dot = euler_rates(np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll),
                                                   c[10], c[11], c[12])
    return np.stack(np.broadcast_arrays(c[0], c[3], c[1], c[4], c[2], c[5], pitch, pitch_dot, roll, roll_dot,
                                        yaw, yaw_dot), axis=-1)
