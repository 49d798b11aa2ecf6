"""EHD thruster physics (ionocraft.model.thruster) and electrical tables in vehicle files."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ionocraft.errors import VehicleError, VehicleFileError
from ionocraft.model.thruster import (
    BETA_BERKELEY,
    DEFAULT_MOBILITY,
    LOSS_FACTORS,
    ThrusterElectrics,
    current_drive,
    current_for_thrust,
    electrical_power,
    electrics_arrays,
    thrust_from_current,
    thrust_from_voltage,
    thrust_per_watt,
    townsend_current,
    vehicle_electrics,
    voltage_drive,
    voltage_for_current,
    voltage_for_thrust,
)
from ionocraft.model.vehicle import load_vehicle, vehicle_from_spec

BERKELEY = dict(gap=500e-6, onset_voltage=1640.0, townsend_C=5.2e-10, beta=0.6, mobility=2e-4)


# --------------------------------------------------------------------------- the laws

def test_paper_eq1_numbers():
    # F = I d / mu: 0.5 mA across 500 um in air (mu = 2e-4) is 1.25 mN; beta = 0.6 gives 0.75 mN.
    assert thrust_from_current(0.5e-3, 500e-6) == pytest.approx(1.25e-3, rel=1e-15)
    assert thrust_from_current(0.5e-3, 500e-6, beta=BETA_BERKELEY) == pytest.approx(0.75e-3, rel=1e-15)
    assert DEFAULT_MOBILITY == 2e-4 and LOSS_FACTORS["berkeley"] == 0.6 and LOSS_FACTORS["ideal"] == 1.0


def test_thrust_is_linear_in_current():
    rng = np.random.default_rng(0)
    i1, i2 = rng.uniform(0, 1e-3, (2, 50))
    a, b = 2.5, -0.7
    f = lambda i: thrust_from_current(i, 7e-4, beta=0.8, mobility=1.9e-4)
    np.testing.assert_allclose(f(a * i1 + b * i2), a * f(i1) + b * f(i2), rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(f(i1) / i1, 0.8 * 7e-4 / 1.9e-4, rtol=1e-14)


def test_zero_current_below_and_at_onset():
    v = np.array([0.0, 100.0, 1639.999, 1640.0])
    assert np.all(townsend_current(v, 5e-10, 1640.0) == 0.0)
    assert np.all(thrust_from_voltage(v, **BERKELEY) == 0.0)
    assert townsend_current(1640.0 + 1e-3, 5e-10, 1640.0) > 0


def test_supply_drives_by_hand_for_floats_and_arrays():
    """Thrust command -> supply voltage / current, the thrust delivered and the limit flag, written out here."""
    k, c, v0, vmax = 1.5, 5.2e-10, 1640.0, 2100.0
    i_max = c * vmax * (vmax - v0)
    f_max = k * i_max
    commands = [-1e-4, 0.0, 1e-9, 1e-4, 0.5 * f_max, f_max, 1.2 * f_max]
    want = []
    for u in commands:
        v = min((v0 + math.sqrt(v0 ** 2 + 4 * max(u, 0.0) / (k * c))) / 2, vmax)
        f_v = k * c * v * (v - v0) if v > v0 else 0.0
        i = min(max(u / k, 0.0), i_max)
        want.append((v, f_v, u < 0 or u > f_max * (1 + 1e-12), i, k * i, u < 0 or u > f_max * (1 + 1e-12)))
        got_v, got_fv, lim_v = voltage_drive(u, k, c, v0, vmax)
        got_i, got_fi, lim_i = current_drive(u, k, c, v0, vmax)
        assert got_v == pytest.approx(v, rel=1e-14) and got_fv == pytest.approx(f_v, rel=1e-12, abs=1e-22)
        assert got_i == pytest.approx(i, rel=1e-14) and got_fi == pytest.approx(k * i, rel=1e-14, abs=1e-22)
        if abs(u - f_max) > 1e-12 * f_max:                  # exactly at the limit, rounding decides the flag
            assert bool(lim_v) == want[-1][2] and bool(lim_i) == want[-1][5]
    want = np.array(want, dtype=float)
    arrays = voltage_drive(np.array(commands), k, c, v0, vmax)
    np.testing.assert_array_equal(np.array(arrays[:2]).T, [voltage_drive(u, k, c, v0, vmax)[:2] for u in commands])
    np.testing.assert_allclose(np.array(arrays[:2]).T, want[:, :2], rtol=1e-12, atol=1e-22)
    arrays = current_drive(np.array(commands), k, c, v0, vmax)
    np.testing.assert_allclose(np.array(arrays[:2]).T, want[:, 3:5], rtol=1e-14, atol=1e-22)


def test_townsend_value_by_hand():
    # I = C V (V - V0) = 5.2e-10 * 2000 * 360 = 3.744e-4 A; F = 0.6 * 500e-6 / 2e-4 * I = 1.5 I = 5.616e-4 N
    assert townsend_current(2000.0, 5.2e-10, 1640.0) == pytest.approx(3.744e-4, rel=1e-14)
    assert thrust_from_voltage(2000.0, **BERKELEY) == pytest.approx(5.616e-4, rel=1e-14)


def test_thrust_per_watt_is_beta_d_over_mu_v():
    v = np.linspace(1700.0, 3000.0, 40)
    f = thrust_from_voltage(v, **BERKELEY)
    p = electrical_power(v, townsend_current(v, BERKELEY["townsend_C"], BERKELEY["onset_voltage"]))
    expected = 0.6 * 500e-6 / (2e-4 * v)
    np.testing.assert_allclose(f / p, expected, rtol=1e-13)
    np.testing.assert_allclose(thrust_per_watt(v, 500e-6, beta=0.6), expected, rtol=1e-15)


def test_round_trips_vectorized_with_broadcasting():
    rng = np.random.default_rng(1)
    n = 4
    gap = rng.uniform(2e-4, 2e-3, n)
    beta = rng.uniform(0.3, 1.0, n)
    mobility = rng.uniform(1.5e-4, 2.5e-4, n)
    c = rng.uniform(1e-11, 1e-9, n)
    v0 = rng.uniform(500, 5000, n)
    volts = v0 * rng.uniform(1.001, 2.0, (100, n))         # (batch, N) against (N,)
    amps = townsend_current(volts, c, v0)
    assert amps.shape == (100, n)
    np.testing.assert_allclose(voltage_for_current(amps, c, v0), volts, rtol=1e-11)
    thrust = thrust_from_voltage(volts, gap, c, v0, beta, mobility)
    np.testing.assert_allclose(voltage_for_thrust(thrust, gap, c, v0, beta, mobility), volts, rtol=1e-11)
    np.testing.assert_allclose(current_for_thrust(thrust, gap, beta, mobility), amps, rtol=1e-13)
    np.testing.assert_allclose(thrust_from_current(amps, gap, beta, mobility), thrust, rtol=1e-13)


@settings(max_examples=200, deadline=None)
@given(current=st.floats(1e-9, 1e-2), c=st.floats(1e-12, 1e-8), v0=st.floats(0.0, 2e4))
def test_voltage_root_is_the_one_above_onset(current, c, v0):
    v = voltage_for_current(current, c, v0)
    assert v > v0
    assert townsend_current(v, c, v0) == pytest.approx(current, rel=1e-9)
    # independent route: the larger root of C V^2 - C V0 V - I = 0 (numpy.roots)
    assert v == pytest.approx(max(np.roots([c, -c * v0, -current]).real), rel=1e-9)


def test_voltage_for_thrust_limits():
    e = dict(BERKELEY)
    # thrust <= 0: the onset voltage (no corona, no thrust); clip=False: NaN for a negative thrust
    assert voltage_for_thrust(0.0, **e) == 1640.0
    assert voltage_for_thrust(-1e-4, **e) == 1640.0
    assert math.isnan(voltage_for_thrust(-1e-4, clip=False, **e))
    # above the supply limit: clipped to max_voltage; unclipped it is the exact root
    f_max = thrust_from_voltage(2100.0, **e)
    assert voltage_for_thrust(2 * f_max, max_voltage=2100.0, **e) == 2100.0
    assert voltage_for_thrust(2 * f_max, max_voltage=2100.0, clip=False, **e) > 2100.0
    out = voltage_for_thrust(np.array([-1.0, 0.5 * f_max, 2 * f_max]), max_voltage=2100.0, **e)
    assert out[0] == 1640.0 and 1640.0 < out[1] < 2100.0 and out[2] == 2100.0


def test_scalar_in_float_out():
    assert isinstance(thrust_from_voltage(2000.0, **BERKELEY), float)
    assert isinstance(voltage_for_thrust(1e-4, **BERKELEY), float)
    assert thrust_from_voltage([2000.0], **BERKELEY).shape == (1,)


# --------------------------------------------------------------------------- ThrusterElectrics

def test_electrics_methods_match_functions():
    e = ThrusterElectrics(max_voltage=2100.0, **BERKELEY)
    v = np.array([1500.0, 1800.0, 2050.0])
    np.testing.assert_allclose(e.thrust(v), thrust_from_voltage(v, **BERKELEY))
    np.testing.assert_allclose(e.voltage_for_thrust(e.thrust(v[1:])), v[1:], rtol=1e-12)
    np.testing.assert_allclose(e.power(v), v * e.current(v))
    # max: I = 5.2e-10 * 2100 * 460 = 5.0232e-4 A, F = 1.5 I = 7.5348e-4 N, P = 2100 I = 1.054872 W
    assert e.max_current == pytest.approx(5.0232e-4, rel=1e-13)
    assert e.max_thrust == pytest.approx(7.5348e-4, rel=1e-13)
    assert e.max_power == pytest.approx(1.054872, rel=1e-13)
    assert e.thrust_per_current == pytest.approx(1.5)
    assert e.as_dict()["gap"] == 500e-6


@pytest.mark.parametrize("change, pattern", [
    ({"gap": 0.0}, "gap must be > 0 m"),
    ({"gap": -1e-3}, "gap must be > 0 m"),
    ({"townsend_C": 0.0}, "townsend_C must be > 0"),
    ({"onset_voltage": -1.0}, "onset_voltage must be >= 0"),
    ({"beta": 0.0}, "0 < beta <= 1"),
    ({"beta": 1.2}, "0 < beta <= 1"),
    ({"mobility": 0.0}, "mobility must be > 0"),
    ({"max_voltage": 1640.0}, "must be above onset_voltage"),
    ({"max_voltage": 1000.0}, "must be above onset_voltage"),
    ({"gap": "x"}, "must be a number"),
])
def test_electrics_validation(change, pattern):
    kwargs = dict(BERKELEY, max_voltage=2100.0)
    kwargs.update(change)
    with pytest.raises(VehicleError, match=pattern):
        ThrusterElectrics(**kwargs)


# --------------------------------------------------------------------------- vehicle files

def spec_with(electrical=None, per_thruster=None, max_thrust=None, parameters=None):
    thrusters = []
    for k, (x, y) in enumerate([(0.01, 0), (0, 0.01), (-0.01, 0), (0, -0.01)]):
        t = {"position": [x, y, 0], "direction": [0, 0, 1]}
        if max_thrust is not None:
            t["max_thrust"] = max_thrust
        if per_thruster and k in per_thruster:
            t["electrical"] = per_thruster[k]
        thrusters.append(t)
    spec = {"name": "t", "mass": 67e-6, "inertia": [5.6e-10, 5.6e-10, 1.1e-9], "thruster": thrusters}
    if electrical is not None:
        spec["electrical"] = electrical
    if parameters is not None:
        spec["parameters"] = parameters
    return spec


SHARED = {"gap": 500e-6, "onset_voltage": 1640.0, "townsend_C": 5.2e-10, "beta": 0.6, "max_voltage": 2100.0}


def test_shared_table_gives_max_thrust():
    v = vehicle_from_spec(spec_with(SHARED))
    assert all(t.electrical is not None for t in v.thrusters)
    np.testing.assert_allclose(v.thrust_limits[:, 1], 7.5348e-4, rtol=1e-13)
    assert v.thrusters[0].electrical.mobility == 2e-4          # default mobility
    assert "electrical" not in v.thrusters[0].extra


def test_per_thruster_table_overrides_shared_keys():
    v = vehicle_from_spec(spec_with(SHARED, per_thruster={2: {"max_voltage": 2000.0}}))
    e = vehicle_electrics(v)
    assert [x.max_voltage for x in e] == [2100.0, 2100.0, 2000.0, 2100.0]
    assert e[2].gap == 500e-6
    # 2 kV: I = 5.2e-10 * 2000 * 360 = 3.744e-4 A, F = 1.5 I = 5.616e-4 N
    assert v.thrusters[2].max_thrust == pytest.approx(5.616e-4, rel=1e-13)


def test_only_some_thrusters_electrical():
    full = dict(SHARED)
    v = vehicle_from_spec(spec_with(per_thruster={0: full}, max_thrust=5e-4))
    e = vehicle_electrics(v)
    assert e[0] is not None and e[1:] == (None, None, None)
    arrays = electrics_arrays(v)
    assert arrays.defined.tolist() == [True, False, False, False]
    assert arrays.gap[0] == 500e-6 and np.all(np.isnan(arrays.gap[1:]))
    with pytest.raises(VehicleError, match="thrusters 2, 3, 4 have no electrical data"):
        electrics_arrays(v, require=True)


def test_explicit_max_thrust_is_kept_but_not_above_the_electrical_limit():
    v = vehicle_from_spec(spec_with(SHARED, max_thrust=5e-4))
    assert np.all(v.thrust_limits[:, 1] == 5e-4)
    with pytest.raises(VehicleError, match="more than the thrust at max_voltage"):
        vehicle_from_spec(spec_with(SHARED, max_thrust=1e-3))


def test_expressions_of_parameters_and_overrides():
    params = {"vmax": {"value": 2100.0, "range": [0, "inf"]}, "d": 500e-6}
    elec = dict(SHARED, max_voltage="vmax", gap="d")
    v = vehicle_from_spec(spec_with(elec, parameters=params))
    assert v.thrusters[0].max_thrust == pytest.approx(7.5348e-4, rel=1e-13)
    v2 = v.with_parameters({"vmax": 2000.0})
    assert v2.thrusters[0].max_thrust == pytest.approx(5.616e-4, rel=1e-13)
    with pytest.raises(VehicleError, match="max_voltage 1000 V must be above onset_voltage"):
        v.with_parameters({"vmax": 1000.0})


def test_named_loss_factor():
    v = vehicle_from_spec(spec_with(dict(SHARED, beta="berkeley")))
    assert v.thrusters[0].electrical.beta == 0.6
    v = vehicle_from_spec(spec_with(dict(SHARED, beta="ideal")))
    assert v.thrusters[0].electrical.beta == 1.0


@pytest.mark.parametrize("electrical, error, pattern", [
    (dict(SHARED, gap=-1e-3), VehicleError, "thruster 1: electrical gap must be > 0 m"),
    (dict(SHARED, townsend_C=0), VehicleError, "townsend_C must be > 0"),
    (dict(SHARED, onset_voltage=-5), VehicleError, "onset_voltage must be >= 0"),
    (dict(SHARED, max_voltage=1500), VehicleError, "must be above onset_voltage"),
    (dict(SHARED, beta=1.5), VehicleError, "0 < beta <= 1"),
    (dict(SHARED, beta=0), VehicleError, "0 < beta <= 1"),
    (dict(SHARED, voltage=3), VehicleFileError,
     r"unknown key 'voltage' \(did you mean 'max_voltage'\?\); allowed: gap \(m\)"),
    ({k: v for k, v in SHARED.items() if k != "gap"}, VehicleFileError, "has no 'gap'"),
    ({k: v for k, v in SHARED.items() if k != "max_voltage"}, VehicleFileError, "has no 'max_voltage'"),
    (dict(SHARED, gap="nope"), VehicleFileError, "electrical gap"),
    (3.0, VehicleFileError, "electrical must be a table"),
])
def test_electrical_table_validation(electrical, error, pattern):
    with pytest.raises(error, match=pattern):
        vehicle_from_spec(spec_with(electrical))


def test_bad_electrical_file_one_line_via_cli(cli, tmp_path):
    path = tmp_path / "v.toml"
    path.write_text("mass = 1e-4\ninertia = [1e-9, 1e-9, 2e-9]\n"
                    "[electrical]\ngap = 5e-4\nonset_voltage = 2000\ntownsend_C = 1e-10\nmax_voltage = 1500\n"
                    "[[thruster]]\nposition = [0, 0, 0]\ndirection = [0, 0, 1]\n")
    res = cli("analyze", path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "max_voltage 1500 V must be above onset_voltage 2000 V" in lines[0]


def test_symbolic_max_thrust_from_electrics():
    import sympy

    v = load_vehicle("berkeley-2018")
    sv = v.symbolic()
    expr = sv.max_thrust[0]
    assert isinstance(expr, sympy.Expr) and expr.free_symbols
    value = float(expr.subs({sym: v.parameters[name].value for name, sym in sv.symbols.items()}))
    assert value == pytest.approx(v.thrusters[0].max_thrust, rel=1e-12)


# --------------------------------------------------------------------------- the real-vehicle presets

def test_uw_2020_published_operating_points():
    # Prasad et al. 2020: liftoff (thrust = weight, our reading) at 4.6 kV, 3.03 x weight at 5.2 kV.
    v = load_vehicle("uw-2020")
    e = vehicle_electrics(v)
    weight = 37e-6 * 9.81
    assert weight == pytest.approx(363.0e-6, abs=0.05e-6)        # the paper's 363.0 uN
    assert sum(x.thrust(4600.0) for x in e) == pytest.approx(weight, rel=1e-12)
    assert sum(x.thrust(5200.0) for x in e) == pytest.approx(3.03 * weight, rel=1e-12)
    # V0 = (3.03 * 4.6^2 - 5.2^2) / (3.03 * 4.6 - 5.2) kV = 37.0748 / 8.738 kV = 4.24294 kV
    assert e[0].onset_voltage == pytest.approx(4242.94, abs=0.01)
    assert v.thrust_limits[:, 1].sum() / v.weight == pytest.approx(3.03, rel=1e-12)


def test_berkeley_2018_numbers():
    v = load_vehicle("berkeley-2018")
    e = vehicle_electrics(v)[0]
    assert (e.gap, e.beta, e.mobility) == (500e-6, 0.6, 2e-4)
    # C chosen so that I(2.1 kV) = 0.5 mA; F_max = 1.5 N/A * 0.5 mA = 0.75 mN (top of 0.3-0.75 mN)
    assert e.max_current == pytest.approx(0.5e-3, rel=1e-12)
    np.testing.assert_allclose(v.thrust_limits[:, 1], 0.75e-3, rtol=1e-12)
    # flat-plate inertia m l^2 / 12 = 67e-6 * 1e-4 / 12 = 5.583e-10 (x, y), twice that about z
    np.testing.assert_allclose(v.inertia, [5.5833e-10, 5.5833e-10, 1.11667e-9], rtol=1e-4)


@pytest.mark.parametrize("preset", ["berkeley-2018", "uw-2020"])
def test_real_presets_are_flat_rank_10_and_tilt_gives_12(preset):
    from ionocraft.analysis.linear_controllability import controllability
    from ionocraft.model.linearization import jacobians

    v = load_vehicle(preset)
    assert v.parameters["alpha"].value == 0.0
    res = controllability(*jacobians(v))
    assert res.rank == 10 and res.uncontrollable_states == ["yaw", "yaw_dot"]
    assert controllability(*jacobians(v.with_parameters({"alpha": 0.2}))).rank == 12
    # tangential tilt: zero net horizontal force at equal thrusts, yaw torque alternates in sign
    alloc = v.with_parameters({"alpha": 0.2}).allocation_matrix()
    np.testing.assert_allclose(alloc[:2].sum(axis=1), 0, atol=1e-15)
    yaw = alloc[5]
    assert np.all(yaw[[0, 2]] > 0) and np.all(yaw[[1, 3]] < 0)


@pytest.mark.parametrize("preset", ["berkeley-2018", "uw-2020"])
def test_real_presets_analyze_cli(cli, preset):
    import json

    res = cli("analyze", preset, "--json", "--no-symbolic")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["controllability_rank"] == 10 and data["uncontrollable_states"] == ["yaw", "yaw_dot"]
