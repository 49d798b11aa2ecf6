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


@pytest.mark.slow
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


# ----------------------------------------------------------------------------- fuzzed options (issue 28)

from hypothesis import example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

#: Texts a fuzzer gave the numeric options: out-of-range integers, denormals, non-numbers, NUL.
ODD = ["-1", "0", "2**70", "1180591620717411303424", "18446744073709551616", "99999999999999999999999", "1e3",
       "5e-324", "1e-300", "-0.0", "nan", "inf", "-inf", "1e300", "", " ", "0x10", "1_000", "\x00", "1\x00", "abc"]


def _texts(numbers):
    return st.sampled_from(ODD) | numbers.map(str) | st.text(max_size=6)


#: Each numeric option of simulate and its draws; the valid ones are kept small (the run stays short).
OPTIONS = {
    "--seed": _texts(st.integers(-2**70, 2**70)),
    "--n": _texts(st.integers(-3, 6)),
    "--duration": _texts(st.floats(max_value=0.03)),
    "--dt": _texts(st.floats(min_value=2e-3) | st.floats(max_value=0.0)),
    "--record-every": _texts(st.integers(-3, 40) | st.integers(10**20, 10**30)),
}


@settings(max_examples=30)
@given(st.sampled_from(sorted(OPTIONS)).flatmap(lambda o: st.tuples(st.just(o), OPTIONS[o])))
@example(("--seed", "-1"))
@example(("--seed", "1180591620717411303424"))
@example(("--dt", "5e-324"))
@example(("--duration", "1e300"))
def test_property_numeric_options_answer_or_refuse_in_one_line(cli, option_value):
    """``simulate`` with any text for a numeric option: exit 0/1, or 2 with one line; never a traceback."""
    option, value = option_value
    r = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "0.02", "--no-progress",
                f"{option}={value}")
    assert r.returncode in (0, 1, 2), r.stderr
    if r.returncode == 2:
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("ionocraft"), r.stderr


@settings(max_examples=20)
@given(st.sampled_from(["analyze", "authority", "tilt", "size"]), st.sampled_from(["alpha", "mass", "arm"]),
       st.sampled_from(["1e-310", "5e-324", "1e-300", "-1e-310", "1e300", "1e-30", "1e30", "0.1\x00", "0"])
       | st.floats(allow_nan=False).map(repr))
@example("analyze", "alpha", "1e-310")
@example("authority", "alpha", "1e-310")
@example("simulate", "mass", "1e-300")
def test_property_extreme_parameters_answer_or_refuse_in_one_line(cli, command, name, value):
    """Extreme magnitudes through --set: an answer (exit 0 or 1) or one line (exit 2), never NumPy's LinAlgError."""
    extra = ["--scenario", "hover-recovery", "--duration", "0.02", "--no-progress"] if command == "simulate" else []
    r = cli(command, "paper-ehdav", *extra, "--set", f"{name}={value}")
    assert r.returncode in (0, 1, 2), r.stderr
    if r.returncode == 2:
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"ionocraft {command}: error: "), r.stderr


@pytest.mark.parametrize("command", [["simulate", "paper-ehdav", "--scenario", "hover-recovery"],
                                     ["sweep", "paper-ehdav", "--grid", "alpha=0:0.5:2"],
                                     ["design", "paper-ehdav", "--maximize", "acai"]])
@pytest.mark.parametrize("seed", ["-1", str(2**70)])
def test_every_seed_option_states_the_allowed_range(cli, command, seed):
    r = cli(*command, f"--seed={seed}")
    assert r.returncode == 2
    assert r.stderr.strip() == (f"ionocraft {command[0]}: error: argument --seed: a seed must be a whole number from "
                                f"0 to 2**64 - 1 (18446744073709551615), got '{seed}' (see ionocraft {command[0]} "
                                "--help)")


def test_the_api_checks_seeds_in_the_same_place():
    from ionocraft.errors import SEED_MAX, ParameterError, check_seed
    from ionocraft.model.vehicle import load_vehicle
    from ionocraft.simulation import simulate

    assert check_seed(SEED_MAX) == SEED_MAX
    for bad in (-1, SEED_MAX + 1, 1.5, True, "3"):
        with pytest.raises(ParameterError, match=r"seed must be a whole number from 0 to 2\*\*64 - 1"):
            check_seed(bad)
    with pytest.raises(ParameterError, match="seed must be a whole number"):
        simulate(load_vehicle("paper-ehdav"), scenario="hover-recovery", duration=0.01, seed=2**70)


def test_a_denormal_dt_is_refused_in_one_line(cli):
    r = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "0.02", "--dt", "5e-324")
    assert r.returncode == 2
    assert r.stderr.strip() == ("ionocraft simulate: error: dt 4.94066e-324 s is too small for a duration of 0.02 s: "
                                "inf steps, at most 2**53 can be counted; use dt >= 2.22e-18 s")
