"""Source skeleton -> the canonical 18 joints; up axis, units and a human-figure check.

Any humanoid hierarchy (CMU ASF and its BVH conversions, cgspeed, Character Creator
``CC_Base_*``, Mixamo, Daz, 3ds Max Biped, the generic ``Left``/``Right``, ``_L``/``_R``,
``L_``/``R_`` and ``l``/``r`` conventions) is mapped by two kinds of evidence:

* **Names label.** Each joint name is split into a side (the character's own left or right) and
  a body word. Only three kinds of limb joints are looked up by name: the hands (``hand``,
  ``wrist``), the feet (``foot``, ``ankle``) and the head. Fingers, toes, face, twist, share,
  dummy, nub and end bones are skipped.
* **Hierarchy resolves.** The elbow is the hand's nearest non-skipped ancestor and the shoulder
  the next one; the knee and hip likewise above the foot. This sidesteps the clash between
  conventions where ``LeftShoulder`` is the clavicle (Mixamo, cgspeed) or the shoulder joint
  (Boxing, Perfume). The pelvis is the common ancestor of both hips; the arms branch from the
  common ancestor of both shoulders, and the collar is the point of the trunk (that joint or
  one above it towards the head) nearest to where the two clavicles start, so that the collar
  sits at shoulder height in every convention. The spine joints are spread along the trunk
  between pelvis and collar, the neck between collar and head.

Where the source has too few trunk joints (Daz has no joint between the neck base and the head,
Boxing none between chest and neck), the missing canonical joint is placed on the segment
between two mapped joints: :class:`JointMapping` stores every canonical joint as
``(1 - t) * P[a] + t * P[b]`` of two source joints, ``t = 0`` for a real joint, and its name as
``"A..B@0.50"`` for an interpolated one.

Positions read from a file are in its own units and axes: :func:`detect_up_axis` (from the
animated pose) and :func:`detect_units` (from the figure's size) bring them to the project's
world (metres, Y up), and :func:`check_human` refuses what does not move like a standing human
(the Truebones elephant has Biped names that map fully).
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass

import numpy as np

from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, N_CANONICAL, Skeleton

__all__ = [
    "MappingError",
    "JointMapping",
    "map_skeleton",
    "read_mapping_file",
    "parse_name",
    "UNIT_SCALES",
    "detect_up_axis",
    "up_rotation",
    "detect_units",
    "stature",
    "check_human",
]


class MappingError(ValueError):
    """A source that cannot be mapped onto the canonical skeleton.

    Attributes
    ----------
    source : str
        The file (or the name the caller gave).
    missing : tuple of str
        Canonical joints that could not be found (empty when the reason is another).
    problems : tuple of str
        Other reasons: a bad mapping file, a figure that does not look human.
    """

    def __init__(self, source: str, missing=(), problems=()):
        self.source = str(source)
        self.missing = tuple(missing)
        self.problems = tuple(problems)
        parts = []
        if self.missing:
            parts.append("no joint found for " + ", ".join(self.missing))
        parts.extend(self.problems)
        super().__init__(f"{self.source}: cannot map onto the canonical skeleton: " + "; ".join(parts))


# --------------------------------------------------------------------------------------------
# Names

# Rig prefixes that carry no meaning (the namespace before ':' is dropped separately).
_PREFIXES = re.compile(r"^(?:cc_base|bip0*1|def|org|mch|bn|character\d*|armature)(?=[_\s.\-]|$)[_\s.\-]*",
                       re.IGNORECASE)
_CAMEL = re.compile(r"(?<=[a-z])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])|(?<=[A-Za-z])(?=\d)|(?<=\d)(?=[A-Za-z])")
_LEFT = {"l", "left", "lft"}
_RIGHT = {"r", "right", "rt", "rgt"}
# Body words that may follow a glued one-letter side ("lhumerus", "rfemur", "lhipjoint").
_GLUED = re.compile(
    r"^[lr](clavicle|collar|shoulder|shldr|humerus|upperarm|uparm|arm|radius|forearm|lowerarm|elbow|"
    r"wrist|hand|hipjoint|hip|femur|thigh|upleg|upperleg|tibia|shin|calf|leg|lowerleg|knee|foot|"
    r"ankle|toes?|fingers?|thumb|buttock|eye|ear)$"
)
_SKIP_WORDS = {
    "twist", "share", "roll", "dum", "dummy", "nub", "end", "site", "null", "helper", "ik", "pole",
    "toe", "toes", "toebase", "finger", "fingers", "fingerbase", "thumb", "index", "middle", "mid",
    "ring", "pinky", "pinkie", "little", "carpal", "metacarpal", "eye", "eyes", "eyebrow", "brow",
    "lid", "jaw", "tongue", "teeth", "tooth", "lip", "facial", "face", "nose", "mouth", "ear",
    "cheek", "breast", "ribs", "tail", "hair", "top", "headtop", "prop", "weapon",
}
_FILLER = {"joint", "jnt", "bone", "bn", "j"}
# Trunk words whose "twist" is the bone itself (CC_Base_NeckTwist01 is the neck).
_TWIST_OK = {"neck"}


@dataclass(frozen=True)
class NameInfo:
    """What a joint name says: ``side`` in ``{"l", "r", ""}``, lower-case ``words`` and ``skip``."""

    side: str
    words: tuple[str, ...]
    skip: bool

    @property
    def core(self) -> str:
        return "".join(self.words)


def parse_name(name: str) -> NameInfo:
    """Split a joint name into side, body words and whether it is a bone to skip.

    >>> parse_name("mixamorig:LeftForeArm")
    NameInfo(side='l', words=('fore', 'arm'), skip=False)
    >>> parse_name("CC_Base_R_ForearmTwist01").skip
    True
    """
    base = name.rsplit(":", 1)[-1].strip()
    base = _PREFIXES.sub("", base)
    tokens = [t for part in re.split(r"[_\s.\-|]+", base) for t in _CAMEL.split(part) if t]
    side = ""
    if len(tokens) > 1 and tokens[0].lower() in _LEFT | _RIGHT:
        side = "l" if tokens[0].lower() in _LEFT else "r"
        tokens = tokens[1:]
    elif len(tokens) > 1 and tokens[-1].lower() in _LEFT | _RIGHT:
        side = "l" if tokens[-1].lower() in _LEFT else "r"
        tokens = tokens[:-1]
    if not side and tokens:
        m = _GLUED.match(tokens[0].lower())
        if m:
            side = tokens[0][0].lower()
            tokens = [m.group(1)] + tokens[1:]
    # "Joint"/"Bone" add nothing ("LeftAnkleJoint" is the ankle); numbers neither.
    words = tuple(w for w in (t.lower() for t in tokens) if not w.isdigit() and w not in _FILLER)
    skip = any(w in _SKIP_WORDS for w in words) and not (
        set(words) - {"twist"} <= _TWIST_OK and "twist" in words
    )
    skip = skip or any(w.startswith(("finger", "thumb", "toe", "index", "pinky")) for w in words)
    return NameInfo(side, words, skip)


def _is_hand(info: NameInfo) -> bool:
    return bool(info.side) and not info.skip and info.core in {"hand", "wrist", "handwrist"}


def _is_foot(info: NameInfo) -> bool:
    return bool(info.side) and not info.skip and info.core in {"foot", "ankle", "footankle"}


def _is_head(info: NameInfo) -> bool:
    return not info.side and not info.skip and info.core == "head"


def _is_neck(info: NameInfo) -> bool:
    return not info.side and not info.skip and "neck" in info.core


# --------------------------------------------------------------------------------------------
# The mapping


@dataclass(frozen=True, eq=False)
class JointMapping:
    """Where each canonical joint comes from in a source skeleton.

    Canonical joint ``k`` is ``sum_j weights[k, j] * P[j]`` of the source's world positions
    ``P``: one weight of 1 for a joint taken as is, two or three for a joint placed between
    mapped joints where the source has none (weights sum to 1).

    Attributes
    ----------
    weights : float array [18, J]
        Rows in ``CANONICAL_NAMES`` order, columns the source joints.
    names : dict str -> str
        Canonical name -> source joint name; ``"A..B@0.50"`` for a point 50 % of the way from
        ``A`` to ``B``, ``"A*0.25+B*0.75+..."`` for other blends.
    """

    weights: np.ndarray
    names: dict

    def apply(self, positions: np.ndarray) -> np.ndarray:
        """Canonical positions ``[F, 18, 3]`` from source world positions ``[F, J, 3]``."""
        p = np.asarray(positions, dtype=np.float64)
        cols = np.nonzero(np.any(self.weights != 0, axis=0))[0]
        return np.einsum("kj,fjd->fkd", self.weights[:, cols], p[:, cols])

    def source_index(self, canonical: str) -> int | None:
        """The source joint of a canonical joint taken as is, None for an interpolated one."""
        row = self.weights[CANONICAL_INDEX[canonical]]
        nz = np.nonzero(row)[0]
        return int(nz[0]) if len(nz) == 1 else None

    @property
    def interpolated(self) -> tuple[str, ...]:
        """Canonical joints placed between source joints."""
        return tuple(n for n in CANONICAL_NAMES if self.source_index(n) is None)


def read_mapping_file(path) -> dict:
    """Read a user mapping: a JSON object ``{canonical name: source joint name}``.

    A wrapper ``{"mapping": {...}}`` is accepted too. Names are checked against the canonical
    list here; source names are checked by :func:`map_skeleton`.

    Raises
    ------
    MappingError
        The file is unreadable, not JSON, not an object of strings, or names an unknown
        canonical joint.
    """
    from .jsonlimits import JsonInputError, load_json_file

    try:  # a mapping is a few hundred bytes: 1 MiB is far beyond any
        data = load_json_file(path, max_bytes=1 << 20, what="a mapping file")
    except OSError as e:
        raise MappingError(path, problems=[f"cannot read the mapping file ({e.strerror or e})"]) from None
    except JsonInputError as e:  # too large, not UTF-8, too deep, NaN, a huge number, not JSON
        raise MappingError(path, problems=[f"mapping file: {e.detail}"]) from None
    if isinstance(data, dict) and isinstance(data.get("mapping"), dict):
        data = data["mapping"]
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise MappingError(path, problems=["a mapping file must be a JSON object of canonical name -> source joint name"])
    unknown = sorted(set(data) - set(CANONICAL_NAMES))
    if unknown:
        raise MappingError(
            path,
            problems=[f"unknown canonical joint(s) {', '.join(unknown)} (known: {', '.join(CANONICAL_NAMES)})"],
        )
    return dict(data)


class _Tree:
    """Ancestry queries over a skeleton's parents array."""

    def __init__(self, skeleton: Skeleton, infos: list[NameInfo]):
        self.parents = skeleton.parents
        self.infos = infos
        self.depth = np.zeros(len(self.parents), dtype=int)
        for j in range(1, len(self.parents)):
            self.depth[j] = self.depth[self.parents[j]] + 1

    def ancestors(self, j: int) -> list[int]:
        out = []
        p = self.parents[j]
        while p >= 0:
            out.append(int(p))
            p = self.parents[p]
        return out

    def is_ancestor(self, a: int, j: int) -> bool:
        return a in self.ancestors(j)

    def lca(self, i: int, j: int) -> int:
        anc = set([i] + self.ancestors(i))
        for k in [j] + self.ancestors(j):
            if k in anc:
                return k
        return 0

    def path_down(self, top: int, bottom: int) -> list[int]:
        """Joints from ``top`` to ``bottom`` inclusive (``top`` must be an ancestor or equal)."""
        out = [bottom]
        while out[-1] != top:
            out.append(int(self.parents[out[-1]]))
        return out[::-1]

    def kept_parent(self, j: int) -> int | None:
        """Nearest ancestor that is not a skipped bone, or None."""
        for a in self.ancestors(j):
            if not self.infos[a].skip:
                return a
        return None


