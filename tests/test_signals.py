"""A run that is stopped leaves nothing behind (issue 33), in real subprocesses.

* SIGINT, SIGTERM and SIGHUP to ``sweep`` and ``simulate``: the same one line
  as Ctrl-C, exit 128 + the signal, stopped within a few seconds; the sweep's
  file holds each saved design once and ``--resume`` completes it, computing
  only the rest;
* SIGKILL to a sweep running on worker processes: none of them is alive 5 s
  later (they watch a pipe from their parent and, on Linux, ask for a
  parent-death signal);
* the same kill on a local Dask cluster (a scheduler and two workers started
  here): no task of the dead client is left on it.
"""

from __future__ import annotations

import csv
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGHUP") or sys.platform == "win32", reason="POSIX signals")

SRC = str(Path(__file__).resolve().parents[1] / "src")
SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGHUP]
#: Seconds a stopped command may take to exit (the promise is one second; a loaded CI machine gets slack).
STOP_SECONDS = 3.0
#: A sweep of about 4 s on two workers: enough chunks to be stopped in the middle.
SWEEP = ["sweep", "paper-ehdav", "--grid", "alpha=-0.5:0.5:30", "--grid", "max_thrust=0.1e-3:0.6e-3:30",
         "--metrics", "closed_loop", "--workers", "2", "--chunk-size", "30", "--no-progress"]
N_DESIGNS = 900
SAVED = re.compile(r"^ionocraft sweep: interrupted: (\d+) of (\d+) designs are saved in (.+); run the same "
                   r"command with --resume to compute only the rest$")


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else SRC
    return env


def _start(args, cwd):
    """``python -m ionocraft ARGS`` in its own session (a signal to it reaches nothing of the test)."""
    out = open(Path(cwd) / "stdout.txt", "w")
    err = open(Path(cwd) / "stderr.txt", "w")
    proc = subprocess.Popen([sys.executable, "-m", "ionocraft", *args], cwd=cwd, stdout=out, stderr=err,
                            env=_env(), start_new_session=True)
    proc.files = (out, err)
    return proc


