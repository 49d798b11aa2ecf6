"""One self-contained HTML report of a vehicle (``ionocraft report VEHICLE --out DIR``).

:func:`build_report` runs, for one vehicle, everything the package knows how
to say about it and writes a single HTML file that needs nothing else to open
(no network, no other file): CSS inline, figures as base64 PNG ``data:`` URIs,
and a Content-Security-Policy that forbids the page from loading anything.
Sections, in order (:data:`SECTIONS`):

1. **Vehicle**: rigid-body data, parameters with units, ranges and sources,
   thrusters, allocation matrix.
2. **Paper's analysis** (:func:`ionocraft.analysis.summary.analyze` and the symbolic
   route of :mod:`ionocraft.model.linearization`): the model's equations (computed
   from the single model source), hover trim, A and B (numeric and
   symbolic), Kalman rank with its tolerance and margin, uncontrollable
   states, PBH, the symbolic rank condition.
3. **Sizing** (:func:`ionocraft.analysis.sizing.size_vehicle`): hover thrust and,
   where the file has ``[electrical]`` data, current, voltage and power;
   thrust-to-weight, largest hover tilt.
4. **Control authority** (:mod:`ionocraft.analysis.authority`): ACAI (SI and
   normalized), Brammer's positive controllability, Gramian, every single
   thruster failure.
5. **Best tilt** (:func:`ionocraft.analysis.tilt.tilt_sweep`, only for a vehicle with
   a parameter named ``alpha``): the sweep figure and the best alpha.
6. **Nonlinear accessibility** (:func:`ionocraft.analysis.lie.accessibility`): rank,
   the brackets that add directions, missing states, conserved quantities.
7. **Simulated scenarios** (:func:`ionocraft.simulation.simulate`):
   hover-recovery, position-step and yaw-step under the hover LQR (on the
   controllable subsystem when the linearization is uncontrollable, and the
   report says so), and the open-loop ``bracket-yaw`` maneuver (``rigid_body``
   model) on the flat vehicle: the vehicle itself when no thruster makes yaw
   torque, else its ``alpha = 0`` counterpart when it has a tilt ``alpha``,
   else skipped with the reason.

Every section (and every independent part of one) degrades on its own: an
:class:`~ionocraft.errors.IonocraftError` (a vehicle that cannot hover, an
uncontrollable linearization where one is needed) becomes its one-line reason
in the page and the rest of the report is still produced.  Any other
exception is a bug: the section shows "internal error" with the exception,
its status is ``'error'`` and the command exits with status 1.

A tiny inline script, run on ``load``, records on ``<body>`` how many images
decoded (``data-figures-loaded``) next to how many were embedded
(``data-figures-expected``): the test renders the page in headless Chromium
and compares them.

>>> png_data_uri(b"\\x89PNG")
'data:image/png;base64,iVBORw=='
"""

from __future__ import annotations

import base64
import datetime
import html
import io
import math
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import IonocraftError, ParameterError
from ..model.states import DAMPING_NAMES, DAMPING_UNITS, STATE_NAMES, STATE_UNITS, WRENCH_NAMES, WRENCH_UNITS

__all__ = ["SECTIONS", "ReportSection", "Report", "build_report", "png_data_uri", "DEFAULT_TILT_GRID"]

#: Section ids and headings, in order.
SECTIONS = (
    ("vehicle", "Vehicle"),
    ("analysis", "Paper's analysis"),
    ("sizing", "Sizing"),
    ("authority", "Control authority"),
    ("tilt", "Best tilt"),
    ("accessibility", "Nonlinear accessibility"),
    ("simulation", "Simulated scenarios"),
)

#: Tilt grid of the report's sweep (rad): 0 to 80 deg in 2-degree steps (modest, about 0.3 s).
DEFAULT_TILT_GRID = (0.0, math.radians(80.0), 41)

_CLOSED_LOOP = ("hover-recovery", "position-step", "yaw-step")
#: Resolution of the report's figures (about 1100 px across for a 10-inch figure: legible legends).
_DPI = 110


# --------------------------------------------------------------------------- HTML helpers

class _Html(str):
    """Text that is already HTML (not escaped again)."""


def _e(text):
    """Escape text for HTML (quotes too); pass :class:`_Html` through."""
    if isinstance(text, _Html):
        return text
    return _Html(html.escape(str(text), quote=True))


def _p(text, cls=None):
    attr = f' class="{cls}"' if cls else ""
    return _Html(f"<p{attr}>{_e(text)}</p>")


def _verdict(text, good=True):
    """A highlighted one-line verdict (green when good, amber otherwise); text is escaped unless _Html."""
    return _Html(f'<p class="verdict{"" if good else " bad"}">{_e(text)}</p>')


def _ul(items):
    return _Html("<ul>" + "".join(f"<li>{_e(i)}</li>" for i in items) + "</ul>")


def _fmt(x, digits=4):
    """A number for a table: integers exact, others to `digits` significant digits; NaN/None as '-'."""
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0:
        return "0"
    if x.is_integer() and abs(x) < 1e6:
        return str(int(x))
    return f"{x:.{digits}g}"


def _deg(rad, digits=4):
    return "-" if rad is None or not np.isfinite(rad) else f"{math.degrees(rad):.{digits}g} deg"


def _table(header, rows, cls=None, row_header=False):
    """An HTML table; cells are escaped unless :class:`_Html`; zeros of a matrix are dimmed."""
    attr = f' class="{cls}"' if cls else ""
    parts = [f'<div class="scroll"><table{attr}>']
    if header:
        parts.append("<thead><tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr></thead>")
    parts.append("<tbody>")
    for row in rows:
        cells = []
        for j, c in enumerate(row):
            tag = "th" if row_header and j == 0 else "td"
            dim = ' class="z"' if tag == "td" and cls == "matrix" and str(c) == "0" else ""
            cells.append(f"<{tag}{dim}>{_e(c)}</{tag}>")
        parts.append("<tr>" + "".join(cells) + "</tr>")
    parts.append("</tbody></table></div>")
    return _Html("".join(parts))


def _kv(pairs):
    """Two-column table of (label, value) pairs."""
    return _table(None, [(k, v) for k, v in pairs], cls="kv", row_header=True)


def _matrix(matrix, row_names, col_names, fmt=_fmt):
    rows = [[r] + [fmt(x) for x in row] for r, row in zip(row_names, matrix)]
    return _table([""] + list(col_names), rows, cls="matrix", row_header=True)


def _one_line(exc):
    """The exception's message as one line."""
    return " ".join(str(exc).split()) or type(exc).__name__


def png_data_uri(png):
    """A ``data:image/png;base64,...`` URI of PNG bytes.

    Parameters
    ----------
    png : bytes
        The PNG file content.

    Returns
    -------
    str

    >>> png_data_uri(b"ab")
    'data:image/png;base64,YWI='
    """
    return "data:image/png;base64," + base64.b64encode(bytes(png)).decode("ascii")


