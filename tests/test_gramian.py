"""Finite-horizon controllability Gramian: closed forms, quadrature, Lyapunov, python-control."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm, solve_continuous_lyapunov

from ionocraft.analysis.gramian import _van_loan, gramian, gramian_measures
from ionocraft.errors import ParameterError
from ionocraft.model.linearization import jacobians
from ionocraft.model.vehicle import load_vehicle


def quadrature(a, b, horizon):
    integrand = lambda t: expm(a * t) @ b @ b.T @ expm(a.T * t)     # noqa: E731
    return quad_vec(integrand, 0.0, horizon, epsabs=0.0, epsrel=1e-12)[0]


@pytest.mark.parametrize("horizon", [0.5, 3.0, 40.0])
def test_double_integrator_closed_form(horizon):
    res = gramian([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], horizon)
    t = horizon
    expected = np.array([[t ** 3 / 3, t ** 2 / 2], [t ** 2 / 2, t]])
    np.testing.assert_allclose(res.matrix, expected, rtol=1e-13)
    ev = np.linalg.eigvalsh(expected)
    assert np.isclose(float(res.min_eigenvalue), ev[0], rtol=1e-10)
    assert np.isclose(float(res.log_det), np.log(t ** 4 / 12), rtol=1e-12)
    assert np.isclose(float(res.trace), t ** 3 / 3 + t, rtol=1e-13)


@pytest.mark.parametrize("name, params", [("paper-ehdav", {"alpha": 0.3}), ("paper-quadcopter", {})])
def test_hover_gramian_matches_quadrature(name, params):
    """The marginally stable hover (nilpotent A) where python-control's gram refuses."""
    v = load_vehicle(name, params)
    a, b = jacobians(v)
    res = gramian(a, b, 0.7)
    ref = quadrature(a, b, 0.7)
    # entries span many decades: compare each against its diagonal scale
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    assert np.max(np.abs(res.matrix - ref) / scale) < 1e-9
    ev_ref = np.linalg.eigvalsh(ref * (1 / np.sqrt(np.diag(ref)))[:, None] * (1 / np.sqrt(np.diag(ref)))[None, :])
    logdet_ref = np.sum(np.log(ev_ref)) + np.sum(np.log(np.diag(ref)))
    assert np.isclose(float(res.log_det), logdet_ref, rtol=1e-9)


def test_python_control_refuses_the_hover_system():
    control = pytest.importorskip("control")
    a, b = jacobians(load_vehicle("paper-ehdav"))
    with pytest.raises(ValueError):
        control.gram(control.ss(a, b, np.eye(12), 0), "c")
    assert np.all(np.isfinite(gramian(a, b, 1.0).matrix))


def stable_system(seed=3):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(5, 5)) - 5.0 * np.eye(5)
    b = rng.normal(size=(5, 2))
    assert np.all(np.linalg.eigvals(a).real < -0.5)
    return a, b


def test_long_horizon_tends_to_the_lyapunov_solution():
    a, b = stable_system()
    w_inf = solve_continuous_lyapunov(a, -b @ b.T)          # A W + W A^T + B B^T = 0
    res = gramian(a, b, 60.0)
    np.testing.assert_allclose(res.matrix, w_inf, rtol=1e-11, atol=1e-13 * np.abs(w_inf).max())
    # the straight block exponential overflows here (exp(-A T) ~ e^300): the doubling form does not
    assert np.all(np.isfinite(res.matrix))


def test_long_horizon_matches_control_gram():
    control = pytest.importorskip("control")
    try:
        import slycot  # noqa: F401
    except ImportError:
        pytest.skip("python-control's gram needs slycot, which is not installed")
    a, b = stable_system()
    w_ctrl = control.gram(control.ss(a, b, np.eye(5), 0), "c")
    np.testing.assert_allclose(gramian(a, b, 60.0).matrix, w_ctrl, rtol=1e-10)


