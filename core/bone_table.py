"""The bone table of the matcher: every bone compared, its joints and its importance weight.

Kept apart from :mod:`.match` so that the generator of the unrolled kernels
(:mod:`sketchanim.core.match._kernelgen`) reads the same table without importing the kernels.
"""

from __future__ import annotations

# The bone table: every bone compared, its joints and its importance weight (paper, Fig. 9).
# Limb bones ("{s}" = l / r) are expanded into a left and a right slot.
# Weights: the paper's priorities (limb lines and limbs first); the variants measured against
# them with bench/robustness.py are in bench/README.md ("The matcher's constants").
BONE_KINDS: tuple[tuple[str, str, str, str, float], ...] = (
    # kind,        group,    from,           to,            weight
    ("spine",      "centre", "pelvis",       "collar",      1.0),
    ("neck_head",  "centre", "collar",       "head",        0.5),
    ("upper_arm",  "arm",    "{s}_shoulder", "{s}_elbow",   1.0),
    ("lower_arm",  "arm",    "{s}_elbow",    "{s}_hand",    1.0),
    ("arm_line",   "arm",    "{s}_shoulder", "{s}_hand",    1.0),
    ("shoulder",   "arm",    "collar",       "{s}_shoulder", 0.5),
    ("thigh",      "leg",    "{s}_hip",      "{s}_knee",    1.0),
    ("shin",       "leg",    "{s}_knee",     "{s}_foot",    1.0),
    ("leg_line",   "leg",    "{s}_hip",      "{s}_foot",    1.0),
    ("hip",        "leg",    "pelvis",       "{s}_hip",     0.5),
)


def expand_bones():
    """``(slots, n_centre, n_limb)``: the table with limb kinds expanded to left and right slots
    (centre bones, then the left and right arm bones, then the left and right leg bones)."""
    centre = [k for k in BONE_KINDS if k[1] == "centre"]
    arms = [k for k in BONE_KINDS if k[1] == "arm"]
    legs = [k for k in BONE_KINDS if k[1] == "leg"]
    if len(arms) != len(legs):
        raise AssertionError("the kernel pairs arm and leg slots: keep as many arm as leg bones")
    slots = []
    for kind, _, a, b, w in centre:
        slots.append((kind, a, b, w))
    for group in (arms, legs):
        for s in ("l", "r"):
            for kind, _, a, b, w in group:
                slots.append((f"{s}_{kind}", a.format(s=s), b.format(s=s), w))
    return tuple(slots), len(centre), len(arms)


BONE_SLOTS, N_CENTRE, N_LIMB = expand_bones()
