"""What a person asks the engine: one or more key poses with their times and curves (no Qt).

A :class:`SketchQuery` is built once, where the sketch is (the window's sketch model, the
command line's ``--sketch`` or ``--pose`` file, the self-test, a benchmark), and answered by
:meth:`sketchanim.storage.library.Library.query`, the one path to the engine:

- one key pose without curves: the pose search (:func:`sketchanim.core.match.search`);
- one key pose with motion or rotation curves: Eq. 5 (:func:`sketchanim.core.rerank.search_curves`);
- several key poses: Eq. 6 (:func:`sketchanim.core.multipose.search_multipose`), the first pose
  being the anchor that results are reported at.

:meth:`SketchQuery.from_sketches` reconstructs ``sketchanim.sketch/1`` documents with
:func:`sketchanim.core.sketch.reconstruct` (partial figures allowed). A curve's joint is the
stroke's own ``"joint"`` when it names one (the person attached it), else the joint nearest the
curve (the format's default). The documents themselves are kept, as plain JSON values, in
:attr:`SketchQuery.sketches`, so that a project can store what was asked.

:func:`reconstruct_strokes` is that reconstruction with the body strokes' part remembered for
the last :data:`N_BODIES_KEPT` bodies: the window's sketch model reconstructs a page when a
stroke ends (to draw its pose) and the query of the same pages follows at once, so the query
finds the page's body already reconstructed (about 8 ms a page on the UI thread) and only its
curves are computed again.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from . import sketch as _sk
from .pose2d import Pose2D
from .skeleton import CANONICAL_INDEX

__all__ = ["DEFAULT_TOP_K", "N_BODIES_KEPT", "KeyPose", "SketchQuery", "SketchQueryError", "reconstruct_strokes"]

DEFAULT_TOP_K = 10
#: Body reconstructions :func:`reconstruct_strokes` keeps (a window shows a few pages at most;
#: the pages of a block's sketch and of the sketch put back come and go).
N_BODIES_KEPT = 32
_BODY_ROLES = tuple(r for r in _sk.ROLES if r not in _sk.CURVE_ROLES)


class SketchQueryError(ValueError):
    """A query that cannot be built; the message starts with ``sketch i:`` when one document is
    at fault (callers prefix the file name)."""


@dataclass(frozen=True)
class KeyPose:
    """One key pose of a query.

    Attributes
    ----------
    pose : Pose2D
        The reconstructed 2D pose (image pixels, y down; partial poses allowed).
    time : float
        Seconds; only the differences between the key poses of a query matter.
    motion : tuple of core.sketch.MotionCurve
        Motion curves drawn with this pose, their joints resolved.
    rotation : tuple of core.sketch.RotationCurve
        Rotation curves drawn with this pose, their joints resolved.
    sketch : int or None
        Index into :attr:`SketchQuery.sketches` of the document the pose came from (None for a
        pose given as joints).
    """

    pose: Pose2D
    time: float = 0.0
    motion: tuple = ()
    rotation: tuple = ()
    sketch: int | None = None

    def __post_init__(self):
        if not isinstance(self.pose, Pose2D):
            raise SketchQueryError(f"a key pose needs a Pose2D, got {type(self.pose).__name__}")
        t = float(self.time)
        if not math.isfinite(t):
            raise SketchQueryError(f"a key pose's time must be a finite number of seconds, got {self.time!r}")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "motion", tuple(self.motion))
        object.__setattr__(self, "rotation", tuple(self.rotation))

    @property
    def n_curves(self) -> int:
        return len(self.motion) + len(self.rotation)


@dataclass(frozen=True)
class SketchQuery:
    """A query: key poses (the first is the anchor), how many results, which clips.

    Attributes
    ----------
    poses : tuple of KeyPose
        At least one; several make a multi-pose query (Eq. 6).
    top_k : int
        Number of results (clip neighbourhoods), at least 1.
    clip_ids : tuple of int or None
        Only these clips are searched (sorted, each once); None searches every clip.
    sketches : tuple of dict
        The ``sketchanim.sketch/1`` documents the poses came from (plain JSON values; empty for
        a query built from a pose).
    """

    poses: tuple[KeyPose, ...]
    top_k: int = DEFAULT_TOP_K
    clip_ids: tuple[int, ...] | None = None
    sketches: tuple[dict, ...] = field(default=())

    def __post_init__(self):
        poses = tuple(self.poses)
        if not poses:
            raise SketchQueryError("a query needs at least one key pose")
        for i, p in enumerate(poses):
            if not isinstance(p, KeyPose):
                raise SketchQueryError(f"pose {i}: expected a KeyPose, got {type(p).__name__}")
        object.__setattr__(self, "poses", poses)
        if isinstance(self.top_k, bool) or not isinstance(self.top_k, int) or self.top_k < 1:
            raise SketchQueryError(f"top_k must be a whole number of at least 1, got {self.top_k!r}")
        if self.clip_ids is not None:
            try:
                ids = tuple(sorted({int(c) for c in self.clip_ids}))
            except (TypeError, ValueError):
                raise SketchQueryError(f"clip_ids must be clip ids (whole numbers), got {self.clip_ids!r}") from None
            object.__setattr__(self, "clip_ids", ids)
        object.__setattr__(self, "sketches", tuple(self.sketches))

    @property
    def n_curves(self) -> int:
        """Motion and rotation curves over every key pose."""
        return sum(p.n_curves for p in self.poses)

    @property
    def n_motion(self) -> int:
        return sum(len(p.motion) for p in self.poses)

    @property
    def n_rotation(self) -> int:
        return sum(len(p.rotation) for p in self.poses)

    @property
    def is_multipose(self) -> bool:
        return len(self.poses) > 1

    @property
    def anchor(self) -> KeyPose:
        """The first key pose (results are reported at its frame)."""
        return self.poses[0]

    def with_top_k(self, top_k: int) -> SketchQuery:
        """The same query asking for ``top_k`` results."""
        return SketchQuery(self.poses, top_k, self.clip_ids, self.sketches)

    # -- building ---------------------------------------------------------------------------------

    @classmethod
    def of_pose(cls, pose: Pose2D | Mapping, top_k: int = DEFAULT_TOP_K, clip_ids=None) -> SketchQuery:
        """A one-pose query without curves.

        Parameters
        ----------
        pose : Pose2D or mapping
            A :class:`Pose2D`, or joints ``{name: (x, y)}`` in image pixels (y down).

        Raises
        ------
        sketchanim.core.pose2d.Pose2DError
            The joints are not a valid pose.
        """
        if not isinstance(pose, Pose2D):
            pose = Pose2D.from_joints(dict(pose))
        return cls((KeyPose(pose),), top_k, clip_ids)

    @classmethod
    def from_sketches(cls, docs: Sequence[Mapping] | Mapping, top_k: int = DEFAULT_TOP_K,
                      clip_ids=None) -> SketchQuery:
        """A query from ``sketchanim.sketch/1`` documents, one key pose each.

        Parameters
        ----------
        docs : sequence of mapping (or one mapping)
            Sketch documents (``"strokes"``: objects with ``"role"``, ``"points"`` as
            ``[x, y(, t(, pressure))]`` rows and, for curves, an optional ``"joint"``; optional
            ``"time"`` in seconds). Several documents are one multi-pose query and each needs a
            numeric ``"time"``; one document's time defaults to 0.

        Raises
        ------
        SketchQueryError
            ``"sketch i: <reason>"``: a document that is not a sketch, a stroke the
            reconstruction refuses (its message names the stroke), a missing time.
        """
        if isinstance(docs, Mapping):
            docs = [docs]
        docs = list(docs)
        if not docs:
            raise SketchQueryError("no sketches: a query needs at least one")
        poses, kept = [], []
        for i, d in enumerate(docs):
            strokes, t = _strokes_of(d, i)
            try:
                sp = reconstruct_strokes(strokes)
            except ValueError as exc:
                raise SketchQueryError(f"sketch {i}: {exc}") from None
            if len(docs) > 1 and t is None:
                raise SketchQueryError(f"sketch {i}: a multi-pose query (a list of sketches) needs a numeric "
                                       f"'time' in every sketch")
            poses.append(KeyPose(sp.to_pose2d(), 0.0 if t is None else t, tuple(sp.motion_curves),
                                 tuple(sp.rotation_curves), sketch=i))
            kept.append(_plain(d, i))
        return cls(tuple(poses), top_k, clip_ids, tuple(kept))


class _Bodies:
    """The last :data:`N_BODIES_KEPT` body reconstructions, by the body strokes' content."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._kept: OrderedDict[bytes, _sk.SketchPose] = OrderedDict()
        self._lock = threading.Lock()  # the CLI, a bench or a test may build queries on threads
        self.hits = self.misses = 0

    def get(self, key: bytes) -> _sk.SketchPose | None:
        with self._lock:
            got = self._kept.get(key)
            if got is None:
                self.misses += 1
            else:
                self.hits += 1
                self._kept.move_to_end(key)
            return got

    def put(self, key: bytes, pose: _sk.SketchPose) -> None:
        with self._lock:
            self._kept[key] = pose
            self._kept.move_to_end(key)
            while len(self._kept) > self.size:
                self._kept.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._kept.clear()
            self.hits = self.misses = 0


