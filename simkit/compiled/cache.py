"""Where the compiled kernels are cached, and the `kernel` decorator.

Numba's cache stamps a function by its own source file only, so a change in a kernel it calls
(another file of this package) would load stale machine code. The kernels of this package are
cached under one directory per hash of all the package's sources instead: any change to any
of them compiles afresh. The directory is `$NUMBA_CACHE_DIR/musclegait` if that is set, else
`$XDG_CACHE_HOME/musclegait/numba` (default `~/.cache/musclegait/numba`)."""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


@functools.cache
def source_hash() -> str:
    """sha256 of every source file of this package (sorted by name), hex, 16 digits."""
    h = hashlib.sha256()
    for p in sorted(_PACKAGE.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The cache directory of this version of the kernels."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        root = Path(os.environ["NUMBA_CACHE_DIR"]) / "musclegait"
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "musclegait" / "numba"
    return root / source_hash()


@functools.cache
def _install_locator() -> None:
    """Put a locator for this package's functions first in Numba's list (others untouched)."""
    from numba.core import caching

    class EngineLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._path = str(cache_dir() / Path(py_file).stem)

        def get_cache_path(self):
            return self._path

        def get_source_stamp(self):
            return source_hash()

        @classmethod
        def from_function(cls, py_func, py_file):
            if not py_func.__module__.startswith(__package__ + "."):
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None          # read-only home: Numba's next locator decides
            return self

    caching.CacheImpl._locator_classes.insert(0, EngineLocator)


def kernel(fn=None, **options):
    """numba.njit with the package's settings: cached (see above), no fast-math, no
    parallelism, errors raised as exceptions where Numba allows (bounds unchecked)."""
    from numba import njit
    _install_locator()
    opts = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")
    opts.update(options)
    if fn is None:
        return lambda f: njit(**opts)(f)
    return njit(**opts)(fn)
