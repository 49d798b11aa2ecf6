"""Rich display of results in Jupyter: a Markdown table of the key numbers with units, the full text folded.

A result class mixes in :class:`RichDisplay` and defines
``_display_title()`` and ``_display_rows()`` (``(quantity, value, unit)``
tuples); if it has a ``text()`` (or ``summary()`` returning a string), that
is folded below the table.  Jupyter calls ``_repr_markdown_``; plain
``repr`` is unchanged.

>>> class Demo(RichDisplay):
...     def _display_title(self):
...         return "demo"
...     def _display_rows(self):
...         return [("hover thrust", 1.5e-4, "N"), ("controllable", True, "")]
>>> print(Demo()._repr_markdown_())
**demo**
<BLANKLINE>
| quantity | value | unit |
|---|---|---|
| hover thrust | 0.15 | mN |
| controllable | yes |  |
<BLANKLINE>
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from ..units import display_unit

__all__ = ["RichDisplay", "format_value", "markdown_table"]


def format_value(value):
    """A value as a table cell: 6 significant digits, yes/no, lists joined, Markdown's ``|`` escaped.

    Parameters
    ----------
    value : object

    Returns
    -------
    str

    >>> format_value(0.123456789), format_value(False), format_value(["x", "yaw"]), format_value(None)
    ('0.123457', 'no', 'x, yaw', '-')
    """
    if value is None:
        return "-"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (list, tuple)):
        return ", ".join(format_value(v) for v in value) if value else "none"
    if isinstance(value, numbers.Integral):
        return f"{int(value):,}"
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value).replace("|", "\\|").replace("\n", " ")
    if math.isnan(number):
        return "nan"
    return f"{number:.6g}"


#: The smallest prefixed unit a table shows for a base unit; a smaller value is shown in the base unit with two
#: digits (a position error of 6.9e-17 m is rounding, not "0.068685 fm").
_SMALLEST_SHOWN = {"m": 1e-9}


def _shown(value, unit):
    """(value, unit) in the unit a reader takes in at a glance (:func:`ionocraft.units.display_unit`):
    mN instead of 0.00015 N, deg instead of rad, a fraction as a percentage; text and yes/no values as
    they are.

    >>> _shown(6.8685e-17, "m"), _shown(0.002, "fraction"), _shown(0.0042, "m"), _shown(9.9e-17, "rad")
    (('6.9e-17', 'm'), (0.2, '%'), (4.2, 'mm'), ('5.7e-15', 'deg'))
    """
    values = value if isinstance(value, (list, tuple)) else [value]
    if not unit or not values or not all(isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
                                         for v in values):
        return value, unit
    if unit == "fraction":
        scaled = [float(v) * 100.0 for v in values]
        return (scaled if isinstance(value, (list, tuple)) else scaled[0]), "%"
    if unit == "rad":
        finite = [abs(float(v)) for v in values if math.isfinite(float(v))]
        if 0.0 < max(finite, default=0.0) < 1e-9:      # rounding: two digits, not 5.67509e-15
            texts = [f"{math.degrees(float(v)):.2g}" for v in values]
            return (texts if isinstance(value, (list, tuple)) else texts[0]), "deg"
    floor = _SMALLEST_SHOWN.get(unit)
    if floor is not None:
        finite = [abs(float(v)) for v in values if math.isfinite(float(v))]
        top = max(finite, default=0.0)
        if 0.0 < top < floor:          # below the smallest unit shown: the SI value, two digits
            texts = [f"{float(v):.2g}" for v in values]
            return (texts if isinstance(value, (list, tuple)) else texts[0]), unit
    factor, shown = display_unit(unit, [float(v) for v in values])
    if factor == 1.0:
        return value, shown
    scaled = [float(v) * factor for v in values]
    return (scaled if isinstance(value, (list, tuple)) else scaled[0]), shown


def markdown_table(rows, header=("quantity", "value", "unit")):
    """A Markdown table of ``(quantity, value, unit)`` rows, each value in a readable unit.

    Parameters
    ----------
    rows : iterable of tuple
        ``(quantity, value, SI unit)``.
    header : tuple of str, optional

    Returns
    -------
    str

    Examples
    --------
    >>> print(markdown_table([("hover thrust", 1.5e-4, "N"), ("tilt", 0.3, "rad")]), end="")
    | quantity | value | unit |
    |---|---|---|
    | hover thrust | 0.15 | mN |
    | tilt | 17.1887 | deg |
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for quantity, value, unit in rows:
        value, unit = _shown(value, unit)
        cells = [str(quantity).replace("|", "\\|"), format_value(value), str(unit or "").replace("|", "\\|")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


class RichDisplay:
    """Mixin: ``_repr_markdown_`` from ``_display_title()``, ``_display_rows()`` and the text, if any."""

    def _display_title(self):
        return type(self).__name__

    def _display_rows(self):
        return []

    def _display_text(self):
        for name in ("text", "summary"):
            fn = getattr(self, name, None)
            if callable(fn):
                try:
                    out = fn()
                except TypeError:
                    continue
                if isinstance(out, str):
                    return out
        return None

    def _repr_markdown_(self):
        out = f"**{self._display_title()}**\n\n" + markdown_table(self._display_rows())
        text = self._display_text()
        if text:
            body = text.replace("```", "'''")
            out += f"\n<details><summary>full text</summary>\n\n```text\n{body}\n```\n\n</details>\n"
        return out
