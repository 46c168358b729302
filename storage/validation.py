"""Known error rates of the pose search on a library: the robustness protocol and the stored figures.

The protocol (random frames, cameras and drawing errors, and the hits they score) is
:mod:`sketchanim.storage.validation_protocol`; its names are read through this module too.

The figures are kept in ``<data dir>/validation.json`` (:data:`STORE_FILENAME`), one record per
database file and content identity (:func:`sketchanim.storage.projectdoc.database_sha256`), not
in the database: measuring must not change the database file a report hashes and cites, and a
read-only or signed library can be measured too.

Each record is signed by :func:`store` with the user's Ed25519 key (:mod:`.signing`, the key and
trust rules of the audit log): ``key`` is the base64 of the raw public key and ``sig`` the
signature of the record's canonical JSON without ``sig``
(:func:`sketchanim.storage.audit_entries.canonical_json`: keys sorted, no spaces, UTF-8).
:func:`load_records` refuses a record this program would not have written (:func:`_check_record`:
the protocol's levels exactly, ``trials == trials_per_level x levels``, rates that are a whole
number of hits out of ``trials_per_level``, standard errors that follow from them, an ISO 8601
UTC date and nothing after it), with one line naming the file and the JSON path.

:func:`cited` gives the report its ``validation`` object. Records whose signature verifies by a
trusted key (this user's, or ``<data dir>/keys/trusted/*.pub``) come first: the latest for this
content (this file's, then a copy's), else the latest of this database file measured on other
content; ``"verified": true`` and ``"stale"`` true when anything it was measured on differs
from now (content identity, software version, protocol name, clip or snapshot count:
``stale_reasons`` says which). Only when no such record matches, the one that would have been
cited is given as ``{"verified": false, "problem": ..., "unverified_record": ...}``, its rates
never at the top level: an unsigned, edited or untrusted record is never cited as measured.

What signing does not stop: whoever holds a trusted key can sign any figures.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import os
import re
from datetime import datetime
from pathlib import Path


from sketchanim import __version__

from . import signing
from .atomic import atomic_write_text
from .audit_entries import canonical_json
from .jsonlimits import JsonInputError, load_json_file
from .paths import data_dir
from .validation_protocol import (  # noqa: F401  (the protocol's names, read through this module)
    CANVAS_HEIGHT, DEFAULT_N, DEFAULT_SEED, ELEVATION_DEG, LEVELS, MARGIN_S, METRICS, POSE_RADIUS, PROTOCOL_NAME,
    QUERY_JOINTS, TAKE_WINDOW_S, TOP_K, Trial, eligible_frames, level_key, make_queries, measure, random_camera,
    score_results, sketch_of)

__all__ = [
    "CANVAS_HEIGHT",
    "DEFAULT_N",
    "DEFAULT_SEED",
    "LEVELS",
    "MARGIN_S",
    "POSE_RADIUS",
    "PROTOCOL_NAME",
    "QUERY_JOINTS",
    "STORE_FILENAME",
    "STORE_FORMAT",
    "TAKE_WINDOW_S",
    "TOP_K",
    "Trial",
    "ValidationStoreError",
    "cited",
    "eligible_frames",
    "level_key",
    "load_records",
    "make_queries",
    "measure",
    "random_camera",
    "score_results",
    "sign_record",
    "sketch_of",
    "store",
    "store_path",
    "verify_record",
]

STORE_FILENAME = "validation.json"
STORE_FORMAT = "sketchanim.validation-store/1"
STORE_MAX_BYTES = 8 * 1024 * 1024
STORE_MAX_RECORDS = 1000  # the oldest go first beyond this
#: Fields :func:`cited` computes; a stored record holding one is refused.
COMPUTED_FIELDS = ("stale", "stale_reasons", "library_sha256_now", "verified", "problem", "signed_by",
                   "database_path_now", "error", "unverified_record")
MAX_TRIALS_PER_LEVEL = 10**9  # beyond any measurement; keeps the arithmetic on it finite
SE_TOLERANCE = 5e-4  # a standard error rounded to 3 decimals still agrees with its rate
_HEX64 = re.compile(r"[0-9a-f]{64}")
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d{1,6})?Z")


class ValidationStoreError(ValueError):
    """The stored figures cannot be read or written; the message names the file and the place."""


# ----------------------------------------------------------------------------- the stored figures


def store_path() -> Path:
    """``<data dir>/validation.json``."""
    return data_dir() / STORE_FILENAME


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _short(v) -> str:
    """``repr(v)``, cut to 40 characters: a hostile store's text is not repeated at length."""
    r = repr(v)
    return r if len(r) <= 40 else r[:39] + "…"


