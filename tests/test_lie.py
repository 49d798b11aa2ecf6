"""Lie-algebra accessibility, the control-affine form, and structural conserved quantities.

Conventions: [X, Y] = (dY/dx) X - (dX/dx) Y; the depth of a bracket is the number
of bracket operations in it, one less than the number of fields (depth 0: f, g_i;
depth 1: [f, g_i], [g_i, g_j]; depth 3: ad_f^3 g_i and [[f, g1], [f, g2]]).
At hover f(x0) = 0, so ad_f^k g_i (x0) = -A ad_f^(k-1) g_i (x0) = (-1)^k A^k b_i:
the Kalman block A^k B is the set of depth-k brackets ad_f^k g_i.

HAND DERIVATION (paper-ehdav, alpha = 0, hover, no damping; l = arm, J_x = J2 (roll),
J_y = J1 (pitch), J_z = J3; plus layout: thruster 1 at +x, 2 at +y, 3 at -x, 4 at -y).

Allocation at alpha = 0: every thrust is along body z; thruster i at r_i gives
torque r_i x e_z: g1 = e_zdot/m - (l/J_y) e_pitchdot, g2 = e_zdot/m + (l/J_x) e_rolldot,
g3 = e_zdot/m + (l/J_y) e_pitchdot, g4 = e_zdot/m - (l/J_x) e_rolldot (at hover; the
translational part is R(angles) e_z / m).  The four span 3 directions: z_dot, pitch_dot,
roll_dot (collective, pitch and roll torque; no yaw torque: the torque_yaw_z row is 0).

Input fields depend on the angles only (R e_z / m; in rigid_body also E^-1 J^-1), never
on velocities or rates, and have no angle components, so [g_i, g_j] = 0 identically.

paper model:
  depth 0: g_i: z_dot, pitch_dot, roll_dot (f = 0 at hover)             rank 3
  depth 1: [f, g] = -A b: z, pitch, roll ([g_i, g_j] = 0)               rank 6
  depth 2: ad_f^2 g = A^2 b: x_dot = g pitch, y_dot = -g roll (two new); [g_i, [f, g_j]]
           gives only velocity directions again                         rank 8
  depth 3: ad_f^3 g: x, y                                               rank 10
  depth 4, 5: nothing new                                               rank 10
  Never yaw, yaw_dot: the pair obeys yaw' = yaw_dot, yaw_dot' = (tau_z - B_yaw yaw_dot)/J3
  with tau_z = 0 for every thrust, and neither equation involves another state: every field's
  (yaw, yaw_dot) components are (yaw_dot, -B yaw_dot/J3) for f and (0, 0) for g_i, so every
  bracket containing a g has zero (yaw, yaw_dot) part, at every depth.  Missing covectors:
  d yaw and d yaw_dot.

rigid_body model (J_x = J_y = J):
  depths 0-2 as in the paper model (at hover the model has the same A and B; the extra
  nonlinear terms are products of rates).  The body yaw rate
  w_z = -pitch_dot sin(roll) + yaw_dot cos(roll) cos(pitch) obeys Euler's equation
  J_z w_z' = tau_z - (J_y - J_x) w_x w_y - B_yaw w_z = -B_yaw w_z: no input changes it and
  its rate is a function of itself, so d w_z annihilates every bracket with a g.  At hover
  d w_z = d yaw_dot (the other partial derivatives carry sin(roll) or a rate).
  Yaw, however, is reached at depth 3 (three bracket operations, four fields): with
  Y = [f, g_pitch] (unit pitch torque) the yaw
  component is Y_yaw = -(g_pitch)_yaw_dot = -sin(roll)/(J cos(pitch)) and with
  Z = [f, g_roll], Z_roll = -1/J, so [Z, Y]_yaw = dY_yaw/droll Z_roll = (-1/J)(-1/J) = 1/J^2.
  For thrusters g1 = -l g_pitch + ..., g2 = +l g_roll + ...:
  [[f, g1], [f, g2]]_yaw = -l^2 [[f, g_pitch], [f, g_roll]]_yaw = +l^2/(J_x J_y).
  Ranks by depth 0, 1, 2, 3: 3, 6, 8, 11, and 11 at depth 4 and 5 (w_z is conserved);
  missing: yaw_dot only (covector d yaw_dot).
rigid_body model with J_x != J_y: the gyroscopic term -(J_y - J_x) w_x w_y/J_z makes
  [g_roll, [f, g_pitch]] (depth 2: two bracket operations) have a yaw_dot component
  ~ (J_y - J_x)/(J_x J_y J_z), and [f, [[f, g2], g1]] (depth 3) turns it into yaw:
  ranks 3, 6, 9, 12 at depths 0-3 -- accessible.

alpha = 0.3 (angled thrusters): B has rank 4 (z_dot, yaw_dot, and the mixes
  x_dot + roll_dot, y_dot + pitch_dot), [B, AB] rank 8, [B, AB, A^2 B] rank 10 (x_dot and y_dot
  separated from the rates), [B .. A^3 B] rank 12.  So the Lie ranks at depths 0, 1, 2, 3 are
  4, 8, 10, 12: rank 12 by depth 3, the brackets ad_f^k g_i with k <= 3 (the issue's check).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ionocraft.analysis.conserved import body_rates, structural_invariants
from ionocraft.analysis.control_affine import control_affine_form
from ionocraft.analysis.lie import MAX_DEPTH, accessibility, lie_bracket, taylor_fields
from ionocraft.analysis.lyndon import bracket_text, lyndon_brackets
from ionocraft.errors import ParameterError
from ionocraft.model.dynamics import vehicle_derivative
from ionocraft.model.linearization import jacobians
from ionocraft.model.states import STATE_NAMES
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle

J_ROLL = J_PITCH = 5.6e-10
ARM = 0.01


@pytest.fixture(scope="module")
def flat():
    return load_vehicle("paper-ehdav", {"alpha": 0})


@pytest.fixture(scope="module")
def unequal():
    return load_vehicle("paper-ehdav", {"alpha": 0, "J1": 8e-10})


def _random_state(seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.5, 0.5, 12)
    x[[7, 9, 11]] = rng.uniform(-2, 2, 3)
    return x


# ---------------------------------------------------------------- the Lyndon basis

def test_lyndon_counts_follow_witt_formula():
    # Witt: dim of the degree-k part of the free Lie algebra on 5 letters = (1/k) sum_{d|k} mu(d) 5^(k/d)
    # (degree k = k letters = bracket depth k - 1)
    witt = {1: 5, 2: 10, 3: 40, 4: 150, 5: 624, 6: 2580}
    words = lyndon_brackets(5, max_length=6)
    for k, count in witt.items():
        assert sum(1 for w, _, _ in words if len(w) == k) == count
    assert len(lyndon_brackets(5, MAX_DEPTH + 1)) == sum(witt.values()) == 3409
    # standard factorization: [left, right] with left + right = word, both Lyndon
    known = {w for w, _, _ in words}
    for w, left, right in words:
        if left is not None:
            assert left + right == w and left in known and right in known


def test_bracket_text():
    names = ["f", "g1", "g2"]
    assert bracket_text((0, 1, 0, 2), names) == "[[f, g1], [f, g2]]"
    assert bracket_text((0, 0, 1), names) == "[f, [f, g1]]"


# ---------------------------------------------------------------- the control-affine form

def test_control_affine_form_matches_the_model(flat):
    """f + G v equals the model at thrust u0 + v (affine in the thrust), symbolically and numerically."""
    import sympy

    for model in ("paper", "rigid_body"):
        form = control_affine_form(flat, model)
        x = _random_state(3)
        v = np.array([1e-5, -2e-5, 3e-5, 0.5e-5])
        subs = dict(zip(form.state_symbols, x))
        f_num = np.array(form.drift.subs(subs).evalf(), dtype=float).ravel()
        g_num = np.array(form.input_fields.subs(subs).evalf(), dtype=float)
        want = vehicle_derivative(flat, x, form.thrust + v, model)
        np.testing.assert_allclose(f_num + g_num @ v, want, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(form.drift_at(x) + form.input_fields_at(x) @ v, want, rtol=1e-12, atol=1e-9)
        assert np.abs(form.drift_at(np.zeros(12))).max() < 1e-9      # f(x0) = 0 at hover
        if model == "paper":                                         # no yaw torque at alpha = 0
            assert sympy.Matrix(form.input_fields[10:, :]).is_zero_matrix
        else:                                                        # rigid body: no body yaw rate change
            pitch, pitch_dot, roll, yaw_dot = (form.state_symbols[i] for i in (6, 7, 8, 11))
            wz = -pitch_dot * sympy.sin(roll) + yaw_dot * sympy.cos(roll) * sympy.cos(pitch)
            lg = sympy.Matrix([wz]).jacobian(form.state_symbols) * form.input_fields
            assert all(sympy.simplify(e) == 0 for e in lg)


def test_symbolic_form_keeps_parameters():
    import sympy

    v = load_vehicle("paper-ehdav")
    form = control_affine_form(v, "paper", symbolic=True)
    s, g = form.symbols, v.symbolic().gravity
    # thruster 1: yaw torque l sin(alpha) (eq. 28) over J3
    assert sympy.simplify(form.input_fields[11, 0] - s["arm"] * sympy.sin(s["alpha"]) / s["J3"]) == 0
    # drift z_dot' at hover thrust: g cos(pitch) cos(roll) - g
    assert sympy.simplify(form.drift[5] - (g * sympy.cos(form.state_symbols[6])
                                           * sympy.cos(form.state_symbols[8]) - g)) == 0


def test_taylor_fields_against_exact_jacobians(flat):
    """Value = model, first-order coefficients = exact Jacobian A (independent route)."""
    x = _random_state(5)
    for model in ("paper", "rigid_body"):
        form = control_affine_form(flat, model)
        fields = taylor_fields(form, x, order=2)
        a, b = jacobians(flat, x, form.thrust, model)
        f = fields["f"]
        np.testing.assert_allclose(f.value, vehicle_derivative(flat, x, form.thrust, model), rtol=1e-12, atol=1e-9)
        # degree-1 coefficients follow the constant in the order of the ring variables
        for j, state in enumerate(f.variables):
            np.testing.assert_allclose(f.coef[:, 1 + j], a[:, state], rtol=1e-10, atol=1e-6)
        for i in range(4):
            np.testing.assert_allclose(fields[f"g{i + 1}"].value, b[:, i], rtol=1e-12, atol=1e-6)


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_brackets_against_symbolic_brackets(unequal, model):
    """Taylor brackets at a random state equal SymPy brackets of the symbolic form."""
    import sympy

    form = control_affine_form(unequal, model)
    x = _random_state(7)
    xs = sympy.Matrix(form.state_symbols)
    f, g1, g2 = form.drift, form.input_fields[:, 0], form.input_fields[:, 1]

    def br(p, q):
        return q.jacobian(xs) * p - p.jacobian(xs) * q

    fg1 = br(f, g1)
    want2 = fg1
    want3 = br(g2, fg1)
    fields = taylor_fields(form, x, order=2)
    got_fg1 = lie_bracket(fields["f"], fields["g1"])
    got3 = lie_bracket(fields["g2"], got_fg1)
    for got, want in ((got_fg1.value, want2), (got3.value, want3)):
        w = np.array(sympy.lambdify(form.state_symbols, want, "numpy")(*x), dtype=float).ravel()
        np.testing.assert_allclose(got, w, rtol=1e-9, atol=1e-9 * np.abs(w).max())
    assert got3.order == 0


def test_ad_f_powers_are_kalman_blocks():
    """At hover ad_f^k g_i (x0) = (-1)^k A^k b_i (k = 0..3)."""
    v = load_vehicle("paper-ehdav")
    for model in ("paper", "rigid_body"):
        form = control_affine_form(v, model)
        fields = taylor_fields(form, order=3)
        a, b = jacobians(v, model=model)
        for i in range(4):
            ad = fields[f"g{i + 1}"]
            power = b[:, i]
            for k in range(4):
                np.testing.assert_allclose(ad.value, power, rtol=1e-12, atol=1e-12 * np.abs(power).max())
                if k < 3:
                    ad = lie_bracket(fields["f"], ad)
                    power = -a @ power


# ---------------------------------------------------------------- accessibility rank

@pytest.mark.parametrize("depth", range(0, MAX_DEPTH + 1))
def test_paper_model_never_reaches_yaw(flat, depth):
    res = accessibility(flat, model="paper", depth=depth, conserved=False)
    want = {0: 3, 1: 6, 2: 8, 3: 10, 4: 10, 5: 10}
    assert res.depth == depth and res.rank == want[depth]
    assert res.rank_by_depth == {d: want[d] for d in range(depth + 1)}
    assert res.first_depth["yaw"] is None and res.first_depth["yaw_dot"] is None
    assert "yaw" in res.missing_states and "yaw_dot" in res.missing_states
    assert max(d["depth"] for d in res.new_directions) == min(depth, 3)
    if depth >= 3:
        assert res.missing_states == ["yaw", "yaw_dot"]
        assert res.missing_directions == [{"yaw": 1.0}, {"yaw_dot": 1.0}]


def test_depth_zero_is_the_fields_themselves(flat):
    """Depth 0: only f and the g_i, no bracket; at hover the span of B (rank of the input fields)."""
    res = accessibility(flat, model="paper", depth=0, conserved=False)
    assert res.rank_by_depth == {0: 3} and res.n_brackets == 5      # f, g1 .. g4
    assert [d["bracket"] for d in res.new_directions] == ["g1", "g2", "g3"]
    assert {name for name, d in res.first_depth.items() if d == 0} == {"z_dot", "pitch_dot", "roll_dot"}
    b = jacobians(flat, model="paper")[1]
    assert np.linalg.matrix_rank(b) == res.rank


def test_rigid_body_equal_inertia_hand_derivation(flat):
    res = accessibility(flat, model="rigid_body", depth=3)
    assert res.rank_by_depth == {0: 3, 1: 6, 2: 8, 3: 11}
    assert res.missing_states == ["yaw_dot"]
    assert res.missing_directions == [{"yaw_dot": 1.0}]
    assert res.first_depth == {"x": 3, "x_dot": 2, "y": 3, "y_dot": 2, "z": 1, "z_dot": 0, "pitch": 1,
                               "pitch_dot": 0, "roll": 1, "roll_dot": 0, "yaw": 3, "yaw_dot": None}
    (yaw_dir,) = [d for d in res.new_directions if d["new_component"] == ["yaw"]]
    assert yaw_dir["depth"] == 3 and yaw_dir["bracket"] == "[[f, g1], [f, g2]]"
    assert yaw_dir["value"]["yaw"] == pytest.approx(ARM ** 2 / (J_ROLL * J_PITCH), rel=1e-12)
    # deeper brackets cannot help: w_z is conserved
    deep = accessibility(flat, model="rigid_body", depth=MAX_DEPTH, conserved=False)
    assert deep.rank == 11 and deep.rank_by_depth == {0: 3, 1: 6, 2: 8, 3: 11, 4: 11, 5: 11}
    # ... and the code says why
    (q,) = res.conserved
    assert q.name == "body_rate_z" and q.kind == "conserved" and q.explains == ["yaw_dot"]
    assert q.covector == {"yaw_dot": 1.0}


def test_rigid_body_unequal_inertia_is_accessible(unequal):
    res = accessibility(unequal, model="rigid_body", depth=3)
    assert res.rank_by_depth == {0: 3, 1: 6, 2: 9, 3: 12} and res.accessible
    assert res.first_depth["yaw_dot"] == 2 and res.first_depth["yaw"] == 3
    assert res.missing_states == [] and res.conserved == []
    (d,) = [d for d in res.new_directions if d["new_component"] == ["yaw_dot"]]
    # By hand: with Z = [f, g_roll], Z_roll = -1/J_x and Z_yaw_dot = -(1/J_x) d f_yaw_dot / d roll_dot,
    # where near hover f_yaw_dot ~ (1 - (J_y - J_x)/J_z) roll_dot pitch_dot + roll a_y, so
    # [Z, g_pitch]_yaw_dot = -1/(J_x J_y) + (1 - (J_y - J_x)/J_z)/(J_x J_y) = -(J_y - J_x)/(J_x J_y J_z),
    # and [[f, g2], g1] = -l^2 [[f, g_roll], g_pitch] (g2 = +l g_roll, g1 = -l g_pitch + force parts).
    jx, jy, jz = unequal.inertia
    assert d["depth"] == 2 and d["bracket"] == "[[f, g2], g1]"        # two bracket operations
    assert d["value"]["yaw_dot"] == pytest.approx(ARM ** 2 * (jy - jx) / (jx * jy * jz), rel=1e-12)


def test_rigid_body_off_hover_missing_covector_is_d_wz(flat):
    """At a generic state the missing covector is d w_z, computed by hand."""
    x = _random_state(11)
    res = accessibility(flat, model="rigid_body", depth=3, state=x)
    assert res.rank == 11
    pitch, pitch_dot, roll, yaw_dot = x[6], x[7], x[8], x[11]
    dwz = np.zeros(12)
    dwz[6] = -yaw_dot * math.cos(roll) * math.sin(pitch)
    dwz[7] = -math.sin(roll)
    dwz[8] = -pitch_dot * math.cos(roll) - yaw_dot * math.sin(roll) * math.cos(pitch)
    dwz[11] = math.cos(roll) * math.cos(pitch)
    (cov,) = res.missing_directions
    got = np.array([cov.get(n, 0.0) for n in STATE_NAMES])
    want = dwz / dwz[np.argmax(np.abs(dwz))]
    got = got / got[np.argmax(np.abs(dwz))]
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert res.conserved[0].name == "body_rate_z" and set(res.conserved[0].explains) == set(res.missing_states)
    # off hover f(x0) != 0 is a direction of the (non-strong) distribution, at depth 0
    assert res.new_directions[0]["bracket"] == "f" and res.new_directions[0]["depth"] == 0
    assert accessibility(flat, model="rigid_body", depth=3, state=x, strong=True, conserved=False).rank == 11


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_angled_thrusters_reach_rank_12_where_kalman_does(model):
    """The issue's check: alpha = 0.3 reaches rank 12 by depth 3 (brackets ad_f^k g_i, k <= 3)."""
    from ionocraft.analysis.linear_controllability import controllability

    v = load_vehicle("paper-ehdav")          # alpha = 0.3
    assert v.parameters["alpha"].value == pytest.approx(0.3)
    res = accessibility(v, model=model, depth=3)
    assert res.rank == 12 and res.accessible and res.depth == 3
    a, b = jacobians(v, model=model)
    # independent route: the rank of the Kalman matrix [B, AB, ..., A^d B] at hover, per depth d
    kalman = {d: controllability(np.zeros((12, 12)),
                                 np.hstack([np.linalg.matrix_power(a, k) @ b for k in range(d + 1)]),
                                 pbh=False).rank
              for d in range(4)}
    assert kalman == {0: 4, 1: 8, 2: 10, 3: 12}
    assert res.rank_by_depth == kalman
    assert all(d["bracket"].count("g") == 1 for d in res.new_directions)   # all ad_f^k g_i
    assert all(d["bracket"].count("[") == d["depth"] for d in res.new_directions)
    # one depth less is not enough
    assert accessibility(v, model=model, depth=2, conserved=False).rank == 10


