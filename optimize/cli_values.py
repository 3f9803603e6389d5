"""Numbers in and JSON out of the `musclegait` commands.

In: argparse types that accept only finite numbers in range (nan and inf parse as floats in
Python, and a negative time or rate means nothing), so argparse names the option in its one-line
error. Out: `dumps`, strict JSON, where a non-finite number is null (JSON has no NaN)."""
from __future__ import annotations

import argparse
import json
import math


def add_engine_argument(p, default_help: str = "the default") -> None:
    """--engine compiled|numpy (simkit.engine.ENGINES); an unknown name is one line, exit 2."""
    p.add_argument("--engine", metavar="compiled|numpy",
                   help=f"what runs the rollouts: compiled (Numba) or numpy (the reference); "
                        f"default: {default_help}")


def add_rollout_argument(p, help: str = "rollout id, or best (default)") -> None:
    """--rollout best|ID: which of a run file's rollouts a command reads."""
    p.add_argument("--rollout", default="best", metavar="best|ID", help=help)


def _parse(text: str, kind=float):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {'an integer' if kind is int else 'a number'}: "
                                         f"{text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def finite(text: str) -> float:
    return _parse(text)


def positive(text: str) -> float:
    value = _parse(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def non_negative(text: str) -> float:
    value = _parse(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value + 0.0                                # -0.0 -> 0.0


def at_least(minimum: int):
    """The argparse type of an integer >= minimum."""
    def integer(text: str) -> int:
        value = _parse(text, int)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text!r}")
        return value
    integer.__name__ = f"integer >= {minimum}"
    return integer


def dumps(obj, indent: int | None = None) -> str:
    """Strict JSON of dicts/lists of numbers and strings (numpy scalars too); nan/inf -> null."""
    try:                                  # plain values (simulate's outcome): no storage import
        return json.dumps(obj, indent=indent, allow_nan=False)
    except (TypeError, ValueError):       # numpy integers, nan or inf
        from storage.browse import jsonable   # import cost: h5py, 40 ms, which plain values skip
        return json.dumps(jsonable(obj), indent=indent, allow_nan=False)
