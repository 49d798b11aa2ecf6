"""Writing result files: checked paths, atomic writes, and provenance in every file.

Every file ionocraft writes (CSV, Parquet, NPZ, JSON, HTML, figures) says
what produced it: a *provenance* record (:func:`provenance`) with the
ionocraft version, the command line (or the Python call), the vehicle (name,
source, SHA-256 of its parsed file, every parameter value and the
overrides), the model, the seed and the settings of the run.  Resuming a
file compares the records (:func:`provenance_difference`) and refuses a file
of a different run with one line naming the difference.

Paths are checked before any work starts (:func:`check_output_path`: the
extension, and that the folder exists or can be created and is writable),
and files are written through a temporary sibling and renamed
(:func:`atomic_write`), so nothing is ever half-written.  Missing folders
are created at write time.

This module sits at the bottom of the package (it imports only
:mod:`ionocraft.errors` at import time) so that every layer can use it.

>>> prov = provenance("example", settings={"n": 3})
>>> prov["produced_by"], prov["kind"], prov["settings"]
('ionocraft', 'example', {'n': 3})
>>> provenance_difference(prov, provenance("example", settings={"n": 4}))
'setting n: 3 there, 4 here'
"""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import os
import shlex
import sys
import tempfile
from collections.abc import Mapping

import numpy as np

from .. import __version__
from ..errors import OutputPathError
from .signals import temporary

__all__ = [
    "provenance",
    "provenance_json",
    "provenance_difference",
    "jsonable",
    "set_command",
    "current_command",
    "check_output_path",
    "atomic_write",
    "figure_formats",
    "save_figure",
    "figure_metadata",
    "csv_provenance_lines",
    "read_csv_provenance",
    "OutputPathError",
    "PROVENANCE_KEY",
    "CSV_PROVENANCE_PREFIX",
]

#: Key under which the provenance record is stored (Parquet metadata, NPZ member, PNG text, JSON).
PROVENANCE_KEY = "ionocraft_provenance"
#: First characters of the CSV comment line that holds the provenance record.
CSV_PROVENANCE_PREFIX = "# ionocraft provenance: "

_COMMAND = None

# Keys of a provenance record that say *when* or *how* a run was started, not
# *what* it computed: two records differing only in these describe the same run.
_CIRCUMSTANTIAL = ("command", "created_utc", "call", "python", "platform", "execution")


# --------------------------------------------------------------------------- provenance

def set_command(argv):
    """Record the command line of this process (called by the ``ionocraft`` entry point).

    Parameters
    ----------
    argv : sequence of str
        The words of the command, starting with ``ionocraft``.
    """
    global _COMMAND
    _COMMAND = " ".join(shlex.quote(str(a)) for a in argv)


def current_command():
    """The command line that runs this process, as a shell would read it.

    The ``ionocraft ...`` line when called from the command line; otherwise
    ``python`` and this interpreter's arguments (``python -c`` for inline code).

    >>> isinstance(current_command(), str)
    True
    """
    if _COMMAND is not None:
        return _COMMAND
    return " ".join(["python", *(shlex.quote(str(a)) for a in sys.argv)])


def _version():
    return __version__