def test_general_system_matches_quadrature_and_van_loan():
    rng = np.random.default_rng(12)
    a = rng.normal(size=(4, 4))
    b = rng.normal(size=(4, 2))
    ref = quadrature(a, b, 1.5)
    np.testing.assert_allclose(gramian(a, b, 1.5).matrix, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    np.testing.assert_allclose(_van_loan(a, b, 1.5), ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())


def test_batched_equals_single():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(6, 3, 3)) - 2 * np.eye(3)
    b = rng.normal(size=(6, 3, 2))
    batch = gramian(a, b, 2.0)
    for i in range(6):
        one = gramian(a[i], b[i], 2.0)
        np.testing.assert_allclose(batch.matrix[i], one.matrix, rtol=1e-12)
        assert np.isclose(batch.min_eigenvalue[i], float(one.min_eigenvalue), rtol=1e-10)
        assert np.isclose(batch.log_det[i], float(one.log_det), rtol=1e-12)


def test_uncontrollable_is_singular():
    a, b = jacobians(load_vehicle("paper-ehdav", {"alpha": 0.0}))
    res = gramian(a, b, 1.0)
    assert bool(res.singular) and float(res.min_eigenvalue) == 0.0 and float(res.log_det) == -np.inf
    # yaw and yaw_dot get no input energy at all
    assert res.matrix[10, 10] == 0.0 and res.matrix[11, 11] == 0.0


def test_tiny_tilt_is_weak_but_regular():
    """alpha = 1e-6: the Gramian is regular; its smallest eigenvalue is the yaw direction."""
    a, b = jacobians(load_vehicle("paper-ehdav", {"alpha": 1e-6}))
    res = gramian(a, b, 1.0)
    assert not bool(res.singular)
    strong = gramian(*jacobians(load_vehicle("paper-ehdav", {"alpha": 0.3})), 1.0)
    assert float(res.min_eigenvalue) < 1e-5 * float(strong.min_eigenvalue)
    # accurate despite 1e15 between the largest and smallest eigenvalue: the yaw block is exact
    l_s, j3 = 0.01 * np.sin(1e-6), 1.1e-9
    # yaw torque per thrust is +-l sin(alpha): B_yaw_dot row = l s / J3 * [1, -1, 1, -1]
    w_yaw = 4 * (l_s / j3) ** 2 * np.array([[1 / 3, 1 / 2], [1 / 2, 1.0]])
    np.testing.assert_allclose(res.matrix[10:, 10:], w_yaw, rtol=1e-9)
    assert np.isclose(float(res.min_eigenvalue), np.linalg.eigvalsh(w_yaw)[0], rtol=1e-6)


def test_measures_of_a_given_matrix():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(4, 4))
    w = m @ m.T + 0.1 * np.eye(4)
    lo, hi, tr, ld, sing = gramian_measures(w)
    ev = np.linalg.eigvalsh(w)
    assert np.isclose(lo, ev[0]) and np.isclose(hi, ev[-1]) and np.isclose(tr, np.trace(w))
    assert np.isclose(ld, np.linalg.slogdet(w)[1]) and not sing


@pytest.mark.parametrize("kwargs, pattern", [
    ({"A": [[0.0, 1.0]], "B": [[1.0]], "horizon": 1.0}, "square"),
    ({"A": [[0.0]], "B": [[1.0], [2.0]], "horizon": 1.0}, "rows"),
    ({"A": [[0.0]], "B": [[1.0]], "horizon": 0.0}, "> 0"),
    ({"A": [[0.0]], "B": [[1.0]], "horizon": "abc"}, "number"),
    ({"A": [[np.nan]], "B": [[1.0]], "horizon": 1.0}, "finite"),
])
def test_bad_input(kwargs, pattern):
    with pytest.raises(ParameterError, match=pattern):
        gramian(**kwargs)


def test_a_horizon_too_long_is_one_clear_error():
    from ionocraft.errors import ParameterError
    from ionocraft.model.linearization import jacobians
    from ionocraft.model.vehicle import load_vehicle

    A, B = jacobians(load_vehicle("paper-ehdav"))
    assert np.isfinite(gramian(A, B, 1e25).min_eigenvalue)
    with pytest.raises(ParameterError, match="horizon 1e\\+100 s is too long: the Gramian overflows"):
        gramian(A, B, 1e100)
