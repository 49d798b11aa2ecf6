"""The figures: colour scales from feasible designs, units on every axis, equal-scale paths, the GIF.

Issue 10 item 9 (the user audit of the figures).
"""

from __future__ import annotations

import io
import json
import math

import numpy as np
import pytest
from PIL import Image

from ionocraft.errors import OutputPathError, ParameterError
from ionocraft.io.outputs import PROVENANCE_KEY, provenance
from ionocraft.model.vehicle import load_vehicle
from ionocraft.sweep import SweepSpec, run_sweep
from ionocraft.sweep.figures import _display_unit, column_units, plot_map, plot_spread, plot_sweep
from ionocraft.sweep.metrics import (
    get_metric,
    list_metrics,
    metric_names,
    metric_units,
    register_metric,
    unregister_metric,
)

EHDAV = load_vehicle("paper-ehdav")


def _tick_texts(axis):
    """The tick labels inside the view, as drawn."""
    lo, hi = sorted(axis.get_view_interval())
    locs = [v for v in axis.get_majorticklocs() if lo - 1e-12 * abs(hi - lo) <= v <= hi + 1e-12 * abs(hi - lo)]
    fmt = axis.get_major_formatter()
    return [fmt(v) for v in locs]


# --------------------------------------------------------------------------- metric units

def test_every_builtin_metric_column_has_a_unit():
    units = metric_units()
    for name in metric_names():
        metric = get_metric(name)
        for column in metric.column_names:
            assert column in metric.units, f"{name}: column {column} declares no unit"
            assert units[column] == metric.unit(column)
    assert units["acai"] == "N, N m (SI ACAI)"
    assert units["hover_power"] == "W" and units["settling_time"] == "s" and units["max_attitude"] == "rad"
    assert units["controllability_rank"] == "" and units["hover_margin"] == "N"
    assert {m["name"]: m["units"] for m in list_metrics()}["hover_power"]["hover_current"] == "A"


def test_register_metric_units_are_checked():
    @register_metric("arm_doc_units", units="m", replace=True)
    def arm(vehicle):
        return vehicle.parameters["arm"].value

    try:
        assert get_metric("arm_doc_units").units == {"arm_doc_units": "m"}
        with pytest.raises(ParameterError, match="not one of its columns"):
            register_metric("bad_units", columns=("a", "b"), units={"c": "N"})
        with pytest.raises(ParameterError, match="as a mapping"):
            register_metric("bad_units", columns=("a", "b"), units="N")
    finally:
        unregister_metric("arm_doc_units")


@pytest.mark.parametrize("unit, values, factor, shown", [
    ("N", [1e-4, 6e-4], 1e3, "mN"),
    ("N, N m (SI ACAI)", [3e-6, -3e-4], 1e3, "mN, mN m (SI ACAI)"),    # the largest magnitude decides
    ("N, N m (SI ACAI)", [3e-6, 1e-7], 1e6, "µN, µN m (SI ACAI)"),
    ("kg", [67e-6], 1e6, "mg"),
    ("rad", [0.5], 180 / math.pi, "deg"),
    ("m", [0.1], 1.0, "m"),
    ("W", [0.0], 1.0, "W"),
    ("", [5.0], 1.0, ""),
    (None, [5.0], 1.0, None),
    ("kg m^2", [5.6e-10], 1e10, "10⁻¹⁰ kg m^2"),
])
def test_display_unit(unit, values, factor, shown):
    f, s = _display_unit(unit, values)
    assert f == pytest.approx(factor) and s == shown


# --------------------------------------------------------------------------- sweep map

@pytest.fixture(scope="module")
def acai_sweep():
    """The audit's map, smaller: ACAI over alpha and max_thrust with both boundaries."""
    spec = SweepSpec.from_strings(grids=["alpha=-0.5:0.5:11", "max_thrust=0.1e-3:0.6e-3:11"])
    data = run_sweep(EHDAV, spec, ["acai", "hover_feasible", "controllability_rank"], workers=1).data()
    return spec, data


