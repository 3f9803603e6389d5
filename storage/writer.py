"""RunWriter: the single writer of a run file (the optimization driver).

Crash safety (measured on h5py 3.16 / HDF5 2.0):
- the file is written in SWMR mode, so readers (`storage.reader.Run`) follow it live;
- `write_generation` appends a whole generation, flushes and syncs it to disk, then writes
  `committed_generations`, flushes and syncs again: a reader, or a resume after SIGKILL,
  trusts only committed rows, and a generation is reported committed only once it is on disk;
- trajectory chunks never straddle generations, so a compressed chunk of a committed
  generation is never rewritten;
- a SIGKILLed writer leaves the SWMR flag set (no read-write open possible); `open_append`
  then copies the committed part into a fresh file and atomically replaces the old one;
- an OFD lock on the file (Linux; it does not block HDF5's own locks) keeps a second writer out;
- a new file is built in memory (HDF5's core driver), written to a temporary name with plain
  writes and published by a hard link, which fails when the name exists: of two writers
  creating the same file, exactly one gets it (RunFileExists);
- HDF5 cannot recover from a write that fails half-way (it may crash later), so before a
  generation is written the disk blocks for its bytes (an upper bound) are reserved past the
  file's end (fallocate, FALLOC_FL_KEEP_SIZE): a full disk, or one that another process fills
  meanwhile, stops the run with one line (DiskFull) before HDF5 writes anything, the committed
  generations intact and the file closed cleanly (where a file system cannot reserve, only
  its free space is checked);
- temporary files that a killed writer left (`.NAME.PID.tmp`) are removed by the next writer.
By default a generation is committed in a background thread (compression is the main cost), so
logging overlaps the next generation's evaluation; `wait()` blocks until it is on disk.
"""
from __future__ import annotations

import ctypes
import errno
import fcntl
import json
import os
import platform
import re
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
from storage.reader import Run, _being_written
from storage.schema import (COMMITTED, COMPRESSION, FORMAT, GENERATION_COLUMNS, GENERATIONS,
                            GEOMETRY, MUSCLE_GROUPS, PICKLED_CHECKPOINTS, ROLLOUT_COLUMNS, ROLLOUTS,
                            SCENARIO_COLUMNS, SCENARIOS, TABLE_CHUNK_ROWS, TRAJ_CHUNK_ROWS,
                            TRAJECTORY, VERSION, RolloutRecord, channels_of, committed_extents,
                            encode_checkpoint, pickled_checkpoints, resolve_shape)

COPY_ROWS = 1 << 16                 # rows per block when rebuilding a file
_BROKEN: list = []                  # h5py files a failed write left open (see RunWriter.close)
# Free space kept beyond a write's own bytes (HDF5 metadata, the close): a write that HDF5 starts
# and the disk cannot take leaves its library in a state it cannot close (it then segfaults).
SPACE_MARGIN = 1 << 20
NEW_FILE_BYTES = 1 << 20            # an empty run file, with margin
OPEN_RETRY_S = 10.0                 # how long to wait out a reader's HDF5 lock (its open is short)


class RunFileExists(MusclegaitError):
    """The run file to create exists already (or another writer created it meanwhile)."""

    def __init__(self, path):
        self.path = Path(path)
        super().__init__(f"{path}: already exists; choose another --out")


class DiskFull(MusclegaitError):
    """No space left for the next write: `where` ("no space left on DIR (...)"), then what to do
    (`hint`). The file's committed part is intact. An error of the writer with `hard_exit` set:
    HDF5 failed a write half-way (the disk filled from elsewhere) and could not close the file,
    so the process should exit without finalizing HDF5 (it may crash doing so)."""
    hard_exit = False

    def __init__(self, where: str, hint: str):
        self.where, self.hint = where, hint
        super().__init__(f"{where}: {hint}")