def map_skeleton(
    skeleton: Skeleton,
    positions: np.ndarray,
    *,
    override: dict | None = None,
    source: str = "<skeleton>",
) -> JointMapping:
    """Map a source skeleton onto the canonical joints.

    Parameters
    ----------
    skeleton : Skeleton
        The source hierarchy.
    positions : float array [F, J, 3]
        Its world joint positions over (a sample of) the take, any units and axes: only
        distances are used (to place the collar and the spine joints).
    override : dict, optional
        Canonical name -> source joint name, fixed before the heuristics run (the rest is
        derived from them, e.g. an overridden hand moves the elbow found above it).
    source : str
        Named in errors.

    Raises
    ------
    MappingError
        Lists the canonical joints that cannot be found, or override names the skeleton lacks.
    """
    names = skeleton.names
    override = dict(override or {})
    unknown_canon = sorted(set(override) - set(CANONICAL_NAMES))
    if unknown_canon:
        raise MappingError(source, problems=[f"mapping names unknown canonical joint(s) {', '.join(unknown_canon)}"])
    lookup = {n: i for i, n in enumerate(names)}
    lower = {}
    for i, n in enumerate(names):
        lower.setdefault(n.lower(), i)
    fixed: dict[str, int] = {}
    bad = []
    for canon, src in override.items():
        j = lookup.get(src, lower.get(str(src).lower()))
        if j is None:
            bad.append(f"{canon} -> {src!r}")
        else:
            fixed[canon] = j
    if bad:
        raise MappingError(
            source,
            problems=[f"mapping names source joint(s) the file lacks: {', '.join(bad)} "
                      f"(joints: {', '.join(names)})"],
        )
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(names), 3):
        raise ValueError(f"positions must have shape (F, {len(names)}, 3), got {pos.shape}")
    if len(pos) > 240:  # distances only need a sample of the take
        pos = pos[np.linspace(0, len(pos) - 1, 240).round().astype(int)]
    infos = [parse_name(n) for n in names]
    tree = _Tree(skeleton, infos)
    m = _Mapper(tree, pos, fixed)
    m.run()
    # Limbs and pelvis must be distinct joints (an arm of two bones hanging off the spine
    # would otherwise give both shoulders the same joint).
    seen: dict[int, str] = {}
    clashes = []
    for n in ("pelvis",) + tuple(f"{s}_{j}" for s in "lr" for j in ("shoulder", "elbow", "hand", "hip", "knee", "foot")):
        j = m.joint(n)
        if j is None:
            continue
        if j in seen:
            clashes.append(f"{seen[j]} and {n} are both {names[j]!r}")
        else:
            seen[j] = n
    if m.missing or clashes:
        raise MappingError(source, missing=[n for n in CANONICAL_NAMES if n in m.missing], problems=clashes)
    weights = np.zeros((N_CANONICAL, len(names)))
    shown = {}
    for k, n in enumerate(CANONICAL_NAMES):
        w = {j: v for j, v in m.spec[n].items() if v > 1e-9}
        total = sum(w.values())
        for j, v in w.items():
            weights[k, j] = v / total
        shown[n] = _describe({names[j]: v / total for j, v in w.items()}, m.tree, list(w))
    weights.setflags(write=False)
    return JointMapping(weights, shown)


