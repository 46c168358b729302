"""Reading an Acclaim ASF skeleton file (and the bounded text reading shared with the AMC
reader)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._numscan import TextLimitError, read_bounded
from .asfamc_document import _ALL_DOFS, _ROT_DOFS, _TRANS_DOFS, AsfAmcError, AsfSkeleton

MAX_BONES = 10_000
"""Real skeletons have a few hundred bones at most; more is refused (memory and time bound)."""
# An AMC line holds one bone's values (under 200 bytes in every file met), an ASF line one
# keyword's; 1 MiB is far beyond any, and keeps a hostile one-line file out of memory.
MAX_LINE_BYTES = 1 << 20
# The largest CMU AMC is 4 MB; 256 MiB is hours of capture (reading holds a few times that).
MAX_FILE_BYTES = 256 << 20


# ---------------------------------------------------------------------------------------------
# ASF


def _read_lines(path: Path) -> list[str]:
    return _read_text(path).splitlines()


def _read_text(path: Path) -> str:
    try:
        raw = read_bounded(path, max_bytes=MAX_FILE_BYTES, max_line_bytes=MAX_LINE_BYTES)
    except TextLimitError as e:  # refused as it is read: a hostile file is never held whole
        raise AsfAmcError(path, e.reason, e.line) from None
    except OSError as e:
        raise AsfAmcError(path, f"cannot read file ({e.strerror or e})") from None
    # latin-1 never fails; names and numbers are ASCII in every file met.
    return raw.decode("latin-1")


def _floats(path, lineno: int, tokens: list[str], n: int, what: str) -> np.ndarray:
    if len(tokens) < n:
        raise AsfAmcError(path, f"{what} needs {n} numbers, got {len(tokens)}", lineno)
    try:
        out = np.array([float(t) for t in tokens[:n]])
    except ValueError:
        raise AsfAmcError(path, f"{what}: not a number in {' '.join(tokens[:n])!r}", lineno) from None
    if not np.all(np.isfinite(out)):
        raise AsfAmcError(path, f"{what}: not a finite number in {' '.join(tokens[:n])!r}", lineno)
    return out


def _axis_order(path, lineno: int, token: str, what: str) -> str:
    o = token.upper()
    if len(o) != 3 or sorted(o) != ["X", "Y", "Z"]:
        raise AsfAmcError(path, f"{what}: axis order must be a permutation of XYZ, got {token!r}", lineno)
    return o


def read_asf(path) -> AsfSkeleton:
    """Read an Acclaim skeleton file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    AsfSkeleton

    Raises
    ------
    AsfAmcError
        Missing ``:bonedata`` or ``:hierarchy``, unknown bones, non-numeric values, unknown
        dof tokens, cycles; the message names the file and line.
    """
    path = Path(path)
    lines = _read_lines(path)
    warnings: list[str] = []
    units: dict = {}
    name = ""
    root = {"order": ("tx", "ty", "tz", "rx", "ry", "rz"), "axis": "XYZ",
            "position": np.zeros(3), "orientation": np.zeros(3)}
    bones: list[dict] = []
    hierarchy: list[tuple[int, list[str]]] = []
    section = None
    seen = set()
    bone = None
    in_limits = False
    for lineno, line in enumerate(lines, 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        tokens = s.split()
        key = tokens[0]
        if key.startswith(":"):
            section = key[1:].lower()
            seen.add(section)
            if section == "name":
                name = " ".join(tokens[1:])
            elif section == "units" and len(tokens) > 1:
                _unit_entry(units, tokens[1:])
            bone = None
            in_limits = False
            continue
        low = key.lower()
        if section == "units":
            _unit_entry(units, tokens)
        elif section == "root":
            if low == "order":
                order = tuple(t.lower() for t in tokens[1:])
                bad = [t for t in order if t not in _ROT_DOFS + _TRANS_DOFS]
                if bad or len(set(order)) != len(order):
                    raise AsfAmcError(path, f"root order: unknown or repeated entries in {' '.join(tokens[1:])!r}", lineno)
                root["order"] = order
            elif low == "axis":
                if len(tokens) < 2:
                    raise AsfAmcError(path, "root axis needs an axis order", lineno)
                root["axis"] = _axis_order(path, lineno, tokens[1], "root axis")
            elif low == "position":
                root["position"] = _floats(path, lineno, tokens[1:], 3, "root position")
            elif low == "orientation":
                root["orientation"] = _floats(path, lineno, tokens[1:], 3, "root orientation")
        elif section == "bonedata":
            if low == "begin":
                if bone is not None:
                    raise AsfAmcError(path, f"'begin' inside an open bone block (bone {bone['name']} lacks 'end')", lineno)
                bone = {"line": lineno, "name": None, "direction": np.zeros(3), "length": 0.0,
                        "axis": np.zeros(3), "axis_order": "XYZ", "dof": ()}
                in_limits = False
                continue
            if low == "end":
                if bone is None:
                    raise AsfAmcError(path, "'end' without 'begin' in :bonedata", lineno)
                if not bone["name"]:
                    raise AsfAmcError(path, "bone without a name", bone["line"])
                if len(bones) == MAX_BONES:
                    raise AsfAmcError(path, f"more than {MAX_BONES} bones: not a skeleton this program reads", lineno)
                bones.append(bone)
                bone = None
                continue
            if bone is None:
                raise AsfAmcError(path, f"{key!r} outside a begin/end block in :bonedata", lineno)
            if low == "limits":
                in_limits = True
            elif in_limits and key.startswith("("):
                pass  # continuation of limits: ignored
            else:
                in_limits = False
                if low == "name":
                    if len(tokens) < 2:
                        raise AsfAmcError(path, "'name' without a name", lineno)
                    bone["name"] = tokens[1]
                elif low == "direction":
                    bone["direction"] = _floats(path, lineno, tokens[1:], 3, f"bone {bone['name']} direction")
                elif low == "length":
                    bone["length"] = float(_floats(path, lineno, tokens[1:], 1, f"bone {bone['name']} length")[0])
                elif low == "axis":
                    bone["axis"] = _floats(path, lineno, tokens[1:], 3, f"bone {bone['name']} axis")
                    if len(tokens) > 4:
                        bone["axis_order"] = _axis_order(path, lineno, tokens[4], f"bone {bone['name']} axis")
                elif low == "dof":
                    dof = tuple(t.lower() for t in tokens[1:])
                    bad = [t for t in dof if t not in _ALL_DOFS]
                    if bad:
                        raise AsfAmcError(path, f"bone {bone['name']}: unknown dof {bad[0]!r}", lineno)
                    if len(set(dof)) != len(dof):
                        raise AsfAmcError(path, f"bone {bone['name']}: repeated dof in {' '.join(tokens[1:])!r}", lineno)
                    bone["dof"] = dof
                # id, bodymass, cofmass and other entries carry nothing we use.
        elif section == "hierarchy":
            if low in ("begin", "end"):
                continue
            hierarchy.append((lineno, tokens))
    if bone is not None:
        raise AsfAmcError(path, "bone block opened here is never closed with 'end'", bone["line"])
    if "bonedata" not in seen:
        raise AsfAmcError(path, "no :bonedata section")
    if "hierarchy" not in seen:
        raise AsfAmcError(path, "no :hierarchy section")
    if not bones:
        raise AsfAmcError(path, "no bones in :bonedata")
    angle = str(units.get("angle", "deg")).lower()
    if angle.startswith("rad"):
        to_deg = np.degrees
        units["angle"] = "rad"
    else:
        if not angle.startswith("deg"):
            warnings.append(f"{path}: unknown angle unit {angle!r}, reading degrees")
        to_deg = lambda a: a  # noqa: E731
        units["angle"] = "deg"

    index = {}
    for b in bones:
        if b["name"] in index or b["name"] == "root":
            raise AsfAmcError(path, f"bone name {b['name']!r} used twice", b["line"])
        index[b["name"]] = len(index)
    parent = {}
    for lineno, tokens in hierarchy:
        p = tokens[0]
        if p != "root" and p not in index:
            raise AsfAmcError(path, f":hierarchy names unknown bone {p!r}", lineno)
        for c in tokens[1:]:
            if c not in index:
                raise AsfAmcError(path, f":hierarchy names unknown bone {c!r}", lineno)
            if c in parent:
                raise AsfAmcError(path, f":hierarchy gives bone {c!r} a second parent {p!r}", lineno)
            parent[c] = p
    missing = [b["name"] for b in bones if b["name"] not in parent]
    if missing:
        raise AsfAmcError(path, f"bones missing from :hierarchy: {', '.join(missing)}")

    # Parents first, keeping the file's order where it already is (stable topological sort):
    # the order of repeated sweeps over the file placing each bone whose parent is placed. A
    # bone lands in its parent's sweep if it comes later in the file, else in the next one, so
    # the sweep numbers are computed walking up parent chains (O(B), not a sweep per level:
    # 5,000 bones listed leaf first took 10 s that way).
    sweep: dict[str, int] = {"root": 0}
    at = dict(index, root=-1)
    stuck: set[str] = set()
    for b in bones:
        chain, m = [], b["name"]
        on_chain: set[str] = set()
        while m not in sweep and m not in on_chain and m not in stuck:
            on_chain.add(m)
            chain.append(m)
            m = parent[m]
        if m in sweep:
            for c in reversed(chain):
                p = parent[c]
                sweep[c] = sweep[p] + (1 if at[p] > at[c] else 0)
        else:
            stuck.update(chain)
    if stuck:
        rest = [b["name"] for b in bones if b["name"] in stuck]
        raise AsfAmcError(path, f":hierarchy has a cycle through {', '.join(rest)}")
    order = sorted((b["name"] for b in bones), key=lambda n: (sweep[n], at[n]))
    pos = {n: k for k, n in enumerate(order)}
    sorted_bones = [bones[index[n]] for n in order]

    directions = np.array([b["direction"] for b in sorted_bones]).reshape(-1, 3)
    norms = np.linalg.norm(directions, axis=1)
    for b, n in zip(sorted_bones, norms):
        if n == 0 and b["length"] != 0:
            warnings.append(f"{path}: bone {b['name']} has length {b['length']} but a zero direction")
    directions = np.where(norms[:, None] > 0, directions / np.maximum(norms, 1e-300)[:, None], 0.0)
    return AsfSkeleton(
        names=tuple(order),
        parents=np.array([-1 if parent[n] == "root" else pos[parent[n]] for n in order], dtype=np.int64),
        directions=directions,
        lengths=np.array([b["length"] for b in sorted_bones], dtype=np.float64),
        axis_angles=to_deg(np.array([b["axis"] for b in sorted_bones]).reshape(-1, 3)),
        axis_orders=tuple(b["axis_order"] for b in sorted_bones),
        dofs=tuple(b["dof"] for b in sorted_bones),
        units=units,
        root_order=tuple(root["order"]),
        root_axis=root["axis"],
        root_position=root["position"],
        root_orientation=to_deg(root["orientation"]),
        source=str(path),
        name=name,
        warnings=tuple(warnings),
    )


def _unit_entry(units: dict, tokens: list[str]) -> None:
    key = tokens[0].lower()
    val = tokens[1] if len(tokens) > 1 else ""
    if key in ("mass", "length"):
        try:
            units[key] = float(val)
            return
        except ValueError:
            pass
    units[key] = val
