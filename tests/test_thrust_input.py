"""Open-loop thrust from Python and the CLI: ``simulate(thrust=...)`` and ``--thrust-file``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ionocraft.control.lqr import hover_lqr
from ionocraft.errors import ParameterError
from ionocraft.model.states import state_index
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate
from ionocraft.simulation.thrust_input import ThrustInput, read_thrust_file


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("paper-ehdav")


def _write(path, header, rows, comment="# test file"):
    lines = [comment, ",".join(header)] + [",".join(f"{x:.17g}" for x in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_replaying_a_closed_loop_run_open_loop_gives_the_same_bits(vehicle):
    """The LQR's commands, flown back as a per-step table, are the same run: applied thrust and states equal."""
    closed = simulate(vehicle, scenario="hover-recovery", duration=0.5)
    table = closed.thrust_commanded[0, :-1]                  # one row per step
    replay = simulate(vehicle, thrust=table, initial_state=closed.initial_state[0], hold="step")
    assert replay.scenario == "open-loop-thrust"
    assert np.array_equal(replay.states, closed.states)
    assert np.array_equal(replay.thrust_applied[:, :-1], closed.thrust_applied[:, :-1])
    assert replay.provenance["settings"]["thrust"]["rows"] == table.shape[0]


def test_a_function_of_the_state_flies_the_lqr_law(vehicle):
    """An LQR written as f(t, state) in Python equals the compiled law (heading frame off: u = u0 - K x)."""
    lqr = hover_lqr(vehicle)
    closed = simulate(vehicle, scenario="hover-recovery", duration=0.3, yaw_frame=False)

    def law(t, state):
        return lqr.hover_thrust - lqr.K @ state

    mine = simulate(vehicle, thrust=law, duration=0.3, initial_state=closed.initial_state[0])
    assert mine.hold == "step"
    assert np.max(np.abs(mine.states - closed.states)) < 1e-12
    assert np.max(np.abs(mine.thrust_commanded - closed.thrust_commanded)) < 1e-15


def test_free_fall_and_hover_against_closed_forms(vehicle):
    """Zero thrust falls as -g t^2 / 2 (no damping in the preset); the trim thrust holds hover."""
    fall = simulate(vehicle, thrust=np.zeros((1, 4)), thrust_times=[0.0], duration=0.4)
    z = fall.state("z")[0]
    assert np.max(np.abs(z - (-0.5 * vehicle.gravity * fall.time ** 2))) < 1e-12
    trim = hover_trim(vehicle).thrust
    hover = simulate(vehicle, thrust=lambda t: trim, duration=0.5)
    assert np.max(np.abs(hover.states)) < 1e-9 and hover.stop_reason == ["completed"]


def test_table_times_hold_and_linear(vehicle):
    trim = hover_trim(vehicle).thrust
    rows = np.array([trim, trim * 1.02, trim])
    held = ThrustInput.from_table(rows, [0.0, 0.1, 0.2])
    assert np.array_equal(held.thrust_at([0.05, 0.1, 0.15, 0.3]), rows[[0, 1, 1, 2]])
    linear = ThrustInput.from_table(rows, [0.0, 0.1, 0.2], interpolation="linear")
    assert np.allclose(linear.thrust_at([0.05])[0], trim * 1.01, rtol=1e-14)
    # the held table's jumps are breaks of the adaptive integrator: RK4 and DOP853 agree
    rk4 = simulate(vehicle, thrust=rows, thrust_times=[0.0, 0.1, 0.2], duration=0.3)
    ref = simulate(vehicle, thrust=rows, thrust_times=[0.0, 0.1, 0.2], duration=0.3, method="adaptive")
    assert np.max(np.abs(rk4.states - ref.states)) < 1e-9
    z_dot = rk4.state("z_dot")[0]
    assert z_dot[-1] > 0          # 2 % more thrust for 0.1 s, then hover: climbing at a constant speed
    assert abs(z_dot[-1] - 0.02 * vehicle.gravity * 0.1) < 1e-9


