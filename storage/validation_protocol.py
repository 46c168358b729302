"""The robustness protocol: random frames, cameras and drawing errors asked through the window's
query path, and the hits they score (the figures are kept by :mod:`sketchanim.storage.validation`).

The protocol (the paper's Sect. 5.2, as ``bench/robustness.py`` runs it): frames drawn uniformly
from every take at least :data:`MARGIN_S` from both ends; each frame's body-frame pose seen from a
random camera (azimuth uniform, elevation uniform on the sphere between -30 and 60 deg),
projected orthographically onto a figure :data:`CANVAS_HEIGHT` pixels tall; every 2D joint moved
uniformly within a disc of radius ``level`` x the figure's height (the drawing error, 2 % and
5 %); the left/right labels of arms and of legs each exchanged with probability 1/2; the drawing
asked through :meth:`sketchanim.storage.library.Library.query` with
:meth:`SketchQuery.of_pose <sketchanim.core.sketchquery.SketchQuery.of_pose>` (the window's path).

A trial's hits:

- pose hit@k: one of the first k results has a 3D pose within :data:`POSE_RADIUS` of stature of
  the true pose (mean joint distance after centring the pelvis and the best turn about the
  vertical, mirror allowed: :func:`sketchanim.core.consensus.turned_distance`);
- take hit@1: the first result is the same take within :data:`TAKE_WINDOW_S` of the true frame.

Every level re-seeds the generator with the same seed, so both levels ask about the same frames
from the same cameras and differ only by the drawing error; with the same seed and ``n`` the
queries are those of ``bench/robustness.py`` on the same library.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from sketchanim.core import camera as _cam
from sketchanim.core.consensus import turned_distance
from sketchanim.core.match import MatchError
from sketchanim.core.pose2d import Pose2D, from_points
from sketchanim.core.skeleton import CANONICAL_INDEX
from sketchanim.core.sketchquery import SketchQuery

from sketchanim import __version__

from .projectdoc import database_sha256

LEVELS = (0.02, 0.05)  # drawing error, fraction of the figure's height
DEFAULT_N = 300  # trials per level: about 1 minute on the starter library (see sketchanim validate)
DEFAULT_SEED = 1
TOP_K = 10  # results asked for: hit@10 reads them all
MARGIN_S = 0.5  # query frames at least this far from a take's ends
POSE_RADIUS = 0.05  # a pose hit: within this fraction of stature
TAKE_WINDOW_S = 0.5  # a take hit: the same take within this many seconds
CANVAS_HEIGHT = 400.0  # pixels of stature on the drawing
ELEVATION_DEG = (-30.0, 60.0)
QUERY_JOINTS = [CANONICAL_INDEX[n] for n in (
    "pelvis", "collar", "neck", "head", "l_shoulder", "l_elbow", "l_hand", "r_shoulder", "r_elbow",
    "r_hand", "l_hip", "l_knee", "l_foot", "r_hip", "r_knee", "r_foot")]
METRICS = ("pose_hit@1", "pose_hit@10", "take_hit@1")
PROTOCOL_NAME = "sketchanim.robustness/1"  # changes whenever this protocol changes


def level_key(level: float) -> str:
    """The JSON key of a drawing-error level: ``0.02 -> "0.02"``."""
    return f"{float(level):g}"


def eligible_frames(lengths: Sequence[int], fps: Sequence[float], split: str = "all") -> tuple[np.ndarray, np.ndarray]:
    """Every (take, frame) at least :data:`MARGIN_S` from both ends of its take.

    Parameters
    ----------
    lengths : sequence of int
        Frames of each take, in the library's clip order.
    fps : sequence of float
        Each take's frame rate.
    split : {"all", "tune", "test"}
        ``tune`` / ``test`` keep the frames of alternating one-second blocks (offset by the take
        so that both halves cover every take): ``bench/robustness.py``'s held-out halves.

    Returns
    -------
    takes, frames : int64 arrays [E]
        Take index (into ``lengths``) and 0-based frame, in take then frame order.
    """
    takes, frames = [], []
    for c, (n, f) in enumerate(zip(lengths, fps)):
        m = math.ceil(MARGIN_S * f)
        if n > 2 * m:
            fr = np.arange(m, n - m, dtype=np.int64)
            if split != "all":
                block = (np.floor(fr / f).astype(np.int64) + c) % 2
                fr = fr[block == (0 if split == "tune" else 1)]
            takes.append(np.full(len(fr), c, np.int64))
            frames.append(fr)
    if not takes:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(takes), np.concatenate(frames)


def make_queries(lengths: Sequence[int], fps: Sequence[float], n: int, rng: np.random.Generator,
                 split: str = "all") -> list[tuple[int, int]]:
    """``n`` distinct (take index, frame) pairs drawn uniformly from :func:`eligible_frames`
    (all of them, shuffled, when fewer are eligible)."""
    takes, frames = eligible_frames(lengths, fps, split)
    pick = rng.choice(len(takes), min(int(n), len(takes)), replace=False)
    return [(int(takes[i]), int(frames[i])) for i in pick]


def random_camera(rng: np.random.Generator) -> tuple[float, float]:
    """Azimuth uniform in [-pi, pi), elevation uniform on the sphere within :data:`ELEVATION_DEG`;
    radians."""
    az = rng.uniform(-np.pi, np.pi)
    lo, hi = (math.sin(math.radians(e)) for e in ELEVATION_DEG)
    return float(az), math.asin(rng.uniform(lo, hi))


def sketch_of(pose3d: np.ndarray, az: float, el: float, level: float, rng: np.random.Generator,
              distort: Callable[[np.ndarray], np.ndarray] | None = None) -> tuple[Pose2D, int]:
    """The drawing of a body-frame pose: projected, jittered, left/right labels shuffled.

    Parameters
    ----------
    pose3d : array [18, 3]
        Body-frame joint positions (units of stature).
    az, el : float
        Camera azimuth and elevation, radians.
    level : float
        Drawing error: each joint moves uniformly within a disc of radius ``level`` x the
        figure's height (:data:`CANVAS_HEIGHT` pixels).
    rng : numpy.random.Generator
    distort : callable, optional
        Applied to the projected points [18, 2] (pixels) before the jitter (a benchmark's other
        drawing errors).

    Returns
    -------
    Pose2D, int
        The drawing (the joints of :data:`QUERY_JOINTS`, l/r unknown) and the labels exchanged
        (1 arms, 2 legs, 3 both).
    """
    pts = _cam.project(pose3d, az, el) * CANVAS_HEIGHT + 500.0
    if distort is not None:
        pts = distort(pts)
    r = level * CANVAS_HEIGHT * np.sqrt(rng.random(len(pts)))
    t = rng.random(len(pts)) * 2 * np.pi
    pts = pts + np.stack([r * np.cos(t), r * np.sin(t)], -1)
    keep = np.full((18, 2), np.nan)
    keep[QUERY_JOINTS] = pts[QUERY_JOINTS]
    sa, sl = rng.random() < 0.5, rng.random() < 0.5
    return from_points(keep).swapped(sa, sl), int(sa) + 2 * int(sl)


def score_results(takes: np.ndarray, frames: np.ndarray, poses: np.ndarray, take: int, frame: int,
                  fps: float, true_pose: np.ndarray) -> np.ndarray:
    """The hits of one trial's ranked results.

    Parameters
    ----------
    takes, frames : int arrays [R]
        Each result's take index and frame, best first.
    poses : array [R, 18, 3]
        Each result's body-frame pose.
    take, frame, fps : int, int, float
        The true take, frame and that take's frame rate.
    true_pose : array [18, 3]

    Returns
    -------
    float64 [4]
        take hit@1, take hit@10, pose hit@1, pose hit@10 (each 0 or 1).
    """
    takes, frames = np.asarray(takes), np.asarray(frames)
    same = (takes == take) & (np.abs(frames - frame) / fps <= TAKE_WINDOW_S)
    close = turned_distance(poses, true_pose) <= POSE_RADIUS if len(takes) else np.zeros(0, bool)
    return np.array([same[:1].any(), same[:10].any(), close[:1].any(), close[:10].any()], np.float64)


@dataclass(frozen=True)
class Trial:
    """One asked drawing: level, take index, frame, camera (radians), hits (:func:`score_results`)
    and the query's wall time (ms)."""

    level: float
    take: int
    frame: int
    azimuth: float
    elevation: float
    hits: tuple[float, float, float, float]
    ms: float


