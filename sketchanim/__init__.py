"""sketchanim: sketch a stick figure, retrieve motion capture that contains the pose."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("sketchanim")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"

# numba's kernel cache only in folders the user owns (sketchanim.numba_cache); installed before
# any kernel is decorated, without importing numba here.
from . import numba_cache as _numba_cache

_numba_cache.install()