def _describe(w: dict, tree: "_Tree", order: list[int]) -> str:
    if len(w) == 1:
        return next(iter(w))
    # List ancestors first so that "A..B@t" reads from the lower joint up.
    items = sorted(zip(order, w.items()), key=lambda x: tree.depth[x[0]])
    if len(items) == 2:
        (_, (a, _)), (_, (b, wb)) = items
        return f"{a}..{b}@{wb:.2f}"
    return "+".join(f"{n}*{v:.2f}" for _, (n, v) in items)


class _Mapper:
    """The heuristics, step by step.

    ``spec[canonical]`` is a dict source joint -> weight; ``missing`` collects what failed.
    """

    def __init__(self, tree: _Tree, pos: np.ndarray, fixed: dict[str, int]):
        self.tree = tree
        self.pos = pos
        self.fixed = fixed
        self.spec: dict[str, dict[int, float]] = {n: {j: 1.0} for n, j in fixed.items()}
        self.missing: set[str] = set()

    def joint(self, name: str) -> int | None:
        s = self.spec.get(name)
        return next(iter(s)) if s is not None and len(s) == 1 else None

    def set(self, name: str, j: int | None) -> None:
        if name in self.fixed:
            return
        if j is None:
            self.missing.add(name)
        else:
            self.spec[name] = {int(j): 1.0}

    def _dist(self, i: int, j: int) -> float:
        return float(np.median(np.linalg.norm(self.pos[:, i] - self.pos[:, j], axis=-1)))

    def _pick(self, pred, side: str) -> int | None:
        cands = [j for j, info in enumerate(self.tree.infos) if info.side == side and pred(info)]
        if not cands:
            return None
        return min(cands, key=lambda j: (self.tree.depth[j], j))

    def _fail(self, *names: str) -> None:
        for n in names:
            if n not in self.fixed:
                self.missing.add(n)

    def run(self) -> None:
        t = self.tree
        # Limbs: hand/foot by name, the two joints above by hierarchy.
        for side in ("l", "r"):
            for end, mid, top, pred in (("hand", "elbow", "shoulder", _is_hand), ("foot", "knee", "hip", _is_foot)):
                e, m_, tp = f"{side}_{end}", f"{side}_{mid}", f"{side}_{top}"
                self.set(e, self.fixed.get(e, self._pick(pred, side)))
                je = self.joint(e)
                self.set(m_, self.fixed.get(m_, None if je is None else t.kept_parent(je)))
                jm = self.joint(m_)
                self.set(tp, self.fixed.get(tp, None if jm is None else t.kept_parent(jm)))
        lh, rh = self.joint("l_hip"), self.joint("r_hip")
        ls, rs = self.joint("l_shoulder"), self.joint("r_shoulder")
        self.set("pelvis", self.fixed.get("pelvis", None if None in (lh, rh) else t.lca(lh, rh)))
        pelvis = self.joint("pelvis")
        trunk = ("collar", "neck", "head", "spine_lower", "spine_upper")
        if None in (ls, rs):
            return self._fail(*trunk)
        branch = t.lca(ls, rs)
        if pelvis is not None and (branch == pelvis or t.is_ancestor(branch, pelvis)):
            # The legs hang below the arms' branch point: not a trunk we understand.
            return self._fail(*trunk)
        head = self.fixed.get("head", self._head(branch, (ls, rs)))
        self.set("head", head)
        if head is None or pelvis is None:
            return self._fail(*trunk)
        self._collar(branch, head, (ls, rs))
        if "collar" in self.spec:
            self._between(("neck",), "collar", "head", [0.5])
            self._between(("spine_lower", "spine_upper"), "pelvis", "collar", [1 / 3, 2 / 3])
        else:
            self._fail(*trunk)

    def _head(self, branch: int, shoulders) -> int | None:
        t = self.tree
        arms = set()
        for s in shoulders:
            arms |= {j for j in range(len(t.parents)) if j == s or t.is_ancestor(s, j)}
        below = [j for j in range(len(t.parents)) if t.is_ancestor(branch, j) and j not in arms]
        heads = [j for j in below if _is_head(t.infos[j])]
        if heads:
            return min(heads, key=lambda j: (t.depth[j], j))
        necks = [j for j in below if _is_neck(t.infos[j])]
        # No head bone (NaturalMotion's ASF): the top of the neck chain stands for it.
        return max(necks, key=lambda j: (t.depth[j], -j)) if necks else None

    def _trunk(self, top: int, bottom: int) -> tuple[list[int], dict[int, float]]:
        """Kept joints from ``top`` down to ``bottom`` and their median arc lengths from ``top``."""
        path = [j for j in self.tree.path_down(top, bottom) if j in (top, bottom) or not self.tree.infos[j].skip]
        arc = {path[0]: 0.0}
        for k in range(1, len(path)):
            arc[path[k]] = arc[path[k - 1]] + self._dist(path[k - 1], path[k])
        return path, arc

    def _collar(self, branch: int, head: int, shoulders) -> None:
        if "collar" in self.fixed:
            return
        t = self.tree
        if not (branch == head or t.is_ancestor(branch, head)):
            self.missing.add("collar")
            return
        # Where the clavicles start: the first kept joint below the branch on each arm path,
        # or the branch itself when the arm starts at the shoulder.
        starts = []
        for s in shoulders:
            path = [j for j in t.path_down(branch, s)[1:] if not t.infos[j].skip]
            starts.append(branch if (not path or path[0] == s) else path[0])
        target = 0.5 * (self.pos[:, starts[0]] + self.pos[:, starts[1]])
        path, arc = self._trunk(branch, head)
        if len(path) < 2:
            self.set("collar", branch)
            return
        # Nearest point of the trunk polyline (branch .. head) to the target.
        best = (np.inf, 0, 0.0)
        for k in range(len(path) - 1):
            p0, p1 = self.pos[:, path[k]], self.pos[:, path[k + 1]]
            d = p1 - p0
            dd = np.maximum(np.sum(d * d, -1), 1e-12)
            u = float(np.clip(np.median(np.sum((target - p0) * d, -1) / dd), 0.0, 1.0))
            if k == len(path) - 2:
                u = min(u, 0.75)  # keep room for a neck below the head
            err = float(np.median(np.linalg.norm(p0 + u * d - target, axis=-1)))
            if err < best[0] - 1e-9:
                best = (err, k, u)
        _, k, u = best
        a, b = path[k], path[k + 1]
        seglen = arc[b] - arc[a]
        snap = 0.04 * max(arc[path[-1]], 1e-9)  # 4 % of the trunk: a couple of centimetres
        if seglen == 0.0 or u * seglen <= snap:
            self.set("collar", a)
        elif (1 - u) * seglen <= snap and b != head:
            self.set("collar", b)
        else:
            self.spec["collar"] = {a: 1.0 - u, b: u}

    def _between(self, names: tuple[str, ...], lo: str, hi: str, targets: list[float]) -> None:
        """Spread ``names`` over the kept trunk joints strictly between canonical ``lo`` and ``hi``."""
        todo = [n for n in names if n not in self.fixed]
        if not todo:
            return
        t = self.tree
        wlo, whi = self.spec[lo], self.spec[hi]
        bottom = max(whi, key=lambda j: t.depth[j])  # the deepest source joint of the upper end
        base = min(wlo, key=lambda j: t.depth[j])
        top = t.lca(base, bottom)
        path, arc = self._trunk(top, bottom)
        # Arc positions of the two ends; a joint off the path (a pelvis beside the spine root)
        # counts as the path's start.
        a_lo = sum(w * arc.get(j, 0.0) for j, w in wlo.items())
        a_hi = sum(w * arc.get(j, 0.0) for j, w in whi.items())
        span = a_hi - a_lo
        chosen: dict[str, int] = {}
        if span > 0:
            inner = [(j, (arc[j] - a_lo) / span) for j in path]
            inner = [(j, f) for j, f in inner if 0.05 < f < 0.95]
            if len(inner) >= len(names):
                best = None
                for combo in itertools.combinations(range(len(inner)), len(names)):
                    cost = sum(abs(inner[c][1] - tg) for c, tg in zip(combo, targets))
                    if best is None or cost < best[0]:
                        best = (cost, combo)
                chosen = {n: inner[c][0] for n, c in zip(names, best[1])}
            elif len(inner) == 1 and len(names) == 2:
                j, f = inner[0]
                k = int(np.argmin([abs(f - tg) for tg in targets]))
                chosen = {names[k]: j}
        for n, j in chosen.items():
            self.set(n, j)
        # What is left goes between its mapped neighbours, evenly.
        seq = [lo, *names, hi]
        for i in range(1, len(seq) - 1):
            n = seq[i]
            if n in self.spec:
                continue
            lo_i = max(k for k in range(i) if seq[k] in self.spec)
            hi_i = min(k for k in range(i + 1, len(seq)) if seq[k] in self.spec)
            frac = (i - lo_i) / (hi_i - lo_i)
            w: dict[int, float] = {}
            for j, v in self.spec[seq[lo_i]].items():
                w[j] = w.get(j, 0.0) + (1 - frac) * v
            for j, v in self.spec[seq[hi_i]].items():
                w[j] = w.get(j, 0.0) + frac * v
            self.spec[n] = w


