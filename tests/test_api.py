"""API hygiene in the style of python-control: every keyword documented, unknown keywords raise."""

from __future__ import annotations

import importlib
import inspect

import pytest

MODULES = ["ionocraft.model.vehicle", "ionocraft.model.dynamics", "ionocraft.model.trim", "ionocraft.model.linearization",
           "ionocraft.analysis.linear_controllability", "ionocraft.analysis.summary", "ionocraft.model.expressions", "ionocraft.model.states",
           "ionocraft.analysis.paper", "ionocraft.units"]
MODULES += ["ionocraft.model.thruster", "ionocraft.analysis.sizing", "ionocraft.analysis.fitting"]   # issue 3
MODULES += ["ionocraft.analysis.wrench_set", "ionocraft.analysis.authority", "ionocraft.analysis.gramian", "ionocraft.analysis.tilt"]   # issue 5
MODULES += ["ionocraft.analysis.lie", "ionocraft.analysis.conserved", "ionocraft.control.maneuvers"]   # issue 6
MODULES += ["ionocraft.control.lqr", "ionocraft.simulation", "ionocraft.simulation.core",
            "ionocraft.simulation.scenarios", "ionocraft.simulation.figures"]   # issue 4
MODULES += ["ionocraft.analysis.batch", "ionocraft.sweep", "ionocraft.sweep.spec", "ionocraft.sweep.metrics",
            "ionocraft.sweep.engine", "ionocraft.sweep.figures"]   # issue 7
MODULES += ["ionocraft.report.build"]   # issue 7 report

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


@pytest.mark.parametrize("qualname, fn", list(public_functions()))
def test_unknown_keywords_raise(qualname, fn):
    sig = inspect.signature(fn)
    if any(p.kind == p.VAR_KEYWORD for p in sig.parameters.values()):
        pytest.skip("takes **kwargs by design")
    with pytest.raises(TypeError):
        fn(no_such_keyword_xyz=1)


def test_lazy_top_level_exports():
    import ionocraft

    for name in ionocraft.__all__:
        assert getattr(ionocraft, name) is not None