def _finish(proc, timeout=120):
    try:
        proc.wait(timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for fh in proc.files:
            fh.close()
    cwd = Path(proc.files[0].name).parent
    return proc.returncode, (cwd / "stdout.txt").read_text(), (cwd / "stderr.txt").read_text()


def _stop(proc, signum):
    """Send `signum`; the exit status, stdout, stderr and the seconds it took to exit.

    SIGINT and SIGHUP go to the whole process group, as a terminal sends them (Ctrl-C, a closed
    window), workers and their server included; SIGTERM to the command only, as ``kill`` and
    ``timeout`` do.
    """
    t0 = time.monotonic()
    if signum in (signal.SIGINT, signal.SIGHUP):
        os.killpg(proc.pid, signum)
    else:
        os.kill(proc.pid, signum)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        pass
    took = time.monotonic() - t0
    code, out, err = _finish(proc)
    return code, out, err, took


def _rows(path):
    """Design ids in a sweep's CSV as it stands (a torn last line left out)."""
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        return []
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = [line for line in text.splitlines() if line and not line.startswith("#")]
    return [int(row[0]) for row in csv.reader(lines[1:])]


def _wait_for(predicate, timeout, what, proc=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the command ended (exit {proc.returncode}) before {what}")
        time.sleep(0.05)
    raise AssertionError(f"not within {timeout} s: {what}")


def _sigint_default():
    return signal.getsignal(signal.SIGINT) != signal.SIG_IGN


# --------------------------------------------------------------------------- processes

def _processes():
    """pid -> (parent pid, start time) of every live process (zombies left out)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        found = {}
        for p in psutil.process_iter(["ppid", "create_time", "status"]):
            if p.info["status"] != psutil.STATUS_ZOMBIE:
                found[p.pid] = (p.info["ppid"], p.info["create_time"])
        return found
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()
        if fields[0] != "Z":
            found[int(entry)] = (int(fields[1]), fields[19])
    return found


def _descendants(pid):
    """The live descendants of `pid`: {pid: start time}."""
    procs = _processes()
    children = {}
    for p, (ppid, _) in procs.items():
        children.setdefault(ppid, []).append(p)
    out, todo = {}, [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out[child] = procs[child][1]
            todo.append(child)
    return out


def _alive(known):
    """Those of `known` ({pid: start time}) still running (the same processes: start times compared)."""
    procs = _processes()
    return {p: t for p, t in known.items() if p in procs and procs[p][1] == t}


def _can_list_processes():
    try:
        import psutil  # noqa: F401
    except ImportError:
        return os.path.isdir("/proc")
    return True


needs_proc = pytest.mark.skipif(not _can_list_processes(), reason="needs psutil or /proc to list processes")


# --------------------------------------------------------------------------- in this process

main_thread_only = pytest.mark.skipif(threading.current_thread() is not threading.main_thread(),
                                      reason="signal handlers are set in the main thread only")


@main_thread_only
def test_sigterm_and_sighup_raise_an_interrupt_with_their_number_and_the_handlers_are_restored():
    from ionocraft.io.signals import Interrupted, exit_status, handling

    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGHUP)}
    for signum, status in ((signal.SIGTERM, 143), (signal.SIGHUP, 129)):
        with pytest.raises(KeyboardInterrupt) as info, handling():
            os.kill(os.getpid(), signum)
            time.sleep(1.0)              # the handler runs here, long before the watchdog's grace
        assert isinstance(info.value, Interrupted) and info.value.signum == signum
        assert exit_status(info.value) == status
    assert {s: signal.getsignal(s) for s in before} == before
    with handling():
        pass
    assert exit_status(KeyboardInterrupt()) == 130        # no signal taken: Ctrl-C


@main_thread_only
def test_a_stop_waits_for_the_end_of_a_critical_block_and_an_ignored_signal_stays_ignored():
    from ionocraft.io.signals import Interrupted, critical, handling

    done = []
    with pytest.raises(Interrupted), handling():
        with critical():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            done.append("the block ran to its end")
        done.append("not reached")
    assert done == ["the block ran to its end"]
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with handling():
            os.kill(os.getpid(), signal.SIGHUP)      # nohup: still ignored
            time.sleep(0.05)
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, old)


@main_thread_only
def test_a_stop_raised_inside_a_callback_is_not_lost():
    """Python only prints an exception raised in a ctypes callback: the stop is asked again."""
    import ctypes

    from ionocraft.io.signals import Interrupted, handling

    @ctypes.CFUNCTYPE(None)
    def callback():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):            # the handler runs in here: its exception cannot leave a callback
            time.sleep(0.001)

    with pytest.raises(Interrupted) as info, handling():
        callback()
        time.sleep(1.0)
    assert info.value.signum == signal.SIGTERM


# --------------------------------------------------------------------------- sweep

@pytest.mark.slow
@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_a_signal_stops_a_sweep_like_ctrl_c_and_resume_completes_it(tmp_path, signum):
    if signum == signal.SIGINT and not _sigint_default():
        pytest.skip("SIGINT is ignored by this test process (and so by its children)")
    out = tmp_path / "designs.csv"
    proc = _start([*SWEEP, "--out", str(out)], tmp_path)
    # the probes are computed first (48 designs here): stop once the workers have saved chunks too
    _wait_for(lambda: len(_rows(out)) >= 48 + 60, 90, "chunks from the workers are saved", proc)
    workers = _descendants(proc.pid)
    code, _, err, took = _stop(proc, signum)
    assert code == 128 + signum, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    m = SAVED.match(lines[0])
    assert m, err
    assert int(m.group(2)) == N_DESIGNS and m.group(3) == str(out)
    assert took < STOP_SECONDS, f"took {took:.2f} s to stop"
    print(f"sweep stopped by {signal.Signals(signum).name} in {took:.2f} s")
    saved = _rows(out)
    assert len(saved) == len(set(saved)) == int(m.group(1)), "each saved design once, as many as the line says"
    assert out.read_text().endswith("\n"), "no half-written line"
    _wait_for(lambda: not _alive(workers), 5, "the worker processes exit")

    resumed = _start([*SWEEP, "--out", str(out), "--resume"], tmp_path)
    code, text, err = _finish(resumed)
    assert code == 0, err
    m2 = re.search(r"wrote .*: (\d+) designs \((\d+) computed now, (\d+) already there", text)
    assert m2, text
    assert (int(m2.group(1)), int(m2.group(3))) == (N_DESIGNS, len(saved))
    assert int(m2.group(2)) == N_DESIGNS - len(saved), "only the missing designs are computed"
    assert _rows(out) == list(range(N_DESIGNS)), "every design exactly once"


@pytest.mark.slow
@needs_proc
def test_the_workers_of_a_killed_sweep_exit_by_themselves(tmp_path):
    out = tmp_path / "designs.csv"
    proc = _start([*SWEEP, "--out", str(out)], tmp_path)
    _wait_for(lambda: len(_rows(out)) >= 48 + 60, 90, "chunks from the workers are saved", proc)
    family = _descendants(proc.pid)
    # the forkserver, its two workers and the resource tracker
    assert len(family) >= 3, family
    os.kill(proc.pid, signal.SIGKILL)
    _finish(proc)
    t0 = time.monotonic()
    _wait_for(lambda: not _alive(family), 5, f"the processes {sorted(_alive(family))} of the killed sweep exit")
    gone = time.monotonic() - t0
    assert gone < 5
    print(f"{len(family)} processes of the killed sweep gone {gone:.2f} s after the SIGKILL")
    saved = _rows(out)
    assert len(saved) == len(set(saved)) >= 48


# --------------------------------------------------------------------------- simulate

#: About 25 s of simulation (2000 vehicles, 50 s), stopped after a few; records thinned to keep memory small.
SIMULATE = ["simulate", "paper-ehdav", "--scenario", "position-step", "--duration", "50", "--n", "2000",
            "--record-every", "100"]


@pytest.mark.slow
@pytest.mark.parametrize("signum, progress", [(signal.SIGINT, "--progress"), (signal.SIGTERM, "--no-progress"),
                                              (signal.SIGHUP, "--progress")],
                         ids=["SIGINT", "SIGTERM-in-one-kernel-call", "SIGHUP"])
def test_a_signal_stops_a_simulation_like_ctrl_c(tmp_path, signum, progress):
    """--no-progress runs the whole simulation in one compiled call: the watchdog stops it."""
    if signum == signal.SIGINT and not _sigint_default():
        pytest.skip("SIGINT is ignored by this test process (and so by its children)")
    summary = tmp_path / "summary.csv"
    proc = _start([*SIMULATE, progress, "--summary-csv", str(summary)], tmp_path)
    err_file = tmp_path / "stderr.txt"
    if progress == "--progress":
        _wait_for(lambda: "simulating" in err_file.read_text(), 60, "the simulation runs", proc)
    else:
        time.sleep(3.0)                # the kernels are compiled or loaded from the cache, the run starts
        assert proc.poll() is None
    code, _, err, took = _stop(proc, signum)
    assert code == 128 + signum, err
    assert err.strip().splitlines()[-1] == "ionocraft simulate: interrupted", err
    assert took < STOP_SECONDS, f"took {took:.2f} s to stop"
    print(f"simulate ({progress}) stopped by {signal.Signals(signum).name} in {took:.2f} s")
    assert not summary.exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".ionocraft-")], "no temporary file left"


# --------------------------------------------------------------------------- dask

def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and two single-threaded workers on 127.0.0.1, in their own processes: its address."""
    pytest.importorskip("distributed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = open(tmp_path / "cluster.log", "w")
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", str(port), "--dashboard-address", ":0", "--no-show"],
                              stdout=logs, stderr=logs, env=_env(), start_new_session=True)]
    try:
        for _ in range(2):
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address,
                                           "--nthreads", "1", "--nworkers", "1", "--no-nanny",
                                           "--dashboard-address", ":0", "--local-directory", str(tmp_path)],
                                          stdout=logs, stderr=logs, env=_env(), start_new_session=True))
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(2)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        logs.close()


