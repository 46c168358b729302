"""The data of a match: the bone table, the snapshot index, the prepared query, the results and
the search plan.

Everything here is plain numpy; the index's angle codes are computed by :mod:`.codes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ..bone_table import BONE_KINDS, BONE_SLOTS, N_CENTRE, N_LIMB  # noqa: F401  (BONE_KINDS re-exported)
from ..pose2d import Pose2D
from ..skeleton import CANONICAL_INDEX, N_CANONICAL
from ._kernel_ops import LANES
from .codes import angle_codes

# Camera prior: elevations (deg) outside [low, high] are less likely (animators draw from about
# eye level or a little above; from below and straight above are rare). The penalty on the
# normalised error rises linearly in sin(elevation) from 0 at the bound to ``weight`` at the
# pole; it is part of the reported score, and makes the depth-reversed reading of a pose (the
# mirror-in-depth seen from the opposite elevation) lose against the upright one.
ELEVATION_PRIOR = (-30.0, 60.0, 0.03)

# A sketched bone shorter than this fraction of the figure's size gets a proportionally smaller
# weight: its direction is mostly drawing noise (a shoulder seen from the side). Chosen with
# bench/robustness.py (bench/README.md, "The matcher's constants").
RELIABLE_LENGTH = 0.25

N_BONES = len(BONE_SLOTS)
BONE_NAMES: tuple[str, ...] = tuple(s[0] for s in BONE_SLOTS)
BONE_FROM = np.array([CANONICAL_INDEX[s[1]] for s in BONE_SLOTS], np.int64)
BONE_TO = np.array([CANONICAL_INDEX[s[2]] for s in BONE_SLOTS], np.int64)
BONE_WEIGHT = np.array([s[3] for s in BONE_SLOTS], np.float64)

SWAP_NAMES: tuple[str, ...] = ("none", "arms", "legs", "both")

FrameSource = Callable[[int], np.ndarray]


class MatchError(ValueError):
    """A query that cannot be matched (no usable bones, an empty database...)."""


def elevation_prior(el) -> np.ndarray:
    """Normalised-error penalty of camera elevations ``el`` (radians): 0 inside
    ``ELEVATION_PRIOR``'s range, rising linearly in sin(el) to its weight at the poles."""
    lo, hi, lam = ELEVATION_PRIOR
    slo, shi = math.sin(math.radians(lo)), math.sin(math.radians(hi))
    se = np.sin(el)
    return lam * (np.maximum(0.0, slo - se) / (1 + slo) + np.maximum(0.0, se - shi) / (1 - shi))


# ---------------------------------------------------------------------------------------------
# Database side


def bone_vectors(positions: np.ndarray) -> np.ndarray:
    """3D bone vectors of body-frame poses.

    Parameters
    ----------
    positions : array [N, 18, 3]

    Returns
    -------
    float32 array [N, N_BONES, 3], in ``BONE_SLOTS`` order.
    """
    p = np.asarray(positions, dtype=np.float32)
    return p[:, BONE_TO] - p[:, BONE_FROM]


