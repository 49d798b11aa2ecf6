"""Linear MPC at hover (ionocraft.control.mpc): against the discrete LQR, a condensed BVLS, and in flight."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.optimize import lsq_linear

from ionocraft.control.mpc import HoverMPC, MPCError
from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate


@pytest.fixture(scope="module")
def weak():
    return load_vehicle("paper-ehdav", {"max_thrust": "0.25e-3"})          # thrust-to-weight 1.5


def _weights(vehicle, dt):
    from ionocraft.control.lqr import hover_lqr

    lqr = hover_lqr(vehicle)
    return lqr.Q * dt, lqr.R * dt


def test_without_active_limits_the_first_move_is_the_discrete_lqr(weak):
    """Terminal cost P from the DARE: the unconstrained MPC is the discrete LQR, whatever the horizon."""
    mpc = HoverMPC(weak, horizon=15)
    q, r = _weights(weak, mpc.dt)
    assert np.allclose(mpc.P, solve_discrete_are(mpc.A_d, mpc.B_d, q, r), rtol=1e-10)
    k_d = np.linalg.solve(r + mpc.B_d.T @ mpc.P @ mpc.B_d, mpc.B_d.T @ mpc.P @ mpc.A_d)
    x0 = np.array([2e-4, 0, -1e-4, 0, 1e-4, 0, 1e-3, 0, -1e-3, 0, 2e-3, 0])
    e0 = mpc.error(x0)                  # the law's error: x, y in the heading frame (yaw 2 mrad)
    assert np.allclose(e0[[4, 6, 8, 10]], x0[[4, 6, 8, 10]]) and not np.array_equal(e0, x0)
    du = mpc.thrust(0.0, x0) - mpc.hover_thrust
    assert np.max(np.abs(du + k_d @ e0)) < 1e-7 * np.abs(k_d @ e0).max()
    assert mpc.solves == 1 and mpc.inaccurate == 0


def test_with_active_limits_the_first_move_is_the_condensed_bounded_least_squares(weak):
    """The same QP condensed (e = Phi e0 + Gamma du) and solved by SciPy's BVLS: the same first move."""
    from scipy.linalg import block_diag

    h = 6
    mpc = HoverMPC(weak, horizon=h)
    q, r = _weights(weak, mpc.dt)
    n, m = mpc.B_d.shape
    x0 = np.array([0.25, 0, -0.25, 0, 0.25, 0, 0.5, 0, -0.5, 0, 1.0, 0])     # five times hover-recovery's offset
    e0 = mpc.error(x0)
    phi = np.vstack([np.linalg.matrix_power(mpc.A_d, k) for k in range(h + 1)])
    gamma = np.zeros(((h + 1) * n, h * m))
    for k in range(1, h + 1):
        for j in range(k):
            gamma[k * n:(k + 1) * n, j * m:(j + 1) * m] = np.linalg.matrix_power(mpc.A_d, k - 1 - j) @ mpc.B_d
    # cost = |W_x e|^2 + |W_u du|^2, W^T W the block-diagonal weights (Q ... Q, P; R ... R)
    w_x = np.linalg.cholesky(block_diag(*([q] * h + [mpc.P]))).T
    w_u = np.linalg.cholesky(block_diag(*([r] * h))).T
    a = np.vstack([w_x @ gamma, w_u])
    y = np.concatenate([-w_x @ phi @ e0, np.zeros(h * m)])
    ref = lsq_linear(a, y, bounds=(np.tile(mpc.du_lo, h), np.tile(mpc.du_hi, h)), method="bvls", tol=1e-14).x
    du = mpc.thrust(0.0, x0) - mpc.hover_thrust
    moves = ref.reshape(h, m)
    assert np.any(np.isclose(moves, mpc.du_lo) | np.isclose(moves, mpc.du_hi))           # a limit is active
    assert np.allclose(du, ref[:m], rtol=0, atol=1e-7 * weak.thrust_limits[:, 1].max())