def _cluster_tasks(client):
    """(tasks the scheduler holds, tasks executing on the workers) of every client but `client`."""
    def held(dask_scheduler):
        return len(dask_scheduler.tasks)

    def executing(dask_worker):
        return len(getattr(dask_worker.state, "executing", ()) or ())

    return client.run_on_scheduler(held), sum(client.run(executing).values())


@pytest.mark.slow
def test_a_killed_client_leaves_no_task_on_a_dask_cluster_and_another_resumes(tmp_path, dask_cluster):
    """A chunk of 8000 designs (about 6 s): the task running it when its client dies stops at its next batch."""
    from distributed import Client

    out = tmp_path / "designs.csv"
    n_designs = 90 * 90
    args = ["sweep", "paper-ehdav", "--grid", "alpha=-0.5:0.5:90", "--grid", "max_thrust=0.1e-3:0.6e-3:90",
            "--metrics", "closed_loop", "--no-progress", "--scheduler", dask_cluster, "--out", str(out)]
    proc = _start([*args, "--chunk-size", "8000"], tmp_path)
    with Client(dask_cluster, timeout="30s") as watcher:
        _wait_for(lambda: len(_rows(out)) >= 48 and _cluster_tasks(watcher)[1] >= 1, 90,
                  "the probes are saved and a worker runs the big chunk", proc)
        time.sleep(0.3)
        assert _cluster_tasks(watcher)[1] >= 1
        os.kill(proc.pid, signal.SIGKILL)
        _finish(proc)
        t0 = time.monotonic()
        # the scheduler sees the client's connection close and releases its futures; the running task
        # stops at its next batch of designs instead of going on for seconds
        _wait_for(lambda: _cluster_tasks(watcher) == (0, 0), 3, "no task of the dead client is left")
        print(f"no task left on the cluster {time.monotonic() - t0:.2f} s after the client was killed")
    saved = _rows(out)
    assert len(saved) == len(set(saved)) >= 48
    resumed = _start([*args, "--chunk-size", "500", "--resume"], tmp_path)
    code, text, err = _finish(resumed)
    assert code == 0, err
    assert f"{n_designs - len(saved)} computed now, {len(saved)} already there" in text
    assert _rows(out) == list(range(n_designs))


