"""An optimization's generations through the sweep engine (issue 15): the same optimum, a resumable file.

Each generation of the differential evolution is one sweep of the engine
(:class:`ionocraft.sweep.evaluations.EngineEvaluator`): the optimum is the
same bits as in this process, the evaluated designs go to a JSON-lines file
with a provenance record, and a resumed run replays them from the file
(nothing computed again), also after the file was cut mid-line by a crash.
"""

from __future__ import annotations

import json
import re

import pytest

from ionocraft.model.vehicle import load_vehicle
from ionocraft.sweep.evaluations import EngineEvaluator
from ionocraft.sweep.optimize import optimize_design
from ionocraft.sweep.storage import SweepError

BOUNDS = {"alpha": (0.0, 1.2), "arm": (0.005, 0.02)}
KW = dict(constraints=["controllability_rank>=12"], seed=2, popsize=6, maxiter=12)


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("paper-ehdav")


@pytest.fixture(scope="module")
def in_process(vehicle):
    return optimize_design(vehicle, BOUNDS, "acai", **KW)


def _same(a, b):
    assert a.parameters == b.parameters and a.value == b.value and a.history == b.history
    assert a.evaluations == b.evaluations and a.metrics == b.metrics


def test_the_sweep_engine_gives_the_optimum_of_this_process(vehicle, in_process, tmp_path):
    """Each generation in chunks of 5 designs for two local worker processes (chunks run here until they boot)."""
    ev = EngineEvaluator(vehicle, out=tmp_path / "e.jsonl", workers=2, chunk_size=5)
    best = optimize_design(vehicle, BOUNDS, "acai", evaluator=ev, **KW)
    ev.close()
    _same(best, in_process)
    lines = (tmp_path / "e.jsonl").read_text().splitlines()
    head = json.loads(lines[0])["ionocraft_evaluations"]
    assert head["kind"] == "design-evaluations" and head["vehicle"]["name"] == "paper-ehdav"
    rows = [json.loads(line) for line in lines[1:]]
    assert len(rows) == ev.n_computed > 0 and ev.n_read == 0
    assert {r["status"] for r in rows} <= {"ok", "failed"}
    assert all(set(r["columns"]) == {"acai", "acai_relative", "controllability_rank"} for r in rows)
    ok = [r for r in rows if r["status"] == "ok" and r["names"] == ["alpha", "arm"]]
    assert ok and all(BOUNDS["alpha"][0] <= r["values"][0] <= BOUNDS["alpha"][1] for r in ok)
    settings = best.provenance["settings"]["evaluations"]
    assert settings["computed"] == ev.n_computed and settings["file"].endswith("e.jsonl")
    assert settings["backends"] and set(settings["backends"]) <= {"serial", "processes (2)"}


