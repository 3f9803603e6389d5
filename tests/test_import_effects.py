"""Importing the packages changes nothing in the process (issue: hidden global state): no
allocator tuning until the NumPy engine starts a batch, no environment variables set."""
import subprocess
import sys

CODE = """
import os
before = dict(os.environ)
import gaits, simkit, storage, optimize
import simkit.engine, optimize.cli, optimize.run, optimize.evaluators
from simkit.memory import keep_freed_memory
assert keep_freed_memory.cache_info().currsize == 0, "mallopt at import"
changed = {k for k in set(before) | set(os.environ) if before.get(k) != os.environ.get(k)}
assert not changed, f"environment changed at import: {sorted(changed)}"
print("clean")
"""


def test_importing_the_packages_has_no_side_effects():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "clean", out.stderr[-2000:]
