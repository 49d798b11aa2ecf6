"""One flight engine (issue 27): every model flies every registered controller and option in the one kernel.

The cells are generated from the registries (:data:`ionocraft.model.dynamics.SIMULATION_MODELS`,
:func:`ionocraft.control.registry.specs`), so a new controller or model cannot miss one.
"""

from __future__ import annotations

import dataclasses
import importlib
import math

import numpy as np
import pytest

from ionocraft.control import registry
from ionocraft.control.controllers.cascaded import CascadedFeedback, cascaded_gains
from ionocraft.control.feedback import FeedbackContext
from ionocraft.errors import ParameterError
from ionocraft.model.dynamics import SIMULATION_MODELS, quaternion_state
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate

CONTROLLERS = registry.names()
#: a short hover recovery: long enough to fly every phase of every controller, short enough for every cell
SHORT = dict(duration=0.04)


@pytest.fixture(scope="module")
def ehdav():
    return load_vehicle("paper-ehdav")


@pytest.mark.parametrize("model", SIMULATION_MODELS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_model_flies_every_controller(ehdav, model, controller):
    r = simulate(ehdav, "hover-recovery", model=model, controller=controller, **SHORT)
    assert r.stop_reason == ["completed"]
    assert np.all(np.isfinite(r.states)) and np.all(np.isfinite(r.thrust_applied))
    assert (r.attitude is not None) == (model == "quaternion")
    assert r.provenance["settings"]["controller"] == controller


@pytest.mark.parametrize("controller", ["lqr", "lqr-integral", "cascaded"])
def test_the_quaternion_model_flies_as_rigid_body_near_hover(ehdav, controller):
    """Same pose, same law, same plant in another chart: the recorded paper states agree to RK4's error."""
    runs = [simulate(ehdav, "hover-recovery", model=m, controller=controller, duration=0.3)
            for m in ("rigid_body", "quaternion")]
    for a, b in ((runs[1].states, runs[0].states), (runs[1].thrust_applied, runs[0].thrust_applied)):
        scale = np.max(np.abs(b), axis=1)                 # per recorded quantity
        assert np.all(np.max(np.abs(a - b), axis=1) <= 1e-6 * scale + 1e-12)


def test_the_quaternion_batch_runs_in_the_kernel_as_its_vehicles_alone(ehdav):
    gains = [[1.0] * 4, [1.05] * 4, [0.95] * 4]
    batch = simulate(ehdav, "hover-recovery", model="quaternion", controller="lqr-integral", duration=0.1,
                     n_vehicles=3, thrust_gain=gains)
    for i, g in enumerate(gains):
        one = simulate(ehdav, "hover-recovery", model="quaternion", controller="lqr-integral", duration=0.1,
                       thrust_gain=g)
        np.testing.assert_array_equal(batch.states[i], one.states[0])
        np.testing.assert_array_equal(batch.attitude[i], one.attitude[0])


def test_the_quaternion_stays_unit_and_the_attitude_limit_stops_a_run(ehdav):
    r = simulate(ehdav, "roll-recovery", model="quaternion", controller="cascaded", duration=0.3)
    np.testing.assert_allclose(np.linalg.norm(r.attitude[0, :, :4], axis=1), 1.0, atol=1e-14)
    limited = simulate(ehdav, "roll-recovery", model="quaternion", controller="cascaded", duration=0.3,
                       attitude_limit=1.0)
    assert "roll" in limited.stop_reason[0] or "attitude" in limited.stop_reason[0]


def test_a_batch_of_designs_flies_as_the_list_of_its_designs(ehdav):
    """simulate() takes a BatchVehicles as it is (a sweep's): the same flight as its designs one by one."""
    from ionocraft.model.vehicle import batch_vehicles

    batch = batch_vehicles(ehdav, {"max_thrust": [4e-4, 5e-4, 6e-4], "alpha": [0.2, 0.3, 0.4]})
    as_batch = simulate(batch, "hover-recovery", duration=0.2)
    as_list = simulate([batch.vehicle(j) for j in range(3)], "hover-recovery", duration=0.2)
    np.testing.assert_allclose(as_batch.states, as_list.states, rtol=0, atol=1e-10)
    assert as_batch.provenance["settings"]["designs"] == as_list.provenance["settings"]["designs"]
    assert as_batch.n_vehicles == 3 and as_batch.vehicle_names == [batch.name] * 3
    cascaded = simulate(batch, "hover-recovery", duration=0.05, controller="cascaded", model="quaternion")
    assert cascaded.stop_reason == ["completed"] * 3
    bad = batch_vehicles(ehdav, {"alpha": [0.2, 2.0]})
    with pytest.raises(ParameterError, match="design 1 of the batch is invalid"):
        simulate(bad, "hover-recovery", duration=0.05)


# --------------------------------------------------------------------------------------------- registry

def test_the_registry_is_what_the_cli_and_simulate_offer(cli):
    from ionocraft.simulation.core import CONTROLLERS as SIMULATED

    assert SIMULATED == CONTROLLERS and CONTROLLERS[0] == "lqr" and "cascaded" in CONTROLLERS
    res = cli("simulate", "--help")
    assert "{" + ",".join(CONTROLLERS) + "}" in res.stdout.replace("\n", "").replace(" ", "")
    for spec in registry.specs():
        # the spec read from the module's source is the one the module defines (no second copy)
        module = importlib.import_module(spec.module)
        assert module.SPEC == dataclasses.replace(spec, module="")
        assert (spec.law in ("feedback", "wrench")) == (spec.feedback_factory() is not None)
        # a wrench law's module gives its compiled form too (kernel_law), the others' do not
        assert (spec.law == "wrench") == (spec.kernel_law() is not None)
    with pytest.raises(ParameterError, match="unknown controller 'pid'; controllers are: lqr, "):
        registry.get("pid")


def test_the_docs_table_is_the_registrys():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "control.md").read_text()
    assert registry.markdown_table() in text


