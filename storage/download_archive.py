"""The downloaded zip: checking its members (no path outside the folder, no link, bounded
sizes), verifying it (CRCs, counts, sha256), the manifest that records a verified archive,
extracting it safely, and pairing the AMC files it holds with their ASF."""

from __future__ import annotations

import json
import os
import re
import stat
import zipfile
import zlib
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath

from .download_local import (
    ArchiveError,
    DownloadError,
    UnsafeArchiveError,
    _check_free_space,
    _local_error,
    _mib,
    _progress_bar,
    manifest_path,
)
from .filehash import file_sha256

MANIFEST_FORMAT = "sketchanim.download/1"
MOTION_SUFFIXES = (".asf", ".amc")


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
    # Imported here, not at the top: the `library` command imports this module to build its
    # parser, and the AMC reader (numpy, numba) would add about 0.36 s to each start of it
    # (python -X importtime).
    from .asfamc import AsfAmcError, find_asf_for

    out = []
    for amc in sorted(p for p in Path(folder).rglob("*") if p.suffix.lower() == ".amc" and p.is_file()):
        try:
            out.append((amc, Path(find_asf_for(amc))))
        except AsfAmcError:
            out.append((amc, None))
    return out
