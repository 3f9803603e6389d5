"""simkit: a batched reduced-coordinate simulator of SimBiCon bipeds, with the controller."""
from simkit import channels
from simkit.build import build
from simkit.data import Data
from simkit.conditions import Conditions
from simkit.forces import Push
from simkit.params import Params, make_params
from simkit.rollout import Observation, Record, RolloutBase, RolloutResult, rollout
from simkit.types import Model, State


def rollout_channel_groups(model: Model | None = None) -> tuple[str, ...]:
    """The trajectory channel groups a rollout (of `model`) can record: the muscle groups
    (simkit.channels.MUSCLE_GROUPS) only with muscles."""
    return channels.recordable_groups(model)


__all__ = ["build", "rollout", "rollout_channel_groups", "Push", "Record", "Observation",
           "RolloutBase", "RolloutResult", "Model", "State", "Data", "Params", "make_params", "Conditions"]