def _figure_png(fig, dpi=_DPI):
    """PNG bytes of a matplotlib figure, as a 256-colour palette PNG (no metadata: no software URL inside).

    A plot has few colours: the palette (Pillow's median-cut quantizer, no
    dithering; it keeps white white and light panes grey) looks the same at
    about a third of the bytes, which keeps the self-contained page small at
    a legible resolution.
    """
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    buf.seek(0)
    with Image.open(buf) as im:
        palette = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                             dither=Image.Dither.NONE)
    out = io.BytesIO()
    palette.save(out, format="PNG")
    return out.getvalue()


def _png_size(png):
    """(width, height) from a PNG's IHDR chunk."""
    if len(png) < 24 or png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


# --------------------------------------------------------------------------- results

@dataclass
class ReportSection:
    """One section of a report.

    Attributes
    ----------
    id : str
        Anchor id (one of :data:`SECTIONS`).
    title : str
        Heading.
    status : str
        ``'ok'``; ``'partial'`` (a part of it could not be computed, the
        reason is shown); ``'failed'`` (nothing could be computed: `reason`);
        ``'skipped'`` (does not apply to this vehicle: `reason`); ``'error'``
        (an internal error, a bug: `reason`).
    reason : str or None
        One line: why the section (or its first failed part) is not complete.
    seconds : float
        Wall time spent on it.
    """

    id: str
    title: str
    status: str = "ok"
    reason: str | None = None
    seconds: float = 0.0
    body: list = field(default_factory=list, repr=False)

    def add(self, *fragments):
        """Append HTML fragments (text is escaped)."""
        self.body.extend(_e(f) if not isinstance(f, _Html) else f for f in fragments)

    def to_dict(self):
        """JSON-ready dictionary."""
        return {"id": self.id, "title": self.title, "status": self.status, "reason": self.reason,
                "seconds": self.seconds}


@dataclass(frozen=True, eq=False)
class Report:
    """Result of :func:`build_report`.

    Attributes
    ----------
    path : str
        The HTML file written.
    sections : list of ReportSection
    n_figures : int
        Figures embedded.
    seconds : float
        Wall time of the whole build.
    vehicle_name : str
    model : str
    hover_feasible : bool
        Whether the vehicle can hover within its thrust limits (the command
        exits 1 when it cannot: the page is written and says why).
    provenance : dict
        What produced the page (also in the page: ``<meta
        name="ionocraft-provenance">`` and its footer).
    """

    path: str
    sections: list
    n_figures: int
    seconds: float
    vehicle_name: str
    model: str
    hover_feasible: bool = True
    provenance: dict = field(default_factory=dict)

    @property
    def ok(self):
        """True when no section had an internal error."""
        return not any(s.status == "error" for s in self.sections)

    def to_dict(self):
        """JSON-ready dictionary (the ``report --json`` output)."""
        return {"report": self.path, "vehicle": self.vehicle_name, "model": self.model,
                "sections": [s.to_dict() for s in self.sections], "figures": self.n_figures,
                "seconds": self.seconds, "hover_feasible": self.hover_feasible, "provenance": self.provenance}


class _Progress:
    def __init__(self, enabled, label):
        self.enabled = bool(enabled)
        self.label = label

    def start(self, k, n, title):
        if self.enabled:
            print(f"report {self.label}: [{k}/{n}] {title} ...", end="", file=sys.stderr, flush=True)

    def done(self, seconds, status):
        if self.enabled:
            extra = "" if status == "ok" else f" ({status})"
            print(f" {seconds:.1f} s{extra}", file=sys.stderr, flush=True)


class _Context:
    """What the sections share: the vehicle, options, figures and facts for the summary."""

    def __init__(self, vehicle, model, tilt_grid, lie_depth, symbolic, dpi):
        self.vehicle = vehicle
        self.model = model
        self.tilt_grid = tilt_grid
        self.lie_depth = lie_depth
        self.symbolic = symbolic
        self.dpi = dpi
        self.n_figures = 0
        self.facts = {}          # label -> text, for the summary at the top
        self.cache = {}

    def figure(self, png, alt, caption):
        """An embedded figure from PNG bytes."""
        width, height = _png_size(png)
        self.n_figures += 1
        return _Html(f'<figure><img src="{png_data_uri(png)}" alt="{_e(alt)}" width="{width}" '
                     f'height="{height}"><figcaption>{_e(caption)}</figcaption></figure>')

    def mpl_figure(self, fig, alt, caption):
        return self.figure(_figure_png(fig, self.dpi), alt, caption)

    def hover(self):
        """(trim, None) or (None, HoverInfeasibleError), computed once."""
        if "hover" not in self.cache:
            from ..errors import HoverInfeasibleError
            from ..model.trim import hover_trim

            try:
                self.cache["hover"] = (hover_trim(self.vehicle), None)
            except HoverInfeasibleError as exc:
                self.cache["hover"] = (None, exc)
        return self.cache["hover"]


def _attempt(sec, label, fn):
    """Run one independent part of a section; an IonocraftError becomes its one-line reason."""
    try:
        return fn()
    except IonocraftError as exc:
        reason = f"{label}: {_one_line(exc)}"
        sec.add(_Html(f'<p class="reason"><strong>{_e(label)}</strong> not computed: {_e(_one_line(exc))}</p>'))
        if sec.status == "ok":
            sec.status = "partial"
            sec.reason = reason
        return None


# --------------------------------------------------------------------------- 1. vehicle

def _section_vehicle(ctx, sec):
    from ..model.vehicle import vehicle_from_spec

    v = ctx.vehicle
    try:
        defaults = vehicle_from_spec(dict(v.spec), source=v.source).parameters
    except IonocraftError:
        defaults = {}
    sec.add(_p(f"{v.name}" + (f" ({v.source})" if v.source and v.source != v.name else "")
               + (f": {v.description}" if v.description else "")))
    inertia = ", ".join(_fmt(j) for j in v.inertia)
    pairs = [("mass", f"{_fmt(v.mass)} kg"), ("gravity", f"{_fmt(v.gravity)} m/s^2"),
             ("weight m g", f"{_fmt(v.weight)} N"),
             ("inertia about body x (roll), y (pitch), z (yaw)", f"{inertia} kg m^2"),
             ("damping", ", ".join(f"{n} {_fmt(d)} {u}" for n, d, u in zip(DAMPING_NAMES, v.damping, DAMPING_UNITS))
              if np.any(v.damping) else "none (zero, as in the paper's hover linearization)"),
             ("thrusters", str(v.n_thrusters))]
    sec.add(_kv(pairs))
    if v.parameters:
        rows = []
        for name, p in v.parameters.items():
            default = defaults.get(name)
            set_note = "" if default is None or default.value == p.value else f" (set; default {_fmt(default.value, 6)})"
            lo = "-inf" if p.lower is None else _fmt(p.lower, 6)
            hi = "inf" if p.upper is None else _fmt(p.upper, 6)
            rows.append([name, p.symbol or "-", _fmt(p.value, 6) + set_note, p.unit or "-", f"({lo}, {hi})",
                         p.description or "-", p.source or "-"])
        sec.add(_Html("<h3>Parameters</h3>"),
                _table(["name", "symbol", "value", "unit", "allowed (open)", "description", "source"], rows))
    else:
        sec.add(_p("The vehicle file declares no parameters."))
    rows = []
    for i, t in enumerate(v.thrusters):
        e = t.electrical
        elec = "-" if e is None else (f"gap {_fmt(e.gap)} m, onset {_fmt(e.onset_voltage)} V, C {_fmt(e.townsend_C)} "
                                      f"A/V^2, beta {_fmt(e.beta)}, mobility {_fmt(e.mobility)} m^2/(V s), "
                                      f"max {_fmt(e.max_voltage)} V")
        rows.append([t.name or f"thrust_{i + 1}", "[" + ", ".join(_fmt(c) for c in t.position) + "]",
                     "[" + ", ".join(_fmt(c) for c in t.direction) + "]", _fmt(t.reaction_torque),
                     _fmt(t.min_thrust), _fmt(t.max_thrust), elec])
    sec.add(_Html("<h3>Thrusters</h3>"),
            _table(["thruster", "position (m, body)", "direction (body)", "reaction torque (N m/N)",
                    "min thrust (N)", "max thrust (N)", "electrical"], rows))
    sec.add(_Html("<h3>Allocation matrix</h3>"),
            _p("Body wrench per newton of each thruster's thrust (force; torque about the centre of mass): "
               "everything about actuation follows from it."),
            _matrix(v.allocation_matrix(), [f"{n} ({u})" for n, u in zip(WRENCH_NAMES, WRENCH_UNITS)],
                    [t.name or f"thrust_{i + 1}" for i, t in enumerate(v.thrusters)]))


