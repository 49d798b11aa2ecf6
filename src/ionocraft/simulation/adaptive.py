"""The adaptive path's closed loop: the kernel's law and model as a right-hand side for SciPy's solver.

:func:`adaptive_functions` compiles ``closed_loop_rhs`` (the closed-loop
state derivative of N vehicles, the control evaluated at the states) and
``closed_loop_thrust`` (the law's thrusts at given states) from the same
sources as the kernel (:mod:`ionocraft.simulation.loop`), sharing the
one-vehicle variants' compiled helpers.
"""

from __future__ import annotations

import types

import numba
import numpy as np

from .jit import _named, _rebuilt, _scalar
from .loop import (
    _FORCEINLINE_MEMO,
    MODEL_CODES,
    _derivative,
    _derivative_quaternion,
    _law_and_control,
    _observe_quaternion,
    _trig,
    _wrench_step,
)

__all__ = ["adaptive_functions"]

#: the law and the control that closed_loop_rhs and closed_loop_thrust call: bound in each pair's own globals
#: to those of the one-vehicle variant with the same options (:func:`adaptive_functions`)
_law = _control = None


def closed_loop_thrust(states, step, s_row, ctrl, schedule, vid, out_cmd, out_app, out_limited):
    """Commanded/applied thrust and limit flags of the control law at given states (12, n).

    The source that :func:`adaptive_functions` compiles with a law.  Same layout as :func:`simulate_kernel`; outputs (M, n).  `step` selects
    the sensor noise, `s_row` the schedule row; `vid` are the vehicles'
    global indices (noise stream, per-vehicle schedule column).
    """
    nb = states.shape[1]
    t = np.empty((6, nb))
    err = np.empty((12, nb))
    if _ADAPTIVE_WRENCH:
        # a compiled wrench law: its thrusts become the law's feed-forward row (from the paper states here)
        xm = np.empty((13, nb))
        _wrench_paper(ctrl, schedule, states, step, s_row, vid, nb, xm)
    _trig(states, t, nb)
    _law(ctrl, schedule, states, t, step, s_row, vid, nb, err, out_cmd, out_app, out_limited)




def closed_loop_rhs(states, step, s_row, ctrl, schedule, plant, vid, out):
    """Closed-loop state derivative (12, n) with the control evaluated at the states (adaptive path).

    The source that :func:`adaptive_functions` compiles with a law.

    `step` selects the sensor noise (piecewise constant over each dt), `s_row`
    the row of `schedule` (the adaptive path passes the
    schedule at the solver's time as a one-row table).
    """
    nb = states.shape[1]
    m = ctrl.feed_forward.shape[0]
    t = np.empty((6, nb))
    err = np.empty((12, nb))
    w = np.empty((6, nb))
    u_cmd = np.empty((m, nb))
    u_app = np.empty((m, nb))
    lim = np.zeros((m, nb), dtype=np.int64)
    if _ADAPTIVE_WRENCH:
        xm = np.empty((13, nb))
        _wrench(ctrl, schedule, states, step, s_row, vid, nb, xm)
    if _ADAPTIVE_QUAT:
        # the quaternion model (13 states): the law sees the paper state
        xp = np.empty((12, nb))
        _observe_quaternion(states, xp, t, nb)
        _control(ctrl, schedule, xp, t, step, s_row, vid, nb, plant.alloc, plant.fault, err, u_cmd, u_app, lim, w)
        _derivative_quaternion(states, t, w, plant.params, plant.wind, out, nb)
    else:
        _trig(states, t, nb)
        _control(ctrl, schedule, states, t, step, s_row, vid, nb, plant.alloc, plant.fault, err, u_cmd, u_app, lim, w)
        _derivative(plant.model, states, t, w, plant.params, plant.wind, out, nb)


#: whether the adaptive pair is the quaternion model's, and whether it flies a compiled wrench law (compile-time
#: constants of each pair's globals), and the wrench law's steps (of the model's states, of paper states)
_ADAPTIVE_QUAT = False
_ADAPTIVE_WRENCH = False
_wrench = _wrench_paper = None


#: the adaptive path's compiled (closed_loop_rhs, closed_loop_thrust), by (actuation, noise, allocate), made on
#: first use
_ADAPTIVE = {}


def _adaptive_pair(namespace, suffix):
    """``(closed_loop_rhs, closed_loop_thrust)`` compiled with the law and control of `namespace`.

    Their helpers (the law, the control, the model, the trigonometry) are
    compiled once as functions of their own that LLVM inlines
    (:func:`_rebuilt` with :func:`_scalar`, the memo the one-vehicle
    kernel variants share), so the two functions, and a one-vehicle variant
    of the same process, do not each compile a copy of the law's IR (the
    allocating pair compiled in 48 s instead of 19 here).
    """
    made = []
    for py in (closed_loop_rhs, closed_loop_thrust):
        name = py.__name__
        copy = types.FunctionType(py.__code__, namespace, name, py.__defaults__, py.__closure__)
        copy.__doc__ = py.__doc__
        copy = _rebuilt(copy, _scalar, _FORCEINLINE_MEMO)
        made.append(numba.njit(cache=True)(_named(copy, name + suffix)))
    return tuple(made)


def adaptive_functions(allocate=False, actuation="thrust", noise=False, quaternion=False, wrench=False):
    """``(closed_loop_rhs, closed_loop_thrust)`` for the adaptive path (one compiled pair per model).

    Parameters
    ----------
    allocate : bool, optional
        The law sends commands beyond the limits through the allocator
        (:mod:`ionocraft.control.allocation`); its copies, with the
        actuation and the noise fixed (a smaller compilation), are compiled
        on first use.
    actuation : {'thrust', 'voltage', 'current'}, optional
    noise : bool, optional
    quaternion : bool, optional
        ``closed_loop_rhs`` of the ``quaternion`` model (13 states per
        vehicle; ``closed_loop_thrust`` takes paper states either way).
    wrench : bool, optional
        A compiled wrench law (:mod:`ionocraft.control.wrench`, chosen at run
        time by the controller's features) gives the command, evaluated at
        the solver's states (a law with no state of its own: ``geometric``).

    Returns
    -------
    tuple of numba dispatchers
    """
    # One pair per model, the actuation, the noise, the allocation and a wrench law read from the controller
    # at run time (the law's general form): an adaptive run spends its time in the solver's Python, not in
    # these branches, and the pairs compiled per option set were 8 compilations of the test suite.  The
    # arguments say what the run flies (the checks of the caller), not what is compiled.
    key = bool(quaternion)
    if key not in _ADAPTIVE:
        law, control, made = _law_and_control(None, None, None, False, False)
        model = MODEL_CODES["quaternion" if quaternion else "rigid_body"]
        namespace = dict(globals(), _law=law, _control=control, _ADAPTIVE_QUAT=bool(quaternion),
                         _ADAPTIVE_WRENCH=True,
                         _wrench=_wrench_step(model, None, made.sensor_noise),
                         _wrench_paper=_wrench_step(MODEL_CODES["rigid_body"], None, made.sensor_noise))
        _ADAPTIVE[key] = _adaptive_pair(namespace, "_any" + ("_quaternion" if quaternion else ""))
    return _ADAPTIVE[key]

