"""The expected-hit ranking of a query's pooled candidates (minimum Bayes risk).

Under a loose drawing the single best-fitting candidate is often a stray pose, while the true
pose sits among many candidates that all fit nearly as well. Each pooled candidate ``k`` is
read as a guess at the drawn pose with a posterior weight from its joint-fit score ``S_k``,

    w_k = exp((S_k - S_best) / tau),   tau = TAU_SLOPE x (1 - S_best),

so the looser the drawing looks (the lower its best score), the flatter the weights. Where the
drawing is loose the joint residual ``r_k`` (where the drawn joints land) takes over as the
likelihood, its noise scaled by the smallest pooled residual ``r_min``:

    log w_k = (1 - m) (S_k - S_best) / tau - m (r_k^2 - r_min^2) / (2 RESID_C r_min^2),

``m`` rising from 0 at looseness (1 - S_best) :data:`MIX_START` to :data:`MIX_MAX` at :data:`MIX_FULL`
(without residuals, m = 0). The expected hit of a candidate ``c`` is the weight of the
candidates within the pose radius of it,

    E_c = sum_k w_k K(d_ck),   K(d) = [d <= RADIUS],

``d`` the pose distance of :func:`sketchanim.core.consensus.turned_distance` (mean joint distance
after the best turn about the vertical, mirror allowed; units of stature): the probability that
``c`` is a pose hit if the truth is one of the candidates, drawn with those weights. The results
are then picked greedily: each next one is the candidate adding the most weight not already
within the radius of a picked one (near ties, within ``SLACK`` of the largest gain, to the better
fit), so the first ten are distinct answers covering the most posterior mass. Only the ``POOL``
best-fitting candidates take part; the rest, and candidates that add nothing, follow in fit order.

A drawing that fits well (``1 - S_best`` below ``GATE``) keeps the fit order: an exact drawing's
own frame scores about 1 and must come first.

Pure numpy. The module settings are the defaults of :func:`rank` (chosen on the tune split of
``bench/joint_scoring.py evaluate``: bench/README.md, "Expected-hit ranking" and "A posterior
from the joint residual"). The shown score of
a result is its fit score capped by the one above it (:func:`shown_scores`): the results stay
sorted by score.
"""

from __future__ import annotations

import numpy as np

from .skeleton import MIRROR_INDEX

__all__ = ["DEDUP", "GATE", "KERNEL", "MIX_FULL", "MIX_MAX", "MIX_START", "ON", "POOL", "RADIUS", "RADIUS_SLOPE",
           "RESID_C", "RESID_LOSS", "SLACK", "TAU0", "TAU_MIN", "TAU_SLOPE", "expected_hits", "loose", "pair_distances",
           "posterior_weights", "rank", "rerank", "shown_scores"]

ON = True
"""Whether :func:`sketchanim.core.match.staged_search.search` orders its results by :func:`rank`
(False: by the joint-fit score alone)."""

RADIUS = 0.04
"""Pose radius of the expected hit (units of stature): the bench's pose hit radius."""

KERNEL = "box"
"""``box``: K(d) = [d <= RADIUS]; ``gauss``: K(d) = exp(-(d / RADIUS)^2 / 2)."""

TAU_SLOPE = 0.1
"""tau = TAU_SLOPE x (1 - S_best): the weights' temperature grows with how loose the drawing looks."""

TAU0 = 0.0
"""Temperature at a drawing scoring 1: tau = TAU0 + TAU_SLOPE x (1 - S_best)."""

TAU_MIN = 1e-4
"""Smallest temperature (a drawing scoring 1 has weight on its best candidate only)."""

GATE = 0.08
"""Below this looseness (1 - S_best) the fit order is kept."""

POOL = 40
"""Only the POOL best-scored candidates take part (the rest follow in score order): a weaker
candidate's weight is negligible, and the pose distances cost O(POOL^2)."""

SLACK = 0.1
"""Each pick is the best-scored candidate whose gain is within this fraction of the largest gain
(0: the largest gain, ties to the better score)."""

RADIUS_SLOPE = 0.0
"""radius = RADIUS + RADIUS_SLOPE x (1 - S_best - GATE) for a loose drawing: a wider radius where the
drawing singles out its pose less."""

MIX_MAX = 1.0
"""Largest share of the joint-residual likelihood in the posterior (0: the score alone). The
log-weight of candidate k is ``(1 - m) (S_k - S_best) / tau + m l_k`` with ``l_k`` of
:data:`RESID_LOSS` and ``m = MIX_MAX x clip((1 - S_best - MIX_START) / (MIX_FULL - MIX_START), 0, 1)``."""

