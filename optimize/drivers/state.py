"""A driver's state as data, the form a run file stores it in: named numpy arrays and a JSON-able
dict, and back.

`encode({name: value})` puts each value where it fits: an array (numpy arrays, numpy scalars,
lists or tuples of them) under its name in `arrays`, anything else that JSON holds (None,
bools, numbers, strings, lists and dicts of them) in `attrs["fields"]`; `attrs["kinds"]` says
how each array comes back, and `attrs["aliases"]` names the fields that are one array object
(pycma keeps `es.C` and `es.sm.C` as one). `decode` gives the values back, checking every
entry's type: what it returns is numbers, strings, lists, dicts and arrays, never an object
the data names. A driver puts the values into objects it built itself (Driver.from_state).
"""
from __future__ import annotations

import numpy as np

# Array dtypes a checkpoint may hold (the run file keeps them in a float64 and an int64 column).
DTYPES = ("float64", "int64", "int32", "uint32", "bool")
KINDS = ("array", "scalar", "list", "tuple")   # an ndarray, a numpy scalar, a list/tuple of either


class BadState(ValueError):
    """A state that is not what a driver writes (a damaged or edited checkpoint)."""


def encode(values: dict) -> tuple[dict, dict]:
    """(arrays {name: ndarray}, attrs {"fields", "kinds", "aliases"}) for `values`."""
    arrays, fields, kinds, aliases, seen = {}, {}, {}, {}, {}
    for name, v in values.items():
        if isinstance(v, np.ndarray) and id(v) in seen:
            aliases[name] = seen[id(v)]
            continue
        if isinstance(v, np.ndarray):
            seen[id(v)] = name
            arrays[name], kinds[name] = v.copy(), "array"
        elif isinstance(v, np.generic):
            arrays[name], kinds[name] = np.asarray(v), "scalar"
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, (np.ndarray, np.generic))
                                                        for x in v):
            arrays[name], kinds[name] = np.array(v), type(v).__name__
        else:
            fields[name] = _plain(v, name)
    for name, a in arrays.items():
        if a.dtype.name not in DTYPES:
            raise TypeError(f"state field {name}: dtype {a.dtype} (a checkpoint holds {DTYPES})")
    return arrays, {"fields": fields, "kinds": kinds, "aliases": aliases}


def decode(arrays: dict, attrs: dict) -> dict:
    """The values `encode` was given (arrays copied); BadState when the data is not what
    encode writes."""
    fields, kinds, aliases = (_mapping(attrs, k) for k in ("fields", "kinds", "aliases"))
    if set(kinds) != set(arrays):
        raise BadState(f"arrays {sorted(arrays)} and their kinds {sorted(kinds)} differ")
    out = dict(fields)
    for name, kind in kinds.items():
        a = arrays[name]
        if not isinstance(a, np.ndarray) or a.dtype.name not in DTYPES:
            raise BadState(f"field {name}: not an array of {', '.join(DTYPES)}")
        if kind == "array":
            out[name] = a.copy()
        elif kind == "scalar" and a.ndim == 0:
            out[name] = a[()]
        elif kind in ("list", "tuple") and a.ndim >= 1:
            items = [x.copy() if a.ndim > 1 else x for x in a]
            out[name] = items if kind == "list" else tuple(items)
        else:
            raise BadState(f"field {name}: kind {kind!r} of an array of shape {a.shape}")
    for name, target in aliases.items():
        if not isinstance(target, str) or kinds.get(target) != "array" or name in out:
            raise BadState(f"field {name}: alias of {target!r}, which is no array field")
        out[name] = out[target]
    return out


def take(values: dict, name: str, *types):
    """values[name], which must be of one of `types` (bool is not an int here); BadState else."""
    if name not in values:
        raise BadState(f"no field {name}")
    v = values[name]
    if not isinstance(v, types) or (isinstance(v, (bool, np.bool_)) and bool not in types):
        raise BadState(f"field {name}: {type(v).__name__}, expected "
                       f"{' or '.join(t.__name__ for t in types)}")
    return v


def take_array(values: dict, name: str, dtype: str, shape: tuple) -> np.ndarray:
    """values[name], an ndarray of `dtype` and `shape` (None: any length along that axis)."""
    a = take(values, name, np.ndarray)
    if a.dtype.name != dtype or a.ndim != len(shape) or any(
            n is not None and n != m for n, m in zip(shape, a.shape)):
        raise BadState(f"field {name}: {a.dtype} array of shape {a.shape}, expected {dtype} "
                       f"of shape {tuple('any' if n is None else n for n in shape)}")
    return a


def _mapping(attrs, key: str) -> dict:
    v = attrs.get(key) if isinstance(attrs, dict) else None
    if not isinstance(v, dict) or not all(isinstance(k, str) for k in v):
        raise BadState(f"attribute {key!r} is not a JSON object")
    return v


def _plain(v, name: str):
    """v as JSON-able Python (numpy scalars inside lists and dicts made plain); TypeError for
    anything JSON cannot hold."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v.item() if isinstance(v, np.generic) else v
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_plain(x, name) for x in v]
    if isinstance(v, dict) and all(isinstance(k, str) for k in v):
        return {k: _plain(x, name) for k, x in v.items()}
    raise TypeError(f"state field {name}: {type(v).__name__} is not data a checkpoint holds")
