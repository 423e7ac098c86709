"""Closed-loop simulation (protocol §4.3): the closed loop and its stopping rules, one driver
over an integrator (the batched Radau IIA, or scipy's as the reference), the continuous loop
and the sampled-data loop, and the one result type they return."""

from src.simulation.closed_loop import ClosedLoop
from src.simulation.simulate import SimulationSettings, simulate, simulate_reference
from src.simulation.solution import Simulation, SimulationStats

__all__ = [
    "ClosedLoop",
    "Simulation",
    "SimulationSettings",
    "SimulationStats",
    "simulate",
    "simulate_reference",
]
