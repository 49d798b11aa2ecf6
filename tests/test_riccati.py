"""Batched LQR (ionocraft.control.riccati): gains against SciPy and python-control, residuals, failures, shapes."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.control.lqr import DEFAULT_EXCURSIONS, _bryson_input_weights, default_weights
from ionocraft.control.riccati import batch_lqr_gain
from ionocraft.errors import ParameterError
from ionocraft.model.states import STATE_NAMES

RTOL = 1e-9          # the acceptance bound: max |K - K_ref| / max |K_ref| per design


def _rel_diff(k, k_ref):
    """Per design: max |K - K_ref| / max |K_ref|."""
    k, k_ref = np.asarray(k), np.asarray(k_ref)
    return np.abs(k - k_ref).max(axis=(-2, -1)) / np.abs(k_ref).max(axis=(-2, -1))


def _rel_residual(a, b, q, r, p):
    """Per design: |A^T P + P A - P B R^-1 B^T P + Q|_F / (2 |A^T P|_F + |P G P|_F + |Q|_F)."""
    g = b @ np.linalg.solve(r, np.swapaxes(b, -1, -2))
    pa = p @ a
    pgp = p @ g @ p
    res = pa + np.swapaxes(pa, -1, -2) - pgp + q
    norm = np.linalg.norm
    return norm(res, axis=(-2, -1)) / (2 * norm(pa, axis=(-2, -1)) + norm(pgp, axis=(-2, -1))
                                       + norm(np.broadcast_to(q, res.shape), axis=(-2, -1)))


def _scipy_gains(a, b, q, r):
    import scipy.linalg

    q = np.broadcast_to(q, a.shape)
    r = np.broadcast_to(r, (a.shape[0],) + (b.shape[2],) * 2)
    return np.stack([np.linalg.solve(r[i], b[i].T @ scipy.linalg.solve_continuous_are(a[i], b[i], q[i], r[i]))
                     for i in range(a.shape[0])])


def _refined_gain(a, b, q, r, p0, steps=3):
    """K from P refined by Newton steps with the residual in extended precision (long double)."""
    import scipy.linalg

    ld = np.longdouble
    a_l, b_l, q_l = a.astype(ld), b.astype(ld), q.astype(ld)
    r_inv = np.diag(1 / np.diag(r).astype(ld))                               # R is diagonal here
    g = b_l @ r_inv @ b_l.T
    p = p0.astype(ld)
    for _ in range(steps):
        res = a_l.T @ p + p @ a_l - p @ g @ p + q_l
        x = scipy.linalg.solve_continuous_lyapunov((a_l - g @ p).astype(float).T, -(0.5 * (res + res.T)).astype(float))
        p = p + 0.5 * (x + x.T).astype(ld)
    return (r_inv @ b_l.T @ p).astype(float)


def _sweep_designs(n_alpha=15, n_arm=12):
    """Hover linearizations and Bryson weights of paper-ehdav designs over the sweep's alpha x arm grid."""
    from ionocraft.model.linearization import batch_jacobians
    from ionocraft.model.trim import batch_hover_trim
    from ionocraft.model.vehicle import batch_vehicles, load_vehicle

    alpha, arm = np.meshgrid(np.linspace(0.1, 0.8, n_alpha), np.linspace(0.006, 0.015, n_arm))
    bv = batch_vehicles(load_vehicle("paper-ehdav"), {"alpha": alpha.ravel(), "arm": arm.ravel()})
    trim = batch_hover_trim(bv)
    assert trim.feasible.all()
    a, b = batch_jacobians(bv, trim.thrust)
    q = np.diag([1.0 / DEFAULT_EXCURSIONS[name] ** 2 for name in STATE_NAMES])
    r = _batch_r(bv, trim.thrust)
    return bv, trim, a, b, q, r


def _batch_r(bv, thrust):
    """default_weights' R for every design at once."""
    lo, hi = np.moveaxis(bv.thrust_limits, -1, 0)
    r_diag = _bryson_input_weights(thrust, lo, hi, bv.weight)
    return r_diag[:, :, None] * np.eye(thrust.shape[1])


class _Trim:
    """What default_weights reads of a trim."""

    def __init__(self, thrust):
        self.thrust = thrust


@pytest.fixture(scope="module")
def sweep():
    return _sweep_designs()


