"""Townsend fit (ionocraft.analysis.fitting, ``ionocraft fit-iv``): recovery, uncertainties, bad files."""

from __future__ import annotations

import json
import math
import os
import pathlib

import numpy as np
import pytest

from ionocraft.analysis.fitting import IVDataError, fit_townsend, negative_tolerance, read_iv_csv
from ionocraft.cli import main
from ionocraft.errors import ParameterError

ROOT = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "iv_example.csv"

C_TRUE, V0_TRUE, BETA_TRUE, GAP, MU = 5.2e-10, 1640.0, 0.6, 500e-6, 2e-4
VOLTS = np.linspace(1000.0, 2100.0, 25)


def synthetic(seed, sigma_i=5e-6, sigma_f=3e-6, volts=VOLTS):
    rng = np.random.default_rng(seed)
    i_true = C_TRUE * volts * np.maximum(volts - V0_TRUE, 0.0)
    current = i_true + rng.normal(0.0, sigma_i, volts.size)
    thrust = BETA_TRUE * GAP / MU * i_true + rng.normal(0.0, sigma_f, volts.size)
    return current, thrust


def test_noise_free_exact():
    i = C_TRUE * VOLTS * np.maximum(VOLTS - V0_TRUE, 0.0)
    fit = fit_townsend(VOLTS, i, thrust=1.5 * i, gap=GAP)
    assert fit.townsend_C == pytest.approx(C_TRUE, rel=1e-9)
    assert fit.onset_voltage == pytest.approx(V0_TRUE, rel=1e-9)
    assert fit.beta == pytest.approx(BETA_TRUE, rel=1e-12)
    assert fit.residual_rms < 1e-15


@pytest.mark.parametrize("seed", range(12))
def test_recovers_within_three_sigma(seed):
    current, thrust = synthetic(seed)
    fit = fit_townsend(VOLTS, current, thrust=thrust, gap=GAP)
    assert abs(fit.townsend_C - C_TRUE) < 3 * fit.townsend_C_std
    assert abs(fit.onset_voltage - V0_TRUE) < 3 * fit.onset_voltage_std
    assert abs(fit.beta - BETA_TRUE) < 3 * fit.beta_std
    assert 0.5 * 5e-6 < fit.residual_rms < 1.5 * 5e-6
    assert fit.n_above_onset == np.count_nonzero(VOLTS > fit.onset_voltage)


@pytest.mark.slow
def test_reported_uncertainty_is_calibrated():
    """Over 200 seeds the 1-sigma and 2-sigma intervals cover about 68 % and 95 %."""
    z = []
    for seed in range(200):
        current, thrust = synthetic(1000 + seed)
        fit = fit_townsend(VOLTS, current, thrust=thrust, gap=GAP)
        z.append([(fit.townsend_C - C_TRUE) / fit.townsend_C_std,
                  (fit.onset_voltage - V0_TRUE) / fit.onset_voltage_std,
                  (fit.beta - BETA_TRUE) / fit.beta_std])
    z = np.abs(np.array(z))
    within1 = np.mean(z < 1, axis=0)
    within2 = np.mean(z < 2, axis=0)
    assert np.all((within1 > 0.58) & (within1 < 0.78)), within1
    assert np.all((within2 > 0.90) & (within2 < 0.99)), within2


@pytest.mark.slow
def test_covariance_matches_monte_carlo_spread():
    # an independent route to the uncertainty: the scatter of the estimates over noise draws
    estimates, stds = [], []
    for seed in range(150):
        current, _ = synthetic(5000 + seed)
        fit = fit_townsend(VOLTS, current)
        estimates.append([fit.townsend_C, fit.onset_voltage])
        stds.append([fit.townsend_C_std, fit.onset_voltage_std])
    spread = np.std(np.array(estimates), axis=0, ddof=1)
    reported = np.mean(np.array(stds), axis=0)
    np.testing.assert_allclose(spread, reported, rtol=0.2)


