"""The closed-loop control law flown by the simulator, written once.

Per control evaluation and vehicle:

1. measured state = state + sensor noise (a counter-based Gaussian of
   ``(seed, vehicle, step, state)``, so a vehicle sees the same noise alone
   or in a batch);
2. state error ``e = measured - x_ref``, the yaw error wrapped to
   ``[-pi, pi)``; with `yaw_frame` the horizontal position and velocity errors
   rotated into the heading frame (measured yaw), so that the hover LQR works
   at any yaw;
3. thrust command ``u = u_ff - K e`` (+ the open-loop schedule's row);
4. actuation: the command clipped to ``[min_thrust, max_thrust]``, or sent as
   a supply voltage or current (:func:`ionocraft.model.thruster.voltage_drive`,
   :func:`~ionocraft.model.thruster.current_drive`); the delivered thrust
   scaled by the plant's thrust mismatch gain is the applied thrust.

The law is plain scalar Python over the columns of the controller arrays
(:class:`Controller`, one column per vehicle, the vehicle index last and the
loops over vehicles innermost, so that the compiled kernel vectorizes them),
with ``math`` and NumPy ufuncs on floats only, so that it compiles with numba
unchanged.
:func:`make_law` instantiates it: the simulation kernel
(:mod:`ionocraft.simulation.kernel`) with ``numba.njit(inline="always")``,
:data:`LAW` interpreted (:meth:`ionocraft.control.lqr.HoverLQR.thrust`, a few
states at a time).  There is no second copy.

>>> import numpy as np
>>> c = controller(K=np.zeros((1, 12)), feed_forward=[1.0], min_thrust=[0.0], max_thrust=[0.5])
>>> cmd, app, lim = np.empty((1, 1)), np.empty((1, 1)), np.zeros((1, 1), dtype=np.int64)
>>> trig = np.array([[1.0], [0.0]] * 3)                # cos, sin of pitch, roll, yaw = 0
>>> no_schedule = np.zeros((0, 1, 1))
>>> LAW.control(c, no_schedule, np.zeros((12, 1)), trig, 0, 0, [0], 1, np.empty((12, 1)), cmd, app, lim)
>>> float(cmd[0, 0]), float(app[0, 0]), int(lim[0, 0])
(1.0, 0.5, 1)
"""

from __future__ import annotations

import math
from collections import namedtuple
from types import SimpleNamespace

import numpy as np

from ..errors import ParameterError
from ..model.states import N_STATES
from ..model.thruster import make_supply_law
from .allocation import make_allocator

__all__ = ["ACTUATION_CODES", "LAW", "PER_VEHICLE_FIELDS", "Controller", "controller", "make_law", "sensor_noise_array"]

#: Actuation codes of :attr:`Controller.actuation`.
ACTUATION_CODES = {"thrust": 0, "voltage": 1, "current": 2}

_TWO_PI = 2.0 * math.pi

#: The controller arrays of N vehicles (vehicle index last) and the law's options.
Controller = namedtuple("Controller", [
    "x_ref",          # (12, N) reference state (SI, paper order)
    "K",              # (M, 12, N) gain from state error to thrust deviation (N per SI unit)
    "feed_forward",   # (M, N) feed-forward (hover) thrust (N)
    "min_thrust",     # (M, N) thrust limits (N) of the thrust actuation
    "max_thrust",     # (M, N)
    "thrust_gain",    # (M, N) plant thrust mismatch: applied = gain x delivered (-)
    "electrics",      # (4, M, N) beta d / mu (N/A), Townsend C (A/V^2), onset V0 (V), max voltage (V)
    "noise_std",      # (12, N) sensor noise std per state (SI)
    "actuation",      # int, ACTUATION_CODES
    "yaw_frame",      # bool: rotate horizontal errors into the heading frame
    "has_noise",      # bool: any noise_std != 0
    "seed",           # numpy.uint64: seed of the sensor noise
    "options",        # (P, N) the optional parts' numbers, rows laid out by option_rows(M) (see OPTION_PARTS);
                      # (0, N) when features is 0 (nothing reads them then: 48 MB for 100,000 vehicles)
    "memory_step",    # (2, N) int64: the global step the integrals / the actuators were last advanced at (-1)
    "features",       # int: FEATURE_ALLOCATE | FEATURE_INTEGRATE | FEATURE_LAG bits
    "integral_dt",    # float: the step (s) of the integration
])

