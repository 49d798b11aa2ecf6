"""Sweep engine: results against the single-design API, failures, resume, process pool and Dask."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from ionocraft.analysis.linear_controllability import controllability
from ionocraft.errors import HoverInfeasibleError, IonocraftError, ParameterError
from ionocraft.model.linearization import jacobians
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle
from ionocraft.sweep import MetricValues, SweepSpec, read_results, register_metric, run_sweep
from ionocraft.sweep.engine import SweepInterrupted
from ionocraft.sweep.metrics import list_metrics, resolve_metrics, unregister_metric
from ionocraft.sweep.storage import SweepError

METRICS = ["hover_feasible", "controllability_rank", "hover_power_factor", "thrust_to_weight"]


@pytest.fixture
def probe():
    """Register test metrics and remove them afterwards."""
    names = []

    def register(name, fn, **kwargs):
        register_metric(name, replace=True, **kwargs)(fn)
        names.append(name)
        return name

    yield register
    for n in names:
        unregister_metric(n)


def _spec(n_samples=3):
    return SweepSpec.from_strings(grids=["alpha=-0.4,0,0.2,0.6", "max_thrust=0.1e-3,0.2e-3,0.5e-3"],
                                  samples=["mass=normal(67e-6, 50e-6)"], n_samples=n_samples, seed=9)


def _equal(a, b):
    assert list(a) == list(b)
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.dtype == object:
            assert x.tolist() == y.tolist(), k
        else:
            assert np.array_equal(x, y, equal_nan=True), k


def test_sweep_matches_single_design_api():
    spec = _spec()
    res = run_sweep("paper-ehdav", spec, METRICS, workers=1)
    data = res.data()
    assert res.complete and res.n_designs == 36 == len(data["design_id"])
    assert data["design_id"].tolist() == list(range(36))
    v = load_vehicle("paper-ehdav")
    kinds = set()
    for i in range(36):
        values = {p: float(data[p][i]) for p in spec.parameter_names}
        status = data["status"][i]
        try:
            w = v.with_parameters(values)
        except IonocraftError as exc:          # a sampled mass <= 0: recorded with the vehicle's message
            assert status == f"failed: {exc}"
            kinds.add("invalid")
            continue
        assert data["thrust_to_weight"][i] == pytest.approx(4 * w.thrust_limits[0, 1] / w.weight, rel=1e-12)
        try:
            trim = hover_trim(w)
        except HoverInfeasibleError as exc:
            assert data["hover_feasible"][i] == 0 and data["hover_margin"][i] < 0
            assert np.isnan(data["controllability_rank"][i]) and np.isnan(data["hover_power_factor"][i])
            assert status == f"failed: {exc} (controllability_rank, hover_power_factor)"
            kinds.add("infeasible")
            continue
        a, b = jacobians(w, trim.state, trim.thrust)
        assert status == "ok"
        assert data["hover_feasible"][i] == 1
        assert data["hover_margin"][i] == pytest.approx(trim.margin.min(), rel=1e-9)
        assert data["controllability_rank"][i] == controllability(a, b).rank
        assert data["hover_power_factor"][i] == pytest.approx(trim.thrust.sum() / w.weight, rel=1e-12)
        kinds.add(int(data["controllability_rank"][i]))
    assert kinds == {"invalid", "infeasible", 10, 12}
    assert res.n_failed == sum(1 for s in data["status"] if s != "ok") > 0


def test_failing_designs_are_recorded_not_fatal(probe):
    def fragile(vehicle):
        if vehicle.parameters["alpha"].value < 0:
            raise ValueError("negative tilt not supported\nsecond line")
        return {"fragile": vehicle.parameters["alpha"].value * 2}

    def batched(batch):
        alpha = batch.parameters["alpha"]
        if np.any(alpha == 0.2):            # the whole call fails: the engine retries design by design
            raise ZeroDivisionError("bad design in this batch")
        return MetricValues({"b1": alpha + 1, "b2": alpha * 0},
                            [("alpha zero" if a == 0 else None) for a in alpha])

    probe("fragile", fragile)
    probe("batchy", batched, columns=("b1", "b2"), batched=True)
    spec = SweepSpec.from_strings(grids=["alpha=-0.2,0,0.2,0.4"])
    data = run_sweep("paper-ehdav", spec, ["fragile", "batchy"], workers=1).data()
    assert data["status"].tolist() == [
        "failed: ValueError: negative tilt not supported second line (fragile)",
        "failed: alpha zero (batchy)",
        "failed: ZeroDivisionError: bad design in this batch (batchy)",
        "ok"]
    assert np.allclose(data["fragile"], [np.nan, 0.0, 0.4, 0.8], equal_nan=True)
    assert np.allclose(data["b1"], [0.8, 1.0, np.nan, 1.4], equal_nan=True)


def test_metric_registry_and_resolution(probe):
    probe("needs_missing", lambda v: 1.0, requires=("ionocraft._no_such_module_for_tests",))
    with pytest.raises(ParameterError, match="needs the module ionocraft._no_such_module_for_tests"):
        resolve_metrics("needs_missing")
    with pytest.raises(ParameterError, match="unknown metric 'nope'"):
        resolve_metrics("hover_feasible,nope")
    with pytest.raises(ParameterError, match="comma-separated"):
        resolve_metrics("hover_feasible,")
    # a column name selects its metric, without repeats
    assert [m.name for m in resolve_metrics("hover_margin,hover_feasible,controllability_rank")] == \
        ["hover_feasible", "controllability_rank"]
    listed = {m["name"]: m for m in list_metrics()}
    assert listed["needs_missing"]["available"] is False and listed["hover_feasible"]["available"]
    with pytest.raises(ParameterError, match="already registered"):
        register_metric("hover_feasible")(lambda b: {})
    with pytest.raises(ParameterError, match="types are"):
        register_metric("typed", columns={"x": "complex"})


def test_bad_sweeps_fail_before_computing(tmp_path, probe):
    spec = SweepSpec.from_strings(grids=["alpha=0:0.3:4"])
    with pytest.raises(ParameterError, match="unknown parameter 'beta'"):
        run_sweep("paper-ehdav", SweepSpec.from_strings(grids=["beta=0:1:2"]), workers=1)
    with pytest.raises(SweepError, match="unsupported extension '.txt'"):
        run_sweep("paper-ehdav", spec, out=tmp_path / "x.txt", workers=1)
    (tmp_path / "afile").write_text("")
    with pytest.raises(SweepError, match="is a file, so the folder cannot be created"):
        run_sweep("paper-ehdav", spec, out=tmp_path / "afile" / "x.csv", workers=1)
    with pytest.raises(SweepError, match="exclude each other"):
        run_sweep("paper-ehdav", spec, out=tmp_path / "y.csv", workers=1, resume=True, overwrite=True)
    with pytest.raises(SweepError, match="--workers"):
        run_sweep("paper-ehdav", spec, workers=0)
    with pytest.raises(SweepError, match="--chunk-size"):
        run_sweep("paper-ehdav", spec, workers=1, chunk_size=0)
    probe("alpha_again", lambda v: 1.0, columns=("alpha",))
    with pytest.raises(SweepError, match="parameter's name"):
        run_sweep("paper-ehdav", spec, ["alpha_again"], workers=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]      # nothing half-written


def test_missing_output_folders_are_created(tmp_path):
    out = tmp_path / "a" / "b" / "s.csv"
    res = run_sweep("paper-ehdav", SweepSpec.from_strings(grids=["alpha=0:0.3:4"]), ["controllability_rank"], out,
                    workers=1)
    assert res.complete and read_results(out)["controllability_rank"].tolist() == [10, 12, 12, 12]


def test_a_sweep_stopped_before_its_first_chunk_leaves_no_file(tmp_path, probe):
    def interrupted(batch):
        raise KeyboardInterrupt

    probe("ctrl_c", interrupted, batched=True, columns=("c",))
    out = tmp_path / "s.csv"
    with pytest.raises(SweepInterrupted):
        run_sweep("paper-ehdav", SweepSpec.from_strings(grids=["alpha=0:0.3:4"]), ["ctrl_c"], out, workers=1)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_existing_output_is_protected_and_checked(tmp_path, ext):
    out = tmp_path / f"s.{ext}"
    spec = SweepSpec.from_strings(grids=["alpha=0:0.3:4"])
    run_sweep("paper-ehdav", spec, ["controllability_rank"], out, workers=1)
    with pytest.raises(SweepError, match=r"already exists; resume it .*--resume, resume=True in Python"):
        run_sweep("paper-ehdav", spec, ["controllability_rank"], out, workers=1)
    with pytest.raises(SweepError, match="different sweep: design 1 has alpha = 0.1 there but 0.2"):
        run_sweep("paper-ehdav", SweepSpec.from_strings(grids=["alpha=0:0.6:4"]), ["controllability_rank"], out,
                  resume=True, workers=1)
    with pytest.raises(SweepError, match="not the same sweep"):
        run_sweep("paper-ehdav", spec, ["hover_feasible"], out, resume=True, workers=1)
    again = run_sweep("paper-ehdav", spec, ["controllability_rank"], out, resume=True, workers=1)
    assert again.n_computed == 0 and again.n_resumed == 4
    new = run_sweep("paper-ehdav", SweepSpec.from_strings(grids=["alpha=0:0.6:7"]), ["controllability_rank"], out,
                    overwrite=True, workers=1)
    assert new.n_computed == 7 and len(read_results(out)["design_id"]) == 7


_CALLS = {"chunks": 0, "ids": []}


def _interrupting(batch):
    _CALLS["chunks"] += 1
    if _CALLS["chunks"] == 3:
        raise KeyboardInterrupt
    return {"probe": batch.parameters["alpha"] * 10}


def _counting(batch):
    _CALLS["ids"].extend(batch.ids.tolist())
    return {"probe": batch.parameters["alpha"] * 10}


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_resume_after_interruption_computes_only_missing(tmp_path, probe, ext):
    spec = SweepSpec.from_strings(grids=["alpha=-0.5:0.5:8", "max_thrust=0.2e-3,0.5e-3"],
                                  samples=["arm=uniform(0.005, 0.02)"], n_samples=3, seed=1)
    assert spec.n_designs == 48
    out = tmp_path / f"sweep.{ext}"
    metrics = ["probe", "hover_feasible", "controllability_rank"]
    probe("probe", _interrupting, batched=True)
    _CALLS.update(chunks=0, ids=[])
    with pytest.raises(SweepInterrupted) as info:
        run_sweep("paper-ehdav", spec, metrics, out, workers=1, chunk_size=5)
    assert info.value.n_saved == 10 and info.value.n_designs == 48
    if ext == "csv":
        assert len(read_results(out)["design_id"]) == 10
    else:
        assert len(os.listdir(f"{out}.parts")) == 2 and not out.exists()
    probe("probe", _counting, batched=True)
    res = run_sweep("paper-ehdav", spec, metrics, out, resume=True, workers=1, chunk_size=7)
    assert sorted(_CALLS["ids"]) == list(range(10, 48))          # only the missing designs, once each
    assert (res.n_computed, res.n_resumed, res.complete) == (38, 10, True)
    data = read_results(out)
    assert data["design_id"].tolist() == list(range(48))         # each design exactly once, in order
    assert not os.path.exists(f"{out}.parts")
    reference = run_sweep("paper-ehdav", spec, metrics, workers=1).data()
    _equal(data, reference)


_KILLER = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from ionocraft.sweep import SweepSpec, register_metric, run_sweep

    @register_metric("probe", batched=True)
    def probe(batch):
        if batch.ids.max() >= 20:
            os.kill(os.getpid(), signal.SIGKILL)      # no cleanup at all, like a killed job
        return {"probe": batch.parameters["alpha"] * 10}

    spec = SweepSpec.from_strings(grids=["alpha=-0.5:0.5:8", "max_thrust=0.2e-3,0.5e-3"],
                                  samples=["arm=uniform(0.005, 0.02)"], n_samples=3, seed=1)
    run_sweep("paper-ehdav", spec, ["probe", "hover_feasible"], sys.argv[1], workers=1, chunk_size=5)
""")


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_resume_after_the_process_is_killed(tmp_path, probe, ext):
    out = tmp_path / f"killed.{ext}"
    script = tmp_path / "killer.py"
    script.write_text(_KILLER)
    proc = subprocess.run([sys.executable, str(script), str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    if ext == "csv":
        with open(out, "a") as fh:       # and a torn last line, as if killed while writing
            fh.write("20,0.21428571428")
    probe("probe", _counting, batched=True)
    _CALLS.update(ids=[])
    spec = SweepSpec.from_strings(grids=["alpha=-0.5:0.5:8", "max_thrust=0.2e-3,0.5e-3"],
                                  samples=["arm=uniform(0.005, 0.02)"], n_samples=3, seed=1)
    res = run_sweep("paper-ehdav", spec, ["probe", "hover_feasible"], out, resume=True, workers=1)
    assert sorted(_CALLS["ids"]) == list(range(20, 48)) and res.n_resumed == 20
    data = read_results(out)
    assert data["design_id"].tolist() == list(range(48))
    _equal(data, run_sweep("paper-ehdav", spec, ["probe", "hover_feasible"], workers=1).data())


def _die_once(batch):
    marker = os.environ["IONOCRAFT_TEST_MARKER"]
    if batch.ids.max() >= 30 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)                      # the worker process dies
    return {"probe": batch.parameters["alpha"] * 10}


@pytest.mark.slow
def test_process_pool_equals_serial_and_survives_a_killed_worker(tmp_path, probe, monkeypatch):
    monkeypatch.setenv("IONOCRAFT_TEST_MARKER", str(tmp_path / "died"))
    probe("probe", _die_once, batched=True)
    spec = _spec(n_samples=4)
    metrics = ["probe", *METRICS]
    (tmp_path / "died").touch()           # not in this process
    serial = run_sweep("paper-ehdav", spec, metrics, workers=1, chunk_size=6).data()
    os.unlink(tmp_path / "died")
    res = run_sweep("paper-ehdav", spec, metrics, tmp_path / "pool.parquet", workers=2, chunk_size=6)
    assert res.backend == "processes (2)" and res.complete
    assert (tmp_path / "died").exists()            # a worker did die, and its chunk was redone
    _equal(read_results(tmp_path / "pool.parquet"), serial)


def test_dask_cluster_equals_single_process(tmp_path, probe):
    distributed = pytest.importorskip("distributed")
    probe("probe", _counting, batched=True)
    spec = _spec(n_samples=4)
    metrics = ["probe", *METRICS]
    serial = run_sweep("paper-ehdav", spec, metrics, workers=1).data()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = run_sweep("paper-ehdav", spec, metrics, tmp_path / "dask.csv", client=client, chunk_size=5)
        assert res.backend.startswith("dask") and res.complete
        _equal(read_results(tmp_path / "dask.csv"), serial)
        mem = run_sweep("paper-ehdav", spec, metrics, scheduler=cluster.scheduler_address, chunk_size=9)
        _equal(mem.data(), serial)
        with pytest.raises(SweepError, match="brings its own workers"):
            run_sweep("paper-ehdav", spec, metrics, client=client, workers=2)


def test_distinct_hover_linearizations_are_the_linearization():
    """DesignBatch.hover_linearization (each distinct system once) expands to batch_jacobians of every design."""
    from ionocraft.model.linearization import batch_jacobians
    from ionocraft.sweep.metrics import DesignBatch

    spec = SweepSpec.from_strings(grids=["alpha=-0.4,0,0.3", "max_thrust=0.1e-3,0.2e-3,0.5e-3", "arm=0.008,0.012"])
    ids = np.arange(spec.n_designs)
    batch = DesignBatch(load_vehicle("paper-ehdav"), spec.parameter_names, spec.design_values(ids), ids)
    a_d, _, index = batch.hover_linearization
    feasible = batch.hover.feasible
    assert np.array_equal(index >= 0, feasible) and a_d.shape[0] == 6 < feasible.sum()
    thrust = np.where(feasible[:, None], batch.hover.thrust, 0.0)
    a_all, b_all = batch_jacobians(batch.vehicles, thrust)
    a, b = batch.linearization
    assert np.array_equal(a[feasible], a_all[feasible]) and np.array_equal(b[feasible], b_all[feasible])
    assert np.all(np.isnan(a[~feasible])) and np.all(np.isnan(b[~feasible]))
    sub = batch.subset([1, 4, 5])
    assert np.array_equal(sub.hover_linearization[2], index[[1, 4, 5]])


def test_parquet_parts_out_of_order_or_repeated_finalize_sorted_once(tmp_path):
    """Parts arrive in any order; a design in two parts (a resumed run that computed it again) is kept once."""
    from ionocraft.sweep.engine import _schema
    from ionocraft.sweep.metrics import resolve_metrics
    from ionocraft.sweep.storage import SweepStore

    spec = SweepSpec.from_strings(grids=["alpha=0.1:0.5:9"])
    schema = _schema(spec, resolve_metrics(["thrust_to_weight"]))

    def chunk(ids, value):
        ids = np.asarray(ids)
        return {"design_id": ids, "values": spec.design_values(ids), "columns": {"thrust_to_weight": np.full(ids.size, value)},
                "status": ["ok" if i % 3 else "failed: x" for i in ids]}

    for parts, expect in (([[6, 7, 8], [0, 1, 2], [3, 4, 5]], [1, 1, 1, 2, 2, 2, 0, 0, 0]),
                          ([[3, 4, 5, 6], [0, 1, 2, 3], [6, 7, 8]], [1, 1, 1, 0, 0, 0, 0, 2, 2])):
        path = tmp_path / f"out{len(expect)}{parts[0][0]}.parquet"
        store = SweepStore(path, schema, spec, resume=False, overwrite=False)
        for k, ids in enumerate(parts):
            store.write(chunk(ids, float(k)))
        store.close()
        n_failed = store.finalize()
        data = read_results(path)
        assert data["design_id"].tolist() == list(range(9))
        assert n_failed == 3 == sum(1 for s in data["status"] if s != "ok")
        if parts[0][0] == 6:
            assert data["thrust_to_weight"].tolist() == [1, 1, 1, 2, 2, 2, 0, 0, 0]


_HEAP_PROBE = textwrap.dedent("""
    import sys
    import numpy as np
    {setup}
    def in_heap(a):
        addr = a.ctypes.data
        for line in open("/proc/self/maps"):
            if line.rstrip().endswith("[heap]"):
                lo, hi = (int(x, 16) for x in line.split()[0].split("-"))
                if lo <= addr < hi:
                    return True
        return False
    print(in_heap(np.ones(1 << 20)))          # an 8 MB array: the heap, or pages of its own
""")


@pytest.mark.skipif(not (sys.platform.startswith("linux") and os.path.exists("/proc/self/maps")
                         and os.confstr("CS_GNU_LIBC_VERSION")), reason="glibc's malloc on Linux")
def test_the_allocator_keeps_freed_arrays_in_our_processes():
    """tune_allocator (the CLI's process, each sweep worker): arrays up to 32 MB come from the heap, so a
    chunk reuses the memory the last one freed instead of faulting in fresh pages (sweep chunks ~25 %
    faster); a process that did not call it (a library user's) keeps glibc's defaults."""
    def probe(setup):
        out = subprocess.run([sys.executable, "-c", _HEAP_PROBE.format(setup=setup)], capture_output=True, text=True,
                             check=True)
        return out.stdout.split()

    assert probe("") == ["False"]
    assert probe("from ionocraft.io.allocator import tune_allocator; print(tune_allocator(), tune_allocator())") \
        == ["True", "True", "True"]
    # a sweep worker tunes its process when it starts
    worker = ("from ionocraft.model.vehicle import load_vehicle; from ionocraft.sweep import SweepSpec, executors; "
              "from ionocraft.sweep.metrics import resolve_metrics; "
              "executors._init_worker(executors.pack_sweep(load_vehicle('paper-ehdav'), "
              "SweepSpec.from_strings(grids=['alpha=0:0.5:3']), resolve_metrics(['hover_feasible']), 'paper'))")
    assert probe(worker) == ["True"]


def test_the_time_estimate_probes_a_spread_of_designs_whatever_the_grid_order(probe, monkeypatch):
    """Issue 28 item 4: designs cost 2 ms where alpha > 0, nothing elsewhere.  The first designs of
    the alpha-major order all have alpha = -0.5 (estimate ~0 s); a spread gives ~40 s either way."""
    import time

    import ionocraft.sweep.engine as engine

    def costly(batch):
        alpha = batch.parameters["alpha"]
        time.sleep(2e-3 * int(np.sum(alpha > 0)))
        return {"costly": alpha}

    probe("costly", costly, batched=True)
    estimates = {}

    class Estimated(Exception):
        pass

    def capture(what, seconds=None, **kwargs):
        if seconds is None:
            return None
        estimates[order] = seconds
        raise Estimated

    monkeypatch.setattr(engine, "check_work", capture)
    grids = ["alpha=-0.5:0.5:200", "max_thrust=0.1e-3:0.6e-3:200"]
    for order in ("alpha first", "max_thrust first"):
        with pytest.raises(Estimated):
            run_sweep("paper-ehdav", SweepSpec.from_strings(grids=grids), ["costly"], workers=1)
        grids = grids[::-1]
    expected = 2e-3 * 40_000 / 2
    a, b = estimates.values()
    assert abs(a - b) < 0.2 * max(a, b), estimates
    assert 0.6 * expected < a < 1.6 * expected and 0.6 * expected < b < 1.6 * expected, estimates


def test_probe_ids_are_a_spread_of_distinct_designs():
    from ionocraft.sweep.engine import probe_ids

    queue = np.arange(10, 100_010)
    probes = probe_ids(queue, (16, 16, 128))
    assert [p.size for p in probes] == [16, 16, 128]
    ids = np.concatenate(probes)
    assert np.unique(ids).size == 160 and np.isin(ids, queue).all()
    for p in probes:        # every probe samples the whole queue
        assert p.min() < queue[len(queue) // 4] and p.max() > queue[3 * len(queue) // 4]
    assert [p.tolist() for p in probe_ids(queue, (16, 16, 128))] == [p.tolist() for p in probes]
    assert [p.size for p in probe_ids(np.arange(40), (16, 16, 128))] == [16, 16]


def test_a_dask_task_in_batches_equals_one_evaluation(monkeypatch):
    """A Dask task evaluates its chunk in DASK_BATCH batches (checking between them that it is still wanted),
    with the allocator tuned once per worker process: the same rows as one evaluation of the chunk."""
    from ionocraft.sweep import executors

    spec = _spec(n_samples=4)
    payload = executors.pack_sweep(load_vehicle("paper-ehdav"), spec, resolve_metrics(METRICS), "paper")
    ids = np.arange(spec.n_designs)
    checks = []
    monkeypatch.setattr(executors, "DASK_BATCH", 7)
    monkeypatch.setattr(executors, "DASK_FIRST_BATCH", 7)
    monkeypatch.setattr(executors, "_dask_still_wanted", lambda: (lambda: checks.append(1) or True))
    tuned = []
    monkeypatch.setattr(executors, "tune_allocator", lambda: tuned.append(1))
    monkeypatch.setattr(executors, "_DASK_WORKER", {"prepared": False})
    whole = executors.evaluate_chunk(payload, ids)
    parts = executors._dask_chunk(payload, ids)
    executors._dask_chunk(payload, ids[:3])
    assert len(checks) == -(-ids.size // 7) - 1 and tuned == [1]
    assert np.array_equal(parts["design_id"], whole["design_id"]) and parts["status"] == whole["status"]
    for k, v in whole["columns"].items():
        assert np.array_equal(parts["columns"][k], v, equal_nan=True)
