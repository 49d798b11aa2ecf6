"""``ionocraft sweep`` on the command line, and the sweep figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ionocraft.sweep import SweepSpec, read_results, run_sweep
from ionocraft.sweep.figures import plot_map, plot_spread, plot_sweep


@pytest.mark.parametrize("args, pattern", [
    (["--grid", "beta=0:1:3"], "unknown parameter 'beta'"),
    (["--grid", "alpha=0:1:0"], "COUNT must be >= 1"),
    (["--grid", "alpha=0:1"], "three fields"),
    (["--sample", "mass=gauss(1, 2)", "--samples", "3"], "unknown distribution 'gauss'"),
    (["--sample", "mass=uniform(1, 2)"], "needs --samples N"),
    (["--grid", "alpha=0:1:3", "--metrics", "hover_feasible,wobble"], "unknown metric 'wobble'"),
    (["--grid", "alpha=0:1:3", "--set", "alpha=0.2"], "given by --set and swept"),
    (["--grid", "alpha=0:1:3", "--plot", "f.xyz"], "unsupported file type '.xyz'"),
    ([], "nothing to sweep"),
    (["--grid", "alpha=0:1:3", "--resume", "--overwrite"], "exclude each other"),
    (["--grid", "alpha=0:1:3", "--samples", "x"], "invalid int value"),
])
def test_bad_specs_one_line(cli, tmp_path, args, pattern):
    res = cli("sweep", "paper-ehdav", "--out", tmp_path / "o.csv", *args)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert pattern in lines[0]
    assert not (tmp_path / "o.csv").exists()


def test_bad_output_one_line(cli, tmp_path):
    res = cli("sweep", "paper-ehdav", "--grid", "alpha=0:1:3", "--out", tmp_path / "o.xlsx")
    assert res.returncode == 2 and "unsupported extension '.xlsx'; use .csv or .parquet" in res.stderr
    res = cli("sweep", "paper-ehdav", "--grid", "alpha=0:1:3")
    assert res.returncode == 2 and "--out FILE is required" in res.stderr


def test_sweep_csv_map_resume_and_json(cli, tmp_path):
    out, fig = tmp_path / "map.csv", tmp_path / "map.png"
    args = ["sweep", "paper-ehdav", "--grid", "alpha=-0.5:0.5:11", "--grid", "max_thrust=0.1e-3:0.4e-3:4",
            "--metrics", "hover_power_factor", "--out", out, "--plot", fig, "--workers", "1"]
    res = cli(*args)
    assert res.returncode == 0, res.stderr
    assert "44 designs" in res.stdout and "figure:" in res.stdout
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    first, header = out.read_text().splitlines()[:2]
    header = header.split(",")
    prov = json.loads(first.removeprefix("# ionocraft provenance: "))
    assert prov["kind"] == "sweep" and prov["vehicle"]["name"] == "paper-ehdav"
    assert prov["command"].startswith("ionocraft sweep paper-ehdav --grid alpha=-0.5:0.5:11")
    # --plot with two grid axes adds the boundary metrics
    assert header == ["design_id", "alpha", "max_thrust", "hover_power_factor", "hover_feasible", "hover_margin",
                      "controllability_rank", "status"]
    data = read_results(out)
    at_zero = (data["alpha"] == 0) & (data["hover_feasible"] == 1)
    assert np.all(data["controllability_rank"][at_zero] == 10) and at_zero.any()
    res = cli(*args)
    assert res.returncode == 2 and "already exists; resume it" in res.stderr
    res = cli(*args, "--resume", "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["n_computed"] == 0 and summary["n_resumed"] == 44 and summary["complete"]
    assert summary["figure"]["kind"] == "map" and summary["spec"]["n_designs"] == 44


def test_sweep_parquet_monte_carlo_spread(cli, tmp_path):
    out, fig = tmp_path / "mc.parquet", tmp_path / "mc.svg"
    res = cli("sweep", "paper-ehdav", "--grid", "alpha=0.1:0.5:5", "--sample", "mass=normal(67e-6, 3e-6)",
              "--samples", "20", "--metrics", "hover_power_factor,hover_feasible", "--out", out, "--plot", fig,
              "--json", "--chunk-size", "16", "--workers", "2")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["n_designs"] == 100 and summary["figure"]["kind"] == "spread"
    assert fig.read_text().lstrip().startswith("<?xml")
    data = read_results(out)
    assert data["design_id"].tolist() == list(range(100))
    # hover_power_factor = 1/cos(alpha) for every draw of the mass (eq. 30)
    assert np.allclose(data["hover_power_factor"], 1 / np.cos(data["alpha"]), rtol=1e-12)


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_resume_refuses_a_file_of_another_run(cli, tmp_path, ext):
    out = tmp_path / f"r.{ext}"
    base = ["sweep", "paper-ehdav", "--grid", "alpha=0.1:0.3:3", "--metrics", "hover_margin", "--out", out,
            "--workers", "1"]
    assert cli(*base).returncode == 0
    before = out.read_bytes()
    for extra, pattern in ((["--set", "max_thrust=0.3e-3"], "parameter max_thrust: 0.0005 there, 0.0003 here"),
                           (["--model", "rigid_body"], "model: 'paper' there, 'rigid_body' here")):
        res = cli(*base, *extra, "--resume")
        assert res.returncode == 2, res.stderr
        assert "was written by a different run" in res.stderr and pattern in res.stderr, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
    other = ["sweep", "berkeley-2018", *base[2:], "--resume"]
    res = cli(*other)
    assert res.returncode == 2 and "vehicle file: 'paper-ehdav'" in res.stderr, res.stderr
    assert out.read_bytes() == before                  # nothing was added to the file
    assert cli(*base, "--resume").returncode == 0      # the same run resumes


def test_resume_refuses_a_file_without_provenance(cli, tmp_path):
    out = tmp_path / "old.csv"
    args = ["sweep", "paper-ehdav", "--grid", "alpha=0.1:0.3:3", "--metrics", "hover_margin", "--out", out,
            "--workers", "1"]
    assert cli(*args).returncode == 0
    lines = out.read_text().splitlines()
    out.write_text("\n".join(lines[1:]) + "\n")       # as ionocraft 0.1 wrote it
    res = cli(*args, "--resume")
    assert res.returncode == 2 and "no ionocraft provenance record" in res.stderr, res.stderr


def test_list_metrics(cli):
    res = cli("sweep", "paper-ehdav", "--list-metrics")
    assert res.returncode == 0
    assert "controllability_rank" in res.stdout and "hover_feasible" in res.stdout


def _grid_results():
    spec = SweepSpec.from_strings(grids=["alpha=-0.4:0.4:9", "max_thrust=0.1e-3:0.4e-3:4"],
                                  samples=["mass=normal(67e-6, 2e-6)"], n_samples=5, seed=2)
    return spec, run_sweep("paper-ehdav", spec, ["hover_power_factor", "hover_feasible", "controllability_rank"],
                           workers=1).data()


def test_plot_map_draws_both_boundaries(tmp_path):
    spec, data = _grid_results()
    fig = plot_map(data, "alpha", "max_thrust", "hover_power_factor", tmp_path / "m.png")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["rank < 12 (hatched //)", "hover infeasible (hatched \\\\)"]
    # the heat map shows the median over the 5 draws of each grid cell (1/cos(alpha) for feasible ones)
    assert len(ax.collections) >= 5           # mesh, then hatches and contour of each boundary
    mesh = ax.collections[0]
    values = np.ma.filled(mesh.get_array(), np.nan).reshape(4, 9)
    assert np.allclose(values[-1], 1 / np.cos(np.linspace(-0.4, 0.4, 9)), rtol=1e-12)
    assert np.isnan(values[0]).all()          # 0.1 mN per thruster cannot lift 67 mg
    assert (tmp_path / "m.png").stat().st_size > 10_000
    assert plot_sweep(data, tmp_path / "auto.pdf", spec) == "map"


def test_plot_spread_median_and_band(tmp_path):
    spec = SweepSpec.from_strings(grids=["alpha=0.1,0.3"], samples=["max_thrust=uniform(0.15e-3, 0.5e-3)"],
                                  n_samples=40, seed=5)
    data = run_sweep("paper-ehdav", spec, ["hover_margin"], workers=1).data()
    fig = plot_spread(data, "alpha", "hover_margin", tmp_path / "s.png", percentiles=(10, 90))
    ax = fig.axes[0]
    line = ax.get_lines()[0]
    for k, alpha in enumerate((0.1, 0.3)):
        vals = data["hover_margin"][data["alpha"] == alpha]
        assert line.get_ydata()[k] == pytest.approx(np.median(vals))
    band = ax.collections[0].get_paths()[0].vertices
    lo = np.percentile(data["hover_margin"][data["alpha"] == 0.1], 10)
    assert np.any(np.isclose(band[:, 1], lo))
    with pytest.raises(Exception, match="percentiles"):
        plot_spread(data, "alpha", "hover_margin", percentiles=(90, 10))
    with pytest.raises(Exception, match="not a column"):
        plot_spread(data, "arm", "hover_margin")


def test_scheduler_without_dask_is_one_line_and_writes_nothing(cli, tmp_path, monkeypatch):
    """Dask is an optional extra: --scheduler without it says how to install it; local sweeps need nothing."""
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)        # import distributed -> ImportError
    out = tmp_path / "s.parquet"
    res = cli("sweep", "paper-ehdav", "--grid", "alpha=0:0.5:3", "--out", out, "--scheduler", "tcp://127.0.0.1:1")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "pip install 'ionocraft[dask]'" in res.stderr and not out.exists()
    res = cli("sweep", "paper-ehdav", "--grid", "alpha=0:0.5:3", "--out", out, "--workers", "1", "--no-progress")
    assert res.returncode == 0 and len(read_results(out)["design_id"]) == 3
