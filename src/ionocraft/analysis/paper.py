"""Reproduction of sections II and III of the source paper (``ionocraft paper``).

Everything printed is computed: the equations of motion are the symbolic
form of :mod:`ionocraft.model.dynamics` evaluated on the presets, the hover
thrusts come from the symbolic trim, A and B from the symbolic
linearization, the ranks from :func:`ionocraft.analysis.linear_controllability.controllability`
and the rank conditions from :func:`ionocraft.analysis.linear_controllability.rank_conditions`.
The symbolic texts take SymPy seconds to derive; they are kept in the results
cache (:func:`symbolic_texts`, :mod:`ionocraft.io.cache`), so later runs print
the same text without SymPy.
"""

from __future__ import annotations

import numpy as np

from ..errors import HoverInfeasibleError
from ..io.cache import cached_json, package_sources, vehicle_key
from ..model.dynamics import symbolic_derivative
from ..model.linearization import jacobians, symbolic_linearization
from ..model.states import STATE_NAMES
from ..model.trim import hover_trim
from ..model.vehicle import load_vehicle
from .linear_controllability import controllability, rank_conditions
from .summary import format_matrix

__all__ = ["paper_report", "rank_table", "symbolic_texts", "thrust_equations", "ALPHA_VALUES", "C_VALUES"]

#: Tilt angles (rad) of the rank table.
ALPHA_VALUES = (0.0, 1e-6, 1e-3, 0.1, 0.3, 0.6, 1.0, 1.4)
#: Rotor-torque couplings C (m) of the rank table.
C_VALUES = (0.0, 1e-6, 1e-4, 3.3913e-3, 1e-2)

_GREEK = ("pitch (paper: theta, about body y), roll (paper: psi, about body x), "
          "yaw (paper: phi, about body z)")


def _pretty(expr):
    import sympy

    return sympy.pretty(expr, use_unicode=False, wrap_line=False)


def thrust_equations(vehicle, model="paper"):
    """Body wrench and state derivative in the thrusts F1..FN, symbolic in the vehicle's parameters.

    Damping enters as symbols ``B_x ... B_yaw``; the state as symbols named
    after :data:`ionocraft.model.states.STATE_NAMES`.

    Parameters
    ----------
    vehicle : Vehicle
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    wrench : sympy.Matrix, shape (6, 1)
        Body force and torque about the centre of mass.
    derivative : sympy.Matrix, shape (12, 1)
    symbolic_vehicle : SymbolicVehicle
        The vehicle's quantities in its parameter symbols.
    """
    import sympy

    sv = vehicle.symbolic()
    thrusts = sympy.symbols(f"F1:{vehicle.n_thrusters + 1}", real=True)
    state = sympy.symbols(STATE_NAMES, real=True)
    damping = sympy.symbols("B_x B_y B_z B_roll B_pitch B_yaw", nonnegative=True)
    wrench = sv.allocation * sympy.Matrix(thrusts)
    f = symbolic_derivative(model, state, list(wrench), sv.mass, sv.inertia, damping, sv.gravity)
    return wrench, f, sv


def _equations(vehicle):
    """Second-order equations of the `paper` model in the thrusts F1..FN, with damping symbols."""
    import sympy

    _, f, _ = thrust_equations(vehicle, "paper")
    labels = ("x_ddot", "y_ddot", "z_ddot", "pitch_ddot", "roll_ddot", "yaw_ddot")
    lines = []
    for label, row in zip(labels, (1, 3, 5, 7, 9, 11)):
        expr = sympy.simplify(sympy.factor_terms(f[row]))
        lines.append(f"  {label:<10} = {sympy.sstr(expr)}")
    return lines


