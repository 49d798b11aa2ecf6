"""System identification (issue 30): coverage of the intervals, identifiability, bad logs, input design, bench."""

from __future__ import annotations

import contextlib
import io
import math

import numpy as np
import pytest

from ionocraft.errors import ParameterError
from ionocraft.identify.design import _thrust, design_input, write_thrust_file
from ionocraft.identify.fit import identify
from ionocraft.identify.log import log_from_arrays, outputs_of, read_log
from ionocraft.identify.many import identify_many
from ionocraft.identify.plant import estimands, replay
from ionocraft.model.states import STATE_NAMES
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation.thrust_input import read_thrust_file

NOISE = np.array([1e-4, 1e-3] * 3 + [1e-3, 1e-2] * 3)


def _cli(*argv):
    from ionocraft.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def tilted():
    return load_vehicle("berkeley-2018", {"alpha": 0.2})


def _schedule(vehicle, duration, cycles=(2.0, 3.0, 2.5), amp=0.05):
    t = np.arange(int(round(duration / 1e-3)) + 1) * 1e-3
    u, _ = _thrust(vehicle, t, np.array(cycles), np.full(3, amp), np.array([0.3, 1.1, 2.0]))
    return t, u


def test_coverage_of_the_2_sigma_intervals_over_200_seeded_repetitions(tilted):
    """Every estimated parameter within its 2-sigma interval in about 95 % of 200 noisy logs (batched fits)."""
    names = ["inertia_roll", "inertia_pitch", "inertia_yaw", "gain_1"]
    truth = np.array([6.0e-10, 5.2e-10, 1.2e-9, 1.03])
    t, u = _schedule(tilted, 0.3)
    est = estimands(tilted, names)
    clean, ok = replay(tilted, est, truth[None], np.zeros(12), log_from_arrays(t, np.zeros((t.size, 1)), ["x"], u))
    assert ok.all()
    measured = ["pitch", "pitch_dot", "roll", "roll_dot", "yaw", "yaw_dot", "z_dot"]
    y0 = outputs_of(clean[0], measured)
    sig = NOISE[[STATE_NAMES.index(n) for n in measured]]
    rng = np.random.default_rng(2024)
    logs = [log_from_arrays(t, y0 + sig * rng.standard_normal(y0.shape), measured, u, source=f"rep {i}")
            for i in range(200)]
    fit = identify_many(tilted, logs, names, initial_state=np.zeros(12), iterations=4)
    assert fit["kernel_calls"] == 5 and fit["vehicles"] == 1000          # 200 x (1 + 4) vehicles per call
    inside = np.abs(fit["estimate"] - truth) <= 2 * fit["std_error"]
    coverage = inside.mean(axis=0)
    print("coverage of the 2-sigma intervals over 200 repetitions:", dict(zip(names, coverage.round(3))))
    assert np.all((coverage > 0.91) & (coverage < 0.99)), coverage
    assert np.all(np.abs(fit["rms"] - 1) < 0.1)


def test_a_hover_only_log_cannot_separate_mass_from_thrust_gain(tmp_path):
    v = load_vehicle("berkeley-2018")
    t = np.arange(101) * 1e-3
    u = np.full((t.size, 4), v.weight / 4 * 1.01)
    est = estimands(v, ["mass", "gain"])
    clean, _ = replay(v, est, np.array([[v.mass, 1.0]]), np.zeros(12), log_from_arrays(t, t[:, None], ["x"], u))
    y = outputs_of(clean[0], ["z", "z_dot"]) + np.array([1e-6, 1e-5]) * np.random.default_rng(1).standard_normal(
        (t.size, 2))
    result = identify(v, log_from_arrays(t, y, ["z", "z_dot"], u, source="hover"), ["mass", "gain"], bootstrap=0,
                      max_iterations=4)
    assert not any(result.identifiable)
    assert result.warnings == [w for w in result.warnings if "\n" not in w] and len(result.warnings) == 1
    assert "cannot separate mass and gain: it gives only gain/mass" in result.warnings[0]
    assert result.to_dict()["parameters"]["mass"]["estimate"] is None
    path = tmp_path / "hover.csv"
    with open(path, "w") as fh:
        fh.write("time_s,z_m,z_dot_m_per_s,thrust_1_N,thrust_2_N,thrust_3_N,thrust_4_N\n")
        np.savetxt(fh, np.column_stack([t, y, u]), delimiter=",", fmt="%.12g")
    code, out, err = _cli("identify", "berkeley-2018", str(path), "--estimate", "mass,gain", "--out",
                          str(tmp_path / "v.toml"), "--bootstrap", "0", "--iterations", "4")
    assert code == 1 and "not identified" in out and "gives only gain/mass" in out
    assert not (tmp_path / "v.toml").exists()


