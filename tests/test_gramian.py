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


# --------------------------------------------------------------------------- fast paths against the reference routes

def _hover_stack(n=40, seed=0):
    """Hover linearizations of paper-ehdav designs (nilpotent A), one of them at alpha = 0 (singular W)."""
    from ionocraft.model.linearization import batch_jacobians
    from ionocraft.model.trim import batch_hover_trim
    from ionocraft.model.vehicle import batch_vehicles

    rng = np.random.default_rng(seed)
    vals = {"alpha": rng.uniform(-0.6, 0.6, n), "arm": rng.uniform(0.005, 0.02, n), "mass": rng.uniform(40e-6, 80e-6, n)}
    vals["alpha"][3] = 0.0
    bv = batch_vehicles(load_vehicle("paper-ehdav"), vals)
    trim = batch_hover_trim(bv)
    ok = np.flatnonzero(trim.feasible)
    return batch_jacobians(bv.subset(ok), trim.thrust[ok])


def test_nilpotent_closed_form_matches_van_loan_and_quadrature_on_random_systems():
    """Permuted strictly triangular A: nilpotent, but not triangular; entries over decades."""
    rng = np.random.default_rng(21)
    for _ in range(6):
        n, m = int(rng.integers(3, 7)), int(rng.integers(1, 3))
        perm = rng.permutation(n)
        a = np.triu(rng.normal(size=(n, n)), 1) * 10.0 ** rng.uniform(-2, 2, (1, n))
        a = a[perm][:, perm]
        b = rng.normal(size=(n, m))
        res = gramian(a, b, 1.3)
        for ref in (_van_loan(a, b, 1.3), quadrature(a, b, 1.3)):
            scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
            assert np.max(np.abs(res.matrix - ref) / scale) < 1e-10


def test_scaling_passes_rescale_the_closed_form_exactly():
    """The Gramian of the scaled nilpotent system is S W S bit for bit: no second evaluation is needed."""
    from ionocraft.analysis.gramian import _nilpotent_gramian, _scaled_gramian

    a, b = _hover_stack()
    w_s, s = _scaled_gramian(a, b, 1.0, True)
    assert not np.all(s == 1.0)
    a_s = s[:, :, None] * a / s[:, None, :]
    b_s = s[:, :, None] * b
    again = _nilpotent_gramian(a_s, b_s, 1.0, 4)       # computed in the scaled coordinates, as the passes did
    assert np.array_equal(w_s, again)


def test_largest_eigenvalue_certified_or_from_eigvalsh():
    from ionocraft.analysis.gramian import _largest_eigenvalue

    rng = np.random.default_rng(8)
    mats = []
    for kind in range(6):
        for _ in range(20):
            q, _ = np.linalg.qr(rng.normal(size=(7, 7)))
            ev = 10.0 ** rng.uniform(-8, 0, 7)
            if kind == 1:                     # a double largest eigenvalue
                ev[:2] = ev.max() * 2
            if kind == 2:                     # a largest eigenvalue 1e-9 apart from the next (power method too slow)
                ev[0], ev[1] = 3.0, 3.0 * (1 - 1e-9)
            if kind == 3:                     # rank one
                ev[1:] = 0.0
            m = (q * ev) @ q.T
            if kind == 4:                     # badly scaled, as S W^-1 S is
                d = 10.0 ** rng.uniform(-6, 0, 7)
                m = d[:, None] * m * d[None, :]
            if kind == 5:
                m = np.zeros((7, 7))
            mats.append((m + m.T) / 2)
    y = np.stack(mats)
    got = _largest_eigenvalue(y)
    want = np.linalg.eigvalsh(y)[:, -1]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)


def test_each_system_is_decided_alone_in_a_mixed_batch():
    """Hover systems (one singular), a stable general system: the batch gives what each gives alone."""
    a_h, b_h = _hover_stack(8)
    a_g, b_g = stable_system()
    a_g = np.pad(a_g, ((0, 7), (0, 7))) - np.diag(np.r_[np.zeros(5), np.arange(1.0, 8.0)])
    b_g = np.pad(b_g, ((0, 7), (0, 2)))
    b_g[5:, :] = np.random.default_rng(1).normal(size=(7, 4))
    a = np.concatenate([a_h, a_g[None]])
    b = np.concatenate([b_h, b_g[None]])
    batch = gramian(a, b, 1.0)
    assert bool(batch.singular[3]) and not bool(batch.singular[-1])
    for j in range(a.shape[0]):
        one = gramian(a[j], b[j], 1.0)
        assert np.array_equal(batch.matrix[j], one.matrix)
        for name in ("min_eigenvalue", "trace", "log_det", "singular", "max_eigenvalue"):
            assert np.array_equal(getattr(batch, name)[j], getattr(one, name)), name


def test_repeated_systems_are_computed_once_and_equal():
    import ionocraft.analysis.gramian as module

    a, b = _hover_stack(10)
    pick = np.array([0, 1, 0, 2, 1, 1, 9, 0])
    seen = []
    original = module._scaled_gramian

    def counting(a_, b_, horizon, scale):
        seen.append(a_.shape[0])
        return original(a_, b_, horizon, scale)

    module._scaled_gramian = counting
    try:
        res = gramian(a[pick], b[pick], 1.0)
    finally:
        module._scaled_gramian = original
    assert seen == [4]
    ref = gramian(a, b, 1.0)
    for name in ("matrix", "min_eigenvalue", "trace", "log_det", "singular", "state_scale"):
        assert np.array_equal(getattr(res, name), getattr(ref, name)[pick]), name


def test_measures_match_the_eigenvalue_route():
    """min eigenvalue = 1 / lambda_max(S W_s^-1 S) and log det: the fast path against eigvalsh and inv."""
    a, b = _hover_stack(30, seed=4)
    res = gramian(a, b, 1.0)
    s = res.state_scale
    w_s = res.matrix * s[:, :, None] * s[:, None, :]
    ev_s = np.linalg.eigvalsh(w_s)
    regular = ~res.singular
    assert regular.sum() == a.shape[0] - 1
    inv = np.linalg.inv(w_s[regular]) * s[regular][:, :, None] * s[regular][:, None, :]
    lam = np.linalg.eigvalsh((inv + np.swapaxes(inv, 1, 2)) / 2)[:, -1]
    np.testing.assert_allclose(res.min_eigenvalue[regular], 1 / lam, rtol=1e-11)
    logdet = np.sum(np.log(ev_s[regular]), axis=1) - 2 * np.sum(np.log(s[regular]), axis=1)
    np.testing.assert_allclose(res.log_det[regular], logdet, rtol=1e-12)
    np.testing.assert_allclose(res.max_eigenvalue, np.linalg.eigvalsh(res.matrix)[:, -1], rtol=1e-14)
