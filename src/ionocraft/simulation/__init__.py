"""Closed-loop simulation: scenarios, a compiled batched RK4, an adaptive reference, figures.

>>> from ionocraft.model.vehicle import load_vehicle
>>> from ionocraft.simulation import simulate
>>> res = simulate(load_vehicle("paper-ehdav"), "hover-recovery", duration=2.0)
>>> res.stop_reason[0], abs(res.final_state()["x"]) < 0.01
('completed', True)
>>> s = res.summary()
>>> s["target_reached"], round(s["settling_time"], 3), res.provenance["kind"]
(True, 0.899, 'simulation')
"""

from __future__ import annotations

from .core import ACTUATIONS, METHODS, VEHICLE_METRICS, SimulationResult, Uncertainty, estimate_work, simulate
from .scenarios import SCENARIOS, Scenario, SettlingBand, get_scenario, register_scenario

__all__ = ["simulate", "SimulationResult", "Uncertainty", "METHODS", "ACTUATIONS", "VEHICLE_METRICS",
           "estimate_work", "Scenario", "SettlingBand", "SCENARIOS", "get_scenario", "register_scenario"]
