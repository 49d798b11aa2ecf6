"""The layering contract of ``docs/architecture.md``, checked on the source.

Every ``import`` under ``src/ionocraft`` (at module top or inside a function)
is read with :mod:`ast`; the test fails on an import that points up the
layers, on any import of ``ionocraft.cli`` from outside it, on an import
cycle between modules, and on a function-level import that has no reason to
be deferred (only heavy or optional libraries, and our modules that import
one at their top, may be imported inside a function; ``cli`` defers the
library so that ``ionocraft --help`` stays fast).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "ionocraft"

#: layer of each top-level part of the package; a module may import its own
#: layer (same part) or any lower one
LAYERS = {
    "ionocraft": 0, "errors": 0, "units": 0, "io": 0,
    "model": 1,
    "analysis": 2,
    "control": 3,
    "simulation": 4,
    "sweep": 5, "report": 5, "identify": 5,
    "cli": 6,
}
#: parts of one layer that may import each other (the base is one layer in four files)
BASE = {"ionocraft", "errors", "units", "io"}

#: libraries heavy enough to import only where used (SymPy alone costs ~0.5 s)
HEAVY = {"sympy", "scipy", "control", "matplotlib", "numba", "dask", "distributed", "pyarrow",
         "tqdm", "slycot", "PIL", "jinja2", "osqp"}


def _module_name(path):
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path):
    """(target module, line, at module top) for each import of the file."""
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    tree = ast.parse(path.read_text(), str(path))
    top = set(map(id, tree.body))
    for node in ast.walk(tree):
        at_top = id(node) in top
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno, at_top
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            yield module, node.lineno, at_top
            for alias in node.names:  # "from . import figures" imports a submodule
                candidate = f"{module}.{alias.name}"
                if _path_of(candidate) is not None:
                    yield candidate, node.lineno, at_top


def _path_of(module):
    if not module.startswith("ionocraft"):
        return None
    rel = Path(*module.split("."))
    for p in (SRC.parent / rel.with_suffix(".py"), SRC.parent / rel / "__init__.py"):
        if p.exists():
            return p
    return None


def _layer(module):
    return LAYERS[_part(module)]


def _part(module):
    parts = module.split(".")
    part = parts[1] if len(parts) > 1 else "ionocraft"
    return "cli" if part == "__main__" else part


FILES = sorted(SRC.rglob("*.py"))
GRAPH = {}
for _f in FILES:
    GRAPH[_module_name(_f)] = [(m, line, top) for m, line, top in _imports(_f)]


def _internal(module):
    """The ionocraft module an import names (a package import names its __init__)."""
    while module and _path_of(module) is None:
        module = module.rpartition(".")[0]
    return module or None


def test_every_part_has_a_layer():
    for module in GRAPH:
        assert _part(module) in LAYERS, f"{module}: add its folder to LAYERS and docs/architecture.md"


def test_imports_point_down_the_layers():
    bad = []
    for module, imports in GRAPH.items():
        for target, line, _ in imports:
            target = _internal(target) if target.startswith("ionocraft") else None
            if not target or target == "ionocraft":
                continue
            same_part = _part(target) == _part(module) or {_part(target), _part(module)} <= BASE
            if not same_part and _layer(target) >= _layer(module):
                bad.append(f"{module}:{line} imports {target} ({_part(target)} is not below {_part(module)})")
    assert not bad, "\n".join(bad)


def test_nothing_imports_cli():
    bad = [f"{module}:{line} imports {target}" for module, imports in GRAPH.items()
           if _part(module) != "cli"
           for target, line, _ in imports if target.startswith("ionocraft.cli")]
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    edges = {m: sorted({t for t in (_internal(x) for x, _, _ in imps if x.startswith("ionocraft"))
                        if t and t != m and t != "ionocraft"}) for m, imps in GRAPH.items()}
    # Tarjan's strongly connected components
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def _heavy_at_top(module, seen=None):
    """Whether importing `module` imports a heavy library (directly or through our modules)."""
    seen = set() if seen is None else seen
    if module in seen or module not in GRAPH:
        return False
    seen.add(module)
    for target, _, top in GRAPH[module]:
        if not top:
            continue
        if target.split(".")[0] in HEAVY:
            return True
        internal = _internal(target) if target.startswith("ionocraft") else None
        if internal and internal != "ionocraft" and _heavy_at_top(internal, seen):
            return True
    return False


def test_function_level_imports_have_a_reason():
    bad = []
    for module, imports in GRAPH.items():
        if _part(module) == "cli":
            continue
        for target, line, top in imports:
            if top or target.split(".")[0] in HEAVY:
                continue
            internal = _internal(target) if target.startswith("ionocraft") else None
            if internal and _heavy_at_top(internal):
                continue
            bad.append(f"{module}:{line} imports {target} inside a function")
    assert not bad, f"{len(bad)} deferred imports without a reason:\n" + "\n".join(bad)


@pytest.mark.parametrize("module", ["ionocraft.model", "ionocraft.analysis", "ionocraft.control"])
def test_lower_layers_never_reach_up(module):
    """The import closure of a layer stays in it and below (a direct check of the contract)."""
    limit = LAYERS[module.split(".")[1]]
    closure, todo = set(), [m for m in GRAPH if m.startswith(module)]
    while todo:
        m = todo.pop()
        if m in closure:
            continue
        closure.add(m)
        todo += [t for t in (_internal(x) for x, _, _ in GRAPH.get(m, ()) if x.startswith("ionocraft")) if t]
    above = sorted(m for m in closure if m != "ionocraft" and _layer(m) > limit)
    assert not above, f"{module} reaches {above}"


def test_old_flat_module_names_still_import(monkeypatch):
    """Scripts written for ionocraft 0.2 keep working, told where each module went."""
    import importlib
    import sys

    import ionocraft

    for old, homes in ionocraft.MOVED_MODULES.items():
        monkeypatch.delitem(sys.modules, f"ionocraft.{old}", raising=False)
        with pytest.warns(DeprecationWarning, match=f"ionocraft.{old} moved to ionocraft.{homes[0]}") as caught:
            exec(compile(f"import ionocraft.{old}", __file__, "exec"), {})     # an import statement, as a script
        module = sys.modules[f"ionocraft.{old}"]
        assert caught[0].filename == __file__, "the warning must point at the importing line (shown by default)"
        for home in homes:
            new = importlib.import_module(f"ionocraft.{home}")
            for name in getattr(new, "__all__", ()):
                assert getattr(module, name) is getattr(new, name), f"ionocraft.{old}.{name}"
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("ionocraft.no_such_module")
