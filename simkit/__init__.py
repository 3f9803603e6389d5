"""simkit: a batched reduced-coordinate simulator of SimBiCon bipeds, with the controller."""
from simkit.build import build
from simkit.pipeline import Push, Record
from simkit.rollout import Observation, RolloutResult, rollout
from simkit.types import Model, State

__all__ = ["build", "rollout", "Push", "Record", "Observation", "RolloutResult", "Model", "State"]
