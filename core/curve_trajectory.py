"""Fast curve features of database trajectories (numba), and the matching-scale features S_m compares.

The same features as :mod:`sketchanim.core.sketch_curves` computes for a sketched curve
(arc-length resampling, Gaussian smoothing of 1.5 samples with the ends kept, re-spacing, the
feature frame, monotone blocks with short runs merged, tangent angle and curvature per block),
without the pen-specific cleaning (duplicate points, hooks) that a sampled trajectory does not
need. ``tests/core/test_curves.py`` checks it against ``core.sketch.motion_curve_features``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .curve_compare import CurveFeatures
from .sketch_curves import MotionCurve

_SMOOTH_SIGMA = 1.5
_MIN_FRACTION = 0.04
MATCH_SIGMA = 6.0
"""Gaussian smoothing (samples of the 100-point curve) of the features S_m compares. Measured
with bench/curves.py (per-vertex jitter of 50-vertex curves, 150 curves): 1.5 (the sketch's
own smoothing) retrieved 0.72 / 0.35 / 0.17 at 1 / 3 / 5 % jitter, 3: 0.89 / 0.53 / 0.42,
5: 0.95 / 0.74 / 0.51, 6: 0.95 / 0.75 / 0.55, 8: 0.91 / 0.78 / 0.58 (MATCH_MIN_FRACTION 0.08);
6 with 0.12: 0.95 / 0.78 / 0.58 (DTW on 12 points: 0.96 / 0.65 / 0.45)."""
MATCH_MIN_FRACTION = 0.12
"""Blocks shorter than this fraction of the length are merged before S_m compares blocks."""


@njit(cache=True)
def _arc(xy):
    n = xy.shape[0]
    s = np.zeros(n)
    for i in range(1, n):
        s[i] = s[i - 1] + math.hypot(xy[i, 0] - xy[i - 1, 0], xy[i, 1] - xy[i - 1, 1])
    return s


@njit(cache=True)
def _resample(xy, n):
    s = _arc(xy)
    out = np.empty((n, 2))
    if s[-1] <= 0:
        for i in range(n):
            out[i] = xy[0]
        return out
    u = np.linspace(0.0, s[-1], n)
    out[:, 0] = np.interp(u, s, xy[:, 0])
    out[:, 1] = np.interp(u, s, xy[:, 1])
    return out


@njit(cache=True)
def _smooth(xy, sigma, keep_ends=True):
    n = xy.shape[0]
    if sigma <= 0 or n < 3:
        return xy.copy()
    r = int(4.0 * sigma + 0.5)  # scipy's truncate=4
    w = np.empty(2 * r + 1)
    for k in range(-r, r + 1):
        w[k + r] = math.exp(-0.5 * (k / sigma) ** 2)
    w /= w.sum()
    out = np.empty_like(xy)
    for i in range(n):
        ax = 0.0
        ay = 0.0
        for k in range(-r, r + 1):
            j = min(max(i + k, 0), n - 1)  # mode "nearest"
            ax += w[k + r] * xy[j, 0]
            ay += w[k + r] * xy[j, 1]
        out[i, 0] = ax
        out[i, 1] = ay
    if keep_ends:
        out[0] = xy[0]
        out[-1] = xy[-1]
    return out


@njit(cache=True)
def _blocks(al, min_fraction):
    """``core.sketch.monotone_blocks`` (same rules): returns blocks [b, 2], codes [b]."""
    n = al.shape[0] - 1
    dx = np.empty(n)
    dy = np.empty(n)
    seg = np.empty(n)
    for k in range(n):
        dx[k] = al[k + 1, 0] - al[k, 0]
        dy[k] = al[k + 1, 1] - al[k, 1]
        seg[k] = math.hypot(dx[k], dy[k])
    total = seg.sum()
    eps = 1e-9 + 1e-4 * total
    sx = np.zeros(n)
    sy = np.zeros(n)
    for k in range(n):
        if abs(dx[k]) > eps:
            sx[k] = 1.0 if dx[k] > 0 else -1.0
        if abs(dy[k]) > eps:
            sy[k] = 1.0 if dy[k] > 0 else -1.0
    for sgn in (sx, sy):
        first = -1
        for k in range(n):
            if sgn[k] != 0:
                first = k
                break
        if first < 0:
            sgn[:] = 1.0
            continue
        for k in range(first):
            sgn[k] = sgn[first]
        for k in range(first + 1, n):
            if sgn[k] == 0:
                sgn[k] = sgn[k - 1]
    rs = []
    re = []
    rc = []
    for k in range(n):
        if sy[k] > 0:
            c = 0 if sx[k] < 0 else 1
        else:
            c = 2 if sx[k] < 0 else 3
        if len(rc) > 0 and rc[-1] == c:
            re[-1] = k + 1
        else:
            rs.append(k)
            re.append(k + 1)
            rc.append(c)
    while len(rc) > 1:
        nr = len(rc)
        lens = np.empty(nr)
        for q in range(nr):
            lens[q] = seg[rs[q]:re[q]].sum()
        j = int(np.argmin(lens))
        if lens[j] >= min_fraction * total:
            break
        if j == 0:
            nb = 1
        elif j == nr - 1:
            nb = j - 1
        else:
            nb = j - 1 if lens[j - 1] >= lens[j + 1] else j + 1
        lo = min(j, nb)
        hi = max(j, nb)
        code = rc[nb]
        re[lo] = re[hi]
        rc[lo] = code
        rs.pop(hi)
        re.pop(hi)
        rc.pop(hi)
        k = 0
        while k < len(rc) - 1:
            if rc[k] == rc[k + 1]:
                re[k] = re[k + 1]
                rs.pop(k + 1)
                re.pop(k + 1)
                rc.pop(k + 1)
            else:
                k += 1
    b = len(rc)
    blocks = np.empty((b, 2), np.int64)
    codes = np.empty(b, np.int64)
    for q in range(b):
        blocks[q, 0] = rs[q]
        blocks[q, 1] = re[q]
        codes[q] = rc[q]
    return blocks, codes


@njit(cache=True)
def _grad_nonuniform(f, x):
    n = f.shape[0]
    g = np.empty(n)
    if n < 2:
        g[:] = 0.0
        return g
    g[0] = (f[1] - f[0]) / (x[1] - x[0])
    g[-1] = (f[-1] - f[-2]) / (x[-1] - x[-2])
    for i in range(1, n - 1):
        hs = x[i] - x[i - 1]
        hd = x[i + 1] - x[i]
        g[i] = (hs * hs * f[i + 1] + (hd * hd - hs * hs) * f[i] - hd * hd * f[i - 1]) / (hs * hd * (hd + hs))
    return g


@njit(cache=True)
def _features(al, blocks, m):
    """``core.sketch.block_features``: derivative, curvature [b, m], and the blocks' ends as arc
    fractions [b + 1]."""
    n = al.shape[0]
    s = _arc(al)
    total = max(s[-1], 1e-12)
    inc = True
    for i in range(n - 1):
        if not s[i + 1] - s[i] > 0:
            inc = False
    x = s if inc else np.arange(n).astype(np.float64)
    gx = _grad_nonuniform(al[:, 0], x)
    gy = _grad_nonuniform(al[:, 1], x)
    theta = np.empty(n)
    for i in range(n):
        theta[i] = math.atan2(gy[i], gx[i])
    for i in range(1, n):  # unwrap
        d = theta[i] - theta[i - 1]
        while d > math.pi:
            theta[i] -= 2 * math.pi
            d -= 2 * math.pi
        while d < -math.pi:
            theta[i] += 2 * math.pi
            d += 2 * math.pi
    one = np.arange(n).astype(np.float64)
    dth = _grad_nonuniform(theta, one)
    ds = _grad_nonuniform(s, one)
    kappa = np.empty(n)
    for i in range(n):
        kappa[i] = dth[i] / max(ds[i], 1e-12) * total
    b = blocks.shape[0]
    der = np.empty((b, m))
    cur = np.empty((b, m))
    bounds = np.empty(b + 1)
    for k in range(b):
        u = np.linspace(s[blocks[k, 0]], s[blocks[k, 1]], m)
        der[k] = np.interp(u, s, theta)
        cur[k] = np.interp(u, s, kappa)
        bounds[k] = s[blocks[k, 0]] / total
    bounds[b] = s[blocks[b - 1, 1]] / total if b > 0 else 1.0
    return der, cur, bounds


@njit(cache=True)
def _trajectory_features(xy, axes, n, m, sigma, min_fraction, match_sigma=0.0):
    even = _resample(xy, n)
    sm = _smooth(even, sigma)
    rs = _resample(sm, n)
    if match_sigma > 0:  # the matching scale (see matching_features)
        rs = _resample(_smooth(rs, match_sigma, False), n)
    al = np.empty((n, 2))
    for i in range(n):
        px = rs[i, 0] - xy[0, 0]
        py = -(rs[i, 1] - xy[0, 1])  # screen up
        al[i, 0] = px * axes[0, 0] + py * axes[0, 1]
        al[i, 1] = px * axes[1, 0] + py * axes[1, 1]
    blocks, codes = _blocks(al, min_fraction)
    der, cur, bounds = _features(al, blocks, m)
    return codes, der, cur, bounds


def trajectory_features(xy: np.ndarray, axes: np.ndarray, n: int = 100, samples_per_block: int = 8) -> CurveFeatures:
    """Features of a sampled trajectory ``[k, 2]`` (y down) in a curve frame's ``axes [2, 2]``
    (numba; the same features as :func:`curve_features` gives for a clean curve)."""
    xy = np.ascontiguousarray(xy, np.float64)
    codes, der, cur, bounds = _trajectory_features(xy, np.ascontiguousarray(axes, np.float64), int(n),
                                                   int(samples_per_block), _SMOOTH_SIGMA, _MIN_FRACTION)
    return CurveFeatures(codes, der, cur, bounds)


def matching_features(xy: np.ndarray, axes: np.ndarray, n: int = 100, samples_per_block: int = 8,
                      sketched: bool = False) -> CurveFeatures:
    """The features S_m compares: :func:`trajectory_features` at the matching scale
    (:data:`MATCH_SIGMA` samples of smoothing, blocks under :data:`MATCH_MIN_FRACTION` of the
    length merged), so that jitter at the scale of a curve's vertices makes neither blocks nor
    tangent noise (``bench/curves.py``). The ends are not pinned (at this scale a pinned end
    makes a kink whose curvature is noise). A raw curve first gets the sketch's own resampling
    and smoothing; ``sketched=True``: ``xy`` are a sketched curve's points, which had them."""
    xy = np.ascontiguousarray(xy, np.float64)
    codes, der, cur, bounds = _trajectory_features(xy, np.ascontiguousarray(axes, np.float64), int(n),
                                                   int(samples_per_block), 0.0 if sketched else _SMOOTH_SIGMA,
                                                   MATCH_MIN_FRACTION, MATCH_SIGMA)
    return CurveFeatures(codes, der, cur, bounds)


def sketch_matching_features(c: MotionCurve) -> CurveFeatures:
    """:func:`matching_features` of a sketched curve (its cleaned, resampled points in its own
    feature frame), cached on the curve object's id for the many candidates of one query."""
    key = id(c)
    hit = _SKETCH_CACHE.get(key)
    if hit is not None and hit[0] is c:
        return hit[1]
    m = c.derivative.shape[1] if c.derivative.ndim == 2 and c.derivative.shape[1] else 8
    f = matching_features(np.asarray(c.points, np.float64)[:, :2], np.asarray(c.axes), len(c.points), m, sketched=True)
    if len(_SKETCH_CACHE) > 64:
        _SKETCH_CACHE.clear()
    _SKETCH_CACHE[key] = (c, f)
    return f


_SKETCH_CACHE: dict = {}
