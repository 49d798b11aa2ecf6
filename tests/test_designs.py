"""The vehicle model for n designs (batch_vehicles, batch_hover_trim, batch_jacobians, evaluate_array)
against independent references: formulas written out here, NumPy's pseudo-inverse, finite differences
of the dynamics, and the single-design API's messages (a Vehicle is design 0 of the same parse)."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.errors import HoverInfeasibleError, IonocraftError, ParameterError, VehicleError
from ionocraft.model.dynamics import state_derivative
from ionocraft.model.expressions import evaluate, evaluate_array
from ionocraft.model.linearization import batch_jacobians
from ionocraft.model.trim import batch_hover_trim, hover_trim
from ionocraft.model.vehicle import batch_vehicles, load_vehicle

# ----------------------------------------------------------------------------- expressions

# each expression with the same formula written directly in NumPy
EXPRESSIONS = {
    "2 * sin(alpha)": lambda a, l, x: 2 * np.sin(a),
    "arm * cos(alpha) ** 2": lambda a, l, x: l * np.cos(a) ** 2,
    "-x / 3 + 1e-3": lambda a, l, x: -x / 3 + 1e-3,
    "atan2(x, arm)": lambda a, l, x: np.arctan2(x, l),
    "sqrt(x)": lambda a, l, x: np.sqrt(x),
    "log(x)": lambda a, l, x: np.log(x),
    "1 / x": lambda a, l, x: 1 / x,
    "abs(x) ** 0.5": lambda a, l, x: np.abs(x) ** 0.5,
    "radians(degrees(alpha))": lambda a, l, x: np.radians(np.degrees(a)),
    "exp(x * 800)": lambda a, l, x: np.exp(x * 800),
    "asin(x)": lambda a, l, x: np.arcsin(x),
    "10 * deg + pi - e": lambda a, l, x: np.full_like(a, 10 * np.pi / 180 + np.pi - np.e),
    "tan(alpha)": lambda a, l, x: np.tan(a),
    "acos(x / 2)": lambda a, l, x: np.arccos(x / 2),
}


@pytest.mark.parametrize("text", EXPRESSIONS)
def test_evaluate_array_is_the_formula_with_nan_where_the_float_route_refuses(text):
    rng = np.random.default_rng(0)
    names = {"alpha": rng.uniform(-1.5, 1.5, 60), "arm": rng.uniform(0.001, 0.02, 60),
             "x": np.r_[rng.uniform(-2, 2, 57), 0.0, -1.0, 1.0]}
    got = evaluate_array(text, names)
    with np.errstate(all="ignore"):
        want = EXPRESSIONS[text](names["alpha"], names["arm"], names["x"])
    finite = np.isfinite(want)
    assert np.array_equal(got[finite], want[finite]) and np.isnan(got[~finite]).all()
    for i in range(60):      # the float route raises exactly where the array route gives NaN
        point = {k: float(v[i]) for k, v in names.items()}
        if np.isnan(got[i]):
            with pytest.raises(ParameterError):
                evaluate(text, point)
        else:
            assert evaluate(text, point) == pytest.approx(want[i], rel=1e-14, abs=1e-300)


def test_evaluate_array_large_exponents_are_refused_per_design():
    x = np.array([2.0, 2.0])
    assert evaluate_array("x ** k", {"x": x, "k": np.array([3.0, 65.0])}).tolist()[0] == 8.0
    assert np.isnan(evaluate_array("x ** k", {"x": x, "k": np.array([3.0, 65.0])})[1])
    with pytest.raises(ParameterError, match="exponent 65.0 too large"):
        evaluate("x ** 65", {"x": 2.0})


@pytest.mark.parametrize("text, pattern", [
    ("__import__('os')", "unknown function '__import__'"), ("(1).__class__", "not plain arithmetic"),
    ("beta * 2", "unknown name 'beta'"), ("foo(alpha)", "unknown function 'foo'"),
    ("alpha.real", "not plain arithmetic"), ("[alpha]", "not plain arithmetic"), ("alpha +", "not a number"),
    ("x" * 1001, "too long"), ("sin(alpha, alpha)", r"cannot evaluate .*sin\(\) takes 1 argument, got 2"),
    ("atan2(alpha)", r"atan2\(\) takes 2 arguments, got 1"), (True, "boolean"),
])
def test_both_routes_refuse_what_is_not_the_language(text, pattern):
    with pytest.raises(ParameterError, match=pattern.replace("(1)", r"\(1\)").replace("('os')", r"\('os'\)")):
        evaluate_array(text, {"alpha": np.array([0.1, 0.2])})
    with pytest.raises(ParameterError, match=pattern.replace("(1)", r"\(1\)").replace("('os')", r"\('os'\)")):
        evaluate(text, {"alpha": 0.1})


def test_evaluate_array_numbers_broadcast():
    assert evaluate_array(2.5, {}, size=3).tolist() == [2.5, 2.5, 2.5]
    assert evaluate_array("pi", {"a": np.zeros(2)}).tolist() == [np.pi, np.pi]
    assert np.isnan(evaluate_array(float("inf"), {}, size=2)).all()


# ----------------------------------------------------------------------------- vehicles of n designs

def _ehdav_designs(n, seed):
    rng = np.random.default_rng(seed)
    vals = {"alpha": rng.uniform(-1.2, 1.2, n), "arm": rng.uniform(0.002, 0.03, n),
            "mass": rng.uniform(20e-6, 150e-6, n), "max_thrust": rng.uniform(0.1e-3, 1e-3, n)}
    vals["alpha"][:8] = 0.0
    vals["alpha"][8:12] = [1e-6, -1e-6, 1e-3, -1e-3]
    return vals


def test_ehdav_designs_are_the_papers_plus_layout():
    """Allocation of eq. 26-28 written out: thrusters at +x, +y, -x, -y, tilted tangentially."""
    n = 80
    vals = _ehdav_designs(n, seed=1)
    v = load_vehicle("paper-ehdav")
    bv = batch_vehicles(v, vals)
    assert bv.valid.all() and bv.n_designs == n and bv.n_thrusters == 4
    a, l = vals["alpha"], vals["arm"]
    s, c, z = np.sin(a), np.cos(a), np.zeros(n)
    position = np.stack([np.stack(p, axis=-1) for p in ((l, z, z), (z, l, z), (-l, z, z), (z, -l, z))], axis=1)
    direction = np.stack([np.stack(d, axis=-1) for d in ((z, s, c), (s, z, c), (z, -s, c), (-s, z, c))], axis=1)
    np.testing.assert_allclose(bv.position, position, rtol=0, atol=0)
    np.testing.assert_allclose(bv.direction, direction, rtol=1e-15, atol=1e-18)
    alloc = bv.allocation_matrix()
    torque = np.cross(position, direction)                  # r x d, no reaction torque
    want = np.concatenate([direction, torque], axis=-1).transpose(0, 2, 1)
    np.testing.assert_allclose(alloc, want, rtol=1e-14, atol=1e-20)
    # yaw torque l sin(alpha) (F1 - F2 + F3 - F4), thrust cos(alpha) per thruster
    np.testing.assert_allclose(alloc[:, 5], (l * s)[:, None] * [1, -1, 1, -1], rtol=1e-14, atol=1e-20)
    np.testing.assert_allclose(alloc[:, 2], np.repeat(c[:, None], 4, axis=1), rtol=1e-15)
    np.testing.assert_array_equal(bv.mass, vals["mass"])
    np.testing.assert_array_equal(bv.thrust_limits[..., 1], np.repeat(vals["max_thrust"][:, None], 4, axis=1))
    np.testing.assert_array_equal(bv.inertia, np.tile(v.inertia, (n, 1)))
    # hover, eq. 30: F_i = m g / (4 cos alpha), feasible where that is within max_thrust
    trim = batch_hover_trim(bv)
    f = vals["mass"] * 9.81 / (4 * c)
    ok = f <= vals["max_thrust"] * (1 + 1e-9)
    assert 0 < ok.sum() < n
    np.testing.assert_array_equal(trim.feasible, ok)
    np.testing.assert_allclose(trim.thrust[ok], np.repeat(f[ok, None], 4, axis=1), rtol=1e-12)
    np.testing.assert_allclose(trim.margin[ok], np.minimum(f, vals["max_thrust"] - f)[ok], rtol=1e-9, atol=1e-15)
    assert trim.unique.tolist() == (a != 0).tolist() and np.isnan(trim.thrust[~ok]).all()
    for i in np.flatnonzero(~ok & (a != 0))[:3]:     # unique trim: eq. 30 breaks max_thrust on every thruster
        assert trim.errors[i].startswith("paper-ehdav cannot hover: thrusters 1, 2, 3, 4 each need")
        assert trim.margin[i] == pytest.approx(vals["max_thrust"][i] - f[i], rel=1e-9)


def test_batch_hover_messages_are_the_single_designs_messages():
    """Each infeasible design's message is hover_trim's, also where designs share it (computed once per group)."""
    vals = _ehdav_designs(60, seed=7)
    # repeat the thrust-and-limit rows with other arm lengths: the same message, written once
    vals = {k: np.concatenate([x, x]) for k, x in vals.items()}
    vals["arm"][60:] = vals["arm"][:60] * 1.5
    v = load_vehicle("paper-ehdav")
    bv = batch_vehicles(v, vals)
    trim = batch_hover_trim(bv)
    bad = np.flatnonzero(~trim.feasible)
    assert bad.size > 10
    for i in bad:
        with pytest.raises(HoverInfeasibleError) as info:
            hover_trim(bv.vehicle(int(i)))
        assert trim.errors[i] == str(info.value)
    shared = [i for i in bad if i < 60 and i + 60 in bad and trim.unique[i]]
    assert shared and all(trim.errors[i] == trim.errors[i + 60] for i in shared)


def test_a_design_is_the_single_vehicle_of_the_same_values():
    """Design i of the batch is the vehicle with_parameters builds (sin/cos: NumPy and math agree)."""
    vals = _ehdav_designs(30, seed=4)
    v = load_vehicle("paper-ehdav")
    bv = batch_vehicles(v, vals)
    for i in range(30):
        w = v.with_parameters({k: float(x[i]) for k, x in vals.items()})
        one = bv.vehicle(i)
        assert np.array_equal(one.allocation_matrix(), w.allocation_matrix())
        assert np.array_equal(one.thrust_limits, w.thrust_limits) and one.mass == w.mass
        assert one.defining_values == w.defining_values


def test_quadcopter_designs_are_the_papers_x_layout():
    n = 40
    rng = np.random.default_rng(2)
    vals = {"C": rng.uniform(-0.01, 0.01, n), "arm": rng.uniform(0.01, 0.1, n)}
    bv = batch_vehicles(load_vehicle("paper-quadcopter"), vals)
    alloc = bv.allocation_matrix()
    l, C = vals["arm"][:, None], vals["C"][:, None]
    x = np.array([1, 1, -1, -1]) * l                 # rotors 1..4 at (+l,-l), (+l,+l), (-l,+l), (-l,-l)
    y = np.array([-1, 1, 1, -1]) * l
    np.testing.assert_allclose(alloc[:, 3], y, rtol=1e-14)          # roll torque y F
    np.testing.assert_allclose(alloc[:, 4], -x, rtol=1e-14)         # pitch torque -x F
    np.testing.assert_allclose(np.abs(alloc[:, 5]), np.abs(np.repeat(C, 4, axis=1)), rtol=1e-14)
    assert np.all(alloc[:, 5] * alloc[:, 5, :1] * np.array([1, -1, 1, -1]) >= 0)   # alternating spin


def test_redundant_designs_take_the_least_norm_admissible_thrust(hexacopter_path):
    """Six rotors: the least-norm hover thrust is pinv(A) w (NumPy's pseudo-inverse) where admissible."""
    n = 40
    rng = np.random.default_rng(3)
    vals = {"arm": rng.uniform(0.1, 0.5, n), "kappa": rng.uniform(-0.03, 0.03, n),
            "max_thrust": rng.uniform(1.5, 8.0, n)}
    bv = batch_vehicles(load_vehicle(hexacopter_path), vals)
    trim = batch_hover_trim(bv)
    alloc = bv.allocation_matrix()
    assert not trim.unique.any()
    n_free = 0
    for i in range(n):
        w = np.array([0, 0, bv.weight[i], 0, 0, 0])
        u = np.linalg.pinv(alloc[i]) @ w
        if np.all(u <= bv.max_thrust[i]) and np.all(u >= bv.min_thrust[i]):
            n_free += 1
            assert trim.feasible[i]
            np.testing.assert_allclose(trim.thrust[i], u, rtol=1e-9, atol=1e-12 * bv.weight[i])
        if trim.feasible[i]:     # whatever the branch, the trim holds hover within the limits
            np.testing.assert_allclose(alloc[i] @ trim.thrust[i], w, atol=1e-9 * bv.weight[i])
            assert np.all(trim.thrust[i] <= bv.max_thrust[i] + 1e-12)
    assert n_free > 0


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_batch_jacobians_are_the_derivatives_of_the_dynamics(model):
    """A and B against central finite differences of the NumPy dynamics, design by design."""
    vals = _ehdav_designs(12, seed=5)
    vals["max_thrust"][:] = 1e-3
    bv = batch_vehicles(load_vehicle("paper-ehdav"), vals)
    trim = batch_hover_trim(bv)
    assert trim.feasible.all()
    a, b = batch_jacobians(bv, trim.thrust, model=model)
    alloc = bv.allocation_matrix()
    for i in range(bv.n_designs):
        def f(x, u):
            return state_derivative(x, alloc[i] @ u, bv.mass[i], bv.inertia[i], bv.damping[i], bv.gravity[i],
                                    model=model)
        x0, u0 = np.zeros(12), trim.thrust[i]
        hx, hu = 1e-6, 1e-6 * bv.weight[i]
        fd_a = np.stack([(f(x0 + hx * e, u0) - f(x0 - hx * e, u0)) / (2 * hx) for e in np.eye(12)], axis=1)
        fd_b = np.stack([(f(x0, u0 + hu * e) - f(x0, u0 - hu * e)) / (2 * hu) for e in np.eye(4)], axis=1)
        np.testing.assert_allclose(a[i], fd_a, rtol=1e-6, atol=1e-6 * np.abs(fd_a).max())
        np.testing.assert_allclose(b[i], fd_b, rtol=1e-6, atol=1e-6 * np.abs(fd_b).max())
    with pytest.raises(ParameterError, match="thrust must have shape"):
        batch_jacobians(bv, trim.thrust[:, :3])


# ----------------------------------------------------------------------------- validation per design

def _message(vehicle, design):
    with pytest.raises(IonocraftError) as info:
        vehicle.with_parameters(design)
    return str(info.value)


def test_invalid_designs_carry_their_own_message_and_the_base_numbers():
    v = load_vehicle("paper-ehdav")
    vals = {"mass": np.array([67e-6, -1.0, 67e-6, 67e-6]), "J1": np.array([6e-10, 6e-10, 0.0, 6e-10]),
            "alpha": np.array([0.3, 0.3, 0.3, 2.0])}
    bv = batch_vehicles(v, vals)
    assert bv.valid.tolist() == [True, False, False, False]
    assert bv.errors[1] == "parameter mass = -1 kg is out of range: it must be > 0 kg"
    assert bv.errors[2].startswith("parameter J1 = 0 kg m^2 is out of range")
    assert bv.errors[3].startswith("parameter alpha = 2 rad is out of range")
    for i in (1, 2, 3):       # what the single-design API raises for the same values
        assert bv.errors[i] == _message(v, {k: float(x[i]) for k, x in vals.items()})
    assert np.array_equal(bv.mass[1:], [v.mass] * 3) and np.isfinite(bv.allocation_matrix()).all()
    with pytest.raises(IonocraftError, match="out of range"):
        bv.vehicle(1)
    trim = batch_hover_trim(bv)
    assert trim.feasible.tolist() == [True, False, False, False] and trim.errors[3] == bv.errors[3]


def test_file_checks_per_design(tmp_path):
    path = tmp_path / "v.toml"
    path.write_text('mass = "m"\ninertia = [1, 1, 1]\n[parameters]\nm = 1.0\nd = 1.0\n'
                    '[[thruster]]\nposition = [0, 0, "1/(d-2)"]\ndirection = [0, 0, "d"]\nmax_thrust = "20 - m"\n')
    v = load_vehicle(path)
    bv = batch_vehicles(v, {"d": np.array([1.0, 0.0, 1.0, 2.0]), "m": np.array([1.0, 1.0, 30.0, 1.0])})
    assert bv.valid.tolist() == [True, False, False, False]
    assert bv.errors[1] == "thruster 1: direction [0.0, 0.0, 0.0] has zero length"
    assert bv.errors[2] == "thruster 1: max_thrust -10 N is below min_thrust 0 N"
    assert bv.errors[3] == "thruster 1 position[2]: cannot evaluate '1/(d-2)': float division by zero"
    with pytest.raises(VehicleError, match="zero length"):
        v.with_parameters(d=0.0)
    with pytest.raises(ParameterError, match="unknown parameter 'q'"):
        batch_vehicles(v, {"q": [1.0]})
    with pytest.raises(ParameterError, match="same length"):
        batch_vehicles(v, {"d": [1.0, 2.0], "m": [1.0]})


def test_impossible_inertia_is_marked_per_design():
    v = load_vehicle("paper-ehdav")
    vals = {"J3": np.array([1.1e-9, 1.12e-9, 5e-9, 1.1e-9, 1.1e-9]),
            "J1": np.array([5.6e-10, 5.6e-10, 5.6e-10, 8e-10, 3e-9])}
    bv = batch_vehicles(v, vals)
    assert bv.valid.tolist() == [True, True, False, True, False]      # 2 % allowed: 1.12e-9 passes
    assert "J_z = 5e-09 kg m^2 is more than J_x + J_y = 1.12e-09 kg m^2" in bv.errors[2]
    assert "J_y = 3e-09 kg m^2 is more than J_x + J_z" in bv.errors[4]
    for i in (2, 4):
        assert bv.errors[i] == _message(v, {k: float(x[i]) for k, x in vals.items()})
    assert np.array_equal(bv.inertia[2], v.inertia)
    assert batch_hover_trim(bv).errors[2] == bv.errors[2]


def test_electrical_limits_per_design():
    """max_thrust from the supply: (beta d / mu) C Vmax (Vmax - V0), written out; bad supplies marked."""
    v = load_vehicle("berkeley-2018")
    e = v.thrusters[0].electrical
    vmax = np.array([2000.0, 2500.0, 1000.0, 3000.0])
    bv = batch_vehicles(v, {"max_voltage": vmax})
    want = 0.6 * e.gap / e.mobility * e.townsend_C * vmax * (vmax - e.onset_voltage)
    ok = vmax > e.onset_voltage
    assert bv.valid.tolist() == ok.tolist()
    np.testing.assert_allclose(bv.electrical["max_thrust"][ok], np.repeat(want[ok, None], 4, axis=1), rtol=1e-14)
    for i in np.flatnonzero(~ok):
        assert bv.errors[i] == _message(v, {"max_voltage": float(vmax[i])})
        assert "must be above onset_voltage" in bv.errors[i]
    one = bv.vehicle(1)
    assert one.thrusters[0].electrical.max_voltage == 2500.0
    assert one.thrusters[0].max_thrust == one.thrusters[0].electrical.max_thrust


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


def test_derived_parameters_follow_the_swept_ones(tmp_path):
    v = load_vehicle(_derived_file(tmp_path))
    assert v.parameters["Jz"].expression == "2*Jxy" and "arm" not in v.defining_values
    rng = np.random.default_rng(5)
    n = 40
    sweep = {"half": rng.uniform(0.002, 0.03, n), "mass": rng.uniform(30e-6, 100e-6, n)}
    bv = batch_vehicles(v, sweep)
    assert bv.swept == {"half", "mass"}
    arm = 2 * sweep["half"]
    jxy = sweep["mass"] * arm ** 2 / 12               # the file's formulas, written out
    ok = arm < 0.05
    assert 0 < (~ok).sum() < n and bv.valid.tolist() == ok.tolist()
    np.testing.assert_allclose(bv.parameters["arm"][ok], arm[ok], rtol=1e-15)
    np.testing.assert_allclose(bv.inertia[ok], np.stack([jxy, jxy, 2 * jxy], axis=1)[ok], rtol=1e-14)
    np.testing.assert_allclose(bv.max_thrust[ok, 0], (3.0 * sweep["mass"] * 9.81 / 4)[ok], rtol=1e-14)
    np.testing.assert_allclose(bv.position[ok, 0, 0], arm[ok], rtol=1e-15)
    for i in np.flatnonzero(~ok):
        assert bv.errors[i].startswith("parameter arm = ") and "(= 2*half)" in bv.errors[i]
    i = int(np.flatnonzero(ok)[0])
    one = bv.vehicle(i)        # the single design keeps its derived parameters derived
    w = v.with_parameters({k: float(x[i]) for k, x in sweep.items()})
    assert one.parameters["arm"].expression == "2*half" and one.defining_values == w.defining_values
    # a swept derived parameter takes the swept values; those derived from it follow them
    jz = np.array([1.0e-9, 1.5e-9, 2.0e-9])
    bv = batch_vehicles(v, {"Jxy": np.full(3, 1e-9), "Jz": jz})
    assert bv.inertia.tolist() == [[1e-9, 1e-9, z] for z in jz] and bv.valid.all()
    bv = batch_vehicles(v, {"Jxy": np.array([1e-9, 2e-9, 0.4e-9])})
    assert np.allclose(bv.inertia[:, 2], [2e-9, 4e-9, 0.8e-9], rtol=1e-15)
    one = bv.vehicle(1)
    assert one.parameters["Jxy"].expression is None and one.defining_values["Jxy"] == 2e-9
    assert one.parameters["Jz"].expression == "2*Jxy"


def test_subset_keeps_every_field():
    vals = _ehdav_designs(12, seed=6)
    bv = batch_vehicles(load_vehicle("paper-ehdav"), vals)
    sub = bv.subset(np.array([3, 1]))
    assert sub.n_designs == 2 and sub.name == "paper-ehdav"
    assert np.array_equal(sub.allocation_matrix(), bv.allocation_matrix()[[3, 1]])
    assert np.array_equal(sub.parameters["alpha"], vals["alpha"][[3, 1]])
    assert sub.vehicle(0).mass == bv.vehicle(3).mass
    mask = np.zeros(12, dtype=bool)
    mask[4] = True
    assert bv.subset(mask).n_designs == 1


def test_quadcopter_hover_is_eq_19():
    """F_i = m g / 4 for every design, feasible where it is within max_thrust; else hover_trim's message."""
    n = 40
    rng = np.random.default_rng(7)
    vals = {"C": rng.uniform(-0.01, 0.01, n), "mass": rng.uniform(0.01, 0.08, n),
            "max_thrust": rng.uniform(0.02, 0.2, n)}
    vals["C"][:5] = 0.0
    v = load_vehicle("paper-quadcopter")
    trim = batch_hover_trim(batch_vehicles(v, vals))
    f = vals["mass"] * v.gravity / 4
    ok = f <= vals["max_thrust"]
    assert 0 < ok.sum() < n and trim.feasible.tolist() == ok.tolist()
    np.testing.assert_allclose(trim.thrust[ok], np.repeat(f[ok, None], 4, axis=1), rtol=1e-12)
    assert trim.unique.tolist() == (vals["C"] != 0).tolist()      # C = 0: yaw row empty, a null space
    for i in np.flatnonzero(~ok)[:4]:
        with pytest.raises(HoverInfeasibleError) as info:
            hover_trim(v.with_parameters({k: float(x[i]) for k, x in vals.items()}))
        assert trim.errors[i] == str(info.value)


# ----------------------------------------------------------------------------- distinct designs

def test_distinct_rows_groups_bit_for_bit(monkeypatch):
    from ionocraft.model import vehicle as module
    from ionocraft.model.vehicle import distinct_rows

    rng = np.random.default_rng(5)
    base = rng.normal(size=(7, 3, 2))
    base[4] = -0.0
    base[5] = 0.0                          # equal to row 4 as numbers, not as bits
    base[6, 0, 0] = np.nan
    pick = rng.integers(0, 7, 300)
    x = base[pick]
    x[1, 0, 0] = np.nextafter(x[1, 0, 0], np.inf)         # one ulp from its twins
    for forced in (False, True):
        if forced:                         # every row hashes alike: the bitwise check alone separates them
            monkeypatch.setattr(module, "_hash_multipliers", lambda k: np.zeros(k, dtype=np.uint64))
        first, inverse = distinct_rows(x)
        assert np.array_equal(x[first][inverse].view(np.uint64), x.view(np.uint64))
        assert len(first) == len(np.unique(x.reshape(300, -1).view(np.uint64), axis=0))
    assert distinct_rows(np.zeros((0, 4)))[0].size == 0


def test_distinct_rows_hash_tells_apart_rows_an_ulp_apart():
    """The hash is of the bits: rows that differ by one ulp in one or two entries (where a weighted sum of
    the values rounds alike: a mass scaled out of an allocation) are told apart without the exact sort,
    which returns the rows in their own order (the fast path: every hash once)."""
    from ionocraft.model.vehicle import distinct_rows

    base = np.random.default_rng(7).uniform(1e-3, 2.0, 25)
    rows = [base]
    for j in range(25):
        for direction in (np.inf, -np.inf):
            up = base.copy()
            up[j] = np.nextafter(up[j], direction)
            rows.append(up)
            two = up.copy()
            two[(j + 7) % 25] = np.nextafter(two[(j + 7) % 25], -direction)
            rows.append(two)
    x = np.array(rows)
    assert len(np.unique(x.view(np.uint64), axis=0)) == len(x)
    first, inverse = distinct_rows(x)
    np.testing.assert_array_equal(first, np.arange(len(x)))
    np.testing.assert_array_equal(inverse, np.arange(len(x)))


def test_batch_trim_of_repeated_designs_is_each_designs_trim():
    """Designs that differ only in max_thrust share one SVD; each keeps its own limits and message."""
    v = load_vehicle("paper-ehdav")
    alpha = np.repeat([0.1, -0.3, 0.45], 4)
    max_thrust = np.tile([0.15e-3, 0.2e-3, 0.3e-3, 0.6e-3], 3)
    trim = batch_hover_trim(batch_vehicles(v, {"alpha": alpha, "max_thrust": max_thrust}))
    assert trim.feasible.any() and not trim.feasible.all()
    for i in range(alpha.size):
        w = v.with_parameters({"alpha": float(alpha[i]), "max_thrust": float(max_thrust[i])})
        try:
            one = hover_trim(w)
        except HoverInfeasibleError as exc:
            assert not trim.feasible[i] and trim.errors[i] == str(exc)
            continue
        np.testing.assert_allclose(trim.thrust[i], one.thrust, rtol=1e-13)
        assert trim.margin[i] == pytest.approx(one.margin.min(), rel=1e-9)
