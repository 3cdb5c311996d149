"""Functional core: models, design, observers, controllers, profiles, simulation, metrics.

Pure numpy/scipy/PyYAML; importing it never imports rclpy, so it runs anywhere and the ROS
nodes stay a thin shell around it.
"""

from .closed_loop import ClosedLoop
from .controllers import EGESOBC, EGESOSMC, GESOBC, LESOSMC, Controller, ControlOutput
from .errors import ConfigurationError, DesignError
from .observer import Estimate, ExtendedStateObserver
from .plant import LinearPlant, Saturation, preset
from .scenario import Scenario, load_scenario
from .simulation import SimulationResult, simulate

__all__ = [
    "EGESOBC",
    "EGESOSMC",
    "GESOBC",
    "LESOSMC",
    "ClosedLoop",
    "ConfigurationError",
    "ControlOutput",
    "Controller",
    "DesignError",
    "Estimate",
    "ExtendedStateObserver",
    "LinearPlant",
    "Saturation",
    "Scenario",
    "SimulationResult",
    "load_scenario",
    "preset",
    "simulate",
]
