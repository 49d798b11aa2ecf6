"""ACAI, positive controllability (Brammer), efficiencies and failures.

ACAI is checked against closed forms (the quadcopter's and the EHDAV's
attainable sets are parallelotopes with orthogonal rows) and against an
independent implementation of Du et al.'s own hyperplane formula; Brammer's
test against hand-solvable systems (including a 2-D eigenspace where only a
combination of basis vectors violates the condition) and against ACAI > 0 on
the presets and every single and double failure.
"""

from __future__ import annotations

from dataclasses import replace
from itertools import combinations

import numpy as np
import pytest
from scipy.linalg import null_space

from ionocraft.analysis.authority import (
    RTOL,
    acai,
    acai_from_allocation,
    apply_efficiency,
    authority,
    failure_analysis,
    parse_efficiency,
    positive_controllability,
    real_eigenspaces,
    reference_length,
    yaw_torque_authority,
)
from ionocraft.errors import ParameterError
from ionocraft.model.linearization import jacobians
from ionocraft.model.vehicle import load_vehicle

DU = "examples/hexacopter-du2015.toml"
PPNNPN = {"s2": 1, "s3": -1}


def ppnnpn_realistic():
    """The realistic example hexacopter (1.5 kg, 6 N rotors, k = 0.016 m) with PPNNPN spins."""
    v = load_vehicle("examples/hexacopter.toml")
    k = v.parameters["kappa"].value
    spins = [1, 1, -1, -1, 1, -1]
    return v.with_thrusters([replace(t, reaction_torque=s * k) for t, s in zip(v.thrusters, spins)])


# ---------------------------------------------------------------------- ACAI, closed forms

def quad_acai(v):
    """X quadcopter: rows of [Fz, roll, pitch, yaw] are orthogonal (+-1 patterns times 1, l, l, C)."""
    mg, k = v.weight, v.parameters["max_thrust"].value
    l, c = v.parameters["arm"].value, v.parameters["C"].value
    return min(mg, 4 * k - mg) / np.sqrt(1 + 2 / l ** 2 + 1 / c ** 2)


def ehdav_acai(v, normalized=False):
    """EHDAV: min(mg, 4 K cos a - mg) / sqrt(1 + (4 + cot^2 a) / l^2) inside; 4 K cos a - mg outside."""
    mg, k = v.weight, v.parameters["max_thrust"].value
    l, a = v.parameters["arm"].value, v.parameters["alpha"].value
    lift = 4 * k * np.cos(a)
    if lift < mg:
        return lift - mg            # the nearest attainable wrench is the all-max vertex below the hover point
    w = 1.0 if normalized else 1 / l ** 2
    return min(mg, lift - mg) / np.sqrt(1 + (4 + 1 / np.tan(a) ** 2) * w)


@pytest.mark.parametrize("params", [{}, {"max_thrust": 0.1}, {"C": 1e-2, "arm": 0.1}])
def test_quadcopter_closed_form(params):
    v = load_vehicle("paper-quadcopter", params)
    res = acai(v)
    assert np.isclose(res.value, quad_acai(v), rtol=1e-12)
    assert res.positive and res.space == "SI" and res.units == ("N", "N m", "N m", "N m")


@pytest.mark.parametrize("alpha", [0.05, 0.3, 0.8, 1.0, 1.2])
@pytest.mark.parametrize("max_thrust", [0.3e-3, 0.5e-3, 0.75e-3])
def test_ehdav_closed_form(alpha, max_thrust):
    v = load_vehicle("paper-ehdav", {"alpha": alpha, "max_thrust": max_thrust})
    assert np.isclose(acai(v).value, ehdav_acai(v), rtol=1e-10, atol=1e-18)
    norm = acai(v, normalized=True)
    assert np.isclose(norm.value, ehdav_acai(v, normalized=True), rtol=1e-10, atol=1e-18)
    assert norm.reference_length == 0.01 and norm.units == ("N",) * 4


