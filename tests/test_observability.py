"""Observability from the vehicle's sensors: output equations, linear rank at hover, the nonlinear test."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from ionocraft.analysis.observability import observability
from ionocraft.errors import ParameterError
from ionocraft.model.linearization import jacobians
from ionocraft.model.sensors import SENSORS, output_names, sensor_outputs
from ionocraft.model.trim import hover_state, hover_trim
from ionocraft.model.vehicle import load_vehicle

DRAG = pathlib.Path(__file__).resolve().parents[1] / "examples" / "paper-ehdav-drag.toml"
IMU = ["gyro", "accelerometer"]


def _wrench(v):
    return v.allocation_matrix() @ hover_trim(v).thrust


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_output_jacobian_equals_finite_differences(model):
    """C from the Taylor route against central differences of the sensor equations on floats."""
    v = load_vehicle(DRAG)
    sensors = list(SENSORS)
    res = observability(v, sensors, model=model)
    x0, w = hover_state(), _wrench(v)
    fd = np.column_stack([(np.array(sensor_outputs(sensors, x0 + 1e-6 * e, w, v, model=model))
                           - np.array(sensor_outputs(sensors, x0 - 1e-6 * e, w, v, model=model))) / 2e-6
                          for e in np.eye(12)])
    np.testing.assert_allclose(res.C, fd, rtol=1e-6, atol=1e-8)
    assert res.C.shape == (len(output_names(sensors)), 12)


def test_accelerometer_reads_thrust_not_gravity():
    v = load_vehicle("paper-ehdav")
    tilted = hover_state()
    tilted[6] = 0.2                                   # pitched, same thrust: the reading does not change
    for x in (hover_state(), tilted):
        np.testing.assert_allclose(sensor_outputs(["accelerometer"], x, _wrench(v), v), [0, 0, v.gravity],
                                   atol=1e-12)


@pytest.mark.parametrize("path, sensors, rank, missing", [
    ("paper-ehdav", IMU, 3, ["x", "x_dot", "y", "y_dot", "z", "z_dot", "pitch", "roll", "yaw"]),
    (DRAG, IMU, 8, ["x", "y", "z", "yaw"]),
    (DRAG, IMU + ["magnetometer"], 9, ["x", "y", "z"]),
    (DRAG, IMU + ["position"], 11, ["yaw"]),
    ("paper-ehdav", IMU + ["position"], 11, ["yaw"]),
    ("paper-ehdav", IMU + ["position", "magnetometer"], 12, []),
    ("paper-ehdav", ["position", "attitude"], 12, []),
])
def test_which_states_the_sensors_see(path, sensors, rank, missing):
    res = observability(load_vehicle(path), sensors)
    assert (res.rank, res.unobservable_states) == (rank, missing)
    assert res.observable == (rank == 12)


@pytest.mark.parametrize("sensors", [IMU, IMU + ["flow"], IMU + ["altimeter", "magnetometer"]])
def test_rank_equals_the_observability_matrix_by_svd(sensors):
    """The dual controllability test against the plain observability matrix [C; CA; ...; CA^11] (scaled)."""
    v = load_vehicle(DRAG)
    res = observability(v, sensors)
    A, _ = jacobians(v)
    blocks = [res.C]
    for _ in range(11):
        blocks.append(blocks[-1] @ A)
    obs = np.vstack(blocks)
    scale = np.maximum(np.abs(obs).max(axis=0), 1e-300)            # column scaling: units
    obs = obs / scale
    obs = obs[np.any(obs != 0, axis=1)]
    obs = obs / np.linalg.norm(obs, axis=1, keepdims=True)
    sv = np.linalg.svd(obs, compute_uv=False)
    assert res.rank == int(np.sum(sv > 1e-9 * sv[0]))


def test_nonlinear_test_contains_the_linear_one():
    v = load_vehicle(DRAG, {"drag": 0.0})
    res = observability(v, IMU + ["position"], nonlinear=True, order=3)
    assert res.nonlinear_rank >= res.rank
    # at an equilibrium d(L_f^j h) = C A^j: the ranks by order are those of [C; CA; ...; CA^j]
    A, _ = jacobians(v)
    for j, r in res.rank_by_order.items():
        blocks = [res.C @ np.linalg.matrix_power(A, i) for i in range(j + 1)]
        obs = np.vstack(blocks)
        obs = obs / np.maximum(np.abs(obs).max(axis=0), 1e-300)
        obs = obs[np.any(obs != 0, axis=1)]
        obs = obs / np.linalg.norm(obs, axis=1, keepdims=True)
        sv = np.linalg.svd(obs, compute_uv=False)
        assert r == int(np.sum(sv > 1e-9 * sv[0])), j
    assert res.nonlinear_unobservable_states == ["yaw"]


def test_bad_input():
    v = load_vehicle("paper-ehdav")
    with pytest.raises(ParameterError, match="unknown sensor 'sonar'"):
        observability(v, ["gyro", "sonar"])
    with pytest.raises(ParameterError, match="listed twice"):
        observability(v, ["gyro", "gyro"])
    with pytest.raises(ParameterError, match="order must be"):
        observability(v, IMU, nonlinear=True, order=0)


def test_cli(cli):
    r = cli("observe", "paper-ehdav", "--sensors", "gyro,accelerometer,position,magnetometer", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for key in ("observability_rank", "n_states", "unobservable_states", "sensors", "unobservable_directions"):
        assert key in d
    assert (d["observability_rank"], d["n_states"], d["unobservable_states"]) == (12, 12, [])
    r = cli("observe", "paper-ehdav", "--sensors", "gyro,accelerometer")
    assert r.returncode == 1 and "rank 3 of 12 (NOT observable)" in r.stdout
    for args, message in ((("--sensors", "gyro,sonar"), "unknown sensor 'sonar'"),
                          (("--sensors", "gyro", "--nonlinear", "--order", "9"), "--order must be"),
                          (("--sensors", ""), "at least one sensor")):
        r = cli("observe", "paper-ehdav", *args)
        assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_sweep_metrics_observability_rank_and_stlc(tmp_path):
    from ionocraft.sweep import SweepSpec, read_results, run_sweep

    spec = SweepSpec.from_strings(grids=["alpha=-0.2:0.2:3"])
    out = tmp_path / "obs.csv"
    run_sweep(load_vehicle("paper-ehdav"), spec, ["observability_rank", "stlc"], str(out), workers=1,
              model="rigid_body")
    data = read_results(str(out))
    order = np.argsort(data["alpha"])
    assert list(np.asarray(data["observability_rank"])[order]) == [3, 3, 3]
    assert list(np.asarray(data["stlc"])[order]) == ["yes", "no", "yes"]          # alpha = 0: body yaw rate kept
    assert list(np.asarray(data["accessibility_rank"])[order]) == [12, 11, 12]