def blocked(vectors: np.ndarray) -> np.ndarray:
    """[N, B, 3] bone vectors -> [ceil(N / LANES), B, 3, LANES] float32, zero padded."""
    n, b, _ = vectors.shape
    nblk = max(1, -(-n // LANES))
    out = np.zeros((nblk * LANES, b, 3), np.float32)
    out[:n] = vectors
    return np.ascontiguousarray(out.reshape(nblk, LANES, b, 3).transpose(0, 2, 3, 1))


# snapshots turned into bone vectors at a time by :func:`blocked_bone_vectors` (a multiple of LANES)
_BUILD_CHUNK = 1024 * LANES


def blocked_bone_vectors(positions: np.ndarray, chunk: int = _BUILD_CHUNK) -> np.ndarray:
    """``blocked(bone_vectors(positions))`` for positions [N, 18, 3], built ``chunk`` snapshots
    at a time into the output: the same float32 values, without the three full-size
    temporaries of the two steps (at 2M snapshots they raised the peak by about 1.2 GiB)."""
    pos = np.asarray(positions)
    n = pos.shape[0]
    nblk = max(1, -(-n // LANES))
    out = np.zeros((nblk, N_BONES, 3, LANES), np.float32)
    step = max(LANES, int(chunk) // LANES * LANES)
    for s in range(0, n, step):
        e = min(n, s + step)
        out[s // LANES: s // LANES + -(-(e - s) // LANES)] = blocked(bone_vectors(pos[s:e]))
    return out


@dataclass(frozen=True, eq=False)
class SnapshotIndex:
    """Snapshots prepared for the kernels.

    Attributes
    ----------
    vectors : float32 array [n_blocks, N_BONES, 3, LANES]
        Bone vectors, structure of arrays, padded with zero bones to whole blocks.
    n : int
        Number of real snapshots.
    clip_ids, frames : int arrays [n]
        Clip id and 0-based source frame of every snapshot.
    times : float array [n]
        Seconds into the clip (``frames / fps``).
    codes : int8 array [n_blocks, T, N_BONES, LANES] or None
        Angle codes of every bone seen from the start views of ``code_views``
        (:func:`.codes.angle_codes`), read by the coarse pass instead of projecting.
    code_views : str
        The view set the codes were computed for.
    """

    vectors: np.ndarray
    n: int
    clip_ids: np.ndarray
    frames: np.ndarray
    times: np.ndarray
    codes: np.ndarray | None = None
    code_views: str = "cube"

    @classmethod
    def build(cls, positions, clip_ids=None, frames=None, fps=120.0, code_views: str | None = "cube") -> "SnapshotIndex":
        """Index body-frame snapshot poses.

        Parameters
        ----------
        positions : array [N, 18, 3]
            Body-frame joint positions (pelvis at the origin, stature 1, facing +Z, Y up).
        clip_ids, frames : int arrays [N] or None
            Default: one clip 0 with frames 0..N-1.
        fps : float or array [N]
            Source frame rate of each snapshot's clip (for the +-1 s neighbourhoods).
        code_views : str or None
            Start views whose angle codes are precomputed for the coarse pass (None: none; the
            coarse pass then projects every start view; 7 bytes per bone and snapshot for "cube").
        """
        pos = np.asarray(positions)
        if pos.ndim != 3 or pos.shape[1:] != (N_CANONICAL, 3):
            raise MatchError(f"snapshot positions must have shape (N, {N_CANONICAL}, 3), got {pos.shape}")
        n = pos.shape[0]
        clip_ids = np.zeros(n, np.int64) if clip_ids is None else np.asarray(clip_ids, np.int64)
        frames = np.arange(n, dtype=np.int64) if frames is None else np.asarray(frames, np.int64)
        if clip_ids.shape != (n,) or frames.shape != (n,):
            raise MatchError("clip_ids and frames must have one entry per snapshot")
        fps = np.broadcast_to(np.asarray(fps, np.float64), (n,))
        vec = blocked_bone_vectors(pos)
        codes = None if code_views is None else angle_codes(vec, code_views)
        return cls(vec, n, clip_ids, frames, frames / fps, codes, code_views or "")

    @property
    def n_blocks(self) -> int:
        return self.vectors.shape[0]

    def flat_vectors(self, idx=None) -> np.ndarray:
        """Bone vectors [m, N_BONES, 3] of snapshots ``idx`` (all when None)."""
        if idx is None:
            idx = np.arange(self.n)
        idx = np.asarray(idx, np.int64)
        return self.vectors[idx // LANES, :, :, idx % LANES]


# ---------------------------------------------------------------------------------------------
# Query side


@dataclass(frozen=True, eq=False)
class Query:
    """A 2D pose prepared for the kernels.

    Attributes
    ----------
    dirs : float32 array [N_BONES, 2]
        Unit sketched bone directions (image x right, y down); zero where absent.
    weights : float32 array [N_BONES]
        Importance weight of every sketched bone (0 where absent).
    lr_known : bool
        False: search all four left/right assignments.
    vecs : float32 array [N_BONES, 2] or None
        Sketched bone vectors in units of the figure's size (the larger side of its joints'
        bounding box), zero where absent: what the fitted start camera is fitted to
        (:mod:`sketchanim.core.camera_fit`). None: unknown (the coarse pass then uses start views).
    """

    dirs: np.ndarray
    weights: np.ndarray
    lr_known: bool = False
    vecs: np.ndarray | None = None

    @property
    def angles(self) -> np.ndarray:
        """Sketched bone angles, float32 [N_BONES], ``atan2(y, x)`` in image coordinates."""
        return np.arctan2(self.dirs[:, 1], self.dirs[:, 0]).astype(np.float32)

    @property
    def weight_sum(self) -> float:
        return float(self.weights.sum(dtype=np.float64))

    @property
    def bones(self) -> tuple[str, ...]:
        """Names of the bones the query has."""
        return tuple(n for n, w in zip(BONE_NAMES, self.weights) if w > 0)


def prepare_query(pose: Pose2D, weights=None, reliable_length: float | None = None) -> Query:
    """Sketched bone directions and weights of a 2D pose.

    Parameters
    ----------
    pose : Pose2D
    weights : array [N_BONES] or None
        Per-slot weights (default ``BONE_WEIGHT``).
    reliable_length : float or None
        (default ``RELIABLE_LENGTH``) Bones shorter than this fraction of the figure's size (the
        larger side of the bounding box of its joints) are down-weighted in proportion.

    Raises
    ------
    MatchError
        When the pose has no bone of the table.
    """
    w = BONE_WEIGHT if weights is None else np.asarray(weights, np.float64)
    if reliable_length is None:
        reliable_length = RELIABLE_LENGTH
    if w.shape != (N_BONES,):
        raise MatchError(f"weights must have shape ({N_BONES},), got {w.shape}")
    p = pose.points
    have = pose.present[BONE_FROM] & pose.present[BONE_TO]
    d = np.where(have[:, None], p[BONE_TO] - p[BONE_FROM], 0.0)
    length = np.hypot(d[:, 0], d[:, 1])
    have &= length > 0
    if not have.any():
        raise MatchError("the pose has no bone to match (need at least two connected joints)")
    dirs = np.where(have[:, None], d / np.where(length > 0, length, 1.0)[:, None], 0.0)
    ww = np.where(have, w, 0.0)
    pts = p[pose.present]
    size = float(np.max(pts.max(0) - pts.min(0)))
    if reliable_length > 0 and size > 0:
        ww = ww * np.clip(length / (reliable_length * size), 0.0, 1.0)
    if not np.any(ww > 0):
        raise MatchError("the pose's bones all have zero weight")
    vecs = np.where(have[:, None], d / size, 0.0) if size > 0 else None
    return Query(dirs.astype(np.float32), ww.astype(np.float32), bool(pose.lr_known),
                 None if vecs is None else vecs.astype(np.float32))


def _as_query(q) -> Query:
    # prepare_query is looked up in this module at call time (bench/robustness.py replaces it)
    if isinstance(q, Query):
        return q
    if isinstance(q, Pose2D):
        return prepare_query(q)
    raise TypeError(f"expected a Pose2D or Query, got {type(q).__name__}")


# ---------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True, eq=False)
class Matches:
    """Ranked results (best first), one per clip neighbourhood.

    Attributes (arrays [K])
    -----------------------
    snapshot : int  index into the SnapshotIndex (-1 when the frame came from frame refinement only)
    clip_id, frame : int
    time : float  seconds into the clip
    score : float  S_p in [0, 1], the shown score: the results are sorted by it
    azimuth_deg, elevation_deg : float  the estimated camera
    swap : int  index into ``SWAP_NAMES``
    fit_score : float or None  the result's own fit score (None: ``score`` itself). In
        expected-hit order ``score`` is the fit score capped by the one above it
        (:func:`sketchanim.core.expected_hits.shown_scores`), so ``fit_score >= score``.
    support : int or None  in expected-hit order, how many of the ``pool`` best-fitting
        candidates lie within :data:`sketchanim.core.expected_hits.RADIUS` of the result's pose
        (itself included); None otherwise

    Other attributes
    ----------------
    ranking : str  ``"fit"`` (best fit first) or ``"expected_hits"`` (a loose drawing's
        expected-hit order, :mod:`sketchanim.core.expected_hits`, where it is not the fit order:
        then some result's ``score`` is below its ``fit_score``)
    pool : int  the number of candidates ``support`` counts among (0 in fit order)
    """

    snapshot: np.ndarray
    clip_id: np.ndarray
    frame: np.ndarray
    time: np.ndarray
    score: np.ndarray
    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    swap: np.ndarray
    fit_score: np.ndarray | None = None
    ranking: str = "fit"
    support: np.ndarray | None = None
    pool: int = 0

    def __len__(self) -> int:
        return len(self.score)

    def swap_name(self, i: int) -> str:
        return SWAP_NAMES[int(self.swap[i])]

    def fit_scores(self) -> np.ndarray:
        """float array [K]: every result's own fit score (``score`` where ``fit_score`` is None)."""
        return np.asarray(self.score if self.fit_score is None else self.fit_score, np.float64)

    def records(self) -> list[dict]:
        """Plain dicts with the fields of a ``sketchanim.matches/1`` result (no ``source``),
        with ``fit_score`` where it differs from ``score`` and, in expected-hit order,
        ``support``: ``[n, pool]`` (not a document field; :class:`Matches`)."""
        fit = self.fit_scores()
        out = []
        for i in range(len(self)):
            rec = {"clip_id": int(self.clip_id[i]), "frame": int(self.frame[i]),
                   "time": float(self.time[i]), "score": float(self.score[i]),
                   "camera": {"azimuth_deg": float(self.azimuth_deg[i]),
                              "elevation_deg": float(self.elevation_deg[i])},
                   "swap": self.swap_name(i)}
            if float(fit[i]) != rec["score"]:
                rec["fit_score"] = float(fit[i])
            if self.support is not None and self.ranking == "expected_hits":
                rec["support"] = [int(self.support[i]), int(self.pool)]
            out.append(rec)
        return out


@dataclass(frozen=True)
class Candidates:
    """Scored snapshots of a search pass (arrays [m], best first)."""

    snapshot: np.ndarray
    score: np.ndarray
    az: np.ndarray
    el: np.ndarray
    swap: np.ndarray


# ---------------------------------------------------------------------------------------------
# The search plan

# The coarse pass prunes only databases of at least _PRUNE_MIN_BLOCKS blocks; its threshold is
# the quantile of a sample of about _SAMPLE_BLOCKS blocks (search._sample_threshold).
_SAMPLE_BLOCKS = 96
_PRUNE_MIN_BLOCKS = 128


@dataclass(frozen=True)
class SearchPlan:
    """How the camera search is staged.

    Every snapshot gets the coarse search: its ``coarse_starts`` best ``coarse_views``, each
    refined over the halving rounds ``coarse_steps_deg``, the best kept; the best
    ``max(keep_fraction * n, min_keep)`` are searched again in full: the ``fine_views``,
    refinement from the ``fine_starts`` best of them over the steps ``fine_steps_deg``, the
    best result kept. ``exhaustive`` runs that full search on every snapshot.

    The coarse pass runs in two stages: stage A, every snapshot, refines the ``coarse_starts``
    best coarse views over ``coarse_steps_deg`` and keeps the best; stage B continues the
    refinement over ``coarse_refine_deg`` for the ``prune_fraction`` best of them only (with
    codes: those whose stage-A error is below the quantile measured on a sample of about
    ``_SAMPLE_BLOCKS`` blocks; databases under ``_PRUNE_MIN_BLOCKS`` blocks, or without codes,
    continue every snapshot). With ``late_start`` and one coarse start, stage B also refines
    the second best start view over ``coarse_steps_deg`` and continues from the better of the
    two: a snapshot whose first start ends in another basin is rescued, and only the best
    fraction pay for the second start.

    ``coded_views``: read the start views from the index's precomputed angle codes when it has
    them for ``coarse_views`` (:attr:`SnapshotIndex.codes`), else project them.

    ``fit_start``: when the query has at least ``fit_min_bones`` weighted bones and its bone
    vectors (:attr:`Query.vecs`), the coarse pass is instead: every snapshot scored at the better
    of its two fitted start cameras (:mod:`sketchanim.core.camera_fit`), and the
    ``fit_prune_fraction`` best refined over ``fit_steps_deg``, no start views (small databases
    refine every snapshot). A partial sketch's fit is looser: its survivors refine over
    ``fit_partial_steps_deg`` instead. Under ``fit_min_bones`` the coded plan runs: three bones
    determine an affine fit, but barely.

    ``refine_margin``: the full-rate frame refinement of :func:`.staged_search.search` (when
    given frames) covers the gaps between snapshots (:mod:`.coverage`): every candidate scoring
    within this margin of the best has the frames from its previous snapshot to its next one
    searched, the best candidates first, up to ``refine_frames`` frames searched, by the same
    staged search as the snapshots, the ``refine_keep`` best of them searched in full. The
    gaps are first searched at about ``refine_rate`` frames per second (every k-th frame of a
    faster clip; 0: every frame), then the skipped frames around the best of them. None: only
    the frames within ``window_s`` of the ``refine_top`` best hits, each searched in full.
    ``refine_clips``: the gaps covered lie in at most this many distinct clips (the best
    candidates' clips first; None: no limit): every clip is read whole through the frame
    source, about 0.6 ms a clip when it is not in the library's clip cache; every cap measured
    lost source frames (bench/README.md, "Memory at 2M snapshots").

    The defaults were chosen with bench/robustness.py and bench/latency.py; the figures behind
    each (the fraction of queries whose exhaustive top 10 survive each coarse pass, and its
    cost) are in bench/README.md, "The staged search plan", and ``bench/coarse_fidelity.py``
    prints them for the passes in this code.
    """

    coarse_views: str = "cube"
    coarse_steps_deg: tuple = (30.0, 15.0)
    fine_views: str = "dense"
    fine_starts: int = 2
    fine_steps_deg: tuple = (15.0, 7.5, 3.75, 1.875, 0.9375)
    keep_fraction: float = 0.02
    min_keep: int = 256
    exhaustive: bool = False
    coded_views: bool = True
    coarse_starts: int = 1
    prune_fraction: float = 0.3
    coarse_refine_deg: tuple = (7.5,)
    late_start: bool = True
    fit_start: bool = True
    fit_steps_deg: tuple = (7.5,)
    fit_partial_steps_deg: tuple = (15.0, 7.5)
    fit_prune_fraction: float = 0.2
    fit_min_bones: int = 6
    refine_margin: float | None = 0.06
    refine_frames: int = 5000
    refine_keep: int = 256
    refine_rate: float = 30.0
    refine_clips: int | None = None

    def fit_steps(self, q: Query) -> np.ndarray:
        """The refinement rounds after a fitted start: ``fit_steps_deg`` for a sketch with every
        bone, ``fit_partial_steps_deg`` for one with some missing (its fit is looser)."""
        full = int(np.count_nonzero(q.weights > 0)) == N_BONES
        return np.radians(np.asarray(self.fit_steps_deg if full else self.fit_partial_steps_deg, np.float64))

    def fits(self, q: Query) -> bool:
        """Whether the coarse pass of ``q`` starts from fitted cameras (:mod:`sketchanim.core.camera_fit`)."""
        return self.fit_start and q.vecs is not None and int(np.count_nonzero(q.weights > 0)) >= self.fit_min_bones

    @property
    def coarse_steps(self) -> np.ndarray:
        return np.radians(np.asarray(self.coarse_steps_deg, np.float64))

    @property
    def coarse_refine(self) -> np.ndarray:
        return np.radians(np.asarray(self.coarse_refine_deg, np.float64))

    @property
    def fine_steps(self) -> np.ndarray:
        return np.radians(np.asarray(self.fine_steps_deg, np.float64))

    def n_keep(self, n: int) -> int:
        return min(n, max(int(math.ceil(self.keep_fraction * n)), self.min_keep))


DEFAULT_PLAN = SearchPlan()


def _plan(plan, kw) -> SearchPlan:
    plan = DEFAULT_PLAN if plan is None else plan
    return replace(plan, **kw) if kw else plan
