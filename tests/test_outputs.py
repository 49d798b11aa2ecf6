"""Output files: checked paths, atomic writes, provenance records; progress and work estimates."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from ionocraft.errors import OutputPathError, ParameterError, WorkTooLargeError
from ionocraft.io.outputs import (
    atomic_write,
    check_output_path,
    csv_provenance_lines,
    figure_formats,
    provenance,
    provenance_difference,
    read_csv_provenance,
    save_figure,
)
from ionocraft.io.progress import (
    check_work,
    format_bytes,
    format_duration,
    progress_bar,
)
from ionocraft.model.vehicle import load_vehicle, vehicle_identity


def test_vehicle_identity_hashes_the_file_and_lists_overrides():
    base = vehicle_identity(load_vehicle("paper-ehdav"))
    flat = vehicle_identity(load_vehicle("paper-ehdav", {"alpha": 0}))
    other = vehicle_identity(load_vehicle("berkeley-2018"))
    assert base["spec_sha256"] == flat["spec_sha256"] != other["spec_sha256"]
    assert base["overrides"] == {} and flat["overrides"] == {"alpha": 0.0}
    assert flat["parameters"]["alpha"] == 0.0 and flat["parameters"]["mass"] == 6.7e-05


def test_provenance_difference_names_what_changes_the_numbers():
    ehdav = load_vehicle("paper-ehdav")
    old = provenance("sweep", vehicle=ehdav, model="paper", seed=0, settings={"metrics": ["acai"]})
    same_run_later = provenance("sweep", vehicle=ehdav, model="paper", seed=0, settings={"metrics": ["acai"]})
    same_run_later["command"] = "ionocraft sweep ... --workers 2"
    assert provenance_difference(old, same_run_later) is None
    cases = [
        (provenance("sweep", vehicle=load_vehicle("paper-ehdav", {"max_thrust": 3e-4}), model="paper", seed=0,
                    settings={"metrics": ["acai"]}), "parameter max_thrust: 0.0005 there, 0.0003 here"),
        (provenance("sweep", vehicle=load_vehicle("berkeley-2018"), model="paper", seed=0,
                    settings={"metrics": ["acai"]}), "vehicle file: 'paper-ehdav'"),
        (provenance("sweep", vehicle=ehdav, model="rigid_body", seed=0, settings={"metrics": ["acai"]}),
         "model: 'paper' there, 'rigid_body' here"),
        (provenance("sweep", vehicle=ehdav, model="paper", seed=1, settings={"metrics": ["acai"]}),
         "seed: 0 there, 1 here"),
        (provenance("sweep", vehicle=ehdav, model="paper", seed=0, settings={"metrics": ["gramian"]}),
         "setting metrics"),
        (provenance("simulation", vehicle=ehdav, model="paper", seed=0, settings={"metrics": ["acai"]}),
         "holds a 'sweep' result"),
    ]
    for new, phrase in cases:
        diff = provenance_difference(old, new)
        assert diff is not None and phrase in diff, (phrase, diff)
    later = dict(old, version="99.0")
    assert "ionocraft version" in provenance_difference(later, old)
    assert "no ionocraft provenance record" in provenance_difference(None, old)


def test_csv_provenance_round_trip_and_loadtxt_skips_it(tmp_path):
    rec = provenance("simulation", settings={"dt": 1e-3})
    path = tmp_path / "t.csv"
    path.write_text(csv_provenance_lines(rec) + "a,b\n1,2\n3,4\n")
    assert read_csv_provenance(path) == json.loads(json.dumps(rec))
    assert np.loadtxt(path, delimiter=",", skiprows=2).tolist() == [[1, 2], [3, 4]]
    (tmp_path / "plain.csv").write_text("a,b\n1,2\n")
    assert read_csv_provenance(tmp_path / "plain.csv") is None


def test_check_output_path_before_any_work(tmp_path):
    (tmp_path / "afile").write_text("")
    assert check_output_path(tmp_path / "new" / "deeper" / "x.png", "--plot", ("png",)) == \
        str(tmp_path / "new" / "deeper" / "x.png")
    assert not (tmp_path / "new").exists()          # checked, not created
    for path, kwargs, message in [
        (tmp_path / "x.xyz", {"formats": ("png", "pdf")}, "unsupported file type '.xyz'; use .png or .pdf"),
        (tmp_path / "x", {"formats": ("csv",)}, "has no extension, so the type is unknown; use .csv"),
        (tmp_path / "afile" / "x.png", {}, "is a file, so the folder cannot be created"),
        (tmp_path, {}, "is a folder; give a file name"),
        (tmp_path / "afile", {"directory": True}, "is a file, not a folder"),
    ]:
        with pytest.raises(OutputPathError, match=message.replace("(", r"\(").replace(")", r"\)")):
            check_output_path(path, "--out", **kwargs)
    assert issubclass(OutputPathError, ParameterError)


def test_check_output_path_really_tries_to_write(tmp_path, monkeypatch):
    import tempfile

    def refuse(*args, **kwargs):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)     # what /proc or a read-only mount does, even for root
    with pytest.raises(OutputPathError, match="cannot write in the folder .*Read-only file system"):
        check_output_path(tmp_path / "x.npz", "--npz")


def test_atomic_write_creates_folders_and_names_the_destination_on_error(tmp_path):
    target = tmp_path / "a" / "b" / "x.txt"
    atomic_write(target, lambda tmp: open(tmp, "w").write("hello"))
    assert target.read_text() == "hello"
    assert [p.name for p in target.parent.iterdir()] == ["x.txt"]      # no temporary file left
    (tmp_path / "afile").write_text("")
    with pytest.raises(OSError) as info:
        atomic_write(tmp_path / "afile" / "x.txt", lambda tmp: None)
    assert info.value.filename == str(tmp_path / "afile" / "x.txt")

    def broken(tmp):
        open(tmp, "w").write("half")
        raise RuntimeError("stopped while writing")

    with pytest.raises(RuntimeError):
        atomic_write(target, broken)
    assert target.read_text() == "hello" and len(list(target.parent.iterdir())) == 1


def test_cli_unwritable_output_names_the_file(tmp_path, capsys):
    from ionocraft.cli import main

    (tmp_path / "afile").write_text("")
    code = main(["tilt", "paper-ehdav", "--range", "0:0.5:3", "--plot", str(tmp_path / "afile" / "t.png")])
    err = capsys.readouterr().err
    assert code == 2 and str(tmp_path / "afile") in err and ".ionocraft-" not in err


@pytest.mark.parametrize("ext", ["png", "pdf", "svg"])
def test_figures_carry_their_provenance(tmp_path, ext):
    from matplotlib.figure import Figure

    fig = Figure()
    fig.add_subplot().plot([0, 1], [1, 0])
    rec = provenance("example", settings={"n": 2})
    path = save_figure(fig, tmp_path / f"f.{ext}", rec)
    data = open(path, "rb").read()
    if ext == "png":
        from PIL import Image

        text = Image.open(path).text
        assert json.loads(text["ionocraft_provenance"])["settings"] == {"n": 2}
        assert text["Software"].startswith("ionocraft ")
    else:
        assert b"ionocraft" in data and (b"example" in data or ext == "pdf")
    assert set(figure_formats()) >= {"png", "pdf", "svg", "eps"}


def test_progress_is_lines_when_stderr_is_not_a_terminal():
    stream = io.StringIO()
    with progress_bar(5, "demo", unit="step", show=True, stream=stream) as bar:
        for _ in range(5):
            bar.update(1)
    lines = [ln for ln in stream.getvalue().splitlines() if ln]
    assert lines and "\r" not in stream.getvalue() and "5/5" in lines[-1]
    quiet = io.StringIO()
    with progress_bar(5, "demo", show=None, expected_seconds=0.1, stream=quiet) as bar:
        bar.update(5)
    assert quiet.getvalue() == ""


def test_work_estimates_refuse_with_the_numbers():
    with pytest.raises(WorkTooLargeError, match="needs about 8e\\+15 B|needs about 8 PB"):
        check_work("a run", nbytes=8e15)
    with pytest.raises(WorkTooLargeError, match="estimated to take 3.2 h; pass --yes"):
        check_work("a run", seconds=11520)
    assert check_work("a run", seconds=11520, allow_long=True) is None
    assert format_duration(30) == "30 s" and format_bytes(7.8e9) == "7.8 GB"
