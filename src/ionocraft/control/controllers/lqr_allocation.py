"""``lqr-allocation``: the hover LQR, a command beyond the limits through the constrained allocator.

The allocator (:mod:`ionocraft.control.allocation`) gives the admissible
thrusts closest to the LQR's wrench, vertical force and roll/pitch torque
before yaw; inside the limits the numbers are the ``lqr`` controller's.
"""

from ..registry import ControllerSpec

SPEC = ControllerSpec(
    name="lqr-allocation", order=20, law="lqr", allocate=True,
    summary="the hover LQR; a command beyond the limits goes through the constrained allocator (the admissible "
            "thrusts closest to the LQR's wrench, thrust and roll/pitch before yaw)")
