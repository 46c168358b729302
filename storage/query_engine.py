"""Which engine function answers a :class:`~sketchanim.core.sketchquery.SketchQuery`, and the
index restricted to the clips a query names.

Two implementations answer a one-pose query without curves (:func:`choose_engine` picks):
``"fast"``, the numba kernels, and ``"reference"``, the numpy reference
(:func:`sketchanim.core.match.search_reference`), which needs no compile. On the first run after
an installation the kernels take about 40 s to compile (2 cores); until they are compiled or
found in numba's cache, a library of up to :data:`REFERENCE_MAX_SNAPSHOTS` snapshots is answered
by the reference (about 0.1 s on the starter library's 145 snapshots, 0.6-1.3 s on 20k: full and
partial sketches, bench/first_result.py), a larger one waits for the kernels: the reference there
takes seconds per stroke, and a subsample would miss the poses the person draws. Queries with
curves or several key poses (:mod:`sketchanim.core.rerank`, :mod:`sketchanim.core.multipose`)
use the kernels only.

:meth:`sketchanim.storage.library.Library.query` is the one caller: it supplies the clip data
sources and turns the engine's records into :class:`~sketchanim.storage.results.MatchResult`.
"""

from __future__ import annotations

import numpy as np
from sketchanim.core import match as _match
from sketchanim.core import multipose as _mp
from sketchanim.core import rerank as _rerank
from sketchanim.core.sketchquery import KeyPose, SketchQuery

__all__ = ["COMPILE_NOTE", "ENGINES", "REFERENCE_MAX_SNAPSHOTS", "as_query", "choose_engine", "clip_subset",
           "run_engine"]

ENGINES = ("fast", "reference")
#: the largest library the reference answers while the kernels compile (measured 0.6 s for a full
#: sketch, 1.3 s for a five-joint one at 20k snapshots on the 2-core machine)
REFERENCE_MAX_SNAPSHOTS = 20000
#: how long the kernels' first compile takes, for messages
COMPILE_NOTE = "about 40 s, once per installation"


def _reference_can_answer(query: SketchQuery) -> bool:
    return not query.is_multipose and not query.anchor.n_curves


def choose_engine(query: SketchQuery, n_snapshots: int, engine: str | None = None) -> str:
    """The implementation that answers ``query`` on ``n_snapshots`` snapshots: ``"fast"`` or
    ``"reference"``.

    Parameters
    ----------
    query : SketchQuery
    n_snapshots : int
        Snapshots searched (after the query's clip filter).
    engine : {None, "fast", "reference"}
        None: ``"fast"`` when the kernels are compiled in this process or cached on disk
        (:func:`sketchanim.core.match.kernel_cache_warm`), when the library is larger than
        :data:`REFERENCE_MAX_SNAPSHOTS` or when the query has curves or several key poses;
        else ``"reference"``. A name: that one.

    Raises
    ------
    ValueError
        An unknown name, or ``"reference"`` for a query with curves or several key poses.
    """
    if engine is not None:
        if engine not in ENGINES:
            raise ValueError(f"engine {engine!r}: expected one of {', '.join(ENGINES)}")
        if engine == "reference" and not _reference_can_answer(query):
            raise ValueError("engine 'reference': answers one key pose without curves only")
        return engine
    if (not _reference_can_answer(query) or n_snapshots > REFERENCE_MAX_SNAPSHOTS
            or _match.kernel_cache_warm()):
        return "fast"
    return "reference"


def as_query(query, top_k: int | None, default_top_k: int, curves=None) -> SketchQuery:
    """``query`` as a :class:`SketchQuery`: a SketchQuery (``top_k``, when given, replaces its
    own), or a :class:`Pose2D` / joints ``{name: (x, y)}`` with ``curves``
    ``(motion_curves, rotation_curves)`` when given and ``top_k`` (default ``default_top_k``)."""
    if isinstance(query, SketchQuery):
        if curves:
            raise TypeError("curves= goes with a pose; a SketchQuery carries its curves in its key poses")
        return query if top_k is None or top_k == query.top_k else query.with_top_k(int(top_k))
    k = default_top_k if top_k is None else int(top_k)
    q = SketchQuery.of_pose(query, k)
    if curves:
        motion, rotation = tuple(curves[0]), tuple(curves[1])
        if motion or rotation:
            q = SketchQuery((KeyPose(q.anchor.pose, 0.0, motion, rotation),), k)
    return q


def run_engine(index: _match.SnapshotIndex, query: SketchQuery, *, world, frames, fps, engine: str = "fast",
               **search_kw):
    """The engine's answer to ``query`` on ``index``: an object with ``records()``.

    Several key poses: :func:`core.multipose.search_multipose` (Eq. 6); one with curves:
    :func:`core.rerank.search_curves` (Eq. 5); else :func:`core.match.search`, or with
    ``engine="reference"`` :func:`core.match.search_reference` (:func:`choose_engine`). ``world`` and
    ``frames`` are callables ``clip_id -> [F, 18, 3]`` (world metres, body frame), ``fps``
    ``clip_id -> float``; ``search_kw`` go to the engine function (and override these).
    """
    if engine == "reference":
        choose_engine(query, index.n, engine)  # refuses what the reference cannot answer
    kp = query.anchor
    if query.is_multipose:
        items = [_mp.PoseItem(p.pose, p.time, p.motion, p.rotation) for p in query.poses]
        search_kw.setdefault("world", world)
        search_kw.setdefault("fps", fps)
        return _mp.search_multipose(index, items, query.top_k, **search_kw)
    search_kw.setdefault("frames", frames)
    search_kw.setdefault("fps", fps)
    if kp.n_curves:
        search_kw.setdefault("world", world)
        return _rerank.search_curves(index, kp.pose, query.top_k, motion=kp.motion, rotation=kp.rotation,
                                     **search_kw)
    if engine == "reference":
        return _match.search_reference(index, kp.pose, query.top_k, **search_kw)
    return _match.search(index, kp.pose, query.top_k, **search_kw)


def clip_subset(index: _match.SnapshotIndex, clip_ids) -> _match.SnapshotIndex | None:
    """The snapshots of ``clip_ids`` as an index of their own (bone vectors and start-view codes
    gathered, so that the staged search runs on them as on the whole); None when none of the
    clips has a snapshot. Built once per distinct clip set by the caller's cache."""
    ids = np.flatnonzero(np.isin(index.clip_ids, np.asarray(clip_ids, np.int64)))
    if len(ids) == 0:
        return None
    if len(ids) == index.n:
        return index
    vec = _match.gather_blocks(index.vectors, ids)
    codes = None if index.codes is None else _match.gather_blocks(index.codes, ids)
    return _match.SnapshotIndex(vec, len(ids), index.clip_ids[ids], index.frames[ids], index.times[ids], codes,
                                index.code_views)
