"""The numpy reference of the matcher: the same scores and the same staged search as the kernels,
in float64 numpy (slow; what the tests compare the kernels with, and ``search(...,
reference=True)``)."""

from __future__ import annotations

import math

import numpy as np

from .. import camera as cam
from .. import camera_fit as _cfit
from .types import (_PRUNE_MIN_BLOCKS, N_CENTRE, N_LIMB, Candidates, Query, SearchPlan, SnapshotIndex, _as_query,
                    _plan, elevation_prior)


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


def _survivors_reference(s: np.ndarray, fraction: float, index: SnapshotIndex) -> np.ndarray:
    """The snapshots of coarse scores ``s`` [n] that continue into stage B: the ``fraction`` best
    (the kernels take them by a sampled threshold, :func:`.staged_search._sample_threshold`), all
    of them in databases under ``_PRUNE_MIN_BLOCKS`` blocks."""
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
