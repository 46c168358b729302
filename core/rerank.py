"""Pose search reranked with motion and rotation curves (Yoo et al. 2013, Eq. 5).

The pose search (:func:`sketchanim.core.match.score_all`) scores every snapshot; the best
``n_candidates`` (before one-per-clip suppression) get their curve scores
(:mod:`sketchanim.core.curves`) at their own camera and left/right assignment, and the final
score is ``S = (1 - w) S_p + w mean(S_c)`` (``w = 0.25`` as in the paper). Candidates beyond the
first ``n_candidates`` keep ``(1 - w) S_p`` (their curves are not looked at, so they cannot
outrank a curve match they would not beat on the pose alone by ``w``). The ranking is then
refined on the full-rate frames the pose search refines
(:attr:`~sketchanim.core.match.SearchPlan.refine_margin`, :mod:`sketchanim.core.match.coverage`):
the gaps from the previous snapshot to the next one around every candidate whose pose score
lies within the margin of the best, the best candidates first up to the plan's frame budget,
searched by pose. The three best of those frames by pose in each second of a clip (the
``n_candidates / 3`` seconds whose best frames score best), and every frame within 0.05 s of
the ``top_k`` best moments, are rescored by the whole camera search and get their curve scores
at that camera. Frames and candidate snapshots are ranked together, suppressed to one hit per
clip neighbourhood, and the top ``top_k`` are returned as :class:`~sketchanim.core.match.Matches`.
A curve score turns fast with the frame and the camera (a frame's camera from the gap search
can score its curve 0.2 below the same frame's camera from the whole camera search), hence the
rescoring and the neighbours.
With ``refine_margin=None`` the ranking is suppressed first, the best ``2 top_k`` are refined
on the frames within +-0.5 s (the pose score of every frame; the three best frames by pose get
their curve scores) and the top ``top_k`` kept.

With ``w = 0`` (or no curves) this is the plain pose ranking of :func:`match.search` (without
the joint fit, ``fit_beta=0``), with either refinement.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import replace
from typing import Callable

import numba
import numpy as np

from . import camera as cam
from . import curves as cv
from . import match as M
from . import snapshots as snap
from .match import staged_search as _staged

WorldSource = Callable[[int], np.ndarray]
"""clip_id -> world positions [F, 18, 3] (metres, Y up) of every frame of the clip."""

DEFAULT_W = 0.25
DEFAULT_CANDIDATES = 200
REFINE_FRAMES = 3  # frames per refined window whose curves are scored
SERIAL_BELOW = 20_000
"""Kernel calls on fewer snapshots than this run on the calling thread alone: the work is a few
ms, and a parallel launch waits for every worker (on a loaded 2-core machine one descheduled
worker held up such calls by 10-150 ms in ``bench/multipose.py``)."""


@contextmanager
def serial_below(n: int, limit: int = SERIAL_BELOW):
    """Run the numba kernels of the block on one thread when ``n`` (snapshots) is below ``limit``
    (``numba.set_num_threads`` is per calling thread; the previous count is restored)."""
    if n >= limit:
        yield
        return
    old = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(old)


def camera_deg(az, el):
    """Canonical camera angles in degrees (what ``Matches`` reports)."""
    a, e = cam.canonical_camera(np.asarray(az, np.float64), np.asarray(el, np.float64))
    return np.degrees(a), np.degrees(e)


def _fps_of(fps, clip: int) -> float:
    return float(fps(int(clip))) if callable(fps) else float(fps)


def body_frames(world: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Frames ``lo..hi-1`` normalised like snapshots but with stature 1 (pose scores are scale-free)."""
    body, _, _ = snap.normalise(world, np.arange(lo, hi), 1.0)
    return body


def score_windows(q: M.Query, windows: list[np.ndarray], plan: M.SearchPlan | None = None) -> list[tuple]:
    """Pose scores of every frame of some windows of body-frame poses, in one kernel pass.

    Parameters
    ----------
    windows : list of arrays [w_i, 18, 3]

    Returns
    -------
    list of (score [w_i], az [w_i], el [w_i], swap [w_i]) per window, in frame order.
    """
    sizes = [len(w) for w in windows]
    if sum(sizes) == 0:
        return [(np.zeros(0),) * 4 for _ in windows]
    allp = np.concatenate([w for w in windows if len(w)])
    idx = M.SnapshotIndex.build(allp, code_views=None)  # exhaustive: no coarse pass to code for
    with serial_below(len(allp)):
        c = M.score_all(idx, q, plan, exhaustive=True)
    n = len(allp)
    s, a, e, w = (np.empty(n) for _ in range(4))
    s[c.snapshot], a[c.snapshot], e[c.snapshot], w[c.snapshot] = c.score, c.az, c.el, c.swap
    out, start = [], 0
    for k in sizes:
        out.append((s[start:start + k], a[start:start + k], e[start:start + k], w[start:start + k].astype(np.int64)))
        start += k
    return out


