"""Command line: paper reproduction, analyze JSON, and one-line errors."""

from __future__ import annotations

import json

import pytest

# `ionocraft paper` itself (the README's main job) is checked in tests/test_docs.py.


def test_paper_json_rank_table(cli):
    res = cli("paper", "--json")
    table = json.loads(res.stdout)["rank_table"]
    by = {(r["parameter"], r["value"]): r["rank"] for r in table}
    assert by[("alpha", 0.0)] == 10 and by[("alpha", 1e-6)] == 12
    assert by[("C", 0.0)] == 10 and by[("C", 1e-6)] == 12


@pytest.mark.parametrize("alpha, rank, lost", [("0.3", 12, []), ("0", 10, ["yaw", "yaw_dot"])])
def test_analyze_json(cli, alpha, rank, lost):
    res = cli("analyze", "paper-ehdav", "--set", f"alpha={alpha}", "--json")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    for key in ("state_names", "input_names", "A", "B", "hover_thrust", "controllability_rank",
                "n_states", "uncontrollable_states", "rank_tolerance"):
        assert key in data
    assert data["controllability_rank"] == rank and data["n_states"] == 12
    assert data["uncontrollable_states"] == lost
    assert len(data["A"]) == 12 and len(data["B"][0]) == 4
    assert data["input_names"] == ["thrust_1", "thrust_2", "thrust_3", "thrust_4"]


def test_analyze_is_a_report_and_a_check_with_check(cli):
    """Issue 28 item 9: analyze exits 0 whatever the rank (scripts read its A, B); --check makes it a check."""
    for alpha, status in (("0.3", 0), ("0", 1)):
        assert cli("analyze", "paper-ehdav", "--set", f"alpha={alpha}").returncode == 0
        res = cli("analyze", "paper-ehdav", "--set", f"alpha={alpha}", "--check", "--json")
        assert res.returncode == status and json.loads(res.stdout)["controllability_rank"] == (12 if status == 0
                                                                                               else 10)
    res = cli("analyze", "--help")
    assert res.returncode == 0 and "--check" in res.stdout and "exit status" in res.stdout


def test_every_check_says_its_exit_status_in_its_help(cli):
    for command in ("size", "authority", "tilt", "observe", "lie", "analyze", "fit-iv", "relaxed-hover"):
        res = cli(command, "--help")
        assert res.returncode == 0 and "exit status" in res.stdout.lower(), command


def test_analyze_hexacopter_text(cli, hexacopter_path):
    res = cli("analyze", hexacopter_path, "--model", "rigid_body")
    assert res.returncode == 0, res.stderr
    assert "Kalman rank 12 of 12" in res.stdout


@pytest.mark.parametrize("args, pattern", [
    (["analyze", "no-such-vehicle"], "unknown vehicle 'no-such-vehicle'"),
    (["analyze", "paper-ehdav", "--set", "beta=1"], "unknown parameter 'beta'"),
    (["analyze", "paper-ehdav", "--set", "alpha=abc"], "not a number"),
    (["analyze", "paper-ehdav", "--set", "mass=-1"], "mass = -1 kg is out of range"),
    (["analyze", "paper-ehdav", "--set", "J1=0"], "out of range"),
    (["analyze", "paper-ehdav", "--set", "alpha=1.5708"], "out of range"),
    (["analyze", "paper-ehdav", "--set", "alpha=1.5"], "cannot hover"),
    (["analyze", "paper-ehdav", "--set", "alpha"], "NAME=VALUE"),
    (["analyze", "/nonexistent/vehicle.toml"], "not found"),
    (["analyze", "paper-ehdav", "--model", "euler"], "invalid choice"),
])
def test_bad_input_one_line(cli, args, pattern):
    res = cli(*args)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    assert pattern in lines[0]


