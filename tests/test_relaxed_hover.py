"""Relaxed hover (issue 29, item 3): spinning in place with thrusters lost, for any layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ionocraft.analysis.relaxed_hover import reduced_attitude_linearization, relaxed_hover
from ionocraft.errors import ParameterError
from ionocraft.model.dynamics import euler_state, quaternion_state_derivative
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate

EHDAV = load_vehicle("paper-ehdav")
QUAD = load_vehicle("paper-quadcopter")
YAW_DAMPING = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1e-4])      # N m s/rad about yaw, as Mueller and D'Andrea assume


@pytest.fixture(scope="module")
def ehdav_lost_1():
    return relaxed_hover(EHDAV, [1], starts=30)


def _spinning_state(solution):
    """Quaternion-model state at rest with the spin axis vertical and the body rates of the solution."""
    n = solution.axis_body
    up = np.array([0.0, 0.0, 1.0])
    axis = np.cross(n, up)
    angle = np.arccos(np.clip(n @ up, -1.0, 1.0))
    axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 0 else up
    q = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])
    return np.concatenate([np.zeros(6), q, solution.angular_velocity_body])


def test_the_ionocraft_without_thruster_1_spins_on_two_thrusters(ehdav_lost_1):
    """Two solutions, one per spin direction (no damping: the equations are even in the rate): thrusters 3 and 4
    carry the weight, 2 sits at zero, the axis is tilted toward the lost side."""
    res = ehdav_lost_1
    assert len(res.solutions) == 2 and res.reason == ""
    rates = sorted(s.rate_rad_s for s in res.solutions)
    assert rates[0] == pytest.approx(-rates[1], rel=1e-9) and abs(rates[1]) == pytest.approx(200.69, rel=1e-4)
    for s in res.solutions:
        assert s.thrust[0] == 0.0 and s.thrust[1] == 0.0 and s.family_dimension == 0
        assert s.thrust[2] == pytest.approx(s.thrust[3], rel=1e-9)
        force = EHDAV.allocation_matrix()[:3] @ s.thrust
        np.testing.assert_allclose(force, EHDAV.mass * EHDAV.gravity * s.axis_body, rtol=1e-12, atol=1e-18)
        assert s.margin_n == 0.0 and s.controllable      # PBH; the raw Kalman matrix has no rank (see below)


def test_substituted_into_the_rigid_body_equations_it_is_an_equilibrium(ehdav_lost_1):
    """The full quaternion model's derivative at the solution: no acceleration, no angular acceleration."""
    for s in ehdav_lost_1.solutions:
        x = _spinning_state(s)
        d = quaternion_state_derivative(x, EHDAV.allocation_matrix() @ s.thrust, EHDAV.mass, EHDAV.inertia,
                                        EHDAV.damping, EHDAV.gravity)
        assert np.abs(d[3:6]).max() < 1e-14 * EHDAV.gravity
        assert np.abs(d[10:13]).max() < 1e-15 * s.rate_rad_s ** 2


def test_flown_open_loop_it_stays_in_place(ehdav_lost_1):
    """Those thrusts from that state, open loop in the simulator: the vehicle holds its position for 2 s
    (within a nanometre; the spin is neutral, not damped)."""
    s = ehdav_lost_1.solutions[0]
    r = simulate(EHDAV, thrust=np.tile(s.thrust, (2, 1)), thrust_times=[0.0, 10.0], model="quaternion",
                 initial_state=euler_state(_spinning_state(s)), duration=2.0, dt=1e-4, record_every=100)
    assert r.stop_reason == ["completed"]
    assert np.abs(r.states[0][:, [0, 2, 4]]).max() < 1e-8


def test_a_healthy_vehicle_returns_its_level_hover():
    res = relaxed_hover(EHDAV, starts=20)
    level = [s for s in res.solutions if s.level]
    assert level and level[0].family_dimension >= 1
    np.testing.assert_allclose(level[0].thrust, hover_trim(EHDAV).thrust, rtol=1e-9)
    np.testing.assert_allclose(level[0].axis_body, [0.0, 0.0, 1.0], atol=1e-12)


def test_the_quadcopter_needs_yaw_damping_and_more_thrust_than_the_crazyflie_has():
    """Mueller and D'Andrea's solution: the rotor opposite the lost one off, the other pair at m g / 2, a spin
    at the rate where the yaw damping balances the rotor drag torque.  Without damping there is none (the
    gyroscopic torque has no component along the axis); with it, the Crazyflie's 0.144 N rotors are short of
    m g / 2 = 0.147 N: said in one line; with 0.2 N rotors it exists."""
    none = relaxed_hover(QUAD, [1], starts=20)
    assert not none.solutions and "no component along the spin axis" in none.reason
    short = relaxed_hover(QUAD, [1], damping=YAW_DAMPING, starts=20)
    assert not short.solutions and "above its limit 0.1437 N" in short.reason
    strong = load_vehicle("paper-quadcopter", {"max_thrust": 0.2})
    (s,) = relaxed_hover(strong, [1], damping=YAW_DAMPING, starts=30).solutions
    W = strong.allocation_matrix()
    half = strong.mass * strong.gravity / 2
    assert sorted(s.thrust.tolist()) == pytest.approx([0.0, 0.0, half, half], rel=1e-12, abs=1e-15)
    assert s.rate_rad_s == pytest.approx((W[5] @ s.thrust) / YAW_DAMPING[5], rel=1e-10)
    np.testing.assert_allclose(s.axis_body, [0.0, 0.0, 1.0], atol=1e-12)
    assert s.controllable


