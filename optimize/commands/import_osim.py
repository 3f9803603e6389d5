"""`musclegait import-osim MODEL.osim -o DIR/`: a person's own body from a scaled OpenSim model:
DIR/biped.toml (its bodies and joints under OpenSim's names), DIR/muscles.toml (its muscles, the
elastic tendon) and DIR/import-report.txt, the report it prints of what was approximated and
left out (`storage.interop.osim_import`, docs/import-osim.md)."""
from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("model", type=Path, metavar="MODEL.osim",
                        help="an OpenSim 4 model of the gait2392 family (e.g. a scaled subject's)")
    parser.add_argument("-o", "--out", type=Path, required=True, metavar="DIR",
                        help="the folder to write biped.toml, muscles.toml and import-report.txt "
                             "into (made if missing)")


def run(args) -> int:
    # import cost: the importer and the simulator it checks the result with (~0.7 s), not for --help
    from storage.interop.osim_import import import_osim, write_import
    imported = import_osim(args.model)
    written = write_import(imported, args.out)
    print(imported.report())
    print(f"wrote {', '.join(str(p) for p in written)}")
    return 0
