"""Constant tables derived from a Model (index arrays, selection and coefficient matrices of
the batched step), built on first use and kept as long as the model lives. The Model stays
plain data; a stage that wants precomputed constants decorates their builder with
`per_model`."""
from __future__ import annotations

import functools
import weakref


def per_model(build):
    """`build(model) -> tables`, called once per model (models hash by identity)."""
    cache = weakref.WeakKeyDictionary()

    @functools.wraps(build)
    def get(model):
        tables = cache.get(model)
        if tables is None:
            tables = cache[model] = build(model)
        return tables
    return get
