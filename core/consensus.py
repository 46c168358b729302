"""Choosing the results shown among near-tied matches: the pose the scores agree on.

With a noisy sketch the best-scoring frame is often not the drawn pose: many frames of the
library score within a few thousandths of each other (at 5 % joint jitter the median gap
between the first two results is 0.003 of S_p), and which of them comes first is decided by
the noise. What the person sees is the 3D pose, so the first result should be the pose that
most of the high-scoring candidates agree on, not the single highest score.

:func:`select` treats the scores of the candidates as a posterior over which candidate is the
drawn pose, ``w_j = exp((S_j - S_max) / tau)``, and picks results greedily to maximise the
expected coverage ``sum_j w_j [some chosen result lies within radius of j]`` (the probability
that a shown result is the drawn pose up to ``radius``). The first pick is the minimum Bayes
risk choice (the candidate with the most weight within ``radius``); later picks prefer poses
not yet covered, so the results grid does not spend its slots on one reading of an ambiguous
sketch. When every candidate is covered the rest follow in score order. A candidate's own
weight counts ``1 + self_weight`` times, so with a clean sketch (the top score dominates the
weights) the exact frame stays first.

Measured with ``bench/robustness.py`` (cmu-iclone library through Library.query, 300 held-out
queries per level, seed 1, test split): alone (``--consensus``, 20 refined results) pose hit@1
at 5 % jitter 0.630 -> 0.677, pose hit@10 0.963 -> 0.970; on top of the joint fit
(``--recommended --consensus``, :mod:`sketchanim.core.joint_fit`) 0.807 -> 0.827 and pose hit@10
0.980 -> 0.987. ``tau``, ``radius`` and ``self_weight`` were chosen on a disjoint tuning split.
The price: results are no longer in score order, and take hit@10 falls (5 %: 0.66 -> 0.53)
because near-duplicate poses of other takes give way to other readings of the sketch.

Pure numpy, no dependence on the matcher: the caller passes the candidates' scores and 3D poses.
"""

from __future__ import annotations

import numpy as np

from .skeleton import MIRROR_INDEX

DEFAULT_TAU = 0.004
"""Score temperature (units of S_p): candidates this much below the best weigh 1/e as much."""
DEFAULT_RADIUS = 0.04
"""Poses closer than this (mean joint distance, units of stature) count as the same pose."""
DEFAULT_SELF_WEIGHT = 1.0
"""Extra weight of a candidate's own (uncovered) score weight in its gain: with a clean sketch the
exact frame (weight 1, every other candidate ~0) then stays first instead of a neighbour within
``radius`` that covers it too (with 0, take hit@1 at 0 % jitter fell from 0.84 to 0.53 while
pose hit stayed; chosen on the tuning split, where 0 and 1 gave the same pose hit at 5 %)."""


def turned_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean joint distance of body-frame poses ``a`` to ``b`` (arrays [..., 18, 3] that broadcast)
    after centring the pelvis and the best turn of ``a`` about the vertical (+Y), mirror
    (left/right swap) allowed: the pose hit criterion of issue 4 (units of stature; the best turn
    is the one aligning the horizontal components in least squares, symmetric up to rounding)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    if a.shape[-2:] != (len(MIRROR_INDEX), 3) or b.shape[-2:] != (len(MIRROR_INDEX), 3):
        raise ValueError(f"poses must have shape (..., {len(MIRROR_INDEX)}, 3), got {a.shape} and {b.shape}")
    a = a - a[..., :1, :]
    b = b - b[..., :1, :]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    best = None
    for mirrored in (False, True):
        x = a[..., MIRROR_INDEX, :] * np.array([-1.0, 1.0, 1.0]) if mirrored else a
        ax, ay, az = x[..., 0], x[..., 1], x[..., 2]
        t = np.arctan2((az * bx - ax * bz).sum(-1), (ax * bx + az * bz).sum(-1))[..., None]
        c, s = np.cos(t), np.sin(t)
        rx, rz = ax * c + az * s, -ax * s + az * c
        d = np.sqrt((rx - bx) ** 2 + (ay - by) ** 2 + (rz - bz) ** 2).mean(-1)
        best = d if best is None else np.minimum(best, d)
    return best


def pose_distances(poses: np.ndarray) -> np.ndarray:
    """Pairwise :func:`turned_distance` of body-frame poses.

    Parameters
    ----------
    poses : float array [K, 18, 3]
        Body-frame joint positions (stature 1).

    Returns
    -------
    float array [K, K]
        ``D[a, b]``: distance of pose ``a`` turned onto pose ``b`` (units of stature).
    """
    p = np.asarray(poses, np.float64)
    if p.ndim != 3 or p.shape[1:] != (len(MIRROR_INDEX), 3):
        raise ValueError(f"poses must have shape (K, {len(MIRROR_INDEX)}, 3), got {p.shape}")
    return turned_distance(p[:, None], p[None, :])


def select(scores: np.ndarray, distances: np.ndarray, k: int, *, tau: float = DEFAULT_TAU,
           radius: float = DEFAULT_RADIUS, self_weight: float = DEFAULT_SELF_WEIGHT) -> np.ndarray:
    """Order in which to show candidates: greedy maximum expected coverage (see the module).

    Parameters
    ----------
    scores : float array [K]
        Candidate scores S_p (higher is better), in any order.
    distances : float array [K, K]
        Pairwise pose distances (:func:`pose_distances`).
    k : int
        Number of results wanted.
    tau : float
        Score temperature (> 0).
    radius : float
        Same-pose radius (> 0).
    self_weight : float
        Extra weight (>= 0) of a candidate's own weight in its gain (:data:`DEFAULT_SELF_WEIGHT`).

    Returns
    -------
    int array [min(k, K)]
        Positions into ``scores``, best first.

    Raises
    ------
    ValueError
        Mismatched shapes, non-finite scores, or a non-positive ``tau`` / ``radius``.
    """
    s = np.asarray(scores, np.float64)
    dist = np.asarray(distances, np.float64)
    n = len(s)
    if s.ndim != 1 or dist.shape != (n, n):
        raise ValueError(f"scores [K] and distances [K, K] expected, got {s.shape} and {dist.shape}")
    if not np.all(np.isfinite(s)):
        raise ValueError("scores must be finite")
    if not (tau > 0 and radius > 0 and self_weight >= 0):
        raise ValueError(f"tau and radius must be positive and self_weight >= 0, got {tau}, {radius}, {self_weight}")
    k = min(int(k), n)
    if k <= 0:
        return np.zeros(0, np.int64)
    by_score = np.lexsort((np.arange(n), -s))  # stable: ties keep the given order
    rank = np.empty(n, np.int64)
    rank[by_score] = np.arange(n)
    w = np.exp((s - s.max()) / tau)
    near = dist <= radius
    near |= near.T  # the turn makes distances symmetric only up to rounding
    np.fill_diagonal(near, True)
    uncovered = np.ones(n)
    chosen = np.zeros(n, bool)
    order = []
    for _ in range(k):
        gain = near.astype(np.float64) @ (w * uncovered) + self_weight * w * uncovered
        gain[chosen] = -np.inf
        top = gain.max()
        # among equal gains (e.g. nothing left to cover) the better-scored candidate wins
        cand = np.nonzero(gain >= top - 1e-12 * max(1.0, abs(top)))[0]
        pick = int(cand[np.argmin(rank[cand])])
        order.append(pick)
        chosen[pick] = True
        uncovered[near[pick]] = 0.0
    return np.array(order, np.int64)