def test_double_integrator():
    a = np.array([[[0.0, 1.0], [0.0, 0.0]]])
    b = np.array([[[0.0], [1.0]]])
    k, p = batch_lqr_gain(a, b, np.eye(2), np.eye(1), return_P=True)
    s3 = np.sqrt(3.0)
    np.testing.assert_allclose(k, [[[1.0, s3]]], rtol=1e-14)
    np.testing.assert_allclose(p, [[[s3, 1.0], [1.0, s3]]], rtol=1e-14)


def test_scalar_closed_form():
    # a p + p a - p^2 b^2 / r + q = 0: p = r (a + sqrt(a^2 + b^2 q / r)) / b^2
    a, b, q, r = 2.0, 3.0, 5.0, 7.0
    k = batch_lqr_gain([[[a]]], [[[b]]], [[q]], [[r]])
    np.testing.assert_allclose(k, [[[(a + np.sqrt(a * a + b * b * q / r)) / b]]], rtol=1e-14)


def test_batch_weights_equal_default_weights(sweep):
    bv, trim, _, _, q, r = sweep
    for j in (0, 7, bv.n_designs // 2, bv.n_designs - 1):
        q_j, r_j = default_weights(bv.vehicle(j), _Trim(trim.thrust[j]))
        np.testing.assert_array_equal(q_j, q)
        np.testing.assert_allclose(r_j, r[j], rtol=1e-15)


def test_sweep_designs_match_scipy(sweep):
    """180 of the sweep's badly scaled linearizations: gains within 1e-9 of SciPy's, residual at rounding."""
    _, _, a, b, q, r = sweep
    k, p = batch_lqr_gain(a, b, q, r, return_P=True)
    assert k.shape == (a.shape[0], 4, 12) and p.shape == a.shape
    k_ref = _scipy_gains(a, b, q, r)
    assert _rel_diff(k, k_ref).max() < RTOL
    assert _rel_residual(a, b, q, r, p).max() < 1e-14
    np.testing.assert_array_equal(p, np.swapaxes(p, 1, 2))
    assert np.linalg.eigvals(a - b @ k).real.max() < 0


def test_sweep_designs_match_python_control(sweep):
    """control.lqr with SciPy's solver to 1e-9; its default (slycot's sb02md, where installed) is less accurate.

    On the sweep's designs slycot's gains are off by up to ~3e-9 from the exact ones (P refined with the
    Riccati residual in extended precision), SciPy's by ~2e-11, ours by ~1e-15: the comparison with the
    default is to 1e-8, and ours is checked to be the closer one.
    """
    import control
    import scipy.linalg

    _, _, a, b, q, r = sweep
    idx = np.linspace(0, a.shape[0] - 1, 12).astype(int)
    k = batch_lqr_gain(a[idx], b[idx], q, r[idx])
    for j, i in enumerate(idx):
        k_scipy = control.lqr(a[i], b[i], q, r[i], method="scipy")[0]
        k_default = control.lqr(a[i], b[i], q, r[i])[0]
        assert _rel_diff(k[j], k_scipy) < RTOL
        assert _rel_diff(k[j], k_default) < 1e-8
        k_exact = _refined_gain(a[i], b[i], q, r[i], scipy.linalg.solve_continuous_are(a[i], b[i], q, r[i]))
        assert _rel_diff(k[j], k_exact) < 1e-13
        assert _rel_diff(k[j], k_exact) <= max(_rel_diff(k_default, k_exact), 1e-13)


def _random_systems(seed, n, s, m):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((n, s, s))
    b = rng.standard_normal((n, s, m))
    qh = rng.standard_normal((n, s, s))
    rh = rng.standard_normal((n, m, m))
    q = qh @ np.swapaxes(qh, 1, 2) / s + 0.01 * np.eye(s)
    r = rh @ np.swapaxes(rh, 1, 2) / m + 0.1 * np.eye(m)
    return a, b, q, r


@pytest.mark.parametrize("s, m", [(4, 1), (5, 2), (8, 3), (12, 1), (12, 4), (12, 6), (12, 8), (9, 12)])
def test_random_systems_match_scipy(s, m):
    a, b, q, r = _random_systems(100 * s + m, 25, s, m)
    k, p = batch_lqr_gain(a, b, q, r, return_P=True)
    assert _rel_diff(k, _scipy_gains(a, b, q, r)).max() < RTOL
    assert _rel_residual(a, b, q, r, p).max() < 1e-9      # ill-conditioned one-input systems: SciPy's own level
    assert np.linalg.eigvals(a - b @ k).real.max() < 0


@pytest.mark.parametrize("preset", ["paper-ehdav", "paper-quadcopter", "examples/hexacopter.toml",
                                    "examples/hexacopter-du2015.toml"])
def test_presets_match_scipy(preset):
    from ionocraft.model.linearization import jacobians
    from ionocraft.model.trim import hover_trim
    from ionocraft.model.vehicle import load_vehicle

    v = load_vehicle(preset)
    trim = hover_trim(v)
    a, b = jacobians(v, trim.state, trim.thrust)
    q, r = default_weights(v, trim)
    k = batch_lqr_gain(a[None], b[None], q, r)
    assert _rel_diff(k, _scipy_gains(a[None], b[None], q, r)).max() < RTOL


@pytest.mark.parametrize("preset", ["berkeley-2018", "uw-2020"])
def test_flat_vehicles_fail(preset):
    """alpha = 0: yaw and yaw rate uncontrollable (poles at 0): no stabilizing solution."""
    from ionocraft.model.linearization import jacobians
    from ionocraft.model.trim import hover_trim
    from ionocraft.model.vehicle import load_vehicle

    v = load_vehicle(preset)
    trim = hover_trim(v)
    a, b = jacobians(v, trim.state, trim.thrust)
    q, r = default_weights(v, trim)
    with pytest.raises(ParameterError, match=r"for 1 of 1 designs \(indices 0\)"):
        batch_lqr_gain(a[None], b[None], q, r)
    assert np.isnan(batch_lqr_gain(a[None], b[None], q, r, on_failure="nan")).all()


def test_unstabilizable_unstable_mode_fails():
    a = np.diag([1.0, -1.0, 2.0])[None]                 # the mode at +1 is not reached by B
    b = np.array([[[0.0], [1.0], [1.0]]])
    with pytest.raises(ParameterError, match="unstabilizable") as info:
        batch_lqr_gain(a, b, np.eye(3), np.eye(1))
    assert "\n" not in str(info.value)
    k, p = batch_lqr_gain(a, b, np.eye(3), np.eye(1), on_failure="nan", return_P=True)
    assert np.isnan(k).all() and np.isnan(p).all()


def test_undetectable_mode_on_imaginary_axis_fails():
    # Q = 0 and a double integrator: the Hamiltonian has eigenvalues at 0, no stabilizing solution
    a = np.array([[[0.0, 1.0], [0.0, 0.0]]])
    b = np.array([[[0.0], [1.0]]])
    assert np.isnan(batch_lqr_gain(a, b, np.zeros((2, 2)), np.eye(1), on_failure="nan")).all()


def test_zero_weight_mirrors_unstable_poles():
    a = np.array([[[1.0, 1.0], [0.0, 2.0]], [[-1.0, 0.0], [0.0, -2.0]]])
    b = np.array([[[0.0], [1.0]]] * 2)
    k = batch_lqr_gain(a, b, np.zeros((2, 2)), np.eye(1))
    np.testing.assert_allclose(k[0], _scipy_gains(a[:1], b[:1], np.zeros((2, 2)), np.eye(1))[0], rtol=1e-12)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(a[0] - b[0] @ k[0]).real), [-2.0, -1.0], rtol=1e-12)
    assert np.abs(k[1]).max() < 1e-13                    # stable and no state weight: no feedback