# --------------------------------------------------------------------------------------------
# Up axis, units

# Candidate source units -> metres per unit.
UNIT_SCALES: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
    "feet": 0.3048,
}
_TYPICAL_STATURE = 1.7  # metres
# Foot joint (ankle) to head joint (skull base) along the bones, as a fraction of stature:
# calibrated on the canonical default proportions and the CMU conversions.
_CHAIN_TO_STATURE = 1.0 / 0.88


def detect_up_axis(canonical: np.ndarray) -> str:
    """Source up axis from canonical positions ``[F, 18, 3]`` in the source's axes.

    The median over frames of head minus mid-feet is the body's up direction; its dominant
    of Y and Z names the axis: ``"y"``, ``"z"``, ``"-y"`` or ``"-z"``.
    """
    c = np.asarray(canonical, dtype=np.float64)
    head = c[:, CANONICAL_INDEX["head"]]
    feet = 0.5 * (c[:, CANONICAL_INDEX["l_foot"]] + c[:, CANONICAL_INDEX["r_foot"]])
    v = np.median(head - feet, axis=0)
    # Only Y and Z: a long animal (the elephant) would otherwise read as X-up and hide what is
    # wrong with it behind a tipped-over frame.
    k = 1 if abs(v[1]) >= abs(v[2]) else 2
    return ("-" if v[k] < 0 else "") + "xyz"[k]


