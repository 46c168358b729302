"""The compiled kernels of the matcher: every numba function of the package.

* :func:`_refine_kernel`: the camera search of every snapshot (start views or fitted start
  cameras, halving refinement rounds, the staged coarse pass), on bone vectors in
  structure-of-arrays blocks of ``LANES`` snapshots that run the same camera schedule in lock
  step with branch-free selects; neighbour cameras by angle addition (no trig in the loop); a
  polynomial atan2 per projected bone. Its arguments are one :class:`SearchArgs`, built by
  :func:`.staged_search.kernel_args`.
* :func:`_code_kernel`: the start-view angle codes of an index (:mod:`.codes`).
* :func:`gather_blocks`: a subset of a blocked array, re-blocked.

The inner lane loops over the bones are generated (:mod:`._unrolled_eval`, by
:mod:`._kernelgen`); the scalar building blocks and the scratch row layout are in
:mod:`._kernel_ops`. All kernels are in this one file because numba stamps a kernel's on-disk
cache with its own file only: ``KERNEL_SOURCES_SHA256`` records the digest of the other files
they compile in.

What keeps the lane loops vectorised (check with ``inspect_asm``: zmm/ymm "ps" instructions):

* lane loops run over an UNSIGNED runtime count: numba adds a negative-index wraparound check
  to signed indices, and a compile-time trip count gets fully unrolled into scalar code;
* ``error_model="numpy"``: no ZeroDivisionError branch on every division;
* rows are taken as 1D views outside the lane loops; selects instead of branches;
* no select of a select on loaded values (``a if c1 else (b if c2 else d)``): such a loop
  stays scalar; min / max where they say the same (:func:`_from_views`).

The figures behind these choices are in bench/README.md, "The matcher's kernels".
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ..bone_table import BONE_SLOTS
from ._kernel_ops import LANES, _INF, _JIT, _ZERO, _atan2, _code, _f32
from ._kernel_ops import FIT_ROWS, prefetch_l1, prefetch_l2
from ._kernel_ops import (O_AZ, O_BAZ, O_BCS, O_BEL, O_BERR, O_BEST, O_BEST2, O_CUR, O_CUR1, O_CUR2, O_CUR3, O_EL,
                          O_ERR, O_VIEWS, OI_BSW, OI_BVIEW, OI_BVIEW2, OI_SW, OI_VIEWS, _I_VIEWS, _R_VIEWS)
from ._unrolled_eval import coded_view as _coded_view, step_azimuth as _step_azimuth, step_elevation as _step_elevation
from ._unrolled_eval import eval_current as _eval_current
from ._unrolled_eval import fit_camera as _fit_camera

# numba stamps the cache of this module's kernels with this file only, yet they compile in the
# code of _kernel_ops.py, _unrolled_eval.py and bone_table.py: the digest of those files is kept
# here (tests/core/test_kernelgen.py checks it; `python -m sketchanim.core.match._kernelgen`
# prints it), so that changing them changes this file and renews the cache instead of loading
# stale kernels.
KERNEL_SOURCES_SHA256 = "4e9b084fc40805fba49e28a2a88a260d8dfb270bafe6a98b8ddf87f9a15cbeb3"

N_BONES = len(BONE_SLOTS)

_CHUNK = 8  # blocks per parallel task (scratch arrays are allocated once per task)
_COARSE_CHUNK = 16  # blocks per task with a stage B: the survivors of a task are packed into fewer blocks


@njit(parallel=True, **_JIT)
def gather_blocks(A, ids):
    """Lanes ``ids`` (int64 [m], flat snapshot indices) of a blocked array ``A`` [n_blocks, n1,
    n2, LANES] (bone vectors or angle codes) as a blocked array of their own, zero padded:
    ``blocked(A's flat rows ids)`` in one pass, without numpy's fancy-indexed copy and
    re-blocking (bench/README.md has the times). Each lane reads ``n1 * n2`` values 256 bytes
    apart: sorted ``ids`` share cache lines.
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
                # min / max, not nested selects: those leave this loop scalar; b1 <= b2 always,
                # so min(b2, max(e, b1)) is the new second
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


class SearchArgs(NamedTuple):
    """The arguments of :func:`_refine_kernel`, by name (built by :func:`.staged_search.kernel_args`).

    Attributes
    ----------
    vectors : float32 [n_blocks, N_BONES, 3, LANES]
        The snapshots' bone vectors (:func:`.types.blocked`).
    angles, weights : float32 [N_BONES]
        The sketched bone angles (radians, image y down) and their weights.
    prior : float32 [4]
        The elevation prior in raw error units: (sin low, weight low, sin high, weight high).
    lr_known : bool
        Whether the sketch's left and right are known (else the better of the two assignments
        per limb pair; swap code bit 0 arms, bit 1 legs).
    from_views : bool
        True: evaluate the start views ``view_az, view_el`` and refine from the ``n_starts``
        best of them (``view_pen`` added to the error when choosing), keeping the best result
        (stage A); False: refine from the cameras in ``az, el``.
    n_starts : int
        Start views refined per snapshot, 1 to the number of views.
    steps : float32 [R]
        Refinement step of each round (radians).
    view_az, view_el, view_pen : float32 [V]
        The start views (radians) and their penalty (raw units); [0] with a fitted start.
    az, el, err : float32 [n_blocks, LANES]; swap : int32 [n_blocks, LANES]
        Camera (in with ``from_views`` False, out), raw weighted angle error and swap code (out).
    codes : int8 [n_blocks, n_tables, N_BONES, LANES] or [0, 1, N_BONES, LANES]
        With blocks, the start views are read from these angle codes instead of projected
        (:func:`.codes.angle_codes`): view ``v`` reads table ``code_table[v]`` (int64 [V])
        mapped by ``code_sign[v], code_offset[v]`` (int32 [V]; :func:`.codes.view_tables`), and
        ``sketch_codes`` (float32 [N_BONES]) are the codes of the sketched angles. A view's error
        is then its coded error (the rounds keep a neighbour only where its exact error is lower).
    threshold : float32; steps_b : float32 [R2]
        Stage B (``from_views`` only, when ``steps_b`` is not empty): the snapshots whose
        stage-A error is below ``threshold`` (raw units), packed into dense blocks per task,
        continue the refinement from their stage-A camera over ``steps_b``.
    late : bool
        Stage B with ``n_starts == 1``: the survivors also refine from their second best start
        view over ``steps``, and the better of the two starts continues over ``steps_b`` (a
        second start for the best few only, as if stage A had had two; see
        :class:`.types.SearchPlan`).
    fit : float32 [3, N_BONES] or [3, 0]
        With bones (``from_views`` only): no start views; every lane starts at the better of the
        two cameras of :func:`._unrolled_eval.fit_camera` fitted to the sketched bones' weights
        and weighted 2D vectors (:func:`sketchanim.core.camera_fit.fit_inputs`), refined over
        ``steps``, then stage B as above (without ``late``).
    """

    vectors: np.ndarray
    angles: np.ndarray
    weights: np.ndarray
    prior: np.ndarray
    lr_known: bool
    from_views: bool
    n_starts: int
    steps: np.ndarray
    view_az: np.ndarray
    view_el: np.ndarray
    view_pen: np.ndarray
    az: np.ndarray
    el: np.ndarray
    err: np.ndarray
    swap: np.ndarray
    codes: np.ndarray
    code_table: np.ndarray
    code_sign: np.ndarray
    code_offset: np.ndarray
    sketch_codes: np.ndarray
    threshold: np.float32
    steps_b: np.ndarray
    late: bool
    fit: np.ndarray


@njit(parallel=True, **_JIT)
def _refine_kernel(args):
    """Camera search for every block of snapshots: the coarse passes and the fine pass, as
    :class:`SearchArgs` ``args`` say. One kernel, so one compilation of the generated loops
    (a second kernel calling them compiles them again).

    The arguments are taken out of ``args`` before the parallel loop, which sees only arrays
    and scalars (numba's parallel loops mishandle tuples of arrays).
    """
    V = args.vectors
    S = args.angles
    W = args.weights
    P = args.prior
    lr_known = args.lr_known
    init = args.from_views
    nstart = args.n_starts
    steps = args.steps
    view_az = args.view_az
    view_el = args.view_el
    view_pen = args.view_pen
    AZ = args.az
    EL = args.el
    ERR = args.err
    SW = args.swap
    T = args.codes
    vtab = args.code_table
    vsign = args.code_sign
    voff = args.code_offset
    S8 = args.sketch_codes
    thr = args.threshold
    steps_b = args.steps_b
    late = args.late
    F = args.fit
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
        # stage B's survivors, packed as each block's stage A ends, while its bone vectors are
        # still in L1 (a separate pass would read them again from memory): their bone vectors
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