# --------------------------------------------------------------------------- 2. paper's analysis

_MODEL_TEXT = {
    "paper": ("Model 'paper' (eqs. 8-13 and 25-28 in their consistent matrix reading): world-frame translation "
              "m a = R F_body - B v - m g e_z with R = Rz(yaw) Ry(pitch) Rx(roll); each Euler-angle acceleration "
              "is the body torque about its axis over the inertia, with linear damping on the angle rates "
              "(no gyroscopic terms)."),
    "rigid_body": ("Model 'rigid_body' (Newton-Euler): translation as in 'paper'; body rates "
                   "w = E(roll, pitch) [roll', pitch', yaw'] (z-y-x Euler kinematics: w_x = roll' - yaw' sin(pitch), "
                   "w_y = pitch' cos(roll) + yaw' sin(roll) cos(pitch), w_z = -pitch' sin(roll) + "
                   "yaw' cos(roll) cos(pitch)) and J w' = tau - w x (J w) - D w, mapped back to Euler-angle "
                   "accelerations. Singular at pitch = +-90 deg. Same A and B at hover as 'paper'."),
}


def _equations(ctx):
    """Symbolic body wrench and equations of motion (rows computed from the model source)."""
    import sympy

    from ..analysis.paper import thrust_equations

    wrench, f, sv = thrust_equations(ctx.vehicle, ctx.model)
    wrench_rows = [[f"{name} ({unit})", sympy.sstr(sympy.factor_terms(sympy.simplify(w)))]
                   for name, unit, w in zip(WRENCH_NAMES, WRENCH_UNITS, wrench)]
    rows_idx = (1, 3, 5, 7, 9, 11) if ctx.model == "paper" else (1, 3, 5)   # rigid_body rotation: too long
    eom = [[f"d/dt {STATE_NAMES[i]}", sympy.sstr(sympy.factor_terms(f[i]))] for i in rows_idx]
    return wrench_rows, eom, [str(s) for s in sv.inertia]


