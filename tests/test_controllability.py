"""Controllability: ranks of the paper, tiny tilts, PBH, decomposition, symbolic conditions, batched rank."""

from __future__ import annotations

import control
import numpy as np
import pytest
import sympy

from ionocraft.analysis.linear_controllability import (
    batch_controllability_rank,
    batch_state_scaling,
    controllability,
    kalman_decomposition,
    kalman_matrix,
    pbh_test,
    rank_conditions,
)
from ionocraft.errors import ParameterError
from ionocraft.model.linearization import batch_jacobians, jacobians, symbolic_linearization
from ionocraft.model.trim import batch_hover_trim
from ionocraft.model.vehicle import batch_vehicles, load_vehicle


def hover_ab(preset, **overrides):
    return jacobians(load_vehicle(preset, overrides))


def test_kalman_matrix_equals_python_control():
    a, b = hover_ab("paper-ehdav")
    np.testing.assert_allclose(kalman_matrix(a, b), control.ctrb(a, b))


@pytest.mark.parametrize("preset, name, value, rank", [
    ("paper-quadcopter", "C", 3.39e-3, 12),
    ("paper-quadcopter", "C", 0.0, 10),
    ("paper-ehdav", "alpha", 0.3, 12),
    ("paper-ehdav", "alpha", -0.3, 12),
    ("paper-ehdav", "alpha", 0.0, 10),
])
def test_paper_ranks(preset, name, value, rank):
    result = controllability(*hover_ab(preset, **{name: value}))
    assert result.rank == rank
    assert result.n_states == 12
    if rank == 10:
        assert result.uncontrollable_states == ["yaw", "yaw_dot"]
        assert not result.controllable
    else:
        assert result.uncontrollable_states == []


@pytest.mark.parametrize("alpha", [1e-6, -1e-6, 1e-9, 1e-12])
def test_tiny_tilt_still_rank_12(alpha):
    a, b = hover_ab("paper-ehdav", alpha=alpha)
    res = controllability(a, b)
    assert res.rank == 12 and res.kalman_rank == 12
    assert res.smallest_kept > 1e6 * res.rtol       # a wide margin above the tolerance


def test_tiny_coupling_still_rank_12():
    assert controllability(*hover_ab("paper-quadcopter", C=1e-7)).rank == 12


def test_uncontrollable_directions_are_yaw():
    res = controllability(*hover_ab("paper-ehdav", alpha=0))
    assert sorted(tuple(d) for d in res.uncontrollable_directions) == [("yaw",), ("yaw_dot",)]
    assert res.controllable_basis.shape == (12, 10)
    assert res.tolerance > 0


def test_pbh_detects_the_uncontrollable_zero_mode():
    res = pbh_test(*hover_ab("paper-ehdav", alpha=0))
    assert len(res) == 1 and res[0].eigenvalue == 0 and res[0].multiplicity == 12
    assert not res[0].controllable and res[0].rank == 11
    res = pbh_test(*hover_ab("paper-ehdav", alpha=0.3))
    assert all(r.controllable for r in res)


def test_pbh_with_damping_has_distinct_eigenvalues():
    v = load_vehicle("paper-ehdav", {"alpha": 0.0})
    spec = dict(v.spec)
    spec["damping"] = {"x": 1e-5, "y": 1e-5, "z": 2e-5, "roll": 1e-9, "pitch": 1e-9, "yaw": 3e-9}
    from ionocraft.model.vehicle import vehicle_from_spec

    a, b = jacobians(vehicle_from_spec(spec, {"alpha": 0.0}))
    res = pbh_test(a, b)
    bad = [r for r in res if not r.controllable]
    # yaw (eigenvalue 0) and yaw rate (eigenvalue -B_yaw/J3) are the uncontrollable modes
    assert sorted(round(r.eigenvalue.real, 6) for r in bad) == sorted([0.0, round(-3e-9 / 1.1e-9, 6)])
    assert controllability(a, b).uncontrollable_states == ["yaw", "yaw_dot"]


