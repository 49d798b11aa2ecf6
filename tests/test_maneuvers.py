"""Nonholonomic yaw by roll/pitch cycling: the loop, the thrust schedule, simulation against
the bracket prediction and the exact geometric phase, and the comparison with an LQR yaw step.

Hand derivation of the prediction (rigid_body model, flat vehicle, J_x = J_y = J):
with w_z = 0 conserved, yaw' = pitch' tan(roll)/cos(pitch) ~ roll pitch', so one closed
loop turns yaw by oint roll d pitch.  For roll = a (cos t - cos 2t), pitch = a (sin t - sin 2t / 2)
that is a^2 int_0^2pi (cos t - cos 2t)^2 dt = 2 pi a^2 (> 0: counter-clockwise).
In bracket form: xi_i = doubly integrated torque ~ J x angle, so the Levy area of
(xi_roll, xi_pitch) is about J_x J_y 2 pi a^2, and [[f, g_roll], [f, g_pitch]] has yaw
component 1/(J_x J_y) at hover (tests/test_lie.py derives it); the product is 2 pi a^2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ionocraft.control import planner, schedule
from ionocraft.errors import ParameterError
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import maneuvers as sim_maneuvers

J = 5.6e-10


@pytest.fixture(scope="module")
def flat():
    return load_vehicle("paper-ehdav", {"alpha": 0})


def test_loop_is_rest_to_rest_with_zero_mean_and_area_2pi_a2():
    a, nu = 0.1, 10.0
    t = np.linspace(0, 1 / nu, 20001)
    s = schedule.cycling_attitude(t, a, nu)
    for key in ("roll", "pitch", "roll_dot", "pitch_dot", "yaw_dot", "rate_x", "rate_y"):
        assert abs(s[key][0]) < 1e-12 and abs(s[key][-1]) < 1e-9
    assert abs(np.trapezoid(s["roll"], t)) < 1e-9 and abs(np.trapezoid(s["pitch"], t)) < 1e-9
    area = np.trapezoid(s["roll"] * s["pitch_dot"], t)
    assert area == pytest.approx(2 * math.pi * a ** 2, rel=1e-6)
    assert np.abs(s["roll"]).max() == pytest.approx(2 * a, rel=1e-6)


def test_loop_kinematics_by_hand():
    """Angles, w_z = 0 and the body rates written out in the test; derivatives by finite differences."""
    a, nu, h = 0.15, 3.0, 1e-7
    t = np.linspace(0.01, 0.3, 7)
    s = schedule.cycling_attitude(t, a, nu)
    th = 2 * math.pi * nu * t
    roll, pitch = a * (np.cos(th) - np.cos(2 * th)), a * (np.sin(th) - np.sin(2 * th) / 2)
    np.testing.assert_allclose(s["roll"], roll, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(s["pitch"], pitch, rtol=1e-13, atol=1e-15)
    yaw_dot = s["pitch_dot"] * np.tan(roll) / np.cos(pitch)
    np.testing.assert_allclose(s["yaw_dot"], yaw_dot, rtol=1e-12)
    np.testing.assert_allclose(-s["pitch_dot"] * np.sin(roll) + s["yaw_dot"] * np.cos(roll) * np.cos(pitch), 0,
                               atol=1e-13)
    np.testing.assert_allclose(s["rate_x"], s["roll_dot"] - yaw_dot * np.sin(pitch), rtol=1e-12)
    np.testing.assert_allclose(s["rate_y"], s["pitch_dot"] * np.cos(roll) + yaw_dot * np.sin(roll) * np.cos(pitch),
                               rtol=1e-12)
    plus, minus = schedule.cycling_attitude(t + h, a, nu), schedule.cycling_attitude(t - h, a, nu)
    for rate in ("rate_x", "rate_y"):
        np.testing.assert_allclose(s[rate + "_dot"], (plus[rate] - minus[rate]) / (2 * h), rtol=1e-6, atol=1e-6)


def test_geometric_phase_small_amplitude_and_frequency_independence():
    for a in (0.005, 0.01, 0.02):
        ratio = schedule.geometric_phase(a) / (2 * math.pi * a ** 2)
        assert 1 < ratio < 1 + 3 * a ** 2          # correction O(a^2), positive
    # the phase is the integral of yaw_dot over a cycle at any frequency
    t = np.linspace(0, 0.25, 40001)
    yaw = np.trapezoid(schedule.cycling_attitude(t, 0.2, 4.0)["yaw_dot"], t)
    assert yaw == pytest.approx(schedule.geometric_phase(0.2), rel=1e-7)


def test_schedule_realizes_the_wrench_and_clips(flat):
    sch = schedule.cycling_schedule(flat, 0.05, 5.0, n_cycles=3)
    assert not sch.saturated and sch.duration == pytest.approx(0.6)
    t = np.linspace(0, sch.duration, 301)
    u = sch(t)
    assert u.shape == (301, 4)
    wrench = u @ flat.allocation_matrix().T
    np.testing.assert_allclose(wrench[:, 2:5], sch.wrench(t)[:, 2:5], rtol=1e-9, atol=1e-15)
    lo, hi = flat.thrust_limits.T
    assert np.all(u >= lo) and np.all(u <= hi)
    np.testing.assert_allclose(sch(-1.0), sch(10.0))                       # hover outside the maneuver
    assert sch.yaw_torque_residual < 1e-25                                  # J_x = J_y: no yaw torque needed
    fast = schedule.cycling_schedule(flat, 0.2, 40.0)
    assert fast.saturated and fast.worst_excess > 0
    u = fast(np.linspace(0, fast.period, 500))
    assert np.all(u >= lo - 1e-18) and np.all(u <= hi + 1e-18)
    unequal = load_vehicle("paper-ehdav", {"alpha": 0, "J1": 8e-10})
    assert schedule.cycling_schedule(unequal, 0.05, 5.0).yaw_torque_residual > 0


def test_max_frequency_is_the_saturation_edge(flat):
    nu = planner.max_cycling_frequency(flat, 0.1)
    assert 1 < nu < 100
    assert not schedule.cycling_schedule(flat, 0.1, nu).saturated
    assert schedule.cycling_schedule(flat, 0.1, nu * 1.01).saturated


def test_simulated_yaw_agrees_with_bracket_prediction(flat):
    """The issue's test: sign and order of magnitude (here: within 1%) for small amplitude."""
    sch = schedule.cycling_schedule(flat, 0.02, 5.0, n_cycles=1)
    run = sim_maneuvers.simulate_cycling(sch, samples_per_cycle=200)
    pred = sim_maneuvers.bracket_prediction(sch)
    simulated = run.yaw_per_cycle[0]
    assert np.sign(simulated) == np.sign(pred.yaw) == 1
    assert simulated == pytest.approx(pred.yaw, rel=1e-2)
    # the pieces of the prediction, by hand
    assert pred.bracket[10] == pytest.approx(1 / J ** 2, rel=1e-12)
    assert pred.levy_area == pytest.approx(J ** 2 * 2 * math.pi * 0.02 ** 2, rel=2e-3)
    # the exact phase of the ideal loop: the simulation flies it (inverse dynamics exact)
    assert simulated == pytest.approx(schedule.geometric_phase(0.02), rel=1e-6)
    # back to level rest, altitude held
    assert np.abs(run.states[-1, [6, 7, 8, 9, 11]]).max() < 1e-8
    assert abs(run.states[-1, 4]) < 1e-9


