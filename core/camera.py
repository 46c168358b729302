"""Orthographic cameras around a body-frame pose: projection, the six principal views, refinement.

Conventions. Poses are in the snapshot body frame (Y up, the pelvis facing +Z, the character's
left +X). A camera has no roll (the sketch is upright) and is given by two angles:

* azimuth ``az``: 0 looks at the character's front (the camera on +Z), 90 deg puts the camera on
  the character's left (+X) side, 180 deg behind, -90 deg on its right;
* elevation ``el``: 0 level, +90 deg looking straight down from above, -90 deg from below.

The camera sits in direction ``d = (sin az cos el, sin el, cos az cos el)``; its image axes are
``right = (cos az, 0, -sin az)`` and ``up = (-sin az sin el, cos el, -cos az sin el)``. Image
coordinates follow FORMATS.md: x to the right, y DOWN, so ``y = -p . up``. From the front the
character's left hand appears on the image's right.

Refinement (the paper, Sect. 5.2): start from the best of the six principal views (top and
bottom at low priority), then for a schedule of halving steps try the four neighbours
``az +- h``, ``el +- h`` and keep the best, until the step is insignificant.
"""

from __future__ import annotations

import numpy as np

# (name, azimuth deg, elevation deg) of the six principal views, in evaluation order.
PRINCIPAL_VIEWS: tuple[tuple[str, float, float], ...] = (
    ("front", 0.0, 0.0),
    ("back", 180.0, 0.0),
    ("left", 90.0, 0.0),
    ("right", -90.0, 0.0),
    ("top", 0.0, 90.0),
    ("bottom", 0.0, -90.0),
)
VIEW_AZ = np.radians([v[1] for v in PRINCIPAL_VIEWS])
VIEW_EL = np.radians([v[2] for v in PRINCIPAL_VIEWS])

# Added to the normalised error (0..1) of the top and bottom views when choosing the view to
# refine from: animators rarely draw from there and overlapping strokes make them ambiguous.
LOW_PRIORITY_PENALTY = 0.02
VIEW_PENALTY = np.array([0.0, 0.0, 0.0, 0.0, LOW_PRIORITY_PENALTY, LOW_PRIORITY_PENALTY])

# The principal views plus the eight cube corners (azimuth +-45 / +-135 deg, elevation
# +-35.26 deg): a denser start, so that refinement begins near the right basin more often.
_CORNER_EL = float(np.degrees(np.arctan(1 / np.sqrt(2))))
CUBE_VIEWS: tuple[tuple[str, float, float], ...] = PRINCIPAL_VIEWS + tuple(
    (f"corner{a:+d}{e:+.0f}", float(a), e) for a in (45, 135, -45, -135) for e in (_CORNER_EL, -_CORNER_EL))


# A dense start grid for the fine pass: elevations -60..60 every 30 deg x azimuths every 30 deg,
# plus the poles (62 views); refinement then starts at half the spacing.
DENSE_VIEWS: tuple[tuple[str, float, float], ...] = PRINCIPAL_VIEWS[4:] + tuple(
    (f"grid{a:+d}{e:+d}", float(a), float(e)) for e in (0, 30, -30, 60, -60) for a in range(-180, 180, 30))


def view_set(name: str):
    """Start views by name: ``"principal"`` (6), ``"cube"`` (14) or ``"dense"`` (62).

    Returns ``(az [V], el [V], penalty [V])``: radians, and the normalised-error penalty added
    when choosing the start (top and bottom views have low priority).
    """
    views = {"principal": PRINCIPAL_VIEWS, "cube": CUBE_VIEWS, "dense": DENSE_VIEWS}.get(name)
    if views is None:
        raise ValueError(f"unknown view set {name!r} (principal, cube or dense)")
    az = np.radians([v[1] for v in views])
    el = np.radians([v[2] for v in views])
    pen = np.array([LOW_PRIORITY_PENALTY if v[0] in ("top", "bottom") else 0.0 for v in views])
    return az, el, pen


# Halving steps of the refinement (radians): 45 deg down to about 1.4 deg (final error of the
# camera angles about half a step).
REFINE_STEPS = np.radians(45.0 / 2.0 ** np.arange(6))


def camera_axes(az, el):
    """Image axes of cameras.

    Parameters
    ----------
    az, el : float or array [...]
        Azimuth and elevation, radians.

    Returns
    -------
    right, up, view : arrays [..., 3]
        Unit image-right and image-up vectors, and the direction from the subject to the camera.
    """
    az, el = np.asarray(az, float), np.asarray(el, float)
    ca, sa, ce, se = np.cos(az), np.sin(az), np.cos(el), np.sin(el)
    zero = np.zeros_like(ca)
    right = np.stack([ca, zero, -sa], axis=-1)
    up = np.stack([-sa * se, ce, -ca * se], axis=-1)
    view = np.stack([sa * ce, se, ca * ce], axis=-1)
    return right, up, view