def test_map_colour_scale_from_feasible_designs(acai_sweep, tmp_path):
    _, data = acai_sweep
    feasible = (data["hover_feasible"] == 1) & (data["controllability_rank"] >= 12)
    assert data["acai"][~feasible].min() < -1e-4 < 1e-5 > data["acai"][feasible].max()   # the audit's trap
    fig = plot_map(data, "alpha", "max_thrust", "acai", tmp_path / "m.png", units=column_units(EHDAV))
    ax = fig.axes[0]
    mesh, grey = ax.collections[0], ax.collections[1]
    lo, hi = mesh.get_clim()
    values = data["acai"][feasible]
    assert values.min() <= lo < hi <= values.max()
    assert hi == pytest.approx(values.max()) and lo == pytest.approx(values.min())
    # infeasible cells: masked out of the colour mesh, drawn by the grey mesh
    shown = np.ma.getmaskarray(mesh.get_array()).reshape(11, 11)
    greyed = ~np.ma.getmaskarray(grey.get_array()).reshape(11, 11)
    order = np.lexsort((data["alpha"], data["max_thrust"]))        # rows: max_thrust, columns: alpha
    cell_feasible = feasible[order].reshape(11, 11)
    assert np.array_equal(greyed, ~cell_feasible) and np.array_equal(shown, ~cell_feasible)
    assert greyed.any() and (~greyed).any()
    notes = [t.get_text() for t in fig.legends[0].get_texts()]
    assert notes[0].startswith("infeasible (no hover or rank < 12)")
    best = notes[1]
    k = np.argmax(np.where(feasible, data["acai"], -np.inf))
    # the largest ACAI is a tie (the thrust limit binds at several tilts): the tied set is marked (issue 28)
    assert best.startswith("best: ") and "tied cells" in best
    assert f"acai = {data['acai'][k] * 1e6:.3g} µN, µN m" in best
    tied = [line for line in ax.get_lines() if line.get_marker() == "o"][0]
    assert any(x == pytest.approx(data["alpha"][k]) and y == data["max_thrust"][k]
               for x, y in zip(tied.get_xdata(), tied.get_ydata()))
    # the boundaries' legend is unchanged
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["rank < 12 (hatched //)",
                                                                  "hover infeasible (hatched \\\\)"]


def test_map_axes_have_units(acai_sweep):
    _, data = acai_sweep
    fig = plot_map(data, "alpha", "max_thrust", "acai", units=column_units(EHDAV))
    ax, bar = fig.axes[0], fig.axes[1]
    assert ax.get_xlabel() == "alpha (deg)"
    assert ax.get_ylabel() == "max_thrust (mN)"
    assert bar.get_ylabel() == "acai (µN, µN m; SI ACAI)"
    # the data stay SI, the ticks are scaled: 0.1 to 0.6 mN, -30 to 30 deg
    assert 0.6e-3 < ax.collections[0].get_coordinates()[..., 1].max() < 0.65e-3      # cell edges, in N
    yticks = [float(t.replace("\u2212", "-")) for t in _tick_texts(ax.yaxis)]
    assert min(yticks) >= 0.1 - 1e-9 and max(yticks) <= 0.6 + 1e-9 and len(yticks) >= 3
    xticks = [float(t.replace("\u2212", "-")) for t in _tick_texts(ax.xaxis)]
    assert 20 <= max(xticks) <= 30 and len(xticks) >= 3 and all(x % 5 == 0 for x in xticks)   # round degrees


def test_map_units_from_the_provenance_record_and_embedded(acai_sweep, tmp_path):
    _, data = acai_sweep
    record = provenance("sweep", vehicle=EHDAV, settings={"units": {"alpha": "rad", "max_thrust": "N"}})
    fig = plot_map(data, "alpha", "max_thrust", "acai", tmp_path / "m.png", provenance=record)
    assert fig.axes[0].get_ylabel() == "max_thrust (mN)"
    with Image.open(tmp_path / "m.png") as im:
        assert json.loads(im.text[PROVENANCE_KEY])["vehicle"]["name"] == "paper-ehdav"
    plot_map(data, "alpha", "max_thrust", "acai", tmp_path / "m.svg", provenance=record)
    assert "paper-ehdav" in (tmp_path / "m.svg").read_text()
    with pytest.raises(ParameterError, match="unsupported file type '.xyz'"):
        plot_map(data, "alpha", "max_thrust", "acai", tmp_path / "m.xyz")


