"""Sphinx configuration of ionocraft's documentation site.

Build it (warnings are errors, as in the suite)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The site is the README's tour, the topic pages of ``docs/`` (Markdown, read
by MyST), the API reference generated from the numpydoc docstrings
(``api.rst``, autosummary) and a gallery of the figures the command line
makes (``gallery.py`` runs each documented command at build time into the
build's ``_gallery`` folder, so every figure is the current code's).
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))                     # gallery.py

import ionocraft  # noqa: E402

project = "ionocraft"
author = "the ionocraft developers"
copyright = "2026, the ionocraft developers"
release = version = ionocraft.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_generated_gallery", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]
smartquotes = False      # quotes in commands and code stay the ones a shell needs when copied
default_role = "autolink"    # `name` in a docstring links to the object where it resolves (as NumPy's docs)

# the API reference: one page per module, from the docstrings
autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "ignore-module-all": True}     # no "Bases: object" lines: the classes stand alone
autodoc_typehints = "none"                 # the numpydoc sections state the types
numpydoc_show_class_members = False        # autosummary lists them; numpydoc would list them twice
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()         # tests/test_api.py checks the docstrings' sections

# MyST: the topic pages' $...$ math, and the README's links to docs/*.md resolved inside the site
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3
# The topic pages are GitHub Markdown first: some go from a page title (#) to ### sections, and some JSON
# examples abbreviate with "..." (highlighted leniently); neither is an error of the site.
suppress_warnings = ["myst.header", "misc.highlighting_failure"]

html_theme = "alabaster"          # Sphinx's own theme: no extra dependency, and the quickest build here
html_title = f"ionocraft {release}"
html_theme_options = {"page_width": "1180px", "sidebar_width": "250px", "description": "EHD aerial vehicles"}
html_sidebars = {"**": ["about.html", "searchfield.html", "navigation.html", "localtoc.html"]}
html_static_path = ["_static"]
html_js_files = ["images-loaded.js"]     # marks loaded images for the suite's Chromium check
