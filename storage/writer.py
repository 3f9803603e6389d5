"""RunWriter: the single writer of a run file (the optimization driver).

Crash safety (measured on h5py 3.16 / HDF5 2.0):
- the file is written in SWMR mode, so readers (`storage.reader.Run`) follow it live;
- `write_generation` appends a whole generation, flushes, then writes `committed_generations`
  and flushes again: a reader, or a resume after SIGKILL, trusts only committed rows;
- trajectory chunks never straddle generations, so a compressed chunk of a committed
  generation is never rewritten;
- a SIGKILLed writer leaves the SWMR flag set (no read-write open possible); `open_append`
  then copies the committed part into a fresh file and atomically replaces the old one;
- an OFD lock on the file (Linux; it does not block HDF5's own locks) keeps a second writer out.
By default a generation is committed in a background thread (compression is the main cost), so
logging overlaps the next generation's evaluation; `wait()` blocks until it is on disk.
"""
from __future__ import annotations

import fcntl
import json
import os
import platform
import struct
import sys
import threading
import time
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import h5py
import numpy as np

from gaits.errors import MusclegaitError
from storage import geometry as geom
from storage.schema import (COMMITTED, COMPRESSION, FORMAT, GENERATION_COLUMNS, GENERATIONS,
                            GEOMETRY, MUSCLE_GROUPS, ROLLOUT_COLUMNS, ROLLOUTS, SCENARIO_COLUMNS,
                            SCENARIOS, TABLE_CHUNK_ROWS, TRAJ_CHUNK_ROWS, TRAJECTORY, VERSION,
                            RolloutRecord, channels_of, committed_extents, resolve_shape)

COPY_ROWS = 1 << 16                 # rows per block when rebuilding a file


