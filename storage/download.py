"""Downloading CMU's motion-capture collection: resumable HTTP, verification, safe extraction.

CMU distributes every ASF/AMC file as one zip, ``allasfamc.zip`` (:data:`CMU_URL`), laid out
one folder per subject (``all_asfamc/subjects/02/02.asf``, ``.../02/02_01.amc``, ...).

The steps, each usable on its own and each safe to repeat:

1. :func:`download` fetches a URL into ``FILE.part`` and renames it to ``FILE`` when complete.
   An existing ``.part`` is continued with a ``Range`` request (``206`` appends, ``200`` means
   the server ignored the range and the download restarts, ``416`` means it was complete);
   transient failures (a dropped connection, a refused one, HTTP 5xx) are retried with
   exponential backoff, and whatever arrived stays in the ``.part`` for the next run, as it
   does on Ctrl-C.
2. :func:`verify_archive` opens the zip, checks every member's CRC (``ZipFile.testzip``),
   refuses unsafe members (:func:`check_members`), counts the ASF and AMC files and computes
   the archive's sha256 (checked against a known one when given). :func:`ensure_archive`
   records the result in a small manifest (``FILE.json``) next to the archive, so that a re-run
   neither downloads nor re-verifies an archive that has not changed since.
3. :func:`extract_archive` writes the ASF and AMC members below a folder, keeping the zip's
   folders (so each AMC finds its subject's ASF beside it, see :func:`asfamc_pairs`), skipping
   files already there with the right size. Members are written to a temporary name and
   renamed, so a file of the right size is a complete one.

Everything here uses the standard library (``urllib.request``) and tqdm for progress bars.
"""

from __future__ import annotations

import errno
import http.client
import json
import os
import re
import shutil
import socket
import stat
import sys
import time
import urllib.error
import urllib.request
import zipfile
import zlib
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath
from typing import Callable

from .filehash import file_sha256

CMU_URL = "http://mocap.cs.cmu.edu/allasfamc.zip"
CMU_ARCHIVE = "allasfamc.zip"
CMU_FOLDER = "cmu-asfamc"
CMU_ACKNOWLEDGEMENT = (
    "The data used in this project was obtained from mocap.cs.cmu.edu. "
    "The database was created with funding from NSF EIA-0196217."
)
CMU_TERMS = (
    "Usage terms (mocap.cs.cmu.edu): the data is free for use in research projects and may be "
    "included in commercially sold products, but the data itself may not be redistributed or "
    "resold, even in converted form. If you publish results obtained with it, add the "
    "acknowledgement above to your paper."
)
MANIFEST_FORMAT = "sketchanim.download/1"
MOTION_SUFFIXES = (".asf", ".amc")
USER_AGENT = "sketchanim (library download-cmu; urllib)"

__all__ = [
    "CMU_URL", "CMU_ARCHIVE", "CMU_FOLDER", "CMU_ACKNOWLEDGEMENT", "CMU_TERMS", "MOTION_SUFFIXES",
    "DownloadError", "ArchiveError", "UnsafeArchiveError",
    "DownloadResult", "ArchiveCheck", "ExtractLimits", "ExtractResult",
    "default_dest", "part_path", "manifest_path", "download", "check_members", "verify_archive",
    "ensure_archive", "extract_archive", "asfamc_pairs", "read_manifest",
]


class DownloadError(Exception):
    """Downloading or unpacking failed; the message says why and what a re-run will do."""


class ArchiveError(DownloadError):
    """The archive is not a usable copy of the collection (corrupt, wrong content, wrong sha256)."""


class UnsafeArchiveError(ArchiveError):
    """A member would be written outside the target folder, is a link, or unpacks to too much."""


# --------------------------------------------------------------------------- paths


def default_dest() -> Path:
    """``<data dir>/downloads`` (:func:`sketchanim.storage.paths.data_dir`)."""
    from .paths import data_dir

    return data_dir() / "downloads"


def part_path(dest: str | os.PathLike) -> Path:
    """Where :func:`download` keeps an unfinished ``dest``: ``dest`` + ``.part``."""
    dest = Path(dest)
    return dest.with_name(dest.name + ".part")


