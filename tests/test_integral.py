"""LQR with integral action: design, the law's integrator, the kernel, and the linear loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ionocraft.control.law import LAW, controller, option_view
from ionocraft.control.loops import loop_analysis
from ionocraft.control.lqr import INTEGRATED_STATES, hover_lqr, integral_hover_lqr, lqr_gain
from ionocraft.errors import ParameterError, UncontrollableError
from ionocraft.model.states import state_index
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import Uncertainty, simulate


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("paper-ehdav")


def test_design_is_the_augmented_lqr(vehicle):
    """Against SciPy's Riccati solver on the 16-state augmented system."""
    from scipy.linalg import solve_continuous_are

    ctrl = integral_hover_lqr(vehicle)
    a, b, k = ctrl.augmented()
    assert a.shape == (16, 16) and k.shape == (4, 16)
    p = solve_continuous_are(a, b, ctrl.Q, ctrl.R)
    assert np.allclose(k, np.linalg.solve(ctrl.R, b.T @ p), rtol=0, atol=1e-9 * np.abs(k).max())
    assert np.all(np.linalg.eigvals(a - b @ k).real < 0)
    assert np.allclose(a[12:, :12][:, [state_index(n) for n in INTEGRATED_STATES]], np.eye(4))
    assert np.allclose(k, lqr_gain(a, b, ctrl.Q, ctrl.R), rtol=1e-12, atol=0)
    with pytest.raises(ParameterError, match="is not integrated"):
        integral_hover_lqr(vehicle, Q_integral={"roll": 1.0})
    with pytest.raises(UncontrollableError):
        integral_hover_lqr(load_vehicle("paper-ehdav", {"alpha": "0"}))


def test_no_steady_offset_under_a_mass_error(vehicle):
    """A 5 % heavier plant: the LQR sags by the gain it needs (5 mm here), the integral action by nothing."""
    lqr = simulate(vehicle, scenario="hover-recovery", mass_scale=1.05, duration=10.0)
    pi = simulate(vehicle, scenario="hover-recovery", mass_scale=1.05, duration=10.0, controller="lqr-integral")
    assert lqr.summary(0)["final_position_error"] == pytest.approx(5.0e-3, rel=1e-3)
    assert pi.summary(0)["final_position_error"] < 1e-5 and pi.summary(0)["target_reached"]
    assert pi.provenance["settings"]["controller"] == "lqr-integral"


def test_kernel_equals_the_linear_sampled_loop(vehicle):
    """Small offsets: the kernel's run equals a NumPy RK4 of the linearized plant with the same digital PI law
    (integrals advanced by dt x error at each step, then used)."""
    ctrl = integral_hover_lqr(vehicle)
    x0 = np.zeros(12)
    x0[[0, 4, 10]] = [1e-5, -2e-5, 3e-5]
    dt, steps = 1e-3, 2000
    run = simulate(vehicle, scenario="hover-recovery", initial_state=x0, duration=steps * dt,
                   controller="lqr-integral", yaw_frame=False)
    a, b = ctrl.A, ctrl.B
    idx = [state_index(n) for n in INTEGRATED_STATES]
    x, xi = x0.copy(), np.zeros(4)
    for _ in range(steps):
        xi = xi + dt * x[idx]
        u = -ctrl.K @ x - ctrl.K_integral @ xi

        def f(z):
            return a @ z + b @ u

        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.max(np.abs(run.states[0, -1] - x)) < 1e-4 * np.max(np.abs(x0))


def test_integrals_survive_chunks(vehicle):
    """Progress chunks (kernel calls of part of the run) give the same bits: the integrals persist between calls.

    Blocks of many vehicles write them back too: tests/test_actuators.py flies integral action with actuator
    dynamics through the batched kernel (one compiled variant for both)."""
    kw = dict(scenario="hover-recovery", duration=1.0, controller="lqr-integral", thrust_gain=[1.05, 0.97, 1.0, 1.02],
              mass_scale=1.03)
    whole = simulate(vehicle, progress=False, **kw)
    chunked = simulate(vehicle, progress=True, **kw)
    assert np.array_equal(whole.states, chunked.states)


