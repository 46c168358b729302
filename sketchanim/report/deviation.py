"""How far each block's retrieved frames are from their source file: ``blocks[].deviation_mm``.

FORMATS.md calls a ``retrieved`` frame "a source frame, only moved and turned by the root
alignment". :func:`block_deviations` measures it, per block of a composition:

1. each block's source file is read afresh as ``verify`` re-reads it
   (:func:`sketchanim.storage.verify.load_source`: the importer's own reading path, with the
   source joints the import mapped, the unit it decided for the skeleton, the up axis; the
   bundled starter clips from their assets), at the recorded absolute path of the import;
2. the source's joints at the block's retrieved frames are put where the composition put that
   block, by the alignment :func:`sketchanim.core.compose.compose` *recorded*
   (:class:`sketchanim.core.composed.BlockAlignment`: the turn about +Y and the move, and with
   common bone lengths the root translation's scale), not by a fit;
3. those are compared with the composition's exported joints (:attr:`Composed.positions`,
   metres) at the same frames: median and max over frames and joints, in millimetres.

Both bone-length modes are measured: the composition's own (``bone_lengths``) and the other,
composed again from the same timeline, clips, foot locking and placements. With ``"own"`` a
retrieved frame is its source frame to float32 storage rounding (about 1e-4 mm); with
``"common"`` it shows how far posing a block on the first block's bones moves its joints
(another actor's limbs, and the stored rotations' fit of a non-rigid source).

Entry per block (listed order)::

    {"median": 0.00004, "max": 0.00015, "bone_lengths": "own", "alignment": "recorded",
     "frames": 216, "worst_joint": "l_hand", "root_scale": 1.0,
     "common": {"median": 73.4, "max": 154.0, "frames": 216, "worst_joint": "r_hand",
                "root_scale": 1.0466}}

A block without a retrieved frame (resampled, or blended over its whole length) or whose
source cannot be read again has ``median`` and ``max`` null and a ``reason``.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from sketchanim.core.compose import BONE_LENGTHS, RETRIEVED, BlockPlacement, Composed, compose
from sketchanim.core.skeleton import CANONICAL_NAMES
from sketchanim.core.timeline import plays_retrieved

__all__ = ["add_deviations", "block_deviations", "deviation_of"]


def _other(mode: str) -> str:
    return "own" if mode == "common" else "common"


def _source_reader(db) -> Callable[[int], np.ndarray]:
    """``clip_id -> positions [F, 18, 3]`` of its source read afresh (cached per clip)."""
    from sketchanim.storage.verify import load_source

    rows = {r["id"]: r for r in db.sources()}
    units = db.skeleton_units()
    cache: dict[int, Any] = {}

    def read(clip_id: int):
        if clip_id not in cache:
            info = db.clip(clip_id)
            try:
                row = rows.get(info.source_id, {})
                path = row.get("abs_path") or row.get("path") or info.source
                # as verify re-reads it: the starter assets, else the file in the unit the import
                # decided for its skeleton, with the source joints the import mapped
                cache[clip_id] = load_source(info, path, units, row.get("mapping")).positions
            except Exception as exc:  # noqa: BLE001 - a file that no longer reads is stated, not a crash
                cache[clip_id] = f"its source {info.source} cannot be read again ({type(exc).__name__}: {str(exc)[:200]})"
        return cache[clip_id]

    return read


def _retrieved_frames(composed: Composed, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``(composed frames, source frames)`` of block ``k`` that are retrieved from it."""
    lay, b, prov = composed.layout, composed.timeline.blocks[k], composed.provenance
    src = next(i for i, s in enumerate(composed.sources) if (s.clip_id, s.path) == (b.clip_id, b.source))
    f0, n = int(lay.first[k]), int(lay.count[k])
    if n != b.n_frames:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    comp = f0 + np.arange(n)
    frames = b.from_frame + np.arange(n)
    keep = ((prov.kind[comp] == RETRIEVED) & (prov.source[comp, 0] == src) & (prov.frame[comp, 0] == frames))
    return comp[keep], frames[keep]


