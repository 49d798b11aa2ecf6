"""One self-contained HTML report of a vehicle (``ionocraft report VEHICLE --out DIR``).

:func:`build_report` runs, for one vehicle, everything the package knows how
to say about it and writes a single HTML file that needs nothing else to open
(no network, no other file): CSS inline, figures as base64 PNG ``data:`` URIs,
and a Content-Security-Policy that forbids the page from loading anything.
Sections, in order (:data:`~ionocraft.report.sections.SECTIONS`):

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
   the brackets that add directions, missing states, conserved quantities,
   the small-time local controllability verdict (:mod:`ionocraft.analysis.stlc`).
7. **Observability** (:func:`ionocraft.analysis.observability.observability`):
   the observability rank at hover and the unobservable states for the
   onboard IMU and five larger sensor sets.
8. **Simulated scenarios** (:func:`~ionocraft.simulation.core.simulate`):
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

The page is rendered from Jinja2 templates with autoescaping
(:mod:`ionocraft.report.html`); the content of each section is in
:mod:`ionocraft.report.sections`.  A tiny inline script, run on ``load``,
records on ``<body>`` how many images decoded (``data-figures-loaded``)
next to how many were embedded (``data-figures-expected``): the test
renders the page in headless Chromium and compares them.
"""

from __future__ import annotations

import datetime
import os
import sys
import time
from dataclasses import dataclass, field

from .. import __version__
from ..errors import IonocraftError, ParameterError
from ..io.outputs import atomic_write, check_output_path, provenance, provenance_json
from ..io.progress import progress_bar
from ..model.dynamics import check_model
from ..model.vehicle import vehicle_identity
from .html import DPI, kv, one_line, render_page
from .sections import (
    DEFAULT_TILT_GRID,
    SECTION_FUNCS,
    SECTIONS,
    ReportSection,
    _Context,
)

__all__ = ["Report", "build_report", "check_out_dir"]

_CSP = "default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'"

#: Facts of the "at a glance" table, in order (each section adds its own).
_FACTS = ("hover", "Kalman rank", "rank condition", "sizing", "ACAI", "single failures", "best tilt",
          "accessibility", "scenarios", "bracket-yaw")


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


def _command_line(vehicle, model):
    sets = [f"--set {n}={value!r}" for n, value in vehicle_identity(vehicle)["overrides"].items()]
    return " ".join(["ionocraft report", str(vehicle.source or vehicle.name)] + sets
                    + ([f"--model {model}"] if model != "paper" else []) + ["--out DIR"])


def _document(ctx, sections, seconds, record=None):
    """The page's HTML text."""
    v = ctx.vehicle
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    command = None
    if record and record.get("vehicle"):
        command = f"Command: {record['command']}; vehicle file sha256 {record['vehicle']['spec_sha256']}"
    return render_page(
        title=f"ionocraft report: {v.name}", csp=_CSP, provenance=provenance_json(record) if record else None,
        n_figures=ctx.n_figures,
        intro=(f"{v.description or v.name} -- model '{ctx.model}'. Everything below is computed by ionocraft "
               f"{__version__} for this vehicle; a section that could not be computed says why."),
        facts=kv([(k, ctx.facts[k]) for k in _FACTS if k in ctx.facts]), sections=sections,
        footer=(f"Generated {stamp} in {seconds:.1f} s by ionocraft {__version__}: "
                + _command_line(v, ctx.model)),
        command=command)


def check_out_dir(out_dir, filename="report.html"):
    """Check the report folder before any work: a folder (created later, with its parents) we can write.

    Parameters
    ----------
    out_dir : str or os.PathLike
        The folder.
    filename : str, optional
        The page's file name inside it (a plain name ending in ``.html``).

    Returns
    -------
    str
        `out_dir` as a string.

    Raises
    ------
    ParameterError
        A bad file name, a folder that cannot be created or written, or a
        page path that is a folder.
    """
    out_dir = os.fspath(out_dir)
    if not isinstance(filename, str) or not filename.endswith(".html") or os.path.basename(filename) != filename:
        raise ParameterError(f"report file name must be a plain name ending in .html, got {filename!r}")
    check_output_path(out_dir, "--out", directory=True)
    page = os.path.join(out_dir, filename)
    if os.path.isdir(page):
        raise ParameterError(f"--out {out_dir!r}: {page!r} is a folder, so the page cannot be written")
    return out_dir


def build_report(vehicle, out_dir, model="paper", filename="report.html", tilt_grid=None, lie_depth=4,
                 symbolic=True, progress=False, dpi=DPI):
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
        :data:`~ionocraft.report.sections.DEFAULT_TILT_GRID`, clipped to alpha's allowed range).
    lie_depth : int, optional
        Largest Lie-bracket depth of the accessibility test (default 4).
    symbolic : bool, optional
        Include the symbolic A, B and rank condition (SymPy, about 1.5 s;
        default True).
    progress : bool or None, optional
        Show the progress through the sections on stderr
        (:func:`ionocraft.io.progress.progress_bar`: the section being
        computed, and the time of each finished one; default False; None:
        the same as True, a report takes several seconds).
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
    check_model(model)
    out_dir = check_out_dir(out_dir, filename)
    grid = DEFAULT_TILT_GRID if tilt_grid is None else tuple(tilt_grid)
    if len(grid) != 3 or not int(grid[2]) >= 2:
        raise ParameterError(f"tilt_grid must be (start, stop, count) with count >= 2, got {tilt_grid!r}")
    start_all = time.perf_counter()
    ctx = _Context(vehicle, model, grid, lie_depth, bool(symbolic), int(dpi))
    sections = []
    # one line per section in a log (interval 0), a bar redrawn in place on a terminal
    with progress_bar(len(SECTIONS), f"report {vehicle.name}", unit="section", show=progress is None or progress,
                      interval=0) as bar:
        for sid, title in SECTIONS:
            sec = ReportSection(sid, title)
            bar.set_postfix_str(f"{title} ...")
            t0 = time.perf_counter()
            try:
                SECTION_FUNCS[sid](ctx, sec)
            except IonocraftError as exc:
                sec.status, sec.reason = "failed", one_line(exc)
            except Exception as exc:            # a bug: keep the rest of the report, say so loudly
                sec.status, sec.reason = "error", f"internal error: {type(exc).__name__}: {one_line(exc)}"
                bar.write(f"ionocraft report: {title}: {sec.reason}", file=sys.stderr)
            sec.seconds = time.perf_counter() - t0
            bar.set_postfix_str(f"{title} {sec.seconds:.1f} s"
                                + ("" if sec.status == "ok" else f" ({sec.status})"), refresh=False)
            bar.update(1)
            sections.append(sec)
    seconds = time.perf_counter() - start_all
    record = provenance("report", vehicle=vehicle, model=model, call="ionocraft.report.build_report",
                        settings={"tilt_grid": list(grid), "lie_depth": lie_depth, "symbolic": bool(symbolic)})
    text = _document(ctx, sections, seconds, record)
    path = os.path.join(out_dir, filename)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    atomic_write(path, write)
    return Report(path=path, sections=sections, n_figures=ctx.n_figures, seconds=time.perf_counter() - start_all,
                  vehicle_name=vehicle.name, model=model, hover_feasible=ctx.hover()[1] is None, provenance=record)
