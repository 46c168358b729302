"""How well a candidate's 3D pose, seen from its estimated camera, lands on the sketched joints.

The matcher's score compares bone *directions* (Eq. 1), which ignores drawn lengths: right for
proportions nobody draws exactly, but with noisy joints many different poses reach nearly the
same angle error (at 5 % joint jitter the first two results differ by 0.003 of S_p in the
median). The drawn joint *positions* still tell them apart: project the candidate with its
camera, fit scale and translation to the sketch in least squares (orthographic, no roll: the
camera's rotation is already the matcher's), and measure the mean joint distance that remains,
in units of the figure's size. :func:`rerank_scores` subtracts ``beta`` times that residual
from S_p; the matcher's candidates are then reordered by it.

Left/right: each of the four arm/leg label assignments is tried, the smallest residual kept
(the sketch's labels are unknown, as in the matcher).

Measured with ``bench/robustness.py --recommended`` (beta 1 over the 40 best matches, all
refined on full-rate frames; cmu-iclone takes imported into a library, queried through
Library.query; 300 held-out queries per level, seeds 1 and 2): pose hit@1 at 5 % joint jitter
0.630 / 0.697 -> 0.807 / 0.847, at 2 % 0.957 / 0.940 -> 0.987 / 0.983, at 0 % 0.990 / 0.970 ->
1.000 / 0.987; pose hit@10 at 5 % 0.963 / 0.957 -> 0.980 / 0.980. It does not only fit the
jitter model: with every drawn bone's length off by up to 20 % it still helps (5 %: 0.633 ->
0.830; off by up to 40 %, beta 1 over 20 results: 0.627 -> 0.763), and on reconstructed
synthetic pen sketches (core.sketchgen + core.sketch) pose hit@1 rose 0.927 -> 0.963.
beta was chosen on a disjoint tuning split (0.5: 0.81, 1: 0.85, 2: 0.84 at 5 %).

Pure numpy; the caller passes the sketch, the candidates' body-frame poses and cameras.
"""

from __future__ import annotations

import numpy as np

from .camera import camera_axes
from .skeleton import CANONICAL_INDEX

DEFAULT_BETA = 1.0
"""Weight of the joint residual (units of figure size) against S_p, chosen on a tuning split."""

FIT_JOINTS: tuple[str, ...] = (
    "pelvis", "collar", "neck", "head", "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow",
    "r_hand", "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")
"""Joints compared (a sketch's own joints; the spine joints are interpolated by Pose2D)."""
_FIT = np.array([CANONICAL_INDEX[n] for n in FIT_JOINTS], np.int64)
FIT_INDEX = _FIT
"""Canonical indices of :data:`FIT_JOINTS` (a fit needs three or more of them drawn)."""


def _assignments() -> np.ndarray:
    """[4, 18] joint permutations: none, arms, legs, both swapped."""
    out = []
    for arms in (False, True):
        for legs in (False, True):
            p = np.arange(len(CANONICAL_INDEX))
            for names, on in ((("shoulder", "elbow", "hand"), arms), (("hip", "knee", "foot"), legs)):
                if on:
                    for n in names:
                        a, b = CANONICAL_INDEX["l_" + n], CANONICAL_INDEX["r_" + n]
                        p[a], p[b] = b, a
            out.append(p)
    return np.array(out)


_PERMS = _assignments()


