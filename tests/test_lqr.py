"""LQR at hover: python-control's gains against SciPy's Riccati solver, refusal, subsystem design."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.control.lqr import default_weights, hover_lqr
from ionocraft.errors import ParameterError, UncontrollableError
from ionocraft.model.vehicle import load_vehicle


@pytest.mark.parametrize("preset, overrides", [("paper-ehdav", {}), ("paper-ehdav", {"alpha": 0.05}),
                                               ("paper-quadcopter", {}), ("berkeley-2018", {"alpha": 0.2})])
def test_gains_equal_python_control_lqr(preset, overrides):
    """Our gain (SciPy's Riccati solver) against python-control's lqr (slycot's solver where installed)."""
    import control

    ctrl = hover_lqr(load_vehicle(preset, overrides))
    k, p, _ = control.lqr(ctrl.A, ctrl.B, ctrl.Q, ctrl.R)
    np.testing.assert_allclose(ctrl.K, k, rtol=1e-6, atol=1e-9 * np.abs(k).max())
    residual = ctrl.A.T @ p + p @ ctrl.A - p @ ctrl.B @ np.linalg.solve(ctrl.R, ctrl.B.T @ p) + ctrl.Q
    assert np.abs(residual).max() <= 1e-8 * np.abs(ctrl.Q).max()      # the reference solves the CARE


@pytest.mark.parametrize("preset, overrides", [("paper-ehdav", {"alpha": a}) for a in (0.1, 0.3, -0.3, 0.8)]
                         + [("paper-quadcopter", {}), ("uw-2020", {"alpha": 0.3}), ("berkeley-2018", {"alpha": 0.3})])
def test_closed_loop_stable_at_hover(preset, overrides):
    ctrl = hover_lqr(load_vehicle(preset, overrides))
    assert np.all(ctrl.closed_loop_eigenvalues.real < 0)
    # the default weights keep the fastest pole well below a 1 kHz control rate
    assert np.abs(ctrl.closed_loop_eigenvalues).max() < 1000


@pytest.mark.parametrize("preset, overrides", [("paper-ehdav", {"alpha": 0}), ("paper-quadcopter", {"C": 0})])
def test_uncontrollable_refused_with_states_named(preset, overrides):
    v = load_vehicle(preset, overrides)
    with pytest.raises(UncontrollableError, match="yaw, yaw_dot") as info:
        hover_lqr(v)
    assert info.value.uncontrollable_states == ["yaw", "yaw_dot"]
    ctrl = hover_lqr(v, controllable_subsystem=True)
    assert ctrl.uncontrolled_states == ["yaw", "yaw_dot"]
    eig = np.sort(np.abs(ctrl.closed_loop_eigenvalues))
    # exactly the two yaw modes stay at zero; everything else is stable
    assert np.all(eig[:2] < 1e-9)
    assert np.all(np.sort(ctrl.closed_loop_eigenvalues.real)[:-2] < 0)
    np.testing.assert_allclose(ctrl.K[:, 10:], 0, atol=1e-12)


def test_weights_settable():
    v = load_vehicle("paper-ehdav")
    base = hover_lqr(v)
    heavy = hover_lqr(v, Q={"yaw": 1e4})
    assert heavy.Q[10, 10] == 1e4
    assert np.abs(heavy.K[:, 10]).max() > np.abs(base.K[:, 10]).max()
    cheap = hover_lqr(v, R=1.0)
    np.testing.assert_allclose(cheap.R, np.eye(4))
    q, r = default_weights(v)
    np.testing.assert_allclose(hover_lqr(v, Q=np.diag(q), R=np.diag(r)).K, base.K)
    with pytest.raises(ParameterError, match="Q must be"):
        hover_lqr(v, Q=np.eye(3))
    with pytest.raises(ParameterError, match="R must be symmetric positive definite"):
        hover_lqr(v, R=-1.0)
    with pytest.raises(ParameterError, match="unknown state"):
        hover_lqr(v, Q={"heading": 1.0})


def _law_by_hand(ctrl, x, ref, yaw_frame=True, clip=True):
    """u = clip(u_hover - K e): e = x - ref, yaw error wrapped to [-pi, pi), x/y errors in the heading frame."""
    e = np.array(x, dtype=float) - ref
    e[10] = (e[10] + np.pi) % (2 * np.pi) - np.pi
    if yaw_frame:
        c, s = np.cos(x[10]), np.sin(x[10])
        rot = np.array([[c, s], [-s, c]])
        e[[0, 2]] = rot @ e[[0, 2]]
        e[[1, 3]] = rot @ e[[1, 3]]
    u = ctrl.hover_thrust - ctrl.K @ e
    return np.clip(u, ctrl.thrust_limits[:, 0], ctrl.thrust_limits[:, 1]) if clip else u


def test_thrust_is_the_documented_law():
    v = load_vehicle("paper-ehdav")
    ctrl = hover_lqr(v)
    np.testing.assert_array_equal(ctrl.thrust_limits, v.thrust_limits)
    rng = np.random.default_rng(3)
    states = rng.normal(0, 0.05, (40, 12))
    states[:, 10] = rng.uniform(-12, 12, 40)                 # yaw far outside (-pi, pi]
    refs = rng.normal(0, 0.05, (40, 12))
    refs[:, 10] = rng.uniform(-4, 4, 40)
    for yaw_frame in (True, False):
        for clip in (True, False):
            got = ctrl.thrust(states, refs, yaw_frame=yaw_frame, clip=clip)
            want = np.array([_law_by_hand(ctrl, x, r, yaw_frame, clip) for x, r in zip(states, refs)])
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    clipped = ctrl.thrust(states, refs)
    lo, hi = v.thrust_limits.T
    assert np.any(clipped == lo) and np.any(clipped == hi)      # both limits acted
    # a single state, the default reference (origin): shape (N,); at hover the hover thrust
    np.testing.assert_allclose(ctrl.thrust(np.zeros(12)), ctrl.hover_thrust, rtol=1e-15)
    assert ctrl.thrust(np.zeros((2, 3, 12))).shape == (2, 3, 4)
