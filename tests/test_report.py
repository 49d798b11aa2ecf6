"""`ionocraft report`: one self-contained HTML page per vehicle (issue 7, item 5).

The reports are built once per module (paper-ehdav through the command line,
its flat variant alpha = 0 and a variant that cannot hover through the
Python API) and inspected: self-contained (no http(s), every ``src`` a
``data:`` URI, a CSP that forbids loading anything), every section heading,
figures that decode as PNGs of the declared size, numbers that agree with
the modules that computed them, graceful degradation, escaping, and --
when Debian's ``chromium`` is installed -- that headless Chromium loads
every figure.
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
import pathlib
import re
from html.parser import HTMLParser

import numpy as np
import pytest

from ionocraft.errors import HoverInfeasibleError, ParameterError
from ionocraft.model.vehicle import load_vehicle
from ionocraft.report import SECTIONS, build_report

ROOT = pathlib.Path(__file__).resolve().parents[1]
VARIANTS = {"ehdav": {}, "flat": {"alpha": 0.0}, "nohover": {"max_thrust": 1e-4}}


class _Page(HTMLParser):
    """Headings, images, attributes with URLs, and the text of each section."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.h2 = []              # (id, text)
        self.images = []          # attrs dicts
        self.urls = []            # (tag, attr, value) of src/href/action/... attributes
        self.section_text = {}
        self.section_status = {}
        self.body = {}
        self.meta = []
        self._section = None
        self._h2 = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key, value in attrs:
            if key in ("src", "href", "action", "srcset", "poster", "data", "formaction", "background"):
                self.urls.append((tag, key, value or ""))
        if tag == "body":
            self.body = a
        elif tag == "meta":
            self.meta.append(a)
        elif tag == "section":
            self._section = a.get("data-section")
            self.section_status[self._section] = a.get("data-status")
            self.section_text.setdefault(self._section, "")
        elif tag == "h2":
            self._h2 = [a.get("id"), ""]
        elif tag == "img":
            self.images.append(a)

    def handle_endtag(self, tag):
        if tag == "h2" and self._h2 is not None:
            self.h2.append((self._h2[0], " ".join(self._h2[1].split())))
            self._h2 = None
        elif tag == "section":
            self._section = None

    def handle_data(self, data):
        if self._h2 is not None:
            self._h2[1] += data
        if self._section is not None:
            self.section_text[self._section] += data + " "


def parse(text):
    page = _Page()
    page.feed(text)
    page.close()
    for key in page.section_text:
        page.section_text[key] = " ".join(page.section_text[key].split())
    return page


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """name -> (vehicle, html text, parsed page, result dict or Report)."""
    from tests.conftest import run_cli

    root = tmp_path_factory.mktemp("reports")
    out = {}
    res = run_cli("report", "paper-ehdav", "--out", root / "ehdav", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    last = res.stderr.strip().splitlines()[-1]                # progress on stderr, JSON alone on stdout
    assert last.startswith("report paper-ehdav:") and "8/8" in last and "Simulated scenarios" in last, res.stderr
    assert "\r" not in res.stderr                              # a log gets lines, not a redrawn bar
    text = pathlib.Path(data["report"]).read_text(encoding="utf-8")
    out["ehdav"] = (load_vehicle("paper-ehdav"), text, parse(text), data)
    for name in ("flat", "nohover"):
        vehicle = load_vehicle("paper-ehdav", VARIANTS[name])
        rep = build_report(vehicle, root / name)
        text = pathlib.Path(rep.path).read_text(encoding="utf-8")
        out[name] = (vehicle, text, parse(text), rep.to_dict())
    return out


@pytest.mark.parametrize("name", list(VARIANTS))
def test_self_contained(reports, name):
    _, text, page, data = reports[name]
    assert not re.search(r"https?://", text, re.IGNORECASE)
    assert not re.search(r"<link\b|@import|url\(|<iframe|<object|<embed", text, re.IGNORECASE)
    # every src= is a data: URI (images); the only hrefs are in-page anchors
    srcs = re.findall(r"\bsrc\s*=\s*[\"']?([^\"'\s>]*)", text, re.IGNORECASE)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs), srcs[:3]
    for tag, attr, value in page.urls:
        if attr == "src":
            assert tag == "img" and value.startswith("data:image/png;base64,")
        else:
            assert attr == "href" and value.startswith("#"), (tag, attr, value)
    csp = [m for m in page.meta if m.get("http-equiv", "").lower() == "content-security-policy"]
    assert csp and "default-src 'none'" in csp[0]["content"] and "img-src data:" in csp[0]["content"]
    # written atomically: no temporary sibling left behind
    folder = os.path.dirname(data["report"])
    assert os.listdir(folder) == ["report.html"]


