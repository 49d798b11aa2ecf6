"""Controllability: ranks of the paper, tiny tilts, PBH, decomposition, symbolic conditions."""

from __future__ import annotations

import control
import numpy as np
import pytest
import sympy

from ionocraft.analysis.linear_controllability import (controllability, kalman_decomposition, kalman_matrix, pbh_test,
                                       rank_conditions)
from ionocraft.model.linearization import jacobians, symbolic_linearization
from ionocraft.model.vehicle import load_vehicle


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
    from ionocraft.errors import ParameterError

    with pytest.raises(ParameterError, match="square"):
        controllability(np.zeros((2, 3)), np.zeros((2, 1)))
    with pytest.raises(ParameterError, match="rows"):
        controllability(np.zeros((2, 2)), np.zeros((3, 1)))
