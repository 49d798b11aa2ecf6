"""The documentation site: the Sphinx build passes with warnings as errors, and the pages render.

One build (``python -m sphinx -W --keep-going -b html docs OUT``, the command of
the README) into a temporary folder; then: every topic page of ``docs/``
and the README's tour are pages of the site, the API reference has a page
for every module of the library (from its numpydoc docstrings), the gallery
shows every figure of ``docs/gallery.py`` with the command that made it,
and headless Chromium (where Debian's ``chromium`` is installed, as
``.ci/run`` does) opens the home page and the gallery and loads every image
(``docs/_static/images-loaded.js`` marks the counts on ``<body>``).
"""

from __future__ import annotations

import html
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

sys.path.insert(0, str(ROOT / "docs"))
import gallery  # noqa: E402

pytest.importorskip("sphinx", reason="the docs extra (sphinx, myst-parser, numpydoc, furo) is not installed")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-d", str(out / "doctrees"),
           "docs", str(out / "html")]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-4000:]
    assert "WARNING" not in res.stderr, res.stderr[-4000:]
    return out / "html"


def _text(page, sep=" "):
    """The page's text: tags replaced by `sep` (" " between blocks; "" keeps a highlighted command whole)."""
    return html.unescape(re.sub(r"<[^>]+>", sep, page.read_text()))


def test_topic_pages_and_tour_are_in_the_site(site):
    for md in sorted((ROOT / "docs").glob("*.md")):
        page = site / f"{md.stem}.html"
        assert page.is_file(), f"docs/{md.name} has no page"
        heading = next(line for line in md.read_text().splitlines() if line.startswith("# "))[2:].strip()
        assert heading.split("`")[0].strip() in _text(page), (md.name, heading)
    tour = _text(site / "tour.html", sep="")
    assert "Quick start" in tour and "pip install -e \".[test]\" && ionocraft paper" in tour
    # the README's links to docs/*.md point at the site's pages
    links = re.findall(r'href="([^"#]+)', (site / "tour.html").read_text())
    assert "thrusters.html" in links and "control.html" in links
    assert not [link for link in links if link.endswith(".md")]


def test_api_reference_covers_every_module(site):
    src = ROOT / "src" / "ionocraft"
    modules = sorted(".".join(("ionocraft",) + p.relative_to(src).with_suffix("").parts)
                     for p in src.rglob("*.py") if "cli" not in p.relative_to(src).parts
                     and p.name not in ("__main__.py",))
    modules = [m.removesuffix(".__init__") for m in modules if m != "ionocraft.__init__"]
    missing = [m for m in modules if not (site / "_autosummary" / f"{m}.html").is_file()]
    assert not missing, f"no API page: {missing}"
    page = _text(site / "_autosummary" / "ionocraft.model.vehicle.html")
    assert "load_vehicle" in page and "Parameters" in page and "Returns" in page
    page = _text(site / "_autosummary" / "ionocraft.analysis.linear_controllability.html")
    assert "controllability" in page and "Examples" in page


def test_gallery_shows_every_figure_with_its_command(site):
    page = (site / "_gallery" / "index.html").read_text()
    images = re.findall(r'<img[^>]+src="([^"]+)"', page)
    text = _text(site / "_gallery" / "index.html")
    assert len(images) == len(gallery.FIGURES)
    for (name, title, command, _), src in zip(gallery.FIGURES, images):
        target = (site / "_gallery" / src).resolve()
        assert target.is_file() and target.name.startswith(name.split(".")[0]), (name, src)
        assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert title in text and command in _text(site / "_gallery" / "index.html", sep=""), command


def test_gallery_refuses_a_failing_command(tmp_path):
    bad = [("x.png", "x", "ionocraft tilt no-such-vehicle --plot x.png", "")]
    with pytest.raises(gallery.GalleryError, match="unknown vehicle 'no-such-vehicle'"):
        gallery.make_gallery(tmp_path, bad)
    assert not (tmp_path / "index.md").exists()


@pytest.mark.parametrize("page, at_least", [("index.html", 0), ("_gallery/index.html", len(gallery.FIGURES))])
def test_chromium_renders_the_pages_and_loads_their_images(site, page, at_least, chromium_dom):
    dom = chromium_dom(site / page)
    body = re.search(r"<body[^>]*>", dom)
    assert body, dom[:500]
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', body.group(0)))
    assert "data-images-loaded" in attrs, f"the page's script did not run: {body.group(0)}"
    assert int(attrs["data-images-loaded"]) == int(attrs["data-images-total"]) >= at_least
    assert "ionocraft" in dom and "Figure gallery" in dom