def _whole(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_record(rec, at: str, where: str) -> None:
    """Refuse a record :func:`measure` and :func:`store` would not have written.

    Parameters
    ----------
    rec : object
        The record as read.
    at : str
        Its JSON path (``"$.records[3]"``).
    where : str
        The store's file, for the message.

    Raises
    ------
    ValidationStoreError
        One line: ``"<file>: <JSON path>.<field>: <why>"``.
    """
    def bad(field: str, why: str):
        raise ValidationStoreError(f"{where}: {at}.{field}: {why}")

    if not isinstance(rec, dict):
        raise ValidationStoreError(f"{where}: {at}: not an object")
    for f in COMPUTED_FIELDS:
        if f in rec:
            bad(f, "is worked out when the figures are cited, never stored")
    t = rec.get("trials")
    if not (_whole(t) and t >= 1):
        bad("trials", f"{_short(t)} is not a whole number of at least 1")
    n = rec.get("trials_per_level")
    if not (_whole(n) and 1 <= n <= MAX_TRIALS_PER_LEVEL):
        bad("trials_per_level", f"{_short(n)} is not a whole number from 1 to {MAX_TRIALS_PER_LEVEL:,}")
    if t != n * len(LEVELS):
        bad("trials", f"{t} is not trials_per_level ({n}) x the protocol's {len(LEVELS)} levels")
    date = rec.get("date")
    if not isinstance(date, str):
        bad("date", "missing or not text")
    try:
        ok = _DATE.fullmatch(date) is not None and bool(datetime.strptime(date[:19], "%Y-%m-%dT%H:%M:%S"))
    except ValueError:
        ok = False
    if not ok:
        bad("date", f"not an ISO 8601 UTC time (YYYY-MM-DDTHH:MM:SSZ) with nothing after it ({len(date)} "
                    "characters)")  # the text itself is not repeated into a report
    for f in ("library_sha256",):
        if not (isinstance(rec.get(f), str) and _HEX64.fullmatch(rec[f])):
            bad(f, "missing or not a sha256 (64 lower-case hex digits)")
    if not (isinstance(rec.get("database_path"), str) and rec["database_path"]):
        bad("database_path", "missing or not text")
    levels = [level_key(x) for x in LEVELS]
    se = rec.get("standard_error")
    for m in METRICS:
        d = rec.get(m)
        if not isinstance(d, dict) or not d:
            bad(m, "missing or not an object of levels")
        if sorted(d) != sorted(levels):
            bad(m, f"levels {', '.join(k[:12] for k in sorted(d)[:6])} are not the protocol's {', '.join(levels)}")
        for k, v in d.items():
            if not (_number(v) and 0.0 <= v <= 1.0):
                bad(f"{m}.{k}", f"{_short(v)} is not a rate between 0 and 1")
            if abs(v * n - round(v * n)) > 1e-6:
                bad(f"{m}.{k}", f"{v!r} is not a whole number of hits out of {n} trials")
    if not isinstance(se, dict):
        bad("standard_error", "missing or not an object of metrics")
    for m in METRICS:
        d = se.get(m)
        if not isinstance(d, dict) or sorted(d) != sorted(levels):
            bad(f"standard_error.{m}", f"missing, or its levels are not the protocol's {', '.join(levels)}")
        for k, v in d.items():
            p = rec[m][k]
            want = math.sqrt(p * (1 - p) / n)
            if not (_number(v) and abs(v - want) <= SE_TOLERANCE):
                bad(f"standard_error.{m}.{k}", f"{_short(v)} is not the binomial standard error {want:.4f} of a rate of "
                                               f"{p!r} on {n} trials")
    for f in ("seed", "clips", "snapshots", "failed_queries"):
        if f in rec and not (_whole(rec[f]) and (f == "seed" or rec[f] >= 0)):
            bad(f, f"{_short(rec[f])} is not a whole number" + ("" if f == "seed" else " of at least 0"))
    if "failed_queries" in rec and rec["failed_queries"] > t:
        bad("failed_queries", f"{rec['failed_queries']} is more than the {t} trials")
    for f in ("seconds", "median_query_ms"):
        if rec.get(f) is not None and not (_number(rec[f]) and rec[f] >= 0):
            bad(f, f"{_short(rec[f])} is not a number of at least 0")
    for f in ("software_version", "protocol_name", "protocol", "key", "sig"):
        if f in rec and not isinstance(rec[f], str):
            bad(f, "not text")


def load_records(path: str | os.PathLike | None = None) -> list[dict]:
    """The stored records (each a ``validation`` object with its ``database_path``, ``key`` and
    ``sig``), oldest first; ``[]`` when there is no store yet. Signatures are not checked here
    (:func:`verify_record`).

    Raises
    ------
    ValidationStoreError
        The file cannot be read, is not JSON, is another format or holds a record this program
        would not have written (:func:`_check_record`; the message names the file and the JSON
        path).
    """
    p = Path(path) if path is not None else store_path()
    try:
        doc = load_json_file(p, max_bytes=STORE_MAX_BYTES, what="the stored error rates")
    except FileNotFoundError:
        return []
    except JsonInputError as exc:
        raise ValidationStoreError(str(exc)) from None
    except OSError as exc:
        raise ValidationStoreError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if not isinstance(doc, dict):
        raise ValidationStoreError(f"{p}: $: not an object")
    if doc.get("format") != STORE_FORMAT:
        raise ValidationStoreError(f"{p}: $.format: {_short(doc.get('format'))}, not {STORE_FORMAT!r}")
    recs = doc.get("records")
    if not isinstance(recs, list):
        raise ValidationStoreError(f"{p}: $.records: missing or not a list")
    for i, rec in enumerate(recs):
        _check_record(rec, f"$.records[{i}]", str(p))
    return recs


def _resolved(path) -> str:
    return str(Path(path).resolve())


def _signed_bytes(rec: dict) -> bytes:
    """The canonical JSON of ``rec`` without ``sig``: what is signed."""
    return canonical_json({k: v for k, v in rec.items() if k != "sig"}).encode("utf-8")


def sign_record(rec: dict, key) -> dict:
    """``rec`` with ``key`` (base64 of the raw public key of the Ed25519 private ``key``) and
    ``sig`` (its signature of :func:`_signed_bytes`); ``rec`` itself is not changed."""
    out = {k: v for k, v in rec.items() if k not in ("key", "sig")}
    out["key"] = signing.public_key_text(key)
    out["sig"] = signing.sign(key, _signed_bytes(out))
    return out


def verify_record(rec: dict, trusted: dict[str, bytes]) -> tuple[str | None, str | None]:
    """Whether a stored record's signature verifies by a trusted key.

    Parameters
    ----------
    rec : dict
        A record as :func:`load_records` gives it.
    trusted : dict
        fingerprint -> 32 raw public-key bytes (:func:`sketchanim.storage.signing.trusted_keys`).

    Returns
    -------
    (fingerprint, None) when it verifies; (fingerprint or None, why not) otherwise.
    """
    key, sig = rec.get("key"), rec.get("sig")
    if key is None and sig is None:
        return None, "the record is not signed"
    if key is None or sig is None:
        return None, f"the record has a {'sig' if key is None else 'key'!r} but no {'key' if key is None else 'sig'!r}"
    try:
        raw = base64.b64decode(key, validate=True)
    except (binascii.Error, ValueError):
        raw = b""
    if len(raw) != 32:
        return None, "its 'key' is not the base64 of a 32-byte Ed25519 public key"
    fp = signing.fingerprint(raw)
    if not signing.verify_signature(raw, _signed_bytes(rec), sig):
        return fp, (f"its signature is not a valid signature of its content by the key it names ({fp}): the record "
                    "was forged or edited after it was signed")
    if fp not in trusted:
        return fp, (f"signed by {fp}, a key that is not trusted (to trust it, save its public key {key} as a .pub "
                    f"file in {signing.trusted_dir()})")
    return fp, None


def store(figures: dict, database_path: str | os.PathLike, path: str | os.PathLike | None = None) -> Path:
    """Keep ``figures`` (from :func:`measure`) for ``database_path``, signed; returns the store's path.

    The record is ``figures`` less the fields :func:`cited` works out, with ``database_path``
    (resolved), checked by :func:`_check_record` and signed with the user's key
    (:func:`sign_record`; made on first use). A record of the same database file and content
    identity is replaced; the others are kept (the oldest beyond :data:`STORE_MAX_RECORDS`
    go). The file is written atomically; a store that cannot be read is left as it is and
    refused (nothing stored is lost).

    Raises
    ------
    ValidationStoreError
        The store cannot be read or written, the figures are not a record this program would
        write, or the key cannot be used.
    """
    p = Path(path) if path is not None else store_path()
    recs = load_records(p)
    rec = {k: v for k, v in figures.items() if k not in COMPUTED_FIELDS and k not in ("key", "sig")}
    rec["database_path"] = _resolved(database_path)
    _check_record(rec, "the new record", str(p))
    try:
        rec = sign_record(rec, signing.load_or_create_key())
    except signing.SigningError as exc:
        raise ValidationStoreError(f"{p}: cannot sign the figures: {exc}") from None
    keep = [r for r in recs if (r["database_path"], r["library_sha256"]) != (rec["database_path"], rec["library_sha256"])]
    keep = (keep + [rec])[-STORE_MAX_RECORDS:]
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, json.dumps({"format": STORE_FORMAT, "records": keep}, indent=1, allow_nan=False) + "\n")
    except OSError as exc:
        raise ValidationStoreError(f"{p}: cannot write ({exc.strerror or exc})") from None
    return p


