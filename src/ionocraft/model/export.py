"""A vehicle file written back from a preset or file with parameter overrides applied.

``ionocraft presets NAME --set alpha=0.4 --export my.toml`` writes the
preset's own TOML text with each overridden parameter's value replaced in
place: every comment, unit, range and source stays, the source of a changed
parameter says what set it and what it was, and the file starts with the
provenance record (command, base file and its SHA-256, overrides, version) as
comment lines.  The written text is read back before anything is written and
must give the same vehicle (parameters, mass, inertia, allocation matrix,
limits) to the bit.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tomllib

import numpy as np

from ..errors import ParameterError, VehicleFileError
from ..io.outputs import atomic_write, provenance, provenance_json
from .vehicle import Vehicle, available_presets, load_vehicle, preset_path, vehicle_from_spec

__all__ = ["vehicle_file_text", "export_vehicle_file", "px4_parameters", "px4_quad_x_mapping", "px4_effectiveness",
           "px4_params_text", "read_px4_params", "PX4_QUAD_X", "PX4_ORDERS"]

_HEADER = re.compile(r"^\s*\[")


def _toml_value(value):
    """TOML for the simple values a vehicle file's inline tables hold (str, number, bool, list)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _sections(lines):
    """The table name ('' for the top) that each line belongs to."""
    current, out = "", []
    for line in lines:
        m = re.match(r"^\s*\[\[?\s*([A-Za-z0-9_.\-]+)\s*\]\]?", line)
        if m:
            current = m.group(1)
        out.append(current)
    return out


def _split_comment(rest):
    """(value text, trailing comment) of what follows ``name =`` on one line, outside strings."""
    quote = None
    for i, ch in enumerate(rest):
        if quote:
            if ch == "\\" and quote == '"':
                continue
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return rest[:i].rstrip(), rest[i:]
    return rest.rstrip(), ""


def _base(vehicle):
    """(path, label, text) of the file `vehicle` was loaded from."""
    source = vehicle.source
    if source is None:
        raise ParameterError("this vehicle was not loaded from a preset or a file; nothing to write back")
    if source in available_presets() and not os.path.exists(source):
        path = preset_path(source)
        return path, f"preset {source!r}", path.read_text(encoding="utf-8")
    try:
        with open(source, encoding="utf-8") as fh:
            return source, repr(source), fh.read()
    except OSError as exc:
        raise VehicleFileError(f"cannot read the vehicle file {source!r}: {exc.strerror or exc}") from None


def _number(value):
    return repr(float(value))


def vehicle_file_text(vehicle, overrides=None):
    """The TOML text of `vehicle`'s own file with `overrides` applied, checked by reading it back.

    Parameters
    ----------
    vehicle : str, os.PathLike or Vehicle
        A preset name, a vehicle file path or a loaded vehicle (its file is
        the one it was loaded from; overrides it already has are written
        too).
    overrides : mapping, optional
        Parameter name to value (number or expression string), as
        ``--set NAME=VALUE`` gives them.

    Returns
    -------
    tuple of (str, Vehicle, dict)
        The text, the vehicle it describes, and ``{name: (old, new)}`` for
        each parameter whose value changed.

    Raises
    ------
    ParameterError
        Unknown parameter or bad value (as ``--set``), or a value that
        cannot be placed in the file's text.
    VehicleFileError
        The base file cannot be read.

    Examples
    --------
    >>> text, v, changed = vehicle_file_text("paper-ehdav", {"alpha": "0.4"})
    >>> changed
    {'alpha': (0.3, 0.4)}
    >>> 'alpha = { value = 0.4,' in text
    True
    """
    target = _target(vehicle, overrides)
    _, label, text = _base(target)
    return _written_text(target, overrides, label, text)


def _target(vehicle, overrides):
    """The vehicle to write: `vehicle` (loaded if a name or path) with `overrides` applied."""
    target = vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)
    return target.with_parameters(overrides) if overrides else target


