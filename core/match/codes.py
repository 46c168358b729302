"""Start views from precomputed angle codes (the coarse pass).

The start views are the same for every query, so the projected angle of every bone of every
snapshot seen from them is computed once, when the index is built, and stored as an 8-bit code
(units of 2 pi / 256, about 1.4 deg; the difference of two codes wraps modulo 256 like the
angles do). A start view then costs a subtraction, a wrap and a multiply-add per bone instead
of a projection and an atan2: the six principal and eight corner views of the coarse pass cost
about as much as one full camera evaluation. Views opposite each other (and the two poles) see
mirror images, so 7 tables serve the 14 cube views.
"""

from __future__ import annotations

import functools

import numpy as np

from .. import camera as cam
from ..bone_table import BONE_SLOTS
from ._kernel_ops import LANES
from .kernels import _code_kernel

N_BONES = len(BONE_SLOTS)


def _image_matrix(az: float, el: float) -> np.ndarray:
    right, up, _ = cam.camera_axes(az, el)
    return np.stack([right, -up])  # [2, 3]: image x, y (down) of a body-frame vector


def view_tables(name: str):
    """Which precomputed angle table serves each start view of a view set.

    Returns ``(rep_az [T], rep_el [T], table [V], sign [V], offset [V])``: the cameras of the
    ``T`` tables, and for every view the table it reads with its code mapping
    ``code_view = sign * code_table + offset`` (sign +-1, offset 0 or 128: the image mirrored in
    x and/or y, i.e. angle pi - a, -a or a + pi).
    """
    vaz, vel, _ = cam.view_set(name)
    reps: list[int] = []
    table, sign, offset = [], [], []
    # an image flipped in x, y or both: angle -> pi - a, -a, a + pi
    flips = ((np.diag([-1.0, 1.0]), -1, 128), (np.diag([1.0, -1.0]), -1, 0), (np.diag([-1.0, -1.0]), 1, 128))
    for v in range(len(vaz)):
        m = _image_matrix(vaz[v], vel[v])
        for t, r in enumerate(reps):
            mr = _image_matrix(vaz[r], vel[r])
            hit = next(((s, o) for f, s, o in flips if np.allclose(f @ mr, m, atol=1e-9)), None)
            if np.allclose(mr, m, atol=1e-9):
                hit = (1, 0)
            if hit is not None:
                table.append(t)
                sign.append(hit[0])
                offset.append(hit[1])
                break
        else:
            table.append(len(reps))
            sign.append(1)
            offset.append(0)
            reps.append(v)
    return (np.asarray(vaz)[reps], np.asarray(vel)[reps], np.array(table, np.int64),
            np.array(sign, np.int32), np.array(offset, np.int32))


@functools.lru_cache(maxsize=None)
def view_tables_cached(name: str):
    """:func:`view_tables`, computed once per view set (it is slow numpy, and every coded coarse
    pass needs it)."""
    return view_tables(name)


def angle_codes(vectors: np.ndarray, name: str) -> np.ndarray:
    """Precomputed start-view angle codes of blocked bone vectors for the view set ``name``.

    Parameters
    ----------
    vectors : float32 array [n_blocks, N_BONES, 3, LANES]
    name : str
        A view set of :func:`sketchanim.core.camera.view_set`.

    Returns
    -------
    int8 array [n_blocks, T, N_BONES, LANES]
        The code of every bone seen from the camera of each of the ``T`` tables of
        :func:`view_tables`.
    """
    raz, rel, *_ = view_tables(name)
    T = np.empty((vectors.shape[0], len(raz), N_BONES, LANES), np.int8)
    _code_kernel(vectors, np.cos(raz).astype(np.float32), np.sin(raz).astype(np.float32),
                 np.cos(rel).astype(np.float32), np.sin(rel).astype(np.float32), T)
    return T