def test_acai_zero_at_no_tilt_and_positive_for_a_feasible_tilt():
    assert acai(load_vehicle("paper-ehdav", {"alpha": 0.0})).value == 0.0
    assert not acai(load_vehicle("paper-ehdav", {"alpha": 0.0})).positive
    tilted = acai(load_vehicle("paper-ehdav", {"alpha": 0.3}))
    assert tilted.value > 0 and tilted.positive
    # a tilt of 1e-6 rad is controllable, with an authority a million times smaller
    tiny = acai(load_vehicle("paper-ehdav", {"alpha": 1e-6}))
    assert tiny.positive and 0 < tiny.value < 1e-5 * tilted.value


def test_acai_falls_to_zero_where_hover_becomes_infeasible():
    v0 = load_vehicle("paper-ehdav")
    limit = np.arccos(v0.weight / (4 * v0.parameters["max_thrust"].value))     # 4 K cos(alpha) = m g
    at = acai(load_vehicle("paper-ehdav", {"alpha": limit}))
    assert abs(at.value) < 1e-12 and not at.positive
    before = acai(load_vehicle("paper-ehdav", {"alpha": limit - 0.02}))
    after = acai(load_vehicle("paper-ehdav", {"alpha": limit + 0.02}))
    assert before.value > 0 and after.value < 0
    res = authority(load_vehicle("paper-ehdav", {"alpha": limit + 0.02}), horizon=None)
    assert not res.hover_feasible and not res.positively_controllable and "cannot hover" in res.hover_message


def test_weights_and_batch():
    v = load_vehicle("paper-quadcopter")
    l = reference_length(v)
    assert np.isclose(l, 0.046, rtol=1e-4)
    w = acai(v, weights=[1, 1 / l, 1 / l, 1 / l])
    n = acai(v, normalized=True)
    assert w.space == "weighted" and np.isclose(w.value, n.value, rtol=1e-12)
    vs = [load_vehicle("paper-ehdav", {"alpha": a}) for a in (0.0, 0.2, 0.5, 1.3)]
    alloc = np.stack([x.allocation_matrix() for x in vs])
    lim = np.stack([x.thrust_limits for x in vs])
    val, margin = acai_from_allocation(alloc, lim[..., 0], lim[..., 1], [x.weight for x in vs])
    np.testing.assert_allclose(val, [acai(x).value for x in vs], rtol=1e-12, atol=1e-20)
    assert list(margin > RTOL) == [acai(x).positive for x in vs] == [False, True, True, False]
    val_n, _ = acai_from_allocation(alloc, lim[..., 0], lim[..., 1], [x.weight for x in vs], normalized=True,
                                    reference_length=[0.01] * 4)
    np.testing.assert_allclose(val_n, [acai(x, normalized=True).value for x in vs], rtol=1e-12, atol=1e-20)


# ---------------------------------------------------------------------- ACAI, Du et al.'s formula

def du_formula(bf, fmax, g):
    """Du et al.'s hyperplane formula (eqs. 13-16 of the paper, as in their public ACAI code).

    For each 3-subset S1 of rotors with rank-3 columns, xi spans null(B1^T) and
    d = 1/2 sign(xi^T B2) L (xi^T B2)^T - |xi^T (Bf fc - G)|, fc = fmax/2, L = diag(fmax of S2);
    ACAI = min d (for an interior hover point).
    """
    m = bf.shape[1]
    fc = fmax / 2
    d = []
    for s1 in combinations(range(m), 3):
        s2 = [j for j in range(m) if j not in s1]
        b1, b2 = bf[:, list(s1)], bf[:, s2]
        if np.linalg.matrix_rank(b1) < 3:
            continue
        xi = null_space(b1.T)[:, 0]
        xb = xi @ b2
        d.append(0.5 * np.sign(xb) @ np.diag(2 * fc[s2]) @ xb - abs(xi @ (bf @ fc - g)))
    return min(d)


