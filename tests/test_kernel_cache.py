"""The compiled engine's kernel cache cannot serve stale machine code (simkit.compiled.cache):
its key covers every source the kernels read. In a copy of the package, a constant of
simkit/muscle/curves.py (a module the muscle kernel reads at import, not a kernel file) is
changed: the key changes, the compiled force–velocity curve follows the NumPy one, and changing
it back loads the first build again from the cache (never the other key's)."""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json
import numpy as np
from simkit.compiled import cache
from simkit.muscle import curves
from simkit.muscle.kernel import force_velocity
cache.enable()
v = 0.5
got = force_velocity(v)
print(json.dumps({"key": cache.cache_key(), "hashed": cache.compute_key(),
                  "dir": str(cache.cache_dir()), "compiled": got,
                  "numpy": float(curves.force_velocity(np.array([v]))[0]),
                  "hits": sum(force_velocity.stats.cache_hits.values()),
                  "misses": sum(force_velocity.stats.cache_misses.values())}))
"""


def _probe(copy: Path, cache_dir: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(copy), NUMBA_CACHE_DIR=str(cache_dir))
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=copy, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _set_a_f(copy: Path, value: str) -> None:
    path = copy / "simkit/muscle/curves.py"
    text, n = re.subn(r"^A_F = [0-9.]+", f"A_F = {value}", path.read_text(), flags=re.M)
    assert n == 1
    path.write_text(text)


@pytest.fixture()
def package_copy(tmp_path):
    copy = tmp_path / "copy"
    for pkg in ("gaits", "simkit"):
        shutil.copytree(ROOT / pkg, copy / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def test_a_constant_outside_the_kernel_files_changes_the_key_and_the_result(package_copy, tmp_path):
    cache_dir = tmp_path / "numba"
    first = _probe(package_copy, cache_dir)
    assert first["compiled"] == pytest.approx(first["numpy"], rel=1e-15) and first["misses"] == 1
    _set_a_f(package_copy, "0.25")
    second = _probe(package_copy, cache_dir)
    assert second["key"] != first["key"] and second["dir"] != first["dir"]
    assert second["numpy"] != pytest.approx(first["numpy"], rel=1e-6)       # the curve moved
    assert second["compiled"] == pytest.approx(second["numpy"], rel=1e-15)   # and the kernel with it
    assert second["misses"] == 1 and second["hits"] == 0                     # built, not loaded
    _set_a_f(package_copy, "0.3")
    third = _probe(package_copy, cache_dir)
    assert third["key"] == first["key"] and third["compiled"] == first["compiled"]
    assert third["hits"] == 1 and third["misses"] == 0                       # its own build, loaded
    # the key a start reuses (remembered beside the cache) is the sources' hash after each change
    assert [p["key"] for p in (first, second, third)] == [p["hashed"] for p in (first, second, third)]


def test_the_key_covers_versions_and_the_cpu(monkeypatch):
    from simkit.compiled import cache
    base = cache.compute_key()
    monkeypatch.setattr(cache, "_cpu", lambda: "some other CPU")
    assert cache.compute_key() != base
    monkeypatch.undo()
    import numba
    monkeypatch.setattr(numba, "__version__", numba.__version__ + ".post1")
    assert cache.compute_key() != base


def test_the_closure_reaches_the_constants_the_kernels_read():
    from simkit.compiled import cache
    files = {str(p.relative_to(ROOT)) for p in cache.closure(cache.kernel_modules())}
    for needed in ("simkit/muscle/curves.py", "simkit/control/spec.py", "simkit/reflex.py",
                   "simkit/types.py", "gaits/schema.py", "simkit/__init__.py"):
        assert needed in files
