"""``lqr-integral``: the hover LQR with integral action on x, y, z and yaw (no steady offset).

:func:`ionocraft.control.lqr.integral_hover_lqr` designs the gains on the
hover linearization augmented with the integrals; the integrals advance
once per step (the compiled law's integrator state, anti-windup while a
command is limited), so the run steps with RK4.
"""

from ..registry import ControllerSpec

SPEC = ControllerSpec(
    name="lqr-integral", order=30, law="lqr", integral=True, sampled=True,
    summary="the LQR with integral action on x, y, z, yaw (no steady offset under thrust or mass errors)")
