"""Vehicle files, presets, parameters and the allocation matrix."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from ionocraft.errors import IonocraftError, ParameterError, VehicleError, VehicleFileError
from ionocraft.model.expressions import evaluate
from ionocraft.model.vehicle import (
    INERTIA_RTOL,
    available_presets,
    inertia_triangle_violations,
    load_vehicle,
    parse_assignments,
    vehicle_from_spec,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]


def minimal_spec(**extra):
    spec = {
        "name": "test",
        "mass": 1.0,
        "inertia": [0.01, 0.01, 0.02],
        "thruster": [{"position": [0.1, 0, 0], "direction": [0, 0, 1], "max_thrust": 10.0}],
    }
    spec.update(extra)
    return spec


def test_presets_listed():
    assert {"paper-quadcopter", "paper-ehdav"} <= set(available_presets())


def test_ehdav_allocation_matches_eqs_23_and_26_to_28():
    alpha, l = 0.3, 0.01
    v = load_vehicle("paper-ehdav", {"alpha": alpha, "arm": l})
    s, c = math.sin(alpha), math.cos(alpha)
    expected = np.array([
        [0, s, 0, -s],                      # force x: F2x - F4x (eq. 23)
        [s, 0, -s, 0],                      # force y: F1y - F3y
        [c, c, c, c],                       # force z
        [0, l * c, 0, -l * c],              # roll torque (eq. 27)
        [-l * c, 0, l * c, 0],              # pitch torque (eq. 26)
        [l * s, -l * s, l * s, -l * s],     # yaw torque (eq. 28)
    ])
    np.testing.assert_allclose(v.allocation_matrix(), expected, atol=1e-15)


def test_quadcopter_allocation_matches_eqs_14_to_17():
    v = load_vehicle("paper-quadcopter", {"arm": 0.2, "C": 0.01})
    l, C = 0.2, 0.01
    alloc = v.allocation_matrix()
    np.testing.assert_allclose(alloc[2], [1, 1, 1, 1])
    np.testing.assert_allclose(alloc[4], l * np.array([-1, -1, 1, 1]))    # eq. 15
    np.testing.assert_allclose(alloc[3], l * np.array([-1, 1, 1, -1]))    # eq. 16
    np.testing.assert_allclose(alloc[5], C * np.array([1, -1, 1, -1]))    # eq. 17
    np.testing.assert_allclose(alloc[:2], 0)


def test_preset_parameters_override_and_keep_sources():
    v = load_vehicle("paper-ehdav")
    assert set(v.parameters) >= {"alpha", "mass", "arm", "J1", "J2", "J3"}
    assert v.parameters["mass"].source
    w = v.with_parameters(alpha=0.1, J1=1e-9)
    assert w.parameters["alpha"].value == 0.1
    assert w.inertia[1] == 1e-9          # J1 is about body y (pitch)
    assert v.parameters["alpha"].value == 0.3   # original unchanged
    q = load_vehicle("paper-quadcopter", {"C": 0, "mass": 0.05, "arm": 0.04, "J3": 2.8e-5})
    assert q.mass == 0.05 and q.inertia[2] == 2.8e-5
    assert np.all(q.allocation_matrix()[5] == 0)


def test_override_expressions():
    v = load_vehicle("paper-ehdav", {"alpha": "10*deg"})
    assert v.parameters["alpha"].value == pytest.approx(math.radians(10))
    v = load_vehicle("paper-ehdav", {"alpha": "pi/12"})
    assert v.parameters["alpha"].value == pytest.approx(math.pi / 12)


def test_directions_normalized(tmp_path):
    spec = minimal_spec()
    spec["thruster"][0]["direction"] = [0, 3, 4]
    v = vehicle_from_spec(spec)
    np.testing.assert_allclose(v.thrusters[0].direction, [0, 0.6, 0.8])


def test_user_toml_hexacopter(hexacopter_path):
    v = load_vehicle(hexacopter_path)
    assert v.n_thrusters == 6
    alloc = v.allocation_matrix()
    np.testing.assert_allclose(alloc[:3].sum(axis=1), [0, 0, 6])
    np.testing.assert_allclose(alloc[3:].sum(axis=1), 0, atol=1e-12)
    # implicit parameters from numeric top-level fields
    assert load_vehicle(hexacopter_path, {"mass": 2.0}).mass == 2.0


@pytest.mark.parametrize("overrides, pattern", [
    ({"beta": 1}, "unknown parameter 'beta'.*alpha"),
    ({"alpha": "abc"}, "not a number"),
    ({"alpha": "__import__('os')"}, "not a number"),
    ({"alpha": 1.6}, "out of range"),
    ({"alpha": -math.pi / 2}, "out of range"),
    ({"mass": -1}, "must be > 0"),
    ({"mass": 0}, "must be > 0"),
    ({"J3": 0}, "must be > 0"),
])
def test_bad_overrides(overrides, pattern):
    with pytest.raises(ParameterError, match=pattern):
        load_vehicle("paper-ehdav", overrides)


@pytest.mark.parametrize("mutate, error, pattern", [
    (lambda s: s.update(mass=-1.0), ParameterError, "mass = -1 kg is out of range: it must be > 0"),
    (lambda s: s.update(mass="-1.0"), VehicleError, "mass must be > 0"),
    (lambda s: s.update(inertia=[0.01, 0, 0.02]), VehicleError, "inertia about pitch y must be > 0"),
    (lambda s: s.update(inertia=[0.01, 0.02]), VehicleFileError, "list of 3"),
    (lambda s: s["thruster"][0].update(direction=[0, 0, 0]), VehicleError, "zero length"),
    (lambda s: s["thruster"][0].update(min_thrust=5.0, max_thrust=1.0), VehicleError, "below min_thrust"),
    (lambda s: s.pop("thruster"), VehicleFileError, "at least one thruster"),
    (lambda s: s.pop("mass"), VehicleFileError, "no 'mass'"),
    (lambda s: s["thruster"][0].update(position="x"), VehicleFileError, "list of 3"),
    (lambda s: s.update(damping={"x": 1, "w": 2}), VehicleFileError,
     r"\[damping\]: unknown key 'w'; allowed: x, y, z, roll, pitch, yaw"),
    (lambda s: s.update(damping={"x": -1}), VehicleError, "damping x must be >= 0"),
    (lambda s: s["thruster"][0].update(max_thrust="open('x')"), VehicleFileError, "not plain arithmetic|unknown function"),
])
def test_bad_specs(mutate, error, pattern):
    spec = minimal_spec()
    mutate(spec)
    with pytest.raises(error, match=pattern):
        vehicle_from_spec(spec)


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(VehicleFileError, match="not found"):
        load_vehicle(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("mass = [1,\n")
    with pytest.raises(VehicleFileError, match="not valid TOML"):
        load_vehicle(bad)
    with pytest.raises(VehicleFileError, match="unknown vehicle 'nonsense'.*paper-ehdav"):
        load_vehicle("nonsense")


def test_parse_assignments():
    assert parse_assignments(["a=1", "b = 2e-3"]) == {"a": "1", "b": "2e-3"}
    for bad in (["a"], ["=1"], ["a="]):
        with pytest.raises(ParameterError, match="NAME=VALUE"):
            parse_assignments(bad)


def test_a_parameter_given_twice_is_refused():
    with pytest.raises(ParameterError, match=r"^--set alpha given twice \(0.1, 0.2\): give each parameter once$"):
        parse_assignments(["alpha=0.1", "mass=1e-4", "alpha = 0.2"])
    with pytest.raises(ParameterError, match=r"^--state x given twice \(1, 1\): give each state once$"):
        parse_assignments(["x=1", "x=1"], option="--state")       # the same value twice too: give it once


# ----------------------------------------------------------------------------- unknown keys

_ELECTRICAL = {"gap": 500e-6, "onset_voltage": 1640.0, "townsend_C": 5.2e-10, "max_voltage": 2100.0}


def _misspelt(table, bad, value):
    """A minimal spec (with a [[thruster]] 2) whose `table` holds the misspelt key `bad`."""
    spec = minimal_spec()
    spec["thruster"].append({"position": [-0.1, 0, 0], "direction": [0, 0, 1], "max_thrust": 10.0})
    where = {"top level": spec, "thruster 2": spec["thruster"][1]}
    if table == "parameter 'arm'":
        spec["parameters"] = {"arm": {"value": 0.1, "unit": "m"}}
        where[table] = spec["parameters"]["arm"]
    elif table == "thruster 2 electrical":
        spec["thruster"][1]["electrical"] = dict(_ELECTRICAL)
        where[table] = spec["thruster"][1]["electrical"]
    elif table.startswith("["):
        key = table[1:-1]
        spec[key] = dict(_ELECTRICAL) if key == "electrical" else {"source": "assumption"}
        where[table] = spec[key]
    where[table][bad] = value
    return spec


@pytest.mark.parametrize("table, bad, good", [
    ("top level", "gravty", "gravity"),
    ("thruster 2", "max_thust", "max_thrust"),
    ("parameter 'arm'", "rnage", "range"),
    ("[damping]", "rol", "roll"),
    ("[electrical]", "onset_volage", "onset_voltage"),
    ("thruster 2 electrical", "townsend_c", "townsend_C"),
    ("[actuator]", "time_constnt", "time_constant"),
    ("[wind]", "velocty", "velocity"),
    ("[power]", "battery_energi", "battery_energy"),
    ("thruster 2", "sorce", "source"),
])
def test_a_misspelt_key_in_any_table_is_refused_with_the_nearest_one(table, bad, good):
    spec = _misspelt(table, bad, 1.0)
    with pytest.raises(VehicleFileError) as info:
        vehicle_from_spec(spec)
    message = str(info.value)
    assert message.startswith(f"{table}: unknown key {bad!r} (did you mean {good!r}?); allowed: "), message
    assert "\n" not in message and good in message.split("allowed: ")[1]
    assert message.endswith("source, notes, or your own keys starting with x_"), message


def test_an_unknown_key_without_a_near_one_lists_the_allowed_keys():
    with pytest.raises(VehicleFileError, match=r"^thruster 1: unknown key 'colour'; allowed: position, direction, "
                                               r"reaction_torque, min_thrust, max_thrust, name, electrical, source, "
                                               r"notes, or your own keys starting with x_$"):
        vehicle_from_spec(minimal_spec(thruster=[{"position": [0, 0, 0], "direction": [0, 0, 1], "colour": 1}]))


def test_own_x_keys_and_free_text_are_kept_and_ignored():
    thruster = [{"position": [0.1, 0, 0], "direction": [0, 0, 1]}]       # max_thrust: the electrical limit
    plain = vehicle_from_spec(minimal_spec(electrical=dict(_ELECTRICAL), damping={"x": 1e-3}, thruster=thruster))
    spec = minimal_spec(x_airframe="A7", notes="bench unit 3", source="our lab",
                        parameters={"arm": {"value": 0.1, "notes": "measured", "x_tolerance": 1e-3}},
                        damping={"x": 1e-3, "notes": "fitted", "x_fit_rms": 0.1},
                        electrical=dict(_ELECTRICAL, source="Drew 2018", notes="n", x_lot="B"),
                        actuator={"time_constant": 0.01, "source": "assumption", "notes": "n", "x_esc": "v2"},
                        wind={"velocity": [0.1, 0, 0], "source": "assumption", "x_site": "hall"},
                        power={"battery_energy": 10.0, "source": "assumption", "notes": "n", "x_cell": "LiPo"},
                        thruster=[dict(thruster[0])])
    spec["thruster"][0].update(x_part_number="P-1", notes="spare", source="datasheet",
                               electrical={"beta": 0.6, "notes": "n", "x_emitter": "wire"})
    v = vehicle_from_spec(spec)
    t = v.thrusters[0]
    assert dict(t.extra) == {"x_part_number": "P-1", "notes": "spare", "source": "datasheet"}
    assert v.spec["x_airframe"] == "A7" and v.spec["power"]["x_cell"] == "LiPo"
    assert t.max_thrust < plain.thrusters[0].max_thrust        # beta 0.6 of its own electrical table, read
    assert t.electrical.beta == 0.6 and t.electrical.gap == plain.thrusters[0].electrical.gap
    np.testing.assert_array_equal(v.damping, plain.damping)
    np.testing.assert_array_equal(v.allocation_matrix(), plain.allocation_matrix())
    assert v.parameters["arm"].value == 0.1
    from ionocraft.model.actuators import actuator_model
    from ionocraft.model.environment import wind_velocity

    assert actuator_model(v).time_constant == 0.01 and wind_velocity(v).tolist() == [0.1, 0.0, 0.0]
    assert v.with_parameters(arm=0.2).spec["x_airframe"] == "A7"


def test_every_vehicle_file_of_the_repository_loads():
    """Presets and examples (examples/systems holds control-affine system files, not vehicles)."""
    files = sorted((ROOT / "src" / "ionocraft" / "presets").glob("*.toml")) + sorted((ROOT / "examples").glob("*.toml"))
    assert len(files) >= 8
    for path in files:
        assert load_vehicle(str(path)).n_thrusters >= 1


def test_expression_evaluator_is_safe():
    for text in ("__import__('os').system('true')", "(lambda: 1)()", "[1][0]", "a.b", "1 if 1 else 2",
                 "10**10**10", "open('f')"):
        with pytest.raises(ParameterError):
            evaluate(text, {"a": 1.0})
    assert evaluate("2*x + sqrt(4)", {"x": 1.5}) == 5.0


# ----------------------------------------------------------------------------- properties

# (magnitudes below 1e-30 are refused, ionocraft.model.vehicle.MAGNITUDES: such draws are taken as 0)
def _no_tiny(x):
    return 0.0 if abs(x) < 1e-30 else x


finite = st.floats(min_value=-10, max_value=10, allow_nan=False).map(_no_tiny)
positive = st.floats(min_value=1e-9, max_value=1e3, allow_nan=False)


@st.composite
def vehicle_specs(draw):
    n = draw(st.integers(1, 8))
    thrusters = []
    for _ in range(n):
        direction = draw(st.lists(finite, min_size=3, max_size=3).filter(lambda d: np.linalg.norm(d) > 1e-3))
        lo = draw(st.floats(0, 1).map(_no_tiny))
        thrusters.append({"position": draw(st.lists(finite, min_size=3, max_size=3)), "direction": direction,
                          "reaction_torque": draw(finite), "min_thrust": lo,
                          "max_thrust": _no_tiny(lo + draw(st.floats(0, 10).map(_no_tiny)))})
    jx, jy = draw(positive), draw(positive)
    jz = draw(st.floats(abs(jx - jy), jx + jy))        # a rigid body's: the triangle inequalities hold
    return {"name": "h", "mass": draw(positive), "inertia": [jx, jy, max(jz, 1e-12)], "thruster": thrusters}


@settings(max_examples=60, deadline=None)
@given(vehicle_specs())
def test_property_loading_roundtrip(spec):
    v = vehicle_from_spec(spec)
    alloc = v.allocation_matrix()
    assert alloc.shape == (6, len(spec["thruster"]))
    for t, raw in zip(v.thrusters, spec["thruster"]):
        assert np.linalg.norm(t.direction) == pytest.approx(1.0)
        np.testing.assert_allclose(t.direction * np.linalg.norm(raw["direction"]), raw["direction"], atol=1e-12)
    # torque column = r x d + k d, so its component along d is exactly k
    for i, t in enumerate(v.thrusters):
        assert alloc[3:, i] @ t.direction == pytest.approx(t.reaction_torque, abs=1e-9)
    # re-evaluating with unchanged parameters gives the same vehicle
    w = v.with_parameters()
    np.testing.assert_array_equal(w.allocation_matrix(), alloc)


#: Values a fuzzer of vehicle files and options tried (issue 28): NUL characters, denormals, extreme magnitudes.
FUZZED = ["0.1\x00", "\x00", "arm\x00", "alpha\x00*2", 1e-310, 5e-324, -1e-310, 1e-300, 1e300, "1e-310",
          "2**-1074", "1e308*10", "nan", "-inf", "", " ", "()", "1/0", "0**-1", "9**9**9", True, None, [1.0]]
#: Any value of a vehicle file or of --set: numbers of every magnitude, texts (NUL and control characters too).
values = (st.floats(allow_nan=True, allow_infinity=True) | st.integers(-2**70, 2**70)
          | st.text(alphabet=st.characters(codec="utf-8"), max_size=12) | st.sampled_from(FUZZED))


def _loads_or_refuses(spec_or_name, overrides=None):
    """The vehicle, or None for an IonocraftError (one line): nothing else may escape."""
    try:
        if isinstance(spec_or_name, str):
            return load_vehicle(spec_or_name, overrides)
        return vehicle_from_spec(spec_or_name)
    except IonocraftError as exc:
        assert "\n" not in str(exc).strip(), str(exc)
        return None


@settings(max_examples=40)
@given(st.sampled_from(["alpha", "mass", "arm", "J1", "J3", "max_thrust"]), values)
@example("alpha", "0.1\x00")
@example("alpha", 1e-310)
@example("mass", 1e-300)
def test_property_override_never_crashes(name, value):
    v = _loads_or_refuses("paper-ehdav", {name: value})
    if v is None:
        return
    got = v.parameters[name].value
    assert math.isfinite(got) and (got == 0 or 1e-30 <= abs(got) <= 1e30)
    if name == "alpha":
        assert abs(got) < math.pi / 2


def _set_field(spec, where, value):
    """The spec with the field `where` (a path of keys and indices) replaced by `value`."""
    import copy

    spec = copy.deepcopy(spec)
    node = spec
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    return spec


def _paper_spec():
    from ionocraft.model.vehicle import preset_path, read_toml

    return read_toml(preset_path("paper-ehdav"), "paper-ehdav")


#: The fields of a vehicle file a fuzzer reaches: top-level numbers, vectors' entries, parameters, thrusters.
FIELDS = [("mass",), ("gravity",), ("inertia", 0), ("inertia", 2), ("inertia",), ("damping", "roll"),
          ("parameters", "alpha"), ("parameters", "alpha", "value"), ("parameters", "mass", "range", 0),
          ("parameters", "arm"), ("thruster", 0, "position", 0), ("thruster", 0, "direction", 2),
          ("thruster", 1, "max_thrust"), ("thruster", 2, "min_thrust"), ("thruster", 3, "reaction_torque"),
          ("name",)]


@settings(max_examples=60)
@given(st.sampled_from(FIELDS), values)
@example(("parameters", "arm"), "arm\x00")
@example(("parameters", "alpha", "value"), 1e-310)
@example(("mass",), 1e-300)
@example(("thruster", 0, "position", 0), 5e-324)
def test_property_vehicle_file_values_never_crash(where, value):
    """Every value of a vehicle file (TOML gives numbers, strings, booleans, arrays) loads or is refused in one line."""
    spec = _paper_spec()
    try:
        spec = _set_field(spec, where, value)
    except (KeyError, IndexError, TypeError):       # this preset has no such field: nothing to fuzz
        return
    _loads_or_refuses(spec)


@pytest.mark.parametrize("name, value, message", [
    ("alpha", 1e-310, "parameter alpha = 1e-310 is too small for the numerics: give 0 or a magnitude between 1e-30 "
                      "and 1e+30"),
    ("mass", 1e-300, "parameter mass = 1e-300 is too small for the numerics"),
    ("max_thrust", 1e31, "parameter max_thrust = 1e+31 is too large for the numerics"),
    ("alpha", "0.1\x00", "parameter alpha: '0.1\\x00' is not a number"),
])
def test_extreme_magnitudes_and_nul_are_refused_in_one_line(name, value, message):
    with pytest.raises(ParameterError) as info:
        load_vehicle("paper-ehdav", {name: value})
    assert message in str(info.value) and "\n" not in str(info.value)
    assert load_vehicle("paper-ehdav", {"alpha": 0.0}).parameters["alpha"].value == 0.0      # 0 is allowed
    spec = _set_field(_paper_spec(), ("thruster", 0, "position", 0), 1e-40)
    with pytest.raises(VehicleError, match=r"thruster 1 position\[0\] = 1e-40 m is too small for the numerics"):
        vehicle_from_spec(spec)


# ----------------------------------------------------------------------------- derived parameters

def derived_spec(**params):
    """A one-thruster vehicle whose arm and inertia come from parameters (some derived)."""
    base = {"b": {"value": 0.01, "unit": "m", "range": [0, "inf"]}, "a": {"value": "2*b", "unit": "m"}}
    base.update(params)
    return minimal_spec(inertia=[0.01, 0.01, 0.02], parameters=base,
                        thruster=[{"position": ["a", 0, 0], "direction": [0, 0, 1], "max_thrust": 10.0}])


def test_derived_parameter_follows_its_base():
    v = vehicle_from_spec(derived_spec())
    a = v.parameters["a"]
    assert a.value == pytest.approx(0.02) and a.expression == "2*b"
    assert v.parameters["b"].expression is None
    assert v.thrusters[0].position[0] == pytest.approx(0.02)
    assert "parameter a = 0.02 m (= 2*b)" in v.describe()
    # a plain string value works the same
    v2 = vehicle_from_spec(derived_spec(a="3*b"))
    assert v2.parameters["a"].value == pytest.approx(0.03) and v2.parameters["a"].expression == "3*b"
    # an expression of constants only is a plain number, not derived
    v3 = vehicle_from_spec(derived_spec(c="pi/4"))
    assert v3.parameters["c"].expression is None and v3.parameters["c"].value == pytest.approx(math.pi / 4)


def test_derived_parameters_resolve_in_dependency_order():
    # c is declared first and uses a, which uses b; d uses c and the implicit parameter mass
    params = {"c": {"value": "a + b"}, "d": {"value": "c * mass"}}
    params.update(derived_spec()["parameters"])
    v = vehicle_from_spec(minimal_spec(parameters=params, mass=2.0))
    assert list(v.parameters)[:4] == ["c", "d", "b", "a"]        # file order kept for display
    assert v.parameters["c"].value == pytest.approx(0.03)
    assert v.parameters["d"].value == pytest.approx(0.06)
    w = vehicle_from_spec(minimal_spec(parameters=params, mass=2.0), {"b": 1.0, "mass": 3.0})
    assert [w.parameters[n].value for n in "abcd"] == pytest.approx([2.0, 1.0, 3.0, 9.0])


def test_overrides_of_base_and_derived_parameters():
    spec = derived_spec()
    v = vehicle_from_spec(spec, {"b": 0.05})
    assert v.parameters["a"].value == pytest.approx(0.1) and v.thrusters[0].position[0] == pytest.approx(0.1)
    assert v.parameters["a"].expression == "2*b"
    v = vehicle_from_spec(spec, {"a": "0.3"})          # overriding the derived one sets it
    assert v.parameters["a"].value == 0.3 and v.parameters["a"].expression is None
    assert v.parameters["b"].value == 0.01
    v = vehicle_from_spec(spec, {"a": 0.3, "b": 0.07})
    assert v.parameters["a"].value == 0.3 and v.parameters["b"].value == 0.07
    assert "(= 2*b)" not in v.describe()


def test_with_parameters_does_not_freeze_derived_parameters():
    v = vehicle_from_spec(derived_spec())
    assert "a" not in v.defining_values and v.defining_values["b"] == 0.01
    w = v.with_parameters(b=0.04)
    assert w.parameters["a"].value == pytest.approx(0.08) and w.thrusters[0].position[0] == pytest.approx(0.08)
    assert w.with_parameters(b=0.01).parameters["a"].value == pytest.approx(0.02)
    # once set, a derived parameter keeps its value when its base changes
    fixed = v.with_parameters(a=0.5)
    assert fixed.defining_values["a"] == 0.5
    again = fixed.with_parameters(b=0.2)
    assert again.parameters["a"].value == 0.5 and again.parameters["b"].value == 0.2
    # rebuilding from spec + defining_values gives the same vehicle (what sweep workers do)
    for veh in (w, again):
        rebuilt = vehicle_from_spec(dict(veh.spec), veh.defining_values)
        assert {n: p.value for n, p in rebuilt.parameters.items()} == {n: p.value for n, p in veh.parameters.items()}
        assert rebuilt.parameters["a"].expression == veh.parameters["a"].expression


@pytest.mark.parametrize("params, pattern", [
    ({"a": "b", "b": "a"}, r"cycle: a -> b -> a"),
    ({"a": "a"}, r"cycle: a -> a"),
    ({"a": "c + 1", "c": "2*d", "d": {"value": "a/2"}}, r"cycle: a -> c -> d -> a"),
])
def test_parameter_cycles_are_refused(params, pattern):
    spec = minimal_spec(parameters=params)
    with pytest.raises(VehicleFileError, match=pattern) as info:
        vehicle_from_spec(spec)
    assert "\n" not in str(info.value) and "give one of them a number" in str(info.value)
    with pytest.raises(VehicleFileError, match="cycle"):       # an override does not make the file right
        vehicle_from_spec(spec, {"a": 1.0})


def test_parameter_cycle_message_from_a_file(tmp_path):
    path = tmp_path / "cycle.toml"
    path.write_text('mass = 1\ninertia = [1, 1, 1]\n[parameters]\nx = "y + 1"\ny = { value = "x" }\n'
                    '[[thruster]]\nposition = [0, 0, 0]\ndirection = [0, 0, 1]\n')
    with pytest.raises(VehicleFileError, match=r"cycle.toml.*cycle: x -> y -> x"):
        load_vehicle(path)


def test_unknown_name_in_a_parameter_lists_the_parameters():
    with pytest.raises(VehicleFileError, match=r"parameter 'a': unknown name 'q' in '2\*q'; known names: .*b"):
        vehicle_from_spec(derived_spec(a="2*q"))
    with pytest.raises(VehicleFileError, match="parameter 'a'"):
        vehicle_from_spec(derived_spec(a="2*"))


def test_derived_values_are_range_checked():
    spec = derived_spec(a={"value": "b - 0.02", "unit": "m", "range": [0, "inf"]})
    with pytest.raises(ParameterError, match=r"parameter a = -0.01 m \(= b - 0.02\) is out of range"):
        vehicle_from_spec(spec)
    v = vehicle_from_spec(spec, {"b": 0.03})
    assert v.parameters["a"].value == pytest.approx(0.01)
    with pytest.raises(ParameterError, match="parameter a = .* is out of range: it must be > 0"):
        v.with_parameters(b=0.015)
    assert vehicle_from_spec(spec, {"a": 0.5}).parameters["a"].value == 0.5    # set directly: no expression
    # a derived value that is not a number for the given base
    with pytest.raises(IonocraftError, match="parameter 'a'"):
        vehicle_from_spec(derived_spec(a="sqrt(b)", b=0.01), {"b": "-1"})


def _derived_ehdav(tmp_path):
    text = (ROOT / "src/ionocraft/presets/paper-ehdav.toml").read_text()
    text = text.replace('arm = { value = 0.01,', 'arm = { value = "2*half_arm",')
    text = text.replace('[parameters]\n', '[parameters]\nhalf_arm = { value = 0.005, unit = "m", symbol = "h", '
                                          'range = [0, "inf"], description = "half the arm" }\n')
    path = tmp_path / "derived-ehdav.toml"
    path.write_text(text)
    return path


def test_symbolic_route_uses_the_derived_expression(tmp_path):
    import sympy

    from ionocraft.model.linearization import jacobians, symbolic_linearization

    path = _derived_ehdav(tmp_path)
    v = load_vehicle(path, {"alpha": 0.2, "half_arm": 0.007})
    assert v.parameters["arm"].value == pytest.approx(0.014) and v.parameters["arm"].expression == "2*half_arm"
    sv = v.symbolic()
    assert "arm" not in sv.symbols and "half_arm" in sv.symbols
    h = sv.symbols["half_arm"]
    assert sympy.simplify(sv.allocation[4, 0] + 2 * h * sympy.cos(sv.symbols["alpha"])) == 0   # pitch torque -l cos
    lin = symbolic_linearization(v)
    assert h in lin.B.free_symbols and "arm" not in lin.symbols
    subs = {lin.symbols[n]: p.value for n, p in v.parameters.items() if n in lin.symbols}
    a_sym = np.array(lin.A.subs(subs).evalf(), dtype=float)
    b_sym = np.array(lin.B.subs(subs).evalf(), dtype=float)
    a_num, b_num = jacobians(v)
    np.testing.assert_allclose(a_sym, a_num, rtol=1e-12, atol=1e-12 * np.abs(a_num).max())
    np.testing.assert_allclose(b_sym, b_num, rtol=1e-12, atol=1e-12 * np.abs(b_num).max())
    # d(B)/d(half_arm) is twice d(B)/d(arm) of the preset: the chain rule goes through the expression
    plain = symbolic_linearization(load_vehicle("paper-ehdav"))
    l_sym = plain.symbols["arm"]
    ratio = sympy.simplify(lin.B[7, 0].diff(h) / plain.B[7, 0].diff(l_sym))
    assert ratio.subs({lin.symbols["J1"]: plain.symbols["J1"], lin.symbols["alpha"]: plain.symbols["alpha"]}) == 2
    # overridden, the derived parameter is a symbol of its own again
    w = v.with_parameters(arm=0.02)
    assert "arm" in w.symbolic().symbols
    assert "arm" not in v.symbolic(keep_numeric=["half_arm"]).symbols


def test_derived_parameter_file_through_the_cli(tmp_path, cli):
    path = _derived_ehdav(tmp_path)
    res = cli("analyze", path, "--set", "half_arm=0.01")
    assert res.returncode == 0, res.stderr
    assert "parameter arm = 0.02 m (= 2*half_arm)" in res.stdout
    assert "position [+0.02, +0, +0] m" in res.stdout


# ----------------------------------------------------------------------------- inertia

@pytest.mark.parametrize("inertia, pattern", [
    ([0.01, 0.01, 0.5], r"J_z = 0.5 kg m\^2 is more than J_x \+ J_y = 0.02"),
    ([0.5, 0.01, 0.01], r"J_x = 0.5 kg m\^2 is more than J_y \+ J_z = 0.02"),
    ([0.01, 0.3, 0.02], r"J_y = 0.3 kg m\^2 is more than J_x \+ J_z = 0.03"),
    ([0.01, 0.01, 0.0206], r"J_z = 0.0206 kg m\^2"),       # 3 % over: more than measurement error
])
def test_impossible_inertia_is_refused(inertia, pattern):
    with pytest.raises(VehicleError, match=pattern) as info:
        vehicle_from_spec(minimal_spec(inertia=inertia))
    message = str(info.value)
    assert "\n" not in message and "J_z <= J_x + J_y" in message and "flat plate" in message


@pytest.mark.parametrize("inertia", [
    [0.01, 0.01, 0.02], [1 / 3, 2 / 3, 1.0], [0.1, 0.2, 0.30000000000000004], [0.3, 0.1, 0.2], [1.0, 1.0, 1.0],
    [1.43e-5, 1.43e-5, 2.89e-5],     # the Crazyflie values of Landry 2015: 1.05 % over, measurement error
])
def test_possible_inertia_is_accepted(inertia):
    v = vehicle_from_spec(minimal_spec(inertia=inertia))
    np.testing.assert_array_equal(v.inertia, inertia)


def test_inertia_triangle_tolerance_and_batched_form():
    assert INERTIA_RTOL < 0.05
    j = np.array([[1.0, 1.0, 2.0 * (1 + INERTIA_RTOL)], [1.0, 1.0, 2.0 * (1 + 2 * INERTIA_RTOL)],
                  [3.0, 1.0, 1.0], [1.0, 2.0, 1.5]])
    assert inertia_triangle_violations(j).tolist() == [[False] * 3, [False, False, True], [True, False, False],
                                                       [False] * 3]


def test_every_preset_and_example_has_a_possible_inertia():
    files = list(available_presets()) + sorted(str(p) for p in (ROOT / "examples").glob("*.toml"))
    assert len(files) >= 6
    for name in files:
        v = load_vehicle(name)
        assert not inertia_triangle_violations(v.inertia).any(), name
    # the docs' unequal roll and pitch inertia stays valid; a yaw inertia above J1 + J2 does not
    assert load_vehicle("paper-ehdav", {"J1": 8e-10}).inertia.tolist() == [5.6e-10, 8e-10, 1.1e-9]
    with pytest.raises(VehicleError, match=r"preset 'paper-ehdav'.*J_z = 2e-09 kg m\^2 is more than"):
        load_vehicle("paper-ehdav", {"J3": 2e-9})


def test_impossible_inertia_through_the_cli(tmp_path, cli):
    path = tmp_path / "bad-inertia.toml"
    path.write_text('name = "bad"\nmass = 1.0\ninertia = [0.01, 0.01, 0.5]\n'
                    '[[thruster]]\nposition = [0, 0, 0]\ndirection = [0, 0, 1]\n')
    res = cli("analyze", path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "not a rigid body's" in lines[0] and "J_z = 0.5" in lines[0]


def test_preset_inertias_follow_mass_where_a_flat_plate_says_so_and_warn_where_not(cli, tmp_path):
    """issue 28: berkeley-2018 and uw-2020 write their flat-plate inertia as expressions of mass and the
    geometry, so --set mass/arm/length moves it; paper-ehdav keeps J1, J2, J3 as parameters of their own (the
    paper's matrices print l cos(alpha) / J1: a derived J1 would print its expression) and paper-quadcopter has
    the Crazyflie's measured numbers: there --set mass (or arm) warns, with the flat-plate scaling."""
    import sympy

    from ionocraft.model.linearization import symbolic_linearization

    for name, scale, axis, factor in (("berkeley-2018", {"mass": 2.0, "arm": 3.0}, 2, 18.0),
                                      ("uw-2020", {"mass": 2.0, "length": 1.5}, 1, 4.5)):
        base = load_vehicle(name)
        moved = load_vehicle(name, {k: base.parameters[k].value * f for k, f in scale.items()})
        assert moved.inertia[axis] / base.inertia[axis] == pytest.approx(factor, rel=1e-12)    # m l^2
        res = cli("analyze", name, "--set", f"mass={2 * base.mass!r}", "--no-symbolic")
        assert res.returncode == 0 and "warning" not in res.stderr
    ehdav = load_vehicle("paper-ehdav")
    assert ehdav.inertia.tolist() == [5.6e-10, 5.6e-10, 1.1e-09]                  # the documented numbers, exactly
    assert load_vehicle("paper-ehdav", {"mass": 70e-6}).inertia.tolist() == [5.6e-10, 5.6e-10, 1.1e-09]
    b = symbolic_linearization(ehdav).B
    assert sympy.Symbol("J1", positive=True) in b.free_symbols or "J1" in {str(s) for s in b.free_symbols}
    res = cli("analyze", "paper-ehdav", "--set", "mass=70e-6", "--no-symbolic")
    assert res.returncode == 0
    assert ("warning: --set mass: the inertia of paper-ehdav (J1, J2, J3) does not follow mass; it keeps the file's "
            "values unless set too") in res.stderr
    assert "--set J1=5.851e-10 --set J2=5.851e-10 --set J3=1.149e-09" in res.stderr       # 5.6e-10 * 70 / 67
    res = cli("analyze", "paper-quadcopter", "--set", "arm=0.04", "--no-symbolic")
    assert "the inertia of paper-quadcopter (J1, J2, J3) does not follow arm" in res.stderr
    for quiet in (["--set", "mass=70e-6", "--set", "J1=6e-10"], ["--set", "mass=6.7e-05"], ["--set", "alpha=0.2"]):
        res = cli("analyze", "paper-ehdav", *quiet, "--no-symbolic")
        assert res.returncode == 0 and "warning" not in res.stderr, quiet
    res = cli("presets", "paper-ehdav", "--set", "mass=70e-6", "--set", "alpha=0.4", "--px4", tmp_path / "e.params")
    assert "does not follow mass" in res.stderr                      # the presets --export / --px4 route too
