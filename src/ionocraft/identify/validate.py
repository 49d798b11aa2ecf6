"""Validation of an identified vehicle: replay against logs, fit per output, the figure, the vehicle file.

:func:`validate` flies the identified plant over a log's thrust (from the
log's own smoothed first state, or the fitted initial state for the fitted
log) and gives, per output, the fit % (``100 (1 - |y - y_hat| / |y - mean
y|)``, as MATLAB's ``compare``) and the NRMSE (RMS error / range).
:func:`plot_replay` draws measured against replayed, with units on the axes.
:func:`write_vehicle_file` writes the identified vehicle in the
``presets --export`` form: the file's own parameters in place, each with a
``source`` that says how it was estimated and its uncertainty; the identified
inertia (the top-level ``inertia``, now numbers) and damping terms (the
``[damping]`` table) with the same in a comment; the estimates that are not
numbers of a vehicle file (gains, offsets, yaw coupling, initial states) as
``x_identified_...`` entries.  The text is read back and must give the
identified inertia and damping.
"""

from __future__ import annotations

import re
import tomllib

import numpy as np

from ..errors import ParameterError
from ..io.outputs import atomic_write, provenance_json
from ..model.export import vehicle_file_text
from ..model.states import DAMPING_NAMES
from ..model.vehicle import vehicle_from_spec
from .fit import IdentifyResult, _initial_guess, _load
from .log import _KIND, _SI, outputs_of
from .plant import replay

__all__ = ["validate", "plot_replay", "write_vehicle_file", "source_text"]


def validate(result, log=None, mapping=None):
    """Replay the identified plant against a log (default: the fitted one).

    Parameters
    ----------
    result : IdentifyResult
    log : FlightLog, str or os.PathLike, optional
        A held-out log (its first state from its smoothed first rows).
    mapping : str or os.PathLike, optional
        Mapping file of that log's columns.

    Returns
    -------
    dict
        ``log``, ``outputs``, ``fit_percent`` and ``nrmse`` (per output), ``time``, ``measured``,
        ``replayed`` (arrays, for :func:`plot_replay`).
    """
    if not isinstance(result, IdentifyResult):
        raise TypeError("validate needs an IdentifyResult")
    held = log is not None
    lg = result.log if log is None else _load(result.vehicle, log, mapping)
    x0 = _initial_guess(lg) if held else result.x0
    states, ok = replay(result.start_vehicle, result.est, result.estimate[None], x0, lg, result.model)
    y_hat = outputs_of(states[0], lg.names)
    y = lg.outputs
    err = np.linalg.norm(y - y_hat, axis=0)
    spread = np.linalg.norm(y - y.mean(axis=0), axis=0)
    fit = 100.0 * (1.0 - err / np.maximum(spread, 1e-300))
    nrmse = np.sqrt(np.mean((y - y_hat) ** 2, axis=0)) / np.maximum(np.ptp(y, axis=0), 1e-300)
    return {"log": lg.source, "held_out": held, "completed": bool(ok[0]), "outputs": list(lg.names),
            "fit_percent": dict(zip(lg.names, fit.round(3).tolist())),
            "nrmse": dict(zip(lg.names, nrmse.tolist())), "time": lg.time, "measured": y, "replayed": y_hat}