class RunWriter:
    """Appends generations of rollouts to a run file. Use `create` or `open_append`."""

    def __init__(self, path: Path, f: h5py.File, lock_fd: int, background: bool):
        self.path, self._f, self._lock, self.background = path, f, lock_fd, background
        self._job: threading.Thread | None = None
        self._error: BaseException | None = None
        self._failed = False                          # a write failed (maybe half-way)
        self._broken = False                          # ... and HDF5 could not close the file
        _quiet_failed_writes()
        a = f.attrs
        self.meta = json.loads(a["meta"])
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
            raise RunFileExists(path)
        if not path.parent.is_dir():
            raise MusclegaitError(f"{path.parent}: no such directory")
        g = geom.check(geometry)
        dims = geom.dims(g)
        groups = _names(groups, "channel group")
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
        _remove_stale_tmp(path)
        old = _lock(path) if overwrite and path.exists() else None  # not under a live writer
        tmp = _tmp_path(path)
        try:
            lock = _new_locked(tmp, path)             # a folder we cannot write to: one line
        except BaseException:
            if old is not None:
                os.close(old)
            raise
        try:
            need = NEW_FILE_BYTES + len(attrs["experiment_text"]) + _nbytes(g)
            full = lambda free: (f"no space left on {path.parent}{free} for a new run file",  # noqa: E731
                                 "free space and run it again")
            _check_space(path, need, full)
            image = _new_file_image(attrs, g, dims, channels, param_names, term_names, scenarios,
                                    aggregate)
            try:                                      # plain writes: a full disk cannot break HDF5
                _write_all(lock, image)
                _reserve(lock, path, SPACE_MARGIN, full)   # for the open below and its SWMR flag
            except OSError as exc:
                if exc.errno == errno.ENOSPC:
                    raise DiskFull(*full("")) from None
                raise MusclegaitError(f"{path}: cannot create the run file "
                                      f"({exc.strerror})") from None
            if overwrite:
                os.replace(tmp, path)
            else:
                _publish(tmp, path)
        except BaseException:
            os.close(lock)
            raise
        finally:
            tmp.unlink(missing_ok=True)
            if old is not None:
                os.close(old)
        try:
            return cls(path, _open_rw(path), lock, background)
        except BaseException:
            os.close(lock)
            raise

    @classmethod
    def open_append(cls, path, *, background: bool = True) -> "RunWriter":
        """Continue a run file after its last committed generation, also one left by a killed
        writer (whose uncommitted tail is dropped)."""
        meta = Run(path).meta                         # clear errors for bad files
        if meta["version"] <= PICKLED_CHECKPOINTS:
            raise MusclegaitError(f"{path}: {pickled_checkpoints(meta['version'])}")
        if meta["version"] != VERSION:
            raise MusclegaitError(f"{path}: format version {meta['version']} cannot be "
                                  f"appended to by this musclegait (version {VERSION})")
        path = Path(path)
        lock = _lock(path)
        try:
            _remove_stale_tmp(path)
            hint = _resume_hint(path, meta["committed_generations"], meta["meta"])
            full = lambda free: (f"no space left on {path.parent}{free}", hint)  # noqa: E731
            _reserve(lock, path, SPACE_MARGIN, full)
            try:
                f = _open_rw(path)
            except _SwmrFlagSet:                      # left by a killed writer
                _check_space(path, path.stat().st_size + SPACE_MARGIN,
                             lambda free: (f"no space left on {path.parent}{free} to "
                                           f"rebuild {path.name} (left by a killed writer)", hint))
                lock = _rebuild(path, lock)
                _reserve(lock, path, SPACE_MARGIN, full)
                f = _open_rw(path)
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

    def write_generation(self, generation: int, records, checkpoint=None, *,
                         rerun_rollouts: int = 0, on_commit=None) -> None:
        """Append one whole generation (its RolloutRecords) and the optimizer's checkpoint
        ((arrays, attrs): its driver's `state()`, see storage.schema.CHECKPOINT_COLUMNS), then
        commit it: rows, trajectories and checkpoint, a flush, then committed_generations, a
        flush. rerun_rollouts: how many were re-run after a worker died. Everything is
        validated and copied first, and its size checked against the disk's free space
        (DiskFull); with `background` the writing runs in a thread while the caller goes on
        (the next call, `wait()` or `close()` waits for it). on_commit(): called once the
        generation is committed (in the writer's thread with `background`; what it raises is
        re-raised like a failed commit, by the next call, `wait()` or `close()`)."""
        self.wait()
        if self._f is None:
            raise MusclegaitError(f"{self.path}: run writer is closed")
        batch = self._prepare(int(generation), list(records), checkpoint)
        batch["gen_row"]["rerun_rollouts"] = np.array([int(rerun_rollouts)])
        hint = _resume_hint(self.path, self._generations, self.meta)
        _reserve(self._lock, self.path, _batch_bytes(batch) + SPACE_MARGIN,
                 lambda free: (f"no space left on {self.path.parent}{free} for "
                               f"generation {batch['generation']}", hint))
        if self.background:
            self._job = threading.Thread(target=self._commit_in_thread, args=(batch, on_commit),
                                         name=f"RunWriter generation {batch['generation']}")
            self._job.start()
        else:
            try:
                self._commit(batch)
            except BaseException as exc:
                self.close()
                raise self._hard(exc)
            if on_commit is not None:
                on_commit()

    def wait(self) -> None:
        """Block until every generation given to write_generation is committed; re-raise (and
        close the writer) if writing one failed."""
        if self._job is not None:
            self._job.join()
            self._job = None
        if self._error is not None:
            error, self._error = self._error, None
            self.close()
            raise self._hard(error)

    def close(self) -> None:
        """Commit what is pending, then close the file (idempotent). After a write that HDF5
        failed half-way the file is left as a killed writer leaves it (DiskFull.hard_exit)."""
        if self._job is not None:
            self.wait()
        if self._f is not None:
            f, self._f = self._f, None
            try:
                f.close()
                _release(self._lock)
            except Exception as exc:
                if not (self._failed or _is_enospc(exc)):
                    raise
                self._broken = True                   # HDF5 could not close it: see DiskFull
                _BROKEN.append(f)
                if not self._failed:                  # the disk filled under the close itself
                    self._failed = True
                    raise self._hard(DiskFull(
                        f"no space left on {self.path.parent} closing {self.path.name}",
                        _resume_hint(self.path, self._generations, self.meta))) from None
            finally:
                os.close(self._lock)

    def _hard(self, error: BaseException) -> BaseException:
        """error, marked hard_exit when HDF5 could not close the file after it."""
        if self._broken and isinstance(error, MusclegaitError):
            error.hard_exit = True
        return error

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
        text, floats, ints = encode_checkpoint(checkpoint) if checkpoint is not None else (
            "", np.zeros(0), np.zeros(0, np.int64))
        gen_row.update(state=_objects([text]), state_float=_objects([floats]),
                       state_int=_objects([ints]))
        traj = {c.name: np.concatenate([t[c.name] for t in trajs if t]).astype(c.dtype)
                for c in self.channels} if total else {}
        return {"generation": generation, "ids": ids, "cols": cols, "gen_row": gen_row,
                "traj": traj, "start": start, "total": total}

    def _commit(self, b: dict) -> None:
        f = self._f
        try:
            _append(f[ROLLOUTS], self._rows, b["cols"])
            _append(f[GENERATIONS], self._generations, b["gen_row"])
            _append(f[TRAJECTORY], b["start"], b["traj"])
            f.flush()
            os.fsync(self._lock)                      # the generation on disk, then its commit
            f[COMMITTED][()] = self._generations + 1
            f.flush()
            os.fsync(self._lock)
        except (OSError, RuntimeError) as exc:        # HDF5's state may be broken after this
            self._failed = True
            if _is_enospc(exc):
                error = DiskFull(f"no space left on {self.path.parent} writing generation "
                                 f"{b['generation']}",
                                 _resume_hint(self.path, self._generations, self.meta))
            else:
                hint = _resume_hint(self.path, self._generations, self.meta, "fix the cause")
                error = MusclegaitError(f"writing generation {b['generation']} failed "
                                        f"({_hdf5_reason(exc)}): {hint}")
            raise error from None
        self._generations += 1
        self._last = b["generation"]
        self._rows += len(b["ids"])
        self._traj_end = b["start"] + b["total"]
        self._ids.update(b["ids"])

    def _commit_in_thread(self, b: dict, on_commit) -> None:
        _silence_hdf5()
        try:
            self._commit(b)
            if on_commit is not None:
                on_commit()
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