def deviation_of(composed: Composed, k: int, source_positions: np.ndarray) -> dict:
    """Deviation of block ``k``'s retrieved frames from ``source_positions [F, 18, 3]`` (the
    source read afresh), by the alignment ``composed`` recorded: ``{"median", "max",
    "frames", "worst_joint", "root_scale"}`` in millimetres, or median/max None and a
    ``reason``."""
    align = next((a for a in composed.alignments if a.block == k), None)
    comp, frames = _retrieved_frames(composed, k)
    b = composed.timeline.blocks[k]
    if align is None:
        return {"median": None, "max": None, "reason": "the composition recorded no alignment for this block"}
    if len(comp) == 0:
        why = ("it is resampled (played at another speed or frame rate)"
               if not plays_retrieved(b, int(composed.layout.count[k]), composed.fps)
               else "every frame of it is blended or interpolated")
        return {"median": None, "max": None, "frames": 0, "reason": f"no retrieved frame: {why}"}
    if frames.max() >= len(source_positions):
        return {"median": None, "max": None, "frames": 0,
                "reason": f"its source now has {len(source_positions)} frames, fewer than frame {int(frames.max())}"}
    src = source_positions[frames]
    placed = align.apply(src, src[:, 0])
    err = np.linalg.norm(placed - composed.positions[comp], axis=-1) * 1000.0  # [n, 18] mm
    worst = int(np.unravel_index(int(np.argmax(err)), err.shape)[1])
    return {"median": float(np.median(err)), "max": float(err.max()), "frames": int(len(comp)),
            "worst_joint": CANONICAL_NAMES[worst], "root_scale": float(align.root_scale)}


def _composed_as(composed: Composed, db, mode: str) -> Composed:
    """``composed`` composed again with ``bone_lengths=mode`` (same timeline, foot locking and
    stated placements)."""
    from sketchanim.storage.sequence import clip_motions

    if composed.bone_lengths == mode and composed.alignments:
        return composed
    placements = [BlockPlacement(r.block, r.stated_position, r.stated_facing_deg) for r in composed.placements]
    return compose(composed.timeline, clip_motions(composed.timeline, db, bone_lengths=mode),
                   foot_lock=composed.foot_lock, placements=placements, bone_lengths=mode)


def block_deviations(composed: Composed, db, *, read_source: Callable[[int], Any] | None = None) -> list[dict]:
    """``deviation_mm`` of every block of ``composed`` (listed order; see the module docstring).

    Parameters
    ----------
    composed : Composed
        The composition the report shows (its ``bone_lengths`` gives the headline figures).
    db : Database
        Open (read-only is enough): the clips' motions and their sources' recorded paths.
    read_source : callable, optional
        ``clip_id -> positions [F, 18, 3]`` (or a str: why it cannot be read); default reads
        the file afresh with the importer's loader.
    """
    mode = composed.bone_lengths if composed.bone_lengths in BONE_LENGTHS else "common"
    read = read_source or _source_reader(db)
    runs = {mode: _composed_as(composed, db, mode), _other(mode): _composed_as(composed, db, _other(mode))}
    out = []
    for k, b in enumerate(composed.timeline.blocks):
        src = read(b.clip_id)
        if isinstance(src, str):
            out.append({"median": None, "max": None, "bone_lengths": mode, "reason": src})
            continue
        entry = {**deviation_of(runs[mode], k, src), "bone_lengths": mode, "alignment": "recorded"}
        entry[_other(mode)] = deviation_of(runs[_other(mode)], k, src)
        out.append(entry)
    return out


def add_deviations(blocks: list[dict], composed: Composed, db) -> None:
    """Set ``entry["deviation_mm"]`` on each of the document's ``blocks`` entries (listed
    order) from :func:`block_deviations`; ``db`` an open Database or its path (opened
    read-only)."""
    from sketchanim.storage.db import Database

    if isinstance(db, Database):
        devs = block_deviations(composed, db)
    else:
        with Database.open(db, create=False, read_only=True) as opened:
            devs = block_deviations(composed, opened)
    for entry, dev in zip(blocks, devs):
        entry["deviation_mm"] = dev
