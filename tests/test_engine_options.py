"""One flight engine (issue 27): the quaternion model flies every registered controller with every option.

The cells are generated from the registry (:func:`ionocraft.control.registry.specs`) and :data:`OPTIONS`,
so a new controller or option cannot miss one; a controller refuses an option only where its spec says
so (one line), as :func:`_refusal` states.  (The model x controller cells are ``tests/test_engine.py``'s.)
"""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.control import registry
from ionocraft.errors import ParameterError
from ionocraft.model.actuators import ActuatorModel
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate

CONTROLLERS = registry.names()
SHORT = dict(duration=0.04)


@pytest.fixture(scope="module")
def ehdav():
    return load_vehicle("paper-ehdav")


#: the options of a run, each a keyword set that one cell of a model flies with (a controller that cannot
#: fly one says so in one line, from its spec: method rk4 or hold step for the sampled ones)
OPTIONS = {
    "hold none": dict(hold="none"),
    "adaptive": dict(method="adaptive"),
    "actuator lag and rate limit": dict(actuator=ActuatorModel(time_constant=0.005, rate_limit=0.5)),
    "sensor noise": dict(sensor_noise_std=1e-4, seed=3),
    "wind and gust": dict(wind=[0.2, 0.0, 0.0], gust={"velocity": [0.0, 0.3, 0.0], "start": 0.01,
                                                      "duration": 0.02}),
    "waypoints": dict(waypoints=[[0.0] + [0.0] * 12, [0.02, 0.01] + [0.0] * 11]),
    "Monte Carlo": dict(n_vehicles=2, thrust_gain=[[1.0] * 4, [1.02] * 4]),
    "record every": dict(record_every=4),
    "excitation": dict(thrust=[[0.0] * 4, [2e-5, 0.0, 0.0, 0.0]], thrust_times=[0.0, 0.02]),
    "thruster faults": dict(faults=["thruster=1,kind=gain,at=0.01,value=0.9",
                                    "thruster=2,kind=arcing,at=0.0,rate=100,duration=0.002"]),
}


def _refusal(spec, kwargs):
    """What the controller's spec says it refuses for these options (None: it flies them)."""
    if spec.sampled and kwargs.get("method") == "adaptive":
        return "use method 'rk4'"
    if spec.hold_step and kwargs.get("hold") == "none":
        return "hold must be 'step'"
    return None


@pytest.mark.parametrize("option", OPTIONS)
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_the_quaternion_model_flies_every_option(ehdav, controller, option):
    kwargs = dict(SHORT, **OPTIONS[option])
    refused = _refusal(registry.get(controller), kwargs)
    if refused:
        with pytest.raises(ParameterError, match=refused):
            simulate(ehdav, "hover-recovery", model="quaternion", controller=controller, **kwargs)
        return
    r = simulate(ehdav, "hover-recovery", model="quaternion", controller=controller, **kwargs)
    assert all(s == "completed" for s in r.stop_reason)
    assert np.all(np.isfinite(r.states))


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_thrust_table_with_a_scenario_is_the_controllers_excitation(ehdav, controller):
    """The table's row is added to the controller's command: at the first step (same state) it is the difference."""
    bump = np.array([[3e-5, 0.0, -1e-5, 0.0], [0.0, 0.0, 0.0, 0.0]])
    plain = simulate(ehdav, "hover-recovery", model="quaternion", controller=controller, duration=0.01)
    kicked = simulate(ehdav, "hover-recovery", model="quaternion", controller=controller, duration=0.01,
                      thrust=bump, thrust_times=[0.0, 0.005])
    np.testing.assert_allclose(kicked.thrust_commanded[0, 0] - plain.thrust_commanded[0, 0], bump[0], atol=1e-15)
    assert kicked.provenance["settings"]["excitation"]["rows"] == 2
    assert not np.allclose(kicked.states[0, -1], plain.states[0, -1])