def test_rigid_body_open_loop_rolls_past_90_degrees_and_stops_only_at_pitch_90(vehicle):
    trim = hover_trim(vehicle).thrust
    x0 = np.zeros(12)
    x0[state_index("roll_dot")] = 4.0
    roll = simulate(vehicle, thrust=lambda t: trim, duration=1.0, model="rigid_body", initial_state=x0)
    assert roll.stop_reason == ["completed"]
    assert np.nanmax(np.abs(roll.state("roll")[0])) > math.radians(180)
    x0 = np.zeros(12)
    x0[state_index("pitch_dot")] = 4.0
    pitch = simulate(vehicle, thrust=lambda t: trim, duration=1.0, model="rigid_body", initial_state=x0)
    assert pitch.stop_reason[0].startswith("stopped: pitch reached +-90 deg, where the Euler angles are singular")
    assert pitch.run_time[0] == pytest.approx(math.pi / 2 / 4.0, abs=2e-3)
    # the paper model has no singular attitude; the scenarios keep their 90 deg stop
    paper = simulate(vehicle, thrust=lambda t: trim, duration=1.0, initial_state=x0)
    assert paper.stop_reason == ["completed"]
    limited = simulate(vehicle, thrust=lambda t: trim, duration=1.0, initial_state=x0, attitude_limit=math.pi / 2)
    assert limited.stop_reason[0].startswith("diverged: pitch or roll beyond 90 deg")


def test_monte_carlo_of_an_open_loop_table(vehicle):
    """Each vehicle of an open-loop Monte Carlo is the single run with its own plant (thrust mismatch)."""
    from ionocraft.simulation import Uncertainty

    table = np.tile(hover_trim(vehicle).thrust, (200, 1))
    res = simulate(vehicle, thrust=table, n_vehicles=4, seed=3, uncertainty=Uncertainty(thrust_gain_std=0.05))
    gain = res.plant["thrust_gain"]
    assert len(set(np.round(res.state("z")[:, -1], 12))) == 4
    for i in range(4):
        alone = simulate(vehicle, thrust=table, thrust_gain=gain[i])
        assert np.array_equal(alone.states[0], res.states[i])


@pytest.mark.parametrize("kwargs, message", [
    ({"thrust": np.zeros((10, 3))}, "3 columns but the vehicle has 4 thrusters"),
    ({"thrust": [["a", 1, 2, 3]]}, "thrust must be numbers"),
    ({"thrust": np.zeros((10, 4)), "thrust_times": np.arange(9.0)}, "9 values for 10 rows"),
    ({"thrust": np.zeros((3, 4)), "thrust_times": [0.0, 0.2, 0.1]}, "must increase strictly"),
    ({"thrust": np.zeros((3, 4)), "thrust_times": [0.1, 0.2, 0.3]}, "must start at 0 s"),
    ({"thrust": np.full((3, 4), np.nan)}, "not finite"),
    ({"thrust": np.zeros((10, 4)), "duration": 0.1}, "has 10 rows (one per step) but the run has 100 steps"),
    ({"thrust": lambda t: [0.0, 0.0], "duration": 0.1}, "returned 2 values"),
    ({"thrust": lambda t, x: x[:4], "duration": 0.1, "method": "adaptive"}, "use method 'rk4'"),
    ({"thrust": lambda t: 1 / 0, "duration": 0.1}, "the thrust function failed at t = 0"),
    ({"thrust": lambda t: [0.0] * 4}, "needs a duration"),
    ({"thrust": lambda t, x: x[:4], "scenario": "yaw-step"}, "a feedback of its own"),
    ({"thrust": np.zeros((10, 4)), "scenario": "bracket-yaw", "model": "rigid_body"}, "an excitation thrust goes"),
    ({"thrust": np.zeros((10, 4)), "Q": {"x": 1.0}}, "no controller"),
])
def test_bad_thrust_is_refused(vehicle, kwargs, message):
    with pytest.raises(ParameterError, match=message.replace("(", r"\(").replace(")", r"\)").replace("+", r"\+")):
        simulate(vehicle, **kwargs)


def test_read_thrust_file_columns_and_commanded_fallback(tmp_path):
    path = _write(tmp_path / "u.csv", ["time_s", "thrust_1_N", "thrust_2_N", "note"],
                  [[0, 1e-4, 2e-4, 7], [0.5, 0, 0, 8]])
    inp = read_thrust_file(path, 2)
    assert inp.values.tolist() == [[1e-4, 2e-4], [0.0, 0.0]] and inp.duration == 0.5 and inp.source == str(path)
    path = _write(tmp_path / "c.csv", ["time_s", "x_m", "thrust_1_commanded_N", "thrust_1_applied_N"],
                  [[0, 0, 3e-4, 2e-4]])
    assert read_thrust_file(path, 1).values.tolist() == [[3e-4]]
    with pytest.raises(ParameterError, match="needs columns thrust_1_N, thrust_2_N, thrust_3_N"):
        read_thrust_file(_write(tmp_path / "b.csv", ["time_s", "thrust_1_N"], [[0, 1]]), 3)
    with pytest.raises(ParameterError, match="more thrusters"):
        read_thrust_file(_write(tmp_path / "b.csv", ["time_s", "thrust_1_N", "thrust_2_N"], [[0, 1, 1]]), 1)
    with pytest.raises(ParameterError, match="no 'time_s' column"):
        read_thrust_file(_write(tmp_path / "b.csv", ["t", "thrust_1_N"], [[0, 1]]), 1)
    (tmp_path / "e.csv").write_text("# only a comment\n")
    with pytest.raises(ParameterError, match="is empty"):
        read_thrust_file(tmp_path / "e.csv", 1)
    (tmp_path / "r.csv").write_text("time_s,thrust_1_N\n0,1\n0.1\n")
    with pytest.raises(ParameterError, match="line 3: 1 values for 2 columns"):
        read_thrust_file(tmp_path / "r.csv", 1)