def project(points, az, el):
    """Orthographic projection to image coordinates (x right, y down), unit scale, no offset.

    Parameters
    ----------
    points : array [..., 3]
        Body-frame positions (or bone vectors).
    az, el : float
        Camera azimuth and elevation, radians.

    Returns
    -------
    array [..., 2]
    """
    right, up, _ = camera_axes(az, el)
    p = np.asarray(points, float)
    return np.stack([p @ right, -(p @ up)], axis=-1)


def wrap_angle(a):
    """Angles (radians) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def canonical_camera(az, el):
    """Azimuth wrapped to [-pi, pi) and elevation clamped to [-pi/2, pi/2], radians."""
    return wrap_angle(az), np.clip(el, -np.pi / 2, np.pi / 2)


def refine_reference(err_fn, n: int, steps=REFINE_STEPS, az0=None, el0=None, views=None, nstart: int = 1,
                     _start=None):
    """The camera search of the paper, numpy reference, vectorised over ``n`` candidates.

    Parameters
    ----------
    err_fn : callable (az [n], el [n]) -> (err [n], aux [n])
        Normalised error (0..1) of every candidate seen from the given cameras; ``aux`` is carried
        along with the best camera (e.g. the left/right swap code).
    n : int
        Number of candidates.
    steps : array of float
        Halving schedule (radians) of the refinement rounds.
    az0, el0 : arrays [n] or None
        Start cameras; None starts from the best start view (top/bottom penalised).
    views : (az [V], el [V], penalty [V]) or None
        Start views (default the six principal views).
    nstart : int
        Refine from the ``nstart`` best start views and keep the best result.

    Returns
    -------
    err, az, el, aux : arrays [n]
    """
    if az0 is None:
        vaz, vel, vpen = (VIEW_AZ, VIEW_EL, VIEW_PENALTY) if views is None else views
        errs, auxs = zip(*(err_fn(np.full(n, vaz[v]), np.full(n, vel[v])) for v in range(len(vaz))))
        errs = np.stack(errs)  # [V, n]
        auxs = np.stack(auxs)
        # stable ranking of the views per candidate: ties go to the earlier view
        rank = np.argsort(errs + np.asarray(vpen)[:, None], axis=0, kind="stable")
        best = None
        cols = np.arange(n)
        for k in range(min(int(nstart), len(vaz))):
            v = rank[k]
            res = refine_reference(err_fn, n, steps, np.asarray(vaz)[v], np.asarray(vel)[v],
                                   _start=(errs[v, cols], auxs[v, cols]))
            if best is None:
                best = res
            else:
                b = res[0] < best[0]
                best = tuple(np.where(b, x, y) for x, y in zip(res, best))
        return best
    az = np.array(az0, float)
    el = np.array(el0, float)
    err, aux = err_fn(az, el) if _start is None else _start
    for h in steps:
        cands = ((az + h, el), (az - h, el),
                 (az, np.minimum(el + h, np.pi / 2)), (az, np.maximum(el - h, -np.pi / 2)))
        for caz, cel in cands:
            e, x = err_fn(caz, cel)
            better = e < err
            err = np.where(better, e, err)
            az = np.where(better, caz, az)
            el = np.where(better, cel, el)
            aux = np.where(better, x, aux)
    return err, az, el, aux


# ----------------------------------------------------------------------------- world cameras
#
# One convention for every camera placed in the world (the report's render camera, the window's
# 3D views, a chosen result's view kept in a project): a body-frame view (azimuth, elevation as
# above) turned by the heading ``yaw`` of the body frame about +Y. In the world the camera then
# has azimuth ``az + yaw`` about +Y measured from +Z.


def world_azimuth_deg(azimuth_deg: float, yaw_deg: float) -> float:
    """World azimuth (degrees in [-180, 180), about +Y from +Z) of a body-frame view.

    Parameters
    ----------
    azimuth_deg : float
        Azimuth in the body frame of a pose (0: the character's front), degrees.
    yaw_deg : float
        Heading of that body frame about +Y in the world, degrees.
    """
    return (float(azimuth_deg) + float(yaw_deg) + 180.0) % 360.0 - 180.0


def world_view(azimuth_deg: float, elevation_deg: float, yaw_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World unit vectors ``(direction to the camera, view up)`` of a camera, each ``[3]``.

    ``direction = R_y(yaw) (sin az cos el, sin el, cos az cos el)`` and
    ``up = R_y(yaw) (-sin az sin el, cos el, -cos az sin el)`` (:func:`camera_axes`' ``view``
    and ``up``); with ``yaw_deg`` 0 the angles are world angles (azimuth about +Y from +Z).

    Parameters
    ----------
    azimuth_deg, elevation_deg : float
        The view, degrees (body frame when ``yaw_deg`` is the body's heading).
    yaw_deg : float
        Heading of the body frame about +Y, degrees.
    """
    _, up, view = camera_axes(np.radians(world_azimuth_deg(azimuth_deg, yaw_deg)), np.radians(float(elevation_deg)))
    return view, up