#: Bits of :attr:`Controller.features`: allocation (commands beyond the limits through the allocator),
#: integral action, actuator dynamics, a compiled wrench law (:mod:`ionocraft.control.wrench`; its number in
#: :func:`ionocraft.control.registry.wrench_laws`, from 1, in the bits from :data:`WRENCH_SHIFT` up).
FEATURE_ALLOCATE, FEATURE_INTEGRATE, FEATURE_LAG, FEATURE_WRENCH = 1, 2, 4, 8
WRENCH_SHIFT = 8

#: The parts of :attr:`Controller.options`, in row order, and their rows per thruster count M (one
#: array, not one field each: every field is unpacked in every compiled function that takes the
#: Controller, and 14 more of them made the first compilation of a simulation 1.2 s longer).
OPTION_PARTS = (
    ("alloc_H", "M * M rows: the metric H[i, j] of the constrained allocation at row i M + j"),
    ("K_integral", "4 M rows: the integral gain K_integral[j, q] at row 4 j + q (N per m s or rad s)"),
    ("integral", "4 rows: the integrals of the x, y, z, yaw errors (m s, rad s), advanced in place"),
    ("lag_keep", "M rows: exp(-dt / tau), the part of the gap to the command a step leaves"),
    ("lag_average", "M rows: (tau / dt) (1 - exp(-dt / tau)), that part's mean over the step"),
    ("lag_max_step", "M rows: largest change of the delivered thrust in one step (N; inf: no rate limit)"),
    ("lag_thrust", "M rows: delivered thrust at the end of the last step advanced (N), in place"),
    ("lag_applied", "M rows: delivered thrust applied over that step (its mean, N), in place"),
    ("lag_volt_step", "M rows: largest change of the EHD supply voltage in one step (V; inf: no slew limit)"),
    ("wrench", "WRENCH_ROWS + 4 M rows, with a compiled wrench law only: its gains, plant data and memory "
               "(ionocraft.control.wrench.GAIN_ROWS)"),
)


#: Rows of the wrench part before its 4 M rows of the wrench inverse (laid out by
#: :data:`ionocraft.control.wrench.GAIN_ROWS`).
WRENCH_ROWS = 33


def option_rows(m, wrench=False):
    """First row of each part of :attr:`Controller.options` for M thrusters, and the row count (a dict).

    Parameters
    ----------
    m : int
        Thrusters.
    wrench : bool, optional
        With the part of a compiled wrench law (last; default none).

    Returns
    -------
    dict
        Part name to first row, and ``"total"``.
    """
    sizes = {"alloc_H": m * m, "K_integral": 4 * m, "integral": 4, "lag_keep": m, "lag_average": m,
             "lag_max_step": m, "lag_thrust": m, "lag_applied": m, "lag_volt_step": m,
             "wrench": WRENCH_ROWS + 4 * m if wrench else 0}
    rows, at = {}, 0
    for name, _ in OPTION_PARTS:
        rows[name] = at
        at += sizes[name]
    rows["total"] = at
    return rows


def option_view(c, name):
    """A part of a Controller's options as a NumPy view, vehicle axis last (interpreted use, tests).

    Parameters
    ----------
    c : Controller
    name : str
        One of :data:`OPTION_PARTS` (``"integral"``, ``"alloc_H"``, ...).

    Returns
    -------
    numpy.ndarray
        ``alloc_H`` (M, M, N), ``K_integral`` (M, 4, N), ``integral`` (4, N), the ``lag_*`` parts (M, N).
    """
    m = c.feed_forward.shape[0]
    n = c.options.shape[1]
    rows = option_rows(m, wrench=bool(c.features & FEATURE_WRENCH))
    if c.options.shape[0] != rows["total"]:
        raise ValueError(f"this controller has no optional parts (features 0): no {name!r} in its options")
    shapes = {"alloc_H": (m, m), "K_integral": (m, 4), "integral": (4,), "wrench": (WRENCH_ROWS + 4 * m,)}
    shape = shapes.get(name, (m,))
    size = int(np.prod(shape))
    return c.options[rows[name]:rows[name] + size].reshape(shape + (n,))