@pytest.mark.parametrize("spins", [{}, PPNNPN])
@pytest.mark.parametrize("failed", [None, 0, 1, 3])
def test_du_formula_agrees_inside(spins, failed):
    v = load_vehicle(DU, spins)
    eff = np.ones(6)
    if failed is not None:
        eff[failed] = 0.0
    w = apply_efficiency(v, eff)
    ours = acai(w)
    bf = w.allocation_matrix()[[2, 3, 4, 5]]
    du = du_formula(bf, w.thrust_limits[:, 1], np.array([w.weight, 0, 0, 0]))
    assert np.isclose(ours.value, du, atol=1e-12)


def test_du_hexacopter_nominal_values():
    """Our values for Du et al.'s hexacopter (m 1.535 kg, d 0.275 m, K 6.125 N, k_mu 0.1, g 9.8).

    Regression numbers of this implementation, equal to Du's formula above.  The
    paper's table could not be retrieved to confirm them digit by digit (we
    recall 1.4861 for PNPNPN).
    """
    assert np.isclose(acai(load_vehicle(DU)).value, 1.4860525549, rtol=1e-9)
    assert np.isclose(acai(load_vehicle(DU, PPNNPN)).value, 1.1294719860, rtol=1e-9)


# ---------------------------------------------------------------------- failures

@pytest.mark.parametrize("make", [lambda: load_vehicle(DU), lambda: load_vehicle("examples/hexacopter.toml")],
                         ids=["du2015", "realistic"])
def test_standard_hexacopter_loses_controllability_after_any_single_failure(make):
    """PNPNPN: the rank test still says 12 of 12, but the ACAI drops to exactly 0."""
    cases = failure_analysis(make())
    assert [c.failed for c in cases] == [(i,) for i in range(1, 7)]
    for c in cases:
        assert c.hover_feasible and c.controllability_rank == 12
        assert c.acai == 0.0 and not c.positively_controllable


@pytest.mark.parametrize("make", [lambda: load_vehicle(DU, PPNNPN), ppnnpn_realistic], ids=["du2015", "realistic"])
def test_ppnnpn_hexacopter_survives_some_single_failures_and_not_others(make):
    cases = failure_analysis(make())
    verdict = {c.failed[0]: c.positively_controllable for c in cases}
    assert verdict == {1: True, 2: True, 3: True, 4: True, 5: False, 6: False}
    for c in cases:
        if c.failed[0] in (5, 6):
            assert c.acai < 0 and not c.hover_feasible      # cannot even balance the yaw torque
        else:
            assert c.acai > 0


def test_quadcopter_and_ehdav_survive_no_failure():
    for name in ("paper-quadcopter", "paper-ehdav"):
        cases = failure_analysis(load_vehicle(name), max_failures=2)
        assert len(cases) == 4 + 6
        assert not any(c.positively_controllable for c in cases)
        assert all(c.acai <= 0 for c in cases)


@pytest.mark.parametrize("make", [lambda: load_vehicle(DU, PPNNPN), ppnnpn_realistic], ids=["du2015", "realistic"])
def test_double_failures_of_the_hexacopters(make):
    """PPNNPN survives exactly three of the fifteen double failures, PNPNPN none."""
    cases = failure_analysis(make(), max_failures=2)
    assert len(cases) == 6 + 15
    survivors = [c.failed for c in cases if len(c.failed) == 2 and c.positively_controllable]
    assert survivors == [(1, 3), (1, 4), (2, 4)]
    standard = failure_analysis(load_vehicle(DU), max_failures=2)
    assert not any(c.positively_controllable for c in standard)


