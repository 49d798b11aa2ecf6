"""Every command of README.md and docs/*.md runs as written, in a fresh folder, and gives the numbers quoted.

Commands are collected from fenced ``bash`` blocks (continuation lines
joined, trailing comments dropped), from ``$ command`` lines of plain
blocks (the output lines shown after them must appear in the real output),
and from inline code that is a complete command (``ionocraft ...`` with
arguments and no placeholder, ``python -c ...``).  Each runs through the
real entry point (``ionocraft.cli.main``, or the Python of ``python -c``)
with the working directory a new empty folder that holds only the
repository's ``examples/`` (as a fresh clone does): outputs such as
``out/report-ehdav`` must be created by the command itself.

:data:`EXPECT` gives, for every documented command, the exit status the
conventions of ``ionocraft --help`` prescribe and a check of what the docs
say it prints; a documented command without an entry, or an entry for a
command the docs no longer show, fails the suite.  The quick start (install
and test commands) is checked by ``tests/test_readme.py`` and ``.ci/run``;
the benchmarks are timed separately (``python benchmarks/...``).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pathlib
import re
import shlex

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: Documented commands that are not run here, with the reason.
NOT_RUN = {
    'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && ionocraft paper':
        "the install of the quick start: .ci/run runs it on a clean checkout (test_readme checks the block)",
    "python -m pytest -q": "the test command itself (.ci/run)",
    'python -m pytest -q -m "not slow"': "the test command itself, without the integration tests",
    "python -m build": "tests/test_package.py builds the wheel and sdist (without isolation, offline) and installs it",
    "ruff check src tests benchmarks examples docs": ".ci/run runs it before the suite",
    "python -m sphinx -W --keep-going -b html docs docs/_build/html":
        "tests/test_docs_site.py builds the site (into a temporary folder) and opens it in headless Chromium",
    "pip install 'ionocraft[dask]'": "an install (the test extra has the dask extra; test_sweep_cli checks the "
                                     "message without it)",
    "python benchmarks/bench_simulate.py": "a benchmark (minutes of timing), run by hand: see docs",
    "python benchmarks/bench_simulate.py --memory": "a benchmark (a minute of 100,000 vehicles), run by hand",
    "python benchmarks/bench_sweep.py": "a benchmark (minutes of timing), run by hand: see docs",
    "python benchmarks/bench_cluster.py": "a benchmark (minutes of timing, starts a local Dask cluster), run by hand: "
                                         "see docs/scale.md",
    "python benchmarks/bench_cli.py": "a benchmark (minutes of timing), run by hand: see docs",
    "python benchmarks/bench_stlc.py": "a benchmark (timing), run by hand: see docs",
    "python benchmarks/bench_mpc.py": "a benchmark (timing), run by hand: see docs",
    "python benchmarks/bench_identify.py": "a benchmark (timing), run by hand: see docs/identify.md",
    "ionocraft design berkeley-2018 --vary alpha=0:60*deg --vary max_voltage=1800:2100 --maximize acai --minimize "
    "hover_power --constraint \"controllability_rank>=12\" --points 8 --plot pareto.png":
        "about 30 s of optimizations; tests/test_design.py checks a Pareto front against a dense grid",
    'ionocraft design paper-ehdav --set max_thrust=0.34e-3 --vary alpha=0:1.2 --maximize acai --constraint '
    '"one_failure_margin>=0"':
        "about 20 s of optimization; tests/test_survival.py checks the margin's sign change at the tilt it finds",
    "ionocraft design examples/hexacopter.toml --vary max_thrust=2.5:8 --minimize thrust_to_weight --constraint "
    "survives_one_failure":
        "about 18 s of optimization; tests/test_survival.py checks that the hexacopter survives from m g / 4 on",
    'ionocraft design paper-ehdav --vary alpha=0:1.2 --maximize acai --constraint "survival_half_max_error<=0.05"':
        "about 15 s of simulated generations; tests/test_survival.py checks the 0.05 m at the tilt it finds",
    "ionocraft survival berkeley-2018 --fault thruster=all,kind=arcing,rate=5,duration=0.02 --rates 1,2,5,10,20 "
    "--controller lqr,lqr-allocation,geometric,cascaded --controllable-subsystem --n 200 --duration 2":
        "the survival table: minutes of Monte Carlo (20 runs of 200 vehicles, two controllers stepped in NumPy); "
        "its cell at 5 per second under lqr is the next command, run here",
    "python examples/compare_controllers.py --n 1000 --mpc-n 50 --plot controllers.png":
        "a Monte Carlo of about 5 minutes; tests/test_mpc.py runs the script on a few vehicles",
}

_PLACEHOLDER = re.compile(r"\.\.\.|\[|\b[A-Z][A-Z0-9_]{2,}\b")


def _strip_comment(command):
    """The command without a trailing ``# comment`` (a ``#`` outside quotes, after a space)."""
    quote = None
    for i, ch in enumerate(command):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or command[i - 1].isspace()):
            return command[:i].rstrip()
    return command.rstrip()


