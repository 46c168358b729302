"""The staged camera search: every snapshot scored by the kernels, the best kept, refined on the
full-rate frames between the snapshots around them (:mod:`.coverage`), reranked by the joint fit,
one result per clip neighbourhood.

:func:`kernel_args` packs the arguments of every kernel run (:class:`.kernels.SearchArgs`);
the ``_run_*`` functions are the three kinds of run (start views projected, start views from
the index's angle codes, fitted start cameras); :func:`score_all` stages them as the
:class:`.types.SearchPlan` says, and :func:`search` turns the candidates into results.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .. import camera as cam
from .. import camera_fit as _cfit
from .. import camera_refit as _cr
from .. import expected_hits as _eh
from .. import joint_fit as _fit
from ..pose2d import Pose2D
from . import coverage as _cov
from ._kernel_ops import LANES, _code, _f32
from .codes import view_tables_cached
from .kernels import SearchArgs, _refine_kernel, gather_blocks
from .reference import score_all_reference, score_reference
from .types import (_PRUNE_MIN_BLOCKS, _SAMPLE_BLOCKS, BONE_FROM, BONE_TO, ELEVATION_PRIOR, N_BONES, Candidates,
                    FrameSource, Matches, MatchError, Query, SearchPlan, SnapshotIndex, _as_query, _plan, blocked,
                    bone_vectors)

# hits refined and reranked by the joint fit and the expected-hit order (chosen with
# bench/joint_scoring.py on the tune split: bench/README.md, "Expected-hit ranking")
FIT_POOL = 100

# the code, fit and view arguments of a run that has none (numba compiles one signature for all)
_NO_VIEWS = np.zeros(0, np.float32)
_NO_FIT = np.zeros((3, 0), np.float32)
_NO_CODES = np.zeros((0, 1, N_BONES, LANES), np.int8)
_NO_TABLE = np.zeros(0, np.int64)
_NO_MAP = np.zeros(0, np.int32)
_NO_SKETCH_CODES = np.zeros(N_BONES, np.float32)


# ---------------------------------------------------------------------------------------------
# Kernel runs


def _prior_raw(q: Query) -> np.ndarray:
    """The elevation prior in the kernels' raw error units: (sin lo, w lo, sin hi, w hi)."""
    lo, hi, lam = ELEVATION_PRIOR
    slo, shi = math.sin(math.radians(lo)), math.sin(math.radians(hi))
    raw = lam * math.pi * q.weight_sum
    return np.array([slo, raw / (1 + slo), shi, raw / (1 - shi)], np.float32)


