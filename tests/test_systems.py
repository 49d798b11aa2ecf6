"""Control-affine system files, small-time local controllability (STLC), and the verdicts for the paper's vehicles."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
import sympy as sp

from ionocraft.analysis import stlc as stlc_module
from ionocraft.analysis.lie import accessibility
from ionocraft.analysis.systems import control_affine_system, load_system, system_accessibility
from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle

SYSTEMS = sorted((pathlib.Path(__file__).resolve().parents[1] / "examples" / "systems").glob("*.toml"))


def test_the_example_systems_are_there():
    names = {p.stem for p in SYSTEMS}
    assert {"double-integrator", "square-drift", "cube-drift", "brockett", "unicycle"} <= names
    assert len(names) >= 7


@pytest.mark.parametrize("path", SYSTEMS, ids=lambda p: p.stem)
def test_textbook_systems_get_their_published_answer(path):
    system = load_system(path)
    assert system.source and system.published_stlc in ("yes", "no"), "each file states its source and answer"
    res = system_accessibility(system, depth=4, stlc=True)
    assert res.rank == system.n_states
    assert res.stlc == system.published_stlc, res.stlc_reason


@pytest.mark.parametrize("name, condition, bracket", [
    ("double-integrator", "linear", None),
    ("square-drift", "sussmann_1983", "[g1, [f, g1]]"),
    ("cube-drift", "sussmann", None),
    ("brockett", "chow", None),
    ("unicycle", "chow", None),
    ("kinematic-car", "chow", None),
    ("rigid-body-two-torques", "sussmann", None),
])
def test_the_condition_that_decides(name, condition, bracket):
    res = system_accessibility(load_system(next(p for p in SYSTEMS if p.stem == name)), depth=4, stlc=True)
    assert res.stlc_condition == condition
    if bracket:
        assert res.stlc_bracket == bracket and bracket in res.stlc_reason


def test_symbolic_brackets_equal_finite_differences():
    """[X, Y] = (dY/dx) X - (dX/dx) Y of the SymPy route against central differences, at a generic point."""
    system = load_system(next(p for p in SYSTEMS if p.stem == "rigid-body-two-torques"))
    x = sp.Matrix(system.symbols)
    f, g = system.drift, system.inputs[0]
    exact = (g.jacobian(x) * f - f.jacobian(x) * g)
    point = np.array([0.3, -0.7, 0.2])
    subs = dict(zip(system.symbols, point))
    value = np.array([float(e.subs(subs)) for e in exact])
    F = sp.lambdify(system.symbols, list(f))
    G = sp.lambdify(system.symbols, list(g))

    def jac(fn, p, h=1e-6):
        return np.column_stack([(np.array(fn(*(p + h * e))) - np.array(fn(*(p - h * e)))) / (2 * h)
                                for e in np.eye(3)])

    fd = jac(G, point) @ np.array(F(*point)) - jac(F, point) @ np.array(G(*point))
    np.testing.assert_allclose(value, fd, rtol=1e-7, atol=1e-9)


def test_python_api_takes_sympy_expressions_and_the_point():
    x1, x2 = sp.symbols("x1 x2")
    square = control_affine_system([x1, x2], [0, x1 ** 2], [[1, 0]], name="square")
    res = system_accessibility(square, depth=3, stlc=True)
    assert (res.rank, res.stlc, res.stlc_condition) == (2, "no", "sussmann_1983")
    # away from an equilibrium the question is not asked: undecided, with the reason
    moved = control_affine_system([x1, x2], [0, x1 ** 2], [[1, 0]], point={"x1": 0.5})
    res = system_accessibility(moved, depth=3, stlc=True)
    assert res.stlc == "undecided" and res.stlc_condition == "not_equilibrium"
    # an uncontrollable linear system is not accessible: nothing moves x2, a definite no (issue 28 item 8)
    res = system_accessibility(control_affine_system([x1, x2], [0, 0], [[1, 0]]), depth=3, stlc=True)
    assert res.rank == 1 and res.missing_states == ["x2"] and res.stlc == "no"
    assert res.stlc_condition == "not_accessible" and "nothing moves x2" in res.stlc_reason


def test_with_values_changes_parameters_and_point():
    car = load_system(next(p for p in SYSTEMS if p.stem == "kinematic-car"))
    moved = car.with_values(parameters={"l": "0.5"}, point={"heading": "pi/4"})
    assert moved.parameters == {"l": 0.5} and moved.point[3] == pytest.approx(np.pi / 4)
    with pytest.raises(ParameterError, match="unknown parameter 'q'"):
        car.with_values(parameters={"q": 1})


def test_the_symmetrized_bad_brackets_are_zero_up_to_a_relative_tolerance(monkeypatch):
    """Issue 28 item 7: the bad brackets [[f, g_i], g_i] of the flat vehicle with unequal inertias point
    along x_dot / y_dot, opposite thrusters opposite: their sum over the input permutations is zero, up to a
    rounding leftover of ~3.7e-4 against terms of 3.7e11-5.3e11.  An exact test rejected theta = 1."""
    vehicle = load_vehicle("paper-ehdav", {"alpha": 0.0, "J1": 8e-10})
    res = accessibility(vehicle, model="rigid_body", depth=4, stlc=True)
    assert res.rank == 12 and res.stlc == "yes" and res.stlc_verdict.theta == 1.0
    sym = res.to_dict()["stlc_symmetrization"]
    assert sym["tolerance"] == res.rtol and sym["theta"] == 1.0 and sym["n_zero"] == 4
    assert sym["leftover_bracket"] == "[[f, g1], g1]" and 0 < sym["leftover_abs"] < 1e-2
    assert 5e11 < sym["largest_term"] < 6e11 and sym["leftover"] < 1e-14
    for theta in (0.5, 0.75):       # every theta of (0, 1] certifies it
        monkeypatch.setattr(stlc_module, "_thetas", lambda degrees, theta=theta: [theta])
        res = accessibility(vehicle, model="rigid_body", depth=4, stlc=True)
        assert res.stlc == "yes" and res.stlc_verdict.theta == theta


def test_a_symmetrized_bad_bracket_above_the_tolerance_is_not_zero():
    """The tolerance is relative to the terms: a sum that does not cancel still fails Sussmann's test."""
    x1, x2 = sp.symbols("x1 x2")
    res = system_accessibility(control_affine_system([x1, x2], [0, x1**2], [[1, 0]]), depth=3, stlc=True)
    assert res.stlc == "no"
    x1, x2, x3 = sp.symbols("x1 x2 x3")
    system = control_affine_system([x1, x2, x3], [0, x1**2 + x2**2, 0], [[1, 0, 0], [0, 1, 0]])
    res = system_accessibility(system, depth=3, stlc=True)
    assert res.stlc != "yes", res.stlc_reason