def test_tiny_tilt_is_still_accessible():
    res = accessibility(load_vehicle("paper-ehdav", {"alpha": 1e-6}), model="paper", depth=3, conserved=False)
    assert res.rank == 12


def test_hexacopter_depth_and_pruning(hexacopter_path):
    # f and six thrusters = 7 letters; up to depth 3 (4 letters): 7 + 21 + 112 + 588 Lyndon words
    res = accessibility(load_vehicle(hexacopter_path), model="rigid_body", depth=3, conserved=False)
    assert res.rank == 12 and res.n_brackets == 728 and 0 < res.n_pruned < res.n_brackets


@pytest.mark.parametrize("kwargs, pattern", [({"depth": -1}, "depth must be an integer from 0 to 5"),
                                             ({"depth": 6}, "depth must be an integer from 0 to 5"),
                                             ({"depth": True}, "depth"), ({"depth": 2.0}, "depth"),
                                             ({"rtol": 2.0}, "rtol")])
def test_bad_arguments(flat, kwargs, pattern):
    with pytest.raises(ParameterError, match=pattern):
        accessibility(flat, **kwargs)


# ---------------------------------------------------------------- conserved quantities

def test_invariants_of_the_paper_model(flat):
    found = {q.name: q for q in structural_invariants(flat, model="paper")}
    assert set(found) == {"yaw", "yaw_dot"}
    assert found["yaw_dot"].kind == "conserved" and found["yaw_dot"].rate_terms == {}
    assert found["yaw"].kind == "autonomous" and found["yaw"].rate_terms == {"yaw_dot": pytest.approx(1.0)}
    assert "tau_z" in found["yaw_dot"].reason
    assert structural_invariants(load_vehicle("paper-ehdav"), model="paper") == []   # alpha = 0.3


