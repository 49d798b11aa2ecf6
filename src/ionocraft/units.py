"""Formatting of physical quantities for reports and messages.

>>> format_si(1.64e-4, "N"), format_si(1760.4, "V")
('164 uN', '1.76 kV')

The figures' unit display (:func:`display_unit`, :func:`axis_label`,
:func:`scale_axis`) is here too, so that every layer's figures share it.
"""

from __future__ import annotations

import math
import re

import numpy as np

__all__ = ["format_si", "display_unit", "axis_label", "scale_axis", "ordinal"]

_PREFIXES = [(1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"), (1e-6, "u"), (1e-9, "n"),
             (1e-12, "p")]


def format_si(value, unit, digits=4):
    """A number with an SI prefix, for example ``format_si(1.64e-4, "N") == '164 uN'``.

    Parameters
    ----------
    value : float or None
        The number in the base unit; None or NaN prints as ``unknown``.
    unit : str
        Base unit (``N``, ``A``, ``V``, ``W``, ``N/W``).
    digits : int, optional
        Significant digits (default 4).

    Returns
    -------
    str

    >>> format_si(1.64e-4, "N"), format_si(1760.4, "V"), format_si(None, "W")
    ('164 uN', '1.76 kV', 'unknown')
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "unknown"
    value = float(value)
    if math.isinf(value):
        return ("-" if value < 0 else "") + f"inf {unit}"
    if value == 0:
        return f"0 {unit}"
    for scale, prefix in _PREFIXES:
        if abs(value) >= scale * (1 - 0.5 * 10 ** (1 - digits)):
            return f"{value / scale:.{digits}g} {prefix}{unit}"
    scale, prefix = _PREFIXES[-1]
    return f"{value / scale:.{digits}g} {prefix}{unit}"


_SI_EXPONENTS = {-15: "f", -12: "p", -9: "n", -6: "µ", -3: "m", 0: "", 3: "k", 6: "M", 9: "G"}
_PREFIXABLE = frozenset({"N", "W", "A", "V", "s", "m", "J", "Hz", "g", "Pa", "C", "F", "Wh"})
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _finite_max(values):
    if values is None:
        return 0.0
    arr = np.abs(np.asarray(values, dtype=float).ravel())
    arr = arr[np.isfinite(arr)]
    return float(arr.max()) if arr.size else 0.0


def display_unit(unit, values=None):
    """How to show values of `unit`: ``(factor, shown unit)``, shown value = factor * SI value.

    Radians are shown in degrees; ``kg`` in grams with a prefix; a unit whose
    (comma-separated) parts start with a base SI unit gets the prefix that
    puts the largest magnitude of `values` in [0.1, 100); another unit, when
    the values are far from 1, a power of ten (``10⁻⁶ kg m^2``).  ``None``
    (no declared unit) and ``""`` (dimensionless) are returned unchanged.

    Parameters
    ----------
    unit : str or None
    values : array_like, optional
        The SI values to be shown (NaN ignored).

    Returns
    -------
    factor : float
    shown : str or None

    >>> display_unit("N", [1e-4, 6e-4])
    (1000.0, 'mN')
    >>> display_unit("N, N m (SI ACAI)", [3e-6])
    (1000000.0, 'µN, µN m (SI ACAI)')
    >>> display_unit("kg", [67e-6])[1], display_unit("rad")[1]
    ('mg', 'deg')
    """
    if unit is None or unit == "":
        return 1.0, unit
    unit = str(unit).strip()
    if unit == "rad":
        return 180.0 / math.pi, "deg"
    top = _finite_max(values)
    match = re.match(r"^(.*?)\s*(\(.*\))?$", unit)
    main, note = match.group(1).strip(), match.group(2)
    parts = [p.strip() for p in main.split(",")]
    base_factor = 1.0
    if parts == ["kg"]:
        parts, base_factor = ["g"], 1e3
    heads = [p.split(" ", 1)[0] for p in parts]
    if top == 0.0:
        exponent = 0
    else:
        exponent = 3 * math.floor((math.log10(top * base_factor) + 1.0) / 3.0)
    if all(h in _PREFIXABLE for h in heads) and all(p for p in parts):
        exponent = min(max(exponent, min(_SI_EXPONENTS)), max(_SI_EXPONENTS))
        prefix = _SI_EXPONENTS[exponent]
        shown = ", ".join(prefix + p for p in parts)
        return base_factor * 10.0 ** -exponent, shown + (f" {note}" if note else "")
    if top == 0.0 or 1e-2 <= top < 1e4:
        return 1.0, unit
    exponent = math.floor(math.log10(top))
    return 10.0 ** -exponent, f"10{str(exponent).translate(_SUPERSCRIPT)} {unit}"


def axis_label(name, shown, extra=""):
    """Axis label ``name (unit)``; ``(dimensionless)`` for ``""``, bare name for None.

    Parameters
    ----------
    name : str
        What the axis shows.
    shown : str or None
        The unit as displayed (from :func:`display_unit`).
    extra : str, optional
        Text appended after the unit.

    Returns
    -------
    str

    >>> axis_label("max_thrust", "mN"), axis_label("rank", "")
    ('max_thrust (mN)', 'rank (dimensionless)')
    """
    if shown is None:
        return name + extra
    match = re.match(r"^(.+?)\s*\((.*)\)$", shown)
    if match:                       # "µN, µN m (SI ACAI)" -> "name (µN, µN m; SI ACAI)"
        shown = f"{match.group(1)}; {match.group(2)}"
    return f"{name} ({shown or 'dimensionless'})" + extra


def scale_axis(axis, factor):
    """Show an axis (x, y or a colour bar's) in units `factor` times its data's, with round ticks.

    Parameters
    ----------
    axis : matplotlib.axis.Axis
        The axis whose ticks to place and label.
    factor : float
        Shown value = factor x data value (from :func:`display_unit`); 1
        leaves the axis alone.
    """
    if factor == 1.0:
        return
    from matplotlib.ticker import FuncFormatter, Locator, MaxNLocator

    class _Scaled(Locator):
        def __init__(self):
            self._inner = MaxNLocator(nbins="auto", steps=[1, 2, 2.5, 5, 10])

        def set_axis(self, ax):
            super().set_axis(ax)
            self._inner.set_axis(ax)

        def __call__(self):
            lo, hi = self.axis.get_view_interval()
            return self.tick_values(lo, hi)

        def tick_values(self, vmin, vmax):
            return np.asarray(self._inner.tick_values(vmin * factor, vmax * factor)) / factor

    def fmt(value, _pos=None):
        text = f"{value * factor:.6g}"
        return "0" if text == "-0" else text.replace("-", "\u2212")

    axis.set_major_locator(_Scaled())
    axis.set_major_formatter(FuncFormatter(fmt))


def ordinal(k):
    """``2nd``, ``3rd``, ``11th``, ``21st``.

    Parameters
    ----------
    k : int

    Returns
    -------
    str

    >>> [ordinal(k) for k in (1, 2, 3, 4, 11, 12, 13, 21, 40)]
    ['1st', '2nd', '3rd', '4th', '11th', '12th', '13th', '21st', '40th']
    """
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{k}{suffix}"
