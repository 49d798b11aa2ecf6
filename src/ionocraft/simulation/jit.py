"""How the simulation kernel is compiled: numba's decorators, the sources' tag, the rebuilding of call trees.

* :func:`_inline` (numba's inlining of the IR: the batched blocks' helpers)
  and :func:`_scalar` (a function of its own, without wrappers, that LLVM
  inlines: the model's right-hand side, the law's scalar arithmetic, every
  helper of a one-vehicle variant);
* :func:`_compiled_sources_tag`: the cached functions' names carry a hash of
  the sources they compile, so an edited law or model never runs as its old
  compiled code;
* :func:`_rebuilt`: a function's whole call tree from its one source under
  another compilation (or none: the interpreted kernel);
* the process's LLVM options (:data:`LLVM_MEMORY_CHECKS`) and the
  optimization level (:data:`KERNEL_OPT`);
* :func:`_load_cached_without_refresh`: numba's cache loads a compiled
  function without first importing every lowering registry (0.4-0.5 s of
  a cached ``ionocraft simulate``).

The math they compile is :mod:`ionocraft.simulation.loop`; the choice of
what to compile when is :mod:`ionocraft.simulation.kernel`.
"""

from __future__ import annotations

import hashlib
import os
import types
from contextlib import contextmanager
from pathlib import Path

import llvmlite.binding
import numba
from numba.core import caching
from numba.core.runtime import rtsys

from ..io.cache import package_sources


def _compiled_sources_tag():
    """A short hash of the sources the kernel compiles besides this file.

    numba's cache checks only the file of a cached function: an edited
    control law or model would otherwise run as its old compiled code.  The
    tag is part of the cached functions' names, so a change of any of these
    files compiles the kernel anew.
    """
    digest = hashlib.sha256()
    for path in package_sources("control/law.py", "control/allocation.py", "model/dynamics.py", "model/airframe.py",
                                "model/thruster.py", "model/states.py", "model/environment.py", "simulation/jit.py"):
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()[:10]


_TAG = _compiled_sources_tag()


def _named(fn, name):
    """`fn` renamed to `name` plus the sources' tag (numba keeps one cache index per name)."""
    fn.__name__ = fn.__qualname__ = f"{name}_{_TAG}"
    return fn


#: LLVM's run-time alias checks allowed per vectorized loop (LLVM's default: 8).  Every array of the
#: kernel is made inside it, but LLVM cannot prove that two of them do not overlap, so a loop over the
#: block's vehicles that reads and writes many rows vectorizes only behind run-time checks that they do
#: not; with the default the model and trigonometry loops stayed scalar (15.3 M vehicle-steps/s; 21.4 M
#: vectorized, ``benchmarks/bench_simulate.py``).  A loop whose rows did overlap would run its scalar
#: version: the semantics are LLVM's either way, and so are the bits (no fast-math: a vector operation
#: rounds as the scalar one).  The setting is the process's LLVM's; it only widens what may vectorize.
LLVM_MEMORY_CHECKS = 1024
llvmlite.binding.set_option("", f"-runtime-memory-check-threshold={LLVM_MEMORY_CHECKS}")
llvmlite.binding.set_option("", f"-vectorize-memory-check-threshold={LLVM_MEMORY_CHECKS}")

_inline = numba.njit(inline="always", cache=True)


class _CompiledCallersOnly(numba.core.registry.CPUDispatcher):
    """A numba dispatcher for compiled callers only: made without a CPython or C wrapper.

    numba lowers and optimizes both wrappers for every function it
    compiles, though a helper that LLVM inlines into the kernel never runs
    them: 1.3 s of the 6.4 s that a one-vehicle variant took to compile
    (first Monte Carlo after install).  Without a wrapper there is nothing
    that Python could call (numba would jump to address 0), so a call from
    Python raises instead; the interpreted kernel calls the helpers' Python
    copies (:func:`_rebuilt`).
    """

    def __call__(self, *args, **kwargs):
        raise TypeError(f"{self.py_func.__qualname__} is compiled for calls from compiled code only "
                        "(no CPython wrapper); call its py_func from Python")


def _scalar(fn):
    """`fn` compiled as a function of its own that LLVM inlines into its compiled callers (no wrappers).

    For the scalar helpers (no arrays: the model's right-hand side, the
    law's per-vehicle arithmetic), and for all helpers of the one-vehicle
    variants: compiled once each, instead of numba's inlining of their IR at
    every call site (numba deep-copies a callee's IR per call and per level
    of nesting, most of a batched variant's compile time); the loops over
    vehicles vectorize the same.  A :class:`_CompiledCallersOnly`.
    """
    return _CompiledCallersOnly(py_func=fn, locals={}, targetoptions={
        "nopython": True, "boundscheck": None, "forceinline": True, "error_model": "numpy",
        "no_cpython_wrapper": True, "no_cfunc_wrapper": True})