def jsonable(obj, *, record=False):
    """Nested results as plain JSON types: what :func:`json.dumps` accepts.

    Parameters
    ----------
    obj : object
        Nested mappings, lists, tuples, NumPy arrays and scalars.
    record : bool, optional
        For a provenance record (False: for a result).  A result's NaN and
        inf become None (JSON null: "no value"), and other objects are left
        as they are; a record keeps every value given, so non-finite numbers
        become their text (``'inf'``) and other objects their ``str``.

    Returns
    -------
    object
        The same structure with plain Python types.

    >>> import numpy as np
    >>> jsonable({"a": np.float64(1.5), "b": [np.inf, np.nan]})
    {'a': 1.5, 'b': [None, None]}
    >>> jsonable({"limits": (0.0, float("inf"))}, record=True)
    {'limits': [0.0, 'inf']}
    """
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v, record=record) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, record=record) for v in obj]
    if isinstance(obj, (np.ndarray, np.generic)) or (record and hasattr(obj, "tolist")):
        return jsonable(obj.tolist(), record=record)
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj) if record else None
    if not record or isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def provenance(kind, *, vehicle=None, model=None, seed=None, settings=None, call=None, inputs=None):
    """The provenance record of a result: what produced it.

    Parameters
    ----------
    kind : str
        What the file holds (``"sweep"``, ``"simulation"``, ``"report"``, ...).
    vehicle : Vehicle, optional
        The vehicle: its ``identity()`` (:meth:`ionocraft.model.vehicle.Vehicle.identity`)
        is recorded.
    model : str, optional
        The dynamic model.
    seed : int, optional
        The seed of the random draws.
    settings : dict, optional
        Everything else that decides the numbers (scenario, grid, metrics,
        dt, ...): plain JSON values.
    call : str, optional
        The Python function that made it (for calls from Python).
    inputs : dict, optional
        Input files other than the vehicle, name -> path; their SHA-256 is
        recorded.

    Returns
    -------
    dict
        JSON-ready: ``produced_by``, ``version``, ``kind``, ``command``,
        ``call``, ``created_utc``, ``vehicle``, ``model``, ``seed``,
        ``settings``, ``inputs``.
    """
    record = {
        "produced_by": "ionocraft",
        "version": _version(),
        "kind": kind,
        "command": current_command(),
        "created_utc": datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat(),
    }
    if call is not None:
        record["call"] = call
    if vehicle is not None:
        record["vehicle"] = vehicle.identity()
    if model is not None:
        record["model"] = model
    if seed is not None:
        record["seed"] = int(seed)
    record["settings"] = jsonable(settings or {}, record=True)
    if inputs:
        files = {}
        for name, path in inputs.items():
            try:
                with open(path, "rb") as fh:
                    files[name] = {"path": os.fspath(path), "sha256": hashlib.sha256(fh.read()).hexdigest()}
            except OSError:
                files[name] = {"path": os.fspath(path), "sha256": None}
        record["inputs"] = files
    return record


def provenance_json(record):
    """The record as one line of JSON (sorted keys).

    Parameters
    ----------
    record : dict
        A provenance record (:func:`provenance`).

    Returns
    -------
    str

    >>> provenance_json({"b": 1, "a": [1.5]})
    '{"a": [1.5], "b": 1}'
    """
    return json.dumps(jsonable(record, record=True), sort_keys=True, allow_nan=False)


def _describe(value):
    if isinstance(value, float):
        return f"{value:.10g}"
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True)
    return repr(value) if isinstance(value, str) else str(value)


def provenance_difference(old, new):
    """The first difference between two provenance records that changes the numbers, or None.

    The command line, the time and the execution settings (workers, chunk
    size, scheduler) do not count.

    Parameters
    ----------
    old : dict or None
        The record of an existing file (None: the file has none).
    new : dict
        The record of this run.

    Returns
    -------
    str or None
        One phrase such as ``"parameter max_thrust: 0.0003 there, 0.0005
        here"``, or None when the runs are the same.
    """
    if old is None:
        return "it has no ionocraft provenance record (written by another program or ionocraft < 0.2)"
    if old.get("kind") != new.get("kind"):
        return f"it holds a {old.get('kind')!r} result, this run makes a {new.get('kind')!r} one"
    if old.get("version") != new.get("version"):
        return f"ionocraft version: {old.get('version')} there, {new.get('version')} here"
    ov, nv = old.get("vehicle"), new.get("vehicle")
    if (ov is None) != (nv is None):
        return "one run has a vehicle, the other not"
    if ov is not None:
        if ov.get("spec_sha256") != nv.get("spec_sha256"):
            return (f"vehicle file: {ov.get('name')!r} from {ov.get('source')!r} (sha256 "
                    f"{str(ov.get('spec_sha256'))[:12]}) there, {nv.get('name')!r} from {nv.get('source')!r} "
                    f"(sha256 {str(nv.get('spec_sha256'))[:12]}) here")
        op, np_ = ov.get("parameters", {}), nv.get("parameters", {})
        for name in sorted(set(op) | set(np_)):
            if op.get(name) != np_.get(name):
                return (f"parameter {name}: {_describe(op.get(name))} there, {_describe(np_.get(name))} here "
                        "(--set)")
    for key in ("model", "seed"):
        if old.get(key) != new.get(key):
            return f"{key}: {_describe(old.get(key))} there, {_describe(new.get(key))} here"
    os_, ns = old.get("settings", {}), new.get("settings", {})
    for name in sorted(set(os_) | set(ns)):
        if name in _CIRCUMSTANTIAL:
            continue
        if os_.get(name) != ns.get(name):
            return f"setting {name}: {_describe(os_.get(name))} there, {_describe(ns.get(name))} here"
    oi, ni = old.get("inputs", {}), new.get("inputs", {})
    for name in sorted(set(oi) | set(ni)):
        if (oi.get(name) or {}).get("sha256") != (ni.get(name) or {}).get("sha256"):
            return f"input {name}: a different file ({(oi.get(name) or {}).get('path')!r} there)"
    return None


