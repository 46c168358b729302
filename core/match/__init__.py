"""Matching a 2D pose against the snapshot database: scores and the staged camera search.

For every snapshot the camera the sketch was drawn from is estimated (start views or cameras
fitted to the sketch, then halving refinement steps around the best of them), and the pose error
of the paper (Eq. 1) is the weighted mean angle between each projected 3D bone and the sketched
bone, normalised to [0, 1] by pi and the total weight, plus a small camera prior on extreme
elevations (``ELEVATION_PRIOR``); the score is ``S_p = 1 - error`` (Eq. 2).

Left and right are unknown in a sketch: arms and legs are independent terms of the sum, so the
best of the four assignments is the better assignment per limb pair, found in one pass.

Two implementations of the same scores:

* numba kernels (:mod:`.kernels`): bone vectors in structure-of-arrays blocks of ``LANES``
  snapshots that run the same camera schedule in lock step; the inner lane loops are
  generated (:mod:`._kernelgen` writes :mod:`._unrolled_eval`) from the bone table and the
  scratch layout of :mod:`._kernel_ops`;
* a pure-numpy reference (:mod:`.reference`: ``errors_reference``, ``score_reference``,
  ``score_all_reference``, ``search(..., reference=True)``) the tests compare with, and what
  answers while the kernels compile (:mod:`.reference_search`: :func:`kernels_ready`,
  :func:`kernel_cache_warm`, :func:`search_reference`).

The staged search (:class:`SearchPlan`, :mod:`.staged_search`): every snapshot gets a coarse
camera search. For a sketch of 6 bones or more it starts from cameras fitted in closed form to the
sketch (:mod:`sketchanim.core.camera_fit`: least-squares fits with the arms as drawn and
swapped, the better camera by pose error), the best 20 % refined by one 7.5 deg round (15 and
7.5 deg for a partial sketch); for fewer bones, from start views read from angle codes
precomputed with the index (:mod:`.codes`), then two projected rounds from the best, the best
30 % getting a second start from the next best view and a third round. The best fraction gets
the full search (a dense grid of start views, refinement from the two best, down to about
1 deg). When the caller supplies the full-rate frames, the motion between snapshots is then
searched (:mod:`.coverage`, ``SearchPlan.refine_margin``): every hit scoring within the margin of
the best has the whole gap to its neighbouring snapshots gathered (best first, up to
``refine_frames`` frames) and scored like the snapshots, so a source frame whose nearest
snapshots score poorly is still found; the refined hits are reordered by how well their joints, seen from their cameras, land on
the drawn joints (:mod:`sketchanim.core.joint_fit`: the reported score is then
``S_p - beta x joint residual``, which separates the many poses whose bone angles tie under
pen noise), and one result is kept per clip neighbourhood (hits within ``suppress_s`` of a
better one in the same clip are dropped).

Modules: :mod:`.types` (the bone table, :class:`SnapshotIndex`, :class:`Query`,
:class:`Matches`, :class:`Candidates`, :class:`SearchPlan`), :mod:`.codes` (start-view angle
codes), :mod:`.kernels` (every numba kernel), :mod:`.reference` (the numpy reference),
:mod:`.staged_search` (the staged search and its kernel runs), :mod:`.coverage` (which
full-rate frames between snapshots the refinement searches). The names below are the package's
interface; the private ones are for the tests and the benches.
"""

from __future__ import annotations

from ._kernel_ops import CODE_UNIT, LANES
from .codes import angle_codes, view_tables
from .kernels import KERNEL_SOURCES_SHA256, SearchArgs, _refine_kernel, gather_blocks
from .reference import errors_reference, score_all_reference, score_reference
from .reference_search import kernel_cache_warm, kernels_ready, search_reference
from .staged_search import (FIT_POOL, _coarse_pass, _fit_pass, _run_coarse, _run_coarse_full, _run_fit,
                            _run_kernel, _smallest, kernel_args, score_all, search, suppress)
from .types import (BONE_FROM, BONE_KINDS, BONE_NAMES, BONE_TO, BONE_WEIGHT, DEFAULT_PLAN, ELEVATION_PRIOR, N_BONES,
                    N_CENTRE, N_LIMB, RELIABLE_LENGTH, SWAP_NAMES, Candidates, FrameSource, Matches, MatchError,
                    Query, SearchPlan, SnapshotIndex, _as_query, blocked, bone_vectors, elevation_prior,
                    prepare_query)

__all__ = [
    "BONE_FROM", "BONE_KINDS", "BONE_NAMES", "BONE_TO", "BONE_WEIGHT", "CODE_UNIT", "DEFAULT_PLAN",
    "ELEVATION_PRIOR", "FIT_POOL", "KERNEL_SOURCES_SHA256", "LANES", "N_BONES", "N_CENTRE", "N_LIMB",
    "RELIABLE_LENGTH", "SWAP_NAMES", "Candidates", "FrameSource", "Matches", "MatchError", "Query", "SearchArgs",
    "SearchPlan", "SnapshotIndex", "_as_query", "_coarse_pass", "_fit_pass", "_refine_kernel", "_run_coarse",
    "_run_coarse_full", "_run_fit", "_run_kernel", "_smallest", "angle_codes", "blocked", "bone_vectors",
    "elevation_prior", "errors_reference", "gather_blocks", "kernel_args", "kernel_cache_warm", "kernels_ready",
    "prepare_query", "score_all", "score_all_reference", "score_reference", "search", "search_reference", "suppress",
    "view_tables",
]
