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

This module is the entry point and holds the HTTP download and :func:`ensure_archive`; the
errors, local paths and progress bars are in ``download_local``, the zip's checks, manifest and
extraction in ``download_archive``.
"""

from __future__ import annotations

import http.client
import json
import os
import re
import shutil  # noqa: F401  (the tests replace shutil.disk_usage through this module)
import socket
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

# The names below are re-exported: ``sketchanim.storage.download`` is the public entry point of
# the download. :func:`download` stays in this module with :func:`_open_part` (the tests replace
# it here, by name).
from .download_archive import (  # noqa: F401
    MANIFEST_FORMAT,
    MOTION_SUFFIXES,
    ArchiveCheck,
    ExtractLimits,
    ExtractResult,
    _trusted,
    _write_manifest,
    asfamc_pairs,
    check_members,
    extract_archive,
    read_manifest,
    verify_archive,
)
from .download_local import (  # noqa: F401
    ArchiveError,
    DownloadError,
    UnsafeArchiveError,
    _check_free_space,
    _local_error,
    _mib,
    _part_meta_path,
    _progress_bar,
    default_dest,
    manifest_path,
    part_path,
)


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
USER_AGENT = "sketchanim (library download-cmu; urllib)"

__all__ = [
    "CMU_URL", "CMU_ARCHIVE", "CMU_FOLDER", "CMU_ACKNOWLEDGEMENT", "CMU_TERMS", "MOTION_SUFFIXES",
    "DownloadError", "ArchiveError", "UnsafeArchiveError",
    "DownloadResult", "ArchiveCheck", "ExtractLimits", "ExtractResult",
    "default_dest", "part_path", "manifest_path", "download", "check_members", "verify_archive",
    "ensure_archive", "extract_archive", "asfamc_pairs", "read_manifest",
]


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
