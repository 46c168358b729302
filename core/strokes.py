"""Pen stroke clean-up: duplicates, end hooks, arc-length resampling, smoothing and corners.

A raw stroke is an array ``[n, 4]`` of ``(x, y, t, pressure)`` in image pixels (y down), ``t`` in
seconds since the stroke began, ``pressure`` in 0..1. Everything here works on the ``(x, y)``
columns; time and pressure only travel along (interpolated) so that callers keep them.

The functions are small and composable; :func:`clean_stroke` chains them in the order a tablet
stroke needs: drop repeated samples, cut pen hooks at either end, resample evenly by arc length
(tablets sample by time, so slow parts of a stroke are dense), then smooth the jitter.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d


class StrokeError(ValueError):
    """A stroke that cannot be cleaned (too few distinct points, non-finite values...)."""


@dataclass(frozen=True, eq=False)
class CleanStroke:
    """A cleaned, evenly resampled stroke.

    Attributes
    ----------
    points : float array [m, 2]
        Resampled, smoothed positions in pixels (y down), evenly spaced by arc length.
    t, pressure : float arrays [m]
        Time (s) and pressure interpolated at the resampled points.
    length : float
        Arc length of ``points`` in pixels.
    hooks : (int, int)
        Number of raw points cut as a pen hook at the start and at the end.
    n_raw : int
        Number of raw input points.
    """

    points: np.ndarray
    t: np.ndarray
    pressure: np.ndarray
    length: float
    hooks: tuple[int, int]
    n_raw: int


def as_stroke_array(points, name: str = "stroke") -> np.ndarray:
    """Return ``points`` as a float array ``[n, 4]`` (x, y, t, pressure).

    ``[n, 2]`` input gets ``t = 0..n-1`` (unit steps) and ``pressure = 1``; ``[n, 3]`` gets
    ``pressure = 1``. Raises :class:`StrokeError` naming ``name`` and the point for other
    shapes, for non-finite coordinates, times or pressures and for times that decrease (see
    :func:`point_problem`); a finite pressure outside 0..1 is clipped.
    """
    try:
        a = np.array(points, dtype=np.float64)  # a copy: repairs below must not touch the input
    except (TypeError, ValueError) as e:
        raise StrokeError(f"{name}: points are not numbers ({e})") from None
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] not in (2, 3, 4):
        raise StrokeError(f"{name}: expected points of shape (n, 4) (x, y, t, pressure), got {a.shape}")
    if a.shape[1] < 4:
        extra = [np.arange(a.shape[0], dtype=np.float64)[:, None], np.ones((a.shape[0], 1))]
        a = np.hstack([a] + extra[a.shape[1] - 2 :])
    # Times are not required to increase here: strokes built in code (generators, reversed
    # strokes) carry synthetic times; the sketch file reader refuses decreasing ones.
    problem = point_problem(a, monotonic=False)
    if problem is not None:
        raise StrokeError(f"{name}: point {problem[0]} {problem[1]}")
    # A finite pressure outside 0..1 (a device's own scale) is clipped, not refused.
    a[:, 3] = np.clip(a[:, 3], 0.0, 1.0)
    return a


#: Largest |x| or |y| (pixels) a stroke point may have.
MAX_COORD_PX = 1e9


def point_problem(points: np.ndarray, monotonic: bool = True) -> tuple[int, str] | None:
    """The first point of a stroke that no reader may accept, and what is wrong with it.

    Shared by :func:`as_stroke_array` (reconstruction) and the sketch file reader
    (``sketchanim.storage.sketchfile``), so that both refuse the same points.

    Parameters
    ----------
    points : float array [n, 4]
        ``(x, y, t, pressure)``: pixels, seconds since the stroke began, 0..1.
    monotonic : bool
        Also refuse a time earlier than the point before it.

    Returns
    -------
    (int, str) or None
        ``(index, reason)`` of the first bad point, e.g. ``(7, "has a non-finite time nan")``;
        None when every coordinate, time and pressure is finite (coordinates within
        +-:data:`MAX_COORD_PX`) and (with ``monotonic``) the
        times never decrease (equal times are allowed: tablets report several events in one
        millisecond).
    """
    a = np.asarray(points, dtype=np.float64)
    finite = np.isfinite(a)
    # a coordinate beyond MAX_COORD_PX is finite but not a drawing: lengths and OpenCV's
    # polygon fit overflow on it (1e308 px crashed cv2.approxPolyDP)
    with np.errstate(invalid="ignore"):
        finite[:, :2] &= np.abs(a[:, :2]) <= MAX_COORD_PX
    bad_value = np.flatnonzero(~finite.all(axis=1))
    bad_time = np.flatnonzero(np.diff(a[:, 2]) < 0) + 1 if monotonic else bad_value[:0]
    if len(bad_value) == 0 and len(bad_time) == 0:
        return None
    if len(bad_value) == 0 or (len(bad_time) and bad_time[0] < bad_value[0]):
        i = int(bad_time[0])
        return i, (f"has time {a[i, 2]:g} s, before point {i - 1}'s {a[i - 1, 2]:g} s "
                   f"(times in a stroke must not decrease)")
    i = int(bad_value[0])
    if not np.isfinite(a[i, :2]).all():
        return i, f"has a non-finite coordinate {a[i, :2].tolist()}"
    if not finite[i, :2].all():
        return i, f"has a coordinate beyond {MAX_COORD_PX:g} px {a[i, :2].tolist()}"
    if not finite[i, 2]:
        return i, f"has a non-finite time {float(a[i, 2])!r}"
    return i, f"has a non-finite pressure {float(a[i, 3])!r}"


def drop_duplicates(points: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Drop points closer than ``tol`` pixels to the previously kept one.

    Parameters
    ----------
    points : float array [n, k]
        Columns 0, 1 are x, y; other columns travel along.

    Returns
    -------
    float array [m, k], m <= n; the first point is always kept.
    """
    if len(points) < 2:
        return points.copy()
    keep = [0]
    last = points[0, :2]
    for i in range(1, len(points)):
        if np.hypot(*(points[i, :2] - last)) > tol:
            keep.append(i)
            last = points[i, :2]
    return points[keep]


