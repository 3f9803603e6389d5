"""Hill-type muscle–tendon units driven by the controller's feedback torques (report §4–5)."""
from simkit.muscle.model import MuscleModel, build_muscles, default_delay
from simkit.muscle.paths import Paths, crossing_arms, generalized_arms, muscle_paths, path_wrenches
from simkit.muscle.stage import MuscleOutputs, MuscleParams, MuscleState, muscle_step, stage

__all__ = ["MuscleModel", "build_muscles", "default_delay", "Paths", "crossing_arms",
           "generalized_arms", "muscle_paths", "path_wrenches", "MuscleOutputs", "MuscleParams",
           "MuscleState", "muscle_step", "stage"]