def test_kalman_decomposition_blocks():
    a, b = hover_ab("paper-quadcopter", C=0)
    dec = kalman_decomposition(a, b)
    assert dec.rank == 10
    np.testing.assert_allclose(np.linalg.inv(dec.T) @ a @ dec.T, dec.A_bar, atol=1e-6 * np.abs(a).max())
    # raw (un-zeroed) lower blocks vanish
    raw_a = np.linalg.inv(dec.T) @ a @ dec.T
    raw_b = np.linalg.inv(dec.T) @ b
    assert np.abs(raw_a[10:, :10]).max() < 1e-9 and np.abs(raw_b[10:]).max() < 1e-9 * np.abs(b).max()
    assert controllability(dec.A_c, dec.B_c).controllable
    np.testing.assert_allclose(dec.uncontrollable_eigenvalues, 0, atol=1e-12)


@pytest.mark.parametrize("seed", range(60))
def test_rank_against_constructed_systems(seed):
    """Independent route: build (A, B) with a known uncontrollable part, hide it by an
    orthogonal change of coordinates, then give the states units spanning 8 decades."""
    rng = np.random.default_rng(seed)
    n, m = 6 + seed % 7, 1 + seed % 3
    r = int(rng.integers(1, n))
    a = np.block([[rng.normal(size=(r, r)), rng.normal(size=(r, n - r))],
                  [np.zeros((n - r, r)), rng.normal(size=(n - r, n - r))]])
    b = np.vstack([rng.normal(size=(r, m)), np.zeros((n - r, m))])
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    units = 10.0 ** rng.uniform(-4, 4, size=n)
    a_hidden = (q.T @ a @ q) * units[:, None] / units[None, :]
    b_hidden = (q.T @ b) * units[:, None]
    res = controllability(a_hidden, b_hidden, pbh=False)
    assert res.rank == r
    assert res.controllable_basis.shape == (n, r)
    # the uncontrollable covectors annihilate B and span an A^T-invariant subspace,
    # i.e. they are the left null space of W_c
    if res.uncontrollable_directions:
        v = np.array([[d.get(f"x{i + 1}", 0.0) for i in range(n)] for d in res.uncontrollable_directions]).T
        assert np.abs(v.T @ b_hidden).max() <= 1e-8 * (np.abs(v.T) @ np.abs(b_hidden)).max()
        image = a_hidden.T @ v
        coeff, *_ = np.linalg.lstsq(v, image, rcond=None)
        assert np.abs(image - v @ coeff).max() <= 1e-8 * (np.abs(a_hidden.T) @ np.abs(v)).max()


def test_paper_vehicles_staircase_and_kalman_svd_agree():
    for preset, name, values in (("paper-ehdav", "alpha", (0, 1e-9, 0.1, 0.5, 1.0)),
                                 ("paper-quadcopter", "C", (0, 1e-9, 1e-3))):
        for value in values:
            res = controllability(*hover_ab(preset, **{name: value}))
            assert res.rank == res.kalman_rank


@pytest.mark.parametrize("preset, symbol", [("paper-quadcopter", "C"), ("paper-ehdav", "alpha")])
def test_symbolic_rank_conditions_derived(preset, symbol):
    lin = symbolic_linearization(load_vehicle(preset), damping="zero")
    cond = rank_conditions(lin.A, lin.B, lin.assumptions, lin.symbols)
    assert cond.generic_rank_full
    sym = lin.symbols[symbol]
    assert cond.conditions == [sympy.Eq(sym, 0)]
    assert cond.describe() == f"rank drops iff {symbol} = 0"
    # the factors that were discarded are the ones the assumptions make nonzero (g, l, cos(alpha))
    assert all(f.free_symbols for f in cond.discarded)


def test_symbolic_condition_for_uncontrollable_everywhere():
    a = sympy.Matrix([[0, 1], [0, 0]])
    b = sympy.Matrix([[1], [0]])
    assert not rank_conditions(a, b).generic_rank_full