def _new_file_image(attrs: dict, g: dict, dims: dict, channels, param_names, term_names,
                    scenarios, aggregate: str) -> bytes:
    """The bytes of a new, empty run file, built in memory (HDF5's core driver): written to
    disk with plain writes, a disk that fills meanwhile fails a write HDF5 never sees."""
    with h5py.File(f"run-file-{os.getpid()}-{id(attrs)}", "w", driver="core",
                   backing_store=False, libver="latest") as f:
        f.attrs.update(attrs)
        geom.write(f.create_group(GEOMETRY), g)
        f.create_dataset(COMMITTED, data=np.int64(0))
        sizes = {"D": len(param_names), "K": len(term_names)}
        t = f.create_group(ROLLOUTS)
        columns = {**ROLLOUT_COLUMNS, **(SCENARIO_COLUMNS if scenarios else {})}
        for name, (dt, shape) in columns.items():
            _table(t, name, dt, tuple(sizes[s] for s in shape), TABLE_CHUNK_ROWS)
        if scenarios:
            t = f.create_group(SCENARIOS)
            t.attrs["aggregate"] = str(aggregate)
            for k, col in enumerate(("name", "conditions")):
                t.create_dataset(col, data=_objects(s[k] for s in scenarios),
                                 dtype=h5py.string_dtype())
        t = f.create_group(GENERATIONS)
        for name, (dt, shape) in GENERATION_COLUMNS.items():
            _table(t, name, dt, shape, TABLE_CHUNK_ROWS)
        t = f.create_group(TRAJECTORY)
        for c in channels:
            ds = _table(t, c.name, c.dtype, resolve_shape(c.shape, dims), TRAJ_CHUNK_ROWS,
                        **COMPRESSION)
            ds.attrs.update(dims=json.dumps(c.shape), unit=c.unit, doc=c.doc)
        f.flush()
        return f.id.get_file_image()


