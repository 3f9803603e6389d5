"""Export one rollout: CSV of chosen channels, OpenSim `.mot` coordinates, `.sto` activations.

The `.mot` columns are the named coordinates of the model `musclegait export-osim` writes
(`storage.interop.opensim_coords`: pelvis_tilt ... pelvis_tz, lumbar_extension, hip_flexion_l, ...), so
the motion loads onto that model; the `.sto` columns are the muscle names, as in that model.
"""
from __future__ import annotations

import itertools
import tomllib
from pathlib import Path

import numpy as np

from gaits.errors import MusclegaitError
from gaits.library import biped_of
from gaits.schema import Biped
from simkit import spatial
from storage.interop import opensim_coords
from storage.geometry import from_biped
from storage.outputs import atomic_output
from storage.reader import Run
from storage.schema import CHANNELS, dim_labels


def rotation_vectors(quat: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3) rotation vectors (rad), angle <= pi."""
    return spatial.quat_to_rotvec(np.asarray(quat, float))


def csv_columns(traj: dict, geometry: dict, channels) -> tuple[list[str], np.ndarray]:
    """Column names ("body_pos.pelvis.x", ...) and the (T, C) table, "time" first."""
    names, cols = ["time"], [traj["time"][:, None]]
    for c in channels:
        if c == "time":
            continue
        labels = [dim_labels(d, geometry) for d in CHANNELS[c].shape]
        names += [".".join([c, *parts]) for parts in itertools.product(*labels)]
        cols.append(traj[c].reshape(len(traj["time"]), -1))
    return names, np.hstack(cols)


def write_csv(run: Run, rollout: int, out, channels=None) -> Path:
    """CSV of `channels` (default: all logged) of one rollout; returns the path written."""
    rec = _rollout(run, rollout, channels)
    names, data = csv_columns(rec.trajectory, run.geometry(), rec.trajectory)
    with atomic_output(out, (".csv",)) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    return Path(out)


def joint_quaternions(body_quat: np.ndarray, geometry: dict) -> np.ndarray:
    """Joint orientations q_parent* q_child (T, nj, 4) from body orientations (T, nb, 4)."""
    parent = body_quat[:, np.asarray(geometry["joint_parent"])]
    child = body_quat[:, np.asarray(geometry["joint_child"])]
    return spatial.quat_mul(spatial.quat_conj(parent), child)


def with_joint_orientations(run: Run, rollout: int, channels=()):
    """One rollout (RolloutRecord) with `channels` and "joint_quat" (T, nj, 4) in its
    trajectory: as logged (controller group), or else derived from the body poses (body_poses
    group), so joint angles work on a run that logged either."""
    logged = run.meta["channels"]
    if "joint_quat" not in logged and "body_quat" not in logged:
        raise MusclegaitError(f"{run.path}: joint angles need the controller or body_poses "
                              f"channel group, which this run did not log (logged: "
                              f"{', '.join(logged) or 'none'})")
    source = "joint_quat" if "joint_quat" in logged else "body_quat"
    rec = _rollout(run, rollout, list(dict.fromkeys([source, *channels])))
    tr = rec.trajectory
    if "joint_quat" not in tr:
        tr["joint_quat"] = joint_quaternions(tr["body_quat"].astype(float), run.geometry())
    return rec


def write_mot(run: Run, rollout: int, out, biped: Biped | None = None) -> Path:
    """OpenSim motion of one rollout in the coordinates of the model `musclegait export-osim`
    writes for `biped` (default: the run's own biped, `run_biped`): rotations in degrees,
    unwrapped over time, pelvis translations in metres. From the logged q (q_qd group), else the
    body poses, else the joint orientations alone (then without the pelvis columns)."""
    biped = biped or run_biped(run)
    _check_same_model(run, biped)
    lay = opensim_coords.layout(biped)
    logged, g = run.meta["channels"], run.geometry()
    keep = np.ones(len(lay.coordinates), bool)
    if "q" in logged:
        tr = _rollout(run, rollout, ["q"]).trajectory
        q = tr["q"]
    elif "body_pos" in logged:
        tr = _rollout(run, rollout, ["body_pos", "body_quat"]).trajectory
        q = opensim_coords.q_from_poses(lay, g["body_names"], tr["body_pos"], tr["body_quat"])
    elif "joint_quat" in logged:
        tr = _rollout(run, rollout, ["joint_quat"]).trajectory
        T, nb = len(tr["time"]), len(g["body_names"])
        quat = np.zeros((T, nb, 4))                          # the root at the identity
        quat[:, 0, 0] = 1.0
        for k, j in enumerate(g["joint_names"]):             # joint_parent precedes the child
            child, parent = g["joint_child"][k], g["joint_parent"][k]
            quat[:, child] = spatial.quat_mul(quat[:, parent], tr["joint_quat"][:, k])
        q = opensim_coords.q_from_poses(lay, g["body_names"], np.zeros((T, nb, 3)), quat)
        keep[:len(lay.joints[0].coordinates)] = False
    else:
        raise MusclegaitError(f"{run.path}: a .mot needs the q_qd, body_poses or controller "
                              "group logged")
    coords = opensim_coords.coordinates(lay, q)[:, keep]
    rot = np.array([not c.translation for c in lay.coordinates])[keep]
    coords[:, rot] = np.degrees(np.unwrap(coords[:, rot], axis=0))
    _write_storage(out, ".mot", f"{Path(run.path).stem} rollout {rollout}",
                   [n for n, k in zip(lay.names, keep) if k], coords, tr["time"], in_degrees=True)
    return Path(out)


def run_biped(run: Run) -> Biped:
    """The biped a run simulated: the gait its `simulate` command or its experiment named."""
    meta = run.meta
    gait = meta.get("meta", {}).get("gait")
    if gait is None:
        try:
            gait = tomllib.loads(meta["experiment_text"]).get("gait")
        except tomllib.TOMLDecodeError:
            gait = None
    try:
        if gait is None:
            raise MusclegaitError("no gait recorded")
        return biped_of(gait)
    except MusclegaitError as exc:
        raise MusclegaitError(f"{run.path}: cannot load the run's biped ({exc}); name it with "
                              "--model GAIT|BIPED.toml") from None


def _check_same_model(run: Run, biped: Biped) -> None:
    g, ours = run.geometry(), from_biped(biped)
    if (ours["joint_names"], ours["joint_type"], sorted(ours["body_names"])) != \
            (g["joint_names"], g["joint_type"], sorted(g["body_names"])):
        raise MusclegaitError(f"{run.path}: biped {biped.name!r} is not the run's model "
                              f"(its joints: {', '.join(g['joint_names'])})")


def write_sto(run: Run, rollout: int, out) -> Path:
    """OpenSim storage file of the muscle activations of one rollout (columns: muscle names)."""
    rec = _rollout(run, rollout, ["activation"])
    _write_storage(out, ".sto", f"{Path(run.path).stem} rollout {rec.id} activations",
                   run.geometry()["muscle_names"], rec.trajectory["activation"],
                   rec.trajectory["time"], in_degrees=False)
    return Path(out)


def read_storage(path) -> tuple[dict, list[str], np.ndarray]:
    """Parse an OpenSim .mot/.sto file: (header {key: value}, column names, (nRows, nColumns))."""
    lines = Path(path).read_text().splitlines()
    end = lines.index("endheader")
    header = dict(line.split("=", 1) for line in lines[:end] if "=" in line)
    names = lines[end + 1].split("\t")
    data = np.array([[float(x) for x in line.split("\t")] for line in lines[end + 2:] if line])
    return header, names, data.reshape(-1, len(names))


def _rollout(run: Run, rollout: int, channels):
    rec = run.rollout(rollout, channels)
    if rec.trajectory is None:
        raise MusclegaitError(f"{run.path}: rollout {rec.id} has no logged trajectory")
    return rec


def _write_storage(out, suffix, name, names, data, time, in_degrees: bool) -> None:
    """The OpenSim Storage text format: header, `endheader`, tab-separated labelled columns."""
    head = [f"name={name}", "version=1", f"nRows={len(time)}", f"nColumns={len(names) + 1}",
            f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(["time", *names])]
    with atomic_output(out, (suffix,)) as tmp:
        np.savetxt(tmp, np.column_stack([time, data]), delimiter="\t", fmt="%.9g",
                   header="\n".join(head), comments="")
