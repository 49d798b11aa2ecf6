"""Any attitude: the quaternion model, the geometric SO(3) controller, flips (issue 14, item 3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ionocraft.control.geometric import attitude_errors, geometric_controller, geometric_thrust
from ionocraft.errors import ParameterError
from ionocraft.model.airframe import (
    body_rate_coupling,
    body_rates,
    euler_from_quaternion,
    quaternion_from_euler,
    rotate_by_quaternion,
    rotation_body_to_world,
)
from ionocraft.model.dynamics import (
    euler_state,
    model_function,
    quaternion_state,
    quaternion_state_derivative,
)
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate
from ionocraft.simulation.quaternion import flip_maneuver, tilt_angle


@pytest.fixture(scope="module")
def ehdav():
    return load_vehicle("paper-ehdav")


@pytest.fixture(scope="module")
def flip_run(ehdav):
    return simulate(ehdav, "flip", model="quaternion", controller="geometric", record_every=1)


def _euler_angles(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-3.1, 3.1, n), rng.uniform(-1.55, 1.55, n), rng.uniform(-3.1, 3.1, n)


def test_quaternion_conversions_agree_with_scipy():
    """z-y-x Euler angles -> quaternion -> rotation, against scipy.spatial.transform (an independent route)."""
    roll, pitch, yaw = _euler_angles(500, seed=1)
    q = quaternion_from_euler(roll, pitch, yaw)
    ref = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1))
    q_ref = ref.as_quat()[:, [3, 0, 1, 2]]
    q_ref *= np.sign(q_ref[:, :1]) * np.sign(q[:, :1])
    np.testing.assert_allclose(q, q_ref, atol=1e-15)
    np.testing.assert_allclose(rotation_body_to_world(pitch, roll, yaw), ref.as_matrix(), atol=1e-15)
    v = np.random.default_rng(2).normal(size=(500, 3))
    rotated = np.stack(rotate_by_quaternion(*q.T, *v.T), axis=1)
    np.testing.assert_allclose(rotated, ref.apply(v), atol=1e-14)
    back = np.stack(euler_from_quaternion(q), axis=1)
    np.testing.assert_allclose(back, np.stack([roll, pitch, yaw], axis=1), atol=1e-13)


def test_the_kernels_arithmetic_atan2_is_within_2_ulp_of_the_math_librarys():
    import math

    from ionocraft.model.airframe import atan2_arithmetic

    rng = np.random.default_rng(5)
    ys = np.concatenate([rng.normal(size=20000), rng.uniform(-1e-8, 1e-8, 5000), [0.0, -0.0, 1.0, -1.0, 1e-300]])
    xs = np.concatenate([rng.normal(size=20000), rng.uniform(-1, 1, 5000), [1.0, -1.0, 0.0, 0.0, -1.0]])
    for y, x in zip(ys.tolist(), xs.tolist()):
        ref = math.atan2(y, x)
        assert abs(atan2_arithmetic(y, x) - ref) <= 2 * math.ulp(ref), (y, x)


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_gimbal_lock_gives_the_same_rotation_with_yaw_zero(pitch):
    q = quaternion_from_euler(0.7, pitch, 0.3)
    roll, p, yaw = euler_from_quaternion(q)
    assert yaw == 0.0 and p == pytest.approx(pitch, abs=1e-7)
    np.testing.assert_allclose(rotation_body_to_world(p, roll, yaw), rotation_body_to_world(pitch, 0.7, 0.3),
                               atol=1e-7)


def test_the_quaternion_model_is_the_rigid_body_model_in_other_coordinates():
    """Same accelerations, body-rate derivative = d/dt E(eta) eta', quaternion rate = d/dt q(eta) (differences)."""
    rng = np.random.default_rng(3)
    n = 300
    x = rng.normal(size=(n, 12))
    x[:, 6], x[:, 8], x[:, 10] = rng.uniform(-1.4, 1.4, n), rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    w = rng.normal(size=(n, 6)) * 1e-3
    mass, inertia = rng.uniform(5e-5, 2e-4, n), rng.uniform(4e-10, 2e-9, (n, 3))
    damping = rng.uniform(0, 1e-5, (n, 6)) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    wind = rng.normal(size=(n, 3)) * 0.1
    airspeed = x.copy()
    airspeed[:, [1, 3, 5]] -= wind
    euler = np.stack(model_function("rigid_body")(*airspeed.T, *w.T, mass, *inertia.T, *damping.T, 9.81), axis=1)
    euler[:, [0, 2, 4]] = x[:, [1, 3, 5]]
    xq = quaternion_state(x)
    dq = quaternion_state_derivative(xq, w, mass, inertia, damping, 9.81, wind=wind)
    np.testing.assert_allclose(dq[:, 0:3], x[:, [1, 3, 5]], rtol=0, atol=0)
    scale = np.abs(euler[:, [1, 3, 5]]).max()
    np.testing.assert_allclose(dq[:, 3:6], euler[:, [1, 3, 5]], rtol=0, atol=1e-14 * scale)
    cp, sp, cr, sr = np.cos(x[:, 6]), np.sin(x[:, 6]), np.cos(x[:, 8]), np.sin(x[:, 8])
    w_dot = (np.stack(body_rates(cp, sp, cr, sr, euler[:, 7], euler[:, 9], euler[:, 11]), axis=1)
             + np.stack(body_rate_coupling(cp, sp, cr, sr, x[:, 7], x[:, 9], x[:, 11]), axis=1))
    np.testing.assert_allclose(dq[:, 10:13], w_dot, rtol=0, atol=1e-13 * np.abs(w_dot).max())
    h = 1e-6
    step = np.zeros_like(x)
    step[:, [6, 8, 10]] = x[:, [7, 9, 11]]
    fd = (quaternion_state(x + h * step)[:, 6:10] - quaternion_state(x - h * step)[:, 6:10]) / (2 * h)
    np.testing.assert_allclose(dq[:, 6:10], fd, atol=1e-8)
    np.testing.assert_allclose(euler_state(xq), x, atol=1e-12)