@pytest.mark.parametrize("content, pattern", [
    ("mass = [1,\n", "not valid TOML"),
    ("mass = 1.0\ninertia = [1, 1, 1]\n[[thruster]]\nposition = [0, 0, 0]\ndirection = [0, 0, 0]\n", "zero length"),
    ("mass = 1.0\ninertia = [1, 1, 1]\n[[thruster]]\nposition = [0, 0, 0]\ndirection = [0, 0, 1]\n"
     "min_thrust = 2\nmax_thrust = 1\n", "below min_thrust"),
    ("mass = -1.0\ninertia = [1, 1, 1]\n[[thruster]]\nposition = [0, 0, 0]\ndirection = [0, 0, 1]\n", "must be > 0"),
    ("mass = 1.0\ninertia = [1, 1, 1]\n", "at least one thruster"),
])
def test_bad_files_one_line(cli, tmp_path, content, pattern):
    path = tmp_path / "v.toml"
    path.write_text(content)
    res = cli("analyze", path)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and pattern in res.stderr


#: One run of each command that loads a vehicle, FILE standing for the vehicle file.
_EVERY_VEHICLE_COMMAND = [
    ["size", "FILE"], ["analyze", "FILE"], ["simulate", "FILE", "--scenario", "hover-recovery"],
    ["sweep", "FILE", "--grid", "arm=0.2:0.3:2", "--out", "OUT.csv"], ["authority", "FILE"], ["tilt", "FILE"],
    ["observe", "FILE", "--sensors", "gyro"], ["lie", "FILE"], ["report", "FILE", "--out", "OUT.html"],
    ["design", "FILE", "--vary", "arm=0.2:0.3", "--maximize", "thrust_to_weight"],
    ["presets", "FILE", "--export", "OUT.toml"],
]


def test_a_misspelt_key_in_a_vehicle_file_is_refused_by_every_command(cli, tmp_path, hexacopter_path):
    """Issue 28 item 1: ``max_thust`` in one [[thruster]] of examples/hexacopter.toml was read as no limit."""
    parts = hexacopter_path.read_text().split("[[thruster]]")
    parts[2] = parts[2].replace("max_thrust = ", "max_thust = ")
    path = tmp_path / "x.toml"
    path.write_text("[[thruster]]".join(parts))
    expected = (f"{str(path)!r}: thruster 2: unknown key 'max_thust' (did you mean 'max_thrust'?); allowed: "
                "position, direction, reaction_torque, min_thrust, max_thrust, name, electrical, source, notes, "
                "or your own keys starting with x_")
    for args in _EVERY_VEHICLE_COMMAND:
        args = [str(path) if a == "FILE" else str(tmp_path / a) if a.startswith("OUT") else a for a in args]
        res = cli(*args)
        assert res.returncode == 2 and res.stdout == "", (args, res.stderr)
        assert res.stderr == f"ionocraft {args[0]}: error: {expected}\n", args
        assert not list(tmp_path.glob("OUT*")), args


def test_an_own_x_key_is_kept_and_changes_nothing(cli, tmp_path, hexacopter_path):
    text = hexacopter_path.read_text()
    path = tmp_path / "x.toml"
    path.write_text(text.replace("[[thruster]]\n", '[[thruster]]\nx_motor = "2207"\nnotes = "spare"\n', 1)
                    .replace("[parameters]\n", 'x_frame = "F450"\n\n[parameters]\n'))
    ours, theirs = cli("size", path, "--json"), cli("size", hexacopter_path, "--json")
    assert ours.returncode == theirs.returncode == 0, ours.stderr
    ours, theirs = json.loads(ours.stdout), json.loads(theirs.stdout)
    for data in (ours, theirs):
        data.pop("provenance", None), data.pop("source")
    assert ours == theirs