#: The :class:`Controller` fields with a vehicle axis (the last); the others are shared.
PER_VEHICLE_FIELDS = ("x_ref", "K", "feed_forward", "min_thrust", "max_thrust", "thrust_gain", "electrics",
                      "noise_std", "options", "memory_step")

#: Rows of the state error the integral action integrates: x, y, z, yaw (ionocraft.control.lqr.INTEGRATED_STATES).
INTEGRATED_ROWS = (0, 2, 4, 10)


def controller(K, feed_forward, min_thrust, max_thrust, reference=None, thrust_gain=None, electrics=None,
                noise_std=None, actuation="thrust", yaw_frame=True, seed=0, allocation_metric=None,
                integral_gain=None, dt=0.0, actuator=None, wrench_gains=None, wrench_law=0):
    """A :class:`Controller` from per-vehicle arrays (one vehicle, or N with the vehicle index first).

    Parameters
    ----------
    K : array_like, shape (M, 12) or (N, M, 12)
        Gain from state error to thrust deviation (N per SI unit of the state).
    feed_forward : array_like, shape ([N,] M)
        Feed-forward thrust (N).
    min_thrust, max_thrust : array_like, shape ([N,] M)
        Thrust limits (N) of the thrust actuation.
    reference : array_like, shape ([N,] 12), optional
        Reference state (default the origin).
    thrust_gain : array_like, shape ([N,] M), optional
        Plant thrust mismatch gain (default 1).
    electrics : array_like, shape ([N,] 4, M), optional
        Rows ``beta d / mu`` (N/A), Townsend C (A/V^2), onset V0 (V), max
        voltage (V), for the voltage and current actuations.
    noise_std : array_like, shape ([N,] 12), optional
        Sensor noise std per state (SI), default 0.
    actuation : {'thrust', 'voltage', 'current'}, optional
    yaw_frame : bool, optional
        Rotate horizontal errors into the heading frame (default True).
    seed : int, optional
        Seed of the sensor noise.
    allocation_metric : array_like, shape ([N,] M, M), optional
        The metric ``H`` of :func:`ionocraft.control.allocation.allocation_metric`:
        commands outside the thrust limits are then allocated (projected onto
        the limits in that metric) instead of clipped.  Default None: clip.
    integral_gain : array_like, shape ([N,] M, 4), optional
        Integral action: gain from the integrals of the x, y, z and yaw
        errors (m s, rad s) to thrust deviation; the integrals start at 0 and
        advance by ``dt`` times the error once per step.  Default None: none.
    dt : float, optional
        The step (s) of the integral action and the actuator dynamics.
    actuator : array_like, shape ([N,] 4, M), optional
        Actuator dynamics per thruster: rows ``keep``, ``average``,
        ``max_step``, ``max_volt_step`` of
        :meth:`ionocraft.model.actuators.ActuatorModel.step_factors` (three
        rows: no voltage slew limit).
        Default None: the delivered thrust is the command (after limits).
    wrench_gains : array_like, shape ([N,] WRENCH_ROWS + 4 M), optional
        A compiled wrench law's gains, plant data and memory
        (:data:`ionocraft.control.wrench.GAIN_ROWS`); with `wrench_law`.
    wrench_law : int, optional
        The law's number (:func:`ionocraft.control.registry.wrench_laws`,
        from 1); default 0: none.

    Returns
    -------
    Controller
        Arrays with the vehicle index last, C-contiguous.
    """
    K = np.asarray(K, dtype=float)
    n = K.shape[0] if K.ndim == 3 else 1
    m = K.shape[-2]

    def last(value, shape, default):
        arr = np.full(shape, default, dtype=float) if value is None else np.asarray(value, dtype=float)
        # always a writable copy: one vehicle's broadcast view is already contiguous but read-only, and the
        # kernel compiled for read-only arrays is a second compilation of the same variant
        return np.array(np.moveaxis(np.broadcast_to(arr, (n,) + shape), 0, -1), order="C")

    noise = last(noise_std, (N_STATES,), 0.0)
    wrench = wrench_gains is not None and int(wrench_law) > 0
    features = ((FEATURE_ALLOCATE if allocation_metric is not None else 0)
                | (FEATURE_INTEGRATE if integral_gain is not None else 0)
                | (FEATURE_LAG if actuator is not None else 0)
                | ((FEATURE_WRENCH | (int(wrench_law) << WRENCH_SHIFT)) if wrench else 0))
    return Controller(
        x_ref=last(reference, (N_STATES,), 0.0), K=last(K, (m, N_STATES), 0.0),
        feed_forward=last(feed_forward, (m,), 0.0),
        min_thrust=last(min_thrust, (m,), 0.0), max_thrust=last(max_thrust, (m,), 0.0),
        thrust_gain=last(thrust_gain, (m,), 1.0), electrics=last(electrics, (4, m), 0.0),
        noise_std=noise, actuation=ACTUATION_CODES[actuation], yaw_frame=bool(yaw_frame),
        has_noise=bool(np.any(noise != 0)), seed=np.uint64(int(seed) % 2**64),
        options=(_options(last, m, n, allocation_metric, integral_gain, actuator,
                          wrench_gains if wrench else None) if features else np.zeros((0, n))),
        memory_step=np.full((2, n), -1, dtype=np.int64), integral_dt=float(dt), features=features)


