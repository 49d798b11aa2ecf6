"""`ionocraft simulate` from the command line."""

from __future__ import annotations

import json

import pytest


def test_yaw_step_json_alpha_03(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--set", "alpha=0.3", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    for key in ("final_state", "max_abs_yaw_error", "saturated_fraction", "stop_reason"):
        assert key in data
    assert data["stop_reason"] == "completed"
    assert abs(data["final_state"]["yaw"] - 1.5707963) < 1e-3
    assert set(data["final_state"]) >= {"x", "yaw", "yaw_dot"}


def test_yaw_step_alpha_zero_refused_then_subsystem(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--set", "alpha=0", "--json")
    assert res.returncode == 2 and "yaw, yaw_dot" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--set", "alpha=0", "--controllable-subsystem",
              "--json")
    data = json.loads(res.stdout)
    assert abs(data["final_state"]["yaw"]) < 1e-9 and data["final_abs_yaw_error"] > 1.5


def test_files_written(cli, tmp_path):
    import numpy as np

    from ionocraft.io.outputs import read_csv_provenance

    res = cli("simulate", "paper-ehdav", "--scenario", "position-step", "--duration", "0.5",
              "--plot", tmp_path / "ts.png", "--path-plot", tmp_path / "p.png", "--animate", tmp_path / "a.gif",
              "--csv", tmp_path / "r.csv", "--npz", tmp_path / "r.npz", "--summary-csv", tmp_path / "new" / "v.csv",
              "--n", "3", "--thrust-gain-std", "0.02", "--record-every", "10")
    assert res.returncode == 0, res.stderr
    for name in ("ts.png", "p.png", "a.gif", "r.csv", "r.npz", "new/v.csv"):
        assert (tmp_path / name).stat().st_size > 0
    assert "Monte Carlo: 3 of 3 completed" in res.stdout
    prov = read_csv_provenance(tmp_path / "r.csv")
    assert prov["command"].startswith("ionocraft simulate paper-ehdav") and prov["settings"]["record_every"] == 10
    rows = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=2)
    assert rows.shape == (3 * 51, 1 + 1 + 12 + 8)                   # every vehicle, 0.5 s / (10 x 1 ms) + 1
    assert read_csv_provenance(tmp_path / "new" / "v.csv")["kind"] == "simulation"
    with np.load(tmp_path / "r.npz") as z:
        assert json.loads(str(z["provenance"]))["command"] == prov["command"]
        assert z["states"].shape == (3, 51, 12) and z["plant_thrust_gain"].shape == (3, 4)


def test_monte_carlo_json(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "1", "--n", "20",
              "--mass-std", "0.05", "--json")
    assert res.returncode == 0, res.stderr
    mc = json.loads(res.stdout)["monte_carlo"]
    for key in ("final_position_error_m", "max_abs_yaw_error_rad", "settling_time_s", "saturated_fraction"):
        assert set(mc[key]) >= {"median", "p5", "p95", "max"}
    assert mc["n_vehicles"] == 20 and mc["completed"] == 20
    d = json.loads(res.stdout)
    assert d["vehicle_index"] == 0 and d["n_vehicles"] == 20         # the top-level keys are vehicle 0's


def test_monte_carlo_run_wide_warnings_are_not_vehicle_0s(cli):
    """Thinned records apply to every vehicle: said once, without the 'vehicle 0:' of vehicle 0's own
    warnings (its target), on stderr; the JSON's warnings (vehicle 0's summary) keep it."""
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--set", "alpha=0", "--controllable-subsystem",
              "--duration", "1", "--n", "3", "--record-every", "10", "--json")
    assert res.returncode == 0, res.stderr
    lines = res.stderr.strip().splitlines()
    assert "warning: vehicle 0: yaw target not reached: final error 90.0 deg (band 1.8 deg)" in lines
    thinned = [line for line in lines if "records thinned" in line]
    assert thinned == ["warning: records thinned to every 10th step (0.01 s): the series, files and figures hold "
                       "those samples; settling time, peaks and final values are taken at every step"]
    d = json.loads(res.stdout)
    assert d["warnings"][-1] == thinned[0].removeprefix("warning: ")