def _written_text(target, overrides, label, text):
    """:func:`vehicle_file_text` of `target`, whose base file `label` holds `text` (read once by the caller)."""
    base = vehicle_from_spec(tomllib.loads(text), None, source=target.source)
    changed = {}
    for name, p in target.parameters.items():
        old = base.parameters[name]
        if p.expression is None and (old.expression is not None or p.value != old.value):
            changed[name] = (old.value, p.value)
    lines = text.splitlines(keepends=True)
    sections = _sections(lines)
    typed = {k: str(v).strip() for k, v in (overrides or {}).items()}       # what the user wrote (pi/8)
    for name, (old_value, new_value) in changed.items():
        old_param = base.parameters[name]
        how = f"set by --set {name}={typed.get(name, _number(new_value))}"
        was = f"was {old_param.expression}" if old_param.expression is not None else f"was {_number(old_value)}"
        done = False
        for i, line in enumerate(lines):
            where = sections[i]
            if where not in ("", "parameters") or _HEADER.match(line):
                continue
            m = re.match(rf"^(\s*){re.escape(name)}(\s*=\s*)(.*?)(\r?\n)?$", line)
            if not m:
                continue
            indent, eq, rest, newline = m.group(1), m.group(2), m.group(3), m.group(4) or ""
            value_text, comment = _split_comment(rest)
            note = f"# {how} ({was})" + (f"; {comment.lstrip('# ')}" if comment else "")
            try:
                entry = tomllib.loads(f"x = {value_text}")["x"]
            except tomllib.TOMLDecodeError:
                break                     # a multi-line value: not placed here (refused below)
            if isinstance(entry, dict) and where == "parameters":
                entry = dict(entry)
                entry["value"] = float(new_value)
                source = str(entry.get("source", "")).strip()
                entry["source"] = f"{how} ({was}; {source})" if source else f"{how} ({was})"
                body = ", ".join(f"{k} = {_toml_value(v)}" for k, v in entry.items())
                lines[i] = f"{indent}{name}{eq}{{ {body} }}{' ' + comment.lstrip() if comment else ''}{newline}"
            elif where == "parameters" or isinstance(entry, (int, float)):
                lines[i] = f"{indent}{name}{eq}{_number(new_value)}  {note}{newline}"
            else:
                continue                  # a top-level mass = "mass" names the parameter: not this line
            done = True
            break
        if not done:
            raise ParameterError(f"cannot write {name} back into {label}: it is not a one-line entry of its "
                                 "[parameters] table or a top-level number")
    out = "".join(lines)
    check = vehicle_from_spec(tomllib.loads(out), None, source=target.source)
    _same_vehicle(check, target, label)
    return out, check, changed


def _same_vehicle(a, b, label):
    """Refuse a written text that does not give back the vehicle (a bug here, never the user's)."""
    same = (a.parameter_values.keys() == b.parameter_values.keys()
            and all(a.parameter_values[k] == b.parameter_values[k]
                    or (math.isnan(a.parameter_values[k]) and math.isnan(b.parameter_values[k]))
                    for k in a.parameter_values)
            and a.mass == b.mass and a.gravity == b.gravity
            and bool((a.inertia == b.inertia).all()) and bool((a.damping == b.damping).all())
            and bool((a.allocation_matrix() == b.allocation_matrix()).all())
            and bool((a.thrust_limits == b.thrust_limits).all()))
    if not same:
        raise ParameterError(f"the text written from {label} does not give back the vehicle; nothing written")


