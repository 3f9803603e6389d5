"""Run(path): a read-only, picklable handle on a run file.

It stores only the path and opens the file for each operation (a SWMR read while a writer
has it), so it can cross process and Ray boundaries and follows a file that is still being
written: every call sees the generations committed so far and nothing of the one in flight.
"""
from __future__ import annotations

import json
import os
import time
from contextlib import contextmanager

import h5py
import numpy as np

from gaits.errors import MusclegaitError
from storage import geometry as geom
from storage.schema import (CHANNELS, COMMITTED, GENERATION_COLUMNS, GENERATION_COLUMNS_V1,
                            GENERATIONS, GEOMETRY, GROUPS, MODEL_DIMS, PICKLED_CHECKPOINTS,
                            ROLLOUT_COLUMNS, ROLLOUTS, SCENARIO_COLUMNS, SCENARIOS, TRAJECTORY,
                            TIME, Checkpoint, DamagedRunFile, RolloutRecord, channels_of,
                            check_format, committed_extents, decode_checkpoint,
                            pickled_checkpoints, resolve_shape)

JSON_ATTRS = {"software": dict, "param_names": list, "term_names": list, "groups": list,
              "channels": list, "dims": dict, "meta": dict}     # attribute -> its JSON's type
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
LOCK_RETRIES = 20
READ_RETRIES = 6                    # reads of a live file before it is called damaged
RETRY_S = 0.03                      # the first wait between them (then 2x, 3x, ...)
SCALAR_COLUMNS = ("id", "generation", "index", "fitness", "failure_time", "duration", "wall_time",
                  "traj_length")