@pytest.mark.parametrize("overrides, model, verdict, condition", [
    ({"alpha": 0.3}, "paper", "yes", "linear"),
    ({"alpha": 0.3}, "rigid_body", "yes", "linear"),
    ({"alpha": 0.0}, "paper", "no", "not_accessible"),
    ({"alpha": 0.0}, "rigid_body", "no", "not_accessible"),
    ({"alpha": 0.0, "J1": 8e-10}, "paper", "no", "not_accessible"),
    ({"alpha": 0.0, "J1": 8e-10}, "rigid_body", "yes", "sussmann"),
])
def test_paper_vehicles(overrides, model, verdict, condition):
    res = accessibility(load_vehicle("paper-ehdav", overrides), model=model, depth=4, stlc=True)
    assert (res.stlc, res.stlc_verdict.condition) == (verdict, condition)
    d = res.to_dict()
    assert d["stlc"] == verdict and d["stlc_reason"] == res.stlc_reason and d["depth"] == 4


def test_a_shallow_depth_is_undecided_not_wrong():
    res = system_accessibility(load_system(next(p for p in SYSTEMS if p.stem == "cube-drift")), depth=2, stlc=True)
    assert res.rank == 1 and res.stlc == "undecided"


FROZEN_STATE = """name = "x1' = u, x2' = x1^3, x3' = 0"
states = ["x1", "x2", "x3"]
drift = ["0", "x1**3", "0"]
inputs = [["1", "0", "0"]]
"""


def test_a_state_nothing_moves_is_a_definite_no(cli, tmp_path):
    """Issue 28 item 8: x3' is zero in the drift and in every input field, so every bracket's x3 component
    is zero: not accessible, not STLC (was "undecided: deeper brackets may add directions")."""
    path = tmp_path / "frozen.toml"
    path.write_text(FROZEN_STATE)
    res = system_accessibility(load_system(path), depth=4, stlc=True)
    assert (res.rank, res.stlc, res.stlc_condition) == (2, "no", "not_accessible")
    assert "x3' is identically zero in the drift and in every input field" in res.stlc_reason
    assert [(q.name, q.kind) for q in res.conserved] == [("x3", "conserved")]
    r = cli("lie", "--system", path, "--stlc", "--json")
    assert r.returncode == 1, r.stderr
    d = json.loads(r.stdout)
    assert d["stlc"] == "no" and d["conserved"][0]["name"] == "x3" and d["accessible"] is False


