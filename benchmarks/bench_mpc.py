"""Steps per second of the MPC in the simulator against a plain OSQP loop written here, in the same run.

Ours: ``simulate(vehicle, "yaw-step", controller="mpc")`` of paper-ehdav at
thrust-to-weight 1.5 (max_thrust 0.25 mN, the limits active during the
turn), horizon 20, 1 ms steps, 2 s: one warm-started, polished OSQP solve per
step plus the nonlinear plant in the compiled kernel, timed as the whole call.

Baseline: the same QP set up here with OSQP's sparse MPC formulation (the
example of OSQP's documentation), looped over the same 2,000 steps on the
discretized linear model (``x <- A_d x + B_d du``): the solver alone, no
plant, no actuation, no records.  The ratio says what the simulator adds to
the solver.  Prints each figure and ratio; the last line is one JSON object.

    python benchmarks/bench_mpc.py
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ionocraft.control.mpc import HoverMPC
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import get_scenario, simulate

DT = 1e-3
DURATION = 2.0
HORIZON = 20


def plain_osqp_loop(mpc, x0, x_ref, steps):
    """The MPC's QP built from scratch with OSQP and solved each step on the linear model; returns seconds."""
    import osqp
    import scipy.sparse as sparse

    from ionocraft.control.lqr import hover_lqr

    a_d, b_d, p = mpc.A_d, mpc.B_d, mpc.P
    n, m = b_d.shape
    h = HORIZON
    lqr = hover_lqr(VEHICLE)
    q, r = lqr.Q * DT, lqr.R * DT
    cost = sparse.block_diag([sparse.kron(sparse.eye(h), q), p, sparse.kron(sparse.eye(h), r)], format="csc")
    a_eq = sparse.hstack([sparse.kron(sparse.eye(h + 1), -sparse.eye(n)) + sparse.kron(sparse.eye(h + 1, k=-1), a_d),
                          sparse.kron(sparse.vstack([sparse.csc_matrix((1, h)), sparse.eye(h)]), b_d)])
    a_in = sparse.hstack([sparse.csc_matrix((h * m, (h + 1) * n)), sparse.eye(h * m)])
    lo = np.concatenate([np.zeros((h + 1) * n), np.tile(mpc.du_lo, h)])
    hi = np.concatenate([np.zeros((h + 1) * n), np.tile(mpc.du_hi, h)])
    solver = osqp.OSQP()
    solver.setup(2 * cost, np.zeros(cost.shape[0]), sparse.vstack([a_eq, a_in], format="csc"), lo, hi,
                 verbose=False, warm_starting=True, eps_abs=1e-5, eps_rel=1e-5, polishing=True)
    x = x0 - x_ref
    start = time.perf_counter()
    for _ in range(steps):
        lo[:n] = -x
        hi[:n] = -x
        solver.update(l=lo, u=hi)
        res = solver.solve(raise_error=False)
        du = res.x[(h + 1) * n:(h + 1) * n + m]
        x = a_d @ x + b_d @ du
    return time.perf_counter() - start


VEHICLE = load_vehicle("paper-ehdav", {"max_thrust": "0.25e-3"})


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.parse_args(argv)
    steps = int(round(DURATION / DT))
    scen = get_scenario("yaw-step")
    simulate(VEHICLE, scen, duration=0.01, controller="mpc")          # warm-up (kernel compiled and cached)
    best = None
    for _ in range(2):
        t = time.perf_counter()
        res = simulate(VEHICLE, scen, duration=DURATION, dt=DT, controller="mpc", mpc_horizon=HORIZON,
                       progress=False)
        elapsed = time.perf_counter() - t
        best = elapsed if best is None else min(best, elapsed)
    ours = steps / best
    info = res.provenance["settings"]["mpc"]
    at_limit = float(np.mean(np.any(np.isclose(res.thrust_applied[0], 0.0, atol=1e-12)
                                    | np.isclose(res.thrust_applied[0], 0.25e-3, rtol=1e-9), axis=1)))
    print(f"ours, simulate(controller='mpc'), horizon {HORIZON}: {ours:,.0f} steps/s ({best:.2f} s for {steps} steps; "
          f"{info['osqp_iterations'] / info['qp_solves']:.1f} OSQP iterations per solve, "
          f"{100 * at_limit:.1f} % of the records with a thrust at a limit)")
    mpc = HoverMPC(VEHICLE, horizon=HORIZON, dt=DT, reference=scen.x_ref())
    plain = min(plain_osqp_loop(mpc, scen.x0(), scen.x_ref(), steps) for _ in range(2))
    plain_rate = steps / plain
    print(f"plain OSQP loop on the linear model, same QP: {plain_rate:,.0f} steps/s ({plain:.2f} s)")
    print(f"ratio ours / plain OSQP loop: {ours / plain_rate:.2f}")
    print(json.dumps({"benchmark": "mpc", "horizon": HORIZON, "steps": steps, "mpc_steps_per_s": ours,
                      "plain_osqp_steps_per_s": plain_rate, "ratio": ours / plain_rate,
                      "osqp_iterations_per_solve": info["osqp_iterations"] / info["qp_solves"],
                      "records_at_a_limit": at_limit}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