_BODIES = _Bodies(N_BODIES_KEPT)


def _parts(s) -> tuple[str | None, object, object]:
    if isinstance(s, _sk.Stroke):
        return s.role, s.points, s.joint
    if isinstance(s, Mapping):
        return s.get("role"), s.get("points"), s.get("joint")
    return None, None, None


def _body_key(body: list) -> bytes | None:
    """A digest of what the reconstruction of ``body`` depends on (each stroke's index, role,
    joint and points as float64); None when a stroke's points are not an array of numbers (the
    reconstruction says why)."""
    h = hashlib.blake2b(digest_size=20)
    for i, (role, pts, joint) in enumerate(body):
        try:
            a = np.ascontiguousarray(pts, dtype=np.float64)
        except (TypeError, ValueError):
            return None
        h.update(f"{i}|{role}|{joint}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.digest()


def reconstruct_strokes(strokes) -> _sk.SketchPose:
    """``core.sketch.reconstruct(strokes, allow_partial=True)``, the body part remembered.

    Parameters
    ----------
    strokes : sequence of core.sketch.Stroke or sketch/1 stroke mappings
        ``"role"``, ``"points"`` ``[n, 4]`` and, for curves, an optional ``"joint"``.

    Returns
    -------
    core.sketch.SketchPose
        Equal to what :func:`~sketchanim.core.sketch.reconstruct` returns. When the body strokes
        come first (as every sketch/1 document the window writes has them), the body's part is
        looked up by the strokes' content among the last :data:`N_BODIES_KEPT` reconstructed,
        and the curves are computed on it as the reconstruction computes them; other stroke
        lists are reconstructed whole.

    Raises
    ------
    core.sketch.SketchError
        As the reconstruction raises it (the first error in the same order).
    """
    if isinstance(strokes, _sk.Sketch):
        return _sk.reconstruct(strokes, allow_partial=True)
    strokes = list(strokes)
    parts = [_parts(s) for s in strokes]
    n_body = next((k for k, p in enumerate(parts) if p[0] not in _BODY_ROLES), len(parts))
    curves = parts[n_body:]
    # the reconstruction checks every stroke's role and joint before the body: a list it would
    # refuse for a curve (or with a body stroke after a curve) goes to it whole, for its message
    if any(role not in _sk.CURVE_ROLES or (joint is not None and joint not in CANONICAL_INDEX)
           for role, _, joint in curves):
        return _sk.reconstruct(strokes, allow_partial=True)
    key = _body_key(parts[:n_body])
    body = _BODIES.get(key) if key is not None else None
    if body is None:
        body = _sk.reconstruct(strokes[:n_body], allow_partial=True)
        if key is not None:
            _BODIES.put(key, body)
    if not curves:
        return body
    motion, rotation = [], []
    for k, (role, pts, joint) in enumerate(curves, start=n_body):
        make = _sk.motion_curve if role == "motion" else _sk.rotation_curve
        (motion if role == "motion" else rotation).append(
            make(pts, body.positions, body.present, joint=joint, name=f"stroke {k} ({role})"))
    return replace(body, motion_curves=tuple(motion), rotation_curves=tuple(rotation))


def _strokes_of(doc, i: int) -> tuple[list, float | None]:
    """The :class:`core.sketch.Stroke` list and time of one sketch document. Rows of two or three
    numbers get ``t = 0`` and ``pressure = 1`` as the format says."""
    if not isinstance(doc, Mapping):
        raise SketchQueryError(f"sketch {i}: a sketch document must be a JSON object, got {type(doc).__name__}")
    strokes = doc.get("strokes")
    if not isinstance(strokes, (list, tuple)):
        raise SketchQueryError(f"sketch {i}: 'strokes' must be a list")
    t = doc.get("time")
    if t is not None:
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise SketchQueryError(f"sketch {i}: time must be a number of seconds, got {t!r}"[:200])
        t = float(t)
    out = []
    for k, s in enumerate(strokes):
        if not isinstance(s, Mapping):
            raise SketchQueryError(f"sketch {i}: stroke {k} must be an object with 'role' and 'points'")
        role = s.get("role")
        if role not in _sk.ROLES:
            raise SketchQueryError(f"sketch {i}: stroke {k} has role {role!r}, expected one of "
                                   f"{', '.join(_sk.ROLES)}"[:300])
        try:
            out.append(_sk.Stroke(role, s.get("points"), s.get("joint")))
        except ValueError as exc:
            raise SketchQueryError(f"sketch {i}: stroke {k} ({role}): {exc}") from None
    return out, t


def _plain(doc: Mapping, i: int) -> dict:
    """A deep copy of ``doc`` as plain JSON values (lists, not tuples or arrays)."""
    try:
        return json.loads(json.dumps(doc, allow_nan=False, default=_array_default))
    except (TypeError, ValueError) as exc:
        raise SketchQueryError(f"sketch {i}: not a JSON document ({exc})") from None


def _array_default(v):
    tolist = getattr(v, "tolist", None)  # numpy arrays and scalars
    if tolist is None:
        raise TypeError(f"{type(v).__name__} is not JSON")
    return tolist()
