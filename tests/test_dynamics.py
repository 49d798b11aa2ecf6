"""Equations of motion: batching, the two models, and an independent rigid-body check."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ionocraft.errors import ParameterError
from ionocraft.model import airframe
from ionocraft.model.airframe import rotation_body_to_world
from ionocraft.model.dynamics import state_derivative, vehicle_derivative
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle

RNG = np.random.default_rng(7)
PARAMS = dict(mass=2e-3, inertia=np.array([1e-7, 2e-7, 3e-7]), damping=np.zeros(6), gravity=9.81)


def random_states(n, scale=0.4):
    return RNG.normal(size=(n, 12)) * scale


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_batched_equals_single(model):
    x = random_states(5)
    w = RNG.normal(size=(5, 6)) * 1e-3
    batch = state_derivative(x, w, model=model, **PARAMS)
    for i in range(5):
        single = state_derivative(x[i:i + 1], w[i:i + 1], model=model, **PARAMS)
        np.testing.assert_allclose(batch[i], single[0], rtol=1e-14)
    assert state_derivative(x[0], w[0], model=model, **PARAMS).shape == (12,)


def test_batched_parameters_broadcast():
    x = random_states(3)
    w = RNG.normal(size=(3, 6)) * 1e-3
    masses = np.array([1e-3, 2e-3, 4e-3])
    out = state_derivative(x, w, mass=masses, inertia=PARAMS["inertia"], damping=np.zeros(6), gravity=9.81)
    for i, m in enumerate(masses):
        one = state_derivative(x[i], w[i], mass=m, inertia=PARAMS["inertia"], damping=np.zeros(6), gravity=9.81)
        np.testing.assert_allclose(out[i], one)


def test_hover_is_equilibrium_for_presets():
    for name in ("paper-quadcopter", "paper-ehdav"):
        v = load_vehicle(name)
        trim = hover_trim(v)
        for model in ("paper", "rigid_body"):
            xdot = vehicle_derivative(v, trim.state, trim.thrust, model)
            assert np.abs(xdot).max() < 1e-9


def test_paper_model_is_torque_over_inertia_with_damping():
    damping = np.array([0.1, 0.2, 0.3, 1e-6, 2e-6, 3e-6])
    x = random_states(1)[0]
    w = np.array([0, 0, 0.02, 1e-4, 2e-4, 3e-4])
    xdot = state_derivative(x, w, mass=2e-3, inertia=PARAMS["inertia"], damping=damping, gravity=9.81)
    jx, jy, jz = PARAMS["inertia"]
    assert xdot[7] == pytest.approx((w[4] - damping[4] * x[7]) / jy)   # pitch about y
    assert xdot[9] == pytest.approx((w[3] - damping[3] * x[9]) / jx)   # roll about x
    assert xdot[11] == pytest.approx((w[5] - damping[5] * x[11]) / jz)  # yaw about z
    # translation: R F_body / m - g e_z - B v / m (eq. 25)
    rot = rotation_body_to_world(x[6], x[8], x[10])
    acc = rot @ w[:3] / 2e-3 - [0, 0, 9.81] - damping[:3] * x[[1, 3, 5]] / 2e-3
    np.testing.assert_allclose(xdot[[1, 3, 5]], acc)


def test_rotation_matches_eq_5():
    pitch, roll, yaw = 0.3, -0.2, 1.1
    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(rotation_body_to_world(pitch, roll, yaw), rz(yaw) @ ry(pitch) @ rx(roll))


def _euler_path(t):
    """A smooth attitude path (pitch, roll, yaw) and its rates, by hand."""
    angles = np.array([0.4 * np.sin(1.3 * t), -0.3 * np.cos(0.7 * t), 0.9 * t])
    rates = np.array([0.52 * np.cos(1.3 * t), 0.21 * np.sin(0.7 * t), 0.9 + 0 * t])
    return angles, rates


def _trig(pitch, roll):
    return np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)


def test_airframe_body_rates_against_the_rotation_matrix():
    """[w]x = R^T R' with R' by central differences of R(t): an independent route to E(roll, pitch)."""
    h = 1e-6
    for t in (0.0, 0.7, 2.3):
        (pitch, roll, yaw), (pitch_dot, roll_dot, yaw_dot) = _euler_path(t)
        rot = rotation_body_to_world(pitch, roll, yaw)
        r_dot = (rotation_body_to_world(*_euler_path(t + h)[0])
                 - rotation_body_to_world(*_euler_path(t - h)[0])) / (2 * h)
        skew = rot.T @ r_dot
        expected = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        w = airframe.body_rates(*_trig(pitch, roll), pitch_dot, roll_dot, yaw_dot)
        np.testing.assert_allclose(w, expected, atol=1e-8)
        # the inverse map returns the Euler rates
        np.testing.assert_allclose(airframe.euler_rates(*_trig(pitch, roll), *w), [pitch_dot, roll_dot, yaw_dot],
                                   rtol=1e-12, atol=1e-14)


def test_airframe_coupling_is_the_time_derivative_of_the_body_rates():
    """w' = E eta'' + E' eta': with eta'' = 0 (a straight line in angles), w' by finite differences is E' eta'."""
    h = 1e-6
    eta0, eta_dot = np.array([0.3, -0.4, 0.2]), np.array([0.7, -1.1, 0.5])

    def w_at(t):
        pitch, roll, _ = eta0 + t * eta_dot
        return np.array(airframe.body_rates(*_trig(pitch, roll), *eta_dot))

    numeric = (w_at(h) - w_at(-h)) / (2 * h)
    coupling = airframe.body_rate_coupling(*_trig(eta0[0], eta0[1]), *eta_dot)
    np.testing.assert_allclose(coupling, numeric, atol=1e-8)


def test_airframe_gyroscopic_torque_is_the_cross_product():
    w, inertia = np.array([0.3, -1.2, 0.8]), np.array([1e-7, 2e-7, 3.5e-7])
    np.testing.assert_allclose(airframe.gyroscopic_torque(*w, *inertia), np.cross(w, inertia * w), rtol=1e-14)
    assert set(airframe.make_kinematics()) == {"rotate_body_to_world", "body_rates", "body_rate_coupling",
                                               "euler_rates", "gyroscopic_torque", "rotate_by_quaternion",
                                               "quaternion_rate"}


def _reference_rigid_body(t, y, torque, inertia):
    """Independent route: rotation matrix and body rates, R' = R [w]x, J w' = tau - w x J w."""
    rot = y[:9].reshape(3, 3)
    w = y[9:]
    skew = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    wdot = (torque - np.cross(w, inertia * w)) / inertia
    return np.concatenate([(rot @ skew).ravel(), wdot])


def _euler_from_rotation(rot):
    pitch = -np.arcsin(rot[2, 0])
    roll = np.arctan2(rot[2, 1], rot[2, 2])
    yaw = np.arctan2(rot[1, 0], rot[0, 0])
    return pitch, roll, yaw


def test_rigid_body_against_rotation_matrix_integration():
    inertia = np.array([1.0, 2.0, 3.0])
    torque = np.array([0.3, -0.2, 0.1])
    pitch, roll, yaw = 0.2, -0.1, 0.3
    euler_rates = np.array([0.5, -0.4, 0.3])     # pitch_dot, roll_dot, yaw_dot
    x0 = np.zeros(12)
    x0[[6, 8, 10]] = pitch, roll, yaw
    x0[[7, 9, 11]] = euler_rates
    # body rates from Euler rates
    pd, rd, yd = euler_rates
    w0 = np.array([rd - yd * np.sin(pitch),
                   pd * np.cos(roll) + yd * np.sin(roll) * np.cos(pitch),
                   -pd * np.sin(roll) + yd * np.cos(roll) * np.cos(pitch)])
    wrench = np.concatenate([[0, 0, 0], torque])

    def ours(t, x):
        return state_derivative(x, wrench, mass=1.0, inertia=inertia, damping=np.zeros(6), gravity=0.0,
                                model="rigid_body")

    sol = solve_ivp(ours, (0, 1.0), x0, rtol=1e-11, atol=1e-12)
    ref = solve_ivp(_reference_rigid_body, (0, 1.0), np.concatenate([rotation_body_to_world(pitch, roll, yaw).ravel(), w0]),
                    args=(torque, inertia), rtol=1e-11, atol=1e-12)
    got = sol.y[[6, 8, 10], -1]
    expected = _euler_from_rotation(ref.y[:9, -1].reshape(3, 3))
    np.testing.assert_allclose(got, expected, atol=1e-8)


def test_rigid_body_conserves_angular_momentum_and_energy():
    inertia = np.array([1.0, 2.0, 3.0])
    x0 = np.zeros(12)
    x0[[6, 8, 10]] = 0.1, 0.2, -0.3
    x0[[7, 9, 11]] = 0.7, -0.5, 0.9

    def rhs(t, x):
        return state_derivative(x, np.zeros(6), mass=1.0, inertia=inertia, damping=np.zeros(6), gravity=0.0,
                                model="rigid_body")

    def invariants(x):
        pitch, roll, yaw = x[6], x[8], x[10]
        pd, rd, yd = x[7], x[9], x[11]
        w = np.array([rd - yd * np.sin(pitch), pd * np.cos(roll) + yd * np.sin(roll) * np.cos(pitch),
                      -pd * np.sin(roll) + yd * np.cos(roll) * np.cos(pitch)])
        momentum_world = rotation_body_to_world(pitch, roll, yaw) @ (inertia * w)
        return momentum_world, 0.5 * w @ (inertia * w)

    sol = solve_ivp(rhs, (0, 3.0), x0, rtol=1e-11, atol=1e-12)
    h0, e0 = invariants(sol.y[:, 0])
    h1, e1 = invariants(sol.y[:, -1])
    np.testing.assert_allclose(h1, h0, atol=1e-8)
    assert e1 == pytest.approx(e0, rel=1e-8)


def test_models_agree_near_hover_and_differ_away():
    v = load_vehicle("paper-ehdav")
    thrust = hover_trim(v).thrust
    x = np.zeros(12)
    x[[7, 9, 11]] = 1e-4, 1e-4, 1e-4
    a = vehicle_derivative(v, x, thrust, "paper")
    b = vehicle_derivative(v, x, thrust, "rigid_body")
    np.testing.assert_allclose(a, b, atol=1e-6)
    x[[6, 7, 8, 9, 11]] = 0.5, 2.0, 0.4, -3.0, 1.0
    a = vehicle_derivative(v, x, thrust, "paper")
    b = vehicle_derivative(v, x, thrust, "rigid_body")
    assert np.abs(a - b).max() > 1e-2


def test_bad_shapes_and_model():
    with pytest.raises(ParameterError, match="12 components"):
        state_derivative(np.zeros(11), np.zeros(6), **PARAMS)
    with pytest.raises(ParameterError, match="unknown model"):
        state_derivative(np.zeros(12), np.zeros(6), model="quaternion", **PARAMS)
    v = load_vehicle("paper-ehdav")
    with pytest.raises(ParameterError, match="4 components"):
        vehicle_derivative(v, np.zeros(12), np.zeros(3))
