"""Several people in one scene: composed characters on one clock, and measurements between them.

A :class:`ComposedCast` holds one :class:`CastMember` per character: its name, its colour and its
:class:`~sketchanim.core.composed.Composed` animation, whose frame 0 plays at scene time
``start_s`` (seconds; the character's timeline start). Every character shares one world (metres,
Y up) and one clock.

The **scene clock** runs at the highest composition rate of the cast's characters
(:attr:`ComposedCast.fps`), so a measurement never samples coarser than either character it
measures and the order the characters are listed in does not change it; scene frame 0 is the
earliest character start (:attr:`ComposedCast.start_s`), so scene frame ``k`` is at
``start_s + k / fps``. A character is *in the scene* from its first composed frame
to its last; :meth:`ComposedCast.positions_at` samples its joints at any scene time, linearly
between composed frames, and gives NaN where it is not in the scene.

A :class:`MeasurementSpec` names a joint of one character and a joint of another (or
``"any"``: the nearest of all joints); :func:`measure` gives their distance and closing speed at
every scene frame where both are in the scene, and the **contacts**: maximal runs of scene frames
whose distance is under ``threshold_m`` (strictly).

:func:`relative_pose` turns a placement stated relative to another character ("1.2 m in front
of A, facing A") into the absolute root position and heading it means at one scene time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import quat
from .composed import Composed
from .skeleton import CANONICAL_INDEX, CANONICAL_NAMES

__all__ = [
    "ANY_JOINT",
    "FACINGS",
    "DEFAULT_CONTACT_M",
    "CastError",
    "CastMember",
    "ComposedCast",
    "MeasurementSpec",
    "Contact",
    "Interaction",
    "measure",
    "contact_runs",
    "relative_pose",
    "root_pose",
]

ANY_JOINT = "any"
# Joint-to-joint distances under 10 cm: two joint centres that close put the body surfaces
# around them (a hand about 3 cm thick, a head about 9 cm in radius) in touch.
DEFAULT_CONTACT_M = 0.10
FACINGS = ("toward", "away", "same", "opposite")


class CastError(ValueError):
    """A cast or a measurement that cannot be (unknown character or joint, bad threshold)."""


@dataclass(frozen=True)
class CastMember:
    """One composed character.

    Attributes
    ----------
    name : str
        Unique in its cast.
    colour : str
        ``"#rrggbb"``.
    composed : Composed
        Its animation (world metres, Y up).
    start_s : float
        Scene time (seconds) of its composed frame 0.
    """

    name: str
    colour: str
    composed: Composed
    start_s: float = 0.0

    @property
    def fps(self) -> float:
        return self.composed.fps

    @property
    def end_s(self) -> float:
        """Scene time of its last composed frame."""
        return self.start_s + (self.composed.n_frames - 1) / self.composed.fps


@dataclass(frozen=True)
class ComposedCast:
    """Every character of a scene, composed, on one clock (see the module docstring).

    Attributes
    ----------
    members : tuple of CastMember
        In the order the project or sequence lists them; at least one, names unique.
    """

    members: tuple[CastMember, ...]

    def __post_init__(self):
        if not self.members:
            raise CastError("a cast needs at least one character")
        names = [m.name for m in self.members]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise CastError(f"two characters are named {dup[0]!r}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.members)

    def member(self, name: str) -> CastMember:
        for m in self.members:
            if m.name == name:
                return m
        raise CastError(f"no character named {name!r} (the scene has {', '.join(map(repr, self.names))})")

    @property
    def fps(self) -> float:
        """The scene clock's rate: the highest composition rate of the members (frames per second)."""
        return max(m.fps for m in self.members)

    @property
    def start_s(self) -> float:
        """Scene time of scene frame 0: the earliest character start."""
        return min(m.start_s for m in self.members)

    @property
    def end_s(self) -> float:
        return max(m.end_s for m in self.members)

    @property
    def n_frames(self) -> int:
        """Scene frames from the earliest start to the latest end (inclusive)."""
        return int(math.floor((self.end_s - self.start_s) * self.fps + 1e-6)) + 1

    def times(self) -> np.ndarray:
        """Scene time ``[n_frames]`` (seconds) of every scene frame."""
        return self.start_s + np.arange(self.n_frames) / self.fps

    def frame_of(self, name: str, t) -> np.ndarray:
        """Fractional composed frame of character ``name`` at scene times ``t`` (not clipped)."""
        m = self.member(name)
        return (np.asarray(t, dtype=np.float64) - m.start_s) * m.fps

    def positions_at(self, name: str, t) -> np.ndarray:
        """Joint positions ``[T, 18, 3]`` (metres) of ``name`` at scene times ``t [T]``.

        Linear between the two composed frames around each time; NaN where the character is
        not in the scene (before its first composed frame or after its last, with a tolerance
        of 1e-6 frames for times on its own grid).
        """
        m = self.member(name)
        pos = m.composed.positions
        f = self.frame_of(name, np.atleast_1d(t))
        n = pos.shape[0]
        inside = (f >= -1e-6) & (f <= n - 1 + 1e-6)
        fc = np.clip(f, 0.0, n - 1)
        lo = np.floor(fc).astype(np.int64)
        hi = np.minimum(lo + 1, n - 1)
        w = (fc - lo)[:, None, None]
        out = pos[lo] * (1.0 - w) + pos[hi] * w
        out[~inside] = np.nan
        return out


