"""Robust losses of non-negative residual distances: a loosely drawn joint counts less.

Every loss ``rho(d)`` is about ``d`` for distances well below its scale ``c`` (so a weight tuned
for the mean distance stays meaningful) and grows more slowly beyond it:

``mean``     ``d`` (no cap: the plain mean distance);
``cauchy``   ``c * log(1 + d / c)``: logarithmic growth, every joint still counts a little;
``trunc``    ``min(d, c)``: a joint drawn more than ``c`` off counts as ``c``, whatever its error.

:func:`irls_weight` gives the weights of a reweighted least-squares fit that lets the distant
joints pull less: ``rho'(d)`` (1 for the plain least squares of ``mean``).

Pure numpy.
"""

from __future__ import annotations

import numpy as np

LOSSES = ("mean", "cauchy", "trunc")


def _check(kind: str, scale: float) -> None:
    if kind not in LOSSES:
        raise ValueError(f"robust loss must be one of {', '.join(LOSSES)}, got {kind!r}")
    if kind != "mean" and not scale > 0:
        raise ValueError(f"robust loss scale must be > 0, got {scale}")


def rho(d: np.ndarray, kind: str = "mean", scale: float = 1.0) -> np.ndarray:
    """The loss of every distance ``d`` (float array, any shape, >= 0); same shape.

    Raises
    ------
    ValueError
        An unknown ``kind`` or a scale <= 0.
    """
    _check(kind, scale)
    d = np.asarray(d, np.float64)
    if kind == "mean":
        return d
    if kind == "cauchy":
        return scale * np.log1p(d / scale)
    return np.minimum(d, scale)


def irls_weight(d: np.ndarray, kind: str = "mean", scale: float = 1.0) -> np.ndarray:
    """Least-squares weights ``rho'(d)`` in (0, 1] of distances ``d`` (same shape): 1 for every
    distance with ``mean``; ``1 / (1 + d / c)`` with ``cauchy``; 1 within ``c`` and 1e-3 beyond
    with ``trunc`` (a joint beyond the cap barely pulls the fit)."""
    _check(kind, scale)
    d = np.asarray(d, np.float64)
    if kind == "mean":
        return np.ones_like(d)
    if kind == "cauchy":
        return 1.0 / (1.0 + d / scale)
    return np.where(d <= scale, 1.0, 1e-3)


__all__ = ["LOSSES", "irls_weight", "rho"]
