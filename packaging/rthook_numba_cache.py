# PyInstaller runtime hook (runs before the application's code): numba's kernel cache.
# A frozen app's kernels have no source file on disk, so numba's own locators would ignore
# NUMBA_CACHE_DIR and cache in a folder that depends on the current directory.
# sketchanim.numba_cache.BundleCacheLocator caches in NUMBA_CACHE_DIR when set, else in the
# per-user platformdirs cache folder, only once the folder passes its ownership checks (never a
# shared temporary folder, never inside the bundle); otherwise kernels compile in memory.
# The variable is read when numba is first imported.
import os

if not os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES"):
    os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = "sketchanim.numba_cache.BundleCacheLocator"