def test_damped_body_yaw_rate_is_autonomous(tmp_path):
    text = (
        'mass = 1e-4\ninertia = [1e-9, 1e-9, 2e-9]\n[damping]\nroll = 1e-10\npitch = 1e-10\nyaw = 3e-10\n'
        + "".join(f'[[thruster]]\nposition = [{px}, {py}, 0.0]\ndirection = [0, 0, 1]\nmax_thrust = 1e-3\n'
                  for px, py in ((0.01, 0), (0, 0.01), (-0.01, 0), (0, -0.01))))
    path = tmp_path / "damped.toml"
    path.write_text(text)
    v = load_vehicle(str(path))
    (q,) = structural_invariants(v, model="rigid_body")
    assert q.name == "body_rate_z" and q.kind == "autonomous"
    assert q.rate_terms == {"body_rate_z": pytest.approx(-3e-10 / 2e-9, rel=1e-9)}
    assert accessibility(v, model="rigid_body", depth=3, conserved=False).missing_states == ["yaw_dot"]


def test_body_rates_obey_eulers_equation(unequal):
    """Chain rule through the model reproduces J w' = tau - w x J w (checks body_rates independently)."""
    rng = np.random.default_rng(2)
    jx, jy, jz = unequal.inertia
    alloc = unequal.allocation_matrix()
    for _ in range(5):
        x = _random_state(int(rng.integers(1000)))
        u = hover_trim(unequal).thrust * rng.uniform(0.5, 1.5, 4)
        xdot = vehicle_derivative(unequal, x, u, "rigid_body")
        h = 1e-6
        w_dot = (body_rates(x + h * xdot) - body_rates(x - h * xdot)) / (2 * h)
        w = body_rates(x)
        tau = alloc[3:] @ u
        euler = np.array([(tau[0] - (jz - jy) * w[1] * w[2]) / jx, (tau[1] - (jx - jz) * w[2] * w[0]) / jy,
                          (tau[2] - (jy - jx) * w[0] * w[1]) / jz])
        np.testing.assert_allclose(w_dot, euler, rtol=1e-6, atol=1e-6 * np.abs(euler).max())