class Run:
    """A run file. Tables are numpy structured arrays; rollouts come back as RolloutRecords."""

    def __init__(self, path, *, locking: bool = True):
        """locking False: open without HDF5's file lock, for a reader that reopens the file
        all the time (the web page's poll): a locked read that happens to overlap a writer's
        open (create, resume) makes the writer fail, while SWMR reads need no lock."""
        self.path = os.fspath(path)
        self.locking = locking
        self._read(_check_layout)                     # fail early on a bad file

    def __repr__(self):
        return f"Run({self.path!r})"

    @property
    def meta(self) -> dict:
        """Self-description: format, version, created, software, platform, host, seed,
        experiment_text, param_names, term_names, groups, channels, rate_hz, dims, meta;
        plus committed_generations and n_rollouts so far."""
        return self._read(_meta)

    def generations(self) -> np.ndarray:
        """One row per committed generation: generation, n_rollouts, n_failed, best_fitness,
        best_id, median_fitness, committed_at (unix s), checkpoint_bytes, rerun_rollouts
        (re-run after a worker died)."""
        def read(f):
            n = committed_extents(f)[GENERATIONS]
            g = {k: f[GENERATIONS][k][:n] for k in ("generation", "first_rollout", "n_rollouts",
                                                   "committed_at")}
            sizes = _checkpoint_sizes(f, n)
            rerun = (f[GENERATIONS]["rerun_rollouts"][:n] if "rerun_rollouts" in f[GENERATIONS]
                     else np.zeros(n, np.int64))     # written before the column existed
            return n, g, sizes, rerun, _rollouts(f)
        n, g, sizes, rerun, roll = self._read(read)
        out = np.zeros(n, dtype=[("generation", "i8"), ("n_rollouts", "i8"), ("n_failed", "i8"),
                                 ("best_fitness", "f8"), ("best_id", "i8"),
                                 ("median_fitness", "f8"), ("committed_at", "f8"),
                                 ("checkpoint_bytes", "i8"), ("rerun_rollouts", "i8")])
        for i in range(n):
            r = roll[g["first_rollout"][i]: g["first_rollout"][i] + g["n_rollouts"][i]]
            fit = r["fitness"][np.isfinite(r["fitness"])]
            best = best_index(r["fitness"])
            out[i] = (g["generation"][i], len(r), int(np.sum(r["failure"] != "")),
                      r["fitness"][best] if best is not None else np.nan,
                      r["id"][best] if best is not None else -1,
                      np.median(fit) if len(fit) else np.nan, g["committed_at"][i], sizes[i],
                      rerun[i])
        return out

    def scenarios(self) -> list[dict]:
        """The scenarios of a robust optimization, in index order: {"name", "conditions"} (the
        experiment file's keys); [] for a run without scenarios."""
        def read(f):
            if SCENARIOS not in f:
                return []
            g = f[SCENARIOS]
            return [{"name": _text(n),
                     "conditions": _json(_text(c), "scenario conditions", self.path)}
                    for n, c in zip(g["name"][()], g["conditions"][()])]
        return self._read(read)

    def aggregate(self) -> str:
        """How a candidate's per-scenario fitness was aggregated ("" without scenarios)."""
        return self._read(lambda f: _text(f[SCENARIOS].attrs["aggregate"]) if SCENARIOS in f
                          else "")

    def rollouts(self, generation: int | None = None, failure: str | None = None) -> np.ndarray:
        """Committed rollouts in logging order, optionally of one generation and/or one failure
        reason ("" = not failed). Fields: id, generation, index, fitness, failure (str),
        failure_time, duration, wall_time, traj_length, candidate, scenario, rollout_fitness,
        params (D,), terms (K,). Without scenarios candidate = id, scenario = -1 and
        rollout_fitness = fitness; with them fitness is the candidate's (storage.schema)."""
        out = self._read(_rollouts)
        keep = np.ones(len(out), dtype=bool)
        if generation is not None:
            keep &= out["generation"] == generation
        if failure is not None:
            keep &= out["failure"] == failure
        return out[keep]

    def rollout(self, id: int, channels=None) -> RolloutRecord:
        """One rollout with its trajectory: `channels` (default: all logged) plus "time",
        or trajectory None when it logged none."""
        def read(f):
            meta = _meta(f)
            logged = meta["channels"]
            wanted = logged if channels is None else list(channels)
            for c in wanted:
                if c not in logged:
                    what = "not logged in this run" if c in CHANNELS else "an unknown channel"
                    raise MusclegaitError(f"{self.path}: {c!r} is {what} (logged: "
                                          f"{', '.join(logged) or 'none'})")
            n = meta["n_rollouts"]
            row = np.flatnonzero(f[ROLLOUTS]["id"][:n] == int(id))
            if len(row) == 0:
                raise MusclegaitError(f"{self.path}: no rollout with id {id}")
            t, i = f[ROLLOUTS], int(row[0])
            start, length = int(t["traj_start"][i]), int(t["traj_length"][i])
            traj = None
            if length and wanted:
                traj = {c: f[TRAJECTORY][c][start:start + length]
                        for c in dict.fromkeys(["time", *wanted])}
            fit = float(t["fitness"][i])
            scenario = ({"candidate": int(t["candidate"][i]), "scenario": int(t["scenario"][i]),
                         "rollout_fitness": float(t["rollout_fitness"][i])} if "scenario" in t
                        else {"candidate": int(t["id"][i]), "rollout_fitness": fit})
            return RolloutRecord(
                id=int(t["id"][i]), generation=int(t["generation"][i]), index=int(t["index"][i]),
                params=t["params"][i], fitness=fit,
                terms=dict(zip(meta["term_names"], t["terms"][i].tolist())),
                failure=_text(t["failure"][i]), failure_time=float(t["failure_time"][i]),
                duration=float(t["duration"][i]),
                wall_time=float(t["wall_time"][i]), trajectory=traj, **scenario)
        return self._read(read)

    def best(self, channels=None) -> RolloutRecord:
        """The rollout of lowest finite fitness (the first on ties), with its trajectory."""
        return self.rollout(self.best_id(), channels)

    def best_id(self) -> int:
        r = self.rollouts()
        best = best_index(r["fitness"])
        if best is None:
            raise MusclegaitError(f"{self.path}: no rollout with a finite fitness yet")
        return int(r["id"][best])

    def checkpoint(self, generation: int = -1) -> Checkpoint:
        """The optimizer state stored with a generation (by number; negative counts from the
        last committed generation): its driver's arrays and attributes. Files of format 1,
        whose checkpoints are pickles, are refused (storage.schema.PICKLED_CHECKPOINTS)."""
        def read(f):
            version = check_format(f.attrs, self.path)
            if version <= PICKLED_CHECKPOINTS:
                raise MusclegaitError(f"{self.path}: {pickled_checkpoints(version)}")
            n = committed_extents(f)[GENERATIONS]
            gens = f[GENERATIONS]["generation"][:n]
            rows = np.flatnonzero(gens == generation) if generation >= 0 else (
                [n + generation] if n + generation >= 0 else [])
            if len(rows) == 0:
                raise MusclegaitError(f"{self.path}: no committed generation {generation}")
            g = f[GENERATIONS]
            return int(gens[rows[0]]), *(g[k][rows[0]] for k in ("state", "state_float", "state_int"))
        number, text, floats, ints = self._read(read)
        text = _text(text)
        if not text:
            raise MusclegaitError(f"{self.path}: generation {number} has no checkpoint")
        try:
            return decode_checkpoint(text, np.asarray(floats), np.asarray(ints))
        except ValueError as exc:
            raise DamagedRunFile(f"{self.path}: damaged run file (the checkpoint of generation "
                                 f"{number}: {exc})") from None

    def geometry(self) -> dict:
        """The stored model geometry (see storage.geometry)."""
        return self._read(lambda f: geom.read(f[GEOMETRY]))

    def _read(self, fn):
        """fn(open file). A read that fails on a file a writer has open (or that changed while
        it was read) is tried again, READ_RETRIES times, before the file is called damaged: a
        read without HDF5's lock can meet a writer's open or flush half-way."""
        for attempt in range(READ_RETRIES):
            before = _stamp(self.path)
            try:
                with self._open() as f:
                    return fn(f)
            except MusclegaitError as exc:
                if not isinstance(exc, DamagedRunFile):
                    raise
                problem = exc
            except (OSError, KeyError, ValueError, IndexError, TypeError, RuntimeError) as exc:
                if not isinstance(exc, (OSError, KeyError)) and not _from_h5py(exc):
                    raise                             # ours: a bug, not the file's
                problem = DamagedRunFile(f"{self.path}: damaged run file ({_reason(exc)})")
            if attempt + 1 == READ_RETRIES or not (
                    _being_written(self.path) or _stamp(self.path) != before):
                raise problem from None
            time.sleep(RETRY_S * (attempt + 1))

    @contextmanager
    def _open(self):
        p = self.path
        if not os.path.isfile(p):
            raise MusclegaitError(f"{p}: no such run file")
        f = _open_file(p, self.locking)
        try:
            check_format(f.attrs, p)
            if COMMITTED not in f:
                raise DamagedRunFile(f"{p}: damaged run file (no {COMMITTED})")
            yield f
        except KeyError as exc:
            raise DamagedRunFile(f"{p}: damaged run file ({exc})") from None
        finally:
            f.close()


