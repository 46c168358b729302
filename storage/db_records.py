"""The snapshot database's records: a clip prepared for writing (:class:`PreparedClip`, made by
:func:`prepare_clip` in a worker), every snapshot as arrays (:class:`SnapshotArrays`) and one
clip's row (:class:`ClipInfo`)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sketchanim.core import snapshots as snap
from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import N_CANONICAL

from .db_blobs import motion_arrays, prepared_motion_digest

LIBRARIES = ("starter", "user")


# --------------------------------------------------------------------------- prepared clips


@dataclass(frozen=True, eq=False)
class PreparedClip:
    """A clip ready to be written: every array already packed (picklable, made in a worker).

    Attributes
    ----------
    source : dict
        Column values of the ``sources`` row (without ``id`` and ``imported_at``).
    clip : dict
        Column values of the ``clips`` row (without ``id`` and ``source_id``).
    arrays : dict
        ``name -> (dtype, shape JSON, bytes)`` for ``clip_arrays``.
    snap_frames : int32 array [S]
    snap_positions : float32 array [S, 18, 3]
        Body-frame positions (pelvis at the origin, facing +Z, height 1).
    snap_yaw : float32 array [S]
    snap_pelvis : float32 array [S, 3]
    """

    source: dict
    clip: dict
    arrays: dict
    snap_frames: np.ndarray
    snap_positions: np.ndarray
    snap_yaw: np.ndarray
    snap_pelvis: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.clip["n_frames"])

    @property
    def n_snapshots(self) -> int:
        return int(self.snap_frames.shape[0])


def compute_snapshots(
    positions: np.ndarray, rotations: np.ndarray | None, height: float, mean_deg: float, max_deg: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(frames int32 [S], body float32 [S,18,3], yaw float32 [S], pelvis float32 [S,3])``."""
    frames = snap.select_frames(rotations=rotations, positions=positions, mean_deg=mean_deg, max_deg=max_deg)
    body, yaw, pelvis = snap.normalise(positions, frames, height)
    return frames.astype(np.int32), body, yaw, pelvis


def prepare_clip(
    clip: CanonicalClip,
    *,
    sha256: str,
    path: str | None = None,
    name: str | None = None,
    library: str = "user",
    size_bytes: int | None = None,
    asf_path: str | None = None,
    asf_sha256: str | None = None,
    licence: str | None = None,
    mean_deg: float = snap.DEFAULT_MEAN_DEG,
    max_deg: float = snap.DEFAULT_MAX_DEG,
) -> PreparedClip:
    """Snapshots, stature and packed arrays of ``clip`` (pure numpy; no database needed)."""
    if library not in LIBRARIES:
        raise ValueError(f"library must be one of {LIBRARIES}, got {library!r}")
    path = clip.source if path is None else str(path)
    motion = clip.motion
    if motion is not None and motion.skeleton.n_joints != N_CANONICAL:
        raise ValueError(f"{path}: clip motion is not on the canonical skeleton")
    try:
        height = snap.stature(offsets=motion.skeleton.offsets if motion is not None else None, positions=clip.positions)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    rotations = motion.rotations if motion is not None else None
    frames, body, yaw, pelvis = compute_snapshots(clip.positions, rotations, height, mean_deg, max_deg)
    arrays = motion_arrays(clip)
    source = {
        "path": path,
        "abs_path": os.path.abspath(path),
        "sha256": sha256,
        "format": clip.kind,
        "size_bytes": size_bytes,
        "asf_path": asf_path,
        "asf_sha256": asf_sha256,
        "mapping": json.dumps(dict(clip.mapping)),
        "units": clip.units,
        "scale_to_m": float(clip.scale_to_m),
        "up_axis": clip.up_axis,
        "fps": clip.fps,
        "licence": licence,
        "warnings": json.dumps(list(clip.warnings)),
    }
    row = {
        "name": name if name is not None else Path(path).stem,
        "n_frames": clip.n_frames,
        "fps": clip.fps,
        "duration": clip.duration,
        "library": library,
        "stature": height,
        "n_snapshots": int(frames.shape[0]),
        "snapshot_mean_deg": float(mean_deg),
        "snapshot_max_deg": float(max_deg),
        "motion_sha256": prepared_motion_digest(arrays),
    }
    return PreparedClip(source, row, arrays, frames, body, yaw, pelvis)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class SnapshotArrays:
    """Every snapshot of a database, as contiguous arrays (row ``i`` is one snapshot).

    Attributes
    ----------
    positions : float32 array [N, 18, 3]
        Body-frame joint positions: pelvis at the origin, facing +Z, height 1 (divided by the
        clip's stature), canonical joint order.
    clip_ids : int32 array [N]
        ``clips.id`` of each snapshot (non-decreasing).
    frames : int32 array [N]
        0-based frame in the source file (its own frame rate).
    yaw : float32 array [N]
        Heading removed (radians about +Y): world = ``R_y(yaw) @ p * stature + pelvis``.
    pelvis : float32 array [N, 3]
        World pelvis position (metres).
    """

    positions: np.ndarray
    clip_ids: np.ndarray
    frames: np.ndarray
    yaw: np.ndarray
    pelvis: np.ndarray

    def __len__(self) -> int:
        return int(self.clip_ids.shape[0])


@dataclass(frozen=True)
class ClipInfo:
    """One row of :meth:`Database.clips`."""

    id: int
    source_id: int
    source: str
    sha256: str
    format: str
    name: str
    n_frames: int
    fps: float
    duration: float
    library: str
    stature: float
    n_snapshots: int