def root_pose(cast: ComposedCast, name: str, t: float) -> tuple[float, float, float]:
    """Root ``(x, z)`` (metres) and heading (degrees, 0 faces +Z, 90 faces +X) of ``name`` at scene time ``t``.

    The nearest composed frame's root. Raises :class:`CastError` when the character is not in
    the scene at ``t``.
    """
    m = cast.member(name)
    f = float(cast.frame_of(name, [t])[0])
    n = m.composed.n_frames
    if not -0.5 <= f <= n - 0.5:
        raise CastError(f"{name} is not in the scene at {t:.3f} s (it is from {m.start_s:.3f} s to {m.end_s:.3f} s)")
    k = min(max(int(round(f)), 0), n - 1)
    root = m.composed.positions[k, 0]
    heading = math.degrees(float(quat.yaw(m.composed.motion.rotations[k, 0])))
    return float(root[0]), float(root[2]), heading


def relative_pose(anchor: tuple[float, float, float], distance_m: float, bearing_deg: float = 0.0,
                  facing: str = "toward") -> tuple[tuple[float, float], float]:
    """Where a placement relative to another character puts the root, and its heading.

    Parameters
    ----------
    anchor : (x, z, heading_deg)
        The other character's root and heading at the placed block's first frame
        (:func:`root_pose`).
    distance_m : float
        How far from the anchor's root, metres (>= 0).
    bearing_deg : float
        Direction of that offset, degrees counter-clockwise seen from above, measured from the
        anchor's facing: 0 is in front of it, 90 to its left, 180 behind, -90 to its right.
    facing : {"toward", "away", "same", "opposite"}
        ``toward``: facing the anchor's root; ``away``: the reverse; ``same``: the anchor's
        heading; ``opposite``: the anchor's heading turned by 180 degrees.

    Returns
    -------
    position : (float, float)
        Root ``(x, z)``, metres.
    facing_deg : float
        Heading about +Y in (-180, 180].
    """
    x, z, heading = (float(v) for v in anchor)
    if not (math.isfinite(distance_m) and distance_m >= 0):
        raise CastError(f"a relative placement's distance must be a finite number >= 0, got {distance_m!r}")
    if facing not in FACINGS:
        raise CastError(f"facing must be one of {', '.join(FACINGS)}, got {facing!r}")
    # heading h faces (sin h, cos h) in (x, z); turning counter-clockwise seen from above
    # (from +Y) adds to h, as quat.yaw measures it.
    h = math.radians(heading + float(bearing_deg))
    px, pz = x + distance_m * math.sin(h), z + distance_m * math.cos(h)
    if facing in ("toward", "away"):
        if distance_m < 1e-9:
            raise CastError("a placement facing toward or away from its anchor needs a distance above 0")
        out = math.degrees(math.atan2(x - px, z - pz)) + (180.0 if facing == "away" else 0.0)
    else:
        out = heading + (180.0 if facing == "opposite" else 0.0)
    out = (out + 180.0) % 360.0 - 180.0
    if out <= -180.0:
        out += 360.0
    return (px, pz), out


