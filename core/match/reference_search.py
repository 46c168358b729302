"""Which implementation of the pose search can answer at once: the numba kernels once they are
compiled or cached, else the numpy reference.

The kernels of :mod:`.kernels` take about 40 s to compile on a 2-core machine the first time
they run after an installation (numba's ``cache=True`` keeps them for later processes, which load
them in well under a second). The numpy reference (:mod:`.reference`) needs no compile and runs
the same staged search in float64: about 0.1 s on the starter library's 145 snapshots, growing
with the library (bench/first_result.py). :func:`kernels_ready` and :func:`kernel_cache_warm` say
whether the fast path would answer without a long compile; :func:`search_reference` is
:func:`.staged_search.search` on the reference, with the same result type and ranking rules.
"""

from __future__ import annotations

from .kernels import _refine_kernel, gather_blocks
from .staged_search import search
from .types import Matches, SnapshotIndex

__all__ = ["kernel_cache_warm", "kernels_ready", "search_reference"]

# the kernels a pose search calls from Python (the others are compiled into these)
_SEARCH_KERNELS = (_refine_kernel, gather_blocks)
_INDEX_HEAD_BYTES = 4096  # the stamp is pickled right after the version, well within this


def kernels_ready() -> bool:
    """Whether the search kernels are compiled (or loaded from the cache) in this process.

    Returns
    -------
    bool
        True once every kernel a pose search calls has a compiled overload: a search then
        costs no compile. False while the first search (or the window's warm-up) still compiles.
    """
    return all(len(k.overloads) > 0 for k in _SEARCH_KERNELS)


def _cached(kernel) -> bool:
    """Whether numba's on-disk cache holds ``kernel`` compiled from the current sources.

    The index file is not unpickled (a pickle runs code; numba reads it only after the folder
    checks of :mod:`sketchanim.numba_cache`): numba writes the source stamp right after the
    version, so a stamp of bytes (the source digest of :class:`sketchanim.numba_cache.SourceCacheLocator`)
    is looked up verbatim in the file's head; another stamp (numba's own ``(mtime, size)``) is
    taken on the index file's presence.
    """
    cache = getattr(kernel, "_cache", None)
    cache_file = getattr(cache, "_cache_file", None)
    if cache_file is None or not getattr(cache, "_enabled", False):
        return False
    try:
        with open(cache_file._index_path, "rb") as f:
            head = f.read(_INDEX_HEAD_BYTES)
    except OSError:  # no index yet, or a cache compiled in memory (its path is below os.devnull)
        return False
    stamp = getattr(cache_file, "_source_stamp", None)
    return stamp in head if isinstance(stamp, bytes) else bool(head)


def kernel_cache_warm() -> bool:
    """Whether the first search of this process would load the kernels from numba's cache
    (under a second) rather than compile them (about 40 s): every search kernel is compiled
    already (:func:`kernels_ready`) or cached on disk for the current sources.

    A cached kernel compiled for another CPU still compiles (numba's index key holds the CPU);
    this check cannot tell, and says warm.
    """
    return all(len(k.overloads) > 0 or _cached(k) for k in _SEARCH_KERNELS)


def search_reference(index: SnapshotIndex, query, top_k: int = 10, **search_kw) -> Matches:
    """:func:`.staged_search.search` on the numpy reference: the same staged search, frame
    refinement, joint-fit reranking and one result per clip neighbourhood, without the numba
    kernels (nothing to compile).

    Parameters
    ----------
    index : SnapshotIndex
    query : Pose2D or Query
    top_k : int
    **search_kw
        As for :func:`.staged_search.search` (``frames``, ``fps``, ``suppress_s``, ``plan``...).

    Returns
    -------
    Matches
        Scores in float64 (the kernels score in float32: the same hits, scores within about
        1e-6; the camera refinement may settle a hair apart, see
        tests/storage/test_reference_engine.py).
    """
    search_kw.pop("reference", None)
    return search(index, query, top_k, reference=True, **search_kw)
