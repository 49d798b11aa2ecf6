"""The control layer: controllers designed on the model and its analysis.

- :mod:`~ionocraft.control.lqr`: LQR at hover (python-control) with Bryson's-rule weights.
- :mod:`~ionocraft.control.law`: the one control law flown (state error, yaw wrap, heading frame,
  clipping, supply conversion), plain Python that the compiled simulation kernel inlines.
- :mod:`~ionocraft.control.schedule`, :mod:`~ionocraft.control.planner`: yaw by cycling roll and pitch
  (attitude schedules, their thrusts) and planning a turn within the thrust limits.

Imports the model, the analysis and the base, never the simulation.
"""
