"""Optional records: a stage whose record may be None (its model lacks the feature) dispatches on
the record's type when the step compiles, through a Numba `overload` per stage entry point (see
`simkit.compiled.stages`): for None it compiles to nothing, for a record to the stage's kernel."""
from __future__ import annotations

from numba.core import types
from numba.extending import overload


def is_none(t) -> bool:
    """The Numba type `t` is that of a None (or omitted) record."""
    return t is None or isinstance(t, (types.NoneType, types.Omitted))


def present(X):
    """True when the record X is not None (a compile-time constant; only its overload runs)."""


@overload(present, inline="always")
def _present(X):
    if is_none(X):
        return lambda X: False
    return lambda X: True
