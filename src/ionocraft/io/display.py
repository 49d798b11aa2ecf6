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
| hover thrust | 0.00015 | N |
| controllable | yes |  |
<BLANKLINE>
"""

from __future__ import annotations

import math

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
    if isinstance(value, bool) or type(value).__name__ == "bool_":
        return "yes" if value else "no"
    if isinstance(value, (list, tuple)):
        return ", ".join(format_value(v) for v in value) if value else "none"
    if isinstance(value, (int,)) or type(value).__name__.startswith("int"):
        return f"{int(value):,}"
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value).replace("|", "\\|").replace("\n", " ")
    if math.isnan(number):
        return "nan"
    return f"{number:.6g}"


def markdown_table(rows, header=("quantity", "value", "unit")):
    """A Markdown table of `rows` (tuples as long as `header`).

    Parameters
    ----------
    rows : iterable of tuple
    header : tuple of str, optional

    Returns
    -------
    str
    """
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(format_value(c) if k == 1 else str(c).replace("|", "\\|")
                                       for k, c in enumerate(row)) + " |")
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
