"""Named simulation scenarios: initial state, hover reference, duration, controller, settling rule.

A :class:`Scenario` says where a vehicle starts and which hover equilibrium
it is asked to hold (every level hover at any position and yaw is an
equilibrium with the same hover thrust).  Scenarios are registered by name;
:func:`register_scenario` adds one.  ``bracket-yaw`` is open loop: the
roll/pitch cycling of :mod:`ionocraft.control.planner` that turns a vehicle in yaw
through a Lie bracket (the only way for a flat vehicle, alpha = 0), in the
``rigid_body`` model.

Each scenario also says, as data, when its run counts as *settled* and its
target as *reached* (:class:`SettlingBand`): a list of bands on state
errors, each ``max(relative * |initial error|, floor)``, where the initial
error is the step size (steps) or the initial offset (recoveries).  The
target is reached when the run completed and every band holds at its last
sample; the settling time is the first time after which every band holds
until the end.

>>> sorted(SCENARIOS)
['bracket-yaw', 'flip', 'hover-recovery', 'lose-thruster', 'position-step', 'roll-recovery', 'yaw-step']
>>> print(get_scenario("yaw-step").settling_text())
yaw error within 2 % of the initial yaw error (floor 1 mrad)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..control.geometric import geometric_controller
from ..control.planner import _planned, bracket_yaw_schedule
from ..errors import ParameterError
from ..model.states import N_STATES, state_index
from .quaternion import flip_maneuver

__all__ = ["Scenario", "SettlingBand", "SCENARIOS", "register_scenario", "get_scenario", "DEFAULT_SETTLING",
           "thrust_scenario"]


def _state(**values):
    x = np.zeros(N_STATES)
    for name, v in values.items():
        x[state_index(name)] = v
    return x


_ANGLES = ("pitch", "pitch_dot", "roll", "roll_dot", "yaw", "yaw_dot")


def _floor_text(value, states):
    angle = all(s in _ANGLES for s in states)
    if angle:
        return f"{value * 1e3:g} mrad" if value < 0.1 else f"{value:g} rad"
    return f"{value * 1e3:g} mm" if value < 0.1 else f"{value:g} m"


@dataclass(frozen=True)
class SettlingBand:
    """One condition of a scenario's settling rule: an error band on some states.

    The band is ``max(relative * |e0|, floor)`` where ``e0`` is the error at
    the start (initial state minus reference, yaw wrapped to (-pi, pi]):
    the step size for a step, the offset for a recovery.

    Attributes
    ----------
    states : tuple of str
        State names (for example ``("x", "y", "z")``).
    combine : {'each', 'norm'}
        ``'each'``: every state within its own band (``e0`` per state);
        ``'norm'``: the Euclidean norm of the errors of the states within
        one band (``e0`` the norm of the initial errors).
    relative : float
        Fraction of the initial error (default 0.02).
    floor : float
        Smallest band (SI: m or rad), used when ``relative * |e0|`` is
        smaller, for instance for states that start at their reference.
    label : str
        What the band is about, for messages (``"position"``, ``"yaw"``).
    """

    states: tuple
    combine: str = "each"
    relative: float = 0.02
    floor: float = 1e-3
    label: str = ""

    def __post_init__(self):
        for name in self.states:
            state_index(name)
        if self.combine not in ("each", "norm"):
            raise ParameterError(f"SettlingBand combine must be 'each' or 'norm', got {self.combine!r}")
        if not (self.relative >= 0 and self.floor >= 0 and self.relative + self.floor > 0):
            raise ParameterError("SettlingBand needs relative >= 0 and floor >= 0, not both 0")

    def text(self):
        """The band in words (``"yaw error within 2 % of the initial yaw error (floor 1 mrad)"``)."""
        label = self.label or ", ".join(self.states)
        if self.combine == "norm":
            what = f"{label} error (norm of {', '.join(self.states)})"
        elif len(self.states) > 1:
            what = f"{label} error (each of {', '.join(self.states)})"
        else:
            what = f"{label} error"
        floor = _floor_text(self.floor, self.states)
        if self.relative == 0:
            return f"{what} within {floor}"
        return f"{what} within {100 * self.relative:g} % of the initial {label} error (floor {floor})"


#: Settling rule of a scenario that gives none: position and attitude each within 2 % of the initial offset.
DEFAULT_SETTLING = (
    SettlingBand(("x", "y", "z"), "each", 0.02, 1e-3, "position"),
    SettlingBand(("pitch", "roll", "yaw"), "each", 0.02, 1e-3, "attitude"),
)


@dataclass(frozen=True)
class Scenario:
    """A simulation scenario.

    Attributes
    ----------
    name : str
    description : str
    duration : float
        Default duration (s).
    initial_state : dict
        State name -> initial value (SI); unnamed states start at 0.
    reference : dict
        State name -> hover reference value (SI); unnamed states 0.
    controller : {'lqr', 'open-loop'}
        ``'open-loop'`` scenarios provide a thrust schedule instead of feedback.
    schedule : callable or None
        For open-loop scenarios: ``schedule(vehicle, times_s) -> thrust (len(times), N)``.
    yaw_target : float or None
        The yaw (rad) the scenario is about, for ``max_abs_yaw_error``.
    model : str, tuple of str, or None
        The models that can fly the scenario (for example ``'rigid_body'``,
        or ``('quaternion', 'rigid_body')``), or None for any.
    model_reason : str
        Why the other models cannot (the refusal's line).
    duration_for : callable or None
        ``duration_for(vehicle) -> seconds``, a vehicle-dependent default
        duration (used instead of `duration` when given).
    dt : float
        Default step (s).
    dt_for : callable or None
        ``dt_for(vehicle) -> seconds``, a vehicle-dependent default step.
    settling : tuple of SettlingBand
        When the run is settled and its target reached (default
        :data:`DEFAULT_SETTLING`).
    breaks_for : callable or None
        ``breaks_for(vehicle) -> times (s)`` where the open-loop schedule
        jumps (the end of a maneuver): the adaptive method integrates up to
        each and restarts there, and the default step puts them on step
        boundaries.
    thrust_input : ThrustInput or None
        The user's open-loop thrust (``simulate(thrust=...)``) this scenario
        was made for (:func:`thrust_scenario`); None for registered scenarios.
    flown_by : str or None
        The controller the scenario needs (``'geometric'`` for a flip), or None.
    maneuver : callable or None
        ``maneuver(geometric_controller) -> FlipManeuver``: an attitude
        maneuver the geometric controller flies in its attitude mode.
    faults : tuple of str
        Thruster faults of the scenario (``"thruster=1,kind=off,at=0.2"``), flown when the run gives none.
    detection_delay : float or None
        The scenario's detection delay (s) of its faults (:mod:`ionocraft.simulation.reconfigure`).
    """

    name: str
    description: str
    duration: float
    initial_state: dict = field(default_factory=dict)
    reference: dict = field(default_factory=dict)
    controller: str = "lqr"
    schedule: object = None
    yaw_target: float | None = None
    model: str | tuple | None = None
    model_reason: str = ""
    duration_for: object = None
    dt: float = 1e-3
    dt_for: object = None
    settling: tuple = DEFAULT_SETTLING
    breaks_for: object = None
    thrust_input: object = None
    flown_by: str | None = None
    maneuver: object = None
    faults: tuple = ()
    detection_delay: float | None = None

    def models(self):
        """The models that can fly it (None: any)."""
        return None if self.model is None else ((self.model,) if isinstance(self.model, str) else tuple(self.model))

    def check_model(self, model):
        """Raise ParameterError (one line, with the reason) when `model` cannot fly this scenario."""
        allowed = self.models()
        if allowed is not None and model not in allowed:
            why = f": {self.model_reason}" if self.model_reason else ""
            raise ParameterError(f"scenario {self.name!r} needs --model {' or --model '.join(allowed)}{why}")

    def breaks(self, vehicle):
        """Times (s) where the open-loop schedule of a vehicle jumps (empty when none)."""
        return [float(t) for t in self.breaks_for(vehicle)] if self.breaks_for is not None else []

    def settling_text(self):
        """The settling rule in words: the bands joined by "and"."""
        return " and ".join(b.text() for b in self.settling)

    def default_duration(self, vehicle):
        """Default duration (s) for a vehicle."""
        return float(self.duration_for(vehicle)) if self.duration_for is not None else self.duration

    def default_dt(self, vehicle):
        """Default step (s) for a vehicle."""
        return float(self.dt_for(vehicle)) if self.dt_for is not None else self.dt

    def x0(self):
        """Initial state vector (12,)."""
        return _state(**self.initial_state)

    def x_ref(self):
        """Reference state vector (12,)."""
        return _state(**self.reference)


SCENARIOS = {}


def register_scenario(scenario):
    """Add a scenario to the registry (replacing one of the same name).

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    Scenario
    """
    if not isinstance(scenario, Scenario):
        raise ParameterError("register_scenario expects a Scenario")
    if not scenario.settling or not all(isinstance(b, SettlingBand) for b in scenario.settling):
        raise ParameterError("a Scenario's settling must be a non-empty tuple of SettlingBand")
    SCENARIOS[scenario.name] = scenario
    return scenario


def get_scenario(name):
    """The registered scenario of that name.

    Parameters
    ----------
    name : str or Scenario

    Returns
    -------
    Scenario

    Raises
    ------
    ParameterError
        For an unknown name (the message lists the known ones).
    """
    if isinstance(name, Scenario):
        return name
    if name not in SCENARIOS:
        raise ParameterError(f"unknown scenario {name!r}; scenarios are: {', '.join(sorted(SCENARIOS))}")
    return SCENARIOS[name]


def thrust_scenario(thrust_input, dt=None):
    """The scenario of an open-loop run with the user's thrust (``simulate(thrust=...)``).

    It starts and is referenced at level hover at the origin (the settling
    rule measures the return there); its duration is the table's (its last
    row's time, or one row per step) and must be given for a function.

    Parameters
    ----------
    thrust_input : ThrustInput
    dt : float, optional
        The run's step (s), for a table with one row per step (default 1e-3).

    Returns
    -------
    Scenario
    """
    step = 1e-3 if dt is None else float(dt)
    inp = thrust_input
    if inp.values is not None and inp.times is None:
        duration = inp.values.shape[0] * step
    else:
        duration = inp.duration

    def duration_for(vehicle):
        if duration is None:
            what = "a function" if inp.values is None else f"one row ({inp.source})"
            raise ParameterError(f"an open-loop thrust given as {what} needs a duration (duration=, --duration)")
        return duration

    return Scenario(
        name="open-loop-thrust", description=inp.describe(), duration=math.nan, controller="open-loop",
        schedule=lambda vehicle, times: inp.schedule(vehicle, times, step), duration_for=duration_for,
        dt=step, breaks_for=lambda vehicle: inp.breaks, settling=DEFAULT_SETTLING, thrust_input=inp)


def _bracket_schedule(vehicle, times_s):
    return bracket_yaw_schedule(vehicle, times_s)


#: Steps per cycle of the default bracket-yaw step.
BRACKET_STEPS_PER_CYCLE = 500


def _bracket_plan(vehicle):
    """The plan the bracket-yaw schedule flies (cached per vehicle)."""
    return _planned(vehicle, math.pi / 2, 4, 0.9)


def _bracket_dt(vehicle):
    """1/500 of a cycle: the cycles (and the end of the maneuver, where the torque jumps to 0) fall on steps."""
    return _bracket_plan(vehicle).period / BRACKET_STEPS_PER_CYCLE


def _bracket_duration(vehicle):
    """The maneuver and about 0.1 s of hover after it, a whole number of default steps."""
    dt = _bracket_dt(vehicle)
    return _bracket_plan(vehicle).n_cycles * BRACKET_STEPS_PER_CYCLE * dt + math.ceil(0.1 / dt - 1e-9) * dt


def _bracket_breaks(vehicle):
    """The end of the last cycle, where the torques jump back to hover."""
    return [_bracket_plan(vehicle).duration]


register_scenario(Scenario(
    name="hover-recovery",
    description="recover level hover at the origin from a 5 cm, 0.1 rad, 0.2 rad yaw offset",
    duration=5.0,
    initial_state={"x": 0.05, "y": -0.05, "z": 0.05, "pitch": 0.1, "roll": -0.1, "yaw": 0.2},
    settling=DEFAULT_SETTLING,
))
register_scenario(Scenario(
    name="position-step",
    description="move from hover at the origin to hover at x = 0.1 m, z = 0.05 m",
    duration=5.0,
    reference={"x": 0.1, "z": 0.05},
    settling=(SettlingBand(("x", "y", "z"), "norm", 0.02, 1e-3, "position"),),
))
register_scenario(Scenario(
    name="yaw-step",
    description="turn from yaw 0 to yaw 90 degrees while holding position",
    duration=6.0,
    reference={"yaw": math.pi / 2},
    yaw_target=math.pi / 2,
    settling=(SettlingBand(("yaw",), "each", 0.02, 1e-3, "yaw"),),
))
register_scenario(Scenario(
    name="bracket-yaw",
    description="open-loop roll/pitch cycling that turns a vehicle 90 degrees in yaw and ends level with zero "
                "angular rates, drifting horizontally (rigid_body model; the way a flat vehicle turns)",
    duration=0.5,
    reference={"yaw": math.pi / 2},
    controller="open-loop",
    schedule=_bracket_schedule,
    yaw_target=math.pi / 2,
    model=("rigid_body", "quaternion"),
    model_reason="the paper model's decoupled small-angle equations turn no yaw from roll/pitch cycling",
    duration_for=_bracket_duration,
    dt_for=_bracket_dt,
    breaks_for=_bracket_breaks,
    settling=(SettlingBand(("yaw",), "each", 0.02, 1e-3, "yaw"),
              SettlingBand(("pitch", "roll"), "each", 0.0, 1e-3, "level attitude")),
))


# --------------------------------------------------------------------------- any attitude (quaternion model)

def _recovery_time(vehicle):
    """25 position-loop time constants of the default geometric controller, a whole number of 0.1 s."""
    w_p = float(geometric_controller([vehicle]).position_frequency[0])
    return math.ceil(25.0 / w_p / 0.1 - 1e-9) * 0.1


def _flip(controller):
    return flip_maneuver(controller)


def _flip_duration(vehicle):
    """Hover, the flip, and the recovery time after it."""
    flip = _flip(geometric_controller([vehicle]))
    return math.ceil((flip.start + flip.duration) / 0.1 - 1e-9) * 0.1 + _recovery_time(vehicle)


#: Settling rule of the large-attitude scenarios: level within 10 mrad, back within 5 mm of the origin.
_LEVEL_AND_HOME = (SettlingBand(("x", "y", "z"), "each", 0.0, 5e-3, "position"),
                   SettlingBand(("pitch", "roll", "yaw"), "each", 0.0, 1e-2, "attitude"))

register_scenario(Scenario(
    name="roll-recovery",
    description="recover level hover at the origin from a 120 degree roll at rest (quaternion or rigid_body model)",
    duration=2.0,
    initial_state={"roll": 2 * math.pi / 3},
    model=("quaternion", "rigid_body"),
    model_reason="the paper model's small-angle equations do not hold at 120 degrees of roll",
    duration_for=_recovery_time,
    settling=_LEVEL_AND_HOME,
))
register_scenario(Scenario(
    name="flip",
    description="a full turn about the body pitch axis through pitch 90 degrees and inverted, then back to hover "
                "at the origin (quaternion model; the geometric, cascaded or mpc controller)",
    duration=2.0,
    model="quaternion",
    model_reason="a flip turns through pitch 90 degrees, where the Euler angles of the other models are singular",
    flown_by="geometric",
    maneuver=_flip,
    duration_for=_flip_duration,
    settling=_LEVEL_AND_HOME,
))


# --------------------------------------------------------------------------- a lost thruster

def _spin_dt(vehicle):
    """A step of at most 0.02 / natural rate (``sqrt(m g l / J)``), rounded down to 1, 2 or 5 x 10^k s."""
    alloc = np.asarray(vehicle.allocation_matrix(), dtype=float)
    length = max(float(np.max(np.linalg.norm(alloc[3:], axis=0))), 1e-12)
    natural = math.sqrt(vehicle.mass * vehicle.gravity * length / float(np.min(vehicle.inertia)))
    limit = 0.02 / natural
    k = math.floor(math.log10(limit))
    return max(f * 10.0**k for f in (1, 2, 5) if f * 10.0**k <= limit * (1 + 1e-12))


register_scenario(Scenario(
    name="lose-thruster",
    description="hover at the origin; thruster 1 goes off at 0.2 s and is detected 2 ms later: the "
                "relaxed-hover controller spins up and holds position, an LQR switches to the gain of the "
                "remaining thrusters where they can hover level (quaternion or rigid_body model)",
    duration=2.2,
    model=("quaternion", "rigid_body"),
    model_reason="a vehicle that has lost a thruster may only hover spinning (relaxed hover), and the paper "
                 "model's small-angle equations have no gyroscopic torque",
    dt_for=_spin_dt,
    flown_by="relaxed-hover",
    faults=("thruster=1,kind=off,at=0.2",),
    detection_delay=0.002,
    settling=(SettlingBand(("x", "y", "z"), "norm", 0.0, 0.05, "position"),),
))