def _now_utc() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def measure(lib, n: int = DEFAULT_N, *, seed: int = DEFAULT_SEED, levels: Sequence[float] = LEVELS,
            library_sha256: str | None = None, progress: Callable[[Trial], None] | None = None) -> dict:
    """Run the protocol on a library; returns the ``validation`` object of a report.

    Parameters
    ----------
    lib : sketchanim.storage.library.Library
    n : int
        Trials per level (fewer when the library has fewer eligible frames: ``trials`` says).
    seed : int
    levels : sequence of float
        Drawing errors, fractions of the figure's height.
    library_sha256 : str, optional
        The library's content identity (default :func:`database_sha256` of its database).
    progress : callable, optional
        Called with every :class:`Trial` as it ends.

    Returns
    -------
    dict
        ``trials`` (all levels together), ``trials_per_level``, ``date`` (UTC, ISO 8601),
        ``library_sha256``, ``pose_hit@1`` / ``pose_hit@10`` / ``take_hit@1`` as ``{level: rate}``,
        ``standard_error`` (the binomial ``sqrt(p (1 - p) / n)`` of each, same shape), ``seed``,
        ``seconds``, ``median_query_ms``, ``clips``, ``snapshots``, ``failed_queries`` (a query the
        engine refused, counted as a miss), ``database_path`` (resolved), ``software_version``
        (``sketchanim.__version__``), ``protocol_name`` (:data:`PROTOCOL_NAME`), ``protocol``
        (one sentence) and ``"stale": false``.

    Raises
    ------
    ValueError
        ``n`` below 1, or no take is longer than twice :data:`MARGIN_S`.
    """
    if int(n) < 1:
        raise ValueError(f"the number of trials per level must be at least 1, not {n}")
    infos = lib.clips()
    lengths = [c.n_frames for c in infos]
    fps = [float(c.fps) for c in infos]
    pos_of = {c.id: k for k, c in enumerate(infos)}
    if not len(eligible_frames(lengths, fps)[0]):
        raise ValueError(f"{lib.path}: no take is longer than {2 * MARGIN_S:g} s: nothing to measure")
    sha = library_sha256 if library_sha256 is not None else database_sha256(lib.db())
    t0 = time.perf_counter()
    rates = {m: {} for m in METRICS}
    errors = {m: {} for m in METRICS}
    ms_all: list[float] = []
    failed = 0
    per_level = 0
    for level in levels:
        rng = np.random.default_rng(seed)
        queries = make_queries(lengths, fps, n, rng)
        per_level = len(queries)
        hits = np.zeros(4)
        for take, frame in queries:
            az, el = random_camera(rng)
            true_pose = np.asarray(lib.body_positions(infos[take].id)[frame], np.float64)
            pose, _ = sketch_of(true_pose, az, el, level, rng)
            t1 = time.perf_counter()
            try:
                results = lib.query(SketchQuery.of_pose(pose, TOP_K)).results
            except MatchError:  # a drawing the engine refuses is a miss, and counted
                results, failed = (), failed + 1
            ms = (time.perf_counter() - t1) * 1e3
            ms_all.append(ms)
            rt = np.array([pos_of.get(r.clip_id, -1) for r in results], np.int64)
            rf = np.array([r.frame for r in results], np.int64)
            rp = (np.stack([np.asarray(lib.body_positions(r.clip_id)[r.frame], np.float64) for r in results])
                  if results else np.zeros((0, 18, 3)))
            h = score_results(rt, rf, rp, take, frame, fps[take], true_pose)
            hits += h
            if progress is not None:
                progress(Trial(float(level), take, frame, az, el, tuple(float(x) for x in h), ms))
        rate = hits / max(1, len(queries))
        key = level_key(level)
        for m, p in zip(METRICS, (rate[2], rate[3], rate[0])):
            rates[m][key] = float(p)
            errors[m][key] = math.sqrt(p * (1 - p) / max(1, len(queries)))
    return {"trials": per_level * len(levels), "trials_per_level": per_level, "date": _now_utc(),
            "library_sha256": sha, **rates, "standard_error": errors, "seed": int(seed),
            "seconds": round(time.perf_counter() - t0, 1),
            "median_query_ms": round(float(np.median(ms_all)), 1) if ms_all else None,
            "clips": len(infos), "snapshots": int(lib.n_snapshots), "failed_queries": failed,
            "database_path": str(Path(lib.path).resolve()),
            "software_version": __version__, "protocol_name": PROTOCOL_NAME,
            "protocol": (f"random frames at least {MARGIN_S:g} s from a take's ends, random cameras (elevation "
                         f"{ELEVATION_DEG[0]:g} to {ELEVATION_DEG[1]:g} deg), every joint moved up to the level x "
                         f"figure height, left/right labels shuffled, asked through Library.query (top {TOP_K}); "
                         f"pose hit: within {POSE_RADIUS:g} of stature; take hit: the same take within "
                         f"{TAKE_WINDOW_S:g} s"),
            "stale": False}