# --------------------------------------------------------------------------- CSV

def csv_provenance_lines(record):
    """Comment line(s) that start a CSV file: the provenance record as JSON after ``#``.

    ``numpy.loadtxt`` and ``genfromtxt`` skip them; pandas reads the file with
    ``pandas.read_csv(path, comment="#")``.

    Parameters
    ----------
    record : dict
        A provenance record (:func:`provenance`).

    Returns
    -------
    str
        The line(s), each ending in a newline.

    >>> csv_provenance_lines({"kind": "x"})
    '# ionocraft provenance: {"kind": "x"}\\n'
    """
    return CSV_PROVENANCE_PREFIX + provenance_json(record) + "\n"


def read_csv_provenance(path):
    """The provenance record at the top of a CSV file written by ionocraft, or None.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict or None
    """
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            for line in fh:
                if not line.startswith("#"):
                    return None
                if line.startswith(CSV_PROVENANCE_PREFIX):
                    try:
                        return json.loads(line[len(CSV_PROVENANCE_PREFIX):])
                    except ValueError:
                        return None
    except UnicodeDecodeError:
        return None
    return None


# --------------------------------------------------------------------------- paths

def _nearest_existing(folder):
    current = folder
    while not os.path.exists(current):
        parent = os.path.dirname(current)
        if parent == current:
            break
        current = parent
    return current