def test_a_parameter_set_twice_is_refused_by_every_command(cli, tmp_path, hexacopter_path):
    """Issue 28 item 6: ``--set arm=0.2 --set arm=0.25`` flew arm = 0.25 without a word."""
    for args in _EVERY_VEHICLE_COMMAND:
        args = [str(hexacopter_path) if a == "FILE" else str(tmp_path / a) if a.startswith("OUT") else a
                for a in args]
        res = cli(*args, "--set", "kappa=0.01", "--set", "kappa = 0.02")
        assert res.returncode == 2 and res.stdout == "", (args, res.stderr)
        assert res.stderr == (f"ionocraft {args[0]}: error: --set kappa given twice (0.01, 0.02): "
                              "give each parameter once\n"), args
    res = cli("lie", "--system", hexacopter_path.parent / "systems" / "unicycle.toml", "--state", "heading=0",
              "--state", "heading=1")
    assert res.returncode == 2 and "--state heading given twice (0, 1): give each state once" in res.stderr
    res = cli("sweep", hexacopter_path, "--grid", "arm=0.2:0.3:2", "--grid", "arm=0.25,0.3",
              "--out", tmp_path / "s.csv")
    assert res.returncode == 2 and res.stderr == ("ionocraft sweep: error: --grid arm given twice (0.2:0.3:2, "
                                                  "0.25,0.3): give each parameter once\n")
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--q", "roll=1", "--q", "roll=2")
    assert res.returncode == 2 and "--q roll given twice (1, 2): give each state once" in res.stderr


def test_presets_command(cli):
    res = cli("presets")
    assert res.returncode == 0 and "paper-ehdav" in res.stdout


def test_help_imports_nothing_heavy():
    """Building the parser (every command's options) must stay cheap: no heavy imports."""
    import subprocess
    import sys

    code = ("import sys, ionocraft.cli as c; c.build_parser(); "
            "heavy = [m for m in ('scipy', 'sympy', 'matplotlib', 'numba', 'control', 'dask', 'pandas') "
            "if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"heavy modules imported at parser build: {out.stdout}"


@pytest.mark.slow
def test_the_console_script_itself(cli_process, tmp_path):
    """Through a real process: help states the conventions, bad input is one line, a good run writes its file."""
    res = cli_process("--help")
    assert res.returncode == 0 and "conventions of every command" in res.stdout and "130  interrupted" in res.stdout
    res = cli_process("analyze", "no-such-vehicle")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "unknown vehicle" in res.stderr
    res = cli_process("tilt", "paper-ehdav", "--range", "0:0.6:4", "--plot", tmp_path / "new" / "t.svg")
    assert res.returncode == 0 and (tmp_path / "new" / "t.svg").read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize("args, status", [
    (["analyze", "paper-ehdav", "--set", "max_thrust=1e-4"], 2),      # needs the hover trim: cannot compute
    (["lie", "paper-ehdav", "--set", "max_thrust=1e-4"], 2),
    (["simulate", "paper-ehdav", "--set", "max_thrust=1e-4", "--scenario", "yaw-step"], 2),
    (["size", "paper-ehdav", "--set", "max_thrust=1e-4"], 1),         # a check whose answer is no
    (["authority", "paper-ehdav", "--set", "max_thrust=1e-4"], 1),
    (["tilt", "paper-ehdav", "--set", "max_thrust=1e-4", "--range", "0:0.6:4"], 1),
])
def test_a_vehicle_that_cannot_hover_is_never_exit_0(cli, args, status):
    res = cli(*args)
    assert res.returncode == status, res.stderr
    if status == 2:
        assert res.stdout == "" and len(res.stderr.strip().splitlines()) == 1 and "cannot hover" in res.stderr


def test_the_console_script_tunes_its_allocator_for_sweeps_only(monkeypatch, capsys):
    """The ``ionocraft`` process is ours: for the commands that set TUNE_ALLOCATOR (sweep, design) it keeps
    freed arrays for reuse (ionocraft.io.allocator); others (a simulation's peak memory) and main() called
    with arguments from someone's Python leave the allocator alone."""
    import sys

    from ionocraft.cli import main
    from ionocraft.io import allocator

    calls = []
    monkeypatch.setattr(allocator, "tune_allocator", lambda: calls.append(1) or True)
    assert main(["sweep", "paper-ehdav", "--list-metrics"]) == 0
    assert calls == []
    monkeypatch.setattr(sys, "argv", ["ionocraft", "presets"])
    assert main() == 0
    assert calls == []
    monkeypatch.setattr(sys, "argv", ["ionocraft", "sweep", "paper-ehdav", "--list-metrics"])
    assert main() == 0
    assert calls == [1]
    capsys.readouterr()
