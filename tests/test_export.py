"""Vehicle files written back from presets and files (``ionocraft presets NAME --set ... --export FILE``)."""

from __future__ import annotations

import json
import pathlib
import tomllib

import numpy as np
import pytest

from ionocraft.errors import ParameterError
from ionocraft.model.export import export_vehicle_file, vehicle_file_text
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import available_presets, load_vehicle, preset_path

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"
FILES = [*available_presets(), *sorted(str(p) for p in EXAMPLES.glob("*.toml"))]


def _changed_value(vehicle):
    """A new value for the vehicle's first plain parameter, inside its range."""
    for name, p in vehicle.parameters.items():
        if p.expression is None and np.isfinite(p.value) and p.value != 0:
            new = p.value * 1.1
            if (p.upper is None or new < p.upper) and (p.lower is None or new > p.lower):
                return name, new
    raise AssertionError("no parameter to change")


@pytest.mark.parametrize("name", FILES)
def test_every_preset_and_example_round_trips_with_an_override(tmp_path, name):
    base = load_vehicle(name)
    param, value = _changed_value(base)
    out = tmp_path / "v.toml"
    done = export_vehicle_file(name, out, {param: repr(value)})
    back, want = load_vehicle(str(out)), base.with_parameters({param: value})
    assert done["changed"] == {param: (base.parameters[param].value, value)}
    assert back.parameter_values == want.parameter_values
    np.testing.assert_array_equal(back.allocation_matrix(), want.allocation_matrix())
    np.testing.assert_array_equal(back.thrust_limits, want.thrust_limits)
    assert (back.mass, tuple(back.inertia)) == (want.mass, tuple(want.inertia))
    text = out.read_text()
    original = preset_path(name).read_text() if name in available_presets() else pathlib.Path(name).read_text()
    # every comment line of the original is kept; the file starts with its provenance
    comments = [line for line in original.splitlines() if line.lstrip().startswith("#")]
    assert all(c in text.splitlines() for c in comments)
    record = json.loads(text.split("# ionocraft provenance: ", 1)[1].splitlines()[0])
    assert record["kind"] == "vehicle file" and record["settings"]["changed"][param]["now"] == value
    if base.parameters[param].source:
        assert back.parameters[param].source.startswith(f"set by --set {param}=")
    if "mass" not in base.parameters or base.parameters["mass"].expression is None:
        try:
            assert hover_trim(back).thrust.tolist() == hover_trim(want).thrust.tolist()
        except Exception as exc:      # a vehicle that cannot hover cannot, either way
            with pytest.raises(type(exc)):
                hover_trim(want)


def test_a_derived_parameter_set_becomes_a_number_and_the_rest_follow():
    path = str(EXAMPLES / "berkeley-battery.toml")
    text, vehicle, changed = vehicle_file_text(path, {"battery_mass": "120e-6"})
    spec = tomllib.loads(text)
    assert spec["parameters"]["mass"]["value"] == "airframe_mass + supply_mass + battery_mass"   # still derived
    assert vehicle.mass == pytest.approx(load_vehicle(path, {"battery_mass": "120e-6"}).mass, rel=0, abs=0)
    text, vehicle, changed = vehicle_file_text(path, {"mass": "1e-4"})
    assert tomllib.loads(text)["parameters"]["mass"]["value"] == 1e-4
    assert "was airframe_mass + supply_mass + battery_mass" in tomllib.loads(text)["parameters"]["mass"]["source"]
    _, same, none = vehicle_file_text("paper-ehdav")
    assert none == {} and same.parameter_values == load_vehicle("paper-ehdav").parameter_values


def test_top_level_numbers_are_written_in_place(tmp_path):
    text, vehicle, changed = vehicle_file_text(str(EXAMPLES / "hexacopter.toml"), {"mass": "2.0", "gravity": "9.8"})
    assert changed == {"mass": (1.5, 2.0), "gravity": (9.81, 9.8)}
    spec = tomllib.loads(text)
    assert (spec["mass"], spec["gravity"]) == (2.0, 9.8) and "# set by --set mass=2.0 (was 1.5)" in text


