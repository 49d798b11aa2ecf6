"""Linearization: eqs. 20/21 and 31/32 symbolically, exact Jacobians vs finite differences."""

from __future__ import annotations

import os

import numpy as np
import pytest
import sympy

from ionocraft.model.linearization import jacobians, linearize, symbolic_linearization
from ionocraft.model.states import STATE_NAMES
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle

m, l, J1, J2, J3, g = sympy.symbols("m l J1 J2 J3 g", positive=True)
C = sympy.Symbol("C", real=True)     # the coupling may have either sign
alpha = sympy.Symbol("alpha", real=True)


def paper_A():
    """The A of eqs. 20 and 31 (not printed in the paper): integrators plus
    x'' = g pitch and y'' = -g roll (see shared/notes/domain.md)."""
    a = sympy.zeros(12, 12)
    for i in range(0, 12, 2):
        a[i, i + 1] = 1
    a[1, 6] = g
    a[3, 8] = -g
    return a


def eq_21():
    z = [0, 0, 0, 0]
    return sympy.Matrix([
        z, z, z, z, z,
        [1 / m] * 4,
        z,
        [-l / J1, -l / J1, l / J1, l / J1],
        z,
        [-l / J2, l / J2, l / J2, -l / J2],
        z,
        [C / J3, -C / J3, C / J3, -C / J3],
    ])


def eq_32():
    s, c = sympy.sin(alpha), sympy.cos(alpha)
    z = [0, 0, 0, 0]
    return sympy.Matrix([
        z,                                   # printed with five entries in the paper: a typo
        [0, s / m, 0, -s / m],
        z,
        [s / m, 0, -s / m, 0],
        z,
        [c / m] * 4,
        z,
        [-l * c / J1, 0, l * c / J1, 0],
        z,
        [0, l * c / J2, 0, -l * c / J2],
        z,
        [l * s / J3, -l * s / J3, l * s / J3, -l * s / J3],
    ])


def same(a, b):
    return sympy.simplify(a - b) == sympy.zeros(*a.shape)


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_eq_20_21_quadcopter_symbolic(model):
    lin = symbolic_linearization(load_vehicle("paper-quadcopter"), model=model, damping="zero")
    assert same(lin.A, paper_A())
    assert same(lin.B, eq_21())
    assert all(sympy.simplify(h - m * g / 4) == 0 for h in lin.hover_thrust)   # eq. 19


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
def test_eq_31_32_ehdav_symbolic(model):
    lin = symbolic_linearization(load_vehicle("paper-ehdav"), model=model, damping="zero")
    assert same(lin.A, paper_A())
    assert same(lin.B, eq_32())
    assert all(sympy.simplify(h - m * g / (4 * sympy.cos(alpha))) == 0 for h in lin.hover_thrust)  # eq. 30


def test_symbolic_damping_enters_A():
    lin = symbolic_linearization(load_vehicle("paper-ehdav"), damping="symbolic")
    bx = lin.symbols["B_x"]
    assert sympy.simplify(lin.A[1, 1] + bx / m) == 0
    assert sympy.simplify(lin.A[11, 11] + lin.symbols["B_yaw"] / J3) == 0


def test_symbolic_matches_numeric():
    v = load_vehicle("paper-ehdav")
    lin = symbolic_linearization(v, damping="vehicle")
    subs = {lin.symbols[n]: p.value for n, p in v.parameters.items()}
    a_num, b_num = jacobians(v)
    np.testing.assert_allclose(np.array(lin.A.subs(subs), dtype=float), a_num, atol=1e-9)
    np.testing.assert_allclose(np.array(lin.B.subs(subs), dtype=float), b_num, rtol=1e-12)


def finite_difference(v, x, u, model, h=1e-6):
    from ionocraft.model.dynamics import vehicle_derivative

    a = np.zeros((12, 12))
    b = np.zeros((12, v.n_thrusters))
    for i in range(12):
        dx = np.zeros(12)
        dx[i] = h
        a[:, i] = (vehicle_derivative(v, x + dx, u, model) - vehicle_derivative(v, x - dx, u, model)) / (2 * h)
    for j in range(v.n_thrusters):
        du = np.zeros(v.n_thrusters)
        du[j] = h * 1e-3
        b[:, j] = (vehicle_derivative(v, x, u + du, model) - vehicle_derivative(v, x, u - du, model)) / (2 * h * 1e-3)
    return a, b