MIX_START = 0.1
"""Looseness (1 - S_best) below which the residual has no share."""

MIX_FULL = 0.15
"""Looseness at which the residual's share reaches :data:`MIX_MAX`."""

RESID_LOSS = "gauss"
"""The residual likelihood, noise scaled by the smallest pooled residual r_min:
``gauss``: l_k = -(r_k^2 - r_min^2) / (2 RESID_C r_min^2); ``linear``: l_k = -(r_k - r_min) / (RESID_C r_min)."""

RESID_C = 0.1
"""Width of the residual likelihood, relative to r_min (:data:`RESID_LOSS`)."""

DEDUP = 0.0
"""Each candidate's weight is divided by the number of candidates within this distance of it
(0: off), so a pose the library holds many times over (one take in several formats) counts once."""


def loose(scores, gate: float | None = None) -> bool:
    """Whether a drawing fits loosely: ``1 - S_best >= gate`` (default :data:`GATE`) for its hits'
    fit scores ``scores`` [K] (False without hits). Only then are the hits put in expected-hit
    order (:func:`rank`) and their cameras refitted (:mod:`.camera_refit`)."""
    s = np.asarray(scores, np.float64)
    return bool(s.size) and 1.0 - float(s.max()) >= (GATE if gate is None else gate)


def posterior_weights(scores, tau_slope: float | None = None, tau0: float | None = None, *, resid=None,
                      mix_max: float | None = None, resid_c: float | None = None) -> np.ndarray:
    """Posterior weights of candidates from their fit scores (and joint residuals).

    Parameters
    ----------
    scores : float array [K]
        Joint-fit scores in [0, 1], higher is better.
    tau_slope, tau0 : float, optional
        Default :data:`TAU_SLOPE`, :data:`TAU0`.
    resid : float array [K], optional
        The candidates' joint residuals (:func:`sketchanim.core.joint_fit.residuals`, of the camera
        their score is of; non-finite: no weight from the residual). None: the score alone.
    mix_max, resid_c : float, optional
        Default :data:`MIX_MAX`, :data:`RESID_C`.

    Returns
    -------
    float array [K]
        ``exp((1 - m) (S_k - S_best) / tau + m l_k)`` divided by its largest value (1 for the best
        score when m = 0); tau = tau0 + tau_slope x (1 - S_best), at least :data:`TAU_MIN`; m and
        l_k of :data:`MIX_MAX` (0 without ``resid``).
    """
    s = np.asarray(scores, np.float64)
    if s.size == 0:
        return s.copy()
    best = float(s.max())
    slope = TAU_SLOPE if tau_slope is None else float(tau_slope)
    tau = max(TAU_MIN, (TAU0 if tau0 is None else float(tau0)) + slope * (1.0 - best))
    logw = (s - best) / tau
    mix = _mix(1.0 - best, MIX_MAX if mix_max is None else float(mix_max)) if resid is not None else 0.0
    if mix > 0:
        r = np.asarray(resid, np.float64)
        ok = np.isfinite(r)
        if ok.any():
            r_min = max(float(r[ok].min()), 1e-9)
            c = max(1e-9, RESID_C if resid_c is None else float(resid_c))
            if RESID_LOSS == "gauss":
                lk = -(r * r - r_min * r_min) / (2.0 * c * r_min * r_min)
            elif RESID_LOSS == "linear":
                lk = -(r - r_min) / (c * r_min)
            else:
                raise ValueError(f"expected_hits: unknown RESID_LOSS {RESID_LOSS!r} (gauss, linear)")
            logw = (1.0 - mix) * logw + mix * np.where(ok, lk, -np.inf)
    return np.exp(logw - logw.max())


def _mix(loose: float, mix_max: float) -> float:
    """The residual's share of the posterior at looseness ``loose`` (:data:`MIX_MAX`)."""
    if mix_max <= 0:
        return 0.0
    span = max(1e-9, MIX_FULL - MIX_START)
    return mix_max * float(np.clip((loose - MIX_START) / span, 0.0, 1.0))


def _kernel(distances: np.ndarray, radius: float, kernel: str) -> np.ndarray:
    d = np.asarray(distances, np.float64)
    if kernel == "box":
        return (d <= radius).astype(np.float64)
    if kernel == "gauss":
        return np.exp(-0.5 * (d / radius) ** 2)
    raise ValueError(f"expected_hits: unknown kernel {kernel!r} (box, gauss)")


