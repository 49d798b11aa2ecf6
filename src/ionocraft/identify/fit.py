"""Grey-box identification of a vehicle from a flight log: equation error, then output error.

Stage 1, the equation error (:func:`equation_error`): the log's states
smoothed and differentiated by a Savitzky-Golay filter (:func:`savgol`,
the filter of ``scipy.signal.savgol_filter``), and the model's right-hand side
(:func:`ionocraft.model.dynamics.state_derivative`, the one model) fitted to
the derivatives by least squares.  It needs every state in the log and is
biased by noise, so it only gives the start.

Stage 2, the output error (:func:`identify`): the log's thrust flown through
the one simulation engine and the simulated outputs fitted to the measured
ones (``scipy.optimize.least_squares``, residuals weighted by each output's
noise level, which is estimated from the log).  The Jacobian is ONE batched
simulation of the perturbed vehicles (:func:`ionocraft.identify.plant.replay`),
not one run per column.  Where an open-loop run diverges (or ``segments`` is
given), multiple shooting: the log cut into segments, each flown from an
initial state of its own (estimated too), with the jumps between segments as
residuals.

At the optimum: standard errors from the Jacobian scaled by the residual
(``s^2 (J^T J)^-1``), a block bootstrap interval (resampled residual blocks,
one Gauss-Newton step each from the optimum, all replicates at once, seeded),
and the identifiability of the parameters from the singular values of the
scaled sensitivity matrix: a direction whose singular value is below
:data:`IDENTIFIABLE_RTOL` of the largest is named (``mass`` and ``gain`` from
a hover: only ``gain/mass``), and its parameters are reported as not
identified instead of a number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..io.outputs import provenance
from ..model.dynamics import state_derivative
from ..model.states import N_STATES, STATE_NAMES
from ..model.thruster import electrics_arrays
from .log import FlightLog, outputs_of, read_log
from .plant import estimands, plants, replay

__all__ = ["identify", "IdentifyResult", "equation_error", "noise_levels", "identifiability", "savgol",
           "IDENTIFIABLE_RTOL", "SEGMENT_SECONDS"]

#: Singular value / largest below which a parameter direction is not identified by the log.
IDENTIFIABLE_RTOL = 1e-6
#: Length of a multiple-shooting segment chosen when a single run diverges (s).
SEGMENT_SECONDS = 0.25
#: Typical size of each state (SI), the scale of the shooting states and of the jumps between segments.
_STATE_SCALE = np.array([1e-3, 1e-2] * 3 + [1e-2, 0.1] * 3)
#: Weight of a jump between shooting segments, per state scale (the jumps must close at the optimum).
_JUMP_WEIGHT = 1e3
#: The weighted residual of a run that diverged or left the bounds (a step there is refused).
_PENALTY = 1e8


def savgol(y, window, order=3, deriv=0, delta=1.0):
    """Savitzky-Golay smoothing (or derivative) along axis 0, as ``scipy.signal.savgol_filter`` (mode 'interp').

    The same filter, computed with NumPy: a least-squares polynomial of `order` over each `window` rows
    (odd), evaluated at its centre; the first and last half-windows from the polynomial of the first and
    last full window.  (``scipy.signal`` costs 1-2 s to import; the two agree to 1e-14 of the signal's size on
    random walks, values and first derivatives.)

    Parameters
    ----------
    y : array_like, shape (K, ...)
    window : int
        Odd, > order, <= K.
    order : int, optional
    deriv : int, optional
        0: the smoothed values; 1: the first derivative (per `delta`).
    delta : float, optional
        Row spacing (for derivatives).

    Returns
    -------
    numpy.ndarray, the shape of `y`
    """
    y = np.asarray(y, dtype=float)
    half = window // 2
    k = np.arange(-half, half + 1, dtype=float)
    vander = k[:, None] ** np.arange(order + 1)
    fit = np.linalg.pinv(vander)                              # (order + 1, window): row j gives coefficient j
    factor = math.factorial(deriv) / delta ** deriv
    weights = fit[deriv] * factor
    flat = y.reshape(y.shape[0], -1)
    out = np.empty_like(flat)
    windows = np.lib.stride_tricks.sliding_window_view(flat, window, axis=0)    # (K - w + 1, C, w)
    out[half: flat.shape[0] - half] = windows @ weights
    for rows, block in ((np.arange(half), flat[:window]), (np.arange(window - half, window), flat[-window:])):
        coef = fit @ block                                    # the edge window's polynomial (order + 1, C)
        pos = (rows - half).astype(float)
        basis = np.zeros((rows.size, order + 1))
        for j in range(deriv, order + 1):
            basis[:, j] = math.factorial(j) / math.factorial(j - deriv) * pos ** (j - deriv)
        values = basis @ coef / delta ** deriv
        if rows[0] == 0:
            out[:half] = values
        else:
            out[flat.shape[0] - half:] = values
    return out.reshape(y.shape)


def _window(n, dt, seconds=0.02):
    w = max(5, int(round(seconds / dt)) | 1)
    return min(w, n - 1 if (n - 1) % 2 else n - 2)


def noise_levels(log):
    """Each output's noise std (SI), from the log: the residual of a Savitzky-Golay smoothing, corrected.

    Parameters
    ----------
    log : FlightLog

    Returns
    -------
    numpy.ndarray, shape (P,)
    """
    y = log.outputs
    w = _window(log.n_samples, log.dt)
    if w < 5:
        return np.maximum(np.std(y, axis=0), 1e-12)
    rough = y - savgol(y, w, 3)
    # the smoother keeps 4 of w degrees of freedom per window: the residual's std underestimates sigma
    sigma = np.std(rough, axis=0) * math.sqrt(w / (w - 4))
    span = np.ptp(y, axis=0)
    return np.maximum(sigma, 1e-9 * np.maximum(span, 1e-6))


def _initial_guess(log):
    """The states at t = 0 of the smoothed log (zeros for the states it does not measure)."""
    x0 = np.zeros(N_STATES)
    w = _window(log.n_samples, log.dt)
    for j, name in enumerate(log.names):
        if name in STATE_NAMES:
            x0[STATE_NAMES.index(name)] = (savgol(log.outputs[:, j], w, 3)[0] if w >= 5
                                           else log.outputs[0, j])
    return x0


def equation_error(vehicle, log, est, model="paper"):
    """Stage 1: the model's right-hand side fitted to Savitzky-Golay derivatives of the log's states.

    Parameters
    ----------
    vehicle : Vehicle
    log : FlightLog
        Must measure all 12 states.
    est : list of Estimand
        The ``initial_...`` ones are kept at the log's smoothed first row.
    model : str, optional

    Returns
    -------
    numpy.ndarray, shape (P,) or None
        The estimates; None when the log does not measure every state.
    """
    from scipy.optimize import least_squares

    if not all(n in log.names for n in STATE_NAMES):
        return None
    order = [log.names.index(n) for n in STATE_NAMES]
    w = _window(log.n_samples, log.dt)
    if w < 5:
        return None
    x = savgol(log.outputs[:, order], w, 3)
    xd = savgol(log.outputs[:, order], w, 3, deriv=1, delta=log.dt)
    rates = [1, 3, 5, 7, 9, 11]
    scale = np.std(xd[:, rates], axis=0) + 1e-12
    x0 = _initial_guess(log)
    start = np.array([e.start for e in est])
    free = [i for i, e in enumerate(est) if e.kind != "initial"]

    scales = np.array([est[i].scale for i in free])

    def derivative_residuals(zs):
        """Residuals of K parameter rows (K, samples x 6): one batched plant, one vectorized right-hand side."""
        theta = np.tile(start, (len(zs), 1))
        theta[:, free] = start[free] + zs * scales
        try:
            p = plants(vehicle, est, theta, x0, share=True)
        except ParameterError:
            return np.full((len(zs), x.shape[0] * len(rates)), 1e6)
        lo, hi = p["limits"][:, None, :, 0], p["limits"][:, None, :, 1]
        applied = p["gain"][:, None] * np.clip(log.thrust[None] + p["offset"][:, None], lo, hi)
        wrench = np.einsum("kti,kji->ktj", applied, p["alloc"])
        f = state_derivative(x[None], wrench, p["mass"][:, None], p["inertia"][:, None], p["damping"][:, None],
                             p["gravity"][:, None], model)
        return ((xd[None][..., rates] - f[..., rates]) / scale).reshape(len(zs), -1)

    def residual(z):
        return derivative_residuals(z[None])[0]

    def jacobian(z, h=1e-6):
        rows = derivative_residuals(np.vstack([z, z + h * np.eye(len(z))]))
        return ((rows[1:] - rows[0]) / h).T

    if not free:
        return start
    lb = (np.array([est[i].lower for i in free]) - start[free]) / scales
    ub = (np.array([est[i].upper for i in free]) - start[free]) / scales
    z0 = np.clip(np.zeros(len(free)), lb + 1e-9, ub - 1e-9)
    sol = least_squares(residual, z0, jac=jacobian, method="trf", x_scale=1.0, bounds=(lb, ub), max_nfev=8)
    out = start.copy()
    out[free] = start[free] + sol.x * np.array([est[i].scale for i in free])
    return out


def identifiability(sensitivity, names, rtol=IDENTIFIABLE_RTOL):
    """The parameter directions a log cannot separate, from the singular values of the sensitivity matrix.

    Parameters
    ----------
    sensitivity : array_like, shape (N, P)
        d(weighted residual) / d(parameter / its scale).
    names : sequence of str
    rtol : float, optional
        Singular value / largest below which a direction is not identified.

    Returns
    -------
    singular : numpy.ndarray, shape (P,)
        Singular values / largest (descending).
    combinations : list of dict
        Per unidentified direction: ``parameters`` (the names it moves), ``direction`` (its components),
        ``identified`` (what the log does give, such as ``gain/mass``), ``text`` (one line).
    """
    s = np.asarray(sensitivity, dtype=float)
    names = list(names)
    norms = np.linalg.norm(s, axis=0)
    out = []
    dead = [names[i] for i in np.flatnonzero(norms == 0)]
    for n in dead:
        out.append({"parameters": [n], "direction": [1.0], "identified": None,
                    "text": f"the log does not depend on {n} at all"})
    live = [i for i in range(len(names)) if norms[i] > 0]
    if not live:
        return np.zeros(len(names)), out
    _, sv, vt = np.linalg.svd(s[:, live] / norms[live], full_matrices=False)
    rel = sv / sv[0]
    for k in np.flatnonzero(rel < rtol):
        v = vt[k] / norms[live]          # back to the parameters' own scales
        v = v / np.max(np.abs(v))
        moved = [j for j in range(len(v)) if abs(v[j]) > 0.05]          # in the order the names were given
        who = [names[live[j]] for j in moved]
        if len(moved) >= 2:
            a, b = who[0], who[1]
            same = v[moved[0]] * v[moved[1]] > 0
            identified = f"{b}/{a}" if same else f"{a}*{b}"
            text = (f"the log cannot separate {' and '.join(who)}: it gives only {identified}"
                    + (" (and the other combinations)" if len(moved) > 2 else "")
                    + f" (singular value {rel[k]:.1e} of the largest)")
        else:
            identified = None
            text = f"the log does not identify {who[0]} (singular value {rel[k]:.1e} of the largest)"
        out.append({"parameters": who, "direction": [float(v[j]) for j in moved], "identified": identified,
                    "text": text})
    full = np.zeros(len(names))
    full[: len(rel)] = rel
    return full, out


@dataclass
class IdentifyResult:
    """What :func:`identify` found.

    Attributes
    ----------
    names, units : list of str
    estimate, start, std_error : numpy.ndarray, shape (P,)
        SI; NaN standard errors where not identified.
    interval : numpy.ndarray, shape (P, 2)
        The block-bootstrap 95 % interval (NaN without bootstrap).
    equation_error : numpy.ndarray or None
        Stage 1's estimates (None when the log does not measure every state).
    identifiable : list of bool
    combinations : list of dict
        The unidentified directions (:func:`identifiability`).
    singular_values : numpy.ndarray
        Relative singular values of the sensitivity matrix.
    sigma : numpy.ndarray
        The outputs' noise std used as weights (SI).
    rms_weighted : float
        RMS of the weighted residual at the optimum (about 1 when the model fits to the noise).
    segments : int
        Shooting segments (1: single shooting).
    polished : bool
        True when a multiple-shooting fit was finished by a single run over the whole log (the estimate and
        errors are then that run's).
    evaluations : dict
        Residual and Jacobian evaluations (each Jacobian is one batched simulation).
    vehicle : Vehicle
        The identified vehicle (its file's parameters set; the other estimates in :attr:`plant`).
    start_vehicle : Vehicle
        The vehicle the fit started from (the estimates apply to it: :func:`ionocraft.identify.plant.plants`).
    plant : dict
        The identified plant (:func:`ionocraft.identify.plant.plants` of the estimate).
    provenance : dict
    """

    names: list
    units: list
    estimate: np.ndarray
    start: np.ndarray
    std_error: np.ndarray
    interval: np.ndarray
    equation_error: object
    identifiable: list
    combinations: list
    singular_values: np.ndarray
    sigma: np.ndarray
    rms_weighted: float
    segments: int
    evaluations: dict
    polished: bool = False
    vehicle: object = None
    start_vehicle: object = None
    plant: dict = field(default_factory=dict, repr=False)
    est: list = field(default_factory=list, repr=False)
    x0: np.ndarray = None
    log: FlightLog = None
    model: str = "paper"
    provenance: dict = field(default_factory=dict, repr=False)

    def __repr__(self):
        return (f"IdentifyResult({', '.join(self.names)}; rms {self.rms_weighted:.3g}, "
                f"{'identifiable' if all(self.identifiable) else 'NOT identifiable'})")

    @property
    def warnings(self):
        """One line per unidentified combination."""
        return [c["text"] for c in self.combinations]

    def to_dict(self):
        """JSON-ready: per parameter its estimate, standard error, interval (None where not identified)."""
        params = {}
        for i, n in enumerate(self.names):
            ok = self.identifiable[i]
            params[n] = {"unit": self.units[i], "start": float(self.start[i]),
                         "estimate": float(self.estimate[i]) if ok else None,
                         "std_error": float(self.std_error[i]) if ok and np.isfinite(self.std_error[i]) else None,
                         "interval_95": ([float(v) for v in self.interval[i]]
                                         if ok and np.all(np.isfinite(self.interval[i])) else None),
                         "equation_error": (None if self.equation_error is None
                                            else float(self.equation_error[i])),
                         "identifiable": bool(ok)}
        return {"parameters": params, "identifiable": bool(all(self.identifiable)), "warnings": self.warnings,
                "combinations": self.combinations, "singular_values": self.singular_values.tolist(),
                "noise_std": dict(zip(self.log.names, self.sigma.tolist())),
                "rms_weighted_residual": self.rms_weighted, "segments": self.segments, "polished": self.polished,
                "evaluations": self.evaluations, "provenance": self.provenance}

    def text(self):
        """The table of estimates as text."""
        lines = [f"log: {self.log.source} ({self.log.n_samples} samples, {self.log.duration:g} s, outputs "
                 f"{', '.join(self.log.names)})",
                 f"output-error fit: {self.segments} segment{'s' if self.segments > 1 else ''}"
                f"{', then one run over the whole log' if self.polished else ''}, "
                 f"{self.evaluations['jacobians']} batched Jacobians, weighted rms residual "
                 f"{self.rms_weighted:.3f}",
                 f"{'parameter':<16} {'estimate':>13} {'std error':>11} {'95% interval (bootstrap)':>28}  unit"]
        for i, n in enumerate(self.names):
            if not self.identifiable[i]:
                lines.append(f"{n:<16} {'not identified':>13} {'':>11} {'':>28}  {self.units[i]}")
                continue
            lo, hi = self.interval[i]
            iv = f"[{lo:.6g}, {hi:.6g}]" if np.isfinite(lo) else "-"
            lines.append(f"{n:<16} {self.estimate[i]:>13.6g} {self.std_error[i]:>11.3g} {iv:>28}  {self.units[i]}")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


class _Problem:
    """The output-error problem: unknowns z (parameters / scale, then the later segments' initial states)."""

    def __init__(self, vehicle, log, est, x0, model, segments, sigma, sub):
        self.vehicle, self.log, self.est, self.x0, self.model, self.sub = vehicle, log, est, x0, model, sub
        self.sigma = sigma
        k = log.n_samples - 1
        s = max(1, min(int(segments), k // 2))
        edges = np.linspace(0, k, s + 1).round().astype(int)
        self.starts, self.steps = edges[:-1], int(np.max(np.diff(edges)))
        self.lengths = np.diff(edges)
        self.s = s
        self.p = len(est)
        self.scale = np.array([e.scale for e in est])
        self.theta0 = np.array([e.start for e in est])
        self.lower = np.array([e.lower for e in est])
        self.upper = np.array([e.upper for e in est])
        self.n_z = self.p + N_STATES * s         # every segment's initial state is estimated (a nuisance)
        self.counts = {"residuals": 0, "jacobians": 0, "simulated_vehicles": 0}
        self._cache = {}

    def theta(self, z):
        return self.theta0 + z[: self.p] * self.scale

    def seg_x0(self, z, theta):
        x = z[self.p:].reshape(self.s, N_STATES) * _STATE_SCALE
        for i, e in enumerate(self.est):
            if e.kind == "initial":
                x[0, e.index] = theta[i]
        return x

    def z_start(self, theta, guess_states=None):
        z = np.zeros(self.n_z)
        z[: self.p] = (theta - self.theta0) / self.scale
        states = np.tile(self.x0, (self.s, 1)) if guess_states is None else guess_states[self.starts]
        z[self.p:] = (states / _STATE_SCALE).ravel()
        return z

    def _fly(self, thetas, x0s, starts):
        self.counts["simulated_vehicles"] += len(thetas)
        return replay(self.vehicle, self.est, thetas, x0s, self.log, self.model, start=starts, steps=self.steps,
                      sub=self.sub)

    def _residual_of(self, states, ok):
        """Weighted residual of S segment runs (S, steps + 1, 12)."""
        if not np.all(ok):
            return None
        parts = []
        for g in range(self.s):
            a, n = self.starts[g], self.lengths[g]
            ysim = outputs_of(states[g, : n + (g == self.s - 1)], self.log.names)
            parts.append(((ysim - self.log.outputs[a: a + n + (g == self.s - 1)]) / self.sigma).ravel())
        for g in range(self.s - 1):
            jump = (states[g, self.lengths[g]] - states[g + 1, 0]) / _STATE_SCALE
            parts.append(jump * _JUMP_WEIGHT)
        return np.concatenate(parts)

    def n_outputs(self):
        return (self.log.n_samples) * len(self.log.names)

    def residual(self, z):
        key = z.tobytes()
        if key in self._cache:
            return self._cache[key][0]
        self.counts["residuals"] += 1
        theta = self.theta(z)
        penalty = np.full(self._size(), _PENALTY)
        if np.any(theta < self.lower) or np.any(theta > self.upper):
            return penalty
        try:
            states, ok = self._fly(np.tile(theta, (self.s, 1)), self.seg_x0(z, theta), self.starts)
        except ParameterError:
            return penalty
        r = self._residual_of(states, ok)
        return penalty if r is None else np.minimum(np.maximum(r, -_PENALTY), _PENALTY)

    def _size(self):
        return self.n_outputs() + N_STATES * (self.s - 1)

    def jacobian(self, z, h=1e-6):
        """(residual, Jacobian) from one batched simulation of every segment and perturbation."""
        self.counts["jacobians"] += 1
        cols = [np.zeros(self.n_z)] + [np.eye(self.n_z)[i] * h for i in range(self.n_z)]
        thetas, xs, starts, which = [], [], [], []
        for c, dz in enumerate(cols):
            zz = z + dz
            th = self.theta(zz)
            x0c = self.seg_x0(zz, th)
            for g in range(self.s):
                # a segment's run depends on the parameters and its own initial state only
                if c > self.p and (c - 1 - self.p) // N_STATES != g:
                    continue
                thetas.append(th)
                xs.append(x0c[g])
                starts.append(self.starts[g])
                which.append((c, g))
        try:
            states, ok = self._fly(np.array(thetas), np.array(xs), np.array(starts))
        except ParameterError:
            states, ok = None, None
        if ok is None or not np.all(ok):
            raise ParameterError("the replay diverged at the current estimate: use more segments (--segments)")
        base = np.empty((self.s, self.steps + 1, N_STATES))
        for row, (c, g) in enumerate(which):
            if c == 0:
                base[g] = states[row]
        r0 = self._residual_of(base, np.ones(self.s, bool))
        jac = np.zeros((r0.size, self.n_z))
        for c in range(1, self.n_z + 1):
            pert = base.copy()
            for row, (cc, g) in enumerate(which):
                if cc == c:
                    pert[g] = states[row]
            jac[:, c - 1] = (self._residual_of(pert, np.ones(self.s, bool)) - r0) / h
        self._cache = {z.tobytes(): (r0, jac)}
        return r0, jac


def _load(vehicle, log, mapping):
    if isinstance(log, FlightLog):
        if log.thrust.shape[1] != vehicle.n_thrusters:
            raise ParameterError(f"the log has {log.thrust.shape[1]} thrust columns but the vehicle "
                                 f"{vehicle.n_thrusters} thrusters")
        return log
    return read_log(log, vehicle.n_thrusters, mapping, electrics=electrics_arrays(vehicle))


def identify(vehicle, log, estimate, *, model="paper", mapping=None, segments=None, bootstrap=200, seed=0,
             sub=1, max_iterations=30, equation_error_start=True, rtol=IDENTIFIABLE_RTOL):
    """Identify vehicle parameters from a flight log (see the module docstring).

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle file's model: the start values and what is not estimated.
    log : FlightLog, str or os.PathLike
        The log (:func:`ionocraft.identify.log.read_log` reads a path).
    estimate : sequence of str or str
        What to estimate (comma-separated names in a string too): see
        :func:`ionocraft.identify.plant.estimands`.
    model : {'paper', 'rigid_body'}, optional
    mapping : str or os.PathLike, optional
        Mapping file of the log's columns (with a path).
    segments : int, optional
        Multiple-shooting segments (default: 1, or segments of
        :data:`SEGMENT_SECONDS` when a single run from the start diverges).
    bootstrap : int, optional
        Block-bootstrap replicates for the intervals (0: none).
    seed : int, optional
        Seed of the bootstrap.
    sub : int, optional
        RK4 steps per log period.
    max_iterations : int, optional
        Jacobian evaluations of the output-error fit at most.
    equation_error_start : bool, optional
        Start from the equation-error fit when the log has every state and it fits the outputs better.
    rtol : float, optional
        Identifiability threshold (:data:`IDENTIFIABLE_RTOL`).

    Returns
    -------
    IdentifyResult

    Raises
    ------
    ParameterError
        A bad log, a name the vehicle does not have, fewer samples than parameters.
    """
    from scipy.optimize import least_squares

    log = _load(vehicle, log, mapping)
    names = [n.strip() for n in estimate.split(",")] if isinstance(estimate, str) else list(estimate)
    x0 = _initial_guess(log)
    est = estimands(vehicle, names, x0)
    if log.n_samples <= len(est):
        raise ParameterError(f"log {log.source!r} has {log.n_samples} samples for {len(est)} parameters: it needs "
                             f"more samples than parameters")
    sigma = noise_levels(log)
    theta_ee = equation_error(vehicle, log, est, model) if equation_error_start else None
    probe = _Problem(vehicle, log, est, x0, model, 1, sigma, sub)
    theta_start = probe.theta0
    r_start = probe.residual(probe.z_start(theta_start))
    if theta_ee is not None and np.all(np.isfinite(theta_ee)):
        r_ee = probe.residual(probe.z_start(theta_ee))
        if np.sum(r_ee ** 2) < np.sum(r_start ** 2):
            theta_start, r_start = theta_ee, r_ee
    if segments is None:
        # a single run from the start that diverges (non-finite, or out of the bounds): multiple shooting
        diverged = bool(np.all(r_start == _PENALTY)) or not np.all(np.isfinite(r_start))
        segments = max(2, int(round(log.duration / SEGMENT_SECONDS))) if diverged else 1
    prob = _Problem(vehicle, log, est, x0, model, segments, sigma, sub)
    guess = None
    if prob.s > 1:
        guess = np.zeros((log.n_samples, N_STATES))
        guess[:] = x0
        w = _window(log.n_samples, log.dt)
        for j, n in enumerate(log.names):
            if n in STATE_NAMES:
                guess[:, STATE_NAMES.index(n)] = savgol(log.outputs[:, j], w, 3) if w >= 5 else log.outputs[:, j]
    z0 = prob.z_start(theta_start, guess)
    lb = np.full(prob.n_z, -np.inf)
    ub = np.full(prob.n_z, np.inf)
    for i, e in enumerate(est):
        lb[i] = (e.lower - e.start) / e.scale + 1e-9 if np.isfinite(e.lower) else -np.inf
        ub[i] = (e.upper - e.start) / e.scale - 1e-9 if np.isfinite(e.upper) else np.inf
    z0 = np.clip(z0, np.where(np.isfinite(lb), lb + 1e-6, lb), np.where(np.isfinite(ub), ub - 1e-6, ub))

    def fun(z):
        return prob.residual(z)

    def jac(z):
        cached = prob._cache.get(z.tobytes())
        return cached[1] if cached is not None else prob.jacobian(z)[1]

    # Levenberg-Marquardt (MINPACK: a QR of the Jacobian per iteration, no SVD of the samples x unknowns
    # matrix); a step out of the bounds or into a diverged run is a penalty residual, so it is refused
    sol = least_squares(fun, z0, jac=jac, method="lm", x_scale="jac", max_nfev=max_iterations, xtol=1e-10,
                        ftol=1e-10, gtol=1e-10)
    shot = prob.s
    polished = False
    if prob.s > 1:
        # the segments brought the estimate into the basin: finish with one run over the whole log when it
        # no longer diverges (the estimate, and its errors, of the log as one flight)
        single = _Problem(vehicle, log, est, x0, model, 1, sigma, sub)
        theta_ms = prob.theta(sol.x)
        z1 = single.z_start(theta_ms)
        z1[single.p:] = sol.x[prob.p: prob.p + N_STATES]
        r1 = single.residual(z1)
        if not np.all(r1 == _PENALTY):
            sol1 = least_squares(single.residual, z1, jac=lambda z: (single._cache.get(z.tobytes()) or
                                                                       single.jacobian(z))[1],
                                 method="lm", x_scale="jac", max_nfev=max_iterations, xtol=1e-10, ftol=1e-10,
                                 gtol=1e-10)
            single.counts["jacobians"] += prob.counts["jacobians"]
            single.counts["residuals"] += prob.counts["residuals"]
            single.counts["simulated_vehicles"] += prob.counts["simulated_vehicles"]
            prob, sol, polished = single, sol1, True
    r, jz = prob.jacobian(sol.x)
    theta = prob.theta(sol.x)
    n_out = prob.n_outputs()
    dof = max(1, r.size - prob.n_z)
    s2 = float(np.sum(r ** 2) / dof)
    jp = jz[:n_out, : prob.p]
    singular, combos = identifiability(jp, names, rtol)
    bad = {n for c in combos for n in c["parameters"]}
    ok = [n not in bad for n in names]
    keep = [i for i in range(prob.n_z) if i >= prob.p or ok[i]]
    se = np.full(prob.p, np.nan)
    cov = None
    if keep:
        jk = jz[:, keep]
        try:
            cov = s2 * np.linalg.pinv(jk.T @ jk)
        except np.linalg.LinAlgError:
            cov = None
    if cov is not None:
        for a, i in enumerate(keep):
            if i < prob.p:
                se[i] = math.sqrt(max(cov[a, a], 0.0)) * prob.scale[i]
    interval = np.full((prob.p, 2), np.nan)
    if bootstrap and keep:
        interval = _bootstrap(r, jz[:, keep], keep, prob, theta, n_out, bootstrap, seed, interval)
    record = provenance("identification", vehicle=vehicle, model=model, seed=seed, settings={
        "estimate": names, "log": log.provenance(), "segments": shot, "polished_by_one_run": polished, "bootstrap": int(bootstrap),
        "sub_steps": int(sub), "method": "output error (scipy.optimize.least_squares, Levenberg-Marquardt), Jacobian of one "
        "batched simulation per evaluation; start: " + ("equation error (Savitzky-Golay)" if theta_ee is not None
                                                        else "the vehicle file")},
        call="ionocraft.identify.identify")
    plant = plants(vehicle, est, theta[None], prob.seg_x0(sol.x, theta)[0])
    fitted = {e.name: theta[i] for i, e in enumerate(est) if e.kind == "parameter"}
    out_vehicle = vehicle.with_parameters(fitted) if fitted else vehicle
    return IdentifyResult(
        names=names, units=[e.unit for e in est], estimate=theta, start=prob.theta0, std_error=se, interval=interval,
        equation_error=theta_ee, identifiable=ok, combinations=combos, singular_values=singular, sigma=sigma,
        rms_weighted=float(np.sqrt(np.mean(r[:n_out] ** 2))), segments=shot, evaluations=dict(prob.counts),
        polished=polished,
        vehicle=out_vehicle, start_vehicle=vehicle, plant=plant, est=est, x0=prob.seg_x0(sol.x, theta)[0], log=log, model=model,
        provenance=record)


def _bootstrap(r, jk, keep, prob, theta, n_out, b, seed, interval):
    """Moving-block bootstrap of the output residuals, one Gauss-Newton step per replicate (all at once)."""
    rng = np.random.default_rng(seed)
    k, p_out = prob.log.n_samples, len(prob.log.names)
    res = r[:n_out].reshape(k, p_out)
    block = max(1, min(k // 4, int(round(0.02 / prob.log.dt)) or 1))
    n_blocks = int(math.ceil(k / block))
    starts = rng.integers(0, k - block + 1, size=(b, n_blocks))
    idx = (starts[:, :, None] + np.arange(block)).reshape(b, -1)[:, :k]
    star = res[idx] - res.mean(axis=0)                         # (b, k, p_out) resampled, centred
    rstar = np.zeros((b, r.size))
    rstar[:, :n_out] = star.reshape(b, -1)
    pinv = np.linalg.pinv(jk)
    steps = rstar @ pinv.T          # (b, len(keep)): data ŷ + sigma r* has residual -r* at the optimum
    for a, i in enumerate(keep):
        if i < prob.p:
            draws = theta[i] + steps[:, a] * prob.scale[i]
            interval[i] = np.percentile(draws, [2.5, 97.5])
    return interval