def test_paper_model_cannot_turn(flat):
    sch = schedule.cycling_schedule(flat, 0.05, 5.0)
    run = sim_maneuvers.simulate_cycling(sch, model="paper", samples_per_cycle=100)
    assert np.abs(run.yaw).max() == 0.0
    assert sim_maneuvers.bracket_prediction(sch, model="paper").yaw == 0.0


def test_plan_turns_exactly_90_degrees(flat):
    sch = planner.plan_yaw_turn(flat, math.pi / 2, n_cycles=6)
    assert not sch.saturated
    assert 6 * schedule.geometric_phase(sch.amplitude) == pytest.approx(math.pi / 2, rel=1e-10)
    run = sim_maneuvers.simulate_cycling(sch, samples_per_cycle=100, rtol=1e-9, atol=1e-12)
    assert run.yaw[-1] == pytest.approx(math.pi / 2, rel=1e-6)
    np.testing.assert_allclose(run.yaw_per_cycle, math.pi / 12, rtol=1e-6)
    metrics = run.metrics()
    assert metrics["peak_roll_deg"] == pytest.approx(math.degrees(2 * sch.amplitude), rel=1e-3)
    assert metrics["thrust_impulse_Ns"] == pytest.approx(flat.weight * sch.duration, rel=0.05)
    with pytest.raises(ParameterError, match="more cycles"):
        planner.plan_yaw_turn(flat, 4 * math.pi, n_cycles=1)