def test_a_resumed_run_replays_the_file_and_goes_on_after_a_crash(vehicle, in_process, tmp_path):
    path = tmp_path / "e.jsonl"
    first = EngineEvaluator(vehicle, out=path, workers=1)
    optimize_design(vehicle, BOUNDS, "acai", evaluator=first, **KW)
    first.close()
    again = EngineEvaluator(vehicle, out=path, resume=True, workers=1)
    _same(optimize_design(vehicle, BOUNDS, "acai", evaluator=again, **KW), in_process)
    again.close()
    assert again.n_computed == 0 and again.n_read == first.n_computed
    # a crash: the file cut in the middle of a line; the resumed run computes only what is missing
    lines = path.read_text().splitlines(keepends=True)
    keep = 1 + (len(lines) - 1) // 2
    path.write_text("".join(lines[:keep]) + lines[keep][: len(lines[keep]) // 2])
    cut = EngineEvaluator(vehicle, out=path, resume=True, workers=1)
    _same(optimize_design(vehicle, BOUNDS, "acai", evaluator=cut, **KW), in_process)
    cut.close()
    assert cut.n_read == keep - 1 and cut.n_read + cut.n_computed == first.n_computed
    assert len(path.read_text().splitlines()) == len(lines)           # every design once, the torn line gone


def test_the_file_of_another_run_is_refused(vehicle, tmp_path):
    path = tmp_path / "e.jsonl"
    ev = EngineEvaluator(vehicle, out=path, workers=1)
    optimize_design(vehicle, {"alpha": (0.0, 1.2)}, "acai", seed=0, popsize=4, maxiter=2, polish=False,
                    evaluator=ev)
    ev.close()
    other = vehicle.with_parameters({"max_thrust": 0.4e-3})
    cases = [(lambda: EngineEvaluator(other, out=path, resume=True), "was written by a different run"),
             (lambda: EngineEvaluator(vehicle, out=path, resume=True, model="rigid_body"), "different run"),
             (lambda: EngineEvaluator(vehicle, out=path), "already exists; resume it"),
             (lambda: EngineEvaluator(vehicle, out=path, resume=True, overwrite=True), "exclude each other"),
             (lambda: EngineEvaluator(vehicle, out=tmp_path / "e.csv"), "give a file ending in .jsonl")]
    for call, text in cases:
        with pytest.raises(SweepError, match=text):
            call()
    (tmp_path / "x.jsonl").write_text("not json\n")
    with pytest.raises(SweepError, match="is not a file of evaluated designs"):
        EngineEvaluator(vehicle, out=tmp_path / "x.jsonl", resume=True)


def test_cli_out_and_resume(tmp_path, cli):
    out = tmp_path / "evals.jsonl"
    args = ["design", "paper-ehdav", "--vary", "alpha=0:1.2", "--maximize", "acai", "--maxiter", "20",
            "--out", str(out), "--workers", "1"]
    first = cli(*args, "--json")
    assert first.returncode == 0, first.stderr
    d = json.loads(first.stdout)
    ev = d["provenance"]["settings"]["evaluations"]
    assert ev["computed"] > 0
    # the optimizer's count and the engine's add up: the rest repeated a design of their own batch
    text = cli(*args[:-4], "--out", str(tmp_path / "again.jsonl"), "--workers", "1")
    assert text.returncode == 0, text.stderr
    told = int(re.search(r"\((\d+) designs evaluated;", text.stdout).group(1))
    line = re.search(r"sweep engine: (\d+) designs computed, (\d+) evaluations answered from .*? before this run\), "
                     r"(\d+) repeats of designs of earlier batches(?:, (\d+) repeats within a batch)?\)", text.stdout)
    assert line, text.stdout
    assert told == sum(int(g or 0) for g in line.groups())
    res = cli(*args, "--resume")
    assert res.returncode == 0, res.stderr
    assert "(sweep engine: 0 designs computed, " in res.stdout and d["set"] in res.stdout
    assert f"answered from {out} ({d['provenance']['settings']['evaluations']['computed']} designs" in res.stdout
    for extra, msg in [([], "already exists; resume it"), (["--resume", "--overwrite"], "exclude each other")]:
        bad = cli(*args, *extra)
        assert bad.returncode == 2 and msg in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    bad = cli("design", "paper-ehdav", "--vary", "alpha=0:1.2", "--maximize", "acai", "--resume")
    assert bad.returncode == 2 and "go with --out FILE.jsonl" in bad.stderr
    bad = cli("design", "paper-ehdav", "--vary", "alpha=0:1.2", "--maximize", "no_metric", "--out",
              str(tmp_path / "new.jsonl"))
    assert bad.returncode == 2 and "unknown metric column 'no_metric'" in bad.stderr
    assert not (tmp_path / "new.jsonl").exists()


def test_generations_on_a_dask_cluster_give_the_same_optimum(vehicle, tmp_path):
    distributed = pytest.importorskip("distributed")
    kw = dict(seed=1, popsize=5, maxiter=6)
    local = optimize_design(vehicle, {"alpha": (0.0, 1.2)}, "acai", **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        ev = EngineEvaluator(vehicle, out=tmp_path / "dask.jsonl", scheduler=cluster.scheduler_address,
                             chunk_size=4)
        try:
            best = optimize_design(vehicle, {"alpha": (0.0, 1.2)}, "acai", evaluator=ev, **kw)
        finally:
            ev.close()
        with pytest.raises(SweepError, match="brings its own workers"):
            EngineEvaluator(vehicle, scheduler=cluster.scheduler_address, workers=2)
    _same(best, local)
    assert all(b.startswith("dask") for b in ev.backends) and ev.n_computed > 0


def test_an_interrupted_optimization_says_what_is_saved_and_a_bad_line_is_refused(vehicle, tmp_path, monkeypatch,
                                                                                   capsys):
    from ionocraft.cli import main
    from ionocraft.sweep import evaluations

    path = tmp_path / "deep" / "e.jsonl"                  # missing folders are created
    calls = []
    real = evaluations.run_sweep

    def interrupted_third_batch(*a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(evaluations, "run_sweep", interrupted_third_batch)
    argv = ["design", "paper-ehdav", "--vary", "alpha=0:1.2", "--maximize", "acai", "--out", str(path)]
    assert main(argv) == 130
    err = capsys.readouterr().err.strip().splitlines()
    saved = len(path.read_text().splitlines()) - 1
    assert len(err) == 1 and f"{saved} evaluated designs are saved in {path}; run the same command with --resume" \
        in err[0] and saved > 0
    monkeypatch.setattr(evaluations, "run_sweep", real)
    assert main(argv + ["--resume"]) == 0
    out = capsys.readouterr().out
    assert f"({saved} designs in it before this run)" in out and "--set alpha=0.8536056599" in out
    lines = path.read_text().splitlines()
    row = json.loads(lines[1])
    row["status"] = "weird"
    path.write_text("\n".join([lines[0], json.dumps(row)] + lines[2:]) + "\n")
    assert main(argv + ["--resume"]) == 2
    assert "line 2 is not an evaluated design" in capsys.readouterr().err
