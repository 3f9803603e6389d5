"""`musclegait export-osim GAIT|BIPED.toml [--muscles SET] -o MODEL.osim`: the biped (and a
muscle set: by default a gait's own actuation) as an OpenSim model with named coordinates (see
`storage.interop.opensim_coords`)."""
from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("model", metavar="GAIT|BIPED.toml",
                        help="a built-in gait or biped (fWalk, bipV2) or a gait or biped TOML file")
    parser.add_argument("--muscles", metavar="SET|torque",
                        help="a muscle set to add as OpenSim muscles: a built-in name (muscle-56, "
                             "wang2012, ...) or a muscle-set TOML file; torque: none (default: "
                             "the set a gait file names, none for a biped)")
    parser.add_argument("-o", "--out", type=Path, required=True, metavar="MODEL.osim")


def run(args) -> int:
    # import cost: the gait readers and the simulator (~0.7 s), not for --help
    from gaits.library import biped_of
    from gaits.muscles import load_muscles
    from optimize.actuation import TORQUE
    from storage.interop.opensim_model import write_osim
    biped = biped_of(args.model)
    actuation = args.muscles or _own_actuation(args.model)
    muscles = None if actuation == TORQUE else load_muscles(actuation, biped)
    out = write_osim(biped, args.out, muscles)
    extra = f", {len(muscles.muscles)} muscles" if muscles else ""
    print(f"wrote {out} ({len(biped.bodies)} bodies, {len(biped.joints) + 1} joints{extra})")
    return 0


def _own_actuation(model) -> str:
    """The actuation a gait names; torque for a biped."""
    # import cost: the gait readers (~0.1 s), not for --help
    from gaits.library import GAITS, load_gait
    from gaits.schema import Gait
    from gaits.toml_io import FORMATS, load_toml
    text = str(model)
    is_gait = text.lower() in (g.lower() for g in GAITS) or \
        (Path(text).is_file() and load_toml(text).get("format") == FORMATS[Gait])
    return load_gait(model).actuation if is_gait else "torque"
