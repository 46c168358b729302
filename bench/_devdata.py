"""Development motion data for the matching benches, until storage's loader and database land.

Reads the CMU takes converted to the Character Creator skeleton (``cmu-iclone/*.bvh``) with
``bvhio``, maps 18 joints by name, and caches world positions (metres, Y up) under
``bench/out/``. Also holds the body-frame normalisation the snapshot database applies
(pelvis at the origin, stature 1, yaw removed so the pelvis faces +Z), so the benches can
build pseudo-snapshot databases (every 4th frame) from real motion.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "bench" / "out"

# canonical joint -> CC_Base joint (head: the skull base, extrapolated below to the head centre)
_CC_MAP = {
    "pelvis": "CC_Base_Hip",
    "spine_lower": "CC_Base_Waist",
    "spine_upper": "CC_Base_Spine02",
    "collar": "CC_Base_NeckTwist01",
    "neck": "CC_Base_NeckTwist02",
    "head": "CC_Base_Head",
    "l_shoulder": "CC_Base_L_Upperarm",
    "l_elbow": "CC_Base_L_Forearm",
    "l_hand": "CC_Base_L_Hand",
    "r_shoulder": "CC_Base_R_Upperarm",
    "r_elbow": "CC_Base_R_Forearm",
    "r_hand": "CC_Base_R_Hand",
    "l_hip": "CC_Base_L_Thigh",
    "l_knee": "CC_Base_L_Calf",
    "l_foot": "CC_Base_L_Foot",
    "r_hip": "CC_Base_R_Thigh",
    "r_knee": "CC_Base_R_Calf",
    "r_foot": "CC_Base_R_Foot",
}


def mocap_root() -> Path:
    return Path(os.environ.get("SKETCHANIM_TEST_DATA", REPO.parent / "shared" / "mocap")).resolve()


def _read_iclone(path: Path) -> tuple[np.ndarray, float]:
    import bvhio

    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    order = [joints[_CC_MAP[n]] for n in CANONICAL_NAMES]
    nf = len(root.Keyframes)
    out = np.empty((nf, 18, 3), np.float64)
    for f in range(nf):
        root.loadPose(f)
        for j, jt in enumerate(order):
            p = jt.PositionWorld
            out[f, j] = (p.x, p.y, p.z)
    out *= 0.01  # cm -> m
    # the CC head joint sits at the skull base: move it up to about the head centre
    h, n = CANONICAL_INDEX["head"], CANONICAL_INDEX["neck"]
    out[:, h] = out[:, h] + 1.5 * (out[:, h] - out[:, n])
    with open(path) as fh:
        for line in fh:
            if line.startswith("Frame Time"):
                ft = float(line.split(":")[1])
                break
    return out, 1.0 / ft


def load_iclone(limit: int | None = None) -> list[tuple[str, np.ndarray, float]]:
    """All cmu-iclone takes as ``(name, world positions [F,18,3] m, fps)``, frame 0 (T-pose) dropped."""
    OUT.mkdir(parents=True, exist_ok=True)
    cache = OUT / "iclone_positions.npz"
    files = sorted((mocap_root() / "cmu-iclone").glob("*.bvh"))
    if cache.is_file():
        z = np.load(cache, allow_pickle=False)
        names = list(z["names"])
        clips = [(str(n), z[f"p{i}"], float(z["fps"][i])) for i, n in enumerate(names)]
    else:
        clips = []
        for i, f in enumerate(files):
            pos, fps = _read_iclone(f)
            clips.append((f.stem, pos[1:], fps))
            print(f"  read {f.name}: {len(pos)} frames", flush=True)
        np.savez(cache, names=np.array([c[0] for c in clips]), fps=np.array([c[2] for c in clips]),
                 **{f"p{i}": c[1] for i, c in enumerate(clips)})
    return clips[:limit] if limit else clips


def stature(world: np.ndarray) -> float:
    """Per-clip stature (m): leg + trunk + neck chain lengths, median over frames."""
    J = CANONICAL_INDEX
    def seg(a, b):
        return np.linalg.norm(world[:, J[a]] - world[:, J[b]], axis=-1)
    leg = 0.5 * (seg("l_hip", "l_knee") + seg("l_knee", "l_foot") + seg("r_hip", "r_knee") + seg("r_knee", "r_foot"))
    trunk = seg("pelvis", "spine_lower") + seg("spine_lower", "spine_upper") + seg("spine_upper", "collar")
    top = seg("collar", "neck") + seg("neck", "head")
    return float(np.median(leg + trunk + top) * 1.08)  # foot joint is at the ankle, head joint mid-head


def normalise(world: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Body frame: pelvis at the origin, stature 1, yaw removed (pelvis faces +Z).

    Returns ``(positions [F,18,3] float32, yaw [F] radians)`` where rotating the body-frame pose
    by ``yaw`` about +Y gives back the world orientation.
    """
    J = CANONICAL_INDEX
    p = (world - world[:, :1]) / height
    left = (p[:, J["l_hip"]] - p[:, J["r_hip"]]) + (p[:, J["l_shoulder"]] - p[:, J["r_shoulder"]])
    # forward = left x up, with up = +Y: (lx, ly, lz) x (0,1,0) = (-lz, 0, lx)
    fx, fz = -left[:, 2], left[:, 0]
    yaw = np.arctan2(fx, fz)
    c, s = np.cos(-yaw), np.sin(-yaw)
    x, z = p[..., 0], p[..., 2]
    out = p.copy()
    out[..., 0] = c[:, None] * x + s[:, None] * z
    out[..., 2] = -s[:, None] * x + c[:, None] * z
    return out.astype(np.float32), yaw


def pseudo_db(clips, step: int = 4):
    """Pseudo-snapshots: every ``step``-th frame of every clip, body-frame normalised.

    Returns ``(positions [N,18,3] f32, clip_ids [N], frames [N], fps per clip [C], full [C] list of
    normalised full-rate clips)``.
    """
    pos, cid, frm, fps, full = [], [], [], [], []
    for i, (_, world, f) in enumerate(clips):
        n, _ = normalise(world, stature(world))
        full.append(n)
        idx = np.arange(0, len(n), step)
        pos.append(n[idx]); cid.append(np.full(len(idx), i)); frm.append(idx); fps.append(f)
    return (np.concatenate(pos), np.concatenate(cid).astype(np.int32),
            np.concatenate(frm).astype(np.int32), np.array(fps), full)