def arc_length(xy: np.ndarray) -> np.ndarray:
    """Cumulative arc length ``[n]`` (pixels) along a polyline ``[n, 2]``, starting at 0."""
    seg = np.hypot(*np.diff(xy[:, :2], axis=0).T) if len(xy) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """Resample a polyline to ``n`` points evenly spaced by arc length.

    Parameters
    ----------
    points : float array [m, k]
        Columns 0, 1 are x, y; all columns are interpolated linearly in arc length.
    n : int
        Number of output points (>= 2).

    Returns
    -------
    float array [n, k]. A polyline of zero length returns ``n`` copies of its first point.
    """
    s = arc_length(points)
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, points[:, c]) for c in range(points.shape[1])], axis=1)


def smooth(xy: np.ndarray, sigma: float, closed: bool = False) -> np.ndarray:
    """Gaussian smoothing of an evenly sampled polyline ``[n, 2]`` (sigma in samples).

    The two end points are kept where they were: they carry the hand and foot positions, and
    a plain filter would pull them inwards.
    """
    if sigma <= 0 or len(xy) < 3:
        return xy.copy()
    out = gaussian_filter1d(xy, sigma, axis=0, mode="wrap" if closed else "nearest")
    if not closed:
        out[0], out[-1] = xy[0], xy[-1]
    return out


def turning_angles(xy: np.ndarray, k: int) -> np.ndarray:
    """Unsigned turning angle (radians) at every point of an evenly sampled polyline.

    The angle at ``i`` is between ``xy[i] - xy[i-k]`` and ``xy[i+k] - xy[i]`` (indices clamped
    at the ends, so the first and last ``k`` points see shorter arms). 0 means straight on,
    pi a full reversal.
    """
    n = len(xy)
    idx = np.arange(n)
    a = xy - xy[np.clip(idx - k, 0, n - 1)]
    b = xy[np.clip(idx + k, 0, n - 1)] - xy
    na, nb = np.hypot(*a.T), np.hypot(*b.T)
    ok = (na > 0) & (nb > 0)
    cos = np.ones(n)
    cos[ok] = (a[ok] * b[ok]).sum(1) / (na[ok] * nb[ok])
    return np.arccos(np.clip(cos, -1.0, 1.0))