def up_rotation(up_axis: str) -> np.ndarray:
    """Proper rotation matrix ``[3, 3]`` taking the source's ``up_axis`` onto +Y.

    A rotation, not an axis swap, so the character's left stays its left: Z-up ``(x, y, z)``
    becomes ``(x, z, -y)``.
    """
    table = {
        "y": np.eye(3),
        "z": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
        "-y": np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]),
        "-z": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
        "x": np.array([[0, 1.0, 0], [-1, 0, 0], [0, 0, 1]]),
        "-x": np.array([[0, -1.0, 0], [1, 0, 0], [0, 0, 1]]),
    }
    try:
        return table[up_axis]
    except KeyError:
        raise ValueError(f"unknown up axis {up_axis!r}") from None


def _bone(c: np.ndarray, a: str, b: str) -> float:
    return float(np.median(np.linalg.norm(c[:, CANONICAL_INDEX[a]] - c[:, CANONICAL_INDEX[b]], axis=-1)))


def stature(canonical: np.ndarray) -> float:
    """Estimated standing height, in the positions' units, from canonical positions ``[F, 18, 3]``.

    The median bone lengths from a foot up through the leg, pelvis and trunk to the head
    (independent of the pose), scaled by a fixed head-and-foot allowance.
    """
    c = np.asarray(canonical, dtype=np.float64)
    leg = 0.5 * (_bone(c, "l_foot", "l_knee") + _bone(c, "l_knee", "l_hip")
                 + _bone(c, "r_foot", "r_knee") + _bone(c, "r_knee", "r_hip"))
    # Hip joints sit below the pelvis: count only the vertical-ish part (half the bone).
    hip = 0.25 * (_bone(c, "l_hip", "pelvis") + _bone(c, "r_hip", "pelvis"))
    trunk = sum(_bone(c, a, b) for a, b in (("pelvis", "spine_lower"), ("spine_lower", "spine_upper"),
                                            ("spine_upper", "collar"), ("collar", "neck"), ("neck", "head")))
    return (leg + hip + trunk) * _CHAIN_TO_STATURE


