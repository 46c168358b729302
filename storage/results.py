"""The answer to a query, as the window, the project, the report and the command line keep it.

:class:`QueryOutcome` holds the ranked :class:`MatchResult` of one
:class:`~sketchanim.core.sketchquery.SketchQuery` and gives its ``sketchanim.matches/1``
document (:meth:`QueryOutcome.document`): what ``sketchanim query --json`` prints, what a
project stores as ``queries[i].matches`` and what the report reads. A multi-pose result also
holds every key pose's matched frame (:class:`PoseHit`). :func:`with_groups` gives an outcome
its grid of distinct answers (:attr:`QueryOutcome.groups`, :mod:`sketchanim.core.distinct`):
near-identical results as one group, the top result's depth-flipped alternative in the first
row; the document does not hold it (it is derived from the results and the library's motion).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from sketchanim.core import distinct as _distinct

if TYPE_CHECKING:  # annotations only: results are built from engine records and clip rows
    from sketchanim.core.sketchquery import SketchQuery

    from .db import ClipInfo

__all__ = ["MATCHES_FORMAT", "RANKINGS", "MatchResult", "PoseHit", "QueryOutcome", "finite", "fit_problem",
           "ranking_problem", "results_from_records", "with_groups"]

MATCHES_FORMAT = "sketchanim.matches/1"

RANKINGS = ("fit", "expected_hits")
"""What orders a query's results (the document's ``ranking``, absent for ``"fit"``): the fit
score, or a loose drawing's expected hit (:mod:`sketchanim.core.expected_hits`)."""


def _is_number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(float(v))


def fit_problem(rec: Mapping, ranking: str | None = "fit") -> tuple[str, str] | None:
    """What is wrong with a ``sketchanim.matches/1`` result's ``fit_score``, as ``(key, message)``,
    or None (no ``fit_score``, or a sound one).

    ``fit_score`` (an extension of the format) is the result's own fit score where the shown
    ``score`` is capped by the result above it: a finite number in [0, 1], not below ``score``,
    and different from it only in a document whose ``ranking`` is ``"expected_hits"`` (not
    checked when ``ranking`` is None: engine records, whose order the caller knows).
    """
    if "fit_score" not in rec:
        return None
    v = rec["fit_score"]
    if not _is_number(v):
        text = repr(v)
        return "fit_score", f"must be a finite number, got {text if len(text) <= 40 else text[:39] + '…'}"
    v = float(v)
    if not 0.0 <= v <= 1.0:
        return "fit_score", f"must be in [0, 1], got {v:g}"
    score = rec.get("score")
    if _is_number(score) and v < float(score) - 1e-12:
        return "fit_score", (f"{v:g} is below the result's score {float(score):g}: the shown score is the fit "
                             "capped by the result above, never more than the fit")
    if _is_number(score) and v != float(score) and ranking not in (None, "expected_hits"):
        return "fit_score", (f"{v:g} differs from the score {float(score):g}, but the results are not in "
                             "expected-hit order (no \"ranking\": \"expected_hits\"): the score is the fit")
    return None


def ranking_problem(doc: Mapping) -> str | None:
    """What is wrong with a ``sketchanim.matches/1`` document's ``ranking`` (one of
    :data:`RANKINGS`, optional), or None."""
    if "ranking" in doc and (not isinstance(doc["ranking"], str) or doc["ranking"] not in RANKINGS):
        return f"must be one of {', '.join(RANKINGS)}, got {str(doc['ranking'])[:40]!r}"
    return None


