"""The package as users get it: ``python -m build`` makes a wheel and an sdist, and the wheel, installed
into a fresh virtual environment, runs ``ionocraft paper`` and a preset (presets and templates inside)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dist(tmp_path_factory):
    """Wheel and sdist built from a copy of the sources (the checkout gets no build/ or egg-info)."""
    pytest.importorskip("build")
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        if (ROOT / name).exists():
            shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "src", src / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    out = tmp_path_factory.mktemp("dist")
    res = subprocess.run([sys.executable, "-m", "build", "--no-isolation", "--wheel", "--sdist", "--outdir", str(out),
                          str(src)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    wheels, sdists = sorted(out.glob("*.whl")), sorted(out.glob("*.tar.gz"))
    assert len(wheels) == 1 and len(sdists) == 1, list(out.iterdir())
    return wheels[0], sdists[0]


def test_the_wheel_and_sdist_hold_the_presets_and_templates(dist):
    wheel, sdist = dist
    names = zipfile.ZipFile(wheel).namelist()
    for preset in ("paper-ehdav", "paper-quadcopter", "berkeley-2018", "uw-2020"):
        assert f"ionocraft/presets/{preset}.toml" in names
    assert any(n.startswith("ionocraft/report/templates/") and n.endswith(".j2") for n in names)
    assert any(n.endswith("entry_points.txt") for n in names)
    members = tarfile.open(sdist).getnames()
    assert any(m.endswith("src/ionocraft/presets/paper-ehdav.toml") for m in members)
    assert any(m.endswith("pyproject.toml") for m in members)


def test_the_wheel_installed_in_a_fresh_venv_runs_the_paper_and_a_preset(dist, tmp_path, cli):
    """A new venv with the wheel installed by pip (no index, no dependencies fetched: they are reached
    through a path file pointing at this environment's site-packages, without its own path files, so
    the editable checkout is not on the path) runs the console script."""
    wheel, _ = dist
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index",
                          "--quiet", str(wheel)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    script = env_dir / ("Scripts/ionocraft.exe" if os.name == "nt" else "bin/ionocraft")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(py), "-c", "import ionocraft; print(ionocraft.__file__)"], capture_output=True,
                           text=True, env=env, cwd=tmp_path, check=True).stdout.strip()
    assert Path(where).is_relative_to(site), where             # the wheel's copy, not the checkout
    paper = subprocess.run([str(script), "paper"], capture_output=True, text=True, env=env, cwd=tmp_path,
                           timeout=300)
    assert paper.returncode == 0, paper.stderr[-3000:]
    assert "rank" in paper.stdout.lower()
    preset = subprocess.run([str(script), "analyze", "uw-2020", "--json"], capture_output=True, text=True, env=env,
                            cwd=tmp_path, timeout=300)
    assert preset.returncode == 0, preset.stderr[-2000:]
    here = json.loads(cli("analyze", "uw-2020", "--json").stdout)         # the checkout's answer
    got = json.loads(preset.stdout)
    assert got["vehicle"] == "uw-2020" and got["controllability_rank"] == here["controllability_rank"]
    assert got["hover_thrust"] == here["hover_thrust"]
