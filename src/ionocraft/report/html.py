"""HTML of the report: Jinja2 templates with autoescaping, numbers for tables, embedded figures.

Every piece of the page is rendered from the templates in
``ionocraft/report/templates/`` (``fragments.html.j2``: paragraphs, verdicts,
tables, figures; ``report.html.j2``: the page, with ``report.css`` and
``figures.js`` inline) by an environment with autoescaping on: text is
escaped wherever it is put in, and a rendered fragment is
:class:`markupsafe.Markup` (HTML that is not escaped again), so fragments
nest.

>>> str(paragraph("a < b"))
'<p>a &lt; b</p>'
>>> str(table(["x"], [[Markup("<b>1</b>")]]))
'<div class="scroll"><table><thead><tr><th>x</th></tr></thead><tbody><tr><td><b>1</b></td></tr></tbody></table></div>'
>>> fmt(1.0), fmt(0.1234567), fmt(float("nan")), fmt(True)
('1', '0.1235', '-', 'yes')
>>> png_data_uri(b"\\x89PNG")
'data:image/png;base64,iVBORw=='
"""

from __future__ import annotations

import base64
import functools
import io
import math

import numpy as np
from markupsafe import Markup, escape  # noqa: F401  (Jinja2's escaping; the doctests and sections use them)

__all__ = ["fmt", "deg", "one_line", "paragraph", "h3", "verdict", "reason", "ul", "table", "kv",
           "matrix", "figure", "png_data_uri", "figure_png", "png_size", "render_page", "DPI"]

#: Resolution of the report's figures (about 1100 px across for a 10-inch figure: legible legends).
DPI = 110


@functools.lru_cache(maxsize=1)
def _environment():
    import jinja2

    return jinja2.Environment(loader=jinja2.PackageLoader("ionocraft.report", "templates"),
                              autoescape=True, keep_trailing_newline=True, undefined=jinja2.StrictUndefined)


def _fragments():
    return _environment().get_template("fragments.html.j2").module


# --------------------------------------------------------------------------- text

def fmt(x, digits=4):
    """A number for a table: integers exact, others to `digits` significant digits; NaN/None as '-'.

    Parameters
    ----------
    x : float, int, bool or None
        The value.
    digits : int, optional
        Significant digits of a non-integer (default 4).

    Returns
    -------
    str
    """
    if x is None:
        return "-"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    x = float(x)
    if math.isnan(x):
        return "-"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == 0:
        return "0"
    if x.is_integer() and abs(x) < 1e6:
        return str(int(x))
    return f"{x:.{digits}g}"


def deg(rad, digits=4):
    """An angle given in rad as ``'12.3 deg'`` (`digits` significant digits); '-' for None or not finite.

    Parameters
    ----------
    rad : float or None
        The angle (rad).
    digits : int, optional
        Significant digits (default 4).

    Returns
    -------
    str

    >>> deg(math.pi / 4)
    '45 deg'
    """
    return "-" if rad is None or not np.isfinite(rad) else f"{math.degrees(rad):.{digits}g} deg"


def one_line(exc):
    """An exception's message as one line (its type name when it has none).

    Parameters
    ----------
    exc : BaseException

    Returns
    -------
    str
    """
    return " ".join(str(exc).split()) or type(exc).__name__


# --------------------------------------------------------------------------- fragments

def paragraph(text, cls=None):
    """A paragraph.

    Parameters
    ----------
    text : str or Markup
        Escaped unless Markup.
    cls : str, optional
        Its CSS class.

    Returns
    -------
    Markup
    """
    return _fragments().p(text, cls)


def h3(text):
    """A sub-heading of a section.

    Parameters
    ----------
    text : str

    Returns
    -------
    Markup
    """
    return _fragments().h3(text)


def verdict(text, good=True):
    """A highlighted one-line verdict (green when good, amber otherwise).

    Parameters
    ----------
    text : str or Markup
    good : bool, optional

    Returns
    -------
    Markup
    """
    return _fragments().verdict(text, good)


def reason(label, text):
    """Why a part of a section is missing: ``<strong>label</strong> text`` in a red box.

    Parameters
    ----------
    label : str
        The part (``"symbolic A and B"``).
    text : str
        The rest of the sentence (``"not computed: ..."``).

    Returns
    -------
    Markup
    """
    return _fragments().reason(label, text)


