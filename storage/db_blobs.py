"""The snapshot database's blob codec (little-endian arrays with their dtype and shape), the
digest that binds a clip's stored motion, and the checks of every stored value read back."""

from __future__ import annotations

import hashlib
import json
import math
import re

import numpy as np

from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import N_CANONICAL

from .db_errors import StoredMotionError

# --------------------------------------------------------------------------- blobs


def pack(a: np.ndarray, dtype=np.float32) -> tuple[str, str, bytes]:
    """``(dtype, shape JSON, bytes)`` of ``a`` as little-endian ``dtype``."""
    arr = np.ascontiguousarray(np.asarray(a).astype(np.dtype(dtype).newbyteorder("<"), copy=False))
    return arr.dtype.str, json.dumps(list(arr.shape)), arr.tobytes()


def unpack(dtype: str, shape: str, data: bytes) -> np.ndarray:
    """Inverse of :func:`pack` (a read-only array over ``data``)."""
    return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(json.loads(shape))


def motion_digest(rows) -> str:
    """sha256 (hex) of a clip's ``clip_arrays`` rows, the binding of its stored motion.

    Parameters
    ----------
    rows : iterable of (name, dtype, shape, data)
        In name order (SQLite's ``ORDER BY name``, which for these ASCII names is Python's
        ``sorted``). Each of the four values is hashed as an 8-byte big-endian length followed
        by its bytes (text as UTF-8), so no two row lists hash alike by shifting a boundary.
    """
    h = hashlib.sha256()
    for row in rows:
        for value in row:
            b = value if isinstance(value, bytes) else str(value).encode("utf-8", "surrogatepass")
            h.update(len(b).to_bytes(8, "big"))
            h.update(b)
    return h.hexdigest()


def prepared_motion_digest(arrays: dict) -> str:
    """:func:`motion_digest` of ``name -> (dtype, shape JSON, bytes)`` (a :class:`PreparedClip`'s)."""
    return motion_digest((name, *arrays[name]) for name in sorted(arrays))


def motion_arrays(clip: CanonicalClip) -> dict[str, tuple[str, str, bytes]]:
    """The ``clip_arrays`` rows an import stores for ``clip``: ``name -> (dtype, shape JSON, bytes)``
    (``positions``; ``rotations``, ``root`` and ``offsets`` when it has a canonical motion)."""
    arrays = {"positions": pack(clip.positions)}
    if clip.motion is not None:
        arrays["rotations"] = pack(clip.motion.rotations)
        arrays["root"] = pack(clip.motion.root_positions)
        arrays["offsets"] = pack(clip.motion.skeleton.offsets)
    return arrays


def clip_motion_digest(clip: CanonicalClip) -> str:
    """The ``motion_sha256`` an import of ``clip`` records (deterministic: the same file read by
    the same reader gives the same digest, which is how a verification re-derives it)."""
    return prepared_motion_digest(motion_arrays(clip))


# --------------------------------------------------------------------------- checks of what is read

#: ``clips.n_frames`` must be below this (and above 0).
MAX_FRAMES = 10**8
#: Longest file path a ``sources`` row may hold (characters; PATH_MAX on Linux).
MAX_PATH_CHARS = 4096
_HEX64 = re.compile(r"[0-9a-f]{64}")
#: Largest frame rate accepted (frames per second).
MAX_FPS = 1e6
#: Largest magnitude of any stored coordinate (metres, or statures in the body frame).
MAX_ABS_VALUE = 1e6
#: A stored rotation quaternion's norm must lie within this of 1.
QUAT_NORM_TOL = 1e-3

# name -> (dtype string, shape with None for the clip's frame count)
ARRAY_SPECS = {
    "offsets": ("<f4", (N_CANONICAL, 3)),
    "positions": ("<f4", (None, N_CANONICAL, 3)),
    "root": ("<f4", (None, 3)),
    "rotations": ("<f4", (None, N_CANONICAL, 4)),
}
_MOTION_NAMES = ("offsets", "root", "rotations")  # stored together or not at all
_HEX64 = re.compile(r"[0-9a-f]{64}")
_MAX_SHAPE_CHARS = 100
_MAX_SETTING_CHARS = 1 << 20