# --------------------------------------------------------------------------------------------- cascaded

def test_cascaded_gains_follow_the_stated_rule(ehdav):
    g = cascaded_gains([ehdav])
    w_r, w_p = g.attitude_frequency[0], g.position_frequency[0]
    np.testing.assert_allclose(g.k_rate[0], 2 * w_r)
    np.testing.assert_allclose(g.k_attitude[0], w_r / 2)
    assert g.k_velocity[0] == pytest.approx(2 * w_p) and g.k_position[0] == pytest.approx(w_p / 2)
    # each loop pair is critically damped: characteristic s^2 + k_rate s + k_rate k_att = (s + w_R)^2
    for axis in range(2):
        roots = np.roots([1.0, g.k_rate[0, axis], g.k_rate[0, axis] * g.k_attitude[0, axis]])
        np.testing.assert_allclose(roots, [-w_r[axis]] * 2, rtol=1e-6)


def test_cascaded_hover_thrust_feed_forward_and_attitude_error(ehdav):
    """At hover at the reference the cascade commands the hover thrust; a roll error asks for roll torque back."""
    ctx = FeedbackContext(vehicles=[ehdav], reference=np.zeros((1, 12)), dt=1e-3, m=4)
    fb = CascadedFeedback(ctx)
    hover = fb.thrust(0.0, 0, quaternion_state(np.zeros((1, 12))), np.zeros((1, 12)))
    alpha = ehdav.parameters["alpha"].value
    np.testing.assert_allclose(hover[0], ehdav.weight / (4 * math.cos(alpha)), rtol=1e-12)
    tilted = np.zeros((1, 12))
    tilted[0, 8] = 0.2                                   # roll
    u = fb.thrust(0.001, 1, quaternion_state(tilted), tilted)
    torque = ehdav.allocation_matrix() @ u[0]
    assert torque[3] < 0 and abs(torque[4]) < 1e-3 * abs(torque[3])


def test_cascaded_integrators_remove_the_offset_of_a_thrust_error(ehdav):
    """A 10 % weak thruster set: the velocity integral brings the height back (a P cascade would sag)."""
    r = simulate(ehdav, "hover-recovery", model="quaternion", controller="cascaded", duration=3.0,
                 thrust_gain=[0.9] * 4)
    assert abs(r.states[0, -1, 4]) < 2e-3
    assert r.provenance["settings"]["cascaded"]["k_velocity_integral_per_s2"] > 0


@pytest.mark.parametrize("controller", ["cascaded", pytest.param("mpc", marks=pytest.mark.slow)])
def test_attitude_maneuvers_fly_with_every_maneuver_controller(ehdav, controller):
    r = simulate(ehdav, "flip", model="quaternion", controller=controller)
    s = r.summary()
    assert r.stop_reason == ["completed"] and s["target_reached"]
    assert s["max_tilt"] > math.radians(170)


def test_a_hover_lqr_cannot_fly_a_flip_and_says_who_can(ehdav):
    fliers = [s.name for s in registry.specs() if s.maneuvers]
    assert {"geometric", "cascaded", "mpc"} <= set(fliers)
    with pytest.raises(ParameterError, match="flown by a controller of attitude maneuvers"):
        simulate(ehdav, "flip", model="quaternion", controller="lqr")
