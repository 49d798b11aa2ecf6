"""Sweep metrics of the other modules (ACAI, Gramian, hover power, closed loop) against their own APIs."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.errors import IonocraftError
from ionocraft.model.vehicle import batch_vehicles, load_vehicle
from ionocraft.sweep import SweepSpec, run_sweep


def _per_design(vehicle_name, spec, data):
    v = load_vehicle(vehicle_name)
    for i in range(len(data["design_id"])):
        yield i, v.with_parameters({p: float(data[p][i]) for p in spec.parameter_names})


def test_acai_and_gramian_match_their_modules():
    authority = pytest.importorskip("ionocraft.analysis.authority")
    gramian_mod = pytest.importorskip("ionocraft.analysis.gramian")
    from ionocraft.model.linearization import jacobians
    from ionocraft.sweep.metrics import GRAMIAN_HORIZON

    spec = SweepSpec.from_strings(grids=["alpha=-0.6,0,0.25,1.2", "max_thrust=0.2e-3,0.6e-3"])
    data = run_sweep("paper-ehdav", spec, ["acai", "gramian"], workers=1).data()
    infeasible = 0
    for i, v in _per_design("paper-ehdav", spec, data):
        res = authority.acai(v)
        assert data["acai"][i] == pytest.approx(res.value, rel=1e-9, abs=1e-15)
        assert data["acai_relative"][i] == pytest.approx(res.relative_margin, rel=1e-9, abs=1e-12)
        try:
            a, b = jacobians(v)
        except IonocraftError as exc:
            infeasible += 1
            assert str(exc) in data["status"][i] and np.isnan(data["gramian_trace"][i])
            continue
        g = gramian_mod.gramian(a, b, GRAMIAN_HORIZON)
        assert data["gramian_trace"][i] == pytest.approx(float(g.trace), rel=1e-9)
        assert data["gramian_min_eig"][i] == pytest.approx(float(g.min_eigenvalue), rel=1e-6, abs=0)
        assert data["gramian_log_det"][i] == pytest.approx(float(g.log_det), rel=1e-9)
    assert infeasible and np.any(data["acai"] < 0) and np.any(data["acai"] > 0)
    assert np.all(data["acai"][data["alpha"] == 0] == 0)        # no yaw authority when flat
    assert np.all(data["gramian_log_det"][data["alpha"] == 0] == -np.inf)


def test_batched_electrics_and_hover_power_match_sizing():
    sizing = pytest.importorskip("ionocraft.analysis.sizing")
    spec = SweepSpec.from_strings(grids=["alpha=0,0.3", "max_voltage=1800,2100,2500"],
                                  samples=["gap=uniform(300e-6, 700e-6)"], n_samples=3, seed=3)
    data = run_sweep("berkeley-2018", spec, ["hover_power", "hover_feasible"], workers=1).data()
    v0 = load_vehicle("berkeley-2018")
    bv = batch_vehicles(v0, {p: data[p] for p in spec.parameter_names})
    seen = set()
    for i, v in _per_design("berkeley-2018", spec, data):
        assert np.allclose(bv.max_thrust[i], v.thrust_limits[:, 1], rtol=1e-13)
        for key in ("gap", "townsend_C", "onset_voltage", "beta", "mobility", "max_voltage"):
            assert np.allclose(bv.electrical[key][i], [getattr(t.electrical, key) for t in v.thrusters])
        report = sizing.size_vehicle(v, tilt_parameter=None)
        if report.can_hover:
            seen.add("hover")
            assert data["hover_power"][i] == pytest.approx(float(np.sum(report.hover_power)), rel=1e-12)
            assert data["hover_current"][i] == pytest.approx(float(np.sum(report.hover_current)), rel=1e-12)
            assert data["hover_voltage"][i] == pytest.approx(float(np.max(report.hover_voltage)), rel=1e-12)
        else:
            seen.add("cannot")
            assert data["status"][i].startswith("failed: ") and np.isnan(data["hover_power"][i])
    assert seen == {"hover", "cannot"}
    # an electrical value out of its range is an invalid design, with the vehicle file's message
    bad = batch_vehicles(v0, {"max_voltage": np.array([2100.0, 1000.0])})
    with pytest.raises(IonocraftError) as info:
        v0.with_parameters({"max_voltage": 1000.0})
    assert bad.valid.tolist() == [True, False] and bad.errors[1] == str(info.value)


def test_hover_power_without_electrics_fails_cleanly():
    spec = SweepSpec.from_strings(grids=["alpha=0.1,0.2"])
    data = run_sweep("paper-ehdav", spec, ["hover_power", "hover_feasible"], workers=1).data()
    assert all("no thruster electrical data" in s for s in data["status"])
    assert np.all(data["hover_feasible"] == 1)


def test_closed_loop_matches_simulate():
    simulation = pytest.importorskip("ionocraft.simulation")
    from ionocraft.sweep.metrics import CLOSED_LOOP_DURATION, CLOSED_LOOP_SCENARIO

    spec = SweepSpec.from_strings(grids=["alpha=0,0.2,0.4"])
    data = run_sweep("paper-ehdav", spec, ["closed_loop"], workers=1).data()
    assert data["status"][0].startswith("failed: uncontrollable hover linearization (rank 10 < 12)")
    vehicles = [v for i, v in _per_design("paper-ehdav", spec, data)][1:]
    res = simulation.simulate(vehicles, CLOSED_LOOP_SCENARIO, duration=CLOSED_LOOP_DURATION, progress=False)
    for k in range(2):
        s = res.summary(k)
        assert data["status"][k + 1] == "ok"
        assert data["settling_time"][k + 1] == pytest.approx(s["settling_time"])
        assert data["saturation_fraction"][k + 1] == pytest.approx(s["saturated_fraction"])
        assert data["max_attitude"][k + 1] == pytest.approx(s["max_abs_attitude"])