def test_closed_loop_runs_of_both_models_converge_to_each_other(ehdav):
    """The same LQR flown in both parametrizations: the difference is RK4's, falling as dt^4."""
    diffs = []
    for dt in (1e-3, 2.5e-4):
        kw = dict(duration=0.3, dt=dt, record_every=int(round(1e-2 / dt)))
        a = simulate(ehdav, "hover-recovery", model="quaternion", **kw)
        b = simulate(ehdav, "hover-recovery", model="rigid_body", **kw)
        assert a.stop_reason == b.stop_reason == ["completed"]
        diffs.append(np.abs(a.states - b.states).max())
    assert diffs[0] < 1e-6
    assert diffs[0] / diffs[1] > 100            # 4^4 = 256 for fourth order


def test_geometric_controller_holds_hover_with_the_trim_thrust(ehdav):
    ctrl = geometric_controller([ehdav])
    u = geometric_thrust(ctrl, quaternion_state(np.zeros((1, 12))), np.zeros((1, 12)))
    np.testing.assert_allclose(u[0], hover_trim(ehdav).thrust, rtol=1e-12)
    r = simulate(ehdav, "hover-recovery", model="quaternion", controller="geometric", duration=0.2,
                 initial_state=np.zeros(12))
    assert np.abs(r.states).max() < 1e-12


def test_attitude_error_is_the_sine_of_the_rotation_angle():
    """|e_R| = sin(angle) about the rotation's axis (Lee et al. 2010), checked with scipy's rotation vectors."""
    rng = np.random.default_rng(5)
    a = Rotation.random(200, random_state=rng)
    b = Rotation.random(200, random_state=rng)
    e_R, _ = attitude_errors(a.as_matrix(), b.as_matrix(), np.zeros((200, 3)))
    rel = (b.inv() * a).as_rotvec()            # R_d^T R as a rotation vector, body axes
    angle = np.linalg.norm(rel, axis=1)
    np.testing.assert_allclose(np.linalg.norm(e_R, axis=1), np.sin(angle), atol=1e-12)
    np.testing.assert_allclose(e_R, np.sin(angle)[:, None] * rel / angle[:, None], atol=1e-12)


def test_a_flip_passes_pitch_90_and_comes_back_to_hover(ehdav, flip_run):
    r = flip_run
    assert r.stop_reason == ["completed"]
    tilt = tilt_angle(r.attitude[0, :, :4])
    assert np.degrees(tilt.max()) > 170
    s = r.summary()
    assert s["target_reached"] and s["max_tilt"] == pytest.approx(tilt.max())
    flip = flip_maneuver(geometric_controller([ehdav]))
    after = r.time > flip.start + flip.duration + 0.5
    assert np.abs(r.states[0, after][:, [0, 2, 4]]).max() < 5e-3
    assert r.provenance["settings"]["maneuver"]["duration_s"] == pytest.approx(flip.duration)