def test_cli_export_and_its_errors(tmp_path, cli):
    out = tmp_path / "sub" / "e.toml"
    res = cli("presets", "berkeley-2018", "--set", "alpha=pi/8", "--export", out, "--json")
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout)
    assert d["changed"]["alpha"]["now"] == pytest.approx(np.pi / 8, rel=1e-15) and out.exists()
    assert load_vehicle(str(out)).parameters["alpha"].value == load_vehicle("berkeley-2018",
                                                                            {"alpha": "pi/8"}).parameters["alpha"].value
    bad = tmp_path / "bad.toml"
    for args, message in [(("--set", "alpha=1", "--export", bad), "need a preset name"),
                          (("paper-ehdav", "--set", "alpha=1"), "--set needs --export"),
                          (("paper-ehdav", "--set", "alpha=9", "--export", bad), "out of range"),
                          (("paper-ehdav", "--set", "beta=1", "--export", bad), "unknown parameter 'beta'"),
                          (("paper-ehdav", "--set", "alpha=__import__", "--export", bad), "alpha"),
                          (("paper-ehdav", "--export", tmp_path / "x.csv"), "use .toml"),
                          (("nope", "--export", bad), "unknown vehicle 'nope'")]:
        res = cli("presets", *args)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and message in res.stderr, res.stderr
        assert not bad.exists() and "Traceback" not in res.stderr


def test_a_vehicle_not_from_a_file_is_refused():
    from dataclasses import replace

    with pytest.raises(ParameterError, match="not loaded from a preset or a file"):
        vehicle_file_text(replace(load_vehicle("paper-ehdav"), source=None))


# ----------------------------------------------------------------------------- PX4

_PX4_QUAD_X = """
name = "px4-generic-quad-x"
mass = 1.0
inertia = [0.01, 0.01, 0.02]
# PX4's generic quadrotor X (docs: airframe file example; 4001_quad_x): rotor 0 front right and 1 rear
# left spin counter-clockwise seen from above (KM +0.05), 2 front left and 3 rear right clockwise (KM -0.05).
# Written in our front-left-up frame: front right is y < 0; a counter-clockwise rotor's reaction torque on
# the body is clockwise seen from above, about -z (k = -0.05).
[[thruster]]
position = [0.15, -0.15, 0.0]
direction = [0.0, 0.0, 1.0]
reaction_torque = -0.05
max_thrust = 6.5
[[thruster]]
position = [-0.15, 0.15, 0.0]
direction = [0.0, 0.0, 1.0]
reaction_torque = -0.05
max_thrust = 6.5
[[thruster]]
position = [0.15, 0.15, 0.0]
direction = [0.0, 0.0, 1.0]
reaction_torque = 0.05
max_thrust = 6.5
[[thruster]]
position = [-0.15, -0.15, 0.0]
direction = [0.0, 0.0, 1.0]
reaction_torque = 0.05
max_thrust = 6.5
"""

#: PX4's documented generic quad X (``param set-default`` lines of its airframe file example; CT 6.5 and
#: KM 0.05 are PX4's defaults)
_PX4_DOCUMENTED = {"CA_ROTOR_COUNT": 4,
                   "CA_ROTOR0_PX": 0.15, "CA_ROTOR0_PY": 0.15, "CA_ROTOR0_KM": 0.05,
                   "CA_ROTOR1_PX": -0.15, "CA_ROTOR1_PY": -0.15, "CA_ROTOR1_KM": 0.05,
                   "CA_ROTOR2_PX": 0.15, "CA_ROTOR2_PY": -0.15, "CA_ROTOR2_KM": -0.05,
                   "CA_ROTOR3_PX": -0.15, "CA_ROTOR3_PY": 0.15, "CA_ROTOR3_KM": -0.05}


