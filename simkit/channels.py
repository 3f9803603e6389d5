"""The trajectory channels, by group: each channel's per-step shape in named dims — model dims
nb (bodies), nj (joints), nq, nv (coordinates, velocities), nm (muscles) and fixed dims xyz (3),
wxyz (4), foot (2, [left, right]), reflex_term (gaits.reflex.TERMS). simkit declares names and shapes here; the run-file format
(storage.schema) adds each channel's dtype, unit and description. Every sample also has
TIME, the simulated time."""
from __future__ import annotations

TIME = "time"

GROUPS: dict[str, dict[str, tuple[str, ...]]] = {
    "body_poses": {"body_pos": ("nb", "xyz"), "body_quat": ("nb", "wxyz")},
    "q_qd": {"q": ("nq",), "qd": ("nv",)},
    "com": {"com": ("xyz",), "com_vel": ("xyz",)},
    "feedback_torques": {"torque": ("nj", "xyz")},
    "controller": {"phase": (), "stance": (), "joint_quat": ("nj", "wxyz"),
                   "target_quat": ("nj", "wxyz")},
    "contact": {"foot_force": ("foot", "xyz"), "foot_cop": ("foot", "xyz")},
    "excitations": {"excitation": ("nm",)},
    "activations": {"activation": ("nm",), "desired_activation": ("nm",)},
    "muscle_forces": {"muscle_force": ("nm",), "muscle_length": ("nm",)},
    "fibres": {"fibre_length": ("nm",), "fibre_length_norm": ("nm",), "fibre_velocity": ("nm",),
               "pennation": ("nm",), "tendon_strain": ("nm",), "tendon_force": ("nm",)},
    "metabolics": {"metabolic_power": ("nm",)},
    "reflex_terms": {"reflex_terms": ("foot", "reflex_term")},      # a reflex controller's
}
MUSCLE_GROUPS = ("excitations", "activations", "muscle_forces", "fibres", "metabolics",
                 "reflex_terms")


def recordable_groups(model=None) -> tuple[str, ...]:
    """The groups a rollout of `model` records: the muscle groups only with muscles."""
    with_muscles = model is not None and model.muscles is not None
    return tuple(g for g in GROUPS if with_muscles or g not in MUSCLE_GROUPS)
