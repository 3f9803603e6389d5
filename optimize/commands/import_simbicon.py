"""`musclegait import-simbicon FILE [-o OUT.toml] [--biped BIPED] [--muscles] [--strict]`: convert
a SimBiCon file to our TOML: an .rbs figure to a biped (with `--muscles`: its `Muscle` blocks and
joints' `actuationType` to a muscle set), an .sbc controller (with its loadCharacterState start
state) to a gait, an .rs state to a start state. What the reader lets pass as SimBiCon does
(lines matching no keyword, a body without mass) is printed once each on stderr as
`file:line: ignored: ...` / `file:line: default: ...`; `--strict` makes the first an error."""
from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

from gaits.errors import MusclegaitError


def add_arguments(parser) -> None:
    parser.add_argument("file", type=Path, help="a SimBiCon .rbs, .sbc or .rs file")
    parser.add_argument("-o", "--output", type=Path, metavar="OUT.toml",
                        help="write the TOML here (atomically) instead of to stdout")
    parser.add_argument("--biped", metavar="BIPED",
                        help="for .sbc and .rs: the biped, a built-in name or a biped .toml file "
                             "(default bipV2)")
    parser.add_argument("--muscles", action="store_true",
                        help="for .rbs: convert its muscles (the report's `Muscle` blocks) to a "
                             "muscle set instead of its figure")
    parser.add_argument("--strict", action="store_true",
                        help="refuse lines SimBiCon would ignore and bodies left to its defaults")


def run(args) -> int:
    # import cost: the gait readers (~0.1 s), not for --help
    from gaits import toml_io
    from gaits.simbicon import ReadNote
    if args.output is not None and _same_file(args.file, args.output):
        raise MusclegaitError(f"-o {args.output}: is the SimBiCon file being converted; "
                              "write the TOML elsewhere")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("error" if args.strict else "always", ReadNote)
        try:
            obj, ref = _read(args)
        except ReadNote as note:
            raise MusclegaitError(f"{note} (an error with --strict)") from None
    for w in caught:                                  # ours once each, others as Python shows them
        if not isinstance(w.message, ReadNote):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    for text in dict.fromkeys(str(w.message) for w in caught if isinstance(w.message, ReadNote)):
        print(text, file=sys.stderr)
    header = f"Converted from the SimBiCon file {args.file.name} by `musclegait import-simbicon`."
    if args.output is None:
        sys.stdout.write(toml_io.dumps(obj, header=header, biped_ref=ref))
        return 0
    try:
        toml_io.write(obj, args.output, header=header, biped_ref=ref)
    except OSError as exc:
        raise MusclegaitError(f"cannot write {args.output}: {exc.strerror}") from None
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def _same_file(a: Path, b: Path) -> bool:
    """a and b name one file (also through links or another spelling of the path)."""
    try:
        return a.resolve() == b.resolve() or (b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _read(args):
    """The object the file holds, and how a gait names its biped (None: not a gait)."""
    # import cost: the gait readers (~0.1 s), not for --help
    from gaits import library, simbicon
    from gaits.schema import Gait

    kind, ref = args.file.suffix.lower(), None
    if kind == ".rbs":
        if args.biped:
            raise MusclegaitError("--biped applies to .sbc and .rs files, not to .rbs")
        if args.muscles:
            obj = simbicon.read_rbs_muscles(args.file)
            if obj is None:
                raise MusclegaitError(f"{args.file}: the file has no Muscle blocks")
        else:
            obj = simbicon.read_rbs(args.file)
    elif kind in (".sbc", ".rs"):
        spec = args.biped or "bipV2"
        biped = library.load_biped(spec)
        if kind == ".rs":
            obj = simbicon.read_rs(args.file, biped)
        else:
            obj = Gait(args.file.stem, biped, simbicon.read_sbc(args.file, biped))
            ref = _biped_reference(spec, library.BIPEDS, args.output)
    else:
        raise MusclegaitError(f"{args.file}: expected a .rbs, .sbc or .rs file")
    if args.muscles and kind != ".rbs":
        raise MusclegaitError("--muscles applies to .rbs files")
    return obj, ref


def _biped_reference(spec: str, builtin, output) -> str:
    """How the gait file names its biped: a built-in name as such, a path relative to the output
    file's folder (absolute when writing to stdout)."""
    for name in builtin:
        if spec.lower() == name.lower():
            return name
    path = Path(spec).resolve()
    return os.path.relpath(path, output.resolve().parent) if output else str(path)
