"""Optimization drivers: DRIVERS maps the experiment's `driver.kind` to a class taking
(space: ParamSpace, settings: DriverSettings, seed: int); a driver's `state()` and its class's
`from_state(...)` are its checkpoint, as data (optimize.drivers.state)."""
from optimize.drivers.base import Driver, DriverSettings, StopRules
from optimize.drivers.cma_es import CMAES
from optimize.drivers.random_search import RandomSearch
from optimize.drivers.state import BadState

DRIVERS = {d.kind: d for d in (CMAES, RandomSearch)}

__all__ = ["DRIVERS", "BadState", "Driver", "DriverSettings", "StopRules"]
