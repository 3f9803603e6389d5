"""The `musclegait-run` HDF5 format: name, version, paths, the channel-group registry, records.

One file per optimization run (written by `storage.writer.RunWriter`, read by `storage.reader.Run`):

    /  attrs: format, version, created, software (JSON), platform, seed, experiment_text,
              param_names, term_names, groups, channels, rate_hz, dims (JSON), meta (JSON)
    /committed_generations   () int64: generations fully written; written last, readers trust it
    /geometry/...            the model's display geometry (`storage.geometry`), no simulator needed
    /generations/<column>    one row per generation (GENERATION_COLUMNS), the driver's checkpoint
                             included (CHECKPOINT_COLUMNS: data, never code)
    /rollouts/<column>       one row per rollout (ROLLOUT_COLUMNS); traj_start/traj_length index
    /trajectory/<channel>    (rows, *per-step shape): all rollouts' samples concatenated in time
    /scenarios/name, /scenarios/conditions (JSON)    only in a run with scenarios: one row per
                             scenario; attrs aggregate; its rollouts add SCENARIO_COLUMNS

Per-step channel shapes use named dims: model dims (nb bodies, nj joints, nq/nv coordinates/
velocities, nm muscles) resolved from the geometry, and fixed dims `xyz` 3, `wxyz` 4, `foot` 2
and those controller families register (`reflex_term`, the reflex laws' terms; simkit.channels).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from gaits.errors import MusclegaitError
from simkit import channels
from simkit.rollout import RolloutBase

FORMAT = "musclegait-run"
# 2: checkpoints as data (CHECKPOINT_COLUMNS). Files of version 1 hold them as pickles in a
# `checkpoint` column (vlen bytes): they read as before, but are never resumed or appended to
# (unpickling a file's bytes can run any code).
VERSION = 2
PICKLED_CHECKPOINTS = 1             # the last version whose checkpoints are pickles

COMMITTED = "committed_generations"
GEOMETRY = "geometry"
GENERATIONS = "generations"
ROLLOUTS = "rollouts"
SCENARIOS = "scenarios"
TRAJECTORY = "trajectory"

MODEL_DIMS = channels.MODEL_DIMS
FIXED_DIMS = channels.DIMS          # live: a controller family may register more

# Trajectory chunks hold TRAJ_CHUNK_ROWS samples; each generation starts on a chunk boundary, so a
# committed (compressed) chunk is never rewritten by a later generation (crash safety).
TRAJ_CHUNK_ROWS = 512
TABLE_CHUNK_ROWS = 256              # rollout/generation tables: uncompressed, rewritten in place
COMPRESSION = {"compression": "lzf", "shuffle": True}   # chosen by `python -m optimize.bench.sizes`


# The channels and their groups are simkit's registry (simkit.channels: name, per-step shape,
# dtype, unit, description), shared, not copied: a group a controller family registers after
# this module was imported is in them too.
Channel = channels.Channel
TIME = channels.TIME_CHANNEL
GROUPS: dict[str, tuple[Channel, ...]] = channels.GROUPS
MUSCLE_GROUPS = channels.MUSCLE_GROUPS
CHANNELS: dict[str, Channel] = channels.CHANNELS

# Per-rollout table: column -> (dtype, per-row shape); "D" params, "K" objective terms.
ROLLOUT_COLUMNS = {
    "id": ("i8", ()), "generation": ("i8", ()), "index": ("i4", ()),
    "params": ("f8", ("D",)), "fitness": ("f8", ()), "terms": ("f8", ("K",)),
    "failure": ("str", ()), "failure_time": ("f8", ()), "duration": ("f8", ()),
    "wall_time": ("f8", ()), "traj_start": ("i8", ()), "traj_length": ("i8", ()),
}
# Rollout columns of a run with scenarios (files without them read as candidate = id,
# scenario = -1, rollout_fitness = fitness): there each candidate (parameter vector) runs once
# per scenario; `fitness` is the candidate's aggregated fitness, what the driver ranked, on each
# of its rollouts, and `rollout_fitness` the rollout's own under its scenario.
SCENARIO_COLUMNS = {"candidate": ("i8", ()), "scenario": ("i4", ()), "rollout_fitness": ("f8", ())}
# The optimizer's checkpoint of a generation (its driver's `state()`: named arrays and JSON
# attributes), one row per generation: `state` is JSON {"attrs": {...}, "arrays": [[name,
# dtype, shape], ...]}, the arrays' values in order, flattened, in `state_float` (float64
# arrays) and `state_int` (CHECKPOINT_INT_DTYPES, as int64). Nothing in it is code.
CHECKPOINT_COLUMNS = {"state": ("str", ()), "state_float": ("f8[]", ()), "state_int": ("i8[]", ())}
CHECKPOINT_INT_DTYPES = ("int64", "int32", "uint32", "bool")
# Per-generation table; a generation's trajectory rows start on a chunk boundary;
# rerun_rollouts: how many of its rollouts were run again because a worker died (files of
# version 1 written before it existed read as 0).
GENERATION_COLUMNS = {
    "generation": ("i8", ()), "first_rollout": ("i8", ()), "n_rollouts": ("i8", ()),
    "traj_start": ("i8", ()), "traj_rows": ("i8", ()), "committed_at": ("f8", ()),
    **CHECKPOINT_COLUMNS, "rerun_rollouts": ("i8", ()),
}
# Version 1's: the checkpoint a pickle (rerun_rollouts may be missing).
GENERATION_COLUMNS_V1 = {**{k: v for k, v in GENERATION_COLUMNS.items()
                            if k not in CHECKPOINT_COLUMNS}, "checkpoint": ("bytes", ())}


@dataclass(kw_only=True)
class ScoredRollout(RolloutBase):
    """A rollout with its fitness (lower is better) and the wall-clock seconds spent simulating
    it: what an optimization worker returns for each parameter vector."""
    fitness: float
    wall_time: float = 0.0


@dataclass(kw_only=True)
class RolloutRecord(ScoredRollout):
    """One rollout as logged: its id, generation, index in the generation and params (D,);
    terms {term name: float}; trajectory {channel: (T, ...)} including "time" (T,), or None.
    In a run with scenarios also its candidate's number, its scenario's index and its own
    fitness (`fitness` being the candidate's aggregate; see SCENARIO_COLUMNS)."""
    id: int
    generation: int
    index: int
    params: np.ndarray
    candidate: int = -1
    scenario: int = -1
    rollout_fitness: float = math.nan


def channels_of(groups) -> tuple[Channel, ...]:
    """The channels logged for `groups`, "time" first (none when no group is logged)."""
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise MusclegaitError(f"unknown channel group {unknown[0]!r} (known: {', '.join(GROUPS)})")
    chans = [c for g in groups for c in GROUPS[g]]
    return (TIME, *chans) if chans else ()


def resolve_shape(shape: tuple[str, ...], dims: dict) -> tuple[int, ...]:
    """Per-step shape in ints: model dims from `dims` ({"nb": 15, ...}), fixed dims by size."""
    return tuple(len(FIXED_DIMS[d]) if d in FIXED_DIMS else int(dims[d]) for d in shape)


def dim_labels(dim: str, geometry: dict) -> list[str]:
    """Names of the entries along `dim` (for CSV headers): body/joint/muscle names, x/y/z, ..."""
    if dim in FIXED_DIMS:
        return list(FIXED_DIMS[dim])
    names = {"nb": "body_names", "nj": "joint_names", "nm": "muscle_names"}.get(dim)
    if names:
        return list(geometry[names])
    return [f"{dim[1]}{i}" for i in range(int(geometry[dim]))]    # nq -> q0.., nv -> v0..


class Checkpoint(NamedTuple):
    """A driver's state as a run file holds it: {name: ndarray} and a JSON-able dict."""
    arrays: dict
    attrs: dict


def encode_checkpoint(checkpoint) -> tuple[str, np.ndarray, np.ndarray]:
    """(state JSON, float64 values, int64 values) of an (arrays, attrs) pair, as stored in
    CHECKPOINT_COLUMNS; MusclegaitError for what they cannot hold."""
    arrays, attrs = checkpoint
    table, floats, ints = [], [], []
    for name, a in arrays.items():
        a = np.asarray(a)
        if a.dtype.name == "float64":
            floats.append(a.ravel())
        elif a.dtype.name in CHECKPOINT_INT_DTYPES:
            ints.append(a.ravel().astype(np.int64))
        else:
            raise MusclegaitError(f"checkpoint array {name!r}: dtype {a.dtype} (a run file "
                                  f"holds float64 and {', '.join(CHECKPOINT_INT_DTYPES)})")
        table.append([str(name), a.dtype.name, list(a.shape)])
    try:
        text = json.dumps({"attrs": attrs, "arrays": table})
    except (TypeError, ValueError) as exc:
        raise MusclegaitError(f"checkpoint attributes are not JSON: {exc}") from None
    join = lambda parts, dt: np.concatenate(parts) if parts else np.zeros(0, dt)  # noqa: E731
    return text, join(floats, np.float64), join(ints, np.int64)


def decode_checkpoint(text: str, floats: np.ndarray, ints: np.ndarray) -> Checkpoint:
    """The Checkpoint that encode_checkpoint stored; ValueError saying what is wrong."""
    try:
        state = json.loads(text)
    except (TypeError, ValueError):
        raise ValueError("its state is not valid JSON") from None
    if not (isinstance(state, dict) and isinstance(state.get("attrs"), dict)
            and isinstance(state.get("arrays"), list)):
        raise ValueError("its state is not a JSON object with attrs and arrays")
    arrays, at = {}, {"f": 0, "i": 0}
    for entry in state["arrays"]:
        if not (isinstance(entry, list) and len(entry) == 3 and isinstance(entry[0], str)
                and entry[1] in ("float64", *CHECKPOINT_INT_DTYPES) and isinstance(entry[2], list)
                and all(_is_integer(n) and n >= 0 for n in entry[2])):
            raise ValueError(f"array entry {shown(entry)!r} is not [name, dtype, shape]")
        name, dtype, shape = entry
        size = math.prod(shape)
        kind, source = ("f", floats) if dtype == "float64" else ("i", ints)
        if at[kind] + size > len(source):
            raise ValueError(f"array {name!r} {tuple(shape)} runs past the stored values")
        values = source[at[kind]:at[kind] + size]
        at[kind] += size
        if dtype != "float64" and np.any(values != values.astype(dtype).astype(np.int64)):
            raise ValueError(f"array {name!r}: values outside {dtype}")
        arrays[name] = values.astype(dtype).reshape(shape)
    if at["f"] != len(floats) or at["i"] != len(ints):
        raise ValueError("more values stored than its arrays hold")
    return Checkpoint(arrays, state["attrs"])


def pickled_checkpoints(version: int) -> str:
    """Why a run file of format `version` (<= PICKLED_CHECKPOINTS) is never resumed, in words."""
    return (f"written in run-file format {version}, whose optimizer checkpoints are pickles "
            "(which can run any code when loaded): it cannot be resumed or appended to; "
            "browse, show, plot, replay and export read it, and `musclegait optimize` runs its "
            "experiment again")


class DamagedRunFile(MusclegaitError):
    """A run file whose structure contradicts itself (or that was read while it changed)."""


def committed_extents(f) -> dict:
    """Committed rows per table group of an open run file: {GENERATIONS: n, ROLLOUTS: n,
    TRAJECTORY: n}. Rows past these belong to a generation that was being written.
    DamagedRunFile when the counter and the tables disagree."""
    raw = f[COMMITTED][()]
    if not _is_integer(raw):
        raise DamagedRunFile(f"{f.filename}: damaged run file ({COMMITTED} is {shown(raw)!r}, "
                             "not an integer)")
    n_gen = int(raw)
    keys = ("first_rollout", "n_rollouts", "traj_start", "traj_rows")
    rows = min(len(f[GENERATIONS][k]) for k in keys)
    if not 0 <= n_gen <= rows:
        raise DamagedRunFile(f"{f.filename}: damaged run file ({COMMITTED} is {n_gen}, but it "
                             f"holds {rows} generation row{'s' * (rows != 1)})")
    if n_gen == 0:
        return {GENERATIONS: 0, ROLLOUTS: 0, TRAJECTORY: 0}
    g = {k: int(f[GENERATIONS][k][n_gen - 1]) for k in keys}
    ext = {GENERATIONS: n_gen, ROLLOUTS: g["first_rollout"] + g["n_rollouts"],
           TRAJECTORY: g["traj_start"] + g["traj_rows"]}
    for group, column in ((ROLLOUTS, "id"), (TRAJECTORY, "time")):
        if column in f[group] and not 0 <= ext[group] <= len(f[group][column]):
            raise DamagedRunFile(f"{f.filename}: damaged run file (generation {n_gen - 1} ends "
                                 f"at row {ext[group]} of {group}, which has "
                                 f"{len(f[group][column])})")
    return ext


def shown(v):
    """An HDF5 attribute or dataset value as plain Python, for a message."""
    if isinstance(v, bytes):
        return v.decode(errors="replace")
    return v.tolist() if isinstance(v, (np.ndarray, np.generic)) else v


def _is_integer(v) -> bool:
    v = v[()] if isinstance(v, np.ndarray) and v.shape == () else v
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def check_format(attrs, path) -> int:
    """The file's format version; MusclegaitError when it is not ours, is newer than VERSION or
    is not a whole number (a tampered or damaged file)."""
    fmt = attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if not isinstance(fmt, str) or fmt != FORMAT:
        raise MusclegaitError(f"{path}: not a musclegait run file (an HDF5 file without "
                              f"format={FORMAT!r})")
    version = attrs.get("version")
    if version is None:
        raise MusclegaitError(f"{path}: {FORMAT} file without a format version")
    if not _is_integer(version):
        raise MusclegaitError(f"{path}: {FORMAT} file with format version {shown(version)!r}, "
                              "not a whole number (a damaged or edited file)")
    version = int(version)
    if version < 1:
        raise MusclegaitError(f"{path}: {FORMAT} file without a valid format version "
                              f"({version})")
    if version > VERSION:
        raise MusclegaitError(f"{path}: written in {FORMAT} format version {version}, newer than "
                              f"this musclegait reads ({VERSION}); upgrade musclegait")
    return version
