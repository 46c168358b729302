"""Plain JSON for the values our documents carry: numpy arrays and scalars, paths, mappings."""

from __future__ import annotations

from pathlib import Path


def json_default(v):
    """``json.dumps(default=...)`` hook: numpy arrays -> lists, numpy scalars -> Python numbers,
    paths -> strings, read-only mappings -> dicts, sets -> lists; anything else is a TypeError."""
    import numpy as np

    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    if hasattr(v, "items"):
        return dict(v.items())
    if isinstance(v, (tuple, set, frozenset)):
        return list(v)
    raise TypeError(f"{type(v).__name__} is not a JSON value")
