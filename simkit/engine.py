"""The engine seam: what runs the steps of a batch between two observations.

A rollout (`simkit.rollout`) talks to its batch through a `Sim`, made by `start(model, params,
q, qd, t)` for the engine the model was built with (`simkit.build(..., engine=...)`):

    sim = start(model, params, q, qd, t)    # the start state, forwarded at t (turns due applied)
    sim.data, sim.desired_heading           # what the current instant looks like
    swaps = sim.run(k, targets=True)        # k steps: advance, turns due, forward (k times)
    window = sim.run_window(seg, targets=True)   # len(seg) runs of seg[w] steps: their instants
    sim.keep(mask)                          # drop failed bipeds

Engines (`ENGINES`, name -> `Engine`; `DEFAULT_ENGINE` everywhere a name is not given):
* "compiled" (the default): the same step compiled by Numba (`simkit.compiled`), one biped per
  loop body and k steps per call, so Python runs once per observation.
* "numpy": the vectorized NumPy stages of `simkit.pipeline`, the readable reference of every
  formula; one NumPy call per stage and step for the whole batch.

An engine is `start(model, params, q, qd, t, targets) -> Sim` and `warm() -> dict` (make it
ready in this process: the compiled engine loads or builds its kernels; a driver warms before
it starts worker processes, so that they load instead of each compiling).

Both give a biped the same result whatever its batch (bit for bit within an engine); the two
engines agree to rounding, not bit for bit (their sums run in different orders)."""
from __future__ import annotations

import copy
from typing import Protocol

import numpy as np

from simkit import pipeline
from simkit.compiled import engine as compiled   # (no Numba until its kernels are asked for)
from simkit.data import Data, Window, stack_window
from simkit.memory import keep_freed_memory
from simkit.params import Params, turned
from simkit.types import DEFAULT_ENGINE, check_engine  # (names: simkit.types.ENGINE_NAMES)


class Sim(Protocol):
    """A batch of bipeds being simulated; always forwarded (every field of `data` describes
    the instant `data.t`)."""
    data: Data                      # the current instant (fresh arrays: safe to keep)
    desired_heading: np.ndarray     # (B,) rad about +y, after the turns made so far
    ground: object                  # simkit.contact.Ground of the batch, or None

    def run(self, k: int, targets: bool = False) -> np.ndarray:
        """k steps; returns (B,) the stance swaps (walking steps) each biped made. targets:
        compute the controller's target orientations at the instant reached (for records)."""

    def run_window(self, seg, targets: bool = False) -> Window:
        """K = len(seg) runs of seg[w] steps each (the same steps as run(sum(seg))); the
        Window of the K instants they reach, data the last."""

    def keep(self, mask: np.ndarray) -> None:
        """Keep the bipeds where mask (B,) is True, in order."""


class NumpySim:
    """The NumPy engine: `simkit.pipeline`'s stages on the whole batch."""

    def __init__(self, model, params: Params, q: np.ndarray, qd: np.ndarray, t: float = 0.0,
                 targets: bool = False):
        keep_freed_memory()                   # its batched temporaries: simkit.memory
        self.model = model
        self.data = pipeline.init(model, params, q, qd, t)
        self.params = turned(params, t)
        self.data = pipeline.forward(model, self.params, self.data, targets=targets)

    @property
    def desired_heading(self) -> np.ndarray:
        return self.params.control.desired_heading

    @property
    def ground(self):
        return self.params.ground

    def run(self, k: int, targets: bool = False) -> np.ndarray:
        model, data = self.model, self.data
        swaps = np.zeros(data.B, int)
        for i in range(k):
            data = pipeline.advance(model, self.params, data)
            if data.swapped is not None:
                swaps += data.swapped
            self.params = turned(self.params, data.t)
            data = pipeline.forward(model, self.params, data, targets=targets and i == k - 1)
        self.data = data
        return swaps

    def run_window(self, seg, targets: bool = False) -> Window:
        instants, headings, swaps = [], [], []
        for k in seg:
            swaps.append(self.run(int(k), targets))
            instants.append(copy.copy(self.data))        # (stages replace Data's fields)
            headings.append(self.desired_heading.copy())
        return stack_window(instants, np.array(headings), np.array(swaps))

    def keep(self, mask: np.ndarray) -> None:
        self.data, self.params = self.data.take(mask), self.params.take(mask)


class Engine(Protocol):
    name: str

    def start(self, model, params: Params, q: np.ndarray, qd: np.ndarray, t: float = 0.0,
              targets: bool = False) -> Sim:
        """A Sim of B bipeds at the start state q (B, nq), qd (B, nv) and time t."""

    def warm(self, model=None, controllers=None) -> dict:
        """Make the engine ready in this process for `model` driven by `controllers` (default:
        the engine's own choice of models); {seconds, cached, cache} (cached: nothing was built;
        cache: where built code lives, or None)."""


class NumpyEngine:
    name = "numpy"

    def start(self, model, params, q, qd, t=0.0, targets=False) -> Sim:
        return NumpySim(model, params, q, qd, t, targets)

    def warm(self, model=None, controllers=None) -> dict:
        return {"seconds": 0.0, "cached": True, "cache": None}


class CompiledEngine:
    name = "compiled"

    def start(self, model, params, q, qd, t=0.0, targets=False) -> Sim:
        return compiled.CompiledSim(model, params, q, qd, t, targets)

    def warm(self, model=None, controllers=None) -> dict:
        return compiled.warm(model, controllers)


ENGINES: dict[str, Engine] = {e.name: e for e in (CompiledEngine(), NumpyEngine())}


def engine_of(name: str | None) -> Engine:
    """The engine of that name (None: the default); an unknown name is one line."""
    return ENGINES[check_engine(DEFAULT_ENGINE if name is None else name)]


def start(model, params: Params, q: np.ndarray, qd: np.ndarray, t: float = 0.0,
          targets: bool = False) -> Sim:
    """A Sim of `model.engine` at the start state q (B, nq), qd (B, nv) and time t."""
    return engine_of(model.engine).start(model, params, q, qd, t, targets)
