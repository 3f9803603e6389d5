"""The built-in bipeds and gaits, by name (case-insensitive) or by path to one of our TOML files."""
from __future__ import annotations

from pathlib import Path

from gaits.builtin import BIPEDS, GAIT_DIR, GAITS, biped_path, gait_path
from gaits.errors import FormatError, MusclegaitError
from gaits.schema import Biped, Gait
from gaits.toml_io import FORMATS, load_toml, read_biped, read_gait

__all__ = ["load_biped", "load_gait", "biped_of", "BIPEDS", "GAITS", "GAIT_DIR"]


def load_biped(name_or_path) -> Biped:
    """A built-in biped ("bipV2") or the biped TOML file at a path."""
    return read_biped(biped_path(name_or_path))


def load_gait(name_or_path) -> Gait:
    """A built-in gait ("fWalk", "iwalk", ...) or the gait TOML file at a path."""
    return read_gait(gait_path(name_or_path))


def biped_of(name_or_path) -> Biped:
    """The biped of a built-in biped or gait ("bipV2", "fWalk"), or of a biped or gait TOML file
    (told apart by its `format` key)."""
    text = str(name_or_path)
    if text.lower() in (b.lower() for b in BIPEDS):
        return load_biped(text)
    if text.lower() in (g.lower() for g in GAITS):
        return load_gait(text).biped
    path = Path(name_or_path)
    try:
        path.stat()
    except OSError as exc:
        raise MusclegaitError(f"{path}: not a built-in biped or gait ({', '.join(BIPEDS + GAITS)}), "
                              f"and cannot read it as a file: {exc.strerror}") from None
    kind = load_toml(path).get("format")     # FormatError: unreadable, not UTF-8, not TOML
    if kind == FORMATS[Gait]:
        return read_gait(path).biped
    if kind == FORMATS[Biped]:
        return read_biped(path)
    raise FormatError(path, None, "format", f"expected {FORMATS[Biped]!r} or {FORMATS[Gait]!r}, "
                                            f"got {kind!r}")
