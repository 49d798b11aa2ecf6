"""The hover closed loop as a linear system (ionocraft.control.loops) against theory and python-control."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ionocraft.control.loops import loop_analysis, loop_margins
from ionocraft.control.lqr import hover_lqr
from ionocraft.model.vehicle import load_vehicle


def _control_margins(a, b, k, j):
    import control

    others = [i for i in range(b.shape[1]) if i != j]
    loop = control.ss(a - b[:, others] @ k[others], b[:, [j]], k[[j]], 0)
    return control.stability_margins(loop, returnall=True)


@pytest.mark.parametrize("name, overrides, R", [
    ("paper-ehdav", None, None),
    ("paper-ehdav", {"alpha": "0.1"}, [1e8, 2e8, 1e8, 3e8]),       # not a scalar R: no 60 deg guarantee
    ("paper-quadcopter", None, None),
    ("examples/hexacopter.toml", None, None),
])
def test_phase_margin_and_crossover_equal_python_control(name, overrides, R):
    v = load_vehicle(name, overrides)
    loops = loop_analysis(v, R=R)
    for j, m in enumerate(loops.margins):
        gm, pm, sm, wpc, wgc, wms = _control_margins(loops.A, loops.B, loops.K, j)
        best = int(np.argmin(np.abs(pm)))
        assert m.phase_margin_deg == pytest.approx(pm[best], abs=1e-6)
        assert m.crossover_rad_s == pytest.approx(wgc[best], rel=1e-6)
        assert m.delay_margin_s == pytest.approx(min(np.radians(pm) / wgc), rel=1e-6)
        # the peak of |1 / (1 + L_j)| from the open loop on a dense grid (ours uses the closed loop)
        others = [i for i in range(loops.B.shape[1]) if i != j]
        a_j = loops.A - loops.B[:, others] @ loops.K[others]
        w = np.logspace(-1, 5, 6001)
        x = np.linalg.solve(1j * w[:, None, None] * np.eye(12) - a_j,
                            np.broadcast_to(loops.B[:, j].astype(complex), (w.size, 12))[..., None])[..., 0]
        dense = np.max(1 / np.abs(1 + x @ loops.K[j]))
        assert dense - 1e-12 <= m.peak_sensitivity <= dense * (1 + 1e-4)


@pytest.mark.parametrize("name", ["paper-ehdav", "paper-quadcopter", "examples/hexacopter.toml"])
def test_lqr_guarantees_hold_for_a_scalar_R(name):
    """R = r I: sigma_min(I + L) >= 1, so |S| <= 1, phase margin >= 60 deg, gains [1/2, inf) (Safonov-Athans)."""
    v = load_vehicle(name)
    m = v.n_thrusters
    loops = loop_analysis(v, R=np.full(m, 1e7))
    assert loops.stable and loops.input_peak_sensitivity <= 1 + 1e-9
    for margin in loops.margins:
        assert margin.phase_margin_deg >= 60 - 1e-9
        assert margin.gain_margin_down <= 0.5 and math.isinf(margin.gain_margin_up)
        assert margin.peak_sensitivity <= 1 + 1e-9


def test_input_sensitivity_peak_against_a_dense_frequency_response():
    v = load_vehicle("paper-ehdav", {"alpha": "0.1"})
    loops = loop_analysis(v, R=[1e8, 2e8, 1e8, 3e8])
    a, b, k = loops.A, loops.B, loops.K
    w = np.logspace(0, 4, 20001)
    # the inverse of the return difference, from the open loop (an independent route)
    x = np.linalg.solve(1j * w[:, None, None] * np.eye(12) - a, np.broadcast_to(b.astype(complex), (w.size, 12, 4)))
    peak = np.max(1 / np.linalg.svd(np.eye(4) + k @ x, compute_uv=False)[:, -1])
    assert loops.input_peak_sensitivity > 1.05            # above the scalar-R bound
    assert loops.input_peak_sensitivity == pytest.approx(peak, rel=1e-6)
    assert loops.input_peak_sensitivity >= peak - 1e-12


def test_gain_margins_of_textbook_loops_against_routh():
    """x''' = u with K = [1, 3, 3] ((s + 1)^3 closed loop): stable iff g > k1 / (k2 k3) = 1/9; and
    k / (s + 1)^3: stable iff k < 8."""
    a = np.diag([1.0, 1.0], 1)
    b = np.array([[0.0], [0.0], [1.0]])
    m = loop_margins(a, b, np.array([[1.0, 3.0, 3.0]]), 0)
    assert m.gain_margin_down == pytest.approx(1 / 9, rel=1e-9) and math.isinf(m.gain_margin_up)
    gm, pm, *_ = _control_margins(a, b, np.array([[1.0, 3.0, 3.0]]), 0)
    assert m.phase_margin_deg == pytest.approx(min(pm, key=abs), abs=1e-6)
    # 1 / (s + 1)^3 in controllable form, unit static gain: upward margin 8
    lag = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -3.0, -3.0]])
    m = loop_margins(lag, b, np.array([[1.0, 0.0, 0.0]]), 0)
    assert m.gain_margin_up == pytest.approx(8.0, rel=1e-9) and m.gain_margin_down == 0.0
    assert math.isinf(m.phase_margin_deg)              # |L| = 1 / |jw + 1|^3 <= 1: no crossover
    m = loop_margins(lag, b, np.array([[4.0, 0.0, 0.0]]), 0)
    assert m.gain_margin_up == pytest.approx(2.0, rel=1e-9)
    gm, pm, *_ = _control_margins(lag, b, np.array([[4.0, 0.0, 0.0]]), 0)
    assert min(gm) == pytest.approx(2.0, rel=1e-6) and m.phase_margin_deg == pytest.approx(min(pm), abs=1e-6)


def test_the_closed_loop_system_and_a_controllable_subsystem_design():
    import control

    v = load_vehicle("paper-ehdav")
    loops = loop_analysis(v)
    sys = loops.system()
    assert sys.ninputs == 4 and sys.noutputs == 16 and sys.state_labels[10] == "yaw"
    assert np.allclose(np.sort_complex(control.poles(sys)), np.sort_complex(loops.closed_loop_poles), rtol=1e-9)
    flat = load_vehicle("paper-ehdav", {"alpha": "0"})
    marginal = loop_analysis(flat, design=hover_lqr(flat, controllable_subsystem=True))
    assert marginal.stability == "marginal" and not marginal.stable
    assert "not asymptotically stable" in marginal.text()


def test_cli_analyze_controller(cli):
    res = cli("analyze", "paper-ehdav", "--controller", "lqr", "--no-symbolic", "--json")
    assert res.returncode == 0, res.stderr
    loop = json.loads(res.stdout)["closed_loop"]
    assert loop["stability"] == "stable" and len(loop["loops"]) == 4
    assert loop["loops"][0]["phase_margin_deg"] == pytest.approx(94.958, abs=1e-3)
    assert loop["loops"][0]["gain_margin_up"] is None            # infinite
    res = cli("analyze", "paper-ehdav", "--controller", "lqr", "--no-symbolic")
    assert "loop broken at" in res.stdout and "95.0 deg" in res.stdout
    res = cli("analyze", "paper-ehdav", "--set", "alpha=0", "--controller", "lqr")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "yaw, yaw_dot" in res.stderr
    res = cli("analyze", "paper-ehdav", "--set", "alpha=0", "--controller", "lqr", "--controllable-subsystem",
              "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["closed_loop"]["stability"] == "marginal"
    res = cli("analyze", "paper-ehdav", "--controller", "pid")
    assert res.returncode == 2 and "invalid choice" in res.stderr
    res = cli("analyze", "paper-ehdav", "--controllable-subsystem")
    assert res.returncode == 2 and "goes with --controller" in res.stderr
    res = cli("analyze", "paper-ehdav", "--set", "alpha=0", "--controller", "lqr-integral", "--no-symbolic")
    assert res.returncode == 2 and "integral action needs every state controllable" in res.stderr
    assert "--controllable-subsystem" not in res.stderr


def test_analyze_controller_gives_the_gain_its_weights_and_poles_in_json_and_mat(cli, tmp_path):
    """issue 28: K (thrusters by states, N per state unit), Q, R and the closed-loop poles in --json and --mat;
    the keys that were there stay."""
    from scipy.io import loadmat

    from ionocraft.control.lqr import integral_hover_lqr

    path = tmp_path / "loop.mat"
    res = cli("analyze", "paper-ehdav", "--controller", "lqr", "--no-symbolic", "--json", "--mat", path)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    loop = data["closed_loop"]
    ctrl = hover_lqr(load_vehicle("paper-ehdav"))
    assert {"controller", "stable", "stability", "closed_loop_poles", "slowest_pole_rad_s", "fastest_pole_rad_s",
            "loops", "input_peak_sensitivity", "input_peak_frequency_rad_s"} <= set(loop)      # kept
    assert {"A", "B", "controllability_rank", "mat"} <= set(data)
    np.testing.assert_array_equal(loop["K"], ctrl.K)
    np.testing.assert_array_equal(loop["Q"], ctrl.Q)
    np.testing.assert_array_equal(loop["R"], ctrl.R)
    assert loop["K_rows"] == ["thrust_1", "thrust_2", "thrust_3", "thrust_4"]
    assert loop["K_columns"][:2] == ["x", "x_dot"] and len(loop["K_columns"]) == 12
    assert loop["K_units"][:2] == ["N/m", "N/(m/s)"] and loop["K_units"][7] == "N/(rad/s)"
    assert loop["R_units"] == "1/N^2" and loop["Q_units"][1] == "1/(m/s)^2"
    assert loop["input_stability_margin"] == pytest.approx(1 / loop["input_peak_sensitivity"])
    poles = np.array([p["real"] + 1j * p["imag"] for p in loop["closed_loop_poles"]])
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(ctrl.closed_loop_eigenvalues), rtol=1e-9)
    m = loadmat(str(path))
    np.testing.assert_array_equal(m["K"], ctrl.K)
    np.testing.assert_array_equal(m["Q"], ctrl.Q)
    np.testing.assert_array_equal(m["R"], ctrl.R)
    assert [str(c[0][0]) for c in m["K_rows"]] == loop["K_rows"]
    assert [str(c[0][0]) for c in m["K_units"]] == loop["K_units"]
    np.testing.assert_allclose(np.sort_complex(m["closed_loop_poles"].ravel()), np.sort_complex(poles), rtol=1e-12)
    assert str(m["controller"][0]) == "lqr" and int(m["controllability_rank"][0, 0]) == 12     # the old ones too
    res = cli("analyze", "paper-ehdav", "--controller", "lqr-integral", "--no-symbolic", "--json")
    loop = json.loads(res.stdout)["closed_loop"]
    ctrl = integral_hover_lqr(load_vehicle("paper-ehdav"))
    np.testing.assert_array_equal(loop["K"], np.hstack([ctrl.K, ctrl.K_integral]))
    assert loop["K_units"][-4:] == ["N/(m s)", "N/(m s)", "N/(m s)", "N/(rad s)"] and np.shape(loop["Q"]) == (16, 16)
    res = cli("analyze", "paper-ehdav", "--controller", "lqr", "--no-symbolic")
    assert "gain K of lqr (thrust deviation = -K state error; N per unit of each state" in res.stdout


def test_analyze_bode_plots_s_and_t_at_the_plant_input(cli, tmp_path):
    """--bode: singular values of S and T at the plant input (python-control on the hover loop); peak |S| agrees
    with the loop analysis' input sensitivity peak, T = I - S."""
    loops = loop_analysis(load_vehicle("paper-ehdav", {"alpha": "0.1"}), R=np.diag([1.0, 2.0, 1.0, 3.0]) * 1e8)
    r = loops.sensitivity_response()
    assert r["S"].shape == (4, 400) and np.all(np.diff(r["omega"]) > 0)
    assert r["peak_S"] == pytest.approx(loops.input_peak_sensitivity, rel=1e-3) and r["peak_S"] > 1.1
    w = r["omega"][[0, 150, 399]]
    s = np.eye(4) - loops.K @ np.linalg.solve(1j * w[:, None, None] * np.eye(12) - (loops.A - loops.B @ loops.K),
                                              loops.B)
    np.testing.assert_allclose(r["S"][:, [0, 150, 399]].T, np.linalg.svd(s, compute_uv=False), rtol=1e-8, atol=1e-14)
    np.testing.assert_allclose(r["T"][:, [0, 150, 399]].T, np.linalg.svd(np.eye(4) - s, compute_uv=False),
                               rtol=1e-8, atol=1e-12)
    path = tmp_path / "bode.png"
    res = cli("analyze", "paper-ehdav", "--controller", "lqr", "--no-symbolic", "--bode", path, "--json")
    assert res.returncode == 0, res.stderr
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bode = json.loads(res.stdout)["closed_loop"]["bode"]
    assert bode["path"] == str(path) and bode["peak_S"] == pytest.approx(1.0, abs=1e-6)
    assert bode["peak_S_rad_s"] is None and bode["peak_T"] > 1                     # Ms = 1 as w grows (R = r I)
    res = cli("analyze", "paper-ehdav", "--controller", "lqr", "--no-symbolic", "--bode", path)
    assert f"wrote {path}: singular values of S and T at the plant input (rad/s, dB); peak |S| = Ms = 1" in res.stdout
    res = cli("analyze", "paper-ehdav", "--bode", tmp_path / "b.png")
    assert res.returncode == 2 and "--bode goes with --controller" in res.stderr
    fig = loops.sensitivity_figure(r)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "frequency (rad/s)" and ax.get_ylabel() == "singular value (dB)"
    assert any("Ms = " in t.get_text() for t in ax.get_legend().get_texts())
