"""Where a person draws a joint that the library defines elsewhere.

A stick figure's joints are not a mocap skeleton's: the head is drawn as a circle round the
middle of the head (the library's head joint is the skull base), the collar where the arms
leave the trunk (the shoulders' midpoint; the library's collar sits lower on the spine), and the
legs often start at the pelvis point (both hips there). :func:`drawn_alternatives` moves every
such joint of a candidate's 3D pose to where a person would draw it, and
:data:`COMBINATIONS` lists which of the three groups take the drawn position: the joint fit
(:func:`sketchanim.core.joint_fit.residuals`) compares a drawing with each combination and keeps
the better, so a drawing in either convention is not penalised.

Pure numpy; poses are body-frame joint positions ``[..., 18, 3]`` in units of stature.
"""

from __future__ import annotations

import numpy as np

from .skeleton import CANONICAL_INDEX as CI
from .skeleton import N_CANONICAL

HEAD_SHIFT = 0.05
"""Stature from the skull-base joint to the centre of a drawn head circle (about half a head),
along neck -> head."""

GROUPS: tuple[tuple[str, ...], ...] = (("head",), ("collar",), ("l_hip", "r_hip"))
"""Joints that move together from the library's convention to the drawn one."""


def head_centre(poses: np.ndarray, shift: float = HEAD_SHIFT) -> np.ndarray:
    """The head joint moved ``shift`` (stature) further along neck -> head.

    Parameters
    ----------
    poses : float array [..., 18, 3]
    shift : float
        Stature.

    Returns
    -------
    float array [..., 3]
        The centre of the drawn head circle (the head joint itself where neck and head coincide).
    """
    p = np.asarray(poses, np.float64)
    d = p[..., CI["head"], :] - p[..., CI["neck"], :]
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return p[..., CI["head"], :] + shift * d / np.where(n > 1e-9, n, np.inf)


def collar_between_shoulders(poses: np.ndarray) -> np.ndarray:
    """The shoulders' midpoint ``[..., 3]``: where a drawn figure's arms leave the trunk."""
    p = np.asarray(poses, np.float64)
    return 0.5 * (p[..., CI["l_shoulder"], :] + p[..., CI["r_shoulder"], :])


def hips_at_pelvis(poses: np.ndarray) -> np.ndarray:
    """The pelvis point ``[..., 3]``, where legs drawn from the pelvis start."""
    return np.asarray(poses, np.float64)[..., CI["pelvis"], :]


def drawn_alternatives(poses: np.ndarray, head_shift: float = HEAD_SHIFT) -> np.ndarray:
    """``poses [..., 18, 3]`` with the head, the collar and both hips where a person draws them
    (:func:`head_centre`, :func:`collar_between_shoulders`, :func:`hips_at_pelvis`); every other
    joint as it is. float64, same shape."""
    out = np.array(poses, np.float64)
    head = head_centre(out, head_shift)
    collar = collar_between_shoulders(out)
    pelvis = hips_at_pelvis(out)
    out[..., CI["head"], :] = head
    out[..., CI["collar"], :] = collar
    out[..., CI["l_hip"], :] = pelvis
    out[..., CI["r_hip"], :] = pelvis
    return out


def _combinations() -> np.ndarray:
    out = np.zeros((2 ** len(GROUPS), N_CANONICAL), bool)
    for c in range(len(out)):
        for g, names in enumerate(GROUPS):
            if c >> g & 1:
                out[c, [CI[n] for n in names]] = True
    return out


COMBINATIONS: np.ndarray = _combinations()
"""bool [8, 18]: row ``c`` marks the joints that take their drawn position (bit ``g`` of ``c``:
group ``g`` of :data:`GROUPS`); row 0 is the library's own joints."""


__all__ = ["COMBINATIONS", "GROUPS", "HEAD_SHIFT", "collar_between_shoulders", "drawn_alternatives", "head_centre",
           "hips_at_pelvis"]
