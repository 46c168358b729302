"""Synthetic body-frame snapshot databases for the matching tests (no files needed)."""

from __future__ import annotations

import numpy as np

from sketchanim.core import quat
from sketchanim.core.skeleton import CANONICAL, CANONICAL_INDEX, Motion, world_positions

TAKE = 50  # frames per synthetic take


def random_poses(n: int, seed: int = 0) -> np.ndarray:
    """``n`` random but plausible-looking body-frame poses [n, 18, 3] (pelvis at the origin, stature ~1).

    Canonical rest skeleton with random joint rotations (limbs up to ~100 deg, trunk ~25 deg).
    Every take of ``TAKE`` frames moves linearly (in rotation-vector space) between two random
    key poses, about 2 deg per frame, so neighbouring frames resemble each other like real motion.
    """
    rng = np.random.default_rng(seed)
    j = CANONICAL.n_joints
    amp = np.full(j, 1.1)
    for name in ("pelvis", "spine_lower", "spine_upper", "collar", "neck", "head"):
        amp[CANONICAL_INDEX[name]] = 0.25
    takes = -(-n // TAKE)
    keys = np.tanh(rng.normal(size=(takes, 2, j, 3))) * amp[None, None, :, None]
    t = (np.arange(TAKE) / (TAKE - 1))[None, :, None, None]
    rv = (keys[:, :1] + (keys[:, 1:] - keys[:, :1]) * t).reshape(-1, j, 3)[:n]
    m = Motion(CANONICAL, quat.from_rotvec(rv), np.zeros((n, 3)), 30.0)
    pos = world_positions(m)
    return ((pos - pos[:, :1]) / 1.75).astype(np.float32)