def test_comparison_with_lqr_yaw_step(flat, tmp_path):
    angled = load_vehicle("paper-ehdav")
    cmp = sim_maneuvers.compare_yaw_turns(flat, angled, cycles=(4, 8), lqr_duration=0.2)
    cyc, lqr = cmp["table"]
    assert cyc["final_yaw_deg"] == pytest.approx(90, abs=1e-4)
    assert lqr["final_yaw_deg"] == pytest.approx(90, abs=0.1)
    assert 0 < lqr["settling_time_2pct_s"] < 0.2 and 0 < cyc["settling_time_2pct_s"] < 1
    assert cyc["peak_roll_deg"] > 10 and lqr["peak_roll_deg"] < 1          # cycling tilts, LQR does not
    assert not cyc["saturated"]
    assert [p["n_cycles"] for p in cmp["plans"]] == [4, 8]
    assert cmp["plans"][0]["time_s"] < cmp["plans"][1]["time_s"]            # fewer, bigger loops are faster
    path = sim_maneuvers.plot_comparison(cmp, tmp_path / "cmp.png")
    assert (tmp_path / "cmp.png").stat().st_size > 10_000 and path.endswith("cmp.png")


def test_sweep_and_figure(flat, tmp_path):
    sweep = sim_maneuvers.yaw_sweep(flat, amplitudes=[0.02, 0.3], frequencies=[5.0, 20.0])
    assert sweep.saturated.tolist() == [[False, False], [False, True]]
    np.testing.assert_allclose(sweep.yaw_per_cycle[:, 0], sweep.geometric, rtol=1e-6)
    assert sweep.yaw_per_cycle[0, 0] == pytest.approx(sweep.predicted[0, 0], rel=1e-2)
    assert sweep.time_to_90[0, 0] == pytest.approx(0.2 * (math.pi / 2) / sweep.yaw_per_cycle[0, 0])
    sim_maneuvers.plot_sweep(sweep, tmp_path / "sweep.png")
    assert (tmp_path / "sweep.png").stat().st_size > 10_000


def test_electrical_energy_where_the_vehicle_has_electrics():
    try:
        v = load_vehicle("berkeley-2018")
    except Exception:                                   # preset of the thruster-electrics issue
        pytest.skip("berkeley-2018 preset not available")
    if any(getattr(t, "electrical", None) is None for t in v.thrusters):
        pytest.skip("no thruster electrics")
    sch = schedule.cycling_schedule(v, 0.05, 5.0)
    run = sim_maneuvers.simulate_cycling(sch, samples_per_cycle=100)
    e = run.electrical_energy()
    # P = V I with I = F mu / (beta d): the energy lies between hover power at the lowest and highest voltage
    el = v.thrusters[0].electrical
    current = run.thrust.sum(axis=1) * el.mobility / (el.beta * el.gap)
    lo = np.trapezoid(current * el.onset_voltage, run.t)
    hi = np.trapezoid(current * el.max_voltage, run.t)
    assert lo < e < hi
    assert sim_maneuvers.simulate_cycling(schedule.cycling_schedule(load_vehicle("paper-ehdav", {"alpha": 0}), 0.05, 5.0),
                              samples_per_cycle=50).electrical_energy() is None


