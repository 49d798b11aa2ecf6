"""Rich display in notebooks: each result's ``_repr_markdown_`` is a well-formed table of its key numbers."""

from __future__ import annotations

import re

import numpy as np
import pytest

from ionocraft.io.display import format_value
from ionocraft.model.vehicle import load_vehicle


def _table(markdown):
    """(title, {quantity: (value, unit)}) of a display; every row has the header's three cells."""
    title = re.match(r"\*\*(.+)\*\*\n\n", markdown).group(1)
    rows = [line for line in markdown.splitlines() if line.startswith("| ")]
    assert rows[0] == "| quantity | value | unit |"
    cells = {}
    for line in rows[1:]:
        parts = re.split(r"(?<!\\) \| ", line[2:-2])
        assert len(parts) == 3, line
        cells[parts[0].replace("\\|", "|")] = (parts[1], parts[2])
    return title, cells


_PREFIX = {"p": 1e-12, "n": 1e-9, "µ": 1e-6, "u": 1e-6, "m": 1e-3, "": 1.0, "k": 1e3, "M": 1e6}


def _si(cell, unit):
    """A displayed (value, unit) back in SI (the unit written out independently of ionocraft.units)."""
    value, shown = float(cell[0]), cell[1]
    if shown == "deg":
        return np.radians(value), "rad"
    if shown.endswith(unit) and shown[:-len(unit)] in _PREFIX:
        return value * _PREFIX[shown[:-len(unit)]], unit
    return value, shown


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("paper-ehdav")


def test_analysis_controllability_and_sizing(vehicle):
    from ionocraft.analysis.sizing import size_vehicle
    from ionocraft.analysis.summary import analyze

    a = analyze(load_vehicle("paper-ehdav", {"alpha": 0.0}), symbolic=False)
    title, cells = _table(a._repr_markdown_())
    assert title == "analysis of paper-ehdav (model paper)"
    assert cells["controllability rank"][0] == "10 of 12" and cells["controllable at hover"][0] == "no"
    assert cells["uncontrollable states"][0] == format_value(list(a.controllability.uncontrollable_states))
    value, unit = _si(cells["hover thrust thrust_1"], "N")
    assert unit == "N" and value == pytest.approx(a.trim.thrust[0], rel=1e-5)
    assert cells["hover thrust thrust_1"][1] == "mN"                     # 0.16 mN, not 0.000164 N
    assert "<details><summary>full text</summary>" in a._repr_markdown_()       # the analyze text, folded
    title, cells = _table(a.controllability._repr_markdown_())
    assert cells["rank"][0] == "10 of 12"
    s = size_vehicle(vehicle)
    title, cells = _table(s._repr_markdown_())
    assert cells["thrust-to-weight"][0] == f"{s.thrust_to_weight:.6g}" and cells["can hover"][0] == "yes"


def test_authority_lie_and_observability(vehicle):
    from ionocraft.analysis.authority import acai, authority
    from ionocraft.analysis.lie import accessibility
    from ionocraft.analysis.observability import observability

    r = acai(vehicle)
    _, cells = _table(r._repr_markdown_())
    assert cells["ACAI"][1] == "µN, µN m" and float(cells["ACAI"][0]) * 1e-6 == pytest.approx(r.value, rel=1e-5)
    au = authority(vehicle)
    _, cells = _table(au._repr_markdown_())
    assert cells["positively controllable"][0] == ("yes" if au.positively_controllable else "no")
    lie = accessibility(load_vehicle("paper-ehdav", {"alpha": 0.0}), depth=2)
    _, cells = _table(lie._repr_markdown_())
    assert cells["accessibility rank"][0] == f"{lie.rank} of 12" and "missing states" in cells
    obs = observability(vehicle, ["position", "attitude"])
    _, cells = _table(obs._repr_markdown_())
    assert cells["linear rank"][0] == f"{obs.rank} of 12"


def test_simulation_and_sweep(vehicle, tmp_path):
    from ionocraft.simulation import simulate
    from ionocraft.simulation.core import Uncertainty
    from ionocraft.sweep import SweepSpec, run_sweep

    run = simulate(vehicle, "yaw-step", duration=0.3)
    title, cells = _table(run._repr_markdown_())
    assert title == "simulation: yaw-step of paper-ehdav (model paper)"
    assert _si(cells["settling time"], "s") == (pytest.approx(run.summary(0)["settling_time"], rel=1e-5), "s")
    mc = simulate(vehicle, "hover-recovery", duration=0.2, n_vehicles=5, uncertainty=Uncertainty(mass_std=0.05))
    _, cells = _table(mc._repr_markdown_())
    assert cells["vehicles"][0] == "5" and cells["stop reasons"][0] == "completed: 5"
    med = np.median(mc.vehicle_metrics()["final_position_error_m"])
    cell = cells["final position error: median (5 - 95 %)"]
    assert _si((cell[0].split(" (")[0], cell[1]), "m")[0] == pytest.approx(float(f"{med:.4g}"), rel=1e-3)
    assert cell[1] in ("m", "mm", "µm")
    res = run_sweep(vehicle, SweepSpec.from_strings(grids=["alpha=0:0.5:6"]), out=tmp_path / "s.csv", workers=1)
    _, cells = _table(res._repr_markdown_())
    assert cells["designs computed"][0] == "6" and cells["file"][0].endswith("s.csv")


def test_small_values_and_fractions_are_shown_sensibly(vehicle):
    """Issue 28: a position error of 7e-17 m is not "0.068685 fm", a fraction is not "2 10^-3 fraction"."""
    from ionocraft.io.display import markdown_table
    from ionocraft.simulation import simulate

    table = markdown_table([("final position error", 6.8685e-17, "m"), ("steps at a thrust limit", 0.002, "fraction"),
                            ("offset", 4.2e-3, "m"), ("none", 0.0, "m")])
    _, cells = _table("**t**\n\n" + table)
    assert cells["final position error"] == ("6.9e-17", "m")
    assert cells["steps at a thrust limit"] == ("0.2", "%")
    assert cells["offset"] == ("4.2", "mm") and cells["none"] == ("0", "m")
    run = simulate(vehicle, "yaw-step", progress=False)          # ends at rest: errors of 1e-17 m, 1e-14 deg
    markdown = run._repr_markdown_()
    assert " fm " not in markdown and "fraction" not in markdown and "10^" not in markdown and "10⁻" not in markdown
    _, cells = _table(markdown)
    assert cells["steps at a thrust limit"][1] == "%"
    value, unit = cells["final position error"]
    assert unit == "m" and float(value) < 1e-12 and len(value) <= 7          # "3.4e-17", not "0.034 fm"
    assert cells["largest |pitch|, |roll|"][1] == "deg" and len(cells["largest |pitch|, |roll|"][0]) <= 7
