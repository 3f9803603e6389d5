"""`musclegait replay RUN.h5 [--out FILE.mp4|.gif|.png]`: 3D replay of a rollout (PyVista)."""
from __future__ import annotations

import sys

from gaits.errors import MusclegaitError
from optimize.cli_values import add_rollout_argument, non_negative, positive


def add_arguments(parser) -> None:
    parser.add_argument("run", metavar="RUN.h5")
    add_rollout_argument(parser)
    parser.add_argument("--out", metavar="FILE.mp4|.gif|.png",
                        help="render offscreen to a file (default: interactive window)")
    parser.add_argument("--fps", type=positive, default=30.0, help="frames per second (real time)")
    parser.add_argument("--size", default=None, metavar="WxH",
                        help="pixels, multiples of 16 (default 800x608; window 1024x768)")
    parser.add_argument("--time", type=non_negative, metavar="SECONDS",
                        help="time of the PNG frame (default 0; past the end: the last frame)")


def run(args) -> int:
    # import cost: h5py and NumPy (~0.6 s; PyVista when it plays), not for --help
    from storage import replay
    from storage.browse import resolve_rollout
    from storage.reader import Run
    run_ = Run(args.run)
    rollout = resolve_rollout(run_, args.rollout)
    size = _size(args.size or ("800x608" if args.out else "1024x768"))
    if args.out is None:
        replay.interactive(run_, rollout, size=size)
        return 0
    at = args.time or 0.0
    if args.time is not None and not args.out.lower().endswith(".png"):
        _warn("--time is for a PNG frame; a GIF or MP4 shows the whole rollout")
    elif args.time is not None:
        at, warning = replay.png_time(run_, rollout, args.time)
        if warning:
            _warn(warning)
    out = replay.render(run_, rollout, args.out, fps=args.fps, size=size, at=at)
    print(f"wrote {out}")
    return 0


def _warn(text: str) -> None:
    print(f"musclegait replay: warning: {text}", file=sys.stderr)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise MusclegaitError(f"--size must be WxH pixels (e.g. 800x608), got {text!r}") from None
    return w, h
