"""The content of the report: one function per section, what each says about the vehicle.

Each ``_section_*`` function fills a :class:`ReportSection` with fragments
of :mod:`ionocraft.report.html` from the package's analyses; the order and
headings are :data:`SECTIONS`, the functions :data:`SECTION_FUNCS`.  A part
of a section that raises an :class:`~ionocraft.errors.IonocraftError` becomes
its one-line reason in the page and the rest of the section is still
produced.  :func:`ionocraft.report.build.build_report` runs them and writes
the page.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..analysis.authority import acai, authority, failure_analysis
from ..analysis.lie import accessibility
from ..analysis.linear_controllability import controllability, rank_conditions
from ..analysis.observability import observability
from ..analysis.paper import thrust_equations
from ..analysis.sizing import format_si, size_vehicle
from ..analysis.summary import analyze
from ..analysis.tilt import tilt_sweep, tilt_sweep_figure
from ..analysis.wrench_set import cleaned_allocation
from ..control.planner import plan_yaw_turn
from ..errors import HoverInfeasibleError, IonocraftError, ParameterError
from ..model.linearization import jacobians, symbolic_linearization
from ..model.states import (
    DAMPING_NAMES,
    DAMPING_UNITS,
    STATE_NAMES,
    STATE_UNITS,
    WRENCH_NAMES,
    WRENCH_UNITS,
    input_names,
)
from ..model.trim import hover_trim
from ..model.vehicle import vehicle_from_spec
from ..simulation import figures, simulate
from ..simulation.scenarios import BRACKET_STEPS_PER_CYCLE, get_scenario
from .html import (
    DPI,
    deg,
    escape,
    figure,
    figure_png,
    fmt,
    h3,
    kv,
    matrix,
    one_line,
    paragraph,
    reason,
    table,
    ul,
    verdict,
)

__all__ = ["SECTIONS", "SECTION_FUNCS", "ReportSection", "DEFAULT_TILT_GRID"]

#: Section ids and headings, in order.
SECTIONS = (
    ("vehicle", "Vehicle"),
    ("analysis", "Paper's analysis"),
    ("sizing", "Sizing"),
    ("authority", "Control authority"),
    ("tilt", "Best tilt"),
    ("accessibility", "Nonlinear accessibility"),
    ("observability", "Observability"),
    ("simulation", "Simulated scenarios"),
)

#: Tilt grid of the report's sweep (rad): 0 to 80 deg in 2-degree steps (modest, about 0.3 s).
DEFAULT_TILT_GRID = (0.0, math.radians(80.0), 41)

_CLOSED_LOOP = ("hover-recovery", "position-step", "yaw-step")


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
        """Append HTML fragments (text is escaped, Markup kept)."""
        self.body.extend(escape(f) for f in fragments)

    def to_dict(self):
        """JSON-ready dictionary."""
        return {"id": self.id, "title": self.title, "status": self.status, "reason": self.reason,
                "seconds": self.seconds}


class _Context:
    """What the sections share: the vehicle, options, figures and facts for the summary."""

    def __init__(self, vehicle, model, tilt_grid, lie_depth, symbolic, dpi=DPI):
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
        self.n_figures += 1
        return figure(png, alt, caption)

    def mpl_figure(self, fig, alt, caption):
        return self.figure(figure_png(fig, self.dpi), alt, caption)

    def hover(self):
        """(trim, None) or (None, HoverInfeasibleError), computed once."""
        if "hover" not in self.cache:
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
        why = f"{label}: {one_line(exc)}"
        sec.add(reason(label, f"not computed: {one_line(exc)}"))
        if sec.status == "ok":
            sec.status = "partial"
            sec.reason = why
        return None


# --------------------------------------------------------------------------- 1. vehicle

def _section_vehicle(ctx, sec):
    v = ctx.vehicle
    try:
        defaults = vehicle_from_spec(dict(v.spec), source=v.source).parameters
    except IonocraftError:
        defaults = {}
    sec.add(paragraph(f"{v.name}" + (f" ({v.source})" if v.source and v.source != v.name else "")
               + (f": {v.description}" if v.description else "")))
    inertia = ", ".join(fmt(j) for j in v.inertia)
    pairs = [("mass", f"{fmt(v.mass)} kg"), ("gravity", f"{fmt(v.gravity)} m/s^2"),
             ("weight m g", f"{fmt(v.weight)} N"),
             ("inertia about body x (roll), y (pitch), z (yaw)", f"{inertia} kg m^2"),
             ("damping", ", ".join(f"{n} {fmt(d)} {u}" for n, d, u in zip(DAMPING_NAMES, v.damping, DAMPING_UNITS))
              if np.any(v.damping) else "none (zero, as in the paper's hover linearization)"),
             ("thrusters", str(v.n_thrusters))]
    sec.add(kv(pairs))
    if v.parameters:
        rows = []
        for name, p in v.parameters.items():
            default = defaults.get(name)
            set_note = "" if default is None or default.value == p.value else f" (set; default {fmt(default.value, 6)})"
            lo = "-inf" if p.lower is None else fmt(p.lower, 6)
            hi = "inf" if p.upper is None else fmt(p.upper, 6)
            rows.append([name, p.symbol or "-", fmt(p.value, 6) + set_note, p.unit or "-", f"({lo}, {hi})",
                         p.description or "-", p.source or "-"])
        sec.add(h3("Parameters"),
                table(["name", "symbol", "value", "unit", "allowed (open)", "description", "source"], rows))
    else:
        sec.add(paragraph("The vehicle file declares no parameters."))
    rows = []
    for i, t in enumerate(v.thrusters):
        e = t.electrical
        elec = "-" if e is None else (f"gap {fmt(e.gap)} m, onset {fmt(e.onset_voltage)} V, C {fmt(e.townsend_C)} "
                                      f"A/V^2, beta {fmt(e.beta)}, mobility {fmt(e.mobility)} m^2/(V s), "
                                      f"max {fmt(e.max_voltage)} V")
        rows.append([t.name or f"thrust_{i + 1}", "[" + ", ".join(fmt(c) for c in t.position) + "]",
                     "[" + ", ".join(fmt(c) for c in t.direction) + "]", fmt(t.reaction_torque),
                     fmt(t.min_thrust), fmt(t.max_thrust), elec])
    sec.add(h3("Thrusters"),
            table(["thruster", "position (m, body)", "direction (body)", "reaction torque (N m/N)",
                    "min thrust (N)", "max thrust (N)", "electrical"], rows))
    sec.add(h3("Allocation matrix"),
            paragraph("Body wrench per newton of each thruster's thrust (force; torque about the centre of mass): "
               "everything about actuation follows from it."),
            matrix(v.allocation_matrix(), [f"{n} ({u})" for n, u in zip(WRENCH_NAMES, WRENCH_UNITS)],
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

    wrench, f, sv = thrust_equations(ctx.vehicle, ctx.model)
    wrench_rows = [[f"{name} ({unit})", sympy.sstr(sympy.factor_terms(sympy.simplify(w)))]
                   for name, unit, w in zip(WRENCH_NAMES, WRENCH_UNITS, wrench)]
    rows_idx = (1, 3, 5, 7, 9, 11) if ctx.model == "paper" else (1, 3, 5)   # rigid_body rotation: too long
    eom = [[f"d/dt {STATE_NAMES[i]}", sympy.sstr(sympy.factor_terms(f[i]))] for i in rows_idx]
    return wrench_rows, eom, [str(s) for s in sv.inertia]


def _section_analysis(ctx, sec):
    v = ctx.vehicle
    names = input_names(v.n_thrusters)
    sec.add(h3("Model"), paragraph(_MODEL_TEXT[ctx.model]),
            paragraph("State (paper eqs. 2-4): " + ", ".join(f"{n} ({u})" for n, u in zip(STATE_NAMES, STATE_UNITS))
               + "; inputs: the thrust F_i of each thruster (N). The paper writes pitch as theta (about body y), "
               "roll as psi (about body x), yaw as phi (about body z)."))

    def equations():
        wrench_rows, eom, inertia = _equations(ctx)
        sec.add(paragraph("Body wrench in the thrusts F1..F%d (symbolic in the vehicle's parameters):" % v.n_thrusters),
                table(["component", "expression"], wrench_rows, cls="sym"),
                paragraph("Equations of motion, damping as symbols B_* (the vehicle's values are in the Vehicle "
                   "section); inertia (x, y, z) = " + ", ".join(inertia) + ":"),
                table(["", "expression"], eom, cls="sym"))
        if ctx.model == "rigid_body":
            sec.add(paragraph("Rotational rows of 'rigid_body': J w' = tau - w x (J w) - D w with the torques above "
                       "(printed in that form; expanded in Euler angles they run to several lines each)."))

    _attempt(sec, "model equations", equations)

    lin_cache = {}

    def symbolic_lin():
        if "lin" not in lin_cache:
            lin_cache["lin"] = symbolic_linearization(v, model=ctx.model, damping="zero")
        return lin_cache["lin"]

    sec.add(h3("Hover trim"))

    def numeric():
        res = analyze(v, model=ctx.model, symbolic=False)
        ctx.cache["analysis"] = res
        trim = res.trim
        rows = [[n, format_si(u, "N"), format_si(m, "N"), "yes" if lim else "no"]
                for n, u, m, lim in zip(names, trim.thrust, trim.margin, trim.at_limit)]
        sec.add(table(["thruster", "hover thrust", "margin to nearest limit", "at a limit"], rows),
                paragraph(f"Total {format_si(float(np.sum(trim.thrust)), 'N')} for the weight {format_si(v.weight, 'N')}; "
                   f"least-norm trim inside the limits ({'unique' if trim.unique else 'not unique'}), "
                   f"residual {fmt(float(np.max(np.abs(trim.residual))), 3)}."))
        if ctx.symbolic:
            try:
                hover = symbolic_lin().hover_thrust
            except IonocraftError:
                hover = None
            if hover:
                sec.add(paragraph("Symbolic hover thrust (eq. 19 / eq. 30): " + ", ".join(
                    f"F{i + 1} = {h}" for i, h in enumerate(hover))))
        ctx.facts["hover"] = "feasible: " + ", ".join(format_si(u, "N") for u in trim.thrust)
        return res

    res = _attempt(sec, "hover trim, A and B, Kalman rank", numeric)
    hover_error = ctx.hover()[1]
    if hover_error is not None:
        ctx.facts["hover"] = "INFEASIBLE: " + one_line(hover_error)
    sec.add(h3("Linearization at hover"))
    if res is not None:
        sec.add(paragraph(f"A (per state; model '{ctx.model}', the vehicle's damping included):"),
                matrix(res.A, STATE_NAMES, STATE_NAMES),
                paragraph("B (per N of thrust):"), matrix(res.B, STATE_NAMES, names))
    else:
        sec.add(paragraph("The numeric A and B need the hover trim (reason above)."))
    if ctx.symbolic:
        def symbolic_ab():
            import sympy

            lin = symbolic_lin()
            sec.add(paragraph("Symbolic A and B at hover, damping neglected (paper eqs. 20-21 and 31-32; the paper "
                       "does not print A, and the first row of its eq. 32 has five entries: it is four zeros):"),
                    matrix(lin.A.tolist(), STATE_NAMES, STATE_NAMES, fmt=sympy.sstr),
                    matrix(lin.B.tolist(), STATE_NAMES, names, fmt=sympy.sstr))
        _attempt(sec, "symbolic A and B", symbolic_ab)

    sec.add(h3("Controllability (Kalman rank, eq. 22)"))
    if res is not None:
        c = res.controllability
        ctx.facts["Kalman rank"] = f"{c.rank} of {c.n_states}" + (
            "" if c.controllable else f" (uncontrollable: {', '.join(c.uncontrollable_states)})")
        sec.add(kv([
            ("Kalman rank", f"{c.rank} of {c.n_states} ({'controllable' if c.controllable else 'NOT controllable'})"),
            ("rank tolerance", f"relative {fmt(c.rtol, 3)} on the scaled system (absolute {fmt(c.tolerance, 3)})"),
            ("rank margin", f"smallest singular value kept {fmt(c.smallest_kept, 3)}, largest dropped "
                            f"{fmt(c.largest_dropped, 3)} (relative)"),
            ("scaled Kalman matrix SVD", f"rank {c.kalman_rank}; singular values "
                                         + " ".join(fmt(s, 3) for s in c.singular_values)),
            ("uncontrollable states", ", ".join(c.uncontrollable_states) or "none"),
        ]))
        for d in c.uncontrollable_directions:
            sec.add(paragraph("uncontrollable direction: " + " + ".join(f"{fmt(x, 3)} {n}" for n, x in d.items())))
        rows = []
        for p in c.pbh:
            lam = p.eigenvalue
            lam_text = fmt(lam.real) if lam.imag == 0 else f"{fmt(lam.real)}{lam.imag:+.4g}j"
            rows.append([lam_text, p.multiplicity, f"{p.rank} of {c.n_states}",
                         "controllable" if p.controllable else "UNCONTROLLABLE mode", fmt(p.tolerance, 3)])
        sec.add(paragraph("PBH test per eigenvalue of A (rank of [A - lambda I, B]):"),
                table(["eigenvalue", "multiplicity", "rank", "verdict", "tolerance"], rows))
    else:
        sec.add(paragraph("Not computed: it needs the hover trim (reason above). The symbolic rank condition below "
                   "does not depend on the thrust limits."))

    sec.add(h3("Symbolic rank condition"))
    if not ctx.symbolic:
        sec.add(paragraph("Skipped (symbolic=False)."))
        return

    def condition():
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
            at = ", ".join(f"{s} = {fmt(float(subs[s]), 6)}" for s in sorted(eq.free_symbols, key=str) if s in subs)
            here.append(f"{eq.lhs} = {eq.rhs} {'HOLDS' if holds else 'does not hold'} at this vehicle's {at}")
        ctx.facts["rank condition"] = cond.describe() + (" (holds here)" if any_holds else "")
        sec.add(paragraph("From the factored PBH Gram determinants det(M M^T), M = [A - lambda I, B], of the symbolic "
                   "A and B (damping neglected), solved inside the parameters' allowed ranges:"),
                verdict(cond.describe(), good=cond.generic_rank_full and not any_holds),
                kv([("factors", ", ".join(str(f) for f in cond.factors) or "none"),
                     ("nonzero by the parameters' assumptions", ", ".join(str(f) for f in cond.discarded) or "none"),
                     ("eigenvalues tested", ", ".join(str(x) for x in cond.eigenvalues) or "none")]))
        if here:
            sec.add(ul(here))

    _attempt(sec, "symbolic rank condition", condition)


# --------------------------------------------------------------------------- 3. sizing

def _section_sizing(ctx, sec):
    v = ctx.vehicle
    r = size_vehicle(v, tilt_parameter="alpha")
    names = [t.name or f"thrust_{i + 1}" for i, t in enumerate(v.thrusters)]
    sec.add(verdict(r.verdict, good=r.can_hover))
    known = r.electrics
    elec = known != "unknown"
    sec.add(paragraph(f"Electrical data: {known}." + (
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
        sec.add(h3("At hover"), table(header if elec else header[:2], rows))
    else:
        sec.add(paragraph("No hover: the table at hover is not computed (see the verdict)."))
        if r.required_thrust is not None:
            sec.add(paragraph("Thrust hover would need: " + ", ".join(format_si(u, "N") for u in r.required_thrust)))
    rows = [[n, format_si(r.max_thrust[i], "N"), format_si(r.max_current[i], "A"), format_si(r.max_voltage[i], "V"),
             format_si(r.max_power[i], "W")] for i, n in enumerate(names)]
    rows = [[c.replace("unknown", "-") for c in row] if elec else row[:2] for row in rows]
    header = ["thruster", "thrust", "current", "voltage", "power"]
    sec.add(h3("At maximum thrust"), table(header if elec else header[:2], rows))
    pairs = [("thrust-to-weight (sum of max thrust / weight)", fmt(r.thrust_to_weight)),
             ("max hover tilt arccos(W / sum F_max)",
              "none (thrust-to-weight below 1)" if r.max_hover_tilt is None
              else f"{fmt(r.max_hover_tilt, 6)} rad ({deg(r.max_hover_tilt)})")]
    if r.tilt_parameter:
        pairs.append((f"largest {r.tilt_parameter} with a hover trim (bisection)",
                      "none" if r.max_hover_alpha is None
                      else f"{fmt(r.max_hover_alpha, 6)} rad ({deg(r.max_hover_alpha)})"))
    sec.add(kv(pairs))
    ctx.facts["sizing"] = r.verdict


# --------------------------------------------------------------------------- 4. authority

def _section_authority(ctx, sec):
    v = ctx.vehicle
    res = authority(v, model=ctx.model, horizon=1.0)
    outcome = "POSITIVELY CONTROLLABLE" if res.positively_controllable else "NOT positively controllable"
    sec.add(verdict(f"{outcome} (Brammer 1972: full Kalman rank and no real eigenvector v of A^T with "
                     "v^T B u <= 0 on the thrust set)", good=res.positively_controllable))
    pairs = [("hover", "feasible" if res.hover_feasible else f"INFEASIBLE: {res.hover_message}"),
             ("ACAI (SI)", res.acai.describe()),
             ("ACAI (normalized)", res.acai_normalized.describe()),
             ("relative margin", f"{fmt(res.acai.relative_margin, 3)} (hover wrench "
                                 f"{'inside' if res.acai.positive else 'NOT inside'} the attainable set)"),
             ("Kalman rank (failed thrusters dropped)", f"{res.controllability_rank} of {res.n_states}"
              + ("" if res.hover_feasible else ", at the least-squares thrust (not an equilibrium)"))]
    g = res.gramian
    if g is not None:
        pairs.append((f"Gramian W(T = {fmt(g.horizon)} s)", f"min eigenvalue {fmt(float(g.min_eigenvalue), 4)}, "
                      f"trace {fmt(float(g.trace), 4)}, log det {fmt(float(g.log_det), 4)}"))
    sec.add(kv(pairs))
    ctx.facts["ACAI"] = f"{res.acai.describe()}; {outcome.lower()}"
    if res.positive is not None:
        rows = []
        for c in res.positive.checks:
            vec = "-" if not c.violating_vector else " + ".join(f"{fmt(x, 3)} {k}" for k, x in c.violating_vector.items())
            rows.append([fmt(c.eigenvalue), c.dimension, "holds" if c.holds else "FAILS", fmt(c.relative_margin, 3), vec])
        sec.add(paragraph("Eigenvector condition per real eigenvalue of A^T:"),
                table(["eigenvalue", "eigenspace dimension", "condition", "margin", "violating v"], rows))
    cases = failure_analysis(v, max_failures=1, model=ctx.model)
    rows = [[",".join(str(i) for i in c.failed), fmt(c.acai, 5), fmt(c.acai_normalized, 5),
             "yes" if c.hover_feasible else "no", c.controllability_rank,
             "positively controllable" if c.positively_controllable else "NOT controllable"] for c in cases]
    ok = sum(c.positively_controllable for c in cases)
    sec.add(h3("Single thruster failures"),
            table(["failed thruster", f"ACAI ({res.acai.space})", "ACAI normalized", "hover", "rank", "verdict"], rows),
            paragraph(f"{ok} of {len(cases)} single-failure cases stay positively controllable."))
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
    v = ctx.vehicle
    if "alpha" not in v.parameters:
        names = ", ".join(v.parameters) or "none"
        sec.status = "skipped"
        sec.reason = (f"{v.name} has no parameter named alpha (its parameters: {names}); the tilt sweep varies "
                      "the thruster tilt alpha")
        sec.add(paragraph("Skipped: " + sec.reason + "."))
        return
    grid = _tilt_grid(v, ctx.tilt_grid)
    sweep = tilt_sweep(v, grid, parameter="alpha", model=ctx.model, horizon=1.0)
    png = figure_png(tilt_sweep_figure(sweep), ctx.dpi)
    current = v.parameters["alpha"].value
    now = acai(v).value
    sec.add(paragraph(f"Sweep of alpha over {grid.size} values from {deg(grid[0], 3)} to {deg(grid[-1], 3)} "
               f"({ctx.model} model), the other parameters held; thrust-to-weight {fmt(sweep.thrust_to_weight, 3)}."))
    if sweep.best_alpha is None:
        sec.add(verdict("No tilt of the grid gives a positive ACAI (no hover with margin in every direction).",
                         good=False))
        ctx.facts["best tilt"] = "none with a positive ACAI"
    else:
        sec.add(verdict(f"best alpha (largest ACAI, SI) = {fmt(sweep.best_alpha, 5)} rad = "
                         f"{deg(sweep.best_alpha)}, ACAI {fmt(sweep.best_acai)}"))
        ctx.facts["best tilt"] = f"{fmt(sweep.best_alpha, 5)} rad ({deg(sweep.best_alpha)})"
    pairs = [("this vehicle's alpha", f"{fmt(current, 6)} rad ({deg(current)}), ACAI (SI) {fmt(now)}"),
             ("best alpha, normalized ACAI", "none" if sweep.best_alpha_normalized is None else
              f"{fmt(sweep.best_alpha_normalized, 5)} rad ({deg(sweep.best_alpha_normalized)})")]
    bad = grid[~sweep.hover_feasible]
    if bad.size:
        pairs.append(("hover infeasible", f"at {bad.size} of {grid.size} grid points, from {deg(bad.min(), 3)}"))
    sec.add(kv(pairs))
    sec.add(ctx.figure(png, "tilt sweep: ACAI, yaw authority, Gramian and hover power against alpha",
                       "ACAI (SI and normalized) with the best tilt, yaw-torque authority, Gramian smallest "
                       "eigenvalue and log-determinant, and hover power factor against alpha; grey: hover infeasible."))
    step = max(1, grid.size // 8)
    idx = sorted(set(range(0, grid.size, step)) | {grid.size - 1})
    rows = [[fmt(math.degrees(grid[i]), 4), fmt(sweep.acai[i]), fmt(sweep.acai_normalized[i]),
             fmt(sweep.yaw_torque_authority[i]), fmt(sweep.hover_power_factor[i]), sweep.controllability_rank[i],
             "yes" if sweep.positively_controllable[i] else "no"] for i in idx]
    sec.add(table(["alpha (deg)", "ACAI (SI)", "ACAI norm. (N)", "yaw authority (N m)", "hover power (x m g)",
                    "rank", "pos. controllable"], rows))


# --------------------------------------------------------------------------- 6. accessibility

def _section_accessibility(ctx, sec):
    v = ctx.vehicle
    hover_error = ctx.hover()[1]
    if hover_error is not None:
        sec.status = "failed"
        sec.reason = f"the brackets are evaluated at the hover trim, and there is none: {one_line(hover_error)}"
        return
    res = accessibility(v, model=ctx.model, depth=ctx.lie_depth, stlc=True)
    outcome = (f"rank {res.rank} of {res.n_states}: " + ("locally accessible (the Lie-algebra rank condition holds)"
               if res.accessible else "NOT accessible: " + ", ".join(res.missing_states) + " never reached"))
    ctx.facts["accessibility"] = f"{outcome} ({ctx.model} model, depth <= {res.depth})"
    sec.add(verdict(outcome, good=res.accessible),
            paragraph(f"Lie brackets of f (the drift at the hover thrust) and g_i = df/dF_i, up to depth {res.depth} "
               "(number of bracket operations), evaluated at hover in the '" + ctx.model + "' model; "
               "[X, Y] = (dY/dx) X - (dX/dx) Y."))
    sec.add(kv([("brackets", f"{res.n_brackets} in the Lyndon basis, {res.n_pruned} identically zero (pruned), "
                              f"{res.seconds:.2f} s"),
                 ("rank tolerance", f"{fmt(res.rtol, 2)} (distance of a scaled unit bracket to the span)"),
                 ("rank margin", f"smallest accepted {fmt(res.smallest_accepted, 2)}, largest rejected "
                                 f"{fmt(res.largest_rejected, 2)}"),
                 ("rank by depth", ", ".join(f"{d}: {r}" for d, r in res.rank_by_depth.items())),
                 ("small-time locally controllable", f"{res.stlc}: {res.stlc_reason}"),
                 ("first depth per state", ", ".join(f"{n} {d if d is not None else '-'}"
                                                     for n, d in res.first_depth.items()))]))
    rows = [[d["depth"], d["bracket"], ", ".join(d["states"]), ", ".join(d["new_component"])]
            for d in res.new_directions]
    sec.add(h3("Brackets that add a direction"),
            table(["depth", "bracket", "states of its value", "states of its new part"], rows))
    sec.add(h3("Directions never reached"))
    if res.missing_states:
        sec.add(paragraph("States: " + ", ".join(res.missing_states) + ". Covectors annihilating every bracket:"),
                ul(" + ".join(f"{fmt(c, 3)} {n}" for n, c in d.items()) for d in res.missing_directions))
    else:
        sec.add(paragraph("None: every direction is reached."))
    sec.add(h3("Conserved quantities"))
    if res.conserved:
        rows = [[q.name, q.expression, q.kind, q.rate, q.reason, ", ".join(q.explains) or "-"] for q in res.conserved]
        sec.add(paragraph("Structural invariants (no thruster changes them) that explain the missing directions:"),
                table(["name", "expression", "kind", "rate", "why", "explains"], rows))
    elif res.missing_states:
        sec.add(paragraph("No structural invariant among the candidates explains the missing directions."))
    else:
        sec.add(paragraph("None needed: the system is accessible."))
    if not res.accessible:
        other = "rigid_body" if ctx.model == "paper" else "paper"
        alt = accessibility(v, model=other, depth=ctx.lie_depth, conserved=False)
        gained = [n for n in res.missing_states if n not in alt.missing_states]
        text = (f"For comparison, the '{other}' model: rank {alt.rank} of {alt.n_states}"
                + (f", missing {', '.join(alt.missing_states)}" if alt.missing_states else ", accessible"))
        if gained:
            text += ("; it reaches " + ", ".join(f"{n} (first at depth {alt.first_depth[n]})" for n in gained)
                     + " through brackets the other model lacks")
        sec.add(paragraph(text + "."))


# --------------------------------------------------------------------------- 7. observability

#: Sensor sets of the report's observability table.
_SENSOR_SETS = (
    ("onboard IMU", ("gyro", "accelerometer")),
    ("IMU + magnetometer", ("gyro", "accelerometer", "magnetometer")),
    ("IMU + altimeter", ("gyro", "accelerometer", "altimeter")),
    ("IMU + position", ("gyro", "accelerometer", "position")),
    ("IMU + position + magnetometer", ("gyro", "accelerometer", "position", "magnetometer")),
    ("motion capture (position, attitude)", ("position", "attitude")),
)


def _section_observability(ctx, sec):
    hover_error = ctx.hover()[1]
    if hover_error is not None:
        sec.status = "failed"
        sec.reason = f"observability is tested at the hover trim, and there is none: {one_line(hover_error)}"
        return
    rows, results = [], []
    for label, sensors in _SENSOR_SETS:
        res = observability(ctx.vehicle, sensors, model=ctx.model)
        results.append(res)
        rows.append([label, ", ".join(sensors), f"{res.rank} of {res.n_states}",
                     ", ".join(res.unobservable_states) or "none"])
    imu = results[0]
    outcome = (f"onboard IMU (gyro, accelerometer): rank {imu.rank} of {imu.n_states}"
               + ("" if imu.observable else "; unobservable: " + ", ".join(imu.unobservable_states)))
    ctx.facts["observability"] = f"{outcome} ({ctx.model} model, at hover)"
    sec.add(verdict(outcome, good=imu.observable),
            paragraph("Which states the sensors tell apart in the hover linearization: the controllability test of "
                      "the dual pair (A^T, C^T), C = dh/dx at hover (ionocraft observe; docs/observability.md). "
                      "Without translational drag the accelerometer reads only the thrust, so an IMU alone sees the "
                      "rates; with drag it also sees velocity and tilt. No onboard sensor reads the position or, "
                      "without a magnetometer, the heading."),
            table(["sensors", "outputs", "observability rank", "unobservable states"], rows))


# --------------------------------------------------------------------------- 8. simulation

def _yaw_row(vehicle):
    return cleaned_allocation(vehicle)[WRENCH_NAMES.index("torque_yaw_z")]


def _summary_row(label, s, result):
    ref = result.reference[0]
    fin = s["final_state"]
    pos_err = math.sqrt(sum((fin[n] - ref[STATE_NAMES.index(n)]) ** 2 for n in ("x", "y", "z")))
    settle = s["settling_time"]
    return [label, s["model"], s["stop_reason"], fmt(s["duration"]),
            "not settled" if settle is None else fmt(settle), fmt(pos_err, 3),
            deg(s["final_abs_yaw_error"], 3), deg(s["max_abs_attitude"], 3),
            f"{100 * s['saturated_fraction']:.2f} %"]


_SUMMARY_HEADER = ["scenario", "model", "stop reason", "duration (s)", "settling time (s)",
                   "final position error (m)", "final |yaw error|", "max |pitch|, |roll|", "time at a thrust limit"]


def _section_simulation(ctx, sec):
    v = ctx.vehicle
    trim, hover_error = ctx.hover()
    rows = []
    sub = False
    if hover_error is not None:
        why = one_line(hover_error)
        sec.add(reason("closed-loop scenarios", f"not simulated: {why}"))
        sec.status, sec.reason = "partial", f"closed-loop scenarios: {why}"
    else:
        a, b = jacobians(v, trim.state, trim.thrust, ctx.model)
        c = controllability(a, b, pbh=False)
        sub = not c.controllable
        if sub:
            sec.add(verdict(f"The hover linearization is NOT controllable (rank {c.rank} of {c.n_states}; "
                             f"uncontrollable: {', '.join(c.uncontrollable_states)}): no LQR can stabilize it, so "
                             "the LQR below is designed on the controllable subsystem (Kalman decomposition) and "
                             "those states get no feedback.", good=False))
        steps = ", ".join(f"{fmt(1e3 * dt)} ms" for dt in sorted({get_scenario(name).default_dt(v)
                                                                   for name in _CLOSED_LOOP}))
        sec.add(paragraph(f"Closed loop: LQR at hover (Bryson weights, thrusts clipped to the limits), '{ctx.model}' model, "
                    f"fixed-step RK4 with dt = {steps}, default durations of each scenario."))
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
            sec.add(table(_SUMMARY_HEADER, rows))
            sec.add(paragraph("Settling time, per scenario: " + "; ".join(
                f"{name}: {get_scenario(name).settling_text()}" for name in _CLOSED_LOOP) + "."))
            sec.add(*figs)

    sec.add(h3("bracket-yaw (open loop, rigid_body model)"))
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
            sec.add(paragraph(f"Skipped: the flat counterpart alpha = 0 of {v.name} is not allowed ({one_line(exc)})."))
            return
        if np.any(np.abs(_yaw_row(target)) > 1e-12 * scale):
            sec.add(paragraph(f"Skipped: {v.name} with alpha = 0 still makes yaw torque (not flat); the bracket-yaw "
                       "maneuver is for flat vehicles."))
            return
        why = (f"{v.name} makes yaw torque directly (alpha = {fmt(v.parameters['alpha'].value, 4)} rad). The "
               "bracket maneuver is how a flat vehicle turns, so it is simulated on the same vehicle with "
               "alpha = 0, for comparison with the yaw-step, in the rigid_body model the scenario needs.")
    else:
        sec.add(paragraph(f"Skipped: {v.name} has direct yaw torque and no tilt parameter alpha to flatten it; the "
                   "bracket-yaw maneuver is for flat vehicles."))
        return
    sec.add(paragraph(why))

    def bracket():
        plan = plan_yaw_turn(target)
        # The scenario's own step (a whole fraction of a cycle, so every cycle ends on a step) and hold (the
        # open-loop schedule evaluated at the RK4 stage times): fourth-order accurate, ends level.
        result = simulate(target, scenario="bracket-yaw", model="rigid_body", progress=False)
        dt = result.dt
        s = result.summary(0)
        yaw0 = result.states[0, 0, STATE_NAMES.index("yaw")]
        turned = s["final_state"]["yaw"] - yaw0
        sec.add(kv([("plan", f"{plan.n_cycles} cycles of amplitude {fmt(plan.amplitude, 4)} rad at "
                              f"{fmt(plan.frequency, 4)} Hz ({fmt(plan.duration, 4)} s), "
                              + ("saturating" if plan.saturated else "within the thrust limits")),
                     ("integration", f"RK4, dt = {fmt(dt)} s (1/{BRACKET_STEPS_PER_CYCLE} of a cycle; the open-loop "
                                     "thrust schedule "
                                     "is evaluated at every RK4 stage, not held over the step)"),
                     ("yaw turned", f"{deg(turned)} (target 90 deg)"),
                     ("yaw torque the allocation cannot give", f"{fmt(plan.yaw_torque_residual, 3)} N m "
                                                               "(nonzero when roll and pitch inertia differ)")]),
                table(_SUMMARY_HEADER, [_summary_row("bracket-yaw" + ("" if target is v else " (alpha = 0)"),
                                                      s, result)]),
                paragraph("Open loop: horizontal position drifts (reported above); nothing holds it."),
                ctx.mpl_figure(figures.plot_time_series(result), "bracket-yaw time series",
                               "bracket-yaw: roll/pitch cycling turns yaw by a geometric phase; thrusts from the "
                               "rigid_body inverse dynamics."))
        ctx.facts["bracket-yaw"] = f"turned {deg(turned)} of 90 deg in {fmt(s['duration'], 3)} s ({s['stop_reason']})"

    _attempt(sec, "bracket-yaw", bracket)


#: The function that fills each section, by id.
SECTION_FUNCS = {
    "vehicle": _section_vehicle,
    "analysis": _section_analysis,
    "sizing": _section_sizing,
    "authority": _section_authority,
    "tilt": _section_tilt,
    "accessibility": _section_accessibility,
    "observability": _section_observability,
    "simulation": _section_simulation,
}
