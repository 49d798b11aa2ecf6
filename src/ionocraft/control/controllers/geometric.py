"""``geometric``: the SO(3) controller of Lee et al. 2010 (:mod:`ionocraft.control.geometric`), once per step.

It acts on the attitude as a rotation, so it flies any attitude (recovery
from any tilt short of upside down, flips) on every model whose attitude is
a rotation: ``quaternion`` and ``rigid_body`` (whose Euler angles are
singular only at pitch +-90 deg, where that run stops); on ``paper`` it
flies the paper's small-angle plant.  Its wrench becomes thrusts by the
least-norm inverse of the allocation rows, then the constrained allocator.
"""

from ..feedback import StepFeedback
from ..geometric import geometric_controller, geometric_thrust
from ..registry import ControllerSpec

SPEC = ControllerSpec(
    name="geometric", order=50, law="feedback", allocate=True, needs_linearization=False, needs_rotation=True,
    maneuvers=True, sampled=True, hold_step=True, own_design=True, step_seconds=2e-5,
    summary="the SO(3) controller of Lee et al. 2010 (any attitude, flips; through the allocator)")




class GeometricFeedback(StepFeedback):
    """The geometric controller, evaluated once per step; in attitude mode while a maneuver is active."""

    def __init__(self, context):
        super().__init__(context)
        self.ctrl = geometric_controller(context.vehicles)

    def thrust(self, t, step, quaternion_states, paper_states):
        maneuver = self.maneuver
        attitude = (maneuver.attitude(t, self.ctrl.mass, self.ctrl.gravity)
                    if maneuver is not None and maneuver.active(t) else None)
        return geometric_thrust(self.ctrl, quaternion_states, self.reference, attitude)

    def settings(self):
        return {"geometric": self.ctrl.to_dict()}


#: the spec's factory: ``make_feedback(context)`` (see :mod:`ionocraft.control.registry`)
make_feedback = GeometricFeedback
