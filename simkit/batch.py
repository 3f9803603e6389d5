"""Rows of batched records: every per-biped array leads with the batch axis B."""
from __future__ import annotations

from dataclasses import fields

import numpy as np


def take_rows(nt, rows):
    """A namedtuple of B-leading arrays (a compiled record's per-biped part) holding the bipeds
    `rows`; scalars (and 0-d arrays) are kept."""
    return type(nt)(*(a[rows] if isinstance(a, np.ndarray) and a.ndim else a for a in nt))


def take(obj, rows):
    """A new record of obj's type holding the bipeds `rows` (an index array, mask or slice):
    arrays are indexed on their leading axis, nested records with a `take` method take their
    rows, and the rest (None, scalars such as the time, tuples of static indices) is kept."""
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, np.ndarray):
            v = v[rows]
        elif hasattr(v, "take"):
            v = v.take(rows)
        out[f.name] = v
    return type(obj)(**out)