def rank_table(alphas=ALPHA_VALUES, couplings=C_VALUES, model="paper"):
    """Kalman rank of the presets against alpha (EHDAV) and C (quadcopter).

    Parameters
    ----------
    alphas : sequence of float
        Tilt angles (rad) for ``paper-ehdav``.
    couplings : sequence of float
        Couplings C (m) for ``paper-quadcopter``.
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    list of dict
        Rows with keys ``vehicle``, ``parameter``, ``value``, ``rank``,
        ``uncontrollable_states`` and ``hover_feasible`` (False when the
        thrust that holds hover exceeds the limits; the rank is then the
        linearization's at that thrust, the paper's limit-free reading).

    Examples
    --------
    >>> [row["rank"] for row in rank_table(alphas=(0.0, 0.3), couplings=())]
    [10, 12]
    """
    rows = []
    for vehicle_name, name, values in (("paper-ehdav", "alpha", alphas), ("paper-quadcopter", "C", couplings)):
        for value in values:
            v = load_vehicle(vehicle_name, {name: value})
            try:
                thrust, feasible = hover_trim(v).thrust, True
            except HoverInfeasibleError as exc:
                if exc.required_thrust is None:
                    raise
                thrust, feasible = exc.required_thrust, False
            a, b = jacobians(v, thrust=thrust, model=model)
            res = controllability(a, b, pbh=False)
            rows.append({"vehicle": vehicle_name, "parameter": name, "value": float(value),
                         "rank": res.rank, "uncontrollable_states": res.uncontrollable_states,
                         "hover_feasible": feasible})
    return rows


def _symbolic_texts(vehicle):
    """The printed symbolic results of one section: equations, hover thrusts, A, B, rank condition."""
    lin = symbolic_linearization(vehicle, model="paper", damping="zero")
    cond = rank_conditions(lin.A, lin.B, lin.assumptions, lin.symbols)
    texts = {"equations": _equations(vehicle),
             "hover": ", ".join(sorted({str(h) for h in lin.hover_thrust})) if lin.hover_thrust else "(not unique)",
             "A": _pretty(lin.A), "B": _pretty(lin.B), "condition": cond.describe(),
             "factors": [str(f) for f in cond.factors], "discarded": [str(f) for f in cond.discarded]}
    return texts, lin


def _valid_texts(record):
    """Whether a kept record of :func:`symbolic_texts` has every text."""
    sections = [record["sections"][k] for k in ("quadcopter", "ehdav")]
    return type(record["same_a"]) is bool and all(
        all(isinstance(t[k], str) for k in ("hover", "A", "B", "condition"))
        and all(isinstance(line, str) for k in ("equations", "factors", "discarded") for line in t[k])
        for t in sections)


def symbolic_texts(quad, ehdav):
    """The symbolic part of the report, as text: kept in the results cache between runs.

    Deriving and simplifying the equations, A, B and the rank conditions of
    both vehicles with SymPy takes seconds; the texts are kept in the
    results cache (:mod:`ionocraft.io.cache`), keyed by both vehicles' files
    and parameters (:func:`~ionocraft.io.cache.vehicle_key` without values:
    they are symbols) and the sources, so a later run prints the same text
    without SymPy.

    Parameters
    ----------
    quad, ehdav : Vehicle
        The vehicles of sections II and III.

    Returns
    -------
    dict
        ``sections``: ``quadcopter`` and ``ehdav`` to ``equations`` (lines),
        ``hover``, ``A``, ``B`` (pretty-printed), ``condition``,
        ``factors`` and ``discarded``; ``same_a``: whether the symbolic A
        matrices are equal.
    """
    def compute():
        import sympy

        quad_texts, quad_lin = _symbolic_texts(quad)
        ehdav_texts, ehdav_lin = _symbolic_texts(ehdav)
        same_a = sympy.simplify(quad_lin.A - ehdav_lin.A) == sympy.zeros(12, 12)
        return {"sections": {"quadcopter": quad_texts, "ehdav": ehdav_texts}, "same_a": bool(same_a)}

    key = (vehicle_key(quad, values=False), vehicle_key(ehdav, values=False))
    return cached_json("paper-symbolic", key,
                       package_sources("model", "analysis/paper.py", "analysis/linear_controllability.py"), compute,
                       valid=_valid_texts)