def test_cli_replays_a_csv_of_a_closed_loop_run(cli, tmp_path):
    """``simulate --csv`` of an LQR run, flown back with ``--thrust-file`` (its commanded columns)."""
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--duration", "0.3", "--csv",
              tmp_path / "closed.csv", "--json")
    assert res.returncode == 0, res.stderr
    closed = json.loads(res.stdout)
    res = cli("simulate", "paper-ehdav", "--thrust-file", tmp_path / "closed.csv", "--hold", "step",
              "--initial", "x=0.05", "--initial", "y=-0.05", "--initial", "z=0.05", "--initial", "pitch=0.1",
              "--initial", "roll=-0.1", "--initial", "yaw=0.2", "--csv", tmp_path / "open.csv", "--json")
    assert res.returncode == 0, res.stderr
    replay = json.loads(res.stdout)
    assert replay["scenario"] == "open-loop-thrust"
    assert replay["provenance"]["settings"]["thrust"]["source"] == str(tmp_path / "closed.csv")
    for name, value in closed["final_state"].items():
        # the file keeps 10 digits, and open loop the error grows (the hover is a chain of integrators)
        assert replay["final_state"][name] == pytest.approx(value, rel=1e-6, abs=1e-7), name
    a = np.loadtxt(tmp_path / "closed.csv", delimiter=",", skiprows=2)
    b = np.loadtxt(tmp_path / "open.csv", delimiter=",", skiprows=2)
    assert np.max(np.abs(a[:, 1:13] - b[:, 1:13])) < 1e-6


def test_open_loop_runs_warn_of_no_missed_target(cli, tmp_path):
    """No controller pursues a reference in an open-loop run: no "target not reached" warnings, only stops."""
    res = cli("simulate", "paper-ehdav", "--thrust-file", "examples/thrust-roll-doublet.csv", "--json")
    assert res.returncode == 0 and res.stderr == "" and json.loads(res.stdout)["warnings"] == []


