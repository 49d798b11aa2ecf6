"""The README's quick start and Python example work as written."""

from __future__ import annotations

import pathlib
import re

README = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_quick_start_is_two_commands():
    block = README.split("## Quick start", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = [line for line in block.strip().splitlines() if line.strip()]
    assert len(commands) == 2
    assert "pip install" in commands[0] and "ionocraft paper" in commands[0]
    assert "pytest" in commands[1]


def test_python_example_runs(capsys):
    block = re.search(r"```python\n(import ionocraft as ic.*?)```", README, re.S).group(1)
    exec(compile(block, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "rank drops iff alpha = 0" in out and "completed (100," in out


def test_the_csv_reading_snippet_runs_with_numpy_alone(tmp_path, cli):
    """README and docs/sweeps.md read the CSVs with the NumPy call they quote (pandas is not installed)."""
    import numpy as np

    docs = README + (pathlib.Path(__file__).resolve().parents[1] / "docs" / "sweeps.md").read_text()
    snippets = set(re.findall(r"`(numpy\.genfromtxt\(path, [^`]+\))`", docs))
    assert len(snippets) == 1, snippets
    assert 'read_csv' not in docs.replace('`pip install pandas`, `pandas.read_csv(path, comment="#")`', "").replace(
        '`pip install pandas`: `pandas.read_csv(path, comment="#")`', "")
    summary, sweep = tmp_path / "s.csv", tmp_path / "sw.csv"
    assert cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--n", "3", "--mass-std", "0.05",
               "--duration", "0.5", "--summary-csv", summary).returncode == 0
    assert cli("sweep", "paper-ehdav", "--grid", "alpha=0:0.5:3", "--out", sweep).returncode == 0
    for path, column in ((summary, "mass_kg"), (sweep, "alpha")):
        table = eval(next(iter(snippets)), {"numpy": np, "path": str(path)})
        assert table.shape == (3,) and np.all(np.isfinite(table[column]))
    assert list(table["controllability_rank"]) == [10, 12, 12]


def test_the_readme_lists_every_public_error_class():
    from ionocraft import errors

    listed = README.split("Every error a user can cause raises", 1)[1].split("\n\n", 1)[0]
    classes = [name for name in errors.__all__ if isinstance(getattr(errors, name), type)]
    missing = [name for name in classes if f"{name}`" not in listed]
    assert not missing, f"README's list of errors lacks {missing}"