def _write(path, header, rows):
    with open(path, "w") as fh:
        fh.write(",".join(header) + "\n")
        for r in rows:
            fh.write(",".join(str(x) for x in r) + "\n")


THRUST = ["thrust_1_N", "thrust_2_N", "thrust_3_N", "thrust_4_N"]
BAD_LOGS = {
    "missing time_s": (["t", "pitch_rad", *THRUST], [[0, 0, 1, 1, 1, 1], [1e-3, 0, 1, 1, 1, 1]], "no 'time_s'"),
    "non-increasing time": (["time_s", "pitch_rad", *THRUST], [[0, 0, 1, 1, 1, 1], [0, 0, 1, 1, 1, 1]],
                            "does not come after"),
    "NaN row": (["time_s", "pitch_rad", *THRUST], [[0, 0, 1, 1, 1, 1], [1e-3, "nan", 1, 1, 1, 1]], "non-finite"),
    "unknown unit": (["time_s", "pitch_grad", *THRUST], [[0, 0, 1, 1, 1, 1], [1e-3, 0, 1, 1, 1, 1]],
                     "unit 'grad' of a angle cannot be known"),
    "fewer samples than parameters": (["time_s", "pitch_rad", *THRUST], [[0, 0, 1, 1, 1, 1], [1e-3, 0, 1, 1, 1, 1]],
                                      "2 samples for 3 parameters"),
}


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_bad_logs_get_one_line_and_exit_2_and_nothing_written(tmp_path, case):
    header, rows, said = BAD_LOGS[case]
    _write(tmp_path / "log.csv", header, rows)
    code, out, err = _cli("identify", "berkeley-2018", str(tmp_path / "log.csv"), "--estimate",
                          "inertia_roll,inertia_pitch,mass", "--out", str(tmp_path / "v.toml"))
    assert code == 2 and out == "" and err.count("\n") == 1 and said in err, err
    assert not (tmp_path / "v.toml").exists()


def test_a_parameter_the_vehicle_does_not_have(tmp_path):
    _write(tmp_path / "log.csv", ["time_s", "pitch_rad", *THRUST], [[i * 1e-3, 0, 1, 1, 1, 1] for i in range(9)])
    code, out, err = _cli("identify", "berkeley-2018", str(tmp_path / "log.csv"), "--estimate", "alpah")
    assert code == 2 and err.count("\n") == 1 and "no parameter 'alpah'" in err and "alpha" in err


def test_mapping_file_reads_degrees_and_gyro_rates(tmp_path):
    (tmp_path / "map.toml").write_text('[columns.gyro_x]\noutput = "roll_rate_body"\nunit = "deg/s"\n'
                                       '[columns.att]\noutput = "pitch"\nunit = "deg"\n'
                                       '[columns.m1]\noutput = "thrust_1"\nunit = "mN"\n')
    _write(tmp_path / "log.csv", ["time_s", "gyro_x", "att", "m1", "thrust_2_N", "thrust_3_N", "thrust_4_N"],
           [[0, 180, 90, 1, 1, 1, 1], [1e-3, 0, 0, 2, 1, 1, 1]])
    log = read_log(tmp_path / "log.csv", 4, mapping=tmp_path / "map.toml")
    assert log.names == ("pitch", "roll_rate_body")
    assert np.allclose(log.outputs[0], [math.pi / 2, math.pi]) and np.allclose(log.thrust[:, 0], [1e-3, 2e-3])
    state = np.zeros(12)
    state[9] = 0.5
    assert np.isclose(outputs_of(state, ["roll_rate_body"])[0], 0.5)