def test_map_best_of_a_cost_is_its_minimum_and_log_scale_where_it_helps():
    alpha = np.repeat(np.linspace(0, 1, 5), 4)
    thrust = np.tile(np.linspace(1e-4, 4e-4, 4), 5)
    power = 1e-3 * 10 ** (4 * alpha) * (1 + thrust * 1e3)           # four decades: log scale
    data = {"alpha": alpha, "max_thrust": thrust, "hover_power": power,
            "hover_feasible": (thrust > 1e-4).astype(float)}
    fig = plot_map(data, "alpha", "max_thrust", "hover_power", units={"alpha": "rad", "max_thrust": "N"})
    from matplotlib.colors import LogNorm

    mesh = fig.axes[0].collections[0]
    assert isinstance(mesh.norm, LogNorm)
    assert mesh.get_clim()[0] == pytest.approx(power[thrust > 1e-4].min())
    best = [t.get_text() for t in fig.legends[0].get_texts()][-1]
    k = np.argmin(np.where(thrust > 1e-4, power, np.inf))
    assert f"max_thrust = {thrust[k] * 1e3:.3g} mN" in best and "alpha = 0 deg" in best
    fig = plot_map(data, "alpha", "max_thrust", "hover_power", log=False, best=None)
    assert not isinstance(fig.axes[0].collections[0].norm, LogNorm)
    assert not [line for line in fig.axes[0].get_lines() if line.get_marker() == "*"]


def test_spread_leaves_out_infeasible_designs_and_has_units(acai_sweep, tmp_path):
    spec, data = acai_sweep
    fig = plot_spread(data, "alpha", "acai", tmp_path / "s.pdf", units=column_units(EHDAV))
    ax = fig.axes[0]
    assert ax.get_xlabel() == "alpha (deg)" and ax.get_ylabel() == "acai (µN, µN m; SI ACAI)"
    band = ax.collections[0].get_paths()[0].vertices[:, 1]
    feasible = (data["hover_feasible"] == 1) & (data["controllability_rank"] >= 12)
    assert band.min() >= data["acai"][feasible].min() - 1e-15
    assert "infeasible" in ax.get_title()
    assert (tmp_path / "s.pdf").read_bytes()[:4] == b"%PDF"
    everything = plot_spread(data, "alpha", "acai", feasible_only=False).axes[0]
    assert everything.collections[0].get_paths()[0].vertices[:, 1].min() < -1e-4
    assert plot_sweep(data, tmp_path / "auto.png", spec, metric="acai", units=column_units(EHDAV)) == "map"


# --------------------------------------------------------------------------- simulation figures

@pytest.fixture(scope="module")
def quad_step():
    from ionocraft.simulation import simulate

    return simulate(load_vehicle("paper-quadcopter"), "position-step", duration=2.0, progress=False)


@pytest.fixture(scope="module")
def yaw_step():
    from ionocraft.simulation import simulate

    return simulate(EHDAV, "yaw-step", duration=2.0, progress=False)


def test_path_3d_equal_scale(quad_step, tmp_path):
    from ionocraft.simulation import figures

    y = quad_step.state("y")[0]
    assert np.ptp(y) < 1e-9                  # a planar path: y is rounding noise
    fig = figures.plot_path_3d(quad_step, tmp_path / "p.png", provenance={"kind": "simulation"})
    ax = fig.axes[0]
    spans = [np.diff(getattr(ax, f"get_{n}lim")())[0] for n in "xyz"]
    assert spans[0] == pytest.approx(spans[1]) == pytest.approx(spans[2])
    assert spans[1] >= np.ptp(quad_step.state("x")[0])         # y is not blown up to its noise
    assert [ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()] == ["x (m)", "y (m)", "z (m)"]
    with Image.open(tmp_path / "p.png") as im:
        assert json.loads(im.text[PROVENANCE_KEY]) == {"kind": "simulation"}


def test_time_series_units_minimum_span_and_zoom(yaw_step, tmp_path):
    from ionocraft.simulation import figures

    fig = figures.plot_time_series(yaw_step, tmp_path / "ts.svg")
    axes = fig.axes
    labels = [a.get_ylabel() for a in axes]
    assert labels[0] == "position (mm)" and labels[1] == "attitude (deg)"
    assert labels[2] == "angular rates (rad/s)" and labels[3].startswith("thrust (mN)")
    assert axes[3].get_xlabel() == "time (s)"
    for ax in axes:
        lo, hi = ax.get_ylim()
        assert hi - lo > 1e-6             # never rounding noise blown up
    # the turn takes ~0.1 s of the 2 s: the time axis zooms on it and says so
    assert axes[3].get_xlim()[1] < 1.0 and "steady afterwards" in fig._suptitle.get_text()
    full = figures.plot_time_series(yaw_step, time_window=None)
    assert full.axes[3].get_xlim()[1] >= 2.0
    window = figures.plot_time_series(yaw_step, time_window=(0.0, 0.05))
    assert window.axes[3].get_xlim() == (0.0, 0.05)
    with pytest.raises(OutputPathError, match="unsupported file type"):
        figures.plot_time_series(yaw_step, tmp_path / "ts.xyz")


