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

Stages: (1) every pose's :func:`match.score_all` candidates (snapshots, sparse in time); every
candidate of any pose proposes an anchor ``T = t - d_i``; anchors are scored with the formula over
the snapshots; (2) the best anchors, one per clip neighbourhood, are rescored on the full-rate
frames (every ``1/REFINE_RATE`` s) of each pose's window ``T + d_i +- 4 sigma``, the anchor
itself moved by up to ``sigma`` to the best ``S(T)``; (3) curves of
each pose are scored at its chosen frame, and the results sorted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import curves as cv
from . import match as M
from .rerank import DEFAULT_W, WorldSource, _fps_of, body_frames, camera_deg, candidate_curve_scores, score_windows

SIGMA_S = 0.3
REACH = 3.0  # poses are looked for within REACH * sigma of their expected time
REFINE_RATE = 60.0  # full-rate refinement samples per second (at most)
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
    """max_t S_i(t) G(t - (T + d)) over sorted candidate keys ``keys_i`` for anchor keys ``anchors``."""
    want = anchors + d
    reach = REACH * sigma
    lo = np.searchsorted(keys_i, want - reach, "left")
    hi = np.searchsorted(keys_i, want + reach, "right")
    out = np.zeros(len(anchors))
    # the ranges are short (a few snapshots): expand them into one flat gather
    n = hi - lo
    if n.sum() == 0:
        return out
    rep = np.repeat(np.arange(len(anchors)), n)
    pos = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + np.repeat(lo, n)
    val = scores_i[pos] * gaussian(keys_i[pos] - want[rep], sigma)
    np.maximum.at(out, rep, val)
    return out


def search_multipose(index: M.SnapshotIndex, poses, top_k: int = 10, *, world: WorldSource,
                     fps, sigma: float = SIGMA_S, w: float = DEFAULT_W, n_candidates: int = 256,
                     suppress_s: float = 1.0, plan: M.SearchPlan | None = None) -> MultiMatches:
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
        Candidates per pose from the pose search (proposed anchors and coarse scores).
    """
    poses = list(poses)
    if not poses:
        raise MultiPoseError("a multi-pose query needs at least one pose")
    R = len(poses)
    plan = M.DEFAULT_PLAN if plan is None else plan
    qs = [p.query if isinstance(p.query, M.Query) else M.prepare_query(p.query) for p in poses]
    d = np.array([float(p.time) - float(poses[0].time) for p in poses])
    # (1) per-pose candidates on the snapshot time axis, keyed by clip and time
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
    # (2) full-rate refinement of every pose's window
    A = len(pick)
    pf = np.full((A, R), -1, np.int64)
    pt = np.zeros((A, R))
    psc = np.zeros((A, R))
    pw = np.zeros((A, R))
    pa, pe, pswp = np.zeros((A, R)), np.zeros((A, R)), np.zeros((A, R), np.int64)
    reach = REACH * sigma
    # the anchor itself moves by up to ``sigma`` (coarse anchors sit on sparse snapshots)
    shifts = np.linspace(-sigma, sigma, 2 * int(np.ceil(sigma * REFINE_RATE)) + 1)
    scored = []  # per pose: list over anchors of (frames, rate, scores, az, el, swap)
    for i in range(R):
        spans, wins = [], []
        for j in range(A):
            c = int(a_clip[j])
            rate = _fps_of(fps, c)
            pos = world(c)
            want = a_time[j] + d[i]
            lo = max(0, int(np.ceil((want - reach - sigma) * rate)))
            hi = min(len(pos), int(np.floor((want + reach + sigma) * rate)) + 1)
            step = max(1, int(round(rate / REFINE_RATE)))
            fr = np.arange(lo, hi, step) if hi > lo else np.zeros(0, np.int64)
            spans.append((fr, rate))
            wins.append(np.zeros((0, 18, 3), np.float32) if len(fr) == 0 else body_frames(pos[fr], 0, len(fr)))
        scored.append([(fr, rate, *sc) for (fr, rate), sc in zip(spans, score_windows(qs[i], wins, plan))])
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
    # (3) curves at each pose's chosen frame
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
