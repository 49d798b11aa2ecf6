"""Which design to build (issue 15, part 1): optimization over vehicle parameters and Pareto fronts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ionocraft.analysis.tilt import tilt_sweep
from ionocraft.errors import ParameterError
from ionocraft.model.thruster import corona_voltage, electrics_arrays
from ionocraft.model.vehicle import load_vehicle
from ionocraft.sweep.optimize import DesignProblem, optimize_design, pareto_front, parse_bounds, parse_constraint


@pytest.mark.parametrize("thrust_to_weight", [1.5, 3.0])
def test_the_optimizer_finds_the_tilt_that_ionocraft_tilt_finds(thrust_to_weight):
    """Berkeley preset, max_voltage set for the thrust-to-weight: differential evolution + polish = the tilt
    sweep's refined argmax of the ACAI (an independent route: a grid and bounded Brent)."""
    v = load_vehicle("berkeley-2018")
    e = electrics_arrays(v)
    vmax = corona_voltage(thrust_to_weight * v.weight / 4, e.townsend_C[0], e.onset_voltage[0],
                          e.thrust_per_current[0])
    w = v.with_parameters({"max_voltage": float(vmax)})
    best = optimize_design(w, {"alpha": (0.0, np.radians(80))}, "acai", constraints=["controllability_rank>=12"])
    sweep = tilt_sweep(w, horizon=None)
    assert best.feasible and best.constraints[0]["value"] == 12
    assert best.parameters["alpha"] == pytest.approx(sweep.best_alpha, abs=1e-7)     # tilt's Brent: xatol 5e-8
    assert best.value == pytest.approx(sweep.best_acai, rel=1e-8)
    assert best.value >= sweep.best_acai * (1 - 1e-12)
    assert best.set_line() == f"--set alpha={best.parameters['alpha']:.10g}"
    assert best.provenance["settings"]["constraints"] == ["controllability_rank>=12"]


@pytest.mark.slow
def test_a_pareto_front_is_not_dominated_by_any_design_of_a_dense_grid():
    """ACAI against the hover power factor over alpha: every front point is non-dominated against 2001 designs
    evaluated directly, and the front trades one for the other monotonically."""
    v = load_vehicle("paper-ehdav")
    front = pareto_front(v, {"alpha": (0.0, 1.2)}, [("acai", "max"), ("hover_power_factor", "min")], n_points=4)
    assert len(front.points) >= 3
    acai = np.array([p.metrics["acai"] for p in front.points])
    power = np.array([p.metrics["hover_power_factor"] for p in front.points])
    assert np.all(np.diff(power) > 0) and np.all(np.diff(acai) > 0)
    grid = np.linspace(0.0, 1.2, 2001)[:, None]
    cols, ok = DesignProblem(v, {"alpha": (0.0, 1.2)}, ["acai", "hover_power_factor"], "paper").evaluate(grid)
    for a, p in zip(acai, power):
        better = (cols["acai"] > a * (1 + 1e-7)) & (cols["hover_power_factor"] < p * (1 - 1e-9))
        assert not better.any()
    # the end with most ACAI is the single-objective optimum
    single = optimize_design(v, {"alpha": (0.0, 1.2)}, "acai")
    assert acai[-1] == pytest.approx(single.value, rel=1e-9)


def test_parsing_and_bad_input():
    v = load_vehicle("paper-ehdav")
    assert parse_bounds(v, ["alpha=0:10*deg"]) == {"alpha": (0.0, np.radians(10))}
    assert parse_constraint("hover_feasible") == ("hover_feasible", 1.0, 1.0, "hover_feasible")
    assert parse_constraint("hover_margin < 1e-4")[1:3] == (-np.inf, 1e-4)
    cases = [
        (lambda: parse_bounds(v, ["nope=0:1"]), "unknown parameter 'nope'"),
        (lambda: parse_bounds(v, ["alpha=1:0"]), "needs finite LO < HI"),
        (lambda: parse_bounds(v, ["alpha=0:__import__('os')"]), "numbers or arithmetic expressions"),
        (lambda: parse_bounds(v, ["mass"]), "give a range, --vary mass=LO:HI"),
        (lambda: parse_bounds(v, []), "nothing to optimize"),
        (lambda: parse_constraint("acai >> 3"), "is not a number"),
        (lambda: parse_constraint("acai ~ 3"), "expected COLUMN OP VALUE"),
        (lambda: optimize_design(v, {"alpha": (0, 1)}, "not_a_metric"), "unknown metric column 'not_a_metric'"),
        (lambda: optimize_design(v, {"alpha": (0, 1)}, "gramian"), "unknown metric column 'gramian'; columns are: "
                                                                   "acai, acai_relative"),
        (lambda: parse_bounds(v, ["alpha=0:2"]), "alpha must stay strictly between -1.5708 and 1.5708"),
        (lambda: parse_bounds(v, ["mass=-1:1"]), "mass must stay strictly between 0 and inf"),
        (lambda: optimize_design(v, {"alpha": (0, 1)}, "acai", constraints=["acai>=1"], maxiter=5),
         "no design within the bounds satisfies acai>=1"),
        (lambda: optimize_design(v, {"alpha": (0, 1)}, "acai", sense="up"), "sense must be 'max' or 'min'"),
        (lambda: pareto_front(v, {"alpha": (0, 1)}, [("acai", "max")]), "exactly two objectives"),
    ]
    for call, text in cases:
        with pytest.raises(ParameterError, match=text.replace("(", r"\(").replace(")", r"\)")):
            call()


