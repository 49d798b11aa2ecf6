"""Designs of experiments and sensitivity (issue 15, part 2): bounded and log-normal draws, Latin hypercube and
Sobol' sampling, Sobol' indices against a direct variance decomposition."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle
from ionocraft.sweep.optimize import DesignProblem
from ionocraft.sweep.sensitivity import sobol_sensitivity
from ionocraft.sweep.spec import SweepSpec, parse_sample


def test_bounded_and_lognormal_draws_stay_in_their_support():
    spec = SweepSpec.from_strings(samples=["mass=truncnormal(67e-6, 30e-6, 20e-6, 120e-6)",
                                           "arm=lognormal(0.01, 0.2)"], n_samples=4000, seed=3)
    mass, arm = spec.draws.T
    assert mass.min() >= 20e-6 and mass.max() <= 120e-6 and arm.min() > 0
    assert np.median(arm) == pytest.approx(0.01, rel=0.02)
    assert np.std(np.log(arm)) == pytest.approx(0.2, rel=0.05)
    for text, msg in [("mass=truncnormal(1, 1, 2, 1)", "needs lo < hi"), ("arm=lognormal(-1, 0.2)", "median > 0"),
                      ("arm=weibull(1, 2)", "unknown distribution 'weibull'")]:
        with pytest.raises(ParameterError, match=msg.replace("(", r"\(")):
            parse_sample(text)


@pytest.mark.parametrize("sampling", ["lhs", "sobol"])
def test_space_filling_samplings_cover_every_stratum(sampling):
    """A Latin hypercube puts one draw in each of the N strata of every parameter; a scrambled Sobol' sequence of
    N = 2^k too (it is a (0, m, 2) net per pair); both through the inverse CDF of each distribution."""
    n = 64
    spec = SweepSpec.from_strings(samples=["alpha=uniform(0, 0.8)", "mass=uniform(50e-6, 90e-6)"], n_samples=n,
                                  seed=1, sampling=sampling)
    for j, (lo, hi) in enumerate([(0, 0.8), (50e-6, 90e-6)]):
        strata = np.floor((spec.draws[:, j] - lo) / (hi - lo) * n).astype(int)
        assert sorted(strata) == list(range(n))
    assert spec.identity()["sampling"] == sampling and "sampling" not in SweepSpec.from_strings(
        samples=["alpha=uniform(0, 1)"], n_samples=4).identity()
    with pytest.raises(ParameterError, match="power of 2"):
        SweepSpec.from_strings(samples=["alpha=uniform(0, 1)"], n_samples=100, sampling="sobol")


def test_sobol_indices_agree_with_a_direct_variance_decomposition():
    """ACAI of the paper's ionocraft over alpha and max_thrust, uniform: S_1 = Var(E[Y|X_1]) / Var(Y) and
    S_T1 = E[Var(Y|X_2)] / Var(Y) from a 200 x 200 midpoint grid (an independent route) against SciPy's
    estimator on 2048 x 4 designs."""
    v = load_vehicle("paper-ehdav")
    lo, hi = np.array([0.1, 0.3e-3]), np.array([0.7, 0.6e-3])
    g = 200
    grid = [lo[k] + (np.arange(g) + 0.5) / g * (hi[k] - lo[k]) for k in range(2)]
    a, t = np.meshgrid(*grid, indexing="ij")
    cols, ok = DesignProblem(v, {"alpha": None, "max_thrust": None}, ["acai"], "paper").evaluate(
        np.column_stack([a.ravel(), t.ravel()]))
    y = cols["acai"].reshape(g, g)
    var = y.var()
    direct_first = [y.mean(axis=1).var() / var, y.mean(axis=0).var() / var]
    direct_total = [y.var(axis=0).mean() / var, y.var(axis=1).mean() / var]
    res = sobol_sensitivity(v, ["alpha=uniform(0.1, 0.7)", "max_thrust=uniform(0.3e-3, 0.6e-3)"], "acai", n=2048)
    np.testing.assert_allclose(res.first_order, direct_first, atol=0.04)
    np.testing.assert_allclose(res.total_order, direct_total, atol=0.04)
    assert np.all(res.first_order_interval[:, 0] <= res.first_order_interval[:, 1])
    assert res.provenance["settings"]["n"] == 2048


def test_sensitivity_bad_input_and_cli(cli, tmp_path):
    v = load_vehicle("paper-ehdav")
    for args, msg in [((["alpha=uniform(0, 1)"], "acai"), "at least two"),
                      ((["alpha=uniform(0, 1)", "alpha=uniform(0, 1)"], "acai"), "given twice"),
                      ((["alpha=uniform(0, 1)", "nope=uniform(0, 1)"], "acai"), "unknown parameter 'nope'"),
                      ((["alpha=uniform(0, 1)", "mass=uniform(-1e-5, 1e-4)"], "acai"), "have no value of acai")]:
        with pytest.raises(ParameterError, match=msg):
            sobol_sensitivity(v, *args, n=64)
    with pytest.raises(ParameterError, match="--uncertain 'alpha=uniform\\(1, 0\\)': uniform"):
        sobol_sensitivity(v, ["alpha=uniform(1, 0)", "arm=uniform(0.008, 0.012)"], "acai", n=64)
    with pytest.raises(ParameterError, match="power of 2"):
        sobol_sensitivity(v, ["alpha=uniform(0, 1)", "mass=uniform(5e-5, 8e-5)"], "acai", n=100)
    out = tmp_path / "s.png"
    res = cli("design", "paper-ehdav", "--sensitivity", "acai", "--uncertain", "alpha=uniform(0.1, 0.7)",
              "--uncertain", "arm=uniform(0.008, 0.012)", "--samples", "256", "--plot", str(out), "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert [p["name"] for p in d["parameters"]] == ["alpha", "arm"] and d["designs"] == 1024
    assert out.stat().st_size > 0
    bad = cli("design", "paper-ehdav", "--sensitivity", "acai", "--uncertain", "alpha=uniform(0.1, 0.7)",
              "--maximize", "acai")
    assert bad.returncode == 2 and "not --vary, --maximize" in bad.stderr


def test_sensitivity_through_the_sweep_engine_with_provenance_and_resume(tmp_path, cli):
    """--out runs the Saltelli designs through the sweep engine (worker processes here): the same indices as in
    process, a file with provenance, and --resume of the same run reads it; another seed is refused."""
    from ionocraft.sweep.storage import read_provenance

    v = load_vehicle("paper-ehdav")
    args = (["alpha=uniform(0.1, 0.7)", "arm=uniform(0.008, 0.012)"], "acai")
    here = sobol_sensitivity(v, *args, n=64)
    out = tmp_path / "s.csv"
    engine = sobol_sensitivity(v, *args, n=64, out=str(out), workers=2)
    np.testing.assert_array_equal(engine.first_order, here.first_order)
    np.testing.assert_array_equal(engine.total_order_interval, here.total_order_interval)
    prov = read_provenance(str(out))
    assert prov["kind"] == "sweep" and prov["settings"]["spec"]["sampling"] == "saltelli"
    assert prov["settings"]["spec"]["n_samples"] == 64 * 4
    again = cli("design", "paper-ehdav", "--sensitivity", "acai", "--uncertain", args[0][0], "--uncertain",
                args[0][1], "--samples", "64", "--out", str(out), "--resume", "--json")
    assert again.returncode == 0, again.stderr
    assert json.loads(again.stdout)["parameters"][0]["first_order"] == pytest.approx(here.first_order[0], abs=0)
    other = cli("design", "paper-ehdav", "--sensitivity", "acai", "--uncertain", args[0][0], "--uncertain",
                args[0][1], "--samples", "64", "--seed", "1", "--out", str(out), "--resume")
    assert other.returncode == 2 and len(other.stderr.strip().splitlines()) == 1
