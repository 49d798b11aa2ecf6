"""The figure gallery of the docs site: each figure made by the command shown under it, at build time.

A Sphinx extension (``extensions = [..., "gallery"]`` in ``conf.py``): when
the build starts it runs every command of :data:`FIGURES` through
ionocraft's own entry point (:func:`ionocraft.cli.main`, in the build's
process, the working directory a scratch folder that holds the repository's
``examples/``), keeps each figure in ``docs/_gallery/`` and writes the page
``docs/_gallery/index.md`` that shows them with their commands.  A command
that fails, or a figure it does not write, stops the build with the
command's message.  ``docs/_gallery/`` is generated (not in git).
"""

from __future__ import annotations

import contextlib
import io
import os
import shlex
import shutil
import tempfile
import time
from pathlib import Path

#: (file, title, command, caption): the command writes `file` in its working folder.
FIGURES = [
    ("tilt.png", "Which tilt to build",
     "ionocraft tilt paper-ehdav --plot tilt.png",
     "Control authority (ACAI), the yaw torque attainable both ways, the controllability Gramian and the hover "
     "power against the tilt alpha of the paper's EHDAV: the best tilt marked, hover-infeasible tilts grey "
     "(docs/authority.md)."),
    ("sweep.png", "A design sweep",
     "ionocraft sweep paper-ehdav --grid alpha=-0.5:0.5:21 --grid max_thrust=0.1e-3:0.6e-3:11 "
     "--metrics hover_feasible,controllability_rank,acai --out sweep.csv --plot sweep.png --plot-metric acai",
     "ACAI over tilt and maximum thrust: the heat map of a grid of 231 designs, rank-deficient and "
     "hover-infeasible designs hatched, the best marked (docs/sweeps.md)."),
    ("yaw-step.png", "A closed-loop flight",
     "ionocraft simulate paper-ehdav --scenario yaw-step --plot yaw-step.png",
     "States and thrusts of the paper's EHDAV under LQR for a yaw step, thrust limits drawn; the symmetric "
     "thrusters' overlapping lines in distinct widths, the legend saying which overlap (docs/control.md)."),
    ("path.png", "The path in 3-D",
     "ionocraft simulate paper-ehdav --scenario position-step --path-plot path.png",
     "The path of a position step in 3-D beside its top view (x-y), from the start (o) to the end (X, drawn "
     "over the reference *), equal scale on every axis (docs/control.md)."),
    ("iv.png", "Townsend's law fitted to I-V data",
     "ionocraft fit-iv examples/iv_example.csv --gap 500e-6 --plot iv.png",
     "Townsend's law fitted to corona current against voltage, I = C V (V - V0), and the thrust against the "
     "current with its fitted slope k (T = k I) (docs/thrusters.md)."),
    ("design.png", "An optimized design",
     "ionocraft design paper-ehdav --vary alpha=0:1.2 --maximize acai --constraint controllability_rank>=12 "
     "--plot design.png",
     "Slices of the objective through the optimum tilt and the optimizer's convergence (docs/design.md)."),
    ("ehdav-spin.png", "Losing a thruster, spinning to stay",
     "ionocraft simulate paper-ehdav --scenario lose-thruster --model quaternion --controller relaxed-hover "
     "--duration 0.6 --spin-plot ehdav-spin.png",
     "The paper's EHDAV loses thruster 1 in a level hover at 0.2 s; detected 2 ms later, the relaxed-hover "
     "controller spins it up on thrusters 2 and 4 and settles into the relaxed hover on 3 and 4 (-200.7 rad/s "
     "about an axis tilted 12.3 deg in the body, vertical in the world): position error, spin rate, thrusts and "
     "the tilt of the axis against time (docs/faults.md)."),
]

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "_gallery"


class GalleryError(RuntimeError):
    """A gallery command failed or wrote no figure."""


def run_command(command, folder):
    """Run one ``ionocraft ...`` command in `folder` through the entry point; its exit status and output."""
    from ionocraft.cli import main

    argv = shlex.split(command)
    if argv[0] != "ionocraft":
        raise GalleryError(f"gallery commands start with 'ionocraft': {command!r}")
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main(argv[1:])
            except SystemExit as stop:
                status = stop.code
    finally:
        os.chdir(cwd)
    return status or 0, out.getvalue(), err.getvalue()


def make_gallery(out=OUT, figures=FIGURES):
    """Run the gallery's commands and write its figures and page into `out`; the seconds each took."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seconds = {}
    with tempfile.TemporaryDirectory(prefix="ionocraft-gallery-") as scratch:
        shutil.copytree(ROOT / "examples", Path(scratch) / "examples")
        for name, _title, command, _caption in figures:
            start = time.perf_counter()
            status, _, err = run_command(command, scratch)
            made = Path(scratch) / name
            if status not in (0, 1) or not made.is_file():
                last = err.strip().splitlines()[-1] if err.strip() else "no message"
                raise GalleryError(f"gallery: `{command}` exited {status} without {name}: {last}")
            shutil.copyfile(made, out / name)
            seconds[name] = time.perf_counter() - start
    lines = ["# Figure gallery", "",
             "Each figure is made by the command under it (run in a folder holding the repository's",
             "`examples/`), when the site is built: they show what the current code draws.", ""]
    for name, title, command, caption in figures:
        lines += [f"## {title}", "", f"```{{figure}} {name}", f":alt: {title}", "", caption, "```", "",
                  "```bash", command, "```", ""]
    (out / "index.md").write_text("\n".join(lines))
    return seconds


def _build_started(app):
    seconds = make_gallery()
    total = sum(seconds.values())
    from sphinx.util import logging

    logging.getLogger(__name__).info(f"gallery: {len(seconds)} figures in {total:.1f} s")


def setup(app):
    """Sphinx extension entry point: make the gallery when the build starts."""
    app.connect("builder-inited", _build_started)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
