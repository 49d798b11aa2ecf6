"""The results cache (ionocraft.io.cache) and the commands that read it: same output cold and warm.

Whole processes with their own IONOCRAFT_CACHE_DIR: the first run computes
(SymPy, SciPy) and keeps the results; the second prints the same bytes
without importing SymPy; a damaged file is computed again.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ionocraft.analysis.tilt import tilt_sweep
from ionocraft.io import cache
from ionocraft.io.cache import cache_path, cached_json, package_sources, vehicle_key
from ionocraft.model.vehicle import load_vehicle, preset_path

_SCRIPT = r"""
import contextlib, io, json, sys
from ionocraft.cli import main
outputs = []
for args in json.loads(sys.argv[1]):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(args)
    text = buf.getvalue()
    if args[0] == "lie":                       # its wall time is not a result
        record = json.loads(text)
        record.pop("seconds")
        text = json.dumps(record)
    outputs.append([code, text])
print(json.dumps({"outputs": outputs, "sympy": "sympy" in sys.modules, "scipy": "scipy" in sys.modules}))
"""

COMMANDS = [["analyze", "paper-ehdav", "--json"], ["analyze", "paper-ehdav"], ["paper"],
            ["lie", "paper-ehdav", "--json"], ["tilt", "paper-ehdav", "--json", "--range", "0:80*deg:21"]]


def _run(folder, commands):
    env = dict(os.environ, IONOCRAFT_CACHE_DIR=str(folder), PYTHONWARNINGS="ignore")
    out = subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(commands)], capture_output=True, text=True,
                         env=env, timeout=600, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_commands_print_the_same_with_a_cold_and_a_warm_cache_and_skip_sympy_when_warm(tmp_path):
    cold = _run(tmp_path, COMMANDS)
    kinds = sorted({p.name.rsplit("-", 1)[0] for p in tmp_path.iterdir()})
    assert kinds == ["jacobians-paper", "jacobians-rigid_body", "model-variables-paper", "paper-symbolic",
                     "rank-condition-paper", "tilt"]
    warm = _run(tmp_path, COMMANDS)
    assert cold["sympy"] and not warm["sympy"] and not warm["scipy"]
    for args, (code, text), (code2, text2) in zip(COMMANDS, cold["outputs"], warm["outputs"]):
        assert code == code2 == 0 and text == text2, args
    assert "rank drops iff alpha = 0" in cold["outputs"][1][1]


def test_a_damaged_cache_file_is_computed_again(tmp_path):
    commands = [["analyze", "paper-ehdav", "--json"], ["tilt", "paper-ehdav", "--json", "--range", "0:80*deg:11"]]
    first = _run(tmp_path, commands)
    files = sorted(tmp_path.iterdir())
    kept = {p.name: p.read_text() for p in files}
    for p in files:                                   # not JSON
        p.write_text('{"truncated": ')
    again = _run(tmp_path, commands)
    assert again["sympy"] and again["outputs"] == first["outputs"]
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == kept        # rewritten, the same content
    for p in files:                                   # JSON, but not the record (wrong shape)
        p.write_text(json.dumps({"rank_condition": 3, "acai": [1.0]}) if "jacobians" not in p.name else "[]")
    third = _run(tmp_path, commands)
    assert third["sympy"] and third["outputs"] == first["outputs"]
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == kept


# ---------------------------------------------------------------------- the helper itself

@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_cached_json_computes_once_and_returns_the_json_round_trip(folder):
    calls = []

    def compute():
        calls.append(1)
        return {"x": (1.0, float("nan"), -0.0, float("inf")), 2: "two"}

    first = cached_json("unit", ("k", 1), (), compute)
    second = cached_json("unit", ("k", 1), (), compute)
    assert len(calls) == 1 and len(list(folder.iterdir())) == 1
    assert json.dumps(first) == json.dumps(second) == '{"x": [1.0, NaN, -0.0, Infinity], "2": "two"}'
    cached_json("unit", ("k", 2), (), compute)                  # another key: another file
    assert len(calls) == 2 and len(list(folder.iterdir())) == 2


def test_cached_json_recomputes_damaged_or_invalid_records(folder):
    calls = []

    def compute():
        calls.append(1)
        return {"value": 7}

    def valid(r):
        return type(r["value"]) is int

    path = cache_path("unit", "k", ())
    assert cached_json("unit", "k", (), compute, valid=valid) == {"value": 7}
    for damage in ("", "{", "[1, 2]", '"text"', '{"value": "7"}', '{"other": 1}'):
        path.write_text(damage)
        assert cached_json("unit", "k", (), compute, valid=valid) == {"value": 7}
        assert json.loads(path.read_text()) == {"value": 7}
    assert len(calls) == 7


def test_the_key_holds_versions_sources_and_inputs(folder, tmp_path):
    src = tmp_path / "code.py"
    src.write_text("x = 1\n")
    a = cache_path("unit", "k", [src])
    assert a == cache_path("unit", "k", [src]) and a.parent == folder and a.name.startswith("unit-")
    assert cache_path("unit", "k", [src], label="paper").name.startswith("unit-paper-")
    assert a != cache_path("unit", "other", [src]) != cache_path("other", "k", [src])
    assert a != cache_path("unit", "k", [src], packages=("numpy", "scipy"))
    assert cache_path("unit", "k", [src], packages=("no-such-distribution",)) is None
    assert cache_path("unit", "k", [tmp_path / "missing.py"]) is None
    cache._file_bytes.cache_clear()
    src.write_text("x = 2\n")                          # changed code: another file
    assert cache_path("unit", "k", [src]) != a
    names = [os.path.basename(p) for p in package_sources("model", "analysis/paper.py")]
    assert "linearization.py" in names and "vehicle.py" in names and names[-1] == "paper.py"


def test_an_unwritable_cache_folder_means_no_cache_and_the_same_result(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder should be")
    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(blocked / "cache"))
    calls = []
    for _ in range(2):
        assert cached_json("unit", "k", (), lambda: calls.append(1) or [1, 2]) == [1, 2]
    assert len(calls) == 2


def test_vehicle_key_follows_what_the_result_depends_on(tmp_path):
    v = load_vehicle("paper-ehdav")
    other_alpha = v.with_parameters({"alpha": 0.1})
    assert vehicle_key(v, values=False) == vehicle_key(other_alpha, values=False)   # the symbolic route
    assert vehicle_key(v) != vehicle_key(other_alpha)
    assert vehicle_key(v, values=False) != vehicle_key(load_vehicle("berkeley-2018"), values=False)
    edited = tmp_path / "edited.toml"
    text = Path(preset_path("paper-ehdav")).read_text()
    edited.write_text(text.replace('direction = [0.0, "sin(alpha)", "cos(alpha)"]',
                                   'direction = [0.0, "-sin(alpha)", "cos(alpha)"]', 1))
    assert edited.read_text() != text
    assert vehicle_key(load_vehicle(edited), values=False) != vehicle_key(v, values=False)


def test_a_kept_tilt_sweep_is_the_computed_one(folder):
    v = load_vehicle("paper-ehdav", {"max_thrust": 0.4e-3})
    grid = np.radians(np.arange(0, 81, 4.0))

    def kept_sweeps():
        return sorted(p.name for p in folder.glob("tilt-*"))

    computed = tilt_sweep(v, grid, cache=False)
    assert not kept_sweeps()
    first = tilt_sweep(v, grid)
    kept = tilt_sweep(v, grid)
    assert len(kept_sweeps()) == 1
    for sweep in (first, kept):
        assert json.dumps(sweep.to_dict()) == json.dumps(computed.to_dict())
        assert sweep.text() == computed.text()
        for name in ("acai", "yaw_torque_min", "gramian_log_det", "controllability_rank", "hover_feasible"):
            got, want = getattr(sweep, name), getattr(computed, name)
            assert got.dtype == want.dtype and np.array_equal(got, want, equal_nan=got.dtype == float)
    tilt_sweep(v.with_parameters({"mass": 70e-6}), grid)             # another vehicle: another file
    tilt_sweep(v, grid, horizon=2.0)                                   # another option: another file
    assert len(kept_sweeps()) == 3
