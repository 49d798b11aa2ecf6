"""Best tilt: the EHDAV sweep against closed forms, and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from ionocraft.analysis.tilt import parse_range, plot_tilt_sweep, tilt_sweep
from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle


def closed_form_acai(alpha, k, mg=67e-6 * 9.81, l=0.01):
    """EHDAV ACAI (SI): min(mg, 4Kc - mg) / sqrt(1 + (4 + cot^2 a) / l^2) when hover is feasible."""
    c = np.cos(alpha)
    lift = 4 * k * c
    if lift < mg:
        return lift - mg
    return min(mg, lift - mg) / np.sqrt(1 + (4 + 1 / np.tan(alpha) ** 2) / l ** 2)


def closed_form_best(k):
    limit = np.arccos(67e-6 * 9.81 / (4 * k))
    res = minimize_scalar(lambda a: -closed_form_acai(a, k), bounds=(1e-3, limit), method="bounded",
                          options={"xatol": 1e-10})
    return res.x


@pytest.fixture(scope="module")
def sweeps():
    out = {}
    for k in (0.3e-3, 0.5e-3, 0.75e-3):
        out[k] = tilt_sweep(load_vehicle("paper-ehdav", {"max_thrust": k}), np.radians(np.arange(0, 81, 2.0)),
                            horizon=1.0)
    return out


def test_sweep_matches_closed_forms(sweeps):
    for k, s in sweeps.items():
        expected = [closed_form_acai(a, k) if a > 0 else 0.0 for a in s.alpha]
        np.testing.assert_allclose(s.acai, expected, rtol=1e-9, atol=1e-18)
        ok = s.hover_feasible
        np.testing.assert_allclose(s.hover_power_factor[ok], 1 / np.cos(s.alpha[ok]), rtol=1e-9)
        assert np.all(np.isnan(s.hover_power_factor[~ok]))
        # hover is feasible exactly where 4 K cos(alpha) >= m g
        np.testing.assert_array_equal(ok, 4 * k * np.cos(s.alpha) >= 67e-6 * 9.81)


def test_acai_zero_at_zero_tilt_and_falls_to_zero_at_the_hover_limit(sweeps):
    for k, s in sweeps.items():
        assert s.acai[0] == 0.0 and not s.positively_controllable[0] and s.controllability_rank[0] == 10
        assert s.acai[1] > 0 and s.positively_controllable[1]
        last = int(np.nonzero(s.hover_feasible)[0].max())
        assert s.acai[last] > 0 and s.acai[last + 1] < 0
        assert not s.positively_controllable[last + 1]
        # positive controllability is exactly ACAI > 0 (with rank 12) along the sweep
        np.testing.assert_array_equal(s.positively_controllable, s.acai_positive & (s.controllability_rank == 12))
        # the yaw authority vanishes at alpha = 0 and grows with the tilt at first
        assert s.yaw_torque_authority[0] == 0.0 and s.yaw_torque_authority[3] > s.yaw_torque_authority[1] > 0


def test_best_tilt_changes_with_thrust_to_weight(sweeps):
    best = {}
    for k, s in sweeps.items():
        assert np.isclose(s.best_alpha, closed_form_best(k), atol=1e-5)
        assert np.isclose(s.best_acai, closed_form_acai(s.best_alpha, k), rtol=1e-9)
        best[k] = s.best_alpha
    assert best[0.3e-3] < best[0.5e-3] < best[0.75e-3]
    # with thrust to spare the optimum sits where lift and torque limits meet: cos(alpha) = m g / (2 K)
    assert np.isclose(best[0.5e-3], np.arccos(67e-6 * 9.81 / (2 * 0.5e-3)), atol=1e-5)
    assert np.isclose(np.degrees(best[0.3e-3]), 26.3, atol=0.1)


def test_gramian_measures_along_the_sweep(sweeps):
    s = sweeps[0.5e-3]
    assert s.gramian_min_eigenvalue[0] == 0.0 and s.gramian_log_det[0] == -np.inf
    ok = s.hover_feasible & (s.alpha > 0)
    assert np.all(s.gramian_min_eigenvalue[ok] > 0) and np.all(np.isfinite(s.gramian_log_det[ok]))
    assert np.all(np.isnan(s.gramian_trace[~s.hover_feasible]))


def test_sweep_needs_a_tilt_parameter():
    with pytest.raises(ParameterError, match="no parameter 'alpha'"):
        tilt_sweep(load_vehicle("paper-quadcopter"))
    with pytest.raises(ParameterError, match="out of range"):
        tilt_sweep(load_vehicle("paper-ehdav"), [0.0, 2.0])


@pytest.mark.parametrize("text, pattern", [
    ("0:1", "START:STOP:COUNT"), ("0:1:1", ">= 2"), ("0:1:x", "integer"), ("1:0:5", "greater"),
    ("a:1:3", "a:1:3"), ("0:1:2:3", "START:STOP:COUNT"),
])
def test_bad_range(text, pattern):
    with pytest.raises(ParameterError, match=pattern):
        parse_range(text)


def test_plot(tmp_path, sweeps):
    path = plot_tilt_sweep(sweeps[0.5e-3], tmp_path / "tilt.png")
    data = open(path, "rb").read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20000
    assert [p.name for p in tmp_path.iterdir()] == ["tilt.png"]


def test_cli_tilt_json(cli, tmp_path):
    plot = tmp_path / "sweep.png"
    res = cli("tilt", "paper-ehdav", "--set", "max_thrust=0.3e-3", "--range", "0:80*deg:41", "--plot", plot,
              "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    for key in ("alpha", "acai", "best_alpha", "hover_feasible", "yaw_torque_authority", "hover_power_factor",
                "gramian_min_eigenvalue", "positively_controllable"):
        assert key in data
    assert len(data["alpha"]) == 41 and data["acai"][0] == 0.0
    assert np.isclose(data["best_alpha"], closed_form_best(0.3e-3), atol=1e-5)
    assert data["plot"] == str(plot) and plot.read_bytes()[:4] == b"\x89PNG"
    assert None in data["hover_power_factor"]          # infeasible tilts are null, not NaN


def test_cli_tilt_exit_status_says_whether_any_tilt_hovers(cli):
    assert cli("tilt", "paper-ehdav", "--range", "0:60*deg:4").returncode == 0
    res = cli("tilt", "paper-ehdav", "--set", "max_thrust=1e-4", "--range", "0:60*deg:4")
    assert res.returncode == 1 and "hover infeasible" in res.stdout
    assert cli("tilt", "paper-ehdav", "--parameter", "alpha", "--range", "0:60*deg:4").returncode == 0  # 0.1 name


def test_cli_tilt_text(cli):
    res = cli("tilt", "paper-ehdav", "--range", "0:60*deg:7")
    assert res.returncode == 0, res.stderr
    assert "best alpha (max ACAI, SI) = 0.85361 rad = 48.91 deg" in res.stdout


@pytest.mark.parametrize("args, pattern", [
    (["tilt", "paper-quadcopter"], "no parameter 'alpha'"),
    (["tilt", "paper-ehdav", "--range", "0:1"], "START:STOP:COUNT"),
    (["tilt", "paper-ehdav", "--range", "0:2:5"], "out of range"),
    (["tilt", "paper-ehdav", "--range", "0:1:3", "--plot", "{tmp}/afile/x.png"], "is a file, so the folder"),
    (["tilt", "paper-ehdav", "--range", "0:1:3", "--plot", "{tmp}/t.xyz"], "unsupported file type '.xyz'"),
    (["tilt", "paper-ehdav", "--tilt-parameter", "arm"], "is in m, not a tilt angle"),
    (["tilt", "examples/hexacopter.toml"], "no parameter 'alpha'"),
])
def test_cli_tilt_bad_input(cli, tmp_path, args, pattern):
    (tmp_path / "afile").write_text("")
    res = cli(*[a.format(tmp=tmp_path) for a in args])
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert pattern in lines[0]
