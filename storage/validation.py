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
read-only or signed library can be measured too.

Each record is signed by :func:`store` with the user's Ed25519 key (:mod:`.signing`, the key and
trust rules of the audit log): ``key`` is the base64 of the raw public key and ``sig`` the
signature of the record's canonical JSON without ``sig``
(:func:`sketchanim.storage.audit_entries.canonical_json`: keys sorted, no spaces, UTF-8).
:func:`load_records` refuses a record this program would not have written (:func:`_check_record`:
the protocol's levels exactly, ``trials == trials_per_level x levels``, rates that are a whole
number of hits out of ``trials_per_level``, standard errors that follow from them, an ISO 8601
UTC date and nothing after it), with one line naming the file and the JSON path.

:func:`cited` gives the report its ``validation`` object. Records whose signature verifies by a
trusted key (this user's, or ``<data dir>/keys/trusted/*.pub``) come first: the latest for this
content (this file's, then a copy's), else the latest of this database file measured on other
content; ``"verified": true`` and ``"stale"`` true when anything it was measured on differs
from now (content identity, software version, protocol name, clip or snapshot count:
``stale_reasons`` says which). Only when no such record matches, the one that would have been
cited is given as ``{"verified": false, "problem": ..., "unverified_record": ...}``, its rates
never at the top level: an unsigned, edited or untrusted record is never cited as measured.

What signing does not stop: whoever holds a trusted key can sign any figures.
"""

from __future__ import annotations

import base64
import binascii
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

from sketchanim import __version__

from . import signing
from .atomic import atomic_write_text
from .audit_entries import canonical_json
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
    "PROTOCOL_NAME",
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
    "sign_record",
    "sketch_of",
    "store",
    "store_path",
    "verify_record",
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
PROTOCOL_NAME = "sketchanim.robustness/1"  # changes whenever the protocol above changes
#: Fields :func:`cited` computes; a stored record holding one is refused.
COMPUTED_FIELDS = ("stale", "stale_reasons", "library_sha256_now", "verified", "problem", "signed_by",
                   "database_path_now", "error", "unverified_record")
MAX_TRIALS_PER_LEVEL = 10**9  # beyond any measurement; keeps the arithmetic on it finite
SE_TOLERANCE = 5e-4  # a standard error rounded to 3 decimals still agrees with its rate
_HEX64 = re.compile(r"[0-9a-f]{64}")
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d{1,6})?Z")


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


# ----------------------------------------------------------------------------- the stored figures


def store_path() -> Path:
    """``<data dir>/validation.json``."""
    return data_dir() / STORE_FILENAME


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _short(v) -> str:
    """``repr(v)``, cut to 40 characters: a hostile store's text is not repeated at length."""
    r = repr(v)
    return r if len(r) <= 40 else r[:39] + "…"


def _whole(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_record(rec, at: str, where: str) -> None:
    """Refuse a record :func:`measure` and :func:`store` would not have written.

    Parameters
    ----------
    rec : object
        The record as read.
    at : str
        Its JSON path (``"$.records[3]"``).
    where : str
        The store's file, for the message.

    Raises
    ------
    ValidationStoreError
        One line: ``"<file>: <JSON path>.<field>: <why>"``.
    """
    def bad(field: str, why: str):
        raise ValidationStoreError(f"{where}: {at}.{field}: {why}")

    if not isinstance(rec, dict):
        raise ValidationStoreError(f"{where}: {at}: not an object")
    for f in COMPUTED_FIELDS:
        if f in rec:
            bad(f, "is worked out when the figures are cited, never stored")
    t = rec.get("trials")
    if not (_whole(t) and t >= 1):
        bad("trials", f"{_short(t)} is not a whole number of at least 1")
    n = rec.get("trials_per_level")
    if not (_whole(n) and 1 <= n <= MAX_TRIALS_PER_LEVEL):
        bad("trials_per_level", f"{_short(n)} is not a whole number from 1 to {MAX_TRIALS_PER_LEVEL:,}")
    if t != n * len(LEVELS):
        bad("trials", f"{t} is not trials_per_level ({n}) x the protocol's {len(LEVELS)} levels")
    date = rec.get("date")
    if not isinstance(date, str):
        bad("date", "missing or not text")
    try:
        ok = _DATE.fullmatch(date) is not None and bool(datetime.strptime(date[:19], "%Y-%m-%dT%H:%M:%S"))
    except ValueError:
        ok = False
    if not ok:
        bad("date", f"not an ISO 8601 UTC time (YYYY-MM-DDTHH:MM:SSZ) with nothing after it ({len(date)} "
                    "characters)")  # the text itself is not repeated into a report
    for f in ("library_sha256",):
        if not (isinstance(rec.get(f), str) and _HEX64.fullmatch(rec[f])):
            bad(f, "missing or not a sha256 (64 lower-case hex digits)")
    if not (isinstance(rec.get("database_path"), str) and rec["database_path"]):
        bad("database_path", "missing or not text")
    levels = [level_key(x) for x in LEVELS]
    se = rec.get("standard_error")
    for m in METRICS:
        d = rec.get(m)
        if not isinstance(d, dict) or not d:
            bad(m, "missing or not an object of levels")
        if sorted(d) != sorted(levels):
            bad(m, f"levels {', '.join(k[:12] for k in sorted(d)[:6])} are not the protocol's {', '.join(levels)}")
        for k, v in d.items():
            if not (_number(v) and 0.0 <= v <= 1.0):
                bad(f"{m}.{k}", f"{_short(v)} is not a rate between 0 and 1")
            if abs(v * n - round(v * n)) > 1e-6:
                bad(f"{m}.{k}", f"{v!r} is not a whole number of hits out of {n} trials")
    if not isinstance(se, dict):
        bad("standard_error", "missing or not an object of metrics")
    for m in METRICS:
        d = se.get(m)
        if not isinstance(d, dict) or sorted(d) != sorted(levels):
            bad(f"standard_error.{m}", f"missing, or its levels are not the protocol's {', '.join(levels)}")
        for k, v in d.items():
            p = rec[m][k]
            want = math.sqrt(p * (1 - p) / n)
            if not (_number(v) and abs(v - want) <= SE_TOLERANCE):
                bad(f"standard_error.{m}.{k}", f"{_short(v)} is not the binomial standard error {want:.4f} of a rate of "
                                               f"{p!r} on {n} trials")
    for f in ("seed", "clips", "snapshots", "failed_queries"):
        if f in rec and not (_whole(rec[f]) and (f == "seed" or rec[f] >= 0)):
            bad(f, f"{_short(rec[f])} is not a whole number" + ("" if f == "seed" else " of at least 0"))
    if "failed_queries" in rec and rec["failed_queries"] > t:
        bad("failed_queries", f"{rec['failed_queries']} is more than the {t} trials")
    for f in ("seconds", "median_query_ms"):
        if rec.get(f) is not None and not (_number(rec[f]) and rec[f] >= 0):
            bad(f, f"{_short(rec[f])} is not a number of at least 0")
    for f in ("software_version", "protocol_name", "protocol", "key", "sig"):
        if f in rec and not isinstance(rec[f], str):
            bad(f, "not text")


def load_records(path: str | os.PathLike | None = None) -> list[dict]:
    """The stored records (each a ``validation`` object with its ``database_path``, ``key`` and
    ``sig``), oldest first; ``[]`` when there is no store yet. Signatures are not checked here
    (:func:`verify_record`).

    Raises
    ------
    ValidationStoreError
        The file cannot be read, is not JSON, is another format or holds a record this program
        would not have written (:func:`_check_record`; the message names the file and the JSON
        path).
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
        raise ValidationStoreError(f"{p}: $.format: {_short(doc.get('format'))}, not {STORE_FORMAT!r}")
    recs = doc.get("records")
    if not isinstance(recs, list):
        raise ValidationStoreError(f"{p}: $.records: missing or not a list")
    for i, rec in enumerate(recs):
        _check_record(rec, f"$.records[{i}]", str(p))
    return recs


def _resolved(path) -> str:
    return str(Path(path).resolve())


def _signed_bytes(rec: dict) -> bytes:
    """The canonical JSON of ``rec`` without ``sig``: what is signed."""
    return canonical_json({k: v for k, v in rec.items() if k != "sig"}).encode("utf-8")


def sign_record(rec: dict, key) -> dict:
    """``rec`` with ``key`` (base64 of the raw public key of the Ed25519 private ``key``) and
    ``sig`` (its signature of :func:`_signed_bytes`); ``rec`` itself is not changed."""
    out = {k: v for k, v in rec.items() if k not in ("key", "sig")}
    out["key"] = signing.public_key_text(key)
    out["sig"] = signing.sign(key, _signed_bytes(out))
    return out


def verify_record(rec: dict, trusted: dict[str, bytes]) -> tuple[str | None, str | None]:
    """Whether a stored record's signature verifies by a trusted key.

    Parameters
    ----------
    rec : dict
        A record as :func:`load_records` gives it.
    trusted : dict
        fingerprint -> 32 raw public-key bytes (:func:`sketchanim.storage.signing.trusted_keys`).

    Returns
    -------
    (fingerprint, None) when it verifies; (fingerprint or None, why not) otherwise.
    """
    key, sig = rec.get("key"), rec.get("sig")
    if key is None and sig is None:
        return None, "the record is not signed"
    if key is None or sig is None:
        return None, f"the record has a {'sig' if key is None else 'key'!r} but no {'key' if key is None else 'sig'!r}"
    try:
        raw = base64.b64decode(key, validate=True)
    except (binascii.Error, ValueError):
        raw = b""
    if len(raw) != 32:
        return None, "its 'key' is not the base64 of a 32-byte Ed25519 public key"
    fp = signing.fingerprint(raw)
    if not signing.verify_signature(raw, _signed_bytes(rec), sig):
        return fp, (f"its signature is not a valid signature of its content by the key it names ({fp}): the record "
                    "was forged or edited after it was signed")
    if fp not in trusted:
        return fp, (f"signed by {fp}, a key that is not trusted (to trust it, save its public key {key} as a .pub "
                    f"file in {signing.trusted_dir()})")
    return fp, None


def store(figures: dict, database_path: str | os.PathLike, path: str | os.PathLike | None = None) -> Path:
    """Keep ``figures`` (from :func:`measure`) for ``database_path``, signed; returns the store's path.

    The record is ``figures`` less the fields :func:`cited` works out, with ``database_path``
    (resolved), checked by :func:`_check_record` and signed with the user's key
    (:func:`sign_record`; made on first use). A record of the same database file and content
    identity is replaced; the others are kept (the oldest beyond :data:`STORE_MAX_RECORDS`
    go). The file is written atomically; a store that cannot be read is left as it is and
    refused (nothing stored is lost).

    Raises
    ------
    ValidationStoreError
        The store cannot be read or written, the figures are not a record this program would
        write, or the key cannot be used.
    """
    p = Path(path) if path is not None else store_path()
    recs = load_records(p)
    rec = {k: v for k, v in figures.items() if k not in COMPUTED_FIELDS and k not in ("key", "sig")}
    rec["database_path"] = _resolved(database_path)
    _check_record(rec, "the new record", str(p))
    try:
        rec = sign_record(rec, signing.load_or_create_key())
    except signing.SigningError as exc:
        raise ValidationStoreError(f"{p}: cannot sign the figures: {exc}") from None
    keep = [r for r in recs if (r["database_path"], r["library_sha256"]) != (rec["database_path"], rec["library_sha256"])]
    keep = (keep + [rec])[-STORE_MAX_RECORDS:]
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, json.dumps({"format": STORE_FORMAT, "records": keep}, indent=1, allow_nan=False) + "\n")
    except OSError as exc:
        raise ValidationStoreError(f"{p}: cannot write ({exc.strerror or exc})") from None
    return p


def _counts_now(database_path: str) -> tuple[int, int] | str:
    """(clips, snapshots) of the database file, read read-only; or why they cannot be read."""
    from .db import Database, DatabaseError

    try:
        with Database.open(database_path, read_only=True) as db:
            infos = db.clips()
    except (DatabaseError, OSError, ValueError) as exc:
        return f"the clip and snapshot counts of {database_path} cannot be read ({exc})"
    return len(infos), sum(int(c.n_snapshots) for c in infos)


def _stale_reasons(rec: dict, library_sha256: str | None, counts) -> list[str]:
    """What differs between what ``rec`` was measured on and now; [] when nothing does."""
    out = []
    if library_sha256 is None:
        out.append(f"measured on library content sha256 {rec['library_sha256']}; the content now is unknown")
    elif rec["library_sha256"] != library_sha256:
        out.append(f"measured on library content sha256 {rec['library_sha256']}, and the library has changed since "
                   f"(now {library_sha256})")
    if rec.get("software_version") != __version__:
        out.append(f"measured with sketchanim {rec.get('software_version', '(not recorded)')}, this is {__version__}")
    if rec.get("protocol_name") != PROTOCOL_NAME:
        out.append(f"measured with protocol {rec.get('protocol_name', '(not recorded)')}, this program's is "
                   f"{PROTOCOL_NAME}")
    if isinstance(counts, str):
        out.append(counts)
    else:
        for what, now in zip(("clips", "snapshots"), counts):
            if rec.get(what) != now:
                out.append(f"measured on {rec.get(what, '(not recorded)')} {what}, the library now has {now}")
    return out


def cited(database_path: str | os.PathLike, library_sha256: str | None,
          path: str | os.PathLike | None = None, *, clips: int | None = None,
          snapshots: int | None = None) -> dict | None:
    """The ``validation`` object a report of this library cites.

    Parameters
    ----------
    database_path : path
        The database file the report composed from.
    library_sha256 : str or None
        Its content identity now (None: unknown, so only figures of the same file, stale).
    path : path, optional
        The store (default :func:`store_path`).
    clips, snapshots : int, optional
        The library's clip and snapshot counts now (default: read from ``database_path``,
        read-only).

    Returns
    -------
    dict or None
        Among the records whose signature verifies by a trusted key (:func:`verify_record`):
        the latest with this content identity (this file's first, then a copy's), else the
        latest of this file measured on other content. It is given with ``"verified": true``,
        ``"problem": null``, ``signed_by`` (the key's fingerprint), ``database_path_now`` (this
        report's database, resolved: the figures' ``database_path`` may be a copy's),
        ``stale_reasons`` (:func:`_stale_reasons`: content, software version, protocol name,
        counts) and ``"stale"`` (whether there is any); ``library_sha256_now`` when the content
        differs. When no verified record matches, the unverified one the same rules pick:
        ``{"verified": false, "problem": "<store>: $.records[i]: <why>", "stale": null,
        "database_path_now", "unverified_record"}``, no rates at the top level. None when
        nothing matches. A store that cannot be read gives ``{"error": message, "stale": null,
        "verified": false, "problem": message}``: the report says so instead of failing.
    """
    p = Path(path) if path is not None else store_path()
    try:
        recs = load_records(p)
    except ValidationStoreError as exc:
        return {"error": str(exc), "stale": None, "verified": False, "problem": str(exc)}
    if not recs:
        return None
    here = _resolved(database_path)
    try:
        trusted, trust_problem = signing.trusted_keys(), None
    except signing.SigningError as exc:
        trusted, trust_problem = {}, f"the trusted keys cannot be used: {exc}"
    checked = []
    for i, rec in enumerate(recs):
        fp, why = verify_record(rec, trusted)
        if why is None and trust_problem is not None:
            why = trust_problem
        checked.append((i, rec, fp, why))

    def pick(rows):
        def latest(rs):
            return max(rs, key=lambda r: r[1]["date"]) if rs else None

        same = [r for r in rows if r[1]["library_sha256"] == library_sha256]
        return (latest([r for r in same if r[1]["database_path"] == here]) or latest(same)
                or latest([r for r in rows if r[1]["database_path"] == here]))

    hit = pick([r for r in checked if r[3] is None])
    if hit is None:
        other = pick([r for r in checked if r[3] is not None])
        if other is None:
            return None
        i, rec, _, why = other
        return {"verified": False, "problem": f"{p}: $.records[{i}]: {why}", "stale": None,
                "database_path_now": here, "unverified_record": rec}
    _, rec, fp, _ = hit
    counts = (clips, snapshots) if clips is not None and snapshots is not None else _counts_now(here)
    reasons = _stale_reasons(rec, library_sha256, counts)
    out = {**rec, "verified": True, "problem": None, "signed_by": fp, "database_path_now": here,
           "stale": bool(reasons), "stale_reasons": reasons}
    if rec["library_sha256"] != library_sha256:
        out["library_sha256_now"] = library_sha256
    return out
