"""Output files written whole or not at all: write to a temporary file, then os.replace."""
from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from gaits.errors import MusclegaitError


def check_output(path, suffixes) -> Path:
    """`path` as a Path, if its extension is one of `suffixes` and its folder exists."""
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise MusclegaitError(f"{path}: unsupported output type {path.suffix or '(none)'!r} "
                              f"(use {', '.join(suffixes)})")
    if not path.parent.is_dir():
        raise MusclegaitError(f"{path.parent}: no such directory")
    return path


@contextmanager
def atomic_output(path, suffixes):
    """Yield a temporary path (same folder and extension) that replaces `path` on success."""
    path = check_output(path, suffixes)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