class RunWriter:
    """Appends generations of rollouts to a run file. Use `create` or `open_append`."""

    def __init__(self, path: Path, f: h5py.File, lock_fd: int, background: bool):
        self.path, self._f, self._lock, self.background = path, f, lock_fd, background
        self._job: threading.Thread | None = None
        self._error: BaseException | None = None
        a = f.attrs
        self.param_names = json.loads(a["param_names"])
        self.term_names = json.loads(a["term_names"])
        self.dims = json.loads(a["dims"])
        self.channels = channels_of(json.loads(a["groups"]))
        self._shapes = {c.name: resolve_shape(c.shape, self.dims) for c in self.channels}
        ext = committed_extents(f)
        for group, n in ext.items():                  # drop an uncommitted tail
            for ds in f[group].values():
                if ds.shape[0] > n:
                    ds.resize(n, axis=0)
        self._generations, self._rows, self._traj_end = (
            ext[GENERATIONS], ext[ROLLOUTS], ext[TRAJECTORY])
        gens = f[GENERATIONS]["generation"]
        self._last = int(gens[self._generations - 1]) if self._generations else None
        self._ids = set(f[ROLLOUTS]["id"][: self._rows].tolist())
        self.n_scenarios = len(f[SCENARIOS]["name"]) if SCENARIOS in f else 0
        _add_missing_columns(f[GENERATIONS], self._generations)
        f.swmr_mode = True

    @classmethod
    def create(cls, path, *, experiment_text: str, seed: int, geometry: dict,
               param_names, term_names, groups, rate_hz: float, meta: dict | None = None,
               overwrite: bool = False, background: bool = True, scenarios=None,
               aggregate: str = "") -> "RunWriter":
        """A new run file. geometry: `storage.geometry.from_biped(...)`; groups: channel groups
        (keys of `storage.schema.GROUPS`) logged at rate_hz; meta: extra JSON-able info;
        background: commit generations in a writer thread (see write_generation);
        scenarios: [(name, conditions: JSON-able dict)] of a robust optimization, aggregated by
        `aggregate` (its records then carry candidate, scenario and rollout_fitness)."""
        path = Path(path)
        if path.exists() and not overwrite:
            raise MusclegaitError(f"{path}: already exists (resume it, or choose another --out)")
        if not path.parent.is_dir():
            raise MusclegaitError(f"{path.parent}: no such directory")
        g = geom.check(geometry)
        dims = geom.dims(g)
        groups = list(groups)
        channels = channels_of(groups)
        if dims["nm"] == 0 and set(groups) & set(MUSCLE_GROUPS):
            raise MusclegaitError(f"channel groups {', '.join(MUSCLE_GROUPS)} need muscles "
                                  "in the geometry")
        if not rate_hz > 0:
            raise MusclegaitError(f"logging rate must be positive, got {rate_hz}")
        param_names, term_names = _names(param_names, "parameter"), _names(term_names, "term")
        try:
            meta_json = json.dumps(meta or {})
            scenarios = [(str(n), json.dumps(c)) for n, c in scenarios or ()]
        except TypeError as exc:
            raise MusclegaitError(f"run meta or scenarios not JSON-serializable: {exc}") from None
        _names([n for n, _ in scenarios], "scenario")
        attrs = {
            "format": FORMAT, "version": VERSION,
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "software": json.dumps(_software()), "platform": platform.platform(),
            "host": platform.node(), "seed": int(seed), "experiment_text": str(experiment_text),
            "param_names": json.dumps(param_names), "term_names": json.dumps(term_names),
            "groups": json.dumps(groups), "channels": json.dumps([c.name for c in channels]),
            "rate_hz": float(rate_hz), "dims": json.dumps(dims), "meta": meta_json,
        }
        old = _lock(path) if path.exists() else None  # overwrite: not under a live writer
        tmp = _tmp_path(path)
        try:
            with h5py.File(tmp, "w", libver="latest") as f:
                f.attrs.update(attrs)
                geom.write(f.create_group(GEOMETRY), g)
                f.create_dataset(COMMITTED, data=np.int64(0))
                sizes = {"D": len(param_names), "K": len(term_names)}
                t = f.create_group(ROLLOUTS)
                columns = {**ROLLOUT_COLUMNS, **(SCENARIO_COLUMNS if scenarios else {})}
                for name, (dt, shape) in columns.items():
                    _table(t, name, dt, tuple(sizes[s] for s in shape), TABLE_CHUNK_ROWS)
                if scenarios:
                    g = f.create_group(SCENARIOS)
                    g.attrs["aggregate"] = str(aggregate)
                    for k, col in enumerate(("name", "conditions")):
                        g.create_dataset(col, data=_objects(s[k] for s in scenarios),
                                         dtype=h5py.string_dtype())
                t = f.create_group(GENERATIONS)
                for name, (dt, shape) in GENERATION_COLUMNS.items():
                    _table(t, name, dt, shape, TABLE_CHUNK_ROWS)
                t = f.create_group(TRAJECTORY)
                for c in channels:
                    ds = _table(t, c.name, c.dtype, resolve_shape(c.shape, dims),
                                TRAJ_CHUNK_ROWS, **COMPRESSION)
                    ds.attrs.update(dims=json.dumps(c.shape), unit=c.unit, doc=c.doc)
            lock = _lock(tmp)
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
            if old is not None:
                os.close(old)
        try:
            return cls(path, h5py.File(path, "a", libver="latest"), lock, background)
        except BaseException:
            os.close(lock)
            raise

    @classmethod
    def open_append(cls, path, *, background: bool = True) -> "RunWriter":
        """Continue a run file after its last committed generation, also one left by a killed
        writer (whose uncommitted tail is dropped)."""
        from storage.reader import Run
        run = Run(path)                               # clear errors for bad files
        if run.meta["version"] != VERSION:
            raise MusclegaitError(f"{path}: format version {run.meta['version']} cannot be "
                                  f"appended to by this musclegait (version {VERSION})")
        path = Path(path)
        lock = _lock(path)
        try:
            try:
                f = h5py.File(path, "a", libver="latest")
            except BlockingIOError:
                raise MusclegaitError(f"{path}: open in another process (HDF5 file "
                                      "locking); try again") from None
            except OSError:                           # SWMR flag left by a killed writer
                lock = _rebuild(path, lock)
                f = h5py.File(path, "a", libver="latest")
            return cls(path, f, lock, background)
        except BaseException:
            os.close(lock)
            raise

    @property
    def generations(self) -> int:
        """Committed generations (after any pending commit)."""
        self.wait()
        return self._generations

    @property
    def last_generation(self) -> int | None:
        """The number of the last committed generation, None before the first."""
        self.wait()
        return self._last

    def write_generation(self, generation: int, records, checkpoint: bytes | None = None, *,
                         rerun_rollouts: int = 0) -> None:
        """Append one whole generation (its RolloutRecords) and the optimizer's checkpoint, then
        commit it: rows, trajectories and checkpoint, a flush, then committed_generations, a
        flush. rerun_rollouts: how many were re-run after a worker died. Everything is
        validated and copied first; with `background` the writing runs in a thread while the
        caller goes on (the next call, `wait()` or `close()` waits for it)."""
        self.wait()
        if self._f is None:
            raise MusclegaitError(f"{self.path}: run writer is closed")
        batch = self._prepare(int(generation), list(records), checkpoint)
        batch["gen_row"]["rerun_rollouts"] = np.array([int(rerun_rollouts)])
        if self.background:
            self._job = threading.Thread(target=self._commit_in_thread, args=(batch,),
                                         name=f"RunWriter generation {batch['generation']}")
            self._job.start()
        else:
            try:
                self._commit(batch)
            except BaseException:
                self.close()
                raise

    def wait(self) -> None:
        """Block until every generation given to write_generation is committed; re-raise (and
        close the writer) if writing one failed."""
        if self._job is not None:
            self._job.join()
            self._job = None
        if self._error is not None:
            error, self._error = self._error, None
            self.close()
            raise error

    def close(self) -> None:
        """Commit what is pending, then close the file (idempotent)."""
        if self._job is not None:
            self.wait()
        if self._f is not None:
            self._f.close()
            os.close(self._lock)
            self._f = None

    def _prepare(self, generation: int, records: list, checkpoint) -> dict:
        """Validate a generation and lay it out as the arrays to append."""
        if self._last is not None and generation <= self._last:
            raise MusclegaitError(f"generation {generation} after generation "
                                  f"{self._last}: generations must increase")
        ids = [int(r.id) for r in records]
        again = sorted(i for i in set(ids) if ids.count(i) > 1 or i in self._ids)
        if again:
            raise MusclegaitError(f"rollout id {again[0]} logged twice")
        trajs = [self._check(r, generation) for r in records]
        lengths = np.array([len(t["time"]) if t else 0 for t in trajs], dtype=np.int64)
        total = int(lengths.sum())
        start = -(-self._traj_end // TRAJ_CHUNK_ROWS) * TRAJ_CHUNK_ROWS if total else self._traj_end
        n = len(records)
        cols = {
            "id": np.array(ids, dtype=np.int64), "generation": np.full(n, generation, np.int64),
            "index": np.array([r.index for r in records], dtype=np.int32),
            "params": np.reshape([np.asarray(r.params, float) for r in records],
                                 (n, len(self.param_names))),
            "fitness": np.array([r.fitness for r in records], dtype=float),
            "terms": np.reshape([[r.terms[k] for k in self.term_names] for r in records],
                                (n, len(self.term_names))),
            "failure": _objects(str(r.failure) for r in records),
            "failure_time": np.array([r.failure_time for r in records], dtype=float),
            "duration": np.array([r.duration for r in records], dtype=float),
            "wall_time": np.array([r.wall_time for r in records], dtype=float),
            "traj_start": start + np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64),
            "traj_length": lengths,
        }
        if self.n_scenarios:
            cols.update(candidate=np.array([r.candidate for r in records], dtype=np.int64),
                        scenario=np.array([r.scenario for r in records], dtype=np.int32),
                        rollout_fitness=np.array([r.rollout_fitness for r in records], dtype=float))
        gen_row = {k: np.array([v]) for k, v in {
            "generation": generation, "first_rollout": self._rows, "n_rollouts": n,
            "traj_start": start, "traj_rows": total, "committed_at": time.time()}.items()}
        gen_row["checkpoint"] = _objects([np.frombuffer(bytes(checkpoint or b""), np.uint8)])
        traj = {c.name: np.concatenate([t[c.name] for t in trajs if t]).astype(c.dtype)
                for c in self.channels} if total else {}
        return {"generation": generation, "ids": ids, "cols": cols, "gen_row": gen_row,
                "traj": traj, "start": start, "total": total}

    def _commit(self, b: dict) -> None:
        f = self._f
        _append(f[ROLLOUTS], self._rows, b["cols"])
        _append(f[GENERATIONS], self._generations, b["gen_row"])
        _append(f[TRAJECTORY], b["start"], b["traj"])
        f.flush()
        f[COMMITTED][()] = self._generations + 1
        f.flush()
        self._generations += 1
        self._last = b["generation"]
        self._rows += len(b["ids"])
        self._traj_end = b["start"] + b["total"]
        self._ids.update(b["ids"])

    def _commit_in_thread(self, b: dict) -> None:
        try:
            self._commit(b)
        except BaseException as exc:                  # re-raised by wait() in the caller
            self._error = exc

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _check(self, r: RolloutRecord, generation: int) -> dict | None:
        """Validate a record; its trajectory, or None when it has none."""
        where = f"rollout {r.id}"
        if r.generation != generation:
            raise MusclegaitError(f"{where}: generation {r.generation} in generation {generation}")
        if np.shape(r.params) != (len(self.param_names),):
            raise MusclegaitError(f"{where}: params have shape {np.shape(r.params)}, "
                                  f"expected ({len(self.param_names)},)")
        if self.n_scenarios and not 0 <= r.scenario < self.n_scenarios:
            raise MusclegaitError(f"{where}: scenario {r.scenario} of a run with "
                                  f"{self.n_scenarios} scenarios")
        if set(r.terms) != set(self.term_names):
            raise MusclegaitError(f"{where}: terms {sorted(r.terms)} differ from the run's "
                                  f"{sorted(self.term_names)}")
        return self._check_trajectory(r.trajectory, where)

    def _check_trajectory(self, traj: dict | None, where: str) -> dict | None:
        if not traj:
            return None
        want = set(self._shapes)
        if set(traj) != want:
            raise MusclegaitError(f"{where}: trajectory channels {sorted(traj)} differ from the "
                                  f"run's {sorted(want)}")
        n = len(traj["time"])
        for name, shape in self._shapes.items():
            if np.shape(traj[name]) != (n, *shape):
                raise MusclegaitError(f"{where}: channel {name} has shape "
                                      f"{np.shape(traj[name])}, expected {(n, *shape)}")
        return traj