def _simulate_random_thrust(vehicle, model, x0, seed, duration=0.01, pieces=10):
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(seed)
    u0 = hover_trim(vehicle).thrust
    schedule = u0 * rng.uniform(0.95, 1.05, (pieces, 4))
    x = np.asarray(x0, dtype=float)
    out = [x]
    for k in range(pieces):
        sol = solve_ivp(lambda t, s: vehicle_derivative(vehicle, s, schedule[k], model),
                        (0, duration / pieces), x, rtol=1e-12, atol=1e-14, method="DOP853")
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


X0 = np.array([0, 0.1, 0, -0.2, 0, 0.05, 0.2, -2.0, -0.3, 3.0, 0.4, 1.5])


def test_body_yaw_rate_conserved_in_simulation(flat, unequal):
    traj = _simulate_random_thrust(flat, "rigid_body", X0, seed=4)
    w = body_rates(traj)
    assert np.ptp(w[:, 0]) > 0.1 and np.ptp(w[:, 1]) > 0.1          # the inputs do act
    np.testing.assert_allclose(w[:, 2], w[0, 2], rtol=1e-9)         # w_z does not move
    assert np.ptp(traj[:, 11]) > 0.05                               # ... while yaw_dot does
    traj = _simulate_random_thrust(unequal, "rigid_body", X0, seed=4)
    assert np.ptp(body_rates(traj)[:, 2]) > 1e-2                    # J_x != J_y: not conserved