@dataclass(frozen=True)
class MeasurementSpec:
    """A distance to follow between a joint of one character and a joint of another.

    Attributes
    ----------
    a, b : str
        Character names (may be the same character for a distance within one body).
    joint_a, joint_b : str
        Canonical joint names (:data:`~sketchanim.core.skeleton.CANONICAL_NAMES`) or
        :data:`ANY_JOINT`: the nearest of all that character's joints at each frame.
    threshold_m : float
        A contact is a run of scene frames with the distance under this (metres, > 0).
    label : str
        Shown in the window and the report; empty: ``"A r_hand - B head"``.
    """

    a: str
    joint_a: str
    b: str
    joint_b: str
    threshold_m: float = DEFAULT_CONTACT_M
    label: str = ""

    def __post_init__(self):
        for j in (self.joint_a, self.joint_b):
            if not isinstance(j, str) or (j != ANY_JOINT and j not in CANONICAL_INDEX):
                raise CastError(f"unknown joint {j!r} (use one of {', '.join(CANONICAL_NAMES)} or {ANY_JOINT!r})")
        t = self.threshold_m
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0:
            raise CastError(f"a contact threshold must be a number of metres above 0, got {t!r}")
        if self.a == self.b and self.joint_a == self.joint_b:
            raise CastError(f"a measurement from {self.a} {self.joint_a} to itself")

    @property
    def title(self) -> str:
        return self.label or f"{self.a} {self.joint_a} - {self.b} {self.joint_b}"

    def to_dict(self) -> dict:
        d = {"a": self.a, "joint_a": self.joint_a, "b": self.b, "joint_b": self.joint_b,
             "threshold_m": float(self.threshold_m)}
        if self.label:
            d["label"] = self.label
        return d


@dataclass(frozen=True)
class Contact:
    """One contact interval on the scene clock.

    Attributes
    ----------
    first_frame, last_frame : int
        Inclusive scene frames.
    start_s, end_s : float
        Their scene times, seconds.
    min_distance_m : float
    min_frame : int
        Scene frame of the closest approach in the interval.
    joints : (str, str)
        The joints nearest at ``min_frame`` (the measured joints unless ``"any"``).
    """

    first_frame: int
    last_frame: int
    start_s: float
    end_s: float
    min_distance_m: float
    min_frame: int
    joints: tuple[str, str]

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def to_dict(self) -> dict:
        return {"frames": [self.first_frame, self.last_frame], "start_s": round(self.start_s, 6),
                "end_s": round(self.end_s, 6), "min_distance_m": round(self.min_distance_m, 6),
                "min_frame": self.min_frame, "joints": list(self.joints)}


@dataclass(frozen=True)
class Interaction:
    """A measurement over the scene clock.

    Attributes
    ----------
    spec : MeasurementSpec
    times : float array [T]
        Scene times (seconds) of scene frames ``0 .. T-1``.
    distance : float array [T]
        Metres; NaN where either character is not in the scene.
    closing_speed : float array [T]
        ``-d distance / dt`` (m/s, positive while they approach); NaN where the distance is
        NaN or has no valid neighbour.
    nearest : int array [T, 2]
        Canonical indices of the two joints measured at each frame (the nearest pair for
        ``"any"``); -1 where the distance is NaN.
    contacts : tuple of Contact
    """

    spec: MeasurementSpec
    times: np.ndarray
    distance: np.ndarray
    closing_speed: np.ndarray
    nearest: np.ndarray
    contacts: tuple[Contact, ...]

    @property
    def min_distance_m(self) -> float:
        return float(np.nanmin(self.distance)) if np.isfinite(self.distance).any() else float("nan")

    def summary(self) -> dict:
        """JSON values: the spec, the closest approach, the peak closing speed and the contacts."""
        ok = np.isfinite(self.distance)
        d: dict = dict(self.spec.to_dict())
        d["title"] = self.spec.title
        if ok.any():
            k = int(np.nanargmin(self.distance))
            d["min_distance_m"] = round(float(self.distance[k]), 6)
            d["min_frame"] = k
            d["min_s"] = round(float(self.times[k]), 6)
        else:
            d["min_distance_m"] = None
        cs = self.closing_speed[np.isfinite(self.closing_speed)]
        d["max_closing_speed_m_s"] = round(float(cs.max()), 6) if cs.size else None
        d["contacts"] = [c.to_dict() for c in self.contacts]
        return d