def _stamp(path: str):
    """What changes when a file is written: inode, size, modification time."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def _from_h5py(exc: BaseException) -> bool:
    """The error was raised inside h5py (reading the file), not by our own code."""
    tb, where = exc.__traceback__, ""
    while tb is not None:
        where, tb = tb.tb_frame.f_code.co_filename, tb.tb_next
    return "h5py" in where


def _reason(exc: BaseException) -> str:
    """An error met reading a file, in a few words: h5py's reason in parentheses, else the
    exception's type and text."""
    text = str(exc)
    if isinstance(exc, OSError) and "(" in text:
        return text.split("(", 1)[-1].rstrip(")")
    return f"{type(exc).__name__}: {text}"


def _open_file(path: str, locking: bool = True) -> h5py.File:
    """Open for reading: SWMR while a writer has the file (live or killed), else a plain read
    (a SWMR read of a truncated file can hang, HDFGroup/hdf5#1707). Retries briefly while a
    writer holds HDF5's lock (between its open and the start of SWMR mode)."""
    for _ in range(LOCK_RETRIES):
        try:
            return h5py.File(path, "r", swmr=_being_written(path), locking=locking)
        except BlockingIOError:
            time.sleep(0.05)
        except OSError as exc:
            if not h5py.is_hdf5(path):
                raise MusclegaitError(f"{path}: not an HDF5 file (truncated or another "
                                      "format)") from None
            reason = str(exc).split("(", 1)[-1].rstrip(")")
            raise DamagedRunFile(f"{path}: damaged or truncated HDF5 file ({reason})") from None
    raise MusclegaitError(f"{path}: locked by another process (HDF5 file locking)")