def test_paper_yaw_is_autonomous_in_simulation(flat):
    traj = _simulate_random_thrust(flat, "paper", X0, seed=5)
    np.testing.assert_allclose(traj[:, 11], X0[11], rtol=1e-12)
    t = np.linspace(0, 0.01, traj.shape[0])
    np.testing.assert_allclose(traj[:, 10], X0[10] + X0[11] * t, rtol=1e-9)
    assert np.ptp(traj[:, 7]) > 0.1


# ---------------------------------------------------------------- command line

@pytest.mark.parametrize("model, rank, missing", [("paper", 10, ["yaw", "yaw_dot"]),
                                                  ("rigid_body", 11, ["yaw_dot"])])
def test_cli_lie_json(cli, model, rank, missing):
    res = cli("lie", "paper-ehdav", "--set", "alpha=0", "--model", model, "--json")
    assert res.returncode == 1, res.stderr         # a check whose answer is no: not accessible (JSON still on stdout)
    data = json.loads(res.stdout)
    assert data["accessibility_rank"] == rank and data["n_states"] == 12
    assert data["missing_states"] == missing
    assert data["first_depth"]["yaw_dot"] is None and data["first_depth"]["z_dot"] == 0
    assert data["depth"] == 4 and data["rank_by_depth"] == {"0": 3, "1": 6, "2": 8, "3": rank, "4": rank}
    assert data["first_depth"]["yaw"] == (None if model == "paper" else 3)
    for key in ("brackets", "rank_tolerance", "conserved", "missing_directions", "rank_by_depth"):
        assert key in data
    assert data["conserved"] and data["conserved"][0]["explains"]