def test_only_points_above_onset_and_thrust_without_gap():
    volts = np.linspace(1800.0, 2500.0, 8)
    current, thrust = synthetic(3, volts=volts)
    fit = fit_townsend(volts, current, thrust=thrust)
    assert fit.n_above_onset == 8
    assert abs(fit.onset_voltage - V0_TRUE) < 3 * fit.onset_voltage_std
    assert fit.beta is None and fit.thrust_per_current == pytest.approx(1.5, rel=0.02)
    assert "give --gap" in fit.text()


@pytest.mark.parametrize("volts, current, pattern", [
    ([1000, 2000, 3000], [0, 1e-4, 2e-4], "at least 4"),
    ([1000, 2000, 3000, 4000], [0, 0, 0, 0], "no positive current"),
    ([1000, 1000, 2000, 2000], [0, 0, 1e-4, 1e-4], "distinct positive voltages"),
    ([1000, 2000, 3000, -1], [0, 1e-4, 2e-4, 0], "negative"),
    ([1000, 2000, 3000, 4000], [4e-4, 3e-4, 2e-4, 1e-4], "does not grow"),
    ([1000, 2000, 3000, np.nan], [0, 1e-4, 2e-4, 3e-4], "finite"),
])
def test_fit_rejects_bad_arrays(volts, current, pattern):
    with pytest.raises(IVDataError, match=pattern):
        fit_townsend(np.array(volts, dtype=float), np.array(current, dtype=float))


def test_example_file_recovers_its_generating_values():
    # examples/iv_example.csv is synthetic: C = 5.2e-10 A/V^2, V0 = 1640 V, beta = 0.6, gap 500 um,
    # noise 2 uA and 3 uN (numpy default_rng(2018)); see docs/thrusters.md
    data = read_iv_csv(EXAMPLE)
    fit = fit_townsend(data.voltage, data.current, thrust=data.thrust, gap=GAP)
    assert abs(fit.townsend_C - C_TRUE) < 3 * fit.townsend_C_std
    assert abs(fit.onset_voltage - V0_TRUE) < 3 * fit.onset_voltage_std
    assert abs(fit.beta - BETA_TRUE) < 3 * fit.beta_std


def test_reader_flexibility(tmp_path):
    path = tmp_path / "iv.csv"
    path.write_text("# bench run 3\nTime;Voltage (V);Current [A];note\n"
                    "0;1000;0;a\n1;1800;8.3e-5;b\n\n# pause\n2;2000;1.93e-4;c\n3;2200;3.2e-4;d\n")
    data = read_iv_csv(path)
    assert data.voltage.tolist() == [1000, 1800, 2000, 2200] and data.thrust is None
    assert data.current[2] == 1.93e-4


# --------------------------------------------------------------------------- command line

def run(capsys, *args):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_json_keys(capsys):
    code, out, _ = run(capsys, "fit-iv", EXAMPLE, "--json", "--gap", "500e-6")
    assert code == 0
    data = json.loads(out)
    for key in ("townsend_C", "onset_voltage", "townsend_C_std", "onset_voltage_std", "residual_rms",
                "beta", "beta_std", "thrust_per_current"):
        assert isinstance(data[key], float), key
    assert data["townsend_C"] == pytest.approx(C_TRUE, rel=0.02)


def test_cli_text_and_plot(capsys, tmp_path):
    png = tmp_path / "fit.png"
    code, out, _ = run(capsys, "fit-iv", EXAMPLE, "--plot", png)
    assert code == 0 and "V0 =" in out and "beta needs the electrode gap" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(os.listdir(tmp_path)) == ["fit.png"]          # no temporary file left behind