def test_min_span_on_noise():
    from matplotlib.figure import Figure

    from ionocraft.simulation.figures import _min_span

    ax = Figure().add_subplot()
    noise = 8e-14 * np.sin(np.arange(100))
    ax.plot(noise)
    _min_span(ax, noise, 1e-6)
    lo, hi = ax.get_ylim()
    assert hi - lo >= 1e-6 and lo < 0 < hi


def test_gif_frames_where_things_happen(yaw_step, tmp_path):
    from ionocraft.simulation import animation

    frames = animation.frame_indices(yaw_step, max_frames=100, view=0.016)
    t = yaw_step.time[frames]
    assert frames[0] == 0 and frames[-1] == yaw_step.time.size - 1
    assert np.all(np.diff(frames) > 0)
    assert np.mean(t < 0.1) > 0.4             # the turn (~0.1 s of 2 s) gets many frames ...
    assert np.mean(t > 0.5) > 0.1             # ... and the idle time some
    even = animation.frame_indices(yaw_step, max_frames=100, idle_share=1.0)
    assert np.mean(yaw_step.time[even] < 0.1) < 0.1
    with pytest.raises(ParameterError, match="idle_share"):
        animation.frame_indices(yaw_step, idle_share=2)


def test_gif_comment_and_frames(yaw_step, tmp_path):
    from ionocraft.simulation import animation

    record = provenance("simulation", vehicle=EHDAV, settings={"scenario": "yaw-step"})
    path = animation.animate(yaw_step, EHDAV, tmp_path / "a.gif", max_frames=30, provenance=record)
    with Image.open(path) as im:
        assert json.loads(im.info["comment"])["settings"] == {"scenario": "yaw-step"}
        assert 10 < im.n_frames <= 30 and im.size == (504, 504)
        im.seek(1)
        first = np.asarray(im.convert("RGB"))
        im.seek(15)
        assert not np.array_equal(first, np.asarray(im.convert("RGB")))     # the body turns
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]


@pytest.mark.parametrize("span, body, expected", [(0.003, 0.01, 1.0), (0.1, 0.0325, 1.0), (2.0, 0.01, 50.0),
                                                  (0.5, 0.01, 10.0)])
def test_body_drawn_at_true_scale_unless_tiny(span, body, expected):
    from ionocraft.simulation.animation import _body_scale

    assert _body_scale(span, body) == expected
    assert _body_scale(span, body, 3.0) == 3.0
    with pytest.raises(ParameterError, match="arm_scale"):
        _body_scale(span, body, -1)


# --------------------------------------------------------------------------- tilt and maneuvers

@pytest.fixture(scope="module")
def tilt():
    from ionocraft.analysis.tilt import tilt_sweep

    return tilt_sweep(EHDAV, np.radians(np.linspace(0, 80, 21)))


def test_tilt_figure_format_units_and_provenance(tilt, tmp_path):
    from ionocraft.analysis.tilt import plot_tilt_sweep, tilt_sweep_figure

    with pytest.raises(OutputPathError, match="unsupported file type '.xyz'"):
        plot_tilt_sweep(tilt, tmp_path / "t.xyz")
    assert not list(tmp_path.iterdir())
    plot_tilt_sweep(tilt, tmp_path / "t.pdf")
    assert (tmp_path / "t.pdf").read_bytes()[:4] == b"%PDF"
    plot_tilt_sweep(tilt, tmp_path / "t.png")
    with Image.open(tmp_path / "t.png") as im:
        record = json.loads(im.text[PROVENANCE_KEY])
    assert record["kind"] == "tilt"
    plot_tilt_sweep(tilt, tmp_path / "given.png", provenance={"kind": "given"})
    with Image.open(tmp_path / "given.png") as im:
        assert json.loads(im.text[PROVENANCE_KEY]) == {"kind": "given"}
    own = tilt.provenance                        # the sweep's record: an even grid by its ends and count
    assert own["kind"] == "tilt" and own["settings"]["grid"]["count"] == 21
    assert own["model"] == "paper" and own["settings"]["parameter"] == "alpha"
    fig = tilt_sweep_figure(tilt)
    for ax in fig.axes:
        assert "(" in ax.get_ylabel(), ax.get_ylabel()
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert "ACAI, SI (µN, µN m)" in labels and "yaw torque authority (µN m)" in labels