def _counts_now(database_path: str) -> tuple[int, int] | str:
    """(clips, snapshots) of the database file, read read-only; or why they cannot be read."""
    from .db import Database, DatabaseError

    try:
        with Database.open(database_path, read_only=True) as db:
            infos = db.clips()
    except (DatabaseError, OSError, ValueError) as exc:
        return f"the clip and snapshot counts of {database_path} cannot be read ({exc})"
    return len(infos), sum(int(c.n_snapshots) for c in infos)


def _stale_reasons(rec: dict, library_sha256: str | None, counts) -> list[str]:
    """What differs between what ``rec`` was measured on and now; [] when nothing does."""
    out = []
    if library_sha256 is None:
        out.append(f"measured on library content sha256 {rec['library_sha256']}; the content now is unknown")
    elif rec["library_sha256"] != library_sha256:
        out.append(f"measured on library content sha256 {rec['library_sha256']}, and the library has changed since "
                   f"(now {library_sha256})")
    if rec.get("software_version") != __version__:
        out.append(f"measured with sketchanim {rec.get('software_version', '(not recorded)')}, this is {__version__}")
    if rec.get("protocol_name") != PROTOCOL_NAME:
        out.append(f"measured with protocol {rec.get('protocol_name', '(not recorded)')}, this program's is "
                   f"{PROTOCOL_NAME}")
    if isinstance(counts, str):
        out.append(counts)
    else:
        for what, now in zip(("clips", "snapshots"), counts):
            if rec.get(what) != now:
                out.append(f"measured on {rec.get(what, '(not recorded)')} {what}, the library now has {now}")
    return out