def check_output_path(path, option="output", formats=None, directory=False):
    """Check, before any work, that an output can be written; return it unchanged.

    Parameters
    ----------
    path : str or os.PathLike
        The output file (or folder with ``directory=True``).
    option : str, optional
        The option that named it, for the message (``"--plot"``).
    formats : sequence of str, optional
        Allowed extensions without the dot (case-insensitive); None accepts any.
    directory : bool, optional
        The output is a folder (created if missing).

    Returns
    -------
    str

    Raises
    ------
    OutputPathError
        (a :class:`~ionocraft.errors.ParameterError`) for a wrong extension,
        a path that is a folder (or, for a folder output, a file), a folder
        that cannot be created (a file on the way) or is not writable.

    >>> check_output_path("out/tilt.png", "--plot", formats=("png", "pdf"))
    'out/tilt.png'
    >>> check_output_path("tilt.xyz", "--plot", formats=("png", "pdf"))
    Traceback (most recent call last):
    ...
    ionocraft.errors.OutputPathError: --plot 'tilt.xyz': unsupported file type '.xyz'; use .png or .pdf
    """
    text = os.fspath(path)
    if not text:
        raise OutputPathError(f"{option}: empty path")
    if formats is not None and not directory:
        ext = os.path.splitext(text)[1].lower().lstrip(".")
        allowed = [f.lower().lstrip(".") for f in formats]
        if ext not in allowed:
            shown = ", ".join("." + f for f in allowed[:-1]) + (" or " if len(allowed) > 1 else "") \
                + "." + allowed[-1]
            if not ext:
                raise OutputPathError(f"{option} {text!r}: the file name has no extension, so the type is "
                                      f"unknown; use {shown}")
            raise OutputPathError(f"{option} {text!r}: unsupported file type {'.' + ext!r}; use {shown}")
    full = os.path.abspath(text)
    if directory:
        if os.path.exists(full) and not os.path.isdir(full):
            raise OutputPathError(f"{option} {text!r} is a file, not a folder")
        folder = full
    else:
        if os.path.isdir(full):
            raise OutputPathError(f"{option} {text!r} is a folder; give a file name")
        folder = os.path.dirname(full)
    existing = _nearest_existing(folder)
    if not os.path.isdir(existing):
        raise OutputPathError(f"{option} {text!r}: {existing!r} is a file, so the folder cannot be created")
    # what could not be done: write in the folder, or create the missing folders in the nearest existing one
    what = (f"cannot write in the folder {existing!r}" if existing == folder else
            f"cannot create the folder {folder!r} in {existing!r}")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputPathError(f"{option} {text!r}: {what} (permission denied)")
    try:        # permissions are not everything (root, read-only or virtual file systems): really try
        fd, probe = tempfile.mkstemp(prefix=".ionocraft-check-", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputPathError(f"{option} {text!r}: {what} ({exc.strerror or exc})") from None
    return text


def atomic_write(path, write):
    """Write a file through a temporary sibling and rename, so nothing is half-written.

    Missing folders on the way are created.

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    write : callable
        ``write(tmp_path)`` creates the file content at `tmp_path`.

    Raises
    ------
    OSError
        With ``filename`` the destination (never the temporary file).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    suffix = os.path.splitext(path)[1]
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".ionocraft-", suffix=suffix, dir=folder)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror or str(exc), path) from None
    os.close(fd)
    try:
        with temporary(tmp):            # removed too if a signal stops the process meanwhile (io.signals)
            write(tmp)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)     # mkstemp creates 0600; give the usual permissions
            os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if exc.filename in (None, tmp):
            raise OSError(exc.errno, exc.strerror or str(exc), path) from None
        raise
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# --------------------------------------------------------------------------- figures

_FIGURE_FORMATS = None


def figure_formats():
    """File extensions matplotlib can write (``png``, ``pdf``, ``svg``, ``eps``, ...), sorted.

    >>> {"png", "pdf", "svg"} <= set(figure_formats())
    True
    """
    global _FIGURE_FORMATS
    if _FIGURE_FORMATS is None:
        from matplotlib.backend_bases import FigureCanvasBase

        _FIGURE_FORMATS = tuple(sorted(FigureCanvasBase.get_supported_filetypes()))
    return _FIGURE_FORMATS


def figure_metadata(fmt, record):
    """Keyword arguments for ``Figure.savefig`` that embed a provenance record in format `fmt`.

    PNG: text chunks ``Software`` and ``ionocraft_provenance``; PDF: the
    ``Creator`` and ``Subject`` fields; SVG: ``Creator`` and ``Description``;
    PS/EPS: ``Creator``; JPEG/TIFF/WebP: the image comment or description.

    Parameters
    ----------
    fmt : str
        Extension without the dot.
    record : dict or None

    Returns
    -------
    dict
    """
    fmt = fmt.lower()
    creator = f"ionocraft {_version()}"
    text = provenance_json(record) if record is not None else ""
    if fmt == "png":
        meta = {"Software": creator}
        if text:
            meta[PROVENANCE_KEY] = text
        return {"metadata": meta}
    if fmt == "pdf":
        return {"metadata": {"Creator": creator, "Subject": text or None}}
    if fmt in ("svg", "svgz"):
        return {"metadata": {"Creator": creator, "Description": text or None}}
    if fmt in ("ps", "eps"):
        return {"metadata": {"Creator": creator}}
    if fmt in ("jpg", "jpeg", "webp"):
        return {"pil_kwargs": {"comment": (text or creator).encode()}} if fmt != "webp" else {}
    if fmt in ("tif", "tiff"):
        return {"pil_kwargs": {"description": text or creator}}
    return {}


def save_figure(fig, path, record=None, dpi=120, option="--plot"):
    """Save a matplotlib figure atomically, in the format of its extension, with its provenance.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or os.PathLike
        Destination; the extension chooses the format (any of
        :func:`figure_formats`).
    record : dict, optional
        Provenance record to embed (see :func:`figure_metadata`).
    dpi : float, optional
        Resolution of raster formats (default 120).
    option : str, optional
        Option name for the error message.

    Returns
    -------
    str
        The path written.
    """
    path = os.fspath(path)
    check_output_path(path, option, figure_formats())
    fmt = os.path.splitext(path)[1].lower().lstrip(".")
    kwargs = figure_metadata(fmt, record)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi, **kwargs))
    return path
