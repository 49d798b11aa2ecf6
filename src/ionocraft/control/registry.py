"""The controllers a simulation can fly, each declared once in its own module of :mod:`ionocraft.control.controllers`.

A controller is one module of that package with a module-level ``SPEC``
(a :class:`ControllerSpec`): its name, a one-line summary, what it needs
and what it cannot do, its options, and (a feedback controller) its
``make_feedback(context)``.  The registry discovers the modules (as the CLI
discovers its commands) and reads each ``SPEC`` from the module's source
(a call of ``ControllerSpec`` with literal arguments), so that listing the
controllers imports none of them: a module is imported when a run flies
it.  So the CLI's ``--controller`` choices and help, the docs' controller table,
:func:`ionocraft.simulation.simulate`'s validation and the kernel's variant
all come from these declarations, and a new controller is one new file.

Three forms of law exist:

* ``law="lqr"``: the hover LQR ``u = u_ff - K e`` of the compiled control
  law (:mod:`ionocraft.control.law`), with or without integral action and
  the constrained allocator: the kernel compiles it, per variant;
* ``law="feedback"``: a batched NumPy controller evaluated once per step from
  every vehicle's state (the module's ``make_feedback``, called with a
  :class:`~ionocraft.control.feedback.FeedbackContext`, returns a
  :class:`ionocraft.control.feedback.StepFeedback`: usually the subclass itself);
  its thrust command is the compiled law's open-loop row (the law's gain is
  zero), so the allocator, the actuation, the actuator dynamics and the thrust
  mismatch are the law's own;
* ``law="wrench"``: a law on the attitude as a rotation that gives a body
  wrench, compiled into the kernel (the module's ``make_kernel_law`` and
  ``kernel_gains``, :mod:`ionocraft.control.wrench`); its thrusts are the
  compiled law's feed-forward row, so again the allocator, the actuation and
  the actuator dynamics are the law's.  Its ``make_feedback`` is the same law
  in NumPy, the reference the compiled one is tested against.

The module imports nothing heavy: the CLI builds its parser from it.

>>> names()[:3]
('lqr', 'lqr-allocation', 'lqr-integral')
>>> get("cascaded").needs_rotation
True
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..errors import ParameterError
from . import controllers

__all__ = ["ControllerSpec", "names", "get", "specs", "choices_help", "markdown_table", "wrench_laws"]


@dataclass(frozen=True)
class ControllerSpec:
    """A controller's declaration (see the module).

    Attributes
    ----------
    name : str
        What ``simulate(controller=...)`` and ``--controller`` take.
    summary : str
        One line: what it does (the CLI's help, the docs' table).
    order : int
        Its place in listings.
    law : {'lqr', 'feedback', 'wrench'}
        The compiled hover LQR, a per-step feedback, or a compiled wrench law (see the module).
    integral : bool
        Needs an integrator state (LQR with integral action on x, y, z, yaw).
    allocate : bool
        Commands beyond the limits go through the constrained allocator.
    needs_linearization : bool
        Designed on the hover linearization (the LQR's Riccati equation, the
        MPC's prediction model): refused where it is not controllable.
    needs_rotation : bool
        Acts on the attitude as a rotation (flies any attitude, attitude maneuvers such as a flip).
    maneuvers : bool
        Flies attitude maneuvers (the ``flip`` scenario).
    sampled : bool
        Has a state advanced once per step (an integrator, a warm-started
        QP): method ``'rk4'`` (an adaptive solver would see a right-hand side
        that jumps at every step).
    hold_step : bool
        Evaluated once per step and held over it (``hold='step'``).
    own_design : bool
        Designs its own gains: ``controllers`` and ``controllable_subsystem`` do not apply.
    options : tuple of str
        The :func:`~ionocraft.simulation.simulate` keywords that belong to it (e.g. ``mpc_horizon``).
    step_seconds : float
        Estimated cost (s) per vehicle and step of the feedback (the work check).
    module : str
        The module that declares it (set by the registry).
    """

    name: str
    summary: str
    order: int = 100
    law: str = "lqr"
    integral: bool = False
    allocate: bool = False
    needs_linearization: bool = True
    needs_rotation: bool = False
    maneuvers: bool = False
    sampled: bool = False
    hold_step: bool = False
    own_design: bool = False
    options: tuple = field(default_factory=tuple)
    step_seconds: float = 0.0
    module: str = ""

    def feedback_factory(self):
        """The module's ``make_feedback`` (the module imported now), or None for the compiled LQR.

        A wrench law's is its NumPy reference (per step)."""
        if self.law not in ("feedback", "wrench"):
            return None
        return importlib.import_module(self.module).make_feedback

    def kernel_law(self):
        """The module's ``(make_kernel_law, kernel_gains)`` (imported now), for ``law="wrench"``; else None."""
        if self.law != "wrench":
            return None
        module = importlib.import_module(self.module)
        return module.make_kernel_law, module.kernel_gains

    def needs(self):
        """What it needs, in words (the docs' table)."""
        out = []
        if self.needs_linearization:
            out.append("hover linearization")
        if self.integral:
            out.append("integrator state")
        if self.allocate:
            out.append("allocator")
        if self.needs_rotation:
            out.append("a rotation (any attitude)")
        if self.sampled:
            out.append("method rk4")
        if self.hold_step:
            out.append("hold step")
        return ", ".join(out)


_SPECS = None


def specs():
    """Every controller's :class:`ControllerSpec`, in listing order (discovered once)."""
    global _SPECS
    if _SPECS is None:
        found = []
        for info in pkgutil.iter_modules(controllers.__path__):
            if not info.name.startswith("_"):
                path = Path(controllers.__path__[0]) / f"{info.name}.py"
                found.append(read_spec(path, f"{controllers.__name__}.{info.name}"))
        seen = {}
        for spec in found:
            if spec.name in seen:
                raise RuntimeError(f"controller {spec.name!r} is declared twice")
            seen[spec.name] = spec
        _SPECS = tuple(sorted(found, key=lambda s: (s.order, s.name)))
    return _SPECS


def read_spec(path, module):
    """The ``SPEC = ControllerSpec(...)`` of a controller module's source, without importing the module.

    Parameters
    ----------
    path : str or pathlib.Path
        The module's file.
    module : str
        Its dotted name (kept in the spec: imported when a run flies it).

    Returns
    -------
    ControllerSpec

    Raises
    ------
    RuntimeError
        No such assignment, or an argument that is not a literal (a defect of the module).
    """
    tree = ast.parse(Path(path).read_text(encoding="utf-8"), filename=str(path))
    known = {f.name for f in fields(ControllerSpec)} - {"module"}
    for node in tree.body:
        if (isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "SPEC" for t in node.targets)
                and isinstance(node.value, ast.Call) and getattr(node.value.func, "id", None) == "ControllerSpec"):
            kwargs = {}
            for kw in node.value.keywords:
                if kw.arg not in known:
                    raise RuntimeError(f"{path}: ControllerSpec has no field {kw.arg!r}")
                try:
                    kwargs[kw.arg] = ast.literal_eval(kw.value)
                except ValueError:
                    raise RuntimeError(f"{path}: SPEC's {kw.arg} must be a literal") from None
            if "options" in kwargs:
                kwargs["options"] = tuple(kwargs["options"])
            return ControllerSpec(**kwargs, module=module)
    raise RuntimeError(f"{path}: no SPEC = ControllerSpec(...) with literal arguments")


def names():
    """The controllers' names, in listing order."""
    return tuple(s.name for s in specs())


def wrench_laws():
    """The names of the compiled wrench laws in listing order: law number k (from 1) is entry k - 1.

    >>> wrench_laws()
    ('geometric', 'cascaded')
    """
    return tuple(s.name for s in specs() if s.law == "wrench")


def get(name):
    """The :class:`ControllerSpec` of `name`.

    Parameters
    ----------
    name : str

    Returns
    -------
    ControllerSpec

    Raises
    ------
    ionocraft.errors.ParameterError
        Unknown name (the line lists the known ones).
    """
    for spec in specs():
        if spec.name == name:
            return spec
    raise ParameterError(f"unknown controller {name!r}; controllers are: {', '.join(names())}")


def choices_help():
    """The CLI's ``--controller`` help: each controller's name and summary."""
    return "; ".join(f"{s.name}: {s.summary}" for s in specs())


def markdown_table():
    """The docs' controller table (Markdown): name, what it does, what it needs."""
    rows = ["| controller | what it does | needs |", "|---|---|---|"]
    rows += [f"| `{s.name}` | {s.summary} | {s.needs()} |" for s in specs()]
    return "\n".join(rows)
