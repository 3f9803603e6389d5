"""simkit: a batched reduced-coordinate simulator of SimBiCon bipeds, with the controller."""
from simkit.memory import keep_freed_memory

keep_freed_memory()

from simkit.build import build  # noqa: E402
from simkit.pipeline import Push, Record  # noqa: E402
from simkit.rollout import CHANNELS, Observation, RolloutResult, rollout  # noqa: E402


def rollout_channel_groups() -> tuple[str, ...]:
    """The trajectory channel groups a rollout can record (muscle groups come with muscles)."""
    return tuple(CHANNELS)
from simkit.types import Model, State  # noqa: E402

__all__ = ["build", "rollout", "rollout_channel_groups", "Push", "Record", "Observation", "RolloutResult", "Model", "State"]