def test_cli_initial_and_reference_override_the_scenario(cli):
    res = cli("simulate", "paper-ehdav", "--scenario", "position-step", "--reference", "x=-0.05",
              "--initial", "yaw=0.3", "--duration", "5", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["reference"]["x"] == -0.05 and data["reference"]["z"] == 0.05     # z kept from the scenario
    assert data["final_state"]["x"] == pytest.approx(-0.05, abs=2e-3)
    assert data["final_state"]["yaw"] == pytest.approx(0.0, abs=2e-3)


@pytest.mark.parametrize("args, message", [
    ([], "needs --scenario NAME or --thrust-file FILE.csv"),
    (["--scenario", "bracket-yaw", "--model", "rigid_body", "--thrust-file", "u.csv"], "is open loop"),
    (["--thrust-file", "missing.csv"], "does not exist"),
    (["--thrust-file", "u.csv", "--r", "1"], "need a --scenario"),
    (["--thrust-file", "text.csv"], "line 3, column thrust_2_N: 'abc' is not a number"),
    (["--thrust-file", "short.csv"], "needs columns thrust_1_N, thrust_2_N, thrust_3_N, thrust_4_N"),
    (["--scenario", "yaw-step", "--initial", "rol=1"], "unknown state 'rol'"),
    (["--scenario", "yaw-step", "--reference", "yaw=nan"], "must be a finite number"),
    (["--scenario", "yaw-step", "--reference", "roll=0.1"], "a hover reference sets only x, y, z (m) and yaw"),
    (["--thrust-file", "u.csv", "--controller", "lqr"], "--controller, --mpc-horizon, --q"),
    (["--thrust-file", "u.csv", "--sensor-noise", "all=1e-4"], "an open-loop thrust run has none"),
    (["--thrust-file", "late.csv"], "late.csv' line 4: the first time_s must be 0"),
    (["--thrust-file", "back.csv"], "back.csv' line 5: time_s 0.1 s does not come after the line before's 0.2 s"),
])
def test_cli_bad_thrust_input_one_line_exit_2_nothing_written(cli, tmp_path, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "u.csv", ["time_s"] + [f"thrust_{k}_N" for k in range(1, 5)], [[0, 1e-4, 1e-4, 1e-4, 1e-4],
                                                                                       [0.1, 0, 0, 0, 0]])
    (tmp_path / "text.csv").write_text("# c\ntime_s,thrust_1_N,thrust_2_N,thrust_3_N,thrust_4_N\n0,1,abc,1,1\n")
    _write(tmp_path / "short.csv", ["time_s", "thrust_1_N"], [[0, 1e-4]])
    header = ["time_s"] + [f"thrust_{k}_N" for k in range(1, 5)]
    (tmp_path / "late.csv").write_text("# c\n# c\n" + ",".join(header) + "\n0.1,0,0,0,0\n")
    _write(tmp_path / "back.csv", header, [[0, 0, 0, 0, 0], [0.2, 0, 0, 0, 0], [0.1, 0, 0, 0, 0]])
    res = cli("simulate", "paper-ehdav", *args, "--csv", tmp_path / "out.csv")
    assert res.returncode == 2
    assert message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.stderr and not (tmp_path / "out.csv").exists()


def test_waypoints_move_the_reference(vehicle, tmp_path, cli):
    """Each waypoint is held from its time: the run equals consecutive runs that each start where the last
    ended with the next reference (the kernel's chunks switch x_ref), and its target is the last waypoint."""
    from ionocraft.simulation.reference import Waypoints, read_waypoint_file

    wp = Waypoints.from_table([0.0, 1.0], [{"x": 0.0}, {"x": 0.05, "yaw": 0.5}])
    run = simulate(vehicle, scenario="position-step", waypoints=wp, duration=2.0)
    first = simulate(vehicle, scenario="position-step", reference=wp.states[0], duration=1.0)
    second = simulate(vehicle, scenario="position-step", reference=wp.states[1], duration=1.0,
                      initial_state=first.states[0, -1])
    assert np.allclose(run.states[0, :1001], first.states[0], rtol=0, atol=1e-15)
    assert np.allclose(run.states[0, 1000:], second.states[0], rtol=0, atol=1e-12)
    assert run.reference[0, 0] == 0.05 and run.summary(0)["target_reached"]
    assert run.provenance["settings"]["waypoints"]["waypoints"][1]["yaw"] == 0.5
    batch = simulate(vehicle, scenario="position-step", waypoints=wp, duration=2.0, n_vehicles=2, progress=True)
    assert np.allclose(batch.states[1], run.states[0], rtol=0, atol=1e-12)
    (tmp_path / "w.csv").write_text("# c\ntime_s,x_m,yaw_rad\n0,0,0\n1,0.05,0.5\n")
    assert np.array_equal(read_waypoint_file(tmp_path / "w.csv").states, wp.states)
    res = cli("simulate", "paper-ehdav", "--scenario", "position-step", "--waypoints", tmp_path / "w.csv", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert data["duration"] == 1.0 and data["reference"]["x"] == 0.05        # the last waypoint's time and place
    for text, message in [("time_s,x_m,roll_rad\n0,0,0\n", "unknown column 'roll_rad'"),
                          ("time_s\n0\n", "no reference column"),
                          ("time_s,x_m\n0,0\n0,1\n", "line 3: time_s 0 s does not come after")]:
        (tmp_path / "bad.csv").write_text(text)
        res = cli("simulate", "paper-ehdav", "--scenario", "position-step", "--waypoints", tmp_path / "bad.csv")
        assert res.returncode == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1
    with pytest.raises(ParameterError, match="not both"):
        simulate(vehicle, scenario="position-step", waypoints=wp, reference=np.zeros(12))
    with pytest.raises(ParameterError, match="method 'rk4'"):
        simulate(vehicle, scenario="position-step", waypoints=wp, method="adaptive")
    with pytest.raises(ParameterError, match="sets only x, y, z"):
        Waypoints.from_table([0.0], [{"roll": 0.1}])
    with pytest.raises(ParameterError, match="not a whole number of steps"):
        simulate(vehicle, scenario="position-step", waypoints=Waypoints.from_table([0, 0.0005, 1], [{}] * 3),
                 dt=1e-3, duration=1.0)
