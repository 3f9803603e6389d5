"""The `kernel` decorator, and a cache of compiled kernels that cannot serve stale machine code.

Numba stamps a cached function by its own source file only, while a kernel also freezes what it
reads from other modules when it compiles: the constants of `simkit.muscle.curves`, the codes of
`simkit.types`, the kernels of other files it calls. So the kernels are cached under one
directory per *key*, the sha256 of

* every source file the kernels read: the import closure, inside the project, of every module
  of the project that defines a kernel (found by scanning it for `@kernel`), with the
  `__init__` files its imports execute;
* the versions of Python, NumPy, Numba and llvmlite, and the CPU Numba compiles for.

A change to any of them is a new directory: the kernels compile afresh, and a kernel compiled
under one key is never loaded under another. (A start reuses the last key computed from the same
folder while every file it read and every source under simkit keeps its modification time and
size, as Python reuses bytecode; else it hashes them again.) Kernels defined outside the project
(a controller family of the user's, say) are not in the key, so they are not cached: they
compile once per process, and so does a step that runs them
(`simkit.compiled.step.run_uncached`). The route is Numba's public one: the directory is
`numba.config.CACHE_DIR` (the `NUMBA_CACHE_DIR` setting) while each kernel's cache is enabled.
The directories live under `$NUMBA_CACHE_DIR/musclegait` if that is set, else
`$XDG_CACHE_HOME/musclegait/numba` (default `~/.cache/musclegait/numba`)."""
from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import re
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parents[2]           # the folder holding the project's packages
_PACKAGES = ("gaits", "simkit", "storage", "optimize")
_KERNELS: list = []                                    # every cacheable dispatcher of `kernel`
_ENABLED: set = set()                                  # those whose cache is on


@functools.cache
def _module_file(name: str) -> Path | None:
    """The source file of a project module (package: its __init__), or None."""
    parts = name.split(".")
    if parts[0] not in _PACKAGES:
        return None
    base = _ROOT.joinpath(*parts)
    for p in (base.with_suffix(".py"), base / "__init__.py"):
        if p.is_file():
            return p
    return None


def _module_name(path: Path) -> str | None:
    try:
        rel = path.resolve().relative_to(_ROOT)
    except ValueError:
        return None
    parts = list(rel.with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts) if parts and parts[0] in _PACKAGES else None


_IMPORT = re.compile(rb"^[ \t]*(?:from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#;]*)"
                     rb"|import[ \t]+([^\n#;]*))", re.M)


def _imports(path: Path, name: str | None) -> set[str]:
    """The project modules a source file imports (with the packages above each), read from
    its import statements (a regular expression, not the parser: this runs at every start)."""
    package = (name or "").rsplit(".", 1)[0] if path.name != "__init__.py" else (name or "")
    found = set()
    for m in _IMPORT.finditer(path.read_bytes()):
        if m.group(3) is not None:                          # import a.b [as c], d
            names = [n.split()[0] for n in m.group(3).decode().split(",") if n.strip()]
        else:
            mod = m.group(1).decode()
            level = len(mod) - len(mod.lstrip("."))
            mod = mod.lstrip(".")
            if level:                                       # relative: from the package up
                up = package.split(".")[: len(package.split(".")) - level + 1]
                mod = ".".join([p for p in up if p] + ([mod] if mod else []))
            items = m.group(2).decode().strip("() \n").replace("\n", " ").split(",")
            names = [mod] + [f"{mod}.{n.split()[0]}" for n in items if n.strip()]  # a name may be a module
        for full in names:
            parts = full.split(".")
            for i in range(1, len(parts) + 1):              # importing a.b.c runs a and a.b too
                found.add(".".join(parts[:i]))
    return {m for m in found if _module_file(m) is not None}


def kernel_modules() -> list[Path]:
    """The project's source files that define kernels (they use the `@kernel` decorator)."""
    return sorted(p for p in (_ROOT / "simkit").rglob("*.py")
                  if "@kernel" in p.read_text(encoding="utf-8") and p.resolve() != Path(__file__).resolve())


def closure(roots) -> list[Path]:
    """Every source file that the files `roots` import, transitively, inside the project
    (the roots included), sorted."""
    seen: dict[Path, None] = {}
    todo = [Path(r).resolve() for r in roots]
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen[path] = None
        for mod in _imports(path, _module_name(path)):
            todo.append(_module_file(mod))
    return sorted(seen)


def _cpu() -> str:
    from numba import config
    import llvmlite.binding as ll
    name = config.CPU_NAME or ll.get_host_cpu_name()
    features = config.CPU_FEATURES if config.CPU_NAME else ll.get_host_cpu_features().flatten()
    return f"{platform.machine()} {name} {features}"


def _versions() -> str:
    import llvmlite
    import numba
    import numpy
    return repr((sys.implementation.name, sys.version, numpy.__version__, numba.__version__,
                 llvmlite.__version__, _cpu()))


def compute_key() -> str:
    """The key of the kernels as they are now on disk and in this interpreter (see above)."""
    return _key_of(closure(kernel_modules()), _versions())


