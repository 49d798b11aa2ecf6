"""The roll/pitch cycling loop of the nonholonomic yaw turn, and its open-loop thrust schedule.

With no thruster able to make yaw torque and equal roll and pitch inertia,
the ``rigid_body`` model conserves the body yaw rate ``w_z`` (see
:mod:`ionocraft.analysis.conserved`).  From rest ``w_z = 0``, and the z-y-x Euler
kinematics (:func:`ionocraft.model.airframe.body_rates`) then give::

    yaw' = pitch' tan(roll) / cos(pitch)

so a closed loop of (roll, pitch) that returns the vehicle to level rest
changes yaw by ``oint tan(roll)/cos(pitch) d pitch`` -- a geometric phase,
about the signed area of the loop (``oint roll d pitch``) for small loops,
and independent of how fast the loop is flown.  This is the Lie bracket
``[[f, g_roll], [f, g_pitch]]`` of :mod:`ionocraft.analysis.lie` made physical (Lambert
et al., "Nonholonomic yaw control of an underactuated flying robot with
model-based reinforcement learning", IEEE RA-L 2021, did it on the Berkeley
ionocraft).

**The loop.**  Per cycle of frequency ``nu`` (phase ``theta = 2 pi nu t``)::

    roll(t)  = a (cos theta - cos 2 theta)
    pitch(t) = a (sin theta - sin(2 theta) / 2)

Roll and pitch are, at the fundamental, sinusoids 90 degrees out of phase;
the second harmonic makes each cycle start and end at level rest (angles and
rates zero) with zero mean tilt, so cycles can be repeated open loop.  Its
signed area ``oint roll d pitch = 2 pi a^2``: yaw turns by about
``+2 pi a^2`` rad per cycle.  The thrusts come from the exact inverse dynamics
of the ``rigid_body`` model: body rates ``w_x, w_y`` of the loop with
``w_z = 0``, torques ``J w' + w x J w + D w``
(:func:`ionocraft.model.airframe.gyroscopic_torque`), collective thrust
``m g / (cos roll cos pitch)`` so the vertical force stays ``m g``, then the
thrusts that realize exactly this collective thrust and the roll and pitch
torques (the yaw torque too where the thrusters can make it), clipped to the
thrust limits (a schedule that clips is reported as saturated).  Only these
four axes are allocated: the rotation does not depend on the horizontal
force, so tilted thrusters (alpha != 0) fly the same loop and their
horizontal force is a by-product (``peak_horizontal_force``; the drift it
causes is reported by the simulation).  A vehicle whose thrusters cannot
make collective thrust, roll and pitch torque independently is refused.  It
is open loop: horizontal position drifts, attitude and altitude do not.
Plans (amplitude and frequency for a given turn) are
:mod:`ionocraft.control.planner`'s; simulations, the bracket prediction and
figures :mod:`ionocraft.simulation.maneuvers`'.

>>> from ionocraft.model.vehicle import load_vehicle
>>> flat = load_vehicle("paper-ehdav", {"alpha": 0})
>>> round(geometric_phase(0.05) / (2 * np.pi * 0.05 ** 2), 3)      # ~ area of the loop
1.003
>>> schedule = cycling_schedule(flat, amplitude=0.05, frequency=5.0, n_cycles=2)
>>> schedule(0.0).shape, schedule.saturated
((4,), False)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..errors import ParameterError
from ..model.airframe import body_rates, gyroscopic_torque
from ..model.trim import hover_trim

__all__ = [
    "MAX_AMPLITUDE",
    "LOOP_RESIDUAL_TOLERANCE",
    "cycling_attitude",
    "geometric_phase",
    "CyclingSchedule",
    "cycling_schedule",
    "loop_allocation",
]

#: Largest loop amplitude accepted (rad): peak roll is 2a, kept below 90 deg.
MAX_AMPLITUDE = 0.7


def _check_amplitude(amplitude):
    a = float(amplitude)
    if not 0 < a <= MAX_AMPLITUDE:
        raise ParameterError(f"amplitude must be in (0, {MAX_AMPLITUDE}] rad (peak roll is twice it), got {a!r}")
    return a


def _check_frequency(frequency):
    nu = float(frequency)
    if not (nu > 0 and math.isfinite(nu)):
        raise ParameterError(f"frequency must be a positive number of Hz, got {frequency!r}")
    return nu


@lru_cache(maxsize=None)
def _loop_functions():
    """Lambdified loop kinematics in (t, a, omega): angles, yaw rate, body rates and their derivatives."""
    import sympy

    t, a, w = sympy.symbols("t a omega", real=True)
    roll = a * (sympy.cos(w * t) - sympy.cos(2 * w * t))
    pitch = a * (sympy.sin(w * t) - sympy.sin(2 * w * t) / 2)
    roll_dot, pitch_dot = sympy.diff(roll, t), sympy.diff(pitch, t)
    trig = (sympy.cos(pitch), sympy.sin(pitch), sympy.cos(roll), sympy.sin(roll))
    # w_z = 0: the yaw rate from the (linear in yaw') z row of the body rates
    yaw_rate = sympy.Symbol("yaw_rate")
    rate_z = body_rates(*trig, pitch_dot, roll_dot, yaw_rate)[2]
    yaw_dot = -rate_z.subs(yaw_rate, 0) / sympy.diff(rate_z, yaw_rate)
    # pitch' tan(roll) / cos(pitch): the form (and so the rounding) the loop was first written in
    yaw_dot = yaw_dot.subs(sympy.sin(roll) / sympy.cos(roll), sympy.tan(roll))
    rate_x, rate_y, _ = body_rates(*trig, pitch_dot, roll_dot, yaw_dot)
    exprs = [roll, pitch, roll_dot, pitch_dot, yaw_dot, rate_x, rate_y,
             sympy.diff(rate_x, t), sympy.diff(rate_y, t)]
    return sympy.lambdify((t, a, w), exprs, modules="numpy", cse=True)



def cycling_attitude(t, amplitude, frequency):
    """The roll/pitch loop and its body rates at times `t` (within or beyond one cycle).

    Parameters
    ----------
    t : float or array_like
        Time (s) from the start of a cycle (the loop is periodic).
    amplitude : float
        Loop amplitude a (rad).
    frequency : float
        Cycles per second (Hz).

    Returns
    -------
    dict of numpy.ndarray
        ``roll, pitch`` (rad), ``roll_dot, pitch_dot, yaw_dot`` (rad/s),
        ``rate_x, rate_y`` (body rates, rad/s; ``rate_z = 0``) and
        ``rate_x_dot, rate_y_dot`` (rad/s^2).

    >>> s = cycling_attitude([0.0, 0.1], amplitude=0.1, frequency=10.0)
    >>> [round(float(v), 12) for v in s["roll"]], [round(float(v), 12) for v in s["pitch_dot"]]
    ([0.0, 0.0], [0.0, 0.0])
    """
    a = float(amplitude)
    w = 2 * math.pi * _check_frequency(frequency)
    t = np.asarray(t, dtype=float)
    names = ("roll", "pitch", "roll_dot", "pitch_dot", "yaw_dot", "rate_x", "rate_y",
             "rate_x_dot", "rate_y_dot")
    values = _loop_functions()(t, a, w)
    return {n: np.broadcast_to(np.asarray(v, dtype=float), t.shape).copy() for n, v in zip(names, values)}


def geometric_phase(amplitude, samples=4001):
    """Yaw turned by one cycle of the loop in the ideal rigid body (w_z = 0): the exact geometric phase.

    ``oint tan(roll)/cos(pitch) d pitch`` over the loop, by the trapezoidal
    rule on a periodic integrand (spectrally accurate).  It does not depend
    on the frequency; for small amplitude it is ``2 pi a^2`` (the loop's area).

    Parameters
    ----------
    amplitude : float
        Loop amplitude a (rad).
    samples : int, optional
        Quadrature points per cycle (default 4001).

    Returns
    -------
    float
        Yaw change per cycle (rad).

    >>> round(geometric_phase(0.01) / (2 * np.pi * 1e-4), 4)
    1.0001
    """
    a = _check_amplitude(amplitude)
    t = np.linspace(0.0, 1.0, int(samples))
    s = cycling_attitude(t, a, 1.0)
    y = s["yaw_dot"]
    return float(np.sum(y[:-1]) * (t[1] - t[0]))


@dataclass(frozen=True, eq=False)
class CyclingSchedule:
    """Open-loop thrust schedule of the roll/pitch cycling maneuver.

    Call it: ``schedule(t)`` gives the thrust (N) per thruster at time `t`
    (s), shape ``t.shape + (N,)``; before 0 and after ``duration`` it is the
    hover thrust.

    Attributes
    ----------
    vehicle : Vehicle
    amplitude : float
        Loop amplitude a (rad); peak roll 2a, peak pitch about 1.3a.
    frequency : float
        Cycles per second (Hz).
    n_cycles : int
    period, duration : float
        One cycle and all cycles (s).
    saturated : bool
        True when the unclipped thrusts leave the limits somewhere in a cycle.
    saturation_fraction : float
        Fraction of a cycle's samples where some thruster is clipped.
    worst_excess : float
        Largest amount (N) by which an unclipped thrust leaves its limits.
    yaw_torque_residual : float
        Largest yaw torque (N m) the exact inverse dynamics asks for and the
        allocation cannot give (nonzero for a flat vehicle with
        ``J_roll != J_pitch``).
    peak_horizontal_force : float
        Largest horizontal body force (N) the unclipped thrusts make as a
        by-product (tilted thrusters); 0 for a flat vehicle.
    """

    vehicle: object
    amplitude: float
    frequency: float
    n_cycles: int
    period: float
    duration: float
    saturated: bool
    saturation_fraction: float
    worst_excess: float
    yaw_torque_residual: float
    peak_horizontal_force: float = 0.0
    _pinv: np.ndarray = field(repr=False, default=None)
    _hover: np.ndarray = field(repr=False, default=None)

    def wrench(self, t):
        """Requested body wrench (N, N m) at times `t`, shape ``t.shape + (6,)`` (before the allocation).

        Parameters
        ----------
        t : float or array_like
            Time (s).

        Returns
        -------
        numpy.ndarray
        """
        v = self.vehicle
        t = np.asarray(t, dtype=float)
        s = cycling_attitude(np.mod(t, self.period), self.amplitude, self.frequency)
        jx, jy, jz = v.inertia
        d_roll, d_pitch, _ = v.damping[3:]
        wx, wy = s["rate_x"], s["rate_y"]
        # Euler's equations inverted, J w' + w x J w + D w, with w_z = 0 held (w_z' = 0)
        gyro_x, gyro_y, gyro_z = gyroscopic_torque(wx, wy, 0.0, jx, jy, jz)
        out = np.zeros(t.shape + (6,))
        out[..., 2] = v.weight / (np.cos(s["roll"]) * np.cos(s["pitch"]))
        out[..., 3] = jx * s["rate_x_dot"] + gyro_x + d_roll * wx
        out[..., 4] = jy * s["rate_y_dot"] + gyro_y + d_pitch * wy
        out[..., 5] = gyro_z                                       # needed to keep w_z = 0
        active = (t >= 0) & (t <= self.duration)
        hover = np.array([0.0, 0.0, v.weight, 0.0, 0.0, 0.0])
        return np.where(active[..., None], out, hover)

    def unclipped(self, t):
        """Thrusts (N) that realize the requested collective thrust and torques, before clipping.

        Parameters
        ----------
        t : float or array_like
            Time (s).

        Returns
        -------
        numpy.ndarray, shape ``t.shape + (N,)``
        """
        t = np.asarray(t, dtype=float)
        u = self.wrench(t) @ self._pinv.T
        active = (t >= 0) & (t <= self.duration)
        return np.where(active[..., None], u, self._hover)

    def __call__(self, t):
        lo, hi = self.vehicle.thrust_limits.T
        return np.clip(self.unclipped(t), lo, hi)


def cycling_schedule(vehicle, amplitude, frequency, n_cycles=1):
    """The open-loop roll/pitch cycling thrust schedule of a vehicle.

    Parameters
    ----------
    vehicle : Vehicle
        Usually flat (alpha = 0); any vehicle whose thrusters make collective
        thrust, roll torque and pitch torque independently works (those three
        are realized exactly, the yaw torque where the thrusters can, the
        horizontal force is left free: see :func:`loop_allocation`).
    amplitude : float
        Loop amplitude a (rad), at most :data:`MAX_AMPLITUDE`.
    frequency : float
        Cycles per second (Hz).
    n_cycles : int, optional
        Number of cycles (default 1).

    Returns
    -------
    CyclingSchedule

    Raises
    ------
    ParameterError
        For an amplitude, frequency or cycle count out of range, or a vehicle
        whose thrusters cannot realize the loop's collective thrust and roll
        and pitch torques.
    HoverInfeasibleError
        If the vehicle cannot hover.
    """
    a = _check_amplitude(amplitude)
    nu = _check_frequency(frequency)
    if isinstance(n_cycles, bool) or int(n_cycles) != n_cycles or int(n_cycles) < 1:
        raise ParameterError(f"n_cycles must be a positive integer, got {n_cycles!r}")
    n_cycles = int(n_cycles)
    hover = hover_trim(vehicle).thrust
    alloc = vehicle.allocation_matrix()
    pinv = loop_allocation(vehicle)
    period = 1.0 / nu
    probe = CyclingSchedule(vehicle, a, nu, n_cycles, period, n_cycles * period, False, 0.0, 0.0, 0.0,
                            _pinv=pinv, _hover=hover)
    t = np.linspace(0.0, period, 1441)
    u = probe.unclipped(t)
    w = probe.wrench(t)
    realized = u @ alloc.T
    _check_loop_realized(vehicle, w, realized)
    lo, hi = vehicle.thrust_limits.T
    excess = np.maximum(np.maximum(u - hi, lo - u), 0.0)
    tol = 1e-9 * max(float(np.max(np.abs(hover))), 1e-300)
    clipped = np.any(excess > tol, axis=-1)
    residual = w - realized
    return CyclingSchedule(vehicle, a, nu, n_cycles, period, n_cycles * period, bool(clipped.any()),
                           float(clipped.mean()), float(excess.max()), float(np.abs(residual[:, 5]).max()),
                           peak_horizontal_force=float(np.hypot(realized[:, 0], realized[:, 1]).max()),
                           _pinv=pinv, _hover=hover)


#: Largest relative error accepted in the realized collective thrust and roll/pitch torques of the loop.
LOOP_RESIDUAL_TOLERANCE = 1e-6
_LOOP_AXES = ("collective thrust (force_z)", "roll torque", "pitch torque")


def loop_allocation(vehicle):
    """Thrusts from the loop's wrench: collective thrust, roll and pitch torque exactly, then yaw torque.

    The cycling loop needs four axes of the body wrench: the collective
    thrust ``force_z`` and the roll and pitch torques (exactly: they fly the
    loop), and the yaw torque (to keep ``w_z = 0``; zero for
    ``J_roll = J_pitch``).  The horizontal forces do not change the rotation
    and are left free (a by-product of tilted thrusters).  The map is the
    minimum-norm solution for the first three axes and, in their null space,
    the least-squares yaw torque (priority allocation): for four thrusters
    with yaw authority it is the exact inverse of those four rows of the
    allocation.  Mixing units (N against N m) in one pseudo-inverse of all
    six rows is what this avoids: for tilted thrusters it trades the roll
    and pitch torques for smaller horizontal forces.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    numpy.ndarray, shape (N, 6)
        ``thrust = M @ wrench``; the columns of the horizontal forces are 0.

    Raises
    ------
    ParameterError
        If the thrusters cannot make collective thrust, roll torque and
        pitch torque independently (rank of those rows < 3).

    >>> from ionocraft.model.vehicle import load_vehicle
    >>> v = load_vehicle("paper-ehdav")                    # alpha = 0.3: tilted
    >>> M = loop_allocation(v)
    >>> w = np.array([0.0, 0.0, 6e-4, 1e-7, -2e-7, 0.0])
    >>> np.allclose(v.allocation_matrix()[2:] @ (M @ w), w[2:], rtol=1e-12, atol=1e-20)
    True
    """
    alloc = np.asarray(vehicle.allocation_matrix(), dtype=float)
    n = alloc.shape[1]
    primary = alloc[2:5]
    scale = np.max(np.abs(primary), axis=1)
    scale = np.where(scale > 0, scale, 1.0)
    scaled = primary / scale[:, None]
    sv = np.linalg.svd(scaled, compute_uv=False)
    rank = int(np.sum(sv > 1e-9 * max(sv.max(), 1e-300)))
    if rank < 3:
        missing = [name for name, row in zip(_LOOP_AXES, primary) if not np.any(row)]
        why = f" (no thruster makes {', '.join(missing)})" if missing else ""
        raise ParameterError(
            f"{vehicle.name}: the roll/pitch cycling loop needs collective thrust, roll torque and pitch torque "
            f"made independently by the thrusters; this vehicle's allocation gives them rank {rank} of 3{why}")
    p3 = np.linalg.pinv(scaled) / scale[None, :]            # N x 3, exact: primary @ p3 = I
    null = np.eye(n) - p3 @ primary
    yaw = alloc[5] @ null
    out = np.zeros((n, 6))
    out[:, 2:5] = p3
    yaw_norm = float(yaw @ yaw)
    yaw_scale = float(np.max(np.abs(alloc[5]))) if np.any(alloc[5]) else 0.0
    if yaw_scale > 0 and yaw_norm > (1e-9 * yaw_scale) ** 2:
        gain = null @ yaw / yaw_norm                        # N: yaw torque in the null space
        out[:, 5] = gain
        out[:, 2:5] -= np.outer(gain, alloc[5] @ p3)
    return out


def _check_loop_realized(vehicle, wrench, realized):
    """Refuse a schedule whose thrusts do not give the loop's collective thrust and roll/pitch torques."""
    for k, name in zip((2, 3, 4), _LOOP_AXES):
        want = wrench[:, k]
        scale = float(np.max(np.abs(want)))
        if k > 2:       # torques: relative to the larger torque of the loop
            scale = max(float(np.max(np.abs(wrench[:, 3:5]))), 1e-300)
        err = float(np.max(np.abs(realized[:, k] - want)))
        if err > LOOP_RESIDUAL_TOLERANCE * scale:
            raise ParameterError(
                f"{vehicle.name}: the thrusters realize the loop's {name} only to {err / scale:.2g} of its scale "
                f"(allowed: {LOOP_RESIDUAL_TOLERANCE:g}); the loop needs collective thrust, roll and pitch torque "
                "made independently")