def _names(names, what: str) -> list[str]:
    names = [str(n) for n in names]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise MusclegaitError(f"duplicate {what} name {dup[0]!r}")
    return names


def _software() -> dict:
    return {"musclegait": metadata.version("musclegait"), "numpy": np.__version__,
            "h5py": h5py.__version__, "hdf5": h5py.version.hdf5_version,
            "python": sys.version.split()[0]}


def _table(group, name, dtype, rowshape, chunk_rows, **filters):
    """An empty dataset extendable along axis 0: (0, *rowshape). (A zero-sized row dim is made
    unlimited, since HDF5 chunks must be positive and within the maximum shape.)"""
    dt = {"str": h5py.string_dtype(), "bytes": h5py.vlen_dtype(np.uint8)}.get(dtype, dtype)
    return group.create_dataset(name, shape=(0, *rowshape),
                                maxshape=(None, *(n or None for n in rowshape)), dtype=dt,
                                chunks=(chunk_rows, *(max(n, 1) for n in rowshape)), **filters)


def _add_missing_columns(group, n: int) -> None:
    """Generation columns added to the format since a file was written, as n zero rows."""
    for name, (dt, shape) in GENERATION_COLUMNS.items():
        if name not in group:
            _table(group, name, dt, shape, TABLE_CHUNK_ROWS).resize(n, axis=0)


