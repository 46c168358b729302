"""Canonical 3D poses from the shared motion capture, for sketch benchmarks and tests.

Uses the project's loader (``sketchanim.storage.loader.load_clip``) when it is available and
works; otherwise reads the ``cmu-iclone`` BVH files with ``bvhio`` and maps the 18 canonical
joints from their ``CC_Base_*`` names here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sketchanim.core.skeleton import CANONICAL_NAMES

# Canonical joint -> Character Creator bone (what the project's mapping makes of CC_Base_*).
CC_MAP = {
    "pelvis": "CC_Base_Pelvis", "spine_lower": "CC_Base_Spine01", "spine_upper": "CC_Base_Spine02",
    "collar": ("CC_Base_Spine02", "CC_Base_NeckTwist01", 0.77), "neck": "CC_Base_NeckTwist01",
    "head": "CC_Base_Head",
    "l_shoulder": "CC_Base_L_Upperarm", "l_elbow": "CC_Base_L_Forearm", "l_hand": "CC_Base_L_Hand",
    "r_shoulder": "CC_Base_R_Upperarm", "r_elbow": "CC_Base_R_Forearm", "r_hand": "CC_Base_R_Hand",
    "l_hip": "CC_Base_L_Thigh", "l_knee": "CC_Base_L_Calf", "l_foot": "CC_Base_L_Foot",
    "r_hip": "CC_Base_R_Thigh", "r_knee": "CC_Base_R_Calf", "r_foot": "CC_Base_R_Foot",
}
# The collar sits at shoulder height, between the chest and the neck base (as the project's
# mapping places it: the trunk point nearest where the clavicles start).


def _bvhio_frames(path: Path, frames) -> np.ndarray:
    import bvhio

    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    out = np.zeros((len(frames), len(CANONICAL_NAMES), 3))

    def at(j):
        return np.array([j.PositionWorld.x, j.PositionWorld.y, j.PositionWorld.z])

    for k, f in enumerate(frames):
        root.loadPose(int(f))
        for i, n in enumerate(CANONICAL_NAMES):
            m = CC_MAP[n]
            if isinstance(m, tuple):
                out[k, i] = (1 - m[2]) * at(joints[m[0]]) + m[2] * at(joints[m[1]])
            else:
                out[k, i] = at(joints[m])
    return out * 0.01  # centimetres, already Y up after the root's rotation


def n_frames(path: Path) -> int:
    """Frame count from the BVH header (cheap)."""
    with open(path) as fh:
        for line in fh:
            if line.strip().lower().startswith("frames:"):
                return int(line.split(":")[1])
    raise ValueError(f"{path}: no Frames: line")


def sample_poses(paths, per_file: int, rng: np.random.Generator, use_loader: bool = True):
    """``per_file`` random frames (skipping the prepended T-pose frame 0) from each file.

    Returns
    -------
    positions : float array [N, 18, 3] metres, Y up
    labels : list of (file name, frame)
    source : str  -- "loader" or "bvhio"
    """
    poses, labels, source = [], [], "bvhio"
    for p in paths:
        p = Path(p)
        clip = None
        if use_loader:
            try:
                from sketchanim.storage.loader import load_clip
                clip = load_clip(p)
                source = "loader"
            except Exception:  # the loader may not exist yet in this checkout
                clip = None
        total = clip.n_frames if clip is not None else n_frames(p)
        frames = np.sort(rng.choice(np.arange(1, total), size=min(per_file, total - 1), replace=False))
        if clip is not None:
            poses.append(np.asarray(clip.positions)[frames])
        else:
            poses.append(_bvhio_frames(p, frames))
        labels += [(p.name, int(f)) for f in frames]
    return np.concatenate(poses), labels, source