@pytest.mark.slow
def test_cli_design(tmp_path, cli):
    out = tmp_path / "best.png"
    res = cli("design", "paper-ehdav", "--vary", "alpha=0:1.2", "--maximize", "acai", "--constraint",
              "controllability_rank>=12", "--plot", str(out), "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert abs(d["parameters"]["alpha"] - 0.853606) < 1e-6 and d["plot"] == str(out) and out.stat().st_size > 0
    assert d["set"].startswith("--set alpha=0.8536") and d["provenance"]["kind"] == "design optimization"
    # (the text output of the same optimum, ending with its --set line: tests/test_docs.py)
    for args, msg in [(["--vary", "alpha=0:1.2"], "needs an objective"),
                      (["--vary", "alpha=0:1.2", "--maximize", "acai", "--minimize", "hover_power_factor",
                        "--minimize", "thrust_to_weight"], "one objective"),
                      (["--vary", "mass", "--maximize", "acai"], "give a range"),
                      (["--vary", "alpha=0:1.2", "--maximize", "acai", "--constraint", "acai>=1", "--maxiter", "5",
                        "--plot", str(tmp_path / "no.png")], "no design within the bounds")]:
        bad = cli("design", "paper-ehdav", *args)
        assert bad.returncode == 2 and msg in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "no.png").exists()


def test_peeks_law_in_any_units_and_every_route_of_the_evaluator():
    """V0 = E_c r ln(d / r), E_c = 31 kV/cm delta (1 + 0.308 / sqrt(delta r_cm)) computed in centimetres is the
    module's SI value; the float, array and symbolic routes of the vehicle-file expressions agree."""
    import sympy

    from ionocraft.model.corona import peek_onset_voltage
    from ionocraft.model.expressions import evaluate, evaluate_array

    r_cm, d_cm, delta = 25e-4, 0.05, 0.9
    field_v_per_cm = 31e3 * delta * (1 + 0.308 / np.sqrt(delta * r_cm))
    by_hand = field_v_per_cm * r_cm * np.log(d_cm / r_cm)
    assert peek_onset_voltage(25e-6, 500e-6, 0.9) == pytest.approx(by_hand, rel=1e-12)
    text = "peek_onset(r, 500e-6, 0.9)"
    assert evaluate(text, {"r": 25e-6}) == pytest.approx(by_hand, rel=1e-12)
    assert evaluate_array(text, {"r": np.array([25e-6, 10e-6])})[0] == pytest.approx(by_hand, rel=1e-12)
    assert float(evaluate(text, {"r": sympy.Rational(1, 40000)}, symbolic=True)) == pytest.approx(by_hand, rel=1e-12)


def test_a_battery_mass_budget_and_the_endurance_it_buys():
    """examples/berkeley-battery.toml: mass = airframe + supply + battery, onset by Peek's law; the endurance
    metric is battery energy over the power drawn, and its optimum under thrust-to-weight >= 1.5 sits on that
    constraint, the best of a dense grid."""
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "berkeley-battery.toml"
    v = load_vehicle(str(path))
    assert v.mass == pytest.approx(107e-6, rel=1e-12)
    assert v.parameters["onset_voltage"].value == pytest.approx(1662.33, abs=0.01)
    grid = np.linspace(1e-6, 250e-6, 2001)[:, None]
    cols, ok = DesignProblem(v, {"battery_mass": None}, ["hover_endurance", "hover_power", "thrust_to_weight"],
                             "paper").evaluate(grid)
    want = grid[:, 0] * 7.2e5 / (cols["hover_power"] / 0.8 + 0.01)
    np.testing.assert_allclose(cols["hover_endurance"], want, rtol=1e-12)
    best = optimize_design(v, {"battery_mass": (1e-6, 250e-6)}, "hover_endurance",
                           constraints=["thrust_to_weight>=1.5"])
    allowed = cols["thrust_to_weight"] >= 1.5
    assert best.metrics["thrust_to_weight"] == pytest.approx(1.5, rel=1e-6)
    assert best.value >= cols["hover_endurance"][allowed].max() * (1 - 1e-12)
    assert best.value == pytest.approx(23.33, rel=1e-3)
