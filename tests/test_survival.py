"""Surviving a lost thruster (issue 29, item 5): the static metric from relaxed hovers, the simulated one, the
Monte Carlo survival rate under arcing, and the design constraint."""

from __future__ import annotations

import numpy as np
import pytest

from ionocraft.analysis.failure_hover import single_failure_hover_of
from ionocraft.model.vehicle import batch_vehicles, load_vehicle
from ionocraft.sweep.metrics import DesignBatch, compute_metrics, resolve_metrics
from ionocraft.sweep.survival import expand_faults, failure_survival, survival_rate

EHDAV = load_vehicle("paper-ehdav")


def _residual(vehicle, thrust, rate, damping=None):
    """The relaxed-hover equations at a solution, scaled: force along the spin axis minus m g, Euler torques."""
    W = vehicle.allocation_matrix()
    F, tau = W[:3] @ thrust, W[3:] @ thrust
    n = F / np.linalg.norm(F)
    w = rate * n
    J = np.asarray(vehicle.inertia)
    D = np.asarray(vehicle.damping if damping is None else damping)[3:]
    mg = vehicle.mass * vehicle.gravity
    return np.max(np.abs(np.concatenate([[np.linalg.norm(F) - mg], (tau - np.cross(w, J * w) - D * w) / 0.01])) / mg)


def test_the_batched_search_finds_the_relaxed_hovers_of_docs_faults():
    """paper-ehdav without thruster 1: the relaxed_hover solution (two thrusters at 0.3361 mN, 200.7 rad/s); the
    quadcopter: none without yaw damping, with 1e-4 N m s/rad one short of its rotors' limit by 3.4 mN."""
    res = single_failure_hover_of(EHDAV)
    assert res.survives[0] and np.all(np.abs(np.abs(res.rate[0]) - 200.6937382) < 1e-6)
    np.testing.assert_allclose(np.sort(res.thrust[0, 0])[-2:], 3.36053976e-4, rtol=1e-8)
    np.testing.assert_allclose(res.headroom[0], 0.5e-3 - 3.36053976e-4, rtol=1e-7)
    for j in range(4):
        assert _residual(EHDAV, res.thrust[0, j], res.rate[0, j]) < 1e-10      # the search's tolerance
    quad = load_vehicle("paper-quadcopter")
    assert np.all(np.isnan(single_failure_hover_of(quad).headroom))
    damping = quad.damping.copy()
    damping[5] = 1e-4
    damped = single_failure_hover_of(quad, damping=damping)
    assert not damped.survives[0]
    np.testing.assert_allclose(damped.headroom[0], 0.14375 - 0.14715, rtol=1e-6)
    assert np.all(np.abs(np.abs(damped.rate[0]) - 9.9805959) < 1e-6)


def test_one_failure_metric_bounds_the_tilt_as_design_finds():
    """At max_thrust 0.34 mN the spin needs more thrust the more the thrusters tilt: the margin crosses zero at
    the tilt `ionocraft design` stops at (docs/faults.md: alpha 0.3710451); the flat vehicle hovers level on an
    opposite pair."""
    v = load_vehicle("paper-ehdav", {"max_thrust": 0.34e-3})
    alphas = np.array([0.0, 0.2, 0.36, 0.3710450992, 0.38, 0.6])
    cols, status = compute_metrics(DesignBatch(v, ["alpha"], alphas[:, None]), resolve_metrics(["one_failure"]))
    assert status == ["ok"] * 6
    assert cols["survives_one_failure"].tolist() == [1, 1, 1, 1, 0, 0]
    assert abs(cols["one_failure_margin"][3]) < 1e-12 and cols["one_failure_spin"][0] == 0.0
    assert np.all(np.diff(cols["one_failure_margin"][1:]) < 0)


def test_simulated_survival_of_a_weak_thruster_and_of_a_lost_one():
    """Half of one thruster's thrust: the unaware LQR holds the position within 0.05 m up to the tilt design
    stops at (0.8323 rad) and not far beyond; a thruster off: no four-thruster ionocraft holds it."""
    designs = batch_vehicles(EHDAV, {"alpha": np.array([0.5, 0.8322969835, 1.0])})
    half = failure_survival(designs, kind="gain", value=0.5)
    assert half["held"].tolist() == [True, True, False]
    assert abs(half["worst_error"][1] - 0.05) < 1e-6 and half["worst_error"][0] < 0.05
    off = failure_survival(designs.subset([0]), hold=0.3)
    assert not off["held"][0] and np.isnan(off["worst_error"][0])


def test_survival_rate_under_arcing_counts_the_vehicles_that_keep_their_position():
    faults = expand_faults(["thruster=all,kind=arcing,rate=40,duration=0.02"], 4)
    assert [f.thruster for f in faults] == [1, 2, 3, 4]
    calm = survival_rate(EHDAV, ["thruster=1,kind=arcing,rate=1,duration=0.002"], n_vehicles=6, duration=0.4)
    harsh = survival_rate(EHDAV, faults, n_vehicles=6, duration=0.4, bound=0.01)
    assert calm.rate == 1.0 and calm.to_dict()["survival_rate"] == 1.0
    assert harsh.survived + harsh.stopped <= 6 and harsh.rate < 1.0 and harsh.dropouts > 0


@pytest.mark.parametrize("args, text", [
    (["--fault", "thruster=9,kind=off,at=0.1"], "the vehicle has thrusters 1 to 4"),
    (["--fault", "thruster=1,kind=off,at=5"], "starts after the run"),
    (["--fault", "thruster=all,kind=arcing,rate=5,duration=0.01", "--rates", "2,-1"], "must be a number > 0"),
])
def test_bad_survival_input_gets_one_line_and_exit_2(cli, args, text):
    res = cli("survival", "paper-ehdav", "--n", "2", "--duration", "0.2", *args)
    assert res.returncode == 2 and text in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_hexacopter_survives_from_a_quarter_of_its_weight_per_rotor_and_batches_do_not_matter():
    """Without a rotor the hexacopter hovers level on four (the opposite one stopped, m g / 4 each); the metric
    of a design is the same bits alone as in a batch (docs/faults.md: a constraint on a knife's edge)."""
    hexa = load_vehicle("examples/hexacopter.toml")
    quarter = hexa.mass * hexa.gravity / 4
    x = np.array([[quarter - 1e-6], [quarter + 1e-6], [6.0]])
    cols, status = compute_metrics(DesignBatch(hexa, ["max_thrust"], x), resolve_metrics(["one_failure"]))
    assert status == ["ok"] * 3 and cols["survives_one_failure"].tolist() == [0, 1, 1]
    assert np.all(cols["one_failure_spin"] == 0.0)
    np.testing.assert_allclose(cols["one_failure_margin"], x[:, 0] - quarter, rtol=0, atol=1e-8)
    alone = [compute_metrics(DesignBatch(hexa, ["max_thrust"], x[[i]]), resolve_metrics(["one_failure"]))[0]
             for i in range(3)]
    np.testing.assert_array_equal([a["one_failure_margin"][0] for a in alone], cols["one_failure_margin"])
