"""API hygiene in the style of python-control: every keyword documented, unknown names refused with the allowed ones."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest


def _library_modules():
    """Every module of the package except the command line (found on disk, so a new module is covered)."""
    import ionocraft

    found = []
    for info in pkgutil.walk_packages(ionocraft.__path__, "ionocraft."):
        if info.name.startswith("ionocraft.cli") or info.name.endswith("__main__"):
            continue
        found.append(info.name)
    return found


MODULES = _library_modules()


def public_functions():
    for name in MODULES:
        module = importlib.import_module(name)
        for attr in getattr(module, "__all__", []):
            obj = getattr(module, attr)
            if inspect.isfunction(obj):
                yield f"{name}.{attr}", obj


def documented_parameters(doc):
    """Names in the numpydoc 'Parameters' section ("a : type" or "a, b : type" lines)."""
    lines = doc.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Parameters")
    except StopIteration:
        return set()
    names = set()
    for line in lines[start + 2:]:
        if line.strip() and set(line.strip()) == {"-"}:
            break        # next section's underline
        if line and not line.startswith(" ") and ":" in line:
            names.update(n.strip() for n in line.split(":")[0].split(","))
        elif line and not line.startswith(" ") and line.strip().startswith("**"):
            names.add(line.strip())
    return names


@pytest.mark.parametrize("qualname, fn", list(public_functions()))
def test_every_parameter_documented(qualname, fn):
    doc = inspect.getdoc(fn) or ""
    assert doc, f"{qualname} has no docstring"
    params = [p for p in inspect.signature(fn).parameters.values()
              if p.kind not in (p.VAR_POSITIONAL,) and p.name != "self"]
    if not params:
        return
    documented = documented_parameters(doc)
    for p in params:
        name = p.name if p.kind != p.VAR_KEYWORD else f"**{p.name}"
        assert name in documented, f"{qualname}: parameter {name!r} not in the Parameters section"


def test_the_api_test_sees_every_layer():
    parts = {m.split(".")[1] for m in MODULES if m.count(".") >= 1}
    assert {"model", "analysis", "control", "simulation", "sweep", "report", "io"} <= parts
    assert sum(1 for _ in public_functions()) > 100


def test_every_module_exports_what_it_names():
    for name in MODULES:
        module = importlib.import_module(name)
        for attr in getattr(module, "__all__", []):
            assert hasattr(module, attr), f"{name}.__all__ names {attr!r}, which it does not define"


def _vehicle():
    from ionocraft.model.vehicle import load_vehicle

    return load_vehicle("paper-ehdav")


def _unknown_name_calls():
    """Calls that name something (a parameter, state, scenario, metric, model) that does not exist."""
    from ionocraft.analysis.authority import authority
    from ionocraft.control.lqr import hover_lqr
    from ionocraft.model.linearization import jacobians
    from ionocraft.model.states import state_index
    from ionocraft.model.vehicle import load_vehicle
    from ionocraft.simulation import get_scenario, simulate
    from ionocraft.sweep.metrics import resolve_metrics

    return {
        "vehicle parameter": ("alpah", lambda: load_vehicle("paper-ehdav", {"alpah": 1}), "alpha"),
        "vehicle preset": ("paper-ehdv", lambda: load_vehicle("paper-ehdv"), "paper-ehdav"),
        "LQR state weight": ("pich", lambda: hover_lqr(_vehicle(), Q={"pich": 1.0}), "pitch"),
        "state": ("theta", lambda: state_index("theta"), "pitch"),
        "scenario": ("yaw-stp", lambda: get_scenario("yaw-stp"), "yaw-step"),
        "simulation scenario": ("yaw-stp", lambda: simulate(_vehicle(), "yaw-stp"), "yaw-step"),
        "metric": ("acia", lambda: resolve_metrics(["acia"]), "acai"),
        "model": ("rigid", lambda: jacobians(_vehicle(), model="rigid"), "rigid_body"),
        "simulation model": ("rigid", lambda: simulate(_vehicle(), model="rigid"), "rigid_body"),
        "authority model": ("rigid", lambda: authority(_vehicle(), model="rigid"), "rigid_body"),
    }


@pytest.mark.parametrize("what", sorted(_unknown_name_calls()))
def test_unknown_names_are_refused_with_the_allowed_ones(what):
    """Name-keyed input (where Python cannot check the keyword) fails with one line that lists what is allowed."""
    from ionocraft.errors import IonocraftError

    bad, call, allowed = _unknown_name_calls()[what]
    with pytest.raises(IonocraftError) as info:
        call()
    message = str(info.value)
    assert bad in message and allowed in message and "\n" not in message, message


def test_lazy_top_level_exports():
    import ionocraft

    for name in ionocraft.__all__:
        assert getattr(ionocraft, name) is not None


def test_the_results_and_vehicles_have_short_reprs():
    """A Vehicle's repr was 2.7 kB (an analysis 9 kB): now one line under 200 characters that names the class,
    the vehicle and the key numbers."""
    import numpy as np

    import ionocraft as ic
    from ionocraft.analysis.authority import authority
    from ionocraft.analysis.observability import observability
    from ionocraft.analysis.sizing import size_vehicle
    from ionocraft.control.loops import loop_analysis
    from ionocraft.control.lqr import hover_lqr
    from ionocraft.model.vehicle import batch_vehicles
    from ionocraft.simulation import simulate

    v = ic.load_vehicle("paper-ehdav", {"alpha": 0.4})
    a, b = ic.jacobians(v)
    want = {
        "Vehicle('paper-ehdav', 4 thrusters, mass 6.7e-05 kg, overrides {'alpha': 0.4})": v,
        "BatchVehicles('paper-ehdav', 5 designs, 4 thrusters, swept alpha)":
            batch_vehicles(v, {"alpha": np.linspace(0, 1, 5)}),
        "SimulationResult(paper-ehdav, hover-recovery, 3 vehicles x 101 records, lqr)":
            simulate(v, "hover-recovery", n_vehicles=3, duration=0.1),
        "HoverLQR(K 4 thrusters x 12 states, model paper, poles |s|": hover_lqr(v),
        "LoopAnalysis('lqr', 'paper-ehdav', stable, 4 loops, phase margin >=": loop_analysis(v),
        "Analysis('paper-ehdav', model paper, rank 12 of 12, controllable)": ic.analyze(v, symbolic=False),
        "ControllabilityResult(rank 10 of 12, uncontrollable: yaw, yaw_dot": ic.controllability(
            *ic.jacobians(ic.load_vehicle("paper-ehdav", {"alpha": 0}))),
        "KalmanDecomposition(12 controllable of 12 states, 4 inputs)": ic.kalman_decomposition(a, b),
        "HoverTrim(thrust [": ic.hover_trim(v),
        "AuthorityResult('paper-ehdav', model paper, ACAI": authority(v),
        "SizingReport('paper-ehdav', can hover": size_vehicle(v),
        "ObservabilityResult('paper-ehdav', sensors gyro, rank": observability(v, ["gyro"]),
    }
    for start, obj in want.items():
        text = repr(obj)
        assert text.startswith(start) and len(text) < 200 and "\n" not in text, text
    assert len(repr(authority(v).acai)) <= 200 and repr(authority(v).acai).startswith("ACAIResult(value=")