def expected_hits(weights, distances, radius: float | None = None, kernel: str | None = None) -> np.ndarray:
    """Expected hit of every candidate: ``E_c = sum_k w_k K(d_ck) / sum_k w_k``.

    Parameters
    ----------
    weights : float array [K]
        Posterior weights (:func:`posterior_weights`).
    distances : float array [K, K]
        Pose distances between the candidates (units of stature;
        :func:`sketchanim.core.consensus.pose_distances`).
    radius, kernel : optional
        Default :data:`RADIUS`, :data:`KERNEL`.

    Returns
    -------
    float array [K]
        In [0, 1].
    """
    w = np.asarray(weights, np.float64)
    k = _kernel(distances, RADIUS if radius is None else radius, KERNEL if kernel is None else kernel)
    tot = w.sum()
    return k @ w / tot if tot > 0 else np.zeros(len(w))


def rank(scores, distances, top_k: int | None = None, *, radius: float | None = None, kernel: str | None = None,
         tau_slope: float | None = None, tau0: float | None = None, gate: float | None = None,
         slack: float | None = None, pool: int | None = None, resid=None) -> np.ndarray:
    """Candidates in expected-hit order (greedy coverage of the posterior).

    Parameters
    ----------
    scores : float array [K]
        Joint-fit scores in [0, 1].
    distances : float array [K, K] or [M, M]
        Pose distances between the candidates (units of stature); or between the M = min(K,
        ``pool``) best-scored ones only, in score order (ties: lower index first).
    top_k : int, optional
        Number of greedy picks (default all); the other candidates follow in score order.
    radius, kernel, tau_slope, tau0, gate, slack, pool : optional
        Default :data:`RADIUS` (widened by :data:`RADIUS_SLOPE`), :data:`KERNEL`, :data:`TAU_SLOPE`,
        :data:`TAU0`, :data:`GATE`, :data:`SLACK`, :data:`POOL`.
    resid : float array [K], optional
        The candidates' joint residuals (:func:`posterior_weights`); None: the score alone.

    Returns
    -------
    int array [K]
        A permutation of the candidates, best first. Score order (ties: lower index first) when
        the best score is within ``gate`` of 1.
    """
    s = np.asarray(scores, np.float64)
    n = len(s)
    by_score = np.lexsort((np.arange(n), -s))
    if not loose(s, gate):
        return by_score
    m = min(n, int(POOL if pool is None else pool))
    top = by_score[:m]
    d = np.asarray(distances, np.float64)
    if d.shape == (n, n):
        d = d[np.ix_(top, top)]
    elif d.shape != (m, m):
        raise ValueError(f"expected_hits.rank: distances must have shape ({n}, {n}) or ({m}, {m}), got {d.shape}")
    if radius is None:
        radius = RADIUS + RADIUS_SLOPE * max(0.0, 1.0 - float(s.max()) - (GATE if gate is None else gate))
    r = None if resid is None else np.asarray(resid, np.float64)[top]
    sub = _rank_top(s[top], d, top_k, radius, kernel, tau_slope, tau0, slack, r)
    out = top[sub]
    picked = np.zeros(n, bool)
    picked[out] = True
    return np.concatenate([out, by_score[~picked[by_score]]]).astype(np.int64)


def _rank_top(s, d, top_k, radius, kernel, tau_slope, tau0, slack, resid=None) -> np.ndarray:
    """:func:`rank` of candidates already in score order (``s`` descending), all of them."""
    n = len(s)
    by_score = np.arange(n)
    kern = _kernel(d, RADIUS if radius is None else radius, KERNEL if kernel is None else kernel)
    left = posterior_weights(s, tau_slope, tau0, resid=resid)
    if DEDUP > 0:
        left = left / (d <= DEDUP).sum(1)
    slack_ = SLACK if slack is None else float(slack)
    picked = np.zeros(n, bool)
    out: list[int] = []
    for _ in range(n if top_k is None else min(int(top_k), n)):
        gain = kern @ left
        gain[picked] = -1.0
        g = float(gain.max())
        if g <= 1e-12 * float(left.sum() + 1e-300):
            break  # nothing more to cover: the rest in score order
        # the best gain; near ties (a cluster's members covering about the same mass) to the better fit
        c = int(by_score[np.argmax(gain[by_score] >= g * (1.0 - max(slack_, 1e-9)))])
        out.append(c)
        picked[c] = True
        left = left * (1.0 - np.clip(kern[c], 0.0, 1.0))
    rest = by_score[~picked[by_score]]
    return np.concatenate([np.array(out, np.int64), rest]).astype(np.int64)


