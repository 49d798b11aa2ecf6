"""The paper's analysis of one vehicle: hover, A and B, rank, uncontrollable states.

:func:`analyze` bundles :func:`~ionocraft.model.trim.hover_trim`,
:func:`~ionocraft.model.linearization.jacobians`,
:func:`~ionocraft.analysis.linear_controllability.controllability` and (optionally) the
symbolic rank conditions into one :class:`Analysis`, which the command line
prints as text or JSON.  The rank condition's text is kept in the results
cache (:func:`symbolic_rank_condition`), so only the first run derives it
with SymPy.

>>> from ionocraft.model.vehicle import load_vehicle
>>> result = analyze(load_vehicle("paper-quadcopter", {"C": 0}), symbolic=False)
>>> result.controllability.rank, result.controllability.uncontrollable_states
(10, ['yaw', 'yaw_dot'])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..io.cache import cached_json, package_sources, vehicle_key
from ..io.display import RichDisplay
from ..io.outputs import atomic_write, jsonable, provenance, provenance_json
from ..io.reprs import short_repr
from ..model.dynamics import check_model
from ..model.linearization import jacobians, symbolic_linearization
from ..model.states import STATE_NAMES, STATE_UNITS, input_names
from ..model.trim import HoverTrim, hover_trim
from .linear_controllability import (
    ControllabilityResult,
    controllability,
    rank_conditions,
)

__all__ = ["Analysis", "analyze", "format_matrix", "symbolic_rank_condition"]


@dataclass(frozen=True, eq=False)
class Analysis(RichDisplay):
    """Result of :func:`analyze`.

    Attributes
    ----------
    vehicle : Vehicle
    model : str
    trim : HoverTrim
    A, B : numpy.ndarray
        Hover linearization (per state, per N of thrust).
    controllability : ControllabilityResult
    rank_condition : str or None
        The symbolic rank condition in words, or None when not computed.
    """

    vehicle: object
    model: str
    trim: HoverTrim
    A: np.ndarray
    B: np.ndarray
    controllability: ControllabilityResult
    rank_condition: str | None = None

    def __repr__(self):
        """One line: vehicle, model, rank (``text()``: the full report)."""
        c = self.controllability
        return short_repr(self, repr(self.vehicle.name), f"model {self.model}",
                          f"rank {c.rank} of {c.n_states}", "controllable" if c.controllable else
                          "uncontrollable: " + ", ".join(c.uncontrollable_states))

    def _display_title(self):
        return f"analysis of {self.vehicle.name} (model {self.model})"

    def _display_rows(self):
        c = self.controllability
        names = [f"thrust_{i + 1}" for i in range(len(self.trim.thrust))]
        rows = [("hover thrust " + n, u, "N") for n, u in zip(names, self.trim.thrust)]
        rows += [("total thrust / weight", float(self.trim.thrust.sum()) / self.vehicle.weight, ""),
                 ("controllability rank", f"{c.rank} of {c.n_states}", ""),
                 ("controllable at hover", c.controllable, ""),
                 ("uncontrollable states", list(c.uncontrollable_states), "")]
        if self.rank_condition:
            rows.append(("rank condition", self.rank_condition, ""))
        return rows

    def to_mat(self, path, extra=None):
        """Write the hover linearization as a MATLAB/Octave ``.mat`` file (``scipy.io.savemat``, format 5).

        Variables: ``A`` (12 x 12), ``B`` (12 x N, per N of thrust), ``x_hover`` (12 x 1), ``u_hover`` (N x 1,
        N), ``state_names``, ``state_units``, ``input_names``, ``input_units`` (cell arrays of char),
        ``controllability_rank``, ``uncontrollable_states`` (cell), ``vehicle``, ``model`` and ``provenance``
        (the JSON record: command, vehicle, overrides, version).  In MATLAB: ``s = load('hover.mat');
        sys = ss(s.A, s.B, eye(12), 0)``.  Written atomically.

        Parameters
        ----------
        path : str or os.PathLike
        extra : dict, optional
            More variables (name to array, number or string), such as the
            controller's gain of :meth:`~ionocraft.control.loops.LoopAnalysis.mat_variables`
            (``analyze --controller --mat``); they may not replace the ones above.
        """
        from scipy.io import savemat

        v = self.vehicle
        record = provenance("linearization", vehicle=v, model=self.model,
                            settings={"state_names": list(STATE_NAMES), "hover_thrust_N": self.trim.thrust.tolist()})

        def cells(items):
            out = np.empty((len(items), 1), dtype=object)
            for i, item in enumerate(items):
                out[i, 0] = str(item)
            return out

        data = {"A": self.A, "B": self.B, "x_hover": self.trim.state.reshape(-1, 1),
                "u_hover": self.trim.thrust.reshape(-1, 1),
                "state_names": cells(STATE_NAMES), "state_units": cells(STATE_UNITS),
                "input_names": cells(input_names(v.n_thrusters)), "input_units": cells(["N"] * v.n_thrusters),
                "controllability_rank": float(self.controllability.rank),
                "uncontrollable_states": cells(self.controllability.uncontrollable_states),
                "vehicle": v.name, "model": self.model, "provenance": provenance_json(record)}
        for key, value in (extra or {}).items():
            if key in data:
                raise ValueError(f"to_mat: {key!r} is already written")
            data[key] = value

        def write(tmp):
            with open(tmp, "wb") as fh:
                savemat(fh, data, do_compression=True, oned_as="column")

        atomic_write(path, write)
        return str(path)

    def to_dict(self):
        """JSON-ready dictionary (the ``analyze --json`` output)."""
        v = self.vehicle
        out = {
            "vehicle": v.name,
            "source": v.source,
            "model": self.model,
            "parameters": {n: {"value": p.value, "unit": p.unit} for n, p in v.parameters.items()},
            "state_names": list(STATE_NAMES),
            "state_units": list(STATE_UNITS),
            "input_names": input_names(v.n_thrusters),
            "input_units": ["N"] * v.n_thrusters,
            "hover_thrust": self.trim.thrust.tolist(),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "allocation_matrix": v.allocation_matrix().tolist(),
        }
        out.update(self.controllability.to_dict())
        out["rank_condition"] = self.rank_condition
        return jsonable(out)

    def text(self):
        """Readable multi-line report (the ``analyze`` output)."""
        v = self.vehicle
        names = input_names(v.n_thrusters)
        lines = [v.describe(), "", f"model: {self.model}", "",
                 "hover trim (level, zero velocity):"]
        for name, u, m in zip(names, self.trim.thrust, self.trim.margin):
            lines.append(f"  {name} = {u:.6g} N   (margin to nearest limit {m:.3g} N)")
        lines.append(f"  total {self.trim.thrust.sum():.6g} N for weight {v.weight:.6g} N")
        lines += ["", "A (hover linearization, states in order " + ", ".join(STATE_NAMES) + "):",
                  format_matrix(self.A, STATE_NAMES, STATE_NAMES), "",
                  "B (per N of thrust):", format_matrix(self.B, STATE_NAMES, names), "",
                  self.controllability.summary()]
        if self.rank_condition:
            lines += ["", f"symbolic rank condition (damping neglected): {self.rank_condition}"]
        return "\n".join(lines)


def analyze(vehicle, model="paper", symbolic=True):
    """Hover trim, linearization and controllability of one vehicle.

    Parameters
    ----------
    vehicle : Vehicle
    model : {'paper', 'rigid_body'}, optional
    symbolic : bool, optional
        Also derive the symbolic rank condition in the vehicle's parameters
        (default True; about a second with SymPy the first time, then read
        from the results cache: :func:`symbolic_rank_condition`).

    Returns
    -------
    Analysis

    Raises
    ------
    HoverInfeasibleError
        If the vehicle cannot hover within its thrust limits.
    """
    check_model(model)
    trim = hover_trim(vehicle)
    a, b = jacobians(vehicle, trim.state, trim.thrust, model)
    result = controllability(a, b)
    condition = symbolic_rank_condition(vehicle, model) if symbolic else None
    return Analysis(vehicle=vehicle, model=model, trim=trim, A=a, B=b,
                    controllability=result, rank_condition=condition)


def symbolic_rank_condition(vehicle, model="paper"):
    """The symbolic rank condition of a vehicle in words, damping neglected (``analyze``'s ``rank_condition``).

    :func:`~ionocraft.analysis.linear_controllability.rank_conditions` of
    :func:`~ionocraft.model.linearization.symbolic_linearization` (about a
    second with SymPy); the text is kept in the results cache
    (:mod:`ionocraft.io.cache`), keyed by the vehicle's file and parameters
    (:func:`~ionocraft.io.cache.vehicle_key` without values: they are
    symbols), the model and the sources, so later runs neither derive it nor
    import SymPy.

    Parameters
    ----------
    vehicle : Vehicle
    model : {'paper', 'rigid_body'}, optional

    Returns
    -------
    str
    """
    check_model(model)

    def compute():
        lin = symbolic_linearization(vehicle, model=model, damping="zero")
        return {"rank_condition": rank_conditions(lin.A, lin.B, lin.assumptions, lin.symbols).describe()}

    record = cached_json("rank-condition", (vehicle_key(vehicle, values=False), model, "zero"),
                         package_sources("model", "analysis/linear_controllability.py", "analysis/summary.py"), compute,
                         valid=lambda r: isinstance(r["rank_condition"], str), label=model)
    return record["rank_condition"]


def format_matrix(matrix, row_names, col_names, width=10):
    """Format a numeric matrix with row and column labels.

    Parameters
    ----------
    matrix : array_like, shape (r, c)
    row_names : sequence of str, length r
    col_names : sequence of str, length c
    width : int, optional
        Smallest column width in characters (default 10); a column is wider
        where a number or name needs it, so neighbours never touch.

    Returns
    -------
    str

    >>> print(format_matrix(np.eye(2), ["a", "b"], ["u", "v"], width=6))
                u     v
    a           1     0
    b           0     1
    >>> print(format_matrix([[2.687e6, -2.687e6]], ["yaw_dot"], ["thrust_1", "thrust_2"], width=8))
                thrust_1  thrust_2
    yaw_dot    2.687e+06 -2.687e+06
    """
    matrix = np.asarray(matrix)
    label = max(len(str(r)) for r in row_names) + 2
    cells = [[_cell(x) for x in row] for row in matrix]
    widths = [max([width] + [len(str(c)) + 1] + [len(r[j]) + 1 for r in cells]) for j, c in enumerate(col_names)]
    head = " " * label + "".join(f"{str(c):>{w}}" for c, w in zip(col_names, widths))
    rows = [head]
    for name, row in zip(row_names, cells):
        rows.append(f"{str(name):<{label}}" + "".join(f"{c:>{w}}" for c, w in zip(row, widths)))
    return "\n".join(rows)


def _cell(x):
    if x == 0:
        return "0"
    if abs(x - round(x)) < 1e-12 and abs(x) < 1e6:
        return f"{int(round(x))}"
    return f"{x:.4g}"
