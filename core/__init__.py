"""Pure numerics: numpy and numba only (no Qt, no SQLite, no file formats)."""

import os as _os

# numba's TBB threading layer leaks native memory on every parallel kernel launch (numba 0.68 +
# the installed TBB: ~7 KB per prange call, ~70-110 KB per query, RSS grew without bound over a
# long `sketchanim query --poses` run; bench/load.py). OpenMP first, then TBB, then workqueue;
# an explicit NUMBA_THREADING_LAYER or NUMBA_THREADING_LAYER_PRIORITY wins.
if not ({"NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY"} & set(_os.environ)):
    try:
        import numba as _numba

        _numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
    except ImportError:  # pragma: no cover
        pass
