"""Known error rates of the pose search on a library: the robustness protocol and the stored figures.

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

The figures are kept in ``<data dir>/validation.json`` (:data:`STORE_FILENAME`), one record per
database file and content identity (:func:`sketchanim.storage.projectdoc.database_sha256`), not
in the database: measuring must not change the database file a report hashes and cites, and a
read-only or signed library can be measured too. :func:`cited` gives the report its
``validation`` object: the latest figures for this content (``"stale": false``), else the latest
measured on the same database file before it changed (``"stale": true``, with the identity they
were measured on), else None.
"""

from __future__ import annotations

import json
import math
import os
import re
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

from .atomic import atomic_write_text
from .jsonlimits import JsonInputError, load_json_file
from .paths import data_dir
from .projectdoc import database_sha256

__all__ = [
    "CANVAS_HEIGHT",
    "DEFAULT_N",
    "DEFAULT_SEED",
    "LEVELS",
    "MARGIN_S",
    "POSE_RADIUS",
    "QUERY_JOINTS",
    "STORE_FILENAME",
    "STORE_FORMAT",
    "TAKE_WINDOW_S",
    "TOP_K",
    "Trial",
    "ValidationStoreError",
    "cited",
    "eligible_frames",
    "level_key",
    "load_records",
    "make_queries",
    "measure",
    "random_camera",
    "score_results",
    "sketch_of",
    "store",
    "store_path",
]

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

STORE_FILENAME = "validation.json"
STORE_FORMAT = "sketchanim.validation-store/1"
STORE_MAX_BYTES = 8 * 1024 * 1024
STORE_MAX_RECORDS = 1000  # the oldest go first beyond this
METRICS = ("pose_hit@1", "pose_hit@10", "take_hit@1")
_HEX64 = re.compile(r"[0-9a-f]{64}")


class ValidationStoreError(ValueError):
    """The stored figures cannot be read or written; the message names the file and the place."""


def level_key(level: float) -> str:
    """The JSON key of a drawing-error level: ``0.02 -> "0.02"``."""
    return f"{float(level):g}"


# ----------------------------------------------------------------------------- the protocol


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
        engine refused, counted as a miss), ``database_path`` (resolved), ``protocol`` (one
        sentence) and ``"stale": false``.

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
            "protocol": (f"random frames at least {MARGIN_S:g} s from a take's ends, random cameras (elevation "
                         f"{ELEVATION_DEG[0]:g} to {ELEVATION_DEG[1]:g} deg), every joint moved up to the level x "
                         f"figure height, left/right labels shuffled, asked through Library.query (top {TOP_K}); "
                         f"pose hit: within {POSE_RADIUS:g} of stature; take hit: the same take within "
                         f"{TAKE_WINDOW_S:g} s"),
            "stale": False}


# ----------------------------------------------------------------------------- the stored figures


def store_path() -> Path:
    """``<data dir>/validation.json``."""
    return data_dir() / STORE_FILENAME


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_record(rec, at: str, where: str) -> None:
    def bad(field: str, why: str):
        raise ValidationStoreError(f"{where}: {at}.{field}: {why}")

    if not isinstance(rec, dict):
        raise ValidationStoreError(f"{where}: {at}: not an object")
    t = rec.get("trials")
    if not (isinstance(t, int) and not isinstance(t, bool) and t >= 1):
        bad("trials", f"{t!r} is not a whole number of at least 1")
    if not isinstance(rec.get("date"), str):
        bad("date", "missing or not text")
    for f in ("library_sha256",):
        if not (isinstance(rec.get(f), str) and _HEX64.fullmatch(rec[f])):
            bad(f, "missing or not a sha256 (64 lower-case hex digits)")
    if not isinstance(rec.get("database_path"), str):
        bad("database_path", "missing or not text")
    for m in METRICS:
        d = rec.get(m)
        if not isinstance(d, dict) or not d:
            bad(m, "missing or not an object of levels")
        for k, v in d.items():
            if not (_number(v) and 0.0 <= v <= 1.0):
                bad(f"{m}.{k}", f"{v!r} is not a rate between 0 and 1")


