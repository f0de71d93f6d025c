"""Multi-rate closed-loop simulation: plant, sensors, flight controller, link, disturbances, scenarios."""

from .link import LinkChannel
from .scenarios import AXES, KINDS, Scenario
from .simulate import SimResult, StopReason, simulate
from .vehicle import Disturbance, VehicleSim, Wind

__all__ = ["AXES", "KINDS", "Disturbance", "LinkChannel", "Scenario", "SimResult", "StopReason", "VehicleSim", "Wind",
           "simulate"]
