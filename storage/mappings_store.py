"""Joint mappings the user made, kept in the data folder and found again by skeleton.

A file whose skeleton the heuristics of :mod:`sketchanim.storage.mapping` cannot map gets its
mapping from the person (the window's mapping dialog); it is saved here, keyed by the skeleton's
set of joint names, so that later files of the same skeleton import without asking again.

The store is one JSON file, ``<data dir>/mappings.json``::

    {"format": "sketchanim.mappings/1",
     "mappings": {"<key>": {"joints": ["Chest", "Head", ...],
                            "mapping": {"l_hand": "LeftMitt", ...},
                            "source": "walk.bvh", "saved": "2026-12-24T14:30:00Z"}}}

``<key>`` is :func:`skeleton_key` of ``joints`` (sorted, unique). ``mapping`` is FORMATS.md's
mapping file content, ``{canonical joint: source joint name}``, each value one of ``joints``.

A store that cannot be read (not JSON, a wrong shape, a key that does not match its joints, a
mapping naming a joint its skeleton lacks) raises :class:`MappingStoreError`, one line naming
the file and the JSON path; it is never overwritten: :func:`save_mapping` refuses to write
over it, so nothing stored is lost.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable
from pathlib import Path

from sketchanim.core.skeleton import CANONICAL_NAMES

from .atomic import atomic_write_text
from .jsonlimits import JsonInputError, load_json_file
from .paths import data_dir

__all__ = [
    "STORE_FILENAME",
    "STORE_FORMAT",
    "MappingStoreError",
    "find_mapping",
    "read_store",
    "save_mapping",
    "skeleton_key",
    "store_path",
]

STORE_FILENAME = "mappings.json"
STORE_FORMAT = "sketchanim.mappings/1"
MAX_STORE_BYTES = 8 << 20  # a mapping is well under 2 KB: thousands of skeletons fit


class MappingStoreError(ValueError):
    """The mapping store cannot be used; the message is one line naming the file and the place."""


def skeleton_key(joint_names: Iterable[str]) -> str:
    """The store key of a skeleton: sha256 (first 16 hex digits) of its sorted unique joint names."""
    names = sorted({str(n) for n in joint_names})
    return hashlib.sha256("\n".join(names).encode("utf-8", "surrogatepass")).hexdigest()[:16]


def store_path(folder=None) -> Path:
    """``<folder or the data folder>/mappings.json``."""
    return Path(data_dir() if folder is None else folder) / STORE_FILENAME


def check_mapping(mapping, joints, where: str) -> dict:
    """``mapping`` as a plain dict, checked: canonical names as keys, ``joints`` as values.

    Raises
    ------
    MappingStoreError
        Naming ``where`` (the file and JSON path) and what is wrong.
    """
    if not isinstance(mapping, dict) or not mapping:
        raise MappingStoreError(f"{where}: a mapping must be a non-empty object of canonical joint -> source joint")
    known = set(joints)
    for k, v in mapping.items():
        if k not in CANONICAL_NAMES:
            raise MappingStoreError(f"{where}.{k}: not a canonical joint (known: {', '.join(CANONICAL_NAMES)})")
        if not isinstance(v, str) or v not in known:
            raise MappingStoreError(f"{where}.{k}: {v!r} is not a joint of this skeleton")
    return dict(mapping)


def read_store(path=None) -> dict:
    """The store's entries, key -> ``{"joints", "mapping", "source", "saved"}``; {} when there is none.

    Raises
    ------
    MappingStoreError
        The file cannot be read or is not a store this program writes (one line, file and place).
    """
    p = store_path() if path is None else Path(path)
    if not p.exists():
        return {}
    try:
        doc = load_json_file(p, max_bytes=MAX_STORE_BYTES, what="a mapping store")
    except OSError as exc:
        raise MappingStoreError(f"{p}: cannot read the mapping store ({exc.strerror or exc})") from None
    except JsonInputError as exc:
        raise MappingStoreError(str(exc)) from None
    if not isinstance(doc, dict) or doc.get("format") != STORE_FORMAT:
        raise MappingStoreError(f"{p}: $.format: not a mapping store (expected \"format\": \"{STORE_FORMAT}\")")
    entries = doc.get("mappings")
    if not isinstance(entries, dict):
        raise MappingStoreError(f"{p}: $.mappings: must be an object of skeleton key -> entry")
    out = {}
    for key, e in entries.items():
        at = f"{p}: $.mappings.{key}"
        if not isinstance(e, dict):
            raise MappingStoreError(f"{at}: must be an object with joints and mapping")
        joints = e.get("joints")
        if not isinstance(joints, list) or not joints or not all(isinstance(j, str) for j in joints):
            raise MappingStoreError(f"{at}.joints: must be a non-empty list of joint names")
        if skeleton_key(joints) != key:
            raise MappingStoreError(f"{at}: the key is not the one of its joints ({skeleton_key(joints)})")
        mapping = check_mapping(e.get("mapping"), joints, f"{at}.mapping")
        source, saved = e.get("source", ""), e.get("saved", "")
        if not isinstance(source, str) or not isinstance(saved, str):
            raise MappingStoreError(f"{at}: source and saved must be strings")
        out[key] = {"joints": list(joints), "mapping": mapping, "source": source, "saved": saved}
    return out


def find_mapping(joint_names: Iterable[str], path=None) -> dict | None:
    """The saved mapping of the skeleton with these joint names, or None.

    Raises
    ------
    MappingStoreError
        The store is unreadable (see :func:`read_store`).
    """
    entry = read_store(path).get(skeleton_key(joint_names))
    return None if entry is None else dict(entry["mapping"])


def save_mapping(joint_names: Iterable[str], mapping: dict, *, source: str = "", path=None) -> Path:
    """Save ``mapping`` for the skeleton with these joint names (replacing its earlier one).

    Returns the store's path; written atomically.

    Raises
    ------
    MappingStoreError
        The mapping is not valid for the skeleton, or the existing store is unreadable: it is
        then left as it is (its mappings are not lost) and nothing is written.
    OSError
        The data folder cannot be written.
    """
    p = store_path() if path is None else Path(path)
    joints = sorted({str(n) for n in joint_names})
    checked = check_mapping(mapping, joints, f"{p}: the new mapping")
    entries = read_store(p)
    entries[skeleton_key(joints)] = {
        "joints": joints,
        "mapping": {k: checked[k] for k in CANONICAL_NAMES if k in checked},
        "source": str(source),
        "saved": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    p.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(p, json.dumps({"format": STORE_FORMAT, "mappings": entries}, indent=1, ensure_ascii=False) + "\n")
    return p