def kernel_args(vectors: np.ndarray, q: Query, steps, *, views=None, n_starts: int = 1, cameras=None,
                code_views: str | None = None, codes: np.ndarray | None = None, threshold: float = np.inf,
                steps_b=(), late: bool = False, fit: bool = False) -> SearchArgs:
    """The arguments of one run of :func:`.kernels._refine_kernel`, with fresh output arrays.

    Parameters
    ----------
    vectors : float32 array [n_blocks, N_BONES, 3, LANES]
    q : Query
    steps : array [R]
        Refinement rounds (radians).
    views : (az, el, penalty) arrays [V], optional
        The start views (radians; penalty in normalised error units); default the six principal
        views of :mod:`sketchanim.core.camera`.
    n_starts : int
        Start views refined per snapshot (clamped to 1..V).
    cameras : (az, el) arrays [m], optional
        Refine from these cameras (radians; ``m <= n_blocks * LANES``, the padding lanes from
        0, 0) instead of from start views.
    code_views : str, optional
        Read the start views of this view set from ``codes`` (:attr:`.types.SnapshotIndex.codes`,
        computed for it) instead of projecting them.
    threshold : float; steps_b : array [R2]
        Stage B: the snapshots whose raw error after ``steps`` is below ``threshold`` continue
        over ``steps_b``.
    late : bool
        Stage B with one start: the survivors' second best start view refined too
        (:class:`.kernels.SearchArgs`).
    fit : bool
        Start from the cameras fitted to the sketch's bone vectors (:attr:`Query.vecs`), no start views.
    """
    shape = (vectors.shape[0], LANES)
    if code_views is not None:
        views = cam.view_set(code_views)
        _, _, table, sign, offset = view_tables_cached(code_views)
        sketch_codes = np.array([_code(a) for a in q.angles], np.float32)
    else:
        codes, table, sign, offset, sketch_codes = _NO_CODES, _NO_TABLE, _NO_MAP, _NO_MAP, _NO_SKETCH_CODES
    if fit:
        view_az = view_el = pen = _NO_VIEWS
        n_starts = 1
        fit_inputs = _cfit.fit_inputs(q.weights, q.vecs)
    else:
        vaz, vel, vpen = (cam.VIEW_AZ, cam.VIEW_EL, cam.VIEW_PENALTY) if views is None else views
        view_az, view_el = np.asarray(vaz, np.float32), np.asarray(vel, np.float32)
        pen = (np.asarray(vpen) * math.pi * q.weight_sum).astype(np.float32)
        n_starts = max(1, min(int(n_starts), len(vaz)))
        fit_inputs = _NO_FIT
    if cameras is None:
        az, el = np.empty(shape, np.float32), np.empty(shape, np.float32)
    else:
        az, el = np.zeros(shape, np.float32), np.zeros(shape, np.float32)
        az.reshape(-1)[: len(cameras[0])] = cameras[0]
        el.reshape(-1)[: len(cameras[1])] = cameras[1]
    return SearchArgs(
        vectors=vectors, angles=q.angles, weights=q.weights, prior=_prior_raw(q), lr_known=bool(q.lr_known),
        from_views=cameras is None, n_starts=n_starts, steps=np.asarray(steps, np.float32),
        view_az=view_az, view_el=view_el, view_pen=pen,
        az=az, el=el, err=np.empty(shape, np.float32), swap=np.empty(shape, np.int32),
        codes=codes, code_table=table, code_sign=sign, code_offset=offset, sketch_codes=sketch_codes,
        threshold=_f32(threshold), steps_b=np.asarray(steps_b, np.float32), late=bool(late and n_starts == 1),
        fit=fit_inputs)


def _run(args: SearchArgs):
    """Run the kernel; flat ``(err_raw, az, el, swap)`` [n_blocks*LANES]."""
    _refine_kernel(args)
    return args.err.reshape(-1), args.az.reshape(-1), args.el.reshape(-1), args.swap.reshape(-1)


def _run_kernel(vectors, q: Query, steps, az=None, el=None, views=None, nstart: int = 1):
    """The camera search on blocked vectors, start views projected (or from the cameras ``az, el``
    when given); flat ``(err_raw, az, el, swap)`` [n_blocks*LANES].

    ``views``: (az, el, penalty) arrays of the start views (default the six principal views).
    """
    cameras = None if az is None else (az, el)
    return _run(kernel_args(vectors, q, steps, views=views, n_starts=nstart, cameras=cameras))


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
    return _run(kernel_args(vectors, q, steps, n_starts=nstart, code_views=views, codes=codes, threshold=thr,
                            steps_b=steps_b, late=late))


def _run_fit(vectors, q: Query, steps, thr: float = np.inf, steps_b=()):
    """The coarse pass from fitted start cameras (refined over ``steps``, then those below ``thr``
    over ``steps_b``); flat ``(err_raw, az, el, swap)`` [n_blocks*LANES]."""
    return _run(kernel_args(vectors, q, steps, fit=True, threshold=thr, steps_b=steps_b))