def _called(fn):
    """`fn` compiled as a function of its own that its compiled callers call (not inlined; no wrappers).

    For large per-block work whose loops do not vectorize, called once per
    block and control evaluation (the compiled wrench laws): numba's inlining
    of their IR into a batched variant took 47 s of CPU to compile here, a
    call costs nothing beside their work.  A :class:`_CompiledCallersOnly`.
    """
    return _CompiledCallersOnly(py_func=fn, locals={}, targetoptions={
        "nopython": True, "boundscheck": None, "error_model": "numpy",
        "no_cpython_wrapper": True, "no_cfunc_wrapper": True})


def _is_compiled(value):
    return isinstance(value, numba.core.registry.CPUDispatcher)


def _referenced_names(code):
    """Global names that a code object (and the code objects nested in it) reads."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _referenced_names(const)
    return names


def _rebuilt(fn, make, memo):
    """A copy of `fn` whose compiled helpers are rebuilt from their sources by `make`, recursively.

    `fn` is a Python function or a numba dispatcher; every dispatcher it
    reads (a global or a closure cell) is replaced by ``make(copy)``, where
    ``copy`` is the helper's Python function rebuilt the same way, so the
    whole call tree is the one source under another compilation:
    ``make=None`` leaves the copies as Python (the interpreted kernel), a
    decorator such as ``numba.njit(forceinline=True)`` compiles them with
    other options.  The copy of `fn` itself is returned undecorated; `memo`
    maps the helpers already rebuilt.
    """
    py = fn.py_func if _is_compiled(fn) else fn
    if id(py) in memo:
        return memo[id(py)][1]

    def swap(value):
        if not _is_compiled(value):
            return value
        copy = _rebuilt(value, make, memo)
        if make is None:
            return copy
        # one compiled helper per source function (and per memo): a helper that several functions call,
        # or that several kernel variants share (the model, the trigonometry), is compiled once
        key = id(value.py_func)
        if len(memo[key]) == 2:
            memo[key] = (*memo[key], make(copy))
        return memo[key][2]

    namespace = dict(py.__globals__)
    for name in _referenced_names(py.__code__) & namespace.keys():
        namespace[name] = swap(namespace[name])
    closure = None if py.__closure__ is None else tuple(types.CellType(swap(cell.cell_contents))
                                                        for cell in py.__closure__)
    copy = types.FunctionType(py.__code__, namespace, py.__name__, py.__defaults__, closure)
    copy.__qualname__, copy.__doc__ = py.__qualname__, py.__doc__
    memo[id(py)] = (py, copy)       # py kept alive: its id stays its own while the memo lives
    return copy



#: LLVM optimization level of the kernel's compilation: level 2 runs the same vectorized code as numba's
#: default 3 here (13.1 M vehicle-steps/s both) and compiles the batched variant in 6.7 s instead of 8.9
#: (``benchmarks/bench_cli.py``); a NUMBA_OPT set by the user wins.
KERNEL_OPT = 2


@contextmanager
def _compile_options():
    """numba's optimization level :data:`KERNEL_OPT` while the kernel compiles (unless NUMBA_OPT is set)."""
    if "NUMBA_OPT" in os.environ:
        yield
        return
    old = numba.config.OPT
    numba.config.OPT = type(old)(KERNEL_OPT)
    try:
        yield
    finally:
        numba.config.OPT = old




def _load_cached_without_refresh():
    """Make numba's cache load compiled code without refreshing the target context first (once per process).

    numba's ``Cache.load_overload`` calls ``target_context.refresh()`` before
    it reads a cached function: that imports and installs every lowering
    registry (``numba.np.npyimpl``, ``arraymath``, which imports
    ``scipy.linalg`` to check for BLAS, ``linalg``, ...), which lowering (a
    compilation) needs and loading machine code does not.  A cached
    ``ionocraft simulate --n 10000 --duration 2`` spent 0.4-0.5 s of its
    2.2-3.2 s there (issue 31 item 4, whole processes alternated).  The
    loaded code needs only numba's runtime (NRT), initialized here as
    ``refresh`` would; a compilation refreshes the contexts itself
    (``CompilerBase``), so code compiled later in the process is unchanged.
    Where numba's cache has not this shape (another numba version) nothing
    is changed.  Returns whether the loader is in place.
    """
    cache = caching.Cache
    if getattr(cache.load_overload, "_without_refresh", False):
        return True
    if not (callable(getattr(cache, "_load_overload", None))
            and callable(getattr(cache, "_guard_against_spurious_io_errors", None))):
        return False

    def load_overload(self, sig, target_context):
        rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)
        return None                     # the guard swallowed an I/O error: not cached (as numba's)

    load_overload._without_refresh = True
    load_overload.__doc__ = cache.load_overload.__doc__
    cache.load_overload = load_overload
    return True


_load_cached_without_refresh()
