"""`musclegait export-osim GAIT|BIPED.toml [--muscles SET] -o MODEL.osim`: the biped (and a
muscle set) as an OpenSim model with named coordinates (see `storage.interop.opensim_coords`)."""
from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("model", metavar="GAIT|BIPED.toml",
                        help="a built-in gait or biped (fWalk, bipV2) or a gait or biped TOML file")
    parser.add_argument("--muscles", metavar="SET",
                        help="a muscle set to add as OpenSim muscles: a built-in name (muscle-56, "
                             "wang2012, ...) or a muscle-set TOML file")
    parser.add_argument("-o", "--out", type=Path, required=True, metavar="MODEL.osim")


def run(args) -> int:
    from gaits.library import biped_of
    from gaits.muscles import load_muscles
    from storage.interop.opensim_model import write_osim
    biped = biped_of(args.model)
    muscles = load_muscles(args.muscles, biped) if args.muscles else None
    out = write_osim(biped, args.out, muscles)
    extra = f", {len(muscles.muscles)} muscles" if muscles else ""
    print(f"wrote {out} ({len(biped.bodies)} bodies, {len(biped.joints) + 1} joints{extra})")
    return 0