def _options(last, m, n, allocation_metric, integral_gain, actuator, wrench_gains=None):
    """:attr:`Controller.options` (``last`` puts the vehicle axis last): the optional parts' rows."""
    rows = option_rows(m, wrench=wrench_gains is not None)
    if wrench_gains is not None:
        size = WRENCH_ROWS + 4 * m
        total = rows["total"]
        out = np.zeros((total, n))
        out[rows["wrench"]:] = last(wrench_gains, (size,), 0.0)
    else:
        out = np.zeros((rows["total"], n))
    out[rows["alloc_H"]:rows["alloc_H"] + m * m] = last(allocation_metric, (m, m), 0.0).reshape(m * m, n)
    out[rows["K_integral"]:rows["K_integral"] + 4 * m] = last(integral_gain, (m, 4), 0.0).reshape(4 * m, n)
    if actuator is not None and np.shape(actuator)[-2] == 3:       # no voltage slew limit given
        actuator = np.asarray(actuator, dtype=float)
        actuator = np.concatenate([actuator, np.full(actuator.shape[:-2] + (1, m), np.inf)], axis=-2)
    factors = last(actuator, (4, m), 0.0)
    if actuator is None:
        factors[2] = factors[3] = np.inf
    for k, name in enumerate(("lag_keep", "lag_average", "lag_max_step", "lag_volt_step")):
        out[rows[name]:rows[name] + m] = factors[k]
    return out