def _part_meta_path(dest: Path) -> Path:
    # The server's validator (ETag / Last-Modified) for If-Range, so that a file that changed
    # on the server since the .part was started is downloaded anew instead of spliced.
    return dest.with_name(dest.name + ".part.json")


def manifest_path(archive: str | os.PathLike) -> Path:
    """The manifest :func:`ensure_archive` writes next to ``archive``: ``archive`` + ``.json``."""
    archive = Path(archive)
    return archive.with_name(archive.name + ".json")


def _mib(n: int) -> str:
    return f"{n / (1 << 20):,.1f} MiB"


def _progress_bar(total: int | None, initial: int, desc: str, enabled: bool | None):
    from tqdm import tqdm

    # enabled=None: tqdm's own rule (shown when stderr is a terminal). Bytes with their rate.
    return tqdm(
        total=total, initial=initial, desc=desc, unit="B", unit_scale=True, unit_divisor=1024,
        disable=None if enabled is None else not enabled, dynamic_ncols=True, file=sys.stderr,
    )


def _local_error(exc: OSError, path: Path, doing: str, kept: str) -> DownloadError:
    """A DownloadError for a local file problem (disk full, no permission)."""
    if exc.errno in (errno.ENOSPC, getattr(errno, "EDQUOT", -1)):
        return DownloadError(f"disk full while {doing} {path}; {kept}")
    return DownloadError(f"cannot write {path} while {doing} ({exc.strerror or exc}); {kept}")