def _append(group, at: int, columns: dict) -> None:
    """Write columns[name] into group[name] at rows [at, at + len)."""
    for name, values in columns.items():
        ds = group[name]
        ds.resize(at + len(values), axis=0)
        if h5py.check_vlen_dtype(ds.dtype) in (None, str):
            ds[at:] = values
        else:                                         # vlen bytes: one row at a time
            for i, v in enumerate(values):
                ds[at + i] = v


def _objects(items) -> np.ndarray:
    """A 1-D object array (for variable-length strings and bytes)."""
    items = list(items)
    out = np.empty(len(items), dtype=object)
    for i, x in enumerate(items):
        out[i] = x
    return out


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _lock(path: Path) -> int:
    """An exclusive OFD lock on `path`, the fd holding it. It is released when the fd closes or
    the process dies (children forked while it is open share it; forkserver/spawn ones do not)."""
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError as exc:
        raise MusclegaitError(f"{path}: cannot open for writing: {exc.strerror}") from None
    try:
        fcntl.fcntl(fd, fcntl.F_OFD_SETLK, struct.pack("hhqqi4x", fcntl.F_WRLCK, 0, 0, 0, 0))
    except OSError:
        os.close(fd)
        raise MusclegaitError(f"{path}: another process is writing this run file") from None
    return fd


def _rebuild(path: Path, lock: int) -> int:
    """Copy the committed part of a run file into a fresh one and atomically replace it;
    the fd holding the lock on the new file."""
    tmp = _tmp_path(path)
    try:
        with h5py.File(path, "r", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
            dst.attrs.update(src.attrs)
            src.copy(src[GEOMETRY], dst, GEOMETRY)
            if SCENARIOS in src:
                src.copy(src[SCENARIOS], dst, SCENARIOS)
            dst.create_dataset(COMMITTED, data=src[COMMITTED][()])
            for group, n in committed_extents(src).items():
                out = dst.create_group(group)
                for name, ds in src[group].items():
                    _copy_rows(ds, out, name, n)
        new_lock = _lock(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    os.close(lock)
    return new_lock


def _copy_rows(ds, group, name: str, n: int) -> None:
    """Copy rows [0, n) of dataset ds into a new dataset group[name] with the same layout."""
    out = group.create_dataset(name, shape=(0, *ds.shape[1:]), maxshape=ds.maxshape,
                               dtype=ds.dtype, chunks=ds.chunks, compression=ds.compression,
                               compression_opts=ds.compression_opts, shuffle=ds.shuffle)
    out.attrs.update(ds.attrs)
    for i in range(0, n, COPY_ROWS):
        _append(group, i, {name: ds[i:min(n, i + COPY_ROWS)]})