@pytest.mark.parametrize("model", ["paper", "rigid_body"])
@pytest.mark.parametrize("preset", ["paper-quadcopter", "paper-ehdav"])
def test_exact_jacobians_match_finite_differences(model, preset):
    rng = np.random.default_rng(3)
    v = load_vehicle(preset, {"J1": 1e-5, "J2": 2e-5, "J3": 3e-5} if preset == "paper-ehdav" else None)
    u0 = hover_trim(v).thrust
    for _ in range(3):
        x = rng.normal(size=12) * 0.5
        u = u0 * (1 + 0.2 * rng.normal(size=v.n_thrusters))
        a, b = jacobians(v, x, u, model)
        a_fd, b_fd = finite_difference(v, x, u, model)
        np.testing.assert_allclose(a, a_fd, rtol=1e-5, atol=1e-5 * np.abs(a_fd).max())
        np.testing.assert_allclose(b, b_fd, rtol=1e-5, atol=1e-6 * np.abs(b_fd).max())


def test_jacobians_batched():
    v = load_vehicle("paper-ehdav")
    rng = np.random.default_rng(5)
    x = rng.normal(size=(4, 12)) * 0.3
    u = np.tile(hover_trim(v).thrust, (4, 1))
    a, b = jacobians(v, x, u, "rigid_body")
    assert a.shape == (4, 12, 12) and b.shape == (4, 12, 4)
    a1, b1 = jacobians(v, x[2], u[2], "rigid_body")
    np.testing.assert_allclose(a[2], a1)
    np.testing.assert_allclose(b[2], b1)


def test_rigid_body_and_paper_same_at_hover(hexacopter_path):
    for v in (load_vehicle("paper-ehdav"), load_vehicle("paper-quadcopter"), load_vehicle(hexacopter_path)):
        a1, b1 = jacobians(v, model="paper")
        a2, b2 = jacobians(v, model="rigid_body")
        np.testing.assert_allclose(a1, a2, atol=1e-9)
        np.testing.assert_allclose(b1, b2, rtol=1e-12)


def test_statespace_has_names():
    sys = linearize(load_vehicle("paper-ehdav"))
    assert list(sys.state_labels) == list(STATE_NAMES)
    assert list(sys.input_labels) == ["thrust_1", "thrust_2", "thrust_3", "thrust_4"]
    assert sys.A.shape == (12, 12)


@pytest.mark.parametrize("preset", ["paper-ehdav", "berkeley-2018"])
def test_rigid_body_hover_keeps_structural_zeros_for_flat_vehicles(preset):
    """Balanced hover thrusts leave a ~1e-20 N m torque residue; it must not couple roll to yaw."""
    from ionocraft.analysis.linear_controllability import controllability

    v = load_vehicle(preset, {"alpha": 0})
    a, b = jacobians(v, model="rigid_body")
    assert a[11, 8] == 0.0 and a[11, 6] == 0.0
    assert controllability(a, b).uncontrollable_states == ["yaw", "yaw_dot"]


_JACOBIANS_SCRIPT = """
import json, sys
import numpy as np
from ionocraft.model.linearization import jacobians
from ionocraft.model.vehicle import load_vehicle
out = {}
for model in ("paper", "rigid_body"):
    a, b = jacobians(load_vehicle("berkeley-2018", {"alpha": 0.3}), np.linspace(-0.3, 0.3, 12), [1e-4, 2e-4, 3e-4, 4e-4],
                     model=model)
    out[model] = [a.tolist(), b.tolist()]
print(json.dumps({"jacobians": out, "sympy": "sympy" in sys.modules}))
"""