def _write_all(fd: int, data: bytes) -> None:
    """Write `data` at the start of the file `fd` and sync it (OSError as the disk says)."""
    view, at = memoryview(data), 0
    while at < len(view):
        at += os.pwrite(fd, view[at:], at)
    os.fsync(fd)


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
    dt = {"str": h5py.string_dtype(), "bytes": h5py.vlen_dtype(np.uint8),
          "f8[]": h5py.vlen_dtype(np.float64), "i8[]": h5py.vlen_dtype(np.int64)}.get(dtype, dtype)
    return group.create_dataset(name, shape=(0, *rowshape),
                                maxshape=(None, *(n or None for n in rowshape)), dtype=dt,
                                chunks=(chunk_rows, *(max(n, 1) for n in rowshape)), **filters)


def _append(group, at: int, columns: dict) -> None:
    """Write columns[name] into group[name] at rows [at, at + len)."""
    for name, values in columns.items():
        ds = group[name]
        ds.resize(at + len(values), axis=0)
        vlen = h5py.check_vlen_dtype(ds.dtype)       # (a dtype: `in (None, str)` is True for f8)
        if vlen is None or vlen is str:
            ds[at:] = values
        else:                                         # vlen arrays: one row at a time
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


_LOCK = struct.Struct("hhqqi4x")                     # struct flock: type, whence, start, len, pid


