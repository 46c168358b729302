"""How much a sketched bone's direction is trusted, from its drawn length.

A joint drawn ``r`` pixels off moves the direction of a bone of drawn length ``L`` by about
``r / L`` radians, so short bones (a shoulder seen from the side, a foreshortened forearm) carry
mostly drawing noise. The matcher's per-bone weight is multiplied by

    factor(L) = min(L / (knee * size), 1) ** power

where ``size`` is the figure's size (the larger side of the bounding box of its drawn joints).
``knee = 0.25, power = 1`` is the matcher's rule so far (``match.RELIABLE_LENGTH``): weight
proportional to length up to a quarter of the figure, constant above. ``power = 2`` with a large
knee is inverse-variance weighting of the angle errors (variance ~ (r / L)^2).

Pure numpy; no dependence on the matcher (it passes the arrays in).
"""

from __future__ import annotations

import numpy as np


def sketched_lengths(points: np.ndarray, present: np.ndarray, bone_from: np.ndarray, bone_to: np.ndarray):
    """Drawn bone lengths and the figure's size.

    Parameters
    ----------
    points : float array [J, 2]
        Sketched joint positions (pixels; NaN or anything where absent).
    present : bool array [J]
    bone_from, bone_to : int arrays [B]
        Joint indices of each bone.

    Returns
    -------
    length : float array [B]
        Drawn length of every bone (0 where an end is absent).
    size : float
        Larger side of the bounding box of the present joints (0 when fewer than two).
    """
    p = np.asarray(points, np.float64)
    present = np.asarray(present, bool)
    have = present[bone_from] & present[bone_to]
    d = np.where(have[:, None], p[bone_to] - p[bone_from], 0.0)
    length = np.hypot(d[:, 0], d[:, 1])
    pts = p[present]
    size = float(np.max(pts.max(0) - pts.min(0))) if len(pts) >= 2 else 0.0
    return length, size


def length_factor(length: np.ndarray, size: float, *, knee: float = 0.25, power: float = 1.0) -> np.ndarray:
    """Weight factor of every bone, ``min(length / (knee * size), 1) ** power`` in [0, 1].

    Parameters
    ----------
    length : float array [B]
        Drawn bone lengths (same unit as ``size``).
    size : float
        The figure's size; when 0 (a degenerate sketch) every factor is 1.
    knee : float
        Fraction of the figure's size from which a bone counts fully; 0 or less: every bone 1.
    power : float
        Exponent (1: proportional to length below the knee; 2: inverse variance).

    Raises
    ------
    ValueError
        A negative ``power``.
    """
    if power < 0:
        raise ValueError(f"power must be >= 0, got {power}")
    length = np.asarray(length, np.float64)
    if knee <= 0 or size <= 0:
        return np.ones_like(length)
    return np.clip(length / (knee * size), 0.0, 1.0) ** power