def test_cli_lie_text_and_state(cli):
    res = cli("lie", "paper-ehdav", "--set", "alpha=0", "--set", "J1=8e-10", "--model", "rigid_body",
              "--depth", "4", "--state", "roll=5*deg")
    assert res.returncode == 0, res.stderr
    assert "rank 12 of 12" in res.stdout and "roll=0.08727" in res.stdout


def test_cli_lie_depth_zero(cli):
    res = cli("lie", "paper-ehdav", "--set", "alpha=0", "--depth", "0", "--json")
    assert res.returncode == 1, res.stderr
    data = json.loads(res.stdout)
    assert data["depth"] == 0 and data["accessibility_rank"] == 3 and data["rank_by_depth"] == {"0": 3}
    assert [b["bracket"] for b in data["brackets"]] == ["g1", "g2", "g3"]
    assert all(b["depth"] == 0 for b in data["brackets"])


@pytest.mark.parametrize("args, pattern", [
    (["--depth", "-1"], "--depth must be from 0 to 5"),
    (["--depth", "6"], "--depth must be from 0 to 5"),
    (["--depth", "two"], "invalid int value"),
    (["--state", "spin=1"], "unknown state 'spin'"),
    (["--state", "roll"], "NAME=VALUE"),
    (["--rtol", "5"], "--rtol"),
])
def test_cli_lie_bad_input(cli, args, pattern):
    res = cli("lie", "paper-ehdav", *args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and pattern in lines[0] and "Traceback" not in res.stderr


def test_bracket_count_is_estimated_before_any_work():
    from ionocraft.analysis.lyndon import lyndon_count
    from ionocraft.errors import WorkTooLargeError

    for q, n in [(2, 1), (3, 6), (5, 5), (7, 6)]:
        assert lyndon_count(q, n) == len(lyndon_brackets(q, n))
    many = {"name": "many", "mass": 1.0, "inertia": [0.1, 0.1, 0.2],
            "thruster": [{"position": [0.5 * np.cos(a), 0.5 * np.sin(a), 0.0], "direction": [0, 0, 1],
                          "reaction_torque": 0.01 * (-1) ** k, "max_thrust": 10.0}
                         for k, a in enumerate(np.linspace(0, 2 * np.pi, 16, endpoint=False))]}
    from ionocraft.model.vehicle import vehicle_from_spec

    with pytest.raises(WorkTooLargeError, match=r"Lie brackets of 17 fields up to depth 5 is estimated to take"):
        accessibility(vehicle_from_spec(many), depth=5)


@pytest.mark.parametrize("args, status", [
    (["paper-ehdav"], 0),                                                   # accessible
    (["paper-ehdav", "--set", "alpha=0"], 1),                               # not accessible
    (["paper-ehdav", "--stlc"], 0),                                         # STLC: yes
    (["paper-ehdav", "--set", "alpha=0", "--model", "rigid_body", "--stlc"], 1),   # STLC: no
    (["--system", "examples/systems/square-drift.toml", "--stlc"], 1),      # accessible, but STLC: no
    (["--system", "examples/systems/cube-drift.toml", "--stlc", "--depth", "2"], 1),   # undecided
    (["--system", "examples/systems/cube-drift.toml", "--stlc"], 0),
])
def test_lie_is_a_check_its_exit_status_is_the_answer(cli, args, status):
    """Issue 28 item 9: lie exits 1 when the answer is not yes (as observe, size, authority), 0 when it is."""
    res = cli("lie", *args)
    assert res.returncode == status, res.stderr
    assert res.stdout and not res.stderr.strip()
    res = cli("lie", *args, "--json")
    assert res.returncode == status and json.loads(res.stdout)["accessibility_rank"] > 0