def _section_analysis(ctx, sec):
    from ..analysis.summary import analyze
    from ..model.states import input_names

    v = ctx.vehicle
    names = input_names(v.n_thrusters)
    sec.add(_Html("<h3>Model</h3>"), _p(_MODEL_TEXT[ctx.model]),
            _p("State (paper eqs. 2-4): " + ", ".join(f"{n} ({u})" for n, u in zip(STATE_NAMES, STATE_UNITS))
               + "; inputs: the thrust F_i of each thruster (N). The paper writes pitch as theta (about body y), "
               "roll as psi (about body x), yaw as phi (about body z)."))

    def equations():
        wrench_rows, eom, inertia = _equations(ctx)
        sec.add(_p("Body wrench in the thrusts F1..F%d (symbolic in the vehicle's parameters):" % v.n_thrusters),
                _table(["component", "expression"], wrench_rows, cls="sym"),
                _p("Equations of motion, damping as symbols B_* (the vehicle's values are in the Vehicle "
                   "section); inertia (x, y, z) = " + ", ".join(inertia) + ":"),
                _table(["", "expression"], eom, cls="sym"))
        if ctx.model == "rigid_body":
            sec.add(_p("Rotational rows of 'rigid_body': J w' = tau - w x (J w) - D w with the torques above "
                       "(printed in that form; expanded in Euler angles they run to several lines each)."))

    _attempt(sec, "model equations", equations)

    lin_cache = {}

    def symbolic_lin():
        from ..model.linearization import symbolic_linearization

        if "lin" not in lin_cache:
            lin_cache["lin"] = symbolic_linearization(v, model=ctx.model, damping="zero")
        return lin_cache["lin"]

    sec.add(_Html("<h3>Hover trim</h3>"))

    def numeric():
        res = analyze(v, model=ctx.model, symbolic=False)
        ctx.cache["analysis"] = res
        trim = res.trim
        from ..analysis.sizing import format_si

        rows = [[n, format_si(u, "N"), format_si(m, "N"), "yes" if lim else "no"]
                for n, u, m, lim in zip(names, trim.thrust, trim.margin, trim.at_limit)]
        sec.add(_table(["thruster", "hover thrust", "margin to nearest limit", "at a limit"], rows),
                _p(f"Total {format_si(float(np.sum(trim.thrust)), 'N')} for the weight {format_si(v.weight, 'N')}; "
                   f"least-norm trim inside the limits ({'unique' if trim.unique else 'not unique'}), "
                   f"residual {_fmt(float(np.max(np.abs(trim.residual))), 3)}."))
        if ctx.symbolic:
            try:
                hover = symbolic_lin().hover_thrust
            except IonocraftError:
                hover = None
            if hover:
                sec.add(_p("Symbolic hover thrust (eq. 19 / eq. 30): " + ", ".join(
                    f"F{i + 1} = {h}" for i, h in enumerate(hover))))
        ctx.facts["hover"] = "feasible: " + ", ".join(format_si(u, "N") for u in trim.thrust)
        return res

    res = _attempt(sec, "hover trim, A and B, Kalman rank", numeric)
    hover_error = ctx.hover()[1]
    if hover_error is not None:
        ctx.facts["hover"] = "INFEASIBLE: " + _one_line(hover_error)
    sec.add(_Html("<h3>Linearization at hover</h3>"))
    if res is not None:
        sec.add(_p(f"A (per state; model '{ctx.model}', the vehicle's damping included):"),
                _matrix(res.A, STATE_NAMES, STATE_NAMES),
                _p("B (per N of thrust):"), _matrix(res.B, STATE_NAMES, names))
    else:
        sec.add(_p("The numeric A and B need the hover trim (reason above)."))
    if ctx.symbolic:
        def symbolic_ab():
            import sympy

            lin = symbolic_lin()
            sec.add(_p("Symbolic A and B at hover, damping neglected (paper eqs. 20-21 and 31-32; the paper "
                       "does not print A, and the first row of its eq. 32 has five entries: it is four zeros):"),
                    _matrix(lin.A.tolist(), STATE_NAMES, STATE_NAMES, fmt=sympy.sstr),
                    _matrix(lin.B.tolist(), STATE_NAMES, names, fmt=sympy.sstr))
        _attempt(sec, "symbolic A and B", symbolic_ab)

    sec.add(_Html("<h3>Controllability (Kalman rank, eq. 22)</h3>"))
    if res is not None:
        c = res.controllability
        ctx.facts["Kalman rank"] = f"{c.rank} of {c.n_states}" + (
            "" if c.controllable else f" (uncontrollable: {', '.join(c.uncontrollable_states)})")
        sec.add(_kv([
            ("Kalman rank", f"{c.rank} of {c.n_states} ({'controllable' if c.controllable else 'NOT controllable'})"),
            ("rank tolerance", f"relative {_fmt(c.rtol, 3)} on the scaled system (absolute {_fmt(c.tolerance, 3)})"),
            ("rank margin", f"smallest singular value kept {_fmt(c.smallest_kept, 3)}, largest dropped "
                            f"{_fmt(c.largest_dropped, 3)} (relative)"),
            ("scaled Kalman matrix SVD", f"rank {c.kalman_rank}; singular values "
                                         + " ".join(_fmt(s, 3) for s in c.singular_values)),
            ("uncontrollable states", ", ".join(c.uncontrollable_states) or "none"),
        ]))
        for d in c.uncontrollable_directions:
            sec.add(_p("uncontrollable direction: " + " + ".join(f"{_fmt(x, 3)} {n}" for n, x in d.items())))
        rows = []
        for p in c.pbh:
            lam = p.eigenvalue
            lam_text = _fmt(lam.real) if lam.imag == 0 else f"{_fmt(lam.real)}{lam.imag:+.4g}j"
            rows.append([lam_text, p.multiplicity, f"{p.rank} of {c.n_states}",
                         "controllable" if p.controllable else "UNCONTROLLABLE mode", _fmt(p.tolerance, 3)])
        sec.add(_p("PBH test per eigenvalue of A (rank of [A - lambda I, B]):"),
                _table(["eigenvalue", "multiplicity", "rank", "verdict", "tolerance"], rows))
    else:
        sec.add(_p("Not computed: it needs the hover trim (reason above). The symbolic rank condition below "
                   "does not depend on the thrust limits."))

    sec.add(_Html("<h3>Symbolic rank condition</h3>"))
    if not ctx.symbolic:
        sec.add(_p("Skipped (symbolic=False)."))
        return

    def condition():
        from ..analysis.linear_controllability import rank_conditions

        lin = symbolic_lin()
        cond = rank_conditions(lin.A, lin.B, lin.assumptions, lin.symbols)
        values = {n: p.value for n, p in v.parameters.items()}
        subs = {lin.symbols[n]: val for n, val in values.items() if n in lin.symbols}
        here, any_holds = [], False
        for eq in cond.conditions:
            try:
                holds = bool(abs(complex((eq.lhs - eq.rhs).subs(subs))) < 1e-12)
            except (TypeError, ValueError):
                continue
            any_holds = any_holds or holds
            at = ", ".join(f"{s} = {_fmt(float(subs[s]), 6)}" for s in sorted(eq.free_symbols, key=str) if s in subs)
            here.append(f"{eq.lhs} = {eq.rhs} {'HOLDS' if holds else 'does not hold'} at this vehicle's {at}")
        ctx.facts["rank condition"] = cond.describe() + (" (holds here)" if any_holds else "")
        sec.add(_p("From the factored PBH Gram determinants det(M M^T), M = [A - lambda I, B], of the symbolic "
                   "A and B (damping neglected), solved inside the parameters' allowed ranges:"),
                _verdict(cond.describe(), good=cond.generic_rank_full and not any_holds),
                _kv([("factors", ", ".join(str(f) for f in cond.factors) or "none"),
                     ("nonzero by the parameters' assumptions", ", ".join(str(f) for f in cond.discarded) or "none"),
                     ("eigenvalues tested", ", ".join(str(x) for x in cond.eigenvalues) or "none")]))
        if here:
            sec.add(_ul(here))

    _attempt(sec, "symbolic rank condition", condition)


# --------------------------------------------------------------------------- 3. sizing

def _section_sizing(ctx, sec):
    from ..analysis.sizing import format_si, size_vehicle

    v = ctx.vehicle
    r = size_vehicle(v, tilt_parameter="alpha")
    names = [t.name or f"thrust_{i + 1}" for i, t in enumerate(v.thrusters)]
    sec.add(_verdict(r.verdict, good=r.can_hover))
    known = r.electrics
    elec = known != "unknown"
    sec.add(_p(f"Electrical data: {known}." + (
        "" if known == "known" else " Current, voltage and power need the vehicle file's [electrical] data "
                                    "(gap, Townsend coefficients, loss factor)"
                                    + ("; they are shown as '-' where it is missing." if elec else
                                       ": this file has none, so only thrusts are shown."))))
    if r.can_hover:
        rows = [[n, format_si(r.hover_thrust[i], "N"), format_si(r.hover_current[i], "A"),
                 format_si(r.hover_voltage[i], "V"), format_si(r.hover_power[i], "W"),
                 format_si(r.hover_thrust_per_watt[i], "N/W")] for i, n in enumerate(names)]
        rows.append(["total", format_si(float(np.sum(r.hover_thrust)), "N"), format_si(r.hover_current_total, "A"),
                     "", format_si(r.hover_power_total, "W"), format_si(r.hover_thrust_per_watt_total, "N/W")])
        rows = [[c.replace("unknown", "-") for c in row] if elec else row[:2] for row in rows]
        header = ["thruster", "thrust", "current", "voltage", "power", "thrust/W"]
        sec.add(_Html("<h3>At hover</h3>"), _table(header if elec else header[:2], rows))
    else:
        sec.add(_p("No hover: the table at hover is not computed (see the verdict)."))
        if r.required_thrust is not None:
            sec.add(_p("Thrust hover would need: " + ", ".join(format_si(u, "N") for u in r.required_thrust)))
    rows = [[n, format_si(r.max_thrust[i], "N"), format_si(r.max_current[i], "A"), format_si(r.max_voltage[i], "V"),
             format_si(r.max_power[i], "W")] for i, n in enumerate(names)]
    rows = [[c.replace("unknown", "-") for c in row] if elec else row[:2] for row in rows]
    header = ["thruster", "thrust", "current", "voltage", "power"]
    sec.add(_Html("<h3>At maximum thrust</h3>"), _table(header if elec else header[:2], rows))
    pairs = [("thrust-to-weight (sum of max thrust / weight)", _fmt(r.thrust_to_weight)),
             ("max hover tilt arccos(W / sum F_max)",
              "none (thrust-to-weight below 1)" if r.max_hover_tilt is None
              else f"{_fmt(r.max_hover_tilt, 6)} rad ({_deg(r.max_hover_tilt)})")]
    if r.tilt_parameter:
        pairs.append((f"largest {r.tilt_parameter} with a hover trim (bisection)",
                      "none" if r.max_hover_alpha is None
                      else f"{_fmt(r.max_hover_alpha, 6)} rad ({_deg(r.max_hover_alpha)})"))
    sec.add(_kv(pairs))
    ctx.facts["sizing"] = r.verdict