def documented_commands():
    """(file, line, command, shown output lines or None) for every documented command, in order."""
    found = []
    for path in DOCS:
        text = path.read_text()
        for m in re.finditer(r"```([a-z]*)\n(.*?)```", text, re.S):
            lang, body = m.group(1), m.group(2)
            first = text[:m.start()].count("\n") + 2
            lines = body.splitlines()
            if lang in ("bash", "sh"):
                cmd, start = "", None
                for k, raw in enumerate(lines):
                    start = first + k if start is None else start
                    if raw.rstrip().endswith("\\"):
                        cmd += raw.rstrip()[:-1].rstrip() + " "
                        continue
                    cmd = _strip_comment(cmd + raw.strip())
                    if cmd:
                        found.append((path.name, start, " ".join(cmd.split()), None))
                    cmd, start = "", None
            elif lang == "":
                for k, raw in enumerate(lines):
                    if raw.startswith("$ "):
                        shown = []
                        for later in lines[k + 1:]:
                            if later.startswith("$ "):
                                break
                            shown.append(later)
                        found.append((path.name, first + k, raw[2:].strip(), shown))
        prose = re.sub(r"```.*?```", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
        for m in re.finditer(r"`((?:ionocraft [a-z-]+|python -c)(?: [^`]+)?)`", prose):
            cmd = " ".join(m.group(1).split())
            in_table = prose[:m.start()].endswith("| ") and prose[m.end():].startswith(" |")   # a cell of its own
            if cmd.startswith("ionocraft") and (_PLACEHOLDER.search(cmd) or (len(cmd.split()) < 3 and not in_table)):
                continue        # a usage line or a mention of a command in prose, not a command to type
            found.append((path.name, prose[:m.start()].count("\n") + 1, cmd, None))
        for m in re.finditer(r"`(python benchmarks/[^`]+)`", prose):
            found.append((path.name, prose[:m.start()].count("\n") + 1, m.group(1).strip(), None))
    return found


class Run:
    """What a command did: exit status, stdout, stderr, and the folder it ran in."""

    def __init__(self, code, out, err, folder):
        self.code, self.out, self.err, self.folder = code, out, err, folder

    def json(self):
        return json.loads(self.out)

    def file(self, name):
        return self.folder / name


def _run(command, folder):
    """Run a documented command in `folder` through the real entry points, in this process."""
    words = shlex.split(command)
    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            if words[0] == "ionocraft":
                from ionocraft.cli import main

                try:
                    code = main(words[1:])
                except SystemExit as exc:        # argparse errors
                    code = exc.code
            elif words[:2] == ["python", "-c"]:
                code = 0
                exec(compile(words[2], "<docs python -c>", "exec"), {"__name__": "__main__"})
            else:
                raise AssertionError(f"do not know how to run {command!r}")
    finally:
        os.chdir(old)
    return Run(code, out.getvalue(), err.getvalue(), folder)


def _fresh(tmp_path):
    folder = tmp_path / "clone"
    folder.mkdir()
    (folder / "examples").symlink_to(ROOT / "examples")
    return folder


def _rank(n):
    return lambda r: r.json()["controllability_rank"] == n


def _png(run, name):
    return run.file(name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _sweep(run, name, n_designs, columns):
    from ionocraft.sweep import read_results
    from ionocraft.sweep.storage import read_provenance

    data = read_results(run.file(name))
    prov = read_provenance(run.file(name))
    return (len(data["design_id"]) == n_designs and set(columns) <= set(data)
            and prov["kind"] == "sweep" and np.any(data["status"] == "ok"))


def _lie_json(rank, by_depth, missing):
    def check(run):
        d = run.json()
        return (d["accessibility_rank"] == rank and d["missing_states"] == missing
                and (by_depth is None or d["rank_by_depth"] == by_depth))
    return check


def _report(run, folder, statuses=None):
    page = run.file(folder) / "report.html"
    text = page.read_text()
    ok = 'name="ionocraft-provenance"' in text and "data-figures-expected" in text
    if statuses is not None:
        found = dict(re.findall(r'data-section="([a-z]+)" data-status="([a-z]+)"', text))
        ok = ok and all(found.get(k) == v for k, v in statuses.items())
    return ok


def _acai_separates(path):
    """docs/control.md: ACAI <= 0 never settles; relative ACAI >= 7.2 % always does, < 5.3 % never (16 designs)."""
    from ionocraft.sweep import read_results

    d = read_results(path)
    settled = np.isfinite(d["settling_time"])
    positive = d["acai"] > 0
    rel = d["acai_relative"]
    return (len(settled) == 399 and not np.any(settled & ~positive) and int(np.sum(~positive)) == 45
            and int(np.sum(positive & ~settled)) == 16 and np.all(rel[positive & ~settled] < 0.053)
            and np.min(rel[positive & settled]) > 0.0715)


_MASS_COLUMN = "mass_kg"


def _monte_carlo(run):
    """The README's Monte Carlo: 1000 vehicles, each one's sampled plant and metrics in the NPZ."""
    with np.load(run.file("mc.npz"), allow_pickle=False) as npz:
        names = set(npz.files)
        mass = npz["plant_mass"]
        prov = json.loads(str(npz["provenance"]))
        records = npz["states"].shape
    import csv

    with open(run.file("mc.csv"), newline="") as fh:
        table = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    summary = run.out
    return (mass.shape == (1000,) and 0.7 < mass.std() / mass.mean() / 0.05 < 1.3 and records == (1000, 501, 12)
            and len(table) == 1000 and np.allclose([float(row[_MASS_COLUMN]) for row in table], mass)
            and {"states", "thrust_applied", "plant_thrust_gain", "plant_inertia"} <= names
            and prov["settings"]["n_vehicles"] == 1000 and "Monte Carlo: 1000 of 1000 completed" in summary)


_ALL_OK = {s: "ok" for s in ("vehicle", "analysis", "sizing", "authority", "tilt", "accessibility", "observability",
                              "simulation")}

#: Documented command -> (exit status, check of what the docs say about its output).
EXPECT = {
    # README: the table of questions and the analysis block
    "ionocraft paper": (0, lambda r: all(t in r.out for t in (
        "rank drops iff C = 0", "rank drops iff alpha = 0", "g*m/(4*cos(alpha))", "g*m/4",
        "symbolic A_quadcopter - A_EHDAV == 0: True", "yaw, yaw_dot"))),
    "ionocraft analyze paper-ehdav": (0, lambda r: "Kalman rank 12 of 12 (controllable)" in r.out
                                      and "rank drops iff alpha = 0" in r.out),
    "ionocraft analyze paper-ehdav --set alpha=0 --json": (0, lambda r: _rank(10)(r)
                                                            and r.json()["uncontrollable_states"] == ["yaw", "yaw_dot"]
                                                            and np.allclose(r.json()["hover_thrust"], 1.643175e-4,
                                                                            rtol=1e-6)),
    "ionocraft analyze paper-quadcopter --set C=0": (0, lambda r: "Kalman rank 10 of 12" in r.out
                                                     and "uncontrollable states: yaw, yaw_dot" in r.out
                                                     and "rank drops iff C = 0" in r.out),
    "ionocraft analyze examples/hexacopter.toml --model rigid_body": (0, lambda r: "Kalman rank 12 of 12" in r.out),
    "ionocraft analyze paper-ehdav --set alpha=0 --check": (1, lambda r: "Kalman rank 10 of 12" in r.out),
    "ionocraft size berkeley-2018": (0, lambda r: "thrust-to-weight (sum of max thrust / weight): 4.564" in r.out
                                     and "hover power 771.3 mW" in r.out),
    "ionocraft authority examples/hexacopter-du2015.toml --failures 1":
        (0, lambda r: "0 of 6 failure cases stay positively controllable" in r.out),
    # docs/faults.md: faults in flight
    "ionocraft simulate paper-ehdav --scenario hover-recovery --duration 1 --fault thruster=2,kind=off,at=0.5":
        (0, lambda r: "stop reason: diverged: pitch or roll beyond 90 deg at t = 0.591 s" in r.out),
    "ionocraft simulate paper-ehdav --scenario hover-recovery --duration 1 --n 50 --fault-file "
    "examples/faults/arcing.toml --json":
        (0, lambda r: r.json()["provenance"]["settings"]["faults"][0]["kind"] == "arcing"
                      and r.json()["provenance"]["settings"]["fault_events"]["dropouts_per_vehicle"]["1"] > 0),
    # docs/faults.md: detection and reconfiguration, flying the relaxed hover
    "ionocraft simulate examples/octocopter.toml --scenario lose-thruster --model rigid_body --fault "
    "thruster=1,kind=off,at=0.2":
        (0, lambda r: "target reached: NO" in r.out and "final 8.42 deg" in r.out),
    "ionocraft simulate examples/octocopter.toml --scenario lose-thruster --model rigid_body --detect-delay 0.05 "
    "--json":
        (0, lambda r: r.json()["final_position_error"] < 3e-6
                      and r.json()["provenance"]["settings"]["detection"]["switches"][0]["detected_s"] == 0.25),
    "ionocraft simulate paper-ehdav --scenario lose-thruster --model rigid_body":
        (2, lambda r: "cannot hold a level hover" in r.err and "--controller relaxed-hover" in r.err),
    "ionocraft simulate paper-ehdav --scenario lose-thruster --model quaternion --controller relaxed-hover "
    "--duration 0.6 --spin-plot ehdav-spin.png":
        (0, lambda r: "stop reason: completed" in r.out and _png(r, "ehdav-spin.png")),
    "ionocraft simulate paper-quadcopter --set max_thrust=0.2 --damping yaw=1e-4 --scenario lose-thruster "
    "--model quaternion --controller relaxed-hover --spin-plot quad-spin.png --path-plot quad-path.png":
        (0, lambda r: "target reached: yes; settling time: 1.188 s" in r.out and _png(r, "quad-spin.png")
                      and _png(r, "quad-path.png")),
    # docs/faults.md: surviving a lost thruster
    "ionocraft sweep paper-ehdav --grid alpha=0:1.2:7 --metrics one_failure --out survive.csv":
        (0, lambda r: _one_failure_table(r.file("survive.csv"))),
    "ionocraft survival berkeley-2018 --fault thruster=all,kind=arcing,rate=5,duration=0.02 --controllable-subsystem "
    "--n 200 --json":
        (0, lambda r: r.json()["survival_rate"] == 0.995 and r.json()["results"][0]["stopped"] == 1
         and len(r.json()["results"][0]["faults"]) == 4 and r.json()["provenance"]["kind"] == "survival"),
    # docs/faults.md: relaxed hover
    "ionocraft relaxed-hover paper-ehdav --failed 1":
        (0, lambda r: "spin -200.7 rad/s (-31.9 rev/s): axis (body) [-0.1511, -0.1511, +0.9769], thrusts [0, 0, "
                      "0.0003361, 0.0003361] N" in r.out and "spin +200.7 rad/s" in r.out),
    "ionocraft relaxed-hover paper-quadcopter --failed 1":
        (1, lambda r: "no component along the spin axis" in r.out),
    "ionocraft relaxed-hover paper-quadcopter --failed 1 --damping yaw=1e-4":
        (1, lambda r: "asks thruster 2 for 0.1472 N, above its limit 0.1437 N (spin -9.981 rad/s)" in r.out),
    "ionocraft relaxed-hover paper-quadcopter --failed 1 --damping yaw=1e-4 --set max_thrust=0.2":
        (0, lambda r: "spin -9.981 rad/s" in r.out and "thrusts [0, 0.1472, 0, 0.1472] N" in r.out
                      and "reduced attitude controllable" in r.out),
    "ionocraft relaxed-hover paper-ehdav":
        (0, lambda r: "level hover, one of a 1-parameter family" in r.out and "0.000172, 0.000172" in r.out),
    "ionocraft tilt paper-ehdav --plot tilt.png --json":
        (0, lambda r: abs(r.json()["best_alpha"] - 0.8536) < 5e-4 and r.file("tilt.png").exists()),
    "ionocraft lie paper-ehdav --set alpha=0 --model rigid_body":
        (1, lambda r: "rank 11 of 12 (NOT accessible)" in r.out and "[[f, g1], [f, g2]]" in r.out),
    "ionocraft sweep paper-ehdav --grid alpha=-0.5:0.5:41 --grid max_thrust=0.1e-3:0.6e-3:26 --out tilt.parquet "
    "--plot tilt-map.png": (0, lambda r: _sweep(r, "tilt.parquet", 41 * 26, ["hover_feasible", "controllability_rank",
                                                                        "hover_power_factor"])
                        and r.file("tilt-map.png").exists()),
    "ionocraft report paper-ehdav --out report/": (0, lambda r: _report(r, "report", _ALL_OK)),
    "ionocraft presets": (0, lambda r: all(n in r.out for n in ("paper-ehdav", "paper-quadcopter", "berkeley-2018",
                                                                "uw-2020"))),
    "ionocraft analyze paper-ehdav --set mass=70e-6":
        (0, lambda r: "warning: --set mass: the inertia of paper-ehdav (J1, J2, J3) does not follow mass" in r.err
         and "--set J1=5.851e-10 --set J2=5.851e-10 --set J3=1.149e-09)" in r.err
         and "Kalman rank 12 of 12 (controllable)" in r.out),
    "ionocraft presets paper-ehdav --set alpha=0.4 --set mass=70e-6 --export my-ehdav.toml":
        (0, lambda r: "alpha = 0.4 (was 0.3), mass = 7e-05 (was 6.7e-05)" in r.out
         and 'source = "set by --set alpha=0.4 (was 0.3;' in r.file("my-ehdav.toml").read_text()),
    "ionocraft presets paper-quadcopter --px4 quad.params":
        (0, lambda r: "\tCA_ROTOR_COUNT\t4\t6" in r.file("quad.params").read_text()
         and "\tCA_ROTOR0_AZ\t-1\t9" in r.file("quad.params").read_text()
         and "spin: every rotor turns opposite to PX4's stock Quad X" in r.file("quad.params").read_text()),
    "ionocraft presets paper-quadcopter --px4 quad-px4.params --px4-order px4":
        (0, lambda r: "in PX4's Quad X order" in r.out and "our thruster 2 -> PX4 motor 3" in r.err
         and "\tCA_ROTOR1_PX\t-0.0325269\t9" in r.file("quad-px4.params").read_text()
         and "\tCA_ROTOR2_PY\t-0.0325269\t9" in r.file("quad-px4.params").read_text()),
    # README: simulation
    "ionocraft simulate paper-ehdav --scenario yaw-step --set alpha=0.3 --json":
        (0, lambda r: r.json()["stop_reason"] == "completed" and r.json()["target_reached"]
         and abs(r.json()["final_state"]["yaw"] - np.pi / 2) < 1e-6 and abs(r.json()["settling_time"] - 0.059) < 2e-3),
    "ionocraft simulate paper-ehdav --scenario yaw-step --set alpha=0 --controllable-subsystem --json":
        (0, lambda r: r.json()["target_reached"] is False and abs(r.json()["final_state"]["yaw"]) < 1e-9
         and "yaw target not reached" in r.err),
    "ionocraft simulate paper-quadcopter --scenario position-step --plot step.png --path-plot path.png":
        (0, lambda r: _png(r, "step.png") and _png(r, "path.png") and "target reached: yes" in r.out),
    "ionocraft simulate paper-ehdav --scenario hover-recovery --n 1000 --thrust-gain-std 0.05 --mass-std 0.05 "
    "--inertia-std 0.1 --sensor-noise all=1e-4 --damping x=1e-5 --record-every 10 --npz mc.npz --summary-csv mc.csv":
        (0, lambda r: _monte_carlo(r)),
    "ionocraft simulate berkeley-2018 --set alpha=0.3 --scenario yaw-step --actuation voltage":
        (0, lambda r: "stop reason: completed" in r.out and "target reached: yes" in r.out),
    "ionocraft simulate paper-ehdav --set alpha=0 --scenario bracket-yaw --model rigid_body":
        (0, lambda r: "target reached: yes" in r.out and "yaw +1.571" in r.out),
    "ionocraft simulate paper-ehdav --scenario yaw-step --plot yaw.png --animate yaw.gif":
        (0, lambda r: _png(r, "yaw.png") and r.file("yaw.gif").read_bytes()[:6] == b"GIF89a"),
    # docs/nonlinear.md
    "ionocraft simulate paper-ehdav --set alpha=0 --scenario bracket-yaw --model rigid_body --json":
        (0, lambda r: abs(r.json()["final_state"]["yaw"] - np.pi / 2) < 1e-6
         and max(abs(r.json()["final_state"][k]) for k in ("pitch", "roll")) < 1e-7
         and abs(r.json()["settling_time"] - 0.3956) < 1e-3),
    "python -c \"from ionocraft.simulation.maneuvers import write_example_figures as w; w('out')\"":
        (0, lambda r: all(r.file("out/" + f).exists() for f in (
            "paper-ehdav_bracket_yaw_sweep.png", "paper-ehdav_bracket_yaw_vs_lqr.png", "paper-ehdav_bracket_yaw.json"))),
    # docs/report.md
    "ionocraft report paper-ehdav --out out/report-ehdav": (0, lambda r: _report(r, "out/report-ehdav", _ALL_OK)),
    "ionocraft report paper-ehdav --set alpha=0 --out out/flat":
        (0, lambda r: _report(r, "out/flat") and "controllable subsystem" in (r.file("out/flat") / "report.html")
         .read_text()),
    "ionocraft report paper-ehdav --set max_thrust=1e-4 --out out/weak":
        (1, lambda r: _report(r, "out/weak", {"vehicle": "ok", "sizing": "ok"}) and "cannot hover" in r.err),
    "ionocraft report berkeley-2018 --model rigid_body --out out/berk --json":
        (0, lambda r: r.json()["model"] == "rigid_body" and _report(r, "out/berk")),
    "ionocraft report examples/hexacopter.toml --out out/hex --no-symbolic --no-progress":
        (0, lambda r: _report(r, "out/hex") and r.err == ""),
    # docs/authority.md
    "ionocraft authority paper-ehdav": (0, lambda r: "ACAI = 1.72902e-06" in r.out
                                        and "POSITIVELY CONTROLLABLE" in r.out),
    "ionocraft authority paper-ehdav --set alpha=0 --json":
        (1, lambda r: r.json()["acai"] == 0 and r.json()["positively_controllable"] is False),
    "ionocraft authority examples/hexacopter-du2015.toml --set s2=1 --set s3=-1 --failures 2":
        (0, lambda r: "positively controllable" in r.out),
    "ionocraft authority paper-quadcopter --efficiency 2=0.5": (1, lambda r: "hover INFEASIBLE" in r.out),
    "ionocraft tilt paper-ehdav --plot tilt.png": (0, lambda r: "best alpha (max ACAI, SI) = 0.85361 rad" in r.out
                                                   and r.file("tilt.png").exists()),
    "ionocraft tilt paper-ehdav --set max_thrust=0.3e-3 --range 0:80*deg:161 --json":
        (0, lambda r: abs(r.json()["best_alpha"] - 0.4593) < 5e-4 and abs(r.json()["best_acai"] - 1.47e-6) < 1e-8),
    # docs/nonlinear.md
    "ionocraft lie paper-ehdav --set alpha=0": (1, lambda r: "rank 10 of 12 (NOT accessible)" in r.out),
    "ionocraft lie paper-ehdav --set alpha=0 --set J1=8e-10 --model rigid_body":
        (0, lambda r: "rank 12 of 12" in r.out),
    "ionocraft lie paper-ehdav --depth 3": (0, lambda r: "rank 12 of 12" in r.out),
    "ionocraft lie paper-ehdav --model rigid_body --depth 5 --json": (0, _lie_json(12, None, [])),
    "ionocraft lie paper-ehdav --set alpha=0 --model rigid_body --state roll=10*deg --state yaw_dot=1":
        (1, lambda r: "at state roll=0.1745, yaw_dot=1" in r.out),
    "ionocraft lie paper-ehdav --set alpha=0 --json":
        (1, lambda r: _lie_json(10, {"0": 3, "1": 6, "2": 8, "3": 10, "4": 10}, ["yaw", "yaw_dot"])(r)
         and r.json()["n_brackets"] == 829 and r.json()["n_pruned"] == 760
         and abs(r.json()["rank_margin"]["smallest_accepted"] - 0.0016716) < 1e-6),
    "ionocraft lie paper-ehdav --depth 3 --json": (0, _lie_json(12, {"0": 4, "1": 8, "2": 10, "3": 12}, [])),
    "ionocraft lie --system examples/systems/square-drift.toml --stlc":
        (1, lambda r: "rank 2 of 2 (accessible)" in r.out and "small-time locally controllable: no" in r.out),
    "ionocraft lie --system examples/systems/cube-drift.toml --stlc --json":
        (0, lambda r: r.json()["stlc"] == "yes" and r.json()["stlc_condition"] == "sussmann"
         and r.json()["accessibility_rank"] == 2),
    "ionocraft lie --system examples/systems/kinematic-car.toml --stlc --set l=0.5 --state heading=0.3":
        (0, lambda r: "rank 4 of 4" in r.out and "controllable: yes (driftless" in r.out),
    "ionocraft lie paper-ehdav --stlc": (0, lambda r: "controllable: yes (the linearization is controllable" in r.out),
    "ionocraft lie paper-ehdav --set alpha=0 --stlc":
        (1, lambda r: "controllable: no (not accessible: yaw" in r.out),
    "ionocraft lie paper-ehdav --set alpha=0 --model rigid_body --stlc":
        (1, lambda r: "controllable: no (not accessible: body_rate_z" in r.out),
    "ionocraft lie paper-ehdav --set alpha=0 --set J1=8e-10 --model rigid_body --stlc":
        (0, lambda r: "controllable: yes (Sussmann's condition (theta = 1)" in r.out),
    # docs/observability.md
    "ionocraft observe paper-ehdav --sensors gyro,accelerometer":
        (1, lambda r: "rank 3 of 12 (NOT observable)" in r.out),
    "ionocraft observe examples/paper-ehdav-drag.toml --sensors gyro,accelerometer --nonlinear":
        (1, lambda r: "rank 8 of 12" in r.out and "unobservable states: x, y, z, yaw" in r.out),
    "ionocraft observe paper-ehdav --sensors gyro,accelerometer,position,magnetometer --json":
        (0, lambda r: r.json()["observability_rank"] == 12 and r.json()["unobservable_states"] == []),
    "ionocraft observe paper-ehdav --sensors gyro,accelerometer,position,magnetometer":
        (0, lambda r: "rank 12 of 12 (observable)" in r.out),
    # docs/sweeps.md
    'ionocraft sweep paper-ehdav --grid alpha=0.05:0.6:12 --sample "mass=normal(67e-6, 3e-6)" '
    '--sample "J3=uniform(0.9e-9, 1.1e-9)" --samples 200 --metrics acai,hover_power_factor --out mc.csv '
    '--plot mc.png': (0, lambda r: r.file("mc.png").exists() and _sweep(r, "mc.csv", 2400, ["acai"])
                      and "0 failed" in r.out),     # every draw a physical inertia (J_z <= J_x + J_y)
    "ionocraft sweep berkeley-2018 --grid alpha=0:0.4:9 --metrics hover_power,controllability_rank --out p.csv":
        (0, lambda r: _sweep(r, "p.csv", 9, ["hover_power", "hover_current", "controllability_rank"])),
    "ionocraft sweep paper-ehdav --grid alpha=-0.5:0.5:41 --grid max_thrust=0.1e-3:0.6e-3:26 --out tilt.parquet "
    "--resume": (0, lambda r: _sweep(r, "tilt.parquet", 41 * 26, ["hover_feasible"])),
    "ionocraft sweep paper-ehdav --list-metrics": (0, lambda r: "closed_loop" in r.out and "acai" in r.out),
    "ionocraft simulate paper-ehdav --thrust-file examples/thrust-roll-doublet.csv --model rigid_body":
        (0, lambda r: "scenario open-loop-thrust (rigid_body model" in r.out and "stop reason: completed" in r.out),
    "ionocraft simulate paper-ehdav --scenario yaw-step --set max_thrust=0.25e-3 --controller mpc":
        (0, lambda r: "(mpc, paper model" in r.out and "target reached: yes" in r.out),
    "ionocraft design paper-ehdav --vary alpha=0:1.2 --maximize acai --constraint \"controllability_rank>=12\"":
        (0, lambda r: "alpha = 0.85360566" in r.out and r.out.strip().splitlines()[-1] == "--set alpha=0.8536056599"),
    "ionocraft design paper-ehdav --vary alpha=0:1.2 --maximize acai --constraint \"controllability_rank>=12\" "
    "--plot best-tilt.png":
        (0, lambda r: _png(r, "best-tilt.png") and "--set alpha=0.8536056599" in r.out),
    "ionocraft design paper-ehdav --vary alpha=0:1.2 --maximize acai --constraint \"controllability_rank>=12\" "
    "--out evaluations.jsonl":
        (0, lambda r: "--set alpha=0.8536056599" in r.out and "(sweep engine: 750 designs computed, 0 evaluations answered from evaluations.jsonl" in r.out
         and len(r.file("evaluations.jsonl").read_text().splitlines()) == 751),
    # (in a fresh folder: a resume without a file computes everything; tests/test_design_engine.py replays one)
    "ionocraft design paper-ehdav --vary alpha=0:1.2 --maximize acai --constraint \"controllability_rank>=12\" "
    "--out evaluations.jsonl --resume":
        (0, lambda r: "--set alpha=0.8536056599" in r.out and "(sweep engine: 750 designs computed" in r.out),
    "ionocraft design berkeley-2018 --set max_voltage=1814.918 --vary alpha=0:80*deg --maximize acai --constraint "
    "\"controllability_rank>=12\"":
        (0, lambda r: "alpha = 0.4073822" in r.out and "controllability_rank>=12: 12 (holds)" in r.out),
    "ionocraft sweep paper-ehdav --sample \"mass=truncnormal(67e-6, 5e-6, 50e-6, 90e-6)\" --sample "
    "\"alpha=uniform(0.1, 0.7)\" --samples 256 --sampling sobol --metrics acai,hover_feasible --out doe.csv":
        (0, lambda r: _sweep(r, "doe.csv", 256, ["acai", "hover_feasible"])),
    "ionocraft design paper-ehdav --sensitivity acai --uncertain \"mass=truncnormal(67e-6, 5e-6, 50e-6, 90e-6)\" "
    "--uncertain \"arm=uniform(0.008, 0.012)\" --uncertain \"alpha=uniform(0.1, 0.7)\" --uncertain "
    "\"max_thrust=uniform(0.3e-3, 0.6e-3)\" --plot sobol.png":
        (0, lambda r: _png(r, "sobol.png") and "alpha            0.698 [ 0.623,  0.781]   0.762" in r.out
         and "6144 designs" in r.out),
    "ionocraft design paper-ehdav --set max_thrust=0.18e-3 --spread \"mass*=truncnormal(1, 0.1, 0.5, 1.5)\" --spread "
    "\"alpha+=normal(0, 0.05)\" --spread \"max_thrust*=normal(1, 0.05)\"":
        (0, lambda r: "hovers within the limits: 65.43 %" in r.out
         and "positively controllable (hover, rank 12, ACAI > 0): 65.43 %" in r.out),
    "ionocraft design paper-ehdav --vary alpha=0:1.2 --maximize acai --spread \"alpha+=normal(0, 0.05)\" --spread "
    "\"mass*=normal(1, 0.05)\" --spread \"max_thrust*=normal(1, 0.05)\" --quantile 0.05":
        (0, lambda r: "alpha = 0.7634613" in r.out and "5 % quantile over 256 perturbed vehicles" in r.out),
    "ionocraft design examples/berkeley-battery.toml --vary battery_mass=1e-6:250e-6 --maximize hover_endurance "
    "--constraint \"thrust_to_weight>=1.5\"":
        (0, lambda r: "battery_mass = 0.0001068736" in r.out and "hover_endurance = 23.330758" in r.out),
    "ionocraft analyze paper-ehdav --mat hover.mat":
        (0, lambda r: "wrote hover.mat" in r.out and r.file("hover.mat").stat().st_size > 0),
    "ionocraft simulate paper-ehdav --scenario roll-recovery --model rigid_body --controller cascaded":
        (0, lambda r: "(cascaded, rigid_body model" in r.out and "target reached: yes; settling time: 0.418 s" in r.out),
    "ionocraft simulate paper-ehdav --scenario flip --model quaternion --controller geometric":
        (0, lambda r: "(geometric, quaternion model" in r.out and "max tilt (body z from up) 177.3 deg" in r.out
         and "target reached: yes; settling time: 0.45 s" in r.out),
    "ionocraft analyze paper-ehdav --controller lqr":
        (0, lambda r: "closed loop at hover (lqr): stable" in r.out and "95.0 deg" in r.out),
    # docs/control.md
    "ionocraft simulate paper-ehdav --scenario flip --model quaternion --controller geometric --plot flip.png "
    "--json":
        (0, lambda r: r.json()["stop_reason"] == "completed" and _png(r, "flip.png")
         and abs(np.degrees(r.json()["max_tilt"]) - 177.32) < 0.01 and r.json()["settling_time"] == 0.45
         and abs(r.json()["provenance"]["settings"]["maneuver"]["duration_s"] - 0.1112) < 1e-4),
    "ionocraft simulate examples/paper-ehdav-drag.toml --scenario position-step --reference x=0 --reference z=0 "
    "--gust 0.5,0,0 --gust-start 0.5 --gust-duration 0.5 --duration 3 --plot gust.png --json":
        (0, lambda r: r.json()["target_reached"] and _png(r, "gust.png")
         and abs(r.json()["max_abs_attitude"] - 0.015158) < 1e-5
         and r.json()["provenance"]["settings"]["gust"][0]["velocity_m_per_s"] == [0.5, 0.0, 0.0]),
    "ionocraft simulate berkeley-2018 --scenario hover-recovery --controllable-subsystem --actuation voltage "
    "--voltage-slew-rate 2e4 --json":
        (0, lambda r: r.json()["stop_reason"] == "completed" and abs(r.json()["max_abs_attitude"] - 0.19446) < 1e-4
         and r.json()["provenance"]["settings"]["actuator"][0]["voltage_slew_rate_V_per_s"] == 2e4),
    "ionocraft simulate paper-ehdav --scenario position-step --reference x=0 --reference z=0 --model quaternion "
    "--duration 1 --thrust-file examples/excitation-roll-doublet.csv --json":
        (0, lambda r: r.json()["stop_reason"] == "completed" and abs(r.json()["max_abs_attitude"] - 1.1463e-3) < 1e-6
         and r.json()["provenance"]["settings"]["excitation"]["rows"] == 7),
    "ionocraft simulate paper-ehdav --scenario position-step --reference x=0 --reference z=0 --model quaternion "
    "--controller cascaded --duration 1 --thrust-file examples/excitation-roll-doublet.csv --json":
        (0, lambda r: r.json()["stop_reason"] == "completed" and abs(r.json()["max_abs_attitude"] - 2.1626e-3) < 1e-6
         and r.json()["provenance"]["settings"]["cascaded"]["k_rate_per_s"][0] > 0),
    "ionocraft simulate paper-ehdav --scenario roll-recovery --model quaternion --controller cascaded --json":
        (0, lambda r: r.json()["target_reached"] and abs(r.json()["settling_time"] - 0.418) < 1e-9
         and r.json()["provenance"]["settings"]["cascaded"]["k_rate_per_s"][0] > 0),
    "ionocraft simulate paper-ehdav --scenario flip --model quaternion --controller cascaded --plot flip-cascaded.png "
    "--json":
        (0, lambda r: r.json()["target_reached"] and _png(r, "flip-cascaded.png")
         and abs(np.degrees(r.json()["max_tilt"]) - 177.3) < 0.05 and abs(r.json()["settling_time"] - 0.407) < 1e-9),
    "ionocraft simulate paper-ehdav --scenario flip --model quaternion --controller mpc --plot flip-mpc.png --json":
        (0, lambda r: r.json()["target_reached"] and _png(r, "flip-mpc.png")
         and abs(np.degrees(r.json()["max_tilt"]) - 177.4) < 0.05 and abs(r.json()["settling_time"] - 0.566) < 1e-9
         and r.json()["provenance"]["settings"]["mpc"]["qp_solves"] == 1901),
    "ionocraft simulate paper-ehdav --scenario roll-recovery --model quaternion --controller geometric":
        (0, lambda r: "target reached: yes; settling time: 0.525 s" in r.out
         and "max tilt (body z from up) 120.0 deg" in r.out),
    "ionocraft simulate paper-ehdav --thrust-file examples/thrust-roll-doublet.csv --model rigid_body --plot "
    "doublet.png --json":
        (0, lambda r: r.json()["stop_reason"] == "completed" and _png(r, "doublet.png")
         and abs(np.degrees(r.json()["max_abs_attitude"]) - 0.2046) < 1e-3
         and abs(r.json()["final_state"]["roll"]) < 1e-12 and abs(r.json()["final_state"]["roll_dot"]) < 1e-12
         and abs(r.json()["final_state"]["y_dot"] + 7.007e-4) < 1e-6
         and r.json()["provenance"]["settings"]["thrust"]["rows"] == 7),
    "ionocraft simulate paper-ehdav --scenario position-step --reference x=-0.05 --initial yaw=0.3 --json":
        (0, lambda r: r.json()["target_reached"] and r.json()["reference"]["x"] == -0.05
         and r.json()["reference"]["z"] == 0.05 and abs(r.json()["final_state"]["yaw"]) < 1e-6),
    "ionocraft analyze paper-ehdav --controller lqr --no-symbolic":
        (0, lambda r: r.out.count("95.0 deg       182 rad/s") == 4),
    "ionocraft analyze paper-ehdav --controller lqr --no-symbolic --bode bode.png --json":
        (0, lambda r: _png(r, "bode.png") and r.json()["closed_loop"]["bode"]["path"] == "bode.png"
         and abs(r.json()["closed_loop"]["bode"]["peak_S"] - 1) < 1e-6
         and r.json()["closed_loop"]["bode"]["peak_S_rad_s"] is None
         and abs(r.json()["closed_loop"]["bode"]["peak_T"] - 1.23) < 0.005
         and np.shape(r.json()["closed_loop"]["K"]) == (4, 12) and r.json()["closed_loop"]["K_units"][0] == "N/m"
         and np.shape(r.json()["closed_loop"]["Q"]) == (12, 12)),
    "ionocraft simulate paper-ehdav --scenario yaw-step --set max_thrust=0.25e-3 --controller lqr-allocation "
    "--duration 2 --json":
        (0, lambda r: r.json()["target_reached"] and abs(r.json()["settling_time"] - 0.137) < 2e-3
         and r.json()["provenance"]["settings"]["controller"] == "lqr-allocation"
         and r.json()["saturated_fraction"] > 0.005),
    "ionocraft simulate paper-ehdav --scenario yaw-step --set max_thrust=0.25e-3 --controller mpc --duration 2 --json":
        (0, lambda r: r.json()["target_reached"] and abs(r.json()["settling_time"] - 0.133) < 2e-3
         and r.json()["provenance"]["settings"]["mpc"]["horizon"] == 20
         and r.json()["provenance"]["settings"]["mpc"]["inaccurate_solves"] == 0),
    "ionocraft simulate paper-ehdav --scenario hover-recovery --mass-std 0.05 --thrust-gain-std 0.05 --n 100 "
    "--controller lqr-integral --duration 10 --json":
        (0, lambda r: r.json()["monte_carlo"]["completed"] == 100
         and abs(r.json()["monte_carlo"]["final_position_error_m"]["median"] - 1.25e-6) < 0.1e-6),
    "ionocraft sweep paper-ehdav --grid alpha=-0.5:0.5:21 --grid max_thrust=0.15e-3:0.6e-3:19 --metrics "
    "hover_feasible,acai,closed_loop --out acai.csv --plot acai.png --plot-metric settling_time":
        (0, lambda r: _png(r, "acai.png") and _acai_separates(r.file("acai.csv"))),
    "ionocraft simulate paper-ehdav --scenario hover-recovery --actuator-time-constant 0.005 --json":
        (0, lambda r: r.json()["target_reached"] and r.json()["provenance"]["settings"]["actuator"][0]
         ["time_constant_s"] == 0.005),
    "ionocraft simulate paper-ehdav --scenario hover-recovery --actuator-time-constant 0.02 --json":
        (0, lambda r: r.json()["stop_reason"] == "diverged: pitch or roll beyond 90 deg at t = 0.134 s"),
    "ionocraft simulate paper-ehdav --scenario position-step --waypoints examples/waypoints-square.csv --duration 6 "
    "--path-plot square.png --json":
        (0, lambda r: r.json()["target_reached"] and _png(r, "square.png")
         and abs(r.json()["final_state"]["yaw"] - 2 * np.pi) < 1e-6 and abs(r.json()["final_state"]["x"]) < 1e-5
         and len(r.json()["provenance"]["settings"]["waypoints"]["waypoints"]) == 6),
    "ionocraft simulate examples/paper-ehdav-drag.toml --scenario hover-recovery --wind 0.1,0,0 --duration 10 "
    "--controller lqr-integral --json":
        (0, lambda r: abs(r.json()["final_state"]["x"]) < 1e-5
         and abs(r.json()["final_state"]["pitch"] + 3.04e-3) < 0.02e-3
         and r.json()["provenance"]["settings"]["wind_m_per_s"] == [0.1, 0.0, 0.0]),
    # docs/thrusters.md (the shown output lines are compared too)
    "ionocraft size uw-2020": (0, lambda r: "3.03" in r.out),
    "ionocraft fit-iv examples/iv_example.csv --gap 500e-6":
        (0, lambda r: "fit quality: good" in r.out and "C  = 5.1846e-10 +- 2.36e-12 A/V^2" in r.out
         and "V0 = 1640.24 +- 1.22 V" in r.out and "beta = k mu / d = 0.60189 +- 0.0018" in r.out),
    "ionocraft fit-iv examples/iv_example.csv --gap 500e-6 --plot iv.png":
        (0, lambda r: _png(r, "iv.png") and "fit quality: good" in r.out),
    # docs/identify.md (the shown output lines are compared too)
    "ionocraft identify berkeley-2018 --set alpha=0.2 --design-input --estimate alpha,inertia_roll,inertia_pitch,"
    "inertia_yaw,damping_roll,damping_yaw --duration 2 --out thrust-design.csv":
        (0, lambda r: r.file("thrust-design.csv").read_text().count("\n") == 2003),
    "ionocraft simulate berkeley-2018 --set alpha=0.2 --thrust-file examples/identify/thrust-design.csv":
        (0, lambda r: "open-loop thrust" in r.out or "completed" in r.out),
    "ionocraft identify berkeley-2018 examples/identify/flight.csv --set alpha=0.2 --estimate alpha,inertia_roll,"
    "inertia_pitch,inertia_yaw,damping_roll,damping_yaw --validate examples/identify/heldout.csv --plot identify.png "
    "--out identified.toml":
        (0, lambda r: _png(r, "identify.png") and "weighted rms residual 0.954" in r.out
         and "alpha                 0.249991    6.45e-06         [0.249976, 0.250005]  rad" in r.out
         and "inertia_yaw        1.07978e-09    2.79e-13   [1.07921e-09, 1.08031e-09]  kg m^2" in r.out
         and "held-out log examples/identify/heldout.csv: fit % x 99.8" in r.out
         and "roll 97.3, roll_dot 97.5, yaw 95.6, yaw_dot 94.1" in r.out
         and "inertia = [6.00208382" in r.file("identified.toml").read_text()
         and "identified by ionocraft identify" in r.file("identified.toml").read_text()),
    "ionocraft identify berkeley-2018 --bench examples/iv_example.csv":
        (0, lambda r: "V0 = 1640.24 +- 1.22 V" in r.out),
}

def _one_failure_table(path):
    """docs/faults.md's table of the one_failure sweep: every tilt survives, margins (mN) and spins as printed."""
    from ionocraft.sweep.storage import read_results

    data = read_results(path)
    margin = np.round(np.asarray(data["one_failure_margin"], dtype=float) * 1e3, 4).tolist()
    spin = np.round(np.asarray(data["one_failure_spin"], dtype=float), 1).tolist()
    return (margin == [0.1714, 0.1681, 0.1581, 0.1416, 0.1187, 0.0911, 0.063]
            and spin == [0.0, 246.3, 173.3, 140.6, 120.9, 107.8, 99.1]
            and np.all(np.asarray(data["survives_one_failure"], dtype=float) == 1)
            and np.asarray(data["one_failure_controllable"], dtype=float).tolist() == [0, 1, 1, 1, 1, 1, 1])


def _distinct(commands):
    """Each distinct command once (a command the README and a topic page both show runs once, as a fresh clone
    gives it the same output): its first place, the other places in the id, the shown lines of all of them."""
    first = {}
    for where, line, command, shown in commands:
        if command not in first:
            first[command] = [where, str(line), command, None if shown is None else list(shown)]
        else:
            first[command][1] += f"+{where}:{line}"
            if shown is not None:
                first[command][3] = (first[command][3] or []) + list(shown)
    return [tuple(v) for v in first.values()]


COMMANDS = _distinct(c for c in documented_commands() if c[2] not in NOT_RUN)


def test_every_documented_command_has_an_expectation_and_no_stale_ones():
    shown = {c[2] for c in documented_commands()}
    missing = sorted(c for c in shown if c not in EXPECT and c not in NOT_RUN)
    stale = sorted(c for c in EXPECT if c not in shown)
    assert not missing, f"documented commands without an expectation in tests/test_docs.py: {missing}"
    assert not stale, f"expectations for commands the docs no longer show: {stale}"


@pytest.mark.parametrize("where, line, command, shown", COMMANDS,
                         ids=[f"{c[0]}:{c[1]}" for c in COMMANDS])
def test_documented_command(tmp_path, where, line, command, shown):
    if command not in EXPECT:
        pytest.fail(f"{where}:{line}: no expectation for {command!r}")
    status, check = EXPECT[command]
    run = _run(command, _fresh(tmp_path))
    assert run.code == status, f"{where}:{line}: {command}\nexit {run.code}, expected {status}\n{run.err[-2000:]}"
    assert "Traceback" not in run.err, run.err
    if check is not None:
        assert check(run), f"{where}:{line}: {command}: the output does not say what the docs say\n{run.out[-3000:]}"
    if shown:
        for expected in shown:
            if expected.strip() and expected.strip() != "...":
                assert expected.rstrip() in run.out, f"{where}:{line}: shown line not printed: {expected!r}"
