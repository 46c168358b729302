"""Matching a 2D pose against the snapshot database: scores and the staged camera search.

For every snapshot the camera the sketch was drawn from is estimated (``camera.py``: start
views, then halving refinement steps around the best of them), and the pose error of the paper (Eq. 1) is the
weighted mean angle between each projected 3D bone and the sketched bone, normalised to [0, 1]
by pi and the total weight, plus a small camera prior on extreme elevations
(``ELEVATION_PRIOR``); the score is ``S_p = 1 - error`` (Eq. 2).

Left and right are unknown in a sketch: arms and legs are independent terms of the sum, so the
best of the four assignments is the better assignment per limb pair, found in one pass.

Two implementations of the same scores:

* numba kernels (``_refine_kernel``): bone vectors in structure-of-arrays blocks of ``LANES``
  snapshots that run the same camera schedule in lock step with branch-free selects; neighbour
  cameras by angle addition (no trig in the loop); a polynomial atan2 per projected bone;
* a pure-numpy reference (``errors_reference``, ``score_reference``, ``score_all_reference``,
  ``search(..., reference=True)``) the tests compare with.

The staged search (:class:`SearchPlan`): every snapshot gets a coarse camera search. For a
sketch of 6 bones or more it starts from cameras fitted in closed form to the sketch
(:mod:`camera_fit`: least-squares fits with the arms as drawn and swapped, the better camera by
pose error), the best 20 % refined by one 7.5 deg round (15 and 7.5 deg for a partial
sketch); for fewer bones, from start views read from angle codes precomputed with the index,
then two projected rounds from the best, the best 30 % getting a second start from the next
best view and a third round. The best fraction gets the full search (a dense grid of start
views, refinement from the two best, down to about 1 deg); the inner lane loops of both are
generated (:mod:`_kernelgen`). Top hits are
then refined over the full-rate frames around the matched snapshot when the caller supplies
them, reordered by how well their joints, seen from their cameras, land on the drawn joints
(:mod:`joint_fit`: the reported score is then ``S_p - beta x joint residual``, which separates
the many poses whose bone angles tie under pen noise), and one result is kept per clip
neighbourhood (hits within ``suppress_s`` of a better one in the same clip are dropped).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numba import njit, prange

from . import camera as cam
from . import camera_fit as _cfit
from . import joint_fit as _fit
from ._kernel_ops import CODE_UNIT, LANES, _INF, _JIT, _ZERO, _atan2, _code, _f32  # noqa: F401 (CODE_UNIT re-exported)
from ._kernel_ops import FIT_ROWS, prefetch_l1, prefetch_l2
from ._kernel_ops import (O_AZ, O_BAZ, O_BCS, O_BEL, O_BERR, O_BEST, O_BEST2, O_CUR, O_CUR1, O_CUR2, O_CUR3, O_EL,
                          O_ERR, O_VIEWS, OI_BSW, OI_BVIEW, OI_BVIEW2, OI_SW, OI_VIEWS, _I_VIEWS, _R_VIEWS)
from ._unrolled_eval import coded_view as _coded_view, step_azimuth as _step_azimuth, step_elevation as _step_elevation
from ._unrolled_eval import eval_current as _eval_current
from ._unrolled_eval import fit_camera as _fit_camera
from .bone_table import BONE_KINDS, BONE_SLOTS, N_CENTRE, N_LIMB  # noqa: F401  (BONE_KINDS re-exported)
from .pose2d import Pose2D
from .skeleton import CANONICAL_INDEX, N_CANONICAL

# Camera prior: elevations (deg) outside [low, high] are less likely (animators draw from about
# eye level or a little above; from below and straight above are rare). The penalty on the
# normalised error rises linearly in sin(elevation) from 0 at the bound to ``weight`` at the
# pole; it is part of the reported score, and makes the depth-reversed reading of a pose (the
# mirror-in-depth seen from the opposite elevation) lose against the upright one.
ELEVATION_PRIOR = (-30.0, 60.0, 0.03)

# A sketched bone shorter than this fraction of the figure's size gets a proportionally smaller
# weight: its direction is mostly drawing noise (a shoulder seen from the side). Measured:
# 0 -> 0.25 raised pose hit@1 at 2 % jitter from 0.94 to 0.97; values up to 1.0 are the same.
RELIABLE_LENGTH = 0.25


# numba stamps the cache of this module's kernels with this file only, yet they compile in the
# code of _kernel_ops.py, _unrolled_eval.py and bone_table.py: the digest of those files is kept
# here (tests/core/test_kernelgen.py checks it; `python -m sketchanim.core._kernelgen` prints it),
# so that changing them changes this file and renews the cache instead of loading stale kernels.
KERNEL_SOURCES_SHA256 = "09a83595b6c54d663ca68aa79fa6f99b43ee54dfb79c10e53163d26e505ff4cf"

N_BONES = len(BONE_SLOTS)
BONE_NAMES: tuple[str, ...] = tuple(s[0] for s in BONE_SLOTS)
BONE_FROM = np.array([CANONICAL_INDEX[s[1]] for s in BONE_SLOTS], np.int64)
BONE_TO = np.array([CANONICAL_INDEX[s[2]] for s in BONE_SLOTS], np.int64)
BONE_WEIGHT = np.array([s[3] for s in BONE_SLOTS], np.float64)

SWAP_NAMES: tuple[str, ...] = ("none", "arms", "legs", "both")

_CHUNK = 8  # blocks per parallel task (scratch arrays are allocated once per task)
# What keeps these loops vectorised (check with inspect_asm: zmm/ymm "ps" instructions):
# * lane loops run over an UNSIGNED runtime count: numba adds a negative-index wraparound check
#   to signed indices, and a compile-time trip count gets fully unrolled into scalar code;
# * error_model="numpy": no ZeroDivisionError branch on every division;
# * rows are taken as 1D views outside the lane loops; selects instead of branches;
# * no select of a select on loaded values (``a if c1 else (b if c2 else d)``): such a loop
#   stayed scalar; min / max where they say the same (match._from_views, 4x faster).


class MatchError(ValueError):
    """A query that cannot be matched (no usable bones, an empty database...)."""


# ---------------------------------------------------------------------------------------------
# Database side


def bone_vectors(positions: np.ndarray) -> np.ndarray:
    """3D bone vectors of body-frame poses.

    Parameters
    ----------
    positions : array [N, 18, 3]

    Returns
    -------
    float32 array [N, N_BONES, 3], in ``BONE_SLOTS`` order.
    """
    p = np.asarray(positions, dtype=np.float32)
    return p[:, BONE_TO] - p[:, BONE_FROM]


@dataclass(frozen=True, eq=False)
class SnapshotIndex:
    """Snapshots prepared for the kernels.

    Attributes
    ----------
    vectors : float32 array [n_blocks, N_BONES, 3, LANES]
        Bone vectors, structure of arrays, padded with zero bones to whole blocks.
    n : int
        Number of real snapshots.
    clip_ids, frames : int arrays [n]
        Clip id and 0-based source frame of every snapshot.
    times : float array [n]
        Seconds into the clip (``frames / fps``).
    codes : int8 array [n_blocks, T, N_BONES, LANES] or None
        Angle codes of every bone seen from the start views of ``code_views``
        (:func:`angle_codes`), read by the coarse pass instead of projecting.
    code_views : str
        The view set the codes were computed for.
    """

    vectors: np.ndarray
    n: int
    clip_ids: np.ndarray
    frames: np.ndarray
    times: np.ndarray
    codes: np.ndarray | None = None
    code_views: str = "cube"

    @classmethod
    def build(cls, positions, clip_ids=None, frames=None, fps=120.0, code_views: str | None = "cube") -> "SnapshotIndex":
        """Index body-frame snapshot poses.

        Parameters
        ----------
        positions : array [N, 18, 3]
            Body-frame joint positions (pelvis at the origin, stature 1, facing +Z, Y up).
        clip_ids, frames : int arrays [N] or None
            Default: one clip 0 with frames 0..N-1.
        fps : float or array [N]
            Source frame rate of each snapshot's clip (for the +-1 s neighbourhoods).
        code_views : str or None
            Start views whose angle codes are precomputed for the coarse pass (None: none; the
            coarse pass then projects every start view; 7 bytes per bone and snapshot for "cube").
        """
        pos = np.asarray(positions)
        if pos.ndim != 3 or pos.shape[1:] != (N_CANONICAL, 3):
            raise MatchError(f"snapshot positions must have shape (N, {N_CANONICAL}, 3), got {pos.shape}")
        n = pos.shape[0]
        clip_ids = np.zeros(n, np.int64) if clip_ids is None else np.asarray(clip_ids, np.int64)
        frames = np.arange(n, dtype=np.int64) if frames is None else np.asarray(frames, np.int64)
        if clip_ids.shape != (n,) or frames.shape != (n,):
            raise MatchError("clip_ids and frames must have one entry per snapshot")
        fps = np.broadcast_to(np.asarray(fps, np.float64), (n,))
        vec = blocked(bone_vectors(pos))
        codes = None if code_views is None else angle_codes(vec, code_views)
        return cls(vec, n, clip_ids, frames, frames / fps, codes, code_views or "")

    @property
    def n_blocks(self) -> int:
        return self.vectors.shape[0]

    def flat_vectors(self, idx=None) -> np.ndarray:
        """Bone vectors [m, N_BONES, 3] of snapshots ``idx`` (all when None)."""
        if idx is None:
            idx = np.arange(self.n)
        idx = np.asarray(idx, np.int64)
        return self.vectors[idx // LANES, :, :, idx % LANES]


@njit(parallel=True, **_JIT)
def gather_blocks(A, ids):
    """Lanes ``ids`` (int64 [m], flat snapshot indices) of a blocked array ``A`` [n_blocks, n1,
    n2, LANES] (bone vectors or angle codes) as a blocked array of their own, zero padded:
    ``blocked(A's flat rows ids)`` in one pass. Measured for 2 800 of 200 000 snapshots: numpy's
    fancy indexing and re-blocking 1.6 ms with the vectors coming from memory, 0.27 ms from
    cache; this 0.46 ms on one thread from memory, 0.16 ms on two from cache. Each lane reads
    ``n1 * n2`` values 256 bytes apart: sorted ``ids`` share cache lines.
    """
    m = ids.shape[0]
    n1 = A.shape[1]
    n2 = A.shape[2]
    nb = max(1, (m + LANES - 1) // LANES)
    out = np.zeros((nb, n1, n2, LANES), A.dtype)
    for jb in prange(nb):
        for jl in range(min(LANES, m - jb * LANES)):
            j = jb * LANES + jl
            sb = ids[j] // LANES
            sl = ids[j] % LANES
            for a in range(n1):
                for b in range(n2):
                    out[jb, a, b, jl] = A[sb, a, b, sl]
    return out


def blocked(vectors: np.ndarray) -> np.ndarray:
    """[N, B, 3] bone vectors -> [ceil(N / LANES), B, 3, LANES] float32, zero padded."""
    n, b, _ = vectors.shape
    nblk = max(1, -(-n // LANES))
    out = np.zeros((nblk * LANES, b, 3), np.float32)
    out[:n] = vectors
    return np.ascontiguousarray(out.reshape(nblk, LANES, b, 3).transpose(0, 2, 3, 1))


# ---------------------------------------------------------------------------------------------
# Query side


@dataclass(frozen=True, eq=False)
class Query:
    """A 2D pose prepared for the kernels.

    Attributes
    ----------
    dirs : float32 array [N_BONES, 2]
        Unit sketched bone directions (image x right, y down); zero where absent.
    weights : float32 array [N_BONES]
        Importance weight of every sketched bone (0 where absent).
    lr_known : bool
        False: search all four left/right assignments.
    vecs : float32 array [N_BONES, 2] or None
        Sketched bone vectors in units of the figure's size (the larger side of its joints'
        bounding box), zero where absent: what the fitted start camera is fitted to
        (:mod:`camera_fit`). None: unknown (the coarse pass then uses start views).
    """

    dirs: np.ndarray
    weights: np.ndarray
    lr_known: bool = False
    vecs: np.ndarray | None = None

    @property
    def angles(self) -> np.ndarray:
        """Sketched bone angles, float32 [N_BONES], ``atan2(y, x)`` in image coordinates."""
        return np.arctan2(self.dirs[:, 1], self.dirs[:, 0]).astype(np.float32)

    @property
    def weight_sum(self) -> float:
        return float(self.weights.sum(dtype=np.float64))

    @property
    def bones(self) -> tuple[str, ...]:
        """Names of the bones the query has."""
        return tuple(n for n, w in zip(BONE_NAMES, self.weights) if w > 0)


def prepare_query(pose: Pose2D, weights=None, reliable_length: float | None = None) -> Query:
    """Sketched bone directions and weights of a 2D pose.

    Parameters
    ----------
    pose : Pose2D
    weights : array [N_BONES] or None
        Per-slot weights (default ``BONE_WEIGHT``).
    reliable_length : float or None
        (default ``RELIABLE_LENGTH``) Bones shorter than this fraction of the figure's size (the larger side of the bounding box
        of its joints) are down-weighted in proportion.

    Raises
    ------
    MatchError
        When the pose has no bone of the table.
    """
    w = BONE_WEIGHT if weights is None else np.asarray(weights, np.float64)
    if reliable_length is None:
        reliable_length = RELIABLE_LENGTH
    if w.shape != (N_BONES,):
        raise MatchError(f"weights must have shape ({N_BONES},), got {w.shape}")
    p = pose.points
    have = pose.present[BONE_FROM] & pose.present[BONE_TO]
    d = np.where(have[:, None], p[BONE_TO] - p[BONE_FROM], 0.0)
    length = np.hypot(d[:, 0], d[:, 1])
    have &= length > 0
    if not have.any():
        raise MatchError("the pose has no bone to match (need at least two connected joints)")
    dirs = np.where(have[:, None], d / np.where(length > 0, length, 1.0)[:, None], 0.0)
    ww = np.where(have, w, 0.0)
    pts = p[pose.present]
    size = float(np.max(pts.max(0) - pts.min(0)))
    if reliable_length > 0 and size > 0:
        ww = ww * np.clip(length / (reliable_length * size), 0.0, 1.0)
    if not np.any(ww > 0):
        raise MatchError("the pose's bones all have zero weight")
    vecs = np.where(have[:, None], d / size, 0.0) if size > 0 else None
    return Query(dirs.astype(np.float32), ww.astype(np.float32), bool(pose.lr_known),
                 None if vecs is None else vecs.astype(np.float32))


def _as_query(q) -> Query:
    if isinstance(q, Query):
        return q
    if isinstance(q, Pose2D):
        return prepare_query(q)
    raise TypeError(f"expected a Pose2D or Query, got {type(q).__name__}")


# ---------------------------------------------------------------------------------------------
# Start views from precomputed angle codes (the coarse pass)
#
# The start views are the same for every query, so the projected angle of every bone of every
# snapshot seen from them is computed once, when the index is built, and stored as an 8-bit
# code (units of 2 pi / 256, about 1.4 deg; the difference of two codes wraps modulo 256 like
# the angles do). A start view then costs a subtraction, a wrap and a multiply-add per bone
# instead of a projection and an atan2: the six principal and eight corner views of the coarse
# pass cost about as much as one full camera evaluation. Views opposite each other (and the
# two poles) see mirror images, so 7 tables serve the 14 cube views.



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
def _view_tables_cached(name: str):
    return view_tables(name)


@njit(parallel=True, **_JIT)
def _code_kernel(V, ca, sa, ce, se, T):
    """Angle codes ``T`` [n_blocks, n_tables, N_BONES, LANES] int8 of the blocked bone vectors
    ``V`` seen from the cameras with cos/sin ``ca, sa, ce, se`` [n_tables]."""
    nblk = V.shape[0]
    nt = ca.shape[0]
    nl = np.uint64(V.shape[3])
    for blk in prange(nblk):
        for t in range(nt):
            ct = ca[t]
            st = sa[t]
            cp = ce[t]
            sp = se[t]
            for b in range(N_BONES):
                X = V[blk, b, 0]
                Y = V[blk, b, 1]
                Z = V[blk, b, 2]
                out = T[blk, t, b]
                for l in range(nl):
                    px = X[l] * ct - Z[l] * st
                    py = (X[l] * st + Z[l] * ct) * sp - Y[l] * cp
                    out[l] = np.int8(_code(_atan2(py, px)))


def angle_codes(vectors: np.ndarray, name: str) -> np.ndarray:
    """Precomputed start-view angle codes of blocked bone vectors for the view set ``name``."""
    raz, rel, *_ = view_tables(name)
    T = np.empty((vectors.shape[0], len(raz), N_BONES, LANES), np.int8)
    _code_kernel(vectors, np.cos(raz).astype(np.float32), np.sin(raz).astype(np.float32),
                 np.cos(rel).astype(np.float32), np.sin(rel).astype(np.float32), T)
    return T


# ---------------------------------------------------------------------------------------------
# The camera search kernel (its scratch row layout: _kernel_ops)


@njit(**_JIT)
def _scratch(L, nview):
    """Per-task scratch of the kernel: flat ``R`` float32 [rows * L] and ``I`` int32 [rows * L]
    (row layout in :mod:`_kernel_ops`; ``L`` must be ``LANES``, whose offsets are compiled in)."""
    return (np.empty((_R_VIEWS + 2 * nview) * L, np.float32),
            np.empty((_I_VIEWS + nview) * L, np.int32))


_LU = np.uint64(LANES)  # row offsets of the flat scratch (compile-time constants)
_LU2 = np.uint64(2 * LANES)
_LU3 = np.uint64(3 * LANES)


@njit(**_JIT)
def _rounds_rows(V, blk, S, W, P, lr_known, R, I, steps):
    """Halving refinement rounds on the current camera rows: per step h try az +- h, then
    el +- h (clamped at the poles), each taken at once where it is better."""
    for r in range(steps.shape[0]):
        h = steps[r]
        ch = _f32(math.cos(h))
        sh = _f32(math.sin(h))
        _step_azimuth(V, blk, S, W, P, lr_known, R, I, ch, sh, h)
        _step_azimuth(V, blk, S, W, P, lr_known, R, I, ch, -sh, -h)
        _step_elevation(V, blk, S, W, P, lr_known, R, I, ch, sh, h)
        _step_elevation(V, blk, S, W, P, lr_known, R, I, ch, -sh, -h)


@njit(**_JIT)
def _coded_views(T, blk, vtab, vsign, voff, vprior, S8, W, lr_known, R, I):
    """Errors of every start view of block ``blk`` from its angle codes ``T`` (the view's table
    ``vtab[v]`` mapped by ``vsign, voff``), written to the view rows like projected views:
    raw error (coded error x ``CODE_UNIT`` + the view's camera prior ``vprior``) and swap code."""
    for v in range(vtab.shape[0]):
        _coded_view(T, blk, np.uint64(vtab[v]), _f32(vsign[v]), _f32(voff[v]), vprior[v], S8, W, lr_known, R, I,
                    O_VIEWS + np.uint64(v) * _LU, OI_VIEWS + np.uint64(v) * _LU)


@njit(inline="always", **_JIT)
def _start_at_view(R, I, l, v, vcs, view_az, view_el, err, sw):
    """Lane ``l`` (uint64) of the current camera rows set to start view ``v`` (uint64; ``vcs``
    [4, V] its cos/sin, ``view_az, view_el`` its angles) with its error ``err`` and swap code ``sw``."""
    R[O_CUR + l] = vcs[0, v]
    R[O_CUR1 + l] = vcs[1, v]
    R[O_CUR2 + l] = vcs[2, v]
    R[O_CUR3 + l] = vcs[3, v]
    R[O_AZ + l] = view_az[v]
    R[O_EL + l] = view_el[v]
    R[O_ERR + l] = err
    I[OI_SW + l] = sw


@njit(**_JIT)
def _from_views(V, blk, S, W, P, lr_known, R, I, nview, nstart, view_az, view_el, vcs, view_pen, steps):
    """Refine block ``blk`` from the ``nstart`` best start views (their raw errors and swap
    codes already in the view rows; ``view_pen`` added when choosing, ties to the earlier view)
    over ``steps``; the best result is left in rows ``_R_BERR, _R_BAZ, _R_BEL`` / ``_I_BSW``.
    ``vcs`` [4, nview]: cos az, sin az, cos el, sin el of the views."""
    nl = np.uint64(V.shape[3])
    rvs = O_VIEWS + np.uint64(nview) * _LU  # the views' errors with their penalty
    if nstart <= 2:
        # one pass: every lane's best and second best view (ties to the earlier view)
        for l in range(nl):
            R[O_BEST + l] = _INF
            R[O_BEST2 + l] = _INF
            I[OI_BVIEW + l] = 0
            I[OI_BVIEW2 + l] = 0
        for v in range(nview):
            pen = view_pen[v]
            ve = O_VIEWS + np.uint64(v) * _LU
            for l in range(nl):
                # min / max, not nested selects: those left this loop scalar (12.9 -> 2.9 ns per
                # snapshot for 14 views); b1 <= b2 always, so min(b2, max(e, b1)) is the new second
                e = R[ve + l] + pen
                b1 = R[O_BEST + l]
                b2 = R[O_BEST2 + l]
                i1 = I[OI_BVIEW + l]
                i2 = I[OI_BVIEW2 + l]
                c1 = e < b1
                c2 = e < b2
                R[O_BEST2 + l] = min(b2, max(e, b1))
                I[OI_BVIEW2 + l] = i1 if c1 else (v if c2 else i2)
                R[O_BEST + l] = min(e, b1)
                I[OI_BVIEW + l] = v if c1 else i1
    else:
        for v in range(nview):
            pen = view_pen[v]
            ve = O_VIEWS + np.uint64(v) * _LU
            vs = rvs + np.uint64(v) * _LU
            for l in range(nl):
                R[vs + l] = R[ve + l] + pen
    for l in range(nl):
        R[O_BERR + l] = _INF
    for k in range(nstart):
        # the k-th best view of every lane starts this refinement
        if nstart > 2:
            for l in range(nl):
                R[O_BEST + l] = _INF
                I[OI_BVIEW + l] = 0
            for v in range(nview):
                vs = rvs + np.uint64(v) * _LU
                for l in range(nl):
                    b = R[vs + l] < R[O_BEST + l]
                    R[O_BEST + l] = R[vs + l] if b else R[O_BEST + l]
                    I[OI_BVIEW + l] = v if b else I[OI_BVIEW + l]
        src = OI_BVIEW if (nstart > 2 or k == 0) else OI_BVIEW2
        for l in range(nl):
            bi = np.uint64(I[src + l])
            if nstart > 2:
                R[rvs + bi * _LU + l] = _INF
            _start_at_view(R, I, l, bi, vcs, view_az, view_el, R[O_VIEWS + bi * _LU + l], I[OI_VIEWS + bi * _LU + l])
        _rounds_rows(V, blk, S, W, P, lr_known, R, I, steps)
        for l in range(nl):
            b = R[O_ERR + l] < R[O_BERR + l]
            R[O_BERR + l] = R[O_ERR + l] if b else R[O_BERR + l]
            R[O_BAZ + l] = R[O_AZ + l] if b else R[O_BAZ + l]
            R[O_BEL + l] = R[O_EL + l] if b else R[O_BEL + l]
            I[OI_BSW + l] = I[OI_SW + l] if b else I[OI_BSW + l]
            R[O_BCS + l] = R[O_CUR + l] if b else R[O_BCS + l]
            R[O_BCS + _LU + l] = R[O_CUR1 + l] if b else R[O_BCS + _LU + l]
            R[O_BCS + _LU2 + l] = R[O_CUR2 + l] if b else R[O_BCS + _LU2 + l]
            R[O_BCS + _LU3 + l] = R[O_CUR3 + l] if b else R[O_BCS + _LU3 + l]


@njit(**_JIT)
def _view_trig(view_az, view_el, P):
    """``(vcs [4, V] cos/sin of the views' azimuth and elevation, prior [V] their camera prior, raw)``."""
    nview = view_az.shape[0]
    vcs = np.empty((4, nview), np.float32)
    prior = np.empty(nview, np.float32)
    for v in range(nview):
        vcs[0, v] = math.cos(view_az[v])
        vcs[1, v] = math.sin(view_az[v])
        vcs[2, v] = math.cos(view_el[v])
        vcs[3, v] = math.sin(view_el[v])
        prior[v] = P[1] * max(_ZERO, P[0] - vcs[3, v]) + P[3] * max(_ZERO, vcs[3, v] - P[2])
    return vcs, prior


@njit(**_JIT)
def _prefetch_block(V, T, blk):
    """Ask for block ``blk`` of the bone vectors ``V`` (and of the codes ``T`` when it has
    blocks) in L2, a block ahead of its use (:func:`_kernel_ops.prefetch_l2`)."""
    _prefetch_range(V, blk, 16)
    if T.shape[0] > 0:
        _prefetch_range(T, blk, 64)


@njit(inline="always", **_JIT)
def _prefetch_range(A, blk, per_line, l1=False):
    """Every 64-byte line of ``A[blk]`` (C-contiguous [.., n1, n2, n3]; ``per_line`` items per
    line), whatever its alignment, walked with counters: an index division per line cost more
    than the prefetch saved. ``l1``: into L1 (:func:`_kernel_ops.prefetch_l1`), else L2."""
    n1, n2, n3 = A.shape[1], A.shape[2], A.shape[3]
    i = 0
    j = 0
    k = 0
    while i < n1:
        if l1:
            prefetch_l1(A, (blk, i, j, k))
        else:
            prefetch_l2(A, (blk, i, j, k))
        k += per_line
        while k >= n3:
            k -= n3
            j += 1
            if j == n2:
                j = 0
                i += 1
    if l1:
        prefetch_l1(A, (blk, n1 - 1, n2 - 1, n3 - 1))
    else:
        prefetch_l2(A, (blk, n1 - 1, n2 - 1, n3 - 1))


_COARSE_CHUNK = 16  # blocks per task with a stage B: the survivors of a task are packed into fewer blocks


@njit(parallel=True, **_JIT)
def _refine_kernel(V, S, W, P, lr_known, init, nstart, steps, view_az, view_el, view_pen, AZ, EL, ERR, SW,
                   T, vtab, vsign, voff, S8, thr, steps_b, late, F):
    """Camera search for every block of snapshots: the coarse passes and the fine pass (one
    kernel, one compilation: a second kernel calling the same generated loops measured 17 s more
    of compilation on a fresh installation).

    Parameters
    ----------
    V : float32 [n_blocks, N_BONES, 3, LANES]
    S : float32 [N_BONES] sketched bone angles; W : float32 [N_BONES] weights
    P : float32 [4] elevation prior: (sin low, weight low, sin high, weight high), raw units (:func:`_prior_raw`)
    lr_known : bool
    init : bool
        True: evaluate the views ``view_az, view_el`` [V] and refine from the ``nstart`` best
        of them (``view_pen`` raw penalty added to the error when choosing), keeping the best
        result (stage A); False: refine from the cameras in ``AZ``, ``EL``.
    steps : float32 [R]
        Refinement step of each round (radians).
    AZ, EL, ERR : float32 [n_blocks, LANES], SW : int32 [n_blocks, LANES]
        Camera (in/out), raw weighted angle error and swap code (out).
    T, vtab, vsign, voff, S8
        When ``T`` has blocks, the start views are read from angle codes instead of projected:
        ``T`` int8 [n_blocks, n_tables, N_BONES, LANES] (:func:`angle_codes`), view ``v``
        reads table ``vtab[v]`` mapped by ``vsign[v], voff[v]`` (:func:`view_tables`), ``S8``
        float32 [N_BONES] the codes of the sketched angles. A view's error is then its coded
        error (the rounds keep a neighbour only where its exact error is lower).
    thr, steps_b
        Stage B (``init`` only, when ``steps_b`` [R2] is not empty): the snapshots whose stage-A
        error is below ``thr`` (raw units), packed into dense blocks per task, continue the
        refinement from their stage-A camera over ``steps_b``.
    late : bool
        Stage B with ``nstart == 1``: the survivors also refine from their second best start
        view over ``steps``, and the better of the two starts continues over ``steps_b`` (a
        second start for the best few only, as if stage A had had two; see :class:`SearchPlan`).
    F : float32 [3, N_BONES] or [3, 0]
        With bones (``init`` only): no start views; every lane starts at the better of the two
        cameras of :func:`_unrolled_eval.fit_camera` fitted to the sketched bones' weights and
        weighted 2D vectors ``F`` (:func:`camera_fit.fit_inputs`), refined over ``steps``, then
        stage B as above (without ``late``).
    """
    nblk = V.shape[0]
    L = V.shape[3]
    if L != LANES:
        raise ValueError("blocks must hold LANES snapshots (the scratch offsets are compiled in)")
    nl = np.uint64(L)
    stage_b = init and steps_b.shape[0] > 0
    coded = T.shape[0] > 0
    fit = init and F.shape[1] > 0
    CH = _COARSE_CHUNK if stage_b else _CHUNK
    nchunk = (nblk + CH - 1) // CH
    nview = view_az.shape[0]
    vcs, vprior = _view_trig(view_az, view_el, P)
    for c in prange(nchunk):
        R, I = _scratch(L, max(nview, FIT_ROWS // 2) if fit else nview)  # (two rows per start view)
        b0 = c * CH
        b1 = min(nblk, b0 + CH)
        late_b = stage_b and late and not fit
        # stage B's survivors, packed as each block's stage A ends (its bone vectors still in
        # L1; a separate pass over the task's blocks, reading them again from memory, cost
        # about 5 ms per query on one thread): their bone vectors
        # ``VC`` in dense blocks, their flat index ``src``, and their stage-A state in the same
        # lane order, ``PS`` rows: cos az, sin az, cos el, sin el, az, el, error, and with
        # ``late`` the second best start view's coded error; ``PI`` rows: swap code, and with
        # ``late`` the second best start view and its swap code
        n_b = (b1 - b0) * LANES if stage_b else 0
        src = np.empty(n_b, np.int64)
        VC = np.empty((b1 - b0 if stage_b else 0, N_BONES, 3, LANES), np.float32)
        PS = np.empty((8, n_b), np.float32)
        PI = np.empty((3, n_b), np.int32)
        nc = 0
        for blk in range(b0, b1):
            ub = np.uint64(blk)
            ib = np.int64(blk)
            if blk + 1 < b1:
                _prefetch_block(V, T, blk + 1)
            if not init:
                for l in range(nl):
                    a = AZ[ub, l]
                    e = EL[ub, l]
                    R[O_AZ + l] = a
                    R[O_EL + l] = e
                    R[O_CUR + l] = math.cos(a)
                    R[O_CUR1 + l] = math.sin(a)
                    R[O_CUR2 + l] = math.cos(e)
                    R[O_CUR3 + l] = math.sin(e)
                _eval_current(V, ib, S, W, P, lr_known, R, I)
                _rounds_rows(V, ib, S, W, P, lr_known, R, I, steps)
                for l in range(nl):
                    AZ[ub, l] = R[O_AZ + l]
                    EL[ub, l] = R[O_EL + l]
                    ERR[ub, l] = R[O_ERR + l]
                    SW[ub, l] = I[OI_SW + l]
                continue
            if fit:
                _prefetch_range(V, ib, 16, True)
                _fit_camera(V, ib, F, lr_known, R)
                _eval_current(V, ib, S, W, P, lr_known, R, I)
                if not lr_known:
                    _second_fit(V, ib, S, W, P, lr_known, R, I)
                _rounds_rows(V, ib, S, W, P, lr_known, R, I, steps)
            else:
                if coded:
                    _coded_views(T, ib, vtab, vsign, voff, vprior, S8, W, lr_known, R, I)
                else:
                    for v in range(nview):
                        for l in range(nl):
                            R[O_CUR + l] = vcs[0, v]
                            R[O_CUR1 + l] = vcs[1, v]
                            R[O_CUR2 + l] = vcs[2, v]
                            R[O_CUR3 + l] = vcs[3, v]
                        _eval_current(V, ib, S, W, P, lr_known, R, I)
                        ve = O_VIEWS + np.uint64(v) * _LU
                        vw = OI_VIEWS + np.uint64(v) * _LU
                        for l in range(nl):
                            R[ve + l] = R[O_ERR + l]
                            I[vw + l] = I[OI_SW + l]
                _from_views(V, ib, S, W, P, lr_known, R, I, nview, nstart, view_az, view_el, vcs, view_pen, steps)
            # the result: the current camera's rows after a fitted start, the best over the start
            # views' otherwise
            o_err = O_ERR if fit else O_BERR
            o_az = O_AZ if fit else O_BAZ
            o_el = O_EL if fit else O_BEL
            o_sw = OI_SW if fit else OI_BSW
            for l in range(nl):
                ERR[ub, l] = R[o_err + l]
                AZ[ub, l] = R[o_az + l]
                EL[ub, l] = R[o_el + l]
                SW[ub, l] = I[o_sw + l]
            if stage_b:
                # (lane arithmetic with the compile-time LANES: divisions by the run-time L
                # cost more than the copy)
                for l in range(LANES):
                    if ERR[blk, l] < thr:
                        _pack_lane(V, blk, l, VC, nc, R, I, late_b, PS, PI, fit)
                        src[nc] = blk * LANES + l
                        nc += 1
        if stage_b and nc > 0:
            _stage_b(VC, PS, PI, src, nc, S, W, P, lr_known, R, I, steps, steps_b, late_b, vcs, view_az, view_el,
                     AZ, EL, ERR, SW)


@njit(**_JIT)
def _stage_b(VC, PS, PI, src, nc, S, W, P, lr_known, R, I, steps, steps_b, late_b, vcs, view_az, view_el,
             AZ, EL, ERR, SW):
    """Stage B of a task: its ``nc`` packed survivors (bone vectors ``VC``, flat indices ``src``,
    stage-A state ``PS`` / ``PI``: see :func:`_refine_kernel`) continue from their stage-A camera
    over ``steps_b`` (with ``late_b``, after their second best start view was refined over
    ``steps``, the better start continuing); results scattered back to ``AZ, EL, ERR, SW``."""
    ncb = (nc + LANES - 1) // LANES
    for j in range(nc, ncb * LANES):  # padding lanes repeat the last survivor
        jb = j // LANES
        jl = j % LANES
        for b in range(N_BONES):
            for k in range(3):
                VC[jb, b, k, jl] = VC[(nc - 1) // LANES, b, k, (nc - 1) % LANES]
        for k in range(8):
            PS[k, j] = PS[k, nc - 1]
        for k in range(3):
            PI[k, j] = PI[k, nc - 1]
    for jb in range(ncb):
        m = min(LANES, nc - jb * LANES)
        o = jb * LANES
        if late_b:
            # the second best start view of these lanes, refined over ``steps`` like the best
            for j0 in range(LANES):
                jl = np.uint64(j0)
                _start_at_view(R, I, jl, np.uint64(PI[1, o + j0]), vcs, view_az, view_el, PS[7, o + j0],
                               PI[2, o + j0])
            _rounds_rows(VC, np.int64(jb), S, W, P, lr_known, R, I, steps)
        for j0 in range(LANES):
            jl = np.uint64(j0)  # unsigned: uint64 + int64 would be a float index
            # stage A's camera continues unless the second start beat it (ties to the first)
            a = not (late_b and R[O_ERR + jl] < PS[6, o + j0])
            R[O_CUR + jl] = PS[0, o + j0] if a else R[O_CUR + jl]
            R[O_CUR1 + jl] = PS[1, o + j0] if a else R[O_CUR1 + jl]
            R[O_CUR2 + jl] = PS[2, o + j0] if a else R[O_CUR2 + jl]
            R[O_CUR3 + jl] = PS[3, o + j0] if a else R[O_CUR3 + jl]
            R[O_AZ + jl] = PS[4, o + j0] if a else R[O_AZ + jl]
            R[O_EL + jl] = PS[5, o + j0] if a else R[O_EL + jl]
            R[O_ERR + jl] = PS[6, o + j0] if a else R[O_ERR + jl]
            I[OI_SW + jl] = PI[0, o + j0] if a else I[OI_SW + jl]
        _rounds_rows(VC, np.int64(jb), S, W, P, lr_known, R, I, steps_b)
        for j0 in range(m):
            jl = np.uint64(j0)
            jj = src[o + j0]
            sb = jj // LANES
            sl = jj % LANES
            ERR[sb, sl] = R[O_ERR + jl]
            AZ[sb, sl] = R[O_AZ + jl]
            EL[sb, sl] = R[O_EL + jl]
            SW[sb, sl] = I[OI_SW + jl]


@njit(**_JIT)
def _second_fit(V, blk, S, W, P, lr_known, R, I):
    """The second fitted camera (the arms swapped: rows ``_R_BCS``, ``_R_BAZ``, ``_R_BEL``)
    evaluated, and taken where its error is lower than the current camera's (ties to the current)."""
    nl = np.uint64(V.shape[3])
    for l in range(nl):  # the first camera's state to the B rows, the second to the current rows
        a = R[O_CUR + l]
        R[O_CUR + l] = R[O_BCS + l]
        R[O_BCS + l] = a
        a = R[O_CUR1 + l]
        R[O_CUR1 + l] = R[O_BCS + _LU + l]
        R[O_BCS + _LU + l] = a
        a = R[O_CUR2 + l]
        R[O_CUR2 + l] = R[O_BCS + _LU2 + l]
        R[O_BCS + _LU2 + l] = a
        a = R[O_CUR3 + l]
        R[O_CUR3 + l] = R[O_BCS + _LU3 + l]
        R[O_BCS + _LU3 + l] = a
        a = R[O_AZ + l]
        R[O_AZ + l] = R[O_BAZ + l]
        R[O_BAZ + l] = a
        a = R[O_EL + l]
        R[O_EL + l] = R[O_BEL + l]
        R[O_BEL + l] = a
        R[O_BERR + l] = R[O_ERR + l]
        I[OI_BSW + l] = I[OI_SW + l]
    _eval_current(V, blk, S, W, P, lr_known, R, I)
    for l in range(nl):
        k = R[O_BERR + l] <= R[O_ERR + l]
        R[O_CUR + l] = R[O_BCS + l] if k else R[O_CUR + l]
        R[O_CUR1 + l] = R[O_BCS + _LU + l] if k else R[O_CUR1 + l]
        R[O_CUR2 + l] = R[O_BCS + _LU2 + l] if k else R[O_CUR2 + l]
        R[O_CUR3 + l] = R[O_BCS + _LU3 + l] if k else R[O_CUR3 + l]
        R[O_AZ + l] = R[O_BAZ + l] if k else R[O_AZ + l]
        R[O_EL + l] = R[O_BEL + l] if k else R[O_EL + l]
        R[O_ERR + l] = R[O_BERR + l] if k else R[O_ERR + l]
        I[OI_SW + l] = I[OI_BSW + l] if k else I[OI_SW + l]


@njit(inline="always", **_JIT)
def _pack_lane(V, blk, l, VC, j, R, I, late, PS, PI, cur=False):
    """Lane ``l`` of block ``blk`` after stage A copied to lane ``j`` of the packed survivors
    (its bone vectors to ``VC``, its state from the scratch rows to ``PS`` / ``PI``: see
    :func:`_refine_kernel`): the best over the start views (rows ``_R_BCS``, ``_R_BAZ``...), or
    with ``cur`` the current camera (rows ``_R_CUR``, ``_R_AZ``...)."""
    jb = j // LANES
    jl = j % LANES
    for b in range(N_BONES):
        for k in range(3):
            VC[jb, b, k, jl] = V[blk, b, k, l]
    ul = np.uint64(l)
    o_cs = O_CUR if cur else O_BCS
    PS[0, j] = R[o_cs + ul]
    PS[1, j] = R[o_cs + _LU + ul]
    PS[2, j] = R[o_cs + _LU2 + ul]
    PS[3, j] = R[o_cs + _LU3 + ul]
    PS[4, j] = R[(O_AZ if cur else O_BAZ) + ul]
    PS[5, j] = R[(O_EL if cur else O_BEL) + ul]
    PS[6, j] = R[(O_ERR if cur else O_BERR) + ul]
    PI[0, j] = I[(OI_SW if cur else OI_BSW) + ul]
    if late:
        bi = np.uint64(I[OI_BVIEW2 + ul])
        PI[1, j] = I[OI_BVIEW2 + ul]
        PI[2, j] = I[OI_VIEWS + bi * _LU + ul]
        PS[7, j] = R[O_VIEWS + bi * _LU + ul]


def _prior_raw(q: Query) -> np.ndarray:
    """The elevation prior in the kernels' raw error units: (sin lo, w lo, sin hi, w hi)."""
    lo, hi, lam = ELEVATION_PRIOR
    slo, shi = math.sin(math.radians(lo)), math.sin(math.radians(hi))
    raw = lam * math.pi * q.weight_sum
    return np.array([slo, raw / (1 + slo), shi, raw / (1 - shi)], np.float32)


def elevation_prior(el) -> np.ndarray:
    """Normalised-error penalty of camera elevations ``el`` (radians): 0 inside
    ``ELEVATION_PRIOR``'s range, rising linearly in sin(el) to its weight at the poles."""
    lo, hi, lam = ELEVATION_PRIOR
    slo, shi = math.sin(math.radians(lo)), math.sin(math.radians(hi))
    se = np.sin(el)
    return lam * (np.maximum(0.0, slo - se) / (1 + slo) + np.maximum(0.0, se - shi) / (1 - shi))


def _run_kernel(vectors, q: Query, steps, az=None, el=None, views=None, nstart: int = 1):
    """Run the camera search on blocked vectors; returns flat (err_raw, az, el, swap) [n_blocks*LANES].

    ``views``: (az, el, penalty) arrays of the start views (default the six principal views).
    """
    nblk = vectors.shape[0]
    shape = (nblk, LANES)
    init = az is None
    AZ = np.zeros(shape, np.float32)
    EL = np.zeros(shape, np.float32)
    if not init:
        AZ.reshape(-1)[: len(az)] = az
        EL.reshape(-1)[: len(el)] = el
    ERR = np.empty(shape, np.float32)
    SW = np.empty(shape, np.int32)
    vaz, vel, vpen = (cam.VIEW_AZ, cam.VIEW_EL, cam.VIEW_PENALTY) if views is None else views
    pen = (np.asarray(vpen) * math.pi * q.weight_sum).astype(np.float32)
    nstart = max(1, min(int(nstart), len(vaz)))
    _refine_kernel(vectors, q.angles, q.weights, _prior_raw(q), q.lr_known, init, nstart, np.asarray(steps, np.float32),
                   np.asarray(vaz, np.float32), np.asarray(vel, np.float32), pen, AZ, EL, ERR, SW, *_NO_CODES)
    return ERR.reshape(-1), AZ.reshape(-1), EL.reshape(-1), SW.reshape(-1)


def _run_coarse(vectors, codes, q: Query, steps, views: str, nstart: int = 1, thr: float = np.inf, steps_b=(),
                late: bool = False):
    """The coarse pass with precomputed start-view codes; returns flat err_raw [n_blocks*LANES].

    Stage A (every snapshot): the ``nstart`` best start views of ``views`` from the codes, each
    refined over ``steps``, the best kept. Stage B (the snapshots whose stage-A raw error is
    below ``thr``): the rounds ``steps_b`` continue from there; with ``late`` (``nstart`` 1)
    their second best start view is refined over ``steps`` first, and the better of the two
    continues.
    """
    return _run_coarse_full(vectors, codes, q, steps, views, nstart, thr, steps_b, late)[0]


def _run_coarse_full(vectors, codes, q: Query, steps, views: str, nstart: int = 1, thr: float = np.inf, steps_b=(),
                     late: bool = False):
    """:func:`_run_coarse` returning flat ``(err_raw, az, el, swap)`` [n_blocks*LANES]."""
    vaz, vel, vpen = cam.view_set(views)
    _, _, vtab, vsign, voff = _view_tables_cached(views)  # 6 ms of numpy per call: once per view set
    shape = (vectors.shape[0], LANES)
    ERR = np.empty(shape, np.float32)
    AZ = np.empty(shape, np.float32)
    EL = np.empty(shape, np.float32)
    SW = np.empty(shape, np.int32)
    s8 = np.array([_code(a) for a in q.angles], np.float32)
    pen = (np.asarray(vpen) * math.pi * q.weight_sum).astype(np.float32)
    nstart = max(1, min(int(nstart), len(vaz)))
    _refine_kernel(vectors, q.angles, q.weights, _prior_raw(q), q.lr_known, True, nstart, np.asarray(steps, np.float32),
                   np.asarray(vaz, np.float32), np.asarray(vel, np.float32), pen, AZ, EL, ERR, SW,
                   codes, vtab, vsign, voff, s8, _f32(thr), np.asarray(steps_b, np.float32), bool(late and nstart == 1),
                   _NO_FIT)
    return ERR.reshape(-1), AZ.reshape(-1), EL.reshape(-1), SW.reshape(-1)


def _run_fit(vectors, q: Query, steps, thr: float = np.inf, steps_b=()):
    """The coarse pass from fitted start cameras (:func:`_refine_kernel` with ``F``: refined over ``steps``,
    then those below ``thr`` over ``steps_b``); flat ``(err_raw, az, el, swap)`` [n_blocks*LANES]."""
    shape = (vectors.shape[0], LANES)
    AZ = np.empty(shape, np.float32)
    EL = np.empty(shape, np.float32)
    ERR = np.empty(shape, np.float32)
    SW = np.empty(shape, np.int32)
    none = np.zeros(0, np.float32)
    _refine_kernel(vectors, q.angles, q.weights, _prior_raw(q), q.lr_known, True, 1, np.asarray(steps, np.float32),
                   none, none, none, AZ, EL, ERR, SW, *_NO_CODES[:5], _f32(thr), np.asarray(steps_b, np.float32), False,
                   _cfit.fit_inputs(q.weights, q.vecs))
    return ERR.reshape(-1), AZ.reshape(-1), EL.reshape(-1), SW.reshape(-1)


# the code, stage-B and fit arguments of _refine_kernel when the start views are projected
_NO_FIT = np.zeros((3, 0), np.float32)
_NO_CODES = (np.zeros((0, 1, N_BONES, LANES), np.int8), np.zeros(0, np.int64), np.zeros(0, np.int32),
             np.zeros(0, np.int32), np.zeros(N_BONES, np.float32), _f32(np.inf), np.zeros(0, np.float32), False,
             _NO_FIT)


# ---------------------------------------------------------------------------------------------
# numpy reference


def errors_reference(vectors: np.ndarray, q: Query, az, el):
    """Raw weighted angle error of snapshots seen from cameras (float64 numpy reference).

    Parameters
    ----------
    vectors : array [n, N_BONES, 3]
    q : Query
    az, el : arrays [n] (radians)

    Returns
    -------
    err : float array [n]
        ``sum_i w_i alpha_i`` for the best left/right assignment (divide by ``pi * sum w`` to get
        the normalised error of Eq. 1).
    swap : int array [n]
        0 none, 1 arms, 2 legs, 3 both.
    """
    v = np.asarray(vectors, np.float64)
    ca, sa = np.cos(az)[:, None], np.sin(az)[:, None]
    ce, se = np.cos(el)[:, None], np.sin(el)[:, None]
    px = v[..., 0] * ca - v[..., 2] * sa
    py = (v[..., 0] * sa + v[..., 2] * ca) * se - v[..., 1] * ce
    S = q.dirs.astype(np.float64)
    W = q.weights.astype(np.float64)

    def ang(ix, sidx):
        x, y = px[:, ix], py[:, ix]
        sx, sy = S[sidx, 0], S[sidx, 1]
        return np.arctan2(np.abs(x * sy - y * sx), x * sx + y * sy)

    c = np.arange(N_CENTRE)
    err = (ang(c, c) * W[c]).sum(1)
    swap = np.zeros(len(v), np.int64)
    for g in range(2):
        left = N_CENTRE + g * 2 * N_LIMB + np.arange(N_LIMB)
        right = left + N_LIMB
        straight = (ang(left, left) * W[left]).sum(1) + (ang(right, right) * W[right]).sum(1)
        crossed = (ang(left, right) * W[right]).sum(1) + (ang(right, left) * W[left]).sum(1)
        if q.lr_known:
            err = err + straight
        else:
            err = err + np.minimum(straight, crossed)
            swap += np.where(crossed < straight, 1 << g, 0)
    return err, swap


def score_reference(vectors: np.ndarray, q: Query, steps=cam.REFINE_STEPS, az0=None, el0=None,
                    views=None, nstart: int = 1):
    """Numpy reference of the camera search; returns ``(score, az, el, swap)`` arrays [n]."""
    q = _as_query(q)
    v = np.asarray(vectors, np.float64)
    norm = math.pi * q.weight_sum

    def err_fn(a, e):
        raw, swap = errors_reference(v, q, a, e)
        return raw / norm + elevation_prior(e), swap

    err, az, el, sw = cam.refine_reference(err_fn, len(v), steps, az0, el0, views, nstart)
    return 1.0 - err, az, el, sw


# ---------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True, eq=False)
class Matches:
    """Ranked results (best first), one per clip neighbourhood.

    Attributes (arrays [K])
    -----------------------
    snapshot : int  index into the SnapshotIndex (-1 when the frame came from frame refinement only)
    clip_id, frame : int
    time : float  seconds into the clip
    score : float  S_p in [0, 1]
    azimuth_deg, elevation_deg : float  the estimated camera
    swap : int  index into ``SWAP_NAMES``
    """

    snapshot: np.ndarray
    clip_id: np.ndarray
    frame: np.ndarray
    time: np.ndarray
    score: np.ndarray
    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    swap: np.ndarray

    def __len__(self) -> int:
        return len(self.score)

    def swap_name(self, i: int) -> str:
        return SWAP_NAMES[int(self.swap[i])]

    def records(self) -> list[dict]:
        """Plain dicts with the fields of a ``sketchanim.matches/1`` result (no ``source``)."""
        return [{"clip_id": int(self.clip_id[i]), "frame": int(self.frame[i]),
                 "time": float(self.time[i]), "score": float(self.score[i]),
                 "camera": {"azimuth_deg": float(self.azimuth_deg[i]),
                            "elevation_deg": float(self.elevation_deg[i])},
                 "swap": self.swap_name(i)} for i in range(len(self))]


def _camera_deg(az, el):
    a, e = cam.canonical_camera(np.asarray(az, np.float64), np.asarray(el, np.float64))
    return np.degrees(a), np.degrees(e)


def suppress(clip_ids, times, order, k: int, suppress_s: float) -> np.ndarray:
    """Greedy non-maximum suppression: walk ``order`` (best first) and keep a hit unless a kept
    hit of the same clip lies within ``suppress_s`` seconds; stop after ``k``. Returns positions
    into the arrays."""
    kept: list[int] = []
    seen: dict[int, list[float]] = {}
    for i in order:
        c = int(clip_ids[i])
        t = float(times[i])
        prev = seen.setdefault(c, [])
        if any(abs(t - u) < suppress_s for u in prev):
            continue
        prev.append(t)
        kept.append(int(i))
        if len(kept) >= k:
            break
    return np.array(kept, np.int64)


# ---------------------------------------------------------------------------------------------
# Search


@dataclass(frozen=True)
class Candidates:
    """Scored snapshots of a search pass (arrays [m], best first)."""

    snapshot: np.ndarray
    score: np.ndarray
    az: np.ndarray
    el: np.ndarray
    swap: np.ndarray


@dataclass(frozen=True)
class SearchPlan:
    """How the camera search is staged (chosen with bench/robustness.py and bench/latency.py).

    Every snapshot gets the coarse search: its ``coarse_starts`` best ``coarse_views``, each
    refined over the halving rounds ``coarse_steps_deg``, the best kept; the best
    ``max(keep_fraction * n, min_keep)`` are searched again in full: the ``fine_views``,
    refinement from the ``fine_starts`` best of them over the steps ``fine_steps_deg``, the
    best result kept. ``exhaustive`` runs that full search on every snapshot.

    The figures behind each choice (the fraction of queries whose exhaustive top 10 survive each
    coarse pass, and its cost) are in bench/README.md, "The staged search plan";
    ``bench/coarse_fidelity.py`` prints them for the passes in this code.

    ``fit_start``: when the query has at least ``fit_min_bones`` weighted bones and its bone
    vectors (:attr:`Query.vecs`), the coarse pass is instead: every snapshot scored at the better
    of its two fitted start cameras (:mod:`camera_fit`), and the ``fit_prune_fraction`` best
    refined over ``fit_steps_deg`` (``fit_partial_steps_deg`` when bones are missing; no start
    views; small databases refine every snapshot).
    A partial sketch's fit is looser: its survivors refine over ``fit_partial_steps_deg`` (15
    and 7.5 deg) instead. Under ``fit_min_bones`` (6) the coded plan runs: three bones
    determine an affine fit, but barely.

    ``coded_views``: read the start views from the index's precomputed angle codes when it has
    them for ``coarse_views`` (:attr:`SnapshotIndex.codes`), else project them.

    The coarse pass runs in two stages: stage A, every snapshot, refines the ``coarse_starts``
    best coarse views over ``coarse_steps_deg`` and keeps the best; stage B continues the
    refinement over ``coarse_refine_deg`` (and with ``late_start`` and one coarse start, also
    refines from the second best view over both step lists, the better kept) for the
    ``prune_fraction`` best of them only (with
    codes: their stage-A error below the quantile measured on a sample of about
    ``_SAMPLE_BLOCKS`` blocks; databases under ``_PRUNE_MIN_BLOCKS`` blocks, or without codes,
    continue every snapshot).
    """

    coarse_views: str = "cube"
    coarse_steps_deg: tuple = (30.0, 15.0)
    fine_views: str = "dense"
    fine_starts: int = 2
    fine_steps_deg: tuple = (15.0, 7.5, 3.75, 1.875, 0.9375)
    keep_fraction: float = 0.02
    min_keep: int = 256
    exhaustive: bool = False
    coded_views: bool = True
    coarse_starts: int = 1
    prune_fraction: float = 0.3
    coarse_refine_deg: tuple = (7.5,)
    late_start: bool = True
    fit_start: bool = True
    fit_steps_deg: tuple = (7.5,)
    fit_partial_steps_deg: tuple = (15.0, 7.5)
    fit_prune_fraction: float = 0.2
    fit_min_bones: int = 6

    def fit_steps(self, q: Query) -> np.ndarray:
        """The refinement rounds after a fitted start: ``fit_steps_deg`` for a sketch with every
        bone, ``fit_partial_steps_deg`` for one with some missing (its fit is looser)."""
        full = int(np.count_nonzero(q.weights > 0)) == N_BONES
        return np.radians(np.asarray(self.fit_steps_deg if full else self.fit_partial_steps_deg, np.float64))

    def fits(self, q: Query) -> bool:
        """Whether the coarse pass of ``q`` starts from fitted cameras (:mod:`camera_fit`)."""
        return self.fit_start and q.vecs is not None and int(np.count_nonzero(q.weights > 0)) >= self.fit_min_bones

    @property
    def coarse_steps(self) -> np.ndarray:
        return np.radians(np.asarray(self.coarse_steps_deg, np.float64))

    @property
    def coarse_refine(self) -> np.ndarray:
        return np.radians(np.asarray(self.coarse_refine_deg, np.float64))

    @property
    def fine_steps(self) -> np.ndarray:
        return np.radians(np.asarray(self.fine_steps_deg, np.float64))

    def n_keep(self, n: int) -> int:
        return min(n, max(int(math.ceil(self.keep_fraction * n)), self.min_keep))


DEFAULT_PLAN = SearchPlan()


def _plan(plan, kw) -> SearchPlan:
    plan = DEFAULT_PLAN if plan is None else plan
    return replace(plan, **kw) if kw else plan


_SAMPLE_BLOCKS = 96  # blocks of stage A run first to set the stage-B threshold
_PRUNE_MIN_BLOCKS = 128


def _sample_threshold(n_blocks: int, fraction: float, stage_a) -> float:
    """The stage-A raw error below which about the ``fraction`` best continue into stage B: its
    quantile over a sample of about ``_SAMPLE_BLOCKS`` whole blocks (the last, padded one left
    out); ``stage_a(pick)`` returns the flat stage-A errors of the blocks ``pick``."""
    pick = np.arange(0, n_blocks - 1, max(1, (n_blocks - 1) // _SAMPLE_BLOCKS))
    e = stage_a(pick)
    k = int(fraction * len(e))
    return float(np.partition(e, k)[k])


def _coarse_pass(index: SnapshotIndex, q: Query, p: SearchPlan) -> np.ndarray:
    """Both stages of the coded coarse pass (:class:`SearchPlan`); flat raw errors [n_blocks*LANES]."""
    thr = np.inf
    nb = index.n_blocks
    if len(p.coarse_refine_deg) and p.prune_fraction < 1.0 and nb >= _PRUNE_MIN_BLOCKS:
        thr = _sample_threshold(nb, p.prune_fraction, lambda pick: _run_coarse(
            index.vectors[pick], index.codes[pick], q, p.coarse_steps, p.coarse_views, p.coarse_starts))
    return _run_coarse(index.vectors, index.codes, q, p.coarse_steps, p.coarse_views, p.coarse_starts, thr=thr,
                       steps_b=p.coarse_refine, late=p.late_start)


def _fit_pass(index: SnapshotIndex, q: Query, p: SearchPlan) -> np.ndarray:
    """The coarse pass from fitted cameras (:attr:`SearchPlan.fit_start`); flat raw errors
    [n_blocks*LANES]. Every snapshot is scored at its fitted camera; the ``fit_prune_fraction``
    best (their error below a sampled threshold, as in :func:`_coarse_pass`) continue over
    ``fit_steps_deg``; small databases refine every snapshot."""
    nb = index.n_blocks
    if p.fit_prune_fraction >= 1.0 or nb < _PRUNE_MIN_BLOCKS:
        return _run_fit(index.vectors, q, p.fit_steps(q))[0]
    thr = _sample_threshold(nb, p.fit_prune_fraction, lambda pick: _run_fit(index.vectors[pick], q, ())[0])
    return _run_fit(index.vectors, q, (), thr=thr, steps_b=p.fit_steps(q))[0]


def _smallest(err: np.ndarray, m: int) -> np.ndarray:
    """Indices of the ``m`` smallest of ``err`` [n] (any order; ``np.argpartition``'s set).

    A full argpartition of 200 000 errors costs 2 ms, as much as the fine pass; a quantile of
    every 16th error bounds the candidates first (every excluded error is above every one
    kept, so the set is exact), and the full partition is the fallback when the bound is short.
    """
    n = len(err)
    if m >= n:
        return np.arange(n)
    if n >= 32768 and 8 * m <= n:
        sample = err[::16]
        k = min(len(sample) - 1, int(1.25 * m / 16) + 8)
        thr = np.partition(sample, k)[k]
        cand = np.flatnonzero(err <= thr)
        if len(cand) >= m:
            return cand[np.argpartition(err[cand], m - 1)[:m]]
    return np.argpartition(err, m - 1)[:m]


def score_all(index: SnapshotIndex, query, plan: SearchPlan | None = None, **plan_kw) -> Candidates:
    """The staged camera search over the whole index (numba kernels).

    Returns the fully searched candidates sorted by score (best first); ``plan_kw`` override
    fields of ``plan`` (default :data:`DEFAULT_PLAN`).
    """
    q = _as_query(query)
    p = _plan(plan, plan_kw)
    if index.n == 0:
        raise MatchError("the snapshot database is empty")
    norm = math.pi * q.weight_sum
    fine = cam.view_set(p.fine_views)
    if p.exhaustive:
        ids = np.arange(index.n)
        vec = index.vectors
    else:
        if p.fits(q):
            err = _fit_pass(index, q, p)
        elif p.coded_views and index.codes is not None and index.code_views == p.coarse_views:
            err = _coarse_pass(index, q, p)
        else:
            # no codes: no pruning either, every snapshot gets the late second start
            steps = np.concatenate([p.coarse_steps, p.coarse_refine])
            nstart = p.coarse_starts + (1 if p.late_start and p.coarse_starts == 1 else 0)
            err, *_ = _run_kernel(index.vectors, q, steps, views=cam.view_set(p.coarse_views), nstart=nstart)
        m = p.n_keep(index.n)
        err = err[: index.n]
        ids = np.sort(_smallest(err, m)).astype(np.int64)  # sorted: neighbours share cache lines
        vec = gather_blocks(index.vectors, ids)
    err, az, el, sw = _run_kernel(vec, q, p.fine_steps, views=fine, nstart=p.fine_starts)
    m = len(ids)
    err, az, el, sw = err[:m], az[:m], el[:m], sw[:m]
    order = np.lexsort((ids, err))
    return Candidates(ids[order], 1.0 - err[order].astype(np.float64) / norm,
                      az[order].astype(np.float64), el[order].astype(np.float64), sw[order].astype(np.int64))


def _survivors_reference(s: np.ndarray, fraction: float, index: SnapshotIndex) -> np.ndarray:
    """The snapshots of coarse scores ``s`` [n] that continue into stage B: the ``fraction`` best
    (the kernels take them by a sampled threshold, :func:`_sample_threshold`), all of them in
    databases under ``_PRUNE_MIN_BLOCKS`` blocks."""
    if fraction < 1.0 and index.n_blocks >= _PRUNE_MIN_BLOCKS:
        k = int(fraction * index.n)
        return np.argpartition(-s, k)[:k]
    return np.arange(index.n)


def score_all_reference(index: SnapshotIndex, query, plan: SearchPlan | None = None, **plan_kw) -> Candidates:
    """:func:`score_all` in pure numpy (the reference the kernels are tested against)."""
    q = _as_query(query)
    p = _plan(plan, plan_kw)
    v = index.flat_vectors()
    if p.exhaustive:
        ids = np.arange(index.n)
    else:
        if p.fits(q):
            a1, e1, a2, e2 = _cfit.fit_cameras_reference(v, q.weights, q.vecs, q.lr_known)
            s1, *_ = score_reference(v, q, (), a1, e1)
            s2, *_ = score_reference(v, q, (), a2, e2)
            second = s2 > s1  # ties: the arms as drawn
            s, a0, e0 = np.maximum(s1, s2), np.where(second, a2, a1), np.where(second, e2, e1)
            go = _survivors_reference(s, p.fit_prune_fraction, index)
            s[go] = np.maximum(s[go], score_reference(v[go], q, p.fit_steps(q), a0[go], e0[go])[0])
        else:
            s, a, e, w = score_reference(v, q, p.coarse_steps, views=cam.view_set(p.coarse_views),
                                         nstart=p.coarse_starts)
            if len(p.coarse_refine_deg):
                go = _survivors_reference(s, p.prune_fraction, index)
                a0, e0 = a[go], e[go]
                if p.late_start and p.coarse_starts == 1:
                    # the survivors as if stage A had refined their two best start views
                    _, a0, e0, _ = score_reference(v[go], q, p.coarse_steps, views=cam.view_set(p.coarse_views),
                                                   nstart=2)
                s2, *_ = score_reference(v[go], q, p.coarse_refine, a0, e0)
                s[go] = np.maximum(s[go], s2)
        m = p.n_keep(index.n)
        ids = np.argpartition(-s, m - 1)[:m] if m < index.n else np.arange(index.n)
    s, az, el, sw = score_reference(v[ids], q, p.fine_steps, views=cam.view_set(p.fine_views), nstart=p.fine_starts)
    order = np.lexsort((ids, -s))
    return Candidates(ids[order], s[order], az[order], el[order], sw[order])


FrameSource = Callable[[int], np.ndarray]


FIT_POOL = 40  # hits refined and reranked by the joint fit (bench/robustness.py: 20 -> 40 gave +0.01-0.02)


def search(index: SnapshotIndex, query, top_k: int = 10, *, frames: FrameSource | None = None,
           fps=None, window_s: float = 0.5, refine_top: int | None = None, suppress_s: float = 1.0,
           fit_beta: float | None = None, fit_pool: int = FIT_POOL, reference: bool = False,
           plan: SearchPlan | None = None, **plan_kw) -> Matches:
    """Find the clips that contain a 2D pose.

    Parameters
    ----------
    index : SnapshotIndex
    query : Pose2D or Query
    top_k : int
        Number of results (clip neighbourhoods).
    frames : callable clip_id -> array [F, 18, 3], optional
        Full-rate body-frame positions of a clip (normalised like the snapshots). When given,
        the best ``refine_top`` hits are rescored on every frame within ``window_s`` of the
        matched snapshot and report their best frame.
    fps : callable clip_id -> float, or float, optional
        Frame rate for the frame refinement (default: inferred from the index's frames/times).
    suppress_s : float
        One result per clip neighbourhood: hits within this many seconds of a better hit of the
        same clip are dropped.
    fit_beta : float, optional
        Joint-fit reranking (:mod:`sketchanim.core.joint_fit`; default
        ``joint_fit.DEFAULT_BETA``, 0 turns it off): when ``frames`` are given and ``query`` is
        a :class:`Pose2D` with three or more drawn joints, the refined hits are reordered by
        ``S_p - fit_beta * joint residual`` and that (clipped to [0, 1]) is their score. At 5 %
        joint jitter the angle scores of many different poses tie within 0.003; the drawn joint
        positions tell them apart (pose hit@1 0.63-0.70 -> 0.81-0.85 in bench/robustness.py).
    fit_pool : int
        With the fit, at least this many hits are refined (``refine_top`` when larger).
    reference : bool
        Use the numpy reference instead of the kernels (slow; for tests).
    plan, **plan_kw
        The :class:`SearchPlan` (default :data:`DEFAULT_PLAN`) and field overrides.
    """
    beta = _fit.DEFAULT_BETA if fit_beta is None else float(fit_beta)
    fit = (beta > 0 and frames is not None and isinstance(query, Pose2D)
           and int(query.present[_fit.FIT_INDEX].sum()) >= 3)
    q = _as_query(query)
    p = _plan(plan, plan_kw)
    cands = (score_all_reference if reference else score_all)(index, q, p)
    ids = cands.snapshot
    n_pick = top_k if frames is None else (refine_top or 2 * top_k)
    if fit:
        n_pick = max(n_pick, int(fit_pool), top_k)
    pick = suppress(index.clip_ids[ids], index.times[ids], np.arange(len(ids)), n_pick, suppress_s)
    snap = ids[pick]
    clip = index.clip_ids[snap].copy()
    frame = index.frames[snap].copy()
    time = index.times[snap].copy()
    score, az, el, sw = cands.score[pick].copy(), cands.az[pick].copy(), cands.el[pick].copy(), cands.swap[pick].copy()
    if frames is not None and len(snap):
        # every candidate's window of full-rate frames, searched in one kernel call
        spans, vecs, clip_pos = [], [], []
        for j in range(len(snap)):
            rate = _clip_fps(index, clip[j], fps)
            pos = np.asarray(frames(int(clip[j])))
            clip_pos.append(pos)
            half = max(1, int(round(window_s * rate)))
            lo, hi = max(0, frame[j] - half), min(len(pos), frame[j] + half + 1)
            if hi > lo:
                spans.append((j, lo, hi, rate))
                vecs.append(pos[lo:hi])
        if spans:
            allv = bone_vectors(np.concatenate(vecs))  # one call: 40 small ones cost 1.3 ms
            fv = cam.view_set(p.fine_views)
            if reference:
                s_all, a_all, e_all, w_all = score_reference(allv, q, p.fine_steps, views=fv, nstart=p.fine_starts)
            else:
                e_raw, a_all, e_all, w_all = _run_kernel(blocked(allv), q, p.fine_steps, views=fv,
                                                         nstart=p.fine_starts)
                s_all = 1.0 - e_raw[: len(allv)].astype(np.float64) / (math.pi * q.weight_sum)
            start = 0
            for j, lo, hi, rate in spans:
                s2 = s_all[start:start + hi - lo]
                b = int(np.argmax(s2))
                if s2[b] > score[j]:
                    k = start + b
                    frame[j], score[j], az[j], el[j], sw[j] = lo + b, s2[b], a_all[k], e_all[k], w_all[k]
                    time[j] = (lo + b) / rate
                start += hi - lo
        if fit:
            body = np.stack([clip_pos[j][frame[j]] for j in range(len(snap))])
            resid = _fit.residuals(query.points, query.present, body, az, el, bool(query.lr_known))
            score = np.clip(_fit.rerank_scores(score, resid, beta), 0.0, 1.0)
        order = np.lexsort((frame, clip, -score))
        keep = suppress(clip, time, order, top_k, suppress_s)
        snap, clip, frame, time = snap[keep], clip[keep], frame[keep], time[keep]
        score, az, el, sw = score[keep], az[keep], el[keep], sw[keep]
    azd, eld = _camera_deg(az, el)
    return Matches(snap, clip, frame, time, score, azd, eld, sw)


def _clip_fps(index: SnapshotIndex, clip: int, fps) -> float:
    if callable(fps):
        return float(fps(int(clip)))
    if fps is not None:
        return float(fps)
    m = (index.clip_ids == clip) & (index.times > 0)
    if not m.any():
        return 120.0
    i = np.nonzero(m)[0][0]
    return float(index.frames[i] / index.times[i])
