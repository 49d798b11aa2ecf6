"""One self-contained HTML report of a vehicle (``ionocraft report``).

:func:`~ionocraft.report.build.build_report` runs the sections of
:mod:`ionocraft.report.sections` and renders the page with the templates of
:mod:`ionocraft.report.html`.
"""

from __future__ import annotations

from .build import Report, build_report, check_out_dir
from .html import png_data_uri
from .sections import DEFAULT_TILT_GRID, SECTIONS, ReportSection

__all__ = ["build_report", "check_out_dir", "Report", "ReportSection", "SECTIONS", "DEFAULT_TILT_GRID",
           "png_data_uri"]