def batch_curve_scores(motion, rotation, world: WorldSource, clips, frames, fps, az, el, swap) -> np.ndarray:
    """Mean curve score of many candidates (arrays [N]); motion curves in one numba batch."""
    N = len(clips)
    if N == 0 or (not motion and not rotation):
        return np.zeros(N)
    worlds = [world(int(c)) for c in clips]
    rates = np.array([_fps_of(fps, int(c)) for c in clips])
    tot = np.zeros(N)
    for mc in motion:
        tot += cv.motion_scores_batch(mc, worlds, frames, rates, az, el, swap)
    for q in range(N) if rotation else ():
        bw = cv.body_window(worlds[q], int(frames[q]), rates[q], joints=cv.curve_joints((), rotation, int(swap[q])))
        tot[q] += sum(cv.rotation_score(rc, bw, az[q], el[q], int(swap[q])) for rc in rotation)
    return tot / (len(motion) + len(rotation))


def candidate_curve_scores(motion, rotation, world: np.ndarray, frame: int, fps: float, az: float,
                           el: float, swap: int) -> float:
    """Mean curve score (S_m / S_r) of one candidate frame; 0 when there are no curves."""
    if not motion and not rotation:
        return 0.0
    bw = cv.body_window(world, int(frame), fps, joints=cv.curve_joints(motion, rotation, int(swap)))
    return float(cv.curve_scores(tuple(motion), tuple(rotation), bw, az, el, int(swap)).mean())


def search_curves(index: M.SnapshotIndex, query, top_k: int = 10, *, world: WorldSource, fps,
                  motion=(), rotation=(), w: float = DEFAULT_W, n_candidates: int = DEFAULT_CANDIDATES,
                  suppress_s: float = 1.0, refine: bool = True, frames: M.FrameSource | None = None,
                  plan: M.SearchPlan | None = None) -> M.Matches:
    """Rank clips for a pose with motion / rotation curves (Eq. 5).

    Parameters
    ----------
    index : SnapshotIndex
    query : Pose2D or Query
    top_k : int
        Results (clip neighbourhoods).
    world : callable clip_id -> array [F, 18, 3]
        Full-rate world positions (metres, Y up) of a clip.
    fps : callable clip_id -> float, or float
    motion, rotation : sequences of MotionCurve / RotationCurve
        The sketch's curves (``SketchPose.motion_curves`` / ``.rotation_curves``).
    w : float
        Curve weight of Eq. 5 (0.25 in the paper); 0 gives the plain pose ranking.
    n_candidates : int
        Snapshots (best by pose score, before suppression) whose curves are scored; and about
        as many frames of the covered gaps (``refine_margin`` not None) before the ``top_k``
        best moments' neighbours.
    frames : callable clip_id -> body-frame positions [F, 18, 3], optional
        Used for the full-rate pose refinement (default: normalised from ``world``).
    plan : SearchPlan, optional
        Default :data:`match.DEFAULT_PLAN`; its ``refine_margin``, ``refine_frames``,
        ``refine_rate``, ``refine_keep`` and ``refine_clips`` choose the refined frames as in
        :func:`match.search` (``refine_margin=None``: windows of +-0.5 s around ``2 top_k`` hits).
    """
    q = query if isinstance(query, M.Query) else M.prepare_query(query)
    motion, rotation = tuple(motion), tuple(rotation)
    plan = M.DEFAULT_PLAN if plan is None else plan
    use_curves = bool(motion or rotation) and w != 0
    cands = M.score_all(index, q, plan, min_keep=max(plan.min_keep, n_candidates if use_curves else 0))
    ids = cands.snapshot
    clip = index.clip_ids[ids].copy()
    frame = index.frames[ids].copy()
    time = index.times[ids].copy()
    ps, az, el, sw = cands.score.copy(), cands.az.copy(), cands.el.copy(), cands.swap.copy()
    total = (1.0 - w) * ps if use_curves else ps.copy()
    if use_curves:
        k = min(n_candidates, len(ids))
        total[:k] = cv.combine(ps[:k], batch_curve_scores(motion, rotation, world, clip[:k], frame[:k], fps,
                                                          az[:k], el[:k], sw[:k]), w)
    order = np.lexsort((np.arange(len(ids)), -total))
    if refine and plan.refine_margin is not None and len(ids):
        return _search_covered(index, q, plan, cands, total, top_k, world, fps, motion, rotation, w,
                               use_curves, n_candidates, suppress_s, frames)
    pick = M.suppress(clip, time, order, 2 * top_k if refine else top_k, suppress_s)
    snap_id, clip, frame, time = ids[pick], clip[pick], frame[pick], time[pick]
    ps, az, el, sw, total = ps[pick], az[pick], el[pick], sw[pick], total[pick]
    if refine and len(pick):
        spans, wins = [], []
        for j in range(len(pick)):
            c = int(clip[j])
            rate = _fps_of(fps, c)
            wpos = world(c) if frames is None else None
            n_f = len(wpos) if wpos is not None else len(frames(c))
            lo, hi = cv.window(n_f, int(frame[j]), rate)
            spans.append((lo, hi, rate))
            wins.append(body_frames(wpos, lo, hi) if frames is None else np.asarray(frames(c))[lo:hi])
        scored = score_windows(q, wins, plan)
        # the REFINE_FRAMES best frames (by pose) of every window get their curve scores in one batch
        tops = []
        for j, ((lo, hi, rate), (s2, a2, e2, w2)) in enumerate(zip(spans, scored)):
            if len(s2) == 0:
                continue
            if not use_curves:
                b = int(np.argmax(s2))
                if s2[b] > total[j]:
                    frame[j], ps[j], total[j], az[j], el[j], sw[j] = lo + b, s2[b], s2[b], a2[b], e2[b], w2[b]
                    time[j] = (lo + b) / rate
                continue
            tops.append((j, np.argsort(-s2, kind="stable")[:REFINE_FRAMES]))
        if tops:
            jj = np.concatenate([np.full(len(t), j) for j, t in tops])
            bb = np.concatenate([t for _, t in tops])
            lo_ = np.array([spans[j][0] for j in jj], np.int64)
            s_, a_, e_, w_ = (np.array([scored[j][k][b] for j, b in zip(jj, bb)]) for k in range(4))
            cs = batch_curve_scores(motion, rotation, world, clip[jj], lo_ + bb,
                                    fps, a_, e_, w_.astype(np.int64))
            for j, b, t, k in zip(jj, bb, cv.combine(s_, cs, w), range(len(jj))):
                if t > total[j]:
                    rate = spans[j][2]
                    frame[j], ps[j], total[j], az[j], el[j], sw[j] = spans[j][0] + b, s_[k], t, a_[k], e_[k], w_[k]
                    time[j] = (spans[j][0] + b) / rate
        order = np.lexsort((frame, clip, -total))
        keep = M.suppress(clip, time, order, top_k, suppress_s)
        snap_id, clip, frame, time = snap_id[keep], clip[keep], frame[keep], time[keep]
        total, az, el, sw = total[keep], az[keep], el[keep], sw[keep]
    azd, eld = camera_deg(az, el)
    return M.Matches(snap_id, clip, frame, time, np.asarray(total, np.float64), azd, eld, np.asarray(sw, np.int64))