def test_identify_with_multiple_shooting_recovers_the_truth(tilted):
    names = ["inertia_roll", "inertia_pitch"]
    truth = np.array([6.0e-10, 5.1e-10])
    t, u = _schedule(tilted, 0.4)
    est = estimands(tilted, names)
    clean, _ = replay(tilted, est, truth[None], np.zeros(12), log_from_arrays(t, t[:, None], ["x"], u))
    measured = ["pitch", "pitch_dot", "roll", "roll_dot"]
    y = outputs_of(clean[0], measured) + NOISE[[6, 7, 8, 9]] * np.random.default_rng(3).standard_normal(
        (t.size, 4))
    result = identify(tilted, log_from_arrays(t, y, measured, u), names, segments=2, bootstrap=100)
    assert result.segments == 2 and result.polished and all(result.identifiable)
    assert np.all(np.abs(result.estimate - truth) < 4 * result.std_error)
    assert np.all((result.interval[:, 0] < result.estimate) & (result.estimate < result.interval[:, 1]))


def test_designed_input_is_a_thrust_file_within_the_limits(tmp_path, tilted):
    design = design_input(tilted, ["inertia_roll", "inertia_yaw"], 0.2, attitude_bound=0.05, max_evaluations=6)
    path = tmp_path / "u.csv"
    write_thrust_file(design, path)
    inp = read_thrust_file(path, 4)
    lim = tilted.thrust_limits
    assert inp.values.shape == (201, 4) and np.all(inp.values >= lim[:, 0]) and np.all(inp.values <= lim[:, 1])
    assert design.max_attitude <= 0.05 * 1.01 and np.isfinite(design.log_det)
    with pytest.raises(ParameterError, match="attitude-bound"):
        design_input(tilted, ["inertia_roll"], 0.2, attitude_bound=2.0)


def test_thrust_stand_fit_joins_fit_iv():
    from tests.conftest import EXAMPLES

    code, out, err = _cli("identify", "berkeley-2018", "--bench", str(EXAMPLES / "iv_example.csv"))
    assert code == 0 and "k = beta d / mu = 1.50476 +- 0.0048 N/A" in out and "beta = k mu / d = 0.6019" in out
    assert "V0 = 1640.24 +- 1.22 V" in out


@pytest.mark.parametrize("supply", ["voltage", "current"])
def test_a_log_of_supply_commands_is_read_as_the_thrust_they_give(tmp_path, supply):
    """voltage_k_kV / current_k_uA columns instead of thrust: the vehicle's Townsend law (k C V (V - V0)) or k I
    gives the thrust; the same log as with the thrust columns, to rounding."""
    from pathlib import Path

    from ionocraft.model.thruster import corona_voltage, electrics_arrays

    vehicle = load_vehicle("berkeley-2018")
    e = electrics_arrays(vehicle, require=True)
    src = Path(__file__).resolve().parents[1] / "examples" / "identify" / "flight.csv"
    lines = [line for line in src.read_text().splitlines() if not line.startswith("#")]
    header = lines[0].split(",")
    cols = [j for j, h in enumerate(header) if h.startswith("thrust_")]
    rows = [line.split(",") for line in lines[1:]]
    for i, j in enumerate(cols):
        k = float(e.thrust_per_current[i])
        header[j] = f"{supply}_{i + 1}_{'kV' if supply == 'voltage' else 'uA'}"
        for r in rows:
            f = float(r[j])
            value = (corona_voltage(f, float(e.townsend_C[i]), float(e.onset_voltage[i]), k) / 1e3
                     if supply == "voltage" else f / k * 1e6)
            r[j] = repr(float(value))
    log = tmp_path / "supply.csv"
    log.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")
    thrust = read_log(src, 4).thrust
    read = read_log(log, 4, electrics=e)
    np.testing.assert_allclose(read.thrust, thrust, rtol=1e-12, atol=1e-18)
    with pytest.raises(ParameterError, match="no \\[electrical\\] data"):
        read_log(log, 4)
    both = tmp_path / "both.csv"
    both.write_text(src.read_text().replace("thrust_4_commanded_N", "thrust_4_commanded_N,voltage_1_V", 1))
    text = both.read_text().splitlines()
    text = [t if t.startswith(("#", "time_s")) else t + ",2000" for t in text]
    both.write_text("\n".join(text) + "\n")
    with pytest.raises(ParameterError, match="command twice"):
        read_log(both, 4, electrics=e)