def test_half_efficiency():
    v = load_vehicle(DU)
    eff = parse_efficiency(["1=0.5"], 6)
    w = apply_efficiency(v, eff)
    assert w.thrusters[0].max_thrust == pytest.approx(6.125 / 2) and w.thrusters[0].min_thrust == 0.0
    res = authority(v, efficiency=eff, horizon=None)
    assert 0 < res.acai.value < acai(v).value and res.positively_controllable
    failed = apply_efficiency(v, [0, 1, 1, 1, 1, 1])
    assert failed.thrusters[0].max_thrust == 0.0
    # a degraded rotor with a minimum thrust keeps it (or drops to the new max)
    with_min = v.with_thrusters([replace(t, min_thrust=1.0) for t in v.thrusters])
    half = apply_efficiency(with_min, [0.5, 0.1, 1, 1, 1, 1])
    assert half.thrusters[0].min_thrust == 1.0 and half.thrusters[1].min_thrust == pytest.approx(0.6125)


@pytest.mark.parametrize("items, pattern", [
    (["7=0.5"], "does not exist"), (["0=1"], "does not exist"), (["1=1.5"], r"\[0, 1\]"),
    (["1=-0.1"], r"\[0, 1\]"), (["a=1"], "integer"), (["1"], "I=VALUE"), (["1=x"], "1=x"),
    (["1=0.5", "1=0.2"], "twice"),
])
def test_bad_efficiency(items, pattern):
    with pytest.raises(ParameterError, match=pattern):
        parse_efficiency(items, 6)


def test_bad_efficiency_vector():
    v = load_vehicle("paper-ehdav")
    with pytest.raises(ParameterError, match="4 values"):
        apply_efficiency(v, [1, 1])
    with pytest.raises(ParameterError, match=r"\[0, 1\]"):
        apply_efficiency(v, [1, 1, 1, 2])
    with pytest.raises(ParameterError, match="1 or 2"):
        failure_analysis(v, max_failures=3)


# ---------------------------------------------------------------------- Brammer

def test_double_integrator_one_way_and_two_ways():
    a = [[0.0, 1.0], [0.0, 0.0]]
    one = positive_controllability(a, [[0.0], [1.0]], [0.0], [1.0])
    assert one.rank_full and not one.eigenvector_condition and not one.controllable
    assert one.checks[0].violating_vector == {"x2": -1.0}
    two = positive_controllability(a, [[0.0], [1.0]], [-1.0], [2.0])
    assert two.controllable


def test_stable_first_order_with_a_positive_input_is_not_controllable():
    """x' = -x + u, u in [0, 1]: x never goes below 0 from 0; v = -1 has v B u <= 0."""
    res = positive_controllability([[-1.0]], [[1.0]], [0.0], [1.0])
    assert res.rank_full and not res.controllable
    assert res.checks[0].eigenvalue == pytest.approx(-1.0) and res.checks[0].violating_vector == {"x1": -1.0}


def test_oscillator_is_controllable_with_a_positive_input():
    """No real eigenvalues: the eigenvector condition is void (a classic of Brammer's paper)."""
    res = positive_controllability([[0.0, 1.0], [-1.0, 0.0]], [[0.0], [1.0]], [0.0], [1.0])
    assert res.checks == [] and res.controllable


def test_two_dimensional_eigenspace_is_searched_exactly():
    """A = 0 (2 x 2), inputs pushing along (1, -2) and (-2, 1): no basis vector +-e_i violates,
    but v = (1, 1) does (v . b1 = v . b2 = -1): not controllable."""
    b = np.array([[1.0, -2.0], [-2.0, 1.0]])
    res = positive_controllability(np.zeros((2, 2)), b, [0.0, 0.0], [1.0, 1.0])
    assert res.rank_full and not res.controllable
    check = res.checks[0]
    assert check.dimension == 2
    v = np.array([check.violating_vector.get("x1", 0.0), check.violating_vector.get("x2", 0.0)])
    corners = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], dtype=float)
    assert np.max(corners @ b.T @ v) <= 1e-12
    for e in (np.eye(2)[0], np.eye(2)[1], -np.eye(2)[0], -np.eye(2)[1]):
        assert np.max(corners @ b.T @ e) > 0          # no coordinate direction would have caught it
    # with both directions available it is controllable
    assert positive_controllability(np.zeros((2, 2)), b, [-1.0, -0.5], [1.0, 1.0]).controllable
    # 0 on an edge of the parallelogram (u2 >= 0, u1 both ways) is still the boundary
    assert not positive_controllability(np.zeros((2, 2)), b, [-1.0, 0.0], [1.0, 1.0]).controllable