def test_bad_shapes():
    with pytest.raises(ParameterError, match="square"):
        controllability(np.zeros((2, 3)), np.zeros((2, 1)))
    with pytest.raises(ParameterError, match="rows"):
        controllability(np.zeros((2, 2)), np.zeros((3, 1)))


# ----------------------------------------------------------------------------- exact references

def _exact_hover_matrices(preset, overrides):
    """The paper's hover A and B in exact rational arithmetic (SymPy) at a vehicle's parameter values.

    sin(alpha) and cos(alpha) become the rationals of their float values, so the
    matrices are rational and their Kalman rank is exact.
    """
    v = load_vehicle(preset, overrides)
    lin = symbolic_linearization(v, damping="zero")
    values = {s: sympy.Rational(v.parameters[name].value) for name, s in lin.symbols.items() if name != "alpha"}
    if "alpha" in lin.symbols:
        alpha, value = lin.symbols["alpha"], v.parameters["alpha"].value
        values[sympy.sin(alpha)] = sympy.Rational(np.sin(value))
        values[sympy.cos(alpha)] = sympy.Rational(np.cos(value))
    a, b = lin.A.subs(values), lin.B.subs(values)
    assert not (a.free_symbols | b.free_symbols)
    return v, a, b


@pytest.mark.parametrize("preset, overrides", [
    ("paper-ehdav", {"alpha": 0.0}), ("paper-ehdav", {"alpha": 0.3}), ("paper-ehdav", {"alpha": -1.2}),
    ("paper-ehdav", {"alpha": 1e-6}), ("paper-quadcopter", {"C": 0.0}), ("paper-quadcopter", {}),
    ("paper-quadcopter", {"C": 1e-7}),
])
def test_rank_equals_sympy_exact_rank(preset, overrides):
    v, a_exact, b_exact = _exact_hover_matrices(preset, overrides)
    kalman = b_exact
    block = b_exact
    for _ in range(11):
        block = a_exact * block
        kalman = kalman.row_join(block)
    want = kalman.rank()
    assert want == (10 if overrides.get("alpha", overrides.get("C", 1)) == 0 else 12)
    a, b = jacobians(v)
    res = controllability(a, b)
    assert res.rank == want and res.kalman_rank == want
    assert batch_controllability_rank(a[None], b[None]).tolist() == [want]
    assert kalman_decomposition(a, b).rank == want
    # PBH: an uncontrollable mode exists iff the rank is short
    assert all(p.controllable for p in res.pbh) == (want == 12)


def _family_designs(name, n, rng):
    """Random designs of a family; the parameter that couples yaw (alpha, C, kappa) is exactly 0 in some."""
    if name == "paper-ehdav":
        vals = {"alpha": rng.uniform(-1.2, 1.2, n), "arm": rng.uniform(0.002, 0.03, n),
                "mass": rng.uniform(20e-6, 150e-6, n), "max_thrust": rng.uniform(0.1e-3, 1e-3, n),
                "J3": rng.uniform(0.5e-9, 1.12e-9, n)}
        vals["alpha"][:12] = 0.0
        vals["alpha"][12:18] = [1e-6, -1e-6, 1e-8, 1e-3, -1e-3, 1e-5]
        return vals, "alpha"
    if name == "paper-quadcopter":
        vals = {"C": rng.uniform(-0.01, 0.01, n), "arm": rng.uniform(0.01, 0.1, n),
                "mass": rng.uniform(0.01, 0.08, n), "max_thrust": rng.uniform(0.02, 0.2, n)}
        vals["C"][:10] = 0.0
        vals["C"][10:13] = [1e-7, -1e-7, 1e-5]
        return vals, "C"
    vals = {"arm": rng.uniform(0.1, 0.5, n), "kappa": rng.uniform(-0.03, 0.03, n),
            "max_thrust": rng.uniform(1.5, 8.0, n)}
    vals["kappa"][:6] = 0.0
    return vals, "kappa"


