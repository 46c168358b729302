"""A library like a user's held-out one, for ``bench/robustness.py --harsh``.

The held-out run of issue 20 used a library imported at 30 fps (about 9.6 frames per snapshot)
that held one movement in many styles and directions. This module builds the nearest thing from
the shared mocap folder:

- every take of :data:`FOLDERS` (the CMU takes on the Character Creator skeleton, the CMU
  Acclaim takes, their BVH conversions, the other BVH and ASF/AMC conventions) imported with the
  project's importer (:func:`sketchanim.storage.importer.import_paths`: mapping, units, the
  15/45 degree snapshot rule), each resampled to ``fps`` as it is loaded (:class:`ResampledLoad`:
  the frame nearest each ``1 / fps`` step, the canonical motion taken at the same frames), so
  the 120 fps Acclaim takes arrive as 30 fps takes;
- the same take in several formats side by side (``cmu-iclone/002_01.bvh``,
  ``cmu-asfamc/02/02_01.amc``, its CRLF copy and ``retargeted-common-skeleton/02_01.bvh`` with
  subject 01's bone lengths; 01_01, 05_01-05_20, 07_05 and 16_15 the same way: see the mocap
  README, "Same take in two formats"): the near-ties of "one movement in several takes";
- optionally (``distractors``) positions-only copies of every take through the database API
  (:func:`add_distractors`: mirrored or not, proportions changed by up to +-10 % per bone kind,
  a smooth +-2 cm wobble, snapshot thresholds of 2 degrees) until that many snapshots are
  added: the scale of the latency bench's 200k augmented snapshots, as clips a query can return.

:func:`twin_key` names the CMU take a clip shows, whatever its format, for the "same take in any
format" hit; :class:`Trials` draws the bench's frames and cameras from the real takes (never a
distractor) and scores a trial's results. Non-human files (the crab, the elephant) and one-frame files are refused by the
importer and listed.
"""

from __future__ import annotations

import hashlib
import os
import re
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import CANONICAL_NAMES, CANONICAL_PARENTS, MIRROR_INDEX, Motion
from sketchanim.storage import validation

REPO = Path(__file__).resolve().parents[1]
#: Folders of the shared mocap imported into the held-out-like library.
FOLDERS = ("cmu-iclone", "cmu-asfamc", "cmu-bvh-variants", "bvh-other", "asfamc-other")
DEFAULT_FPS = 30.0
DISTRACTOR_DEG = 2.0  # snapshot thresholds of the distractor copies (nearly every 30 fps frame)

_TAKE = re.compile(r"(\d{1,3})_(\d{1,2})$")
#: Files whose name does not say their CMU take (mocap README / MANIFEST.tsv).
_ALIASES = {"crlf-variant/walk_01": (2, 1), "imusim/walk": (16, 15)}


def resample_indices(n_frames: int, fps: float, target: float) -> np.ndarray:
    """Frames ``int64 [K]`` nearest to every ``1 / target`` s of a take of ``n_frames`` frames at
    ``fps`` (each once, ascending); every frame when ``fps <= target`` (nothing is invented)."""
    if fps <= target * 1.001:
        return np.arange(n_frames, dtype=np.int64)
    t = np.arange(0.0, (n_frames - 1) / fps + 1e-9, 1.0 / target)
    idx = np.clip(np.rint(t * fps).astype(np.int64), 0, n_frames - 1)
    return np.unique(idx)


def resample_clip(clip: CanonicalClip, target: float) -> CanonicalClip:
    """``clip`` at ``target`` fps: its positions and canonical motion at :func:`resample_indices`
    (a clip at ``target`` fps or slower comes back as it is)."""
    idx = resample_indices(clip.n_frames, clip.fps, target)
    if len(idx) == clip.n_frames:
        return clip
    m = clip.motion
    motion = None if m is None else Motion(
        m.skeleton, m.rotations[idx], m.root_positions[idx], float(target),
        None if m.translations is None else m.translations[idx])
    return replace(clip, positions=clip.positions[idx], fps=float(target), motion=motion)