def _show(value, n: int = 40) -> str:
    """A short repr of a stored value for a message (long text and blobs cut)."""
    if isinstance(value, bytes):
        return f"a {len(value)}-byte blob"
    r = repr(value)
    return r if len(r) <= n else r[: n - 3] + "..."


def _printable(text: str, n: int = 80) -> str:
    """``text`` for a one-line message: control characters escaped, cut to ``n`` characters."""
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return out if len(out) <= n else out[: n - 3] + "..."


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_real(v) -> bool:
    """A finite number as SQLite returns it (REAL columns may hold integers)."""
    return (isinstance(v, float) or _is_int(v)) and math.isfinite(v)


def _within(a: np.ndarray, bound: float) -> bool:
    """Every value finite and within ``[-bound, bound]`` (NaN propagates through min and max)."""
    return a.size == 0 or bool(a.min() >= -bound and a.max() <= bound)


def check_blob(where: str, name: str, dtype, shape, data, n_frames: int) -> np.ndarray:
    """One ``clip_arrays`` row checked and viewed as an array (read-only, over ``data``).

    Parameters
    ----------
    where : str
        Prefix of the message (file, table, clip).
    name, dtype, shape, data
        The row's columns as stored: the dtype string must be exactly the expected one
        (``'<f4'``), ``shape`` JSON of exactly the expected shape (see :data:`ARRAY_SPECS`,
        the frame count being ``n_frames``), ``data`` a blob of exactly that many bytes, every
        value finite and within :data:`MAX_ABS_VALUE`, every rotation quaternion of norm
        1 +- :data:`QUAT_NORM_TOL`.

    Raises
    ------
    StoredMotionError
        Naming ``where``, the array and what is wrong; nothing was allocated for the values.
    """
    def bad(what: str) -> StoredMotionError:
        return StoredMotionError(f"{where}: array {name!r}: {what}")

    if not isinstance(name, str) or name not in ARRAY_SPECS:
        raise StoredMotionError(f"{where}: an array this program does not write ({_show(name)})")
    want_dtype, spec = ARRAY_SPECS[name]
    want = tuple(n_frames if d is None else d for d in spec)
    if dtype != want_dtype:
        raise bad(f"dtype is {_show(dtype)}, expected {want_dtype!r}")
    if not isinstance(shape, str) or len(shape) > _MAX_SHAPE_CHARS:
        raise bad(f"shape is {_show(shape)}, expected {json.dumps(list(want))}")
    try:
        got = json.loads(shape)
    except (ValueError, RecursionError):
        raise bad(f"shape {_show(shape)} is not JSON") from None
    if not (isinstance(got, list) and all(_is_int(d) for d in got) and tuple(got) == want):
        raise bad(f"shape is {_show(shape)}, expected {json.dumps(list(want))} (clips.n_frames {n_frames})")
    if not isinstance(data, bytes):
        raise bad(f"data is {_show(data)}, not a blob")
    size = 4 * math.prod(want)
    if len(data) != size:
        raise bad(f"data holds {len(data)} bytes, shape {list(want)} of {want_dtype} needs {size}")
    a = np.frombuffer(data, dtype=want_dtype).reshape(want)
    if not _within(a, MAX_ABS_VALUE):
        finite = np.isfinite(a)
        if not finite.all():
            i = np.argwhere(~finite)[0]
            raise bad(f"a value that is not finite ({a[tuple(i)]}) at index {i.tolist()}")
        raise bad(f"a value beyond +-{MAX_ABS_VALUE:g}")
    if name == "rotations" and a.size:
        norm = np.sqrt(np.einsum("...i,...i->...", a, a))  # float32: ample for a 1e-3 tolerance
        off = np.abs(norm - 1.0) > QUAT_NORM_TOL
        if off.any():
            f, j = np.argwhere(off)[0]
            raise bad(f"frame {f}, joint {j}: a rotation quaternion of norm {norm[f, j]:.6g} (not a unit quaternion)")
    return a
