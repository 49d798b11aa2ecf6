"""Short, one-line ``repr`` of the results and vehicles a user holds in a REPL or a notebook.

The dataclasses' generated ``repr`` prints every array in full (2.7 kB for
a vehicle, 9 kB for an analysis); these say in one line what the object is
and its key numbers: :func:`short_repr` for hand-picked parts,
:func:`compact_repr` for any dataclass (its scalar fields, the shapes of
its arrays, the lengths of its lists), both cut to :data:`REPR_LIMIT`
characters.  The full data stays in the attributes (and ``to_dict()``,
``text()`` where the class has them).

>>> from dataclasses import dataclass
>>> import numpy as np
>>> @dataclass
... class Result:
...     name: str
...     rank: int
...     A: np.ndarray
...     __repr__ = compact_repr
>>> Result("x", 12, np.zeros((12, 12)))
Result(name='x', rank=12, A=array (12, 12))
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

__all__ = ["REPR_LIMIT", "short_repr", "compact_repr", "format_number"]

#: Longest repr (characters); a longer one is cut, ending in "...)".
REPR_LIMIT = 200


def format_number(x):
    """A number in 4 significant digits (``inf``, ``nan`` as such).

    Parameters
    ----------
    x : float
        Anything ``float()`` takes; anything else is written with ``str``.

    Returns
    -------
    str
    """
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(x):
        return str(x)
    return f"{x:.4g}"


def _cut(text):
    return text if len(text) <= REPR_LIMIT else text[:REPR_LIMIT - 4] + "...)"


def short_repr(obj, *parts):
    """``ClassName(part, part, ...)`` of the parts given (strings), cut to :data:`REPR_LIMIT`.

    Parameters
    ----------
    obj : object
        The object whose class names the repr.
    *parts : str
        What to say, in order; empty ones are left out.

    Returns
    -------
    str
    """
    return _cut(f"{type(obj).__name__}({', '.join(str(p) for p in parts if p)})")


def _value(v):
    """A field's value in a few characters, or None to leave it out."""
    if v is None or isinstance(v, (bool, np.bool_)):
        return repr(v if v is None else bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return format_number(v)
    if isinstance(v, complex):
        return f"{format_number(v.real)}{'+' if v.imag >= 0 else '-'}{format_number(abs(v.imag))}j"
    if isinstance(v, str):
        return repr(v) if len(v) <= 40 else repr(v[:37] + "...")
    if isinstance(v, np.ndarray):
        return f"array {v.shape}" if v.size > 3 or v.ndim > 1 else "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, (list, tuple)) and v and all(isinstance(x, str) for x in v) and len(v) <= 3:
        return "[" + ", ".join(repr(x) for x in v) + "]"
    if isinstance(v, (list, tuple, set, frozenset, Mapping)):
        return f"<{len(v)} items>" if len(v) else None
    shape = getattr(v, "shape", None)
    if isinstance(shape, tuple):          # a SymPy matrix, an array-like
        return f"<{type(v).__name__} {shape}>"
    name = getattr(v, "name", None)
    return f"<{type(v).__name__} {name!r}>" if isinstance(name, str) else f"<{type(v).__name__}>"


def compact_repr(self):
    """A dataclass's repr with its scalars, array shapes and list lengths (cut to :data:`REPR_LIMIT`).

    Parameters
    ----------
    self : dataclass instance
        Fields declared with ``repr=False`` are left out, and so are empty
        lists; every other field is written in a few characters.

    Returns
    -------
    str
    """
    parts = []
    for f in dataclasses.fields(self):
        if not f.repr:
            continue
        text = _value(getattr(self, f.name, None))
        if text is not None:
            parts.append(f"{f.name}={text}")
    return short_repr(self, *parts)
