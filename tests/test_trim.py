"""Hover trim: eqs. 19 and 30, limits, and infeasibility messages."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from ionocraft.errors import HoverInfeasibleError
from ionocraft.model.trim import hover_trim, hover_wrench
from ionocraft.model.vehicle import load_vehicle, vehicle_from_spec


def test_eq_19_quadcopter():
    v = load_vehicle("paper-quadcopter")
    trim = hover_trim(v)
    np.testing.assert_allclose(trim.thrust, v.mass * v.gravity / 4, rtol=1e-12)
    assert trim.unique


@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.3, 0.7])
def test_eq_30_ehdav(alpha):
    v = load_vehicle("paper-ehdav", {"alpha": alpha})
    trim = hover_trim(v)
    np.testing.assert_allclose(trim.thrust, v.mass * v.gravity / (4 * math.cos(alpha)), rtol=1e-12)


def test_infeasible_tilt_names_limit_and_amount():
    v = load_vehicle("paper-ehdav", {"alpha": 1.5})
    with pytest.raises(HoverInfeasibleError) as info:
        hover_trim(v)
    needed = v.weight / (4 * math.cos(1.5))
    msg = str(info.value)
    assert "max_thrust" in msg and "thrusters 1, 2, 3, 4" in msg
    assert f"{needed * 1e3:.4g} mN" in msg
    np.testing.assert_allclose(info.value.required_thrust, needed)


def test_too_heavy():
    v = load_vehicle("paper-quadcopter", {"mass": 0.1})
    with pytest.raises(HoverInfeasibleError, match="above max_thrust"):
        hover_trim(v)


def test_wrench_not_reachable():
    spec = {"mass": 1.0, "inertia": [1, 1, 1],
            "thruster": [{"position": [0.1, 0, 0], "direction": [0, 0, 1], "max_thrust": 100}]}
    with pytest.raises(HoverInfeasibleError, match="zero torque"):
        hover_trim(vehicle_from_spec(spec))


def test_hexacopter_trim_and_bounded_redistribution(hexacopter_path):
    v = load_vehicle(hexacopter_path)
    trim = hover_trim(v)
    np.testing.assert_allclose(trim.thrust, v.weight / 6, rtol=1e-9)
    assert not trim.unique
    # One rotor capped below the equal share: the others must take over, within limits.
    spec = dict(v.spec)
    spec["thruster"] = [dict(t) for t in spec["thruster"]]
    spec["thruster"][0]["max_thrust"] = 1.0
    capped = vehicle_from_spec(spec)
    trim = hover_trim(capped)
    np.testing.assert_allclose(capped.allocation_matrix() @ trim.thrust, hover_wrench(capped), atol=1e-8)
    assert trim.thrust[0] <= 1.0 + 1e-12 and trim.at_limit[0]


def _lp_feasible(v):
    """Independent feasibility check: an LP in the raw (unscaled) thrusts."""
    res = linprog(np.zeros(v.n_thrusters), A_eq=v.allocation_matrix(), b_eq=hover_wrench(v),
                  bounds=[tuple(lim) for lim in v.thrust_limits], method="highs")
    return res.status == 0


@st.composite
def symmetric_rotor_vehicles(draw):
    n = draw(st.integers(3, 8))
    arm = draw(st.floats(0.05, 1.0))
    tilt = draw(st.just(0.0) | st.floats(1e-3, 0.6))
    limits = [draw(st.floats(0.5, 20.0)) for _ in range(n)]
    thrusters = []
    for i in range(n):
        ang = 2 * math.pi * i / n
        sign = 1 if i % 2 == 0 else -1
        thrusters.append({
            "position": [arm * math.cos(ang), arm * math.sin(ang), 0.0],
            "direction": [sign * math.sin(tilt) * -math.sin(ang), sign * math.sin(tilt) * math.cos(ang), math.cos(tilt)],
            "reaction_torque": 0.0, "min_thrust": 0.0, "max_thrust": limits[i],
        })
    return {"mass": draw(st.floats(0.1, 3.0)), "inertia": [0.01, 0.01, 0.02], "thruster": thrusters}


@settings(max_examples=60, deadline=None)
@given(symmetric_rotor_vehicles())
def test_property_trim_holds_hover_within_limits_or_is_truly_infeasible(spec):
    v = vehicle_from_spec(spec)
    try:
        trim = hover_trim(v)
    except HoverInfeasibleError:
        assert not _lp_feasible(v)
        return
    lo, hi = v.thrust_limits.T
    assert np.all(trim.thrust >= lo - 1e-12) and np.all(trim.thrust <= hi + 1e-12)
    np.testing.assert_allclose(v.allocation_matrix() @ trim.thrust, hover_wrench(v), atol=1e-7 * v.weight)