def test_the_flips_thrusts_replayed_open_loop_give_the_same_flight_and_stop_the_euler_model(ehdav, flip_run):
    """One law, one plant: the recorded applied thrusts flown open loop reproduce the flip bit for bit; the
    rigid_body (Euler) model stops where its parametrization is singular."""
    r = flip_run
    u, t = r.thrust_applied[0][:-1], r.time[:-1]
    replay = simulate(ehdav, thrust=u, thrust_times=t, model="quaternion", duration=float(r.time[-1]), dt=r.dt)
    np.testing.assert_array_equal(replay.attitude, r.attitude)
    euler = simulate(ehdav, thrust=u, thrust_times=t, model="rigid_body", duration=float(r.time[-1]), dt=r.dt,
                     hold="step")
    assert "pitch reached +-90 deg" in euler.stop_reason[0]
    np.testing.assert_allclose(euler.states[0, :20], r.states[0, :20], atol=1e-9)


def test_roll_recovery_from_120_degrees(ehdav):
    r = simulate(ehdav, "roll-recovery", model="quaternion", controller="geometric", duration=0.7)
    assert r.stop_reason == ["completed"] and r.summary()["target_reached"]
    assert r.summary()["max_tilt"] == pytest.approx(2 * np.pi / 3, rel=1e-9)


def test_a_batch_is_its_vehicles_flown_alone(ehdav):
    batch = simulate(ehdav, "roll-recovery", model="quaternion", controller="geometric", duration=0.3,
                     n_vehicles=3, thrust_gain=[[1.0] * 4, [1.05] * 4, [0.95] * 4])
    for i, g in enumerate((1.0, 1.05, 0.95)):
        one = simulate(ehdav, "roll-recovery", model="quaternion", controller="geometric", duration=0.3,
                       thrust_gain=[g] * 4)
        np.testing.assert_array_equal(batch.attitude[i], one.attitude[0])


def test_the_kernel_sees_the_gimbal_lock_as_numpy_does(ehdav):
    """Vehicles exactly at pitch +-90 deg among others (one block): the kernel's angles of the quaternion are
    those of euler_from_quaternion, the locked ones with yaw 0 (its fallback loop, apart from the vectorized one)."""
    x0 = np.zeros((4, 12))
    x0[:, 6] = [np.pi / 2, 0.3, -np.pi / 2, -0.2]         # pitch
    x0[:, 8] = [0.7, 0.1, -0.4, 0.5]                       # roll
    x0[:, 10] = [0.3, -0.6, 0.2, 1.0]                      # yaw
    hover = np.tile(hover_trim(ehdav).thrust, (2, 1))
    r = simulate(ehdav, thrust=hover, thrust_times=[0.0, 1.0], model="quaternion", duration=0.002, dt=1e-3,
                 n_vehicles=4, initial_state=x0, record_every=1)
    roll, pitch, yaw = euler_from_quaternion(r.attitude[:, 0, :4])
    np.testing.assert_allclose(r.states[:, 0, 6], pitch, atol=1e-12)
    np.testing.assert_allclose(r.states[:, 0, 8], roll, atol=1e-12)
    np.testing.assert_allclose(r.states[:, 0, 10], yaw, atol=1e-12)
    assert r.states[0, 0, 10] == 0.0 and r.states[2, 0, 10] == 0.0 and np.isfinite(r.states).all()


@pytest.mark.parametrize("kwargs, text", [
    (dict(model="euler"), "unknown model 'euler'"),
    (dict(model="quaternion", controller="cascaded", method="adaptive"), "acts once per step"),
    (dict(model="quaternion", controller="cascaded", hold="none"), "hold must be 'step'"),
])
def test_bad_combinations_get_one_line(ehdav, kwargs, text):
    with pytest.raises(ParameterError, match=text):
        simulate(ehdav, "hover-recovery", **kwargs)


def test_scenarios_say_what_they_need(ehdav):
    with pytest.raises(ParameterError, match="needs --model quaternion"):
        simulate(ehdav, "flip")
    with pytest.raises(ParameterError, match="flown by a controller of attitude maneuvers .*--controller geometric"):
        simulate(ehdav, "flip", model="quaternion")


def test_cli_flip_writes_the_quaternion_columns(tmp_path, cli):
    out = tmp_path / "flip.csv"
    res = cli("simulate", "paper-ehdav", "--scenario", "flip", "--model", "quaternion", "--controller", "geometric",
              "--duration", "0.3", "--csv", str(out), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["max_tilt"] > np.radians(170) and summary["stop_reason"] == "completed"
    header = out.read_text().splitlines()[1].split(",")
    assert header[-7:] == ["quaternion_w", "quaternion_x", "quaternion_y", "quaternion_z", "roll_rate_body_rad_per_s",
                           "pitch_rate_body_rad_per_s", "yaw_rate_body_rad_per_s"]
    bad = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--controller", "cascaded", "--method",
              "adaptive", "--csv", str(tmp_path / "x.csv"))
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()
