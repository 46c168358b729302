"""Limbs, trunk and head of a humanoid hierarchy from its shape alone, for joints whose names
say nothing (``"shin_foot_l"``, ``"head_end"``, a rig of numbered bones).

The tree is reduced to its five extremities by cutting the shortest terminal branches (fingers,
toes, face bones, twist leaves) until five leaves remain. Walking down from the root, the first
joint where the reduced tree splits must separate two leaves (the legs) from three (the arms and
the head); of those three, the two whose chains are most alike are the arms. On each limb's
chain the two long bones in a row (upper arm and forearm, thigh and shin) give the three
canonical joints. Sides come from the names' L/R tokens where they differ, otherwise from the
rest pose: the character's left is ``up x forward``, forward being where the toes point
(``+Z`` for Y up, ``-Y`` for Z up when the feet say nothing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mapping_names import NameInfo


@dataclass(frozen=True)
class Topology:
    """Source joint indices found from the hierarchy and the rest pose.

    Attributes
    ----------
    pelvis : int
        Where the two legs meet.
    branch : int
        Where the two arms meet (a trunk joint).
    head : int
        The top of the trunk chain.
    limbs : dict str -> (int, int, int)
        ``"l_arm"``, ``"r_arm"``: (shoulder, elbow, hand); ``"l_leg"``, ``"r_leg"``: (hip, knee, foot).
    chains : dict str -> tuple of int
        Each limb's joints from its branch (exclusive) to its extremity.
    """

    pelvis: int
    branch: int
    head: int
    limbs: dict
    chains: dict

    def limb_of(self, joint: int) -> str | None:
        """The limb (``"l_arm"``...) whose chain holds ``joint``, None when none does."""
        for k, chain in self.chains.items():
            if joint in chain:
                return k
        return None


def _keeps(info: NameInfo) -> bool:
    # A skipped name is a finger, toe, face or twist bone; a head tip ("head_end",
    # "HeadTop_End") stays: it may be the only joint the head has.
    return not info.skip or "head" in info.words


def find_topology(parents: np.ndarray, infos: list[NameInfo], pos: np.ndarray, rest: np.ndarray) -> Topology | None:
    """Guess the humanoid structure of a hierarchy, or None when it has not got one.

    Parameters
    ----------
    parents : int array [J]
        Parent of each joint (-1 for the root, index 0), parents first.
    infos : list of NameInfo
        Each joint's name as read by :func:`~sketchanim.storage.mapping_names.parse_name`.
    pos : float array [F, J, 3]
        World positions over a sample of the take (bone lengths are their medians).
    rest : float array [J, 3]
        Rest pose world positions (for the sides).
    """
    n = len(parents)
    keep = np.array([_keeps(i) for i in infos])
    keep[0] = True
    # A joint counts only when every ancestor counts: a finger's child is a finger.
    for j in range(1, n):
        keep[j] = keep[j] and keep[parents[j]]
    edge = np.zeros(n)
    for j in range(1, n):
        edge[j] = float(np.median(np.linalg.norm(pos[:, j] - pos[:, parents[j]], axis=-1)))
    children: dict[int, list[int]] = {j: [] for j in range(n) if keep[j]}
    for j in range(1, n):
        if keep[j]:
            children[int(parents[j])].append(j)
    alive = set(children)

    def leaves() -> list[int]:
        return [j for j in alive if not any(c in alive for c in children[j])]

    def terminal(leaf: int) -> tuple[float, list[int]]:
        """Length and joints of the branch from ``leaf`` up to the nearest split."""
        length, branch, j = 0.0, [], leaf
        while j != 0:
            p = int(parents[j])
            branch.append(j)
            length += edge[j]
            if sum(1 for c in children[p] if c in alive) > 1:
                break
            j = p
        return length, branch

    ls = leaves()
    if len(ls) < 5:
        return None
    while len(ls) > 5:
        _, cut = min((terminal(leaf) for leaf in ls), key=lambda t: (t[0], t[1][0]))
        alive.difference_update(cut)
        ls = leaves()
    kids = {j: [c for c in children[j] if c in alive] for j in alive}
    node = 0
    while len(kids[node]) == 1:
        node = kids[node][0]

    def under(j: int) -> list[int]:
        out, stack = [], [j]
        while stack:
            k = stack.pop()
            if not kids[k]:
                out.append(k)
            stack.extend(kids[k])
        return out

    groups = [under(c) for c in kids[node]]
    sizes = sorted(len(g) for g in groups)
    if sizes == [1, 1, 3]:
        legs = [g[0] for g in groups if len(g) == 1]
    elif sizes == [2, 3]:
        legs = next(g for g in groups if len(g) == 2)
    else:
        return None
    top = next(g for g in groups if len(g) == 3)
    anc = _Ancestry(parents)
    pelvis = anc.lca(legs[0], legs[1])
    common = anc.lca(anc.lca(top[0], top[1]), top[2])
    arc = anc.arc(edge)
    reach = {leaf: arc[leaf] - arc[common] for leaf in top}
    # The arms are the two chains most alike in length; the head is the third.
    pairs = [(top[a], top[b], top[3 - a - b]) for a, b in ((0, 1), (0, 2), (1, 2))]
    a0, a1, head_leaf = min(pairs, key=lambda p: abs(reach[p[0]] - reach[p[1]]) / max(reach[p[0]], reach[p[1]], 1e-12))
    # Two arms of one length and a shorter head chain, two legs of one length: a sword in one
    # hand or a tail makes no humanoid that the shape alone could settle.
    if not (_alike(reach[a0], reach[a1]) and reach[head_leaf] < 0.8 * min(reach[a0], reach[a1])):
        return None
    if not _alike(arc[legs[0]] - arc[pelvis], arc[legs[1]] - arc[pelvis]):
        return None
    branch = anc.lca(a0, a1)
    if not anc.is_ancestor(pelvis, branch) or not anc.is_ancestor(branch, head_leaf):
        return None
    head = head_leaf
    p = int(parents[head_leaf])
    if infos[head_leaf].skip and p != branch and not infos[p].skip:
        head = p  # a head tip above a head joint ("HeadTop_End" above "Head")
    limbs, chains = {}, {}
    for kind, ends, root in (("leg", legs, pelvis), ("arm", (a0, a1), branch)):
        found = []
        for leaf in ends:
            chain = anc.path_down(root, leaf)[1:]
            triple = _long_bones([root] + chain, pos)
            if triple is None:
                return None
            found.append((leaf, chain, triple))
        sides = _sides(found, infos, rest, pelvis, head, legs)
        for (leaf, chain, triple), side in zip(found, sides):
            limbs[f"{side}_{kind}"] = triple
            chains[f"{side}_{kind}"] = tuple(chain)
    return Topology(int(pelvis), int(branch), int(head), limbs, chains)


def _alike(a: float, b: float) -> bool:
    """Two chain lengths within 25 % of the longer."""
    return abs(a - b) <= 0.25 * max(a, b, 1e-12)


def _long_bones(path: list[int], pos: np.ndarray) -> tuple[int, int, int] | None:
    """(top, middle, end) on ``path`` (from its branch joint down): the two long bones in a row.

    Joints at the place of the one before them are merged into it (the deeper one stays: it
    turns the bone that follows); the branch joint itself is never the top.
    """
    total = sum(float(np.median(np.linalg.norm(pos[:, b] - pos[:, a], axis=-1))) for a, b in zip(path, path[1:]))
    nodes = [path[0]]
    for j in path[1:]:
        d = float(np.median(np.linalg.norm(pos[:, j] - pos[:, nodes[-1]], axis=-1)))
        if d < 0.01 * total and len(nodes) > 1:
            nodes[-1] = j
        else:
            nodes.append(j)
    e = [float(np.median(np.linalg.norm(pos[:, b] - pos[:, a], axis=-1))) for a, b in zip(nodes, nodes[1:])]
    best = None
    for m in range(2, len(nodes) - 1):
        lo, hi = sorted((e[m - 1], e[m]))
        if lo <= 0 or hi > 2.0 * lo:
            continue
        if best is None or lo > best[0]:
            best = (lo, m)
    if best is None:
        return None
    m = best[1]
    return int(nodes[m - 1]), int(nodes[m]), int(nodes[m + 1])


def _sides(found, infos, rest, pelvis, head, legs) -> tuple[str, str]:
    """``("l", "r")`` or ``("r", "l")`` for a pair of limbs: by name tokens, else by the rest pose."""
    named = []
    for _, chain, _ in found:
        votes = [infos[j].side for j in chain if infos[j].side]
        named.append(max(set(votes), key=votes.count) if votes else "")
    if set(named) == {"l", "r"}:
        return tuple(named)
    up = rest[head] - rest[pelvis]
    up = up / max(np.linalg.norm(up), 1e-12)
    # Where the toes point: the legs' extremities off the up axis, their sideways parts
    # cancelling between the two legs; too little of it (no toes) says nothing.
    fwd = np.zeros(3)
    size = 0.0
    for leaf in legs:
        v = rest[leaf] - rest[pelvis]
        fwd += v - np.dot(v, up) * up
        size += float(np.linalg.norm(v))
    if np.linalg.norm(fwd) < 0.05 * size:
        fwd = np.array([0.0, 0.0, 1.0]) if abs(up[1]) >= abs(up[2]) else np.array([0.0, -1.0, 0.0])
    left = np.cross(up, fwd)
    s = [float(np.dot(rest[triple[1]] - rest[pelvis], left)) for _, _, triple in found]
    return ("l", "r") if s[0] >= s[1] else ("r", "l")


class _Ancestry:
    def __init__(self, parents: np.ndarray):
        self.parents = parents

    def ancestors(self, j: int) -> list[int]:
        out = [j]
        while self.parents[out[-1]] >= 0:
            out.append(int(self.parents[out[-1]]))
        return out

    def is_ancestor(self, a: int, j: int) -> bool:
        return a in self.ancestors(j)

    def lca(self, i: int, j: int) -> int:
        anc = set(self.ancestors(i))
        return next(k for k in self.ancestors(j) if k in anc)

    def path_down(self, top: int, bottom: int) -> list[int]:
        out = [bottom]
        while out[-1] != top:
            out.append(int(self.parents[out[-1]]))
        return out[::-1]

    def arc(self, edge: np.ndarray) -> np.ndarray:
        a = np.zeros(len(self.parents))
        for j in range(1, len(self.parents)):
            a[j] = a[self.parents[j]] + edge[j]
        return a
