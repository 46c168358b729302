"""Distinct answers: near-identical results grouped, and the depth-flipped reading of a pose.

A library holds cyclic movements (a jumping jack every second) and one movement in several
takes, so the ranked results of a query often hold the same 3D pose several times, each scored
within a few thousandths of the others. A results grid that shows each of them spends its first
tiles on one answer. :func:`group_results` collapses them: results whose body-frame poses lie
within ``threshold`` (mean joint distance in units of stature, after centring the pelvis and the
best turn about the vertical, mirror allowed: :func:`sketchanim.core.consensus.turned_distance`,
the bench's pose hit metric) of a group's representative join that group. Groups are built
greedily in score order, each around its best-scored member (its representative), so a group
never chains poses that are further than ``threshold`` from the one shown.

Under orthographic projection a pose and its reflection through the image plane draw the same
figure: :func:`depth_flip` reverses every joint's depth (the camera-frame coordinate along the
view direction) about the pelvis and relabels left and right, so that the reflected body is a
valid body again (a reflection turns a left hand into a right one). The reflected body projects
to the drawing with its left/right labels exchanged, which a drawing does not carry either.
Seen from a level camera (elevation 0) the reflection is the mirrored pose turned about the
vertical, so under the pose metric (mirror and turn allowed) it is the pose itself; from above or
below it is the mirrored pose tilted by twice the elevation about a horizontal axis: a distinct
3D reading of the drawing that the library may or may not hold.

The ambiguity a person meets more often is one limb's: an arm drawn short reaches toward the
viewer or away from it. :func:`limb_flip` reflects one arm or leg through the image plane at
its shoulder or hip, the rest kept: the same drawing with the same labels.

:func:`distinct_grid` orders groups for a grid and, when the top result's depth-flipped reading
is not within ``threshold`` of any result in the first row, moves the best-scored result close
to it (searched among the given results only) into the first row (``limbs=True``: each limb's
flip after it, while the first row has room); :func:`distinct_results` returns just the
resulting order of representatives (what the bench compares against the plain ranking).

Pure numpy; the caller passes the results' poses, scores and matched cameras.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import camera_axes
from .consensus import turned_distance
from .skeleton import CANONICAL_INDEX, MIRROR_INDEX, N_CANONICAL

__all__ = ["DEFAULT_ROW", "DEFAULT_THRESHOLD", "FLIP_MISSING", "LIMBS", "DistinctGrid", "depth_flip",
           "distinct_grid", "distinct_results", "group_results", "limb_flip"]

DEFAULT_THRESHOLD = 0.03
"""Poses closer than this (mean joint distance, units of stature) are shown as one tile. Below
the bench's pose hit radius (0.05): chosen on the tune split of ``bench/distinct.py`` (0.03,
0.04, 0.05 tried on the cmu-iclone and the 30 fps harsh libraries, 5 % and 10 % drawing error:
0.03 gave the best or equal pose hit@10 in all four; 0.05 lost hits at 10 %, its groups hiding
poses the bench counts as other answers)."""

DEFAULT_ROW = 3
"""Tiles in the results grid's first row (``app.results.GRID_COLS``)."""

FLIP_MISSING = "depth-flipped alternative not in the library"
"""What :class:`DistinctGrid` says when no result is close to the top result's depth flip."""


def _poses(poses, stature) -> np.ndarray:
    p = np.asarray(poses, np.float64)
    if p.ndim != 3 or p.shape[1:] != (N_CANONICAL, 3):
        raise ValueError(f"poses must have shape (N, {N_CANONICAL}, 3), got {p.shape}")
    s = np.broadcast_to(np.asarray(stature, np.float64), (len(p),))
    if not (np.isfinite(s).all() and (s > 0).all()):
        raise ValueError("stature must be finite and positive")
    return p / s[:, None, None]


def _scores(scores, n: int) -> np.ndarray:
    s = np.asarray(scores, np.float64)
    if s.shape != (n,):
        raise ValueError(f"scores must have shape ({n},), got {s.shape}")
    return s


def _order(scores: np.ndarray) -> np.ndarray:
    # best first; ties (and NaN, last) keep their given order
    key = np.where(np.isnan(scores), -np.inf, scores)
    return np.argsort(-key, kind="stable")


