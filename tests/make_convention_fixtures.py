"""Write the skeleton-convention fixtures ``tests/data/synthetic/conventions/*.bvh`` and
``expected.json`` (run ``python tests/make_convention_fixtures.py``; the output is deterministic).

Every fixture is the same body (centimetres, Y up, facing +Z, its left on +X) under one rig's
joint names and hierarchy: 12 frames in which the elbows and knees bend from 0 to 60 degrees while
the root walks forward. ``expected.json`` holds, per fixture, the source joint each canonical
limb joint, the pelvis and the head must map to, and their world positions per frame in metres
(this script's own forward kinematics, independent of the project's reader).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).parent / "data" / "synthetic" / "conventions"
N_FRAMES = 12

# Body landmarks, centimetres: (x, y, z), Y up, facing +Z, the character's left on +X.
P = {
    "floor": (0, 0, 0), "pelvis": (0, 95, 0), "collar": (0, 140, 0), "neckbase": (0, 146, 0),
    "neck": (0, 150, 1), "head": (0, 158, 2), "headtop": (0, 176, 1),
}
for _s, _x in (("l", 1), ("r", -1)):
    P.update({
        f"hip_{_s}": (9 * _x, 92, 0), f"knee_{_s}": (9 * _x, 50, 1), f"ankle_{_s}": (9 * _x, 8, 0),
        f"toe_{_s}": (9 * _x, 1, 12), f"toetip_{_s}": (9 * _x, 1, 18),
        f"clav_{_s}": (3 * _x, 140, 0), f"shoulder_{_s}": (18 * _x, 142, 0), f"elbow_{_s}": (46 * _x, 142, 0),
        f"wrist_{_s}": (72 * _x, 142, 0), f"knuckle_{_s}": (80 * _x, 142, 0), f"fingertip_{_s}": (89 * _x, 142, 0),
        f"thumb_{_s}": (75 * _x, 141, 4), f"uparm_mid_{_s}": (32 * _x, 142, 0), f"forearm_mid_{_s}": (59 * _x, 142, 0),
        f"thigh_mid_{_s}": (9 * _x, 71, 0),
    })


def spine(k: int, n: int, top: float = 140.0) -> tuple:
    """The k-th of n spine joints (k from 1) evenly between the pelvis and ``top`` (cm)."""
    return (0, 95 + (top - 95) * k / (n + 1), 0)


def limbs(name, parent_arm, parent_leg, arm=("clav", "shoulder", "elbow", "wrist"), leg=("hip", "knee", "ankle", "toe"),
          extra=()):
    """Joints of both sides: ``name(side, part)`` gives each joint name (None: no such joint)."""
    out = []
    for s in ("l", "r"):
        for parts, parent in ((arm, parent_arm), (leg, parent_leg)):
            prev = parent
            for part in parts:
                n = name(s, part)
                if n is None:
                    continue
                out.append((n, prev, P[f"{part}_{s}"]))
                prev = n
        for n, par, at in extra:
            out.append((n.format(s=s, S=s.upper(), Side="Left" if s == "l" else "Right"),
                        par.format(s=s, S=s.upper(), Side="Left" if s == "l" else "Right"), P[f"{at}_{s}"]))
    return out


def _side(s, left, right):
    return left if s == "l" else right


def conventions() -> dict:
    """name -> (joints [(name, parent, position cm)], roles {canonical: source joint})."""
    c = {}

    def roles(**kw):
        return kw

    def std(names):  # canonical limb roles from a side-aware naming function
        r = {}
        for s in ("l", "r"):
            for canon, part in (("shoulder", "shoulder"), ("elbow", "elbow"), ("hand", "wrist"),
                                ("hip", "hip"), ("knee", "knee"), ("foot", "ankle")):
                r[f"{s}_{canon}"] = names(s, part)
        return r

    # Compound segment names: joints named after the two segments they join; no neck; the head
    # joint's name is compound too ("chest_head", "head_end").
    for variant, head_name in (("compound_segments", "chest_head"), ("compound_head_end", "head_end")):
        seg = {"clav": "chest_clavicle", "shoulder": "clavicle_upperarm", "elbow": "upperarm_forearm",
               "wrist": "forearm_hand", "knuckle": "hand_fingers", "hip": "pelvis_thigh", "knee": "thigh_shin",
               "ankle": "shin_foot", "toe": "foot_toes"}

        def nm(s, part, seg=seg):
            return f"{seg[part]}_{s}"
        j = [("pelvis", None, P["pelvis"]), ("pelvis_spine", "pelvis", spine(1, 3)), ("spine_chest", "pelvis_spine", spine(2, 3)),
             (head_name, "spine_chest", P["head"])]
        j += limbs(nm, "spine_chest", "pelvis", arm=("clav", "shoulder", "elbow", "wrist", "knuckle"))
        c[variant] = (j, {**std(nm), "pelvis": "pelvis", "head": head_name})

    # Compound trunk and head names, limbs named as usual.
    def cpn(s, p):
        return {"clav": "clavicle_{s}", "shoulder": "upperarm_{s}", "elbow": "lowerarm_{s}", "wrist": "hand_{s}",
                "hip": "thigh_{s}", "knee": "calf_{s}", "ankle": "foot_{s}", "toe": "ball_{s}"}[p].format(s=s)
    j = [("pelvis", None, P["pelvis"]), ("pelvis_spine", "pelvis", spine(1, 3)), ("spine_chest", "pelvis_spine", spine(2, 3)),
         ("head_end", "spine_chest", P["head"])]
    j += limbs(cpn, "spine_chest", "pelvis")
    c["compound_trunk"] = (j, {**std(cpn), "pelvis": "pelvis", "head": "head_end"})

    # Anonymous bones (numbered, no side tokens): sides from the rest pose alone.
    counter = iter(range(1000))
    anon = {}

    def an(s, part):
        key = (s, part)
        if key not in anon:
            anon[key] = f"bone{next(counter):03d}"
        return anon[key]
    j = [("bone_root", None, P["pelvis"]), ("bone_a", "bone_root", spine(1, 2)), ("bone_b", "bone_a", spine(2, 2)),
         ("bone_c", "bone_b", P["neckbase"]), ("bone_d", "bone_c", P["head"])]
    j += limbs(an, "bone_b", "bone_root")
    c["anonymous"] = (j, {**std(an), "pelvis": "bone_root", "head": "bone_d", "neck": "bone_c"})

    def lr(s, part, table):
        return table[part].format(Side=_side(s, "Left", "Right"), S=s.upper(), s=s)

    generic = {"clav": "{Side}Collar", "shoulder": "{Side}Shoulder", "elbow": "{Side}Elbow", "wrist": "{Side}Wrist",
               "hip": "{Side}Hip", "knee": "{Side}Knee", "ankle": "{Side}Ankle", "toe": "{Side}Toe"}

    def gn(s, p):
        return lr(s, p, generic)
    # A "Root" on the floor above the hips; a "RootJoint" that is the hips.
    j = [("Root", None, P["floor"]), ("Hips", "Root", P["pelvis"]), ("Spine", "Hips", spine(1, 2)),
         ("Chest", "Spine", spine(2, 2)), ("Neck", "Chest", P["neckbase"]), ("Head", "Neck", P["head"])]
    j += limbs(gn, "Chest", "Hips")
    c["root_on_floor"] = (j, {**std(gn), "pelvis": "Hips", "head": "Head", "neck": "Neck"})
    # No clavicle joints: the shoulders hang from a chest joint at their height.
    j = [("RootJoint", None, P["pelvis"]), ("Spine", "RootJoint", spine(1, 2)), ("Chest", "Spine", P["collar"]),
         ("Neck", "Chest", P["neckbase"]), ("Head", "Neck", P["head"])]
    j += limbs(gn, "Chest", "RootJoint", arm=("shoulder", "elbow", "wrist"))
    c["rootjoint"] = (j, {**std(gn), "pelvis": "RootJoint", "head": "Head", "neck": "Neck"})
    # No neck; one spine joint; many spine joints.
    j = [("Hips", None, P["pelvis"]), ("Spine", "Hips", spine(1, 2)), ("Chest", "Spine", spine(2, 2)),
         ("Head", "Chest", P["head"])]
    j += limbs(gn, "Chest", "Hips")
    c["no_neck"] = (j, {**std(gn), "pelvis": "Hips", "head": "Head"})
    j = [("Hips", None, P["pelvis"]), ("Spine", "Hips", spine(1, 1)), ("Neck", "Spine", P["neckbase"]),
         ("Head", "Neck", P["head"])]
    j += limbs(gn, "Spine", "Hips")
    c["one_spine"] = (j, {**std(gn), "pelvis": "Hips", "head": "Head", "neck": "Neck"})
    j = [("Hips", None, P["pelvis"])] + [(f"Spine{k}", "Hips" if k == 1 else f"Spine{k - 1}", spine(k, 6)) for k in range(1, 7)]
    j += [("Neck", "Spine6", P["neckbase"]), ("Head", "Neck", P["head"])]
    j += limbs(gn, "Spine6", "Hips")
    c["many_spine"] = (j, {**std(gn), "pelvis": "Hips", "head": "Head", "neck": "Neck"})

    # Mixamo.
    mx = {"clav": "mixamorig:{Side}Shoulder", "shoulder": "mixamorig:{Side}Arm", "elbow": "mixamorig:{Side}ForeArm",
          "wrist": "mixamorig:{Side}Hand", "knuckle": "mixamorig:{Side}HandMiddle1", "fingertip": "mixamorig:{Side}HandMiddle2",
          "hip": "mixamorig:{Side}UpLeg", "knee": "mixamorig:{Side}Leg", "ankle": "mixamorig:{Side}Foot",
          "toe": "mixamorig:{Side}ToeBase", "toetip": "mixamorig:{Side}Toe_End"}

    def mxn(s, p):
        return lr(s, p, mx)
    j = [("mixamorig:Hips", None, P["pelvis"]), ("mixamorig:Spine", "mixamorig:Hips", spine(1, 3)),
         ("mixamorig:Spine1", "mixamorig:Spine", spine(2, 3)), ("mixamorig:Spine2", "mixamorig:Spine1", spine(3, 3)),
         ("mixamorig:Neck", "mixamorig:Spine2", P["neckbase"]), ("mixamorig:Head", "mixamorig:Neck", P["head"]),
         ("mixamorig:HeadTop_End", "mixamorig:Head", P["headtop"])]
    j += limbs(mxn, "mixamorig:Spine2", "mixamorig:Hips", arm=("clav", "shoulder", "elbow", "wrist", "knuckle", "fingertip"),
               leg=("hip", "knee", "ankle", "toe", "toetip"),
               extra=(("mixamorig:{Side}HandThumb1", "mixamorig:{Side}Hand", "thumb"),))
    c["mixamo"] = (j, {**std(mxn), "pelvis": "mixamorig:Hips", "head": "mixamorig:Head", "neck": "mixamorig:Neck"})

    # Rokoko (Newton skeleton).
    rk = {"clav": "{Side}Shoulder", "shoulder": "{Side}Arm", "elbow": "{Side}ForeArm", "wrist": "{Side}Hand",
          "knuckle": "{Side}Finger3Proximal", "fingertip": "{Side}Finger3Tip", "hip": "{Side}Thigh", "knee": "{Side}Shin",
          "ankle": "{Side}Foot", "toe": "{Side}Toe", "toetip": "{Side}ToeEnd"}

    def rkn(s, p):
        return lr(s, p, rk)
    j = [("Hips", None, P["pelvis"])] + [(f"Spine{k}", "Hips" if k == 1 else f"Spine{k - 1}", spine(k, 4)) for k in range(1, 5)]
    j += [("Neck", "Spine4", P["neckbase"]), ("Head", "Neck", P["head"]), ("HeadEnd", "Head", P["headtop"])]
    j += limbs(rkn, "Spine4", "Hips", arm=("clav", "shoulder", "elbow", "wrist", "knuckle", "fingertip"),
               leg=("hip", "knee", "ankle", "toe", "toetip"),
               extra=(("{Side}Finger1Metacarpal", "{Side}Hand", "thumb"),))
    c["rokoko"] = (j, {**std(rkn), "pelvis": "Hips", "head": "Head", "neck": "Neck"})

    # Unreal (UE4/UE5 mannequin): root on the floor, ik bones, twist bones as leaves.
    ue = {"clav": "clavicle_{s}", "shoulder": "upperarm_{s}", "elbow": "lowerarm_{s}", "wrist": "hand_{s}",
          "knuckle": "middle_01_{s}", "fingertip": "middle_02_{s}", "hip": "thigh_{s}", "knee": "calf_{s}",
          "ankle": "foot_{s}", "toe": "ball_{s}"}

    def uen(s, p):
        return lr(s, p, ue)
    j = [("root", None, P["floor"]), ("pelvis", "root", P["pelvis"])]
    j += [(f"spine_0{k}", "pelvis" if k == 1 else f"spine_0{k - 1}", spine(k, 5)) for k in range(1, 6)]
    j += [("neck_01", "spine_05", P["neckbase"]), ("neck_02", "neck_01", P["neck"]), ("head", "neck_02", P["head"]),
          ("ik_foot_root", "root", P["floor"]), ("ik_hand_root", "root", P["floor"])]
    j += limbs(uen, "spine_05", "pelvis", arm=("clav", "shoulder", "elbow", "wrist", "knuckle", "fingertip"),
               extra=(("upperarm_twist_01_{s}", "upperarm_{s}", "uparm_mid"), ("lowerarm_twist_01_{s}", "lowerarm_{s}", "forearm_mid"),
                      ("thigh_twist_01_{s}", "thigh_{s}", "thigh_mid"), ("thumb_01_{s}", "hand_{s}", "thumb"),
                      ("ik_foot_{s}", "ik_foot_root", "ankle")))
    c["unreal"] = (j, {**std(uen), "pelvis": "pelvis", "head": "head"})

    # Unity Humanoid (HumanBodyBones).
    un = {"clav": "{Side}Shoulder", "shoulder": "{Side}UpperArm", "elbow": "{Side}LowerArm", "wrist": "{Side}Hand",
          "knuckle": "{Side}MiddleProximal", "hip": "{Side}UpperLeg", "knee": "{Side}LowerLeg", "ankle": "{Side}Foot",
          "toe": "{Side}Toes"}

    def unn(s, p):
        return lr(s, p, un)
    j = [("Hips", None, P["pelvis"]), ("Spine", "Hips", spine(1, 3)), ("Chest", "Spine", spine(2, 3)),
         ("UpperChest", "Chest", spine(3, 3)), ("Neck", "UpperChest", P["neckbase"]), ("Head", "Neck", P["head"])]
    j += limbs(unn, "UpperChest", "Hips", arm=("clav", "shoulder", "elbow", "wrist", "knuckle"))
    c["unity_humanoid"] = (j, {**std(unn), "pelvis": "Hips", "head": "Head", "neck": "Neck"})

    # MotionBuilder / HumanIK.
    hk = {"clav": "{Side}Shoulder", "shoulder": "{Side}Arm", "elbow": "{Side}ForeArm", "wrist": "{Side}Hand",
          "knuckle": "{Side}HandMiddle1", "hip": "{Side}UpLeg", "knee": "{Side}Leg", "ankle": "{Side}Foot", "toe": "{Side}ToeBase"}

    def hkn(s, p):
        return lr(s, p, hk)
    j = [("Hips", None, P["pelvis"]), ("Spine", "Hips", spine(1, 3)), ("Spine1", "Spine", spine(2, 3)),
         ("Spine2", "Spine1", spine(3, 3)), ("Neck", "Spine2", P["neckbase"]), ("Head", "Neck", P["head"])]
    j += limbs(hkn, "Spine2", "Hips", arm=("clav", "shoulder", "elbow", "wrist", "knuckle"))
    c["humanik"] = (j, {**std(hkn), "pelvis": "Hips", "head": "Head", "neck": "Neck"})

    # 3ds Max Biped: the thighs hang from the first spine joint, the clavicles from the neck.
    bp = {"clav": "Bip01 {S} Clavicle", "shoulder": "Bip01 {S} UpperArm", "elbow": "Bip01 {S} Forearm",
          "wrist": "Bip01 {S} Hand", "knuckle": "Bip01 {S} Finger2", "fingertip": "Bip01 {S} Finger2Nub",
          "hip": "Bip01 {S} Thigh", "knee": "Bip01 {S} Calf", "ankle": "Bip01 {S} Foot", "toe": "Bip01 {S} Toe0",
          "toetip": "Bip01 {S} Toe0Nub"}

    def bpn(s, p):
        return lr(s, p, bp)
    j = [("Bip01", None, P["pelvis"]), ("Bip01 Pelvis", "Bip01", P["pelvis"]), ("Bip01 Spine", "Bip01 Pelvis", spine(1, 3)),
         ("Bip01 Spine1", "Bip01 Spine", spine(2, 3)), ("Bip01 Spine2", "Bip01 Spine1", spine(3, 3)),
         ("Bip01 Neck", "Bip01 Spine2", P["collar"]), ("Bip01 Head", "Bip01 Neck", P["head"]),
         ("Bip01 HeadNub", "Bip01 Head", P["headtop"])]
    j += limbs(bpn, "Bip01 Neck", "Bip01 Spine", arm=("clav", "shoulder", "elbow", "wrist", "knuckle", "fingertip"),
               leg=("hip", "knee", "ankle", "toe", "toetip"))
    # Its neck joint sits where the clavicles start: the collar (the neck is placed above it).
    c["biped"] = (j, {**std(bpn), "pelvis": "Bip01 Spine", "head": "Bip01 Head", "collar": "Bip01 Neck"})

    # Daz (Genesis): twist joints inline on the limbs.
    dz = {"clav": "{s}Collar", "shoulder": "{s}ShldrBend", "uparm_mid": "{s}ShldrTwist", "elbow": "{s}ForearmBend",
          "forearm_mid": "{s}ForearmTwist", "wrist": "{s}Hand", "knuckle": "{s}Mid1", "hip": "{s}ThighBend",
          "thigh_mid": "{s}ThighTwist", "knee": "{s}Shin", "ankle": "{s}Foot", "toe": "{s}Toe"}

    def dzn(s, p):
        return lr(s, p, dz)
    j = [("hip", None, P["pelvis"]), ("pelvis", "hip", P["pelvis"]), ("abdomenLower", "hip", spine(1, 4)),
         ("abdomenUpper", "abdomenLower", spine(2, 4)), ("chestLower", "abdomenUpper", spine(3, 4)),
         ("chestUpper", "chestLower", spine(4, 4)), ("neckLower", "chestUpper", P["neckbase"]),
         ("neckUpper", "neckLower", P["neck"]), ("head", "neckUpper", P["head"])]
    j += limbs(dzn, "chestUpper", "pelvis", arm=("clav", "shoulder", "uparm_mid", "elbow", "forearm_mid", "wrist", "knuckle"),
               leg=("hip", "thigh_mid", "knee", "ankle", "toe"))
    c["daz"] = (j, {**std(dzn), "pelvis": "pelvis", "head": "head"})

    # SMPL: ankle and foot, wrist and hand.
    sm = {"clav": "{S}_Collar", "shoulder": "{S}_Shoulder", "elbow": "{S}_Elbow", "wrist": "{S}_Wrist", "knuckle": "{S}_Hand",
          "hip": "{S}_Hip", "knee": "{S}_Knee", "ankle": "{S}_Ankle", "toe": "{S}_Foot"}

    def smn(s, p):
        return lr(s, p, sm)
    j = [("Pelvis", None, P["pelvis"]), ("Spine1", "Pelvis", spine(1, 3)), ("Spine2", "Spine1", spine(2, 3)),
         ("Spine3", "Spine2", spine(3, 3)), ("Neck", "Spine3", P["neckbase"]), ("Head", "Neck", P["head"])]
    j += limbs(smn, "Spine3", "Pelvis", arm=("clav", "shoulder", "elbow", "wrist", "knuckle"))
    c["smpl"] = (j, {**std(smn), "pelvis": "Pelvis", "head": "Head", "neck": "Neck"})

    # Kinect v2: the shoulder joint hangs from SpineShoulder (no clavicle joint).
    kn = {"shoulder": "Shoulder{Side}", "elbow": "Elbow{Side}", "wrist": "Wrist{Side}", "knuckle": "Hand{Side}",
          "fingertip": "HandTip{Side}", "hip": "Hip{Side}", "knee": "Knee{Side}", "ankle": "Ankle{Side}", "toe": "Foot{Side}"}

    def knn(s, p):
        return lr(s, p, kn)
    j = [("SpineBase", None, P["pelvis"]), ("SpineMid", "SpineBase", spine(1, 1, 138)), ("SpineShoulder", "SpineMid", P["collar"]),
         ("Neck", "SpineShoulder", P["neckbase"]), ("Head", "Neck", P["head"])]
    j += limbs(knn, "SpineShoulder", "SpineBase", arm=("shoulder", "elbow", "wrist", "knuckle", "fingertip"),
               extra=(("Thumb{Side}", "Hand{Side}", "thumb"),))
    c["kinect"] = (j, {**std(knn), "pelvis": "SpineBase", "head": "Head", "neck": "Neck"})
    return c


def _rot(axis: str, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def motion(joints, roles):
    """Per frame: root position, and per joint (axis, degrees) of its one rotation."""
    bends = {}
    for s in ("l", "r"):
        bends[roles[f"{s}_elbow"]] = ("Y", -1.0 if s == "l" else 1.0)  # forearms swing forward (+Z)
        bends[roles[f"{s}_knee"]] = ("X", 1.0)  # shins swing back (-Z)
    frames = []
    for f in range(N_FRAMES):
        t = f / (N_FRAMES - 1)
        root = np.array(joints[0][2], dtype=float) + [0.0, 0.0, 20.0 * t]
        rot = {name: (axis, sign * 60.0 * t) for name, (axis, sign) in bends.items()}
        frames.append((root, rot))
    return frames


def forward(joints, frame) -> np.ndarray:
    """World positions [J, 3] (cm) of one frame: rotation of a joint turns its children's offsets."""
    names = [n for n, _, _ in joints]
    root, rot = frame
    R, X = {}, {}
    for n, parent, at in joints:
        local = _rot(*rot[n]) if n in rot else np.eye(3)
        if parent is None:
            R[n], X[n] = local, root
        else:
            off = np.array(at, float) - np.array(dict((a, b) for a, _, b in joints)[parent], float)
            X[n] = X[parent] + R[parent] @ off
            R[n] = R[parent] @ local
    return np.array([X[n] for n in names])