def ul(items):
    """A bulleted list.

    Parameters
    ----------
    items : iterable of str or Markup

    Returns
    -------
    Markup
    """
    return _fragments().ul(list(items))


def table(header, rows, cls=None, row_header=False):
    """A table in a horizontally scrolling box; the zeros of a ``'matrix'`` table are dimmed.

    Parameters
    ----------
    header : sequence of str or None
        Column headings (None: no heading row).
    rows : iterable of sequences
        Cells (str, numbers or Markup).
    cls : str, optional
        CSS class of the table (``'matrix'``, ``'kv'``, ``'sym'``).
    row_header : bool, optional
        The first cell of each row is a heading.

    Returns
    -------
    Markup
    """
    return _fragments().table(list(header) if header else None, [list(r) for r in rows], cls, row_header)


def kv(pairs):
    """A two-column table of (label, value) pairs.

    Parameters
    ----------
    pairs : iterable of (str, str)

    Returns
    -------
    Markup
    """
    return table(None, [(k, v) for k, v in pairs], cls="kv", row_header=True)


def matrix(values, row_names, col_names, fmt=fmt):
    """A matrix with named rows and columns.

    Parameters
    ----------
    values : 2-D array_like
    row_names, col_names : sequence of str
    fmt : callable, optional
        Formats each entry (default :func:`fmt`).

    Returns
    -------
    Markup
    """
    rows = [[r] + [fmt(x) for x in row] for r, row in zip(row_names, values)]
    return table([""] + list(col_names), rows, cls="matrix", row_header=True)


# --------------------------------------------------------------------------- figures

def png_data_uri(png):
    """A ``data:image/png;base64,...`` URI of PNG bytes.

    Parameters
    ----------
    png : bytes
        The PNG file content.

    Returns
    -------
    str

    >>> png_data_uri(b"ab")
    'data:image/png;base64,YWI='
    """
    return "data:image/png;base64," + base64.b64encode(bytes(png)).decode("ascii")


def figure_png(fig, dpi=DPI):
    """PNG bytes of a matplotlib figure, as a 256-colour palette PNG (no metadata: no software URL inside).

    A plot has few colours: the palette (Pillow's median-cut quantizer, no
    dithering; it keeps white white and light panes grey) looks the same at
    about a third of the bytes, which keeps the self-contained page small at
    a legible resolution.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    dpi : int, optional
        Resolution (default :data:`DPI`).

    Returns
    -------
    bytes
    """
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    buf.seek(0)
    with Image.open(buf) as im:
        palette = im.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                             dither=Image.Dither.NONE)
    out = io.BytesIO()
    palette.save(out, format="PNG")
    return out.getvalue()


def png_size(png):
    """(width, height) in pixels of a PNG (Pillow reads the header).

    Parameters
    ----------
    png : bytes

    Returns
    -------
    tuple of int

    Raises
    ------
    ValueError
        When the bytes are not a PNG.
    """
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(bytes(png))) as im:
            if im.format != "PNG":
                raise ValueError(f"not a PNG but {im.format}")
            return im.size
    except UnidentifiedImageError:
        raise ValueError("not a PNG") from None


def figure(png, alt, caption):
    """An embedded figure: the PNG as a ``data:`` URI with its size, and a caption.

    Parameters
    ----------
    png : bytes
    alt : str
        Text alternative.
    caption : str

    Returns
    -------
    Markup
    """
    width, height = png_size(png)
    return _fragments().figure(png_data_uri(png), alt, caption, width, height)


# --------------------------------------------------------------------------- page

def render_page(**context):
    """The whole page from ``report.html.j2``.

    Parameters
    ----------
    **context
        The template's variables: ``title``, ``csp``, ``provenance`` (JSON
        text or None), ``n_figures``, ``intro``, ``facts`` (Markup),
        ``sections`` (objects with ``id``, ``title``, ``status``, ``reason``
        and ``body``, a list of Markup), ``footer`` and ``command`` (text
        or None).

    Returns
    -------
    str
    """
    return _environment().get_template("report.html.j2").render(fragments=_fragments(), **context)