def detect_units(height: float, length_unit: float | None = None) -> tuple[str, float]:
    """Source unit and its scale to metres from a figure's height in source units.

    Picks the candidate of :data:`UNIT_SCALES` whose stature is closest to 1.7 m in log space.
    ``length_unit`` (an ASF's declared ``:units length``) is a strong hint: ``0.45`` means CMU
    units (metres = value * 0.0254 / 0.45); any hint is taken when it gives a stature between
    1.0 and 2.6 m, and ignored otherwise (NaturalMotion declares 0.01 and writes metres).

    Returns
    -------
    (units, scale_to_m)
    """
    if not (np.isfinite(height) and height > 0):
        raise ValueError(f"cannot infer units from a figure of height {height!r}")
    if length_unit:
        scale = 0.0254 / float(length_unit)
        if 1.0 <= height * scale <= 2.6:
            if abs(float(length_unit) - 0.45) < 1e-9:
                return "cmu", UNIT_SCALES["cmu"]
            return f"inch/{float(length_unit):g}", scale
    name = min(UNIT_SCALES, key=lambda u: abs(math.log(height * UNIT_SCALES[u] / _TYPICAL_STATURE)))
    return name, UNIT_SCALES[name]


# --------------------------------------------------------------------------------------------
# Does it move like a human?