def write(tmp_path, text, name="iv.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD_ROWS = "1000,0\n1800,8.3e-5\n2000,1.9e-4\n2200,3.2e-4\n"


@pytest.mark.parametrize("text, pattern", [
    ("volts,current\n" + GOOD_ROWS, "missing column voltage"),
    ("voltage,amps\n" + GOOD_ROWS, "missing column current"),
    ("a,b\n" + GOOD_ROWS, "missing columns voltage and current"),
    ("voltage,current\n1000,0\n1800,abc\n2000,1.9e-4\n2200,3.2e-4\n", "line 3: current 'abc' is not a number"),
    ("voltage,current\n1000,0\n1800,nan\n2000,1.9e-4\n2200,3.2e-4\n", "not a finite number"),
    ("voltage,current\n1000,0\n-1800,8e-5\n2000,1.9e-4\n2200,3.2e-4\n", "line 3: voltage -1800 V is negative"),
    ("voltage,current\n1000,0\n1800,8e-5\n2000,1.9e-4\n", "only 3 data rows"),
    ("voltage,current\n1000,0\n1800\n2000,1.9e-4\n2200,3.2e-4\n", "line 3: 1 cell"),
    ("voltage,current\n1000,0\n1800,\n2000,1.9e-4\n2200,3.2e-4\n", "empty current cell"),
    ("voltage (kV),current\n" + GOOD_ROWS, "must be in V"),
    ("voltage,current,voltage\n" + GOOD_ROWS, "appears twice"),
    ("voltage,current,thrust\n1000,0,0\n1800,8e-5,x\n2000,1.9e-4,3e-4\n2200,3.2e-4,5e-4\n", "thrust 'x'"),
    ("", "is empty"),
    ("voltage,current\n1000,0\n2000,0\n3000,0\n4000,0\n", "no positive current"),
])
def test_cli_bad_csv_one_line(capsys, tmp_path, text, pattern):
    code, out, err = run(capsys, "fit-iv", write(tmp_path, text))
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert pattern in lines[0], lines[0]


def test_cli_bad_inputs_one_line(capsys, tmp_path):
    good = write(tmp_path, "voltage,current\n" + GOOD_ROWS)
    cases = [
        (["fit-iv", tmp_path / "missing.csv"], "missing.csv"),
        (["fit-iv", good, "--gap", "-1"], "--gap must be > 0"),
        (["fit-iv", good, "--plot", tmp_path / "fit.xyz"], "unsupported file type '.xyz'"),
        (["fit-iv", good, "--plot", good / "fit.png"], "is a file, so the folder cannot be created"),
        # the plot path is checked before the data are read
        (["fit-iv", tmp_path / "missing.csv", "--plot", tmp_path / "fit.xyz"], "--plot"),
    ]
    for args, pattern in cases:
        code, out, err = run(capsys, *args)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and pattern in lines[0], (args, err)
    assert sorted(os.listdir(tmp_path)) == ["iv.csv"]
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00voltage")
    code, _, err = run(capsys, "fit-iv", tmp_path / "bin.csv")
    assert code == 2 and "not UTF-8" in err


def test_cli_subprocess_one_line(cli, tmp_path):
    res = cli("fit-iv", write(tmp_path, "voltage\n1\n2\n3\n4\n"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.count("\n") == 1 and "missing column current" in res.stderr


def test_cli_plot_creates_missing_folder_and_embeds_provenance(capsys, tmp_path):
    from PIL import Image

    png = tmp_path / "new" / "folder" / "fit.png"
    code, out, _ = run(capsys, "fit-iv", EXAMPLE, "--gap", "500e-6", "--plot", png)
    assert code == 0 and f"figure: {png}" in out
    record = json.loads(Image.open(png).info["ionocraft_provenance"])
    assert record["kind"] == "fit-iv" and record["settings"]["noise"] == "auto"
    assert record["inputs"]["data"]["path"] == str(EXAMPLE)
    svg = tmp_path / "fit.svg"
    assert run(capsys, "fit-iv", EXAMPLE, "--plot", svg)[0] == 0
    assert "fit-iv" in svg.read_text() and "ionocraft_provenance" not in os.listdir(tmp_path)


def test_json_provenance_says_what_produced_it(capsys):
    import hashlib

    code, out, _ = run(capsys, "fit-iv", EXAMPLE, "--json", "--gap", "500e-6", "--noise", "absolute")
    assert code == 0
    record = json.loads(out)["provenance"]
    assert record["produced_by"] == "ionocraft" and record["kind"] == "fit-iv"
    assert record["settings"] == {"gap": 500e-6, "mobility": 2e-4, "noise": "absolute"}
    assert record["inputs"]["data"]["sha256"] == hashlib.sha256(EXAMPLE.read_bytes()).hexdigest()
    assert "fit-iv" in record["command"] and "--noise absolute" in record["command"]
    fit = fit_townsend(VOLTS, synthetic(0)[0])                  # from Python: the call, no input file
    assert fit.provenance["call"] == "ionocraft.analysis.fitting.fit_townsend" and "inputs" not in fit.provenance
    assert fit.to_dict()["provenance"]["settings"]["noise"] == "auto"


# --------------------------------------------------------------------------- questioning the input

def example_with(tmp_path, row, column, text, name="edited.csv"):
    """examples/iv_example.csv with the cell of data row `row` (1 = first after the header) replaced."""
    lines = EXAMPLE.read_text().splitlines()
    cells = lines[row].split(",")
    cells[column] = text
    lines[row] = ",".join(cells)
    return write(tmp_path, "\n".join(lines) + "\n", name)


def test_negative_thrust_outlier_refused(capsys, tmp_path):
    # the audit's case: one thrust of -0.3 N (was fitted as k = -114 +- 66 N/A)
    path = example_with(tmp_path, 20, 2, "-0.3")
    code, out, err = run(capsys, "fit-iv", path, "--gap", "500e-6")
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1, err
    assert f"{path} line 21: thrust -0.3 N is negative" in lines[0]
    assert "thrust is >= 0 N" in lines[0] and "accepted only as noise around zero, down to -" in lines[0]
    # a negative current likewise, and from Python with the point and its voltage
    code, _, err = run(capsys, "fit-iv", example_with(tmp_path, 18, 1, "-2e-4"))
    assert code == 2 and "line 19: current -0.0002 A is negative" in err
    current, thrust = synthetic(1)
    thrust[20] = -thrust[20]
    with pytest.raises(IVDataError, match=r"point 21 \(voltage 1916.67 V\): thrust -0.000\d+ N is negative"):
        fit_townsend(VOLTS, current, thrust=thrust)


def test_negative_readings_within_noise_accepted():
    # the example has noise around zero below onset: thrusts down to -3.7 uN, currents down to -2.9 uA
    data = read_iv_csv(EXAMPLE)
    assert data.thrust.min() < -3e-6 and data.current.min() < -2.5e-6
    for values, sigma in ((data.current, 2e-6), (data.thrust, 3e-6)):
        tolerance, noise = negative_tolerance(data.voltage, values)
        assert 0.5 * sigma < noise < 2.5 * sigma              # the scatter estimates the generating noise
        assert tolerance == pytest.approx(8 * noise)
    # and a value just beyond the tolerance is refused, one just inside accepted
    tolerance, _ = negative_tolerance(VOLTS, synthetic(2)[0])
    for factor, refused in ((0.9, False), (1.1, True)):
        current, _ = synthetic(2)
        current[3] = -factor * tolerance
        if refused:
            with pytest.raises(IVDataError, match="point 4 .* is negative"):
                fit_townsend(VOLTS, current)
        else:
            fit_townsend(VOLTS, current)


@pytest.mark.parametrize("row, pattern", [
    ("1800,8.3e-5,7", "line 3: 3 cells, but the header (line 1) has 2 columns; every row needs exactly 2 cells"),
    ("1800", "line 3: 1 cell, but the header (line 1) has 2 columns"),
    ("1800,8.3e-5,", "line 3: 3 cells"),
])
def test_ragged_rows_refused(capsys, tmp_path, row, pattern):
    path = write(tmp_path, f"voltage,current\n1000,0\n{row}\n2000,1.9e-4\n2200,3.2e-4\n")
    code, out, err = run(capsys, "fit-iv", path)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert f"{path} {pattern}" in err, err


def test_ragged_row_with_extra_column_in_the_header_is_fine(tmp_path):
    path = write(tmp_path, "voltage,current,note\n1000,0,a\n1800,8.3e-5,\n2000,1.9e-4,b\n2200,3.2e-4,c\n")
    assert read_iv_csv(path).voltage.size == 4


# --------------------------------------------------------------------------- goodness of fit

EXAMPLE_VOLTS = np.linspace(1000.0, 2100.0, 23)          # the voltages of examples/iv_example.csv


def law_data(law, seed, noise="absolute", volts=EXAMPLE_VOLTS, sigma=2e-6, relative=0.01):
    """Currents of a law with a peak of about 0.5 mA, with absolute (A) or relative noise."""
    rng = np.random.default_rng(seed)
    over = np.maximum(volts - V0_TRUE, 0.0)
    true = {"townsend": C_TRUE * volts * over, "linear": 5e-4 * over / 460.0,
            "square": 5e-4 * (over / 460.0) ** 2, "saturating": 5e-4 * np.sqrt(over / 460.0)}[law]
    if noise == "absolute":
        return true + rng.normal(0.0, sigma, volts.size)
    return true * (1.0 + relative * rng.normal(size=volts.size))


@pytest.mark.parametrize("noise", ["absolute", "relative"])
def test_townsend_data_judged_good(noise):
    verdicts = [fit_townsend(EXAMPLE_VOLTS, law_data("townsend", seed, noise)).fit_quality for seed in range(40)]
    # four checks at p < 0.01 each: a few percent of good data sets are called poor by chance
    assert verdicts.count("good") >= 36, [v for v in verdicts if v != "good"]
    fit = fit_townsend(EXAMPLE_VOLTS, law_data("townsend", 7, noise))
    assert fit.good and fit.fit_quality == "good" and fit.lack_of_fit_p > 0.05 and fit.outlier_p > 0.05


@pytest.mark.parametrize("law", ["linear", "square", "saturating"])
@pytest.mark.parametrize("noise", ["absolute", "relative"])
def test_wrong_law_judged_poor(law, noise):
    for seed in range(10):
        fit = fit_townsend(EXAMPLE_VOLTS, law_data(law, seed, noise))
        assert fit.fit_quality.startswith("poor: "), (law, noise, seed)
        assert "lack-of-fit F-test" in fit.fit_quality and fit.lack_of_fit_p < 0.01


def test_linear_data_reason_in_words(capsys, tmp_path):
    current = law_data("linear", 3)
    path = write(tmp_path, "voltage,current\n" + "".join(f"{v:g},{i:.5e}\n" for v, i in zip(EXAMPLE_VOLTS, current)))
    code, out, err = run(capsys, "fit-iv", path)
    assert code == 1 and err == ""                            # computed and printed, but the answer is negative
    assert "C  =" in out and "fit quality: poor: the points above onset do not follow I = C V (V - V0)" in out
    code, out, _ = run(capsys, "fit-iv", path, "--json")
    data = json.loads(out)
    assert code == 1 and data["fit_quality"].startswith("poor: ") and data["lack_of_fit_p"] < 1e-6
    assert data["lack_of_fit_dof"] == [2, data["n_above_onset"] - 4]


def test_offset_below_onset_judged_poor():
    for seed in range(10):
        fit = fit_townsend(EXAMPLE_VOLTS, law_data("townsend", seed) + 1e-5)    # a 10 uA ammeter offset
        assert "the current below onset averages" in fit.fit_quality and fit.offset_p < 0.01, seed
        assert fit.offset == pytest.approx(1e-5, rel=0.2)
        assert "current below onset" in fit.text()


@pytest.mark.parametrize("noise", ["absolute", "relative"])
@pytest.mark.parametrize("voltage", [1300.0, 1900.0])
def test_single_outlier_judged_poor(noise, voltage):
    current = law_data("townsend", 5, noise)
    current[EXAMPLE_VOLTS == voltage] += 1e-4          # 50 sigma of absolute noise, 40 % at 1.9 kV
    fit = fit_townsend(EXAMPLE_VOLTS, current)
    assert f"the point at {voltage:g} V is" in fit.fit_quality, fit.fit_quality
    assert fit.max_residual_voltage == voltage and fit.outlier_p < 0.01


def test_noise_free_fit_is_good_and_tiny_fit_untested():
    i = C_TRUE * VOLTS * np.maximum(VOLTS - V0_TRUE, 0.0)
    assert fit_townsend(VOLTS, i).fit_quality == "good"
    fit = fit_townsend([1000, 1800, 2000, 2200], [0, 8.3e-5, 1.93e-4, 3.2e-4])
    assert fit.lack_of_fit_p is None and "lack of fit not tested" in fit.text()


# --------------------------------------------------------------------------- the noise model

def coverage(noise_kind, fit_noise="auto", sets=300):
    """Fraction of data sets whose 2-sigma intervals of C and V0 hold the truth, and of good verdicts."""
    within, good = [], 0
    for seed in range(sets):
        current = law_data("townsend", 20_000 + seed, noise_kind)
        fit = fit_townsend(EXAMPLE_VOLTS, current, noise=fit_noise)
        within.append([abs(fit.townsend_C - C_TRUE) < 2 * fit.townsend_C_std,
                       abs(fit.onset_voltage - V0_TRUE) < 2 * fit.onset_voltage_std])
        good += fit.good
    return np.mean(within, axis=0), good / sets


@pytest.mark.slow
@pytest.mark.parametrize("noise_kind", ["absolute", "relative"])
def test_two_sigma_coverage_under_absolute_and_relative_noise(noise_kind):
    """300 data sets like examples/iv_example.csv: 2 uA absolute noise, or 1 % relative noise."""
    within, good = coverage(noise_kind)
    assert np.all((within > 0.90) & (within < 0.99)), within
    assert good > 0.94


def test_equal_variance_fit_undercovers_relative_noise():
    # the former method (now --noise absolute) on relative noise: the test above would fail
    within, _ = coverage("relative", fit_noise="absolute", sets=150)
    assert within[0] < 0.85, within


@pytest.mark.parametrize("noise_kind, absolute, relative", [("absolute", 2e-6, 0.0), ("relative", 0.0, 0.01)])
def test_noise_model_is_estimated(noise_kind, absolute, relative):
    volts = np.linspace(1000.0, 2100.0, 221)
    fit = fit_townsend(volts, law_data("townsend", 11, noise_kind, volts=volts))
    assert fit.noise_absolute == pytest.approx(absolute, abs=0.2e-6)
    assert fit.noise_relative == pytest.approx(relative, abs=0.0015)
    assert fit.noise_model == "auto" and "noise model (auto)" in fit.text()


def test_noise_option_absolute_is_ordinary_least_squares():
    current, _ = synthetic(9)
    fit = fit_townsend(VOLTS, current, noise="absolute")
    assert fit.noise_relative == 0.0
    assert fit.uncertainty_dof == pytest.approx((VOLTS.size - 2, VOLTS.size - 2))
    resid = current - fit.predict_current(VOLTS)
    assert fit.noise_absolute == pytest.approx(math.sqrt(resid @ resid / (VOLTS.size - 2)), rel=1e-6)
    with pytest.raises(ParameterError, match="noise model 'gaussian' is not one of auto, absolute, relative"):
        fit_townsend(VOLTS, current, noise="gaussian")


def test_cli_noise_option(capsys):
    code, out, _ = run(capsys, "fit-iv", EXAMPLE, "--noise", "absolute")
    assert code == 0 and "noise model (absolute)" in out and "sigma_rel fixed at 0" in out
    # the example's points below onset scatter by 2 uA: pure relative noise cannot explain them
    code, out, _ = run(capsys, "fit-iv", EXAMPLE, "--noise", "relative")
    assert code == 1 and "fit quality: poor: the current below onset averages" in out
    with pytest.raises(SystemExit) as exit_info:
        main(["fit-iv", str(EXAMPLE), "--noise", "gaussian"])
    assert exit_info.value.code == 2 and "invalid choice: 'gaussian'" in capsys.readouterr().err


def test_example_documented_numbers(capsys):
    # docs/thrusters.md quotes these (ionocraft fit-iv examples/iv_example.csv --gap 500e-6)
    code, out, _ = run(capsys, "fit-iv", EXAMPLE, "--gap", "500e-6")
    assert code == 0 and "fit quality: good" in out
    assert "C  = 5.1846e-10 +- 2.36e-12 A/V^2" in out and "V0 = 1640.24 +- 1.22 V" in out
    assert "beta = k mu / d = 0.60189 +- 0.0018" in out
    assert "sigma_abs = 1.72e-06 A, sigma_rel = 0.00118" in out
