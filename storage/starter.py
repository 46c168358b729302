"""The bundled starter library: keyframed motions turned into :class:`CanonicalClip` objects.

A fresh install has no motion capture, so the application ships a small library of motions
authored in this project as keyframes (``assets/starter/*.json``, format
``sketchanim.starter/1``, described with the sign conventions in ``assets/starter/README.md``). This module reads those
files through :mod:`importlib.resources` (source checkout, wheel and frozen build alike) and
samples them at 30 fps on the canonical skeleton:

- joint rotations are Euler angles in degrees, order ``"XZY"`` (``R = Rx @ Rz @ Ry``, the BVH
  intrinsic convention of :func:`sketchanim.core.quat.from_euler`), only the joints that differ
  from the rest pose; the root may also carry a heading (``yaw``, degrees about +Y);
- between two keys every joint follows the slerp arc (:func:`sketchanim.core.quat.slerp`)
  with an easing of the segment's time (``linear``, ``ease``, ``in``, ``out``), and the root
  translation is interpolated with the same easing;
- the root height is either given or follows the ground: the pelvis is raised so that the
  lowest joint touches ``y = 0`` (plus an optional ``lift``), frame by frame;
- motions done on the spot may ``plant`` the feet (or one foot): the root's horizontal position
  is then solved per frame so that the planted point stays where it was at the first frame;
- cyclic motions state one cycle and are repeated, each repetition moved by ``advance``.

Sampling is deterministic: the same files give the same bytes on every run.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from importlib import resources

import numpy as np

# A real import (not only a name for importlib.resources) so that freezers such as PyInstaller
# see the data package; its JSON files still have to be collected as data files.
import sketchanim.assets as _assets
from sketchanim.core import quat
from sketchanim.core.clip import CanonicalClip
from sketchanim.core.skeleton import (
    CANONICAL_INDEX,
    CANONICAL_NAMES,
    N_CANONICAL,
    Motion,
    canonical_skeleton,
    world_positions,
)

FORMAT = "sketchanim.starter/1"
STARTER_LABEL = "Starter library (bundled)"
FPS = 30.0
EULER_ORDER = "XZY"
EASINGS = ("linear", "ease", "in", "out")
PLANTS = ("feet", "l_foot", "r_foot")
# Largest rotation of one joint between consecutive keys: slerp takes the shorter arc, so a
# turn near 180 degrees would go whichever way rounding picks. Authors split such turns.
MAX_KEY_STEP_DEG = 170.0
# Bump whenever the sampling below changes what the same files produce: part of the hash.
SAMPLER_VERSION = 1

_FOLDER = "starter"
_KEY_FIELDS = {"t", "base", "mirror", "rot", "root", "lift", "yaw", "ease", "root_ease", "plant"}
_DOC_FIELDS = {"format", "name", "description", "ease", "plant", "cycle", "keys", "checks"}


class StarterError(ValueError):
    """A starter keyframe file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class StarterKey:
    """One resolved keyframe.

    Attributes
    ----------
    t : float
        Time in seconds from the start of the motion.
    rotations : float array [18, 4]
        Local joint rotations (unit quaternions, w first) in ``CANONICAL_NAMES`` order; the
        pelvis rotation includes the heading ``yaw``.
    root : float array [3]
        Root position in metres; ``root[1]`` is NaN where the height follows the ground.
    lift : float
        Metres above the ground of the lowest joint, where the height follows the ground.
    ease : str
        Easing of the segment that starts at this key (one of ``EASINGS``).
    root_ease : str
        Easing of the root's horizontal translation over that segment.
    plant : str or None
        What stays in place over that segment (one of ``PLANTS``), or None: the root's
        horizontal position then goes from where it is to this key's ``root``.
    """

    t: float
    rotations: np.ndarray
    root: np.ndarray
    lift: float
    ease: str
    root_ease: str
    plant: str | None


@dataclass(frozen=True)
class StarterSpec:
    """A parsed starter motion: its name, keys (cycles already repeated) and options."""

    name: str
    description: str
    keys: tuple[StarterKey, ...]
    origin: str
    checks: dict

    @property
    def duration(self) -> float:
        return self.keys[-1].t


