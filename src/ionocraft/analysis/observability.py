"""Observability: which states a vehicle's own sensors can see, at hover (linear) and beyond (Lie derivatives).

The dual of controllability.  The sensors of :mod:`ionocraft.model.sensors`
give outputs ``y = h(x, w)`` (the body wrench at the hover trim: the
accelerometer reads the thrust).

**Linear** (:func:`observability`): ``C = dh/dx`` at hover, exact (the
sensor equations run on Taylor arithmetic), and the pair ``(A, C)`` is
tested by duality, ``controllability(A^T, C^T)`` of
:mod:`ionocraft.analysis.linear_controllability`: the same Ruiz scaling and
rank tolerance as the controllability test, PBH per eigenvalue
(``rank [A - lambda I; C]``), the unobservable states and directions
(covectors of the unobservable subspace, in original units).

**Nonlinear** (``nonlinear=True``): the observability rank condition
(Hermann and Krener 1977), as STRIKE-GOLDD (Villaverde et al. 2016) tests it
with known inputs held: the gradients at hover of ``h, L_f h, ..., L_f^k h``
with ``f`` the dynamics at the hover thrust and ``L_f h = (dh/dx) f`` the
Lie derivative, exact (Taylor arithmetic in all 12 states to order k + 1).
Their rank is the dimension of the observation codistribution to order k;
it is at least the linear rank (``d L_f^j h (x0) = C A^j`` at an
equilibrium) and can exceed it where second-order terms see a state.

>>> from ionocraft.model.vehicle import load_vehicle
>>> v = load_vehicle("paper-ehdav")
>>> res = observability(v, ["gyro", "accelerometer"])     # no drag: the IMU sees the rates only
>>> res.rank, res.unobservable_states
(3, ['x', 'x_dot', 'y', 'y_dot', 'z', 'z_dot', 'pitch', 'roll', 'yaw'])
>>> observability(v, ["gyro", "accelerometer", "position", "magnetometer"]).rank
12
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..io.display import RichDisplay
from ..io.reprs import short_repr
from ..model.linearization import jacobians
from ..model.sensors import check_sensors, output_names, sensor_outputs
from ..model.states import N_STATES, STATE_NAMES
from ..model.trim import hover_state, hover_trim
from .control_affine import control_affine_form, operating_wrench
from .lie import DEFAULT_RTOL, taylor_fields, taylor_state
from .linear_controllability import _ruiz, controllability
from .taylor import CLEAN, TaylorSeries

__all__ = ["ObservabilityResult", "observability", "MAX_ORDER", "DEFAULT_ORDER"]

#: Largest Lie-derivative order of the nonlinear test.
MAX_ORDER = 5
#: Default order of the nonlinear test.
DEFAULT_ORDER = 4


@dataclass(frozen=True, eq=False)
class ObservabilityResult(RichDisplay):
    """Result of :func:`observability`.

    Attributes
    ----------
    vehicle_name, model : str
    sensors : list of str
    outputs : list of (str, str)
        Output names and units, in order.
    rank : int
        Observability rank of the hover linearization.
    n_states : int
    observable : bool
    unobservable_states : list of str
        States carrying the unobservable subspace.
    unobservable_directions : list of dict
        Basis of the unobservable subspace, {state: coefficient} (max-normalized).
    pbh : list of dict
        Per eigenvalue of A: ``eigenvalue``, ``rank`` of ``[A - lambda I; C]``, ``observable``.
    rtol : float
    C : numpy.ndarray, shape (p, 12)
        The output Jacobian at hover.
    nonlinear_rank : int or None
        Rank of the gradients of ``L_f^j h``, j <= order (None when not asked).
    nonlinear_order : int or None
    rank_by_order : dict
        Order j to the nonlinear rank up to it.
    nonlinear_unobservable_states : list of str
    seconds : float
    """

    def __repr__(self):
        """One line: vehicle, sensors, rank and the unobservable states."""
        verdict = "observable" if self.observable else "unobservable: " + ", ".join(self.unobservable_states)
        return short_repr(self, repr(self.vehicle_name), "sensors " + ", ".join(self.sensors),
                          f"rank {self.rank} of {self.n_states}", verdict)

    vehicle_name: str
    model: str
    sensors: list
    outputs: list
    rank: int
    n_states: int
    observable: bool
    unobservable_states: list
    unobservable_directions: list
    pbh: list
    rtol: float
    C: np.ndarray
    nonlinear_rank: int | None = None
    nonlinear_order: int | None = None
    rank_by_order: dict = field(default_factory=dict)
    nonlinear_unobservable_states: list = field(default_factory=list)
    seconds: float = 0.0

    def _display_title(self):
        return f"observability of {self.vehicle_name} from {', '.join(self.sensors)} (model {self.model})"

    def _display_rows(self):
        rows = [("linear rank", f"{self.rank} of {self.n_states}", ""), ("observable", self.observable, ""),
                ("unobservable states", list(self.unobservable_states), "")]
        if self.nonlinear_rank is not None:
            rows += [("nonlinear rank", f"{self.nonlinear_rank} of {self.n_states}", ""),
                     ("nonlinear unobservable states", list(self.nonlinear_unobservable_states), "")]
        return rows

    def to_dict(self):
        """JSON-ready dictionary."""
        out = {
            "vehicle": self.vehicle_name, "model": self.model, "sensors": list(self.sensors),
            "outputs": [{"name": n, "unit": u} for n, u in self.outputs],
            "observability_rank": self.rank, "n_states": self.n_states, "observable": self.observable,
            "unobservable_states": list(self.unobservable_states),
            "unobservable_directions": [{k: float(v) for k, v in d.items()} for d in self.unobservable_directions],
            "pbh": self.pbh, "rank_tolerance": self.rtol,
            "C": [[float(c) for c in row] for row in self.C],
            "seconds": self.seconds,
        }
        if self.nonlinear_rank is not None:
            out.update({"nonlinear_observability_rank": self.nonlinear_rank,
                        "nonlinear_order": self.nonlinear_order,
                        "rank_by_order": {str(k): v for k, v in self.rank_by_order.items()},
                        "nonlinear_unobservable_states": list(self.nonlinear_unobservable_states)})
        return out

    def summary(self):
        """Readable multi-line summary."""
        lines = [f"Observability of {self.vehicle_name} ({self.model} model) at hover from "
                 f"{', '.join(self.sensors)}",
                 "  outputs: " + ", ".join(f"{n} ({u})" for n, u in self.outputs),
                 f"  linear: rank {self.rank} of {self.n_states} ("
                 + ("observable" if self.observable else "NOT observable") + f"), tolerance {self.rtol:.2g}"]
        if self.unobservable_states:
            lines.append("  unobservable states: " + ", ".join(self.unobservable_states))
            for d in self.unobservable_directions:
                lines.append("    direction: " + ", ".join(f"{k} {v:+.3g}" for k, v in d.items()))
            bad = [p for p in self.pbh if not p["observable"]]
            if bad:
                lines.append("  unobservable modes (PBH): " + ", ".join(
                    f"lambda = {p['eigenvalue']['real']:.4g}{p['eigenvalue']['imag']:+.4g}j" for p in bad))
        if self.nonlinear_rank is not None:
            lines.append(f"  nonlinear (gradients of L_f^j h, j <= {self.nonlinear_order}): "
                         f"rank {self.nonlinear_rank} of {self.n_states}; by order "
                         + ", ".join(f"{k}: {v}" for k, v in self.rank_by_order.items()))
            if self.nonlinear_unobservable_states:
                lines.append("  still unobservable: " + ", ".join(self.nonlinear_unobservable_states))
        return "\n".join(lines)


def _lie_derivative(ring, coef, mag, fcoef, fmag, k):
    """``L_f h = sum_j f_j dh/dx_j`` of a scalar series (coef, mag), kept to degree k (all 12 states variables)."""
    p = ring.pairs[k]
    pa, pb = ring.pa[:p], ring.pb[:p]
    dh, dhm = ring.grad(coef, k), ring.grad(mag, k)                # (12, size[k])
    vals = np.einsum("jp,jp->p", fcoef[:, pa], dh[:, pb])
    mags = np.einsum("jp,jp->p", fmag[:, pa], dhm[:, pb])
    out, bound = ring.accumulate(vals, k), ring.accumulate(mags, k)
    out[np.abs(out) <= CLEAN * bound] = 0.0
    return out, bound


def _rank(rows_matrix, rtol):
    """Rank and null space (columns, scaled back to original units) of stacked gradient rows."""
    g = np.asarray(rows_matrix, dtype=float)
    keep = np.any(g != 0, axis=1)
    g = g[keep]
    if g.shape[0] == 0:
        return 0, np.eye(N_STATES)
    r, c = _ruiz(g)
    s = g * r[:, None] * c[None, :]
    s = s / np.linalg.norm(s, axis=1, keepdims=True)
    _, sv, vt = np.linalg.svd(s, full_matrices=True)
    rank = int(np.sum(sv > rtol * sv[0]))
    null = vt[rank:].T * c[:, None]                  # back to original coordinates
    return rank, null


def observability(vehicle, sensors, model="paper", nonlinear=False, order=DEFAULT_ORDER, rtol=None):
    """Which states the sensors see at hover: linear rank, PBH, directions; optionally the nonlinear test.

    Parameters
    ----------
    vehicle : Vehicle
    sensors : str or sequence of str
        Names of :data:`ionocraft.model.sensors.SENSORS` (a string: comma-separated).
    model : {'paper', 'rigid_body'}, optional
    nonlinear : bool, optional
        Also the rank of the Lie derivatives ``L_f^j h``, j <= `order`.
    order : int, optional
        Largest Lie-derivative order, 1 to :data:`MAX_ORDER` (default :data:`DEFAULT_ORDER`).
    rtol : float, optional
        Rank tolerance (default that of the controllability test for the linear rank, 1e-9 for the
        nonlinear one).

    Returns
    -------
    ObservabilityResult

    Raises
    ------
    ParameterError
        An unknown sensor, an order outside 1 .. MAX_ORDER, a tolerance outside (0, 1).
    HoverInfeasibleError
        When the vehicle cannot hover.
    """
    sensors = check_sensors(sensors)
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= MAX_ORDER:
        raise ParameterError(f"order must be an integer from 1 to {MAX_ORDER}, got {order!r}")
    if rtol is not None and not 0 < float(rtol) < 1:
        raise ParameterError(f"rtol must be between 0 and 1, got {rtol!r}")
    start = time.perf_counter()
    x0 = hover_state()
    thrust = hover_trim(vehicle).thrust
    wrench = operating_wrench(vehicle.allocation_matrix(), thrust)
    A, _ = jacobians(vehicle, x0, thrust, model=model)
    # C = dh/dx at hover, exact: the sensor equations on first-order Taylor arithmetic in all 12 states
    top = int(order) + 1 if nonlinear else 1
    ring, args = taylor_state(x0, range(N_STATES), top)
    outputs = output_names(sensors)
    h = []
    for y in sensor_outputs(sensors, args, [float(w) for w in wrench], vehicle, model=model):
        if isinstance(y, TaylorSeries):
            h.append((y.coef.copy(), y.mag.copy()))
        else:
            c = np.zeros(ring.size[-1])
            c[0] = float(y)
            h.append((c, np.abs(c)))
    C = np.array([c[1:1 + N_STATES] for c, _ in h])
    C[np.abs(C) <= CLEAN * np.array([m[1:1 + N_STATES] for _, m in h])] = 0.0
    dual = controllability(A.T, C.T, state_names=STATE_NAMES, rtol=rtol)
    pbh = [{"eigenvalue": {"real": float(np.real(p.eigenvalue)), "imag": float(np.imag(p.eigenvalue))},
            "multiplicity": int(p.multiplicity), "rank": int(p.rank), "observable": bool(p.controllable)}
           for p in dual.pbh]
    extra = {}
    if nonlinear:
        form = control_affine_form(vehicle, model, thrust)
        fld = taylor_fields(form, x0, order=top, variables=range(N_STATES))["f"]
        grads, by_order = [], {}
        current = h
        nl_tol = DEFAULT_RTOL if rtol is None else float(rtol)
        null = np.eye(N_STATES)
        for j in range(int(order) + 1):
            grads.extend(c[1:1 + N_STATES] for c, _ in current)
            rank, null = _rank(grads, nl_tol)
            by_order[j] = rank
            if j == order or rank == N_STATES:
                break
            k = top - j - 1                       # degree kept after one more derivative
            current = [_lie_derivative(ring, c, m, fld.coef, fld.mag, k) for c, m in current]
        weight = np.linalg.norm(null / np.maximum(np.abs(null).max(axis=0, keepdims=True), 1e-300), axis=1) \
            if null.size else np.zeros(N_STATES)
        extra = {"nonlinear_rank": rank, "nonlinear_order": int(order), "rank_by_order": by_order,
                 "nonlinear_unobservable_states": [STATE_NAMES[i] for i in range(N_STATES) if weight[i] > 1e-8]}
    return ObservabilityResult(
        vehicle_name=vehicle.name, model=model, sensors=sensors, outputs=outputs, rank=dual.rank,
        n_states=N_STATES, observable=dual.rank == N_STATES, unobservable_states=list(dual.uncontrollable_states),
        unobservable_directions=list(dual.uncontrollable_directions), pbh=pbh, rtol=float(dual.rtol), C=C,
        seconds=time.perf_counter() - start, **extra)