def test_target_not_reached_warns(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--set", "alpha=0", "--controllable-subsystem",
              "--duration", "1")
    assert res.returncode == 0
    assert res.stderr.strip().splitlines() == ["warning: yaw target not reached: final error 90.0 deg (band 1.8 deg)"]
    assert "target reached: NO" in res.stdout
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--set", "alpha=0", "--controllable-subsystem",
              "--duration", "1", "--json")
    data = json.loads(res.stdout)
    assert data["target_reached"] is False and data["warnings"] == ["yaw target not reached: final error 90.0 deg "
                                                                    "(band 1.8 deg)"]
    assert data["settling_time"] is None and "1.8 deg" in data["settling_definition"]
    assert data["provenance"]["settings"]["controllable_subsystem"] is True


def test_bracket_yaw_tilted_vehicle_turns(cli):
    """Issue 10 item 4: at alpha = 0.3 the default bracket-yaw turns 90 deg (it turned 1.8e-6 rad)."""
    res = cli("simulate", "paper-ehdav", "--scenario", "bracket-yaw", "--model", "rigid_body", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert abs(data["final_state"]["yaw"] - 1.5707963) < 1e-5 and data["target_reached"]
    assert data["hold"] == "none" and 1e-4 < data["dt"] < 1e-3 and res.stderr == ""


def test_work_too_large_refused_at_once(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--dt", "1e-12", "--duration", "1", timeout=60)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "is estimated to take" in res.stderr and "--yes" in res.stderr
    res = cli("simulate", "paper-ehdav", "--scenario", "yaw-step", "--n", "1000000000", timeout=60)
    assert res.returncode == 2 and "of memory" in res.stderr and "Traceback" not in res.stderr


def test_progress_is_readable_in_a_log(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "0.5", "--progress")
    assert res.returncode == 0
    assert "\r" not in res.stderr
    lines = [line for line in res.stderr.splitlines() if line.startswith("simulating")]
    assert lines and "500/500" in lines[-1]


@pytest.mark.parametrize("args, pattern", [
    (["--scenario", "barrel-roll"], "invalid choice"),
    (["--scenario", "yaw-step", "--dt", "0"], "argument --dt: must be > 0, got '0'"),
    (["--scenario", "yaw-step", "--duration", "inf"], "must be a finite number"),
    (["--scenario", "yaw-step", "--n", "0"], "must be >= 1"),
    (["--scenario", "yaw-step", "--q", "heading=1"], "unknown state 'heading'"),
    (["--scenario", "yaw-step", "--sensor-noise", "yaw=abc"], "not a number"),
    (["--scenario", "yaw-step", "--plot", "x.docx"], "unsupported file type '.docx'"),
    (["--scenario", "yaw-step", "--animate", "x.mp4"], "unsupported file type '.mp4'; use .gif"),
    (["--scenario", "yaw-step", "--npz", "x.csv"], "--npz 'x.csv': unsupported file type '.csv'; use .npz"),
    (["--scenario", "yaw-step", "--summary-csv", "x.npz"], "use .csv"),
    (["--scenario", "yaw-step", "--csv", "tests/conftest.py/x.csv"], "is a file, so the folder cannot be created"),
    (["--scenario", "bracket-yaw"], "needs --model rigid_body"),
    (["--scenario", "yaw-step", "--actuation", "voltage"], "electrical data"),
    (["--scenario", "yaw-step", "--initial", "roll=0.1", "--initial", "roll=0.2"],
     "--initial roll given twice (0.1, 0.2): give each state once"),
    (["--scenario", "position-step", "--reference", "x=0", "--reference", "x=1"], "--reference x given twice"),
    (["--scenario", "yaw-step", "--damping", "x=1e-5", "--damping", "x=2e-5"],
     "--damping x given twice (1e-5, 2e-5): give each axis once"),
    (["--scenario", "yaw-step", "--sensor-noise", "yaw=1e-3", "--sensor-noise", "yaw=1e-4"],
     "--sensor-noise yaw given twice"),
])
def test_bad_input_one_line(cli, args, pattern):
    res = cli("simulate", "paper-ehdav", *args)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert pattern in res.stderr and "Traceback" not in res.stderr


def test_sensor_noise_all_sets_the_states_not_named():
    """``all=STD`` and a named state, in either order: the named one keeps its own (not the last one given)."""
    from ionocraft.cli.simulate import _noise
    from ionocraft.model.states import state_index

    for items in (["all=1e-4", "yaw=1e-2"], ["yaw=1e-2", "all=1e-4"]):
        noise = _noise(items)
        assert noise[state_index("yaw")] == 1e-2 and noise[state_index("x")] == 1e-4