@pytest.mark.parametrize("call, pattern", [
    (lambda v: schedule.cycling_schedule(v, 0.0, 5.0), "amplitude"),
    (lambda v: schedule.cycling_schedule(v, 0.9, 5.0), "amplitude"),
    (lambda v: schedule.cycling_schedule(v, 0.1, -1.0), "frequency"),
    (lambda v: schedule.cycling_schedule(v, 0.1, 5.0, n_cycles=0), "n_cycles"),
])
def test_bad_maneuver_arguments(flat, call, pattern):
    with pytest.raises(ParameterError, match=pattern):
        call(flat)


def test_scenario_schedule_for_the_simulator(flat):
    plan = planner.plan_yaw_turn(flat, math.pi / 2, n_cycles=4)
    t = np.array([-1.0, 0.0, 0.3 * plan.duration, plan.duration + 1.0])
    u = planner.bracket_yaw_schedule(flat, t)
    assert u.shape == (4, 4)
    np.testing.assert_allclose(u, plan(t))
    np.testing.assert_allclose(u[0], u[-1])                    # hover before and after


def test_tilted_vehicle_allocation_realizes_the_loop_torques():
    """Issue 10 item 4: a 6 x N pseudo-inverse in mixed units traded the roll/pitch torques for horizontal
    force (0.1 % of the requested torque at alpha = 0.3); the loop allocates thrust and torques only."""
    tilted = load_vehicle("paper-ehdav", {"alpha": 0.3})
    sch = schedule.cycling_schedule(tilted, 0.05, 5.0)
    t = np.linspace(0, sch.period, 301)
    realized = sch(t) @ tilted.allocation_matrix().T
    want = sch.wrench(t)
    torque_scale = np.abs(want[:, 3:5]).max()
    np.testing.assert_allclose(realized[:, 3:6], want[:, 3:6], rtol=0, atol=1e-9 * torque_scale)
    np.testing.assert_allclose(realized[:, 2], want[:, 2], rtol=1e-12)
    assert sch.peak_horizontal_force > 0                          # the by-product of tilted thrusters
    assert schedule.cycling_schedule(load_vehicle("paper-ehdav", {"alpha": 0}), 0.05, 5.0).peak_horizontal_force == 0
    # four thrusters with yaw authority: the exact inverse of the rows force_z, roll, pitch, yaw
    rows = tilted.allocation_matrix()[2:]
    np.testing.assert_allclose(schedule.loop_allocation(tilted)[:, 2:] @ rows, np.eye(4), atol=1e-9)
    # the tilted vehicle flies the same loop as the flat one: same yaw per cycle, same saturation edge
    run = sim_maneuvers.simulate_cycling(sch, samples_per_cycle=200)
    assert run.yaw_per_cycle[0] == pytest.approx(schedule.geometric_phase(0.05), rel=1e-6)
    nu = planner.max_cycling_frequency(tilted, 0.1)
    assert 1 < nu < 100 and nu == pytest.approx(planner.max_cycling_frequency(load_vehicle("paper-ehdav",
                                                                                     {"alpha": 0}), 0.1), rel=0.05)


def test_vehicle_that_cannot_make_the_loop_torques_is_refused():
    from ionocraft.model.vehicle import vehicle_from_spec

    spec = dict(load_vehicle("paper-ehdav", {"alpha": 0}).spec)
    spec["thruster"] = [dict(t) for t in spec["thruster"]]
    spec["thruster"][1]["position"] = ["arm/2", 0.0, 0.0]          # every thruster on the x axis: no roll torque
    spec["thruster"][3]["position"] = ["-arm/2", 0.0, 0.0]
    inline = vehicle_from_spec(spec, {"alpha": 0}, source="test")
    with pytest.raises(ParameterError, match="roll torque") as err:
        schedule.cycling_schedule(inline, 0.05, 5.0)
    assert "\n" not in str(err.value) and "rank 2 of 3" in str(err.value)


def test_example_figures_check_the_folder_before_computing(tmp_path):
    import time

    from ionocraft.errors import OutputPathError

    blocker = tmp_path / "file"
    blocker.write_text("x")
    start = time.perf_counter()
    with pytest.raises(OutputPathError, match="is a file"):
        sim_maneuvers.write_example_figures(blocker)
    with pytest.raises(OutputPathError, match="cannot be created"):
        sim_maneuvers.write_example_figures(blocker / "out")
    assert time.perf_counter() - start < 2
