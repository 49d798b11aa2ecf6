"""Many logs of one input identified at once: a batched Gauss-Newton fit (Monte Carlo of an identification).

:func:`identify_many` fits the same parameters to L logs that share their
time grid and thrust commands (repeated flights of one designed input, or
seeded noise draws of one simulated flight): each Gauss-Newton iteration is
ONE simulate call of every log's vehicle and its perturbations (L x (1 + P)
vehicles, and 12 more per log when the initial states are estimated), so 200
repetitions cost a few kernel calls.  Each log gets its estimate and its
standard errors from its own Jacobian scaled by its own residual, as
:func:`ionocraft.identify.fit.identify` gives them; the coverage of the
2-sigma intervals over the repetitions checks both.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..model.states import N_STATES
from .fit import _STATE_SCALE, noise_levels
from .log import outputs_of
from .plant import estimands, replay

__all__ = ["identify_many"]


def identify_many(vehicle, logs, estimate, *, model="paper", iterations=5, initial_state=None, h=1e-6):
    """Fit `estimate` to each of `logs` (same times and thrust) by batched Gauss-Newton.

    Parameters
    ----------
    vehicle : Vehicle
        The start values.
    logs : sequence of FlightLog
        Logs of one input: the same time grid, thrust and outputs.
    estimate : sequence of str
        :func:`ionocraft.identify.plant.estimands` names.
    model : str, optional
    iterations : int, optional
        Gauss-Newton iterations (each one simulate call).
    initial_state : array_like, shape (12,), optional
        The known initial state of every log; None: estimated per log (12 nuisance unknowns each).
    h : float, optional
        Finite-difference step (in units of each parameter's scale).

    Returns
    -------
    dict
        ``estimate`` and ``std_error`` (L, P), ``rms`` (L,), ``names``, ``kernel_calls``, ``vehicles``.
    """
    logs = list(logs)
    if not logs:
        raise ParameterError("identify_many needs at least one log")
    first = logs[0]
    for lg in logs[1:]:
        if lg.time.shape != first.time.shape or not np.array_equal(lg.thrust, first.thrust) \
                or lg.names != first.names:
            raise ParameterError("identify_many needs logs of one input: the same times, thrust and outputs")
    est = estimands(vehicle, list(estimate))
    p = len(est)
    n_x = 0 if initial_state is not None else N_STATES
    n_z = p + n_x
    n_l = len(logs)
    scale = np.array([e.scale for e in est])
    theta0 = np.array([e.start for e in est])
    y = np.stack([lg.outputs for lg in logs])                    # (L, K, O)
    sigma = np.stack([noise_levels(lg) for lg in logs])          # (L, O)
    z = np.zeros((n_l, n_z))
    x_known = np.zeros(N_STATES) if initial_state is None else np.asarray(initial_state, dtype=float)
    calls = 0

    def evaluate(z):
        rows_theta = np.repeat(theta0[None] + z[:, :p] * scale, n_z + 1, axis=0)
        rows_x = np.repeat(x_known[None] + (z[:, p:] * _STATE_SCALE if n_x else np.zeros((n_l, N_STATES))),
                           n_z + 1, axis=0)
        for c in range(n_z):
            sel = np.arange(n_l) * (n_z + 1) + c + 1
            if c < p:
                rows_theta[sel, c] += h * scale[c]
            else:
                rows_x[sel, c - p] += h * _STATE_SCALE[c - p]
        states, ok = replay(vehicle, est, rows_theta, rows_x, first, model)
        if not np.all(ok):
            raise ParameterError("a replay diverged during the batched fit")
        out = outputs_of(states, first.names).reshape(n_l, n_z + 1, *y.shape[1:])
        r = (out[:, 0] - y) / sigma[:, None, :]                 # (L, K, O)
        jac = (out[:, 1:] - out[:, :1]) / h / sigma[:, None, None, :]   # (L, n_z, K, O)
        return r.reshape(n_l, -1), jac.reshape(n_l, n_z, -1).transpose(0, 2, 1)

    for _ in range(int(iterations)):
        r, jac = evaluate(z)
        calls += 1
        jtj = np.einsum("lki,lkj->lij", jac, jac)
        jtr = np.einsum("lki,lk->li", jac, r)
        z = z - np.linalg.solve(jtj + 1e-12 * np.eye(n_z) * np.trace(jtj, axis1=1, axis2=2)[:, None, None],
                                jtr[..., None])[..., 0]
    r, jac = evaluate(z)
    calls += 1
    jtj = np.einsum("lki,lkj->lij", jac, jac)
    dof = max(1, r.shape[1] - n_z)
    s2 = np.sum(r ** 2, axis=1) / dof
    cov = np.linalg.inv(jtj) * s2[:, None, None]
    se = np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2)[:, :p], 0.0)) * scale
    return {"names": [e.name for e in est], "estimate": theta0 + z[:, :p] * scale, "std_error": se,
            "rms": np.sqrt(np.mean(r ** 2, axis=1)), "kernel_calls": calls, "vehicles": n_l * (n_z + 1)}
