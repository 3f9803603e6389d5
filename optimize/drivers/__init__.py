"""Optimization drivers: DRIVERS maps the experiment's `driver.kind` to a class taking
(space: ParamSpace, settings: DriverSettings, seed: int); `loads` restores a checkpoint."""
from optimize.drivers.base import Driver, loads
from optimize.drivers.cma_es import CMAES
from optimize.drivers.random_search import RandomSearch

DRIVERS = {"cma": CMAES, "random": RandomSearch}

__all__ = ["DRIVERS", "Driver", "loads"]
