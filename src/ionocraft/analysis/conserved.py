"""Structural invariants: why a direction is never reached.

A function h of the state that no thruster changes (``L_{g_i} h = 0`` for
every i) and whose drift derivative ``L_f h`` is a function of such
functions only, evolves on its own whatever the thrusts do.  Its
differential then annihilates every Lie bracket that contains an input field
(``L_[X,Y] h = L_X L_Y h - L_Y L_X h``), so ``dh`` is a direction the
accessibility distribution of :func:`ionocraft.analysis.lie.accessibility` never
reaches, at any depth.  When ``L_f h = 0`` too, h is **conserved**.

:func:`structural_invariants` searches a library of candidate functions (the
12 states and, for the ``rigid_body`` model, the body rates
``w = E(roll, pitch) [roll', pitch', yaw']``) for the largest such family,
decided numerically at random states from the exact model (the input fields
are the exact thrust Jacobian of :mod:`ionocraft.model.linearization`), and says
which missing directions the family explains.

Known cases (derived in ``tests/test_lie.py``):

* ``paper`` model, no yaw torque (alpha = 0): ``yaw'' = (tau_z - B_yaw yaw')/J3``
  with ``tau_z = 0`` for every thrust, so (yaw, yaw_dot) is autonomous;
  without damping yaw_dot is conserved.
* ``rigid_body`` model, no yaw torque and ``J_roll = J_pitch``: Euler's
  equation ``J_z w_z' = tau_z - (J_y - J_x) w_x w_y - B_yaw w_z`` makes the body
  yaw rate ``w_z = -pitch_dot sin(roll) + yaw_dot cos(roll) cos(pitch)``
  autonomous (conserved without damping).  Yaw itself is not: cycling roll
  and pitch turns the vehicle (a geometric phase, :mod:`ionocraft.control.schedule`).
  With ``J_roll != J_pitch`` the gyroscopic term excites w_z and nothing is
  conserved.

>>> from ionocraft.model.vehicle import load_vehicle
>>> found = structural_invariants(load_vehicle("paper-ehdav", {"alpha": 0}), model="rigid_body")
>>> [(q.name, q.kind) for q in found]
[('body_rate_z', 'conserved')]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..io.reprs import compact_repr
from ..model.airframe import body_rates as _body_rates
from ..model.dynamics import check_model
from ..model.linearization import jacobians
from ..model.states import N_STATES, STATE_NAMES
from .control_affine import control_affine_form

__all__ = ["ConservedQuantity", "structural_invariants", "body_rates", "candidate_functions", "format_linear"]

_TOL = 1e-9


def body_rates(state):
    """Body angular rates ``w = E(roll, pitch) [roll', pitch', yaw']`` (z-y-x Euler kinematics).

    The kinematics of :func:`ionocraft.model.airframe.body_rates` (those of
    the ``rigid_body`` model), on states.

    Parameters
    ----------
    state : array_like, shape (..., 12)
        States in the paper's order.

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        Body rates about x (roll), y (pitch), z (yaw) (rad/s).

    >>> body_rates([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 2.0]).tolist()
    [0.0, 0.0, 2.0]
    """
    s = np.asarray(state, dtype=float)
    pitch, pitch_dot, roll, roll_dot, yaw_dot = s[..., 6], s[..., 7], s[..., 8], s[..., 9], s[..., 11]
    return np.stack(_body_rates(np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll),
                                pitch_dot, roll_dot, yaw_dot), axis=-1)


def candidate_functions(model, state_symbols):
    """The library of candidate invariants for a model, as SymPy expressions.

    Parameters
    ----------
    model : {'paper', 'rigid_body'}
    state_symbols : sequence of 12 sympy.Symbol
        The states, paper order.

    Returns
    -------
    dict
        Name to (expression, description).
    """
    import sympy

    check_model(model)
    s = dict(zip(STATE_NAMES, state_symbols))
    out = {name: (sym, f"the state {name}") for name, sym in s.items()}
    if model == "rigid_body":
        rates = _body_rates(sympy.cos(s["pitch"]), sympy.sin(s["pitch"]), sympy.cos(s["roll"]),
                            sympy.sin(s["roll"]), s["pitch_dot"], s["roll_dot"], s["yaw_dot"])
        for axis, what, rate in zip("xyz", ("roll", "pitch", "yaw"), rates):
            out[f"body_rate_{axis}"] = (rate, f"body {what} rate w_{axis}")
    return out


@dataclass(frozen=True, eq=False)
class ConservedQuantity:
    """A structural invariant found by :func:`structural_invariants`.

    Attributes
    ----------
    name : str
        Candidate name (a state, or ``body_rate_x/y/z``).
    expression : str
        The function of the states.
    kind : str
        ``'conserved'`` (no input and no drift changes it) or
        ``'autonomous'`` (no input changes it; its rate depends only on the
        family's quantities).
    rate : str
        ``d/dt name = ...`` along the drift.
    reason : str
        The structural reason, in words.
    covector : dict
        Its differential at the evaluation state, {state: coefficient}.
    explains : list of str
        The missing states (of the accessibility result) whose directions the
        family's differentials span; empty when not asked.
    rate_terms : dict or None
        When ``d/dt h`` is linear in the family: {name: coefficient} (plus
        ``'1'`` for a constant); ``{}`` when conserved; None otherwise.
    """

    __repr__ = compact_repr

    name: str
    expression: str
    kind: str
    rate: str
    reason: str
    covector: dict = field(default_factory=dict)
    explains: list = field(default_factory=list)
    rate_terms: dict | None = None

    def describe(self):
        """One line."""
        text = f"{self.name} = {self.expression}: {self.kind}, {self.rate}; {self.reason}"
        if self.explains:
            text += f" [explains {', '.join(self.explains)}]"
        return text

    def to_dict(self):
        """JSON-ready dictionary."""
        return {"name": self.name, "expression": self.expression, "kind": self.kind, "rate": self.rate,
                "reason": self.reason, "covector": {k: float(v) for k, v in self.covector.items()},
                "explains": list(self.explains),
                "rate_terms": None if self.rate_terms is None else {k: float(v) for k, v in self.rate_terms.items()}}


def _random_states(n, seed):
    rng = np.random.default_rng(seed)
    x = np.empty((n, N_STATES))
    for i, name in enumerate(STATE_NAMES):
        if name in ("pitch", "roll", "yaw"):
            x[:, i] = rng.uniform(-0.6, 0.6, n)
        elif name.endswith("_dot"):
            x[:, i] = rng.uniform(-2.0, 2.0, n)
        else:
            x[:, i] = rng.uniform(-1.0, 1.0, n)
    return x


def format_linear(coeffs, names, constant=0.0):
    """``c1 n1 + c2 n2 ...`` with signs folded in and unit coefficients written as the bare name.

    Parameters
    ----------
    coeffs : sequence of float
        Coefficients; zeros are left out.
    names : sequence of str
        Name of each term.
    constant : float, optional
        Constant term (default 0, left out).

    Returns
    -------
    str
        For example ``'x - 0.5 y'``; ``'0'`` when every term is zero.

    >>> format_linear([1.0, -0.5, 0.0], ["x", "y", "z"], 2.0)
    'x - 0.5 y + 2'
    """
    parts = []
    for c, n in [(c, n) for c, n in zip(coeffs, names) if c != 0] + ([(constant, "")] if constant else []):
        body = n if n and abs(abs(c) - 1) < 1e-12 else (f"{abs(c):.4g} {n}".strip())
        parts.append(("- " if c < 0 else "+ ") + body)
    if not parts:
        return "0"
    text = " ".join(parts)
    return text[2:] if text.startswith("+ ") else "-" + text[2:]


def structural_invariants(vehicle, model="paper", thrust=None, missing=None, n_points=12, seed=1):
    """Functions of the state that no thruster changes and that evolve on their own.

    Parameters
    ----------
    vehicle : Vehicle
    model : {'paper', 'rigid_body'}, optional
    thrust : array_like, shape (N,), optional
        Operating thrust of the drift (N); default the hover trim.
    missing : AccessibilityResult, optional
        If given, each quantity lists the missing states its family explains
        (differentials evaluated at that result's state).
    n_points : int, optional
        Number of random states the identities are checked at (default 12).
    seed : int, optional
        Seed of the random states (default 1; deterministic).

    Returns
    -------
    list of ConservedQuantity
        The largest family of library functions h with ``L_{g_i} h = 0`` for
        every thruster and ``d(L_f h)`` in the span of the family's
        differentials, at every test state (relative tolerance 1e-9).
    """
    import sympy

    check_model(model)
    if int(n_points) < 2:
        raise ParameterError(f"n_points must be >= 2, got {n_points!r}")
    form = control_affine_form(vehicle, model, thrust)
    state = form.state_symbols
    library = candidate_functions(model, state)
    names = list(library)
    exprs = [library[n][0] for n in names]
    grad = sympy.Matrix([[sympy.diff(e, s) for s in state] for e in exprs])
    hess = [sympy.hessian(e, state) for e in exprs]
    grad_fn = sympy.lambdify([state], grad, modules="numpy")
    hess_fn = sympy.lambdify([state], hess, modules="numpy")
    value_fn = sympy.lambdify([state], exprs, modules="numpy")
    points = _random_states(int(n_points), seed)
    thrust0 = np.broadcast_to(form.thrust, (len(points), vehicle.n_thrusters))
    f_at = form.drift_at(points)                                    # (P, 12)
    a_at, g_at = jacobians(vehicle, points, thrust0, model)          # (P, 12, 12), (P, 12, N)
    grads = np.array([np.asarray(grad_fn(p), dtype=float) for p in points])     # (P, H, 12)
    hesss = np.array([np.asarray(hess_fn(p), dtype=float) for p in points])     # (P, H, 12, 12)
    values = np.array([np.asarray(value_fn(p), dtype=float) for p in points])   # (P, H)
    # 1. no thruster changes h
    lg = np.einsum("phs,psi->phi", grads, g_at)
    lg_scale = np.einsum("phs,psi->phi", np.abs(grads), np.abs(g_at))
    input_free = np.all(np.abs(lg) <= _TOL * np.maximum(lg_scale, 1e-300), axis=(0, 2))
    family = [i for i in range(len(names)) if input_free[i]]
    # 2. drop h until d(L_f h) lies in the span of the family's differentials everywhere
    lf = np.einsum("phs,ps->ph", grads, f_at)
    dlf = np.einsum("phst,pt->phs", hesss, f_at) + np.einsum("pts,pht->phs", a_at, grads)
    dlf_scale = (np.einsum("phst,pt->phs", np.abs(hesss), np.abs(f_at))
                 + np.einsum("pts,pht->phs", np.abs(a_at), np.abs(grads)))
    changed = True
    while changed and family:
        changed = False
        for i in list(family):
            ok = True
            for p in range(len(points)):
                if not np.any(np.abs(dlf[p, i]) > _TOL * dlf_scale[p, i]):
                    continue
                # one diagonal scaling of the state components for target and basis alike
                scale = np.maximum(np.maximum(dlf_scale[p, i], np.abs(grads[p, family]).max(axis=0)), 1e-300)
                basis = grads[p, family].T / scale[:, None]
                target = dlf[p, i] / scale
                coef, *_ = np.linalg.lstsq(basis, target, rcond=None)
                if np.linalg.norm(basis @ coef - target) > 1e-7 * max(np.linalg.norm(target), 1e-300):
                    ok = False
                    break
            if not ok:
                family.remove(i)
                changed = True
    if not family:
        return []
    # differentials at the evaluation state (for the covectors and the explanations)
    x_eval = np.zeros(N_STATES) if missing is None else np.asarray(missing.state, dtype=float)
    grad_eval = np.asarray(grad_fn(x_eval), dtype=float)
    explained = _explained(missing, grad_eval[family]) if missing is not None else []
    alloc = vehicle.allocation_matrix()
    no_yaw_torque = np.all(np.abs(alloc[5]) <= 1e-12 * max(np.abs(alloc).max(), 1e-300))
    jx, jy, jz = vehicle.inertia
    out = []
    fam_names = [names[i] for i in family]
    for i in family:
        scale = np.einsum("ps,ps->p", np.abs(grads[:, i]), np.abs(f_at))
        conserved = bool(np.all(np.abs(lf[:, i]) <= _TOL * np.maximum(scale, 1e-300)))
        terms = None
        if conserved:
            rate = f"d/dt {names[i]} = 0"
            terms = {}
        else:
            design = np.hstack([values[:, family], np.ones((len(points), 1))])
            coef, *_ = np.linalg.lstsq(design, lf[:, i], rcond=None)
            fit = design @ coef
            if np.max(np.abs(fit - lf[:, i])) <= 1e-7 * max(np.max(np.abs(lf[:, i])), 1e-300):
                top = max(np.max(np.abs(coef)), 1e-300)
                coef = np.where(np.abs(coef) <= 1e-9 * top, 0.0, coef)
                rate = f"d/dt {names[i]} = " + format_linear(coef[:-1], fam_names, coef[-1])
                terms = {n: float(f"{c:.12g}") for n, c in zip(fam_names + ["1"], coef) if c != 0}
            else:
                rate = f"d/dt {names[i]} is a function of {', '.join(fam_names)} only"
        reason = "no thruster changes it (L_g h = 0 for every thruster)"
        if no_yaw_torque and names[i] in ("yaw_dot", "yaw") and model == "paper":
            reason += ("; yaw'' = (tau_z - B_yaw yaw')/J3 and no thruster makes yaw torque "
                       "(allocation row torque_yaw_z is zero)")
        if no_yaw_torque and names[i] == "body_rate_z":
            reason += ("; Euler: J_z w_z' = tau_z - (J_y - J_x) w_x w_y - B_yaw w_z with tau_z = 0 for every "
                       "thrust (allocation row torque_yaw_z is zero)")
            if jx == jy:
                reason += f" and J_x = J_y = {jx:.4g} kg m^2"
        cov = grad_eval[i]
        top = np.abs(cov).max()
        covector = {STATE_NAMES[k]: float(cov[k] / top) for k in range(N_STATES)
                    if top > 0 and abs(cov[k]) > 1e-12 * top}
        out.append(ConservedQuantity(name=names[i], expression=_expression_text(library[names[i]][0]),
                                     kind="conserved" if conserved else "autonomous", rate=rate,
                                     reason=reason, covector=covector, explains=explained, rate_terms=terms))
    return out


def _expression_text(expr):
    import sympy

    return sympy.sstr(expr)


def _explained(result, grads):
    """Missing states of `result` carried by missing covectors in the span of the differentials `grads`."""
    if result is None or not result.missing_directions:
        return []
    covs = np.array([[d.get(n, 0.0) for n in STATE_NAMES] for d in result.missing_directions])
    scale = np.maximum(np.abs(np.vstack([covs, grads])).max(axis=0), 1e-300)
    basis = (grads / scale).T
    out = []
    for v in covs:
        target = v / scale
        coef, *_ = np.linalg.lstsq(basis, target, rcond=None)
        if np.linalg.norm(basis @ coef - target) <= 1e-6 * np.linalg.norm(target):
            out.extend(STATE_NAMES[k] for k in range(N_STATES) if v[k] != 0 and STATE_NAMES[k] not in out)
    return [n for n in STATE_NAMES if n in out]