def ease(u: np.ndarray, kind: str) -> np.ndarray:
    """Eased segment parameter ``s [...]`` in [0, 1] for the linear parameter ``u [...]``.

    ``ease`` is smoothstep (zero speed at both keys); ``in`` and ``out`` are the halves of a
    parabola (``u**2`` leaves a key at rest, ``1 - (1 - u)**2`` arrives at rest), which also
    makes a ballistic root height between a take-off and an apex.
    """
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    if kind == "linear":
        return u
    if kind == "ease":
        return u * u * (3.0 - 2.0 * u)
    if kind == "in":
        return u * u
    if kind == "out":
        return 1.0 - (1.0 - u) ** 2
    raise ValueError(f"unknown easing {kind!r}; expected one of {EASINGS}")


# --------------------------------------------------------------------------------------------
# Reading the files


def _asset_dir():
    return resources.files(_assets).joinpath(_FOLDER)


def _asset_files() -> list:
    """The keyframe files, sorted by name (the library's order)."""
    return sorted(
        (p for p in _asset_dir().iterdir() if p.name.endswith(".json") and not p.name.startswith("_")),
        key=lambda p: p.name,
    )


def starter_names() -> list[str]:
    """Names of the bundled motions, in library order (``["bow", "crouch", ...]``)."""
    return [p.name[: -len(".json")] for p in _asset_files()]


