"""Bipeds and SimBiCon gaits as data (our TOML format), and readers of SimBiCon's files."""
from gaits.errors import FormatError, MusclegaitError

__all__ = ["FormatError", "MusclegaitError"]