def check_human(canonical_m: np.ndarray) -> list[str]:
    """Reasons why canonical positions ``[F, 18, 3]`` (metres, Y up) are not a human figure.

    Each test must hold in most frames (acrobatics turn a body over for a while, not for most
    of a take): the head well above the pelvis, the pelvis above the feet, the torso within
    50 degrees of vertical, the hands off the floor (arms acting as legs), and a stature
    between 0.8 and 2.6 m. An empty list means plausible.
    """
    c = np.asarray(canonical_m, dtype=np.float64)
    idx = CANONICAL_INDEX
    h = stature(c)
    problems = []
    if not (0.8 <= h <= 2.6):
        problems.append(f"estimated stature {h:.2f} m is outside 0.8-2.6 m")
    y = c[..., 1]
    feet_y = 0.5 * (y[:, idx["l_foot"]] + y[:, idx["r_foot"]])
    floor = np.minimum(y[:, idx["l_foot"]], y[:, idx["r_foot"]])
    checks = [
        ("head above the pelvis", y[:, idx["head"]] - y[:, idx["pelvis"]] > 0.15 * h),
        ("pelvis above the feet", y[:, idx["pelvis"]] - feet_y > 0.15 * h),
    ]
    torso = c[:, idx["collar"]] - c[:, idx["pelvis"]]
    cosang = torso[:, 1] / np.maximum(np.linalg.norm(torso, axis=-1), 1e-9)
    checks.append(("torso within 50 degrees of vertical", cosang > math.cos(math.radians(50))))
    hands_low = (y[:, idx["l_hand"]] - floor < 0.12 * h) & (y[:, idx["r_hand"]] - floor < 0.12 * h)
    checks.append(("hands off the floor", ~hands_low))
    for what, ok in checks:
        frac = float(np.mean(ok))
        if frac < 0.5:
            problems.append(f"{what} in only {100 * frac:.0f}% of frames")
    return problems