def export_vehicle_file(vehicle, path, overrides=None, record=None):
    """Write :func:`vehicle_file_text` to `path` (atomically), with a provenance record first.

    Parameters
    ----------
    vehicle : str, os.PathLike or Vehicle
        As in :func:`vehicle_file_text`.
    path : str or os.PathLike
        The ``.toml`` file to write (folders created).
    overrides : mapping, optional
        As in :func:`vehicle_file_text`.
    record : dict, optional
        Provenance record (:func:`ionocraft.io.outputs.provenance`); default:
        one made here.

    Returns
    -------
    dict
        ``{"path", "vehicle", "changed", "base_sha256"}``.
    """
    target = _target(vehicle, overrides)
    _, label, base_text = _base(target)
    digest = hashlib.sha256(base_text.encode("utf-8")).hexdigest()
    if record is None:
        record = provenance("vehicle file", vehicle=target, call="ionocraft.model.export.export_vehicle_file")
    record = dict(record, settings=dict(record.get("settings") or {}, base=target.source, base_sha256=digest))
    body, _, changed = _written_text(target, overrides, label, base_text)
    lines = [f"Written by ionocraft from {label} (sha256 {digest[:16]}...)"]
    lines += ([f"{k} = {_number(new)} (was {_number(old)})" for k, (old, new) in changed.items()]
              or ["no parameter changed"])
    lines.append("ionocraft provenance: " + provenance_json(dict(record, settings=dict(
        record["settings"], changed={k: {"was": old, "now": new} for k, (old, new) in changed.items()}))))
    text = "".join(f"# {line}".rstrip() + "\n" for line in lines) + body      # comments: the same vehicle

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    atomic_write(path, write)
    return {"path": os.fspath(path), "vehicle": target, "changed": changed, "base_sha256": digest}


# --------------------------------------------------------------------------- PX4

#: PX4's limit on CA_ROTOR_COUNT (control_allocator module.yaml)
PX4_MAX_ROTORS = 12
#: MAVLink parameter types of a QGroundControl .params file
_INT32, _REAL32 = 6, 9
#: our body frame (x forward, y left, z up: FLU) to PX4's (x forward, y right, z down: FRD), a half
#: turn about x (a rotation: det +1, so torques map as forces do)
FLU_TO_FRD = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))


#: PX4's stock Quad X (airframe 4001 and the airframe reference): motor k = ROTOR(k-1) sits at the signs
#: (PX, PY) of PX4's front-right-down frame and spins as the sign of its KM says (+: counter-clockwise seen
#: from above): 1 front right CCW, 2 rear left CCW, 3 front left CW, 4 rear right CW.
PX4_QUAD_X = ((1, 1, 1), (-1, -1, 1), (1, -1, -1), (-1, 1, -1))
_QUADRANT = {(1, 1): "front right", (-1, -1): "rear left", (1, -1): "front left", (-1, 1): "rear right"}
#: The orders :func:`px4_parameters` writes the rotors in.
PX4_ORDERS = ("ours", "px4")


