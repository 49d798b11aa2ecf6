"""The example notebooks run top to bottom on a fresh kernel (each asserts the numbers it quotes), the main
ones drawing figures inline, and are committed without outputs."""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "examples" / "notebooks").glob("*.ipynb"))
#: Notebooks that draw figures inline (a simulation's time series, the tilt sweep, the Monte Carlo's paths).
WITH_FIGURES = ("01-reproduce-the-paper", "02-choose-a-tilt", "03-monte-carlo-under-spread")


def test_the_four_notebooks_are_there():
    assert [p.name for p in NOTEBOOKS] == ["01-reproduce-the-paper.ipynb", "02-choose-a-tilt.ipynb",
                                           "03-monte-carlo-under-spread.ipynb", "04-yaw-without-tilt.ipynb"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_committed_without_outputs(path):
    nbformat = pytest.importorskip("nbformat")
    book = nbformat.read(path, as_version=4)
    nbformat.validate(book)
    code = [c for c in book.cells if c.cell_type == "code"]
    assert code and all(c.outputs == [] and c.execution_count is None for c in code), \
        f"{path.name}: clear the outputs before committing (jupyter nbconvert --clear-output --inplace)"
    assert any("assert " in c.source for c in code), f"{path.name} asserts none of the numbers it quotes"


@pytest.mark.parametrize("name", WITH_FIGURES)
def test_the_main_notebooks_draw_figures_inline(name):
    """A cell turns on the inline backend and ends in a figure (ionocraft's figures are matplotlib Figures,
    shown as image/png outputs: checked when the notebook runs)."""
    nbformat = pytest.importorskip("nbformat")
    book = nbformat.read(NOTEBOOKS[[p.stem for p in NOTEBOOKS].index(name)], as_version=4)
    drawn = [c for c in book.cells if c.cell_type == "code" and c.source.startswith("%matplotlib inline")
             and any(f in c.source.splitlines()[-1] for f in ("plot_", "_figure("))]
    assert drawn, f"{name} draws no figure inline"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_runs_on_a_fresh_kernel(path, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    book = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(book, timeout=300, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()            # a failing cell (an assertion among them) raises CellExecutionError
    shown = [o for c in book.cells if c.cell_type == "code" for o in c.outputs]
    assert shown, f"{path.name} shows nothing"
    errors = [o for o in shown if o.get("output_type") == "error"]
    assert not errors
    if path.stem in WITH_FIGURES:
        images = [o for o in shown if "image/png" in o.get("data", {})]
        assert images, f"{path.name} shows no figure"
