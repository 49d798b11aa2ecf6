"""Sweep specs: grid and sample parsing, clear errors, the design table and its stable ids."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.errors import ParameterError
from ionocraft.sweep.spec import SweepSpec, parse_grid, parse_sample


def test_grid_forms():
    assert parse_grid("alpha=0:0.3:4").values == pytest.approx((0.0, 0.1, 0.2, 0.3))
    assert parse_grid("alpha = 0.3 : 0 : 4").values == pytest.approx((0.3, 0.2, 0.1, 0.0))   # descending
    assert parse_grid("alpha=-pi/4:pi/4:3").values == pytest.approx((-np.pi / 4, 0.0, np.pi / 4))
    assert parse_grid("alpha=10*deg:10*deg:1").values == pytest.approx((np.pi / 18,))
    assert parse_grid("arm=0.01,0.02, 3e-2").values == (0.01, 0.02, 0.03)
    assert parse_grid("arm=0.01").values == (0.01,)
    assert parse_grid("alpha=atan2(1, 1),0").values == pytest.approx((np.pi / 4, 0.0))


@pytest.mark.parametrize("text, pattern", [
    ("alpha", "expects NAME=START:STOP:COUNT"),
    ("=0:1:2", "is not a parameter name"),
    ("1alpha=0:1:2", "is not a parameter name"),
    ("alpha=", "nothing after '='"),
    ("alpha=0:1", "three fields"),
    ("alpha=0:1:2:3", "three fields"),
    ("alpha=0:x:3", "STOP: 'x' is not a number"),
    ("alpha=__import__('os'):1:3", "START"),
    ("alpha=0:1:0", "COUNT must be >= 1"),
    ("alpha=0:1:-2", "COUNT must be a whole number >= 1"),
    ("alpha=0:1:2.5", "COUNT must be a whole number >= 1"),
    ("alpha=0:1:1", "COUNT = 1 needs START = STOP"),
    ("alpha=0.2:0.2:3", "identical designs"),
    ("alpha=0.1,,0.2", "empty value"),
    ("alpha=0.1,0.1", "repeated"),
])
def test_grid_errors(text, pattern):
    with pytest.raises(ParameterError, match=pattern.replace("(", r"\(").replace("*", r"\*")) as info:
        parse_grid(text)
    assert "\n" not in str(info.value)


def test_sample_forms():
    s = parse_sample("mass=normal(67e-6, 2e-6)")
    assert (s.distribution, s.arguments) == ("normal", (67e-6, 2e-6))
    s = parse_sample("alpha = uniform(-10*deg, atan2(1, 2))")
    assert s.arguments == pytest.approx((-np.pi / 18, np.arctan2(1, 2)))


@pytest.mark.parametrize("text, pattern", [
    ("mass=gauss(1, 2)", "unknown distribution 'gauss'"),
    ("mass=normal(1)", "normal takes 2 arguments (mean, std), got 1"),
    ("mass=uniform(1, 2, 3)", "uniform takes 2 arguments (lo, hi), got 3"),
    ("mass=uniform()", "got 0"),
    ("mass=uniform(2, 1)", "needs lo < hi"),
    ("mass=uniform(1, 1)", "needs lo < hi"),
    ("mass=normal(1, 0)", "needs std > 0"),
    ("mass=normal(1, -1)", "needs std > 0"),
    ("mass=normal(a, 1)", "mean: 'a' is not a number"),
    ("mass=0.1", "expected NAME=uniform"),
    ("mass=normal(1, 2", "expected NAME=uniform"),
    ("mass=__import__('os').system('x')", "unknown distribution '__import__'"),
])
def test_sample_errors(text, pattern):
    with pytest.raises(ParameterError, match=pattern.replace("(", r"\(").replace(")", r"\)")):
        parse_sample(text)


def test_grid_times_samples_order_and_ids():
    spec = SweepSpec.from_strings(grids=["alpha=0:0.2:3", "arm=0.01,0.02"],
                                  samples=["mass=normal(67e-6, 2e-6)", "J3=uniform(1e-9, 2e-9)"],
                                  n_samples=5, seed=7)
    assert spec.n_designs == 3 * 2 * 5 and spec.grid_shape == (3, 2)
    assert spec.parameter_names == ["alpha", "arm", "mass", "J3"]
    table = spec.design_values(np.arange(spec.n_designs))
    # id = grid_index * N + draw; the last grid axis varies fastest; every grid point gets the same draws
    assert table[:, 0].tolist() == pytest.approx(np.repeat([0.0, 0.1, 0.2], 10).tolist())
    assert table[:, 1].tolist() == pytest.approx(np.tile(np.repeat([0.01, 0.02], 5), 3).tolist())
    draws = table[:5, 2:]
    for g in range(6):
        assert np.array_equal(table[5 * g:5 * g + 5, 2:], draws)
    rng = np.random.default_rng(7)
    assert np.array_equal(draws[:, 0], rng.normal(67e-6, 2e-6, 5))
    assert np.array_equal(draws[:, 1], rng.uniform(1e-9, 2e-9, 5))
    # stable: the same spec gives the same designs; another seed other draws
    again = SweepSpec.from_strings(grids=["alpha=0:0.2:3", "arm=0.01,0.02"],
                                   samples=["mass=normal(67e-6, 2e-6)", "J3=uniform(1e-9, 2e-9)"],
                                   n_samples=5, seed=7)
    assert np.array_equal(again.design_values([3, 29, 11]), table[[3, 29, 11]])
    other = SweepSpec.from_strings(samples=["mass=normal(67e-6, 2e-6)"], n_samples=5, seed=8)
    assert not np.array_equal(other.draws[:, 0], draws[:, 0])
    assert "30 designs" in spec.describe() and spec.to_dict()["n_designs"] == 30


def test_spec_without_axes_is_one_design():
    spec = SweepSpec.from_strings()
    assert spec.n_designs == 1 and spec.design_values([0]).shape == (1, 0)


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(grids=["alpha=0:1:3", "alpha=0,1"]), r"^--grid alpha given twice \(0:1:3, 0,1\): give each parameter once$"),
    (dict(samples=["mass=uniform(1, 2)", "mass=normal(1, 0.1)"], n_samples=3),
     r"--sample mass given twice \(uniform\(1, 2\), normal\(1, 0.1\)\)"),
    (dict(grids=["alpha=0:1:3"], samples=["alpha=uniform(0, 1)"], n_samples=3), "both gridded and sampled"),
    (dict(samples=["mass=uniform(1, 2)"]), "needs --samples N"),
    (dict(samples=["mass=uniform(1, 2)"], n_samples=0), "--samples must be a whole number >= 1"),
    (dict(grids=["alpha=0:1:3"], n_samples=4), "--samples needs at least one --sample"),
    (dict(samples=["mass=uniform(1, 2)"], n_samples=3, seed=-1), "--seed"),
    (dict(grids=["a=0:1:100000", "b=0:1:100000", "c=0:1:10"]), "at most"),
])
def test_spec_errors(kwargs, pattern):
    with pytest.raises(ParameterError, match=pattern):
        SweepSpec.from_strings(**kwargs)


def test_design_ids_out_of_range():
    spec = SweepSpec.from_strings(grids=["alpha=0:1:3"])
    with pytest.raises(ParameterError, match=r"\[0, 3\)"):
        spec.design_values([3])
