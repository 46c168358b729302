"""Pure numerics: numpy and numba only (no Qt, no SQLite, no file formats)."""

import os as _os
import sys as _sys

# numba's TBB threading layer leaks native memory on every parallel kernel launch (numba 0.68 +
# the installed TBB: ~7 KB per prange call, ~70-110 KB per query, RSS grew without bound over a
# long `sketchanim query --poses` run; bench/load.py). OpenMP first, then TBB, then workqueue;
# an explicit NUMBA_THREADING_LAYER or NUMBA_THREADING_LAYER_PRIORITY wins. Set through the
# environment so that numba is not imported here (kernels compile on first use, core/_jit.py);
# if numba is already imported, its config is set directly.
if not ({"NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY"} & set(_os.environ)):
    _os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp tbb workqueue"
    if "numba" in _sys.modules:
        _sys.modules["numba"].config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