@pytest.mark.parametrize("name, n", [("paper-ehdav", 160), ("paper-quadcopter", 120), ("hexacopter", 50)])
@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_batch_rank_of_design_families_follows_the_paper(name, n, model, hexacopter_path):
    """The paper's result, for every design of a sweep: rank 12, and 10 exactly when the
    yaw coupling (thruster tilt, rotor torque) is 0; the PBH test agrees design by design."""
    vals, coupling = _family_designs(name, n, np.random.default_rng(2))
    v = load_vehicle(hexacopter_path if name == "hexacopter" else name)
    bv = batch_vehicles(v, vals)
    trim = batch_hover_trim(bv)
    ok = np.flatnonzero(trim.feasible)
    a, b = batch_jacobians(bv.subset(ok), trim.thrust[ok], model=model)
    rank = batch_controllability_rank(a, b)
    want = np.where(vals[coupling][ok] == 0, 10, 12)
    assert np.array_equal(rank, want)
    assert {10, 12} <= set(rank.tolist())
    for j in range(0, ok.size, 7):
        pbh = pbh_test(a[j], b[j])
        assert all(p.controllable for p in pbh) == (want[j] == 12)
        assert controllability(a[j], b[j], pbh=False).rank == rank[j]      # a stack of one, same answer


def _constructed(rng, n, m, rank, decades):
    """(A, B) whose controllable subspace has dimension `rank`, hidden by a change of coordinates."""
    a_bar = rng.normal(size=(n, n))
    a_bar[rank:, :rank] = 0.0
    b_bar = np.zeros((n, m))
    b_bar[:rank] = rng.normal(size=(rank, m))
    t = 10.0 ** rng.uniform(-decades, decades, n)[:, None] * rng.normal(size=(n, n))
    return t @ a_bar @ np.linalg.inv(t), t @ b_bar


def test_batch_rank_of_constructed_systems():
    rng = np.random.default_rng(3)
    for m in (1, 2, 3):
        want = rng.integers(0, 13, 60)
        systems = [_constructed(rng, 12, m, int(r), 4) for r in want]
        got = batch_controllability_rank(np.stack([s[0] for s in systems]), np.stack([s[1] for s in systems]))
        assert np.mean(got == want) >= 0.97, m          # units over 8 decades: a rare one is numerically full
        assert len(set(want.tolist())) > 5


def test_batch_rank_equals_python_control_on_well_conditioned_systems():
    """python-control's Kalman matrix and numpy's rank (with a tolerance above the rounding of A^k B)."""
    rng = np.random.default_rng(4)
    a_all, b_all, want = [], [], []
    for _ in range(200):
        r = int(rng.integers(0, 7))
        q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        a_bar = rng.normal(size=(6, 6))
        a_bar[r:, :r] = 0.0
        b_bar = np.zeros((6, 2))
        b_bar[:r] = rng.normal(size=(r, 2))
        a, b = q @ a_bar @ q.T, q @ b_bar
        kalman = control.ctrb(a, b)
        sv = np.linalg.svd(kalman, compute_uv=False)
        reference = np.linalg.matrix_rank(kalman, tol=1e-9 * sv[0]) if sv[0] > 0 else 0
        assert reference == r
        a_all.append(a)
        b_all.append(b)
        want.append(reference)
    assert batch_controllability_rank(np.stack(a_all), np.stack(b_all)).tolist() == want


def test_batch_rank_nilpotent_shortcut_agrees_with_pbh():
    """Nilpotent A (the undamped hover): PBH at the one eigenvalue 0 is the whole test."""
    rng = np.random.default_rng(5)
    a = np.triu(rng.normal(size=(40, 8, 8)), 1) * 10.0 ** rng.uniform(-3, 3, (40, 1, 8))
    b = rng.normal(size=(40, 8, 1))
    b[::2, -1] = 0.0       # the last row of a strictly upper triangular A is 0: cut that state off B too
    rank = batch_controllability_rank(a, b)
    for j in range(40):
        pbh = np.hstack([a[j], b[j]])
        top = np.abs(pbh).max(axis=1, keepdims=True)
        full = np.linalg.matrix_rank(pbh / np.where(top > 0, top, 1.0), tol=1e-9) == 8
        assert (rank[j] == 8) == full == (j % 2 == 1)
        assert all(p.controllable for p in pbh_test(a[j], b[j])) == full