def shown_scores(scores_in_order) -> np.ndarray:
    """Scores to show for results in expected-hit order: each result's fit score, capped by the
    one shown above it, so the list stays sorted by the shown score (descending) and a result
    never shows more than its own fit.

    Parameters
    ----------
    scores_in_order : float array [K]
        The fit scores of the results, in their shown order.

    Returns
    -------
    float array [K]
        The running minimum.
    """
    s = np.asarray(scores_in_order, np.float64)
    return np.minimum.accumulate(s) if s.size else s.copy()


_MIRROR_SIGN = np.array([-1.0, 1.0, 1.0])


def pair_distances(poses) -> np.ndarray:
    """Pairwise pose distances of :func:`sketchanim.core.consensus.pose_distances` (the same
    values to rounding), computed with matrix products for the turns and one reduction per
    mirror: the ranking of every loose query needs them.

    Parameters
    ----------
    poses : float array [K, 18, 3]
        Body-frame poses (stature 1).

    Returns
    -------
    float array [K, K]
        ``D[a, b]``: mean joint distance of pose ``a`` turned (mirror allowed) onto pose ``b``.
    """
    p = np.asarray(poses, np.float64)
    p = p - p[:, :1, :]
    avg = np.full(p.shape[1], 1.0 / p.shape[1])
    bx, by, bz = p[..., 0], p[..., 1], p[..., 2]
    out = None
    for mirrored in (False, True):
        a = p[:, MIRROR_INDEX, :] * _MIRROR_SIGN if mirrored else p
        ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
        # the least-squares turn about the vertical of every a onto every b
        t = np.arctan2(az @ bx.T - ax @ bz.T, ax @ bx.T + az @ bz.T)
        c, s = np.cos(t)[..., None], np.sin(t)[..., None]
        rx = ax[:, None] * c + az[:, None] * s
        rx -= bx[None]
        rz = az[:, None] * c - ax[:, None] * s
        rz -= bz[None]
        dy = ay[:, None] - by[None]
        sq = rx * rx
        sq += dy * dy
        sq += rz * rz
        d = np.sqrt(sq, out=sq) @ avg
        out = d if out is None else np.minimum(out, d)
    return out


def rerank(scores, poses, top_k: int | None = None, *, with_support: bool = False,
           resid=None) -> tuple[np.ndarray, ...]:
    """:func:`rank` of candidates given by their body-frame poses, and the scores to show.

    Parameters
    ----------
    scores : float array [K]
        Joint-fit scores in [0, 1], in the caller's order (ties keep it).
    poses : float array [K, 18, 3]
        Body-frame poses of the candidates (stature 1).
    top_k : int, optional
        Number of greedy picks (:func:`rank`).
    with_support : bool
        Also return each candidate's support (below).
    resid : float array [K], optional
        The candidates' joint residuals, indexed like ``scores`` (:func:`posterior_weights`); None:
        the posterior from the scores alone.

    Returns
    -------
    order : int array [K]
        Positions into ``scores``, best first.
    shown : float array [K]
        The score to show for each candidate (indexed like ``scores``): :func:`shown_scores`
        along ``order``, so that the results sorted by ``order`` are sorted by ``shown``.
        ``shown == scores`` when ``order`` is the score order.
    support : int array [K], only with ``with_support``
        How many of the M = min(K, :data:`POOL`) best-scored candidates lie within
        :data:`RADIUS` of the candidate (itself included; indexed like ``scores``): what its
        expected hit counts with the box kernel. 0 outside those M, and for every candidate
        when the fit order is kept (a well-fitting drawing).
    """
    s = np.asarray(scores, np.float64)
    n = len(s)
    by_score = np.lexsort((np.arange(n), -s))
    if not loose(s):
        return (by_score, s.copy(), np.zeros(n, np.int64)) if with_support else (by_score, s.copy())
    top = by_score[: min(n, int(POOL))]
    d = pair_distances(np.asarray(poses, np.float64)[top])
    order = rank(s, d, top_k, resid=resid)
    shown = np.empty(n)
    shown[order] = shown_scores(s[order])
    if not with_support:
        return order, shown
    support = np.zeros(n, np.int64)
    support[top] = (d <= RADIUS).sum(1)
    return order, shown, support
