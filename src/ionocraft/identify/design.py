"""D-optimal input design: a thrust schedule that makes the named parameters identifiable.

The schedule is built from the attitude it makes the vehicle fly (differential
flatness of the hover model): each axis (roll, pitch, yaw) follows a windowed
sine ``a sin^2(pi t / T) sin(2 pi n t / T + phase)`` that starts and ends at rest,
and the thrusts are the allocation's least-squares solution of the torques
``J theta''`` with the total vertical force at hover.  The cycles ``n`` per axis
are chosen by ``scipy.optimize.minimize`` to maximize ``log det`` of the
Fisher information ``S^T S / sigma^2`` of the estimated parameters (D-optimal),
each candidate's sensitivity matrix from ONE batched simulation of the
perturbed vehicles; the amplitudes are the largest that keep every attitude
within the stated bound and every thrust within its limits.  The result is a
table in the ``--thrust-file`` format (:func:`write_thrust_file`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..io.outputs import atomic_write, csv_provenance_lines, provenance
from ..model.states import N_STATES, STATE_NAMES
from .log import log_from_arrays, outputs_of
from .plant import estimands, replay

__all__ = ["design_input", "InputDesign", "write_thrust_file", "DEFAULT_SIGMA"]

#: Noise std assumed per state for the Fisher information (SI): position, velocity, angle, rate.
DEFAULT_SIGMA = np.array([1e-4, 1e-3] * 3 + [1e-3, 1e-2] * 3)


@dataclass
class InputDesign:
    """A designed thrust schedule.

    Attributes
    ----------
    time : numpy.ndarray, shape (K,)
        s.
    thrust : numpy.ndarray, shape (K, M)
        N.
    cycles, amplitude : numpy.ndarray, shape (3,)
        Per axis roll, pitch, yaw: windowed-sine cycles over the duration and amplitude (rad).
    log_det : float
        log det of the Fisher information of the scaled parameters.
    max_attitude : float
        Largest absolute roll or pitch of the nominal vehicle on the schedule (rad).
    provenance : dict
    """

    time: np.ndarray
    thrust: np.ndarray
    cycles: np.ndarray
    amplitude: np.ndarray
    log_det: float
    max_attitude: float
    names: list = field(default_factory=list)
    provenance: dict = field(default_factory=dict, repr=False)

    def text(self):
        """A summary."""
        axes = ", ".join(f"{a} {n:.2f} cycles x {amp:.3g} rad" for a, n, amp in
                         zip(("roll", "pitch", "yaw"), self.cycles, self.amplitude))
        return (f"D-optimal input for {', '.join(self.names)}: {self.time[-1]:g} s, {self.time.size} rows\n"
                f"attitude sines: {axes}\nlog det Fisher information {self.log_det:.4g}; largest attitude "
                f"{self.max_attitude:.3g} rad; thrust {self.thrust.min():.4g} to {self.thrust.max():.4g} N")


def _shape(t, T, n, phase):
    """The windowed sine and its second derivative."""
    w, k = math.pi / T, 2 * math.pi * n / T
    s2 = np.sin(w * t) ** 2
    d_s2 = w * np.sin(2 * w * t)
    dd_s2 = 2 * w * w * np.cos(2 * w * t)
    g, dg, ddg = np.sin(k * t + phase), k * np.cos(k * t + phase), -k * k * np.sin(k * t + phase)
    return s2 * g, dd_s2 * g + 2 * d_s2 * dg + s2 * ddg


def _thrust(vehicle, t, cycles, amp, phases):
    a = vehicle.allocation_matrix()
    rows = a[[2, 3, 4, 5]]                           # force z, torque roll x, pitch y, yaw z
    hover = np.linalg.lstsq(rows, np.array([vehicle.weight, 0, 0, 0]), rcond=None)[0]
    pinv = np.linalg.pinv(rows)
    torque = np.zeros((t.size, 4))
    angles = np.zeros((t.size, 3))
    for j in range(3):
        ang, acc = _shape(t, t[-1], cycles[j], phases[j])
        angles[:, j] = amp[j] * ang
        torque[:, 1 + j] = vehicle.inertia[j] * amp[j] * acc
    if np.linalg.matrix_rank(rows) < 4:
        torque[:, 3] = 0.0                           # no yaw torque (a flat vehicle): yaw is not flown
        angles[:, 2] = 0.0
    return hover + torque @ pinv.T, angles


def _feasible_amplitude(vehicle, t, cycles, bound, phases):
    amp = np.full(3, bound)
    u, _ = _thrust(vehicle, t, cycles, amp, phases)
    lim = vehicle.thrust_limits
    hover, _ = _thrust(vehicle, t, cycles, np.zeros(3), phases)
    dev = u - hover
    room_hi = (lim[:, 1] * 0.98 - hover[0]) / np.maximum(dev.max(axis=0), 1e-300)
    room_lo = (hover[0] - lim[:, 0] * 1.02 - 0.02 * hover[0]) / np.maximum(-dev.min(axis=0), 1e-300)
    scale = min(1.0, float(np.min(room_hi)), float(np.min(room_lo)))
    if scale <= 0:
        raise ParameterError("the hover thrust leaves no room within the thrust limits for an input")
    return amp * scale


def _fisher(vehicle, est, t, u, model, sigma):
    log = log_from_arrays(t, np.zeros((t.size, 1)), ["x"], u, source="designed input")
    theta = np.array([e.start for e in est])
    scale = np.array([e.scale for e in est])
    h = 1e-6
    thetas = np.vstack([theta] + [theta + h * scale * np.eye(len(est))[i] for i in range(len(est))])
    states, ok = replay(vehicle, est, thetas, np.zeros(N_STATES), log, model)
    if not np.all(ok):
        return -np.inf, states[0]
    y = outputs_of(states, STATE_NAMES) / sigma
    s = ((y[1:] - y[0]) / h).reshape(len(est), -1).T
    sign, logdet = np.linalg.slogdet(s.T @ s)
    return (logdet if sign > 0 else -np.inf), states[0]


def design_input(vehicle, estimate, duration, *, dt=1e-3, attitude_bound=0.1, model="paper", sigma=None,
                 max_evaluations=40, seed=0):
    """Design a D-optimal thrust schedule (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        The prior model (its values are where the information is computed).
    estimate : sequence of str or str
        What the flight should identify (:func:`ionocraft.identify.plant.estimands`).
    duration : float
        s.
    dt : float, optional
        Row spacing (s) of the schedule.
    attitude_bound : float, optional
        Largest roll, pitch (and yaw) amplitude, in absolute value (rad).
    model : str, optional
    sigma : array_like, shape (12,), optional
        Noise std per state (default :data:`DEFAULT_SIGMA`).
    max_evaluations : int, optional
        Candidate schedules at most (each one batched simulation).
    seed : int, optional
        Seed of the phases and the first cycles.

    Returns
    -------
    InputDesign
    """
    from scipy.optimize import minimize

    names = [n.strip() for n in estimate.split(",")] if isinstance(estimate, str) else list(estimate)
    est = estimands(vehicle, names)
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"--duration must be > 0 s, got {duration}")
    if not 0 < attitude_bound < math.pi / 2:
        raise ParameterError(f"--attitude-bound must be in (0, pi/2) rad, got {attitude_bound}")
    k = int(round(duration / dt))
    if k < len(est) + 1:
        raise ParameterError(f"{k} rows of {dt:g} s are fewer than the {len(est)} parameters")
    t = np.arange(k + 1) * dt
    sig = DEFAULT_SIGMA if sigma is None else np.asarray(sigma, dtype=float)
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0, 2 * math.pi, 3)
    top = max(2.0, duration / dt / 50)               # at least 50 rows per cycle

    def candidate(c):
        cycles = np.clip(c, 1.0, top)
        amp = _feasible_amplitude(vehicle, t, cycles, attitude_bound, phases)
        u, _ = _thrust(vehicle, t, cycles, amp, phases)
        return cycles, amp, u

    def cost(c):
        cycles, amp, u = candidate(c)
        value, _ = _fisher(vehicle, est, t, u, model, sig)
        return -value if np.isfinite(value) else 1e300

    start = np.array([2.0, 3.0, 2.5]) * max(1.0, duration)
    sol = minimize(cost, start, method="Nelder-Mead", options={"maxfev": int(max_evaluations), "xatol": 0.05})
    cycles, amp, u = candidate(sol.x)
    value, states = _fisher(vehicle, est, t, u, model, sig)
    flown = float(np.max(np.abs(states[:, [6, 8]])))
    if flown > attitude_bound:              # the tilt's couplings: scale the sines into the bound
        amp = amp * attitude_bound / flown * 0.999
        u, _ = _thrust(vehicle, t, cycles, amp, phases)
        value, states = _fisher(vehicle, est, t, u, model, sig)
    record = provenance("thrust input", vehicle=vehicle, model=model, seed=seed, settings={
        "estimate": names, "duration": duration, "dt": dt, "attitude_bound_rad": attitude_bound,
        "design": "D-optimal (max log det S^T S), windowed sines per axis, Nelder-Mead over the cycles",
        "cycles": cycles.tolist(), "amplitude_rad": amp.tolist(), "log_det": value}, call="ionocraft.identify.design_input")
    return InputDesign(time=t, thrust=u, cycles=cycles, amplitude=amp, log_det=float(value),
                       max_attitude=float(np.max(np.abs(states[:, [6, 8]]))), names=names, provenance=record)


def write_thrust_file(design, path):
    """Write a design as a ``--thrust-file`` CSV (``time_s, thrust_1_N ...``, the provenance first).

    Parameters
    ----------
    design : InputDesign
    path : str or os.PathLike
    """
    m = design.thrust.shape[1]
    header = "time_s," + ",".join(f"thrust_{k}_N" for k in range(1, m + 1))

    def write(tmp):
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(csv_provenance_lines(design.provenance))
            fh.write(header + "\n")
            np.savetxt(fh, np.column_stack([design.time, design.thrust]), delimiter=",", fmt="%.10g")

    atomic_write(path, write)