def _being_written(path: str) -> bool:
    """The superblock (v2/v3) has its write or SWMR-write flag set: a writer has the file open,
    or was killed with it open. A file cut inside those 12 bytes is not (h5py then refuses it)."""
    with open(path, "rb") as fh:
        head = fh.read(12)
    return (len(head) == 12 and head[:8] == HDF5_SIGNATURE and head[8] >= 2
            and bool(head[11] & 0x05))


def _meta(f) -> dict:
    m = {k: _text(v) for k, v in f.attrs.items()}
    path = f.filename
    for k, kind in JSON_ATTRS.items():
        if k not in m:
            raise DamagedRunFile(f"{path}: damaged run file (no attribute {k!r})")
        m[k] = _json(m[k], f"attribute {k!r}", path)
        if not isinstance(m[k], kind) or (kind is list and not all(isinstance(x, str)
                                                                   for x in m[k])):
            what = "a list of names" if kind is list else "a JSON object"
            raise DamagedRunFile(f"{path}: damaged run file (attribute {k!r} is not {what})")
    m["version"] = check_format(f.attrs, path)
    try:
        m["seed"], m["rate_hz"] = int(m["seed"]), float(m["rate_hz"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DamagedRunFile(f"{path}: damaged run file (attribute seed or rate_hz: "
                             f"{_reason(exc)})") from None
    if not (set(m["dims"]) == set(MODEL_DIMS) and all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in m["dims"].values())):
        raise DamagedRunFile(f"{path}: damaged run file (attribute 'dims' is not a count of "
                             f"each of {', '.join(MODEL_DIMS)})")
    ext = committed_extents(f)
    m["committed_generations"], m["n_rollouts"] = ext[GENERATIONS], ext[ROLLOUTS]
    return m


def _check_layout(f) -> None:
    """Every dataset the schema names for this file, with its dtype, per-row shape and (at
    least) its committed rows, and a geometry that agrees with the file's dims: a
    DamagedRunFile naming the first that is not."""
    m, path = _meta(f), f.filename
    channels, foreign = _registered_channels(m, path)
    ext = committed_extents(f)
    sizes = {"D": len(m["param_names"]), "K": len(m["term_names"])}
    rollouts = {**ROLLOUT_COLUMNS, **(SCENARIO_COLUMNS if SCENARIOS in f else {})}
    v1 = m["version"] <= PICKLED_CHECKPOINTS
    generations = GENERATION_COLUMNS_V1 if v1 else GENERATION_COLUMNS
    expected = [(ROLLOUTS, n, dt, tuple(sizes[d] for d in shape))
                for n, (dt, shape) in rollouts.items()]
    expected += [(GENERATIONS, n, dt, shape) for n, (dt, shape) in generations.items()
                 if not (v1 and n == "rerun_rollouts" and n not in f[GENERATIONS])]
    expected += [(TRAJECTORY, c.name, c.dtype, resolve_shape(c.shape, m["dims"]))
                 for c in channels]
    for group, name, dtype, shape in expected:
        ds, where = f.get(f"{group}/{name}"), f"{group}/{name}"
        problem = (
            "missing" if not isinstance(ds, h5py.Dataset) else
            f"holds {_dtype_words(ds.dtype)}, not {_dtype_words(dtype)}"
            if not _dtype_is(ds.dtype, dtype) else
            f"has shape {ds.shape}, not (rows, {', '.join(map(str, shape))})".replace(", )", ")")
            if ds.ndim != 1 + len(shape) or ds.shape[1:] != shape else
            f"has {len(ds)} rows, {ext[group]} committed" if len(ds) < ext[group] else "")
        if problem:
            raise DamagedRunFile(f"{path}: damaged run file ({where} {problem})")
    for name in foreign:                 # as stored: their shapes and dtypes are not known here
        ds = f.get(f"{TRAJECTORY}/{name}")
        if not isinstance(ds, h5py.Dataset) or ds.ndim == 0 or len(ds) < ext[TRAJECTORY]:
            raise DamagedRunFile(f"{path}: damaged run file ({TRAJECTORY}/{name} missing or short)")
    try:
        g = geom.check(geom.read(f[GEOMETRY]))
    except (MusclegaitError, KeyError, TypeError, ValueError, OSError) as exc:
        raise DamagedRunFile(f"{path}: damaged run file (its geometry: {_reason(exc)})") from None
    if geom.dims(g) != m["dims"]:
        raise DamagedRunFile(f"{path}: damaged run file (attribute 'dims' {m['dims']} does not "
                             f"match its geometry's {geom.dims(g)})")


def _registered_channels(m: dict, path) -> tuple[tuple, list[str]]:
    """(the Channels of the file's groups that this process knows, the names of the others).
    A group none registered here is a controller family's whose module is not imported (the
    family registers it, simkit.channels.register_group): its channels, those the file's
    `channels` attribute names beyond the known groups', are read as stored."""
    known = [g for g in m["groups"] if g in GROUPS]
    channels = channels_of(known)
    if len(known) == len(m["groups"]):
        foreign = []
        fits = m["channels"] == [c.name for c in channels]
    else:
        channels = channels or (TIME,)
        names = [c.name for c in channels]
        foreign = [c for c in m["channels"] if c not in names]
        if not foreign:
            unknown = next(g for g in m["groups"] if g not in GROUPS)
            raise DamagedRunFile(f"{path}: damaged run file (unknown channel group {unknown!r}, "
                                 "and no channel of it stored)")
        fits = [c for c in m["channels"] if c in names] == names
    if not fits:
        raise DamagedRunFile(f"{path}: damaged run file (attribute 'channels' is not the "
                             "channels of its groups)")
    return channels, foreign


def _dtype_is(dt, name: str) -> bool:
    vlen = h5py.check_vlen_dtype(dt)
    if name == "str":
        return h5py.check_string_dtype(dt) is not None
    if name.endswith("[]") or name == "bytes":
        want = np.dtype("u1" if name == "bytes" else name[:-2])
        return vlen is not None and vlen is not str and np.dtype(vlen) == want
    return vlen is None and dt == np.dtype(name)


def _dtype_words(dt) -> str:
    """A dtype (or a schema dtype name) in words: "int64", "strings", "variable-length float64"."""
    if isinstance(dt, str):
        return ("strings" if dt == "str" else "variable-length uint8" if dt == "bytes" else
                f"variable-length {np.dtype(dt[:-2])}" if dt.endswith("[]") else str(np.dtype(dt)))
    if h5py.check_string_dtype(dt) is not None:
        return "strings"
    vlen = h5py.check_vlen_dtype(dt)
    return f"variable-length {np.dtype(vlen)}" if vlen is not None else str(dt)


def _checkpoint_sizes(f, n: int) -> list[int]:
    """The bytes of each of the first n generations' checkpoints."""
    g = f[GENERATIONS]
    if "checkpoint" in g and "state" not in g:         # format 1: pickles
        return [len(c) for c in g["checkpoint"][:n]]
    return [len(_text(t).encode()) + 8 * (len(a) + len(b))
            for t, a, b in zip(g["state"][:n], g["state_float"][:n], g["state_int"][:n])]


def _json(text, what: str, path: str = ""):
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        raise DamagedRunFile(f"{path + ': ' if path else ''}damaged run file ({what} is not "
                             "valid JSON)") from None


def _rollouts(f) -> np.ndarray:
    n = committed_extents(f)[ROLLOUTS]
    t = f[ROLLOUTS]
    cols = {k: t[k][:n] for k in (*SCALAR_COLUMNS, "params", "terms")}
    cols["failure"] = np.array([_text(s) for s in t["failure"][:n]], dtype=object)
    if "scenario" in t:
        cols.update({k: t[k][:n] for k in ("candidate", "scenario", "rollout_fitness")})
    else:                                   # one rollout per candidate, under no scenario
        cols.update(candidate=cols["id"], scenario=np.full(n, -1, np.int32),
                    rollout_fitness=cols["fitness"])
    dtype = [(k, cols[k].dtype) for k in SCALAR_COLUMNS] + [("failure", object)]
    dtype += [(k, cols[k].dtype) for k in ("candidate", "scenario", "rollout_fitness")]
    dtype += [("params", "f8", cols["params"].shape[1:]), ("terms", "f8", cols["terms"].shape[1:])]
    out = np.zeros(n, dtype=dtype)
    for k in cols:
        out[k] = cols[k]
    return out


def best_index(fitness: np.ndarray) -> int | None:
    """Index of the lowest finite fitness (the first on ties), None when there is none."""
    finite = np.flatnonzero(np.isfinite(fitness))
    return int(finite[np.argmin(fitness[finite])]) if len(finite) else None


def _text(v):
    return v.decode() if isinstance(v, bytes) else v