def plot_replay(check, path, title=""):
    """Measured against replayed outputs, one panel per output, SI units on the axes.

    Parameters
    ----------
    check : dict
        From :func:`validate`.
    path : str or os.PathLike
        Figure file (any format matplotlib writes).
    title : str, optional
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = check["outputs"]
    cols = 3 if len(names) > 4 else len(names)
    rows = int(np.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.0 * cols, 2.4 * rows), squeeze=False, sharex=True)
    for k, name in enumerate(names):
        ax = axes[k // cols][k % cols]
        ax.plot(check["time"], check["measured"][:, k], ".", ms=1.5, color="0.6", label="measured")
        ax.plot(check["time"], check["replayed"][:, k], "-", lw=1.0, color="C0", label="replayed")
        ax.set_ylabel(f"{name} ({_SI[_KIND[name]]})")
        ax.set_title(f"fit {check['fit_percent'][name]:.1f} %", fontsize=8)
        if k // cols == rows - 1:
            ax.set_xlabel("time (s)")
    for k in range(len(names), rows * cols):
        axes[k // cols][k % cols].axis("off")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title or f"replay against {check['log']}", fontsize=9)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.06, top=0.92, wspace=0.3, hspace=0.35)
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=90, format=str(path).rsplit(".", 1)[-1]))
    plt.close(fig)


def source_text(result, i):
    """How estimate `i` was found, with its uncertainty (the vehicle file's ``source``).

    Parameters
    ----------
    result : IdentifyResult
    i : int

    Returns
    -------
    str
    """
    lo, hi = result.interval[i]
    iv = f", bootstrap 95 % [{lo:.6g}, {hi:.6g}]" if np.isfinite(lo) else ""
    return (f"identified by ionocraft identify (output error, {result.segments} segment(s)) from "
            f"{result.log.source}: {result.estimate[i]:.6g} +- {result.std_error[i]:.3g} {result.units[i]} "
            f"(1 sigma){iv}")


def _set_plant_lines(lines, result):
    """The identified inertia (the top-level ``inertia``) and damping (the ``[damping]`` table) in the text."""
    est = {e.name: (i, e) for i, e in enumerate(result.est)}
    axes = [n for n in ("inertia_roll", "inertia_pitch", "inertia_yaw") if n in est]
    if axes:
        values = result.plant["inertia"][0]
        note = "; ".join(source_text(result, est[n][0]) for n in axes)
        for k, line in enumerate(lines):
            if re.match(r"^inertia\s*=", line):
                lines[k] = (f"inertia = [{', '.join(repr(float(v)) for v in values)}]   # kg m^2 roll x, pitch y, "
                            f"yaw z: {note}\n")
                break
        else:
            lines.insert(0, f"inertia = [{', '.join(repr(float(v)) for v in values)}]   # {note}\n")
    terms = [e for e in result.est if e.kind == "damping"]
    if not terms:
        return
    damping = result.plant["damping"][0]
    section = None
    placed = set()
    for k, line in enumerate(lines):
        m = re.match(r"^\s*\[\[?\s*([A-Za-z0-9_.\-]+)", line)
        if m:
            section = m.group(1)
            continue
        if section != "damping":
            continue
        for e in terms:
            if re.match(rf"^\s*{DAMPING_NAMES[e.index]}\s*=", line):
                lines[k] = (f"{DAMPING_NAMES[e.index]} = {float(damping[e.index])!r}   # "
                            f"{source_text(result, est[e.name][0])}\n")
                placed.add(e.index)
    missing = [e for e in terms if e.index not in placed]
    if missing:
        if not any(re.match(r"^\s*\[damping\]", line) for line in lines):
            lines.append("\n[damping]\n")
            lines += [f"{n} = {float(damping[j])!r}\n" for j, n in enumerate(DAMPING_NAMES)
                      if j not in {e.index for e in missing}]
        at = next(k for k, line in enumerate(lines) if re.match(r"^\s*\[damping\]", line)) + 1
        for e in missing:
            lines.insert(at, f"{DAMPING_NAMES[e.index]} = {float(damping[e.index])!r}   # "
                             f"{source_text(result, est[e.name][0])}\n")


def write_vehicle_file(result, path, record=None):
    """Write the identified vehicle (see the module docstring).

    Parameters
    ----------
    result : IdentifyResult
    path : str or os.PathLike
    record : dict, optional
        Provenance record (default the result's).

    Returns
    -------
    str
        The text written.
    """
    if not all(result.identifiable):
        raise ParameterError("not writing a vehicle file: " + "; ".join(result.warnings))
    fitted = {e.name: float(result.estimate[i]) for i, e in enumerate(result.est) if e.kind == "parameter"}
    text, _, _ = vehicle_file_text(result.start_vehicle, fitted or None)
    lines = text.splitlines(keepends=True)
    for i, e in enumerate(result.est):
        if e.kind != "parameter":
            continue
        src = source_text(result, i).replace('"', "'")
        for k, line in enumerate(lines):
            if re.match(rf"^\s*{re.escape(e.name)}\s*=\s*\{{", line):
                lines[k] = re.sub(r'source = "(?:[^"\\]|\\.)*"', f'source = "{src}"', line, count=1)
                break
    _set_plant_lines(lines, result)
    extra = []
    for i, e in enumerate(result.est):
        if e.kind not in ("parameter", "inertia", "damping"):
            extra.append(f'x_identified_{e.name} = {{ value = {float(result.estimate[i])!r}, unit = "{e.unit}", '
                         f'source = "{source_text(result, i)}" }}\n')
    first_table = next((k for k, line in enumerate(lines) if line.lstrip().startswith("[")), len(lines))
    if extra:
        note = ("# estimates that are not numbers of a vehicle file (gains, offsets, yaw coupling, initial\n"
                "# states): the plant the identification flew; recorded here with how they were found\n")
        lines[first_table:first_table] = [note, *extra, "\n"]
    text = "".join(lines)
    check = vehicle_from_spec(tomllib.loads(text), None, source=result.start_vehicle.source)
    plant = result.plant
    if not (np.allclose(check.inertia, plant["inertia"][0], rtol=1e-12, atol=0)
            and np.allclose(check.damping, plant["damping"][0], rtol=1e-12, atol=0)):
        raise ParameterError("the identified vehicle file does not give back the identified inertia and damping; "
                             "nothing written")
    rec = record or result.provenance
    out = f"# ionocraft provenance: {provenance_json(rec)}\n" + text

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(out)

    atomic_write(path, write)
    return out