def _lock(path: Path) -> int:
    """An exclusive OFD lock on `path`, the fd holding it. It is released when the fd closes or
    the process dies (children forked while it is open share it; forkserver/spawn ones do not)."""
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError as exc:
        raise MusclegaitError(f"{path}: cannot open for writing: {exc.strerror}") from None
    try:
        fcntl.fcntl(fd, fcntl.F_OFD_SETLK, _LOCK.pack(fcntl.F_WRLCK, 0, 0, 0, 0))
    except OSError:
        os.close(fd)
        raise MusclegaitError(f"{path}: another process is writing this run file") from None
    return fd


def locked_by_a_writer(path) -> bool:
    """Another process holds the writer's lock on `path` (an optimization or resume writing
    it, or one creating it); False for a missing or unreadable file."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        got = fcntl.fcntl(fd, fcntl.F_OFD_GETLK, _LOCK.pack(fcntl.F_WRLCK, 0, 0, 0, 0))
        return _LOCK.unpack(got)[0] != fcntl.F_UNLCK
    except OSError:
        return False
    finally:
        os.close(fd)


def _new_locked(tmp: Path, path: Path) -> int:
    """Create `tmp` (exclusively) and lock it; the fd holding the lock. The lock tells a later
    writer that the temporary file is in use (see _remove_stale_tmp)."""
    try:
        tmp.unlink(missing_ok=True)                   # this PID's own, left by a killed writer
    except OSError:
        pass
    try:
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as exc:
        raise MusclegaitError(f"{path}: cannot create the run file in {path.parent} "
                              f"({exc.strerror})") from None
    try:
        fcntl.fcntl(fd, fcntl.F_OFD_SETLK, _LOCK.pack(fcntl.F_WRLCK, 0, 0, 0, 0))
    except OSError as exc:
        os.close(fd)
        tmp.unlink(missing_ok=True)
        raise MusclegaitError(f"{path}: cannot lock {tmp.name} ({exc.strerror})") from None
    return fd


def _publish(tmp: Path, path: Path) -> None:
    """Give the finished file `tmp` the name `path`, atomically and only if no file has it: a
    hard link fails on an existing name, where a rename would replace it."""
    try:
        os.link(tmp, path)
        return
    except FileExistsError:
        raise RunFileExists(path) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK,
                             errno.ENOSYS, errno.EXDEV):
            raise MusclegaitError(f"{path}: cannot create the run file ({exc.strerror})") from None
    try:                                              # no hard links there: claim the name first
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except FileExistsError:
        raise RunFileExists(path) from None
    os.replace(tmp, path)


def _remove_stale_tmp(path: Path) -> None:
    """Remove the temporary files of `path` that writers killed while building or rebuilding it
    left: named `.NAME.PID.tmp` with PID no live process here, and not locked."""
    pattern = re.compile(rf"\.{re.escape(path.name)}\.(\d+)\.tmp")
    try:
        names = os.listdir(path.parent)
    except OSError:
        return
    for name in names:
        m = pattern.fullmatch(name)
        if not m or int(m[1]) == os.getpid() or _alive(int(m[1])):
            continue
        tmp = path.parent / name
        if locked_by_a_writer(tmp):
            continue
        try:
            tmp.unlink()
        except OSError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:                                   # someone else's process
        return True
    return True


class _SwmrFlagSet(Exception):
    """The file's superblock still says a writer has it open: a killed writer's file."""


def _open_rw(path: Path) -> h5py.File:
    """h5py's read-write open, waiting out readers that hold HDF5's file lock for a moment (a
    `browse` or a web page poll: each holds it only while it reads)."""
    deadline = time.monotonic() + OPEN_RETRY_S
    while True:
        try:
            return h5py.File(path, "a", libver="latest")
        except BlockingIOError:
            if time.monotonic() > deadline:
                raise MusclegaitError(f"{path}: open in another process for {OPEN_RETRY_S:g} s "
                                      "(HDF5 file locking); try again") from None
            time.sleep(0.01)
        except OSError as exc:
            if _being_written(os.fspath(path)):
                raise _SwmrFlagSet() from None
            raise MusclegaitError(f"{path}: cannot open for writing "
                                  f"({_hdf5_reason(exc)})") from None


_FALLOC_KEEP_SIZE, _FALLOC_PUNCH_HOLE = 0x01, 0x02          # linux/falloc.h


def _fallocate():
    """libc's fallocate(2), or None where there is none."""
    try:
        f = ctypes.CDLL(None, use_errno=True).fallocate
    except (OSError, AttributeError):
        return None
    f.argtypes, f.restype = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64], ctypes.c_int
    return f