@pytest.mark.parametrize("name", list(VARIANTS))
def test_every_section_heading(reports, name):
    _, _, page, data = reports[name]
    ids = [i for i, _ in page.h2]
    assert ids == [sid for sid, _ in SECTIONS]
    for (sid, title), (_, heading) in zip(SECTIONS, page.h2):
        assert heading.startswith(title)
    assert [s["id"] for s in data["sections"]] == [sid for sid, _ in SECTIONS]
    assert {s["id"]: s["status"] for s in data["sections"]} == page.section_status
    assert "internal error" not in " ".join(page.section_text.values())


@pytest.mark.parametrize("name", list(VARIANTS))
def test_figures_are_valid_pngs(reports, name):
    from PIL import Image

    _, _, page, data = reports[name]
    assert len(page.images) == data["figures"] == int(page.body["data-figures-expected"])
    for img in page.images:
        payload = img["src"].split(",", 1)[1]
        png = base64.b64decode(payload, validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        with Image.open(io.BytesIO(png)) as im:
            im.verify()
        with Image.open(io.BytesIO(png)) as im:
            im.load()
            assert im.size == (int(img["width"]), int(img["height"]))
            assert im.size[0] > 200 and im.size[1] > 200
            # not blank: a plot has many distinct colours
            assert len(im.convert("RGB").getcolors(maxcolors=1 << 20) or []) > 20
        assert img.get("alt")


def test_expected_figures(reports):
    # tilt sweep, 3 closed-loop time series, the position-step path, bracket-yaw
    assert reports["ehdav"][3]["figures"] == 6
    assert reports["flat"][3]["figures"] == 6
    assert reports["nohover"][3]["figures"] == 1            # only the tilt sweep: nothing hovers


def test_numbers_agree_with_the_modules(reports):
    from ionocraft.analysis.authority import acai
    from ionocraft.analysis.linear_controllability import controllability
    from ionocraft.analysis.sizing import format_si
    from ionocraft.analysis.tilt import tilt_sweep
    from ionocraft.model.linearization import jacobians
    from ionocraft.model.trim import hover_trim
    from ionocraft.report import DEFAULT_TILT_GRID

    for name in ("ehdav", "flat"):
        vehicle, _, page, _ = reports[name]
        txt = page.section_text
        trim = hover_trim(vehicle)
        assert format_si(trim.thrust[0], "N") in txt["analysis"]
        c = controllability(*jacobians(vehicle))
        assert f"Kalman rank {c.rank} of 12" in txt["analysis"]
        assert f"{acai(vehicle).describe()}" in txt["authority"]
        sweep = tilt_sweep(vehicle, np.linspace(*DEFAULT_TILT_GRID), horizon=None)
        assert f"best alpha (largest ACAI, SI) = {sweep.best_alpha:.5g} rad" in txt["tilt"]
        assert "rank drops iff alpha = 0" in txt["analysis"]
    e, f = reports["ehdav"][2].section_text, reports["flat"][2].section_text
    assert "12 of 12 (controllable)" in e["analysis"] and "uncontrollable states none" in e["analysis"]
    assert "10 of 12 (NOT controllable)" in f["analysis"] and "uncontrollable states yaw, yaw_dot" in f["analysis"]
    assert "alpha = 0 HOLDS at this vehicle's alpha = 0" in f["analysis"]
    assert "POSITIVELY CONTROLLABLE" in e["authority"] and "NOT positively controllable" in f["authority"]
    assert "rank 12 of 12: locally accessible" in e["accessibility"]
    assert "rank 10 of 12: NOT accessible: yaw, yaw_dot never reached" in f["accessibility"]
    # the flat vehicle's structural invariants, and the rigid_body model reaching yaw by a bracket
    assert "yaw_dot" in f["accessibility"] and "conserved" in f["accessibility"]
    assert "'rigid_body' model: rank 11 of 12, missing yaw_dot" in f["accessibility"]
    assert "yaw (first at depth 3)" in f["accessibility"]
    # the STLC verdict, and the observability table (the presets have no drag: the IMU sees the rates only)
    assert "small-time locally controllable" in e["accessibility"] and "yes: the linearization" in e["accessibility"]
    assert "no: not accessible" in f["accessibility"]
    assert "onboard IMU (gyro, accelerometer): rank 3 of 12" in e["observability"]
    assert "IMU + position + magnetometer" in e["observability"] and "12 of 12" in e["observability"]


def test_simulations(reports):
    e, f = reports["ehdav"][2].section_text, reports["flat"][2].section_text
    for scenario in ("hover-recovery", "position-step", "yaw-step"):
        assert re.search(rf"{scenario} paper completed", e["simulation"]), scenario
        assert re.search(rf"{scenario} paper completed", f["simulation"]), scenario
    assert "controllable subsystem" not in e["simulation"]
    # flat: uncontrollable linearization, LQR on the controllable subsystem, said so
    assert "NOT controllable (rank 10 of 12; uncontrollable: yaw, yaw_dot)" in f["simulation"]
    assert "designed on the controllable subsystem" in f["simulation"]
    # bracket-yaw: on the flat vehicle itself; for the tilted one on its alpha = 0 counterpart
    assert "is flat (no thruster makes yaw torque)" in f["simulation"]
    assert "bracket-yaw rigid_body completed" in f["simulation"]
    assert "simulated on the same vehicle with alpha = 0" in e["simulation"]
    assert "bracket-yaw (alpha = 0) rigid_body completed" in e["simulation"]
    turned = re.search(r"yaw turned (\S+) deg \(target 90 deg\)", f["simulation"])
    assert turned and 88 < float(turned.group(1)) < 92        # geometric phase of the planned loops


def test_cannot_hover_still_reports_the_reason(reports):
    vehicle, _, page, data = reports["nohover"]
    with pytest.raises(HoverInfeasibleError) as info:
        from ionocraft.model.trim import hover_trim

        hover_trim(vehicle)
    reason = " ".join(str(info.value).split())
    assert "cannot hover" in reason
    status = {s["id"]: s["status"] for s in data["sections"]}
    assert status == {"vehicle": "ok", "analysis": "partial", "sizing": "ok", "authority": "ok", "tilt": "ok",
                      "accessibility": "failed", "observability": "failed", "simulation": "partial"}
    txt = page.section_text
    for sid in ("analysis", "accessibility", "observability", "simulation"):
        assert reason in txt[sid], sid
    assert "cannot hover: " + reason.split("cannot hover: ", 1)[1] in txt["sizing"]   # the verdict, without the name
    assert "rank drops iff alpha = 0" in txt["analysis"]         # the symbolic part needs no hover
    assert "INFEASIBLE" in txt["authority"] and "No tilt of the grid gives a positive ACAI" in txt["tilt"]
    reasons = {s["id"]: s["reason"] for s in data["sections"]}
    assert reason in reasons["accessibility"] and "\n" not in reasons["accessibility"]


def test_escaping_and_skipped_tilt(tmp_path):
    spec = (ROOT / "examples" / "hexacopter.toml").read_text()
    spec = spec.replace('description = "flat hexacopter, 0.28 m arms, alternating spin"',
                        'description = "hex <script>alert(1)</script> & \\"quotes\\""')
    spec = spec.replace('description = "arm length"', 'description = "arm <b>length</b>"')
    path = tmp_path / "evil.toml"
    path.write_text(spec)
    vehicle = load_vehicle(str(path))
    rep = build_report(vehicle, tmp_path / "out", symbolic=False)
    text = pathlib.Path(rep.path).read_text(encoding="utf-8")
    assert "<script>alert" not in text and "<b>length" not in text
    # escaped (the quote as a numeric reference, as markupsafe writes it), and read back as the text itself
    assert "hex &lt;script&gt;alert(1)&lt;/script&gt; &amp; &#34;quotes&#34;" in text
    assert 'hex <script>alert(1)</script> & "quotes"' in parse(text).section_text["vehicle"]
    assert "arm &lt;b&gt;length&lt;/b&gt;" in text
    assert len(re.findall(r"<script>", text)) == 1                # only the figure-count script
    page = parse(text)
    assert page.section_status["tilt"] == "skipped"
    assert "no parameter named alpha" in page.section_text["tilt"]
    assert "has direct yaw torque and no tilt parameter alpha" in page.section_text["simulation"]
    assert [s.status for s in rep.sections if s.id != "tilt"] == ["ok"] * 7


def test_sections_degrade_independently(tmp_path, monkeypatch):
    import ionocraft.report.build as report
    import ionocraft.report.sections as sections

    def infeasible(ctx, sec):
        raise ParameterError("no such thing for this vehicle")

    def buggy(ctx, sec):
        raise RuntimeError("boom <b>")

    funcs = {sid: (lambda ctx, sec: sec.add("fine")) for sid, _ in SECTIONS}
    funcs["vehicle"] = sections._section_vehicle
    funcs["sizing"] = infeasible
    funcs["tilt"] = buggy
    monkeypatch.setattr(report, "SECTION_FUNCS", funcs)
    rep = build_report(load_vehicle("paper-ehdav"), tmp_path / "r")
    status = {s.id: (s.status, s.reason) for s in rep.sections}
    assert status["sizing"] == ("failed", "no such thing for this vehicle")
    assert status["tilt"] == ("error", "internal error: RuntimeError: boom <b>")
    assert status["authority"] == ("ok", None) and not rep.ok
    text = pathlib.Path(rep.path).read_text(encoding="utf-8")
    assert "boom &lt;b&gt;" in text and "no such thing for this vehicle" in text


def test_cli_exit_code_on_internal_error(tmp_path, monkeypatch, capsys):
    import ionocraft.report.build as report
    from ionocraft.cli import main

    def buggy(ctx, sec):
        raise KeyError("x")

    funcs = {sid: (lambda ctx, sec: None) for sid, _ in SECTIONS}
    funcs["authority"] = buggy
    monkeypatch.setattr(report, "SECTION_FUNCS", funcs)
    assert main(["report", "paper-ehdav", "--out", str(tmp_path / "r"), "--quiet"]) == 1
    out, err = capsys.readouterr()
    assert out.strip() == str(tmp_path / "r" / "report.html")
    assert "internal error in Control authority" in err


@pytest.mark.parametrize("make_out, message", [
    (lambda p: (p / "file.txt").write_text("x") and p / "file.txt" / "deeper", "is a file, so the folder"),
    (lambda p: (p / "file.txt").write_text("x") and p / "file.txt", "is a file, not a folder"),
])
def test_bad_output_folder_one_line(cli, tmp_path, make_out, message):
    out = make_out(tmp_path)
    res = cli("report", "paper-ehdav", "--out", out)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and message in res.stderr, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def test_missing_output_folders_are_created_and_the_page_says_what_made_it(tmp_path, monkeypatch):
    import ionocraft.report.build as report
    from ionocraft.cli import main

    monkeypatch.setattr(report, "SECTION_FUNCS", {sid: (lambda ctx, sec: None) for sid, _ in SECTIONS})
    out = tmp_path / "out" / "deeper"
    assert main(["report", "paper-ehdav", "--set", "alpha=0.2", "--out", str(out), "--no-progress"]) == 0
    page = (out / "report.html").read_text()
    meta = re.search(r'<meta name="ionocraft-provenance" content="([^"]*)">', page)
    prov = json.loads(html.unescape(meta.group(1)))
    assert prov["kind"] == "report" and prov["vehicle"]["overrides"] == {"alpha": 0.2}
    assert prov["command"].startswith("ionocraft report paper-ehdav --set alpha=0.2")
    # a vehicle that cannot hover still gets its page, and the command says no
    assert main(["report", "paper-ehdav", "--set", "max_thrust=1e-4", "--out", str(out), "--no-progress"]) == 1
    assert (out / "report.html").exists()


def test_bad_input_one_line(cli, tmp_path):
    res = cli("report", "paper-ehdav", "--set", "alpha=2", "--out", tmp_path / "r")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "out of range" in res.stderr
    assert not (tmp_path / "r").exists()
    with pytest.raises(ParameterError, match="plain name ending in .html"):
        build_report(load_vehicle("paper-ehdav"), tmp_path, filename="../x.html")


@pytest.mark.parametrize("name", list(VARIANTS))
def test_chromium_loads_every_figure(reports, name, chromium_dom):
    data = reports[name][3]
    dom = chromium_dom(data["report"])
    body = re.search(r"<body[^>]*>", dom)
    assert body, dom[:500]
    attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', body.group(0)))
    assert "data-figures-loaded" in attrs, f"the load script did not run: {body.group(0)}"
    expected = int(attrs["data-figures-expected"])
    assert expected == data["figures"] >= 1
    assert int(attrs["data-figures-total"]) == expected
    assert int(attrs["data-figures-loaded"]) == expected


def test_html_fragments_escape_text_and_keep_markup():
    """The template fragments against hand-written HTML: text escaped, Markup kept, matrix zeros dimmed."""
    from ionocraft.report import html as h

    hostile = 'a<b> & "c"'
    assert str(h.paragraph(hostile, cls="x")) == '<p class="x">a&lt;b&gt; &amp; &#34;c&#34;</p>'
    assert str(h.verdict(h.Markup("<i>ok</i>"), good=False)) == '<p class="verdict bad"><i>ok</i></p>'
    assert str(h.ul(["<1>", h.Markup("<b>2</b>")])) == "<ul><li>&lt;1&gt;</li><li><b>2</b></li></ul>"
    assert str(h.matrix([[0.0, 1.5]], ["r<"], ["a", "b"])) == (
        '<div class="scroll"><table class="matrix"><thead><tr><th></th><th>a</th><th>b</th></tr></thead>'
        '<tbody><tr><th>r&lt;</th><td class="z">0</td><td>1.5</td></tr></tbody></table></div>')
    assert str(h.kv([("k", "v")])) == ('<div class="scroll"><table class="kv"><tbody><tr><th>k</th><td>v</td></tr>'
                                       '</tbody></table></div>')


def test_figure_size_is_read_from_the_png():
    from PIL import Image

    from ionocraft.report import html as h

    buf = io.BytesIO()
    Image.new("RGB", (37, 11), "white").save(buf, format="PNG")
    fig = str(h.figure(buf.getvalue(), "alt <x>", "caption"))
    assert 'width="37" height="11"' in fig and 'alt="alt &lt;x&gt;"' in fig
    # the IHDR chunk, read by hand: width and height big-endian at bytes 16-24
    png = buf.getvalue()
    assert h.png_size(png) == (int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")) == (37, 11)
    with pytest.raises(ValueError):
        h.png_size(b"GIF89a not a png")