def test_the_reduced_attitude_linearization_matches_finite_differences(ehdav_lost_1):
    """A, B of the reduced attitude (up direction in body axes, body rates) against central differences of
    zeta' = zeta x w and J w' = tau - w x J w - D w, in the same tangent coordinates."""
    s = ehdav_lost_1.solutions[0]
    W = EHDAV.allocation_matrix()[:, 1:]
    J, D = np.asarray(EHDAV.inertia), np.asarray(EHDAV.damping)[3:]
    A, B = reduced_attitude_linearization(W, J, D, s.axis_body, s.rate_rad_s)
    n, w0, u0 = s.axis_body, s.angular_velocity_body, s.thrust[1:]
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    E = np.column_stack([e1, np.cross(n, e1)])

    def f(state, u):
        zeta = n + E @ state[:2]
        w = w0 + state[2:]
        dz = np.cross(zeta, w)
        dw = (W[3:] @ u - np.cross(w, J * w) - D * w) / J
        return np.concatenate([E.T @ dz, dw])

    h = 1e-6
    A_fd = np.column_stack([(f(h * e, u0) - f(-h * e, u0)) / (2 * h) for e in np.eye(5)])
    B_fd = np.column_stack([(f(np.zeros(5), u0 + hu * e) - f(np.zeros(5), u0 - hu * e)) / (2 * hu)
                            for e, hu in zip(np.eye(3), [1e-7] * 3)])
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(B, B_fd, rtol=1e-6, atol=1e-6 * np.abs(B).max())
    import control

    # python-control's Kalman matrix of the system in scaled time (t' = |A| t) and units (B to unit size): the
    # same verdict as the PBH test (the raw Kalman matrix of a fast spin spans 24 orders of magnitude)
    w = np.linalg.norm(A, 2)
    C = control.ctrb(A / w, B / np.linalg.norm(B, 2))
    rank = np.linalg.matrix_rank(C, tol=1e-9 * np.linalg.norm(C, 2))
    assert (rank == 5) == s.controllable


def test_bad_thruster_numbers_are_refused():
    with pytest.raises(ParameterError, match="thruster 7 does not exist: paper-ehdav has thrusters 1 to 4"):
        relaxed_hover(EHDAV, [7])
    with pytest.raises(ParameterError, match="given twice"):
        relaxed_hover(EHDAV, [1, 1])
    with pytest.raises(ParameterError, match="every thruster failed"):
        relaxed_hover(EHDAV, [1, 2, 3, 4])


def test_cli_json_text_and_exit_codes(cli):
    res = cli("relaxed-hover", "paper-ehdav", "--failed", "1", "--starts", "20", "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["failed_thrusters"] == [1] and d["n_solutions"] == 2
    assert abs(d["solutions"][0]["rate_rad_s"]) == pytest.approx(200.69, rel=1e-4)
    res = cli("relaxed-hover", "paper-quadcopter", "--failed", "1", "--damping", "yaw=1e-4", "--starts", "20")
    assert res.returncode == 1 and "no solution: the relaxed hover that needs the least" in res.stdout
    for bad, text in [(["--failed", "9"], "thruster 9 does not exist"), (["--failed", "x"], "not a thruster number"),
                      (["--damping", "yaw=-1"], "must be a finite number >= 0")]:
        res = cli("relaxed-hover", "paper-ehdav", *bad)
        assert res.returncode == 2 and text in res.stderr and "Traceback" not in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------ flying it (item 4): fail level, spin, hold

#: the lose-thruster scenario, shortened: thruster 1 off at 0.02 s, detected 2 ms later
SPIN_RUN = dict(model="quaternion", controller="relaxed-hover", faults="thruster=1,kind=off,at=0.02",
                detection_delay=0.002)


def _spin_figures(r):
    """(largest position error (m), final rate about the axis (rad/s), final tilt of the axis (deg))."""
    axis = np.array(r.provenance["settings"]["relaxed_hover"]["designs"][0]["axis_body"])
    q, w = r.attitude[0, -1, :4], r.attitude[0, -1, 4:]
    qw, v = q[0], q[1:]
    up = axis + 2 * qw * np.cross(v, axis) + 2 * np.cross(v, np.cross(v, axis))       # R n
    tilt = np.degrees(np.arccos(np.clip(up[2] / np.linalg.norm(up), -1, 1)))
    return float(np.max(np.linalg.norm(r.states[0][:, [0, 2, 4]], axis=1))), float(w @ axis), float(tilt)


def test_the_ionocraft_loses_thruster_1_spins_up_and_holds_position():
    r = simulate(EHDAV, "lose-thruster", duration=0.3, **SPIN_RUN)
    assert r.stop_reason == ["completed"] and r.dt == 1e-4
    drift, rate, tilt = _spin_figures(r)
    assert drift < 0.012 and -205 < rate < -180 and tilt < 2.0
    assert r.provenance["settings"]["relaxed_hover"]["switched"] == [
        {"time_s": 0.022, "failed": [1], "law": "relaxed hover (spinning)"}]
    assert np.all(r.thrust_applied[0, r.time > 0.021, 0] == 0.0)


def test_the_quadcopter_loses_a_rotor_spins_against_its_yaw_damping_and_holds_position():
    quad = QUAD.with_parameters(max_thrust=0.2)
    r = simulate(quad, "lose-thruster", duration=1.4, damping=YAW_DAMPING, **SPIN_RUN)
    assert r.stop_reason == ["completed"]
    drift, rate, tilt = _spin_figures(r)
    assert drift < 0.1 and abs(rate + 9.98) < 0.4
    assert np.linalg.norm(r.states[0, -1, [0, 2, 4]]) < 0.04


def test_the_spin_needs_a_model_with_the_gyroscopic_torque(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--controller", "relaxed-hover",
              "--fault", "thruster=1,kind=off,at=0.1", "--detect-delay", "0.002", "--duration", "0.2")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "gyroscopic torque" in res.stderr and "--model quaternion" in res.stderr
