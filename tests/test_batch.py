"""Batched analysis cores (ionocraft.analysis.batch) against the single-design API, design by design."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.analysis.batch import (batch_controllability_rank, batch_hover_trim, batch_jacobians, batch_state_scaling,
                             batch_vehicles, evaluate_array)
from ionocraft.errors import HoverInfeasibleError, IonocraftError, ParameterError, VehicleFileError
from ionocraft.model.expressions import evaluate
from ionocraft.analysis.linear_controllability import _state_scaling, controllability
from ionocraft.model.linearization import jacobians
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle

# ----------------------------------------------------------------------------- expressions

EXPRESSIONS = ["2 * sin(alpha)", "arm * cos(alpha) ** 2", "-x / 3 + 1e-3", "atan2(x, arm)", "sqrt(x)",
               "log(x)", "1 / x", "abs(x) ** 0.5", "radians(degrees(alpha))", "exp(x * 800)",
               "asin(x)", "x ** (arm * 1e4)", "10 * deg + pi - e", "tan(alpha)", "acos(x / 2)"]


@pytest.mark.parametrize("text", EXPRESSIONS)
def test_evaluate_array_matches_scalar_evaluator(text):
    rng = np.random.default_rng(0)
    names = {"alpha": rng.uniform(-1.5, 1.5, 60), "arm": rng.uniform(0.001, 0.02, 60),
             "x": np.r_[rng.uniform(-2, 2, 57), 0.0, -1.0, 1.0]}
    got = evaluate_array(text, names)
    for i in range(60):
        point = {k: float(v[i]) for k, v in names.items()}
        try:
            want = evaluate(text, point)
        except ParameterError:
            assert np.isnan(got[i]), (text, point, got[i])    # the scalar route refuses: NaN here
        else:
            assert got[i] == pytest.approx(want, rel=1e-13, abs=1e-300), (text, point)


@pytest.mark.parametrize("text, pattern", [
    ("__import__('os')", "unknown function '__import__'"), ("(1).__class__", "not plain arithmetic"), ("beta * 2", "unknown name 'beta'"),
    ("foo(alpha)", "unknown function 'foo'"), ("alpha.real", "not plain arithmetic"),
    ("[alpha]", "not plain arithmetic"), ("alpha +", "not a number"), ("x" * 1001, "too long"),
    ("sin(alpha, alpha)", "cannot evaluate"),
])
def test_evaluate_array_rejects_what_the_scalar_evaluator_rejects(text, pattern):
    names = {"alpha": np.array([0.1, 0.2])}
    with pytest.raises(ParameterError, match=pattern.replace("(", r"\(")):
        evaluate_array(text, names)
    with pytest.raises(ParameterError):
        evaluate(text, {"alpha": 0.1})


def test_evaluate_array_numbers_broadcast():
    assert evaluate_array(2.5, {}, size=3).tolist() == [2.5, 2.5, 2.5]
    assert evaluate_array("pi", {"a": np.zeros(2)}).tolist() == [np.pi, np.pi]


# ----------------------------------------------------------------------------- designs

def _designs(name, n, seed):
    """Random designs of a vehicle family, including edge cases, as {parameter: array}."""
    rng = np.random.default_rng(seed)
    if name == "paper-ehdav":
        vals = {"alpha": rng.uniform(-1.2, 1.2, n), "arm": rng.uniform(0.002, 0.03, n),
                "mass": rng.uniform(20e-6, 150e-6, n), "max_thrust": rng.uniform(0.1e-3, 1e-3, n),
                "J3": rng.uniform(0.5e-9, 1.12e-9, n)}     # at most J1 + J2: a rigid body's inertia
        vals["alpha"][:12] = 0.0
        vals["alpha"][12:18] = [1e-6, -1e-6, 1e-8, 1e-3, -1e-3, 1e-5]
    elif name == "paper-quadcopter":
        vals = {"C": rng.uniform(-0.01, 0.01, n), "arm": rng.uniform(0.01, 0.1, n),
                "mass": rng.uniform(0.01, 0.08, n), "max_thrust": rng.uniform(0.02, 0.2, n)}
        vals["C"][:10] = 0.0
        vals["C"][10:14] = [1e-6, -1e-6, 1e-9, 1e-4]
    else:   # the hexacopter example: six rotors, redundant allocation (non-unique trim)
        vals = {"arm": rng.uniform(0.1, 0.5, n), "kappa": rng.uniform(-0.03, 0.03, n),
                "max_thrust": rng.uniform(1.5, 8.0, n)}
        vals["kappa"][:6] = 0.0
    return vals


FAMILIES = [("paper-ehdav", 160), ("paper-quadcopter", 120), ("hexacopter", 50)]


def _load(name, hexacopter_path):
    return load_vehicle(hexacopter_path if name == "hexacopter" else name)


@pytest.mark.parametrize("name, n", FAMILIES)
def test_batch_vehicles_and_trim_match_single_design_api(name, n, hexacopter_path):
    vals = _designs(name, n, seed=1)
    v = _load(name, hexacopter_path)
    bv = batch_vehicles(v, vals)
    trim = batch_hover_trim(bv)
    alloc = bv.allocation_matrix()
    n_infeasible = 0
    for i in range(n):
        w = v.with_parameters({k: float(x[i]) for k, x in vals.items()})
        assert bv.valid[i]
        assert bv.mass[i] == pytest.approx(w.mass, rel=1e-15)
        assert np.allclose(bv.inertia[i], w.inertia, rtol=1e-15, atol=0)
        assert np.allclose(alloc[i], w.allocation_matrix(), rtol=1e-13, atol=1e-16 * np.abs(alloc[i]).max())
        assert np.array_equal(bv.thrust_limits[i], w.thrust_limits)
        try:
            h = hover_trim(w)
        except HoverInfeasibleError as exc:
            n_infeasible += 1
            assert not trim.feasible[i]
            assert trim.errors[i] == str(exc)
            continue
        assert trim.feasible[i], trim.errors[i]
        assert trim.unique[i] == h.unique
        assert np.allclose(trim.thrust[i], h.thrust, rtol=1e-9, atol=1e-12 * w.weight)
        assert trim.margin[i] == pytest.approx(h.margin.min(), rel=1e-6, abs=1e-9 * w.weight)
    assert 0 < n_infeasible < n          # both branches exercised


def test_batch_vehicles_invalid_designs_carry_the_single_api_message():
    v = load_vehicle("paper-ehdav")
    vals = {"mass": np.array([67e-6, -1.0, 67e-6, 67e-6]), "J1": np.array([6e-10, 6e-10, 0.0, 6e-10]),
            "alpha": np.array([0.3, 0.3, 0.3, 2.0])}
    bv = batch_vehicles(v, vals)
    assert bv.valid.tolist() == [True, False, False, False]
    for i in (1, 2, 3):
        with pytest.raises(IonocraftError) as info:
            v.with_parameters({k: float(x[i]) for k, x in vals.items()})
        assert bv.errors[i] == str(info.value)
    assert "out of range" in bv.errors[1] and np.isfinite(bv.allocation_matrix()).all()
    trim = batch_hover_trim(bv)
    assert trim.feasible.tolist() == [True, False, False, False] and trim.errors[3] == bv.errors[3]


def test_batch_vehicles_checks_the_file_like_vehicle_from_spec(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text('mass = "m"\ninertia = [1, 1, 1]\n[parameters]\nm = 1.0\nd = 1.0\n'
                    '[[thruster]]\nposition = [0, 0, 0]\ndirection = [0, 0, "d"]\nmax_thrust = "20 - m"\n')
    v = load_vehicle(path)
    bv = batch_vehicles(v, {"d": np.array([1.0, 0.0, 1.0]), "m": np.array([1.0, 1.0, 30.0])})
    assert bv.valid.tolist() == [True, False, False]
    assert "zero length" in bv.errors[1] and "below min_thrust" in bv.errors[2]
    with pytest.raises(ParameterError, match="unknown parameter 'q'"):
        batch_vehicles(v, {"q": [1.0]})
    path.write_text('mass = 1\ninertia = [1, 1, 1]\n[[thruster]]\nposition = [0, 0, "zz"]\ndirection = [0, 0, 1]\n')
    with pytest.raises(VehicleFileError):
        load_vehicle(path)


def test_batch_vehicles_marks_impossible_inertia_with_the_single_api_message():
    v = load_vehicle("paper-ehdav")
    vals = {"J3": np.array([1.1e-9, 1.12e-9, 5e-9, 1.1e-9, 1.1e-9]),
            "J1": np.array([5.6e-10, 5.6e-10, 5.6e-10, 8e-10, 3e-9])}
    bv = batch_vehicles(v, vals)
    assert bv.valid.tolist() == [True, True, False, True, False]
    for i in (2, 4):
        with pytest.raises(IonocraftError) as info:
            v.with_parameters({k: float(x[i]) for k, x in vals.items()})
        assert bv.errors[i] == str(info.value)
    assert "J_z = 5e-09 kg m^2 is more than J_x + J_y" in bv.errors[2]
    assert "J_y = 3e-09 kg m^2 is more than J_x + J_z" in bv.errors[4]
    assert np.array_equal(bv.inertia[2], v.inertia)      # invalid designs carry the base numbers
    assert batch_hover_trim(bv).errors[2] == bv.errors[2]


def _derived_file(tmp_path):
    """Arm and inertia derived from other parameters (flat plate), max_thrust from a thrust-to-weight ratio."""
    path = tmp_path / "derived.toml"
    thrusters = "".join(
        f'[[thruster]]\nposition = ["{x}*arm", "{y}*arm", 0]\n'
        f'direction = ["{-y}*sin(alpha)", "{x}*sin(alpha)", "cos(alpha)"]\nmax_thrust = "max_thrust"\n'
        for x, y in ((1, 0), (0, 1), (-1, 0), (0, -1)))
    path.write_text(
        'mass = "mass"\ninertia = ["Jxy", "Jxy", "Jz"]\n'
        '[parameters]\n'
        'mass = { value = 67e-6, range = [0, "inf"] }\n'
        'half = { value = 0.005, range = [0, "inf"] }\n'
        'arm = { value = "2*half", range = [0, 0.05] }\n'
        'Jxy = "mass*arm**2/12"\n'
        'Jz = "2*Jxy"\n'
        'ratio = 3.0\n'
        'max_thrust = { value = "ratio*mass*9.81/4", range = [0, "inf"] }\n'
        'alpha = 0.3\n' + thrusters)
    return path


def test_batch_vehicles_derived_parameters_follow_the_swept_ones(tmp_path):
    v = load_vehicle(_derived_file(tmp_path))
    assert v.parameters["Jz"].expression == "2*Jxy" and "arm" not in v.defining_values
    rng = np.random.default_rng(5)
    n = 40
    sweep = {"half": rng.uniform(0.002, 0.03, n), "mass": rng.uniform(30e-6, 100e-6, n)}
    bv = batch_vehicles(v, sweep)
    assert bv.swept == {"half", "mass"}
    alloc = bv.allocation_matrix()
    n_bad = 0
    for i in range(n):
        design = {k: float(x[i]) for k, x in sweep.items()}
        try:
            w = v.with_parameters(design)
        except IonocraftError as exc:        # arm = 2*half above its range 0.05
            n_bad += 1
            assert not bv.valid[i] and bv.errors[i] == str(exc) and "parameter arm" in bv.errors[i]
            continue
        assert bv.valid[i], bv.errors[i]
        for name, p in w.parameters.items():
            assert bv.parameters[name][i] == pytest.approx(p.value, rel=1e-14), name
        assert bv.mass[i] == pytest.approx(w.mass, rel=1e-15)
        assert np.allclose(bv.inertia[i], w.inertia, rtol=1e-14, atol=0)
        assert np.allclose(alloc[i], w.allocation_matrix(), rtol=1e-13, atol=1e-16)
        assert np.allclose(bv.thrust_limits[i], w.thrust_limits, rtol=1e-14, atol=0)
        assert bv.inertia[i, 0] != v.inertia[0] and bv.max_thrust[i, 0] != v.thrusters[0].max_thrust
        one = bv.vehicle(i)        # the single design keeps its derived parameters derived
        assert one.parameters["arm"].expression == "2*half" and one.defining_values == w.defining_values
    assert 0 < n_bad < n
    # a swept derived parameter takes the swept values; those derived from it follow them
    jz = np.array([1.0e-9, 1.5e-9, 2.0e-9])
    bv = batch_vehicles(v, {"Jxy": np.full(3, 1e-9), "Jz": jz})
    assert bv.inertia.tolist() == [[1e-9, 1e-9, z] for z in jz] and bv.valid.all()
    bv = batch_vehicles(v, {"Jxy": np.array([1e-9, 2e-9, 0.4e-9])})
    assert np.allclose(bv.inertia[:, 2], [2e-9, 4e-9, 0.8e-9], rtol=1e-15)
    one = bv.vehicle(1)
    assert one.parameters["Jxy"].expression is None and one.defining_values["Jxy"] == 2e-9
    assert one.parameters["Jz"].expression == "2*Jxy"
    w = v.with_parameters(Jxy=2e-9)
    assert np.array_equal(one.inertia, w.inertia) and one.defining_values == w.defining_values


@pytest.mark.parametrize("name, n", FAMILIES)
@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_batch_jacobians_and_rank_match_single_design_api(name, n, model, hexacopter_path):
    vals = _designs(name, n, seed=2)
    v = _load(name, hexacopter_path)
    bv = batch_vehicles(v, vals)
    trim = batch_hover_trim(bv)
    ok = np.flatnonzero(trim.feasible)
    bv, thrust = bv.subset(ok), trim.thrust[ok]
    a, b = batch_jacobians(bv, thrust, model=model)
    ranks = {m: batch_controllability_rank(a, b, method=m) for m in ("svd", "jacobi")}
    rows, cols = batch_state_scaling(a, b)
    seen = set()
    for j, i in enumerate(ok):
        w = v.with_parameters({k: float(x[i]) for k, x in vals.items()})
        a1, b1 = jacobians(w, model=model)
        # entries that vanish at hover are rounding noise of the trim's torque (1e-21 N m over
        # J ~ 1e-9 kg m^2 in rigid_body): compare them to the matrix scale
        assert np.allclose(a[j], a1, rtol=1e-12, atol=1e-9 * np.abs(a1).max())
        assert np.allclose(b[j], b1, rtol=1e-12, atol=1e-12 * np.abs(b1).max())
        # the scaling is an exact replica (on the same matrices: rounding noise of the trim can differ)
        r1, c1 = _state_scaling(a[j], b[j])
        assert np.array_equal(rows[j], r1) and np.array_equal(cols[j], c1)
        want = controllability(a1, b1, pbh=False).rank
        assert ranks["svd"][j] == want, (name, {k: x[i] for k, x in vals.items()})
        assert ranks["jacobi"][j] == want
        seen.add(want)
    if name != "hexacopter":
        assert {10, 12} <= seen        # the paper's rank drop at alpha = 0 / C = 0 is in the batch


def _random_system(rng, n, m, rank):
    """A random (A, B) with a controllable subspace of dimension `rank`, states spanning decades."""
    t = rng.normal(size=(n, n))
    a_bar = rng.normal(size=(n, n))
    a_bar[rank:, :rank] = 0.0
    b_bar = np.zeros((n, m))
    b_bar[:rank] = rng.normal(size=(rank, m))
    scale = 10.0 ** rng.uniform(-4, 4, n)
    t = scale[:, None] * t
    t_inv = np.linalg.inv(t)
    return t @ a_bar @ t_inv, t @ b_bar


def test_batch_rank_matches_on_random_systems():
    rng = np.random.default_rng(3)
    systems = [_random_system(rng, 12, int(rng.integers(1, 4)), int(rng.integers(1, 13))) for _ in range(150)]
    a = np.stack([s[0] for s in systems if s[1].shape[1] == 2])
    b = np.stack([s[1] for s in systems if s[1].shape[1] == 2])
    want = np.array([controllability(x, y, pbh=False).rank for x, y in zip(a, b)])
    assert len(set(want.tolist())) > 5
    assert np.array_equal(batch_controllability_rank(a, b), want)
    assert np.array_equal(batch_controllability_rank(a, b, method="jacobi"), want)


def test_batch_rank_input_checks_and_nonfinite():
    a = np.zeros((2, 3, 3))
    b = np.ones((2, 3, 1))
    b[1, 0, 0] = np.nan
    assert batch_controllability_rank(a, b).tolist() == [1, -1]
    # a chain whose next block vanishes in every design, and a zero B
    chain = np.array([[[0.0, 1.0], [0.0, 0.0]]] * 2)
    inputs = np.array([[[1.0], [0.0]], [[0.0], [0.0]]])
    for method in ("svd", "jacobi"):
        assert batch_controllability_rank(chain, inputs, method=method).tolist() == [1, 0]
    with pytest.raises(ParameterError):
        batch_controllability_rank(np.zeros((2, 3, 4)), b)
    with pytest.raises(ParameterError, match="method"):
        batch_controllability_rank(a, b, method="qr")
