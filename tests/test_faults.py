"""Thruster faults in flight (issue 29, item 1): off, stuck, weakened, arcing; the controller does not know,
unless it detects a lost thruster (item 2: detection delay, reconfiguration)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ionocraft.errors import ParameterError
from ionocraft.model.faults import Fault, fault_changes, parse_fault, read_fault_file
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

EHDAV = load_vehicle("paper-ehdav")
RUN = dict(duration=0.6, record_every=1)


@pytest.fixture(scope="module")
def healthy():
    return simulate(EHDAV, "hover-recovery", **RUN)


def test_a_thruster_off_changes_nothing_before_and_gives_no_thrust_after(healthy):
    """Off at 0.3 s (step 300): the flight is the healthy one's to the bit until then; thruster 2 applies 0
    after, its command goes on (the LQR does not know) and the vehicle with three thrusters diverges."""
    r = simulate(EHDAV, "hover-recovery", faults="thruster=2,kind=off,at=0.3", **RUN)
    np.testing.assert_array_equal(r.states[0, :301], healthy.states[0, :301])
    np.testing.assert_array_equal(r.thrust_applied[0, :300], healthy.thrust_applied[0, :300])
    flown = np.all(np.isfinite(r.states[0]), axis=1)
    assert np.all(r.thrust_applied[0, 300:][flown[300:], 1] == 0.0)
    assert np.all(r.thrust_commanded[0, 300:][flown[300:], 1] > 0)
    assert r.stop_reason[0].startswith("diverged")
    assert r.provenance["settings"]["faults"] == [{"thruster": 2, "kind": "off", "at": 0.3, "until": None,
                                                   "value": 0.0, "rate": 0.0, "duration": 0.0}]


def test_stuck_weakened_and_ending_faults_act_on_the_applied_thrust():
    faults = [Fault(1, "stuck", at=0.1, until=0.2, value=1e-4), Fault(3, "gain", at=0.15, value=0.5)]
    r = simulate(EHDAV, "hover-recovery", faults=faults, **RUN)
    app, cmd = r.thrust_applied[0], np.clip(r.thrust_commanded[0], 0.0, EHDAV.thrust_limits[:, 1])
    assert np.all(app[100:200, 0] == 1e-4)
    np.testing.assert_array_equal(app[200:, 0], cmd[200:, 0])            # the stuck thruster recovers at until
    np.testing.assert_array_equal(app[150:, 2], 0.5 * cmd[150:, 2])
    np.testing.assert_array_equal(app[:150, 2], cmd[:150, 2])


def test_arcing_dropouts_are_drawn_per_vehicle_from_the_seed():
    """Dropouts of 5 ms at 20 per second: vehicle 0 of a Monte Carlo sees the events it sees alone (same seed),
    the others their own; the applied thrust is zero in each dropout; the provenance counts them.  (The batch's
    run is cut into kernel calls at the other vehicles' events too, and each call starts with exact cosines:
    vehicle 0's flight agrees with its own to rounding, not to the bit.)"""
    arcing = dict(thruster=1, kind="arcing", at=0.05, rate=20.0, duration=0.005)
    batch = simulate(EHDAV, "hover-recovery", n_vehicles=3, faults=[arcing], seed=7, **RUN)
    alone = simulate(EHDAV, "hover-recovery", faults=[arcing], seed=7, **RUN)
    np.testing.assert_allclose(batch.thrust_applied[0], alone.thrust_applied[0], rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(batch.thrust_applied[0] == 0.0, alone.thrust_applied[0] == 0.0)
    off = batch.thrust_applied[:, :-1, 0] == 0.0
    assert off[0].any() and not np.array_equal(off[0], off[1])
    _, events = fault_changes([Fault(**arcing)], 3, 4, 600, 1e-3, seed=7)
    for v in range(3):
        steps = sorted({k for a, b in events[(v, 1)] for k in range(int(np.ceil(a / 1e-3 - 1e-9)),
                                                                    int(np.ceil(b / 1e-3 - 1e-9)))})
        np.testing.assert_array_equal(np.flatnonzero(off[v]), steps)
    counts = batch.provenance["settings"]["fault_events"]["dropouts_per_vehicle"]
    assert counts == {"1": sum(len(events[(v, 1)]) for v in range(3))} and 10 < counts["1"] < 60


def test_overlapping_faults_compose_in_the_order_they_start():
    changes, _ = fault_changes([Fault(2, "gain", at=0.1, value=0.5), Fault(2, "stuck", at=0.2, until=0.3,
                                                                          value=2.0)], 1, 4, 1000, 1e-3)
    table = {s: (g.tolist(), o.tolist()) for s, _, _, g, o in changes}
    assert table == {100: ([0.5], [0.0]), 200: ([0.0], [2.0]), 300: ([0.5], [0.0])}


def test_fault_files_and_specs(tmp_path):
    assert read_fault_file("examples/faults/arcing.toml")[0] == Fault(1, "arcing", at=0.2, rate=5.0, duration=0.002)
    bad = tmp_path / "bad.toml"
    bad.write_text('[[fault]]\nthruster = 1\nkind = "off"\nat_s = 0.1\n')
    with pytest.raises(ParameterError, match="fault 1: unknown key 'at_s'"):
        read_fault_file(bad)
    with pytest.raises(ParameterError, match="does not exist"):
        read_fault_file(tmp_path / "none.toml")
    with pytest.raises(ParameterError, match="at given twice"):
        parse_fault("thruster=1,kind=off,at=1,at=2")
    with pytest.raises(ParameterError, match="method rk4"):
        simulate(EHDAV, "hover-recovery", method="adaptive", faults="thruster=1,kind=off,at=0.1", duration=0.2)


@pytest.mark.parametrize("spec, text", [
    ("thruster=9,kind=off,at=0.5", "the vehicle has thrusters 1 to 4"),
    ("thruster=2,kind=melt", "kinds: off, stuck, gain, arcing"),
    ("thruster=2,kind=off,at=5", "starts after the run"),
    ("thruster=2,kind=arcing,rate=-1,duration=0.1", "needs rate > 0"),
    ("thruster=2,kind=gain,value=1.5", "0 to 1"),
])
def test_bad_faults_get_one_line_and_exit_2(cli, spec, text):
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "1", "--fault", spec)
    assert res.returncode == 2 and text in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------ detection and reconfiguration (item 2)

OCTO = load_vehicle(EXAMPLES / "octocopter.toml")
LOSE_1 = dict(faults="thruster=1,kind=off,at=0.3", duration=2.0)


def test_a_redundant_vehicle_holds_with_reconfiguration_and_drifts_without():
    """The octocopter keeps a level hover without rotor 1: the reconfigured LQR (the gain of the other seven,
    the allocator dropping rotor 1) holds the origin; the unaware one keeps an offset and turns in yaw."""
    unaware = simulate(OCTO, "hover-recovery", **LOSE_1)
    aware = simulate(OCTO, "hover-recovery", detection_delay=0.05, **LOSE_1)
    for r in (unaware, aware):
        assert r.stop_reason == ["completed"]
    end = aware.states[0, -1]
    assert np.linalg.norm(end[[0, 2, 4]]) < 1e-4 and abs(end[10]) < 0.02         # (yaw settles slowest)
    off = unaware.states[0, -1]
    assert np.linalg.norm(off[[0, 2, 4]]) > 0.02 and abs(off[10]) > 0.05
    after = aware.time > 0.35
    assert np.all(aware.thrust_commanded[0, after, 0] == 0.0)        # the allocator dropped it
    switch = aware.provenance["settings"]["detection"]["switches"]
    assert [(s["thrusters"], s["fault_s"], s["detected_s"]) for s in switch] == [([1], 0.3, 0.35)]
    assert "hover LQR of the remaining thrusters" in switch[0]["controller"]
    assert "detection" not in unaware.provenance["settings"]


def test_a_vehicle_without_a_level_hover_has_no_reconfigured_lqr_and_is_told_of_the_spin(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "1", "--fault",
              "thruster=1,kind=off,at=0.5", "--detect-delay", "0.01")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "cannot hold a level hover" in res.stderr and "--controller relaxed-hover" in res.stderr


@pytest.mark.parametrize("extra, text", [
    (["--fault", "thruster=9,kind=off,at=0.5", "--detect-delay", "0.01"], "the vehicle has thrusters 1 to 4"),
    (["--fault", "thruster=1,kind=off,at=0.5", "--detect-delay", "-0.1"], "must be a time >= 0"),
    (["--detect-delay", "0.01"], "needs a fault of kind off"),
    (["--fault", "thruster=1,kind=gain,value=0.5", "--detect-delay", "0.01"], "needs a fault of kind off"),
])
def test_bad_detections_get_one_line_and_exit_2(cli, extra, text):
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "1", *extra)
    assert res.returncode == 2 and text in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_fault_file_may_give_the_detection_delay(tmp_path):
    path = tmp_path / "lost.toml"
    path.write_text('detection_delay = 0.05\n[[fault]]\nthruster = 1\nkind = "off"\nat = 0.2\n')
    faults, delay = read_fault_file(path, with_delay=True)
    assert faults == [Fault(1, "off", 0.2)] and delay == 0.05
    assert read_fault_file(path) == faults
    path.write_text('detection_delay = -1\n[[fault]]\nthruster = 1\nkind = "off"\n')
    with pytest.raises(ParameterError, match="detection_delay must be a time >= 0"):
        read_fault_file(path)