# --------------------------------------------------------------------------- issue 28: a Ctrl-C nothing swallows

def _lines(text):
    """The lines of stderr but the progress bar's."""
    return [line for line in text.replace("\r", "\n").splitlines() if line.strip() and not line.startswith("simulating")]


@pytest.mark.slow
def test_ctrl_c_stops_an_mpc_run_although_osqp_takes_sigint_during_its_solves(tmp_path):
    """OSQP replaces the SIGINT handler while it solves (about 2/3 of an MPC run's time), ends the solve as
    "interrupted" and prints "Solver interrupted": the run went on and wrote its CSV, exit 0 (issue 28)."""
    if not _sigint_default():
        pytest.skip("SIGINT is ignored by this test process (and so by its children)")
    csv_path = tmp_path / "mpc.csv"
    proc = _start(["simulate", "paper-ehdav", "--scenario", "yaw-step", "--controller", "mpc", "--duration", "30",
                   "--progress", "--csv", str(csv_path)], tmp_path)
    err_file = tmp_path / "stderr.txt"
    _wait_for(lambda: "simulating" in err_file.read_text(), 60, "the simulation runs", proc)
    time.sleep(1.0)                    # in the middle of the QPs (a run of about a minute)
    code, out, err, took = _stop(proc, signal.SIGINT)
    assert code == 130, err
    assert _lines(err) == ["ionocraft simulate: interrupted"], err
    assert out == "", "nothing on stdout (OSQP's 'Solver interrupted' left out)"
    assert took < STOP_SECONDS, f"took {took:.2f} s to stop"
    print(f"MPC run stopped by SIGINT in {took:.2f} s")
    assert not csv_path.exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".ionocraft-")], "no temporary file left"


#: ``ionocraft ARGS`` as Python's ``main(ARGS)``: no watchdog ends the process, the main thread must take the stop
IN_PYTHON = "import sys; from ionocraft.cli import main; sys.exit(main(sys.argv[1:]))"


@pytest.mark.slow
@pytest.mark.parametrize("how, progress", [("console", "--progress"), ("main", "--no-progress")],
                         ids=["console-script-progress-chunks", "main-in-python-one-kernel-call"])
def test_a_large_monte_carlo_stops_at_once(tmp_path, how, progress):
    """The kernel runs in pieces of about 0.1 s, so the main thread takes the signal at once, also where no
    watchdog would end the process for it (``main(argv)`` called from Python: the 13-37 s of issue 28).

    60,000 vehicles for 20 s: in one kernel call (--no-progress) or in 50 progress chunks of a few seconds
    each, stopped a few seconds into the kernel."""
    if not _sigint_default():
        pytest.skip("SIGINT is ignored by this test process (and so by its children)")
    summary = tmp_path / "summary.csv"
    args = ["simulate", "paper-ehdav", "--scenario", "hover-recovery", "--n", "60000", "--duration", "20",
            "--record-every", "1000", progress, "--summary-csv", str(summary)]
    if how == "console":
        proc = _start(args, tmp_path)
    else:
        out = open(tmp_path / "stdout.txt", "w")
        err = open(tmp_path / "stderr.txt", "w")
        proc = subprocess.Popen([sys.executable, "-c", IN_PYTHON, *args], cwd=tmp_path, stdout=out, stderr=err,
                                env=_env(), start_new_session=True)
        proc.files = (out, err)
    err_file = tmp_path / "stderr.txt"
    if progress == "--progress":
        _wait_for(lambda: "simulating" in err_file.read_text(), 60, "the simulation runs", proc)
        time.sleep(1.0)
    else:
        time.sleep(7.0)                 # the setup of the vehicles (about 3 s here), then the kernel
        assert proc.poll() is None
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    line_at = None
    while proc.poll() is None and time.monotonic() - t0 < 60:
        if line_at is None and "interrupted" in err_file.read_text():
            line_at = time.monotonic() - t0
        time.sleep(0.01)
    code, _, err = _finish(proc)
    took = time.monotonic() - t0
    assert code == 130, err
    assert _lines(err) == ["ionocraft simulate: interrupted"], err
    # the watchdog of the console script would print the line 0.5-0.8 s after the signal: before it here
    assert line_at is not None and line_at < 0.5, f"the line came {line_at} s after the signal"
    assert took < STOP_SECONDS, f"took {took:.2f} s to stop"
    print(f"Monte Carlo of 60,000 vehicles ({how}, {progress}): the line {line_at:.2f} s, the exit {took:.2f} s "
          "after SIGINT")
    assert not summary.exists()
