"""A person's own body from a scaled OpenSim model: `import_osim(MODEL.osim)` reads it (no
OpenSim needed) as our biped and muscle set, under OpenSim's names for bodies, joints and
muscles, with a report of what was approximated and what was left out; `write_import` writes
them as `biped.toml` and `muscles.toml` (`musclegait import-osim`, docs/import-osim.md).

The parts: `document` (the XML), `functions` (OpenSim's spline and other functions),
`skeleton` (bodies and joints), `paths` (muscles), `coordinates` (poses and moment arms from
OpenSim's coordinates, for comparing with OpenSim).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import simkit
from gaits import toml_io
from gaits.errors import MusclegaitError
from gaits.muscles import check_against
from gaits.schema import Biped, MuscleSet
from storage.interop.osim_import.document import read_document
from storage.interop.osim_import.paths import DT, muscle_set
from storage.interop.osim_import.skeleton import JointMap, skeleton

BIPED_FILE, MUSCLES_FILE, REPORT_FILE = "biped.toml", "muscles.toml", "import-report.txt"


@dataclass(frozen=True)
class Imported:
    biped: Biped
    muscles: MuscleSet
    maps: tuple[JointMap, ...]    # how our q reads the model's coordinates (`coordinates.q_of`)
    approximated: tuple[str, ...]
    dropped: tuple[str, ...]
    source: str
    credits: str

    def report(self) -> str:
        """What was imported, approximated and left out, as printed by `import-osim`."""
        b, m = self.biped, self.muscles
        lines = [f"{self.source}: {len(b.bodies)} bodies ({b.total_mass:.2f} kg), "
                 f"{len(b.joints) + 1} joints, {len(m.muscles)} muscles"]
        lines += ["approximated:"] + [f"  {n}" for n in self.approximated]
        lines += ["left out:"] + [f"  {n}" for n in self.dropped or ("nothing",)]
        return "\n".join(lines)


def import_osim(path) -> Imported:
    """The biped and muscle set of the .osim model at `path`, checked as simkit builds them
    (at dt `paths.DT`, NumPy engine); MusclegaitError (one line) naming what stops it."""
    doc = read_document(path)
    skel = skeleton(doc)
    muscles, notes = muscle_set(doc, skel, doc.name)
    where = f"{path}"
    check_against(muscles, skel.biped, where)
    simkit.build(skel.biped, DT, muscles=muscles, engine="numpy")    # every check the simulator makes
    return Imported(skel.biped, muscles, skel.maps, skel.notes + tuple(notes), doc.dropped,
                    str(path), doc.credits)


def write_import(imported: Imported, out_dir) -> list[Path]:
    """biped.toml, muscles.toml and import-report.txt in `out_dir` (made if missing, its parent
    must exist), each written whole; the existing files are replaced only when all are ready."""
    out = Path(out_dir)
    if not out.parent.is_dir():
        raise MusclegaitError(f"{out.parent}: no such directory")
    if out.exists() and not out.is_dir():
        raise MusclegaitError(f"{out}: exists and is not a directory")
    header = (f"Imported from {Path(imported.source).name} by `musclegait import-osim`.\n"
              f"The model's credits: {imported.credits}" if imported.credits else
              f"Imported from {Path(imported.source).name} by `musclegait import-osim`.")
    texts = {BIPED_FILE: toml_io.dumps(imported.biped, header=header),
             MUSCLES_FILE: toml_io.dumps(imported.muscles, header=header),
             REPORT_FILE: imported.report() + "\n"}
    out.mkdir(exist_ok=True)
    tmps = {name: out / f".{name}.{os.getpid()}.tmp" for name in texts}
    try:
        for name, text in texts.items():
            tmps[name].write_text(text, encoding="utf-8")
        for name in texts:
            os.replace(tmps[name], out / name)
    finally:
        for tmp in tmps.values():
            tmp.unlink(missing_ok=True)
    return [out / name for name in texts]
