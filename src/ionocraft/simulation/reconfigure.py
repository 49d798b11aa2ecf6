"""Detection and reconfiguration: after a delay the controller knows which thrusters are lost, and switches.

A fault of kind ``off`` (:mod:`ionocraft.model.faults`) is *detected*
``detection_delay`` seconds after it starts (at the first step at or after
that time, as faults switch).  Then, between kernel calls as the faults
themselves:

* the allocator drops the lost thrusters: their limits become ``[0, 0]`` in
  the compiled law (a clipped or allocated command gives them nothing);
* the LQR-family laws (``lqr``, ``lqr-allocation``, ``lqr-integral``) switch to
  the gain designed for the remaining thrusters: the hover trim and LQR of
  the vehicle without them (:func:`reconfigured_gains`), designed at setup,
  once per failure set and distinct vehicle (batched over a Monte Carlo);
* a feedback controller with a ``reconfigure(t, failed)`` method (the
  ``relaxed-hover`` controller) is told, and switches its own law.

Where the remaining thrusters cannot hold a level hover (the hover trim is
infeasible within the limits, as for the paper's four-thruster vehicles
without one), no reconfigured LQR exists: :func:`reconfigured_gains` says so
in one line and names the ``relaxed-hover`` controller, which spins.
Without a detection delay nothing switches: the run shows what an unaware
controller does.  Faults of the other kinds (stuck, gain, arcing) are not
detected.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.law import option_rows
from ..control.lqr import hover_lqr, integral_hover_lqr
from ..errors import HoverInfeasibleError, IonocraftError, ParameterError
from ..model.trim import hover_trim

__all__ = ["Detection", "detections", "reconfigured_gains", "apply_detection", "detection_provenance"]


class Detection:
    """One detection: at `step` the controller learns that the thrusters `failed` (all lost so far) are gone.

    Attributes
    ----------
    step : int
        The step it acts at (a kernel call starts there).
    failed : tuple of int
        Every thruster (from 1) detected lost by then, sorted.
    new : tuple of int
        The thrusters detected at this step.
    fault_s, detected_s : float
        When the newest fault started and when it is detected (s).
    """

    def __init__(self, step, failed, new, fault_s, detected_s):
        self.step, self.failed, self.new, self.fault_s, self.detected_s = step, failed, new, fault_s, detected_s
        self.gains = None           # (K (N, M, 12), u_ff (N, M), K_integral or None), an LQR-family run's

    def to_dict(self):
        """JSON-ready: the thrusters, the fault's and the switch's times."""
        return {"thrusters": list(self.new), "failed_set": list(self.failed), "fault_s": self.fault_s,
                "detected_s": self.detected_s, "switch_step": self.step}


def detections(faults, delay, total, dt):
    """The detections of a run's ``off`` faults with a detection delay (steps within the run).

    Parameters
    ----------
    faults : sequence of Fault or None
    delay : float or None
        Detection delay (s); None: no detection (an unaware controller).
    total : int
        Steps of the run.
    dt : float
        Step (s).

    Returns
    -------
    list of Detection
        By step; the ones detected after the run are left out.

    Raises
    ------
    ParameterError
        A delay that is not a time >= 0, or a delay with no ``off`` fault to detect.
    """
    if delay is None:
        return []
    if isinstance(delay, bool) or not isinstance(delay, (int, float, np.floating, np.integer)) \
            or not (math.isfinite(delay) and delay >= 0):
        raise ParameterError(f"detection_delay (--detect-delay) must be a time >= 0 (s), got {delay!r}")
    lost = [f for f in (faults or ()) if f.kind == "off"]
    if not lost:
        raise ParameterError("detection_delay (--detect-delay) detects a lost thruster: it needs a fault of kind "
                             "off (--fault thruster=N,kind=off,at=T)")
    by_step = {}
    for f in lost:
        t = f.at + float(delay)
        step = int(math.ceil(t / dt - 1e-9))
        if step <= total:
            by_step.setdefault(step, []).append((f, t))
    out, failed = [], set()
    for step in sorted(by_step):
        found = by_step[step]
        new = tuple(sorted({f.thruster for f, _ in found} - failed))
        if not new:
            continue
        failed.update(new)
        latest = max(found, key=lambda p: p[0].at)
        out.append(Detection(step, tuple(sorted(failed)), new, float(latest[0].at), float(latest[1])))
    return out


def _without(vehicle, failed):
    """The vehicle without the thrusters `failed` (numbers from 1)."""
    return vehicle.with_thrusters([t for j, t in enumerate(vehicle.thrusters) if j + 1 not in failed])


def reconfigured_gains(vehicles, failed, m, model, Q=None, R=None, integral=False):
    """The hover LQR of each vehicle without the thrusters `failed`, laid out for all M thrusters.

    Parameters
    ----------
    vehicles : sequence of Vehicle
        One per simulated vehicle (the nominal designs; a Monte Carlo's one design is designed once).
    failed : tuple of int
        The lost thrusters (from 1).
    m : int
        Thrusters of the run's layout.
    model : str
        The linearization's model (``paper`` or ``rigid_body``).
    Q : array_like or dict, optional
        The run's state weight (kept).
    R : float, optional
        The run's thrust weight, when one number (a matrix of all thrusters does not fit the remaining ones:
        the default weights are used then).
    integral : bool, optional
        With integral action (``lqr-integral``).

    Returns
    -------
    tuple
        ``K (N, M, 12)``, ``u_ff (N, M)`` and ``K_integral (N, M, 4)`` or None; zero rows for the lost thrusters.

    Raises
    ------
    ParameterError
        The remaining thrusters cannot hold a level hover (one line, naming the ``relaxed-hover`` controller),
        or their linearization is not controllable.
    """
    n = len(vehicles)
    K = np.zeros((n, m, 12))
    u_ff = np.zeros((n, m))
    K_int = np.zeros((n, m, 4)) if integral else None
    R_kept = R if R is None or np.ndim(R) == 0 else None
    made = {}
    lost = ", ".join(map(str, failed))
    for i, v in enumerate(vehicles):
        if id(v) not in made:
            rest = _without(v, failed)
            working = [j for j in range(v.n_thrusters) if j + 1 not in failed]
            try:
                if not working:
                    raise HoverInfeasibleError("no thruster left")
                hover_trim(rest)
            except HoverInfeasibleError:
                raise ParameterError(
                    f"{v.name} without thruster {lost} cannot hold a level hover (ACAI < 0: "
                    f"ionocraft authority {v.name} --failures {len(failed)}), so no reconfigured LQR exists; "
                    f"the relaxed-hover controller spins instead (--controller relaxed-hover --model quaternion)") from None
            try:
                ctrl = (integral_hover_lqr(rest, Q=Q, R=R_kept, model=model) if integral
                        else hover_lqr(rest, Q=Q, R=R_kept, model=model))
            except IonocraftError as exc:
                raise ParameterError(f"{v.name} without thruster {lost}: no reconfigured LQR ({exc})") from None
            made[id(v)] = (working, ctrl)
        working, ctrl = made[id(v)]
        K[i, working] = ctrl.K
        u_ff[i, working] = ctrl.hover_thrust
        if integral:
            K_int[i, working] = ctrl.K_integral
    return K, u_ff, K_int


def apply_detection(ctrl, schedule, detection, actuation="thrust"):
    """Switch the kernel's controller (in place) and a feedback controller at a detection.

    Parameters
    ----------
    ctrl : Controller
        The compiled law's arrays (vehicle index last).
    schedule : object or None
        The run's schedule or feedback controller (told through its ``reconfigure(t, failed)`` when it has one).
    detection : Detection
    actuation : str, optional
        The run's actuation (a voltage or current drive's supply is cut too).
    """
    lost = [j - 1 for j in detection.failed]
    ctrl.min_thrust[lost] = 0.0
    ctrl.max_thrust[lost] = 0.0
    if actuation != "thrust":
        ctrl.electrics[3, lost] = 0.0           # the supply's most voltage: none
    if detection.gains is not None:
        K, u_ff, K_int = detection.gains
        ctrl.K[:] = np.moveaxis(K, 0, -1)
        ctrl.feed_forward[:] = u_ff.T
        if K_int is not None:
            m = u_ff.shape[1]
            at = option_rows(m)["K_integral"]
            ctrl.options[at:at + 4 * m] = np.moveaxis(K_int, 0, -1).reshape(4 * m, -1)
    if schedule is not None and hasattr(schedule, "reconfigure"):
        schedule.reconfigure(detection.detected_s, detection.failed)


def detection_provenance(delay, found, spec):
    """The provenance of the detection: the delay, and per detection when the controller switched, and to what.

    Parameters
    ----------
    delay : float
        The detection delay (s).
    found : list of Detection
    spec : ControllerSpec
        The run's controller.

    Returns
    -------
    dict
    """
    if spec.law == "lqr":
        law = f"{spec.name}: the hover LQR of the remaining thrusters; the allocator drops the lost ones"
    elif spec.name == "relaxed-hover":
        law = "relaxed-hover: the spinning relaxed hover of the remaining thrusters (Mueller and D'Andrea)"
    else:
        law = f"{spec.name}: its own gains; the allocator drops the lost thrusters"
    return {"delay_s": float(delay), "switches": [dict(d.to_dict(), controller=law) for d in found],
            "note": "none within the run" if not found else ""}