def test_the_law_integrates_once_per_step_and_holds_at_a_limit():
    k = np.zeros((1, 12))
    c = controller(k, [1.0], [0.0], [2.0], integral_gain=np.array([[1.0, 0.0, 0.0, 0.0]]), dt=0.01)
    x = np.zeros((12, 1))
    x[0, 0] = 0.5
    trig = np.array([[1.0], [0.0]] * 3)
    err, cmd, app = np.empty((12, 1)), np.empty((1, 1)), np.empty((1, 1))
    lim = np.zeros((1, 1), dtype=np.int64)
    none = np.zeros((0, 1, 1))
    for stage in range(3):               # three stages of step 0: integrated once
        LAW.control(c, none, x, trig, 0, 0, [0], 1, err, cmd, app, lim)
    assert option_view(c, 'integral')[0, 0] == pytest.approx(0.005) and cmd[0, 0] == pytest.approx(1.0 - 0.005)
    LAW.control(c, none, x, trig, 1, 0, [0], 1, err, cmd, app, lim)
    assert option_view(c, 'integral')[0, 0] == pytest.approx(0.010)
    lim[0, 0] = 1                        # the last command met a limit: anti-windup holds the integral
    LAW.control(c, none, x, trig, 2, 0, [0], 1, err, cmd, app, lim)
    assert option_view(c, 'integral')[0, 0] == pytest.approx(0.010)


def test_a_controller_without_optional_parts_holds_no_option_rows():
    """Without allocation, integral action or actuator dynamics (features 0) nothing reads the options:
    they have no rows (48 MB less for 100,000 vehicles), the law runs as before, and asking for a part
    says there is none."""
    k = np.zeros((1, 12))
    c = controller(k, [1.0], [0.0], [2.0])
    with_integral = controller(k, [1.0], [0.0], [2.0], integral_gain=np.zeros((1, 4)), dt=0.01)
    assert c.features == 0 and c.options.shape == (0, 1)
    assert with_integral.options.shape[1] == 1 and with_integral.options.shape[0] > 0
    x = np.zeros((12, 1))
    x[0, 0] = 0.5
    trig = np.array([[1.0], [0.0]] * 3)
    outputs = []
    for ctrl in (c, with_integral):
        err, cmd, app = np.empty((12, 1)), np.empty((1, 1)), np.empty((1, 1))
        LAW.control(ctrl, np.zeros((0, 1, 1)), x, trig, 0, 0, [0], 1, err, cmd, app, np.zeros((1, 1), dtype=np.int64))
        outputs.append(cmd.copy())
    np.testing.assert_array_equal(outputs[0], outputs[1])       # a zero integral gain commands the same
    with pytest.raises(ValueError, match="no optional parts"):
        option_view(c, "integral")


def test_monte_carlo_offsets_vanish(vehicle):
    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05)
    lqr = simulate(vehicle, scenario="hover-recovery", n_vehicles=50, uncertainty=unc, duration=10.0, seed=1)
    pi = simulate(vehicle, scenario="hover-recovery", n_vehicles=50, uncertainty=unc, duration=10.0, seed=1,
                  controller="lqr-integral")
    e_lqr = lqr.monte_carlo_summary()["final_position_error_m"]["median"]
    e_pi = pi.monte_carlo_summary()["final_position_error_m"]["median"]
    assert e_lqr > 2e-3 and e_pi < 1e-5


def test_loops_of_the_integral_design_keep_the_lqr_guarantees(vehicle):
    loops = loop_analysis(vehicle, "lqr-integral")
    assert loops.A.shape == (16, 16) and loops.stable and loops.state_names[-1] == "integral_yaw"
    assert loops.input_peak_sensitivity <= 1 + 1e-9
    for m in loops.margins:
        assert m.phase_margin_deg >= 60 and m.gain_margin_down <= 0.5
    with pytest.raises(ParameterError, match="disagree"):
        loop_analysis(vehicle, "lqr-integral", design=hover_lqr(vehicle))


def test_bad_requests(vehicle, cli):
    with pytest.raises(ParameterError, match="use method 'rk4'"):
        simulate(vehicle, scenario="yaw-step", controller="lqr-integral", method="adaptive")
    with pytest.raises(ParameterError, match="needs controllers with integral action"):
        simulate(vehicle, scenario="yaw-step", controller="lqr-integral", controllers=hover_lqr(vehicle))
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--mass-std", "0.05", "--n", "20",
              "--controller", "lqr-integral", "--duration", "8", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["monte_carlo"]["final_position_error_m"]["median"] < 1e-4
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--controller", "lqr-integral",
              "--method", "adaptive")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    res = cli("analyze", "paper-ehdav", "--controller", "lqr-integral", "--no-symbolic", "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["closed_loop"]["controller"] == "lqr-integral"