def test_input_set_must_contain_zero():
    with pytest.raises(ParameterError, match="contain 0"):
        positive_controllability([[0.0]], [[1.0]], [0.5], [1.0])


def test_real_eigenspaces_of_the_hover():
    a, _ = jacobians(load_vehicle("paper-ehdav"))
    spaces = real_eigenspaces(a)
    assert len(spaces) == 1 and spaces[0][0] == 0.0
    basis = spaces[0][1]
    support = sorted(int(i) for i in np.nonzero(np.abs(basis).sum(axis=1))[0])
    assert support == [5, 7, 9, 11]          # z_dot, pitch_dot, roll_dot, yaw_dot


def damped(v, damping):
    return replace(v, damping=np.array(damping, dtype=float))


@pytest.mark.parametrize("make", [
    lambda: load_vehicle("paper-ehdav"), lambda: load_vehicle("paper-ehdav", {"alpha": 0.0}),
    lambda: load_vehicle("paper-quadcopter"), lambda: load_vehicle("examples/hexacopter.toml"),
    lambda: load_vehicle(DU, PPNNPN)])
def test_damping_adds_real_eigenvalues_and_keeps_the_verdict(make):
    v = make()
    base = authority(v, horizon=None)
    d = authority(damped(v, [0.3 * v.mass, 0.2 * v.mass, 0.1 * v.mass] + list(2.0 * v.inertia)), horizon=None)
    assert len(d.positive.checks) > 1                 # 0 and the damping eigenvalues
    assert {round(c.eigenvalue, 6) for c in d.positive.checks} >= {0.0, -0.3, -0.2, -0.1, -2.0}
    assert d.positively_controllable == base.positively_controllable


def all_cases():
    vehicles = [load_vehicle("paper-ehdav"), load_vehicle("paper-ehdav", {"alpha": 0.0}),
                load_vehicle("paper-ehdav", {"alpha": 1e-6}), load_vehicle("paper-quadcopter"),
                load_vehicle("paper-quadcopter", {"C": 0.0}), load_vehicle("examples/hexacopter.toml"),
                ppnnpn_realistic(), load_vehicle(DU), load_vehicle(DU, PPNNPN)]
    for v in vehicles:
        yield authority(v, horizon=None)
        for c in failure_analysis(v, max_failures=2 if v.n_thrusters == 6 and v.name.endswith("du2015") else 1):
            yield c.result


def test_brammer_agrees_with_acai_at_hover():
    """Nilpotent hover A: positively controllable iff rank 12 and ACAI > 0 (Du et al.)."""
    count = 0
    outcomes = set()
    for res in all_cases():
        acai_route = res.hover_feasible and res.acai.positive and res.controllability_rank == 12
        assert res.positively_controllable == acai_route, res.vehicle_name
        if res.positive is not None:
            assert res.positive.checks[0].eigenvalue == 0.0
            assert np.isclose(res.positive.checks[0].relative_margin, res.acai.relative_margin, atol=1e-9) or \
                (res.positive.checks[0].relative_margin <= RTOL and not res.acai.positive)
        outcomes.add(res.positively_controllable)
        count += 1
    assert count > 60 and outcomes == {True, False}