def test_maneuver_figures(tmp_path):
    import ionocraft.simulation.maneuvers as m

    amps = np.array([0.02, 0.3])
    freqs = np.array([5.0, 20.0])
    yaw = np.array([[0.0025, 0.0025], [0.5, 0.3]])
    sweep = m.YawSweep(amps, freqs, yaw, yaw, 2 * np.pi * amps ** 2, np.array([[False, False], [False, True]]),
                       (math.pi / 2) / yaw / freqs[None, :], 2 * amps, amps, "paper-ehdav")
    m.plot_sweep(sweep, tmp_path / "s.png", provenance={"kind": "maneuver"})
    with Image.open(tmp_path / "s.png") as im:
        assert json.loads(im.text[PROVENANCE_KEY]) == {"kind": "maneuver"}
    m.plot_sweep(sweep, tmp_path / "s.svg")
    assert (tmp_path / "s.svg").read_text().lstrip().startswith("<?xml")
    with pytest.raises(OutputPathError, match="unsupported file type"):
        m.plot_sweep(sweep, tmp_path / "s.xyz")
    with pytest.raises(OutputPathError, match="unsupported file type"):
        m.plot_comparison({}, tmp_path / "c.xyz")                 # refused before any drawing


# --------------------------------------------------------------------------- report

def test_report_figures_legible_and_compact():
    from matplotlib.figure import Figure

    from ionocraft.report.html import DPI as _DPI
    from ionocraft.report.html import figure_png as _figure_png

    assert 110 <= _DPI <= 130
    fig = Figure(figsize=(10, 8.5))
    ax = fig.add_subplot()
    for k in range(4):
        ax.plot(np.sin(np.linspace(0, 10, 500) + k), label=f"thrust_{k + 1}")
    ax.legend()
    png = _figure_png(fig)
    with Image.open(io.BytesIO(png)) as im:
        assert im.size == (int(10 * _DPI), int(8.5 * _DPI)) and im.mode == "P"
    raw = io.BytesIO()
    fig.savefig(raw, format="png", dpi=_DPI)
    assert len(png) < 0.7 * len(raw.getvalue())


def test_map_star_marks_the_best_controllable_design(tmp_path):
    """A cost whose best value lies where the rank drops (hover power factor 1 at alpha = 0, no yaw
    authority) is starred at the best design of full rank, and the legend says so."""
    from ionocraft.sweep import SweepSpec, read_results, run_sweep

    spec = SweepSpec.from_strings(grids=["alpha=-0.5:0.5:11", "max_thrust=0.2e-3:0.6e-3:5"])
    out = tmp_path / "tilt.csv"
    run_sweep(EHDAV, spec, ["hover_feasible", "controllability_rank", "hover_power_factor"], out)
    data = read_results(out)
    fig = plot_map(data, "alpha", "max_thrust", "hover_power_factor", units=column_units(EHDAV))
    # the best is a tie over max_thrust (issue 28): the tied set is marked, all of full rank
    tied = [line for line in fig.axes[0].get_lines() if line.get_marker() == "o"][0]
    ok = (data["hover_feasible"] == 1) & (data["controllability_rank"] >= 12)
    best = np.min(data["hover_power_factor"][ok])
    assert np.min(data["hover_power_factor"][data["hover_feasible"] == 1]) < best        # the trap is there
    at = ok & (np.abs(data["hover_power_factor"] - best) <= 1e-9 * best)
    assert set(tied.get_xdata()) <= set(data["alpha"][at]) and np.all(np.abs(tied.get_xdata()) > 0)
    notes = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any(n.startswith("best: ") and "tied cells of rank 12" in n for n in notes)


# --------------------------------------------------------------------------- issue 28: figures that mislead

@pytest.fixture(scope="module")
def batch():
    from ionocraft.simulation import Uncertainty, simulate

    return simulate(EHDAV, "hover-recovery", duration=0.3, n_vehicles=12, seed=3, progress=False,
                    uncertainty=Uncertainty(thrust_gain_std=0.1, mass_std=0.05))


def test_monte_carlo_figure_draws_median_band_and_one_labelled_draw(batch):
    """Item 1: N > 1 draws the median and 5-95 % band per panel, vehicle 0 as one draw, N in the title."""
    from matplotlib.collections import PolyCollection

    from ionocraft.simulation import figures

    fig = figures.plot_time_series(batch)
    title = fig._suptitle.get_text()
    assert "N = 12 vehicles" in title and "reached the target" in title
    for ax in fig.axes:
        bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(bands) == len([ln for ln in ax.get_lines() if ln.get_label() and not ln.get_label().startswith("_")])
        assert len(bands) >= 3
    x = batch.state("x")
    median_x = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "x"][0]
    np.testing.assert_allclose(median_x.get_ydata(), np.median(x, axis=0))
    assert any(np.array_equal(ln.get_ydata(), x[0]) for ln in fig.axes[0].get_lines())     # vehicle 0 drawn
    keys = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "vehicle 0 (one draw)" in keys and "median" in keys and "5-95 % of the vehicles" in keys
    one = figures.plot_time_series(batch, vehicle=2)
    assert "vehicle 2 (one draw)" in [t.get_text() for t in one.legends[0].get_texts()]