# --------------------------------------------------------------------------- 4. authority

def _section_authority(ctx, sec):
    from ..analysis.authority import authority, failure_analysis

    v = ctx.vehicle
    res = authority(v, model=ctx.model, horizon=1.0)
    verdict = "POSITIVELY CONTROLLABLE" if res.positively_controllable else "NOT positively controllable"
    sec.add(_verdict(f"{verdict} (Brammer 1972: full Kalman rank and no real eigenvector v of A^T with "
                     "v^T B u <= 0 on the thrust set)", good=res.positively_controllable))
    pairs = [("hover", "feasible" if res.hover_feasible else f"INFEASIBLE: {res.hover_message}"),
             ("ACAI (SI)", res.acai.describe()),
             ("ACAI (normalized)", res.acai_normalized.describe()),
             ("relative margin", f"{_fmt(res.acai.relative_margin, 3)} (hover wrench "
                                 f"{'inside' if res.acai.positive else 'NOT inside'} the attainable set)"),
             ("Kalman rank (failed thrusters dropped)", f"{res.controllability_rank} of {res.n_states}"
              + ("" if res.hover_feasible else ", at the least-squares thrust (not an equilibrium)"))]
    g = res.gramian
    if g is not None:
        pairs.append((f"Gramian W(T = {_fmt(g.horizon)} s)", f"min eigenvalue {_fmt(float(g.min_eigenvalue), 4)}, "
                      f"trace {_fmt(float(g.trace), 4)}, log det {_fmt(float(g.log_det), 4)}"))
    sec.add(_kv(pairs))
    ctx.facts["ACAI"] = f"{res.acai.describe()}; {verdict.lower()}"
    if res.positive is not None:
        rows = []
        for c in res.positive.checks:
            vec = "-" if not c.violating_vector else " + ".join(f"{_fmt(x, 3)} {k}" for k, x in c.violating_vector.items())
            rows.append([_fmt(c.eigenvalue), c.dimension, "holds" if c.holds else "FAILS", _fmt(c.relative_margin, 3), vec])
        sec.add(_p("Eigenvector condition per real eigenvalue of A^T:"),
                _table(["eigenvalue", "eigenspace dimension", "condition", "margin", "violating v"], rows))
    cases = failure_analysis(v, max_failures=1, model=ctx.model)
    rows = [[",".join(str(i) for i in c.failed), _fmt(c.acai, 5), _fmt(c.acai_normalized, 5),
             "yes" if c.hover_feasible else "no", c.controllability_rank,
             "positively controllable" if c.positively_controllable else "NOT controllable"] for c in cases]
    ok = sum(c.positively_controllable for c in cases)
    sec.add(_Html("<h3>Single thruster failures</h3>"),
            _table(["failed thruster", f"ACAI ({res.acai.space})", "ACAI normalized", "hover", "rank", "verdict"], rows),
            _p(f"{ok} of {len(cases)} single-failure cases stay positively controllable."))
    ctx.facts["single failures"] = f"{ok} of {len(cases)} stay positively controllable"


# --------------------------------------------------------------------------- 5. tilt

def _tilt_grid(vehicle, grid):
    start, stop, count = grid
    p = vehicle.parameters["alpha"]
    span = stop - start
    if p.lower is not None:
        start = max(start, p.lower + 1e-9 * max(1.0, abs(p.lower)))
    if p.upper is not None:
        stop = min(stop, p.upper - 1e-9 * max(1.0, abs(p.upper)))
    if not stop > start:
        raise ParameterError(f"the allowed range of alpha ({p.lower}, {p.upper}) leaves no tilt grid inside "
                             f"[{grid[0]:.4g}, {grid[0] + span:.4g}] rad")
    return np.linspace(start, stop, int(count))