def group_results(poses, scores, stature=1.0, threshold: float = DEFAULT_THRESHOLD) -> list[list[int]]:
    """Near-identical results as groups, best group first.

    Parameters
    ----------
    poses : float array [N, 18, 3]
        Body-frame joint positions of the results' matched frames (any unit; see ``stature``).
    scores : float array [N]
        The results' scores (higher is better).
    stature : float or float array [N]
        The poses' stature in their unit (1 for the library's normalised body frame).
    threshold : float
        Same-pose radius, units of stature (mean joint distance, turn about the vertical and
        mirror allowed).

    Returns
    -------
    list of list of int
        Indices into the results. Each group is its representative (the best-scored member)
        followed by the other members in score order; groups in the order of their
        representative's score. Every result is in exactly one group.
    """
    p = _poses(poses, stature)
    s = _scores(scores, len(p))
    if len(p) == 0:
        return []
    order = _order(s)
    dist = turned_distance(p[:, None], p[None, :])  # [N, N]
    left = np.ones(len(p), bool)
    groups = []
    for i in order:
        if not left[i]:
            continue
        members = [int(j) for j in order if left[j] and (j == i or dist[j, i] <= threshold)]
        left[members] = False
        groups.append(members)
    return groups


def depth_flip(pose, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """The reflection of a pose through the image plane of a camera, left and right relabelled.

    Parameters
    ----------
    pose : float array [18, 3] (or [..., 18, 3])
        Body-frame joint positions (:mod:`sketchanim.core.camera`'s frame, the matched camera's).
    azimuth_deg, elevation_deg : float
        The camera (degrees, :func:`sketchanim.core.camera.camera_axes`).

    Returns
    -------
    float array, the shape of ``pose``
        ``q[MIRROR_INDEX[j]] = p_j - 2 ((p_j - p_pelvis) . d) d`` with ``d`` the view direction:
        every joint's depth negated relative to the pelvis, then the left and right joints
        exchanged. Projected through the same camera it gives the pose's drawing with left and
        right exchanged; flipping twice gives the pose back.
    """
    p = np.asarray(pose, np.float64)
    if p.shape[-2:] != (N_CANONICAL, 3):
        raise ValueError(f"pose must have shape (..., {N_CANONICAL}, 3), got {p.shape}")
    _, _, d = camera_axes(np.radians(float(azimuth_deg)), np.radians(float(elevation_deg)))
    depth = (p - p[..., :1, :]) @ d  # [..., 18]
    return (p - 2.0 * depth[..., None] * d)[..., MIRROR_INDEX, :]


# the limbs a drawing leaves in depth on their own: (root joint, the joints that follow it)
LIMBS: dict[str, tuple[str, tuple[str, ...]]] = {
    "l_arm": ("l_shoulder", ("l_elbow", "l_hand")),
    "r_arm": ("r_shoulder", ("r_elbow", "r_hand")),
    "l_leg": ("l_hip", ("l_knee", "l_foot")),
    "r_leg": ("r_hip", ("r_knee", "r_foot")),
}


def limb_flip(pose, azimuth_deg: float, elevation_deg: float, limb: str) -> np.ndarray:
    """One limb reflected through the image plane at its root, the rest of the pose kept.

    Parameters
    ----------
    pose : float array [18, 3] (or [..., 18, 3])
        Body-frame joint positions.
    azimuth_deg, elevation_deg : float
        The camera (degrees).
    limb : str
        A key of :data:`LIMBS` (``"l_arm"``, ``"r_arm"``, ``"l_leg"``, ``"r_leg"``).

    Returns
    -------
    float array, the shape of ``pose``
        The limb's joints ``p_j - 2 ((p_j - p_root) . d) d`` (an arm reaching toward the
        viewer now reaching away by as much): the same drawing with the same labels, every
        bone its length; flipping twice gives the pose back.
    """
    p = np.array(pose, np.float64)
    if p.shape[-2:] != (N_CANONICAL, 3):
        raise ValueError(f"pose must have shape (..., {N_CANONICAL}, 3), got {p.shape}")
    root, joints = LIMBS[limb]
    r = CANONICAL_INDEX[root]
    idx = [CANONICAL_INDEX[j] for j in joints]
    _, _, d = camera_axes(np.radians(float(azimuth_deg)), np.radians(float(elevation_deg)))
    depth = (p[..., idx, :] - p[..., r:r + 1, :]) @ d
    p[..., idx, :] -= 2.0 * depth[..., None] * d
    return p


@dataclass(frozen=True)
class DistinctGrid:
    """A grid of distinct answers.

    Attributes
    ----------
    groups : tuple of tuple of int
        Indices into the results, in grid order; each group its representative first.
    flipped : int
        Index of the result placed in the first row as the top result's depth-flipped
        alternative; -1 when none was placed.
    note : str
        ``""``, or :data:`FLIP_MISSING` when the top result's depth flip is a distinct reading
        (no first-row result is within the threshold of it) and no result is close to it.
    alternatives : tuple of int
        Every result placed in the first row as another reading of the top result's drawing
        (the depth flip first when placed, then limb flips: ``limbs=True``).
    """

    groups: tuple[tuple[int, ...], ...]
    flipped: int = -1
    note: str = ""
    alternatives: tuple[int, ...] = ()

    @property
    def order(self) -> list[int]:
        """The representatives in grid order (one index per tile)."""
        return [g[0] for g in self.groups]


def distinct_grid(poses, scores, cameras, stature=1.0, *, threshold: float = DEFAULT_THRESHOLD,
                  flip: bool = True, limbs: bool = False, row: int = DEFAULT_ROW) -> DistinctGrid:
    """Group the results (:func:`group_results`) and put the top result's other readings of the
    drawing (its depth flip; with ``limbs`` also each limb's) in the first row.

    Parameters
    ----------
    poses : float array [N, 18, 3]
        Body-frame poses of the results' matched frames.
    scores : float array [N]
    cameras : float array [N, 2]
        Each result's matched camera ``(azimuth_deg, elevation_deg)`` in its pose's body frame.
    stature : float or float array [N]
        The poses' stature in their unit.
    threshold : float
        Same-pose radius (units of stature), for grouping and for "close to a reading".
    flip : bool
        Look for the depth-flipped alternative (:func:`depth_flip`).
    limbs : bool
        Also look for each limb's depth flip (:func:`limb_flip`), after the whole pose's.
    row : int
        Tiles in the first row (at most ``row - 1`` alternatives: the top result keeps its tile).

    Returns
    -------
    DistinctGrid
        A reading within ``threshold`` of a first-row tile moves nothing. Otherwise the
        best-scored result within ``threshold`` of it, outside the first row, joins the first
        row's end (the tiles it displaces move to the second row, in order): its group moves
        whole when it is the group's representative, else it leaves its group as a tile of
        its own.
    """
    p = _poses(poses, stature)
    s = _scores(scores, len(p))
    cams = np.asarray(cameras, np.float64)
    if cams.shape != (len(p), 2):
        raise ValueError(f"cameras must have shape ({len(p)}, 2), got {cams.shape}")
    groups = group_results(p, s, 1.0, threshold)
    done = DistinctGrid(tuple(tuple(g) for g in groups))
    if not (flip or limbs) or not groups or row < 2:
        return done
    top = groups[0][0]
    if not np.isfinite(cams[top]).all():
        return done
    readings = [("body", depth_flip(p[top], *cams[top]))] if flip else []
    if limbs:
        readings += [(name, limb_flip(p[top], *cams[top], name)) for name in LIMBS]
    alts: list[list[int]] = []
    flipped, note = -1, ""
    order = _order(s)
    for name, reading in readings:
        if len(alts) >= row - 1:
            break
        first = [g[0] for g in groups[:row - len(alts)]] + [g[0] for g in alts]
        near = turned_distance(p, reading) <= threshold  # [N]
        if near[first].any():
            continue
        cand = [int(i) for i in order if near[i] and i not in first]
        if not cand:
            if name == "body":
                note = FLIP_MISSING
            continue
        pick = cand[0]
        k = next(n for n, g in enumerate(groups) if pick in g)
        if groups[k][0] == pick:
            alts.append(groups.pop(k))
        else:  # a member of a group whose representative is not close to the reading: its own tile
            groups[k] = [i for i in groups[k] if i != pick]
            alts.append([pick])
        if name == "body":
            flipped = pick
    keep = max(row - len(alts), 0)
    grid = groups[:keep] + alts + groups[keep:]
    return DistinctGrid(tuple(tuple(g) for g in grid), flipped, note, tuple(g[0] for g in alts))


def distinct_results(poses, scores, cameras, stature=1.0, *, threshold: float = DEFAULT_THRESHOLD,
                     flip: bool = True, limbs: bool = False, row: int = DEFAULT_ROW) -> list[int]:
    """The grid order of distinct results: one index (into the results) per tile.

    :func:`distinct_grid`'s representatives in order (see there for the parameters): the
    bench's results with grouping (``--distinct``), to set beside the plain ranking.
    """
    return distinct_grid(poses, scores, cameras, stature, threshold=threshold, flip=flip, limbs=limbs,
                         row=row).order