def test_supply_actuation_is_plotted_written_and_titled(tmp_path):
    """Item 2: --actuation voltage/current: a supply panel, CSV columns, the actuation in the title."""
    from ionocraft.model.thruster import electrics_arrays, voltage_drive
    from ionocraft.simulation import simulate

    berkeley = load_vehicle("berkeley-2018")
    run = simulate(berkeley, "hover-recovery", duration=0.05, actuation="voltage", controllable_subsystem=True,
                   progress=False)
    name, unit, volts = run.supply_command(0)
    e = electrics_arrays(berkeley)
    want = voltage_drive(run.thrust_commanded[0], e.thrust_per_current, e.townsend_C, e.onset_voltage,
                         e.max_voltage)[0]
    np.testing.assert_allclose(volts, want)
    assert (name, unit) == ("voltage", "V") and np.all((volts > 1000) & (volts <= e.max_voltage))
    fig = run.plot(tmp_path / "v.png")
    assert len(fig.axes) == 5 and fig.axes[4].get_ylabel().startswith("supply voltage (kV)")
    assert "supply-voltage commands" in fig._suptitle.get_text()
    assert [ln.get_label() for ln in fig.axes[4].get_lines()][:4] == [f"supply {k}" for k in range(1, 5)]
    run.to_csv(tmp_path / "v.csv")
    header = (tmp_path / "v.csv").read_text().splitlines()[1].split(",")
    assert header[-4:] == [f"supply_{k}_voltage_V" for k in range(1, 5)]
    data = np.loadtxt(tmp_path / "v.csv", delimiter=",", skiprows=2)
    np.testing.assert_allclose(data[:, -4:], volts, rtol=1e-9)
    current = simulate(berkeley, "hover-recovery", duration=0.05, actuation="current", controllable_subsystem=True,
                       progress=False)
    fig = current.plot()
    assert fig.axes[4].get_ylabel().startswith("supply current (mA)")
    assert "supply-current commands" in fig._suptitle.get_text()
    plain = simulate(EHDAV, "hover-recovery", duration=0.05, progress=False)
    assert plain.supply_command() is None and len(plain.plot().axes) == 4
    assert "thrust commands" in plain.plot()._suptitle.get_text()


def test_open_loop_doublet_is_visible():
    """Item 3: a thrust doublet of 1 µN about 0.17 mN is drawn as the change from t = 0, scaled to it."""
    from ionocraft.simulation import simulate
    from ionocraft.simulation.thrust_input import read_thrust_file

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    thrust = read_thrust_file(root / "examples" / "thrust-roll-doublet.csv", 4, "previous")
    run = simulate(EHDAV, thrust=thrust, model="rigid_body", duration=0.12, progress=False)
    amplitude = float(np.max(np.abs(run.thrust_applied[0] - run.thrust_applied[0, 0])))
    assert 0.5e-6 < amplitude < 2e-6
    from ionocraft.simulation import figures

    ax = figures.plot_time_series(run).axes[3]
    lo, hi = ax.get_ylim()
    assert ax.get_ylabel().startswith("thrust change\nfrom t = 0 (µN)")
    assert -3 * amplitude * 1e6 < lo < 0 < hi < 3 * amplitude * 1e6          # the axis is the doublet's, in µN
    assert "off the view" in ax.get_title(loc="left")


def test_overlapping_thrust_lines_are_told_apart(yaw_step):
    """Item 4: the yaw turn's symmetric thrusters (1 = 3, 2 = 4) get distinct widths and a legend note."""
    from ionocraft.simulation import figures

    fig = figures.plot_time_series(yaw_step)
    ax = fig.axes[3]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert lines["thrust_1 applied"].get_linewidth() > 2 * lines["thrust_3 applied"].get_linewidth()
    assert lines["thrust_2 applied"].get_linewidth() > 2 * lines["thrust_4 applied"].get_linewidth()
    notes = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "thrusters 1 and 3 overlap" in notes and "thrusters 2 and 4 overlap" in notes
    assert "pitch and roll overlap" in [t.get_text() for t in fig.axes[1].get_legend().get_texts()]


