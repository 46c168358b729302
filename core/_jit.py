"""Compiled kernels made on first use.

numba is a declared dependency, but importing it costs about half a second and every module
keeps a numpy reference path: a :class:`Kernel` imports numba and compiles (with the on-disk
cache, or without it where no cache location is writable, e.g. a frozen build) only when a
caller first asks for it, and answers None when numba is missing or its JIT is disabled
(``NUMBA_DISABLE_JIT=1``), so the caller runs its reference code.
"""

from __future__ import annotations

_UNAVAILABLE = object()


class Kernel:
    """A plain-Python function ``py`` and, once :meth:`get` is called, its numba compilation."""

    def __init__(self, py):
        self.py = py
        self._compiled = None

    def get(self):
        """The compiled function, or None where the caller must use its numpy path."""
        c = self._compiled
        if c is None:
            c = self._compiled = _compile(self.py)
        if c is _UNAVAILABLE:
            return None
        from numba.core import config

        return None if config.DISABLE_JIT else c


def _compile(fn):
    try:
        import numba
    except ImportError:  # pragma: no cover
        return _UNAVAILABLE
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError:  # no writable cache location: compile in each process
        return numba.njit(nogil=True)(fn)
