"""Multi-pose queries (Yoo et al. 2013, Eq. 6): several poses at given times in one clip.

Poses ``r_1 .. r_R`` are sketched at times ``t_1 .. t_R``; ``d_i = t_i - t_1`` is where pose ``i``
should appear relative to the first. A candidate is a clip and an anchor time ``T`` (where pose 1
is expected); its score is Eq. 6 with a Gaussian time weight, taking each pose at its best time
near where it is expected and dividing by the number of poses so that ``S`` stays in [0, 1]:

    S(T) = 1/R * sum_i max_t [ S_i(t) * G(t - (T + d_i)) ],   G(x) = exp(-x^2 / (2 sigma^2))

with ``sigma = SIGMA_S = 0.3 s`` and ``t`` within ``3 sigma`` of ``T + d_i``. ``S_i`` is the pose
score of pose ``i`` (Eq. 2) or, when the pose carries curves, its Eq. 5 score at the chosen
frame. A pose exactly on time counts fully; 0.3 s early or late counts 0.61; a clip that holds
only one of two poses scores about half.

Two strategies compute it (``strategy=``):

* ``"anchor"`` (default): only one pose, the anchor (the one with the most bone weight: the
  most complete sketch), gets the staged search over the whole index
  (:func:`match.score_all`). Its candidates propose anchor times; the other poses are scored
  only where those anchors expect them, on the index's snapshots within ``NEAR * sigma`` of
  ``T + d_i``, thinned to one snapshot per ``SAMPLE_DT`` seconds of a clip, with the same staged
  camera search as the pose search (on those snapshots; the ``KEEP_OTHER`` best get its fine
  pass, so such a snapshot gets the same score either way). Every proposal is scored with the
  formula at once, and the best ``2 top_k`` anchors, one per clip neighbourhood, go on.
  Measured on the 200k-snapshot library (``bench/multipose.py``, 30 queries of 3 poses, one
  numba thread, loaded 2-core machine): 2.7x less CPU than ``"every_pose"`` (the pose search of
  the anchor plus about 20-30 ms); the same top result in 93 % (the rest: a mirrored or wobbled
  copy of the same capture with a score 1e-4 away), top-10 overlap 8.3/10 (8.7 counting the
  copies of one capture as one), the k-th score lower by more than 0.01 in 1.3 % of places
  (a result whose anchor pose scores below the anchor search's kept 2 %).
* ``"every_pose"``: every pose gets the staged search over the whole index (R full searches);
  every candidate of any pose proposes an anchor ``T = t - d_i``, anchors are scored with the
  formula over the candidates. The reference the first is checked against.

Then (both) the best anchors, one per clip neighbourhood, are rescored on the full-rate
frames (every ``1/REFINE_RATE`` s) around each pose's best time (``"every_pose"``: the whole
window ``T + d_i +- (REACH + 1) sigma``), the anchor itself moved by up to ``sigma`` to the best
``S(T)``; curves of each pose are scored at its chosen frame, and the results sorted.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import curves as cv
from . import match as M
from .rerank import (DEFAULT_W, WorldSource, _fps_of, body_frames, camera_deg, candidate_curve_scores,
                     score_windows, serial_below)

SIGMA_S = 0.3
REACH = 3.0  # poses are looked for within REACH * sigma of their expected time
REFINE_RATE = 60.0  # full-rate refinement samples per second (at most)
SAMPLE_DT = 1.0 / 15.0  # "anchor": other poses are scored on one snapshot per SAMPLE_DT s of a clip
REFINE_HALF = 0.2  # "anchor": full-rate refinement within this many seconds of where a pose is expected
NEAR = 1.25  # "anchor": other poses are looked for within NEAR * sigma (G = 0.46) of their time
EXTEND_ROUNDS = 3  # "anchor": refinements again around a best frame found on its window's edge
ANCHOR_KEEP = 0.02  # "anchor": share of the index the anchor pose's fine pass keeps (its proposals)
KEEP_OTHER = 0.3  # "anchor": share of those snapshots the other poses' coarse pass keeps
_KEY = 1.0e6  # clip key spacing in seconds (longer clips than 11 days do not exist)


class MultiPoseError(ValueError):
    """A multi-pose query that cannot be run (no poses, missing times)."""


@dataclass(frozen=True)
class PoseItem:
    """One pose of a multi-pose query.

    Attributes
    ----------
    query : Pose2D or Query
    time : float  seconds (relative; only differences matter)
    motion, rotation : tuples of MotionCurve / RotationCurve
    """

    query: object
    time: float
    motion: tuple = ()
    rotation: tuple = ()


@dataclass(frozen=True)
class MultiMatches:
    """Ranked multi-pose results (best first).

    Attributes
    ----------
    matches : Matches
        The anchor of each result: the frame, camera and swap where the FIRST pose matched,
        with the combined score S (Eq. 6).
    pose_frame : int array [K, R]
        Matched frame of every pose (-1 where none was found in the clip).
    pose_time : float array [K, R]
        Those frames in seconds.
    pose_score : float array [K, R]
        S_i at that frame (before the time weight).
    weight : float array [K, R]
        The time weight G of that frame.
    """

    matches: M.Matches
    pose_frame: np.ndarray
    pose_time: np.ndarray
    pose_score: np.ndarray
    weight: np.ndarray

    def __len__(self) -> int:
        return len(self.matches)

    def records(self) -> list[dict]:
        """``sketchanim.matches/1`` results with an added ``poses`` list (frame, time, score, weight)."""
        out = self.matches.records()
        for i, r in enumerate(out):
            r["poses"] = [{"frame": int(self.pose_frame[i, k]), "time": float(self.pose_time[i, k]),
                           "score": float(self.pose_score[i, k]), "weight": float(self.weight[i, k])}
                          for k in range(self.pose_frame.shape[1])]
        return out


def gaussian(dt, sigma: float = SIGMA_S):
    """Eq. 6 time weight ``exp(-dt^2 / (2 sigma^2))`` (1 on time)."""
    dt = np.asarray(dt, np.float64)
    return np.exp(-0.5 * (dt / sigma) ** 2)


def _anchor_scores(keys_i: np.ndarray, scores_i: np.ndarray, anchors: np.ndarray, d: float,
                   sigma: float) -> np.ndarray:
    """max_t S_i(t) G(t - (T + d)) over sorted candidate keys ``keys_i`` for anchor keys
    ``anchors`` (0 where none is within REACH sigma, or all scores are below 0)."""
    want = np.asarray(anchors, np.float64) + d
    reach = REACH * sigma
    lo = np.searchsorted(keys_i, want - reach, "left")
    hi = np.searchsorted(keys_i, want + reach, "right")
    return _best_weighted(np.asarray(keys_i, np.float64), np.asarray(scores_i, np.float64), want, lo, hi,
                          0.5 / sigma ** 2)


@njit(cache=True, nogil=True)
def _best_weighted(keys, scores, want, lo, hi, k):
    """``out[a] = max(0, max_{lo[a] <= p < hi[a]} scores[p] exp(-k (keys[p] - want[a])^2))``.

    A loop, not numpy: each anchor's range holds about 30 keys, and numpy's flat expansion of
    them with its temporaries made :func:`_anchor_scores` 0.31 ms a call (now 0.20, most of it
    the searches); a key whose score is below the best so far cannot win (G <= 1) and skips
    its exp.
    """
    out = np.zeros(want.shape[0])
    for a in range(want.shape[0]):
        m = 0.0
        for p in range(lo[a], hi[a]):
            s = scores[p]
            if s > m:
                dt = keys[p] - want[a]
                v = s * math.exp(-k * dt * dt)
                if v > m:
                    m = v
        out[a] = m
    return out


_TIMELINES: "weakref.WeakKeyDictionary[M.SnapshotIndex, tuple]" = weakref.WeakKeyDictionary()


def _timeline(index: M.SnapshotIndex, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The index's snapshots thinned to the first of every ``dt`` seconds of each clip.

    Returns
    -------
    keys : float array [m]
        ``clip_id * _KEY + time``, increasing.
    ids : int array [m]
        Their snapshot indices.

    Cached per index (it is built once per library load; the window queries it on every stroke).
    """
    hit = _TIMELINES.get(index)
    if hit is not None and hit[0] == dt:
        return hit[1], hit[2]
    keys = index.clip_ids * _KEY + index.times
    order = np.argsort(keys, kind="stable")
    c = index.clip_ids[order]
    b = np.floor(index.times[order] / dt)
    first = np.ones(len(order), bool)
    first[1:] = (c[1:] != c[:-1]) | (b[1:] != b[:-1])
    ids = order[first]
    out = (np.ascontiguousarray(keys[ids]), ids)
    _TIMELINES[index] = (dt, *out)
    return out