def _check_free_space(folder: Path, need: int, what: str, kept: str) -> None:
    """Refuse up front what cannot fit, rather than fill the disk and fail half way."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if need > free:
        raise DownloadError(f"not enough free space in {folder} {what}: {_mib(need)} needed, {_mib(free)} free; {kept}")


# --------------------------------------------------------------------------- HTTP


@dataclass(frozen=True)
class DownloadResult:
    """What :func:`download` did.

    Attributes
    ----------
    path : Path
        The complete file.
    size : int
        Its size in bytes.
    transferred : int
        Bytes received by this call (0 when the ``.part`` was already complete).
    resumed_from : int
        Bytes of an earlier ``.part`` kept and continued (0 when none, or when the server
        ignored the range and the download restarted).
    requests : int
        HTTP requests made, retries included.
    """

    path: Path
    size: int
    transferred: int
    resumed_from: int
    requests: int


class _Transient(Exception):
    """A failure worth retrying (the reason is the message)."""


_CONTENT_RANGE = re.compile(r"^\s*bytes\s+(?:(\d+)-(\d+)|\*)\s*/\s*(\d+|\*)\s*$", re.I)


def _parse_content_range(value: str | None) -> tuple[int | None, int | None, int | None]:
    """``"bytes 100-199/1000"`` -> ``(100, 199, 1000)``; ``"bytes */1000"`` -> ``(None, None, 1000)``."""
    m = _CONTENT_RANGE.match(value or "")
    if not m:
        return None, None, None
    start, end, total = m.groups()
    return (
        int(start) if start is not None else None,
        int(end) if end is not None else None,
        int(total) if total not in (None, "*") else None,
    )


def _read_validator(meta: Path) -> str | None:
    try:
        return json.loads(meta.read_text()).get("validator")
    except (OSError, ValueError, AttributeError):
        return None


def _write_validator(meta: Path, url: str, headers) -> None:
    validator = headers.get("ETag") or headers.get("Last-Modified")
    try:
        if validator and not validator.startswith("W/"):  # If-Range needs a strong validator
            meta.write_text(json.dumps({"url": url, "validator": validator}))
        else:
            meta.unlink(missing_ok=True)
    except OSError:
        pass  # only an optimisation: the sha256 and zip checks still catch a spliced file


def _open_part(path: Path, mode: str):
    """The ``.part`` file opened for writing (a function so tests can simulate a full disk)."""
    return open(path, mode)


def download(
    url: str,
    dest: str | os.PathLike,
    *,
    retries: int = 4,
    backoff: float = 1.0,
    timeout: float = 60.0,
    progress: bool | None = False,
    chunk_size: int = 1 << 16,
    sleep: Callable[[float], None] = time.sleep,
    desc: str = "downloading",
) -> DownloadResult:
    """Download ``url`` to ``dest`` through ``dest.part``, resuming a ``.part`` left by an earlier run.

    Parameters
    ----------
    url : str
        ``http://`` or ``https://`` (or anything urllib opens).
    dest : path
        The final file; its folder must exist. An existing ``dest`` is overwritten.
    retries : int
        Transient failures in a row tolerated before giving up; a response that gets further
        into the file than any before resets the count (a server that ignores Range and drops
        at the same place each time is given up on).
    backoff : float
        Seconds before the first retry; doubled for each further one.
    timeout : float
        Socket timeout in seconds for connecting and for each read.
    progress : bool or None
        Show a tqdm bar in bytes with the rate (None: when stderr is a terminal).
    sleep : callable
        ``sleep(seconds)`` between retries (tests pass a recorder).

    Returns
    -------
    DownloadResult

    Raises
    ------
    DownloadError
        HTTP 4xx (other than 416), retries exhausted, a full disk, a server sending more than it
        announced. The ``.part`` is kept when a re-run can continue it. On Ctrl-C
        (KeyboardInterrupt, re-raised) the ``.part`` is kept as well.
    """
    dest = Path(dest)
    part = part_path(dest)
    meta = _part_meta_path(dest)
    resumed_from = part.stat().st_size if part.exists() else 0
    transferred = 0
    requests = 0
    failures = 0
    best = resumed_from  # furthest byte reached: only going further resets the retry budget
    bar = None
    kept = "run again to resume"

    def have() -> int:
        return part.stat().st_size if part.exists() else 0

    def restart() -> None:
        nonlocal resumed_from
        part.unlink(missing_ok=True)
        meta.unlink(missing_ok=True)
        resumed_from = 0

    try:
        while True:
            n = have()
            headers = {"User-Agent": USER_AGENT, "Accept-Encoding": "identity"}
            if n:
                headers["Range"] = f"bytes={n}-"
                validator = _read_validator(meta)
                if validator:
                    headers["If-Range"] = validator
            req = urllib.request.Request(url, headers=headers)
            requests += 1
            try:
                try:
                    resp = urllib.request.urlopen(req, timeout=timeout)
                except urllib.error.HTTPError as exc:
                    exc.close()
                    if exc.code == 416:  # nothing left to send from offset n
                        _, _, total = _parse_content_range(exc.headers.get("Content-Range"))
                        if n and (total is None or total == n):
                            # Complete (or the server does not say: the zip checks decide).
                            break
                        if n > total:  # a .part longer than the file: not this file's start
                            restart()
                            continue
                        raise _Transient(f"HTTP 416 for bytes {n}- of {total}")
                    if exc.code in (408, 429) or 500 <= exc.code < 600:
                        raise _Transient(f"HTTP {exc.code} {exc.reason}") from None
                    raise DownloadError(
                        f"{url}: HTTP {exc.code} {exc.reason}"
                        + (f"; {_mib(n)} kept in {part}" if n else "")
                    ) from None
                with resp:
                    status = resp.status or 200  # file:// URLs have no status
                    if status == 206:
                        start, _, total = _parse_content_range(resp.headers.get("Content-Range"))
                        if start != n:  # not the continuation asked for
                            restart()
                            raise _Transient(f"server sent bytes from {start}, not {n}")
                        mode = "ab"
                    elif status == 200:
                        if n:  # the server ignored the range (or If-Range failed): start over
                            restart()
                            n = 0
                        length = resp.headers.get("Content-Length")
                        total = int(length) if length and length.strip().isdigit() else None
                        mode = "wb"
                        _write_validator(meta, url, resp.headers)
                    else:
                        raise DownloadError(f"{url}: unexpected HTTP {status} {resp.reason}")
                    if total is not None:
                        _check_free_space(part.parent, total - n, f"to download {dest.name}", kept)
                    if bar is None:
                        bar = _progress_bar(total, n, desc, progress)
                    else:
                        bar.reset(total=total)
                        bar.update(n)
                    try:
                        f = _open_part(part, mode)
                    except OSError as exc:
                        raise _local_error(exc, part, "downloading to", kept) from None
                    pos = n
                    with f:
                        while True:
                            block = resp.read(chunk_size)
                            if not block:
                                break
                            try:
                                f.write(block)
                            except OSError as exc:
                                raise _local_error(exc, part, "downloading to", kept) from None
                            transferred += len(block)
                            pos += len(block)
                            if pos > best:  # new ground: the retry budget starts afresh
                                best, failures = pos, 0
                            bar.update(len(block))
                size = have()
                if total is not None and size < total:
                    raise _Transient(f"connection closed after {_mib(size)} of {_mib(total)}")
                if total is not None and size > total:
                    restart()
                    raise DownloadError(f"{url}: the server sent more bytes than it announced ({size} > {total})")
                break
            except (_Transient, urllib.error.URLError, http.client.HTTPException, OSError) as exc:
                if isinstance(exc, urllib.error.URLError) and not isinstance(exc, urllib.error.HTTPError):
                    reason = exc.reason
                    reason = getattr(reason, "strerror", None) or str(reason)
                elif isinstance(exc, (socket.timeout, TimeoutError)):
                    reason = f"no data for {timeout:g} s"
                else:
                    reason = str(exc) or type(exc).__name__
                failures += 1
                if failures > retries:
                    n = have()
                    where = f"; {_mib(n)} kept in {part}, {kept}" if n else ""
                    tries = f" after {failures} tries" if failures > 1 else ""
                    raise DownloadError(f"{url}: {reason} (gave up{tries}){where}") from None
                sleep(backoff * 2 ** (failures - 1))
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
            bar = None
        n = have()
        if n:
            print(f"interrupted: {_mib(n)} kept in {part}; {kept}", file=sys.stderr)
        raise
    finally:
        if bar is not None:
            bar.close()
    size = have()
    try:
        os.replace(part, dest)
    except OSError as exc:
        raise _local_error(exc, dest, "renaming", "the download is kept as " + str(part)) from None
    meta.unlink(missing_ok=True)
    return DownloadResult(dest, size, transferred, resumed_from, requests)


# --------------------------------------------------------------------------- checking zips


@dataclass(frozen=True)
class ExtractLimits:
    """Bounds that an archive must keep to (against zip bombs).

    Attributes
    ----------
    max_total_bytes : int
        Sum of the members' uncompressed sizes. CMU's collection unpacks to a few GB.
    max_ratio : float
        Uncompressed / compressed size of one member larger than ``ratio_min_bytes``: text
        motion files compress about 3-10 times, a zip bomb hundreds or thousands of times.
    ratio_min_bytes : int
        Members smaller than this are not ratio-checked (tiny files compress oddly).
    max_members : int
    """

    max_total_bytes: int = 32 << 30
    max_ratio: float = 100.0
    ratio_min_bytes: int = 1 << 20
    max_members: int = 200_000


def _is_symlink(info: zipfile.ZipInfo) -> bool:
    return stat.S_ISLNK(info.external_attr >> 16)


def _member_parts(name: str) -> tuple[str, ...] | None:
    """The path components of a member name, or None when it is not a safe relative path."""
    if "\x00" in name:
        return None
    norm = name.replace("\\", "/")  # zips made on Windows may use backslashes
    if norm.startswith("/") or re.match(r"^[A-Za-z]:", norm):
        return None
    parts = tuple(p for p in PurePosixPath(norm).parts if p not in ("", "."))
    if any(p == ".." for p in parts):
        return None
    return parts


def check_members(zf: zipfile.ZipFile, folder: str | os.PathLike | None = None,
                  limits: ExtractLimits = ExtractLimits()) -> list[zipfile.ZipInfo]:
    """The archive's file members, after refusing anything unsafe.

    Refused (the whole archive, before anything is written): a name that is absolute, has a
    drive letter or a ``..`` component (zip slip), or (when ``folder`` is given) would resolve
    outside ``folder``; a symbolic link; more than ``limits.max_members`` members; a total
    uncompressed size above ``limits.max_total_bytes``; a member compressed more than
    ``limits.max_ratio`` times.

    Raises
    ------
    UnsafeArchiveError
    """
    infos = zf.infolist()
    label = zf.filename or "archive"
    if len(infos) > limits.max_members:
        raise UnsafeArchiveError(f"{label}: {len(infos):,} members, more than the {limits.max_members:,} allowed")
    root = Path(folder).resolve() if folder is not None else None
    files = []
    total = 0
    for info in infos:
        parts = _member_parts(info.filename)
        if parts is None:
            raise UnsafeArchiveError(f"{label}: refusing member {info.filename!r}: its path leaves the target folder")
        if _is_symlink(info):
            raise UnsafeArchiveError(f"{label}: refusing member {info.filename!r}: a symbolic link")
        if root is not None and parts:
            target = root.joinpath(*parts).resolve()
            if target != root and root not in target.parents:
                raise UnsafeArchiveError(f"{label}: refusing member {info.filename!r}: it resolves outside {root}")
        if info.is_dir() or not parts:
            continue
        total += info.file_size
        if info.file_size >= limits.ratio_min_bytes and info.file_size > limits.max_ratio * max(info.compress_size, 1):
            raise UnsafeArchiveError(
                f"{label}: refusing member {info.filename!r}: it unpacks {info.file_size / max(info.compress_size, 1):,.0f}"
                f" times its compressed size (limit {limits.max_ratio:g}; a zip bomb?)"
            )
        files.append(info)
    if total > limits.max_total_bytes:
        raise UnsafeArchiveError(
            f"{label}: unpacks to {_mib(total)}, more than the {_mib(limits.max_total_bytes)} allowed (a zip bomb?)"
        )
    return files


@dataclass(frozen=True)
class ArchiveCheck:
    """A verified archive.

    Attributes
    ----------
    path : Path
    size : int
        Bytes.
    sha256 : str
        Hex digest of the archive.
    members : int
        File members (folders not counted).
    asf, amc : int
        ASF skeleton and AMC motion members.
    uncompressed_bytes : int
        Sum of the members' sizes.
    """

    path: Path
    size: int
    sha256: str
    members: int
    asf: int
    amc: int
    uncompressed_bytes: int

    def to_json(self) -> dict:
        return {
            "size": self.size, "sha256": self.sha256, "members": self.members,
            "asf": self.asf, "amc": self.amc, "uncompressed_bytes": self.uncompressed_bytes,
        }


def verify_archive(path: str | os.PathLike, *, sha256: str | None = None,
                   limits: ExtractLimits = ExtractLimits()) -> ArchiveCheck:
    """Check that ``path`` is an intact zip of ASF/AMC files and return its :class:`ArchiveCheck`.

    Parameters
    ----------
    sha256 : str, optional
        Expected hex digest (case-insensitive); a different one is an error.

    Raises
    ------
    ArchiveError
        Not a zip, a member failing its CRC check or not decompressing, no ASF or no AMC member,
        a different sha256.
    UnsafeArchiveError
        See :func:`check_members`.
    """
    path = Path(path)
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, ValueError) as exc:
        raise ArchiveError(f"{path}: not a valid zip archive ({exc})") from None
    except OSError as exc:
        raise ArchiveError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with zf:
        files = check_members(zf, limits=limits)
        try:
            bad = zf.testzip()
        except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, NotImplementedError) as exc:
            raise ArchiveError(f"{path}: corrupt zip archive ({exc})") from None
        except OSError as exc:
            raise ArchiveError(f"{path}: cannot read ({exc.strerror or exc})") from None
        if bad is not None:
            raise ArchiveError(f"{path}: corrupt zip archive: member {bad!r} fails its CRC check")
        suffixes = [PurePosixPath(i.filename.replace("\\", "/")).suffix.lower() for i in files]
        n_asf, n_amc = suffixes.count(".asf"), suffixes.count(".amc")
        if not n_asf or not n_amc:
            raise ArchiveError(
                f"{path}: holds {n_asf} ASF and {n_amc} AMC files among {len(files)}; "
                "not an ASF/AMC motion-capture collection"
            )
        uncompressed = sum(i.file_size for i in files)
    digest = file_sha256(path)
    if sha256 is not None and digest != sha256.strip().lower():
        raise ArchiveError(f"{path}: sha256 is {digest}, expected {sha256.strip().lower()}")
    return ArchiveCheck(path, path.stat().st_size, digest, len(files), n_asf, n_amc, uncompressed)


# --------------------------------------------------------------------------- manifest


def read_manifest(archive: str | os.PathLike) -> dict | None:
    """The manifest next to ``archive`` (a dict), or None when missing or unreadable."""
    try:
        doc = json.loads(manifest_path(archive).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("format") == MANIFEST_FORMAT else None


def _write_manifest(check: ArchiveCheck, url: str) -> None:
    st = check.path.stat()
    doc = {
        "format": MANIFEST_FORMAT,
        "file": check.path.name,
        "url": url,
        **check.to_json(),
        "mtime_ns": st.st_mtime_ns,
        "verified_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
    target = manifest_path(check.path)
    tmp = target.with_name(target.name + ".tmp")
    try:
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        os.replace(tmp, target)
    except OSError as exc:
        raise _local_error(exc, target, "writing", "the archive itself is complete") from None


def _trusted(archive: Path, doc: dict | None) -> ArchiveCheck | None:
    """The manifest's check when it describes ``archive`` as it is now (same size and mtime)."""
    if not doc:
        return None
    try:
        st = archive.stat()
        if doc["size"] != st.st_size or doc["mtime_ns"] != st.st_mtime_ns:
            return None
        return ArchiveCheck(archive, st.st_size, doc["sha256"], doc["members"], doc["asf"], doc["amc"],
                            doc["uncompressed_bytes"])
    except (OSError, KeyError, TypeError):
        return None