def _mix64(z):
    """splitmix64 finalizer (uint64 -> uint64)."""
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def _make_sensor_noise(mix64, sqrt, log, cos):
    """``sensor_noise(seed, vehicle, step, channel)`` with these functions (scalars, or NumPy's on arrays).

    A standard normal from a counter-based hash of (seed, vehicle, step,
    channel) (Box-Muller): the one source of the sensor noise, compiled into
    the law (``math``) and evaluated on arrays by :func:`sensor_noise_array`.
    """

    def sensor_noise(seed, vehicle, step, channel):
        """Standard normal from a counter-based hash of (seed, vehicle, step, channel) (Box-Muller)."""
        h = mix64(seed ^ mix64(np.uint64(vehicle) * np.uint64(0x100000001B3)
                               ^ mix64(np.uint64(step) * np.uint64(0x9E3779B1) + np.uint64(channel))))
        h2 = mix64(h)
        u1 = (np.float64(h >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
        u2 = (np.float64(h2 >> np.uint64(11)) + 0.5) * (1.0 / 9007199254740992.0)
        return sqrt(-2.0 * log(u1)) * cos(_TWO_PI * u2)

    return sensor_noise


_noise_numpy = _make_sensor_noise(_mix64, np.sqrt, np.log, np.cos)


def sensor_noise_array(seed, vehicles, step, channels):
    """The law's sensor noise (standard normals) of vehicles x channels at one step, shape (V, C).

    The same numbers the compiled law draws for ``(seed, vehicle, step, channel)``
    (to rounding of NumPy's ``log``/``cos`` against ``math``'s), for the
    controllers evaluated outside it (:mod:`ionocraft.control.feedback`).

    Parameters
    ----------
    seed : int
    vehicles : array_like of int
        Global vehicle indices.
    step : int
        Global step.
    channels : array_like of int
        State channels (paper order).

    Returns
    -------
    numpy.ndarray, shape (len(vehicles), len(channels))

    >>> z = sensor_noise_array(7, [0, 1], 3, range(12))
    >>> with np.errstate(over="ignore"):                    # the hash's intended uint64 wrap-around
    ...     one = LAW.sensor_noise(np.uint64(7), 1, 3, 4)
    >>> z.shape, bool(abs(float(z[1, 4]) - one) < 1e-12)
    ((2, 12), True)
    """
    v = np.asarray(vehicles, dtype=np.uint64)[:, None]
    c = np.asarray(channels, dtype=np.uint64)[None, :]
    with np.errstate(over="ignore"):
        return np.asarray(_noise_numpy(np.uint64(int(seed) % 2**64), v, np.uint64(step), c), dtype=float)


def make_law(jit=None, actuation=None, noise=None, allocate=None, integrate=None, lag=None, scalar_jit=None):
    """Instantiate the control law, each function decorated with `jit` (e.g. ``numba.njit``).

    Parameters
    ----------
    jit : callable, optional
        Decorator applied to every function (default none: interpreted).
    actuation : {None, 'thrust', 'voltage', 'current'}, optional
        Fix the actuation when the law is made (a compiled law then holds
        only that branch, which compiles faster); default None: read from the
        :class:`Controller` at each call (``c.actuation``, which a fixed law
        ignores).
    noise : {None, False, True}, optional
        Fix whether sensor noise is drawn (False: the noise code is left out
        of the compiled law; ``c.has_noise`` is then ignored); default None:
        read ``c.has_noise`` at each call.
    allocate : {None, False, True}, optional
        Fix whether commands outside the limits are allocated
        (:mod:`ionocraft.control.allocation`) or clipped; default None: read
        ``c.features`` at each call.
    integrate : {None, False, True}, optional
        Fix whether the integral action runs; default None: read
        ``c.features`` at each call.
    lag : {None, False, True}, optional
        Fix whether the actuator dynamics run; default None: read
        ``c.features`` at each call.
    scalar_jit : callable, optional
        Decorator of the functions of scalars only (the noise hash, one
        command's actuation, the supply law); default `jit`.  The kernel's
        batched variants inline the array functions' IR (their loops
        vectorize) and leave the scalar ones to LLVM's inliner, which
        compiles each once instead of once per call site.

    Returns
    -------
    types.SimpleNamespace
        ``control(c, schedule, x, trig, step, row, vehicles, nb, err, u_cmd,
        u_app, limited)``: the law for columns ``0 .. nb-1`` of the arrays,
        each loop over the vehicles innermost (vectorizable): `c` a
        :class:`Controller`, `schedule` (S, M, 1 or n) the open-loop thrust
        table (N) added to the command (S = 0: none; column 0, or the
        vehicle's; an argument of its own, not a field: one table shared by
        the kernel's parallel blocks is read without reference counting),
        `x` the states (12, n), `trig` (6, n) the cosines
        and sines of their pitch, roll and yaw (rows 2a and 2a + 1; the law
        reads the yaw rows 4 and 5), `step` the global step (noise), `row` the schedule
        row (clamped to the last), `vehicles` (n,) the global vehicle indices
        (noise stream, per-vehicle schedule column); writes `err` (12, n)
        (the state error the gain saw), `u_cmd` (M, n) (commanded thrust, N),
        `u_app` (M, n) (applied thrust, N) and `limited` (M, n) (1 where a
        limit acted).  Also its parts: ``state_error`` (same arguments up to
        `err`), ``actuate`` (``(applied thrust, limited)`` of one command)
        and ``sensor_noise`` (a standard normal; interpreted, NumPy warns
        about the intended uint64 wrap-around: use
        ``numpy.errstate(over="ignore")``).  ``actuate(actuation, u,
        min_thrust, max_thrust, thrust_gain, thrust_per_current, townsend_C,
        onset_voltage, max_voltage)`` is scalar.
    """
    wrap = jit if jit is not None else (lambda f: f)
    scalar = scalar_jit if scalar_jit is not None else wrap
    if actuation is not None and actuation not in ACTUATION_CODES:
        raise ParameterError(f"unknown actuation {actuation!r}; known: {', '.join(ACTUATION_CODES)}")
    # compile-time constants (-1: read from the Controller at run time); numba prunes the branches
    # a fixed value rules out, so a fixed law compiles only the code it runs
    fixed_actuation = -1 if actuation is None else ACTUATION_CODES[actuation]
    fixed_noise = -1 if noise is None else int(bool(noise))
    fixed_allocate = -1 if allocate is None else int(bool(allocate))
    fixed_integrate = -1 if integrate is None else int(bool(integrate))
    fixed_lag = -1 if lag is None else int(bool(lag))
    project = make_allocator(jit)
    mix64 = scalar(_mix64)
    supply = make_supply_law(scalar_jit if scalar_jit is not None else jit)
    drive_voltage = supply.voltage_drive
    drive_current = supply.current_drive
    corona_thrust = supply.corona_thrust
    corona_voltage = supply.corona_voltage

    sensor_noise = scalar(_make_sensor_noise(mix64, math.sqrt, math.log, math.cos))

    # Each function reads the Controller's fields once, outside its loops (a field read inside a
    # compiled loop would count references per iteration).

    @wrap
    def state_error(c, x, trig, step, vehicles, nb, err):
        """err = measured state - reference, yaw wrapped, horizontal errors in the heading frame."""
        x_ref = c.x_ref
        noise_std = c.noise_std
        if fixed_noise < 0:
            has_noise = c.has_noise
        else:
            has_noise = fixed_noise == 1
        seed = c.seed
        for j in range(12):
            for b in range(nb):
                err[j, b] = x[j, b] - x_ref[j, b]
        if has_noise:
            for j in range(12):
                for b in range(nb):
                    s = noise_std[j, b]
                    if s != 0.0:
                        err[j, b] += s * sensor_noise(seed, vehicles[b], step, j)
        for b in range(nb):
            e = err[10, b]
            err[10, b] = e - _TWO_PI * math.floor((e + math.pi) / _TWO_PI)
        if c.yaw_frame:
            for b in range(nb):
                if has_noise:
                    yaw_measured = x_ref[10, b] + err[10, b]     # up to 2 pi
                    cy = math.cos(yaw_measured)
                    sy = math.sin(yaw_measured)
                else:
                    cy = trig[4, b]
                    sy = trig[5, b]
                ex = err[0, b]
                ey = err[2, b]
                err[0, b] = cy * ex + sy * ey
                err[2, b] = -sy * ex + cy * ey
                vx = err[1, b]
                vy = err[3, b]
                err[1, b] = cy * vx + sy * vy
                err[3, b] = -sy * vx + cy * vy

    @scalar
    def actuate(actuation, u, min_thrust, max_thrust, thrust_gain, thrust_per_current, townsend_C, onset_voltage,
                max_voltage):
        """(applied thrust (N), limited) of one thrust command u (N); the other arguments as in Controller."""
        if fixed_actuation < 0:
            code = actuation
        else:
            code = fixed_actuation
        if code == 0:
            f = min(max(u, min_thrust), max_thrust)
            limited = not (min_thrust < u < max_thrust)       # clipped, or commanded right at a limit (MPC)
        elif code == 1:
            _, f, limited = drive_voltage(u, thrust_per_current, townsend_C, onset_voltage, max_voltage)
        else:
            _, f, limited = drive_current(u, thrust_per_current, townsend_C, onset_voltage, max_voltage)
        return thrust_gain * f, limited

    # The optional parts (integral action, allocation, actuator dynamics) sit behind tests of the
    # constants fixed_integrate, fixed_allocate, fixed_lag themselves (closure constants: numba prunes
    # the branches a fixed value rules out, so a law made without a part never compiles its code).  A
    # test on a local variable that holds them is not pruned: with those, the adaptive path's law
    # compiled in 25 s instead of 9 s.  A part left to run time (-1) tests the Controller's features.
    @wrap
    def add_integral_term(integrating, opt, m, u_cmd, j, nb):
        """u_cmd[j] -= K_integral[j] xi (`integrating` true), or nothing (`opt`: Controller.options)."""
        if integrating:
            ki = m * m + 4 * j                 # option_rows: K_integral after alloc_H, then the integrals
            xi = m * m + 4 * m
            for q in range(4):
                for b in range(nb):
                    u_cmd[j, b] -= opt[ki + q, b] * opt[xi + q, b]

    @wrap
    def command_row(K, u_ff, opt, schedule, r, vehicles, nb, err, u_cmd, j, integrating):
        """Thruster j's command: ``u_ff - K e`` (``- K_integral xi`` with integral action) plus the schedule row.

        The Controller's arrays are passed in, read once by the caller (see above).
        """
        for b in range(nb):
            u_cmd[j, b] = u_ff[j, b]
        for s in range(12):
            for b in range(nb):
                u_cmd[j, b] -= K[j, s, b] * err[s, b]
        if fixed_integrate != 0:
            add_integral_term(integrating, opt, u_ff.shape[0], u_cmd, j, nb)
        if schedule.shape[0] > 0:
            per_vehicle_schedule = schedule.shape[2] > 1
            for b in range(nb):
                u_cmd[j, b] += schedule[r, j, vehicles[b] if per_vehicle_schedule else 0]

    @wrap
    def actuate_row(actuation, lo, hi, gain, el, sent, u_cmd, j, nb, u_app, limited, lagging, mark_outside):
        """Thruster j: the thrust that `sent` (M, n) commands, through the actuation, into u_app and limited.

        The Controller's arrays are passed in, read once by the caller.  With actuator dynamics the
        mismatch gain waits for actuator_response.  `mark_outside` also marks a command u_cmd beyond the
        thrust limits as limited (the allocator moved it inside them).
        """
        for b in range(nb):
            g_jb = gain[j, b]
            if fixed_lag != 0:
                if lagging:
                    g_jb = 1.0            # the gain acts after the actuators (actuator_response)
            f, lim = actuate(actuation, sent[j, b], lo[j, b], hi[j, b], g_jb, el[0, j, b], el[1, j, b],
                             el[2, j, b], el[3, j, b])
            u_app[j, b] = f
            if mark_outside:
                lim = lim or u_cmd[j, b] < lo[j, b] or u_cmd[j, b] > hi[j, b]
            limited[j, b] = 1 if lim else 0

    @wrap
    def integrate_errors(c, step, nb, err, limited):
        """Advance each vehicle's integrals by dt x its error, once per step, unless a command was limited."""
        opt = c.options
        m = c.feed_forward.shape[0]
        xi = m * m + 4 * m                    # the integrals' first row (option_rows)
        last = c.memory_step
        dt = c.integral_dt
        for b in range(nb):
            if last[0, b] == step:
                continue
            last[0, b] = step
            held = False                 # anti-windup: the last command of this vehicle met a limit
            for j in range(m):
                if limited[j, b] != 0:
                    held = True
            if held:
                continue
            for q in range(4):
                opt[xi + q, b] += dt * err[INTEGRATED_ROWS[q], b]

    @wrap
    def actuator_response(c, step, nb, u_app):
        """u_app: the delivered thrusts (before the mismatch gain) -> the lagged mean over the step, times the gain.

        Once per step and vehicle the actuators advance from their last delivered thrust toward these
        targets (exact first-order lag, then the rate limit); a later call in the same step (an RK4
        stage, a chunk's first step again) applies that step's mean again.
        """
        opt = c.options
        last = c.memory_step
        gain = c.thrust_gain
        el = c.electrics
        m = u_app.shape[0]
        keep = m * m + 4 * m + 4              # option_rows: lag_keep, lag_average, lag_max_step, lag_thrust,
        average = keep + m                    # lag_applied, lag_volt_step, M rows each
        max_step = keep + 2 * m
        state = keep + 3 * m
        applied = keep + 4 * m
        volt_step = keep + 5 * m
        for b in range(nb):
            if last[1, b] != step:
                first = last[1, b] < 0
                last[1, b] = step
                for j in range(m):
                    target = u_app[j, b]
                    prev = target if first else opt[state + j, b]
                    gap = prev - target
                    new = target + gap * opt[keep + j, b]
                    mean = target + gap * opt[average + j, b]
                    change = new - prev
                    if change > opt[max_step + j, b]:
                        new = prev + opt[max_step + j, b]
                        mean = 0.5 * (prev + new)
                    elif change < -opt[max_step + j, b]:
                        new = prev - opt[max_step + j, b]
                        mean = 0.5 * (prev + new)
                    dv = opt[volt_step + j, b]
                    if dv < math.inf:
                        # the EHD supply's voltage slews at dv per step toward its target, then holds: a
                        # linear ramp of the voltage, over which the thrust k C V (V - V0) is quadratic in V
                        # above onset, so Simpson's rule gives its mean exactly
                        k, townsend, onset = el[0, j, b], el[1, j, b], el[2, j, b]
                        v0 = corona_voltage(prev, townsend, onset, k)
                        v1 = corona_voltage(new, townsend, onset, k)
                        dv_need = v1 - v0 if v1 >= v0 else v0 - v1
                        if dv_need > dv:                  # the ramp lasts the whole step
                            v1 = v0 + dv if v1 > v0 else v0 - dv
                            new = corona_thrust(v1, townsend, onset, k)
                            mean = (prev + 4.0 * corona_thrust(0.5 * (v0 + v1), townsend, onset, k) + new) / 6.0
                        elif dv_need > 0.0 and opt[keep + j, b] == 0.0:     # a ramp for part of it (no lag)
                            part = dv_need / dv
                            ramp = (prev + 4.0 * corona_thrust(0.5 * (v0 + v1), townsend, onset, k) + new) / 6.0
                            mean = part * ramp + (1.0 - part) * new
                    opt[state + j, b] = new
                    opt[applied + j, b] = mean
            for j in range(m):
                u_app[j, b] = gain[j, b] * opt[applied + j, b]

    @wrap
    def allocated(c, schedule, r, vehicles, nb, err, u_cmd, u_app, limited, integrating, lagging, step):
        """The law with allocation: every command, then each vehicle's projected onto its limits, then actuated.

        `limited` marks the thrusters whose command left the limits (the allocator acted), as clipping
        marks them in :func:`control`.
        """
        K = c.K
        u_ff = c.feed_forward
        lo = c.min_thrust
        hi = c.max_thrust
        gain = c.thrust_gain
        el = c.electrics
        opt = c.options
        actuation = c.actuation
        m = u_ff.shape[0]
        for j in range(m):
            command_row(K, u_ff, opt, schedule, r, vehicles, nb, err, u_cmd, j, integrating)
        u_al = np.empty((m, nb))
        status = np.empty(m, dtype=np.int64)
        g = np.empty(m)
        p = np.empty(m)
        chol = np.empty((m, m))
        for b in range(nb):
            outside = False
            for j in range(m):
                if u_cmd[j, b] < lo[j, b] or u_cmd[j, b] > hi[j, b]:
                    outside = True
            if outside:
                project(opt, b, u_cmd, lo, hi, u_al, status, g, p, chol)
            else:
                for j in range(m):
                    u_al[j, b] = u_cmd[j, b]
        for j in range(m):
            actuate_row(actuation, lo, hi, gain, el, u_al, u_cmd, j, nb, u_app, limited, lagging, True)
        if fixed_lag != 0:
            if lagging:
                actuator_response(c, step, nb, u_app)

    @wrap
    def control(c, schedule, x, trig, step, row, vehicles, nb, err, u_cmd, u_app, limited):
        """The law for columns 0 .. nb-1 (see :func:`make_law`)."""
        state_error(c, x, trig, step, vehicles, nb, err)
        K = c.K
        u_ff = c.feed_forward
        lo = c.min_thrust
        hi = c.max_thrust
        gain = c.thrust_gain
        el = c.electrics
        actuation = c.actuation
        n_rows = schedule.shape[0]
        r = row if row < n_rows else n_rows - 1
        features = c.features
        integrating = fixed_integrate == 1 or (fixed_integrate < 0 and (features & FEATURE_INTEGRATE) != 0)
        lagging = fixed_lag == 1 or (fixed_lag < 0 and (features & FEATURE_LAG) != 0)
        if fixed_integrate != 0:
            if integrating:
                integrate_errors(c, step, nb, err, limited)
        if fixed_allocate != 0:
            if fixed_allocate == 1 or (features & FEATURE_ALLOCATE) != 0:
                allocated(c, schedule, r, vehicles, nb, err, u_cmd, u_app, limited, integrating, lagging, step)
                return
        opt = c.options
        for j in range(u_ff.shape[0]):
            command_row(K, u_ff, opt, schedule, r, vehicles, nb, err, u_cmd, j, integrating)
            actuate_row(actuation, lo, hi, gain, el, u_cmd, u_cmd, j, nb, u_app, limited, lagging, False)
        if fixed_lag != 0:
            if lagging:
                actuator_response(c, step, nb, u_app)

    return SimpleNamespace(sensor_noise=sensor_noise, state_error=state_error, actuate=actuate, control=control)


#: The law, interpreted (see :func:`make_law`).
LAW = make_law()
