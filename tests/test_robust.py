"""Robust choice (issue 15, part 3): a design under manufacturing spread, and a quantile objective."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle
from ionocraft.sweep.optimize import optimize_design
from ionocraft.sweep.robust import parse_spread, perturbations, robustness

SPREAD = ["alpha+=normal(0, 0.05)", "mass*=normal(1, 0.05)", "max_thrust*=normal(1, 0.05)"]


def test_the_hover_probability_is_the_share_that_eq_30_allows():
    """Paper EHDAV: hover needs m g / (4 cos alpha) <= max_thrust (eq. 30), counted on the same draws."""
    v = load_vehicle("paper-ehdav", {"max_thrust": 0.18e-3})
    spreads = ["mass*=truncnormal(1, 0.1, 0.5, 1.5)", "alpha+=normal(0, 0.05)", "max_thrust*=normal(1, 0.05)"]
    r = robustness(v, spreads, n=1024)
    d = perturbations([parse_spread(s) for s in spreads], 1024, 0)
    mass, alpha, thrust = v.mass * d[:, 0], v.parameters["alpha"].value + d[:, 1], 0.18e-3 * d[:, 2]
    share = np.mean(mass * v.gravity / (4 * np.cos(alpha)) <= thrust * (1 + 1e-9))
    assert 0.2 < share < 0.9 and r.probability_hover == pytest.approx(share, abs=1 / 1024)
    assert r.probability_controllable <= r.probability_hover


def test_a_quantile_objective_backs_off_from_the_nominal_kink():
    """The nominal ACAI optimum sits on a kink (a max of mins): under tilt, mass and thrust spread its 5 %
    quantile is lower than that of the robust optimum, whose value is the quantile robustness() reports."""
    v = load_vehicle("paper-ehdav")
    nominal = optimize_design(v, {"alpha": (0.0, 1.2)}, "acai")
    robust = optimize_design(v, {"alpha": (0.0, 1.2)}, "acai", spread=SPREAD, quantile=0.05)
    assert robust.parameters["alpha"] < nominal.parameters["alpha"] - 0.05
    at_robust = robustness(v.with_parameters(robust.parameters), SPREAD, n=256, metric="acai", quantiles=(0.05,))
    at_nominal = robustness(v.with_parameters(nominal.parameters), SPREAD, n=256, metric="acai", quantiles=(0.05,))
    assert robust.value == pytest.approx(at_robust.quantiles[0.05], rel=1e-12)
    assert at_robust.quantiles[0.05] > 1.1 * at_nominal.quantiles[0.05]
    assert robust.provenance["settings"]["robust"]["spread_samples"] == 256


def test_robust_bad_input_and_cli(cli):
    v = load_vehicle("paper-ehdav")
    for call, msg in [(lambda: parse_spread("alpha=normal(0, 1)"), "expected NAME\\+=DIST"),
                      (lambda: robustness(v, ["nope+=normal(0, 1)"]), "unknown parameter 'nope'"),
                      (lambda: robustness(v, SPREAD, n=100), "power of 2"),
                      (lambda: optimize_design(v, {"alpha": (0, 1)}, "acai", quantile=0.05), "needs both"),
                      (lambda: optimize_design(v, {"alpha": (0, 1)}, "acai", spread=SPREAD, quantile=0.7),
                       "must lie in \\(0, 0.5\\]")]:
        with pytest.raises(ParameterError, match=msg):
            call()
    res = cli("design", "paper-ehdav", "--spread", SPREAD[0], "--spread", SPREAD[1], "--metric", "acai", "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["n"] == 1024 and d["probability_controllable"] == 1.0 and d["provenance"]["kind"] == "robustness"
    bad = cli("design", "paper-ehdav", "--spread", SPREAD[0], "--quantile", "0.05")
    assert bad.returncode == 2 and "go with --vary" in bad.stderr