def ensure_archive(
    url: str,
    archive: str | os.PathLike,
    *,
    sha256: str | None = None,
    limits: ExtractLimits = ExtractLimits(),
    log: Callable[[str], None] | None = None,
    **download_kwargs,
) -> tuple[ArchiveCheck, DownloadResult | None]:
    """A verified ``archive``: downloaded from ``url`` (resuming) unless already there and verified.

    An archive whose manifest matches its size and modification time is trusted without any
    request or re-check; one without a manifest (copied there by hand, or a run killed
    between rename and manifest) is verified and gets one. A freshly downloaded archive that
    fails verification as corrupt is moved aside to ``archive.corrupt`` so that the next run
    downloads it again.

    Parameters
    ----------
    url : str
    archive : path
        Its folder is created if missing.
    sha256 : str, optional
        Known hex digest to check.
    log : callable, optional
        ``log(line)`` before the slow steps (verifying reads the whole archive).
    **download_kwargs
        Passed to :func:`download` (``retries``, ``backoff``, ``timeout``, ``progress``, ...).

    Returns
    -------
    (ArchiveCheck, DownloadResult or None)
        None when nothing was downloaded.

    Raises
    ------
    DownloadError, ArchiveError, UnsafeArchiveError
    """
    archive = Path(archive)
    try:
        archive.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DownloadError(f"cannot create {archive.parent} ({exc.strerror or exc})") from None
    want = sha256.strip().lower() if sha256 else None
    result = None
    if archive.is_file():
        check = _trusted(archive, read_manifest(archive))
        if check is not None:
            if want is not None and check.sha256 != want:
                raise ArchiveError(f"{archive}: sha256 is {check.sha256}, expected {want}")
            return check, None
    else:
        result = download(url, archive, **download_kwargs)
    if log is not None:
        log(f"verifying {archive.name} (every member's CRC, sha256)")
    try:
        check = verify_archive(archive, sha256=want, limits=limits)
    except UnsafeArchiveError:
        raise
    except ArchiveError as exc:
        if result is None or "sha256" in str(exc):
            # Not ours to move (a hand-placed file) or a digest question: the user decides.
            raise ArchiveError(f"{exc}; delete {archive} to download it again") from None
        aside = archive.with_name(archive.name + ".corrupt")
        try:
            os.replace(archive, aside)
        except OSError:
            raise ArchiveError(f"{exc}; delete {archive} to download it again") from None
        raise ArchiveError(f"{exc} (moved to {aside}; the next run downloads it again)") from None
    _write_manifest(check, url)
    return check, result


