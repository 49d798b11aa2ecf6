"""Simulation: RK4 against solve_ivp, batched against single, limits, divergence, scenarios, exports."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ionocraft.control.lqr import hover_lqr
from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import SCENARIOS, Uncertainty, simulate

EHDAV = load_vehicle("paper-ehdav")
SMALL_OFFSET = np.array([0.01, 0, -0.01, 0, 0.005, 0, 0.01, 0, -0.01, 0, 0.05, 0])


def _plain_closed_loop(vehicle, x0, x_ref, duration, t_eval, model="paper"):
    """The closed loop written out here, sharing no control code with the simulator.

    Hover linearization written by hand (x'' = g pitch, y'' = -g roll, thrust
    over mass and torque over inertia through the allocation matrix), LQR gain
    from python-control with Bryson's default weights, the law ``clip(u_hover -
    K e)`` with the yaw error wrapped and horizontal errors in the heading
    frame, the model from ionocraft's NumPy backend, SciPy's DOP853.
    Returns (states at t_eval (T, 12), thrust function of a state, gain K).
    """
    import control
    from scipy.integrate import solve_ivp

    from ionocraft.control.lqr import default_weights
    from ionocraft.model.dynamics import state_derivative

    m, g = vehicle.mass, vehicle.gravity
    jx, jy, jz = vehicle.inertia
    damping = np.asarray(vehicle.damping)          # x, y, z, roll, pitch, yaw
    alloc = vehicle.allocation_matrix()            # rows: force x, y, z; torque about x (roll), y (pitch), z (yaw)
    lo, hi = vehicle.thrust_limits.T
    u_hover = np.linalg.lstsq(alloc, [0.0, 0.0, m * g, 0.0, 0.0, 0.0], rcond=None)[0]
    a = np.zeros((12, 12))
    a[range(0, 12, 2), range(1, 12, 2)] = 1.0
    a[1, 6], a[3, 8] = g, -g
    a[[1, 3, 5], [1, 3, 5]] = -damping[:3] / m
    a[7, 7], a[9, 9], a[11, 11] = -damping[4] / jy, -damping[3] / jx, -damping[5] / jz
    b = np.zeros((12, alloc.shape[1]))
    b[1], b[3], b[5] = alloc[0] / m, alloc[1] / m, alloc[2] / m
    b[7], b[9], b[11] = alloc[4] / jy, alloc[3] / jx, alloc[5] / jz
    q, r = default_weights(vehicle)
    k = np.asarray(control.lqr(a, b, q, r)[0])

    def thrust(x):
        e = np.array(x, dtype=float) - x_ref
        e[10] = (e[10] + math.pi) % (2 * math.pi) - math.pi
        c, s = math.cos(x[10]), math.sin(x[10])
        e[0], e[2] = c * e[0] + s * e[2], -s * e[0] + c * e[2]
        e[1], e[3] = c * e[1] + s * e[3], -s * e[1] + c * e[3]
        return np.clip(u_hover - k @ e, lo, hi)

    def rhs(t, x):
        return state_derivative(x, alloc @ thrust(x), m, vehicle.inertia, damping, g, model)

    sol = solve_ivp(rhs, (0.0, duration), x0, method="DOP853", t_eval=t_eval, rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y.T, thrust, k


def test_the_adaptive_method_feels_a_gust_at_its_own_times():
    """A 1-cosine gust on the drag variant, open loop at hover thrust: the adaptive method (segments broken at
    the gust's ends, the wind at the solver's times) = the fixed-step RK4 of the kernel to 1e-12 m/s (both equal
    SciPy's quadrature of the response: tests/test_actuators.py)."""
    from pathlib import Path

    from ionocraft.model.environment import Gust
    from ionocraft.model.trim import hover_trim

    drag = load_vehicle(str(Path(__file__).resolve().parents[1] / "examples" / "paper-ehdav-drag.toml"))
    u = hover_trim(drag).thrust
    gust = Gust(velocity=(0.2, 0.0, 0.0), start=0.1, duration=0.2)
    rk4 = simulate(drag, thrust=np.tile(u, (500, 1)), gust=gust)
    adaptive = simulate(drag, thrust=np.tile(u, (500, 1)), gust=gust, method="adaptive")
    assert rk4.state("x_dot")[0].max() > 5e-3
    assert np.max(np.abs(adaptive.state("x_dot")[0] - rk4.state("x_dot")[0])) < 2e-12


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_rk4_and_adaptive_converge_to_a_plain_closed_loop(model):
    """Both integrators against the closed loop written out in the test; no saturation here.

    Continuous control (hold='none'): the RK4 error falls ~16x per halving of dt.
    """
    t_eval = np.arange(501) * 1e-3
    ref, _, k = _plain_closed_loop(EHDAV, SMALL_OFFSET, np.zeros(12), 0.5, t_eval, model)
    np.testing.assert_allclose(hover_lqr(EHDAV, model=model).K, k, rtol=1e-9, atol=1e-9 * np.abs(k).max())
    adaptive = simulate(EHDAV, "hover-recovery", duration=0.5, model=model, method="adaptive",
                        initial_state=SMALL_OFFSET, rtol=1e-12, atol=1e-14)
    assert adaptive.saturated_time.sum() == 0
    assert np.all(np.abs(adaptive.states[0] - ref) <= 1e-9 * np.abs(ref).max(axis=0) + 1e-12)
    errors = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        every = int(round(1e-3 / dt))
        res = simulate(EHDAV, "hover-recovery", duration=0.5, dt=dt, model=model, hold="none",
                       initial_state=SMALL_OFFSET, record_every=every)
        errors.append(np.abs(res.states[0] - ref).max())
    rates = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(12 < r < 20 for r in rates), (errors, rates)
    # stated tolerance of the fast path: at dt = 0.25 ms the RK4 state is within 1e-6 (SI) of DOP853
    assert errors[-1] < 1e-6


def test_clipped_closed_loop_matches_a_plain_closed_loop():
    """The 90 deg yaw step saturates thrusters (clipping, wrapped yaw, heading frame): both integrators agree
    with the closed loop written out in the test, and record the thrust that loop applies."""
    scen = SCENARIOS["yaw-step"]
    t_eval = np.arange(301) * 1e-3
    ref, thrust, _ = _plain_closed_loop(EHDAV, scen.x0(), scen.x_ref(), 0.3, t_eval)
    plain_thrust = np.array([thrust(x) for x in ref])
    lo, hi = EHDAV.thrust_limits.T
    assert np.any(plain_thrust == hi) and np.any(plain_thrust == lo)          # both limits act
    adaptive = simulate(EHDAV, "yaw-step", duration=0.3, method="adaptive", rtol=1e-12, atol=1e-14)
    assert adaptive.saturated_time.sum() > 0
    # per state: relative to its excursion (yaw rate reaches ~40 rad/s), above the ~1e-8 noise of pitch and roll
    scale = np.abs(ref).max(axis=0)
    assert np.all(np.abs(adaptive.states[0] - ref) <= 1e-9 * scale + 3e-8)
    np.testing.assert_allclose(adaptive.thrust_applied[0], plain_thrust, rtol=0, atol=1e-9 * hi.max())
    rk4 = simulate(EHDAV, "yaw-step", duration=0.3, dt=1e-4, hold="none", record_every=10)
    assert np.all(np.abs(rk4.states[0] - ref) <= 1e-5 * scale + 3e-8)
    np.testing.assert_allclose(rk4.thrust_applied[0], plain_thrust, rtol=0, atol=1e-5 * hi.max())


def test_hover_lqr_thrust_is_the_thrust_the_simulator_records():
    """HoverLQR.thrust (the interpreted law) equals the compiled law's records, with clipping active."""
    ctrl = hover_lqr(EHDAV)
    for method in ("rk4", "adaptive"):
        res = simulate(EHDAV, "yaw-step", duration=0.05, method=method, controllers=ctrl)
        states, ref = res.states[0], res.reference[0]
        applied = res.thrust_applied[0]
        assert np.any(applied != res.thrust_commanded[0])                    # clipping acted
        scale = np.abs(res.thrust_commanded[0]).max()
        np.testing.assert_allclose(ctrl.thrust(states, ref), applied, rtol=0, atol=1e-13 * scale)
        np.testing.assert_allclose(ctrl.thrust(states, ref, clip=False), res.thrust_commanded[0], rtol=0,
                                   atol=1e-13 * scale)


def test_held_control_differs_by_first_order_in_dt():
    """hold='step' (digital control at 1/dt) approaches the continuous loop linearly in dt."""
    ref = simulate(EHDAV, "hover-recovery", duration=0.5, method="adaptive", initial_state=SMALL_OFFSET)
    err = []
    for dt in (1e-3, 2.5e-4):
        res = simulate(EHDAV, "hover-recovery", duration=0.5, dt=dt, initial_state=SMALL_OFFSET,
                       record_every=int(round(1e-3 / dt)))
        err.append(np.abs(res.states - ref.states).max())
    assert 3 < err[0] / err[1] < 5.5


def test_batched_equals_single_bit_for_bit():
    single = simulate(EHDAV, "yaw-step", duration=1.0)
    batch = simulate(EHDAV, "yaw-step", duration=1.0, n_vehicles=150)   # > 2 blocks, ragged last block
    np.testing.assert_array_equal(batch.states, np.broadcast_to(single.states, batch.states.shape))
    np.testing.assert_array_equal(batch.thrust_applied[77], single.thrust_applied[0])


def test_monte_carlo_noise_is_per_vehicle_and_independent_of_batch_size():
    unc = Uncertainty(sensor_noise_std=[1e-3] * 6 + [1e-3] * 6)
    a = simulate(EHDAV, "hover-recovery", duration=0.3, n_vehicles=3, uncertainty=unc, seed=5)
    b = simulate(EHDAV, "hover-recovery", duration=0.3, n_vehicles=70, uncertainty=unc, seed=5)
    np.testing.assert_array_equal(a.states, b.states[:3])
    assert np.abs(a.states[0] - a.states[1]).max() > 0


def test_list_of_designs_each_with_its_controller():
    designs = [load_vehicle("paper-ehdav", {"alpha": a}) for a in (0.1, 0.3, 0.6)]
    res = simulate(designs, "yaw-step", duration=2.0)
    for i, v in enumerate(designs):
        alone = simulate(v, "yaw-step", duration=2.0)
        np.testing.assert_array_equal(res.states[i], alone.states[0])


def test_limits_respected_at_every_step():
    res = simulate(EHDAV, "position-step", duration=2.0, thrust_gain=[1.0, 0.9, 1.1, 1.0])
    lo, hi = res.thrust_limits[0].T
    gain = np.array([1.0, 0.9, 1.1, 1.0])
    applied = res.thrust_applied[0]
    assert np.all(applied >= lo * gain - 1e-15) and np.all(applied <= hi * gain + 1e-15)
    assert res.saturated_time[0].max() > 0            # the step does hit the limits ...
    cmd = res.thrust_commanded[0]
    assert np.any(cmd < lo) or np.any(cmd > hi)       # ... because the command asks for more
    np.testing.assert_allclose(applied, np.clip(cmd, lo, hi) * gain)


def test_yaw_step_settles_with_angled_thrusters_and_not_at_alpha_zero():
    turned = simulate(load_vehicle("paper-ehdav", {"alpha": 0.3}), "yaw-step")
    s = turned.summary()
    assert s["stop_reason"] == "completed" and s["final_abs_yaw_error"] < 1e-3
    assert s["settling_time"] is not None
    flat = simulate(load_vehicle("paper-ehdav", {"alpha": 0.0}), "yaw-step", controllable_subsystem=True)
    assert abs(flat.final_state()["yaw"]) < 1e-12          # yaw stays put
    quad = simulate(load_vehicle("paper-quadcopter"), "yaw-step")
    assert quad.summary()["final_abs_yaw_error"] < 1e-3   # C != 0 turns the quadcopter


def test_hover_recovery_and_position_step_reach_reference():
    for scenario in ("hover-recovery", "position-step"):
        res = simulate(EHDAV, scenario, model="rigid_body")
        final = res.final_state()
        ref = res.reference[0]
        assert abs(final["x"] - ref[0]) < 1e-3 and abs(final["z"] - ref[4]) < 1e-3


def test_divergence_is_reported_not_garbage():
    # thruster 1 at 20 % of its command: four thrusters have no redundancy, the vehicle flips
    res = simulate(EHDAV, "hover-recovery", duration=3.0, thrust_gain=[[0.2, 1.0, 1.0, 1.0], [1.0] * 4],
                   n_vehicles=2)
    assert res.stop_reason[0].startswith("diverged: pitch or roll beyond 90 deg")
    t_stop = res.run_time[0]
    assert t_stop < 3.0
    assert np.all(np.isnan(res.states[0][res.time > t_stop + res.dt]))
    assert np.all(np.isfinite(list(res.final_state().values())))
    assert res.stop_reason[1] == "completed"            # its healthy twin in the same batch flies on
    adaptive = simulate(EHDAV, "hover-recovery", duration=3.0, thrust_gain=[0.2, 1.0, 1.0, 1.0],
                        method="adaptive")
    assert adaptive.stop_reason[0].startswith("diverged")
    assert abs(adaptive.run_time[0] - t_stop) < 0.05


def test_saturation_time_recorded():
    res = simulate(EHDAV, "hover-recovery")
    summary = res.summary()
    assert 0 < summary["saturated_fraction"] < 1
    assert len(summary["saturated_fraction_per_thruster"]) == 4
    assert res.saturated_time.sum() == pytest.approx(res.saturated_fraction.sum() * res.run_time[0])


def test_mass_and_inertia_errors_change_the_plant_only():
    nominal = simulate(EHDAV, "hover-recovery", duration=1.0)
    heavy = simulate(EHDAV, "hover-recovery", duration=1.0, mass_scale=1.05)
    assert np.abs(heavy.states - nominal.states).max() > 1e-4
    # the controller keeps the nominal hover thrust, so the heavier plant sags
    assert heavy.final_state()["z"] < nominal.final_state()["z"] - 1e-4


def test_plant_damping_option():
    nominal = simulate(EHDAV, "position-step", duration=1.0)
    damped = simulate(EHDAV, "position-step", duration=1.0, damping=[2e-5, 2e-5, 2e-5, 0, 0, 0])
    # drag slows the horizontal move: the damped vehicle lags behind
    assert damped.state("x")[0, 300] < nominal.state("x")[0, 300] - 1e-4
    with pytest.raises(ParameterError, match="damping"):
        simulate(EHDAV, "hover-recovery", duration=0.1, damping=[-1, 0, 0, 0, 0, 0])


def test_bracket_yaw_turns_a_flat_vehicle_open_loop():
    flat = load_vehicle("paper-ehdav", {"alpha": 0})
    res = simulate(flat, "bracket-yaw", model="rigid_body")
    assert res.stop_reason[0] == "completed" and res.hold == "none"      # open loop: schedule at the stage times
    assert res.final_state()["yaw"] == pytest.approx(math.pi / 2, abs=1e-6)
    ref = simulate(flat, "bracket-yaw", model="rigid_body", method="adaptive")
    assert abs(ref.final_state()["yaw"] - res.final_state()["yaw"]) < 1e-6
    with pytest.raises(ParameterError, match="needs --model rigid_body"):
        simulate(flat, "bracket-yaw", model="paper")


@pytest.mark.parametrize("alpha", [0.0, 0.3])
def test_bracket_yaw_turns_90_degrees_and_ends_at_rest(alpha):
    """Issue 10 items 4, 5: the tilted vehicle really turns, and both integrators end at level rest.

    Tolerances: RK4 (default step, 1/500 of a cycle, schedule at the stage times) within 1e-6 rad of
    90 deg, pitch and roll within 1e-7 rad, their rates within 1e-6 rad/s; the adaptive reference within
    1e-9 rad and 1e-8 rad/s.
    """
    v = load_vehicle("paper-ehdav", {"alpha": alpha})
    from ionocraft.control.planner import plan_yaw_turn

    plan = plan_yaw_turn(v)
    assert 5 < plan.frequency < 20                      # a sensible frequency (the bug gave 312 Hz at alpha 0.3)
    for method, angle_tol, rate_tol in (("rk4", 1e-7, 1e-6), ("adaptive", 1e-9, 1e-8)):
        res = simulate(v, "bracket-yaw", model="rigid_body", method=method)
        fin = res.final_state()
        assert fin["yaw"] == pytest.approx(math.pi / 2, abs=10 * angle_tol), method
        assert max(abs(fin["pitch"]), abs(fin["roll"])) < angle_tol, (method, fin)
        assert max(abs(fin["pitch_dot"]), abs(fin["roll_dot"]), abs(fin["yaw_dot"])) < rate_tol, (method, fin)
        s = res.summary()
        assert s["target_reached"] and s["warnings"] == []
        assert s["settling_time"] == pytest.approx(plan.duration, abs=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("alpha", [0.0, 0.3])
def test_bracket_yaw_rk4_converges_to_adaptive_at_fourth_order(alpha):
    """RK4 with the schedule at the stage times against solve_ivp (rtol 1e-12): error / 16 per halving."""
    from ionocraft.control.planner import plan_yaw_turn

    v = load_vehicle("paper-ehdav", {"alpha": alpha})
    plan = plan_yaw_turn(v)
    duration = (4 * 125 + 64) * plan.period / 125          # the turn and hover after it, steps on the cycles
    ref = simulate(v, "bracket-yaw", model="rigid_body", method="adaptive", dt=plan.period / 125,
                   duration=duration, rtol=1e-12, atol=1e-14)
    errors = []
    for k in (125, 250, 500):
        res = simulate(v, "bracket-yaw", model="rigid_body", dt=plan.period / k, duration=duration,
                       record_every=k // 125)
        assert res.time.shape == ref.time.shape
        errors.append(np.abs(res.states - ref.states).max())
    rates = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(14 < r < 18 for r in rates), (errors, rates)
    assert errors[-1] < 1e-6


def test_bracket_yaw_hold_step_is_the_digital_sampling_and_says_so():
    """Holding the open-loop schedule over each step (hold='step') leaves the vehicle tilted: a warning."""
    flat = load_vehicle("paper-ehdav", {"alpha": 0})
    held = simulate(flat, "bracket-yaw", model="rigid_body", hold="step")
    fin = held.final_state()
    assert max(abs(fin["pitch"]), abs(fin["roll"])) > math.radians(1)
    s = held.summary()
    assert s["hold"] == "step" and not s["target_reached"]
    assert any(w.startswith("level attitude target not reached: final") for w in s["warnings"])
    # the adaptive method does not sample the schedule: not the same numbers
    adaptive = simulate(flat, "bracket-yaw", model="rigid_body", method="adaptive")
    assert abs(adaptive.final_state()["roll"] - fin["roll"]) > math.radians(1)


def test_feedback_scenarios_hold_the_control_by_default():
    assert simulate(EHDAV, "yaw-step", duration=0.1).hold == "step"
    assert simulate(EHDAV, "yaw-step", duration=0.1, method="adaptive").hold == "continuous"


def _settle_by_hand(time, error, band):
    """First time after which |error| <= band until the end (an independent implementation)."""
    ok = np.all(np.abs(error) <= band, axis=-1) if error.ndim > 1 else np.abs(error) <= band
    if not ok[-1]:
        return None
    bad = [i for i in range(len(ok)) if not ok[i]]
    return float(time[bad[-1] + 1]) if bad else 0.0


def test_settling_time_follows_the_scenario_definition():
    """yaw-step: yaw error within 2 % of the 90 deg step (the altitude transient does not count)."""
    v = load_vehicle("paper-ehdav", {"alpha": 0.3})
    res = simulate(v, "yaw-step", model="rigid_body")
    s = res.summary()
    by_hand = _settle_by_hand(res.time, res.yaw_error(0), 0.02 * math.pi / 2)
    assert s["settling_time"] == pytest.approx(by_hand)
    assert 0.04 < s["settling_time"] < 0.08                 # docs/nonlinear.md: 0.059 s
    assert "2 % of the initial yaw error" in s["settling_definition"] and "1.8 deg" in s["settling_definition"]
    assert s["target_reached"] and s["warnings"] == []
    # position-step: the position error (norm) within 2 % of the step size
    res = simulate(v, "position-step")
    step = np.linalg.norm(res.reference[0, [0, 2, 4]])
    err = np.linalg.norm(res.states[0][:, [0, 2, 4]] - res.reference[0, [0, 2, 4]], axis=1)
    assert res.settling_time() == pytest.approx(_settle_by_hand(res.time, err, 0.02 * step))
    # hover-recovery: each of x, y, z and pitch, roll, yaw within 2 % of its offset (floors 1 mm, 1 mrad)
    res = simulate(v, "hover-recovery", duration=3.0)
    x0 = res.initial_state[0]
    idx = [0, 2, 4, 6, 8, 10]
    bands = np.maximum(0.02 * np.abs(x0[idx]), [1e-3] * 6)
    assert res.settling_time() == pytest.approx(_settle_by_hand(res.time, res.states[0][:, idx], bands))
    assert res.settling_time(tolerance=0.1) < res.settling_time()


def test_target_not_reached_is_flagged_with_a_warning():
    flat = simulate(load_vehicle("paper-ehdav", {"alpha": 0.0}), "yaw-step", duration=1.0,
                    controllable_subsystem=True)
    s = flat.summary()
    assert s["stop_reason"] == "completed" and s["target_reached"] is False and s["settling_time"] is None
    assert s["warnings"] == ["yaw target not reached: final error 90.0 deg (band 1.8 deg)"]
    diverged = simulate(EHDAV, "hover-recovery", duration=3.0, thrust_gain=[0.2, 1.0, 1.0, 1.0]).summary()
    assert not diverged["target_reached"] and diverged["warnings"][0].startswith("run stopped early: diverged")


def test_plant_parameters_are_kept_per_vehicle_and_reproduce_each_run():
    """Re-simulating vehicle k alone with its recorded plant gives its time series (independent route)."""
    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05, inertia_std=0.1)
    noise = np.full(12, 1e-4)
    res = simulate(EHDAV, "hover-recovery", duration=0.5, n_vehicles=40, uncertainty=unc, seed=3,
                   sensor_noise_std=noise, damping=[1e-5, 0, 0, 0, 0, 0])
    plant = res.plant
    assert plant["mass"].shape == (40,) and plant["inertia"].shape == (40, 3)
    assert plant["thrust_gain"].shape == (40, 4) and plant["damping"].shape == (40, 6)
    np.testing.assert_array_equal(plant["sensor_noise_std"], np.broadcast_to(noise, (40, 12)))
    assert 0.02 < np.std(plant["mass"] / EHDAV.mass) < 0.09
    k = 17
    # the noise stream depends on the vehicle index, so compare with the noise-free twin batch (same draws)
    twin = simulate(EHDAV, "hover-recovery", duration=0.5, n_vehicles=40, uncertainty=unc, seed=3,
                    damping=[1e-5, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(twin.plant["mass"], plant["mass"])
    alone = simulate(EHDAV, "hover-recovery", duration=0.5, mass_scale=plant["mass"][k] / EHDAV.mass,
                     inertia_scale=plant["inertia"][k] / np.asarray(EHDAV.inertia),
                     thrust_gain=plant["thrust_gain"][k], damping=plant["damping"][k], seed=3)
    np.testing.assert_allclose(alone.states[0], twin.states[k], rtol=1e-12, atol=1e-15)


def test_monte_carlo_metrics_and_statistics():
    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05)
    res = simulate(EHDAV, "hover-recovery", duration=2.0, n_vehicles=30, uncertainty=unc, seed=1)
    metrics = res.vehicle_metrics()
    for k in range(res.n_vehicles):
        s = res.summary(k)
        assert metrics["final_position_error_m"][k] == pytest.approx(s["final_position_error"])
        assert metrics["max_abs_yaw_error_rad"][k] == pytest.approx(s["max_abs_yaw_error"])
        assert metrics["saturated_fraction"][k] == pytest.approx(s["saturated_fraction"])
        assert metrics["target_reached"][k] == s["target_reached"]
        settle = s["settling_time"]
        assert (np.isnan(metrics["settling_time_s"][k]) if settle is None
                else metrics["settling_time_s"][k] == pytest.approx(settle))
    mc = res.monte_carlo_summary()
    pos = metrics["final_position_error_m"]
    assert mc["final_position_error_m"]["median"] == pytest.approx(np.median(pos))
    assert mc["final_position_error_m"]["p5"] == pytest.approx(np.percentile(pos, 5))
    assert mc["final_position_error_m"]["p95"] == pytest.approx(np.percentile(pos, 95))
    assert mc["final_position_error_m"]["max"] == pytest.approx(pos.max())
    assert mc["completed"] == 30 and mc["target_reached"] == int(metrics["target_reached"].sum())


def test_work_is_estimated_before_anything_is_allocated(monkeypatch):
    import time

    from ionocraft.errors import WorkTooLargeError
    from ionocraft.io import progress

    start = time.perf_counter()
    with pytest.raises(WorkTooLargeError, match="estimated to take"):
        simulate(EHDAV, "yaw-step", dt=1e-12, duration=1.0)
    with pytest.raises(WorkTooLargeError, match="of memory"):
        simulate(EHDAV, "yaw-step", n_vehicles=10 ** 9)
    assert time.perf_counter() - start < 5
    monkeypatch.setattr(progress, "LONG_SECONDS", 1e-3)
    with pytest.raises(WorkTooLargeError, match="pass --yes"):
        simulate(EHDAV, "hover-recovery", duration=0.1)
    assert simulate(EHDAV, "hover-recovery", duration=0.1, allow_long=True).stop_reason == ["completed"]


def test_closed_loop_runs_allocate_nothing_per_step():
    import tracemalloc

    simulate(EHDAV, "yaw-step", duration=0.01)            # compiled
    tracemalloc.start()
    res = simulate(EHDAV, "yaw-step", duration=1.0, dt=1e-6, record_every=100_000)   # 1e6 steps
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert res.time.size == 11
    assert peak < 2e6, peak                                 # a per-step array of times alone is 8 MB


def test_provenance_of_the_run():
    res = simulate(EHDAV, "yaw-step", duration=0.2, n_vehicles=3, uncertainty=Uncertainty(mass_std=0.01), seed=7,
                   Q={"yaw": 10.0})
    p = res.provenance
    assert p["kind"] == "simulation" and p["seed"] == 7 and p["model"] == "paper"
    assert p["vehicle"]["name"] == "paper-ehdav"
    st = p["settings"]
    assert st["scenario"] == "yaw-step" and st["dt"] == 1e-3 and st["hold"] == "step" and st["n_vehicles"] == 3
    assert st["uncertainty"]["mass_std"] == 0.01 and st["Q"] == {"yaw": 10.0} and st["method"] == "rk4"
    assert "yaw error within 2 %" in st["settling"]


def test_voltage_actuation_matches_thrust_actuation_within_limits():
    v = load_vehicle("berkeley-2018", {"alpha": 0.3})
    by_thrust = simulate(v, "yaw-step", duration=1.0)
    by_voltage = simulate(v, "yaw-step", duration=1.0, actuation="voltage")
    by_current = simulate(v, "yaw-step", duration=1.0, actuation="current")
    np.testing.assert_allclose(by_voltage.states, by_thrust.states, atol=1e-9)
    np.testing.assert_allclose(by_current.states, by_thrust.states, atol=1e-9)
    with pytest.raises(ParameterError, match="electrical data"):
        simulate(EHDAV, "hover-recovery", duration=0.1, actuation="voltage")


def test_the_interpreted_law_reproduces_noisy_records():
    """The law of ionocraft.control.law run as plain Python gives the compiled kernel's noisy commands."""
    from ionocraft.control.law import LAW, controller

    ctrl = hover_lqr(EHDAV)
    noise = np.full(12, 1e-3)
    res = simulate(EHDAV, "yaw-step", duration=0.02, controllers=ctrl, sensor_noise_std=noise, seed=5)
    lo, hi = EHDAV.thrust_limits.T
    c = controller(ctrl.K, ctrl.hover_thrust, lo, hi, reference=res.reference[0], noise_std=noise, seed=5)
    err, cmd, app = np.empty((12, 1)), np.empty((4, 1)), np.empty((4, 1))
    lim = np.zeros((4, 1), dtype=np.int64)
    for k, x in enumerate(res.states[0]):
        trig = np.array([[f(x[i])] for i in (6, 8, 10) for f in (math.cos, math.sin)])
        with np.errstate(over="ignore"):                    # the noise hash wraps around uint64 on purpose
            LAW.control(c, np.zeros((0, 4, 1)), x[:, None], trig, k, 0, [0], 1, err, cmd, app, lim)
        np.testing.assert_allclose(cmd[:, 0], res.thrust_commanded[0, k], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(app[:, 0], res.thrust_applied[0, k], rtol=1e-12, atol=1e-15)
    # the noise is there: without it the commands differ
    quiet = ctrl.thrust(res.states[0], res.reference[0], clip=False)
    assert np.abs(quiet - res.thrust_commanded[0]).max() > 1e-6


def test_supply_actuations_apply_the_supply_law_written_out():
    """Voltage / current actuation: applied thrust = mismatch gain x supply law of the command (by hand)."""
    v = load_vehicle("berkeley-2018", {"alpha": 0.3})
    e = v.thrusters[0].electrical
    k, c, v0, vmax = e.beta * e.gap / e.mobility, e.townsend_C, e.onset_voltage, e.max_voltage
    gain = np.array([0.9, 1.0, 1.1, 1.05])
    for actuation in ("voltage", "current"):
        res = simulate(v, "yaw-step", duration=0.1, actuation=actuation, thrust_gain=gain)
        u = res.thrust_commanded[0]
        if actuation == "voltage":
            volts = np.minimum((v0 + np.sqrt(v0 ** 2 + 4 * np.maximum(u, 0) / (k * c))) / 2, vmax)
            delivered = np.where(volts > v0, k * c * volts * (volts - v0), 0.0)
        else:
            delivered = k * np.clip(u / k, 0.0, c * vmax * (vmax - v0))
        assert np.any(u < 0) and np.any(u > k * c * vmax * (vmax - v0))     # both supply limits act
        np.testing.assert_allclose(res.thrust_applied[0], gain * delivered, rtol=1e-12, atol=1e-20)


def test_exports(tmp_path):
    from ionocraft.io.outputs import read_csv_provenance

    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05)
    res = simulate(EHDAV, "yaw-step", duration=0.5, n_vehicles=3, uncertainty=unc)
    # every vehicle, long format; the provenance comment first (loadtxt skips it)
    res.to_csv(tmp_path / "run.csv")
    assert read_csv_provenance(tmp_path / "run.csv")["settings"]["scenario"] == "yaw-step"
    data = np.genfromtxt(tmp_path / "run.csv", delimiter=",", names=True, skip_header=1)
    assert data.shape == (3 * res.time.size,)
    assert data.dtype.names[:2] == ("vehicle", "time_s") and "thrust_1_applied_N" in data.dtype.names
    np.testing.assert_array_equal(np.unique(data["vehicle"]), [0, 1, 2])
    np.testing.assert_allclose(data["yaw_rad"][data["vehicle"] == 2], res.state("yaw")[2], rtol=1e-9)
    plain = np.loadtxt(tmp_path / "run.csv", delimiter=",", skiprows=2)
    assert plain.shape == (3 * res.time.size, 1 + 1 + 12 + 8)
    res.to_csv(tmp_path / "one.csv", vehicle=1)
    one = np.genfromtxt(tmp_path / "one.csv", delimiter=",", names=True, skip_header=1)
    assert one.dtype.names[0] == "time_s" and one.shape == (res.time.size,)
    np.testing.assert_allclose(one["yaw_rad"], res.state("yaw")[1], rtol=1e-9)
    # the per-vehicle summary: sampled parameters and metrics, one row each
    res.to_summary_csv(tmp_path / "vehicles.csv")
    table = np.genfromtxt(tmp_path / "vehicles.csv", delimiter=",", names=True, skip_header=1, dtype=None,
                          encoding="utf-8")
    assert table.shape == (3,)
    np.testing.assert_allclose(table["mass_kg"], res.plant["mass"], rtol=1e-9)
    np.testing.assert_allclose(table["thrust_2_gain"], res.plant["thrust_gain"][:, 1], rtol=1e-9)
    np.testing.assert_allclose(table["final_position_error_m"], res.vehicle_metrics()["final_position_error_m"],
                               rtol=1e-9)
    # NPZ: arrays, plant, metrics, statistics, provenance; no pickles needed
    res.to_npz(tmp_path / "run.npz")
    with np.load(tmp_path / "run.npz", allow_pickle=False) as z:
        np.testing.assert_array_equal(z["states"], res.states)
        assert list(z["state_names"])[10] == "yaw"
        np.testing.assert_array_equal(z["plant_mass"], res.plant["mass"])
        np.testing.assert_array_equal(z["plant_thrust_gain"], res.plant["thrust_gain"])
        assert z["plant_inertia"].shape == (3, 3) and z["plant_sensor_noise_std"].shape == (3, 12)
        np.testing.assert_array_equal(z["metric_settling_time_s"], res.vehicle_metrics()["settling_time_s"])
        assert list(z["statistics_columns"]) == ["median", "p5", "p95", "max"]
        row = list(z["statistics_metrics"]).index("final_position_error_m")
        assert z["statistics"][row, 0] == pytest.approx(np.median(z["metric_final_position_error_m"]))
        assert json.loads(str(z["provenance"]))["settings"]["n_vehicles"] == 3
        assert json.loads(str(z["monte_carlo"]))["n_vehicles"] == 3
        assert list(z["stop_reason"]) == ["completed"] * 3
    assert not list(tmp_path.glob(".ionocraft-*"))     # no temporary leftovers


def test_npz_stores_incompressible_members_raw_and_loads_them(tmp_path):
    import zipfile

    noisy = simulate(EHDAV, "hover-recovery", duration=2.0, n_vehicles=20, sensor_noise_std=np.full(12, 1e-4))
    noisy.to_npz(tmp_path / "noisy.npz")
    info = {i.filename: i for i in zipfile.ZipFile(tmp_path / "noisy.npz").infolist()}
    assert info["states.npy"].compress_type == zipfile.ZIP_STORED       # noise does not compress
    assert info["provenance.npy"].compress_type == zipfile.ZIP_DEFLATED
    with np.load(tmp_path / "noisy.npz") as z:
        np.testing.assert_array_equal(z["states"], noisy.states)


def test_figures(tmp_path):
    from ionocraft.simulation import animation, figures

    res = simulate(EHDAV, "yaw-step", duration=0.5)
    figures.plot_time_series(res, tmp_path / "ts.png")
    figures.plot_path_3d(res, tmp_path / "path.png")
    animation.animate(res, EHDAV, tmp_path / "anim.gif", max_frames=8)
    for name in ("ts.png", "path.png", "anim.gif"):
        assert (tmp_path / name).stat().st_size > 1000
    assert (tmp_path / "anim.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    with pytest.raises(ParameterError, match=".gif"):
        animation.animate(res, EHDAV, tmp_path / "anim.mp4")


@pytest.mark.parametrize("kwargs, pattern", [
    (dict(method="euler"), "unknown method"),
    (dict(dt=0.0), "dt must be > 0"),
    (dict(duration=-1.0), "duration must be > 0"),
    (dict(duration=1.0, dt=0.3), "not a whole number of steps"),
    (dict(n_vehicles=0), "n_vehicles must be >= 1"),
    (dict(hold="sometimes"), "hold must be"),
    (dict(actuation="magic"), "unknown actuation"),
    (dict(thrust_gain=[1, 2]), "thrust_gain must broadcast"),
    (dict(mass_scale=-1.0), "mass and inertia errors"),
])
def test_bad_options(kwargs, pattern):
    with pytest.raises(ParameterError, match=pattern):
        simulate(EHDAV, "hover-recovery", **kwargs)


def test_unknown_scenario_lists_known():
    with pytest.raises(ParameterError, match="hover-recovery"):
        simulate(EHDAV, "loop-the-loop")
    assert {"hover-recovery", "position-step", "yaw-step", "bracket-yaw"} <= set(SCENARIOS)


def test_precomputed_controller_is_used():
    ctrl = hover_lqr(EHDAV, Q={"yaw": 100.0})
    a = simulate(EHDAV, "yaw-step", duration=0.5, controllers=ctrl)
    b = simulate(EHDAV, "yaw-step", duration=0.5, Q={"yaw": 100.0})
    np.testing.assert_array_equal(a.states, b.states)


def _same_metrics(a, b):
    for key in a:
        if a[key].dtype.kind == "f":
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert np.array_equal(a[key], b[key]), key


@pytest.mark.parametrize("scenario, kwargs", [
    ("hover-recovery", dict(n_vehicles=40, uncertainty=Uncertainty(thrust_gain_std=0.08, mass_std=0.05), seed=4)),
    ("position-step", dict(n_vehicles=8, thrust_gain=np.linspace(0.9, 1.1, 32).reshape(8, 4))),
    ("yaw-step", dict(method="adaptive", thrust_gain=[0.2, 1.0, 1.0, 1.0], duration=0.4)),
    ("roll-recovery", dict(model="quaternion", controller="geometric", n_vehicles=3,
                           thrust_gain=[[1.0] * 4, [1.05] * 4, [0.95] * 4])),
])
def test_metrics_are_taken_at_every_step_whatever_is_recorded(scenario, kwargs):
    """Issue 28 item 2: the kernel's (and the adaptive path's) metrics of every step are those of records of
    every step, bit for bit (the records' own route: step_metrics=None), and thinning the records changes
    none of them (peaks between samples included); the quaternion model's largest tilt too."""
    import dataclasses

    kwargs = dict(dict(duration=0.7), **kwargs)
    full = simulate(EHDAV, scenario, **kwargs)
    on_records = dataclasses.replace(full, step_metrics=None)
    _same_metrics(full.vehicle_metrics(), on_records.vehicle_metrics())
    thin = simulate(EHDAV, scenario, record_every=35 if kwargs.get("method") != "adaptive" else 40, **kwargs)
    _same_metrics(full.vehicle_metrics(), thin.vehicle_metrics())
    np.testing.assert_array_equal(thin.saturated_time, full.saturated_time)
    s_full, s_thin = full.summary(), thin.summary()
    for key in ("max_abs_attitude", "max_abs_yaw_error", "settling_time", "target_reached", "max_tilt"):
        assert s_thin.get(key) == s_full.get(key), key
    if full.attitude is not None:
        assert s_full["max_tilt"] == pytest.approx(on_records.max_tilt(0), rel=1e-12)
    # the thinned records alone miss the attitude peaks of the Monte Carlo (by 12 mrad)
    missed = (on_records.vehicle_metrics()["max_abs_attitude_rad"]
              - dataclasses.replace(thin, step_metrics=None).vehicle_metrics()["max_abs_attitude_rad"])
    assert missed.max() > 1e-3 if scenario == "hover-recovery" else missed.min() >= 0


def test_thinned_records_keep_the_last_step_and_say_so():
    from ionocraft.errors import ParameterError as _PE

    v = load_vehicle("paper-ehdav")
    res = simulate(v, "hover-recovery", duration=1.0, record_every=8)
    assert res.time[-1] == pytest.approx(1.0) and res.time.size == 126
    full = simulate(v, "hover-recovery", duration=1.0)
    assert res.final_state() == pytest.approx(full.final_state(), abs=1e-15)
    assert any("records thinned to every 8th step" in w for w in res.summary()["warnings"])
    assert not any("thinned" in w for w in full.summary()["warnings"])
    with pytest.raises(_PE, match="does not divide the 1,000 steps.*use 8"):
        simulate(v, "hover-recovery", duration=1.0, record_every=7)


def test_a_step_too_long_for_the_controller_is_said():
    v = load_vehicle("paper-ehdav")
    ctrl = hover_lqr(v)
    fastest = float(np.max(np.abs(ctrl.closed_loop_eigenvalues)))
    ok = simulate(v, "yaw-step", duration=0.5, dt=0.4 / fastest if 0.4 / fastest < 1e-3 else 1e-3)
    assert ok.fastest_pole == pytest.approx(fastest) and not any("dt =" in w for w in ok.summary()["warnings"])
    bad = simulate(v, "yaw-step", duration=1.0, dt=0.01)
    assert any("is long for this controller" in w and "dt |lambda| = 1.65" in w for w in bad.summary()["warnings"])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["yaw-step", "bracket-yaw"])
def test_vehicles_one_by_one_equal_the_batched_kernel(monkeypatch, scenario):
    """A short run of many vehicles whose batched kernel is not compiled flies them one at a time
    through the one-vehicle variant: the same bits as the batched variant (noise, mismatch, schedules)."""
    from ionocraft.simulation import kernel

    designs = [load_vehicle("paper-ehdav", {"alpha": a}) for a in np.linspace(0.25, 0.45, 70)]
    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05, sensor_noise_std=[1e-4] * 12)
    kwargs = {"uncertainty": unc, "seed": 4, "model": "rigid_body", "progress": False}
    if scenario == "yaw-step":
        kwargs["duration"] = 0.3
    with kernel.prefer_batched():
        batched = simulate(designs, scenario, **kwargs)
    calls = []
    one_by_one = kernel._one_by_one
    monkeypatch.setitem(kernel._ONE_BY_ONE, "seconds", 0.0)         # whatever this process flew before
    monkeypatch.setattr(kernel, "_ready", lambda dispatcher, args: False)
    monkeypatch.setattr(kernel, "_one_by_one", lambda *a: calls.append(1) or one_by_one(*a))
    alone = simulate(designs, scenario, **kwargs)
    assert calls, "the one-by-one path was not taken"
    for name in ("states", "thrust_commanded", "thrust_applied", "saturated_time", "run_time"):
        np.testing.assert_array_equal(getattr(alone, name), getattr(batched, name))
    assert alone.stop_reason == batched.stop_reason


@pytest.mark.parametrize("scenario, kwargs", [
    ("yaw-step", {"duration": 0.4}),
    ("hover-recovery", {"duration": 0.3, "model": "rigid_body", "seed": 3, "sensor_noise_std": [2e-4] * 12,
                        "thrust_gain": [1.05, 0.97, 1.0, 1.02]}),
    ("yaw-step", {"duration": 0.3, "actuation": "current", "vehicle": "berkeley-2018"}),
    ("bracket-yaw", {"duration": 0.06, "dt": 2e-4, "model": "rigid_body"}),  # open-loop schedule, hold "none"
    ("hover-recovery", {"duration": 0.3, "attitude_limit": 0.05}),       # stops on the attitude limit
])
def test_an_interpreted_first_run_equals_the_compiled_kernel(monkeypatch, tmp_path, scenario, kwargs):
    """While its variant is not compiled, a short one-vehicle run is made by CPython from the kernel's own
    source (sooner than compiling): the same bits as the compiled kernel, for noise, mismatch, supply
    actuation, an open-loop schedule evaluated at every stage and a vehicle that stops."""
    from ionocraft.simulation import kernel

    kwargs = dict(kwargs)
    vehicle = load_vehicle(kwargs.pop("vehicle", "paper-ehdav"), {"alpha": 0.3})
    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(tmp_path))
    compiled = simulate(vehicle, scenario, progress=False, **kwargs)        # INTERPRET_SECONDS = 0 (conftest)
    monkeypatch.setattr(kernel, "INTERPRET_SECONDS", 60.0)
    monkeypatch.setattr(kernel, "_ready", lambda dispatcher, args: False)
    monkeypatch.setattr(kernel, "_INTERPRETED", {})
    interpreted = simulate(vehicle, scenario, progress=False, **kwargs)
    assert kernel._INTERPRETED, "the interpreted path was not taken"
    for name in ("states", "thrust_commanded", "thrust_applied", "saturated_time", "run_time"):
        np.testing.assert_array_equal(getattr(interpreted, name), getattr(compiled, name))
    assert interpreted.stop_reason == compiled.stop_reason
    if "attitude_limit" in kwargs:
        assert compiled.stop_reason[0].startswith("diverged: pitch or roll")


def test_interpreted_runs_end_once_they_have_cost_a_compilation(monkeypatch, tmp_path):
    """The interpreted seconds of a variant are summed on disk; past INTERPRET_SECONDS it is compiled."""
    import json

    from ionocraft.simulation import kernel

    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(kernel, "INTERPRET_SECONDS", 60.0)
    monkeypatch.setattr(kernel, "_ready", lambda dispatcher, args: False)
    monkeypatch.setattr(kernel, "_INTERPRETED", {})
    simulate(EHDAV, "yaw-step", duration=0.2, progress=False)
    (log,) = tmp_path.glob("kernel-interpreted-*.json")
    spent = json.loads(log.read_text())["seconds"]
    assert 0.0 < spent < 60.0
    simulate(EHDAV, "yaw-step", duration=0.2, progress=False)
    assert json.loads(log.read_text())["seconds"] > spent                # summed over runs
    # budget spent: compiled (no interpreted run: the log is not touched)
    monkeypatch.setattr(kernel, "INTERPRET_SECONDS", json.loads(log.read_text())["seconds"])
    monkeypatch.setattr(kernel, "_INTERPRETED", {})
    simulate(EHDAV, "yaw-step", duration=0.2, progress=False)
    assert not kernel._INTERPRETED
    # a run expected to take longer than the budget alone is compiled too, and so is one with nowhere to count
    monkeypatch.setattr(kernel, "INTERPRET_SECONDS", 60.0)
    assert not kernel._interpret_instead((0, "thrust", False), None, (), work=10**9)
    monkeypatch.setattr(kernel, "_interpreted_log", lambda variant: None)
    simulate(EHDAV, "yaw-step", duration=0.2, progress=False)
    assert not kernel._INTERPRETED


def test_long_runs_and_many_short_ones_compile_the_batched_kernel(monkeypatch):
    from ionocraft.simulation import kernel

    monkeypatch.setattr(kernel, "_ready", lambda dispatcher, args: False)
    monkeypatch.setitem(kernel._ONE_BY_ONE, "seconds", 0.0)
    monkeypatch.setattr(kernel, "_one_by_one", lambda *a: pytest.fail("one by one"))
    monkeypatch.setattr(kernel, "BATCH_COMPILE_WORK", 1000)
    simulate(EHDAV, "hover-recovery", duration=0.1, n_vehicles=20, progress=False)      # 2,000 vehicle-steps
    monkeypatch.setattr(kernel, "BATCH_COMPILE_WORK", 10**12)
    with kernel.prefer_batched():
        simulate(EHDAV, "hover-recovery", duration=0.1, n_vehicles=20, progress=False)
    # a process that has spent BATCH_COMPILE_SECONDS flying short runs one by one compiles the batched variant
    monkeypatch.setitem(kernel._ONE_BY_ONE, "seconds", kernel.BATCH_COMPILE_SECONDS)
    simulate(EHDAV, "hover-recovery", duration=0.1, n_vehicles=20, progress=False)


def test_kernel_cache_names_follow_the_sources_it_compiles(monkeypatch):
    """numba's cache checks only kernel.py: the law's and the model's sources are in the cached names."""
    from pathlib import Path

    from ionocraft.simulation import kernel

    tag = kernel._compiled_sources_tag()
    assert kernel._runner(1, 0, "thrust", False).py_func.__qualname__.endswith(tag)
    assert kernel.adaptive_functions()[0].py_func.__qualname__.endswith(tag)
    real = Path.read_bytes
    for name in ("law.py", "dynamics.py", "airframe.py", "thruster.py"):
        monkeypatch.setattr(Path, "read_bytes", lambda self, n=name: real(self) + (b"#" if self.name == n else b""))
        assert kernel._compiled_sources_tag() != tag


def test_kernel_helpers_are_compiled_for_compiled_callers_only():
    """The helpers LLVM inlines are compiled without CPython/C wrappers (seconds of a first compilation): a
    compiled caller runs them; a call from Python raises instead of jumping to a wrapper that is not there."""
    import numba

    from ionocraft.simulation import kernel

    def twice_plus_one(x):
        return 2.0 * x + 1.0

    helper = kernel._scalar(twice_plus_one)

    @numba.njit
    def caller(x):
        return helper(x) - 1.0

    assert caller(3.0) == 6.0
    (cres,) = helper.overloads.values()
    assert cres.fndesc.llvm_cpython_wrapper_name not in cres.library.get_llvm_str()
    with pytest.raises(TypeError, match="compiled code only"):
        helper(3.0)
    # the one-vehicle variant's helpers are such dispatchers too (the memo shared by the variants)
    kernel._runner(1, 0, "thrust", False).py_func       # made (not compiled) on first use
    made = [entry[2] for entry in kernel._FORCEINLINE_MEMO.values() if len(entry) == 3]
    assert made and all(isinstance(d, kernel._CompiledCallersOnly) for d in made)


def test_a_run_that_shows_its_progress_says_first_what_it_estimates(capsys):
    """Issue 28 item 2: a long run says its size and estimate before its setup (the controllers of a million
    vehicles), not only once the progress bar starts."""
    simulate(EHDAV, "hover-recovery", duration=0.01, n_vehicles=3, progress=True)
    first = capsys.readouterr().err.splitlines()[0]
    assert first.startswith("simulating 3 vehicles x 10 steps of 0.001 s: about ") and first.endswith("(estimate)")
    simulate(EHDAV, "hover-recovery", duration=0.01, n_vehicles=3, progress=False)
    assert capsys.readouterr().err == ""


def test_simulate_and_resolve_options_take_the_same_keywords():
    """simulate passes its keywords on as they are (locals()): the two signatures are one list."""
    import inspect

    from ionocraft.simulation.options import resolve_options

    assert inspect.signature(simulate) == inspect.signature(resolve_options)


def test_the_adaptive_estimate_counts_its_records_and_refuses_in_one_line(monkeypatch):
    """Issue 28 item 4: the adaptive method evaluates the law once per record after the solve (~0.1 ms
    each): --dt 1e-12 keeps 2.56 M records (minutes), which its estimate (the solve alone, ~1.5 s) missed."""
    import ionocraft.io.progress as progress
    import ionocraft.simulation.core as core
    from ionocraft.errors import WorkTooLargeError
    from ionocraft.simulation import estimate_work

    _, rk4 = estimate_work(1, 4, 5_000_000_000_000, 2_560_001, method="rk4", duration=5.0)
    _, adaptive = estimate_work(1, 4, 5_000_000_000_000, 2_560_001, method="adaptive", duration=5.0)
    _, few = estimate_work(1, 4, 5_000, 5_001, method="adaptive", duration=5.0)
    assert rk4 > 86400 and 300 < adaptive < 900 and few < 3.0
    monkeypatch.setattr(progress, "LONG_SECONDS", 60.0)       # the refusal itself, before anything runs

    def ran(*args, **kwargs):
        raise AssertionError("ran without refusing")

    monkeypatch.setattr(core, "_run_adaptive", ran)
    with pytest.raises(WorkTooLargeError) as err:
        simulate(EHDAV, "hover-recovery", method="adaptive", dt=1e-12)
    text = str(err.value)
    assert "\n" not in text and "is estimated to take" in text and "2,560,001 records" in text
    assert "--record-every" in text and "--yes" in text


def test_an_adaptive_run_of_too_many_steps_takes_its_metrics_on_the_records(monkeypatch):
    """Beyond ADAPTIVE_EVERY_STEP_LIMIT steps of dt the adaptive method samples its records only (a law call
    each): the metrics are the records' and the warning says so."""
    import dataclasses

    import ionocraft.simulation.runners as runners

    monkeypatch.setattr(runners, "ADAPTIVE_EVERY_STEP_LIMIT", 10)
    r = simulate(EHDAV, "hover-recovery", duration=0.2, method="adaptive", record_every=20)
    assert r.step_metrics["every_steps"] == 20
    on_records = dataclasses.replace(r, step_metrics=None).vehicle_metrics()
    for key in ("max_abs_attitude_rad", "final_position_error_m", "max_abs_yaw_error_rad"):
        np.testing.assert_array_equal(r.vehicle_metrics()[key], on_records[key])
    assert any("taken on those samples" in w for w in r.run_warnings())