def test_batch_state_scaling_equilibrates_the_kalman_blocks():
    a, b = jacobians(load_vehicle("paper-ehdav", {"alpha": 0.3}))
    stack_a = np.stack([a, a * 4.0, a])
    stack_b = np.stack([b, b, b * 1e-3])
    rows, cols = batch_state_scaling(stack_a, stack_b)
    assert rows.shape == (3, 12) and cols.shape == (3, 4)
    assert np.array_equal(np.log2(rows), np.round(np.log2(rows)))      # powers of two: exact similarity
    assert np.array_equal(np.log2(cols), np.round(np.log2(cols)))
    for j in range(3):
        # each state's row of the scaled Kalman matrix (blocks normalized) is O(1); unscaled they span decades
        blocks, block = [], np.abs(rows[j][:, None] * stack_b[j] * cols[j][None, :])
        scaled_a = np.abs(rows[j][:, None] * stack_a[j] / rows[j][None, :])
        while block.any():           # the hover A is nilpotent: the blocks end
            blocks.append(block / block.max())
            block = scaled_a @ block
        row_max = np.hstack(blocks).max(axis=1)
        assert row_max.max() / row_max.min() < 16
        assert np.array_equal(controllability(stack_a[j], stack_b[j], pbh=False).state_scale, rows[j])
    raw = np.abs(b).max(axis=1)
    assert raw.max() / raw[raw > 0].min() > 1e3


def test_batch_rank_input_checks_and_nonfinite():
    a = np.zeros((2, 3, 3))
    b = np.ones((2, 3, 1))
    b[1, 0, 0] = np.nan
    assert batch_controllability_rank(a, b).tolist() == [1, -1]
    # a chain whose next block vanishes in every design, and a zero B
    chain = np.array([[[0.0, 1.0], [0.0, 0.0]]] * 2)
    inputs = np.array([[[1.0], [0.0]], [[0.0], [0.0]]])
    assert batch_controllability_rank(chain, inputs).tolist() == [1, 0]
    assert batch_controllability_rank(chain, np.zeros((2, 2, 0))).tolist() == [0, 0]
    with pytest.raises(ParameterError):
        batch_controllability_rank(np.zeros((2, 3, 4)), b)


# --------------------------------------------------------------------------- fast paths against the reference routes

def test_full_row_rank_certificate_agrees_with_the_svd():
    """The Cholesky certificate never claims full rank where the SVD rule does not, whatever the gap."""
    from ionocraft.analysis.linear_controllability import _full_row_rank

    rng = np.random.default_rng(11)
    mats = []
    for smallest in 10.0 ** np.arange(-18.0, 1.0):
        for _ in range(8):
            u, _ = np.linalg.qr(rng.normal(size=(12, 12)))
            v, _ = np.linalg.qr(rng.normal(size=(16, 16)))
            s = np.sort(10.0 ** rng.uniform(np.log10(smallest), 0, 12))[::-1]
            s[-1] = smallest
            mats.append((u * s) @ v[:12])
    m = np.stack(mats)
    norm = np.abs(m).sum(axis=1).max(axis=1)
    for rtol in (1000 * 12 * np.finfo(float).eps, 1e-9, 1e-3):
        tol = rtol * norm
        want = np.sum(np.linalg.svd(m, compute_uv=False) > tol[:, None], axis=1) == 12
        assert np.array_equal(_full_row_rank(m, tol, norm), want), rtol
        assert want.any() and not want.all()


