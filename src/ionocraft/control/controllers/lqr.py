"""``lqr``: the hover LQR of the compiled law, each command clipped to its thruster's limits (the default).

The gains are :func:`ionocraft.control.lqr.hover_lqr`'s (or the batched
Riccati solve of :func:`~ionocraft.control.lqr.batch_hover_lqr`), the law
``u = u_ff - K e`` is :mod:`ionocraft.control.law`'s, compiled into the kernel.
"""

from ..registry import ControllerSpec

SPEC = ControllerSpec(
    name="lqr", order=10, law="lqr",
    summary="the hover LQR, each command clipped to its thruster's limits (default)")