def remove_hooks(points: np.ndarray, max_fraction: float = 0.05, min_angle_deg: float = 70.0,
                 max_px: float | None = None) -> tuple[np.ndarray, tuple[int, int]]:
    """Cut pen hooks: a short, sharp turn in the first or last few percent of a stroke.

    A pen that lands or lifts while still moving leaves a little tail bent sharply away from
    the stroke. The tail is cut where the stroke turns by more than ``min_angle_deg`` within
    ``max_fraction`` of the arc length from either end (and within ``max_px`` pixels, if
    given).

    Parameters
    ----------
    points : float array [n, k]
        Raw stroke (columns 0, 1 = x, y), duplicates already dropped.

    Returns
    -------
    points : float array [m, k]
        The stroke without its hooks.
    cut : (int, int)
        Number of points removed at the start and at the end.
    """
    n = len(points)
    if n < 5:
        return points, (0, 0)
    s = arc_length(points)
    total = s[-1]
    if total <= 0:
        return points, (0, 0)
    limit = max_fraction * total if max_px is None else min(max_fraction * total, max_px)
    # Judge the turn on an even resampling, so dense pen-down samples do not fool the angle.
    m = 200
    even = resample(points[:, :2], m)
    step = total / (m - 1)
    k = max(2, int(round(0.025 * m)))
    ang = turning_angles(even, k)
    thr = np.deg2rad(min_angle_deg)
    n_tail = int(np.floor(limit / step))
    cut_start_s, cut_end_s = 0.0, total
    if n_tail >= 1:
        head = ang[1 : n_tail + 1]
        if head.size and head.max() >= thr:
            cut_start_s = (1 + int(np.argmax(head))) * step
        tail = ang[m - 1 - n_tail : m - 1]
        if tail.size and tail.max() >= thr:
            cut_end_s = (m - 1 - n_tail + int(np.argmax(tail))) * step
    if cut_end_s - cut_start_s < 0.5 * total:  # never cut most of a stroke
        return points, (0, 0)
    i0 = int(np.searchsorted(s, cut_start_s - 1e-9))
    i1 = int(np.searchsorted(s, cut_end_s + 1e-9, side="right"))
    out = points[i0:i1].copy()
    # Put the cut exactly on the corner (interpolated), not on the next raw sample.
    if i0 > 0:
        out = np.vstack([_interp_at(points, s, cut_start_s), out])
    if i1 < n:
        out = np.vstack([out, _interp_at(points, s, cut_end_s)])
    out = drop_duplicates(out)
    return out, (i0, n - i1)


def _interp_at(points: np.ndarray, s: np.ndarray, u: float) -> np.ndarray:
    return np.array([[np.interp(u, s, points[:, c]) for c in range(points.shape[1])]])


def is_closed(xy: np.ndarray, ratio: float = 0.25) -> bool:
    """True when the gap between the ends is below ``ratio`` of the stroke's extent."""
    extent = np.ptp(xy[:, :2], axis=0).max()
    return extent > 0 and np.hypot(*(xy[-1, :2] - xy[0, :2])) < ratio * extent


def clean_stroke(points, n: int = 128, smooth_sigma: float = 1.5, hooks: bool = True,
                 name: str = "stroke", min_points: int = 3) -> CleanStroke:
    """Clean a raw pen stroke: duplicates, hooks, arc-length resampling, smoothing.

    Parameters
    ----------
    points : array-like [k, 4] (or [k, 2] / [k, 3])
        Raw ``(x, y, t, pressure)`` samples in pixels.
    n : int
        Number of evenly spaced output points.
    smooth_sigma : float
        Gaussian smoothing in output samples (removes pen jitter; corners survive it).
    hooks : bool
        Cut pen hooks at the ends (off for closed loops, where the ends meet anyway).
    name : str
        Used in error messages (e.g. ``"stroke 2 (arm)"``).
    min_points : int
        Fewer distinct raw points than this is a tap, not a drawn stroke.

    Raises
    ------
    StrokeError
        Non-finite coordinates, fewer than ``min_points`` distinct points.
    """
    raw = as_stroke_array(points, name)
    pts = drop_duplicates(raw)
    if len(pts) < 2:
        raise StrokeError(f"{name}: a single point (a dot), not a stroke")
    if len(pts) < min_points:
        raise StrokeError(f"{name}: only {len(pts)} distinct points, too few for a drawn stroke "
                          f"(need {min_points})")
    cut = (0, 0)
    if hooks and not is_closed(pts):
        pts, cut = remove_hooks(pts)
    even = resample(pts, n)
    xy = smooth(even[:, :2], smooth_sigma)
    # Smoothing shortens the path a little; re-space evenly so arc-length fractions stay true.
    rs = resample(np.hstack([xy, even[:, 2:]]), n)
    return CleanStroke(points=rs[:, :2], t=rs[:, 2], pressure=rs[:, 3],
                       length=float(arc_length(rs[:, :2])[-1]), hooks=cut, n_raw=len(raw))