def contact_runs(distance: np.ndarray, threshold: float) -> list[tuple[int, int]]:
    """Maximal runs ``(first, last)`` (inclusive indices) where ``distance < threshold`` (NaN is not under)."""
    under = np.zeros(len(distance) + 2, dtype=bool)
    with np.errstate(invalid="ignore"):
        under[1:-1] = np.asarray(distance) < threshold
    edges = np.flatnonzero(np.diff(under.astype(np.int8)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[0::2], edges[1::2])]


def _closing_speed(distance: np.ndarray, fps: float) -> np.ndarray:
    """``-d distance / dt`` by central differences inside each finite run (one-sided at its ends)."""
    out = np.full(distance.shape, np.nan)
    finite = np.isfinite(distance)
    for a, b in contact_runs(np.where(finite, 0.0, 1.0), 0.5):
        if b > a:
            out[a:b + 1] = -np.gradient(distance[a:b + 1]) * fps
    return out


_MEASURE_CHUNK = 4096  # scene frames measured at once (32 MB of joint differences)


def measure(cast: ComposedCast, spec: MeasurementSpec) -> Interaction:
    """The distance between ``spec``'s joints at every scene frame, its closing speed and the contacts."""
    cast.member(spec.a), cast.member(spec.b)
    t = cast.times()
    pa = cast.positions_at(spec.a, t)
    pb = cast.positions_at(spec.b, t)
    ia = np.arange(pa.shape[1]) if spec.joint_a == ANY_JOINT else np.array([CANONICAL_INDEX[spec.joint_a]])
    ib = np.arange(pb.shape[1]) if spec.joint_b == ANY_JOINT else np.array([CANONICAL_INDEX[spec.joint_b]])
    distance = np.full(len(t), np.nan)
    nearest = np.full((len(t), 2), -1, dtype=np.int64)
    # [frames, |ia|, |ib|] pairwise distances, a chunk of frames at a time: 18 x 18 joints make
    # a [frames, 324, 3] difference array, some 7.8 kB a frame (a 10-minute scene at 120 fps
    # would need 560 MB at once)
    for s in range(0, len(t), _MEASURE_CHUNK):
        e = min(len(t), s + _MEASURE_CHUNK)
        pair = np.linalg.norm(pa[s:e, ia, None, :] - pb[s:e, None, ib, :], axis=-1)
        if spec.a == spec.b:
            pair = np.where(ia[:, None] == ib[None, :], np.inf, pair)
        flat = pair.reshape(e - s, -1)
        valid = np.isfinite(flat).any(axis=1)
        best = np.nanargmin(np.where(np.isfinite(flat[valid]), flat[valid], np.inf), axis=1)
        distance[s:e][valid] = flat[valid, best]
        nearest[s:e][valid, 0] = ia[best // len(ib)]
        nearest[s:e][valid, 1] = ib[best % len(ib)]
    distance[~np.isfinite(distance)] = np.nan
    contacts = []
    for a, b in contact_runs(distance, float(spec.threshold_m)):
        k = a + int(np.argmin(distance[a:b + 1]))
        contacts.append(Contact(a, b, float(t[a]), float(t[b]), float(distance[k]), k,
                                (CANONICAL_NAMES[nearest[k, 0]], CANONICAL_NAMES[nearest[k, 1]])))
    return Interaction(spec, t, distance, _closing_speed(distance, cast.fps), nearest, tuple(contacts))