def residuals(points: np.ndarray, present: np.ndarray, poses: np.ndarray, azimuth, elevation,
              lr_known: bool = False) -> np.ndarray:
    """Joint residual of every candidate after the best scale and translation.

    Parameters
    ----------
    points : float array [18, 2]
        Sketched joints (image pixels, y down).
    present : bool array [18]
        Which joints were drawn (only drawn joints of :data:`FIT_JOINTS` count).
    poses : float array [K, 18, 3]
        Candidates' body-frame poses (stature 1).
    azimuth, elevation : float arrays [K]
        Each candidate's estimated camera, radians (:func:`sketchanim.core.camera.project`'s
        convention).
    lr_known : bool
        The sketch's left/right labels are known (``Pose2D.lr_known``): no swapped assignment.

    Returns
    -------
    float array [K]
        Mean distance between the sketched and the fitted projected joints, as a fraction of the
        figure's size (the larger side of the bounding box of the drawn fit joints); the best of
        the four left/right assignments. ``inf`` for all when fewer than three fit joints are drawn.
    """
    pts = np.asarray(points, np.float64)
    present = np.asarray(present, bool)
    poses = np.asarray(poses, np.float64)
    az = np.atleast_1d(np.asarray(azimuth, np.float64))
    el = np.atleast_1d(np.asarray(elevation, np.float64))
    k = len(poses)
    if poses.ndim != 3 or poses.shape[1:] != (len(CANONICAL_INDEX), 3) or az.shape != (k,) or el.shape != (k,):
        raise ValueError(f"poses [K, 18, 3] and cameras [K] expected, got {poses.shape}, {az.shape}, {el.shape}")
    use = _FIT[present[_FIT]]
    if len(use) < 3:
        return np.full(k, np.inf)
    q = pts[use]
    size = float(np.max(q.max(0) - q.min(0)))
    if not size > 0:
        return np.full(k, np.inf)
    qc = q - q.mean(0)
    right, up, _ = camera_axes(az, el)  # [K, 3] each
    right = np.asarray(right).reshape(k, 3)
    up = np.asarray(up).reshape(k, 3)
    best = np.full(k, np.inf)
    for perm in _PERMS[:1] if lr_known else _PERMS:
        # candidate joint perm[j] is compared with sketched joint j
        x = poses[:, perm[use]]  # [K, m, 3]
        p2 = np.stack([np.einsum("kmd,kd->km", x, right), -np.einsum("kmd,kd->km", x, up)], -1)
        pc = p2 - p2.mean(1, keepdims=True)
        den = (pc * pc).sum((1, 2))
        s = np.where(den > 0, (pc * qc).sum((1, 2)) / np.where(den > 0, den, 1.0), 0.0)
        r = np.linalg.norm(s[:, None, None] * pc - qc, axis=-1).mean(1) / size
        best = np.minimum(best, r)
    return best


def rerank_scores(scores: np.ndarray, residual: np.ndarray, beta: float = DEFAULT_BETA) -> np.ndarray:
    """``scores - beta * residual`` (non-finite residuals rank last)."""
    if beta < 0:
        raise ValueError(f"beta must be >= 0, got {beta}")
    r = np.asarray(residual, np.float64)
    return np.asarray(scores, np.float64) - beta * np.where(np.isfinite(r), r, 1e3)


def rank(points: np.ndarray, present: np.ndarray, scores: np.ndarray, poses: np.ndarray, azimuth, elevation,
         k: int, *, beta: float = DEFAULT_BETA, lr_known: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Reorder matches by ``S_p - beta * residual``: what a caller of the matcher applies.

    Parameters
    ----------
    points, present : the sketch (:class:`~sketchanim.core.pose2d.Pose2D` ``.points`` / ``.present``).
    scores : float array [K]
        The matches' S_p.
    poses : float array [K, 18, 3]
        Their body-frame poses (the matched frames).
    azimuth, elevation : float arrays [K]
        Their cameras, radians.
    k : int
        Results wanted.
    beta, lr_known : see :func:`rerank_scores` and :func:`residuals`.

    Returns
    -------
    order : int array [min(k, K)]
        Positions into the matches, best first (ties keep the given order).
    score : float array [min(k, K)]
        Their combined scores, clipped to [0, 1], non-increasing.
    """
    s = np.asarray(scores, np.float64)
    if len(s) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    r = residuals(points, present, poses, azimuth, elevation, lr_known)
    c = rerank_scores(s, r, beta)
    order = np.lexsort((np.arange(len(c)), -c))[: max(0, int(k))]
    return order.astype(np.int64), np.clip(c[order], 0.0, 1.0)
