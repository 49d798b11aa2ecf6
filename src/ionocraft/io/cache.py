"""The results cache: JSON files in ``~/.cache/ionocraft`` that later runs read instead of recomputing.

Work that is slow and depends only on its inputs and on code (the SymPy
derivation of the Jacobians, symbolic rank conditions, the text of the
paper's equations) is kept as JSON between runs.  A file is named by its
kind and a hash of everything the result depends on (:func:`cache_path`):

- the versions of ionocraft, Python, NumPy and the libraries that compute it;
- a *key*: the inputs (vehicle file, parameters, model, options), any
  ``repr``-able value;
- the bytes of the source files that compute it,

so a changed input, equation or library never meets a stale file.  Files are
written atomically (:func:`ionocraft.io.outputs.atomic_write`); a missing,
unreadable or damaged file (bad JSON, or a record that fails the caller's
check) is computed again and rewritten; an unwritable folder means no cache
and the same results.  The folder is ``$IONOCRAFT_CACHE_DIR``, else
``$XDG_CACHE_HOME/ionocraft``, else ``~/.cache/ionocraft``.

>>> import os, tempfile
>>> os.environ["IONOCRAFT_CACHE_DIR"] = tempfile.mkdtemp()
>>> calls = []
>>> def compute():
...     calls.append(1)
...     return {"answer": 42}
>>> first = cached_json("example", ("key", 1), (), compute)
>>> again = cached_json("example", ("key", 1), (), compute)
>>> first == again == {"answer": 42}, len(calls)
(True, 1)
>>> del os.environ["IONOCRAFT_CACHE_DIR"]
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import os
import sys
from functools import cache
from pathlib import Path

from .. import __version__
from ..errors import IonocraftError
from .outputs import atomic_write

__all__ = ["PACKAGE", "cache_folder", "cache_path", "cached_json", "package_sources", "read_cached", "vehicle_key",
           "write_cached"]


def cache_folder():
    """The cache folder: ``$IONOCRAFT_CACHE_DIR``, else ``$XDG_CACHE_HOME/ionocraft``, else ``~/.cache/ionocraft``.

    Returns
    -------
    pathlib.Path
        It may not exist yet (it is created at the first write).
    """
    folder = os.environ.get("IONOCRAFT_CACHE_DIR")
    if not folder:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        folder = os.path.join(base, "ionocraft")
    return Path(folder)


@cache
def _versions(packages):
    """Versions of ionocraft, Python and `packages` (distribution names); None if one is not installed."""
    try:
        libraries = [importlib.metadata.version(p) for p in packages]
    except importlib.metadata.PackageNotFoundError:
        return None
    return (__version__, sys.version, *libraries)


@cache
def _file_bytes(path):
    return Path(path).read_bytes()


#: The folder of the ionocraft package (the sources of :func:`package_sources` are named relative to it).
PACKAGE = Path(__file__).resolve().parents[1]


def package_sources(*names):
    """Source files of ionocraft, for a cache key: a folder gives every ``.py`` file in it, sorted.

    Parameters
    ----------
    *names : str
        Files or folders relative to the package, e.g. ``"model"`` or
        ``"analysis/paper.py"``.

    Returns
    -------
    tuple of str
        Absolute paths, in the order given.

    >>> [Path(p).name for p in package_sources("model/states.py", "io")][:2]
    ['states.py', '__init__.py']
    """
    out = []
    for name in names:
        path = PACKAGE / name
        if path.is_dir():
            out.extend(str(f) for f in sorted(path.glob("*.py")))
        else:
            out.append(str(path))
    return tuple(out)


def vehicle_key(vehicle, values=True):
    """What identifies a vehicle's results, for a cache key: its file and its parameters.

    Parameters
    ----------
    vehicle : Vehicle
    values : bool, optional
        Include the parameters' values (default True).  A result of the
        symbolic route (:meth:`~ionocraft.model.vehicle.Vehicle.symbolic`:
        the parameters are symbols) depends on every parameter's metadata
        (symbol, range, expression, ...) but not on its value: give False.

    Returns
    -------
    tuple
        The SHA-256 of the parsed vehicle file as canonical JSON
        (``vehicle.identity()``) and, per parameter, every field of its
        :class:`~ionocraft.model.vehicle.Parameter` (the value only with `values`).
    """
    params = tuple((name, tuple((f.name, getattr(p, f.name)) for f in dataclasses.fields(p)
                                if values or f.name != "value"))
                   for name, p in vehicle.parameters.items())
    return vehicle.identity()["spec_sha256"], params


def cache_path(kind, key, sources, packages=("numpy", "sympy", "mpmath"), label=None):
    """Where the result of `kind` for `key` is kept, or None when it cannot be named.

    Parameters
    ----------
    kind : str
        What the file holds (the start of its name), e.g. ``"jacobians"``.
    key : object
        Everything of the inputs the result depends on; its ``repr`` is
        hashed, so it must be made of plain values (str, numbers, tuples,
        lists, dicts, None) whose ``repr`` is stable.
    sources : sequence of str or os.PathLike
        The source files of the code that computes the result (hashed by
        content; :func:`package_sources` names them).
    packages : sequence of str, optional
        Distributions whose version the result depends on (ionocraft's and
        Python's always count).
    label : str, optional
        Readable part of the file name after `kind` (e.g. the model).

    Returns
    -------
    pathlib.Path or None
        None when a package is not installed or a source file cannot be read.
    """
    versions = _versions(tuple(packages))
    if versions is None:
        return None
    digest = hashlib.sha256(repr((kind, key, versions)).encode())
    try:
        for path in sources:
            digest.update(_file_bytes(os.fspath(path)))
    except OSError:
        return None
    name = f"{kind}-{label}-" if label else f"{kind}-"
    return cache_folder() / f"{name}{digest.hexdigest()[:20]}.json"


def read_cached(path, valid=None):
    """The JSON value kept at `path`, or None when there is none or it is damaged.

    Parameters
    ----------
    path : pathlib.Path or None
    valid : callable, optional
        ``valid(value)`` is True for a usable record; a record for which it
        is False or raises (KeyError, TypeError, ValueError, ...) counts as damaged.

    Returns
    -------
    object or None
    """
    if path is None:
        return None
    try:
        value = json.loads(Path(path).read_text())
        if valid is None or valid(value):
            return value
    except (OSError, ValueError, KeyError, IndexError, TypeError, AttributeError):
        pass                 # no file yet, or an unreadable one: the caller computes again
    return None


def write_cached(path, value):
    """Keep the JSON value `value` at `path` (atomically); nothing happens if the folder is not writable.

    Parameters
    ----------
    path : pathlib.Path or None
    value : object
        JSON-ready (NaN and infinities are written as JSON's extensions and read back).
    """
    if path is None:
        return
    try:
        atomic_write(path, lambda tmp: Path(tmp).write_text(json.dumps(value)))
    except (OSError, IonocraftError):
        pass                 # a read-only home: no cache, same results


def cached_json(kind, key, sources, compute, valid=None, packages=("numpy", "sympy", "mpmath"), label=None):
    """`compute()`'s JSON value, read from the cache when it was kept by an earlier run.

    The value returned is always the JSON round trip of what `compute`
    returned (a tuple becomes a list, dict keys become strings), so a result
    read from the cache and a computed one are identical.

    Parameters
    ----------
    kind : str
        What the file holds (:func:`cache_path`).
    key : object
        The inputs the result depends on (:func:`cache_path`).
    sources : sequence of str or os.PathLike
        The source files of the code that computes it (:func:`cache_path`).
    compute : callable
        ``compute()`` returns a JSON-ready value.
    valid : callable, optional
        ``valid(record)`` is True for a usable kept record (:func:`read_cached`).
    packages : sequence of str, optional
        Distributions whose versions the result depends on (:func:`cache_path`).
    label : str, optional
        Readable part of the file name (:func:`cache_path`).

    Returns
    -------
    object
    """
    path = cache_path(kind, key, sources, packages=packages, label=label)
    value = read_cached(path, valid)
    if value is not None:
        return value
    value = json.loads(json.dumps(compute()))
    write_cached(path, value)
    return value