NEAR_S = 0.05
"""Seconds either side of each of the ``top_k`` best moments of the covered gaps within which
every refined frame gets its curve scores."""
_ALL = 1 << 40  # refine_keep that keeps every gathered frame


def _best_per_moment(clip: np.ndarray, time: np.ndarray, score: np.ndarray, width_s: float,
                     max_moments: int) -> np.ndarray:
    """Positions of the ``REFINE_FRAMES`` best ``score`` [N] in every ``width_s`` seconds of
    every clip (``clip``, ``time`` [N]: the frames' clip ids and times in seconds), in the
    ``max_moments`` such spans whose best frames score best; a frame listed twice counts once."""
    _, first = np.unique(np.c_[clip, np.round(time * 1e4)], axis=0, return_index=True)
    first = np.sort(first)
    c, b, s = clip[first], np.floor(time[first] / width_s).astype(np.int64), score[first]
    o = np.lexsort((-s, b, c))
    c, b, s = c[o], b[o], s[o]
    start = np.ones(len(o), bool)
    start[1:] = (c[1:] != c[:-1]) | (b[1:] != b[:-1])
    head = np.flatnonzero(start)
    group = np.cumsum(start) - 1
    rank = np.arange(len(o)) - head[group]
    # the spans by their best frame's score (ties: clip, then time)
    span_order = np.lexsort((b[head], c[head], -s[head]))
    chosen = np.zeros(len(head), bool)
    chosen[span_order[:max(1, int(max_moments))]] = True
    return first[o[(rank < REFINE_FRAMES) & chosen[group]]]