def px4_quad_x_mapping(vehicle):
    """How a vehicle's thrusters compare with PX4's stock Quad X: motor order and spin.

    PX4's Quad X numbers its motors 1 front right, 2 rear left, 3 front
    left, 4 rear right (:data:`PX4_QUAD_X`), 1 and 2 turning
    counter-clockwise seen from above, 3 and 4 clockwise.  A vehicle is a
    quad X here when it has four upright thrusters, one in each quadrant
    of the horizontal plane.

    Parameters
    ----------
    vehicle : Vehicle

    Returns
    -------
    dict
        ``quad_x`` (bool); when True also ``px4_motor`` (PX4's motor number
        of each of our thrusters, in our order), ``same_order`` (ours is
        already PX4's), ``spin`` (``'px4'``: every rotor turns as PX4's
        stock one at that place, ``'mirrored'``: every one the other way,
        ``'none'``: no reaction torque (ion thrusters, spin irrelevant),
        ``'mixed'``), and ``text``: what a user should know, in lines.

    Examples
    --------
    >>> m = px4_quad_x_mapping(load_vehicle("paper-quadcopter"))
    >>> m["px4_motor"], m["spin"]
    ([1, 3, 2, 4], 'mirrored')
    """
    th = vehicle.thrusters
    if len(th) != 4:
        return {"quad_x": False, "text": [f"not a quad X ({len(th)} thrusters): no PX4 Quad X mapping"]}
    motors, spins = [], []
    for t in th:
        x, y = float(t.position[0]), -float(t.position[1])                 # FRD
        d = np.asarray(t.direction, dtype=float)
        upright = d[2] > 0.9 * np.linalg.norm(d)
        key = (int(np.sign(x)), int(np.sign(y)))
        if not upright or key not in _QUADRANT:
            return {"quad_x": False, "text": ["not a quad X (a thruster on an axis or not upright): no PX4 Quad X "
                                              "mapping"]}
        motors.append([k for k, (sx, sy, _) in enumerate(PX4_QUAD_X, 1) if (sx, sy) == key][0])
        km = -float(t.reaction_torque)
        spins.append(0 if km == 0 else (1 if np.sign(km) == PX4_QUAD_X[motors[-1] - 1][2] else -1))
    if sorted(motors) != [1, 2, 3, 4]:
        return {"quad_x": False, "text": ["not a quad X (two thrusters in one quadrant): no PX4 Quad X mapping"]}
    spin = ("none" if all(s == 0 for s in spins) else "px4" if all(s == 1 for s in spins)
            else "mirrored" if all(s == -1 for s in spins) else "mixed")
    same = motors == [1, 2, 3, 4]
    where = ", ".join(f"{n} {_QUADRANT[PX4_QUAD_X[k - 1][:2]]}" for n, k in enumerate(motors, 1))
    text = ["PX4's Quad X numbers its motors 1 front right, 2 rear left, 3 front left, 4 rear right (1, 2 "
            "counter-clockwise seen from above; 3, 4 clockwise)"]
    if same:
        text.append("our thrusters are in PX4's Quad X order")
    else:
        text.append(f"our thrusters: {where}; PX4 ROTORn is our thruster n+1 unless --px4-order px4, which "
                    "writes them in PX4's order: " + ", ".join(f"our thruster {n} -> PX4 motor {k}"
                                                               for n, k in enumerate(motors, 1)))
    if spin == "mirrored":
        text.append("spin: every rotor turns opposite to PX4's stock Quad X at its place (the mirror image); the KM "
                    "written follow our rotors, so PX4 allocates right for props mounted our way; for PX4's stock "
                    "props negate every reaction_torque" + _mirror_hint(vehicle))
    elif spin == "mixed":
        text.append("spin: some rotors turn as PX4's stock Quad X, some the other way; the KM written follow ours")
    elif spin == "px4":
        text.append("spin: every rotor turns as PX4's stock Quad X")
    else:
        text.append("spin: no reaction torque (KM = 0), so none to match")
    return {"quad_x": True, "px4_motor": motors, "same_order": same, "spin": spin, "text": text}


def _mirror_hint(vehicle):
    """``' (here: --set C=...)'`` when one parameter sets every reaction torque's size, else ''."""
    for name, p in vehicle.parameters.items():
        value = float(p.value)
        if value != 0 and all(abs(abs(float(t.reaction_torque)) - abs(value)) <= 1e-12 * abs(value)
                              for t in vehicle.thrusters):
            return f" (here: --set {name}={-value:.9g})"
    return ""