def cited(database_path: str | os.PathLike, library_sha256: str | None,
          path: str | os.PathLike | None = None, *, clips: int | None = None,
          snapshots: int | None = None) -> dict | None:
    """The ``validation`` object a report of this library cites.

    Parameters
    ----------
    database_path : path
        The database file the report composed from.
    library_sha256 : str or None
        Its content identity now (None: unknown, so only figures of the same file, stale).
    path : path, optional
        The store (default :func:`store_path`).
    clips, snapshots : int, optional
        The library's clip and snapshot counts now (default: read from ``database_path``,
        read-only).

    Returns
    -------
    dict or None
        Among the records whose signature verifies by a trusted key (:func:`verify_record`):
        the latest with this content identity (this file's first, then a copy's), else the
        latest of this file measured on other content. It is given with ``"verified": true``,
        ``"problem": null``, ``signed_by`` (the key's fingerprint), ``database_path_now`` (this
        report's database, resolved: the figures' ``database_path`` may be a copy's),
        ``stale_reasons`` (:func:`_stale_reasons`: content, software version, protocol name,
        counts) and ``"stale"`` (whether there is any); ``library_sha256_now`` when the content
        differs. When no verified record matches, the unverified one the same rules pick:
        ``{"verified": false, "problem": "<store>: $.records[i]: <why>", "stale": null,
        "database_path_now", "unverified_record"}``, no rates at the top level. None when
        nothing matches. A store that cannot be read gives ``{"error": message, "stale": null,
        "verified": false, "problem": message}``: the report says so instead of failing.
    """
    p = Path(path) if path is not None else store_path()
    try:
        recs = load_records(p)
    except ValidationStoreError as exc:
        return {"error": str(exc), "stale": None, "verified": False, "problem": str(exc)}
    if not recs:
        return None
    here = _resolved(database_path)
    try:
        trusted, trust_problem = signing.trusted_keys(), None
    except signing.SigningError as exc:
        trusted, trust_problem = {}, f"the trusted keys cannot be used: {exc}"
    checked = []
    for i, rec in enumerate(recs):
        fp, why = verify_record(rec, trusted)
        if why is None and trust_problem is not None:
            why = trust_problem
        checked.append((i, rec, fp, why))

    def pick(rows):
        def latest(rs):
            return max(rs, key=lambda r: r[1]["date"]) if rs else None

        same = [r for r in rows if r[1]["library_sha256"] == library_sha256]
        return (latest([r for r in same if r[1]["database_path"] == here]) or latest(same)
                or latest([r for r in rows if r[1]["database_path"] == here]))

    hit = pick([r for r in checked if r[3] is None])
    if hit is None:
        other = pick([r for r in checked if r[3] is not None])
        if other is None:
            return None
        i, rec, _, why = other
        return {"verified": False, "problem": f"{p}: $.records[{i}]: {why}", "stale": None,
                "database_path_now": here, "unverified_record": rec}
    _, rec, fp, _ = hit
    counts = (clips, snapshots) if clips is not None and snapshots is not None else _counts_now(here)
    reasons = _stale_reasons(rec, library_sha256, counts)
    out = {**rec, "verified": True, "problem": None, "signed_by": fp, "database_path_now": here,
           "stale": bool(reasons), "stale_reasons": reasons}
    if rec["library_sha256"] != library_sha256:
        out["library_sha256_now"] = library_sha256
    return out