_FALLOCATE = _fallocate()


def _reserve(fd: int, path: Path, need: int, message) -> None:
    """Allocate `need` bytes of disk past the end of the file `fd` without changing its size
    (fallocate, FALLOC_FL_KEEP_SIZE), so HDF5's writes that follow land on blocks the file
    owns: a disk filled meanwhile by another process cannot fail one half-way, which HDF5
    does not survive. DiskFull(*message(" (X MB free, Y MB needed)")) when the disk cannot
    give them; where the file system cannot reserve, only its free space is checked."""
    if _FALLOCATE is not None:
        if _FALLOCATE(fd, _FALLOC_KEEP_SIZE, os.fstat(fd).st_size, need) == 0:
            return
        if ctypes.get_errno() == errno.ENOSPC:         # (what is left of an earlier reservation
            raise _disk_full(path, need, message)     # stays for the close)
    _check_space(path, need, message)


def _release(fd: int) -> None:
    """Give back what `_reserve` allocated past the end of the file (best effort)."""
    if _FALLOCATE is not None:
        _FALLOCATE(fd, _FALLOC_KEEP_SIZE | _FALLOC_PUNCH_HOLE, os.fstat(fd).st_size, 1 << 40)


def _check_space(path: Path, need: int, message) -> None:
    """DiskFull(*message(" (X MB free, Y MB needed)")) unless `need` bytes are free on the disk
    of `path`'s folder (for an unprivileged user)."""
    free = _free(path)
    if free is not None and free < need:
        raise _disk_full(path, need, message)