def finite(v) -> bool:
    """Whether every number in the JSON-like value ``v`` is finite."""
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, Mapping):
        return all(finite(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return all(finite(x) for x in v)
    return True


@dataclass(frozen=True)
class PoseHit:
    """Where one key pose of a multi-pose query matched in the result's clip.

    Attributes
    ----------
    frame : int
        0-based frame at the clip's rate (-1 when the pose was not found near its time).
    time : float
        ``frame / fps`` seconds.
    score : float
        The pose's own score S_i in [0, 1] at that frame (curves included), before the time weight.
    weight : float
        Eq. 6's time weight G in [0, 1] (1: exactly where the query's times put it).
    """

    frame: int
    time: float
    score: float
    weight: float

    def record(self) -> dict:
        return {"frame": self.frame, "time": self.time, "score": self.score, "weight": self.weight}

    @classmethod
    def from_record(cls, rec: Mapping) -> PoseHit:
        return cls(int(rec["frame"]), float(rec["time"]), float(rec["score"]), float(rec["weight"]))


@dataclass(frozen=True)
class MatchResult:
    """One ranked match, with what a preview needs to know about its clip.

    ``frame`` is 0-based at the clip's own rate ``fps``; ``time = frame / fps`` seconds; ``score``
    in [0, 1]; the camera angles are the estimated view (degrees) in the body frame of the
    matched frame; ``swap`` is one of ``none``, ``arms``, ``legs``, ``both``. For a multi-pose
    query ``frame`` is where the first (anchor) pose matched, ``score`` is Eq. 6's combined
    score and ``poses`` holds every key pose's match, the anchor first; ``()`` for one pose.

    ``score`` is the score the results are sorted by; ``fit_score`` the result's own fit score
    where that differs (a loose drawing's results in expected-hit order show each fit capped by
    the one above it), None where ``score`` is the fit (:attr:`fit`). ``support``: in
    expected-hit order, ``(n, m)``: ``n`` of the ``m`` best-fitting candidates lie within the
    pose radius of this result (:func:`sketchanim.core.expected_hits.rerank`); None otherwise
    (not in the document).
    """

    rank: int
    clip_id: int
    source: str
    name: str
    frame: int
    time: float
    score: float
    azimuth_deg: float
    elevation_deg: float
    swap: str
    fps: float
    n_frames: int
    stature: float
    poses: tuple[PoseHit, ...] = field(default=())
    fit_score: float | None = None
    support: tuple[int, int] | None = None

    @property
    def fit(self) -> float:
        """The result's own fit score: ``fit_score``, else ``score``."""
        return self.score if self.fit_score is None else self.fit_score

    def record(self) -> dict:
        """The ``sketchanim.matches/1`` result: ``clip_id``, ``source``, ``frame``, ``time``,
        ``score``, ``fit_score`` (only where it differs from ``score``), ``camera``, ``swap``
        and, multi-pose, ``poses``."""
        rec = {"clip_id": self.clip_id, "source": self.source, "frame": self.frame,
               "time": self.time, "score": self.score}
        if self.fit_score is not None and self.fit_score != self.score:
            rec["fit_score"] = self.fit_score
        rec.update({"camera": {"azimuth_deg": self.azimuth_deg, "elevation_deg": self.elevation_deg},
                    "swap": self.swap})
        if self.poses:
            rec["poses"] = [p.record() for p in self.poses]
        return rec

    def window(self, before_s: float = 1.0, after_s: float = 1.0) -> tuple[int, int]:
        """Inclusive frame range ``(from, to)`` from ``before_s`` seconds before the earliest
        matched pose to ``after_s`` after the latest (one pose: around ``frame``), clamped to
        the clip."""
        frames = [self.frame] + [p.frame for p in self.poses if p.frame >= 0]
        lo = max(0, min(frames) - int(round(before_s * self.fps)))
        hi = min(self.n_frames - 1, max(frames) + int(round(after_s * self.fps)))
        return lo, hi

    @classmethod
    def from_record(cls, rec: Mapping, rank: int, clip: ClipInfo | None = None,
                    ranking: str | None = None) -> MatchResult:
        """A result from its ``sketchanim.matches/1`` record (a stored project's, or the
        engine's records, which lack ``source``), completed from the clip's row when given.
        ``fit_score`` is read when present (:func:`fit_problem`, ``ranking`` the document's);
        the engine's ``support`` ``[n, m]`` when present.

        Without ``clip``: ``source`` is the record's, ``name`` its file name, ``fps`` inferred
        from ``frame / time`` (120 when the time is 0), ``n_frames`` just past the last matched
        frame and ``stature`` 1.

        Raises
        ------
        ValueError
            A field is missing or has the wrong type (the message names it).
        """
        try:
            frame = int(rec["frame"])
            time = float(rec["time"])
            cam = rec["camera"]
            poses = tuple(PoseHit.from_record(p) for p in rec.get("poses") or ())
            if clip is not None:
                source, name, fps = clip.source, clip.name, float(clip.fps)
                n_frames, stature = int(clip.n_frames), float(clip.stature)
            else:
                source = str(rec.get("source", ""))
                name = os.path.basename(source.replace("\\", "/").rsplit("#", 1)[0]) or source
                fps = frame / time if time > 0 and frame > 0 else 120.0
                n_frames = max([frame] + [p.frame for p in poses]) + 1
                stature = 1.0
            bad = fit_problem(rec, ranking)
            if bad is not None:
                raise ValueError(f"{bad[0]} {bad[1]}")
            fit = float(rec["fit_score"]) if "fit_score" in rec else None
            sup = rec.get("support")
            support = (int(sup[0]), int(sup[1])) if isinstance(sup, (list, tuple)) and len(sup) == 2 else None
            return cls(rank=int(rank), clip_id=int(rec["clip_id"]), source=source, name=name, frame=frame,
                       time=time, score=float(rec["score"]), azimuth_deg=float(cam["azimuth_deg"]),
                       elevation_deg=float(cam["elevation_deg"]), swap=str(rec["swap"]), fps=fps,
                       n_frames=n_frames, stature=stature, poses=poses, fit_score=fit, support=support)
        except KeyError as exc:
            raise ValueError(f"result {rank}: no {exc.args[0]!r}") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"result {rank}: {exc}") from None


def results_from_records(records: Iterable[Mapping], clips: Mapping[int, ClipInfo]
                         ) -> tuple[tuple[MatchResult, ...], tuple[tuple[int, int], ...]]:
    """The engine's result records (``Matches.records()``, ``MultiMatches.records()``) as
    ranked results, and ``(clip_id, frame)`` of those left out because a number in them (score,
    time, camera) is not finite: a clip whose stored motion is damaged gives NaN, which is not
    JSON and has no place in a ranking, and the other results are still sound."""
    out, dropped = [], []
    for rec in records:
        if not finite(rec):
            dropped.append((rec.get("clip_id"), rec.get("frame")))
            continue
        out.append(MatchResult.from_record(rec, len(out), clips[int(rec["clip_id"])]))
    return tuple(out), tuple(dropped)


@dataclass(frozen=True)
class QueryOutcome:
    """The answer to one query: ranked results (best first), the time it took, the query.

    Attributes
    ----------
    results : tuple of MatchResult
    elapsed_ms : float
        Wall time of the query (engine and result records).
    n_snapshots : int
        Snapshots searched (after the query's clip filter).
    query : SketchQuery or None
        What was asked (its curves tell a preview which joint trajectories to draw).
    dropped : tuple of (clip_id, frame)
        Results left out because a number in them is not finite (see
        :func:`results_from_records`).
    engine : str
        Which implementation answered: ``"fast"`` (the numba kernels) or ``"reference"`` (the
        numpy reference, while the kernels are not compiled yet;
        :func:`sketchanim.storage.query_engine.choose_engine`). The document's ``engine``,
        written only for ``"reference"``: the two agree to within 0.006 in score, but a loose
        drawing's near ties may fall either way.
    groups : tuple of tuple of int
        The grid of distinct answers (:func:`with_groups`): indices into ``results`` in grid
        order, each group its representative (best-scored member) first. ``()``: not grouped,
        every result a tile of its own (:meth:`tiles`). Not part of the document.
    flipped : int
        Index of the result shown in the first row as the top result's depth-flipped
        alternative, -1 when none.
    note : str
        ``""``, or why no depth-flipped alternative is offered
        (:data:`sketchanim.core.distinct.FLIP_MISSING`).
    ranking : str
        What orders ``results`` (:data:`RANKINGS`): ``"fit"``, or ``"expected_hits"`` (a loose
        drawing whose expected-hit order is not the fit order: the pose most well-fitting hits
        agree on first, each result's ``fit_score`` its own fit); the document's ``ranking``,
        written only for ``"expected_hits"``.
    """

    results: tuple[MatchResult, ...]
    elapsed_ms: float
    n_snapshots: int
    query: SketchQuery | None = None
    dropped: tuple = ()
    engine: str = "fast"
    groups: tuple[tuple[int, ...], ...] = ()
    flipped: int = -1
    note: str = ""
    ranking: str = "fit"

    def tiles(self) -> tuple[tuple[int, ...], ...]:
        """:attr:`groups`, or one group per result in rank order when not grouped."""
        return self.groups if self.groups else tuple((i,) for i in range(len(self.results)))

    def extra(self) -> dict:
        """The document fields that say how the query was answered: ``"poses": R`` for a
        multi-pose query, ``"curves": {"motion": n, "rotation": m}`` for one pose with curves."""
        q = self.query
        if q is None:
            return {}
        if q.is_multipose:
            return {"poses": len(q.poses)}
        if q.n_curves:
            return {"curves": {"motion": q.n_motion, "rotation": q.n_rotation}}
        return {}

    def document(self, query_index: int = 0) -> dict:
        """The ``sketchanim.matches/1`` document (``elapsed_ms`` to 0.01 ms; ``"ranking":
        "expected_hits"`` when the results are in that order; ``"engine": "reference"`` when the
        numpy reference answered: its float64 cameras settle up to about 0.002 from the kernels'
        and a loose drawing's near ties may then fall the other way, so ``verify`` asks such a
        query again on the reference)."""
        order = {"ranking": self.ranking} if self.ranking != "fit" else {}
        engine = {"engine": self.engine} if self.engine != "fast" else {}
        return {"format": MATCHES_FORMAT, "query_index": query_index, "elapsed_ms": round(self.elapsed_ms, 2),
                **self.extra(), **engine, **order, "results": [r.record() for r in self.results]}


def with_groups(outcome: QueryOutcome, positions: Callable[[int], np.ndarray], *,
                threshold: float = _distinct.DEFAULT_THRESHOLD, flip: bool = True,
                row: int = _distinct.DEFAULT_ROW) -> QueryOutcome:
    """``outcome`` with its grid of distinct answers (:func:`sketchanim.core.distinct.distinct_grid`).

    Parameters
    ----------
    outcome : QueryOutcome
    positions : callable clip_id -> float array [F, 18, 3]
        Body-frame positions of a clip, stature 1
        (:meth:`sketchanim.storage.library.Library.body_positions`): each result's pose is its
        clip's matched (anchor) frame, in the frame its camera angles are given in.
    threshold : float
        Same-pose radius, units of stature.
    flip : bool
        Put the top result's depth-flipped alternative in the first row.
    row : int
        Tiles in the grid's first row.

    Returns
    -------
    QueryOutcome
        A copy with ``groups``, ``flipped`` and ``note`` set; ``outcome`` itself when it has no
        results.
    """
    rs = outcome.results
    if not rs:
        return outcome
    poses = np.stack([np.asarray(positions(r.clip_id)[r.frame], np.float64) for r in rs])
    scores = np.array([r.score for r in rs], np.float64)
    cams = np.array([(r.azimuth_deg, r.elevation_deg) for r in rs], np.float64)
    grid = _distinct.distinct_grid(poses, scores, cams, 1.0, threshold=threshold, flip=flip, row=row)
    return replace(outcome, groups=grid.groups, flipped=grid.flipped, note=grid.note)