@dataclass(frozen=True)
class ResampledLoad:
    """The importer's ``load``: :func:`sketchanim.storage.importer.default_load` (its own unit
    rule per file), then :func:`resample_clip` to ``fps``. Picklable, for the import's workers."""

    fps: float = DEFAULT_FPS

    def __call__(self, path: str) -> CanonicalClip:
        from sketchanim.storage.importer import default_load

        return resample_clip(default_load(path), self.fps)


def twin_key(source: str) -> tuple | None:
    """The CMU take ``(subject, take)`` a clip's source file shows, in any of the shared formats
    (``001_01.bvh``, ``01_01.amc``, ``scaled_131_01.bvh``, the CRLF ``walk_01.amc``...); None
    for a file that names no take, and for a distractor copy (its source has ``#``)."""
    if "#" in source:
        return None
    p = Path(source)
    alias = _ALIASES.get(f"{p.parent.name}/{p.stem}")
    if alias is not None:
        return alias
    m = _TAKE.search(p.stem)
    return (int(m.group(1)), int(m.group(2))) if m else None


def _proportioned(pos: np.ndarray, factors: dict[str, float]) -> np.ndarray:
    """World positions ``[F, 18, 3]`` with every bone (joint -> parent, canonical tree) scaled by
    its kind's factor (``"upper_arm"`` style names of :func:`_bone_kind`), children following."""
    out = pos.copy()
    for j in range(1, len(CANONICAL_PARENTS)):  # parents come before children
        p = int(CANONICAL_PARENTS[j])
        out[:, j] = out[:, p] + (pos[:, j] - pos[:, p]) * factors.get(_bone_kind(j), 1.0)
    return out


def _bone_kind(j: int) -> str:
    name = CANONICAL_NAMES[j]
    return name[2:] if name[:2] in ("l_", "r_") else name


def add_distractors(db, target: int, seed: int = 0) -> int:
    """Add positions-only copies of every clip of ``db`` until ``target`` snapshots are added.

    Copy ``v`` of a take is mirrored left/right when ``v`` is odd, has every bone kind scaled by
    its own U(0.9, 1.1) and a smooth per-joint wobble of +-2 cm; snapshots at
    :data:`DISTRACTOR_DEG`. Its source is ``<take's source>#d<v>`` (no :func:`twin_key`).

    Returns
    -------
    int
        Snapshots added.
    """
    from sketchanim.storage.db import prepare_clip

    rng = np.random.default_rng(seed)
    clips = [db.clip_motion(c.id, check=False) for c in db.clips()]
    kinds = sorted({_bone_kind(j) for j in range(1, len(CANONICAL_PARENTS))})
    total, v, t0 = 0, 0, time.perf_counter()
    while total < target and clips:
        for clip in clips:
            if total >= target:
                break
            pos = np.asarray(clip.positions, np.float64)
            if v % 2 == 1:
                pos = pos[:, MIRROR_INDEX] * np.array([-1.0, 1.0, 1.0])
            pos = _proportioned(pos, {k: rng.uniform(0.9, 1.1) for k in kinds})
            n = len(pos)
            tt = np.linspace(0, 1, n)[:, None, None]
            ph = rng.uniform(0, 2 * np.pi, (1, 18, 3))
            fr = rng.uniform(0.5, 3.0, (1, 18, 3)) * max(1.0, n / clip.fps / 4)
            pos = pos + 0.02 * np.sin(2 * np.pi * fr * tt + ph)
            c = CanonicalClip(positions=pos.astype(np.float32), fps=clip.fps, source=f"{clip.source}#d{v}",
                              kind=clip.kind, motion=None, mapping=clip.mapping, units=clip.units,
                              scale_to_m=clip.scale_to_m, up_axis=clip.up_axis, warnings=())
            sha = hashlib.sha256(f"bench-harsh:{v}:{clip.source}".encode()).hexdigest()
            prep = prepare_clip(c, sha256=sha, mean_deg=DISTRACTOR_DEG, max_deg=DISTRACTOR_DEG)
            room = target - total
            if prep.n_snapshots > room:  # the last copy's snapshots cut to land on the target
                k = slice(0, room)
                prep = replace(prep, snap_frames=prep.snap_frames[k], snap_positions=prep.snap_positions[k],
                               snap_yaw=prep.snap_yaw[k], snap_pelvis=prep.snap_pelvis[k],
                               clip=dict(prep.clip, n_snapshots=room))
            db.add_prepared(prep)
            total += prep.n_snapshots
        v += 1
        print(f"  distractor copies {v}: {total:,} snapshots ({time.perf_counter() - t0:.0f} s)", flush=True)
    return total