def test_rigid_body_model_gives_the_same_verdicts():
    v = load_vehicle(DU, PPNNPN)
    for k in (1, 5):
        eff = np.ones(6)
        eff[k - 1] = 0
        a = authority(v, efficiency=eff, model="paper", horizon=None)
        b = authority(v, efficiency=eff, model="rigid_body", horizon=None)
        assert a.positively_controllable == b.positively_controllable


# ---------------------------------------------------------------------- yaw authority and the result

def test_yaw_torque_authority_closed_form():
    for k, alpha in [(0.5e-3, 0.3), (0.3e-3, 0.9), (0.5e-3, 1.1)]:
        v = load_vehicle("paper-ehdav", {"alpha": alpha, "max_thrust": k})
        c, s, mg, l = np.cos(alpha), np.sin(alpha), v.weight, 0.01
        if k >= mg / (2 * c):
            expected = l * mg * np.tan(alpha)                 # F1 = F3 = mg / (2c), F2 = F4 = 0
        else:
            expected = 2 * l * s * (2 * k - mg / (2 * c))     # F1 = F3 = K
        lo, hi = yaw_torque_authority(v)
        assert np.isclose(hi, expected, rtol=1e-6) and np.isclose(lo, -expected, rtol=1e-6)
    lo, hi = yaw_torque_authority(load_vehicle("paper-ehdav", {"alpha": 1.4}))
    assert np.isnan(lo) and np.isnan(hi)


def test_authority_result_dict_and_text():
    res = authority(load_vehicle("paper-ehdav"))
    d = res.to_dict()
    for key in ("acai", "acai_space", "positively_controllable", "controllability_rank", "gramian",
                "acai_normalized", "eigenvector_condition", "hover_feasible"):
        assert key in d
    assert d["acai_space"]["axes"] == ["force_z", "torque_roll_x", "torque_pitch_y", "torque_yaw_z"]
    assert d["acai_space"]["units"] == ["N", "N m", "N m", "N m"]
    assert d["gramian"]["horizon_s"] == 1.0 and d["gramian"]["min_eigenvalue"] > 0
    text = res.text()
    assert "POSITIVELY CONTROLLABLE" in text and "ACAI =" in text
    flat = authority(load_vehicle("paper-ehdav", {"alpha": 0.0}))
    assert "+1 yaw_dot" in flat.text() and "NOT positively controllable" in flat.text()


# ---------------------------------------------------------------------- command line