def test_px4_parameters_of_px4s_own_quad_x_are_its_documented_ones(tmp_path, cli):
    from ionocraft.model.export import read_px4_params

    path = tmp_path / "quadx.toml"
    path.write_text(_PX4_QUAD_X)
    res = cli("presets", path, "--px4", tmp_path / "q.params")
    assert res.returncode == 0, res.stderr
    params = read_px4_params(tmp_path / "q.params")
    for name, want in _PX4_DOCUMENTED.items():
        assert params[name] == pytest.approx(want, rel=1e-7, abs=1e-12), name
    assert all(params[f"CA_ROTOR{i}_AZ"] == -1.0 and params[f"CA_ROTOR{i}_CT"] == 6.5 for i in range(4))
    assert params["CA_AIRFRAME"] == 0 and params["CA_R_REV"] == 0


@pytest.mark.parametrize("name", ["paper-quadcopter", "paper-ehdav", "berkeley-2018",
                                  str(EXAMPLES / "hexacopter.toml")])
def test_px4s_effectiveness_of_the_exported_parameters_is_our_allocation_in_its_frame(tmp_path, cli, name):
    """PX4's effectiveness (thrust CT axis, moment CT p x axis - CT KM axis, FRD) computed from the written
    file = our allocation matrix times max_thrust, rotated by the half turn about x (FLU -> FRD)."""
    from ionocraft.model.export import px4_effectiveness, read_px4_params

    res = cli("presets", name, "--set", "alpha=0.35" if "alpha" in load_vehicle(name).parameters else
              "mass=" + repr(load_vehicle(name).mass), "--px4", tmp_path / "v.params")
    assert res.returncode == 0, res.stderr
    v = load_vehicle(name, {"alpha": "0.35"} if "alpha" in load_vehicle(name).parameters else None)
    got = px4_effectiveness(read_px4_params(tmp_path / "v.params"))
    ours = v.allocation_matrix() * v.thrust_limits[:, 1]
    t = np.diag([1.0, -1.0, -1.0])
    want = np.vstack([t @ ours[3:], t @ ours[:3]])
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-7 * np.abs(want).max())
    text = (tmp_path / "v.params").read_text()
    record = json.loads(text.split("# ionocraft provenance: ", 1)[1].splitlines()[0])
    assert record["kind"] == "px4 parameters"


def test_px4_refusals(tmp_path, cli):
    many = tmp_path / "many.toml"
    rotors = "".join(f"[[thruster]]\nposition = [{np.cos(a):.6f}, {np.sin(a):.6f}, 0.0]\ndirection = [0, 0, 1]\n"
                     f"reaction_torque = {0.02 * (-1) ** k}\nmax_thrust = 2.0\n"
                     for k, a in enumerate(np.linspace(0, 2 * np.pi, 14, endpoint=False)))
    many.write_text(f'name = "many"\nmass = 1.0\ninertia = [0.1, 0.1, 0.2]\n{rotors}')
    out = tmp_path / "m.params"
    res = cli("presets", many, "--px4", out, "--export", tmp_path / "m.toml")
    assert res.returncode == 2 and "at most 12 rotors" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not out.exists() and not (tmp_path / "m.toml").exists()


def test_plain_entries_of_the_parameters_table_number_or_expression(tmp_path):
    path = tmp_path / "hx.toml"
    path.write_text((EXAMPLES / "hexacopter.toml").read_text().replace(
        "[parameters]", '[parameters]\nspare = "arm + 0.06"\nplain = 0.3', 1))
    text, _, changed = vehicle_file_text(str(path), {"spare": "0.5", "plain": "0.4"})
    assert changed == {"spare": (pytest.approx(0.34), 0.5), "plain": (0.3, 0.4)}
    assert "spare = 0.5  # set by --set spare=0.5 (was arm + 0.06)" in text
    assert "plain = 0.4  # set by --set plain=0.4 (was 0.3)" in text