def build_heldout(path: Path, root: Path, fps: float = DEFAULT_FPS, jobs: int = 2, distractors: int = 0) -> None:
    """Import :data:`FOLDERS` of ``root`` at ``fps`` into a new database at ``path`` (built beside
    it, then moved in place), with ``distractors`` distractor snapshots (:func:`add_distractors`)."""
    from sketchanim.storage.db import Database
    from sketchanim.storage.importer import import_paths

    tmp = path.with_name(path.name + ".building")
    for p in (tmp, Path(str(tmp) + "-wal"), Path(str(tmp) + "-shm")):
        p.unlink(missing_ok=True)
    t0 = time.perf_counter()
    with Database.open(tmp) as db:
        rep = import_paths(db, [root / f for f in FOLDERS if (root / f).exists()], jobs=jobs,
                           load=ResampledLoad(fps))
        print(f"imported {len(rep.imported)} takes at {fps:g} fps ({rep.frames:,} frames, {rep.snapshots:,} "
              f"snapshots; {len(rep.present)} duplicates, {len(rep.failed)} refused) in "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
        for o in rep.failed:
            print(f"  refused: {(o.reason or o.path).splitlines()[0][:160]}")
        if distractors:
            add_distractors(db, distractors)
        db.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    for suffix in ("-wal", "-shm"):
        Path(str(tmp) + suffix).unlink(missing_ok=True)
    os.replace(tmp, path)


def default_path(out: Path, fps: float, distractors: int) -> Path:
    """``<out>/harsh-<fps>fps[-d<distractors>].sqlite``."""
    return out / (f"harsh-{fps:g}fps" + (f"-d{distractors}" if distractors else "") + ".sqlite")


def mocap_root() -> Path:
    """The shared motion capture: ``$SKETCHANIM_TEST_DATA`` or ``../shared/mocap``."""
    return Path(os.environ.get("SKETCHANIM_TEST_DATA", REPO.parent / "shared" / "mocap")).resolve()


class Trials:
    """The library's real takes and the trials' frames and cameras."""

    def __init__(self, lib, n: int, seed: int, split: str):
        self.lib = lib
        infos = lib.clips()
        self.real = [c for c in infos if "#" not in c.source]
        self.twin = {c.id: twin_key(c.source) or ("clip", c.id) for c in infos}
        self.fps = {c.id: float(c.fps) for c in infos}
        self.body = {c.id: np.asarray(lib.body_positions(c.id), np.float64) for c in self.real}
        rng = np.random.default_rng(seed)
        qs = validation.make_queries([c.n_frames for c in self.real], [c.fps for c in self.real], n, rng, split)
        self.trials = [(self.real[t].id, f, *validation.random_camera(rng)) for t, f in qs]

    def pose(self, clip_id: int, frame: int) -> np.ndarray:
        b = self.body.get(clip_id)
        return b[frame] if b is not None else np.asarray(self.lib.body_positions(clip_id)[frame], np.float64)

    def hits(self, results, clip_id: int, frame: int) -> np.ndarray:
        """pose@1, pose@10, take@1, take*@1 of one trial's results."""
        if not results:
            return np.zeros(4)
        rc = np.array([r.clip_id for r in results], np.int64)
        rf = np.array([r.frame for r in results], np.int64)
        poses = np.stack([self.pose(r.clip_id, r.frame) for r in results])
        h = validation.score_results(rc, rf, poses, clip_id, frame, self.fps[clip_id], self.pose(clip_id, frame))
        r0 = results[0]
        twin = (self.twin[r0.clip_id] == self.twin[clip_id]
                and abs(r0.frame / self.fps[r0.clip_id] - frame / self.fps[clip_id]) <= validation.TAKE_WINDOW_S)
        return np.array([h[2], h[3], h[0], float(twin)])


__all__ = ["DEFAULT_FPS", "FOLDERS", "ResampledLoad", "Trials", "add_distractors", "build_heldout", "default_path",
           "mocap_root", "resample_clip", "resample_indices", "twin_key"]

