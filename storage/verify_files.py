"""The files a verification re-hashes besides the sources, and the audit log: a project's scene
files (meshes and images, against the sha256 recorded when they were added) and its audit log
(:func:`sketchanim.storage.audit.verify` with the project's anchor and file). Read by
:func:`sketchanim.storage.verify.verify_input`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

from . import audit as _audit
from .filehash import file_sha256
from .scene import Scene, SceneError
from .verify_queries import _short

__all__: list[str] = []

# Problems listed per audit log at most (a broken log can name one problem per entry).
_MAX_AUDIT_PROBLEMS = 5


def _hash_now(path: str | None) -> tuple[str | None, str | None]:
    """``(sha256, None)`` of the file now, or ``(None, why)`` when it cannot be read."""
    if not path:
        return None, "no path recorded"
    p = Path(path)
    if not p.exists():
        return None, "missing"
    if not p.is_file():
        return None, "not a file"
    try:
        return file_sha256(p), None
    except OSError as exc:
        return None, f"cannot be read ({exc.strerror or exc})"


def _audit_dict(v, path: Path) -> dict:
    """:class:`~sketchanim.storage.audit.AuditVerification` as JSON values, with ``path`` and
    ``description`` (its :meth:`describe`)."""
    out = {k: list(val) if isinstance(val, tuple) else val for k, val in dataclasses.asdict(v).items()}
    out["path"] = str(path)
    out["description"] = v.describe()
    return out


def _check_audit(src: Path, project, problems: list[str], warnings: list[str]) -> dict:
    src = src.absolute()
    path = _audit.audit_path(src)
    anchor = project.settings.get("audit_anchor")
    if anchor is not None and not isinstance(anchor, Mapping):
        problems.append(f"{src}: settings.audit_anchor is not an object (the audit log cannot be checked against it)")
        anchor = None
    try:
        v = _audit.verify(path, anchor=anchor, project_path=src)
    except Exception as exc:  # noqa: BLE001 - a log that cannot be read is a failed verification
        problems.append(f"audit log {path}: cannot be verified ({exc})")
        return {"path": str(path), "ok": False, "status": "failed", "signers": [], "problems": [str(exc)],
                "warnings": [], "n_entries": 0, "head": None, "description": f"FAILED: {exc}"}
    d = _audit_dict(v, path)
    status = d.get("status")
    if status == "absent":
        problems.append(f"audit log {path}: absent (the project's actions are not on record)")
    elif status == "unsigned":
        problems.append(f"audit log {path}: unsigned (a log without signatures can be rewritten by anyone; "
                        "it is not verified)")
    elif status != "verified" or not d.get("ok"):
        # audit.verify's problems name the log (and the entry) themselves.
        listed = [str(p) for p in d.get("problems") or []] or [f"{path}: {d.get('description') or 'does not verify'}"]
        for p in listed[:_MAX_AUDIT_PROBLEMS]:
            problems.append(f"audit log {p}" if p.startswith(str(path)) else f"audit log {path}: {p}")
        if len(listed) > _MAX_AUDIT_PROBLEMS:
            problems.append(f"audit log {path}: {len(listed) - _MAX_AUDIT_PROBLEMS} more problems")
    elif d.get("project_ok") is False:
        problems.append(f"audit log {path}: the project file {src} is not the one the last save entry names")
    for w in (d.get("warnings") or []) if status != "absent" else []:
        w = str(w)
        warnings.append(f"audit log {w}" if w.startswith(str(path)) else f"audit log {path}: {w}")
    return d


def _check_scene(src: Path, project, problems: list[str]) -> tuple[dict, ...]:
    try:
        scene = Scene.from_dict(project.settings.get("scene"), src.resolve().parent)
    except SceneError as exc:
        from .verify import VerifyError  # it imports this module

        raise VerifyError(f"{src}: {exc}") from None
    out = []
    for kind, items in (("mesh", scene.meshes), ("image", scene.images)):
        for item in items:
            now, why = _hash_now(str(item.path))
            ok = now is not None and now == item.sha256
            if why is not None:
                problems.append(f"scene {kind} {item.path} {why} (recorded with sha256 {_short(item.sha256)})")
            elif not ok:
                problems.append(f"scene {kind} {item.path} changed since it was added (sha256 "
                                f"{_short(item.sha256)} then, now {_short(now)})")
            out.append({"path": str(item.path), "kind": kind, "sha256": item.sha256, "sha256_now": now,
                        "verified": ok})
    return tuple(out)
