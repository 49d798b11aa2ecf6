"""Constrained allocation (ionocraft.control.allocation) against SciPy's BVLS, and flown by the kernel."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from ionocraft.control.allocation import PRIORITY, WRENCH_ROWS, allocate, allocation_metric
from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import Uncertainty, simulate

VEHICLES = ["paper-ehdav", "paper-quadcopter", "examples/hexacopter.toml", "berkeley-2018"]


def _commands(vehicle, n, seed=0):
    """Commands around and beyond the thrust box (each thruster up to 60 % of its range outside)."""
    lim = vehicle.thrust_limits
    span = lim[:, 1] - lim[:, 0]
    return np.random.default_rng(seed).uniform(lim[:, 0] - 0.6 * span, lim[:, 1] + 0.6 * span, (n, len(lim)))


def _kkt_residual(h, u, c, lim):
    """Largest violation of the optimality conditions of min (u - c)^T H (u - c) over the box."""
    g = h @ (u - c)
    at_lo, at_hi = u <= lim[:, 0], u >= lim[:, 1]
    free = ~(at_lo | at_hi)
    return max(np.max(np.abs(g[free]), initial=0.0), np.max(-g[at_lo], initial=0.0), np.max(g[at_hi], initial=0.0))


@pytest.mark.parametrize("name", VEHICLES)
def test_allocation_is_the_bounded_least_squares_optimum(name):
    """Against scipy.optimize.lsq_linear (BVLS) on ||L^T (u - c)||, H = L L^T: the same point, or a better one."""
    v = load_vehicle(name)
    h = allocation_metric(v.allocation_matrix())
    chol = np.linalg.cholesky(h)
    lim = v.thrust_limits
    cmds = _commands(v, 200)
    ours = allocate(v, cmds)
    assert ours.shape == cmds.shape
    assert np.all(ours >= lim[:, 0]) and np.all(ours <= lim[:, 1])
    scale = np.abs(h).max() * lim[:, 1].max()
    cond = np.linalg.cond(h)
    for c, u in zip(cmds, ours):
        ref = lsq_linear(chol.T, chol.T @ c, bounds=(lim[:, 0], lim[:, 1]), method="bvls", tol=1e-15).x
        assert _kkt_residual(h, u, c, lim) <= 1e-12 * scale
        ours_cost, ref_cost = (u - c) @ h @ (u - c), (ref - c) @ h @ (ref - c)
        assert ours_cost <= ref_cost * (1 + 1e-9) + 1e-14 * np.abs(h).max() * lim[:, 1].max() ** 2
        assert np.max(np.abs(u - ref)) <= 1e-12 * cond * lim[:, 1].max()


def test_a_command_inside_the_limits_is_returned_unchanged():
    v = load_vehicle("paper-ehdav")
    inside = np.clip(_commands(v, 50), 0.0, 5e-4)
    assert np.array_equal(allocate(v, inside), inside)


def test_priorities_keep_thrust_and_roll_pitch_and_give_up_yaw():
    """A command whose yaw torque cannot be met: the allocator keeps force z and roll/pitch torque (errors
    1/PRIORITY-ish of clipping's) and takes the loss in yaw."""
    v = load_vehicle("paper-ehdav")
    a = v.allocation_matrix()[list(WRENCH_ROWS)]
    hover = np.full(4, v.weight / a[0].sum())
    # a strong yaw demand: thrusters 1 and 3 up, 2 and 4 down (alpha tilts make that a yaw torque), with
    # a pitch correction that pushes thruster 1 past its limit
    cmd = hover + np.array([4.0e-4, -1.6e-4, 2.9e-4, -1.6e-4])
    clipped = np.clip(cmd, *v.thrust_limits.T)
    allocated = allocate(v, cmd)
    want = a @ cmd
    err_clip = np.abs(a @ clipped - want) / np.linalg.norm(a, axis=1)
    err_alloc = np.abs(a @ allocated - want) / np.linalg.norm(a, axis=1)
    assert err_alloc[:3].max() < 0.05 * err_clip[:3].max()
    assert err_alloc[3] > err_alloc[:3].max() * 10


def test_metric_and_bad_input():
    v = load_vehicle("paper-ehdav", {"alpha": "0"})           # no yaw authority: the yaw row is left out
    h = allocation_metric(v.allocation_matrix())
    assert np.allclose(h, h.T) and np.all(np.linalg.eigvalsh(h) > 0)
    assert allocation_metric(np.stack([v.allocation_matrix()] * 3)).shape == (3, 4, 4)
    with pytest.raises(ParameterError, match="shape"):
        allocation_metric(np.zeros((5, 4)))
    with pytest.raises(ParameterError, match="must be > 0"):
        allocation_metric(v.allocation_matrix(), priority=0)
    with pytest.raises(ParameterError, match=r"shape \(4,\)"):
        allocate(v, [1.0, 2.0])
    with pytest.raises(ParameterError, match="finite"):
        allocate(v, [np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ParameterError, match="must be numbers"):
        allocate(v, ["a"] * 4)
    assert PRIORITY == 1e3


def _saturating():
    return load_vehicle("paper-ehdav", {"max_thrust": "0.25e-3"})       # thrust-to-weight 1.5


def test_kernel_flies_the_allocator_and_clips_nothing_inside_the_limits():
    v = _saturating()
    run = simulate(v, scenario="yaw-step", duration=0.5, controller="lqr-allocation")
    lqr = simulate(v, scenario="yaw-step", duration=0.5)
    assert run.provenance["settings"]["controller"] == "lqr-allocation"
    cmd, app = run.thrust_commanded[0], run.thrust_applied[0]
    outside = np.any((cmd < v.thrust_limits[:, 0]) | (cmd > v.thrust_limits[:, 1]), axis=1)
    assert outside.sum() > 5                                     # it saturates
    # every recorded step: the applied thrust is the interpreted allocator's answer to the command
    assert np.allclose(app, allocate(v, cmd), rtol=0, atol=1e-18)
    assert not np.allclose(run.states, lqr.states)
    # the first saturation: identical up to it
    first = int(np.flatnonzero(outside)[0])
    assert np.array_equal(run.states[0, :first + 1], lqr.states[0, :first + 1])
    # unsaturated flight: the same bits as the clipping LQR
    calm = load_vehicle("paper-ehdav")
    x0 = [0.01, 0, -0.01, 0, 0.01, 0, 0.02, 0, -0.02, 0, 0.05, 0]
    a = simulate(calm, scenario="hover-recovery", duration=0.5, initial_state=x0)
    b = simulate(calm, scenario="hover-recovery", duration=0.5, initial_state=x0, controller="lqr-allocation")
    assert a.saturated_any_time[0] == 0 and np.array_equal(a.states, b.states)


def test_allocation_alone_equals_in_a_batch():
    v = _saturating()
    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05)
    many = simulate(v, scenario="yaw-step", duration=0.3, controller="lqr-allocation", n_vehicles=3, seed=4,
                    uncertainty=unc)
    for i in range(3):
        one = simulate(v, scenario="yaw-step", duration=0.3, controller="lqr-allocation",
                       thrust_gain=many.plant["thrust_gain"][i], mass_scale=many.plant["mass"][i] / v.mass)
        assert np.array_equal(one.states[0], many.states[i])


@pytest.mark.slow
def test_adaptive_method_allocates_too():
    v = _saturating()
    rk4 = simulate(v, scenario="yaw-step", duration=0.3, controller="lqr-allocation", hold="none", dt=2e-4)
    ref = simulate(v, scenario="yaw-step", duration=0.3, controller="lqr-allocation", method="adaptive",
                   dt=2e-4, rtol=1e-9, atol=1e-12)
    # the allocated thrust has kinks where the active set changes: both integrators lose their order there
    assert np.max(np.abs(rk4.states - ref.states)) < 5e-5
    assert rk4.saturated_any_time[0] > 0


def test_cli_controller(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--set", "max_thrust=0.25e-3", "--controller",
              "lqr-allocation", "--duration", "1", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["provenance"]["settings"]["controller"] == "lqr-allocation" and data["stop_reason"] == "completed"
    res = cli("simulate", "paper-ehdav", "--scenario", "bracket-yaw", "--model", "rigid_body", "--controller",
              "lqr-allocation")
    assert res.returncode == 2 and "is open loop" in res.stderr
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--controller", "pid")
    assert res.returncode == 2 and "invalid choice" in res.stderr
    with pytest.raises(ParameterError, match="unknown controller 'pid'"):
        simulate(load_vehicle("paper-ehdav"), controller="pid")
