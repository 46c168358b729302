"""Joint names read as labels: a side (the character's own left or right) and a body word, with
the prefixes, separators and glued forms of the common exporters folded away."""

from __future__ import annotations

import re
from dataclasses import dataclass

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