def starter_sha256() -> str:
    """SHA-256 (hex) over the keyframe files' names and bytes: changes whenever the library does.

    Also covers how they are sampled (:data:`SAMPLER_VERSION`, :data:`FPS`), so that a database
    can tell whether the starter clips it holds are current.
    """
    h = hashlib.sha256(f"{FORMAT}|{SAMPLER_VERSION}|{FPS}|{EULER_ORDER}\n".encode())
    for p in _asset_files():
        h.update(p.name.encode() + b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def starter_source_sha256(source: str, library_sha256: str | None = None) -> str:
    """The sha256 a starter clip's ``sources`` row records: of the library's identity
    (:func:`starter_sha256`, the installed assets when not given) and the clip's source name
    (``"starter:<name>"``)."""
    want = starter_sha256() if library_sha256 is None else library_sha256
    return hashlib.sha256(f"{want}:{source}".encode()).hexdigest()


def load_spec(name: str) -> StarterSpec:
    """Parse the bundled motion ``name`` (see :func:`starter_names`)."""
    path = _asset_dir().joinpath(f"{name}.json")
    if not path.is_file():
        raise KeyError(f"no starter motion named {name!r}; available: {starter_names()}")
    origin = f"assets/starter/{name}.json"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise StarterError(f"{origin}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    spec = parse_spec(doc, origin)
    if spec.name != name:
        raise StarterError(f"{origin}: 'name' is {spec.name!r} but the file is named {name!r}")
    return spec


def _mirror_euler(rot: dict) -> dict:
    """Left/right mirror (x -> -x) of a ``{joint: {"x","y","z"}}`` dictionary.

    Reflecting through the YZ plane keeps rotations about X and negates those about Y and Z.
    """
    out = {}
    for joint, e in rot.items():
        other = {"l_": "r_", "r_": "l_"}.get(joint[:2], joint[:2]) + joint[2:]
        out[other] = {"x": e.get("x", 0.0), "y": -e.get("y", 0.0), "z": -e.get("z", 0.0)}
    return out


def _number(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise StarterError(f"{where}: expected a number, got {v!r}")
    return float(v)


def _euler(v, where: str) -> dict:
    if not isinstance(v, dict) or not set(v) <= {"x", "y", "z"}:
        raise StarterError(f"{where}: expected an object with degrees under 'x', 'y', 'z', got {v!r}")
    return {a: _number(v[a], f"{where}.{a}") for a in v}


def parse_spec(doc: dict, origin: str) -> StarterSpec:
    """Validate and resolve one ``sketchanim.starter/1`` document.

    Parameters
    ----------
    doc : dict
        The parsed JSON.
    origin : str
        Where it came from, used in error messages.

    Raises
    ------
    StarterError
        Naming ``origin`` and the key (``keys[i]``) or field at fault.
    """
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise StarterError(f"{origin}: not a {FORMAT} document (format={doc.get('format') if isinstance(doc, dict) else None!r})")
    unknown = set(doc) - _DOC_FIELDS
    if unknown:
        raise StarterError(f"{origin}: unknown fields {sorted(unknown)}")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise StarterError(f"{origin}: 'name' must be a non-empty string")
    default_ease = doc.get("ease", "ease")
    if default_ease not in EASINGS:
        raise StarterError(f"{origin}: 'ease' must be one of {EASINGS}, got {default_ease!r}")
    plant = doc.get("plant")
    if plant is not None and plant not in PLANTS:
        raise StarterError(f"{origin}: 'plant' must be one of {PLANTS} or absent, got {plant!r}")
    raw = doc.get("keys")
    if not isinstance(raw, list) or len(raw) < 2:
        raise StarterError(f"{origin}: 'keys' must be a list of at least two keyframes")

    # Resolve bases and mirrors into plain per-key dictionaries first (authoring order).
    resolved: list[dict] = []
    for i, k in enumerate(raw):
        where = f"{origin}: keys[{i}]"
        if not isinstance(k, dict):
            raise StarterError(f"{where}: expected an object")
        bad = set(k) - _KEY_FIELDS
        if bad:
            raise StarterError(f"{where}: unknown fields {sorted(bad)}")
        if "base" in k:
            b = k["base"]
            if isinstance(b, bool) or not isinstance(b, int) or not 0 <= b < i:
                raise StarterError(f"{where}: 'base' must be the index of an earlier key, got {b!r}")
            cur = {"rot": dict(resolved[b]["rot"]), "root": list(resolved[b]["root"]),
                   "lift": resolved[b]["lift"], "yaw": resolved[b]["yaw"]}
        else:
            cur = {"rot": {}, "root": [0.0, None, 0.0], "lift": 0.0, "yaw": 0.0}
        if k.get("mirror", False):
            cur["rot"] = _mirror_euler(cur["rot"])
            cur["yaw"] = -cur["yaw"]
            cur["root"] = [-cur["root"][0], cur["root"][1], cur["root"][2]]
        rot = k.get("rot", {})
        if not isinstance(rot, dict):
            raise StarterError(f"{where}: 'rot' must map joint names to Euler angles")
        for joint, e in rot.items():
            if joint not in CANONICAL_INDEX:
                raise StarterError(f"{where}: unknown joint {joint!r}; expected one of {list(CANONICAL_NAMES)}")
            cur["rot"][joint] = _euler(e, f"{where}.rot.{joint}")
        if "root" in k:
            r = k["root"]
            if not isinstance(r, list) or len(r) != 3:
                raise StarterError(f"{where}: 'root' must be [x, y, z] with y a number or \"ground\"")
            y = None if r[1] == "ground" else _number(r[1], f"{where}.root[1]")
            cur["root"] = [_number(r[0], f"{where}.root[0]"), y, _number(r[2], f"{where}.root[2]")]
        if "lift" in k:
            cur["lift"] = _number(k["lift"], f"{where}.lift")
        if "yaw" in k:
            cur["yaw"] = _number(k["yaw"], f"{where}.yaw")
        cur["t"] = _number(k.get("t"), f"{where}.t")
        cur["ease"] = k.get("ease", default_ease)
        if cur["ease"] not in EASINGS:
            raise StarterError(f"{where}: 'ease' must be one of {EASINGS}, got {cur['ease']!r}")
        cur["root_ease"] = k.get("root_ease", cur["ease"])
        if cur["root_ease"] not in EASINGS:
            raise StarterError(f"{where}: 'root_ease' must be one of {EASINGS}, got {cur['root_ease']!r}")
        cur["plant"] = k.get("plant", plant)
        if cur["plant"] == "none":
            cur["plant"] = None
        if cur["plant"] is not None and cur["plant"] not in PLANTS:
            raise StarterError(f"{where}: 'plant' must be one of {PLANTS} or \"none\", got {cur['plant']!r}")
        resolved.append(cur)

    # Repeat a cycle: keys cover [0, period); the closing key is the first one, moved on.
    cycle = doc.get("cycle")
    if cycle is not None:
        if not isinstance(cycle, dict) or set(cycle) - {"period", "count", "advance"}:
            raise StarterError(f"{origin}: 'cycle' must be {{\"period\", \"count\", \"advance\"}}")
        period = _number(cycle.get("period"), f"{origin}: cycle.period")
        count = cycle.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise StarterError(f"{origin}: cycle.count must be a positive integer, got {count!r}")
        adv = cycle.get("advance", [0.0, 0.0, 0.0])
        if not isinstance(adv, list) or len(adv) != 3:
            raise StarterError(f"{origin}: cycle.advance must be [x, y, z] metres")
        adv = [_number(a, f"{origin}: cycle.advance") for a in adv]
        if resolved[-1]["t"] >= period:
            raise StarterError(f"{origin}: cycle keys must lie before cycle.period ({period} s)")
        one = resolved
        resolved = []
        for c in range(count + 1):
            for k in one if c < count else one[:1]:
                r = k["root"]
                resolved.append(dict(k, t=k["t"] + c * period, root=[
                    r[0] + c * adv[0], None if r[1] is None else r[1] + c * adv[1], r[2] + c * adv[2]]))

    keys = []
    for i, k in enumerate(resolved):
        if i and k["t"] <= resolved[i - 1]["t"]:
            raise StarterError(f"{origin}: keys[{i}] t={k['t']} must be later than the key before it")
        if i == 0 and k["t"] != 0.0:
            raise StarterError(f"{origin}: keys[0] must be at t=0, got {k['t']}")
        eul = np.zeros((N_CANONICAL, 3))
        for joint, e in k["rot"].items():
            # Listed in EULER_ORDER ("XZY"): angles about X, then Z, then Y.
            eul[CANONICAL_INDEX[joint]] = [e.get("x", 0.0), e.get("z", 0.0), e.get("y", 0.0)]
        rot = quat.from_euler(eul, EULER_ORDER)
        heading = quat.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(k["yaw"]))
        rot[0] = quat.mul(heading, rot[0])
        root = np.array([k["root"][0], np.nan if k["root"][1] is None else k["root"][1], k["root"][2]])
        keys.append(StarterKey(k["t"], rot, root, k["lift"], k["ease"], k["root_ease"], k["plant"]))

    for i in range(1, len(keys)):
        step = np.degrees(quat.angle_between(keys[i - 1].rotations, keys[i].rotations))
        j = int(np.argmax(step))
        if step[j] > MAX_KEY_STEP_DEG:
            raise StarterError(
                f"{origin}: {CANONICAL_NAMES[j]} turns {step[j]:.0f} degrees between keys[{i - 1}] and "
                f"keys[{i}] (more than {MAX_KEY_STEP_DEG:.0f}): add a key in between"
            )
    checks = doc.get("checks", {})
    if not isinstance(checks, dict):
        raise StarterError(f"{origin}: 'checks' must be an object")
    return StarterSpec(name, str(doc.get("description", "")), tuple(keys), origin, checks)


# --------------------------------------------------------------------------------------------
# Sampling


def segment_parameters(
    spec: StarterSpec, fps: float = FPS, field: str = "ease"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each frame lies between keys.

    Parameters
    ----------
    spec : StarterSpec
    fps : float
        Sampling rate (frames per second).
    field : str
        ``"ease"`` (joint rotations and root height) or ``"root_ease"`` (root's horizontal
        translation): which easing of each key's segment to apply.

    Returns
    -------
    times : float array [F]
        Frame times in seconds (``i / fps``), up to the last key.
    seg : int array [F]
        Index ``k`` of the key that starts each frame's segment (the frame lies in
        ``[keys[k].t, keys[k+1].t]``).
    s : float array [F]
        Eased parameter in [0, 1] along that segment (see :func:`ease`).
    """
    kt = np.array([k.t for k in spec.keys])
    n = int(round(kt[-1] * fps)) + 1
    times = np.arange(n) / fps
    seg = np.clip(np.searchsorted(kt, times, side="right") - 1, 0, len(kt) - 2)
    u = (times - kt[seg]) / (kt[seg + 1] - kt[seg])
    kinds = np.array([getattr(k, field) for k in spec.keys])[seg]
    s = np.empty(n)
    for kind in EASINGS:
        m = kinds == kind
        s[m] = ease(u[m], kind)
    return times, seg, s


def _plant_point(rel: np.ndarray, plant: str) -> np.ndarray:
    """Horizontal position ``[..., 2]`` (x, z) of what ``plant`` keeps in place, from ``rel [..., 18, 3]``."""
    if plant == "feet":
        p = 0.5 * (rel[..., CANONICAL_INDEX["l_foot"], :] + rel[..., CANONICAL_INDEX["r_foot"], :])
    else:
        p = rel[..., CANONICAL_INDEX[plant], :]
    return p[..., [0, 2]]


def build_motion(spec: StarterSpec, fps: float = FPS) -> Motion:
    """Sample ``spec`` into a canonical :class:`Motion` at ``fps`` (metres, Y up)."""
    sk = canonical_skeleton()
    times, seg, s = segment_parameters(spec, fps, "ease")
    _, _, sr = segment_parameters(spec, fps, "root_ease")
    n = len(times)
    krot = np.stack([k.rotations for k in spec.keys])  # [K, 18, 4]
    rot = quat.slerp(krot[seg], krot[seg + 1], np.broadcast_to(s[:, None], (n, N_CANONICAL)))
    rot = quat.unroll(rot, axis=0)
    # Positions relative to the root: the root only translates the whole figure.
    rel = world_positions(Motion(sk, rot, np.zeros((n, 3)), fps))
    krel = world_positions(Motion(sk, krot, np.zeros((len(krot), 3)), fps))
    ground = -rel[:, :, 1].min(axis=1)  # root height at which the lowest joint touches y=0

    kroot = np.stack([k.root for k in spec.keys])
    klift = np.array([k.lift for k in spec.keys])
    a, b = seg, seg + 1
    root = np.zeros((n, 3))

    def height(k):
        y = kroot[k, 1]
        return np.where(np.isnan(y), ground + klift[k], y)

    root[:, 1] = (1.0 - s) * height(a) + s * height(b)
    # Never below the floor, whatever the keys say.
    root[:, 1] = np.maximum(root[:, 1], ground)

    # Horizontal root, segment by segment, continuous across keys: a planted segment keeps
    # its point where it was at the segment's first key; a free one moves to the next key.
    at_key = kroot[0, [0, 2]].copy()
    for k in range(len(spec.keys) - 1):
        m = seg == k
        plant = spec.keys[k].plant
        if plant is None:
            goal = kroot[k + 1, [0, 2]]
            w = sr[m, None]
            root[np.ix_(m, [0, 2])] = (1.0 - w) * at_key + w * goal
            at_key = goal.copy()
        else:
            world = at_key + _plant_point(krel[k], plant)
            root[np.ix_(m, [0, 2])] = world - _plant_point(rel[m], plant)
            at_key = world - _plant_point(krel[k + 1], plant)
    return Motion(sk, rot, root, fps)


def starter_clip(name: str) -> CanonicalClip:
    """The bundled motion ``name`` as a :class:`CanonicalClip` (``kind="starter"``)."""
    spec = load_spec(name)
    motion = build_motion(spec)
    return CanonicalClip(
        positions=world_positions(motion),
        fps=motion.fps,
        source=f"starter:{spec.name}",
        kind="starter",
        motion=motion,
        mapping={n: n for n in CANONICAL_NAMES},
        units="m",
        scale_to_m=1.0,
        up_axis="y",
        warnings=(),
    )


def starter_clips() -> list[CanonicalClip]:
    """Every bundled motion as a :class:`CanonicalClip`, in :func:`starter_names` order.

    Sources are ``"starter:<name>"``; positions ``[F, 18, 3]`` are metres, Y up, at 30 fps.
    """
    return [starter_clip(n) for n in starter_names()]
