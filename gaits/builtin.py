"""Where the built-in bipeds, gaits and muscle sets live: names (case-insensitive) -> their TOML
files. Read by `gaits.library` (load by name), `gaits.muscles` (a muscle set by name) and
`gaits.toml_io` (a gait's `biped = "bipV2"`, its `actuation = "muscle-56"`)."""
from __future__ import annotations

from pathlib import Path

from gaits.errors import MusclegaitError

GAIT_DIR = Path(__file__).parent / "bipv2"
BIPEDS = ("bipV2",)
GAITS = ("fWalk", "iWalk", "bWalk", "fJog", "fJollyJog", "sadWalk", "stylizedWalk")
MUSCLE_DIR = GAIT_DIR / "muscles"
MUSCLE_SETS = ("muscle-56", "muscle-56-but-hips", "muscle-56-but-back", "muscle-56-damping-2",
               "wang2012", "wang2012-damping-2", "elbow-pair", "elbow-6",
               "muscle-56-elastic", "muscle-56-elastic-damping-2", "wang2012-elastic",
               "wang2012-elastic-damping-2", "h1922", "h1922-elastic", "h1922-2392",
               "h1922-2392-elastic")


def biped_path(name_or_path) -> Path:
    """The file of a built-in biped ("bipV2"), or the given path to a biped TOML file."""
    return _find(name_or_path, BIPEDS, "biped", lambda name: GAIT_DIR / "biped.toml")


def gait_path(name_or_path) -> Path:
    """The file of a built-in gait ("fWalk", "iwalk", ...), or the given path to a gait TOML file."""
    return _find(name_or_path, GAITS, "gait", lambda name: GAIT_DIR / f"{name.lower()}.toml")


def calibrated_gait_path(gait: str, actuation: str) -> Path | None:
    """The shipped calibration of built-in gait `gait` for built-in muscle set `actuation`
    (gaits/bipv2/<gait>-<set>.toml, the gains an optimization found for it), or None."""
    if str(gait).lower() not in (g.lower() for g in GAITS):
        return None
    path = GAIT_DIR / f"{str(gait).lower()}-{str(actuation).lower()}.toml"
    return path if path.is_file() else None


def gait_for(gait: str, actuation: str) -> tuple[str, Path | None]:
    """What `simulate` and `evaluate` load for `gait` driven by `actuation`: the shipped
    calibration of a built-in gait for that muscle set when there is one, else the gait itself;
    and that calibration's path (None when there is none)."""
    calibrated = None if actuation == "torque" else calibrated_gait_path(gait, actuation)
    return str(calibrated or gait), calibrated


def _find(name_or_path, names, kind, file_of) -> Path:
    text = str(name_or_path)
    for name in names:
        if text.lower() == name.lower():
            return file_of(name)
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.is_file():
        return path
    raise MusclegaitError(f"unknown {kind} {text!r}: expected one of {', '.join(names)} "
                          f"or the path to a {kind} .toml file")
