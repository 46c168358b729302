"""What a bone's drawn length says about how far it points out of the picture.

Under orthographic projection a bone of 3D length ``L`` whose direction makes the angle ``theta``
with the picture plane is drawn ``s * L * |cos theta|`` long, ``s`` the drawing's scale (pixels
per stature). A candidate seen from its camera predicts ``|cos theta|``; the drawing gives
``drawn length / (s * L)``. :func:`length_mismatch` compares the two, robustly: a person's
proportions are off by up to 30 %, so only the part of the difference beyond ``tol`` counts.
The sign of ``theta`` (toward or away from the viewer) is not in the drawing.

Pure numpy.
"""

from __future__ import annotations

import numpy as np

from .skeleton import CANONICAL_INDEX as CI

BONES: tuple[tuple[str, str], ...] = (
    ("pelvis", "collar"), ("collar", "neck"), ("neck", "head"),
    ("collar", "l_shoulder"), ("l_shoulder", "l_elbow"), ("l_elbow", "l_hand"),
    ("collar", "r_shoulder"), ("r_shoulder", "r_elbow"), ("r_elbow", "r_hand"),
    ("l_hip", "l_knee"), ("l_knee", "l_foot"), ("r_hip", "r_knee"), ("r_knee", "r_foot"))
"""Bones of a stick figure compared (the hip bones are left out: legs are often drawn from the
pelvis, and they are short)."""
BONE_FROM = np.array([CI[a] for a, _ in BONES], np.int64)
BONE_TO = np.array([CI[b] for _, b in BONES], np.int64)

TOL = 0.3
"""Difference of the drawn and the predicted ``|cos theta|`` that costs nothing."""


def length_mismatch(drawn: np.ndarray, scale: np.ndarray, projected: np.ndarray, length3d: np.ndarray,
                    valid: np.ndarray, tol: float = TOL) -> np.ndarray:
    """Length-weighted mean of ``max(0, |drawn / (scale * L) - projected / L| - tol)``.

    Parameters
    ----------
    drawn : float array [B]
        Drawn bone lengths (pixels).
    scale : float array [...]
        The drawing's scale of every candidate (pixels per stature, > 0 where meaningful).
    projected, length3d : float arrays [..., B]
        Every candidate's projected (stature, its camera) and 3D bone lengths (stature).
    valid : bool array [B]
        Bones drawn (both ends present).
    tol : float
        Free difference of the cosines.

    Returns
    -------
    float array [...]
        0 where no bone is valid or the scale is not positive.
    """
    L = np.asarray(length3d, np.float64)
    s = np.asarray(scale, np.float64)[..., None]
    ok = np.asarray(valid, bool) & (L > 1e-6) & (s > 0)
    Ls = np.where(ok, L, 1.0)
    ratio_drawn = np.asarray(drawn, np.float64) / (np.where(s > 0, s, 1.0) * Ls)
    err = np.maximum(0.0, np.abs(ratio_drawn - np.asarray(projected, np.float64) / Ls) - tol)
    w = np.where(ok, L, 0.0)
    tot = w.sum(-1)
    return np.where(tot > 0, (w * err).sum(-1) / np.where(tot > 0, tot, 1.0), 0.0)


__all__ = ["BONES", "BONE_FROM", "BONE_TO", "TOL", "length_mismatch"]