def test_semidefinite_state_weight(sweep):
    """Q weighting only x, y, z and yaw (rank 4, detectable through the integrator chains); a rank-1 Q."""
    _, _, a, b, q, r = sweep
    keep = np.array([STATE_NAMES.index(n) for n in ("x", "y", "z", "yaw")])
    q_psd = np.zeros_like(q)
    q_psd[keep, keep] = q[keep, keep]
    idx = np.arange(0, a.shape[0], 15)
    k = batch_lqr_gain(a[idx], b[idx], q_psd, r[idx])
    assert _rel_diff(k, _scipy_gains(a[idx], b[idx], q_psd, r[idx])).max() < RTOL
    rng = np.random.default_rng(1)
    a1, b1, c1 = rng.standard_normal((6, 6)), rng.standard_normal((6, 2)), rng.standard_normal((1, 6))
    k1 = batch_lqr_gain(a1[None], b1[None], c1.T @ c1, np.eye(2))
    assert _rel_diff(k1, _scipy_gains(a1[None], b1[None], c1.T @ c1, np.eye(2))).max() < RTOL


def test_failures_are_named_and_nan_keeps_the_others(sweep):
    _, _, a, b, q, r = sweep
    n = 6
    a, b, r = a[:n].copy(), b[:n].copy(), r[:n].copy()
    a[1, 0, 0] = np.nan                                  # non-finite
    r[3] = -r[3]                                         # R not positive definite
    b[4, 3:, :] = 0.0                                    # no input reaches z, attitude: unstabilizable
    with pytest.raises(ParameterError) as info:
        batch_lqr_gain(a, b, q, r)
    message = str(info.value)
    assert "3 of 6 designs (indices 1, 3, 4)" in message and "\n" not in message
    k, p = batch_lqr_gain(a, b, q, r, on_failure="nan", return_P=True)
    bad = np.isnan(k).any(axis=(1, 2))
    assert bad.tolist() == [False, True, False, True, True, False]
    assert np.isnan(p[bad]).all() and np.isfinite(p[~bad]).all()
    good = np.flatnonzero(~bad)
    np.testing.assert_array_equal(k[good], batch_lqr_gain(a[good], b[good], q, r[good]))