def write_bvh(path: Path, joints, frames) -> None:
    children = {}
    for n, parent, _ in joints:
        children.setdefault(parent, []).append(n)
    at = {n: np.array(a, float) for n, _, a in joints}
    par = {n: p for n, p, _ in joints}
    lines, order = ["HIERARCHY"], []

    def emit(n, depth):
        ind = "  " * depth
        off = at[n] if par[n] is None else at[n] - at[par[n]]
        lines.append(f"{ind}{'ROOT' if par[n] is None else 'JOINT'} {n}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {off[0]:.4f} {off[1]:.4f} {off[2]:.4f}")
        ch = "Xposition Yposition Zposition Zrotation Xrotation Yrotation" if par[n] is None else "Zrotation Xrotation Yrotation"
        lines.append(f"{ind}  CHANNELS {6 if par[n] is None else 3} {ch}")
        order.append(n)
        kids = children.get(n, [])
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            lines.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET 0.0000 3.0000 0.0000", f"{ind}  }}"])
        lines.append(f"{ind}}}")

    emit(joints[0][0], 0)
    lines += ["MOTION", f"Frames: {len(frames)}", "Frame Time: 0.0333333"]
    for root, rot in frames:
        vals = []
        for n in order:
            if par[n] is None:
                vals += [root[0], root[1], root[2]]
            deg = {"Z": 0.0, "X": 0.0, "Y": 0.0}
            if n in rot:
                deg[rot[n][0]] = rot[n][1]
            vals += [deg["Z"], deg["X"], deg["Y"]]
        lines.append(" ".join(f"{v:.5f}" for v in vals))
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    expected = {}
    for name, (joints, roles) in conventions().items():
        frames = motion(joints, roles)
        write_bvh(OUT / f"{name}.bvh", joints, frames)
        names = [n for n, _, _ in joints]
        world = np.array([forward(joints, fr) for fr in frames]) * 0.01  # metres
        expected[name] = {
            "mapping": roles,
            "positions": {canon: np.round(world[:, names.index(src)], 6).tolist() for canon, src in roles.items()},
        }
    (OUT / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
