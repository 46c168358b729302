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

* **Shape settles what names do not** (:mod:`~sketchanim.storage.mapping_topology`): a limb
  whose hand or foot no name gives, and a head no name gives, come from the hierarchy and the
  rest pose: the legs are the two chains below the pelvis, the arms the two alike chains
  branching near the top of the trunk, the head the top of the trunk chain, sides from L/R
  tokens or the rest pose.

Where the source has too few trunk joints (Daz has no joint between the neck base and the head,
Boxing none between chest and neck), the missing canonical joint is placed on the segment
between two mapped joints: :class:`JointMapping` stores every canonical joint as
``(1 - t) * P[a] + t * P[b]`` of two source joints, ``t = 0`` for a real joint, and its name as
``"A..B@0.50"`` for an interpolated one.

Positions read from a file are in its own units and axes: :func:`detect_up_axis` (from the
animated pose) and :func:`detect_units` (from the figure's size) bring them to the project's
world (metres, Y up), and :func:`check_human` refuses what does not move like a standing human
(the Truebones elephant has Biped names that map fully).

This module is the entry point and holds the mapping itself; the reading of joint names is in
``mapping_names``, the up axis, units, stature and human check in ``mapping_figure``.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

import numpy as np

from sketchanim.core.skeleton import CANONICAL_INDEX, CANONICAL_NAMES, N_CANONICAL, Skeleton

from .jsonlimits import JsonInputError, load_json_file
# The names below are re-exported: ``sketchanim.storage.mapping`` is the public entry point of
# the skeleton mapping.
from .mapping_figure import UNIT_SCALES, check_human, detect_units, detect_up_axis, stature, up_rotation  # noqa: F401
from .mapping_names import NameInfo, _is_foot, _is_hand, _is_head, _is_neck, parse_name
from .mapping_help import TREE_LIMIT, UNASSIGNED, help_text, joint_tree, template
from .mapping_topology import Topology, find_topology

__all__ = [
    "MappingError",
    "JointMapping",
    "map_skeleton",
    "read_mapping_file",
    "mapping_applies",
    "SharedMapping",
    "is_interpolated_name",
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
    detail : str
        Lines to show after the message (``str(error)``, one line) where the skeleton is known:
        the file's joint tree, a mapping file to start from and how to pass it
        (:func:`sketchanim.storage.mapping_help.help_text`); empty otherwise.
    template : dict or None
        That mapping file: canonical joint -> source joint found, ``"?"`` where none was.
    """

    def __init__(self, source: str, missing=(), problems=(), detail: str = "", template: dict | None = None):
        self.source = str(source)
        self.missing = tuple(missing)
        self.problems = tuple(problems)
        self.detail = str(detail)
        self.template = None if template is None else dict(template)
        parts = []
        if self.missing:
            parts.append("no joint found for " + ", ".join(self.missing))
        parts.extend(self.problems)
        super().__init__(f"{self.source}: cannot map onto the canonical skeleton: " + "; ".join(parts))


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


# Terms of a blend hold no "+": the match stays linear in the name's length whatever it holds.
_INTERPOLATED_NAME = re.compile(r"^.+\.\..+@-?\d+\.\d\d$|^[^+]+\*-?\d+\.\d\d(?:\+[^+]+\*-?\d+\.\d\d)+$", re.DOTALL)


def is_interpolated_name(name: str) -> bool:
    """Whether a :attr:`JointMapping.names` value names a point placed between source joints
    (``"A..B@0.79"`` or ``"A*0.25+B*0.50+C*0.25"``, as :func:`map_skeleton` writes them) rather
    than one source joint taken as is."""
    return isinstance(name, str) and _INTERPOLATED_NAME.match(name) is not None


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
    blank = [k for k in CANONICAL_NAMES if data.get(k) == UNASSIGNED]
    if blank:
        raise MappingError(path, problems=[f'mapping file leaves {", ".join(blank)} as "{UNASSIGNED}": write a joint '
                                           "name of the file there, or remove the line to have it found"])
    return dict(data)


def mapping_applies(mapping: dict, names) -> bool:
    """Whether a skeleton with joint ``names`` has every source joint ``mapping`` names (compared
    as :func:`map_skeleton` does: exactly, or ignoring case): ``import --mapping`` applies a
    mapping file to those files only."""
    have = set(names) | {n.lower() for n in names}
    return all(v in have or str(v).lower() in have for v in mapping.values())


@dataclass(frozen=True, eq=False)
class SharedMapping:
    """A mapping file given for many files (``import --mapping``): it applies to a file only when
    its skeleton has every source joint the mapping names (:func:`mapping_applies`)."""

    mapping: dict

    def for_names(self, names) -> dict | None:
        """The mapping for a skeleton with joint ``names``, None when it does not apply."""
        return dict(self.mapping) if mapping_applies(self.mapping, names) else None


def _failure_help(skeleton: Skeleton, infos: list[NameInfo], found: dict) -> tuple[str, dict]:
    """(detail, template) of a mapping failure: see :class:`MappingError`."""
    tmpl = template(found)
    tree = joint_tree(skeleton.names, skeleton.parents, [i.skip for i in infos])
    return help_text(tree, tmpl, len(skeleton.names)), tmpl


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
        detail, tmpl = _failure_help(skeleton, [parse_name(n) for n in names], {})
        shown = ", ".join(names[:TREE_LIMIT]) + (f", ... {len(names) - TREE_LIMIT} more" if len(names) > TREE_LIMIT else "")
        raise MappingError(
            source,
            problems=[f"mapping names source joint(s) the file lacks: {', '.join(bad)} (joints: {shown})"],
            detail=detail, template=tmpl,
        )
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(names), 3):
        raise ValueError(f"positions must have shape (F, {len(names)}, 3), got {pos.shape}")
    if len(pos) > 240:  # distances only need a sample of the take
        pos = pos[np.linspace(0, len(pos) - 1, 240).round().astype(int)]
    infos = [parse_name(n) for n in names]
    tree = _Tree(skeleton, infos)
    m = _Mapper(tree, pos, fixed, skeleton.rest_positions())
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
        found = {n: names[m.joint(n)] for n in CANONICAL_NAMES if n not in m.missing and m.joint(n) is not None}
        detail, tmpl = _failure_help(skeleton, infos, found)
        raise MappingError(source, missing=[n for n in CANONICAL_NAMES if n in m.missing], problems=clashes,
                           detail=detail, template=tmpl)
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

    def __init__(self, tree: _Tree, pos: np.ndarray, fixed: dict[str, int], rest: np.ndarray):
        self.tree = tree
        self.pos = pos
        self.rest = rest
        self._topology: Topology | None | bool = False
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

    def topology(self) -> Topology | None:
        """The structure from the hierarchy and the rest pose, found once when first asked."""
        if self._topology is False:
            self._topology = find_topology(self.tree.parents, self.tree.infos, self.pos, self.rest)
        return self._topology

    def _limb_ends(self) -> dict[str, int | None]:
        """Hands and feet by name (or fixed), keyed ``"l_hand"``..."""
        out = {}
        for side in ("l", "r"):
            for end, pred in (("hand", _is_hand), ("foot", _is_foot)):
                n = f"{side}_{end}"
                out[n] = self.fixed.get(n, self._pick(pred, side))
        return out

    def _topology_limbs(self, ends: dict) -> dict[str, tuple[int, int, int]]:
        """Limb triples from the topology, sides agreeing with the ends names did find."""
        topo = self.topology()
        if topo is None:
            return {}
        limbs = dict(topo.limbs)
        for kind, end in (("arm", "hand"), ("leg", "foot")):
            for side, other in (("l", "r"), ("r", "l")):
                j = ends[f"{side}_{end}"]
                if j is not None and topo.limb_of(j) == f"{other}_{kind}":
                    limbs[f"l_{kind}"], limbs[f"r_{kind}"] = limbs[f"r_{kind}"], limbs[f"l_{kind}"]
                    break
        return limbs

    def run(self) -> None:
        t = self.tree
        ends = self._limb_ends()
        # Where names settle no hand or foot, the limb comes from the hierarchy's shape.
        topo_limbs = self._topology_limbs(ends) if None in ends.values() else {}
        # Limbs: hand/foot by name, the two joints above by hierarchy.
        for side in ("l", "r"):
            for end, mid, top, limb in (("hand", "elbow", "shoulder", "arm"), ("foot", "knee", "hip", "leg")):
                e, m_, tp = f"{side}_{end}", f"{side}_{mid}", f"{side}_{top}"
                triple = topo_limbs.get(f"{side}_{limb}") if ends[e] is None else None
                if triple is not None:
                    for n, j in zip((tp, m_, e), triple):
                        self.set(n, self.fixed.get(n, j))
                    continue
                self.set(e, ends[e])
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
        if head is None:
            # No joint named head: the top of the trunk chain above the arms.
            topo = self.topology()
            if topo is not None and t.is_ancestor(branch, topo.head):
                head = topo.head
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