# --------------------------------------------------------------------------- extracting


@dataclass(frozen=True)
class ExtractResult:
    """What :func:`extract_archive` did.

    Attributes
    ----------
    folder : Path
        Where the members were written (the zip's own folders below it).
    extracted : int
        Files written by this call.
    skipped : int
        Files already there with the member's size.
    ignored : int
        Members not extracted (suffix not asked for).
    bytes_written : int
    """

    folder: Path
    extracted: int
    skipped: int
    ignored: int
    bytes_written: int


def extract_archive(
    archive: str | os.PathLike,
    folder: str | os.PathLike,
    *,
    suffixes: tuple[str, ...] | None = MOTION_SUFFIXES,
    limits: ExtractLimits = ExtractLimits(),
    progress: bool | None = False,
) -> ExtractResult:
    """Unpack ``archive`` below ``folder``, keeping its folder layout, skipping what is already there.

    Every member is checked (:func:`check_members`) before anything is written. A member is
    written to ``NAME.tmp`` and renamed when complete, so a file of the member's size is
    complete and skipped on a re-run. A member that decompresses to more than its header
    says is refused. Free disk space is checked against what remains to be written.

    Parameters
    ----------
    suffixes : tuple of str or None
        Lower-case suffixes of the members to extract (default ASF and AMC); None: all files.

    Raises
    ------
    ArchiveError, UnsafeArchiveError
    DownloadError
        Disk full or a file that cannot be written (the partly written member is removed).
    """
    archive, folder = Path(archive), Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DownloadError(f"cannot create {folder} ({exc.strerror or exc})") from None
    root = folder.resolve()
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, EOFError, ValueError) as exc:
        raise ArchiveError(f"{archive}: not a valid zip archive ({exc})") from None
    except OSError as exc:
        raise ArchiveError(f"{archive}: cannot read ({exc.strerror or exc})") from None
    with zf:
        files = check_members(zf, root, limits)
        todo, skipped, ignored = [], 0, 0
        for info in files:
            parts = _member_parts(info.filename)
            if suffixes is not None and PurePosixPath(parts[-1]).suffix.lower() not in suffixes:
                ignored += 1
                continue
            target = root.joinpath(*parts)
            try:
                if target.stat().st_size == info.file_size and target.is_file():
                    skipped += 1
                    continue
            except OSError:
                pass
            todo.append((info, target))
        need = sum(info.file_size for info, _ in todo)
        _check_free_space(root, need, f"to unpack {archive.name}", "files unpacked so far are kept")
        bar = _progress_bar(need, 0, "extracting", progress)
        written = 0
        try:
            for info, target in todo:
                tmp = target.with_name(target.name + ".tmp")
                try:
                    target.parent.mkdir(parents=True, exist_ok=True)
                    with zf.open(info) as src, open(tmp, "wb") as out:
                        n = 0
                        while True:
                            block = src.read(1 << 20)
                            if not block:
                                break
                            n += len(block)
                            if n > info.file_size:  # the header lied about the size
                                raise UnsafeArchiveError(
                                    f"{archive}: refusing member {info.filename!r}: it unpacks to more than "
                                    f"the {info.file_size} bytes its header says"
                                )
                            out.write(block)
                            bar.update(len(block))
                    os.replace(tmp, target)
                except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
                    tmp.unlink(missing_ok=True)
                    raise ArchiveError(f"{archive}: corrupt member {info.filename!r} ({exc})") from None
                except OSError as exc:
                    tmp.unlink(missing_ok=True)
                    raise _local_error(exc, target, "unpacking", "files unpacked so far are kept") from None
                except BaseException:
                    tmp.unlink(missing_ok=True)
                    raise
                written += n
        finally:
            bar.close()
    return ExtractResult(folder, len(todo), skipped, ignored, written)


def asfamc_pairs(folder: str | os.PathLike) -> list[tuple[Path, Path | None]]:
    """Every AMC below ``folder`` with the ASF the loader will read it with (None: none found).

    The pairing is the loader's (:func:`sketchanim.storage.asfamc.find_asf_for`): an AMC's
    skeleton is looked for in the AMC's own folder, so CMU's one-folder-per-subject layout
    (``subjects/02/02.asf`` beside ``subjects/02/02_01.amc``), which :func:`extract_archive`
    keeps, pairs every take with its subject.
    """
    from .asfamc import AsfAmcError, find_asf_for

    out = []
    for amc in sorted(p for p in Path(folder).rglob("*") if p.suffix.lower() == ".amc" and p.is_file()):
        try:
            out.append((amc, Path(find_asf_for(amc))))
        except AsfAmcError:
            out.append((amc, None))
    return out