def _jacobians_in_process(cache):
    import json
    import os
    import subprocess
    import sys

    env = dict(os.environ, IONOCRAFT_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", _JACOBIANS_SCRIPT], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.slow
def test_compiled_jacobians_are_kept_between_runs_and_give_the_same_bits(tmp_path):
    """The second process runs the stored SymPy-generated code without importing SymPy: identical A and B."""
    import json

    first = _jacobians_in_process(tmp_path)
    files = sorted(p.name for p in tmp_path.iterdir())
    assert len(files) == 2 and all(f.startswith("jacobians-") and f.endswith(".json") for f in files)
    second = _jacobians_in_process(tmp_path)
    assert first["sympy"] and not second["sympy"]
    assert second["jacobians"] == first["jacobians"]            # bit for bit (JSON round-trips doubles exactly)
    for f in tmp_path.iterdir():                                # a damaged file is derived again, not trusted
        f.write_text('{"not": "a record"')
    third = _jacobians_in_process(tmp_path)
    assert third["sympy"] and third["jacobians"] == first["jacobians"]
    for f in tmp_path.iterdir():                                # valid JSON of the wrong shape: derived again too
        f.write_text(json.dumps([json.loads(f.read_text())[0]]))
    fourth = _jacobians_in_process(tmp_path)
    assert fourth["sympy"] and fourth["jacobians"] == first["jacobians"]


@pytest.mark.slow
def test_compiled_jacobians_work_without_a_writable_cache(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder should be")
    result = _jacobians_in_process(blocked / "cache")
    assert result["sympy"] and result["jacobians"] == _jacobians_in_process(tmp_path / "ok")["jacobians"]


def test_the_hover_linearization_exports_to_matlab(tmp_path, cli):
    """ionocraft analyze --mat: scipy.io.loadmat reads back A, B, the hover point, names and units exactly."""
    import json

    from scipy.io import loadmat

    from ionocraft.analysis.summary import analyze

    path = tmp_path / "hover.mat"
    res = cli("analyze", "paper-ehdav", "--set", "alpha=0", "--no-symbolic", "--mat", str(path), "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["mat"] == str(path)
    m = loadmat(str(path))
    ref = analyze(load_vehicle("paper-ehdav", {"alpha": 0.0}), symbolic=False)
    np.testing.assert_array_equal(m["A"], ref.A)
    np.testing.assert_array_equal(m["B"], ref.B)
    np.testing.assert_array_equal(m["u_hover"].ravel(), ref.trim.thrust)
    assert [str(c[0][0]) for c in m["state_names"]] == list(STATE_NAMES)
    assert [str(c[0][0]) for c in m["input_units"]] == ["N"] * 4
    assert int(m["controllability_rank"][0, 0]) == 10
    assert [str(c[0][0]) for c in m["uncontrollable_states"]] == ["yaw", "yaw_dot"]
    assert json.loads(str(m["provenance"][0]))["vehicle"]["name"] == "paper-ehdav"
    bad = cli("analyze", "paper-ehdav", "--mat", str(tmp_path / "x.txt"))
    assert bad.returncode == 2 and ".mat" in bad.stderr and not (tmp_path / "x.txt").exists()


OCTAVE = "/usr/bin/octave-cli"


@pytest.mark.skipif(not os.path.exists(OCTAVE), reason=f"{OCTAVE} not installed (Debian package 'octave'; "
                    ".ci/run installs it)")
def test_octave_reads_the_matlab_export(tmp_path, cli):
    """GNU Octave (MATLAB's file format, another reader than SciPy) loads --mat: A and B to the bit (hex of
    every double), the names as cell arrays of strings, the rank, and the rank of A computed there."""
    import subprocess

    from ionocraft.analysis.summary import analyze

    path = tmp_path / "hover.mat"
    assert cli("analyze", "paper-ehdav", "--no-symbolic", "--mat", str(path)).returncode == 0
    script = (f"s = load('{path}'); printf('%s\\n', num2hex(s.A(:))'); printf('#\\n'); "
              "printf('%s\\n', num2hex(s.B(:))'); printf('#\\n'); printf('%s\\n', s.state_names{:}); printf('#\\n'); "
              "printf('%s\\n', s.input_units{:}); printf('#\\n'); printf('%d %d\\n', s.controllability_rank, rank(s.A));")
    res = subprocess.run([OCTAVE, "--no-gui", "--quiet", "--no-window-system", "--eval", script],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    a_hex, b_hex, names, units, ranks = res.stdout.split("#\n")
    ref = analyze(load_vehicle("paper-ehdav"), symbolic=False)

    def doubles(text, shape):
        raw = b"".join(bytes.fromhex(h) for h in text.split())
        return np.frombuffer(raw, dtype=">f8").reshape(shape[::-1]).T      # Octave's column order

    np.testing.assert_array_equal(doubles(a_hex, ref.A.shape), ref.A)
    np.testing.assert_array_equal(doubles(b_hex, ref.B.shape), ref.B)
    assert names.split() == list(STATE_NAMES) and units.split() == ["N"] * 4
    assert ranks.split() == ["12", str(np.linalg.matrix_rank(ref.A))]