def px4_parameters(vehicle, order="ours"):
    """PX4's control-allocation parameters (``CA_*``) of a vehicle: rotor geometry in PX4's frame.

    PX4 (``control_allocator``, ``ActuatorEffectivenessRotors``) models
    rotor i as thrust ``CT_i * axis_i`` and moment ``CT_i * p_i x axis_i -
    CT_i * KM_i * axis_i`` per unit actuator command, in the front-right-down
    body frame.  Ours is front-left-up (:data:`FLU_TO_FRD`), our thrusters
    push along ``d_i`` with torque ``r_i x d_i + k_i d_i``, so: ``P = T r``,
    ``axis = T d`` (``CA_ROTORn_AX/AY/AZ``, written for every rotor, (0, 0,
    -1) for an upright one), ``KM = -k`` (our k > 0, a reaction torque
    counter-clockwise seen from above, is a rotor spinning clockwise, which
    PX4 writes with a negative KM) and ``CT = max_thrust`` (N at full
    command: PX4's command is normalized to [0, 1]).  A thruster that
    pulls both ways (min_thrust < 0) sets its bit of ``CA_R_REV``.

    Parameters
    ----------
    vehicle : Vehicle
    order : {'ours', 'px4'}, optional
        ``'ours'`` (default): PX4's ROTORn is our thruster n+1.  ``'px4'``:
        a quad X's rotors renumbered to PX4's Quad X motor order
        (:func:`px4_quad_x_mapping`); the geometry and KM of each rotor
        are the same, only the numbering changes.

    Returns
    -------
    list of (str, float or int, int)
        (name, value, MAVLink type: 6 int32, 9 real32), in PX4's order.

    Raises
    ------
    ParameterError
        More than :data:`PX4_MAX_ROTORS` thrusters, a thruster without a
        finite positive maximum thrust, an unknown `order`, or ``'px4'``
        for a vehicle that is not a quad X.

    Examples
    --------
    >>> rows = dict((n, v) for n, v, _ in px4_parameters(load_vehicle("paper-quadcopter")))
    >>> rows["CA_ROTOR_COUNT"], rows["CA_ROTOR0_AZ"]
    (4, -1.0)
    """
    n = vehicle.n_thrusters
    if n > PX4_MAX_ROTORS:
        raise ParameterError(f"PX4 allocates at most {PX4_MAX_ROTORS} rotors; this vehicle has {n} thrusters")
    thrusters = _px4_ordered(vehicle, order)
    rows = [("CA_AIRFRAME", 0, _INT32), ("CA_ROTOR_COUNT", n, _INT32)]
    reversible = 0
    for i, (ours, t) in enumerate(thrusters):
        if not (math.isfinite(t.max_thrust) and t.max_thrust > 0):
            raise ParameterError(f"thruster {ours + 1}: PX4 needs a finite max_thrust > 0 (its CT), got "
                                 f"{t.max_thrust}")
        p = [sum(FLU_TO_FRD[a][b] * float(t.position[b]) for b in range(3)) for a in range(3)]
        d = [float(x) for x in t.direction]
        norm = math.sqrt(sum(x * x for x in d))
        axis = [sum(FLU_TO_FRD[a][b] * d[b] for b in range(3)) / norm for a in range(3)]
        rows += [(f"CA_ROTOR{i}_PX", p[0], _REAL32), (f"CA_ROTOR{i}_PY", p[1], _REAL32),
                 (f"CA_ROTOR{i}_PZ", p[2], _REAL32), (f"CA_ROTOR{i}_AX", axis[0], _REAL32),
                 (f"CA_ROTOR{i}_AY", axis[1], _REAL32), (f"CA_ROTOR{i}_AZ", axis[2], _REAL32),
                 (f"CA_ROTOR{i}_CT", float(t.max_thrust), _REAL32),
                 (f"CA_ROTOR{i}_KM", -float(t.reaction_torque) + 0.0, _REAL32)]
        if t.min_thrust < 0:
            reversible |= 1 << i
    rows.append(("CA_R_REV", reversible, _INT32))
    return [(name, -0.0 + value if isinstance(value, float) else value, kind) for name, value, kind in rows]


def _px4_ordered(vehicle, order):
    """(our index, thruster) in the order PX4's rotors are written (see :func:`px4_parameters`)."""
    if order not in PX4_ORDERS:
        raise ParameterError(f"unknown PX4 rotor order {order!r}; known: {', '.join(PX4_ORDERS)}")
    pairs = list(enumerate(vehicle.thrusters))
    if order == "ours":
        return pairs
    mapping = px4_quad_x_mapping(vehicle)
    if not mapping["quad_x"]:
        raise ParameterError(f"--px4-order px4 needs a quad X (PX4's Quad X numbering): {vehicle.name} is "
                             + mapping["text"][0])
    return sorted(pairs, key=lambda p: mapping["px4_motor"][p[0]])