def _key_of(sources, versions: str) -> str:
    h = hashlib.sha256()
    for p in sources:
        rel = _module_name(p) or str(p)
        h.update(rel.encode() + b"\0" + p.read_bytes() + b"\0")
    h.update(versions.encode())
    return h.hexdigest()[:20]


def _stats(paths) -> list:
    """[path, modification time (ns), size] of each file (None for one that is gone)."""
    out = []
    for p in paths:
        try:
            st = os.stat(p)
            out.append([str(p), st.st_mtime_ns, st.st_size])
        except OSError:
            out.append([str(p), None, None])
    return out


def _watched(sources) -> list[Path]:
    """What can change the key: the files it read, and every source file under simkit (where
    a new kernel module would be found)."""
    return sorted(set(sources) | set((_ROOT / "simkit").rglob("*.py")))


def _remembered_key(versions: str) -> str:
    """The key, hashed again only when a file it depends on changed since it was last computed
    from this folder: the last computation is kept beside the cache with the modification time
    and size of each of those files (what Python trusts to reuse its bytecode), which a start
    compares in ~1 ms instead of reading and hashing ~70 sources (30-60 ms)."""
    memo = cache_root() / f"key-of-{hashlib.sha256(str(_ROOT).encode()).hexdigest()[:12]}.json"
    try:
        got = json.loads(memo.read_text())
        if got["versions"] == versions and got["files"] == _stats(Path(f) for f, _, _ in got["files"]):
            return got["key"]
    except (OSError, ValueError, KeyError, TypeError):
        pass
    sources = closure(kernel_modules())
    files = _stats(_watched(sources))
    key = _key_of(sources, versions)
    if _stats(Path(f) for f, _, _ in files) == files:       # no file changed while hashing
        _write_atomic(memo, json.dumps({"versions": versions, "key": key, "files": files}))
    return key


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)                    # a read-only cache: hashed every start


@functools.cache
def cache_root() -> Path:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"]) / "musclegait"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "musclegait" / "numba"


@functools.cache
def cache_key() -> str:
    """The key, once per process (when the engine first starts), = compute_key()."""
    return _remembered_key(_versions())


def cache_dir() -> Path:
    """The cache directory of the kernels' current key."""
    return cache_root() / cache_key()


_DEFAULT_BUILD_S = 60                                  # a first guess: 45-90 s on 2 cores


def build_estimate() -> int:
    """Seconds the last build on this machine took (any key), or a first guess."""
    try:
        return max(5, round(float((cache_root() / "last-build-seconds").read_text())))
    except (OSError, ValueError):
        return _DEFAULT_BUILD_S


def record_build(marker: Path, seconds: float) -> None:
    """Mark a stage combination built under the current key, and remember how long it took."""
    try:
        marker.write_text(f"{seconds:.1f}\n")
        (cache_root() / "last-build-seconds").write_text(f"{seconds:.1f}\n")
    except OSError:
        pass                                           # a read-only cache: say it again next time


def _enable(dispatcher, folder: Path) -> None:
    """Cache `dispatcher` in `folder` (numba reads config.CACHE_DIR when a function's cache is
    made), loading without the compiler's set-up (`simkit.compiled.loading`)."""
    # import cost: Numba (~0.25 s), which importing this module (the NumPy engine) must not pay
    from numba import config
    from simkit.compiled.loading import LoadingCache
    saved = config.CACHE_DIR
    config.CACHE_DIR = str(folder)
    try:
        dispatcher._cache = LoadingCache(dispatcher.py_func)     # = enable_caching()'s
    finally:
        config.CACHE_DIR = saved


def in_project(obj) -> bool:
    """Whether a function or class is defined in the project's packages (so in the key)."""
    return _project_file(getattr(sys.modules.get(obj.__module__), "__file__", None))


@functools.cache
def _project_file(path: str | None) -> bool:
    """(once per module: resolving its path is ~0.1 ms, and each of ~80 kernels asks)"""
    return path is not None and _module_name(Path(path)) is not None


def enable(dispatchers=None) -> None:
    """Cache these kernels (default: every kernel of the project) under the current key.

    Kernels are made uncached and enabled here, not one by one as they are defined: making a
    cache writes a probe file per kernel (~2-9 ms each, 60 kernels), and a step loaded from
    the cache needs only its own (it carries the code of the kernels it calls). So the engine
    enables its entry points on every start and the rest only when it builds; code that calls
    kernels directly (tests, benchmarks) enables them all first."""
    todo = [d for d in (_KERNELS if dispatchers is None else dispatchers) if d not in _ENABLED]
    if not todo:
        return
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return                                         # an unwritable cache: they stay uncached
    for d in todo:
        _enable(d, folder)
        _ENABLED.add(d)


def kernel(fn=None, **options):
    """numba.njit with the package's settings: cached under the key above (see `enable`), no
    fast-math, no parallelism, errors raised as exceptions where Numba allows (bounds
    unchecked)."""
    from numba import njit
    cache = options.pop("cache", True)
    opts = dict(cache=False, fastmath=False, nogil=True, error_model="numpy")
    opts.update(options)

    def make(f):
        d = njit(**opts)(f)
        if cache and in_project(f):               # a kernel of the user's: not in the key
            _KERNELS.append(d)
        return d
    return make if fn is None else make(fn)