def test_cli_authority_json(cli):
    import json

    res = cli("authority", "paper-ehdav", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["positively_controllable"] is True and data["controllability_rank"] == 12
    assert np.isclose(data["acai"], ehdav_acai(load_vehicle("paper-ehdav")), rtol=1e-10)
    assert data["acai_space"]["units"] == ["N", "N m", "N m", "N m"] and data["acai_space"]["space"] == "SI"
    assert "failures" not in data


def test_cli_authority_failures(cli):
    import json

    res = cli("authority", DU, "--set", "s2=1", "--set", "s3=-1", "--failures", "2", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    singles = [f for f in data["failures"] if len(f["failed"]) == 1]
    assert [f["positively_controllable"] for f in singles] == [True, True, True, True, False, False]
    assert len(data["failures"]) == 21
    for f in data["failures"]:
        assert set(f) >= {"failed", "acai", "positively_controllable"}
    text = cli("authority", DU, "--failures", "1")
    assert text.returncode == 0 and "0 of 6 failure cases stay positively controllable" in text.stdout
    flat = cli("authority", "paper-ehdav", "--set", "alpha=0")
    assert flat.returncode == 1 and "NOT positively controllable" in flat.stdout


def test_cli_authority_efficiency(cli):
    import json

    res = cli("authority", "paper-quadcopter", "--efficiency", "2=0.5", "--json")
    assert res.returncode == 1, res.stderr          # the check's answer: cannot hover, not controllable
    data = json.loads(res.stdout)
    assert data["efficiency"] == [1.0, 0.5, 1.0, 1.0]
    res0 = cli("authority", "paper-quadcopter", "--efficiency", "2=0", "--json")
    assert res0.returncode == 1
    data0 = json.loads(res0.stdout)
    assert data0["positively_controllable"] is False and data0["hover_feasible"] is False
    assert data0["acai"] < 0


@pytest.mark.parametrize("args, pattern", [
    (["authority", "paper-ehdav", "--efficiency", "5=0.5"], "does not exist"),
    (["authority", "paper-ehdav", "--efficiency", "1=2"], "[0, 1]"),
    (["authority", "paper-ehdav", "--efficiency", "1:0.5"], "I=VALUE"),
    (["authority", "paper-ehdav", "--failures", "3"], "invalid choice"),
    (["authority", "paper-ehdav", "--horizon", "-1"], "must be > 0"),
    (["authority", "paper-ehdav", "--set", "alpha=2"], "out of range"),
])
def test_cli_authority_bad_input(cli, args, pattern):
    res = cli(*args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert pattern in lines[0]


def test_designs_that_share_their_attainable_set_get_the_bits_of_their_own(monkeypatch):
    """acai_from_allocation computes each distinct zonotope's facets once (a sweep over mass): the same bits
    as every design on its own, inside and outside (negative ACAI, the projection) and normalized."""
    from ionocraft.analysis import authority
    from ionocraft.model.vehicle import batch_vehicles

    rng = np.random.default_rng(5)
    v = load_vehicle("paper-ehdav")
    n = 600
    params = {"alpha": np.repeat(rng.uniform(-0.6, 0.6, n // 6), 6),
              "max_thrust": np.repeat(rng.uniform(0.1e-3, 0.6e-3, n // 6), 6),
              "mass": rng.uniform(40e-6, 150e-6, n)}           # outside the set for the heavy ones
    bv = batch_vehicles(v, params)
    args = (bv.allocation_matrix(), bv.min_thrust, bv.max_thrust, bv.weight)
    shared = [authority.acai_from_allocation(*args), authority.acai_from_allocation(*args, normalized=True,
                                                                                     reference_length=0.01)]
    monkeypatch.setattr(authority, "_DISTINCT_FROM", 10 ** 9)          # every design its own zonotope
    alone = [authority.acai_from_allocation(*args), authority.acai_from_allocation(*args, normalized=True,
                                                                                    reference_length=0.01)]
    for s, a in zip(shared, alone):
        for x, y in zip(s, a):
            np.testing.assert_array_equal(x, y)
    assert np.any(shared[0][0] < 0) and np.any(shared[0][0] > 0)


def test_eigenspace_pivots_are_lapacks_on_the_vehicles():
    """real_eigenspaces' pivoted QR (NumPy, Businger-Golub) picks LAPACK's pivots (scipy.linalg.qr with
    pivoting) on the hover linearization of every preset and example, both models."""
    import glob

    from scipy.linalg import qr

    from ionocraft.analysis.authority import _pivot_columns
    from ionocraft.errors import HoverInfeasibleError
    from ionocraft.model.trim import hover_trim
    from ionocraft.model.vehicle import available_presets

    checked = 0
    for name in available_presets() + sorted(glob.glob("examples/*.toml")):
        v = load_vehicle(name)
        try:
            trim = hover_trim(v)
        except HoverInfeasibleError:
            continue
        for model in ("paper", "rigid_body"):
            a, _ = jacobians(v, trim.state, trim.thrust, model=model)
            _, s, vt = np.linalg.svd(a.T)
            k = int(np.sum(s <= 1000 * a.shape[0] * np.finfo(float).eps * np.linalg.norm(a, 1)))
            basis = vt[a.shape[0] - k:]
            assert np.array_equal(np.sort(_pivot_columns(basis, k)), np.sort(qr(basis, pivoting=True)[2][:k]))
            checked += 1
    assert checked >= 10
