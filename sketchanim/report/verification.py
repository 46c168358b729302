"""What was verified, as the report document states it: the summary, each source's check, the audit log."""

from __future__ import annotations

import base64
import binascii
import math
from pathlib import Path
from typing import Mapping

from sketchanim.storage import audit as _audit
from sketchanim.storage import signing

__all__ = ["merge_check", "verification_summary", "audit_section", "with_signer", "printable"]

def merge_check(entry: dict, checked: Mapping | None) -> None:
    """Add a source's verification (:class:`sketchanim.storage.verify.Verification` ``sources`` entry)."""
    if checked is None:
        entry.update({"sha256_now": None, "verified": False})
        return
    for k in ("abs_path", "sha256_now", "file_verified", "motion_verified", "motion_problem", "verified"):
        entry[k] = checked.get(k)
    if checked.get("conversion") is not None:
        # how the file was converted, as read when it was verified (FORMATS.md sources.*.conversion)
        entry["conversion"] = printable(dict(checked["conversion"]))
    if checked.get("skeleton_file"):
        entry["skeleton_file"] = dict(checked["skeleton_file"])


def verification_summary(verification) -> dict:
    """The document's ``verification`` (FORMATS.md: ``ok``, ``problems``; with ``warnings``,
    ``checked_at`` and ``database`` beside them)."""
    return {"ok": verification.ok, "problems": list(verification.problems), "warnings": list(verification.warnings),
            "checked_at": verification.checked_at, "database": dict(verification.database)}


def audit_section(src: Path, project, verification) -> dict:
    """The document's ``audit``: the log's verification, its anchor and its entries."""
    if project is None or verification.audit is None:
        return {"path": None, "exists": False, "ok": None, "status": None, "signers": [], "n_entries": 0,
                "reason": "a sequence file has no audit log", "head": None, "anchor": None, "entries": []}
    au = dict(verification.audit)
    ap = Path(au["path"])
    try:
        entries = _audit.read_entries(ap) if ap.is_file() else []
    except (_audit.AuditError, ValueError):
        entries = []
    anchor = project.settings.get("audit_anchor")
    au.update({"exists": ap.is_file(), "anchor": anchor if isinstance(anchor, Mapping) else None,
               "entries": [with_signer(e) for e in entries if isinstance(e, Mapping)]})
    return au


def with_signer(entry: Mapping) -> dict:
    """An audit entry as the report shows it, with ``signer``: the fingerprint of the key whose
    signature of the entry holds (``"invalid signature (claims <fingerprint>)"`` when it does
    not, None when unsigned). Lone surrogates and non-finite numbers, which a hostile log can
    hold and no UTF-8 JSON or HTML can, are shown as U+FFFD and as text."""
    out = printable(dict(entry))
    out["signer"] = None
    key, sig = entry.get("key"), entry.get("sig")
    if isinstance(key, str):
        try:
            raw = base64.b64decode(key, validate=True)
            fp = signing.fingerprint(raw)
        except (binascii.Error, ValueError):
            out["signer"] = "invalid key"
            return out
        try:
            body = _audit.canonical_json(_audit.entry_body(entry)).encode("utf-8")
            holds = len(raw) == 32 and isinstance(sig, str) and signing.verify_signature(raw, body, sig)
        except (TypeError, ValueError, UnicodeEncodeError):
            holds = False
        out["signer"] = fp if holds else f"invalid signature (claims {fp})"
    return out


def printable(value):
    """``value`` with every string's lone surrogates replaced (U+FFFD) and non-finite floats as
    their text, recursively: what a report (UTF-8, JSON without NaN) can carry."""
    if isinstance(value, str):
        return value.encode("utf-8", "surrogatepass").decode("utf-8", "replace")
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, Mapping):
        return {printable(k): printable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [printable(v) for v in value]
    return value