def test_first_integrals_and_autonomous_states_of_a_system_answer_no():
    x1, x2, x3 = sp.symbols("x1 x2 x3")
    # x1 + x3 is a first integral of the drift and of the input field
    system = control_affine_system([x1, x2, x3], [-x3, x1**3, x3], [[1, 0, -1]])
    res = system_accessibility(system, depth=4, stlc=True)
    assert res.stlc == "no" and res.stlc_condition == "not_accessible"
    (q,) = res.conserved
    assert q.kind == "conserved" and q.expression == "x1 + x3" and "first integral" in res.stlc_reason
    # no input moves (x2, x3), whose drift depends on them only: they evolve on their own
    system = control_affine_system([x1, x2, x3], [x2, x3, -x2], [[1, 0, 0]])
    res = system_accessibility(system, depth=3, stlc=True)
    assert res.stlc == "no" and {(q.name, q.kind) for q in res.conserved} == {("x2", "autonomous"),
                                                                              ("x3", "autonomous")}
    # an accessible system has none, and the examples keep their answers (test_textbook_systems...)
    assert system_accessibility(control_affine_system([x1, x2], [x2, 0], [[0, 1]]), stlc=True).conserved == []


def test_cli_json_keys(cli, tmp_path):
    path = next(p for p in SYSTEMS if p.stem == "square-drift")
    r = cli("lie", "--system", path, "--stlc", "--depth", "3", "--json")
    assert r.returncode == 1, r.stderr      # a check: STLC no
    d = json.loads(r.stdout)
    for key in ("accessibility_rank", "n_states", "missing_states", "stlc", "stlc_reason", "depth"):
        assert key in d
    assert (d["accessibility_rank"], d["n_states"], d["stlc"], d["depth"], d["published_stlc"]) == (2, 2, "no", 3, "no")


@pytest.mark.parametrize("text, message", [
    ('states=["a"]\ndrift=["b"]\ninputs=[["1"]]\n', "unknown name 'b'"),
    ('states=["a"]\ndrift=["0"]\n', "missing 'inputs'"),
    ('states=["a"\n', "not valid TOML"),
    ('states=["a","b"]\ndrift=["0"]\ninputs=[["1","0"]]\n', "drift has 1 entries; the system has 2 states"),
    ('states=["a"]\ndrift=["0"]\ninputs=[["1"]]\nfoo=1\n', "unknown key(s) foo"),
    ('states=["a"]\ndrift=["log(a)"]\ninputs=[["1"]]\n', "not finite and real at the point"),
    ('states=["a"]\ndrift=["__import__(1)"]\ninputs=[["1"]]\n', "drift[1]"),
    ('states=["sin"]\ndrift=["0"]\ninputs=[["1"]]\n', "function or constant"),
    ('states=["a", "a"]\ndrift=["0", "0"]\ninputs=[["1", "0"]]\n', "used twice"),
    ('states=["a"]\ndrift=["0"]\ninputs=[["1"]]\n[point]\nb = 1\n', "unknown state 'b'"),
    ('states=["a"]\ndrift=["0"]\ninputs=[["1"]]\npublished_stlc = "maybe"\n', "published_stlc"),
])
def test_bad_system_files_get_one_line_and_exit_2(cli, tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParameterError) as info:
        load_system(path)
    assert message in str(info.value) and "\n" not in str(info.value)
    r = cli("lie", "--system", path)
    assert r.returncode == 2 and r.stdout == "" and message in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_cli_refuses_mixed_arguments(cli):
    path = next(p for p in SYSTEMS if p.stem == "square-drift")
    for args, message in ((("paper-ehdav", "--system", path), "not both"), (("--system", path, "--model", "rigid_body"),
                          "--model applies to vehicles"), ((), "give a VEHICLE"),
                          (("--system", path, "--set", "q=1"), "unknown parameter 'q'"),
                          (("--system", path, "--state", "x9=1"), "unknown state 'x9'")):
        r = cli("lie", *args)
        assert r.returncode == 2 and message in r.stderr, (args, r.stderr)