def _section_tilt(ctx, sec):
    from ..analysis.authority import acai
    from ..analysis.tilt import tilt_sweep, tilt_sweep_figure

    v = ctx.vehicle
    if "alpha" not in v.parameters:
        names = ", ".join(v.parameters) or "none"
        sec.status = "skipped"
        sec.reason = (f"{v.name} has no parameter named alpha (its parameters: {names}); the tilt sweep varies "
                      "the thruster tilt alpha")
        sec.add(_p("Skipped: " + sec.reason + "."))
        return
    grid = _tilt_grid(v, ctx.tilt_grid)
    sweep = tilt_sweep(v, grid, parameter="alpha", model=ctx.model, horizon=1.0)
    png = _figure_png(tilt_sweep_figure(sweep), ctx.dpi)
    current = v.parameters["alpha"].value
    now = acai(v).value
    sec.add(_p(f"Sweep of alpha over {grid.size} values from {_deg(grid[0], 3)} to {_deg(grid[-1], 3)} "
               f"({ctx.model} model), the other parameters held; thrust-to-weight {_fmt(sweep.thrust_to_weight, 3)}."))
    if sweep.best_alpha is None:
        sec.add(_verdict("No tilt of the grid gives a positive ACAI (no hover with margin in every direction).",
                         good=False))
        ctx.facts["best tilt"] = "none with a positive ACAI"
    else:
        sec.add(_verdict(f"best alpha (largest ACAI, SI) = {_fmt(sweep.best_alpha, 5)} rad = "
                         f"{_deg(sweep.best_alpha)}, ACAI {_fmt(sweep.best_acai)}"))
        ctx.facts["best tilt"] = f"{_fmt(sweep.best_alpha, 5)} rad ({_deg(sweep.best_alpha)})"
    pairs = [("this vehicle's alpha", f"{_fmt(current, 6)} rad ({_deg(current)}), ACAI (SI) {_fmt(now)}"),
             ("best alpha, normalized ACAI", "none" if sweep.best_alpha_normalized is None else
              f"{_fmt(sweep.best_alpha_normalized, 5)} rad ({_deg(sweep.best_alpha_normalized)})")]
    bad = grid[~sweep.hover_feasible]
    if bad.size:
        pairs.append(("hover infeasible", f"at {bad.size} of {grid.size} grid points, from {_deg(bad.min(), 3)}"))
    sec.add(_kv(pairs))
    sec.add(ctx.figure(png, "tilt sweep: ACAI, yaw authority, Gramian and hover power against alpha",
                       "ACAI (SI and normalized) with the best tilt, yaw-torque authority, Gramian smallest "
                       "eigenvalue and log-determinant, and hover power factor against alpha; grey: hover infeasible."))
    step = max(1, grid.size // 8)
    idx = sorted(set(range(0, grid.size, step)) | {grid.size - 1})
    rows = [[_fmt(math.degrees(grid[i]), 4), _fmt(sweep.acai[i]), _fmt(sweep.acai_normalized[i]),
             _fmt(sweep.yaw_torque_authority[i]), _fmt(sweep.hover_power_factor[i]), sweep.controllability_rank[i],
             "yes" if sweep.positively_controllable[i] else "no"] for i in idx]
    sec.add(_table(["alpha (deg)", "ACAI (SI)", "ACAI norm. (N)", "yaw authority (N m)", "hover power (x m g)",
                    "rank", "pos. controllable"], rows))


# --------------------------------------------------------------------------- 6. accessibility

def _section_accessibility(ctx, sec):
    from ..analysis.lie import accessibility

    v = ctx.vehicle
    hover_error = ctx.hover()[1]
    if hover_error is not None:
        sec.status = "failed"
        sec.reason = f"the brackets are evaluated at the hover trim, and there is none: {_one_line(hover_error)}"
        return
    res = accessibility(v, model=ctx.model, depth=ctx.lie_depth)
    verdict = (f"rank {res.rank} of {res.n_states}: " + ("locally accessible (the Lie-algebra rank condition holds)"
               if res.accessible else "NOT accessible: " + ", ".join(res.missing_states) + " never reached"))
    ctx.facts["accessibility"] = f"{verdict} ({ctx.model} model, depth <= {res.depth})"
    sec.add(_verdict(verdict, good=res.accessible),
            _p(f"Lie brackets of f (the drift at the hover thrust) and g_i = df/dF_i, up to depth {res.depth} "
               "(number of bracket operations), evaluated at hover in the '" + ctx.model + "' model; "
               "[X, Y] = (dY/dx) X - (dX/dx) Y."))
    sec.add(_kv([("brackets", f"{res.n_brackets} in the Lyndon basis, {res.n_pruned} identically zero (pruned), "
                              f"{res.seconds:.2f} s"),
                 ("rank tolerance", f"{_fmt(res.rtol, 2)} (distance of a scaled unit bracket to the span)"),
                 ("rank margin", f"smallest accepted {_fmt(res.smallest_accepted, 2)}, largest rejected "
                                 f"{_fmt(res.largest_rejected, 2)}"),
                 ("rank by depth", ", ".join(f"{d}: {r}" for d, r in res.rank_by_depth.items())),
                 ("first depth per state", ", ".join(f"{n} {d if d is not None else '-'}"
                                                     for n, d in res.first_depth.items()))]))
    rows = [[d["depth"], d["bracket"], ", ".join(d["states"]), ", ".join(d["new_component"])]
            for d in res.new_directions]
    sec.add(_Html("<h3>Brackets that add a direction</h3>"),
            _table(["depth", "bracket", "states of its value", "states of its new part"], rows))
    sec.add(_Html("<h3>Directions never reached</h3>"))
    if res.missing_states:
        sec.add(_p("States: " + ", ".join(res.missing_states) + ". Covectors annihilating every bracket:"),
                _ul(" + ".join(f"{_fmt(c, 3)} {n}" for n, c in d.items()) for d in res.missing_directions))
    else:
        sec.add(_p("None: every direction is reached."))
    sec.add(_Html("<h3>Conserved quantities</h3>"))
    if res.conserved:
        rows = [[q.name, q.expression, q.kind, q.rate, q.reason, ", ".join(q.explains) or "-"] for q in res.conserved]
        sec.add(_p("Structural invariants (no thruster changes them) that explain the missing directions:"),
                _table(["name", "expression", "kind", "rate", "why", "explains"], rows))
    elif res.missing_states:
        sec.add(_p("No structural invariant among the candidates explains the missing directions."))
    else:
        sec.add(_p("None needed: the system is accessible."))
    if not res.accessible:
        other = "rigid_body" if ctx.model == "paper" else "paper"
        alt = accessibility(v, model=other, depth=ctx.lie_depth, conserved=False)
        gained = [n for n in res.missing_states if n not in alt.missing_states]
        text = (f"For comparison, the '{other}' model: rank {alt.rank} of {alt.n_states}"
                + (f", missing {', '.join(alt.missing_states)}" if alt.missing_states else ", accessible"))
        if gained:
            text += ("; it reaches " + ", ".join(f"{n} (first at depth {alt.first_depth[n]})" for n in gained)
                     + " through brackets the other model lacks")
        sec.add(_p(text + "."))


# --------------------------------------------------------------------------- 7. simulation

def _yaw_row(vehicle):
    from ..analysis.wrench_set import cleaned_allocation

    return cleaned_allocation(vehicle)[WRENCH_NAMES.index("torque_yaw_z")]


def _summary_row(label, s, result):
    ref = result.reference[0]
    fin = s["final_state"]
    pos_err = math.sqrt(sum((fin[n] - ref[STATE_NAMES.index(n)]) ** 2 for n in ("x", "y", "z")))
    settle = s["settling_time"]
    return [label, s["model"], s["stop_reason"], _fmt(s["duration"]),
            "not settled" if settle is None else _fmt(settle), _fmt(pos_err, 3),
            _deg(s["final_abs_yaw_error"], 3), _deg(s["max_abs_attitude"], 3),
            f"{100 * s['saturated_fraction']:.2f} %"]


_SUMMARY_HEADER = ["scenario", "model", "stop reason", "duration (s)", "settling time (s)",
                   "final position error (m)", "final |yaw error|", "max |pitch|, |roll|", "time at a thrust limit"]


def _section_simulation(ctx, sec):
    from ..simulation import figures, simulate
    from ..simulation.scenarios import get_scenario

    v = ctx.vehicle
    trim, hover_error = ctx.hover()
    rows = []
    sub = False
    if hover_error is not None:
        reason = _one_line(hover_error)
        sec.add(_Html(f'<p class="reason"><strong>closed-loop scenarios</strong> not simulated: {_e(reason)}</p>'))
        sec.status, sec.reason = "partial", f"closed-loop scenarios: {reason}"
    else:
        from ..analysis.linear_controllability import controllability
        from ..model.linearization import jacobians

        a, b = jacobians(v, trim.state, trim.thrust, ctx.model)
        c = controllability(a, b, pbh=False)
        sub = not c.controllable
        if sub:
            sec.add(_verdict(f"The hover linearization is NOT controllable (rank {c.rank} of {c.n_states}; "
                             f"uncontrollable: {', '.join(c.uncontrollable_states)}): no LQR can stabilize it, so "
                             "the LQR below is designed on the controllable subsystem (Kalman decomposition) and "
                             "those states get no feedback.", good=False))
        sec.add(_p(f"Closed loop: LQR at hover (Bryson weights, thrusts clipped to the limits), '{ctx.model}' model, "
                   "fixed-step RK4 with dt = 1 ms, default durations of each scenario."))
        figs = []
        for name in _CLOSED_LOOP:
            def one(name=name):
                result = simulate(v, scenario=name, model=ctx.model, controllable_subsystem=sub, progress=False)
                s = result.summary(0)
                rows.append(_summary_row(name, s, result))
                fig = figures.plot_time_series(result)
                figs.append(ctx.mpl_figure(fig, f"{name} time series",
                                           f"{name}: {get_scenario(name).description}. Positions, attitude, rates and "
                                           "thrusts (dashed: commanded; dotted: reference and thrust limits)."))
                if name == "position-step":
                    figs.append(ctx.mpl_figure(figures.plot_path_3d(result), "position-step 3D path",
                                               "position-step: 3D path (o start, x end, * reference)."))
                return result
            _attempt(sec, name, one)
        completed = sum(1 for r in rows if r[2] == "completed")
        ctx.facts["scenarios"] = f"{completed} of {len(_CLOSED_LOOP)} closed-loop scenarios completed" + (
            " (LQR on the controllable subsystem)" if sub else "")
        if rows:
            sec.add(_table(_SUMMARY_HEADER, rows))
            sec.add(_p("Settling time, per scenario: " + "; ".join(
                f"{name}: {get_scenario(name).settling_text()}" for name in _CLOSED_LOOP) + "."))
            sec.add(*figs)

    sec.add(_Html("<h3>bracket-yaw (open loop, rigid_body model)</h3>"))
    yaw = _yaw_row(v)
    scale = float(np.max(np.abs(v.allocation_matrix()))) or 1.0
    flat = not np.any(np.abs(yaw) > 1e-12 * scale)
    if flat:
        target, why = v, (f"{v.name} is flat (no thruster makes yaw torque), so yaw can only be turned through the "
                          "Lie bracket [[f, g_roll], [f, g_pitch]]: open-loop roll/pitch cycling, simulated on the "
                          "vehicle itself in the rigid_body model (the paper model has no such coupling).")
    elif "alpha" in v.parameters:
        try:
            target = v.with_parameters({"alpha": 0.0})
        except IonocraftError as exc:
            sec.add(_p(f"Skipped: the flat counterpart alpha = 0 of {v.name} is not allowed ({_one_line(exc)})."))
            return
        if np.any(np.abs(_yaw_row(target)) > 1e-12 * scale):
            sec.add(_p(f"Skipped: {v.name} with alpha = 0 still makes yaw torque (not flat); the bracket-yaw "
                       "maneuver is for flat vehicles."))
            return
        why = (f"{v.name} makes yaw torque directly (alpha = {_fmt(v.parameters['alpha'].value, 4)} rad). The "
               "bracket maneuver is how a flat vehicle turns, so it is simulated on the same vehicle with "
               "alpha = 0, for comparison with the yaw-step, in the rigid_body model the scenario needs.")
    else:
        sec.add(_p(f"Skipped: {v.name} has direct yaw torque and no tilt parameter alpha to flatten it; the "
                   "bracket-yaw maneuver is for flat vehicles."))
        return
    sec.add(_p(why))

    def bracket():
        from ..control.maneuvers import plan_yaw_turn

        plan = plan_yaw_turn(target)
        # The scenario's own step (1/500 of a cycle, so every cycle ends on a step) and hold (the open-loop
        # schedule evaluated at the RK4 stage times): fourth-order accurate, ends level.
        result = simulate(target, scenario="bracket-yaw", model="rigid_body", progress=False)
        dt = result.dt
        s = result.summary(0)
        yaw0 = result.states[0, 0, STATE_NAMES.index("yaw")]
        turned = s["final_state"]["yaw"] - yaw0
        sec.add(_kv([("plan", f"{plan.n_cycles} cycles of amplitude {_fmt(plan.amplitude, 4)} rad at "
                              f"{_fmt(plan.frequency, 4)} Hz ({_fmt(plan.duration, 4)} s), "
                              + ("saturating" if plan.saturated else "within the thrust limits")),
                     ("integration", f"RK4, dt = {_fmt(dt)} s (1/500 of a cycle; the open-loop thrust schedule "
                                     "is evaluated at every RK4 stage, not held over the step)"),
                     ("yaw turned", f"{_deg(turned)} (target 90 deg)"),
                     ("yaw torque the allocation cannot give", f"{_fmt(plan.yaw_torque_residual, 3)} N m "
                                                               "(nonzero when roll and pitch inertia differ)")]),
                _table(_SUMMARY_HEADER, [_summary_row("bracket-yaw" + ("" if target is v else " (alpha = 0)"),
                                                      s, result)]),
                _p("Open loop: horizontal position drifts (reported above); nothing holds it."),
                ctx.mpl_figure(figures.plot_time_series(result), "bracket-yaw time series",
                               "bracket-yaw: roll/pitch cycling turns yaw by a geometric phase; thrusts from the "
                               "rigid_body inverse dynamics."))
        ctx.facts["bracket-yaw"] = f"turned {_deg(turned)} of 90 deg in {_fmt(s['duration'], 3)} s ({s['stop_reason']})"

    _attempt(sec, "bracket-yaw", bracket)


# --------------------------------------------------------------------------- document

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;max-width:1180px;
padding:0 1.2em 3em;color:#1d2330;line-height:1.45;font-size:15px}
h1{font-size:1.6em;margin:.8em 0 .2em}h2{border-bottom:2px solid #d5dae3;padding-bottom:.2em;margin-top:2em}
h3{margin:1.3em 0 .4em;font-size:1.08em}
table{border-collapse:collapse;margin:.4em 0 .8em;font-size:13px}
th,td{border:1px solid #d5dae3;padding:2px 7px;text-align:left;vertical-align:top}
thead th{background:#eef1f6}table.matrix td{text-align:right;font-family:ui-monospace,Menlo,Consolas,monospace}
table.matrix td.z{color:#b0b6c2}table.sym td{font-family:ui-monospace,Menlo,Consolas,monospace}
table.kv th{background:#f6f7fa;font-weight:600;width:18em}
.scroll{overflow-x:auto}code,pre{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:13px}
.verdict{font-weight:600;background:#eef6ee;border-left:4px solid #3a8d3a;padding:.35em .7em}
.verdict.bad{background:#fdf6e3;border-left-color:#d08b00}
.reason{background:#fdf0ef;border-left:4px solid #c0392b;padding:.35em .7em}
.status{font-size:.8em;font-weight:600;padding:1px 6px;border-radius:3px;margin-left:.5em;vertical-align:middle}
.status.ok{background:#dff0df}.status.partial,.status.skipped{background:#fcf3d6}
.status.failed,.status.error{background:#f8d7d3}
figure{margin:1em 0}figure img{max-width:100%;height:auto;border:1px solid #e3e6ec}
figcaption{font-size:13px;color:#4a5160}nav ol{columns:2}footer{margin-top:3em;font-size:12px;color:#667}
"""

_SCRIPT = """
window.addEventListener("load", function () {
  var images = document.images, loaded = 0;
  for (var i = 0; i < images.length; i++) {
    if (images[i].complete && images[i].naturalWidth > 0) { loaded += 1; }
  }
  document.body.setAttribute("data-figures-loaded", String(loaded));
  document.body.setAttribute("data-figures-total", String(images.length));
});
"""

_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'"


def _command_line(vehicle, model):
    from ..io.outputs import vehicle_identity

    sets = [f"--set {n}={value!r}" for n, value in vehicle_identity(vehicle)["overrides"].items()]
    return " ".join(["ionocraft report", str(vehicle.source or vehicle.name)] + sets
                    + ([f"--model {model}"] if model != "paper" else []) + ["--out DIR"])


def _document(ctx, sections, seconds, record=None):
    from .. import __version__
    from ..io.outputs import provenance_json

    v = ctx.vehicle
    title = f"ionocraft report: {v.name}"
    nav = "".join(f'<li><a href="#{s.id}">{_e(s.title)}</a> <span class="status {s.status}">{_e(s.status)}</span></li>'
                  for s in sections)
    facts = _kv([(k, ctx.facts[k]) for k in ("hover", "Kalman rank", "rank condition", "sizing", "ACAI",
                                             "single failures", "best tilt", "accessibility", "scenarios",
                                             "bracket-yaw") if k in ctx.facts])
    body = []
    for s in sections:
        head = f'<h2 id="{s.id}">{_e(s.title)} <span class="status {s.status}">{_e(s.status)}</span></h2>'
        content = "".join(s.body)
        if s.status in ("failed", "error"):
            content = (f'<p class="reason">{_e(s.reason)}</p>') + content
        body.append(f'<section data-section="{s.id}" data-status="{s.status}">{head}{content}</section>')
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return "".join([
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">",
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        (f'<meta name="ionocraft-provenance" content="{_e(provenance_json(record))}">' if record else ""),
        f"<title>{_e(title)}</title><style>{_CSS}</style><script>{_SCRIPT}</script></head>",
        f'<body data-figures-expected="{ctx.n_figures}">',
        f"<h1>{_e(title)}</h1>",
        _p(f"{v.description or v.name} -- model '{ctx.model}'. Everything below is computed by ionocraft "
           f"{__version__} for this vehicle; a section that could not be computed says why."),
        "<h3>At a glance</h3>", facts,
        f"<nav><ol>{nav}</ol></nav>",
        *body,
        f"<footer>{_e(f'Generated {stamp} in {seconds:.1f} s by ionocraft {__version__}: ' + _command_line(v, ctx.model))}"
        + (f"<br>{_e('Command: ' + record['command'] + '; vehicle file sha256 ' + record['vehicle']['spec_sha256'])}"
           if record and record.get("vehicle") else "")
        + "</footer></body></html>\n",
    ])


_SECTION_FUNCS = {
    "vehicle": _section_vehicle,
    "analysis": _section_analysis,
    "sizing": _section_sizing,
    "authority": _section_authority,
    "tilt": _section_tilt,
    "accessibility": _section_accessibility,
    "simulation": _section_simulation,
}


def _check_out_dir(out_dir, filename):
    """The report folder, checked before any work: a folder (created later, with its parents) we can write."""
    from ..io.outputs import check_output_path

    out_dir = os.fspath(out_dir)
    if not isinstance(filename, str) or not filename.endswith(".html") or os.path.basename(filename) != filename:
        raise ParameterError(f"report file name must be a plain name ending in .html, got {filename!r}")
    check_output_path(out_dir, "--out", directory=True)
    page = os.path.join(out_dir, filename)
    if os.path.isdir(page):
        raise ParameterError(f"--out {out_dir!r}: {page!r} is a folder, so the page cannot be written")
    return out_dir


def build_report(vehicle, out_dir, model="paper", filename="report.html", tilt_grid=None, lie_depth=4,
                 symbolic=True, progress=False, dpi=_DPI):
    """Write one self-contained HTML report of a vehicle; see the module docstring.

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle (with any parameter overrides already applied).
    out_dir : str or os.PathLike
        Folder of the report; created (with missing parents) if missing.
    model : {'paper', 'rigid_body'}, optional
        Dynamic model of the analysis, authority, tilt, accessibility and
        closed-loop simulations (default ``'paper'``); ``bracket-yaw`` always
        uses ``rigid_body``.
    filename : str, optional
        Name of the HTML file inside `out_dir` (default ``report.html``).
    tilt_grid : tuple, optional
        ``(start, stop, count)`` of the alpha sweep in rad (default
        :data:`DEFAULT_TILT_GRID`, clipped to alpha's allowed range).
    lie_depth : int, optional
        Largest Lie-bracket depth of the accessibility test (default 4).
    symbolic : bool, optional
        Include the symbolic A, B and rank condition (SymPy, about 1.5 s;
        default True).
    progress : bool or None, optional
        Print one line per section with its time on stderr (default False;
        None: the same as True, a report takes several seconds).
    dpi : int, optional
        Resolution of the figures (default 110).

    Returns
    -------
    Report

    Raises
    ------
    ParameterError
        For an unknown model, a bad file name, or an output folder that
        cannot be created or written (checked before any computation).
    """
    from ..model.dynamics import check_model

    check_model(model)
    out_dir = _check_out_dir(out_dir, filename)
    grid = DEFAULT_TILT_GRID if tilt_grid is None else tuple(tilt_grid)
    if len(grid) != 3 or not int(grid[2]) >= 2:
        raise ParameterError(f"tilt_grid must be (start, stop, count) with count >= 2, got {tilt_grid!r}")
    start_all = time.perf_counter()
    ctx = _Context(vehicle, model, grid, lie_depth, bool(symbolic), int(dpi))
    bar = _Progress(progress is None or progress, vehicle.name)
    sections = []
    for k, (sid, title) in enumerate(SECTIONS, start=1):
        sec = ReportSection(sid, title)
        bar.start(k, len(SECTIONS), title)
        t0 = time.perf_counter()
        try:
            _SECTION_FUNCS[sid](ctx, sec)
        except IonocraftError as exc:
            sec.status, sec.reason = "failed", _one_line(exc)
        except Exception as exc:            # a bug: keep the rest of the report, say so loudly
            sec.status, sec.reason = "error", f"internal error: {type(exc).__name__}: {_one_line(exc)}"
            if progress:
                print(file=sys.stderr)
            print(f"ionocraft report: {title}: {sec.reason}", file=sys.stderr)
        sec.seconds = time.perf_counter() - t0
        bar.done(sec.seconds, sec.status)
        sections.append(sec)
    seconds = time.perf_counter() - start_all
    from ..io.outputs import provenance

    record = provenance("report", vehicle=vehicle, model=model, call="ionocraft.report.build.build_report",
                        settings={"tilt_grid": list(grid), "lie_depth": lie_depth, "symbolic": bool(symbolic)})
    text = _document(ctx, sections, seconds, record)
    path = os.path.join(out_dir, filename)

    from ..io.outputs import atomic_write

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    atomic_write(path, write)
    return Report(path=path, sections=sections, n_figures=ctx.n_figures, seconds=time.perf_counter() - start_all,
                  vehicle_name=vehicle.name, model=model, hover_feasible=ctx.hover()[1] is None, provenance=record)