def _sub_index(index: M.SnapshotIndex, ids: np.ndarray) -> M.SnapshotIndex:
    """The snapshots ``ids`` of an index as an index of their own (vectors and start-view codes
    gathered, so :func:`match.score_all` runs its usual staged search on them)."""
    ids = np.asarray(ids, np.int64)
    vec = M.gather_blocks(index.vectors, ids)
    codes = None if index.codes is None else M.gather_blocks(index.codes, ids)
    return M.SnapshotIndex(vec, len(ids), index.clip_ids[ids], index.frames[ids], index.times[ids], codes,
                           index.code_views)


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Sorted unique integers of the half-open ranges ``[lo_k, hi_k)`` (non-negative).

    The ranges overlap a lot (anchors a frame apart); counting starts minus ends and keeping
    where the running sum is positive avoids expanding them and sorting (0.6 -> 0.15 ms a call in
    bench/multipose.py).
    """
    lo, hi = np.asarray(lo, np.int64), np.asarray(hi, np.int64)
    some = hi > lo
    if not some.any():
        return np.zeros(0, np.int64)
    lo, hi = lo[some], hi[some]
    m = int(hi.max()) + 1
    return np.flatnonzero(np.cumsum(np.bincount(lo, minlength=m) - np.bincount(hi, minlength=m)) > 0)


def _best_in_window(keys: np.ndarray, scores: np.ndarray, want: float, sigma: float):
    """(max_t S(t) G(t - want), that t's key or nan) over sorted keys within REACH sigma."""
    reach = REACH * sigma
    lo = np.searchsorted(keys, want - reach, "left")
    hi = np.searchsorted(keys, want + reach, "right")
    if hi <= lo:
        return 0.0, np.nan
    v = scores[lo:hi] * gaussian(keys[lo:hi] - want, sigma)
    b = int(np.argmax(v))
    return float(v[b]), float(keys[lo + b])


def _anchor_stage(index, qs, d, sigma, top_k, plan, n_candidates, suppress_s):
    """The ``"anchor"`` strategy's anchors: (a_clip [A], a_time [A] (pose-0 times), spans [R][A])."""
    R = len(qs)
    a = int(np.argmax([q.weight_sum for q in qs]))  # the most complete sketch (first on ties)
    da = d - d[a]
    c = M.score_all(index, qs[a], plan, min_keep=max(plan.min_keep, n_candidates),
                    keep_fraction=max(plan.keep_fraction, ANCHOR_KEEP))
    ka = index.clip_ids[c.snapshot] * _KEY + index.times[c.snapshot]
    o = np.argsort(ka, kind="stable")
    keys = {a: ka[o]}
    vals = {a: c.score[o]}
    # anchor proposals: the anchor pose's candidates, one per SAMPLE_DT of a clip (its best)
    cell = index.clip_ids[c.snapshot] * np.int64(2 ** 31) + np.floor(index.times[c.snapshot] / SAMPLE_DT).astype(np.int64)
    prop = ka[np.sort(np.unique(cell, return_index=True)[1])]
    tl_keys, tl_ids = _timeline(index, SAMPLE_DT)
    near = NEAR * sigma
    for i in range(R):
        if i == a:
            continue
        # the other poses: the staged search on the (thinned) snapshots where anchors expect them
        want = prop + da[i]
        pos = _ranges(np.searchsorted(tl_keys, want - near, "left"), np.searchsorted(tl_keys, want + near, "right"))
        keys[i], vals[i] = np.zeros(0), np.zeros(0)
        if len(pos) == 0:
            continue
        sub = _sub_index(index, tl_ids[pos])
        with serial_below(sub.n):
            ci = M.score_all(sub, qs[i], plan, keep_fraction=KEEP_OTHER, min_keep=min(plan.min_keep, sub.n))
        o = np.sort(ci.snapshot)  # sub positions follow tl_keys' order
        keys[i] = tl_keys[pos[o]]
        sc = np.empty(sub.n)
        sc[ci.snapshot] = ci.score
        vals[i] = sc[o]
    tot = sum(_anchor_scores(keys[i], vals[i], prop, da[i], sigma) for i in range(R)) / R
    a_clip = np.floor(prop / _KEY + 0.5).astype(np.int64)
    order = np.lexsort((prop, -tot))
    pick = M.suppress(a_clip, prop - a_clip * _KEY, order, 2 * top_k, suppress_s)
    A, a_clip = prop[pick], a_clip[pick]
    # each anchor moved (by up to sigma) to the best S(T) its sampled scores give: proposals sit
    # on the anchor pose's snapshots, which may lie a few tenths of a second from where it is best
    shifts = np.linspace(-sigma, sigma, 2 * int(np.ceil(sigma * REFINE_RATE)) + 1)
    if len(A):
        T = (A[:, None] + shifts[None, :]).ravel()  # every anchor's shifts, in one pass per pose
        tot = sum(_anchor_scores(keys[i], vals[i], T, da[i], sigma) for i in range(R)).reshape(len(A), -1)
        A = A + shifts[np.argmax(tot, axis=1)]
    spans = []
    for i in range(R):
        row = []
        for T, cl in zip(A, a_clip):
            want = T + da[i]
            lo, hi = want - REFINE_HALF, want + REFINE_HALF
            v, k = _best_in_window(keys[i], vals[i], want, sigma)
            if v > 0:
                # and from the sampled snapshot before the best one to the one after (its best
                # frame lies between them), within the clip
                j = int(np.searchsorted(tl_keys, k, "left"))
                nxt = j + 1 if j < len(tl_keys) and tl_keys[j] == k else j
                prev = tl_keys[j - 1] if j > 0 else -np.inf
                after = tl_keys[nxt] if nxt < len(tl_keys) else np.inf
                lo = min(lo, k - REFINE_HALF, prev if k - prev < 1.0 else lo)
                hi = max(hi, k + REFINE_HALF, after if after - k < 1.0 else hi)
            row.append((lo - cl * _KEY, hi - cl * _KEY))
        spans.append(row)
    return a_clip, A - a_clip * _KEY - d[a], spans


def _every_pose_stage(index, qs, d, sigma, top_k, plan, n_candidates, suppress_s):
    """The ``"every_pose"`` strategy's anchors: every pose searched over the whole index."""
    R = len(qs)
    keys, scores = [], []
    for q in qs:
        c = M.score_all(index, q, plan, min_keep=max(plan.min_keep, n_candidates))
        k = index.clip_ids[c.snapshot] * _KEY + index.times[c.snapshot]
        o = np.argsort(k, kind="stable")
        keys.append(k[o])
        scores.append(c.score[o])
    anchors = np.unique(np.concatenate([keys[i] - d[i] for i in range(R)]))
    total = np.zeros(len(anchors))
    for i in range(R):
        total += _anchor_scores(keys[i], scores[i], anchors, d[i], sigma)
    total /= R
    a_clip = np.floor(anchors / _KEY + 0.5).astype(np.int64)  # anchor times may be negative
    a_time = anchors - a_clip * _KEY
    order = np.lexsort((anchors, -total))
    pick = M.suppress(a_clip, a_time, order, 2 * top_k, suppress_s)
    a_clip, a_time = a_clip[pick], a_time[pick]
    w = (REACH + 1.0) * sigma
    spans = [[(t + d[i] - w, t + d[i] + w) for t in a_time] for i in range(R)]
    return a_clip, a_time, spans


def _refine(qs, d, a_clip, a_time, spans, world, fps, sigma, plan):
    """Full-rate rescoring of anchors: every pose on the frames of its span (seconds, per anchor),
    the anchor moved by up to sigma to the best S(T). Updates ``a_time`` in place; returns
    (frame, time, score, weight, az, el, swap, on_edge) arrays [A, R]."""
    R = len(qs)
    A = len(a_clip)
    pf = np.full((A, R), -1, np.int64)
    pt = np.zeros((A, R))
    psc = np.zeros((A, R))
    pw = np.zeros((A, R))
    pa, pe, pswp = np.zeros((A, R)), np.zeros((A, R)), np.zeros((A, R), np.int64)
    edge = np.zeros((A, R), bool)
    stepc, endc = [], []
    reach = REACH * sigma
    # the anchor itself moves by up to ``sigma`` (coarse anchors sit on sparse snapshots)
    shifts = np.linspace(-sigma, sigma, 2 * int(np.ceil(sigma * REFINE_RATE)) + 1)
    scored = []  # per pose: list over anchors of (frames, rate, scores, az, el, swap)
    for i in range(R):
        wins, frs = [], []
        stepc.append([])
        endc.append([])
        for j in range(A):
            c = int(a_clip[j])
            rate = _fps_of(fps, c)
            pos = world(c)
            t_lo, t_hi = spans[i][j]
            lo = max(0, int(np.ceil(t_lo * rate)))
            hi = min(len(pos), int(np.floor(t_hi * rate)) + 1)
            step = max(1, int(round(rate / REFINE_RATE)))
            lo = -(-lo // step) * step  # on a fixed grid: equal frames of two clips are scored alike
            fr = np.arange(lo, hi, step) if hi > lo else np.zeros(0, np.int64)
            stepc[i].append(step)
            endc[i].append(hi >= len(pos) - step + 1)
            frs.append((fr, rate))
            wins.append(pos[fr])
        # one normalisation for all windows (per window it cost ~0.3 ms of numpy overhead each)
        sizes = np.cumsum([len(x) for x in wins])[:-1]
        allw = np.concatenate(wins) if sum(len(x) for x in wins) else np.zeros((0, 18, 3), np.float32)
        wins = np.split(body_frames(allw, 0, len(allw)), sizes) if len(allw) else wins
        scored.append([(fr, rate, *s) for (fr, rate), s in zip(frs, score_windows(qs[i], wins, plan))])
    for j in range(A):
        # S(T) for every shifted anchor: sum_i max_t S_i(t) G(t - (T + d_i))
        tot = np.zeros(len(shifts))
        best = []
        for i in range(R):
            fr, rate, s2, a2, e2, w2 = scored[i][j]
            if len(fr) == 0:
                best.append(None)
                continue
            want = a_time[j] + shifts + d[i]  # [nT]
            g = gaussian(fr[None, :] / rate - want[:, None], sigma)  # [nT, nF]
            v = s2[None, :] * g
            v[np.abs(fr[None, :] / rate - want[:, None]) > reach] = 0.0
            b = np.argmax(v, axis=1)
            tot += v[np.arange(len(shifts)), b]
            best.append((b, g))
        k = int(np.argmax(tot))
        a_time[j] = a_time[j] + shifts[k]
        for i in range(R):
            if best[i] is None:
                continue
            fr, rate, s2, a2, e2, w2 = scored[i][j]
            b, g = best[i][0][k], best[i][1][k]
            if s2[b] * g[b] <= 0:
                continue
            pf[j, i], pt[j, i], psc[j, i], pw[j, i] = fr[b], fr[b] / rate, s2[b], g[b]
            pa[j, i], pe[j, i], pswp[j, i] = a2[b], e2[b], w2[b]
            # the best frame on an edge of the span that is not an end of the clip
            edge[j, i] = (b == 0 and fr[0] >= stepc[i][j]) or (b == len(fr) - 1 and not endc[i][j])
    return pf, pt, psc, pw, pa, pe, pswp, edge


STRATEGIES = {"anchor": _anchor_stage, "every_pose": _every_pose_stage}


def search_multipose(index: M.SnapshotIndex, poses, top_k: int = 10, *, world: WorldSource,
                     fps, sigma: float = SIGMA_S, w: float = DEFAULT_W, n_candidates: int = 256,
                     suppress_s: float = 1.0, plan: M.SearchPlan | None = None,
                     strategy: str = "anchor") -> MultiMatches:
    """Rank (clip, anchor time) pairs for several timed poses (Eq. 6, see the module docstring).

    Parameters
    ----------
    index : SnapshotIndex
    poses : sequence of PoseItem
        The first is the anchor pose; times are seconds (``d_i = t_i - t_1``).
    top_k : int
    world : callable clip_id -> world positions [F, 18, 3] (metres, Y up)
    fps : callable clip_id -> float, or float
    sigma : float
        Gaussian time weight (seconds).
    w : float
        Eq. 5 curve weight for poses with curves.
    n_candidates : int
        Candidates per fully searched pose (at least; the search plan's kept fraction decides).
    strategy : {"anchor", "every_pose"}
        ``"anchor"``: one pose searched over the whole index, the others only where its
        candidates expect them; ``"every_pose"``: every pose over the whole index (R times the
        cost; the reference).
    """
    poses = list(poses)
    if not poses:
        raise MultiPoseError("a multi-pose query needs at least one pose")
    if strategy not in STRATEGIES:
        raise MultiPoseError(f"unknown multi-pose strategy {strategy!r} ({', '.join(STRATEGIES)})")
    R = len(poses)
    plan = M.DEFAULT_PLAN if plan is None else plan
    qs = [p.query if isinstance(p.query, M.Query) else M.prepare_query(p.query) for p in poses]
    d = np.array([float(p.time) - float(poses[0].time) for p in poses])
    a_clip, a_time, spans = STRATEGIES[strategy](index, qs, d, sigma, top_k, plan, n_candidates, suppress_s)
    # full-rate refinement of every pose's window; an anchor whose best frame of some pose lies on
    # its window's edge (the anchor strategy's windows are short) is refined again around it
    pf, pt, psc, pw, pa, pe, pswp, edge = _refine(qs, d, a_clip, a_time, spans, world, fps, sigma, plan)
    for _ in range(EXTEND_ROUNDS if strategy == "anchor" else 0):
        redo = np.flatnonzero(edge.any(axis=1))
        if len(redo) == 0:
            break
        sub_spans = [[(min(spans[i][j][0], c - REFINE_HALF), max(spans[i][j][1], c + REFINE_HALF))
                      for j, c in zip(redo, np.where(pf[redo, i] >= 0, pt[redo, i], a_time[redo] + d[i]))]
                     for i in range(R)]
        t_sub = a_time[redo].copy()
        out = _refine(qs, d, a_clip[redo], t_sub, sub_spans, world, fps, sigma, plan)
        for arr, new in zip((pf, pt, psc, pw, pa, pe, pswp, edge), out):
            arr[redo] = new
        a_time[redo] = t_sub
        for i in range(R):
            for k, j in enumerate(redo):
                spans[i][j] = sub_spans[i][k]
    # curves at each pose's chosen frame
    A = len(a_clip)
    for i, p in enumerate(poses):
        if not (p.motion or p.rotation) or w == 0:
            continue
        for j in range(A):
            if pf[j, i] < 0:
                continue
            c = int(a_clip[j])
            m = candidate_curve_scores(p.motion, p.rotation, world(c), pf[j, i], _fps_of(fps, c),
                                       pa[j, i], pe[j, i], pswp[j, i])
            psc[j, i] = cv.combine(psc[j, i], m, w)
    S = (psc * pw).sum(axis=1) / R
    t0 = np.where(pf[:, 0] >= 0, pt[:, 0], a_time)
    order = np.lexsort((pf[:, 0], a_clip, -S))
    keep = M.suppress(a_clip, t0, order, top_k, suppress_s)
    rates = np.array([_fps_of(fps, int(c)) for c in a_clip[keep]]) if len(keep) else np.zeros(0)
    f0 = np.where(pf[keep, 0] >= 0, pf[keep, 0], np.round(a_time[keep] * rates).astype(np.int64))
    azd, eld = camera_deg(pa[keep, 0], pe[keep, 0])
    matches = M.Matches(np.full(len(keep), -1, np.int64), a_clip[keep], f0, f0 / np.maximum(rates, 1e-9),
                        S[keep], azd, eld, pswp[keep, 0])
    return MultiMatches(matches, pf[keep], pt[keep], psc[keep], pw[keep])
