"""A start camera in closed form: the affine least-squares fit of a snapshot's bones to the sketch.

The sketch is an orthographic view of the pose: every sketched bone vector ``s_i`` (2D) is,
up to drawing noise and the drawing's scale ``k``, ``k [right; -up] b_i`` for the snapshot's 3D
bone vector ``b_i``. The affine map ``M`` (2 x 3) closest to that in weighted least squares,
``min sum_i w_i |M b_i - s_i|^2``, has the closed form ``M = C G^-1`` with ``G = sum w b b^T``
and ``C = sum w s b^T``, and the camera looks along ``right x up``, which is the cross product
of ``M``'s rows (``-M[1] = k up``, image y down). The left/right assignment is unknown, so the
fit is made for all four. Two of them give start cameras, and the search starts from the one
with the lower pose error: the better fit (the smaller residual ``sum w |s|^2 - tr(M C^T)``)
with the arms as drawn, and the better one with the arms swapped. Why not the best fit alone:
the fits of a flattish pose tie between its camera and the camera mirrored in depth, whose
reading has the arms swapped, and the residuals do not tell them apart (measured: the true
assignment's fit left a residual of 0.067 and the mirrored one's 0.062; scored at the best
fit's camera alone, the exhaustive top 10 of that query ranked 69 000th of 200 000). Swapping
the legs moved the camera little in those cases; swapping the arms gave the mirrored one.
Measured on 200 queries (seed 11, bench/latency.py's protocol), the fraction whose exhaustive
top 10 stayed within the best 2 % after one 7.5 deg round: the two best fits 0.990, one per
arms assignment 0.995, all four fits 0.995 (for two more evaluations).

For a snapshot that matches the sketch this camera is close to the one the full search finds
(measured, 200 of bench/latency.py's queries at 2 % jitter, 200 000 snapshots, seed 3: scored
at the better of its two fitted cameras alone, the exhaustive top 10 of 199 queries ranked
within the best 2 %, the worst of them 28th in the median query), so the coarse pass needs
neither start views nor wide refinement rounds; snapshots that do not match get a poor camera
and stay out of the fine pass, as they should.

A flat pose (every bone in one plane) leaves ``G`` singular: the fit cannot tell the depth
direction, and a small ridge (``_FIT_EPS`` times the trace) takes the smallest solution.

The kernel is :func:`.match._unrolled_eval.fit_camera` (float32, vectorised); this module holds the
float64 numpy reference the tests compare it with, and the kernel's input array.
"""

from __future__ import annotations

import numpy as np

from .match._kernel_ops import _FIT_EPS
from .bone_table import N_CENTRE, N_LIMB

N_BONES = N_CENTRE + 4 * N_LIMB


def fit_inputs(weights: np.ndarray, vecs: np.ndarray) -> np.ndarray:
    """The kernel's ``F`` float32 [3, N_BONES]: the weights [N_BONES], and the sketched bone
    vectors ``vecs`` [N_BONES, 2] times them."""
    w = np.asarray(weights, np.float32)
    v = np.asarray(vecs, np.float32)
    return np.ascontiguousarray(np.stack([w, w * v[:, 0], w * v[:, 1]]))


def assignment(code: int) -> np.ndarray:
    """The sketch slot compared with each bone slot [N_BONES] under a swap code (bit 0 arms,
    bit 1 legs)."""
    idx = np.arange(N_BONES)
    for g in range(2):
        if code >> g & 1:
            left = N_CENTRE + g * 2 * N_LIMB + np.arange(N_LIMB)
            idx[left], idx[left + N_LIMB] = left + N_LIMB, left
    return idx


def fit_cameras_reference(vectors: np.ndarray, weights: np.ndarray, vecs: np.ndarray, lr_known: bool = False):
    """Fitted start cameras of snapshots (float64 numpy reference of the kernel).

    Parameters
    ----------
    vectors : array [n, N_BONES, 3]
        The snapshots' 3D bone vectors (body frame).
    weights : array [N_BONES]
        Weight of every sketched bone (0 where absent).
    vecs : array [N_BONES, 2]
        Sketched bone vectors (image x right, y down; any common scale).
    lr_known : bool
        Only the assignment as drawn.

    Returns
    -------
    az, el, az2, el2 : float arrays [n], radians
        The camera of the better fit with the arms as drawn, and with the arms swapped (the
        same when ``lr_known``); the front view where a snapshot has no bones to fit.
    """
    b = np.asarray(vectors, np.float64)
    fits, mats = [], []
    for code in ((0,) if lr_known else range(4)):
        slot = assignment(code)
        w = np.asarray(weights, np.float64)[slot]
        s = np.asarray(vecs, np.float64)[slot]
        G = np.einsum("i,nij,nik->njk", w, b, b)
        G = G + (np.trace(G, axis1=1, axis2=2) * float(_FIT_EPS))[:, None, None] * np.eye(3)
        C = np.einsum("i,ir,nik->nrk", w, s, b)
        ok = np.linalg.det(G) > 0
        Mx = np.zeros_like(C)
        Mx[ok] = np.linalg.solve(G[ok], C[ok].transpose(0, 2, 1)).transpose(0, 2, 1)
        fits.append(np.einsum("nrk,nrk->n", Mx, C))
        mats.append(Mx)
    # the better legs assignment with the arms as drawn (codes 0, 2) and with the arms swapped
    # (codes 1, 3); ties to the earlier code, as the kernel
    cols = np.arange(len(b))
    mats = np.stack(mats)
    out = []
    for pair in ((0, 2), (1, 3)):
        pair = [c for c in pair if c < len(fits)] or [0]
        best = pair[0] if len(pair) == 1 else np.where(fits[pair[1]] > fits[pair[0]], pair[1], pair[0])
        m = mats[best, cols]
        v = np.cross(m[:, 1], m[:, 0])
        h = np.hypot(v[:, 0], v[:, 2])
        out.append(np.where(h > 1e-6, np.arctan2(v[:, 0], v[:, 2]), 0.0))
        out.append(np.where(np.linalg.norm(v, axis=1) > 1e-6, np.arctan2(v[:, 1], h), 0.0))
    return tuple(out)
