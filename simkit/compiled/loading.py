"""Numba's on-disk cache of a kernel, loading a cached build without the compiler's set-up.

Before it looks a function up in its cache, Numba installs every typing and lowering registry
of the compiler (`BaseContext.refresh`: it imports numba.np, numba.typed, ... and registers
their templates): 0.2-0.4 s on the 2-core VM, which was most of a warm engine start. Machine
code loaded from the cache needs none of it, only Numba's runtime (NRT: the reference counts,
the allocator) that it calls, so `LoadingCache` initializes that and loads. A build still has
the compiler set up first (numba.core.compiler.CompilerBase refreshes both contexts), so a cache
miss compiles as before, and the machine code loaded is the same file either way.

It leans on Numba's internals (FunctionCache's `_load_overload`, a dispatcher's `_cache`, as in
Numba 0.60-0.68); the cache key holds Numba's version, and tests/test_engine_startup.py starts
the engine warm and checks what it loads and imports."""
from __future__ import annotations

from numba.core.caching import FunctionCache
from numba.core.runtime import nrt


class LoadingCache(FunctionCache):
    """FunctionCache whose load initializes only the runtime (see the module docstring)."""

    def load_overload(self, sig, target_context):
        nrt.rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)
