"""A rollout's candidate as files: the gait (controller with the rollout's parameters, and the
actuation it ran on) and, when muscle properties or the joint damping were set, its muscle set,
which the gait then names — what `export --format gait` writes, so a calibrated candidate can
be simulated, shared and shipped like any gait."""
from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from gaits import toml_io
from gaits.builtin import BIPEDS
from gaits.schema import Gait
from optimize.actuation import muscle_set
from optimize.run import stored_setup
from storage.reader import Run


def write_candidate(path, rollout: int, out) -> list[Path]:
    """Write rollout `rollout` of optimization run `path` as a gait TOML at `out` (the biped by
    its built-in name when it has one), plus `<out stem>-muscles.toml` if the run optimized
    muscle properties or set the joint damping. Returns the files written."""
    run = Run(path)
    setup = stored_setup(run.meta, path, "write as a gait (its rollout has no parameters)")
    experiment = setup.experiment
    x = run.rollout(rollout, []).params
    con = dataclasses.replace(setup.space.controller(setup.gait.controller, x),
                              name=f"{setup.gait.controller.name} ({Path(path).stem} rollout {rollout})")
    header = (f"Rollout {rollout} of {Path(path).name} (experiment {experiment.name}, actuation "
              f"{experiment.actuation}), written by `musclegait export --format gait`.")
    ref = setup.gait.biped.name if setup.gait.biped.name in BIPEDS else None
    out = Path(out)
    muscles = out.with_name(f"{out.stem}-muscles.toml")
    own_set = experiment.joint_damping is not None or any(p.partition(".")[0] == "muscle"
                                                          for p in setup.space.names)
    gait = Gait(setup.gait.name, setup.gait.biped, con,
                actuation=muscles.name if own_set else _relative_to(experiment.actuation, out.parent))
    written = [toml_io.write(gait, out, header=header, biped_ref=ref)]
    if own_set:
        mset = setup.space.muscles(muscle_set(setup.gait, experiment.actuation, experiment.joint_damping), x)
        written.append(toml_io.write(mset, muscles, header=header))
    return written


def _relative_to(actuation: str, folder: Path) -> str:
    """A muscle-set file's path as a gait file in `folder` names it (a built-in name as it is)."""
    if not actuation.endswith(".toml"):
        return actuation
    return os.path.relpath(Path(actuation).resolve(), folder.resolve())
