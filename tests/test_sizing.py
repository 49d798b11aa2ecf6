"""Vehicle sizing (ionocraft.analysis.sizing, ``ionocraft size``), checked against hand arithmetic."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ionocraft.analysis.sizing import format_si, max_hover_tilt, max_tilt_parameter, size_vehicle
from ionocraft.cli import main
from ionocraft.model.thruster import thrust_per_watt
from ionocraft.model.vehicle import load_vehicle, vehicle_from_spec


def test_berkeley_2018_by_hand():
    r = size_vehicle(load_vehicle("berkeley-2018"))
    assert r.can_hover and r.electrics == "known"
    # weight W = 67e-6 kg * 9.81 m/s^2 = 6.5727e-4 N; flat, so each thruster carries W / 4 = 1.643175e-4 N
    np.testing.assert_allclose(r.hover_thrust, 1.643175e-4, rtol=1e-9)
    # I = F mu / (beta d) = 1.643175e-4 * 2e-4 / (0.6 * 500e-6) = 1.643175e-4 / 1.5 = 1.09545e-4 A
    np.testing.assert_allclose(r.hover_current, 1.09545e-4, rtol=1e-9)
    # C = 0.5e-3 / (2100 * 460) = 5.175983e-10 A/V^2; 4 I / C = 846563.8 V^2; V0^2 = 2689600 V^2
    # V = (1640 + sqrt(3536163.8)) / 2 = (1640 + 1880.4690) / 2 = 1760.2345 V
    np.testing.assert_allclose(r.hover_voltage, 1760.2345, rtol=1e-7)
    # P = V I = 1760.2345 * 1.09545e-4 = 0.192825 W per thruster, 0.771300 W in total
    np.testing.assert_allclose(r.hover_power, 0.192825, rtol=5e-6)
    assert r.hover_power_total == pytest.approx(0.771300, rel=5e-6)
    # thrust per watt beta d / (mu V) = 3e-4 / (2e-4 * 1760.2345) = 8.5216e-4 N/W
    np.testing.assert_allclose(r.hover_thrust_per_watt, 8.5216e-4, rtol=5e-5)
    assert r.hover_thrust_per_watt_total == pytest.approx(8.5216e-4, rel=5e-5)
    # max thrust 0.75 mN each: thrust-to-weight 4 * 0.75e-3 / 6.5727e-4 = 4.56433
    assert r.thrust_to_weight == pytest.approx(4.56433, rel=1e-6)
    # max hover tilt arccos(6.5727e-4 / 3e-3) = arccos(0.219090) = 1.349915 rad (77.34 deg)
    assert r.max_hover_tilt == pytest.approx(1.349915, abs=1e-6)
    assert r.max_hover_alpha == pytest.approx(r.max_hover_tilt, abs=1e-7) and r.tilt_agrees
    # at max thrust: 2.1 kV, 0.5 mA, 1.05 W per thruster
    np.testing.assert_allclose(r.max_voltage, 2100.0, rtol=1e-12)
    np.testing.assert_allclose(r.max_current, 0.5e-3, rtol=1e-12)
    assert r.max_power_total == pytest.approx(4 * 1.05, rel=1e-12)


def test_uw_2020_by_hand():
    r = size_vehicle(load_vehicle("uw-2020"))
    # W = 37e-6 * 9.81 = 3.6297e-4 N; W / 4 = 9.07425e-5 N per thruster
    np.testing.assert_allclose(r.hover_thrust, 9.07425e-5, rtol=1e-9)
    # the preset is built so that thrust = weight at 4.6 kV: hover voltage 4600 V
    np.testing.assert_allclose(r.hover_voltage, 4600.0, rtol=1e-9)
    # I = 9.07425e-5 * 2e-4 / (0.6 * 1e-3) = 3.02475e-5 A; P = 4600 * I = 0.1391385 W; total 0.556554 W
    np.testing.assert_allclose(r.hover_current, 3.02475e-5, rtol=1e-9)
    assert r.hover_power_total == pytest.approx(0.556554, rel=1e-8)
    # thrust per watt 0.6 * 1e-3 / (2e-4 * 4600) = 6.5217e-4 N/W
    np.testing.assert_allclose(r.hover_thrust_per_watt, 6.521739e-4, rtol=1e-6)
    # 3.03 x weight at 5.2 kV (published); tilt arccos(1 / 3.03) = 1.234458 rad
    assert r.thrust_to_weight == pytest.approx(3.03, rel=1e-12)
    assert r.max_hover_tilt == pytest.approx(1.234458, abs=1e-6)
    assert r.tilt_agrees
    # at 5.2 kV: F = 3.03 W / 4 = 2.7495e-4 N, I = F * 2e-4 / (0.6 * 1e-3) = 9.165e-5 A, P = 5200 I = 0.47658 W
    np.testing.assert_allclose(r.max_current, 9.164992e-5, rtol=1e-6)
    assert r.max_power_total == pytest.approx(4 * 0.47657961, rel=1e-7)


def test_independent_route_power_from_thrust_per_watt():
    # P = F / (thrust per watt) with thrust per watt = beta d / (mu V), never touching Townsend's law
    r = size_vehicle(load_vehicle("berkeley-2018", {"alpha": 0.25, "max_voltage": 2300}))
    e = r.vehicle.thrusters[0].electrical
    p = r.hover_thrust / thrust_per_watt(r.hover_voltage, e.gap, e.beta, e.mobility)
    np.testing.assert_allclose(r.hover_power, p, rtol=1e-12)
    # tilted: each carries W / (4 cos alpha)
    np.testing.assert_allclose(r.hover_thrust, r.vehicle.weight / (4 * math.cos(0.25)), rtol=1e-9)


def test_paper_ehdav_tilt_bisection_agrees_with_arccos():
    # no electrics: thrusts and margins only.  F_max = 0.5 mN, W = 6.5727e-4 N:
    # T/W = 2e-3 / 6.5727e-4 = 3.04289, tilt arccos(6.5727e-4 / 2e-3) = 1.235938 rad;
    # hover_trim needs W / (4 cos alpha) <= 0.5 mN, the same angle.
    r = size_vehicle(load_vehicle("paper-ehdav"))
    assert r.electrics == "unknown" and r.can_hover
    assert r.thrust_to_weight == pytest.approx(3.042890, rel=1e-6)
    assert r.max_hover_tilt == pytest.approx(1.235938, abs=1e-6)
    assert r.max_hover_alpha == pytest.approx(1.235938, abs=1e-6)
    assert np.all(np.isnan(r.hover_current)) and math.isnan(r.hover_power_total)
    d = r.to_dict()
    assert d["hover_current"] == [None] * 4 and d["hover_power_total"] is None
    assert d["hover_thrust"] == pytest.approx([6.5727e-4 / (4 * math.cos(0.3))] * 4, rel=1e-9)


def test_cannot_hover_verdict():
    r = size_vehicle(load_vehicle("uw-2020", {"max_voltage": 4500}))
    # at 4.5 kV each thruster gives less than W / 4 (the preset hovers at 4.6 kV)
    assert not r.can_hover and r.hover_thrust is None
    assert r.verdict.startswith("cannot hover:") and "above max_thrust" in r.verdict
    assert r.thrust_to_weight < 1 and r.max_hover_tilt is None and r.max_hover_alpha is None
    assert "cannot hover" in r.text()


def test_quadcopter_without_tilt_parameter():
    r = size_vehicle(load_vehicle("paper-quadcopter"))
    assert r.tilt_parameter is None and r.max_hover_alpha is None
    # 4 * 0.14375 N / (0.030 kg * 9.81) = 1.95377
    assert r.thrust_to_weight == pytest.approx(0.575 / 0.2943, rel=1e-9)


def test_unlimited_thrust_and_helpers():
    spec = {"mass": 1.0, "inertia": [1, 1, 1], "thruster": [{"position": [0, 0, 0], "direction": [0, 0, 1]}]}
    r = size_vehicle(vehicle_from_spec(spec))
    assert math.isinf(r.thrust_to_weight) and r.max_hover_tilt == pytest.approx(math.pi / 2)
    assert max_hover_tilt(0.99) is None and max_hover_tilt(1.0) == 0.0
    assert max_tilt_parameter(load_vehicle("paper-quadcopter")) is None
    assert format_si(7.5e-4, "N") == "750 uN" and format_si(float("nan"), "W") == "unknown"
    assert format_si(0.0, "A") == "0 A" and format_si(2.1e3, "V") == "2.1 kV"


def test_partial_electrics():
    spec = {"mass": 67e-6, "inertia": [5.6e-10, 5.6e-10, 1.1e-9], "thruster": [
        {"position": [0.01, 0, 0], "direction": [0, 0, 1], "electrical": {
            "gap": 5e-4, "onset_voltage": 1640, "townsend_C": 5.2e-10, "max_voltage": 2100}},
        {"position": [-0.01, 0, 0], "direction": [0, 0, 1], "max_thrust": 1e-3},
    ]}
    r = size_vehicle(vehicle_from_spec(spec))
    assert r.electrics == "partial"
    assert np.isfinite(r.hover_voltage[0]) and math.isnan(r.hover_voltage[1])
    assert math.isnan(r.hover_power_total)


# --------------------------------------------------------------------------- command line

def run(capsys, *args):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("preset", ["berkeley-2018", "uw-2020"])
def test_size_json_keys(capsys, preset):
    code, out, _ = run(capsys, "size", preset, "--json")
    assert code == 0
    data = json.loads(out)
    for key in ("hover_thrust", "hover_current", "hover_voltage", "hover_power_total", "thrust_to_weight",
                "max_hover_tilt", "hover_power", "hover_thrust_per_watt", "max_hover_alpha", "can_hover",
                "verdict", "max_thrust", "max_voltage"):
        assert key in data
    assert len(data["hover_thrust"]) == len(data["hover_current"]) == len(data["hover_voltage"]) == 4
    assert data["can_hover"] is True and data["max_hover_alpha_agrees"] is True


def test_size_text(capsys):
    code, out, _ = run(capsys, "size", "berkeley-2018")
    assert code == 0
    assert "1.76 kV" in out and "109.5 uA" in out and "771.3 mW" in out and "4.564" in out
    assert "verdict: can hover" in out


def test_size_unknown_electrics_text(capsys):
    code, out, _ = run(capsys, "size", "paper-ehdav")
    assert code == 0 and "unknown" in out and "3.043" in out


def test_size_cannot_hover_exit_1(capsys):
    code, out, err = run(capsys, "size", "paper-ehdav", "--set", "alpha=1.5", "--json")
    assert code == 1 and err == ""
    data = json.loads(out)
    assert data["can_hover"] is False and data["hover_thrust"] is None
    assert "cannot hover" in data["verdict"]


@pytest.mark.parametrize("args, pattern", [
    (["size", "no-such"], "unknown vehicle"),
    (["size", "uw-2020", "--set", "gap=-1"], "out of range"),
    (["size", "uw-2020", "--set", "beta=2"], "0 < beta <= 1"),
    (["size", "berkeley-2018", "--set", "max_voltage=1000"], "must be above onset_voltage"),
    (["size", "uw-2020", "--tilt-parameter", "theta"], "vehicle uw-2020 has no parameter 'theta'"),
    (["size", "paper-ehdav", "--tilt-parameter", "mass"], "is in kg, not a tilt angle"),
])
def test_size_bad_input_one_line(capsys, args, pattern):
    code, out, err = run(capsys, *args)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and pattern in lines[0]