def test_mpc_flies_within_the_limits_and_reaches_the_target(weak):
    run = simulate(weak, scenario="yaw-step", duration=1.0, controller="mpc", mpc_horizon=10)
    s = run.summary(0)
    assert s["stop_reason"] == "completed" and s["target_reached"]
    app = run.thrust_applied[0]
    assert np.all(app >= -1e-15) and np.all(app <= 0.25e-3 + 1e-15)
    mpc = run.provenance["settings"]["mpc"]
    assert mpc["horizon"] == 10 and mpc["qp_solves"] == 1001 and mpc["inaccurate_solves"] == 0
    # a Monte Carlo: each vehicle its own warm-started QP
    from ionocraft.simulation import Uncertainty

    mc = simulate(weak, scenario="yaw-step", duration=0.5, controller="mpc", mpc_horizon=5, n_vehicles=3, seed=2,
                  uncertainty=Uncertainty(thrust_gain_std=0.05))
    assert mc.provenance["settings"]["mpc"]["qp_solves"] == 3 * 501
    assert len({round(float(x), 12) for x in mc.state("yaw")[:, -1]}) == 3


def test_bad_mpc_requests(weak, cli):
    with pytest.raises(ParameterError, match="use method 'rk4'"):
        simulate(weak, scenario="yaw-step", controller="mpc", method="adaptive")
    with pytest.raises(ParameterError, match="horizon must be a whole number"):
        simulate(weak, scenario="yaw-step", controller="mpc", mpc_horizon=0)
    with pytest.raises(ParameterError, match=r"mpc_horizon \(--mpc-horizon\) goes with"):
        simulate(weak, scenario="yaw-step", mpc_horizon=5)
    with pytest.raises(ParameterError, match="hold must be 'step'"):
        simulate(weak, scenario="yaw-step", controller="mpc", hold="none")
    from ionocraft.errors import HoverInfeasibleError

    with pytest.raises(HoverInfeasibleError):          # no hover within the limits: nothing to predict around
        HoverMPC(load_vehicle("paper-ehdav", {"max_thrust": "1e-4"}), horizon=3)
    assert issubclass(MPCError, ParameterError)
    mpc = HoverMPC(weak, horizon=3)
    for state, message in [(np.zeros(11), "12 finite numbers"), ([np.nan] * 12, "not all finite"),
                           (["a"] * 12, "must be 12 numbers")]:
        with pytest.raises(ParameterError, match=message):
            mpc.thrust(0.0, state)
    with pytest.raises(ParameterError, match="reference must be 12"):
        HoverMPC(weak, reference=np.zeros(3))
    from ionocraft.errors import UncontrollableError

    with pytest.raises(UncontrollableError, match="the MPC needs every state controllable"):
        simulate(load_vehicle("paper-ehdav", {"alpha": "0"}), scenario="yaw-step", controller="mpc")
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--controller", "mpc", "--mpc-horizon", "5",
              "--duration", "0.3", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["provenance"]["settings"]["mpc"]["horizon"] == 5
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--mpc-horizon", "0")
    assert res.returncode == 2
    # one QP per vehicle and step is counted in the estimate: a long Monte Carlo asks for --yes first
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--controller", "mpc", "--n", "200")
    assert res.returncode == 2 and "pass --yes" in res.stderr and "min" in res.stderr


def test_the_mpc_sees_the_sensor_noise_the_law_would(weak):
    """Sensor noise reaches the MPC (the law's counter-based normals): a noisy run differs, and repeats itself."""
    clean = simulate(weak, scenario="yaw-step", controller="mpc", mpc_horizon=5, duration=0.05)
    noisy = [simulate(weak, scenario="yaw-step", controller="mpc", mpc_horizon=5, duration=0.05,
                      sensor_noise_std=1e-3, seed=4) for _ in range(2)]
    np.testing.assert_array_equal(noisy[0].states, noisy[1].states)
    assert np.max(np.abs(noisy[0].thrust_commanded - clean.thrust_commanded)) > 1e-9


@pytest.mark.slow
def test_the_controller_comparison_script_runs(tmp_path, capsys):
    """examples/compare_controllers.py (the Monte Carlo table of docs/control.md), on a few vehicles."""
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "compare_controllers.py"
    main = runpy.run_path(str(script))["main"]
    assert main(["--n", "4", "--mpc-n", "1", "--duration", "0.2", "--plot", str(tmp_path / "c.png")]) == 0
    table = capsys.readouterr().out.splitlines()
    assert len(table) == 2 + 3 * 4 and table[2].startswith("| 1.5 | lqr | 4 | 100.0 % |")
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"
