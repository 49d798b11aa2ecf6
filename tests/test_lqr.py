"""LQR at hover: python-control's gains against SciPy's Riccati solver, refusal, subsystem design."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from ionocraft.errors import ParameterError, UncontrollableError
from ionocraft.control.lqr import default_weights, hover_lqr
from ionocraft.model.vehicle import load_vehicle


@pytest.mark.parametrize("preset, overrides", [("paper-ehdav", {}), ("paper-ehdav", {"alpha": 0.05}),
                                               ("paper-quadcopter", {}), ("berkeley-2018", {"alpha": 0.2})])
def test_gains_equal_scipy_riccati(preset, overrides):
    ctrl = hover_lqr(load_vehicle(preset, overrides))
    p = scipy.linalg.solve_continuous_are(ctrl.A, ctrl.B, ctrl.Q, ctrl.R)
    k = np.linalg.solve(ctrl.R, ctrl.B.T @ p)
    np.testing.assert_allclose(ctrl.K, k, rtol=1e-6, atol=1e-9 * np.abs(k).max())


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
