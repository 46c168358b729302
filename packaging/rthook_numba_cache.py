# PyInstaller runtime hook (runs before the application's code): numba's kernel cache.
# A frozen app's kernels have no source file on disk, so numba's own locators ignore
# NUMBA_CACHE_DIR and fail when ~/.cache is not writable; sketchanim.numba_cache's locator puts
# the cache in NUMBA_CACHE_DIR, by default the per-user platformdirs cache folder, never inside
# the (possibly read-only) bundle. Both variables are read when numba is first imported.
import os

if not os.environ.get("NUMBA_CACHE_DIR"):
    import platformdirs

    os.environ["NUMBA_CACHE_DIR"] = os.path.join(platformdirs.user_cache_dir("sketchanim"), "numba")
if not os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES"):
    os.environ["NUMBA_CACHE_LOCATOR_CLASSES"] = "sketchanim.numba_cache.BundleCacheLocator"