def _search_covered(index: M.SnapshotIndex, q: M.Query, plan: M.SearchPlan, cands: M.Candidates,
                    total: np.ndarray, top_k: int, world: WorldSource, fps, motion, rotation, w: float,
                    use_curves: bool, n_candidates: int, suppress_s: float,
                    frames: M.FrameSource | None) -> M.Matches:
    """:func:`search_curves` over the covered gaps (``plan.refine_margin`` not None).

    ``cands`` (best first by pose) choose the gaps as in the pose search
    (:func:`.match.coverage.covered_spans`, the same margin and budget); ``total`` [m] are their
    final scores. The gaps' frames are searched by pose. With curves every frame searched comes
    back, and the ``REFINE_FRAMES`` best by pose of every ``suppress_s`` seconds of a clip (of
    the ``n_candidates / REFINE_FRAMES`` such spans whose best frames score best), then every
    frame within ``NEAR_S`` of the ``top_k`` best moments, are rescored as the windowed
    refinement scores its frames (:func:`score_windows`: the whole camera search) and get their
    curve scores at that camera; the other frames keep ``(1 - w) S_p``. Frames and candidates
    are ranked together. With ``w = 0`` the columns, the order and the suppression are those of
    the pose search's covered refinement without the joint fit.
    """
    ids = cands.snapshot
    if frames is None:
        def frames(c):
            wpos = world(int(c))
            return body_frames(wpos, 0, len(wpos))
    # with curves every gathered frame comes back scored (not the refine_keep best by pose): a
    # moment whose pose ranks low but whose curve matches must still reach the curve scoring
    p_hits = replace(plan, refine_keep=_ALL) if use_curves else plan
    hits, clip_pos = _staged._refine_covered(index, q, p_hits, cands, frames, fps, False)
    cols = [ids, index.clip_ids[ids], index.frames[ids], index.times[ids], total, cands.az, cands.el, cands.swap]
    if hits is not None:
        h = [np.asarray(x) for x in hits[:8]]
        h[4] = np.asarray(h[4], np.float64)
        tot_h = h[4].copy()
        if use_curves:
            tot_h *= 1.0 - w
            done = np.zeros(len(tot_h), bool)
            first = _best_per_moment(h[1], h[3], h[4], max(suppress_s, 1e-3),
                                     -(-n_candidates // REFINE_FRAMES))
            _curve_rescore(q, plan, h, tot_h, first, clip_pos, world, fps, motion, rotation, w)
            done[first] = True
            # the curve turns faster than the pose between frames: around the best few moments
            # every frame searched is curve-scored
            lead = M.suppress(h[1], h[3], np.lexsort((h[2], h[1], -tot_h)), top_k, suppress_s)
            near = np.zeros(len(tot_h), bool)
            for i in lead.tolist():
                near |= (h[1] == h[1][i]) & (np.abs(h[3] - h[3][i]) <= NEAR_S)
            _curve_rescore(q, plan, h, tot_h, np.flatnonzero(near & ~done), clip_pos, world, fps, motion,
                           rotation, w)
        cols = [np.concatenate([x, np.asarray(c)]) for x, c in zip(h[:4] + [tot_h] + h[5:8], cols)]
    snap_id, clip, frame, time, score, az, el, sw = cols
    clip, frame, sw = (np.asarray(x, np.int64) for x in (clip, frame, sw))
    score, time = np.asarray(score, np.float64), np.asarray(time, np.float64)
    order = np.lexsort((frame, clip, -score))
    keep = M.suppress(clip, time, order, top_k, suppress_s)
    azd, eld = camera_deg(np.asarray(az, np.float64)[keep], np.asarray(el, np.float64)[keep])
    return M.Matches(np.asarray(snap_id, np.int64)[keep], clip[keep], frame[keep], time[keep], score[keep],
                     azd, eld, sw[keep])


def _curve_rescore(q: M.Query, plan: M.SearchPlan, h: list, tot: np.ndarray, sel: np.ndarray, clip_pos: dict,
                   world: WorldSource, fps, motion, rotation, w: float) -> None:
    """Eq. 5 for the refined frames ``sel`` of the columns ``h`` (``(snapshot, clip, frame,
    time, score, az, el, swap)`` arrays [N]): their pose scores and cameras from the whole
    camera search (:func:`score_windows`), their curve scores at that camera. ``h`` [4:8] and
    ``tot`` [N] are updated in place; ``clip_pos`` maps clip id -> body-frame positions
    [F, 18, 3] of the clips the frames came from."""
    if not len(sel):
        return
    pos = np.stack([clip_pos[int(c)][int(f)] for c, f in zip(h[1][sel].tolist(), h[2][sel].tolist())])
    (s, a, e, sw), = score_windows(q, [pos], plan)
    tot[sel] = cv.combine(s, batch_curve_scores(motion, rotation, world, h[1][sel], h[2][sel], fps, a, e, sw), w)
    for k, v in ((4, s), (5, a), (6, e), (7, sw)):
        h[k] = h[k].copy()
        h[k][sel] = v
