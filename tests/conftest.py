"""Shared fixtures."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, settings

ROOT = pathlib.Path(__file__).resolve().parents[1]

# Property tests draw the same examples on every run and every machine (issue 28: the NUL character that
# test_property_override_never_crashes found once on a fresh clone, and missed on other runs): a crash a
# property test can find, it finds every time.  No example database either (a clone has none: a failure
# replayed from one would pass elsewhere).  HYPOTHESIS_PROFILE=explore draws fresh examples, for a search.
# (the cli fixture is a plain function, the same for every example: function-scoped but stateless)
_QUIET = [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
settings.register_profile("repeatable", derandomize=True, database=None, deadline=None, suppress_health_check=_QUIET)
settings.register_profile("explore", deadline=None, suppress_health_check=_QUIET)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))
EXAMPLES = ROOT / "examples"

#: The integration tests (``pytest -m "not slow"`` leaves them out while you work; ``.ci/run`` runs them all):
#: every documented command, the docs site, the notebooks, the package build, the signals in real
#: subprocesses, the rendered reports and the cold/warm cache runs.
SLOW_FILES = frozenset({"test_docs.py", "test_docs_site.py", "test_notebooks.py", "test_package.py",
                        "test_signals.py", "test_report.py", "test_cache.py"})


def pytest_collection_modifyitems(config, items):
    """Mark the tests of :data:`SLOW_FILES` ``slow`` (the others mark their own long tests)."""
    for item in items:
        if item.path.name in SLOW_FILES:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True, scope="session")
def _compiled_kernel():
    """The suite runs the compiled kernel: no interpreted first runs (their tests switch them on).

    A fresh checkout would otherwise spend up to INTERPRET_SECONDS per kernel variant interpreting before
    compiling it anyway; the interpreted path gives the same bits (test_simulation checks it).
    """
    from ionocraft.simulation import kernel

    old, kernel.INTERPRET_SECONDS = kernel.INTERPRET_SECONDS, 0.0
    yield
    kernel.INTERPRET_SECONDS = old


#: Debian's headless Chromium (``.ci/run`` installs it), for the tests that open rendered pages.
CHROMIUM = "/usr/bin/chromium"


@pytest.fixture(scope="session")
def chromium_dom():
    """``dom(path)``: the DOM headless Chromium renders for a local HTML file, after its scripts ran.

    Skips the test (with how to install it) where Chromium is not installed.
    """
    import tempfile

    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} not installed (Debian package 'chromium'; .ci/run installs it)")

    def dom(path):
        with tempfile.TemporaryDirectory(prefix="ionocraft-chromium-") as profile:
            cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                   "--disable-background-networking", "--disable-component-update", "--disable-sync",
                   f"--user-data-dir={profile}", "--dump-dom", "--virtual-time-budget=5000",
                   pathlib.Path(path).resolve().as_uri()]
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr[-2000:]
        return res.stdout

    return dom


@pytest.fixture
def hexacopter_path():
    return EXAMPLES / "hexacopter.toml"


def run_cli_process(*args, timeout=300):
    """Run the installed console entry point in a subprocess (what a user's shell does)."""
    env = dict(os.environ, PYTHONWARNINGS="ignore", MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "ionocraft.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, env=env)


def run_cli(*args, timeout=None):
    """Run ``ionocraft ARGS`` through its entry point :func:`ionocraft.cli.main`, in this process.

    Same exit status, stdout and stderr as the console script (warnings
    ignored, as with ``PYTHONWARNINGS=ignore``), without paying the start-up
    and imports of a new interpreter for each of the suite's hundred-odd
    commands; an exception that escapes ``main`` fails the test with its
    traceback.  :func:`run_cli_process` runs the real console script.
    """
    import contextlib
    import io
    import warnings

    from ionocraft.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:          # argparse: usage errors (2), --help and --version (0)
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    return subprocess.CompletedProcess(["ionocraft", *map(str, args)], code, out.getvalue(), err.getvalue())


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture
def cli_process():
    return run_cli_process