def _free(path: Path) -> int | None:
    try:
        st = os.statvfs(path.parent)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def _disk_full(path: Path, need: int, message) -> DiskFull:
    free = _free(path)
    return DiskFull(*message(f" ({_mb(free or 0)} free, {_mb(need)} needed)"))


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def _batch_bytes(b: dict) -> int:
    """An upper bound of the bytes a batch (RunWriter._prepare) adds to the file: its arrays
    uncompressed, the trajectory padded to whole chunks, a fresh chunk for each table column
    (variable-length values: a 16-byte reference in the chunk, the bytes in HDF5's heap)."""
    def row_bytes(a):
        return 16 * int(np.prod(a.shape[1:])) if a.dtype == object else a.nbytes // max(len(a), 1)

    def heap_bytes(a):
        return sum(x.nbytes if isinstance(x, np.ndarray) else len(x) if isinstance(x, bytes)
                   else len(x.encode()) if isinstance(x, str) else 8
                   for x in a.flat) + 16 * a.size if a.dtype == object else 0
    rows = -(-b["total"] // TRAJ_CHUNK_ROWS) * TRAJ_CHUNK_ROWS
    traj = sum(row_bytes(v) * rows for v in b["traj"].values())
    tables = [np.asarray(v) for v in (*b["cols"].values(), *b["gen_row"].values())]
    return (int(1.1 * traj) + sum(a.nbytes + heap_bytes(a) for a in tables)
            + sum(row_bytes(a) for a in tables) * TABLE_CHUNK_ROWS)


def _nbytes(d: dict) -> int:
    return sum(np.asarray(v).nbytes for v in d.values() if not isinstance(v, str))


def _resume_hint(path: Path, committed: int, meta: dict, fix: str = "free space") -> str:
    """What to do after a failed write, in words: e.g. "RUN.h5 has 3 generations committed;
    free space and `musclegait resume RUN.h5`"."""
    if meta.get("command") == "simulate":
        return f"{fix} and run it again"
    n = f"{committed} generation{'s' * (committed != 1)}" if committed else "no generation"
    return f"{path} has {n} committed; {fix} and `musclegait resume {path}`"


def _is_enospc(exc: BaseException) -> bool:
    return (getattr(exc, "errno", None) == errno.ENOSPC or os.strerror(errno.ENOSPC) in str(exc)
            or re.search(rf"errno = {errno.ENOSPC}\b", str(exc)) is not None)


def _hdf5_reason(exc: BaseException) -> str:
    """An h5py error in words: the OS error it reports, else HDF5's own reason."""
    m = re.search(r"errno = (\d+)", str(exc))
    if m:
        return os.strerror(int(m[1]))
    return getattr(exc, "strerror", None) or str(exc).split("(", 1)[-1].rstrip(")")


def _silence_hdf5() -> None:
    """HDF5 prints its error stack from threads other than the one h5py silenced; its errors
    reach us as exceptions anyway."""
    try:
        from h5py import _errors
        _errors.silence_errors()
    except (ImportError, AttributeError):
        pass


def _quiet_failed_writes() -> None:
    """Drop the traceback and "Exception ignored in ObjectID.__dealloc__" that h5py prints for
    each of its objects freed after a failed write (the write's own error says what happened)."""
    if getattr(sys.unraisablehook, "_musclegait", False):
        return

    def noise(exc, where) -> bool:
        return isinstance(exc, (OSError, RuntimeError)) and "write failed" in str(exc) and \
            "h5py" in where

    unraisable_hook, excepthook = sys.unraisablehook, sys.excepthook

    def quiet_unraisable(u):
        if not noise(u.exc_value, repr(u.object)):
            unraisable_hook(u)

    def quiet_excepthook(kind, exc, tb):
        where, t = "", tb
        while t is not None:
            where, t = t.tb_frame.f_code.co_filename, t.tb_next
        if not noise(exc, where):
            excepthook(kind, exc, tb)
    quiet_unraisable._musclegait = quiet_excepthook._musclegait = True
    sys.unraisablehook, sys.excepthook = quiet_unraisable, quiet_excepthook


def _rebuild(path: Path, lock: int) -> int:
    """Copy the committed part of a run file into a fresh one and atomically replace it;
    the fd holding the lock on the new file."""
    tmp = _tmp_path(path)
    new_lock = _new_locked(tmp, path)
    try:
        try:
            with h5py.File(path, "r", swmr=True) as src, \
                    h5py.File(tmp, "w", libver="latest") as dst:
                dst.attrs.update(src.attrs)
                src.copy(src[GEOMETRY], dst, GEOMETRY)
                if SCENARIOS in src:
                    src.copy(src[SCENARIOS], dst, SCENARIOS)
                dst.create_dataset(COMMITTED, data=src[COMMITTED][()])
                for group, n in committed_extents(src).items():
                    out = dst.create_group(group)
                    for name, ds in src[group].items():
                        _copy_rows(ds, out, name, n)
        except (OSError, RuntimeError) as exc:      # HDF5 may be broken after it: hard_exit
            if _is_enospc(exc):
                error = DiskFull(f"no space left on {path.parent} to rebuild {path.name} (left "
                                 "by a killed writer)", "free space and run it again")
            else:
                error = MusclegaitError(f"{path}: cannot rebuild the file left by a killed "
                                        f"writer ({_hdf5_reason(exc)})")
            error.hard_exit = True
            raise error from None
        os.replace(tmp, path)
    except BaseException:
        os.close(new_lock)
        raise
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
