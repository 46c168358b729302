"""The local side of downloading: the errors, where the files go (the ``.part``, its validator,
the manifest), free space and progress bars."""

from __future__ import annotations

import errno
import os
import shutil
import sys
from pathlib import Path

from .paths import data_dir

class DownloadError(Exception):
    """Downloading or unpacking failed; the message says why and what a re-run will do."""


class ArchiveError(DownloadError):
    """The archive is not a usable copy of the collection (corrupt, wrong content, wrong sha256)."""


class UnsafeArchiveError(ArchiveError):
    """A member would be written outside the target folder, is a link, or unpacks to too much."""


# --------------------------------------------------------------------------- paths


def default_dest() -> Path:
    """``<data dir>/downloads`` (:func:`sketchanim.storage.paths.data_dir`)."""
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
    # Imported here, not at the top: the `library` command imports this module to build its
    # parser, and tqdm adds about 40 ms to each start of it (python -X importtime).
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