@dataclass(frozen=True, eq=False)
class Corners:
    """Sharp corners of a polyline.

    Attributes
    ----------
    index : int array [c]
        Indices into the polyline, increasing.
    angle : float array [c]
        Turning angle at each corner (radians, 0 = straight).
    fraction : float array [c]
        Arc-length position of each corner as a fraction of the whole stroke (0..1).
    """

    index: np.ndarray
    angle: np.ndarray
    fraction: np.ndarray


def find_corners(xy: np.ndarray, min_angle_deg: float = 25.0, epsilon: float = 0.02,
                 arm: float = 0.06, end_margin: float = 0.07) -> Corners:
    """Sharp corners of an evenly sampled polyline.

    Candidates are the inner vertices of a Douglas-Peucker simplification
    (``cv2.approxPolyDP``, tolerance ``epsilon`` times the arc length). Each is moved to the
    point of largest turning angle nearby and its angle is measured between chords reaching
    ``arm`` of the arc length back and forth, so pen wobble (which splits one corner into two
    close vertices with inflated angles) does not count; of two candidates closer than
    ``arm`` the sharper one is kept. Corners within ``end_margin`` of either end are
    overshoot or hook remnants and are ignored.

    Parameters
    ----------
    xy : float array [n, 2]
        Evenly sampled polyline (pixels).
    min_angle_deg : float
        Minimum turning angle of a corner (0 = straight on).

    Returns
    -------
    Corners
    """
    s = arc_length(xy)
    total = s[-1]
    n = len(xy)
    empty = Corners(np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    if total <= 0 or n < 5:
        return empty
    k = max(2, int(round(arm * (n - 1))))
    ang = turning_angles(xy, k)
    curve = np.ascontiguousarray(xy, dtype=np.float32).reshape(-1, 1, 2)
    # approxPolyDP returns vertices, not indices: match them back to the input points.
    approx = cv2.approxPolyDP(curve, float(epsilon * total), False).reshape(-1, 2)
    d = ((xy[None, :, :] - approx[:, None, :].astype(np.float64)) ** 2).sum(-1)
    cand = set()
    half = max(1, k // 2)
    for v in np.unique(np.argmin(d, axis=1)):
        lo, hi = max(0, v - half), min(n, v + half + 1)
        cand.add(int(lo + np.argmax(ang[lo:hi])))
    lo_i, hi_i = end_margin * total, (1 - end_margin) * total
    cand = [c for c in cand if lo_i <= s[c] <= hi_i and ang[c] >= np.deg2rad(min_angle_deg)]
    keep: list[int] = []
    for c in sorted(cand, key=lambda c: -ang[c]):
        if all(abs(c - q) > k for q in keep):
            keep.append(c)
    if not keep:
        return empty
    idx = np.array(sorted(keep), dtype=np.int64)
    return Corners(idx, ang[idx], s[idx] / total)


def point_at_fraction(xy: np.ndarray, f: float) -> np.ndarray:
    """The point ``[2]`` at arc-length fraction ``f`` (0..1) of a polyline ``[n, 2]``."""
    s = arc_length(xy)
    u = np.clip(f, 0.0, 1.0) * s[-1]
    return np.array([np.interp(u, s, xy[:, 0]), np.interp(u, s, xy[:, 1])])


def point_at_length(xy: np.ndarray, u: float) -> np.ndarray:
    """The point ``[2]`` at arc length ``u`` pixels from the start (clamped to the stroke)."""
    s = arc_length(xy)
    u = float(np.clip(u, 0.0, s[-1]))
    return np.array([np.interp(u, s, xy[:, 0]), np.interp(u, s, xy[:, 1])])