# ---------------------------------------------------------------------------------------------
# The staged search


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

    A full argpartition of a large database's errors costs as much as the fine pass: a quantile
    of every 16th error bounds the candidates first (every excluded error is above every one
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
        the frames between snapshots are searched too (:attr:`SearchPlan.refine_margin`,
        :mod:`.coverage`): the gaps from the previous snapshot to the next one around every
        candidate scoring within the margin of the best, and the best frames and snapshots are
        ranked together. With ``refine_margin=None``: the best ``refine_top`` hits are rescored
        on every frame within ``window_s`` of the matched snapshot and report their best frame.
    fps : callable clip_id -> float, or float, optional
        Frame rate for the frame refinement (default: inferred from the index's frames/times).
    suppress_s : float
        One result per clip neighbourhood: hits within this many seconds of a better hit of the
        same clip are dropped.
    fit_beta : float, optional
        Joint-fit reranking (:mod:`sketchanim.core.joint_fit`; default
        ``joint_fit.DEFAULT_BETA``, 0 turns it off): when ``frames`` are given and ``query`` is
        a :class:`Pose2D` with three or more drawn joints, the refined hits are reordered by
        ``S_p - fit_beta * joint residual`` and that (clipped to [0, 1]) is their score. Under
        pen noise the angle scores of many different poses tie; the drawn joint positions tell
        them apart (bench/README.md, "The matcher's constants"). With the covered refinement, a
        loose drawing's results then come in expected-hit order (:mod:`sketchanim.core.expected_hits`:
        the pose most of the well-fitting hits agree on first, each next one a distinct answer),
        each showing its fit score capped by the one above it.
    fit_pool : int
        With the fit, at least this many hits are refined (``refine_top`` when larger; default
        :data:`FIT_POOL`).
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
    if frames is not None and p.refine_margin is not None and len(ids):
        return _search_covered(index, query, q, p, cands, top_k, frames, fps, n_pick, suppress_s,
                               beta if fit else 0.0, reference)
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
            half = max(1, round(window_s * rate))
            lo, hi = max(0, frame[j] - half), min(len(pos), frame[j] + half + 1)
            if hi > lo:
                spans.append((j, lo, hi, rate))
                vecs.append(pos[lo:hi])
        if spans:
            allv = bone_vectors(np.concatenate(vecs))  # one call, not one per candidate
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


def _refine_covered(index: SnapshotIndex, q: Query, p: SearchPlan, cands: Candidates, frames: FrameSource, fps,
                    reference: bool):
    """The staged search over the full-rate frames of the gaps that could hold a better frame
    (:func:`.coverage.covered_spans`).

    The gaps are searched at about ``refine_rate`` frames per second first (every
    ``round(fps / refine_rate)``-th frame), then the frames the stride skipped around the
    ``_NEAR_HITS`` best of them at the full rate.

    Returns
    -------
    hits : tuple of arrays [K], or None when no frame was gathered
        The columns of :func:`_search_frames` for the best frames (best first within each
        stage); ``snapshot`` is the candidate whose gap held the frame.
    clip_pos : dict clip_id -> array [F, 18, 3] or :class:`.coverage.ClipFrames`
        The clips read (whole, or the frames read of each from a source that reads frames).
    """
    import numba  # the kernels' thread count (staged_search itself compiles nothing)

    rates: dict[int, float] = {}
    steps: dict[int, int] = {}

    def rate(c: int) -> float:
        if c not in rates:
            rates[c] = _clip_fps(index, c, fps)
        return rates[c]

    def step(c: int) -> int:
        if c not in steps:
            steps[c] = max(1, round(rate(c) / p.refine_rate)) if p.refine_rate else 1
        return steps[c]

    budget = p.refine_frames
    if p.refine_rate:  # the budget counts frames searched: a strided gap costs a fraction of its length
        budget *= max(1, round(rate(int(index.clip_ids[cands.snapshot[0]])) / p.refine_rate))
    spans = _cov.covered_spans(index, cands.snapshot, cands.score, p.refine_margin, budget, p.refine_clips)
    pos, cid, fno, snap, clip_pos = _cov.gather_spans(spans, frames, step)
    if not len(pos):
        return None, clip_pos
    # A few thousand frames are a few ms of one thread's work: a parallel launch saves little
    # there, and on a busy machine waiting for the second thread to be scheduled cost 3-20 ms
    # a kernel run (bench/README.md, "What a single-pose query waits for"). Each lane's
    # arithmetic is the same on any number of threads: the answers are identical.
    threads = numba.get_num_threads()
    if len(pos) <= _SERIAL_FRAMES and threads > 1 and not reference:
        numba.set_num_threads(1)
    try:
        hits = _search_frames(pos, cid, fno, snap, rate, q, p, reference)
        near = min(_NEAR_HITS, len(hits[0]))
        reach = np.array([step(c) - 1 for c in hits[1][:near].tolist()], np.int64)
        if near and reach.any():
            around = _cov.around(hits[1][:near], hits[2][:near], hits[0][:near], reach)
            # the skipped neighbours: from what was read (a source that reads frames reads them)
            pos2, cid2, fno2, snap2, _ = _cov.gather_spans(around, frames, clip_pos=clip_pos)
            if len(pos2):
                more = _search_frames(pos2, cid2, fno2, snap2, rate, q, p, reference)
                hits = tuple(np.concatenate([x, y]) for x, y in zip(more, hits))
    finally:
        if numba.get_num_threads() != threads:
            numba.set_num_threads(threads)
    return hits, clip_pos


# gathered frames up to which the refinement's kernels run on the calling thread alone
_SERIAL_FRAMES = 16384


# stage-1 hits of the covered gaps whose skipped neighbours are searched at the full rate
_NEAR_HITS = 32
_BONE_FROM, _BONE_TO = BONE_FROM, BONE_TO
# the best frames of a search over gathered frames that are refined from their fitted cameras too
_FIT_FRAMES = 64


def _search_frames(pos, cid, fno, snap, rate, q: Query, p: SearchPlan, reference: bool):
    """The staged search over gathered frames (positions [N, 18, 3] of clips ``cid`` at frames
    ``fno``, ``rate(clip)`` frames per second), the ``refine_keep`` best searched in full and from
    their own fitted cameras.

    Returns
    -------
    tuple of arrays [K], best first
        ``(snapshot, clip, frame, time, score, az, el, swap)`` at the better of the two cameras
        by score, then ``(score, az, el, swap)`` at the other one (the same camera twice when
        the query has no fitted cameras): the joint fit chooses between them.
    """
    clips, inv = np.unique(cid, return_inverse=True)
    times = fno / np.array([rate(c) for c in clips.tolist()], np.float64)[inv.reshape(-1)]
    sub = SnapshotIndex(_blocked_bones(pos), len(pos), cid, fno, times, None, "")
    fp = replace(p, keep_fraction=0.0, min_keep=max(1, int(p.refine_keep)), exhaustive=False)
    fc = (score_all_reference if reference else score_all)(sub, q, fp)
    k = fc.snapshot
    one = (fc.score, fc.az, fc.el, fc.swap)
    two = one
    if p.fits(q):
        # the fine pass starts from its start views only; the frames' own fitted cameras, refined
        # down to the same step, find the exact camera where those views miss its basin
        t = min(len(k), _FIT_FRAMES)
        fit = _fit_refined(sub.flat_vectors(k[:t]), q, p.fine_steps, reference)
        fit = [np.concatenate([f, c[t:]]) for f, c in zip(fit, one)]  # the rest: their fine pass only
        better = fit[0] > fc.score
        one, two = ([np.where(better, f, c) for f, c in zip(fit, one)],
                    [np.where(better, c, f) for f, c in zip(fit, one)])
        o = np.lexsort((k, -one[0]))
        k, one, two = k[o], [x[o] for x in one], [x[o] for x in two]
    return (snap[k], cid[k], fno[k], sub.times[k], *one, *two)


def _blocked_bones(positions: np.ndarray) -> np.ndarray:
    """``blocked(bone_vectors(positions))`` for positions [N, 18, 3] in one pass: the joints
    blocked first, then the bones taken per block (half the copies of the two steps)."""
    n = len(positions)
    nblk = max(1, -(-n // LANES))
    pad = np.zeros((nblk * LANES,) + positions.shape[1:], np.float32)
    pad[:n] = positions
    joints = pad.reshape(nblk, LANES, -1, 3).transpose(0, 2, 3, 1)  # [nblk, 18, 3, LANES] view
    return np.ascontiguousarray(joints[:, _BONE_TO] - joints[:, _BONE_FROM])


def _fit_refined(vectors: np.ndarray, q: Query, steps, reference: bool):
    """Scores of body-frame bone vectors [m, N_BONES, 3] refined over ``steps`` (radians) from
    each of their two fitted cameras (:func:`sketchanim.core.camera_fit.fit_cameras_reference`:
    the arms as drawn and swapped), the better kept; ``(score, az, el, swap)`` arrays [m]
    (float64 scores, radians).

    Both implementations start from the same float64 cameras and refine both: a near tie
    between the two fits then cannot send the kernels and the reference into different basins.
    """
    m = len(vectors)
    a1, e1, a2, e2 = _cfit.fit_cameras_reference(vectors, q.weights, q.vecs, q.lr_known)
    runs = []
    for az0, el0 in ((a1, e1), (a2, e2)):
        if reference:
            runs.append(score_reference(vectors, q, steps, az0, el0))
        else:
            e_raw, az, el, sw = _run_kernel(blocked(vectors), q, steps, az=az0, el=el0)
            runs.append((1.0 - e_raw[:m].astype(np.float64) / (math.pi * q.weight_sum), az[:m].astype(np.float64),
                         el[:m].astype(np.float64), sw[:m].astype(np.int64)))
    second = runs[1][0] > runs[0][0]  # ties: the arms as drawn
    return tuple(np.where(second, y, x) for x, y in zip(*runs))


def _search_covered(index: SnapshotIndex, query, q: Query, p: SearchPlan, cands: Candidates, top_k: int,
                    frames: FrameSource, fps, n_pick: int, suppress_s: float, beta: float, reference: bool) -> Matches:
    """:func:`search` with the frame refinement of :attr:`SearchPlan.refine_margin`: the best
    frames of the covered gaps and the candidate snapshots ranked together, the ``n_pick`` best
    neighbourhoods reranked by the joint fit (``beta`` > 0) and, under a loose drawing, their
    cameras refitted to the drawn joints (:mod:`sketchanim.core.camera_refit`) and put in
    expected-hit order (:mod:`sketchanim.core.expected_hits`), ``top_k`` kept."""
    ids = cands.snapshot
    hits, clip_pos = _refine_covered(index, q, p, cands, frames, fps, reference)
    cam_cols = [cands.score, cands.az, cands.el, cands.swap]
    cols = [ids, index.clip_ids[ids], index.frames[ids], index.times[ids], *cam_cols, *cam_cols]
    if hits is not None:
        cols = [np.concatenate([np.asarray(h), np.asarray(c)]) for h, c in zip(hits, cols)]
    order = np.lexsort((cols[2], cols[1], -np.asarray(cols[4], np.float64)))
    pick = suppress(cols[1], cols[3], order, n_pick, suppress_s)
    snap, clip, frame, time, score, az, el, sw, score2, az2, el2, sw2 = (np.asarray(c)[pick] for c in cols)
    clip, frame, sw, sw2 = (x.astype(np.int64) for x in (clip, frame, sw, sw2))
    score, az, el, time, score2, az2, el2 = (x.astype(np.float64) for x in (score, az, el, time, score2, az2, el2))
    if beta > 0 and len(pick):
        body = _cov.frames_at(frames, clip_pos, clip, frame)
        fit_score, fit_resid = [], []
        for s, a, e in ((score, az, el), (score2, az2, el2)):
            fit_resid.append(_fit.residuals(query.points, query.present, body, a, e, bool(query.lr_known)))
            fit_score.append(np.clip(_fit.rerank_scores(s, fit_resid[-1], beta), 0.0, 1.0))
        # of a frame's two cameras (fine pass, fitted), the one whose joints land better on the drawing
        second = fit_score[1] > fit_score[0]
        score = np.where(second, fit_score[1], fit_score[0])
        resid = np.where(second, fit_resid[1], fit_resid[0])
        cams = [(fit_score[0], az, el, sw), (fit_score[1], az2, el2, sw2)]
        az, el, sw = np.where(second, az2, az), np.where(second, el2, el), np.where(second, sw2, sw)
        if _fit.CAMERA_REFIT and _eh.loose(score):
            # a loose drawing: the best hits' cameras refitted to the drawn joints, then their stated ones
            score, az, el, refit_resid, sw, moved = _cr.refit_pool(query.points, query.present, body, cams,
                                                                   bool(query.lr_known), q, beta)
            resid = np.where(moved, refit_resid, resid)
    order = np.lexsort((frame, clip, -score))
    fit, support, ranking, pool = score, None, "fit", 0
    if beta > 0 and _eh.ON and len(pick):
        # a loose drawing: the answer most likely within the pose radius first, the shown score
        # capped by the one above it (results stay sorted by score); each keeps its own fit score;
        # the posterior also weighs where each hit's joints land (its chosen camera's residual)
        sub, shown, sup = _eh.rerank(score[order], body[order], top_k, with_support=True, resid=resid[order])
        back = np.argsort(order)
        order, score, support = order[sub], shown[back], sup[back]
    keep = suppress(clip, time, order, top_k, suppress_s)
    if support is not None and np.any(fit[keep] != score[keep]):
        # "expected_hits" where the order is not the fit order (then some result's shown score is capped)
        ranking, pool = "expected_hits", min(len(pick), int(_eh.POOL))
    else:
        support = None
    azd, eld = _camera_deg(az[keep], el[keep])
    return Matches(snap[keep], clip[keep], frame[keep], time[keep], score[keep], azd, eld, sw[keep],
                   fit_score=fit[keep], ranking=ranking, support=None if support is None else support[keep], pool=pool)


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


def _camera_deg(az, el):
    a, e = cam.canonical_camera(np.asarray(az, np.float64), np.asarray(el, np.float64))
    return np.degrees(a), np.degrees(e)


def suppress(clip_ids, times, order, k: int, suppress_s: float) -> np.ndarray:
    """Greedy non-maximum suppression: walk ``order`` (best first) and keep a hit unless a kept
    hit of the same clip lies within ``suppress_s`` seconds; stop after ``k``. Returns positions
    into the arrays."""
    kept: list[int] = []
    seen: dict[int, list[float]] = {}
    order = np.asarray(order, np.int64).reshape(-1)
    clip_ids, times = np.asarray(clip_ids), np.asarray(times)
    # the walk usually stops after a few hundred hits of thousands: read them as Python numbers
    # a growing chunk at a time, not one numpy scalar at a time (int() and float() of each)
    start, chunk = 0, 64
    while start < len(order) and (not kept or len(kept) < k):
        part = order[start:start + chunk]
        for i, c, t in zip(part.tolist(), clip_ids[part].astype(np.int64).tolist(),
                           times[part].astype(np.float64).tolist()):
            prev = seen.setdefault(c, [])
            if any(abs(t - u) < suppress_s for u in prev):
                continue
            prev.append(t)
            kept.append(i)
            if len(kept) >= k:
                break
        start += chunk
        chunk *= 4
    return np.array(kept, np.int64)


# ---------------------------------------------------------------------------------------------
# Search