def px4_effectiveness(parameters):
    """PX4's effectiveness matrix (rows roll, pitch, yaw moment, then x, y, z thrust; FRD) from ``CA_*``.

    What ``ActuatorEffectivenessRotors::computeEffectivenessMatrix`` computes
    (axis normalized; thrust ``CT axis``, moment ``CT p x axis - CT KM
    axis``): the independent route that checks :func:`px4_parameters`.

    Parameters
    ----------
    parameters : mapping
        Name to value (``CA_ROTOR_COUNT``, ``CA_ROTORn_PX`` ...).

    Returns
    -------
    numpy.ndarray
        (6, CA_ROTOR_COUNT).
    """
    n = int(parameters["CA_ROTOR_COUNT"])
    out = np.zeros((6, n))
    for i in range(n):
        pos = np.array([parameters.get(f"CA_ROTOR{i}_P{a}", 0.0) for a in "XYZ"], dtype=float)
        axis = np.array([parameters.get(f"CA_ROTOR{i}_A{a}", d) for a, d in zip("XYZ", (0.0, 0.0, -1.0))],
                        dtype=float)
        axis /= np.linalg.norm(axis)
        ct, km = float(parameters.get(f"CA_ROTOR{i}_CT", 6.5)), float(parameters.get(f"CA_ROTOR{i}_KM", 0.05))
        out[:3, i] = ct * np.cross(pos, axis) - ct * km * axis
        out[3:, i] = ct * axis
    return out


def px4_params_text(vehicle, record=None, order="ours"):
    """A QGroundControl parameter file (tab-separated ``1 1 NAME VALUE TYPE``) of :func:`px4_parameters`.

    Lines starting with ``#`` (QGroundControl skips them) say what made it
    and the frame mapping; ``record`` (a provenance record) is written as
    one of them.

    Parameters
    ----------
    vehicle : Vehicle
    record : dict, optional
        Provenance record (:func:`ionocraft.io.outputs.provenance`).
    order : {'ours', 'px4'}, optional
        Rotor numbering (see :func:`px4_parameters`).  Comment lines say how
        the rotors compare with PX4's stock Quad X (:func:`px4_quad_x_mapping`).

    Returns
    -------
    str
    """
    mapping = px4_quad_x_mapping(vehicle)
    numbering = "PX4 ROTORn is ionocraft thruster n+1"
    if order == "px4":
        numbering = "rotors in PX4's Quad X order: " + ", ".join(
            f"PX4 ROTOR{k - 1} (motor {k}) is ionocraft thruster {n}" for n, k in
            sorted(enumerate(mapping.get("px4_motor", []), 1), key=lambda p: p[1]))
    lines = [f"# PX4 control allocation of {vehicle.name} written by ionocraft "
             "(QGroundControl: Parameters > Tools > Load from file)",
             "# frame: ionocraft body x forward, y left, z up -> PX4 FRD: PX = x, PY = -y, PZ = -z; axis likewise;",
             "# KM = -(ionocraft reaction_torque): our positive reaction torque turns the body counter-clockwise "
             "seen from above, so its rotor spins clockwise, which PX4 writes KM < 0",
             f"# CT = max_thrust (N at full command: PX4's command is 0..1); {numbering}"]
    lines += [f"# PX4 Quad X: {line}" for line in mapping["text"]]
    if record is not None:
        lines.append("# ionocraft provenance: " + provenance_json(record))
    lines.append("#")
    lines.append("# Vehicle-Id Component-Id Name Value Type")
    for name, value, kind in px4_parameters(vehicle, order):
        text = str(int(value)) if kind == _INT32 else f"{value:.9g}"
        lines.append(f"1\t1\t{name}\t{text}\t{kind}")
    return "\n".join(lines) + "\n"


def read_px4_params(path):
    """``{name: value}`` of a QGroundControl .params file (comments skipped).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict
    """
    out = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            _, _, name, value, kind = line.rstrip("\n").split("\t")
            out[name] = int(value) if int(kind) == _INT32 else float(value)
    return out
