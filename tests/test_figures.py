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
    assert best.startswith(f"best design: acai = {data['acai'][k] * 1e6:.3g} µN, µN m")
    assert f"alpha = {math.degrees(data['alpha'][k]):.3g} deg" in best
    assert f"max_thrust = {data['max_thrust'][k] * 1e3:.3g} mN" in best
    star = [line for line in ax.get_lines() if line.get_marker() == "*"][0]
    assert star.get_xdata()[0] == pytest.approx(data["alpha"][k]) and star.get_ydata()[0] == data["max_thrust"][k]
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
    from ionocraft.simulation import figures

    frames = figures.frame_indices(yaw_step, max_frames=100, view=0.016)
    t = yaw_step.time[frames]
    assert frames[0] == 0 and frames[-1] == yaw_step.time.size - 1
    assert np.all(np.diff(frames) > 0)
    assert np.mean(t < 0.1) > 0.4             # the turn (~0.1 s of 2 s) gets many frames ...
    assert np.mean(t > 0.5) > 0.1             # ... and the idle time some
    even = figures.frame_indices(yaw_step, max_frames=100, idle_share=1.0)
    assert np.mean(yaw_step.time[even] < 0.1) < 0.1
    with pytest.raises(ParameterError, match="idle_share"):
        figures.frame_indices(yaw_step, idle_share=2)


def test_gif_comment_and_frames(yaw_step, tmp_path):
    from ionocraft.simulation import figures

    record = provenance("simulation", vehicle=EHDAV, settings={"scenario": "yaw-step"})
    path = figures.animate(yaw_step, EHDAV, tmp_path / "a.gif", max_frames=30, provenance=record)
    with Image.open(path) as im:
        assert json.loads(im.info["comment"])["settings"] == {"scenario": "yaw-step"}
        assert im.n_frames == 30 and im.size == (504, 504)
        im.seek(1)
        first = np.asarray(im.convert("RGB"))
        im.seek(15)
        assert not np.array_equal(first, np.asarray(im.convert("RGB")))     # the body turns
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]


@pytest.mark.parametrize("span, body, expected", [(0.003, 0.01, 1.0), (0.1, 0.0325, 1.0), (2.0, 0.01, 50.0),
                                                  (0.5, 0.01, 10.0)])
def test_body_drawn_at_true_scale_unless_tiny(span, body, expected):
    from ionocraft.simulation.figures import _body_scale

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
    star = [line for line in fig.axes[0].get_lines() if line.get_marker() == "*"][0]
    ok = (data["hover_feasible"] == 1) & (data["controllability_rank"] >= 12)
    best = np.min(data["hover_power_factor"][ok])
    assert np.min(data["hover_power_factor"][data["hover_feasible"] == 1]) < best        # the trap is there
    at = ok & (data["hover_power_factor"] == best)
    assert star.get_xdata()[0] in data["alpha"][at] and abs(star.get_xdata()[0]) > 0
    notes = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any(n.startswith("best design of rank 12: hover_power_factor") for n in notes)