def _section(title, vehicle, equation_refs, texts):
    a_num, b_num = jacobians(vehicle)
    res = controllability(a_num, b_num)
    a_rb, b_rb = jacobians(vehicle, model="rigid_body")
    lines = [title, "=" * len(title), "", vehicle.describe(), "",
             f"Equations of motion, model 'paper' ({equation_refs['eom']}; torque / inertia reading,",
             "with linear damping B_*):"]
    lines += texts["equations"]
    lines += ["", f"Hover ({equation_refs['hover']}): F_i = " + texts["hover"]]
    trim = hover_trim(vehicle)
    lines.append("  numerically: " + ", ".join(f"{u:.6g} N" for u in trim.thrust)
                 + f"   (m g = {vehicle.weight:.6g} N)")
    lines += ["", f"A at hover, damping neglected ({equation_refs['A']}, not printed in the paper):",
              texts["A"], "", f"B at hover ({equation_refs['B']}):", texts["B"], "",
              "Numeric B at the default parameters:",
              format_matrix(b_num, STATE_NAMES, [f"F{i + 1}" for i in range(vehicle.n_thrusters)], width=11), "",
              res.summary(), "",
              "Symbolic rank condition (from PBH Gram determinants): " + texts["condition"],
              "  factors: " + ", ".join(texts["factors"])
              + "   (nonzero by assumption: " + (", ".join(texts["discarded"]) or "none") + ")",
              f"Model 'rigid_body' at hover: max |A_rigid - A_paper| = {np.abs(a_rb - a_num).max():.3g}, "
              f"max |B_rigid - B_paper| = {np.abs(b_rb - b_num).max():.3g}", ""]
    return lines


def paper_report():
    """The text printed by ``ionocraft paper``.

    Returns
    -------
    str
    """
    quad = load_vehicle("paper-quadcopter")
    ehdav = load_vehicle("paper-ehdav")
    symbolic = symbolic_texts(quad, ehdav)
    quad_texts, ehdav_texts = symbolic["sections"]["quadcopter"], symbolic["sections"]["ehdav"]
    out = ["Controllability of an Electrohydrodynamic Aerial Vehicle Using Angled Thrusters",
           "reproduced by ionocraft (sections II and III)", "",
           "State (eqs. 2-4): " + ", ".join(STATE_NAMES),
           "Angles: " + _GREEK + "; R = Rz(yaw) Ry(pitch) Rx(roll) (eq. 5), z up.",
           "Inputs: thrust F_i of each thruster (N).", ""]
    out += _section("II. Quadcopter (paper-quadcopter)", quad,
                    {"eom": "eqs. 8-17", "hover": "eq. 19", "A": "eq. 20", "B": "eq. 21"}, quad_texts)
    out += _section("III. EHDAV with angled thrusters (paper-ehdav)", ehdav,
                    {"eom": "eqs. 23-28", "hover": "eq. 30", "A": "eq. 31", "B": "eq. 32"}, ehdav_texts)
    out += ["Paper: 'the A matrices for the standard quadcopter and the EHDAV are exactly the same':",
            f"  symbolic A_quadcopter - A_EHDAV == 0: {symbolic['same_a']}",
            "Note: the first row of eq. 32 as printed has five entries; it is four zeros (above).", "",
            "Rank of the Kalman matrix (eq. 22) against the tilt alpha and the coupling C",
            "(scaled SVD rank; see ionocraft.analysis.linear_controllability):", "",
            f"  {'vehicle':<18}{'parameter':<11}{'value':>12}{'rank':>6}  uncontrollable"]
    table = rank_table()
    for row in table:
        note = "" if row["hover_feasible"] else "   (hover needs more than max_thrust)"
        out.append(f"  {row['vehicle']:<18}{row['parameter']:<11}{row['value']:>12.4g}{row['rank']:>6}  "
                   + (", ".join(row["uncontrollable_states"]) or "-") + note)
    at_zero = [r for r in table if r["value"] == 0.0]            # the rank drop: alpha = 0 and C = 0
    if {r["vehicle"] for r in at_zero} != {"paper-ehdav", "paper-quadcopter"}:
        at_zero = rank_table(alphas=(0.0,), couplings=(0.0,))
    lost = sorted({tuple(r["uncontrollable_states"]) for r in at_zero})
    out += ["", "Conclusion, as computed:",
            f"  paper-quadcopter: {quad_texts['condition']}",
            f"  paper-ehdav:      {ehdav_texts['condition']}",
            "  at the rank drop the uncontrollable states are: " + "; ".join(", ".join(x) for x in lost)]
    return "\n".join(out)
