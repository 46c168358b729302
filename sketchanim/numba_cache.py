"""Where numba's ``cache=True`` kernels are cached in the frozen (PyInstaller) application.

In a frozen app numba's own locators misbehave: the kernels' source files do not exist on disk,
so ``NUMBA_CACHE_DIR`` is ignored and the cache goes to ``~/.cache/numba/<cwd-dependent
folder>`` (the code objects carry relative file names, made absolute against the current
directory), and when that folder cannot be written importing a module with a cached kernel
raises ``RuntimeError: cannot cache function ...: no locator available``.

:class:`BundleCacheLocator` replaces them there (the runtime hook
``packaging/rthook_numba_cache.py`` names it in ``NUMBA_CACHE_LOCATOR_CLASSES``): the cache lives
in the first writable folder of :func:`cache_roots` (``NUMBA_CACHE_DIR``, which the hook sets to
``platformdirs.user_cache_dir("sketchanim")/numba`` unless the user set it, then a per-user
folder in the temporary directory), one sub-folder per module, independent of the current
directory. Entries are stamped with the executable's hash (the one-folder executable carries the
application's bytecode), so a rebuilt application never loads kernels compiled for another one.
Nothing is ever written inside the (possibly read-only) bundle.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile

from numba.core.caching import _CacheLocator


def cache_roots() -> list[str]:
    """Candidate cache folders, in order of preference (absolute paths)."""
    from numba.core import config

    roots = []
    if config.CACHE_DIR:
        roots.append(os.path.abspath(config.CACHE_DIR))
    uid = os.getuid() if hasattr(os, "getuid") else os.environ.get("USERNAME", "user")
    roots.append(os.path.join(tempfile.gettempdir(), f"sketchanim-numba-{uid}"))
    return roots


@functools.lru_cache(maxsize=None)
def _file_hash(path: str, mtime_ns: int, size: int) -> str:
    # mtime and size are part of the key so that a replaced file is hashed again.
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def executable_stamp() -> str:
    """SHA-256 (hex) of ``sys.executable``: what a cached kernel was compiled for."""
    st = os.stat(sys.executable)
    return _file_hash(sys.executable, st.st_mtime_ns, st.st_size)


class BundleCacheLocator(_CacheLocator):
    """numba cache locator for a frozen application (see the module docstring)."""

    def __init__(self, py_func, py_file, root: str):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        module = getattr(py_func, "__module__", None) or os.path.splitext(os.path.basename(py_file))[0]
        self._cache_path = os.path.join(root, module)

    def get_cache_path(self) -> str:
        return self._cache_path

    def get_source_stamp(self) -> str:
        return executable_stamp()

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        for root in cache_roots():
            self = cls(py_func, py_file, root)
            try:
                self.ensure_cache_path()
            except OSError:
                continue  # not writable: try the next folder
            return self
        return None
