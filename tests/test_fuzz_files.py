"""Input files a fuzzer mangles (issue 28 item 5): every kind answers or refuses in one line, never a traceback.

One line of a shipped file (a control-affine system file, an open-loop thrust CSV, a waypoint CSV, an I-V
CSV, a fault file, a vehicle file) is replaced by an odd text (NUL characters, denormals, huge numbers,
non-numbers, empty or random text), and the command that reads the file runs in this process (the suite's
``cli`` fixture: an exception that escapes ``main`` fails the test).  Hypothesis runs the same examples every
run (the suite's "repeatable" profile, tests/conftest.py).
"""

from __future__ import annotations

import pathlib
import tempfile

from hypothesis import example, given, settings
from hypothesis import strategies as st

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: file kind -> (the shipped file, the command reading FILE, kept short)
KINDS = {
    "system": ("examples/systems/unicycle.toml", ["lie", "--system", "FILE"]),
    "thrust": ("examples/thrust-roll-doublet.csv", ["simulate", "paper-ehdav", "--thrust-file", "FILE", "--duration",
                                                    "0.02", "--no-progress"]),
    "waypoints": ("examples/waypoints-square.csv", ["simulate", "paper-ehdav", "--scenario", "position-step",
                                                    "--waypoints", "FILE", "--duration", "0.02", "--no-progress"]),
    "iv": ("examples/iv_example.csv", ["fit-iv", "FILE", "--gap", "500e-6"]),
    "faults": ("examples/faults/arcing.toml", ["simulate", "paper-ehdav", "--scenario", "hover-recovery",
                                               "--duration", "0.3", "--fault-file", "FILE", "--no-progress"]),
    "vehicle": ("examples/hexacopter.toml", ["size", "FILE"]),
}
ODD = ["", " ", "\x00", "1\x00", "nan", "inf", "-inf", "5e-324", "1e-310", "1e300", "-1", "0", "abc", "[", "]]",
       "= 1", "x = ", "2**70", "1180591620717411303424", ",,,", "\"", "'''", "\t"]


def _mangled(kind, line, text):
    source = (ROOT / KINDS[kind][0]).read_text(encoding="utf-8").splitlines()
    i = line % len(source)
    if text.startswith("@"):                     # a token of the line replaced, not the whole line
        parts = source[i].replace("=", " = ").replace(",", " , ").split()
        if parts:
            parts[line % len(parts)] = text[1:]
        source[i] = " ".join(parts)
    else:
        source[i] = text
    return "\n".join(source) + "\n"


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(sorted(KINDS)), st.integers(0, 400),
       st.sampled_from(ODD).flatmap(lambda t: st.sampled_from([t, "@" + t])) | st.text(max_size=8))
@example("system", 5, "@\x00")
@example("thrust", 2, "@5e-324")
@example("waypoints", 1, "@nan")
@example("iv", 3, "@1e300")
@example("faults", 9, "@-1")
@example("vehicle", 12, "@1e-310")
def test_property_a_mangled_file_is_answered_or_refused_in_one_line(cli, kind, line, text):
    with tempfile.TemporaryDirectory() as tmp:
        suffix = pathlib.Path(KINDS[kind][0]).suffix
        path = pathlib.Path(tmp) / f"mangled{suffix}"
        path.write_text(_mangled(kind, line, text), encoding="utf-8")
        args = [str(path) if a == "FILE" else a for a in KINDS[kind][1]]
        r = cli(*args)
    assert r.returncode in (0, 1, 2), r.stderr
    if r.returncode == 2:
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("ionocraft "), r.stderr
