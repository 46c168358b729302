"""Curve features and how two curves' features compare: S_m (Yoo et al. 2013, Eq. 3), and a DTW baseline.

:class:`CurveFeatures` are a curve's monotone blocks (prevailing directions) with tangent angle
and curvature samples per block, in some feature frame (:mod:`sketchanim.core.sketch_curves`).
:func:`compare_features` is Eq. 3 with the blocks aligned by arc length (see its docstring);
:func:`compare_features_strict` is the paper's hard rule. The numba kernels (``_soft_eq3``, ...)
are shared with the batch scoring of :mod:`sketchanim.core.curves`.

Units: curvature times curve length (dimensionless), angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .sketch_curves import MotionCurve, curve_frame, motion_curve_features, to_frame

KAPPA_SCALE = math.pi
"""Curvature difference (curvature x curve length) that counts as a full mismatch: half a turn.
Measured with bench/curves.py (200 curves, 3 copies, per-vertex jitter 1 / 2 / 5 %, matching
scale): 2 pi retrieved 0.945 / 0.837 / 0.565, pi 0.968 / 0.870 / 0.578, pi / 2 0.978 / 0.872 /
0.540, 4 pi 0.925 / 0.797 / 0.540, curvature ignored 0.838 / 0.702 / 0.438."""
MAX_MISMATCH = 0.5
"""Share of block samples whose prevailing direction may differ before S_m is 0 (the curves then
do not go the same way)."""


class CurveError(ValueError):
    """Curve input that cannot be scored (wrong shapes, unknown joint)."""


@dataclass(frozen=True)
class CurveFeatures:
    """Blocks and per-block samples of a curve in some feature frame (see ``core.sketch``).

    ``bounds`` [b + 1] are the blocks' ends as fractions of the arc length (0 ... 1); None reads
    as equal blocks.
    """

    codes: np.ndarray       # int [b]
    derivative: np.ndarray  # float [b, m], radians
    curvature: np.ndarray   # float [b, m], curvature x length
    bounds: np.ndarray | None = None  # float [b + 1]

    def block_bounds(self) -> np.ndarray:
        if self.bounds is not None:
            return np.ascontiguousarray(self.bounds, np.float64)
        return np.linspace(0.0, 1.0, len(self.codes) + 1)


def arc_bounds(points: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Arc-length fractions [b + 1] of the ends of ``blocks`` ([b, 2] inclusive point indices)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(np.asarray(points, np.float64), axis=0).T))])
    blocks = np.asarray(blocks, np.int64)
    if len(blocks) == 0 or s[-1] <= 0:
        return np.linspace(0.0, 1.0, len(blocks) + 1)
    return np.concatenate([s[blocks[:, 0]], s[blocks[-1:, 1]]]) / s[-1]


def sketch_features(c: MotionCurve) -> CurveFeatures:
    return CurveFeatures(np.asarray(c.codes), np.asarray(c.derivative), np.asarray(c.curvature),
                         arc_bounds(c.aligned, c.blocks))


def curve_features(xy: np.ndarray, frame: tuple[np.ndarray, np.ndarray] | None = None,
                   n: int = 100, samples_per_block: int = 8) -> CurveFeatures:
    """Features of a 2D curve ``[k, 2]`` (y down), in ``frame`` (origin, axes) or its own PCA frame."""
    _, _, _, aligned, _, blocks, codes, der, cur = motion_curve_features(xy, n, samples_per_block, frame=frame)
    return CurveFeatures(codes, der, cur, arc_bounds(aligned, blocks))


def compare_features(a: CurveFeatures, b: CurveFeatures) -> float:
    """S_m between two curves' features (Eq. 3 with blocks aligned by arc length), in [0, 1].

    Every block sample of one curve is compared with the other curve at the same fraction of
    the arc length: where the block there has the same prevailing direction, by Eq. 3's terms
    (tangent angle difference / pi and curvature difference / :data:`KAPPA_SCALE`, capped at 1,
    averaged); where it has another direction, at the full cost 1. The score is one minus the
    mean cost over the samples of both curves (symmetric). When more than
    :data:`MAX_MISMATCH` of the samples disagree in direction the curves do not go the same way
    and ``S_m = 0`` (the paper's rule). With equal blocks this is Eq. 3 exactly; per-vertex jitter
    that shifts a block end or leaves a small block costs in proportion to the length it
    affects, instead of zeroing the score (the paper's hard rule, see ``bench/curves.py``).
    """
    if a.derivative.shape[1:] != b.derivative.shape[1:]:
        raise CurveError("curves sampled with different samples per block")
    if a.derivative.size == 0 or b.derivative.size == 0:
        return 0.0
    return _soft_eq3(a.block_bounds(), np.ascontiguousarray(a.codes, np.int64),
                     np.ascontiguousarray(a.derivative, np.float64), np.ascontiguousarray(a.curvature, np.float64),
                     b.block_bounds(), np.ascontiguousarray(b.codes, np.int64),
                     np.ascontiguousarray(b.derivative, np.float64), np.ascontiguousarray(b.curvature, np.float64),
                     KAPPA_SCALE, MAX_MISMATCH)


def pack_features(feats) -> tuple:
    """Many curves' features in flat arrays for :func:`compare_packed` (bounds, codes, samples
    and per-curve offsets)."""
    feats = list(feats)
    nb = np.array([len(f.codes) for f in feats], np.int64)
    off = np.concatenate([[0], np.cumsum(nb)])
    m = feats[0].derivative.shape[1] if feats else 8
    bounds = np.concatenate([f.block_bounds() for f in feats]) if feats else np.zeros(0)
    codes = np.concatenate([np.asarray(f.codes, np.int64) for f in feats]) if feats else np.zeros(0, np.int64)
    der = np.concatenate([np.asarray(f.derivative, np.float64).reshape(-1, m) for f in feats]) if feats else np.zeros((0, m))
    cur = np.concatenate([np.asarray(f.curvature, np.float64).reshape(-1, m) for f in feats]) if feats else np.zeros((0, m))
    return off, bounds, codes, der, cur


def compare_packed(a: CurveFeatures, packed: tuple) -> np.ndarray:
    """:func:`compare_features` of ``a`` against every curve of :func:`pack_features` ([G])."""
    off, bounds, codes, der, cur = packed
    if a.derivative.size == 0:
        return np.zeros(len(off) - 1)
    return _compare_packed(a.block_bounds(), np.ascontiguousarray(a.codes, np.int64),
                           np.ascontiguousarray(a.derivative, np.float64), np.ascontiguousarray(a.curvature, np.float64),
                           off, bounds, codes, der, cur, KAPPA_SCALE, MAX_MISMATCH)


@njit(cache=True)
def _compare_packed(ba, ca, da, ka, off, bounds, codes, der, cur, kscale, max_mismatch):
    G = off.shape[0] - 1
    out = np.zeros(G)
    for g in range(G):
        lo, hi = off[g], off[g + 1]
        if hi > lo:
            out[g] = _soft_eq3(ba, ca, da, ka, bounds[lo + g:hi + g + 1], codes[lo:hi], der[lo:hi], cur[lo:hi],
                               kscale, max_mismatch)
    return out


def compare_features_strict(a: CurveFeatures, b: CurveFeatures) -> float:
    """The paper's Eq. 3 with its hard rule: 0 unless both curves have the same block directions
    (what :func:`compare_features` did before; kept for ``bench/curves.py``)."""
    if a.codes.shape != b.codes.shape or not np.array_equal(a.codes, b.codes):
        return 0.0
    if a.derivative.shape != b.derivative.shape:
        raise CurveError("curves sampled with different samples per block")
    if a.derivative.size == 0:
        return 0.0
    return _eq3(np.ascontiguousarray(a.derivative, np.float64), np.ascontiguousarray(b.derivative, np.float64),
                np.ascontiguousarray(a.curvature, np.float64), np.ascontiguousarray(b.curvature, np.float64),
                KAPPA_SCALE)


_SLACK = 0.02  # arc-length fraction by which block ends of two curves may differ for free


@njit(cache=True)
def _half_cost(ba, ca, da, ka, bb, cb, db, kb, kscale):
    """Summed cost of ``a``'s block samples against ``b`` read at the same arc fractions, and the
    number of those samples whose direction differs. ``ba`` [na + 1] bounds, ``ca`` [na] codes,
    ``da``/``ka`` [na, m] samples (likewise for ``b``)."""
    na, m = da.shape
    nb = cb.shape[0]
    q = 0
    tot = 0.0
    mis = 0
    for p in range(na):
        for s in range(m):
            u = ba[p] + (ba[p + 1] - ba[p]) * (s / (m - 1) if m > 1 else 0.0)
            while q + 1 < nb and bb[q + 1] < u:
                q += 1
            qq = q
            # near a block end (within _SLACK of the length), read the neighbour that has this
            # sample's direction: block ends of two curves never coincide exactly
            if cb[qq] != ca[p]:
                if qq + 1 < nb and cb[qq + 1] == ca[p] and bb[qq + 1] - u <= _SLACK:
                    qq += 1
                elif qq > 0 and cb[qq - 1] == ca[p] and u - bb[qq] <= _SLACK:
                    qq -= 1
            if cb[qq] != ca[p]:
                tot += 1.0
                mis += 1
                continue
            w = bb[qq + 1] - bb[qq]
            x = (u - bb[qq]) / w * (m - 1) if w > 0 else 0.0
            x = min(max(x, 0.0), m - 1.0)
            i0 = min(int(x), max(m - 2, 0))
            f = x - i0
            i1 = min(i0 + 1, m - 1)
            dv = db[qq, i0] * (1.0 - f) + db[qq, i1] * f
            kv = kb[qq, i0] * (1.0 - f) + kb[qq, i1] * f
            d = abs(da[p, s] - dv) % (2 * math.pi)
            d = min(d, 2 * math.pi - d) / math.pi
            tot += 0.5 * (d + min(abs(ka[p, s] - kv) / kscale, 1.0))
    return tot, mis


@njit(cache=True)
def _soft_eq3(ba, ca, da, ka, bb, cb, db, kb, kscale, max_mismatch):
    t1, m1 = _half_cost(ba, ca, da, ka, bb, cb, db, kb, kscale)
    t2, m2 = _half_cost(bb, cb, db, kb, ba, ca, da, ka, kscale)
    n = da.size + db.size
    if m1 + m2 > max_mismatch * n:
        return 0.0
    return min(max(1.0 - (t1 + t2) / n, 0.0), 1.0)


@njit(cache=True)
def _eq3(da, db, ka, kb, kscale):
    tot = 0.0
    for i in range(da.shape[0]):
        for j in range(da.shape[1]):
            d = abs(da[i, j] - db[i, j]) % (2 * math.pi)
            d = min(d, 2 * math.pi - d) / math.pi  # wrapped to [0, pi], normalised
            tot += d + min(abs(ka[i, j] - kb[i, j]) / kscale, 1.0)
    return min(max(1.0 - tot / (2 * da.size), 0.0), 1.0)


# ---------------------------------------------------------------------------------------------
# Comparing two free curves (the Fig. 15 protocol) and the DTW baseline


def own_features(xy: np.ndarray, n: int = 100, samples_per_block: int = 8) -> CurveFeatures:
    """Features of a curve ``[k, 2]`` (y down) in its own PCA frame (for curve-to-curve comparison)."""
    return curve_features(np.asarray(xy, np.float64), None, n, samples_per_block)


def compare_curves(a: np.ndarray, b: np.ndarray, n: int = 100, samples_per_block: int = 8) -> float:
    """S_m between two free 2D curves ``[k, 2]``: ``b`` is read in ``a``'s PCA frame."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    fa = own_features(a, n, samples_per_block)
    _, axes = curve_frame(a)
    fb = curve_features(b, (b[0], axes), n, samples_per_block)
    return compare_features(fa, fb)


def normalise_curve(xy: np.ndarray) -> np.ndarray:
    """A curve ``[k, 2]`` in its PCA frame (first point at the origin) divided by its arc length."""
    xy = np.asarray(xy, np.float64)
    origin, axes = curve_frame(xy)
    a = to_frame(xy, origin, axes)
    L = float(np.hypot(*np.diff(a, axis=0).T).sum())
    return a / max(L, 1e-12)


@njit(cache=True)
def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping distance between curves ``a [n, 2]`` and ``b [m, 2]`` (Euclidean point
    cost, steps (1,0), (0,1), (1,1)), divided by ``n + m``. The O(n m) dynamic programme; the
    paper's recursive DTW (exponential) is the same distance computed without memoisation."""
    n, m = a.shape[0], b.shape[0]
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            dx = a[i - 1, 0] - b[j - 1, 0]
            dy = a[i - 1, 1] - b[j - 1, 1]
            c = math.sqrt(dx * dx + dy * dy)
            D[i, j] = c + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return D[n, m] / (n + m)