def test_shared_and_per_design_weights_agree(sweep):
    _, _, a, b, q, r = sweep
    a, b = a[:5], b[:5]
    shared = batch_lqr_gain(a, b, q, r[0])
    per_design = batch_lqr_gain(a, b, np.broadcast_to(q, a.shape), np.broadcast_to(r[0], (5, 4, 4)))
    np.testing.assert_array_equal(shared, per_design)
    assert shared.shape == (5, 4, 12)
    k0, p0 = batch_lqr_gain(a[:0], b[:0], q, r[0], return_P=True)
    assert k0.shape == (0, 4, 12) and p0.shape == (0, 12, 12)


def test_more_designs_than_a_block(sweep):
    """Designs are solved in blocks of 256: gains as one by one, a failure named by its index in the whole stack."""
    _, _, a, b, q, r = sweep
    a, b, r = np.concatenate([a, a]), np.concatenate([b, b]), np.concatenate([r, r])
    b[300, 3:] = 0.0                                     # unstabilizable, in the second block
    k = batch_lqr_gain(a, b, q, r, on_failure="nan")
    assert np.flatnonzero(np.isnan(k).any(axis=(1, 2))).tolist() == [300]
    for i in (0, 255, 256, a.shape[0] - 1):
        np.testing.assert_allclose(k[i], batch_lqr_gain(a[i:i + 1], b[i:i + 1], q, r[i])[0], rtol=1e-12, atol=0)
    with pytest.raises(ParameterError, match=r"1 of 360 designs \(indices 300\)"):
        batch_lqr_gain(a, b, q, r)


@pytest.mark.parametrize("args, fragment", [
    ((np.zeros((12, 12)), np.zeros((1, 12, 4)), np.eye(12), np.eye(4)), "A must have shape (n, s, s)"),
    ((np.zeros((2, 12, 11)), np.zeros((2, 12, 4)), np.eye(12), np.eye(4)), "A must have shape (n, s, s)"),
    ((np.zeros((2, 12, 12)), np.zeros((3, 12, 4)), np.eye(12), np.eye(4)), "B must have shape (n, s, m)"),
    ((np.zeros((2, 12, 12)), np.zeros((2, 12)), np.eye(12), np.eye(4)), "B must have shape (n, s, m)"),
    ((np.zeros((2, 12, 12)), np.zeros((2, 12, 4)), np.eye(11), np.eye(4)), "Q must have shape (12, 12) or (2, 12, 12)"),
    ((np.zeros((2, 12, 12)), np.zeros((2, 12, 4)), np.eye(12), np.eye(3)), "R must have shape (4, 4) or (2, 4, 4)"),
    ((np.zeros((2, 12, 12)), np.zeros((2, 12, 4)), np.eye(12), np.zeros((3, 4, 4))), "R must have shape"),
    ((np.zeros((2, 12, 12)), np.zeros((2, 12, 4)), np.triu(np.ones((12, 12))), np.eye(4)), "Q must be symmetric"),
    ((np.zeros((1, 2, 2)), np.zeros((1, 2, 1)), np.eye(2), [["a"]]), "R must be a real numeric array"),
    ((np.zeros((1, 2, 2), dtype=complex), np.zeros((1, 2, 1)), np.eye(2), np.eye(1)), "A must be a real"),
])
def test_bad_arguments_raise_one_clear_message(args, fragment):
    with pytest.raises(ParameterError) as info:
        batch_lqr_gain(*args)
    message = str(info.value)
    assert fragment in message and "\n" not in message, message


def test_unknown_failure_mode_refused():
    with pytest.raises(ParameterError, match="on_failure must be 'raise' or 'nan', got 'ignore'"):
        batch_lqr_gain(np.zeros((1, 1, 1)), np.ones((1, 1, 1)), np.eye(1), np.eye(1), on_failure="ignore")
