"""Closed-loop simulation (protocol §4.3): the closed loop and its stopping rules, the batched
Radau IIA integrator, the continuous simulator with its ``solve_ivp`` reference, and the
sampled-data loop."""

from src.simulation.closed_loop import ClosedLoop
from src.simulation.simulate import Simulation, SimulationSettings, simulate, simulate_reference

__all__ = ["ClosedLoop", "Simulation", "SimulationSettings", "simulate", "simulate_reference"]