def load_records(path: str | os.PathLike | None = None) -> list[dict]:
    """The stored records (each a ``validation`` object with its ``database_path``), oldest first;
    ``[]`` when there is no store yet.

    Raises
    ------
    ValidationStoreError
        The file cannot be read, is not JSON, is another format or holds a record this program
        would not have written (the message names the file and the JSON path).
    """
    p = Path(path) if path is not None else store_path()
    try:
        doc = load_json_file(p, max_bytes=STORE_MAX_BYTES, what="the stored error rates")
    except FileNotFoundError:
        return []
    except JsonInputError as exc:
        raise ValidationStoreError(str(exc)) from None
    except OSError as exc:
        raise ValidationStoreError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not isinstance(doc, dict):
        raise ValidationStoreError(f"{p}: $: not an object")
    if doc.get("format") != STORE_FORMAT:
        raise ValidationStoreError(f"{p}: $.format: {doc.get('format')!r}, not {STORE_FORMAT!r}")
    recs = doc.get("records")
    if not isinstance(recs, list):
        raise ValidationStoreError(f"{p}: $.records: missing or not a list")
    for i, rec in enumerate(recs):
        _check_record(rec, f"$.records[{i}]", str(p))
    return recs


def _resolved(path) -> str:
    return str(Path(path).resolve())


def store(figures: dict, database_path: str | os.PathLike, path: str | os.PathLike | None = None) -> Path:
    """Keep ``figures`` (from :func:`measure`) for ``database_path``; returns the store's path.

    A record of the same database file and content identity is replaced; the others are kept
    (the oldest beyond :data:`STORE_MAX_RECORDS` go). The file is written atomically; a store
    that cannot be read is left as it is and refused (nothing stored is lost).

    Raises
    ------
    ValidationStoreError
    """
    p = Path(path) if path is not None else store_path()
    recs = load_records(p)
    rec = {k: v for k, v in figures.items() if k != "stale"}
    rec["database_path"] = _resolved(database_path)
    _check_record(rec, "the new record", str(p))
    keep = [r for r in recs if (r["database_path"], r["library_sha256"]) != (rec["database_path"], rec["library_sha256"])]
    keep = (keep + [rec])[-STORE_MAX_RECORDS:]
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, json.dumps({"format": STORE_FORMAT, "records": keep}, indent=1, allow_nan=False) + "\n")
    except OSError as exc:
        raise ValidationStoreError(f"{p}: cannot write ({exc.strerror or exc})") from None
    return p


def cited(database_path: str | os.PathLike, library_sha256: str | None,
          path: str | os.PathLike | None = None) -> dict | None:
    """The ``validation`` object a report of this library cites.

    Parameters
    ----------
    database_path : path
        The database file the report composed from.
    library_sha256 : str or None
        Its content identity now (None: unknown, so only figures of the same file, stale).
    path : path, optional
        The store (default :func:`store_path`).

    Returns
    -------
    dict or None
        The latest record with this content identity (this file's first, then a copy's):
        ``"stale": false``. Else the latest record of this file measured on other content:
        ``"stale": true``, its ``library_sha256`` the identity measured and
        ``library_sha256_now`` the current one. None when never measured. A store that cannot be
        read gives ``{"error": message, "stale": null}``: the report says so instead of failing.
    """
    try:
        recs = load_records(path)
    except ValidationStoreError as exc:
        return {"error": str(exc), "stale": None}
    here = _resolved(database_path)

    def latest(rs):
        return max(rs, key=lambda r: r["date"]) if rs else None

    same = [r for r in recs if r["library_sha256"] == library_sha256]
    hit = latest([r for r in same if r["database_path"] == here]) or latest(same)
    if hit is not None:
        return {**hit, "stale": False}
    old = latest([r for r in recs if r["database_path"] == here])
    if old is not None:
        return {**old, "stale": True, "library_sha256_now": library_sha256}
    return None