def test_result_plot_is_the_simulate_figure(yaw_step, tmp_path):
    """Item 11: SimulationResult.plot() draws simulate --plot's figure, returns it, writes it on request, and
    imports matplotlib only when called."""
    import subprocess
    import sys

    from matplotlib.figure import Figure

    from ionocraft.simulation import figures

    fig = yaw_step.plot(tmp_path / "yaw.png")
    assert isinstance(fig, Figure) and (tmp_path / "yaw.png").exists()
    same = figures.plot_time_series(yaw_step)
    assert [a.get_ylabel() for a in fig.axes] == [a.get_ylabel() for a in same.axes]
    assert fig._suptitle.get_text() == same._suptitle.get_text()
    assert fig.axes[3].get_xlim() == same.axes[3].get_xlim()
    assert yaw_step.plot(time_window=None).axes[3].get_xlim()[1] >= 2.0
    assert "Examples" in type(yaw_step).plot.__doc__
    code = ("import sys, ionocraft.simulation.result as r; assert hasattr(r.SimulationResult, 'plot'); "
            "print('matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_gif_plays_at_one_constant_rate_and_draws_the_path(yaw_step, tmp_path):
    """Item 5: evenly spaced frame times, constant frame delays, the rate in the title, the path drawn."""
    from ionocraft.simulation import animation

    frames, rate, end = animation.playback_frames(yaw_step, max_frames=40)
    step = np.diff(yaw_step.time[frames])
    np.testing.assert_allclose(step, step[0], rtol=1e-9)
    assert rate == pytest.approx(step[0] * 25) and len(frames) <= 40
    assert end < 1.0                                  # the turn (~0.5 s) and a little after, not 2 s of rest
    path = animation.animate(yaw_step, EHDAV, tmp_path / "a.gif", max_frames=40)
    with Image.open(path) as im:
        assert im.n_frames == len(frames)
        delays = []
        for k in range(im.n_frames):
            im.seek(k)
            delays.append(im.info["duration"])
    assert len(set(delays[:-1])) == 1                 # one rate throughout (the last frame held 1 s)


def test_gif_title_states_the_rate(yaw_step, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from ionocraft.simulation import animation

    texts = []
    original = Figure.text

    def spy(self, *args, **kwargs):
        artist = original(self, *args, **kwargs)
        texts.append(artist)
        return artist

    monkeypatch.setattr(Figure, "text", spy)
    animation.animate(yaw_step, EHDAV, tmp_path / "a.gif", max_frames=20)
    shown = " ".join(t.get_text() for t in texts)
    assert "x real time, constant" in shown and "magenta: path so far" in shown


def test_path_plot_end_on_top_top_view_and_waypoints(tmp_path):
    """Item 6: the end marker over the reference, a top view, the waypoints marked."""
    from ionocraft.simulation import figures, simulate
    from ionocraft.simulation.reference import read_waypoint_file

    csv = tmp_path / "w.csv"
    csv.write_text("time_s,x_m,y_m\n0,0,0\n0.3,0.02,0\n0.6,0.02,0.02\n")
    run = simulate(EHDAV, "position-step", waypoints=read_waypoint_file(csv), duration=0.9, progress=False)
    fig = figures.plot_path_3d(run)
    ax3, top = fig.axes[0], fig.axes[1]
    assert ax3.computed_zorder is False
    marks = {c.get_paths()[0].vertices.shape: c for c in ax3.collections}
    del marks
    zorders = {}
    for c in top.collections:
        zorders.setdefault(tuple(np.round(c.get_offsets()[0], 9)), []).append(c.get_zorder())
    end = [c for c in ax3.collections if c.get_zorder() == 8]
    ref = [c for c in ax3.collections if c.get_zorder() == 7]
    assert end and ref and end[0].get_zorder() > ref[0].get_zorder()
    assert top.get_xlabel() == "x (mm)" and top.get_ylabel() == "y (mm)" and top.get_aspect() == 1.0
    labels = [t.get_text() for t in top.get_legend().get_texts()]
    assert "end (drawn on top)" in labels and "waypoints 1-3 (in order)" in labels
    squares = [c for c in top.collections if len(c.get_offsets()) == 3]
    np.testing.assert_allclose(squares[0].get_offsets(), [[0, 0], [0.02, 0], [0.02, 0.02]])


def test_pareto_labels_clear_inside_and_with_units(tmp_path):
    """Item 7: labels in deg and kV, none overlapping, all inside the axes."""
    from types import SimpleNamespace as NS

    from ionocraft.sweep.figures import plot_pareto

    rows = [(6.3e-05, 1931.28, 5.9e-10, 0.7713), (0.515, 2029.7, 3.48e-06, 0.8948), (0.690, 2038.3, 3.97e-06, 1.018),
            (0.804, 1977.5, 4.19e-06, 1.142), (0.887, 1989.2, 4.30e-06, 1.265), (0.952, 2061.7, 4.38e-06, 1.389),
            (1.004, 2096.3, 4.43e-06, 1.512), (1.047, 2072.8, 4.47e-06, 1.636)]
    points = [NS(parameters={"alpha": a, "max_voltage": v}, metrics={"acai": c, "hover_power": p})
              for a, v, c, p in rows]
    front = NS(objectives=[("acai", "max"), ("hover_power", "min")], points=points, provenance={})
    fig = plot_pareto(front, tmp_path / "p.png", units=column_units(load_vehicle("berkeley-2018")))
    ax = fig.axes[0]
    texts = ax.texts
    assert texts and all("deg" in t.get_text() and "kV" in t.get_text() for t in texts)
    assert not any("e+0" in t.get_text() for t in texts)
    renderer = fig.canvas.get_renderer()
    fig.draw_without_rendering()
    box = ax.get_window_extent(renderer)
    boxes = [t.get_window_extent(renderer) for t in texts]
    for k, b in enumerate(boxes):
        assert box.x0 <= b.x0 and b.x1 <= box.x1 and box.y0 <= b.y0 and b.y1 <= box.y1
        assert not any(b.overlaps(o) for o in boxes[k + 1:])
    assert ax.get_xlabel() == "hover_power (less is better) (W)"


def test_map_boundaries_follow_the_cells_and_ties_are_said(tmp_path):
    """Item 8: the boundaries lie on cell edges; a tie of the best is marked as the tied set."""
    from matplotlib.collections import LineCollection

    from ionocraft.sweep import read_results

    spec = SweepSpec.from_strings(grids=["alpha=-0.5:0.5:11", "max_thrust=0.1e-3:0.6e-3:6"])
    out = tmp_path / "m.csv"
    run_sweep(EHDAV, spec, ["hover_feasible", "controllability_rank", "hover_power_factor"], out)
    data = read_results(out)
    fig = plot_map(data, "alpha", "max_thrust", "hover_power_factor", units=column_units(EHDAV))
    ax = fig.axes[0]
    xc, yc = np.unique(data["alpha"]), np.unique(data["max_thrust"])
    xe = np.r_[xc[0] - (xc[1] - xc[0]) / 2, (xc[1:] + xc[:-1]) / 2, xc[-1] + (xc[-1] - xc[-2]) / 2]
    ye = np.r_[yc[0] - (yc[1] - yc[0]) / 2, (yc[1:] + yc[:-1]) / 2, yc[-1] + (yc[-1] - yc[-2]) / 2]
    outlines = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert outlines
    for c in outlines:
        for seg in c.get_segments():
            for px, py in seg:                        # every vertex is a cell corner
                assert np.min(np.abs(xe - px)) < 1e-12 and np.min(np.abs(ye - py)) < 1e-15
    notes = [t.get_text() for t in fig.legends[0].get_texts()]
    tie = [n for n in notes if n.startswith("best: ")]
    assert tie and "tied cells" in tie[0]
    n_tied = int(tie[0].split()[1])
    assert n_tied > 1 and not [ln for ln in ax.get_lines() if ln.get_marker() == "*"]
    dots = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
    assert len(dots[0].get_xdata()) == n_tied


def test_readme_commands_write_distinct_files():
    """Item 10: no two documented README commands write the same file (tilt.png was written twice)."""
    import collections
    import pathlib
    import re

    text = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()
    files = re.findall(r"--(?:plot|path-plot|animate|csv|out|npz|summary-csv|mat) ([^\s`|]+)", text)
    files = [f for f in files if not f.isupper() and not f.startswith(("FILE", "DIR"))]
    twice = [f for f, n in collections.Counter(files).items() if n > 1]
    assert not twice, twice


def test_overlap_groups_count_lines_that_part_only_briefly():
    """Item 4: lines equal for most of the run hide each other there too: they are a group, with the share."""
    from ionocraft.simulation.figures import _overlap_groups

    t = np.linspace(0.0, 1.0, 101)
    a = np.where(t < 0.05, 1.0, 0.0)
    rows = [a, np.zeros_like(t), np.sin(2 * np.pi * t)]
    groups = _overlap_groups(rows, 2.0)
    assert [g for g, _ in groups] == [[0, 1]] and groups[0][1] == pytest.approx(96 / 101)
    assert _overlap_groups([np.zeros(5), np.ones(5)], 1.0) == []
