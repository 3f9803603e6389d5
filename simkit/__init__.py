"""simkit: a batched reduced-coordinate simulator of SimBiCon bipeds, with the controller."""
from simkit.memory import keep_freed_memory

keep_freed_memory()

from simkit.build import build  # noqa: E402
from simkit.pipeline import Push, Record  # noqa: E402
from simkit.rollout import Observation, RolloutResult, rollout  # noqa: E402
from simkit.types import Model, State  # noqa: E402

__all__ = ["build", "rollout", "Push", "Record", "Observation", "RolloutResult", "Model", "State"]
