"""What a failed mapping shows its user: the file's joint tree and a mapping file to start from."""

from __future__ import annotations

import json

from sketchanim.core.skeleton import CANONICAL_NAMES

# The value a mapping template gives a canonical joint that was not found.
UNASSIGNED = "?"
TREE_LIMIT = 40


def joint_tree(names, parents, skipped=None, limit: int = TREE_LIMIT) -> list[str]:
    """The hierarchy as indented lines, one joint a line.

    Past ``limit`` joints, the joints below a skipped bone (fingers, toes, face: ``skipped[j]``)
    are folded into their first one (``"LeftHandIndex1 (+11 below)"``), and what is still past
    ``limit`` lines ends in one ``"... N more joints"`` line.
    """
    n = len(names)
    children: dict[int, list[int]] = {j: [] for j in range(n)}
    for j in range(1, n):
        children[int(parents[j])].append(j)
    fold = n > limit and skipped is not None
    lines: list[str] = []

    def below(j: int) -> int:
        return sum(1 + below(c) for c in children[j])

    stack = [(0, 0)]
    while stack:
        j, depth = stack.pop()
        if fold and skipped[j]:
            k = below(j)
            lines.append("  " * depth + names[j] + (f" (+{k} below)" if k else ""))
            continue
        lines.append("  " * depth + names[j])
        stack.extend((c, depth + 1) for c in reversed(children[j]))
    if len(lines) > limit:
        rest = len(lines) - limit
        lines = lines[:limit] + [f"... {rest} more joint{'s' if rest != 1 else ''}"]
    return lines


def template(found: dict) -> dict:
    """A mapping file ``{canonical: source joint}``: ``found`` filled in, the others :data:`UNASSIGNED`."""
    return {n: found.get(n, UNASSIGNED) for n in CANONICAL_NAMES}


def help_text(tree: list[str], tmpl: dict, n_joints: int) -> str:
    """The lines after a mapping failure's first: joints, template, and how to pass it."""
    out = [f"joints of the file ({n_joints}):"]
    out += ["  " + line for line in tree]
    out.append(f'a mapping file to start from (replace each "{UNASSIGNED}" with a joint name from the list; '
               "a joint left out is found as without the file):")
    out += ["  " + line for line in json.dumps(tmpl, indent=1).splitlines()]
    out.append("save it as M.json and pass it with --mapping M.json (sketchanim import PATH... --mapping M.json, "
               "sketchanim inspect FILE --mapping M.json)")
    return "\n".join(out)