def test_px4_quad_x_order_and_spin_are_said_and_px4s_order_is_offered(tmp_path, cli):
    """paper-quadcopter's rotors are numbered front right, front left, rear left, rear right and spin as the
    mirror of PX4's stock Quad X (1 front right CCW, 2 rear left CCW, 3 front left CW, 4 rear right CW): the file,
    stderr and the JSON say so; --px4-order px4 renumbers (1 -> 1, 2 -> 3, 3 -> 2, 4 -> 4); the default output's
    parameters are unchanged."""
    from ionocraft.model.export import (
        px4_effectiveness,
        px4_parameters,
        px4_params_text,
        px4_quad_x_mapping,
        read_px4_params,
    )

    quad = load_vehicle("paper-quadcopter")
    mapping = px4_quad_x_mapping(quad)
    assert mapping["quad_x"] and mapping["px4_motor"] == [1, 3, 2, 4] and mapping["spin"] == "mirrored"
    assert not mapping["same_order"]
    default, px4 = tmp_path / "q.params", tmp_path / "q-px4.params"
    res = cli("presets", "paper-quadcopter", "--px4", default)
    assert res.returncode == 0 and "note: PX4 Quad X: our thrusters: 1 front right, 2 front left" in res.stderr
    assert "our thruster 2 -> PX4 motor 3" in res.stderr and "--set C=-0.0033913" in res.stderr
    text = default.read_text()
    assert "# PX4 Quad X: spin: every rotor turns opposite to PX4's stock Quad X" in text
    ours = read_px4_params(default)
    assert ours == {n: (v if k == 6 else float(f"{v:.9g}")) for n, v, k in px4_parameters(quad)}    # as before
    assert [line for line in text.splitlines() if not line.startswith("#")] == [
        line for line in px4_params_text(quad).splitlines() if not line.startswith("#")]
    res = cli("presets", "paper-quadcopter", "--px4", px4, "--px4-order", "px4", "--json")
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["px4_order"] == "px4" and report["px4_quad_x"]["px4_motor"] == [1, 3, 2, 4]
    got = read_px4_params(px4)
    for ours_n, motor in enumerate([1, 3, 2, 4]):
        for field in ("PX", "PY", "PZ", "AX", "AY", "AZ", "CT", "KM"):
            assert got[f"CA_ROTOR{motor - 1}_{field}"] == ours[f"CA_ROTOR{ours_n}_{field}"]
    assert [np.sign(got[f"CA_ROTOR{i}_PX"]) for i in range(4)] == [1, -1, 1, -1]          # PX4's places
    assert [np.sign(got[f"CA_ROTOR{i}_PY"]) for i in range(4)] == [1, -1, -1, 1]
    assert [np.sign(got[f"CA_ROTOR{i}_KM"]) for i in range(4)] == [-1, -1, 1, 1]          # mirrored spin
    np.testing.assert_allclose(px4_effectiveness(got)[:, [0, 2, 1, 3]], px4_effectiveness(ours), rtol=1e-7)
    mirrored = px4_quad_x_mapping(load_vehicle("paper-quadcopter", {"C": -3.3913e-3}))
    assert mirrored["spin"] == "px4"
    path = tmp_path / "quadx.toml"
    path.write_text(_PX4_QUAD_X)
    stock = px4_quad_x_mapping(load_vehicle(str(path)))
    assert stock["same_order"] and stock["spin"] == "px4"
    assert px4_quad_x_mapping(load_vehicle("berkeley-2018"))["spin"] == "none"
    res = cli("presets", "paper-ehdav", "--px4", tmp_path / "e.params", "--px4-order", "px4")
    assert res.returncode == 2 and "needs a quad X" in res.stderr and not (tmp_path / "e.params").exists()
    res = cli("presets", "paper-quadcopter", "--px4-order", "px4")
    assert res.returncode == 2 and "--px4-order goes with --px4" in res.stderr
