"""Random search (the report's method): each generation draws `popsize` points uniformly in the
box, on the precision grid where a parameter has one, from the driver's own Generator."""
from __future__ import annotations

import numpy as np

from optimize.drivers.base import Driver, DriverSettings
from optimize.drivers.state import take


class RandomSearch(Driver):
    """A parameter with precision p > 0 takes one of the values k*p in [lo, hi], each equally
    likely; one with precision 0 is uniform in [lo, hi]. Its state: the Generator's (PCG64,
    integers)."""
    kind = "random"

    def __init__(self, space, settings: DriverSettings, seed: int):
        super().__init__(settings.stop)
        self.popsize = settings.popsize
        self.lower, self.upper, self.precision = space.lower, space.upper, space.precision
        gridded = self.precision > 0
        step = np.where(gridded, self.precision, 1.0)
        self.k_lo = np.where(gridded, np.ceil(self.lower / step), 0.0)      # (D,) first grid index
        self.k_count = np.where(gridded, np.floor(self.upper / step) - self.k_lo + 1, 0.0)
        self.rng = np.random.default_rng(seed)

    def ask(self) -> np.ndarray:
        u = self.rng.random((self.popsize, len(self.lower)))                 # (lambda, D) in [0, 1)
        continuous = self.lower + u * (self.upper - self.lower)
        k = self.k_lo + np.minimum(np.floor(u * self.k_count), self.k_count - 1)
        return np.where(self.precision > 0, k * self.precision, continuous)

    def _tell(self, X, F) -> None:
        pass

    def _state_values(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def _restore(self, values: dict) -> None:
        self.rng.bit_generator.state = take(values, "rng", dict)