def test_batch_cholesky_isolates_failures():
    from ionocraft.analysis.linear_controllability import batch_cholesky

    rng = np.random.default_rng(2)
    x = rng.normal(size=(37, 5, 7))
    m = x @ np.swapaxes(x, 1, 2)
    bad = [0, 5, 6, 36]
    m[bad, 2, 2] = -1.0
    factor, ok = batch_cholesky(m)
    assert np.flatnonzero(~ok).tolist() == bad
    np.testing.assert_array_equal(factor[ok], np.linalg.cholesky(m[ok]))
    assert np.all(factor[~ok] == 0)


def test_batch_rank_equals_matrix_rank_of_the_scaled_kalman_matrix():
    """Sweep designs (rank 12, or 10 at alpha = 0): numpy's rank of the scaled Kalman matrix, design by design."""
    from ionocraft.analysis.linear_controllability import _cleaned_kalman, _ruiz, default_rtol

    rng = np.random.default_rng(6)
    n = 60
    vals = {"alpha": rng.uniform(-0.6, 0.6, n), "arm": rng.uniform(0.005, 0.02, n), "mass": rng.uniform(40e-6, 80e-6, n)}
    vals["alpha"][::9] = 0.0
    bv = batch_vehicles(load_vehicle("paper-ehdav"), vals)
    trim = batch_hover_trim(bv)
    ok = np.flatnonzero(trim.feasible)
    a, b = batch_jacobians(bv.subset(ok), trim.thrust[ok])
    rank = batch_controllability_rank(a, b)
    rows, cols = batch_state_scaling(a, b)
    for j in range(ok.size):
        a_s = rows[j][:, None] * a[j] / rows[j][None, :]
        b_s = rows[j][:, None] * b[j] * cols[j][None, :]
        k = _cleaned_kalman(a_s, b_s)
        k = k * _ruiz(k)[1][None, :]
        sv = np.linalg.svd(k, compute_uv=False)
        assert rank[j] == np.linalg.matrix_rank(k, tol=default_rtol(12) * sv[0])
        assert rank[j] == (10 if vals["alpha"][ok[j]] == 0 else 12)


def test_batch_rank_of_repeated_systems_is_decided_once():
    import ionocraft.analysis.linear_controllability as module

    rng = np.random.default_rng(7)
    systems = [_constructed(rng, 8, 2, r, 2) for r in (8, 5, 3, 8)]
    a = np.stack([s[0] for s in systems])
    b = np.stack([s[1] for s in systems])
    pick = np.array([0, 1, 1, 2, 3, 0, 2, 2])
    seen = []
    original = module._nilpotent

    def counting(x):
        seen.append(x.shape[0])
        return original(x)

    module._nilpotent = counting
    try:
        got = batch_controllability_rank(a[pick], b[pick])
    finally:
        module._nilpotent = original
    assert seen == [4]
    assert np.array_equal(got, batch_controllability_rank(a, b)[pick])


def test_a_python_control_system_is_accepted_as_its_a_and_b():
    """controllability(sys) on a python-control StateSpace (it raised TypeError): the result of (sys.A, sys.B),
    named by the system's state labels; the other functions of (A, B) take it too."""
    a, b = hover_ab("paper-ehdav", alpha=0.0)
    sys = control.ss(a, b, np.eye(12), 0)
    got, want = controllability(sys), controllability(a, b)
    assert (got.rank, got.uncontrollable_states) == (want.rank, want.uncontrollable_states) == (10, ["yaw", "yaw_dot"])
    np.testing.assert_array_equal(got.singular_values, want.singular_values)
    assert controllability((a, b)).rank == 10
    np.testing.assert_array_equal(kalman_matrix(sys), kalman_matrix(a, b))
    assert kalman_decomposition(sys).rank == 10 and len(pbh_test(sys)) == len(pbh_test(a, b))
    named = control.ss([[0, 0], [0, -1]], [[1], [0]], [[1, 0]], 0, states=["p", "q"])
    assert controllability(named).uncontrollable_states == ["q"]
    assert controllability(named, state_names=["u", "v"]).uncontrollable_states == ["v"]
    with pytest.raises(ParameterError, match="one system with A and B"):
        controllability(np.eye(2))
